"""The result every solver returns, and the one list of statuses."""
from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["SolverResult", "STATUSES"]

# every solver's statuses: the shooting solvers' and the Augmented Lagrangian's (pinddp.solvers.al);
# "interrupted": Ctrl-C (KeyboardInterrupt) stopped the solve, the result is its best iterate so far
STATUSES = ("converged", "max_iter", "regularization_ceiling", "line_search_failed", "non_finite",
            "infeasible", "max_rounds", "interrupted")


@dataclasses.dataclass
class SolverResult:
    """xs (T+1, nx), us (T, nu), K (T, nu, ndx), k (T, nu): the solution and its
    feedback policy u = us + k-step + K (x (-) xs); cost: the total cost of (xs, us)
    (docs/design.md section 1, without any penalty); status: one of STATUSES; history:
    one dict per iteration; solve_time_s: [s].

    Constraint fields, the same for every solver (0 / empty without constraints):
    max_violation (units of each constraint: rad, m, N m); multipliers {name: (T+1, nc),
    zero at knots where the constraint is absent}; al_rounds: Augmented Lagrangian rounds;
    kkt {"rounds": [...], "final": {...}}: the KKT measures of each round."""

    xs: np.ndarray
    us: np.ndarray
    K: np.ndarray
    k: np.ndarray
    cost: float
    iterations: int
    converged: bool
    status: str
    max_gap: float
    stop: float
    solver: str
    history: list
    solve_time_s: float
    reg: float = 0.0
    message: str = ""
    # process CPU time [s] spent in calc_diff, backward passes, forward passes (line
    # search) and the rest of the solve, with the counts n_backward, n_forward (CPU time:
    # on a loaded machine wall-clock sums also count the waits for a core)
    timings: dict = dataclasses.field(default_factory=dict)
    max_violation: float = 0.0
    multipliers: dict = dataclasses.field(default_factory=dict)
    al_rounds: int = 0
    kkt: dict = dataclasses.field(default_factory=dict)

    def shifted(self):
        """(xs, us) moved one knot ahead, the last knot repeated: a warm start for MPC."""
        xs = np.concatenate([self.xs[1:], self.xs[-1:]])
        us = np.concatenate([self.us[1:], self.us[-1:]])
        return xs, us

    def summary(self) -> dict:
        return {
            "solver": self.solver, "converged": self.converged, "status": self.status,
            "iterations": self.iterations, "cost": self.cost, "stop": self.stop,
            "max_gap": self.max_gap, "solve_time_s": self.solve_time_s,
            "max_violation": self.max_violation, "al_rounds": self.al_rounds,
        }
