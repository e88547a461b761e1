"""Per-knot references (N, 3) of FrameTranslationResidual, FramePlacementResidual and
CoMPositionResidual: one gait swing phase is one model (one segment), row i its knot i;
a knot evaluated alone takes its row (ShootingProblem.knot_data); wrong uses are InputErrors."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import ANYMAL_FEET
from pinddp.core.action import ActionModel
from pinddp.core.costs import CostSum
from pinddp.errors import InputError
from pinddp.multibody.contact_residuals import CoMPositionResidual
from pinddp.multibody.dynamics import Actuation, ForwardDynamics
from pinddp.multibody.gaits import QuadrupedGait
from pinddp.multibody.residuals import FramePlacementResidual, FrameTranslationResidual


@pytest.fixture(scope="module")
def trot(anymal):
    state, _ = anymal
    gen = QuadrupedGait(state, ANYMAL_FEET)
    return state, gen.trotting(gen.x0, 0.15, 0.1, 1e-2, 6, 2)


def test_swing_phase_is_one_segment_and_each_knot_takes_its_row(trot):
    state, problem = trot
    # support, swing (6), impulse, support, swing (6), impulse
    assert [b - a for _, a, b in problem.segments] == [2, 6, 1, 2, 6, 1]
    rng = np.random.default_rng(3)
    xs, us = problem.initial_guess()
    xs = xs + 0.01 * rng.standard_normal(xs.shape) * np.r_[np.zeros(7), np.ones(state.nx - 7)]
    pdata = problem.create_data()
    problem.calc(pdata, xs, us)
    for m, a, b in problem.segments:
        costs = m.costs.terms
        if "comTrack" not in costs:
            continue
        ref = costs["comTrack"].residual.reference
        assert ref.shape == (b - a, 3)
        feet = [n for n in costs if n.endswith("_footTrack")]
        assert len(feet) == 2
        for t in range(a, b):
            ad = problem.knot_data(t)
            m.calc(ad, xs[t:t + 1], us[t:t + 1])
            # by hand: r = c(q_t) - row t - a; r = p_foot(q_t) - row t - a
            pd = state.model.createData()
            q = xs[t, :state.nq]
            pin.framesForwardKinematics(state.model, pd, q)
            c = pin.centerOfMass(state.model, pd, q)
            np.testing.assert_allclose(ad.costs.residuals["comTrack"].r[0], c - ref[t - a], atol=1e-12)
            for name in feet:
                res = costs[name].residual
                p = pd.oMf[res.frame_id].translation
                np.testing.assert_allclose(ad.costs.residuals[name].r[0], p - res.translation[t - a], atol=1e-12)
            # the knot alone costs what the batched segment gave it
            assert ad.cost[0] == pytest.approx(pdata.cost[t], rel=1e-12)


def test_per_knot_placement_equals_its_rows(talos):
    state, q0 = talos
    fid = state.model.getFrameId("left_sole_link")
    rng = np.random.default_rng(0)
    rows = rng.standard_normal((3, 4))[:, :3]
    R = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    dyn = ForwardDynamics(state, Actuation.floating_base(state))
    X = np.tile(np.r_[q0, np.zeros(state.nv)], (3, 1))
    X[:, state.nq:] = 0.1 * rng.standard_normal((3, state.nv))

    def r_of(translation, n, rows_=None):
        costs = CostSum(state, dyn.nu)
        costs.add("goal", FramePlacementResidual(state, dyn.nu, fid, translation, R))
        m = ActionModel(dyn, costs, 0.01)
        d = m.create_data(n, rows=rows_)
        sl = slice(None) if rows_ is None else rows_
        m.calc_diff(d, X[sl], np.zeros((n, dyn.nu)))
        return d.costs.residuals["goal"].r.copy(), d.costs.residuals["goal"].Rq.copy()

    r, Rq = r_of(rows, 3)
    for i in range(3):
        ri, Rqi = r_of(rows[i], 3)  # the (3,) reference of row i on all three knots
        np.testing.assert_allclose(r[i], ri[i], atol=1e-12)
        np.testing.assert_allclose(Rq[i], Rqi[i], atol=1e-12)
        r1, _ = r_of(rows, 1, [i])
        np.testing.assert_allclose(r1[0], r[i], atol=1e-12)


def test_bad_per_knot_references_are_input_errors(anymal):
    state, q0 = anymal
    nu = state.nv - 6
    fid = state.model.getFrameId("LF_FOOT")
    with pytest.raises(InputError, match=r"shape \(3,\) or \(N, 3\).*got \(4, 2\)"):
        FrameTranslationResidual(state, nu, fid, np.zeros((4, 2)))
    with pytest.raises(InputError, match="finite"):
        CoMPositionResidual(state, nu, np.full((4, 3), np.nan))
    dyn = ForwardDynamics(state, Actuation.floating_base(state))
    costs = CostSum(state, dyn.nu)
    costs.add("foot", FrameTranslationResidual(state, nu, fid, np.zeros((4, 3))))
    costs.add("com", CoMPositionResidual(state, nu, np.zeros((4, 3))))
    m = ActionModel(dyn, costs, 0.01)
    X, U = np.tile(np.r_[q0, np.zeros(state.nv)], (5, 1)), np.zeros((5, nu))
    with pytest.raises(InputError, match="4 rows but is evaluated on 5 knots"):
        m.calc(m.create_data(5), X, U)  # the model repeated 5 times: a segment of another length
    with pytest.raises(InputError, match="knot rows up to 4"):
        m.calc(m.create_data(1, rows=[4]), X[:1], U[:1])
    with pytest.raises(InputError, match="rows must be 2 non-negative"):
        m.create_data(2, rows=[0])
    m.calc(m.create_data(2, rows=[1, 3]), X[:2], U[:2])  # fine
