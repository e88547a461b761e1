"""Continuous-time multibody dynamics a = f(q, v, u), evaluated for a stack of knots.

Two models, one interface (`evaluate` over a stack, Pinocchio called once per knot):

- `ForwardDynamics`: controls are actuation inputs, `tau = S u` (`Actuation`), and
  `a = ABA(q, v, tau)`; Jacobians from `pin.computeABADerivatives`. The model's armature
  is part of Pinocchio's mass matrix in ABA, as in Crocoddyl.
- `InverseDynamics`: controls are joint accelerations, `a = u`; the torque
  `tau = RNEA(q, v, a)` and its Jacobians (`pin.computeRNEADerivatives`) are kept in the
  data for torque-limit constraints.

After `evaluate` has run a knot, Pinocchio's data holds that knot's kinematics (joint
placements, velocities and, with derivatives, joint Jacobians): `on_knot(t, q, v)` is
called right then so costs can read frames without another kinematics pass.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InputError
from .state import StateMultibody

try:  # LAPACK directly (numpy.linalg costs more per call than the 7x7 solve itself)
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy is optional
    _dposv = None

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

    def tau(self, u: np.ndarray) -> np.ndarray:
        return u if self.full else self.S @ u


class DynamicsData:
    """Per-stack buffers. a: (N, nv); da_dx: (N, nv, ndx) = [da/dq, da/dv]; da_du: (N, nv, nu).
    Inverse dynamics also fills tau (N, nv) and dtau_dx (N, nv, ndx), dtau_du (N, nv, nu)."""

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


def _accelerations(model, pdata, q, v, tau, M, out):
    """out <- M(q)^-1 (tau - nle(q, v)), the accelerations ABA computes (the CRBA mass
    matrix includes the armature, as ABA does; they agree to round-off). From Python,
    crba + nonLinearEffects + one LAPACK solve cost less than half of `pin.aba`
    (3.4 vs 7.8 us on talos_arm), and the forward pass calls it for every knot and trial.
    Leaves the LOCAL joint velocities in pdata, not the world placements."""
    if _dposv is None:
        out[:] = pin.aba(model, pdata, q, v, tau)
        return out
    M[:] = pin.crba(model, pdata, q)
    np.subtract(tau, pin.nonLinearEffects(model, pdata, q, v), out=out)
    if _dposv(M, out, 0, 1, 1)[2] != 0:  # not positive definite: let ABA say what it gives
        out[:] = pin.aba(model, pdata, q, v, tau)
    return out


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
        model, pdata = self.state.model, data.pin
        nq, nv = self.state.nq, self.state.nv
        act = self.actuation
        if derivatives and rows is None and act.full:  # the common case, lean: per-knot Python is its cost
            abad, a, du = pin.computeABADerivatives, data.a, data.da_du
            dq, dv = data.da_dx[:, :, :nv], data.da_dx[:, :, nv:]
            # zip yields the rows as views in C (X[t], x[:nq] cost a Python-level call each)
            for t, (q, v, u) in enumerate(zip(X[:, :nq], X[:, nq:], U)):
                dq[t], dv[t], du[t] = abad(model, pdata, q, v, u)
                a[t] = pdata.ddq
                if on_knot is not None:
                    on_knot(t, q, v, pdata, True, True, False)
            return data
        for t in rows or range(X.shape[0]):
            q, v = X[t, :nq], X[t, nq:]
            tau = act.tau(U[t])
            if derivatives:
                da_dq, da_dv, minv = pin.computeABADerivatives(model, pdata, q, v, tau)
                data.a[t] = pdata.ddq
                data.da_dx[t, :, :nv] = da_dq
                data.da_dx[t, :, nv:] = da_dv
                data.da_du[t] = minv if act.full else minv @ act.S
            else:
                _accelerations(model, pdata, q, v, tau, data.M, data.a[t])
            if on_knot is not None:  # ABA: LOCAL velocities; its derivatives: placements + Jacobians
                on_knot(t, q, v, pdata, derivatives, derivatives, not derivatives)
        return data

    def one(self, data: DynamicsData, on_knot=None):
        """a_of(t, q, v, u) -> data.a[t]: `evaluate` (values only) of one knot with the
        lookups done once, for the forward pass (one call per knot and trial step)."""
        model, pdata, a_out, M = self.state.model, data.pin, data.a, data.M
        tau = None if self.actuation.full else self.actuation.tau
        acc = _accelerations

        def a_of(t, q, v, u):
            a = acc(model, pdata, q, v, u if tau is None else tau(u), M, a_out[t])
            if on_knot is not None:
                on_knot(t, q, v, pdata, False, False, True)
            return a

        return a_of


class InverseDynamics:
    """a = u; tau = RNEA(q, v, u) kept for torque limits (fully actuated robots)."""

    kind = "inverse"

    def __init__(self, state: StateMultibody):
        self.state = state
        self.nu = state.nv

    def create_data(self, N: int) -> DynamicsData:
        data = DynamicsData(self, N)
        data.da_du[:] = np.eye(self.nu)
        return data

    def evaluate(self, data: DynamicsData, X, U, derivatives: bool, on_knot=None, rows=None):
        model, pdata = self.state.model, data.pin
        nq, nv = self.state.nq, self.state.nv
        for t in rows or range(X.shape[0]):
            data.a[t] = U[t]
            q, v = X[t, :nq], X[t, nq:]
            if derivatives:
                dtau_dq, dtau_dv, M = pin.computeRNEADerivatives(model, pdata, q, v, U[t])
                data.tau[t] = pdata.tau
                data.dtau_dx[t, :, :nv] = dtau_dq
                data.dtau_dx[t, :, nv:] = dtau_dv
                data.dtau_du[t] = np.triu(M) + np.triu(M, 1).T
            else:
                data.tau[t] = pin.rnea(model, pdata, q, v, U[t])
            if on_knot is not None:  # RNEA: LOCAL velocities; its derivatives: everything
                on_knot(t, q, v, pdata, derivatives, derivatives, True)
        return data
