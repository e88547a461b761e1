"""CPU time of each phase of a pinddp FDDP iteration, called one at a time.

    python scripts/phases.py [talos_arm|panda|kinova|anymal_trotting|...] [--T 100 ...] [--calls 300]

For each horizon: solve the bench's arm task (pinddp.bench.arms.ARM_TASKS; a gait of
pinddp.bench.gaits.GAIT_TASKS has its own horizon, --T is ignored, and starts from its
quasi-static guess), then time, at the solution, one `calc_diff` (full, and after a
speculative full step: `dynamics_ready`, where every knot has a fast pass), one backward
pass, one rollout of a trial (plain, and with the dynamics derivatives) and the trial's
cost evaluation; best of 3 rounds of `--calls` calls. Also the solve's own per-iteration
split (`SolverResult.timings`). Times are process CPU time in us.
"""
from __future__ import annotations

import argparse
import time

from pinddp.bench.arms import ARM_TASKS, build_pinddp
from pinddp.bench.gaits import GAIT_TASKS, build
from pinddp.solvers.fddp import FDDP


def _time(fun, calls: int) -> float:
    best = float("inf")
    for _ in range(3):
        t = time.process_time()
        for _ in range(calls):
            fun()
        best = min(best, (time.process_time() - t) / calls)
    return 1e6 * best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("robot", nargs="?", default="talos_arm", choices=sorted(ARM_TASKS) + sorted(GAIT_TASKS))
    ap.add_argument("--T", type=int, nargs="+", default=[100])
    ap.add_argument("--calls", type=int, default=300)
    args = ap.parse_args(argv)
    print("   T  iters  per-iter |  calc_diff  ready  backward  rollout  rollout+deriv  trial costs")
    gait = GAIT_TASKS.get(args.robot)
    for T in [None] if gait else args.T:
        problem = build(gait, with_croc=False)[0] if gait else build_pinddp(ARM_TASKS[args.robot].with_horizon(T))
        T = problem.T
        solver = FDDP(problem, th_stop=gait.th_stop if gait else 1e-9)
        res = solver.solve(*problem.initial_guess())
        data, R = solver.data, solver.riccati
        xs, us = res.xs.copy(), res.us.copy()
        n = max(10, args.calls * 100 // max(T, 1) // 10)
        row = [
            _time(lambda: problem.calc_diff(data, xs, us), n),
            _time(lambda: problem.calc_diff(data, xs, us, dynamics_ready=True), n),
            _time(lambda: solver.backward(data.fs, None), n),
            _time(lambda: solver.rollout(xs, us, R.K, R.k, 0.5, problem.x0), n),
            _time(lambda: solver.rollout(xs, us, R.K, R.k, 1.0, problem.x0, None, True), n),
            _time(lambda: problem.costs_after_steps(data, solver.xs_try, solver.us_try), n),
        ]
        per_iter = 1e6 * sum(v for v in res.timings.values() if isinstance(v, float)) / max(res.iterations, 1)
        print(f"{T:4d}  {res.iterations:5d}  {per_iter:8.0f} | " + "  ".join(f"{v:9.0f}" for v in row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
