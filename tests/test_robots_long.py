"""Finding one's way in a robot: `pinddp robots --long` (nq, nv, end-effector / foot frames,
SRDF references, task file), `pinddp robots --show NAME` (a commented task template), and
the robot-load cache behind them (pinddp.multibody.robots)."""
from __future__ import annotations

import os
import pathlib
import pickle
import subprocess
import sys
import tomllib

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest

from pinddp.multibody.robots import clear_robot_cache, load_robot
from pinddp.tasks.catalogue import bundled_tasks, end_effector_frames, robot_info, task_template
from pinddp.tasks.loader import load_task, solve_task
from pinddp.viz.html import export_task_html

ROOT = pathlib.Path(__file__).resolve().parents[1]


def pinddp(*args):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "pinddp", *args], capture_output=True, text=True, env=env,
                          timeout=300)


def _reduced_nq(name: str, locked) -> int:
    """nq from example-robot-data and Pinocchio directly, locking as the task file does."""
    model = example_robot_data.load(name).model
    ids = [model.getJointId(j) for j in locked]
    return pin.buildReducedModel(model, ids, pin.neutral(model)).nq


def test_robots_long_names_frames_and_nq():
    r = pinddp("robots", "--long", "panda", "talos_arm")
    assert r.returncode == 0, r.stderr
    blocks = {b.split(":")[0]: b for b in r.stdout.strip().split("\n") if not b.startswith(" ")}
    lines = r.stdout.splitlines()
    for name, frame in (("panda", "panda_hand_tcp"), ("talos_arm", "gripper_left_base_link")):
        locked = tomllib.loads(bundled_tasks()[name].read_text())["robot"].get("locked_joints", [])
        nq = _reduced_nq(name, locked)
        assert f"nq {nq}," in blocks[name] and f"task {name}.toml" in blocks[name]
        detail = lines[lines.index(blocks[name]) + 1]
        assert detail.startswith("  frames: ") and frame in detail
        # the frame the bundled task targets is among the candidates
        task_frames = [c["frame"] for c in tomllib.loads(bundled_tasks()[name].read_text())["cost"] if "frame" in c]
        assert set(task_frames) <= set(robot_info(name).effector_frames)
    assert "half_sitting" in lines[lines.index(blocks["talos_arm"]) + 2]  # talos' SRDF reference
    assert "2 robots" in r.stderr and "s loading them" in r.stderr


def test_robots_show_is_a_commented_copy_of_the_bundled_task(tmp_path):
    r = pinddp("robots", "--show", "panda")
    assert r.returncode == 0, r.stderr
    assert tomllib.loads(r.stdout) == tomllib.loads(bundled_tasks()["panda"].read_text())
    assert "# frames a task may target: panda_hand_tcp" in r.stdout
    assert task_template("panda") == r.stdout
    (tmp_path / "my_task.toml").write_text(r.stdout)
    assert load_task(tmp_path / "my_task.toml").T == 100  # a valid task as printed
    bad = pinddp("robots", "--show", "pandaa")
    assert bad.returncode == 2 and "did you mean 'panda'" in bad.stderr and bad.stderr.count("\n") == 1


def test_end_effector_heuristics_on_a_hand_built_tree():
    # base -> j1 -> {j2 (leaf: "wrist_link", "tool0"), j3 (leaf: "left_sole"), j4 (leaf: "claw")}
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    j2 = model.addJoint(j1, pin.JointModelRY(), pin.SE3.Identity(), "j2")
    j3 = model.addJoint(j1, pin.JointModelRY(), pin.SE3.Identity(), "j3")
    j4 = model.addJoint(j1, pin.JointModelRY(), pin.SE3.Identity(), "j4")
    for j, body in ((j1, "upper_link"), (j2, "wrist_link"), (j3, "left_sole"), (j4, "claw")):
        model.addBodyFrame(body, j, pin.SE3.Identity(), 0)
    model.addFrame(pin.Frame("tool0", j2, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    # named ones first by rank (tool before sole), then the leaves' last frames; no joint frames
    assert end_effector_frames(model) == ["tool0", "left_sole", "claw"]


def test_cache_returns_the_same_robot_and_nothing_writes_to_it(tmp_path):
    clear_robot_cache()
    a = load_robot("talos_arm", locked_joints=["gripper_left_joint"])
    assert load_robot("talos_arm", locked_joints=("gripper_left_joint",)) is a
    assert load_robot("talos_arm") is not a and load_robot("talos_arm").model.nq == a.model.nq + 1
    with pytest.raises(ValueError):
        a.q0[0] = 1.0  # read-only arrays
    with pytest.raises(TypeError):
        a.reference_configurations["mine"] = a.q0
    # a solve and an HTML export on the cached robot leave its models as a fresh load has them
    task = load_task("talos_arm")
    assert task.robot is a
    export_task_html(tmp_path / "t.html", task, solve_task(task))
    clear_robot_cache()
    fresh = load_robot("talos_arm", locked_joints=["gripper_left_joint"])
    assert fresh is not a and fresh.model == a.model
    assert fresh.collision_model.ngeoms == a.collision_model.ngeoms
    np.testing.assert_array_equal(fresh.q0, a.q0)
    # batch workers receive robots by pickle: the copy is as read-only and equal
    copy = pickle.loads(pickle.dumps(a))
    assert copy.model == a.model and dict(copy.reference_configurations).keys() == a.reference_configurations.keys()
    assert not copy.q0.flags.writeable and copy.locked_joints == a.locked_joints


def test_cache_reloads_an_edited_urdf(tmp_path):
    urdf = tmp_path / "arm.urdf"
    link = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    joint = '<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/><axis xyz="0 0 1"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>'
    urdf.write_text(f'<robot name="arm">{link.format("a")}{link.format("b")}{joint.format("j1", "a", "b")}</robot>')
    one = load_robot(urdf=str(urdf))
    assert load_robot(urdf=str(urdf)) is one and one.model.nq == 1
    urdf.write_text(f'<robot name="arm">{link.format("a")}{link.format("b")}{link.format("c")}'
                    f'{joint.format("j1", "a", "b")}{joint.format("j2", "b", "c")}</robot>')
    os.utime(urdf, ns=(os.stat(urdf).st_atime_ns, os.stat(urdf).st_mtime_ns + 10**9))
    assert load_robot(urdf=str(urdf)).model.nq == 2
