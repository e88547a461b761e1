"""Cost terms several segments share (pinddp.core.shared): a gait's state and control
regularizations, evaluated once over all their knots. The problem's stacks must equal
the sum of every segment's full cost sum (each term evaluated by its own segment, the
path every model takes on its own), at a perturbed iterate, after re-weighting and
switching a shared term off in one model, and the runs must split at wide holes."""
from __future__ import annotations

import numpy as np
import pytest
import example_robot_data as erd

from pinddp.core.problem import ShootingProblem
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


def _iterate(problem, seed=3, u_noise=0.5):
    """A trajectory away from the reference posture (every residual non-zero; with large
    control noise u_noise [N m], forces outside the cones)."""
    rng = np.random.default_rng(seed)
    xs, us = problem.initial_guess()
    dx = 0.05 * rng.standard_normal((problem.T + 1, problem.state.ndx))
    return problem.state.integrate(xs, dx), us + u_noise * rng.standard_normal(us.shape)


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


def _check_equal_to_segments(problem, xs, us, data=None, values=None):
    """data, values: the ProblemDatas to evaluate with and without derivatives (fresh ones
    by default; given, an earlier evaluation's, e.g. before weights changed)."""
    data = data or problem.create_data()
    total = problem.calc_diff(data, xs, us)
    ref = _segment_sums(problem, xs, us)
    for mine, r in zip((data.cost, data.Lx, data.Lxx, data.Lu, data.Lxu, data.Luu), ref):
        _close(mine, r)
    _close(total, ref[0].sum())
    values = values or problem.create_data()
    _close(problem.calc(values, xs, us), ref[0].sum())  # the values-only path
    _close(values.cost, ref[0])


def test_the_jump_shares_its_regularizations_across_the_segments(jump):
    kinds = sorted((t.residual.kind, len(t.members)) for t in jump.shared.terms)
    # stateReg in every model (the terminal's too), ctrlReg in every running one but the
    # impulse knot; the impulse knot's stateReg has weights of its own, applied on its row
    assert kinds == [("control", 4), ("state", 6)]
    impulse = [(m, a) for m, a, b in jump.segments if not m.integrator.timed]
    assert len(impulse) == 1
    model, t = impulse[0]
    assert "stateReg" in jump.shared.skipped(t)
    assert jump.shared.skipped(jump.T) == {"stateReg"}
    state = next(term for term in jump.shared.terms if term.residual.kind == "state")
    W = state.activation.weights
    np.testing.assert_array_equal(W[t - state.lo], model.costs["stateReg"].activation.weights)
    first = jump.segments[0][0].costs["stateReg"].activation.weights
    assert not np.array_equal(first, W[t - state.lo])
    np.testing.assert_array_equal(W[0], first)


def test_shared_evaluation_equals_every_segment_evaluating_its_own_terms(jump):
    _check_equal_to_segments(jump, *_iterate(jump))


def test_weights_and_switches_are_read_at_each_evaluation(jump):
    """Changed between two evaluations with the same datas (which keep the weights they
    filled until a weight or flag changes)."""
    xs, us = _iterate(jump, seed=5)
    first = jump.segments[0][0]
    term = first.costs["stateReg"]
    weight = term.weight
    datas = jump.create_data(), jump.create_data()
    _check_equal_to_segments(jump, xs, us, *datas)
    try:
        term.weight = 7.0 * weight
        _check_equal_to_segments(jump, xs, us, *datas)
        jump.terminal_model.costs.set_active("stateReg", False)
        _check_equal_to_segments(jump, xs, us, *datas)
    finally:
        term.weight = weight
        jump.terminal_model.costs.set_active("stateReg", True)


def test_impulse_knots_share_the_walk_regularization(walk):
    """The walk's impulse knots regularize the state with weights of their own: the shared
    term weights their rows with them."""
    impulses = [a for m, a, b in walk.segments if not m.integrator.timed]
    assert len(impulses) > 1
    assert all("stateReg" in walk.shared.skipped(a) for a in impulses)
    _check_equal_to_segments(walk, *_iterate(walk))


def test_runs_split_where_other_models_leave_a_wide_hole():
    """Knots of a model that carries another regularization object, more than MAX_GAP of
    them between two knots that share one: sharing would evaluate it on them with weight 0."""
    state = StateMultibody(erd.load("anymal").model)
    gaits = [QuadrupedGait(state, ANYMAL_FEET) for _ in range(2)]
    mine, other = (g.walking(g.x0, 0.25, 0.15, 1e-2, 4, 2) for g in gaits)
    a, b = mine.running_models[0], other.running_models[0]
    problem = ShootingProblem(mine.x0, [a] * 2 + [b] * (MAX_GAP + 1) + [a] * 2, mine.terminal_model)
    for term in problem.shared.terms:
        starts = sorted(a for _, _, a, _ in term.members)
        ends = sorted(b for _, _, _, b in term.members)
        assert all(a - b <= MAX_GAP for a, b in zip(starts[1:], ends[:-1]))
    last = problem.T - 2
    assert "stateReg" not in problem.shared.skipped(0)  # alone on its side of the hole
    assert "stateReg" in problem.shared.skipped(last) and "stateReg" in problem.shared.skipped(problem.T)
    _check_equal_to_segments(problem, *_iterate(problem))


def _cone_flat(problem, xs, us):
    """Per running knot of the shared cones: whether every cone's barrier is flat there."""
    group = problem.shared.forces[0]
    data = problem.create_data()
    problem.calc_diff(data, xs, us)
    flat = np.ones(problem.T, dtype=bool)
    for (res, act, _), (rd, ad, _) in zip(group.terms, data.shared[1][0].terms):
        flat[group.knots] &= ~ad.Ar.any(axis=1)
    return flat[group.knots]


def test_support_phases_share_their_cones(jump):
    """The jump's take-off and landed phases have one dynamics object: each sole's cone is
    one residual, evaluated once over both phases' knots (far apart: the flight lies
    between) on their forces gathered; the stacks equal each segment evaluating its own."""
    assert len(jump.shared.forces) == 1
    group = jump.shared.forces[0]
    support = [(a, b) for m, a, b in jump.segments if m.integrator.timed and m.dynamics.nc]
    assert [(a, b) for _, a, b in group.members] == support and len(support) == 2
    assert support[1][0] - support[0][1] > MAX_GAP
    assert sorted(names[0] for _, _, names in group.terms) == ["left_sole_link_wrenchCone", "right_sole_link_wrenchCone"]
    for a, _ in support:
        assert {"left_sole_link_wrenchCone", "right_sole_link_wrenchCone"} <= jump.shared.skipped(a)
    xs, us = _iterate(jump, seed=7, u_noise=40.0)
    flat = _cone_flat(jump, xs, us)
    assert not flat.all()  # the cones' terms are not zero: the comparison can fail
    _check_equal_to_segments(jump, xs, us)


def test_shared_cones_on_a_few_knots_outside_and_reweighted(jump):
    """Most knots inside the cones (the force-space terms multiply only the others, mapped
    to their rows of the problem), and a cone re-weighted in one phase, off in the other."""
    xs, us = jump.initial_guess()
    group = jump.shared.forces[0]
    rng = np.random.default_rng(11)
    us[group.knots[-1]] += 40.0 * rng.standard_normal(jump.nu)  # the landed phase's last knot out of the cones
    flat = _cone_flat(jump, xs, us)
    assert 0 < np.count_nonzero(~flat) < len(flat) // 2
    _check_equal_to_segments(jump, xs, us)
    (first, *_), (last, *_) = group.members
    cone = group.terms[0][2][0]
    weight = first.costs[cone].weight
    xs, us = _iterate(jump, seed=9, u_noise=40.0)
    datas = jump.create_data(), jump.create_data()
    _check_equal_to_segments(jump, xs, us, *datas)
    try:
        first.costs[cone].weight = 3.0 * weight
        last.costs.set_active(cone, False)
        _check_equal_to_segments(jump, xs, us, *datas)  # the same datas: the new weights read
    finally:
        first.costs[cone].weight = weight
        last.costs.set_active(cone, True)


def test_the_walk_support_phases_share_their_friction_cones(walk):
    """The quadruped walk's two four-feet support phases: one model, four friction cones
    shared; the steps' supports (other dynamics) keep their own."""
    assert len(walk.shared.forces) == 1
    group = walk.shared.forces[0]
    assert len(group.members) == 2 and len(group.terms) == 4
    assert all(m is group.members[0][0] for m, _, _ in group.members)
    xs, us = _iterate(walk, seed=4, u_noise=20.0)
    assert not _cone_flat(walk, xs, us).all()
    _check_equal_to_segments(walk, xs, us)
