"""The `pinddp` command (docs/design.md section 3).

    pinddp solve TASK [--solver ddp|fddp] [--max-iter N] [--json FILE|-] [--save FILE.npz]
                      [--init FILE.npz] [--html FILE.html] [--plot FILE.png] [--quiet]
    pinddp render FILE.npz [--task TASK] [--html FILE.html] [--plot FILE.png]
    pinddp robots [--long [NAME ...] | --show NAME]
    pinddp bench ...          # pinddp.bench, when installed

Exit status (docs/design.md section 3): 0 converged, 3 solved but not converged (outputs
still written), 2 bad input (one line on stderr: `pinddp: error: ...`; output paths are
checked before solving), 4 solved but an output could not be written (each failing one
named on stderr, the others written), 130 interrupted (Ctrl-C: the outputs written with
the best iterate so far, status "interrupted").
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import json
import os
import re
import signal
import sys
import threading
import tomllib


from . import __version__
from .batch.cli import add_batch_arguments, run_batch_command
from .errors import PinddpError, closest
from .multibody.limit_report import format_limit_excess
from .solvers.callbacks import CallbackVerbose
from .tasks.catalogue import bundled_tasks, robot_info, task_template
from .tasks.loader import load_task, solve_task
from .validation import option_value
from .tasks.outputs import atomic_path, check_output_path, strict
from .tasks.results import load_init, load_result, load_warm_start, save_result
from .viz.html import GEOMETRIES, export_task_html
from .viz.plot import HAVE_MATPLOTLIB, plot_solution

__all__ = ["main", "EXIT_OK", "EXIT_NOT_CONVERGED", "EXIT_BAD_INPUT", "EXIT_NOT_WRITTEN", "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_NOT_WRITTEN, EXIT_INTERRUPTED = 0, 2, 3, 4, 130
EXIT_HELP = ("exit status: 0 converged, 3 not converged, 2 bad input (nothing solved), 4 solved but an "
             "output could not be written (named on stderr; the others written), 130 interrupted "
             "(Ctrl-C: the outputs written with the best iterate, status \"interrupted\")")


class _BadInput(Exception):
    """A usage error found by argparse or by the command itself."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump (exit status 2 by the caller)
        raise _BadInput(f"{message} (see 'pinddp {self.prog.split()[-1]} --help')"
                        if " " in self.prog else f"{message} (see 'pinddp --help')")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="pinddp", description="Trajectory optimization for rigid-body robots: "
                "DDP/FDDP + Augmented Lagrangian on Pinocchio's analytic derivatives.")
    p.add_argument("--version", action="version", version=f"pinddp {__version__}")
    sub = p.add_subparsers(dest="command", metavar="{solve,render,robots,batch,bench}", parser_class=_Parser)
    s = sub.add_parser("solve", help="solve a task file or a bundled robot's task",
                       description="Solve TASK (a task file, or a bundled robot name: see 'pinddp robots').",
                       epilog=EXIT_HELP)
    s.add_argument("task", metavar="TASK", help="task file path or bundled robot name")
    s.add_argument("--solver", choices=("ddp", "fddp"), help="override [solver].name")
    s.add_argument("--max-iter", type=option_value(int, 0), metavar="N",
                   help="override [solver].max_iter (iterations of the whole solve)")
    s.add_argument("--json", metavar="FILE|-", help="write the result summary as JSON ('-': stdout)")
    s.add_argument("--save", metavar="FILE.npz", help="write the result and its task (xs, us, K, k, "
                   "multipliers, history, ...: pinddp.tasks.results; 'pinddp render' reads it)")
    s.add_argument("--init", metavar="FILE.npz", help="warm start from the xs, us (and AL multipliers) of a saved result")
    s.add_argument("--html", metavar="FILE.html", help="write a self-contained MeshCat animation")
    s.add_argument("--geometry", choices=GEOMETRIES, default="auto", help="what --html draws the robot "
                   "with: auto (visual meshes, decimated above 250k triangles), its visual meshes, its collision "
                   "geometry or decimated visual meshes (smaller pages)")
    s.add_argument("--plot", metavar="FILE.png", help="write one figure: q, v, torques against their "
                   "limits, and the convergence (needs matplotlib: pip install pinddp[plot])")
    s.add_argument("--quiet", action="store_true", help="no per-iteration lines: one summary line on stderr")
    rb = sub.add_parser("robots", help="list the bundled robots/tasks, one per line",
                        description="List the bundled robots (task names usable as 'pinddp solve NAME').")
    rb.add_argument("names", nargs="*", metavar="NAME", help="with --long: only these robots")
    shown = rb.add_mutually_exclusive_group()
    shown.add_argument("--long", action="store_true", help="also nq, nv, likely end-effector/foot frames, "
                       "SRDF reference configurations and the task file (loads every robot)")
    shown.add_argument("--show", metavar="NAME", help="print NAME's bundled task as a commented template "
                       "(pinddp robots --show panda > my_task.toml)")
    b = sub.add_parser("batch", help="solve a sweep of tasks on local processes or a Dask cluster",
                       description="Run the solves of SPEC.toml (docs/batch.md) into DIR.")
    add_batch_arguments(b)
    r = sub.add_parser("render", help="write the HTML page of a saved result, without solving",
                       description="Render FILE.npz (written by 'pinddp solve --save') with its task.")
    r.add_argument("result", metavar="FILE.npz", help="a result saved by 'pinddp solve --save'")
    r.add_argument("--task", metavar="TASK", help="the task to draw it with (default: the one saved in FILE.npz)")
    r.add_argument("--html", metavar="FILE.html", help="write a self-contained MeshCat animation")
    r.add_argument("--plot", metavar="FILE.png", help="write the figure of 'pinddp solve --plot'")
    r.add_argument("--geometry", choices=GEOMETRIES, default="auto", help="what --html draws the robot "
                   "with: auto (visual meshes, decimated above 250k triangles), its visual meshes, its collision "
                   "geometry or decimated visual meshes (smaller pages)")
    sub.add_parser("bench", help="benchmarks against Crocoddyl (pinddp.bench)", add_help=False)
    sub.add_parser("suite", help="Crocoddyl's example problems, pinddp's version beside Crocoddyl's (pinddp.suite)",
                   add_help=False)
    p.commands = {"solve": s, "batch": b, "render": r, "robots": rb}  # for did-you-mean on their options
    return p


def _unknown_option(extra: list, parser) -> str:
    """The one-line error for arguments no option took, naming the closest option."""
    given = next((a for a in extra if a.startswith("-")), extra[0]).split("=")[0]
    valid = list(dict.fromkeys(re.findall(r"--[A-Za-z][\w-]*", parser.format_help())))
    if given.startswith("-"):
        return f"unknown option {given}{closest(given, valid)}; valid options: {', '.join(valid)}"
    return f"unexpected argument {given!r}"


# -- outputs -----------------------------------------------------------------------------------
def _json_writer(doc: dict):
    """The --json writer of `doc`, as strict JSON (pinddp.tasks.outputs.strict): to a path, or stdout."""
    text = json.dumps(strict(doc), indent=1, allow_nan=False) + "\n"

    def write(path):
        if path == "-":
            sys.stdout.write(text)
            sys.stdout.flush()
        else:
            path.write_text(text, encoding="utf-8")
    return write


def _write_outputs(outputs) -> tuple[list, list]:
    """Write each (option, path, write(path)) of `outputs` on its own, atomically (a
    temporary file renamed over the target): one that fails is named, the others are still
    written. Returns (the paths written, one line per failure)."""
    written, failed = [], []
    for option, path, write in outputs:
        try:
            if path == "-":
                write(path)
                continue
            with atomic_path(path) as tmp:
                write(tmp)
            written.append(path)
        except (OSError, PinddpError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            failed.append(f"{option} {path!r}: not written ({reason}); the previous file, if any, is unchanged")
    return written, failed


def _check_outputs(args, options) -> None:
    """Every output path of `options` writable, before anything is solved (InputError naming it)."""
    for option in options:
        path = getattr(args, option[2:])
        if path == "-" and option != "--json":
            raise _BadInput("only --json can write to stdout ('-')")
        if path and path != "-":
            check_output_path(path, option)


class _Interrupt:
    """Ctrl-C during `pinddp solve`: the first one stops the solve after the iteration
    under way (this callback then raises KeyboardInterrupt, which the solver turns into
    status "interrupted" at that iterate), a second one at once (the solver keeps the last
    complete iterate); the outputs are written either way."""

    def __init__(self):
        self.requested = False

    def __call__(self, solver, record) -> None:
        if self.requested:
            raise KeyboardInterrupt

    def handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        # os.write: a print here could re-enter a print the signal interrupted
        os.write(sys.stderr.fileno(), b"pinddp: interrupted: stopping after this iteration (Ctrl-C again: at once)\n")

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
            yield self
            return
        previous = signal.signal(signal.SIGINT, self.handle)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)


# -- commands ----------------------------------------------------------------------------------
def _solve(args) -> int:
    _check_outputs(args, ("--json", "--save", "--html", "--plot"))
    if args.plot and not HAVE_MATPLOTLIB:  # before the solve, not after
        raise _BadInput("--plot needs matplotlib: pip install pinddp[plot]")
    task = load_task(args.task)
    xs, us, multipliers = load_warm_start(args.init, task) if args.init else (None, None, None)
    stream = sys.stderr if args.json == "-" else sys.stdout  # keep stdout pure JSON
    interrupt = _Interrupt()
    callbacks = (*(() if args.quiet else (CallbackVerbose(stream),)), interrupt)
    with interrupt.installed():  # through the writes too: a first Ctrl-C there lets them finish
        result = solve_task(task, solver=args.solver, max_iter=args.max_iter, callbacks=callbacks, xs=xs, us=us,
                            multipliers=multipliers)
        title = f"{task.name}: {result.status}, cost {result.cost:.6g}"
        written, failed = _write_outputs([o for o in (
            ("--json", args.json, _json_writer(result.to_json())),
            ("--save", args.save, lambda p: save_result(p, result, task)),
            ("--html", args.html, lambda p: export_task_html(p, task, result, geometry=args.geometry)),
            ("--plot", args.plot, lambda p: plot_solution(task, result, p, title=title))) if o[1]])
    # --quiet keeps this line, on stderr (stdout may be the JSON)
    print(f"{task.name}: {result.status} after {result.iterations} iterations, cost {result.cost:.8e}, "
          f"max gap {result.max_gap:.2e}, max violation {result.max_violation:.2e}, "
          f"{result.solve_time_s:.3f} s ({result.solver}); {format_limit_excess(result.limit_excess)}"
          + (f"; wrote {', '.join(written)}" if written else ""),
          file=sys.stderr if args.quiet else stream)
    for line in failed:
        _error(line)
    if failed:
        return EXIT_NOT_WRITTEN
    if result.status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if result.converged else EXIT_NOT_CONVERGED


def _render(args) -> int:
    """The outputs of a saved result (pinddp.tasks.results) drawn with its task, no solve."""
    if not (args.html or args.plot):
        raise _BadInput("nothing to write: give --html FILE.html and/or --plot FILE.png")
    _check_outputs(args, ("--html", "--plot"))
    if args.plot and not HAVE_MATPLOTLIB:
        raise _BadInput("--plot needs matplotlib: pip install pinddp[plot]")
    saved = load_result(args.result)
    task, res = load_task(args.task) if args.task else saved.task(), saved.result
    load_init(args.result, task)  # the shapes fit the task (one clear line if not)
    title = f"{task.name}: {res.status}, cost {res.cost:.6g}"
    written, failed = _write_outputs([o for o in (
        ("--html", args.html, lambda p: export_task_html(p, task, res, geometry=args.geometry)),
        ("--plot", args.plot, lambda p: plot_solution(task, res, p, title=title))) if o[1]])
    if written:
        print(f"{task.name}: wrote {', '.join(written)} from {args.result} ({res.status}, {res.iterations} "
              f"iterations, cost {res.cost:.8e})", file=sys.stderr)
    for line in failed:
        _error(line)
    return EXIT_NOT_WRITTEN if failed else EXIT_OK


def _robots(args) -> int:
    if args.show:
        sys.stdout.write(task_template(args.show))
        return EXIT_OK
    if args.names and not args.long:
        raise _BadInput(f"robot names ({' '.join(args.names)}) go with --long (or one with --show)")
    if not args.long:
        for name in bundled_tasks():
            print(name)
        return EXIT_OK
    total = 0.0
    names = args.names or list(bundled_tasks())
    for name in names:  # one robot load each (0.3-6 s, ~50 s for all): printed as they come
        info = robot_info(name)
        total += info.load_time_s
        print(f"{name}: model {info.model}, nq {info.nq}, nv {info.nv}"
              + (f" (locked joints: {len(info.locked_joints)})" if info.locked_joints else "")
              + f", task {info.task_file.name}, loaded in {info.load_time_s:.2f} s", flush=True)
        frames = list(info.effector_frames)
        print(f"  frames: {', '.join(frames[:8]) or '-'}" + (f" (+{len(frames) - 8} more)" if len(frames) > 8 else ""))
        print(f"  reference configurations: {', '.join(info.reference_configurations) or '-'}", flush=True)
    print(f"{len(names)} robots, {total:.1f} s loading them", file=sys.stderr)
    return EXIT_OK


def _bench(argv) -> int:
    # pinddp.bench (Crocoddyl oracles, timings) is optional and sits beside the CLI, not
    # under it: loaded by name, only for this command
    if importlib.util.find_spec("pinddp.bench.arms") is None:
        raise _BadInput("'pinddp bench' needs the pinddp.bench.arms module, which this installation lacks")
    bench = importlib.import_module("pinddp.bench.arms")
    rc = bench.main(argv)
    return int(rc or 0)


def _suite(argv) -> int:
    # like bench: beside the CLI, loaded by name only for this command
    return int(importlib.import_module("pinddp.suite.runner").main(argv) or 0)


def main(argv=None) -> int:
    """Run the command; returns the exit status (the console script passes it to sys.exit)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] == "bench":  # its own options belong to pinddp.bench
            return _bench(argv[1:])
        if argv and argv[0] == "suite":  # and pinddp.suite's to it
            return _suite(argv[1:])
        parser = _parser()
        args, extra = parser.parse_known_args(argv)
        if extra:
            raise _BadInput(_unknown_option(extra, parser.commands.get(args.command, parser)))
        if args.command == "render":
            return _render(args)
        if args.command == "solve":
            return _solve(args)
        if args.command == "robots":
            return _robots(args)
        if args.command == "batch":
            return run_batch_command(args)
        _parser().print_help()
        return _fail("no command given; valid commands: solve, render, robots, batch, bench, suite")
    except (_BadInput, PinddpError, tomllib.TOMLDecodeError) as exc:
        return _fail(str(exc))
    except BrokenPipeError:  # e.g. `pinddp robots | head -1`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        return _fail(f"{exc.strerror or exc}{where}")
    except KeyboardInterrupt:  # outside a solve's iterations (loading, building): nothing to write
        print("pinddp: interrupted (Ctrl-C); the outputs not written yet are left as they were", file=sys.stderr)
        return EXIT_INTERRUPTED


def _error(message: str) -> None:
    line = " ".join(str(message).split())  # exactly one line
    print(f"pinddp: error: {line}", file=sys.stderr)


def _fail(message: str) -> int:
    _error(message)
    return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
