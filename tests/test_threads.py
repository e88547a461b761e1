"""pinddp.solvers.threads: a solve runs with one BLAS thread and gives the limits back."""
from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import pinddp
from pinddp.solvers.al import AugmentedLagrangian


def _blas_threads() -> list:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def _problem():
    robot = pinddp.load_robot("ur5")
    state = pinddp.StateMultibody(robot.model)
    dyn = pinddp.ForwardDynamics(state)
    running, terminal = pinddp.CostSum(state, dyn.nu), pinddp.CostSum(state, dyn.nu)
    for costs in (running, terminal):
        costs.add("x", pinddp.StateResidual(state, dyn.nu, state.zero()), 1.0)
    running.add("u", pinddp.ControlResidual(state, dyn.nu), 1e-3)
    x0 = np.concatenate([robot.q0, np.zeros(state.nv)])
    return pinddp.ShootingProblem(x0, pinddp.ActionModel(dyn, running, 1e-2),
                                  pinddp.ActionModel(dyn, terminal, terminal=True), 10)


@pytest.mark.parametrize("solver", ["fddp", "al"])
def test_a_solve_uses_one_blas_thread_and_puts_the_limit_back(solver):
    if not _blas_threads():
        pytest.skip("no BLAS library threadpoolctl can see")
    seen = []
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        cls = AugmentedLagrangian if solver == "al" else pinddp.FDDP
        cls(_problem(), max_iter=5, callbacks=[lambda solver, record: seen.append(_blas_threads())]).solve()
        assert _blas_threads() == before  # given back
    assert seen and all(n == [1] * len(n) for n in seen)
