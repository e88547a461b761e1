"""DDP: Gauss-Newton (iLQR) by default, or second order (a Newton method).

Iterates are always rollouts from x0 (a gapped warm start is rolled out first).

`second_order=True` makes the backward pass the Riccati factorization of the *exact*
Hessian of the single-shooting objective J(us): it adds the dynamics' curvature
`Vx' . f''` AND replaces the Gauss-Newton cost Hessians `Rx^T Rx` by the full ones
(with `r . r''`). Both are needed: `Vx'` is driven by the same residuals (e.g. the
terminal `w_T J^T r`), so the two second-order terms are of one size and partly cancel;
adding only the dynamics term gives a model that is neither Gauss-Newton nor Newton
(measured on Crocoddyl's talos_arm reaching problem: ~0.25 steps and a linear rate near
the optimum instead of full steps and a quadratic rate).

Pinocchio's Python API has no second derivatives of ABA/RNEA, so the Hessians are
central differences of the analytic first derivatives ([Fx Fu] and [Lx Lu] from the
action models' `calc_diff`) along every tangent direction of (x, u), for all knots at
once: exact up to O(eps^2) on vector spaces; on Lie groups the transport of the output
tangent space is neglected.

Globalization. The backward pass succeeds (every Quu + reg I positive definite) exactly
when the Hessian of J(us) + reg I is positive definite, i.e. when the Newton model is
convex and its step is a descent direction. Far from a minimum the exact Hessian is
often indefinite; the Levenberg-Marquardt answer (raise reg until the factorization
passes) then steps along a distorted model and, on the arm problem, lands in another
local minimum (cost 9.18 instead of 6.01). So each iteration first tries the Newton
model at the current regularization and, if it is not positive definite, takes the
Gauss-Newton step instead (its Hessian is positive semidefinite by construction); the
regularization is raised only when the Gauss-Newton model fails too. Near a strict
local minimum the Newton model is convex and DDP converges quadratically.
`DDP.models` records which model each accepted backward pass used.
"""
from __future__ import annotations

import numpy as np

from ..core.backward import backward_pass
from .base import ShootingSolver
from .thresholds import HESSIAN_FD_STEP

__all__ = ["DDP", "SecondOrderModel"]


class SecondOrderModel:
    """Exact second derivatives at every knot, by central differences of analytic ones.

    After `compute(xs, us)`: Hf (T, ndx, nz, nz) the Hessian of x+ = f(x, u) per output
    tangent coordinate, nz = ndx + nu; Hl (T, nz, nz) the Hessian of the running cost
    (dt included) in z = (dx, du); HlT (ndx, ndx) the terminal cost's Hessian.
    """

    def __init__(self, problem, eps: float = HESSIAN_FD_STEP):
        self.problem, self.eps = problem, eps
        st = problem.state
        T, ndx, nu = problem.T, st.ndx, problem.nu
        self.nz = ndx + nu
        self.Hf = np.zeros((T, ndx, self.nz, self.nz))
        self.Hl = np.zeros((T, self.nz, self.nz))
        self.HlT = np.zeros((ndx, ndx))
        # the scratch data the perturbed points are evaluated in (a penalty installed in
        # the solver's data must be installed here too: DDP.evaluation_data)
        self.data = problem.create_data()
        self.Lxx = np.zeros((T + 1, ndx, ndx))
        self.Lxu = np.zeros((T, ndx, nu))
        self.Luu = np.zeros((T, nu, nu))

    def _first(self, X, U):
        """[Fx Fu] (T, ndx, nz) and [Lx Lu] (T, nz) at the knots (X, U)."""
        T, ndx = self.problem.T, self.problem.state.ndx
        F = np.empty((T, ndx, self.nz))
        G = np.empty((T, self.nz))
        for m, a, b, d in self.data.segments:
            m.calc_diff(d, X[a:b], U[a:b])
            F[a:b, :, :ndx], F[a:b, :, ndx:] = d.Fx, d.Fu
            G[a:b, :ndx], G[a:b, ndx:] = d.Lx, d.Lu
        return F, G

    def _terminal_gradient(self, x):
        terminal = self.data.terminal
        self.problem.terminal_model.calc_diff(terminal, x[None])
        return terminal.Lx[0].copy()

    def compute(self, xs, us) -> None:
        """Hessians at (xs, us) (of the cost plus any penalty installed in self.data)."""
        st, eps, ndx = self.problem.state, self.eps, self.problem.state.ndx
        X, U, xT = xs[:-1], us, xs[-1]
        for j in range(self.nz):
            if j < ndx:
                e = np.zeros(ndx)
                e[j] = eps
                Fp, Gp = self._first(st.integrate(X, e), U)
                Fm, Gm = self._first(st.integrate(X, -e), U)
                gp = self._terminal_gradient(st.integrate(xT, e))
                gm = self._terminal_gradient(st.integrate(xT, -e))
                self.HlT[:, j] = (gp - gm) / (2 * eps)
            else:
                Up, Um = U.copy(), U.copy()
                Up[:, j - ndx] += eps
                Um[:, j - ndx] -= eps
                Fp, Gp = self._first(X, Up)
                Fm, Gm = self._first(X, Um)
            self.Hf[:, :, :, j] = (Fp - Fm) / (2 * eps)
            self.Hl[:, :, j] = (Gp - Gm) / (2 * eps)
        self.Hl += self.Hl.transpose(0, 2, 1)
        self.Hl *= 0.5
        self.HlT += self.HlT.T
        self.HlT *= 0.5
        self.Lxx[:-1] = self.Hl[:, :ndx, :ndx]
        self.Lxx[-1] = self.HlT
        self.Lxu[:] = self.Hl[:, :ndx, ndx:]
        self.Luu[:] = self.Hl[:, ndx:, ndx:]

    def contraction(self, t: int, lam):
        """(Hxx, Hxu, Huu) of lam . f'' at knot t, symmetrized."""
        ndx = self.problem.state.ndx
        C = np.tensordot(lam, self.Hf[t], axes=1)
        C = 0.5 * (C + C.T)
        return C[:ndx, :ndx], C[:ndx, ndx:], C[ndx:, ndx:]


class DDP(ShootingSolver):
    """Differential Dynamic Programming. second_order=False: iLQR / Gauss-Newton;
    second_order=True: Newton (exact Hessians) with a Gauss-Newton fallback whenever the
    Newton model is not positive definite (module docstring)."""

    gaps = False

    def __init__(self, problem, options=None, callbacks=(), second_order: bool = False, **kw):
        super().__init__(problem, options, callbacks, **kw)
        self.second_order_terms = bool(second_order)
        self.name = "ddp-second-order" if second_order else "ddp"
        self._hessian = SecondOrderModel(problem) if second_order else None
        self.models: list[str] = []  # "newton" | "gauss-newton", one per successful backward pass

    def prepare(self, xs, us):
        self.models = []
        return self.problem.rollout(us), us

    def second_order(self, xs, us):
        if self._hessian is None:
            return None
        self._hessian.compute(xs, us)
        return self._hessian

    def evaluation_data(self) -> list:
        return [self.data] if self._hessian is None else [self.data, self._hessian.data]

    def backward(self, fs, hess) -> int:
        if hess is None:
            fail = super().backward(fs, None)
            if fail < 0 and self._hessian is not None:
                self.models.append("gauss-newton")
            return fail
        d = self.data
        fail = backward_pass(d.Fx, d.Fu, d.Lx, d.Lu, hess.Lxx, hess.Lxu, hess.Luu, fs, self.reg,
                             self.riccati, hess.contraction)
        if fail < 0:
            self.models.append("newton")
            return fail
        return self.backward(fs, None)  # Newton model indefinite: the Gauss-Newton step
