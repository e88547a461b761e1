"""The forward pass's closed-loop rollout: the lean path against the generic one and
against a rollout written here with Pinocchio alone (direct_next), with feedback, a
partial step and open gaps."""
import numpy as np
import pytest

from _core_helpers import ARM_Q0, arm_problem, direct_next, robot
from pinddp import (ActionModel, ControlResidual, CostSum, ForwardDynamics, FramePlacementResidual,
                    ShootingProblem, StateMultibody)
from pinddp.multibody.dynamics import Actuation
from pinddp.solvers.rollout import Rollout


def _kinova_problem(T):
    """A reach on kinova: three continuous joints (nq = 9, nv = 6)."""
    model = robot("kinova").model
    st = StateMultibody(model)
    dyn = ForwardDynamics(st)
    fid = model.nframes - 1
    rc, tc = CostSum(st, dyn.nu), CostSum(st, dyn.nu)
    rc.add("goal", FramePlacementResidual(st, dyn.nu, fid, [0.3, 0.3, 0.5]), 1.0)
    rc.add("u", ControlResidual(st, dyn.nu), 1e-2)
    tc.add("goal", FramePlacementResidual(st, dyn.nu, fid, [0.3, 0.3, 0.5]), 1e2)
    x0 = np.concatenate([robot("kinova").q0, np.zeros(model.nv)])
    return ShootingProblem(x0, ActionModel(dyn, rc, 0.01), ActionModel(dyn, tc, terminal=True), T)


PROBLEMS = {"talos_arm": lambda T: arm_problem(T=T), "kinova": _kinova_problem}


def _policy(problem, rng):
    T, nu, ndx = problem.T, problem.nu, problem.state.ndx
    xs = problem.rollout(np.tile(problem.quasi_static(), (T, 1)))
    xs = problem.state.integrate(xs, 0.01 * rng.standard_normal((T + 1, ndx)))  # gapped, around the guess
    us = np.tile(problem.quasi_static(), (T, 1)) + rng.standard_normal((T, nu))
    K = 0.05 * rng.standard_normal((T, nu, ndx))  # mild: a random feedback can diverge
    k = rng.standard_normal((T, nu))
    return xs, us, K, k


def _reference(problem, xs, us, K, k, alpha, x0, gaps):
    """The same closed loop, one knot at a time with Pinocchio's ABA and integrate."""
    model, T = problem.state.model, problem.T
    dt = problem.running_models[0].dt
    X, U = np.zeros_like(xs), np.zeros_like(us)
    X[0] = x0
    for t in range(T):
        U[t] = us[t] + alpha * k[t] + K[t] @ problem.state.diff(xs[t], X[t])
        X[t + 1] = direct_next(model, X[t], U[t], dt, "euler")
        if gaps is not None:
            X[t + 1] = problem.state.integrate(X[t + 1], gaps[t + 1])
    return X, U


@pytest.mark.parametrize("name", PROBLEMS)
@pytest.mark.parametrize("alpha, with_gaps", [(1.0, False), (0.25, True), (1e-300, False)])
def test_lean_equals_generic_and_pinocchio(name, alpha, with_gaps):
    rng = np.random.default_rng(3)
    problem = PROBLEMS[name](20)
    xs, us, K, k = _policy(problem, rng)
    x0 = problem.state.integrate(problem.x0, np.full(problem.state.ndx, 1e-3))
    gaps = 0.01 * rng.standard_normal((problem.T + 1, problem.state.ndx)) if with_gaps else None
    lean = Rollout(problem, problem.create_data())
    generic = Rollout(problem, problem.create_data(), lean=False)
    assert lean.lean == [True] and generic.lean == [False]
    for r in (lean, generic):
        r(xs, us, K, k, alpha, x0, gaps)
    # ABA (lean) and CRBA + Cholesky (generic) agree to round-off times the mass matrix's
    # condition number (kinova's light wrist: ~1e-12 on velocities of a few rad/s)
    np.testing.assert_allclose(lean.xs_try, generic.xs_try, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(lean.us_try, generic.us_try, rtol=1e-9, atol=1e-10)
    X, U = _reference(problem, xs, us, K, k, alpha, x0, gaps)
    np.testing.assert_allclose(lean.xs_try, X, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lean.us_try, U, rtol=1e-9, atol=1e-9)
    # what the costs read afterwards: the frames at every knot and the accelerations
    dl, dg = lean.data.segments[0][3], generic.data.segments[0][3]
    for f in dl.kin.H:
        np.testing.assert_allclose(dl.kin.H[f], dg.kin.H[f], rtol=0, atol=1e-10 * max(1.0, np.abs(dg.kin.H[f]).max()))
    np.testing.assert_allclose(dl.dyn.a, dg.dyn.a, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(dl.xnext, dg.xnext, rtol=1e-9, atol=1e-10)
    cl = problem.costs_after_steps(lean.data, lean.xs_try, lean.us_try)
    cg = problem.costs_after_steps(generic.data, generic.xs_try, generic.us_try)
    assert cl == pytest.approx(cg, rel=1e-9)


def test_tiny_step_reproduces_the_trajectory_exactly():
    # (xs, us) from an earlier rollout (as the solver's iterates are) and a step length
    # of 1e-300: every bit of xs and us comes back
    problem = arm_problem(T=10)
    rng = np.random.default_rng(0)
    T, nu, ndx = problem.T, problem.nu, problem.state.ndx
    r = Rollout(problem, problem.create_data())
    us = np.tile(problem.quasi_static(), (T, 1)) + 0.1 * rng.standard_normal((T, nu))
    r(np.zeros((T + 1, problem.state.nx)), us, np.zeros((T, nu, ndx)), np.zeros((T, nu)), 1.0, problem.x0)
    xs, us = r.xs_try.copy(), r.us_try.copy()
    K = 0.05 * rng.standard_normal((T, nu, ndx))
    r(xs, us, K, np.ones((T, nu)), 1e-300, problem.x0)
    assert np.array_equal(r.us_try, us) and np.array_equal(r.xs_try, xs)


def _under_actuated_problem(T):
    """talos_arm with its last joint unactuated (ForwardDynamics, nu = 6 < nv = 7)."""
    sa = StateMultibody(robot("talos_arm").model)
    under = ForwardDynamics(sa, Actuation(sa, actuated=range(6)))
    c = CostSum(sa, under.nu)
    c.add("u", ControlResidual(sa, under.nu), 1.0)
    x0 = np.concatenate([ARM_Q0, np.zeros(sa.nv)])
    return ShootingProblem(x0, ActionModel(under, c, 0.01), ActionModel(under, CostSum(sa, under.nu), terminal=True), T)


NO_LEAN = {"rk4": lambda T: arm_problem(T=T, integrator="rk4"),
           "inverse": lambda T: arm_problem(T=T, dynamics="inverse"),
           "under_actuated": _under_actuated_problem}


@pytest.mark.parametrize("name", NO_LEAN)
def test_models_without_a_fast_pass_are_rolled_out_generically(name):
    # the model says it has no fast pass (lean_rollout -> None): the rollout steps it
    # with its own stepper, the same trajectory as problem.rollout (no feedback, alpha 1)
    problem = NO_LEAN[name](6)
    T, nu, ndx = problem.T, problem.nu, problem.state.ndx
    assert problem.running_models[0].lean_rollout(problem.create_data().segments[0][3],
                                                  np.zeros((T + 1, problem.state.nx + problem.state.nv + 1)),
                                                  np.zeros((T, nu))) is None
    r = Rollout(problem, problem.create_data())
    assert r.lean == [False]
    us = np.tile(problem.quasi_static(), (T, 1)) + 0.1 * np.random.default_rng(2).standard_normal((T, nu))
    assert not r(np.zeros((T + 1, problem.state.nx)), us, np.zeros((T, nu, ndx)), np.zeros((T, nu)), 1.0,
                 problem.x0, None, derivatives=True)
    xs = problem.rollout(us)
    np.testing.assert_array_equal(r.us_try, us)
    scale = np.abs(xs).max()
    np.testing.assert_allclose(r.xs_try, xs, rtol=1e-12, atol=1e-14 * scale)


def test_the_rollout_does_not_inspect_model_types():
    # which knots get a fast pass is the models' decision (ActionModel.lean_rollout)
    import inspect

    import pinddp.solvers.rollout as ro

    source = inspect.getsource(ro)
    assert "isinstance" not in source and "type(" not in source
    assert "import pinocchio" not in source and "multibody" not in source.split('"""', 2)[2]


def test_a_model_changed_after_the_solver_was_built_is_seen():
    # the lean path's ABA runs on Pinocchio's copy of the model (a ModelPool): a change of
    # gravity after the set-up must reach it, as it reaches the derivatives
    import pinocchio as pin

    problem = arm_problem(T=5)
    model = problem.state.model
    r = Rollout(problem, problem.create_data())
    T, nu, ndx = problem.T, problem.nu, problem.state.ndx
    us = np.tile(problem.quasi_static(), (T, 1))
    args = (np.zeros((T + 1, problem.state.nx)), us, np.zeros((T, nu, ndx)), np.zeros((T, nu)), 1.0, problem.x0)
    saved = model.gravity.linear.copy()
    try:
        r(*args)
        held = r.xs_try.copy()  # gravity compensated: the arm stays
        model.gravity.linear[:] = [0.0, 0.0, -3.7]
        r(*args)
        X, _ = _reference(problem, *args[:5], problem.x0, None)
        assert np.abs(r.xs_try - held).max() > 1e-6
        np.testing.assert_allclose(r.xs_try, X, rtol=1e-9, atol=1e-10)
    finally:
        model.gravity.linear[:] = saved


@pytest.mark.parametrize("name", PROBLEMS)
def test_derivatives_from_the_rollout_equal_calc_diffs_own(name):
    # the speculative full step: the rollout leaves the dynamics derivatives and frames,
    # calc_diff(dynamics_ready=True) skips its pass; everything must be as calc_diff's own
    rng = np.random.default_rng(5)
    problem = PROBLEMS[name](15)
    xs, us, K, k = _policy(problem, rng)
    data = problem.create_data()
    r = Rollout(problem, data)
    assert r(xs, us, K, k, 1.0, problem.x0, None, derivatives=True)
    X, U = r.xs_try.copy(), r.us_try.copy()
    cost = problem.calc_diff(data, X, U, dynamics_ready=True)
    fresh = problem.create_data()
    assert cost == pytest.approx(problem.calc_diff(fresh, X, U), rel=1e-12)
    for name_ in ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "fs"):
        np.testing.assert_allclose(getattr(data, name_), getattr(fresh, name_), rtol=1e-10, atol=1e-10,
                                   err_msg=name_)
    # the generic path cannot: it says so, and the solver then runs calc_diff in full
    generic = Rollout(problem, problem.create_data(), lean=False)
    assert not generic(xs, us, K, k, 1.0, problem.x0, None, derivatives=True)


def test_lean_path_without_batch_aba(monkeypatch):
    # Pinocchio builds without pin.abaInParallel: the lean path takes CRBA + nonLinearEffects
    # + LAPACK for the accelerations; same trajectory as the generic path
    import pinddp.multibody.euler as euler

    monkeypatch.setattr(euler, "BATCH_ABA", False)
    rng = np.random.default_rng(4)
    problem = arm_problem(T=10)
    xs, us, K, k = _policy(problem, rng)
    gaps = 0.01 * rng.standard_normal((problem.T + 1, problem.state.ndx))
    lean = Rollout(problem, problem.create_data())
    generic = Rollout(problem, problem.create_data(), lean=False)
    for r in (lean, generic):
        r(xs, us, K, k, 0.5, problem.x0, gaps)
    assert lean.lean == [True] and lean.segments[0][4].pool is None
    np.testing.assert_allclose(lean.xs_try, generic.xs_try, rtol=1e-12,
                               atol=1e-12 * max(1.0, np.abs(generic.xs_try).max()))
    np.testing.assert_allclose(lean.us_try, generic.us_try, rtol=1e-12,
                               atol=1e-12 * max(1.0, np.abs(generic.us_try).max()))
    for f, H in generic.data.segments[0][3].kin.H.items():
        np.testing.assert_allclose(lean.data.segments[0][3].kin.H[f], H, rtol=0, atol=1e-12 * max(1.0, np.abs(H).max()))


def test_two_segments_solve_as_one():
    # knots split between two model objects (two segments, each with its own lean views
    # and data): the same solve, speculative full steps included (to round-off: numpy's
    # batched kernels may sum stacks of other lengths in another order)
    from pinddp import FDDP

    problem = arm_problem(T=30)
    m = problem.running_models[0]
    other = ActionModel(m.dynamics, m.costs, m.dt)
    split = ShootingProblem(problem.x0, [m] * 12 + [other] * 18, problem.terminal_model)
    one, two = FDDP(problem).solve(), FDDP(split)
    res = two.solve()
    assert two.rollout.lean == [True, True]
    assert res.iterations == one.iterations and res.cost == pytest.approx(one.cost, rel=1e-14)
    # round-off relative to the largest entry (velocities reach ~190 rad/s)
    np.testing.assert_allclose(res.xs, one.xs, rtol=0, atol=1e-12 * max(1.0, np.abs(one.xs).max()))
    np.testing.assert_allclose(res.us, one.us, rtol=0, atol=1e-10 * max(1.0, np.abs(one.us).max()))


def _attributes(obj):
    """The instance attributes of obj and of the models it holds, as comparable bytes."""
    seen, out = set(), {}

    def walk(o, path):
        if id(o) in seen or not hasattr(o, "__dict__") or type(o).__module__.split(".")[0] != "pinddp":
            return
        seen.add(id(o))
        for k, v in vars(o).items():
            out[f"{path}.{k}"] = v.tobytes() if isinstance(v, np.ndarray) else repr(v)
            walk(v, f"{path}.{k}")
            for i, w in enumerate(v.values() if isinstance(v, dict) else v if isinstance(v, list) else ()):
                walk(w, f"{path}.{k}[{i}]")

    walk(obj, "model")
    return out


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_a_solve_leaves_the_models_unchanged(integrator):
    # models are shared by knots and concurrent solves: caches live in the data
    # (FramePlacementResidual's M_ref^-1, RK4's one-knot buffers), not on the models
    from pinddp import FDDP

    problem = arm_problem(T=8, integrator=integrator)
    models = [problem.running_models[0], problem.terminal_model]
    before = [_attributes(m) for m in models]
    FDDP(problem).solve()
    problem.rollout(np.tile(problem.quasi_static(), (problem.T, 1)))
    assert [_attributes(m) for m in models] == before


def _contact_problem():
    """anymal's gait knots without impacts: 4 feet down (2 knots sharing one model), then
    4 swing knots of two feet (one model each, frame targets), a 4-feet terminal knot."""
    from pinddp.core.problem import ShootingProblem
    from pinddp.multibody.gaits import QuadrupedGait
    from _core_helpers import ANYMAL_FEET, legged

    state, _ = legged("anymal", "standing")
    gen = QuadrupedGait(state, ANYMAL_FEET)
    x0, pos, com = gen.start(gen.x0)
    cache, feet = {}, list(ANYMAL_FEET)
    swing = [gen.knot(cache, 1e-2, feet[:2], com, [(f, pos[f] + [0.01 * i, 0.0, 0.02]) for f in feet[2:]])
             for i in range(4)]
    return ShootingProblem(x0, [gen.knot(cache, 1e-2, feet)] * 2 + swing, gen.knot(cache, 1e-2, feet, terminal=True))


@pytest.mark.parametrize("with_gaps", [False, True])
def test_contact_knots_lean_equals_generic(with_gaps):
    # ContactDynamics' own pass (pinddp.multibody.euler.ContactEulerRollout) computes what
    # the generic stepper does, operation for operation; it offers no derivatives (each
    # knot keeps its constraintDynamics instead), and the linearization of its trial that
    # reuses them is calc_diff's own
    problem = _contact_problem()
    rng = np.random.default_rng(7)
    T, nu, ndx = problem.T, problem.nu, problem.state.ndx
    xs, us = problem.initial_guess()
    xs = problem.rollout(us + 0.5 * rng.standard_normal((T, nu)))
    us = us + rng.standard_normal((T, nu))
    K, k = 0.1 * rng.standard_normal((T, nu, ndx)), rng.standard_normal((T, nu))
    gaps = 1e-3 * rng.standard_normal((T + 1, ndx)) if with_gaps else None
    lean, generic = Rollout(problem, problem.create_data()), Rollout(problem, problem.create_data(), lean=False)
    assert all(lean.lean) and not any(generic.lean)
    for r in (lean, generic):
        r(xs, us, K, k, 0.5, problem.x0, gaps)
    np.testing.assert_array_equal(lean.us_try, generic.us_try)  # the same operations: bit for bit
    np.testing.assert_array_equal(lean.xs_try, generic.xs_try)
    data = lean.data
    assert not lean.derivatives and not lean(xs, us, K, k, 1.0, problem.x0, None, derivatives=True)
    X, U = lean.xs_try.copy(), lean.us_try.copy()
    cost = problem.calc_diff(data, X, U)
    assert all(d.integ.dyn.reused for _, _, _, d in data.segments)  # the rollout's dynamics, reused
    fresh = problem.create_data()
    assert cost == pytest.approx(problem.calc_diff(fresh, X, U), rel=1e-12)
    for name in ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
        ref = getattr(fresh, name)
        np.testing.assert_allclose(getattr(data, name), ref, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(ref).max()),
                                   err_msg=name)


@pytest.mark.parametrize("with_gaps", [False, True])
def test_impulse_knots_lean_equals_generic(with_gaps):
    # ImpulseDynamics' own pass (pinddp.multibody.impulses.ImpulseRollout) on the jump's
    # touch-down knot computes what the generic stepper does, bit for bit: the trial, the
    # jump and impulses, the feet's placements its costs read; its impulseDynamics is held
    # for the linearization
    import example_robot_data as erd
    from pinddp.multibody.gaits import BipedGait
    from pinddp.multibody.impulses import ImpulseRollout
    from pinddp.multibody.state import StateMultibody
    gait = BipedGait(StateMultibody(erd.load("talos_legs").model), ("right_sole_link", "left_sole_link"))
    problem = gait.jumping(gait.x0, 0.1, (0.1, 0.0, 0.0), 0.03, 4, 3)
    rng = np.random.default_rng(8)
    T, nu, ndx = problem.T, problem.nu, problem.state.ndx
    xs, us = problem.initial_guess()
    xs = problem.state.integrate(xs, 0.01 * rng.standard_normal((T + 1, ndx)))
    us = us + rng.standard_normal((T, nu))
    K, k = 0.1 * rng.standard_normal((T, nu, ndx)), rng.standard_normal((T, nu))
    gaps = 1e-3 * rng.standard_normal((T + 1, ndx)) if with_gaps else None
    lean, generic = Rollout(problem, problem.create_data()), Rollout(problem, problem.create_data(), lean=False)
    impulse = [i for i, (m, a, b, d, r) in enumerate(lean.segments) if not m.integrator.timed]
    assert len(impulse) == 1 and isinstance(lean.segments[impulse[0]][4], ImpulseRollout)
    for r in (lean, generic):
        r(xs, us, K, k, 0.5, problem.x0, gaps)
    np.testing.assert_array_equal(lean.us_try, generic.us_try)
    np.testing.assert_array_equal(lean.xs_try, generic.xs_try)
    (m, a, b, d, _), (_, _, _, g, _) = lean.segments[impulse[0]], generic.segments[impulse[0]]
    for name in ("a", "f"):
        np.testing.assert_array_equal(getattr(d.integ.dyn, name), getattr(g.integ.dyn, name))
    np.testing.assert_array_equal(d.integ.xnext, g.integ.xnext)
    assert d.kin.placement_frames
    for f in d.kin.placement_frames:
        np.testing.assert_array_equal(d.kin.H[f], g.kin.H[f])
    X, U = lean.xs_try.copy(), lean.us_try.copy()
    cost = problem.calc_diff(lean.data, X, U)
    assert d.integ.dyn.reused  # the rollout's impulseDynamics, reused by the linearization
    fresh = problem.create_data()
    assert cost == pytest.approx(problem.calc_diff(fresh, X, U), rel=1e-12)
    for name in ("Fx", "Lx", "Lxx"):
        np.testing.assert_array_equal(getattr(lean.data, name)[a:b], getattr(fresh, name)[a:b], err_msg=name)


def test_a_non_finite_state_ends_the_rollout_at_its_segment():
    # a trial whose state becomes non-finite in the first of two segments: the second is
    # not rolled out (its rows keep what was there), the forward pass reports the trial
    # as non-finite, on the lean and on the generic path
    from pinddp import FDDP

    problem = arm_problem(T=30)
    m = problem.running_models[0]
    split = ShootingProblem(problem.x0, [m] * 12 + [ActionModel(m.dynamics, m.costs, m.dt)] * 18,
                            problem.terminal_model)
    xs, us = split.initial_guess()
    T, nu, ndx = split.T, split.nu, split.state.ndx
    K, k = np.zeros((T, nu, ndx)), np.zeros((T, nu))
    k[5] = np.inf
    for lean in (True, False):
        solver = FDDP(split)
        r = Rollout(split, solver.data, lean=lean)
        r.xs_try[:] = 7.0
        r(xs, us, K, k, 1.0, split.x0)
        assert not np.isfinite(r.xs_try[12]).all()
        np.testing.assert_array_equal(r.xs_try[13:], 7.0)
        solver.rollout = r
        solver.xs_try, solver.us_try = r.xs_try, r.us_try
        solver.riccati.K[:], solver.riccati.k[:] = K, k
        assert solver.forward_pass(xs, us, solver.data.fs, 1.0, True) == np.inf


def test_ending_diverging_trials_early_leaves_the_solve_unchanged(monkeypatch):
    # the anymal jump's line search meets trials that overflow (10 of its 38 forward
    # passes): ended at the segment where the state stops being finite, they are rejected
    # as before, and the solve is the same to the bit as with every trial rolled out
    from pinddp import FDDP
    from pinddp.bench.gaits import GAIT_TASKS, build
    from pinddp.solvers import rollout as rollout_module

    task = GAIT_TASKS["anymal_jumping"]
    problem = build(task, with_croc=False)[0]
    guess = problem.initial_guess()
    real, stops = rollout_module._diverged, []

    def counted(x):
        stops.append(real(x))
        return stops[-1]

    monkeypatch.setattr(rollout_module, "_diverged", counted)
    early = FDDP(problem, max_iter=100, th_stop=task.th_stop).solve(*guess)
    monkeypatch.setattr(rollout_module, "_diverged", lambda x: False)
    full = FDDP(problem, max_iter=100, th_stop=task.th_stop).solve(*guess)
    assert sum(stops) > 0
    assert early.converged and early.iterations == full.iterations and early.cost == full.cost
    np.testing.assert_array_equal(early.xs, full.xs)
    np.testing.assert_array_equal(early.us, full.us)
    assert [h["step"] for h in early.history] == [h["step"] for h in full.history]


def test_an_overflowing_trial_is_rejected_without_warnings():
    # a huge finite feedforward at the last knot: the final state is finite but past 1e154,
    # where the divergence check's x.x overflows; the trial's cost is inf (not finite, so
    # rejected) and numpy warns of nothing
    import warnings

    from pinddp import FDDP

    problem = arm_problem(T=6)
    solver = FDDP(problem)
    xs, us = problem.initial_guess()
    T, nu, ndx = problem.T, problem.nu, problem.state.ndx
    solver.riccati.K[:], solver.riccati.k[:] = np.zeros((T, nu, ndx)), np.zeros((T, nu))
    solver.riccati.k[5] = 1e200
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert solver.forward_pass(xs, us, solver.data.fs, 1.0, True) == np.inf
    assert np.isfinite(solver.xs_try).all() and np.abs(solver.xs_try[-1]).max() > 1e160
