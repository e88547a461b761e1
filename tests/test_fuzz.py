"""Fuzzing (issue 18): seeded cases that reach the solver, and mutated task files.

Every case asserts a property of its outcome (tests/_fuzz_cases.py `outcome`): either a
PinddpError with a one-line message, or a result whose reported cost equals the cost of
its (xs, us) recomputed on a fresh ProblemData and whose max_gap equals the recomputed
gaps, finite unless its status is "non_finite".

- `FAMILIES` (tests/_fuzz_cases.py), numpy Generators with fixed seeds: cost tables with
  random weights / targets, [[constraint]] and obstacle tables (the Augmented
  Lagrangian), warm starts through the Python API (wrong shapes, NaN, inf, huge entries,
  non-unit quaternions, x0 off the manifold, solver options), rollouts and quasi-static
  controls of random (or malformed) inputs warm-starting a solve, dynamics variants
  (forward / inverse, Euler / RK4, DDP first / second order, FDDP, torque limits),
  short anymal gaits with contacts (and friction cones), URDF mutations (masses,
  inertias, limits, joint types, truncation). Most draws are valid problems, so that
  at least half of all cases run >= 3 solver iterations (asserted).
- The command line in process (`pinddp.cli.main`): bad output paths and warm-start files
  give exit 2 and one "pinddp: error:" line; a solve's --json cost equals the cost
  recomputed from its --save file.
- Random mutations of valid task files (hypothesis): deleted keys, unknown keys, values
  of another type or extreme, resized lists; in process and through `pinddp solve`.
"""
from __future__ import annotations

import copy
import functools
import json
import math
import pathlib
import subprocess
import sys
import tempfile
import warnings
import xml.etree.ElementTree as ET
import zlib

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pinddp import cli
from pinddp.tasks.catalogue import bundled_tasks
from pinddp.tasks.loader import load_task
from pinddp.tasks.results import load_result

from _fuzz_cases import FAMILIES, PENDULUM_URDF, WEIRD, arm_doc, outcome

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = pathlib.Path(__file__).resolve().parent / "data"


def _bases() -> dict:
    out = {}
    for name in ("talos_arm", "kinova"):
        out[name] = tomllib.loads(bundled_tasks()[name].read_text())
    for name in ("constrained_terminal", "constrained_joint_limits"):
        path = DATA / f"{name}.toml"
        if path.is_file():
            out[name] = tomllib.loads(path.read_text())
    for doc in out.values():  # a short horizon keeps each solve cheap
        doc["problem"]["T"] = min(doc["problem"]["T"], 20)
    return out


BASES = _bases()

MUTATIONS = WEIRD + ["inf", "default", "x" * 200, "fddp", "euler", "frame_placement", 1, 2, False, 1e-308, 0.5,
                     [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], [[2.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]],
                     [{"kind": "state"}], {"kind": "control"}, {"T": 5}]
EXTRA_KEYS = ["extra", "weight", "frame", "kind", "T", "dt", "max_iter", "name", "q0", "rotation",
              "terminal_weight", "reference", "al", "second_order", "Frame", "model"]


def _paths(node, prefix=()):
    """Every (container path, key) in the document, tables and lists alike."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out.extend(_paths(v, prefix + (k,)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out.extend(_paths(v, prefix + (i,)))
    return out


def _parent(doc, path):
    node = doc
    for k in path[:-1]:
        node = node[k]
    return node


@st.composite
def mutated_tasks(draw):
    name = draw(st.sampled_from(sorted(BASES)))
    doc = copy.deepcopy(BASES[name])
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        op = draw(st.sampled_from(["delete", "extra", "replace", "replace", "replace", "resize", "empty"]))
        if not paths:
            op = "extra"
        if op == "extra":
            tables = [()] + [p for p in paths if isinstance(_get(doc, p), dict)]
            where = draw(st.sampled_from(tables))
            _get(doc, where)[draw(st.sampled_from(EXTRA_KEYS))] = copy.deepcopy(draw(st.sampled_from(MUTATIONS)))
            continue
        path = draw(st.sampled_from(paths))
        parent, key = _parent(doc, path), path[-1]
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = copy.deepcopy(draw(st.sampled_from(MUTATIONS)))
        elif op == "resize":
            v = parent[key]
            if isinstance(v, list) and v:
                if draw(st.booleans()):
                    parent[key] = v[: draw(st.integers(0, len(v) - 1))]
                else:
                    parent[key] = v + [copy.deepcopy(v[-1])] * draw(st.integers(1, 3))
            else:
                parent[key] = [v, v]
        elif op == "empty":
            v = parent[key]
            parent[key] = {} if isinstance(v, dict) else []
    return name, doc


def _get(doc, path):
    node = doc
    for k in path:
        node = node[k]
    return node


# -- a small TOML writer (the standard library only reads TOML) ---------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()
                               if x is not None) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """TOML text for `doc`; None values (TOML has no null) are left out."""
    lines, tables, arrays = [], [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        elif v is not None:
            lines.append(f"{json.dumps(str(k))} = {_toml_value(v)}")

    def body(table):
        return [f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in table.items() if v is not None]

    for k, v in tables:
        lines += ["", f"[{json.dumps(str(k))}]"] + body(v)
    for k, items in arrays:
        for item in items:
            lines += ["", f"[[{json.dumps(str(k))}]]"] + body(item)
    return "\n".join(lines) + "\n"


def test_toml_writer_round_trips_the_bases():
    for doc in BASES.values():
        assert tomllib.loads(to_toml(doc)) == doc


# -- seeded cases that reach the solver -----------------------------------------------------
CASES = {"costs": 12, "constraints": 12, "warm_starts": 16, "rollouts": 8, "dynamics": 12, "gaits": 5, "urdf": 16}
PARAMS = [(family, seed) for family, n in CASES.items() for seed in range(n)]


@functools.cache
def case_outcome(family: str, seed: int):
    """The checked outcome of case `seed` of `family` (computed once per session)."""
    rng = np.random.default_rng([18, zlib.crc32(family.encode()), seed])
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        # huge warm starts (1e8) overflow on purpose: the outcome is checked, not numpy's warning
        warnings.simplefilter("ignore", RuntimeWarning)
        description, run = FAMILIES[family](rng, tmp)
        return outcome(f"{family} #{seed}: {description}", run)


@pytest.mark.parametrize("family, seed", PARAMS)
def test_case_has_its_property(family, seed):
    assert case_outcome(family, seed).kind in ("error", "result")


def test_most_cases_reach_the_solver():
    """At least half of the cases run >= 3 iterations, and every family reaches the solver."""
    outcomes = {p: case_outcome(*p) for p in PARAMS}
    deep = {p for p, o in outcomes.items() if o.kind == "result" and o.iterations >= 3}
    for family in CASES:
        mine = [o for p, o in outcomes.items() if p[0] == family]
        print(f"{family}: {len(mine)} cases, {sum(o.kind == 'error' for o in mine)} pinddp errors, "
              f"{sum(p[0] == family for p in deep)} ran >= 3 iterations, "
              f"iterations {sorted(o.iterations for o in mine if o.kind == 'result')}")
        assert any(p[0] == family for p in deep), family
    assert 2 * len(deep) >= len(PARAMS), f"{len(deep)} of {len(PARAMS)} cases ran >= 3 iterations"


def test_impulse_is_not_a_task_integrator():
    """Found by the fuzzing: integrator = "impulse" (a gait's impact knot) took the
    accelerations for a velocity jump and ignored the controls, then "converged"."""
    doc = arm_doc(np.random.default_rng([18, 9]), "ur5")
    doc["problem"].update(integrator="impulse", dynamics="inverse")
    o = outcome("impulse", lambda: load_task(doc).build())
    assert o.kind == "error" and "valid: euler, rk4" in o.message, o.message


@pytest.mark.parametrize("axis", ["0 0 0", "1e-300 0 0"])
def test_zero_joint_axis_is_refused(tmp_path, axis):
    """Found by the fuzzing: a zero <axis xyz> loaded, moved nothing, and every solve ended non_finite."""
    root = ET.fromstring(PENDULUM_URDF.read_text())
    list(root.iter("axis"))[1].set("xyz", axis)
    path = tmp_path / "pendulum.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    doc = arm_doc(np.random.default_rng([18, 10]), "double_pendulum")
    doc["robot"] = {"urdf": str(path), "q0": [3.0, 0.1]}
    o = outcome("zero axis", lambda: load_task(doc).build())
    assert o.kind == "error" and "joint 'joint2' has a zero axis" in o.message, o.message


# -- the command line: I/O failures and warm-start files -------------------------------------
def _cli(capsys, args):
    code = cli.main(["solve", *map(str, args), "--quiet"])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return code, [ln for ln in err.splitlines() if ln.strip()]


def _task_file(tmp_path, seed):
    doc = arm_doc(np.random.default_rng([18, 7, seed]), "double_pendulum")
    path = tmp_path / "pendulum.toml"
    path.write_text(to_toml(doc))
    return path, doc


def _bad_io(kind, tmp_path, doc):
    """Command-line arguments whose output or input file cannot work."""
    T, nx, nu = doc["problem"]["T"], 4, 2
    (tmp_path / "a_file").write_text("x")
    if kind in ("garbage", "truncated", "shapes", "nan"):
        init = tmp_path / "init.npz"
        if kind == "garbage":
            init.write_bytes(np.random.default_rng(3).bytes(300))
        else:
            xs, us = np.zeros((T + 1 + (kind == "shapes"), nx)), np.zeros((T, nu))
            xs[-1, 0] = np.nan if kind == "nan" else 0.0
            np.savez(init, xs=xs, us=us)
            if kind == "truncated":
                init.write_bytes(init.read_bytes()[:200])
        return ["--init", init]
    return {"json_missing_folder": ["--json", tmp_path / "missing" / "r.json"],
            "json_is_dir": ["--json", tmp_path],
            "save_under_a_file": ["--save", tmp_path / "a_file" / "r.npz"],
            "html_stdout": ["--html", "-"],
            "init_missing": ["--init", tmp_path / "none.npz"],
            "max_iter": ["--max-iter", "-3"]}[kind]


@pytest.mark.parametrize("kind", ["json_missing_folder", "json_is_dir", "save_under_a_file", "html_stdout",
                                  "init_missing", "garbage", "truncated", "shapes", "nan", "max_iter"])
def test_cli_bad_files_give_one_error_line(tmp_path, capsys, kind):
    path, doc = _task_file(tmp_path, 0)
    code, lines = _cli(capsys, [path, *_bad_io(kind, tmp_path, doc)])
    assert code == 2 and len(lines) == 1 and lines[0].startswith("pinddp: error:"), (code, lines)


@pytest.mark.parametrize("seed", range(4))
def test_cli_corrupted_warm_start_file(tmp_path, capsys, seed):
    """A compressed .npz with one byte flipped: a clear error, or (a byte that does not
    matter) a solve."""
    path, doc = _task_file(tmp_path, seed)
    init = tmp_path / "init.npz"
    rng = np.random.default_rng([18, 8, seed])
    T = doc["problem"]["T"]
    np.savez_compressed(init, xs=np.tile([3.0, 0.1, 0.0, 0.0], (T + 1, 1)), us=rng.normal(size=(T, 2)))
    data = bytearray(init.read_bytes())
    data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
    init.write_bytes(bytes(data))
    code, lines = _cli(capsys, [path, "--init", init, "--max-iter", "3"])
    assert code in (0, 2, 3) and len(lines) == 1 and lines[0].startswith("pinddp: error:") == (code == 2), lines


@pytest.mark.parametrize("seed", range(2))
def test_cli_outputs_match_the_recomputed_cost(tmp_path, capsys, seed):
    """A solve written with --json and --save: the JSON cost and max_gap are those of the
    saved (xs, us) evaluated afresh; the saved trajectory warm-starts a second solve."""
    path, doc = _task_file(tmp_path, seed)
    code, lines = _cli(capsys, [path, "--json", tmp_path / "r.json", "--save", tmp_path / "r.npz", "--max-iter", "6"])
    assert code in (0, 3) and len(lines) == 1, (code, lines)
    summary = json.loads((tmp_path / "r.json").read_text())
    saved = load_result(tmp_path / "r.npz").result
    problem = load_task(doc).build_problem()
    data = problem.create_data()
    cost = problem.calc(data, saved.xs, saved.us)
    assert summary["iterations"] >= 3 and abs(summary["cost"] - cost) <= 1e-9 * abs(cost)
    assert abs(summary["max_gap"] - np.abs(data.fs).max()) <= 1e-9 * (1.0 + np.abs(saved.xs).max())
    code, lines = _cli(capsys, [path, "--init", tmp_path / "r.npz", "--json", tmp_path / "r2.json", "--max-iter", "3"])
    again = json.loads((tmp_path / "r2.json").read_text())
    assert code in (0, 3) and again["cost"] <= summary["cost"] * (1.0 + 1e-9), (code, lines)


# -- mutated task files (hypothesis) ------------------------------------------------------
def _mutated_outcome(doc, max_iter=4):
    def run():
        problem, solver = load_task(copy.deepcopy(doc)).build(max_iter=max_iter)
        return problem, solver.solve()
    return outcome("mutated task", run)


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(case=mutated_tasks())
def test_mutated_task_outcomes(case):
    name, doc = case
    _mutated_outcome(doc)


@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(case=mutated_tasks())
def test_mutated_task_files_outcomes(case, tmp_path_factory):
    """The same mutations written to a file: what the loader sees after TOML parsing."""
    name, doc = case
    path = tmp_path_factory.mktemp("fuzz") / "task.toml"
    path.write_text(to_toml(doc))
    _mutated_outcome(str(path), max_iter=2)


# -- through a real process (the in-process tests above cover the cases; this one the process) --
@settings(max_examples=1, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(case=mutated_tasks())
def test_cli_never_prints_a_traceback(case, tmp_path):
    name, doc = case
    path = tmp_path / f"{name}_mutated.toml"
    path.write_text(to_toml(doc))
    proc = subprocess.run([sys.executable, "-m", "pinddp", "solve", str(path), "--max-iter", "2", "--quiet"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode in (0, 2, 3), proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("pinddp: error:") == (proc.returncode == 2), proc.stderr


@pytest.mark.parametrize("text", ["[robot\nmodel = 1", "", "T = nan", "[robot]\nmodel = \"talos_arm\"\n[problem]\n"])
def test_cli_broken_toml(tmp_path, capsys, text):
    path = tmp_path / "broken.toml"
    path.write_text(text)
    code, lines = _cli(capsys, [path, "--max-iter", "2"])
    assert code == 2 and len(lines) == 1 and lines[0].startswith("pinddp: error:"), (code, lines)
