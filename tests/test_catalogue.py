"""The bundled task catalogue (robots/*.toml): every task parses, builds and converges; the
fixed-base tasks enforce every URDF limit of their robot (joint positions, velocities,
torques) as hard constraints; and, with those constraints taken out through the Python API,
each fixed-base task reaches the cost Crocoddyl's native FDDP found on the same problem
(robots/_survey.json, written by robots/_survey.py from Crocoddyl 3.2.1).

Solving all 31 fixed-base tasks with their limits takes ~6 min on one core (the table of
robots/README.md): the suite solves a representative subset (SUITE_CONSTRAINED: the judged
panda, continuous joints, selected joints, a 2-dof arm, the UR family, the armature arm);
PINDDP_FULL_CATALOGUE=1 solves them all."""
from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import pathlib
import traceback
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from pinddp.tasks.catalogue import bundled_tasks
from pinddp.tasks.loader import load_task, solve_task

SURVEY = pathlib.Path(__file__).resolve().parents[1] / "robots" / "_survey.json"
FIXED_BASE = tuple(sorted(json.loads(SURVEY.read_text())["crocoddyl_check"])) if SURVEY.is_file() else ()
SUITE_CONSTRAINED = ("panda", "kinova", "bravo7_gripper", "asr_twodof", "ur5", "talos_arm", "z1")
# the humanoid gait tasks (35-50 dof, ~1 min each): PINDDP_FULL_CATALOGUE=1 only (measured converged:
# robots/README.md; tests/test_gait_catalogue.py checks them against Crocoddyl at the guess)
SLOW_GAITS = ("talos_walking", "talos_box_walking", "talos_full_walking", "talos_full_box_walking",
              "simple_humanoid_walking", "simple_humanoid_classical_walking", "icub_reduced_walking",
              "centauro_trotting")  # 45 dof: robots/README.md (the OpenBLAS threads)
LIMIT_KINDS = ("joint_position_limits", "joint_velocity_limits", "torque_limits")
TOL = 1e-6  # the AL's tol_violation [rad, rad/s, N m]


def _summary(name: str, r) -> dict:
    return {"name": name, "converged": r.converged, "status": r.status, "iterations": r.iterations,
            "cost": r.cost, "max_gap": r.max_gap, "max_violation": r.max_violation,
            "excess": {k: v["value"] for k, v in r.limit_excess.items()}}


def _coverage(task) -> dict:
    """{kind: (URDF-limited coordinates, coordinates the task's constraints bound)}, the
    limited ones read from the model's arrays (a limit <= 0 or >= 1e10, or a position
    interval that is empty, is none)."""
    model = task.robot.model
    plain = [i for j in range(1, model.njoints) if model.joints[j].nq == model.joints[j].nv
             for i in range(model.joints[j].idx_q, model.joints[j].idx_q + model.joints[j].nq)]
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    limited = {"joint_position_limits": {i for i in plain if lo[i] < hi[i] and max(abs(lo[i]), abs(hi[i])) < 1e10}}
    for kind, values in (("joint_velocity_limits", model.velocityLimit), ("torque_limits", model.effortLimit)):
        limited[kind] = {i for i, v in enumerate(values) if 0 < v < 1e10}
    problem = task.build_problem()
    bound = {kind: set() for kind in LIMIT_KINDS}
    for c in problem.running_models[0].constraints:
        if c.kind in bound:
            bound[c.kind] |= {int(i) for i in c.rows}
    return {kind: (sorted(limited[kind]), sorted(bound[kind])) for kind in LIMIT_KINDS}


def _solve(job) -> dict:
    name, mode = job
    try:
        task = load_task(name)
        if mode == "coverage":
            return {"name": name, "coverage": _coverage(task)}
        if mode == "unconstrained":  # the problem Crocoddyl solved: same task, no [[constraint]]
            task = dataclasses.replace(task, constraints=[])
        return _summary(name, solve_task(task))
    except Exception:  # reported by name below, with the traceback's last line
        return {"name": name, "converged": False,
                "status": "error: " + traceback.format_exc().strip().splitlines()[-1]}


@pytest.fixture(scope="module")
def results():
    """{mode: {name: summary}}: "bundled" (the task files as they are: the constrained
    subset and every task that is not fixed-base), "unconstrained" (every fixed-base task
    without its limits), "coverage" (every fixed-base task's limits and constraints)."""
    names = list(bundled_tasks())
    full = os.environ.get("PINDDP_FULL_CATALOGUE") == "1"
    constrained = [n for n in names if (n not in FIXED_BASE and n not in SLOW_GAITS) or full
                   or n in SUITE_CONSTRAINED]
    jobs = ([(n, "bundled") for n in constrained] + [(n, "unconstrained") for n in FIXED_BASE]
            + [(n, "coverage") for n in FIXED_BASE])
    workers = max(1, min(len(jobs), os.cpu_count() or 1))
    out = {"bundled": {}, "unconstrained": {}, "coverage": {}}
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        for (name, mode), r in zip(jobs, pool.map(_solve, jobs)):
            out[mode][name] = r
    return out


def test_catalogue_is_not_empty_and_names_are_files():
    tasks = bundled_tasks()
    assert {"panda", "talos_arm", "kinova", "ur5"} <= set(tasks)
    assert set(FIXED_BASE) <= set(tasks) and len(FIXED_BASE) == 31
    for name, path in tasks.items():
        assert path.suffix == ".toml" and path.stem == name and not name.startswith("_")
        assert load_task(path, validate=False).name == name


def test_every_bundled_task_converges(results):
    done = results["bundled"]
    failed = {n: r["status"] for n, r in done.items() if not r["converged"]}
    assert not failed, f"{len(failed)} of {len(done)} bundled tasks did not converge: {failed}"
    for n, r in done.items():
        assert r["max_gap"] <= 1e-12 and r["max_violation"] <= TOL, n  # AL rounds: gaps of round-off (5e-16)
    assert set(SUITE_CONSTRAINED) <= set(done)


def test_fixed_base_tasks_stay_inside_the_urdf_limits(results):
    """The returned trajectories' URDF-limit excess (all coordinates, not only the
    constrained ones) is within the AL tolerance; a kind the URDF does not limit is None."""
    for n, r in results["bundled"].items():
        if n in FIXED_BASE:
            assert all(v is None or v <= TOL for v in r["excess"].values()), (n, r["excess"])


def test_fixed_base_tasks_bound_every_urdf_limit(results):
    """Every coordinate the URDF limits (position, velocity, effort) is bounded by the
    task's constraints; the pendulums' URDFs limit nothing, so they have none."""
    missing = {}
    for n in FIXED_BASE:
        cov = results["coverage"][n]
        assert "coverage" in cov, (n, cov.get("status"))
        for kind, (limited, bound) in cov["coverage"].items():
            if not set(limited) <= set(bound):
                missing[(n, kind)] = sorted(set(limited) - set(bound))
    assert not missing, f"URDF limits without a constraint: {missing}"
    assert all(not any(lim for lim, _ in results["coverage"][n]["coverage"].values())
               for n in FIXED_BASE if n.startswith("double_pendulum"))


def test_unconstrained_costs_match_crocoddyl(results):
    """Same problem (the task without its [[constraint]] tables), same initial guess:
    pinddp's FDDP optimum equals Crocoddyl's."""
    croc = json.loads(SURVEY.read_text())["crocoddyl_check"]
    done = results["unconstrained"]
    failed = {n: r["status"] for n, r in done.items() if not r["converged"]}
    assert not failed, failed
    off = {n: (r["cost"], croc[n]["cost"]) for n, r in done.items()
           if croc[n].get("converged") and abs(r["cost"] - croc[n]["cost"]) > 1e-9 * max(1.0, abs(croc[n]["cost"]))}
    assert sum(bool(croc[n].get("converged")) for n in done) >= len(done) // 2
    assert not off, f"pinddp vs Crocoddyl cost differs: {off}"  # measured: <= 1e-15 relative
    for n, r in done.items():
        assert r["max_gap"] == 0.0 and r["max_violation"] == 0.0, n
