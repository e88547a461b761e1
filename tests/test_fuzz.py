"""Fuzzing the task loader: random mutations of valid task files never give a traceback.

Each example takes a valid task (bundled or from tests/data) and applies one to three
mutations at random places of its nested structure: delete a key, add an unknown key,
replace a value by one of another type or an extreme one (1e308, -0.0, nan, inf,
"nan", empty tables and lists, huge integers, ragged lists), shorten or lengthen a list,
empty a table. In-process, loading, building and a 2-iteration solve may only raise a
PinddpError; through the command line, `pinddp solve FILE --max-iter 2 --quiet` must
exit 0, 2 or 3 with no "Traceback" on stderr.
"""
from __future__ import annotations

import copy
import json
import math
import pathlib
import subprocess
import sys

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pinddp.errors import PinddpError
from pinddp.tasks.catalogue import bundled_tasks
from pinddp.solvers import STATUSES
from pinddp.tasks.loader import load_task, solve_task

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

WEIRD = [
    None, "", "nan", "inf", "-inf", "default", "x" * 200, "fddp", "euler", "frame_placement",
    0, -1, 1, 2, 10 ** 30, -(10 ** 30), True, False,
    0.0, -0.0, 1e-308, 5e-324, 1e308, -1e308, math.nan, math.inf, -math.inf, 0.5, -2.5,
    [], {}, [1.0], [0.0, 0.0, 0.0], [math.nan, 0.0, 0.0], [1e308] * 3, [[1.0, 2.0], [3.0]],
    [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], [[2.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]],
    ["a", "b"], [{}], [{"kind": "state"}], {"kind": "control"}, {"T": 5},
]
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
            _get(doc, where)[draw(st.sampled_from(EXTRA_KEYS))] = copy.deepcopy(draw(st.sampled_from(WEIRD)))
            continue
        path = draw(st.sampled_from(paths))
        parent, key = _parent(doc, path), path[-1]
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = copy.deepcopy(draw(st.sampled_from(WEIRD)))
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


# -- in process ------------------------------------------------------------------------
@settings(max_examples=80, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(case=mutated_tasks())
def test_loader_raises_only_pinddp_errors(case):
    name, doc = case
    try:
        task = load_task(copy.deepcopy(doc))
        res = solve_task(task, max_iter=2)
    except PinddpError as exc:
        assert str(exc)  # a message, naming what is wrong
        return
    assert res.status in STATUSES and res.converged == (res.status == "converged")


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(case=mutated_tasks())
def test_loader_from_toml_text_raises_only_pinddp_errors(case, tmp_path_factory):
    """The same mutations written to a file: what the loader sees after TOML parsing."""
    name, doc = case
    path = tmp_path_factory.mktemp("fuzz") / "task.toml"
    path.write_text(to_toml(doc))
    try:
        solve_task(load_task(path), max_iter=2)
    except PinddpError:
        pass


# -- through the command line ----------------------------------------------------------
@settings(max_examples=8, deadline=None, derandomize=True,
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
    if proc.returncode == 2:
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("pinddp: error:"), proc.stderr


@pytest.mark.parametrize("text", ["[robot\nmodel = 1", "", "T = nan", "[robot]\nmodel = \"talos_arm\"\n[problem]\n"])
def test_cli_broken_toml(tmp_path, text):
    path = tmp_path / "broken.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "pinddp", "solve", str(path), "--max-iter", "2", "--quiet"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
