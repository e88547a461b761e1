"""MPC: x0 update, shifted warm start, feedback policy, references, and the reaching example."""
from __future__ import annotations

import importlib.util
import json
import pathlib
import sys

import numpy as np
import pytest

import pinddp
from pinddp.bench import oracle
from pinddp.control.mpc import MPC
from pinddp.errors import InputError
from pinddp.multibody.limits import JointPositionLimits

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "mpc_reach.py"


def _example():
    spec = importlib.util.spec_from_file_location("mpc_reach", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def ex():
    return _example()


@pytest.fixture(scope="module")
def robot(ex):
    return pinddp.load_robot("panda", locked_joints=ex.LOCKED)


def _problem(ex, robot, T=20):
    return ex.build_problem(robot, ex.Settings(horizon=T))


def test_solve_sets_x0_and_starts_from_the_measured_state(ex, robot):
    problem, x0 = _problem(ex, robot)
    mpc = MPC(problem, "fddp", max_iter=3, th_stop=1e-8)
    mpc.solve(x0)
    x = x0.copy()
    x[:7] += 0.05
    x[7:] = 0.3
    mpc.solve(x)
    assert np.array_equal(problem.x0, x)
    r = mpc.result
    # a full FDDP step closes every gap, the first one (x0 (-) xs[0]) included
    assert r.max_gap <= 1e-12 * max(1.0, np.abs(r.xs).max())
    assert np.allclose(r.xs[0], x, atol=1e-12)
    # and xs is the rollout of us from the new x0
    assert np.allclose(problem.rollout(r.us), r.xs, atol=1e-10)


def test_warm_start_is_the_shifted_solution(ex, robot):
    problem, x0 = _problem(ex, robot)
    mpc = MPC(problem, "fddp", max_iter=3)
    mpc.solve(x0)
    prev = mpc.result
    x = prev.xs[1] + 1e-3
    xs, us = mpc.warm_start(x)
    assert np.array_equal(xs[1:-1], prev.xs[2:]) and np.array_equal(xs[-1], prev.xs[-1])
    assert np.array_equal(xs[0], x)
    assert np.array_equal(us[:-1], prev.us[1:]) and np.array_equal(us[-1], prev.us[-1])


def test_warm_started_solve_reaches_the_cold_optimum(ex, robot):
    """Warm starting changes the path, not the answer: same optimum as a cold FDDP solve."""
    problem, x0 = _problem(ex, robot)
    mpc = MPC(problem, "fddp", max_iter=3, th_stop=1e-6)
    pol = mpc.solve(x0)
    x = problem.rollout(mpc.result.us)[1]  # where the plant is one knot later
    mpc.solver.options.th_stop = 1e-12  # a tight tolerance for this one solve
    mpc.solve(x, max_iter=100)
    warm = mpc.result
    assert warm.converged
    cold = pinddp.FDDP(problem, max_iter=200, th_stop=1e-12).solve()
    assert cold.converged
    assert abs(warm.cost - cold.cost) <= 1e-8 * cold.cost
    assert np.allclose(warm.us, cold.us, atol=1e-4)
    assert pol.u0.shape == (7,)


def test_policy_gain_matches_the_sensitivity_of_the_optimal_control(ex, robot):
    """K[0] against central differences of the converged u0*(x0): equal up to the
    Gauss-Newton approximation of the Hessians (measured 16 % on this problem); a sign or
    transposition error in K would give > 100 %."""
    problem, x0 = _problem(ex, robot)

    def optimal(x):
        mpc = MPC(problem, "fddp", first_max_iter=200, th_stop=1e-14)
        pol = mpc.solve(x)
        assert mpc.result.converged
        return pol

    pol = optimal(x0)
    e = np.random.default_rng(0).standard_normal(problem.state.ndx)
    eps = 1e-4
    fd = (optimal(x0 + eps * e).u0 - optimal(x0 - eps * e).u0) / (2 * eps)
    # the policy is affine in x with slope K[0]
    assert np.allclose(pol(x0 + eps * e) - pol(x0), eps * pol.K[0] @ e, atol=1e-12)
    rel = np.linalg.norm(pol.K[0] @ e - fd) / np.linalg.norm(fd)
    assert rel < 0.3


def test_set_reference_changes_running_and_terminal_terms(ex, robot):
    problem, x0 = _problem(ex, robot)
    mpc = MPC(problem)
    assert len(mpc.cost_sums()) == 2
    p = np.array([0.3, -0.1, 0.7])
    assert mpc.set_reference("goal", "translation", p) == 2
    assert np.array_equal(problem.running_models[0].costs["goal"].residual.translation, p)
    assert np.array_equal(problem.terminal_model.costs["goal"].residual.translation, p)
    with pytest.raises(InputError, match="no cost term 'gaol'.*goal"):
        mpc.set_reference("gaol", "translation", p)
    with pytest.raises(InputError, match="shape"):
        mpc.set_reference("goal", "translation", [1.0, 2.0])
    with pytest.raises(InputError, match="no reference attribute 'position'"):
        mpc.set_reference("goal", "position", p)


def test_bad_arguments(ex, robot):
    problem, x0 = _problem(ex, robot, T=5)
    with pytest.raises(InputError, match="unknown solver 'ilqr'.*ddp.*fddp"):
        MPC(problem, "ilqr")
    with pytest.raises(InputError, match="max_iter must be an integer >= 1"):
        MPC(problem, max_iter=0)
    mpc = MPC(problem)
    with pytest.raises(InputError, match="no solve has run"):
        mpc.policy()
    with pytest.raises(InputError, match="measured state x must have shape"):
        mpc.solve(x0[:5])


UPPER_MARGIN = 0.1  # [rad] upper position limits q0 + 0.1: the free reach crosses them in 2 steps


def _limited_reach(robot, constrained: bool, T=20):
    """Reaching far forward, with joint position limits (URDF lower, q0 + UPPER_MARGIN
    upper) as constraints on every knot when `constrained`."""
    model, fid = robot.model, robot.frame_id("panda_hand_tcp")
    state = pinddp.StateMultibody(model)
    dyn = pinddp.ForwardDynamics(state)
    x0 = np.concatenate([robot.q0, np.zeros(model.nv)])
    target = np.array([0.8, 0.0, 0.3])
    run, term = pinddp.CostSum(state, dyn.nu), pinddp.CostSum(state, dyn.nu)
    for costs, w in ((run, 1.0), (term, 1000.0)):
        costs.add("goal", pinddp.FrameTranslationResidual(state, dyn.nu, fid, target), w)
        costs.add("state", pinddp.StateResidual(state, dyn.nu, x0), 0.1)
    run.add("control", pinddp.ControlResidual(state, dyn.nu), 0.1)
    upper = robot.q0 + UPPER_MARGIN
    limits = (lambda: [JointPositionLimits(state, dyn.nu, upper=upper)]) if constrained else list
    running = pinddp.ActionModel(dyn, run, 0.01, constraints=limits())
    terminal = pinddp.ActionModel(dyn, term, terminal=True, constraints=limits())
    return pinddp.ShootingProblem(x0, running, terminal, T)


def _closed_loop(problem, solver, steps, **kw):
    """Executed states: the plant is the model's own dynamics, driven by each solve's policy."""
    mpc = MPC(problem, solver, first_max_iter=300, **kw)
    plant = problem.running_models[0]
    d = plant.create_data(1)
    x, xs = problem.x0.copy(), []
    for _ in range(steps):
        u = mpc.solve(x)(x)
        plant.calc(d, x[None], u[None])
        x = d.xnext[0].copy()
        xs.append(x)
    return np.array(xs), mpc


def test_constrained_mpc_keeps_the_limits_on_the_executed_steps(robot):
    """MPC with the Augmented Lagrangian (SOLVERS["al"]): the executed states stay within
    the position limits (recomputed from the states), which FDDP's closed loop leaves."""
    lo, hi = robot.model.lowerPositionLimit, robot.q0 + UPPER_MARGIN
    nq = robot.model.nq

    def excursion(xs):
        return max(0.0, float(np.max(lo - xs[:, :nq])), float(np.max(xs[:, :nq] - hi)))

    free, _ = _closed_loop(_limited_reach(robot, False), "fddp", 12, max_iter=3)
    assert excursion(free) > 0.1  # not vacuous
    xs, mpc = _closed_loop(_limited_reach(robot, True), "al", 12, max_iter=30, inner="fddp")
    assert np.max(xs[:, :nq] - hi) > -1e-2  # the limit is reached (active)
    assert mpc.solver.name == "al-fddp" and mpc.steps[0].result.converged
    assert excursion(xs) <= 1e-6


def test_example_reaches_the_moving_target(ex, tmp_path):
    """The full closed loop: Panda at 1 ms, 200 solves of T = 40, target jump at 1 s."""
    out = tmp_path / "mpc.json"
    assert ex.main(["--quiet", "--json", str(out)]) == 0
    m = json.loads(out.read_text())
    assert m["error_before_switch_m"] < 0.01
    assert m["final_error_m"] < 0.01
    assert m["iterations_mean"] <= 3.0
    assert m["iterations_max"] <= m["settings"]["max_iter"]
    assert m["solves"] == 200 and len(m["errors_m"]) == 200
    # the jump is real: right after it the tcp is far from the new target
    assert m["errors_m"][100] > 0.1


def test_example_html_and_bad_input(ex, tmp_path, capsys):
    page = tmp_path / "mpc.html"
    assert ex.main(["--quiet", "--steps", "4", "--html", str(page)]) == 0
    text = page.read_text()
    assert "pinddp MPC reach" in text and len(text) > 100_000
    assert ex.main(["--quiet", "--steps", "1"]) == 2
    assert "--steps must be >= 2" in capsys.readouterr().err


def test_example_solves_match_crocoddyl_from_the_same_warm_starts(ex, tmp_path):
    """Every warm-started solve is repeated by Crocoddyl's native FDDP on the same OCP
    (pinddp.bench.oracle) from the same warm start and budget: where both ran the same number of
    iterations the first controls agree to round-off."""
    if not oracle.available():
        pytest.skip("crocoddyl / mim_solvers not installed (bench extra)")
    out = tmp_path / "mpc.json"
    assert ex.main(["--quiet", "--crocoddyl", "--steps", "30", "--json", str(out)]) == 0
    m = json.loads(out.read_text())
    c = m["crocoddyl"]
    ours = m["iterations"][1:]  # the warm-started solves
    assert len(c["iterations"]) == len(ours) == 29
    same = [d for a, b, d in zip(ours, c["iterations"], c["u0_differences"]) if a == b]
    assert len(same) >= 20
    assert max(same) < 1e-8 * max(1.0, m["max_abs_tau"])  # N m, relative to the torques applied
    # Crocoddyl needs a feasible iterate *before* the step to stop; pinddp stops after the
    # step that closed the gaps: at most one extra iteration, a tiny change of u0
    assert all(0 <= b - a <= 1 for a, b in zip(ours, c["iterations"]))
    assert c["max_abs_u0_difference"] < 1e-3 * max(1.0, m["max_abs_tau"])
