"""Gait problems (pinddp.multibody.gaits) against Crocoddyl 3.2.1's generators
(crocoddyl.utils.quadruped.SimpleQuadrupedalGaitProblem, crocoddyl.utils.biped.
SimpleBipedGaitProblem): the same knots (count, impulse positions), the same cost of
Crocoddyl's initial guess knot by knot, and FDDP reaching the same optimum in the same
number of iterations. Problems are shorter than Crocoddyl's examples (fewer knots), some
with other step parameters."""
from __future__ import annotations

import numpy as np
import pinocchio as pin  # before crocoddyl
import pytest
import example_robot_data as erd

from pinddp.errors import FrameNotFound, InputError, TaskError
from pinddp.multibody.gaits import BipedGait, QuadrupedGait
from pinddp.multibody.state import StateMultibody
from pinddp.solvers.fddp import FDDP
from pinddp.tasks.loader import load_task, solve_task
from pinddp.viz.report import task_report

crocoddyl = pytest.importorskip("crocoddyl")
from crocoddyl.utils.biped import SimpleBipedGaitProblem  # noqa: E402
from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem  # noqa: E402

ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
TALOS_FEET = ("right_sole_link", "left_sole_link")


@pytest.fixture(scope="module")
def anymal():
    model = erd.load("anymal").model
    return model, QuadrupedGait(StateMultibody(model), ANYMAL_FEET)


@pytest.fixture(scope="module")
def talos():
    model = erd.load("talos_legs").model
    return model, BipedGait(StateMultibody(model), TALOS_FEET)


# (robot, gait, Crocoddyl's method, args after x0, FDDP th_stop)
CASES = [
    ("anymal", "trotting", "createTrottingProblem", (0.15, 0.1, 1e-2, 10, 2), 1e-9),
    # the example's size: the backward pass needs V symmetrized here (pinddp.core.backward)
    ("anymal", "trotting", "createTrottingProblem", (0.15, 0.1, 1e-2, 25, 2), 1e-9),
    ("anymal", "walking", "createWalkingProblem", (0.25, 0.15, 1e-2, 8, 2), 1e-9),
    ("anymal", "pacing", "createPacingProblem", (0.2, 0.08, 1e-2, 10, 3), 1e-9),
    ("anymal", "bounding", "createBoundingProblem", (0.1, 0.12, 1e-2, 10, 2), 1e-9),
    ("anymal", "jumping", "createJumpingProblem", (0.1, [0.0, 0.2, 0.0], 1e-2, 5, 8), 1e-9),
    ("talos", "walking", "createWalkingProblem", (0.4, 0.1, 0.03, 8, 2), 1e-7),
    ("talos", "jumping", "createJumpingProblem", (0.1, [0.1, 0.0, 0.0], 0.03, 6, 5), 1e-7),
]


def crocoddyl_problem(robot, model, method, x0, args):
    feet = ANYMAL_FEET if robot == "anymal" else TALOS_FEET
    gen = SimpleQuadrupedalGaitProblem(model, *feet) if robot == "anymal" else SimpleBipedGaitProblem(model, *feet)
    # createJumpingProblem writes into the jump-length list: give it a copy
    return getattr(gen, method)(x0, *[list(a) if isinstance(a, list) else a for a in args])


def build(request, robot, gait, method, args):
    model, gen = request.getfixturevalue(robot)
    x0 = gen.x0
    problem = getattr(gen, gait)(x0, *args)
    return model, problem, crocoddyl_problem(robot, model, method, x0, args)


def impulse_knots(cproblem):
    return [t for t, m in enumerate(cproblem.runningModels) if m.nu == 0]


@pytest.mark.parametrize("robot, gait, method, args, th_stop", CASES, ids=[f"{c[0]}-{c[1]}-{c[3][3]}" for c in CASES])
def test_gait_matches_crocoddyl(request, robot, gait, method, args, th_stop):
    model, problem, cproblem = build(request, robot, gait, method, args)
    assert problem.T == cproblem.T
    impulses = impulse_knots(cproblem)
    assert impulses == [t for t, m in enumerate(problem.running_models) if m.integrator.timed is False]
    # (a) the initial guess: the same quasi-static controls, the same cost knot by knot
    xs, us = problem.initial_guess()
    cus = cproblem.quasiStatic(list(xs[:-1]))
    for t in range(problem.T):
        ref = np.zeros(problem.nu) if t in impulses else cus[t]
        np.testing.assert_allclose(us[t], ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    data = problem.create_data()
    total = problem.calc(data, xs, us)
    ctotal = cproblem.calc(list(xs), cus)
    ccost = [d.cost for d in cproblem.runningDatas] + [cproblem.terminalData.cost]
    for t, (mine, ref) in enumerate(zip(data.cost, ccost)):
        assert abs(mine - ref) <= 1e-9 * max(abs(ref), 1e-12), (t, mine, ref)
    assert abs(total - ctotal) <= 1e-9 * abs(ctotal)
    # (b) FDDP from that guess: the same optimum, the same iterations
    result = FDDP(problem, th_stop=th_stop).solve(xs, us, max_iter=100)
    solver = crocoddyl.SolverFDDP(cproblem)
    solver.th_stop = th_stop
    converged = solver.solve(list(xs), cus, 100, False)
    assert converged and result.converged
    assert abs(result.cost - solver.cost) <= 1e-6 * abs(solver.cost), (result.cost, solver.cost)
    assert abs(result.iterations - (solver.iter + 1)) <= 1, (result.iterations, solver.iter + 1)
    assert np.abs(result.xs - np.array(solver.xs)).max() <= 1e-5 * max(1.0, np.abs(result.xs).max())


def test_jumping_keeps_the_jump_length(anymal):
    _, gen = anymal
    jump = [0.0, 0.3, 0.0]
    gen.jumping(gen.x0, 0.15, jump, 1e-2, 2, 2)
    assert jump == [0.0, 0.3, 0.0]


def test_unknown_foot_lists_the_feet(anymal):
    model, _ = anymal
    with pytest.raises(FrameNotFound, match="RH_FOOT"):
        QuadrupedGait(StateMultibody(model), ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOTX"))


def test_fixed_base_and_missing_reference_refused(anymal):
    with pytest.raises(InputError, match="free-flyer"):
        QuadrupedGait(StateMultibody(erd.load("double_pendulum").model), ANYMAL_FEET)
    model, _ = anymal
    with pytest.raises(InputError, match="standing"):
        QuadrupedGait(StateMultibody(model), ANYMAL_FEET, reference="crouching")


# -- the [gait] task table (pinddp.tasks.gaits) -------------------------------------------
def gait_doc(**gait):
    table = {"kind": "trotting", "feet": list(ANYMAL_FEET), "dt": 1e-2, "step_length": 0.15, "step_height": 0.1,
             "step_knots": 10, "support_knots": 2}
    table.update(gait)
    return {"name": "g", "robot": {"model": "anymal", "q0": "standing"}, "gait": table}


def test_gait_task_is_the_builders_problem(anymal):
    _, gen = anymal
    task = load_task(gait_doc())
    problem = task.build_problem()
    ref = gen.trotting(gen.x0, 0.15, 0.1, 1e-2, 10, 2)
    assert task.T == problem.T == ref.T
    xs, us = ref.initial_guess()
    assert problem.calc(problem.create_data(), xs, us) == ref.calc(ref.create_data(), xs, us)
    for kind, extra in (("walking", {}), ("jumping", {"jump_height": 0.1, "jump_length": [0.0, 0.1, 0.0],
                                                       "ground_knots": 3, "flying_knots": 4})):
        doc = gait_doc(kind=kind, **extra)
        if kind == "jumping":
            for k in ("step_length", "step_height", "step_knots", "support_knots"):
                del doc["gait"][k]
        task = load_task(doc)
        assert task.build_problem().T == task.T


def test_bundled_gait_task_converges():
    result = solve_task("anymal_trotting")
    assert result.converged


@pytest.mark.parametrize("change, error, match", [
    ({"gait": {"feet": ["LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOT"]}}, FrameNotFound, r"\[gait\]\.feet.*RH_FOOT"),
    ({"gait": {"feet": ["LF_FOOT", "RF_FOOT"]}}, TaskError, "4 foot frames"),
    ({"gait": {"kind": "troting"}}, TaskError, "trotting"),
    ({"gait": {"step_knots": 0}}, TaskError, "step_knots"),
    ({"robot": {"model": "panda", "q0": "default"}}, TaskError, "floating-base"),
    ({"robot": {"model": "anymal", "q0": "crouching"}}, TaskError, "crouching.*standing"),
    ({"gait": {"reference": "crouching"}}, TaskError, "no reference configuration 'crouching'.*standing"),
    ({"problem": {"T": 10, "dt": 0.01}}, TaskError, "builds its own knots"),
])
def test_gait_task_errors(change, error, match):
    doc = gait_doc()
    for table, values in change.items():
        doc.setdefault(table, {}).update(values)
    with pytest.raises(error, match=match):
        load_task(doc)


def test_report_of_a_gait_task():
    """The HTML report's torques of a gait: S u (zero on the free-flyer, and at impulse knots)."""
    task = load_task(gait_doc())
    problem = task.build_problem()
    result = solve_task(task)
    tau = task_report(problem, result)["tau"]
    assert tau.shape == (problem.T, problem.state.nv) and not tau[:, :6].any()
    np.testing.assert_array_equal(tau[:, 6:], result.us)
