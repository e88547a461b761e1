"""Receding-horizon reaching on the Panda: re-solve at every control step, track a moving target.

    python examples/mpc_reach.py [--steps 200] [--horizon 40] [--solver fddp] [--max-iter 3]
                                 [--th-stop 1e-6] [--crocoddyl] [--json OUT.json] [--html OUT.html]
                                 [--quiet]

The plant is the Panda arm (fingers locked) simulated with Pinocchio's ABA and
semi-implicit Euler at 1 ms, torques clipped at the URDF effort limits. Every 10 ms
(the control period) the controller measures the state, re-solves the optimal control
problem (horizon T knots of 10 ms, frame translation of panda_hand_tcp to the target,
state and gravity-compensated torque regularization) warm-started from the previous
solution shifted one knot, and between solves applies the feedback law
u = us[0] + K[0] (x (-) xs[0]) at the 1 ms simulation rate. Halfway through, the target
jumps (the goal residuals' reference is changed in place, nothing is rebuilt).
Simulated time stands still while the solver runs: the printed solve times say how far
this Python solver is from running this loop in real time on this machine; with
--crocoddyl the same OCP is also solved natively by Crocoddyl from the same warm starts,
which gives the time ratio (robust to the machine's load) and checks the first control.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import pathlib
import sys
import time

import numpy as np
import pinocchio as pin

try:
    import pinddp  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import pinddp  # noqa: E402
from pinddp.tasks.outputs import atomic_write_text  # noqa: E402
from pinddp.control.mpc import MPC  # noqa: E402

log = logging.getLogger("mpc_reach")

FRAME = "panda_hand_tcp"
LOCKED = ["panda_finger_joint1", "panda_finger_joint2"]


@dataclasses.dataclass
class Settings:
    """Times in [s], positions in [m]."""

    steps: int = 200               # control steps (2 s at 10 ms)
    control_dt: float = 0.01       # control period = the knot length of the OCP
    sim_dt: float = 0.001          # simulation step
    horizon: int = 40              # T knots (0.4 s look-ahead)
    solver: str = "fddp"
    max_iter: int = 3              # iterations per warm-started solve
    first_max_iter: int = 100      # the cold first solve
    th_stop: float = 1e-6          # expected improvement, in cost units (costs here are 0.1 .. 50)
    target_a: tuple = (0.45, 0.20, 0.45)
    target_b: tuple = (0.40, -0.20, 0.60)
    w_goal: float = 10.0           # running frame-translation weight
    w_state: float = 1e-2          # running state regularization (towards the start posture, at rest)
    w_control: float = 1e-3        # running u - g(q) regularization
    w_goal_terminal: float = 1e3
    w_state_terminal: float = 1.0


def build_problem(robot, s: Settings):
    """The reaching OCP from the robot's default configuration at rest."""
    model = robot.model
    fid = robot.frame_id(FRAME)
    state = pinddp.StateMultibody(model)
    dyn = pinddp.ForwardDynamics(state)
    nu = dyn.nu
    x0 = np.concatenate([robot.q0, np.zeros(model.nv)])
    run = pinddp.CostSum(state, nu)
    run.add("goal", pinddp.FrameTranslationResidual(state, nu, fid, s.target_a), s.w_goal)
    run.add("state", pinddp.StateResidual(state, nu, x0), s.w_state)
    run.add("control", pinddp.ControlGravityResidual(state, nu), s.w_control)
    term = pinddp.CostSum(state, nu)
    term.add("goal", pinddp.FrameTranslationResidual(state, nu, fid, s.target_a), s.w_goal_terminal)
    term.add("state", pinddp.StateResidual(state, nu, x0), s.w_state_terminal)
    running = pinddp.ActionModel(dyn, run, dt=s.control_dt)
    terminal = pinddp.ActionModel(dyn, term, terminal=True)
    return pinddp.ShootingProblem(x0, running, terminal, s.horizon), x0


class CrocoddylTwin:
    """The same OCP built natively in Crocoddyl 3.2.1 (`pinddp.bench.oracle`), solved at every
    control step from the same warm start and budget as pinddp, for a side-by-side time
    (docs/design.md section 6: speed is a ratio measured in one run) and a check of the control."""

    GOAL = "0_frame_translation"  # oracle's cost naming: index_kind

    def __init__(self, robot, s: Settings, x0):
        from pinddp.bench import oracle

        if not oracle.available():
            raise pinddp.InputError("--crocoddyl needs crocoddyl 3.2.1 and mim_solvers (the 'bench' extra)")
        import crocoddyl

        costs = [dict(kind="frame_translation", frame=FRAME, translation=list(s.target_a), weight=s.w_goal,
                      terminal_weight=s.w_goal_terminal),
                 dict(kind="state", weight=s.w_state, terminal_weight=s.w_state_terminal),
                 dict(kind="control_gravity", weight=s.w_control)]
        self.problem = oracle.build_crocoddyl_problem(robot.model, x0, s.horizon, s.control_dt, costs)
        cls = {"fddp": crocoddyl.SolverFDDP, "ddp": crocoddyl.SolverDDP}[s.solver]
        self.solver = cls(self.problem)
        self.solver.th_stop = s.th_stop
        counter = self.counter = _counter(crocoddyl)
        self.solver.setCallbacks([counter])

    def set_target(self, p):
        for m in (self.problem.runningModels[0], self.problem.terminalModel):  # the running knots share one model
            m.differential.costs.costs[self.GOAL].cost.residual.reference = np.asarray(p, float)

    def solve(self, x, xs, us, max_iter):
        """(wall time [s], iterations, us[0]) of one warm-started solve from x."""
        self.problem.x0 = x
        self.counter.n = 0
        t0 = time.perf_counter()
        self.solver.solve(list(xs), list(us), int(max_iter), False)
        elapsed = time.perf_counter() - t0
        return elapsed, self.counter.n, np.array(self.solver.us)[0]


def _counter(croc):
    class Counter(croc.CallbackAbstract):
        def __init__(self):
            croc.CallbackAbstract.__init__(self)
            self.n = 0

        def __call__(self, solver):
            self.n += 1

    return Counter()


def run(s: Settings, crocoddyl: bool = False) -> dict:
    """Simulate the closed loop; returns the measures and the trajectories."""
    sub = int(round(s.control_dt / s.sim_dt))
    if sub < 1 or abs(sub * s.sim_dt - s.control_dt) > 1e-12:
        raise pinddp.InputError(f"control_dt ({s.control_dt}) must be a multiple of sim_dt ({s.sim_dt})")
    robot = pinddp.load_robot("panda", locked_joints=LOCKED)
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id(FRAME)
    problem, x0 = build_problem(robot, s)
    mpc = MPC(problem, s.solver, max_iter=s.max_iter, first_max_iter=s.first_max_iter, th_stop=s.th_stop)
    twin = CrocoddylTwin(robot, s, x0) if crocoddyl else None
    croc_rows = []  # (time, iterations, |du0|) per warm-started solve
    nq = model.nq
    limit = np.asarray(model.effortLimit, float)
    switch = s.steps // 2
    x = x0.copy()
    qs, taus, errors = [x0[:nq].copy()], [], []
    saturated = 0
    t_start = time.perf_counter()
    for step in range(s.steps):
        target = np.array(s.target_a if step < switch else s.target_b)
        if step == switch:
            mpc.set_reference("goal", "translation", target)
            if twin is not None:
                twin.set_target(target)
        if twin is not None and mpc.result is not None:
            xs_w, us_w = mpc.warm_start(x)
        policy = mpc.solve(x)
        if twin is not None and mpc.steps[-1].warm:
            ct, cit, cu0 = twin.solve(x, xs_w, us_w, s.max_iter)
            croc_rows.append((ct, cit, float(np.abs(cu0 - policy.u0).max())))
        for _ in range(sub):  # zero-order hold of the feedback law at the simulation rate
            q, v = x[:nq], x[nq:]
            u = policy(x)
            tau = np.clip(u, -limit, limit)
            saturated += int(np.any(tau != u))
            a = pin.aba(model, data, q, v, tau)
            v = v + s.sim_dt * a
            x = np.concatenate([pin.integrate(model, q, s.sim_dt * v), v])
        taus.append(tau)
        qs.append(x[:nq].copy())
        pin.framesForwardKinematics(model, data, x[:nq])
        errors.append(float(np.linalg.norm(data.oMf[fid].translation - target)))
    wall = time.perf_counter() - t_start
    st = mpc.stats()
    warm = [m for m in mpc.steps if m.warm]
    iters = [m.result.iterations for m in mpc.steps]
    errors_arr = np.array(errors)
    # error just before the target jumps, and at the end
    out = {
        "settings": dataclasses.asdict(s),
        "control_period_s": s.control_dt,
        "solves": st["solves"],
        "first_solve": {"iterations": st.get("first_iterations"), "time_s": st.get("first_solve_time_s"),
                        "converged": st.get("first_converged")},
        "iterations_mean": st["iterations_mean"],
        "iterations_max": st["iterations_max"],
        "solve_time_mean_s": st["solve_time_mean_s"],
        "solve_time_max_s": st["solve_time_max_s"],
        "solver_time_mean_s": float(np.mean([m.result.solve_time_s for m in warm])),
        "time_per_iteration_mean_s": float(sum(m.result.solve_time_s for m in warm)
                                           / max(1, sum(m.result.iterations for m in warm))),
        "within_period_fraction": float(np.mean([m.wall_time_s <= s.control_dt for m in warm])),
        "converged_fraction": st["converged_fraction"],
        "error_before_switch_m": float(errors_arr[switch - 1]),
        "final_error_m": float(errors_arr[-1]),
        "final_speed": float(np.linalg.norm(x[nq:])),
        "saturated_sim_steps": saturated,
        "sim_steps": s.steps * sub,
        "max_abs_tau": float(np.abs(np.array(taus)).max()),
        "wall_time_s": wall,
        "iterations": iters,
        "solve_times_s": [m.wall_time_s for m in mpc.steps],
        "errors_m": errors,
    }
    if croc_rows:
        ct = np.array(croc_rows)
        ours = np.array([m.result.solve_time_s for m in warm])
        out["crocoddyl"] = {
            "solve_time_mean_s": float(ct[:, 0].mean()),
            "iterations_mean": float(ct[:, 1].mean()),
            "same_iterations_fraction": float(np.mean(ct[:, 1] == np.array([m.result.iterations for m in warm]))),
            "max_abs_u0_difference": float(ct[:, 2].max()),
            "time_ratio_pinddp_over_crocoddyl": float(ours.sum() / ct[:, 0].sum()),
            "iterations": [int(i) for i in ct[:, 1]],
            "u0_differences": [float(d) for d in ct[:, 2]],
        }
    return {"measures": out, "qs": np.array(qs), "taus": np.array(taus), "robot": robot,
            "limit": limit}


def report_text(m: dict) -> str:
    T = m["settings"]["horizon"]
    dt = m["control_period_s"]
    lines = [
        f"MPC on panda ({m['settings']['solver']}, T = {T} x {dt * 1e3:.0f} ms, max_iter {m['settings']['max_iter']} "
        f"per solve, th_stop {m['settings']['th_stop']:.0e}), {m['solves']} solves, "
        f"sim {m['settings']['sim_dt'] * 1e3:.0f} ms",
        f"  first (cold) solve: {m['first_solve']['iterations']} iterations, {m['first_solve']['time_s'] * 1e3:.1f} ms",
        f"  warm solves: iterations mean {m['iterations_mean']:.2f}, max {m['iterations_max']}; "
        f"converged {100 * m['converged_fraction']:.1f} %",
        f"  per-solve time mean {m['solve_time_mean_s'] * 1e3:.1f} ms, max {m['solve_time_max_s'] * 1e3:.1f} ms "
        f"vs control period {dt * 1e3:.0f} ms (mean / period = {m['solve_time_mean_s'] / dt:.2f}; "
        f"{100 * m['within_period_fraction']:.0f} % of solves within the period; "
        f"{m['time_per_iteration_mean_s'] * 1e3:.1f} ms per iteration)",
        f"  tcp error before the target jump {m['error_before_switch_m'] * 1e3:.2f} mm, "
        f"final {m['final_error_m'] * 1e3:.2f} mm; final joint speed {m['final_speed']:.3f} rad/s",
        f"  max |tau| {m['max_abs_tau']:.1f} N m, saturated sim steps {m['saturated_sim_steps']} / {m['sim_steps']}; "
        f"wall time {m['wall_time_s']:.1f} s",
    ]
    c = m.get("crocoddyl")
    if c:
        lines.append(f"  Crocoddyl {m['settings']['solver'].upper()} on the same warm starts: {c['solve_time_mean_s'] * 1e3:.2f} ms "
                     f"per solve, iterations mean {c['iterations_mean']:.2f} (same count {100 * c['same_iterations_fraction']:.0f} %), "
                     f"max |u0 - u0_croc| {c['max_abs_u0_difference']:.1e} N m; pinddp / Crocoddyl solver time "
                     f"{c['time_ratio_pinddp_over_crocoddyl']:.1f}x")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    d = Settings()
    # the whole summary paragraph, not its first line
    p = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    p.add_argument("--steps", type=int, default=d.steps, help=f"control steps (default {d.steps})")
    p.add_argument("--horizon", type=int, default=d.horizon, help=f"OCP knots T (default {d.horizon})")
    # the OCP has no constraints, and the Crocoddyl twin has these two
    p.add_argument("--solver", choices=("ddp", "fddp"), default=d.solver)
    p.add_argument("--max-iter", type=int, default=d.max_iter, help="iterations per warm-started solve")
    p.add_argument("--th-stop", type=float, default=d.th_stop, help="stop on expected improvement below this")
    p.add_argument("--crocoddyl", action="store_true",
                   help="also solve each step with Crocoddyl (same warm start and budget) and compare times")
    p.add_argument("--json", metavar="PATH", help="write the measures to this JSON file")
    p.add_argument("--html", metavar="PATH", help="write the simulated motion to this HTML file")
    p.add_argument("--quiet", action="store_true", help="do not print the summary")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.steps < 2:
        print(f"mpc_reach: --steps must be >= 2, got {args.steps}", file=sys.stderr)
        return 2
    s = Settings(steps=args.steps, horizon=args.horizon, solver=args.solver, max_iter=args.max_iter,
                 th_stop=args.th_stop)
    try:
        res = run(s, crocoddyl=args.crocoddyl)
    except pinddp.PinddpError as exc:
        print(f"mpc_reach: {exc}", file=sys.stderr)
        return 2
    m = res["measures"]
    if not args.quiet:
        print(report_text(m))
    if args.json:
        path = pathlib.Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(m, indent=1))
    if args.html:
        from pinddp.viz.html import export_html

        robot = res["robot"]
        summary = {k: m[k] for k in ("iterations_mean", "iterations_max", "solve_time_mean_s",
                                     "solve_time_max_s", "error_before_switch_m", "final_error_m")}
        summary.update(control_period_s=s.control_dt, target_a=str(list(s.target_a)),
                       target_b=str(list(s.target_b)), switch_time_s=(s.steps // 2) * s.control_dt)
        report = {"summary": summary, "q": res["qs"], "tau": res["taus"], "tau_limit": res["limit"],
                  "q_lower": robot.model.lowerPositionLimit, "q_upper": robot.model.upperPositionLimit}
        export_html(args.html, robot.model, robot.visual_model, res["qs"], s.control_dt, target=s.target_b,
                    path_frame=FRAME, report=report, title="pinddp MPC reach (panda)")
    return 0


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING)
    sys.exit(main())
