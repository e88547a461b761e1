"""The forward pass's closed-loop rollout, one knot after the other.

    u_t = us_t + alpha k_t + K_t (x_t (-) xs_t),   x_{t+1} = F(x_t, u_t) (+) g_{t+1}

with g the fraction of the gaps left open (FDDP, zero when they close). The knots are
sequential, so this loop runs in Python once per knot and trial step length: its cost is
the number of Python-level calls per knot, not flops (docs/benchmarks.md). Two paths:

- lean (symplectic Euler, fully actuated forward dynamics, frame placements only, and a
  state whose joints are revolute, prismatic or continuous: the common case): per knot,
  one product gives u = [K | us + alpha k] (x (-) xs, 1) (the difference taken exactly:
  a tiny step length must reproduce xs, us to the last bit); one call of
  `pin.abaInParallel` on a batch of one gives a and leaves the joint placements the
  costs read (without it: CRBA in the WORLD convention, the nonlinear effects and one
  in-place LAPACK solve); one product with
  G = [[I, dt I, dt^2 I, g_q], [0, I, dt I, g_v]] on the row (q, v, a, 1) gives x_{t+1}
  with the gap (continuous joints: G without its q column, rows swapped, gives v+ and
  the tangent step dq, then q+ = q (+) dq; their group is abelian, so the gap's share
  adds to dq). About a dozen calls per knot instead of thirty.
- generic (any state, integrator, actuation, kinematics): the integrator's `stepper`.

With derivatives=True the lean path calls Pinocchio's ABA derivatives instead of ABA and
keeps them with the frame Jacobians: the solver asks for it on a full step when the last
step was full, and `calc_diff(..., dynamics_ready=True)` then skips its pass over the
knots (the solver runs it on the trial itself: an accepted step is then linearized).

Afterwards each segment's data holds the knots' accelerations, next states and frames, so
`ShootingProblem.costs_after_steps` evaluates the costs of the whole trial at once.
"""
from __future__ import annotations

from itertools import repeat

import numpy as np
import pinocchio as pin

from ..multibody.dynamics import ForwardDynamics, _dposv
from ..core.integrators import Euler

__all__ = ["Rollout"]

# pin.abaInParallel on a batch of one knot: ABA for 1.8 us from Python where pin.aba costs
# 5.9 (its binding is slow) and CRBA + nonLinearEffects + a LAPACK solve 2.9 in 4 calls
# (talos_arm, pin 4.0.0); it leaves the joint placements in the pool's data
_BATCH_ABA = hasattr(pin, "abaInParallel") and hasattr(pin, "ModelPool")


class Rollout:
    """Set up once per solver (per-knot views into fixed buffers); call once per trial.

    xs_try (T+1, nx) and us_try (T, nu) are the arrays the rollout fills; lean=False
    forces the generic path (the tests compare the two)."""

    def __init__(self, problem, data, lean: bool = True):
        T, st, nu = problem.T, problem.state, problem.nu
        nx, nv = st.nx, st.nv
        self.problem, self.data = problem, data
        # rows (x, a, 1): x the trial state, a the acceleration, 1 for the affine terms
        self.W = np.zeros((T + 1, nx + nv + 1))
        self.W[:, nx + nv] = 1.0
        self.xs_try = self.W[:, :nx]
        self.us_try = np.zeros((T, nu))
        self.segments = [(m, a, b, d, self._lean(m, a, b, d) if lean else None) for m, a, b, d in data.segments]
        self.lean = [s[4] is not None for s in self.segments]

    def _lean(self, model, a, b, d):
        """The lean path's per-knot views for the segment [a, b), or None."""
        st, dyn, kin = model.state, model.dynamics, d.kin
        if not (st.tangent_identity and isinstance(model.integrator, Euler)
                and (_BATCH_ABA or _dposv is not None)  # one of its two ways to get ABA's values
                and isinstance(dyn, ForwardDynamics) and dyn.actuation.full
                and not kin._velocity and kin.g is None):
            return None
        return _Lean(self, model, a, b, d)

    def __call__(self, xs, us, K, k, alpha: float, x0, gaps=None, derivatives: bool = False) -> bool:
        """Fill xs_try, us_try; gaps (T+1, ndx) or None: the part of the gaps left open.

        derivatives: also leave the dynamics derivatives and frame Jacobians of every knot
        in the segments' data (ABA derivatives in place of ABA, ~6 us more per knot), so
        that `ShootingProblem.calc_diff(..., dynamics_ready=True)` can skip its own pass
        if this trial is accepted. Returns whether it did (every segment lean)."""
        xt = self.xs_try
        xt[0] = x0
        derivatives = derivatives and all(self.lean)
        for model, a, b, d, lean in self.segments:
            if lean is None:
                self._generic(model, a, b, d, xs, us, K, k, alpha, gaps)
            else:
                lean.run(self.W, xs, us, K, k, alpha, gaps, derivatives)
        return derivatives

    def _generic(self, model, a, b, d, xs, us, K, k, alpha, gaps):
        st = model.state
        xt, ut = self.xs_try, self.us_try
        vec = st.vector_space
        ubar = us[a:b] + alpha * k[a:b]
        Kdx = np.empty(model.nu)
        dot, add, subtract = np.dot, np.add, np.subtract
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
            add(ubar[t - a], dot(K[t], dx, out=Kdx), out=ut[t])
            xnext = step(t - a)
            if gaps is None:
                xt[t + 1] = xnext
            elif vec:
                add(xnext, gaps[t + 1], out=xt[t + 1])
            else:
                xt[t + 1] = st.integrate(xnext, gaps[t + 1])


class _Lean:
    """The lean path of one segment [a, b): fixed buffers and per-knot views."""

    def __init__(self, rollout, model, a, b, d):
        st = model.state
        self.model, self.a, self.b, self.d = model, a, b, d
        nq, nx, nv, ndx, dt = st.nq, st.nx, st.nv, st.ndx, model.dt
        n = b - a
        self.Kc = np.zeros((n, model.nu, ndx + 1))  # [K | us + alpha k]
        self.dx1 = np.ones(ndx + 1)  # (x (-) xs, 1)
        eye = np.eye(nv)
        # G maps the row (q, v, a, 1) to x+ = (q+, v+) (vector space), or (v, a, 1) to
        # (v+, dq), dq the tangent step of q+ = q (+) dq (continuous joints: an abelian
        # group, so the gap's q part adds to dq). dq lands in the next row's a slot, which
        # the next knot's ABA overwrites after q+ is made: no copy of v+.
        off = nq if st.vector_space else 0  # the column of v in the row
        G = self.G = np.zeros((n, 2 * nv, off + 2 * nv + 1))
        vrows, qrows = (slice(nv, None), slice(0, nv)) if st.vector_space else (slice(0, nv), slice(nv, None))
        if st.vector_space:
            G[:, qrows, :nq] = eye
        G[:, qrows, off:off + nv] = dt * eye
        G[:, qrows, off + nv:off + 2 * nv] = dt * dt * eye
        G[:, vrows, off:off + nv] = eye
        G[:, vrows, off + nv:off + 2 * nv] = dt * eye
        self.gcol, self.qrows, self.vrows = off + 2 * nv, qrows, vrows
        W, ut = rollout.W, rollout.us_try
        dyn, kin = d.dyn, d.kin
        self.knots = []
        for i, t in enumerate(range(a, b)):
            row = W[t] if st.vector_space else W[t, nq:]
            out = W[t + 1, :nx] if st.vector_space else W[t + 1, nq:nx + nv]
            frames = [(f, kin.H[f][i], kin.J[f][i]) for f in kin._placement]
            self.knots.append((self.Kc[i], G[i], W[t, :nq], W[t, nq:nx], row, W[t, nx:nx + nv], out,
                               W[t + 1, :nq], W[t + 1, nx:nx + nv], ut[t], frames,
                               dyn.da_dx[i, :, :nv], dyn.da_dx[i, :, nv:], dyn.da_du[i]))
        self.pool = None  # pin.ModelPool: ABA's own copy of the model, made on first use

    def run(self, W, xs, us, K, k, alpha, gaps, derivatives):
        model, a, b, d = self.model, self.a, self.b, self.d
        st = model.state
        nq, nx, ndx = st.nq, st.nx, st.ndx
        Kc, G, gcol = self.Kc, self.G, self.gcol
        Kc[:, :, :ndx] = K[a:b]
        np.add(us[a:b], alpha * k[a:b], out=Kc[:, :, ndx])
        if gaps is None:
            G[:, :, gcol] = 0.0
        else:  # in G's row order: (q, v) parts of the tangent gap to the q+ / dq and v+ rows
            G[:, self.qrows, gcol] = gaps[a + 1:b + 1, :st.nv]
            G[:, self.vrows, gcol] = gaps[a + 1:b + 1, st.nv:]
        # zip yields the rows of xs (vector space: whole; else its q and v parts) as views made in C
        if st.vector_space:
            rows = zip(xs[a:b], repeat(None), self.knots)
        else:
            rows = zip(xs[a:b, :nq], xs[a:b, nq:], self.knots)
        if derivatives:
            self._with_derivatives(rows)
        else:
            self._values(rows)
        d.dyn.a[:] = W[a:b, nx:nx + st.nv]
        if gaps is None:
            d.xnext[:] = W[a + 1:b + 1, :nx]
        elif st.vector_space:
            np.subtract(W[a + 1:b + 1, :nx], gaps[a + 1:b + 1], out=d.xnext)
        else:
            d.xnext[:] = st.integrate(W[a + 1:b + 1, :nx], -gaps[a + 1:b + 1])

    # One loop per mode and state kind, so that each knot runs only its own calls: the
    # loops' cost is the number of Python-level calls per knot (docs/benchmarks.md). Outputs are
    # passed by position (keyword parsing costs 10-20 ns a call).
    def _with_derivatives(self, rows):
        """ABA derivatives per knot; placements and joint Jacobians left in own data."""
        st = self.model.state
        pmodel, own, nx, nv, ndx = st.model, self.d.pin, st.nx, st.nv, st.ndx
        dx1 = self.dx1
        dx, dxq, dxv = dx1[:ndx], dx1[:nv], dx1[nv:ndx]
        dot, subtract, update, abad, jac, difference, integrate = (  # np.dot: see backward.py
            np.dot, np.subtract, pin.updateFramePlacement, pin.computeABADerivatives, pin.getFrameJacobian,
            pin.difference, pin.integrate)
        local = pin.ReferenceFrame.LOCAL
        ddq = own.ddq  # a view of Pinocchio's buffer, which each call overwrites in place
        if st.vector_space:
            for xr, _, (Kc_t, G_t, q, v, row, acc, out, _qn, _dq, u, frames, ddq_dq, ddq_dv, minv) in rows:
                subtract(row[:nx], xr, dx)
                dot(Kc_t, dx1, u)
                ddq_dq[:], ddq_dv[:], minv[:] = abad(pmodel, own, q, v, u)
                acc[:] = ddq
                dot(G_t, row, out)
                for f, H, J in frames:
                    H[:] = update(pmodel, own, f).homogeneous
                    J[:] = jac(pmodel, own, f, local)
            return
        for xq, xv, (Kc_t, G_t, q, v, row, acc, out, qn, dq, u, frames, ddq_dq, ddq_dv, minv) in rows:
            dxq[:] = difference(pmodel, xq, q)
            subtract(v, xv, dxv)
            dot(Kc_t, dx1, u)
            ddq_dq[:], ddq_dv[:], minv[:] = abad(pmodel, own, q, v, u)
            acc[:] = ddq
            dot(G_t, row, out)
            qn[:] = integrate(pmodel, q, dq)  # dq: the next row's a slot (see _Lean)
            for f, H, J in frames:
                H[:] = update(pmodel, own, f).homogeneous
                J[:] = jac(pmodel, own, f, local)

    def _values(self, rows):
        """ABA per knot (batch-of-one ABA, else CRBA + nle + LAPACK); placements only."""
        st = self.model.state
        pmodel, own, nx, nv, ndx = st.model, self.d.pin, st.nx, st.nv, st.ndx
        dx1 = self.dx1
        dx, dxq, dxv = dx1[:ndx], dx1[:nv], dx1[nv:ndx]
        dot, subtract, update, difference, integrate = (
            np.dot, np.subtract, pin.updateFramePlacement, pin.difference, pin.integrate)
        vec = st.vector_space
        if _BATCH_ABA:
            pool = self.pool
            if pool is None or pool.getModel(0) != pmodel:  # (re)made when the model changed
                pool = self.pool = pin.ModelPool(pmodel, 1)  # (1 us deep comparison per trial)
            pdata, batch_aba = pool.getData(0), pin.abaInParallel
        else:
            pdata, batch_aba = own, None
        crba, nle, aba, world = pin.crba, pin.nonLinearEffects, pin.aba, pin.Convention.WORLD
        for xq, xv, (Kc_t, G_t, q, v, row, acc, out, qn, dq, u, frames, _, _, _) in rows:
            if vec:
                subtract(row[:nx], xq, dx)
            else:
                dxq[:] = difference(pmodel, xq, q)
                subtract(v, xv, dxv)
            dot(Kc_t, dx1, u)
            if batch_aba is not None:  # ABA in one call, the joint placements left in the pool's data
                batch_aba(1, pool, q, v, u, acc)
            else:
                M = crba(pmodel, own, q, world)  # a fresh full symmetric array; also the placements
                subtract(u, nle(pmodel, own, q, v), acc)
                if _dposv(M.T, acc, 1, 1, 1)[2] != 0:  # mass matrix not positive definite: ABA's answer
                    acc[:] = aba(pmodel, own, q, v, u)
                    pin.forwardKinematics(pmodel, own, q)
            dot(G_t, row, out)
            if not vec:
                qn[:] = integrate(pmodel, q, dq)
            for f, H, _J in frames:
                H[:] = update(pmodel, pdata, f).homogeneous
