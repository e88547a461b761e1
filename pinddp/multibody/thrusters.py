"""Thruster actuation of multicopters (Crocoddyl's ActuationModelFloatingBaseThrusters).

A multicopter is a free-flyer base (joint 1) driven by rotors. Thruster i, placed at
M_i = (R_i, p_i) in the root joint's frame, pushes with its thrust u_i [N] along its z axis
z_i = R_i e_z and twists the base with the drag torque ctorque_i u_i [N m] about that axis
(ctorque [m]: drag torque per newton of thrust), with the sign of its spin. The generalized
forces on the base (the free flyer's tau: force and moment in the root joint's frame) are

    tau = W u,    W[:, i] = [z_i; p_i x z_i + s_i ctorque_i z_i],    s = +1 "cw", -1 "ccw".

Joints after the root (an arm on the copter) keep one motor each: W's block below the
thrust columns is the identity, so u = (thrusts, joint torques), nu = n_thrusters + nv - 6.
W is constant: `thruster_actuation` gives an `Actuation.matrix` for `ForwardDynamics` /
`ContactDynamics`. The thrust bounds (min_thrust, max_thrust) [N] are hard constraints for
the Augmented Lagrangian through `thrust_limits` (bounds on the control residual).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from ..errors import InputError
from .contact_residuals import ResidualBounds
from .dynamics import Actuation
from .residuals import ControlResidual
from .state import FREE_FLYER, StateMultibody, root_joint

__all__ = ["Thruster", "SPINS", "thrust_matrix", "thruster_actuation", "thrust_limits"]

SPINS = {"cw": 1.0, "ccw": -1.0}  # sign of the drag torque about the thrust axis


@dataclasses.dataclass(frozen=True)
class Thruster:
    """One rotor. placement: pin.SE3 from the root joint (default identity: thrust along
    the base's z axis at its origin); ctorque [m]; spin "cw" or "ccw"; thrust bounds [N]
    (default [0, inf): rotors only push)."""

    placement: pin.SE3 = dataclasses.field(default_factory=pin.SE3.Identity)
    ctorque: float = 0.0
    spin: str = "cw"
    min_thrust: float = 0.0
    max_thrust: float = math.inf

    def __post_init__(self):
        if not isinstance(self.placement, pin.SE3):
            raise InputError(f"a thruster's placement must be a pinocchio.SE3, got {type(self.placement).__name__}")
        if self.spin not in SPINS:
            raise InputError(f"a thruster's spin must be one of {sorted(SPINS)}, got {self.spin!r}")
        if not math.isfinite(self.ctorque):
            raise InputError(f"a thruster's ctorque must be finite [m], got {self.ctorque!r}")
        if math.isnan(self.min_thrust) or math.isnan(self.max_thrust) or self.min_thrust > self.max_thrust:
            raise InputError(f"a thruster's min_thrust must be <= max_thrust [N], got {self.min_thrust!r} "
                             f"and {self.max_thrust!r}")
        object.__setattr__(self, "placement", pin.SE3(self.placement))  # its own copy: the model is shared
        object.__setattr__(self, "ctorque", float(self.ctorque))


def _root_nv(model: pin.Model) -> int:
    """6: joint 1 must be a free flyer (InputError otherwise)."""
    kind = root_joint(model)
    if kind != FREE_FLYER:
        raise InputError(f"a thruster actuation needs a free-flyer root joint (JointModelFreeFlyer); "
                         f"this model's joint 1 is {kind}: load the robot with its floating base")
    return model.joints[1].nv


def thrust_matrix(model: pin.Model, thrusters) -> np.ndarray:
    """W (nv, n_thrusters + nv - 6): the thrust columns (module docstring), then the
    identity on the joints after the root."""
    thrusters = list(thrusters)
    if not thrusters or not all(isinstance(t, Thruster) for t in thrusters):
        raise InputError(f"give one or more Thruster, got {[type(t).__name__ for t in thrusters]}")
    nf, n = _root_nv(model), len(thrusters)
    W = np.zeros((model.nv, n + model.nv - nf))
    for i, th in enumerate(thrusters):
        z = th.placement.rotation[:, 2]
        W[:3, i] = z
        W[3:6, i] = np.cross(th.placement.translation, z) + SPINS[th.spin] * th.ctorque * z
    W[nf:, n:] = np.eye(model.nv - nf)
    return W


def thruster_actuation(state: StateMultibody, thrusters) -> Actuation:
    """tau = W u (`thrust_matrix`), for ForwardDynamics(state, actuation)."""
    return Actuation.matrix(state, thrust_matrix(state.model, thrusters))


def thrust_limits(state: StateMultibody, thrusters, name: str | None = None) -> ResidualBounds:
    """min_thrust <= u_i <= max_thrust for each thruster i (the finite bounds; joint
    torques after the thrusts unbounded): a running-knot constraint for the AL solver."""
    thrusters = list(thrusters)
    nu = thrust_matrix(state.model, thrusters).shape[1]
    lower, upper = np.full(nu, -np.inf), np.full(nu, np.inf)
    lower[:len(thrusters)] = [t.min_thrust for t in thrusters]
    upper[:len(thrusters)] = [t.max_thrust for t in thrusters]
    if not (np.isfinite(lower).any() or np.isfinite(upper).any()):
        raise InputError("thrust_limits: every thruster's bounds are infinite; give min_thrust or max_thrust")
    return ResidualBounds(ControlResidual(state, nu), lower, upper, name=name or "thrust_limits")
