"""[solver] initial_guess (docs/design.md section 2): the static default is the problem's own
guess bit for bit; the IK warm start stays inside the joint limits and brings the frame to
its target (checked with Pinocchio's forward kinematics); multistart keeps the cheaper
converged of the two solves (solved separately here); the task-file key and its errors."""
from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pinocchio as pin
import pytest

import pinddp
from pinddp.errors import TaskError
from pinddp.multibody.ik import FrameTarget, nearest_turn, reach_states, solve_ik
from pinddp.tasks import load_task, solve_task
from pinddp.tasks.initial_guess import frame_targets, ik_guess, solve_with_guess

ROOT = pathlib.Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("pinddp_sweep_ig", ROOT / "scripts" / "sweep.py")
sweep = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sweep)


def _talos_task(guess=None, T=40):
    """talos_arm reaching the bundled task's frame position (its weights, a shorter horizon)."""
    goal = {"kind": "frame_translation", "frame": "gripper_left_base_link",
            "translation": [0.280222, 0.482318, -0.33751], "weight": 1.0, "terminal_weight": 3000.0}
    doc = {"robot": {"model": "talos_arm", "locked_joints": ["gripper_left_joint"], "q0": "half_sitting"},
           "problem": {"T": T, "dt": 0.01},
           "cost": [goal, {"kind": "state", "weight": 0.1}, {"kind": "control", "weight": 0.01}],
           "solver": {"max_iter": 200, **({} if guess is None else {"initial_guess": guess})}}
    return load_task(doc)


def _fk(model, q, fid) -> pin.SE3:
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return pin.updateFramePlacement(model, data, fid)


def test_static_default_is_the_problem_guess_bit_for_bit():
    task = load_task("double_pendulum")
    assert task.initial_guess == "static"
    res = solve_task(task)
    _, solver = task.build()
    ref = solver.solve()
    assert res.initial_guess == "static" and res.to_json()["initial_guess"] == "static"
    assert res.cost == ref.cost and res.iterations == ref.iterations
    assert np.array_equal(res.xs, ref.xs) and np.array_equal(res.us, ref.us)
    explicit = solve_task(_talos_task("static"))
    default = solve_task(_talos_task())
    assert explicit.cost == default.cost and np.array_equal(explicit.xs, default.xs)


def test_ik_stays_in_limits_and_reaches_the_frame():
    robot = pinddp.load_robot("panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2"])
    m, fid = robot.model, robot.frame_id("panda_hand_tcp")
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    rng = np.random.default_rng(7)
    q0 = robot.configuration("default")
    for _ in range(3):  # reachable targets: placements of random in-limit configurations
        goal = _fk(m, rng.uniform(lo, hi), fid)
        res = solve_ik(m, [FrameTarget(fid, goal.translation, goal.rotation)], q0)
        assert np.all(res.q >= lo) and np.all(res.q <= hi)
        reached = _fk(m, res.q, fid)
        assert np.linalg.norm(reached.translation - goal.translation) < 1e-5
        assert np.linalg.norm(pin.log3(goal.rotation.T @ reached.rotation)) < 1e-5
    # out of reach: the limits hold (some at their bound) and the frame gets closer
    far = np.array([0.0, 0.0, 2.0])
    res = solve_ik(m, [FrameTarget(fid, far)], q0)
    assert np.all(res.q >= lo) and np.all(res.q <= hi)
    start = np.linalg.norm(_fk(m, q0, fid).translation - far)
    assert np.linalg.norm(_fk(m, res.q, fid).translation - far) < start - 0.3
    assert res.error == pytest.approx(np.linalg.norm(_fk(m, res.q, fid).translation - far), rel=1e-9)


def test_nearest_turn_keeps_the_placement_and_the_limits():
    lo, hi = np.full(3, -2 * np.pi), np.full(3, 2 * np.pi)
    q = np.array([5.9, -5.0, 1.0])
    out = nearest_turn(q, np.zeros(3), lo, hi)
    assert np.allclose(np.cos(out), np.cos(q)) and np.allclose(np.sin(out), np.sin(q))
    assert np.all(np.abs(out) <= np.pi)
    # the nearer turn is out of the limits: the angle stays
    assert nearest_turn(np.array([3.0]), np.array([-3.0]), np.array([-3.1]), np.array([3.1]))[0] == 3.0


def test_ik_warm_start_goes_from_x0_to_the_ik_configuration():
    task = _talos_task("ik")
    problem = task.build_problem()
    targets = frame_targets(problem)
    assert len(targets) == 1 and targets[0].rotation is None and targets[0].weight == 1.0
    xs, us, ik = ik_guess(problem)
    m, nq = problem.state.model, problem.state.nq
    assert np.array_equal(xs[0], problem.x0) and np.allclose(xs[-1, :nq], ik.q, atol=1e-12)
    assert np.all(xs[:, :nq] >= m.lowerPositionLimit - 1e-12) and np.all(xs[:, :nq] <= m.upperPositionLimit + 1e-12)
    goal = targets[0]
    reached = _fk(m, ik.q, goal.frame_id)
    assert np.linalg.norm(reached.translation - goal.translation) < 1e-4
    # the velocities are the semi-implicit Euler ones between the knots; at rest at the end
    dt = problem.running_models[0].dt
    for t in (1, 17, problem.T):
        assert np.allclose(xs[t, nq:], pin.difference(m, xs[t - 1, :nq], xs[t, :nq]) / dt, atol=1e-12)
    assert np.linalg.norm(xs[-1, nq:]) < 1e-2 * np.abs(xs[:, nq:]).max()
    # the controls: gravity (RNEA at zero acceleration) along the path
    data = m.createData()
    for t in (0, 20):
        assert np.allclose(us[t], pin.rnea(m, data, xs[t, :nq], xs[t, nq:], np.zeros(m.nv)), atol=1e-9)
    assert reach_states(m, problem.x0, ik.q, [dt] * 3).shape == (4, problem.state.nx)


def test_multistart_keeps_the_cheaper_converged_solve():
    task = _talos_task("multistart")
    problem, solver = task.build()
    static = solver.solve()
    xs, us, _ = ik_guess(problem)
    ik = task.build()[1].solve(xs, us)
    assert static.converged and ik.converged
    res = solve_task(task)
    best, name = (static, "static") if static.cost <= ik.cost else (ik, "ik")
    assert res.initial_guess == name and res.to_json()["initial_guess"] == name
    assert res.cost == pytest.approx(best.cost, rel=1e-12) and np.allclose(res.xs, best.xs, rtol=0, atol=1e-12)
    assert res.cost <= min(static.cost, ik.cost) * (1 + 1e-12)
    assert solve_task(_talos_task("ik")).cost == pytest.approx(ik.cost, rel=1e-12)


def test_multistart_escapes_the_wound_wrist():
    """The sweep's bad local minimum, talos_arm target 7 (seed 1): from the static guess
    FDDP converges with the wrist wound more than three turns (q = 21.4 rad, limits +-1.4)
    at cost 34.3; multistart's IK start reaches the target inside the limits at a
    twentieth of it (1.63)."""
    r = sweep.Reacher("talos_arm")
    rng = np.random.default_rng(sweep.SEEDS["talos_arm"])
    for _ in range(8):
        q = r.random_configuration(rng)
    target = r.placement(q)
    static, _, _ = r.solve(target, "static")
    best, err, winner = r.solve(target, "multistart")
    m = r.model
    wound = (static.xs[-1, : m.nq] - static.xs[0, : m.nq]) / (2 * np.pi)
    assert static.converged and np.abs(wound).max() > 3.0
    assert best.converged and winner == "ik" and err < sweep.TOLERANCE
    assert best.cost < 0.1 * static.cost
    qs = best.xs[:, : m.nq]
    assert np.all(qs >= m.lowerPositionLimit - 0.05) and np.all(qs <= m.upperPositionLimit + 0.05)


def test_task_file_key_and_errors():
    with pytest.raises(TaskError, match=r"\[solver\]\.initial_guess: unknown value 'warm'.*static.*ik.*multistart"):
        _talos_task("warm")
    doc = {"robot": {"model": "double_pendulum"}, "problem": {"T": 10, "dt": 0.01},
           "cost": [{"kind": "state", "weight": 1.0, "terminal_weight": 10.0}], "solver": {"initial_guess": "ik"}}
    with pytest.raises(TaskError, match=r"initial_guess = \"ik\" needs a frame target at the terminal knot"):
        solve_task(load_task(doc))
    with pytest.raises(TaskError, match=r"unknown initial guess 'both'; allowed: static, ik, multistart"):
        problem, solver = load_task(doc).build()
        solve_with_guess(solver, problem, "both")
    # --init (xs, us given) overrides the task's guess
    task = _talos_task("multistart", T=20)
    _, solver = task.build()
    first = solver.solve()
    again = solve_task(task, xs=first.xs, us=first.us)
    assert again.initial_guess == "init"
