"""Cost terms several segments share (pinddp.core.shared): a gait's state and control
regularizations, evaluated once over all their knots. The problem's stacks must equal
the sum of every segment's full cost sum (each term evaluated by its own segment, the
path every model takes on its own), at a perturbed iterate, after re-weighting and
switching a shared term off in one model, and the runs must split at wide holes."""
from __future__ import annotations

import numpy as np
import pytest
import example_robot_data as erd

from pinddp.core.shared import MAX_GAP
from pinddp.multibody.gaits import BipedGait, QuadrupedGait
from pinddp.multibody.state import StateMultibody

TALOS_FEET = ("right_sole_link", "left_sole_link")
ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")


@pytest.fixture(scope="module")
def jump():
    gait = BipedGait(StateMultibody(erd.load("talos_legs").model), TALOS_FEET)
    return gait.jumping(gait.x0, 0.1, (0.1, 0.0, 0.0), 0.03, 4, 3)


@pytest.fixture(scope="module")
def walk():
    gait = QuadrupedGait(StateMultibody(erd.load("anymal").model), ANYMAL_FEET)
    return gait.walking(gait.x0, 0.25, 0.15, 1e-2, 8, 2)


def _iterate(problem, seed=3):
    """A trajectory away from the reference posture (every residual non-zero)."""
    rng = np.random.default_rng(seed)
    xs, us = problem.initial_guess()
    dx = 0.05 * rng.standard_normal((problem.T + 1, problem.state.ndx))
    return problem.state.integrate(xs, dx), us + 0.5 * rng.standard_normal(us.shape)


def _segment_sums(problem, xs, us):
    """cost (T+1,), Lx, Lxx (T+1, ...), Lu, Lxu, Luu (T, ...) with every segment's model
    evaluating all its terms itself (no skip)."""
    T, ndx, nu = problem.T, problem.state.ndx, problem.nu
    cost, Lx, Lxx = np.zeros(T + 1), np.zeros((T + 1, ndx)), np.zeros((T + 1, ndx, ndx))
    Lu, Lxu, Luu = np.zeros((T, nu)), np.zeros((T, ndx, nu)), np.zeros((T, nu, nu))
    for m, a, b in problem.segments:
        d = m.create_data(b - a)
        m.calc_diff(d, xs[a:b], us[a:b])
        cost[a:b], Lx[a:b], Lxx[a:b] = d.cost, d.Lx, d.Lxx
        Lu[a:b], Lxu[a:b], Luu[a:b] = d.Lu, d.Lxu, d.Luu
    d = problem.terminal_model.create_data(1)
    problem.terminal_model.calc_diff(d, xs[-1:])
    cost[-1], Lx[-1], Lxx[-1] = d.cost[0], d.Lx[0], d.Lxx[0]
    return cost, Lx, Lxx, Lu, Lxu, Luu


def _close(mine, ref):
    np.testing.assert_allclose(mine, ref, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(ref).max())))


def _check_equal_to_segments(problem, xs, us):
    data = problem.create_data()
    total = problem.calc_diff(data, xs, us)
    ref = _segment_sums(problem, xs, us)
    for mine, r in zip((data.cost, data.Lx, data.Lxx, data.Lu, data.Lxu, data.Luu), ref):
        _close(mine, r)
    _close(total, ref[0].sum())
    values = problem.create_data()
    _close(problem.calc(values, xs, us), ref[0].sum())  # the values-only path
    _close(values.cost, ref[0])


def test_the_jump_shares_its_regularizations_across_the_segments(jump):
    kinds = sorted((t.residual.kind, len(t.members)) for t in jump.shared.terms)
    # stateReg in every non-impulse model (the terminal's too), ctrlReg in every running one
    # but the impulse knot; the impulse knot's own stateReg (other weights) stays with it
    assert kinds == [("control", 4), ("state", 5)]
    impulse = [a for m, a, b in jump.segments if not m.integrator.timed]
    assert len(impulse) == 1
    assert "stateReg" not in jump.shared.skipped(impulse[0])
    assert jump.shared.skipped(jump.T) == {"stateReg"}


def test_shared_evaluation_equals_every_segment_evaluating_its_own_terms(jump):
    _check_equal_to_segments(jump, *_iterate(jump))


def test_weights_and_switches_are_read_at_each_evaluation(jump):
    xs, us = _iterate(jump, seed=5)
    first = jump.segments[0][0]
    term = first.costs["stateReg"]
    weight = term.weight
    try:
        term.weight = 7.0 * weight
        jump.terminal_model.costs.set_active("stateReg", False)
        _check_equal_to_segments(jump, xs, us)
    finally:
        term.weight = weight
        jump.terminal_model.costs.set_active("stateReg", True)


def test_runs_split_where_other_models_leave_a_wide_hole(walk):
    """The walk's impulse knots carry their own stateReg (other weights), one step's
    knots apart: sharing it would evaluate it on the knots between with weight 0."""
    for term in walk.shared.terms:
        starts = sorted(a for _, _, a, _ in term.members)
        ends = sorted(b for _, _, _, b in term.members)
        assert all(a - b <= MAX_GAP for a, b in zip(starts[1:], ends[:-1]))
    impulses = [a for m, a, b in walk.segments if not m.integrator.timed]
    assert len(impulses) > 1
    assert all("stateReg" not in walk.shared.skipped(a) for a in impulses)
    _check_equal_to_segments(walk, *_iterate(walk))
