"""The inverse-dynamics gait phases of the suite (pinddp.suite.gaits_invdyn) on short
variants (few knots): pinddp's problem equals Crocoddyl's fwddyn=False one (same T, the
same cost at the examples' guess), and the AL converges, the equalities held to 1e-8, to
SolverIntro's cost (1e-6 relative), chained as the examples chain them. The full
problems run in `pinddp suite`."""
import dataclasses

import numpy as np
import pinocchio  # noqa: F401  (before crocoddyl)
import pytest

from pinddp.suite.gaits import pinddp_problem
from pinddp.suite.gaits_invdyn import BIPED_INVDYN, PHASES, QUADRUPED_INVDYN, crocoddyl_problem, invdyn_phases

# few knots per step, the examples' other parameters
QUAD_SHORT = dataclasses.replace(QUADRUPED_INVDYN, phases=(
    ("trotting", (0.15, 0.1, 1e-2, 5, 1)), ("jumping", (0.1, (0.0, 0.1, 0.0), 1e-2, 3, 3))))
BIPED_SHORT = dataclasses.replace(BIPED_INVDYN, phases=(
    ("walking", (0.6, 0.1, 0.03, 5, 2)), ("jumping", (0.1, (0.0, 0.3, 0.0), 0.03, 4, 3))))


def test_phase_names():
    assert [p.name for p in PHASES] == [
        "quadrupedal_gaits_invdyn/0-walking", "quadrupedal_gaits_invdyn/1-trotting",
        "quadrupedal_gaits_invdyn/2-pacing", "quadrupedal_gaits_invdyn/3-bounding",
        "quadrupedal_gaits_invdyn/4-jumping", "bipedal_gaits_invdyn/0-walking",
        "bipedal_gaits_invdyn/1-jumping", "bipedal_gaits_invdyn/2-walking"]
    assert [p.chained for p in PHASES] == [False, True, True, True, True, False, True, True]


@pytest.mark.parametrize("example", [QUADRUPED_INVDYN, BIPED_INVDYN], ids=["anymal", "talos_legs"])
def test_same_problem_as_crocoddyl(example):
    pytest.importorskip("crocoddyl")
    for i in range(len(example.phases)):
        ours, theirs = pinddp_problem(example, i), crocoddyl_problem(example, i)
        assert ours.T == theirs.T
        x0 = np.array(theirs.x0)
        xs, us = ours.initial_guess()
        cus = theirs.quasiStatic([x0] * theirs.T)
        cost = ours.calc(ours.create_data(), xs, us)
        ccost = theirs.calc([x0] * (theirs.T + 1), cus)
        assert abs(cost - ccost) <= 1e-10 * abs(ccost), (example.phases[i][0], cost, ccost)


@pytest.mark.parametrize("example", [QUAD_SHORT, BIPED_SHORT], ids=["anymal", "talos_legs"])
def test_short_phases_reach_intro_cost(example):
    pytest.importorskip("crocoddyl")
    xp = xc = None
    for phase in invdyn_phases(example):
        theirs = phase.crocoddyl(xc)
        ours = phase.pinddp(xp)
        assert theirs.converged, phase.name
        assert ours.converged and ours.max_violation <= 1e-8, (phase.name, ours)
        assert abs(ours.cost - theirs.cost) <= 1e-6 * abs(theirs.cost), (phase.name, ours.cost, theirs.cost)
        xp, xc = ours.x_final, theirs.x_final
