"""Frame kinematics gathered per knot, stored as stacks for the residuals.

Residuals declare what they read (pinddp.core.request.KinematicsRequest); an action
model merges the requests of its costs and constraints, its state creates the buffers
(`StateMultibody.create_kinematics`) and, inside the dynamics' one Pinocchio loop over the
knots, exactly those quantities are copied out of Pinocchio's data into stacked arrays:

- placement: H[fid] (N, 4, 4) world placement of the frame;
- jacobian: J[fid] (N, 6, nv) in the LOCAL frame;
- velocity: vf[fid] (N, 6) LOCAL spatial velocity, and with derivatives
  dvf_dq[fid], dvf_dv[fid] (N, 6, nv);
- gravity: g (N, nv) generalized gravity, with derivatives dg_dq (N, nv, nv).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.request import KinematicsRequest

__all__ = ["KinematicsData"]

_LOCAL = pin.ReferenceFrame.LOCAL


class KinematicsData:
    """Stacks of frame quantities for N knots; `gather` fills knot t from Pinocchio's data.

    placement_frames: the frame ids with placements (sorted); placements_only: nothing
    but placements (and Jacobians) is requested, the forward pass's common case."""

    def __init__(self, model: pin.Model, request: KinematicsRequest, N: int):
        nv = model.nv
        self.model = model
        self.request = request
        self.N = N
        self.H = {f: np.tile(np.eye(4), (N, 1, 1)) for f in sorted(request.placement)}
        self.J = {f: np.zeros((N, 6, nv)) for f in sorted(request.placement)}
        self.vf = {f: np.zeros((N, 6)) for f in sorted(request.velocity)}
        self.dvf_dq = {f: np.zeros((N, 6, nv)) for f in sorted(request.velocity)}
        self.dvf_dv = {f: np.zeros((N, 6, nv)) for f in sorted(request.velocity)}
        self.g = np.zeros((N, nv)) if request.gravity else None
        self.dg_dq = np.zeros((N, nv, nv)) if request.gravity else None
        self._placement = sorted(request.placement)
        self._velocity = sorted(request.velocity)
        self.empty = not (self._placement or self._velocity or request.gravity)
        self.placement_frames = tuple(self._placement)
        self.placements_only = not self._velocity and self.g is None
        self.pin = model.createData()  # for knots without dynamics (`evaluate`)
        # the knot's dynamics data (set by the action data; None at a terminal knot): the
        # contact forces f, df_dx, df_du that force residuals read (pinddp.multibody.contacts)
        self.dynamics = None

    def evaluate(self, X, derivatives: bool) -> None:
        """Fill the stacks for X (N, nx) with a kinematics pass of their own (the terminal
        knot: no dynamics pass to read them from)."""
        nq, gather, pdata = self.model.nq, self.gather, self.pin
        for t in range(X.shape[0]):
            gather(t, X[t, :nq], X[t, nq:], pdata, derivatives)

    def gatherer(self, derivatives: bool = False):
        """`gather` with the branching done once, for a dynamics pass that leaves (with
        derivatives) or does not leave (values only) the world placements and joint
        Jacobians in Pinocchio's data; placements only is the common case."""
        if self.empty:
            return None
        if self._velocity or self.g is not None:
            return self.gather
        model, fk, update, jac = self.model, pin.forwardKinematics, pin.updateFramePlacement, pin.getFrameJacobian
        frames = [(f, self.H[f], self.J[f]) for f in self._placement]
        if derivatives:
            def gather(t, q, v, pdata, *_):
                for f, H, J in frames:
                    H[t] = update(model, pdata, f).homogeneous
                    J[t] = jac(model, pdata, f, _LOCAL)
        else:
            def gather(t, q, v, pdata, *_):
                fk(model, pdata, q)
                for f, H, _J in frames:
                    H[t] = update(model, pdata, f).homogeneous
        return gather

    def gather(self, t: int, q, v, pdata, derivatives: bool, positions: bool = False, velocities: bool = False):
        """Copy knot t's requested quantities out of Pinocchio's data.

        positions / velocities: whether the caller's Pinocchio pass already left this
        knot's joint placements (and, with derivatives, joint Jacobians) / LOCAL joint
        velocities in pdata (ABA in LOCAL convention leaves velocities but not world
        placements; its derivatives leave placements and Jacobians but not velocities).
        """
        if self.empty:
            return
        model = self.model
        if derivatives:
            if self._velocity:  # one pass gives placements, Jacobians, velocities and their derivatives
                pin.computeForwardKinematicsDerivatives(model, pdata, q, v, np.zeros(model.nv))
            elif self._placement and not positions:
                pin.computeJointJacobians(model, pdata, q)
        elif self._velocity and not velocities:
            pin.forwardKinematics(model, pdata, q, v)
        elif self._placement and not positions:
            pin.forwardKinematics(model, pdata, q)
        for f in self._placement:
            self.H[f][t] = pin.updateFramePlacement(model, pdata, f).homogeneous
            if derivatives:
                self.J[f][t] = pin.getFrameJacobian(model, pdata, f, _LOCAL)
        for f in self._velocity:
            self.vf[f][t] = pin.getFrameVelocity(model, pdata, f, _LOCAL).vector
            if derivatives:
                dq, dv = pin.getFrameVelocityDerivatives(model, pdata, f, _LOCAL)
                self.dvf_dq[f][t] = dq
                self.dvf_dv[f][t] = dv
        if self.g is not None:  # last: gravity passes overwrite Pinocchio's kinematics
            if derivatives:
                self.dg_dq[t] = pin.computeGeneralizedGravityDerivatives(model, pdata, q)
            self.g[t] = pin.computeGeneralizedGravity(model, pdata, q)
