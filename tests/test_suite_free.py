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


def crocoddyl_problem_only(croc, x0, state, actuation, costs, dt, T, inverse, terminal_dt=None, unactuated=()):
    """A `solve=` hook of the Crocoddyl builders: their problem, unsolved."""
    return free.crocoddyl_problem(croc, x0, state, actuation, costs, dt, T, inverse, terminal_dt)


def pinddp_solve(name, T=None):
    """(problem, result) of pinddp's side of the phase (its solver, options, guess)."""
    inverse, build, _, solve = free.SPECS[name]
    problem = build(inverse, **({} if T is None else {"T": T}))
    opts = dict(solve)
    solver = opts.pop("solver", "fddp")
    return problem, SOLVERS[solver](problem, **{"max_iter": free.MAX_ITER, **opts}).solve(*free.zero_guess(problem))


def crocoddyl_at(name, xs, us, T=None):
    """(cost, max |h|) of Crocoddyl's own problem of the phase at (xs, us): its objective and
    its equality residual (the un-actuated torque rows) over the running knots."""
    inverse, _, crocoddyl_builder, _ = free.SPECS[name]
    problem = crocoddyl_builder(inverse, solve=crocoddyl_problem_only, **({} if T is None else {"T": T}))
    cost = problem.calc(list(xs), list(us))
    h = [np.abs(np.array(d.h)).max() for d in problem.runningDatas if np.array(d.h).size]
    return cost, max(h, default=0.0)


@pytest.mark.parametrize("name, T", [("arm_manipulation_invdyn/reach", 50), ("quadrotor_invdyn/goal", None)])
def test_crocoddyl_problem_at_pinddp_optimum(name, T):
    """The same objective and equality: Crocoddyl's problem evaluated at pinddp's solution
    gives pinddp's cost (1e-10) and holds its equality (1e-8)."""
    _, result = pinddp_solve(name, T)
    cost, h = crocoddyl_at(name, result.xs, result.us, T)
    assert cost == pytest.approx(result.cost, rel=1e-10)
    assert h <= 1e-8


def test_pendulum_invdyn_optimum_is_a_forward_dynamics_swingup():
    """pinddp's invdyn swing-up costs far less than Crocoddyl's (0.0037 against 0.089 and
    fwddyn's 0.0206): it is a genuine trajectory of the forward problem. The motor torques
    tau_1 = RNEA(q, v, a)_1 through Pinocchio's ABA take each knot's state to the next (one
    symplectic-Euler step, per knot: an open-loop rollout would amplify the 1e-10 equality
    residual along the unstable swing-up), and the forward problem's cost there is the same;
    Crocoddyl's own invdyn problem gives that cost too and holds its equality there."""
    problem, result = pinddp_solve("double_pendulum_invdyn/swingup")
    assert result.converged and result.max_violation <= 1e-8
    cost, h = crocoddyl_at("double_pendulum_invdyn/swingup", result.xs, result.us)  # Crocoddyl's own problem
    assert cost == pytest.approx(result.cost, rel=1e-10) and h <= 1e-8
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
