"""The task-file schema (docs/design.md section 2): a TOML document (or a dict) checked table
by table into the validated fields of a `pinddp.tasks.loader.Task`.

Only the structure is checked here (keys, types, lengths, finiteness, signs, choices);
the names the robot must know (frames, joints, reference configurations) and the
[[constraint]] tables' sizes are checked when the loader builds the problem. Errors are
TaskError, each message starting with where the problem is (`panda.toml: [[cost]] #2 ...`).
"""
from __future__ import annotations

import dataclasses
import pathlib

from ..errors import InputError, TaskError, closest, names_list
from ..solvers import SOLVERS
from ..solvers.al import ALOptions
from ..validation import TaskTable, table_rotation, table_vector, type_name, unique_name
from .gaits import gait_horizon, parse_gait
from .initial_guess import GUESSES

__all__ = ["CostSpec", "parse_task", "COST_KINDS", "DYNAMICS", "TASK_INTEGRATORS"]

DYNAMICS = ("forward", "inverse")
# cost kind -> (keys besides kind/name/weight/terminal_weight, required ones)
COST_KINDS = {
    "frame_placement": (("frame", "translation", "rotation"), ("frame", "translation")),
    "frame_translation": (("frame", "translation"), ("frame", "translation")),
    "frame_rotation": (("frame", "rotation"), ("frame",)),
    "frame_velocity": (("frame", "velocity"), ("frame",)),
    "state": (("reference",), ()),
    "control": (("reference",), ()),
    "control_gravity": ((), ()),
}
_COMMON_COST_KEYS = ("kind", "name", "weight", "terminal_weight")
_TOP_KEYS = ("name", "description", "robot", "problem", "cost", "constraint", "solver", "gait", "phase")
_ROBOT_KEYS = ("model", "urdf", "package_dirs", "locked_joints", "q0")
_PROBLEM_KEYS = ("T", "dt", "integrator", "dynamics")
# of pinddp.core.integrators.INTEGRATORS: "impulse" is a gait's impact knot (controls ignored,
# the dynamics' output taken as a velocity jump), not a time step
TASK_INTEGRATORS = ("euler", "rk4")
_SOLVER_KEYS = ("name", "max_iter", "second_order", "th_stop", "al", "initial_guess")


@dataclasses.dataclass
class CostSpec:
    """One [[cost]] table, validated. params: the kind's own keys (arrays, 'initial')."""

    kind: str
    name: str
    weight: float
    terminal_weight: float
    params: dict
    where: str


def parse_task(doc: dict, src: str, name: str, base: pathlib.Path | None) -> dict:
    """The validated fields of a Task (keyword arguments of pinddp.tasks.loader.Task) from
    the document `doc` read from `src` (a file name, for messages); name: the default task
    name; base: the folder a relative URDF path is relative to (None: the working folder)."""
    top = TaskTable(doc, src, _TOP_KEYS)
    if top.has("gait"):
        return _gait_task(top, doc, src, name, base)
    if top.has("phase"):
        raise TaskError(f"{src}: [[phase]] tables need a [gait] table with kind = \"phases\"")
    for section in ("robot", "problem"):
        if not top.has(section):
            raise TaskError(f"{src}: missing table [{section}]")
    fields = _robot(TaskTable(doc["robot"], f"{src}: [robot]", _ROBOT_KEYS), src, base)
    p = TaskTable(doc["problem"], f"{src}: [problem]", _PROBLEM_KEYS)
    fields.update(T=p.integer("T", required=True, minimum=1), dt=p.number("dt", required=True, positive=True),
                  integrator=p.string("integrator", "euler", choices=TASK_INTEGRATORS),
                  dynamics=p.string("dynamics", "forward", choices=DYNAMICS))
    fields["costs"] = _costs(top.raw("cost", []), src)
    fields["constraints"] = _constraint_tables(top.raw("constraint", []), src)
    fields.update(_solver(TaskTable(top.raw("solver", {}), f"{src}: [solver]", _SOLVER_KEYS),
                          bool(fields["constraints"])))
    fields.update(name=top.string("name", name), source=src, description=top.string("description", ""))
    return fields


def _gait_task(top: TaskTable, doc: dict, src: str, name: str, base: pathlib.Path | None) -> dict:
    """A [gait] task (pinddp.tasks.gaits): the gait builds the knots and costs itself;
    [[constraint]] tables: its contact-force constraints (pinddp.tasks.constraints)."""
    extra = [k for k in ("problem", "cost") if top.has(k)]
    if extra:
        raise TaskError(f"{src}: a [gait] task builds its own knots and costs; remove {names_list(extra)}")
    if not top.has("robot"):
        raise TaskError(f"{src}: missing table [robot]")
    fields = _robot(TaskTable(doc["robot"], f"{src}: [robot]", _ROBOT_KEYS), src, base)
    gait = parse_gait(doc["gait"], src, top.raw("phase"))
    fields.update(T=gait_horizon(gait), dt=gait.dt, integrator="euler", dynamics="contact", costs=[],
                  constraints=_constraint_tables(top.raw("constraint", []), src), gait=gait)
    fields.update(_solver(TaskTable(top.raw("solver", {}), f"{src}: [solver]", _SOLVER_KEYS),
                          bool(fields["constraints"])))
    fields.update(name=top.string("name", name), source=src, description=top.string("description", ""))
    return fields


def _robot(r: TaskTable, src: str, base: pathlib.Path | None) -> dict:
    model, urdf = r.string("model"), r.string("urdf")
    if (model is None) == (urdf is None):
        raise TaskError(f"{src}: [robot] needs exactly one of 'model' (an example-robot-data name) "
                        "or 'urdf' (a path to a URDF file)")
    if urdf is not None and base is not None and not pathlib.Path(urdf).expanduser().is_absolute():
        urdf = str(base / urdf)  # relative to the task file
    q0 = r.raw("q0", "default")
    if not isinstance(q0, str):
        q0 = table_vector(q0, r.key("q0"))
    return {"model": model, "urdf": urdf, "package_dirs": _package_dirs(r, base),
            "locked_joints": r.strings("locked_joints"), "q0": q0}


def _package_dirs(r: TaskTable, base: pathlib.Path | None) -> tuple:
    """[robot].package_dirs: existing folders (relative to the task file) holding the
    packages the URDF's package://NAME/... paths name."""
    dirs = []
    for d in r.strings("package_dirs"):
        path = pathlib.Path(d).expanduser()
        if base is not None and not path.is_absolute():
            path = base / path
        if not path.is_dir():
            raise TaskError(f"{r.key('package_dirs')}: {d!r} is not a folder ({str(path)!r} does not exist)")
        dirs.append(str(path))
    return tuple(dirs)


def _costs(tables, src: str) -> list[CostSpec]:
    if not isinstance(tables, list):
        raise TaskError(f"{src}: 'cost' must be an array of tables ([[cost]]), got {type_name(tables)}")
    if not tables:
        raise TaskError(f"{src}: the task has no [[cost]] table; kinds: {names_list(COST_KINDS)}")
    costs, names = [], set()
    for i, table in enumerate(tables):
        cost = _cost(i, table, src, names)
        names.add(cost.name)
        costs.append(cost)
    if all(c.weight == 0 and c.terminal_weight == 0 for c in costs):
        raise TaskError(f"{src}: every [[cost]] has weight = terminal_weight = 0: nothing to minimize")
    return costs


def _cost(i: int, value, src: str, taken) -> CostSpec:
    """[[cost]] #i+1; its name is unique among `taken` (unnamed costs are numbered)."""
    where = f"{src}: [[cost]] #{i + 1}"
    if not isinstance(value, dict):
        raise TaskError(f"{where} must be a table, got {type_name(value)}")
    kind = value.get("kind")
    if kind is None:
        raise TaskError(f"{where}: missing key 'kind'; valid kinds: {names_list(COST_KINDS)}")
    if not isinstance(kind, str) or kind not in COST_KINDS:
        raise TaskError(f"{where}.kind: unknown cost kind {kind!r}{closest(kind, COST_KINDS)}; "
                        f"valid kinds: {names_list(COST_KINDS)}")
    where = f"{src}: [[cost]] #{i + 1} ({kind})"
    own, required = COST_KINDS[kind]
    t = TaskTable(value, where, _COMMON_COST_KEYS + own)
    name = unique_name(t.string("name"), kind, taken, where, "cost")
    weight = t.number("weight", 0.0, nonnegative=True)
    tweight = t.number("terminal_weight", 0.0, nonnegative=True)
    for key in required:
        t.raw(key, required=True)
    params: dict = {}
    if "frame" in own:
        params["frame"] = t.string("frame", required=True)
    if t.has("translation"):
        params["translation"] = t.vector("translation", 3)
    if t.has("rotation"):
        params["rotation"] = table_rotation(t.raw("rotation"), t.key("rotation"))
    if t.has("velocity"):
        params["velocity"] = t.vector("velocity", 6)
    if t.has("reference"):
        params["reference"] = t.vector("reference")
    if kind in ("control", "control_gravity") and tweight > 0:
        raise TaskError(f"{where}.terminal_weight: a {kind} cost depends on the control, which the "
                        "terminal knot does not have; use weight only")
    return CostSpec(kind, name, weight, tweight, params, where)


def _constraint_tables(tables, src: str) -> list[dict]:
    """The [[constraint]] tables as dicts; pinddp.tasks.constraints checks their keys and
    values against the robot when the problem is built."""
    if not isinstance(tables, list) or not all(isinstance(c, dict) for c in tables):
        raise TaskError(f"{src}: 'constraint' must be an array of tables ([[constraint]])")
    for i, c in enumerate(tables):
        if not isinstance(c.get("kind"), str):
            raise TaskError(f"{src}: [[constraint]] #{i + 1}: missing or non-string key 'kind'")
    return [dict(c) for c in tables]


def _solver(s: TaskTable, constrained: bool) -> dict:
    solver = s.string("name", "fddp", choices=tuple(SOLVERS))
    second_order = s.boolean("second_order", False)
    if second_order and solver != "ddp":
        raise TaskError(f"{s.key('second_order')}: only the ddp solver has second-order terms "
                        f"(name = {solver!r}); set name = \"ddp\" or remove second_order")
    return {"solver": solver, "max_iter": s.integer("max_iter", 100, minimum=0), "second_order": second_order,
            "th_stop": s.number("th_stop", None, positive=True),
            "initial_guess": s.string("initial_guess", "static", choices=GUESSES),
            "al_options": _al_options(s.raw("al"), s.key("al"), constrained) if s.has("al") else {}}


def _al_options(value, where: str, constrained: bool) -> dict:
    """[solver.al]: options of the Augmented Lagrangian loop (pinddp.solvers.al.ALOptions fields)."""
    if not constrained:
        raise TaskError(f"{where}: Augmented Lagrangian options need [[constraint]] tables, and the task has none")
    fields = {f.name: f.default for f in dataclasses.fields(ALOptions)}
    t = TaskTable(value, where, tuple(fields))
    out = {}
    for key, default in fields.items():
        if not t.has(key):
            continue
        if isinstance(default, int) and not isinstance(default, bool):
            out[key] = t.integer(key, minimum=1)
        else:
            out[key] = t.number(key, positive=True)
    try:
        ALOptions(**out).validate()
    except InputError as exc:
        raise TaskError(f"{where}: {exc}") from None
    return out
