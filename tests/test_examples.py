"""Every example script runs headless to completion, from another working directory,
writing its outputs to the paths given on its command line.

Scripts are discovered (examples/*.py); each must define `main(argv=None) -> int` with
argparse options. QUICK gives the settings that keep a script's run short (scripts not
listed run with their defaults); `--json` / `--html` are added when the script has them
(see HTML for which scripts also write HTML here: the export is slow for mesh-heavy robots).
"""
from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import pathlib
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(p for p in EXAMPLES.glob("*.py") if not p.name.startswith("_"))

QUICK = {
    "reach_forward.py": ["--T", "60", "--dt", "0.02"],
    "reach_inverse.py": ["--T", "60", "--dt", "0.02"],
    "one_step_lookahead.py": ["--starts", "2", "--duration", "1.0", "--no-variants"],
    "mpc_reach.py": ["--steps", "20"],
    "crocoddyl_suite.py": ["quadrotor_invdyn/goal"],
}
HTML = {"reach_forward.py", "crocoddyl_suite.py"}


def load(path: pathlib.Path):
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses in a script look their module up there
    spec.loader.exec_module(module)
    return module


def options(module) -> str:
    """The script's --help text."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as info:
        module.main(["--help"])
    assert info.value.code == 0
    return out.getvalue()


def test_examples_exist():
    names = {p.name for p in SCRIPTS}
    assert {"reach_forward.py", "reach_inverse.py"} <= names
    stale = set(QUICK) - names
    assert not stale, f"QUICK lists scripts that are gone: {stale}"


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_example_runs_headless(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # runnable from any directory
    monkeypatch.setenv("MPLBACKEND", "Agg")
    module = load(path)
    assert callable(getattr(module, "main", None)), f"{path.name} has no main(argv)"
    helptext = options(module)
    argv = list(QUICK.get(path.name, []))
    out_json, out_html = tmp_path / "out" / "result.json", tmp_path / "out" / "result.html"
    out_json.parent.mkdir()
    if "--json" in helptext:
        argv += ["--json", str(out_json)]
    if "--html" in helptext and path.name in HTML:
        argv += ["--html", str(out_html)]
    if "--quiet" in helptext:
        argv += ["--quiet"]
    rc = module.main(argv)
    assert rc in (0, None), f"{path.name} {' '.join(argv)} returned {rc}"
    if "--json" in argv:
        assert isinstance(json.loads(out_json.read_text()), dict)
    if "--html" in argv:
        assert out_html.read_text().lower().startswith("<!doctype html")
    assert set(p.name for p in tmp_path.iterdir()) == {"out"}, "the script wrote outside its output paths"


@pytest.mark.parametrize("name,dynamics", [("reach_forward.py", "forward"), ("reach_inverse.py", "inverse")])
def test_reaching_examples_reach_the_target(name, dynamics, tmp_path):
    out = tmp_path / "r.json"
    assert load(EXAMPLES / name).main(["--quiet", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["dynamics"] == dynamics and doc["converged"] and doc["status"] == "converged"
    assert doc["final_position_error_m"] < 5e-3
    assert not doc["torque_limit_exceeded"]


def test_inverse_dynamics_torques_are_rnea_of_the_solution():
    """reach_inverse's torques, recomputed here with pin.rnea, drive ABA to the same accelerations."""
    import numpy as np
    import pinocchio as pin

    import pinddp

    ex = load(EXAMPLES / "reach_forward.py")
    robot, problem = ex.build_problem("inverse", T=20, dt=0.02)
    res = pinddp.FDDP(problem, max_iter=50).solve()
    tau = ex.joint_torques(robot, problem, res.xs, res.us)
    model, data, nq = robot.model, robot.model.createData(), robot.model.nq
    for t in (0, 7, 19):
        a = pin.aba(model, data, res.xs[t, :nq], res.xs[t, nq:], tau[t])
        np.testing.assert_allclose(a, res.us[t], atol=1e-8)


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_help_gives_the_whole_summary_paragraph(path):
    """--help describes the script with its docstring's first paragraph, not a cut-off first line."""
    module = load(path)
    summary = " ".join(module.__doc__.split("\n\n")[0].split())
    assert summary in " ".join(options(module).split())


def test_one_step_lookahead_writes_only_the_requested_html(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    module = load(EXAMPLES / "one_step_lookahead.py")
    out = tmp_path / "out"
    out.mkdir()
    argv = QUICK["one_step_lookahead.py"] + ["--quiet"]
    assert module.main(argv + ["--html", str(out / "a.html")]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["a.html"]
    assert (out / "a.html").read_text().lower().startswith("<!doctype html")


def test_one_step_lookahead_table_stays_aligned_on_wide_numbers():
    import types

    module = load(EXAMPLES / "one_step_lookahead.py")
    fields = [f for f, _, _ in module.MEASURES]

    def runs(*values):  # per run, every measure takes the given value
        return [types.SimpleNamespace(metrics=types.SimpleNamespace(**dict.fromkeys(fields, v))) for v in values]

    rows = [("a controller with a rather long label (x)", runs(1.234e5, 2.5e7)),
            ("short", runs(-1.234e-4, float("inf"))), ("PD", runs(0.0, 1.0))]
    lines = module.table(rows).splitlines()
    assert len({len(line) for line in lines}) == 1, lines
    # every column's entries end where its title ends (right-aligned), a blank before the next
    ends = [lines[0].index(title) + len(title) for _, title, _ in module.MEASURES]
    for line in lines[1:]:
        for end in ends:
            assert line[end - 1] != " " and line[end:end + 1] in ("", " "), (line, end)
    assert f"{(1.234e5 + 2.5e7) / 2:.4g} / 2.5e+07" in lines[2]  # peak acceleration (unscaled) in full
    assert "/ inf" in lines[3]


def test_constrained_html_calls_a_negative_distance_a_tolerated_penetration():
    module = load(EXAMPLES / "constrained_html.py")
    inside = module.approach_text(-1.01e-7, 1e-6)
    assert "penetration of 0.101 um" in inside and "within the tolerated violation tol_violation = 1 um" in inside
    assert "BEYOND the tolerated violation" in module.approach_text(-5e-6, 1e-6)
    clear = module.approach_text(2e-3, 1e-6)
    assert clear == "closest approach to the obstacle 2.0000 mm" and "penetration" not in clear


def test_crocoddyl_suite_example_saves_a_chained_phase(tmp_path):
    """A chained gait phase: the phases before it run first, and the saved trajectory
    starts where the previous phase ended (not at the robot's reference posture)."""
    import numpy as np

    module = load(EXAMPLES / "crocoddyl_suite.py")
    save = tmp_path / "pace.npz"
    assert module.main(["quadrupedal_gaits_fwddyn/1-trotting", "--save", str(save)]) == 0
    xs = np.load(save)["xs"]
    walk = module.solve("quadrupedal_gaits_fwddyn/0-walking")
    np.testing.assert_allclose(xs[0], walk.x_final, rtol=0, atol=1e-12)
    assert abs(xs[0][0] - xs[-1][0]) > 0.05  # the trot moved the base
    assert module.main(["quadrupedal_gaits_fwddyn/9-dancing"]) == 2


def test_crocoddyl_suite_example_draws_a_gaits_contact_forces(tmp_path):
    """A legged phase's page carries its contact forces (the arrows' legend, one foot path
    per foot); a phase without contacts (the quadrotor) has none."""
    module = load(EXAMPLES / "crocoddyl_suite.py")
    walk, fly = tmp_path / "walk.html", tmp_path / "fly.html"
    assert module.main(["quadrupedal_gaits_fwddyn/0-walking", "--html", str(walk)]) == 0
    page = walk.read_text()
    assert 'id="pinddp-legend"' in page and "Contact forces" in page
    assert all(foot in page for foot in ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"))
    assert module.main(["quadrotor_fwddyn/goal", "--html", str(fly)]) == 0
    assert 'id="pinddp-legend"' not in fly.read_text()
