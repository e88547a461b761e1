"""pinddp.viz.plot and `pinddp solve --plot`: one PNG of q, v, torques against their limits
and the convergence; its size is the documented one and every panel has drawn content."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from PIL import Image  # noqa: E402

from pinddp.tasks.loader import load_task, solve_task  # noqa: E402
from pinddp.viz.plot import figure_size_px, plot_solution  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _ink(png: pathlib.Path, fig) -> list[float]:
    """Fraction of non-white pixels strictly inside each panel's frame (3 px inset, so the
    frame itself does not count): an empty panel gives 0."""
    image = np.asarray(Image.open(png).convert("RGB")).astype(int)
    height = image.shape[0]
    fractions = []
    for ax in fig.axes:
        box = ax.get_window_extent()
        x0, x1 = int(box.x0) + 3, int(box.x1) - 3
        y0, y1 = height - int(box.y1) + 3, height - int(box.y0) - 3  # PIL rows run downwards
        inside = image[y0:y1, x0:x1]
        fractions.append(float(np.mean(np.any(inside < 245, axis=-1))))
    return fractions


@pytest.fixture(scope="module")
def talos():
    task = load_task("talos_arm")
    return task, solve_task(task)


def test_png_size_and_every_panel_drawn(talos, tmp_path):
    task, result = talos
    out = tmp_path / "talos_arm.png"
    fig = plot_solution(task, result, out, title="talos_arm")
    model = task.robot.model
    rows = max(model.nq, model.nv)
    assert Image.open(out).size == figure_size_px(rows) == (1300, round((1.25 * rows + 4.15) * 100))
    assert len(fig.axes) == model.nq + 2 * model.nv + 1  # q, v, torque per coordinate + convergence
    ink = _ink(out, fig)
    # a line with two dashed limits covers ~2-5 % of a small panel; an empty one 0
    assert min(ink) > 0.01, ink
    blank = tmp_path / "blank.png"
    empty = plot_solution(task, result, None)
    for ax in empty.axes:
        ax.clear()
        ax.set_axis_off()
        ax.set_frame_on(True)
    empty.savefig(blank)
    assert max(_ink(blank, empty)) < 0.005  # the measure sees an empty figure as empty


def test_limits_and_excess_are_drawn(talos):
    task, result = talos
    fig = plot_solution(task, result)
    model = task.robot.model
    q_axes = fig.axes[:model.nq]
    for i, ax in enumerate(q_axes):  # the two dashed URDF limits of each position
        dashed = sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--")
        np.testing.assert_allclose(dashed, [model.lowerPositionLimit[i], model.upperPositionLimit[i]], rtol=1e-12)
    # beyond a limit the excess is shaded: velocities past velocityLimit exist in this solve?
    v = result.xs[:, model.nq:]
    beyond = np.abs(v) > model.velocityLimit
    shaded = [bool(ax.collections) for ax in fig.axes[model.nq:model.nq + model.nv]]
    assert shaded == list(beyond.any(axis=0))


def test_al_rounds_marked_and_solver_result_accepted():
    task = load_task(ROOT / "tests" / "data" / "constrained_joint_limits.toml")
    result = solve_task(task, max_iter=15)
    rounds = [r["al_round"] for r in result.history]
    changes = sum(a != b for a, b in zip(rounds, rounds[1:]))
    assert changes >= 1
    fig = plot_solution(task.build_problem(), result.raw)  # a ShootingProblem and a SolverResult
    conv = fig.axes[-1]
    dotted = [line for line in conv.get_lines() if line.get_linestyle() == ":" and len(line.get_xdata())]
    assert len(dotted) == changes
    assert conv.get_yscale() == "log"
    assert {t.get_text() for t in conv.get_legend().get_texts()} >= {"cost", "stop measure", "max violation", "AL round"}


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_cli_plot_writes_png_and_checks_its_directory(tmp_path):
    out = tmp_path / "p.png"
    r = subprocess.run([sys.executable, "-m", "pinddp", "solve", "talos_arm", "--quiet", "--plot", str(out)],
                       capture_output=True, text=True, env=_env(), timeout=300)
    assert r.returncode == 0, r.stderr
    assert Image.open(out).size == figure_size_px(6)
    r = subprocess.run([sys.executable, "-m", "pinddp", "solve", "talos_arm", "--plot", str(tmp_path / "no" / "p.png")],
                       capture_output=True, text=True, env=_env(), timeout=300)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--plot" in r.stderr


def test_cli_plot_without_matplotlib_is_one_clear_line(tmp_path):
    # matplotlib made unimportable in a fresh interpreter: the core still runs
    code = ("import sys; sys.modules['matplotlib'] = None; from pinddp.cli import main; "
            f"sys.exit(main(['solve', 'talos_arm', '--plot', {str(tmp_path / 'p.png')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=300)
    assert r.returncode == 2
    assert r.stderr == "pinddp: error: --plot needs matplotlib: pip install pinddp[plot]\n"
    assert not (tmp_path / "p.png").exists()
