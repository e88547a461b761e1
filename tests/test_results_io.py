"""pinddp.tasks.results: a result saved with its task loads back equal (arrays bit for
bit, strict JSON), warm-starts a solve, and re-renders without solving."""
from __future__ import annotations

import json
import math
import zipfile

import numpy as np
import pytest

from pinddp.errors import InputError
from pinddp.tasks.loader import load_task, solve_task
from pinddp.tasks.results import load_init, load_result, save_result

from test_callbacks import LIMITED, PENDULUM


def _strict_json(text):
    def refuse(const):
        raise AssertionError(f"non-strict JSON constant {const}")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("doc", [PENDULUM, LIMITED], ids=["fddp", "al"])
def test_round_trip(tmp_path, doc):
    task = load_task(doc)
    res = solve_task(task)
    path = save_result(tmp_path / "r.npz", res, task)
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]  # the temporary file was renamed
    with zipfile.ZipFile(path) as z:  # a plain npz: no pickled member
        names = set(z.namelist())
    assert {"xs.npy", "us.npy", "K.npy", "k.npy", "meta.npy"} <= names
    with np.load(path, allow_pickle=False) as z:
        meta = _strict_json(str(z["meta"]))
    assert meta["task_tables"]["robot"] == doc["robot"] and meta["task"] == "pendulum"
    saved = load_result(path)
    r = saved.result
    for name in ("xs", "us"):
        np.testing.assert_array_equal(getattr(r, name), getattr(res, name))
    np.testing.assert_array_equal(r.raw.K, res.raw.K)
    np.testing.assert_array_equal(r.raw.k, res.raw.k)
    for key in ("status", "message", "cost", "iterations", "converged", "solver", "max_gap", "max_violation"):
        assert getattr(r, key) == getattr(res, key), key
    assert r.history == res.history and r.to_json() == res.to_json()
    if doc is LIMITED:
        assert set(r.multipliers) == set(res.multipliers) == {"torque_limits"}
        np.testing.assert_array_equal(r.multipliers["torque_limits"], res.multipliers["torque_limits"])
    # the saved task rebuilds the same problem: the saved trajectory has the saved cost
    problem = saved.task().build_problem()
    assert problem.calc(problem.create_data(), r.xs, r.us) == pytest.approx(res.cost, rel=1e-12)


def test_non_finite_values_are_strict_json(tmp_path):
    res = solve_task(load_task(PENDULUM), max_iter=2)
    res.history[0]["stop"] = math.inf
    res.max_gap = math.nan
    saved = load_result(save_result(tmp_path / "r.npz", res))
    assert saved.result.history[0]["stop"] == math.inf and math.isnan(saved.result.max_gap)
    assert saved.tables is None
    with pytest.raises(InputError, match="saved without its task"):
        saved.task()


def test_warm_start_from_a_converged_solution(tmp_path):
    task = load_task(PENDULUM)
    first = solve_task(task)
    save_result(tmp_path / "r.npz", first, task)
    xs, us = load_init(tmp_path / "r.npz", task)
    again = solve_task(task, xs=xs, us=us)
    assert first.iterations > 3 and again.converged and again.iterations <= 2
    assert again.cost == pytest.approx(first.cost, rel=1e-9)


def test_bad_files_are_one_clear_error(tmp_path):
    task = load_task(PENDULUM)
    np.savez(tmp_path / "wrong.npz", xs=np.zeros((5, 4)), us=np.zeros((4, 2)))
    with pytest.raises(InputError, match=r"expected xs \(T\+1, nx\) = \(41, 4\) and us \(T, nu\) = \(40, 2\)"):
        load_init(tmp_path / "wrong.npz", task)
    with pytest.raises(InputError, match="not a pinddp result file"):
        load_result(tmp_path / "wrong.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(InputError, match="not a readable .npz"):
        load_result(tmp_path / "junk.npz")
    with pytest.raises(InputError, match="not found"):
        load_result(tmp_path / "missing.npz")
