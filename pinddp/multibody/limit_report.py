"""How far a trajectory goes past the robot's URDF limits, constrained or not: per kind
(joint position [rad or m], joint velocity [rad/s or m/s], joint torque [N m or N]) the
largest excess over the model's limits, with the joint and the knot where it happens
(`limit_excess`). The console summary, `--json` and the HTML report show it
(docs/design.md section 3), so a task without limit constraints still says what it breaks.

The limits are the model's (Pinocchio's reading of the URDF): lowerPositionLimit /
upperPositionLimit on joints whose configuration is a plain vector (nq == nv: revolute,
prismatic; continuous joints and free flyers have none), +-velocityLimit, +-effortLimit.
A limit that is not finite, at or above 1e10 in magnitude (Pinocchio's "no limit"), or that
the URDF left out (velocity / effort <= 0, position lower >= upper: Pinocchio reads a
missing <limit> as 0) is no limit. Torques are those of the task's dynamics
(`joint_torques`): S u under forward and contact dynamics (u are the actuator torques),
RNEA(q, v, u) under inverse dynamics (u are the accelerations); a gait's torques are those
of its first knot's actuation (the same S at every knot).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["LIMIT_KINDS", "joint_torques", "urdf_limits", "limit_excess", "describe_excess",
           "format_limit_excess"]

LIMIT_KINDS = ("position", "velocity", "torque")
_NO_LIMIT = 1e10
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")  # [m], others [rad]
_UNITS = {"position": ("rad", "m"), "velocity": ("rad/s", "m/s"), "torque": ("N m", "N")}


def joint_torques(model, dynamics, xs, us) -> np.ndarray:
    """(T, nv) joint torques [N m or N] of the controls us (T, nu) along xs (T+1, nx) under
    `dynamics` (a pinddp.multibody dynamics model): RNEA(q, v, u) under inverse dynamics,
    else S u (forward, contact and impulse dynamics: a gait has zero u at its impulse knots)."""
    xs, us = np.asarray(xs, dtype=float), np.asarray(us, dtype=float)
    if dynamics.kind != "inverse":
        return us @ dynamics.actuation.S.T
    data, nq = model.createData(), model.nq
    return np.array([pin.rnea(model, data, xs[t, :nq], xs[t, nq:], us[t]) for t in range(len(us))]).reshape(
        len(us), model.nv)


def _coordinates(model, by_velocity: bool) -> list[tuple[str, bool]]:
    """(name, is_prismatic) of each configuration (or velocity) coordinate; a joint with
    several coordinates names them joint[k]."""
    out = []
    for j in range(1, model.njoints):
        jm, name = model.joints[j], model.names[j]
        n = jm.nv if by_velocity else jm.nq
        prismatic = jm.shortname() in _PRISMATIC
        out += [(name if n == 1 else f"{name}[{k}]", prismatic) for k in range(n)]
    return out


def urdf_limits(model) -> dict:
    """{kind: (lower, upper)} of LIMIT_KINDS: (nq,) position bounds, (nv,) velocity and
    torque bounds, with -inf / inf where the model has no limit (see the module docstring)."""
    lo_q, hi_q = np.array(model.lowerPositionLimit, dtype=float), np.array(model.upperPositionLimit, dtype=float)
    plain = np.zeros(model.nq, dtype=bool)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == jm.nv:
            plain[jm.idx_q: jm.idx_q + jm.nq] = True
    given = plain & (lo_q < hi_q)
    lo_q = np.where(given & np.isfinite(lo_q) & (np.abs(lo_q) < _NO_LIMIT), lo_q, -np.inf)
    hi_q = np.where(given & np.isfinite(hi_q) & (np.abs(hi_q) < _NO_LIMIT), hi_q, np.inf)
    out = {"position": (lo_q, hi_q)}
    for kind, values in (("velocity", model.velocityLimit), ("torque", model.effortLimit)):
        v = np.array(values, dtype=float)
        m = np.where(np.isfinite(v) & (v > 0) & (v < _NO_LIMIT), v, np.inf)
        out[kind] = (-m, m)
    return out


def _excess(values, lower, upper, coords, kind) -> dict:
    """The largest excess of values (N, n) over [lower, upper] (n,), with its joint and knot."""
    limited = np.isfinite(lower) | np.isfinite(upper)
    if not limited.any():
        return {"value": None, "joint": None, "knot": None, "unit": None}
    with np.errstate(invalid="ignore"):  # inf - inf cannot happen: one side is finite
        over = np.maximum(values - upper, lower - values)[:, limited]
    names = [c for c, keep in zip(coords, limited) if keep]
    knot, col = np.unravel_index(int(np.argmax(over)), over.shape) if over.size else (0, 0)
    value = float(over[knot, col]) if over.size else 0.0
    if not value > 0:  # inside (or at) every limit
        return {"value": 0.0, "joint": None, "knot": None, "unit": None}
    name, prismatic = names[col]
    return {"value": value, "joint": name, "knot": int(knot), "unit": _UNITS[kind][int(prismatic)]}


def limit_excess(model, dynamics, xs, us) -> dict:
    """{kind: {"value", "joint", "knot", "unit"}} for kind in LIMIT_KINDS: value = the
    largest excess [rad or m | rad/s or m/s | N m or N] of the trajectory xs (T+1, nx),
    us (T, nu) over the model's URDF limits (0.0 inside them; None when the model has no
    limit of that kind), joint (a coordinate name) and knot where it is largest (None when
    the value is not positive). Positions and velocities at the T+1 knots of xs, torques
    (joint_torques) at the T running knots."""
    xs = np.asarray(xs, dtype=float)
    nq = model.nq
    lim = urdf_limits(model)
    series = {"position": xs[:, :nq], "velocity": xs[:, nq:], "torque": joint_torques(model, dynamics, xs, us)}
    return {kind: _excess(series[kind], *lim[kind], _coordinates(model, kind != "position"), kind)
            for kind in LIMIT_KINDS}


def describe_excess(entry: dict | None) -> str:
    """One kind's entry of limit_excess as text: "0.301 rad (panda_joint6 at knot 30)",
    "0" (inside the limits) or "no URDF limit"."""
    if not entry or entry.get("value") is None:
        return "no URDF limit"
    if entry["value"] > 0:
        return f"{entry['value']:.3g} {entry['unit']} ({entry['joint']} at knot {entry['knot']})"
    return "0"


def format_limit_excess(excess: dict) -> str:
    """One line of limit_excess's dict: "URDF limit excess: position 0.301 rad
    (panda_joint6 at knot 30), velocity 0, torque no URDF limit"."""
    return "URDF limit excess: " + ", ".join(f"{kind} {describe_excess(excess.get(kind))}"
                                             for kind in LIMIT_KINDS)
