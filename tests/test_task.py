"""Task files: every class of bad input is caught before solving, with a precise message;
good files build the problem the API would build by hand."""
from __future__ import annotations

import copy
import functools
import importlib.util
import math
import tomllib

import numpy as np
import pinocchio as pin
import pytest

import pinddp
import pinddp.tasks.loader
from pinddp.errors import FrameNotFound, InputError, JointNotFound, RobotNotFound, TaskError
from pinddp.tasks.catalogue import bundled_tasks
from pinddp.tasks.loader import Task, load_task, solve_task
from pinddp.tasks.schema import COST_KINDS

PANDA = bundled_tasks()["panda"]
_load_robot = functools.cache(pinddp.tasks.loader.load_robot)


@pytest.fixture(autouse=True)
def cached_robots(monkeypatch):
    """Each robot is parsed once for this file (the loads, not the checks, are slow)."""
    monkeypatch.setattr(pinddp.tasks.loader, "load_robot", _load_robot)


@pytest.fixture
def doc():
    with open(PANDA, "rb") as fh:
        return tomllib.load(fh)


def pendulum(**problem) -> dict:
    """A small, quick task: double pendulum swing towards upright."""
    return {
        "robot": {"model": "double_pendulum", "q0": [math.pi, 0.0]},
        "problem": {"T": 30, "dt": 0.02, **problem},
        "cost": [
            {"kind": "state", "reference": [0.0, 0.0, 0.0, 0.0], "weight": 0.01, "terminal_weight": 100.0},
            {"kind": "control", "weight": 0.01},
        ],
    }


def error(task, cls=TaskError) -> str:
    with pytest.raises(cls) as info:
        load_task(task)
    assert type(info.value) is cls, f"{type(info.value).__name__}: {info.value}"
    msg = str(info.value)
    assert "\n" not in msg
    return msg


# -- good files ------------------------------------------------------------------------------
def test_bundled_panda_loads_and_builds():
    task = load_task("panda")
    assert isinstance(task, Task) and task.name == "panda"
    assert (task.T, task.dt, task.integrator, task.dynamics, task.solver) == (100, 0.01, "euler", "forward", "fddp")
    assert [c.kind for c in task.costs] == ["frame_placement", "state", "control"]
    problem, solver = task.build()
    # the URDF limits are constraints: the Augmented Lagrangian around the task's FDDP
    assert isinstance(problem, pinddp.ShootingProblem) and isinstance(solver, pinddp.SOLVERS["al"])
    assert isinstance(solver.inner, pinddp.FDDP)
    assert [c.kind for c in problem.running_models[0].constraints] == [
        "joint_position_limits", "joint_velocity_limits", "torque_limits"]
    assert problem.T == 100 and problem.state.nq == 7  # fingers locked
    run, term = problem.running_models[0], problem.terminal_model
    assert set(run.costs.terms) == {"frame_placement", "state", "control"}
    assert set(term.costs.terms) == {"frame_placement"}  # only terminal_weight > 0
    assert term.costs["frame_placement"].weight == 1000.0
    assert run.costs["state"].weight == 0.1
    # state reference defaults to x0 = (q_default, 0)
    q0 = task.robot.configuration("default")
    np.testing.assert_array_equal(run.costs["state"].residual.reference, np.r_[q0, np.zeros(7)])
    np.testing.assert_array_equal(problem.x0, np.r_[q0, np.zeros(7)])


def test_path_dict_and_name_give_the_same_task(doc):
    a, b, c = load_task("panda"), load_task(PANDA), load_task(doc)
    for t in (b, c):
        assert (t.T, t.dt, t.model, t.locked_joints, t.q0) == (a.T, a.dt, a.model, a.locked_joints, a.q0)
        assert [(x.kind, x.weight, x.terminal_weight) for x in t.costs] == [(x.kind, x.weight, x.terminal_weight) for x in a.costs]


def test_rotation_initial_is_the_frame_orientation_at_q0(doc):
    robot = load_task(doc).robot
    data = robot.model.createData()
    q0 = robot.configuration("default")
    pin.framesForwardKinematics(robot.model, data, q0)
    fid = robot.frame_id("panda_hand_tcp")
    doc["cost"][0]["translation"] = data.oMf[fid].translation.tolist()
    doc["cost"][0]["rotation"] = "initial"
    problem, _ = load_task(doc).build()
    res = problem.terminal_model.costs["frame_placement"].residual
    np.testing.assert_allclose(res.rotation, data.oMf[fid].rotation, atol=1e-15)  # rotation entries are <= 1
    # the goal is the pose at q0: the terminal cost vanishes at x0
    td = problem.terminal_model.create_data(1)
    cost = problem.terminal_model.calc(td, problem.x0[None])
    assert cost[0] == pytest.approx(0.0, abs=1e-20)  # r ~ 1e-16 (round-off of a rotation), squared


def test_every_cost_kind_builds_its_residual(doc):
    doc["cost"] = [
        {"kind": "frame_placement", "frame": "panda_hand_tcp", "translation": [0.5, 0, 0.5], "weight": 1.0},
        {"kind": "frame_translation", "frame": "panda_hand_tcp", "translation": [0.5, 0, 0.5], "terminal_weight": 2.0},
        {"kind": "frame_rotation", "frame": "panda_hand_tcp", "rotation": np.eye(3).tolist(), "weight": 1.0},
        {"kind": "frame_velocity", "frame": "panda_hand_tcp", "terminal_weight": 3.0},
        {"kind": "state", "weight": 1.0, "reference": [0.0] * 14},
        {"kind": "control", "weight": 1.0, "reference": [1.0] * 7},
        {"kind": "control_gravity", "weight": 1.0, "name": "gravity"},
        {"kind": "control", "weight": 2.0},
    ]
    problem, _ = load_task(doc).build()
    run, term = problem.running_models[0].costs, problem.terminal_model.costs
    expected = {"frame_placement": pinddp.FramePlacementResidual, "frame_rotation": pinddp.FrameRotationResidual,
                "state": pinddp.StateResidual, "control": pinddp.ControlResidual,
                "gravity": pinddp.ControlGravityResidual, "control_2": pinddp.ControlResidual}
    assert {k: type(t.residual) for k, t in run.terms.items()} == expected
    assert {k: type(t.residual) for k, t in term.terms.items()} == {
        "frame_translation": pinddp.FrameTranslationResidual, "frame_velocity": pinddp.FrameVelocityResidual}
    np.testing.assert_array_equal(term["frame_velocity"].residual.velocity, np.zeros(6))
    np.testing.assert_array_equal(run["control"].residual.reference, np.ones(7))
    np.testing.assert_array_equal(run["state"].residual.reference, np.zeros(14))
    assert run["frame_rotation"].residual.frame_id == load_task(doc).robot.frame_id("panda_hand_tcp")


def test_unnamed_costs_of_one_kind_with_array_parameters(doc):
    """Two unnamed frame_translation costs, equal but for their (array) translations: they
    load (comparing the tables must not compare arrays), get distinct names, both are summed."""
    goals = ([0.5, 0.1, 0.4], [0.3, -0.2, 0.6])
    doc["cost"] = [{"kind": "frame_translation", "frame": "panda_hand_tcp", "translation": g,
                    "weight": 1.0, "terminal_weight": 10.0} for g in goals]
    task = load_task(doc)
    assert [c.name for c in task.costs] == ["frame_translation", "frame_translation_2"]
    problem = task.build_problem()
    for model in (problem.running_models[0], problem.terminal_model):
        terms = model.costs.terms
        assert list(terms) == ["frame_translation", "frame_translation_2"]
        for name, goal in zip(terms, goals):
            np.testing.assert_array_equal(terms[name].residual.translation, goal)
    # the terminal sum holds both: 10/2 |p - goal|^2 each at x0, from an independent forward kinematics
    robot = task.robot
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, problem.x0[: robot.model.nq])
    p = data.oMf[robot.frame_id("panda_hand_tcp")].translation
    expected = sum(10.0 / 2 * np.sum((p - np.array(g)) ** 2) for g in goals)
    td = problem.terminal_model.create_data(1)
    assert problem.terminal_model.calc(td, problem.x0[None])[0] == pytest.approx(expected, rel=1e-12)


def test_inverse_dynamics_rk4_and_solver_table():
    t = pendulum(integrator="rk4", dynamics="inverse")
    t["solver"] = {"name": "ddp", "max_iter": 7, "second_order": True, "th_stop": 1e-7}
    task = load_task(t)
    problem, solver = task.build()
    m = problem.running_models[0]
    assert isinstance(m.dynamics, pinddp.InverseDynamics) and type(m.integrator).__name__ == "RK4"
    assert isinstance(solver, pinddp.DDP) and solver.second_order_terms
    assert solver.options.max_iter == 7 and solver.options.th_stop == 1e-7
    # overrides: another solver and budget
    _, s2 = task.build(solver="fddp", max_iter=3)
    assert isinstance(s2, pinddp.FDDP) and s2.options.max_iter == 3


def test_urdf_path_relative_to_the_task_file(tmp_path):
    import example_robot_data

    src = pathlib_of(example_robot_data.getModelPath("double_pendulum_description/urdf/double_pendulum.urdf"))
    urdf = src / "double_pendulum_description" / "urdf" / "double_pendulum.urdf"
    assert urdf.is_file()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "pendulum.urdf").write_text(urdf.read_text())
    (tmp_path / "t.toml").write_text(
        '[robot]\nurdf = "sub/pendulum.urdf"\nq0 = [0.1, 0.2]\n[problem]\nT = 10\ndt = 0.01\n'
        '[[cost]]\nkind = "state"\nweight = 1.0\n')
    task = load_task(tmp_path / "t.toml")
    assert task.robot.model.nq == 2 and task.urdf == str(tmp_path / "sub" / "pendulum.urdf")
    np.testing.assert_array_equal(task.x0, [0.1, 0.2, 0, 0])


def pathlib_of(p):
    import pathlib

    p = pathlib.Path(p)
    return p if (p / "double_pendulum_description").is_dir() else p.parent


def test_solve_task_overrides_and_result():
    res = solve_task(pendulum(), solver="ddp", max_iter=1)
    assert res.solver == "ddp" and res.iterations == 1 and not res.converged and res.status == "max_iter"
    assert res.xs.shape == (31, 4) and res.us.shape == (30, 2) and res.max_violation == 0.0
    full = solve_task(pendulum())
    assert full.converged and full.status == "converged" and len(full.history) == full.iterations
    doc = full.to_json()
    assert {"converged", "iterations", "cost", "max_gap", "max_violation", "solve_time_s", "solver",
            "status", "history", "task", "robot"} <= set(doc)
    # the reported cost is the section-1 cost of the returned trajectory, recomputed here
    problem, _ = load_task(pendulum()).build()
    assert problem.calc(problem.create_data(), full.xs, full.us) == pytest.approx(full.cost, rel=1e-12)


# -- bad files: one test per class of mistake -------------------------------------------------
def test_unknown_keys_name_the_closest_valid_one(doc):
    d = copy.deepcopy(doc)
    d["solvr"] = {}
    assert "unknown key 'solvr'" in (m := error(d)) and "did you mean 'solver'" in m
    d = copy.deepcopy(doc)
    d["problem"]["dtt"] = 0.1
    m = error(d)
    assert "[problem]: unknown key 'dtt'" in m and "'dt'" in m and "integrator" in m
    d = copy.deepcopy(doc)
    d["cost"][1]["wieght"] = 0.1
    m = error(d)
    assert "[[cost]] #2 (state): unknown key 'wieght'" in m and "did you mean 'weight'" in m
    d = copy.deepcopy(doc)
    d["robot"]["lockedjoints"] = []
    assert "did you mean 'locked_joints'" in error(d)
    d = copy.deepcopy(doc)
    d["solver"]["maxiter"] = 3
    assert "did you mean 'max_iter'" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][2]["frame"] = "panda_hand"  # a valid key of other kinds, not of `control`
    assert "[[cost]] #3 (control): unknown key 'frame'" in error(d)


@pytest.mark.parametrize("section,key,value,expected", [
    ("problem", "T", "100", "[problem].T must be an integer, got a string '100'"),
    ("problem", "T", 10.5, "[problem].T must be an integer"),
    ("problem", "T", True, "[problem].T must be an integer, got a boolean"),
    ("problem", "dt", "0.01", "[problem].dt must be a number, got a string"),
    ("problem", "integrator", 1, "[problem].integrator must be a string"),
    ("robot", "model", 3, "[robot].model must be a string"),
    ("robot", "locked_joints", "panda_finger_joint1", "[robot].locked_joints must be a list of strings"),
    ("robot", "q0", [0, "a"], "[robot].q0 must be a list of numbers"),
    ("solver", "second_order", 1, "[solver].second_order must be true or false"),
    ("solver", "max_iter", 2.5, "[solver].max_iter must be an integer"),
])
def test_wrong_types(doc, section, key, value, expected):
    doc[section][key] = value
    assert expected in error(doc)


def test_wrong_types_in_costs(doc):
    d = copy.deepcopy(doc)
    d["cost"][0]["weight"] = "1"
    assert "[[cost]] #1 (frame_placement).weight must be a number, got a string" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][0]["frame"] = 7
    assert ".frame must be a string" in error(d)
    d = copy.deepcopy(doc)
    d["cost"] = {"kind": "state"}
    assert "array of tables ([[cost]])" in error(d)
    d = copy.deepcopy(doc)
    d["robot"] = "panda"
    assert "[robot] must be a table, got a string" in error(d)


def test_wrong_lengths(doc):
    d = copy.deepcopy(doc)
    d["cost"][0]["translation"] = [0.5, 0.2]
    assert "(frame_placement).translation must have 3 entries, got 2" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][0]["rotation"] = [[1, 0, 0], [0, 1, 0]]
    assert "3x3 rotation matrix" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][1]["reference"] = [0.0] * 9
    assert "(state).reference must have nx = nq + nv = 14 entries for robot 'panda', got 9" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][2]["reference"] = [0.0] * 9
    assert "(control).reference must have nu = 7 entries" in error(d)
    d = copy.deepcopy(doc)
    d["robot"]["q0"] = [0.0] * 9  # nq before locking the fingers
    assert "nq = 7" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][0]["kind"] = "frame_velocity"
    del d["cost"][0]["translation"], d["cost"][0]["rotation"]
    d["cost"][0]["velocity"] = [0.0] * 3
    assert "(frame_velocity).velocity must have 6 entries, got 3" in error(d)


def test_non_finite_numbers(doc):
    for section, key, value in (("problem", "dt", math.inf), ("problem", "dt", math.nan)):
        d = copy.deepcopy(doc)
        d[section][key] = value
        assert "[problem].dt must be a finite number" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][0]["translation"] = [0.5, math.nan, 0.5]
    assert "translation has non-finite entries [0.5, nan, 0.5]; every entry must be finite" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][1]["terminal_weight"] = math.inf
    assert "(state).terminal_weight must be a finite number" in error(d)
    d = copy.deepcopy(doc)
    d["robot"]["q0"] = [0.0] * 6 + [math.inf]
    assert "[robot].q0 has non-finite entries" in error(d)


def test_negative_weights(doc):
    doc["cost"][2]["weight"] = -0.1
    assert "[[cost]] #3 (control).weight must be >= 0, got -0.1" in error(doc)


def test_unknown_robot_lists_valid_names(doc):
    doc["robot"]["model"] = "pandaa"
    m = error(doc, RobotNotFound)
    assert "unknown robot 'pandaa'" in m and "did you mean 'panda'" in m and "talos_arm" in m


def test_unknown_frame_lists_valid_frames(doc):
    doc["cost"][0]["frame"] = "panda_hand_tpc"
    m = error(doc, FrameNotFound)
    assert "[[cost]] #1 (frame_placement).frame" in m and "no frame 'panda_hand_tpc'" in m
    assert "did you mean 'panda_hand_tcp'" in m and "panda_link0" in m


def test_unknown_locked_joint_lists_valid_joints(doc):
    doc["robot"]["locked_joints"] = ["panda_finger_joint3"]
    m = error(doc, JointNotFound)
    assert "no joint 'panda_finger_joint3'" in m and "panda_finger_joint1" in m and "[robot]" in m


def test_unknown_reference_configuration(doc):
    doc["robot"]["q0"] = "defualt"
    m = error(doc)
    assert "[robot].q0" in m and "'defualt'" in m and "did you mean 'default'" in m


@pytest.mark.parametrize("where,key,value,valid", [
    ("cost", "kind", "frame_pose", list(COST_KINDS)),
    ("solver", "name", "ilqr", ["ddp", "fddp"]),
    ("problem", "integrator", "rk3", ["euler", "rk4"]),
    ("problem", "dynamics", "inverted", ["forward", "inverse"]),
])
def test_unknown_choices_list_the_valid_ones(doc, where, key, value, valid):
    if where == "cost":
        doc["cost"][0][key] = value
    else:
        doc[where][key] = value
    m = error(doc)
    assert repr(value) in m and all(v in m for v in valid)


@pytest.mark.parametrize("T", [0, -3])
def test_horizon_below_one(doc, T):
    doc["problem"]["T"] = T
    assert f"[problem].T must be >= 1, got {T}" in error(doc)


@pytest.mark.parametrize("dt", [0, -0.01])
def test_time_step_not_positive(doc, dt):
    doc["problem"]["dt"] = dt
    assert "[problem].dt must be > 0" in error(doc)


def test_missing_and_conflicting_keys(doc):
    d = copy.deepcopy(doc)
    del d["problem"]["T"]
    assert "[problem]: missing key 'T'" in error(d)
    d = copy.deepcopy(doc)
    del d["robot"]
    assert "missing table [robot]" in error(d)
    d = copy.deepcopy(doc)
    d["robot"]["urdf"] = "x.urdf"
    assert "exactly one of 'model'" in error(d)
    d = copy.deepcopy(doc)
    del d["cost"][0]["frame"]
    assert "(frame_placement): missing key 'frame'" in error(d)
    d = copy.deepcopy(doc)
    del d["cost"][0]["kind"]
    assert "missing key 'kind'; valid kinds:" in error(d)
    d = copy.deepcopy(doc)
    d["cost"] = []
    assert "no [[cost]] table" in error(d)
    d = copy.deepcopy(doc)
    for c in d["cost"]:
        c["weight"] = c["terminal_weight"] = 0
    assert "nothing to minimize" in error(d)


def test_inconsistent_combinations(doc):
    d = copy.deepcopy(doc)
    d["cost"][2]["terminal_weight"] = 1.0
    assert "(control).terminal_weight: a control cost depends on the control" in error(d)
    d = copy.deepcopy(doc)
    d["solver"]["second_order"] = True
    assert "[solver].second_order: only the ddp solver" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][2]["kind"] = "control_gravity"
    d["problem"]["dynamics"] = "inverse"
    assert "control_gravity" in error(d) and "accelerations" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][0]["rotation"] = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]
    assert "is not a rotation matrix" in error(d)
    d = copy.deepcopy(doc)
    d["cost"][0]["rotation"] = "start"
    assert "unknown value 'start'" in error(d) and '"initial"' in error(d)
    d = copy.deepcopy(doc)
    d["cost"][1]["name"] = "frame_placement"
    assert "is used by another cost" in error(d)


def test_files_that_do_not_exist_or_do_not_parse(tmp_path):
    m = error(str(tmp_path / "missing.toml"))
    assert "task file not found" in m and "missing.toml" in m
    m = error("pandaa")
    assert "unknown task 'pandaa'" in m and "did you mean 'panda'" in m and "kinova" in m
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\nmodel = 'panda'\n")
    assert "bad.toml: not valid TOML" in error(bad)
    with pytest.raises(TaskError, match="a task is a file path"):
        load_task(3)


def test_errors_come_before_any_solve(doc):
    """A bad name in the last table is reported by load_task itself, before build/solve."""
    doc["cost"].append({"kind": "frame_translation", "frame": "nope", "translation": [0, 0, 0], "weight": 1.0})
    with pytest.raises(FrameNotFound, match=r"\[\[cost\]\] #4 \(frame_translation\)\.frame"):
        load_task(doc)
    assert isinstance(load_task(doc, validate=False), Task)  # the structure alone is fine


def test_every_error_is_an_input_error(doc):
    doc["problem"]["T"] = 0
    with pytest.raises(InputError):
        load_task(doc)
    with pytest.raises(pinddp.PinddpError):
        load_task(doc)


# -- constraints ---------------------------------------------------------------------------
def test_constraint_tables_reach_the_action_models(doc):
    doc["constraint"] = [{"kind": "joint_position_limits"},
                         {"kind": "terminal_frame_translation", "frame": "panda_hand_tcp",
                          "translation": [0.4, 0.1, 0.5]}]
    problem = load_task(doc).build_problem()
    assert [c.kind for c in problem.running_models[0].constraints] == ["joint_position_limits"]
    assert sorted(c.kind for c in problem.terminal_model.constraints) == ["joint_position_limits",
                                                                          "terminal_frame_translation"]
    d = copy.deepcopy(doc)
    d["constraint"][0]["kind"] = "joint_limits"
    m = error(d)
    assert "unknown constraint kind 'joint_limits'" in m and "joint_position_limits" in m
    d = copy.deepcopy(doc)
    d["constraint"][1]["frame"] = "nope"
    assert "no frame 'nope'" in error(d, FrameNotFound)


def test_al_options_table(doc):
    from pinddp.solvers.al import AugmentedLagrangian

    doc["constraint"] = [{"kind": "joint_position_limits"}]
    doc["solver"]["al"] = {"tol_violation": 1e-5, "max_rounds": 20, "mu_init": 100}
    problem, solver = load_task(doc).build()
    assert isinstance(solver, AugmentedLagrangian) and solver.inner_name == "fddp"
    assert (solver.al.tol_violation, solver.al.max_rounds, solver.al.mu_init) == (1e-5, 20, 100.0)
    assert solver.options.max_iter == doc["solver"]["max_iter"]
    for bad, expected in (({"tol_violaton": 1e-5}, "did you mean 'tol_violation'"),
                          ({"max_rounds": 0}, "[solver].al.max_rounds must be >= 1"),
                          ({"mu_init": "big"}, "[solver].al.mu_init must be a number"),
                          ({"mu_factor": 0.5}, "mu_factor > 1")):
        d = copy.deepcopy(doc)
        d["solver"]["al"] = bad
        assert expected in error(d)
    del doc["constraint"]
    assert "need [[constraint]] tables" in error(doc)
