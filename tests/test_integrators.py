"""Euler (symplectic) and RK4 on the Lie group: next states against a direct Pinocchio
computation (docs/design.md section 1), Fx / Fu against manifold finite differences."""
import numpy as np
import pytest

from _core_helpers import ROBOTS, assert_jacobian, direct_next, fd_jacobian, random_states, random_torques, robot
from pinddp import ForwardDynamics, InverseDynamics, StateMultibody
from pinddp.core.integrators import INTEGRATORS

N, DT = 4, 0.05


def _next(integ, st, dyn, X, U):
    d = integ.create_data(st, dyn, X.shape[0])
    integ.calc(d, st, dyn, X, U, DT)
    return d.xnext.copy()


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("name", list(ROBOTS))
def test_forward_dynamics_integrator(name, integrator):
    st = StateMultibody(robot(name).model)
    rng = np.random.default_rng(20)
    X = random_states(st, N, rng)
    U = random_torques(st, X, rng)
    dyn, integ = ForwardDynamics(st), INTEGRATORS[integrator]()
    d = integ.create_data(st, dyn, N)
    integ.calc_diff(d, st, dyn, X, U, DT)
    for t in range(N):
        np.testing.assert_allclose(st.diff(direct_next(st.model, X[t], U[t], DT, integrator), d.xnext[t]), 0,
                                   atol=1e-9 * max(1.0, np.abs(d.xnext[t]).max()))
    np.testing.assert_allclose(_next(integ, st, dyn, X, U), d.xnext, atol=1e-12 * max(1.0, np.abs(d.xnext).max()))
    f = lambda x, u: _next(integ, st, dyn, x, u)  # noqa: E731
    assert_jacobian(d.Fx, fd_jacobian(f, st, X, U=U, out_state=st), what=f"{name} {integrator} Fx")
    assert_jacobian(d.Fu, fd_jacobian(f, st, X, U=U, wrt="u", out_state=st), what=f"{name} {integrator} Fu")


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("name", ["panda", "kinova"])
def test_inverse_dynamics_integrator(name, integrator):
    st = StateMultibody(robot(name).model)
    rng = np.random.default_rng(21)
    X = random_states(st, N, rng)
    U = rng.standard_normal((N, st.nv))
    dyn, integ = InverseDynamics(st), INTEGRATORS[integrator]()
    d = integ.create_data(st, dyn, N)
    integ.calc_diff(d, st, dyn, X, U, DT)
    for t in range(N):
        np.testing.assert_allclose(
            st.diff(direct_next(st.model, X[t], U[t], DT, integrator, inverse=True), d.xnext[t]), 0,
            atol=1e-9 * max(1.0, np.abs(d.xnext[t]).max()))
    f = lambda x, u: _next(integ, st, dyn, x, u)  # noqa: E731
    assert_jacobian(d.Fx, fd_jacobian(f, st, X, U=U, out_state=st), what=f"{name} {integrator} Fx")
    assert_jacobian(d.Fu, fd_jacobian(f, st, X, U=U, wrt="u", out_state=st), what=f"{name} {integrator} Fu")


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_step_equals_calc_row(integrator):
    st = StateMultibody(robot("kinova").model)
    rng = np.random.default_rng(22)
    X = random_states(st, N, rng)
    U = rng.standard_normal((N, st.nv))
    dyn, integ = ForwardDynamics(st), INTEGRATORS[integrator]()
    full = _next(integ, st, dyn, X, U)
    d = integ.create_data(st, dyn, N)
    for t in range(N):
        np.testing.assert_allclose(integ.step(d, st, dyn, X, U, t, DT), full[t],
                                   atol=1e-14 * max(1.0, np.abs(full[t]).max()))
