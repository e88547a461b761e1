"""The SPEC of a batch (docs/batch.md): a base task, overrides, and a sweep that turns
them into a list of jobs, each a complete task dict (the TOML tables of docs/design.md
section 2) that solves alone.

    base = "panda"                  # a bundled task name or a task file (relative to the spec)
    [set]                           # dotted task keys -> value, for every solve
    "problem.T" = 30
    [sweep]
    kind = "random_targets"         # or "grid" ([sweep.grid]: dotted key -> list), "files"
    n = 20
    seed = 3

Dotted keys walk the task's tables; an array of tables ([[cost]], [[constraint]]) is
entered by 1-based position or by the entry's name (its `name`, else its `kind`, with
_2, _3 ... for repeats as the loader names costs): "cost.1.weight", "cost.state.weight".
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import pathlib
import tomllib

import numpy as np

from ..errors import InputError, TaskError, closest, names_list
from ..tasks import load_task
from ..tasks.catalogue import bundled_tasks
from ..validation import TaskTable, type_name
from .targets import frame_pose, random_configuration

__all__ = ["Job", "BatchSpec", "load_spec", "set_path", "flatten", "SWEEP_KINDS"]

_TOP_KEYS = ("base", "name", "description", "set", "sweep")
SWEEP_KINDS = {
    "random_targets": ("n", "seed", "frame"),
    "grid": ("grid",),
    "files": ("files",),
}
_FRAME_COSTS = ("frame_placement", "frame_translation")


@dataclasses.dataclass(frozen=True)
class Job:
    """One solve: `id` (its row in index.jsonl), `task` (a task dict, picklable, the
    whole input of the solve) and `params` (what the sweep set, JSON-able)."""

    id: str
    task: dict
    params: dict


@dataclasses.dataclass
class BatchSpec:
    """A validated spec: `jobs` in order; `digest` identifies the jobs (resume checks it)."""

    name: str
    source: str
    kind: str
    jobs: list
    description: str = ""

    @property
    def digest(self) -> str:
        text = json.dumps([[j.id, j.task] for j in self.jobs], sort_keys=True, allow_nan=True)
        return hashlib.sha256(text.encode()).hexdigest()


# -- dotted keys ----------------------------------------------------------------------------
def flatten(table: dict, where: str, prefix: str = "") -> dict:
    """{"problem": {"T": 3}, "cost.1.weight": 2} -> {"problem.T": 3, "cost.1.weight": 2}
    (TOML's bare dotted keys make nested tables; quoted ones stay dotted strings)."""
    if not isinstance(table, dict):
        raise TaskError(f"{where} must be a table of dotted task keys, got {type_name(table)}")
    out = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, where, full + "."))
        else:
            out[full] = value
    return out


def _entry_names(items: list) -> list:
    """The names of an array of tables' entries: `name`, else `kind` with _2, _3 for repeats."""
    names, seen = [], set()
    for item in items:
        name = item.get("name") if isinstance(item.get("name"), str) else None
        if name is None:
            base = str(item.get("kind", "entry"))
            name, k = base, 2
            while name in seen:
                name, k = f"{base}_{k}", k + 1
        seen.add(name)
        names.append(name)
    return names


def _enter(node, segment: str, walked: str, where: str):
    """The child `segment` of `node` (the value at dotted key `walked`: a table, or an
    array of tables entered by position / name)."""
    if isinstance(node, dict):
        return node.setdefault(segment, {})
    if isinstance(node, list) and all(isinstance(x, dict) for x in node):
        names = _entry_names(node)
        if segment.isdigit() and 1 <= int(segment) <= len(node):
            return node[int(segment) - 1]
        if segment in names:
            return node[names.index(segment)]
        raise TaskError(f"{where}: the task has no [[{walked}]] entry {segment!r}{closest(segment, names)}; "
                        f"give a position 1..{len(node)} or a name: {names_list(names)}")
    raise TaskError(f"{where}: {walked!r} is {type_name(node)}, not a table: cannot set {segment!r} inside it")


def set_path(doc: dict, dotted: str, value, where: str) -> None:
    """Set doc[a][b]... = value for dotted = "a.b...", creating missing tables."""
    parts = dotted.split(".")
    if not dotted or any(not p for p in parts):
        raise TaskError(f"{where}: {dotted!r} is not a dotted task key (e.g. \"problem.T\")")
    node = doc
    for i, part in enumerate(parts[:-1]):
        node = _enter(node, part, ".".join(parts[:i]), where)
    if isinstance(node, list):
        raise TaskError(f"{where}: {dotted!r} ends at an entry of an array of tables; name a key inside it")
    if not isinstance(node, dict):
        raise TaskError(f"{where}: {'.'.join(parts[:-1])!r} is {type_name(node)}, not a table")
    node[parts[-1]] = copy.deepcopy(value)


# -- reading ----------------------------------------------------------------------------------
def _read_toml(path: pathlib.Path, what: str) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path.name}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise TaskError(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None


def _task_doc(ref, where: str, folder: pathlib.Path) -> tuple[dict, str]:
    """(task dict, stem) of a bundled task name or a task file path (relative to `folder`);
    a relative [robot].urdf becomes absolute, so that the dict solves from anywhere."""
    if not isinstance(ref, str) or not ref:
        raise TaskError(f"{where} must be a bundled task name or a task file path, got {type_name(ref)} {ref!r}")
    bundled = bundled_tasks()
    path = pathlib.Path(ref).expanduser()
    path = path if path.is_absolute() else folder / path
    if path.is_file():
        doc = _read_toml(path, "task file")
    elif ref in bundled:
        path = bundled[ref]
        doc = _read_toml(path, "task file")
    elif ref.endswith(".toml") or "/" in ref:
        raise TaskError(f"{where}: task file not found: {str(path)!r}")
    else:
        raise TaskError(f"{where}: unknown task {ref!r}{closest(ref, bundled)}; give a task file "
                        f"or a bundled name: {names_list(bundled, limit=100)}")
    robot = doc.get("robot")
    if isinstance(robot, dict) and isinstance(robot.get("urdf"), str):
        urdf = pathlib.Path(robot["urdf"]).expanduser()
        if not urdf.is_absolute():
            robot["urdf"] = str((path.resolve().parent / urdf).resolve())
    return doc, path.stem


def _read_spec(spec) -> tuple[dict, str, pathlib.Path]:
    if isinstance(spec, dict):
        return copy.deepcopy(spec), "spec", pathlib.Path.cwd()
    if isinstance(spec, (str, pathlib.Path)):
        path = pathlib.Path(spec).expanduser()
        if not path.is_file():
            raise TaskError(f"batch spec not found: {str(spec)!r} (a TOML file, docs/batch.md)")
        return _read_toml(path, "batch spec"), path.name, path.resolve().parent
    raise TaskError(f"a batch spec is a TOML file path or a dict, got {type(spec).__name__}")


# -- the sweeps -------------------------------------------------------------------------------
def _apply(doc: dict, values: dict, where: str) -> dict:
    out = copy.deepcopy(doc)
    for key, value in values.items():
        set_path(out, key, value, f"{where} {key!r}")
    return out


def _grid_jobs(sweep: TaskTable, base, overrides: dict, src: str, folder) -> list:
    where = sweep.key("grid")
    axes = flatten(sweep.raw("grid", required=True), where)
    if not axes:
        raise TaskError(f"{where} is empty; give dotted task keys -> lists, e.g. \"problem.T\" = [20, 40]")
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise TaskError(f"{where}.{key} must be a non-empty list of values, got {type_name(values)} {values!r}")
    if "base" not in axes and base is None:
        raise TaskError(f"{src}: missing key 'base' (a bundled task name or a task file), or a grid over \"base\"")
    jobs, read = [], {}
    for point in itertools.product(*axes.values()):
        params = dict(zip(axes, point))
        ref = params.get("base", base)
        if not isinstance(ref, str) or ref not in read:
            read[ref] = _task_doc(ref, f"{where}.base" if "base" in axes else f"{src}: base", folder)
        doc, stem = read[ref]
        doc = _apply(_apply(doc, overrides, f"{src}: [set]"),
                     {k: v for k, v in params.items() if k != "base"}, where)
        jobs.append((stem, doc, params))
    return jobs


def _files_jobs(sweep: TaskTable, base, overrides: dict, src: str, folder) -> list:
    if base is not None:
        raise TaskError(f"{src}: base is not used with [sweep] kind = \"files\" (each file is a whole task); remove it")
    files = sweep.strings("files", default=None) if sweep.has("files") else None
    if not files:
        raise TaskError(f"{sweep.key('files')}: give a non-empty list of task files or bundled task names")
    jobs = []
    for k, ref in enumerate(files):
        doc, stem = _task_doc(ref, f"{sweep.key('files')}[{k + 1}]", folder)
        jobs.append((stem, _apply(doc, overrides, f"{src}: [set]"), {"file": ref}))
    return jobs


def _target_cost(doc: dict, where: str) -> dict:
    for cost in doc.get("cost", []) if isinstance(doc.get("cost"), list) else []:
        if isinstance(cost, dict) and cost.get("kind") in _FRAME_COSTS:
            return cost
    raise TaskError(f"{where}: random targets need a frame cost in the base task (kind "
                    f"{' or '.join(_FRAME_COSTS)}), and it has none")


def _random_jobs(sweep: TaskTable, base, overrides: dict, src: str, folder) -> list:
    n = sweep.integer("n", required=True, minimum=1)
    seed = sweep.integer("seed", required=True, minimum=0)
    if base is None:
        raise TaskError(f"{src}: missing key 'base' (a bundled task name or a task file)")
    doc, stem = _task_doc(base, f"{src}: base", folder)
    doc = _apply(doc, overrides, f"{src}: [set]")
    cost = _target_cost(doc, sweep.where)
    frame = sweep.string("frame", cost.get("frame"))
    robot = load_task(_check_task(doc, f"{src}: the base task")).robot
    try:
        fid = robot.frame_id(frame)
    except InputError as exc:
        raise type(exc)(f"{sweep.key('frame')}: {exc}") from None
    rng = np.random.default_rng(seed)
    jobs = []
    for i in range(n):
        q = random_configuration(robot.model, rng)
        translation, rotation = frame_pose(robot.model, fid, q)
        task = copy.deepcopy(doc)
        target = _target_cost(task, sweep.where)
        target["frame"], target["translation"] = frame, translation
        if target["kind"] == "frame_placement":
            target["rotation"] = rotation
        jobs.append((stem, task, {"index": i, "q_target": [float(v) for v in q], "translation": translation}))
    return jobs


_SWEEPS = {"random_targets": _random_jobs, "grid": _grid_jobs, "files": _files_jobs}


def _check_task(doc: dict, where: str) -> dict:
    """`doc` if the loader accepts it (the task file format's own checks), else TaskError."""
    try:
        load_task(doc, validate=False)
    except InputError as exc:
        text = str(exc)
        text = text[len("task: "):] if text.startswith("task: ") else text
        raise type(exc)(f"{where}: {text}") from None
    return doc


def load_spec(spec) -> BatchSpec:
    """A BatchSpec from a TOML file path or a dict (docs/batch.md); TaskError (a one-line
    message naming the spec, the key and what is allowed) when anything is wrong."""
    if isinstance(spec, BatchSpec):
        return spec
    doc, src, folder = _read_spec(spec)
    top = TaskTable(doc, src, _TOP_KEYS)
    s = TaskTable(top.raw("sweep", required=True), f"{src}: [sweep]", ("kind",) + tuple(
        k for keys in SWEEP_KINDS.values() for k in keys))
    kind = s.string("kind", required=True, choices=tuple(SWEEP_KINDS))
    allowed = ("kind",) + SWEEP_KINDS[kind]
    TaskTable(doc["sweep"], f"{src}: [sweep] (kind = {kind!r})", allowed)  # the kind's own keys only
    s = TaskTable(doc["sweep"], f"{src}: [sweep]", allowed)
    overrides = flatten(top.raw("set", {}), f"{src}: [set]")
    base = top.raw("base")
    made = _SWEEPS[kind](s, base, overrides, src, folder)
    name = top.string("name")
    jobs = []
    for i, (stem, task, params) in enumerate(made):
        job_id = f"{i:05d}"
        task["name"] = f"{name or stem}-{job_id}"  # the task's own name in its file and result
        jobs.append(Job(job_id, _check_task(task, f"{src}: solve {job_id}"), params))
    if kind != "random_targets":  # (its base task was built to draw the targets)
        _validate_robots(jobs, src)
    return BatchSpec(name or pathlib.Path(src).stem, src, kind, jobs, top.string("description", ""))


def _validate_robots(jobs: list, src: str) -> None:
    """Build the first task of each distinct [robot] once, so that unknown frames, joints
    and configurations are spec errors rather than a batch of error rows."""
    seen = set()
    for job in jobs:
        key = json.dumps(job.task.get("robot"), sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        try:
            load_task(job.task, validate=True)
        except InputError as exc:
            text = str(exc)
            text = text[len("task: "):] if text.startswith("task: ") else text
            raise type(exc)(f"{src}: solve {job.id}: {text}") from None
