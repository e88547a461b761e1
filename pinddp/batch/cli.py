"""`pinddp batch SPEC.toml --out DIR [--workers N | --scheduler ADDRESS] [--resume] [--quiet]`

Exit status as `pinddp solve`: 0 every solve converged, 3 some did not (or failed), 2 bad
input (one line on stderr, printed by pinddp.cli), 130 interrupted (Ctrl-C) with every
finished solve on disk and the others listed as "unfinished" in DIR/batch.json. docs/batch.md.
"""
from __future__ import annotations

import argparse
import sys

from .cluster import connect
from .progress import Progress, summary_line
from .run import run_batch
from .spec import load_spec
from ..tasks.outputs import ctrl_c_interrupts
from ..validation import option_value

__all__ = ["add_batch_arguments", "run_batch_command"]


def add_batch_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `pinddp batch` on its subparser."""
    p.add_argument("spec", metavar="SPEC.toml", help="the batch spec (docs/batch.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder: index.jsonl, tasks/, trajectories/")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=option_value(int, 1), metavar="N",
                       help="N local processes (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a Dask distributed scheduler, tcp://HOST:PORT (workers need pinddp)")
    p.add_argument("--resume", action="store_true", help="skip the solves already in DIR/index.jsonl")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no closing line")
    p.add_argument("--connect-timeout", type=option_value(float, 0, low_open=True), default=10.0, metavar="SECONDS",
                   help="give up on an unreachable --scheduler after this long (default 10)")
    p.add_argument("--retries", type=int, default=3, metavar="N",
                   help="resubmissions of a solve whose worker was lost (default 3)")


def run_batch_command(args) -> int:
    """Run `pinddp batch` from parsed arguments; returns the exit status. Bad input raises
    a PinddpError (pinddp.cli prints it as one line, exit status 2)."""
    spec = load_spec(args.spec)  # spec errors before connecting or starting anything
    client = None
    if args.scheduler:
        client = connect(args.scheduler, args.connect_timeout, quiet=args.quiet)
    progress = None
    try:
        progress = None if args.quiet else Progress(len(spec.jobs))
        with ctrl_c_interrupts():
            summary = run_batch(spec, args.out, executor=client, workers=args.workers,
                                resume=args.resume, retries=max(args.retries, 0), on_row=progress)
    finally:
        if progress is not None:
            progress.close()
        if client is not None:
            client.close()
    if not args.quiet:
        print(summary_line(summary), file=sys.stderr)
        if summary.interrupted:
            print(f"pinddp batch: interrupted: the solves without a row are listed as \"unfinished\" in "
                  f"{summary.out_dir}/batch.json; --resume finishes them", file=sys.stderr)
    return summary.exit_status
