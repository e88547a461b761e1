"""Inverse dynamics with an actuation (pinddp.multibody.dynamics.InverseDynamics) and its
residuals (pinddp.multibody.effort): the joint effort and the un-actuated torque rows,
their Jacobians against central finite differences on the manifold, and the effort
against the forward dynamics (ABA) that produced the accelerations."""
import types

import numpy as np
import pinocchio as pin
import pytest

import pinddp
from pinddp import Actuation, InputError, InverseDynamics, StateMultibody
from pinddp.multibody.effort import ActuationResidual, JointEffortResidual, actuation_equality
from pinddp.multibody.thrusters import thrust_matrix, thruster_actuation
from pinddp.suite.free import hector_thrusters, quadrotor_problem, zero_guess


def hector():
    state = StateMultibody(pinddp.load_robot("hector").model)
    return state, thruster_actuation(state, hector_thrusters())


def pendulum():
    state = StateMultibody(pinddp.load_robot("double_pendulum").model)
    return state, Actuation(state, actuated=[0])


def kinova():
    state = StateMultibody(pinddp.load_robot("kinova").model)
    return state, None


CASES = {"hector": hector, "pendulum": pendulum, "kinova": kinova}


def manifold_step(state, X, dx):
    """X (+) dx for a stack by Pinocchio itself: q <- pin.integrate(q, dq), v <- v + dv;
    dx (ndx,) for every knot or (N, ndx)."""
    nq, nv = state.nq, state.nv
    dX = np.broadcast_to(dx, (len(X), state.ndx))
    return np.array([np.concatenate([pin.integrate(state.model, x[:nq], d[:nv]), x[nq:] + d[nv:]])
                     for x, d in zip(X, dX)])


def random_knots(state, N, rng):
    """(X (N, nx), U (N, nv)): configurations neutral (+) a random tangent step."""
    X = manifold_step(state, np.tile(state.zero(), (N, 1)), rng.standard_normal((N, state.ndx)))
    return X, rng.standard_normal((N, state.nv))


def evaluate(dyn, residual, X, U, derivatives):
    """The residual's data at (X, U), the dynamics evaluated first (as an action model does)."""
    d = dyn.evaluate(dyn.create_data(X.shape[0]), X, U, derivatives)
    rd = residual.create_data(X.shape[0])
    (residual.calc_diff if derivatives else residual.calc)(rd, types.SimpleNamespace(dynamics=d), X, U)
    return rd


def residuals(state, dyn):
    out = [JointEffortResidual(state, dyn.nu, na=dyn.na)]
    if dyn.unactuated.size:
        out.append(ActuationResidual(state, dyn.nu, dyn.unactuated))
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_jacobians_match_finite_differences(case):
    """Rq, Rv, Ru against central differences: x perturbed on the manifold by pin.integrate
    (the tangent space, free flyer included), u directly; step 1e-6, agreement 1e-6 of the scale."""
    state, actuation = CASES[case]()
    dyn = InverseDynamics(state, actuation)
    rng = np.random.default_rng(3)
    X, U = random_knots(state, 2, rng)
    h, nv = 1e-6, state.nv
    for res in residuals(state, dyn):
        rd = evaluate(dyn, res, X, U, True)
        analytic = np.concatenate([rd.Rq, rd.Rv, rd.Ru], axis=2)
        fd = np.zeros_like(analytic)
        for i in range(state.ndx + nv):
            if i < state.ndx:
                e = np.zeros(state.ndx)
                e[i] = h
                plus = evaluate(dyn, res, manifold_step(state, X, e), U, False).r
                minus = evaluate(dyn, res, manifold_step(state, X, -e), U, False).r
            else:
                dU = np.zeros_like(U)
                dU[:, i - state.ndx] = h
                plus, minus = evaluate(dyn, res, X, U + dU, False).r, evaluate(dyn, res, X, U - dU, False).r
            fd[:, :, i] = (plus - minus) / (2 * h)
        scale = max(1.0, np.abs(analytic).max())
        np.testing.assert_allclose(analytic, fd, rtol=0, atol=1e-6 * scale, err_msg=f"{case} {res.kind}")
        # calc and calc_diff agree on the values
        np.testing.assert_allclose(rd.r, evaluate(dyn, res, X, U, False).r, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("case", ["hector", "pendulum"])
def test_effort_recovers_the_commands_of_the_forward_dynamics(case):
    """Accelerations a = ABA(q, v, S w) for random commands w: the inverse dynamics at
    (q, v, a) gives effort = w and un-actuated torque rows 0 (independent: Pinocchio's ABA)."""
    state, actuation = CASES[case]()
    dyn = InverseDynamics(state, actuation)
    rng = np.random.default_rng(5)
    X, _ = random_knots(state, 3, rng)
    W = rng.uniform(0.5, 5.0, (3, dyn.na))
    model, data, nq = state.model, state.model.createData(), state.nq
    A = np.array([pin.aba(model, data, x[:nq], x[nq:], actuation.S @ w) for x, w in zip(X, W)])
    effort = evaluate(dyn, JointEffortResidual(state, dyn.nu, na=dyn.na), X, A, True)
    np.testing.assert_allclose(effort.r, W, rtol=0, atol=1e-9 * np.abs(W).max())
    tau = evaluate(dyn, ActuationResidual(state, dyn.nu, dyn.unactuated), X, A, True)
    np.testing.assert_allclose(tau.r, 0.0, rtol=0, atol=1e-9 * np.abs(W).max())


def test_unactuated_rows_and_equality():
    """Which rows no command drives: the pendulum's second joint, the quadrotor's lateral
    forces; none (no equality) when fully actuated. The effort of full actuation is tau."""
    state, act = pendulum()
    assert InverseDynamics(state, act).unactuated.tolist() == [1]
    state_h, act_h = hector()
    dyn_h = InverseDynamics(state_h, act_h)
    assert dyn_h.unactuated.tolist() == [0, 1] and dyn_h.na == 4
    eq = actuation_equality(dyn_h)
    assert eq.equality and eq.nc == 2 and eq.name == "tau"
    state_k, _ = kinova()
    full = InverseDynamics(state_k)
    assert actuation_equality(full) is None and full.na == state_k.nv
    X, U = random_knots(state_k, 2, np.random.default_rng(0))
    d = full.evaluate(full.create_data(2), X, U, True)
    assert d.effort is d.tau and d.deffort_du is d.dtau_du  # views: no copy
    model, data, nq = state_k.model, state_k.model.createData(), state_k.nq
    np.testing.assert_allclose(d.effort, [pin.rnea(model, data, x[:nq], x[nq:], u) for x, u in zip(X, U)],
                               rtol=1e-12, atol=1e-12)


def test_bad_inputs_are_refused():
    state, _ = pendulum()
    with pytest.raises(InputError, match="un-actuated directions are rows"):
        InverseDynamics(state, Actuation.matrix(state, [[1.0], [1.0]]))  # drives both joints together
    with pytest.raises(InputError, match="free-flyer root"):
        ActuationResidual(state, 2)  # the default rows are a floating base's
    with pytest.raises(InputError, match="distinct velocity indices"):
        ActuationResidual(state, 2, [2])
    dyn = InverseDynamics(state, Actuation(state, actuated=[0]))
    X, U = random_knots(state, 1, np.random.default_rng(1))
    with pytest.raises(InputError, match="built for na = 2"):
        evaluate(dyn, JointEffortResidual(state, 2), X, U, False)  # default na: nv
    with pytest.raises(InputError, match="needs the knot's inverse dynamics"):
        JointEffortResidual(state, 2, na=1).calc(JointEffortResidual(state, 2, na=1).create_data(1),
                                                 types.SimpleNamespace(dynamics=None), X, U)
    with pytest.raises(InputError, match="needs an InverseDynamics"):
        actuation_equality(pinddp.ForwardDynamics(state))


def test_bounded_thrusts_with_inverse_dynamics():
    """pinddp.suite.free's quadrotor invdyn with the thrusts bounded to [0, 5] N: bounds
    on the effort residual (W^+ tau) and the lateral-force equality, both held by the AL;
    the thrusts recomputed independently (RNEA, then W's pseudo-inverse by numpy)."""
    problem = quadrotor_problem(True, max_thrust=5.0)
    result = pinddp.SOLVERS["al"](problem, max_iter=300).solve(*zero_guess(problem))
    assert result.converged and result.max_violation <= 1e-6
    model, data, nq = problem.state.model, problem.state.model.createData(), problem.state.nq
    W = thrust_matrix(model, hector_thrusters())
    tau = np.array([pin.rnea(model, data, x[:nq], x[nq:], a) for x, a in zip(result.xs[:-1], result.us)])
    thrusts = np.linalg.lstsq(W, tau.T, rcond=None)[0].T
    assert thrusts.min() >= -1e-6 and thrusts.max() <= 5.0 + 1e-6
    np.testing.assert_allclose(tau[:, :2], 0.0, atol=1e-6)  # no rotor pushes sideways
