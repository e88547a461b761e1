"""The Augmented Lagrangian loop: constrained solutions checked outside the solver
(violations recomputed from the returned trajectory with Pinocchio / coal), against
mim_solvers' SolverCSQP on the same problem (bench extra), KKT reports, infeasible cases."""
import dataclasses
import importlib.util
import json
import pathlib
import threading
import time
import tomllib

import numpy as np
import pinocchio as pin
import pytest

from pinddp import (FDDP, ActionModel, ControlResidual, CostSum, ForwardDynamics, FrameTranslationResidual,
                    InverseDynamics, ShootingProblem, StateMultibody, StateResidual, load_robot)
from pinddp.bench import oracle
from pinddp.core.constraints import ResidualEquality
from pinddp.errors import InputError, SolverError
from pinddp.multibody.collision import Obstacle
from pinddp.multibody.limits import JointPositionLimits, JointVelocityLimits, TorqueLimits
from pinddp.multibody.obstacles import FrameSpheresObstacle
from pinddp.tasks.loader import load_task, solve_task
from pinddp.solvers import SOLVERS, STATUSES, SolverOptions, SolverResult
from pinddp.solvers.al import AugmentedLagrangian
from pinddp.solvers.penalty import PenaltyState

LOCK = ["panda_finger_joint1", "panda_finger_joint2"]
TARGET = np.array([0.8, 0.0, 0.3])  # far forward: the unconstrained optimum overextends joint 4


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda", locked_joints=LOCK)


def reach_problem(robot, target, running=(), terminal=(), T=100, dt=0.01, dynamics="forward"):
    """Reaching as in docs/design.md section 2: frame translation (1 / 1000 terminal), state 0.1, control 0.1
    (0.01 on the accelerations of inverse dynamics)."""
    state = StateMultibody(robot.model)
    dyn = ForwardDynamics(state) if dynamics == "forward" else InverseDynamics(state)
    x0 = np.concatenate([robot.q0, np.zeros(robot.model.nv)])
    fid = robot.frame_id("panda_hand_tcp")
    run, term = CostSum(state, dyn.nu), CostSum(state, dyn.nu)
    run.add("goal", FrameTranslationResidual(state, dyn.nu, fid, target), 1.0)
    term.add("goal", FrameTranslationResidual(state, dyn.nu, fid, target), 1000.0)
    run.add("state", StateResidual(state, dyn.nu, x0), 0.1)
    term.add("state", StateResidual(state, dyn.nu, x0), 0.1)
    run.add("control", ControlResidual(state, dyn.nu), 0.1 if dynamics == "forward" else 0.01)
    rm = ActionModel(dyn, run, dt, constraints=[c(state, dyn) for c in running])
    tm = ActionModel(dyn, term, terminal=True, constraints=[c(state, dyn) for c in terminal])
    return ShootingProblem(x0, rm, tm, T)


def limits(state, dyn):
    return JointPositionLimits(state, dyn.nu)


def position_violation(model, xs):
    """Recomputed from the trajectory: largest excursion beyond the URDF position limits."""
    q = xs[:, : model.nq]
    return max(0.0, float(np.max(model.lowerPositionLimit - q)), float(np.max(q - model.upperPositionLimit)))


@pytest.fixture(scope="module")
def joint_limit_solution(panda):
    free = FDDP(reach_problem(panda, TARGET), max_iter=200).solve()
    problem = reach_problem(panda, TARGET, [limits], [limits])
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=400).solve()
    return free, problem, res


def test_unconstrained_optimum_leaves_the_limits(panda, joint_limit_solution):
    free, _, _ = joint_limit_solution
    assert free.converged
    assert position_violation(panda.model, free.xs) > 0.1  # the test is not vacuous


def test_joint_limits_hold_and_kkt(panda, joint_limit_solution):
    free, problem, res = joint_limit_solution
    assert res.converged and res.status == "converged", res.message
    assert position_violation(panda.model, res.xs) <= 1e-6
    assert res.max_violation <= 1e-6
    assert res.max_gap <= 1e-9
    # cost: the Section-1 cost of the returned trajectory, without penalties, not below the free optimum
    clean = problem.create_data()
    assert np.isclose(problem.calc(clean, res.xs, res.us), res.cost, rtol=1e-12)
    assert res.cost >= free.cost - 1e-9
    # the models are not changed by a solve: the penalty lived in the solver's own data
    assert all(not hasattr(m, "penalties") for m in (problem.running_models[0], problem.terminal_model))
    fresh = problem.create_data()
    assert fresh.terminal.penalty is None and all(d.penalty is None for _, _, _, d in fresh.segments)
    # one result type, one statuses list
    assert type(res) is SolverResult and res.status in STATUSES and res.solver == "al-fddp"
    # history: inner iterations summed, tagged by round
    assert res.iterations == len(res.history) and res.al_rounds == len(res.kkt["rounds"]) >= 2
    assert [h["al_round"] for h in res.history] == sorted(h["al_round"] for h in res.history)
    assert all("max_violation" in h and np.isfinite(h["cost"]) for h in res.history)
    # KKT: multipliers >= 0, complementarity, stationarity of the Lagrangian
    lam = res.multipliers["joint_position_limits"]
    assert lam.shape == (problem.T + 1, 14) and np.all(lam >= 0) and lam.max() > 0
    fin = res.kkt["final"]
    assert fin["dual_feasible"] and fin["complementarity"] < 1e-5 and fin["stationarity"] < 1e-4
    # complementarity recomputed: lambda only where the bound is (nearly) active
    c = problem.running_models[0].constraints[0]
    q = res.xs[:, :7]
    g = np.hstack([q[:, c.rows[c.sign > 0]] + c.offset[c.sign > 0], -q[:, c.rows[c.sign < 0]] + c.offset[c.sign < 0]])
    assert np.abs(lam * g).max() < 1e-5


def test_warm_start_from_a_solution_and_its_multipliers(panda, joint_limit_solution):
    """From a converged solution and its multipliers the AL converges again at once (a
    round at the final tolerance); from the solution alone it restarts its multipliers
    and takes rounds. Multipliers that do not fit the problem are one clear error."""
    _, problem, res = joint_limit_solution
    al = AugmentedLagrangian(problem, inner="fddp", max_iter=400)
    warm = al.solve(res.xs, res.us, multipliers=res.multipliers)
    assert warm.converged and warm.al_rounds == 1, warm.message
    assert abs(warm.cost - res.cost) <= 1e-7 * abs(res.cost) and warm.max_violation <= 1e-6
    np.testing.assert_allclose(warm.multipliers["joint_position_limits"], res.multipliers["joint_position_limits"],
                               rtol=0, atol=1e-4 * res.multipliers["joint_position_limits"].max())
    cold = al.solve(res.xs, res.us)  # (31 iterations in 8 rounds against 5 in 1, measured)
    assert cold.converged and cold.iterations >= 4 * warm.iterations and cold.al_rounds > 1
    lam = res.multipliers["joint_position_limits"]
    for bad, expected in (({"joint_limits": lam}, "no constraint 'joint_limits'"),
                          ({"joint_position_limits": lam[:-1]}, r"shape \(T\+1, nc\) = \(101, 14\)"),
                          ({"joint_position_limits": -lam - 1.0}, "must be >= 0"),
                          ({"joint_position_limits": np.full_like(lam, np.nan)}, "non-finite")):
        with pytest.raises(InputError, match=expected):
            al.solve(res.xs, res.us, multipliers=bad)


def test_ddp_inner_reaches_the_same_constrained_optimum(panda, joint_limit_solution):
    _, _, ref = joint_limit_solution
    problem = reach_problem(panda, TARGET, [limits], [limits])
    res = AugmentedLagrangian(problem, inner="ddp", max_iter=400).solve()
    assert res.converged, res.message
    assert position_violation(panda.model, res.xs) <= 1e-6
    assert abs(res.cost - ref.cost) <= 1e-6 * ref.cost


def test_joint_limits_vs_csqp(panda, joint_limit_solution):
    """mim_solvers SolverCSQP (defaults) on the same problem and guess: our cost is no
    worse by more than 1e-3 relative; time-to-solution ratio printed (same run)."""
    pytest.importorskip("crocoddyl")
    pytest.importorskip("mim_solvers")
    import mim_solvers

    _, problem, _ = joint_limit_solution
    model = panda.model
    x0 = problem.x0
    costs = [dict(kind="frame_translation", frame="panda_hand_tcp", translation=TARGET, weight=1.0, terminal_weight=1000.0),
             dict(kind="state", weight=0.1, terminal_weight=0.1), dict(kind="control", weight=0.1)]
    xs0, us0 = problem.initial_guess()
    # pinddp, timed in this run
    t = time.perf_counter()
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=400).solve()
    t_pinddp = time.perf_counter() - t
    # CSQP: the oracle's problem, our own solver instance to time each iteration
    built = oracle.solve_csqp_joint_limits(model, x0, problem.T, 0.01, costs, max_iter=0,
                                           init_xs=list(xs0), init_us=list(us0))
    csqp = mim_solvers.SolverCSQP(built["problem"])
    trace = []

    class Trace(mim_solvers.CallbackAbstract):
        def __init__(self):
            mim_solvers.CallbackAbstract.__init__(self)

        def __call__(self, solver, *_):  # mim_solvers passes (solver, verbosity)
            trace.append((time.perf_counter(), float(solver.cost), position_violation(model, np.array(solver.xs))))

    csqp.setCallbacks([Trace()])
    t = time.perf_counter()
    csqp.solve(list(xs0), list(us0), 80, False)
    t_csqp = time.perf_counter() - t
    xs_c, us_c = np.array(csqp.xs), np.array(csqp.us)
    cost_c, _ = oracle.problem_calc(built["problem"], xs_c, us_c)
    viol_c = position_violation(model, xs_c)
    assert res.converged and position_violation(model, res.xs) <= 1e-6
    assert res.cost <= cost_c * (1 + 1e-3), (res.cost, cost_c)
    # the two optima agree (CSQP's KKT measure stalls near 3e-6, above its 1e-6 tolerance)
    assert abs(res.cost - cost_c) <= 1e-3 * cost_c
    # time to solution: CSQP's first iterate as feasible (1e-6 rad) and as good (1e-6 relative) as ours
    match = [tt - t for tt, c, v in trace if v <= 1e-6 and c <= res.cost * (1 + 1e-6)]
    t_match = match[0] if match else float("nan")
    print(f"\npinddp AL+FDDP: cost {res.cost:.10f}, {res.iterations} inner its, {res.al_rounds} rounds, {t_pinddp:.3f} s; "
          f"CSQP: cost {cost_c:.10f}, violation {viol_c:.1e}, KKT {csqp.KKT:.1e}, 80 its {t_csqp:.3f} s, "
          f"matches our solution after {t_match:.3f} s; time-to-solution ratio pinddp/CSQP = {t_pinddp / t_match:.2f}")


def test_terminal_equality(panda):
    """A terminal frame translation equality ends within 1e-6 m (recomputed with Pinocchio)."""
    goal = np.array([0.45, 0.25, 0.35])

    def eq(state, dyn):
        return ResidualEquality(FrameTranslationResidual(state, dyn.nu, panda.frame_id("panda_hand_tcp"), goal),
                                name="reach")

    problem = reach_problem(panda, TARGET, (), [eq])  # the cost pulls elsewhere
    problem.terminal_model.costs.set_weight("goal", 1.0)
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=300).solve()
    assert res.converged, res.message
    d = panda.model.createData()
    pin.framesForwardKinematics(panda.model, d, res.xs[-1, :7])
    err = np.linalg.norm(d.oMf[panda.frame_id("panda_hand_tcp")].translation - goal)
    assert err <= 1e-6
    gam = res.multipliers["reach"]
    assert gam.shape == (problem.T + 1, 3) and np.all(gam[:-1] == 0) and np.abs(gam[-1]).max() > 0


def test_unreachable_equality_is_infeasible_in_bounded_time(panda):
    goal = np.array([2.0, 0.0, 0.5])  # 2 m away: beyond the arm's reach

    def eq(state, dyn):
        return ResidualEquality(FrameTranslationResidual(state, dyn.nu, panda.frame_id("panda_hand_tcp"), goal))

    problem = reach_problem(panda, TARGET, (), [eq], T=40)
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=150).solve()  # bounded by max_iter, not a clock
    assert not res.converged and res.status in ("infeasible", "max_iter")
    assert res.iterations <= 150
    assert np.isfinite(res.xs).all() and np.isfinite(res.us).all() and np.isfinite(res.cost)
    assert res.max_violation > 0.5


def test_inconsistent_limits_are_infeasible(panda):
    """q0 violates the limits at knot 0 (fixed): no trajectory can satisfy them."""
    lo = np.array(panda.model.lowerPositionLimit)
    lo[3] = panda.q0[3] + 0.3

    def tight(state, dyn):
        return JointPositionLimits(state, dyn.nu, lower=lo)

    problem = reach_problem(panda, TARGET, [tight], [tight], T=30)
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=200, mu_max=1e5).solve()
    assert not res.converged and res.status in ("infeasible", "max_iter")
    assert abs(res.max_violation - 0.3) < 1e-6  # the best trajectory keeps only the unavoidable violation
    assert np.isfinite(res.xs).all() and np.isfinite(res.cost)


# -- obstacles --------------------------------------------------------------------------------
DATA = pathlib.Path(__file__).resolve().parent / "data"


def signed_distances(robot, xs, obstacle):
    """(T+1, n_geometries) signed distances robot primitive <-> obstacle, recomputed with
    Pinocchio's collision pairs (pin.computeDistances -> coal), independent of pinddp."""
    import coal

    m = robot.model
    gm = robot.collision_model.copy()
    shape = obstacle["shape"]
    geom = {"sphere": lambda: coal.Sphere(obstacle["radius"]),
            "box": lambda: coal.Box(*obstacle["size"]),
            "capsule": lambda: coal.Capsule(obstacle["radius"], obstacle["length"])}[shape]()
    R = np.asarray(obstacle.get("rotation", np.eye(3)), float)
    ob = pin.GeometryObject("obstacle", 0, 0, pin.SE3(R, np.asarray(obstacle["center"], float)), geom)
    oid = gm.addGeometryObject(ob)
    n = oid
    for k in range(n):
        gm.addCollisionPair(pin.CollisionPair(k, oid))
    d, gd = m.createData(), pin.GeometryData(gm)
    out = np.zeros((xs.shape[0], n))
    for t, q in enumerate(xs[:, : m.nq]):
        pin.computeDistances(m, d, gm, gd, q)
        out[t] = [gd.distanceResults[k].min_distance for k in range(n)]
    return out


def tcp_error(robot, x, target):
    d = robot.model.createData()
    pin.framesForwardKinematics(robot.model, d, x[: robot.model.nq])
    return float(np.linalg.norm(d.oMf[robot.frame_id("panda_hand_tcp")].translation - target))


def test_sphere_obstacle_is_avoided_and_target_reached():
    doc = tomllib.loads((DATA / "constrained_obstacle.toml").read_text())
    obstacle = doc["constraint"][0]
    free_doc = {k: v for k, v in doc.items() if k != "constraint"}
    free = solve_task(free_doc)
    task = load_task(DATA / "constrained_obstacle.toml")
    res = solve_task(task)
    robot = task.robot
    target = np.array(doc["cost"][0]["translation"])
    d_free = signed_distances(robot, free.xs, obstacle)
    assert d_free.min() < -0.05  # the unconstrained optimum passes through the sphere
    assert d_free[0].min() > 0.05 and d_free[-1].min() > 0.05  # start and goal are clear
    assert res.converged, res.message
    d = signed_distances(robot, res.xs, obstacle)
    assert d.min() >= -1e-6, d.min()
    assert res.max_violation <= 1e-6 and res.max_gap <= 1e-9
    # still reaches its target, as closely as the unconstrained optimum does (within 1 mm)
    assert tcp_error(robot, res.xs[-1], target) <= tcp_error(robot, free.xs[-1], target) + 1e-3
    assert tcp_error(robot, res.xs[-1], target) < 5e-3
    lam = res.multipliers["obstacle"]
    assert lam.shape == (101, len(robot.collision_model.geometryObjects)) and lam.max() > 0 and lam.min() >= 0


def test_example_constrained_html(tmp_path):
    path = pathlib.Path(__file__).resolve().parents[1] / "examples" / "constrained_html.py"
    spec = importlib.util.spec_from_file_location("constrained_html", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    html, js = tmp_path / "c.html", tmp_path / "c.json"
    assert mod.main(["--html", str(html), "--json", str(js), "--quiet"]) == 0
    doc = json.loads(js.read_text())
    assert doc["converged"] and doc["max_violation"] <= 1e-6
    robot = load_robot("panda_collision", locked_joints=LOCK)
    xs = np.array(doc["xs"])
    assert xs.shape == (101, 14)
    assert signed_distances(robot, xs, mod.OBSTACLE).min() >= -1e-6  # recomputed from the saved trajectory
    assert position_violation(robot.model, xs) <= 1e-6
    assert html.stat().st_size > 10_000 and b"<html" in html.read_bytes()[:2000].lower()


# -- torque and velocity limits ---------------------------------------------------------------
def _generic_problem(robot, dynamics, running=(), terminal=(), T=50, target=(0.5, 0.3, 0.4)):
    return reach_problem(robot, target, running, terminal, T=T, dynamics=dynamics)


def _rnea(model, xs, us):
    d = model.createData()
    return np.array([pin.rnea(model, d, x[: model.nq], x[model.nq :], u) for x, u in zip(xs[:-1], us)])


@pytest.mark.parametrize("dynamics", ["forward", "inverse"])
def test_torque_limits(panda, dynamics):
    """Limits at 70 % of the unconstrained peak torques (above gravity): the constrained
    torques (u, or RNEA recomputed from the trajectory for inverse dynamics) stay inside."""
    m = panda.model
    free = FDDP(_generic_problem(panda, dynamics), max_iter=200).solve()
    tau_free = free.us if dynamics == "forward" else _rnea(m, free.xs, free.us)
    g = pin.computeGeneralizedGravity(m, m.createData(), panda.q0)
    lim = np.maximum(0.7 * np.abs(tau_free).max(0), np.abs(g) + 1.0)
    assert np.any(np.abs(tau_free) > lim + 0.1)  # not vacuous
    problem = _generic_problem(panda, dynamics, [lambda s, d: TorqueLimits(s, d, -lim, lim)])
    # mu is in 1 / (N m)^2 here: a softer start than the default suits torques (fewer inner iterations)
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=400, mu_init=1.0).solve()
    assert res.converged, res.message
    tau = res.us if dynamics == "forward" else _rnea(m, res.xs, res.us)
    assert (np.abs(tau) - lim).max() <= 1e-6
    assert res.max_violation <= 1e-6


def test_velocity_limits(panda):
    free = FDDP(_generic_problem(panda, "forward"), max_iter=200).solve()
    vl = 0.6 * np.abs(free.xs[:, 7:]).max(0)
    make = lambda s, d: JointVelocityLimits(s, d.nu, -vl, vl)
    problem = _generic_problem(panda, "forward", [make], [make])
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=400).solve()
    assert res.converged, res.message
    assert (np.abs(res.xs[:, 7:]) - vl).max() <= 1e-6


def test_target_inside_obstacle_is_infeasible():
    """A terminal equality that puts the hand at an obstacle's centre cannot hold with the
    hand's collision spheres kept outside: the solve ends non-converged, finite, in budget."""
    robot = dataclasses.replace(load_robot("panda_collision", locked_joints=LOCK),  # a shared, frozen Robot
                                q0=np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]))
    centre = np.array([0.45, 0.1, 0.45])
    ob = Obstacle("sphere", centre, radius=0.05)
    hand = robot.frame_id("panda_hand_tcp")

    def eq(state, dyn):
        return ResidualEquality(FrameTranslationResidual(state, dyn.nu, hand, centre), name="reach")

    def avoid(state, dyn):
        return FrameSpheresObstacle(state, dyn.nu, [(hand, 0.02, np.zeros(3))], ob)

    problem = reach_problem(robot, centre, [avoid], [avoid, eq], T=30)
    res = AugmentedLagrangian(problem, inner="fddp", max_iter=200, mu_max=1e6).solve()  # bounded by max_iter
    assert not res.converged and res.status in ("infeasible", "max_iter"), res.status
    assert res.iterations <= 200 and np.isfinite(res.xs).all() and np.isfinite(res.cost)
    assert res.max_violation > 1e-3
    assert all(np.isfinite(h["cost"]) and np.isfinite(h["max_violation"]) for h in res.history)


# -- the penalty installed in a solver's data -------------------------------------------------
def _penalised_problem():
    robot = load_robot("panda", locked_joints=LOCK)
    state = StateMultibody(robot.model)
    dyn = InverseDynamics(state)
    hand = robot.frame_id("panda_hand_tcp")
    ob = Obstacle("sphere", [0.35, 0.0, 0.45], radius=0.1)
    x0 = np.concatenate([robot.q0, np.zeros(7)])
    run, term = CostSum(state, dyn.nu), CostSum(state, dyn.nu)
    run.add("control", ControlResidual(state, dyn.nu), 0.01)
    term.add("state", StateResidual(state, dyn.nu, x0), 0.1)
    rc = [JointPositionLimits(state, dyn.nu, upper=robot.q0 + 0.01), TorqueLimits(state, dyn, -np.full(7, 5.0), np.full(7, 5.0)),
          FrameSpheresObstacle(state, dyn.nu, [(hand, 0.05, np.zeros(3))], ob)]
    tc = [ResidualEquality(FrameTranslationResidual(state, dyn.nu, hand, [0.4, 0.2, 0.4]))]
    rm = ActionModel(dyn, run, 0.01, constraints=rc)
    tm = ActionModel(dyn, term, terminal=True, constraints=tc)
    problem = ShootingProblem(x0, rm, tm, 5)
    rng = np.random.default_rng(0)
    penalty = PenaltyState(problem)  # what an AL solve holds: multipliers and weights
    for m in (rm, tm):
        penalty.mu[id(m)][:] = rng.uniform(1.0, 5.0, len(m.constraints))
    for lam in penalty.lam[id(rm)]:
        lam[:] = rng.uniform(0.0, 2.0, lam.shape)
    for lam in penalty.lam[id(tm)]:
        lam[:] = rng.uniform(-1.0, 1.0, lam.shape)
    data = problem.create_data()
    penalty.install(data)
    us = 0.5 * rng.standard_normal((5, 7))
    xs = problem.rollout(us)
    return problem, penalty, data, xs, us


def test_penalty_forward_pass_path_equals_calc():
    """The forward pass evaluates knot by knot (step, then costs_after_steps): the penalty
    must see the same torques/frames there as in calc (inverse-dynamics torque limits)."""
    problem, penalty, data, xs, us = _penalised_problem()
    c1 = problem.calc(data, xs, us)
    parts = data.cost.copy()
    data2 = problem.create_data()
    penalty.install(data2)  # the same multipliers and weights
    for t in range(problem.T):
        problem.step(data2, xs, us, t)
    c2 = problem.costs_after_steps(data2, xs, us)
    assert abs(c1 - c2) <= 1e-12 * abs(c1)
    np.testing.assert_allclose(data2.cost, parts, rtol=1e-12)
    assert data.segments[0][3].penalty.value.max() > 0  # the penalty is active somewhere
    plain = problem.create_data()
    assert problem.calc(plain, xs, us) < c1  # and only in the data it was installed in


def test_penalty_gradient_matches_finite_differences():
    """Lx, Lu of cost + penalty against central differences of the knot costs (through
    state.integrate); the Hessians are Gauss-Newton, checked for symmetry and PSD."""
    problem, _, data, xs, us = _penalised_problem()
    problem.calc_diff(data, xs, us)
    st, eps = problem.state, 1e-6
    Lx, Lu = data.Lx.copy(), data.Lu.copy()

    def knot_costs(X, U):
        problem.calc(data, X, U)
        return data.cost.copy()

    for i in range(st.ndx):
        e = np.zeros(st.ndx)
        e[i] = eps
        fd = (knot_costs(st.integrate(xs, np.tile(e, (6, 1))), us) - knot_costs(st.integrate(xs, np.tile(-e, (6, 1))), us)) / (2 * eps)
        np.testing.assert_allclose(Lx[:, i], fd, rtol=1e-5, atol=1e-6)
    for i in range(problem.nu):
        up, um = us.copy(), us.copy()
        up[:, i] += eps
        um[:, i] -= eps
        fd = (knot_costs(xs, up) - knot_costs(xs, um))[:-1] / (2 * eps)
        np.testing.assert_allclose(Lu[:, i], fd, rtol=1e-5, atol=1e-6)
    H = np.concatenate([np.concatenate([data.Lxx[:-1], data.Lxu], 2),
                        np.concatenate([data.Lxu.transpose(0, 2, 1), data.Luu], 2)], 1)
    np.testing.assert_allclose(H, H.transpose(0, 2, 1), rtol=0, atol=1e-12 * max(1.0, np.abs(H).max()))
    assert np.linalg.eigvalsh(H).min() > -1e-8


# -- task files, options ------------------------------------------------------------------------
def test_task_file_terminal_equality_and_torque_limits():
    """tests/data/constrained_terminal.toml through the task API (what `pinddp solve` runs)."""
    task = load_task(DATA / "constrained_terminal.toml")
    res = solve_task(task)
    assert res.converged and res.solver == "al-fddp", res.message
    robot = task.robot
    assert tcp_error(robot, res.xs[-1], np.array([0.45, 0.25, 0.35])) <= 1e-6
    assert (np.abs(res.us) - robot.model.effortLimit).max() <= 1e-6
    doc = res.to_json()
    assert doc["max_violation"] <= 1e-6 and doc["iterations"] == len(doc["history"])
    assert {"al_round", "max_violation"} <= set(doc["history"][-1])


def test_without_constraints_it_is_the_inner_solver(panda):
    p1, p2 = reach_problem(panda, TARGET), reach_problem(panda, TARGET)
    ref = FDDP(p1, max_iter=100).solve()
    res = AugmentedLagrangian(p2, inner="fddp", max_iter=100).solve()
    assert res.converged and res.al_rounds == 1 and res.max_violation == 0.0 and res.multipliers == {}
    assert res.iterations == ref.iterations
    np.testing.assert_allclose(res.xs, ref.xs, atol=1e-12 * max(1.0, np.abs(ref.xs).max()))
    assert res.cost == pytest.approx(ref.cost, rel=1e-14)


def _same(a, b):
    return a.cost == b.cost and a.iterations == b.iterations and np.array_equal(a.us, b.us)


def test_a_solve_changes_no_model(panda):
    """An unconstrained FDDP solve of the same problem object, run in the middle of an AL
    solve (from its callback, between inner iterations), is the FDDP solve run alone; and
    the AL solve is unchanged by it."""
    problem = reach_problem(panda, TARGET, [limits], [limits], T=30)
    alone = FDDP(problem, max_iter=100).solve()
    al_alone = AugmentedLagrangian(problem, max_iter=200).solve()
    during = []

    def interleave(solver, record):
        if record["round_iter"] == 2:
            during.append(FDDP(problem, max_iter=100).solve())

    res = AugmentedLagrangian(problem, callbacks=[interleave], max_iter=200).solve()
    assert len(during) == res.al_rounds >= 2  # iteration 2 of every round
    assert all(_same(d, alone) for d in during)
    assert _same(res, al_alone) and res.converged


def test_concurrent_solves_of_one_problem(panda):
    """Two threads solving the same problem object, one with the AL and one with FDDP,
    get the results of the solves run one after the other."""
    problem = reach_problem(panda, TARGET, [limits], [limits], T=30)
    ref_al = AugmentedLagrangian(problem, max_iter=200).solve()
    ref_fddp = FDDP(problem, max_iter=100).solve()
    out = {}
    jobs = {"al": lambda: AugmentedLagrangian(problem, max_iter=200).solve(),
            "fddp": lambda: [FDDP(problem, max_iter=100).solve() for _ in range(3)]}
    threads = [threading.Thread(target=lambda k=k: out.__setitem__(k, jobs[k]())) for k in jobs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert _same(out["al"], ref_al)
    assert all(_same(r, ref_fddp) for r in out["fddp"])


def test_the_al_is_a_registered_solver(panda):
    """SOLVERS["al"] is called like the other solvers (problem, options, callbacks, **kw)."""
    problem = reach_problem(panda, TARGET, [limits], [limits], T=30)
    seen = []
    res = SOLVERS["al"](problem, SolverOptions(max_iter=200), [lambda s, rec: seen.append(rec)], inner="ddp").solve()
    assert res.converged and res.solver == "al-ddp" and len(seen) == res.iterations
    plain = SOLVERS["fddp"](reach_problem(panda, TARGET, T=30), SolverOptions(max_iter=100)).solve()
    assert (plain.max_violation, plain.al_rounds, plain.multipliers, plain.kkt) == (0.0, 0, {}, {})


def test_options_are_checked(panda):
    problem = reach_problem(panda, TARGET, [limits], [limits], T=5)
    with pytest.raises(SolverError, match="unknown inner solver 'sqp'"):
        AugmentedLagrangian(problem, inner="sqp")
    with pytest.raises(InputError, match="unknown option 'mu'"):
        AugmentedLagrangian(problem, inner="fddp", mu=3.0)
    with pytest.raises(InputError, match="mu_max must be >= mu_init"):
        AugmentedLagrangian(problem, inner="fddp", mu_init=10.0, mu_max=1.0)
    with pytest.raises(SolverError, match="second_order"):
        AugmentedLagrangian(problem, inner="fddp", second_order=True)
    res = AugmentedLagrangian(problem, inner="fddp").solve(max_iter=0)
    assert res.status == "max_iter" and res.iterations == 0 and not res.converged


@pytest.mark.parametrize("obstacle", [
    {"kind": "obstacle", "shape": "box", "center": [0.15, 0.02, 1.0], "size": [0.1, 0.1, 0.1]},
    {"kind": "obstacle", "shape": "capsule", "center": [0.15, 0.02, 1.0], "radius": 0.04, "length": 0.15,
     "rotation": [[1, 0, 0], [0, 0, -1], [0, 1, 0]]},
], ids=["box", "capsule"])
def test_box_and_capsule_obstacles(obstacle):
    """The same task with a box (capsules against it go through coal in the loop) or a
    horizontal capsule: clearance recomputed with Pinocchio's collision pairs."""
    doc = tomllib.loads((DATA / "constrained_obstacle.toml").read_text())
    doc["constraint"] = [obstacle]
    res = solve_task(doc)
    assert res.converged, res.message
    assert signed_distances(load_task(doc).robot, res.xs, obstacle).min() >= -1e-6
