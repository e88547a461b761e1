"""The free-dynamics problems of the example suite: Crocoddyl 3.2.1's arm_manipulation,
double_pendulum and quadrotor examples, each with forward dynamics (controls: motor
commands; Crocoddyl's FDDP) and inverse dynamics (controls: accelerations; Crocoddyl's
SolverIntro), in pinddp next to Crocoddyl (docs/suite.md).

Inverse dynamics (pinddp.multibody.dynamics.InverseDynamics): u = a (nv,), tau =
RNEA(q, v, a); the control regularization penalizes the joint effort (the commands that
produce tau, pinddp.multibody.effort.JointEffortResidual). The under-actuated robots (the
pendulum's second joint, the quadrotor's lateral force) need tau's un-actuated rows to
vanish: an equality constraint on every running knot, which pinddp's Augmented Lagrangian
(SOLVERS["al"]) imposes and Crocoddyl's Intro keeps in its null space.

Every solve starts from Crocoddyl's default guess (`zero_guess`): every state
state.zero(), every control zero, with Crocoddyl's iteration budget (100, its `solve()`).
"""
from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin

from ..core.action import ActionModel
from ..core.activations import WeightedQuadratic
from ..bench.timing import single_threaded
from ..core.costs import CostSum
from ..core.problem import ShootingProblem
from ..core.user_residual import PythonResidual
from ..multibody.contact_residuals import ResidualBounds
from ..multibody.dynamics import Actuation, ForwardDynamics, InverseDynamics
from ..multibody.effort import JointEffortResidual, actuation_equality
from ..multibody.residuals import ControlResidual, FramePlacementResidual, StateResidual
from ..multibody.robots import load_robot
from ..multibody.state import StateMultibody
from ..multibody.thrusters import Thruster, thrust_limits, thruster_actuation
from ..solvers import SOLVERS
from .case import Phase, cpu_timed, crocoddyl_outcome, pinddp_outcome

__all__ = ["PHASES", "SPECS", "phase", "zero_guess", "kinova_problem", "pendulum_problem", "quadrotor_problem",
           "pendulum_value", "pendulum_jacobian", "hector_thrusters", "crocoddyl_kinova", "crocoddyl_pendulum",
           "crocoddyl_quadrotor", "crocoddyl_problem"]

MAX_ITER = 100  # Crocoddyl's solve() default

KINOVA_FRAME, KINOVA_TARGET = "j2s6s200_end_effector", (0.6, 0.2, 0.5)

PENDULUM_X0 = np.array([3.14, 0.0, 0.0, 0.0])
PENDULUM_WEIGHTS = np.array([1.0] * 4 + [0.1] * 2)  # (sin, 1 - cos) x2, then the velocities
PENDULUM_DT = 1e-2
# Crocoddyl's weights: 1e-4/dt and 1e-5/dt undo the dt the running cost is scaled by
PENDULUM_W = {"uReg": 1e-4 / PENDULUM_DT, "xGoal": 1e-5 / PENDULUM_DT, "terminal": 100.0}

HECTOR_FRAME, HECTOR_TARGET = "base_link", (1.0, 0.0, 1.0)
D_COG, CF, CM = 0.1525, 6.6e-5, 1e-6  # arm length [m], thrust and drag coefficients
ROTORS = [((D_COG, 0, 0), "ccw"), ((0, D_COG, 0), "cw"), ((-D_COG, 0, 0), "ccw"), ((0, -D_COG, 0), "cw")]


def zero_guess(problem):
    """Crocoddyl's default guess: xs (T+1, nx) every state state.zero(), us (T, nu) zero."""
    return np.tile(problem.state.zero(), (problem.T + 1, 1)), np.zeros((problem.T, problem.nu))


def _effort_term(state, dyn):
    """The control regularization: the controls themselves (forward dynamics) or the joint
    effort they need (inverse dynamics, where the controls are accelerations)."""
    if dyn.kind == "inverse":
        return JointEffortResidual(state, dyn.nu, na=dyn.na)
    return ControlResidual(state, dyn.nu)


def _problem(x0, dyn, running, terminal, dt, T, constraints=()):
    """Euler knots; an inverse dynamics' un-actuated torque rows held at zero."""
    if dyn.kind == "inverse":
        equality = actuation_equality(dyn)
        constraints = (*constraints, *(() if equality is None else (equality,)))
    return ShootingProblem(x0, ActionModel(dyn, running, dt=dt, integrator="euler", constraints=constraints),
                           ActionModel(dyn, terminal, terminal=True), T=T)


def kinova_problem(inverse: bool, T: int = 100, dt: float = 1e-2, x0=None):
    """Kinova reaching (0.6, 0.2, 0.5) from "arm_up": running 1 |log6|^2/2 + 0.1 |x (-) x0|^2/2
    + 0.1 |u or effort|^2/2, terminal 1e3 |log6|^2/2. Fully actuated: no constraint."""
    robot = load_robot("kinova")
    state = StateMultibody(robot.model)
    dyn = InverseDynamics(state) if inverse else ForwardDynamics(state)
    if x0 is None:
        x0 = np.concatenate([robot.configuration("arm_up"), np.zeros(state.nv)])
    goal = FramePlacementResidual(state, dyn.nu, robot.frame_id(KINOVA_FRAME), KINOVA_TARGET, np.eye(3))
    running, terminal = CostSum(state, dyn.nu), CostSum(state, dyn.nu)
    running.add("gripperPose", goal, 1.0)
    running.add("xReg", StateResidual(state, dyn.nu, x0), 1e-1)
    running.add("uReg", _effort_term(state, dyn), 1e-1)
    terminal.add("gripperPose", goal, 1e3)
    return _problem(x0, dyn, running, terminal, dt, T)


def pendulum_value(x, u):
    """r (6,) = (sin q1, sin q2, 1 - cos q1, 1 - cos q2, v1, v2): zero upright at rest."""
    q1, q2, v1, v2 = x
    return np.array([np.sin(q1), np.sin(q2), 1 - np.cos(q1), 1 - np.cos(q2), v1, v2])


def pendulum_jacobian(x, u):
    """(Rx (6, 4), no Ru): the residual depends on the state only."""
    Rx = np.zeros((6, 4))
    Rx[[0, 1], [0, 1]] = np.cos(x[:2])
    Rx[[2, 3], [0, 1]] = np.sin(x[:2])
    Rx[[4, 5], [2, 3]] = 1.0
    return Rx, None


def pendulum_problem(inverse: bool, T: int = 100, dt: float = PENDULUM_DT, x0=None,
                     finite_differences: bool = False):
    """Double pendulum swing-up, one motor on the first joint (tau = (w, 0)): running
    1e-4/dt |w|^2/2 + 1e-5/dt a(r), terminal 100 a(r), a(r) = r^T W r / 2 (`pendulum_value`,
    W = PENDULUM_WEIGHTS). Inverse dynamics: w = tau_1 and tau_2 = 0 a constraint."""
    robot = load_robot("double_pendulum")
    state = StateMultibody(robot.model)
    actuation = Actuation(state, actuated=[0])
    dyn = InverseDynamics(state, actuation) if inverse else ForwardDynamics(state, actuation)
    goal = PythonResidual(state, dyn.nu, 6, pendulum_value, None if finite_differences else pendulum_jacobian,
                          name="pendulum")
    weighted = WeightedQuadratic(PENDULUM_WEIGHTS)
    running, terminal = CostSum(state, dyn.nu), CostSum(state, dyn.nu)
    running.add("uReg", _effort_term(state, dyn), PENDULUM_W["uReg"])
    running.add("xGoal", goal, PENDULUM_W["xGoal"], activation=weighted)
    terminal.add("xGoal", goal, PENDULUM_W["terminal"], activation=weighted)
    return _problem(PENDULUM_X0 if x0 is None else x0, dyn, running, terminal, dt, T)


def hector_thrusters(max_thrust: float = np.inf) -> list[Thruster]:
    """Hector's four rotors in a plus layout, ctorque = cm / cf [m], thrusts in [0, max_thrust]."""
    return [Thruster(pin.SE3(np.eye(3), np.array(p, dtype=float)), CM / CF, spin, 0.0, max_thrust)
            for p, spin in ROTORS]


def quadrotor_problem(inverse: bool = False, T: int = 33, dt: float = 3e-2, target=HECTOR_TARGET,
                      max_thrust: float | None = None, x0=None):
    """Hector flying to `target` (level): running 1e-6 |x (-) zero|_w^2/2 + 1e-6 |u or
    effort|^2/2 + 1e-2 |log6|^2/2, w = (0.1 x3, 1000 x3, 1000 x6), terminal 3 |log6|^2/2.
    tau = W w, w the four thrusts [N] (pinddp.multibody.thrusters); inverse dynamics:
    w = W^+ tau and tau's lateral forces (rows 0, 1, no rotor pushes sideways) zero.
    max_thrust: the thrusts' hard bounds [0, max_thrust] (running knots, for the AL)."""
    robot = load_robot("hector")
    state = StateMultibody(robot.model)
    rotors = hector_thrusters(np.inf if max_thrust is None else max_thrust)
    actuation = thruster_actuation(state, rotors)
    dyn = InverseDynamics(state, actuation) if inverse else ForwardDynamics(state, actuation)
    goal = FramePlacementResidual(state, dyn.nu, robot.frame_id(HECTOR_FRAME), target, np.eye(3))
    weights = np.array([0.1] * 3 + [1000.0] * 3 + [1000.0] * state.nv)
    running, terminal = CostSum(state, dyn.nu), CostSum(state, dyn.nu)
    running.add("xReg", StateResidual(state, dyn.nu, state.zero()), 1e-6, activation=WeightedQuadratic(weights))
    running.add("uReg", _effort_term(state, dyn), 1e-6)
    running.add("trackPose", goal, 1e-2)
    terminal.add("goalPose", goal, 3.0)
    limits = ()
    if max_thrust is not None:  # forward dynamics: bounds on u; inverse: on the effort W^+ tau
        limits = (ResidualBounds(JointEffortResidual(state, dyn.nu, na=dyn.na), np.zeros(dyn.na),
                                 np.full(dyn.na, float(max_thrust)), name="thrust_limits") if inverse
                  else thrust_limits(state, rotors),)
    if x0 is None:
        x0 = np.concatenate([robot.q0, np.zeros(state.nv)])
    return _problem(x0, dyn, running, terminal, dt, T, limits)


# -- pinddp's side of the phases ---------------------------------------------------------

def _pinddp(build, solver: str = "fddp", max_iter: int = MAX_ITER, **options):
    """The phase's pinddp solve: build(x0=...) -> problem, solved from `zero_guess`."""
    def run(x0):
        problem = build(x0=x0)
        result, cpu = cpu_timed(SOLVERS[solver](problem, max_iter=max_iter, **options).solve, *zero_guess(problem))
        return pinddp_outcome(result, cpu, problem)

    return run


# The invdyn equalities are held to 1e-9, Intro's level (measured on the quadrotor: the AL
# default 1e-6 stops at a violation of 2e-7 and a cost 8e-9 above Intro's; 1e-9: 9e-10 and
# 1e-11). Budgets over Crocoddyl's 100 where its own solve does not converge in 100 either:
# kinova invdyn (FDDP 111 iterations, Intro 168) and the pendulum invdyn (Intro has not
# converged after 1000).
SOLVES = {
    "kinova_invdyn": dict(max_iter=200),
    # inner DDP: 102 iterations to cost 0.00368 (measured; inner FDDP: 309 to 0.01289), a
    # swing-up the forward dynamics follow (tests/test_suite_free.py), below the fwddyn
    # FDDP's 0.0206 and Intro's 0.089
    "pendulum_invdyn": dict(solver="al", inner="ddp", max_iter=200, tol_violation=1e-9),
    "quadrotor_invdyn": dict(solver="al", tol_violation=1e-9),
}


# -- Crocoddyl's side: its example problems, built with its API ---------------------------

def _crocoddyl():
    """Crocoddyl (the bench extra), imported after Pinocchio."""
    import pinocchio  # noqa: F401 - before Crocoddyl
    import crocoddyl
    return crocoddyl


def _torque_violation(model, xs, us, rows) -> float:
    """max |tau[rows]| over the running knots, tau = RNEA(q, v, u) (inverse dynamics: u = a):
    the un-actuated torque Crocoddyl's Intro holds at zero, recomputed at its trajectory."""
    if len(rows) == 0:
        return 0.0
    data, nq = model.createData(), model.nq
    return max(float(np.abs(pin.rnea(model, data, x[:nq], x[nq:], u)[list(rows)]).max()) for x, u in zip(xs, us))


def crocoddyl_problem(croc, x0, state, actuation, costs, dt, T, inverse, terminal_dt=None):
    """Crocoddyl's ShootingProblem of T Euler knots of free forward or inverse dynamics;
    costs: (running, terminal) CostModelSum; terminal_dt: the terminal model's (default dt)."""
    dam = croc.DifferentialActionModelFreeInvDynamics if inverse else croc.DifferentialActionModelFreeFwdDynamics
    running, terminal = (croc.IntegratedActionModelEuler(dam(state, actuation, c), h)
                         for c, h in zip(costs, (dt, dt if terminal_dt is None else terminal_dt)))
    problem = croc.ShootingProblem(x0, [running] * T, terminal)
    # single-threaded, as pinddp (its default 2 OpenMP threads spin: on a busy machine the
    # process CPU time of a quadrotor solve grew 20x)
    single_threaded(problem)
    return problem


def _crocoddyl_solve(croc, x0, state, actuation, costs, dt, T, inverse, terminal_dt=None, unactuated=()):
    """`crocoddyl_problem` solved by FDDP (forward) or Intro (inverse dynamics) from
    Crocoddyl's default guess with its default budget; the Outcome."""
    problem = crocoddyl_problem(croc, x0, state, actuation, costs, dt, T, inverse, terminal_dt)
    solver = (croc.SolverIntro if inverse else croc.SolverFDDP)(problem)
    converged, cpu = cpu_timed(solver.solve, [], [], MAX_ITER)
    xs, us = np.array(solver.xs), np.array(solver.us)  # copies (see crocoddyl_outcome)
    viol = _torque_violation(state.pinocchio, xs, us, unactuated) if inverse else 0.0
    return crocoddyl_outcome(solver, converged, cpu, viol)


def _crocoddyl_effort(croc, state, actuation, nu, inverse):
    """Crocoddyl's control regularization: the controls, or the joint effort (invdyn; its
    defaults uref = 0, fwddyn = False are what the examples give)."""
    if inverse:
        return croc.CostModelResidual(state, croc.ResidualModelJointEffort(state, actuation, nu))
    return croc.CostModelResidual(state, croc.ResidualModelControl(state, nu))


def crocoddyl_kinova(inverse: bool, x0=None, solve=None, T: int = 100):
    """Crocoddyl's arm_manipulation_fwddyn / _invdyn (terminal knot dt 0, as there). solve:
    instead of _crocoddyl_solve, with its arguments (as for `crocoddyl_quadrotor`)."""
    croc = _crocoddyl()
    import example_robot_data
    model = example_robot_data.load("kinova").model
    state = croc.StateMultibody(model)
    actuation, nu = croc.ActuationModelFull(state), state.nv
    if x0 is None:
        x0 = np.concatenate([model.referenceConfigurations["arm_up"], np.zeros(model.nv)])
    placement = croc.ResidualModelFramePlacement(state, model.getFrameId(KINOVA_FRAME),
                                                 pin.SE3(np.eye(3), np.array(KINOVA_TARGET)), nu)
    goal = croc.CostModelResidual(state, placement)
    running, terminal = croc.CostModelSum(state, nu), croc.CostModelSum(state, nu)
    running.addCost("gripperPose", goal, 1.0)
    running.addCost("xReg", croc.CostModelResidual(state, croc.ResidualModelState(state, x0, nu)), 1e-1)
    running.addCost("uReg", _crocoddyl_effort(croc, state, actuation, nu, inverse), 1e-1)
    terminal.addCost("gripperPose", goal, 1e3)
    return (solve or _crocoddyl_solve)(croc, x0, state, actuation, (running, terminal), 1e-2, T, inverse,
                                       terminal_dt=0.0)


def crocoddyl_pendulum(inverse: bool, x0=None, solve=None, T: int = 100):
    """Crocoddyl's double_pendulum_fwddyn / _invdyn (crocoddyl.utils.pendulum's actuation
    and sin/cos cost); invdyn: its torque on joint 2 is the un-actuated row. solve: as for
    `crocoddyl_quadrotor`."""
    croc = _crocoddyl()
    import example_robot_data
    from crocoddyl.utils.pendulum import ActuationModelDoublePendulum, CostModelDoublePendulum
    state = croc.StateMultibody(example_robot_data.load("double_pendulum").model)
    actuation = ActuationModelDoublePendulum(state, actLink=1)
    nu = state.nv if inverse else actuation.nu
    goal = CostModelDoublePendulum(state, croc.ActivationModelWeightedQuad(PENDULUM_WEIGHTS), nu)
    effort = _crocoddyl_effort(croc, state, actuation, nu, inverse)
    running, terminal = croc.CostModelSum(state, nu), croc.CostModelSum(state, nu)
    running.addCost("uReg", effort, PENDULUM_W["uReg"])
    running.addCost("xGoal", goal, PENDULUM_W["xGoal"])
    terminal.addCost("xGoal", goal, PENDULUM_W["terminal"])
    x0 = PENDULUM_X0 if x0 is None else x0
    return (solve or _crocoddyl_solve)(croc, x0, state, actuation, (running, terminal), PENDULUM_DT, T, inverse,
                                       unactuated=(1,))


def crocoddyl_quadrotor(inverse: bool, x0=None, solve=None, T: int = 33):
    """Crocoddyl's quadrotor_fwddyn / _invdyn (hector, ActuationModelFloatingBaseThrusters);
    invdyn: the lateral forces (rows 0, 1) are the un-actuated rows. solve: instead of
    _crocoddyl_solve, with its arguments (quadrotor_ubound's box solve, pinddp.suite.box)."""
    croc = _crocoddyl()
    import example_robot_data
    robot = example_robot_data.load("hector")
    state = croc.StateMultibody(robot.model)
    spins = {"cw": croc.ThrusterType.CW, "ccw": croc.ThrusterType.CCW}
    rotors = [croc.Thruster(pin.SE3(np.eye(3), np.array(p, dtype=float)), CM / CF, spins[s]) for p, s in ROTORS]
    actuation = croc.ActuationModelFloatingBaseThrusters(state, rotors)
    nu = state.nv if inverse else actuation.nu
    weights = np.array([0.1] * 3 + [1000.0] * 3 + [1000.0] * state.nv)
    placement = croc.ResidualModelFramePlacement(state, robot.model.getFrameId(HECTOR_FRAME),
                                                 pin.SE3(np.eye(3), np.array(HECTOR_TARGET)), nu)
    goal = croc.CostModelResidual(state, placement)
    running, terminal = croc.CostModelSum(state, nu), croc.CostModelSum(state, nu)
    running.addCost("xReg", croc.CostModelResidual(state, croc.ActivationModelWeightedQuad(weights),
                                                   croc.ResidualModelState(state, state.zero(), nu)), 1e-6)
    running.addCost("uReg", _crocoddyl_effort(croc, state, actuation, nu, inverse), 1e-6)
    running.addCost("trackPose", goal, 1e-2)
    terminal.addCost("goalPose", goal, 3.0)
    x0 = np.concatenate([robot.q0, np.zeros(state.nv)]) if x0 is None else x0
    return (solve or _crocoddyl_solve)(croc, x0, state, actuation, (running, terminal), 3e-2, T, inverse,
                                       unactuated=(0, 1))


# name: (inverse, pinddp builder, Crocoddyl builder, pinddp's solver and options)
SPECS = {
    "arm_manipulation_fwddyn/reach": (False, kinova_problem, crocoddyl_kinova, {}),
    "arm_manipulation_invdyn/reach": (True, kinova_problem, crocoddyl_kinova, SOLVES["kinova_invdyn"]),
    "double_pendulum_fwddyn/swingup": (False, pendulum_problem, crocoddyl_pendulum, {}),
    "double_pendulum_invdyn/swingup": (True, pendulum_problem, crocoddyl_pendulum, SOLVES["pendulum_invdyn"]),
    "quadrotor_fwddyn/goal": (False, quadrotor_problem, crocoddyl_quadrotor, {}),
    "quadrotor_invdyn/goal": (True, quadrotor_problem, crocoddyl_quadrotor, SOLVES["quadrotor_invdyn"]),
}


def phase(name: str, T: int | None = None) -> Phase:
    """The phase `name` of SPECS; T: another horizon than the example's (short variants
    for the tests). Forward dynamics: FDDP on both sides; inverse dynamics: pinddp's FDDP
    (fully actuated) or AL (the un-actuated rows' equality) against Crocoddyl's Intro."""
    inverse, build, crocoddyl, solve = SPECS[name]
    horizon = {} if T is None else {"T": T}
    return Phase(name, _pinddp(functools.partial(build, inverse, **horizon), **solve),
                 functools.partial(crocoddyl, inverse, **horizon))


PHASES: list[Phase] = [phase(name) for name in SPECS]
