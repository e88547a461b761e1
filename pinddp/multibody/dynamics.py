"""Continuous-time multibody dynamics a = f(q, v, u), evaluated for a stack of knots.

Two models, one interface (`evaluate` over a stack, Pinocchio called once per knot):

- `ForwardDynamics`: controls are actuation inputs, `tau = S u` (`Actuation`), and
  `a = ABA(q, v, tau)`; Jacobians from `pin.computeABADerivatives`. The model's armature
  is part of Pinocchio's mass matrix in ABA, as in Crocoddyl.
- `InverseDynamics`: controls are joint accelerations, `a = u`; the torque
  `tau = RNEA(q, v, a)` and its Jacobians (`pin.computeRNEADerivatives`) are kept in the
  data for torque-limit constraints, and the joint effort (the motor commands producing
  tau through the actuation) for pinddp.multibody.effort's residuals.

After `evaluate` has run a knot, Pinocchio's data holds that knot's kinematics (joint
placements, velocities and, with derivatives, joint Jacobians): `on_knot(t, q, v)` is
called right then so costs can read frames without another kinematics pass.

Each model also says how its knots start a solve (`quasi_static`) and whether it has a
fast symplectic-Euler forward pass (`euler_rollout`: pinddp.multibody.euler, or None).
"""
from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin

from ..core.linalg import dposv
from ..errors import InputError
from .euler import BATCH_ABA, EulerRollout, accelerations
from .state import FREE_FLYER, StateMultibody, root_joint

__all__ = ["Actuation", "ForwardDynamics", "InverseDynamics", "DynamicsData"]


class Actuation:
    """tau = S u. Full actuation (S = I, nu = nv) by default; `actuated` lists the velocity
    indices driven by a motor, for under-actuated robots."""

    def __init__(self, state: StateMultibody, actuated=None):
        nv = state.nv
        self.full = actuated is None
        if self.full:
            self.nu = nv
            self.S = np.eye(nv)
        else:
            idx = np.asarray(actuated, dtype=int).reshape(-1)
            if idx.size == 0 or idx.min() < 0 or idx.max() >= nv or len(set(idx.tolist())) != idx.size:
                raise InputError(f"actuated indices must be distinct, in [0, {nv}), got {idx.tolist()}")
            self.nu = idx.size
            self.S = np.zeros((nv, self.nu))
            self.S[idx, np.arange(self.nu)] = 1.0

    @classmethod
    def floating_base(cls, state: StateMultibody) -> "Actuation":
        """tau = [0_6; u], nu = nv - 6 (Crocoddyl's ActuationModelFloatingBase): every joint
        but the root free flyer is driven. InputError when joint 1 is not a free flyer."""
        model = state.model
        kind = root_joint(model)
        if kind != FREE_FLYER:
            raise InputError(f"a floating-base actuation needs a free-flyer root joint (JointModelFreeFlyer); "
                             f"this model's joint 1 ({model.names[1] if model.njoints > 1 else '-'}) is {kind}: "
                             "load the robot with its floating base, or use Actuation(state) / actuated=...")
        if model.nv <= 6:
            raise InputError(f"a floating-base actuation needs actuated joints besides the root; nv = {model.nv}")
        return cls(state, actuated=range(6, model.nv))

    @classmethod
    def matrix(cls, state: StateMultibody, S) -> "Actuation":
        """tau = S u with a constant S (nv, nu), any nu >= 1: e.g. the thrust matrix of a
        multicopter (pinddp.multibody.thrusters). Never `full`, so the solvers take the
        generic forward pass (the lean Euler one assumes S = I)."""
        S = np.array(S, dtype=float)
        if S.ndim != 2 or S.shape[0] != state.nv or S.shape[1] == 0 or not np.isfinite(S).all():
            raise InputError(f"an actuation matrix must be finite, ({state.nv}, nu) with nu >= 1, "
                             f"got shape {S.shape}")
        act = cls(state)
        S.setflags(write=False)  # shared by every knot's model
        act.full, act.nu, act.S = False, S.shape[1], S
        return act

    def tau(self, u: np.ndarray) -> np.ndarray:
        return u if self.full else self.S @ u


class DynamicsData:
    """Per-stack buffers. a: (N, nv); da_dx: (N, nv, ndx) = [da/dq, da/dv]; da_du: (N, nv, nu).
    Inverse dynamics also fills tau (N, nv) and dtau_dx (N, nv, ndx), dtau_du (N, nv, nu).
    reused: the last `evaluate` with derivatives took the values from the values-only pass
    before it at the same inputs (a forward pass's, which left the next states in the
    integrator's data too: pinddp.multibody.contacts)."""

    def __init__(self, model, N: int):
        nv, ndx, nu = model.state.nv, model.state.ndx, model.nu
        self.pin = model.state.model.createData()
        self.a = np.zeros((N, nv))
        self.da_dx = np.zeros((N, nv, ndx))
        self.da_du = np.zeros((N, nv, nu))
        self.tau = np.zeros((N, nv))
        self.dtau_dx = np.zeros((N, nv, ndx))
        self.dtau_du = np.zeros((N, nv, nu))
        self.M = np.zeros((nv, nv), order="F")  # mass-matrix scratch for LAPACK
        # M^-1 per knot when da/du = M^-1 S is not M^-1 itself (under-actuated)
        self.minv = self.da_du if nu == nv else np.zeros((N, nv, nv))
        self.reused = False


class ForwardDynamics:
    """a = ABA(q, v, S u)."""

    kind = "forward"

    def __init__(self, state: StateMultibody, actuation: Actuation | None = None):
        self.state = state
        self.actuation = actuation or Actuation(state)
        self.nu = self.actuation.nu

    def create_data(self, N: int) -> DynamicsData:
        return DynamicsData(self, N)

    def evaluate(self, data: DynamicsData, X, U, derivatives: bool, on_knot=None, rows=None):
        """Fill data.a (and with derivatives da_dx, da_du) for X: (N, nx), U: (N, nu);
        `rows` (a range) restricts the work to those knots (the forward pass steps one)."""
        rows = rows or range(X.shape[0])
        if derivatives:
            self._derivatives(data, X, U, rows, on_knot)
            return data
        model, pdata, nq, tau = self.state.model, data.pin, self.state.nq, self.actuation.tau
        for t in rows:
            q, v = X[t, :nq], X[t, nq:]
            accelerations(model, pdata, q, v, tau(U[t]), data.a[t], data.M)
            if on_knot is not None:  # CRBA + nle: LOCAL velocities, no world placements
                on_knot(t, q, v, pdata, False, False, True)
        return data

    def _derivatives(self, data, X, U, rows, on_knot):
        """da/dx, da/du by Pinocchio's ABA derivatives (a as a by-product): one call per
        knot, the torques and da/du = M^-1 S as stacks around the loop."""
        model, pdata, nq = self.state.model, data.pin, self.state.nq
        lo, hi, act = rows.start, rows.stop, self.actuation
        abad, a, minv = pin.computeABADerivatives, data.a, data.minv
        dq, dv = data.da_dx[:, :, :self.state.nv], data.da_dx[:, :, self.state.nv:]
        taus = U[lo:hi] if act.full else U[lo:hi] @ act.S.T
        # zip yields the rows as views in C (X[t], x[:nq] cost a Python-level call each)
        for t, q, v, tau in zip(rows, X[lo:hi, :nq], X[lo:hi, nq:], taus):
            dq[t], dv[t], minv[t] = abad(model, pdata, q, v, tau)
            a[t] = pdata.ddq
            if on_knot is not None:  # ABA derivatives: placements and joint Jacobians
                on_knot(t, q, v, pdata, True, True, False)
        if not act.full:
            np.matmul(minv[lo:hi], act.S, out=data.da_du[lo:hi])

    def one(self, data: DynamicsData, on_knot=None):
        """a_of(t, q, v, u) -> data.a[t]: `evaluate` (values only) of one knot with the
        lookups done once, for the forward pass (one call per knot and trial step)."""
        model, pdata, a_out, M = self.state.model, data.pin, data.a, data.M
        tau = None if self.actuation.full else self.actuation.tau
        acc = accelerations

        def a_of(t, q, v, u):
            a = acc(model, pdata, q, v, u if tau is None else tau(u), a_out[t], M)
            if on_knot is not None:
                on_knot(t, q, v, pdata, False, False, True)
            return a

        return a_of

    def euler_rollout(self, integ, kin, W, U, dt: float):
        """The fast symplectic-Euler forward pass of a run of knots (pinddp.multibody.euler),
        or None where it does not compute what `evaluate` does: under-actuation, joints
        with non-identity Lie-group Jacobians, kinematics other than frame placements.
        integ: the knots' IntegratorData; W, U: see `EulerRollout`."""
        if not (self.actuation.full and self.state.tangent_identity and kin.placements_only
                and (BATCH_ABA or dposv is not None)):
            return None
        return EulerRollout(self.state, integ, kin, W, U, dt)

    def quasi_static(self, x) -> np.ndarray:
        """The controls (nu,) that hold x = (q, v) at zero acceleration: RNEA(q, v, 0)
        through the actuation (least squares when under-actuated)."""
        model, nq = self.state.model, self.state.nq
        tau = pin.rnea(model, model.createData(), x[:nq], x[nq:], np.zeros(model.nv))
        return np.linalg.lstsq(self.actuation.S, tau, rcond=None)[0]


@functools.lru_cache(maxsize=16)
def triangle_indices(n: int):
    """(rows, cols) of the strict lower triangle of an (n, n) matrix and of its mirror
    (M[low] = M[up] completes a matrix of which Pinocchio filled the upper triangle)."""
    low = np.tril_indices(n, -1)
    return low, (low[1], low[0])


class InverseDynamics:
    """a = u; tau = RNEA(q, v, u). With an actuation tau = S w (w: the na motor commands),
    the joint effort w = S^+ tau (S^+ the pseudo-inverse, Crocoddyl's torque transform)
    and the un-actuated rows of tau (`unactuated`: where S S^+ has a zero diagonal) must
    vanish: an equality constraint (pinddp.multibody.effort.actuation_equality) that
    the Augmented Lagrangian imposes. Fully actuated (default): the effort is tau itself."""

    kind = "inverse"

    def __init__(self, state: StateMultibody, actuation: Actuation | None = None):
        self.state = state
        self.nu = state.nv
        self.actuation = actuation or Actuation(state)
        self.na = self.actuation.nu
        if self.actuation.full:
            self.Mtau, self.unactuated = None, np.zeros(0, dtype=int)
        else:
            self.Mtau = np.linalg.pinv(self.actuation.S)  # (na, nv)
            self.Mtau.setflags(write=False)
            # Crocoddyl's tau_set: a row of tau some command drives has a nonzero diagonal of S S^+
            projector = np.diag(self.actuation.S @ self.Mtau)
            self.unactuated = np.flatnonzero(np.abs(projector) < np.finfo(float).eps)
            if self.unactuated.size != state.nv - self.na:
                raise InputError(f"inverse dynamics needs an actuation whose un-actuated directions are rows "
                                 f"of tau: {self.unactuated.size} rows of S S^+ vanish, nv - nu = "
                                 f"{state.nv - self.na} (nv = {state.nv}, actuation nu = {self.na})")
        self.unactuated.setflags(write=False)

    def create_data(self, N: int) -> DynamicsData:
        """DynamicsData plus effort (N, na), deffort_dx (N, na, ndx), deffort_du (N, na, nu):
        views of tau, dtau_dx, dtau_du when fully actuated (no copy)."""
        data = DynamicsData(self, N)
        data.da_du[:] = np.eye(self.nu)
        if self.Mtau is None:
            data.effort, data.deffort_dx, data.deffort_du = data.tau, data.dtau_dx, data.dtau_du
        else:
            data.effort = np.zeros((N, self.na))
            data.deffort_dx = np.zeros((N, self.na, self.state.ndx))
            data.deffort_du = np.zeros((N, self.na, self.nu))
        return data

    def evaluate(self, data: DynamicsData, X, U, derivatives: bool, on_knot=None, rows=None):
        """Fill data.a = U, tau, effort (and with derivatives dtau_dx, dtau_du = M, deffort_*)
        for X: (N, nx), U: (N, nv); `rows` (a range) restricts the work to those knots."""
        model, pdata, nq, nv = self.state.model, data.pin, self.state.nq, self.state.nv
        rows = rows or range(X.shape[0])
        sl = slice(rows.start, rows.stop)
        data.a[sl] = U[sl]
        # zip yields the rows as views in C (X[t], x[:nq] cost a Python-level call each)
        knots = zip(rows, X[sl, :nq], X[sl, nq:], U[sl])
        if derivatives:
            rnead, tau = pin.computeRNEADerivatives, data.tau
            dq, dv, M = data.dtau_dx[:, :, :nv], data.dtau_dx[:, :, nv:], data.dtau_du
            for t, q, v, a in knots:
                dq[t], dv[t], M[t] = rnead(model, pdata, q, v, a)
                tau[t] = pdata.tau
                if on_knot is not None:  # RNEA derivatives: placements, Jacobians, velocities
                    on_knot(t, q, v, pdata, True, True, True)
            # Pinocchio fills M's upper triangle: the lower one mirrored for the whole stack
            low, up = triangle_indices(nv)
            M[sl, low[0], low[1]] = M[sl, up[0], up[1]]
        else:
            rnea, tau = pin.rnea, data.tau
            for t, q, v, a in knots:
                tau[t] = rnea(model, pdata, q, v, a)
                if on_knot is not None:  # RNEA: LOCAL velocities
                    on_knot(t, q, v, pdata, False, False, True)
        if self.Mtau is not None:  # the commands: w = S^+ tau, and their Jacobians
            np.matmul(data.tau[sl], self.Mtau.T, out=data.effort[sl])
            if derivatives:
                np.matmul(self.Mtau, data.dtau_dx[sl], out=data.deffort_dx[sl])
                np.matmul(self.Mtau, data.dtau_du[sl], out=data.deffort_du[sl])
        return data

    def one(self, data: DynamicsData, on_knot=None):
        """a_of(t, q, v, u) -> data.a[t] (= u): `evaluate` (values only) of one knot with the
        lookups done once, for the forward pass (tau and the effort as `evaluate` leaves them)."""
        model, pdata, rnea, a_out, tau, Mtau = self.state.model, data.pin, pin.rnea, data.a, data.tau, self.Mtau
        effort = data.effort

        def a_of(t, q, v, u):
            tau[t] = rnea(model, pdata, q, v, u)
            if Mtau is not None:
                np.dot(Mtau, tau[t], out=effort[t])
            if on_knot is not None:
                on_knot(t, q, v, pdata, False, False, True)
            a_out[t] = u
            return a_out[t]

        return a_of

    def euler_rollout(self, integ, kin, W, U, dt: float):
        """None: no fast forward pass (the generic `stepper` steps these knots)."""
        return None

    def quasi_static(self, x) -> np.ndarray:
        """The controls (nu,) that hold x at zero acceleration: zero accelerations."""
        return np.zeros(self.nu)
