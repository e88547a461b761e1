"""A constrained panda_collision reach: a sphere obstacle in the way, joint limits, AL + FDDP.

    python examples/constrained_html.py [--html OUT.html] [--json OUT.json] [--quiet]

The bundled panda_collision reaching task (robots/panda_collision.toml) with a sphere
obstacle placed where the unconstrained optimum swings link 6 through, plus the URDF joint
position limits. The Augmented Lagrangian loop (pinddp.solvers.al) around FDDP keeps every
collision primitive of the robot (spheres and capsules) outside the sphere at every knot.
The trajectory is written as one self-contained MeshCat HTML page with the obstacle drawn
semi-transparent red, the hand's path and a report panel (cost, violation per iteration,
joint positions against their limits, torques).
"""
from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys

try:
    import pinddp  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from pinddp.errors import PinddpError  # noqa: E402
from pinddp.tasks.outputs import atomic_write_text  # noqa: E402
from pinddp.solvers.al import ALOptions  # noqa: E402
from pinddp.tasks.loader import load_task, solve_task  # noqa: E402

OBSTACLE = {"kind": "obstacle", "shape": "sphere", "center": [0.15, 0.02, 1.0], "radius": 0.06, "margin": 0.0}

TASK = {
    "name": "panda_collision_obstacle",
    "robot": {"model": "panda_collision", "locked_joints": ["panda_finger_joint1", "panda_finger_joint2"],
              "q0": [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]},
    "problem": {"T": 100, "dt": 0.01, "integrator": "euler", "dynamics": "forward"},
    "cost": [
        {"kind": "frame_placement", "frame": "panda_hand_tcp", "translation": [0.316687, 0.133893, 0.547725],
         "rotation": [[0.902701033, 0.38941849, -0.182986571], [0.381656053, -0.921060932, -0.077365481],
                      [-0.198669331, -0.000000032, -0.980066578]],
         "weight": 1.0, "terminal_weight": 1000.0},
        {"kind": "state", "weight": 0.1},
        {"kind": "control", "weight": 0.1},
    ],
    "constraint": [OBSTACLE, {"kind": "joint_position_limits"}],
    "solver": {"name": "fddp", "max_iter": 400},
}


def _parser():
    # the whole summary paragraph, not its first line
    p = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    p.add_argument("--html", metavar="PATH", help="write the trajectory to this HTML file")
    p.add_argument("--json", metavar="PATH", help="write the result summary to this JSON file")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def min_signed_distance(robot, xs, obstacle) -> float:
    """Smallest signed distance between any collision primitive and the obstacle over
    the knots, recomputed with coal on Pinocchio's geometry placements."""
    import coal

    m, gm = robot.model, robot.collision_model
    d, gd = m.createData(), gm.createData()
    ob = coal.Sphere(obstacle["radius"])
    tf = coal.Transform3s(np.eye(3), np.asarray(obstacle["center"], float))
    worst = np.inf
    for q in xs[:, : m.nq]:
        pin.updateGeometryPlacements(m, d, gm, gd, q)
        for k, go in enumerate(gm.geometryObjects):
            M = gd.oMg[k]
            res = coal.DistanceResult()
            worst = min(worst, coal.distance(go.geometry, coal.Transform3s(M.rotation, M.translation), ob, tf,
                                             coal.DistanceRequest(), res))
    return float(worst)


def approach_text(dist: float, tol: float) -> str:
    """The closest approach [m] in words: a negative distance is a penetration, tolerated
    when no deeper than the AL's tol_violation [m]."""
    if dist >= 0:
        return f"closest approach to the obstacle {dist * 1e3:.4f} mm"
    verdict = "within" if -dist <= tol else "BEYOND"
    return (f"closest approach to the obstacle {dist * 1e3:.4f} mm: a penetration of {-dist * 1e6:.3g} um, "
            f"{verdict} the tolerated violation tol_violation = {tol * 1e6:.3g} um")


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    try:
        task = load_task(TASK)
        res = solve_task(task)
    except PinddpError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    robot = task.robot
    dist = min_signed_distance(robot, res.xs, OBSTACLE)
    # the AL accepts violations up to tol_violation [m here]: a slightly negative distance
    tol = float(task.al_options.get("tol_violation", ALOptions().tol_violation))
    summary = {
        "converged": res.converged, "status": res.status, "iterations": res.iterations,
        "al_rounds": res.raw.al_rounds, "cost": res.cost, "max_violation": res.max_violation,
        "min_signed_distance_m": dist, "tol_violation": tol, "max_gap": res.max_gap, "solve_time_s": res.solve_time_s,
    }
    if not args.quiet:
        print(f"{res.status}: {res.iterations} inner iterations in {res.raw.al_rounds} AL rounds, "
              f"cost {res.cost:.6f}, max violation {res.max_violation:.2e}, "
              f"{approach_text(dist, tol)}, {res.solve_time_s:.2f} s")
    if args.json:
        doc = dict(summary, task=res.to_json(), xs=res.xs.tolist(), us=res.us.tolist(),
                   multipliers={k: v.tolist() for k, v in (res.multipliers or {}).items()})
        atomic_write_text(args.json, json.dumps(doc, indent=1))
    if args.html:
        from pinddp.viz.html import export_html
        from pinddp.viz.scene import problem_markers

        m = robot.model
        report = {"history": res.history, "q": res.xs[:, : m.nq], "q_lower": m.lowerPositionLimit,
                  "q_upper": m.upperPositionLimit, "tau": res.us, "tau_limit": m.effortLimit,
                  "summary": {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in summary.items()}}
        export_html(args.html, m, robot.visual_model, res.xs[:, : m.nq], task.dt,
                    **problem_markers(task.build_problem()),  # target, panda_hand_tcp path, sphere
                    report=report, title="pinddp: panda_collision around a sphere (AL + FDDP)")
    return 0 if res.converged else 3


if __name__ == "__main__":
    sys.exit(main())
