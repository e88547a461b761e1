"""One exception hierarchy: every error pinddp raises on purpose is a PinddpError.

Messages say what was given and what is allowed, so the CLI can print them as one line.
"""
from __future__ import annotations

import difflib

__all__ = [
    "PinddpError",
    "InputError",
    "RobotNotFound",
    "FrameNotFound",
    "JointNotFound",
    "TaskError",
    "SolverError",
    "closest",
    "names_list",
]


class PinddpError(Exception):
    """Base class of every error pinddp raises deliberately."""


class InputError(PinddpError, ValueError):
    """A value given to the API has the wrong shape, type or range."""


class RobotNotFound(InputError):
    """A robot name that example-robot-data / the catalogue does not know."""


class FrameNotFound(InputError):
    """A frame name that the robot model does not have."""


class JointNotFound(InputError):
    """A joint name that the robot model does not have."""


class TaskError(InputError):
    """A task file or task dict is malformed (unknown key, wrong type, ...)."""


class SolverError(PinddpError):
    """A solver was configured or called wrongly (not: a solve that did not converge)."""


def closest(name: str, valid) -> str:
    """' (did you mean X?)' when a close valid name exists, else ''."""
    match = difflib.get_close_matches(str(name), [str(v) for v in valid], n=1)
    return f" (did you mean {match[0]!r}?)" if match else ""


def names_list(valid, limit: int = 60) -> str:
    """Comma-separated valid names, shortened past `limit` entries."""
    valid = [str(v) for v in valid]
    text = ", ".join(valid[:limit])
    if len(valid) > limit:
        text += f", ... ({len(valid) - limit} more)"
    return text
