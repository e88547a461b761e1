"""The action model of a knot: integrated dynamics + cost sum + constraints.

One `ActionModel` serves a whole run of knots that share it: `create_data(N)` allocates
every buffer for N knots once, and `calc` / `calc_diff` evaluate all N knots in one
Pinocchio loop (dynamics, then the frames the costs need, read from the same Pinocchio
data) followed by stacked numpy algebra. `U=None` marks the terminal knot: no dynamics,
cost not scaled by dt (docs/design.md section 1).

Constraints (`constraints`, part of the immutable model) are evaluated by the solvers
that handle them. A solver may set `ActionData.penalty` in its own data: calc_costs and
calc_diff then add it to the cost and its derivatives after the cost sum (the Augmented
Lagrangian, pinddp.solvers.al, does so; the model is never changed by a solve).
"""
from __future__ import annotations

import numpy as np

from .costs import CostSum
from ..errors import InputError, names_list
from .integrators import INTEGRATORS
from .residuals import diagonals
from ..validation import as_float

__all__ = ["ActionModel", "ActionData"]


class ActionData:
    """Buffers for N knots.

    xnext (N, nx); Fx (N, ndx, ndx); Fu (N, ndx, nu); cost (N,); Lx (N, ndx); Lu (N, nu);
    Lxx (N, ndx, ndx); Lxu (N, ndx, nu); Luu (N, nu, nu). For a terminal model the
    dynamics and control blocks are None.
    """

    def __init__(self, model: "ActionModel", N: int, rows=None):
        self.N = N
        self.kin = model.state.create_kinematics(model.request(), N)
        # which rows of per-knot references (N', ...) these N knots take, read by those
        # residuals from kin: None = all (the data covers its model's whole segment)
        self.kin.rows = None if rows is None else _rows(rows, N)
        self.costs = model.costs.create_data(N, terminal=model.terminal)
        if model.terminal:
            self.integ = None
            self.xnext = self.Fx = self.Fu = None
        else:
            self.integ = model.integrator.create_data(model.state, model.dynamics, N)
            self.xnext, self.Fx, self.Fu = self.integ.xnext, self.integ.Fx, self.integ.Fu
        # what residuals read besides kinematics (contact forces): the knot's dynamics data
        self.kin.dynamics = self.dyn
        c = self.costs
        self.cost, self.Lx, self.Lu, self.Lxx, self.Lxu, self.Luu = c.cost, c.Lx, c.Lu, c.Lxx, c.Lxu, c.Luu
        self.constraints = [cm.create_data(N) for cm in model.constraints]
        # a penalty added after the cost sum, set by the solver that owns this data:
        # penalty.calc(data, X, U) / penalty.calc_diff(data, X, U) (pinddp.solvers.penalty)
        self.penalty = None

    @property
    def dyn(self):
        """The dynamics data at the knots (accelerations, inverse-dynamics torques)."""
        return None if self.integ is None else self.integ.dyn


def _rows(rows, N: int) -> np.ndarray:
    r = np.asarray(rows)
    if r.shape != (N,) or r.dtype.kind not in "iu" or (N and r.min() < 0):
        raise InputError(f"rows must be {N} non-negative knot positions (one per knot of the data), got {rows!r}")
    return r


class ActionModel:
    """dynamics: ForwardDynamics | InverseDynamics | ContactDynamics | ImpulseDynamics (the
    last with integrator "impulse"); costs: CostSum; dt: [s];
    integrator: "euler" | "rk4" | "impulse" (a velocity jump: no dt, cost not scaled, dummy
    controls); terminal: no dynamics, cost not scaled by dt."""

    def __init__(self, dynamics, costs: CostSum, dt: float = 0.0, integrator: str = "euler",
                 constraints=(), terminal: bool = False):
        if not hasattr(dynamics, "evaluate") or not hasattr(dynamics, "state"):
            raise InputError("dynamics must be a ForwardDynamics or InverseDynamics (legged robots: ContactDynamics, "
                             f"ImpulseDynamics), got {type(dynamics).__name__}")
        if not isinstance(costs, CostSum):
            raise InputError(f"costs must be a CostSum, got {type(costs).__name__}")
        self.dynamics = dynamics
        self.state = dynamics.state
        self.nu = dynamics.nu
        if costs.nu != self.nu or costs.state is not self.state:
            raise InputError("the cost sum was built for another state or control dimension")
        if getattr(dynamics, "kind", "") == "inverse":
            for name, term in costs.terms.items():
                if term.residual.kind == "control_gravity":
                    raise InputError(f"cost {name!r}: control_gravity compares the controls with the torques "
                                     "g(q); with InverseDynamics the controls are accelerations: use a "
                                     "ControlResidual")
        self.costs = costs
        self.terminal = bool(terminal)
        if not isinstance(integrator, str) or integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {integrator!r}; valid: {names_list(INTEGRATORS)}")
        self.integrator = INTEGRATORS[integrator]()
        timed = self.integrator.timed and not terminal
        # an impulse knot (untimed) takes no dt: its cost is not scaled
        self.dt = as_float(dt, "dt", low=0.0, low_open=timed)
        self.cost_scale = self.dt if timed else 1.0
        # dummy controls (an impulse knot keeps the problem's nu): identity curvature, so the
        # backward pass gives k = 0, K = 0 there (docs/design.md section 1)
        self.dummy_controls = not terminal and not self.integrator.timed
        self.constraints = list(constraints)

    def request(self):
        req = self.costs.request()
        for c in self.constraints:
            req.merge(c.request())
        return req

    def create_data(self, N: int = 1, rows=None) -> ActionData:
        """Buffers for N knots. rows: (N,) the positions, in the model's segment, of the
        knots this data evaluates (a per-knot reference takes these rows; e.g. [t - a] for
        knot t of segment a..b alone); None: the N knots are the whole segment, in order."""
        return ActionData(self, int(N), rows)

    def _knots(self, data, X, U, derivatives, dynamics_ready=False, jacobians=True):
        """Dynamics (running) or kinematics (terminal) for every knot; frames gathered.
        jacobians=False: the integrator leaves Fx, Fu (see `calc_diff`)."""
        if self.terminal:
            data.kin.evaluate(X, derivatives)
            return
        kw = {} if jacobians else {"jacobians": False}
        if dynamics_ready:
            self.integrator.calc_diff(data.integ, self.state, self.dynamics, X, U, self.dt, evaluated=True, **kw)
            return
        on_knot = data.kin.gatherer(derivatives)
        if derivatives:
            self.integrator.calc_diff(data.integ, self.state, self.dynamics, X, U, self.dt, on_knot, **kw)
        else:
            self.integrator.calc(data.integ, self.state, self.dynamics, X, U, self.dt, on_knot)

    def calc(self, data: ActionData, X, U=None, skip=()) -> np.ndarray:
        """Next states and costs of N knots. X: (N, nx), U: (N, nu) or None (terminal);
        skip: names of cost terms left out (the problem evaluates them: pinddp.core.shared)."""
        self._knots(data, X, U, False)
        return self.calc_costs(data, X, U, skip)

    def step(self, data: ActionData, X, U, t: int) -> np.ndarray:
        """Dynamics of knot t alone: returns data.xnext[t] and gathers knot t's frames.
        The forward pass steps every knot in turn, then calls `calc_costs` once."""
        kin = data.kin
        gather = None if kin.empty else kin.gather
        return self.integrator.step(data.integ, self.state, self.dynamics, X, U, t, self.dt, gather)

    def stepper(self, data: ActionData, X, U):
        """step(t) -> data.xnext[t]: `step` for knot t of (X, U), set up once per rollout."""
        make = getattr(self.integrator, "stepper", None)
        if make is None:
            return lambda t: self.step(data, X, U, t)
        return make(data.integ, self.state, self.dynamics, X, U, self.dt, data.kin.gatherer())

    def lean_rollout(self, data: ActionData, W, U):
        """This model's own fast forward pass of data's knots, or None (then `stepper`).

        W (N+1, nx + nv + 1): the rows (x, w, 1) of the knots and of the state after the
        last one (w an nv scratch, 1 for affine terms), U (N, nu): the controls; both
        filled in place by the returned object's `run(xs, us, K, k, alpha, gaps,
        derivatives)` (pinddp.solvers.rollout). The integrator and the dynamics decide
        whether they have one; the rollout never inspects their types."""
        if self.terminal:
            return None
        return self.integrator.lean_rollout(data.integ, data.kin, self.state, self.dynamics, W, U, self.dt)

    def calc_costs(self, data: ActionData, X, U=None, skip=()) -> np.ndarray:
        """Costs of N knots whose dynamics/frames were computed by `step` or `_knots`."""
        self.costs.calc(data.costs, data.kin, X, U, self.cost_scale, skip)
        if data.penalty is not None:
            data.penalty.calc(data, X, U)
        return data.cost

    def calc_diff(self, data: ActionData, X, U=None, dynamics_ready: bool = False, skip=(),
                  jacobians: bool = True) -> None:
        """Values and first-order (Gauss-Newton) derivatives of N knots. dynamics_ready:
        the dynamics derivatives and frames at (X, U) are in data already (a forward pass
        with derivatives, pinddp.solvers.rollout, left them); skip: as in calc;
        jacobians=False: Fx, Fu are left to the problem, which forms them over adjacent
        segments at once (only for an integrator with `jacobians`: pinddp.core.problem)."""
        self._knots(data, X, U, True, dynamics_ready, jacobians)
        self.costs.calc_diff(data.costs, data.kin, X, U, self.cost_scale, skip)
        if self.dummy_controls:
            diagonals(data.Luu)[:] += 1.0
        if data.penalty is not None:
            data.penalty.calc_diff(data, X, U)
