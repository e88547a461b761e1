"""Progress of a batch on stderr: on a terminal, a tqdm bar (the `progress` /
`distributed` extras) with the counts converged / not converged / failed and tqdm's ETA;
without tqdm, or when stderr is not a terminal (a log), one plain line per solve with the
same counts and an ETA from the mean rate so far."""
from __future__ import annotations

import sys
import time

try:  # optional: pip install "pinddp[progress]"
    from tqdm import tqdm
except ImportError:  # pragma: no cover - exercised where tqdm is not installed
    tqdm = None

__all__ = ["Progress", "summary_line"]


def _counts(summary) -> str:
    return f"converged {summary.converged}, not {summary.not_converged}, failed {summary.failed}"


def summary_line(summary) -> str:
    """The closing line: counts, this run's solves and their rate."""
    head = "interrupted" if summary.interrupted else "done"
    return (f"batch {head}: {summary.total} solves, {_counts(summary)}"
            f" ({summary.solved} solved now in {summary.elapsed_s:.1f} s, {summary.solves_per_s:.2f} solves/s"
            f"{f', {summary.skipped} already done' if summary.skipped else ''}"
            f"{f', {summary.retried} resubmitted' if summary.retried else ''}) -> {summary.out_dir}")


class Progress:
    """on_row callback for run_batch: `Progress(total)(row, summary)`; done_before: rows
    already in the index (the bar starts there; it catches up at the first row anyway)."""

    def __init__(self, total: int, done_before: int = 0, stream=None, plain: bool | None = None):
        self.stream = sys.stderr if stream is None else stream
        self.total, self.before = total, done_before
        self.t0 = time.perf_counter()
        self.bar = None
        if plain is None:  # a log file gets lines, a terminal the bar
            plain = not getattr(self.stream, "isatty", lambda: False)()
        if tqdm is not None and not plain:
            self.bar = tqdm(total=total, initial=done_before, file=self.stream, unit="solve",
                            dynamic_ncols=True, smoothing=0.1)

    def __call__(self, row: dict, summary) -> None:
        done = summary.converged + summary.not_converged + summary.failed  # (earlier runs' rows too)
        if self.bar is not None:
            self.bar.set_postfix_str(_counts(summary), refresh=False)
            self.bar.update(done - self.bar.n)
            return
        rate = summary.solved / max(time.perf_counter() - self.t0, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        what = row["status"] if row.get("error") is None else "error"
        print(f"[{done}/{self.total}] {row['id']} {what} | {_counts(summary)} | ETA {eta:.0f} s",
              file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
