"""pinddp.viz.html: one offline HTML page, checked by decoding it and in real Chromium."""
from __future__ import annotations

import base64
import pathlib
import re
import shutil
import subprocess
import tempfile

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from PIL import Image  # test dependency (Pillow, also a meshcat dependency)

from pinddp.errors import FrameNotFound, InputError
from pinddp.viz.html import export_html

CHROMIUM = "/usr/bin/chromium"
N, DT = 50, 0.04
URL_RE = re.compile(r"(?i)\b(https?|wss?|ftp)://")


@pytest.fixture(scope="module")
def panda():
    return example_robot_data.load("panda")


@pytest.fixture(scope="module")
def qs(panda):
    """A smooth joint motion: shoulder, elbow and fingers move, rest at q0."""
    s = 0.5 - 0.5 * np.cos(np.pi * np.arange(N) / (N - 1))
    qs = np.tile(panda.q0, (N, 1))
    qs[:, 0] += 1.3 * s
    qs[:, 1] += 0.7 * s
    qs[:, 3] += 0.9 * s
    qs[:, 7:9] = 0.04 * s[:, None]
    return qs


def make_report(model, qs):
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv)) for q in qs[:-1]])
    tau[3, 0] = np.nan  # non-finite samples are skipped, not fatal
    history = [{"cost": 10.0 * 0.5**i, "stop": 10.0 * 0.1**i, "max_gap": 0.0 if i else 0.3,
                "max_violation": 0.1 / (i + 1), "al_round": i // 3} for i in range(9)]
    history[2]["cost"] = float("inf")
    history[4]["stop"] = None
    return {"history": history, "q": qs, "q_lower": model.lowerPositionLimit,
            "q_upper": model.upperPositionLimit, "tau": tau, "tau_limit": model.effortLimit,
            "summary": {"cost": 1.25, "iterations": 9, "converged": True, "solver": "fddp"}}


OBSTACLES = [
    {"shape": "sphere", "center": [0.45, -0.35, 0.45], "radius": 0.1},
    {"shape": "box", "center": [0.55, 0.35, 0.15], "size": [0.1, 0.2, 0.3]},
    {"shape": "capsule", "center": [0.0, 0.55, 0.5], "radius": 0.05, "length": 0.3,
     "rotation": pin.utils.rotate("x", 0.3)},
]


@pytest.fixture(scope="module")
def pages(panda, qs, tmp_path_factory):
    """full: robot, target, obstacles, tcp path and report; bare: the same without the robot."""
    d = tmp_path_factory.mktemp("pages")
    m, vm = panda.model, panda.visual_model
    extras = dict(target=pin.SE3(np.eye(3), np.array([0.5, 0.2, 0.5])), obstacles=OBSTACLES,
                  path_frame="panda_hand_tcp", report=make_report(m, qs), title="panda test")
    return {"full": export_html(d / "full.html", m, vm, qs, DT, **extras),
            "bare": export_html(d / "bare.html", m, pin.GeometryModel(), qs, DT, **extras),
            "plain": export_html(d / "plain.html", m, pin.GeometryModel(), qs, DT)}


@pytest.fixture(scope="module")
def full_commands(pages):
    return scene_commands(pages["full"])


def scene_commands(page: pathlib.Path):
    """Decode the page's embedded base64-msgpack MeshCat commands, as the viewer does."""
    text = page.read_text(encoding="utf-8")
    block = re.search(r"var PINDDP_SCENE = \[(.*?)\];", text, re.S).group(1)
    return [umsgpack.unpackb(base64.b64decode(b64)) for b64 in re.findall(r'"([A-Za-z0-9+/=]+)"', block)]


# ----------------------------------------------------------------------------- the file


def test_page_is_self_contained_and_small(pages):
    text = pages["full"].read_text(encoding="utf-8")
    assert pages["full"].stat().st_size < 20e6
    assert not URL_RE.search(text), URL_RE.search(text)
    # nothing loaded from elsewhere: no external scripts, styles, frames, imports
    assert not re.search(r"<(script|link|iframe|img)[^>]*\s(src|href)=", text, re.I)
    styles = "".join(re.findall(r"<style>(.*?)</style>", text, re.S))
    assert "@import" not in styles and "url(" not in styles
    assert text.count("<script") == 3  # viewer, scene data, loader: all inline


def test_meshes_embedded_and_animation_matches_kinematics(panda, qs, full_commands):
    m, vm = panda.model, panda.visual_model
    commands = full_commands
    objects = {c["path"]: c["object"]["object"] for c in commands if c["type"] == "set_object"}
    for geom in vm.geometryObjects:
        obj = objects[f"/pinddp/robot/{geom.name}"]
        assert obj["type"] == "_meshfile_object" and obj["format"] == "dae"  # DAE keeps its materials
        assert obj["data"] == pathlib.Path(geom.meshPath).read_text(encoding="utf-8")
        assert np.allclose(np.reshape(obj["matrix"], (4, 4), order="F"), np.diag([*geom.meshScale, 1.0]))

    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert len(clips) == len(vm.geometryObjects)
    data, gdata = m.createData(), pin.GeometryData(vm)
    for k in (0, N // 2, N - 1):
        pin.forwardKinematics(m, data, qs[k])
        pin.updateGeometryPlacements(m, data, vm, gdata)
        for i, geom in enumerate(vm.geometryObjects):
            clip = clips[f"/pinddp/robot/{geom.name}"]
            tracks = {t["name"]: t["keys"] for t in clip["tracks"]}
            # three.js plays key `time` / `fps` seconds: knot k at k * dt
            assert tracks[".position"][k]["time"] / clip["fps"] == pytest.approx(k * DT)
            assert np.allclose(tracks[".position"][k]["value"], gdata.oMg[i].translation)
            R = pin.Quaternion(np.array(tracks[".quaternion"][k]["value"])).toRotationMatrix()
            assert np.allclose(R, gdata.oMg[i].rotation, atol=1e-9)


def test_primitives_obstacles_target_and_path(panda, qs, full_commands):
    commands = full_commands
    paths = {c["path"] for c in commands if c["type"] == "set_object"}
    assert {"/pinddp/obstacles/0_sphere", "/pinddp/obstacles/1_box", "/pinddp/obstacles/2_capsule/cylinder",
            "/pinddp/obstacles/2_capsule/cap_top", "/pinddp/target/sphere", "/pinddp/target/triad",
            "/pinddp/path"} <= paths
    box = next(c for c in commands if c["path"] == "/pinddp/obstacles/1_box" and c["type"] == "set_object")
    g, mat = box["object"]["geometries"][0], box["object"]["materials"][0]
    assert (g["width"], g["height"], g["depth"]) == (0.1, 0.2, 0.3)
    assert mat["transparent"] and mat["opacity"] < 1 and mat["color"] >> 16 > 0xC0  # see-through red
    capsule = next(c for c in commands if c["path"] == "/pinddp/obstacles/2_capsule" and c["type"] == "set_transform")
    assert np.allclose(np.reshape(capsule["matrix"], (4, 4), order="F")[:3, :3], OBSTACLES[2]["rotation"])
    line = next(c for c in commands if c["path"] == "/pinddp/path")["object"]["geometries"][0]
    packed = line["data"]["attributes"]["position"]["array"]
    points = np.frombuffer(packed.data, np.float32).reshape(-1, 3)
    data, fid = panda.model.createData(), panda.model.getFrameId("panda_hand_tcp")
    pin.forwardKinematics(panda.model, data, qs[-1])
    assert np.allclose(points[-1], pin.updateFramePlacement(panda.model, data, fid).translation, atol=1e-6)


def test_primitive_visual_geometries(tmp_path):
    """coal Box / Sphere / Cylinder / Capsule in a GeometryModel become meshcat primitives."""
    import coal

    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "rz")
    gm = pin.GeometryModel()
    shapes = {"box": coal.Box(0.1, 0.2, 0.3), "ball": coal.Sphere(0.05),
              "rod": coal.Cylinder(0.02, 0.4), "pill": coal.Capsule(0.03, 0.2)}
    for name, shape in shapes.items():
        geom = pin.GeometryObject(name, j, pin.SE3(np.eye(3), np.array([0.1, 0, 0])), shape)
        geom.meshColor = np.array([0.2, 0.4, 0.6, 1.0])
        gm.addGeometryObject(geom)
    # a binary STL (one triangle), drawn twice its size in the URDF colour
    stl = tmp_path / "tri.stl"
    tri = np.array([[0, 0, 1], [0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    stl.write_bytes(b"\0" * 80 + np.uint32(1).tobytes() + tri.tobytes() + b"\0\0")
    mesh = pin.GeometryObject("tri", j, pin.SE3.Identity(), coal.BVHModelOBBRSS(), str(stl), np.array([2.0, 2, 2]))
    mesh.meshColor = np.array([1.0, 0.0, 0.0, 0.5])
    gm.addGeometryObject(mesh)
    page = export_html(tmp_path / "prims.html", model, gm, np.linspace([0.0], [1.0], 5), 0.1)
    objects = {c["path"]: c["object"] for c in scene_commands(page) if c["type"] == "set_object"}
    tri_obj = objects.pop("/pinddp/robot/tri")
    g = tri_obj["geometries"][0]
    assert g["type"] == "_meshfile_geometry" and g["format"] == "stl" and bytes(g["data"].data) == stl.read_bytes()
    assert np.allclose(np.reshape(tri_obj["object"]["matrix"], (4, 4), order="F"), np.diag([2.0, 2, 2, 1]))
    assert tri_obj["materials"][0]["color"] == 0xFF0000 and tri_obj["materials"][0]["opacity"] == 0.5
    kinds = {p: o["geometries"][0]["type"] for p, o in objects.items()}
    assert kinds == {"/pinddp/robot/box": "BoxGeometry", "/pinddp/robot/ball": "SphereGeometry",
                     "/pinddp/robot/rod": "CylinderGeometry", "/pinddp/robot/pill/cylinder": "CylinderGeometry",
                     "/pinddp/robot/pill/cap_top": "SphereGeometry", "/pinddp/robot/pill/cap_bottom": "SphereGeometry"}
    assert objects["/pinddp/robot/box"]["materials"][0]["color"] == 0x336699
    rod = np.reshape(objects["/pinddp/robot/rod"]["object"]["matrix"], (4, 4), order="F")
    assert np.allclose(rod[:3, :3] @ [0, 1, 0], [0, 0, 1])  # three.js y-axis cylinder turned to z


def test_report_panel(pages, panda):
    text = pages["full"].read_text(encoding="utf-8")
    panel = re.search(r'<aside id="pinddp-report">(.*?)</aside>', text, re.S).group(1)
    nq, nv = panda.model.nq, panda.model.nv
    assert panel.count("<svg") == 4 + nq + nv  # cost, stop, gap, violation; one per joint and torque
    assert panel.count("<polyline") >= 4 + nq + nv
    assert panel.count('class="pinddp-al-round"') == 4 * 3  # rounds 0, 1, 2 marked on every history plot
    assert panel.count('class="pinddp-limit"') == 2 * (nq + nv)
    assert "not shown" in panel  # the inf cost, None stop, zero gaps and NaN torque were skipped
    assert "panda_joint4" in panel and "<th>converged</th><td>True</td>" in panel
    assert "pinddp-report" not in pages["plain"].read_text(encoding="utf-8").split("</style>")[1]


def test_partial_report_and_single_state(tmp_path, panda):
    m, vm = panda.model, panda.visual_model
    page = export_html(tmp_path / "p.html", m, vm, panda.q0, 0.01,
                       report={"history": [{"cost": float("nan")}], "summary": {"note": "<b>x</b>"}})
    text = page.read_text(encoding="utf-8")
    assert "no finite values" in text and "&lt;b&gt;x&lt;/b&gt;" in text
    assert not any(c["type"] == "set_animation" for c in scene_commands(page))  # one pose: no clip


@pytest.mark.parametrize("kwargs, match", [
    ({"qs": np.zeros((3, 4))}, r"qs must have shape \(N, nq=9\)"),
    ({"qs": np.full((3, 9), np.nan)}, "non-finite"),
    ({"dt": 0.0}, r"dt \(the time step \[s\]\) must be a number \(finite, > 0\), got 0.0"),
    ({"target": [1.0, 2.0]}, r"target \(a 3-vector or a pinocchio.SE3\) must have 3 entries, got 2"),
    ({"obstacles": [{"shape": "cone", "center": [0, 0, 0]}]}, r"obstacles\[0\].shape: unknown shape 'cone'.*valid: sphere, box, capsule"),
    ({"obstacles": [{"shape": "sphere", "center": [0, 0, 0]}]}, r"obstacles\[0\]: a sphere obstacle needs key 'radius'"),
    ({"obstacles": [{"shape": "box", "center": [0, 0, 0], "size": [1, -1, 1]}]}, r"obstacles\[0\].size must have entries > 0"),
    ({"report": {"q": np.zeros((5, 9)), "q_lower": np.zeros(3)}}, r"report\['q_lower'\] must have shape"),
    ({"report": [1, 2]}, "report must be a dict"),
    ({"report": {"history": [{"cost": 1.0}, 3]}}, "list of dicts"),
])
def test_bad_input(tmp_path, panda, kwargs, match):
    args = {"qs": np.tile(panda.q0, (3, 1)), "dt": 0.1, **kwargs}
    qs, dt = args.pop("qs"), args.pop("dt")
    with pytest.raises(InputError, match=match):
        export_html(tmp_path / "x.html", panda.model, panda.visual_model, qs, dt, **args)


def test_visual_model_of_another_robot(tmp_path, panda):
    model = pin.Model()
    model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "rz")
    with pytest.raises(InputError, match="does not belong to model"):
        export_html(tmp_path / "x.html", model, panda.visual_model, np.zeros((2, 1)), 0.1)


def test_bad_path_frame_lists_frames(tmp_path, panda):
    with pytest.raises(FrameNotFound, match=r"panda_hand_tcpp.*did you mean 'panda_hand_tcp'.*valid frames: "):
        export_html(tmp_path / "x.html", panda.model, panda.visual_model, panda.q0, 0.1,
                    path_frame="panda_hand_tcpp")


# ----------------------------------------------------------------------------- in Chromium

needs_chromium = pytest.mark.skipif(not pathlib.Path(CHROMIUM).exists(), reason="no /usr/bin/chromium")


def chromium(url: str, png: pathlib.Path, profile: str, dom: bool = False) -> subprocess.Popen:
    """Start headless Chromium on `url`: a screenshot to `png` (and the DOM on stdout)."""
    args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
            "--no-first-run", f"--user-data-dir={profile}", "--window-size=1000,800",
            "--virtual-time-budget=8000", f"--screenshot={png}"] + (["--dump-dom"] if dom else [])
    return subprocess.Popen(args + [url], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


VIEW, PANEL = slice(0, 540), slice(570, 980)  # 3D view | report panel (450 px) of a 1000 px window


def pixels(png: pathlib.Path) -> np.ndarray:
    """RGB (rows, cols, 3) without MeshCat's controls bar (top) and pinddp's hint line (bottom)."""
    return np.asarray(Image.open(png).convert("RGB"), dtype=int)[24:-22]


def drawn(png: pathlib.Path) -> int:
    """Pixels of the 3D view differing from their row's median colour (MeshCat's
    background is a vertical gradient)."""
    rgb = pixels(png)[:, VIEW]
    return int((np.abs(rgb - np.median(rgb, axis=1, keepdims=True)).max(axis=2) > 40).sum())


def grey(png: pathlib.Path) -> int:
    """Bright neutral pixels of the 3D view: the panda is white/grey, the background blue,
    the obstacles red, the target green."""
    rgb = pixels(png)[:, VIEW]
    return int(((rgb.min(axis=2) > 140) & (rgb.max(axis=2) - rgb.min(axis=2) < 30)).sum())


@pytest.fixture(scope="module")
def shots(pages, tmp_path_factory):
    """The browser runs, all at once (they are independent)."""
    if not pathlib.Path(CHROMIUM).exists():
        pytest.skip("no /usr/bin/chromium")
    d = tmp_path_factory.mktemp("shots")
    end = (N - 1) * DT
    runs = {"t0": (pages["full"], "#t=0"), "end": (pages["full"], f"#t={end:g}"), "bare": (pages["bare"], "#t=0")}
    procs, profiles = {}, []
    for name, (page, fragment) in runs.items():
        profiles.append(tempfile.mkdtemp(prefix="pinddp-chromium-"))
        procs[name] = chromium(page.resolve().as_uri() + fragment, d / f"{name}.png", profiles[-1], dom=name == "t0")
    results = {}
    try:
        for name, proc in procs.items():
            # a hang guard, not a speed check: three software-rendered browsers at once need
            # well over 50 s on a loaded 2-core machine
            results[name + "_dom"], _ = proc.communicate(timeout=600)
            results[name] = d / f"{name}.png"
            assert results[name].exists(), f"chromium wrote no screenshot for {name}"
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
        for p in profiles:
            shutil.rmtree(p, ignore_errors=True)
    return results


@needs_chromium
def test_every_scene_command_runs_in_the_viewer(shots, full_commands):
    status = re.search(r'<div id="pinddp-status"[^>]*>', shots["t0_dom"]).group(0)
    assert 'data-errors="0"' in status, status
    assert f'data-loaded="{len(full_commands)}"' in status, status


@needs_chromium
def test_robot_is_drawn(shots):
    assert drawn(shots["t0"]) > 15000, drawn(shots["t0"])
    # "bare" is the same scene without the robot (background, grid, obstacles, markers):
    # the white/grey pixels are the robot's
    assert grey(shots["t0"]) > 6000 and grey(shots["bare"]) < 500, (grey(shots["t0"]), grey(shots["bare"]))


@needs_chromium
def test_animation_time_from_url_fragment(shots):
    a, b = pixels(shots["t0"]), pixels(shots["end"])
    moved = int((np.abs(a - b).max(axis=2) > 40)[:, VIEW].sum())
    assert moved > 3000, moved
    assert np.abs(a - b)[:, PANEL].max() == 0  # only the robot moved, the report did not change
    assert (a[:, PANEL].min(axis=2) < 128).sum() > 2000  # the report's plots and text are drawn
