"""pinddp.bench.arms in quick mode: it runs, reports the same optimum as Crocoddyl, and the
solver's timing split is reported."""
import json

import numpy as np
import pytest

from pinddp.bench import arms as bench
from pinddp.solvers import FDDP


def test_quick_bench_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--quick", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "talos_arm" in text and "ratio" in text
    rep = json.loads(out.read_text())
    assert rep["reps"] == 1 and rep["quick"]
    (arm,) = rep["problems"]
    p = arm["pinddp"]
    assert arm["name"] == "talos_arm" and arm["T"] == 100
    assert p["converged"] and p["iterations"] > 5
    split = p["split_per_iter_s"]
    # times are only checked to be there (speed lives in the benchmark, not in tests)
    assert set(split) == {"calc_diff", "backward", "forward", "other"}
    assert all(np.isfinite(v) and v >= 0 for v in [*split.values(), p["per_iter_s"], p["time_s"]])
    assert p["forward_passes_per_iter"] >= 1.0
    assert [r["T"] for r in rep["horizon_sweep"]] == [50]
    if rep["crocoddyl"]:  # the bench extra is installed: same problem, same optimum
        c = arm["crocoddyl"]
        assert c["nthreads"] == 1 and c["converged"]
        assert arm["rel_cost_diff"] < 1e-6
        assert abs(p["iterations"] - c["iterations"]) <= 2
        assert arm["ratio"] == pytest.approx(p["time_s"] / c["time_s"])


def test_timings_split_the_solve_time():
    task = bench.ARM_TASKS["talos_arm"].with_horizon(30)
    problem = bench.build_pinddp(task)
    solver = FDDP(problem, max_iter=5)
    res = solver.solve()
    tim = res.timings
    assert tim["n_backward"] >= res.iterations == 5
    assert tim["n_forward"] >= res.iterations
    # the CPU-time split is only checked to be there (speed lives in the benchmark, not in tests)
    assert all(np.isfinite(tim[k]) and tim[k] >= 0 for k in ("calc_diff", "backward", "forward", "other"))


def test_bench_problem_is_the_crocoddyl_problem():
    """The two builders make the same problem: same cost of the same trajectory."""
    oracle = pytest.importorskip("pinddp.bench.oracle")
    if not oracle.available():
        pytest.skip("crocoddyl not importable")
    for name in ("panda", "kinova"):
        task = bench.ARM_TASKS[name].with_horizon(10)
        robot, x0 = bench._robot_and_x0(task)
        p = bench.build_pinddp(task, robot, x0)
        c = bench.build_crocoddyl(task, robot, x0)
        xs, us = p.initial_guess()
        rng = np.random.default_rng(1)
        us = us + rng.standard_normal(us.shape)
        xs = p.rollout(us)
        cost_c, _ = oracle.problem_calc(c, xs, us)
        assert p.calc(p.create_data(), xs, us) == pytest.approx(cost_c, rel=1e-12)


def test_bad_arguments():
    with pytest.raises(SystemExit):
        bench.main(["--only", "nosuchrobot"])
    with pytest.raises(SystemExit):
        bench.main(["--reps", "0"])


def test_phases_script_runs(capsys):
    # scripts/phases.py (the per-phase timings quoted in docs/benchmarks.md), at T = 5
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parent.parent / "scripts" / "phases.py"
    spec = importlib.util.spec_from_file_location("pinddp_phases", path)
    phases = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(phases)
    assert phases.main(["kinova", "--T", "5", "--calls", "10"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert len(rows) == 1 and rows[0][0] == "5"
    times = [float(v) for v in rows[0][4:]]
    assert len(times) == 6 and all(t > 0 for t in times)
