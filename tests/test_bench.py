"""pinddp.bench (arms and gaits sections) in quick mode: it runs, reports the same optimum as
Crocoddyl, and the solver's timing split is reported."""
import json

import numpy as np
import pytest

from pinddp.bench import arms as bench
from pinddp.bench import gaits as gait_bench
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


def test_quick_gait_section(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--quick", "--only", "anymal_trotting", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Gaits" in text and "anymal_trotting" in text and "Arm reaching" not in text
    rep = json.loads(out.read_text())
    assert rep["problems"] == [] and rep["horizon_sweep"] == []
    (row,) = rep["gaits"]
    task = gait_bench.QUICK_GAITS["anymal_trotting"]
    problem, _ = gait_bench.build(task, with_croc=False)
    assert row["name"] == "anymal_trotting" and row["T"] == problem.T and row["impulse_knots"] == 2
    p = row["pinddp"]
    assert p["converged"] and p["iterations"] > 3
    # the phase split is only checked to be there and to add up (no timing assertions)
    split = p["split_s"]
    assert set(split) == {"calc_diff", "backward", "rollout", "calc", "other", "total"}
    assert all(np.isfinite(v) and v >= 0 for k, v in split.items() if k not in ("calc", "other"))
    parts = sum(split[k] for k in ("calc_diff", "backward", "rollout", "calc", "other"))
    assert parts == pytest.approx(split["total"], rel=0.05, abs=0.05 * split["total"])
    if rep["crocoddyl"]:  # the same problem, the same guess: Crocoddyl's optimum
        c = row["crocoddyl"]
        assert c["converged"] and abs(p["iterations"] - c["iterations"]) <= 1
        assert row["rel_cost_diff"] < 1e-9
        assert row["max_dx"] <= 1e-6 * max(1.0, np.abs(problem.x0).max())


def test_gait_guess_is_crocoddyls_quasi_static():
    pytest.importorskip("crocoddyl")
    problem, cproblem = gait_bench.build(gait_bench.QUICK_GAITS["talos_walking"])
    xs, us = problem.initial_guess()
    cus = gait_bench.crocoddyl_controls(problem, us)
    ref = cproblem.quasiStatic(list(xs[:-1]))
    assert [u.size for u in cus] == [m.nu for m in cproblem.runningModels]
    for mine, theirs in zip(cus, ref):
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-9 * max(1.0, np.abs(theirs).max(initial=0.0)))


def test_bad_arguments():
    with pytest.raises(SystemExit):
        bench.main(["--only", "nosuchrobot"])
    with pytest.raises(SystemExit):
        bench.main(["--reps", "0"])
    with pytest.raises(SystemExit):
        bench.main(["--only", "anymal_galloping"])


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
