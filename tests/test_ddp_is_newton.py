"""examples/ddp_is_newton.py: the Riccati steps equal the dense Newton steps; the dense
side is itself checked against finite differences of the total cost J(U)."""
from __future__ import annotations

import importlib.util
import json
import pathlib
import sys

import numpy as np
import pytest

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "ddp_is_newton.py"


@pytest.fixture(scope="module")
def ex():
    spec = importlib.util.spec_from_file_location("ddp_is_newton", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def steps(ex):
    return ex.compare_steps(T=10, seed=0, point_iters=2, table_iters=range(3, 7))


def test_gauss_newton_ddp_step_is_the_dense_newton_step(steps):
    gn = steps["gauss_newton"]
    assert gn["max_abs_dU"] > 0.1  # a real step, not a converged point
    # max |step difference|, relative to the step's largest entry
    assert gn["ddp_vs_newton"] < 1e-8 * max(1.0, gn["max_abs_dU"])  # pinddp.bench.dense: states eliminated
    assert gn["ddp_vs_kkt"] < 1e-8 * max(1.0, gn["max_abs_dU"])  # the KKT system with the states kept


def test_fddp_step_is_the_dense_multiple_shooting_step(steps):
    gp = steps["gaps"]
    assert gp["max_gap"] > 0.01
    assert gp["fddp_vs_newton"] < 1e-8 * max(1.0, gp["max_abs_dU"])
    assert gp["fddp_vs_kkt"] < 1e-8 * max(1.0, gp["max_abs_dU"])


def test_riccati_with_costates_is_exact_newton(steps):
    e = steps["exact_newton"]
    assert e["hessian_min_eig"] > 0
    assert e["riccati_with_costates_vs_dense"] < 1e-8 * max(1.0, e["max_abs_dU"])
    # the exact Newton step is not the Gauss-Newton one here (the comparison has teeth)
    assert e["gauss_newton_vs_dense"] > 1e-3


def test_second_order_ddp_approaches_newton_faster_than_gauss_newton(steps):
    rows = steps["along_iterates"]
    ddp2 = [r["second_order_ddp_vs_dense"] for r in rows]
    gn = [r["gauss_newton_vs_dense"] for r in rows]
    step = [r["max_abs_dU"] for r in rows]
    assert all(a > b for a, b in zip(ddp2, ddp2[1:]))
    # relative to the step, second-order DDP's distance to Newton vanishes (measured: 6e-2
    # at iterate 3, 7e-5 at iterate 6), Gauss-Newton's does not (0.25, 0.19)
    assert ddp2[-1] / step[-1] < 1e-2 * (ddp2[0] / step[0])
    assert gn[-1] / step[-1] > 0.05


def _total_cost(problem, data, us):
    return problem.calc(data, problem.rollout(us, data), us)


def test_dense_gradient_and_hessian_match_finite_differences(ex):
    """The dense single-shooting gradient and exact Hessian against central differences of
    J(U) = problem.calc(rollout(U)) (independent of the Riccati code)."""
    import pinddp
    from pinddp.solvers.ddp import SecondOrderModel

    problem = ex.talos_task(5).build_problem()
    data = problem.create_data()
    r = pinddp.DDP(problem, max_iter=2).solve()
    us = r.us

    def linearize(U):
        xs = problem.rollout(U)
        problem.calc_diff(data, xs, U)
        so = SecondOrderModel(problem)
        so.compute(xs, U)
        return ex.exact_newton_lq(problem, data, so, xs, U)

    _, grad, H = linearize(us)
    rng = np.random.default_rng(1)
    e = rng.standard_normal(us.shape)
    eps = 1e-4
    fd_grad = (_total_cost(problem, problem.create_data(), us + eps * e)
               - _total_cost(problem, problem.create_data(), us - eps * e)) / (2 * eps)
    assert abs(grad @ e.ravel() - fd_grad) < 1e-6 * max(1.0, abs(fd_grad))
    _, gp, _ = linearize(us + eps * e)
    _, gm, _ = linearize(us - eps * e)
    fd_H = (gp - gm) / (2 * eps)
    assert np.linalg.norm(H @ e.ravel() - fd_H) < 1e-5 * np.linalg.norm(fd_H)


def test_main_runs_headless(ex, tmp_path, capsys):
    out = tmp_path / "n.json"
    assert ex.main(["--quiet", "--json", str(out)]) == 0
    assert capsys.readouterr().out == ""
    d = json.loads(out.read_text())
    gn = d["steps"]["gauss_newton"]
    assert gn["ddp_vs_newton"] < 1e-8 * max(1.0, gn["max_abs_dU"])
    it = d["iterations"]
    assert set(it) == {"ddp_gauss_newton", "ddp_second_order", "fddp"}
    costs = [v["cost"] for v in it.values()]
    assert all(v["converged"] for v in it.values())
    assert max(costs) - min(costs) < 1e-8 * min(costs)  # one optimum, three paths
    assert ex.main(["--quiet", "--T", "0"]) == 2
    assert "--T must be in [1, 200]" in capsys.readouterr().err
