"""pinddp.solvers.callbacks: the verbose table and the logger read the same records as
SolverResult.history; the logger "pinddp.solver" emits one DEBUG record per iteration."""
from __future__ import annotations

import io
import logging

import numpy as np
import pytest

from pinddp import CallbackLogger, CallbackVerbose, load_task
from pinddp.errors import InputError

PENDULUM = {
    "name": "pendulum",
    "robot": {"model": "double_pendulum", "q0": [3.14159, 0.0]},
    "problem": {"T": 40, "dt": 0.02},
    "cost": [{"kind": "state", "reference": [0.0, 0.0, 0.0, 0.0], "weight": 0.01, "terminal_weight": 100.0},
             {"kind": "control", "weight": 0.01}],
}
LIMITED = dict(PENDULUM, constraint=[{"kind": "torque_limits", "lower": [-1.5, -1.5], "upper": [1.5, 1.5]}])


def solve(doc, *callbacks, solver=None):
    _, s = load_task(doc).build(solver=solver, callbacks=callbacks)
    return s.solve()


def rows(text):
    return [ln.split() for ln in text.splitlines() if ln.split() and ln.split()[0].isdigit()]


@pytest.mark.parametrize("doc,ncol", [(PENDULUM, 6), (LIMITED, 8)], ids=["fddp", "al"])
def test_verbose_table_is_the_history(doc, ncol):
    out = io.StringIO()
    res = solve(doc, CallbackVerbose(out, header_every=5))
    text = out.getvalue()
    table = rows(text)
    assert len(table) == res.iterations == len(res.history) > 5
    headers = [ln for ln in text.splitlines() if ln.split() and ln.split()[0] == "iter"]
    assert len(headers) == -(-res.iterations // 5)  # repeated every 5 lines, as Crocoddyl's every 10
    expected = ["iter", "cost", "stop", "step", "reg", "||ffeas||"] + (["violation", "round"] if ncol == 8 else [])
    assert headers[0].split() == expected
    for row, h in zip(table, res.history):
        assert len(row) == ncol
        assert int(row[0]) == h["iter"]
        assert float(row[1]) == pytest.approx(h["cost"], rel=1e-8)
        assert float(row[2]) == pytest.approx(h["stop"], rel=1e-3, abs=1e-300)
        assert float(row[3]) == pytest.approx(h["step"], abs=1e-4)
        assert float(row[4]) == pytest.approx(h["reg"], rel=0.06)
        assert float(row[5]) == pytest.approx(h["max_gap"], rel=6e-3, abs=1e-300)
        if ncol == 8:
            assert float(row[6]) == pytest.approx(h["max_violation"], rel=1e-3, abs=1e-300)
            assert int(row[7]) == h["al_round"]


@pytest.mark.parametrize("doc", [PENDULUM, LIMITED], ids=["fddp", "al"])
def test_logger_arrays_are_the_history(doc):
    log = CallbackLogger()
    res = solve(doc, log)
    h = res.history
    assert len(log.records) == res.iterations
    np.testing.assert_array_equal(log.iters, [r["iter"] for r in h])
    np.testing.assert_array_equal(log.costs, [r["cost"] for r in h])
    np.testing.assert_array_equal(log.stops, [r["stop"] for r in h])
    np.testing.assert_array_equal(log.steps, [r["step"] for r in h])
    np.testing.assert_array_equal(log.regs, [r["reg"] for r in h])
    np.testing.assert_array_equal(log.gaps, [r["max_gap"] for r in h])
    np.testing.assert_array_equal(log.violations, [r.get("max_violation", 0.0) for r in h])
    np.testing.assert_array_equal(log.rounds, [r.get("al_round", 0) for r in h])
    assert log.costs[-1] == pytest.approx(res.cost, rel=1e-12)


def test_al_iterations_count_over_all_rounds():
    """history[].iter counts over the AL rounds as the console does; round_iter restarts."""
    res = solve(LIMITED)
    assert res.al_rounds >= 2
    assert [h["iter"] for h in res.history] == list(range(1, res.iterations + 1))
    firsts = [h["round_iter"] for h in res.history if h["round_iter"] == 1]
    assert len(firsts) == len({h["al_round"] for h in res.history}) >= 2


@pytest.mark.parametrize("doc", [PENDULUM, LIMITED], ids=["fddp", "al"])
def test_debug_logging_one_record_per_iteration(doc, caplog):
    with caplog.at_level(logging.INFO, logger="pinddp.solver"):
        solve(doc)
    assert not [r for r in caplog.records if r.name == "pinddp.solver"]  # INFO: no per-iteration lines
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="pinddp.solver"):
        res = solve(doc)
    recs = [r for r in caplog.records if r.name == "pinddp.solver"]
    assert len(recs) == res.iterations and all(r.levelno == logging.DEBUG for r in recs)
    assert [int(r.getMessage().split()[0]) for r in recs] == [h["iter"] for h in res.history]
    assert float(recs[-1].getMessage().split()[2]) == pytest.approx(res.history[-1]["cost"], rel=1e-8)


def test_header_every_is_checked():
    with pytest.raises(InputError, match="header_every"):
        CallbackVerbose(header_every=0)
