"""Obstacles (sphere, box, capsule) and signed distances to them.

An `Obstacle` is a convex primitive fixed in the world. Two ways of measuring how far the
robot is from it:

- `signed_distance_points(P)`: closed form for points (the centres of spheres attached to
  frames): the signed distance of each point to the obstacle's surface (negative inside)
  and its gradient, a unit vector (for a box inside: the normal of the nearest face).
- `distance_geometry(geom, M)`: coal's signed distance between a robot collision
  geometry placed at `M` and the obstacle, with the witness point on the robot and the
  unit normal; d(distance)/d(witness point motion) = -normal (coal's normal points from
  the robot geometry to the obstacle).

The parameters (pinddp.validation.OBSTACLE_SHAPES, shared with the task tables and the
HTML export): `size` = the box's full side lengths, `length` = the capsule's segment
length along its local z axis, `rotation` = 3x3 world orientation.
"""
from __future__ import annotations

import coal  # a dependency of the pin wheels
import numpy as np

from ..errors import InputError
from ..validation import OBSTACLE_SHAPES, obstacle_fields

__all__ = ["Obstacle", "SHAPES", "closest_segments", "TOUCHING"]

SHAPES = tuple(OBSTACLE_SHAPES)
# [m] a distance below it has no direction of its own (touching or coincident points):
# the distance gradient is then chosen (away from the obstacle centre, or +z)
TOUCHING = 1e-12


class Obstacle:
    """shape: sphere | box | capsule; center: (3,) [m]; radius [m] (sphere, capsule);
    size: (3,) full side lengths [m] (box); length: segment length [m] (capsule, along
    local z); rotation: (3, 3) world orientation (default identity). Parameters of other
    shapes are ignored; the checks are pinddp.validation.obstacle_fields."""

    def __init__(self, shape="sphere", center=(0, 0, 0), radius=None, size=None, length=None, rotation=None):
        fields = obstacle_fields({"shape": shape, "center": center, "radius": radius, "size": size,
                                  "length": length, "rotation": rotation})
        self.shape, self.center, self.rotation = fields["shape"], fields["center"], fields["rotation"]
        self.radius, self.size, self.length = fields["radius"], fields["size"], fields["length"]
        self.coal_geometry = _coal_shape(self.shape, self.radius, self.size, self.length)
        self.coal_placement = coal.Transform3s(self.rotation, self.center)

    @classmethod
    def from_dict(cls, values: dict, where: str = "", *, error: type = InputError,
                  strict: bool = False) -> "Obstacle":
        """An Obstacle from a dict {"shape", "center", "radius", ...}; `where` prefixes the
        key names in messages, error is the class raised, strict rejects the parameters of
        other shapes (pinddp.validation.obstacle_fields)."""
        if not isinstance(values, dict):
            raise error(f"{where or 'obstacle'} must be a dict, got {type(values).__name__}")
        return cls(**obstacle_fields(values, where, error=error, strict=strict))

    # -- closed form for points ----------------------------------------------------------
    def signed_distance_points(self, P):
        """P: (N, 3) world points -> (d (N,), n (N, 3)): signed distance to the surface
        (negative inside) and its gradient d d / d P (unit vectors)."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        local = (P - self.center) @ self.rotation  # R^T (p - c), row-wise
        if self.shape == "sphere":
            d, n = _sd_ball(local, self.radius)
        elif self.shape == "capsule":
            h = 0.5 * self.length
            z = np.clip(local[:, 2], -h, h)
            axis = np.zeros_like(local)
            axis[:, 2] = z
            d, n = _sd_ball(local - axis, self.radius)
        else:
            d, n = _sd_box(local, 0.5 * self.size)
        return d, n @ self.rotation.T

    def segment(self):
        """(a, b, radius) of the obstacle as a swept sphere (sphere: a = b; capsule: its
        segment); None for a box."""
        if self.shape == "sphere":
            return self.center, self.center, self.radius
        if self.shape == "capsule":
            h = 0.5 * self.length * self.rotation[:, 2]
            return self.center - h, self.center + h, self.radius
        return None

    # -- coal ----------------------------------------------------------------------------
    def distance_geometry(self, geometry, M, request=None, result=None):
        """Signed distance between a coal geometry at placement M (4x4 or pin.SE3) and the
        obstacle: (d, witness point on the geometry (3,), unit normal from it to the
        obstacle (3,)). request / result: coal's scratch objects (one per caller's data:
        they are written by every call)."""
        H = np.asarray(M.homogeneous if hasattr(M, "homogeneous") else M)
        req = request or coal.DistanceRequest()
        res = result or coal.DistanceResult()
        res.clear()
        d = coal.distance(geometry, coal.Transform3s(H[:3, :3], H[:3, 3]), self.coal_geometry,
                          self.coal_placement, req, res)
        return float(d), np.array(res.getNearestPoint1()), np.array(res.normal)


def _coal_shape(shape, radius, size, length):
    """The coal geometry of an obstacle (built once: the obstacle is immutable)."""
    if shape == "sphere":
        return coal.Sphere(radius)
    if shape == "capsule":
        return coal.Capsule(radius, length)
    return coal.Box(*size)


def closest_segments(p1, q1, p2, q2):
    """Closest points of segments [p1, q1] (N, 3) and [p2, q2] ((N, 3) or (3,)), after
    Ericson, Real-Time Collision Detection, 5.1.9: returns (c1, c2), each (N, 3)."""
    p2 = np.broadcast_to(p2, p1.shape)
    q2 = np.broadcast_to(q2, p1.shape)
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ni,ni->n", d1, d1)
    e = np.einsum("ni,ni->n", d2, d2)
    f = np.einsum("ni,ni->n", d2, r)
    c = np.einsum("ni,ni->n", d1, r)
    b = np.einsum("ni,ni->n", d1, d2)
    tiny = 1e-14
    a_ok, e_ok = a > tiny, e > tiny
    safe_a, safe_e = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > tiny * np.maximum(a * e, tiny), np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0, 1), 0.0)
    t = (b * s + f) / safe_e
    low, high = t < 0, t > 1
    t = np.clip(t, 0, 1)
    s = np.where(low, np.clip(-c / safe_a, 0, 1), np.where(high, np.clip((b - c) / safe_a, 0, 1), s))
    # degenerate segments (points)
    s = np.where(~a_ok, 0.0, np.where(~e_ok, np.clip(-c / safe_a, 0, 1), s))
    t = np.where(~e_ok, 0.0, np.where(~a_ok, np.clip(f / safe_e, 0, 1), t))
    return p1 + s[:, None] * d1, p2 + t[:, None] * d2


def _sd_ball(local, r):
    dist = np.linalg.norm(local, axis=1)
    n = np.zeros_like(local)
    ok = dist > TOUCHING
    n[ok] = local[ok] / dist[ok, None]
    n[~ok, 2] = 1.0  # at the centre any direction is a gradient: pick +z
    return dist - r, n


def _sd_box(local, half):
    """Exact signed distance to an axis-aligned box centred at 0 with half sides `half`."""
    q = np.abs(local) - half
    s = np.where(local >= 0, 1.0, -1.0)
    outside = np.maximum(q, 0.0)
    out_norm = np.linalg.norm(outside, axis=1)
    inside = np.max(q, axis=1)  # <= 0 when the point is inside
    d = np.where(out_norm > 0, out_norm, inside)
    n = np.zeros_like(local)
    o = out_norm > 0
    n[o] = s[o] * outside[o] / out_norm[o, None]
    i = ~o
    if np.any(i):
        k = np.argmax(q[i], axis=1)
        rows = np.nonzero(i)[0]
        n[rows, k] = s[rows, k]
    return d, n
