"""Residuals: values against a direct Pinocchio computation of docs/design.md section 1, and
Jacobians (via Residual.calc_diff on the KinematicsData an ActionModel fills) against
manifold finite differences, running and terminal knots, on four robots."""
import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import (ROBOTS, all_residuals, assert_jacobian, ee_frame, fd_jacobian, random_states,
                           random_torques, robot)
from pinddp import ActionModel, CostSum, ForwardDynamics, InputError, StateMultibody
from pinddp.multibody.residuals import FramePlacementResidual, FrameRotationResidual

N, DT = 4, 0.01
KINDS = ["placement", "translation", "rotation", "velocity", "state", "control", "gravity"]


def _model(st, residual, terminal):
    dyn = ForwardDynamics(st)
    costs = CostSum(st, dyn.nu)
    costs.add("r", residual, 1.0)
    return ActionModel(dyn, costs, dt=DT, terminal=terminal)


def _residual(am, X, U, derivatives=False):
    d = am.create_data(X.shape[0])
    if derivatives:
        am.calc_diff(d, X, U)
    else:
        am.calc(d, X, U)
    return d, d.costs.residuals["r"]


def _direct(kind, res, model, x, u):
    """r at one knot with Pinocchio only."""
    data = model.createData()
    q, v = x[: model.nq], x[model.nq:]
    pin.forwardKinematics(model, data, q, v)
    if kind in ("placement", "translation", "rotation", "velocity"):
        M = pin.updateFramePlacement(model, data, res.frame_id)
    if kind == "placement":
        return pin.log6(pin.SE3(res.rotation, res.translation).actInv(M)).vector
    if kind == "translation":
        return M.translation - res.translation
    if kind == "rotation":
        return pin.log3(res.rotation.T @ M.rotation)
    if kind == "velocity":
        return pin.getFrameVelocity(model, data, res.frame_id, pin.LOCAL).vector - res.velocity
    if kind == "state":
        xr = res.reference
        return np.concatenate([pin.difference(model, xr[: model.nq], q), v - xr[model.nq:]])
    if kind == "control":
        return u - res.reference
    if kind == "gravity":
        return u - pin.computeGeneralizedGravity(model, data, q)
    raise AssertionError(kind)


@pytest.mark.parametrize("terminal", [False, True], ids=["running", "terminal"])
@pytest.mark.parametrize("name", list(ROBOTS))
def test_residual_values_and_jacobians(name, terminal):
    st = StateMultibody(robot(name).model)
    rng = np.random.default_rng(30)
    X = random_states(st, N, rng)
    U = None if terminal else random_torques(st, X, rng)
    for kind, res in all_residuals(st, st.nv, ee_frame(name), rng, with_control=not terminal).items():
        am = _model(st, res, terminal)
        d, rd = _residual(am, X, U, derivatives=True)
        for t in range(N):
            np.testing.assert_allclose(rd.r[t], _direct(kind, res, st.model, X[t], None if U is None else U[t]),
                                       atol=1e-9, err_msg=f"{name} {kind}")
        _, rd_calc = _residual(am, X, U)
        np.testing.assert_allclose(rd_calc.r, rd.r, atol=1e-12 * max(1.0, np.abs(rd.r).max()))
        Rx = np.zeros((N, res.nr, st.ndx))
        if rd.Rq is not None:
            Rx[:, :, : st.nv] = rd.Rq
        if rd.Rv is not None:
            Rx[:, :, st.nv:] = rd.Rv

        def r_of(x, u):
            return _residual(am, x, u)[1].r

        assert_jacobian(Rx, fd_jacobian(r_of, st, X, U=U), what=f"{name} {kind} Rx")
        if not terminal:
            Ru = np.zeros((N, res.nr, st.nv)) if rd.Ru is None else rd.Ru
            Ru_fd = fd_jacobian(r_of, st, X, U=U, wrt="u")
            if rd.Ru is None:
                np.testing.assert_allclose(Ru_fd, 0, atol=1e-9)  # r does not read u: its differences are exactly 0
            else:
                assert_jacobian(Ru, Ru_fd, what=f"{name} {kind} Ru")


def test_residual_input_errors():
    st = StateMultibody(robot("talos_arm").model)
    with pytest.raises(InputError, match="3 entries"):
        FramePlacementResidual(st, 7, 3, translation=[0, 0])
    with pytest.raises(InputError, match="not a rotation"):
        FrameRotationResidual(st, 7, 3, rotation=2 * np.eye(3))
    with pytest.raises(InputError, match="out of range"):
        FramePlacementResidual(st, 7, 10_000)


def test_the_state_residual_reuses_r_only_at_the_same_state_and_reference():
    # calc_diff keeps the r its last calc left when X and the reference are the same to
    # the bit (the solver linearizes the trial it has just evaluated); any other X, or the
    # reference changed in place, gives r afresh: compared with a data that never held one
    from _core_helpers import humanoid_model
    from pinddp import StateResidual

    st = StateMultibody(humanoid_model())
    rng = np.random.default_rng(5)
    X0, X1 = random_states(st, N, rng), random_states(st, N, rng)
    res = StateResidual(st, st.nv, st.rand(rng))

    def fresh(X):
        d = res.create_data(N)
        res.calc_diff(d, None, X, None)
        return d.r.copy(), d.Rq.copy()

    d = res.create_data(N)
    res.calc(d, None, X0, None)
    res.calc_diff(d, None, X0, None)
    for a, b in zip((d.r, d.Rq), fresh(X0)):
        assert np.array_equal(a, b)
    res.calc_diff(d, None, X1, None)  # another state
    for a, b in zip((d.r, d.Rq), fresh(X1)):
        assert np.array_equal(a, b)
    res.reference[:st.nq] = st.rand(rng)[:st.nq]  # the reference changed in place
    res.calc_diff(d, None, X1, None)
    for a, b in zip((d.r, d.Rq), fresh(X1)):
        assert np.array_equal(a, b)
