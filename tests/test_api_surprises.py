"""What a Crocoddyl user may trip on, documented in the README and checked here: cost
names after task.build(), one running model shared by the knots, [robot].package_dirs,
the --json keys."""
from __future__ import annotations

import pathlib
import re
import shutil

import numpy as np
import pinocchio as pin
import pytest

import pinddp
from pinddp.errors import TaskError
from pinddp.tasks.loader import load_task

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARE = pathlib.Path(pin.__file__).resolve().parents[4] / "share"  # cmeel.prefix/share
URDF = SHARE / "example-robot-data/robots/double_pendulum_description/urdf/double_pendulum.urdf"


def test_cost_terms_are_named_by_kind_unless_named():
    problem, _ = load_task("panda").build()
    assert list(problem.running_models[0].costs.terms) == ["frame_placement", "state", "control"]
    doc = {"robot": {"model": "double_pendulum"}, "problem": {"T": 5, "dt": 0.02},
           "cost": [{"kind": "state", "weight": 1.0}, {"kind": "state", "weight": 2.0},
                    {"kind": "control", "name": "effort", "weight": 0.1}]}
    problem, _ = load_task(doc).build()
    assert list(problem.running_models[0].costs.terms) == ["state", "state_2", "effort"]


def test_one_running_model_serves_every_knot():
    """The README's rule: editing running_models[t] in a loop edits one object; a list of
    per-knot models gives each knot its own reference."""
    problem, _ = load_task("double_pendulum").build()
    T = problem.T
    assert all(m is problem.running_models[0] for m in problem.running_models)
    name = next(n for n, term in problem.running_models[0].costs.terms.items()
                if isinstance(term.residual, pinddp.StateResidual))
    for t in range(T):
        problem.running_models[t].costs[name].residual.reference = [0.0, t / T, 0.0, 0.0]
    refs = [m.costs[name].residual.reference[1] for m in problem.running_models]
    assert refs == [(T - 1) / T] * T  # the last value, everywhere
    state = problem.state
    dyn = pinddp.ForwardDynamics(state)

    def knot(t):
        costs = pinddp.CostSum(state, dyn.nu)
        costs.add("state", pinddp.StateResidual(state, dyn.nu, [0.0, t / T, 0.0, 0.0]), 1.0)
        return pinddp.ActionModel(dyn, costs, dt=0.02)

    terminal = pinddp.ActionModel(dyn, pinddp.CostSum(state, dyn.nu), terminal=True)
    per_knot = pinddp.ShootingProblem(problem.x0, [knot(t) for t in range(T)], terminal)
    assert [m.costs["state"].residual.reference[1] for m in per_knot.running_models] == [t / T for t in range(T)]


def _urdf_task(tmp_path, package_dirs=None):
    shutil.copy(URDF, tmp_path / "pendulum.urdf")  # away from its meshes' package
    robot = '[robot]\nurdf = "pendulum.urdf"\n' + (f"package_dirs = {package_dirs!r}\n".replace("'", '"')
                                                   if package_dirs is not None else "")
    path = tmp_path / "task.toml"
    path.write_text(robot + '[problem]\nT = 5\ndt = 0.02\n[[cost]]\nkind = "control"\nweight = 1.0\n')
    return path


@pytest.mark.skipif(not URDF.is_file(), reason="example-robot-data's double pendulum URDF not found")
def test_package_dirs_relative_to_the_task_file_and_checked(tmp_path):
    (tmp_path / "models").symlink_to(SHARE, target_is_directory=True)
    task = load_task(_urdf_task(tmp_path, ["models"]))
    assert task.package_dirs == (str(tmp_path / "models"),)
    assert task.robot.visual_model.ngeoms > 0  # the meshes were found: the page draws the robot
    with pytest.raises(TaskError, match=r"\[robot\]\.package_dirs: 'nowhere' is not a folder"):
        load_task(_urdf_task(tmp_path, ["nowhere"]))


def test_documented_json_keys_are_the_json():
    doc = pinddp.solve_task(load_task("double_pendulum"), max_iter=2).to_json()
    readme = (ROOT / "README.md").read_text()
    design = (ROOT / "docs" / "design.md").read_text()
    section3 = design[design.index("## 3."):design.index("## 4.")]
    for text in (readme, section3):
        para = text[text.index("--json FILE|-`"):]
        para = para[:para.index("history")]
        assert set(re.findall(r"`(\w+)`", para)) >= set(doc) - {"history"}
    assert doc["message"]
