"""Fixtures shared by the legged-robot tests: (StateMultibody, standing configuration)."""
import pytest
from _core_helpers import legged


@pytest.fixture(scope="module")
def anymal():
    return legged("anymal", "standing")


@pytest.fixture(scope="module")
def talos():
    return legged("talos_legs", "half_sitting")
