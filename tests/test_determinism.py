"""Determinism: the same task solved twice gives bit-identical xs and us, in one process
(fresh solvers, and one solver object reused) and across processes (the command line's
--save output against an in-process solve)."""
from __future__ import annotations

import hashlib
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from pinddp.tasks.loader import load_task, solve_task

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = pathlib.Path(__file__).resolve().parent / "data"
TASKS = ["talos_arm", "kinova", str(DATA / "constrained_terminal.toml")]


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("task", TASKS, ids=lambda t: pathlib.Path(t).stem)
def test_same_task_twice_in_process(task):
    a = solve_task(task, max_iter=40)
    b = solve_task(task, max_iter=40)
    assert a.iterations == b.iterations and a.status == b.status
    np.testing.assert_array_equal(a.xs, b.xs)
    np.testing.assert_array_equal(a.us, b.us)
    assert digest(a.xs, a.us) == digest(b.xs, b.us)
    assert a.cost == b.cost  # bit-identical, not approximately: the same code path on the same machine


def test_one_solver_reused_is_deterministic():
    """A solver keeps buffers between solves (Riccati, trial trajectories, regularization):
    none of that state may leak into the next solve."""
    t = load_task("talos_arm")
    problem, solver = t.build(max_iter=30)
    first = solver.solve()
    xs1, us1 = first.xs.copy(), first.us.copy()
    solver.solve(max_iter=3)  # a different solve in between
    again = solver.solve()
    np.testing.assert_array_equal(again.xs, xs1)
    np.testing.assert_array_equal(again.us, us1)
    assert [h["cost"] for h in again.history] == [h["cost"] for h in first.history]


def _cli_save(task: str, out: pathlib.Path, max_iter: int) -> dict:
    proc = subprocess.run([sys.executable, "-m", "pinddp", "solve", task, "--max-iter", str(max_iter),
                           "--quiet", "--save", str(out)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode in (0, 3), proc.stderr
    with np.load(out) as z:
        return {k: z[k] for k in ("xs", "us")}


@pytest.mark.parametrize("task", ["talos_arm", "kinova"])
def test_across_processes(task, tmp_path):
    one = _cli_save(task, tmp_path / "a.npz", 40)
    two = _cli_save(task, tmp_path / "b.npz", 40)
    here = solve_task(task, max_iter=40)
    assert digest(one["xs"], one["us"]) == digest(two["xs"], two["us"])
    assert digest(one["xs"], one["us"]) == digest(here.xs, here.us)
