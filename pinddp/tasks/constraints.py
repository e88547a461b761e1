"""The [[constraint]] task-file tables, parsed into constraint models (`build_constraints`).

The tables are checked with pinddp.validation (TaskTable, the obstacle schema, the naming
rule shared with the [[cost]] tables); sizes come from the robot, so this runs when the
problem is built (docs/design.md section 2).
"""
from __future__ import annotations

import numpy as np

from ..core.constraints import ResidualEquality
from ..errors import FrameNotFound, InputError, JointNotFound, TaskError
from ..multibody.collision import Obstacle
from ..multibody.limits import FrameBox, JointPositionLimits, JointVelocityLimits, TorqueLimits
from ..multibody.obstacles import FrameSpheresObstacle, ObstacleAvoidance
from ..multibody.residuals import FramePlacementResidual, FrameTranslationResidual
from ..validation import TaskTable, kind_table, table_rotation, unique_name

__all__ = ["build_constraints", "CONSTRAINT_KINDS"]

_COMMON = ("kind", "name", "knots")
CONSTRAINT_KINDS = {
    "joint_position_limits": ("lower", "upper", "joints"),
    "joint_velocity_limits": ("lower", "upper", "joints"),
    "torque_limits": ("lower", "upper", "joints"),
    "obstacle": ("shape", "center", "radius", "size", "length", "rotation", "margin", "geometries", "spheres"),
    "frame_box": ("frame", "lower", "upper"),
    "terminal_frame_translation": ("frame", "translation"),
    "terminal_frame_placement": ("frame", "translation", "rotation"),
}
_KNOTS = ("all", "running", "terminal")
_DEFAULT_KNOTS = {"torque_limits": "running", "terminal_frame_translation": "terminal",
                  "terminal_frame_placement": "terminal"}
_OBSTACLE_KEYS = ("shape", "center", "radius", "size", "length", "rotation")


def build_constraints(robot, state, dynamics, specs, x0=None) -> tuple[list, list]:
    """Constraint models from [[constraint]] tables (dicts) -> (running, terminal) lists.

    Common keys: kind, name (default: the kind, numbered kind_2, ... when repeated; a name
    given twice is an error, as for costs), knots = "all" | "running" | "terminal"
    (default "all"; torque limits "running"; terminal_* kinds "terminal"). x0: the initial
    state, for rotation = "initial" (default: robot.q0).
    Errors: TaskError naming the table, the key and what is allowed."""
    running, terminal, names = [], [], set()
    for i, spec in enumerate(specs):
        t, knots, name = _table(i, spec, names)
        names.add(name)
        try:
            make = _maker(t, robot, state, dynamics, name, x0)
        except (TaskError, FrameNotFound):
            raise
        except JointNotFound as exc:
            raise JointNotFound(f"{t.key('joints')}: {exc}") from None
        except InputError as exc:  # a value the constraint model rejected
            raise TaskError(f"{t.where}: {exc}") from None
        if knots in ("all", "running"):
            running.append(make())
        if knots in ("all", "terminal"):
            terminal.append(make())
    return running, terminal


def _table(i: int, spec, taken) -> tuple[TaskTable, str, str]:
    """(the checked table, its knots, its unique name) of [[constraint]] #i+1."""
    t, kind = kind_table(spec, f"[[constraint]] #{i + 1}", "constraint", CONSTRAINT_KINDS,
                         lambda keys: _COMMON + keys)
    knots = t.string("knots", _DEFAULT_KNOTS.get(kind, "all"), choices=_KNOTS)
    if kind == "torque_limits" and knots != "running":
        raise TaskError(f"{t.key('knots')}: torque limits act on the controls, which only running knots have; "
                        f"use knots = \"running\", got {knots!r}")
    if kind.startswith("terminal_") and knots != "terminal":
        raise TaskError(f"{t.key('knots')}: {kind} is a terminal equality; knots must be \"terminal\", got {knots!r}")
    given = t.string("name")
    if given == "":
        raise TaskError(f"{t.key('name')} must be a non-empty string, got ''")
    return t, knots, unique_name(given, kind, taken, t.where, "constraint")


def _frame(robot, t: TaskTable) -> int:
    name = t.string("frame", required=True)
    try:
        return robot.frame_id(name)
    except FrameNotFound as exc:
        raise FrameNotFound(f"{t.key('frame')}: {exc}") from None


def _maker(t: TaskTable, robot, state, dyn, name, x0=None):
    """A function building the constraint of table t (called once per knot kind); the
    model is built once here too, so that its own checks run now."""
    kind, nu = t.value["kind"], dyn.nu
    if kind in ("joint_position_limits", "joint_velocity_limits", "torque_limits"):
        return _limits(t, state, dyn, name)
    if kind == "obstacle":
        return _obstacle(t, robot, state, nu, name)
    fid = _frame(robot, t)
    if kind == "frame_box":
        lo = t.vector("lower", 3, allow_inf=True)
        hi = t.vector("upper", 3, allow_inf=True)
        if lo is None and hi is None:
            raise TaskError(f"{t.where}: give 'lower' and/or 'upper' (3 numbers each, world frame [m])")
        FrameBox(state, nu, fid, lo, hi, name)
        return lambda: FrameBox(state, nu, fid, lo, hi, name)
    if not t.has("translation"):
        raise TaskError(f"{t.where}: missing key 'translation' (3 numbers, world frame [m])")
    p = t.vector("translation", 3)
    if kind == "terminal_frame_translation":
        return lambda: ResidualEquality(FrameTranslationResidual(state, nu, fid, p), name, kind)
    rot = table_rotation(t.raw("rotation", "initial"), t.key("rotation"))
    if isinstance(rot, str):  # "initial": the frame's orientation at x0 (default: the robot's q0)
        rot = robot.frame_placement(fid, robot.q0 if x0 is None else np.asarray(x0)[: state.nq]).rotation
    FramePlacementResidual(state, nu, fid, p, rot)
    return lambda: ResidualEquality(FramePlacementResidual(state, nu, fid, p, rot), name, kind)


def _limits(t: TaskTable, state, dyn, name):
    kind, model = t.value["kind"], state.model
    if kind == "joint_position_limits":
        n = model.nq
    else:
        n = model.nv if (kind != "torque_limits" or dyn.kind == "inverse") else dyn.nu
    lo = t.vector("lower", n, allow_inf=True)
    hi = t.vector("upper", n, allow_inf=True)
    joints = list(t.strings("joints")) if t.has("joints") else None
    if kind == "torque_limits":
        TorqueLimits(state, dyn, lo, hi, joints, name)
        return lambda: TorqueLimits(state, dyn, lo, hi, joints, name)
    cls = JointPositionLimits if kind == "joint_position_limits" else JointVelocityLimits
    cls(state, dyn.nu, lo, hi, joints, name)
    return lambda: cls(state, dyn.nu, lo, hi, joints, name)


def _obstacle(t: TaskTable, robot, state, nu, name):
    ob = Obstacle.from_dict({k: t.value[k] for k in _OBSTACLE_KEYS if k in t.value}, t.where,
                            error=TaskError, strict=True)
    margin = t.number("margin", 0.0)
    if t.has("spheres"):
        if t.has("geometries"):
            raise TaskError(f"{t.where}: give either 'spheres' (spheres attached to frames) or 'geometries' "
                            "(collision geometry names), not both")
        spheres = _spheres(t.raw("spheres"), robot, t.key("spheres"))
        return lambda: FrameSpheresObstacle(state, nu, spheres, ob, margin, name)
    geoms = list(t.strings("geometries")) if t.has("geometries") else None
    ObstacleAvoidance(state, nu, robot.collision_model, ob, margin, geoms, name)
    return lambda: ObstacleAvoidance(state, nu, robot.collision_model, ob, margin, geoms, name)


def _spheres(value, robot, where):
    if not isinstance(value, list) or not value:
        raise TaskError(f"{where} must be a non-empty list of tables {{frame, radius, offset}}")
    out = []
    for k, s in enumerate(value):
        t = TaskTable(s, f"{where}[{k}]", ("frame", "radius", "offset"))
        offset = t.vector("offset", 3, default=[0.0, 0.0, 0.0])
        out.append((_frame(robot, t), t.number("radius", 0.0, nonnegative=True), offset))
    return out
