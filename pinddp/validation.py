"""Checks at the boundary, in one place: values in, a PinddpError naming the value and what
is allowed out, so that no TypeError/ValueError from numpy or float() leaks.

- API arguments (`as_float`, `as_int`, `as_number`, `as_array`, `as_vector`, `as_rotation`):
  InputError by default; the `error` argument of as_number / as_vector / as_rotation lets
  the task-file checks raise TaskError with the same rule and message.
- Obstacles (`OBSTACLE_SHAPES`, `obstacle_fields`): the one schema of a sphere / box /
  capsule obstacle, used by pinddp.multibody.collision.Obstacle, the [[constraint]] tables
  and the HTML export.
- Task-file tables (`TaskTable` and `table_vector`, `table_rotation`, `unique_name`, used by
  pinddp.tasks): TaskError, every message starting with the location in the file.
"""
from __future__ import annotations

import argparse
import math
import numbers
from typing import Callable, Sequence

import numpy as np

from .errors import InputError, TaskError, closest, names_list

__all__ = ["as_float", "as_int", "as_number", "as_array", "as_vector", "as_rotation", "first_non_finite",
           "OBSTACLE_SHAPES", "obstacle_fields",
           "TaskTable", "is_number", "type_name", "table_vector", "table_rotation", "unique_name",
           "option_value", "kind_table"]


def as_float(value, name: str, *, low: float | None = None, high: float | None = None,
             low_open: bool = False, high_open: bool = False, finite: bool = True) -> float:
    """`value` as a float inside [low, high] (open ends with low_open / high_open)."""
    allowed = _range_text(low, high, low_open, high_open, finite)
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise InputError(f"{name} must be a number{allowed}, got {value!r} ({type(value).__name__})")
    v = float(value)
    bad = (finite and not np.isfinite(v)) or np.isnan(v)
    if low is not None:
        bad = bad or (v <= low if low_open else v < low)
    if high is not None:
        bad = bad or (v >= high if high_open else v > high)
    if bad:
        raise InputError(f"{name} must be a number{allowed}, got {value!r}")
    return v


def as_int(value, name: str, *, low: int | None = None) -> int:
    """`value` as an int >= low (integral floats such as 100.0 are accepted, bools are not)."""
    allowed = f" >= {low}" if low is not None else ""
    ok = isinstance(value, (numbers.Integral, np.integer)) and not isinstance(value, bool)
    if not ok and isinstance(value, (float, np.floating)) and np.isfinite(value) and float(value).is_integer():
        ok = True
    if not ok:
        raise InputError(f"{name} must be an integer{allowed}, got {value!r} ({type(value).__name__})")
    v = int(value)
    if low is not None and v < low:
        raise InputError(f"{name} must be an integer{allowed}, got {value!r}")
    return v


def as_array(value, name: str, shape: tuple | None = None, *, finite: bool = True,
             shape_text: str | None = None) -> np.ndarray:
    """`value` as a float array of `shape` (None entries: any size), entries finite."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        want = f" of shape {shape_text or shape}" if shape is not None else ""
        raise InputError(f"{name} must be an array of numbers{want}, got {_short(value)}") from None
    if shape is not None:
        ok = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape))
        if not ok:
            raise InputError(f"{name} must have shape {shape_text or shape}, got {a.shape}")
    if finite:
        where = first_non_finite(a)
        if where is not None:
            idx, val = where
            raise InputError(f"{name} has a non-finite entry {val} at index {idx}; every entry must be finite")
    return a


def as_vector(value, name: str, n: int | None = None, *, allow_inf: bool = False,
              error: type = InputError) -> np.ndarray:
    """`value` as a fresh flat float vector of n entries (None: any), every entry finite
    (allow_inf: +-inf allowed, e.g. a missing bound; NaN never)."""
    try:
        a = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        want = f" ({n} entries)" if n is not None else ""
        raise error(f"{name} must be an array of numbers{want}, got {_short(value)}") from None
    if n is not None and a.shape != (n,):
        raise error(f"{name} must have {n} entries, got {a.size}")
    if np.any(np.isnan(a)) or (not allow_inf and not np.all(np.isfinite(a))):
        allowed = "numbers (inf allowed), not nan" if allow_inf else "finite"
        raise error(f"{name} has non-finite entries {_short(a.tolist())}; every entry must be {allowed}")
    return a


def as_rotation(value, name: str = "rotation", *, error: type = InputError) -> np.ndarray:
    """`value` as a (3, 3) rotation matrix (R^T R = I to 1e-6, det R = +1)."""
    try:
        R = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be a 3x3 rotation matrix of numbers, got {_short(value)}") from None
    if R.shape != (3, 3):
        raise error(f"{name} must be a 3x3 matrix, got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise error(f"{name} has non-finite entries; every entry must be finite")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise error(f"{name} is not a rotation matrix (needs R^T R = I and det R = 1)")
    return R


def as_number(value, name: str, *, positive: bool = False, nonnegative: bool = False,
              error: type = InputError) -> float:
    """`value` (a real number, not a bool) as a finite float, > 0 (positive) or >= 0
    (nonnegative) when asked."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise error(f"{name} must be a number, got {type_name(value)} {_short(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise error(f"{name} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise error(f"{name} must be > 0, got {v!r}")
    if nonnegative and v < 0:
        raise error(f"{name} must be >= 0, got {v!r}")
    return v


def first_non_finite(a: np.ndarray):
    """(index tuple or int, value) of the first non-finite entry of `a`, or None."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return None
    flat = int(np.flatnonzero(bad.reshape(-1))[0])
    idx = np.unravel_index(flat, a.shape) if a.ndim > 1 else flat
    idx = tuple(int(i) for i in idx) if a.ndim > 1 else idx
    return idx, float(a.reshape(-1)[flat])


def _range_text(low, high, low_open, high_open, finite) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    text = " and ".join(parts)
    if finite:
        text = ("finite, " + text) if text else "finite"
    return f" ({text})" if text else ""


def _short(value, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# -- obstacles: one schema for the API, the task tables and the HTML export --------------------
#: shape -> its required parameters; every shape also takes an optional `rotation`.
OBSTACLE_SHAPES = {"sphere": ("center", "radius"), "box": ("center", "size"),
                   "capsule": ("center", "radius", "length")}
_OBSTACLE_PARAMETERS = ("center", "radius", "size", "length", "rotation")


def obstacle_fields(values: dict, where: str = "", *, error: type = InputError,
                    strict: bool = False) -> dict:
    """The validated parameters of an obstacle description `values` (a dict with "shape"
    and the shape's keys, see OBSTACLE_SHAPES): {"shape", "center" (3,) [m], "radius" [m]
    or None, "size" (3,) full side lengths [m] or None, "length" [m] (capsule segment along
    local z) or None, "rotation" (3, 3)}. `where` prefixes the key names in messages;
    strict: a parameter of another shape is an error (task tables), else it is ignored."""
    key = (lambda k: f"{where}.{k}") if where else (lambda k: k)
    shape = values.get("shape", "sphere")
    if shape not in OBSTACLE_SHAPES:
        raise error(f"{key('shape')}: unknown shape {shape!r}{closest(str(shape), OBSTACLE_SHAPES)}; "
                    f"valid: {names_list(OBSTACLE_SHAPES)}")
    need = OBSTACLE_SHAPES[shape]
    for k in need:
        if values.get(k) is None:
            raise error(f"{where or 'obstacle'}: a {shape} obstacle needs key {k!r} (needs: {', '.join(need)})")
    if strict:
        for k in _OBSTACLE_PARAMETERS:
            if k not in need and k != "rotation" and values.get(k) is not None:
                raise error(f"{key(k)}: not a parameter of a {shape} obstacle "
                            f"(it takes: {', '.join(need)}, rotation)")
    rotation = values.get("rotation")
    out = {"shape": shape, "center": as_vector(values["center"], key("center"), 3, error=error),
           "rotation": np.eye(3) if rotation is None else as_rotation(rotation, key("rotation"), error=error),
           "radius": None, "size": None, "length": None}
    if "radius" in need:
        out["radius"] = as_number(values["radius"], key("radius"), positive=True, error=error)
    if "size" in need:
        size = as_vector(values["size"], key("size"), 3, error=error)
        if np.any(size <= 0):
            raise error(f"{key('size')} must have entries > 0 (full side lengths [m]), got {size.tolist()}")
        out["size"] = size
    if "length" in need:
        out["length"] = as_number(values["length"], key("length"), nonnegative=True, error=error)
    return out


# -- task-file tables: every message starts with the location ---------------------------------
def is_number(v) -> bool:
    """An int or float, not a bool (TOML's number types)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def type_name(v) -> str:
    """`v`'s TOML type with its article, for messages: "an integer", "a table", ..."""
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(v), type(v).__name__)


class TaskTable:
    """A task-file (TOML) table read at location `where`: unknown keys are rejected on
    construction, then each getter checks one key's type and range."""

    def __init__(self, value, where: str, allowed: Sequence[str]):
        if not isinstance(value, dict):
            raise TaskError(f"{where} must be a table, got {type_name(value)}")
        self.value, self.where, self.allowed = value, where, tuple(allowed)
        for key in value:
            if key not in self.allowed:
                raise TaskError(f"{where}: unknown key {key!r}{closest(key, self.allowed)}; "
                                f"valid keys: {names_list(self.allowed)}")

    def key(self, name: str) -> str:
        return f"{self.where}.{name}"

    def has(self, name: str) -> bool:
        return name in self.value

    def raw(self, name: str, default=None, required: bool = False):
        if self.value.get(name) is None:  # a dict task may hold None: read as absent
            if required:
                raise TaskError(f"{self.where}: missing key {name!r}")
            return default
        return self.value[name]

    def string(self, name: str, default=None, required=False, choices=None):
        v = self.raw(name, default, required)
        if v is None:
            return v
        if not isinstance(v, str):
            raise TaskError(f"{self.key(name)} must be a string, got {type_name(v)} {v!r}")
        if choices is not None and v not in choices:
            raise TaskError(f"{self.key(name)}: unknown value {v!r}{closest(v, choices)}; "
                            f"valid: {names_list(choices)}")
        return v

    def integer(self, name: str, default=None, required=False, minimum=None):
        v = self.raw(name, default, required)
        if v is None:
            return v
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        if not isinstance(v, int) or isinstance(v, bool):
            raise TaskError(f"{self.key(name)} must be an integer, got {type_name(v)} {v!r}")
        if minimum is not None and v < minimum:
            raise TaskError(f"{self.key(name)} must be >= {minimum}, got {v}")
        return v

    def number(self, name: str, default=None, required=False, positive=False, nonnegative=False):
        v = self.raw(name, default, required)
        if v is None:
            return v
        return as_number(v, self.key(name), positive=positive, nonnegative=nonnegative, error=TaskError)

    def boolean(self, name: str, default=None):
        v = self.raw(name, default)
        if v is not None and not isinstance(v, bool):
            raise TaskError(f"{self.key(name)} must be true or false, got {type_name(v)} {v!r}")
        return v

    def strings(self, name: str, default=()):
        v = self.raw(name, default)
        if not isinstance(v, (list, tuple)) or not all(isinstance(s, str) for s in v):
            raise TaskError(f"{self.key(name)} must be a list of strings, got {v!r}")
        return tuple(v)

    def vector(self, name: str, n: int | None = None, default=None, required=False, allow_inf=False):
        v = self.raw(name, default, required)
        if v is None:
            return v
        return table_vector(v, self.key(name), n, allow_inf=allow_inf)


def kind_table(value, where: str, noun: str, kinds: dict, keys_of) -> tuple["TaskTable", str]:
    """(the checked table, its kind) of a table whose `kind` picks an entry of `kinds`;
    keys_of(entry) gives the keys that kind allows. TaskError for a non-table or an
    unknown kind, naming the valid kinds."""
    if not isinstance(value, dict):
        raise TaskError(f"{where} must be a table, got {type_name(value)}")
    kind = value.get("kind")
    if kind not in kinds:
        raise TaskError(f"{where}.kind: unknown {noun} kind {kind!r}{closest(str(kind), kinds)}; "
                        f"valid kinds: {names_list(kinds)}")
    return TaskTable(value, f"{where} ({kind})", keys_of(kinds[kind])), kind


def table_vector(v, where: str, n: int | None = None, allow_inf: bool = False) -> np.ndarray:
    """A TOML list of numbers (not strings or booleans numpy would convert) as a vector."""
    if not isinstance(v, (list, tuple)) or not all(is_number(x) for x in v):
        raise TaskError(f"{where} must be a list of numbers, got {_short(v)}")
    return as_vector(v, where, n, allow_inf=allow_inf, error=TaskError)


def table_rotation(v, where: str):
    """'initial' or a 3x3 rotation matrix (list of 3 rows)."""
    if isinstance(v, str):
        if v != "initial":
            raise TaskError(f"{where}: unknown value {v!r}; give \"initial\" (the frame's "
                            "orientation at q0) or a 3x3 rotation matrix (list of 3 rows)")
        return v
    if not (isinstance(v, (list, tuple)) and len(v) == 3
            and all(isinstance(row, (list, tuple)) for row in v)):
        raise TaskError(f"{where} must be \"initial\" or a 3x3 rotation matrix (list of 3 rows of 3 numbers), got {v!r}")
    R = np.array([table_vector(row, f"{where} row {i + 1}", 3) for i, row in enumerate(v)])
    return as_rotation(R, where, error=TaskError)


def unique_name(given, default: str, taken, where: str, what: str) -> str:
    """The name of a table among its kind's (costs, constraints): `given` if set (an error
    when `taken` holds it already), else `default` numbered default_2, default_3, ...
    past the names taken."""
    if given is not None:
        if given in taken:
            raise TaskError(f"{where}.name: the name {given!r} is used by another {what}")
        return given
    name, k = default, 2
    while name in taken:
        name, k = f"{default}_{k}", k + 1
    return name


# -- command-line option values ------------------------------------------------------------------
def option_value(kind: type, low: float, low_open: bool = False) -> Callable[[str], float]:
    """An argparse `type` for option values of `kind` (int or float) >= low (> low with
    low_open); a bad value is argparse's one-line error naming what is allowed."""
    allowed = f"{'an integer' if kind is int else 'a number'} {'>' if low_open else '>='} {low:g}"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}") from None
        if not (value > low if low_open else value >= low) or (kind is float and not math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}")
        return value

    return parse
