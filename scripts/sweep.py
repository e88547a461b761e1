"""Random-target sweep: reach frame targets drawn from random in-limit configurations.

For each robot, targets are the world translations (`--kind placement`: placements,
translation and rotation) of the end-effector frame at random configurations drawn
uniformly inside the joint limits
(fixed seed per robot), solved with FDDP from the robot's bundled default pose and the
bundled task's weights (robots/NAME.toml: q0, state/control weights, T, dt). Success =
converged and final frame position within 2 cm of the target. `--initial-guess` picks the
guess (static, ik, multistart: docs/design.md section 2); `--crocoddyl` also solves every
target with Crocoddyl's FDDP from the static guess and counts its successes.

    python scripts/sweep.py --n 10 --initial-guess multistart --crocoddyl --json sweep.json
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

try:
    import tomllib
except ImportError:  # pragma: no cover - python < 3.11
    import tomli as tomllib

import numpy as np
import pinocchio as pin

ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import pinddp  # noqa: E402
from pinddp.tasks.outputs import atomic_write_text  # noqa: E402
from pinddp.tasks.catalogue import catalogue_dir  # noqa: E402
from pinddp.bench import oracle  # noqa: E402
from pinddp.tasks.initial_guess import GUESSES, solve_with_guess  # noqa: E402

# robot -> (locked joints, end-effector frame); q0 and weights come from robots/NAME.toml
ROBOTS = {
    "talos_arm": (["gripper_left_joint"], "gripper_left_joint"),
    "ur5": ([], "tool0"),
    "panda": (["panda_finger_joint1", "panda_finger_joint2"], "panda_hand_tcp"),
    "kinova": ([], "j2s6s200_end_effector"),
}
SEEDS = {"talos_arm": 1, "ur5": 2, "panda": 3, "kinova": 4}
TOLERANCE = 0.02  # [m]

# fallback when robots/NAME.toml is missing: the arm-manipulation setup
DEFAULTS = {"T": 100, "dt": 0.01, "goal": 1.0, "goal_terminal": 1e3, "state": 0.1,
            "state_terminal": 0.1, "control": 0.1, "q0": "default", "max_iter": 200}


def _task_settings(name: str) -> dict:
    """q0, horizon, solver budget and cost weights of the bundled task robots/NAME.toml
    (DEFAULTS where it is missing). A weight of 0 (or absent) switches a term off at
    that knot type, as in the task-file format."""
    s = dict(DEFAULTS)
    path = catalogue_dir() / f"{name}.toml"
    if not path.is_file():
        return s
    task = tomllib.loads(path.read_text())
    s["state_terminal"] = 0.0
    s["q0"] = task.get("robot", {}).get("q0", s["q0"])
    s["T"] = task.get("problem", {}).get("T", s["T"])
    s["dt"] = task.get("problem", {}).get("dt", s["dt"])
    s["max_iter"] = task.get("solver", {}).get("max_iter", s["max_iter"])
    if "th_stop" in task.get("solver", {}):
        s["th_stop"] = task["solver"]["th_stop"]
    for c in task.get("cost", []):
        kind = c.get("kind")
        if kind in ("frame_placement", "frame_translation"):
            s["goal"] = c.get("weight", 0.0)
            s["goal_terminal"] = c.get("terminal_weight", 0.0)
        elif kind in ("state", "control"):
            s[kind] = c.get("weight", 0.0)
            if kind == "state":
                s["state_terminal"] = c.get("terminal_weight", 0.0)
    return s


class Reacher:
    """One robot's reaching problem; the target placement is changed in place per solve."""

    def __init__(self, name: str, max_iter: int | None = None, kind: str = "translation",
                 overrides: dict | None = None):
        locked, frame = ROBOTS[name]
        self.name, self.kind = name, kind
        self.settings = s = {**_task_settings(name), **(overrides or {})}
        self.robot = robot = pinddp.load_robot(name, locked_joints=locked)
        self.model = robot.model
        self.fid = robot.frame_id(frame)
        q0 = robot.configuration(s["q0"])
        state = pinddp.StateMultibody(robot.model)
        self.state = state
        self.x0 = np.concatenate([q0, np.zeros(robot.model.nv)])
        act = pinddp.Actuation(state)
        dyn = pinddp.ForwardDynamics(state, act)
        nu = act.nu

        def costs(terminal: bool):
            c = pinddp.CostSum(state, nu)
            if kind == "placement":
                goal = pinddp.FramePlacementResidual(state, nu, self.fid)
            else:
                goal = pinddp.FrameTranslationResidual(state, nu, self.fid)
            c.add("goal", goal, s["goal_terminal"] if terminal else s["goal"])
            c.add("state", pinddp.StateResidual(state, nu, self.x0),
                  s["state_terminal"] if terminal else s["state"])
            if not terminal:
                c.add("control", pinddp.ControlResidual(state, nu), s["control"])
            return c

        self.running_costs, self.terminal_costs = costs(False), costs(True)
        running = pinddp.ActionModel(dyn, self.running_costs, s["dt"])
        terminal = pinddp.ActionModel(dyn, self.terminal_costs, terminal=True)
        self.problem = pinddp.ShootingProblem(self.x0, running, terminal, int(s["T"]))
        options = {f.name for f in dataclasses.fields(pinddp.SolverOptions)} - {"max_iter"}
        extra = {k: v for k, v in s.items() if k in options}
        self.solver = pinddp.FDDP(self.problem, max_iter=int(max_iter or s["max_iter"]), **extra)
        self.data = robot.model.createData()

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform inside the joint limits (continuous joints: a uniform angle)."""
        m = self.model
        lo, hi = m.lowerPositionLimit.copy(), m.upperPositionLimit.copy()
        lo = np.where(np.isfinite(lo) & (np.abs(lo) < 1e3), lo, -1.0)  # unit-complex entries
        hi = np.where(np.isfinite(hi) & (np.abs(hi) < 1e3), hi, 1.0)
        q = np.empty(m.nq)
        for j in m.joints[1:]:
            sl = slice(j.idx_q, j.idx_q + j.nq)
            if j.nq == 2 and j.nv == 1:  # continuous joint: (cos, sin)
                th = rng.uniform(-np.pi, np.pi)
                q[sl] = np.cos(th), np.sin(th)
            else:
                q[sl] = rng.uniform(lo[sl], hi[sl])
        return q

    def placement(self, q) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.fid].copy()

    def solve(self, target: pin.SE3, guess: str = "static"):
        """(result, final frame error [m], the guess the result came from) for `target`
        from the initial guess `guess` (pinddp.tasks.initial_guess.GUESSES)."""
        for c in (self.running_costs, self.terminal_costs):
            c["goal"].residual.translation = target.translation.copy()
            if self.kind == "placement":
                c["goal"].residual.rotation = target.rotation.copy()
        res, winner = solve_with_guess(self.solver, self.problem, guess)
        reached = self.placement(res.xs[-1, : self.model.nq])
        err = float(np.linalg.norm(reached.translation - target.translation))
        return res, err, winner


def crocoddyl_solve(r: Reacher, target: pin.SE3) -> dict:
    """The same target solved by Crocoddyl's FDDP from its default guess (the same costs,
    weights, max_iter and th_stop; pinddp.bench.oracle): converged, cost, iterations, error_m, ok."""
    s, opts = r.settings, r.solver.options
    goal = {"kind": f"frame_{r.kind}", "frame": ROBOTS[r.name][1], "translation": target.translation,
            "weight": s["goal"], "terminal_weight": s["goal_terminal"]}
    if r.kind == "placement":
        goal["rotation"] = target.rotation
    costs = [goal, {"kind": "state", "weight": s["state"], "terminal_weight": s["state_terminal"]},
             {"kind": "control", "weight": s["control"]}]
    problem = oracle.build_crocoddyl_problem(r.model, r.x0, int(s["T"]), s["dt"], costs)
    out = oracle.solve_fddp(problem, max_iter=opts.max_iter, th_stop=opts.th_stop)
    err = float(np.linalg.norm(r.placement(out["xs"][-1, : r.model.nq]).translation - target.translation))
    return {"converged": out["converged"], "cost": out["cost"], "iterations": out["iterations"],
            "error_m": err, "ok": bool(out["converged"] and err <= TOLERANCE)}


def sweep_robot(name: str, n: int, seed: int | None = None, max_iter: int | None = None,
                kind: str = "translation", overrides: dict | None = None, guess: str = "static",
                crocoddyl: bool = False) -> dict:
    r = Reacher(name, max_iter, kind, overrides)
    rng = np.random.default_rng(SEEDS[name] if seed is None else seed)
    rows = []
    for i in range(n):
        q = r.random_configuration(rng)
        target = r.placement(q)
        t0 = time.perf_counter()
        res, err, winner = r.solve(target, guess)
        rows.append({
            "index": i, "q_target": q.tolist(), "target": target.translation.tolist(),
            "converged": bool(res.converged), "status": res.status, "iterations": res.iterations,
            "cost": res.cost, "error_m": err, "max_gap": res.max_gap,
            "ok": bool(res.converged and err <= TOLERANCE), "initial_guess": winner,
            "time_s": time.perf_counter() - t0,
        })
        if crocoddyl:
            rows[-1]["crocoddyl"] = crocoddyl_solve(r, target)
    return {
        "robot": name, "frame": ROBOTS[name][1], "kind": kind, "n": n, "initial_guess": guess,
        "converged": sum(r_["converged"] for r_ in rows),
        "within_2cm": sum(r_["error_m"] <= TOLERANCE for r_ in rows),
        "ok": sum(r_["ok"] for r_ in rows),
        "crocoddyl_ok": sum(r_["crocoddyl"]["ok"] for r_ in rows) if crocoddyl else None,
        "settings": r.settings, "targets": rows,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="targets per robot (default 50)")
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=list(ROBOTS))
    ap.add_argument("--seed", type=int, default=None, help="override the per-robot seeds")
    ap.add_argument("--max-iter", type=int, default=None, help="override the task's max_iter")
    ap.add_argument("--kind", choices=("placement", "translation"), default="translation",
                    help="target residual: frame translation (default) or full placement")
    ap.add_argument("--set", action="append", default=[], metavar="ROBOT:KEY=VALUE",
                    help="override a bundled setting (goal, goal_terminal, state, state_terminal, "
                         "control, T, dt, max_iter or any SolverOptions field) for ROBOT or '*', "
                         "e.g. --set talos_arm:goal_terminal=3000")
    ap.add_argument("--initial-guess", choices=GUESSES, default="static",
                    help="static (default, Crocoddyl's), ik (a kinematic warm start) or multistart "
                         "(both, the cheapest converged kept); docs/design.md section 2")
    ap.add_argument("--crocoddyl", action="store_true",
                    help="also solve every target with Crocoddyl's FDDP (static guess) and count its successes")
    ap.add_argument("--json", default=None, help="write every target's result to this file")
    args = ap.parse_args(argv)
    out = []
    total = ok = croc_ok = 0
    overrides = {}
    for item in args.set:
        try:
            who, rest = item.split(":", 1)
            key, value = rest.split("=", 1)
            overrides.setdefault(who, {})[key] = float(value)
        except ValueError:
            ap.error(f"--set expects ROBOT:KEY=VALUE, got {item!r}")
    for name in args.robots:
        t0 = time.perf_counter()
        ov = {**overrides.get("*", {}), **overrides.get(name, {})}
        max_iter = args.max_iter or ov.pop("max_iter", None)
        s = sweep_robot(name, args.n, args.seed, max_iter, args.kind, ov, args.initial_guess, args.crocoddyl)
        croc_ok += s["crocoddyl_ok"] or 0
        out.append(s)
        total += s["n"]
        ok += s["ok"]
        iters = [r["iterations"] for r in s["targets"]]
        print(f"{name:10s} frame {s['frame']:22s} converged {s['converged']}/{s['n']}  "
              f"within 2 cm {s['within_2cm']}/{s['n']}  success {s['ok']}/{s['n']}  "
              f"median iterations {int(np.median(iters))}  ({time.perf_counter() - t0:.0f} s)"
              + (f"  ik won {sum(r['initial_guess'] == 'ik' for r in s['targets'])}"
                 if args.initial_guess == "multistart" else "")
              + (f"  crocoddyl success {s['crocoddyl_ok']}/{s['n']}" if args.crocoddyl else ""), flush=True)
        for r in s["targets"]:
            if not r["ok"]:
                print(f"    target {r['index']}: status {r['status']}, {r['iterations']} it, "
                      f"error {100 * r['error_m']:.1f} cm, cost {r['cost']:.6g}", flush=True)
    print(f"total success {ok}/{total} ({100.0 * ok / max(total, 1):.1f}%), initial guess {args.initial_guess}"
          + (f"; crocoddyl (static guess) {croc_ok}/{total}" if args.crocoddyl else ""))
    if args.json:
        atomic_write_text(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
