"""The bundled task catalogue (robots/*.toml): every task parses, builds and converges, and
reaches the cost Crocoddyl's native FDDP found on the same problem (robots/_survey.json,
written by robots/_survey.py from Crocoddyl 3.2.1)."""
from __future__ import annotations

import json
import multiprocessing
import os
import pathlib
import traceback
from concurrent.futures import ProcessPoolExecutor

import pytest

from pinddp.tasks.catalogue import bundled_tasks
from pinddp.tasks.loader import load_task, solve_task

SURVEY = pathlib.Path(__file__).resolve().parents[1] / "robots" / "_survey.json"


def _solve(name: str) -> dict:
    try:
        r = solve_task(name)
        return {"name": name, "converged": r.converged, "status": r.status, "iterations": r.iterations,
                "cost": r.cost, "max_gap": r.max_gap, "max_violation": r.max_violation}
    except Exception:  # reported by name below, with the traceback's last line
        return {"name": name, "converged": False, "status": "error: " + traceback.format_exc().strip().splitlines()[-1]}


@pytest.fixture(scope="module")
def results():
    names = list(bundled_tasks())
    workers = max(1, min(len(names), os.cpu_count() or 1))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        return {r["name"]: r for r in pool.map(_solve, names)}


def test_catalogue_is_not_empty_and_names_are_files():
    tasks = bundled_tasks()
    assert {"panda", "talos_arm", "kinova", "ur5"} <= set(tasks)
    for name, path in tasks.items():
        assert path.suffix == ".toml" and path.stem == name and not name.startswith("_")
        assert load_task(path, validate=False).name == name


def test_every_bundled_task_converges(results):
    failed = {n: r["status"] for n, r in results.items() if not r["converged"]}
    assert not failed, f"{len(failed)} of {len(results)} bundled tasks did not converge: {failed}"
    for n, r in results.items():
        assert r["max_gap"] == 0.0 and r["max_violation"] == 0.0, n


def test_costs_match_crocoddyl(results):
    """Same problem, same initial guess: pinddp's FDDP optimum equals Crocoddyl's."""
    if not SURVEY.is_file():
        pytest.skip("robots/_survey.json (the Crocoddyl check) is not in this tree")
    croc = json.loads(SURVEY.read_text()).get("crocoddyl_check", {})
    compared, off = 0, {}
    for n, r in results.items():
        ref = croc.get(n)
        if not (ref and ref.get("converged") and r["converged"]):
            continue
        compared += 1
        if abs(r["cost"] - ref["cost"]) > 1e-9 * max(1.0, abs(ref["cost"])):  # measured: <= 1e-15
            off[n] = (r["cost"], ref["cost"])
    assert compared >= len(results) // 2, f"only {compared} tasks have a Crocoddyl reference"
    assert not off, f"pinddp vs Crocoddyl cost differs: {off}"
