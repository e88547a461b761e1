"""The SVG report panel of the HTML export: convergence plots, joint position / torque
small multiples with their limits, and the summary table, as escaped inline HTML/SVG.

`task_report(problem, result)` makes the `report` dict `export_html` accepts from a solved
problem; `report_html(report, model, dt, title)` turns it into the panel's HTML; nothing
here touches MeshCat.
"""
from __future__ import annotations

import html
import math

import numpy as np

from ..errors import InputError
from ..multibody.contact_forces import cone_violation, knot_forces, knot_mus
from ..multibody.limit_report import LIMIT_KINDS, describe_excess, joint_torques, limit_excess

__all__ = ["report_html", "task_report", "contact_tracks", "cone_ratio", "contact_plots"]

# History keys whose zero is an answer, not a missing value: said in words, not plotted.
_ZERO_MEANS = {"max_gap": "feasible throughout", "max_violation": "constraints satisfied throughout"}
_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2"]


def _num(value):
    """float(value) if it is a finite real number, else None."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def task_report(problem, result) -> dict:
    """The report dict of export_html for a solved ShootingProblem on a StateMultibody:
    result (a pinddp.tasks.TaskResult) gives xs (T+1, nx), us (T, nu), the history and the
    summary (its JSON document without the history, and one row per kind of the URDF-limit
    excess, recomputed here: a loaded result has none). Torques [N m] (T, nv):
    pinddp.multibody.limit_report.joint_torques."""
    model = problem.state.model
    nq = model.nq
    xs, us = np.asarray(result.xs), np.asarray(result.us)
    dynamics = problem.running_models[0].dynamics
    tau = joint_torques(model, dynamics, xs, us)
    summary = {k: v for k, v in result.to_json().items() if k not in ("history", "limit_excess")}
    excess = limit_excess(model, dynamics, xs, us)
    summary.update({f"URDF {kind} limit excess": describe_excess(excess[kind]) for kind in LIMIT_KINDS})
    if "status" in summary:  # "status converged" says what "converged True" says
        summary.pop("converged", None)
    return {"history": result.history, "q": xs[:, :nq], "q_lower": np.array(model.lowerPositionLimit),
            "q_upper": np.array(model.upperPositionLimit), "tau": tau,
            "tau_limit": np.array(model.effortLimit), "summary": summary}


def _nice_ticks(lo, hi, n=5):
    span = hi - lo
    if not (math.isfinite(span) and span > 0):
        return []
    step = 10 ** math.floor(math.log10(span / n))
    step *= next(m for m in (1, 2, 2.5, 5, 10) if span / (step * m) <= n)
    return [round(k * step, 12) + 0.0 for k in range(math.ceil(lo / step), math.floor(hi / step) + 1)]


def _fmt(x):
    return f"{x:.3g}"


def text_width(text, size=10):
    """Upper estimate [px] of `text`'s width in sans-serif at `size` px (0.62 em a character)."""
    return 0.62 * size * len(str(text))


def _skipped_note(n_nonfinite, n_nonpositive, log_y):
    parts = ([f"{n_nonfinite} non-finite"] if n_nonfinite else []) + \
            ([f"{n_nonpositive} <= 0"] if log_y and n_nonpositive else [])
    return ", ".join(parts) + " not shown" if parts else ""


def _round_labels(vlines, px, x0, x1, left, right, top, bottom):
    """SVG of the AL round markers: a dashed line and a label right of it, or left of it if
    it would leave the plot; a label that would overlap the previous one goes a row lower."""
    out, ends = [], []  # ends[row]: right end of the last label in that row
    for x, label in vlines:
        if not x0 <= x <= x1:
            continue
        X, width = px(x), text_width(label)
        lo, anchor, tx = (X + 2, "start", X + 2) if X + 2 + width <= right else (X - 2 - width, "end", X - 2)
        lo = max(lo, left)
        row = next((r for r, end in enumerate(ends) if lo >= end + 3), len(ends))
        ends[row:row + 1] = [lo + width]
        out.append(f'<line class="pinddp-al-round" x1="{X:.1f}" x2="{X:.1f}" y1="{top}" y2="{bottom}" '
                   f'stroke="#888" stroke-dasharray="3,3"/>'
                   f'<text x="{tx:.1f}" y="{top + 9 + 10 * row}" text-anchor="{anchor}" fill="#666">'
                   f'{html.escape(label)}</text>')
    return out


def _svg_plot(title, series, *, log_y=False, x_label="", hlines=(), vlines=(), w=405, h=170, note_skipped=True):
    """One line plot as inline SVG. series: [(label, x, y, color)]; hlines: [(y, color)];
    vlines: [(x, label)]. Non-finite (and, on a log axis, non-positive) samples are skipped
    and break the line, said in a note unless note_skipped is False (NaN meaning "none")."""
    ml, mr, mt, mb = 50, 10, 22, 30
    pw, ph = w - ml - mr, h - mt - mb
    h0 = h

    def ty(v):
        v = _num(v)
        if v is None or (log_y and v <= 0):
            return None
        return math.log10(v) if log_y else v

    pts = [[(float(x), ty(y)) for x, y in zip(xs, ys) if _num(x) is not None] for _, xs, ys, _ in series]
    raw = [_num(y) for _, xs, ys, _ in series for x, y in zip(xs, ys) if _num(x) is not None]
    note = _skipped_note(sum(v is None for v in raw), sum(v is not None and v <= 0 for v in raw), log_y)
    note = note if note_skipped else ""
    h += 12 if note else 0  # the note gets its own line under the axis label
    yv = [y for s in pts for _, y in s if y is not None] + [v for v in (ty(y) for y, _ in hlines) if v is not None]
    xv = [x for s in pts for x, _ in s]
    out = [f'<svg class="pinddp-plot" width="{w}" height="{h}" '
           f'viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="10">',
           f'<text x="{ml}" y="14" font-size="12" font-weight="bold">{html.escape(title)}</text>']
    if not yv or not xv:
        out.append(f'<text x="{ml}" y="{mt + ph / 2}" fill="#888">no finite values</text></svg>')
        return "".join(out)
    x0, x1 = min(xv), max(xv)
    y0, y1 = min(yv), max(yv)
    x1 = x1 if x1 > x0 else x0 + 1.0
    if y1 - y0 < 1e-12 * max(1.0, abs(y0)):
        y0, y1 = y0 - (0.5 if log_y else max(0.5, abs(y0) * 0.1)), y1 + (0.5 if log_y else max(0.5, abs(y0) * 0.1))
    if log_y:
        y0, y1 = math.floor(y0), math.ceil(y1)
    px = lambda x: ml + (x - x0) / (x1 - x0) * pw  # noqa: E731
    py = lambda y: mt + ph - (y - y0) / (y1 - y0) * ph  # noqa: E731
    out.append(f'<rect x="{ml}" y="{mt}" width="{pw}" height="{ph}" fill="#fff" stroke="#999"/>')
    yt = (list(range(int(y0), int(y1) + 1, max(1, math.ceil((y1 - y0) / 6)))) if log_y
          else _nice_ticks(y0, y1))
    for t in yt:
        label = f"1e{t}" if log_y else _fmt(t)
        out.append(f'<line x1="{ml}" x2="{ml + pw}" y1="{py(t):.1f}" y2="{py(t):.1f}" stroke="#eee"/>'
                   f'<text x="{ml - 4}" y="{py(t) + 3:.1f}" text-anchor="end">{label}</text>')
    for t in _nice_ticks(x0, x1, max(2, min(6, int(pw // 30)))):
        out.append(f'<text x="{px(t):.1f}" y="{mt + ph + 12}" text-anchor="middle">{_fmt(t)}</text>')
    out.append(f'<text x="{ml + pw / 2}" y="{h0 - 3}" text-anchor="middle" fill="#555">{html.escape(x_label)}</text>')
    if note:
        out.append(f'<text class="pinddp-skipped" x="{ml + pw}" y="{h - 3}" text-anchor="end" fill="#999">'
                   f'{html.escape(note)}</text>')
    out += _round_labels(vlines, px, x0, x1, ml, ml + pw, mt, mt + ph)
    for y, color in hlines:
        v = ty(y)
        if v is not None:
            out.append(f'<line class="pinddp-limit" x1="{ml}" x2="{ml + pw}" y1="{py(v):.1f}" '
                       f'y2="{py(v):.1f}" stroke="{color}" stroke-dasharray="5,3"/>')
    for (label, _, _, color), s in zip(series, pts):
        runs, run = [], []
        for x, y in s + [(None, None)]:
            if y is None:
                runs, run = (runs + [run]) if run else runs, []
            else:
                run.append(f"{px(x):.1f},{py(y):.1f}")
        for run in runs:  # a lone sample is a dot
            if len(run) == 1:
                cx, cy = run[0].split(",")
                out.append(f'<circle cx="{cx}" cy="{cy}" r="2" fill="{color}"/>')
            else:
                out.append(f'<polyline points="{" ".join(run)}" fill="none" stroke="{color}" stroke-width="1.5"/>')
    legend_x = ml + pw
    for label, _, _, color in reversed(series):
        if label:
            out.append(f'<text x="{legend_x}" y="14" text-anchor="end" fill="{color}">{html.escape(label)}</text>')
            legend_x -= 7 * len(label) + 10
    out.append("</svg>")
    return "".join(out)


def _report_array(report, key, ndim, cols=None):
    if key not in report or report[key] is None:
        return None
    try:
        a = np.array(report[key], dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"report[{key!r}] must be numeric, got {type(report[key]).__name__}: {exc}") from None
    if a.ndim != ndim or (cols is not None and a.shape[-1] != cols):
        want = f"({'N, ' if ndim == 2 else ''}{cols if cols is not None else 'n'})"
        raise InputError(f"report[{key!r}] must have shape {want}, got {a.shape}")
    return a


def _coordinate_names(model, n, by_velocity):
    """Names of the n columns of q (or v / tau) from the model's joints, else q[i]."""
    names = []
    for j in range(1, model.njoints):
        size = model.nvs[j] if by_velocity else model.nqs[j]
        base = model.names[j]
        names += [base] if size == 1 else [f"{base}[{k}]" for k in range(size)]
    return names if len(names) == n else [f"{'u' if by_velocity else 'q'}[{i}]" for i in range(n)]


def report_html(report, model, dt, title):
    """The report panel's HTML for `report` (see export_html); dt: [s] between rows of q / tau."""
    if not isinstance(report, dict):
        raise InputError(f"report must be a dict, got {type(report).__name__}")
    parts = [f"<h1>{html.escape(title)}</h1>"]
    summary = report.get("summary")
    if summary:
        if not isinstance(summary, dict):
            raise InputError(f"report['summary'] must be a dict, got {type(summary).__name__}")
        rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_cell(v))}</td></tr>"
                       for k, v in summary.items())
        parts.append(f'<table class="pinddp-summary">{rows}</table>')
    history = report.get("history")
    if history:
        if not isinstance(history, (list, tuple)) or not all(isinstance(e, dict) for e in history):
            raise InputError("report['history'] must be a list of dicts (one per iteration)")
        it = list(range(len(history)))
        rounds = [e.get("al_round") for e in history]
        vlines = [(i, f"AL {r}") for i, r in enumerate(rounds)
                  if r is not None and (i == 0 or r != rounds[i - 1])]
        vlines = vlines if len({r for r in rounds if r is not None}) > 1 else []
        parts.append("<h2>Convergence</h2>")
        for key, label in (("cost", "cost"), ("stop", "stop measure"), ("max_gap", "max gap"),
                           ("max_violation", "max constraint violation")):
            if any(key in e for e in history):
                ys = [e.get(key) for e in history]
                if key in _ZERO_MEANS and all(_num(y) == 0 for y in ys):  # an empty log plot
                    parts.append(f'<p class="pinddp-note">{label}: 0 at every iteration '
                                 f'({_ZERO_MEANS[key]})</p>')
                    continue
                parts.append(_svg_plot(f"{label} (log)", [("", it, ys, _COLORS[0])], log_y=True,
                                       x_label="iteration", vlines=vlines))
    if report.get("contacts"):  # legged robots: before the (many) joint plots
        parts += contact_plots(report["contacts"], dt)
    q = _report_array(report, "q", 2)
    if q is not None:
        lo = _report_array(report, "q_lower", 1, q.shape[1])
        hi = _report_array(report, "q_upper", 1, q.shape[1])
        names = _coordinate_names(model, q.shape[1], by_velocity=False)
        parts.append("<h2>Joint positions [rad, m] and limits</h2>")
        parts += _small_multiples(q, names, dt, lo, hi)
    tau = _report_array(report, "tau", 2)
    if tau is not None:
        lim = _report_array(report, "tau_limit", 1, tau.shape[1])
        names = _coordinate_names(model, tau.shape[1], by_velocity=True)
        parts.append("<h2>Torques [N m] and limits</h2>")
        parts += _small_multiples(tau, names, dt, None if lim is None else -np.abs(lim),
                                  None if lim is None else np.abs(lim))
    return "\n".join(parts)


def _small_multiples(values, names, dt, lower, upper):
    t = np.arange(values.shape[0]) * dt
    plots = []
    for j, name in enumerate(names):
        hlines = [(b[j], "#d62728") for b in (lower, upper) if b is not None]
        plots.append(_svg_plot(name, [("", t, values[:, j], _COLORS[j % len(_COLORS)])], x_label="t [s]",
                               hlines=hlines, w=200, h=120))
    return plots


def _cell(v):
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    x = _num(v)
    if x is not None:
        return f"{x:.6g}"
    return str(v)


# ----------------------------------------------------------------------------- contacts


def contact_tracks(problem, xs, us):
    """The contact forces of (xs (T+1, nx), us (T, nu)) by foot frame, for the page's arrows
    and plots (pinddp.multibody.contact_forces.knot_forces), or None without any contact:
    {"frames": [foot frame names, in order of first contact], "force": {frame: (T, 3) [N]},
    "impulse": {frame: (T, 3) [N s]}, "mu": {frame: (T,)}, "impulse_knots": (T,) bool}.
    World axes, the force the ground applies (6D contacts: its force part); NaN rows where
    the frame has no such force. mu: the knot's cone coefficient for that contact, by the
    rule of contact_forces.knot_mus."""
    forces, T = knot_forces(problem, xs, us), problem.T
    if not any(forces):
        return None
    out = {"frames": [], "force": {}, "impulse": {}, "mu": {},
           "impulse_knots": np.array([kf.impulse for kf in forces])}
    for t, (kf, mus) in enumerate(zip(forces, knot_mus(problem, forces))):
        for name, f in kf.items():
            frame = kf.frames[name]
            if frame not in out["frames"]:
                out["frames"].append(frame)
                for key, shape in (("force", (T, 3)), ("impulse", (T, 3)), ("mu", (T,))):
                    out[key][frame] = np.full(shape, np.nan)
            out["impulse" if kf.impulse else "force"][frame][t] = f[:3]
            if not kf.impulse:
                out["mu"][frame][t] = mus[name]
    return out


def cone_ratio(force, mu) -> np.ndarray:
    """||f_t|| / (mu f_n) of forces (N, 3) [N] (normal: world z, flat ground) with mu (N,):
    0 on the normal, 1 on the cone, > 1 outside it, inf where f_n <= 0 (pulling), NaN
    where the force is NaN (no contact)."""
    f = np.asarray(force, dtype=float).reshape(-1, 3)
    fn, ft = f[:, 2], np.hypot(f[:, 0], f[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = ft / (np.asarray(mu, dtype=float) * fn)
    return np.where(np.isnan(fn), np.nan, np.where(fn > 0, ratio, np.inf))


def contact_plots(contacts, dt):
    """The report's section on `contacts` (contact_tracks): per foot frame, its normal force
    f_n, tangential norm ||f_t|| and the cone's bound mu f_n [N] over t = knot * dt [s], its
    touch-downs (impulse knots) marked; above them the largest cone violation."""
    T = len(contacts["impulse_knots"])
    t = np.arange(T) * dt
    worst = max((cone_violation(f, mu) for frame in contacts["frames"]
                 for f, mu in zip(contacts["force"][frame], contacts["mu"][frame]) if np.isfinite(mu)), default=0.0)
    mus = sorted({float(m) for frame in contacts["frames"] for m in contacts["mu"][frame] if np.isfinite(m)})
    inside = "inside the cone throughout" if worst == 0.0 else f"largest violation {worst:.3g} N"
    parts = ["<h2>Contact forces [N] and friction cones</h2>",
             f'<p class="pinddp-note">||f_t|| &le; &mu; f_n, &mu; = {", ".join(f"{m:g}" for m in mus) or "-"}: '
             f'{inside}; dashed: touch-downs (impulse knots, no force drawn)</p>']
    for frame in contacts["frames"]:
        f, mu = contacts["force"][frame], contacts["mu"][frame]
        fn, ft = f[:, 2], np.hypot(f[:, 0], f[:, 1])
        touchdowns = [(t[k], "touchdown") for k in np.nonzero(np.isfinite(contacts["impulse"][frame][:, 0]))[0]]
        series = [("f_n", t, fn, _COLORS[0]), ("|f_t|", t, ft, _COLORS[4]), ("mu f_n", t, mu * fn, _COLORS[1])]
        parts.append(_svg_plot(f"{frame}", series, x_label="t [s]", vlines=touchdowns, h=150, note_skipped=False)
                     .replace('<svg class="pinddp-plot"', '<svg class="pinddp-plot pinddp-contact"', 1))
    return parts
