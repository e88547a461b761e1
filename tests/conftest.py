"""Fixtures shared by the legged-robot tests: (StateMultibody, standing configuration).

OpenMP on one thread, set before Crocoddyl loads libgomp: the oracle's Eigen products
otherwise spin a thread per core on this loaded 2-core CI machine, which made the Talos
suite tests take 208 s instead of 18-29 s (pinddp's own solves limit BLAS themselves)."""
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
from _core_helpers import legged


@pytest.fixture(scope="module")
def anymal():
    return legged("anymal", "standing")


@pytest.fixture(scope="module")
def talos():
    return legged("talos_legs", "half_sitting")
