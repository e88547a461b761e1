"""The [[constraint]] task-file tables, parsed into constraint models (`build_constraints`)."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.constraints import ResidualEquality
from ..errors import FrameNotFound, InputError, JointNotFound, TaskError, closest, names_list
from ..multibody.collision import SHAPES, Obstacle
from ..multibody.limits import FrameBox, JointPositionLimits, JointVelocityLimits, TorqueLimits
from ..multibody.obstacles import FrameSpheresObstacle, ObstacleAvoidance
from ..multibody.residuals import FramePlacementResidual, FrameTranslationResidual

__all__ = ["build_constraints", "CONSTRAINT_KINDS"]



# -- task-file tables -------------------------------------------------------------------------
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


def build_constraints(robot, state, dynamics, specs, x0=None) -> tuple[list, list]:
    """Constraint models from [[constraint]] tables (dicts) -> (running, terminal) lists.

    Common keys: kind, name (default: the kind, numbered when repeated), knots = "all" |
    "running" | "terminal" (default "all"; torque limits "running"; terminal_* kinds
    "terminal"). x0: the initial state, for rotation = "initial" (default: robot.q0).
    Errors: TaskError naming the table, the key and what is allowed."""
    running, terminal, used = [], [], {}
    nu = dynamics.nu
    for i, spec in enumerate(specs):
        where = f"[[constraint]] #{i + 1}"
        if not isinstance(spec, dict):
            raise TaskError(f"{where} must be a table, got {type(spec).__name__}")
        kind = spec.get("kind")
        if kind not in CONSTRAINT_KINDS:
            raise TaskError(f"{where}.kind: unknown constraint kind {kind!r}{closest(str(kind), CONSTRAINT_KINDS)}; "
                            f"valid kinds: {names_list(CONSTRAINT_KINDS)}")
        where = f"{where} ({kind})"
        allowed = _COMMON + CONSTRAINT_KINDS[kind]
        for key in spec:
            if key not in allowed:
                raise TaskError(f"{where}: unknown key {key!r}{closest(key, allowed)}; allowed keys: {names_list(allowed)}")
        knots = spec.get("knots", _DEFAULT_KNOTS.get(kind, "all"))
        if knots not in _KNOTS:
            raise TaskError(f"{where}.knots must be one of {names_list(_KNOTS)}, got {knots!r}")
        if kind == "torque_limits" and knots != "running":
            raise TaskError(f"{where}.knots: torque limits act on the controls, which only running knots have; "
                            f"use knots = \"running\", got {knots!r}")
        if kind.startswith("terminal_") and knots != "terminal":
            raise TaskError(f"{where}.knots: {kind} is a terminal equality; knots must be \"terminal\", got {knots!r}")
        name = spec.get("name", kind)
        if not isinstance(name, str) or not name:
            raise TaskError(f"{where}.name must be a non-empty string, got {name!r}")
        used[name] = used.get(name, 0) + 1
        if used[name] > 1:
            name = f"{name}_{used[name]}"
        try:
            make = _maker(kind, spec, robot, state, dynamics, nu, name, where, x0)
        except (TaskError, FrameNotFound):
            raise
        except JointNotFound as exc:
            raise JointNotFound(f"{where}.joints: {exc}") from None
        except InputError as exc:  # a value the constraint model rejected
            raise TaskError(f"{where}: {exc}") from None
        if knots in ("all", "running"):
            running.append(make())
        if knots in ("all", "terminal"):
            terminal.append(make())
    return running, terminal


def _get_vector(spec, key, n, where, allow_inf=False):
    if key not in spec:
        return None
    try:
        a = np.asarray(spec[key], dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TaskError(f"{where}.{key} must be a list of numbers, got {spec[key]!r}") from None
    if n is not None and a.shape != (n,):
        raise TaskError(f"{where}.{key} must have {n} entries, got {a.size}")
    if np.any(np.isnan(a)) or (not allow_inf and not np.all(np.isfinite(a))):
        raise TaskError(f"{where}.{key} must be finite numbers{' (inf allowed)' if allow_inf else ''}, got {spec[key]!r}")
    return a


def _get_number(spec, key, where, default=None, positive=False, nonnegative=False):
    if key not in spec:
        return default
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise TaskError(f"{where}.{key} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise TaskError(f"{where}.{key} must be > 0, got {v!r}")
    if nonnegative and v < 0:
        raise TaskError(f"{where}.{key} must be >= 0, got {v!r}")
    return float(v)


def _frame(robot, spec, where):
    if "frame" not in spec:
        raise TaskError(f"{where}: missing key 'frame'")
    try:
        return robot.frame_id(spec["frame"])
    except FrameNotFound as exc:
        raise FrameNotFound(f"{where}.frame: {exc}") from None


def _string_list(spec, key, where):
    v = spec.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise TaskError(f"{where}.{key} must be a list of names, got {v!r}")
    return v


def _maker(kind, spec, robot, state, dyn, nu, name, where, x0=None):
    model = state.model
    if kind in ("joint_position_limits", "joint_velocity_limits", "torque_limits"):
        n = model.nq if kind == "joint_position_limits" else (model.nv if (kind != "torque_limits" or dyn.kind == "inverse") else nu)
        lo = _get_vector(spec, "lower", n, where, allow_inf=True)
        hi = _get_vector(spec, "upper", n, where, allow_inf=True)
        joints = _string_list(spec, "joints", where)
        if kind == "torque_limits":
            TorqueLimits(state, dyn, lo, hi, joints, name)  # validate now
            return lambda: TorqueLimits(state, dyn, lo, hi, joints, name)
        cls = JointPositionLimits if kind == "joint_position_limits" else JointVelocityLimits
        cls(state, nu, lo, hi, joints, name)  # validate now
        return lambda: cls(state, nu, lo, hi, joints, name)
    if kind == "obstacle":
        shape = spec.get("shape", "sphere")
        if shape not in SHAPES:
            raise TaskError(f"{where}.shape: unknown shape {shape!r}{closest(str(shape), SHAPES)}; valid: {names_list(SHAPES)}")
        need = {"sphere": ("center", "radius"), "box": ("center", "size"), "capsule": ("center", "radius", "length")}[shape]
        for key in need:
            if key not in spec:
                raise TaskError(f"{where}: a {shape} obstacle needs key {key!r} (needs: {', '.join(need)})")
        extra = {"sphere": ("size", "length"), "box": ("radius", "length"), "capsule": ("size",)}[shape]
        for key in extra:
            if key in spec:
                raise TaskError(f"{where}.{key}: not a parameter of a {shape} obstacle (it takes: {', '.join(need)}, rotation, margin)")
        rot = spec.get("rotation")
        if rot is not None:
            try:
                rot = np.asarray(rot, dtype=float)
            except (TypeError, ValueError):
                raise TaskError(f"{where}.rotation must be a 3x3 list of numbers, got {rot!r}") from None
        ob = Obstacle(shape, _get_vector(spec, "center", 3, where), _get_number(spec, "radius", where, positive=True),
                      _get_vector(spec, "size", 3, where), _get_number(spec, "length", where, nonnegative=True), rot)
        margin = _get_number(spec, "margin", where, 0.0)
        if "spheres" in spec:
            if "geometries" in spec:
                raise TaskError(f"{where}: give either 'spheres' (spheres attached to frames) or 'geometries' "
                                "(collision geometry names), not both")
            spheres = _spheres(spec["spheres"], robot, where)
            return lambda: FrameSpheresObstacle(state, nu, spheres, ob, margin, name)
        geoms = _string_list(spec, "geometries", where)
        ObstacleAvoidance(state, nu, robot.collision_model, ob, margin, geoms, name)  # validate now
        return lambda: ObstacleAvoidance(state, nu, robot.collision_model, ob, margin, geoms, name)
    if kind == "frame_box":
        fid = _frame(robot, spec, where)
        lo = _get_vector(spec, "lower", 3, where, allow_inf=True)
        hi = _get_vector(spec, "upper", 3, where, allow_inf=True)
        if lo is None and hi is None:
            raise TaskError(f"{where}: give 'lower' and/or 'upper' (3 numbers each, world frame [m])")
        lo = np.full(3, -np.inf) if lo is None else lo
        hi = np.full(3, np.inf) if hi is None else hi
        FrameBox(state, nu, fid, lo, hi, name)
        return lambda: FrameBox(state, nu, fid, lo, hi, name)
    fid = _frame(robot, spec, where)
    if "translation" not in spec:
        raise TaskError(f"{where}: missing key 'translation' (3 numbers, world frame [m])")
    p = _get_vector(spec, "translation", 3, where)
    if kind == "terminal_frame_translation":
        return lambda: ResidualEquality(FrameTranslationResidual(state, nu, fid, p), name, kind)
    rot = spec.get("rotation", "initial")
    if isinstance(rot, str):
        if rot != "initial":
            raise TaskError(f"{where}.rotation must be \"initial\" or a 3x3 list, got {rot!r}")
        data = model.createData()  # the frame's orientation at x0 (default: the robot's q0)
        pin.framesForwardKinematics(model, data, robot.q0 if x0 is None else np.asarray(x0)[: model.nq])
        rot = data.oMf[fid].rotation.copy()
    else:
        try:
            rot = np.asarray(rot, dtype=float)
        except (TypeError, ValueError):
            raise TaskError(f"{where}.rotation must be \"initial\" or a 3x3 list, got {rot!r}") from None
    FramePlacementResidual(state, nu, fid, p, rot)
    return lambda: ResidualEquality(FramePlacementResidual(state, nu, fid, p, rot), name, kind)


def _spheres(value, robot, where):
    if not isinstance(value, list) or not value:
        raise TaskError(f"{where}.spheres must be a non-empty list of tables {{frame, radius, offset}}")
    out = []
    for k, s in enumerate(value):
        w = f"{where}.spheres[{k}]"
        if not isinstance(s, dict):
            raise TaskError(f"{w} must be a table {{frame = ..., radius = ..., offset = [x, y, z]}}")
        for key in s:
            if key not in ("frame", "radius", "offset"):
                raise TaskError(f"{w}: unknown key {key!r}; allowed keys: frame, radius, offset")
        fid = _frame(robot, s, w)
        r = _get_number(s, "radius", w, 0.0, nonnegative=True)
        off = _get_vector(s, "offset", 3, w)
        out.append((fid, r, np.zeros(3) if off is None else off))
    return out
