"""Augmented Lagrangian outer loop around the unchanged FDDP / DDP (docs/design.md section 0).

The constraint models on the problem's action models (`ActionModel.constraints`) are
turned into one penalty per action model, installed in `ActionModel.penalties`, so the
inner solver sees only a cost:

    inequalities g >= 0:  mu/2  || min(0, g - lambda/mu) ||^2
    equalities   h  = 0:  eta/2 || h - gamma/eta ||^2

with Gauss-Newton Hessians (mu G^T G on the active rows). After each inner solve the
multipliers are updated, `lambda <- max(0, lambda - mu g)`, `gamma <- gamma - eta h`
(the gradient of the penalty is exactly `-lambda_new^T G`, so at an inner optimum the
Lagrangian `f - lambda^T g - gamma^T h` is stationary with the updated multipliers), and a
constraint's penalty is raised (x `mu_factor`, up to `mu_max`) only when its violation
did not fall below `violation_ratio` times the previous round's. Each inner solve is
warm-started from the last; early rounds use a loose inner tolerance (`th_stop_init`),
tightened by `th_stop_factor` per round to the final `options.th_stop`.

    al = AugmentedLagrangian(problem, "fddp", max_iter=300)
    res = al.solve()          # ALResult: xs, us, cost (without penalties), max_violation,
                              # multipliers {name: (T+1, nc)}, al_rounds, kkt, status

Statuses: "converged" (largest violation <= tol_violation and the last inner solve
converged at the final tolerance), "max_iter" (the inner-iteration budget, shared by all
rounds, ran out), "infeasible" (the largest violation stalled for `stall_rounds` rounds
while the penalties grew),
"max_rounds", or the inner solver's failure status ("non_finite"). A non-converged solve
returns the best trajectory found (smallest violation, then smallest cost).
"""
from __future__ import annotations

import dataclasses
import logging
import time
from typing import Callable

import numpy as np

from ..core.constraints import violation
from ..errors import InputError, SolverError
from ..core.request import KinematicsRequest
from . import SOLVERS, SolverOptions, SolverResult
from ..validation import as_int

__all__ = ["AugmentedLagrangian", "ALResult", "ALPenalty", "ALOptions"]

log = logging.getLogger("pinddp.solvers.al")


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
            raise InputError("need mu_factor > 1, 0 < violation_ratio < 1, 0 < th_stop_factor <= 1")
        if self.mu_max < self.mu_init:
            raise InputError("mu_max must be >= mu_init")
        if not (0 < self.round_fraction <= 1):
            raise InputError(f"round_fraction must be in (0, 1], got {self.round_fraction!r}")
        if int(self.max_rounds) < 1 or int(self.stall_rounds) < 1:
            raise InputError("max_rounds and stall_rounds must be >= 1")
        return self


@dataclasses.dataclass
class ALResult(SolverResult):
    """SolverResult fields (iterations: inner iterations summed over rounds; cost: the
    Section-1 cost without penalties; history entries carry al_round, max_violation and
    augmented_cost) plus max_violation, multipliers {name: (T+1, nc), zero at knots
    where the constraint is absent}, al_rounds and kkt {"rounds": [...], "final": {...}}."""

    max_violation: float = 0.0
    multipliers: dict = dataclasses.field(default_factory=dict)
    al_rounds: int = 0
    kkt: dict = dataclasses.field(default_factory=dict)

    def summary(self) -> dict:
        s = super().summary()
        s.update(max_violation=self.max_violation, al_rounds=self.al_rounds)
        return s


class _PenaltyData:
    def __init__(self, pen: "ALPenalty", N: int):
        self.lam = [np.zeros((N, c.nc)) for c in pen.constraints]  # rebound to the AL's views
        self.value = np.zeros(N)
        self.viol = 0.0


class ALPenalty:
    """The AL penalty of one action model's constraints (installed in model.penalties).
    mu[i]: penalty of constraint i; the multipliers live in the data (`lam`)."""

    def __init__(self, model, mu_init: float):
        self.model = model
        self.constraints = list(model.constraints)
        self.mu = np.full(len(self.constraints), float(mu_init))

    def request(self):
        return KinematicsRequest()  # the constraints' own requests are merged by the model

    def create_data(self, N: int) -> _PenaltyData:
        return _PenaltyData(self, N)

    def _residual(self, c, cd, lam, mu):
        shifted = cd.g - lam / mu
        return shifted if c.equality else np.minimum(shifted, 0.0)

    def calc(self, pd, ad, X, U=None):
        self._evaluate(pd, ad, X, U, False)

    def calc_diff(self, pd, ad, X, U=None):
        self._evaluate(pd, ad, X, U, True)

    def _evaluate(self, pd, ad, X, U, derivatives: bool):
        """Add the penalty (and with derivatives its gradient and Gauss-Newton Hessian)."""
        pd.value[:] = 0.0
        viol = 0.0
        nu_ok = ad.Lu is not None
        for c, cd, lam, mu in zip(self.constraints, ad.constraints, pd.lam, self.mu):
            (c.calc_diff if derivatives else c.calc)(cd, ad, X, U)
            r = self._residual(c, cd, lam, mu)
            pd.value += 0.5 * mu * np.einsum("nc,nc->n", r, r)
            if cd.g.size:
                viol = max(viol, float(violation(c, cd.g).max()))
            if not derivatives:
                continue
            w = mu if c.equality else mu * (r < 0.0)  # Gauss-Newton on the active rows
            w = np.broadcast_to(w, r.shape)[..., None]
            Gx, Gu = cd.Gx, cd.Gu
            # contiguous transposes: numpy's batched matmul is ~4x slower on transposed views
            GxT = None if Gx is None else np.ascontiguousarray(Gx.transpose(0, 2, 1))
            if Gx is not None:
                ad.Lx += mu * np.einsum("nci,nc->ni", Gx, r)
                WGx = w * Gx
                ad.Lxx += np.matmul(GxT, WGx)
            if Gu is not None and nu_ok:
                ad.Lu += mu * np.einsum("nci,nc->ni", Gu, r)
                WGu = w * Gu
                ad.Luu += np.matmul(np.ascontiguousarray(Gu.transpose(0, 2, 1)), WGu)
                if Gx is not None:
                    ad.Lxu += np.matmul(GxT, WGu)
        pd.viol = viol
        ad.cost += pd.value


class AugmentedLagrangian:
    """AL outer loop. inner: "fddp" | "ddp"; options: SolverOptions of the inner solver
    (max_iter = the budget of inner iterations over all rounds, th_stop = the final
    stationarity tolerance); al: ALOptions (or its fields as keyword arguments);
    callbacks: cb(inner_solver, record) after every inner iteration; second_order: ddp."""

    def __init__(self, problem, inner: str = "fddp", options: SolverOptions | None = None,
                 callbacks: list[Callable] = (), second_order: bool = False, al: ALOptions | None = None, **kw):
        if inner not in SOLVERS:
            raise SolverError(f"unknown inner solver {inner!r}; valid: {', '.join(SOLVERS)}")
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
        self.second_order = bool(second_order)
        if second_order and inner != "ddp":
            raise SolverError("second_order applies to the ddp inner solver only")
        self.name = f"al-{SOLVERS[inner].name if inner == 'fddp' else inner}"
        self.models = [m for m, _, _ in problem.segments]
        seen = set()
        self.models = [m for m in [*self.models, problem.terminal_model] if not (id(m) in seen or seen.add(id(m)))]
        for m in self.models:
            for c in m.constraints:
                if c.uses_u and m.terminal:
                    raise InputError(f"constraint {c.name!r} depends on the control: not allowed on the terminal model")

    # -- penalties -----------------------------------------------------------------------
    def _install(self):
        self.penalties = {}
        for m in self.models:
            if m.constraints:
                p = ALPenalty(m, self.al.mu_init)
                m.penalties.append(p)
                self.penalties[id(m)] = p
        T = self.problem.T
        # canonical multiplier storage: running (T, nc) per (model, constraint), terminal (1, nc)
        self.lam = {id(m): [np.zeros((1 if m.terminal else T, c.nc)) for c in m.constraints]
                    for m in self.models if m.constraints}

    def _remove(self):
        for m in self.models:
            p = self.penalties.get(id(m))
            if p is not None and p in m.penalties:
                m.penalties.remove(p)

    def _bind(self, data):
        """Point the penalty data of a ProblemData at the canonical multipliers (views)."""
        for m, a, b, d in data.segments:
            p = self.penalties.get(id(m))
            if p is not None:
                pd = d.penalties[m.penalties.index(p)]
                pd.lam = [L[a:b] for L in self.lam[id(m)]]
        m = self.problem.terminal_model
        p = self.penalties.get(id(m))
        if p is not None:
            data.terminal.penalties[m.penalties.index(p)].lam = list(self.lam[id(m)])

    def _penalty_items(self, data):
        """(penalty, penalty data, action data, first knot) for every segment + terminal."""
        out = []
        for m, a, b, d in data.segments:
            p = self.penalties.get(id(m))
            if p is not None:
                out.append((p, d.penalties[m.penalties.index(p)], d, a))
        m = self.problem.terminal_model
        p = self.penalties.get(id(m))
        if p is not None:
            out.append((p, data.terminal.penalties[m.penalties.index(p)], data.terminal, self.problem.T))
        return out

    # -- evaluation ----------------------------------------------------------------------
    def _evaluate(self, xs, us, update: bool):
        """Constraints, cost and KKT measures at (xs, us); with update, the multiplier
        update in place. Returns a dict (and per-constraint violations)."""
        data = self.edata
        total = self.problem.calc_diff(data, xs, us)
        penalty = 0.0
        viol_c = {}
        compl = 0.0
        dual_min = np.inf
        news = []
        for p, pd, ad, a in self._penalty_items(data):
            penalty += float(pd.value.sum())
            for i, (c, cd, lam) in enumerate(zip(p.constraints, ad.constraints, pd.lam)):
                mu = p.mu[i]
                key = (id(p), i)
                v = float(violation(c, cd.g).max()) if cd.g.size else 0.0
                viol_c[key] = max(viol_c.get(key, 0.0), v)
                new = lam - mu * cd.g if c.equality else np.maximum(lam - mu * cd.g, 0.0)
                if not c.equality and new.size:
                    compl = max(compl, float(np.abs(new * cd.g).max()))
                    dual_min = min(dual_min, float(new.min()))
                news.append((lam, new))
        f = total - penalty
        stationarity = self._stationarity(data)
        if update:
            for lam, new in news:
                lam[:] = new
        return {
            "cost": f, "augmented_cost": total, "max_violation": max(viol_c.values(), default=0.0),
            "stationarity": stationarity, "complementarity": compl,
            "dual_feasible": bool(dual_min >= 0.0), "max_gap": float(np.abs(data.fs).max()),
        }, viol_c

    def _stationarity(self, data) -> float:
        """max |d L / d u_t| of the Lagrangian with the updated multipliers along rollouts
        (adjoint recursion on the derivatives at (xs, us); the gaps are reported apart)."""
        P = data.Lx[-1].copy()
        worst = 0.0
        for t in range(self.problem.T - 1, -1, -1):
            Qu = data.Lu[t] + data.Fu[t].T @ P
            worst = max(worst, float(np.abs(Qu).max()) if Qu.size else 0.0)
            P = data.Lx[t] + data.Fx[t].T @ P
        return worst

    def _current(self, data):
        """(cost without penalties, max violation) of the inner data after an accepted step."""
        pen, viol = 0.0, 0.0
        for p, pd, ad, a in self._penalty_items(data):
            pen += float(pd.value.sum())
            viol = max(viol, pd.viol)
        return float(data.cost.sum()) - pen, viol

    def multipliers(self) -> dict:
        """name -> (T+1, nc) multipliers, zero at knots where the constraint is absent
        (a terminal constraint whose name or size clashes gets the key name@terminal)."""
        T = self.problem.T
        out = {}
        for m, a, b in self.problem.segments:
            for c, L in zip(m.constraints, self.lam.get(id(m), [])):
                arr = out.setdefault(c.name, np.zeros((T + 1, c.nc)))
                if arr.shape[1] == c.nc:
                    arr[a:b] = L[a:b]
        m = self.problem.terminal_model
        for c, L in zip(m.constraints, self.lam.get(id(m), [])):
            key = c.name
            if key in out and out[key].shape[1] != c.nc:
                key = f"{c.name}@terminal"
            arr = out.setdefault(key, np.zeros((T + 1, c.nc)))
            arr[T] = L[0]
        return out

    # -- the loop --------------------------------------------------------------------------
    def solve(self, xs=None, us=None, max_iter: int | None = None) -> ALResult:
        problem, o, al = self.problem, self.options, self.al
        budget = as_int(o.max_iter if max_iter is None else max_iter, "max_iter", low=0)
        xs, us = problem.warm_start(xs, us)
        t0 = time.perf_counter()
        self._install()
        try:
            return self._loop(xs, us, int(budget), t0)
        finally:
            self._remove()

    def _loop(self, xs, us, budget, t0):
        problem, o, al = self.problem, self.options, self.al
        has_constraints = bool(self.penalties)
        state = {"round": 0, "cost": 0.0, "viol": 0.0}

        def tag(solver, record):
            if record.get("step", 0.0) > 0:
                state["cost"], state["viol"] = self._current(solver.data)
            record["augmented_cost"] = record["cost"]
            record["cost"] = state["cost"]
            record["al_round"] = state["round"]
            record["max_violation"] = state["viol"]

        inner = SOLVERS[self.inner_name](problem, dataclasses.replace(o, max_iter=max(budget, 1)),
                                         [tag, *self.callbacks],
                                         **({"second_order": True} if self.second_order else {}))
        self.inner = inner
        self.edata = problem.create_data()
        self._bind(inner.data)
        self._bind(self.edata)

        history, rounds = [], []
        used = 0
        status, message = "max_iter", ""
        th = o.th_stop if not has_constraints else max(o.th_stop, al.th_stop_init)
        best = None
        res = None
        prev_viol = {}
        stall, prev_max = 0, np.inf
        round_cap = max(10, int(np.ceil(al.round_fraction * budget)))
        ev, viol_c = self._evaluate(xs, us, update=False)
        state["cost"], state["viol"] = ev["cost"], ev["max_violation"]
        for rnd in range(1, al.max_rounds + 1):
            state["round"] = rnd
            remaining = budget - used
            if remaining <= 0:
                status = "max_iter"
                message = f"the budget of {budget} inner iterations ran out after {rnd - 1} AL rounds"
                break
            n_iter = min(remaining, round_cap)
            inner.options = dataclasses.replace(inner.options, th_stop=th, max_iter=n_iter)
            res = inner.solve(xs, us, max_iter=n_iter)
            used += res.iterations
            history.extend(res.history)
            if not (np.isfinite(res.xs).all() and np.isfinite(res.us).all()):
                status, message = "non_finite", f"inner solve of round {rnd} produced non-finite values"
                break
            xs, us = res.xs, res.us
            ev, viol_c = self._evaluate(xs, us, update=True)
            mus = [float(p.mu.max()) for p in self.penalties.values()]
            ev.update(round=rnd, inner_iterations=res.iterations, inner_status=res.status,
                      inner_stop=res.stop, th_stop=th, mu_max=max(mus, default=0.0))
            rounds.append(ev)
            state["cost"], state["viol"] = ev["cost"], ev["max_violation"]
            log.info("AL round %d: %d inner iterations (%s), cost %.8e, violation %.3e, stationarity %.2e",
                     rnd, res.iterations, res.status, ev["cost"], ev["max_violation"], ev["stationarity"])
            key = (ev["max_violation"] > al.tol_violation, ev["max_violation"] if ev["max_violation"] > al.tol_violation else 0.0, ev["cost"])
            if best is None or key < best[0]:
                best = (key, xs.copy(), us.copy(), res, self.multipliers(), dict(ev))
            feasible = ev["max_violation"] <= al.tol_violation
            if feasible and res.converged and th <= o.th_stop:
                status, message = "converged", (f"converged: violation {ev['max_violation']:.2e} <= {al.tol_violation:.1e}, "
                                                f"inner stop {res.stop:.2e} < {o.th_stop:.1e}")
                break
            if res.status == "non_finite":
                status, message = "non_finite", res.message
                break
            # penalty schedule: raise where the violation did not fall fast enough
            for p in self.penalties.values():
                for i in range(len(p.constraints)):
                    v = viol_c[(id(p), i)]
                    pv = prev_viol.get((id(p), i), np.inf)
                    if v > al.tol_violation and v > al.violation_ratio * pv:
                        p.mu[i] = min(p.mu[i] * al.mu_factor, al.mu_max)
                    prev_viol[(id(p), i)] = v
            # infeasibility: the largest violation stalls although the penalties keep growing
            stalled = not feasible and ev["max_violation"] > 0.99 * prev_max
            stall = stall + 1 if stalled else 0
            prev_max = ev["max_violation"]
            if stall >= al.stall_rounds:
                status = "infeasible"
                message = (f"infeasible: the largest violation stayed at {ev['max_violation']:.2e} for {stall} AL rounds "
                           f"while the penalties grew x{al.mu_factor:g} per round (largest mu {max(mus):.1e})")
                break
            th = o.th_stop if feasible else max(o.th_stop, th * al.th_stop_factor)
        else:
            status, message = "max_rounds", f"reached max_rounds = {al.max_rounds} AL rounds"
        elapsed = time.perf_counter() - t0
        if best is None:  # no finite round (budget 0, or the first inner solve blew up): the start
            final = dict(ev, round=0)
            K = np.zeros((problem.T, problem.nu, problem.state.ndx))
            k = np.zeros((problem.T, problem.nu))
            mult, stop, reg = self.multipliers(), np.inf, o.reg_init
        elif status == "converged":
            final, K, k, mult, stop, reg = rounds[-1], res.K, res.k, self.multipliers(), res.stop, res.reg
        else:  # the best trajectory found
            _, xs, us, bres, mult, final = best
            K, k, stop, reg = bres.K, bres.k, bres.stop, bres.reg
        self._remove()
        clean = problem.create_data()
        cost = problem.calc(clean, xs, us)
        max_gap = float(np.abs(clean.fs).max()) if self.inner.gaps else 0.0
        final = dict(final, cost=float(cost))
        return ALResult(
            xs=xs, us=us, K=K, k=k, cost=float(cost), iterations=int(used), converged=status == "converged",
            status=status, max_gap=max_gap, stop=float(stop), solver=self.name, history=history,
            solve_time_s=elapsed, reg=float(reg), message=message, max_violation=float(final["max_violation"]),
            multipliers=mult, al_rounds=len(rounds), kkt={"rounds": rounds, "final": final},
        )
