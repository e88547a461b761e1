"""Impulse knots: the instant a foot touches down (Crocoddyl's ActionModelImpulseFwdDynamics).

At an impact the contact frames stop at once: the velocity jumps from v to v+ with

    [ M   Jc^T ] [  v+ ]   [    M v     ]
    [ Jc   0   ] [ -L  ] = [ -r Jc v    ]        (r: restitution, 0 in the gaits)

and q is unchanged. `ImpulseDynamics` solves it with Pinocchio's `impulseDynamics`
(proximal settings mu = 0, one iteration: the exact KKT solve) and differentiates it with
`computeImpulseDynamicsDerivatives`. It fills the dynamics data as the core's "impulse"
integrator expects: `a` holds the jump v+ - v (N, nv), `da_dx` its derivatives (Pinocchio's
ddq_dv is d v+/dv - I, i.e. exactly d(v+ - v)/dv), `f` the contact impulses L (N, nc) [N s]
on the robot in world axes, `df_dx` their derivatives; the controls are dummies (da_du,
df_du stay 0). An impulse knot is `ActionModel(ImpulseDynamics(...), costs,
integrator="impulse")`: no dt, cost evaluated at the pre-impact state and not scaled.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.linalg import dot
from ..validation import as_float
from .contacts import Contact3D, Contact6D, ContactData, ContactDynamics
from .dynamics import Actuation
from .state import StateMultibody

__all__ = ["Impulse3D", "Impulse6D", "ImpulseDynamics"]


class Impulse3D(Contact3D):
    """A point impact at the origin of `frame`: 3 impulse components in world axes; name
    default '<frame>_impulse' (Crocoddyl's ImpulseModel3D, LOCAL_WORLD_ALIGNED)."""

    def __init__(self, state: StateMultibody, frame, name=None):
        fid = Contact3D(state, frame).frame_id
        super().__init__(state, fid, (0.0, 0.0), name=name or f"{state.model.frames[fid].name}_impulse")


class Impulse6D(Contact6D):
    """An impact of the whole frame: impulse and angular impulse (6) in world axes; name
    default '<frame>_impulse' (Crocoddyl's ImpulseModel6D, LOCAL_WORLD_ALIGNED)."""

    def __init__(self, state: StateMultibody, frame, name=None):
        fid = Contact3D(state, frame).frame_id
        super().__init__(state, fid, (0.0, 0.0), name=name or f"{state.model.frames[fid].name}_impulse")


class ImpulseDynamics(ContactDynamics):
    """The velocity jump of an impact on `impulses` (Impulse3D / Impulse6D, stacked by name).
    nu: the problem's control dimension (dummy controls, default nv - 6); r_coeff: the
    restitution coefficient (0: the feet stop)."""

    kind = "impulse"

    def __init__(self, state: StateMultibody, impulses=(), nu: int | None = None, r_coeff: float = 0.0):
        actuation = Actuation.floating_base(state) if nu is None else Actuation(state, actuated=range(state.nv - nu, state.nv))
        super().__init__(state, actuation, impulses)
        self.r_coeff = as_float(r_coeff, "r_coeff", low=0.0, high=1.0)

    def euler_rollout(self, integ, kin, W, U, dt: float):
        """None: an impact is not a time step (the impulse integrator steps it)."""
        return None

    def impulse_rollout(self, integ, kin, W, U):
        """The forward pass of a run of these knots under the impulse integrator
        (`ImpulseRollout`), or None when the costs read more than frame placements (the
        generic `stepper` steps the knots then)."""
        if not kin.placements_only:
            return None
        return ImpulseRollout(self, integ, kin, W, U)

    def evaluate(self, data: ContactData, X, U, derivatives: bool, on_knot=None, rows=None):
        """Fill data.a = v+ - v and data.f (and with derivatives da_dx, df_dx) for X (N, nx);
        U is ignored. One Pinocchio data serves all N knots, so a single knot's impulseDynamics
        stays in it: with derivatives at the knot a values pass left (a gait's touch-down
        knot, stepped by the forward pass), only the derivatives are computed."""
        nq = self.state.nq
        single = X.shape[0] == 1
        held = data.reused = derivatives and single and data.holds(X, U)
        for t in rows or range(X.shape[0]):
            q, v = X[t, :nq], X[t, nq:]
            if held:
                self.derivatives(data, t)
            else:
                self.knot(data, t, q, v, None, derivatives)
            if on_knot is not None:  # placements (and Jacobians) at q; velocities not left
                on_knot(t, q, v, data.pin, derivatives, True, False)
        if single and not derivatives:
            data.hold(X, U)
        else:
            data.evaluated = False
        return data

    def knot(self, data: ContactData, t: int, q, v, u=None, derivatives: bool = False) -> None:
        """Knot t of data at q (nq,), v (nv,) (u: ignored): the jump a = v+ - v and the
        impulses f (and with derivatives their Jacobians), in the one Pinocchio data
        data.pin, which keeps the joint placements."""
        pdata = data.pin
        np.subtract(pin.impulseDynamics(self.state.model, pdata, q, v, self.constraint_models, data.cds,
                                        self.r_coeff, data.prox), v, out=data.a[t])
        data.f[t] = pdata.impulse_c
        if derivatives:
            self.derivatives(data, t)

    def derivatives(self, data: ContactData, t: int) -> None:
        """da_dx, df_dx of knot t, whose impulseDynamics is in data.pin."""
        pdata, nv = data.pin, self.state.nv
        # Pinocchio 4.0.0 writes only the columns of the contact joints' ancestors into
        # these buffers and reads all of them: clear them, else a previous knot's values
        # leak into the Jacobians
        pdata.dvc_dq[:] = 0.0
        pdata.dac_da[:] = 0.0
        pin.computeImpulseDynamicsDerivatives(self.state.model, pdata, self.constraint_models, data.cds,
                                              self.r_coeff, data.prox)
        data.da_dx[t, :, :nv] = pdata.ddq_dq
        data.da_dx[t, :, nv:] = pdata.ddq_dv
        data.df_dx[t, :, :nv] = pdata.dlambda_dq
        data.df_dx[t, :, nv:] = pdata.dlambda_dv

    def quasi_static(self, x) -> np.ndarray:
        """Zeros (nu,): the dummy controls of an impulse knot."""
        return np.zeros(self.nu)


class ImpulseRollout:
    """The forward pass of a run of n impulse knots (a gait's touch-down, n = 1): per knot
    what the generic pass computes (u = us + alpha k + K (x (-) xs), the jump dv of
    `ImpulseDynamics.knot`, x+ = (q, v + dv), the gap's share), the same operations in
    the same order, with the per-knot views made once; the frames' placements are read
    off the joint placements impulseDynamics leaves. W, U: see
    pinddp.multibody.euler.EulerRollout. A single knot's impulseDynamics stays held for
    the linearization of an accepted trial (`ContactData.hold`), as `evaluate` leaves it.
    No derivatives on the way (`derivatives` False)."""

    derivatives = False

    def __init__(self, dynamics: ImpulseDynamics, integ, kin, W, U):
        self.dynamics, self.state, self.integ = dynamics, dynamics.state, integ
        nq, nx = self.state.nq, self.state.nx
        self.dx = np.empty(self.state.ndx)
        self.Kdx = np.empty(U.shape[1])
        self.X, self.U = W[:-1, :nx], U
        dyn, xnext = integ.dyn, integ.xnext
        self.knots = [(W[i, :nq], W[i, nq:nx], U[i], W[i + 1, :nx], xnext[i], xnext[i, :nq], xnext[i, nq:],
                       dyn.a[i], [(f, kin.H[f][i]) for f in kin.placement_frames])
                      for i in range(U.shape[0])]

    def run(self, xs, us, K, k, alpha: float, gaps, derivatives: bool = False) -> None:
        """Fill W's rows 1..n and U; leave the jumps, impulses, next states (without the
        gaps) and frame placements in the data (derivatives: ignored)."""
        st, data = self.state, self.integ.dyn
        model, nq, nv, pdata = st.model, st.nq, st.nv, data.pin
        dx, dxv, Kdx = self.dx, self.dx[nv:], self.Kdx
        add, subtract = np.add, np.subtract
        difference, update, knot = pin.difference, pin.updateFramePlacement, self.dynamics.knot
        ubar = us + alpha * k
        for i, (xq, xv, Kt, ub, (q, v, u, xt, xn, xn_q, xn_v, a, frames)) in enumerate(zip(
                xs[:, :nq], xs[:, nq:], K, ubar, self.knots)):
            dx[:nv] = difference(model, xq, q)
            subtract(v, xv, dxv)
            dot(Kt, dx, Kdx)
            add(ub, Kdx, u)
            knot(data, i, q, v)
            for fid, H in frames:
                H[:] = update(model, pdata, fid).homogeneous
            xn_q[:] = q
            add(v, a, xn_v)
            xt[:] = xn if gaps is None else st.integrate(xn, gaps[i])
        if len(self.knots) == 1:  # one Pinocchio data: a single knot's impulseDynamics stays in it
            data.hold(self.X, self.U)
        else:
            data.evaluated = False
