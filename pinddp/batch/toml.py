"""A small TOML writer for task dicts: the inverse of `tomllib.loads` on the values task
files use (strings, integers, floats, booleans, arrays, tables, arrays of tables).

    text = dumps({"robot": {"model": "panda"}, "cost": [{"kind": "state", "weight": 0.1}]})
    assert tomllib.loads(text) == {...the same dict...}

Floats are written with `repr`, which round-trips every finite double exactly (and inf /
nan as TOML's inf / nan), so a task written here re-solves bit for bit.
"""
from __future__ import annotations

import math
import numbers
import re

from ..errors import InputError

__all__ = ["dumps"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def dumps(doc: dict, header: str = "") -> str:
    """The TOML text of `doc` (a dict of TOML values); `header`: comment lines put first."""
    if not isinstance(doc, dict):
        raise InputError(f"a TOML document is a dict, got {type(doc).__name__}")
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    _table(doc, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _table(doc: dict, path: list, lines: list) -> None:
    """Key/values of `doc` first, then its sub-tables and arrays of tables (TOML's order rule)."""
    nested = []
    for key, value in doc.items():
        if isinstance(value, dict) or _is_table_array(value):
            nested.append((key, value))
        else:
            lines.append(f"{_key(key)} = {_value(value, path + [key])}")
    for key, value in nested:
        sub = path + [key]
        name = ".".join(_key(k) for k in sub)
        if isinstance(value, dict):
            scalars = any(not (isinstance(v, dict) or _is_table_array(v)) for v in value.values())
            if scalars or not value:  # a table holding only tables needs no header of its own
                lines += ["", f"[{name}]"]
            _table(value, sub, lines)
        else:
            for item in value:
                lines += ["", f"[[{name}]]"]
                _table(item, sub, lines)


def _key(key) -> str:
    if not isinstance(key, str):
        raise InputError(f"TOML keys are strings, got {key!r} ({type(key).__name__})")
    return key if _BARE_KEY.match(key) else _string(key)


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:  # control characters must be escaped
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v, path: list) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, numbers.Integral):  # numpy integers too
        return str(int(v))
    if isinstance(v, numbers.Real) and not isinstance(v, numbers.Integral):
        v = float(v)  # numpy floats: repr(np.float64) is not a TOML number
        if math.isnan(v):
            return "nan"
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, path) for x in v) + "]"
    if isinstance(v, dict):  # inside an array: an inline table
        return "{" + ", ".join(f"{_key(k)} = {_value(x, path + [k])}" for k, x in v.items()) + "}"
    where = ".".join(str(p) for p in path)
    raise InputError(f"{where}: TOML has no value of type {type(v).__name__} ({v!r}); "
                     "allowed: string, integer, float, boolean, list, table")
