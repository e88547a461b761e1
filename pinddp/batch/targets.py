"""Random reaching targets: the pose of a frame at configurations drawn uniformly inside
the joint limits, from a seeded numpy Generator (the same seed gives the same targets)."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["random_configuration", "frame_pose"]

_UNBOUNDED = 1e3  # |limit| past this is "no limit" (URDFs write huge numbers for continuous joints)


def random_configuration(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    """(nq,) uniform inside [lowerPositionLimit, upperPositionLimit]; a continuous joint
    (nq = 2, nv = 1: cos, sin) gets a uniform angle, other unbounded entries [-1, 1]."""
    lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    lo = np.where(np.isfinite(lo) & (np.abs(lo) < _UNBOUNDED), lo, -1.0)
    hi = np.where(np.isfinite(hi) & (np.abs(hi) < _UNBOUNDED), hi, 1.0)
    q = np.empty(model.nq)
    for joint in model.joints[1:]:
        sl = slice(joint.idx_q, joint.idx_q + joint.nq)
        if joint.nq == 2 and joint.nv == 1:
            th = rng.uniform(-np.pi, np.pi)
            q[sl] = np.cos(th), np.sin(th)
        else:
            q[sl] = rng.uniform(lo[sl], hi[sl])
    if model.nq:  # free-flyer / spherical quaternions drawn in [-1, 1]^4: normalize
        q = pin.normalize(model, q)
    return q


def frame_pose(model: pin.Model, frame_id: int, q: np.ndarray) -> tuple[list, list]:
    """(translation [m] as 3 floats, rotation as 3 rows of 3 floats) of frame `frame_id`
    in the world at configuration q (plain Python floats: they go into TOML)."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    placement = data.oMf[frame_id]
    return ([float(v) for v in placement.translation],
            [[float(v) for v in row] for row in placement.rotation])
