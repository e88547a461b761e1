"""The Augmented Lagrangian: a solver of constrained problems around the unchanged FDDP / DDP
(docs/design.md section 0).

The constraints of the problem's action models (`ActionModel.constraints`) become a
penalty on the cost (pinddp.solvers.penalty), installed in the inner solver's own data, so
the inner solver sees only a cost; the models are not changed. After each inner solve
(one AL round) the multipliers are updated, `lambda <- max(0, lambda - mu g)`,
`gamma <- gamma - eta h` (the gradient of the penalty is exactly `-lambda_new^T G`, so at
an inner optimum the Lagrangian `f - lambda^T g - gamma^T h` is stationary with the
updated multipliers), and a constraint's penalty is raised (x `mu_factor`, up to
`mu_max`) only when its violation did not fall below `violation_ratio` times the previous
round's. Each inner solve is warm-started from the last; early rounds use a loose inner
tolerance (`th_stop_init`), tightened by `th_stop_factor` per round to the final
`options.th_stop`. Multipliers and penalties start from zero and mu_init in every solve
(in MPC too: the previous solve's multipliers without its grown penalties, shifted, were
measured to pull the first round far outside the constraints), unless the caller gives
multipliers, a converged solve's (`solve(xs, us, multipliers=result.multipliers)`, what
`pinddp solve --init` does with a saved result): the rounds then start from them, at the
final inner tolerance.

    al = AugmentedLagrangian(problem, inner="fddp", max_iter=300)   # SOLVERS["al"]
    res = al.solve()          # SolverResult: xs, us, cost (without penalties), max_violation,
                              # multipliers {name: (T+1, nc)}, al_rounds, kkt, status

Statuses (of STATUSES): "converged" (largest violation <= tol_violation and the last
inner solve converged at the final tolerance), "max_iter" (the inner-iteration budget,
shared by all rounds, ran out), "infeasible" (the largest violation stalled for
`stall_rounds` rounds while the penalties grew), "max_rounds", or the inner solver's
failure status ("non_finite"), or "interrupted" (Ctrl-C: the round under way counts as
one). A non-converged solve returns the best trajectory found (smallest violation, then
smallest cost).
"""
from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import Callable

import numpy as np

from ..core.constraints import violation
from ..errors import InputError, SolverError
from ..validation import as_int
from .base import SolverOptions, exclusive
from .threads import one_blas_thread
from .ddp import DDP
from .fddp import FDDP
from .penalty import PenaltyState
from .result import SolverResult
from .thresholds import AL_MIN_ROUND_ITERATIONS, AL_STALL_FRACTION

__all__ = ["AugmentedLagrangian", "ALOptions", "INNER_SOLVERS"]

log = logging.getLogger("pinddp.solvers.al")

INNER_SOLVERS = {"ddp": DDP, "fddp": FDDP}


@dataclasses.dataclass
class ALOptions:
    """tol_violation: largest accepted violation (units of each constraint: rad, m, N m);
    mu_init / mu_factor / mu_max: penalty schedule (the same for equalities' eta);
    violation_ratio: a round must shrink a constraint's violation below this fraction of
    the previous one, or its penalty is raised; th_stop_init / th_stop_factor: inner
    tolerance of the first round and its decrease per round (down to options.th_stop);
    max_rounds: cap on AL rounds; round_fraction: the share of the iteration budget one
    round may use (so that multipliers keep being updated); stall_rounds: consecutive
    rounds in which the largest violation does not fall by 1 % (while the penalties of the
    violated constraints grow) after which the problem is declared infeasible."""

    tol_violation: float = 1e-6
    mu_init: float = 10.0
    mu_factor: float = 10.0
    mu_max: float = 1e8
    violation_ratio: float = 0.25
    th_stop_init: float = 1e-5
    th_stop_factor: float = 0.1
    max_rounds: int = 50
    round_fraction: float = 0.5
    stall_rounds: int = 3

    def validate(self):
        for n in ("tol_violation", "mu_init", "mu_max", "th_stop_init"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"{n} must be a finite number > 0, got {v!r}")
        if self.mu_factor <= 1 or not (0 < self.violation_ratio < 1) or not (0 < self.th_stop_factor <= 1):
            raise InputError("need mu_factor > 1, 0 < violation_ratio < 1, 0 < th_stop_factor <= 1; got "
                             f"mu_factor = {self.mu_factor!r}, violation_ratio = {self.violation_ratio!r}, "
                             f"th_stop_factor = {self.th_stop_factor!r}")
        if self.mu_max < self.mu_init:
            raise InputError(f"mu_max must be >= mu_init, got mu_max = {self.mu_max!r} < mu_init = {self.mu_init!r}")
        if not (0 < self.round_fraction <= 1):
            raise InputError(f"round_fraction must be in (0, 1], got {self.round_fraction!r}")
        if int(self.max_rounds) < 1 or int(self.stall_rounds) < 1:
            raise InputError(f"max_rounds and stall_rounds must be >= 1, got max_rounds = {self.max_rounds!r}, "
                             f"stall_rounds = {self.stall_rounds!r}")
        return self


@dataclasses.dataclass
class ALState:
    """What one AL solve carries between rounds. xs, us: the last round's solution;
    th: the inner tolerance of the next round; used: inner iterations so far; res: the
    last inner result; best: (key, xs, us, inner result, multipliers, measures) of the
    best round; start: the measures at the warm start; cost, viol: of the inner iterate,
    for the history records; prev_viol, stall, prev_max: the penalty schedule's memory."""

    budget: int
    xs: np.ndarray
    us: np.ndarray
    th: float
    round_cap: int
    start: dict = dataclasses.field(default_factory=dict)
    round: int = 0
    used: int = 0
    status: str = "max_iter"
    message: str = ""
    history: list = dataclasses.field(default_factory=list)
    rounds: list = dataclasses.field(default_factory=list)
    res: SolverResult | None = None
    best: tuple | None = None
    cost: float = 0.0
    viol: float = 0.0
    prev_viol: dict = dataclasses.field(default_factory=dict)
    stall: int = 0
    prev_max: float = np.inf
    t_start: float = dataclasses.field(default_factory=time.perf_counter)


class AugmentedLagrangian:
    """AL solver. options: SolverOptions of the inner solver (max_iter = the budget of
    inner iterations over all rounds, th_stop = the final stationarity tolerance);
    callbacks: cb(inner_solver, record) after every inner iteration; inner: "fddp" |
    "ddp"; second_order: for the ddp inner solver; al: ALOptions (or its fields as
    keyword arguments, mixed with the SolverOptions fields)."""

    def __init__(self, problem, options: SolverOptions | None = None, callbacks: list[Callable] = (),
                 inner: str = "fddp", second_order: bool = False, al: ALOptions | None = None, **kw):
        if inner not in INNER_SOLVERS:
            raise SolverError(f"unknown inner solver {inner!r}; valid: {', '.join(INNER_SOLVERS)}")
        if second_order and inner != "ddp":
            raise SolverError(f"second_order applies to the ddp inner solver only, got inner = {inner!r}")
        al_fields = {f.name for f in dataclasses.fields(ALOptions)}
        solver_fields = {f.name for f in dataclasses.fields(SolverOptions)}
        for k in kw:
            if k not in al_fields and k not in solver_fields:
                raise InputError(f"unknown option {k!r}; AL options: {', '.join(sorted(al_fields))}; "
                                 f"solver options: {', '.join(sorted(solver_fields))}")
        self.problem = problem
        self.inner_name = inner
        self.options = dataclasses.replace(options or SolverOptions(),
                                           **{k: v for k, v in kw.items() if k in solver_fields}).validate()
        self.al = dataclasses.replace(al or ALOptions(), **{k: v for k, v in kw.items() if k in al_fields}).validate()
        self.callbacks = list(callbacks)
        self.name = f"al-{inner}"
        for c in problem.terminal_model.constraints:
            if c.uses_u:
                raise InputError(f"constraint {c.name!r} depends on the control: not allowed on the terminal model")
        self.penalty = PenaltyState(problem)
        self.inner = INNER_SOLVERS[inner](problem, self.options, [self.tag],
                                          **({"second_order": True} if second_order else {}))
        self.edata = problem.create_data()  # the KKT measures, with the penalty
        self.clean = problem.create_data()  # the returned cost, without it
        for data in [*self.inner.evaluation_data(), self.edata]:
            self.penalty.install(data)
        self.run: ALState | None = None  # the current solve, for `tag`
        self.solving = threading.Lock()  # held by `solve` (pinddp.solvers.base.exclusive)

    def multipliers(self) -> dict:
        """name -> (T+1, nc): the current multipliers (PenaltyState.multipliers)."""
        return self.penalty.multipliers()

    # -- the loop --------------------------------------------------------------------------
    def solve(self, xs=None, us=None, max_iter: int | None = None, multipliers: dict | None = None) -> SolverResult:
        """Solve from the warm start (xs, us) (default: docs/design.md section 1's guess);
        max_iter: the budget of inner iterations over all rounds; multipliers: {name: (T+1,
        nc)} to start from (a converged result's `multipliers`), else zeros."""
        budget = as_int(self.options.max_iter if max_iter is None else max_iter, "max_iter", low=0)
        with exclusive(self.solving), one_blas_thread():
            return self.run_rounds(xs, us, budget, multipliers)

    def run_rounds(self, xs, us, budget: int, multipliers: dict | None = None) -> SolverResult:
        """The AL rounds of one solve (solve holds the lock)."""
        run = self.start(*self.problem.warm_start(xs, us), int(budget), multipliers)
        for rnd in range(1, self.al.max_rounds + 1):
            try:
                if not self.round(run, rnd):
                    break
            except KeyboardInterrupt:  # outside an inner iteration (those return interrupted)
                run.status, run.message = "interrupted", f"interrupted (Ctrl-C) in AL round {rnd}"
                break
        else:
            run.status, run.message = "max_rounds", f"reached max_rounds = {self.al.max_rounds} AL rounds"
        return self.finish(run)

    def start(self, xs, us, budget: int, multipliers: dict | None = None) -> ALState:
        """Multipliers zero (or `multipliers`), penalties at mu_init, the measures at the
        warm start."""
        o, al = self.options, self.al
        self.penalty.reset(al.mu_init)
        warm = bool(multipliers) and bool(self.penalty.models)
        if multipliers:
            self.penalty.set_multipliers(multipliers)
        # the loose early rounds are for multipliers still far from the solution's
        th = o.th_stop if warm or not self.penalty.models else max(o.th_stop, al.th_stop_init)
        cap = max(AL_MIN_ROUND_ITERATIONS, int(np.ceil(al.round_fraction * budget)))
        run = ALState(budget=budget, xs=xs, us=us, th=th, round_cap=cap)
        run.start, _ = self.evaluate(xs, us, update=False)
        run.cost, run.viol = run.start["cost"], run.start["max_violation"]
        self.run = run
        self.inner.callbacks = [self.tag, *self.callbacks]
        return run

    def round(self, run: ALState, rnd: int) -> bool:
        """AL round rnd: an inner solve, the multiplier update, the stopping tests, the
        penalty schedule; False when the solve ends (status set)."""
        o, al = self.options, self.al
        run.round = rnd
        remaining = run.budget - run.used
        if remaining <= 0:
            run.status = "max_iter"
            run.message = f"the budget of {run.budget} inner iterations ran out after {rnd - 1} AL rounds"
            return False
        res = self.inner_solve(run, min(remaining, run.round_cap))
        if not (np.isfinite(res.xs).all() and np.isfinite(res.us).all()):
            run.status, run.message = "non_finite", f"inner solve of round {rnd} produced non-finite values"
            return False
        run.xs, run.us = res.xs, res.us
        ev, viol_c = self.update_multipliers(run, res)
        if res.status == "interrupted":  # Ctrl-C: the best round so far (this one counted) is the result
            run.status, run.message = "interrupted", f"{res.message}, AL round {rnd}"
            return False
        if not np.isfinite(ev["max_violation"]):  # NaN constraint values count as infinite violations
            bad = next(c.name for m in self.penalty.models for i, c in enumerate(m.constraints)
                       if not np.isfinite(viol_c[(id(m), i)]))
            run.status, run.message = "non_finite", f"constraint {bad!r} has non-finite values (NaN or inf)"
            return False
        feasible = ev["max_violation"] <= al.tol_violation
        if feasible and res.converged and run.th <= o.th_stop:
            run.status = "converged"
            run.message = (f"converged: violation {ev['max_violation']:.2e} <= {al.tol_violation:.1e}, "
                           f"inner stop {res.stop:.2e} < {o.th_stop:.1e}")
            return False
        if res.status == "non_finite":
            run.status, run.message = "non_finite", res.message
            return False
        self.raise_penalties(run, viol_c)
        if self.stalled(run, ev, feasible):
            return False
        run.th = o.th_stop if feasible else max(o.th_stop, run.th * al.th_stop_factor)
        return True

    def inner_solve(self, run: ALState, n_iter: int) -> SolverResult:
        """The inner solve of one round from the last solution (at most n_iter iterations)."""
        self.inner.options = dataclasses.replace(self.options, th_stop=run.th, max_iter=n_iter)
        res = self.inner.solve(run.xs, run.us, max_iter=n_iter)
        run.res = res
        run.used += res.iterations
        run.history.extend(res.history)
        return res

    def update_multipliers(self, run: ALState, res: SolverResult):
        """The multiplier update at the round's solution, its KKT measures (appended to
        run.rounds, returned with the violation per constraint) and the best round so far."""
        ev, viol_c = self.evaluate(run.xs, run.us, update=True)
        ev.update(round=run.round, inner_iterations=res.iterations, inner_status=res.status,
                  inner_stop=res.stop, th_stop=run.th, mu_max=self.penalty.largest_mu())
        run.rounds.append(ev)
        run.cost, run.viol = ev["cost"], ev["max_violation"]
        log.info("AL round %d: %d inner iterations (%s), cost %.8e, violation %.3e, stationarity %.2e",
                 run.round, res.iterations, res.status, ev["cost"], ev["max_violation"], ev["stationarity"])
        v, tol = ev["max_violation"], self.al.tol_violation
        key = (v > tol, v if v > tol else 0.0, ev["cost"])
        if run.best is None or key < run.best[0]:
            run.best = (key, run.xs.copy(), run.us.copy(), res, self.penalty.multipliers(), dict(ev))
        return ev, viol_c

    def raise_penalties(self, run: ALState, viol_c: dict) -> None:
        """x mu_factor (up to mu_max) where a violation did not fall below violation_ratio
        times the previous round's."""
        al = self.al
        for m in self.penalty.models:
            mu = self.penalty.mu[id(m)]
            for i in range(len(m.constraints)):
                key = (id(m), i)
                v, pv = viol_c[key], run.prev_viol.get(key, np.inf)
                if v > al.tol_violation and v > al.violation_ratio * pv:
                    mu[i] = min(mu[i] * al.mu_factor, al.mu_max)
                run.prev_viol[key] = v

    def stalled(self, run: ALState, ev: dict, feasible: bool) -> bool:
        """Infeasibility (status set): the largest violation stalls although the penalties keep growing."""
        v = ev["max_violation"]
        stalled = not feasible and v > AL_STALL_FRACTION * run.prev_max
        run.stall = run.stall + 1 if stalled else 0
        run.prev_max = v
        if run.stall < self.al.stall_rounds:
            return False
        run.status = "infeasible"
        run.message = (f"infeasible: the largest violation stayed at {v:.2e} for {run.stall} AL rounds "
                       f"while the penalties grew x{self.al.mu_factor:g} per round (largest mu {ev['mu_max']:.1e})")
        return True

    def tag(self, solver, record: dict) -> None:
        """Inner-iteration callback: the record's cost without penalties (augmented_cost
        with), its AL round, the largest violation, iter over all rounds (round_iter: within)."""
        run = self.run
        if record.get("step", 0.0) > 0:
            run.cost, run.viol = self.penalty.current(solver.data)
        record["augmented_cost"] = record["cost"]
        record["cost"] = run.cost
        # iter counts over all rounds (as the CLI's lines), round_iter within the round
        record["round_iter"] = record["iter"]
        record["iter"] = run.used + record["iter"]
        record["al_round"] = run.round
        record["max_violation"] = run.viol

    # -- measures and the result -----------------------------------------------------------
    def evaluate(self, xs, us, update: bool):
        """Constraints, cost and KKT measures at (xs, us); with update, the multiplier
        update in place. Returns (measures, {(id(model), i): violation of constraint i})."""
        data = self.edata
        total = self.problem.calc_diff(data, xs, us)
        penalty, compl, dual_min = 0.0, 0.0, np.inf
        viol_c, news = {}, []
        for m, ad in self.penalty.items(data):
            p = ad.penalty
            penalty += float(p.value.sum())
            for i, (c, cd, lam) in enumerate(zip(m.constraints, ad.constraints, p.lam)):
                mu = p.mu[i]
                v = float(violation(c, cd.g).max()) if cd.g.size else 0.0
                viol_c[(id(m), i)] = max(viol_c.get((id(m), i), 0.0), v)
                new = lam - mu * cd.g if c.equality else np.maximum(lam - mu * cd.g, 0.0)
                if not c.equality and new.size:
                    compl = max(compl, float(np.abs(new * cd.g).max()))
                    dual_min = min(dual_min, float(new.min()))
                news.append((lam, new))
        stationarity = _stationarity(self.problem, data)
        if update:
            for lam, new in news:
                lam[:] = new
        return {
            "cost": total - penalty, "augmented_cost": total, "max_violation": max(viol_c.values(), default=0.0),
            "stationarity": stationarity, "complementarity": compl,
            "dual_feasible": bool(dual_min >= 0.0), "max_gap": float(np.abs(data.fs).max()),
        }, viol_c

    def finish(self, run: ALState) -> SolverResult:
        """The result: the converged round's solution, else the best round's (else the start)."""
        problem, o = self.problem, self.options
        elapsed = time.perf_counter() - run.t_start
        xs, us = run.xs, run.us
        if run.best is None:  # no finite round (budget 0, or the first inner solve blew up)
            final, mult, stop, reg = dict(run.start, round=0), self.penalty.multipliers(), np.inf, o.reg_init
            K, k = np.zeros((problem.T, problem.nu, problem.state.ndx)), np.zeros((problem.T, problem.nu))
        elif run.status == "converged":
            res = run.res
            final, K, k, mult, stop, reg = run.rounds[-1], res.K, res.k, self.penalty.multipliers(), res.stop, res.reg
        else:  # the best trajectory found
            _, xs, us, bres, mult, final = run.best
            K, k, stop, reg = bres.K, bres.k, bres.stop, bres.reg
        cost = problem.calc(self.clean, xs, us)
        max_gap = float(np.abs(self.clean.fs).max()) if self.inner.gaps else 0.0
        final = dict(final, cost=float(cost))
        return SolverResult(
            xs=xs, us=us, K=K, k=k, cost=float(cost), iterations=int(run.used), converged=run.status == "converged",
            status=run.status, max_gap=max_gap, stop=float(stop), solver=self.name, history=run.history,
            solve_time_s=elapsed, reg=float(reg), message=run.message, max_violation=float(final["max_violation"]),
            multipliers=mult, al_rounds=len(run.rounds), kkt={"rounds": run.rounds, "final": final},
        )


def _stationarity(problem, data) -> float:
    """max |d L / d u_t| of the Lagrangian with the updated multipliers along rollouts
    (adjoint recursion on the derivatives in data; the gaps are reported apart)."""
    P = data.Lx[-1].copy()
    worst = 0.0
    for t in range(problem.T - 1, -1, -1):
        Qu = data.Lu[t] + data.Fu[t].T @ P
        worst = max(worst, float(np.abs(Qu).max()) if Qu.size else 0.0)
        P = data.Lx[t] + data.Fx[t].T @ P
    return worst
