"""Hector quadrotor flying to a goal pose: pinddp's version of Crocoddyl 3.2.1's
examples/quadrotor_fwddyn.py (the same robot, rotors, costs, weights, T, dt and target).

The base is a free flyer driven by four rotor thrusts u [N] through tau = W u
(pinddp.multibody.thrusters: thrust along each rotor's z axis and its drag torque):

    python examples/quadrotor.py                       # FDDP from Crocoddyl's guess, prints the result
    python examples/quadrotor.py --guess quasi-static  # from pinddp's default guess instead
    python examples/quadrotor.py --max-thrust 5        # AL, thrusts kept in [0, 5] N (hard)

Costs (docs/design.md section 1): running dt * (1e-6/2 |x|^2_w + 1e-6/2 |u|^2
+ 1e-2/2 |log6(M_ref^-1 oMf)|^2), w = (0.1 x3, 1000 x3, 1000 x6) on (position,
orientation, velocity) of x (-) x_neutral; terminal 3/2 |log6(M_ref^-1 oMf)|^2 with M_ref
the base_link at (1, 0, 1), level. Crocoddyl's example starts from state.zero() and zero
thrusts (its default guess), the default here too. Exit status 0 when the solver converged. The problem is built by pinddp.suite.free
(the example suite's quadrotor_fwddyn/goal).
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import pinddp
from pinddp.suite.free import HECTOR_FRAME as FRAME, quadrotor_problem, zero_guess as crocoddyl_guess
from pinddp.suite.free import hector_thrusters as thrusters  # noqa: F401 - the tests use it here
from pinddp.tasks.outputs import atomic_write_text


def build_problem(T: int = 33, dt: float = 3e-2, target=(1.0, 0.0, 1.0), max_thrust: float | None = None):
    """(robot, problem) of the goal-reaching flight (pinddp.suite.free.quadrotor_problem,
    shared with `pinddp suite`); max_thrust: the thrusts' hard bounds [0, max_thrust]
    (running-knot constraints for the AL solver), None: unbounded."""
    return pinddp.load_robot("hector"), quadrotor_problem(False, T, dt, target, max_thrust)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    p.add_argument("--T", type=int, default=33, help="knots (default 33)")
    p.add_argument("--dt", type=float, default=3e-2, help="time step [s] (default 0.03)")
    p.add_argument("--max-thrust", type=float, default=None, metavar="N",
                   help="hard thrust bounds [0, N] newtons (solved by the AL solver; default: none, FDDP)")
    p.add_argument("--guess", choices=["crocoddyl", "quasi-static"], default="crocoddyl",
                   help="initial guess: Crocoddyl's (zero state and thrusts, default) or pinddp's default")
    p.add_argument("--max-iter", type=int, default=200, help="iteration budget (default 200)")
    p.add_argument("--json", metavar="PATH", help="write the result summary to this JSON file")
    p.add_argument("--quiet", action="store_true", help="print nothing")
    args = p.parse_args(argv)

    robot, problem = build_problem(args.T, args.dt, max_thrust=args.max_thrust)
    solver = pinddp.SOLVERS["fddp" if args.max_thrust is None else "al"](problem, max_iter=args.max_iter)
    xs, us = crocoddyl_guess(problem) if args.guess == "crocoddyl" else (None, None)
    result = solver.solve(xs, us)
    summary = summarize(robot, result, args)
    if args.json:
        atomic_write_text(args.json, json.dumps(summary, indent=1) + "\n")
    return int(not result.converged)


def summarize(robot, result, args) -> dict:
    """The result's summary with the final base position error [m] and the thrust range [N];
    printed unless --quiet."""
    q_end = result.xs[-1, :robot.model.nq]
    error = float(np.linalg.norm(robot.frame_placement(robot.frame_id(FRAME), q_end).translation - [1.0, 0.0, 1.0]))
    lo, hi = float(result.us.min()), float(result.us.max())
    if not args.quiet:
        print(f"hector quadrotor ({result.solver}): {result.status} after {result.iterations} iterations, "
              f"cost {result.cost:.10g}, final error {1000 * error:.1f} mm, thrusts in [{lo:.3f}, {hi:.3f}] N, "
              f"{result.solve_time_s:.2f} s")
    return {"example": "quadrotor", **result.summary(), "final_position_error_m": error,
            "thrust_range_N": [lo, hi], "T": args.T, "dt": args.dt}

if __name__ == "__main__":
    sys.exit(main())
