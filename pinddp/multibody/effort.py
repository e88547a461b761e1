"""Residuals of inverse dynamics: the joint effort and the un-actuated torque.

With inverse dynamics the controls are accelerations (and contact forces) and the torque
tau = RNEA(q, v, a) (- J^T f) follows. The knot's dynamics data (`kin.dynamics`, an
InverseDynamics' or a contact inverse dynamics' data) carries

    tau (N, nv), dtau_dx (N, nv, ndx), dtau_du (N, nv, nu),
    effort (N, na), deffort_dx (N, na, ndx), deffort_du (N, na, nu),

the effort being the na actuation commands that produce tau (full actuation: tau itself;
tau = S w: w = S^+ tau, Crocoddyl's torque transform). These residuals read only those:

- `JointEffortResidual`: r = effort - reference (Crocoddyl's ResidualModelJointEffort),
  the control regularization of an inverse-dynamics problem;
- `ActuationResidual`: r = the un-actuated rows of tau (Crocoddyl's
  ResidualModelActuation): no motor drives them, so they must vanish; `actuation_equality`
  makes that the running knots' equality constraint (imposed by SOLVERS["al"]).
"""
from __future__ import annotations

import numpy as np

from ..core.constraints import ResidualEquality
from ..core.residuals import Residual
from ..errors import InputError
from ..validation import as_int, as_vector
from .state import FREE_FLYER, root_joint

__all__ = ["JointEffortResidual", "ActuationResidual", "actuation_equality", "floating_base_rows"]


def floating_base_rows(state) -> np.ndarray:
    """The velocity indices (6,) of a free-flyer root joint (InputError without one)."""
    kind = root_joint(state.model)
    if kind != FREE_FLYER:
        raise InputError(f"the default un-actuated rows are a free-flyer root's; this model's joint 1 is {kind}: "
                         "give the un-actuated velocity indices")
    root = state.model.joints[1]
    return np.arange(root.idx_v, root.idx_v + root.nv)


def _inverse_data(kin, residual):
    """The knot's inverse-dynamics data, or InputError (a terminal knot, forward dynamics)."""
    d = getattr(kin, "dynamics", None)
    if d is None or not hasattr(d, "effort"):
        raise InputError(f"{residual.kind} residual: needs the knot's inverse dynamics (its torques); "
                         "use it at running knots of an InverseDynamics (or contact inverse dynamics) model")
    return d


def _copy_rows(data, Rx, Ru, nv: int) -> None:
    """Rq, Rv, Ru of the residual data from the blocks (N, nr, ndx), (N, nr, nu)."""
    data.Rq[:] = Rx[:, :, :nv]
    data.Rv[:] = Rx[:, :, nv:]
    data.Ru[:] = Ru


class JointEffortResidual(Residual):
    """r = effort - reference (na,) [N m, N]: the actuation commands of the knot's torque.

    na: the number of commands; default len(reference), else every joint but a free-flyer
    root (full actuation without one). reference: (na,) (default zero). Depends on q, v
    and u (effort = S^+ RNEA(q, v, a))."""

    kind = "joint_effort"
    uses_q = uses_v = uses_u = True

    def __init__(self, state, nu: int, reference=None, na: int | None = None):
        if na is None:
            na = len(np.atleast_1d(reference)) if reference is not None else state.nv - _root_nv(state)
        na = as_int(na, "na", low=1)
        super().__init__(state, nu, na)
        self.reference = np.zeros(na) if reference is None else as_vector(reference, "joint effort reference", na)

    def _effort(self, data, kin):
        d = _inverse_data(kin, self)
        if d.effort.shape[1] != self.nr:
            raise InputError(f"joint_effort residual: built for na = {self.nr} commands, the dynamics has "
                             f"{d.effort.shape[1]}: give na= (the actuation's nu)")
        np.subtract(d.effort, self.reference, out=data.r)
        return d

    def calc(self, data, kin, X, U):
        self._effort(data, kin)

    def calc_diff(self, data, kin, X, U):
        d = self._effort(data, kin)
        _copy_rows(data, d.deffort_dx, d.deffort_du, self.nv)


class ActuationResidual(Residual):
    """r = tau[unactuated] (nr = len(unactuated)) [N m, N]: the torque rows no command
    drives, zero for a feasible knot. unactuated: velocity indices (default: a free-flyer
    root's six, the floating base of a legged robot; an InverseDynamics gives its own
    as `dynamics.unactuated`)."""

    kind = "actuation"
    uses_q = uses_v = uses_u = True

    def __init__(self, state, nu: int, unactuated=None):
        rows = floating_base_rows(state) if unactuated is None else np.asarray(unactuated, dtype=int).reshape(-1)
        if rows.size == 0 or rows.min() < 0 or rows.max() >= state.nv or np.unique(rows).size != rows.size:
            raise InputError(f"un-actuated rows must be distinct velocity indices in [0, {state.nv}), "
                             f"at least one, got {rows.tolist()}")
        super().__init__(state, nu, rows.size)
        self.rows = rows
        self.rows.setflags(write=False)

    def calc(self, data, kin, X, U):
        data.r[:] = _inverse_data(kin, self).tau[:, self.rows]

    def calc_diff(self, data, kin, X, U):
        d = _inverse_data(kin, self)
        data.r[:] = d.tau[:, self.rows]
        _copy_rows(data, d.dtau_dx[:, self.rows], d.dtau_du[:, self.rows], self.nv)


def _root_nv(state) -> int:
    """6 for a free-flyer root joint, else 0 (the commands of the default actuation)."""
    return 6 if root_joint(state.model) == FREE_FLYER else 0


def actuation_equality(dynamics, name: str = "tau"):
    """The running knots' equality tau[unactuated] = 0 of an under-actuated InverseDynamics
    (a ResidualEquality for `ActionModel(constraints=...)`), or None when every row is
    driven (nothing to impose). name: Crocoddyl's ("tau")."""
    rows = getattr(dynamics, "unactuated", None)
    if rows is None:
        raise InputError(f"actuation_equality needs an InverseDynamics, got {type(dynamics).__name__}")
    if len(rows) == 0:
        return None
    return ResidualEquality(ActuationResidual(dynamics.state, dynamics.nu, rows), name=name)
