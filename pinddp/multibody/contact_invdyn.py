"""Contact inverse dynamics (Crocoddyl's DifferentialActionModelContactInvDynamics), over a
stack of knots.

The controls are the accelerations and the contact forces, u = [a (nv); f (nf)]: the first
nc entries of f are the forces of the contacts (stacked by name, world axes at the frame
origin, as `ContactDynamics`), the remaining nf - nc are unused slots. The slots exist
because a shooting problem has one control dimension for all its knots, while a gait's
knots have 2, 3 or 4 feet (6D: 1 or 2 soles) on the ground: every knot of a gait uses
nf = the largest nc, and a knot with fewer contacts holds its spare slots at 0 (as
Crocoddyl holds an inactive contact's force at 0). The dynamics are not solved but imposed
as equalities h(x, u) = 0 (`InverseDynamicsResidual`, imposed by the Augmented Lagrangian
through `core.constraints.ResidualEquality`), h stacking

- the un-actuated rows (the free flyer's 6) of tau = RNEA(q, v, a) - sum_c Jc^T f_c
  [N, N m];
- per contact its acceleration with the Baumgarte term (Kp = 0): a point's classical
  acceleration + Kd times its velocity, a placement's spatial acceleration + Kd times its
  spatial velocity, in world axes [m/s^2, rad/s^2];
- the unused force slots [N].

The data carries what the residuals read: tau (N, nv) and its Jacobians, the actuated
rows `effort` (N, na) = S^T tau (the joint effort Crocoddyl's ResidualModelJointEffort
penalizes) with `deffort_dx`, `deffort_du`, and the forces as ContactData carries them
(f (N, nc), df = [df/dx, df/du] with views df_dx, df_du) so the force and cone residuals of
pinddp.multibody.contact_residuals apply unchanged. Derivatives are analytic: Pinocchio's
RNEA derivatives with the forces as external forces, corrected for the forces being fixed
in world (not joint) axes, and the frame acceleration derivatives (LOCAL, then rotated).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.constraints import ResidualEquality
from ..core.linalg import matvec
from ..core.residuals import Residual
from ..errors import InputError
from ..validation import as_int
from .contacts import ContactDynamics, contact_jacobian
from .dynamics import Actuation, DynamicsData, triangle_indices
from .impulses import ImpulseDynamics
from .state import StateMultibody

__all__ = ["ContactInvDynamics", "ContactInvData", "InverseDynamicsResidual", "ImpulseInvDynamics"]

_LOCAL = pin.ReferenceFrame.LOCAL
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_ZERO3 = np.zeros(3)


def _skews(w) -> np.ndarray:
    """The cross-product matrices (n, 3, 3) of the rows of w (n, 3)."""
    S = np.zeros((w.shape[0], 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return S


class ContactInvData(DynamicsData):
    """DynamicsData (a = u[:nv], da_du = [I, 0]) plus tau's Jacobians, the effort S^T tau
    (N, na) with deffort_dx (N, na, ndx), deffort_du (N, na, nu), the forces f (N, nc) with
    df (N, nc, ndx + nu) and its views df_dx, df_du, and the equality h (N, nh) with dh_dx
    (N, nh, ndx), dh_du (N, nh, nu)."""

    def __init__(self, model: "ContactInvDynamics", N: int):
        super().__init__(model, N)
        nv, ndx, nu, nc, na, nh = model.state.nv, model.state.ndx, model.nu, model.nc, model.na, model.nh
        self.da_du[:, :, :nv] = np.eye(nv)
        self.effort = np.zeros((N, na))
        self.deffort_dx = np.zeros((N, na, ndx))
        self.deffort_du = np.zeros((N, na, nu))
        self.f = np.zeros((N, nc))
        self.df = np.zeros((N, nc, ndx + nu))
        self.df_dx = self.df[:, :, :ndx]
        self.df_du = self.df[:, :, ndx:]
        self.df_du[:, :, nv:nv + nc] = np.eye(nc)  # the forces are controls
        self.h = np.zeros((N, nh))
        self.dh_dx = np.zeros((N, nh, ndx))
        self.dh_du = np.zeros((N, nh, nu))
        spare = model.nf - nc
        self.dh_du[:, nh - spare:, nu - spare:] = np.eye(spare)  # h = the spare slots themselves
        K = len(model.contacts)  # per knot and contact: what the batched Jacobians read
        self.R = np.zeros((N, K, 3, 3))  # the frame's world rotation
        self.J = np.zeros((N, K, 6, nv))  # LOCAL frame Jacobian
        self.v_local = np.zeros((N, K, 6))  # LOCAL frame velocity
        self.dv_dq, self.da_dq, self.da_dv = (np.zeros((N, K, 6, nv)) for _ in range(3))  # LOCAL
        self.fext = pin.StdVec_Force()
        for _ in range(model.state.model.njoints):
            self.fext.append(pin.Force.Zero())


class ContactInvDynamics(ContactDynamics):
    """The inverse dynamics of a floating-base robot in the given contacts (Contact3D /
    Contact6D with Kp = 0; none: a flight phase). nf: the force slots in u (default nc, at
    least nc); nu = nv + nf. The AL imposes `equality()` (h above); ForwardDynamics-like
    Euler integration of a = u[:nv] by the knot's integrator."""

    kind = "contact_invdyn"

    def __init__(self, state: StateMultibody, actuation: Actuation | None = None, contacts=(), nf=None):
        super().__init__(state, actuation, contacts)
        for c in self.contacts:
            if c.gains[0] != 0.0:
                raise InputError(f"contact {c.name!r}: inverse dynamics takes Kp = 0 (got Kp = {c.gains[0]}); "
                                 "allowed: Kd >= 0")
        self.nf = self.nc if nf is None else as_int(nf, "nf (the force slots)", low=self.nc)
        S = self.actuation.S
        self.na = S.shape[1]
        self.unactuated = np.flatnonzero(~S.any(axis=1))  # rows of tau no motor drives
        self.nu = state.nv + self.nf
        self.nh = self.unactuated.size + self.nf
        model = state.model
        # per contact: (frame id, parent joint, joint-from-frame placement, rows of f, Kd, 6D)
        self.frames = [(c.frame_id, model.frames[c.frame_id].parentJoint, model.frames[c.frame_id].placement,
                        self.slices[c.name], c.gains[1], c.nc == 6) for c in self.contacts]
        joints = [fr[1] for fr in self.frames]
        self.shared_joints = sorted({j for j in joints if joints.count(j) > 1})
        self.triangles = triangle_indices(state.nv)

    def create_data(self, N: int) -> ContactInvData:
        return ContactInvData(self, N)

    def equality(self, name: str = "dynamics"):
        """The ResidualEquality h(x, u) = 0 of these knots (for ActionModel(constraints=...))."""
        return ResidualEquality(InverseDynamicsResidual(self), name=name, kind="contact_invdyn")

    def evaluate(self, data: ContactInvData, X, U, derivatives: bool, on_knot=None, rows=None):
        """Fill data.a, tau, effort, f, h (and with derivatives their Jacobians) for
        X (N, nx), U (N, nu); `rows` (a range) restricts the work to those knots."""
        nq, nv, nc, nu6 = self.state.nq, self.state.nv, self.nc, self.unactuated.size
        for t in rows or range(X.shape[0]):
            q, v, u = X[t, :nq], X[t, nq:], U[t]
            a = u[:nv]
            data.a[t] = a
            data.f[t] = u[nv:nv + nc]
            data.h[t, nu6 + nc:] = u[nv + nc:]  # the unused force slots
            self._knot(data, t, q, v, a, derivatives)
            if on_knot is not None:  # RNEA(-derivatives): placements (Jacobians) and LOCAL velocities
                on_knot(t, q, v, data.pin, derivatives, derivatives, True)
        if derivatives:
            r = rows or range(X.shape[0])
            self._jacobians(data, slice(r.start, r.stop))
        return data

    def _knot(self, data, t, q, v, a, derivatives):
        """tau, effort and h of knot t (the spare rows aside); with derivatives their
        Jacobians. The contact accelerations are read after forwardKinematics(q, v, a),
        before RNEA (whose passes leave gravity in the accelerations)."""
        model, pdata, nu6 = self.state.model, data.pin, self.unactuated.size
        pin.forwardKinematics(model, pdata, q, v, a)
        self._external_forces(data, t)
        h = data.h[t]
        for fid, _, _, sl, kd, six in self.frames:
            vf = pin.getFrameVelocity(model, pdata, fid, _LWA)
            if six:  # spatial acceleration + Kd spatial velocity, in world axes
                h[nu6 + sl.start:nu6 + sl.stop] = pin.getFrameAcceleration(model, pdata, fid, _LWA).vector
                h[nu6 + sl.start:nu6 + sl.stop] += kd * vf.vector
            else:  # the point's classical acceleration + Kd its velocity, in world axes
                h[nu6 + sl.start:nu6 + sl.stop] = pin.getFrameClassicalAcceleration(model, pdata, fid, _LWA).linear
                h[nu6 + sl.start:nu6 + sl.stop] += kd * vf.linear
        if derivatives:
            dq, dv, M = pin.computeRNEADerivatives(model, pdata, q, v, a, data.fext)
            data.tau[t] = pdata.tau
            self._knot_derivatives(data, t, dq, dv, M)
        else:
            data.tau[t] = pin.rnea(model, pdata, q, v, a, data.fext)
        data.effort[t] = data.tau[t] @ self.actuation.S
        h[:nu6] = data.tau[t, self.unactuated]

    def _external_forces(self, data, t) -> None:
        """data.fext from the forces f[t] (world axes at the frames) as forces in the parent
        joints' frames; the frames' world rotations into data.R[t]."""
        model, pdata, f, fext = self.state.model, data.pin, data.f[t], data.fext
        for j in self.shared_joints:  # joints carrying two contacts accumulate: start from 0
            fext[j] = pin.Force.Zero()
        for k, (fid, joint, jMf, sl, _, six) in enumerate(self.frames):
            R = data.R[t, k]
            R[:] = pin.updateFramePlacement(model, pdata, fid).rotation
            torque = R.T @ f[sl.start + 3:sl.stop] if six else _ZERO3
            wrench = jMf.act(pin.Force(R.T @ f[sl.start:sl.start + 3], torque))
            fext[joint] = fext[joint] + wrench if joint in self.shared_joints else wrench

    def _knot_derivatives(self, data, t, dq, dv, M):
        """Knot t's part of the Jacobians after pin.computeRNEADerivatives (dq, dv: of RNEA
        with the external forces fixed in the joints' frames; M: its upper triangle): tau's
        blocks and the frames' LOCAL Jacobians and derivatives, for `_jacobians`."""
        model, pdata, nv = self.state.model, data.pin, self.state.nv
        data.dtau_dx[t, :, :nv] = dq
        data.dtau_dx[t, :, nv:] = dv
        Mf = data.dtau_du[t, :, :nv]
        Mf[:] = M
        low, up = self.triangles
        Mf[low] = Mf[up]
        for k, (fid, *_) in enumerate(self.frames):
            data.v_local[t, k] = pin.getFrameVelocity(model, pdata, fid, _LOCAL).vector
            # d(acceleration)/da is the frame's LOCAL Jacobian
            data.dv_dq[t, k], data.da_dq[t, k], data.da_dv[t, k], data.J[t, k] = \
                pin.getFrameAccelerationDerivatives(model, pdata, fid, _LOCAL)

    def _jacobians(self, data, rows: slice) -> None:
        """dtau, deffort and dh of the knots `rows`, as stacks, from `_knot_derivatives`."""
        nv, nu6 = self.state.nv, self.unactuated.size
        dtau_dx, dtau_du = data.dtau_dx[rows], data.dtau_du[rows]
        dh_dx, dh_du, f, h = data.dh_dx[rows], data.dh_du[rows], data.f[rows], data.h[rows]
        for k, (_, _, _, sl, kd, six) in enumerate(self.frames):
            R, J, vl = data.R[rows, k], data.J[rows, k], data.v_local[rows, k]
            dv_dq, da_dq, da_dv = data.dv_dq[rows, k], data.da_dq[rows, k], data.da_dv[rows, k]
            Jw = J[:, 3:]
            RJw = R @ Jw
            Rt = R.transpose(0, 2, 1)
            hr = slice(nu6 + sl.start, nu6 + sl.stop)
            # the forces are fixed in world axes: their local components turn with the frame,
            # d f_local / dq = [f_local]x J_angular (the RNEA derivatives hold them fixed locally)
            turn = J[:, :3].transpose(0, 2, 1) @ _skews(matvec(Rt, f[:, sl.start:sl.start + 3]))
            if six:
                turn += Jw.transpose(0, 2, 1) @ _skews(matvec(Rt, f[:, sl.start + 3:sl.stop]))
                dy_dq, dy_dv = da_dq + kd * dv_dq, da_dv + kd * J
                blocks = ((slice(0, 3), hr.start), (slice(3, 6), hr.start + 3))
            else:  # the classical acceleration's w x v term
                W, V = _skews(vl[:, 3:]), _skews(vl[:, :3])
                dy_dq = da_dq[:, :3] + W @ dv_dq[:, :3] - V @ dv_dq[:, 3:] + kd * dv_dq[:, :3]
                dy_dv = da_dv[:, :3] + W @ J[:, :3] - V @ J[:, 3:] + kd * J[:, :3]
                blocks = ((slice(0, 3), hr.start),)
            for b, r0 in blocks:
                r = slice(r0, r0 + 3)
                np.subtract(R @ dy_dq[:, b], _skews(h[:, r]) @ RJw, out=dh_dx[:, r, :nv])
                np.matmul(R, dy_dv[:, b], out=dh_dx[:, r, nv:])
                np.matmul(R, J[:, b], out=dh_du[:, r, :nv])
            dtau_dx[:, :, :nv] -= turn @ Jw
            dtau_du[:, :, nv + sl.start:nv + sl.stop] = -dh_du[:, hr, :nv].transpose(0, 2, 1)
        St = np.ascontiguousarray(self.actuation.S.T)
        np.matmul(St, dtau_dx, out=data.deffort_dx[rows])
        np.matmul(St, dtau_du, out=data.deffort_du[rows])
        dh_dx[:, :nu6] = dtau_dx[:, self.unactuated]
        dh_du[:, :nu6] = dtau_du[:, self.unactuated]

    def euler_rollout(self, integ, kin, W, U, dt: float):
        """None: the generic `stepper` steps these knots (a = u[:nv] needs no solve)."""
        return None

    def quasi_static(self, x) -> np.ndarray:
        """Crocoddyl's quasiStatic of this model: a = 0 and the contact forces of the
        minimum-norm (tau_a, f) with S tau_a + Jc^T f = g(q) (SVD least squares, rcond
        1e-12 max(shape)); spare slots 0. (nu,)"""
        model, nv = self.state.model, self.state.nv
        pdata = model.createData()
        q = np.asarray(x, dtype=float)[:self.state.nq]
        pin.computeJointJacobians(model, pdata, q)
        pin.updateFramePlacements(model, pdata)
        Js = np.hstack([self.actuation.S, contact_jacobian(model, pdata, self.contacts).T])
        sol = np.linalg.lstsq(Js, pin.computeGeneralizedGravity(model, pdata, q), rcond=1e-12 * max(Js.shape))[0]
        u = np.zeros(self.nu)
        u[nv:nv + self.nc] = sol[self.na:]
        return u


class InverseDynamicsResidual(Residual):
    """r = h(x, u) (nh,) of a ContactInvDynamics (read from the knot's dynamics data); Rq,
    Rv, Ru its Jacobians. Give it to core.constraints.ResidualEquality (`equality()`)."""

    kind = "contact_invdyn"
    uses_q = uses_v = uses_u = True

    def __init__(self, dynamics: ContactInvDynamics):
        if not isinstance(dynamics, ContactInvDynamics):
            raise InputError(f"an inverse-dynamics residual needs a ContactInvDynamics, got {type(dynamics).__name__}")
        super().__init__(dynamics.state, dynamics.nu, dynamics.nh)
        self.dynamics = dynamics

    def _data(self, kin):
        dyn = getattr(kin, "dynamics", None)
        if not isinstance(dyn, ContactInvData) or dyn.h.shape[1] != self.nr:
            raise InputError("the inverse-dynamics equality reads its knot's ContactInvDynamics data: use it at a "
                             "running knot of the dynamics it was built for")
        return dyn

    def calc(self, data, kin, X, U):
        data.r[:] = self._data(kin).h

    def calc_diff(self, data, kin, X, U):
        dyn = self._data(kin)
        nv = self.nv
        data.r[:] = dyn.h
        data.Rq[:] = dyn.dh_dx[:, :, :nv]
        data.Rv[:] = dyn.dh_dx[:, :, nv:]
        data.Ru[:] = dyn.dh_du


class ImpulseInvDynamics(ImpulseDynamics):
    """An impact knot of a contact inverse-dynamics problem: ImpulseDynamics (the same
    velocity jump and impulses) with the problem's nu = nv + nf dummy controls, wider than
    any actuation (ImpulseDynamics' own nu is at most nv)."""

    def __init__(self, state: StateMultibody, impulses, nu: int, r_coeff: float = 0.0):
        super().__init__(state, impulses, r_coeff=r_coeff)
        self.nu = as_int(nu, "nu (the problem's control dimension)", low=1)
