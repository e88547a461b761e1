"""The Dask distributed path: connect to a scheduler, check that its workers can run
pinddp, before any solve. Dask is imported here only (the `distributed` extra)."""
from __future__ import annotations

import logging

from ..errors import InputError
from .run import worker_probe

__all__ = ["connect"]


def _client_class():
    # imported here, not at the top: the core and the local-process path work without dask
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs Dask distributed, which is not installed: "
                         "pip install 'pinddp[distributed]' (or use --workers N)") from None
    return Client


def connect(address: str, timeout: float = 10.0, quiet: bool = False, probe_timeout: float = 120.0):
    """A distributed.Client on `address` (tcp://HOST:PORT) with at least one worker that
    imports pinddp. InputError when the scheduler does not answer within `timeout` [s], has
    no worker after another `timeout`, or no worker runs a first pinddp call within
    `probe_timeout` [s] (a fresh worker imports pinddp and Pinocchio then: seconds)."""
    Client = _client_class()
    if quiet:  # the client's own warnings (e.g. a lost worker) would break --quiet
        logging.getLogger("distributed").setLevel(logging.ERROR)
    hint = f"start one with 'dask scheduler' and workers with 'dask worker {address}'"
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address!r} within {timeout:g} s "
                         f"({type(exc).__name__}: {exc}); {hint}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise InputError(f"the Dask scheduler at {address!r} has no workers (waited {timeout:g} s); "
                             f"start some with 'dask worker {address}'") from None
        try:
            client.submit(worker_probe, pure=False).result(timeout=probe_timeout)
        except Exception as exc:
            raise InputError(f"the Dask workers of {address!r} did not run pinddp ({type(exc).__name__}: "
                             f"{exc}); install pinddp where the workers run") from None
    except BaseException:
        client.close()
        raise
    return client
