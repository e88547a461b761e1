"""The control-bounded problems of the example suite (kind "box"): Crocoddyl 3.2.1's
boxfddp_vs_boxddp.py, quadrupedal_walk_ubound.py, bipedal_walk_ubound.py and
quadrotor_ubound.py (docs/suite.md).

Crocoddyl solves them with SolverBoxFDDP / SolverBoxDDP, which clamp each running knot's
controls to its action model's [u_lb, u_ub]: for the gaits' contact forward dynamics
-/+ the effortLimit of the actuated joints when the model is built (the examples first
scale the robot's effortLimit by 0.4 or 0.5, boxfddp_vs_boxddp also its velocityLimit,
which the quadruped's stateBounds cost reads), for hector the thrusts [0.1, 5] N.

pinddp solves the same problems (pinddp.multibody.gaits, pinddp.suite.free's quadrotor)
with the bounds as hard inequality constraints on the running knots (TorqueLimits on u,
thrust_limits), by the Augmented Lagrangian (SOLVERS["al"]) around FDDP or DDP, from the
examples' guess and with their th_stop and initial regularization. The AL needs more
inner iterations than a box solver (its rounds re-solve as the multipliers move), so its
budget is AL_BUDGET, not the example's maxiter.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ..bench.gaits import ANYMAL_FEET, TALOS_FEET, crocoddyl_gait, pinddp_gait
from ..core.action import ActionModel
from ..core.problem import ShootingProblem
from ..multibody.gaits import BipedGait, QuadrupedGait
from ..multibody.limits import TorqueLimits
from ..multibody.robots import load_robot
from ..multibody.thrusters import thrust_limits
from ..solvers import SOLVERS
from .case import Phase, cpu_timed, crocoddyl_outcome, pinddp_outcome
from .free import crocoddyl_quadrotor, hector_thrusters, quadrotor_problem, zero_guess

__all__ = ["BoundedGait", "BoxSolve", "limited_model", "with_running_constraints", "gait_problem", "gait_phase",
           "crocoddyl_gait_problem", "box_violation", "solve_crocoddyl", "bounded_quadrotor", "PHASES"]

# inner iterations over all AL rounds; every phase converges well within it (the most,
# quadrotor_ubound/goal, takes 77)
AL_BUDGET = 500
THRUSTS = (0.1, 5.0)  # quadrotor_ubound's l_lim, u_lim [N]


@dataclasses.dataclass(frozen=True)
class BoundedGait:
    """One gait problem of a control-bounded example: robot (example-robot-data name),
    kind (the builder: walking, jumping), args after x0 in Crocoddyl's order, the factors
    the example scales the robot's effortLimit and velocityLimit by, and whether the
    generator halves the first step (only the first call of a generator does)."""

    robot: str
    kind: str
    args: tuple
    effort_scale: float
    velocity_scale: float = 1.0
    first_step: bool = True

    @property
    def biped(self) -> bool:
        return self.robot == "talos_legs"

    @property
    def feet(self) -> tuple:
        return TALOS_FEET if self.biped else ANYMAL_FEET


@dataclasses.dataclass(frozen=True)
class BoxSolve:
    """How the example solves: Crocoddyl's solver class name, its maxiter, th_stop (default
    the box solvers' own, 5e-5, where the example sets none; pinddp stops on it too) and
    init_reg (None: Crocoddyl's default, reg_min 1e-9, which is pinddp's too), and the
    AL's inner solver on pinddp's side."""

    crocoddyl: str
    max_iter: int
    th_stop: float = 5e-5
    reg_init: float | None = None
    inner: str = "fddp"

    def pinddp_options(self) -> dict:
        reg = {} if self.reg_init is None else {"reg_init": self.reg_init}
        return dict(inner=self.inner, max_iter=AL_BUDGET, th_stop=self.th_stop, **reg)


def limited_model(gait: BoundedGait) -> pin.Model:
    """A copy of the robot's model with its effort and velocity limits scaled (the loaded
    robot is shared and read-only)."""
    model = pin.Model(load_robot(gait.robot).model)
    model.effortLimit = model.effortLimit * gait.effort_scale
    model.velocityLimit = model.velocityLimit * gait.velocity_scale
    return model


def with_running_constraints(problem: ShootingProblem, make) -> ShootingProblem:
    """problem with make(model) (a list of constraints) added to every timed running model
    (not the impulse knots: their controls are dummies, Crocoddyl's have none); knots that
    shared a model share its replacement, so the segments stay batched."""
    new = {}

    def bounded(m):
        if not m.integrator.timed:
            return m
        if id(m) not in new:
            new[id(m)] = ActionModel(m.dynamics, m.costs, m.dt, m.integrator.name,
                                     constraints=[*m.constraints, *make(m)])
        return new[id(m)]

    return ShootingProblem(problem.x0, [bounded(m) for m in problem.running_models], problem.terminal_model)


def gait_problem(gait: BoundedGait, x0=None) -> ShootingProblem:
    """pinddp's problem from x0 (None: the robot's reference posture): Crocoddyl's gait,
    each running contact knot's controls bounded by -/+ the scaled effortLimit."""
    problem = pinddp_gait(BipedGait if gait.biped else QuadrupedGait, limited_model(gait), gait.feet, gait.kind,
                          gait.args, x0, gait.first_step)
    return with_running_constraints(problem, lambda m: [TorqueLimits(problem.state, m.dynamics)])


def _crocoddyl():
    import pinocchio  # noqa: F401 - before Crocoddyl
    import crocoddyl
    return crocoddyl


def crocoddyl_gait_problem(gait: BoundedGait, x0=None):
    """Crocoddyl's problem from its generator on the scaled model (its running models'
    u_lb / u_ub: -/+ that effortLimit); x0 None: the reference posture."""
    return crocoddyl_gait(limited_model(gait), gait.feet, gait.kind, gait.args, x0, gait.first_step)


def box_violation(problem, us) -> float:
    """The largest bound violation of Crocoddyl's controls us (list) on its running
    models' [u_lb, u_ub] (its box solvers clamp, so 0 unless one is off)."""
    worst = 0.0
    for m, u in zip(problem.runningModels, us):
        u = np.asarray(u)
        if u.size:
            worst = max(worst, float(np.max(np.r_[m.u_lb - u, u - m.u_ub])))
    return worst


def solve_crocoddyl(problem, how: BoxSolve, xs, us):
    """Crocoddyl's box solver as the example runs it; the Outcome."""
    solver = getattr(_crocoddyl(), how.crocoddyl)(problem)
    solver.th_stop = how.th_stop
    reg = () if how.reg_init is None else (how.reg_init,)
    converged, cpu = cpu_timed(solver.solve, xs, us, how.max_iter, False, *reg)
    return crocoddyl_outcome(solver, converged, cpu, box_violation(problem, solver.us))


def gait_phase(name: str, gait: BoundedGait, how: BoxSolve, chained: bool = False) -> Phase:
    """The Phase (kind "box") of `gait` solved as `how` says, from the examples' guess."""
    def pinddp_side(x0):
        problem = gait_problem(gait, x0)
        xs, us = problem.initial_guess()  # the examples': [x0] * (T + 1), quasi-static controls
        result, cpu = cpu_timed(SOLVERS["al"](problem, **how.pinddp_options()).solve, xs, us)
        return pinddp_outcome(result, cpu, problem)

    def crocoddyl_side(x0):
        problem = crocoddyl_gait_problem(gait, x0)
        x0 = np.array(problem.x0)
        return solve_crocoddyl(problem, how, [x0] * (problem.T + 1), problem.quasiStatic([x0] * problem.T))

    return Phase(name, pinddp_side, crocoddyl_side, kind="box", chained=chained)


# -- quadrotor_ubound: hector, thrusts in [0.1, 5] N -------------------------------------

def bounded_quadrotor(x0=None) -> ShootingProblem:
    """pinddp.suite.free's hector flight with the thrusts bounded to THRUSTS [N] (hard)."""
    rotors = [dataclasses.replace(r, min_thrust=THRUSTS[0]) for r in hector_thrusters(THRUSTS[1])]
    problem = quadrotor_problem(x0=x0)
    return with_running_constraints(problem, lambda m: [thrust_limits(problem.state, rotors)])


# around DDP: 77 iterations to cost 0.0065185 (around FDDP: 92 to 0.0069939)
QUADROTOR = BoxSolve("SolverBoxDDP", 200, inner="ddp")


def _quadrotor_pinddp(x0):
    problem = bounded_quadrotor(x0)
    # the example's solve([], [], 200): Crocoddyl's default guess
    result, cpu = cpu_timed(SOLVERS["al"](problem, **QUADROTOR.pinddp_options()).solve, *zero_guess(problem))
    return pinddp_outcome(result, cpu, problem)


def _box_hector(croc, x0, state, actuation, costs, dt, T, inverse, unactuated=()):
    """quadrotor_ubound: quadrotor_fwddyn's Euler knots (pinddp.suite.free's Crocoddyl
    costs), the running knot's thrusts bounded to THRUSTS, SolverBoxDDP from the empty
    guess (its default: state.zero(), zero thrusts)."""
    running, terminal = (croc.IntegratedActionModelEuler(croc.DifferentialActionModelFreeFwdDynamics(
        state, actuation, c), dt) for c in costs)
    running.u_lb, running.u_ub = np.full(running.nu, THRUSTS[0]), np.full(running.nu, THRUSTS[1])
    return solve_crocoddyl(croc.ShootingProblem(x0, [running] * T, terminal), QUADROTOR, [], [])


# -- the phases, in the examples' order ----------------------------------------------------

JUMP = (0.15, (0.3, 0.0, 0.0), 1e-2, 20, 20)  # boxfddp_vs_boxddp's jumping_gait
BOX_JUMP = BoundedGait("anymal", "jumping", JUMP, 0.4, 0.5)
QUAD_WALK = BoundedGait("anymal", "walking", (0.25, 0.25, 1e-2, 25, 2), 0.5)
TALOS_WALK = (0.6, 0.1, 0.03, 35, 10)

PHASES: list[Phase] = [
    gait_phase("boxfddp_vs_boxddp/boxfddp", BOX_JUMP, BoxSolve("SolverBoxFDDP", 50, 1e-7)),
    # the AL around FDDP here too: around DDP (feasible rollouts from the static guess)
    # it converged to a cost 55 times higher (295430, still below BoxDDP's 735798)
    gait_phase("boxfddp_vs_boxddp/boxddp", BOX_JUMP, BoxSolve("SolverBoxDDP", 30, 1e-7)),
    gait_phase("quadrupedal_walk_ubound/walking", QUAD_WALK, BoxSolve("SolverBoxDDP", 100, reg_init=0.1)),
    # the example's loop over GAITPHASES: one generator, so only the first call halves its step
    *(gait_phase(f"bipedal_walk_ubound/{i}-walking", BoundedGait("talos_legs", "walking", TALOS_WALK, 0.5,
                                                                  first_step=i == 0),
                  BoxSolve("SolverBoxFDDP", 100, 1e-7, 0.1), chained=i > 0) for i in range(4)),
    Phase("quadrotor_ubound/goal", _quadrotor_pinddp, lambda x0: crocoddyl_quadrotor(False, x0, _box_hector),
          kind="box"),
]
