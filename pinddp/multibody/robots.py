"""Robot loading: example-robot-data names or a URDF, locked joints, reference configurations.

A `Robot` bundles the Pinocchio model with its collision and visual geometry and the
named reference configurations of its SRDF, so every later stage (task files, costs,
obstacles, HTML export) reads the same objects.

Loads are cached (parsing a URDF and its meshes takes 0.3-6 s; batch solves and
`pinddp robots --long` load the same robots again and again): `load_robot` returns the
same `Robot` for the same (name or URDF file and its modification time, package dirs,
locked joints, lock configuration). A Robot is therefore shared, like every model
(docs/design.md section 7): nothing in pinddp writes to its pin.Model or geometry models,
and its arrays are read-only.
"""
from __future__ import annotations

import dataclasses
import logging
import pathlib
import threading
import types
from typing import Sequence

import numpy as np
import pinocchio as pin
from example_robot_data.robots_loader import ROBOTS

from .model_checks import captured_stderr, check_model, check_urdf_links, missing_meshes
from ..errors import FrameNotFound, InputError, JointNotFound, RobotNotFound, closest, names_list
from ..validation import as_vector

__all__ = ["Robot", "load_robot", "example_robot_names", "clear_robot_cache"]

log = logging.getLogger(__name__)

_CACHE: dict = {}
_CACHE_LOCK = threading.Lock()  # one load per key, also under threads


@dataclasses.dataclass(frozen=True)
class Robot:
    """A loaded robot, shared by every caller that loads it (never modify it: copy the
    model, e.g. `robot.model.copy()`, to change one).

    model: pinocchio.Model (after locking joints); collision_model / visual_model:
    pinocchio.GeometryModel (may be empty); q0: (nq,) default configuration (read-only);
    reference_configurations: SRDF name -> (nq,) configuration (a read-only mapping);
    geometry_note: why collision_model / visual_model are empty when the URDF's meshes did
    not load (names the missing mesh), else "".
    """

    name: str
    model: pin.Model
    collision_model: pin.GeometryModel
    visual_model: pin.GeometryModel
    q0: np.ndarray
    reference_configurations: dict
    locked_joints: tuple = ()
    source: str = ""
    geometry_note: str = ""  # why the geometry is empty (e.g. a mesh not found), else ""

    def __reduce__(self):  # picklable (batch workers) although its mapping is a read-only proxy
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        values["reference_configurations"] = dict(self.reference_configurations)
        return (_shared_robot, tuple(values.values()))

    def frame_id(self, name: str) -> int:
        """Index of frame `name`; FrameNotFound listing the valid names otherwise."""
        if not isinstance(name, str) or not self.model.existFrame(name):
            valid = [f.name for f in self.model.frames]
            raise FrameNotFound(
                f"robot {self.name!r} has no frame {name!r}{closest(name, valid)}; "
                f"valid frames: {names_list(valid)}"
            )
        return self.model.getFrameId(name)

    def configuration(self, q0) -> np.ndarray:
        """Resolve a q0 spec: an SRDF reference name or a list of nq floats."""
        model = self.model
        if isinstance(q0, str):
            if q0 in self.reference_configurations:
                return np.array(self.reference_configurations[q0], dtype=float)
            if q0 == "default":
                return self.q0.copy()
            valid = ["default", *(n for n in self.reference_configurations if n != "default")]
            raise InputError(
                f"robot {self.name!r} has no reference configuration {q0!r}"
                f"{closest(q0, valid)}; valid: {names_list(valid)}"
            )
        q = as_vector(q0, f"q0 for robot {self.name!r}")
        if q.shape != (model.nq,):
            raise InputError(
                f"q0 for robot {self.name!r} must have nq = {model.nq} entries, got {q.size}"
            )
        return q

    def frame_placement(self, frame_id: int, q) -> pin.SE3:
        """World placement of frame `frame_id` at configuration q (nq,)."""
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        return pin.SE3(data.oMf[frame_id])


def example_robot_names() -> list[str]:
    """Every robot name example-robot-data can load (fixed-base or not)."""
    return sorted(ROBOTS)


def _reference_map(configurations) -> dict:
    """Pinocchio's std::map binding as a dict (entries expose key()/data() in pin 4.0)."""
    if hasattr(configurations, "items"):
        return {k: np.array(v, dtype=float) for k, v in configurations.items()}
    return {e.key(): np.array(e.data(), dtype=float) for e in configurations}


def _load_example_robot(name: str):
    if name not in ROBOTS:
        valid = sorted(ROBOTS)
        raise RobotNotFound(
            f"unknown robot {name!r}{closest(name, valid)}; example-robot-data robots: "
            f"{names_list(valid, limit=100)}"
        )
    loader = ROBOTS[name]()
    wrapper = loader.robot
    refs = {}
    srdf = getattr(loader, "srdf_path", None)
    if srdf:
        try:
            model_copy = wrapper.model.copy()
            pin.loadReferenceConfigurations(model_copy, srdf, False)
            refs = _reference_map(model_copy.referenceConfigurations)
        except Exception as exc:  # an SRDF without reference configurations
            log.debug("no reference configurations in %s: %s", srdf, exc)
    q0 = np.array(wrapper.q0, dtype=float) if wrapper.q0 is not None else pin.neutral(wrapper.model)
    refs.setdefault(getattr(loader, "ref_posture", "default") or "default", q0.copy())
    collision, visual = (_on_model(wrapper.model, g) for g in (wrapper.collision_model, wrapper.visual_model))
    return wrapper.model, collision, visual, q0, refs, loader.df_path, ""


def _on_model(model: pin.Model, geometry: pin.GeometryModel) -> pin.GeometryModel:
    """The objects of `geometry` attached to joints `model` has. example-robot-data's
    talos_legs cuts its model to the legs (keeping the joint ids) and its visual model with
    it, but not its collision model, whose objects then hang on joints that do not exist."""
    if all(g.parentJoint < model.njoints for g in geometry.geometryObjects):
        return geometry
    kept = pin.GeometryModel()
    for g in geometry.geometryObjects:
        if g.parentJoint < model.njoints:
            kept.addGeometryObject(g)
    return kept


def _load_urdf(path: str, package_dirs: Sequence[str] = ()):
    p = pathlib.Path(path).expanduser()
    if not p.is_file():
        raise InputError(f"URDF file not found: {str(p)!r}")
    check_urdf_links(str(p), p.name)  # before Pinocchio merges the links of fixed joints
    dirs = [str(d) for d in package_dirs] + [str(p.resolve().parent), str(p.resolve().parent.parent)]
    note = ""
    with captured_stderr() as chatter:  # urdfdom / coal print to the C stderr
        try:
            model, collision, visual = pin.buildModelsFromUrdf(str(p), dirs)
        except Exception as exc:
            try:  # the meshes may be unreachable: the kinematics still load
                model = pin.buildModelFromUrdf(str(p))
                collision, visual = pin.GeometryModel(), pin.GeometryModel()
                note = _geometry_note(p, dirs, exc)
            except Exception as exc2:
                model, parse_error = None, exc2
    if model is None:
        said = " ".join(chatter.lines()[:1]).removeprefix("Error:").strip()
        raise InputError(f"cannot parse URDF {str(p)!r}: {_first_line(parse_error)}"
                         + (f" (the URDF parser says: {said})" if said else "")) from None
    if chatter.text:  # what the parser printed on a load that worked
        log.debug("URDF %s: the parser printed: %s", p.name, " | ".join(chatter.lines()))
    if note:
        log.warning("URDF %s: no collision or visual geometry: %s", p.name, note)
    q0 = pin.neutral(model)
    return model, collision, visual, q0, {}, str(p), note


def _first_line(exc) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0].rstrip(".") if lines else type(exc).__name__


def _geometry_note(p: pathlib.Path, dirs, exc) -> str:
    """Why a URDF's geometry did not load: the missing mesh files, with the folders searched."""
    missing = missing_meshes(str(p), dirs)
    if not missing:
        return f"the geometry did not load: {_first_line(exc)}"
    more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
    return (f"mesh {missing[0]!r}{more} not found under the package folders {dirs}; give the folder that "
            f"holds the package with [robot].package_dirs (load_robot(package_dirs=...))")


def load_robot(
    name: str | None = None,
    *,
    urdf: str | None = None,
    package_dirs: Sequence[str] = (),
    locked_joints: Sequence[str] = (),
    lock_configuration=None,
) -> Robot:
    """Load a robot by example-robot-data `name` or from a `urdf` path; the same Robot
    for the same arguments (cached; see the module docstring, and clear_robot_cache).

    locked_joints: joint names removed with `pin.buildReducedModel`, frozen at
    `lock_configuration` (default: the robot's q0).
    """
    key = _cache_key(name, urdf, package_dirs, locked_joints, lock_configuration)
    with _CACHE_LOCK:
        robot = _CACHE.get(key) if key is not None else None
        if robot is None:
            robot = _load(name, urdf, package_dirs, locked_joints, lock_configuration)
            if key is not None:
                _CACHE[key] = robot
    return robot


def clear_robot_cache() -> None:
    """Forget every cached robot (the next load_robot parses its files again)."""
    with _CACHE_LOCK:
        _CACHE.clear()


def _cache_key(name, urdf, package_dirs, locked_joints, lock_configuration):
    """The load's identity, or None for arguments that are not hashable as given (those
    loads are not cached; _load reports what is wrong with them)."""
    try:
        source = name
        if urdf is not None:  # an edited URDF is parsed again
            p = pathlib.Path(urdf).expanduser().resolve()
            source = (str(p), p.stat().st_mtime_ns if p.is_file() else None)
        lock = None if lock_configuration is None else tuple(np.asarray(lock_configuration, dtype=float).ravel())
        key = (source, tuple(str(d) for d in package_dirs or ()), tuple(locked_joints or ()), lock)
        hash(key)
    except (TypeError, ValueError, OSError):
        return None
    return key


def _load(name, urdf, package_dirs, locked_joints, lock_configuration) -> Robot:
    if (name is None) == (urdf is None):
        raise InputError("give exactly one of a robot name (model = ...) or a URDF path (urdf = ...)")
    if name is not None:
        if not isinstance(name, str):
            raise RobotNotFound(f"robot name must be a string, got {name!r}")
        model, collision, visual, q0, refs, source, note = _load_example_robot(name)
        label = name
    else:
        model, collision, visual, q0, refs, source, note = _load_urdf(urdf, package_dirs)
        label = pathlib.Path(urdf).stem

    locked = tuple(locked_joints or ())
    if locked:
        valid = [n for n in model.names[1:]]
        ids = []
        for j in locked:
            if not isinstance(j, str) or not model.existJointName(j):
                raise JointNotFound(
                    f"robot {label!r} has no joint {j!r}{closest(j, valid)}; valid joints: {names_list(valid)}"
                )
            if model.getJointId(j) in ids:
                raise InputError(f"locked_joints names joint {j!r} twice: {list(locked)!r}; list each joint once")
            ids.append(model.getJointId(j))
        q_lock = q0 if lock_configuration is None else as_vector(lock_configuration, "lock_configuration", model.nq)
        geoms = [collision, visual]
        reduced, reduced_geoms = pin.buildReducedModel(model, geoms, ids, q_lock)
        keep = _kept_q_indices(model, ids)
        refs = {k: np.asarray(v)[keep] for k, v in refs.items()}
        q0 = q0[keep]
        model, (collision, visual) = reduced, reduced_geoms
    check_model(model, label)  # after locking: a locked massless joint is no singularity
    return _shared_robot(label, model, collision, visual, q0, refs, locked, source, note)


def _shared_robot(label, model, collision, visual, q0, refs, locked, source, note="") -> Robot:
    """A Robot whose arrays are read-only copies and whose configurations a read-only mapping."""
    q0 = _read_only(np.array(q0, float))
    refs = types.MappingProxyType({k: _read_only(np.array(v, float)) for k, v in refs.items()})
    return Robot(label, model, collision, visual, q0, refs, tuple(locked), source, note)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _kept_q_indices(model: pin.Model, locked_ids) -> np.ndarray:
    """Configuration indices that survive locking `locked_ids` (to reduce SRDF configurations)."""
    drop = set()
    for jid in locked_ids:
        j = model.joints[jid]
        drop.update(range(j.idx_q, j.idx_q + j.nq))
    return np.array([i for i in range(model.nq) if i not in drop], dtype=int)
