"""Obstacle-avoidance constraints: the signed distance from the robot to an Obstacle
(pinddp.multibody.collision, which holds the distance maths) kept >= margin, as Constraint models
(pinddp.core.constraints).

- `ObstacleAvoidance` (kind "obstacle"): signed distance between each robot collision
  geometry (robot.collision_model) and a sphere / box / capsule obstacle >= margin; closed
  forms over all knots for sphere and capsule primitives, coal for the other pairs.
- `FrameSpheresObstacle` (an obstacle table with `spheres = [{frame, radius, offset}]`):
  the cheaper closed form for spheres attached to frames.
"""
from __future__ import annotations

import coal  # a dependency of the pin wheels
import numpy as np
import pinocchio as pin

from .collision import TOUCHING, Obstacle, closest_segments
from ..core.constraints import Constraint
from ..errors import InputError, closest, names_list
from ..validation import as_float, as_int, as_vector
from ..core.request import KinematicsRequest

__all__ = ["ObstacleAvoidance", "FrameSpheresObstacle"]


def _point_gradient(H, J, P, n):
    """n^T J_p for world points P (..., 3) rigidly attached to frames with placements
    H (..., 4, 4) and LOCAL Jacobians J (..., 6, nv), n (..., 3) world directions:
    with m = R^T n and r = R^T (p - t), n^T R (J_lin - [r]_x J_ang) = m^T J_lin + (r x m)^T J_ang."""
    R = H[..., :3, :3]
    m = np.einsum("...ji,...j->...i", R, n)
    r = np.einsum("...ji,...j->...i", R, P - H[..., :3, 3])
    return np.einsum("...k,...kj->...j", m, J[..., :3, :]) + np.einsum("...k,...kj->...j", np.cross(r, m), J[..., 3:, :])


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
            raise InputError("the robot's collision model has no geometry to keep away from the obstacle; give "
                             "spheres attached to frames instead (FrameSpheresObstacle, an obstacle table's "
                             "spheres = [{frame, radius}])")
        super().__init__(state, nu, len(objs), name)
        self.obstacle, self.margin = _check_obstacle(obstacle), as_float(margin, "margin")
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
        # closed-form rows (spheres, capsules) evaluated as one batch; the others call coal
        closed = [i for i, p in enumerate(self.prims) if p[0] != "coal"]
        self.closed_rows = np.array(closed, dtype=int)
        self.coal_rows = [i for i, p in enumerate(self.prims) if p[0] == "coal"]
        self.closed_offsets = np.array([self.offsets[i] for i in closed]).reshape(-1, 4, 4)
        self.closed_radii = np.array([self.prims[i][1] for i in closed])
        self.closed_half_lengths = np.array([self.prims[i][2] for i in closed])

    def request(self):
        req = KinematicsRequest()
        req.placement.update(self.frames)
        return req

    def describe(self, row, g):
        return _depth_text(f"collision geometry {self.geometry_names[row]!r}", g + self.margin, self.margin,
                           self.obstacle)

    def create_data(self, N):
        d = super().create_data(N)
        d.P = np.zeros((N, self.nc, 3))  # witness points on the robot (bodies' points)
        d.n = np.zeros((N, self.nc, 3))  # unit directions increasing the distance
        d.coal_request, d.coal_result = coal.DistanceRequest(), coal.DistanceResult()  # coal's scratch
        return d

    def _distances(self, data, kin):
        ob = self.obstacle
        N = data.g.shape[0]
        rows = self.closed_rows
        if rows.size:  # closed forms, every geometry and knot at once
            k = rows.size
            H = np.matmul(np.stack([kin.H[self.frames[i]] for i in rows]), self.closed_offsets[:, None])
            c = H[..., :3, 3].reshape(-1, 3)
            r = np.repeat(self.closed_radii, N)
            seg = ob.segment()
            if seg is None:  # robot spheres against a box: point distances
                dist, n = ob.signed_distance_points(c)
                g, P = dist - r, c
            else:
                a, b, R = seg
                z = (H[..., :3, 2] * self.closed_half_lengths[:, None, None]).reshape(-1, 3)
                P, c2 = closest_segments(c - z, c + z, a, b)
                diff = P - c2
                dist = np.linalg.norm(diff, axis=1)
                n = np.empty_like(diff)
                ok = dist > TOUCHING
                n[ok] = diff[ok] / dist[ok, None]
                if not ok.all():  # the core segments touch: push away from the obstacle centre (or up)
                    alt = c[~ok] - ob.center
                    alt[np.linalg.norm(alt, axis=1) < TOUCHING] = (0.0, 0.0, 1.0)
                    n[~ok] = alt / np.linalg.norm(alt, axis=1)[:, None]
                g = dist - r - R
            data.g[:, rows] = g.reshape(k, N).T - self.margin
            data.P[:, rows] = P.reshape(k, N, 3).transpose(1, 0, 2)
            data.n[:, rows] = n.reshape(k, N, 3).transpose(1, 0, 2)
        for i in self.coal_rows:
            g = self.geoms[i]
            H = np.matmul(kin.H[self.frames[i]], self.offsets[i])
            for t in range(N):
                d, p, n = ob.distance_geometry(g.geometry, H[t], data.coal_request, data.coal_result)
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


def _depth_text(what: str, d: float, margin: float, ob: Obstacle) -> str:
    """'<what> is 0.03 m inside the sphere obstacle at [...]' (d: signed distance [m])."""
    where = f"the {ob.shape} obstacle at [{', '.join(f'{v:g}' for v in ob.center)}]"
    if d < 0:
        return f"{what} is {-d:.4g} m inside {where} (penetration depth {-d:.4g} m)"
    return f"{what} is {d:.4g} m from {where}, closer than the margin {margin:g} m"


def _check_obstacle(obstacle) -> Obstacle:
    if not isinstance(obstacle, Obstacle):
        raise InputError(f"obstacle must be a pinddp.multibody.collision.Obstacle, got {type(obstacle).__name__}")
    return obstacle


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
        self.obstacle, self.margin = _check_obstacle(obstacle), as_float(margin, "margin")
        self.frames, radii, self.offsets = [], [], []
        for k, s in enumerate(spheres):
            if not isinstance(s, (tuple, list)) or len(s) not in (2, 3):
                raise InputError(f"spheres[{k}] must be (frame id, radius [m]) or (frame id, radius, offset (3,)), "
                                 f"got {s!r}")
            f = as_int(s[0], f"spheres[{k}] frame id", low=0)
            if f >= state.model.nframes:
                raise InputError(f"spheres[{k}] frame id {f} out of range [0, {state.model.nframes})")
            self.frames.append(f)
            radii.append(as_float(s[1], f"spheres[{k}] radius", low=0.0))
            self.offsets.append(as_vector(s[2] if len(s) > 2 else np.zeros(3), f"spheres[{k}] offset", 3))
        self.radii = np.array(radii)

    def request(self):
        req = KinematicsRequest()
        req.placement.update(self.frames)
        return req

    def describe(self, row, g):
        frame = self.state.model.frames[self.frames[row]].name
        return _depth_text(f"the sphere (radius {self.radii[row]:g} m) on frame {frame!r}", g + self.margin,
                           self.margin, self.obstacle)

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
