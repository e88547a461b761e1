"""Cost sums: total cost = (dt *) sum w/2 |r|^2, gradients Lx / Lu against manifold finite
differences of the cost, Gauss-Newton Hessians = sum w R^T R; switching and errors; solves
with weighted / barrier activations (their derivatives: tests/test_activations.py)."""
import numpy as np
import pytest

from _core_helpers import (ARM_FRAME, ARM_Q0, ARM_TARGET, ROBOTS, all_residuals, assert_jacobian, ee_frame,
                           fd_cost_hessians, fd_jacobian, random_states, random_torques, robot)
from pinddp import (FDDP, ActionModel, CostSum, ForwardDynamics, FramePlacementResidual, InputError,
                    InverseDynamics, QuadraticBarrier, ShootingProblem, StateMultibody, WeightedQuadratic)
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
    Hx, Hu = fd_cost_hessians(am, X, U)
    assert_jacobian(d.Lxx, Hx[:, : st.ndx], what="Lxx")
    assert_jacobian(d.Luu, Hu[:, st.ndx:], what="Luu")
    np.testing.assert_allclose(d.Lxu, Hu[:, : st.ndx], atol=1e-8)  # separate x and u costs: both exactly 0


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


def _arm(T=50, extra=None):
    """Crocoddyl's arm-manipulation costs on talos_arm, plus `extra(state, nu, x0)` -> {name:
    (residual, weight, activation)} running terms."""
    st = StateMultibody(robot("talos_arm").model)
    dyn = ForwardDynamics(st)
    x0 = np.concatenate([ARM_Q0, np.zeros(st.nv)])
    fid = st.model.getFrameId(ARM_FRAME)
    rc, tc = CostSum(st, dyn.nu), CostSum(st, dyn.nu)
    rc.add("goal", FramePlacementResidual(st, dyn.nu, fid, ARM_TARGET), 1.0)
    rc.add("ureg", ControlResidual(st, dyn.nu), 1e-1)
    for name, (res, w, act) in extra(st, dyn.nu, x0).items():
        rc.add(name, res, w, activation=act)
    tc.add("goal", FramePlacementResidual(st, dyn.nu, fid, ARM_TARGET), 1e3)
    return ShootingProblem(x0, ActionModel(dyn, rc, 0.01), ActionModel(dyn, tc, terminal=True), T)


def test_solves_with_activations():
    """A uniformly weighted quadratic is the quadratic with the weight folded in (to round-off);
    a barrier whose box holds the whole solve adds exact zeros (bit-identical solve); a box on
    the velocities of the first six joints holds them near it (a soft bound) at the running knots."""
    def plain(st, nu, x0):
        return {"xreg": (StateResidual(st, nu, x0), 0.1, None)}

    def weighted(st, nu, x0):
        return {"xreg": (StateResidual(st, nu, x0), 0.05, WeightedQuadratic(np.full(st.ndx, 2.0)))}

    def wide_box(st, nu, x0):
        box = QuadraticBarrier(np.full(st.ndx, -1e6), np.full(st.ndx, 1e6))
        return {**plain(st, nu, x0), "box": (StateResidual(st, nu, x0), 10.0, box)}

    def v_box(st, nu, x0):
        ub = np.concatenate([np.full(st.nv, np.inf), np.full(st.nv - 1, 2.0), [np.inf]])
        return {**plain(st, nu, x0), "vbox": (StateResidual(st, nu, x0), 1e2, QuadraticBarrier(-ub, ub))}

    res = {f.__name__: FDDP(_arm(extra=f)).solve() for f in (plain, weighted, wide_box, v_box)}
    ref = res["plain"]
    assert ref.converged
    assert res["weighted"].iterations == ref.iterations
    np.testing.assert_allclose(res["weighted"].cost, ref.cost, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(res["weighted"].xs), np.asarray(ref.xs), rtol=1e-8, atol=1e-10)
    assert res["wide_box"].iterations == ref.iterations and res["wide_box"].cost == ref.cost
    np.testing.assert_array_equal(np.asarray(res["wide_box"].xs), np.asarray(ref.xs))
    nq, nv = robot("talos_arm").model.nq, robot("talos_arm").model.nv
    boxed = slice(nq, nq + nv - 1)  # the velocities of the first six joints
    v_free = np.abs(np.asarray(ref.xs)[:-1, boxed]).max()  # running knots
    v_boxed = np.abs(np.asarray(res["v_box"].xs)[:-1, boxed]).max()
    assert res["v_box"].converged and v_free > 2.0 * 3
    assert v_boxed < 2.0 + 0.25 * (v_free - 2.0), (v_free, v_boxed)
