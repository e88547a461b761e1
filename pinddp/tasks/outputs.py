"""Output files written whole or not at all, checked before a solve, and strict JSON.

Every file pinddp writes (the CLI's --json, --save, --html, --plot, the batch's files) goes
through `atomic_path`: the writer writes a temporary file beside the target (same folder,
so the rename stays on one file system), which is flushed to disk and renamed over the
target only once complete. A write cut short (disk full, a file-size limit, Ctrl-C) removes
the temporary file and leaves the previous target untouched.

Strict JSON (docs/design.md section 3): no NaN / Infinity. `strict` replaces each
non-finite float by null and names it in a "nonfinite" member of the object that holds it,
{"cost": null, "nonfinite": {"cost": "inf"}} (a list member: {"key": {"3": "nan"}});
`unstrict` puts the floats back.

    with atomic_path("out.png") as tmp:   # tmp: a pathlib.Path ending in .png
        fig.savefig(tmp)
    atomic_write_text("out.json", dumps_strict(doc))
    check_output_path("out.json", "--json")      # InputError naming it if it cannot be written
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import pathlib
import signal
import tempfile
import threading

from ..errors import InputError

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "check_output_path",
           "strict", "unstrict", "dumps_strict", "NONFINITE", "ctrl_c_interrupts"]

NONFINITE = "nonfinite"  # the member that names the nulls standing for non-finite floats
_UMASK = os.umask(0o022)  # read once (os.umask can only be read by setting it), put back
os.umask(_UMASK)
_FLOATS = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside `path` (same suffix, for writers that read it) to write
    to; on success it is fsync'ed and renamed over `path`, on any exception removed."""
    out = pathlib.Path(path).expanduser()
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.tmp-", suffix=out.suffix, dir=out.parent)
    os.close(fd)
    tmp = pathlib.Path(name)
    # mkstemp makes it private (0600): give it the target's mode, or a new file's
    os.chmod(tmp, out.stat().st_mode & 0o7777 if out.is_file() else 0o666 & ~_UMASK)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:  # the data on disk before the rename makes it visible
            os.fsync(fh.fileno())
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path, data: bytes) -> None:
    """Write `data` to `path` whole (atomic_path)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)


def atomic_write_text(path, text: str) -> None:
    """Write `text` (UTF-8) to `path` whole (atomic_path)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def check_output_path(path, option: str) -> pathlib.Path:
    """The output file `path` of `option` (e.g. "--json"), or InputError naming both when
    it cannot be written: a directory, a missing folder or one that is a file, a folder
    where no file can be created (tried: permissions alone do not tell, e.g. for root)."""
    out = pathlib.Path(path).expanduser()
    where = f"{option} {str(path)!r}"
    if out.is_dir():
        raise InputError(f"{where} is a directory; give a file name")
    parent = out.parent
    if not parent.exists():
        raise InputError(f"{where}: folder {str(parent)!r} does not exist")
    if not parent.is_dir():
        raise InputError(f"{where}: {str(parent)!r} is a file, not a folder")
    try:
        fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".check", dir=parent)
    except OSError as exc:
        raise InputError(f"{where}: cannot create a file in {str(parent)!r} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(name)  # (an existing read-only target is no obstacle: it is replaced, not opened)
    return out


def strict(value):
    """`value` (dicts, lists, tuples, numbers, strings, numpy scalars / arrays) as strict-JSON
    values: every non-finite float null and flagged in its object's "nonfinite" member."""
    if isinstance(value, dict):
        out, flags = {}, {}
        for key, v in value.items():
            out[str(key)] = strict(v)
            flag = _flag(v)
            if flag is not None:
                flags[str(key)] = flag
        if flags:
            out[NONFINITE] = flags
        return out
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return strict(value.tolist())
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _flag(v):
    """The "nonfinite" entry of a member v: "inf" / "-inf" / "nan", {index: ...} for a list."""
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, float):
        return None if math.isfinite(v) else str(v)
    if isinstance(v, (list, tuple)):
        flags = {str(i): str(x) for i, x in enumerate(v) if isinstance(x, float) and not math.isfinite(x)}
        return flags or None
    return None


def unstrict(value):
    """The inverse of `strict`: the flagged nulls back to their non-finite floats."""
    if isinstance(value, list):
        return [unstrict(v) for v in value]
    if not isinstance(value, dict):
        return value
    flags = value.get(NONFINITE)
    out = {k: unstrict(v) for k, v in value.items() if not (k == NONFINITE and isinstance(flags, dict))}
    for key, flag in (flags.items() if isinstance(flags, dict) else ()):
        if isinstance(flag, str) and out.get(key) is None and flag in _FLOATS:
            out[key] = _FLOATS[flag]
        elif isinstance(flag, dict) and isinstance(out.get(key), list):
            for i, f in flag.items():
                if str(i).isdigit() and int(i) < len(out[key]) and f in _FLOATS:
                    out[key][int(i)] = _FLOATS[f]
    return out


def dumps_strict(value, **kw) -> str:
    """json.dumps of `strict(value)` (allow_nan=False: a stray non-finite raises)."""
    return json.dumps(strict(value), allow_nan=False, **kw)


@contextlib.contextmanager
def ctrl_c_interrupts():
    """Ctrl-C raises KeyboardInterrupt inside the block, whatever SIGINT's disposition was
    inherited (a shell starts background jobs with SIGINT ignored, and Python then keeps
    it ignored), so that `pinddp batch` and `pinddp suite` stop in order and write what
    they have."""
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
