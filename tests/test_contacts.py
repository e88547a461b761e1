"""Floating-base actuation and contact dynamics (pinddp.multibody.contacts) on a quadruped
(anymal, four 3D point feet) and a biped (talos_legs, two 6D soles): derivatives against
finite differences on the configuration manifold, values and derivatives against
Crocoddyl's DifferentialActionModelContactFwdDynamics, quasi-static controls."""
from __future__ import annotations

import numpy as np
import pinocchio as pin  # before crocoddyl
import pytest
import example_robot_data as erd

from pinddp.errors import InputError
from pinddp.multibody.dynamics import Actuation
from pinddp.multibody.state import StateMultibody

ANYMAL_FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
TALOS_FEET = ("left_sole_link", "right_sole_link")


@pytest.fixture(scope="module")
def anymal():
    model = erd.load("anymal").model
    return StateMultibody(model), model.referenceConfigurations["standing"].copy()


@pytest.fixture(scope="module")
def talos():
    model = erd.load("talos_legs").model
    return StateMultibody(model), model.referenceConfigurations["half_sitting"].copy()


def test_floating_base_actuation(anymal):
    state, _ = anymal
    act = Actuation.floating_base(state)
    assert act.nu == state.nv - 6
    u = np.arange(1.0, act.nu + 1)
    np.testing.assert_array_equal(act.tau(u), np.r_[np.zeros(6), u])


def test_floating_base_needs_a_free_flyer():
    arm = StateMultibody(erd.load("double_pendulum").model)
    with pytest.raises(InputError, match="free-flyer root joint"):
        Actuation.floating_base(arm)
