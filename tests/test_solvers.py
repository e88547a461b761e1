"""Solvers on Crocoddyl's arm-manipulation problem (talos_arm, T = 100): FDDP,
Gauss-Newton DDP and second-order DDP reach Crocoddyl SolverFDDP's optimum from the same
guess; the solution is stationary (dense gradient); plus gapped warm starts, statuses,
iteration budgets, shifted warm starts, callbacks and history records."""
import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import ARM_COSTS_SPEC, arm_problem, ee_frame, robot
from pinddp import (DDP, FDDP, ActionModel, ControlResidual, CostSum, ForwardDynamics, FramePlacementResidual,
                    InputError, ShootingProblem, SolverOptions, StateMultibody, StateResidual)
from pinddp.bench import oracle
from pinddp.bench.dense import single_shooting_lq
from pinddp.solvers import STATUSES

HISTORY_KEYS = {"iter", "cost", "stop", "step", "reg", "max_gap", "dV", "dV_exp", "time_s"}


@pytest.fixture(scope="module")
def arm():
    return arm_problem(T=100)


@pytest.fixture(scope="module")
def solved(arm):
    """pinddp's three solvers from the default initial guess (docs/design.md section 1) (solved once for the module)."""
    return {
        "fddp": FDDP(arm).solve(),
        "ddp": DDP(arm).solve(),
        "ddp2": (lambda s: (s.solve(), s))(DDP(arm, second_order=True)),
    }


@pytest.fixture(scope="module")
def crocoddyl_optimum(arm):
    pytest.importorskip("crocoddyl")
    xs0, us0 = arm.initial_guess()
    problem = oracle.build_crocoddyl_problem(robot("talos_arm").model, arm.x0, arm.T, 0.01, ARM_COSTS_SPEC)
    res = oracle.solve_fddp(problem, max_iter=200, init_xs=list(xs0), init_us=list(us0))
    assert res["converged"]
    return res


@pytest.mark.parametrize("solver", ["fddp", "ddp", "ddp2"])
def test_arm_reaches_crocoddyl_optimum(solved, crocoddyl_optimum, solver):
    r = solved[solver] if solver != "ddp2" else solved[solver][0]
    assert r.converged and r.status == "converged"
    assert abs(r.cost - crocoddyl_optimum["cost"]) <= 1e-6 * crocoddyl_optimum["cost"]
    np.testing.assert_allclose(r.us, crocoddyl_optimum["us"], atol=1e-3 * np.abs(crocoddyl_optimum["us"]).max())


@pytest.mark.parametrize("solver", ["fddp", "ddp", "ddp2"])
def test_arm_solution_is_stationary(arm, solved, solver):
    """Without Crocoddyl: the three agree and the gradient of J(U) vanishes at the solution
    (relative to the gradient at the initial guess)."""
    r = solved[solver] if solver != "ddp2" else solved[solver][0]
    ref = solved["fddp"]
    assert abs(r.cost - ref.cost) <= 1e-6 * ref.cost
    assert r.max_gap <= 1e-9
    xs0, us0 = arm.initial_guess()
    g0 = single_shooting_lq(arm, arm.rollout(us0), us0).g
    g = single_shooting_lq(arm, arm.rollout(r.us), r.us).g
    assert np.linalg.norm(g) <= 1e-5 * np.linalg.norm(g0)
    np.testing.assert_allclose(r.xs, arm.rollout(r.us), atol=1e-9)


def test_second_order_ddp_falls_back_then_converges_quadratically(solved):
    """Far from the optimum the exact-Hessian model is indefinite and the Gauss-Newton step
    is taken; the last iterations are Newton steps of full length."""
    r, solver = solved["ddp2"]
    assert len(solver.models) == r.iterations
    assert solver.models[0] == "gauss-newton" and solver.models[-1] == "newton"
    tail = r.history[-3:]
    assert all(h["step"] == 1.0 for h in tail)
    assert r.iterations < solved["ddp"].iterations  # Newton's local rate pays off


def test_history_and_callbacks(arm):
    records = []
    r = FDDP(arm, callbacks=[lambda solver, rec: records.append(dict(rec))]).solve()
    assert len(r.history) == r.iterations == len(records)
    assert records == r.history
    assert [h["iter"] for h in r.history] == list(range(1, r.iterations + 1))
    for h in r.history:
        assert HISTORY_KEYS <= set(h)
        assert 0.0 <= h["step"] <= 1.0 and h["reg"] > 0 and h["time_s"] >= 0
    assert r.history[-1]["cost"] == pytest.approx(r.cost, rel=1e-14)
    assert r.history[-1]["stop"] < 1e-9 <= r.history[0]["stop"]
    assert r.status in STATUSES and r.summary()["status"] == "converged"
    assert np.isfinite(r.solve_time_s) and r.solve_time_s >= 0 and r.solver == "fddp"  # present, not a speed


def test_ddp_cost_never_increases(solved):
    r = solved["ddp"]
    costs = [h["cost"] for h in r.history]
    assert all(b <= a for a, b in zip(costs, costs[1:]))


def test_fddp_closes_gaps_from_a_gapped_warm_start():
    problem = arm_problem(T=30)
    rng = np.random.default_rng(70)
    xs0, us0 = problem.initial_guess()
    us = us0 + 0.5 * rng.standard_normal(us0.shape)
    xs = problem.state.integrate(problem.rollout(us), 0.2 * rng.standard_normal((31, problem.state.ndx)))
    data = problem.create_data()
    problem.calc(data, xs, us)
    assert np.abs(data.fs).max() > 0.05  # really gapped
    r = FDDP(problem, max_iter=200).solve(xs, us)
    assert r.converged and r.max_gap <= 1e-9 * max(1.0, np.abs(r.xs).max())
    problem.calc(data, r.xs, r.us)
    assert np.abs(data.fs).max() <= 1e-9 * max(1.0, np.abs(r.xs).max())  # recomputed outside the solver
    cold = FDDP(problem, max_iter=200).solve()
    assert r.cost == pytest.approx(cold.cost, rel=1e-6)
    # DDP rolls a gapped warm start out first: its iterates have no gaps
    d = DDP(problem, max_iter=1).solve(xs, us)
    np.testing.assert_allclose(d.xs, problem.rollout(d.us), atol=1e-12 * max(1.0, np.abs(d.xs).max()))


def test_iteration_budgets_and_statuses():
    problem = arm_problem(T=20)
    xs0, us0 = problem.initial_guess()
    r0 = FDDP(problem, max_iter=0).solve()
    assert r0.iterations == 0 and r0.history == [] and not r0.converged and r0.status == "max_iter"
    np.testing.assert_array_equal(r0.xs, xs0)
    np.testing.assert_array_equal(r0.us, us0)
    assert r0.cost == pytest.approx(problem.calc(problem.create_data(), xs0, us0), rel=1e-14)
    r1 = FDDP(problem).solve(max_iter=1)
    assert r1.iterations == 1 and len(r1.history) == 1 and r1.status == "max_iter" and not r1.converged
    assert r1.cost < r0.cost
    assert "max_iter = 1" in r1.message
    # max_iter=1 twice, warm-started, is the same path as max_iter=2
    r2 = FDDP(problem, max_iter=2).solve()
    again = FDDP(problem, max_iter=1).solve(r1.xs, r1.us)
    assert again.cost == pytest.approx(r2.cost, rel=1e-9)
    with pytest.raises(InputError, match="max_iter"):
        FDDP(problem, max_iter=-1)
    with pytest.raises(InputError, match="max_iter"):
        FDDP(problem).solve(max_iter=True)
    with pytest.raises(InputError, match="reg_min <= reg_init"):
        FDDP(problem, options=SolverOptions(reg_init=1e-12))
    with pytest.raises(InputError, match=r"\(T\+1, nx\)"):
        FDDP(problem).solve(xs0[:5], us0)


def test_shifted_warm_start():
    problem = arm_problem(T=40)
    cold = FDDP(problem, max_iter=200).solve()
    xs, us = cold.shifted()
    np.testing.assert_array_equal(xs[:-1], cold.xs[1:])
    np.testing.assert_array_equal(xs[-1], cold.xs[-1])
    np.testing.assert_array_equal(us[:-1], cold.us[1:])
    # MPC: the robot moved one knot ahead; the problem restarts there
    problem.x0[:] = cold.xs[1]
    warm = FDDP(problem, max_iter=200).solve(xs, us)
    fresh = FDDP(problem, max_iter=200).solve()
    assert warm.converged and warm.iterations < fresh.iterations
    assert warm.cost == pytest.approx(fresh.cost, rel=1e-6)


@pytest.mark.parametrize("name", ["kinova", "panda"])
def test_reaching_other_robots_matches_crocoddyl(name):
    """A short reach (T = 30) on kinova (nq != nv: the Lie-group paths of the forward pass
    and of the second-order model) and the finger-locked panda."""
    pytest.importorskip("crocoddyl")
    r = robot(name)
    model, st = r.model, StateMultibody(r.model)
    x0 = np.concatenate([r.q0, np.zeros(model.nv)])
    fid = ee_frame(name)
    d = model.createData()
    pin.framesForwardKinematics(model, d, r.q0)
    target, R = d.oMf[fid].translation + [0.1, -0.1, 0.1], d.oMf[fid].rotation.copy()
    spec = [{"kind": "frame_placement", "frame": model.frames[fid].name, "translation": list(target),
             "rotation": R.tolist(), "weight": 1.0, "terminal_weight": 1e3},
            {"kind": "state", "weight": 1e-1}, {"kind": "control", "weight": 1e-1}]
    rc, tc = CostSum(st, st.nv), CostSum(st, st.nv)
    rc.add("goal", FramePlacementResidual(st, st.nv, fid, target, R), 1.0)
    rc.add("x", StateResidual(st, st.nv, x0), 0.1)
    rc.add("u", ControlResidual(st, st.nv), 0.1)
    tc.add("goal", FramePlacementResidual(st, st.nv, fid, target, R), 1e3)
    dyn = ForwardDynamics(st)
    problem = ShootingProblem(x0, ActionModel(dyn, rc, 0.01), ActionModel(dyn, tc, terminal=True), 30)
    xs0, us0 = problem.initial_guess()
    croc = oracle.solve_fddp(oracle.build_crocoddyl_problem(model, x0, 30, 0.01, spec), max_iter=200,
                             init_xs=list(xs0), init_us=list(us0))
    assert croc["converged"]
    for solver in (FDDP(problem), DDP(problem), DDP(problem, second_order=True)):
        res = solver.solve()
        assert res.converged, solver.name
        assert abs(res.cost - croc["cost"]) <= 1e-6 * croc["cost"], solver.name


def test_failure_statuses():
    problem = arm_problem(T=10)
    xs, us = problem.initial_guess()
    bad = us.copy()
    bad[3] = 1e300  # overflows the dynamics: nothing to iterate on
    for solver in (FDDP(problem), DDP(problem)):
        r = solver.solve(xs, bad)
        assert r.status == "non_finite" and not r.converged and r.iterations == 0
        assert "non-finite" in r.message
    # no step length can pass the acceptance test and the regularization cannot grow: from
    # the default guess the full Gauss-Newton step raises the cost by thousands where the
    # model predicts a decrease (far from round-off, unlike a vanishing step length)
    r = FDDP(problem, alphas=(1.0,), reg_max=1e-9).solve(xs, us)
    assert r.status == "line_search_failed" and not r.converged and r.iterations == 1
    assert r.history[0]["dV"] < -100.0 < 0.0 < r.history[0]["dV_exp"]
    assert set(STATUSES) >= {"converged", "max_iter", "non_finite", "line_search_failed"}


class _NanCrossTerm(ControlResidual):
    """A control residual whose Gauss-Newton terms leave a NaN in Lxu alone (as a
    hand-written add_gauss_newton may): Lx, Lxx, Lu, Luu stay finite."""

    def add_gauss_newton(self, data, w, L):
        super().add_gauss_newton(data, w, L)
        L.Lxu[3, 0, 0] = np.nan


def test_a_non_finite_cross_term_is_reported_as_such():
    """A NaN only in Lxu stops the solve as non_finite, not as a failed factorization."""
    problem = arm_problem(T=10)
    problem.running_models[0].costs.add("nan", _NanCrossTerm(problem.state, problem.nu), 1.0)
    for solver in (FDDP(problem), DDP(problem)):
        r = solver.solve()
        assert r.status == "non_finite" and r.iterations == 0, (solver.name, r.status, r.message)
        assert "non-finite" in r.message


@pytest.mark.parametrize("name", ["Lx", "Lxx", "Fx", "Fu", "Lu", "Lxu", "Luu", "fs"])
def test_the_derivatives_check_sees_one_bad_entry_of_any_array(name):
    """A single inf or NaN in any derivative stack or the gaps fails the check; finite
    entries so large that a.a overflows (its first test) do not."""
    from pinddp.solvers.base import _finite_derivatives
    problem = arm_problem(T=10)
    data = problem.create_data()
    problem.calc_diff(data, *problem.initial_guess())
    assert _finite_derivatives(data)
    a = getattr(data, name)
    flat = a.reshape(-1)
    assert np.shares_memory(flat, a)  # (a view: the entries set below are the data's)
    i = flat.size // 2
    for value, finite in ((1e200, True), (-1e300, True), (np.inf, False), (-np.inf, False), (np.nan, False)):
        old = flat[i]
        flat[i] = value
        assert _finite_derivatives(data) is finite, (name, value)
        flat[i] = old


def test_the_loop_parts_compose():
    """`solve` is `start`, then per iteration `compute_direction`, `try_step`,
    `update_regularization`, `record`, `stopping_criteria`, then `finish`: a loop written
    from the parts (as a new solver would) gives the same iterates, bit for bit."""
    problem = arm_problem(T=30)
    ref = FDDP(problem, max_iter=100).solve()
    s = FDDP(problem)
    run = s.start(*problem.warm_start(), 100)
    for it in range(1, 101):
        d = s.compute_direction(run)
        step = s.try_step(run, d)
        s.update_regularization(step)
        s.record(run, it, d, step)
        if s.stopping_criteria(run, d, step):
            break
    res = s.finish(run)
    assert res.status == ref.status == "converged" and res.iterations == ref.iterations
    assert res.cost == ref.cost and np.array_equal(res.us, ref.us) and np.array_equal(res.K, ref.K)
    assert [h["cost"] for h in res.history] == [h["cost"] for h in ref.history]


def test_linearization_is_the_iterates_after_every_iteration():
    """A full-step trial linearizes its own trajectory on the way (speculation: most are
    accepted). When it is rejected, whether a shorter step is then accepted or none is,
    the derivatives the next backward pass reads must be those of the iterate: checked
    after every iteration against a fresh calc_diff. Step lengths (1, 1/2) only, from the
    default guess, give all three cases within a few iterations. (After the converged
    iteration no backward pass follows, and the solver does not linearize there.)"""
    problem = arm_problem(T=30)
    seen, mismatches = [], []

    def check(solver, record):
        fresh = problem.create_data()
        problem.calc_diff(fresh, solver.xs, solver.us)
        bad = [name for name in ("Lx", "Lxx", "Lu", "Luu", "Lxu", "Fx", "Fu")
               if not np.allclose(getattr(solver.data, name), getattr(fresh, name), rtol=1e-9, atol=1e-9)]
        mismatches.append(bad)
        assert fresh.cost.sum() == pytest.approx(record["cost"], rel=1e-12)
        seen.append(record["step"])

    res = FDDP(problem, alphas=(1.0, 0.5), callbacks=[check], max_iter=60).solve()
    assert res.converged
    assert all(not bad for bad in mismatches[:-1]), [(i + 1, bad) for i, bad in enumerate(mismatches) if bad]
    assert mismatches[-1]  # the converged iteration's step was not linearized (nothing reads it)
    pairs = list(zip(seen, seen[1:]))
    assert (1.0, 1.0) in pairs  # a speculative step accepted
    assert (1.0, 0.5) in pairs or (1.0, 0.0) in pairs  # a speculative trial rejected
    assert 0.0 in seen  # an iteration in which no step was accepted


def test_speculation_policy():
    """The full-step trial is linearized on the way (speculation) while the last two steps'
    fits (actual / expected cost decrease), extrapolated, pass the acceptance test, while
    the model expects the full step to remove less than half the cost, and never in the
    last iteration: from the static default guess (expected: about 90% of the cost) the
    first trial is not; from near the solution it is. The results do not depend on it."""
    problem = arm_problem(T=30)

    def solve(xs=None, us=None, allow=True):
        solver, speculated = FDDP(problem), []  # per iteration: whether its full-step trial was
        forward = solver.forward_pass

        def spy(xs, us, fs, alpha, feasible, derivatives=False):
            derivatives = derivatives and allow  # allow=False: never speculate
            if alpha == 1.0:
                speculated.append(derivatives)
            return forward(xs, us, fs, alpha, feasible, derivatives)

        solver.forward_pass = spy
        res = solver.solve(xs, us)
        assert res.converged and len(speculated) == res.iterations
        return res, speculated

    cold, spec = solve()
    assert not spec[0] and any(spec)
    # the fits before iteration i: F[i], F[i + 1] (a perfect one, 1.0, before the first)
    F = [None, 1.0] + [h["dV"] / h["dV_exp"] if h["step"] > 0 and h["dV_exp"] > 0 else None for h in cold.history]
    predicted = [b if a is None or b is None else 2 * b - a for a, b in zip(F, F[1:])]
    assert all(p is not None and p > 0.1 for p, s in zip(predicted, spec) if s)  # 0.1: th_acceptstep
    assert any(p is None or p <= 0.1 for p in predicted[1:len(spec)])  # the rule held one back
    us = cold.us + 1e-4 * np.random.default_rng(8).standard_normal(cold.us.shape)  # near the solution
    warm, spec = solve(problem.rollout(us), us)
    assert spec[0] and not spec[-1]
    assert warm.history[-2]["step"] == 1.0  # so only the last-iteration rule kept it off
    plain, spec = solve(allow=False)  # never speculate: the same iterates
    assert not any(spec)
    assert plain.iterations == cold.iterations
    np.testing.assert_allclose(plain.us, cold.us, rtol=0, atol=1e-9 * max(1.0, np.abs(cold.us).max()))
