"""Seeded fuzz cases that reach the solver (tests/test_fuzz.py).

A family is a function `family(rng, tmp) -> (description, run)`: rng a numpy Generator
seeded by the test, tmp a directory for files, run() builds and solves and returns
(problem, result). Most draws are valid problems with random weights, targets, horizons,
integrators, dynamics, solvers and warm starts, so that they run real iterations; some
carry one corrupted field (a wrong type, shape, sign, NaN, inf, a huge number).

`outcome` runs a case and checks the property every case must have: either a PinddpError
with a one-line message, or a result whose cost equals the cost recomputed from its
(xs, us) on a fresh ProblemData (1e-9 relative), whose max_gap equals the recomputed
gaps, and which is finite (xs, us, cost) unless its status says "non_finite".
"""
from __future__ import annotations

import dataclasses
import pathlib
import xml.etree.ElementTree as ET

import example_robot_data
import numpy as np

from pinddp.errors import PinddpError
from pinddp.solvers import SOLVERS, STATUSES, SolverOptions
from pinddp.tasks.loader import load_task

UR5_Q0 = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
UR5_TOOL = np.array([0.4, 0.3, 0.4])  # near the reach of the bundled ur5 task
FEET = ["LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"]
PENDULUM_URDF = (pathlib.Path(example_robot_data.getModelPath("double_pendulum_description/urdf/double_pendulum_simple.urdf"))
                 / "double_pendulum_description" / "urdf" / "double_pendulum_simple.urdf")

# values that replace one field of a valid table: wrong types, shapes, signs, non-finite, huge
WEIRD = [None, "", "nan", "x", 0, -1, 10 ** 30, True, 0.0, -0.0, -2.5, 1e308, -1e308, float("nan"),
         float("inf"), -float("inf"), 5e-324, [], {}, [1.0], [0.0, 0.0, 0.0], [float("nan")] * 3,
         [1e308] * 3, [[1.0, 2.0], [3.0]], ["a", "b"], [{}], {"kind": "state"}]


@dataclasses.dataclass
class Outcome:
    """What one case gave: kind "error" (a PinddpError) or "result"; iterations, status."""

    description: str
    kind: str
    iterations: int = 0
    status: str = ""
    message: str = ""


def weird(rng):
    return WEIRD[int(rng.integers(len(WEIRD)))]


def loguniform(rng, low: float, high: float) -> float:
    return float(np.exp(rng.uniform(np.log(low), np.log(high))))


def corrupt(rng, table: dict, keys) -> str:
    """Replace (or delete, or add) one of `keys` of `table` by a weird value; what was done."""
    key = keys[int(rng.integers(len(keys)))]
    if rng.random() < 0.15:
        table.pop(key, None)
        return f"deleted {key}"
    table[key] = weird(rng)
    return f"{key} = {table[key]!r}"


def outcome(description: str, run) -> Outcome:
    """Run one case and check its property (AssertionError naming the case otherwise)."""
    try:
        problem, res = run()
    except PinddpError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, f"{description}: error message not one line: {msg!r}"
        return Outcome(description, "error", message=msg)
    check_result(description, problem, res)
    return Outcome(description, "result", res.iterations, res.status, res.message)


def check_result(description: str, problem, res) -> None:
    """The reported cost and max_gap against a fresh evaluation of (xs, us)."""
    where = f"{description}: status {res.status}, {res.iterations} iterations"
    assert res.status in STATUSES and res.converged == (res.status == "converged"), where
    assert res.xs.shape == (problem.T + 1, problem.state.nx) and res.us.shape == (problem.T, problem.nu), where
    finite = np.isfinite(res.xs).all() and np.isfinite(res.us).all() and np.isfinite(res.cost)
    if res.status == "non_finite":
        assert res.message and not res.converged, where
        if not finite:
            return
    assert finite, f"{where}: a non-finite result reported as {res.status!r}"
    fresh = problem.create_data()
    cost = problem.calc(fresh, res.xs, res.us)
    gap = float(np.abs(fresh.fs).max())
    if res.status == "non_finite" and not np.isfinite([cost, gap, res.max_gap]).all():
        return  # finite xs, us whose evaluation is not (e.g. a model with NaN): as reported
    assert abs(cost - res.cost) <= 1e-9 * max(1.0, abs(cost)), f"{where}: reported cost {res.cost!r}, recomputed {cost!r}"
    close = abs(gap - res.max_gap) <= 1e-9 * (1.0 + float(np.abs(res.xs).max()))  # round-off of xs
    # velocities of 1e8 (a huge warm start): ABA and its derivatives (the solver's linearization)
    # round differently, RK4 compounds it; both must still see a huge gap
    assert close or (gap > 1e6 and res.max_gap > 1e6), f"{where}: reported max_gap {res.max_gap!r}, recomputed {gap!r}"


def solved(doc: dict, solver: str | None = None, xs=None, us=None):
    """(problem, result) of a task dict."""
    task = load_task(doc)
    problem, s = task.build(solver)
    return problem, s.solve(xs, us)


# -- task tables ---------------------------------------------------------------------------
def arm_doc(rng, robot: str) -> dict:
    """A valid pendulum swing or ur5 reach with random weights, targets and horizon."""
    T = int(rng.integers(8, 25))
    problem = {"T": T, "dt": float(rng.choice([0.01, 0.02])), "integrator": str(rng.choice(["euler", "rk4"])),
               "dynamics": "forward"}
    state = {"kind": "state", "weight": loguniform(rng, 1e-3, 1.0), "terminal_weight": loguniform(rng, 1.0, 1e3)}
    control = {"kind": "control", "weight": loguniform(rng, 1e-4, 1e-1)}
    if robot == "double_pendulum":
        robot_t = {"model": robot, "q0": [float(rng.uniform(2.0, 3.14)), float(rng.uniform(-0.5, 0.5))]}
        state["reference"] = [float(v) for v in rng.uniform(-0.5, 0.5, 2)] + [0.0, 0.0]
        costs = [state, control]
    else:
        robot_t = {"model": robot, "q0": list(UR5_Q0)}
        target = {"kind": "frame_translation", "frame": "tool0",
                  "translation": [float(v) for v in UR5_TOOL + rng.uniform(-0.1, 0.1, 3)],
                  "weight": loguniform(rng, 0.1, 10.0), "terminal_weight": loguniform(rng, 10.0, 1e3)}
        costs = [target, state, control]
    name = str(rng.choice(["fddp", "ddp"]))
    solver = {"name": name, "max_iter": int(rng.integers(5, 12)), "second_order": bool(name == "ddp" and rng.random() < 0.3)}
    return {"robot": robot_t, "problem": problem, "cost": costs, "solver": solver}


def cost_tables(rng, tmp):
    """Random cost weights and targets, forward / inverse dynamics, one field corrupted in 30 %."""
    doc = arm_doc(rng, str(rng.choice(["double_pendulum", "ur5"])))
    if rng.random() < 0.3:
        doc["problem"]["dynamics"] = "inverse"
    what = "valid"
    if rng.random() < 0.3:
        table = doc["cost"][int(rng.integers(len(doc["cost"])))]
        what = corrupt(rng, table, [k for k in table if k != "kind"] + ["weight"])
    elif rng.random() < 0.15:
        what = corrupt(rng, doc["problem"], ["T", "dt", "integrator", "dynamics"])
    elif rng.random() < 0.05:  # a gait's impact knot, not a time step: refused
        doc["problem"]["integrator"], what = "impulse", "integrator impulse"
    return f"costs {doc['robot']['model']} {doc['problem']} ({what})", lambda: solved(doc)


def _limit_bounds(rng, centre, spread: float, n: int) -> dict:
    width = rng.uniform(0.2, 1.0) * spread
    return {"lower": [float(c - width) for c in centre[:n]], "upper": [float(c + width) for c in centre[:n]]}


def _constraint(rng, q0) -> dict:
    kind = str(rng.choice(["joint_position_limits", "joint_velocity_limits", "torque_limits", "frame_box",
                           "terminal_frame_translation", "obstacle", "obstacle"]))
    c = {"kind": kind}
    if kind == "joint_position_limits" and rng.random() < 0.5:
        c.update(_limit_bounds(rng, q0, 2.0, 6))
    elif kind == "joint_velocity_limits":
        c["upper"] = [loguniform(rng, 0.5, 5.0)] * 6
        c["lower"] = [-v for v in c["upper"]]
    elif kind == "torque_limits" and rng.random() < 0.5:
        c.update(_limit_bounds(rng, np.zeros(6), loguniform(rng, 20.0, 200.0), 6))
    elif kind == "frame_box":
        c.update(frame="tool0", lower=[-0.2, -0.2, 0.0], upper=[float(v) for v in UR5_TOOL + rng.uniform(0.1, 0.4, 3)])
    elif kind == "terminal_frame_translation":
        c.update(frame="tool0", translation=[float(v) for v in UR5_TOOL + rng.uniform(-0.1, 0.1, 3)])
    elif kind == "obstacle":
        c.update(shape="sphere", center=[float(v) for v in UR5_TOOL * 0.7 + rng.uniform(-0.1, 0.1, 3)],
                 radius=float(rng.uniform(0.02, 0.1)),
                 spheres=[{"frame": "tool0", "radius": float(rng.uniform(0.02, 0.06))}])
        if rng.random() < 0.4:
            c.update(shape="box", size=[float(v) for v in rng.uniform(0.05, 0.2, 3)])
            c.pop("radius")
    return c


def constraint_tables(rng, tmp):
    """ur5 reaches under 1-3 random constraint / obstacle tables (the AL); one field corrupted in 30 %."""
    doc = arm_doc(rng, "ur5")
    doc["solver"].update(name="fddp", second_order=False, max_iter=int(rng.integers(8, 16)))
    doc["problem"]["T"] = int(rng.integers(8, 16))
    doc["constraint"] = [_constraint(rng, UR5_Q0) for _ in range(int(rng.integers(1, 4)))]
    what = "valid"
    if rng.random() < 0.25:  # [solver.al]: a random option at a random value
        doc["solver"]["al"] = {str(rng.choice(["mu_init", "mu_factor", "max_rounds", "tol_violation",
                                               "round_fraction"])): float(loguniform(rng, 1e-3, 1e3))}
        what = f"al {doc['solver']['al']}"
    if rng.random() < 0.3:
        table = doc["constraint"][int(rng.integers(len(doc["constraint"])))]
        what = corrupt(rng, table, list(table) + ["knots", "margin", "lower"])
    return f"constraints {doc['constraint']} ({what})", lambda: solved(doc)


# -- the Python API ------------------------------------------------------------------------
def anymal_doc(rng, kind: str | None = None) -> dict:
    """A short anymal gait (few knots): contacts, impulses, a floating base."""
    kind = kind or str(rng.choice(["trotting", "pacing", "bounding", "walking", "jumping"]))
    gait = {"kind": kind, "feet": list(FEET), "dt": 0.02}
    if kind == "jumping":
        gait.update(jump_height=float(rng.uniform(0.05, 0.15)), jump_length=[float(rng.uniform(0.0, 0.1)), 0.0, 0.0],
                    ground_knots=int(rng.integers(4, 7)), flying_knots=int(rng.integers(3, 5)))
    else:
        gait.update(step_length=float(rng.uniform(0.05, 0.2)), step_height=float(rng.uniform(0.05, 0.12)),
                    step_knots=int(rng.integers(4, 8)), support_knots=int(rng.integers(1, 3)))
    if kind == "walking":
        gait["step_knots"] = 4
    return {"robot": {"model": "anymal", "q0": "standing"}, "gait": gait,
            "solver": {"name": "fddp", "max_iter": int(rng.integers(4, 7))}}


def _bad_trajectory(rng, xs, us, nv: int, floating: bool):
    """(xs, us, what): a warm start of a wrong shape, with NaN / inf / a huge entry, a
    non-unit quaternion, or (in half of the draws) a valid perturbation of the default guess."""
    r, xs, us = rng.random(), xs.copy(), us.copy()
    if r < 0.5:
        xs[1:, -nv:] += rng.normal(0.0, 0.1, (xs.shape[0] - 1, nv))  # velocities: q stays on the manifold
        us += rng.normal(0.0, 0.1 * (1.0 + np.abs(us).max()), us.shape)
        return xs, us, "perturbed guess"
    target, name = (xs, "xs") if rng.random() < 0.5 else (us, "us")
    idx = tuple(int(rng.integers(n)) for n in target.shape)
    if r < 0.6:
        shapes = {"drop": target[:-1], "widen": np.hstack([target, target[:, :1]]), "flat": target.reshape(-1),
                  "transposed": target.T, "scalar": 1.0, "ragged": [list(row) for row in target[:-1]] + [[0.0]],
                  "text": "xs.npz"}
        pick = str(rng.choice(sorted(shapes)))
        bad = shapes[pick]
        return (bad, us, f"xs {pick}") if name == "xs" else (xs, bad, f"us {pick}")
    if r < 0.8:
        target[idx] = rng.choice([np.nan, np.inf, -np.inf])
        return xs, us, f"{name}{idx} = {target[idx]}"
    if r < 0.9 and floating:
        xs[int(rng.integers(1, xs.shape[0])), 3:7] *= rng.uniform(0.5, 2.0)
        return xs, us, "a non-unit quaternion in xs"
    target[idx] = float(rng.choice([1e3, 1e6, -1e8]))
    return xs, us, f"{name}{idx} = {target[idx]:g}"


def warm_starts(rng, tmp):
    """solver.solve(xs, us) with random warm starts; x0 off the manifold; random options."""
    robot = str(rng.choice(["double_pendulum", "ur5", "anymal"], p=[0.4, 0.4, 0.2]))
    doc = anymal_doc(rng, "trotting") if robot == "anymal" else arm_doc(rng, robot)
    name = doc["solver"]["name"]
    problem, solver = load_task(doc).build()  # a valid task: the draws below are the case
    r = rng.random()
    x0 = problem.x0.copy()
    x0[3:7] *= 1.0 + rng.uniform(0.01, 0.5)
    field = str(rng.choice([f.name for f in dataclasses.fields(SolverOptions)]))
    option = {field: weird(rng)}
    xs, us, what = _bad_trajectory(rng, *problem.initial_guess(), problem.state.model.nv, robot == "anymal")

    def run():
        if r < 0.08 and robot == "anymal":
            problem.x0 = x0
        made = SOLVERS[name](problem, SolverOptions(**option)) if r > 0.9 else solver
        return problem, made.solve(xs, us)

    extra = "x0 off the manifold" if r < 0.08 and robot == "anymal" else (f"option {option}" if r > 0.9 else "")
    return f"warm start {robot} {name} ({what}) {extra}", run


def rollouts(rng, tmp):
    """problem.rollout of random controls (a third of them corrupted: a wrong shape, NaN,
    text), quasi_static at a random (or malformed) state, then a solve warm-started from the
    rollout: its gaps are closed, so the recomputed max_gap is round-off."""
    robot = str(rng.choice(["double_pendulum", "ur5"]))
    doc = arm_doc(rng, robot)
    problem, solver = load_task(doc).build()
    xs0, us0 = problem.initial_guess()
    us = us0 + rng.normal(0.0, 0.5, us0.shape)
    x = xs0[0] + rng.normal(0.0, 0.1, xs0.shape[1])
    r, what = rng.random(), "valid"
    if r < 0.2:
        us, what = ([us[:-1], us.T, us.reshape(-1), "us", us * np.nan][int(rng.integers(5))], "bad controls")
    elif r < 0.33:
        x, what = [x[:-1], [np.nan] * x.size, "x", None][int(rng.integers(4))], "bad state"

    def run():
        xs = problem.rollout(us)
        g = problem.quasi_static(x)
        assert np.isfinite(xs).all() and g.shape == (problem.nu,) and np.isfinite(g).all(), what
        return problem, solver.solve(xs, us)

    return f"rollout {robot} {doc['solver']['name']} ({what})", run


# -- dynamics variants -----------------------------------------------------------------------
def dynamics_variants(rng, tmp):
    """Forward / inverse dynamics, Euler / RK4, DDP (first / second order) / FDDP, the AL
    with torque limits."""
    doc = arm_doc(rng, str(rng.choice(["double_pendulum", "ur5"])))
    doc["problem"]["dynamics"] = str(rng.choice(["forward", "inverse"]))
    if doc["robot"]["model"] == "ur5" and rng.random() < 0.3:
        doc["constraint"] = [{"kind": "torque_limits"}]
    return f"dynamics {doc['problem']} {doc['solver']} {doc.get('constraint')}", lambda: solved(doc)


def contact_gaits(rng, tmp):
    """Short anymal gaits: contact and impulse knots, a floating base; friction cones in 40 %."""
    doc = anymal_doc(rng)
    if rng.random() < 0.4:
        doc["constraint"] = [{"kind": "friction_cone", "mu": float(rng.uniform(0.3, 1.0))}]
    what = "valid"
    if rng.random() < 0.25:
        table = doc["gait"] if "constraint" not in doc or rng.random() < 0.5 else doc["constraint"][0]
        what = corrupt(rng, table, [k for k in table if k != "kind"] + ["nf", "first_step"])
    return f"gait {doc['gait']} {doc.get('constraint')} ({what})", lambda: solved(doc)


# -- URDF mutations --------------------------------------------------------------------------
def _mutate_urdf(rng, root) -> str:
    """One mutation of the pendulum's URDF tree (masses, inertias, limits, joint axes and types)."""
    r = rng.random()
    if r < 0.35:  # a plausible change: the solve must run
        for m in root.iter("mass"):
            m.set("value", repr(float(m.get("value")) * rng.uniform(0.5, 2.0)))
        return "masses scaled"
    if r < 0.5:
        m = list(root.iter("mass"))[int(rng.integers(1, 3))]
        m.set("value", str(rng.choice(["0", "-0.1", "nan", "inf", "1e30", "abc", ""])))
        return f"mass = {m.get('value')!r}"
    if r < 0.65:
        inertia = list(root.iter("inertia"))[int(rng.integers(1, 3))]
        key = str(rng.choice(["ixx", "iyy", "izz", "ixy", "iyz"]))
        inertia.set(key, str(rng.choice(["-1", "1", "0", "nan", "1e-30", "5"])))
        return f"inertia {key} = {inertia.get(key)!r}"
    if r < 0.75:
        limit = list(root.iter("limit"))[int(rng.integers(2))]
        values = {"lower": ["1", "-1", "nan"], "upper": ["-1", "2", "inf"], "effort": ["-5", "10", "nan"],
                  "velocity": ["-1", "3", "x"]}
        key = str(rng.choice(sorted(values)))
        limit.set(key, str(rng.choice(values[key])))
        return f"limit {key} = {limit.get(key)!r}"
    joint = list(root.iter("joint"))[int(rng.integers(2))]
    if r < 0.9:
        joint.find("axis").set("xyz", str(rng.choice(["0 0 0", "1e-300 0 0", "0 0 2", "1 1 0", "nan 0 0", "1 0"])))
        return f"joint axis {joint.find('axis').get('xyz')!r}"
    joint.set("type", str(rng.choice(["continuous", "prismatic", "fixed", "floating", "bogus"])))
    return f"joint type {joint.get('type')!r}"


def urdf_mutations(rng, tmp):
    """The double pendulum's URDF mutated (or truncated), written to tmp, swung up."""
    text = PENDULUM_URDF.read_text()
    if rng.random() < 0.15:
        what = "truncated"
        text = text[: int(rng.integers(1, len(text) - 10))]
    else:
        root = ET.fromstring(text)
        what = _mutate_urdf(rng, root)
        text = ET.tostring(root, encoding="unicode")
    path = pathlib.Path(tmp) / "pendulum.urdf"
    path.write_text(text)
    doc = arm_doc(rng, "double_pendulum")
    doc["robot"] = {"urdf": str(path), "q0": doc["robot"]["q0"]}
    return f"urdf {what}", lambda: solved(doc)


FAMILIES = {"costs": cost_tables, "constraints": constraint_tables, "warm_starts": warm_starts, "rollouts": rollouts,
            "dynamics": dynamics_variants, "gaits": contact_gaits, "urdf": urdf_mutations}
