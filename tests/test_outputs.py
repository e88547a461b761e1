"""Outputs (pinddp.tasks.outputs, docs/design.md section 3): a write cut short (here a
file-size limit, RLIMIT_FSIZE) leaves the previous file intact and is named, the other
outputs still written (exit 4); an output path that cannot be written is refused before
the solve (exit 2); the JSON is strict, a non-finite number null plus a flag."""
from __future__ import annotations

import json
import math
import os
import pathlib
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest

from pinddp.batch.toml import dumps
from pinddp.cli import EXIT_BAD_INPUT, EXIT_NOT_WRITTEN, main
from pinddp.errors import InputError
from pinddp.tasks.loader import load_task, solve_task
from pinddp.tasks.outputs import atomic_path, atomic_write_text, check_output_path, dumps_strict, strict, unstrict
from pinddp.tasks.results import save_result

from test_callbacks import PENDULUM
from test_interrupt import ENV, ROOT, TIMEOUT, strict_json

def pendulum_toml(weight: float) -> str:
    """tests/test_callbacks.PENDULUM as a task file, both state weights `weight`."""
    doc = json.loads(json.dumps(PENDULUM))
    doc["cost"][0].update(weight=weight, terminal_weight=weight)
    return dumps(doc)


def _file_size_limit(limit: int):
    def preexec():  # in the child: writes beyond `limit` bytes fail with EFBIG (no SIGXFSZ kill)
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_write_cut_short_leaves_the_previous_file_and_the_others_are_written(tmp_path):
    task_file = tmp_path / "pendulum.toml"
    task_file.write_text(pendulum_toml(100.0))
    res = solve_task(load_task(task_file))
    npz_size = save_result(tmp_path / "probe.npz", res, load_task(task_file)).stat().st_size
    json_size = len(dumps_strict(res.to_json(), indent=1))
    assert json_size * 2 < npz_size  # a limit between them: the JSON fits, the npz does not
    limit = (json_size + npz_size) // 2
    old_npz, old_json = tmp_path / "r.npz", tmp_path / "r.json"
    old_npz.write_bytes(b"the previous result")
    old_json.write_text('{"previous": true}\n')
    r = subprocess.run([sys.executable, "-m", "pinddp", "solve", str(task_file), "--save", str(old_npz),
                        "--json", str(old_json), "--quiet"], env=ENV, cwd=ROOT, capture_output=True,
                       text=True, timeout=TIMEOUT, preexec_fn=_file_size_limit(limit))
    assert r.returncode == EXIT_NOT_WRITTEN, r.stderr
    assert "Traceback" not in r.stderr
    assert old_npz.read_bytes() == b"the previous result"  # intact
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("pinddp: error:")]
    assert len(errors) == 1 and f"--save {str(old_npz)!r}" in errors[0] and "File too large" in errors[0]
    doc = strict_json(old_json.read_text())  # the other output was still written
    assert doc["status"] == "converged" and doc["cost"] == pytest.approx(res.cost, rel=1e-12)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pendulum.toml", "probe.npz", "r.json", "r.npz"]


@pytest.mark.parametrize("where, expected", [
    ("a_file/out.npz", "is a file, not a folder"),
    ("no/such/folder/out.npz", "does not exist"),
    (".", "is a directory"),
])
def test_an_unwritable_output_is_refused_before_the_solve(tmp_path, capsys, where, expected):
    (tmp_path / "a_file").write_text("x")
    path = str(tmp_path / where)
    assert main(["solve", "double_pendulum", "--max-iter", "3", "--json", str(tmp_path / "ok.json"),
                 "--save", path]) == EXIT_BAD_INPUT
    out, err = capsys.readouterr()
    assert out == ""  # no iteration line: nothing was solved
    assert err.count("\n") == 1 and f"--save {path!r}" in err and expected in err
    assert not (tmp_path / "ok.json").exists()


def test_an_overflowing_solve_writes_strict_json(tmp_path, capsys):
    task_file = tmp_path / "overflow.toml"
    task_file.write_text(pendulum_toml(1e308))  # 0.5 w |r|^2 overflows
    with np.errstate(over="ignore", invalid="ignore"):
        rc = main(["solve", str(task_file), "--json", str(tmp_path / "r.json"), "--quiet"])
    assert rc == 3
    doc = strict_json((tmp_path / "r.json").read_text())
    assert doc["status"] == "non_finite" and doc["cost"] is None and doc["nonfinite"]["cost"] == "inf"


def test_non_finite_history_entries_are_null_and_flagged():
    res = solve_task(load_task(PENDULUM), max_iter=2)
    res.history[0]["stop"], res.max_gap = math.inf, math.nan
    text = dumps_strict(res.to_json())
    doc = strict_json(text)
    assert doc["history"][0]["stop"] is None and doc["history"][0]["nonfinite"] == {"stop": "inf"}
    assert doc["max_gap"] is None and doc["nonfinite"] == {"max_gap": "nan"}
    assert "nonfinite" not in doc["history"][1]
    back = unstrict(doc)
    assert back["history"][0]["stop"] == math.inf and math.isnan(back["max_gap"])


def test_strict_covers_lists_and_numpy_and_round_trips():
    value = {"a": np.array([1.0, np.inf, -np.inf]), "b": [{"c": np.float64("nan")}], "d": "nan", "e": 2}
    doc = json.loads(dumps_strict(value))
    assert doc["a"] == [1.0, None, None] and doc["nonfinite"] == {"a": {"1": "inf", "2": "-inf"}}
    assert doc["b"] == [{"c": None, "nonfinite": {"c": "nan"}}] and doc["d"] == "nan"  # a string stays one
    back = unstrict(doc)
    assert back["a"] == [1.0, math.inf, -math.inf] and math.isnan(back["b"][0]["c"]) and back["e"] == 2
    assert strict([math.nan, 1.0]) == [None, 1.0]


def test_atomic_path_keeps_the_previous_file_when_the_writer_fails(tmp_path):
    target = tmp_path / "out.html"
    target.write_text("previous")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            assert tmp.parent == tmp_path and tmp.suffix == ".html"  # writers that read the suffix
            tmp.write_text("half")
            raise RuntimeError("cut short")
    assert target.read_text() == "previous" and [p.name for p in tmp_path.iterdir()] == ["out.html"]
    target.chmod(0o640)
    atomic_write_text(target, "new")  # the mode of the file it replaces, not mkstemp's 0600
    assert target.read_text() == "new" and [p.name for p in tmp_path.iterdir()] == ["out.html"]
    assert target.stat().st_mode & 0o777 == 0o640
    umask = os.umask(0o022)
    os.umask(umask)
    atomic_write_text(tmp_path / "fresh.json", "{}")  # a new file: as open() would make it
    assert (tmp_path / "fresh.json").stat().st_mode & 0o777 == 0o666 & ~umask


def test_check_output_path_names_the_option_and_the_path(tmp_path):
    assert check_output_path(tmp_path / "new.json", "--json") == tmp_path / "new.json"
    assert list(tmp_path.iterdir()) == []  # the probe file is gone
    with pytest.raises(InputError, match=r"--plot '.*' is a directory"):
        check_output_path(tmp_path, "--plot")
    if os.geteuid() != 0:  # root may write anywhere: only then is a read-only folder no test
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(InputError, match="cannot create a file"):
            check_output_path(ro / "x.json", "--json")
    assert pathlib.Path(tmp_path).is_dir()
