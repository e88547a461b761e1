"""README.md: its Python code runs, its task file loads, its commands are the real ones;
the conventions table (docs/design.md section 1) names classes that exist in pinddp and in
Crocoddyl."""
from __future__ import annotations

import importlib.util
import pathlib
import re
import tomllib

import pytest

import pinddp
from pinddp.cli import _parser
from pinddp.tasks.loader import load_task, solve_task

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
design_md = (ROOT / "docs" / "design.md").read_text()
SETUP = 'pip install . && pinddp solve panda --html panda.html'
TESTS = 'pip install ".[test,bench]" && python -m pytest -q'


def fenced() -> list[tuple[str, str]]:
    """(language, body) of every fenced block, in order."""
    out, lang, body = [], None, []
    for line in README.splitlines():
        if line.startswith("```"):
            if lang is None:
                lang, body = line[3:].strip(), []
            else:
                out.append((lang, "\n".join(body) + "\n"))
                lang = None
        elif lang is not None:
            body.append(line)
    assert lang is None, "README has an unclosed code fence"
    return out


def blocks(lang: str) -> list[str]:
    return [body for lg, body in fenced() if lg == lang]


def test_python_blocks_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = blocks("python")
    assert code, "README has no python block"
    for block in code:
        exec(compile(block, "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    assert "converged" in out and "final error [m]" in out


def test_task_file_block_is_a_task_that_solves():
    (block,) = [b for b in blocks("toml") if "[robot]" in b]
    task = load_task(tomllib.loads(block))
    assert task.model == "panda" and task.T == 100 and [c.kind for c in task.costs] == [
        "frame_placement", "state", "control"]
    assert [c["kind"] for c in task.constraints] == ["joint_position_limits"]
    res = solve_task(task)
    assert res.converged and res.max_violation <= 1e-6


def test_setup_commands_are_exact_and_ci_runs_the_test_command():
    sh = blocks("sh")
    assert [b.strip() for b in sh[:2]] == [SETUP, TESTS]
    ci = (ROOT / ".ci" / "run").read_text()
    test_command = TESTS.split("&&")[1].strip()
    assert re.search(rf"^{re.escape(test_command)}$", ci, re.M), ".ci/run must run the README's test command"
    assert 'pip install ".[test,bench]"' in ci and "apt-get install" in ci and "chromium" in ci


def test_documented_command_line_is_the_parser():
    usage = [b for b in blocks("") if "pinddp solve TASK" in b][0]
    solve = _parser()._subparsers._group_actions[0].choices["solve"]
    flags = {o for a in solve._actions for o in a.option_strings if o.startswith("--") and o != "--help"}
    assert flags == set(re.findall(r"--[a-z-]+", usage.split("pinddp robots")[0]))
    for command in ("pinddp robots", "pinddp bench"):
        assert command in usage


def conventions() -> list[tuple[str, str]]:
    table = design_md.split("### pinddp next to Crocoddyl")[1].split("\n#")[0]
    rows = [ln for ln in table.splitlines() if ln.startswith("| ") and not ln.startswith("| pinddp")]
    return [tuple(c.strip() for c in ln.strip("|").split(" | ")[:2]) for ln in rows if "---" not in ln]


def test_conventions_table_names_pinddp_classes():
    names = {n for left, _ in conventions() for n in re.findall(r"`([A-Z][A-Za-z0-9]+)\(", left)}
    assert {"StateMultibody", "ForwardDynamics", "ActionModel", "FDDP", "ShootingProblem"} <= names
    missing = [n for n in names if not hasattr(pinddp, n)]
    assert not missing, f"README names pinddp classes that do not exist: {missing}"


@pytest.mark.skipif(importlib.util.find_spec("crocoddyl") is None, reason="needs the bench extra (crocoddyl)")
def test_conventions_table_names_crocoddyl_classes():
    import pinocchio  # noqa: F401  (before crocoddyl)
    import crocoddyl

    names = {n for _, right in conventions() for n in re.findall(r"`([A-Z][A-Za-z0-9]+)[(`]", right)}
    names |= {m for _, right in conventions() for m in re.findall(r"(?:ActuationModelFull|CostModelResidual)", right)}
    assert {"ResidualModelFramePlacement", "SolverFDDP", "IntegratedActionModelEuler"} <= names
    missing = [n for n in names if not hasattr(crocoddyl, n)]
    assert not missing, f"README names Crocoddyl classes that do not exist: {missing}"
