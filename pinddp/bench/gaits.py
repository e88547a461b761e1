"""The gait section of `pinddp bench`: pinddp FDDP against Crocoddyl's C++ SolverFDDP on
the legged-robot gaits of Crocoddyl's examples (docs/benchmarks.md).

Each problem is built by pinddp.multibody.gaits (QuadrupedGait / BipedGait) and by
Crocoddyl 3.2.1's own generators (crocoddyl.utils.quadruped.SimpleQuadrupedalGaitProblem,
crocoddyl.utils.biped.SimpleBipedGaitProblem) with the parameters of
examples/quadrupedal_gaits_fwddyn.py and examples/bipedal_gaits_fwddyn.py, each from the
robot's reference posture with a generator of its own (so walking, trotting and pacing
halve their first step, as the examples' first problem does). Both solvers start from the
examples' guess, xs = [x0] * (T+1), us = the quasi-static controls (`problem.quasiStatic`;
the same numbers on both sides, an empty control at Crocoddyl's impulse knots), stop on
the examples' th_stop, and are timed as the arm section times them (pinddp.bench.timing:
interleaved, process CPU time, Crocoddyl single-threaded, medians).

The per-phase split of pinddp's time comes from one more solve, whose rollouts are timed
on their own: calc_diff (the linearizations), backward (Riccati passes), rollout (the line
search's closed-loop rollouts) and calc (the rest of the line search: the trials' costs).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from .timing import calls, median, single_threaded, time_crocoddyl, time_pinddp

__all__ = ["GaitTask", "GAIT_TASKS", "QUICK_GAITS", "build", "fresh_args", "pinddp_gait", "crocoddyl_gait",
           "run_gaits", "format_gaits"]

ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
TALOS_FEET = ("right_sole_link", "left_sole_link")
FIRST_STEP_KINDS = ("walking", "trotting", "pacing")  # the ones that halve a first step


@dataclasses.dataclass(frozen=True)
class GaitTask:
    """One gait problem: robot (example-robot-data name), kind (pinddp's builder method:
    walking trotting pacing bounding jumping), args after x0 (Crocoddyl's order: step
    length, height, dt, step knots, support knots; jumping: jump height, length (3,), dt,
    ground knots, flying knots) and the stop tolerance of Crocoddyl's example."""

    name: str
    robot: str
    kind: str
    args: tuple
    th_stop: float = 1e-9

    @property
    def biped(self) -> bool:
        return self.robot == "talos_legs"


GAIT_TASKS = {
    # examples/quadrupedal_gaits_fwddyn.py
    "anymal_walking": GaitTask("anymal_walking", "anymal", "walking", (0.25, 0.15, 1e-2, 25, 2)),
    "anymal_trotting": GaitTask("anymal_trotting", "anymal", "trotting", (0.15, 0.1, 1e-2, 25, 2)),
    "anymal_pacing": GaitTask("anymal_pacing", "anymal", "pacing", (0.15, 0.1, 1e-2, 25, 5)),
    "anymal_bounding": GaitTask("anymal_bounding", "anymal", "bounding", (0.15, 0.1, 1e-2, 25, 5)),
    "anymal_jumping": GaitTask("anymal_jumping", "anymal", "jumping", (0.15, (0.0, 0.3, 0.0), 1e-2, 10, 20)),
    # examples/bipedal_gaits_fwddyn.py (th_stop 1e-7)
    "talos_walking": GaitTask("talos_walking", "talos_legs", "walking", (0.6, 0.1, 0.03, 15, 4), 1e-7),
    "talos_jumping": GaitTask("talos_jumping", "talos_legs", "jumping", (0.1, (0.0, 0.3, 0.0), 0.03, 9, 6), 1e-7),
}
# --quick (and the tests): short problems, seconds in all
QUICK_GAITS = {
    "anymal_trotting": GaitTask("anymal_trotting", "anymal", "trotting", (0.15, 0.1, 1e-2, 10, 2)),
    "talos_walking": GaitTask("talos_walking", "talos_legs", "walking", (0.4, 0.1, 0.03, 8, 2), 1e-7),
}


def fresh_args(args) -> list:
    """A gait builder's arguments with each tuple (a jump length) a fresh list:
    Crocoddyl's createJumpingProblem writes into the list it is given."""
    return [list(a) if isinstance(a, tuple) else a for a in args]


def pinddp_gait(generator, model, feet, kind: str, args, x0=None, first_step: bool = True):
    """pinddp's gait problem: generator(StateMultibody(model), feet).kind(x0, *args) (x0
    None: the reference posture at rest); first_step: whether a walk, trot or pace halves
    its first step (a generator's first call does, in Crocoddyl's examples)."""
    from ..multibody.state import StateMultibody

    gen = generator(StateMultibody(model), feet)
    x0 = gen.x0 if x0 is None else np.asarray(x0, dtype=float)
    kw = {"first_step": first_step} if kind in FIRST_STEP_KINDS else {}
    return getattr(gen, kind)(x0, *fresh_args(args), **kw)


def crocoddyl_gait(model, feet, kind: str, args, x0=None, first_step: bool = True, fwddyn: bool = True):
    """The same problem by Crocoddyl's own generator (crocoddyl.utils.quadruped for four
    feet, .biped for two; fwddyn False: its inverse-dynamics form), single-threaded as
    pinddp runs; x0 None: the reference posture at rest."""
    import pinocchio  # noqa: F401  (before crocoddyl)
    from crocoddyl.utils.biped import SimpleBipedGaitProblem
    from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem

    from ..multibody.gaits import BipedGait, QuadrupedGait
    from ..multibody.state import StateMultibody

    biped = len(feet) == 2
    gen = (SimpleBipedGaitProblem if biped else SimpleQuadrupedalGaitProblem)(model, *feet, fwddyn=fwddyn)
    gen.firstStep = first_step
    if x0 is None:
        x0 = (BipedGait if biped else QuadrupedGait)(StateMultibody(model), feet).x0
    problem = getattr(gen, f"create{kind.capitalize()}Problem")(np.asarray(x0, dtype=float), *fresh_args(args))
    return single_threaded(problem)


def build(task: GaitTask, with_croc: bool = True):
    """(pinddp ShootingProblem, Crocoddyl ShootingProblem or None) of `task`, both from
    the robot's reference posture; Crocoddyl's single-threaded."""
    from ..multibody.gaits import BipedGait, QuadrupedGait
    from ..multibody.robots import load_robot

    model = load_robot(task.robot).model
    feet = TALOS_FEET if task.biped else ANYMAL_FEET
    problem = pinddp_gait(BipedGait if task.biped else QuadrupedGait, model, feet, task.kind, task.args)
    if not with_croc:
        return problem, None
    return problem, crocoddyl_gait(model, feet, task.kind, task.args, problem.x0)


def crocoddyl_controls(problem, us) -> list:
    """pinddp's controls (T, nu) as Crocoddyl's list: an empty vector at the impulse knots
    (Crocoddyl's impulse models have nu = 0, pinddp's keep dummy controls)."""
    return [np.zeros(0) if not m.integrator.timed else np.array(u) for m, u in zip(problem.running_models, us)]


class _TimedRollout:
    """The solver's rollout, its CPU time summed (the per-phase split's extra solve)."""

    def __init__(self, rollout):
        self.rollout, self.cpu = rollout, 0.0

    def __call__(self, *args, **kw):
        t0 = time.process_time()
        out = self.rollout(*args, **kw)
        self.cpu += time.process_time() - t0
        return out


def phase_split(problem, xs0, us0, max_iter: int, th_stop: float) -> dict:
    """The CPU seconds of one pinddp solve by phase: calc_diff, backward, rollout, calc
    (trial costs), other; and the solve's total."""
    from ..solvers import FDDP

    solver = FDDP(problem, max_iter=max_iter, th_stop=th_stop)
    solver.rollout = timed = _TimedRollout(solver.rollout)
    t0 = time.process_time()
    res = solver.solve(xs0, us0)
    total = time.process_time() - t0
    tm = res.timings
    return dict(calc_diff=tm["calc_diff"], backward=tm["backward"], rollout=timed.cpu,
                calc=tm["forward"] - timed.cpu, other=tm["other"], total=total)


def bench_gait(task: GaitTask, reps: int, with_croc: bool, max_iter: int = 100) -> dict:
    """One gait problem, `reps` interleaved solves of each side: the report's row."""
    problem, cproblem = build(task, with_croc)
    xs0, us0 = problem.initial_guess()
    cus0 = crocoddyl_controls(problem, us0)
    runs = {"p": [], "c": []}  # (cpu_s, wall_s, result) per solve
    for rep in range(reps):
        for who in (("p", "c") if rep % 2 == 0 else ("c", "p")):
            if who == "p":
                runs["p"].append(time_pinddp(problem, xs0, us0, max_iter, task.th_stop))
            elif cproblem is not None:
                runs["c"].append(time_crocoddyl(cproblem, list(xs0), cus0, max_iter, task.th_stop))
    tp, wp = [r[0] for r in runs["p"]], [r[1] for r in runs["p"]]
    tc, wc = [r[0] for r in runs["c"]], [r[1] for r in runs["c"]]
    res = runs["p"][-1][2]
    split = phase_split(problem, xs0, us0, max_iter, task.th_stop)
    n_impulse = sum(1 for m in problem.running_models if not m.integrator.timed)
    out = dict(name=task.name, robot=task.robot, kind=task.kind, T=problem.T, impulse_knots=n_impulse,
               segments=len(problem.segments), th_stop=task.th_stop,
               pinddp=dict(time_s=median(tp), times_s=tp, wall_s=median(wp), iterations=res.iterations,
                           converged=res.converged, cost=res.cost, per_iter_s=median(tp) / max(res.iterations, 1),
                           split_s=split, forward_passes_per_iter=res.timings["n_forward"] / max(res.iterations, 1)))
    if cproblem is not None:
        c = runs["c"][-1][2]
        p_calc, p_diff, c_calc, c_diff = calls(problem, cproblem, xs0, us0, cus0, reps=5)
        out["pinddp"].update(calc_s=p_calc, calc_diff_s=p_diff)
        out["crocoddyl"] = dict(time_s=median(tc), times_s=tc, wall_s=median(wc), iterations=c["iterations"],
                                converged=c["converged"], cost=c["cost"],
                                per_iter_s=median(tc) / max(c["iterations"], 1),
                                calc_s=c_calc, calcDiff_s=c_diff, nthreads=1)
        out["ratio"] = out["pinddp"]["time_s"] / out["crocoddyl"]["time_s"]
        out["ratio_wall"] = out["pinddp"]["wall_s"] / out["crocoddyl"]["wall_s"]
        out["rel_cost_diff"] = abs(res.cost - c["cost"]) / max(abs(c["cost"]), 1e-300)
        out["max_dx"] = float(np.abs(res.xs - c["xs"]).max())
    return out


def run_gaits(reps: int = 5, quick: bool = False, only=None, with_croc: bool = True) -> list:
    """The gait section's rows (`only`: a subset of the problem names)."""
    tasks = QUICK_GAITS if quick else GAIT_TASKS
    return [bench_gait(t, reps, with_croc) for name, t in tasks.items() if not only or name in only]


def _ms(s):
    return f"{1e3 * s:8.1f}"


def format_gaits(rows: list, reps: int) -> str:
    """The gait section of the text report."""
    lines = ["", f"Gaits (Crocoddyl's quadrupedal / bipedal gait examples; median of {reps} runs, CPU time)",
             f"{'problem':<17}{'T':>4}{'pinddp ms':>10}{'croc ms':>9}{'ratio':>7}{'iters':>7}{'cost':>14}"
             f"{'rel.diff':>9} | pinddp shares: {'calcdiff':>8}{'backward':>9}{'rollout':>8}{'calc':>6}{'other':>6}"]
    for r in rows:
        p, c = r["pinddp"], r.get("crocoddyl")
        sp = p["split_s"]
        share = {k: sp[k] / sp["total"] if sp["total"] > 0 else float("nan") for k in sp}
        it = f"{p['iterations']}/{c['iterations']}" if c else f"{p['iterations']}"
        lines.append(
            f"{r['name']:<17}{r['T']:>4}{_ms(p['time_s']):>10}{_ms(c['time_s']) if c else '':>9}"
            f"{r.get('ratio', float('nan')):7.2f}{it:>7}{p['cost']:14.8g}{r.get('rel_cost_diff', float('nan')):9.1e}"
            f" | {'':>14}{share['calc_diff']:8.0%}{share['backward']:9.0%}{share['rollout']:8.0%}"
            f"{share['calc']:6.0%}{share['other']:6.0%}")
    if rows and "crocoddyl" in rows[0]:
        lines.append("  one call at the initial guess, pinddp / Crocoddyl [ms]: " + "; ".join(
            f"{r['name']}: calc {1e3 * r['pinddp']['calc_s']:.1f} / {1e3 * r['crocoddyl']['calc_s']:.1f}, "
            f"calc_diff {1e3 * r['pinddp']['calc_diff_s']:.1f} / {1e3 * r['crocoddyl']['calcDiff_s']:.1f}"
            for r in rows))
    return "\n".join(lines)
