"""`pinddp batch` (docs/batch.md): specs, the TOML writer, the index, local processes and a
real Dask cluster (a scheduler and two workers on 127.0.0.1, started and stopped here).

Small sweeps of a short-horizon talos_arm task (T = 25, max_iter 50), so the file stays
well under two minutes on two cores.
"""
from __future__ import annotations

import concurrent.futures
import io
import json
import math
import os
import pathlib
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib

import numpy as np
import pinocchio as pin
import pytest

from pinddp.batch import load_spec, run_batch, toml_dumps
from pinddp.batch.io import append_row, atomic_write_text, read_index, repair_index, strict_json_row
from pinddp.batch.run import LocalProcesses
from pinddp.cli import main
from pinddp.batch.progress import Progress
from pinddp.batch.run import BatchSummary
from pinddp.errors import TaskError
from pinddp.tasks import load_task
from pinddp.tasks.catalogue import bundled_tasks

ROOT = pathlib.Path(__file__).absolute().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
TIMEOUT = 120  # [s] bound on any subprocess, so that a hang fails instead of blocking CI

SPEC = """
base = "talos_arm"
[set]
"problem.T" = 25
"solver.max_iter" = 50
[sweep]
kind = "random_targets"
n = {n}
seed = 1
"""


def _spec(tmp_path, n=6, name="spec.toml") -> pathlib.Path:
    path = tmp_path / name
    path.write_text(SPEC.format(n=n))
    return path


def _cli(*args, timeout=TIMEOUT):
    return subprocess.run([sys.executable, "-m", "pinddp", *map(str, args)], env=ENV, capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def _rows(out) -> list:
    text = (pathlib.Path(out) / "index.jsonl").read_text()
    assert text.endswith("\n")
    return [json.loads(line) for line in text.splitlines()]


def _costs(out) -> dict:
    return {r["id"]: r["cost"] for r in _rows(out)}


def _check_outputs(out, ids) -> None:
    """Every id once, every named file whole, no temporary file left behind."""
    rows = _rows(out)
    assert sorted(r["id"] for r in rows) == sorted(ids)
    for r in rows:
        assert {"id", "converged", "status", "cost", "iterations", "solve_time_s", "task_file",
                "trajectory"} <= set(r)
        task = tomllib.loads((out / r["task_file"]).read_text())
        assert task["problem"]["T"] == 25
        if r.get("error") is None:
            with np.load(out / r["trajectory"]) as npz:
                assert npz["xs"].shape[0] == 26 and npz["us"].shape[0] == 25
    assert [p for p in out.rglob("*") if p.name.endswith(".tmp")] == []


# -- the TOML writer --------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(bundled_tasks()))
def test_toml_writer_round_trips_bundled_tasks(name):
    doc = tomllib.loads(bundled_tasks()[name].read_text())
    assert tomllib.loads(toml_dumps(doc)) == doc


def test_toml_writer_round_trips_every_value_kind():
    doc = {
        "name": 'quote " backslash \\ tab \t newline \n del \x7f bell \x07 é ∑ 😀', "n": -3, "big": 2**62,
        "x": [1e-300, -0.0, 0.1, 1 / 3, 6.02e23, float("inf"), -float("inf")], "flag": False,
        "empty": [], "nested": [[1, 2], [3.5]], "inline": [{"a": 1, "b": [2, 3]}, [4]],
        "weird key.with dot": 1, "table": {"sub": {"k": "v"}, "arr": [{"x": 1, "deep": {"y": 2}}]},
        "only_tables": {"a": {"b": 1}}, "empty_table": {},
        "cost": [{"kind": "state", "weight": 0.1}, {"kind": "control", "ref": {"z": [0.0]}}],
        "np": [np.float64(0.25), np.int64(7)],
    }
    back = tomllib.loads(toml_dumps(doc, header="a header\nof two lines"))
    expected = json.loads(json.dumps({**doc, "np": [0.25, 7]}))
    assert back == expected
    assert math.isnan(tomllib.loads(toml_dumps({"v": float("nan")}))["v"])
    with pytest.raises(Exception, match="TOML has no value"):
        toml_dumps({"a": {"b": None}})


# -- specs ------------------------------------------------------------------------------------
BAD_SPECS = [
    ('bsae = "talos_arm"\n[sweep]\nkind = "grid"', "unknown key 'bsae' (did you mean 'base'?)"),
    ('base = "talos_arm"\n[sweep]\nkind = "grd"', "unknown value 'grd' (did you mean 'grid'?)"),
    ('base = "talos_arm"\n[sweep]\nkind = "random_targets"\nn = 3', "missing key 'seed'"),
    ('base = "talos_arm"\n[sweep]\nkind = "random_targets"\nn = 3\nseed = 1\nframe = "gripper_left_base_lnk"',
     "did you mean 'gripper_left_base_link'?"),
    ('base = "talos_arm"\n[sweep]\nkind = "grid"\n[sweep.grid]\n"problem.TT" = [20]',
     "[problem]: unknown key 'TT' (did you mean 'T'?)"),
    ('base = "talos_arm"\n[sweep]\nkind = "grid"\n[sweep.grid]\n"cost.stat.weight" = [1.0]',
     "no [[cost]] entry 'stat' (did you mean 'state'?)"),
    ('base = "talos_arm"\n[sweep]\nkind = "grid"\nn = 3', "unknown key 'n'"),
    ('base = "talos_rm"\n[sweep]\nkind = "grid"\n[sweep.grid]\n"problem.T" = [20]',
     "unknown task 'talos_rm' (did you mean 'talos_arm'?)"),
    ('base = "talos_arm"\n[sweep]\nkind = "grid"\n[sweep.grid]\n"problem.T" = 20', "must be a non-empty list"),
    ('base = "talos_arm"\n[sweep', "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD_SPECS)
def test_bad_spec_is_one_line_exit_2(tmp_path, capsys, text, message):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    rc = main(["batch", str(spec), "--out", str(tmp_path / "out"), "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("pinddp: error: bad.toml") and err.count("\n") == 1
    assert message in err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_grid_spec_dotted_keys_and_product():
    spec = load_spec({"base": "talos_arm", "set": {"solver": {"max_iter": 7}},
                      "sweep": {"kind": "grid", "grid": {"problem.T": [20, 30], "cost.state.weight": [0.1, 1.0],
                                                         "cost": {"1": {"terminal_weight": [10.0]}}}}})
    assert [j.id for j in spec.jobs] == ["00000", "00001", "00002", "00003"]
    assert [(j.task["problem"]["T"], j.task["cost"][1]["weight"]) for j in spec.jobs] == [
        (20, 0.1), (20, 1.0), (30, 0.1), (30, 1.0)]
    assert all(j.task["solver"]["max_iter"] == 7 and j.task["cost"][0]["terminal_weight"] == 10.0
               for j in spec.jobs)
    with pytest.raises(TaskError, match="position 1..3"):
        load_spec({"base": "talos_arm", "sweep": {"kind": "grid", "grid": {"cost.9.weight": [1.0]}}})


def test_random_targets_are_seeded_and_concrete(tmp_path):
    a, b = load_spec(_spec(tmp_path, n=3)), load_spec(_spec(tmp_path, n=4, name="b.toml"))
    first = [j.task["cost"][0]["translation"] for j in a.jobs]
    assert first == [j.task["cost"][0]["translation"] for j in b.jobs[:3]]  # same seed, same targets
    assert len({tuple(t) for t in first}) == 3
    rotation = np.array(a.jobs[0].task["cost"][0]["rotation"])
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    # the target is the frame's placement at q_target (a check independent of targets.py)
    robot = load_task(a.jobs[0].task).robot
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.array(a.jobs[0].params["q_target"]))
    placement = data.oMf[robot.frame_id("gripper_left_base_link")]
    np.testing.assert_allclose(first[0], placement.translation, rtol=0, atol=1e-12)
    q = np.array([j.params["q_target"] for j in a.jobs])
    assert np.all(q >= robot.model.lowerPositionLimit) and np.all(q <= robot.model.upperPositionLimit)


# -- the index --------------------------------------------------------------------------------
def test_index_rows_are_strict_json_and_a_torn_last_line_is_dropped(tmp_path):
    index = tmp_path / "index.jsonl"
    append_row(index, {"id": "a", "cost": float("nan"), "x": 1.0})
    append_row(index, {"id": "b", "cost": float("inf")})
    with open(index, "a") as fh:
        fh.write('{"id": "c", "co')  # killed while writing
    rows = read_index(index)
    assert rows == [{"id": "a", "cost": None, "x": 1.0, "nonfinite": {"cost": "nan"}},
                    {"id": "b", "cost": None, "nonfinite": {"cost": "inf"}}]
    assert repair_index(index) == rows
    assert index.read_text().count("\n") == 2 and index.read_text().endswith("\n")
    for line in index.read_text().splitlines():  # no NaN / Infinity constants anywhere
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert json.loads(strict_json_row({"v": [float("nan")]})) == {"v": [None], "nonfinite": {"v": {"0": "nan"}}}


def test_atomic_write_leaves_the_old_file_or_the_new_one(tmp_path):
    path = tmp_path / "f.txt"
    atomic_write_text(path, "old")

    class Boom(str):
        def encode(self, *a):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write_text(path, Boom("new"))
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]


def test_plain_progress_lines_without_tqdm():
    stream = io.StringIO()
    progress = Progress(4, stream=stream, plain=True)
    summary = BatchSummary("out", 4, solved=1, converged=1)
    progress({"id": "00002", "status": "converged"}, summary)
    summary.solved, summary.failed = 2, 1
    progress({"id": "00003", "status": "error", "error": "boom"}, summary)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("[1/4] 00002 converged | converged 1, not 0, failed 0 | ETA ")
    assert lines[1].startswith("[2/4] 00003 error | converged 1, not 0, failed 1 | ETA ")


# -- local processes --------------------------------------------------------------------------
def test_a_solve_that_raises_is_an_error_row_and_quiet_is_silent(tmp_path, capfd):
    spec = tmp_path / "frames.toml"  # the second frame only fails when its problem is built
    spec.write_text('base = "talos_arm"\n[set]\n"problem.T" = 25\n"solver.max_iter" = 100\n'
                    '[sweep]\nkind = "grid"\n[sweep.grid]\n"cost.1.frame" = ["gripper_left_base_link", "no_such_frame"]\n')
    out = tmp_path / "out"
    rc = main(["batch", str(spec), "--out", str(out), "--workers", "1", "--quiet"])
    assert (rc, *capfd.readouterr()) == (3, "", "")  # nothing on stdout or stderr, any process
    _check_outputs(out, ["00000", "00001"])
    good, bad = sorted(_rows(out), key=lambda row: row["id"])
    assert good["converged"] and "error" not in good
    assert bad["status"] == "error" and bad["trajectory"] is None and bad["cost"] is None
    assert "FrameNotFound" in bad["error"] and "no_such_frame" in bad["error"]
    assert main(["solve", str(out / bad["task_file"]), "--quiet"]) == 2  # the task file fails alone too
    assert "no_such_frame" in capfd.readouterr().err


def _children(ppid: int) -> list:
    """The pids of the live processes whose parent is `ppid` (from /proc)."""
    pids = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == ppid and fields[0] != "Z":
            pids.append(int(stat.parent.name))
    return pids


@pytest.mark.skipif(not pathlib.Path("/proc/self/stat").is_file(), reason="needs /proc")
def test_local_pool_survives_a_killed_worker(tmp_path):
    pool = LocalProcesses(2)
    parent = pool.submit(os.getppid).result(timeout=TIMEOUT)  # the process the workers fork from
    killed = []

    def kill_one(row, summary):  # SIGKILL a worker (busy with a solve) when the first row is in
        if not killed:
            victim = _children(parent)[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(summary.solved)

    try:
        summary = run_batch(_spec(tmp_path, n=6), tmp_path / "out", executor=pool, on_row=kill_one)
    finally:
        pool.shutdown()
    assert killed == [1]
    _check_outputs(tmp_path / "out", [f"{i:05d}" for i in range(6)])
    # exit 3, not 0: at T = 25 some targets do not converge under talos_arm's URDF limits (hard
    # constraints); what counts here is that every row was solved once, none failed
    assert summary.retried >= 1 and summary.failed == 0 and summary.solved == 6 and summary.exit_status in (0, 3)
    assert all(r.get("error") is None for r in _rows(tmp_path / "out"))


def _sigint_ignored():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_ctrl_c_keeps_what_finished_and_resume_finishes(tmp_path):
    spec, out = _spec(tmp_path, n=6), tmp_path / "out"
    # started with SIGINT ignored, as a shell starts a background job: `pinddp batch` installs
    # its own handler, so Ctrl-C still stops it in order
    proc = subprocess.Popen([sys.executable, "-m", "pinddp", "batch", str(spec), "--out", str(out),
                             "--workers", "2", "--quiet"], env=ENV, cwd=ROOT, preexec_fn=_sigint_ignored,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    index = out / "index.jsonl"
    deadline = time.monotonic() + TIMEOUT
    while not (index.is_file() and index.read_text().count("\n") >= 1):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130, err
    done = [r["id"] for r in _rows(out)]
    assert 1 <= len(done) < 6 and len(set(done)) == len(done)
    assert main(["batch", str(spec), "--out", str(out), "--workers", "2", "--resume", "--quiet"]) in (0, 3)  # 3: see above
    _check_outputs(out, [f"{i:05d}" for i in range(6)])
    assert [row["id"] for row in _rows(out)][: len(done)] == done


def test_an_existing_index_needs_resume_and_the_same_spec(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "index.jsonl").write_text('{"id": "00000"}\n')
    assert main(["batch", str(_spec(tmp_path, n=2)), "--out", str(out)]) == 2
    assert "pass --resume" in capsys.readouterr().err
    (out / "batch.json").write_text('{"digest": "something else"}\n')
    assert main(["batch", str(_spec(tmp_path, n=2)), "--out", str(out), "--resume"]) == 2
    assert "holds a batch of another spec" in capsys.readouterr().err


def test_example_spec_runs_on_any_executor(tmp_path):
    doc = tomllib.loads((ROOT / "examples" / "batch_random_targets.toml").read_text())
    doc["sweep"]["n"] = 2
    doc["set"].update({"problem.T": 25})
    with concurrent.futures.ThreadPoolExecutor(2) as pool:  # concurrent solves share no model
        summary = run_batch(doc, tmp_path / "out", executor=pool)
    assert (summary.total, summary.solved, summary.failed) == (2, 2, 0)
    _check_outputs(tmp_path / "out", ["00000", "00001"])


# -- a Dask cluster ---------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-thread workers (no nanny: a killed worker stays dead)."""
    distributed = pytest.importorskip("distributed")
    folder = tmp_path_factory.mktemp("dask")
    common = ["--no-dashboard"]
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--scheduler-file", "scheduler.json", *common], env=ENV, cwd=folder,
                              stdout=subprocess.DEVNULL, stderr=open(folder / "scheduler.log", "w"))]
    try:
        deadline = time.monotonic() + 60
        while not (folder / "scheduler.json").is_file():
            assert procs[0].poll() is None and time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)  # (written whole: retry once if read mid-write)
        address = json.loads((folder / "scheduler.json").read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                 "--host", "127.0.0.1", "--name", f"w{i}", *common], env=ENV, cwd=folder,
                stdout=subprocess.DEVNULL, stderr=open(folder / f"worker{i}.log", "w")))
        with distributed.Client(address, timeout=60, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
        yield {"address": address, "workers": procs[1:]}
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=15)


def test_unreachable_scheduler_is_an_error_before_anything_runs(tmp_path, capsys):
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    rc = main(["batch", str(_spec(tmp_path, n=2)), "--out", str(out), "--scheduler",
               f"tcp://127.0.0.1:{_free_port()}", "--connect-timeout", "2"])
    captured = capsys.readouterr()
    assert rc == 2 and captured.out == ""
    assert captured.err.startswith("pinddp: error: cannot reach the Dask scheduler") and captured.err.count("\n") == 1
    assert not out.exists()


def test_dask_batch_with_a_killed_worker_then_resume_then_local(tmp_path, cluster, capsys):
    spec, out = _spec(tmp_path, n=6), tmp_path / "dask"
    victim, killed_at = cluster["workers"][0], []

    def kill_after_first_row():  # SIGKILL one worker as soon as the first solve is on disk
        index = out / "index.jsonl"
        deadline = time.monotonic() + TIMEOUT
        while time.monotonic() < deadline:
            if index.is_file() and index.read_text().count("\n") >= 1:
                victim.send_signal(signal.SIGKILL)
                killed_at.append(index.read_text().count("\n"))
                return
            time.sleep(0.02)

    watcher = threading.Thread(target=kill_after_first_row)
    watcher.start()
    r = _cli("batch", spec, "--out", out, "--scheduler", cluster["address"], "--quiet")
    watcher.join(timeout=TIMEOUT)
    assert r.returncode in (0, 3), r.stderr  # 3: some targets do not converge (see above)
    assert killed_at and killed_at[0] < 6 and victim.wait(timeout=10) == -signal.SIGKILL
    ids = [f"{i:05d}" for i in range(6)]
    _check_outputs(out, ids)
    rows = _rows(out)
    assert all(row.get("error") is None for row in rows)
    n_conv = sum(row["converged"] for row in rows)
    status = 0 if n_conv == 6 else 3  # the batch exits 3 when some row did not converge

    for row in rows[:2]:  # a row re-solved alone from its task file: the same cost
        assert main(["solve", str(out / row["task_file"]), "--json", "-", "--quiet"]) == (0 if row["converged"] else 3)
        assert json.loads(capsys.readouterr().out)["cost"] == pytest.approx(row["cost"], rel=1e-9)

    before = (out / "index.jsonl").read_bytes()
    assert main(["batch", str(spec), "--out", str(out), "--scheduler", cluster["address"], "--resume"]) == status
    assert (out / "index.jsonl").read_bytes() == before
    err = capsys.readouterr().err
    assert "0 solved now" in err and "6 already done" in err

    assert main(["batch", str(spec), "--out", str(tmp_path / "local"), "--workers", "2"]) == status
    assert f"converged {n_conv}, not {6 - n_conv}, failed 0" in capsys.readouterr().err  # progress counts, closing line
    dask_costs, local_costs = _costs(out), _costs(tmp_path / "local")
    assert dask_costs.keys() == local_costs.keys()
    for key, cost in dask_costs.items():
        assert local_costs[key] == pytest.approx(cost, rel=1e-12)
