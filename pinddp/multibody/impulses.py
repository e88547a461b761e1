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

    def evaluate(self, data: ContactData, X, U, derivatives: bool, on_knot=None, rows=None):
        """Fill data.a = v+ - v and data.f (and with derivatives da_dx, df_dx) for X (N, nx);
        U is ignored. One Pinocchio data serves all N knots, so a single knot's impulseDynamics
        stays in it: with derivatives at the knot a values pass left (a gait's touch-down
        knot, stepped by the forward pass), only the derivatives are computed."""
        model, pdata, nq, nv = self.state.model, data.pin, self.state.nq, self.state.nv
        cms, cds, prox, r = self.constraint_models, data.cds, data.prox, self.r_coeff
        imp, der = pin.impulseDynamics, pin.computeImpulseDynamicsDerivatives
        single = X.shape[0] == 1
        held = data.reused = derivatives and single and data.holds(X, U)
        for t in rows or range(X.shape[0]):
            q, v = X[t, :nq], X[t, nq:]
            if not held:
                np.subtract(imp(model, pdata, q, v, cms, cds, r, prox), v, out=data.a[t])
                data.f[t] = pdata.impulse_c
            if derivatives:
                # Pinocchio 4.0.0 writes only the columns of the contact joints' ancestors
                # into these buffers and reads all of them: clear them, else a previous
                # knot's values leak into the Jacobians
                pdata.dvc_dq[:] = 0.0
                pdata.dac_da[:] = 0.0
                der(model, pdata, cms, cds, r, prox)
                data.da_dx[t, :, :nv] = pdata.ddq_dq
                data.da_dx[t, :, nv:] = pdata.ddq_dv
                data.df_dx[t, :, :nv] = pdata.dlambda_dq
                data.df_dx[t, :, nv:] = pdata.dlambda_dv
            if on_knot is not None:  # placements (and Jacobians) at q; velocities not left
                on_knot(t, q, v, pdata, derivatives, True, False)
        if single and not derivatives:
            data.hold(X, U)
        else:
            data.evaluated = False
        return data

    def quasi_static(self, x) -> np.ndarray:
        """Zeros (nu,): the dummy controls of an impulse knot."""
        return np.zeros(self.nu)
