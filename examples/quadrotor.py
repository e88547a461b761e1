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
thrusts (its default guess), the default here too. Exit status 0 when the solver converged.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import pinocchio as pin

import pinddp
from pinddp.tasks.outputs import atomic_write_text
from pinddp.multibody.thrusters import Thruster, thrust_limits, thruster_actuation

FRAME = "base_link"
D_COG, CF, CM = 0.1525, 6.6e-5, 1e-6  # arm length [m], thrust and drag coefficients
ROTORS = [((D_COG, 0, 0), "ccw"), ((0, D_COG, 0), "cw"), ((-D_COG, 0, 0), "ccw"), ((0, -D_COG, 0), "cw")]


def thrusters(max_thrust: float = np.inf) -> list[Thruster]:
    """Hector's four rotors in a plus layout, ctorque = cm / cf [m], thrusts in [0, max_thrust]."""
    return [Thruster(pin.SE3(np.eye(3), np.array(p, dtype=float)), CM / CF, spin, 0.0, max_thrust)
            for p, spin in ROTORS]


def build_problem(T: int = 33, dt: float = 3e-2, target=(1.0, 0.0, 1.0), max_thrust: float | None = None):
    """(robot, problem) of the goal-reaching flight; max_thrust: the thrusts' hard bounds
    [0, max_thrust] (running-knot constraints for the AL solver), None: unbounded."""
    robot = pinddp.load_robot("hector")
    state = pinddp.StateMultibody(robot.model)
    rotors = thrusters(np.inf if max_thrust is None else max_thrust)
    dyn = pinddp.ForwardDynamics(state, thruster_actuation(state, rotors))
    nu, fid = dyn.nu, robot.frame_id(FRAME)

    def goal():
        return pinddp.FramePlacementResidual(state, nu, fid, target, np.eye(3))

    weights = np.array([0.1] * 3 + [1000.0] * 3 + [1000.0] * state.nv)
    running = pinddp.CostSum(state, nu)
    running.add("xReg", pinddp.StateResidual(state, nu, state.zero()), 1e-6,
                activation=pinddp.WeightedQuadratic(weights))
    running.add("uReg", pinddp.ControlResidual(state, nu), 1e-6)
    running.add("trackPose", goal(), 1e-2)
    terminal = pinddp.CostSum(state, nu)
    terminal.add("goalPose", goal(), 3.0)

    limits = () if max_thrust is None else (thrust_limits(state, rotors),)
    x0 = np.concatenate([robot.q0, np.zeros(state.nv)])
    problem = pinddp.ShootingProblem(
        x0, pinddp.ActionModel(dyn, running, dt=dt, integrator="euler", constraints=limits),
        pinddp.ActionModel(dyn, terminal, terminal=True), T=T)
    return robot, problem


def crocoddyl_guess(problem):
    """Crocoddyl's default guess: every state state.zero(), every control zero."""
    T, nu = len(problem.running_models), problem.running_models[0].nu
    return np.tile(problem.state.zero(), (T + 1, 1)), np.zeros((T, nu))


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
