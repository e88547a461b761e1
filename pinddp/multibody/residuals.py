"""Residuals r(x, u) and their Jacobians over a stack of knots (docs/design.md section 1).

Each residual writes, for N knots, `r` (N, nr) and the Jacobian blocks `Rq`, `Rv`
(N, nr, nv) and `Ru` (N, nr, nu); a block the residual does not depend on stays None.
References are plain attributes (`translation`, `reference`, ...) so they can be changed
between solves without rebuilding anything (MPC).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.request import KinematicsRequest
from ..core.residuals import Residual, ResidualData, diagonals
from ..errors import InputError
from ..validation import as_int, as_rotation, as_vector
from . import se3

__all__ = [
    "FramePlacementResidual",
    "FrameTranslationResidual",
    "FrameRotationResidual",
    "FrameVelocityResidual",
    "StateResidual",
    "ControlResidual",
    "ControlGravityResidual",
    "RESIDUAL_KINDS",
]


class _Checked:
    """A reference attribute (translation, rotation, ...) validated on every assignment,
    so a reference changed between solves (MPC) is checked as at construction."""

    def __init__(self, check):
        self.check = check

    def __set_name__(self, owner, name):
        self.name, self.slot = name, "_" + name

    def __get__(self, obj, owner=None):
        return self if obj is None else obj.__dict__[self.slot]

    def __set__(self, obj, value):
        obj.__dict__[self.slot] = self.check(obj, value, self.name)


def _frame_id(state, frame_id) -> int:
    fid = as_int(frame_id, "frame id")
    if not (0 <= fid < state.model.nframes):
        raise InputError(f"frame id {frame_id} out of range [0, {state.model.nframes})")
    return fid


class _FrameResidual(Residual):
    uses_q = True

    def __init__(self, state, nu: int, nr: int, frame_id: int):
        super().__init__(state, nu, nr)
        self.frame_id = _frame_id(state, frame_id)

    def request(self):
        req = KinematicsRequest()
        req.placement.add(self.frame_id)
        return req


class FramePlacementResidual(_FrameResidual):
    """r = log6(M_ref^-1 oMf) (6: linear, angular; LOCAL); Rq = Jlog6(r) J_local."""

    kind = "frame_placement"
    translation = _Checked(lambda self, v, name: as_vector(v, name, 3))
    rotation = _Checked(lambda self, v, name: np.eye(3) if v is None else as_rotation(v, name))

    def __init__(self, state, nu: int, frame_id: int, translation=(0, 0, 0), rotation=None):
        super().__init__(state, nu, 6, frame_id)
        self.translation = translation
        self.rotation = rotation

    def create_data(self, N):
        data = ResidualData(self, N)
        data.minv, data.minv_key = np.eye(4), None  # M_ref^-1 and the reference it was made from
        return data

    def _relative(self, data, kin):
        """M_ref^-1 oMf for the stack, (N, 4, 4): one batched product. M_ref^-1 is kept in
        the data while the reference's values stay the same (compared by value: a
        reference changed in place is seen too)."""
        key = (self.translation.tobytes(), self.rotation.tobytes())
        if data.minv_key != key:
            Rt = self.rotation.T
            data.minv[:3, :3] = Rt
            data.minv[:3, 3] = -(Rt @ self.translation)
            data.minv_key = key
        return np.matmul(data.minv, kin.H[self.frame_id])

    def calc(self, data, kin, X, U):
        se3.log6(self._relative(data, kin), out=data.r)

    def calc_diff(self, data, kin, X, U):
        _, Jl = se3.log6_and_jacobian(self._relative(data, kin), out_r=data.r)
        np.matmul(Jl, kin.J[self.frame_id], out=data.Rq)


class FrameTranslationResidual(_FrameResidual):
    """r = p_f - p_ref (world); Rq = R_f J_local[:3]."""

    kind = "frame_translation"
    translation = _Checked(lambda self, v, name: as_vector(v, name, 3))

    def __init__(self, state, nu: int, frame_id: int, translation=(0, 0, 0)):
        super().__init__(state, nu, 3, frame_id)
        self.translation = translation

    def calc(self, data, kin, X, U):
        np.subtract(kin.H[self.frame_id][:, :3, 3], self.translation, out=data.r)

    def calc_diff(self, data, kin, X, U):
        H = kin.H[self.frame_id]
        np.subtract(H[:, :3, 3], self.translation, out=data.r)
        np.matmul(H[:, :3, :3], kin.J[self.frame_id][:, :3, :], out=data.Rq)


class FrameRotationResidual(_FrameResidual):
    """r = log3(R_ref^T R_f); Rq = Jlog3(r) J_local[3:]."""

    kind = "frame_rotation"
    rotation = _Checked(lambda self, v, name: np.eye(3) if v is None else as_rotation(v, name))

    def __init__(self, state, nu: int, frame_id: int, rotation=None):
        super().__init__(state, nu, 3, frame_id)
        self.rotation = rotation

    def calc(self, data, kin, X, U):
        se3.log3(np.matmul(self.rotation.T, kin.H[self.frame_id][:, :3, :3]), out=data.r)

    def calc_diff(self, data, kin, X, U):
        Rrel = np.matmul(self.rotation.T, kin.H[self.frame_id][:, :3, :3])
        _, Jl = se3.log3_and_jacobian(Rrel, out_r=data.r)
        np.matmul(Jl, kin.J[self.frame_id][:, 3:, :], out=data.Rq)


class FrameVelocityResidual(Residual):
    """r = v_f - v_ref (LOCAL spatial velocity, 6: linear, angular)."""

    kind = "frame_velocity"
    uses_q = uses_v = True
    velocity = _Checked(lambda self, v, name: as_vector(v, name, 6))

    def __init__(self, state, nu: int, frame_id: int, velocity=(0, 0, 0, 0, 0, 0)):
        super().__init__(state, nu, 6)
        self.frame_id = _frame_id(state, frame_id)
        self.velocity = velocity

    def request(self):
        req = KinematicsRequest()
        req.velocity.add(self.frame_id)
        return req

    def calc(self, data, kin, X, U):
        np.subtract(kin.vf[self.frame_id], self.velocity, out=data.r)

    def calc_diff(self, data, kin, X, U):
        self.calc(data, kin, X, U)
        data.Rq[:] = kin.dvf_dq[self.frame_id]
        data.Rv[:] = kin.dvf_dv[self.frame_id]


class StateResidual(Residual):
    """r = x (-) x_ref = (q (-) q_ref, v - v_ref)."""

    kind = "state"
    uses_q = uses_v = True
    reference = _Checked(lambda self, v, name: self.state.zero() if v is None
                         else self.state.check(v, "state reference").copy())

    def __init__(self, state, nu: int, reference=None):
        super().__init__(state, nu, state.ndx)
        self.reference = reference

    def create_data(self, N):
        data = ResidualData(self, N)
        nv = self.nv
        data.Rq[:, :nv, :] = np.eye(nv)  # fixed parts of the Jacobian
        data.Rv[:, nv:, :] = np.eye(nv)
        return data

    def calc(self, data, kin, X, U):
        nq, nv = self.state.nq, self.nv
        ref = self.reference
        data.r[:, :nv] = self.state.difference_q(ref[:nq], X[:, :nq])
        np.subtract(X[:, nq:], ref[nq:], out=data.r[:, nv:])

    def calc_diff(self, data, kin, X, U):
        self.calc(data, kin, X, U)
        if not self.state.tangent_identity:  # d(q (-) q_ref)/dq only (half of Jdifference_q's calls)
            model, nq, Rq = self.state.model, self.state.nq, data.Rq
            qref, dd, arg1 = self.reference[:nq], pin.dDifference, pin.ARG1
            for t in range(X.shape[0]):
                Rq[t, : self.nv, :] = dd(model, qref, X[t, :nq], arg1)

    def add_gauss_newton(self, data, w, L):
        if not self.state.tangent_identity:
            return super().add_gauss_newton(data, w, L)
        L.Lx += w * data.r
        diagonals(L.Lxx)[...] += w


class ControlResidual(Residual):
    """r = u - u_ref."""

    kind = "control"
    uses_u = True
    reference = _Checked(lambda self, v, name: np.zeros(self.nu) if v is None
                         else as_vector(v, "control reference", self.nu))

    def __init__(self, state, nu: int, reference=None):
        super().__init__(state, nu, nu)
        self.reference = reference

    def create_data(self, N):
        """Ru = I: the Jacobian in u is constant, written once."""
        data = ResidualData(self, N)
        data.Ru[:] = np.eye(self.nu)
        return data

    def calc(self, data, kin, X, U):
        np.subtract(U, self.reference, out=data.r)

    calc_diff = calc

    def add_gauss_newton(self, data, w, L):
        L.Lu += w * data.r
        diagonals(L.Luu)[...] += w


class ControlGravityResidual(Residual):
    """r = u - g(q) (fully actuated: nu = nv)."""

    kind = "control_gravity"
    uses_q = uses_u = True

    def __init__(self, state, nu: int):
        if nu != state.nv:
            raise InputError(f"control_gravity needs full actuation (nu = nv = {state.nv}), got nu = {nu}")
        super().__init__(state, nu, nu)

    def request(self):
        req = KinematicsRequest()
        req.gravity = True
        return req

    create_data = ControlResidual.create_data  # Ru = I, as for u - u_ref

    def calc(self, data, kin, X, U):
        np.subtract(U, kin.g, out=data.r)

    def calc_diff(self, data, kin, X, U):
        np.subtract(U, kin.g, out=data.r)
        np.negative(kin.dg_dq, out=data.Rq)


RESIDUAL_KINDS = {
    cls.kind: cls
    for cls in (
        FramePlacementResidual,
        FrameTranslationResidual,
        FrameRotationResidual,
        FrameVelocityResidual,
        StateResidual,
        ControlResidual,
        ControlGravityResidual,
    )
}
