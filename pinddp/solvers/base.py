"""What the shooting solvers share: options, the result, and the iteration loop in parts.

One iteration (Crocoddyl's loop, docs/design.md section 0) is a sequence of methods that a
new solver (box-QP DDP, SQP) reuses or overrides one at a time:

- `compute_direction`: with the derivatives at the iterate (xs, us) in `data`, the
  backward pass, raising the regularization until Quu + reg I is positive definite
  (`factorize`), and the expected improvement of the LQ model (`expected_improvement`);
- `try_step`: the line search: forward passes for the step lengths 1, 1/2, ..., 2^-9,
  accepted on the expected improvement (`acceptance`), then the iterate moved to the
  accepted trial and linearized there (`accept`);
- `update_regularization`: lower it after a long step, raise it after a short or failed one;
- `record` (history, log, callbacks), `stopping_criteria`, and `finish` (the result).

What one solve carries between iterations is a `SolveState`; the iterate itself is
`solver.xs`, `solver.us` (updated in place, for callbacks), its linearization `solver.data`.

Stopping criterion: the trajectory is dynamically feasible (no gaps) and
`stop = |d1 + d2/2| < th_stop` (default 1e-9), the cost decrease the LQ model predicts
for a full step (for a feasible trajectory `sum_t Qu_t^T Quu_t^-1 Qu_t / 2`, half the
squared Newton decrement; zero exactly at a stationary point). This is Crocoddyl 3's
measure, so iteration counts compare one to one.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
import time
from typing import Callable

import numpy as np

from ..core.backward import RiccatiBuffers, backward_pass
from ..core.linalg import all_finite, matvec
from ..errors import InputError, SolverError, closest, names_list
from ..validation import as_float, as_int
from .result import SolverResult
from .rollout import Rollout
from .thresholds import REG_FLOOR, SPECULATE_BELOW
from .threads import one_blas_thread

__all__ = ["SolverOptions", "ShootingSolver", "SolveState", "Direction", "Step", "Timings", "exclusive"]

log = logging.getLogger("pinddp.solver")

clock = time.process_time  # the phases are timed in process CPU time (SolverResult.timings)


@contextlib.contextmanager
def exclusive(lock: threading.Lock):
    """Hold a solver's `lock` for one solve. A solver object's buffers (data, Riccati,
    iterate) belong to one solve at a time: a second thread calling solve() meanwhile
    gets a SolverError instead of silently wrong results (docs/design.md section 7)."""
    if not lock.acquire(blocking=False):
        raise SolverError("this solver object is already solving in another thread; create one solver per "
                          "thread (problems and models may be shared)")
    try:
        yield
    finally:
        lock.release()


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



class Timings:
    """Process CPU time [s] of one solve's phases and the pass counts (SolverResult.timings)."""

    def __init__(self):
        self.start = clock()
        self.calc_diff = self.backward = self.forward = 0.0
        self.n_backward = self.n_forward = 0

    def as_dict(self) -> dict:
        phases = self.calc_diff + self.backward + self.forward
        return dict(calc_diff=self.calc_diff, backward=self.backward, forward=self.forward,
                    other=clock() - self.start - phases, n_backward=self.n_backward,
                    n_forward=self.n_forward)


@dataclasses.dataclass
class SolveState:
    """What one solve carries between iterations. cost: the total cost at the iterate;
    stop: the expected improvement of the last direction (inf before the first);
    fits: the last two steps' actual / expected cost decrease (None: no step accepted), whose
    trend decides speculation (try_step); status, message: how the solve ends; history: the records."""

    max_iter: int
    cost: float = np.inf
    stop: float = np.inf
    fits: tuple = (None, 1.0)  # the first trial speculates too (MPC warm starts take full steps)
    status: str = "max_iter"
    message: str = ""
    history: list = dataclasses.field(default_factory=list)
    t_start: float = dataclasses.field(default_factory=time.perf_counter)
    timings: Timings = dataclasses.field(default_factory=Timings)


@dataclasses.dataclass
class Direction:
    """One backward pass's direction (K, k in solver.riccati) and its LQ model.
    fs (T+1, ndx): the gaps it saw (zeros for DDP); feasible: no gaps; the expected
    improvement of a step alpha is alpha (dg + alpha dq / 2) (plus the gap terms of the
    trial, see `acceptance`); stop = |dg + dq / 2|; converging: stop < th_stop (the
    solve ends after this iteration if the iterate is, or becomes, feasible)."""

    fs: np.ndarray
    feasible: bool
    dg: float
    dq: float
    stop: float
    converging: bool


@dataclasses.dataclass
class Step:
    """The line search's outcome. alpha: the accepted step length (when accepted; else
    the last one tried); dV, dV_exp: actual and expected cost decrease of the last finite
    trial (0 without one)."""

    alpha: float = 0.0
    accepted: bool = False
    dV: float = 0.0
    dV_exp: float = 0.0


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
        self.solving = threading.Lock()  # held by `solve`: one solve per solver object at a time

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

    def evaluation_data(self) -> list:
        """Every ProblemData this solver evaluates the cost in: a solver that adds a
        penalty to the cost (pinddp.solvers.al) installs it in each. DDP adds its own."""
        return [self.data]

    # -- regularization ------------------------------------------------------------------
    def increase_reg(self):
        o = self.options
        raised = self.reg * o.reg_incfactor if self.reg > 0 else max(o.reg_min, REG_FLOOR)
        self.reg = min(max(raised, o.reg_min), o.reg_max)

    def decrease_reg(self):
        o = self.options
        self.reg = max(self.reg / o.reg_decfactor, o.reg_min)

    def update_regularization(self, step: Step) -> None:
        """Lower the regularization after a long accepted step, raise it after a short or failed one."""
        o = self.options
        if step.accepted and step.alpha > o.th_stepdec:
            self.decrease_reg()
        if not step.accepted or step.alpha <= o.th_stepinc:
            self.increase_reg()

    # -- the loop ------------------------------------------------------------------------
    def solve(self, xs=None, us=None, max_iter: int | None = None) -> SolverResult:
        """Solve from the warm start (xs, us) (default: the default initial guess (docs/design.md section 1)).
        Ctrl-C (KeyboardInterrupt) during an iteration ends the solve with status
        "interrupted" at the last complete iterate (`interrupted`)."""
        max_iter = as_int(self.options.max_iter if max_iter is None else max_iter, "max_iter", low=0)
        with exclusive(self.solving), one_blas_thread():
            run = self.start(*self.problem.warm_start(xs, us), max_iter)
            for it in range(1, max_iter + 1):
                kept = (self.xs.copy(), self.us.copy(), self.data.fs.copy(), run.cost)  # ~us: an iteration is ms
                try:
                    if not self.iterate(run, it):
                        break
                except KeyboardInterrupt:
                    self.interrupted(run, it, kept)
                    break
            return self.finish(run)

    def interrupted(self, run: SolveState, it: int, kept: tuple) -> None:
        """Status "interrupted" after a KeyboardInterrupt in iteration `it`. An iteration cut
        short before its record may have left the iterate half moved: back to `kept` (xs,
        us, gaps, cost before it); one that recorded itself (the interrupt came from a
        callback) is complete and kept."""
        if len(run.history) < it:
            xs, us, fs, cost = kept
            self.xs[:], self.us[:], self.data.fs[:] = xs, us, fs
            run.cost = cost
        self.stale = self.trial_derivatives = False  # the next solve linearizes afresh
        run.status = "interrupted"
        run.message = f"interrupted (Ctrl-C) in iteration {it}: the iterate after {len(run.history)} iterations"

    def start(self, xs, us, max_iter: int) -> SolveState:
        """Set up a solve at (xs, us): the iterate, the regularization, the first linearization."""
        run = SolveState(max_iter)
        self.xs, self.us = self.prepare(xs, us)
        self.reg = self.options.reg_init
        self.riccati.symmetrize = False  # each solve finds out whether it needs to
        run.cost = self.linearize(run)
        return run

    def iterate(self, run: SolveState, it: int) -> bool:
        """Iteration `it`: direction, step, regularization, record; False when the solve ends."""
        # checked once: later iterates are checked when accepted (a rejected step keeps the checked one)
        if it == 1 and not (np.isfinite(run.cost) and _finite_derivatives(self.data)):
            run.status, run.message = "non_finite", "non-finite cost or derivatives at the current trajectory"
            return False
        d = self.compute_direction(run)
        if d is None:  # the iteration did not complete: iterations == len(history)
            return False
        step = self.try_step(run, d)
        self.update_regularization(step)
        self.record(run, it, d, step)
        return not self.stopping_criteria(run, d, step)

    def linearize(self, run: SolveState, **kw) -> float:
        """problem.calc_diff at the iterate into self.data (timed); its total cost."""
        t0 = clock()
        with np.errstate(over="ignore", invalid="ignore"):  # non-finite: the solve reports it
            cost = self.problem.calc_diff(self.data, self.xs, self.us, **kw)
        run.timings.calc_diff += clock() - t0
        return cost

    # -- the direction -------------------------------------------------------------------
    def compute_direction(self, run: SolveState) -> Direction | None:
        """The backward pass at the iterate and its LQ model; None (status set) when the
        regularization reached its ceiling without a positive definite Quu."""
        o, data = self.options, self.data
        fs = data.fs if self.gaps else self.fs_zero
        feasible = not self.gaps or float(np.abs(data.fs).max()) <= o.th_gaptol
        fail = self.factorize(run, fs, self.second_order(self.xs, self.us))
        if fail >= 0:
            run.status = "regularization_ceiling"
            run.message = f"Quu not positive definite at knot {fail} with regularization {self.reg:.1e}"
            return None
        dg, dq = self.expected_improvement(fs, feasible)
        run.stop = stop = abs(dg + 0.5 * dq)
        return Direction(fs, feasible, dg, dq, stop, stop < o.th_stop)

    def factorize(self, run: SolveState, fs, hess) -> int:
        """Backward passes, raising the regularization until one succeeds (-1) or the
        regularization is at reg_max (the failing knot)."""
        tm = run.timings
        while True:
            t0 = clock()
            fail = self.backward(fs, hess)
            tm.backward += clock() - t0
            tm.n_backward += 1
            if fail < 0 or self.reg >= self.options.reg_max:
                return fail
            self.increase_reg()

    def expected_improvement(self, fs, feasible: bool):
        """(dg, dq) of the backward pass just run (Mastalli et al. 2020); the gap terms
        vanish when feasible."""
        R = self.riccati
        dg, dq = -float(np.vdot(R.Qu, R.k)), -float(np.vdot(R.k, matvec(R.Quu, R.k)))
        if not feasible:
            dg -= float(np.vdot(R.Vx, fs))
            dq += float(np.vdot(fs, matvec(R.Vxx, fs)))
        return dg, dq

    # -- the step ------------------------------------------------------------------------
    def try_step(self, run: SolveState, d: Direction) -> Step:
        """The line search along d; an accepted trial becomes the iterate, linearized."""
        # the full-step trial is linearized on the way (speculation) while the last two fits,
        # extrapolated, predict that it passes the acceptance test (they fall steadily before a
        # full step fails: 1.6, 1.3, 0.9, 0.5, 0.1 on the talos jump), unless the model expects
        # it to remove most of the cost (from a static guess) or the solve converges
        before, last = run.fits
        fit = last if last is None or before is None else 2.0 * last - before
        speculate = fit is not None and fit > self.options.th_acceptstep and not d.converging \
            and d.stop < SPECULATE_BELOW * run.cost
        step, tm = Step(), run.timings
        cost_try = np.inf
        for alpha in self.options.alphas:
            t0 = clock()
            cost_try = self.forward_pass(self.xs, self.us, d.fs, alpha, d.feasible, alpha == 1.0 and speculate)
            tm.forward += clock() - t0
            tm.n_forward += 1
            step.alpha = alpha
            if not np.isfinite(cost_try):
                continue
            step.dV, step.dV_exp, step.accepted = self.acceptance(run.cost, cost_try, d, alpha)
            if step.accepted:
                break
        if step.accepted:
            step.accepted = self.accept(run, d, alpha, cost_try)
        if self.stale:  # a rejected speculative trial overwrote the linearization at xs
            self.linearize(run, gaps=False)
            self.stale = False
        run.fits = (last, step.dV / step.dV_exp if step.accepted and step.dV_exp > 0.0 else None)
        return step

    def acceptance(self, cost: float, cost_try: float, d: Direction, alpha: float):
        """(dV, dV_exp, accepted): the trial's actual and expected cost decrease, and the test."""
        o, R = self.options, self.riccati
        dv = 0.0
        if not d.feasible:
            dx = self.problem.state.diff(self.xs, self.xs_try)
            dv = -float(np.vdot(d.fs, matvec(R.Vxx, dx)))
        d1, d2 = d.dg + dv, d.dq - 2.0 * dv
        dV_exp = alpha * (d1 + 0.5 * alpha * d2)
        dV = cost - cost_try
        if dV_exp >= 0:
            ok = abs(d1) < o.th_grad or dV > o.th_acceptstep * dV_exp
        else:
            ok = dV > o.th_acceptnegstep * dV_exp
        return dV, dV_exp, ok

    def accept(self, run: SolveState, d: Direction, alpha: float, cost_try: float) -> bool:
        """Move the iterate to the accepted trial and linearize there (unless the forward
        pass did, or nothing will read it); False: non-finite derivatives there, the
        previous iterate restored."""
        xs, us, data = self.xs, self.us, self.data
        closed = d.feasible or alpha == 1.0
        xs_prev, us_prev, fs_prev = xs.copy(), us.copy(), data.fs.copy()
        xs[:], us[:] = self.xs_try, self.us_try
        if self.trial_derivatives:  # forward_pass linearized the trial already
            run.cost = cost_try
        elif closed and d.converging:  # converged below: the solver stops at this iterate,
            run.cost = cost_try  # so its derivatives would go unread (the values are the
            # trial's, which costs_after_steps left in data)
        else:
            run.cost = self.linearize(run, gaps=not closed)
        self.stale = False
        if not (np.isfinite(run.cost) and _finite_derivatives(data)):
            # finite trial cost but non-finite derivatives there: reject the step (back to
            # the previous iterate; the regularization is then raised)
            xs[:], us[:] = xs_prev, us_prev
            run.cost = self.linearize(run)
            data.fs[:] = fs_prev
            return False
        if closed:  # the rollout closed every gap: they are zero, not round-off
            data.fs[:] = 0.0  # (and calc_diff did not compute them)
        return True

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
        xt, ut = self.xs_try, self.us_try
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging trial: rejected by its cost
            self.trial_derivatives = self.rollout(xs, us, R.K, R.k, alpha, x0,
                                                  None if close else (alpha - 1.0) * fs, derivatives)
            if not (np.isfinite(xt).all() and np.isfinite(ut).all()):
                return np.inf
            if self.trial_derivatives:  # the whole linearization at the trial: nothing left if it
                self.stale = True  # is accepted (most are); the iterate's is then overwritten
                cost = problem.calc_diff(self.data, xt, ut, dynamics_ready=True, gaps=False)
            else:
                cost = problem.costs_after_steps(self.data, xt, ut)
        return cost if np.isfinite(cost) else np.inf

    # -- bookkeeping ---------------------------------------------------------------------
    def record(self, run: SolveState, it: int, d: Direction, step: Step) -> None:
        """The history record of iteration `it`; the callbacks cb(solver, record); one DEBUG
        record on the logger "pinddp.solver"."""
        rec = {
            "iter": it, "cost": run.cost, "stop": d.stop, "step": step.alpha if step.accepted else 0.0,
            "reg": self.reg, "max_gap": float(np.abs(self.data.fs).max()), "dV": step.dV,
            "dV_exp": step.dV_exp, "time_s": time.perf_counter() - run.t_start,
        }
        run.history.append(rec)
        for cb in self.callbacks:
            cb(self, rec)
        # after the callbacks, which complete an AL record (global iter, round, violation)
        log.debug("%4d  cost %.8e  stop %.3e  step %.4f  reg %.1e  gap %.2e  violation %.3e  round %d",
                  rec["iter"], rec["cost"], d.stop, rec["step"], self.reg, rec["max_gap"],
                  rec.get("max_violation", 0.0), rec.get("al_round", 0))

    def stopping_criteria(self, run: SolveState, d: Direction, step: Step) -> bool:
        """True (status set) when the solve ends after this iteration: converged (a
        feasible iterate and stop < th_stop) or no step accepted at the regularization ceiling."""
        if (d.feasible or (step.accepted and step.alpha == 1.0)) and d.converging:
            run.status = "converged"
            return True
        if not step.accepted and self.reg >= self.options.reg_max:
            run.status = "line_search_failed"
            run.message = "no step length decreased the cost, regularization at its ceiling"
            return True
        return False

    def finish(self, run: SolveState) -> SolverResult:
        """The result at the iterate, with the final status and message."""
        o, R, xs, us = self.options, self.riccati, self.xs, self.us
        elapsed = time.perf_counter() - run.t_start
        max_gap = float(np.abs(self.data.fs).max()) if self.gaps else 0.0
        finite = bool(np.isfinite(xs).all() and np.isfinite(us).all() and np.isfinite(run.cost))
        status, stop = run.status, run.stop
        if status == "converged" and not finite:
            status = "non_finite"
        message = run.message or {
            "converged": f"converged: expected improvement {stop:.2e} < th_stop = {o.th_stop:.1e}",
            "max_iter": f"reached max_iter = {run.max_iter} (expected improvement {stop:.2e} >= th_stop = {o.th_stop:.1e})",
        }.get(status, status)
        return SolverResult(
            xs=xs, us=us, K=R.K.copy(), k=R.k.copy(), cost=float(run.cost), iterations=len(run.history),
            converged=status == "converged", status=status, max_gap=max_gap, stop=float(stop),
            solver=self.name, history=run.history, solve_time_s=elapsed, reg=self.reg, message=message,
            timings=run.timings.as_dict(),
        )


def _finite_derivatives(data) -> bool:
    """Whether every derivative and gap is finite (`all_finite` per array)."""
    arrays = (data.Lx, data.Lxx, data.Fx, data.Fu, data.Lu, data.Lxu, data.Luu, data.fs)
    with np.errstate(over="ignore", invalid="ignore"):
        return all(all_finite(a) for a in arrays)
