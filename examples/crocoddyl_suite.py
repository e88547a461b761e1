"""pinddp's version of any of Crocoddyl 3.2.1's 33 example problems, solved and drawn:

    python examples/crocoddyl_suite.py --list
    python examples/crocoddyl_suite.py quadrupedal_gaits_fwddyn/1-trotting --html trot.html --save trot.npz
    python examples/crocoddyl_suite.py humanoid_taichi/taichi --html taichi.html --json taichi.json

A phase the example chains (the gait examples' later phases) is solved after the phases
before it, from their last state, as the example does. Only pinddp solves here (`pinddp
suite --only NAME` puts Crocoddyl's solve beside it). To change a problem, start from its
module in pinddp.suite (docs/suite.md lists which module holds which example): each
builds the problem with pinddp's public API. The page of a phase with contacts (the
gaits, the humanoid's feet) draws the floor, the feet's paths and the contact forces as
arrows coloured by their friction cone. Exit status 0 when the solve converged.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from pinddp.errors import PinddpError
from pinddp.multibody.robots import load_robot
from pinddp.suite.runner import all_phases, select
from pinddp.tasks.outputs import atomic_path, atomic_write_text, check_output_path, dumps_strict
from pinddp.viz.html import export_html
from pinddp.viz.report import contact_tracks

# the robot and knot length [s] of each example family (the stems' first word)
ROBOTS = {"arm": ("kinova", 1e-2), "double": ("double_pendulum", 1e-2), "quadrotor": ("hector", 3e-2),
          "quadrupedal": ("anymal", 1e-2), "boxfddp": ("anymal", 1e-2), "bipedal": ("talos_legs", 3e-2),
          "humanoid": ("talos", 5e-2)}


def solve(name: str):
    """pinddp's Outcome of problem `name` (and of the phases it is chained to, first)."""
    todo, _ = select(all_phases(), [name])
    x0 = None
    for phase in todo:
        out = phase.pinddp(x0 if phase.chained else None)
        x0 = out.x_final
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("name", nargs="?", help="<example>/<phase>, e.g. quadrotor_invdyn/goal")
    p.add_argument("--list", action="store_true", help="the 33 names")
    p.add_argument("--html", metavar="FILE.html", help="the animation (self-contained MeshCat page)")
    p.add_argument("--save", metavar="FILE.npz", help="xs, us of the solution")
    p.add_argument("--json", metavar="FILE.json", help="cost, converged, iterations, solve time, violation")
    args = p.parse_args(argv)
    if args.list or not args.name:
        print("\n".join(ph.name for ph in all_phases()))
        return 0
    names = [ph.name for ph in all_phases()]
    if args.name not in names:
        print(f"crocoddyl_suite: error: no problem {args.name!r}; --list shows the {len(names)} names",
              file=sys.stderr)
        return 2
    try:
        for path, option in ((args.html, "--html"), (args.save, "--save"), (args.json, "--json")):
            if path:
                check_output_path(path, option)
        out = solve(args.name)
    except PinddpError as exc:
        print(f"crocoddyl_suite: error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.name}: {'converged' if out.converged else 'not converged'} in {out.iterations} iterations, "
          f"cost {out.cost:.10g}, largest violation {out.max_violation:.1e}, {out.solve_time_s:.2f} s CPU")
    if args.save:
        with atomic_path(args.save) as tmp:
            np.savez(tmp, xs=out.xs, us=out.us)
    if args.json:
        atomic_write_text(args.json, dumps_strict(dict(name=args.name, **out.summary()), indent=1) + "\n")
    if args.html:
        robot_name, dt = ROBOTS[args.name.split("_", 1)[0]]
        robot = load_robot(robot_name)
        export_html(args.html, robot.model, robot.visual_model, out.xs, dt, title=args.name,
                    collision_model=robot.collision_model, contacts=contact_tracks(out.problem, out.xs, out.us))
    return 0 if out.converged else 3


if __name__ == "__main__":
    sys.exit(main())
