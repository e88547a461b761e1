"""pinddp suite: the runner (selection, chaining, verdicts, JSON, bad input), and one real
phase solved on both sides (the family modules' own tests check their phases)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pinddp.cli import main
from pinddp.suite.case import Outcome, Phase
from pinddp.suite.runner import all_phases, run, select, verdict

NAMES = [p.name for p in all_phases()]


def _out(cost, converged=True, viol=0.0, x=None):
    return Outcome(cost, converged, 3, 0.1, viol, np.zeros(2) if x is None else x)


def test_names_are_unique_and_chains_start_an_example():
    assert len(NAMES) == len(set(NAMES))
    phases = all_phases()
    for i, p in enumerate(phases):
        assert "/" in p.name and p.kind in ("same", "box")
        if p.chained:  # a chained phase follows a phase of its own example
            assert i > 0 and phases[i - 1].stem == p.stem


def test_select_brings_the_phases_a_chained_one_starts_from():
    phases = all_phases()
    todo, report = select(phases, ["quadrupedal_gaits_fwddyn/2-pacing"])
    assert report == {"quadrupedal_gaits_fwddyn/2-pacing"}
    assert [p.name for p in todo] == [f"quadrupedal_gaits_fwddyn/{n}" for n in ("0-walking", "1-trotting", "2-pacing")]
    todo, report = select(phases, ["bipedal_gaits_fwddyn"])  # a stem: the whole example
    assert sorted(report) == [n for n in NAMES if n.startswith("bipedal_gaits_fwddyn/")]


def test_verdicts_follow_the_issue_bars():
    assert verdict("same", _out(10.0), _out(10.0 * (1 + 5e-7))) == "ok"
    assert verdict("same", _out(10.0), _out(10.0 * (1 + 5e-6))).startswith("cost differs")
    assert verdict("same", _out(10.0, converged=False), _out(10.0)) == "pinddp did not converge"
    # Crocoddyl did not converge: pinddp must, at a cost no higher
    assert verdict("same", _out(9.0), _out(10.0, converged=False)) == "ok"
    assert verdict("same", _out(11.0), _out(10.0, converged=False)) == "cost above Crocoddyl's"
    # box: bounds to 1e-6, cost no worse than 1e-4 relative
    assert verdict("box", _out(10.0009, viol=1e-7), _out(10.0)) == "ok"
    assert verdict("box", _out(10.002), _out(10.0)) == "cost above Crocoddyl's"
    assert verdict("box", _out(9.0, viol=1e-5), _out(10.0)).startswith("bounds violated")
    assert verdict("same", _out(math.nan), _out(1.0)) == "pinddp did not converge"


def test_a_side_that_raises_is_a_row_and_its_chain_does_not_start():
    def boom(x0):
        raise ValueError("singular\nKKT")

    phases = [Phase("demo/0-a", boom, lambda x0: _out(1.0)),
              Phase("demo/1-b", lambda x0: _out(1.0), lambda x0: _out(1.0), chained=True)]
    rows = run(phases, {"demo/0-a", "demo/1-b"})
    assert rows[0]["verdict"] == "pinddp error: ValueError: singular KKT"
    assert rows[1]["verdict"] == "pinddp error: the phase before it failed"


def test_bad_input_is_one_line(capsys):
    assert main(["suite", "--only", "quadrupedal_gaits_fwddyn/9-dancing"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no suite problem 'quadrupedal_gaits_fwddyn/9-dancing'" in err
    assert main(["suite", "--bogus"]) == 2
    assert "unrecognized arguments: --bogus" in capsys.readouterr().err


def test_pinddp_side_alone_needs_no_oracle(capsys):
    assert main(["suite", "--list"]) == 0
    assert capsys.readouterr().out.split() == NAMES


def test_one_phase_on_both_sides_writes_strict_json(tmp_path, capsys):
    pytest.importorskip("crocoddyl")
    out = tmp_path / "suite.json"
    assert main(["suite", "--only", "bipedal_gaits_fwddyn/0-walking", "--json", str(out)]) == 0
    doc = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    (row,) = doc["problems"]
    assert row["name"] == "bipedal_gaits_fwddyn/0-walking" and row["verdict"] == "ok"
    p, c = row["pinddp"], row["crocoddyl"]
    assert p["converged"] and c["converged"]
    assert abs(p["cost"] - c["cost"]) <= 1e-6 * abs(c["cost"])
    out = capsys.readouterr().out
    assert "bipedal_gaits_fwddyn/0-walking" in out and "1 of 1 problems ok" in out


def test_ctrl_c_stops_the_suite_and_keeps_the_json(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "suite.json"
    proc = subprocess.Popen([sys.executable, "-m", "pinddp.suite", "--no-crocoddyl", "--only",
                             "quadrupedal_gaits_fwddyn/0-walking", "--json", str(out)],
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # as a background job
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith("problem")  # the header: the solves start
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted after 0 of 1" in err
    assert json.loads(out.read_text()) == {"problems": [], "interrupted": True}


def test_without_the_oracle_it_says_what_to_install(capsys):
    from pinddp.bench.timing import crocoddyl_available

    if crocoddyl_available():
        pytest.skip("the Crocoddyl oracle is installed here (the pin 4.1 CI run has none)")
    assert main(["suite", "--only", "quadrotor_fwddyn/goal"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'pinddp[bench]'" in err and "--no-crocoddyl" in err
