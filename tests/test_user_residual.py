"""PythonResidual (pinddp.core.user_residual): a user-written residual, its finite-difference
Jacobian check, its Gauss-Newton cost derivatives, and Crocoddyl's double-pendulum swing-up
(examples/double_pendulum_swingup.py) solved to Crocoddyl's FDDP cost."""
from __future__ import annotations

import pathlib
import runpy
import signal
import sys
import types

import numpy as np
import pytest

import pinddp
from pinddp import (ActionModel, ControlResidual, CostSum, ForwardDynamics, InputError, PythonResidual,
                    StateMultibody)

from _core_helpers import assert_jacobian, fd_cost_hessians, fd_jacobian, random_states

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "double_pendulum_swingup.py"


# the example's functions (run as a module, not as a script: main() is not called)
ex = types.SimpleNamespace(**runpy.run_path(str(EXAMPLE), run_name="double_pendulum_swingup"))


def _states(n, seed):
    """n double-pendulum states: angles in [-pi, pi], velocities N(0, 1) (state.rand gives
    q = 0: its URDF has no position limits)."""
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(-np.pi, np.pi, (n, 2)), rng.standard_normal((n, 2))], axis=1)


@pytest.fixture(scope="module")
def pendulum():
    """(state, nu) of the double pendulum with its first joint actuated."""
    state = StateMultibody(pinddp.load_robot("double_pendulum").model)
    return state, pinddp.Actuation(state, actuated=[0]).nu


def test_check_passes_right_and_names_the_wrong_entry(pendulum):
    state, nu = pendulum
    right = PythonResidual(state, nu, 6, ex.pendulum_value, ex.pendulum_jacobian, name="pendulum")
    assert right.check_jacobians() < 1e-8

    def wrong_jacobian(x, u):
        Rx, _ = ex.pendulum_jacobian(x, u)
        Rx[2, 0] = -np.sin(x[0])  # d(1 - cos q1)/dq1 with the wrong sign
        return Rx, None

    wrong = PythonResidual(state, nu, 6, ex.pendulum_value, wrong_jacobian, name="pendulum")
    with pytest.raises(InputError, match=r"residual 'pendulum': the jacobian's Rx\[2, 0\] = .* finite differences give"):
        wrong.check_jacobians()
    # check=True: every calc_diff compares (a solve would stop at its first derivatives)
    checked = PythonResidual(state, nu, 6, ex.pendulum_value, wrong_jacobian, name="pendulum", check=True)
    X = _states(3, 0)
    with pytest.raises(InputError, match=r"Rx\[2, 0\]"):
        checked.calc_diff(checked.create_data(3), None, X, None)


def test_control_jacobian_checked_and_shapes_refused(pendulum):
    state, nu = pendulum
    W = np.array([[2.0], [-1.0]])

    def value(x, u):
        return np.array([x[0] * u[0], np.sin(u[0])]) + W @ u

    def jacobian(x, u, wrong=False):
        Rx = np.zeros((2, 4))
        Rx[0, 0] = u[0]
        Ru = np.array([[x[0]], [np.cos(u[0])]]) + W
        if wrong:
            Ru[1, 0] += 1e-3
        return Rx, Ru

    r = PythonResidual(state, nu, 2, value, jacobian, uses_u=True, name="mixed")
    assert r.check_jacobians() < 1e-8
    bad = PythonResidual(state, nu, 2, value, lambda x, u: jacobian(x, u, True), uses_u=True, name="mixed")
    with pytest.raises(InputError, match=r"'mixed': the jacobian's Ru\[1, 0\]"):
        bad.check_jacobians()
    short = PythonResidual(state, nu, 3, value, uses_u=True, name="short")
    with pytest.raises(InputError, match=r"'short': value\(x, u\) returned shape \(2,\); expected \(3,\)"):
        short.values(_states(2, 1), np.zeros((2, nu)))
    with pytest.raises(InputError, match="no user jacobian"):
        short.check_jacobians()
    with pytest.raises(InputError, match="value must be a callable"):
        PythonResidual(state, nu, 2, "sin")


def test_manifold_finite_differences():
    """On continuous joints (q = (cos, sin) per joint) the check perturbs through
    state.integrate: the tangent Jacobian passes, the one of q's coordinates does not."""
    state = StateMultibody(pinddp.load_robot("double_pendulum_continuous").model)
    assert state.nq == 4 and state.nv == 2

    def value(x, u):
        return x[:4].copy()

    def tangent(x, u):
        Rx = np.zeros((4, 4))
        Rx[0:2, 0] = -x[1], x[0]  # d(cos t, sin t)/dt = (-sin t, cos t)
        Rx[2:4, 1] = -x[3], x[2]
        return Rx, None

    assert PythonResidual(state, 1, 4, value, tangent).check_jacobians() < 1e-8
    with pytest.raises(InputError, match="finite differences give"):
        PythonResidual(state, 1, 4, value, lambda x, u: (np.eye(4), None)).check_jacobians()
    fd = PythonResidual(state, 1, 4, value)  # no jacobian: finite differences on the manifold
    X = random_states(state, 3, np.random.default_rng(2))
    np.testing.assert_allclose(fd.jacobians(X)[0], np.array([tangent(x, None)[0] for x in X]), atol=1e-9)


def test_batched_equals_per_knot(pendulum):
    state, nu = pendulum

    def values(X, U):
        return np.stack([ex.pendulum_value(x, None) for x in X])

    def jacobians(X, U):
        return np.stack([ex.pendulum_jacobian(x, None)[0] for x in X]), None

    X = _states(5, 3)
    per_knot = PythonResidual(state, nu, 6, ex.pendulum_value, ex.pendulum_jacobian)
    batched = PythonResidual(state, nu, 6, values, jacobians, batched=True)
    d1, d2 = per_knot.create_data(5), batched.create_data(5)
    per_knot.calc_diff(d1, None, X, None)
    batched.calc_diff(d2, None, X, None)
    for a, b in ((d1.r, d2.r), (d1.Rq, d2.Rq), (d1.Rv, d2.Rv)):
        np.testing.assert_array_equal(a, b)
    assert batched.check_jacobians(X) < 1e-8


def test_cost_sum_gauss_newton_matches_finite_differences(pendulum):
    """In a CostSum (weighted activation, a u-dependent term): Lx, Lu are the finite
    differences of the cost; Lxx, Lxu, Luu are w R^T W R with R the finite differences of
    the user's value, and at a zero residual also the finite differences of the gradient."""
    state, nu = pendulum
    dyn = ForwardDynamics(state, pinddp.Actuation(state, actuated=[0]))
    weights = np.array([1.0, 2.0, 3.0, 0.5, 0.1, 0.2])
    goal = PythonResidual(state, nu, 6, ex.pendulum_value, ex.pendulum_jacobian)
    mixed = PythonResidual(state, nu, 1, lambda x, u: np.array([np.sin(x[1]) * u[0]]),
                           lambda x, u: (np.array([[0, np.cos(x[1]) * u[0], 0, 0]]), np.array([[np.sin(x[1])]])),
                           uses_u=True)
    costs = CostSum(state, nu)
    costs.add("goal", goal, 3.0, activation=pinddp.WeightedQuadratic(weights))
    costs.add("mixed", mixed, 2.0)
    costs.add("u", ControlResidual(state, nu), 0.5)
    am = ActionModel(dyn, costs, dt=0.01)
    rng = np.random.default_rng(4)
    X, U = _states(4, 4), rng.standard_normal((4, nu))
    d = am.create_data(4)
    am.calc_diff(d, X, U)

    def cost(Xs, Us):
        dd = am.create_data(Xs.shape[0])
        am.calc(dd, Xs, Us)
        return dd.costs.cost[:, None].copy()

    assert_jacobian(d.Lx[:, None], fd_jacobian(cost, state, X, U=U), rtol=1e-6, what="Lx")
    assert_jacobian(d.Lu[:, None], fd_jacobian(cost, state, X, U=U, wrt="u"), rtol=1e-6, what="Lu")
    Z = {}
    for name, res in (("goal", goal), ("mixed", mixed)):  # [Rx Ru] by finite differences of value
        fx = fd_jacobian(lambda Xs, Us: res.values(Xs, Us), state, X, U=U)
        fu = fd_jacobian(lambda Xs, Us: res.values(Xs, Us), state, X, U=U, wrt="u")
        Z[name] = np.concatenate([fx, fu], axis=2)
    Zu = np.concatenate([np.zeros((4, nu, state.ndx)), np.tile(np.eye(nu), (4, 1, 1))], axis=2)
    H = 0.01 * (3.0 * Z["goal"].transpose(0, 2, 1) @ (weights[:, None] * Z["goal"])
                + 2.0 * Z["mixed"].transpose(0, 2, 1) @ Z["mixed"] + 0.5 * Zu.transpose(0, 2, 1) @ Zu)
    n = state.ndx
    assert_jacobian(d.Lxx, H[:, :n, :n], rtol=1e-6, what="Lxx")
    assert_jacobian(d.Lxu, H[:, :n, n:], rtol=1e-6, what="Lxu")
    assert_jacobian(d.Luu, H[:, n:, n:], rtol=1e-6, what="Luu")
    # upright at rest with u = 0 every residual is 0: Gauss-Newton is the exact Hessian
    X0, U0 = np.zeros((2, state.nx)), np.zeros((2, nu))
    d0 = am.create_data(2)
    am.calc_diff(d0, X0, U0)
    Hx, Hu = fd_cost_hessians(am, X0, U0)
    np.testing.assert_allclose(d0.Lxx, Hx[:, :n], atol=1e-7 * np.abs(Hx).max())
    np.testing.assert_allclose(d0.Luu, Hu[:, n:], atol=1e-7 * np.abs(Hu).max())


def _crocoddyl_example_cost(monkeypatch):
    """Crocoddyl 3.2.1's examples/double_pendulum_fwddyn.py run as it is (its default
    guess): (cost, iterations, stop)."""
    import pinocchio  # noqa: F401 - before Crocoddyl

    crocoddyl = pytest.importorskip("crocoddyl")
    path = pathlib.Path(crocoddyl.__file__).parent / "examples" / "double_pendulum_fwddyn.py"
    if not path.exists():
        pytest.skip(f"Crocoddyl's example {path} is not installed")
    monkeypatch.setattr(sys, "argv", [str(path)])
    for var in ("CROCODDYL_DISPLAY", "CROCODDYL_PLOT"):
        monkeypatch.delenv(var, raising=False)
    handler = signal.getsignal(signal.SIGINT)  # the example resets SIGINT
    try:
        solver = runpy.run_path(str(path), run_name="crocoddyl_example")["solver"]
    finally:
        signal.signal(signal.SIGINT, handler)
    return float(solver.cost), int(solver.iter), float(solver.stop)


def test_swingup_matches_crocoddyl_fddp(monkeypatch):
    croc_cost, croc_iter, croc_stop = _crocoddyl_example_cost(monkeypatch)
    assert croc_stop < 1e-9  # Crocoddyl converged
    # the example's own Crocoddyl build is that problem
    assert ex.crocoddyl_solve()[0] == pytest.approx(croc_cost, rel=1e-12)
    _, problem = ex.build_problem()
    result = pinddp.FDDP(problem, max_iter=200).solve(*ex.crocoddyl_guess(problem))
    assert result.converged
    assert result.cost == pytest.approx(croc_cost, rel=1e-6)
    np.testing.assert_allclose(result.xs[-1], 0.0, atol=1e-2)  # upright at rest
