"""The [[phase]] tables of a task file: a contact sequence written by hand, for gaits the
[gait] generators do not know (docs/design.md section 2). With `[gait] kind = "phases"`
(keys feet, dt, reference and step_height, the phases' default apex), each table is one
pinddp.multibody.gaits.Phase, built with the generators' knots, costs and weights:

    [[phase]]
    knots = 10                                   # >= 1
    contacts = ["LF_FOOT", "RH_FOOT"]            # the feet on the ground ([] : a flight)
    swing = { RF_FOOT = [0.1, 0.0, 0.0], LH_FOOT = [0.1, 0.0, 0.0] }   # [m] feet in the air
    height = 0.1                                 # apex [m] of the swing (default step_height)
    com = [0.05, 0.0, 0.0]                       # optional: the CoM reference's move [m]

Feet in the air without a swing entry step in place; a touch-down between phases adds the
impulse knot; the last phase ends the problem (docs/design.md section 2 has the rules).
Four feet build a quadruped's knots (point feet, LF RF LH RH), two a biped's (6D soles,
right left).
"""
from __future__ import annotations

from ..errors import TaskError, names_list
from ..multibody.gaits import BipedGait, Phase, QuadrupedGait
from ..validation import TaskTable, table_vector, type_name

__all__ = ["PHASES", "PHASE_GAIT_KEYS", "PHASE_KEYS", "phase_builder", "parse_phases"]

PHASES = "phases"  # the [gait] kind of a hand-written contact sequence
PHASE_GAIT_KEYS = ("kind", "feet", "dt", "reference", "step_height")
PHASE_KEYS = ("knots", "contacts", "swing", "height", "com")
_BUILDERS = {4: QuadrupedGait, 2: BipedGait}


def phase_builder(feet, where: str) -> type:
    """The gait class of `feet`: QuadrupedGait for 4 feet, BipedGait for 2; TaskError else."""
    if len(feet) not in _BUILDERS:
        raise TaskError(f"{where}.feet must name 4 foot frames [LF, RF, LH, RH] (a quadruped) or 2 "
                        f"[right, left] (a biped) for kind = {PHASES!r}, got {len(feet)}: {list(feet)}")
    return _BUILDERS[len(feet)]


def parse_phases(tables, feet, height: float, src: str) -> tuple:
    """The [[phase]] tables of task file `src` as Phases, checked against `feet` (names);
    height: the default apex [m] ([gait].step_height)."""
    if tables is None:
        raise TaskError(f"{src}: [gait] kind = {PHASES!r} needs [[phase]] tables (the contact sequence)")
    if not isinstance(tables, list) or not tables:
        raise TaskError(f"{src}: 'phase' must be a non-empty array of tables ([[phase]]), got {type_name(tables)}")
    return tuple(_phase(t, f"{src}: [[phase]] #{i + 1}", feet, height) for i, t in enumerate(tables))


def _phase(value, where: str, feet, height: float) -> Phase:
    t = TaskTable(value, where, PHASE_KEYS)
    knots = t.integer("knots", required=True, minimum=1)
    t.raw("contacts", required=True)
    contacts = t.strings("contacts")
    for foot in contacts:
        _foot(foot, t.key("contacts"), feet)
    if len(set(contacts)) != len(contacts):
        raise TaskError(f"{t.key('contacts')} names a foot twice: {list(contacts)}")
    swing = t.raw("swing", {})
    if not isinstance(swing, dict):
        raise TaskError(f"{t.key('swing')} must be a table {{FOOT = [dx, dy, dz]}}, got {type_name(swing)}")
    moves = {}
    for foot, d in swing.items():
        _foot(foot, t.key("swing"), feet)
        if foot in contacts:
            raise TaskError(f"{t.key('swing')}.{foot}: the foot is in contacts; swing moves a foot in the air "
                            f"(in the air here: {names_list([f for f in feet if f not in contacts]) or 'none'})")
        moves[foot] = table_vector(d, f"{t.key('swing')}.{foot}", 3)
    return Phase(knots, tuple(f for f in feet if f in contacts), moves,
                 t.number("height", height, nonnegative=True), t.vector("com", 3))


def _foot(name, where: str, feet) -> None:
    if name not in feet:
        raise TaskError(f"{where}: {name!r} is not one of [gait].feet: {names_list(feet)}")
