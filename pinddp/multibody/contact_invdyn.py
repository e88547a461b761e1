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
from ..core.residuals import Residual
from ..errors import InputError
from ..validation import as_int
from .contacts import ContactDynamics, contact_jacobian
from .dynamics import Actuation, DynamicsData
from .impulses import ImpulseDynamics
from .state import StateMultibody

__all__ = ["ContactInvDynamics", "ContactInvData", "InverseDynamicsResidual", "ImpulseInvDynamics"]

_LOCAL = pin.ReferenceFrame.LOCAL


def _skew(w) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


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
        return data

    def _knot(self, data, t, q, v, a, derivatives):
        """tau, effort and h of knot t (the spare rows aside); with derivatives their
        Jacobians. The contact accelerations are read after forwardKinematics(q, v, a),
        before RNEA (whose passes leave gravity in the accelerations)."""
        model, pdata, nu6 = self.state.model, data.pin, self.unactuated.size
        pin.forwardKinematics(model, pdata, q, v, a)
        rots = self._external_forces(data, t)
        vels = []
        for (fid, _, _, sl, kd, six), R in zip(self.frames, rots):
            vf = pin.getFrameVelocity(model, pdata, fid, _LOCAL)
            af = pin.getFrameAcceleration(model, pdata, fid, _LOCAL)
            if six:  # spatial acceleration + Kd spatial velocity, both blocks to world axes
                y = af.vector + kd * vf.vector
                data.h[t, nu6 + sl.start:nu6 + sl.stop] = np.r_[R @ y[:3], R @ y[3:]]
            else:  # the point's classical acceleration + Kd its velocity
                y = af.linear + np.cross(vf.angular, vf.linear) + kd * vf.linear
                data.h[t, nu6 + sl.start:nu6 + sl.stop] = R @ y
            vels.append((vf, y))
        if derivatives:
            dq, dv, M = pin.computeRNEADerivatives(model, pdata, q, v, a, data.fext)
            data.tau[t] = pdata.tau
            self._derivatives(data, t, dq, dv, M, rots, vels)
        else:
            data.tau[t] = pin.rnea(model, pdata, q, v, a, data.fext)
        data.effort[t] = data.tau[t] @ self.actuation.S
        data.h[t, :nu6] = data.tau[t, self.unactuated]

    def _external_forces(self, data, t) -> list:
        """data.fext from the forces f[t] (world axes at the frames) as forces in the parent
        joints' frames; returns the frames' world rotations (3, 3)."""
        model, pdata, f = self.state.model, data.pin, data.f[t]
        for fx in data.fext:
            fx.setZero()
        rots = []
        for fid, joint, jMf, sl, _, six in self.frames:
            R = pin.updateFramePlacement(model, pdata, fid).rotation.copy()
            lin = R.T @ f[sl.start:sl.start + 3]
            ang = R.T @ f[sl.start + 3:sl.stop] if six else np.zeros(3)
            data.fext[joint] = data.fext[joint] + jMf.act(pin.Force(lin, ang))
            rots.append(R)
        return rots

    def _derivatives(self, data, t, dq, dv, M, rots, vels):
        """The Jacobians of knot t after pin.computeRNEADerivatives (dq, dv: of RNEA with the
        external forces fixed in the joints' frames; M: its upper triangle)."""
        model, pdata, nv, nu6 = self.state.model, data.pin, self.state.nv, self.unactuated.size
        dtau_dx, dtau_du, dh_dx, dh_du, f = data.dtau_dx[t], data.dtau_du[t], data.dh_dx[t], data.dh_du[t], data.f[t]
        dtau_dx[:, :nv] = dq
        dtau_dx[:, nv:] = dv
        dtau_du[:, :nv] = np.triu(M) + np.triu(M, 1).T
        for (fid, _, _, sl, kd, six), R, (vf, y) in zip(self.frames, rots, vels):
            J = pin.getFrameJacobian(model, pdata, fid, _LOCAL)
            v_dq, a_dq, a_dv, _ = pin.getFrameAccelerationDerivatives(model, pdata, fid, _LOCAL)
            RJw = R @ J[3:]
            rows = slice(nu6 + sl.start, nu6 + sl.stop)
            # the forces are fixed in world axes: their local components turn with the frame,
            # d f_local / dq = [f_local]x J_angular (the RNEA derivatives hold them fixed locally)
            fl = R.T @ f[sl.start:sl.start + 3]
            turn = J[:3].T @ _skew(fl)
            if six:
                turn = turn + J[3:].T @ _skew(R.T @ f[sl.start + 3:sl.stop])
                dy_dq, dy_dv = a_dq + kd * v_dq, a_dv + kd * J
                for b in (slice(0, 3), slice(3, 6)):
                    r = slice(rows.start + b.start, rows.start + b.stop)
                    dh_dx[r, :nv] = R @ dy_dq[b] - _skew(R @ y[b]) @ RJw
                    dh_dx[r, nv:] = R @ dy_dv[b]
                    dh_du[r, :nv] = R @ J[b]
            else:
                w, vl = _skew(vf.angular), _skew(vf.linear)
                dy_dq = a_dq[:3] + w @ v_dq[:3] - vl @ v_dq[3:] + kd * v_dq[:3]
                dy_dv = a_dv[:3] + w @ J[:3] - vl @ J[3:] + kd * J[:3]
                dh_dx[rows, :nv] = R @ dy_dq - _skew(R @ y) @ RJw
                dh_dx[rows, nv:] = R @ dy_dv
                dh_du[rows, :nv] = R @ J[:3]
            dtau_dx[:, :nv] -= turn @ J[3:]
            dtau_du[:, nv + sl.start:nv + sl.stop] = -dh_du[rows, :nv].T
        data.deffort_dx[t] = self.actuation.S.T @ dtau_dx
        data.deffort_du[t] = self.actuation.S.T @ dtau_du
        dh_dx[:nu6] = dtau_dx[self.unactuated]
        dh_du[:nu6] = dtau_du[self.unactuated]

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
