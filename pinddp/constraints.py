"""Hard constraints g(x, u) >= 0 (inequalities) or h(x, u) = 0 (equalities), batched over knots.

A constraint model is like a residual: `create_data(N)` allocates, `calc(data, ad, X, U)`
fills `data.g` (N, nc) and `calc_diff` also the analytic Jacobians `data.Gx` (N, nc, ndx)
(tangent space: [d/dq, d/dv]) and `data.Gu` (N, nc, nu). `ad` is the knot's ActionData,
whose `kin` holds the frames requested through `request()` and whose `dyn` holds the
inverse-dynamics torques. `U=None` marks the terminal knot. The solvers never see these
models directly: `pinddp.al.AugmentedLagrangian` turns them into a penalty on the cost.

Kinds (`build_constraints` parses DESIGN's [[constraint]] tables into them):

- `JointPositionLimits`: lower <= q <= upper on joints with nq == nv (revolute,
  prismatic, ...); joints whose configuration is not a plain vector (continuous joints
  stored as (cos, sin), free flyers, spherical joints) have no position limits here.
- `JointVelocityLimits`: lower <= v <= upper (default -velocityLimit, velocityLimit).
- `TorqueLimits`: on u (forward dynamics) or on tau = RNEA(q, v, u) (inverse dynamics);
  default +-effortLimit.
- `ObstacleAvoidance` (kind "obstacle"): signed distance between each robot collision
  geometry (robot.collision_model) and a sphere / box / capsule obstacle >= margin; closed
  forms over all knots for sphere and capsule primitives, coal for the other pairs;
  `FrameSpheresObstacle` (an obstacle table with `spheres = [{frame, radius, offset}]`):
  the cheaper closed form for spheres attached to frames.
- `FrameBox`: lower <= p_frame <= upper (world).
- `ResidualEquality`: h = r(x, u) for any residual: terminal frame translation/placement.
- `PythonConstraint`: user functions g(x, u) and their Jacobians, per knot.

Bounds that are infinite (or larger than 1e10 in magnitude, Pinocchio's "no limit"), and
URDF effort/velocity limits that are <= 0 (missing in the URDF), are skipped.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .collision import SHAPES, Obstacle, closest_segments
from .errors import FrameNotFound, InputError, JointNotFound, TaskError, closest, names_list
from .kinematics import KinematicsRequest
from .residuals import FramePlacementResidual, FrameTranslationResidual

__all__ = [
    "Constraint", "ConstraintData", "JointPositionLimits", "JointVelocityLimits", "TorqueLimits",
    "FrameBox", "ObstacleAvoidance", "FrameSpheresObstacle", "ResidualEquality", "PythonConstraint",
    "build_constraints", "CONSTRAINT_KINDS", "violation",
]

_BIG = 1e10


def violation(constraint, g) -> np.ndarray:
    """Per-entry violation of g (N, nc): |h| for equalities, max(0, -g) for inequalities."""
    return np.abs(g) if constraint.equality else np.maximum(-g, 0.0)


class ConstraintData:
    """g: (N, nc); Gx: (N, nc, ndx) or None (no state dependence); Gu: (N, nc, nu) or None."""

    def __init__(self, c: "Constraint", N: int):
        self.g = np.zeros((N, c.nc))
        self.Gx = np.zeros((N, c.nc, c.state.ndx)) if c.uses_x else None
        self.Gu = np.zeros((N, c.nc, c.nu)) if c.uses_u else None


class Constraint:
    """Base. Subclasses set nc, equality, uses_x, uses_u and fill g (and Gx, Gu)."""

    kind = ""
    equality = False
    uses_x = True
    uses_u = False

    def __init__(self, state, nu: int, nc: int, name: str | None = None):
        self.state, self.nu, self.nc = state, int(nu), int(nc)
        self.name = name or self.kind

    def request(self) -> KinematicsRequest:
        return KinematicsRequest()

    def create_data(self, N: int) -> ConstraintData:
        return ConstraintData(self, N)

    def calc(self, data, ad, X, U=None):  # pragma: no cover - interface
        raise NotImplementedError

    def calc_diff(self, data, ad, X, U=None):  # pragma: no cover - interface
        raise NotImplementedError

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r}, nc={self.nc})"


def _bound_vector(value, n, default, name):
    if value is None:
        return np.array(default, dtype=float)
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise InputError(f"{name} must have {n} entries, got {a.size}")
    if np.any(np.isnan(a)):
        raise InputError(f"{name} has NaN entries")
    return a


def _finite(b):
    return np.isfinite(b) & (np.abs(b) < _BIG)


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


class JointPositionLimits(_Box):
    """lower <= q <= upper (nq vectors; default the URDF limits) on joints with nq == nv."""

    kind = "joint_position_limits"

    def __init__(self, state, nu, lower=None, upper=None, joints=None, name=None):
        super().__init__(state, nu, 0, name)
        model = state.model
        lower = _bound_vector(lower, model.nq, model.lowerPositionLimit, "lower")
        upper = _bound_vector(upper, model.nq, model.upperPositionLimit, "upper")
        ids = _joint_ids(model, joints)
        qi, self.vidx = [], {}
        for j in ids:
            jm = model.joints[j]
            if jm.nq != jm.nv:
                continue
            for k in range(jm.nq):
                qi.append(jm.idx_q + k)
                self.vidx[jm.idx_q + k] = jm.idx_v + k
        self._set_rows(qi, lower, upper)

    def create_data(self, N):
        d = super().create_data(N)
        for r, (i, s) in enumerate(zip(self.rows, self.sign)):
            d.Gx[:, r, self.vidx[int(i)]] = s
        return d

    def calc(self, data, ad, X, U=None):
        self._values(data, X[:, : self.state.nq])

    calc_diff = calc


class JointVelocityLimits(_Box):
    """lower <= v <= upper (nv vectors; default -velocityLimit, velocityLimit)."""

    kind = "joint_velocity_limits"

    def __init__(self, state, nu, lower=None, upper=None, joints=None, name=None):
        super().__init__(state, nu, 0, name)
        model = state.model
        vmax = np.where(np.asarray(model.velocityLimit) > 0, model.velocityLimit, np.inf)
        upper = _bound_vector(upper, model.nv, vmax, "upper")
        lower = _bound_vector(lower, model.nv, -vmax, "lower")
        self._set_rows(_v_indices(model, joints), lower, upper)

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
        eff = np.where(np.asarray(model.effortLimit) > 0, model.effortLimit, np.inf)
        if self.inverse:
            n, default, vsel = model.nv, eff, _v_indices(model, joints)
        else:
            S = dynamics.actuation.S
            act = np.argmax(S, axis=0)  # the joint velocity index each control drives
            n, default = dynamics.nu, eff[act]
            keep = set(_v_indices(model, joints))
            vsel = [i for i in range(n) if int(act[i]) in keep]
        self.uses_x = self.inverse
        upper = _bound_vector(upper, n, default, "upper")
        lower = _bound_vector(lower, n, -default, "lower")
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


def _point_gradient(H, J, P, n):
    """n^T J_p for world points P (..., 3) rigidly attached to frames with placements
    H (..., 4, 4) and LOCAL Jacobians J (..., 6, nv), n (..., 3) world directions:
    with m = R^T n and r = R^T (p - t), n^T R (J_lin - [r]_x J_ang) = m^T J_lin + (r x m)^T J_ang."""
    R = H[..., :3, :3]
    m = np.einsum("...ji,...j->...i", R, n)
    r = np.einsum("...ji,...j->...i", R, P - H[..., :3, 3])
    return np.einsum("...k,...kj->...j", m, J[..., :3, :]) + np.einsum("...k,...kj->...j", np.cross(r, m), J[..., 3:, :])


class FrameBox(Constraint):
    """lower <= p_f <= upper: a frame's world position inside a box (rows for finite
    bounds: p - lower, upper - p)."""

    kind = "frame_box"

    def __init__(self, state, nu, frame_id, lower, upper, name=None):
        super().__init__(state, nu, 0, name)
        self.frame_id = int(frame_id)
        lower = _bound_vector(lower, 3, None, "lower")
        upper = _bound_vector(upper, 3, None, "upper")
        box = _Box(state, nu, 0, self.name)
        box._set_rows([0, 1, 2], lower, upper)
        self.rows, self.sign, self.offset, self.nc = box.rows, box.sign, box.offset, box.nc
        self.lower, self.upper = lower, upper

    def request(self):
        req = KinematicsRequest()
        req.placement.add(self.frame_id)
        return req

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


class ObstacleAvoidance(Constraint):
    """d(geometry_i(q), obstacle) - margin >= 0 for each robot collision geometry i.

    collision_model: pinocchio.GeometryModel of the robot (e.g. robot.collision_model);
    geometries: names to use (default all). Spheres and capsules against sphere and
    capsule obstacles (and spheres against boxes) use closed forms over all knots at once
    (segment-segment / point-box distances); every other pair calls coal (signed
    distance with witness points). The gradient is n^T J_p(q): n the unit direction that
    increases the distance, J_p the Jacobian of the witness point as a point of the
    geometry's body (the obstacle is fixed)."""

    kind = "obstacle"

    def __init__(self, state, nu, collision_model, obstacle: Obstacle, margin=0.0, geometries=None, name=None):
        model = state.model
        objs = list(collision_model.geometryObjects)
        if geometries is not None:
            names = [g.name for g in objs]
            for n in geometries:
                if n not in names:
                    raise InputError(f"no collision geometry {n!r}{closest(n, names)}; valid: {names_list(names)}")
            objs = [g for g in objs if g.name in set(geometries)]
        if not objs:
            raise InputError("the robot has no collision geometry to keep away from the obstacle")
        super().__init__(state, nu, len(objs), name)
        import coal

        self.obstacle, self.margin = obstacle, float(margin)
        self.geoms = objs
        self.geometry_names = [g.name for g in objs]
        self.frames, self.offsets, self.prims = [], [], []
        seg = obstacle.segment()
        for g in objs:
            f = int(g.parentFrame)
            if not (0 <= f < model.nframes) or model.frames[f].parentJoint != g.parentJoint:
                f = _joint_frame(model, g.parentJoint)
            self.frames.append(f)
            self.offsets.append((model.frames[f].placement.inverse() * g.placement).homogeneous)
            geo = g.geometry
            if isinstance(geo, coal.Sphere) and (seg is not None or obstacle.shape == "box"):
                self.prims.append(("sphere", float(geo.radius), 0.0))
            elif isinstance(geo, coal.Capsule) and seg is not None:
                self.prims.append(("capsule", float(geo.radius), float(geo.halfLength)))
            else:
                self.prims.append(("coal", 0.0, 0.0))
        self._req, self._res = coal.DistanceRequest(), coal.DistanceResult()

    def request(self):
        req = KinematicsRequest()
        req.placement.update(self.frames)
        return req

    def create_data(self, N):
        d = super().create_data(N)
        d.P = np.zeros((N, self.nc, 3))  # witness points on the robot (bodies' points)
        d.n = np.zeros((N, self.nc, 3))  # unit directions increasing the distance
        return d

    def _setup_batches(self):
        cf = [i for i, p in enumerate(self.prims) if p[0] != "coal"]
        self._cf = np.array(cf, dtype=int)
        self._coal_rows = [i for i, p in enumerate(self.prims) if p[0] == "coal"]
        self._cf_off = np.array([self.offsets[i] for i in cf]).reshape(-1, 4, 4)
        self._cf_r = np.array([self.prims[i][1] for i in cf])
        self._cf_hl = np.array([self.prims[i][2] for i in cf])

    def _distances(self, data, kin):
        ob = self.obstacle
        if not hasattr(self, "_cf"):
            self._setup_batches()
        N = data.g.shape[0]
        if self._cf.size:  # closed forms, every geometry and knot at once
            k = self._cf.size
            H = np.matmul(np.stack([kin.H[self.frames[i]] for i in self._cf]), self._cf_off[:, None])
            c = H[..., :3, 3].reshape(-1, 3)
            r = np.repeat(self._cf_r, N)
            seg = ob.segment()
            if seg is None:  # robot spheres against a box: point distances
                dist, n = ob.signed_distance_points(c)
                g, P = dist - r, c
            else:
                a, b, R = seg
                z = (H[..., :3, 2] * self._cf_hl[:, None, None]).reshape(-1, 3)
                P, c2 = closest_segments(c - z, c + z, a, b)
                diff = P - c2
                dist = np.linalg.norm(diff, axis=1)
                n = np.empty_like(diff)
                ok = dist > 1e-12
                n[ok] = diff[ok] / dist[ok, None]
                if not ok.all():  # the core segments touch: push away from the obstacle centre (or up)
                    alt = c[~ok] - ob.center
                    alt[np.linalg.norm(alt, axis=1) < 1e-12] = (0.0, 0.0, 1.0)
                    n[~ok] = alt / np.linalg.norm(alt, axis=1)[:, None]
                g = dist - r - R
            data.g[:, self._cf] = g.reshape(k, N).T - self.margin
            data.P[:, self._cf] = P.reshape(k, N, 3).transpose(1, 0, 2)
            data.n[:, self._cf] = n.reshape(k, N, 3).transpose(1, 0, 2)
        for i in self._coal_rows:
            g = self.geoms[i]
            H = np.matmul(kin.H[self.frames[i]], self.offsets[i])
            for t in range(N):
                d, p, n = ob.distance_geometry(g.geometry, H[t], self._req, self._res)
                data.g[t, i] = d - self.margin
                data.P[t, i] = p
                data.n[t, i] = -n  # coal's normal points from the robot to the obstacle

    def calc(self, data, ad, X, U=None):
        self._distances(data, ad.kin)

    def calc_diff(self, data, ad, X, U=None):
        kin = ad.kin
        self._distances(data, kin)
        nv = self.state.nv
        H = np.stack([kin.H[f] for f in self.frames], axis=1)  # (N, nc, 4, 4)
        J = np.stack([kin.J[f] for f in self.frames], axis=1)  # (N, nc, 6, nv)
        data.Gx[:, :, :nv] = _point_gradient(H, J, data.P, data.n)


def _joint_frame(model, joint_id):
    for f, fr in enumerate(model.frames):
        if fr.parentJoint == joint_id and fr.type == pin.FrameType.JOINT:
            return f
    for f, fr in enumerate(model.frames):
        if fr.parentJoint == joint_id:
            return f
    raise InputError(f"no frame on joint {joint_id}")


class FrameSpheresObstacle(Constraint):
    """|c_i(q) - obstacle| - r_i - margin >= 0 for spheres (frame, radius, offset) attached
    to frames: closed-form signed distances, cheaper than the collision geometry."""

    kind = "obstacle_spheres"

    def __init__(self, state, nu, spheres, obstacle: Obstacle, margin=0.0, name=None):
        spheres = list(spheres)
        if not spheres:
            raise InputError("give at least one sphere (frame id, radius [m], offset (3,))")
        super().__init__(state, nu, len(spheres), name)
        self.obstacle, self.margin = obstacle, float(margin)
        self.frames = [int(s[0]) for s in spheres]
        self.radii = np.array([float(s[1]) for s in spheres])
        if np.any(~np.isfinite(self.radii)) or np.any(self.radii < 0):
            raise InputError(f"sphere radii must be finite and >= 0, got {self.radii.tolist()}")
        self.offsets = [np.asarray(s[2] if len(s) > 2 else np.zeros(3), float).reshape(3) for s in spheres]

    def request(self):
        req = KinematicsRequest()
        req.placement.update(self.frames)
        return req

    def _centres(self, kin):
        return [kin.H[f][:, :3, :3] @ o + kin.H[f][:, :3, 3] for f, o in zip(self.frames, self.offsets)]

    def calc(self, data, ad, X, U=None):
        for i, c in enumerate(self._centres(ad.kin)):
            d, _ = self.obstacle.signed_distance_points(c)
            data.g[:, i] = d - self.radii[i] - self.margin

    def calc_diff(self, data, ad, X, U=None):
        kin, nv = ad.kin, self.state.nv
        for i, (f, c) in enumerate(zip(self.frames, self._centres(kin))):
            d, n = self.obstacle.signed_distance_points(c)
            data.g[:, i] = d - self.radii[i] - self.margin
            data.Gx[:, i, :nv] = _point_gradient(kin.H[f], kin.J[f], c, n)


class ResidualEquality(Constraint):
    """h(x, u) = r(x, u) = 0 for a residual (pinddp.residuals), e.g. a terminal frame
    translation (`FrameTranslationResidual`) or placement (`FramePlacementResidual`)."""

    equality = True

    def __init__(self, residual, name=None, kind=None):
        self.kind = kind or f"{residual.kind}_equality"
        super().__init__(residual.state, residual.nu, residual.nr, name)
        self.residual = residual
        self.uses_x = residual.uses_q or residual.uses_v
        self.uses_u = residual.uses_u

    def request(self):
        return self.residual.request()

    def create_data(self, N):
        d = super().create_data(N)
        d.res = self.residual.create_data(N)
        return d

    def calc(self, data, ad, X, U=None):
        self.residual.calc(data.res, ad.kin, X, U)
        data.g[:] = data.res.r

    def calc_diff(self, data, ad, X, U=None):
        rd = data.res
        self.residual.calc_diff(rd, ad.kin, X, U)
        data.g[:] = rd.r
        nv = self.state.nv
        if data.Gx is not None:
            data.Gx[:] = 0.0
            if rd.Rq is not None:
                data.Gx[:, :, :nv] = rd.Rq
            if rd.Rv is not None:
                data.Gx[:, :, nv:] = rd.Rv
        if data.Gu is not None:
            data.Gu[:] = rd.Ru


class PythonConstraint(Constraint):
    """A user constraint, evaluated knot by knot.

    fn(x, u) -> (nc,) values (u is None at the terminal knot); jac(x, u) -> (Gx (nc, ndx),
    Gu (nc, nu) or None) on the tangent space (perturb q through pin.integrate);
    equality: h = fn = 0, else g = fn >= 0."""

    kind = "python"

    def __init__(self, state, nu, nc, fn, jac, equality=False, uses_u=False, name=None):
        super().__init__(state, nu, nc, name or "python")
        if not callable(fn) or not callable(jac):
            raise InputError("PythonConstraint needs callables fn(x, u) and jac(x, u)")
        self.fn, self.jac = fn, jac
        self.equality, self.uses_u = bool(equality), bool(uses_u)

    def _u(self, U, t):
        return None if U is None else U[t]

    def calc(self, data, ad, X, U=None):
        for t in range(X.shape[0]):
            data.g[t] = np.asarray(self.fn(X[t], self._u(U, t)), float).reshape(self.nc)

    def calc_diff(self, data, ad, X, U=None):
        for t in range(X.shape[0]):
            u = self._u(U, t)
            data.g[t] = np.asarray(self.fn(X[t], u), float).reshape(self.nc)
            Gx, Gu = self.jac(X[t], u)
            data.Gx[t] = np.asarray(Gx, float).reshape(self.nc, self.state.ndx)
            if data.Gu is not None and u is not None:
                data.Gu[t] = np.asarray(Gu, float).reshape(self.nc, self.nu)


# -- task-file tables -------------------------------------------------------------------------
_COMMON = ("kind", "name", "knots")
CONSTRAINT_KINDS = {
    "joint_position_limits": ("lower", "upper", "joints"),
    "joint_velocity_limits": ("lower", "upper", "joints"),
    "torque_limits": ("lower", "upper", "joints"),
    "obstacle": ("shape", "center", "radius", "size", "length", "rotation", "margin", "geometries", "spheres"),
    "frame_box": ("frame", "lower", "upper"),
    "terminal_frame_translation": ("frame", "translation"),
    "terminal_frame_placement": ("frame", "translation", "rotation"),
}
_KNOTS = ("all", "running", "terminal")
_DEFAULT_KNOTS = {"torque_limits": "running", "terminal_frame_translation": "terminal",
                  "terminal_frame_placement": "terminal"}


def build_constraints(robot, state, dynamics, specs, x0=None) -> tuple[list, list]:
    """Constraint models from [[constraint]] tables (dicts) -> (running, terminal) lists.

    Common keys: kind, name (default: the kind, numbered when repeated), knots = "all" |
    "running" | "terminal" (default "all"; torque limits "running"; terminal_* kinds
    "terminal"). x0: the initial state, for rotation = "initial" (default: robot.q0).
    Errors: TaskError naming the table, the key and what is allowed."""
    running, terminal, used = [], [], {}
    nu = dynamics.nu
    for i, spec in enumerate(specs):
        where = f"[[constraint]] #{i + 1}"
        if not isinstance(spec, dict):
            raise TaskError(f"{where} must be a table, got {type(spec).__name__}")
        kind = spec.get("kind")
        if kind not in CONSTRAINT_KINDS:
            raise TaskError(f"{where}.kind: unknown constraint kind {kind!r}{closest(str(kind), CONSTRAINT_KINDS)}; "
                            f"valid kinds: {names_list(CONSTRAINT_KINDS)}")
        where = f"{where} ({kind})"
        allowed = _COMMON + CONSTRAINT_KINDS[kind]
        for key in spec:
            if key not in allowed:
                raise TaskError(f"{where}: unknown key {key!r}{closest(key, allowed)}; allowed keys: {names_list(allowed)}")
        knots = spec.get("knots", _DEFAULT_KNOTS.get(kind, "all"))
        if knots not in _KNOTS:
            raise TaskError(f"{where}.knots must be one of {names_list(_KNOTS)}, got {knots!r}")
        if kind == "torque_limits" and knots != "running":
            raise TaskError(f"{where}.knots: torque limits act on the controls, which only running knots have; "
                            f"use knots = \"running\", got {knots!r}")
        if kind.startswith("terminal_") and knots != "terminal":
            raise TaskError(f"{where}.knots: {kind} is a terminal equality; knots must be \"terminal\", got {knots!r}")
        name = spec.get("name", kind)
        if not isinstance(name, str) or not name:
            raise TaskError(f"{where}.name must be a non-empty string, got {name!r}")
        used[name] = used.get(name, 0) + 1
        if used[name] > 1:
            name = f"{name}_{used[name]}"
        try:
            make = _maker(kind, spec, robot, state, dynamics, nu, name, where, x0)
        except (TaskError, FrameNotFound):
            raise
        except JointNotFound as exc:
            raise JointNotFound(f"{where}.joints: {exc}") from None
        except InputError as exc:  # a value the constraint model rejected
            raise TaskError(f"{where}: {exc}") from None
        if knots in ("all", "running"):
            running.append(make())
        if knots in ("all", "terminal"):
            terminal.append(make())
    return running, terminal


def _get_vector(spec, key, n, where, allow_inf=False):
    if key not in spec:
        return None
    try:
        a = np.asarray(spec[key], dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TaskError(f"{where}.{key} must be a list of numbers, got {spec[key]!r}") from None
    if n is not None and a.shape != (n,):
        raise TaskError(f"{where}.{key} must have {n} entries, got {a.size}")
    if np.any(np.isnan(a)) or (not allow_inf and not np.all(np.isfinite(a))):
        raise TaskError(f"{where}.{key} must be finite numbers{' (inf allowed)' if allow_inf else ''}, got {spec[key]!r}")
    return a


def _get_number(spec, key, where, default=None, positive=False, nonnegative=False):
    if key not in spec:
        return default
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise TaskError(f"{where}.{key} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise TaskError(f"{where}.{key} must be > 0, got {v!r}")
    if nonnegative and v < 0:
        raise TaskError(f"{where}.{key} must be >= 0, got {v!r}")
    return float(v)


def _frame(robot, spec, where):
    if "frame" not in spec:
        raise TaskError(f"{where}: missing key 'frame'")
    try:
        return robot.frame_id(spec["frame"])
    except FrameNotFound as exc:
        raise FrameNotFound(f"{where}.frame: {exc}") from None


def _string_list(spec, key, where):
    v = spec.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise TaskError(f"{where}.{key} must be a list of names, got {v!r}")
    return v


def _maker(kind, spec, robot, state, dyn, nu, name, where, x0=None):
    model = state.model
    if kind in ("joint_position_limits", "joint_velocity_limits", "torque_limits"):
        n = model.nq if kind == "joint_position_limits" else (model.nv if (kind != "torque_limits" or dyn.kind == "inverse") else nu)
        lo = _get_vector(spec, "lower", n, where, allow_inf=True)
        hi = _get_vector(spec, "upper", n, where, allow_inf=True)
        joints = _string_list(spec, "joints", where)
        if kind == "torque_limits":
            TorqueLimits(state, dyn, lo, hi, joints, name)  # validate now
            return lambda: TorqueLimits(state, dyn, lo, hi, joints, name)
        cls = JointPositionLimits if kind == "joint_position_limits" else JointVelocityLimits
        cls(state, nu, lo, hi, joints, name)  # validate now
        return lambda: cls(state, nu, lo, hi, joints, name)
    if kind == "obstacle":
        shape = spec.get("shape", "sphere")
        if shape not in SHAPES:
            raise TaskError(f"{where}.shape: unknown shape {shape!r}{closest(str(shape), SHAPES)}; valid: {names_list(SHAPES)}")
        need = {"sphere": ("center", "radius"), "box": ("center", "size"), "capsule": ("center", "radius", "length")}[shape]
        for key in need:
            if key not in spec:
                raise TaskError(f"{where}: a {shape} obstacle needs key {key!r} (needs: {', '.join(need)})")
        extra = {"sphere": ("size", "length"), "box": ("radius", "length"), "capsule": ("size",)}[shape]
        for key in extra:
            if key in spec:
                raise TaskError(f"{where}.{key}: not a parameter of a {shape} obstacle (it takes: {', '.join(need)}, rotation, margin)")
        rot = spec.get("rotation")
        if rot is not None:
            try:
                rot = np.asarray(rot, dtype=float)
            except (TypeError, ValueError):
                raise TaskError(f"{where}.rotation must be a 3x3 list of numbers, got {rot!r}") from None
        ob = Obstacle(shape, _get_vector(spec, "center", 3, where), _get_number(spec, "radius", where, positive=True),
                      _get_vector(spec, "size", 3, where), _get_number(spec, "length", where, nonnegative=True), rot)
        margin = _get_number(spec, "margin", where, 0.0)
        if "spheres" in spec:
            if "geometries" in spec:
                raise TaskError(f"{where}: give either 'spheres' (spheres attached to frames) or 'geometries' "
                                "(collision geometry names), not both")
            spheres = _spheres(spec["spheres"], robot, where)
            return lambda: FrameSpheresObstacle(state, nu, spheres, ob, margin, name)
        geoms = _string_list(spec, "geometries", where)
        ObstacleAvoidance(state, nu, robot.collision_model, ob, margin, geoms, name)  # validate now
        return lambda: ObstacleAvoidance(state, nu, robot.collision_model, ob, margin, geoms, name)
    if kind == "frame_box":
        fid = _frame(robot, spec, where)
        lo = _get_vector(spec, "lower", 3, where, allow_inf=True)
        hi = _get_vector(spec, "upper", 3, where, allow_inf=True)
        if lo is None and hi is None:
            raise TaskError(f"{where}: give 'lower' and/or 'upper' (3 numbers each, world frame [m])")
        lo = np.full(3, -np.inf) if lo is None else lo
        hi = np.full(3, np.inf) if hi is None else hi
        FrameBox(state, nu, fid, lo, hi, name)
        return lambda: FrameBox(state, nu, fid, lo, hi, name)
    fid = _frame(robot, spec, where)
    if "translation" not in spec:
        raise TaskError(f"{where}: missing key 'translation' (3 numbers, world frame [m])")
    p = _get_vector(spec, "translation", 3, where)
    if kind == "terminal_frame_translation":
        return lambda: ResidualEquality(FrameTranslationResidual(state, nu, fid, p), name, kind)
    rot = spec.get("rotation", "initial")
    if isinstance(rot, str):
        if rot != "initial":
            raise TaskError(f"{where}.rotation must be \"initial\" or a 3x3 list, got {rot!r}")
        data = model.createData()  # the frame's orientation at x0 (default: the robot's q0)
        pin.framesForwardKinematics(model, data, robot.q0 if x0 is None else np.asarray(x0)[: model.nq])
        rot = data.oMf[fid].rotation.copy()
    else:
        try:
            rot = np.asarray(rot, dtype=float)
        except (TypeError, ValueError):
            raise TaskError(f"{where}.rotation must be \"initial\" or a 3x3 list, got {rot!r}") from None
    FramePlacementResidual(state, nu, fid, p, rot)
    return lambda: ResidualEquality(FramePlacementResidual(state, nu, fid, p, rot), name, kind)


def _spheres(value, robot, where):
    if not isinstance(value, list) or not value:
        raise TaskError(f"{where}.spheres must be a non-empty list of tables {{frame, radius, offset}}")
    out = []
    for k, s in enumerate(value):
        w = f"{where}.spheres[{k}]"
        if not isinstance(s, dict):
            raise TaskError(f"{w} must be a table {{frame = ..., radius = ..., offset = [x, y, z]}}")
        for key in s:
            if key not in ("frame", "radius", "offset"):
                raise TaskError(f"{w}: unknown key {key!r}; allowed keys: frame, radius, offset")
        fid = _frame(robot, s, w)
        r = _get_number(s, "radius", w, 0.0, nonnegative=True)
        off = _get_vector(s, "offset", 3, w)
        out.append((fid, r, np.zeros(3) if off is None else off))
    return out
