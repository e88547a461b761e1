"""Export a trajectory as one self-contained, offline HTML page: the MeshCat scene (the
SVG report panel beside it comes from pinddp.viz.report).

The page holds MeshCat's viewer JavaScript, the robot's visual meshes and the whole scene
as base64 msgpack MeshCat commands (the way ``meshcat-server``'s static scene does), so it
needs neither a server nor the network. Open ``page.html#t=1.5`` to show (paused) the
robot at t = 1.5 s; without a fragment the animation plays once from t = 0. MeshCat's
"Open Controls" -> Animations gives play / pause / reset and a time scrubber.
"""
from __future__ import annotations

import base64
import html
import json
import logging
import mimetypes
import pathlib
import re

import meshcat
import meshcat.animation as mca
import meshcat.commands as mcc
import meshcat.geometry as mcg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.path import Path as ScenePath

from ..errors import FrameNotFound, InputError, closest, names_list
from .report import _num, report_html

try:  # coal ships with the pin wheels; without it only mesh files are drawn
    import coal
except ImportError:  # pragma: no cover
    coal = None

__all__ = ["export_html"]

log = logging.getLogger(__name__)

ROOT = ScenePath(("pinddp",))
# three.js cylinders are along y; robotics cylinders along z: rotate +90 deg about x.
_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
_URL_RE = re.compile(r"\b(https?|wss?)://")
_OBSTACLE_COLOR, _OBSTACLE_OPACITY = 0xE0241B, 0.35


# ----------------------------------------------------------------------------- scene


class _Mesh(mcg.Mesh):
    """A MeshCat Mesh whose intrinsic 4x4 `matrix` (scale, axis fix) is lowered
    column-major, as three.js reads it (meshcat's own Object lowers it row-major)."""

    def __init__(self, geometry, material, matrix=None):
        super().__init__(geometry, material)
        self.matrix = np.eye(4) if matrix is None else np.asarray(matrix, float)

    def lower(self):
        data = super().lower()
        data["object"]["matrix"] = self.matrix.flatten(order="F").tolist()
        return data


class _MeshFile(mcg.MeshGeometry):
    """Mesh-file contents as a geometry only (the material comes from pinddp)."""

    def lower(self, object_data):
        return {"type": "_meshfile_geometry", "uuid": self.uuid,
                "format": self.mesh_format, "data": self.contents}


class _MeshFileObject(mcg.Object):
    """A mesh file drawn with its own materials (DAE), textures inlined as data: URIs."""

    def __init__(self, contents, mesh_format, matrix, resources):
        mcg.SceneElement.__init__(self)
        self.contents, self.mesh_format = contents, mesh_format
        self.matrix, self.resources = np.asarray(matrix, float), resources

    def lower(self):
        return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [],
                "materials": [],
                "object": {"uuid": self.uuid, "type": "_meshfile_object",
                           "format": self.mesh_format, "data": self.contents,
                           "resources": self.resources,
                           "matrix": self.matrix.flatten(order="F").tolist()}}


def _hex(rgb) -> int:
    r, g, b = (int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgb[:3])
    return (r << 16) | (g << 8) | b


def _phong(rgba, geom=None) -> mcg.MeshPhongMaterial:
    material = mcg.MeshPhongMaterial(color=_hex(rgba), opacity=float(rgba[3]))
    mat = getattr(geom, "meshMaterial", None)
    if geom is not None and geom.overrideMaterial and isinstance(mat, pin.GeometryPhongMaterial):
        material.properties.update(emissive=_hex(mat.meshEmissionColor),
                                   specular=_hex(mat.meshSpecularColor),
                                   shininess=float(mat.meshShininess) * 100.0)
    return material


def _translate(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _primitive_parts(shape, material, scale=np.ones(3)):
    """[(sub-path or None, _Mesh)] for a coal primitive; a capsule is a cylinder + 2 spheres."""
    S = np.diag(np.append(scale, 1.0))
    if isinstance(shape, coal.Box):
        return [(None, _Mesh(mcg.Box((2.0 * shape.halfSide).tolist()), material, S))]
    if isinstance(shape, coal.Sphere):
        return [(None, _Mesh(mcg.Sphere(float(shape.radius)), material, S))]
    if isinstance(shape, coal.Ellipsoid):
        return [(None, _Mesh(mcg.Sphere(1.0), material, S @ np.diag(np.append(shape.radii, 1))))]
    if isinstance(shape, coal.Cone):
        cone = mcg.Cylinder(2.0 * shape.halfLength, radiusTop=0.0, radiusBottom=float(shape.radius))
        return [(None, _Mesh(cone, material, S @ _Y_TO_Z))]
    if isinstance(shape, coal.Cylinder):
        cylinder = mcg.Cylinder(2.0 * shape.halfLength, float(shape.radius))
        return [(None, _Mesh(cylinder, material, S @ _Y_TO_Z))]
    if isinstance(shape, coal.Capsule):
        return _capsule_parts(float(shape.radius), 2.0 * float(shape.halfLength), material, S)
    return []


def _capsule_parts(radius, length, material, S=np.eye(4)):
    return [("cylinder", _Mesh(mcg.Cylinder(length, radius), material, S @ _Y_TO_Z)),
            ("cap_top", _Mesh(mcg.Sphere(radius), material, S @ _translate([0, 0, length / 2]))),
            ("cap_bottom", _Mesh(mcg.Sphere(radius), material, S @ _translate([0, 0, -length / 2])))]


def _dae_resources(path: pathlib.Path, text: str) -> dict:
    """Texture images a DAE names, as data: URIs keyed by the name the DAE uses."""
    block = re.search(r"<library_images>(.*?)</library_images>", text, re.S)
    resources = {}
    for name in re.findall(r"<init_from>\s*([^<]+?)\s*</init_from>", block.group(1) if block else ""):
        file = pathlib.Path(re.sub(r"^file://", "", name))
        file = file if file.is_absolute() else path.parent / file
        if file.is_file():
            mime = mimetypes.guess_type(file.name)[0] or "image/png"
            resources[name] = f"data:{mime};base64," + base64.b64encode(file.read_bytes()).decode()
        else:
            log.warning("texture %s named in %s not found; drawn untextured", name, path)
    return resources


def _geometry_parts(geom):
    """[(sub-path or None, meshcat Object)] drawing one pinocchio GeometryObject, or []."""
    scale = np.asarray(geom.meshScale, float)
    shape = geom.geometry
    if coal is not None and isinstance(shape, coal.ShapeBase):
        return _primitive_parts(shape, _phong(geom.meshColor, geom), scale)
    mesh_path = pathlib.Path(geom.meshPath) if geom.meshPath else None
    if mesh_path is None or not mesh_path.is_file():
        log.warning("geometry %r: no primitive and no mesh file (%r); not drawn", geom.name, geom.meshPath)
        return []
    fmt = mesh_path.suffix.lower().lstrip(".")
    S = np.diag(np.append(scale, 1.0))
    if fmt == "stl":
        contents = umsgpack.Ext(0x12, mesh_path.read_bytes())  # 0x12: Uint8Array
    elif fmt in ("dae", "obj"):
        contents = mesh_path.read_text(encoding="utf-8", errors="replace")
    else:
        log.warning("geometry %r: mesh format %r not supported (dae, stl, obj); not drawn", geom.name, fmt)
        return []
    if fmt == "dae" and not geom.overrideMaterial:  # the DAE's own materials
        return [(None, _MeshFileObject(contents, fmt, S, _dae_resources(mesh_path, contents)))]
    return [(None, _Mesh(_MeshFile(contents, fmt), _phong(geom.meshColor, geom), S))]


def _set_objects(path: ScenePath, parts):
    return [mcc.SetObject(obj, path=path if sub is None else path.append(sub)) for sub, obj in parts]


def _se3_matrix(M: pin.SE3) -> np.ndarray:
    return np.asarray(M.homogeneous, float)


def _robot_commands(model, visual_model, qs, fps):
    """SetObject + initial SetTransform per geometry, and one animation clip per geometry."""
    data, gdata = model.createData(), pin.GeometryData(visual_model)
    n = len(visual_model.geometryObjects)
    pos = np.zeros((len(qs), n, 3))
    quat = np.zeros((len(qs), n, 4))
    for k, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, visual_model, gdata)
        for i in range(n):
            M = gdata.oMg[i]
            pos[k, i] = M.translation
            quat[k, i] = pin.Quaternion(M.rotation).coeffs()  # x y z w, as three.js
    commands, clips, names = [], {}, set()
    frames = list(range(len(qs)))
    for i, geom in enumerate(visual_model.geometryObjects):
        parts = _geometry_parts(geom)
        if not parts:
            continue
        name = geom.name.replace("/", "_")
        name = name if name not in names else f"{name}_{i}"
        names.add(name)
        path = ROOT.append("robot").append(name)
        commands += _set_objects(path, parts)
        T0 = np.eye(4)
        T0[:3, :3] = pin.Quaternion(quat[0, i]).toRotationMatrix()
        T0[:3, 3] = pos[0, i]
        commands.append(mcc.SetTransform(T0, path))
        clips[path] = mca.AnimationClip(fps=fps, tracks={
            "position": mca.AnimationTrack("position", "vector3", frames, pos[:, i].tolist()),
            "quaternion": mca.AnimationTrack("quaternion", "quaternion", frames, quat[:, i].tolist()),
        })
    if clips and len(qs) > 1:  # one configuration: the SetTransforms say it all
        commands.append(mcc.SetAnimation(mca.Animation(clips, default_framerate=fps), play=True))
    return commands, pos.reshape(-1, 3)


def _obstacle_commands(obstacles):
    commands = []
    for i, ob in enumerate(obstacles):
        shape, center, rotation = ob["shape"], ob["center"], ob["rotation"]
        material = mcg.MeshPhongMaterial(color=_OBSTACLE_COLOR, opacity=_OBSTACLE_OPACITY)
        if shape == "sphere":
            parts = [(None, _Mesh(mcg.Sphere(ob["radius"]), material))]
        elif shape == "box":
            parts = [(None, _Mesh(mcg.Box(list(ob["size"])), material))]
        else:
            parts = _capsule_parts(ob["radius"], ob["length"], material)
        path = ROOT.append("obstacles").append(f"{i}_{shape}")
        T = _translate(center)
        T[:3, :3] = rotation
        commands += _set_objects(path, parts) + [mcc.SetTransform(T, path)]
    return commands


def _marker_commands(target, path_points, size):
    commands = []
    if target is not None:
        path = ROOT.append("target")
        green = mcg.MeshPhongMaterial(color=0x1DB954)
        commands += [mcc.SetObject(_Mesh(mcg.Sphere(0.12 * size), green), path=path.append("sphere")),
                     mcc.SetObject(mcg.triad(0.6 * size), path=path.append("triad")),
                     mcc.SetTransform(_se3_matrix(target), path)]
    if path_points is not None:
        line = mcg.Line(mcg.PointsGeometry(np.asarray(path_points, np.float32).T),
                        mcg.LineBasicMaterial(color=0xFFB000, linewidth=2.0))
        commands.append(mcc.SetObject(line, path=ROOT.append("path")))
    return commands


def _camera(points):
    """Orbit target and radius that frame `points` (world, z up)."""
    pts = np.asarray([p for p in points if np.all(np.isfinite(p))] or [[0.0, 0.0, 0.5]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return {"target": ((lo + hi) / 2).tolist(),
            "radius": float(max(0.5 * np.linalg.norm(hi - lo), 0.25) + 0.15),
            "direction": [1.0, 0.55, 0.45]}


# ----------------------------------------------------------------------------- page

_CSS = """
html, body { margin: 0; height: 100%; font-family: sans-serif; }
#pinddp-root { display: flex; height: 100vh; }
#pinddp-view { position: relative; flex: 1 1 auto; min-width: 0; overflow: hidden; }
#meshcat-pane { width: 100%; height: 100vh; overflow: hidden; }
#pinddp-hint { position: absolute; left: 6px; bottom: 4px; font-size: 11px; color: #ddd;
               pointer-events: none; }
#pinddp-report { flex: 0 0 450px; height: 100vh; overflow-y: auto; box-sizing: border-box;
                 padding: 8px 10px; background: #fafafa; border-left: 1px solid #ccc; }
#pinddp-report h1 { font-size: 16px; margin: 4px 0 8px; }
#pinddp-report h2 { font-size: 13px; margin: 12px 0 4px; }
#pinddp-report svg { display: inline-block; margin: 2px 0; vertical-align: top; }
#pinddp-report .pinddp-note { font-size: 11px; color: #777; margin: 0; }
.pinddp-summary { border-collapse: collapse; font-size: 12px; }
.pinddp-summary th { text-align: left; padding: 1px 10px 1px 0; font-weight: normal; color: #555; }
.pinddp-summary td { font-family: monospace; }
@media (max-width: 800px) {
  #pinddp-root { display: block; height: auto; }
  #pinddp-report { height: auto; border-left: none; border-top: 1px solid #ccc; }
}
"""

# Decodes the base64 msgpack commands with the viewer's own handler, frames the camera,
# and reads #t=SECONDS (or ?t=) to show the robot paused at that time.
_LOADER_JS = r"""
(function () {
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  var status = document.getElementById("pinddp-status");
  var loaded = 0, errors = [];
  PINDDP_SCENE.forEach(function (b64, i) {
    try {
      var bin = atob(b64), bytes = new Uint8Array(bin.length);
      for (var k = 0; k < bin.length; k++) bytes[k] = bin.charCodeAt(k);
      viewer.handle_command_bytearray(bytes);
      loaded++;
    } catch (e) {
      errors.push("command " + i + ": " + e);
      console.error("pinddp: scene command", i, e);
    }
  });
  // Frame the scene: world z-up -> the camera's y-up parent frame is (x, z, -y).
  var cam = PINDDP_CONFIG.camera, pane = document.getElementById("meshcat-pane");
  var aspect = Math.max(pane.offsetWidth, 1) / Math.max(window.innerHeight, 1);
  var vfov = viewer.camera.fov * Math.PI / 180;
  var half = Math.min(vfov, 2 * Math.atan(Math.tan(vfov / 2) * aspect)) / 2;
  var d = cam.direction, n = Math.hypot(d[0], d[1], d[2]), dist = cam.radius / Math.sin(half);
  var t = cam.target, p = [t[0] + dist * d[0] / n, t[1] + dist * d[1] / n, t[2] + dist * d[2] / n];
  viewer.camera.position.set(p[0], p[2], -p[1]);
  viewer.controls.target.set(t[0], t[2], -t[1]);
  viewer.controls.update();
  function applyTime() {
    var m = /[#?&]t=([-+0-9.eE]+)/.exec(window.location.hash + window.location.search);
    if (!m || viewer.animator.actions.length === 0) return;
    var time = Math.max(0, Math.min(parseFloat(m[1]), PINDDP_CONFIG.duration));
    viewer.animator.pause();
    viewer.animator.seek(time);
    viewer.animator.display_progress(time);
  }
  applyTime();
  window.addEventListener("hashchange", applyTime);
  viewer.set_dirty();
  status.setAttribute("data-loaded", String(loaded));
  status.setAttribute("data-errors", String(errors.length));
  status.textContent = errors.join("; ");
})();
"""


def _neutralize_urls(text: str) -> str:
    """`http://x` -> `http:\\/\\/x`: the same string at run time in JavaScript (strings,
    regexes, comments), but no URL in the file. The viewer's only such strings are XML
    namespace names, never fetched."""
    return _URL_RE.sub(lambda m: m.group(1) + r":\/\/", text)


def _page(title, commands, config, panel):
    main_js = (pathlib.Path(meshcat.viewer_assets_path()) / "dist" / "main.min.js").read_text(encoding="utf-8")
    scene = ",\n".join('"' + base64.b64encode(umsgpack.packb(c.lower())).decode("ascii") + '"' for c in commands)
    config_js = json.dumps(config).replace("</", "<\\/")
    report = f'<aside id="pinddp-report">\n{panel}\n</aside>' if panel is not None else ""
    hint = ("Open Controls &rarr; Animations: play / pause / time. "
            "Add #t=SECONDS to the address to show time t.")
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_CSS}</style></head>
<body>
<div id="pinddp-root">
<div id="pinddp-view"><div id="meshcat-pane"></div><div id="pinddp-hint">{hint}</div></div>
{report}
</div>
<div id="pinddp-status" hidden data-loaded="0" data-errors="-1"></div>
<script>
{_neutralize_urls(main_js)}
</script>
<script>
var PINDDP_CONFIG = {config_js};
var PINDDP_SCENE = [
{scene}
];
</script>
<script>{_LOADER_JS}</script>
</body>
</html>
"""


# ----------------------------------------------------------------------------- API


def _check_obstacle(i, ob):
    if not isinstance(ob, dict):
        raise InputError(f"obstacles[{i}] must be a dict, got {type(ob).__name__}")
    shape = ob.get("shape")
    if shape not in ("sphere", "box", "capsule"):
        raise InputError(f"obstacles[{i}]['shape'] = {shape!r}; allowed: 'sphere', 'box', 'capsule'")

    def vec(key, shape_, positive=False):
        try:
            v = np.array(ob[key], dtype=float)
        except KeyError:
            raise InputError(f"obstacles[{i}] ({shape}) needs key {key!r}") from None
        except (TypeError, ValueError):
            raise InputError(f"obstacles[{i}][{key!r}] must be numeric, got {ob[key]!r}") from None
        if v.shape != shape_ or not np.all(np.isfinite(v)) or (positive and np.any(v <= 0)):
            need = "positive " if positive else ""
            raise InputError(f"obstacles[{i}][{key!r}] must be {need}finite with shape {shape_}, got {ob[key]!r}")
        return v

    out = {"shape": shape, "center": vec("center", (3,))}
    out["rotation"] = vec("rotation", (3, 3)) if ob.get("rotation") is not None else np.eye(3)
    if shape in ("sphere", "capsule"):
        out["radius"] = float(vec("radius", (), positive=True))
    if shape == "box":
        out["size"] = vec("size", (3,), positive=True).tolist()
    if shape == "capsule":
        out["length"] = float(vec("length", ()))
        if out["length"] < 0:
            raise InputError(f"obstacles[{i}]['length'] must be >= 0, got {out['length']}")
    return out


def _check_target(target):
    if target is None or isinstance(target, pin.SE3):
        return target
    try:
        p = np.array(target, dtype=float)
    except (TypeError, ValueError):
        p = None
    if p is None or p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"target must be a 3-vector or a pinocchio.SE3, got {target!r}")
    return pin.SE3(np.eye(3), p)


def export_html(path, model, visual_model, qs, dt, *, target=None, obstacles=(), path_frame=None,
                report=None, title="pinddp") -> pathlib.Path:
    """Write the trajectory `qs` as one self-contained HTML page and return its path.

    model: pinocchio.Model; visual_model: its VISUAL pinocchio.GeometryModel.
    qs: (N, nq) configurations, dt: [s] between them (the animation plays in real time).
    target: 3-vector or pinocchio.SE3, drawn as a sphere and a triad.
    obstacles: dicts {"shape": "sphere"|"box"|"capsule", "center": (3,), "radius": r,
      "size": (3,) box full lengths, "length": l capsule segment along local z,
      "rotation": (3, 3) optional}, drawn semi-transparent red.
    path_frame: frame name whose world path over qs is drawn as a line.
    report: optional dict drawn beside the view: "history" (list of per-iteration dicts with
      keys among cost, stop, max_gap, max_violation, al_round), "q" (N, nq) with
      "q_lower"/"q_upper" (nq,), "tau" (N-1, nu) with "tau_limit" (nu,), "summary" (dict).
    Open the page with `#t=SECONDS` appended to show the robot paused at that time.
    """
    if not isinstance(model, pin.Model):
        raise InputError(f"model must be a pinocchio.Model, got {type(model).__name__}")
    if not isinstance(visual_model, pin.GeometryModel):
        raise InputError(f"visual_model must be a pinocchio.GeometryModel, got {type(visual_model).__name__}")
    foreign = [g.name for g in visual_model.geometryObjects if g.parentJoint >= model.njoints]
    if foreign:
        raise InputError(f"visual_model does not belong to model {model.name!r} ({model.njoints} joints): "
                         f"geometries {names_list(foreign, 5)} hang on joints it does not have")
    try:
        qs = np.array(qs, dtype=float)
    except (TypeError, ValueError):
        raise InputError("qs must be a numeric (N, nq) array") from None
    if qs.ndim == 1 and qs.shape[0] == model.nq:
        qs = qs[None]
    if qs.ndim != 2 or qs.shape[1] != model.nq or qs.shape[0] < 1:
        raise InputError(f"qs must have shape (N, nq={model.nq}) with N >= 1, got {qs.shape}")
    if not np.all(np.isfinite(qs)):
        raise InputError(f"qs has non-finite entries (first at row {int(np.argwhere(~np.isfinite(qs))[0, 0])})")
    dt_value = _num(dt)
    if dt_value is None or dt_value <= 0:
        raise InputError(f"dt must be a positive finite time step [s], got {dt!r}")
    target = _check_target(target)
    obstacles = [_check_obstacle(i, ob) for i, ob in enumerate(obstacles or ())]
    if path_frame is not None and not model.existFrame(str(path_frame)):
        valid = [f.name for f in model.frames]
        raise FrameNotFound(f"path_frame {path_frame!r} is not a frame of model {model.name!r}"
                            f"{closest(path_frame, valid)}; valid frames: {names_list(valid)}")
    panel = None if report is None else report_html(report, model, dt_value, title)

    fps = 1.0 / dt_value  # key times are knot indices; three.js divides them by fps
    commands, points = _robot_commands(model, visual_model, qs, fps)
    path_points = None
    if path_frame is not None:
        data, fid = model.createData(), model.getFrameId(str(path_frame))
        path_points = np.zeros((len(qs), 3))
        for k, q in enumerate(qs):
            pin.forwardKinematics(model, data, q)
            path_points[k] = pin.updateFramePlacement(model, data, fid).translation
    extra = [ob["center"] for ob in obstacles] + ([] if target is None else [target.translation])
    camera = _camera(list(points) + extra + ([] if path_points is None else list(path_points)))
    size = min(max(camera["radius"] * 0.25, 0.05), 0.2)
    commands += _obstacle_commands(obstacles) + _marker_commands(target, path_points, size)

    config = {"camera": camera, "duration": (len(qs) - 1) * dt_value, "dt": dt_value}
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_page(str(title), commands, config, panel), encoding="utf-8")
    log.info("wrote %s (%.1f MB, %d scene commands)", out, out.stat().st_size / 1e6, len(commands))
    return out
