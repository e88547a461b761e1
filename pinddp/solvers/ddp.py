"""DDP: Gauss-Newton (iLQR) by default, or with the dynamics' second-order terms.

Iterates are always rollouts from x0 (a gapped warm start is rolled out first). With
`second_order=True` the backward pass adds `Vx' . f''` to Qxx, Qxu, Quu: Pinocchio's
Python API has no second derivatives of ABA, so the Hessian of the discrete dynamics is
obtained by central differences of the analytic Jacobians [Fx Fu] along every tangent
direction of (x, u), for all knots at once (exact up to O(eps^2) for vector-space states;
on Lie groups the transport of the output tangent space is neglected). Quu stays
positive definite through the regularization schedule of the shared loop.
"""
from __future__ import annotations

import numpy as np

from .base import ShootingSolver

__all__ = ["DDP", "DynamicsHessian"]


class DynamicsHessian:
    """H[t] (ndx, nz, nz), nz = ndx + nu: second derivatives of x+ = f(x, u) at each knot."""

    def __init__(self, problem, eps: float = 1e-5):
        self.problem, self.eps = problem, eps
        st = problem.state
        self.nz = st.ndx + problem.nu
        self.H = np.zeros((problem.T, st.ndx, self.nz, self.nz))
        self.scratch = [(m, a, b, m.integrator.create_data(st, m.dynamics, b - a)) for m, a, b in problem.segments]

    def _jacobians(self, xs, us):
        """[Fx Fu] (T, ndx, nz) at (xs[:-1], us)."""
        st = self.problem.state
        F = np.zeros((self.problem.T, st.ndx, self.nz))
        for m, a, b, d in self.scratch:
            m.integrator.calc_diff(d, st, m.dynamics, xs[a:b], us[a:b], m.dt)
            F[a:b, :, : st.ndx] = d.Fx
            F[a:b, :, st.ndx :] = d.Fu
        return F

    def compute(self, xs, us) -> None:
        st, eps, ndx = self.problem.state, self.eps, self.problem.state.ndx
        X, U = xs[:-1], us
        for j in range(self.nz):
            if j < ndx:
                e = np.zeros(ndx)
                e[j] = eps
                Fp = self._jacobians(st.integrate(X, e), U)
                Fm = self._jacobians(st.integrate(X, -e), U)
            else:
                Up, Um = U.copy(), U.copy()
                Up[:, j - ndx] += eps
                Um[:, j - ndx] -= eps
                Fp = self._jacobians(X, Up)
                Fm = self._jacobians(X, Um)
            self.H[:, :, :, j] = (Fp - Fm) / (2 * eps)

    def contraction(self, t: int, lam):
        """(Hxx, Hxu, Huu) of lam . f'' at knot t, symmetrized."""
        ndx = self.problem.state.ndx
        C = np.tensordot(lam, self.H[t], axes=1)
        C = 0.5 * (C + C.T)
        return C[:ndx, :ndx], C[:ndx, ndx:], C[ndx:, ndx:]


class DDP(ShootingSolver):
    """Differential Dynamic Programming. second_order=False: iLQR / Gauss-Newton."""

    gaps = False

    def __init__(self, problem, options=None, callbacks=(), second_order: bool = False, **kw):
        super().__init__(problem, options, callbacks, **kw)
        self.second_order_terms = bool(second_order)
        self.name = "ddp-second-order" if second_order else "ddp"
        self._hessian = DynamicsHessian(problem) if second_order else None

    def prepare(self, xs, us):
        return self.problem.rollout(us), us

    def second_order(self, xs, us):
        if self._hessian is None:
            return None
        self._hessian.compute(xs, us)
        return self._hessian.contraction
