"""ShootingProblem.calc against two oracles on a fixed, gapped, non-optimal trajectory:
a direct computation with Pinocchio only (docs/design.md section 1), and Crocoddyl's native
ShootingProblem.calc (when installed). Plus rollout, segments and input checks."""
import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import PANDA_FINGERS, arm_problem, direct_next, ee_frame, robot
from pinddp import (ActionModel, ControlGravityResidual, ControlResidual, CostSum, ForwardDynamics,
                    FramePlacementResidual, FrameRotationResidual, FrameTranslationResidual,
                    FrameVelocityResidual, InputError, InverseDynamics, ShootingProblem, StateMultibody,
                    StateResidual)

T, DT = 8, 0.02
ROBOT_NAMES = ["talos_arm", "kinova", "panda"]


def _spec(name):
    """Costs in the task-file format of pinddp.bench.oracle (and docs/design.md section 2)."""
    model = robot(name).model
    fid = ee_frame(name)
    frame = model.frames[fid].name
    R = pin.exp3(np.array([0.3, -0.2, 0.5]))
    return [
        {"kind": "frame_placement", "frame": frame, "translation": [0.3, 0.1, 0.5], "rotation": R.tolist(),
         "weight": 1.0, "terminal_weight": 1e3},
        {"kind": "frame_translation", "frame": frame, "translation": [0.2, -0.1, 0.4], "weight": 2.0},
        {"kind": "frame_rotation", "frame": frame, "rotation": R.tolist(), "weight": 0.5, "terminal_weight": 3.0},
        {"kind": "frame_velocity", "frame": frame, "velocity": [0.1, 0.0, -0.2, 0.3, 0.0, 0.1], "weight": 0.3,
         "terminal_weight": 10.0},
        {"kind": "state", "weight": 1e-1, "terminal_weight": 1.0},
        {"kind": "control", "weight": 1e-2},
    ]


def _x0(name):
    r = robot(name)
    q0 = r.q0 if name != "talos_arm" else np.array([0.173046, 1.0, -0.52366, 0, 0, 0.1, -0.005])
    return np.concatenate([q0, np.zeros(r.model.nv)])


def _pinddp_residual(st, nu, model, spec, x0):
    k = spec["kind"]
    fid = model.getFrameId(spec["frame"]) if "frame" in spec else None
    if k == "frame_placement":
        return FramePlacementResidual(st, nu, fid, spec["translation"], spec["rotation"])
    if k == "frame_translation":
        return FrameTranslationResidual(st, nu, fid, spec["translation"])
    if k == "frame_rotation":
        return FrameRotationResidual(st, nu, fid, spec["rotation"])
    if k == "frame_velocity":
        return FrameVelocityResidual(st, nu, fid, spec["velocity"])
    if k == "state":
        return StateResidual(st, nu, x0)
    if k == "control":
        return ControlResidual(st, nu)
    if k == "control_gravity":
        return ControlGravityResidual(st, nu)
    raise AssertionError(k)


def _pinddp_problem(name, integrator, dynamics, spec):
    model = robot(name).model
    x0 = _x0(name)
    st = StateMultibody(model)
    dyn = ForwardDynamics(st) if dynamics == "forward" else InverseDynamics(st)
    rc, tc = CostSum(st, dyn.nu), CostSum(st, dyn.nu)
    for i, s in enumerate(spec):
        if s.get("weight"):
            rc.add(f"{i}", _pinddp_residual(st, dyn.nu, model, s, x0), s["weight"])
        if s.get("terminal_weight"):
            tc.add(f"{i}", _pinddp_residual(st, dyn.nu, model, s, x0), s["terminal_weight"])
    return ShootingProblem(x0, ActionModel(dyn, rc, DT, integrator), ActionModel(dyn, tc, terminal=True), T)


def _trajectory(problem, seed=50):
    """Non-optimal, gapped: us = quasi-static + noise, xs = the rollout perturbed (xs[0] too)."""
    rng = np.random.default_rng(seed)
    st = problem.state
    us = problem.quasi_static() + rng.standard_normal((T, problem.nu))
    xs = problem.rollout(us)
    xs = st.integrate(xs, 0.05 * rng.standard_normal((T + 1, st.ndx)))
    return xs, us


def _direct_residual(model, data, spec, x, u, x0):
    q, v = x[: model.nq], x[model.nq:]
    k = spec["kind"]
    if "frame" in spec:
        pin.forwardKinematics(model, data, q, v)
        fid = model.getFrameId(spec["frame"])
        M = pin.updateFramePlacement(model, data, fid)
    if k == "frame_placement":
        return pin.log6(pin.SE3(np.array(spec["rotation"]), np.array(spec["translation"])).inverse() * M).vector
    if k == "frame_translation":
        return M.translation - spec["translation"]
    if k == "frame_rotation":
        return pin.log3(np.array(spec["rotation"]).T @ M.rotation)
    if k == "frame_velocity":
        return pin.getFrameVelocity(model, data, fid, pin.LOCAL).vector - spec["velocity"]
    if k == "state":
        return np.concatenate([pin.difference(model, x0[: model.nq], q), v - x0[model.nq:]])
    if k == "control":
        return u
    raise AssertionError(k)


def _direct(name, spec, xs, us, integrator, dynamics):
    """Total cost and gaps of (xs, us) with Pinocchio only (docs/design.md section 1)."""
    model = robot(name).model
    data = model.createData()
    x0 = _x0(name)
    cost = 0.0
    for t in range(T):
        cost += DT * sum(0.5 * s["weight"] * np.sum(_direct_residual(model, data, s, xs[t], us[t], x0) ** 2)
                         for s in spec if s.get("weight"))
    cost += sum(0.5 * s["terminal_weight"] * np.sum(_direct_residual(model, data, s, xs[T], None, x0) ** 2)
                for s in spec if s.get("terminal_weight"))

    def minus(a, b):  # a (-) b
        return np.concatenate([pin.difference(model, b[: model.nq], a[: model.nq]), a[model.nq:] - b[model.nq:]])

    gaps = [minus(x0, xs[0])]
    xnext = []
    for t in range(T):
        xn = direct_next(model, xs[t], us[t], DT, integrator, inverse=(dynamics == "inverse"))
        xnext.append(xn)
        gaps.append(minus(xn, xs[t + 1]))
    return cost, np.array(gaps), np.array(xnext)


CASES = [(n, i, d) for n in ROBOT_NAMES for i in ("euler", "rk4") for d in ("forward", "inverse")]


@pytest.mark.parametrize("name, integrator, dynamics", CASES)
def test_calc_matches_direct_pinocchio(name, integrator, dynamics):
    spec = _spec(name)
    problem = _pinddp_problem(name, integrator, dynamics, spec)
    xs, us = _trajectory(problem)
    data = problem.create_data()
    cost = problem.calc(data, xs, us)
    c_ref, gaps_ref, xnext_ref = _direct(name, spec, xs, us, integrator, dynamics)
    assert abs(cost - c_ref) <= 1e-10 * abs(c_ref)
    np.testing.assert_allclose(data.fs, gaps_ref, rtol=0, atol=1e-10 * max(1.0, np.abs(gaps_ref).max()))
    np.testing.assert_allclose(data.xnext, xnext_ref, rtol=0, atol=1e-10 * max(1.0, np.abs(xnext_ref).max()))
    # calc_diff reports the same values
    data2 = problem.create_data()
    assert abs(problem.calc_diff(data2, xs, us) - c_ref) <= 1e-10 * abs(c_ref)
    np.testing.assert_allclose(data2.fs, data.fs, atol=1e-12 * max(1.0, np.abs(xs).max()))


@pytest.mark.parametrize("name, integrator", [(n, i) for n in ROBOT_NAMES for i in ("euler", "rk4")])
def test_calc_matches_crocoddyl(name, integrator):
    """Forward dynamics: next states and gaps equal Crocoddyl's; the total cost too with
    Euler. Crocoddyl's RK4 integrates the cost over the stages, pinddp takes it at the
    knot (docs/design.md section 1), so with rk4 only the dynamics are compared here."""
    pytest.importorskip("crocoddyl")
    from pinddp.bench import oracle

    spec = _spec(name)
    problem = _pinddp_problem(name, integrator, "forward", spec)
    xs, us = _trajectory(problem)
    data = problem.create_data()
    cost = problem.calc(data, xs, us)
    croc_problem = oracle.build_crocoddyl_problem(robot(name).model, problem.x0, T, DT, spec, integrator=integrator)
    c_croc, gaps_croc = oracle.problem_calc(croc_problem, xs, us)
    xnext_croc = np.array([np.array(d.xnext) for d in croc_problem.runningDatas])
    np.testing.assert_allclose(data.xnext, xnext_croc, rtol=0, atol=1e-10 * max(1.0, np.abs(xnext_croc).max()))
    np.testing.assert_allclose(data.fs, gaps_croc, rtol=0, atol=1e-10 * max(1.0, np.abs(gaps_croc).max()))
    if integrator == "euler":
        assert abs(cost - c_croc) <= 1e-10 * abs(c_croc)
    else:  # the two RK4 costs differ by the stage quadrature, but not by much
        assert abs(cost - c_croc) > 1e-10 * abs(c_croc)


def test_segments_and_list_of_models_equal_single_model():
    spec = _spec("talos_arm")
    p1 = _pinddp_problem("talos_arm", "euler", "forward", spec)
    run = p1.running_models[0]
    # a list of one repeated model; and a list alternating two equal models (several segments)
    p2 = ShootingProblem(p1.x0, [run] * T, p1.terminal_model)
    other = ActionModel(run.dynamics, run.costs, DT, "euler")  # another model object, same maths
    p3 = ShootingProblem(p1.x0, [run, other] * (T // 2), p1.terminal_model)
    assert len(p2.segments) == 1 and len(p3.segments) == T
    xs, us = _trajectory(p1)
    ref_data = p1.create_data()
    c1 = p1.calc_diff(ref_data, xs, us)
    for p in (p2, p3):
        d = p.create_data()
        assert p.calc_diff(d, xs, us) == pytest.approx(c1, rel=1e-14)
        for a in ("fs", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "cost", "xnext"):
            ref = getattr(ref_data, a)
            np.testing.assert_allclose(getattr(d, a), ref, atol=1e-12 * max(1.0, np.abs(ref).max()), err_msg=a)


def _each_segment_forms_its_own(problem, data, xs, us):
    """Whether the problem's Fx, Fu (some formed over runs of segments at once) equal, to
    the bit, those of each segment's model evaluating its knots alone."""
    for m, a, b in problem.segments:
        own = m.create_data(b - a)
        m.calc_diff(own, xs[a:b], us[a:b])
        if not (np.array_equal(own.Fx, data.Fx[a:b]) and np.array_equal(own.Fu, data.Fu[a:b])):
            return False
    return True


def test_adjacent_euler_segments_form_their_jacobians_at_once():
    """Segments under symplectic Euler with one dt form Fx, Fu in one pass
    (pinddp.core.problem._TimedRun); another dt ends the run."""
    p1 = _pinddp_problem("talos_arm", "euler", "forward", _spec("talos_arm"))
    run = p1.running_models[0]
    twin = ActionModel(run.dynamics, run.costs, DT, "euler")
    rk4 = ActionModel(run.dynamics, run.costs, DT, "rk4")
    slower = ActionModel(run.dynamics, run.costs, 2 * DT, "euler")
    models = [run, twin, twin, rk4, run, slower, slower, run]
    problem = ShootingProblem(p1.x0, models, p1.terminal_model)
    xs, us = _trajectory(problem)
    data = problem.create_data()
    problem.calc_diff(data, xs, us)
    # run + twin, over the rk4 knot (a hole), + run; slower (another dt) ends it; run alone
    assert [(r.lo, r.hi, r.holes) for r in data.runs] == [(0, 5, [2])]
    assert _each_segment_forms_its_own(problem, data, xs, us)


def test_a_gait_forms_its_jacobians_over_the_phases_between_impacts():
    """The talos jump: ground, takeoff and flight (free flyer, contact dynamics) in one run
    up to the touch-down knot, its Fx, Fu those of each segment alone, to the bit."""
    from pinddp.bench.gaits import GAIT_TASKS, build
    problem = build(GAIT_TASKS["talos_jumping"], with_croc=False)[0]
    rng = np.random.default_rng(4)
    xs, us = problem.initial_guess()
    xs = problem.state.integrate(xs, 0.01 * rng.standard_normal((problem.T + 1, problem.state.ndx)))
    us = us + rng.standard_normal(us.shape)
    data = problem.create_data()
    problem.calc_diff(data, xs, us)
    touchdown = [i for i, (m, a, b) in enumerate(problem.segments) if not m.integrator.timed]
    assert len(touchdown) == 1 and problem.segments[touchdown[0]][2] - problem.segments[touchdown[0]][1] == 1
    # the landed phase joins the run over the touch-down knot, whose rows are its own
    assert [(r.lo, r.hi, r.members, r.holes) for r in data.runs] == [(0, problem.T, [0, 1, 2, 4], touchdown)]
    assert _each_segment_forms_its_own(problem, data, xs, us)
    assert not np.array_equal(data.Fx[problem.segments[touchdown[0]][1]], data.Fx[0])


def test_a_run_steps_over_short_holes_only():
    """Segments of another integrator between two Euler segments: up to MAX_HOLE knots in
    all they are a hole of the run (their own Fx, Fu kept), more end it."""
    from pinddp.core.problem import MAX_HOLE
    p1 = _pinddp_problem("talos_arm", "euler", "forward", _spec("talos_arm"))
    run = p1.running_models[0]
    rk4 = ActionModel(run.dynamics, run.costs, DT, "rk4")
    other = ActionModel(run.dynamics, run.costs, DT, "rk4")
    assert MAX_HOLE == 2  # (the T = 8 knots below are laid out for it)
    models = [run, rk4, rk4, run, rk4, other, other, run]  # holes of 2 knots, then 3 (two segments)
    problem = ShootingProblem(p1.x0, models, p1.terminal_model)
    xs, us = _trajectory(problem)
    data = problem.create_data()
    problem.calc_diff(data, xs, us)
    assert [(r.lo, r.hi, r.members, r.holes) for r in data.runs] == [(0, 4, [0, 2], [1])]
    assert _each_segment_forms_its_own(problem, data, xs, us)


def test_rollout_step_and_quasi_static():
    spec = _spec("kinova")
    p = _pinddp_problem("kinova", "euler", "forward", spec)
    xs0, us0 = p.initial_guess()
    np.testing.assert_array_equal(xs0, np.tile(p.x0, (T + 1, 1)))
    model = robot("kinova").model
    g = pin.computeGeneralizedGravity(model, model.createData(), p.x0[: model.nq])
    np.testing.assert_allclose(us0, np.tile(g, (T, 1)), atol=1e-10)
    # quasi-static torques hold the robot still: the rollout stays at x0
    np.testing.assert_allclose(p.state.diff(p.x0, p.rollout(us0)), 0, atol=1e-9 * max(1.0, np.abs(p.x0).max()))
    xs, us = _trajectory(p)
    roll = p.rollout(us)
    d = p.create_data()
    p.calc(d, roll, us)
    np.testing.assert_allclose(d.fs, 0, atol=1e-12 * max(1.0, np.abs(roll).max()))  # a rollout has no gaps
    assert p.costs_after_steps(d, roll, us) == pytest.approx(p.calc(p.create_data(), roll, us), rel=1e-14)
    pi = _pinddp_problem("kinova", "euler", "inverse", spec)
    np.testing.assert_array_equal(pi.initial_guess()[1], 0)


def test_input_errors():
    spec = _spec("talos_arm")
    p = _pinddp_problem("talos_arm", "euler", "forward", spec)
    xs, us = p.initial_guess()
    with pytest.raises(InputError, match=r"\(T\+1, nx\) = \(9, 14\)"):
        p.check_trajectory(xs[:-1], us)
    with pytest.raises(InputError, match=r"\(T, nu\) = \(8, 7\)"):
        p.check_trajectory(xs, us[:, :3])
    bad = xs.copy()
    bad[2, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        p.check_trajectory(bad, us)
    # the evaluations check too: one line naming the shapes, not numpy's broadcasting error
    data = p.create_data()
    with pytest.raises(InputError, match=r"trajectory xs must have shape \(T\+1, nx\) = \(9, 14\), got \(8, 14\)"):
        p.calc(data, xs[:-1], us)
    with pytest.raises(InputError, match=r"trajectory us must have shape \(T, nu\) = \(8, 7\), got \(8, 3\)"):
        p.calc_diff(data, xs, us[:, :3])
    assert p.calc(data, [list(x) for x in xs], us.tolist()) == p.calc(data, xs, us)  # lists are converted
    with pytest.raises(InputError, match="horizon T"):
        ShootingProblem(p.x0, p.running_models[0], p.terminal_model)
    with pytest.raises(InputError, match="terminal=True"):
        ShootingProblem(p.x0, p.running_models[0], p.running_models[0], T)
    with pytest.raises(InputError, match="T = 3 but 8"):
        ShootingProblem(p.x0, p.running_models, p.terminal_model, 3)
    with pytest.raises(InputError, match="dt must be"):
        ActionModel(p.running_models[0].dynamics, p.running_models[0].costs, dt=0.0)
    with pytest.raises(InputError, match="euler, rk4"):
        ActionModel(p.running_models[0].dynamics, p.running_models[0].costs, dt=0.1, integrator="rk2")


def test_panda_fingers_are_locked():
    r = robot("panda")
    assert r.model.nq == 7 and not any(j in r.model.names for j in PANDA_FINGERS)


def test_calc_diff_without_gaps_leaves_them():
    # gaps=False (the solver after a rollout that closed them): data.fs is not touched,
    # everything else is as with the gaps computed
    problem = arm_problem(T=8)
    rng = np.random.default_rng(2)
    xs = problem.state.integrate(np.tile(problem.x0, (9, 1)), 0.01 * rng.standard_normal((9, problem.state.ndx)))
    us = np.tile(problem.quasi_static(), (8, 1))
    full, part = problem.create_data(), problem.create_data()
    c_full = problem.calc_diff(full, xs, us)
    part.fs[:] = 7.0
    c_part = problem.calc_diff(part, xs, us, gaps=False)
    # the same code path with only the gaps skipped: bit-identical on any machine
    assert c_part == c_full and np.all(part.fs == 7.0) and np.abs(full.fs).max() > 1e-4
    for name in ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
        assert np.array_equal(getattr(part, name), getattr(full, name)), name
