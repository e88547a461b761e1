"""The residual interface r(x, u) over a stack of knots, and its Gauss-Newton terms.

A residual writes, for N knots, `r` (N, nr) and the Jacobian blocks `Rq`, `Rv`
(N, nr, nv) and `Ru` (N, nr, nu) (tangent space of x = (q, v)); a block the residual does
not depend on stays None. `request()` declares what the residual reads from the knot's
kinematics (`kin` in `calc(data, kin, X, U)`). The concrete residuals are in
pinddp.multibody.residuals.
"""
from __future__ import annotations

import numpy as np

from .linalg import vecmat
from .request import KinematicsRequest

__all__ = ["Residual", "ResidualData", "diagonals"]


def diagonals(A: np.ndarray) -> np.ndarray:
    """The diagonals of a stack of square matrices (N, n, n) as a writable strided view
    (a fancy-indexed += costs twice as much)."""
    n = A.shape[-1]
    if A.flags.c_contiguous:  # a reshape view (as_strided's Python set-up costs ~5 us)
        return A.reshape(A.shape[0], n * n)[:, ::n + 1]
    return np.lib.stride_tricks.as_strided(A, (A.shape[0], n), (A.strides[0], A.strides[1] + A.strides[2]))


class ResidualData:
    """r: (N, nr); Rq, Rv: (N, nr, nv) or None; Ru: (N, nr, nu) or None."""

    def __init__(self, residual: "Residual", N: int):
        nr, nv, nu = residual.nr, residual.nv, residual.nu
        self.r = np.zeros((N, nr))
        self.Rq = np.zeros((N, nr, nv)) if residual.uses_q else None
        self.Rv = np.zeros((N, nr, nv)) if residual.uses_v else None
        self.Ru = np.zeros((N, nr, nu)) if residual.uses_u else None


class Residual:
    """Base: `calc` fills r, `calc_diff` fills r and the Jacobian blocks."""

    kind = ""
    uses_q = uses_v = uses_u = False
    # r depends on the knot's x and u alone, not on its kinematics or dynamics data: the
    # problem may evaluate it over the knots of several models at once (pinddp.core.shared)
    xu_only = False
    # the fields of the knot's dynamics data (kin.dynamics) r reads, and those its Jacobian
    # reads besides: the problem may evaluate it over the knots of several models with one
    # dynamics object at once, on those fields gathered (pinddp.core.shared); such a
    # residual's Gauss-Newton terms must add to the rows `L.rows` of L when L has them
    dynamics_fields: tuple = ()
    dynamics_jacobian_fields: tuple = ()

    def __init__(self, state, nu: int, nr: int):
        self.state, self.nu, self.nr, self.nv = state, nu, nr, state.nv

    def request(self) -> KinematicsRequest:
        return KinematicsRequest()

    def create_data(self, N: int) -> ResidualData:
        return ResidualData(self, N)

    def calc(self, data, kin, X, U):  # pragma: no cover - interface
        raise NotImplementedError

    def calc_diff(self, data, kin, X, U):  # pragma: no cover - interface
        raise NotImplementedError

    def add_gauss_newton(self, data, w: float, L):
        """L.Lx += w Rx^T r, L.Lxx += w Rx^T Rx (and the u blocks): the Gauss-Newton
        terms of w/2 |r|^2. Subclasses with identity Jacobians override it."""
        r = data.r
        nv = self.nv
        # transposes as contiguous copies: numpy's batched matmul on a transposed view
        # takes a slow loop (16 us against 4 for (100, 7, 6) @ (100, 6, 7))
        blocks = [(B, np.ascontiguousarray(B.transpose(0, 2, 1)), sl)
                  for B, sl in ((data.Rq, slice(0, nv)), (data.Rv, slice(nv, 2 * nv))) if B is not None]
        for B, _, sl in blocks:
            L.Lx[:, sl] += w * vecmat(r, B)
        for i, (_, Bti, si) in enumerate(blocks):
            for Bj, _, sj in blocks[i:]:
                H = np.matmul(Bti, Bj)
                H *= w
                L.Lxx[:, si, sj] += H
                if si != sj:
                    L.Lxx[:, sj, si] += H.transpose(0, 2, 1)
        if data.Ru is not None and L.Lu is not None:
            Ru = data.Ru
            L.Lu += w * vecmat(r, Ru)
            L.Luu += w * np.matmul(np.ascontiguousarray(Ru.transpose(0, 2, 1)), Ru)
            for _, Bt, sl in blocks:
                L.Lxu[:, sl, :] += w * np.matmul(Bt, Ru)

    def add_activation_gauss_newton(self, data, w: float, Ar: np.ndarray, Arr: np.ndarray, L):
        """L.Lx += w Rx^T Ar, L.Lxx += w Rx^T diag(Arr) Rx (and the u blocks): the Gauss-Newton
        terms of w a(r) for an activation with gradient Ar (N, nr) and diagonal Hessian Arr
        (N, nr) (pinddp.core.activations). add_gauss_newton is the case Ar = r, Arr = 1."""
        nv = self.nv
        g = w * Ar
        S = (w * Arr)[:, :, None]
        blocks = [(B, np.ascontiguousarray(B.transpose(0, 2, 1)), S * B, sl)
                  for B, sl in ((data.Rq, slice(0, nv)), (data.Rv, slice(nv, 2 * nv))) if B is not None]
        for B, _, _, sl in blocks:
            L.Lx[:, sl] += vecmat(g, B)
        for i, (_, Bti, _, si) in enumerate(blocks):
            for _, _, SBj, sj in blocks[i:]:
                H = np.matmul(Bti, SBj)
                L.Lxx[:, si, sj] += H
                if si != sj:
                    L.Lxx[:, sj, si] += H.transpose(0, 2, 1)
        if data.Ru is not None and L.Lu is not None:
            Ru = data.Ru
            SRu = S * Ru
            L.Lu += vecmat(g, Ru)
            L.Luu += np.matmul(np.ascontiguousarray(Ru.transpose(0, 2, 1)), SRu)
            for _, Bt, _, sl in blocks:
                L.Lxu[:, sl, :] += np.matmul(Bt, SRu)
