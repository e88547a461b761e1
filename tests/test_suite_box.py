"""The control-bounded problems of the example suite (pinddp.suite.box): the bounds pinddp
imposes are Crocoddyl's u_lb / u_ub, the problems are Crocoddyl's, and the AL meets the
suite's bar for kind "box" (bounds held to 1e-6, cost no worse than the box solver's
1e-4 relative) on short variants of the gaits and on the full quadrotor_ubound."""
import dataclasses

import numpy as np
import pinocchio as pin  # noqa: F401 - before crocoddyl
import pytest

from pinddp.multibody.robots import load_robot
from pinddp.solvers import SOLVERS
from pinddp.suite import box
from pinddp.suite.free import zero_guess
from pinddp.suite.case import Outcome



@pytest.fixture
def oracle():
    """Crocoddyl (the bench extra): the tests that compare with it skip without it."""
    return pytest.importorskip("crocoddyl")

SHORT_WALK = box.BoundedGait("anymal", "walking", (0.25, 0.25, 1e-2, 12, 2), 0.5)
SHORT_TALOS = box.BoundedGait("talos_legs", "walking", (0.6, 0.1, 0.03, 10, 3), 0.5)
SHORT_JUMP = box.BoundedGait("anymal", "jumping", (0.1, (0.2, 0.0, 0.0), 1e-2, 8, 8), 0.4, 0.5)


def _bound_rows(problem):
    """(lower, upper) (T, nu) of pinddp's torque bounds per running knot (inf where none:
    the impulse knots)."""
    lo, hi = np.full((problem.T, problem.nu), -np.inf), np.full((problem.T, problem.nu), np.inf)
    for t, m in enumerate(problem.running_models):
        for c in m.constraints:
            lo[t, c.rows[c.sign > 0]] = c.lower[c.rows[c.sign > 0]]
            hi[t, c.rows[c.sign < 0]] = c.upper[c.rows[c.sign < 0]]
    return lo, hi


@pytest.mark.parametrize("gait", [SHORT_WALK, SHORT_TALOS, SHORT_JUMP], ids=["anymal", "talos", "jump"])
def test_bounds_are_crocoddyls(gait, oracle):
    """Every timed running knot bounds u by Crocoddyl's u_lb / u_ub of that knot (its
    fwddyn models' -/+ the scaled effortLimit); impulse knots are left alone."""
    problem, cproblem = box.gait_problem(gait), box.crocoddyl_gait_problem(gait)
    assert problem.T == cproblem.T
    lo, hi = _bound_rows(problem)
    for t, cm in enumerate(cproblem.runningModels):
        if cm.nu == 0:  # Crocoddyl's impulse knot
            assert not problem.running_models[t].constraints
            continue
        np.testing.assert_allclose(lo[t], cm.u_lb, rtol=1e-15)
        np.testing.assert_allclose(hi[t], cm.u_ub, rtol=1e-15)
    full = load_robot(gait.robot).model.effortLimit[6:]
    np.testing.assert_allclose(hi[0], gait.effort_scale * full, rtol=1e-15)


def test_constrained_copy_keeps_segments_and_the_shared_robot():
    plain = box.with_running_constraints(box.gait_problem(SHORT_WALK), lambda m: [])
    bounded = box.gait_problem(SHORT_WALK)
    assert len(bounded.segments) == len(plain.segments)  # knots sharing a model still share one
    before = load_robot("anymal").model.effortLimit.copy()
    box.limited_model(box.BoundedGait("anymal", "walking", (), 0.1, 0.1))
    np.testing.assert_array_equal(load_robot("anymal").model.effortLimit, before)


def test_same_problem_as_crocoddyl(oracle):
    """pinddp's cost at a trajectory equals Crocoddyl's (the bounds are not in the cost)."""
    problem, cproblem = box.gait_problem(SHORT_TALOS), box.crocoddyl_gait_problem(SHORT_TALOS)
    xs, us = problem.initial_guess()
    rng = np.random.default_rng(3)
    us = us + rng.normal(0.0, 1.0, us.shape)
    cus = [u if cm.nu else np.zeros(0) for u, cm in zip(us, cproblem.runningModels)]
    c = cproblem.calc(list(xs), cus)
    assert problem.calc(problem.create_data(), xs, us) == pytest.approx(c, rel=1e-12)


def test_box_violation(oracle):
    cproblem = box.crocoddyl_gait_problem(SHORT_WALK)
    us = [np.array(m.u_ub, copy=True) if m.nu else np.zeros(0) for m in cproblem.runningModels]
    assert box.box_violation(cproblem, us) == 0.0
    us[0][3] += 0.25
    assert box.box_violation(cproblem, us) == pytest.approx(0.25, rel=1e-12)


def _judge(p: Outcome, c: Outcome):
    """The suite's bar for kind "box" (pinddp.suite.runner.verdict)."""
    assert p.converged
    assert p.max_violation <= 1e-6
    assert c.max_violation <= 1e-9
    assert p.cost <= c.cost * (1 + 1e-4)


@pytest.mark.parametrize("gait,how", [
    (SHORT_WALK, box.BoxSolve("SolverBoxDDP", 100, reg_init=0.1)),
    (SHORT_TALOS, box.BoxSolve("SolverBoxFDDP", 100, 1e-7, 0.1)),
    (SHORT_JUMP, box.BoxSolve("SolverBoxFDDP", 50, 1e-7)),
], ids=["walk-boxddp", "talos-boxfddp", "jump-boxfddp"])
def test_short_gaits_meet_the_box_bar(gait, how, oracle):
    phase = box.gait_phase("short/" + gait.kind, gait, how)
    assert phase.kind == "box"
    _judge(phase.pinddp(None), phase.crocoddyl(None))


def test_chained_phase_starts_from_the_given_state(oracle):
    """A later phase of bipedal_walk_ubound does not halve its first step and starts
    from the state it is given, on both sides."""
    first = box.gait_phase("s/0", SHORT_TALOS, box.BoxSolve("SolverBoxFDDP", 100, 1e-7, 0.1))
    p0 = first.pinddp(None)
    later = dataclasses.replace(SHORT_TALOS, first_step=False)
    problem, cproblem = box.gait_problem(later, p0.x_final), box.crocoddyl_gait_problem(later, p0.x_final)
    np.testing.assert_array_equal(problem.x0, p0.x_final)
    xs, us = problem.initial_guess()
    cus = [u if cm.nu else np.zeros(0) for u, cm in zip(us, cproblem.runningModels)]
    assert problem.calc(problem.create_data(), xs, us) == pytest.approx(cproblem.calc(list(xs), cus), rel=1e-12)


def test_phases_listed_in_the_examples_order():
    names = [p.name for p in box.PHASES]
    assert names == ["boxfddp_vs_boxddp/boxfddp", "boxfddp_vs_boxddp/boxddp", "quadrupedal_walk_ubound/walking",
                     *(f"bipedal_walk_ubound/{i}-walking" for i in range(4)), "quadrotor_ubound/goal"]
    assert all(p.kind == "box" for p in box.PHASES)
    assert [p.chained for p in box.PHASES[3:7]] == [False, True, True, True]


def test_quadrotor_ubound_holds_the_thrust_bounds():
    """pinddp's side of the full problem (33 knots): the thrusts in [0.1, 5] N."""
    problem = box.bounded_quadrotor()
    res = SOLVERS["al"](problem, **box.QUADROTOR.pinddp_options()).solve(*zero_guess(problem))
    lo, hi = box.THRUSTS
    assert res.converged
    assert res.us.min() >= lo - 1e-6 and res.us.max() <= hi + 1e-6
    assert res.us.min() < lo + 1e-3 or res.us.max() > hi - 1e-3  # a bound is active: they matter


def test_quadrotor_ubound_against_boxddp(oracle):
    """Crocoddyl's BoxDDP stops at a local optimum about ten times pinddp's cost."""
    phase = box.PHASES[-1]
    _judge(phase.pinddp(None), phase.crocoddyl(None))
