"""The [gait] table of a task file: a legged-robot gait built by pinddp.multibody.gaits
(Crocoddyl 3.2.1's quadruped and biped gait generators) instead of [problem] and [[cost]].

    [robot]
    model = "anymal"
    q0 = "standing"            # the initial posture (a reference configuration or nq numbers)
    [gait]
    kind = "trotting"          # walking | trotting | pacing | bounding | jumping | biped_walking | biped_jumping
    feet = ["LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"]   # quadrupeds LF RF LH RH; bipeds [right, left]
    dt = 0.01                  # [s]
    step_length = 0.15         # [m]  steps: step_length, step_height, step_knots, support_knots
    step_height = 0.1          # [m]
    step_knots = 25
    support_knots = 2
    # jumping: jump_height [m], jump_length = [x, y, z] [m], ground_knots, flying_knots
    # optional: reference (the posture the state regularization pulls to; default
    # "standing" for quadrupeds, "half_sitting" for bipeds), first_step (default true:
    # halve the first steps, as Crocoddyl's generators do on their first call)

kind = "phases": a contact sequence written by hand in [[phase]] tables (pinddp.tasks.phases).
`next_gait` builds the gait again from another state (chaining solves, first_step off).

The structure is checked by `parse_gait`; the robot-dependent checks (a floating base, the
foot frames, the reference configuration) by `build_gait`, with TaskError /
FrameNotFound messages that start with where the problem is.
"""
from __future__ import annotations

import dataclasses
import re

import pinocchio as pin

from ..core.problem import ShootingProblem
from ..errors import FrameNotFound, InputError, TaskError, closest, names_list
from ..multibody.gaits import BipedGait, QuadrupedGait, phases_horizon
from ..multibody.robots import Robot
from ..multibody.state import FREE_FLYER, StateMultibody, root_joint
from ..validation import TaskTable, kind_table, table_vector
from .phases import PHASE_GAIT_KEYS, PHASES, parse_phases, phase_builder

__all__ = ["GAIT_KINDS", "GaitSpec", "parse_gait", "gait_horizon", "build_gait", "next_gait", "foot_frames"]

_STEP = ("step_length", "step_height", "step_knots", "support_knots")
_JUMP = ("jump_height", "jump_length", "ground_knots", "flying_knots")
# kind -> (builder class, its method, the kind's keys, whether first_step applies)
GAIT_KINDS = {
    "walking": (QuadrupedGait, "walking", _STEP, True),
    "trotting": (QuadrupedGait, "trotting", _STEP, True),
    "pacing": (QuadrupedGait, "pacing", _STEP, True),
    "bounding": (QuadrupedGait, "bounding", _STEP, False),
    "jumping": (QuadrupedGait, "jumping", _JUMP, False),
    "biped_walking": (BipedGait, "walking", _STEP, True),
    "biped_jumping": (BipedGait, "jumping", _JUMP, False),
}
_COMMON = ("kind", "feet", "dt", "reference", "first_step")
_KNOTS = ("step_knots", "support_knots", "ground_knots", "flying_knots")
_FOOT_LIKE = re.compile(r"foot|feet|sole|ankle|toe|contact", re.I)


@dataclasses.dataclass(frozen=True)
class GaitSpec:
    """A validated [gait] table: kind, feet (frame names), dt [s], params (the kind's keys;
    kind "phases": {"phases": the Phases}), reference (posture name or None: the builder's
    default), first_step, where (for messages)."""

    kind: str
    feet: tuple
    dt: float
    params: dict
    reference: str | None
    first_step: bool
    where: str


def parse_gait(value, src: str, phases=None) -> GaitSpec:
    """The [gait] table of task file `src`, checked (keys, types, signs, the number of feet);
    phases: the [[phase]] tables (kind = "phases" only)."""
    where = f"{src}: [gait]"
    if isinstance(value, dict) and value.get("kind") == PHASES:
        return _phase_gait(TaskTable(value, f"{where} ({PHASES})", PHASE_GAIT_KEYS), phases, src)
    if phases is not None and isinstance(value, dict):
        raise TaskError(f"{src}: [[phase]] tables need [gait] kind = {PHASES!r}, got kind = {value.get('kind')!r}")
    kinds = {**GAIT_KINDS, PHASES: None}  # "phases" named among the valid kinds
    g, kind = kind_table(value, where, "gait", kinds, lambda entry: _COMMON + entry[2])
    cls, _, keys, halves = GAIT_KINDS[kind]
    feet = g.strings("feet")
    if len(feet) != cls.n_feet:
        order = "[LF, RF, LH, RH]" if cls.n_feet == 4 else "[right, left]"
        raise TaskError(f"{g.key('feet')} must name {cls.n_feet} foot frames {order} for kind = {kind!r}, "
                        f"got {len(feet)}: {list(feet)}")
    params = {}
    for key in keys:
        if key == "jump_length":
            params[key] = table_vector(g.raw(key, required=True), g.key(key), 3)
        elif key in _KNOTS:
            # the biped lands on int(ground_knots / 2) knots: at least one
            low = 2 if (key == "ground_knots" and kind == "biped_jumping") else 1
            params[key] = g.integer(key, required=True, minimum=low)
        else:
            params[key] = g.number(key, required=True, nonnegative=True)
    if not halves and g.has("first_step"):
        raise TaskError(f"{g.key('first_step')}: kind = {kind!r} has no halved first step")
    return GaitSpec(kind=kind, feet=tuple(feet), dt=g.number("dt", required=True, positive=True), params=params,
                    reference=g.string("reference"), first_step=bool(g.boolean("first_step", True)), where=where)


def _phase_gait(g: TaskTable, tables, src: str) -> GaitSpec:
    feet = g.strings("feet")
    phase_builder(feet, g.where)
    height = g.number("step_height", 0.0, nonnegative=True)
    return GaitSpec(kind=PHASES, feet=tuple(feet), dt=g.number("dt", required=True, positive=True),
                    params={"phases": parse_phases(tables, feet, height, src)}, reference=g.string("reference"),
                    first_step=False, where=f"{src}: [gait]")


def gait_horizon(spec: GaitSpec) -> int:
    """The number of running knots T of the gait (pinddp.multibody.gaits builds them)."""
    p = spec.params
    if spec.kind == PHASES:
        return phases_horizon(p["phases"], spec.feet)
    if spec.kind in ("jumping", "biped_jumping"):
        G, F = p["ground_knots"], p["flying_knots"]
        return 2 * G + 2 * F if spec.kind == "jumping" else G + 2 * F + G // 2
    N, S = p["step_knots"], p["support_knots"]
    steps = 4 if spec.kind == "walking" else 2
    return 2 * S + steps * (N + 1) - (1 if spec.kind == "biped_walking" else 0)


def require_floating_base(spec: GaitSpec, robot: Robot) -> None:
    """TaskError when `robot` has no free-flyer root joint (a gait moves its base)."""
    root = root_joint(robot.model)
    if root != FREE_FLYER:
        raise TaskError(f"{spec.where}: a gait needs a floating-base robot (a free-flyer root joint); "
                        f"{robot.name!r} is fixed-base (root joint: {root})")


def build_gait(spec: GaitSpec, robot: Robot, x0) -> ShootingProblem:
    """The gait's ShootingProblem from x0 (nx,) on `robot`; TaskError for a fixed-base
    robot or a missing reference configuration, FrameNotFound for an unknown foot."""
    model = robot.model
    require_floating_base(spec, robot)
    cls = phase_builder(spec.feet, spec.where) if spec.kind == PHASES else GAIT_KINDS[spec.kind][0]
    _check_feet_and_reference(spec, robot, cls.reference_name)
    try:
        gen = cls(StateMultibody(model), spec.feet, spec.reference)
    except FrameNotFound as exc:
        raise FrameNotFound(f"{spec.where}.feet: {exc}") from None
    except InputError as exc:
        raise TaskError(f"{spec.where}: {exc}") from None
    try:
        return _built(spec, gen, x0)
    except InputError as exc:
        raise TaskError(f"{spec.where}: {exc}") from None


def _check_feet_and_reference(spec: GaitSpec, robot: Robot, default_reference: str) -> None:
    """FrameNotFound for a foot frame `robot` lacks (listing the frames that look like feet);
    TaskError for a gait posture that is not one of its SRDF reference configurations."""
    model = robot.model
    names = [f.name for f in model.frames]
    for foot in spec.feet:
        if not model.existFrame(foot):
            raise FrameNotFound(f"{spec.where}.feet: no frame {foot!r}{closest(foot, names)} in {robot.name!r}; "
                                f"frames that look like feet: {names_list(foot_frames(model), limit=24)}")
    posture = spec.reference or default_reference
    srdf = [e.key() for e in model.referenceConfigurations]  # the SRDF's, not the loader's neutral q0
    if posture not in srdf:
        where = f"{spec.where}.reference" if spec.reference else spec.where
        raise TaskError(f"{where}: {robot.name!r} has no reference configuration {posture!r} (the posture the "
                        f"gait's state regularization pulls to); its SRDF has: "
                        f"{names_list(srdf) + ' (set [gait] reference = one of them)' if srdf else 'none'}")


def foot_frames(model) -> list[str]:
    """The frames of `model` (pin.Model) that look like feet: body / operational frames named
    foot, sole, ankle, toe or contact, then the last body frame on each leaf joint of the tree."""
    joints = (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT)
    bodies = [f for f in model.frames if f.type not in joints]
    named = [f.name for f in bodies if _FOOT_LIKE.search(f.name)]
    parents = set(model.parents[1:])
    last_on_joint = {f.parentJoint: f.name for f in bodies}  # the last frame wins
    leaves = [last_on_joint[j] for j in range(1, model.njoints) if j not in parents and j in last_on_joint]
    return list(dict.fromkeys(named + leaves))


def next_gait(spec: GaitSpec, robot: Robot, x) -> ShootingProblem:
    """The gait's problem again from the state x (nx,), e.g. the last state xs[-1] of the
    previous solve, with first_step off: the second call of one Crocoddyl generator object,
    as Crocoddyl's gait examples chain their phases (x0 = the previous solver's xs[-1])."""
    return build_gait(dataclasses.replace(spec, first_step=False), robot, x)


def _built(spec: GaitSpec, gen, x0) -> ShootingProblem:
    if spec.kind == PHASES:
        return gen.phases(x0, spec.params["phases"], spec.dt)
    _, method, keys, halves = GAIT_KINDS[spec.kind]
    args = [spec.params[k] for k in keys]
    extra = {"first_step": spec.first_step} if halves else {}
    return getattr(gen, method)(x0, *_ordered(spec, args), **extra)


def _ordered(spec: GaitSpec, args):
    """The builders' positional order: (length/height, ..., dt, knots, knots)."""
    return (args[0], args[1], spec.dt, args[2], args[3])
