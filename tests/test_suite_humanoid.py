"""The humanoid problems of the example suite (pinddp.suite.humanoid) against Crocoddyl 3.2.1,
short variants (fewer knots; the full problems run in `pinddp suite`): Talos reaching on
both soles (FDDP), the same with the torque bounds (BoxFDDP vs pinddp's AL), the tai chi
(a contact switch, foot tracking, torque bounds)."""
import numpy as np
import pinocchio as pin  # noqa: F401  (before crocoddyl)
import pytest

from pinddp.suite import humanoid
from pinddp.suite.case import KINDS



@pytest.fixture(scope="module")
def crocoddyl():
    return pytest.importorskip("crocoddyl")


def test_phases_are_the_examples_in_order():
    names = [p.name for p in humanoid.PHASES]
    assert names == ["humanoid_manipulation/reach", "humanoid_manipulation_ubound/reach", "humanoid_taichi/taichi"]
    assert [p.kind for p in humanoid.PHASES] == ["same", "box", "box"]
    assert all(p.kind in KINDS and not p.chained for p in humanoid.PHASES)


def test_taichi_is_one_problem_of_three_segments():
    """Both soles, then the right sole with the left foot tracked to each target, torque
    bounds on every running knot, the terminal knot on the right sole."""
    problem = humanoid.pinddp_problem("taichi", T=3)
    assert problem.T == 9
    segments = [(m, a, b) for m, a, b in problem.segments]
    assert [(a, b) for _, a, b in segments] == [(0, 3), (3, 6), (6, 9)]
    feet = [[c.name for c in m.dynamics.contacts] for m, _, _ in segments]
    assert feet == [["left_sole_link_contact", "right_sole_link_contact"]] + [["right_sole_link_contact"]] * 2
    assert [c.name for c in problem.terminal_model.dynamics.contacts] == ["right_sole_link_contact"]
    assert ["footPose" in m.costs for m, _, _ in segments] == [False, True, True]
    assert all(m.constraints and m.constraints[0].kind == "torque_limits" for m, _, _ in segments)
    assert not problem.terminal_model.constraints


@pytest.mark.parametrize("problem, T", [("manipulation", 4), ("taichi", 2)])
def test_same_cost_as_crocoddyl_at_the_guess_and_a_perturbed_trajectory(crocoddyl, problem, T):
    """The models agree: the same quasi-static guess, and Crocoddyl's total cost and next
    states at it and at a perturbed trajectory (every cost term, barrier rows active)."""
    ours, theirs = humanoid.pinddp_problem(problem, T=T), humanoid.crocoddyl_problem(problem, T=T)
    xs, us = ours.initial_guess()
    assert np.allclose(us, np.array(theirs.quasiStatic(list(xs[:-1]))), rtol=1e-9, atol=1e-9 * np.abs(us).max())
    rng = np.random.default_rng(3)
    dx = 0.3 * rng.standard_normal((len(xs), ours.state.ndx))
    xs_p = np.array([ours.state.integrate(x, d) for x, d in zip(xs, dx)])
    us_p = us + 5.0 * rng.standard_normal(us.shape)
    for X, U in ((xs, us), (xs_p, us_p)):
        data = ours.create_data()
        c_ours = ours.calc(data, X, U)
        c_theirs = theirs.calc(list(X), list(U))
        assert c_ours == pytest.approx(c_theirs, rel=1e-10)
        xnext = np.array([d.xnext for d in theirs.runningDatas])  # the contact dynamics' Euler steps
        assert np.abs(data.xnext - xnext).max() <= 1e-10 * max(1.0, np.abs(xnext).max())
    limit_cost = theirs.runningDatas[0].differential.costs.costs.todict()["limitCost"].cost
    assert limit_cost > 0  # the perturbation leaves the barrier's box: its rows are compared too


def test_reach_fddp_matches_crocoddyl(crocoddyl):
    ours, theirs = humanoid.pinddp_solve("manipulation", T=10), humanoid.crocoddyl_solve("manipulation", T=10)
    assert ours.converged and theirs.converged
    assert ours.cost == pytest.approx(theirs.cost, rel=1e-6)
    assert ours.iterations == theirs.iterations
    assert ours.max_violation == theirs.max_violation == 0.0


@pytest.mark.parametrize("problem, T", [("ubound", 8), ("taichi", 3)])
def test_torque_bounded_problems_hold_the_bounds_at_no_higher_cost(crocoddyl, problem, T):
    """The box criterion: pinddp's AL converges with |u| <= effortLimit (the actuated
    joints') to 1e-6 N m at a cost no worse than BoxFDDP's (1e-4 relative)."""
    result, _, _ = humanoid.pinddp_result(problem, T=T)
    theirs = humanoid.crocoddyl_solve(problem, T=T)
    assert result.converged and theirs.converged
    excess = np.abs(result.us) - humanoid.Talos.load().state.model.effortLimit[6:]
    assert excess.max() <= 1e-6
    assert excess.max() >= -1e-3  # a bound is active: the problem differs from the unbounded one
    assert result.max_violation <= 1e-6 and theirs.max_violation <= 1e-9
    assert result.cost <= theirs.cost * (1 + 1e-4)
