"""Rigid contacts and the constrained forward dynamics of a legged robot (Crocoddyl's
DifferentialActionModelContactFwdDynamics with ContactModelMultiple), over a stack of knots.

A contact holds a frame of the robot still: `Contact3D` a point (the frame origin, 3 force
components), `Contact6D` a placement (force and torque, 6). Forces are expressed in the
LOCAL_WORLD_ALIGNED axes (world axes at the frame origin) and are the forces the
environment applies on the robot. The constraint is imposed on the acceleration with
Baumgarte gains (Kp, Kd): the frame's world (classical) acceleration is
-Kp (p - p_ref) - Kd pdot (6D: the log6 error and spatial velocity).

`ContactDynamics(state, actuation, contacts)` solves, at every knot,

    [ M   Jc^T ] [  a ]   [ tau - b(q, v) ]
    [ Jc   0   ] [ -f ] = [     -a0       ]        tau = S u (floating base: [0_6; u])

with Pinocchio's `constraintDynamics` (proximal settings with mu = 0 and one iteration:
the exact KKT solution, Crocoddyl's damping 0) and its derivatives with
`computeConstraintDynamicsDerivatives`. The mass matrix includes the model's armature
(Pinocchio's CRBA adds it). Contacts are stacked in alphabetical order of their names
(Crocoddyl's ContactModelMultiple order), so force stacks compare row for row.
"""
from __future__ import annotations

import re

import numpy as np
import pinocchio as pin

from ..errors import FrameNotFound, InputError, closest, names_list
from ..validation import as_rotation, as_vector
from .dynamics import Actuation, DynamicsData
from .euler import ContactEulerRollout
from .state import StateMultibody

__all__ = ["Contact3D", "Contact6D", "ContactDynamics", "ContactData", "frame_index", "contact_jacobian"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_FEET = re.compile(r"foot|feet|sole|ankle|toe", re.I)


def frame_index(state: StateMultibody, frame) -> int:
    """The id of a frame given by name or id; FrameNotFound lists the foot-like frames."""
    model = state.model
    if isinstance(frame, str):
        if model.existFrame(frame):
            return model.getFrameId(frame)
        names = [f.name for f in model.frames]
        feet = [n for n in names if _FEET.search(n)] or names
        raise FrameNotFound(f"no frame {frame!r}{closest(frame, names)} in {model.name}; "
                            f"its foot-like frames: {names_list(feet)}")
    if isinstance(frame, (int, np.integer)) and 0 <= int(frame) < model.nframes:
        return int(frame)
    raise FrameNotFound(f"frame must be a frame name or an id in [0, {model.nframes}), got {frame!r}")


def _gains(gains, name):
    g = as_vector(gains, f"contact {name!r}: gains (Kp, Kd)", 2)
    if (g < 0).any():
        raise InputError(f"contact {name!r}: gains (Kp, Kd) must be >= 0, got {g.tolist()}")
    return float(g[0]), float(g[1])


class Contact3D:
    """A point contact at the origin of `frame` (name or id): 3 force components in world
    axes. gains (Kp [1/s^2], Kd [1/s]); reference: the world position (3,) the Kp term pulls
    to (default: the frame's position at configuration q, or the origin without q: it
    only matters when Kp > 0); name: default '<frame>_contact'."""

    nc = 3
    kind = "3d"

    def __init__(self, state: StateMultibody, frame, gains=(0.0, 0.0), reference=None, q=None, name=None):
        self.frame_id = frame_index(state, frame)
        frame_name = state.model.frames[self.frame_id].name
        self.name = name or f"{frame_name}_contact"
        self.gains = _gains(gains, self.name)
        self.reference = self._reference(state, reference, q)

    def _reference(self, state, reference, q):
        if reference is not None:
            return pin.SE3(np.eye(3), as_vector(reference, f"contact {self.name!r}: reference", 3))
        return _frame_placement(state, self.frame_id, q, rotation=False)

    def constraint_model(self, model: pin.Model) -> pin.RigidConstraintModel:
        """Pinocchio's RigidConstraintModel of this contact (LOCAL_WORLD_ALIGNED, Baumgarte gains)."""
        frame = model.frames[self.frame_id]
        ctype = pin.ContactType.CONTACT_3D if self.nc == 3 else pin.ContactType.CONTACT_6D
        cm = pin.RigidConstraintModel(ctype, model, frame.parentJoint, frame.placement, 0, self.reference, _LWA)
        bp = cm.baumgarte_corrector_parameters if hasattr(cm, "baumgarte_corrector_parameters") \
            else cm.m_baumgarte_parameters
        bp.Kp, bp.Kd = self.gains
        cm.setBaumgarteCorrectorParameters(bp)
        cm.name = self.name
        return cm


class Contact6D(Contact3D):
    """A placement contact of `frame`: force and torque (6: linear, angular) in world axes at
    the frame origin. reference: (rotation (3, 3), translation (3,)) or a pin.SE3 (default:
    the frame's placement at q, or the identity without q). Kp must be 0: Pinocchio 4.0.0's
    constraint derivatives are wrong for a 6D contact with Kp > 0."""

    nc = 6
    kind = "6d"

    def __init__(self, state: StateMultibody, frame, gains=(0.0, 0.0), reference=None, q=None, name=None):
        super().__init__(state, frame, gains, reference, q, name)
        if self.gains[0] != 0.0:
            raise InputError(f"contact {self.name!r}: a 6D contact needs Kp = 0 (got Kp = {self.gains[0]}); "
                             "allowed: Kd >= 0 with Kp = 0, or a Contact3D with any gains")

    def _reference(self, state, reference, q):
        if reference is None:
            return _frame_placement(state, self.frame_id, q, rotation=True)
        if isinstance(reference, pin.SE3):
            return pin.SE3(reference)
        if not isinstance(reference, (tuple, list)) or len(reference) != 2:
            raise InputError(f"contact {self.name!r}: reference must be a pin.SE3 or (rotation (3, 3), "
                             f"translation (3,)), got {type(reference).__name__}")
        rot = as_rotation(reference[0], f"contact {self.name!r}: reference rotation")
        return pin.SE3(rot, as_vector(reference[1], f"contact {self.name!r}: reference translation", 3))


def _frame_placement(state, frame_id, q, rotation: bool) -> pin.SE3:
    if q is None:
        return pin.SE3.Identity()
    model = state.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, state.check(np.r_[q, np.zeros(model.nv)], "q")[:model.nq])
    M = data.oMf[frame_id]
    return pin.SE3(M.rotation if rotation else np.eye(3), M.translation)


def _selected_columns(S):
    """slice(lo, lo + nu) when S (nv, nu) is the identity's columns lo.. lo + nu (tau = S u
    places u: a floating base), else None."""
    nv, nu = S.shape
    for lo in range(nv - nu + 1):
        if np.array_equal(S, np.eye(nv)[:, lo:lo + nu]):
            return slice(lo, lo + nu)
    return None


def contact_jacobian(model, pdata, contacts) -> np.ndarray:
    """The stacked contact Jacobian (nc, nv) in world axes, from the frames' placements and
    joint Jacobians already in pdata (3D: the linear rows)."""
    rows = []
    for c in contacts:
        J = pin.getFrameJacobian(model, pdata, c.frame_id, _LWA)
        rows.append(J[:3] if c.nc == 3 else J)
    return np.vstack(rows) if rows else np.zeros((0, model.nv))


class ContactData(DynamicsData):
    """DynamicsData plus the contact forces: f (N, nc) stacked in the model's contact order,
    df (N, nc, ndx + nu) = [df/dq, df/dv, df/du] and its views df_dx (N, nc, ndx), df_du
    (N, nc, nu) (one buffer: a force residual's Jacobian is one product with it); tau
    (N, nv) the applied torques.

    pins[t], cdss[t]: knot t's own Pinocchio data and constraint datas (pins[0] is `pin`),
    so that a knot's constraintDynamics stays there until that knot is evaluated again;
    at_X, at_U: the bytes of the inputs X (N, nx), U (N, nu) they hold it for when
    `evaluated` (set by a values-only pass over all knots, e.g. the forward pass: the
    linearization at an accepted trial then only adds the derivatives,
    `ContactDynamics.evaluate`)."""

    def __init__(self, model: "ContactDynamics", N: int):
        super().__init__(model, N)
        st, nu, nc = model.state, model.nu, model.nc
        ndx = st.ndx
        self.f = np.zeros((N, nc))
        self.df = np.zeros((N, nc, ndx + nu))
        self.df_dx = self.df[:, :, :ndx]
        self.df_du = self.df[:, :, ndx:]
        self.prox = pin.ProximalSettings(1e-12, 0.0, 1)  # mu = 0, one iteration: the exact KKT solve
        self.pins = [self.pin] + [st.model.createData() for _ in range(N - 1)]
        self.cdss = []
        for pdata in self.pins:
            cds = pin.StdVec_RigidConstraintData()
            for cm in model.constraint_models:
                cds.append(cm.createData())
            pin.initConstraintDynamics(st.model, pdata, model.constraint_models, cds)
            self.cdss.append(cds)
        self.cds = self.cdss[0]
        # knot t's Pinocchio datas, the rows its values and its derivatives go to, as views made once
        nv = st.nv
        self.sources = [(self.tau[t], self.a[t], self.f[t] if nc else None, self.pins[t], self.cdss[t])
                        for t in range(N)]
        self.sinks = [(self.pins[t], self.cdss[t], self.da_dx[t, :, :nv], self.da_dx[t, :, nv:],
                       self.df_dx[t, :, :nv], self.df_dx[t, :, nv:], self.da_du[t], self.df_du[t])
                      for t in range(N)]
        self.at_X = self.at_U = self.at_shapes = None  # (see hold)
        self.evaluated = False

    def holds(self, X, U) -> bool:
        """Whether the knots' Pinocchio datas hold constraintDynamics at X (N, nx), U (N, nu)."""
        # the same bits (a quarter of np.count_nonzero(X != at_X)'s cost, an eighth of np.array_equal's)
        return (self.evaluated and X.shape == self.at_shapes[0] and U.shape == self.at_shapes[1]
                and X.tobytes() == self.at_X and U.tobytes() == self.at_U)

    def hold(self, X, U) -> None:
        """Record that the knots' datas hold constraintDynamics at X, U (a values-only pass)."""
        self.at_X, self.at_U, self.at_shapes = X.tobytes(), U.tobytes(), (X.shape, U.shape)
        self.evaluated = True


class ContactDynamics:
    """a = the constrained forward dynamics of the robot in the given contacts (none: free
    dynamics). contacts: Contact3D / Contact6D, stacked by name (alphabetical); slices[name]:
    the rows of a contact's force in f (nc,)."""

    kind = "contact"

    def __init__(self, state: StateMultibody, actuation: Actuation | None = None, contacts=()):
        self.state = state
        self.actuation = actuation or Actuation.floating_base(state)
        self.nu = self.actuation.nu
        contacts = list(contacts)
        for c in contacts:
            if not isinstance(c, Contact3D):
                raise InputError(f"contacts must be Contact3D or Contact6D, got {type(c).__name__}")
        names = [c.name for c in contacts]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"contact names must be unique; given twice: {dup}")
        self.contacts = tuple(sorted(contacts, key=lambda c: c.name))
        self.slices, start = {}, 0
        for c in self.contacts:
            self.slices[c.name] = slice(start, start + c.nc)
            start += c.nc
        self.nc = start
        self.constraint_models = pin.StdVec_RigidConstraintModel()
        for c in self.contacts:
            self.constraint_models.append(c.constraint_model(state.model))
        self.columns = _selected_columns(self.actuation.S)

    def contact_slice(self, name: str) -> slice:
        """The rows (of f, df_dx, df_du) of the contact called `name`."""
        if name not in self.slices:
            raise InputError(f"no contact {name!r}{closest(name, self.slices)}; contacts: {names_list(self.slices)}")
        return self.slices[name]

    def create_data(self, N: int) -> ContactData:
        return ContactData(self, N)

    def evaluate(self, data: ContactData, X, U, derivatives: bool, on_knot=None, rows=None):
        """Fill data.a, data.f (and with derivatives da_dx, da_du, df_dx, df_du) for
        X (N, nx), U (N, nu); `rows` (a range) restricts the work to those knots. With
        derivatives at the inputs a values-only pass left (`ContactData.holds`), only the
        derivatives are computed (constraintDynamics is 17 of a knot's 54 us on anymal)."""
        nq, knot = self.state.nq, self.knot
        held = data.reused = derivatives and rows is None and data.holds(X, U)
        pins = data.pins
        for t in rows or range(X.shape[0]):
            q, v = X[t, :nq], X[t, nq:]
            if held:
                self.derivatives(data, t)
            else:
                knot(data, t, q, v, U[t], derivatives)
            if on_knot is not None:  # joint placements; the derivatives leave Jacobians and LOCAL velocities
                on_knot(t, q, v, pins[t], derivatives, True, derivatives)
        if rows is None and not derivatives:
            data.hold(X, U)
        else:  # (the derivatives may leave Pinocchio's buffers other than constraintDynamics does)
            data.evaluated = False
        return data

    def knot(self, data: ContactData, t: int, q, v, u, derivatives: bool) -> None:
        """Knot t of data at q (nq,), v (nv,), u (nu,): tau, a, f (and with derivatives
        their Jacobians); leaves the joint placements in data.pins[t] (with derivatives
        also the joint Jacobians and LOCAL velocities)."""
        tau, a, f, pdata, cds = data.sources[t]
        if self.columns is None:
            np.matmul(self.actuation.S, u, out=tau)
        else:  # S selects columns: tau = [0; u] (the zeros stay)
            tau[self.columns] = u
        a[:] = pin.constraintDynamics(self.state.model, pdata, q, v, tau, self.constraint_models, cds, data.prox)
        if f is not None:  # (no contact, a flight knot: no forces; reading none costs 0.7 us)
            f[:] = pdata.lambda_c
        if derivatives:
            self.derivatives(data, t)

    def derivatives(self, data: ContactData, t: int) -> None:
        """da_dx, da_du, df_dx, df_du of knot t, whose constraintDynamics is in data.pins[t]."""
        pdata, cds, da_dq, da_dv, df_dq, df_dv, da_du, df_du = data.sinks[t]
        # the returned views of Pinocchio's buffers (reading the data's attributes again
        # costs a conversion each, a copy for the force derivatives)
        ddq_dq, ddq_dv, ddq_dtau, dl_dq, dl_dv, dl_dtau = pin.computeConstraintDynamicsDerivatives(
            self.state.model, pdata, self.constraint_models, cds, data.prox)
        da_dq[:] = ddq_dq
        da_dv[:] = ddq_dv
        if self.columns is None:
            np.matmul(ddq_dtau, self.actuation.S, out=da_du)
        else:  # the product with a column selection, exactly
            da_du[:] = ddq_dtau[:, self.columns]
        if not self.nc:  # no contact (a flight): no forces
            return
        df_dq[:] = dl_dq
        df_dv[:] = dl_dv
        if self.columns is None:
            np.matmul(dl_dtau, self.actuation.S, out=df_du)
        else:
            df_du[:] = dl_dtau[:, self.columns]

    def euler_rollout(self, integ, kin, W, U, dt: float):
        """The forward pass of a run of these knots under symplectic Euler
        (pinddp.multibody.euler.ContactEulerRollout), or None when the costs read more
        than frame placements (the generic `stepper` steps the knots then)."""
        if not kin.placements_only:
            return None
        return ContactEulerRollout(self, integ, kin, W, U, dt)

    def quasi_static(self, x) -> np.ndarray:
        """Crocoddyl's quasiStatic: the first nu entries of the minimum-norm (u, f) with
        S u + Jc^T f = g(q) (v taken as 0), by an SVD pseudo-inverse (rcond 1e-12 max(shape))."""
        model, nq = self.state.model, self.state.nq
        pdata = model.createData()
        q = np.asarray(x, dtype=float)[:nq]
        g = pin.computeGeneralizedGravity(model, pdata, q)
        pin.computeJointJacobians(model, pdata, q)
        pin.updateFramePlacements(model, pdata)
        Js = np.hstack([self.actuation.S, contact_jacobian(model, pdata, self.contacts).T])
        return (np.linalg.pinv(Js, rcond=1e-12 * max(Js.shape)) @ g)[:self.nu]
