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

The structure is checked by `parse_gait`; the robot-dependent checks (a floating base, the
foot frames, the reference configuration) by `build_gait`, with TaskError /
FrameNotFound messages that start with where the problem is.
"""
from __future__ import annotations

import dataclasses

from ..core.problem import ShootingProblem
from ..errors import FrameNotFound, InputError, TaskError
from ..multibody.gaits import BipedGait, QuadrupedGait
from ..multibody.robots import Robot
from ..multibody.state import StateMultibody
from ..validation import kind_table, table_vector

__all__ = ["GAIT_KINDS", "GaitSpec", "parse_gait", "gait_horizon", "build_gait"]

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


@dataclasses.dataclass(frozen=True)
class GaitSpec:
    """A validated [gait] table: kind, feet (frame names), dt [s], params (the kind's keys),
    reference (posture name or None: the builder's default), first_step, where (for messages)."""

    kind: str
    feet: tuple
    dt: float
    params: dict
    reference: str | None
    first_step: bool
    where: str


def parse_gait(value, src: str) -> GaitSpec:
    """The [gait] table of task file `src`, checked (keys, types, signs, the number of feet)."""
    where = f"{src}: [gait]"
    g, kind = kind_table(value, where, "gait", GAIT_KINDS, lambda entry: _COMMON + entry[2])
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


def gait_horizon(spec: GaitSpec) -> int:
    """The number of running knots T of the gait (pinddp.multibody.gaits builds them)."""
    p = spec.params
    if spec.kind in ("jumping", "biped_jumping"):
        G, F = p["ground_knots"], p["flying_knots"]
        return 2 * G + 2 * F if spec.kind == "jumping" else G + 2 * F + G // 2
    N, S = p["step_knots"], p["support_knots"]
    steps = 4 if spec.kind == "walking" else 2
    return 2 * S + steps * (N + 1) - (1 if spec.kind == "biped_walking" else 0)


def build_gait(spec: GaitSpec, robot: Robot, x0) -> ShootingProblem:
    """The gait's ShootingProblem from x0 (nx,) on `robot`; TaskError for a fixed-base
    robot or a missing reference configuration, FrameNotFound for an unknown foot."""
    model = robot.model
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        root = model.joints[1].shortname() if model.njoints > 1 else "none"
        raise TaskError(f"{spec.where}: a gait needs a floating-base robot (a free-flyer root joint); "
                        f"{robot.name!r} is fixed-base (root joint: {root})")
    cls, method, keys, halves = GAIT_KINDS[spec.kind]
    try:
        gen = cls(StateMultibody(model), spec.feet, spec.reference)
    except FrameNotFound as exc:
        raise FrameNotFound(f"{spec.where}.feet: {exc}") from None
    except InputError as exc:
        raise TaskError(f"{spec.where}: {exc}") from None
    args = [spec.params[k] for k in keys]
    extra = {"first_step": spec.first_step} if halves else {}
    try:
        return getattr(gen, method)(x0, *_ordered(spec, args), **extra)
    except InputError as exc:
        raise TaskError(f"{spec.where}: {exc}") from None


def _ordered(spec: GaitSpec, args):
    """The builders' positional order: (length/height, ..., dt, knots, knots)."""
    return (args[0], args[1], spec.dt, args[2], args[3])
