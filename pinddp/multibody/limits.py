"""Box limits on the state and controls: joint positions, joint velocities, torques, and
a frame's world position inside a box (`FrameBox`), as Constraint models
(pinddp.core.constraints) with constant Jacobians or the inverse-dynamics torque Jacobians.

- `JointPositionLimits`: lower <= q <= upper on joints with nq == nv (revolute,
  prismatic, ...); joints whose configuration is not a plain vector (continuous joints
  stored as (cos, sin), free flyers, spherical joints) have no position limits here.
- `JointVelocityLimits`: lower <= v <= upper (default -velocityLimit, velocityLimit).
- `TorqueLimits`: on u (forward dynamics) or on tau = RNEA(q, v, u) (inverse dynamics);
  default +-effortLimit.
- `FrameBox`: lower <= p_frame <= upper (world).

Bounds that are infinite (or larger than 1e10 in magnitude, Pinocchio's "no limit") are
skipped. A URDF effort or velocity limit of 0 (what exporters write when there is none,
e.g. the stock double_pendulum) is no bound to enforce: when a default (URDF) bound is
asked for such a joint, the constraint refuses it naming the joint (give lower / upper,
or leave the joint out with `joints`), rather than dropping it silently.
"""
from __future__ import annotations

import numpy as np

from ..core.constraints import Constraint
from ..errors import InputError, JointNotFound, closest, names_list
from ..validation import as_vector
from ..core.request import KinematicsRequest
from .state import FREE_FLYER, root_joint

__all__ = ["JointPositionLimits", "JointVelocityLimits", "TorqueLimits", "FrameBox"]

_NO_LIMIT = 1e10  # |bound| at or above it: no bound (Pinocchio's default limits are ~1.8e308)


def _bounds(value, n, default, name):
    """(n,) bound vector: `value`, or `default` when None; +-inf allowed, NaN not."""
    return as_vector(default if value is None else value, name, n, allow_inf=True)


def _finite(b):
    return np.isfinite(b) & (np.abs(b) < _NO_LIMIT)


def _bound_text(box, row: int, g: float, what: str) -> str:
    """'<what> is <value>, <amount> below its lower bound <bound>' for row `row` of a box
    constraint (rows, sign, lower, upper as _Box sets them) whose value there is g < 0."""
    i, lower = int(box.rows[row]), box.sign[row] > 0
    bound = box.lower[i] if lower else box.upper[i]
    value = bound + g if lower else bound - g
    side = "below its lower" if lower else "above its upper"
    return f"{what} is {value:.6g}, {-g:.3g} {side} bound {bound:.6g}"


class _Box(Constraint):
    """lower <= y(x, u) <= upper on selected entries of a vector y, as rows
    g = [y_i - lower_i ; upper_i - y_i] (finite bounds only)."""

    def _set_rows(self, idx, lower, upper):
        lo_i = [i for i in idx if _finite(lower[i])]
        hi_i = [i for i in idx if _finite(upper[i])]
        for i in idx:
            if _finite(lower[i]) and _finite(upper[i]) and lower[i] > upper[i]:
                raise InputError(f"{self.name}: lower bound {lower[i]} > upper bound {upper[i]} at entry {i}")
        self.rows = np.array(lo_i + hi_i, dtype=int)   # entry of y per row
        self.sign = np.concatenate([np.ones(len(lo_i)), -np.ones(len(hi_i))])
        self.offset = np.concatenate([-lower[lo_i], upper[hi_i]]) if (lo_i or hi_i) else np.zeros(0)
        self.nc = len(self.rows)
        self.lower, self.upper = lower, upper

    def _values(self, data, y):
        np.multiply(y[:, self.rows], self.sign, out=data.g)
        data.g += self.offset

    def entry_name(self, i: int) -> str:
        """What entry i of y is, for messages."""
        return f"entry {i}"

    def describe(self, row, g):
        return _bound_text(self, row, g, self.entry_name(int(self.rows[row])))


class JointPositionLimits(_Box):
    """lower <= q <= upper (nq vectors; default the URDF limits) on joints with nq == nv."""

    kind = "joint_position_limits"

    def __init__(self, state, nu, lower=None, upper=None, joints=None, name=None):
        super().__init__(state, nu, 0, name)
        model = state.model
        defaults = lower is None or upper is None
        lower = _bounds(lower, model.nq, model.lowerPositionLimit, "lower")
        upper = _bounds(upper, model.nq, model.upperPositionLimit, "upper")
        ids = _joint_ids(model, joints)
        qi, self.vidx = [], {}
        for j in ids:
            jm = model.joints[j]
            if jm.nq != jm.nv:
                continue
            for k in range(jm.nq):
                i = jm.idx_q + k
                if defaults and model.lowerPositionLimit[i] == model.upperPositionLimit[i]:
                    raise InputError(f"{self.name}: the URDF gives joint {model.names[j]!r} the position range "
                                     f"[{model.lowerPositionLimit[i]:g}, {model.upperPositionLimit[i]:g}], i.e. none; {_GIVE_BOUNDS}")
                qi.append(i)
                self.vidx[i] = jm.idx_v + k
        self._set_rows(qi, lower, upper)

    def entry_name(self, i):
        return f"joint {_joint_of(self.state.model, i, True)!r} position q[{i}]"

    def create_data(self, N):
        d = super().create_data(N)
        for r, (i, s) in enumerate(zip(self.rows, self.sign)):
            d.Gx[:, r, self.vidx[int(i)]] = s
        return d

    def calc(self, data, ad, X, U=None):
        self._values(data, X[:, : self.state.nq])

    calc_diff = calc


def _urdf_default(model, limit, what: str, idx, name: str) -> np.ndarray:
    """The URDF's velocity or effort limit (nv,) as a default bound; InputError naming
    the first selected joint (velocity indices idx) whose URDF value is <= 0."""
    limit = np.asarray(limit, dtype=float)
    for i in idx:
        if not limit[i] > 0:
            joint = _joint_of(model, i, False)
            raise InputError(f"{name}: the URDF gives joint {joint!r} {what} limit {limit[i]:g}, i.e. none; "
                             f"{_GIVE_BOUNDS}")
    return limit


_GIVE_BOUNDS = "give lower and upper for it, or leave it out with joints = [...]"


class JointVelocityLimits(_Box):
    """lower <= v <= upper (nv vectors; default -velocityLimit, velocityLimit)."""

    kind = "joint_velocity_limits"

    def __init__(self, state, nu, lower=None, upper=None, joints=None, name=None):
        super().__init__(state, nu, 0, name)
        model = state.model
        idx = _v_indices(model, joints)
        vmax = None if (lower is not None and upper is not None) else \
            _urdf_default(model, model.velocityLimit, "a velocity", idx, self.name)
        upper = _bounds(upper, model.nv, vmax, "upper")
        lower = _bounds(lower, model.nv, None if vmax is None else -vmax, "lower")
        self._set_rows(idx, lower, upper)

    def entry_name(self, i):
        return f"joint {_joint_of(self.state.model, i, False)!r} velocity v[{i}]"

    def create_data(self, N):
        d = super().create_data(N)
        nv = self.state.nv
        for r, (i, s) in enumerate(zip(self.rows, self.sign)):
            d.Gx[:, r, nv + int(i)] = s
        return d

    def calc(self, data, ad, X, U=None):
        self._values(data, X[:, self.state.nq :])

    calc_diff = calc


class TorqueLimits(_Box):
    """lower <= tau <= upper. Forward dynamics: tau = S u, the rows bound u (default
    +-effortLimit of the actuated joints); inverse dynamics: tau = RNEA(q, v, u) from the
    knot's dynamics data, Jacobians dtau_dx, dtau_du. Running knots only."""

    kind = "torque_limits"
    uses_u = True

    def __init__(self, state, dynamics, lower=None, upper=None, joints=None, name=None):
        super().__init__(state, dynamics.nu, 0, name)
        model = state.model
        self.inverse = dynamics.kind == "inverse"
        if self.inverse:
            n, vsel = model.nv, _v_indices(model, joints)
            act, joint_idx = np.arange(n), vsel
        else:
            drives = _joint_torques(model, dynamics.actuation.S)
            n = dynamics.nu
            if joints is None:
                vsel = list(range(n))
            else:  # the controls that are torques of the named joints
                keep = set(_v_indices(model, joints))
                vsel = [i for i in range(n) if drives[i] is not None and drives[i] in keep]
            general = [i for i in vsel if drives[i] is None]
            if general and (lower is None or upper is None):
                raise InputError(
                    f"{self.name}: control {general[0]} is not a joint torque (its column of the actuation "
                    f"matrix is not a joint's unit vector: e.g. a thrust), so the URDF's effort limits do not "
                    f"bound it; give lower and upper for all nu = {n} controls, or joints = [...] to bound "
                    f"joint torques only (thrusts: thrust_limits)")
            act = np.array([0 if d is None else d for d in drives], dtype=int)
            joint_idx = [drives[i] for i in vsel if drives[i] is not None]
        default = None
        if lower is None or upper is None:  # (general controls have none: refused above)
            default = _urdf_default(model, model.effortLimit, "an effort", joint_idx, self.name)[act]
        self.uses_x = self.inverse
        upper = _bounds(upper, n, default, "upper")
        lower = _bounds(lower, n, None if default is None else -default, "lower")
        self._set_rows(vsel, lower, upper)

    def create_data(self, N):
        d = super().create_data(N)
        if not self.inverse:
            for r, (i, s) in enumerate(zip(self.rows, self.sign)):
                d.Gu[:, r, int(i)] = s
        return d

    def calc(self, data, ad, X, U=None):
        if U is None:
            raise InputError(f"{self.name}: torque limits need controls (running knots only)")
        self._values(data, ad.dyn.tau if self.inverse else U)

    def calc_diff(self, data, ad, X, U=None):
        self.calc(data, ad, X, U)
        if self.inverse:
            s = self.sign[None, :, None]
            np.multiply(ad.dyn.dtau_dx[:, self.rows, :], s, out=data.Gx)
            np.multiply(ad.dyn.dtau_du[:, self.rows, :], s, out=data.Gu)


def _joint_torques(model, S) -> list:
    """For each control u_i (column i of tau = S u): the joint velocity index it is the
    torque of, or None for a general column (e.g. a thrust, which S mixes into the base's
    wrench). A selection S (every column a distinct unit vector: the actuated joints) drives
    its joints; in a general S only the unit columns on joints other than a free-flyer root do
    (a rotor's thrust can be a unit vector on the base's z)."""
    units = []  # the row of each column that is a unit vector, else None
    for col in np.asarray(S).T:
        nz = np.flatnonzero(col)
        units.append(int(nz[0]) if nz.size == 1 and col[nz[0]] == 1.0 else None)
    if None not in units and len(set(units)) == len(units):
        return units
    base = model.joints[1].nv if root_joint(model) == FREE_FLYER else 0  # the root's dofs come first
    return [None if u is None or u < base else u for u in units]


def _joint_of(model, i: int, configuration: bool) -> str:
    """The name of the joint owning configuration (or velocity) index i."""
    for j in range(1, model.njoints):
        jm = model.joints[j]
        start, n = (jm.idx_q, jm.nq) if configuration else (jm.idx_v, jm.nv)
        if start <= i < start + n:
            return model.names[j]
    return f"#{i}"


def _joint_ids(model, joints):
    if joints is None:
        return list(range(1, model.njoints))
    valid = list(model.names[1:])
    ids = []
    for j in joints:
        if not isinstance(j, str) or not model.existJointName(j):
            raise JointNotFound(f"no joint {j!r}{closest(j, valid)}; valid joints: {names_list(valid)}")
        ids.append(model.getJointId(j))
    return ids


def _v_indices(model, joints):
    out = []
    for j in _joint_ids(model, joints):
        jm = model.joints[j]
        out.extend(range(jm.idx_v, jm.idx_v + jm.nv))
    return out


class FrameBox(Constraint):
    """lower <= p_f <= upper: a frame's world position inside a box (rows for finite
    bounds: p - lower, upper - p)."""

    kind = "frame_box"

    def __init__(self, state, nu, frame_id, lower, upper, name=None):
        super().__init__(state, nu, 0, name)
        self.frame_id = int(frame_id)
        lower = _bounds(lower, 3, np.full(3, -np.inf), "lower")
        upper = _bounds(upper, 3, np.full(3, np.inf), "upper")
        box = _Box(state, nu, 0, self.name)
        box._set_rows([0, 1, 2], lower, upper)
        self.rows, self.sign, self.offset, self.nc = box.rows, box.sign, box.offset, box.nc
        self.lower, self.upper = lower, upper

    def request(self):
        req = KinematicsRequest()
        req.placement.add(self.frame_id)
        return req

    def describe(self, row, g):
        frame = self.state.model.frames[self.frame_id].name
        return _bound_text(self, row, g, f"frame {frame!r} world {'xyz'[int(self.rows[row])]} [m]")

    def calc(self, data, ad, X, U=None):
        p = ad.kin.H[self.frame_id][:, :3, 3]
        np.multiply(p[:, self.rows], self.sign, out=data.g)
        data.g += self.offset

    def calc_diff(self, data, ad, X, U=None):
        self.calc(data, ad, X, U)
        H, J = ad.kin.H[self.frame_id], ad.kin.J[self.frame_id]
        Jw = np.matmul(H[:, :3, :3], J[:, :3, :])
        nv = self.state.nv
        data.Gx[:, :, :nv] = Jw[:, self.rows, :] * self.sign[None, :, None]
