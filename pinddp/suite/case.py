"""One problem of the example suite, as both sides solve it (docs/suite.md).

A `Phase` is one solve of one of Crocoddyl 3.2.1's example scripts, named
`<example file stem>/<phase>`. It carries two functions, pinddp's and Crocoddyl's, each
taking the start state x0 (nx,) (None: the example's own start; a chained phase gets the
previous phase's last state, from the same side) and returning an `Outcome`.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np
from threadpoolctl import threadpool_limits

__all__ = ["Outcome", "Phase", "KINDS", "cpu_timed", "pinddp_outcome", "crocoddyl_outcome"]

# how a phase is judged against Crocoddyl (pinddp.suite.runner.verdict):
#   "same": Crocoddyl's FDDP/DDP/Intro optimum, cost within 1e-6 relative
#   "box":  Crocoddyl's box solver; bounds held to 1e-6, cost no worse than 1e-4 relative
KINDS = ("same", "box")


@dataclasses.dataclass(frozen=True)
class Outcome:
    """One side's solve. cost: the objective at the returned trajectory; solve_time_s: the
    solve's process CPU time [s] (building excluded); max_violation: the largest violation
    of the phase's hard constraints (bounds, equalities) at the returned trajectory, 0 for
    an unconstrained phase; x_final: the last state (nx,), the next phase's start;
    xs, us: pinddp's trajectory (T+1, nx), (T, nu), problem: the ShootingProblem it solves
    (None on Crocoddyl's side; e.g. for its contact forces, pinddp.viz.report.contact_tracks)."""

    cost: float
    converged: bool
    iterations: int
    solve_time_s: float
    max_violation: float
    x_final: np.ndarray
    xs: np.ndarray | None = None
    us: np.ndarray | None = None
    problem: object = None

    def summary(self) -> dict:
        return dict(cost=float(self.cost), converged=bool(self.converged),
                    iterations=int(self.iterations), solve_time_s=float(self.solve_time_s),
                    max_violation=float(self.max_violation))


@dataclasses.dataclass(frozen=True)
class Phase:
    """name: `<stem>/<phase>`; pinddp, crocoddyl: x0 (nx,) or None -> Outcome; kind: one of
    KINDS; chained: the phase starts from the previous phase's last state."""

    name: str
    pinddp: Callable[[np.ndarray | None], Outcome]
    crocoddyl: Callable[[np.ndarray | None], Outcome]
    kind: str = "same"
    chained: bool = False

    @property
    def stem(self) -> str:
        return self.name.split("/", 1)[0]


def cpu_timed(fn, *args, **kwargs):
    """(result, process CPU seconds) of fn(*args, **kwargs), run on one thread: the BLAS
    and OpenMP libraries loaded are limited to one thread (set up outside the timed part).
    Crocoddyl's Eigen products use OpenMP threads even with problem.nthreads = 1, and on
    a loaded machine they spin: a Talos reach at T = 10 took 6.64 s of CPU against 0.18 s
    on one thread. pinddp's solves limit BLAS themselves (pinddp.solvers.threads)."""
    with threadpool_limits(limits=1):
        c0 = time.process_time()
        out = fn(*args, **kwargs)
        return out, time.process_time() - c0


def pinddp_outcome(result, cpu_s: float, problem=None) -> Outcome:
    """The Outcome of a pinddp SolverResult of `problem` (its max_violation: the AL's, 0
    without constraints). A solve stopped by Ctrl-C stops the suite: KeyboardInterrupt again."""
    if result.status == "interrupted":
        raise KeyboardInterrupt
    return Outcome(float(result.cost), bool(result.converged), int(result.iterations), cpu_s,
                   float(result.max_violation), np.array(result.xs[-1]), np.array(result.xs), np.array(result.us),
                   problem)


def crocoddyl_outcome(solver, converged: bool, cpu_s: float, max_violation: float = 0.0) -> Outcome:
    """The Outcome of a Crocoddyl solver after `solve` returned `converged`; iterations are
    counted as pinddp counts them (solver.iter is the converging iteration's index)."""
    xs = np.array(solver.xs)  # a copy: indexing solver.xs itself can read freed memory
    n = int(solver.iter) + (1 if converged else 0)
    return Outcome(float(solver.cost), bool(converged), n, cpu_s, float(max_violation), xs[-1].copy())
