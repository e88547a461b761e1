"""Contact inverse dynamics (pinddp.multibody.contact_invdyn): analytic Jacobians of tau,
the effort, the forces and the equality h against central finite differences on the
manifold, on anymal (point feet) and talos_legs (6D soles); h and the effort against
Crocoddyl's DifferentialActionModelContactInvDynamics (its constraint vector and joint
torques)."""
import numpy as np
import pinocchio as pin  # noqa: F401  (before crocoddyl)
import pytest
from _core_helpers import ANYMAL_FEET, TALOS_FEET, assert_jacobian, fd_jacobian, random_states

from pinddp.errors import InputError
from pinddp.multibody.contact_invdyn import ContactInvDynamics
from pinddp.multibody.contacts import Contact3D, Contact6D

CASES = {"anymal": (ANYMAL_FEET[:3], Contact3D, 50.0), "talos": (TALOS_FEET, Contact6D, 30.0)}


def _dynamics(state, case, nf=12):
    feet, kind, kd = CASES[case]
    return ContactInvDynamics(state, None, [kind(state, f, (0.0, kd)) for f in feet], nf=nf)


@pytest.mark.parametrize("case", ["anymal", "talos"])
def test_jacobians_match_finite_differences(case, anymal, talos):
    state = (anymal if case == "anymal" else talos)[0]
    dyn = _dynamics(state, case)
    rng = np.random.default_rng(3)
    N = 2
    X = random_states(state, N, rng)
    U = 5.0 * rng.standard_normal((N, dyn.nu))
    d = dyn.evaluate(dyn.create_data(N), X, U, True)

    def values(name):
        def fn(X, U):
            return getattr(dyn.evaluate(dyn.create_data(N), X, U, False), name).copy()
        return fn

    for name, jx, ju in (("h", d.dh_dx, d.dh_du), ("tau", d.dtau_dx, d.dtau_du),
                         ("effort", d.deffort_dx, d.deffort_du), ("f", d.df_dx, d.df_du)):
        assert_jacobian(jx, fd_jacobian(values(name), state, X, U=U), 1e-6, f"{case} d{name}/dx")
        assert_jacobian(ju, fd_jacobian(values(name), state, X, U=U, wrt="u"), 1e-6, f"{case} d{name}/du")
    # the values-only pass computes the same h and tau as the derivatives pass
    v = dyn.evaluate(dyn.create_data(N), X, U, False)
    np.testing.assert_allclose(v.h, d.h, rtol=1e-12, atol=1e-9 * np.abs(d.h).max())
    # the spare force slots are their own rows of h
    nc, nv = dyn.nc, state.nv
    np.testing.assert_array_equal(d.h[:, 6 + nc:], U[:, nv + nc:])


@pytest.mark.parametrize("case", ["anymal", "talos"])
def test_against_crocoddyl(case, anymal, talos):
    crocoddyl = pytest.importorskip("crocoddyl")
    state, q0 = anymal if case == "anymal" else talos
    feet, kind, kd = CASES[case]
    dyn = _dynamics(state, case, nf=None)
    model = state.model
    cstate = crocoddyl.StateMultibody(model)
    act = crocoddyl.ActuationModelFloatingBase(cstate)
    nu = model.nv + dyn.nc
    contacts = crocoddyl.ContactModelMultiple(cstate, nu)
    for c in dyn.contacts:
        if kind is Contact3D:
            cm = crocoddyl.ContactModel3D(cstate, c.frame_id, np.zeros(3), pin.LOCAL_WORLD_ALIGNED, nu,
                                          np.array([0.0, kd]))
        else:
            cm = crocoddyl.ContactModel6D(cstate, c.frame_id, pin.SE3.Identity(), pin.LOCAL_WORLD_ALIGNED, nu,
                                          np.array([0.0, kd]))
        contacts.addContact(c.name, cm)
    costs = crocoddyl.CostModelSum(cstate, nu)
    costs.addCost("effort", crocoddyl.CostModelResidual(cstate, crocoddyl.ResidualModelJointEffort(cstate, act, nu)),
                  1.0)
    dam = crocoddyl.DifferentialActionModelContactInvDynamics(cstate, act, contacts, costs)
    dad = dam.createData()
    rng = np.random.default_rng(5)
    x = random_states(state, 1, rng)[0]
    u = 5.0 * rng.standard_normal(nu)
    dam.calc(dad, x, u)
    d = dyn.evaluate(dyn.create_data(1), x[None], u[None], False)
    # Crocoddyl's h is ordered by constraint name: "<contact>_acc" per contact, then "tau"
    # (the free flyer's rows)
    h = np.r_[d.h[0, 6:], d.h[0, :6]]
    np.testing.assert_allclose(h, np.array(dad.h), rtol=1e-10, atol=1e-9 * np.abs(h).max())
    np.testing.assert_allclose(2 * dad.cost, d.effort[0] @ d.effort[0], rtol=1e-10)
    np.testing.assert_allclose(dyn.quasi_static(np.r_[q0, np.zeros(model.nv)]),
                               dam.quasiStatic(dad, np.r_[q0, np.zeros(model.nv)]), rtol=1e-9, atol=1e-9)


def test_bad_inputs(anymal):
    state = anymal[0]
    with pytest.raises(InputError, match="Kp = 0"):
        ContactInvDynamics(state, None, [Contact3D(state, "LF_FOOT", (10.0, 50.0))])
    with pytest.raises(InputError, match="nf"):
        ContactInvDynamics(state, None, [Contact3D(state, "LF_FOOT", (0.0, 50.0))] * 1, nf=2)
