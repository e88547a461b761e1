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

from ..errors import InputError
from .linalg import cholesky_solve, dot, dposv, matvec

__all__ = ["RiccatiBuffers", "backward_pass"]

# 1/2 as a 0-d array: numpy 2 resolves a Python float operand's type on every call
# (about 0.3 us a call, the same product to the bit)
_HALF = np.array(0.5)


@dataclasses.dataclass
class RiccatiBuffers:
    """Outputs of the backward pass for T knots.

    Vx (T+1, ndx), Vxx (T+1, ndx, ndx): gap-aware value expansion;
    Qu (T, nu), Quu (T, nu, nu) (regularized), k (T, nu), K (T, nu, ndx).
    `ws` is the pass's stacked workspace (`_Workspace`); Vxx, Qu and Quu are views into
    it (no copies: each pass overwrites them, as it overwrites the others).
    symmetrize: set by the first pass whose plain recursion failed; later passes then
    symmetrize V from the start (a solver clears it when a solve starts).
    """

    Vx: np.ndarray
    Vxx: np.ndarray
    Qu: np.ndarray
    Quu: np.ndarray
    k: np.ndarray
    K: np.ndarray
    ws: object = dataclasses.field(default=None, repr=False, compare=False)
    symmetrize: bool = False

    @classmethod
    def allocate(cls, T: int, ndx: int, nu: int) -> "RiccatiBuffers":
        ws = _Workspace(T, ndx, nu)
        return cls(np.zeros((T + 1, ndx)), ws.V[:, :ndx, :ndx], ws.L[:, :nu, -1], ws.L[:, :nu, :nu],
                   np.zeros((T, nu)), np.zeros((T, nu, ndx)), ws)


class _Workspace:
    """Stacks in z = (du, dx, 1), nz = nu + ndx + 1, and per-knot views made once.

    F (T, ndx+1, nz) = [Fu Fx f'; 0 0 1]; L (T, nz, nz) the cost Hessian in z, which the
    recursion turns into the Q-function in place (Q = L + F^T V' F: one stack less to
    stream through the caches; a second recursion loads L again); V (T+1, ndx+1, ndx+1) =
    [Vxx vx; vx^T .];
    AX (T, nz, nu): AX[t].T = [Quu | Qux Qu], Fortran-ordered (f2py copies C-ordered
    arguments, which costs more than the solve itself) and filled by one copy; LAPACK
    factors its first block in place and overwrites the second, Xt (T, ndx+1, nu), with
    X[t].T = Quu^-1 [Qux Qu].
    """

    def __init__(self, T, ndx, nu):
        nz = nu + ndx + 1
        self.shape = (T, ndx, nu)
        self.F = np.zeros((T, ndx + 1, nz))
        self.F[:, ndx, nz - 1] = 1.0
        self.L = np.zeros((T, nz, nz))
        self.FtVF = np.zeros((nz, nz))  # F^T V' F, added to L
        self.V = np.zeros((T + 1, ndx + 1, ndx + 1))
        self.AX = np.zeros((T, nz, nu))
        self.Xt = self.AX[:, nu:, :]
        self.FtV = np.zeros((nz, ndx + 1))
        self.Vs = np.zeros((ndx + 1, ndx + 1))  # V + V^T, to symmetrize V
        self.QX = np.zeros((ndx + 1, ndx + 1))  # Q_xu X, of the Schur complement
        F, Q = self.F, self.L
        self.knots = [
            (F[t], F[t].T, Q[t], Q[t, :nu], Q[t, nu:, :nu], Q[t, nu:, nu:],
             self.V[t], self.V[t + 1], self.AX[t].T, self.AX[t, :nu].T, self.Xt[t].T)
            for t in range(T)
        ]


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

    Speed: a numpy call costs ~1 us whatever its size, so each knot is a handful of calls
    on augmented matrices and everything else is done on the stacks at once. In
    z = (du, dx, 1) the knot's model is dx' = F z with F = [Fu Fx f'; 0 0 1], the cost is
    z^T L z / 2 and the value (dx, 1)^T V (dx, 1) / 2 with V = [Vxx vx; vx^T .]. Then
    Q = L + F^T V' F holds every Q block (the gap term Vxx' f' of Qx, Qu comes out of
    the product) and the Schur complement V = Q_xx - Q_xu Quu^-1 Q_ux over the augmented
    x block gives Vxx and vx in one matmul; reg on the Luu and Lxx diagonals of L puts it
    on Quu and Vxx.
    """
    T, ndx, nu = Fx.shape[0], Fx.shape[1], Fu.shape[2]
    ws = out.ws
    if ws is None or ws.shape != (T, ndx, nu):
        raise InputError(f"RiccatiBuffers for (T, ndx, nu) = {None if ws is None else ws.shape}, "
                         f"the pass has {(T, ndx, nu)}: use RiccatiBuffers.allocate(T, ndx, nu)")
    _load(ws, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, fs, reg)
    fail = _recursion(ws, fs, second_order, out.symmetrize)
    if fail >= 0 and not out.symmetrize:
        # again with V symmetrized at every knot (as Crocoddyl always does): over long
        # horizons with stiff costs the round-off asymmetry of V grows until the triangle
        # of Quu that LAPACK reads is not positive definite (anymal trotting with 25 step
        # knots: FDDP stalled at reg 1e-3 for 100 iterations; symmetrized, 8 iterations at
        # reg 1e-9 as Crocoddyl). Only problems whose plain pass failed pay for it, and
        # they pay the failed pass once: a pass failing once fails again at the next
        # iterate (every gait's did, 35-80% of the way down).
        out.symmetrize = True
        _load(ws, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, fs, reg)  # (the failed pass left Q in L's place)
        fail = _recursion(ws, fs, second_order, True)
    if fail >= 0:
        return fail
    # a non-finite value at any knot spreads through V[t] into every entry of Q at t - 1
    # (0 * nan is nan) and so on down to V[0]: one check, the search only on failure
    V, Xt = ws.V, ws.Xt
    if not np.isfinite(V[0].sum()):
        bad = np.flatnonzero(~np.isfinite(Xt).all(axis=(1, 2)))
        return int(bad[-1]) if bad.size else 0
    np.negative(Xt[:, :ndx, :].transpose(0, 2, 1), out=out.K)
    np.negative(Xt[:, ndx, :], out=out.k)
    # out.Vxx, Qu, Quu are views of V and Q (in L's buffer); Vxx is symmetric to round-off
    # (the quadratic forms that read it see only its symmetric part)
    if fs.any():  # gap-aware
        np.add(V[:, :ndx, ndx], matvec(out.Vxx, fs), out=out.Vx)
    else:
        out.Vx[:] = V[:, :ndx, ndx]
    return -1


def _load(ws, Fx, Fu, Lx, Lu, Lxx, Lxu, Luu, fs, reg) -> None:
    """The stacked model F = [Fu Fx f'; 0 0 1], cost L in z (reg on its du, dx diagonal)
    and the terminal value V[T]."""
    T, ndx, nu = ws.shape
    x_ = slice(nu, nu + ndx)
    F, L, V = ws.F, ws.L, ws.V
    F[:, :ndx, :nu] = Fu
    F[:, :ndx, x_] = Fx
    F[:, :ndx, -1] = fs[1:]
    L[:, :nu, :nu] = Luu
    L[:, x_, x_] = Lxx[:T]
    L[:, x_, :nu] = Lxu
    L[:, :nu, x_] = Lxu.transpose(0, 2, 1)
    L[:, :nu, -1] = L[:, -1, :nu] = Lu
    L[:, x_, -1] = L[:, -1, x_] = Lx[:T]
    L[:, -1, -1] = 0.0  # (the recursion leaves Q there)
    nz = nu + ndx + 1
    L.reshape(T, nz * nz)[:, :(nz - 1) * (nz + 1):nz + 1] += reg  # the du, dx diagonal (a strided view)
    VT = V[T]
    VT[:ndx, :ndx] = Lxx[T]
    VT[:ndx, ndx] = VT[ndx, :ndx] = Lx[T]
    VT.reshape(-1)[:ndx * (ndx + 2):ndx + 2] += reg


def _recursion(ws, fs, second_order, symmetric: bool) -> int:
    """Q = L + F^T V' F and V = Q_xx - Q_xu Quu^-1 Q_ux from knot T-1 down to 0, in place
    in the workspace (symmetric: V replaced by (V + V^T) / 2 at every knot); -1, or the
    knot where Quu + reg I is not positive definite."""
    T, ndx, nu = ws.shape
    x_ = slice(nu, nu + ndx)
    FtV, FtVF, QX, Vs = ws.FtV, ws.FtVF, ws.QX, ws.Vs
    # dot (np.dot's implementation, pinddp.core.linalg), not np.matmul: for 2-D operands
    # it skips the gufunc machinery (0.25 us less per call here, three calls per knot);
    # every `out` is C-contiguous, as dot requires, and passed by position (keyword
    # parsing costs 10-20 ns a call)
    add, subtract, multiply = np.add, np.subtract, np.multiply
    for t in range(T - 1, -1, -1):
        Ft, FtT, Qt, Qtop, Qxu, Qxx, Vt, Vn, AX, A, X = ws.knots[t]
        dot(FtT, Vn, FtV)
        dot(FtV, Ft, FtVF)
        add(Qt, FtVF, Qt)  # Q = L + F^T V' F, in L's place
        if second_order is not None:
            lam = Vn[:ndx, ndx] + Vn[:ndx, :ndx] @ fs[t + 1]
            Hxx, Hxu, Huu = second_order(t, lam)
            Qt[x_, x_] += Hxx
            Qt[x_, :nu] += Hxu
            Qt[:nu, x_] += Hxu.T
            Qt[:nu, :nu] += Huu
        AX[:] = Qtop  # [Quu | Qux Qu]
        if dposv is not None:  # X <- Quu^-1 X in place (positional: f2py parses keywords slowly)
            info = dposv(A, X, 0, 1, 1)[2]
        else:
            sol = cholesky_solve(A, X.copy())
            info = 1 if sol is None else 0
            X[:] = 0.0 if sol is None else sol
        if info != 0:
            return t
        # not symmetrized on the first try (2 more calls per knot): LAPACK reads one
        # triangle of Quu, and the round-off asymmetry mostly only propagates, as V does
        # V = Q_xx - Q_xu X on the strided blocks of Q (BLAS reads them in place): a
        # quarter of the flops of one product over all of Q's columns, which the gaits'
        # wide controls (nu = 12, ndx = 36) pay for; the same cost on the arms
        dot(Qxu, X, QX)
        subtract(Qxx, QX, Vt)
        if symmetric:
            add(Vt, Vt.T, Vs)
            multiply(Vs, _HALF, Vt)
    return -1
