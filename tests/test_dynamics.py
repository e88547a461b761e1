"""Forward (ABA) and inverse (RNEA) dynamics: values against Pinocchio and a hand
derivation of the armature, Jacobians against manifold finite differences."""
import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import ROBOTS, assert_jacobian, fd_jacobian, random_states, random_torques, robot
from pinddp import Actuation, ForwardDynamics, InputError, InverseDynamics, StateMultibody

N = 4


def _setup(name, seed):
    st = StateMultibody(robot(name).model)
    rng = np.random.default_rng(seed)
    X = random_states(st, N, rng)
    U = random_torques(st, X, rng)
    return st, X, U


def _a(dyn, X, U):
    d = dyn.create_data(X.shape[0])
    dyn.evaluate(d, X, U, False)
    return d.a.copy()


def _tau(dyn, X, U):
    d = dyn.create_data(X.shape[0])
    dyn.evaluate(d, X, U, False)
    return d.tau.copy()


@pytest.mark.parametrize("name", list(ROBOTS))
def test_forward_dynamics_values_and_jacobians(name):
    st, X, U = _setup(name, 10)
    dyn = ForwardDynamics(st)
    d = dyn.create_data(N)
    dyn.evaluate(d, X, U, True)
    m, pd = st.model, st.model.createData()
    for t in range(N):
        np.testing.assert_allclose(d.a[t], pin.aba(m, pd, X[t, :st.nq], X[t, st.nq:], U[t]), atol=1e-9)
    # calc (no derivatives) gives the same accelerations
    np.testing.assert_allclose(_a(dyn, X, U), d.a, atol=1e-12 * max(1.0, np.abs(d.a).max()))
    assert_jacobian(d.da_dx, fd_jacobian(lambda x, u: _a(dyn, x, u), st, X, U=U), what=f"{name} da/dx")
    assert_jacobian(d.da_du, fd_jacobian(lambda x, u: _a(dyn, x, u), st, X, U=U, wrt="u"), what=f"{name} da/du")


@pytest.mark.parametrize("name", list(ROBOTS))
def test_inverse_dynamics_values_and_jacobians(name):
    st, X, U = _setup(name, 11)
    dyn = InverseDynamics(st)
    d = dyn.create_data(N)
    dyn.evaluate(d, X, U, True)
    m, pd = st.model, st.model.createData()
    np.testing.assert_array_equal(d.a, U)
    for t in range(N):
        np.testing.assert_allclose(d.tau[t], pin.rnea(m, pd, X[t, :st.nq], X[t, st.nq:], U[t]), atol=1e-9)
    np.testing.assert_allclose(_tau(dyn, X, U), d.tau, atol=1e-12 * max(1.0, np.abs(d.tau).max()))
    assert_jacobian(d.dtau_dx, fd_jacobian(lambda x, u: _tau(dyn, x, u), st, X, U=U), what=f"{name} dtau/dx")
    assert_jacobian(d.dtau_du, fd_jacobian(lambda x, u: _tau(dyn, x, u), st, X, U=U, wrt="u"),
                    what=f"{name} dtau/du")
    np.testing.assert_array_equal(d.da_du, np.broadcast_to(np.eye(st.nv), d.da_du.shape))


def test_armature_is_honoured_once():
    """talos_arm has armature 0.1 on six joints: (M_0 + diag(armature)) a + nle = tau, with
    M_0 the mass matrix of the same model with the armature removed."""
    st, X, U = _setup("talos_arm", 12)
    assert np.any(st.model.armature > 0)
    a = _a(ForwardDynamics(st), X, U)
    bare = st.model.copy()
    bare.armature[:] = 0.0
    bd = bare.createData()
    for t in range(N):
        q, v = X[t, :st.nq], X[t, st.nq:]
        M0 = pin.crba(bare, bd, q)
        M0 = np.triu(M0) + np.triu(M0, 1).T
        nle = pin.nonLinearEffects(bare, bd, q, v)
        np.testing.assert_allclose((M0 + np.diag(st.model.armature)) @ a[t] + nle, U[t], atol=1e-8)


def test_underactuated_actuation_selects_joints():
    st, X, U = _setup("ur5", 13)
    act = Actuation(st, actuated=[0, 2, 3])
    dyn = ForwardDynamics(st, act)
    assert dyn.nu == 3
    Uu = U[:, :3]
    d = dyn.create_data(N)
    dyn.evaluate(d, X, Uu, True)
    tau = np.zeros((N, st.nv))
    tau[:, [0, 2, 3]] = Uu
    np.testing.assert_allclose(d.a, _a(ForwardDynamics(st), X, tau), atol=1e-12 * max(1.0, np.abs(d.a).max()))
    assert_jacobian(d.da_du, fd_jacobian(lambda x, u: _a(dyn, x, u), st, X, U=Uu, wrt="u"), what="S da/du")
    with pytest.raises(InputError, match="distinct"):
        Actuation(st, actuated=[0, 0])
    with pytest.raises(InputError, match=r"\[0, 6\)"):
        Actuation(st, actuated=[6])


@pytest.mark.parametrize("name", ROBOTS)
def test_quasi_static_controls_hold_the_state(name):
    # the dynamics' own start controls: ABA at them gives zero accelerations (forward),
    # the selected gravity/Coriolis torques (under-actuated), zero accelerations (inverse)
    st, X, _ = _setup(name, 7)
    m, pd = st.model, st.model.createData()
    for x in X[:2]:
        q, v = x[:st.nq], x[st.nq:]
        u = ForwardDynamics(st).quasi_static(x)
        a = pin.aba(m, pd, q, v, u)
        np.testing.assert_allclose(a, 0.0, atol=1e-9 * max(1.0, np.abs(u).max()))
        idx = [0, 2]
        under = ForwardDynamics(st, Actuation(st, actuated=idx)).quasi_static(x)
        np.testing.assert_allclose(under, u[idx], rtol=1e-12, atol=1e-12 * max(1.0, np.abs(u).max()))
        np.testing.assert_array_equal(InverseDynamics(st).quasi_static(x), np.zeros(st.nv))
