"""Impulse knots (pinddp.multibody.impulses with the core's "impulse" integrator): the
velocity jump and its Jacobians against finite differences on the manifold and against
Crocoddyl's ActionModelImpulseFwdDynamics; a problem with an impulse knot solved by
FDDP and DDP (dummy controls: zero rows of us, k = 0 and K = 0 there)."""
from __future__ import annotations

import numpy as np
import pinocchio as pin  # before crocoddyl
import pytest
from _core_helpers import ANYMAL_FEET, TALOS_FEET

from pinddp.core.action import ActionModel
from pinddp.core.activations import WeightedQuadratic
from pinddp.core.costs import CostSum
from pinddp.core.problem import ShootingProblem
from pinddp.multibody.contacts import Contact3D, ContactDynamics
from pinddp.multibody.dynamics import Actuation
from pinddp.multibody.impulses import Impulse3D, Impulse6D, ImpulseDynamics
from pinddp.multibody.residuals import ControlResidual, FrameTranslationResidual, StateResidual
from pinddp.solvers import SOLVERS

FOOT_TARGET = (-0.3, 0.2, 0.01)


def impulse_model(state, feet, six_d=False):
    I = Impulse6D if six_d else Impulse3D
    dyn = ImpulseDynamics(state, [I(state, f) for f in feet])
    costs = CostSum(state, dyn.nu)
    costs.add("state", StateResidual(state, dyn.nu), 1.0)
    # a frame cost reads the kinematics the impulse solve leaves in Pinocchio's data
    costs.add("foot", FrameTranslationResidual(state, dyn.nu, state.model.getFrameId(feet[0]), FOOT_TARGET), 1e3)
    return ActionModel(dyn, costs, integrator="impulse")


def random_state(state, q_ref, seed=0):
    rng = np.random.default_rng(seed)
    q = pin.integrate(state.model, q_ref, 0.1 * rng.standard_normal(state.nv))
    return np.r_[q, 0.5 * rng.standard_normal(state.nv)]


CASES = [("anymal", ANYMAL_FEET, False), ("anymal", ANYMAL_FEET[:2], False), ("talos", TALOS_FEET, True)]


@pytest.mark.parametrize("robot, feet, six_d", CASES)
def test_impulse_jacobians_match_finite_differences(request, robot, feet, six_d):
    state, q_ref = request.getfixturevalue(robot)
    model = impulse_model(state, feet, six_d)
    x = random_state(state, q_ref)
    u = np.zeros((1, model.nu))
    data = model.create_data(1)
    model.calc_diff(data, x[None], u)
    xnext, f = data.xnext[0].copy(), data.dyn.f[0].copy()
    np.testing.assert_array_equal(xnext[:state.nq], x[:state.nq])  # q unchanged
    probe = model.create_data(1)
    eps = 1e-6
    Fx, dfx = np.zeros((state.ndx, state.ndx)), np.zeros((f.size, state.ndx))
    for i in range(state.ndx):
        dx = np.zeros(state.ndx)
        dx[i] = eps
        model.calc(probe, state.integrate(x, dx)[None], u)
        xp, fp = probe.xnext[0].copy(), probe.dyn.f[0].copy()
        model.calc(probe, state.integrate(x, -dx)[None], u)
        Fx[:, i] = state.diff(probe.xnext[0], xp) / (2 * eps)
        dfx[:, i] = (fp - probe.dyn.f[0]) / (2 * eps)
    assert np.abs(data.Fx[0] - Fx).max() <= 1e-6 * max(1.0, np.abs(Fx).max())
    assert np.abs(data.dyn.df_dx[0] - dfx).max() <= 1e-6 * max(1.0, np.abs(dfx).max())
    assert not data.Fu.any() and not data.dyn.df_du.any()
    np.testing.assert_array_equal(np.diagonal(data.Luu[0]), np.ones(model.nu))  # dummy controls
    assert not data.Lu.any() and not data.Lxu.any()


@pytest.mark.parametrize("robot, feet, six_d", CASES)
def test_impulse_matches_crocoddyl(request, robot, feet, six_d):
    crocoddyl = pytest.importorskip("crocoddyl")
    state, q_ref = request.getfixturevalue(robot)
    model = impulse_model(state, feet, six_d)
    cs = crocoddyl.StateMultibody(state.model)
    impulses = crocoddyl.ImpulseModelMultiple(cs)
    for f in feet:
        I = crocoddyl.ImpulseModel6D if six_d else crocoddyl.ImpulseModel3D
        impulses.addImpulse(f + "_impulse", I(cs, state.model.getFrameId(f), pin.LOCAL_WORLD_ALIGNED))
    costs = crocoddyl.CostModelSum(cs, 0)
    costs.addCost("state", crocoddyl.CostModelResidual(cs, crocoddyl.ResidualModelState(cs, cs.zero(), 0)), 1.0)
    costs.addCost("foot", crocoddyl.CostModelResidual(cs, crocoddyl.ResidualModelFrameTranslation(
        cs, state.model.getFrameId(feet[0]), np.array(FOOT_TARGET), 0)), 1e3)
    am = crocoddyl.ActionModelImpulseFwdDynamics(cs, impulses, costs, 0.0, 0.0, True)
    am.JMinvJt_damping = 0.0
    ad = am.createData()
    nv = state.nv
    for seed in range(3):
        x = random_state(state, q_ref, seed)
        data = model.create_data(1)
        model.calc_diff(data, x[None], np.zeros((1, model.nu)))
        am.calc(ad, x)
        am.calcDiff(ad, x)
        ims = sorted(ad.multibody.impulses.impulses.todict().items())
        f = np.concatenate([c.f.vector if six_d else c.f.linear for _, c in ims])
        dfx = np.vstack([c.df_dx for _, c in ims])
        for name, mine, ref in (("xnext", data.xnext[0], ad.xnext), ("f", data.dyn.f[0], f),
                                ("Fx", data.Fx[0], ad.Fx), ("df_dx", data.dyn.df_dx[0], dfx),
                                ("cost", data.cost, np.array([ad.cost])), ("Lx", data.Lx[0], ad.Lx),
                                ("Lxx", data.Lxx[0], ad.Lxx)):
            assert np.abs(mine - ref).max() <= 1e-9 * max(1.0, np.abs(ref).max()), (name, seed)
        assert np.abs(data.Fx[0][nv:, nv:]).max() > 0.1  # the jump is not trivial


def test_problem_with_an_impulse_knot(anymal):
    """Standing anymal on two feet, the other two touch down at knot 4, then four feet."""
    state, q_ref = anymal
    act = Actuation.floating_base(state)
    x0 = np.r_[q_ref, np.zeros(state.nv)]
    x0[state.nq + 2] = -0.05  # the base moving down a little

    def contact_knot(feet, terminal=False):
        dyn = ContactDynamics(state, act, [Contact3D(state, f, (0.0, 50.0)) for f in feet])
        costs = CostSum(state, act.nu)
        costs.add("state", StateResidual(state, act.nu, x0), 1.0)
        if not terminal:
            costs.add("control", ControlResidual(state, act.nu), 1e-3)
        return ActionModel(dyn, costs, 1e-2, terminal=terminal)

    two, four = contact_knot(ANYMAL_FEET[:2]), contact_knot(ANYMAL_FEET)
    running = [two] * 4 + [impulse_model(state, ANYMAL_FEET[2:])] + [four] * 5
    problem = ShootingProblem(x0, running, contact_knot(ANYMAL_FEET, terminal=True))
    xs, us = problem.initial_guess()
    assert not us[4].any() and np.array_equal(us[0], two.dynamics.quasi_static(x0))
    for name in ("fddp", "ddp"):
        result = SOLVERS[name](problem).solve(xs, us, max_iter=50)
        assert result.converged, name
        assert not result.us[4].any() and not result.K[4].any() and not result.k[4].any(), name
        assert result.max_gap <= 1e-8 * max(1.0, np.abs(result.xs).max()), name
        # after the impact the touching-down feet stand still (world velocity 0)
        model, d = state.model, state.model.createData()
        q, v = result.xs[5][:state.nq], result.xs[5][state.nq:]
        pin.forwardKinematics(model, d, q, v)
        for f in ANYMAL_FEET[2:]:
            vf = pin.getFrameVelocity(model, d, model.getFrameId(f), pin.LOCAL_WORLD_ALIGNED).linear
            assert np.abs(vf).max() <= 1e-9 * max(1.0, np.abs(v).max()), (name, f)


def test_touchdown_problem_matches_crocoddyl(anymal):
    """The touchdown problem above against Crocoddyl, whose impulse knot has nu = 0."""
    crocoddyl = pytest.importorskip("crocoddyl")
    state, q_ref = anymal
    act = Actuation.floating_base(state)
    x0 = np.r_[q_ref, np.zeros(state.nv)]
    x0[state.nq + 2] = -0.05
    w = np.r_[[0.0] * 3, [500.0] * 3, [0.01] * (state.nv - 6), [10.0] * state.nv] ** 2
    cs = crocoddyl.StateMultibody(state.model)
    cact = crocoddyl.ActuationModelFloatingBase(cs)

    def knot(feet, terminal=False):
        dyn = ContactDynamics(state, act, [Contact3D(state, f, (0.0, 50.0)) for f in feet])
        costs = CostSum(state, act.nu)
        costs.add("state", StateResidual(state, act.nu, x0), 10.0, activation=WeightedQuadratic(w))
        contacts = crocoddyl.ContactModelMultiple(cs, cact.nu)
        for f in feet:
            contacts.addContact(f + "_contact", crocoddyl.ContactModel3D(
                cs, state.model.getFrameId(f), np.zeros(3), pin.LOCAL_WORLD_ALIGNED, cact.nu, np.array([0.0, 50.0])))
        ccosts = crocoddyl.CostModelSum(cs, cact.nu)
        ccosts.addCost("state", crocoddyl.CostModelResidual(cs, crocoddyl.ActivationModelWeightedQuad(w),
                                                            crocoddyl.ResidualModelState(cs, x0, cact.nu)), 10.0)
        if not terminal:
            costs.add("control", ControlResidual(state, act.nu), 1e-1)
            ccosts.addCost("control", crocoddyl.CostModelResidual(cs, crocoddyl.ResidualModelControl(cs, cact.nu)), 1e-1)
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(cs, cact, contacts, ccosts, 0.0, True)
        return (ActionModel(dyn, costs, 1e-2, terminal=terminal),
                crocoddyl.IntegratedActionModelEuler(dam, 0.0 if terminal else 1e-2))

    def touchdown(feet):
        model = impulse_model(state, feet)
        impulses = crocoddyl.ImpulseModelMultiple(cs)
        for f in feet:
            impulses.addImpulse(f + "_impulse", crocoddyl.ImpulseModel3D(cs, state.model.getFrameId(f),
                                                                         pin.LOCAL_WORLD_ALIGNED))
        ccosts = crocoddyl.CostModelSum(cs, 0)
        ccosts.addCost("state", crocoddyl.CostModelResidual(cs, crocoddyl.ResidualModelState(cs, cs.zero(), 0)), 1.0)
        ccosts.addCost("foot", crocoddyl.CostModelResidual(cs, crocoddyl.ResidualModelFrameTranslation(
            cs, state.model.getFrameId(feet[0]), np.array(FOOT_TARGET), 0)), 1e3)
        return model, crocoddyl.ActionModelImpulseFwdDynamics(cs, impulses, ccosts, 0.0, 0.0, True)

    two, four, hit = knot(ANYMAL_FEET[:2]), knot(ANYMAL_FEET), touchdown(ANYMAL_FEET[2:])
    end = knot(ANYMAL_FEET, terminal=True)
    knots = [two] * 4 + [hit] + [four] * 5
    problem = ShootingProblem(x0, [k[0] for k in knots], end[0])
    cproblem = crocoddyl.ShootingProblem(x0, [k[1] for k in knots], end[1])
    xs, us = problem.initial_guess()
    result = SOLVERS["fddp"](problem).solve(xs, us, max_iter=100)
    solver = crocoddyl.SolverFDDP(cproblem)
    cus = [np.zeros(0) if t == 4 else u for t, u in enumerate(us)]
    assert solver.solve(list(xs), cus, 100, False) and result.converged
    assert abs(result.cost - solver.cost) <= 1e-6 * abs(solver.cost)
    assert result.iterations == solver.iter + 1  # Crocoddyl's iter: the index of the converged iteration
    assert np.abs(result.xs - np.array(solver.xs)).max() <= 1e-6 * max(1.0, np.abs(result.xs).max())


@pytest.mark.parametrize("robot, feet, six_d", CASES)
def test_impulse_jacobians_do_not_depend_on_earlier_calls(request, robot, feet, six_d):
    """Pinocchio 4.0.0 leaves buffers of the impulse derivatives stale (ImpulseDynamics clears them)."""
    state, q_ref = request.getfixturevalue(robot)
    model = impulse_model(state, feet, six_d)
    x, y = random_state(state, q_ref, 1)[None], random_state(state, q_ref, 2)[None]
    u = np.zeros((1, model.nu))
    fresh, used = model.create_data(1), model.create_data(1)
    model.calc_diff(fresh, x, u)
    model.calc_diff(used, y, u)
    model.calc(used, y, u)
    model.calc_diff(used, x, u)
    np.testing.assert_array_equal(used.Fx, fresh.Fx)
    np.testing.assert_array_equal(used.dyn.df_dx, fresh.dyn.df_dx)
