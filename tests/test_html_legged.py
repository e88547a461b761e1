"""The HTML page of a legged robot (pinddp.viz.html, scene, report): the floating base moves,
the floor, the feet's paths, the contact-force arrows and the report's contact plots,
checked in the decoded scene against forces derived by hand (the KKT system of the rigid
contacts) and in headless Chromium (docs/design.md section 5)."""
from __future__ import annotations

import json
import pathlib
import re

import numpy as np
import pinocchio as pin
import pytest
from test_visualization import CHROMIUM, VIEW, needs_chromium, page_config, pixels, run_chromium, scene_commands

from _core_helpers import ANYMAL_FEET
from pinddp.errors import FrameNotFound, InputError
from pinddp.tasks.loader import load_task, solve_task
from pinddp.viz.html import export_html, export_task_html

S, N, DT = 1, 5, 0.02  # support knots, step knots, dt [s]: a short trot, T = 2 S + 2 (N + 1) = 14
MU, KD = 0.7, 50.0  # Crocoddyl's quadruped gaits: friction coefficient, contact damping gain
LF, RF, LH, RH = ANYMAL_FEET


def schedule():
    """(feet in contact, impacting feet) per running knot of Crocoddyl's trot: support, the
    RF + LH step and its touch-down, support, the LF + RH step and its touch-down."""
    four = set(ANYMAL_FEET)
    knots = [(four, set())] * S + [({LF, RH}, set())] * N + [(set(), {RF, LH})]
    return knots + [(four, set())] * S + [({RF, LH}, set())] * N + [(set(), {LF, RH})]


@pytest.fixture(scope="module")
def trot():
    doc = {"name": "short_trot", "robot": {"model": "anymal", "q0": "standing"},
           "gait": {"kind": "trotting", "feet": list(ANYMAL_FEET), "dt": DT, "step_length": 0.15,
                    "step_height": 0.1, "step_knots": N, "support_knots": S},
           "solver": {"name": "fddp", "max_iter": 40}}
    task = load_task(doc)
    return task, solve_task(task)


@pytest.fixture(scope="module")
def page(trot, tmp_path_factory):
    task, result = trot
    return export_task_html(tmp_path_factory.mktemp("legged") / "trot.html", task, result, geometry="collision")


@pytest.fixture(scope="module")
def commands(page):
    return scene_commands(page)


def clips_of(commands):
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: {t["name"]: [k["value"] for k in t["keys"]] for t in a["clip"]["tracks"]}
            for a in anim["animations"]}


def kkt_forces(model, q, v, u, feet):
    """{foot: force (3,) [N], world axes} of rigid point contacts at `feet` with damping KD,
    from the KKT system [M Jc^T; Jc 0] [a; -f] = [tau - b; -(gamma + KD vc)], tau = [0_6; u]
    (gamma: the feet's classical acceleration at a = 0, vc: their velocity)."""
    data = model.createData()
    rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    b = pin.rnea(model, data, q, v, np.zeros(model.nv))
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    ids = [model.getFrameId(f) for f in feet]
    J = np.vstack([pin.getFrameJacobian(model, data, i, rf)[:3] for i in ids])
    rhs = np.concatenate([pin.getFrameClassicalAcceleration(model, data, i, rf).linear
                          + KD * pin.getFrameVelocity(model, data, i, rf).linear for i in ids])
    K = np.block([[M, J.T], [J, np.zeros((len(J), len(J)))]])
    sol = np.linalg.solve(K, np.concatenate([np.r_[np.zeros(6), u] - b, -rhs]))
    return {f: -sol[model.nv + 3 * k: model.nv + 3 * k + 3] for k, f in enumerate(feet)}


def expected_color(f):
    """Green on the cone's axis, yellow half-way, red on or outside the cone."""
    r = np.hypot(f[0], f[1]) / (MU * f[2]) if f[2] > 0 else 1.0
    r = min(max(r, 0.0), 1.0)
    return [min(2 * r, 1.0), min(2 * (1 - r), 1.0), 0.0]


def newtons_per_step(page):
    """The N per 0.1 m of arrow the legend states."""
    return float(re.search(r'data-newtons-per-decimetre="([\d.e+-]+)"', page.read_text(encoding="utf-8")).group(1))


# ----------------------------------------------------------------------------- the scene


def test_base_moves_with_the_free_flyer(trot, commands):
    """The base's geometry follows the root joint's placement q[:7] knot by knot, and walks forward."""
    task, result = trot
    model, cm = task.robot.model, task.robot.collision_model
    clips = clips_of(commands)
    geoms = [g for g in cm.geometryObjects if g.parentJoint == 1]
    assert geoms
    xs = np.asarray(result.xs)
    for g in geoms:
        track = clips[f"/pinddp/robot/{g.name}"]
        for k in (0, len(xs) // 2, len(xs) - 1):
            q = xs[k, :model.nq]
            root = pin.SE3(pin.Quaternion(q[3:7]).normalized().toRotationMatrix(), q[:3])
            M = root * g.placement
            assert np.allclose(track[".position"][k], M.translation, atol=1e-9)
            R = pin.Quaternion(np.array(track[".quaternion"][k])).toRotationMatrix()
            assert np.allclose(R, M.rotation, atol=1e-9)
    base = np.array(clips[f"/pinddp/robot/{geoms[0].name}"][".position"])
    assert base[-1, 0] - base[0, 0] > 0.05  # the trot's 0.15 m steps carry the base forward


def test_floor_and_foot_paths(trot, page, commands):
    task, result = trot
    model = task.robot.model
    grid = page_config(page)["ground"]
    assert grid["z"] == 0.0  # flat ground
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    floor = next(c for c in commands if c["path"] == "/pinddp/floor" and c["type"] == "set_transform")
    top = np.reshape(floor["matrix"], (4, 4), order="F")[2, 3] + objects["/pinddp/floor"]["geometries"][0]["depth"] / 2
    assert -5e-3 < top < 0.0  # the plate's top just under z = 0
    data = model.createData()
    xs = np.asarray(result.xs)
    for foot in ANYMAL_FEET:
        packed = objects[f"/pinddp/feet/{foot}"]["geometries"][0]["data"]["attributes"]["position"]["array"]
        points = np.frombuffer(packed.data, np.float32).reshape(-1, 3)
        assert len(points) == len(xs)
        for k in (0, len(xs) // 3, len(xs) - 1):
            pin.framesForwardKinematics(model, data, xs[k, :model.nq])
            assert np.allclose(points[k], data.oMf[model.getFrameId(foot)].translation, atol=1e-6)
    x = [grid["x"][0], grid["x"][1]]
    assert x[0] < xs[:, 0].min() - 0.3 and xs[:, 0].max() + 0.3 < x[1]  # the floor spans the walk


def test_force_arrows_match_the_contact_dynamics(trot, page, commands):
    """At every knot one arrow per foot in contact, none at touch-downs and at the last
    configuration; tail at the foot, the force derived by hand scaled as the legend says,
    green -> yellow -> red by ||f_t|| / (mu f_n)."""
    task, result = trot
    model = task.robot.model
    xs, us = np.asarray(result.xs), np.asarray(result.us)
    plan = schedule()
    assert len(plan) == len(us)
    clips, scale = clips_of(commands), 0.1 / newtons_per_step(page)
    head = next(c for c in commands if c["path"] == f"/pinddp/forces/{LF}/head")["object"]["geometries"][0]["height"]
    data, colors = model.createData(), set()
    for k, (feet, _) in enumerate(plan + [(set(), set())]):
        q, v = xs[k, :model.nq], xs[k, model.nq:]
        forces = kkt_forces(model, q, v, us[k], sorted(feet)) if feet else {}
        pin.framesForwardKinematics(model, data, q)
        for foot in ANYMAL_FEET:
            group = clips[f"/pinddp/forces/{foot}"]
            assert group[".visible"][k] == (foot in feet), (k, foot)
            if foot not in feet:
                continue
            f = forces[foot]
            assert np.allclose(group[".position"][k], data.oMf[model.getFrameId(foot)].translation, atol=1e-9)
            direction = pin.Quaternion(np.array(group[".quaternion"][k])).toRotationMatrix()[:, 1]  # the arrow's +y
            stem = clips[f"/pinddp/forces/{foot}/shaft"][".scale"][k][1]
            k_head = clips[f"/pinddp/forces/{foot}/head"][".scale"][k][0]
            length = stem + k_head * head if k_head == 1.0 else k_head * head
            np.testing.assert_allclose(length * direction, f * scale, rtol=1e-6, atol=1e-6 * np.linalg.norm(f) * scale)
            for part in ("shaft", "head"):
                color = clips[f"/pinddp/forces/{foot}/{part}/<object>"][".material.color"][k]
                np.testing.assert_allclose(color, expected_color(f), atol=1e-6)
            colors.add(tuple(np.round(expected_color(f), 1)))
    assert len(colors) > 3  # the rule is exercised: the forces span several colours


def test_report_plots_the_contact_forces(trot, page):
    """One plot per foot (f_n, ||f_t||, mu f_n), its touch-down marked at its impulse knot."""
    task, _ = trot
    panel = re.search(r'<aside id="pinddp-report">(.*?)</aside>', page.read_text(encoding="utf-8"), re.S).group(1)
    plots = re.findall(r'<svg class="pinddp-plot pinddp-contact".*?</svg>', panel, re.S)
    assert len(plots) == 4
    impacts = {f: [k for k, (_, imp) in enumerate(schedule()) if f in imp] for f in ANYMAL_FEET}
    for svg in plots:
        (foot,) = [f for f in ANYMAL_FEET if f">{f}</text>" in svg]
        assert svg.count("<polyline") >= 3 and ">mu f_n</text>" in svg and ">f_n</text>" in svg
        assert svg.count('class="pinddp-al-round"') == len(impacts[foot]) == 1
        assert "touchdown" in svg and "not shown" not in svg
    assert "Contact forces [N] and friction cones" in panel and "&mu; = 0.7" in panel
    assert panel.index("Contact forces") < panel.index("Joint positions")


def test_fixed_base_page_has_no_legged_parts(tmp_path, trot):
    """The same robot through export_html without contacts: no floor plate, feet, arrows, legend."""
    task, result = trot
    page = export_html(tmp_path / "plain.html", task.robot.model, task.robot.collision_model, result.xs, DT)
    paths = {c.get("path", "") for c in scene_commands(page)}
    assert not any(p.startswith(("/pinddp/floor", "/pinddp/feet", "/pinddp/forces")) for p in paths)
    assert 'id="pinddp-legend"' not in page.read_text(encoding="utf-8")


@pytest.mark.parametrize("change, error, match", [
    ({"frames": ["LF_FOT"]}, FrameNotFound, r"contacts: LF_FOT are not frames of model 'anymal'"),
    ({"force": {LF: np.zeros((3, 3))}}, InputError, r"forces of LF_FOOT must have N - 1 = 14 rows \(one per knot\), got 3"),
    ({"mu": None, "force": None}, InputError, "contacts must be a dict with keys frames, force, mu"),
])
def test_bad_contacts(tmp_path, trot, change, error, match):
    task, result = trot
    contacts = {"frames": [LF], "force": {LF: np.zeros((len(result.us), 3))}, "mu": {LF: np.full(len(result.us), MU)}}
    contacts.update(change)
    contacts = {k: v for k, v in contacts.items() if v is not None}
    with pytest.raises(error, match=match):
        export_html(tmp_path / "x.html", task.robot.model, task.robot.collision_model, result.xs, DT, contacts=contacts)


# ----------------------------------------------------------------------------- in Chromium

# Appended to a copy of the page: seeks the animation and records what the viewer holds.
PROBE = r"""<pre id="pinddp-probe"></pre>
<script>
(function () {
  var out = {records: []}, v = window.viewer;
  try {
    function node(path) {
      var n = v.scene_tree;
      for (var p of path) { n = n.children[p]; if (!n) return null; }
      return n;
    }
    function world(o) { o.updateMatrixWorld(true); return Array.from(o.matrixWorld.elements); }
    PINDDP_PROBE.times.forEach(function (t) {
      v.animator.pause();
      v.animator.seek(t);
      var rec = {base: world(node(["pinddp", "robot", PINDDP_PROBE.base]).object), arrows: {}};
      var forces = node(["pinddp", "forces"]);
      Object.keys(forces.children).forEach(function (name) {
        var a = forces.children[name], mesh = a.children["shaft"].children["<object>"].object;
        rec.arrows[name] = {visible: a.object.visible, world: world(a.object),
                            color: mesh.material.color.toArray()};
      });
      out.records.push(rec);
    });
    out.feet = Object.keys(node(["pinddp", "feet"]).children);
  } catch (e) { out.error = String(e); }
  document.getElementById("pinddp-probe").textContent = JSON.stringify(out);
})();
</script>
"""


def to_world(m):
    """A three.js matrixWorld (column-major, y up) -> (position, rotation) in world z-up axes."""
    M = np.reshape(m, (4, 4), order="F")
    back = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # three.js (x, y, z) -> world (x, -z, y)
    return back @ M[:3, 3], back @ M[:3, :3]


@pytest.fixture(scope="module")
def browser(trot, page, tmp_path_factory):
    """The Chromium runs, one after the other (as tests/test_visualization.py's): the probe
    page's DOM (and the console) and screenshots at a support time and at the end."""
    if not pathlib.Path(CHROMIUM).exists():
        pytest.skip("no /usr/bin/chromium")
    task, result = trot
    d = tmp_path_factory.mktemp("legged_shots")
    base = next(g.name for g in task.robot.collision_model.geometryObjects if g.parentJoint == 1)
    times = [(k + 1e-5) * DT for k in (0, S + 2, len(result.xs) - 1)]
    probe = d / "probe.html"
    probe.write_text(page.read_text(encoding="utf-8").replace(
        "</body>", f"<script>var PINDDP_PROBE = {json.dumps({'times': times, 'base': base})};</script>"
                   + PROBE + "</body>"), encoding="utf-8")
    end = (len(result.xs) - 1) * DT
    runs = {"probe": (probe, "#t=0"), "support": (page, f"#t={(S + 2) * DT:g}"), "end": (page, f"#t={end:g}")}
    out = {"times": times}
    for name, (html_page, fragment) in runs.items():
        out[name + "_dom"] = run_chromium(html_page.resolve().as_uri() + fragment, d / f"{name}.png", dom=True)
        out[name] = d / f"{name}.png"
    out["probe_state"] = json.loads(re.search(r'<pre id="pinddp-probe">(.*?)</pre>', out["probe_dom"], re.S).group(1))
    return out


@needs_chromium
def test_page_loads_without_errors(browser, commands):
    for name in ("support_dom", "end_dom"):
        status = re.search(r'<div id="pinddp-status"[^>]*>', browser[name]).group(0)
        assert 'data-errors="0"' in status and f'data-loaded="{len(commands)}"' in status, status
    assert "error" not in browser["probe_state"], browser["probe_state"]["error"]


@needs_chromium
def test_viewer_moves_the_base_and_the_arrows(trot, browser):
    """In the viewer: the base's world placement at two times is the root joint's, the arrows
    are shown on the feet in contact with the colours of the scene's rule, the feet's paths exist."""
    task, result = trot
    model, cm = task.robot.model, task.robot.collision_model
    g = next(g for g in cm.geometryObjects if g.parentJoint == 1)
    state, plan = browser["probe_state"], schedule() + [(set(), set())]
    assert sorted(state["feet"]) == sorted(ANYMAL_FEET)
    xs, us = np.asarray(result.xs), np.asarray(result.us)
    positions = []
    data = model.createData()
    for t, rec in zip(browser["times"], state["records"]):
        k = int(round(t / DT))
        q = xs[k, :model.nq]
        p, R = to_world(rec["base"])
        M = pin.SE3(pin.Quaternion(q[3:7]).normalized().toRotationMatrix(), q[:3]) * g.placement
        assert np.allclose(p, M.translation, atol=1e-4) and np.allclose(R, M.rotation, atol=1e-4)
        positions.append(p)
        feet = plan[k][0]
        forces = kkt_forces(model, q, xs[k, model.nq:], us[k], sorted(feet)) if feet else {}
        pin.framesForwardKinematics(model, data, q)
        for foot in ANYMAL_FEET:
            arrow = rec["arrows"][foot]
            assert arrow["visible"] == (foot in feet), (t, foot)
            if foot in feet:
                tail, R = to_world(arrow["world"])
                assert np.allclose(tail, data.oMf[model.getFrameId(foot)].translation, atol=1e-4)
                direction = R[:, 1] / np.linalg.norm(R[:, 1])
                assert np.allclose(direction, forces[foot] / np.linalg.norm(forces[foot]), atol=1e-4)
                assert np.allclose(arrow["color"], expected_color(forces[foot]), atol=1e-3)
    assert positions[-1][0] - positions[0][0] > 0.05  # the base walked forward


def vivid(png):
    """Pixels of the 3D view in the arrows' colours (saturated green / yellow / red), not the
    robot's grey, the blue background and floor, nor the foot paths' magenta / cyan / lavender."""
    rgb = pixels(png)[:, VIEW]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return int(((np.maximum(r, g) > 200) & (b < 80)).sum())


@needs_chromium
def test_arrows_are_drawn(browser):
    """At a support time the arrows add vivid pixels; at the end (no knot, no arrows) only
    MeshCat's red / green world axes have such colours."""
    assert vivid(browser["support"]) > vivid(browser["end"]) + 300, (vivid(browser["support"]), vivid(browser["end"]))
