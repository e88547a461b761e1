"""The URDF-limit excess of a trajectory (pinddp.multibody.limit_report) and the bundled
panda task's trajectory inside its URDF limits, both checked against computations made
outside pinddp: example-robot-data's model, its limit arrays, pin.rnea on the saved xs."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import example_robot_data as erd
import numpy as np
import pinocchio as pin
import pytest

from pinddp.multibody.dynamics import InverseDynamics
from pinddp.multibody.limit_report import format_limit_excess, limit_excess
from pinddp.multibody.state import StateMultibody
from pinddp.tasks.loader import load_task, solve_task
from pinddp.viz.report import task_report

TOL = 1e-6
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


@pytest.fixture(scope="module")
def panda_model():
    """example-robot-data's panda with the fingers locked at its q0, as the task locks them."""
    robot = erd.load("panda")
    ids = [robot.model.getJointId(j) for j in FINGERS]
    return pin.buildReducedModel(robot.model, ids, robot.q0)


@pytest.fixture(scope="module")
def unconstrained():
    """(task, result): the bundled panda task without its limit constraints, 20 FDDP
    iterations (already 0.3 rad past panda_joint6's lower limit, 4x its speed)."""
    task = dataclasses.replace(load_task("panda"), constraints=[])
    return task, solve_task(task, max_iter=20)


def _independent_excess(values, lower, upper, names):
    """(value, joint, knot) of the largest excess of values (N, n) over finite bounds."""
    best = (0.0, None, None)
    for t in range(values.shape[0]):
        for i in range(values.shape[1]):
            e = max(values[t, i] - upper[i], lower[i] - values[t, i])
            if e > best[0]:
                best = (e, names[i], t)
    return best


def test_bundled_panda_stays_inside_its_urdf_limits(tmp_path, panda_model):
    """`pinddp solve panda`: positions, velocities and torques inside the URDF's limits
    (1e-6), the torques recomputed by pin.rnea with the Euler accelerations
    (v_{t+1} - v_t) / dt (q_{t+1} = q_t + dt v_{t+1}: the saved us are those torques)."""
    npz, doc = tmp_path / "panda.npz", tmp_path / "panda.json"
    run = subprocess.run([sys.executable, "-m", "pinddp", "solve", "panda", "--quiet", "--save", str(npz),
                          "--json", str(doc)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    with np.load(npz) as z:
        xs, us = z["xs"], z["us"]
    m, dt = panda_model, 0.01
    q, v = xs[:, : m.nq], xs[:, m.nq:]
    assert xs.shape == (101, 14) and us.shape == (100, 7)
    # the Euler step, to round-off relative to the configurations' magnitude
    np.testing.assert_allclose(q[1:], q[:-1] + dt * v[1:], rtol=0, atol=1e-12 * max(1.0, np.abs(q).max()))
    data = m.createData()
    tau = np.array([pin.rnea(m, data, q[t], v[t], (v[t + 1] - v[t]) / dt) for t in range(100)])
    np.testing.assert_allclose(tau, us, rtol=0, atol=1e-7 * np.abs(us).max())
    assert (q >= m.lowerPositionLimit - TOL).all() and (q <= m.upperPositionLimit + TOL).all()
    assert (np.abs(v) <= m.velocityLimit + TOL).all()
    assert (np.abs(tau) <= m.effortLimit + TOL).all() and (np.abs(us) <= m.effortLimit + TOL).all()
    out = json.loads(doc.read_text())
    assert out["converged"] and out["max_violation"] <= TOL
    assert set(out["limit_excess"]) == {"position", "velocity", "torque"}
    assert all(e["value"] <= TOL for e in out["limit_excess"].values())
    assert "URDF limit excess: position" in run.stderr


def test_excess_of_an_unconstrained_solve_matches_an_independent_count(unconstrained, panda_model):
    task, res = unconstrained
    problem = task.build_problem()
    got = limit_excess(problem.state.model, problem.running_models[0].dynamics, res.xs, res.us)
    m = panda_model
    names = list(m.names[1:])
    q, v = res.xs[:, : m.nq], res.xs[:, m.nq:]
    want = {"position": _independent_excess(q, m.lowerPositionLimit, m.upperPositionLimit, names),
            "velocity": _independent_excess(v, -m.velocityLimit, m.velocityLimit, names),
            "torque": _independent_excess(res.us, -m.effortLimit, m.effortLimit, names)}
    assert want["position"][0] > 0.2 and want["velocity"][0] > 5.0  # the solve breaks the limits
    for kind, (value, joint, knot) in want.items():
        e = got[kind]
        assert (e["joint"], e["knot"]) == (joint, knot), kind
        assert e["value"] == pytest.approx(value, rel=1e-12, abs=1e-15), kind
    assert got["position"]["unit"] == "rad" and got["velocity"]["unit"] == "rad/s"
    assert res.limit_excess == got and res.to_json()["limit_excess"] == got
    line = format_limit_excess(got)
    assert f"position {got['position']['value']:.3g} rad ({got['position']['joint']} at knot" in line


def test_html_summary_shows_the_excess(unconstrained):
    task, res = unconstrained
    summary = task_report(task.build_problem(), res)["summary"]
    assert "limit_excess" not in summary
    e = res.limit_excess["velocity"]
    assert summary["URDF velocity limit excess"] == f"{e['value']:.3g} rad/s ({e['joint']} at knot {e['knot']})"


def test_inverse_dynamics_torques_are_rnea(panda_model, unconstrained):
    """Under inverse dynamics u are accelerations and the torques are RNEA(q, v, u)."""
    _, res = unconstrained
    m = panda_model
    state = StateMultibody(m)
    acc = 40.0 * np.sin(np.arange(res.us.size).reshape(res.us.shape))  # large: past the effort limits
    got = limit_excess(m, InverseDynamics(state), res.xs, acc)
    data = m.createData()
    tau = np.array([pin.rnea(m, data, res.xs[t, : m.nq], res.xs[t, m.nq:], acc[t]) for t in range(len(acc))])
    value, joint, knot = _independent_excess(tau, -m.effortLimit, m.effortLimit, list(m.names[1:]))
    assert value > 0
    assert (got["torque"]["joint"], got["torque"]["knot"]) == (joint, knot)
    assert got["torque"]["value"] == pytest.approx(value, rel=1e-12)


def test_a_robot_without_urdf_limits_reports_none():
    """The pendulums' URDFs give no limits (Pinocchio reads them as 0): nothing to exceed."""
    task = load_task("double_pendulum_continuous", validate=False)
    problem = task.build_problem()
    xs = np.tile(problem.x0, (3, 1))
    got = limit_excess(problem.state.model, problem.running_models[0].dynamics, xs, np.full((2, 2), 1e3))
    assert all(e["value"] is None for e in got.values())
    assert format_limit_excess(got) == ("URDF limit excess: position no URDF limit, velocity no URDF limit, "
                                        "torque no URDF limit")


def test_inside_the_limits_is_zero(panda_model):
    m = panda_model
    state = StateMultibody(m)
    x = np.concatenate([pin.neutral(m), np.zeros(m.nv)])
    x[3] = -1.0  # panda_joint4's limits are [-3.07, -0.07]
    got = limit_excess(m, InverseDynamics(state), np.tile(x, (2, 1)), np.zeros((1, m.nv)))
    assert got["position"]["value"] == 0.0 and got["position"]["joint"] is None
    assert got["velocity"]["value"] == 0.0 and got["torque"]["value"] == 0.0  # g(q) < effort here
    assert format_limit_excess(got) == "URDF limit excess: position 0, velocity 0, torque 0"
