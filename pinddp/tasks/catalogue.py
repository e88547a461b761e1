"""The bundled task catalogue: robots/NAME.toml, one default task per robot, and what a
user needs to start from one: a robot's sizes, its likely end-effector / foot frames, its
SRDF reference configurations (`pinddp robots --long`) and a commented task template
(`pinddp robots --show NAME`, docs/design.md section 2).

The wheel ships the top-level robots/ folder as pinddp/robots/; a source checkout reads
robots/ beside the package."""
from __future__ import annotations

import dataclasses
import pathlib
import re
import time
import tomllib

import pinocchio as pin

from ..errors import InputError, closest, names_list
from ..multibody.robots import load_robot
from .constraints import CONSTRAINT_KINDS
from .schema import COST_KINDS, DYNAMICS, TASK_INTEGRATORS

__all__ = ["catalogue_dir", "bundled_tasks", "bundled_task", "RobotInfo", "robot_info",
           "end_effector_frames", "task_template"]

# name tokens of frames that are usually what a task targets, the surest first
EFFECTOR_TOKENS = ("tcp", "tool", "ee", "eef", "effector", "flange", "sole", "foot", "ankle",
                   "hand", "gripper", "fingertip", "tip")


def catalogue_dir() -> pathlib.Path:
    """The bundled task catalogue: inside the installed package, or the source tree's robots/."""
    package = pathlib.Path(__file__).resolve().parents[1]
    for candidate in (package / "robots", package.parent / "robots"):
        if candidate.is_dir() and any(candidate.glob("*.toml")):
            return candidate
    raise InputError("the bundled robot catalogue (robots/*.toml) is missing from this installation")


def bundled_tasks() -> dict[str, pathlib.Path]:
    """Bundled robot name -> its default task file."""
    return {p.stem: p for p in sorted(catalogue_dir().glob("*.toml")) if not p.stem.startswith("_")}


def bundled_task(name: str) -> pathlib.Path:
    """The task file of bundled robot `name`; InputError naming the valid ones otherwise."""
    tasks = bundled_tasks()
    if name not in tasks:
        raise InputError(f"no bundled robot {name!r}{closest(name, tasks)}; bundled robots: "
                         f"{names_list(tasks, limit=100)}")
    return tasks[name]


@dataclasses.dataclass(frozen=True)
class RobotInfo:
    """What `pinddp robots --long` prints for one bundled robot: sizes after the task's
    locked joints, candidate frames, SRDF reference configuration names, the task file,
    and the robot's load time [s] (the cost of listing it)."""

    name: str
    model: str
    task_file: pathlib.Path
    nq: int
    nv: int
    locked_joints: tuple
    effector_frames: tuple
    reference_configurations: tuple
    load_time_s: float


def robot_info(name: str) -> RobotInfo:
    """Load bundled robot `name` (as its task file does: same locked joints) and describe it."""
    path = bundled_task(name)
    # the [robot] table alone (the loader imports this module; its checks ran on the catalogue)
    table = tomllib.loads(path.read_text()).get("robot", {})
    urdf = table.get("urdf")
    urdf = str((path.parent / urdf).resolve()) if urdf else None
    locked = tuple(table.get("locked_joints", ()))
    start = time.perf_counter()
    robot = load_robot(table.get("model") if urdf is None else None, urdf=urdf,
                       package_dirs=tuple(table.get("package_dirs", ())), locked_joints=locked)
    elapsed = time.perf_counter() - start
    return RobotInfo(name, table.get("model") or str(urdf), path, robot.model.nq, robot.model.nv,
                     locked, tuple(end_effector_frames(robot.model)),
                     tuple(robot.reference_configurations), elapsed)


def _tokens(name: str) -> set[str]:
    return {t for t in re.split(r"[^a-z]+", name.lower()) if t}


def end_effector_frames(model: pin.Model) -> list[str]:
    """Frames that look like end effectors or feet: a name token in EFFECTOR_TOKENS (tool,
    tcp, ee, foot, sole, hand, gripper, ...; ordered by the token's rank) first, then the
    last frame on each leaf joint of the kinematic tree (a joint no other joint hangs from).
    Joint frames (moving or fixed) are skipped: their body frame says the same."""
    skip = (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT)
    rank = {token: i for i, token in enumerate(EFFECTOR_TOKENS)}
    scored = []
    for f in model.frames:
        hits = [rank[t] for t in _tokens(f.name) if t in rank]
        if hits and f.type not in skip:
            scored.append((min(hits), f.name))
    named = [n for _, n in sorted(scored, key=lambda s: s[0])]
    parents = set(model.parents[1:])
    leaves = [j for j in range(1, model.njoints) if j not in parents]
    leaf_frames = []
    for j in leaves:
        on_leaf = [f.name for f in model.frames if f.parentJoint == j and f.type not in skip]
        if on_leaf:
            leaf_frames.append(on_leaf[-1])
    return list(dict.fromkeys(named + leaf_frames))


def task_template(name: str) -> str:
    """Bundled robot `name`'s task file as a commented template to start a task from
    (`pinddp robots --show NAME > my_task.toml`)."""
    info = robot_info(name)
    text = info.task_file.read_text()
    notes = {
        "[robot]": ["model: an example-robot-data name, or urdf = \"path\" (+ package_dirs)",
                    f"q0: \"default\", an SRDF reference ({names_list(info.reference_configurations)}) "
                    f"or nq = {info.nq} numbers",
                    f"frames a task may target: {names_list(info.effector_frames, limit=12)}"],
        "[problem]": [f"T knots of dt seconds; integrator: {names_list(TASK_INTEGRATORS)}; "
                      f"dynamics: {names_list(DYNAMICS)}"],
        "[[cost]]": [f"kinds: {names_list(COST_KINDS)}; weight (running), terminal_weight (last knot)"],
        "[[constraint]]": [f"kinds: {names_list(CONSTRAINT_KINDS)} (solved with the Augmented Lagrangian)"],
        "[solver]": ["name: fddp | ddp; max_iter; th_stop (stop measure threshold)"],
    }
    out = [f"# Task template from the bundled robot {name!r} ({info.model}: nq = {info.nq}, nv = {info.nv}).",
           "# Solve it with: pinddp solve my_task.toml   (docs/design.md section 2 lists every key)"]
    seen = set()
    for line in text.splitlines():
        header = line.strip()
        if header in notes and header not in seen:
            seen.add(header)
            out += [f"# {note}" for note in notes[header]]
        out.append(line)
    return "\n".join(out) + "\n"
