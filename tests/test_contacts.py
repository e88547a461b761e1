"""Floating-base actuation and contact dynamics (pinddp.multibody.contacts) on a quadruped
(anymal, four 3D point feet) and a biped (talos_legs, two 6D soles): derivatives against
finite differences on the configuration manifold, values and derivatives against
Crocoddyl's DifferentialActionModelContactFwdDynamics, quasi-static controls."""
from __future__ import annotations

import numpy as np
import pinocchio as pin  # before crocoddyl
import pytest
import example_robot_data as erd
from _core_helpers import ANYMAL_FEET, TALOS_FEET

from pinddp.core.action import ActionModel
from pinddp.core.activations import QuadraticBarrier, WeightedQuadratic
from pinddp.core.costs import CostSum
from pinddp.core.problem import ShootingProblem
from pinddp.errors import FrameNotFound, InputError
from pinddp.multibody.contact_residuals import CoMPositionResidual, FrictionConeResidual, WrenchConeResidual
from pinddp.multibody.contacts import Contact3D, Contact6D, ContactDynamics
from pinddp.multibody.dynamics import Actuation, ForwardDynamics
from pinddp.multibody.residuals import ControlResidual, StateResidual
from pinddp.multibody.state import StateMultibody
from pinddp.solvers.fddp import FDDP



def test_floating_base_actuation(anymal):
    state, _ = anymal
    act = Actuation.floating_base(state)
    assert act.nu == state.nv - 6
    u = np.arange(1.0, act.nu + 1)
    np.testing.assert_array_equal(act.tau(u), np.r_[np.zeros(6), u])


def test_floating_base_needs_a_free_flyer():
    arm = StateMultibody(erd.load("double_pendulum").model)
    with pytest.raises(InputError, match="free-flyer root joint"):
        Actuation.floating_base(arm)


def random_knot(state, q_ref, nu, seed=0):
    rng = np.random.default_rng(seed)
    q = pin.integrate(state.model, q_ref, 0.1 * rng.standard_normal(state.nv))
    return np.r_[q, 0.5 * rng.standard_normal(state.nv)], 5.0 * rng.standard_normal(nu)


def fd_jacobians(f, state, x, u, eps=1e-6):
    """Central differences of f(x, u) (a flat vector) on the manifold: columns dq, dv, du."""
    cols = []
    for i in range(state.ndx):
        dx = np.zeros(state.ndx)
        dx[i] = eps
        cols.append((f(state.integrate(x, dx), u) - f(state.integrate(x, -dx), u)) / (2 * eps))
    for i in range(u.size):
        du = np.zeros(u.size)
        du[i] = eps
        cols.append((f(x, u + du) - f(x, u - du)) / (2 * eps))
    J = np.array(cols).T
    return J[:, :state.ndx], J[:, state.ndx:]


def contact_model(state, feet, kind, gains, q_ref=None):
    C = Contact3D if kind == "3d" else Contact6D
    return ContactDynamics(state, Actuation.floating_base(state), [C(state, f, gains, q=q_ref) for f in feet])


CASES = [("anymal", ANYMAL_FEET, "3d", (0.0, 50.0)), ("anymal", ANYMAL_FEET, "3d", (100.0, 50.0)),
         ("talos", TALOS_FEET, "6d", (0.0, 30.0))]


@pytest.mark.parametrize("robot, feet, kind, gains", CASES)
def test_contact_derivatives_match_finite_differences(request, robot, feet, kind, gains):
    state, q_ref = request.getfixturevalue(robot)
    dyn = contact_model(state, feet, kind, gains, q_ref)
    x, u = random_knot(state, q_ref, dyn.nu)
    data = dyn.create_data(1)
    dyn.evaluate(data, x[None], u[None], True)

    def values(x, u):
        d = dyn.create_data(1)
        dyn.evaluate(d, x[None], u[None], False)
        return np.r_[d.a[0], d.f[0]]

    Jx, Ju = fd_jacobians(values, state, x, u)
    nv = state.nv
    for name, mine, fd in (("da_dx", data.da_dx[0], Jx[:nv]), ("da_du", data.da_du[0], Ju[:nv]),
                           ("df_dx", data.df_dx[0], Jx[nv:]), ("df_du", data.df_du[0], Ju[nv:])):
        scale = max(1.0, np.abs(fd).max())
        assert np.abs(mine - fd).max() <= 1e-5 * scale, name


def test_contacts_stack_alphabetically(anymal):
    state, q_ref = anymal
    dyn = contact_model(state, ANYMAL_FEET, "3d", (0.0, 50.0))
    assert [c.name for c in dyn.contacts] == sorted(f"{f}_contact" for f in ANYMAL_FEET)
    assert dyn.contact_slice("LH_FOOT_contact") == slice(3, 6)
    with pytest.raises(InputError, match="LH_FOOT_contact"):
        dyn.contact_slice("LH_FOOT")


def test_unknown_frame_lists_the_feet(anymal):
    state, _ = anymal
    with pytest.raises(FrameNotFound, match="LF_FOOT"):
        Contact3D(state, "LF_FOOTX")


def test_6d_contact_refuses_kp(talos):
    state, _ = talos
    with pytest.raises(InputError, match="Kp = 0"):
        Contact6D(state, "left_sole_link", (10.0, 30.0))


def test_quasi_static_holds_a_standing_anymal(anymal):
    state, q_ref = anymal
    dyn = contact_model(state, ANYMAL_FEET, "3d", (0.0, 50.0))
    x = np.r_[q_ref, np.zeros(state.nv)]
    u = dyn.quasi_static(x)
    data = dyn.create_data(1)
    dyn.evaluate(data, x[None], u[None], False)
    assert np.abs(data.a[0]).max() <= 1e-9 * max(1.0, np.abs(u).max())
    fz = data.f[0].reshape(4, 3)[:, 2]  # the feet carry the weight: m g in total
    mass = pin.computeTotalMass(state.model)
    np.testing.assert_allclose(fz.sum(), mass * 9.81, rtol=1e-9)


def test_no_contact_is_forward_dynamics_with_armature(anymal):
    model = pin.Model(anymal[0].model)  # a copy, with armature
    model.armature[6:] = 0.1
    state = StateMultibody(model)
    act = Actuation.floating_base(state)
    x, u = random_knot(state, model.referenceConfigurations["standing"], act.nu)
    cd, fd = ContactDynamics(state, act, []), ForwardDynamics(state, act)
    d1, d2 = cd.create_data(1), fd.create_data(1)
    cd.evaluate(d1, x[None], u[None], True)
    fd.evaluate(d2, x[None], u[None], True)
    scale = np.abs(d2.da_dx).max()
    assert np.abs(d1.a - d2.a).max() <= 1e-10 * max(1.0, np.abs(d2.a).max())
    assert np.abs(d1.da_dx - d2.da_dx).max() <= 1e-10 * scale
    assert d1.f.shape == (1, 0)


def crocoddyl_contact_model(crocoddyl, state, feet, kind, gains, q_ref):
    cs = crocoddyl.StateMultibody(state.model)
    act = crocoddyl.ActuationModelFloatingBase(cs)
    contacts = crocoddyl.ContactModelMultiple(cs, act.nu)
    data = state.model.createData()
    pin.framesForwardKinematics(state.model, data, q_ref)
    for f in feet:
        fid = state.model.getFrameId(f)
        if kind == "3d":
            c = crocoddyl.ContactModel3D(cs, fid, data.oMf[fid].translation.copy(), pin.LOCAL_WORLD_ALIGNED,
                                         act.nu, np.array(gains))
        else:
            c = crocoddyl.ContactModel6D(cs, fid, data.oMf[fid].copy(), pin.LOCAL_WORLD_ALIGNED, act.nu, np.array(gains))
        contacts.addContact(f + "_contact", c)
    return crocoddyl.DifferentialActionModelContactFwdDynamics(cs, act, contacts, crocoddyl.CostModelSum(cs, act.nu),
                                                               0.0, True)


@pytest.mark.parametrize("robot, feet, kind, gains", CASES)
def test_contact_dynamics_match_crocoddyl(request, robot, feet, kind, gains):
    crocoddyl = pytest.importorskip("crocoddyl")
    state, q_ref = request.getfixturevalue(robot)
    dyn = contact_model(state, feet, kind, gains, q_ref)
    dam = crocoddyl_contact_model(crocoddyl, state, feet, kind, gains, q_ref)
    dd = dam.createData()
    for seed in range(3):
        x, u = random_knot(state, q_ref, dyn.nu, seed)
        data = dyn.create_data(1)
        dyn.evaluate(data, x[None], u[None], True)
        dam.calc(dd, x, u)
        dam.calcDiff(dd, x, u)
        cds = sorted(dd.multibody.contacts.contacts.todict().items())
        f = np.concatenate([c.f.linear if kind == "3d" else c.f.vector for _, c in cds])
        dfx = np.vstack([c.df_dx for _, c in cds])
        dfu = np.vstack([c.df_du for _, c in cds])
        for name, mine, ref in (("a", data.a[0], dd.xout), ("f", data.f[0], f), ("Fx", data.da_dx[0], dd.Fx),
                                ("Fu", data.da_du[0], dd.Fu), ("df_dx", data.df_dx[0], dfx),
                                ("df_du", data.df_du[0], dfu)):
            assert np.abs(mine - ref).max() <= 1e-10 * max(1.0, np.abs(ref).max()), (name, seed)


def test_quasi_static_matches_crocoddyl(anymal):
    crocoddyl = pytest.importorskip("crocoddyl")
    state, q_ref = anymal
    dyn = contact_model(state, ANYMAL_FEET, "3d", (0.0, 50.0))
    dam = crocoddyl_contact_model(crocoddyl, state, ANYMAL_FEET, "3d", (0.0, 50.0), q_ref)
    x = np.r_[q_ref, np.zeros(state.nv)]
    ref = dam.quasiStatic(dam.createData(), x)
    np.testing.assert_allclose(dyn.quasi_static(x), ref, rtol=0, atol=1e-9 * np.abs(ref).max())


# -- short contact problems: anymal on four feet / talos_legs on two soles move their
# centre of mass 4 cm forward (friction / wrench cones as the gaits' soft barriers) -----
COM_SHIFT = np.array([0.04, 0.0, 0.0])
T_SHORT, DT = 10, 1e-2
STANDING = {"anymal": (ANYMAL_FEET, "3d", (0.0, 50.0)), "talos": (TALOS_FEET, "6d", (0.0, 30.0))}


def state_weights(nv):
    return np.r_[[0.0] * 3, [500.0] * 3, [0.01] * (nv - 6), [10.0] * 6, [1.0] * (nv - 6)] ** 2


def standing_problem(state, q_ref, robot="anymal"):
    feet, kind, gains = STANDING[robot]
    x0 = np.r_[q_ref, np.zeros(state.nv)]
    dyn = contact_model(state, feet, kind, gains)
    com0 = pin.centerOfMass(state.model, state.model.createData(), q_ref)

    def knot(terminal):
        costs = CostSum(state, dyn.nu)
        costs.add("com", CoMPositionResidual(state, dyn.nu, com0 + COM_SHIFT), 1e6)
        if not terminal:
            for c in dyn.contacts:
                cone = FrictionConeResidual(state, dyn.nu, dyn, c.name, mu=0.7) if kind == "3d" else \
                    WrenchConeResidual(state, dyn.nu, dyn, c.name, mu=0.7, box=(0.1, 0.05))
                costs.add(c.name + "_cone", cone, 1e1, activation=QuadraticBarrier(cone.lower, cone.upper))
            costs.add("control", ControlResidual(state, dyn.nu), 1e-1)
        costs.add("state", StateResidual(state, dyn.nu, x0), 1e1, activation=WeightedQuadratic(state_weights(state.nv)))
        return ActionModel(dyn, costs, DT, terminal=terminal)

    return ShootingProblem(x0, knot(False), knot(True), T_SHORT), com0


def crocoddyl_cone(crocoddyl, cs, fid, kind, nu):
    if kind == "3d":
        cone = crocoddyl.FrictionCone(np.eye(3), 0.7, 4, False)
        residual = crocoddyl.ResidualModelContactFrictionCone(cs, fid, cone, nu, True)
    else:
        cone = crocoddyl.WrenchCone(np.eye(3), 0.7, np.array([0.1, 0.05]))
        residual = crocoddyl.ResidualModelContactWrenchCone(cs, fid, cone, nu, True)
    activation = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(cone.lb, cone.ub))
    return crocoddyl.CostModelResidual(cs, activation, residual)


def crocoddyl_standing_problem(crocoddyl, state, q_ref, com0, robot="anymal"):
    feet, kind, gains = STANDING[robot]
    cs = crocoddyl.StateMultibody(state.model)
    act = crocoddyl.ActuationModelFloatingBase(cs)
    x0 = np.r_[q_ref, np.zeros(state.nv)]

    def knot(terminal):
        contacts = crocoddyl.ContactModelMultiple(cs, act.nu)
        costs = crocoddyl.CostModelSum(cs, act.nu)
        costs.addCost("com", crocoddyl.CostModelResidual(
            cs, crocoddyl.ResidualModelCoMPosition(cs, com0 + COM_SHIFT, act.nu)), 1e6)
        for f in feet:
            fid = state.model.getFrameId(f)
            contact = crocoddyl.ContactModel3D(cs, fid, np.zeros(3), pin.LOCAL_WORLD_ALIGNED, act.nu, np.array(gains)) \
                if kind == "3d" else crocoddyl.ContactModel6D(cs, fid, pin.SE3.Identity(), pin.LOCAL_WORLD_ALIGNED,
                                                              act.nu, np.array(gains))
            contacts.addContact(f + "_contact", contact)
            if not terminal:
                costs.addCost(f + "_cone", crocoddyl_cone(crocoddyl, cs, fid, kind, act.nu), 1e1)
        if not terminal:
            costs.addCost("control", crocoddyl.CostModelResidual(cs, crocoddyl.ResidualModelControl(cs, act.nu)), 1e-1)
        costs.addCost("state", crocoddyl.CostModelResidual(
            cs, crocoddyl.ActivationModelWeightedQuad(state_weights(state.nv)),
            crocoddyl.ResidualModelState(cs, x0, act.nu)), 1e1)
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(cs, act, contacts, costs, 0.0, True)
        return crocoddyl.IntegratedActionModelEuler(dam, 0.0 if terminal else DT)

    return crocoddyl.ShootingProblem(x0, [knot(False)] * T_SHORT, knot(True))


@pytest.mark.parametrize("robot", ["anymal", "talos"])
def test_short_contact_problem_fddp(request, robot):
    state, q_ref = request.getfixturevalue(robot)
    problem, com0 = standing_problem(state, q_ref, robot)
    xs, us = problem.initial_guess()
    result = FDDP(problem).solve(xs, us, max_iter=100)
    assert result.converged
    com = pin.centerOfMass(state.model, state.model.createData(), result.xs[-1][:state.nq])
    assert (com - com0)[0] > 0.1 * COM_SHIFT[0]  # forward, towards the goal (anymal 3.3 cm, talos 0.6 cm in 0.1 s)
    crocoddyl = pytest.importorskip("crocoddyl")
    cproblem = crocoddyl_standing_problem(crocoddyl, state, q_ref, com0, robot)
    solver = crocoddyl.SolverFDDP(cproblem)
    np.testing.assert_allclose(cproblem.quasiStatic(list(xs[:-1])), us, rtol=0, atol=1e-9 * np.abs(us).max())
    assert solver.solve(list(xs), list(us), 100, False)
    assert abs(result.cost - solver.cost) <= 1e-6 * abs(solver.cost)
    assert result.iterations == solver.iter + 1  # Crocoddyl's iter: the index of the converged iteration
    assert np.abs(result.xs - np.array(solver.xs)).max() <= 1e-6 * max(1.0, np.abs(result.xs).max())
