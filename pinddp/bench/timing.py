"""The timed solves both bench sections share: one pinddp FDDP solve, one Crocoddyl
SolverFDDP solve, one problem.calc / calcDiff of each, all in process CPU time
(`time.process_time`: on a shared, loaded machine wall-clock time also counts the waits
for a core)."""
from __future__ import annotations

import statistics
import time

import numpy as np

__all__ = ["time_pinddp", "time_crocoddyl", "calls", "median", "crocoddyl_available", "single_threaded"]


def crocoddyl_available() -> bool:
    try:
        import pinocchio  # noqa: F401  (before crocoddyl)
        import crocoddyl  # noqa: F401
    except Exception:
        return False
    return True


def single_threaded(problem):
    """Crocoddyl's `problem` with nthreads = 1 (its OpenMP threads per knot, as pinddp runs),
    set only when it is not 1 already: a wheel built without multithreading prints a
    warning line on every setting."""
    if problem.nthreads != 1:
        problem.nthreads = 1
    return problem


def median(v) -> float:
    return float(statistics.median(v)) if v else float("nan")


def time_pinddp(problem, xs0, us0, max_iter: int, th_stop: float = 1e-9):
    """(cpu_s, wall_s, result) of one pinddp FDDP solve from (xs0, us0)."""
    from ..solvers import FDDP

    solver = FDDP(problem, max_iter=max_iter, th_stop=th_stop)
    c0, t0 = time.process_time(), time.perf_counter()
    res = solver.solve(xs0, us0)
    return time.process_time() - c0, time.perf_counter() - t0, res


def time_crocoddyl(problem, xs0, us0, max_iter: int, th_stop: float = 1e-9):
    """(cpu_s, wall_s, summary) of one Crocoddyl SolverFDDP solve from the lists
    (xs0, us0) (copied: Crocoddyl keeps references)."""
    import crocoddyl

    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = th_stop
    xs, us = [np.array(x) for x in xs0], [np.array(u) for u in us0]
    c0, t0 = time.process_time(), time.perf_counter()
    converged = solver.solve(xs, us, max_iter, False)
    cpu, elapsed = time.process_time() - c0, time.perf_counter() - t0
    # solver.iter is the index of the iteration that converged (Crocoddyl 3 checks the
    # stop measure after the line search, as pinddp does) or maxiter: counted like
    # pinddp's `iterations` (iterations run, each a backward pass and a line search).
    n = int(solver.iter) + (1 if converged else 0)
    return cpu, elapsed, dict(cost=float(solver.cost), iterations=n, converged=bool(converged),
                              us=[np.array(u) for u in solver.us], xs=np.array(solver.xs))


def calls(problem, cproblem, xs0, us0, cus0=None, reps: int = 20):
    """Median CPU times of one calc and one calc_diff at (xs0, us0), pinddp's then
    Crocoddyl's (problem.calc / problem.calcDiff at (xs0, cus0), default us0),
    interleaved: (p_calc, p_diff, c_calc, c_diff) [s]."""
    data = problem.create_data()
    xl, ul = list(xs0), list(us0 if cus0 is None else cus0)
    t = [[], [], [], []]
    clock = time.process_time
    for _ in range(reps):
        t0 = clock()
        problem.calc(data, xs0, us0)
        t1 = clock()
        problem.calc_diff(data, xs0, us0)
        t2 = clock()
        cproblem.calc(xl, ul)
        t3 = clock()
        cproblem.calcDiff(xl, ul)
        t4 = clock()
        for lst, dt in zip(t, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            lst.append(dt)
    return tuple(statistics.median(v) for v in t)
