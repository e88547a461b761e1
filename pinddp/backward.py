"""The Riccati backward pass: one LQ step per knot, shared by every solver.

A pure function on arrays (the buffers are passed in, nothing is allocated per knot).
With the dynamics linearized as dx' = Fx dx + Fu du + f (f the gap of the next knot) and
the cost expanded to second order, the Q-function at knot t is

    Qx  = Lx  + Fx^T V'      Qu  = Lu  + Fu^T V'       V' = Vx' + Vxx' f   (gap-aware)
    Qxx = Lxx + Fx^T Vxx' Fx Qxu = Lxu + Fx^T Vxx' Fu  Quu = Luu + Fu^T Vxx' Fu

(+ the dynamics' second-order terms `Vx' . f''` when given). The policy du = k + K dx has
k = -Quu^-1 Qu, K = -Quu^-1 Qux (Quu + reg I factored by Cholesky), and the value
Vx = Qx + Qxu k, Vxx = Qxx + Qxu K (+ reg I), stored gap-aware as Vx + Vxx f (as
Crocoddyl's FDDP does), which is what the expected-improvement formulas use.
"""
from __future__ import annotations

import dataclasses

import numpy as np

try:  # LAPACK directly: ~3x less overhead than numpy.linalg on 7x7 (PERF_NOTES)
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy is optional
    _dposv = None

__all__ = ["RiccatiBuffers", "backward_pass", "cholesky_solve"]


def cholesky_solve(A: np.ndarray, B: np.ndarray):
    """Solve A X = B for symmetric positive definite A; returns X or None if A is not PD."""
    if _dposv is not None:
        _, X, info = _dposv(A, B, lower=0, overwrite_a=1, overwrite_b=0)
        return X if info == 0 else None
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return None
    return np.linalg.solve(L.T, np.linalg.solve(L, B))


@dataclasses.dataclass
class RiccatiBuffers:
    """Outputs of the backward pass for T knots.

    Vx (T+1, ndx), Vxx (T+1, ndx, ndx): gap-aware value expansion;
    Qu (T, nu), Quu (T, nu, nu) (regularized), k (T, nu), K (T, nu, ndx).
    """

    Vx: np.ndarray
    Vxx: np.ndarray
    Qu: np.ndarray
    Quu: np.ndarray
    k: np.ndarray
    K: np.ndarray

    @classmethod
    def allocate(cls, T: int, ndx: int, nu: int) -> "RiccatiBuffers":
        return cls(
            np.zeros((T + 1, ndx)), np.zeros((T + 1, ndx, ndx)), np.zeros((T, nu)),
            np.zeros((T, nu, nu)), np.zeros((T, nu)), np.zeros((T, nu, ndx)),
        )


def backward_pass(Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, fs, reg: float, out: RiccatiBuffers,
                  second_order=None) -> int:
    """Run the Riccati recursion from the terminal knot T down to 0.

    Fx (T, ndx, ndx), Fu (T, ndx, nu); Lx (T+1, ndx) and Lxx (T+1, ndx, ndx) include the
    terminal knot; Lu (T, nu), Lxu (T, ndx, nu), Luu (T, nu, nu); fs (T+1, ndx) the gaps
    (zeros for a feasible trajectory); reg >= 0 added to Quu and Vxx diagonals;
    second_order: None or a callable (t, lam) -> (Hxx, Hxu, Huu), the contraction of the
    next value gradient `lam` with the Hessian of the discrete dynamics at knot t.

    Returns -1 on success, else the knot t at which Quu + reg I was not positive definite
    or a non-finite value appeared.
    """
    T, ndx = Fx.shape[0], Fx.shape[1]
    nu = Fu.shape[2]
    Vx, Vxx, Qu_out, Quu_out, k, K = out.Vx, out.Vxx, out.Qu, out.Quu, out.k, out.K
    diag_x = np.arange(ndx)
    diag_u = np.arange(nu)
    rhs = np.empty((nu, ndx + 1))  # [Qux | Qu]
    Vxx[T] = Lxx[T]
    Vxx[T][diag_x, diag_x] += reg
    np.add(Lx[T], Vxx[T] @ fs[T], out=Vx[T])
    for t in range(T - 1, -1, -1):
        A, B = Fx[t], Fu[t]
        vxx, vx = Vxx[t + 1], Vx[t + 1]
        AtV = A.T @ vxx
        BtV = B.T @ vxx
        Qx = Lx[t] + A.T @ vx
        Qu = np.add(Lu[t], B.T @ vx, out=Qu_out[t])
        Qxx = Lxx[t] + AtV @ A
        Qxu = Lxu[t] + AtV @ B
        Quu = np.add(Luu[t], BtV @ B, out=Quu_out[t])
        if second_order is not None:
            Hxx, Hxu, Huu = second_order(t, vx)
            Qxx += Hxx
            Qxu += Hxu
            Quu += Huu
        Quu[diag_u, diag_u] += reg
        rhs[:, :ndx] = Qxu.T
        rhs[:, ndx] = Qu
        sol = cholesky_solve(Quu.copy(), rhs)
        if sol is None or not np.isfinite(sol).all():
            return t
        np.negative(sol[:, :ndx], out=K[t])
        np.negative(sol[:, ndx], out=k[t])
        # V = Q + Qxu [K | k]; symmetrize Vxx against round-off
        vxx_t = Vxx[t]
        np.add(Qxx, Qxu @ K[t], out=vxx_t)
        vxx_t += vxx_t.T
        vxx_t *= 0.5
        vxx_t[diag_x, diag_x] += reg
        np.add(Qx, Qxu @ k[t], out=Vx[t])
        Vx[t] += vxx_t @ fs[t]
    if not (np.isfinite(Vx[0]).all() and np.isfinite(Vxx[0]).all()):
        return 0
    return -1
