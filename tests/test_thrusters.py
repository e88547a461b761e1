"""Thruster actuation (pinddp.multibody.thrusters) and examples/quadrotor.py, Crocoddyl's
quadrotor_fwddyn: W against Crocoddyl's ActuationModelFloatingBaseThrusters, the dynamics'
Jacobians in u and x by finite differences, the FDDP solve against Crocoddyl's, the thrust
bounds under the AL solver, and a matrix actuation on the generic forward pass."""
from __future__ import annotations

import pathlib

import numpy as np
import pinocchio as pin
import pytest

import pinddp
from pinddp.errors import InputError
from pinddp.multibody.dynamics import Actuation, ForwardDynamics
from pinddp.multibody.thrusters import Thruster, thrust_limits, thrust_matrix, thruster_actuation

from test_examples import load

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "quadrotor.py"


@pytest.fixture(scope="module")
def ex():
    return load(EXAMPLE)


def tilted_rotors():
    """Rotors with tilted axes and both spins, for W's general case."""
    R1 = pin.utils.rotate("x", 0.3) @ pin.utils.rotate("y", -0.2)
    R2 = pin.utils.rotate("z", 1.1) @ pin.utils.rotate("x", -0.4)
    return [Thruster(pin.SE3(R1, np.array([0.2, -0.1, 0.05])), 0.02, "cw"),
            Thruster(pin.SE3(R2, np.array([-0.15, 0.3, -0.02])), 0.015, "ccw"),
            Thruster(pin.SE3(np.eye(3), np.array([0.0, -0.2, 0.0])), 0.01, "ccw")]


def copter_with_arm() -> pin.Model:
    """A free-flyer base (root_joint, as Crocoddyl requires) carrying a two-link arm."""
    model = pin.Model()
    inertia = pin.Inertia(1.2, np.array([0.01, 0.0, -0.02]), np.diag([0.02, 0.03, 0.04]))
    base = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root_joint")
    model.appendBodyToJoint(base, inertia, pin.SE3.Identity())
    parent = base
    for i, axis in enumerate((pin.JointModelRY(), pin.JointModelRX())):
        parent = model.addJoint(parent, axis, pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.1])), f"arm{i}")
        model.appendBodyToJoint(parent, pin.Inertia(0.2, np.array([0, 0, -0.05]), np.diag([1e-3] * 3)),
                                pin.SE3.Identity())
    return model


def crocoddyl_w(croc, model, rotors) -> np.ndarray:
    state = croc.StateMultibody(model)
    spin = {"cw": croc.ThrusterType.CW, "ccw": croc.ThrusterType.CCW}
    ths = [croc.Thruster(t.placement, t.ctorque, spin[t.spin]) for t in rotors]
    act = croc.ActuationModelFloatingBaseThrusters(state, ths)
    data = act.createData()
    u = np.linspace(0.5, 2.0, act.nu)
    act.calc(data, np.zeros(state.nx), u)
    return np.array(data.dtau_du), np.array(data.tau), u


@pytest.mark.parametrize("case", ["hector", "tilted_arm"])
def test_thrust_matrix_matches_crocoddyl(case, ex):
    pytest.importorskip("crocoddyl")
    import crocoddyl as croc

    if case == "hector":
        model, rotors = pinddp.load_robot("hector").model, ex.thrusters()
    else:
        model, rotors = copter_with_arm(), tilted_rotors()
    W = thrust_matrix(model, rotors)
    W_croc, tau_croc, u = crocoddyl_w(croc, model, rotors)
    assert W.shape == W_croc.shape == (model.nv, len(rotors) + model.nv - 6)
    np.testing.assert_allclose(W, W_croc, rtol=0, atol=1e-15)
    state = pinddp.StateMultibody(model)
    np.testing.assert_allclose(thruster_actuation(state, rotors).tau(u), tau_croc, rtol=1e-14, atol=1e-15)


def test_thrust_matrix_by_hand():
    """One rotor at p = (0.2, 0, 0) along z, ctorque 0.05, ccw: [e_z; p x e_z - 0.05 e_z]."""
    model = pinddp.load_robot("hector").model
    W = thrust_matrix(model, [Thruster(pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0])), 0.05, "ccw")])
    np.testing.assert_array_equal(W[:, 0], [0, 0, 1, 0, -0.2, -0.05])


def test_dynamics_jacobians_by_finite_differences():
    """a = ABA(q, v, W u): da/du = M^-1 W and da/dx against central differences."""
    model = copter_with_arm()
    state = pinddp.StateMultibody(model)
    dyn = ForwardDynamics(state, thruster_actuation(state, tilted_rotors()))
    rng = np.random.default_rng(4)
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    x = np.concatenate([q, rng.normal(size=model.nv)])
    u = rng.uniform(1.0, 4.0, dyn.nu)
    data = dyn.create_data(1)
    dyn.evaluate(data, x[None], u[None], derivatives=True)

    def acc(x, u):
        d = dyn.create_data(1)
        return dyn.evaluate(d, x[None], u[None], derivatives=False).a[0].copy()

    h = 1e-6
    da_du = np.column_stack([(acc(x, u + h * e) - acc(x, u - h * e)) / (2 * h) for e in np.eye(dyn.nu)])
    da_dx = np.column_stack([(acc(state.integrate(x, h * e), u) - acc(state.integrate(x, -h * e), u)) / (2 * h)
                             for e in np.eye(state.ndx)])
    np.testing.assert_allclose(data.da_du[0], da_du, rtol=1e-6, atol=1e-6 * np.abs(da_du).max())
    np.testing.assert_allclose(data.da_dx[0], da_dx, rtol=1e-5, atol=1e-6 * np.abs(da_dx).max())
    np.testing.assert_allclose(data.a[0], acc(x, u), rtol=1e-12, atol=1e-12)


def test_quadrotor_fddp_matches_crocoddyl(ex):
    """examples/quadrotor.py (T = 33, dt = 0.03) and Crocoddyl's quadrotor_fwddyn built
    from the same facts, FDDP from Crocoddyl's default guess: the same cost (1e-6 relative)."""
    pytest.importorskip("crocoddyl")
    import crocoddyl as croc

    robot, problem = ex.build_problem()
    xs0, us0 = ex.crocoddyl_guess(problem)
    result = pinddp.FDDP(problem, max_iter=100).solve(xs0, us0)

    model = robot.model
    state = croc.StateMultibody(model)
    spin = {"cw": croc.ThrusterType.CW, "ccw": croc.ThrusterType.CCW}
    act = croc.ActuationModelFloatingBaseThrusters(
        state, [croc.Thruster(t.placement, t.ctorque, spin[t.spin]) for t in ex.thrusters()])
    nu = act.nu
    goal = croc.CostModelResidual(state, croc.ResidualModelFramePlacement(
        state, model.getFrameId("base_link"), pin.SE3(np.eye(3), np.array([1.0, 0.0, 1.0])), nu))
    running, terminal = croc.CostModelSum(state, nu), croc.CostModelSum(state, nu)
    weights = np.array([0.1] * 3 + [1000.0] * 3 + [1000.0] * model.nv)
    running.addCost("xReg", croc.CostModelResidual(state, croc.ActivationModelWeightedQuad(weights),
                                                   croc.ResidualModelState(state, state.zero(), nu)), 1e-6)
    running.addCost("uReg", croc.CostModelResidual(state, croc.ResidualModelControl(state, nu)), 1e-6)
    running.addCost("trackPose", goal, 1e-2)
    terminal.addCost("goalPose", goal, 3.0)
    models = [croc.IntegratedActionModelEuler(croc.DifferentialActionModelFreeFwdDynamics(state, act, c), 3e-2)
              for c in (running, terminal)]
    solver = croc.SolverFDDP(croc.ShootingProblem(problem.x0, [models[0]] * 33, models[1]))
    assert solver.solve(list(xs0), list(us0), 100)

    assert result.converged
    assert result.cost == pytest.approx(solver.cost, rel=1e-6)
    np.testing.assert_allclose(result.us, np.array(solver.us), rtol=0, atol=1e-3 * np.abs(result.us).max())


def test_thrust_limits_hold_under_al(ex):
    """Thrusts bounded to [0, 5] N (hard): the AL solve keeps every thrust inside, where
    the unbounded FDDP solve needs negative and much larger thrusts."""
    _, free = ex.build_problem()
    _, bounded = ex.build_problem(max_thrust=5.0)
    guess = ex.crocoddyl_guess(free)
    unbounded = pinddp.FDDP(free).solve(*guess)
    assert unbounded.us.min() < -1.0 and unbounded.us.max() > 10.0
    result = pinddp.SOLVERS["al"](bounded, max_iter=300).solve(*guess)
    assert result.converged
    assert result.max_violation <= 1e-4
    assert result.us.min() >= -1e-4 and result.us.max() <= 5.0 + 1e-4
    assert result.cost > unbounded.cost


def test_identity_matrix_actuation_takes_the_generic_pass():
    """Actuation.matrix(state, I) computes what the full actuation does: it has no lean
    Euler pass (euler_rollout is None), and its FDDP solve equals the full actuation's,
    which takes the lean one."""
    robot = pinddp.load_robot("double_pendulum")
    state = pinddp.StateMultibody(robot.model)
    results = []
    for act in (Actuation(state), Actuation.matrix(state, np.eye(state.nv))):
        dyn = ForwardDynamics(state, act)
        running = pinddp.CostSum(state, dyn.nu)
        running.add("state", pinddp.StateResidual(state, dyn.nu, np.array([np.pi, 0.0, 0.0, 0.0])), 1.0)
        running.add("control", pinddp.ControlResidual(state, dyn.nu), 1e-2)
        terminal = pinddp.CostSum(state, dyn.nu)
        terminal.add("state", pinddp.StateResidual(state, dyn.nu, np.array([np.pi, 0.0, 0.0, 0.0])), 100.0)
        problem = pinddp.ShootingProblem(np.zeros(4), pinddp.ActionModel(dyn, running, dt=0.02),
                                         pinddp.ActionModel(dyn, terminal, terminal=True), T=40)
        results.append(pinddp.FDDP(problem, max_iter=100).solve())
    full, matrix = results
    assert full.iterations == matrix.iterations
    assert matrix.cost == pytest.approx(full.cost, rel=1e-10)
    np.testing.assert_allclose(matrix.us, full.us, rtol=0, atol=1e-8 * np.abs(full.us).max())


def test_matrix_actuation_has_no_lean_pass():
    state = pinddp.StateMultibody(pinddp.load_robot("double_pendulum").model)
    act = Actuation.matrix(state, np.eye(state.nv))
    assert not act.full
    assert ForwardDynamics(state, act).euler_rollout(None, None, None, None, 0.02) is None
    assert Actuation.matrix(state, np.ones((state.nv, 3))).nu == 3


@pytest.mark.parametrize("bad, match", [
    (lambda s: Actuation.matrix(s, np.eye(3)), r"\(2, nu\)"),
    (lambda s: Actuation.matrix(s, np.zeros((2, 0))), r"\(2, nu\)"),
    (lambda s: Actuation.matrix(s, [[np.nan], [0.0]]), "finite"),
    (lambda s: thrust_matrix(s.model, [Thruster()]), "free-flyer"),
    (lambda s: Thruster(spin="up"), "spin"),
    (lambda s: Thruster(min_thrust=2.0, max_thrust=1.0), "min_thrust"),
    (lambda s: Thruster(placement=np.eye(4)), "SE3"),
    (lambda s: thrust_matrix(s.model, []), "Thruster"),
])
def test_input_errors(bad, match):
    state = pinddp.StateMultibody(pinddp.load_robot("double_pendulum").model)
    with pytest.raises(InputError, match=match):
        bad(state)


def test_thrust_limits_need_a_finite_bound():
    state = pinddp.StateMultibody(pinddp.load_robot("hector").model)
    with pytest.raises(InputError, match="infinite"):
        thrust_limits(state, [Thruster(min_thrust=-np.inf)])


def test_torque_limits_on_a_thrust_actuation():
    """TorqueLimits reads a control as a joint torque only when its column of S is a
    joint's unit vector: a thrust column (here also one exactly along the base's z, a unit
    vector on a free-flyer dof) has no URDF effort limit, so the bounds must be given; the
    arm's columns are torques of its joints (`joints` selects those)."""
    from pinddp.multibody.limits import TorqueLimits

    model = copter_with_arm()
    model.effortLimit[6:] = [3.0, 4.0]  # the arm joints' URDF effort limits
    state = pinddp.StateMultibody(model)
    rotors = tilted_rotors() + [Thruster(pin.SE3.Identity(), 0.0, "cw")]
    dyn = ForwardDynamics(state, thruster_actuation(state, rotors))
    assert dyn.nu == len(rotors) + 2 and np.count_nonzero(dyn.actuation.S[:, 3]) == 1  # the z thrust
    with pytest.raises(InputError, match="control 0 is not a joint torque"):
        TorqueLimits(state, dyn)
    with pytest.raises(InputError, match="control 0 is not a joint torque"):
        TorqueLimits(state, dyn, upper=np.full(dyn.nu, 5.0))
    box = TorqueLimits(state, dyn, lower=np.full(dyn.nu, -1.0), upper=np.full(dyn.nu, 2.0))  # as given
    assert sorted(box.rows.tolist()) == sorted(2 * list(range(dyn.nu)))
    arm = TorqueLimits(state, dyn, joints=["arm1"])  # the arm's second joint, by its URDF limit
    assert arm.rows.tolist() == [len(rotors) + 1] * 2
    assert arm.lower[len(rotors) + 1] == -4.0 and arm.upper[len(rotors) + 1] == 4.0
    # a selection S (here the full actuation, the base's dofs too) drives its joints: the
    # URDF's effort limits by default (none on the free flyer, 3 and 4 on the arm)
    full = TorqueLimits(state, ForwardDynamics(state))
    assert sorted(full.rows.tolist()) == [6, 6, 7, 7] and full.upper[7] == 4.0
