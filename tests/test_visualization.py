"""pinddp.viz.html: one offline HTML page, checked by decoding it and in real Chromium."""
from __future__ import annotations

import base64
import dataclasses
import html
import json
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
from pinddp.tasks.loader import load_task, solve_task
from pinddp.viz.html import AUTO_MAX_TRIANGLES, auto_geometry, export_html, export_task_html
from pinddp.viz.meshes import cluster_mesh
from pinddp.viz.report import report_html, text_width
from pinddp.viz.scene import GRID_COLOR, grid_corners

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
def light_pages(panda, qs, tmp_path_factory):
    """The full page's scene drawn with the collision geometry and with decimated meshes."""
    d = tmp_path_factory.mktemp("light")
    m = panda.model
    return {g: export_html(d / f"{g}.html", m, panda.visual_model, qs, DT, geometry=g,
                           collision_model=panda.collision_model, target=[0.5, 0.2, 0.5], obstacles=OBSTACLES,
                           path_frame="panda_hand_tcp", report=make_report(m, qs))
            for g in ("collision", "decimated")}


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
    assert objects.pop("/pinddp/ground")["object"]["type"] == "LineSegments"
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
    ({"geometry": "coarse"}, "geometry 'coarse' is not one of auto, visual, collision, decimated"),
    ({"geometry": "collision"}, "geometry 'collision' needs collision_model"),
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


def page_config(page: pathlib.Path) -> dict:
    return json.loads(re.search(r"var PINDDP_CONFIG = (\{.*?\});\n", page.read_text(encoding="utf-8")).group(1))


def camera_position(cam, width, height, fov=75.0):
    """Where the page's loader puts the camera in a (width x height) px view (MeshCat's fov)."""
    vfov = np.radians(fov)
    half = min(vfov, 2 * np.arctan(np.tan(vfov / 2) * width / height)) / 2
    dist = max(cam["radius"] / np.sin(half), cam["min_distance"])
    d = np.asarray(cam["direction"])
    return np.asarray(cam["target"]) + dist * d / np.linalg.norm(d), d / np.linalg.norm(d)


def test_ground_under_the_robot_in_front_of_the_camera(panda, qs, pages, light_pages):
    """The floor grid: at the base's height, under every frame along the motion, around their
    footprint, and wholly in front of the camera (no line passes behind it) for wide, square
    and narrow windows; the same view whatever geometry is drawn."""
    config = page_config(pages["full"])
    grid, cam = config["ground"], config["camera"]
    assert grid["z"] == 0.0  # the panda stands on the floor
    data, lo, hi = panda.model.createData(), np.full(3, np.inf), np.full(3, -np.inf)
    for q in qs:
        pin.framesForwardKinematics(panda.model, data, q)
        p = np.array([M.translation for M in data.oMf])
        lo, hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
    assert lo[2] >= grid["z"] - 1e-9
    assert grid["x"][0] < lo[0] and hi[0] < grid["x"][1] and grid["y"][0] < lo[1] and hi[1] < grid["y"][1]
    for width, height in ((550, 800), (950, 600), (400, 800), (1500, 300)):
        eye, toward = camera_position(cam, width, height)
        assert eye[2] > grid["z"] + 0.1  # looking down at the floor
        depth = (eye - grid_corners(grid)) @ toward  # along the viewing axis
        assert depth.min() > 0.05, (width, height, depth)
    for page in (pages["bare"], light_pages["collision"], light_pages["decimated"]):
        assert page_config(page)["camera"] == cam and page_config(page)["ground"] == grid
    commands = scene_commands(pages["full"])
    assert {"type": "set_property", "path": "/Grid", "property": "visible", "value": False} in commands
    (axes,) = [c for c in commands if c["path"] == "/Axes"]  # MeshCat's 0.5 m world axes, on the grid
    length = 0.5 * np.reshape(axes["matrix"], (4, 4), order="F")[0, 0]
    assert 0 < length <= min(grid["x"][1], grid["y"][1])


def svg_texts(svg: str):
    """(width, height, [(left, top, right, bottom, text)]) of one report plot, text boxes
    estimated at 0.6 em a character (sans-serif digits and lower case are narrower)."""
    w, h = (float(v) for v in re.search(r'<svg[^>]* width="([\d.]+)" height="([\d.]+)"', svg).groups())
    boxes = []
    for attrs, text in re.findall(r"<text([^>]*)>(.*?)</text>", svg):
        a = dict(re.findall(r'([\w-]+)="([^"]*)"', attrs))
        size, x, y = float(a.get("font-size", 10)), float(a["x"]), float(a["y"])
        width = 0.6 * size * len(html.unescape(text))
        left = {"start": x, "middle": x - width / 2, "end": x - width}[a.get("text-anchor", "start")]
        boxes.append((left, y - 0.8 * size, left + width, y + 0.2 * size, text))
    return w, h, boxes


def test_report_text_inside_and_apart(panda, qs):
    """No label of any plot leaves its SVG or overlaps another: AL rounds starting at the last
    iterations (their labels go left of the line, a row lower), skipped-sample notes."""
    report = make_report(panda.model, qs)
    for i, e in enumerate(report["history"]):
        e["al_round"] = 0 if i < 6 else i - 5  # rounds 1, 2, 3 at iterations 6, 7, 8 (the last)
    panel = report_html(report, panda.model, DT, "t")
    svgs = re.findall(r"<svg.*?</svg>", panel, re.S)
    assert sum('class="pinddp-al-round"' in svg for svg in svgs) == 4
    assert sum('class="pinddp-skipped"' in svg for svg in svgs) >= 3  # inf cost, None stop, zero gaps, NaN torque
    for svg in svgs:
        w, h, boxes = svg_texts(svg)
        for left, top, right, bottom, text in boxes:
            assert 0 <= left and right <= w and 0 <= top and bottom <= h, (text, left, right, w)
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                apart = a[2] <= b[0] + 0.5 or b[2] <= a[0] + 0.5 or a[3] <= b[1] + 0.5 or b[3] <= a[1] + 0.5
                assert apart, (a, b)


@pytest.fixture(scope="module")
def panda_solve():
    # the bundled panda without its URDF-limit constraints: FDDP, gap-free at every iteration
    task = dataclasses.replace(load_task("panda"), constraints=[])
    return task, solve_task(task)


def test_feasible_solve_report(panda_solve, panda, tmp_path):
    """A feasible solve (gaps 0 at every iteration): no empty gap chart, a sentence instead;
    the status listed once; result.xs (T+1, nx), read-only, taken as it is."""
    task, result = panda_solve
    assert all(e["max_gap"] == 0 for e in result.history)
    page = export_task_html(tmp_path / "p.html", task, result, geometry="collision")
    panel = re.search(r'<aside id="pinddp-report">(.*?)</aside>', page.read_text(encoding="utf-8"), re.S).group(1)
    assert "max gap (log)" not in panel and "max gap: 0 at every iteration (feasible throughout)" in panel
    assert panel.count("<svg") == 2 + task.robot.model.nq + task.robot.model.nv  # cost, stop; q, tau
    keys = re.findall(r"<th>(.*?)</th>", re.search(r'<table class="pinddp-summary">(.*?)</table>', panel).group(1))
    assert len(keys) == len(set(keys)) and "status" in keys and "converged" not in keys
    assert "<th>status</th><td>converged</td>" in panel
    xs = np.array(result.xs)
    xs.flags.writeable = False
    m, vm = task.robot.model, task.robot.visual_model
    a = export_html(tmp_path / "xs.html", m, vm, xs, task.dt)
    b = export_html(tmp_path / "qs.html", m, vm, xs[:, : m.nq], task.dt)
    tracks = [[c["animations"] for c in scene_commands(p) if c["type"] == "set_animation"] for p in (a, b)]
    assert tracks[0] == tracks[1]


def test_cluster_mesh():
    """Vertex clustering of a 10 x 10 grid of squares (1 m): finer cells keep it; 0.26 m
    cells leave 3 x 3 squares with corners at the cluster means (derived by hand)."""
    n = 11
    g = np.linspace(0.0, 1.0, n)
    V = np.array([[x, y, 0.0] for y in g for x in g])
    F = np.array([f for j in range(n - 1) for i in range(n - 1)
                  for f in ([j * n + i, j * n + i + 1, (j + 1) * n + i + 1],
                            [j * n + i, (j + 1) * n + i + 1, (j + 1) * n + i])])
    v, f = cluster_mesh(V, F, 1e-3)
    assert len(v) == len(V) and len(f) == len(F)
    assert np.allclose(np.sort(v, axis=0), np.sort(V, axis=0))
    v, f = cluster_mesh(V, F, 0.26)
    # cells [0, .26), [.26, .52), [.52, .78), [.78, 1.04) hold x = 0-.2, .3-.5, .6-.7, .8-1:
    # means .1, .4, .65, .9; the 3 x 3 squares between them, two triangles each
    assert np.allclose(np.unique(v[:, 0].round(12)), [0.1, 0.4, 0.65, 0.9])
    assert np.allclose(np.unique(v[:, 1].round(12)), [0.1, 0.4, 0.65, 0.9])
    assert len(v) == 4 * 4 and len(f) == 2 * 3 * 3 and f.max() == len(v) - 1
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(normals[:, 2] > 0)  # orientation kept (the input's faces point +z)
    assert 0.5 * np.linalg.norm(normals, axis=1).sum() == pytest.approx(0.8**2, rel=1e-12)


def test_lighter_geometry_pages(pages, light_pages, panda):
    """Collision geometry and decimated meshes: pages far smaller than the visual meshes'
    (panda: about 15 MB -> 1.3 MB and 1.7 MB), the same geometries on the same joints."""
    visual = pages["full"].stat().st_size
    for name, page in light_pages.items():
        assert page.stat().st_size < visual / 5, (name, page.stat().st_size, visual)
    objects = {c["path"]: c["object"] for c in scene_commands(light_pages["decimated"]) if c["type"] == "set_object"}
    kept = total = 0
    for geom in panda.visual_model.geometryObjects:
        obj = objects[f"/pinddp/robot/{geom.name}"]
        assert obj["geometries"][0]["type"] == "BufferGeometry" and obj["materials"][0]["flatShading"]
        triangles = len(obj["geometries"][0]["data"]["index"]["array"].data) // 12  # uint32 triples
        assert 0 < triangles <= geom.geometry.num_tris
        kept, total = kept + triangles, total + geom.geometry.num_tris
    assert kept < total / 3, (kept, total)
    collision = {c["path"] for c in scene_commands(light_pages["collision"]) if c["type"] == "set_object"}
    assert {f"/pinddp/robot/{g.name}" for g in panda.collision_model.geometryObjects} <= collision


# ----------------------------------------------------------------------------- in Chromium

needs_chromium = pytest.mark.skipif(not pathlib.Path(CHROMIUM).exists(), reason="no /usr/bin/chromium")


def chromium(url: str, png: pathlib.Path, profile: str, dom: bool = False) -> subprocess.Popen:
    """Start headless Chromium on `url`: a screenshot to `png` (and the DOM on stdout)."""
    args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
            "--no-first-run", f"--user-data-dir={profile}", "--window-size=1000,800",
            "--virtual-time-budget=8000", f"--screenshot={png}"] + (["--dump-dom"] if dom else [])
    return subprocess.Popen(args + [url], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def run_chromium(url: str, png: pathlib.Path, dom: bool = False) -> str:
    """One Chromium run in a fresh profile (`chromium`): its DOM (with dom) and the screenshot."""
    profile = tempfile.mkdtemp(prefix="pinddp-chromium-")
    proc = chromium(url, png, profile, dom=dom)
    try:  # a hang guard, not a speed check: a loaded 2-core machine needs minutes
        out, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)
    assert png.exists(), f"chromium wrote no screenshot of {url}"
    return out


VIEW, PANEL = slice(0, 540), slice(570, 980)  # 3D view | report panel (450 px) of a 1000 px window


def pixels(png: pathlib.Path) -> np.ndarray:
    """RGB (rows, cols, 3) without MeshCat's controls bar (top) and pinddp's hint line (bottom)."""
    return np.asarray(Image.open(png).convert("RGB"), dtype=int)[24:-22]


def drawn(png: pathlib.Path) -> int:
    """Pixels of the 3D view differing from their row's median colour (MeshCat's
    background is a vertical gradient)."""
    rgb = pixels(png)[:, VIEW]
    return int((np.abs(rgb - np.median(rgb, axis=1, keepdims=True)).max(axis=2) > 40).sum())


def grey_mask(rgb: np.ndarray) -> np.ndarray:
    """Bright neutral pixels: the panda is white/grey, the background and the floor grid
    blue, the obstacles red, the target green."""
    return (rgb.min(axis=2) > 140) & (rgb.max(axis=2) - rgb.min(axis=2) < 30)


def grey(png: pathlib.Path) -> int:
    return int(grey_mask(pixels(png)[:, VIEW]).sum())


@pytest.fixture(scope="module")
def shots(pages, light_pages, tmp_path_factory):
    """The browser runs, one after the other (software WebGL is CPU-bound: concurrent runs
    only slow each other down on a loaded machine)."""
    if not pathlib.Path(CHROMIUM).exists():
        pytest.skip("no /usr/bin/chromium")
    d = tmp_path_factory.mktemp("shots")
    end = (N - 1) * DT
    runs = {"t0": (pages["full"], "#t=0"), "end": (pages["full"], f"#t={end:g}"), "bare": (pages["bare"], "#t=0"),
            "decimated": (light_pages["decimated"], "#t=0"), "collision": (light_pages["collision"], "#t=0")}
    results = {}
    for name, (page, fragment) in runs.items():
        results[name + "_dom"] = run_chromium(page.resolve().as_uri() + fragment, d / f"{name}.png", dom=name == "t0")
        results[name] = d / f"{name}.png"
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


@needs_chromium
def test_ground_drawn_below_the_robot(shots):
    """The floor grid's pixels (its colour, on the page without the robot: same camera) lie
    lower in the image than the robot's (grey pixels only the robot adds): MeshCat's own
    grid, whose near lines the software renderer dropped, drew a band above the robot."""
    bare, full = pixels(shots["bare"])[:, VIEW], pixels(shots["t0"])[:, VIEW]
    near_grid = np.abs(bare - [(GRID_COLOR >> s) & 0xFF for s in (16, 8, 0)]).max(axis=2) < 40
    drawn_mask = np.abs(bare - np.median(bare, axis=1, keepdims=True)).max(axis=2) > 40
    grid_rows = np.nonzero(near_grid & drawn_mask)[0]
    robot_rows = np.nonzero(grey_mask(full) & ~grey_mask(bare))[0]
    assert len(grid_rows) > 1000 and len(robot_rows) > 3000, (len(grid_rows), len(robot_rows))
    assert np.median(grid_rows) > np.median(robot_rows) + 40, (np.median(grid_rows), np.median(robot_rows))
    assert np.percentile(grid_rows, 5) > np.percentile(robot_rows, 5), (np.percentile(grid_rows, 5),
                                                                      np.percentile(robot_rows, 5))


@needs_chromium
def test_lighter_geometry_draws_the_robot(shots):
    """Collision geometry and decimated meshes: every command ran (checked in the DOM of the
    full page only) and the robot is drawn about where its visual meshes are."""
    robot = grey_mask(pixels(shots["t0"])[:, VIEW])
    for name in ("decimated", "collision"):
        light = grey_mask(pixels(shots[name])[:, VIEW])
        assert light.sum() > 0.4 * robot.sum(), (name, light.sum(), robot.sum())
        assert (light & robot).sum() > 0.5 * light.sum(), (name, (light & robot).sum(), light.sum())


def test_auto_geometry_decimates_only_heavy_meshes(panda):
    """The default geometry: panda's visual meshes as they are, anymal's decimated (its
    triangles counted here from the coal meshes Pinocchio loaded)."""
    anymal = example_robot_data.load("anymal")
    for robot, expected in ((panda, "visual"), (anymal, "decimated")):
        n = sum(g.geometry.num_tris for g in robot.visual_model.geometryObjects if hasattr(g.geometry, "num_tris"))
        assert (n > AUTO_MAX_TRIANGLES) == (expected == "decimated")
        assert auto_geometry(robot.visual_model) == expected
