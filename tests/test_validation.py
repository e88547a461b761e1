"""Validation at every API boundary and the solvers' numerical safeguards.

Every bad input raises a PinddpError subclass whose message names the offending value
and what is allowed. The safeguards are exercised on real problems made hard (a huge
weight, a control reference of 1e300, residuals that turn NaN past a joint angle), not
on mocks: a non-finite rollout or derivative rejects the step and raises the
regularization, and a result never claims convergence with a non-finite or gapped
trajectory.
"""
from __future__ import annotations

import numpy as np
import pytest

import pinddp
from pinddp import (DDP, FDDP, ActionModel, ControlResidual, CostSum, ForwardDynamics,
                    FramePlacementResidual, FrameTranslationResidual, FrameVelocityResidual,
                    InputError, PinddpError, ShootingProblem, SolverOptions, StateMultibody,
                    StateResidual)
from pinddp.errors import FrameNotFound, JointNotFound, RobotNotFound
from pinddp.core.residuals import Residual
from pinddp.solvers import STATUSES

T_SHORT = 10


@pytest.fixture(scope="module")
def arm():
    robot = pinddp.load_robot("talos_arm", locked_joints=["gripper_left_joint"])
    state = StateMultibody(robot.model)
    dyn = ForwardDynamics(state)
    x0 = np.concatenate([robot.configuration("half_sitting"), np.zeros(state.nv)])
    fid = robot.frame_id("gripper_left_joint")
    return robot, state, dyn, x0, fid


def reach(arm, T=T_SHORT, goal_weight=1e3, control_weight=0.1, extra=(), target=(0.4, 0.4, 0.1)):
    """talos_arm reaching a translation; `extra`: (name, residual, weight) running terms."""
    robot, state, dyn, x0, fid = arm
    nu = dyn.nu
    run, term = CostSum(state, nu), CostSum(state, nu)
    run.add("state", StateResidual(state, nu, x0), 0.1)
    if control_weight:
        run.add("control", ControlResidual(state, nu), control_weight)
    for name, res, w in extra:
        run.add(name, res, w)
    term.add("goal", FrameTranslationResidual(state, nu, fid, target), goal_weight)
    return ShootingProblem(x0, ActionModel(dyn, run, 0.01), ActionModel(dyn, term, terminal=True), T)


def raises(cls, *fragments):
    """pytest.raises(cls) whose message must contain every fragment (case-sensitive)."""
    class _Ctx:
        def __enter__(self):
            self.ctx = pytest.raises(cls)
            self.info = self.ctx.__enter__()
            return self.info

        def __exit__(self, *exc):
            out = self.ctx.__exit__(*exc)
            msg = str(self.info.value)
            assert isinstance(self.info.value, PinddpError)
            for f in fragments:
                assert f in msg, f"{f!r} not in {msg!r}"
            return out
    return _Ctx()


# -- shapes, horizon, time step ------------------------------------------------------
@pytest.mark.parametrize("T, shown", [(0, "got 0"), (-3, "got -3"), (1.5, "got 1.5"), ("ten", "'ten'"),
                                       (True, "True"), (None, "give the horizon T")])
def test_horizon(arm, T, shown):
    p = reach(arm)
    with raises(InputError, shown):
        ShootingProblem(p.x0, p.running_models[0], p.terminal_model, T)
    if T is not None:
        with raises(InputError, "integer >= 1"):
            ShootingProblem(p.x0, p.running_models[0], p.terminal_model, T)


def test_horizon_too_long_for_memory(arm):
    """T = 1e9 would allocate terabytes: refused up front, with the largest allowed T."""
    p = reach(arm)
    with raises(InputError, "T = 1000000000", "GiB", "T <= "):
        ShootingProblem(p.x0, p.running_models[0], p.terminal_model, 10 ** 9)
    with raises(InputError, "T = ", "GiB"):
        ShootingProblem(p.x0, p.running_models[0], p.terminal_model, 1e308)


def test_horizon_integral_float_and_list(arm):
    p = reach(arm)
    assert ShootingProblem(p.x0, p.running_models[0], p.terminal_model, 4.0).T == 4
    with raises(InputError, "T = 3 but 10 running models"):
        ShootingProblem(p.x0, p.running_models, p.terminal_model, 3)
    with raises(InputError, ">= 1", "got 0 running models"):
        ShootingProblem(p.x0, [], p.terminal_model)
    with raises(InputError, "ActionModel", "str"):
        ShootingProblem(p.x0, [p.running_models[0], "knot"], p.terminal_model)
    with raises(InputError, "ActionModel", "NoneType"):
        ShootingProblem(p.x0, p.running_models[0], None, 3)
    with raises(InputError, "terminal=True"):
        ShootingProblem(p.x0, p.running_models[0], p.running_models[0], 3)


@pytest.mark.parametrize("dt, shown", [(0.0, "got 0.0"), (-0.01, "got -0.01"), (float("nan"), "got nan"),
                                        (float("inf"), "got inf"), ("fast", "'fast'"), (None, "None")])
def test_dt(arm, dt, shown):
    p = reach(arm)
    m = p.running_models[0]
    with raises(InputError, "dt must be a number", "> 0", shown):
        ActionModel(m.dynamics, m.costs, dt)


def test_integrator_and_model_types(arm):
    m = reach(arm).running_models[0]
    with raises(InputError, "'rk5'", "euler, rk4"):
        ActionModel(m.dynamics, m.costs, 0.01, integrator="rk5")
    with raises(InputError, "[1]", "euler, rk4"):
        ActionModel(m.dynamics, m.costs, 0.01, integrator=[1])
    with raises(InputError, "costs must be a CostSum", "dict"):
        ActionModel(m.dynamics, {}, 0.01)
    with raises(InputError, "ForwardDynamics or InverseDynamics", "str"):
        ActionModel("aba", m.costs, 0.01)


def test_x0(arm):
    p = reach(arm)
    run, term = p.running_models[0], p.terminal_model
    nx = p.state.nx
    bad = p.x0.copy()
    bad[3] = np.nan
    with raises(InputError, "x0", "non-finite entry nan at index 3", "must be finite"):
        ShootingProblem(bad, run, term, 5)
    bad[3] = -np.inf
    with raises(InputError, "x0", "-inf at index 3"):
        ShootingProblem(bad, run, term, 5)
    with raises(InputError, "x0 must have shape", f"({nx},)", "(3,)"):
        ShootingProblem(p.x0[:3], run, term, 5)
    with raises(InputError, "x0 must be an array of numbers", "'abc'"):
        ShootingProblem("abc", run, term, 5)
    with raises(InputError, "x0 must be an array of numbers"):
        ShootingProblem([[1.0, 2.0], [3.0]], run, term, 5)


def test_x0_assigned_between_solves(arm):
    """MPC moves x0 between solves: the assignment is checked like the constructor's."""
    p = reach(arm)
    x = p.x0.copy()
    x[1] += 0.01
    p.x0 = x
    assert p.x0[1] == x[1] and p.x0 is not x
    bad = x.copy()
    bad[0] = np.nan
    with raises(InputError, "x0", "nan at index 0"):
        p.x0 = bad
    with raises(InputError, "x0 must have shape"):
        p.x0 = x[:4]
    assert p.x0[1] == x[1]


def test_x0_off_the_manifold():
    """kinova has continuous joints, q holds (cos, sin) pairs that must have unit norm."""
    robot = pinddp.load_robot("kinova")
    state = StateMultibody(robot.model)
    x = np.concatenate([robot.q0, np.zeros(state.nv)])
    assert state.check(x) is not None
    j = robot.model.joints[1]
    assert j.nq == 2  # the first joint is continuous
    x[j.idx_q: j.idx_q + 2] = (0.5, 0.5)
    with raises(InputError, "x0", "not on the manifold", "unit norm", "0.5"):
        state.check(x, "x0")


# -- weights ---------------------------------------------------------------------------
@pytest.mark.parametrize("w, shown", [(-1.0, "got -1.0"), (float("nan"), "got nan"), (float("inf"), "got inf"),
                                       ("heavy", "'heavy'"), (None, "None"), (True, "True")])
def test_weights(arm, w, shown):
    _, state, dyn, x0, _ = arm
    c = CostSum(state, dyn.nu)
    with raises(InputError, "cost 'u'", "weight", ">= 0", shown):
        c.add("u", ControlResidual(state, dyn.nu), w)
    c.add("v", ControlResidual(state, dyn.nu), 1.0)
    with raises(InputError, "cost 'v'", "weight", shown):
        c.set_weight("v", w)
    with raises(InputError, "cost 'v'", "weight", shown):
        c["v"].weight = w  # direct assignment is checked too
    assert c["v"].weight == 1.0


def test_cost_sum_names_and_residuals(arm):
    _, state, dyn, x0, _ = arm
    c = CostSum(state, dyn.nu)
    c.add("goal_reg", ControlResidual(state, dyn.nu), 1.0)
    with raises(InputError, "no cost term 'goal_rge'", "did you mean 'goal_reg'", "terms: goal_reg"):
        c["goal_rge"]
    with raises(InputError, "'goal_reg' exists already"):
        c.add("goal_reg", ControlResidual(state, dyn.nu), 1.0)
    with raises(InputError, "residual must be a Residual", "str"):
        c.add("x", "state", 1.0)
    with raises(InputError, "non-empty string", "3"):
        c.add(3, ControlResidual(state, dyn.nu), 1.0)
    with raises(InputError, "nu = 3", f"nu = {dyn.nu}"):
        c.add("small", ControlResidual(state, 3), 1.0)


# -- references ----------------------------------------------------------------------
def test_references(arm):
    _, state, dyn, x0, fid = arm
    nu = dyn.nu
    with raises(InputError, "translation", "non-finite", "nan", "must be finite"):
        FrameTranslationResidual(state, nu, fid, [np.nan, 0, 0])
    with raises(InputError, "translation must have 3 entries, got 2"):
        FramePlacementResidual(state, nu, fid, [0, 0])
    with raises(InputError, "translation must be an array of numbers", "'up'"):
        FrameTranslationResidual(state, nu, fid, "up")
    with raises(InputError, "rotation is not a rotation matrix"):
        FramePlacementResidual(state, nu, fid, rotation=np.ones((3, 3)))
    with raises(InputError, "rotation must be a 3x3 matrix", "(2, 2)"):
        FramePlacementResidual(state, nu, fid, rotation=np.eye(2))
    with raises(InputError, "velocity must have 6 entries, got 3"):
        FrameVelocityResidual(state, nu, fid, [0, 0, 0])
    with raises(InputError, "state reference", "non-finite entry inf at index 0"):
        StateResidual(state, nu, np.r_[np.inf, x0[1:]])
    with raises(InputError, "state reference must have shape", "(3,)"):
        StateResidual(state, nu, np.zeros(3))
    with raises(InputError, "control reference must have 6 entries, got 1"):
        ControlResidual(state, nu, [1.0])
    with raises(InputError, "control reference", "non-finite"):
        ControlResidual(state, nu, [np.nan] * nu)


def test_references_checked_when_changed_between_solves(arm):
    """References are plain attributes for MPC; assigning one re-runs the checks."""
    _, state, dyn, x0, fid = arm
    nu = dyn.nu
    res = FramePlacementResidual(state, nu, fid, [0.1, 0.2, 0.3])
    res.translation = [0.3, 0.2, 0.1]
    assert res.translation.tolist() == [0.3, 0.2, 0.1]
    with raises(InputError, "translation", "nan"):
        res.translation = [np.nan, 0, 0]
    with raises(InputError, "translation must have 3 entries, got 4"):
        res.translation = [0, 0, 0, 0]
    with raises(InputError, "rotation is not a rotation matrix"):
        res.rotation = 2 * np.eye(3)
    assert res.translation.tolist() == [0.3, 0.2, 0.1]  # a rejected value leaves the old one
    sres = StateResidual(state, nu)
    with raises(InputError, "state reference", "nan"):
        sres.reference = np.full(state.nx, np.nan)
    cres = ControlResidual(state, nu)
    with raises(InputError, "control reference must have 6 entries"):
        cres.reference = np.zeros(2)


def test_frame_ids(arm):
    robot, state, dyn, _, _ = arm
    n = robot.model.nframes
    for cls in (FramePlacementResidual, FrameTranslationResidual, FrameVelocityResidual):
        with raises(InputError, "frame id 10000 out of range", f"[0, {n})"):
            cls(state, dyn.nu, 10000)
        with raises(InputError, "frame id", "integer", "'tool'"):
            cls(state, dyn.nu, "tool")


# -- unknown names -------------------------------------------------------------------
def test_unknown_names(arm):
    robot = arm[0]
    with raises(FrameNotFound, "no frame 'gripper_left_jiont'", "did you mean 'gripper_left_joint'",
                "valid frames:", "arm_left_1_link"):
        robot.frame_id("gripper_left_jiont")
    with raises(RobotNotFound, "unknown robot 'pandaa'", "did you mean 'panda'", "talos_arm", "ur5"):
        pinddp.load_robot("pandaa")
    with raises(JointNotFound, "no joint 'panda_finger_joint3'", "valid joints:", "panda_finger_joint1"):
        pinddp.load_robot("panda", locked_joints=["panda_finger_joint3"])
    with raises(InputError, "'panda_finger_joint1' twice", "once"):  # was pinocchio's ValueError
        pinddp.load_robot("panda", locked_joints=["panda_finger_joint1", "panda_finger_joint1"])
    with raises(InputError, "no reference configuration 'sitting'", "half_sitting"):
        robot.configuration("sitting")
    with raises(InputError, "q0 for robot 'talos_arm' must have nq = 6 entries, got 1"):
        robot.configuration([0.0])


# -- solver options ------------------------------------------------------------------
@pytest.mark.parametrize("kw, fragments", [
    ({"maxiter": 3}, ["unknown solver option 'maxiter'", "did you mean 'max_iter'", "valid options:", "th_stop"]),
    ({"max_iter": -1}, ["max_iter", "integer >= 0", "-1"]),
    ({"max_iter": 2.5}, ["max_iter", "2.5"]),
    ({"max_iter": "100"}, ["max_iter", "'100'"]),
    ({"th_stop": float("nan")}, ["th_stop", "nan"]),
    ({"th_stop": -1e-9}, ["th_stop", ">= 0"]),
    ({"reg_incfactor": 1.0}, ["reg_incfactor", "> 1", "1.0"]),
    ({"reg_decfactor": float("nan")}, ["reg_decfactor", "nan"]),
    ({"reg_max": "big"}, ["reg_max", "'big'"]),
    ({"reg_init": 1e-12}, ["reg_min <= reg_init <= reg_max", "reg_init = 1e-12"]),
    ({"th_stepdec": 2.0}, ["th_stepdec", "<= 1", "2.0"]),
    ({"th_stepinc": -1.0}, ["th_stepinc", ">= 0"]),
    ({"th_acceptstep": 1.0}, ["th_acceptstep", "< 1"]),
    ({"th_acceptnegstep": float("inf")}, ["th_acceptnegstep", "inf"]),
    ({"th_grad": -1.0}, ["th_grad", ">= 0"]),
    ({"alphas": ()}, ["alphas", "non-empty", "(0, 1]"]),
    ({"alphas": "abc"}, ["alphas", "'abc'"]),
    ({"alphas": (1.0, 0.0)}, ["step length", "> 0", "0.0"]),
    ({"alphas": (1.0, 2.0)}, ["step length", "<= 1", "2.0"]),
])
def test_solver_options(arm, kw, fragments):
    p = reach(arm, T=3)
    for cls in (FDDP, DDP):
        with raises(InputError, *fragments):
            cls(p, **kw)


def test_solver_options_object_and_solve_arguments(arm):
    p = reach(arm, T=3)
    with raises(InputError, "options must be a SolverOptions", "dict"):
        FDDP(p, options={"max_iter": 3})
    with raises(InputError, "th_stop"):
        FDDP(p, options=SolverOptions(th_stop=float("nan")))
    s = FDDP(p, max_iter=2)
    with raises(InputError, "max_iter", "True"):
        s.solve(max_iter=True)
    assert s.solve(max_iter=2.0).iterations == 2  # an integral float is an integer


# -- warm starts ---------------------------------------------------------------------
def test_warm_starts(arm):
    p = reach(arm, T=4)
    xs, us = p.initial_guess()
    s = FDDP(p, max_iter=1)
    bad = xs.copy()
    bad[2, 0] = np.nan
    with raises(InputError, "warm start xs", "non-finite entry nan at index (2, 0)"):
        s.solve(bad, us)
    with raises(InputError, "warm start us", "inf at index (1, 3)"):
        u2 = us.copy()
        u2[1, 3] = np.inf
        s.solve(xs, u2)
    with raises(InputError, "warm start xs must have shape", "(T+1, nx) = (5, 12)", "(4, 12)"):
        s.solve(xs[:-1], us)
    with raises(InputError, "warm start us must have shape", "(T, nu) = (4, 6)"):
        s.solve(xs, us[:, :2])
    with raises(InputError, "warm start xs must be an array of numbers"):
        s.solve([[1.0, 2.0], [3.0]], us)
    with raises(InputError, "warm start us must be an array of numbers", "'zeros'"):
        s.solve(xs, "zeros")
    # the solver did not touch the caller's arrays
    assert np.isnan(bad[2, 0]) and np.isfinite(xs).all()


# -- numerical safeguards on real problems -------------------------------------------
def check_result(p, res):
    """What every result must satisfy, whatever the status."""
    assert res.status in STATUSES
    assert res.converged == (res.status == "converged")
    assert len(res.history) == res.iterations
    if res.converged:
        assert np.isfinite(res.xs).all() and np.isfinite(res.us).all() and np.isfinite(res.cost)
        assert res.stop < FDDP(p).options.th_stop
        assert res.max_gap == 0.0
        # the reported trajectory is a rollout of its controls: no hidden gap
        assert np.max(np.abs(p.rollout(res.us) - res.xs)) <= 1e-9 * max(1.0, np.abs(res.xs).max())
    if np.isfinite(res.xs).all() and np.isfinite(res.us).all():
        assert res.cost == pytest.approx(p.calc(p.create_data(), res.xs, res.us), rel=1e-12)


def test_control_reference_1e300_is_non_finite(arm):
    """Finite input, infinite cost: the solver stops at once with status non_finite."""
    robot, state, dyn, x0, fid = arm
    p = reach(arm)
    p.running_models[0].costs["control"].residual.reference = np.full(dyn.nu, 1e300)
    for cls in (FDDP, DDP):
        res = cls(p, max_iter=20).solve()
        assert res.status == "non_finite" and not res.converged and res.iterations == 0
        assert "non-finite" in res.message
        assert not np.isfinite(res.cost)


class NaNPastAngle(Residual):
    """r = 0 while sign * q[j] <= limit, NaN past it (in the value, or only in the
    Jacobian): a user residual that breaks down outside its domain, as a log near its
    singularity would."""

    kind = "nan_past_angle"
    uses_q = True

    def __init__(self, state, nu, joint, sign, limit, where="value"):
        super().__init__(state, nu, 1)
        self.joint, self.sign, self.limit, self.where = joint, sign, limit, where

    def outside(self, X):
        return self.sign * X[:, self.joint] > self.limit

    def calc(self, data, kin, X, U):
        data.r[:, 0] = np.where(self.outside(X) & (self.where == "value"), np.nan, 0.0)

    def calc_diff(self, data, kin, X, U):
        self.calc(data, kin, X, U)
        data.Rq[:] = 0.0
        if self.where == "jacobian":
            data.Rq[self.outside(X), 0, self.joint] = np.nan


@pytest.mark.parametrize("where", ["value", "jacobian"])
@pytest.mark.parametrize("solver", [FDDP, DDP])
def test_nan_outside_a_domain_rejects_steps(arm, where, solver):
    """The goal pulls a joint past the residual's domain: every trial that crosses it
    gives NaN (in the rollout cost, or only in the derivatives there) and is rejected
    with a raised regularization; the solver ends on a finite trajectory that stays in
    the domain, never 'converged' on a NaN."""
    robot, state, dyn, x0, fid = arm
    nu = dyn.nu
    free = solver(reach(arm, T=20), max_iter=50).solve()
    assert free.converged
    move = free.xs[:-1, : state.nq] - x0[: state.nq]
    j = int(np.argmax(np.abs(move).max(axis=0)))  # the joint that moves most
    t = int(np.argmax(np.abs(move[:, j])))
    sign = float(np.sign(move[t, j]))
    limit = sign * x0[j] + 0.5 * abs(move[t, j])  # half way: the free solution crosses it
    guard = NaNPastAngle(state, nu, j, sign, limit, where)
    assert guard.outside(free.xs[:-1]).any()
    p = reach(arm, T=20, extra=[("guard", guard, 1.0)])
    o = SolverOptions()
    res = solver(p, max_iter=60).solve()
    check_result(p, res)
    assert np.isfinite(res.xs).all() and np.isfinite(res.us).all() and np.isfinite(res.cost)
    assert not guard.outside(res.xs[:-1]).any()
    if where == "value":  # the NaN trials are skipped by the line search: shorter steps
        assert res.timings["n_forward"] > res.iterations
        assert min(h["step"] for h in res.history) < 1.0
    else:  # finite trial cost, NaN derivatives there: the accepted step is taken back
        rejected = [i for i, h in enumerate(res.history) if h["step"] == 0.0]
        assert rejected, "no step was rejected"
        for i in rejected:  # each rejection raised the regularization (or it is at its ceiling)
            before = res.history[i - 1]["reg"] if i else o.reg_init
            assert res.history[i]["reg"] > before or res.history[i]["reg"] == o.reg_max


def test_every_step_non_finite_ends_line_search_failed(arm):
    """A residual that is NaN as soon as anything moves: every trial is rejected, the
    regularization climbs to its ceiling and the solve ends with line_search_failed."""
    robot, state, dyn, x0, fid = arm
    nu = dyn.nu

    class Frozen(Residual):
        kind = "frozen"
        uses_q = True

        def calc(self, data, kin, X, U):
            data.r[:, 0] = np.where(np.abs(X[:, state.nq:]).max(axis=1) > 1e-9, np.nan, 0.0)

        def calc_diff(self, data, kin, X, U):
            self.calc(data, kin, X, U)
            data.Rq[:] = 0.0

    p = reach(arm, T=5, extra=[("frozen", Frozen(state, nu, 1), 1.0)])
    for cls in (FDDP, DDP):
        res = cls(p, max_iter=100, reg_max=1e3).solve()
        check_result(p, res)
        assert res.status == "line_search_failed" and not res.converged
        assert res.reg == 1e3
        assert all(h["step"] == 0.0 for h in res.history)
        regs = [h["reg"] for h in res.history]
        assert regs == sorted(regs) and regs[-1] == 1e3
        np.testing.assert_array_equal(res.xs, np.tile(x0, (6, 1)))


def test_regularization_from_zero_and_ceiling(arm):
    """No control cost and a 3-d goal: Quu is singular at reg = 0. With reg_min = 0 the
    regularization must still rise (it used to stay 0 forever); with reg_max = 0 the
    solve ends with status regularization_ceiling."""
    p = reach(arm, T=5, control_weight=0.0)
    ok = FDDP(p, reg_init=0.0, reg_min=0.0, max_iter=30).solve()
    check_result(p, ok)
    assert ok.iterations >= 1 and ok.history[0]["reg"] > 0.0
    stuck = FDDP(p, reg_init=0.0, reg_min=0.0, reg_max=0.0, max_iter=30).solve()
    check_result(p, stuck)
    assert stuck.status == "regularization_ceiling" and not stuck.converged
    assert "not positive definite" in stuck.message and stuck.iterations == 0


def test_huge_weight_never_claims_a_false_convergence(arm):
    """A goal weight of 1e30 makes Quu ~ 1e30: whatever the status, the result is
    consistent (finite, gap-free and stationary when it says converged)."""
    p = reach(arm, T=T_SHORT, goal_weight=1e30)
    for cls in (FDDP, DDP):
        res = cls(p, max_iter=40).solve()
        check_result(p, res)
        assert np.isfinite(res.xs).all() and np.isfinite(res.us).all()


def test_max_iter_status(arm):
    p = reach(arm)
    res = FDDP(p, max_iter=1).solve()
    check_result(p, res)
    assert res.status == "max_iter" and not res.converged and res.iterations == 1
    zero = FDDP(p, max_iter=0).solve()
    assert zero.status == "max_iter" and zero.iterations == 0 and not zero.converged


def test_gapped_warm_start_is_not_converged_until_closed(arm):
    """FDDP from a gapped warm start: a result that keeps gaps never says converged."""
    p = reach(arm)
    xs, us = p.initial_guess()
    xs = xs + np.linspace(0, 0.3, xs.shape[0])[:, None] * (np.arange(xs.shape[1]) < 6)
    res = FDDP(p, max_iter=1, alphas=(0.5,)).solve(xs, us)
    check_result(p, res)
    assert res.max_gap > 0 and not res.converged
    full = FDDP(p, max_iter=100).solve(xs, us)
    check_result(p, full)
    assert full.converged and full.max_gap == 0.0


# -- one rule per check, whatever the entry point ---------------------------------------------
@pytest.mark.parametrize("params, fragment", [
    ({"shape": "sphere", "center": [0, 0, 0], "radius": -1.0}, "radius must be > 0, got -1.0"),
    ({"shape": "sphere", "center": [0, 0, 0]}, "a sphere obstacle needs key 'radius' (needs: center, radius)"),
    ({"shape": "cone", "center": [0, 0, 0]}, "shape: unknown shape 'cone'; valid: sphere, box, capsule"),
    ({"shape": "box", "center": [0, 0], "size": [1, 1, 1]}, "center must have 3 entries, got 2"),
    ({"shape": "box", "center": [0, 0, 0], "size": [1, -1, 1]}, "size must have entries > 0"),
    ({"shape": "capsule", "center": [0, 0, 0], "radius": 0.1, "length": 0.2, "rotation": np.diag([1, 1, -1])},
     "rotation is not a rotation matrix"),
])
def test_one_obstacle_schema(tmp_path, params, fragment):
    """The Obstacle API, the [[constraint]] table and the HTML export check an obstacle
    with the same rules and messages (pinddp.validation.obstacle_fields)."""
    from pinddp.multibody.collision import Obstacle
    from pinddp.viz.html import export_html

    with raises(pinddp.InputError, fragment):
        Obstacle(**params)
    table = dict(params, kind="obstacle")
    if isinstance(table.get("rotation"), np.ndarray):
        table["rotation"] = table["rotation"].tolist()
    task = {"robot": {"model": "double_pendulum"}, "problem": {"T": 3, "dt": 0.01},
            "cost": [{"kind": "control", "weight": 1.0}], "constraint": [table]}
    with raises(pinddp.TaskError, "[[constraint]] #1 (obstacle)", fragment):
        pinddp.load_task(task)
    robot = pinddp.load_robot("double_pendulum")
    with raises(pinddp.InputError, "obstacles[0]", fragment):
        export_html(tmp_path / "x.html", robot.model, robot.visual_model, np.zeros((2, robot.model.nq)), 0.1,
                    obstacles=[params])


@pytest.mark.parametrize("value, fragment", [
    ([1.0, 2.0], "v must have 3 entries, got 2"),
    ("abc", "v must be an array of numbers (3 entries), got 'abc'"),
    ([1.0, float("nan"), 0.0], "v has non-finite entries [1.0, nan, 0.0]; every entry must be finite"),
])
def test_one_vector_rule(value, fragment):
    """as_vector is the check of every vector argument; a task table gives the same message."""
    from pinddp.validation import as_vector, table_vector

    with raises(pinddp.InputError, fragment):
        as_vector(value, "v", 3)
    if isinstance(value, list):
        with raises(pinddp.TaskError, fragment):
            table_vector(value, "v", 3)
    np.testing.assert_array_equal(as_vector([1, -np.inf, 2], "v", 3, allow_inf=True), [1, -np.inf, 2])


def test_one_naming_rule_for_costs_and_constraints():
    """Unnamed tables of a kind are numbered kind, kind_2, ... past the names taken; a name
    given twice is an error, for costs and constraints alike."""
    from pinddp.validation import unique_name

    assert unique_name(None, "obstacle", {"obstacle", "obstacle_2"}, "t", "constraint") == "obstacle_3"
    assert unique_name("mine", "obstacle", {"obstacle"}, "t", "constraint") == "mine"
    with raises(pinddp.TaskError, "t.name: the name 'obstacle' is used by another constraint"):
        unique_name("obstacle", "obstacle", {"obstacle"}, "t", "constraint")
    task = {"robot": {"model": "double_pendulum"}, "problem": {"T": 3, "dt": 0.01},
            "cost": [{"kind": "control", "weight": 1.0}],
            "constraint": [{"kind": "joint_velocity_limits", "name": "v", "lower": [-1, -1], "upper": [1, 1]},
                           {"kind": "joint_position_limits", "name": "v"}]}
    with raises(pinddp.TaskError, "[[constraint]] #2 (joint_position_limits).name: the name 'v' is used by "
                                  "another constraint"):
        pinddp.load_task(task)
