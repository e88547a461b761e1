"""The bundled gait tasks (robots/ROBOT_GAIT.toml, one per legged robot of example-robot-data
with a standing reference configuration) against Crocoddyl 3.2.1's own generators
(crocoddyl.utils.quadruped.SimpleQuadrupedalGaitProblem, crocoddyl.utils.biped.
SimpleBipedGaitProblem) on the same robot model, feet and parameters:

- every bundled gait task: Crocoddyl's problem has the same knots and the same cost at the
  default initial guess (full length);
- the robots up to 25 dof: FDDP from that guess reaches Crocoddyl's optimum (1e-6
  relative) in Crocoddyl's iterations + 1 (pinddp counts the iteration that meets the stopping
  test), with fewer step knots than the files (SUITE; PINDDP_FULL_CATALOGUE=1: all of them;
  the files' own length: hyq_trotting here, the files' convergence in tests/test_catalogue.py);
  the humanoids (35-50 dof) only at the guess;
- gaits, robots and step parameters beyond Crocoddyl's examples, the same way;
- the saved trajectory (`pinddp solve --save`, in process) evaluated by Crocoddyl's model of the same
  problem gives pinddp's reported cost and gap;
- bad input: one line and exit status 2 from `pinddp solve` (pinddp.cli.main).
"""
from __future__ import annotations

import copy
import json
import os
import tomllib

import numpy as np
import pinocchio as pin  # before crocoddyl
import pytest

from pinddp.batch import toml_dumps
from pinddp.cli import EXIT_BAD_INPUT, main
from pinddp.tasks.catalogue import bundled_tasks
from pinddp.tasks.loader import load_task, solve_task
from pinddp.tasks.results import load_result

crocoddyl = pytest.importorskip("crocoddyl")
from crocoddyl.utils.biped import SimpleBipedGaitProblem  # noqa: E402
from crocoddyl.utils.quadruped import SimpleQuadrupedalGaitProblem  # noqa: E402

GENERATED = ("walking", "trotting", "pacing", "bounding", "jumping", "biped_walking", "biped_jumping")


def generated_gaits() -> dict:
    """The bundled tasks that are one of Crocoddyl's generated gaits, without hard constraints."""
    docs = {name: tomllib.loads(path.read_text()) for name, path in bundled_tasks().items()}
    return {name: doc for name, doc in docs.items()
            if doc.get("gait", {}).get("kind") in GENERATED and not doc.get("constraint")}


GAITS = generated_gaits()
# the legged robots of example-robot-data 5.0.0 with a standing posture (robots/README.md
# lists the others and why they are left out)
LEGGED = {"a1", "anymal", "anymal_c", "anymal_kinova", "b1", "b1_z1", "go1", "go2", "hyq", "solo12",
          "alexander", "talos", "talos_box", "talos_full", "talos_full_box", "talos_legs",
          "simple_humanoid", "simple_humanoid_classical", "icub_reduced", "centauro"}
# 35-50 dof: their FDDP comparison is left to the structure check (solve time)
HEAVY = {"talos", "talos_box", "talos_full", "talos_full_box", "simple_humanoid", "simple_humanoid_classical",
         "icub_reduced", "centauro"}
TH_STOP = 1e-9


def robot_of(doc) -> str:
    return doc["robot"]["model"]


def shortened(doc, step_knots=4, support_knots=1):
    """The task with fewer knots per step (the same robot, feet, gait and step sizes)."""
    doc = copy.deepcopy(doc)
    g = doc["gait"]
    g["step_knots"], g["support_knots"] = min(g["step_knots"], step_knots), min(g["support_knots"], support_knots)
    return doc


def crocoddyl_problem(doc, model):
    """Crocoddyl's generator on a copy of `model` (it writes model.defaultState) for the
    [gait] table of `doc`; a gait posture other than the generator's fixed name (standing /
    half_sitting) is given to it under that name."""
    g = doc["gait"]
    biped = g["kind"].startswith("biped_")
    model = pin.Model(model)
    default = "half_sitting" if biped else "standing"
    model.referenceConfigurations[default] = model.referenceConfigurations[g.get("reference", default)]
    gen = (SimpleBipedGaitProblem if biped else SimpleQuadrupedalGaitProblem)(model, *g["feet"])
    if not g.get("first_step", True):
        gen.firstStep = False
    kind = g["kind"].removeprefix("biped_")
    if kind == "jumping":  # the generator writes into the jump-length list: a copy
        args = (g["jump_height"], list(g["jump_length"]), g["dt"], g["ground_knots"], g["flying_knots"])
    else:
        args = (g["step_length"], g["step_height"], g["dt"], g["step_knots"], g["support_knots"])
    return getattr(gen, f"create{kind.capitalize()}Problem")(model.defaultState, *args)


def crocoddyl_guess(cproblem):
    xs = [cproblem.x0] * (cproblem.T + 1)
    return xs, cproblem.quasiStatic(xs[:-1])


def crocoddyl_evaluation(cproblem, xs, us):
    """Crocoddyl's total cost of (xs (T+1, nx), us (T, nu): zero rows at impulse knots) and the
    largest gap |f(x_t, u_t) (-) x_t+1| (and |x0 (-) xs[0]|) of its integrated models."""
    xs = [np.asarray(x, dtype=float) for x in xs]
    us = [np.asarray(u, dtype=float) if m.nu else np.zeros(0) for m, u in zip(cproblem.runningModels, us)]
    cost = cproblem.calc(xs, us)
    state = cproblem.runningModels[0].state
    gaps = [np.abs(state.diff(cproblem.x0, xs[0])).max()]
    gaps += [np.abs(state.diff(d.xnext, xs[t + 1])).max() for t, d in enumerate(cproblem.runningDatas)]
    return cost, max(gaps)


def assert_same_optimum(doc):
    """pinddp's FDDP on the task `doc` and Crocoddyl's FDDP on its generator's problem, from
    the same guess: the same optimum; pinddp's result, evaluated by Crocoddyl, its cost and gap."""
    task = load_task(doc)
    result = solve_task(task)
    cproblem = crocoddyl_problem(doc, task.robot.model)
    assert task.T == cproblem.T
    solver = crocoddyl.SolverFDDP(cproblem)
    solver.th_stop = TH_STOP
    converged = solver.solve(*crocoddyl_guess(cproblem), 100, False)
    assert converged and result.converged, (result.status, solver.iter)
    assert abs(result.cost - solver.cost) <= 1e-6 * abs(solver.cost), (result.cost, solver.cost)
    assert abs(result.iterations - (solver.iter + 1)) <= 1, (result.iterations, solver.iter)
    cost, gap = crocoddyl_evaluation(cproblem, result.xs, result.us)
    assert abs(cost - result.cost) <= 1e-8 * abs(cost), (cost, result.cost)
    assert abs(gap - result.max_gap) <= 1e-8, (gap, result.max_gap)
    return result, solver


# -- the catalogue ---------------------------------------------------------------------------
def test_a_gait_task_for_every_legged_robot():
    assert {robot_of(doc) for doc in GAITS.values()} == LEGGED
    for name, doc in GAITS.items():
        gait = doc["gait"]["kind"].removeprefix("biped_")
        assert name == f"{robot_of(doc)}_{gait}"
        assert load_task(doc).robot.name == robot_of(doc)


@pytest.mark.parametrize("name", sorted(GAITS))
def test_bundled_gait_is_crocoddyls_problem(name):
    """Full length: the same knots (impulses at the same places) and the same cost at the
    default guess (Crocoddyl's quasi-static controls), knot by knot."""
    doc = GAITS[name]
    task = load_task(doc)
    problem = task.build_problem()
    cproblem = crocoddyl_problem(doc, task.robot.model)
    assert problem.T == cproblem.T
    np.testing.assert_array_equal(problem.x0, cproblem.x0)
    impulses = [t for t, m in enumerate(cproblem.runningModels) if m.nu == 0]
    assert impulses == [t for t, m in enumerate(problem.running_models) if m.integrator.timed is False]
    xs, us = problem.initial_guess()
    cxs, cus = crocoddyl_guess(cproblem)
    for t in range(problem.T):
        ref = np.zeros(problem.nu) if t in impulses else cus[t]
        np.testing.assert_allclose(us[t], ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    data = problem.create_data()
    total = problem.calc(data, xs, us)
    ctotal = cproblem.calc(cxs, cus)
    assert abs(total - ctotal) <= 1e-9 * abs(ctotal), (total, ctotal)
    ccost = [d.cost for d in cproblem.runningDatas] + [cproblem.terminalData.cost]
    np.testing.assert_allclose(data.cost, ccost, rtol=1e-9, atol=1e-12)


LIGHT = sorted(n for n, doc in GAITS.items() if robot_of(doc) not in HEAVY)
# the suite's subset (a walk, an arm on a renamed posture, a small robot, a biped; the other
# robots are in CASES below); PINDDP_FULL_CATALOGUE=1: every robot up to 25 dof
SUITE = ("go2_walking", "b1_z1_trotting", "solo12_trotting", "talos_legs_walking")
OPTIMUM = LIGHT if os.environ.get("PINDDP_FULL_CATALOGUE") == "1" else [n for n in LIGHT if n in SUITE]


@pytest.mark.parametrize("name", OPTIMUM)
def test_bundled_gait_reaches_crocoddyls_optimum(name):
    assert_same_optimum(shortened(GAITS[name]))


def test_a_bundled_gait_at_full_length_reaches_crocoddyls_optimum():
    assert_same_optimum(GAITS["hyq_trotting"])


# -- beyond Crocoddyl's examples: other robots, gaits and step parameters ---------------------------
def gait_doc(robot, kind, feet, reference=None, **gait):
    doc = {"name": f"{robot}_{kind}", "robot": {"model": robot, "q0": reference or "standing"},
           "gait": {"kind": kind, "feet": list(feet), **gait}, "solver": {"name": "fddp", "max_iter": 100}}
    if reference:
        doc["gait"]["reference"] = reference
    return doc


UNITREE = ("FL_foot", "FR_foot", "RL_foot", "RR_foot")
SOLO = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
CASES = {
    "solo12-pacing": gait_doc("solo12", "pacing", SOLO, dt=0.01, step_length=0.05, step_height=0.03,
                              step_knots=6, support_knots=2),
    "go1-bounding": gait_doc("go1", "bounding", UNITREE, dt=0.01, step_length=0.05, step_height=0.04,
                             step_knots=6, support_knots=2),
    "a1-walking": gait_doc("a1", "walking", UNITREE, dt=0.01, step_length=0.06, step_height=0.04,
                           step_knots=4, support_knots=1),
    "anymal_c-trotting-later-step": gait_doc("anymal_c", "trotting", ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"),
                                             dt=0.01, step_length=0.1, step_height=0.08, step_knots=6,
                                             support_knots=3, first_step=False),
    "hyq-jumping": gait_doc("hyq", "jumping", ("lf_foot", "rf_foot", "lh_foot", "rh_foot"), dt=0.01,
                            jump_height=0.1, jump_length=[0.1, 0.0, 0.0], ground_knots=5, flying_knots=6),
    "talos_legs-walking-short-steps": gait_doc("talos_legs", "biped_walking", ("right_sole_link", "left_sole_link"),
                                               "half_sitting", dt=0.03, step_length=0.2, step_height=0.05,
                                               step_knots=6, support_knots=3),
    "alexander-walking": gait_doc("alexander", "biped_walking", ("RIGHT_FOOT", "LEFT_FOOT"), "default", dt=0.02,
                                  step_length=0.15, step_height=0.04, step_knots=6, support_knots=2),
    # 45 dof (wheeled legs, two arms): shorter and smaller steps than robots/centauro_trotting.toml
    # (4 knots per step at its 0.25 / 0.15 m: Crocoddyl needs 95 iterations)
    "centauro-trotting-short": gait_doc("centauro", "trotting", ("contact_1", "contact_2", "contact_3", "contact_4"),
                                        "homing_nominal", dt=0.01, step_length=0.1, step_height=0.05,
                                        step_knots=4, support_knots=1),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_other_gaits_reach_crocoddyls_optimum(case):
    assert_same_optimum(CASES[case])


# -- the command line (in process): the saved trajectory, bad input ---------------------------------
def test_saved_trajectory_evaluated_by_crocoddyl(tmp_path, capsys):
    """`pinddp solve --save` (talos_legs: 6D soles, the terminal touch-down knot): Crocoddyl's
    model of the same problem, at the saved xs, us, gives the reported cost (1e-8 relative)
    and gap (1e-8)."""
    doc = shortened(GAITS["talos_legs_walking"])
    task_file, saved, summary = tmp_path / "talos.toml", tmp_path / "out.npz", tmp_path / "out.json"
    task_file.write_text(toml_dumps(doc))
    assert main(["solve", str(task_file), "--quiet", "--json", str(summary), "--save", str(saved)]) == 0
    reported = json.loads(summary.read_text())
    assert reported["converged"]
    result = load_result(saved).result
    cproblem = crocoddyl_problem(doc, load_task(doc).robot.model)
    assert result.xs.shape[0] == cproblem.T + 1 and result.us.shape[0] == cproblem.T
    cost, gap = crocoddyl_evaluation(cproblem, result.xs, result.us)
    assert abs(cost - reported["cost"]) <= 1e-8 * abs(cost), (cost, reported["cost"])
    assert abs(gap - reported["max_gap"]) <= 1e-8, (gap, reported["max_gap"])


def task_text(robot, q0, kind, feet, extra=""):
    return (f'name = "bad"\n[robot]\nmodel = "{robot}"\nq0 = {q0}\n[gait]\nkind = "{kind}"\n'
            f"feet = {json.dumps(list(feet))}\ndt = 0.01\nstep_length = 0.1\nstep_height = 0.05\n"
            f"step_knots = 4\nsupport_knots = 2\n{extra}")


ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
BAD = {
    "unknown foot": (task_text("anymal", '"standing"', "trotting", ANYMAL_FEET[:3] + ("RH_FOT",)),
                     ["[gait].feet", "no frame 'RH_FOT'", "did you mean 'RH_FOOT'",
                      "frames that look like feet: LF_FOOT, LH_FOOT, RF_FOOT, RH_FOOT"]),
    "unknown foot, feet without 'foot' in their names": (
        task_text("centauro", '"homing_nominal"', "trotting", ("c1", "c2", "c3", "c4"), 'reference = "homing_nominal"'),
        ["no frame 'c1' in 'centauro'", "contact_1", "contact_4", "wheel_1"]),
    "fixed-base robot": (task_text("panda", '"default"', "trotting", ANYMAL_FEET),
                         ["[gait]", "'panda' is fixed-base", "free-flyer root joint"]),
    "fixed-base robot, a posture it lacks": (task_text("panda", '"standing"', "trotting", ANYMAL_FEET),
                                             ["[gait]", "'panda' is fixed-base", "free-flyer root joint"]),
    "no standing posture": (task_text("anymal_kinova", '"standing_with_arm_up"', "trotting", ANYMAL_FEET),
                            ["'anymal_kinova' has no reference configuration 'standing'",
                             "its SRDF has: standing_with_arm_up", "set [gait] reference"]),
    "unknown gait posture": (task_text("anymal", '"standing"', "trotting", ANYMAL_FEET, 'reference = "crouching"'),
                             ["[gait].reference", "no reference configuration 'crouching'", "its SRDF has: standing"]),
    "no reference configuration at all": (
        task_text("g1", '"default"', "biped_walking", ("right_ankle_roll_link", "left_ankle_roll_link")),
        ["'g1' has no reference configuration 'half_sitting'", "its SRDF has: none"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_gait_input_gets_one_line(tmp_path, capsys, case):
    text, expected = BAD[case]
    (tmp_path / "bad.toml").write_text(text)
    assert main(["solve", str(tmp_path / "bad.toml"), "--quiet"]) == EXIT_BAD_INPUT
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pinddp: error: "), lines
    for part in expected:
        assert part in lines[0], (part, lines[0])
