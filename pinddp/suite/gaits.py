"""The forward-dynamics gait problems of the suite: Crocoddyl's examples
quadrupedal_gaits_fwddyn.py (anymal: walking, trotting, pacing, bounding, jumping) and
bipedal_gaits_fwddyn.py (talos_legs: walking, jumping, walking), chained as the examples
chain them: each phase starts from the previous phase's last state, and only the first
phase halves its first step (the generator's `firstStep`).

pinddp builds each problem with pinddp.multibody.gaits (QuadrupedGait / BipedGait, the
same problem as Crocoddyl's generators) and solves it with FDDP; Crocoddyl with its own
generator (crocoddyl.utils.quadruped / biped) and SolverFDDP. Both start from the
examples' guess, xs = [x0] * (T + 1) and the quasi-static controls, with the examples'
maxiter 100 and th_stop. The same parameters are bundled as robots/anymal_<gait>.toml and
robots/talos_legs_<gait>.toml for `pinddp solve`.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..bench.gaits import ANYMAL_FEET, TALOS_FEET, crocoddyl_gait, pinddp_gait
from ..multibody.gaits import BipedGait, QuadrupedGait
from ..multibody.robots import load_robot
from ..solvers import FDDP
from .case import Phase, cpu_timed, crocoddyl_outcome, pinddp_outcome

__all__ = ["GaitExample", "QUADRUPED", "BIPED", "pinddp_problem", "crocoddyl_problem", "gait_phases", "PHASES"]

MAX_ITER = 100  # both examples' solve(xs, us, 100, False)


@dataclasses.dataclass(frozen=True)
class GaitExample:
    """One gait example: robot, feet (four: Crocoddyl's quadruped generator, two: its
    biped one), pinddp's generator class, the phases (kind, the builder's arguments after
    x0 in Crocoddyl's order) and the stop tolerance."""

    stem: str
    robot: str
    feet: tuple
    generator: type
    phases: tuple
    th_stop: float


QUADRUPED = GaitExample(
    "quadrupedal_gaits_fwddyn", "anymal", ANYMAL_FEET, QuadrupedGait,
    (("walking", (0.25, 0.15, 1e-2, 25, 2)), ("trotting", (0.15, 0.1, 1e-2, 25, 2)),
     ("pacing", (0.15, 0.1, 1e-2, 25, 5)), ("bounding", (0.15, 0.1, 1e-2, 25, 5)),
     ("jumping", (0.15, (0.0, 0.3, 0.0), 1e-2, 10, 20))),
    1e-9)
BIPED = GaitExample(
    "bipedal_gaits_fwddyn", "talos_legs", TALOS_FEET, BipedGait,
    (("walking", (0.6, 0.1, 0.03, 15, 4)), ("jumping", (0.1, (0.0, 0.3, 0.0), 0.03, 9, 6)),
     ("walking", (0.6, 0.1, 0.03, 15, 2))),
    1e-7)


def pinddp_problem(example: GaitExample, i: int, x0=None):
    """pinddp's ShootingProblem of phase i from x0 (None: the robot's reference posture)."""
    kind, args = example.phases[i]
    return pinddp_gait(example.generator, load_robot(example.robot).model, example.feet, kind, args, x0, i == 0)


def crocoddyl_problem(example: GaitExample, i: int, x0=None):
    """Crocoddyl's ShootingProblem of phase i from x0 (None: the reference posture)."""
    kind, args = example.phases[i]
    return crocoddyl_gait(load_robot(example.robot).model, example.feet, kind, args, x0, i == 0)


def _solve_pinddp(example: GaitExample, i: int):
    def solve(x0):
        problem = pinddp_problem(example, i, x0)
        xs0, us0 = problem.initial_guess()  # [x0] * (T + 1), quasi-static controls
        solver = FDDP(problem, max_iter=MAX_ITER, th_stop=example.th_stop)
        res, cpu = cpu_timed(solver.solve, xs0, us0)
        return pinddp_outcome(res, cpu, problem)
    return solve


def _solve_crocoddyl(example: GaitExample, i: int):
    def solve(x0):
        import crocoddyl

        problem = crocoddyl_problem(example, i, x0)
        x0 = np.array(problem.x0)
        solver = crocoddyl.SolverFDDP(problem)
        solver.th_stop = example.th_stop
        xs = [x0] * (problem.T + 1)
        us = problem.quasiStatic([x0] * problem.T)
        converged, cpu = cpu_timed(solver.solve, xs, us, MAX_ITER, False)
        return crocoddyl_outcome(solver, converged, cpu)
    return solve


def gait_phases(example: GaitExample, solve_pinddp=_solve_pinddp, solve_crocoddyl=_solve_crocoddyl) -> list:
    """The suite's phases of one gait example, `<stem>/<i>-<kind>`, each but the first
    chained to the one before. solve_pinddp / solve_crocoddyl(example, i) -> x0 -> Outcome
    (the defaults: forward dynamics, FDDP on both sides)."""
    return [Phase(f"{example.stem}/{i}-{kind}", solve_pinddp(example, i), solve_crocoddyl(example, i),
                  chained=i > 0)
            for i, (kind, _) in enumerate(example.phases)]


PHASES = gait_phases(QUADRUPED) + gait_phases(BIPED)
