"""Ctrl-C (SIGINT / KeyboardInterrupt) loses nothing: `pinddp solve` run as a subprocess and
interrupted once its first iteration lines are out writes every output asked for with the
best iterate (status "interrupted") and exits 130 without a traceback; the solvers, the AL,
MPC and a batch stop with what they have (docs/design.md section 3)."""
from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time
import tomllib

import numpy as np
import pytest

from pinddp.batch.toml import dumps
from pinddp.control.mpc import MPC
from pinddp.solvers import SOLVERS
from pinddp.tasks.loader import load_task, solve_task
from pinddp.tasks.results import load_result

from test_callbacks import LIMITED, PENDULUM

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
TIMEOUT = 300


def strict_json(text: str):
    def refuse(const):
        raise AssertionError(f"non-strict JSON constant {const}")
    return json.loads(text, parse_constant=refuse)


def long_task(tmp_path) -> pathlib.Path:
    """The bundled panda_collision task, unconstrained (FDDP alone), with 10x the knots:
    ~50 iterations of ~0.1 s, so a SIGINT sent after the first line arrives well before the end."""
    doc = tomllib.loads((ROOT / "robots" / "panda_collision.toml").read_text())
    doc.pop("constraint", None)
    doc["problem"].update(T=1000, dt=0.001)
    doc["solver"] = {"name": "fddp", "max_iter": 400}
    path = tmp_path / "long.toml"
    path.write_text(dumps(doc))
    return path


def interrupt_after_first_iteration(args, signals: int = 1):
    """Run `pinddp ARGS`, send SIGINT `signals` times once an iteration line is printed;
    (returncode, stdout, stderr)."""
    proc = subprocess.Popen([sys.executable, "-m", "pinddp", *map(str, args)], env=ENV, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    head = []
    try:
        for line in proc.stdout:
            head.append(line)
            if line.split() and line.split()[0].isdigit():  # "    1  2.68e+01 ...": iteration 1 is done
                for _ in range(signals):
                    proc.send_signal(signal.SIGINT)
                break
        out, err = proc.communicate(timeout=TIMEOUT)
    finally:
        proc.kill()
    return proc.returncode, "".join(head) + out, err


def test_sigint_writes_every_output_with_status_interrupted(tmp_path):
    task = long_task(tmp_path)
    json_path, npz, html = tmp_path / "r.json", tmp_path / "r.npz", tmp_path / "r.html"
    rc, out, err = interrupt_after_first_iteration(["solve", task, "--json", json_path, "--save", npz,
                                                    "--html", html])
    assert rc == 130, err
    assert "Traceback" not in err and "stopping after this iteration" in err
    doc = strict_json(json_path.read_text())
    assert doc["status"] == "interrupted" and doc["converged"] is False
    assert 0 < doc["iterations"] < 40 and len(doc["history"]) == doc["iterations"]
    assert f"interrupted after {doc['iterations']} iterations" in out
    saved = load_result(npz)  # the npz loads, with the same iterate and its task
    assert saved.result.status == "interrupted" and saved.result.iterations == doc["iterations"]
    assert saved.result.xs.shape == (1001, 14) and np.isfinite(saved.result.xs).all()
    # the saved trajectory is the iterate the JSON reports: its cost is the reported cost
    problem = saved.task().build_problem()
    assert problem.calc(problem.create_data(), saved.result.xs, saved.result.us) == pytest.approx(
        doc["cost"], rel=1e-10)
    assert doc["cost"] == pytest.approx(doc["history"][-1]["cost"], rel=1e-12)
    assert html.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml", "r.html", "r.json", "r.npz"]  # no temporaries


def test_a_second_sigint_stops_at_once_with_the_last_complete_iterate(tmp_path):
    json_path = tmp_path / "r.json"
    rc, out, err = interrupt_after_first_iteration(["solve", long_task(tmp_path), "--json", json_path], signals=2)
    assert rc == 130, err
    assert "Traceback" not in err
    doc = strict_json(json_path.read_text())
    assert doc["status"] == "interrupted" and doc["iterations"] >= 1
    assert doc["cost"] == pytest.approx(doc["history"][-1]["cost"], rel=1e-12)


class InterruptAt:
    """A callback raising KeyboardInterrupt at iteration `at` (what Ctrl-C does there)."""

    def __init__(self, at: int):
        self.at, self.calls = at, 0

    def __call__(self, solver, record):
        self.calls += 1
        if self.calls == self.at:
            raise KeyboardInterrupt


@pytest.mark.parametrize("name", ["fddp", "ddp"])
def test_a_solver_interrupted_returns_the_iterate_of_its_last_iteration(name):
    task = load_task(PENDULUM)
    full = solve_task(task, solver=name, max_iter=3)  # the reference: three iterations, not interrupted
    res = solve_task(task, solver=name, callbacks=[InterruptAt(3)])
    assert res.status == "interrupted" and not res.converged and res.iterations == 3
    # one code path run twice in one process: equal up to round-off relative to the states' size
    np.testing.assert_allclose(res.xs, full.xs, rtol=0, atol=1e-12 * max(1.0, np.abs(full.xs).max()))
    assert res.cost == pytest.approx(full.cost, rel=1e-12)
    # the solver is usable again: the next solve is the normal one
    problem = task.build_problem()
    solver = SOLVERS[name](problem, callbacks=[InterruptAt(2)])
    assert solver.solve().status == "interrupted"
    solver.callbacks = []
    again = solver.solve()
    reference = SOLVERS[name](task.build_problem()).solve()
    assert again.converged and again.iterations == reference.iterations
    assert again.cost == pytest.approx(reference.cost, rel=1e-12)


def test_an_interrupt_inside_an_iteration_restores_the_iterate_before_it():
    task = load_task(PENDULUM)
    problem = task.build_problem()
    solver = SOLVERS["fddp"](problem)
    two = SOLVERS["fddp"](task.build_problem()).solve(max_iter=2)
    calls = {"n": 0}
    backward = solver.backward

    def backward_then_interrupt(fs, hess):  # Ctrl-C in the third backward pass
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return backward(fs, hess)

    solver.backward = backward_then_interrupt
    res = solver.solve()
    assert res.status == "interrupted" and res.iterations == 2
    np.testing.assert_array_equal(res.xs, two.xs)
    assert res.cost == pytest.approx(two.cost, rel=1e-12) and res.max_gap == two.max_gap


def test_the_augmented_lagrangian_interrupted_keeps_its_best_round():
    res = solve_task(load_task(LIMITED), callbacks=[InterruptAt(4)])
    raw = res.raw
    assert res.status == "interrupted" and raw.al_rounds >= 1 and res.iterations >= 4
    assert np.isfinite(res.xs).all() and np.isfinite(res.cost) and np.isfinite(res.max_violation)
    assert set(raw.multipliers) == {"torque_limits"}


def test_mpc_interrupted_keeps_the_executed_steps():
    problem = load_task(PENDULUM).build_problem()
    mpc = MPC(problem, "fddp", max_iter=3, callbacks=[InterruptAt(8)])
    x = problem.x0.copy()  # the same measured state at every step: the loop is what matters here
    with pytest.raises(KeyboardInterrupt):  # re-raised, so that the control loop stops
        for _ in range(20):
            mpc.solve(x)
    assert 1 <= len(mpc.steps) < 20
    assert mpc.steps[-1].result.status == "interrupted"
    assert all(s.result.status != "interrupted" for s in mpc.steps[:-1])
    assert mpc.policy().u0.shape == (problem.nu,)  # the interrupted solve's best iterate


BATCH_SPEC = """
base = "talos_arm"
[set]
"problem.T" = 150
"solver.max_iter" = 50
[sweep]
kind = "random_targets"
n = 8
seed = 1
"""


def test_a_batch_interrupted_keeps_its_rows_and_lists_the_rest(tmp_path):
    spec, out = tmp_path / "spec.toml", tmp_path / "out"
    spec.write_text(BATCH_SPEC)
    # its own process group, signalled as a terminal's Ctrl-C is: the workers see SIGINT too
    proc = subprocess.Popen([sys.executable, "-m", "pinddp", "batch", str(spec), "--out", str(out),
                             "--workers", "2"], env=ENV, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    index = out / "index.jsonl"
    try:
        while not (index.is_file() and index.read_text().count("\n") >= 1):
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=TIMEOUT)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume finishes them" in err
    rows = [strict_json(line) for line in index.read_text().splitlines()]
    done = {r["id"] for r in rows}
    assert rows and all(r["status"] != "interrupted" for r in rows)
    for r in rows:  # each row names files that exist and load
        with np.load(out / r["trajectory"]) as z:
            assert z["xs"].shape[0] == 151 and np.isfinite(z["xs"]).all()
    meta = strict_json((out / "batch.json").read_text())
    assert meta["interrupted"] is True
    assert sorted(meta["unfinished"]) == sorted({f"{i:05d}" for i in range(8)} - done)
