"""The Riccati backward pass against dense linear algebra on the stacked controls
(pinddp.bench.dense): the DDP step is the Gauss-Newton step, with or without gaps; the dense
gradient is the gradient of J(U); with exact Hessians and costates it is Newton's step."""
import numpy as np
import pytest

from _core_helpers import arm_problem, fd_jacobian
import pinddp.core.backward as backward_module
from pinddp import FDDP, SolverError
from pinddp.core.backward import RiccatiBuffers, backward_pass
from pinddp.bench.dense import ddp_step, exact_hessian, newton_step, single_shooting_lq


@pytest.fixture(scope="module")
def arm10():
    return arm_problem(T=10)


def _random_controls(problem, rng, scale=1.0):
    return problem.quasi_static() + scale * rng.standard_normal((problem.T, problem.nu))


def test_ddp_step_equals_dense_newton_step_feasible(arm10):
    rng = np.random.default_rng(60)
    us = _random_controls(arm10, rng)
    xs = arm10.rollout(us)
    dU_dense = newton_step(arm10, xs, us)
    dU_ddp = ddp_step(arm10, xs, us)
    assert np.abs(dU_dense).max() > 1e-2  # a real step
    np.testing.assert_allclose(dU_ddp, dU_dense, rtol=0, atol=1e-8 * np.abs(dU_dense).max())


def test_ddp_step_equals_dense_newton_step_with_gaps(arm10):
    rng = np.random.default_rng(61)
    us = _random_controls(arm10, rng)
    xs = arm10.state.integrate(arm10.rollout(us), 0.1 * rng.standard_normal((11, 14)))
    dX_ddp, dU_ddp = ddp_step(arm10, xs, us, return_states=True)
    dU_dense = newton_step(arm10, xs, us)
    np.testing.assert_allclose(dU_ddp, dU_dense, rtol=0, atol=1e-8 * np.abs(dU_dense).max())
    lq = single_shooting_lq(arm10, xs, us)
    np.testing.assert_allclose(dX_ddp.reshape(-1), lq.G @ dU_dense.reshape(-1) + lq.c, atol=1e-8)
    # the step closes the gaps of the linearized dynamics: dX[0] = fs[0]
    d = arm10.create_data()
    arm10.calc(d, xs, us)
    np.testing.assert_allclose(dX_ddp[0], d.fs[0], atol=1e-14)


def test_dense_gradient_is_the_gradient_of_J(arm10):
    """At a rollout, g (sensitivities through Fx, Fu) = dJ/dU by finite differences of
    J(U) = cost(rollout(U), U)."""
    rng = np.random.default_rng(62)
    us = _random_controls(arm10, rng)
    lq = single_shooting_lq(arm10, arm10.rollout(us), us)
    data = arm10.create_data()

    def J(U):
        return arm10.calc(data, arm10.rollout(U), U)

    eps = 1e-6
    g_fd = np.zeros(us.size)
    for j in range(us.size):
        e = np.zeros(us.size)
        e[j] = eps
        g_fd[j] = (J(us + e.reshape(us.shape)) - J(us - e.reshape(us.shape))) / (2 * eps)
    assert np.linalg.norm(lq.g - g_fd) <= 1e-6 * np.linalg.norm(lq.g)
    # the Riccati expected improvement equals the dense model's decrease
    dU = newton_step(arm10, arm10.rollout(us), us).reshape(-1)
    R = RiccatiBuffers.allocate(10, 14, 7)
    arm10.calc_diff(data, arm10.rollout(us), us)
    assert backward_pass(data.Fx, data.Fu, data.Lx, data.Lu, data.Lxx, data.Lxu, data.Luu, data.fs, 0.0, R) == -1
    ric = float(np.einsum("ti,tij,tj->", R.k, R.Quu, R.k)) / 2
    dense = -(lq.g @ dU + 0.5 * dU @ lq.H @ dU)
    assert ric == pytest.approx(dense, rel=1e-8)


def test_second_order_ddp_with_costates_is_newton():
    """SecondOrderModel's dynamics and cost Hessians, contracted with the costates, make
    the Riccati step solve the exact Newton system of J(U) (dense FD Hessian)."""
    problem = arm_problem(T=4)
    base = FDDP(problem, max_iter=50).solve()
    rng = np.random.default_rng(63)
    us = base.us + 0.3 * rng.standard_normal(base.us.shape)
    xs = problem.rollout(us)
    g = single_shooting_lq(problem, xs, us).g
    H = exact_hessian(problem, us)
    assert np.linalg.eigvalsh(H).min() > 0  # a convex Newton model here
    dU = ddp_step(problem, xs, us, second_order=True, costates=True).reshape(-1)
    assert np.linalg.norm(H @ dU + g) <= 1e-6 * np.linalg.norm(g)
    # the Gauss-Newton step does not solve it: the curvature terms matter
    dU_gn = ddp_step(problem, xs, us).reshape(-1)
    assert np.linalg.norm(H @ dU_gn + g) > 1e-3 * np.linalg.norm(g)


def test_backward_pass_reports_the_failing_knot(arm10):
    rng = np.random.default_rng(64)
    us = _random_controls(arm10, rng)
    data = arm10.create_data()
    arm10.calc_diff(data, arm10.rollout(us), us)
    Luu = data.Luu.copy()
    Luu[6] -= 1e3 * np.eye(7)  # make knot 6 indefinite
    R = RiccatiBuffers.allocate(10, 14, 7)
    fail = backward_pass(data.Fx, data.Fu, data.Lx, data.Lu, data.Lxx, data.Lxu, Luu, data.fs, 0.0, R)
    assert fail == 6
    # the failed plain pass left the buffers symmetrizing: the next pass starts so, and
    # gives what a symmetrized pass gives (a fresh buffer's plain pass: round-off apart)
    assert R.symmetrize
    assert backward_pass(data.Fx, data.Fu, data.Lx, data.Lu, data.Lxx, data.Lxu, Luu, data.fs, 1e4, R) == -1
    assert R.symmetrize
    fresh = RiccatiBuffers.allocate(10, 14, 7)
    assert backward_pass(data.Fx, data.Fu, data.Lx, data.Lu, data.Lxx, data.Lxu, Luu, data.fs, 1e4, fresh) == -1
    assert not fresh.symmetrize
    np.testing.assert_allclose(R.K, fresh.K, rtol=1e-9, atol=1e-12 * np.abs(fresh.K).max())
    solver = FDDP(arm10)  # a solve starts plain again (this one never needs to symmetrize)
    solver.riccati.symmetrize = True
    solver.solve(max_iter=2)
    assert not solver.riccati.symmetrize
    with pytest.raises(SolverError, match="not positive definite"):
        newton_step(arm10, arm10.rollout(us), us, reg=-1e6)


def test_the_symmetrized_retry_starts_from_the_loaded_stacks(arm10, monkeypatch):
    """The recursion turns the loaded cost stacks into Q in place, so the retry after a
    failed plain pass must load them again: a plain pass made to fail after its whole
    sweep, then the retry, gives a fresh symmetrized pass's policy to the bit."""
    us = _random_controls(arm10, np.random.default_rng(65))
    data = arm10.create_data()
    arm10.calc_diff(data, arm10.rollout(us), us)
    args = (data.Fx, data.Fu, data.Lx, data.Lu, data.Lxx, data.Lxu, data.Luu, data.fs, 1e-6)
    recursion, calls = backward_module._recursion, []

    def plain_fails(ws, fs, second_order, symmetric):
        fail = recursion(ws, fs, second_order, symmetric)
        calls.append(symmetric)
        return fail if symmetric else 0

    monkeypatch.setattr(backward_module, "_recursion", plain_fails)
    R = RiccatiBuffers.allocate(10, 14, 7)
    assert backward_pass(*args, R) == -1 and calls == [False, True]
    fresh = RiccatiBuffers.allocate(10, 14, 7)
    fresh.symmetrize = True
    assert backward_pass(*args, fresh) == -1 and calls == [False, True, True]
    np.testing.assert_array_equal(R.K, fresh.K)
    np.testing.assert_array_equal(R.k, fresh.k)
    np.testing.assert_array_equal(R.Vxx, fresh.Vxx)


@pytest.mark.parametrize("knot, where, fails", [(6, "Lxx", 5), (0, "Lx", 0), (9, "Fx", 9), (3, "Lu", 3)])
def test_backward_pass_reports_the_knot_of_a_non_finite_value(arm10, knot, where, fails):
    """nan in one knot's inputs: the pass fails at the first knot whose policy it reaches
    (the Cholesky factorization or the check after the sweep, whichever LAPACK's
    factorization does with a nan). A nan in Lxx[0, 0] reaches it through V, one knot
    earlier; anywhere else it reaches the knot's own Quu or Qu."""
    us = _random_controls(arm10, np.random.default_rng(66))
    data = arm10.create_data()
    arm10.calc_diff(data, arm10.rollout(us), us)
    args = {name: getattr(data, name).copy() for name in ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")}
    args[where][knot].flat[0] = np.nan
    R = RiccatiBuffers.allocate(10, 14, 7)
    fail = backward_pass(args["Fx"], args["Fu"], args["Lx"], args["Lu"], args["Lxx"], args["Lxu"], args["Luu"],
                         data.fs, 0.0, R)
    assert fail == fails
    args[where][knot].flat[0] = 0.0
    assert backward_pass(args["Fx"], args["Fu"], args["Lx"], args["Lu"], args["Lxx"], args["Lxu"], args["Luu"],
                         data.fs, 0.0, R) == -1


def test_fd_helper_sanity():
    """The FD helper differentiates a known linear map exactly (guards the other tests)."""
    problem = arm_problem(T=2)
    st = problem.state
    A = np.random.default_rng(65).standard_normal((3, st.ndx))
    X = np.tile(problem.x0, (2, 1))
    J = fd_jacobian(lambda x, u: st.diff(X, x) @ A.T, st, X)
    np.testing.assert_allclose(J, np.broadcast_to(A, J.shape), atol=1e-8)


def test_the_loops_dot_is_numpys_product_into_out():
    # pinddp.core.linalg.dot (np.dot without its dispatcher) writes the same bits as
    # np.dot into a C-contiguous `out`, for the matrix-matrix and matrix-vector shapes of
    # the per-knot loops
    from pinddp.core.linalg import dot

    rng = np.random.default_rng(3)
    for a, b in (((49, 37), (37, 37)), ((12, 36), (36,)), ((37, 12), (12, 37))):
        A, B = rng.standard_normal(a), rng.standard_normal(b)
        out, ref = np.empty((a[0],) + b[1:]), np.empty((a[0],) + b[1:])
        assert dot(A, B, out) is out
        np.dot(A, B, ref)
        assert np.array_equal(out, ref)
