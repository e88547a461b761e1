"""The inverse-dynamics gait problems of the suite: Crocoddyl's examples
quadrupedal_gaits_invdyn.py (anymal: walking, trotting, pacing, bounding, jumping) and
bipedal_gaits_invdyn.py (talos_legs: walking, jumping, walking), chained as the examples
chain them (each phase from the previous phase's last state; only the first halves its
first step).

The problems are the forward-dynamics examples' (pinddp.suite.gaits) with the generators'
`fwddyn=False`: the controls are the accelerations and contact forces, the dynamics are
equality constraints, `ctrlReg` is the joint effort (pinddp.multibody.gaits' docstring).
Crocoddyl solves them with SolverIntro (its equality-constrained solver); pinddp with the
Augmented Lagrangian (SOLVERS["al"]) around FDDP, the equalities held to 1e-8. Both
start from the examples' guess, xs = [x0] * (T + 1) and the quasi-static controls
(a = 0, the forces that carry the robot's weight); Crocoddyl with the examples' maxiter
100 and th_stop, pinddp with the same th_stop and an inner-iteration budget shared by
its rounds.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..bench.gaits import crocoddyl_gait
from ..multibody.gaits import BipedGait, QuadrupedGait
from ..multibody.robots import load_robot
from ..solvers import SOLVERS
from .case import cpu_timed, crocoddyl_outcome, pinddp_outcome
from .gaits import BIPED, MAX_ITER, QUADRUPED, GaitExample, gait_phases, pinddp_problem

__all__ = ["QUADRUPED_INVDYN", "BIPED_INVDYN", "AL_OPTIONS", "crocoddyl_problem", "equality_violation",
           "al_outcome", "invdyn_phases", "PHASES"]

QUADRUPED_INVDYN = dataclasses.replace(
    QUADRUPED, stem="quadrupedal_gaits_invdyn", generator=functools.partial(QuadrupedGait, inverse_dynamics=True))
BIPED_INVDYN = dataclasses.replace(
    BIPED, stem="bipedal_gaits_invdyn", generator=functools.partial(BipedGait, inverse_dynamics=True))

# the AL's settings: the equalities to 1e-8 (Intro's feasibility at its optimum is ~1e-10),
# inner iterations over all rounds within `max_iter`; the penalties start at 1e4 (the
# default 10 took 35 iterations on anymal walking and 51 on talos walking; over the eight
# chained phases 1e3 took 195 iterations, 1e4 170; 1e5 took 31 on anymal walking)
AL_OPTIONS = dict(inner="fddp", max_iter=500, tol_violation=1e-8, mu_init=1e4)


def crocoddyl_problem(example: GaitExample, i: int, x0=None):
    """Crocoddyl's ShootingProblem of phase i from x0 (None: the reference posture), built
    by its generator with fwddyn=False."""
    kind, args = example.phases[i]
    return crocoddyl_gait(load_robot(example.robot).model, example.feet, kind, args, x0, i == 0, fwddyn=False)


def equality_violation(problem, solver) -> float:
    """The largest |h| of Crocoddyl's running knots at the solver's trajectory (recomputed:
    the problem's datas may hold a rejected trial step)."""
    problem.calc(list(np.array(solver.xs)), [np.array(u) for u in solver.us])
    return max((float(np.abs(np.array(d.h)).max()) for d in problem.runningDatas if len(d.h)), default=0.0)


def al_outcome(example: GaitExample, i: int, x0=None):
    """pinddp's Outcome of phase i from x0: the AL from the examples' guess ([x0] * (T + 1),
    the quasi-static [a = 0; forces])."""
    problem = pinddp_problem(example, i, x0)
    solver = SOLVERS["al"](problem, th_stop=example.th_stop, **AL_OPTIONS)
    res, cpu = cpu_timed(solver.solve, *problem.initial_guess())
    return pinddp_outcome(res, cpu, problem)


def _solve_pinddp(example: GaitExample, i: int):
    return functools.partial(al_outcome, example, i)


def _solve_crocoddyl(example: GaitExample, i: int):
    def solve(x0):
        import crocoddyl

        problem = crocoddyl_problem(example, i, x0)
        guess = [np.array(problem.x0)] * (problem.T + 1)  # the examples' guess, quasi-static controls
        intro = crocoddyl.SolverIntro(problem)
        intro.th_stop = example.th_stop
        converged, cpu = cpu_timed(intro.solve, guess, problem.quasiStatic(guess[:-1]), MAX_ITER, False)
        return crocoddyl_outcome(intro, converged, cpu, equality_violation(problem, intro))
    return solve


def invdyn_phases(example: GaitExample) -> list:
    """The suite's phases of one inverse-dynamics gait example (pinddp.suite.gaits.
    gait_phases with the AL and SolverIntro)."""
    return gait_phases(example, _solve_pinddp, _solve_crocoddyl)


PHASES = invdyn_phases(QUADRUPED_INVDYN) + invdyn_phases(BIPED_INVDYN)
