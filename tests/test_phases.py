"""Hand-written contact sequences ([gait] kind = "phases" with [[phase]] tables,
pinddp.multibody.gaits.Phase), chained gait solves (pinddp.tasks.gaits.next_gait), and
gait problems (knots of different dynamics, impulse knots with dummy controls) under the
default quasi-static guess, DDP and the Augmented Lagrangian. Oracles: the built-in
generators (pinddp.multibody.gaits, themselves checked against Crocoddyl in
tests/test_gaits.py) and Crocoddyl 3.2.1 (its gait generator, its knot primitives
createSwingFootModel / createImpulseModel, SolverFDDP / SolverDDP, problem.quasiStatic)."""
from __future__ import annotations

import copy

import numpy as np
import pinocchio as pin  # before crocoddyl
import pytest

from pinddp.core.action import ActionModel
from pinddp.core.problem import ShootingProblem
from pinddp.errors import InputError, TaskError
from pinddp.multibody.contact_residuals import ResidualBounds
from pinddp.multibody.gaits import BipedGait, Phase, QuadrupedGait, phases_horizon
from pinddp.multibody.residuals import ControlResidual
from pinddp.solvers import DDP, FDDP, AugmentedLagrangian, SolverOptions
from pinddp.tasks.gaits import next_gait
from pinddp.tasks.loader import load_task, solve_task

from _core_helpers import ANYMAL_FEET, legged


LF, RF, LH, RH = ANYMAL_FEET
TALOS_SOLES = ("right_sole_link", "left_sole_link")  # the biped gaits' order: right, left
ALL = list(ANYMAL_FEET)
TROT = {"kind": "trotting", "feet": ALL, "dt": 1e-2, "step_length": 0.15, "step_height": 0.1,
        "step_knots": 10, "support_knots": 2}


def trot_phases(first=0.075, length=0.15, knots=10):
    """The trotting generator's sequence written by hand: support, RF + LH step, support,
    LF + RH step, one support knot (the terminal)."""
    def move(d):
        return [d, 0.0, 0.0]
    return [{"knots": 2, "contacts": ALL},
            {"knots": knots, "contacts": [LF, RH], "swing": {RF: move(first), LH: move(first)}},
            {"knots": 2, "contacts": ALL},
            {"knots": knots, "contacts": [RF, LH], "swing": {LF: move(length), RH: move(length)}},
            {"knots": 1, "contacts": ALL}]


def phase_doc(phases, **gait):
    table = {"kind": "phases", "feet": ALL, "dt": 1e-2, "step_height": 0.1, **gait}
    return {"name": "p", "robot": {"model": "anymal", "q0": "standing"}, "gait": table, "phase": phases}


def trot_doc(**gait):
    return {"name": "t", "robot": {"model": "anymal", "q0": "standing"}, "gait": {**TROT, **gait}}


@pytest.fixture(scope="module")
def croc():
    """Crocoddyl, the oracle (the tests that use it skip without it)."""
    pytest.importorskip("crocoddyl.utils.quadruped")  # loads crocoddyl.utils.quadruped
    return pytest.importorskip("crocoddyl")


@pytest.fixture(scope="module")
def quadruped():
    return QuadrupedGait(legged("anymal", "standing")[0], ANYMAL_FEET)


@pytest.fixture(scope="module")
def biped():
    return BipedGait(legged("talos_legs", "half_sitting")[0], TALOS_SOLES)


def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


def test_hand_written_trot_is_the_trotting_kind():
    mine, ref = load_task(phase_doc(trot_phases())), load_task(trot_doc())
    p, q = mine.build_problem(), ref.build_problem()
    assert mine.T == p.T == q.T == 26
    assert [m.integrator.timed for m in p.running_models] == [m.integrator.timed for m in q.running_models]
    xs, us = q.initial_guess()
    np.testing.assert_array_equal(p.initial_guess()[1], us)
    assert rel(p.calc(p.create_data(), xs, us), q.calc(q.create_data(), xs, us)) <= 1e-12
    a, b = solve_task(mine), solve_task(ref)
    assert a.converged and b.converged and a.iterations == b.iterations
    assert rel(a.cost, b.cost) <= 1e-12
    assert np.abs(a.xs - b.xs).max() <= 1e-9 * np.abs(b.xs).max()


def test_hand_written_biped_walk_is_biped_walking(biped):
    """The biped's last step: its touch-down is the terminal knot (feet in the air at the
    end of the last phase)."""
    gen = biped
    right, left = TALOS_SOLES
    both = [right, left]
    phases = [Phase(2, both), Phase(8, (left,), {right: [0.2, 0.0, 0.0]}, 0.1),
              Phase(2, both), Phase(8, (right,), {left: [0.4, 0.0, 0.0]}, 0.1)]
    p = gen.phases(gen.x0, phases, 0.03)
    q = gen.walking(gen.x0, 0.4, 0.1, 0.03, 8, 2)
    assert p.T == q.T == phases_horizon(phases, both)
    assert p.terminal_model.integrator.timed is False
    xs, us = q.initial_guess()
    np.testing.assert_array_equal(p.initial_guess()[1], us)
    assert rel(p.calc(p.create_data(), xs, us), q.calc(q.create_data(), xs, us)) <= 1e-12


def crocoddyl_side_step(croc, model, x0, lateral, height, dt, knots, support):
    """The bundled side step built from Crocoddyl's own knot primitives: support, RF + LH
    step by `lateral` along y, support, LF + RH step, the terminal support knot."""
    gen = croc.utils.quadruped.SimpleQuadrupedalGaitProblem(model, *ANYMAL_FEET)
    ids = {f: model.getFrameId(f) for f in ANYMAL_FEET}
    data = model.createData()
    pin.framesForwardKinematics(model, data, x0[:model.nq])
    pos = {f: data.oMf[i].translation.copy() for f, i in ids.items()}
    com = sum(pos.values()) / 4
    com[2] = pin.centerOfMass(model, data, x0[:model.nq])[2]
    stand = gen.createSwingFootModel(dt, list(ids.values()))
    models = [stand] * support
    for pair in ((RF, LH), (LF, RH)):
        stance = [ids[f] for f in ANYMAL_FEET if f not in pair]
        for k in range(knots):
            s = (k + 1) / knots
            lift = height * (1 - abs(k - knots / 2) / (knots / 2))  # the apex profile, k = 0..N-1
            task = [[ids[f], pin.SE3(np.eye(3), pos[f] + np.array([0.0, lateral * s, lift]))] for f in pair]
            models.append(gen.createSwingFootModel(dt, stance, com + np.array([0.0, lateral * s / 2, 0.0]), task))
        models.append(gen.createImpulseModel([ids[f] for f in pair], task))
        com[1] += lateral / 2
        for f in pair:
            pos[f][1] += lateral
        models += [stand] * support
    return croc.ShootingProblem(x0, models[:-support], stand)


def test_bundled_side_step_matches_crocoddyl_primitives(croc):
    """A gait the generators do not make (lateral steps): the same problem as Crocoddyl's
    knot primitives give, the same FDDP optimum."""
    task = load_task("anymal_side_step")
    problem = task.build_problem()
    phases = task.gait.params["phases"]
    cproblem = crocoddyl_side_step(croc, task.robot.model, task.x0, phases[1].swing[RF][1], phases[1].height,
                                   task.gait.dt, phases[1].knots, phases[0].knots)
    assert problem.T == cproblem.T == task.T
    xs, us = problem.initial_guess()
    cus = cproblem.quasiStatic(list(xs[:-1]))
    assert rel(problem.calc(problem.create_data(), xs, us), cproblem.calc(list(xs), cus)) <= 1e-9
    result = solve_task(task)
    solver = croc.SolverFDDP(cproblem)
    solver.th_stop = 1e-9
    assert solver.solve(list(xs), cus, 100, False) and result.converged
    assert rel(result.cost, solver.cost) <= 1e-9, (result.cost, solver.cost)
    assert np.abs(result.xs - np.array(solver.xs)).max() <= 1e-5 * np.abs(result.xs).max()
    # (iterations not compared: on this problem they moved with round-off-level changes of
    # the derivatives, 12 then 9 = Crocoddyl's 8 + 1; the backward pass symmetrizes V only
    # after a failed pass, and with V symmetrized on every pass, as Crocoddyl does, the
    # iterates follow Crocoddyl's)
    y = [pin.centerOfMass(task.robot.model, task.robot.model.createData(), x[:task.robot.model.nq])[1]
         for x in (result.xs[0], result.xs[-1])]
    assert y[1] - y[0] > 0.05  # it stepped sideways


def test_support_com_shift_and_a_step_in_place_converge(quadruped):
    """A support phase moving the CoM (tracked), then one foot lifted and put down where it
    was (no swing entry): its touch-down ends the problem."""
    gen = quadruped
    phases = [Phase(4, ANYMAL_FEET, com=[0.0, 0.03, 0.0]), Phase(8, (LF, LH, RH), height=0.05)]
    problem = gen.phases(gen.x0, phases, 1e-2)
    assert problem.T == 12 == phases_horizon(phases, ANYMAL_FEET)
    assert "comTrack" in problem.running_models[0].costs.terms
    assert problem.terminal_model.integrator.timed is False  # RF's touch-down
    result = FDDP(problem, th_stop=1e-9).solve(*problem.initial_guess(), max_iter=100)
    assert result.converged


def test_chained_trots_match_crocoddyl(croc):
    """Two trotting solves, the second from the first's last state with first_step off
    (next_gait), as Crocoddyl's examples chain them: one generator object, x0 = xs[-1]."""
    task = load_task(trot_doc())
    model = task.robot.model
    gen = croc.utils.quadruped.SimpleQuadrupedalGaitProblem(model, *ANYMAL_FEET)
    args = (TROT["step_length"], TROT["step_height"], TROT["dt"], TROT["step_knots"], TROT["support_knots"])
    x0, problem = task.x0, task.build_problem()
    for cycle in range(2):
        cproblem = gen.createTrottingProblem(x0, *args)
        xs, us = problem.initial_guess()
        cus = cproblem.quasiStatic(list(xs[:-1]))
        result = FDDP(problem, th_stop=1e-9).solve(xs, us, max_iter=100)
        solver = croc.SolverFDDP(cproblem)
        solver.th_stop = 1e-9
        assert solver.solve(list(xs), cus, 100, False) and result.converged, cycle
        assert rel(result.cost, solver.cost) <= 1e-6, (cycle, result.cost, solver.cost)
        x0 = result.xs[-1]
        problem = next_gait(task.gait, task.robot, x0)
    assert task.gait.first_step  # the task's own spec is unchanged
    np.testing.assert_array_equal(problem.x0, x0)


def test_default_guess_of_a_gait_task_is_crocoddyls_quasi_static(croc, quadruped):
    """xs = [x0] * (T+1); us[t] = Crocoddyl's problem.quasiStatic of knot t's contacts;
    a zero row at each impulse knot (no controls)."""
    model = quadruped.state.model
    task = load_task(trot_doc())
    result = solve_task(task, max_iter=0)
    np.testing.assert_array_equal(result.xs, np.tile(task.x0, (task.T + 1, 1)))
    cproblem = croc.utils.quadruped.SimpleQuadrupedalGaitProblem(model, *ANYMAL_FEET).createTrottingProblem(
        task.x0, 0.15, 0.1, 1e-2, 10, 2)
    cus = cproblem.quasiStatic([task.x0] * task.T)
    impulses = [t for t, m in enumerate(cproblem.runningModels) if m.nu == 0]
    assert impulses == [12, 25]
    for t in range(task.T):
        if t in impulses:
            assert not result.us[t].any()
        else:
            np.testing.assert_allclose(result.us[t], cus[t], rtol=0, atol=1e-9 * np.abs(cus[t]).max())


def test_ddp_on_a_gait_matches_crocoddyls_ddp(croc):
    task = load_task(trot_doc())
    problem = task.build_problem()
    xs, us = problem.initial_guess()
    result = DDP(problem, SolverOptions(th_stop=1e-9)).solve(xs, us, max_iter=100)
    cproblem = croc.utils.quadruped.SimpleQuadrupedalGaitProblem(task.robot.model, *ANYMAL_FEET).createTrottingProblem(
        task.x0, 0.15, 0.1, 1e-2, 10, 2)
    solver = croc.SolverDDP(cproblem)
    solver.th_stop = 1e-9
    assert solver.solve(list(xs), cproblem.quasiStatic(list(xs[:-1])), 100, False) and result.converged
    assert rel(result.cost, solver.cost) <= 1e-9, (result.cost, solver.cost)
    assert result.iterations == solver.iter + 1


def test_al_on_a_gait_holds_a_torque_cap():
    """The Augmented Lagrangian on a gait problem (its inner FDDP over contact and impulse
    knots): |u| <= 90 % of the unconstrained optimum's peak torque at every contact knot
    (an active bound; the impulse knots' dummy controls are left free)."""
    problem = load_task(trot_doc()).build_problem()
    free = FDDP(problem, th_stop=1e-9).solve(max_iter=100)
    cap = 0.9 * np.abs(free.us).max()
    bound = ResidualBounds(ControlResidual(problem.state, problem.nu), [-cap] * problem.nu, [cap] * problem.nu,
                           name="torque_cap")
    copies = {}  # knots sharing a model keep sharing its constrained copy
    for m in problem.running_models:
        if id(m) not in copies:
            copies[id(m)] = ActionModel(m.dynamics, m.costs, m.dt, constraints=[bound]) if m.integrator.timed else m
    capped = ShootingProblem(problem.x0, [copies[id(m)] for m in problem.running_models], problem.terminal_model)
    result = AugmentedLagrangian(capped, SolverOptions(max_iter=300)).solve()
    assert result.converged and result.max_violation <= 1e-6
    assert abs(np.abs(result.us).max() - cap) <= 1e-6 * cap and result.cost > free.cost


# -- bad input ---------------------------------------------------------------------------------
def _bad(doc_change):
    doc = phase_doc(trot_phases())
    doc_change(doc)
    return doc


@pytest.mark.parametrize("change, match", [
    (lambda d: d["phase"][1].update(contacts=[LF, "RH_FOT"]), r"\[\[phase\]\] #2\.contacts: 'RH_FOT' is not one of"),
    (lambda d: d["phase"][1]["swing"].update({LF: [0.1, 0.0, 0.0]}), r"#2\.swing\.LF_FOOT: the foot is in contacts"),
    (lambda d: d["phase"][1]["swing"].update({RF: [0.1, 0.0]}), r"#2\.swing\.RF_FOOT must have"),
    (lambda d: d["phase"][1].update(swing=[0.1]), r"#2\.swing must be a table"),
    (lambda d: d["phase"][0].update(knots=0), r"#1\.knots must be >= 1"),
    (lambda d: d["phase"][0].pop("contacts"), r"#1: missing key 'contacts'"),
    (lambda d: d["phase"][0].update(hight=0.1), r"unknown key 'hight' \(did you mean 'height'\?\)"),
    (lambda d: d.pop("phase"), r"kind = 'phases' needs \[\[phase\]\] tables"),
    (lambda d: d.update(phase=[]), r"non-empty array of tables"),
    (lambda d: d["gait"].update(kind="trotting"), r"\[\[phase\]\] tables need \[gait\] kind = 'phases'"),
    (lambda d: d["gait"].update(feet=ALL[:3]), r"4 foot frames .* or 2 .* got 3"),
    (lambda d: d["gait"].update(first_step=False), r"unknown key 'first_step'"),
    (lambda d: (d.pop("phase"), d["gait"].update(kind="phase")), r"did you mean 'phases'"),
])
def test_phase_errors(change, match):
    with pytest.raises(TaskError, match=match):
        load_task(_bad(change), validate=False)


def test_phase_tables_need_a_gait():
    doc = copy.deepcopy(phase_doc(trot_phases()))
    del doc["gait"]
    doc["problem"] = {"T": 10, "dt": 0.01}
    with pytest.raises(TaskError, match=r"\[\[phase\]\] tables need a \[gait\] table"):
        load_task(doc, validate=False)


def test_phase_api_errors(quadruped):
    gen = quadruped
    with pytest.raises(InputError, match="phase #1 names 'XX'"):
        gen.phases(gen.x0, [Phase(2, ("XX",))], 1e-2)
    with pytest.raises(InputError, match="phase #2: swing foot 'LF_FOOT' is in contact"):
        gen.phases(gen.x0, [Phase(2, ANYMAL_FEET), Phase(2, ANYMAL_FEET, {LF: [0, 0, 0]})], 1e-2)
    with pytest.raises(InputError, match="phase #1 knots must be an integer >= 1"):
        gen.phases(gen.x0, [Phase(0, ANYMAL_FEET)], 1e-2)
    with pytest.raises(InputError, match="at least one Phase"):
        gen.phases(gen.x0, [], 1e-2)
