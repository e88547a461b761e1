"""The MeshCat scene of the HTML export: robot geometry and its animation, obstacles,
target and path markers, the camera, as MeshCat commands (pinddp.viz.html writes them
into the page), and `problem_markers`, what a ShootingProblem asks to be drawn.
"""
from __future__ import annotations

import base64
import logging
import mimetypes
import pathlib
import re

import meshcat.animation as mca
import meshcat.commands as mcc
import meshcat.geometry as mcg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.path import Path as ScenePath

from ..multibody.residuals import FramePlacementResidual, FrameTranslationResidual
from .meshes import bvh_mesh, decimate

try:  # coal ships with the pin wheels; without it only mesh files are drawn
    import coal
except ImportError:  # pragma: no cover
    coal = None

__all__ = ["ROOT", "GRID_COLOR", "robot_commands", "obstacle_commands", "marker_commands", "ground_commands",
           "ground", "grid_corners", "frame_points", "camera", "problem_markers", "FOOT_COLORS", "floor_commands",
           "foot_path_commands", "arrow_tracks", "force_arrow_commands", "cone_colors"]

log = logging.getLogger(__name__)

ROOT = ScenePath(("pinddp",))
# three.js cylinders are along y; robotics cylinders along z: rotate +90 deg about x.
_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
_OBSTACLE_COLOR, _OBSTACLE_OPACITY = 0xE0241B, 0.35
GRID_COLOR = 0x9FB4CC  # light steel blue: reads on MeshCat's blue gradient, not robot grey
# Orbit direction (world, toward the camera): from the side, about 20 degrees above the floor.
_VIEW_DIRECTION = np.array([1.0, 0.55, 0.45]) / np.linalg.norm([1.0, 0.55, 0.45])


def problem_markers(problem) -> dict:
    """What export_html draws of a ShootingProblem built on a StateMultibody, as its keyword
    arguments: "target" (pin.SE3 of the first frame placement / translation cost, terminal
    costs first; None without one), "path_frame" (that cost's frame name, or None) and
    "obstacles" (the Obstacles of the obstacle constraints, each once)."""
    model = problem.state.model
    knots = [problem.terminal_model] + list({id(m): m for m in problem.running_models}.values())
    target = path_frame = None
    for knot in knots:
        for term in knot.costs.terms.values():
            r = term.residual
            if target is None and isinstance(r, (FramePlacementResidual, FrameTranslationResidual)):
                rotation = r.rotation if isinstance(r, FramePlacementResidual) else np.eye(3)
                point = np.reshape(r.translation, (-1, 3))[0]  # per-knot (N, 3): the first knot
                target, path_frame = pin.SE3(rotation, point), model.frames[r.frame_id].name
    obstacles = {}
    for knot in knots[1:] + knots[:1]:  # running first: the order of the tables
        for c in knot.constraints:
            if getattr(c, "obstacle", None) is not None:
                obstacles.setdefault(id(c.obstacle), c.obstacle)
    return {"target": target, "path_frame": path_frame, "obstacles": list(obstacles.values())}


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


def _decimated_parts(geom):
    """The mesh Pinocchio loaded for `geom` (scaled), vertex-clustered, in the URDF colour
    (a DAE's own materials are not read), flat shaded (clustering merges the normals); or None."""
    mesh = bvh_mesh(geom.geometry)
    if mesh is None:
        return None
    vertices, faces = decimate(*mesh)
    material = _phong(geom.meshColor, geom)
    material.properties["flatShading"] = True
    return [(None, _Mesh(mcg.TriangularMeshGeometry(vertices, faces), material))]


def _geometry_parts(geom, decimated=False):
    """[(sub-path or None, meshcat Object)] drawing one pinocchio GeometryObject, or [].
    decimated: meshes as their vertex-clustered triangles (pinddp.viz.meshes)."""
    scale = np.asarray(geom.meshScale, float)
    shape = geom.geometry
    if coal is not None and isinstance(shape, coal.ShapeBase):
        return _primitive_parts(shape, _phong(geom.meshColor, geom), scale)
    parts = _decimated_parts(geom) if decimated else None
    if parts is not None:
        return parts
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


def robot_commands(model, visual_model, qs, fps, decimated=False, extra_clips=None):
    """SetObject + initial SetTransform per geometry, and one animation clip per geometry.
    qs: (N, nq); fps: animation frames per second (1 / dt); decimated: see _geometry_parts;
    extra_clips: {path: AnimationClip} of other objects (set before), played with the robot
    (MeshCat plays one animation)."""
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
        parts = _geometry_parts(geom, decimated)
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
    clips.update(extra_clips or {})
    if clips and len(qs) > 1:  # one configuration: the SetTransforms say it all
        commands.append(mcc.SetAnimation(mca.Animation(clips, default_framerate=fps), play=True))
    return commands


def frame_points(model, qs, samples=25):
    """(k, 3) world positions of every frame of `model` at up to `samples` configurations of
    qs (N, nq), first and last included: what the camera and the ground frame. They do not
    depend on the geometry drawn, so every geometry option shows the same view."""
    data = model.createData()
    points = []
    for k in np.unique(np.linspace(0, len(qs) - 1, min(samples, len(qs))).round().astype(int)):
        pin.framesForwardKinematics(model, data, qs[k])
        points += [M.translation.copy() for M in data.oMf]
    return np.array(points).reshape(-1, 3)


def obstacle_commands(obstacles):
    """SetObject + SetTransform of each Obstacle (pinddp.multibody.collision), semi-transparent red."""
    commands = []
    for i, ob in enumerate(obstacles):
        material = mcg.MeshPhongMaterial(color=_OBSTACLE_COLOR, opacity=_OBSTACLE_OPACITY)
        if ob.shape == "sphere":
            parts = [(None, _Mesh(mcg.Sphere(ob.radius), material))]
        elif ob.shape == "box":
            parts = [(None, _Mesh(mcg.Box(ob.size.tolist()), material))]
        else:
            parts = _capsule_parts(ob.radius, ob.length, material)
        path = ROOT.append("obstacles").append(f"{i}_{ob.shape}")
        T = _translate(ob.center)
        T[:3, :3] = ob.rotation
        commands += _set_objects(path, parts) + [mcc.SetTransform(T, path)]
    return commands


def marker_commands(target, path_points, size):
    """The target (pin.SE3 or None: a sphere and a triad of `size` [m]) and the path line
    through path_points ((N, 3) or None)."""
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


def _nice_step(span, lines=12):
    """A grid cell [m] of 1, 2 or 5 times a power of ten giving about `lines` lines over span."""
    raw = max(span, 1e-3) / lines
    base = 10.0 ** np.floor(np.log10(raw))
    return float(base * next(m for m in (1, 2, 5, 10) if m * base >= raw))


def ground(points, floor=None):
    """The floor grid under `points` (k, 3) [m]: {"z": height (`floor` if given, else 0 or
    lower if something is below 0), "cell": line spacing, "x": (lo, hi), "y": (lo, hi)}:
    the points' horizontal extent widened by a margin and rounded out to whole cells."""
    pts = np.asarray(points, float).reshape(-1, 3)
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    margin = max(0.25 * float(np.max(hi - lo)), 0.2)
    cell = _nice_step(float(np.max(hi - lo)) + 2 * margin)
    lo, hi = np.floor((lo - margin) / cell) * cell, np.ceil((hi + margin) / cell) * cell
    lo, hi = lo.round(12) + 0.0, hi.round(12) + 0.0  # 0.30000000000000004 -> 0.3
    z = min(0.0, float(pts[:, 2].min())) if floor is None else float(floor)
    return {"z": z, "cell": cell,
            "x": (float(lo[0]), float(hi[0])), "y": (float(lo[1]), float(hi[1]))}


def grid_corners(grid) -> np.ndarray:
    """(4, 3) corners of a `ground` grid."""
    return np.array([[x, y, grid["z"]] for x in grid["x"] for y in grid["y"]])


def ground_commands(grid):
    """Hide MeshCat's own 20 m grid (its lines pass behind the camera, where software
    renderers drop them, and it hangs at z = 0 whatever the scene) and draw `grid`; scale
    MeshCat's world axes (0.5 m) to at most 3 cells, inside the grid (hidden if the world
    origin is outside it)."""
    (x0, x1), (y0, y1), cell = grid["x"], grid["y"], grid["cell"]
    z = grid["z"] - 1e-3  # just under the floor: MeshCat's world axes on it stay visible
    segments = []
    for x in np.arange(x0, x1 + cell / 2, cell):
        segments += [[x, y0, z], [x, y1, z]]
    for y in np.arange(y0, y1 + cell / 2, cell):
        segments += [[x0, y, z], [x1, y, z]]
    lines = mcg.LineSegments(mcg.PointsGeometry(np.asarray(segments, np.float32).T),
                             mcg.LineBasicMaterial(color=GRID_COLOR))
    axes = ScenePath(("Axes",))
    if not (x0 < 0.0 < x1 and y0 < 0.0 < y1):
        axes_commands = [mcc.SetProperty("visible", False, axes)]
    else:
        length = min(0.5, 3 * cell, x1, y1)
        axes_commands = [mcc.SetTransform(np.diag([length / 0.5] * 3 + [1.0]), axes)]
    return [mcc.SetProperty("visible", False, ScenePath(("Grid",))),
            mcc.SetObject(lines, path=ROOT.append("ground"))] + axes_commands


def camera(points, grid=None):
    """Orbit target, radius framing `points` (world, z up) and the direction toward the
    camera; min_distance [m]: the camera stays at least that far from the target so that
    the whole `grid` lies in front of it (no grid line passes behind the camera)."""
    pts = np.asarray([p for p in points if np.all(np.isfinite(p))] or [[0.0, 0.0, 0.5]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = (lo + hi) / 2
    radius = float(max(0.5 * np.linalg.norm(hi - lo), 0.25) + 0.15)
    min_distance = 0.0
    if grid is not None:
        depth = (grid_corners(grid) - target) @ _VIEW_DIRECTION  # toward the camera
        min_distance = float(depth.max()) + 0.1 * radius + 0.05
    return {"target": target.tolist(), "radius": radius, "direction": _VIEW_DIRECTION.tolist(),
            "min_distance": min_distance}


# ----------------------------------------------------------------------------- legged robots

# Foot path colours (RGB hex), apart from the arrows' green-yellow-red and the grid's blue.
FOOT_COLORS = (0xFF4FD8, 0x00E5FF, 0xB388FF, 0xFFFFFF, 0xFF9E40, 0x7CFFCB)
_FLOOR_COLOR, _FLOOR_OPACITY = 0x33445A, 0.55
_Y = np.array([0.0, 1.0, 0.0])


def floor_commands(grid):
    """A flat, half-transparent plate under the `ground` grid: the ground legged robots stand on."""
    (x0, x1), (y0, y1) = grid["x"], grid["y"]
    plate = _Mesh(mcg.Box([x1 - x0, y1 - y0, 2e-3]),
                  mcg.MeshLambertMaterial(color=_FLOOR_COLOR, opacity=_FLOOR_OPACITY))
    T = _translate([(x0 + x1) / 2, (y0 + y1) / 2, grid["z"] - 3e-3])  # top 2 mm under the floor
    return [mcc.SetObject(plate, path=ROOT.append("floor")), mcc.SetTransform(T, ROOT.append("floor"))]


def foot_path_commands(paths):
    """One line per foot through its world positions: paths {frame name: (N, 3) [m]}."""
    commands = []
    for i, (name, points) in enumerate(paths.items()):
        line = mcg.Line(mcg.PointsGeometry(np.asarray(points, np.float32).T),
                        mcg.LineBasicMaterial(color=FOOT_COLORS[i % len(FOOT_COLORS)], linewidth=2.0))
        commands.append(mcc.SetObject(line, path=ROOT.append("feet").append(name)))
    return commands


def arrow_tracks(points, vectors, colors, head):
    """The animation tracks of one arrow along (N,) frames: points (N, 3) [m] its tail,
    vectors (N, 3) [m] its length and direction (NaN rows: hidden), colors (N, 3) RGB in
    [0, 1]. The arrow's group
    turns its +y onto the vector; the shaft (a unit cylinder along y) is stretched to the
    length less the head, the head (a cone `head` [m] long) sits on it, shrunk on short
    arrows. A hidden frame holds the last shown arrow (before any, the first): no arrow
    slides between knots toward a hidden pose. Returns {part: {track name: (jstype,
    values)}} for parts "", "shaft", "head", and "color" {"material.color": ...} of both
    parts' meshes."""
    vectors = np.asarray(vectors, dtype=float)
    shown = np.all(np.isfinite(vectors), axis=1)
    visible = shown & (np.linalg.norm(np.nan_to_num(vectors), axis=1) > 0)
    held = np.maximum.accumulate(np.where(shown, np.arange(len(shown)), -1))
    held = np.where(held >= 0, held, int(np.argmax(shown)))
    points, vectors = np.asarray(points, dtype=float)[held], np.nan_to_num(vectors[held])
    colors = np.asarray(colors, dtype=float)[held]
    length = np.linalg.norm(vectors, axis=1)
    quat, hl = [], np.minimum(length, head)
    for v, L in zip(vectors, length):
        q = pin.Quaternion.FromTwoVectors(_Y, v / L) if L > 0 else pin.Quaternion.Identity()
        quat.append(q.coeffs().tolist())  # x y z w, as three.js
    stem = np.maximum(length - hl, 1e-6)  # a zero scale would make the matrix singular
    k = np.maximum(hl / head, 1e-6)
    return {"": {"position": ("vector3", points.tolist()),
                 "quaternion": ("quaternion", quat), "visible": ("boolean", visible.tolist())},
            "shaft": {"scale": ("vector3", [[1.0, s, 1.0] for s in stem])},
            "head": {"position": ("vector3", [[0.0, s, 0.0] for s in stem]),
                     "scale": ("vector3", [[c, c, c] for c in k])},
            "color": {"material.color": ("color", colors.tolist())}}


def force_arrow_commands(points, vectors, colors, fps, size):
    """Animated arrows, one per foot: points / vectors {frame name: (N, 3) [m]} (see
    arrow_tracks), colors {frame name: (N, 3) RGB in [0, 1]}; fps: frames per second;
    size [m]: the scene's marker size (the arrows' thickness and head length follow it).
    Returns (commands, {path: AnimationClip}) for the page's one SetAnimation."""
    commands, clips, frames = [], {}, list(range(len(next(iter(points.values()), []))))
    head, radius = 0.25 * size, 0.04 * size
    for name in points:
        path = ROOT.append("forces").append(name)
        parts = {"shaft": mcg.Cylinder(1.0, radius), "head": mcg.Cylinder(head, radiusTop=0.0, radiusBottom=2.5 * radius)}
        offsets = {"shaft": 0.5, "head": head / 2}  # three.js cylinders are centred: put their base at 0
        tracks = arrow_tracks(points[name], vectors[name], colors[name], head)
        for part, geometry in parts.items():
            # drawn over the robot (no depth test; transparent objects come after the opaque
            # ones): the forces point up the legs, which would hide them
            material = mcg.MeshBasicMaterial(color=0x00FF00, transparent=True, opacity=0.95, depthTest=False)
            mesh = _Mesh(geometry, material, _translate([0.0, offsets[part], 0.0]))
            commands.append(mcc.SetObject(mesh, path=path.append(part)))
            clips[path.append(part).append("<object>")] = _clip(tracks["color"], frames, fps)
            clips[path.append(part)] = _clip(tracks[part], frames, fps)
        clips[path] = _clip(tracks[""], frames, fps)
    return commands, clips


def _clip(tracks, frames, fps):
    return mca.AnimationClip(fps=fps, tracks={name: mca.AnimationTrack(name, jstype, frames, values)
                                              for name, (jstype, values) in tracks.items()})


def cone_colors(ratio) -> np.ndarray:
    """(N, 3) RGB in [0, 1] of cone ratios ||f_t|| / (mu f_n) (N,): green at 0 (on the
    cone's axis), yellow at 0.5, red at 1 and beyond (on or outside the cone; inf: a
    pulling contact); NaN (no force) grey."""
    r = np.asarray(ratio, dtype=float)
    c = np.clip(np.nan_to_num(r, nan=0.0, posinf=1.0), 0.0, 1.0)
    rgb = np.stack([np.minimum(2 * c, 1.0), np.minimum(2 * (1 - c), 1.0), np.zeros_like(c)], axis=1)
    rgb[np.isnan(r)] = 0.5
    return rgb
