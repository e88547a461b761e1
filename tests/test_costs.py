"""Cost sums: total cost = (dt *) sum w/2 |r|^2, gradients Lx / Lu against manifold finite
differences of the cost, Gauss-Newton Hessians = sum w R^T R; switching and errors."""
import numpy as np
import pytest

from _core_helpers import (ROBOTS, all_residuals, assert_jacobian, ee_frame, fd_jacobian, random_states,
                           random_torques, robot)
from pinddp import ActionModel, CostSum, ForwardDynamics, InputError, InverseDynamics, StateMultibody
from pinddp.multibody.residuals import ControlResidual, StateResidual

N, DT = 4, 0.02


def _model(name, terminal, dynamics="forward", seed=40):
    st = StateMultibody(robot(name).model)
    rng = np.random.default_rng(seed)
    dyn = ForwardDynamics(st) if dynamics == "forward" else InverseDynamics(st)
    costs = CostSum(st, dyn.nu)
    weights = {}
    for kind, res in all_residuals(st, dyn.nu, ee_frame(name), rng, with_control=not terminal,
                                   dynamics=dynamics).items():
        weights[kind] = float(rng.uniform(0.5, 3.0))
        costs.add(kind, res, weights[kind])
    return st, ActionModel(dyn, costs, dt=DT, terminal=terminal), weights, rng


def _cost(am, X, U):
    d = am.create_data(X.shape[0])
    am.calc(d, X, U)
    return d.cost.copy()


CASES = [(name, "forward") for name in ROBOTS] + [("talos_arm", "inverse"), ("kinova", "inverse")]


@pytest.mark.parametrize("terminal", [False, True], ids=["running", "terminal"])
@pytest.mark.parametrize("name, dynamics", CASES)
def test_cost_sum_gradients(name, terminal, dynamics):
    st, am, weights, rng = _model(name, terminal, dynamics)
    X = random_states(st, N, rng)
    U = None if terminal else (random_torques(st, X, rng) if dynamics == "forward" else rng.standard_normal((N, st.nv)))
    d = am.create_data(N)
    am.calc_diff(d, X, U)
    # cost = (dt *) sum w/2 |r|^2 from the residuals
    scale = 1.0 if terminal else DT
    total = scale * sum(0.5 * w * np.sum(d.costs.residuals[k].r ** 2, axis=1) for k, w in weights.items())
    np.testing.assert_allclose(d.cost, total, rtol=1e-12)
    np.testing.assert_allclose(_cost(am, X, U), d.cost, rtol=1e-12)
    f = lambda x, u: _cost(am, x, u)[:, None]  # noqa: E731
    assert_jacobian(d.Lx[:, None, :], fd_jacobian(f, st, X, U=U), what=f"{name} Lx")
    if not terminal:
        assert_jacobian(d.Lu[:, None, :], fd_jacobian(f, st, X, U=U, wrt="u"), what=f"{name} Lu")
    # Gauss-Newton Hessians: scale * sum w [Rx Ru]^T [Rx Ru], assembled here from the residual Jacobians
    nz = st.ndx + (0 if terminal else st.nv)
    H = np.zeros((N, nz, nz))
    for k, w in weights.items():
        rd = d.costs.residuals[k]
        Z = np.zeros((N, rd.r.shape[1], nz))
        if rd.Rq is not None:
            Z[:, :, : st.nv] = rd.Rq
        if rd.Rv is not None:
            Z[:, :, st.nv: st.ndx] = rd.Rv
        if rd.Ru is not None and not terminal:
            Z[:, :, st.ndx:] = rd.Ru
        H += scale * w * np.matmul(Z.transpose(0, 2, 1), Z)
    np.testing.assert_allclose(d.Lxx, H[:, : st.ndx, : st.ndx], rtol=1e-10, atol=1e-10 * np.abs(H).max())
    if not terminal:
        np.testing.assert_allclose(d.Lxu, H[:, : st.ndx, st.ndx:], atol=1e-10 * np.abs(H).max())
        np.testing.assert_allclose(d.Luu, H[:, st.ndx:, st.ndx:], atol=1e-10 * np.abs(H).max())


def test_quadratic_terms_have_exact_hessians():
    """State (vector space) and control costs are exactly quadratic: Lxx, Luu equal the
    finite differences of the analytic gradients."""
    st = StateMultibody(robot("ur5").model)
    rng = np.random.default_rng(41)
    dyn = ForwardDynamics(st)
    costs = CostSum(st, dyn.nu)
    costs.add("x", StateResidual(st, dyn.nu, st.rand(rng)), 2.0)
    costs.add("u", ControlResidual(st, dyn.nu, rng.standard_normal(dyn.nu)), 3.0)
    am = ActionModel(dyn, costs, dt=DT)
    X = random_states(st, N, rng)
    U = random_torques(st, X, rng)
    d = am.create_data(N)
    am.calc_diff(d, X, U)

    def grad(x, u):
        dd = am.create_data(N)
        am.calc_diff(dd, x, u)
        return np.concatenate([dd.Lx, dd.Lu], axis=1)

    Hx = fd_jacobian(grad, st, X, U=U)
    Hu = fd_jacobian(grad, st, X, U=U, wrt="u")
    assert_jacobian(d.Lxx, Hx[:, : st.ndx], what="Lxx")
    assert_jacobian(d.Luu, Hu[:, st.ndx:], what="Luu")
    np.testing.assert_allclose(d.Lxu, Hu[:, : st.ndx], atol=1e-8)


def test_switching_reweighting_and_errors():
    st, am, weights, rng = _model("talos_arm", terminal=False)
    X = random_states(st, N, rng)
    U = random_torques(st, X, rng)
    c_all = _cost(am, X, U)
    d = am.create_data(N)
    am.calc(d, X, U)
    part = DT * 0.5 * weights["placement"] * np.sum(d.costs.residuals["placement"].r ** 2, axis=1)
    am.costs.set_active("placement", False)
    np.testing.assert_allclose(_cost(am, X, U), c_all - part, rtol=1e-12)
    am.costs.set_active("placement", True)
    am.costs.set_weight("placement", 2 * weights["placement"])
    np.testing.assert_allclose(_cost(am, X, U), c_all + part, rtol=1e-12)
    with pytest.raises(InputError, match="exists already"):
        am.costs.add("placement", am.costs["state"].residual)
    with pytest.raises(InputError, match=">= 0"):
        am.costs.set_weight("state", -1.0)
    with pytest.raises(InputError, match="did you mean 'state'"):
        am.costs["stat"]
    term = CostSum(st, st.nv)
    term.add("u", ControlResidual(st, st.nv), 1.0)
    with pytest.raises(InputError, match="terminal"):
        ActionModel(ForwardDynamics(st), term, terminal=True).create_data(1)


def test_control_gravity_needs_forward_dynamics():
    # with inverse dynamics u is an acceleration: comparing it with g(q) is a unit error
    from pinddp.multibody.residuals import ControlGravityResidual

    st = StateMultibody(robot("talos_arm").model)
    costs = CostSum(st, st.nv)
    costs.add("gravity", ControlGravityResidual(st, st.nv), 1.0)
    ActionModel(ForwardDynamics(st), costs, dt=DT)  # fine
    with pytest.raises(InputError, match="control_gravity.*accelerations.*ControlResidual"):
        ActionModel(InverseDynamics(st), costs, dt=DT)
