"""Tests of pinddp.bench.oracle: the Crocoddyl problem it builds equals docs/design.md section 1.

The reference cost is computed here directly with Pinocchio (aba, symplectic Euler,
log6, ...), independently of both Crocoddyl and pinddp's own models.
"""

import importlib

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
oracle = importlib.import_module("pinddp.bench.oracle")
if not oracle.available():  # pragma: no cover
    pytest.skip("crocoddyl / mim_solvers not available", allow_module_level=True)
erd = pytest.importorskip("example_robot_data")

T, DT = 100, 0.01


def _arm_costs(frame, rotation=None):
    return [
        dict(kind="frame_placement", frame=frame, translation=[0.0, 0.0, 0.4],
             rotation=rotation, weight=1.0, terminal_weight=1e3),
        dict(kind="state", weight=1e-1),
        dict(kind="control", weight=1e-1),
    ]


def talos_arm():
    model = erd.load("talos_arm").model
    q0 = np.array([0.173046, 1.0, -0.52366, 0.0, 0.0, 0.1, -0.005])
    return model, np.concatenate([q0, np.zeros(model.nv)]), _arm_costs("gripper_left_joint")


def kinova():
    r = erd.load("kinova")
    return r.model, np.concatenate([r.q0, np.zeros(r.model.nv)]), _arm_costs("j2s6s200_end_effector")


def panda():
    r = erd.load("panda")
    m = r.model
    locked = [m.getJointId("panda_finger_joint1"), m.getJointId("panda_finger_joint2")]
    red = pin.buildReducedModel(m, locked, r.q0)
    q0 = r.q0[: red.nq].copy()
    return red, np.concatenate([q0, np.zeros(red.nv)]), _arm_costs("panda_hand_tcp")


# ----------------------------------------------------------------------------------
# Independent, hand-written docs/design.md section 1 cost (Pinocchio only)
# ----------------------------------------------------------------------------------
def _residual(model, data, spec, x, u, x0):
    nq = model.nq
    q = x[:nq]
    kind = spec["kind"]
    if kind in ("frame_placement", "frame_translation", "frame_rotation", "frame_velocity"):
        fid = model.getFrameId(spec["frame"])
        oMf = data.oMf[fid]
        R = np.eye(3) if spec.get("rotation") is None else np.asarray(spec["rotation"])
        p = np.asarray(spec.get("translation", np.zeros(3)))
        if kind == "frame_placement":
            return pin.log6(pin.SE3(R, p).actInv(oMf)).vector
        if kind == "frame_translation":
            return oMf.translation - p
        if kind == "frame_rotation":
            return pin.log3(R.T @ oMf.rotation)
        v = pin.getFrameVelocity(model, data, fid, pin.LOCAL).vector
        return v - np.asarray(spec.get("velocity", np.zeros(6)))
    if kind == "state":
        xr = x0 if spec.get("reference") is None else np.asarray(spec["reference"])
        return np.concatenate([pin.difference(model, xr[:nq], q), x[nq:] - xr[nq:]])
    if kind == "control":
        ur = np.zeros(model.nv) if spec.get("reference") is None else np.asarray(spec["reference"])
        return u - ur
    if kind == "control_gravity":
        return u - pin.computeGeneralizedGravity(model, data, q)
    raise ValueError(kind)


def direct_cost(model, x0, costs, xs, us, dt):
    """(total cost, gaps) from docs/design.md section 1 with Pinocchio only."""
    data = model.createData()
    nq, nv = model.nq, model.nv
    total = 0.0
    gaps = np.zeros((len(xs), 2 * nv))
    gaps[0] = np.concatenate([pin.difference(model, xs[0][:nq], x0[:nq]), x0[nq:] - xs[0][nq:]])
    for t, u in enumerate(us):
        x = xs[t]
        q, v = x[:nq], x[nq:]
        a = pin.aba(model, data, q, v, u)  # honours model.armature
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        lt = sum(
            s["weight"] * 0.5 * float(np.sum(_residual(model, data, s, x, u, x0) ** 2))
            for s in costs if s.get("weight")
        )
        total += dt * lt
        vn = v + dt * a
        qn = pin.integrate(model, q, dt * vn)
        xn = np.concatenate([qn, vn])
        nxt = xs[t + 1]
        gaps[t + 1] = np.concatenate([pin.difference(model, nxt[:nq], xn[:nq]), xn[nq:] - nxt[nq:]])
    xT = xs[-1]
    pin.forwardKinematics(model, data, xT[:nq], xT[nq:])
    pin.updateFramePlacements(model, data)
    total += sum(
        s["terminal_weight"] * 0.5 * float(np.sum(_residual(model, data, s, xT, np.zeros(nv), x0) ** 2))
        for s in costs if s.get("terminal_weight")
    )
    return total, gaps


def _random_trajectory(model, x0, rng, n=T):
    xs = [x0.copy()]
    for _ in range(n):
        q = pin.integrate(model, x0[: model.nq], 0.3 * rng.standard_normal(model.nv))
        xs.append(np.concatenate([q, rng.standard_normal(model.nv)]))
    us = [5.0 * rng.standard_normal(model.nv) for _ in range(n)]
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("robot", [talos_arm, kinova, panda])
def test_cost_and_gaps_match_direct_pinocchio(robot):
    model, x0, costs = robot()
    rng = np.random.default_rng(1)
    xs, us = _random_trajectory(model, x0, rng)
    xs[0] = pin.integrate(model, x0[: model.nq], 0.1 * np.ones(model.nv)).tolist() + list(x0[model.nq:])
    problem = oracle.build_crocoddyl_problem(model, x0, T, DT, costs)
    c_croc, g_croc = oracle.problem_calc(problem, xs, us)
    c_ref, g_ref = direct_cost(model, x0, costs, xs, us, DT)
    assert abs(c_croc - c_ref) <= 1e-10 * abs(c_ref)
    assert g_croc.shape == (T + 1, 2 * model.nv)
    assert np.allclose(g_croc, g_ref, atol=1e-9, rtol=1e-10)


def test_all_cost_kinds_match_direct_pinocchio():
    model, x0, _ = talos_arm()
    rng = np.random.default_rng(2)
    R = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    xref = x0 + 0.05
    costs = [
        dict(kind="frame_placement", frame="gripper_left_joint", translation=[0.1, 0.2, 0.3],
             rotation=R.tolist(), weight=2.0, terminal_weight=10.0),
        dict(kind="frame_translation", frame="gripper_left_joint", translation=[0.0, 0.1, 0.4],
             weight=3.0, terminal_weight=5.0),
        dict(kind="frame_rotation", frame="gripper_left_joint", rotation=R.tolist(),
             weight=0.7, terminal_weight=2.0),
        dict(kind="frame_velocity", frame="gripper_left_joint", velocity=[0.1, 0, 0, 0, 0.2, 0],
             weight=0.5, terminal_weight=1.0),
        dict(kind="state", reference=xref.tolist(), weight=0.1, terminal_weight=4.0),
        dict(kind="control", reference=[0.1] * model.nv, weight=0.01),
        dict(kind="control_gravity", weight=0.02),
    ]
    xs, us = _random_trajectory(model, x0, rng, 20)
    problem = oracle.build_crocoddyl_problem(model, x0, 20, DT, costs)
    c_croc, g_croc = oracle.problem_calc(problem, xs, us)
    c_ref, g_ref = direct_cost(model, x0, costs, xs, us, DT)
    assert abs(c_croc - c_ref) <= 1e-10 * abs(c_ref)
    assert np.allclose(g_croc, g_ref, atol=1e-9)


def test_armature_is_honoured_once():
    model, x0, costs = talos_arm()
    assert np.any(model.armature > 0)  # talos_arm ships armature 0.1
    problem = oracle.build_crocoddyl_problem(model, x0, 1, DT, costs)
    u = np.zeros(model.nv)
    d = problem.runningModels[0].createData()
    problem.runningModels[0].calc(d, x0, u)
    data = model.createData()
    a = pin.aba(model, data, x0[: model.nq], x0[model.nq:], u)
    M = pin.crba(model, data, x0[: model.nq])
    M = np.triu(M) + np.triu(M, 1).T
    assert np.allclose(d.differential.xout, a, atol=1e-12)
    # M already contains the armature: a = M^-1 (tau - nle)
    nle = pin.nonLinearEffects(model, data, x0[: model.nq], x0[model.nq:])
    assert np.allclose(np.linalg.solve(M, u - nle), a, atol=1e-10)


def test_rk4_cost_is_integrated_over_stages():
    model, x0, costs = talos_arm()
    problem = oracle.build_crocoddyl_problem(model, x0, 1, DT, costs, integrator="rk4")
    eul = oracle.build_crocoddyl_problem(model, x0, 1, DT, costs)
    u = np.ones(model.nv)
    m, d = problem.runningModels[0], problem.runningDatas[0]
    m.calc(d, x0, u)
    dam = m.differential
    st = m.state
    dd = dam.createData()
    ks, ls = [], []
    y = x0
    for c in (0.0, 0.5, 0.5, 1.0):
        if ks:
            y = st.integrate(x0, DT * c * ks[-1])
        dam.calc(dd, y, u)
        ks.append(np.concatenate([y[model.nq:], dd.xout]))
        ls.append(dd.cost)
    assert np.isclose(d.cost, DT / 6 * (ls[0] + 2 * ls[1] + 2 * ls[2] + ls[3]), rtol=1e-12)
    xnext = st.integrate(x0, DT / 6 * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3]))
    assert np.allclose(d.xnext, xnext, atol=1e-13)
    eul.runningModels[0].calc(eul.runningDatas[0], x0, u)
    assert not np.isclose(d.cost, eul.runningDatas[0].cost, rtol=1e-9)


def test_inverse_dynamics_layout():
    model, x0, _ = talos_arm()
    costs = [dict(kind="control", weight=1.0), dict(kind="state", weight=1.0, terminal_weight=1.0)]
    problem = oracle.build_crocoddyl_problem(model, x0, 2, DT, costs, dynamics="inverse")
    m = problem.runningModels[0]
    assert m.nu == model.nv and m.nh == 0 and m.ng == 0
    a = np.linspace(-1, 1, model.nv)
    d = m.createData()
    m.calc(d, x0, a)
    v1 = x0[model.nq:] + DT * a
    assert np.allclose(d.xnext[model.nq:], v1)
    assert np.isclose(d.differential.costs.costs["0_control"].cost, 0.5 * a @ a)


@pytest.mark.parametrize("robot", [talos_arm, kinova, panda])
def test_fddp_converges(robot):
    model, x0, costs = robot()
    problem = oracle.build_crocoddyl_problem(model, x0, T, DT, costs)
    res = oracle.solve_fddp(problem)
    assert res["converged"]
    assert res["iterations"] < 100
    assert res["xs"].shape == (T + 1, model.nq + model.nv)
    assert res["us"].shape == (T, model.nv)
    assert res["max_gap"] <= 1e-12 * max(1.0, np.abs(res["xs"]).max())
    c_ref, g_ref = direct_cost(model, x0, costs, res["xs"], res["us"], DT)
    assert abs(c_ref - res["cost"]) <= 1e-10 * c_ref
    # Recorded optima (crocoddyl 3.2.1, pin 4.0.0; see docs/crocoddyl_fddp_notes.md)
    expected = {"talos_arm": (6.0098487, 43), "kinova": (3.2352808, 15), "panda": (7.3888256, 48)}
    cost, iters = expected[robot.__name__]
    assert abs(res["cost"] - cost) <= 1e-7 * cost  # the recorded costs have 8 significant digits
    assert abs(res["iterations"] - iters) <= 2


def test_default_guess_is_quasi_static():
    model, x0, costs = talos_arm()
    problem = oracle.build_crocoddyl_problem(model, x0, 5, DT, costs)
    xs, us = oracle.default_initial_guess(problem)
    g = pin.computeGeneralizedGravity(model, model.createData(), x0[: model.nq])
    assert len(xs) == 6 and len(us) == 5
    assert np.allclose(us[0], g) and np.allclose(xs[-1], x0)


def test_csqp_joint_limits():
    """mim_solvers CSQP at default settings with the URDF joint limits as hard bounds.

    The talos_arm target is outside the joint limits (the free optimum violates them by
    up to 5 rad), so the limits are active.  At default settings (QP tolerances
    eps_abs = eps_rel = 1e-4) CSQP does not reach KKT <= 1e-6 within 100 iterations;
    we check feasibility and a small KKT residual instead of the converged flag.
    """
    model, x0, costs = talos_arm()
    T_, dt = 30, 0.03
    free = oracle.solve_fddp(oracle.build_crocoddyl_problem(model, x0, T_, dt, costs))
    q = free["xs"][:, : model.nq]
    assert np.max(q - model.upperPositionLimit) > 0.1 or np.max(model.lowerPositionLimit - q) > 0.1
    res = oracle.solve_csqp_joint_limits(model, x0, T_, dt, costs, max_iter=100)
    assert res["max_violation"] < 1e-6
    assert res["max_gap"] < 1e-6
    assert res["KKT"] < 1e-2
    assert res["cost"] > free["cost"]
    qc = res["xs"][:, : model.nq]
    assert np.all(qc >= model.lowerPositionLimit - 1e-6) and np.all(qc <= model.upperPositionLimit + 1e-6)


def test_inverse_dynamics_control_gravity_is_torque_minus_gravity():
    model, x0, _ = talos_arm()
    costs = [dict(kind="control_gravity", weight=1.0)]
    problem = oracle.build_crocoddyl_problem(model, x0, 1, DT, costs, dynamics="inverse")
    m = problem.runningModels[0]
    d = m.createData()
    x = x0.copy()
    x[model.nq:] = 0.3
    a = np.linspace(-1, 1, model.nv)
    m.calc(d, x, a)
    data = model.createData()
    q, v = x[: model.nq], x[model.nq:]
    r = pin.rnea(model, data, q, v, a) - pin.computeGeneralizedGravity(model, data, q)
    assert np.isclose(d.cost, DT * 0.5 * r @ r, rtol=1e-12)


def test_import_without_crocoddyl():
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['crocoddyl'] = None; sys.modules['mim_solvers'] = None\n"
        "import pinddp.bench.oracle as o\n"
        "assert o.available() is False\n"
    )
    from pathlib import Path

    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])
