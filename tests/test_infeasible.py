"""Problems refused or reported honestly: a start state x0 that violates a hard state
constraint (refused before any iteration, naming it and the amount), NaN constraint values
(never a violation of 0), one solver object used by two threads (a SolverError), and the
horizon's memory estimate (docs/design.md sections 2 and 7)."""
from __future__ import annotations

import re
import threading
import tomllib
import tracemalloc

import coal
import numpy as np
import pinocchio as pin
import pytest

from pinddp import (ActionModel, ControlResidual, CostSum, ForwardDynamics, InputError, SolverError,
                    StateMultibody, TaskError, load_robot)
from pinddp.core.constraints import PythonConstraint
from pinddp.core.problem import MAX_BYTES, ShootingProblem
from pinddp.multibody.limits import JointPositionLimits
from pinddp.multibody.residuals import StateResidual
from pinddp.solvers import SOLVERS
from pinddp.tasks.catalogue import bundled_tasks
from pinddp.tasks.loader import load_task

LOCK = ["panda_finger_joint1", "panda_finger_joint2"]


@pytest.fixture(scope="module")
def panda_task():
    with open(bundled_tasks()["panda_collision"], "rb") as fh:
        doc = tomllib.load(fh)
    doc.pop("constraint", None)
    return doc


def _with(doc, constraints, q0=None):
    d = dict(doc, constraint=constraints, robot=dict(doc["robot"]))
    if q0 is not None:
        d["robot"]["q0"] = q0
    return d


def _tcp(doc):
    robot = load_robot("panda_collision", locked_joints=LOCK)
    q0 = np.array(doc["robot"]["q0"])
    return robot, q0, robot.frame_placement(robot.frame_id("panda_hand_tcp"), q0).translation


def _refused(doc) -> str:
    with pytest.raises(TaskError) as info:
        load_task(doc)
    msg = str(info.value)
    assert "\n" not in msg and "cannot hold at the start state x0" in msg
    return msg


def test_start_pose_inside_an_obstacle(panda_task):
    """The hand inside a sphere: refused at load, naming the obstacle, the geometry and
    the penetration depth, which coal (placed by pin.updateGeometryPlacements) confirms."""
    robot, q0, p = _tcp(panda_task)
    msg = _refused(_with(panda_task, [{"kind": "obstacle", "name": "ball", "shape": "sphere",
                                       "center": list(p), "radius": 0.08}]))
    assert "constraint 'ball'" in msg and "sphere obstacle at" in msg
    geom, depth = re.search(r"collision geometry '([^']+)' is ([0-9.e-]+) m inside", msg).groups()
    gm = robot.collision_model
    data, gdata = robot.model.createData(), gm.createData()
    pin.updateGeometryPlacements(robot.model, data, gm, gdata, q0)
    k = gm.getGeometryId(geom)
    M = gdata.oMg[k]
    d = coal.distance(gm.geometryObjects[k].geometry, coal.Transform3s(M.rotation, M.translation),
                      coal.Sphere(0.08), coal.Transform3s(np.eye(3), p), coal.DistanceRequest(), coal.DistanceResult())
    assert d < 0 and abs(float(depth) + d) <= 1e-3 * abs(d)
    others = [coal.distance(g.geometry, coal.Transform3s(gdata.oMg[i].rotation, gdata.oMg[i].translation),
                            coal.Sphere(0.08), coal.Transform3s(np.eye(3), p), coal.DistanceRequest(),
                            coal.DistanceResult()) for i, g in enumerate(gm.geometryObjects)]
    assert d == pytest.approx(min(others), rel=1e-9, abs=1e-12)  # the deepest geometry is named


def test_start_sphere_inside_a_box(panda_task):
    _, _, p = _tcp(panda_task)
    msg = _refused(_with(panda_task, [{"kind": "obstacle", "shape": "box", "center": list(p), "size": [0.1, 0.1, 0.1],
                                       "spheres": [{"frame": "panda_hand_tcp", "radius": 0.01}]}]))
    # the tcp at the box centre: 0.05 m to the nearest face, plus the sphere's radius
    assert "frame 'panda_hand_tcp'" in msg and "0.06 m inside the box obstacle" in msg


def test_start_outside_joint_limits(panda_task):
    robot, q0, _ = _tcp(panda_task)
    q = q0.copy()
    q[3] = -3.2
    msg = _refused(_with(panda_task, [{"kind": "joint_position_limits"}], q0=list(q)))
    lower = robot.model.lowerPositionLimit[3]
    assert "joint 'panda_joint4'" in msg and f"{lower - q[3]:.3g} below its lower bound {lower:.6g}" in msg


def test_start_outside_a_frame_box(panda_task):
    _, _, p = _tcp(panda_task)
    msg = _refused(_with(panda_task, [{"kind": "frame_box", "frame": "panda_hand_tcp", "upper": [1.0, 1.0, 0.3]}]))
    assert "frame 'panda_hand_tcp' world z" in msg and f"{p[2] - 0.3:.3g} above its upper bound 0.3" in msg


def test_terminal_only_or_satisfied_constraints_load(panda_task):
    _, _, p = _tcp(panda_task)
    ball = {"kind": "obstacle", "shape": "sphere", "center": list(p), "radius": 0.08, "knots": "terminal"}
    load_task(_with(panda_task, [ball]))  # x0 is not a terminal knot
    load_task(_with(panda_task, [dict(ball, knots="all", center=[2.0, 2.0, 2.0])]))


# -- NaN constraint values ----------------------------------------------------------------------
def _arm_problem(constraints=(), T=20):
    robot = load_robot("ur5")
    state = StateMultibody(robot.model)
    dyn = ForwardDynamics(state)
    x0 = np.concatenate([robot.q0, np.zeros(state.nv)])
    costs = CostSum(state, dyn.nu)
    costs.add("u", ControlResidual(state, dyn.nu), 1e-3)
    goal = x0.copy()
    goal[0] += 0.5
    costs.add("x", StateResidual(state, dyn.nu, goal), 1.0)
    made = [c(state, dyn) for c in constraints]
    run = ActionModel(dyn, costs, 0.01, constraints=made)
    return ShootingProblem(x0, run, ActionModel(dyn, CostSum(state, dyn.nu), terminal=True), T)


def test_nan_constraint_is_non_finite_never_zero():
    def nan_constraint(state, dyn):
        return PythonConstraint(state, dyn.nu, 1, lambda x, u: [np.nan],
                                lambda x, u: (np.zeros((1, state.ndx)), None), name="user_g")

    res = SOLVERS["al"](_arm_problem([nan_constraint])).solve()
    assert res.status == "non_finite" and not res.converged
    assert not np.isfinite(res.max_violation)
    assert "user_g" in res.message


# -- one solver object, two threads ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["fddp", "al"])
def test_second_thread_on_one_solver_is_refused(name):
    problem = _arm_problem()
    started, release = threading.Event(), threading.Event()

    def hold(solver, record):  # the first solve waits inside its first iteration
        started.set()
        release.wait(30)

    solver = SOLVERS[name](problem, None, [hold])
    results = []
    worker = threading.Thread(target=lambda: results.append(solver.solve(max_iter=3)))
    worker.start()
    try:
        assert started.wait(30)
        with pytest.raises(SolverError, match="already solving in another thread; create one solver per thread"):
            solver.solve()
    finally:
        release.set()
        worker.join(60)
    assert len(results) == 1 and results[0].iterations >= 1
    solver.callbacks = []
    solver.solve(max_iter=1)  # free again once the first solve returned


def test_solvers_per_thread_share_one_problem():
    problem = _arm_problem()
    reference = SOLVERS["fddp"](problem).solve()
    out = [None, None]

    def run(i):
        out[i] = SOLVERS["fddp"](problem).solve()

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    for r in out:
        assert r.iterations == reference.iterations
        assert r.cost == pytest.approx(reference.cost, rel=1e-12)


# -- the horizon's memory estimate -------------------------------------------------------------------
def _limits(constrained):
    return [lambda s, d: JointPositionLimits(s, d.nu)] if constrained else []


def _peak(T, constrained):
    tracemalloc.start()
    problem = _arm_problem(_limits(constrained), T)
    SOLVERS["al" if constrained else "fddp"](problem).solve(max_iter=1)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


@pytest.mark.parametrize("constrained", [False, True])
def test_memory_estimate_covers_the_measured_use(constrained):
    """The T guard's bytes per knot are at least what a solve allocates per knot (tracemalloc
    peak difference of two horizons) and not far above."""
    measured = (_peak(1200, constrained) - _peak(200, constrained)) / 1000
    with pytest.raises(InputError, match="GiB") as info:  # the guard, before a list of 1e12 models
        _arm_problem(_limits(constrained), T=10 ** 12)
    per_knot = MAX_BYTES / (int(re.search(r"T <= (\d+)", str(info.value)).group(1)) + 1)
    assert measured <= 1.1 * per_knot and per_knot <= 2.0 * measured, (measured, per_knot)
