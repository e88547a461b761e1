"""The humanoid problems of the example suite: Talos (half_sitting, 6D sole contacts) reaching
with its left gripper, pinddp's versions of Crocoddyl 3.2.1's humanoid_manipulation.py,
humanoid_manipulation_ubound.py and humanoid_taichi.py (docs/suite.md).

Every problem has the same costs (weights as the examples give them; a = |r|^2_w / 2):

- `gripperPose` 1e2: the log6 error of the frame gripper_left_joint to (0.4, 0, 1.2) [m],
  identity rotation, weights (1 x3, 1e-4 x3)^2 (the position matters, barely the rotation);
- `stateReg` 1e-3: x (-) x0 weighted (0 x3, 10 x3, 0.01 x(nv-6), 10 x nv)^2 (terminal: the
  velocities 100);
- `ctrlReg` 1e-4: |u|^2 / 2 (running knots);
- `limitCost` 1e3: a quadratic barrier on x (-) x0 whose joint-position rows have the URDF
  position limits as their bounds. As in the examples the bounds apply to q - q0, not to q
  (Crocoddyl's ResidualModelState with reference x0): kept as written, the problem is theirs.

Dynamics: contact forward dynamics on both soles (Contact6D, Kp = 0; Kd = 0 for the
manipulation problems, 40 for the tai chi), symplectic Euler at dt = 0.05 s. Crocoddyl's
examples express the contact wrenches in the LOCAL frame, pinddp's in world axes: the
accelerations are the same and no cost reads the forces. The examples start from
xs = [x0] * (T+1) and the quasi-static controls (pinddp's default guess too).

- humanoid_manipulation/reach: T = 60, FDDP, initial regularization 0.1, 500 iterations.
- humanoid_manipulation_ubound/reach: the same problem with the torques bounded by the
  URDF effort limits: Crocoddyl's BoxFDDP (init reg 1e-9, its default th_stop 5e-5)
  clamps the controls to them; pinddp holds them as hard inequalities (TorqueLimits on u,
  the AL around FDDP, pinddp.suite.box's convention: the same th_stop and budget 500).
- humanoid_taichi/taichi: one problem of 3 x 40 knots solved once by BoxFDDP (th_stop 1e-7,
  init reg 1e-9; torque bounds as above): 40 knots on both feet, then the left foot lifts
  (right sole only) and tracks the placement (0, 0.4, 0) (weights (1, 1, 0.1, 1 x3)^2,
  1e1), then (0.3, 0.15, 0.35); the terminal knot on the right sole. The three "phases"
  of the example are segments of this one problem, not successive solves, so the suite
  reports one phase.
"""
from __future__ import annotations

import dataclasses
import functools
import sys

import numpy as np
import pinocchio as pin

from ..core.action import ActionModel
from ..core.activations import QuadraticBarrier, WeightedQuadratic
from ..bench.timing import single_threaded
from ..core.costs import CostSum
from ..core.problem import ShootingProblem
from ..multibody.contacts import Contact6D, ContactDynamics
from ..multibody.dynamics import Actuation
from ..multibody.limits import TorqueLimits
from ..multibody.residuals import ControlResidual, FramePlacementResidual, StateResidual
from ..multibody.robots import Robot, load_robot
from ..multibody.state import StateMultibody
from ..solvers import SOLVERS
from .box import BoxSolve, solve_crocoddyl
from .case import Outcome, Phase, cpu_timed, crocoddyl_outcome, pinddp_outcome

__all__ = ["PHASES", "SETTINGS", "Talos", "CrocoddylTalos", "manipulation_problem", "taichi_problem",
           "pinddp_problem", "pinddp_result", "pinddp_solve", "crocoddyl_problem", "crocoddyl_solve"]

DT = 5e-2  # [s]
HAND, LEFT, RIGHT = "gripper_left_joint", "left_sole_link", "right_sole_link"
TARGET = np.array([0.4, 0.0, 1.2])  # the gripper's target position [m]
HAND_WEIGHTS = np.array([1.0] * 3 + [1e-4] * 3) ** 2
FOOT_WEIGHTS = np.array([1.0, 1.0, 0.1] + [1.0] * 3) ** 2
FOOT_TARGETS = (np.array([0.0, 0.4, 0.0]), np.array([0.3, 0.15, 0.35]))  # the tai chi's left foot [m]
WEIGHTS = {"gripperPose": 1e2, "footPose": 1e1, "stateReg": 1e-3, "ctrlReg": 1e-4, "limitCost": 1e3}


def state_weights(nv: int, velocity: float) -> np.ndarray:
    """The stateReg weights (2 nv,): base position free, base orientation 10, joints 0.01,
    velocities `velocity`, squared."""
    return np.array([0.0] * 3 + [10.0] * 3 + [0.01] * (nv - 6) + [velocity] * nv) ** 2


def limit_bounds(model) -> tuple[np.ndarray, np.ndarray]:
    """The limitCost barrier's bounds on x (-) x0 (2 nv,): the URDF position limits on the
    joint rows, none on the base and the velocities (the examples' +-float max)."""
    big = sys.float_info.max
    nv = model.nv
    lower = np.r_[np.full(6, -big), model.lowerPositionLimit[7:], np.full(nv, -big)]
    upper = np.r_[np.full(6, big), model.upperPositionLimit[7:], np.full(nv, big)]
    return lower, upper


@dataclasses.dataclass(frozen=True)
class Talos:
    """Talos as the examples load it: the robot, its state, floating-base actuation, x0 at
    half_sitting with zero velocity (nx,), and the frame ids of the gripper and soles."""

    robot: Robot
    state: StateMultibody
    actuation: Actuation
    x0: np.ndarray
    hand: int
    left: int
    right: int

    @classmethod
    def load(cls) -> "Talos":
        robot = load_robot("talos")
        state = StateMultibody(robot.model)
        q0 = robot.reference_configurations["half_sitting"]
        x0 = np.r_[q0, np.zeros(state.nv)]
        ids = [robot.frame_id(f) for f in (HAND, LEFT, RIGHT)]
        return cls(robot, state, Actuation.floating_base(state), x0, *ids)

    def dynamics(self, feet, kd: float) -> ContactDynamics:
        """Contact dynamics on the soles `feet` (frame names), Kp = 0, Kd = kd [1/s]; the
        references are the soles' placements at x0 (with Kp = 0 they do not matter)."""
        q0 = self.x0[: self.state.nq]
        contacts = [Contact6D(self.state, f, (0.0, kd), q=q0) for f in feet]
        return ContactDynamics(self.state, self.actuation, contacts)

    def costs(self, terminal: bool = False, foot_target=None) -> CostSum:
        """The shared costs of a knot (module docstring), plus footPose to foot_target (3,)."""
        state, nu = self.state, self.actuation.nu
        costs = CostSum(state, nu)
        costs.add("gripperPose", FramePlacementResidual(state, nu, self.hand, TARGET), WEIGHTS["gripperPose"],
                  activation=WeightedQuadratic(HAND_WEIGHTS))
        if foot_target is not None:
            costs.add("footPose", FramePlacementResidual(state, nu, self.left, foot_target), WEIGHTS["footPose"],
                      activation=WeightedQuadratic(FOOT_WEIGHTS))
        costs.add("stateReg", StateResidual(state, nu, self.x0), WEIGHTS["stateReg"],
                  activation=WeightedQuadratic(state_weights(state.nv, 100.0 if terminal else 10.0)))
        if not terminal:
            costs.add("ctrlReg", ControlResidual(state, nu), WEIGHTS["ctrlReg"])
        costs.add("limitCost", StateResidual(state, nu, self.x0), WEIGHTS["limitCost"],
                  activation=QuadraticBarrier(*limit_bounds(state.model)))
        return costs

    def knot(self, dyn, torque_limits: bool, terminal: bool = False, foot_target=None) -> ActionModel:
        """One knot's model; torque_limits: the URDF effort limits on u as hard bounds."""
        limits = (TorqueLimits(self.state, dyn),) if torque_limits and not terminal else ()
        costs = self.costs(terminal, foot_target)
        if terminal:
            return ActionModel(dyn, costs, terminal=True)
        return ActionModel(dyn, costs, dt=DT, integrator="euler", constraints=limits)


def manipulation_problem(talos: Talos, T: int = 60, torque_limits: bool = False, x0=None) -> ShootingProblem:
    """humanoid_manipulation(_ubound): T knots on both soles (Kd = 0) reaching the target,
    from x0 (nx,) (default talos.x0)."""
    dyn = talos.dynamics((LEFT, RIGHT), 0.0)
    start = talos.x0 if x0 is None else x0
    return ShootingProblem(start, talos.knot(dyn, torque_limits), talos.knot(dyn, False, terminal=True), T=T)


def taichi_problem(talos: Talos, T: int = 40, x0=None) -> ShootingProblem:
    """humanoid_taichi: T knots on both soles, then T with the left foot to each of
    FOOT_TARGETS on the right sole (Kd = 40), torque-bounded; terminal on the right sole."""
    both, right = talos.dynamics((LEFT, RIGHT), 40.0), talos.dynamics((RIGHT,), 40.0)
    running = [talos.knot(both, True)] * T
    for target in FOOT_TARGETS:
        running += [talos.knot(right, True, foot_target=target)] * T
    start = talos.x0 if x0 is None else x0
    return ShootingProblem(start, running, talos.knot(right, False, terminal=True))


# -- the two sides' solves ----------------------------------------------------------------
# problem: (T knots per segment, torque-bounded, how the example solves: its solver, maxiter
# 500, th_stop (BoxFDDP's default 5e-5 where the example sets none), init reg; pinddp stops
# on the same th_stop, its AL with the ALOptions given here)
SETTINGS = {"manipulation": (60, False, BoxSolve("SolverFDDP", 500, th_stop=1e-9, reg_init=0.1), {}),
            "ubound": (60, True, BoxSolve("SolverBoxFDDP", 500, reg_init=1e-9), {}),
            # mu_init 100: the default 10 lets the first round's torques overshoot the bounds far
            # (3 rounds, 108 inner iterations, cost 3.1e-8 above BoxFDDP's); 100: 76 iterations, at
            # 1.6e-9 below it (1000: 96)
            "taichi": (40, True, BoxSolve("SolverBoxFDDP", 500, th_stop=1e-7, reg_init=1e-9), {"mu_init": 100.0})}


def pinddp_problem(problem: str, x0=None, T: int | None = None) -> ShootingProblem:
    """pinddp's ShootingProblem of `problem` (a SETTINGS key) from x0 (default
    half_sitting at rest) with T knots per segment (default the example's)."""
    T_default, bounded = SETTINGS[problem][:2]
    talos, T = Talos.load(), T_default if T is None else T
    if problem == "taichi":
        return taichi_problem(talos, T, x0)
    return manipulation_problem(talos, T, bounded, x0)


def pinddp_result(problem: str, x0=None, T: int | None = None):
    """(SolverResult, solve CPU [s], the ShootingProblem) of pinddp's solve: FDDP, or with
    the torque bounds the AL around FDDP, from the examples' guess (x0 everywhere,
    quasi-static controls)."""
    _, bounded, how, al_options = SETTINGS[problem]
    shooting = pinddp_problem(problem, x0, T)
    if bounded:
        solver = SOLVERS["al"](shooting, **how.pinddp_options(), **al_options)
    else:
        solver = SOLVERS["fddp"](shooting, max_iter=how.max_iter, th_stop=how.th_stop, reg_init=how.reg_init)
    xs, us = shooting.initial_guess()
    return (*cpu_timed(solver.solve, xs, us), shooting)


def pinddp_solve(problem: str, x0=None, T: int | None = None) -> Outcome:
    """The Outcome of pinddp_result."""
    return pinddp_outcome(*pinddp_result(problem, x0, T))


def crocoddyl_problem(problem: str, x0=None, T: int | None = None):
    """Crocoddyl's ShootingProblem of `problem`, single-threaded like pinddp (its OpenMP
    threads oversubscribe a loaded machine and their spinning counts as CPU time)."""
    T_default = SETTINGS[problem][0]
    croc, T = CrocoddylTalos(Talos.load()), T_default if T is None else T
    shooting = croc.taichi(T, x0) if problem == "taichi" else croc.manipulation(T, x0)
    single_threaded(shooting)
    return shooting


def crocoddyl_solve(problem: str, x0=None, T: int | None = None) -> Outcome:
    """Crocoddyl's solve as its example does it from its guess: SolverFDDP, or SolverBoxFDDP
    on the contact dynamics' control bounds (+-effortLimit; max_violation: the largest
    excess of its controls over them; 0 for FDDP: no hard bounds)."""
    _, bounded, how, _ = SETTINGS[problem]
    shooting = crocoddyl_problem(problem, x0, T)
    xs = [shooting.x0] * (shooting.T + 1)
    us = shooting.quasiStatic([shooting.x0] * shooting.T)
    if bounded:
        return solve_crocoddyl(shooting, how, xs, us)
    import crocoddyl  # after pinocchio (module level)

    solver = crocoddyl.SolverFDDP(shooting)
    solver.th_stop = how.th_stop
    converged, cpu = cpu_timed(solver.solve, xs, us, how.max_iter, False, how.reg_init)
    return crocoddyl_outcome(solver, converged, cpu)


class CrocoddylTalos:
    """Crocoddyl's models of the same problems, built with Crocoddyl's API (imported here:
    crocoddyl is the `bench` extra) on the same robot model."""

    def __init__(self, talos: Talos):
        import crocoddyl  # pinocchio is imported first (module level)

        self.crocoddyl, self.talos = crocoddyl, talos
        self.state = crocoddyl.StateMultibody(talos.robot.model)
        self.actuation = crocoddyl.ActuationModelFloatingBase(self.state)
        self.nu = self.actuation.nu

    def residual_cost(self, residual, weights=None):
        """A CostModelResidual, weighted-quadratic when weights (nr,) are given."""
        cr = self.crocoddyl
        if weights is None:
            return cr.CostModelResidual(self.state, residual)
        return cr.CostModelResidual(self.state, cr.ActivationModelWeightedQuad(weights), residual)

    def placement_cost(self, frame: int, translation, weights):
        residual = self.crocoddyl.ResidualModelFramePlacement(
            self.state, frame, pin.SE3(np.eye(3), np.asarray(translation, dtype=float)), self.nu)
        return self.residual_cost(residual, weights)

    def costs(self, terminal: bool = False, foot_target=None):
        """The CostModelSum of a knot: the costs of Talos.costs, in the same order."""
        cr, state, nu, x0 = self.crocoddyl, self.state, self.nu, self.talos.x0
        costs = cr.CostModelSum(state, nu)
        costs.addCost("gripperPose", self.placement_cost(self.talos.hand, TARGET, HAND_WEIGHTS),
                      WEIGHTS["gripperPose"])
        if foot_target is not None:
            costs.addCost("footPose", self.placement_cost(self.talos.left, foot_target, FOOT_WEIGHTS),
                          WEIGHTS["footPose"])
        costs.addCost("stateReg", self.residual_cost(cr.ResidualModelState(state, x0, nu),
                                                     state_weights(state.nv, 100.0 if terminal else 10.0)),
                      WEIGHTS["stateReg"])
        if not terminal:
            costs.addCost("ctrlReg", self.residual_cost(cr.ResidualModelControl(state, nu)), WEIGHTS["ctrlReg"])
        barrier = cr.ActivationModelQuadraticBarrier(cr.ActivationBounds(*limit_bounds(self.talos.state.model), 1.0))
        costs.addCost("limitCost", cr.CostModelResidual(state, barrier, cr.ResidualModelState(state, x0, nu)),
                      WEIGHTS["limitCost"])
        return costs

    def knot(self, feet, kd: float, dt: float, costs):
        """IntegratedActionModelEuler of the contact forward dynamics on the soles `feet`
        (ContactModel6D, LOCAL, gains (0, kd))."""
        cr = self.crocoddyl
        contacts = cr.ContactModelMultiple(self.state, self.nu)
        for foot in feet:
            frame = self.talos.robot.frame_id(foot)
            contacts.addContact(f"{foot}_contact", cr.ContactModel6D(
                self.state, frame, pin.SE3.Identity(), pin.LOCAL, self.nu, np.array([0.0, kd])))
        dam = cr.DifferentialActionModelContactFwdDynamics(self.state, self.actuation, contacts, costs)
        return cr.IntegratedActionModelEuler(dam, dt)

    def manipulation(self, T: int, x0=None):
        feet = (LEFT, RIGHT)
        running = self.knot(feet, 0.0, DT, self.costs())
        terminal = self.knot(feet, 0.0, 0.0, self.costs(terminal=True))
        return self.crocoddyl.ShootingProblem(self.talos.x0 if x0 is None else x0, [running] * T, terminal)

    def taichi(self, T: int, x0=None):
        running = [self.knot((LEFT, RIGHT), 40.0, DT, self.costs())] * T
        for target in FOOT_TARGETS:
            running += [self.knot((RIGHT,), 40.0, DT, self.costs(foot_target=target))] * T
        terminal = self.knot((RIGHT,), 40.0, 0.0, self.costs(terminal=True))
        return self.crocoddyl.ShootingProblem(self.talos.x0 if x0 is None else x0, running, terminal)


PHASES = [
    Phase("humanoid_manipulation/reach", functools.partial(pinddp_solve, "manipulation"),
          functools.partial(crocoddyl_solve, "manipulation")),
    Phase("humanoid_manipulation_ubound/reach", functools.partial(pinddp_solve, "ubound"),
          functools.partial(crocoddyl_solve, "ubound"), kind="box"),
    Phase("humanoid_taichi/taichi", functools.partial(pinddp_solve, "taichi"),
          functools.partial(crocoddyl_solve, "taichi"), kind="box"),
]
