"""Shared helpers of the core-layer tests (test_state ... test_solvers): robots loaded
once per session, manifold finite differences, problem builders.

Not a test module (no test_ prefix); imported by name since tests/ is on sys.path.
"""
from __future__ import annotations

import functools

import example_robot_data
import numpy as np
import pinocchio as pin

import pinddp
from pinddp import (ActionModel, ControlGravityResidual, ControlResidual, CostSum, ForwardDynamics,
                    FramePlacementResidual, FrameRotationResidual, FrameTranslationResidual,
                    FrameVelocityResidual, InverseDynamics, ShootingProblem, StateMultibody,
                    StateResidual)

PANDA_FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]
# robot name -> (load_robot kwargs, end-effector frame)
ROBOTS = {
    "talos_arm": ({}, "gripper_left_joint"),
    "panda": ({"locked_joints": PANDA_FINGERS}, "panda_hand_tcp"),
    "kinova": ({}, "j2s6s200_end_effector"),
    "ur5": ({}, "tool0"),
}
# Crocoddyl's arm-manipulation example (talos_arm)
ARM_Q0 = np.array([0.173046, 1.0, -0.52366, 0, 0, 0.1, -0.005])
ARM_FRAME = "gripper_left_joint"
ARM_TARGET = np.array([0.0, 0.0, 0.4])


@functools.lru_cache(maxsize=None)
def robot(name: str) -> pinddp.Robot:
    kwargs, _ = ROBOTS[name]
    return pinddp.load_robot(name, **kwargs)


def ee_frame(name: str) -> int:
    r = robot(name)
    frame = ROBOTS[name][1]
    if not r.model.existFrame(frame):  # fall back to the last frame of the chain
        return r.model.nframes - 1
    return r.model.getFrameId(frame)


@functools.lru_cache(maxsize=None)
def humanoid_model() -> pin.Model:
    """A free-flyer model (nq = nv + 1): the non-vector-space path."""
    return pin.buildSampleModelHumanoid()


def random_states(state: StateMultibody, N: int, rng, vscale: float = 1.0) -> np.ndarray:
    pin.seed(int(rng.integers(2**31)))  # pin.randomConfiguration draws from Pinocchio's own generator
    X = np.stack([state.rand(rng) for _ in range(N)])
    X[:, state.nq:] *= vscale
    return X


def state_diff(state, X0, X1):
    """x1 (-) x0 for stacks, by pin.difference except on unbounded revolute joints
    (nq 2, nv 1), where atan2 is used: Pinocchio 4.0.0 returns exactly 0 there when
    cos(q1 - q0) rounds to 1 + 1ulp, i.e. for differences below ~1e-8 rad, which ruins
    finite differences."""
    model = state.model
    X0, X1 = np.atleast_2d(X0), np.atleast_2d(X1)
    D = np.asarray(state.diff(X0, X1), dtype=float).reshape(X1.shape[0], state.ndx).copy()
    for j in model.joints[1:]:
        if j.nq == 2 and j.nv == 1:
            c0, s0 = X0[:, j.idx_q], X0[:, j.idx_q + 1]
            c1, s1 = X1[:, j.idx_q], X1[:, j.idx_q + 1]
            D[:, j.idx_v] = np.arctan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
    return D


def fd_jacobian(fun, state, X, eps: float = 1e-6, U=None, wrt: str = "x", out_state=None):
    """Central differences of fun over N knots: (N, m, ndx) for wrt="x" (perturbing
    through state.integrate), (N, m, nu) for wrt="u". fun(X, U) -> (N, m), or states
    (N, nx) of `out_state` (then differences are taken with out_state.diff at the nominal)."""
    N = X.shape[0]
    n = state.ndx if wrt == "x" else U.shape[1]
    y0 = np.array(fun(X, U), copy=True)
    cols = []
    for j in range(n):
        if wrt == "x":
            e = np.zeros(state.ndx)
            e[j] = eps
            Xp, Xm, Up, Um = state.integrate(X, e), state.integrate(X, -e), U, U
        else:
            Up, Um = U.copy(), U.copy()
            Up[:, j] += eps
            Um[:, j] -= eps
            Xp = Xm = X
        yp = np.array(fun(Xp, Up), copy=True)
        ym = np.array(fun(Xm, Um), copy=True)
        if out_state is not None:
            cols.append((state_diff(out_state, y0, yp) - state_diff(out_state, y0, ym)) / (2 * eps))
        else:
            cols.append((yp - ym) / (2 * eps))
    return np.stack(cols, axis=-1).reshape(N, -1, n)


def assert_jacobian(J, J_fd, rtol: float = 1e-5, what: str = ""):
    """||J - J_fd|| <= rtol ||J|| (Frobenius, knot by knot), with a floor for tiny J."""
    J, J_fd = np.asarray(J), np.asarray(J_fd)
    assert J.shape == J_fd.shape, (what, J.shape, J_fd.shape)
    for t in range(J.shape[0]):
        err = np.linalg.norm(J[t] - J_fd[t])
        scale = max(np.linalg.norm(J[t]), 1e-8)
        assert err <= rtol * scale, f"{what} knot {t}: |J - J_fd| = {err:.3e}, |J| = {scale:.3e}"


def all_residuals(state, nu, fid, rng, with_control=True, dynamics="forward"):
    """One residual of every kind (references random but moderate)."""
    R = pin.exp3(rng.uniform(-0.5, 0.5, 3))
    res = {
        "placement": FramePlacementResidual(state, nu, fid, rng.uniform(-0.3, 0.3, 3) + [0.3, 0, 0.4], R),
        "translation": FrameTranslationResidual(state, nu, fid, rng.uniform(-0.3, 0.3, 3)),
        "rotation": FrameRotationResidual(state, nu, fid, R),
        "velocity": FrameVelocityResidual(state, nu, fid, rng.uniform(-1, 1, 6)),
        "state": StateResidual(state, nu, state.rand(rng)),
    }
    if with_control:
        res["control"] = ControlResidual(state, nu, rng.uniform(-1, 1, nu))
        if nu == state.nv and dynamics == "forward":  # u compared with torques: forward dynamics only
            res["gravity"] = ControlGravityResidual(state, nu)
    return res


def arm_problem(T: int = 100, dt: float = 0.01, integrator: str = "euler", dynamics: str = "forward"):
    """Crocoddyl's arm-manipulation problem on talos_arm (tests/test_solvers.py brief)."""
    model = robot("talos_arm").model
    st = StateMultibody(model)
    dyn = ForwardDynamics(st) if dynamics == "forward" else InverseDynamics(st)
    x0 = np.concatenate([ARM_Q0, np.zeros(model.nv)])
    fid = model.getFrameId(ARM_FRAME)
    rc, tc = CostSum(st, dyn.nu), CostSum(st, dyn.nu)
    rc.add("goal", FramePlacementResidual(st, dyn.nu, fid, ARM_TARGET), 1.0)
    rc.add("xreg", StateResidual(st, dyn.nu, x0), 1e-1)
    rc.add("ureg", ControlResidual(st, dyn.nu), 1e-1)
    tc.add("goal", FramePlacementResidual(st, dyn.nu, fid, ARM_TARGET), 1e3)
    running = ActionModel(dyn, rc, dt, integrator)
    terminal = ActionModel(dyn, tc, terminal=True)
    return ShootingProblem(x0, running, terminal, T)


ARM_COSTS_SPEC = [  # the same problem in the task-file format of pinddp.bench.oracle
    {"kind": "frame_placement", "frame": ARM_FRAME, "translation": list(ARM_TARGET),
     "rotation": np.eye(3).tolist(), "weight": 1.0, "terminal_weight": 1e3},
    {"kind": "state", "weight": 1e-1},
    {"kind": "control", "weight": 1e-1},
]


def random_torques(state: StateMultibody, X, rng, ascale: float = 1.0) -> np.ndarray:
    """Torques giving moderate accelerations: RNEA(q, v, a) with a ~ N(0, ascale^2)
    (raw random torques make kinova's light wrist accelerate at 1e5 rad/s^2)."""
    m, d = state.model, state.model.createData()
    return np.stack([pin.rnea(m, d, x[: state.nq], x[state.nq:], ascale * rng.standard_normal(state.nv))
                     for x in X])


def direct_next(model, x, u, dt, integrator, inverse=False):
    """x+ with Pinocchio only: v+ = v + dt a, q+ = q (+) dt v+ (Euler), or classic RK4
    with every stage increment applied at x."""
    data = model.createData()
    nq = model.nq

    def k(y):
        q, v = y[:nq], y[nq:]
        a = u if inverse else pin.aba(model, data, q, v, u)
        return np.concatenate([v, a])

    def plus(y, d):
        return np.concatenate([pin.integrate(model, y[:nq], d[: model.nv]), y[nq:] + d[model.nv:]])

    if integrator == "euler":
        a = k(x)[model.nv:]
        vn = x[nq:] + dt * a
        return np.concatenate([pin.integrate(model, x[:nq], dt * vn), vn])
    k1 = k(x)
    k2 = k(plus(x, 0.5 * dt * k1))
    k3 = k(plus(x, 0.5 * dt * k2))
    k4 = k(plus(x, dt * k3))
    return plus(x, dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))


# -- legged robots --------------------------------------------------------------------------
ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
TALOS_FEET = ("left_sole_link", "right_sole_link")


@functools.lru_cache(maxsize=None)
def _legged_state(name: str) -> StateMultibody:
    return StateMultibody(example_robot_data.load(name).model)


def legged(name: str, reference: str):
    """(StateMultibody (loaded once), a fresh copy of its reference configuration)."""
    state = _legged_state(name)
    return state, state.model.referenceConfigurations[reference].copy()


def fd_cost_hessians(am, X, U):
    """Lxx and Luu blocks by finite differences of the action model's analytic gradient
    [Lx Lu] (N, ndx + nu): (d/dx, d/du), each (N, ndx + nu, ndx | nu)."""
    st = am.state

    def grad(x, u):
        dd = am.create_data(X.shape[0])
        am.calc_diff(dd, x, u)
        return np.concatenate([dd.Lx, dd.Lu], axis=1)

    return fd_jacobian(grad, st, X, U=U), fd_jacobian(grad, st, X, U=U, wrt="u")
