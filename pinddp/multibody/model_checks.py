"""Physical checks of a robot model at load time (docs/design.md section 2, "Model checks").

A model that is not physical solves to nonsense or to NaN far from its cause (a negative
link mass "converges", a zero mass ends `non_finite`). `check_model` refuses it with one
line naming the link or joint:

- every link mass finite and >= 0, and every moving joint carrying some mass after it
  (a joint whose links all have mass 0 makes the mass matrix singular);
- every link's rotational inertia (about its centre of mass) symmetric positive
  semi-definite with principal moments that satisfy the triangle inequality
  a + b >= c (the moments of any mass distribution do), to a relative tolerance
  (INERTIA_RTOL, INERTIA_ATOL);
- joint position limits lower <= upper;
- every joint axis nonzero (a zero <axis xyz> moves nothing).

`check_urdf_links` checks the masses of a URDF file itself, before Pinocchio merges the
links attached by fixed joints (a negative mass hidden by a heavier parent is still named). `missing_meshes` names the mesh files of a URDF that cannot be found,
and `captured_stderr` keeps the C++ libraries' (urdfdom, coal) messages off the
terminal so that they become part of the one-line error instead.
"""
from __future__ import annotations

import contextlib
import os
import pathlib
import sys
import tempfile
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from ..errors import InputError

__all__ = ["check_model", "check_urdf_links", "missing_meshes", "captured_stderr", "mesh_filenames"]

# relative tolerance of the inertia tests (CAD exporters round the moments to ~5 digits),
# and an absolute floor [kg m^2] below which moments count as 0 (icub's massless links
# carry -5e-20 of rounding)
INERTIA_RTOL = 1e-4
INERTIA_ATOL = 1e-12


def _inertia_problem(I: np.ndarray) -> str:
    """Why the 3x3 rotational inertia I [kg m^2] (about the centre of mass) is not
    physical, or '' when it is."""
    if not np.isfinite(I).all():
        return "has non-finite entries"
    scale = max(INERTIA_RTOL * float(np.abs(I).max()), INERTIA_ATOL)
    if np.abs(I - I.T).max() > scale:
        return "is not symmetric"
    e = np.linalg.eigvalsh(0.5 * (I + I.T))
    if e[0] < -scale:
        return f"is not positive semi-definite (principal moments {_moments(e)} kg m^2)"
    if e[0] + e[1] < e[2] - scale:
        return (f"violates the triangle inequality: principal moments {_moments(e)} kg m^2, "
                f"{e[0]:.6g} + {e[1]:.6g} < {e[2]:.6g} (no mass distribution has these)")
    return ""


def _moments(e) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in e) + ")"


def _link_problem(mass: float, I: np.ndarray) -> str:
    if not np.isfinite(mass):
        return f"has mass {mass} kg; a mass must be a finite number >= 0"
    if mass < 0:
        return f"has a negative mass {mass:.6g} kg; a mass must be >= 0"
    why = _inertia_problem(I)
    return f"has an inertia that {why}" if why else ""


def _body_names(model: pin.Model) -> dict:
    """joint id -> the name of the link it moves (its first BODY frame; else the joint's name)."""
    names = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint not in names:
            names[f.parentJoint] = f.name
    return names


def check_model(model: pin.Model, label: str) -> None:
    """InputError naming the first unphysical link or joint of `model` (see the module
    docstring); `label` is the robot's name in the message."""
    links = _body_names(model)
    subtree_mass = np.zeros(model.njoints)
    for j in range(model.njoints - 1, 0, -1):  # children have larger ids than their parents
        subtree_mass[j] += model.inertias[j].mass
        subtree_mass[model.parents[j]] += subtree_mass[j]
    # each joint's motion subspace in the world at q = neutral: a zero (or denormal) <axis xyz>
    # moves nothing, the mass matrix is singular and every solve ends non_finite; a real joint's
    # columns hold a unit axis (some entry >= 1/sqrt(3))
    # (6, nv); the binding returns a (6,) vector when nv = 1
    J = np.reshape(pin.computeJointJacobians(model, model.createData(), pin.neutral(model)), (6, model.nv))
    for j in range(1, model.njoints):
        link, joint = links.get(j, model.names[j]), model.names[j]
        cols = J[:, model.joints[j].idx_v: model.joints[j].idx_v + model.joints[j].nv]
        if not (np.isfinite(cols).all() and np.all(np.abs(cols).max(axis=0, initial=0.0) > 1e-6)):
            raise InputError(f"robot {label!r}: joint {joint!r} has a zero axis (its <axis xyz> moves nothing; "
                             "the mass matrix is singular); give it a unit axis")
        inertia = model.inertias[j]
        why = _link_problem(float(inertia.mass), np.array(inertia.inertia))
        if why:
            raise InputError(f"robot {label!r}: link {link!r} (moved by joint {joint!r}) {why}")
        if model.joints[j].nv > 0 and not subtree_mass[j] > 0:
            raise InputError(f"robot {label!r}: link {link!r} has mass 0 kg and so do all the links after joint "
                             f"{joint!r}: the mass matrix is singular; give {link!r} a mass > 0 or lock "
                             f"{joint!r} ([robot].locked_joints)")
        jm = model.joints[j]
        lo = model.lowerPositionLimit[jm.idx_q: jm.idx_q + jm.nq]
        hi = model.upperPositionLimit[jm.idx_q: jm.idx_q + jm.nq]
        if np.any(lo > hi):
            raise InputError(f"robot {label!r}: joint {joint!r} has position limits lower {_vec(lo)} > "
                             f"upper {_vec(hi)}; lower must be <= upper")


def _vec(a) -> str:
    a = np.asarray(a, dtype=float)
    return f"{a[0]:.6g}" if a.size == 1 else "[" + ", ".join(f"{v:.6g}" for v in a) + "]"


def _attr(elem, name: str, default: float = 0.0) -> float:
    text = elem.get(name) if elem is not None else None
    try:
        return default if text is None else float(text)
    except ValueError:
        return float("nan")


def check_urdf_links(path: str, label: str) -> None:
    """Each <link>'s <inertial> mass of a URDF file, finite and >= 0, before fixed joints
    merge links (a negative mass hidden by a heavier parent is still named). The inertia
    tests run on the merged bodies only (check_model): stock URDFs have fixed sensor links
    whose own inertias are not physical (tiago's base_antenna_left_link, anymal_c's
    depth_camera_front_camera), harmless once merged. A file that is not XML is left to
    Pinocchio's parser (its error is the one reported)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return
    for link in root.iter("link"):
        mass = link.find("inertial/mass")
        if mass is None:
            continue
        value = _attr(mass, "value")
        why = _link_problem(value, np.zeros((3, 3)))
        if np.isnan(value) and mass.get("value", "").strip().lower() != "nan":
            why = f"has mass value {mass.get('value')!r}, not a number"
        if why:
            raise InputError(f"URDF {label!r}: link {link.get('name')!r} {why}")


def mesh_filenames(path: str) -> list[str]:
    """The mesh file names of a URDF's visual and collision geometry, as written."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return []
    return list(dict.fromkeys(m.get("filename", "") for m in root.iter("mesh") if m.get("filename")))


def _resolves(name: str, base: pathlib.Path, dirs) -> bool:
    if name.startswith("package://"):
        rel = name[len("package://"):]
        return any((pathlib.Path(d) / rel).is_file() for d in dirs)
    if name.startswith("file://"):
        name = name[len("file://"):]
    p = pathlib.Path(name)
    return (p if p.is_absolute() else base / p).is_file()


def missing_meshes(path: str, dirs) -> list[str]:
    """Mesh file names of the URDF at `path` found neither under the package
    directories `dirs` (package://NAME/... is looked up as DIR/NAME/...) nor, for
    relative names, next to the URDF."""
    base = pathlib.Path(path).parent
    return [m for m in mesh_filenames(path) if not _resolves(m, base, dirs)]


class _Captured:
    text: str = ""

    def lines(self) -> list[str]:
        return [" ".join(ln.split()) for ln in self.text.splitlines() if ln.strip()]


@contextlib.contextmanager
def captured_stderr():
    """Redirect the process's file descriptor 2 (where the C++ libraries write) to a
    temporary file for the duration; yields an object whose `.text` holds what was
    written once the block ends. Process-wide: callers hold a lock (robot loads do)."""
    captured = _Captured()
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to redirect (a daemon): nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured.text = tmp.read().decode("utf-8", "replace")
