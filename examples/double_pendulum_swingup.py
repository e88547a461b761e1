"""Double pendulum swing-up with one motor (the first joint), Crocoddyl's
double_pendulum_fwddyn example in pinddp, its sin/cos goal a user-written residual:

    python examples/double_pendulum_swingup.py        # prints the result (and Crocoddyl's)

Costs (Crocoddyl's weights, dt = 0.01, T = 100, x0 = (3.14, 0, 0, 0)): running
dt * (1e-4/dt * 1/2 |u|^2 + 1e-5/dt * a(r)), terminal 100 a(r), with
r = (sin q1, sin q2, 1 - cos q1, 1 - cos q2, v1, v2) and a(r) = 1/2 r^T W r,
W = diag(1, 1, 1, 1, 0.1, 0.1): upright and at rest is r = 0. Both solvers start from
Crocoddyl's default guess (xs = state.zero(), us = 0). With Crocoddyl installed its FDDP
solves its own example problem too, and the two costs are printed side by side.
Exit status 0 when pinddp's solver converged. The problem is built by
pinddp.suite.free (the example suite's double_pendulum_fwddyn/swingup).
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import pinddp
from pinddp.suite.free import (crocoddyl_pendulum, pendulum_jacobian, pendulum_problem,  # noqa: F401 - the
                               pendulum_value, zero_guess as crocoddyl_guess)          # tests use them here
from pinddp.tasks.outputs import atomic_write_text


def build_problem(T: int = 100, dt: float = 1e-2, finite_differences: bool = False):
    """(robot, problem): example-robot-data's double_pendulum, tau = (u, 0), forward dynamics
    (pinddp.suite.free.pendulum_problem, shared with `pinddp suite`)."""
    problem = pendulum_problem(False, T=T, dt=dt, finite_differences=finite_differences)
    return pinddp.load_robot("double_pendulum"), problem


def crocoddyl_solve():
    """Crocoddyl's FDDP on its own example problem, or None when Crocoddyl is not installed:
    (cost, iterations, converged)."""
    try:
        out = crocoddyl_pendulum(False)
    except ImportError:
        return None
    return out.cost, out.iterations, out.converged


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    p.add_argument("--solver", choices=sorted(pinddp.SOLVERS), default="fddp")
    p.add_argument("--max-iter", type=int, default=200, help="iteration budget (default 200)")
    p.add_argument("--finite-differences", action="store_true",
                   help="leave the residual's Jacobian to finite differences")
    p.add_argument("--no-crocoddyl", action="store_true", help="do not run Crocoddyl's version")
    p.add_argument("--json", metavar="PATH", help="write the result summary to this JSON file")
    p.add_argument("--quiet", action="store_true", help="print nothing")
    args = p.parse_args(argv)

    robot, problem = build_problem(finite_differences=args.finite_differences)
    result = pinddp.SOLVERS[args.solver](problem, max_iter=args.max_iter).solve(*crocoddyl_guess(problem))
    summary = {"example": "double_pendulum_swingup", **result.summary(),
               "final_state": result.xs[-1].tolist()}
    croc = None if args.no_crocoddyl else crocoddyl_solve()
    if croc is not None:
        summary["crocoddyl"] = {"cost": croc[0], "iterations": croc[1], "converged": croc[2]}
    if not args.quiet:
        print(f"double pendulum swing-up ({result.solver}): {result.status} after {result.iterations} "
              f"iterations, cost {result.cost:.10g}, final q = {np.round(result.xs[-1, :2], 4).tolist()}")
        if croc is not None:
            print(f"Crocoddyl FDDP: {'converged' if croc[2] else 'not converged'} after {croc[1]} iterations, "
                  f"cost {croc[0]:.10g} (relative difference {abs(result.cost - croc[0]) / abs(croc[0]):.1e})")
    if args.json:
        atomic_write_text(args.json, json.dumps(summary, indent=1) + "\n")
    return 0 if result.converged else 1


if __name__ == "__main__":
    sys.exit(main())
