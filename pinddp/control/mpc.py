"""Receding-horizon control (MPC) around the shooting solvers.

At every control step `MPC.solve(x)` sets `problem.x0` to the measured state x (the
solvers read `problem.x0` for the first gap, the rollouts and the forward passes),
re-solves warm-started from the previous solution shifted one knot ahead
(`SolverResult.shifted()`, its first knot replaced by x), and returns the feedback
`Policy` u = us[0] + K[0] (x (-) xs[0]) of the new solution. Only the first solve starts
cold (the default initial guess (docs/design.md section 1)) and gets its own, larger iteration budget.
With constraints (solver "al", the Augmented Lagrangian) only the trajectory is
warm-started: each solve starts its multipliers from zero (pinddp.solvers.al).

Targets move between solves by changing a residual's reference in place, nothing is
rebuilt: `mpc.set_reference("goal", "translation", p)` does
`costs["goal"].residual.translation = p` in every distinct cost sum of the problem (the
running and terminal cost sums are usually different objects).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..errors import InputError, names_list
from ..solvers import SOLVERS, SolverResult

__all__ = ["MPC", "Policy", "MPCStep"]


@dataclasses.dataclass
class Policy:
    """The affine feedback of one solve around knot `knot` of its trajectory.

    u(x) = us[knot] + K[knot] (x (-) xs[knot]); xs (T+1, nx), us (T, nu), K (T, nu, ndx).
    K is the gain of the solve's last backward pass, taken before its last step; after a
    full step the affine law it defines is the same around the new (xs, us).
    """

    xs: np.ndarray
    us: np.ndarray
    K: np.ndarray
    state: object

    def __call__(self, x, knot: int = 0) -> np.ndarray:
        dx = self.state.diff(self.xs[knot], x)
        return self.us[knot] + self.K[knot] @ dx

    @property
    def u0(self) -> np.ndarray:
        """The feed-forward control of the first knot."""
        return self.us[0]


@dataclasses.dataclass
class MPCStep:
    """One control step: the solver's result, the wall time of the whole step [s] and
    whether the step was warm-started."""

    result: SolverResult
    wall_time_s: float
    warm: bool


class MPC:
    """Receding-horizon wrapper. `MPC(problem, solver="fddp", max_iter=3, th_stop=...)`.

    solver: a name of pinddp.solvers.SOLVERS ("fddp", "ddp", or "al", the Augmented
    Lagrangian for a problem with constraints, e.g. `MPC(problem, "al", inner="fddp",
    tol_violation=1e-6)`); max_iter: iteration budget of each warm-started solve (for
    "al": inner iterations over all its rounds); first_max_iter: budget of the first
    (cold) solve; the other keywords go to the solver's constructor: `SolverOptions`
    fields (th_stop, reg_init, ...), `second_order=True` for DDP, and for "al" `inner`,
    `second_order` and the `ALOptions` fields.
    """

    def __init__(self, problem, solver: str = "fddp", max_iter: int = 3, first_max_iter: int = 100, **options):
        if solver not in SOLVERS:
            raise InputError(f"unknown solver {solver!r}; valid: {names_list(SOLVERS)}")
        for name, v in (("max_iter", max_iter), ("first_max_iter", first_max_iter)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise InputError(f"{name} must be an integer >= 1, got {v!r}")
        self.problem = problem
        self.solver = SOLVERS[solver](problem, max_iter=int(max_iter), **options)
        self.max_iter = int(max_iter)
        self.first_max_iter = int(first_max_iter)
        self.result: SolverResult | None = None
        self.steps: list[MPCStep] = []

    # -- references ----------------------------------------------------------------------
    def cost_sums(self) -> list:
        """The distinct CostSum objects of the problem (running knots and terminal)."""
        sums, seen = [], set()
        for m in [*self.problem.running_models, self.problem.terminal_model]:
            if id(m.costs) not in seen:
                seen.add(id(m.costs))
                sums.append(m.costs)
        return sums

    def set_reference(self, term: str, attribute: str, value) -> int:
        """Set `residual.<attribute> = value` of the cost term `term` wherever it exists
        (running and terminal cost sums); returns the number of terms changed."""
        terms = [c.terms[term] for c in self.cost_sums() if term in c]
        if not terms:
            known = sorted({n for c in self.cost_sums() for n in c.terms})
            raise InputError(f"no cost term {term!r} in the problem; terms: {names_list(known)}")
        for t in terms:
            old = getattr(t.residual, attribute, None)
            if not isinstance(old, np.ndarray):
                raise InputError(f"cost term {term!r} ({t.residual.kind}) has no reference attribute {attribute!r}")
            new = np.array(value, dtype=float)
            if new.shape != old.shape or not np.all(np.isfinite(new)):
                raise InputError(f"{term}.{attribute} must be a finite array of shape {old.shape}, got {value!r}")
            setattr(t.residual, attribute, new)
        return len(terms)

    # -- one control step ----------------------------------------------------------------
    def warm_start(self, x):
        """(xs, us) for a solve from x: the previous solution shifted by one knot with its
        first state replaced by x, or the default initial guess (docs/design.md section 1) before the first solve."""
        if self.result is None:
            return self.problem.initial_guess()
        xs, us = self.result.shifted()
        xs[0] = x
        return xs, us

    def solve(self, x, max_iter: int | None = None) -> Policy:
        """Re-solve from the measured state x (nx,) and return the new feedback policy.
        Ctrl-C during the solve: the step is recorded with the solver's best iterate
        (steps[-1].result.status == "interrupted", `policy()` its feedback), then the
        KeyboardInterrupt is raised again, so that the control loop stops with `steps`
        the executed part."""
        t0 = time.perf_counter()
        problem = self.problem
        problem.x0 = problem.state.check(x, "measured state x").copy()
        warm = self.result is not None
        xs, us = self.warm_start(problem.x0)
        budget = max_iter if max_iter is not None else (self.max_iter if warm else self.first_max_iter)
        self.result = self.solver.solve(xs, us, max_iter=budget)
        self.steps.append(MPCStep(self.result, time.perf_counter() - t0, warm))
        if self.result.status == "interrupted":
            raise KeyboardInterrupt
        return self.policy()

    def policy(self) -> Policy:
        r = self.result
        if r is None:
            raise InputError("MPC.policy(): no solve has run yet; call MPC.solve(x) first")
        return Policy(r.xs, r.us, r.K, self.problem.state)

    def stats(self) -> dict:
        """Iterations and wall times of the warm-started solves (the cold first solve apart)."""
        warm = [s for s in self.steps if s.warm]
        its = np.array([s.result.iterations for s in warm], dtype=float)
        wall = np.array([s.wall_time_s for s in warm])
        first = self.steps[0] if self.steps and not self.steps[0].warm else None
        out = {"solves": len(self.steps), "warm_solves": len(warm)}
        if warm:
            out.update(iterations_mean=float(its.mean()), iterations_max=int(its.max()),
                       solve_time_mean_s=float(wall.mean()), solve_time_max_s=float(wall.max()),
                       converged_fraction=float(np.mean([s.result.converged for s in warm])))
        if first is not None:
            out.update(first_iterations=first.result.iterations, first_solve_time_s=first.wall_time_s,
                       first_converged=first.result.converged)
        return out
