"""The forward pass's closed-loop rollout, one knot after the other.

    u_t = us_t + alpha k_t + K_t (x_t (-) xs_t),   x_{t+1} = F(x_t, u_t) (+) g_{t+1}

with g the fraction of the gaps left open (FDDP, zero when they close). The knots are
sequential, so this loop runs in Python once per knot and trial step length: its cost is
the number of Python-level calls per knot, not flops (PERF_NOTES). Two paths:

- lean (vector-space state, symplectic Euler, fully actuated forward dynamics, frame
  placements only, the common case): per knot, one product gives
  u = [K | us + alpha k] (x - xs, 1) (the difference kept exact: a tiny step length
  must reproduce xs, us to the last bit); the mass matrix (CRBA in
  the WORLD convention, which also leaves the joint placements the costs read), the
  nonlinear effects and one in-place LAPACK solve give a; one product with
  G = [[I, dt I, g_q, dt^2 I], [0, I, g_v, dt I]] on the row (x, 1, a) gives x_{t+1}
  with the gap. About a dozen calls per knot instead of thirty.
- generic (any state, integrator, actuation, kinematics): the integrator's `stepper`.

Afterwards each segment's data holds the knots' accelerations, next states and frames, so
`ShootingProblem.costs_after_steps` evaluates the costs of the whole trial at once.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .dynamics import ForwardDynamics, _dposv
from .integrators import Euler

__all__ = ["Rollout"]


class Rollout:
    """Set up once per solver (per-knot views into fixed buffers); call once per trial.

    xs_try (T+1, nx) and us_try (T, nu) are the arrays the rollout fills; lean=False
    forces the generic path (the tests compare the two)."""

    def __init__(self, problem, data, lean: bool = True):
        T, st, nu = problem.T, problem.state, problem.nu
        nx, nv = st.nx, st.nv
        self.problem, self.data = problem, data
        # rows (x, 1, a): x the trial state, 1 for the affine terms, a the acceleration
        self.W = np.zeros((T + 1, nx + 1 + nv))
        self.W[:, nx] = 1.0
        self.xs_try = self.W[:, :nx]
        self.us_try = np.zeros((T, nu))
        self.segments = [(m, a, b, d, self._lean(m, a, b, d) if lean else None) for m, a, b, d in data.segments]
        self.lean = [s[4] is not None for s in self.segments]

    def _lean(self, model, a, b, d):
        """The lean path's per-knot views for the segment [a, b), or None."""
        st, dyn, kin = model.state, model.dynamics, d.kin
        if not (st.vector_space and isinstance(model.integrator, Euler) and _dposv is not None
                and isinstance(dyn, ForwardDynamics) and dyn.actuation.full
                and not kin._velocity and kin.g is None):
            return None
        nq, nx, nv, dt = st.nq, st.nx, st.nv, model.dt
        n = b - a
        Kc = np.zeros((n, model.nu, nx + 1))  # [K | us + alpha k]
        dx1 = np.ones(nx + 1)  # (x - xs, 1)
        G = np.zeros((n, nx, nx + 1 + nv))
        eye = np.eye(nv)
        G[:, :nv, :nv] = G[:, nv:, nv:2 * nv] = eye
        G[:, :nv, nv:2 * nv] = dt * eye
        G[:, :nv, nx + 1:] = dt * dt * eye
        G[:, nv:, nx + 1:] = dt * eye
        W, ut = self.W, self.us_try
        frames = [(f, d.kin.H[f]) for f in kin._placement]
        knots = [(Kc[i], G[i], W[t, :nx], W[t], W[t, :nq], W[t, nq:nx], W[t, nx + 1:], W[t + 1, :nx],
                  ut[t], [(f, H[i]) for f, H in frames])
                 for i, t in enumerate(range(a, b))]
        return Kc, G, knots, st.model, d.pin, dx1

    def __call__(self, xs, us, K, k, alpha: float, x0, gaps=None):
        """Fill xs_try, us_try; gaps (T+1, ndx) or None: the part of the gaps left open."""
        xt = self.xs_try
        xt[0] = x0
        for model, a, b, d, lean in self.segments:
            if lean is None:
                self._generic(model, a, b, d, xs, us, K, k, alpha, gaps)
            else:
                self._run_lean(model, a, b, d, lean, xs, us, K, k, alpha, gaps)

    def _run_lean(self, model, a, b, d, lean, xs, us, K, k, alpha, gaps):
        Kc, G, knots, pmodel, pdata, dx1 = lean
        nx = model.state.nx
        Kc[:, :, :nx] = K[a:b]
        np.add(us[a:b], alpha * k[a:b], out=Kc[:, :, nx])
        dx = dx1[:nx]
        if gaps is None:
            G[:, :, nx] = 0.0
        else:
            G[:, :, nx] = gaps[a + 1:b + 1]
        matmul, subtract, crba, nle, update, aba = (np.matmul, np.subtract, pin.crba, pin.nonLinearEffects,
                                                    pin.updateFramePlacement, pin.aba)
        world, dposv = pin.Convention.WORLD, _dposv
        for xr, (Kc_t, G_t, x, row, q, v, acc, xnext, u, frames) in zip(xs[a:b], knots):
            subtract(x, xr, out=dx)
            matmul(Kc_t, dx1, out=u)
            M = crba(pmodel, pdata, q, world)  # a fresh full symmetric array; also the joint placements
            subtract(u, nle(pmodel, pdata, q, v), out=acc)
            if dposv(M.T, acc, 1, 1, 1)[2] != 0:  # mass matrix not positive definite: ABA's answer
                acc[:] = aba(pmodel, pdata, q, v, u)
                pin.forwardKinematics(pmodel, pdata, q)
            matmul(G_t, row, out=xnext)
            for f, H in frames:
                H[:] = update(pmodel, pdata, f).homogeneous
        W = self.W
        d.dyn.a[:] = W[a:b, nx + 1:]
        np.subtract(W[a + 1:b + 1, :nx], G[:, :, nx], out=d.xnext)

    def _generic(self, model, a, b, d, xs, us, K, k, alpha, gaps):
        st = model.state
        xt, ut = self.xs_try, self.us_try
        vec = st.vector_space
        ubar = us[a:b] + alpha * k[a:b]
        Kdx = np.empty(model.nu)
        matmul, add, subtract = np.matmul, np.add, np.subtract
        pmodel, nq, nv, difference = st.model, st.nq, st.nv, pin.difference
        dx = np.empty(st.ndx)
        step = model.stepper(d, xt[a:b], ut[a:b])
        for t in range(a, b):
            x, xr = xt[t], xs[t]
            if vec:
                subtract(x, xr, out=dx)
            else:  # x (-) xr, per knot (the stack helpers' set-up costs more than the call)
                dx[:nv] = difference(pmodel, xr[:nq], x[:nq])
                subtract(x[nq:], xr[nq:], out=dx[nv:])
            add(ubar[t - a], matmul(K[t], dx, out=Kdx), out=ut[t])
            xnext = step(t - a)
            if gaps is None:
                xt[t + 1] = xnext
            elif vec:
                add(xnext, gaps[t + 1], out=xt[t + 1])
            else:
                xt[t + 1] = st.integrate(xnext, gaps[t + 1])
