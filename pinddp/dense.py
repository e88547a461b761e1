"""Dense references for small problems: the Newton step on the stacked controls, and the
same step computed the DDP way, so the two can be compared (DESIGN section 4).

Both work on the LQ model of a `ShootingProblem` at a trajectory (xs, us): dynamics
linearized as dx[t+1] = Fx[t] dx[t] + Fu[t] du[t] + fs[t+1], dx[0] = fs[0] (fs the gaps,
zero for a rollout), and the cost expanded to second order with the problem's
(Gauss-Newton) derivatives Lx, Lu, Lxx, Lxu, Luu.

- `single_shooting_lq` eliminates the states: dX = G dU + c (sensitivities through
  Fx, Fu), and returns the dense gradient g and Hessian H of the cost in the stacked
  controls dU ((T nu,)).
- `newton_step` solves H dU = -g densely (numpy, O((T nu)^3): keep T nu small).
- `ddp_step` runs one Riccati backward pass (`pinddp.backward.backward_pass`) and the
  *linear* forward rollout du[t] = k[t] + K[t] dx[t], dx[t+1] = Fx dx + Fu du + fs[t+1].

At reg = 0 the two minimize the same strictly convex quadratic, so they agree to round-off.

Used by tests/test_backward.py and examples/ddp_is_newton.py: keep the API stable.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .backward import RiccatiBuffers, backward_pass
from .errors import InputError, SolverError

__all__ = ["DenseLQ", "single_shooting_lq", "newton_step", "ddp_step"]


@dataclasses.dataclass
class DenseLQ:
    """The single-shooting LQ model in the stacked controls dU = vec(du) ((T nu,)).

    H (T nu, T nu) Hessian and g (T nu,) gradient of the cost; G ((T+1) ndx, T nu) and
    c ((T+1) ndx,) give the state deviations dX = G dU + c; cost: the total cost at (xs, us).
    """

    H: np.ndarray
    g: np.ndarray
    G: np.ndarray
    c: np.ndarray
    cost: float
    T: int
    nu: int
    ndx: int


def _derivatives(problem, xs, us):
    xs, us = problem.check_trajectory(xs, us)
    data = problem.create_data()
    cost = problem.calc_diff(data, xs, us)
    return data, cost


def single_shooting_lq(problem, xs, us) -> DenseLQ:
    """Dense gradient and Gauss-Newton Hessian of the cost in the stacked controls.

    xs: (T+1, nx), us: (T, nu); xs need not be a rollout (the gaps enter c).
    """
    data, cost = _derivatives(problem, xs, us)
    T, ndx, nu = problem.T, problem.state.ndx, problem.nu
    nX, nU = (T + 1) * ndx, T * nu
    # sensitivities: dx[t] = G[t] dU + c[t]
    G = np.zeros((T + 1, ndx, nU))
    c = np.zeros((T + 1, ndx))
    c[0] = data.fs[0]
    for t in range(T):
        G[t + 1] = data.Fx[t] @ G[t]
        G[t + 1][:, t * nu:(t + 1) * nu] += data.Fu[t]
        c[t + 1] = data.Fx[t] @ c[t] + data.fs[t + 1]
    G = G.reshape(nX, nU)
    c = c.reshape(nX)
    # the block-diagonal cost model in (dX, dU)
    Wxx = np.zeros((nX, nX))
    Wxu = np.zeros((nX, nU))
    Wuu = np.zeros((nU, nU))
    for t in range(T + 1):
        sx = slice(t * ndx, (t + 1) * ndx)
        Wxx[sx, sx] = data.Lxx[t]
        if t < T:
            su = slice(t * nu, (t + 1) * nu)
            Wxu[sx, su] = data.Lxu[t]
            Wuu[su, su] = data.Luu[t]
    wx = data.Lx.reshape(nX)
    wu = data.Lu.reshape(nU)
    H = G.T @ Wxx @ G + G.T @ Wxu + Wxu.T @ G + Wuu
    H = 0.5 * (H + H.T)
    g = G.T @ (wx + Wxx @ c) + wu + Wxu.T @ c
    return DenseLQ(H, g, G, c, float(cost), T, nu, ndx)


def newton_step(problem, xs, us, reg: float = 0.0) -> np.ndarray:
    """dU (T, nu) minimizing the Gauss-Newton LQ model: (H + reg I) dU = -g, dense."""
    lq = single_shooting_lq(problem, xs, us)
    H = lq.H + float(reg) * np.eye(lq.H.shape[0])
    try:
        L = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        raise SolverError(f"the dense Hessian (+ reg = {reg}) is not positive definite") from None
    dU = -np.linalg.solve(L.T, np.linalg.solve(L, lq.g))
    return dU.reshape(lq.T, lq.nu)


def ddp_step(problem, xs, us, reg: float = 0.0, return_states: bool = False):
    """dU (T, nu) of one Riccati backward pass at `reg` and the linear forward rollout.

    With return_states=True returns (dX (T+1, ndx), dU (T, nu)).
    """
    if not (np.isfinite(reg) and reg >= 0):
        raise InputError(f"reg must be a finite number >= 0, got {reg!r}")
    data, _ = _derivatives(problem, xs, us)
    T, ndx, nu = problem.T, problem.state.ndx, problem.nu
    R = RiccatiBuffers.allocate(T, ndx, nu)
    fail = backward_pass(data.Fx, data.Fu, data.Lx, data.Lu, data.Lxx, data.Lxu, data.Luu,
                         data.fs, float(reg), R)
    if fail >= 0:
        raise SolverError(f"backward pass failed at knot {fail} (Quu + reg = {reg} not positive definite)")
    dX = np.zeros((T + 1, ndx))
    dU = np.zeros((T, nu))
    dX[0] = data.fs[0]
    for t in range(T):
        dU[t] = R.k[t] + R.K[t] @ dX[t]
        dX[t + 1] = data.Fx[t] @ dX[t] + data.Fu[t] @ dU[t] + data.fs[t + 1]
    return (dX, dU) if return_states else dU
