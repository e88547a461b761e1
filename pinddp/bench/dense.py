"""Dense references for small problems: the Newton step on the stacked controls, and the
same step computed the DDP way, so the two can be compared (docs/design.md section 4).

Both work on the LQ model of a `ShootingProblem` at a trajectory (xs, us): dynamics
linearized as dx[t+1] = Fx[t] dx[t] + Fu[t] du[t] + fs[t+1], dx[0] = fs[0] (fs the gaps,
zero for a rollout), and the cost expanded to second order with the problem's
(Gauss-Newton) derivatives Lx, Lu, Lxx, Lxu, Luu.

- `single_shooting_lq` eliminates the states: dX = G dU + c (sensitivities through
  Fx, Fu), and returns the dense gradient g and Hessian H of the cost in the stacked
  controls dU ((T nu,)).
- `newton_step` solves H dU = -g densely (numpy, O((T nu)^3): keep T nu small).
- `ddp_step` runs one Riccati backward pass (`pinddp.core.backward.backward_pass`) and the
  *linear* forward rollout du[t] = k[t] + K[t] dx[t], dx[t+1] = Fx dx + Fu du + fs[t+1].

At reg = 0 the two minimize the same strictly convex quadratic, so they agree to round-off.
With the exact Hessian of J(U) (`newton_step(..., hessian="exact")`) the dense step is
Newton's, which `ddp_step(..., second_order=True)` reproduces.

Used by tests/test_backward.py and examples/ddp_is_newton.py: keep the API stable.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.backward import RiccatiBuffers, backward_pass
from ..errors import InputError, SolverError

__all__ = ["DenseLQ", "single_shooting_lq", "exact_hessian", "newton_step", "ddp_step"]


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


def exact_hessian(problem, us, eps: float = 1e-4) -> np.ndarray:
    """(T nu, T nu) Hessian of J(U) = cost(rollout(U), U), by central differences of its
    exact gradient (the `g` of `single_shooting_lq` at a rollout)."""
    us = np.asarray(us, dtype=float)
    T, nu = us.shape
    H = np.zeros((T * nu, T * nu))
    for j in range(T * nu):
        dU = np.zeros(T * nu)
        dU[j] = eps
        up, um = us + dU.reshape(T, nu), us - dU.reshape(T, nu)
        gp = single_shooting_lq(problem, problem.rollout(up), up).g
        gm = single_shooting_lq(problem, problem.rollout(um), um).g
        H[:, j] = (gp - gm) / (2 * eps)
    return 0.5 * (H + H.T)


def newton_step(problem, xs, us, reg: float = 0.0, hessian: str = "gauss-newton") -> np.ndarray:
    """dU (T, nu) solving (H + reg I) dU = -g densely.

    hessian="gauss-newton": the problem's (Gauss-Newton) LQ model, any xs (gaps allowed);
    hessian="exact": the true Hessian of J(U) (`exact_hessian`, O(T nu) rollouts; xs must be
    the rollout of us) -- the step second-order DDP takes. The Gauss-Newton H must be
    positive definite (SolverError otherwise); the exact one is solved as it is.
    """
    lq = single_shooting_lq(problem, xs, us)
    n = lq.H.shape[0]
    if hessian == "exact":
        H = exact_hessian(problem, us) + float(reg) * np.eye(n)
        return np.linalg.solve(H, -lq.g).reshape(lq.T, lq.nu)
    if hessian != "gauss-newton":
        raise InputError(f"hessian must be 'gauss-newton' or 'exact', got {hessian!r}")
    H = lq.H + float(reg) * np.eye(n)
    try:
        L = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        raise SolverError(f"the dense Hessian (+ reg = {reg}) is not positive definite") from None
    dU = -np.linalg.solve(L.T, np.linalg.solve(L, lq.g))
    return dU.reshape(lq.T, lq.nu)


def ddp_step(problem, xs, us, reg: float = 0.0, return_states: bool = False, second_order: bool = False,
             costates: bool = False):
    """dU (T, nu) of one Riccati backward pass at `reg` and the linear forward rollout.

    second_order=True: the backward pass of second-order DDP (exact dynamics and cost
    Hessians, `pinddp.solvers.ddp.SecondOrderModel`; xs should be the rollout of us), the
    dynamics' curvature weighted by the value gradient Vx[t+1] as DDP does. costates=True
    weights it by the adjoint p[t+1] (p[T] = Lx[T], p[t] = Lx[t] + Fx[t]^T p[t+1]) instead:
    that backward pass factors the exact Hessian of J(U), so the step is Newton's
    (`newton_step(..., hessian="exact")`); DDP's differs from it by O(|dU|) terms.
    With return_states=True returns (dX (T+1, ndx), dU (T, nu)).
    """
    if not (np.isfinite(reg) and reg >= 0):
        raise InputError(f"reg must be a finite number >= 0, got {reg!r}")
    data, _ = _derivatives(problem, xs, us)
    T, ndx, nu = problem.T, problem.state.ndx, problem.nu
    R = RiccatiBuffers.allocate(T, ndx, nu)
    Lxx, Lxu, Luu, contraction = data.Lxx, data.Lxu, data.Luu, None
    if second_order:
        from ..solvers.ddp import SecondOrderModel

        so = SecondOrderModel(problem)
        so.compute(np.asarray(xs, dtype=float), np.asarray(us, dtype=float))
        Lxx, Lxu, Luu, contraction = so.Lxx, so.Lxu, so.Luu, so.contraction
        if costates:
            p = np.zeros((T + 1, ndx))
            p[T] = data.Lx[T]
            for t in range(T - 1, -1, -1):
                p[t] = data.Lx[t] + data.Fx[t].T @ p[t + 1]
            contraction = lambda t, _vx: so.contraction(t, p[t + 1])  # noqa: E731
    fail = backward_pass(data.Fx, data.Fu, data.Lx, data.Lu, Lxx, Lxu, Luu, data.fs, float(reg), R, contraction)
    if fail >= 0:
        raise SolverError(f"backward pass failed at knot {fail} (Quu + reg = {reg} not positive definite)")
    dX = np.zeros((T + 1, ndx))
    dU = np.zeros((T, nu))
    dX[0] = data.fs[0]
    for t in range(T):
        dU[t] = R.k[t] + R.K[t] @ dX[t]
        dX[t + 1] = data.Fx[t] @ dX[t] + data.Fu[t] @ dU[t] + data.fs[t + 1]
    return (dX, dU) if return_states else dU
