"""Checks at the API boundary: numbers and arrays in, InputError (naming the value and
what is allowed) out, so that no TypeError/ValueError from numpy or float() leaks."""
from __future__ import annotations

import numbers

import numpy as np

from .errors import InputError

__all__ = ["as_float", "as_int", "as_array", "first_non_finite"]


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
