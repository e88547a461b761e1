"""Side-by-side benchmark: pinddp FDDP against Crocoddyl's native C++ SolverFDDP.

    python -m pinddp.bench [--reps N] [--quick] [--json FILE] [--only NAME ...]
    pinddp bench ...                      (the same options)

Every problem is built twice from one specification, once with pinddp and once with
Crocoddyl (`pinddp.bench.oracle`), and both solvers start from the SAME initial guess (the default
default: xs = [x0] * (T+1), us = [g(q0)] * T; Crocoddyl's own default guess differs and
leads elsewhere). Runs are interleaved (pinddp, Crocoddyl, pinddp, ...; the order flips
every repetition) so that the load of a shared machine hits both alike, and the report
gives medians over the repetitions and the ratio pinddp / Crocoddyl of the medians.
Crocoddyl runs single-threaded (`problem.nthreads = 1`), like pinddp. Only `solve()` is
timed, not the construction of the solvers, in process CPU time (`time.process_time`:
on a shared, loaded machine wall-clock time also counts the waits for a core; the wall
times are in the JSON too). The constrained tasks are timed in wall-clock time.

The suite (see docs/benchmarks.md for the choice of targets):

- arm reaching, Crocoddyl's arm-manipulation setup (T = 100, dt = 0.01, symplectic Euler,
  frame placement weight 1 running / 1e3 terminal, state 1e-1 (reference x0), control
  1e-1) on talos_arm, panda (fingers locked) and kinova (nq = 9, nv = 6);
- a horizon sweep T = 50, 100, 200, 400 on talos_arm (per-iteration time should grow
  linearly in T);
- when the AL loop (`pinddp.solvers.al`) and the task files tests/data/constrained_*.toml exist:
  the constrained tasks with pinddp's AL, and the joint-limit one against mim_solvers'
  SolverCSQP;
- the gaits of Crocoddyl's legged-robot examples (anymal walking, trotting, pacing,
  bounding, jumping; talos walking, jumping) from the examples' quasi-static guess
  (pinddp.bench.gaits).

`--only arms` / `--only gaits` runs one section; `--quick` a short version of each.

pinddp's per-iteration time is split with the solver's own `result.timings`
(derivatives `calc_diff`, backward pass, forward passes of the line search); for
Crocoddyl the cost of one `problem.calc` / `problem.calcDiff` at the initial guess is
measured separately.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import pathlib
import platform
import sys
import time

import numpy as np

from ..tasks.outputs import atomic_write_text, dumps_strict
from .gaits import GAIT_TASKS, format_gaits, run_gaits
from .timing import calls, crocoddyl_available, median, time_crocoddyl, time_pinddp

__all__ = ["ArmTask", "ARM_TASKS", "build_pinddp", "build_crocoddyl", "run", "main"]

log = logging.getLogger("pinddp.bench")


@dataclasses.dataclass(frozen=True)
class ArmTask:
    """A reaching task in Crocoddyl's arm-manipulation setup.

    frame reaches (translation [m], rotation 3x3 or None = identity); q0: (nq,) or None
    (the robot's default configuration)."""

    name: str
    robot: str
    frame: str
    translation: tuple
    rotation: tuple | None = None
    q0: tuple | None = None
    locked_joints: tuple = ()
    T: int = 100
    dt: float = 0.01
    w_frame: float = 1.0
    w_frame_terminal: float = 1e3
    w_state: float = 1e-1
    w_control: float = 1e-1

    def costs(self) -> list[dict]:
        """The cost terms in the task-file format (docs/design.md section 2), for both builders."""
        rot = None if self.rotation is None else [list(r) for r in self.rotation]
        return [
            dict(kind="frame_placement", frame=self.frame, translation=list(self.translation),
                 rotation=rot, weight=self.w_frame, terminal_weight=self.w_frame_terminal),
            dict(kind="state", weight=self.w_state),
            dict(kind="control", weight=self.w_control),
        ]

    def with_horizon(self, T: int) -> "ArmTask":
        return dataclasses.replace(self, name=f"{self.robot} T={T}", T=int(T))


ARM_TASKS = {
    # Crocoddyl's examples/arm_manipulation.py: q0 and target SE3(I, (0, 0, 0.4)).
    "talos_arm": ArmTask("talos_arm", "talos_arm", "gripper_left_joint", (0.0, 0.0, 0.4),
                         q0=(0.173046, 1.0, -0.52366, 0.0, 0.0, 0.1, -0.005)),
    # robots/panda.toml's target: the hand frame moved from the SRDF default posture.
    "panda": ArmTask("panda", "panda", "panda_hand_tcp", (0.316668, 0.133885, 0.547722),
                     rotation=((0.902684194, 0.38941849, -0.183069619),
                               (0.381648933, -0.921060932, -0.077400593),
                               (-0.198759496, -0.000000032, -0.980048296)),
                     locked_joints=("panda_finger_joint1", "panda_finger_joint2")),
    # robots/kinova.toml's posture and target (three continuous joints: nq = 9, nv = 6).
    "kinova": ArmTask("kinova", "kinova", "j2s6s200_end_effector", (0.243422, 0.55058, 0.546052),
                      rotation=((0.381655904, -0.921060994, -0.077365474),
                                (0.9027011, 0.389418342, -0.182986554),
                                (0.198669312, 0.0, 0.980066582)),
                      q0=(1.0, 0.0, 2.617994, 4.712389, -1.0, 0.0, 2.617994, 1.0, 0.0)),
}
HORIZONS = (50, 100, 200, 400)


# -- building ------------------------------------------------------------------------------
def _robot_and_x0(task: ArmTask):
    from ..multibody.robots import load_robot

    robot = load_robot(task.robot, locked_joints=task.locked_joints)
    q0 = robot.q0 if task.q0 is None else np.asarray(task.q0, float)
    return robot, np.concatenate([q0, np.zeros(robot.model.nv)])


def build_pinddp(task: ArmTask, robot=None, x0=None):
    """The pinddp ShootingProblem of `task`."""
    from ..core.action import ActionModel
    from ..core.costs import CostSum
    from ..multibody.dynamics import ForwardDynamics
    from ..core.problem import ShootingProblem
    from ..multibody.residuals import ControlResidual, FramePlacementResidual, StateResidual
    from ..multibody.state import StateMultibody

    if robot is None:
        robot, x0 = _robot_and_x0(task)
    state = StateMultibody(robot.model)
    dyn = ForwardDynamics(state)
    nu = dyn.nu
    fid = robot.frame_id(task.frame)
    running, terminal = CostSum(state, nu), CostSum(state, nu)
    goal = dict(translation=task.translation, rotation=task.rotation)
    running.add("goal", FramePlacementResidual(state, nu, fid, **goal), task.w_frame)
    running.add("state", StateResidual(state, nu, x0), task.w_state)
    running.add("control", ControlResidual(state, nu), task.w_control)
    terminal.add("goal", FramePlacementResidual(state, nu, fid, **goal), task.w_frame_terminal)
    return ShootingProblem(x0, ActionModel(dyn, running, task.dt),
                           ActionModel(dyn, terminal, terminal=True), task.T)


def build_crocoddyl(task: ArmTask, robot=None, x0=None):
    """The same problem as a Crocoddyl ShootingProblem (single-threaded)."""
    from . import oracle

    if robot is None:
        robot, x0 = _robot_and_x0(task)
    problem = oracle.build_crocoddyl_problem(robot.model, x0, task.T, task.dt, task.costs())
    problem.nthreads = 1
    return problem


def _bench_arm(task: ArmTask, reps: int, with_croc: bool, max_iter: int = 200) -> dict:
    robot, x0 = _robot_and_x0(task)
    problem = build_pinddp(task, robot, x0)
    xs0, us0 = problem.initial_guess()
    cproblem = build_crocoddyl(task, robot, x0) if with_croc else None
    tp, tc, wp, wc, results, cres = [], [], [], [], [], []
    for rep in range(reps):
        order = ("p", "c") if rep % 2 == 0 else ("c", "p")
        for who in order:
            if who == "p":
                cpu, wall, res = time_pinddp(problem, xs0, us0, max_iter)
                tp.append(cpu)
                wp.append(wall)
                results.append(res)
            elif cproblem is not None:
                cpu, wall, r = time_crocoddyl(cproblem, list(xs0), list(us0), max_iter)
                tc.append(cpu)
                wc.append(wall)
                cres.append(r)
    res = results[-1]
    n = max(res.iterations, 1)
    tim = res.timings
    # the solver's own CPU-time split, median over the repetitions
    parts = {k: median([r.timings[k] for r in results]) for k in ("calc_diff", "backward", "forward", "other")}
    out = dict(
        name=task.name, robot=task.robot, T=task.T, nq=robot.model.nq, nv=robot.model.nv,
        pinddp=dict(
            time_s=median(tp), times_s=tp, wall_s=median(wp), iterations=res.iterations,
            converged=res.converged, cost=res.cost, per_iter_s=median(tp) / n,
            split_per_iter_s={k: v / n for k, v in parts.items()},
            forward_passes_per_iter=tim["n_forward"] / n,
        ),
    )
    if cproblem is not None:
        c = cres[-1]
        p_calc, p_diff, calc_s, calcdiff_s = calls(problem, cproblem, xs0, us0)
        out["pinddp"].update(calc_s=p_calc, calc_diff_s=p_diff)
        out["crocoddyl"] = dict(
            time_s=median(tc), times_s=tc, wall_s=median(wc), iterations=c["iterations"],
            converged=c["converged"],
            cost=c["cost"], per_iter_s=median(tc) / max(c["iterations"], 1),
            calc_s=calc_s, calcDiff_s=calcdiff_s, nthreads=1,
        )
        out["ratio"] = out["pinddp"]["time_s"] / out["crocoddyl"]["time_s"]
        out["ratio_wall"] = out["pinddp"]["wall_s"] / out["crocoddyl"]["wall_s"]
        out["ratio_per_iter"] = out["pinddp"]["per_iter_s"] / out["crocoddyl"]["per_iter_s"]
        out["rel_cost_diff"] = abs(res.cost - c["cost"]) / max(abs(c["cost"]), 1e-300)
        out["max_du"] = float(np.abs(res.us - np.array(c["us"])).max())
    return out


# -- constrained tasks (optional) ----------------------------------------------------------
def _constrained_files() -> list[pathlib.Path]:
    here = pathlib.Path(__file__).resolve().parent.parent / "tests" / "data"
    return sorted(here.glob("constrained_*.toml")) if here.is_dir() else []


def _bench_constrained(path: pathlib.Path, reps: int, with_croc: bool) -> dict | None:
    """pinddp's AL on a constrained task file; for joint limits only, mim_solvers CSQP."""
    try:
        from ..solvers import al  # noqa: F401
        from ..tasks.loader import load_task
    except ImportError:
        return None
    task = load_task(str(path))
    times, res = [], None
    ctimes, cr = [], None  # wall seconds of solve() (oracle's CSQP reports wall time)
    kinds = [c.get("kind") if isinstance(c, dict) else getattr(c, "kind", None)
             for c in getattr(task, "constraints", [])]
    csqp = with_croc and kinds and all(k == "joint_position_limits" for k in kinds)
    for rep in range(reps):
        problem, solver = task.build()
        t0 = time.perf_counter()
        res = solver.solve()
        times.append(time.perf_counter() - t0)
        if csqp:
            cr = _csqp(task, problem)
            ctimes.append(cr["time_s"])
    out = dict(name=path.stem, robot=task.robot.name, T=problem.T, constraints=kinds,
               pinddp=dict(time_s=median(times), times_s=times, iterations=int(res.iterations),
                           converged=bool(res.converged), cost=float(res.cost),
                           max_violation=float(getattr(res, "max_violation", 0.0)),
                           solver=getattr(res, "solver", "")))
    if cr is not None:
        out["csqp"] = dict(time_s=median(ctimes), times_s=ctimes, iterations=cr["iterations"],
                           converged=cr["converged"], cost=cr["cost"], max_violation=cr["max_violation"])
        out["ratio"] = out["pinddp"]["time_s"] / out["csqp"]["time_s"]
        out["rel_cost_diff"] = abs(res.cost - cr["cost"]) / max(abs(cr["cost"]), 1e-300)
    return out


def _csqp(task, problem):
    from . import oracle

    robot = task.robot
    costs = [dict(kind=c.kind, weight=c.weight, terminal_weight=c.terminal_weight, **c.params)
             for c in task.costs]
    xs0, us0 = problem.initial_guess()
    return oracle.solve_csqp_joint_limits(robot.model, problem.x0, problem.T, task.dt, costs,
                                          task.integrator, task.dynamics, init_xs=list(xs0),
                                          init_us=list(us0))


# -- the run -------------------------------------------------------------------------------
SECTIONS = ("arms", "gaits")  # --only names of whole sections


def _selection(only):
    """(arm names, sweep, constrained, gait names or None for all) chosen by --only."""
    if not only:
        return list(ARM_TASKS), True, True, None
    only = set(only)
    arms = "arms" in only
    gaits = None if "gaits" in only else [g for g in GAIT_TASKS if g in only]
    return ([a for a in ARM_TASKS if arms or a in only], arms or "sweep" in only,
            arms or "constrained" in only, gaits)


def run(reps: int = 5, quick: bool = False, only=None, with_croc: bool | None = None) -> dict:
    """Run the suite (`only`: problem or section names, see `main`); returns the report
    (the --json content)."""
    with_croc = crocoddyl_available() if with_croc is None else with_croc
    arms, sweep, constrained, gaits = _selection(only)
    if quick:
        arms = [a for a in arms if a == "talos_arm"]
    horizons = ((50,) if quick else HORIZONS) if sweep else ()
    report = dict(
        reps=reps, quick=quick, crocoddyl=with_croc, crocoddyl_nthreads=1 if with_croc else None,
        python=platform.python_version(), machine=platform.machine(),
        problems=[], horizon_sweep=[], constrained=[], gaits=[],
    )
    for name in arms:
        report["problems"].append(_bench_arm(ARM_TASKS[name], reps, with_croc))
    for T in horizons:
        if T == 100 and not quick and "talos_arm" in arms:
            r = report["problems"][arms.index("talos_arm")]
        else:
            r = _bench_arm(ARM_TASKS["talos_arm"].with_horizon(T), reps, with_croc)
        report["horizon_sweep"].append(r)
    if not quick and constrained:
        for path in _constrained_files():
            try:
                r = _bench_constrained(path, reps, with_croc)
            except Exception as exc:  # another part's work in progress: report, go on
                log.warning("constrained task %s skipped: %s", path.name, exc)
                r = dict(name=path.stem, error=str(exc))
            if r is not None:
                report["constrained"].append(r)
    if gaits is None or gaits:
        report["gaits"] = run_gaits(reps, quick, gaits, with_croc)
    return report


def _ms(s):
    return f"{1e3 * s:8.1f}"


def format_report(rep: dict) -> str:
    lines = []
    croc = rep["crocoddyl"]
    lines.append(f"pinddp FDDP vs Crocoddyl 3 SolverFDDP (C++, problem.nthreads = 1); same problems, "
                 f"same initial guess, interleaved, median of {rep['reps']} runs; times are process CPU "
                 f"time (both single-threaded; wall-clock ratios are in the JSON)")
    if not croc:
        lines.append("crocoddyl is not importable: pinddp times only")

    def table(rows, title):
        lines.append("")
        lines.append(title)
        lines.append(f"{'problem':<16}{'pinddp ms':>10}{'croc ms':>9}{'ratio':>7}{'iters':>10}"
                     f"{'cost':>14}{'rel.diff':>10} | per iteration ms: {'total':>6}{'calcdiff':>9}"
                     f"{'backward':>9}{'fwd/ls':>8}{'other':>7}{'trials':>7}{'croc':>7}{'ratio':>6}")
        for r in rows:
            p, c = r["pinddp"], r.get("crocoddyl")
            sp = p["split_per_iter_s"]
            it = f"{p['iterations']}/{c['iterations']}" if c else f"{p['iterations']}"
            lines.append(
                f"{r['name']:<16}{_ms(p['time_s']):>10}{_ms(c['time_s']) if c else '':>9}"
                f"{r['ratio'] if c else float('nan'):7.2f}{it:>10}{p['cost']:14.8g}"
                f"{r.get('rel_cost_diff', float('nan')):10.1e} | {'':>17}{1e3 * p['per_iter_s']:6.2f}"
                f"{1e3 * sp['calc_diff']:9.2f}{1e3 * sp['backward']:9.2f}{1e3 * sp['forward']:8.2f}"
                f"{1e3 * sp['other']:7.2f}{p['forward_passes_per_iter']:7.2f}"
                f"{1e3 * c['per_iter_s'] if c else float('nan'):7.2f}{r.get('ratio_per_iter', float('nan')):6.2f}")
        if croc and rows:
            lines.append("  one call at the initial guess, pinddp / Crocoddyl (ratio): " + "; ".join(
                f"{r['name']}: calc {1e3 * r['pinddp']['calc_s']:.2f} / {1e3 * r['crocoddyl']['calc_s']:.2f} ms "
                f"({r['pinddp']['calc_s'] / r['crocoddyl']['calc_s']:.2f}), calc_diff "
                f"{1e3 * r['pinddp']['calc_diff_s']:.2f} / {1e3 * r['crocoddyl']['calcDiff_s']:.2f} ms "
                f"({r['pinddp']['calc_diff_s'] / r['crocoddyl']['calcDiff_s']:.2f})" for r in rows))

    if rep["problems"]:
        table(rep["problems"], "Arm reaching (T = 100, dt = 0.01)")
    if rep["horizon_sweep"]:
        table(rep["horizon_sweep"], "Horizon sweep, talos_arm")
        base = rep["horizon_sweep"][0]
        lines.append("  per-iteration time / T [us]: pinddp " + ", ".join(
            f"T={r['T']}: {1e6 * r['pinddp']['per_iter_s'] / r['T']:.1f}" for r in rep["horizon_sweep"])
            + ("; crocoddyl " + ", ".join(
                f"T={r['T']}: {1e6 * r['crocoddyl']['per_iter_s'] / r['T']:.1f}"
                for r in rep["horizon_sweep"]) if "crocoddyl" in base else ""))
    if rep["constrained"]:
        lines.append("")
        lines.append("Constrained tasks (pinddp Augmented Lagrangian; mim_solvers SolverCSQP for joint limits; "
                     "wall-clock times)")
        for r in rep["constrained"]:
            if "error" in r:
                lines.append(f"{r['name']:<28} skipped: {r['error']}")
                continue
            p, c = r["pinddp"], r.get("csqp")
            s = (f"{r['name']:<28} pinddp {_ms(p['time_s'])} ms, {p['iterations']} it, cost {p['cost']:.8g}, "
                 f"max violation {p['max_violation']:.1e}, converged {p['converged']}")
            if c:
                s += (f" | CSQP {_ms(c['time_s'])} ms, {c['iterations']} it, cost {c['cost']:.8g}, "
                      f"max violation {c['max_violation']:.1e} | ratio {r['ratio']:.2f}, "
                      f"rel. cost diff {r['rel_cost_diff']:.1e}")
            lines.append(s)
    if rep.get("gaits"):
        lines.append(format_gaits(rep["gaits"], rep["reps"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pinddp bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=None, help="repetitions per solver and problem (default 5, quick 1)")
    ap.add_argument("--quick", action="store_true", help="small suite, one repetition (for tests)")
    ap.add_argument("--json", metavar="FILE", help="write the report as JSON ('-' for stdout)")
    ap.add_argument("--only", nargs="+", metavar="NAME",
                    help=f"a subset: the sections {', '.join(SECTIONS)}, or {', '.join(ARM_TASKS)}, sweep, "
                         f"constrained, {', '.join(GAIT_TASKS)}")
    ap.add_argument("--no-crocoddyl", action="store_true", help="pinddp only")
    args = ap.parse_args(argv)
    reps = args.reps if args.reps is not None else (1 if args.quick else 5)
    if reps < 1:
        ap.error(f"--reps must be >= 1, got {reps}")
    valid = {*SECTIONS, *ARM_TASKS, "sweep", "constrained", *GAIT_TASKS}
    if args.only and not set(args.only) <= valid:
        ap.error(f"--only: unknown {sorted(set(args.only) - valid)}; valid: {', '.join(sorted(valid))}")
    rep = run(reps, args.quick, args.only, False if args.no_crocoddyl else None)
    if args.json != "-":
        print(format_report(rep))
    if args.json:
        text = dumps_strict(rep, indent=1, default=float)
        if args.json == "-":
            print(text)
        else:
            atomic_write_text(args.json, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
