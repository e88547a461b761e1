"""The free-dynamics problems of the example suite (pinddp.suite.free): each of the six
phases solved by pinddp and by Crocoddyl's own build of the example, judged by the suite's
rule (pinddp.suite.runner.verdict): Crocoddyl's cost to 1e-6 where it converges, no
higher where it does not; the inverse-dynamics equalities held to 1e-8."""
import numpy as np
import pinocchio as pin
import pytest

from pinddp.solvers import SOLVERS
from pinddp.suite import free
from pinddp.suite.runner import verdict

crocoddyl = pytest.importorskip("crocoddyl")

NAMES = ["arm_manipulation_fwddyn/reach", "arm_manipulation_invdyn/reach", "double_pendulum_fwddyn/swingup",
         "double_pendulum_invdyn/swingup", "quadrotor_fwddyn/goal", "quadrotor_invdyn/goal"]


def test_phases_are_the_examples():
    assert [p.name for p in free.PHASES] == NAMES
    assert all(p.kind == "same" and not p.chained for p in free.PHASES)


# the full problems but kinova invdyn: T = 50 (0.4 s; at T = 100 Intro needs 168 iterations
# of its 100 and pinddp's FDDP 111, `pinddp suite` runs it); every variant here converges
# on both sides but the pendulum invdyn (Crocoddyl's Intro has not after 1000)
VARIANTS = {"arm_manipulation_invdyn/reach": 50}


@pytest.mark.parametrize("name", NAMES)
def test_phase_meets_the_suite_rule(name):
    """verdict "ok": the costs agree to 1e-6 where Crocoddyl converges (the same optimum:
    the final states agree too), pinddp converges no higher where it does not."""
    phase = free.phase(name, VARIANTS.get(name))
    p, c = phase.pinddp(None), phase.crocoddyl(None)
    assert verdict(phase.kind, p, c) == "ok", (p.summary(), c.summary())
    assert p.max_violation <= 1e-8
    if name != "double_pendulum_invdyn/swingup":
        assert c.converged  # the comparison is cost against cost, and the same optimum
        np.testing.assert_allclose(p.x_final, c.x_final, atol=1e-4 * max(1.0, np.abs(c.x_final).max()))


def test_pendulum_invdyn_optimum_is_a_forward_dynamics_swingup():
    """pinddp's invdyn swing-up costs far less than Crocoddyl's (0.0037 against 0.089 and
    fwddyn's 0.0206): it is a genuine trajectory of the forward problem. The motor torques
    tau_1 = RNEA(q, v, a)_1 through Pinocchio's ABA take each knot's state to the next (one
    symplectic-Euler step, per knot: an open-loop rollout would amplify the 1e-10 equality
    residual along the unstable swing-up), and the forward problem's cost there is the same."""
    problem = free.pendulum_problem(True)
    opts = dict(free.SOLVES["pendulum_invdyn"])
    result = SOLVERS[opts.pop("solver")](problem, **opts).solve(*free.zero_guess(problem))
    assert result.converged and result.max_violation <= 1e-8
    model, data = problem.state.model, problem.state.model.createData()
    xs = result.xs
    torques = np.array([pin.rnea(model, data, x[:2], x[2:], a)[0] for x, a in zip(xs[:-1], result.us)])
    for x, w, x_next in zip(xs[:-1], torques, xs[1:]):
        v = x[2:] + 1e-2 * pin.aba(model, data, x[:2], x[2:], np.array([w, 0.0]))
        np.testing.assert_allclose(np.concatenate([x[:2] + 1e-2 * v, v]), x_next, rtol=0, atol=1e-8)
    forward = free.pendulum_problem(False)
    cost = forward.calc(forward.create_data(), xs, torques[:, None])
    assert cost == pytest.approx(result.cost, rel=1e-8)
    assert cost < 0.2 * 0.0205875  # Crocoddyl fwddyn FDDP's optimum (tests/test_user_residual.py)
    np.testing.assert_allclose(xs[-1], 0.0, atol=1e-3)  # at the goal (r = 0), at rest
