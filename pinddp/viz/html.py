"""Export a trajectory as one self-contained, offline HTML page: the MeshCat scene (its
commands come from pinddp.viz.scene) and the SVG report panel beside it (pinddp.viz.report).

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
import pathlib
import re

import meshcat
import numpy as np
import pinocchio as pin
import umsgpack

from ..errors import FrameNotFound, InputError, closest, names_list
from ..multibody.collision import Obstacle
from ..tasks.outputs import atomic_write_text
from ..validation import as_float, as_vector
from .report import cone_ratio, contact_tracks, report_html, task_report
from .scene import (FOOT_COLORS, camera, cone_colors, floor_commands, foot_path_commands, force_arrow_commands,
                    frame_points, ground, ground_commands, marker_commands, obstacle_commands, problem_markers,
                    robot_commands)

__all__ = ["GEOMETRIES", "AUTO_MAX_TRIANGLES", "auto_geometry", "export_html", "export_task_html"]

log = logging.getLogger(__name__)

_URL_RE = re.compile(r"\b(https?|wss?)://")

# What the robot is drawn with: its visual meshes as given, its collision geometry (often
# primitives and coarse meshes: far smaller pages), or its visual meshes vertex-clustered;
# "auto" is "visual" up to AUTO_MAX_TRIANGLES visual triangles and "decimated" above.
GEOMETRIES = ("auto", "visual", "collision", "decimated")
# anymal's visual meshes (420k triangles, a 41 MB page) never finished loading in headless
# Chromium; panda's (135k, 15 MB) load in seconds
AUTO_MAX_TRIANGLES = 250_000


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

# The legend of legged robots' pages (only there: fixed-base pages stay as they were).
_LEGEND_CSS = """
#pinddp-legend { position: absolute; left: 6px; bottom: 22px; padding: 4px 6px; font-size: 11px;
                 background: rgba(255, 255, 255, 0.85); border-radius: 3px; pointer-events: none; }
#pinddp-legend .pinddp-cone-bar { display: inline-block; width: 60px; height: 9px; vertical-align: middle;
                 background: linear-gradient(to right, #00ff00, #ffff00, #ff0000); }
#pinddp-legend .pinddp-swatch { display: inline-block; width: 10px; height: 3px; margin: 0 2px 2px 4px;
                 vertical-align: middle; outline: 1px solid #666; }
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
  var d = cam.direction, n = Math.hypot(d[0], d[1], d[2]);
  var dist = Math.max(cam.radius / Math.sin(half), cam.min_distance);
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


def _page(title, commands, config, panel, legend=None):
    main_js = (pathlib.Path(meshcat.viewer_assets_path()) / "dist" / "main.min.js").read_text(encoding="utf-8")
    scene = ",\n".join('"' + base64.b64encode(umsgpack.packb(c.lower())).decode("ascii") + '"' for c in commands)
    config_js = json.dumps(config).replace("</", "<\\/")
    report = f'<aside id="pinddp-report">\n{panel}\n</aside>' if panel is not None else ""
    hint = ("Open Controls &rarr; Animations: play / pause / time. "
            "Add #t=SECONDS to the address to show time t.")
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_CSS + (_LEGEND_CSS if legend else "")}</style></head>
<body>
<div id="pinddp-root">
<div id="pinddp-view"><div id="meshcat-pane"></div>{legend or ""}<div id="pinddp-hint">{hint}</div></div>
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


def _check_obstacle(i, ob) -> Obstacle:
    return ob if isinstance(ob, Obstacle) else Obstacle.from_dict(ob, f"obstacles[{i}]")


def _check_target(target):
    if target is None or isinstance(target, pin.SE3):
        return target
    return pin.SE3(np.eye(3), as_vector(target, "target (a 3-vector or a pinocchio.SE3)", 3))


def _check_qs(model, qs) -> np.ndarray:
    """(N, nq) float copy of qs: configurations (N, nq), or states (N, nx = nq + nv) such
    as a result's xs (their first nq columns), or one of either."""
    try:
        qs = np.array(qs, dtype=float)
    except (TypeError, ValueError):
        raise InputError("qs must be a numeric (N, nq) or (N, nq + nv) array") from None
    widths = (model.nq, model.nq + model.nv)
    if qs.ndim == 1 and qs.shape[0] in widths:
        qs = qs[None]
    if qs.ndim != 2 or qs.shape[1] not in widths or qs.shape[0] < 1:
        raise InputError(f"qs must have shape (N, nq={model.nq}) or, states, (N, nq + nv={sum(widths)}) "
                         f"with N >= 1, got {qs.shape}")
    qs = qs[:, : model.nq]
    if not np.all(np.isfinite(qs)):
        raise InputError(f"qs has non-finite entries (first at row {int(np.argwhere(~np.isfinite(qs))[0, 0])})")
    return qs


def auto_geometry(visual_model) -> str:
    """What geometry = "auto" draws: "visual" up to AUTO_MAX_TRIANGLES triangles in the
    visual meshes, "decimated" above."""
    n = sum(int(getattr(g.geometry, "num_tris", 0) or 0) for g in visual_model.geometryObjects)
    return "visual" if n <= AUTO_MAX_TRIANGLES else "decimated"


def _check_geometry(geometry, visual_model, collision_model):
    """(the geometry option "auto" resolves to, the GeometryModel to draw) for option `geometry`
    (see GEOMETRIES)."""
    if geometry not in GEOMETRIES:
        raise InputError(f"geometry {geometry!r} is not one of {', '.join(GEOMETRIES)}{closest(str(geometry), GEOMETRIES)}")
    if geometry == "auto":
        geometry = auto_geometry(visual_model)
    if geometry != "collision":
        return geometry, visual_model
    if collision_model is None:
        raise InputError("geometry 'collision' needs collision_model (the robot's collision pinocchio.GeometryModel)")
    return geometry, collision_model


def _check_models(model, geometry_models, path_frame):
    """geometry_models: {argument name: pinocchio.GeometryModel or None}."""
    if not isinstance(model, pin.Model):
        raise InputError(f"model must be a pinocchio.Model, got {type(model).__name__}")
    for name, gm in geometry_models.items():
        if gm is None and name == "collision_model":
            continue
        if not isinstance(gm, pin.GeometryModel):
            raise InputError(f"{name} must be a pinocchio.GeometryModel, got {type(gm).__name__}")
        foreign = [g.name for g in gm.geometryObjects if g.parentJoint >= model.njoints]
        if foreign:
            raise InputError(f"{name} does not belong to model {model.name!r} ({model.njoints} joints): "
                             f"geometries {names_list(foreign, 5)} hang on joints it does not have")
    if path_frame is not None and not model.existFrame(str(path_frame)):
        valid = [f.name for f in model.frames]
        raise FrameNotFound(f"path_frame {path_frame!r} is not a frame of model {model.name!r}"
                            f"{closest(path_frame, valid)}; valid frames: {names_list(valid)}")


def _frame_path(model, qs, path_frame):
    """(N, 3) world positions of frame `path_frame` along qs, or None."""
    if path_frame is None:
        return None
    data, fid = model.createData(), model.getFrameId(str(path_frame))
    points = np.zeros((len(qs), 3))
    for k, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        points[k] = pin.updateFramePlacement(model, data, fid).translation
    return points


def export_html(path, model, visual_model, qs, dt, *, target=None, obstacles=(), path_frame=None,
                report=None, title="pinddp", geometry="auto", collision_model=None,
                contacts=None) -> pathlib.Path:
    """Write the trajectory `qs` as one self-contained HTML page and return its path.

    model: pinocchio.Model; visual_model: its VISUAL pinocchio.GeometryModel.
    qs: (N, nq) configurations, or (N, nq + nv) states such as a result's xs (their
      configurations are drawn); dt: [s] between them (the animation plays in real time).
    geometry: what the robot is drawn with (the page's size is mostly its meshes):
      "auto" (default) "visual" up to AUTO_MAX_TRIANGLES triangles, else "decimated";
      "visual" visual_model's meshes as they are; "collision" collision_model (required
      then; primitives and coarse meshes, usually a far smaller page); "decimated"
      visual_model's meshes vertex-clustered (pinddp.viz.meshes) in their URDF colour.
    target: 3-vector or pinocchio.SE3, drawn as a sphere and a triad.
    obstacles: pinddp.multibody.collision.Obstacle objects, or dicts of their parameters
      {"shape": "sphere"|"box"|"capsule", "center": (3,), "radius": r, "size": (3,) box
      full lengths, "length": l capsule segment along local z, "rotation": (3, 3) optional},
      drawn semi-transparent red.
    path_frame: frame name whose world path over qs is drawn as a line.
    report: optional dict drawn beside the view (pinddp.viz.report.task_report makes one):
      "history" (list of per-iteration dicts with keys among cost, stop, max_gap,
      max_violation, al_round), "q" (N, nq) with "q_lower"/"q_upper" (nq,), "tau" (N-1, nu)
      with "tau_limit" (nu,), "summary" (dict), "contacts" (as below: its plots).
    contacts: the contact forces along qs (N = T + 1 rows), pinddp.viz.report.contact_tracks
      of a legged robot's solve: the page then draws the floor as a plate at z = 0, each
      foot frame's path, and per knot an arrow at each foot in contact, its force [N]
      scaled to metres (the legend says how), coloured green (on the cone's axis) through
      yellow to red (on or outside the friction cone); none at impulse knots and at the
      last configuration (no knot).
    Open the page with `#t=SECONDS` appended to show the robot paused at that time.
    The floor grid lies at z = 0 (lower if the robot goes below) under the scene; the camera
    frames the robot's frames and the markers, so every geometry option gives the same view.
    """
    _check_models(model, {"visual_model": visual_model, "collision_model": collision_model}, path_frame)
    geometry, drawn = _check_geometry(geometry, visual_model, collision_model)
    qs = _check_qs(model, qs)
    dt = as_float(dt, "dt (the time step [s])", low=0.0, low_open=True)
    target = _check_target(target)
    obstacles = [_check_obstacle(i, ob) for i, ob in enumerate(obstacles or ())]
    panel = None if report is None else report_html(report, model, dt, title)

    fps = 1.0 / dt  # key times are knot indices; three.js divides them by fps
    legged = None if contacts is None else _legged(model, qs, contacts)
    path_points = _frame_path(model, qs, path_frame)
    extra = [ob.center for ob in obstacles] + ([] if target is None else [target.translation])
    extra += [] if legged is None else list(legged["tips"])
    points = list(frame_points(model, qs)) + extra + ([] if path_points is None else list(path_points))
    grid = ground(points, None if legged is None else legged["floor"])
    view = camera(points, grid)
    size = min(max(view["radius"] * 0.25, 0.05), 0.2)
    commands, clips, legend = [], {}, None
    if legged is not None:
        commands, clips = force_arrow_commands(legged["feet"], legged["vectors"], legged["colors"], fps, size)
        commands += floor_commands(grid) + foot_path_commands(legged["feet"])
        legend = _legend(legged)
    commands += robot_commands(model, drawn, qs, fps, decimated=geometry == "decimated", extra_clips=clips)
    commands += ground_commands(grid) + obstacle_commands(obstacles) + marker_commands(target, path_points, size)

    config = {"camera": view, "ground": grid, "duration": (len(qs) - 1) * dt, "dt": dt}
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, _page(str(title), commands, config, panel, legend))  # never a cut-short page
    log.info("wrote %s (%.1f MB, %d scene commands)", out, out.stat().st_size / 1e6, len(commands))
    return out


def export_task_html(path, task, result, geometry="auto") -> pathlib.Path:
    """`export_html` of a solved task: the trajectory of `result` (a pinddp.tasks.TaskResult)
    with what the task's problem asks to be drawn (target, its frame's path, obstacles:
    pinddp.viz.scene.problem_markers) and the report of pinddp.viz.report.task_report;
    with contacts (a gait) their forces (pinddp.viz.report.contact_tracks) and the feet's
    paths instead of the target (the swing-foot costs have many);
    geometry: one of GEOMETRIES (the robot's collision model for "collision")."""
    robot, problem = task.robot, task.build_problem()
    markers, report = problem_markers(problem), task_report(problem, result)
    contacts = contact_tracks(problem, result.xs, result.us)
    if contacts is not None:
        markers.update(target=None, path_frame=None)
        report["contacts"] = contacts
    return export_html(path, robot.model, robot.visual_model, result.xs, task.dt, **markers, report=report,
                       title=f"pinddp: {task.name}", geometry=geometry, collision_model=robot.collision_model,
                       contacts=contacts)


# ----------------------------------------------------------------------------- legged robots

_ARROW_STEP = 0.1  # [m] the legend's arrow length


def _legged(model, qs, contacts):
    """What export_html draws of `contacts` (contact_tracks) along qs (N, nq): "feet" {frame:
    (N, 3) world path}, "vectors" {frame: (N, 3) [m] the arrow, NaN: none}, "colors" {frame:
    (N, 3) RGB}, "tips" (k, 3) arrow ends, "floor" z [m], "newtons" per _ARROW_STEP, "mus"."""
    if not isinstance(contacts, dict) or not {"frames", "force", "mu"} <= set(contacts):
        raise InputError("contacts must be a dict with keys frames, force, mu (pinddp.viz.report.contact_tracks)")
    N, frames = len(qs), list(contacts["frames"])
    unknown = [f for f in frames if not model.existFrame(str(f))]
    if unknown:
        raise FrameNotFound(f"contacts: {names_list(unknown)} are not frames of model {model.name!r}")
    force = {f: np.array(contacts["force"][f], dtype=float).reshape(-1, 3) for f in frames}
    bad = [f for f in frames if len(force[f]) != N - 1]
    if bad:
        raise InputError(f"contacts: the forces of {names_list(bad)} must have N - 1 = {N - 1} rows (one per knot), "
                         f"got {len(force[bad[0]])}")
    feet = {f: _frame_path(model, qs, f) for f in frames}
    for f in frames:  # the last configuration is no knot: no forces
        force[f] = np.vstack([force[f], np.full((1, 3), np.nan)])
    mu = {f: np.append(np.asarray(contacts["mu"][f], dtype=float), np.nan) for f in frames}
    norms = [np.linalg.norm(v, axis=1) for v in force.values()]
    biggest = max((float(np.nanmax(n)) for n in norms if np.isfinite(n).any()), default=0.0)
    heights = frame_points(model, qs)[:, 2]
    in_contact = np.concatenate([feet[f][np.isfinite(force[f][:, 0]), 2] for f in frames] + [[0.0]])
    floor = 0.0 if in_contact.min() > -0.01 else float(in_contact.min())  # flat ground at z = 0
    # the largest force at most the robot's height long, at a round number of N per 0.1 m
    newtons = _round_up(biggest * _ARROW_STEP / max(heights.max() - floor, 0.1)) if biggest > 0 else 100.0
    vectors = {f: force[f] * (_ARROW_STEP / newtons) for f in frames}
    tips = np.vstack([feet[f] + np.nan_to_num(vectors[f]) for f in frames])
    colors = {f: cone_colors(cone_ratio(force[f], mu[f])) for f in frames}
    mus = sorted({float(m) for v in mu.values() for m in v if np.isfinite(m)})
    return {"feet": feet, "vectors": vectors, "colors": colors, "tips": tips, "floor": floor,
            "newtons": newtons, "mus": mus}


def _round_up(x):
    """The smallest 1, 2 or 5 times a power of ten >= x > 0."""
    base = 10.0 ** np.floor(np.log10(x))
    return float(next(m * base for m in (1, 2, 5, 10) if m * base >= x * (1 - 1e-12)))


def _legend(legged):
    """The view's legend of the contact arrows and the foot paths (HTML)."""
    swatches = "".join(f'<span class="pinddp-swatch" style="background:#{FOOT_COLORS[i % len(FOOT_COLORS)]:06x}">'
                       f'</span>{html.escape(f)} ' for i, f in enumerate(legged["feet"]))
    mu = ", ".join(f"{m:g}" for m in legged["mus"]) or "-"
    return (f'<div id="pinddp-legend" data-newtons-per-decimetre="{legged["newtons"]:g}">'
            f'<b>Contact forces</b>: arrow {_ARROW_STEP:g} m = {legged["newtons"]:g} N<br>'
            f'<span class="pinddp-cone-bar"></span> ||f<sub>t</sub>|| / (&mu; f<sub>n</sub>): 0 &rarr; 1 '
            f'(red: on or outside the cone), &mu; = {mu}<br>'
            f'no arrow at touch-downs (impulse knots)<br>foot paths: {swatches}</div>')
