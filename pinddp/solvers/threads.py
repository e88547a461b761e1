"""One BLAS thread while a solve runs.

The backward pass multiplies per-knot matrices of a few tens to a hundred rows (130 x 91
by 91 x 91 for a 45-dof robot). From about 30 dof up they pass OpenBLAS's threshold for
threading, and its default of one thread per core then costs more in synchronisation
than it saves: on a loaded 2-core machine one knot's product pair took 4975 us with two
threads against 538 us with one (45 dof), and a centauro trot 313 s against 7.1 s, with
the same iterations and cost. Solves are single-threaded by design (batch parallelism is
across processes), so every solve runs with the BLAS libraries numpy and scipy loaded
limited to one thread (threadpoolctl), and puts the previous limits back when it ends.
"""
from __future__ import annotations

import contextlib
import threading

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]

_controller: ThreadpoolController | None = None
_lock = threading.Lock()


def _blas() -> ThreadpoolController:
    # built once, at the first solve: by then numpy's and scipy's BLAS are loaded (it lists
    # the libraries loaded when it is built); a controller's limit() costs ~0.04 ms
    global _controller
    with _lock:
        if _controller is None:
            _controller = ThreadpoolController()
        return _controller


@contextlib.contextmanager
def one_blas_thread():
    """The block runs with the BLAS libraries limited to one thread."""
    with _blas().limit(limits=1, user_api="blas"):
        yield
