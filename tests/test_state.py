"""StateMultibody: diff / integrate and their Jacobians against Pinocchio and finite
differences on the manifold, on vector-space arms, kinova (nq != nv) and a free flyer."""
import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import assert_jacobian, humanoid_model, random_states, robot, state_diff
from pinddp import InputError, StateMultibody

MODELS = ["talos_arm", "kinova", "humanoid"]


def _state(name):
    return StateMultibody(humanoid_model() if name == "humanoid" else robot(name).model)


@pytest.mark.parametrize("name, vector_space", [("talos_arm", True), ("ur5", True), ("kinova", False),
                                                ("humanoid", False)])
def test_vector_space_detection(name, vector_space):
    st = _state(name)
    assert st.vector_space is vector_space
    assert st.nx == st.nq + st.nv and st.ndx == 2 * st.nv


@pytest.mark.parametrize("name", MODELS)
def test_diff_integrate_match_pinocchio_and_invert(name):
    st = _state(name)
    rng = np.random.default_rng(1)
    X0, X1 = random_states(st, 4, rng), random_states(st, 4, rng)
    D = st.diff(X0, X1)
    nq, nv = st.nq, st.nv
    for t in range(4):
        np.testing.assert_allclose(D[t, :nv], pin.difference(st.model, X0[t, :nq], X1[t, :nq]), atol=1e-12)
        np.testing.assert_allclose(D[t, nv:], X1[t, nq:] - X0[t, nq:], atol=1e-12)
        np.testing.assert_allclose(st.diff(X0[t], X1[t]), D[t], atol=1e-12)  # one state == its row
    Y = st.integrate(X0, D)
    np.testing.assert_allclose(st.diff(Y, X1), 0, atol=1e-9)
    dx = rng.standard_normal((4, st.ndx)) * 0.3
    np.testing.assert_allclose(st.diff(X0, st.integrate(X0, dx)), dx, atol=1e-10)
    for t in range(4):
        np.testing.assert_allclose(st.integrate(X0[t], dx[t])[:nq], pin.integrate(st.model, X0[t, :nq], dx[t, :nv]),
                                   atol=1e-12)


@pytest.mark.parametrize("name", MODELS)
def test_Jdiff_finite_differences(name):
    st = _state(name)
    rng = np.random.default_rng(2)
    N, eps = 3, 1e-6
    X0, X1 = random_states(st, N, rng), random_states(st, N, rng)
    A, B = st.Jdiff(X0, X1)
    FA = np.zeros_like(A)
    FB = np.zeros_like(B)
    for j in range(st.ndx):
        e = np.zeros(st.ndx)
        e[j] = eps
        FA[:, :, j] = (st.diff(st.integrate(X0, e), X1) - st.diff(st.integrate(X0, -e), X1)) / (2 * eps)
        FB[:, :, j] = (st.diff(X0, st.integrate(X1, e)) - st.diff(X0, st.integrate(X1, -e))) / (2 * eps)
    assert_jacobian(A, FA, what="d diff / dx0")
    assert_jacobian(B, FB, what="d diff / dx1")


@pytest.mark.parametrize("name", MODELS)
def test_Jintegrate_finite_differences(name):
    st = _state(name)
    rng = np.random.default_rng(3)
    N, eps = 3, 1e-6
    X = random_states(st, N, rng)
    dX = 0.5 * rng.standard_normal((N, st.ndx))
    Y = st.integrate(X, dX)
    A, B = st.Jintegrate(X, dX)
    FA = np.zeros_like(A)
    FB = np.zeros_like(B)
    for j in range(st.ndx):
        e = np.zeros(st.ndx)
        e[j] = eps
        # output tangent at Y; perturb x on the manifold, dx in the vector space
        FA[:, :, j] = (state_diff(st, Y, st.integrate(st.integrate(X, e), dX))
                       - state_diff(st, Y, st.integrate(st.integrate(X, -e), dX))) / (2 * eps)
        FB[:, :, j] = (state_diff(st, Y, st.integrate(X, dX + e))
                       - state_diff(st, Y, st.integrate(X, dX - e))) / (2 * eps)
    assert_jacobian(A, FA, what="d integrate / dx")
    assert_jacobian(B, FB, what="d integrate / d dx")


def test_free_flyer_quaternion_stays_normalized():
    st = _state("humanoid")
    rng = np.random.default_rng(4)
    X = random_states(st, 3, rng)
    Y = st.integrate(X, 2.0 * rng.standard_normal((3, st.ndx)))
    np.testing.assert_allclose(np.linalg.norm(Y[:, 3:7], axis=1), 1.0, atol=1e-12)
    # a plain + would not do: the difference is not the coordinate difference
    assert not np.allclose(st.diff(X, Y)[:, : st.nv][:, :6], (Y - X)[:, :6])


def test_zero_and_check():
    st = _state("kinova")
    z = st.zero()
    np.testing.assert_array_equal(z[: st.nq], pin.neutral(st.model))
    np.testing.assert_array_equal(z[st.nq:], 0)
    with pytest.raises(InputError, match=r"\(15,\)"):
        st.check(np.zeros(14))
    with pytest.raises(InputError, match="non-finite"):
        st.check(np.full(st.nx, np.nan))


def test_helper_diff_agrees_with_pinocchio_away_from_zero():
    """state_diff (used by the finite differences) only differs from pin.difference in
    the < 1e-8 rad regime where Pinocchio 4.0.0 rounds unbounded-revolute differences to 0."""
    st = _state("kinova")
    rng = np.random.default_rng(5)
    X0, X1 = random_states(st, 4, rng), random_states(st, 4, rng)
    np.testing.assert_allclose(state_diff(st, X0, X1), st.diff(X0, X1), atol=1e-12)
