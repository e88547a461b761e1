"""A fast subset of the random-target sweep (scripts/sweep.py): for talos_arm, ur5, panda
and kinova, frame translations taken from the forward kinematics of random in-limit
configurations (fixed seeds) are reached from the bundled default pose with the bundled
weights: converged, and the final frame position within 2 cm of the target. The full
sweep (`python scripts/sweep.py --n 10`, 40 targets; `--initial-guess multistart`,
`--crocoddyl`) reports the success rate per robot (docs/design.md section 2)."""
from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pinocchio as pin
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("pinddp_sweep", ROOT / "scripts" / "sweep.py")
sweep = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sweep)

N_FAST = 3


@pytest.mark.parametrize("robot", sorted(sweep.ROBOTS))
def test_random_targets_are_reached(robot):
    out = sweep.sweep_robot(robot, N_FAST)
    assert out["n"] == N_FAST and len(out["targets"]) == N_FAST
    for row in out["targets"]:
        assert row["converged"], f"{robot} target {row['index']}: {row['status']} after {row['iterations']} it"
        assert row["error_m"] <= sweep.TOLERANCE, f"{robot} target {row['index']}: {100 * row['error_m']:.1f} cm"
    assert out["ok"] == N_FAST


def test_targets_are_in_limits_and_reported_error_is_independent():
    """The targets come from in-limit configurations, and the reported error agrees with
    Pinocchio's own forward kinematics of the returned final state."""
    r = sweep.Reacher("panda")
    rng = np.random.default_rng(0)
    m = r.model
    for _ in range(20):
        q = r.random_configuration(rng)
        assert np.all(q >= m.lowerPositionLimit) and np.all(q <= m.upperPositionLimit)
    target = r.placement(r.random_configuration(rng))
    res, err, winner = r.solve(target)
    assert winner == "static"
    data = m.createData()
    pin.framesForwardKinematics(m, data, res.xs[-1, : m.nq])
    assert err == pytest.approx(np.linalg.norm(data.oMf[r.fid].translation - target.translation), abs=1e-12)


def test_kinova_targets_use_continuous_joints():
    r = sweep.Reacher("kinova")
    q = r.random_configuration(np.random.default_rng(1))
    assert pin.isNormalized(r.model, q, 1e-12)
    assert r.model.nq != r.model.nv


def test_script_prints_the_summary(capsys):
    assert sweep.main(["--n", "1", "--robots", "talos_arm"]) == 0
    out = capsys.readouterr().out
    assert "talos_arm" in out and "converged 1/1" in out and "within 2 cm 1/1" in out


def test_multistart_sweep_reports_the_winning_guess(capsys, tmp_path):
    """One target per guess kind: multistart's result is the cheaper of the static and ik
    solves of the same target (solved here separately), and the rows name the winner."""
    out = tmp_path / "sweep.json"
    assert sweep.main(["--n", "1", "--robots", "panda", "--initial-guess", "multistart", "--json", str(out)]) == 0
    assert "initial guess multistart" in capsys.readouterr().out
    row = sweep.json.loads(out.read_text())[0]["targets"][0]
    static, ik = (sweep.sweep_robot("panda", 1, guess=g)["targets"][0] for g in ("static", "ik"))
    best = min((r for r in (static, ik) if r["converged"]), key=lambda r: r["cost"])
    assert row["initial_guess"] == best["initial_guess"] and row["ok"]
    assert row["cost"] == pytest.approx(best["cost"], rel=1e-12)


def test_crocoddyl_column_solves_the_same_problem():
    """--crocoddyl: Crocoddyl's FDDP on the same target from the same static guess ends at
    pinddp's cost and iteration count (Crocoddyl parity of the sweep's baseline)."""
    pytest.importorskip("crocoddyl")
    out = sweep.sweep_robot("ur5", 1, crocoddyl=True)
    row = out["targets"][0]
    assert row["crocoddyl"]["converged"] and out["crocoddyl_ok"] == 1
    assert row["crocoddyl"]["cost"] == pytest.approx(row["cost"], rel=1e-9)
    assert row["crocoddyl"]["iterations"] == row["iterations"]
