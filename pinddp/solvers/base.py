"""What DDP and FDDP share: options, the result, regularization, the iteration loop.

The loop (Crocoddyl's, see docs): compute derivatives at (xs, us); run the shared
backward pass, raising the regularization until Quu + reg I is positive definite; try the
step lengths 1, 1/2, ..., 2^-9 with a forward pass; accept on the expected improvement;
lower the regularization after a long step and raise it after a short or failed one.

Stopping criterion: the trajectory is dynamically feasible (no gaps) and
`stop = |d1 + d2/2| < th_stop` (default 1e-9), the cost decrease the LQ model predicts
for a full step (for a feasible trajectory `sum_t Qu_t^T Quu_t^-1 Qu_t / 2`, half the
squared Newton decrement; zero exactly at a stationary point). This is Crocoddyl 3's
measure, so iteration counts compare one to one.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from typing import Callable

import numpy as np

from ..core.backward import RiccatiBuffers, backward_pass
from ..errors import InputError, SolverError, closest, names_list
from .rollout import Rollout
from ..validation import as_float, as_int

__all__ = ["SolverOptions", "SolverResult", "ShootingSolver", "STATUSES"]

log = logging.getLogger("pinddp.solver")

# speculate on a full step (see `solve`) only while the LQ model's expected improvement
# for it is below this fraction of the cost
SPECULATE_BELOW = 0.5

STATUSES = ("converged", "max_iter", "regularization_ceiling", "line_search_failed", "non_finite")


@dataclasses.dataclass
class SolverOptions:
    """max_iter: iteration budget; th_stop: tolerance on sum ||Qu||^2; reg_*: the
    Levenberg-Marquardt schedule on Quu and Vxx; alphas: step lengths tried in order;
    th_acceptstep: Armijo fraction of the expected improvement; th_acceptnegstep:
    accepted cost increase (relative to a negative expected improvement) while gaps
    close; th_grad: expected-improvement level under which any step is accepted;
    th_gaptol: largest gap counted as feasible."""

    max_iter: int = 100
    th_stop: float = 1e-9
    reg_init: float = 1e-9
    reg_min: float = 1e-9
    reg_max: float = 1e9
    reg_incfactor: float = 10.0
    reg_decfactor: float = 10.0
    th_stepdec: float = 0.5
    th_stepinc: float = 0.01
    alphas: tuple = tuple(2.0 ** -i for i in range(10))
    th_acceptstep: float = 0.1
    th_acceptnegstep: float = 2.0
    th_grad: float = 1e-12
    th_gaptol: float = 1e-16

    def validate(self) -> "SolverOptions":
        """Check every option; InputError naming the option, its value and the range."""
        self.max_iter = as_int(self.max_iter, "max_iter", low=0)
        ranges = {  # name: (low, high, low_open, high_open)
            "th_stop": (0.0, None, False, False), "reg_init": (0.0, None, False, False),
            "reg_min": (0.0, None, False, False), "reg_max": (0.0, None, False, False),
            "reg_incfactor": (1.0, None, True, False), "reg_decfactor": (1.0, None, True, False),
            "th_stepdec": (0.0, 1.0, False, False), "th_stepinc": (0.0, 1.0, False, False),
            "th_acceptstep": (0.0, 1.0, False, True), "th_acceptnegstep": (0.0, None, False, False),
            "th_grad": (0.0, None, False, False), "th_gaptol": (0.0, None, False, False),
        }
        for name, (lo, hi, lo_open, hi_open) in ranges.items():
            setattr(self, name, as_float(getattr(self, name), name, low=lo, high=hi,
                                         low_open=lo_open, high_open=hi_open))
        if not (self.reg_min <= self.reg_init <= self.reg_max):
            raise InputError("regularization must satisfy reg_min <= reg_init <= reg_max, got "
                             f"reg_min = {self.reg_min:g}, reg_init = {self.reg_init:g}, reg_max = {self.reg_max:g}")
        alphas = self.alphas
        if isinstance(alphas, (str, bytes)) or not hasattr(alphas, "__iter__"):
            raise InputError(f"alphas must be a sequence of step lengths in (0, 1], got {alphas!r}")
        alphas = tuple(alphas)
        if not alphas:
            raise InputError("alphas must be a non-empty sequence of step lengths in (0, 1], got ()")
        self.alphas = tuple(as_float(a, "each step length in alphas", low=0.0, high=1.0, low_open=True)
                            for a in alphas)
        return self


@dataclasses.dataclass
class SolverResult:
    """xs (T+1, nx), us (T, nu), K (T, nu, ndx), k (T, nu): the solution and its
    feedback policy u = us + k-step + K (x (-) xs); cost: the total cost of (xs, us);
    status: one of STATUSES; history: one dict per iteration; solve_time_s: [s]."""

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
        }


class ShootingSolver:
    """Base of DDP and FDDP. Subclasses set `name`, `gaps` (allow infeasible iterates)."""

    name = ""
    gaps = True

    def __init__(self, problem, options: SolverOptions | None = None, callbacks: list[Callable] = (), **kw):
        if options is not None and not isinstance(options, SolverOptions):
            raise InputError(f"options must be a SolverOptions, got {type(options).__name__}")
        valid = [f.name for f in dataclasses.fields(SolverOptions)]
        for key in kw:
            if key not in valid:
                raise InputError(f"unknown solver option {key!r}{closest(key, valid)}; valid options: {names_list(valid)}")
        self.problem = problem
        self.options = dataclasses.replace(options or SolverOptions(), **kw).validate()
        self.callbacks = list(callbacks)
        T, ndx, nu = problem.T, problem.state.ndx, problem.nu
        self.data = problem.create_data()
        self.riccati = RiccatiBuffers.allocate(T, ndx, nu)
        self.rollout = Rollout(problem, self.data)
        self.xs_try, self.us_try = self.rollout.xs_try, self.rollout.us_try
        self.fs_zero = np.zeros((T + 1, ndx))
        self.reg = self.options.reg_init
        self.trial_derivatives = False
        self.stale = False  # data holds a rejected trial's linearization, not the iterate's
        self.xs = self.us = None  # the current iterate during `solve`

    # -- hooks for subclasses ------------------------------------------------------------
    def prepare(self, xs, us):
        """The starting trajectory (DDP rolls the controls out; FDDP keeps the gaps)."""
        return xs, us

    def second_order(self, xs, us):
        """A contraction callable for the backward pass, or None (Gauss-Newton)."""
        return None

    def backward(self, fs, hess) -> int:
        """One backward pass at the current regularization (-1: success, else the failing
        knot); `hess` is what `second_order` returned. DDP overrides it."""
        d = self.data
        return backward_pass(d.Fx, d.Fu, d.Lx, d.Lu, d.Lxx, d.Lxu, d.Luu, fs, self.reg, self.riccati, hess)

    # -- regularization ------------------------------------------------------------------
    def _increase_reg(self):
        o = self.options
        # from reg = 0 (reg_min = 0 allowed) a product would stay 0 forever: start at 1e-9
        raised = self.reg * o.reg_incfactor if self.reg > 0 else max(o.reg_min, 1e-9)
        self.reg = min(max(raised, o.reg_min), o.reg_max)

    def _decrease_reg(self):
        o = self.options
        self.reg = max(self.reg / o.reg_decfactor, o.reg_min)

    # -- one forward pass ----------------------------------------------------------------
    def forward_pass(self, xs, us, fs, alpha: float, feasible: bool, derivatives: bool = False) -> float:
        """Roll out u = us + alpha k + K (x (-) xs) with the gaps closed by the fraction
        alpha (FDDP); returns the trial cost, inf when anything is non-finite.
        derivatives: linearize the trial too (the dynamics derivatives on the way, see
        `Rollout`, then the cost derivatives), into self.data: accepted, nothing is left
        to compute; rejected, self.stale says the data no longer hold the iterate's.
        self.trial_derivatives says whether it was done."""
        problem, st, R = self.problem, self.problem.state, self.riccati
        close = feasible or alpha == 1.0 or not self.gaps
        x0 = problem.x0 if close else st.integrate(xs[0], alpha * fs[0])
        self.trial_derivatives = self.rollout(xs, us, R.K, R.k, alpha, x0,
                                              None if close else (alpha - 1.0) * fs, derivatives)
        xt, ut = self.xs_try, self.us_try
        if not (np.isfinite(xt).all() and np.isfinite(ut).all()):
            return np.inf
        if self.trial_derivatives:  # the whole linearization at the trial: nothing left to
            # compute if it is accepted (most are); the current iterate's is then overwritten
            self.stale = True
            cost = problem.calc_diff(self.data, xt, ut, dynamics_ready=True, gaps=False)
        else:
            cost = problem.costs_after_steps(self.data, xt, ut)
        return cost if np.isfinite(cost) else np.inf

    # -- the loop ------------------------------------------------------------------------
    def solve(self, xs=None, us=None, max_iter: int | None = None) -> SolverResult:
        """Solve from the warm start (xs, us) (default: the default initial guess (docs/design.md section 1))."""
        problem, o = self.problem, self.options
        max_iter = o.max_iter if max_iter is None else max_iter
        max_iter = as_int(max_iter, "max_iter", low=0)
        xs, us = problem.warm_start(xs, us)
        t_start = time.perf_counter()
        clock = time.process_time
        cpu_start = clock()
        xs, us = self.prepare(xs, us)
        self.xs, self.us = xs, us  # the current iterate (updated in place), for callbacks
        data, R = self.data, self.riccati
        history = []
        self.reg = o.reg_init
        status, message = "max_iter", ""
        stop = np.inf
        alpha = 0.0
        it = 0
        t_diff = t_bw = t_fw = 0.0
        full_step = True  # the first trial speculates too (MPC warm starts take full steps)
        n_bw = n_fw = 0
        t0 = clock()
        cost = problem.calc_diff(data, xs, us)
        t_diff += clock() - t0
        for it in range(1, max_iter + 1):
            fs = data.fs if self.gaps else self.fs_zero
            max_gap = float(np.abs(data.fs).max())
            feasible = (max_gap <= o.th_gaptol) or not self.gaps
            # checked once: later iterates are checked when accepted (a rejected step keeps
            # the checked one)
            if it == 1 and not (np.isfinite(cost) and _finite_derivatives(data)):
                status, message = "non_finite", "non-finite cost or derivatives at the current trajectory"
                it -= 1
                break
            hess = self.second_order(xs, us)
            while True:
                t0 = clock()
                fail = self.backward(fs, hess)
                t_bw += clock() - t0
                n_bw += 1
                if fail < 0:
                    break
                if self.reg >= o.reg_max:
                    status = "regularization_ceiling"
                    message = f"Quu not positive definite at knot {fail} with regularization {self.reg:.1e}"
                    break
                self._increase_reg()
            if status == "regularization_ceiling":
                it -= 1  # this iteration did not complete: iterations == len(history)
                break
            # expected improvement (Mastalli et al. 2020), gap terms vanish when feasible
            dg = -float(np.vdot(R.Qu, R.k))
            dq = -float(np.vdot(R.k, np.einsum("tij,tj->ti", R.Quu, R.k)))
            if not feasible:
                dg -= float(np.einsum("ti,ti->", R.Vx, fs))
                dq += float(np.vdot(fs, np.einsum("tij,tj->ti", R.Vxx, fs)))  # (3-operand einsum: 5x slower)
            stop = abs(dg + 0.5 * dq)
            converging = stop < o.th_stop  # then the solver stops after this iteration if feasible
            # a full step taken last time is likely taken again (Newton's method near a
            # solution, MPC), unless the model expects it to remove most of the cost (far
            # from a solution, e.g. from a static guess): then the full-step trial is
            # linearized on the way (the dynamics derivatives cost ~6 us more per knot than
            # the values; calc_diff afterwards would cost ~13). Not in the last iteration
            # (stop < th_stop: the solver stops after this step), which needs no derivatives.
            speculate = full_step and not converging and stop < SPECULATE_BELOW * cost
            accepted = False
            dV = dVexp = 0.0
            for alpha in o.alphas:
                t0 = clock()
                cost_try = self.forward_pass(xs, us, fs, alpha, feasible, alpha == 1.0 and speculate)
                t_fw += clock() - t0
                n_fw += 1
                if not np.isfinite(cost_try):
                    continue
                dv = 0.0
                if not feasible:
                    dx = self.problem.state.diff(xs, self.xs_try)
                    dv = -float(np.vdot(fs, np.einsum("tij,tj->ti", R.Vxx, dx)))
                d1, d2 = dg + dv, dq - 2.0 * dv
                dVexp = alpha * (d1 + 0.5 * alpha * d2)
                dV = cost - cost_try
                if dVexp >= 0:
                    ok = abs(d1) < o.th_grad or dV > o.th_acceptstep * dVexp
                else:
                    ok = dV > o.th_acceptnegstep * dVexp
                if ok:
                    accepted = True
                    break
            if accepted:
                closed = feasible or alpha == 1.0
                xs_prev, us_prev, fs_prev = xs.copy(), us.copy(), data.fs.copy()
                xs[:], us[:] = self.xs_try, self.us_try
                if self.trial_derivatives:  # forward_pass linearized the trial already
                    cost = cost_try
                elif closed and converging:  # converged below: the solver stops at this
                    cost = cost_try  # iterate, so its derivatives would go unread (the values
                    # are the trial's, which costs_after_steps left in data)
                else:
                    t0 = clock()
                    cost = problem.calc_diff(data, xs, us, gaps=not closed)
                    t_diff += clock() - t0
                self.stale = False
                if not (np.isfinite(cost) and _finite_derivatives(data)):
                    # finite trial cost but non-finite derivatives there: reject the step
                    # (back to the previous iterate) and raise the regularization
                    accepted = False
                    xs[:], us[:] = xs_prev, us_prev
                    t0 = clock()
                    cost = problem.calc_diff(data, xs, us)
                    data.fs[:] = fs_prev
                    t_diff += clock() - t0
                elif closed:  # the rollout closed every gap: they are zero, not round-off
                    data.fs[:] = 0.0  # (and calc_diff did not compute them)
            if self.stale:  # a rejected speculative trial overwrote the linearization at xs
                t0 = clock()
                problem.calc_diff(data, xs, us, gaps=False)
                t_diff += clock() - t0
                self.stale = False
            full_step = accepted and alpha == 1.0
            if accepted and alpha > o.th_stepdec:
                self._decrease_reg()
            if not accepted or alpha <= o.th_stepinc:
                self._increase_reg()
            record = {
                "iter": it, "cost": cost, "stop": stop, "step": alpha if accepted else 0.0,
                "reg": self.reg, "max_gap": float(np.abs(data.fs).max()), "dV": dV, "dV_exp": dVexp,
                "time_s": time.perf_counter() - t_start,
            }
            history.append(record)
            log.info("%4d  cost %.8e  stop %.3e  step %.4f  reg %.1e  gap %.2e",
                     it, cost, stop, record["step"], self.reg, record["max_gap"])
            for cb in self.callbacks:
                cb(self, record)
            was_feasible = feasible or (accepted and alpha == 1.0)
            if was_feasible and converging:
                status = "converged"
                break
            if not accepted and self.reg >= o.reg_max:
                status, message = "line_search_failed", "no step length decreased the cost, regularization at its ceiling"
                break
        else:
            if max_iter == 0:
                it = 0
        elapsed = time.perf_counter() - t_start
        max_gap = float(np.abs(data.fs).max()) if self.gaps else 0.0
        finite = bool(np.isfinite(xs).all() and np.isfinite(us).all() and np.isfinite(cost))
        converged = status == "converged" and finite
        if status == "converged" and not finite:
            status = "non_finite"
        if not message:
            message = {"converged": f"converged: expected improvement {stop:.2e} < th_stop = {o.th_stop:.1e}",
                       "max_iter": f"reached max_iter = {max_iter} (expected improvement {stop:.2e} >= th_stop = {o.th_stop:.1e})"}.get(status, status)
        return SolverResult(
            xs=xs, us=us, K=R.K.copy(), k=R.k.copy(), cost=float(cost), iterations=int(it),
            converged=converged, status=status, max_gap=max_gap, stop=float(stop), solver=self.name,
            history=history, solve_time_s=elapsed, reg=self.reg, message=message,
            timings=dict(calc_diff=t_diff, backward=t_bw, forward=t_fw,
                         other=clock() - cpu_start - t_diff - t_bw - t_fw, n_backward=n_bw,
                         n_forward=n_fw),
        )


def _finite_derivatives(data) -> bool:
    return bool(
        np.isfinite(data.Lx).all() and np.isfinite(data.Lxx).all() and np.isfinite(data.Fx).all()
        and np.isfinite(data.Fu).all() and np.isfinite(data.Lu).all() and np.isfinite(data.Luu).all()
        and np.isfinite(data.fs).all()
    )
