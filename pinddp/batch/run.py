"""Running a batch: submit each job to an executor, write each result as it arrives.

    summary = run_batch("sweep.toml", "out/", workers=4)           # local processes
    summary = run_batch(spec_dict, "out/", executor=dask_client)   # any submit()-er

The executor only needs `submit(fn, arg) -> future` with futures that offer
`add_done_callback` and `result()`: concurrent.futures executors and a Dask
`distributed.Client` both do. A solve is `solve_job(payload)`, a pure function of the task
dict in the payload, so a result does not depend on where it ran. Files: docs/batch.md.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing
import os
import pathlib
import queue
import time
import traceback

from ..errors import InputError, PinddpError
from ..tasks import solve_task
from .io import append_row, atomic_write_text, repair_index, save_trajectory
from .spec import BatchSpec, Job, load_spec
from .toml import dumps

__all__ = ["run_batch", "solve_job", "worker_probe", "BatchSummary", "LocalProcesses",
           "EXIT_OK", "EXIT_NOT_CONVERGED", "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_NOT_CONVERGED, EXIT_INTERRUPTED = 0, 3, 130
_POLL_S = 0.25  # queue wait: short, so that Ctrl-C is seen at once


# -- the worker side -----------------------------------------------------------------------------
def solve_job(payload: dict) -> dict:
    """Solve one job where it runs: payload {"id", "task" (a task dict), "attempt"} ->
    the result fields and xs (T+1, nx), us (T, nu), or {"id", "error"} if the solve raised.
    Everything the solve uses is built here from the task dict (nothing shared)."""
    try:
        r = solve_task(payload["task"])
    except Exception as exc:  # any failure of this one solve becomes its error row
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" ({pathlib.Path(last[0].filename).name}:{last[0].lineno})" if last else ""
        return {"id": payload["id"], "error": f"{type(exc).__name__}: {exc}{where}"}
    return {"id": payload["id"], "converged": bool(r.converged), "status": str(r.status),
            "cost": float(r.cost), "iterations": int(r.iterations), "solve_time_s": float(r.solve_time_s),
            "max_gap": float(r.max_gap), "max_violation": float(r.max_violation), "xs": r.xs, "us": r.us}


def worker_probe() -> bool:
    """Run on a Dask worker before the batch: unpickling it proves pinddp imports there."""
    return True


# -- executors -----------------------------------------------------------------------------------
class LocalProcesses:
    """`workers` local processes (concurrent.futures.ProcessPoolExecutor) that can be
    renewed after a worker died (BrokenProcessPool); forked from a server that has
    imported pinddp already, where the platform has one."""

    def __init__(self, workers: int):
        self.workers = workers
        methods = multiprocessing.get_all_start_methods()
        self.context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        if "forkserver" in methods:
            self.context.set_forkserver_preload([__name__])
        self.pool = self._new()

    def _new(self):
        return concurrent.futures.ProcessPoolExecutor(self.workers, mp_context=self.context)

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def renew(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.pool = self._new()

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


# -- the summary ---------------------------------------------------------------------------------
@dataclasses.dataclass
class BatchSummary:
    """What a batch did. Counts are over every job of the spec (earlier runs' rows too,
    with --resume); solved: solves finished by this run; retried: resubmissions after a
    lost worker; solves_per_s: this run's solves / elapsed_s [1/s]."""

    out_dir: str
    total: int
    skipped: int = 0
    solved: int = 0
    converged: int = 0
    not_converged: int = 0
    failed: int = 0
    retried: int = 0
    elapsed_s: float = 0.0
    interrupted: bool = False

    @property
    def solves_per_s(self) -> float:
        return self.solved / self.elapsed_s if self.elapsed_s > 0 else 0.0

    @property
    def exit_status(self) -> int:
        """As `pinddp solve`: 0 all converged, 3 some did not (or failed), 130 interrupted."""
        if self.interrupted:
            return EXIT_INTERRUPTED
        return EXIT_OK if self.converged == self.total else EXIT_NOT_CONVERGED

    def count(self, row: dict) -> None:
        if row.get("error") is not None:
            self.failed += 1
        elif row.get("converged"):
            self.converged += 1
        else:
            self.not_converged += 1

    def to_json(self) -> dict:
        return {**dataclasses.asdict(self), "solves_per_s": self.solves_per_s, "exit_status": self.exit_status}


# -- the output folder ---------------------------------------------------------------------------
def _row(job: Job, result: dict, task_file: str, trajectory: str | None) -> dict:
    row = {"id": job.id}
    if "error" in result:
        row.update(converged=False, status="error", cost=None, iterations=None, solve_time_s=None)
    else:
        row.update({k: result[k] for k in ("converged", "status", "cost", "iterations", "solve_time_s",
                                           "max_gap", "max_violation")})
    row.update(task_file=task_file, trajectory=trajectory, params=job.params)
    if "error" in result:
        row["error"] = result["error"]
    return row


def _digest(path: pathlib.Path):
    """The spec digest recorded in DIR/batch.json (None if unreadable)."""
    try:
        return json.loads(path.read_text()).get("digest")
    except (OSError, ValueError, AttributeError):
        return None


class _Output:
    """DIR: batch.json (which spec), index.jsonl (one row per solve), tasks/ID.toml (the
    task of each solve, alone), trajectories/ID.npz (xs, us)."""

    def __init__(self, out_dir, spec: BatchSpec, resume: bool):
        self.dir = pathlib.Path(out_dir).expanduser()
        if self.dir.exists() and not self.dir.is_dir():
            raise InputError(f"--out {str(out_dir)!r} is a file, not a directory")
        self.index = self.dir / "index.jsonl"
        meta = {"spec": spec.source, "name": spec.name, "kind": spec.kind, "jobs": len(spec.jobs),
                "digest": spec.digest}
        rows = repair_index(self.index) if resume else []
        if not resume and self.index.is_file() and self.index.stat().st_size:
            raise InputError(f"{str(self.index)!r} already holds solves: pass --resume to finish that "
                             "batch, or give another --out")
        old = self.dir / "batch.json"
        if resume and old.is_file() and _digest(old) != spec.digest:
            raise InputError(f"--resume: {str(self.dir)!r} holds a batch of another spec (its tasks differ); "
                             "give the same spec, or another --out")
        for sub in ("tasks", "trajectories"):
            (self.dir / sub).mkdir(parents=True, exist_ok=True)
        self.meta, self.ids = meta, [j.id for j in spec.jobs]
        atomic_write_text(old, json.dumps(meta, indent=1) + "\n")
        self.rows = {r["id"]: r for r in rows if r.get("id") in set(self.ids)}
        self.source = spec.source

    def mark_unfinished(self) -> list:
        """After Ctrl-C: batch.json says interrupted and lists the ids without a row (what
        --resume will solve); returns them."""
        unfinished = [i for i in self.ids if i not in self.rows]
        meta = dict(self.meta, interrupted=True, unfinished=unfinished)
        atomic_write_text(self.dir / "batch.json", json.dumps(meta, indent=1) + "\n")
        return unfinished

    def record(self, job: Job, result: dict) -> dict:
        """Write the task file, the trajectory, then the index row (so a row only names
        files that exist); each file atomically."""
        task_file = f"tasks/{job.id}.toml"
        header = (f"pinddp batch {self.source}: solve {job.id}\n"
                  f"reproduce alone with: pinddp solve {task_file}")
        atomic_write_text(self.dir / task_file, dumps(job.task, header=header))
        trajectory = None
        if "error" not in result:
            trajectory = f"trajectories/{job.id}.npz"
            save_trajectory(self.dir / trajectory, result["xs"], result["us"])
        row = _row(job, result, task_file, trajectory)
        append_row(self.index, row)
        self.rows[job.id] = row
        return row


# -- the loop ------------------------------------------------------------------------------------
class _Loop:
    """Submits the jobs, takes the finished futures from a queue (fed by done-callbacks,
    which both concurrent.futures and Dask futures run), resubmits after a lost worker."""

    def __init__(self, target, out: _Output, summary: BatchSummary, retries: int, on_row):
        self.target, self.out, self.summary, self.retries, self.on_row = target, out, summary, retries, on_row
        self.done: queue.SimpleQueue = queue.SimpleQueue()
        self.pending: dict = {}  # future -> job (the futures of the current submission round)
        self.attempts: dict = {}

    def submit(self, job: Job) -> None:
        attempt = self.attempts.get(job.id, 0)
        fut = self.target.submit(solve_job, {"id": job.id, "task": job.task, "attempt": attempt})
        self.pending[fut] = job
        fut.add_done_callback(self.done.put)

    def run(self, jobs: list) -> None:
        for job in jobs:
            self.submit(job)
        while self.pending:
            try:
                fut = self.done.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            self.take(fut)

    def take(self, fut) -> None:
        job = self.pending.pop(fut, None)
        try:
            result = fut.result()
        except concurrent.futures.CancelledError as exc:  # ours are no longer pending: someone else's
            if job is not None and job.id not in self.out.rows:
                self.retry(job, exc)
            return
        except concurrent.futures.BrokenExecutor as exc:  # a local worker died: the pool is gone
            if job is not None:
                self.pending[fut] = job
                self.renew(exc)
            return
        except Exception as exc:  # the solve ran nowhere (e.g. Dask's KilledWorker): again
            if job is not None and job.id not in self.out.rows:
                self.retry(job, exc)
            return
        if result.get("status") == "interrupted":  # its worker saw the Ctrl-C too: stop, no row
            raise KeyboardInterrupt
        if result["id"] not in self.out.rows:  # (a result can arrive twice after a renewal)
            jobs = {j.id: j for j in self.pending.values()}
            job = job if job is not None else jobs.get(result["id"])
            if job is not None:
                self.write(job, result)

    def write(self, job: Job, result: dict) -> None:
        row = self.out.record(job, result)
        self.summary.solved += 1
        self.summary.count(row)
        for f, j in list(self.pending.items()):  # a duplicate still under way: not needed
            if j.id == job.id:
                self.pending.pop(f)
                f.cancel()
        if self.on_row is not None:
            self.on_row(row, self.summary)

    def retry(self, job: Job, exc: BaseException) -> None:
        self.attempts[job.id] = self.attempts.get(job.id, 0) + 1
        if self.attempts[job.id] > self.retries:
            self.write(job, {"id": job.id, "error": f"lost its worker {self.attempts[job.id]} times, last: "
                                                     f"{type(exc).__name__}: {exc}"})
            return
        self.summary.retried += 1
        self.submit(job)

    def renew(self, exc: BaseException) -> None:
        """Every unfinished job of the broken pool goes to a new pool (one more attempt each)."""
        renew = getattr(self.target, "renew", None)
        if renew is None:
            raise PinddpError(f"the executor broke ({type(exc).__name__}: {exc}) and cannot be renewed; "
                              "the finished solves are on disk: run again with resume to finish") from None
        unfinished = [j for j in self.pending.values() if j.id not in self.out.rows]
        self.pending.clear()
        renew()
        for job in {j.id: j for j in unfinished}.values():
            self.retry(job, exc)

    def cancel(self) -> None:
        for fut in self.pending:
            fut.cancel()
        self.pending.clear()


def run_batch(spec, out_dir, executor=None, *, workers: int | None = None, resume: bool = False,
              retries: int = 3, on_row=None) -> BatchSummary:
    """Run every job of `spec` (a path, a dict or a BatchSpec) and write DIR = out_dir.

    executor: anything with submit(fn, arg) (a concurrent.futures Executor, a Dask Client);
    None: `workers` local processes (default: os.cpu_count()). resume: skip the ids already
    in DIR/index.jsonl. retries: resubmissions of a job whose worker was lost. on_row:
    called as on_row(row, summary) after each row is written. Ctrl-C (KeyboardInterrupt)
    stops the batch: the summary says interrupted, every finished solve is on disk, and
    DIR/batch.json lists the rest as "unfinished" (solves cut short write no row).
    """
    spec = load_spec(spec)
    out = _Output(out_dir, spec, resume)
    summary = BatchSummary(str(out.dir), len(spec.jobs), skipped=len(out.rows))
    for row in out.rows.values():
        summary.count(row)
    todo = [j for j in spec.jobs if j.id not in out.rows]
    if not todo:
        return summary
    own = executor is None
    if own:
        workers = (os.cpu_count() or 1) if workers is None else workers
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise InputError(f"workers must be an integer >= 1, got {workers!r}")
        executor = LocalProcesses(min(workers, len(todo)))
    loop = _Loop(executor, out, summary, retries, on_row)
    t0 = time.perf_counter()
    try:
        loop.run(todo)
    except KeyboardInterrupt:
        summary.interrupted = True
        loop.cancel()
        out.mark_unfinished()
    finally:
        summary.elapsed_s = time.perf_counter() - t0
        if own:
            executor.shutdown(wait=not summary.interrupted, cancel_futures=True)
    return summary

