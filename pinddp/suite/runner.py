"""`pinddp suite [--only NAME ...] [--json FILE] [--no-crocoddyl]`: every problem of
Crocoddyl 3.2.1's example scripts, pinddp's version next to Crocoddyl's, in one table
(docs/suite.md).

Each row is one `Phase` (pinddp.suite.case) of a family module; chained phases start from
the previous phase's last state, from the same side, as the examples chain them. The
verdict says whether pinddp met the bar for the phase's kind:
  same: Crocoddyl converged -> pinddp converged, cost within 1e-6 relative;
  box:  bounds held to 1e-6, cost no worse than Crocoddyl's by 1e-4 relative;
  and where Crocoddyl did not converge, pinddp converged at a cost no higher (1e-6).
Exit status 0 when every verdict is "ok", 3 otherwise, 2 on bad input.
"""
from __future__ import annotations

import argparse
import math
import sys

from ..bench.timing import crocoddyl_available
from ..errors import InputError, PinddpError
from .case import Outcome
from ..tasks.outputs import atomic_write_text, check_output_path, ctrl_c_interrupts, dumps_strict
from . import box, free, gaits, gaits_invdyn, humanoid

__all__ = ["all_phases", "select", "run", "verdict", "format_table", "summary_line", "main"]

SAME_COST, BOX_COST, BOUND_TOL = 1e-6, 1e-4, 1e-6
FAMILIES = (free, gaits, gaits_invdyn, box, humanoid)


def all_phases() -> list:
    """Every phase, ordered by example then by its order in the example."""
    phases = [p for family in FAMILIES for p in family.PHASES]
    order = {stem: i for i, stem in enumerate(sorted({p.stem for p in phases}))}
    return sorted(phases, key=lambda p: order[p.stem])  # stable: each example keeps its order


def select(phases: list, only) -> tuple[list, set]:
    """(the phases to run, the names to report) for --only names (a full name or an
    example's stem); a chained phase brings the phases before it in its example."""
    if not only:
        return phases, {p.name for p in phases}
    names, stems = {p.name for p in phases}, {p.stem for p in phases}
    unknown = [n for n in only if n not in names and n not in stems]
    if unknown:
        raise InputError(f"--only: no suite problem {unknown[0]!r}; problems: " + ", ".join(p.name for p in phases))
    report = {p.name for p in phases if p.name in only or p.stem in only}
    run_set = set(report)
    for i, p in enumerate(phases):
        if p.name in report and p.chained:
            j = i
            while phases[j].chained:  # back to the example's first phase
                j -= 1
                run_set.add(phases[j].name)
    return [p for p in phases if p.name in run_set], report


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def verdict(kind: str, p, c) -> str:
    """"ok", or what pinddp missed; "-" without Crocoddyl's outcome."""
    if not math.isfinite(p.cost) or not p.converged:
        return "pinddp did not converge"
    if kind == "box" and p.max_violation > BOUND_TOL:
        return f"bounds violated by {p.max_violation:.1e}"
    if c is None:
        return "-"
    if not c.converged:
        return "ok" if p.cost <= c.cost * (1 + SAME_COST) else "cost above Crocoddyl's"
    if kind == "box":
        return "ok" if p.cost <= c.cost * (1 + BOX_COST) else "cost above Crocoddyl's"
    return "ok" if _rel(p.cost, c.cost) <= SAME_COST else f"cost differs by {_rel(p.cost, c.cost):.1e}"


FAILED = Outcome(math.nan, False, 0, 0.0, math.nan, None)


def _side(solve, x0, chained: bool):
    """(Outcome, error text or ""): a side that raises becomes a failed row, not a crash
    of the whole suite; a chained phase after a failed one does not start."""
    if chained and x0 is None:
        return FAILED, "the phase before it failed"
    try:
        return solve(x0), ""
    except (KeyboardInterrupt, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - reported in the row, with its type
        return FAILED, f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def run(phases: list, report: set, with_crocoddyl: bool = True, on_row=None) -> list:
    """The report's rows: dict(name, kind, pinddp, crocoddyl, rel_cost_diff, time_ratio,
    verdict) for the phases in `report`; on_row(row) after each."""
    rows, last = [], {}
    for phase in phases:
        start = last.get(phase.stem, (None, None)) if phase.chained else (None, None)
        p, p_err = _side(phase.pinddp, start[0], phase.chained)
        c, c_err = _side(phase.crocoddyl, start[1], phase.chained) if with_crocoddyl else (None, "")
        last[phase.stem] = (p.x_final, None if c is None else c.x_final)
        if phase.name not in report:
            continue
        row = dict(name=phase.name, kind=phase.kind, pinddp=p.summary(),
                   crocoddyl=None if c is None else c.summary(),
                   rel_cost_diff=None if c is None else _rel(p.cost, c.cost),
                   time_ratio=None if c is None else p.solve_time_s / max(c.solve_time_s, 1e-9),
                   verdict=(f"pinddp error: {p_err}" if p_err else f"crocoddyl error: {c_err}" if c_err
                            else verdict(phase.kind, p, c)))
        rows.append(row)
        if on_row is not None:
            on_row(row)
    return rows


HEADER = (f"{'problem':<40}{'kind':>5}{'pinddp cost':>16}{'crocoddyl cost':>16}{'rel.diff':>9}"
          f"{'iters':>9}{'conv':>6}{'viol p/c':>17}{'ratio':>7}  verdict")


def format_row(r: dict) -> str:
    p, c = r["pinddp"], r["crocoddyl"]
    yes = {True: "y", False: "n"}
    if c is None:
        return (f"{r['name']:<40}{r['kind']:>5}{p['cost']:16.10g}{'':>16}{'':>9}{p['iterations']:>9}"
                f"{yes[p['converged']]:>6}{p['max_violation']:17.1e}{'':>7}  {r['verdict']}")
    iters = f"{p['iterations']}/{c['iterations']}"
    conv = f"{yes[p['converged']]}/{yes[c['converged']]}"
    viol = f"{p['max_violation']:.1e}/{c['max_violation']:.1e}"
    return (f"{r['name']:<40}{r['kind']:>5}{p['cost']:16.10g}{c['cost']:16.10g}{r['rel_cost_diff']:9.1e}"
            f"{iters:>9}{conv:>6}{viol:>17}{r['time_ratio']:7.2f}  {r['verdict']}")


def format_table(rows: list) -> str:
    return "\n".join([HEADER] + [format_row(r) for r in rows])


def summary_line(rows: list) -> str:
    """One line under the table: how many met their bar, and where Crocoddyl did not converge."""
    if all(r["crocoddyl"] is None for r in rows):  # --no-crocoddyl: nothing to judge against
        conv = sum(r["pinddp"]["converged"] for r in rows)
        return f"{conv} of {len(rows)} problems converged (pinddp's side alone: no verdicts)"
    ok = sum(r["verdict"] == "ok" for r in rows)
    failed = [r["name"] for r in rows if r["crocoddyl"] is not None and not r["crocoddyl"]["converged"]]
    line = f"{ok} of {len(rows)} problems ok"
    return line + (f"; Crocoddyl did not converge on {len(failed)}: {', '.join(failed)}" if failed else "")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, as the other commands
        raise InputError(f"pinddp suite: {message}")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="pinddp suite", description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="+", metavar="NAME", help="problems (<example>/<phase>) or whole examples")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON ({\"problems\": [...]})")
    p.add_argument("--no-crocoddyl", action="store_true", help="pinddp's side only (no bench extra needed)")
    p.add_argument("--list", action="store_true", help="list the problem names and exit")
    return p


def main(argv=None) -> int:
    """Run `pinddp suite`; returns the exit status (bad input: one line, 2)."""
    try:
        return _main(argv)
    except PinddpError as exc:
        print(f"pinddp: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


def _main(argv) -> int:
    args = _parser().parse_args(argv)
    phases = all_phases()
    if args.list:
        print("\n".join(p.name for p in phases))
        return 0
    if args.json:
        check_output_path(args.json, "--json")
    todo, report = select(phases, args.only)  # a mistyped name first, with the names
    with_croc = not args.no_crocoddyl
    if with_croc and not crocoddyl_available():
        raise InputError("pinddp suite compares against Crocoddyl: pip install 'pinddp[bench]' "
                         "(or pass --no-crocoddyl for pinddp's side alone)")
    print(HEADER, flush=True)
    rows = []

    def on_row(row):
        rows.append(row)
        print(format_row(row), flush=True)

    interrupted = False
    try:
        with ctrl_c_interrupts():
            run(todo, report, with_croc, on_row=on_row)
    except KeyboardInterrupt:  # keep the rows done: the table and the JSON say where it stopped
        interrupted = True
        print(f"pinddp suite: interrupted after {len(rows)} of {len(report)} problems", file=sys.stderr)
    if rows:
        print(summary_line(rows), flush=True)
    if args.json:
        atomic_write_text(args.json, dumps_strict({"problems": rows, "interrupted": interrupted}, indent=1) + "\n")
    if interrupted:
        return 130
    return 0 if all(r["verdict"] in ("ok", "-") for r in rows) else 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
