"""Panda reaching with forward dynamics: the controls are joint torques, a = ABA(q, v, u).

The problem is built with the Python API, piece by piece (robot, state, dynamics,
residual costs, action models, shooting problem, solver), the way one would in Crocoddyl:

    python examples/reach_forward.py                       # prints the result
    python examples/reach_forward.py --html reach.html --json reach.json

Costs (docs/design.md section 1): running dt * (w_goal/2 |log6(M_ref^-1 oMf)|^2
+ w_x/2 |x (-) x0|^2 + w_u/2 |u - g(q)|^2), terminal w_T/2 |log6(M_ref^-1 oMf)|^2, where
the goal pose keeps the hand's orientation at q0. Exit status 0 when the solver converged.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import pinocchio as pin

import pinddp
from pinddp.tasks.outputs import atomic_write_text

FRAME = "panda_hand_tcp"
FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]


def build_problem(dynamics: str = "forward", target=(0.5, 0.2, 0.5), T: int = 100, dt: float = 0.01,
                  w_goal: float = 1.0, w_terminal: float = 1000.0, w_state: float = 0.1,
                  w_control: float = 0.1):
    """(robot, problem) of the reaching task. dynamics: "forward" (u = torques) or
    "inverse" (u = accelerations; the control cost then penalizes accelerations)."""
    robot = pinddp.load_robot("panda", locked_joints=FINGERS)
    state = pinddp.StateMultibody(robot.model)
    dyn = pinddp.ForwardDynamics(state) if dynamics == "forward" else pinddp.InverseDynamics(state)
    nu = dyn.nu
    q0 = robot.configuration("default")
    x0 = np.concatenate([q0, np.zeros(state.nv)])
    fid = robot.frame_id(FRAME)

    data = robot.model.createData()  # the goal keeps the hand's orientation at q0
    pin.framesForwardKinematics(robot.model, data, q0)
    R0 = data.oMf[fid].rotation.copy()

    def goal():
        return pinddp.FramePlacementResidual(state, nu, fid, target, R0)

    running = pinddp.CostSum(state, nu)
    running.add("goal", goal(), w_goal)
    running.add("state", pinddp.StateResidual(state, nu, x0), w_state)
    if dynamics == "forward":
        running.add("control", pinddp.ControlGravityResidual(state, nu), w_control)
    else:
        running.add("control", pinddp.ControlResidual(state, nu), w_control)
    terminal = pinddp.CostSum(state, nu)
    terminal.add("goal", goal(), w_terminal)

    problem = pinddp.ShootingProblem(
        x0, pinddp.ActionModel(dyn, running, dt=dt, integrator="euler"),
        pinddp.ActionModel(dyn, terminal, terminal=True), T=T)
    return robot, problem


def joint_torques(robot, problem, xs, us) -> np.ndarray:
    """(T, nv) torques along the trajectory: u itself, or RNEA(q, v, a) for inverse dynamics."""
    if problem.running_models[0].dynamics.kind == "forward":
        return np.asarray(us)
    model, data, nq = robot.model, robot.model.createData(), robot.model.nq
    return np.array([pin.rnea(model, data, xs[t, :nq], xs[t, nq:], us[t]) for t in range(len(us))])


def run(args, dynamics: str) -> int:
    robot, problem = build_problem(dynamics, args.target, args.T, args.dt)
    solver_cls = pinddp.SOLVERS[args.solver]
    result = solver_cls(problem, max_iter=args.max_iter).solve()  # the default initial guess (docs/design.md section 1)

    model, data = robot.model, robot.model.createData()
    nq = model.nq
    fid = robot.frame_id(FRAME)
    pin.framesForwardKinematics(model, data, result.xs[-1, :nq])
    error = float(np.linalg.norm(data.oMf[fid].translation - np.asarray(args.target)))
    tau = joint_torques(robot, problem, result.xs, result.us)
    summary = {
        "example": f"reach_{dynamics}", "dynamics": dynamics, **result.summary(),
        "final_position_error_m": error, "max_abs_torque": float(np.abs(tau).max()),
        "torque_limit_exceeded": bool(np.any(np.abs(tau) > model.effortLimit + 1e-9)),
        "target": list(map(float, args.target)), "T": args.T, "dt": args.dt,
    }
    if not args.quiet:
        print(f"panda reaching ({dynamics} dynamics, {result.solver}): {result.status} after "
              f"{result.iterations} iterations, cost {result.cost:.6f}, final error {1000 * error:.2f} mm, "
              f"max |tau| {summary['max_abs_torque']:.1f} N m, {result.solve_time_s:.2f} s")
    if args.json:
        atomic_write_text(args.json, json.dumps(summary, indent=1) + "\n")
    if args.html:
        from pinddp.viz.html import export_html

        report = {"history": result.history, "q": result.xs[:, :nq], "q_lower": model.lowerPositionLimit,
                  "q_upper": model.upperPositionLimit, "tau": tau, "tau_limit": model.effortLimit,
                  "summary": {k: v for k, v in summary.items() if not isinstance(v, list)}}
        export_html(args.html, model, robot.visual_model, result.xs[:, :nq], args.dt, target=args.target,
                    path_frame=FRAME, report=report, title=f"pinddp: panda reaching ({dynamics} dynamics)")
    return 0 if result.converged else 1


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--target", type=float, nargs=3, default=[0.5, 0.2, 0.5], metavar=("X", "Y", "Z"),
                   help="goal position of the hand [m] (default 0.5 0.2 0.5)")
    p.add_argument("--T", type=int, default=100, help="knots (default 100)")
    p.add_argument("--dt", type=float, default=0.01, help="time step [s] (default 0.01)")
    p.add_argument("--solver", choices=sorted(pinddp.SOLVERS), default="fddp")
    p.add_argument("--max-iter", type=int, default=200, help="iteration budget (default 200)")
    p.add_argument("--json", metavar="PATH", help="write the result summary to this JSON file")
    p.add_argument("--html", metavar="PATH", help="write the motion to this self-contained HTML file")
    p.add_argument("--quiet", action="store_true", help="print nothing")
    return p


def main(argv=None) -> int:
    # the whole summary paragraph, not its first line
    args = parser(" ".join(__doc__.split("\n\n")[0].split())).parse_args(argv)
    return run(args, "forward")


if __name__ == "__main__":
    sys.exit(main())
