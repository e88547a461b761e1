"""Solver callbacks, as Crocoddyl's: `cb(solver, record)` after every iteration, with the
iteration's history record (the dict appended to SolverResult.history).

    log = CallbackLogger()
    solver = FDDP(problem, callbacks=[CallbackVerbose(), log])
    solver.solve()
    log.costs, log.stops, log.steps, log.regs, log.gaps        # one entry per iteration

Under the Augmented Lagrangian (pinddp.solvers.al) the records also carry `al_round` and
`max_violation`, and `iter` counts over all rounds.

Logging: the logger "pinddp.solver" emits one DEBUG record per iteration (the same
columns) and "pinddp.solvers.al" one INFO record per AL round.
"""
from __future__ import annotations

import sys

import numpy as np

from ..validation import as_int

__all__ = ["CallbackVerbose", "CallbackLogger", "VERBOSE_COLUMNS"]

# (record key, header, width, format): the verbose table's columns, Crocoddyl's order
VERBOSE_COLUMNS = (
    ("iter", "iter", 5, "d"), ("cost", "cost", 15, ".8e"), ("stop", "stop", 10, ".3e"),
    ("step", "step", 7, ".4f"), ("reg", "reg", 8, ".1e"), ("max_gap", "||ffeas||", 10, ".2e"),
)
_AL_COLUMNS = (("max_violation", "violation", 10, ".3e"), ("al_round", "round", 6, "d"))
_DEFAULTS = {"step": 0.0, "reg": 0.0, "max_gap": 0.0, "max_violation": 0.0}


class CallbackVerbose:
    """Print one line per iteration: iter, cost, stop, step (0: rejected), reg, ||ffeas||
    (the largest gap), and under the AL the largest violation and the round; the header
    is repeated every `header_every` lines (Crocoddyl: 10). stream: default sys.stdout
    (read at each line, so a redirected stdout is honoured)."""

    def __init__(self, stream=None, header_every: int = 10):
        self.stream = stream
        self.header_every = as_int(header_every, "header_every", low=1)
        self.lines = 0

    def columns(self, record: dict) -> tuple:
        return VERBOSE_COLUMNS + (_AL_COLUMNS if "al_round" in record else ())

    def header(self, record: dict) -> str:
        return " ".join(f"{title:>{w}}" for _, title, w, _ in self.columns(record))

    def line(self, record: dict) -> str:
        cells = []
        for key, _, w, fmt in self.columns(record):
            v = record.get(key, _DEFAULTS.get(key, float("nan")))
            cells.append(f"{int(v) if fmt == 'd' else float(v):>{w}{fmt}}")
        return " ".join(cells)

    def __call__(self, solver, record: dict) -> None:
        out = self.stream or sys.stdout
        if self.lines % self.header_every == 0:
            print(self.header(record), file=out)
        self.lines += 1
        print(self.line(record), file=out, flush=True)


class _Column:
    """A CallbackLogger attribute: one entry of every record as an array (`default` where
    a record lacks it)."""

    def __init__(self, key: str, default=0.0, dtype=float):
        self.key, self.default, self.dtype = key, default, dtype

    def __get__(self, logger, owner=None) -> np.ndarray:
        if logger is None:
            return self
        return np.array([r.get(self.key, self.default) for r in logger.records], dtype=self.dtype)


class CallbackLogger:
    """Record every iteration; after the solve, numpy arrays (one entry per iteration):
    iters, costs, stops, steps (0: rejected), regs, gaps (largest gap), violations (0
    without constraints), rounds (AL round, 0 without), and `records` (the dicts)."""

    def __init__(self):
        self.records: list[dict] = []

    def __call__(self, solver, record: dict) -> None:
        self.records.append(record)  # the AL completes its records after this call: keep the dict

    iters = _Column("iter", 0, int)
    costs = _Column("cost", np.nan)
    stops = _Column("stop", np.nan)
    steps = _Column("step")
    regs = _Column("reg")
    gaps = _Column("max_gap")
    violations = _Column("max_violation")
    rounds = _Column("al_round", 0, int)
