"""Residuals of legged problems (pinddp.multibody.contact_residuals): centre of mass,
contact force, friction cone (anymal, 3D feet), wrench cone (talos_legs, 6D soles);
Jacobians against finite differences on the manifold, values and Jacobians against
Crocoddyl's residuals inside its contact DAM, the cone matrices against Crocoddyl's."""
from __future__ import annotations

import numpy as np
import pinocchio as pin  # before crocoddyl
import pytest
from _core_helpers import ANYMAL_FEET, TALOS_FEET, legged

from pinddp.core.action import ActionModel
from pinddp.core.activations import QuadraticBarrier, WeightedQuadratic
from pinddp.core.costs import CostSum
from pinddp.core.problem import ShootingProblem
from pinddp.errors import InputError
from pinddp.multibody.contact_residuals import (CoMPositionResidual, ContactForceResidual, FrictionConeResidual,
                                                ResidualBounds, WrenchConeResidual, friction_cone, wrench_cone)
from pinddp.multibody.contacts import Contact3D, Contact6D, ContactDynamics
from pinddp.multibody.dynamics import Actuation
from pinddp.multibody.residuals import (ControlResidual, FramePlacementResidual, FrameTranslationResidual,
                                       FrameVelocityResidual, StateResidual)
from pinddp.solvers import SOLVERS



def _standing(name, reference, contact, feet, gains):
    """(state, standing q, contact dynamics with every foot in contact)."""
    state, q = legged(name, reference)
    return state, q, ContactDynamics(state, Actuation.floating_base(state), [contact(state, f, gains) for f in feet])


@pytest.fixture(scope="module")
def anymal():
    return _standing("anymal", "standing", Contact3D, ANYMAL_FEET, (0, 50))


@pytest.fixture(scope="module")
def talos():
    return _standing("talos_legs", "half_sitting", Contact6D, TALOS_FEET, (0, 30))


def residuals(state, dyn, kind):
    nu = dyn.nu
    if kind == "3d":
        return {"com": CoMPositionResidual(state, nu, (0.1, -0.05, 0.4)),
                "force": ContactForceResidual(state, nu, dyn, "LH_FOOT_contact", (1.0, -2.0, 70.0)),
                "cone": FrictionConeResidual(state, nu, dyn, "RF_FOOT_contact", mu=0.7),
                # frame residuals read the kinematics the contact solve leaves in Pinocchio's data
                "foot": FrameTranslationResidual(state, nu, state.model.getFrameId("LF_FOOT"), (0.3, 0.2, 0.05)),
                "foot_velocity": FrameVelocityResidual(state, nu, state.model.getFrameId("RH_FOOT"))}
    return {"com": CoMPositionResidual(state, nu, (0.0, 0.1, 0.8)),
            "force": ContactForceResidual(state, nu, dyn, "right_sole_link_contact", np.arange(6.0)),
            "cone": WrenchConeResidual(state, nu, dyn, "left_sole_link_contact", mu=0.7, box=(0.1, 0.05)),
            "fcone": FrictionConeResidual(state, nu, dyn, "right_sole_link_contact", mu=0.5, inner=True),
            "foot": FramePlacementResidual(state, nu, state.model.getFrameId("left_sole_link"), (0.1, 0.1, 0.05))}


def knot_model(state, dyn, res):
    costs = CostSum(state, dyn.nu)
    for name, r in res.items():
        costs.add(name, r, 1.0)
    return ActionModel(dyn, costs, 1e-2)


def random_knot(state, q_ref, nu, seed=0):
    rng = np.random.default_rng(seed)
    q = pin.integrate(state.model, q_ref, 0.1 * rng.standard_normal(state.nv))
    return np.r_[q, 0.5 * rng.standard_normal(state.nv)], 5.0 * rng.standard_normal(nu)


@pytest.mark.parametrize("robot, kind", [("anymal", "3d"), ("talos", "6d")])
def test_residual_jacobians_match_finite_differences(request, robot, kind):
    state, q_ref, dyn = request.getfixturevalue(robot)
    res = residuals(state, dyn, kind)
    model = knot_model(state, dyn, res)
    x, u = random_knot(state, q_ref, dyn.nu)
    data, probe = model.create_data(1), model.create_data(1)
    model.calc_diff(data, x[None], u[None])

    def r_of(x, u):
        model.calc(probe, x[None], u[None])
        return {n: probe.costs.residuals[n].r[0].copy() for n in res}

    eps = 1e-6
    fd = {n: [] for n in res}
    for i in range(state.ndx + dyn.nu):
        dx, du = np.zeros(state.ndx), np.zeros(dyn.nu)
        if i < state.ndx:
            dx[i] = eps
        else:
            du[i - state.ndx] = eps
        rp, rm = r_of(state.integrate(x, dx), u + du), r_of(state.integrate(x, -dx), u - du)
        for n in res:
            fd[n].append((rp[n] - rm[n]) / (2 * eps))
    nv = state.nv
    for n, r in res.items():
        J = np.array(fd[n]).T
        d = data.costs.residuals[n]
        mine = np.hstack([d.Rq[0], np.zeros((r.nr, nv)) if d.Rv is None else d.Rv[0],
                          np.zeros((r.nr, dyn.nu)) if d.Ru is None else d.Ru[0]])
        assert np.abs(mine - J).max() <= 1e-5 * max(1.0, np.abs(J).max()), n
        np.testing.assert_allclose(d.r[0], r_of(x, u)[n], rtol=0, atol=1e-12 * max(1.0, np.abs(d.r).max()))


def crocoddyl_residuals(crocoddyl, cs, state, kind, nu):
    fid = state.model.getFrameId
    if kind == "3d":
        return {"com": crocoddyl.ResidualModelCoMPosition(cs, np.array([0.1, -0.05, 0.4]), nu),
                "force": crocoddyl.ResidualModelContactForce(cs, fid("LH_FOOT"), pin.Force(np.array([1.0, -2.0, 70.0]),
                                                             np.zeros(3)), 3, nu, True),
                "cone": crocoddyl.ResidualModelContactFrictionCone(cs, fid("RF_FOOT"),
                                                                    crocoddyl.FrictionCone(np.eye(3), 0.7, 4, False), nu, True),
                "foot": crocoddyl.ResidualModelFrameTranslation(cs, fid("LF_FOOT"), np.array([0.3, 0.2, 0.05]), nu),
                "foot_velocity": crocoddyl.ResidualModelFrameVelocity(cs, fid("RH_FOOT"), pin.Motion.Zero(), pin.LOCAL, nu)}
    return {"com": crocoddyl.ResidualModelCoMPosition(cs, np.array([0.0, 0.1, 0.8]), nu),
            "force": crocoddyl.ResidualModelContactForce(cs, fid("right_sole_link"), pin.Force(np.arange(6.0)), 6, nu, True),
            "cone": crocoddyl.ResidualModelContactWrenchCone(
                cs, fid("left_sole_link"), crocoddyl.WrenchCone(np.eye(3), 0.7, np.array([0.1, 0.05])), nu, True),
            "fcone": crocoddyl.ResidualModelContactFrictionCone(
                cs, fid("right_sole_link"), crocoddyl.FrictionCone(np.eye(3), 0.5, 4, True), nu, True),
            "foot": crocoddyl.ResidualModelFramePlacement(cs, fid("left_sole_link"),
                                                          pin.SE3(np.eye(3), np.array([0.1, 0.1, 0.05])), nu)}


@pytest.mark.parametrize("robot, kind", [("anymal", "3d"), ("talos", "6d")])
def test_residuals_match_crocoddyl(request, robot, kind):
    crocoddyl = pytest.importorskip("crocoddyl")
    state, q_ref, dyn = request.getfixturevalue(robot)
    res = residuals(state, dyn, kind)
    model = knot_model(state, dyn, res)
    cs = crocoddyl.StateMultibody(state.model)
    act = crocoddyl.ActuationModelFloatingBase(cs)
    contacts = crocoddyl.ContactModelMultiple(cs, act.nu)
    for c in dyn.contacts:
        C = crocoddyl.ContactModel3D(cs, c.frame_id, np.zeros(3), pin.LOCAL_WORLD_ALIGNED, act.nu, np.array([0.0, 50.0])) \
            if c.nc == 3 else crocoddyl.ContactModel6D(cs, c.frame_id, pin.SE3.Identity(), pin.LOCAL_WORLD_ALIGNED,
                                                        act.nu, np.array([0.0, 30.0]))
        contacts.addContact(c.name, C)
    costs = crocoddyl.CostModelSum(cs, act.nu)
    for name, r in crocoddyl_residuals(crocoddyl, cs, state, kind, act.nu).items():
        costs.addCost(name, crocoddyl.CostModelResidual(cs, r), 1.0)
    dam = crocoddyl.DifferentialActionModelContactFwdDynamics(cs, act, contacts, costs, 0.0, True)
    dd = dam.createData()
    nv = state.nv
    for seed in range(2):
        x, u = random_knot(state, q_ref, dyn.nu, seed)
        data = model.create_data(1)
        model.calc_diff(data, x[None], u[None])
        dam.calc(dd, x, u)
        dam.calcDiff(dd, x, u)
        for n in res:
            ref = dd.costs.costs[n].residual
            d = data.costs.residuals[n]
            Rx = np.hstack([d.Rq[0], np.zeros((res[n].nr, nv)) if d.Rv is None else d.Rv[0]])
            for what, mine, theirs in (("r", d.r[0], ref.r), ("Rx", Rx, ref.Rx),
                                       ("Ru", 0 * ref.Ru if d.Ru is None else d.Ru[0], ref.Ru)):
                assert np.abs(mine - theirs).max() <= 1e-9 * max(1.0, np.abs(theirs).max()), (n, what, seed)


def test_cones_match_crocoddyl():
    crocoddyl = pytest.importorskip("crocoddyl")
    R = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    for args in ((0.7, 4, None, False, 0.0, np.inf), (0.5, 6, R, True, 1.0, 100.0)):
        A, lower, upper = friction_cone(*args)
        c = crocoddyl.FrictionCone(np.eye(3) if args[2] is None else R, args[0], args[1], args[3], args[4], args[5])
        np.testing.assert_allclose(A, c.A, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(lower, c.lb)
        np.testing.assert_array_equal(upper, c.ub)
    for args in ((0.7, (0.1, 0.05), 4, None, True, 0.0, np.inf), (0.5, (0.2, 0.07), 6, R, False, 2.0, 300.0)):
        A, lower, upper = wrench_cone(*args)
        c = crocoddyl.WrenchCone(np.eye(3) if args[3] is None else R, args[0], np.array(args[1]), args[2], args[4],
                                 args[5], args[6])
        np.testing.assert_allclose(A, c.A, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(lower, c.lb)
        np.testing.assert_array_equal(upper, c.ub)


def test_cone_barrier_is_zero_inside(anymal):
    state, q_ref, dyn = anymal
    cone = FrictionConeResidual(state, dyn.nu, dyn, "LF_FOOT_contact")
    costs = CostSum(state, dyn.nu)
    costs.add("cone", cone, 10.0, activation=QuadraticBarrier(cone.lower, cone.upper))
    model = ActionModel(dyn, costs, 1e-2)
    x = np.r_[q_ref, np.zeros(state.nv)]
    data = model.create_data(1)
    model.calc(data, x[None], dyn.quasi_static(x)[None])  # standing: every foot inside its cone
    assert data.cost[0] == 0.0


def test_bad_cone_and_contact_arguments(anymal, talos):
    state, _, dyn = anymal
    with pytest.raises(InputError, match="even"):
        friction_cone(nf=5)
    with pytest.raises(InputError, match="mu"):
        friction_cone(mu=0.0)
    with pytest.raises(InputError, match="LF_FOOT_contact"):
        FrictionConeResidual(state, dyn.nu, dyn, "LF_FOOT")
    with pytest.raises(InputError, match="6D contact"):
        WrenchConeResidual(state, dyn.nu, dyn, "LF_FOOT_contact")
    costs = CostSum(state, dyn.nu)
    costs.add("force", ContactForceResidual(state, dyn.nu, dyn, "LF_FOOT_contact"))
    with pytest.raises(InputError, match="terminal"):
        ActionModel(dyn, costs, terminal=True).create_data(1)


def test_hard_friction_cones_through_the_al(anymal):
    """A standing anymal pushing its centre of mass forward with little friction (mu = 0.05):
    unconstrained, the feet leave their cones; with ResidualBounds on the cones the AL holds them."""
    state, q_ref, dyn = anymal
    x0 = np.r_[q_ref, np.zeros(state.nv)]
    com0 = pin.centerOfMass(state.model, state.model.createData(), q_ref)
    w = np.r_[[0.0] * 3, [500.0] * 3, [0.01] * (state.nv - 6), [10.0] * 6, [1.0] * (state.nv - 6)] ** 2
    cones = [FrictionConeResidual(state, dyn.nu, dyn, c.name, mu=0.05) for c in dyn.contacts]

    def knot(terminal, hard):
        costs = CostSum(state, dyn.nu)
        costs.add("com", CoMPositionResidual(state, dyn.nu, com0 + (0.04, 0.0, 0.0)), 1e6)
        costs.add("state", StateResidual(state, dyn.nu, x0), 1e1, activation=WeightedQuadratic(w))
        if not terminal:
            costs.add("control", ControlResidual(state, dyn.nu), 1e-1)
        constraints = [ResidualBounds(c, name=c.contact) for c in cones] if hard and not terminal else []
        return ActionModel(dyn, costs, 1e-2, constraints=constraints, terminal=terminal)

    def worst(xs, us):  # the largest cone violation along a trajectory
        model = knot(False, True)
        data = model.create_data(10)
        model.calc(data, xs[:-1], us)
        out = 0.0
        for c, cd in zip(model.constraints, data.constraints):
            c.calc(cd, data, xs[:-1], us)
            out = max(out, float(np.maximum(-cd.g, 0.0).max()))
        return out

    soft = SOLVERS["fddp"](ShootingProblem(x0, knot(False, False), knot(True, False), 10)).solve(max_iter=100)
    assert soft.converged and worst(soft.xs, soft.us) > 1.0  # [N]
    hard = SOLVERS["al"](ShootingProblem(x0, knot(False, True), knot(True, True), 10)).solve()
    assert hard.converged and hard.max_violation <= 1e-6
    assert worst(hard.xs, hard.us) <= 1e-6 and hard.cost > soft.cost


@pytest.mark.parametrize("curved_knots", [[1], [0, 2, 3, 4]])
def test_force_gauss_newton_terms_equal_the_dense_product(talos, curved_knots):
    """A cone's Gauss-Newton terms (through the force Jacobian, on the curved knots only
    when they are few) equal R^T diag(w Arr) R and R^T (w Ar) of its whole Jacobian R."""
    state, q, dyn = talos
    res = WrenchConeResidual(state, dyn.nu, dyn, "left_sole_link_contact", mu=0.7, box=(0.1, 0.05))
    model = knot_model(state, dyn, {"cone": res})
    N, ndx, nu = 5, state.ndx, dyn.nu
    rng = np.random.default_rng(3)
    X = np.array([random_knot(state, q, nu, seed=i)[0] for i in range(N)])
    U = np.array([random_knot(state, q, nu, seed=i)[1] for i in range(N)])
    data = model.create_data(N)
    model.calc_diff(data, X, U)
    rd = data.costs.residuals["cone"]
    Ar, Arr = np.zeros((N, res.nr)), np.zeros((N, res.nr))
    Ar[curved_knots] = rng.standard_normal((len(curved_knots), res.nr))
    Arr[curved_knots] = rng.uniform(0.5, 2.0, (len(curved_knots), res.nr))

    class Sums:
        Lx, Lxx = np.zeros((N, ndx)), np.zeros((N, ndx, ndx))
        Lu, Luu, Lxu = np.zeros((N, nu)), np.zeros((N, nu, nu)), np.zeros((N, ndx, nu))

    res.add_activation_gauss_newton(rd, 0.3, Ar, Arr, Sums)
    R = rd.R  # (N, nr, ndx + nu)
    H = np.einsum("nri,nr,nrj->nij", R, 0.3 * Arr, R)
    g = np.einsum("nri,nr->ni", R, 0.3 * Ar)
    scale = np.abs(H).max()
    for got, want in ((Sums.Lxx, H[:, :ndx, :ndx]), (Sums.Lxu, H[:, :ndx, ndx:]), (Sums.Luu, H[:, ndx:, ndx:])):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(Sums.Lx, g[:, :ndx], rtol=0, atol=1e-12 * np.abs(g).max())
    np.testing.assert_allclose(Sums.Lu, g[:, ndx:], rtol=0, atol=1e-12 * np.abs(g).max())
    flat = [t for t in range(N) if t not in curved_knots]
    assert not Sums.Lxx[flat].any() and not Sums.Lx[flat].any()


@pytest.mark.parametrize("standing", [False, True])
def test_a_cost_sum_gathers_its_force_terms_in_force_space(talos, standing):
    """Two feet's cones (and, on random knots, a force regularization) of one dynamics in
    one cost sum: their Gauss-Newton terms, summed in force space and multiplied by the
    forces' Jacobian once (ForceSpaceTerms), equal the sum over the terms of
    R^T diag(w Arr) R and R^T (w Ar). standing: all knots but one at rest under the
    quasi-static controls, their forces inside the cones, so that only the others are
    multiplied; a second evaluation starts from zero."""
    state, q, dyn = talos
    nu, ndx, N = dyn.nu, state.ndx, 6
    costs = CostSum(state, nu)
    for foot, w in (("left_sole_link_contact", 3.0), ("right_sole_link_contact", 0.5)):
        res = WrenchConeResidual(state, nu, dyn, foot, mu=0.7, box=(0.1, 0.05))
        costs.add(foot, res, w, activation=QuadraticBarrier(res.lower, res.upper))
    if not standing:
        costs.add("force", ContactForceResidual(state, nu, dyn, "right_sole_link_contact", np.arange(6.0)), 1e-3)
    model = ActionModel(dyn, costs, 1e-2)
    X = np.array([random_knot(state, q, nu, seed=i)[0] for i in range(N)])
    U = np.array([random_knot(state, q, nu, seed=i)[1] for i in range(N)])
    if standing:  # (knot 0 keeps its random state and controls)
        X[1:] = np.r_[q, np.zeros(state.nv)]
        U[1:] = dyn.quasi_static(X[1])
    data = model.create_data(N)
    for _ in range(2):
        model.calc_diff(data, X, U)
    H, g = np.zeros((N, ndx + nu, ndx + nu)), np.zeros((N, ndx + nu))
    for name, term in costs.terms.items():
        rd, w = data.costs.residuals[name], term.weight * model.cost_scale
        if term.activation.is_quadratic:
            Ar, Arr = rd.r, np.ones_like(rd.r)
        else:
            ad = data.costs.activations[name]
            Ar, Arr = ad.Ar, ad.Arr
        H += np.einsum("nri,nr,nrj->nij", rd.R, w * Arr, rd.R)
        g += np.einsum("nri,nr->ni", rd.R, w * Ar)
    live = np.abs(H).sum(axis=(1, 2)) > 0
    assert live[0] and (np.count_nonzero(live) < N // 2 if standing else live.all())
    scale = np.abs(H).max()
    for got, want in ((data.Lxx, H[:, :ndx, :ndx]), (data.Lxu, H[:, :ndx, ndx:]), (data.Luu, H[:, ndx:, ndx:])):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(data.Lx, g[:, :ndx], rtol=0, atol=1e-12 * np.abs(g).max())
    np.testing.assert_allclose(data.Lu, g[:, ndx:], rtol=0, atol=1e-12 * np.abs(g).max())
