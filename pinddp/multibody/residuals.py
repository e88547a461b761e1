"""Residuals r(x, u) and their Jacobians over a stack of knots (docs/design.md section 1).

Each residual writes, for N knots, `r` (N, nr) and the Jacobian blocks `Rq`, `Rv`
(N, nr, nv) and `Ru` (N, nr, nu); a block the residual does not depend on stays None.
References are plain attributes (`translation`, `reference`, ...) so they can be changed
between solves without rebuilding anything (MPC).

Per-knot references: the point references of FrameTranslationResidual,
FramePlacementResidual (its translation) and CoMPositionResidual
(pinddp.multibody.contact_residuals) may be a stack (N, 3) instead of (3,): row i is the
target of knot i of the N knots the residual's data covers. A model carrying one is a
whole segment of the problem (a run of knots sharing the model object, ShootingProblem.
segments): the solvers, rollouts and `ShootingProblem.step` evaluate a segment's knots in
order with one data of its N knots, so row i is the i-th knot of the segment. A data of
fewer knots (one knot alone, `ShootingProblem.knot_data(t)`) is made with their rows:
`ActionModel.create_data(n, rows)` puts them on its kinematics (`kin.rows`) and
`knot_reference` takes those rows. Every evaluation checks that it gets N rows (InputError
otherwise: e.g. the model repeated in a run of another length). The model is not changed.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.linalg import matvec
from ..core.request import KinematicsRequest
from ..core.residuals import Residual, ResidualData, diagonals
from ..errors import InputError
from ..validation import as_int, as_rotation, as_vector
from . import se3

__all__ = [
    "as_point_reference",
    "knot_reference",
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


def as_point_reference(value, name: str) -> np.ndarray:
    """A point reference [m]: (3,) for every knot, or a per-knot stack (N, 3), N >= 2 (any
    value of 3 entries is the (3,) one); a fresh array, entries finite (InputError)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = None  # as_vector words the error
    if a is None or a.size == 3 or a.ndim < 2:
        return as_vector(value, name, 3)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must have shape (3,) or (N, 3) (one row per knot of its segment), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be finite, got a stack with non-finite entries")
    return a.copy()


def knot_reference(reference: np.ndarray, kin, N: int, residual) -> np.ndarray:
    """The reference rows of the N knots evaluated: reference itself when it is (3,) or
    the data covers the whole segment, else its rows kin.rows (ActionModel.create_data's
    `rows`); InputError unless that gives N rows (a per-knot model in a segment of another
    length, or rows beyond the stack; `residual` names the culprit)."""
    if reference.ndim == 1:
        return reference
    rows = getattr(kin, "rows", None)
    if rows is not None:
        if rows.size and rows.max() >= reference.shape[0]:
            raise InputError(f"{_culprit(residual)}: knot rows up to {rows.max()} but the per-knot reference has "
                             f"{reference.shape[0]} rows")
        reference = reference[rows]
    if reference.shape[0] != N:
        raise InputError(f"{_culprit(residual)}: the per-knot reference has {reference.shape[0]} rows but "
                         f"is evaluated on {N} knots; a model with per-knot references must be used for exactly that many "
                         "consecutive knots (one segment), or its data made with the knots' rows")
    return reference


def _culprit(residual) -> str:
    """The residual's name in a message (made only for one: 3 us a call)."""
    return f"{residual.kind} residual" + (f" of frame {residual.frame_id}" if hasattr(residual, "frame_id") else "")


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
    """r = log6(M_ref^-1 oMf) (6: linear, angular; LOCAL); Rq = Jlog6(r) J_local.
    translation: (3,) or per-knot (N, 3) [m] (module docstring); rotation (3, 3)."""

    kind = "frame_placement"
    translation = _Checked(lambda self, v, name: as_point_reference(v, name))
    rotation = _Checked(lambda self, v, name: np.eye(3) if v is None else as_rotation(v, name))

    def __init__(self, state, nu: int, frame_id: int, translation=(0, 0, 0), rotation=None):
        super().__init__(state, nu, 6, frame_id)
        self.translation = translation
        self.rotation = rotation

    def create_data(self, N):
        data = ResidualData(self, N)
        data.minv, data.minv_key = None, None  # M_ref^-1 (4, 4) or (N, 4, 4) and its reference
        return data

    def _relative(self, data, kin):
        """M_ref^-1 oMf for the stack, (N, 4, 4): one batched product. M_ref^-1 is kept in
        the data while the reference's values stay the same (compared by value: a
        reference changed in place is seen too)."""
        p = knot_reference(self.translation, kin, data.r.shape[0], self)
        key = (p.tobytes(), p.shape, self.rotation.tobytes())
        if data.minv_key != key:
            Rt = self.rotation.T
            data.minv = np.tile(np.eye(4), (*p.shape[:-1], 1, 1))
            data.minv[..., :3, :3] = Rt
            data.minv[..., :3, 3] = -(Rt @ p.T).T  # -(Rt p) per row
            data.minv_key = key
        return np.matmul(data.minv, kin.H[self.frame_id])

    def calc(self, data, kin, X, U):
        se3.log6(self._relative(data, kin), out=data.r)

    def calc_diff(self, data, kin, X, U):
        _, Jl = se3.log6_and_jacobian(self._relative(data, kin), out_r=data.r)
        np.matmul(Jl, kin.J[self.frame_id], out=data.Rq)


class FrameTranslationResidual(_FrameResidual):
    """r = p_f - p_ref (world); Rq = R_f J_local[:3]. translation: p_ref (3,) or per-knot
    (N, 3) [m] (module docstring: row i for knot i of the segment)."""

    kind = "frame_translation"
    translation = _Checked(lambda self, v, name: as_point_reference(v, name))

    def __init__(self, state, nu: int, frame_id: int, translation=(0, 0, 0)):
        super().__init__(state, nu, 3, frame_id)
        self.translation = translation

    def _reference(self, data, kin):
        return knot_reference(self.translation, kin, data.r.shape[0], self)

    def calc(self, data, kin, X, U):
        np.subtract(kin.H[self.frame_id][:, :3, 3], self._reference(data, kin), out=data.r)

    def calc_diff(self, data, kin, X, U):
        H = kin.H[self.frame_id]
        np.subtract(H[:, :3, 3], self._reference(data, kin), out=data.r)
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
    xu_only = True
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
        data.at = None  # the bytes of (X, reference) that r holds
        return data

    def calc(self, data, kin, X, U):
        nq, nv = self.state.nq, self.nv
        ref = self.reference
        data.r[:, :nv] = self.state.difference_q(ref[:nq], X[:, :nq])
        np.subtract(X[:, nq:], ref[nq:], out=data.r[:, nv:])
        data.at = X.tobytes() + ref.tobytes()

    def calc_diff(self, data, kin, X, U):
        # r as the last calc left it when that was at the same X and reference (the
        # solver linearizes the trial whose costs it has just evaluated): a floating base's
        # q (-) q_ref is one Pinocchio call a knot, some 50 us on the talos jump's 26 knots
        if data.at != X.tobytes() + self.reference.tobytes():
            self.calc(data, kin, X, U)
        c = self.state.lie_nv
        if c:  # d(q (-) q_ref)/dq on its first c entries, the identity elsewhere (create_data)
            model, nq = self.state.lead_model, self.state.lead_nq
            qref, dd, arg1 = self.reference[:nq], pin.dDifference, pin.ARG1
            for q, J in zip(X[:, :nq], data.Rq[:, :c, :c]):  # (rows as views made in C)
                J[:] = dd(model, qref, q, arg1)

    def add_gauss_newton(self, data, w, L):
        if not self.state.tangent_identity:
            return self._add_block_diagonal(data, w, data.r, None, L)
        L.Lx += w * data.r
        diagonals(L.Lxx)[...] += w

    def add_activation_gauss_newton(self, data, w, Ar, Arr, L):
        if self.state.tangent_identity:
            return super().add_activation_gauss_newton(data, w, Ar, Arr, L)
        return self._add_block_diagonal(data, w, Ar, Arr, L)

    def _add_block_diagonal(self, data, w, Ar, Arr, L):
        """The Gauss-Newton terms for the Jacobian diag(Jc, I) (Jc (N, c, c): the top left
        of data.Rq, c = state.lie_nv), the generic products with its zero and identity
        blocks left out (free flyer: 24 -> 8 us a knot on anymal; products of the root's
        6 x 6 block only, not nv x nv: 44 -> 26 us on a 9-knot talos_legs segment); Arr
        None: the quadratic (Arr = 1)."""
        c = self.state.lie_nv
        g = w * Ar
        Jc = data.Rq[:, :c, :c]
        Jt = np.ascontiguousarray(Jc.transpose(0, 2, 1))
        L.Lx[:, :c] += matvec(Jt, g[:, :c])
        L.Lx[:, c:] += g[:, c:]
        if Arr is None:
            H = np.matmul(Jt, Jc)
            H *= w
            diagonals(L.Lxx)[:, c:] += w
        else:
            S = w * Arr
            H = np.matmul(Jt, S[:, :c, None] * Jc)
            diagonals(L.Lxx)[:, c:] += S[:, c:]
        L.Lxx[:, :c, :c] += H


class ControlResidual(Residual):
    """r = u - u_ref."""

    kind = "control"
    uses_u = True
    xu_only = True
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

    def add_activation_gauss_newton(self, data, w, Ar, Arr, L):  # Ru = I: no products
        L.Lu += w * Ar
        diagonals(L.Luu)[...] += w * Arr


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
