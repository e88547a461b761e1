"""Constraint models: values against independent computations, analytic Jacobians against
finite differences taken on the manifold (perturb q through pin.integrate), task tables."""
import pathlib
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from pinddp import (ActionModel, CostSum, ControlResidual, ForwardDynamics, InverseDynamics,
                    StateMultibody, TaskError, load_robot)
from pinddp.multibody.collision import Obstacle
from pinddp.core.constraints import PythonConstraint, ResidualEquality
from pinddp.tasks.constraints import build_constraints
from pinddp.multibody.limits import FrameBox, JointPositionLimits, JointVelocityLimits, TorqueLimits
from pinddp.multibody.obstacles import FrameSpheresObstacle, ObstacleAvoidance
from pinddp.errors import FrameNotFound, InputError
from pinddp.multibody.residuals import FramePlacementResidual, FrameTranslationResidual

LOCK = ["panda_finger_joint1", "panda_finger_joint2"]


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda_collision", locked_joints=LOCK)


@pytest.fixture(scope="module")
def kinova():
    return load_robot("kinova")


def _model(state, dyn, constraint, terminal):
    costs = CostSum(state, dyn.nu)
    if terminal:
        return ActionModel(dyn, costs, terminal=True, constraints=[constraint])
    costs.add("u", ControlResidual(state, dyn.nu), 1e-3)
    return ActionModel(dyn, costs, 0.01, constraints=[constraint])


def _values(am, X, U):
    """g through the non-derivative path (the action model's kinematics, then calc)."""
    ad = am.create_data(X.shape[0])
    am.calc(ad, X, U)
    am.constraints[0].calc(ad.constraints[0], ad, X, U)
    return ad.constraints[0].g.copy()


def _derivatives(am, X, U):
    ad = am.create_data(X.shape[0])
    am.calc_diff(ad, X, U)
    am.constraints[0].calc_diff(ad.constraints[0], ad, X, U)
    return ad.constraints[0]


def rand_states(state, n, seed=0):
    """Deterministic states: q = neutral (+) dq with dq ~ U(-1.5, 1.5), v ~ N(0, 1)
    (pin.randomConfiguration draws from its own unseeded generator)."""
    rng = np.random.default_rng(seed)
    q0 = pin.neutral(state.model)
    return np.stack([np.concatenate([pin.integrate(state.model, q0, rng.uniform(-1.5, 1.5, state.nv)),
                                     rng.standard_normal(state.nv)]) for _ in range(n)])


def check_fd(state, dyn, constraint, terminal=False, n=3, seed=0, eps=1e-6, rtol=1e-4, atol=1e-6, X=None):
    """Gx, Gu (calc_diff) against central differences of g (calc) through state.integrate."""
    rng = np.random.default_rng(seed)
    am = _model(state, dyn, constraint, terminal)
    if X is None:
        X = rand_states(state, n, seed)
    n = X.shape[0]
    U = None if terminal else rng.standard_normal((n, dyn.nu))
    cd = _derivatives(am, X, U)
    # calc and calc_diff agree
    np.testing.assert_allclose(cd.g, _values(am, X, U), atol=1e-12 * max(1.0, np.abs(cd.g).max()))
    ndx = state.ndx
    if cd.Gx is not None:
        fd = np.zeros_like(cd.Gx)
        for i in range(ndx):
            e = np.zeros(ndx)
            e[i] = eps
            gp = _values(am, state.integrate(X, np.tile(e, (n, 1))), U)
            gm = _values(am, state.integrate(X, np.tile(-e, (n, 1))), U)
            fd[:, :, i] = (gp - gm) / (2 * eps)
        np.testing.assert_allclose(cd.Gx, fd, rtol=rtol, atol=atol)
    else:  # no state dependence: g must not move with x
        e = np.full(ndx, 1e-3)
        np.testing.assert_allclose(_values(am, state.integrate(X, np.tile(e, (n, 1))), U), cd.g)
    if not terminal and cd.Gu is not None:
        fd = np.zeros_like(cd.Gu)
        for i in range(dyn.nu):
            Up, Um = U.copy(), U.copy()
            Up[:, i] += eps
            Um[:, i] -= eps
            fd[:, :, i] = (_values(am, X, Up) - _values(am, X, Um)) / (2 * eps)
        np.testing.assert_allclose(cd.Gu, fd, rtol=rtol, atol=atol)
    return cd


# -- joint, velocity, torque limits ---------------------------------------------------------
def test_joint_position_limits_values_and_jacobian(panda):
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)
    c = JointPositionLimits(state, dyn.nu)
    m = panda.model
    assert c.nc == 2 * m.nq  # every panda joint is revolute with finite limits
    cd = check_fd(state, dyn, c)
    check_fd(state, dyn, JointPositionLimits(state, dyn.nu), terminal=True)
    # independent values: q - lower, upper - q
    X = rand_states(state, 2, 3)
    g = _values(_model(state, dyn, c, False), X, np.zeros((2, 7)))
    q = X[:, :7]
    np.testing.assert_allclose(np.sort(g, axis=1), np.sort(np.hstack([q - m.lowerPositionLimit, m.upperPositionLimit - q]), axis=1))


def test_position_limits_skip_joints_with_nq_ne_nv(kinova):
    """kinova has continuous joints (nq 2, nv 1): no position rows for them."""
    m = kinova.model
    state = StateMultibody(m)
    dyn = ForwardDynamics(state)
    c = JointPositionLimits(state, dyn.nu)
    plain = [j for j in range(1, m.njoints) if m.joints[j].nq == m.joints[j].nv]
    finite = sum(int(np.isfinite(m.lowerPositionLimit[m.joints[j].idx_q]) and abs(m.lowerPositionLimit[m.joints[j].idx_q]) < 1e10)
                 + int(np.isfinite(m.upperPositionLimit[m.joints[j].idx_q]) and abs(m.upperPositionLimit[m.joints[j].idx_q]) < 1e10)
                 for j in plain)
    assert m.nq != m.nv and c.nc == finite > 0
    check_fd(state, dyn, c)
    check_fd(state, dyn, JointVelocityLimits(state, dyn.nu))


def test_limit_overrides_and_infinite_bounds(panda):
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)
    lo = np.full(7, -np.inf)
    lo[0] = -0.5
    hi = np.full(7, np.inf)
    hi[3] = -1.0
    c = JointPositionLimits(state, dyn.nu, lower=lo, upper=hi)
    assert c.nc == 2
    X = np.concatenate([panda.q0, np.zeros(7)])[None]
    X[0, 3] = -2.0
    g = _values(_model(state, dyn, c, False), X, np.zeros((1, 7)))
    np.testing.assert_allclose(g[0], [panda.q0[0] + 0.5, -1.0 - (-2.0)])
    with pytest.raises(InputError, match="lower bound"):
        JointPositionLimits(state, dyn.nu, lower=np.ones(7), upper=np.zeros(7))
    with pytest.raises(InputError, match="7 entries"):
        JointVelocityLimits(state, dyn.nu, upper=[1.0, 2.0])


def test_velocity_limits(panda):
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)
    c = JointVelocityLimits(state, dyn.nu)
    cd = check_fd(state, dyn, c)
    assert c.nc == 14
    X = np.zeros((1, 14))
    X[0, 7:] = panda.model.velocityLimit * 1.5
    g = _values(_model(state, dyn, c, False), X, np.zeros((1, 7)))
    assert np.isclose(g.min(), -0.5 * panda.model.velocityLimit.max())


def test_torque_limits_forward_and_inverse(panda):
    state = StateMultibody(panda.model)
    fwd = ForwardDynamics(state)
    c = TorqueLimits(state, fwd)
    cd = check_fd(state, fwd, c)
    assert cd.Gx is None and c.nc == 14
    inv = InverseDynamics(state)
    ci = TorqueLimits(state, inv)
    cdi = check_fd(state, inv, ci, rtol=1e-5, atol=1e-5)
    # independent value: the RNEA torque against the effort limits
    rng = np.random.default_rng(1)
    x = rand_states(state, 1, 1)[0]
    u = rng.standard_normal(7)
    am = _model(state, inv, ci, False)
    g = _values(am, x[None], u[None])[0]
    tau = pin.rnea(panda.model, panda.model.createData(), x[:7], x[7:], u)
    e = panda.model.effortLimit
    np.testing.assert_allclose(np.sort(g), np.sort(np.concatenate([tau + e, e - tau])), rtol=1e-12, atol=1e-10)
    with pytest.raises(TaskError, match="running"):
        build_constraints(panda, state, fwd, [{"kind": "torque_limits", "knots": "terminal"}])


def test_frame_box_and_terminal_equalities(panda):
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)
    fid = panda.frame_id("panda_hand_tcp")
    c = FrameBox(state, dyn.nu, fid, [-np.inf, -0.2, 0.1], [0.6, np.inf, 0.9])
    assert c.nc == 4
    check_fd(state, dyn, c)
    check_fd(state, dyn, c, terminal=True)
    p = ResidualEquality(FrameTranslationResidual(state, dyn.nu, fid, [0.5, 0.1, 0.4]))
    cd = check_fd(state, dyn, p, terminal=True)
    assert p.equality
    M = ResidualEquality(FramePlacementResidual(state, dyn.nu, fid, [0.5, 0.1, 0.4], np.eye(3)))
    check_fd(state, dyn, M, terminal=True, rtol=1e-4, atol=1e-5)


def test_python_constraint(panda):
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)

    def fn(x, u):
        return np.array([1.0 - x[0] ** 2 - x[8] ** 2, (u[0] if u is not None else 0.0) + x[1]])

    def jac(x, u):
        Gx = np.zeros((2, 14))
        Gx[0, 0], Gx[0, 8], Gx[1, 1] = -2 * x[0], -2 * x[8], 1.0
        Gu = np.zeros((2, 7))
        Gu[1, 0] = 1.0
        return Gx, Gu

    c = PythonConstraint(state, dyn.nu, 2, fn, jac, uses_u=True, name="disc")
    check_fd(state, dyn, c)


# -- obstacles ----------------------------------------------------------------------------
def _coal_distance(robot, q, ob):
    """Independent: every collision geometry placed by pin.updateGeometryPlacements, coal.distance."""
    import coal

    m, gm = robot.model, robot.collision_model
    d, gd = m.createData(), gm.createData()
    pin.updateGeometryPlacements(m, d, gm, gd, q)
    shape = {"sphere": lambda: coal.Sphere(ob.radius), "capsule": lambda: coal.Capsule(ob.radius, ob.length),
             "box": lambda: coal.Box(*ob.size)}
    g, tf = shape[ob.shape](), coal.Transform3s(ob.rotation, ob.center)
    out = []
    for k, go in enumerate(gm.geometryObjects):
        M = gd.oMg[k]
        res = coal.DistanceResult()
        out.append(coal.distance(go.geometry, coal.Transform3s(M.rotation, M.translation), g, tf,
                                 coal.DistanceRequest(), res))
    return np.array(out)


@pytest.mark.parametrize("shape", ["sphere", "capsule", "box"])
def test_obstacle_collision_geometry(panda, shape):
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)
    R = pin.rpy.rpyToMatrix(0.3, -0.2, 0.5)
    ob = Obstacle(shape, center=[0.45, 0.05, 0.45], radius=0.12 if shape != "box" else None,
                  size=[0.2, 0.3, 0.15] if shape == "box" else None,
                  length=0.2 if shape == "capsule" else None, rotation=R)
    c = ObstacleAvoidance(state, dyn.nu, panda.collision_model, ob, margin=0.01)
    assert c.nc == len(panda.collision_model.geometryObjects)
    X = rand_states(state, 10, 7)
    X[0, :7] = [0.1, 0.3, 0.0, -1.6, 0.0, 1.9, 0.8]  # the hand near / inside the obstacle
    am = _model(state, dyn, c, False)
    g = _values(am, X, np.zeros((10, 7)))
    for t in range(10):  # closed forms (and coal for the other pairs) = coal on every pair
        np.testing.assert_allclose(g[t], _coal_distance(panda, X[t, :7], ob) - 0.01, atol=1e-9)
    cd = check_fd(state, dyn, c, X=X, eps=1e-6, rtol=1e-5, atol=1e-7)
    assert (cd.g < 0).sum() >= 3  # penetrating pairs are part of the check


def test_obstacle_gradient_matches_closed_form_for_spheres(panda):
    """Robot spheres vs a sphere obstacle: coal's gradient equals the closed form's."""
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)
    ob = Obstacle("sphere", center=[0.4, 0.1, 0.5], radius=0.1)
    gm = panda.collision_model
    spheres = [g for g in gm.geometryObjects if type(g.geometry).__name__ == "Sphere"]
    names = [g.name for g in spheres]
    c = ObstacleAvoidance(state, dyn.nu, gm, ob, geometries=names)
    m = panda.model
    sph = [(g.parentFrame, g.geometry.radius, (m.frames[g.parentFrame].placement.inverse() * g.placement).translation)
           for g in spheres]
    cs = FrameSpheresObstacle(state, dyn.nu, sph, ob)
    X = rand_states(state, 4, 2)
    a1, a2 = _model(state, dyn, c, False), _model(state, dyn, cs, False)
    U = np.zeros((4, 7))
    c1, c2 = _derivatives(a1, X, U), _derivatives(a2, X, U)
    np.testing.assert_allclose(c1.g, c2.g, atol=1e-9)
    np.testing.assert_allclose(c1.Gx, c2.Gx, atol=1e-7)
    check_fd(state, dyn, cs, X=X)


@pytest.mark.parametrize("shape", ["sphere", "capsule", "box"])
def test_point_signed_distance_closed_form(shape):
    R = pin.rpy.rpyToMatrix(0.1, 0.7, -0.4)
    ob = Obstacle(shape, center=[0.1, -0.2, 0.3], radius=0.15, size=[0.2, 0.4, 0.3], length=0.3, rotation=R) \
        if shape != "sphere" else Obstacle("sphere", [0.1, -0.2, 0.3], radius=0.15)
    if shape == "box":
        ob = Obstacle("box", [0.1, -0.2, 0.3], size=[0.2, 0.4, 0.3], rotation=R)
    if shape == "capsule":
        ob = Obstacle("capsule", [0.1, -0.2, 0.3], radius=0.15, length=0.3, rotation=R)
    import coal

    rng = np.random.default_rng(0)
    P = ob.center + 0.35 * rng.standard_normal((40, 3))
    d, n = ob.signed_distance_points(P)
    tiny = coal.Sphere(1e-9)
    for p, dp in zip(P, d):  # independent: coal with a point-sized sphere
        ref, _, _ = ob.distance_geometry(tiny, np.block([[np.eye(3), p[:, None]], [np.zeros((1, 3)), 1]]))
        assert abs(ref - dp) < 1e-6  # distances of ~0.1-1 m; coal's solver tolerance, not round-off
    eps = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        fd = (ob.signed_distance_points(P + e)[0] - ob.signed_distance_points(P - e)[0]) / (2 * eps)
        np.testing.assert_allclose(n[:, k], fd, atol=1e-5)


# -- task tables ----------------------------------------------------------------------------
def test_build_constraints_kinds(panda):
    state = StateMultibody(panda.model)
    dyn = ForwardDynamics(state)
    specs = [
        {"kind": "joint_position_limits"},
        {"kind": "joint_velocity_limits", "upper": [1.0] * 7},
        {"kind": "torque_limits"},
        {"kind": "obstacle", "shape": "sphere", "center": [0.4, 0, 0.5], "radius": 0.1, "margin": 0.02},
        {"kind": "obstacle", "shape": "box", "center": [0.4, 0, 0.2], "size": [0.1, 0.1, 0.1],
         "spheres": [{"frame": "panda_hand", "radius": 0.08}]},
        {"kind": "frame_box", "frame": "panda_hand_tcp", "lower": [-1, -1, 0.05]},
        {"kind": "terminal_frame_translation", "frame": "panda_hand_tcp", "translation": [0.5, 0, 0.4]},
        {"kind": "terminal_frame_placement", "frame": "panda_hand_tcp", "translation": [0.5, 0, 0.4]},
    ]
    run, term = build_constraints(panda, state, dyn, specs)
    assert [c.name for c in run] == ["joint_position_limits", "joint_velocity_limits", "torque_limits",
                                     "obstacle", "obstacle_2", "frame_box"]
    assert [c.name for c in term] == ["joint_position_limits", "joint_velocity_limits", "obstacle", "obstacle_2",
                                      "frame_box", "terminal_frame_translation", "terminal_frame_placement"]
    assert isinstance(run[4], FrameSpheresObstacle) and isinstance(run[3], ObstacleAvoidance)
    assert run[3].margin == 0.02 and term[-1].equality and not run[0].equality
    # ActionModels accept them, the terminal model without control-dependent ones
    ActionModel(dyn, CostSum(state, dyn.nu), 0.01, constraints=run)
    ActionModel(dyn, CostSum(state, dyn.nu), terminal=True, constraints=term)


@pytest.mark.parametrize("spec, match", [
    ({"kind": "joint_limits"}, r"unknown constraint kind 'joint_limits'.*joint_position_limits"),
    ({"kind": "obstacle", "shape": "cone", "center": [0, 0, 0]}, r"shape.*'cone'.*sphere, box, capsule"),
    ({"kind": "obstacle", "shape": "sphere", "center": [0, 0, 0]}, r"needs key 'radius'"),
    ({"kind": "obstacle", "shape": "sphere", "center": [0, 0], "radius": 0.1}, r"center must have 3 entries"),
    ({"kind": "obstacle", "shape": "sphere", "center": [0, 0, 0], "radius": -1}, r"radius must be > 0"),
    ({"kind": "obstacle", "shape": "box", "center": [0, 0, 0], "size": [1, 1, 1], "radius": 1}, r"radius.*not a parameter"),
    ({"kind": "joint_position_limits", "uper": [0] * 7}, r"unknown key 'uper'.*did you mean 'upper'"),
    ({"kind": "joint_position_limits", "lower": [0] * 3}, r"lower must have 7 entries"),
    ({"kind": "frame_box", "frame": "panda_hand_tcp"}, r"give 'lower' and/or 'upper'"),
    ({"kind": "terminal_frame_translation", "frame": "panda_hand_tcp"}, r"missing key 'translation'"),
    ({"kind": "terminal_frame_translation", "frame": "hand", "translation": [0, 0, 0]}, r"no frame 'hand'"),
    ({"kind": "terminal_frame_translation", "frame": "panda_hand", "translation": [0, 0, 0], "knots": "all"}, r"knots"),
    ({"kind": "obstacle", "shape": "sphere", "center": [0, 0, 0], "radius": 0.1, "geometries": ["nope"]}, r"no collision geometry 'nope'"),
])
def test_build_constraints_errors(panda, spec, match):
    state = StateMultibody(panda.model)
    expected = FrameNotFound if "frame 'hand'" in match else TaskError
    with pytest.raises(expected, match=match):
        build_constraints(panda, state, ForwardDynamics(state), [spec])


def test_build_constraints_unknown_joint(panda):
    from pinddp.errors import JointNotFound

    state = StateMultibody(panda.model)
    with pytest.raises(JointNotFound, match=r"joints.*no joint 'panda_joint9'.*valid joints: panda_joint1"):
        build_constraints(panda, state, ForwardDynamics(state), [{"kind": "joint_velocity_limits", "joints": ["panda_joint9"]}])


def test_frame_constraints_and_mesh_obstacle_on_kinova(kinova):
    """nq != nv (continuous joints): frame box, terminal placement, and the obstacle
    distance to kinova's mesh collision geometry (coal, separated configurations)."""
    state = StateMultibody(kinova.model)
    dyn = ForwardDynamics(state)
    fid = kinova.model.nframes - 1
    check_fd(state, dyn, FrameBox(state, dyn.nu, fid, [-0.3, -0.3, -0.1], [0.3, 0.3, 0.8]))
    check_fd(state, dyn, ResidualEquality(FramePlacementResidual(state, dyn.nu, fid, [0.3, 0.1, 0.4], np.eye(3))),
             terminal=True, rtol=1e-4, atol=1e-5)
    ob = Obstacle("sphere", center=[0.0, 0.0, 2.0], radius=0.1)  # above the arm: every mesh is clear of it
    c = ObstacleAvoidance(state, dyn.nu, kinova.collision_model, ob)
    cd = check_fd(state, dyn, c, rtol=1e-4, atol=1e-5)
    assert np.all(cd.g > 0)
    x = rand_states(state, 1, 1)[0]
    np.testing.assert_allclose(_values(_model(state, dyn, c, False), x[None], np.zeros((1, dyn.nu)))[0],
                               _coal_distance(kinova, x[: kinova.model.nq], ob), atol=1e-9)
