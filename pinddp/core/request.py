"""What a residual reads from its knot's kinematics: a plain declaration, robot-agnostic.

Residuals (costs, constraints) return a `KinematicsRequest` from `request()`; an action
model merges those of its costs and constraints and lets its state create the matching
kinematics buffers (pinddp.multibody.kinematics for a multibody state).
"""
from __future__ import annotations

__all__ = ["KinematicsRequest"]


class KinematicsRequest:
    """The frames (by id) and quantities a set of residuals reads: placement (world
    placements and LOCAL Jacobians), velocity (LOCAL spatial velocities), gravity (the
    generalized gravity g(q)), collision (collision geometry)."""

    def __init__(self):
        self.placement: set[int] = set()
        self.velocity: set[int] = set()
        self.gravity = False
        self.collision = False

    def merge(self, other: "KinematicsRequest") -> "KinematicsRequest":
        self.placement |= other.placement
        self.velocity |= other.velocity
        self.gravity |= other.gravity
        self.collision |= other.collision
        return self
