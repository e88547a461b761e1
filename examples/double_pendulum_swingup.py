"""Double pendulum swing-up with one motor (the first joint), Crocoddyl's
double_pendulum_fwddyn example in pinddp, its sin/cos goal a user-written residual:

    python examples/double_pendulum_swingup.py        # prints the result (and Crocoddyl's)

Costs (Crocoddyl's weights, dt = 0.01, T = 100, x0 = (3.14, 0, 0, 0)): running
dt * (1e-4/dt * 1/2 |u|^2 + 1e-5/dt * a(r)), terminal 100 a(r), with
r = (sin q1, sin q2, 1 - cos q1, 1 - cos q2, v1, v2) and a(r) = 1/2 r^T W r,
W = diag(1, 1, 1, 1, 0.1, 0.1): upright and at rest is r = 0. Both solvers start from
Crocoddyl's default guess (xs = state.zero(), us = 0). With Crocoddyl installed its FDDP
solves its own example problem too, and the two costs are printed side by side.
Exit status 0 when pinddp's solver converged.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import pinddp
from pinddp.tasks.outputs import atomic_write_text

T, DT = 100, 1e-2
X0 = np.array([3.14, 0.0, 0.0, 0.0])
WEIGHTS = np.array([1.0] * 4 + [0.1] * 2)
W_CONTROL, W_GOAL, W_TERMINAL = 1e-4 / DT, 1e-5 / DT, 100.0


def pendulum_value(x, u):
    q1, q2, v1, v2 = x
    return np.array([np.sin(q1), np.sin(q2), 1 - np.cos(q1), 1 - np.cos(q2), v1, v2])


def pendulum_jacobian(x, u):
    """(Rx (6, 4), no Ru): the residual depends on the state only."""
    Rx = np.zeros((6, 4))
    Rx[[0, 1], [0, 1]] = np.cos(x[:2])
    Rx[[2, 3], [0, 1]] = np.sin(x[:2])
    Rx[[4, 5], [2, 3]] = 1.0
    return Rx, None


def build_problem(T: int = T, dt: float = DT, finite_differences: bool = False):
    """(robot, problem): example-robot-data's double_pendulum, tau = (u, 0)."""
    robot = pinddp.load_robot("double_pendulum")
    state = pinddp.StateMultibody(robot.model)
    dyn = pinddp.ForwardDynamics(state, pinddp.Actuation(state, actuated=[0]))
    nu = dyn.nu
    goal = pinddp.PythonResidual(state, nu, 6, pendulum_value, None if finite_differences else pendulum_jacobian,
                          name="pendulum")
    weighted = pinddp.WeightedQuadratic(WEIGHTS)
    running = pinddp.CostSum(state, nu)
    running.add("uReg", pinddp.ControlResidual(state, nu), W_CONTROL)
    running.add("xGoal", goal, W_GOAL, activation=weighted)
    terminal = pinddp.CostSum(state, nu)
    terminal.add("xGoal", goal, W_TERMINAL, activation=weighted)
    problem = pinddp.ShootingProblem(X0, pinddp.ActionModel(dyn, running, dt=dt, integrator="euler"),
                                     pinddp.ActionModel(dyn, terminal, terminal=True), T=T)
    return robot, problem


def crocoddyl_guess(problem):
    """Crocoddyl's default guess: xs = [state.zero()] * (T+1), us = 0."""
    return np.zeros((problem.T + 1, problem.state.nx)), np.zeros((problem.T, problem.nu))


def crocoddyl_solve(T: int = T, dt: float = DT, max_iter: int = 200):
    """Crocoddyl's FDDP on its own example problem (its cost and actuation classes of
    crocoddyl.utils.pendulum), or None when Crocoddyl is not installed: (cost, iterations,
    converged)."""
    try:
        import pinocchio  # noqa: F401 - before Crocoddyl
        import crocoddyl
        from crocoddyl.utils.pendulum import ActuationModelDoublePendulum, CostModelDoublePendulum
        import example_robot_data
    except ImportError:
        return None
    state = crocoddyl.StateMultibody(example_robot_data.load("double_pendulum").model)
    actuation = ActuationModelDoublePendulum(state, actLink=1)
    goal = CostModelDoublePendulum(state, crocoddyl.ActivationModelWeightedQuad(WEIGHTS), actuation.nu)
    running = crocoddyl.CostModelSum(state, actuation.nu)
    running.addCost("uReg", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, actuation.nu)),
                    W_CONTROL)
    running.addCost("xGoal", goal, W_GOAL)
    terminal = crocoddyl.CostModelSum(state, actuation.nu)
    terminal.addCost("xGoal", goal, W_TERMINAL)

    def model(costs):
        return crocoddyl.IntegratedActionModelEuler(
            crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs), dt)

    solver = crocoddyl.SolverFDDP(crocoddyl.ShootingProblem(X0, [model(running)] * T, model(terminal)))
    converged = solver.solve([], [], max_iter)  # its default guess, as the example
    return float(solver.cost), int(solver.iter), bool(converged)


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
    croc = None if args.no_crocoddyl else crocoddyl_solve(max_iter=args.max_iter)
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
