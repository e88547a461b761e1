"""Robot loading: example-robot-data names, locked joints, reference configurations,
frame look-up, and the errors that list what is allowed."""
import example_robot_data
import numpy as np
import pytest

from _core_helpers import PANDA_FINGERS, robot
from pinddp import FrameNotFound, InputError, JointNotFound, RobotNotFound, load_robot


def test_talos_arm_model_and_q0():
    r = robot("talos_arm")
    assert r.name == "talos_arm" and (r.model.nq, r.model.nv) == (7, 7)
    assert r.q0.shape == (7,) and np.all(np.isfinite(r.q0))
    assert r.frame_id("gripper_left_joint") == r.model.getFrameId("gripper_left_joint")


def test_locked_panda_fingers_reduce_the_model():
    r = robot("panda")
    assert r.locked_joints == tuple(PANDA_FINGERS)
    assert (r.model.nq, r.model.nv) == (7, 7)
    assert r.q0.shape == (7,)
    for name, q in r.reference_configurations.items():
        assert np.asarray(q).shape == (7,), name
    assert r.model.existFrame("panda_hand_tcp")


def test_kinova_has_nq_ne_nv():
    r = robot("kinova")
    assert r.model.nq == 9 and r.model.nv == 6
    assert r.configuration("default").shape == (9,)


def test_configuration_specs():
    r = robot("talos_arm")
    np.testing.assert_array_equal(r.configuration("default"), r.q0)
    q = np.linspace(0, 0.6, 7)
    np.testing.assert_array_equal(r.configuration(list(q)), q)
    with pytest.raises(InputError, match="nq = 7 entries, got 3"):
        r.configuration([0, 0, 0])
    with pytest.raises(InputError, match="valid: default"):
        r.configuration("no_such_posture")
    # a robot whose SRDF names its reference "default" (panda's) lists it once
    with pytest.raises(InputError, match="valid: default$"):
        robot("panda").configuration("standing")
    with pytest.raises(InputError, match="non-finite"):
        r.configuration([np.nan] * 7)


def test_errors_name_what_is_allowed():
    with pytest.raises(RobotNotFound, match="did you mean 'talos_arm'") as e:
        load_robot("talos_armm")
    assert "panda" in str(e.value)  # the valid names are listed
    with pytest.raises(JointNotFound, match="valid joints: .*panda_joint1"):
        load_robot("panda", locked_joints=["panda_finger_joint9"])
    with pytest.raises(FrameNotFound, match="valid frames: .*gripper_left_joint"):
        robot("talos_arm").frame_id("gripper_left_jiont")
    with pytest.raises(InputError, match="exactly one"):
        load_robot()
    with pytest.raises(InputError, match="URDF file not found"):
        load_robot(urdf="/nonexistent/robot.urdf")


def test_geometry_hangs_on_joints_the_model_has():
    # example-robot-data's talos_legs cuts its model to the legs but not its collision model
    raw = example_robot_data.load("talos_legs")
    assert any(g.parentJoint >= raw.model.njoints for g in raw.collision_model.geometryObjects)
    r = load_robot("talos_legs")
    for gm in (r.collision_model, r.visual_model):
        assert gm.ngeoms > 0 and all(g.parentJoint < r.model.njoints for g in gm.geometryObjects)
    kept = [g.name for g in raw.collision_model.geometryObjects if g.parentJoint < raw.model.njoints]
    assert [g.name for g in r.collision_model.geometryObjects] == kept
