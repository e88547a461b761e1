"""The fast forward pass of a fully actuated `ForwardDynamics` under symplectic Euler.

`ForwardDynamics.euler_rollout` returns an `EulerRollout` for a run of knots when the
state's Lie-group Jacobians are the identity (revolute, prismatic, continuous joints)
and the costs read frame placements only; the rollout (pinddp.solvers.rollout) then
calls `run` once per trial instead of stepping each knot through the generic `stepper`.
It computes what `Euler.step` on `ForwardDynamics` computes, with fewer Python-level
calls per knot (the loop's cost, docs/benchmarks.md):

- one product gives u = [K | us + alpha k] (x (-) xs, 1) (the difference taken exactly:
  a tiny step length must reproduce xs, us to the last bit);
- one call of `pin.abaInParallel` on a batch of one gives a and leaves the joint
  placements the costs read (without it: CRBA in the WORLD convention, the nonlinear
  effects and one in-place LAPACK solve, `accelerations`);
- one product with G = [[I, dt I, dt^2 I, g_q], [0, I, dt I, g_v]] on the row
  (q, v, a, 1) gives x_{t+1} with the gap (continuous joints: G without its q column,
  rows swapped, gives v+ and the tangent step dq, then q+ = q (+) dq; their group is
  abelian, so the gap's share adds to dq).

With derivatives=True it calls Pinocchio's ABA derivatives instead of ABA and keeps them
with the frame Jacobians, as `ForwardDynamics.evaluate(..., derivatives=True)` does
(`derivatives`: True, the solver's speculative full step may ask for them).
"""
from __future__ import annotations

from itertools import repeat

import numpy as np
import pinocchio as pin

from ..core.linalg import dot, dposv

__all__ = ["EulerRollout", "ContactEulerRollout", "accelerations", "BATCH_ABA"]

# pin.abaInParallel on a batch of one knot: ABA for 1.8 us from Python where pin.aba costs
# 5.9 (its binding is slow) and CRBA + nonLinearEffects + a LAPACK solve 2.9 in 4 calls
# (talos_arm, pin 4.0.0); it leaves the joint placements in the pool's data
BATCH_ABA = hasattr(pin, "abaInParallel") and hasattr(pin, "ModelPool")

_WORLD = pin.Convention.WORLD


def accelerations(model, pdata, q, v, tau, out, M=None):
    """out <- M(q)^-1 (tau - nle(q, v)), the accelerations ABA computes (the CRBA mass
    matrix includes the armature, as ABA does; they agree to round-off). From Python,
    crba + nonLinearEffects + one LAPACK solve cost less than half of `pin.aba`
    (3.4 vs 7.8 us on talos_arm). M: an (nv, nv) Fortran-ordered scratch for CRBA in the
    LOCAL convention (leaves the LOCAL joint velocities in pdata); None: CRBA in the WORLD
    convention, whose fresh full symmetric array is solved in place (leaves the joint
    placements in pdata, for the frames the costs read)."""
    if dposv is None:
        out[:] = pin.aba(model, pdata, q, v, tau)
        return out
    if M is None:
        A, lower = pin.crba(model, pdata, q, _WORLD).T, 1
    else:
        M[:] = pin.crba(model, pdata, q)
        A, lower = M, 0
    np.subtract(tau, pin.nonLinearEffects(model, pdata, q, v), out=out)
    if dposv(A, out, lower, 1, 1)[2] != 0:  # not positive definite: let ABA say what it gives
        out[:] = pin.aba(model, pdata, q, v, tau)
        if M is None:
            pin.forwardKinematics(model, pdata, q)
    return out


class EulerRollout:
    """The fast forward pass of one run of n knots: fixed buffers and per-knot views.

    W (n+1, nx + nv + 1): the rows (x, w, 1) of the knots and of the state after the last
    one, w an nv scratch (here: the acceleration), filled in place; U (n, nu): the
    controls, filled in place; integ: the knots' IntegratorData; kin: their KinematicsData
    (placements only). The pool of Pinocchio data for `pin.abaInParallel` belongs to this
    object (one per solver), not to the model."""

    derivatives = True  # run(..., derivatives=True) leaves the dynamics derivatives

    def __init__(self, state, integ, kin, W, U, dt: float):
        self.state, self.integ = state, integ
        nq, nx, nv, ndx = state.nq, state.nx, state.nv, state.ndx
        n = U.shape[0]
        self.W = W
        self.Kc = np.zeros((n, U.shape[1], ndx + 1))  # [K | us + alpha k]
        self.dx1 = np.ones(ndx + 1)  # (x (-) xs, 1)
        self.G, self.gcol, self.qrows, self.vrows = _step_matrix(state, n, dt)
        vec = state.vector_space
        dyn = integ.dyn
        self.knots = []
        for i in range(n):
            row = W[i] if vec else W[i, nq:]
            out = W[i + 1, :nx] if vec else W[i + 1, nq:nx + nv]
            frames = [(f, kin.H[f][i], kin.J[f][i]) for f in kin.placement_frames]
            self.knots.append((self.Kc[i], self.G[i], W[i, :nq], W[i, nq:nx], row, W[i, nx:nx + nv], out,
                               W[i + 1, :nq], W[i + 1, nx:nx + nv], U[i], frames,
                               dyn.da_dx[i, :, :nv], dyn.da_dx[i, :, nv:], dyn.da_du[i]))
        self.pool = None  # pin.ModelPool: ABA's own copy of the model, made on first use

    def run(self, xs, us, K, k, alpha: float, gaps, derivatives: bool) -> None:
        """Fill W's rows 1..n and U for the knots' references xs (n, nx), us (n, nu), gains
        K (n, nu, ndx), k (n, nu), step length alpha and gaps (n, ndx) (the part left open
        after each knot) or None; leave the accelerations, next states (without the gaps)
        and frames (with derivatives: ABA derivatives and Jacobians too) in the data."""
        st, W = self.state, self.W
        nq, nx, nv, ndx = st.nq, st.nx, st.nv, st.ndx
        Kc, G, gcol = self.Kc, self.G, self.gcol
        Kc[:, :, :ndx] = K
        np.add(us, alpha * k, out=Kc[:, :, ndx])
        if gaps is None:
            G[:, :, gcol] = 0.0
        else:  # in G's row order: (q, v) parts of the tangent gap to the q+ / dq and v+ rows
            G[:, self.qrows, gcol] = gaps[:, :nv]
            G[:, self.vrows, gcol] = gaps[:, nv:]
        # zip yields the rows of xs (vector space: whole; else its q and v parts) as views made in C
        if st.vector_space:
            rows = zip(xs, repeat(None), self.knots)
        else:
            rows = zip(xs[:, :nq], xs[:, nq:], self.knots)
        if derivatives:
            self._with_derivatives(rows)
        else:
            self._values(rows)
        integ = self.integ
        integ.dyn.a[:] = W[:-1, nx:nx + nv]
        if gaps is None:
            integ.xnext[:] = W[1:, :nx]
        elif st.vector_space:
            np.subtract(W[1:, :nx], gaps, out=integ.xnext)
        else:
            integ.xnext[:] = st.integrate(W[1:, :nx], -gaps)

    # One loop per mode, so that each knot runs only its own calls: the loops' cost is the
    # number of Python-level calls per knot (docs/benchmarks.md). Outputs are passed by
    # position (keyword parsing costs 10-20 ns a call).
    def _with_derivatives(self, rows):
        """ABA derivatives per knot; placements and joint Jacobians left in own data."""
        st = self.state
        pmodel, own, nx, nv, ndx = st.model, self.integ.dyn.pin, st.nx, st.nv, st.ndx
        dx1 = self.dx1
        dx, dxq, dxv = dx1[:ndx], dx1[:nv], dx1[nv:ndx]
        subtract, update, abad, jac, difference, integrate = (
            np.subtract, pin.updateFramePlacement, pin.computeABADerivatives, pin.getFrameJacobian,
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
            qn[:] = integrate(pmodel, q, dq)  # dq: the next row's a slot (see _step_matrix)
            for f, H, J in frames:
                H[:] = update(pmodel, own, f).homogeneous
                J[:] = jac(pmodel, own, f, local)

    def _values(self, rows):
        """ABA per knot (batch-of-one ABA, else `accelerations`); placements only."""
        st = self.state
        pmodel, own, nx, nv, ndx = st.model, self.integ.dyn.pin, st.nx, st.nv, st.ndx
        dx1 = self.dx1
        dx, dxq, dxv = dx1[:ndx], dx1[:nv], dx1[nv:ndx]
        subtract, update, difference, integrate = (
            np.subtract, pin.updateFramePlacement, pin.difference, pin.integrate)
        vec, acc_of = st.vector_space, accelerations
        if BATCH_ABA:
            pool = self.pool
            if pool is None or pool.getModel(0) != pmodel:  # (re)made when the model changed
                pool = self.pool = pin.ModelPool(pmodel, 1)  # (1 us deep comparison per trial)
            pdata, batch_aba = pool.getData(0), pin.abaInParallel
        else:
            pdata, batch_aba = own, None
        for xq, xv, (Kc_t, G_t, q, v, row, acc, out, qn, dq, u, frames, _, _, _) in rows:
            if vec:
                subtract(row[:nx], xq, dx)
            else:
                dxq[:] = difference(pmodel, xq, q)
                subtract(v, xv, dxv)
            dot(Kc_t, dx1, u)
            if batch_aba is not None:  # ABA in one call, the joint placements left in the pool's data
                batch_aba(1, pool, q, v, u, acc)
            else:  # CRBA in the WORLD convention: the joint placements left in own data
                acc_of(pmodel, own, q, v, u, acc)
            dot(G_t, row, out)
            if not vec:
                qn[:] = integrate(pmodel, q, dq)
            for f, H, _J in frames:
                H[:] = update(pmodel, pdata, f).homogeneous


class ContactEulerRollout:
    """The forward pass of one run of n knots of a `ContactDynamics` under symplectic Euler:
    per knot what the generic pass computes (u = us + alpha k + K (x (-) xs), the
    constrained dynamics `ContactDynamics.knot`, v+ = v + dt a, q+ = q (+) dt v+, the
    gap's share), the same operations in the same order, with the per-knot views and
    lookups made once. The frames' placements are read off the joint placements that
    constraintDynamics leaves (no second kinematics pass). W, U: see `EulerRollout`.

    It computes no derivatives on the way (`derivatives` False): each knot keeps its
    constraintDynamics for the linearization of an accepted trial (`ContactData.hold`),
    which then adds only the derivatives, so computing them during the rollout would save
    that linearization little more than its loop and waste them on a rejected trial.
    Measured in process against never doing so: the gaits 6-11 % slower when every
    full-step trial did, 0-5 % slower under the solver's speculation policy."""

    derivatives = False

    def __init__(self, dynamics, integ, kin, W, U, dt: float):
        self.dynamics, self.state, self.integ = dynamics, dynamics.state, integ
        # dt as a 0-d array: numpy 2 resolves a Python float operand's type on every call
        # (0.75 against 0.47 us for an (18,) multiply; the same product, bit for bit)
        self.dt = np.array(float(dt))
        nq, nx = self.state.nq, self.state.nx
        self.dx = np.empty(self.state.ndx)
        self.Kdx, self.dv = np.empty(U.shape[1]), np.empty(self.state.nv)  # scratch
        self.X, self.U = W[:-1, :nx], U
        xnext, a = integ.xnext, integ.dyn.a
        self.knots = [(i, W[i, :nq], W[i, nq:nx], U[i], W[i + 1, :nx], xnext[i], xnext[i, :nq], xnext[i, nq:],
                       a[i], integ.dyn.pins[i], [(f, kin.H[f][i]) for f in kin.placement_frames])
                      for i in range(U.shape[0])]

    def run(self, xs, us, K, k, alpha: float, gaps, derivatives: bool = False) -> None:
        """Fill W's rows 1..n and U (see `EulerRollout.run`); leave the accelerations,
        forces, next states (without the gaps) and frame placements in the data, and each
        knot's constraintDynamics in its Pinocchio data (derivatives: ignored)."""
        st, dyn, data, dt = self.state, self.dynamics, self.integ.dyn, self.dt
        model, nq, nv = st.model, st.nq, st.nv
        dx, dxv, Kdx, dv = self.dx, self.dx[nv:], self.Kdx, self.dv
        add, subtract, multiply = np.add, np.subtract, np.multiply
        difference, integrate, update, knot = pin.difference, pin.integrate, pin.updateFramePlacement, dyn.knot
        ubar = us + alpha * k
        # zip yields the rows of xs, K, ubar as views made in C (indexing costs more)
        for xq, xv, Kt, ub, (i, q, v, u, xt, xn, xn_q, xn_v, a, pdata, frames) in zip(
                xs[:, :nq], xs[:, nq:], K, ubar, self.knots):
            dx[:nv] = difference(model, xq, q)
            subtract(v, xv, dxv)
            dot(Kt, dx, Kdx)
            add(ub, Kdx, u)
            knot(data, i, q, v, u, False)
            for fid, H in frames:
                H[:] = update(model, pdata, fid).homogeneous
            multiply(a, dt, dv)
            add(v, dv, xn_v)
            multiply(xn_v, dt, dv)
            xn_q[:] = integrate(model, q, dv)
            xt[:] = xn if gaps is None else st.integrate(xn, gaps[i])
        data.hold(self.X, self.U)  # an accepted trial's linearization adds the derivatives only


def _step_matrix(state, n: int, dt: float):
    """G (n, 2 nv, off + 2 nv + 1), the column of the gap, and G's q and v row slices.

    G maps the row (q, v, a, 1) to x+ = (q+, v+) (vector space), or (v, a, 1) to
    (v+, dq), dq the tangent step of q+ = q (+) dq (continuous joints: an abelian group,
    so the gap's q part adds to dq). dq lands in the next row's a slot, which the next
    knot's ABA overwrites after q+ is made: no copy of v+."""
    nq, nv, vec = state.nq, state.nv, state.vector_space
    eye = np.eye(nv)
    off = nq if vec else 0  # the column of v in the row
    G = np.zeros((n, 2 * nv, off + 2 * nv + 1))
    vrows, qrows = (slice(nv, None), slice(0, nv)) if vec else (slice(0, nv), slice(nv, None))
    if vec:
        G[:, qrows, :nq] = eye
    G[:, qrows, off:off + nv] = dt * eye
    G[:, qrows, off + nv:off + 2 * nv] = dt * dt * eye
    G[:, vrows, off:off + nv] = eye
    G[:, vrows, off + nv:off + 2 * nv] = dt * eye
    return G, off + 2 * nv, qrows, vrows
