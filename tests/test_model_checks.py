"""Physical checks of robot models at load (pinddp.multibody.model_checks, docs/design.md
section 2): modified copies of example-robot-data's double_pendulum URDF, loaded through a
task file and through `pinddp solve`; each fault is one line naming the link or joint."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest
from example_robot_data.robots_loader import ROBOTS

from pinddp import InputError, TaskError, load_robot
from pinddp.tasks.loader import load_task

ROOT = pathlib.Path(__file__).resolve().parents[1]
STOCK = pathlib.Path(ROBOTS["double_pendulum"]().df_path)
SHARE = STOCK.parents[4]  # holds example-robot-data/robots/...: the package:// root

TASK = """
[robot]
urdf = "{urdf}"
package_dirs = ["{share}"]

[problem]
T = 10
dt = 0.01

[[cost]]
kind = "state"
weight = 1.0
{extra}
"""


def variant(tmp_path, name, old=None, new=None, text=None) -> pathlib.Path:
    """A copy of the stock double_pendulum URDF with the first `old` replaced by `new`."""
    src = STOCK.read_text() if text is None else text
    if old is not None:
        assert old in src
        src = src.replace(old, new, 1)
    path = tmp_path / f"{name}.urdf"
    path.write_text(src)
    return path


def task_file(tmp_path, urdf, extra="") -> pathlib.Path:
    path = tmp_path / f"{urdf.stem}.toml"
    path.write_text(TASK.format(urdf=urdf, share=SHARE, extra=extra))
    return path


def load_error(tmp_path, urdf, extra=""):
    with pytest.raises(InputError) as info:
        load_task(task_file(tmp_path, urdf, extra))
    return str(info.value)


FAULTS = {  # name: (old, new, fragments of the message)
    "negative_mass": ('value="0.26703"', 'value="-0.26703"', ["link 'link1'", "negative mass -0.26703 kg"]),
    "zero_mass": ('value="0.33238"', 'value="0"',
                  ["link 'link2'", "mass 0 kg", "joint 'joint2'", "singular", "locked_joints"]),
    "nan_mass": ('value="0.33238"', 'value="nan"', ["link 'link2'", "mass nan kg"]),
    "triangle": ('ixx="0.0011753"', 'ixx="0.01"',  # ixx > iyy + izz = 0.00118
                 ["link 'link2'", "triangle inequality", "0.01"]),
    "not_psd": ('ixx="0.0011753"', 'ixx="-0.0011753"', ["link 'link2'", "not positive semi-definite"]),
    "lower_above_upper": ('lower="0"', 'lower="1"', ["joint 'joint1'", "lower 1 > upper 0"]),
}


def test_stock_urdf_loads_with_its_geometry(tmp_path):
    task = load_task(task_file(tmp_path, variant(tmp_path, "stock")))
    assert task.robot.collision_model.ngeoms == 3 and task.robot.geometry_note == ""


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_unphysical_model_refused_at_load(tmp_path, fault):
    old, new, fragments = FAULTS[fault]
    msg = load_error(tmp_path, variant(tmp_path, fault, old, new))
    assert "\n" not in msg
    for f in fragments:
        assert f in msg, (f, msg)


def test_negative_mass_behind_a_fixed_joint_is_still_named(tmp_path):
    """A fixed child link is merged into its parent by Pinocchio (mass 0.33238 - 0.1 > 0):
    the URDF's own <inertial> is checked before the merge."""
    extra = """  <link name="tip"><inertial><origin xyz="0 0 0.2" rpy="0 0 0"/><mass value="-0.1"/>
    <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial></link>
  <joint name="tip_joint" type="fixed"><parent link="link2"/><child link="tip"/></joint>
</robot>"""
    text = STOCK.read_text().replace("</robot>", extra)
    msg = load_error(tmp_path, variant(tmp_path, "hidden", text=text))
    assert "link 'tip'" in msg and "negative mass -0.1 kg" in msg


def test_massless_finger_joints_unlocked_are_refused_locked_load():
    """bravo7_gripper's fingers have mass 0 (stock): refused as a free joint, fine locked
    (as its bundled task does)."""
    with pytest.raises(InputError, match="bravo_finger1_link.*mass 0 kg.*locked_joints"):
        load_robot("bravo7_gripper")
    robot = load_robot("bravo7_gripper", locked_joints=["bravo_finger1_joint", "bravo_finger2_joint"])
    assert robot.model.nv == 6


def test_truncated_urdf_one_line_and_no_cpp_chatter(tmp_path, capfd):
    text = STOCK.read_text()
    urdf = variant(tmp_path, "truncated", text=text[: len(text) // 2])
    msg = load_error(tmp_path, urdf)
    out, err = capfd.readouterr()
    assert "cannot parse URDF" in msg and "truncated.urdf" in msg and "\n" not in msg
    assert "XML" in msg  # the parser's own reason, kept in the message
    assert err == "" and out == ""  # urdfdom printed nothing to the terminal


def test_missing_mesh_named_and_package_dirs_suggested(tmp_path, capfd):
    urdf = variant(tmp_path, "missing_mesh", "meshes/link1.stl", "meshes/no_such_link.stl")
    robot = load_task(task_file(tmp_path, urdf)).robot  # the kinematics still load
    assert capfd.readouterr().err == ""  # no C++ warning on the terminal (the log names the mesh)
    assert robot.collision_model.ngeoms == 0
    assert "no_such_link.stl" in robot.geometry_note and "package_dirs" in robot.geometry_note
    obstacle = '[[constraint]]\nkind = "obstacle"\nshape = "sphere"\ncenter = [0.0, 1.0, 1.0]\nradius = 0.1\n'
    with pytest.raises(TaskError) as info:
        load_task(task_file(tmp_path, urdf, obstacle))
    msg = str(info.value)
    assert "collision geometry did not load" in msg and "no_such_link.stl" in msg and "package_dirs" in msg


# -- URDF limits of 0 (the stock double_pendulum: effort = velocity = 0, lower = upper = 0) --
@pytest.mark.parametrize("table, fragments", [
    ('kind = "torque_limits"', ["joint 'joint1'", "effort limit 0", "give lower and upper"]),
    ('kind = "joint_velocity_limits"\njoints = ["joint2"]', ["joint 'joint2'", "velocity limit 0"]),
    ('kind = "torque_limits"\nupper = [1.0, 1.0]', ["joint 'joint1'", "effort limit 0"]),  # lower from the URDF
    ('kind = "joint_position_limits"', ["joint 'joint1'", "position range [0, 0]"]),
])
def test_zero_urdf_limits_asked_are_refused(tmp_path, table, fragments):
    msg = load_error(tmp_path, variant(tmp_path, "stock"), f"[[constraint]]\n{table}\n")
    assert "[[constraint]] #1" in msg
    for f in fragments:
        assert f in msg, (f, msg)


def test_zero_urdf_limits_not_asked_or_given_load(tmp_path):
    urdf = variant(tmp_path, "stock")
    given = '[[constraint]]\nkind = "torque_limits"\nlower = [-1.5, -1.5]\nupper = [1.5, 1.5]\n'
    task = load_task(task_file(tmp_path, urdf, given))
    assert task.build_problem().running_models[0].constraints[0].nc == 4
    assert load_task(task_file(tmp_path, urdf)).build_problem().running_models[0].constraints == []


# -- the command line: exit 2, one line on stderr ------------------------------------------
def _solve(task: pathlib.Path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pinddp", "solve", str(task), "--quiet"], capture_output=True,
                          text=True, env=env, timeout=300)


@pytest.mark.parametrize("fault", ["negative_mass", "truncated"])
def test_cli_exits_2_with_one_line(tmp_path, fault):
    if fault == "truncated":
        text = STOCK.read_text()
        urdf = variant(tmp_path, fault, text=text[: len(text) // 2])
        fragment = "cannot parse URDF"
    else:
        urdf = variant(tmp_path, fault, *FAULTS[fault][:2])
        fragment = "link 'link1' has a negative mass -0.26703 kg"
    proc = _solve(task_file(tmp_path, urdf))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pinddp: error: ") and fragment in lines[0], proc.stderr
