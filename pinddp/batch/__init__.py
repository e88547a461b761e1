"""Batches of solves (`pinddp batch`, docs/batch.md): sweeps and datasets of trajectories
on local processes or a Dask distributed cluster.

    from pinddp.batch import run_batch
    summary = run_batch("examples/batch_random_targets.toml", "out/", workers=2)
"""
from .run import BatchSummary, run_batch, solve_job
from .spec import BatchSpec, Job, load_spec
from .toml import dumps as toml_dumps

__all__ = ["run_batch", "load_spec", "solve_job", "BatchSpec", "BatchSummary", "Job", "toml_dumps"]
