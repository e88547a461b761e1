"""The [[constraint]] task-file tables, parsed into constraint models (`build_constraints`).

The tables are checked with pinddp.validation (TaskTable, the obstacle schema, the naming
rule shared with the [[cost]] tables); sizes come from the robot, so this runs when the
problem is built (docs/design.md section 2). The contact-force kinds (friction_cone,
wrench_cone) belong to [gait] tasks: `contact_constraints` attaches them to the gait's
contact knots.
"""
from __future__ import annotations

import numpy as np

from ..core.action import ActionModel
from ..core.constraints import ResidualEquality
from ..core.problem import ShootingProblem
from ..errors import FrameNotFound, InputError, JointNotFound, TaskError, closest, names_list
from ..multibody.collision import Obstacle
from ..multibody.contact_forces import DEFAULT_MU, FrictionConeConstraint
from ..multibody.contact_residuals import FrictionConeResidual, ResidualBounds, WrenchConeResidual
from ..multibody.contacts import ContactDynamics
from ..multibody.impulses import ImpulseDynamics
from ..multibody.limits import FrameBox, JointPositionLimits, JointVelocityLimits, TorqueLimits
from ..multibody.obstacles import FrameSpheresObstacle, ObstacleAvoidance
from ..multibody.residuals import FramePlacementResidual, FrameTranslationResidual
from ..validation import TaskTable, kind_table, table_rotation, unique_name

__all__ = ["build_constraints", "contact_constraints", "CONSTRAINT_KINDS", "CONTACT_KINDS"]

_COMMON = ("kind", "name", "knots")
CONSTRAINT_KINDS = {
    "joint_position_limits": ("lower", "upper", "joints"),
    "joint_velocity_limits": ("lower", "upper", "joints"),
    "torque_limits": ("lower", "upper", "joints"),
    "obstacle": ("shape", "center", "radius", "size", "length", "rotation", "margin", "geometries", "spheres"),
    "frame_box": ("frame", "lower", "upper"),
    "terminal_frame_translation": ("frame", "translation"),
    "terminal_frame_placement": ("frame", "translation", "rotation"),
    "friction_cone": ("mu", "nf", "feet"),
    "wrench_cone": ("mu", "box", "nf", "feet"),
}
CONTACT_KINDS = ("friction_cone", "wrench_cone")  # on contact forces: [gait] tasks only
_KNOTS = ("all", "running", "terminal")
_DEFAULT_KNOTS = {"torque_limits": "running", "terminal_frame_translation": "terminal",
                  "terminal_frame_placement": "terminal", "friction_cone": "running", "wrench_cone": "running"}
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
    if kind in CONTACT_KINDS and knots != "running":
        raise TaskError(f"{t.key('knots')}: {kind} constrains contact forces, which only running knots have "
                        f"(the terminal knot has no controls); use knots = \"running\", got {knots!r}")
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
    if kind in CONTACT_KINDS:
        raise TaskError(f"{t.key('kind')}: {kind} constrains contact forces, which only the contact knots of a "
                        f"[gait] task have; this task's dynamics are {dyn.kind!r} (no contacts)")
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
    if robot.geometry_note and not robot.collision_model.ngeoms:  # say why the geometry is missing
        raise TaskError(f"{t.where}: the robot's collision geometry did not load: {robot.geometry_note}")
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


# -- contact-force constraints of a [gait] task ----------------------------------------------
def contact_constraints(problem: ShootingProblem, specs) -> ShootingProblem:
    """The gait `problem` with the [[constraint]] tables `specs` (friction_cone, wrench_cone)
    attached to every contact knot (not impulse knots, not the terminal knot) of the named
    feet: knots sharing a model still share one (its copy with the constraints).

    friction_cone: mu > 0 (default 0.7); feet: foot frames (default all); without nf the
    exact cone (FrictionConeConstraint, 1 row per foot), with nf (even, >= 4) the
    inscribed pyramid of nf facets (inside the exact cone). wrench_cone: mu, box =
    [length, width] of the sole [m] (default [0.1, 0.05], Crocoddyl's biped), nf (default
    4; inscribed): Crocoddyl's WrenchCone on 6D contacts. Errors: TaskError naming the key."""
    makers, names = [], set()
    feet_in_contact = _feet_in_contact(problem)
    for i, spec in enumerate(specs):
        t, _, name = _table(i, spec, names)
        names.add(name)
        if t.value["kind"] not in CONTACT_KINDS:
            raise TaskError(f"{t.key('kind')}: a [gait] task builds its own knots and takes only the "
                            f"contact-force constraints {list(CONTACT_KINDS)}, got {t.value['kind']!r}")
        makers.append(_cone_maker(t, problem, feet_in_contact, name))
    copies, running = {}, []
    for m in problem.running_models:
        if id(m) not in copies:
            extra = [c for make in makers for c in make(m)]
            copies[id(m)] = m if not extra else ActionModel(
                m.dynamics, m.costs, m.dt, m.integrator.name, constraints=[*m.constraints, *extra])
        running.append(copies[id(m)])
    return ShootingProblem(problem.x0, running, problem.terminal_model)


def _contact_knot(m) -> bool:
    return isinstance(m.dynamics, ContactDynamics) and not isinstance(m.dynamics, ImpulseDynamics)


def _feet_in_contact(problem) -> dict:
    """{foot frame name: contact size 3 | 6} of the feet in contact at some running knot."""
    frames = problem.state.model.frames
    return {frames[c.frame_id].name: c.nc for m in problem.running_models if _contact_knot(m)
            for c in m.dynamics.contacts}


def _cone_maker(t: TaskTable, problem, in_contact: dict, name: str):
    """A function: knot model -> the cone constraints of table t on its contacts."""
    kind = t.value["kind"]
    mu = t.number("mu", DEFAULT_MU, positive=True)
    nf = t.integer("nf", 4 if kind == "wrench_cone" else None, minimum=4)
    if nf is not None and nf % 2:
        raise TaskError(f"{t.key('nf')}: the number of cone facets must be even (>= 4), got {nf}")
    box = t.vector("box", 2, default=[0.1, 0.05]) if kind == "wrench_cone" else None
    if box is not None and (box <= 0).any():
        raise TaskError(f"{t.key('box')}: the sole [length, width] must be > 0 [m], got {box.tolist()}")
    feet = t.strings("feet", tuple(in_contact))
    for foot in feet:
        if foot not in in_contact:
            raise TaskError(f"{t.key('feet')}: {foot!r}{closest(foot, in_contact)} is in contact at no knot "
                            f"of this gait; feet in contact: {names_list(in_contact)}")
        if kind == "wrench_cone" and in_contact[foot] != 6:
            raise TaskError(f"{t.key('feet')}: a wrench cone needs a 6D (sole) contact; {foot!r} is a point "
                            "contact: use kind = \"friction_cone\"")
    state, nu, frames = problem.state, problem.nu, problem.state.model.frames

    def build(dyn, contact, label):
        if kind == "wrench_cone":
            res = WrenchConeResidual(state, nu, dyn, contact, mu=mu, box=box, nf=nf, inner=True)
            return ResidualBounds(res, name=label)
        if nf is not None:
            return ResidualBounds(FrictionConeResidual(state, nu, dyn, contact, mu=mu, nf=nf, inner=True),
                                  name=label)
        return FrictionConeConstraint(state, nu, dyn, contact, mu, name=label)

    def make(m):
        if not _contact_knot(m):
            return []
        chosen = [(c.name, frames[c.frame_id].name) for c in m.dynamics.contacts]
        return [build(m.dynamics, c, f"{name}_{foot}") for c, foot in chosen if foot in feet]
    return make
