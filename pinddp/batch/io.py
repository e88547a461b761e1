"""The batch's files: written atomically (pinddp.tasks.outputs: a temporary file in the same
folder, then `os.replace`), so a reader (or a resumed batch) sees each file whole or not at all.

index.jsonl is the one file that grows: each row is one complete line given to a single
`write` on an O_APPEND descriptor and fsync'ed; a crash can leave at most a partial last
line, which `read_index` drops (and `repair_index` removes, atomically).
"""
from __future__ import annotations

import io
import json
import os
import pathlib

import numpy as np

from ..tasks.outputs import atomic_write_bytes, atomic_write_text, strict

__all__ = ["atomic_write_bytes", "atomic_write_text", "save_trajectory", "append_row",
           "read_index", "repair_index", "strict_json_row"]


def save_trajectory(path: pathlib.Path, xs: np.ndarray, us: np.ndarray) -> None:
    """An .npz with xs (T+1, nx) and us (T, nu), written atomically."""
    buf = io.BytesIO()
    np.savez(buf, xs=np.asarray(xs, dtype=float), us=np.asarray(us, dtype=float))
    atomic_write_bytes(path, buf.getvalue())


def strict_json_row(row: dict) -> str:
    """One JSON line without NaN/Infinity: a non-finite float becomes null, named in the
    "nonfinite" member of its object (pinddp.tasks.outputs.strict), e.g.
    {"cost": null, "nonfinite": {"cost": "nan"}}."""
    return json.dumps(strict(row), allow_nan=False, separators=(",", ":"))


def append_row(path: pathlib.Path, row: dict) -> None:
    """Append one row to index.jsonl as a single write of a whole line, fsync'ed."""
    line = (strict_json_row(row) + "\n").encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def read_index(path: pathlib.Path) -> list[dict]:
    """The complete rows of index.jsonl (none if it is missing); a partial last line
    (no newline: the batch was killed while writing it) is left out."""
    path = pathlib.Path(path)
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines(keepends=True):
        if not line.endswith("\n"):
            break
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a torn line in the middle (a second writer): its solve is redone
    return rows


def repair_index(path: pathlib.Path) -> list[dict]:
    """`read_index`, and rewrite the file (atomically) when it held a partial or torn line."""
    path = pathlib.Path(path)
    rows = read_index(path)
    if path.is_file():
        text = "".join(json.dumps(r, allow_nan=False, separators=(",", ":")) + "\n" for r in rows)
        if text != path.read_text(encoding="utf-8"):
            atomic_write_text(path, text)
    return rows
