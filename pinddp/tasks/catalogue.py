"""The bundled task catalogue: robots/NAME.toml, one default task per robot.

The wheel ships the top-level robots/ folder as pinddp/robots/; a source checkout reads
robots/ beside the package."""
from __future__ import annotations

import pathlib

from ..errors import InputError

__all__ = ["catalogue_dir", "bundled_tasks"]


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
