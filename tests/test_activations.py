"""Activations (pinddp.core.activations): values, gradients Ar and diagonal Hessians Arr
against hand computations, finite differences and Crocoddyl's activation models; the
bounds' edges; cost sums with weighted / barrier terms against finite differences of
the total cost; the explicit Quadratic() against the default path; bad input."""
import numpy as np
import pytest

from _core_helpers import assert_jacobian, ee_frame, fd_cost_hessians, fd_jacobian, random_states, random_torques, robot
from pinddp import (ActionModel, ControlResidual, CostSum, ForwardDynamics, FramePlacementResidual,
                    InputError, Quadratic, QuadraticBarrier, StateMultibody, StateResidual,
                    WeightedQuadratic, WeightedQuadraticBarrier)

INF = np.inf
LB = np.array([-1.0, 0.0, -INF, -0.5, -INF])
UB = np.array([1.0, 2.0, 0.5, INF, INF])
W = np.array([4.0, 9.0, 2.0, 0.5, 3.0])


def _activations():
    return {"quadratic": Quadratic(), "weighted": WeightedQuadratic(W), "barrier": QuadraticBarrier(LB, UB),
            "weighted_barrier": WeightedQuadraticBarrier(LB, UB, W)}


def _eval(act, r):
    r = np.atleast_2d(np.asarray(r, dtype=float))
    d = act.create_data(r.shape[0], r.shape[1])
    a = act.calc(d, r).copy()
    act.calc_diff(d, r)
    np.testing.assert_array_equal(d.a, a)  # calc_diff writes the value too
    return d.a.copy(), d.Ar.copy(), d.Arr.copy()


def _away_from_edges(rng, N):
    """Residuals (N, 5) with rows inside and outside the bounds, none within 0.05 of an edge."""
    r = rng.uniform(-3.0, 3.0, (N, LB.size))
    edges = np.concatenate([LB[np.isfinite(LB)], UB[np.isfinite(UB)]])
    for e in edges:
        near = np.abs(r - e) < 0.05
        r[near] += 0.2
    return r


def test_hand_values():
    r = np.array([1.5, -0.5, 1.0, -1.0, 7.0])
    e = np.array([0.5, -0.5, 0.5, -0.5, 0.0])  # violations of [LB, UB]
    on = np.array([1.0, 1.0, 1.0, 1.0, 0.0])
    expected = {
        "quadratic": (0.5 * r @ r, r, np.ones(5)),
        "weighted": (0.5 * np.sum(W * r * r), W * r, W),
        "barrier": (0.5 * e @ e, e, on),
        "weighted_barrier": (0.5 * np.sum(W * e * e), W * e, W * on),
    }
    for name, act in _activations().items():
        a, Ar, Arr = _eval(act, r)
        want_a, want_Ar, want_Arr = expected[name]
        np.testing.assert_allclose(a, [want_a], rtol=1e-15, err_msg=name)
        np.testing.assert_allclose(Ar[0], want_Ar, rtol=1e-15, err_msg=name)
        np.testing.assert_allclose(Arr[0], want_Arr, rtol=1e-15, err_msg=name)
    # 0.375 = (0.25 * 3 + 0.25) / 2, 0.5 * (4 + 9 + 2 + 0.5) / 4: worked by hand
    np.testing.assert_allclose(_eval(_activations()["barrier"], r)[0], [0.5], rtol=1e-15)
    np.testing.assert_allclose(_eval(_activations()["weighted_barrier"], r)[0], [15.5 / 8], rtol=1e-15)


@pytest.mark.parametrize("name", list(_activations()))
def test_finite_differences(name):
    act = _activations()[name]
    rng = np.random.default_rng(7)
    r = _away_from_edges(rng, 6)
    a, Ar, Arr = _eval(act, r)
    eps = 1e-6
    Ar_fd, H_fd = np.zeros_like(r), np.zeros((6, 5, 5))
    for j in range(5):
        dr = np.zeros(5)
        dr[j] = eps
        ap, Arp, _ = _eval(act, r + dr)
        am, Arm, _ = _eval(act, r - dr)
        Ar_fd[:, j] = (ap - am) / (2 * eps)
        H_fd[:, :, j] = (Arp - Arm) / (2 * eps)
    np.testing.assert_allclose(Ar, Ar_fd, rtol=1e-7, atol=1e-7 * np.abs(Ar).max())
    H = np.zeros((6, 5, 5))
    H[:, np.arange(5), np.arange(5)] = Arr
    np.testing.assert_allclose(H, H_fd, atol=1e-7 * np.abs(H).max())  # diagonal: off-diagonals are 0


def test_against_crocoddyl():
    croc = pytest.importorskip("crocoddyl")
    bounds = croc.ActivationBounds(LB, UB)
    rng = np.random.default_rng(8)
    r = _away_from_edges(rng, 5)
    r[0] = [-1.0, 2.0, 0.5, -0.5, 0.0]  # on the edges
    ours = _activations()
    theirs = {"quadratic": croc.ActivationModelQuad(5), "weighted": croc.ActivationModelWeightedQuad(W),
              "barrier": croc.ActivationModelQuadraticBarrier(bounds)}
    for name, m in theirs.items():
        a, Ar, Arr = _eval(ours[name], r)
        for t in range(r.shape[0]):
            d = m.createData()
            m.calc(d, r[t])
            m.calcDiff(d, r[t])
            np.testing.assert_allclose(a[t], d.a_value, rtol=1e-14, atol=1e-300, err_msg=name)
            np.testing.assert_allclose(Ar[t], d.Ar, rtol=1e-14, atol=1e-300, err_msg=name)
            np.testing.assert_allclose(Arr[t], np.diag(d.Arr), rtol=1e-14, err_msg=name)
    # Crocoddyl's weighted barrier weights value and gradient by c^2, its Hessian by c:
    # ours with weights w matches its value / gradient with c = sqrt(w) and its Hessian with c = w
    a, Ar, Arr = _eval(ours["weighted_barrier"], r)
    sq = croc.ActivationModelWeightedQuadraticBarrier(bounds, np.sqrt(W))
    lin = croc.ActivationModelWeightedQuadraticBarrier(bounds, W)
    for t in range(r.shape[0]):
        d, dl = sq.createData(), lin.createData()
        sq.calc(d, r[t])
        sq.calcDiff(d, r[t])
        lin.calc(dl, r[t])
        lin.calcDiff(dl, r[t])
        np.testing.assert_allclose(a[t], d.a_value, rtol=1e-14, atol=1e-300)
        np.testing.assert_allclose(Ar[t], d.Ar, rtol=1e-14, atol=1e-300)
        np.testing.assert_allclose(Arr[t], np.diag(dl.Arr), rtol=1e-14)


def test_bound_edges():
    act = QuadraticBarrier([-1.0, 0.0], [1.0, 0.0])
    # on an edge: no value, no gradient, the outside's curvature; just inside: nothing
    a, Ar, Arr = _eval(act, [[-1.0, 0.0], [1.0, 0.0], [-1.0 + 1e-12, 0.0]])
    np.testing.assert_array_equal(a, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(Ar, np.zeros((3, 2)))
    np.testing.assert_array_equal(Arr, [[1.0, 1.0], [1.0, 1.0], [0.0, 1.0]])
    # lower = upper: the quadratic about the bound on both sides
    r = np.array([[0.3, -0.7], [-2.0, 0.25]])
    a_eq, Ar_eq, Arr_eq = _eval(QuadraticBarrier([0.1, 0.1], [0.1, 0.1]), r)
    a_q, Ar_q, Arr_q = _eval(Quadratic(), r - 0.1)
    np.testing.assert_allclose(a_eq, a_q, rtol=1e-15)
    np.testing.assert_allclose(Ar_eq, Ar_q, rtol=1e-15)
    np.testing.assert_array_equal(Arr_eq, Arr_q)
    # the weighted barrier with lower = upper = 0 is the weighted quadratic
    r = np.random.default_rng(9).standard_normal((4, 5))
    for x, y in zip(_eval(WeightedQuadraticBarrier(np.zeros(5), np.zeros(5), W), r), _eval(WeightedQuadratic(W), r)):
        np.testing.assert_allclose(x, y, rtol=1e-15)
    # no bounds at all: nothing, even for huge residuals
    a, Ar, Arr = _eval(QuadraticBarrier([-INF], [INF]), [[1e300], [-1e300]])
    assert np.all(a == 0) and np.all(Ar == 0) and np.all(Arr == 0)


def test_models_are_immutable():
    act = WeightedQuadraticBarrier(LB, UB, W)
    for arr in (act.lower, act.upper, act.weights):
        with pytest.raises(ValueError):
            arr[0] = 0.0
    given = W.copy()
    wq = WeightedQuadratic(given)
    given[0] = 100.0  # the caller's array is copied
    assert wq.weights[0] == W[0]


def test_bad_input():
    with pytest.raises(InputError, match="same length, got 2 and 3"):
        QuadraticBarrier([0, 0], [1, 1, 1])
    with pytest.raises(InputError, match=r"lower must be <= upper, got lower = 2.0 > upper = 1.0 at index 1"):
        QuadraticBarrier([0, 2], [1, 1])
    with pytest.raises(InputError, match="lower has nan at index 0"):
        QuadraticBarrier([np.nan], [1])
    with pytest.raises(InputError, match="lower has inf at index 0"):
        QuadraticBarrier([INF], [INF])
    with pytest.raises(InputError, match="upper has -inf"):
        QuadraticBarrier([-INF], [-INF])
    with pytest.raises(InputError, match="must have at least one entry"):
        QuadraticBarrier([], [])
    with pytest.raises(InputError, match="lower must have shape"):
        QuadraticBarrier([[0.0]], [[1.0]])
    with pytest.raises(InputError, match=r"weights must be >= 0, got -1.0 at index 1"):
        WeightedQuadratic([1.0, -1.0])
    with pytest.raises(InputError, match="weights has a non-finite entry nan"):
        WeightedQuadratic([np.nan])
    with pytest.raises(InputError, match=r"weights must have shape \(2,\) like the bounds"):
        WeightedQuadraticBarrier([0, 0], [1, 1], [1.0])
    with pytest.raises(InputError, match="array of numbers"):
        WeightedQuadratic("heavy")
    with pytest.raises(InputError, match="built for residuals of size 2, got nr = 3"):
        WeightedQuadratic([1.0, 1.0]).create_data(4, 3)


# -- in a cost sum -------------------------------------------------------------------------
N, DT = 4, 0.02


def _cost(am, X, U):
    d = am.create_data(X.shape[0])
    am.calc(d, X, U)
    return d.cost.copy()


def _gauss_newton_hessian(d, st, weights, acts, scale, terminal):
    """scale * sum w Z^T diag(Arr) Z with Z = [Rq Rv Ru], from the residual Jacobians."""
    nz = st.ndx + (0 if terminal else st.nv)
    H = np.zeros((N, nz, nz))
    for k, w in weights.items():
        rd = d.costs.residuals[k]
        Z = np.zeros((N, rd.r.shape[1], nz))
        for B, sl in ((rd.Rq, slice(0, st.nv)), (rd.Rv, slice(st.nv, st.ndx)), (rd.Ru, slice(st.ndx, nz))):
            if B is not None:
                Z[:, :, sl] = B
        Arr = d.costs.activations[k].Arr if k in acts else np.ones(rd.r.shape)
        H += scale * w * np.matmul(Z.transpose(0, 2, 1), Arr[:, :, None] * Z)
    return H


@pytest.mark.parametrize("terminal", [False, True], ids=["running", "terminal"])
@pytest.mark.parametrize("name", ["talos_arm", "kinova"])  # kinova: continuous joints (nq > nv)
def test_cost_sum_with_activations(name, terminal):
    st = StateMultibody(robot(name).model)
    rng = np.random.default_rng(50)
    dyn = ForwardDynamics(st)
    X = random_states(st, N, rng)
    U = None if terminal else random_torques(st, X, rng)
    x_ref = st.rand(rng)
    costs = CostSum(st, dyn.nu)
    # bounds around the knots' values: some rows inside, some out
    span = rng.uniform(0.2, 1.0, 6)
    goal = FramePlacementResidual(st, dyn.nu, ee_frame(name), [0.3, 0.0, 0.4])
    acts = {"state": WeightedQuadratic(rng.uniform(0.1, 3.0, st.ndx)),
            "goal": WeightedQuadraticBarrier(-span, span, rng.uniform(0.5, 2.0, 6)),
            "xbox": QuadraticBarrier(np.full(st.ndx, -0.3), np.full(st.ndx, 0.3))}
    weights = {"state": 0.7, "goal": 2.0, "xbox": 5.0, "plain": 0.4}
    costs.add("state", StateResidual(st, dyn.nu, x_ref), weights["state"], activation=acts["state"])
    costs.add("goal", goal, weights["goal"], activation=acts["goal"])
    costs.add("xbox", StateResidual(st, dyn.nu, X[0]), weights["xbox"], activation=acts["xbox"])
    costs.add("plain", FramePlacementResidual(st, dyn.nu, ee_frame(name), [0.2, 0.1, 0.5]), weights["plain"])
    if not terminal:
        acts["ubox"] = QuadraticBarrier(np.full(dyn.nu, -1.0), np.full(dyn.nu, 1.0))
        weights["ubox"] = 3.0
        costs.add("ubox", ControlResidual(st, dyn.nu), weights["ubox"], activation=acts["ubox"])
    am = ActionModel(dyn, costs, dt=DT, terminal=terminal)
    d = am.create_data(N)
    am.calc_diff(d, X, U)
    scale = 1.0 if terminal else DT
    # the cost from the residuals and the activations' definitions
    total = np.zeros(N)
    for k, w in weights.items():
        r = d.costs.residuals[k].r
        total += scale * w * (acts[k].calc(acts[k].create_data(N, r.shape[1]), r) if k in acts
                              else 0.5 * np.sum(r * r, axis=1))
    np.testing.assert_allclose(d.cost, total, rtol=1e-12)
    np.testing.assert_allclose(_cost(am, X, U), d.cost, rtol=1e-12)
    assert any((d.costs.activations[k].Arr == 0).any() and (d.costs.activations[k].Arr > 0).any()
               for k in ("goal", "xbox")), "the bounds should split the rows"
    f = lambda x, u: _cost(am, x, u)[:, None]  # noqa: E731
    assert_jacobian(d.Lx[:, None, :], fd_jacobian(f, st, X, U=U), what=f"{name} Lx")
    if not terminal:
        assert_jacobian(d.Lu[:, None, :], fd_jacobian(f, st, X, U=U, wrt="u"), what=f"{name} Lu")
    H = _gauss_newton_hessian(d, st, weights, acts, scale, terminal)
    tol = 1e-10 * np.abs(H).max()
    np.testing.assert_allclose(d.Lxx, H[:, : st.ndx, : st.ndx], atol=tol)
    if not terminal:
        np.testing.assert_allclose(d.Lxu, H[:, : st.ndx, st.ndx:], atol=tol)
        np.testing.assert_allclose(d.Luu, H[:, st.ndx:, st.ndx:], atol=tol)


def test_piecewise_quadratic_terms_have_exact_hessians():
    """State (vector space) and control residuals under weighted / barrier activations are
    piecewise quadratic: away from the edges Lxx, Lxu, Luu equal the finite differences of
    the analytic gradients."""
    st = StateMultibody(robot("ur5").model)
    rng = np.random.default_rng(51)
    dyn = ForwardDynamics(st)
    X = random_states(st, N, rng)
    U = random_torques(st, X, rng)
    costs = CostSum(st, dyn.nu)
    costs.add("x", StateResidual(st, dyn.nu, st.rand(rng)), 2.0, activation=WeightedQuadratic(rng.uniform(0, 3, st.ndx)))
    costs.add("xbox", StateResidual(st, dyn.nu, X[1]), 4.0,
              activation=WeightedQuadraticBarrier(np.full(st.ndx, -0.4), np.full(st.ndx, 0.4), rng.uniform(0, 3, st.ndx)))
    costs.add("u", ControlResidual(st, dyn.nu, U[2]), 3.0,
              activation=QuadraticBarrier(np.full(dyn.nu, -2.0), np.full(dyn.nu, 2.0)))
    am = ActionModel(dyn, costs, dt=DT)
    d = am.create_data(N)
    am.calc_diff(d, X, U)
    Hx, Hu = fd_cost_hessians(am, X, U)
    assert_jacobian(d.Lxx, Hx[:, : st.ndx], what="Lxx")
    assert_jacobian(d.Luu, Hu[:, st.ndx:], what="Luu")
    np.testing.assert_allclose(d.Lxu, Hu[:, : st.ndx], atol=1e-8)


def test_explicit_quadratic_is_the_default_path():
    st = StateMultibody(robot("talos_arm").model)
    rng = np.random.default_rng(52)
    dyn = ForwardDynamics(st)
    X = random_states(st, N, rng)
    U = random_torques(st, X, rng)
    res = {"goal": FramePlacementResidual(st, dyn.nu, ee_frame("talos_arm"), [0.3, 0.0, 0.4]),
           "x": StateResidual(st, dyn.nu, st.rand(rng)), "u": ControlResidual(st, dyn.nu)}
    default, explicit = CostSum(st, dyn.nu), CostSum(st, dyn.nu)
    for k, r in res.items():
        default.add(k, r, 1.5)
        explicit.add(k, r, 1.5, activation=Quadratic())
    out = []
    for costs in (default, explicit):
        am = ActionModel(dyn, costs, dt=DT)
        d = am.create_data(N)
        am.calc_diff(d, X, U)
        out.append([d.cost, d.Lx, d.Lu, d.Lxx, d.Lxu, d.Luu, _cost(am, X, U)])
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)


def test_cost_sum_activation_errors():
    st = StateMultibody(robot("talos_arm").model)
    costs = CostSum(st, st.nv)
    with pytest.raises(InputError, match=r"cost 'x': the activation WeightedQuadratic has size 3; "
                                         r"the residual \(state\) has nr = 14"):
        costs.add("x", StateResidual(st, st.nv), activation=WeightedQuadratic(np.ones(3)))
    with pytest.raises(InputError, match="cost 'x': activation must be an Activation .* got str"):
        costs.add("x", StateResidual(st, st.nv), activation="quadratic")
    term = costs.add("x", StateResidual(st, st.nv), activation=QuadraticBarrier(-np.ones(14), np.ones(14)))
    with pytest.raises(InputError, match="the activation is fixed"):
        term.activation = Quadratic()
