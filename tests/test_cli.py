"""The `pinddp` command, run as a subprocess (`python -m pinddp`) exactly as a user would."""
from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

from pinddp.tasks.catalogue import bundled_tasks

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def pinddp(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "pinddp", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=_env(), timeout=timeout)


def pinddp_many(runs: dict, cwd) -> dict:
    """Run several commands at once (each is mostly interpreter start-up): key -> CompletedProcess."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=2 * (os.cpu_count() or 1)) as pool:
        futures = {k: pool.submit(pinddp, *a, cwd=cwd) for k, a in runs.items()}
        return {k: f.result() for k, f in futures.items()}


PENDULUM = """
[robot]
model = "double_pendulum"
q0 = [3.14159, 0.0]

[problem]
T = 40
dt = 0.02

[[cost]]
kind = "state"
reference = [0.0, 0.0, 0.0, 0.0]
weight = 0.01
terminal_weight = 100.0

[[cost]]
kind = "control"
weight = 0.01
"""


def test_solve_panda_writes_json_and_npz(tmp_path):
    out, npz = tmp_path / "out.json", tmp_path / "traj.npz"
    r = pinddp("solve", "panda", "--json", out, "--save", npz, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    doc = json.loads(out.read_text())
    for key, kind in (("converged", bool), ("iterations", int), ("cost", float), ("max_gap", float),
                      ("max_violation", float), ("solve_time_s", float), ("solver", str), ("status", str),
                      ("history", list), ("robot", str), ("task", str)):
        assert isinstance(doc[key], kind), key
    # the bundled panda enforces its URDF limits: the Augmented Lagrangian around FDDP
    assert doc["converged"] is True and doc["status"] == "converged" and doc["solver"] == "al-fddp"
    assert doc["robot"] == "panda" and doc["max_violation"] <= 1e-6 and doc["max_gap"] <= 1e-12  # round-off gaps
    assert len(doc["history"]) == doc["iterations"] > 1
    assert doc["history"][-1]["cost"] == pytest.approx(doc["cost"], rel=1e-12)
    with np.load(npz) as z:
        xs, us = z["xs"], z["us"]
    assert xs.shape == (101, 14) and us.shape == (100, 7)
    # the saved trajectory is a rollout from x0 (no gaps) of the saved controls, and its cost is the reported one
    from pinddp.tasks.loader import load_task

    problem, _ = load_task("panda").build()
    np.testing.assert_allclose(problem.rollout(us), xs, atol=1e-9)
    assert problem.calc(problem.create_data(), xs, us) == pytest.approx(doc["cost"], rel=1e-10)
    # one progress line per iteration (iteration, cost, stop, step, reg, gap, violation, AL round:
    # CallbackVerbose) + headers + summary
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    rows = [ln.split() for ln in lines if ln.split()[0].isdigit()]
    assert len(rows) == doc["iterations"] and all(len(row) == 8 for row in rows)
    assert [int(row[0]) for row in rows] == list(range(1, doc["iterations"] + 1))
    assert float(rows[-1][1]) == pytest.approx(doc["cost"], rel=1e-8)
    assert "converged" in lines[-1]


def test_json_to_stdout_is_pure_json_and_ddp_override(tmp_path):
    task = tmp_path / "pendulum.toml"
    task.write_text(PENDULUM)
    r = pinddp("solve", task, "--json", "-", "--solver", "ddp")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # progress went to stderr
    assert doc["solver"] == "ddp" and doc["converged"] and doc["task"] == "pendulum"
    assert "cost" in r.stderr


def test_not_converged_exits_3_and_still_writes_outputs(tmp_path):
    task = tmp_path / "pendulum.toml"
    task.write_text(PENDULUM)
    out, npz = tmp_path / "o.json", tmp_path / "o.npz"
    r = pinddp("solve", task, "--max-iter", "1", "--quiet", "--json", out, "--save", npz)
    assert r.returncode == 3, r.stderr
    assert r.stdout == ""  # --quiet: only the summary line, on stderr, naming the files written
    (line,) = r.stderr.splitlines()
    assert line.startswith("pendulum: max_iter after 1 iterations, cost ") and f"wrote {out}, {npz}" in line
    doc = json.loads(out.read_text())
    assert doc["converged"] is False and doc["iterations"] == 1 and doc["status"] == "max_iter"
    with np.load(npz) as z:
        assert z["xs"].shape == (41, 4) and z["us"].shape == (40, 2)


def test_constrained_task_reports_violation_and_saves_multipliers(tmp_path):
    task = tmp_path / "limited.toml"
    task.write_text(PENDULUM + '\n[[constraint]]\nkind = "torque_limits"\nlower = [-1.5, -1.5]\nupper = [1.5, 1.5]\n')
    out, npz = tmp_path / "o.json", tmp_path / "o.npz"
    r = pinddp("solve", task, "--json", out, "--save", npz)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["converged"] and doc["solver"].startswith("al-") and 0.0 <= doc["max_violation"] <= 1e-6
    assert len(doc["history"]) == doc["iterations"] and all("max_violation" in h for h in doc["history"])
    with np.load(npz) as z:
        us, lam = z["us"], z["multipliers_torque_limits"]
    # the limit binds (the unconstrained optimum uses about 2.35 N m) and holds on the saved controls
    assert np.abs(us).max() <= 1.5 + 1e-6 and np.abs(us).max() > 1.5 - 1e-3
    assert lam.shape[0] == 41 and (lam >= 0).all() and lam.max() > 0
    # progress lines carry the AL round
    rows = [ln.split() for ln in r.stdout.splitlines() if ln.split() and ln.split()[0].isdigit()]
    assert len(rows) == doc["iterations"] and all(len(row) == 8 for row in rows)


def test_html_export(tmp_path):
    task = tmp_path / "pendulum.toml"
    task.write_text(PENDULUM)
    page = tmp_path / "p.html"
    r = pinddp("solve", task, "--quiet", "--html", page)
    assert r.returncode == 0, r.stderr
    text = page.read_text()
    assert text.startswith("<!DOCTYPE html>") or text.lower().startswith("<!doctype html")
    assert "<script" in text and "pendulum" in text


def test_robots_lists_the_bundled_tasks():
    r = pinddp("robots")
    assert r.returncode == 0, r.stderr
    names = r.stdout.split()
    assert names == list(bundled_tasks()) and "panda" in names and "talos_arm" in names
    assert all(not n.startswith("_") for n in names)


BAD = {
    "unknown robot": ('model = "panda"', 'model = "pandaa"', ["unknown robot 'pandaa'", "did you mean 'panda'"]),
    "unknown frame": ('frame = "panda_hand_tcp"', 'frame = "tcp"', ["no frame 'tcp'", "panda_hand_tcp"]),
    "unknown joint": ('"panda_finger_joint2"]', '"panda_finger_joint9"]', ["no joint 'panda_finger_joint9'"]),
    "unknown key": ("[problem]\n", "[problem]\nhorizon = 3\n", ["unknown key 'horizon'", "valid keys"]),
    "unknown cost kind": ('kind = "control"', 'kind = "controls"', ["unknown cost kind 'controls'", "control_gravity"]),
    "unknown solver": ('name = "fddp"', 'name = "sqp"', ["unknown value 'sqp'", "ddp, fddp"]),
    "wrong type": ("T = 100", 'T = "100"', ["[problem].T must be an integer"]),
    "wrong length": ("translation = [", "translation = [1.0, ", ["translation must have 3 entries, got 4"]),
    "negative weight": ("weight = 0.1", "weight = -0.1", ["weight must be >= 0"]),
    "non-finite": ("dt = 0.01", "dt = inf", ["[problem].dt must be a finite number"]),
    "bad T": ("T = 100", "T = 0", ["[problem].T must be >= 1"]),
    "bad q0": ('q0 = "default"', 'q0 = "home"', ["no reference configuration 'home'", "default"]),
    "bad toml": ("[problem]", "[problem", ["not valid TOML"]),
}


@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    text = bundled_tasks()["panda"].read_text()
    runs = {}
    for i, (case, (old, new, _)) in enumerate(BAD.items()):
        assert old in text, case
        task = d / f"task{i}.toml"
        task.write_text(text.replace(old, new, 1))
        runs[case] = ["solve", task, "--quiet"]
    for i, (args, _) in enumerate(BAD_ARGS):
        runs[i] = args
    return pinddp_many(runs, d)


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_exits_2_with_one_line(bad_runs, case):
    old, new, expected = BAD[case]
    r = bad_runs[case]
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pinddp: error: "), r.stderr
    for e in expected:
        assert e in lines[0]


BAD_ARGS = [
    (["solve", "no/such/task.toml"], "task file not found"),
    (["solve", "pandaa"], "did you mean 'panda'"),
    (["solve", "panda", "--solver", "ilqr"], "invalid choice: 'ilqr'"),
    (["solve", "panda", "--max-iter", "-1"], "must be an integer >= 0"),
    (["solve", "panda", "--json", "no/such/dir/out.json"], "does not exist"),
    (["solve"], "TASK"),
    (["frobnicate"], "invalid choice"),
    ([], "no command given; valid commands: solve, render, robots, batch, bench"),
    (["solve", "panda", "--jsn", "x.json"], "unknown option --jsn (did you mean '--json'?)"),
    (["batch", "spec.toml", "--out", ".", "--wrokers", "2"], "unknown option --wrokers (did you mean '--workers'?)"),
    (["render", "x.npz", "--hmtl", "x.html"], "unknown option --hmtl (did you mean '--html'?)"),
    (["solve", "panda", "--init", "no/such.npz"], "result file not found"),
    (["solve", "."], "'.' is a directory, not a task file"),
]


@pytest.mark.parametrize("i", range(len(BAD_ARGS)), ids=[" ".join(a) for a, _ in BAD_ARGS])
def test_bad_command_lines_exit_2_with_one_line(bad_runs, i):
    expected = BAD_ARGS[i][1]
    r = bad_runs[i]
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pinddp: error: ") and expected in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_unreadable_task_file_exits_2(tmp_path):
    if os.geteuid() == 0:
        d = tmp_path / "dir.toml"  # root reads anything: a directory is the unreadable file
        d.mkdir()
        r = pinddp("solve", d)
    else:
        f = tmp_path / "t.toml"
        f.write_text(PENDULUM)
        f.chmod(0)
        r = pinddp("solve", f)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_help_version_and_bench_dispatch(tmp_path):
    runs = pinddp_many({"help": ["solve", "--help"], "version": ["--version"], "bench": ["bench", "--help"]}, tmp_path)
    r = runs["help"]
    assert r.returncode == 0 and "--max-iter" in r.stdout and "--html" in r.stdout
    r = runs["version"]
    assert r.returncode == 0 and r.stdout.split()[0] == "pinddp"
    assert r.stdout.split()[1] == __import__("pinddp").__version__
    r = runs["bench"]
    if importlib.util.find_spec("pinddp.bench.arms") is None:
        assert r.returncode == 2 and "needs the pinddp.bench.arms module" in r.stderr
    else:  # the options are pinddp.bench.arms's own
        assert r.returncode == 0 and "usage: pinddp bench" in r.stdout and "--quick" in r.stdout


def test_save_init_and_render(tmp_path):
    """--save writes the result with its task; --init from it converges at once; render
    draws it without solving, with the task from the file or another one."""
    npz, page, again = tmp_path / "p.npz", tmp_path / "p.html", tmp_path / "again.json"
    limited, limited_again = tmp_path / "limited.npz", tmp_path / "limited_again.json"
    # the bundled panda without its limit constraints (an FDDP solve), and with them (the
    # AL: its multipliers are saved, and --init starts from them too)
    task = tmp_path / "panda_free.toml"
    task.write_text(re.sub(r'\[\[constraint\]\]\nkind = "\w+"\n', "", bundled_tasks()["panda"].read_text()))
    r = pinddp("solve", task, "--quiet", "--save", npz)
    assert r.returncode == 0, r.stderr
    r = pinddp("solve", "panda", "--quiet", "--save", limited)
    assert r.returncode == 0, r.stderr
    runs = pinddp_many({
        "init": ["solve", task, "--quiet", "--init", npz, "--json", again],
        "limited": ["solve", "panda", "--quiet", "--init", limited, "--json", limited_again],
        "render": ["render", npz, "--html", page],
        "other": ["solve", "talos_arm", "--init", npz],
        "nothing": ["render", npz],
    }, tmp_path)
    r = runs["init"]
    assert r.returncode == 0, r.stderr
    doc = json.loads(again.read_text())
    assert doc["converged"] and doc["iterations"] <= 2
    r = runs["limited"]
    assert r.returncode == 0, r.stderr
    doc = json.loads(limited_again.read_text())
    assert doc["converged"] and doc["iterations"] <= 2 and doc["max_violation"] <= 1e-6
    with np.load(npz) as z:  # the keys of the earlier format are kept
        assert z["xs"].shape == (101, 14) and z["us"].shape == (100, 7) and "meta" in z.files
    r = runs["render"]
    assert r.returncode == 0, r.stderr
    assert "<script" in page.read_text() and "panda" in r.stderr
    for case, expected in (("other", "expected xs (T+1, nx) = (101, 12) and us (T, nu) = (100, 6)"),
                           ("nothing", "nothing to write")):
        r = runs[case]
        assert r.returncode == 2 and r.stdout == "", r.stderr
        (line,) = r.stderr.splitlines()
        assert line.startswith("pinddp: error: ") and expected in line
