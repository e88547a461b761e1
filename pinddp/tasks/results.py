"""Results that round-trip: a solve saved with its task, loaded back to re-render or re-solve.

    save_result("reach.npz", result, task)     # result: TaskResult or SolverResult
    saved = load_result("reach.npz")           # SavedResult
    saved.result.xs, saved.result.raw.K        # a TaskResult; raw: the SolverResult
    task = saved.task()                        # the Task rebuilt from the saved TOML tables
    solve_task(task, xs=saved.result.xs, us=saved.result.us)   # warm start

The file is a numpy .npz (np.load(path) reads it, no pickle): arrays `xs` (T+1, nx),
`us` (T, nu), `K` (T, nu, ndx), `k` (T, nu), one `multipliers_NAME` (T+1, nc) per
constraint, and `meta`: one strict-JSON string (no NaN/Infinity: a non-finite float is
null, named in the "nonfinite" member of its object, pinddp.tasks.outputs.strict) holding
`format`, the scalar fields (task, robot, solver, converged, status, iterations, cost,
max_gap, max_violation, solve_time_s, message, stop, al_rounds), `limit_excess` (as in
--json), `history` and `task_tables` (the task's TOML tables, or null). The write is atomic
(pinddp.tasks.outputs.atomic_path): a write cut short leaves the previous file in place.

A task with contacts (a [gait]) adds `forces_FOOT` (T, 3|6) per foot frame: its contact
force [N] (6D: force, torque [N m]; world axes) at the knots where it is in contact, NaN
elsewhere, `impulses_FOOT` (T, 3|6) [N s] likewise at its impulse knots, and the scalar
`max_cone_violation` [N] (pinddp.multibody.contact_forces).
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import zipfile
import zlib

import numpy as np

from ..errors import InputError
from ..solvers.result import SolverResult
from .loader import Task, TaskResult, load_task
from .outputs import atomic_path, dumps_strict, unstrict

__all__ = ["SavedResult", "save_result", "load_result", "load_init", "load_warm_start", "FORMAT"]

FORMAT = "pinddp-result-1"
_SCALARS = ("task", "robot", "solver", "converged", "status", "iterations", "cost", "max_gap",
            "max_violation", "solve_time_s", "message", "stop", "al_rounds", "max_cone_violation",
            "limit_excess")


@dataclasses.dataclass
class SavedResult:
    """What `load_result` read. result: a TaskResult (raw: the SolverResult with K, k);
    tables: the task's TOML tables (None when saved without a task); path: the file."""

    result: TaskResult
    tables: dict | None
    path: str

    def task(self, validate: bool = True) -> Task:
        """The saved task (pinddp.tasks.loader.load_task of its tables)."""
        if self.tables is None:
            raise InputError(f"{self.path}: saved without its task; give the task (e.g. --task TASK)")
        return load_task(self.tables, validate=validate)


def task_tables(task) -> dict:
    """The TOML tables of a task (a Task, a dict, a path or a bundled name), with its name
    and absolute URDF and package_dirs paths, so that they load from anywhere."""
    t = load_task(task, validate=False)
    tables = json.loads(json.dumps(t.tables))  # a deep copy, and a check that it is JSON
    tables["name"] = t.name
    if t.urdf is not None:
        tables["robot"]["urdf"] = str(pathlib.Path(t.urdf).expanduser().resolve())
    if t.package_dirs:
        tables["robot"]["package_dirs"] = [str(pathlib.Path(d).resolve()) for d in t.package_dirs]
    return tables


def _solver_result(result) -> SolverResult | None:
    if isinstance(result, SolverResult):
        return result
    if isinstance(result, TaskResult):
        return result.raw if isinstance(result.raw, SolverResult) else None
    raise InputError(f"result must be a TaskResult or a SolverResult, got {type(result).__name__}")


def save_result(path, result, task=None) -> pathlib.Path:
    """Write `result` (TaskResult or SolverResult) and, if given, its task to the .npz file
    `path` (format: this module's docstring); returns the path."""
    raw = _solver_result(result)
    arrays = {"xs": np.asarray(result.xs, dtype=float), "us": np.asarray(result.us, dtype=float)}
    if raw is not None:
        arrays.update(K=np.asarray(raw.K, dtype=float), k=np.asarray(raw.k, dtype=float))
    for name, lam in dict(result.multipliers or {}).items():
        arrays[f"multipliers_{name}"] = np.asarray(lam, dtype=float)
    arrays.update(getattr(result, "contact_forces", None) or {})  # forces_FOOT, impulses_FOOT
    meta = {key: getattr(result, key, None) for key in _SCALARS}
    if raw is not None:
        meta.update(stop=raw.stop, al_rounds=raw.al_rounds)
    meta.update(format=FORMAT, history=list(result.history),
                task_tables=None if task is None else task_tables(task))
    arrays["meta"] = np.array(dumps_strict(meta))
    out = pathlib.Path(path).expanduser()
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    return out


def load_result(path) -> SavedResult:
    """Read a file written by `save_result`; InputError naming the file when it is not one."""
    arrays, meta = _read(path)
    if meta is None or meta.get("format") != FORMAT:
        raise InputError(f"{path}: not a pinddp result file (no 'meta' member of format {FORMAT!r}); "
                         "it holds " + ", ".join(sorted(arrays)))
    mult = {k[len("multipliers_"):]: v for k, v in arrays.items() if k.startswith("multipliers_")}
    xs, us = arrays["xs"], arrays["us"]
    forces = {k: v for k, v in arrays.items() if k.startswith(("forces_", "impulses_"))}
    raw = SolverResult(
        xs=xs, us=us, K=arrays.get("K", np.zeros((0,))), k=arrays.get("k", np.zeros((0,))),
        cost=float(meta["cost"]), iterations=int(meta["iterations"]), converged=bool(meta["converged"]),
        status=meta["status"], max_gap=float(meta["max_gap"]), stop=math.nan if meta.get("stop") is None else float(meta["stop"]),
        solver=meta["solver"], history=meta["history"], solve_time_s=float(meta["solve_time_s"] or 0.0),
        message=meta.get("message") or "", max_violation=float(meta.get("max_violation") or 0.0),
        multipliers=mult, al_rounds=int(meta.get("al_rounds") or 0))
    result = TaskResult(
        task=meta.get("task") or "", robot=meta.get("robot") or "", solver=raw.solver,
        converged=raw.converged, status=raw.status, iterations=raw.iterations, cost=raw.cost,
        max_gap=raw.max_gap, max_violation=raw.max_violation, solve_time_s=raw.solve_time_s,
        xs=xs, us=us, history=raw.history, multipliers=mult or None, message=raw.message, raw=raw,
        max_cone_violation=meta.get("max_cone_violation"), contact_forces=forces or None,
        limit_excess=meta.get("limit_excess"))
    return SavedResult(result=result, tables=meta.get("task_tables"), path=str(path))


def _read(path):
    """(arrays, meta or None) of an .npz file; InputError when it cannot be read as one."""
    try:
        with np.load(pathlib.Path(path).expanduser(), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError(f"result file not found: {str(path)!r}") from None
    # a truncated or corrupted zip: BadZipFile, EOFError, zlib.error, NotImplementedError (a garbled
    # compression method), none of them an OSError / ValueError
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError) as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    if "xs" not in arrays or "us" not in arrays:
        raise InputError(f"{path}: no 'xs' and 'us' arrays; it holds {', '.join(sorted(arrays)) or 'nothing'}")
    meta = None
    if "meta" in arrays:
        try:
            meta = unstrict(json.loads(str(arrays.pop("meta"))))
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}: its 'meta' member is not valid JSON ({exc})") from None
    return arrays, meta


def load_init(path, task: Task):
    """(xs (T+1, nx), us (T, nu)) of the .npz file `path` (any file with xs and us, e.g.
    `--save`'s) checked against `task` (a warm start, or the task a saved result is drawn
    with): InputError naming the shapes expected and found."""
    return load_warm_start(path, task)[:2]


def load_warm_start(path, task: Task):
    """(xs, us, multipliers) of the .npz file `path`: xs, us as `load_init` checks them;
    multipliers: the AL multipliers {name: (T+1, nc)} (`--save`'s `multipliers_NAME`) of
    the constraints `task` has (a file from another task may name others: those are left
    out), or None; the AL checks their shapes and signs (PenaltyState.set_multipliers)."""
    arrays, _ = _read(path)
    problem = task.build_problem()
    T, nx, nu = problem.T, problem.state.nx, problem.nu
    xs, us = np.asarray(arrays["xs"], dtype=float), np.asarray(arrays["us"], dtype=float)
    if xs.shape != (T + 1, nx) or us.shape != (T, nu):
        raise InputError(f"{path}: xs {xs.shape} and us {us.shape} do not fit task {task.name!r}: "
                         f"expected xs (T+1, nx) = {(T + 1, nx)} and us (T, nu) = {(T, nu)}")
    if not (np.isfinite(xs).all() and np.isfinite(us).all()):
        raise InputError(f"{path}: xs or us has non-finite entries")
    names = {c.name for m in [*problem.running_models, problem.terminal_model] for c in m.constraints}
    multipliers = {k[len("multipliers_"):]: np.asarray(v, dtype=float) for k, v in arrays.items()
                   if k.startswith("multipliers_") and k[len("multipliers_"):].split("@")[0] in names}
    return xs, us, multipliers or None
