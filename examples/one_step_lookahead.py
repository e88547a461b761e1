"""One-step lookahead vs critically damped Cartesian PD: end-effector reaching on the Panda.

    python examples/one_step_lookahead.py [--starts 8] [--seed 0] [--duration 3]
                                          [--no-variants] [--html OUT.html] [--pd-html OUT.html]
                                          [--json OUT.json] [--quiet]

Both laws drive the same operational-space computed-torque loop (pinddp.bench.reaching.
simulate_reaching: DLS Jacobian inverse, nullspace posture term, rnea, torque clipping,
aba, 1 ms semi-implicit Euler) from the same seeded random starting states. The lookahead
law uses the documented defaults (SmoothDistance(0.1 m), h = 0.2 s, lam = 0.002); the PD
is critically damped (kd = 2 sqrt(kp)) and its kp is set so that its peak end-effector
acceleration over the start set equals the lookahead's. Nothing else is tuned. With the
variants on, the lookahead law is also run (not peak-matched) with psi = |x| and with
psi = |x| + gamma |xd| (gamma = h/4).
"""
from __future__ import annotations

import argparse
import dataclasses
import html
import json
import logging
import math
import pathlib
import sys

try:
    import pinddp.control.lookahead  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from pinddp.control import lookahead as la  # noqa: E402
from pinddp.tasks.outputs import atomic_write_text  # noqa: E402
from pinddp.bench import reaching  # noqa: E402
from pinddp.errors import InputError  # noqa: E402

log = logging.getLogger("one_step_lookahead")

#: (metrics field, column title, scale to display unit)
MEASURES = [
    ("final_error", "final err [um]", 1e6),
    ("time_to_1mm", "settle 1mm [s]", 1.0),
    ("first_time_1mm", "first 1mm [s]", 1.0),
    ("max_line_deviation", "line dev [mm]", 1e3),
    ("overshoot", "overshoot [mm]", 1e3),
    ("peak_acceleration", "peak acc [m/s2]", 1.0),
]


def _parser() -> argparse.ArgumentParser:
    # the whole summary paragraph, not its first line
    p = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    p.add_argument("--starts", type=int, default=8, help="number of random starts (default 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts (default 0)")
    p.add_argument("--duration", type=float, default=3.0, help="simulated time [s] (default 3)")
    p.add_argument("--dt", type=float, default=1e-3, help="control and simulation step [s]")
    p.add_argument("--no-variants", action="store_true",
                   help="skip the |x| and |x| + gamma |xd| lookahead runs")
    p.add_argument("--html", metavar="PATH", help="write the lookahead's first start as a MeshCat page "
                   "(its report compares both controllers)")
    p.add_argument("--pd-html", metavar="PATH", help="also write the PD's first start as a MeshCat page")
    p.add_argument("--json", metavar="PATH", help="write settings and measures to this JSON file")
    p.add_argument("--quiet", action="store_true", help="do not print the table")
    return p


def _stats(runs, field) -> tuple[float, float]:
    values = [getattr(r.metrics, field) for r in runs]
    return sum(values) / len(values), max(values)


def _fmt(value, scale) -> str:
    return "    inf" if math.isinf(value) else f"{value * scale:7.4g}"


def table(rows) -> str:
    """rows: [(label, runs)] -> text table of mean / worst over the starts; each column as
    wide as its widest entry (numbers like 1.234e+05 or -0.0001234 keep the columns aligned)."""
    cells = [[f"{_fmt(mean, scale).strip()} / {_fmt(worst, scale).strip()}"
              for mean, worst, scale in ((*_stats(runs, field), scale) for field, _, scale in MEASURES)]
             for _, runs in rows]
    label_w = max([len("controller")] + [len(label) for label, _ in rows]) + 2
    widths = [max([len(title), len("mean / worst")] + [len(r[i]) for r in cells]) + 2
              for i, (_, title, _) in enumerate(MEASURES)]
    lines = [f"{'controller':<{label_w}}" + "".join(f"{t:>{w}}" for (_, t, _), w in zip(MEASURES, widths)),
             f"{'':<{label_w}}" + "".join(f"{'mean / worst':>{w}}" for w in widths)]
    for (label, _), row in zip(rows, cells):
        lines.append(f"{label:<{label_w}}" + "".join(f"{c:>{w}}" for c, w in zip(row, widths)))
    return "\n".join(lines)


def winners(comparison: reaching.Comparison) -> dict:
    """Per measure, which controller is lower on the mean and on the worst start."""
    out = {}
    for field, _, _ in MEASURES:
        a, b = _stats(comparison.lookahead, field), _stats(comparison.pd, field)
        pick = []
        for x, y in zip(a, b):
            if field == "peak_acceleration":
                pick.append("matched")
            elif math.isclose(x, y, rel_tol=0.02, abs_tol=1e-9):
                pick.append("tie")
            else:
                pick.append("lookahead" if x < y else "pd")
        out[field] = {"mean": pick[0], "worst": pick[1]}
    return out


def _finite(value):
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _svg_plot(series, width=460, height=320, log_y=False, xlabel="", ylabel="", equal=False):
    """series: [(xs, ys, color)] -> inline SVG polyline plot with axes labels."""
    pad = 40
    xs = [x for s in series for x in s[0]]
    ys = [max(y, 1e-7) if log_y else y for s in series for y in s[1]]
    fy = (lambda y: math.log10(max(y, 1e-7))) if log_y else (lambda y: y)
    x0, x1 = min(xs), max(xs)
    y0, y1 = fy(min(ys)), fy(max(ys))
    if equal:
        span = max(x1 - x0, y1 - y0) or 1.0
        x1, y1 = x0 + span, y0 + span
    sx = (width - 2 * pad) / ((x1 - x0) or 1.0)
    sy = (height - 2 * pad) / ((y1 - y0) or 1.0)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}">',
             f'<rect x="{pad}" y="{pad}" width="{width - 2 * pad}" height="{height - 2 * pad}" '
             'fill="none" stroke="#999"/>']
    for sxs, sys_, color in series:
        step = max(1, len(sxs) // 400)
        pts = " ".join(f"{pad + (x - x0) * sx:.1f},{height - pad - (fy(y) - y0) * sy:.1f}"
                       for x, y in list(zip(sxs, sys_))[::step])
        parts.append(f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="1.2"/>')
    lab_y = (f"10^{y0:.1f} .. 10^{y1:.1f}" if log_y else f"{y0:.3f} .. {y1:.3f}")
    parts.append(f'<text x="{pad}" y="{height - 8}" font-size="11">{html.escape(xlabel)} '
                 f'{x0:.3f} .. {x1:.3f}</text>')
    parts.append(f'<text x="4" y="{pad - 8}" font-size="11">{html.escape(ylabel)} {lab_y}</text>')
    parts.append("</svg>")
    return "\n".join(parts)


def write_svg_html(path: pathlib.Path, comparison: reaching.Comparison, text: str) -> None:
    """Self-contained page: end-effector paths (two projections), error vs time, the table."""
    colors = {"lookahead": "#1f77b4", "pd": "#ff7f0e"}
    plots = []
    for (i, j), name in (((0, 1), "x-y"), ((0, 2), "x-z")):
        series = []
        for key, runs in (("lookahead", comparison.lookahead), ("pd", comparison.pd)):
            series += [(r.ps[:, i].tolist(), r.ps[:, j].tolist(), colors[key]) for r in runs]
        g = comparison.lookahead[0].p_goal
        series.append(([g[i] - 0.003, g[i] + 0.003], [g[j], g[j]], "#000"))
        plots.append(_svg_plot(series, xlabel=f"{name[0]} [m]", ylabel=f"{name[2]} [m]",
                               equal=True))
    series = []
    for key, runs in (("lookahead", comparison.lookahead), ("pd", comparison.pd)):
        for r in runs:
            err = ((r.ps - r.p_goal) ** 2).sum(axis=1) ** 0.5
            series.append((r.ts.tolist(), err.tolist(), colors[key]))
    plots.append(_svg_plot(series, width=700, log_y=True, xlabel="t [s]", ylabel="|p - p_goal| [m]"))
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>One-step lookahead vs PD"
        "</title></head><body style='font-family:sans-serif'>"
        "<h2>End-effector reaching: one-step lookahead "
        f"<span style='color:{colors['lookahead']}'>(blue)</span> vs Cartesian PD "
        f"<span style='color:{colors['pd']}'>(orange)</span></h2>"
        + "".join(plots)
        + f"<pre>{html.escape(text)}</pre></body></html>"
    )
    atomic_write_text(path, page)


def write_html(path: pathlib.Path | None, pd_path: pathlib.Path | None, setup: reaching.ReachingSetup,
               comparison: reaching.Comparison, text: str) -> list[pathlib.Path]:
    """MeshCat pages via pinddp.viz.html.export_html when it exists (the lookahead's first
    start to `path`, the PD's to `pd_path`: only the pages asked for; each report lists both
    controllers' measures), else one inline-SVG page at `path` (or `pd_path`)."""
    try:
        from pinddp.viz.html import export_html
    except ImportError:
        export_html = None
    pages = [(out, key, runs) for out, key, runs in ((path, "lookahead", comparison.lookahead),
                                                     (pd_path, "pd", comparison.pd)) if out is not None]
    if export_html is not None:
        stride = 20  # 1 kHz simulation -> 50 frames/s animation
        try:
            for out, key, runs in pages:
                run = runs[0]
                law = comparison.lookahead_law if key == "lookahead" else comparison.pd_law
                summary = {"controller": repr(law), "start": "1 of %d" % len(runs)}
                for name, other in (("lookahead", comparison.lookahead), ("PD", comparison.pd)):
                    summary.update({f"{name} {title}": _fmt(getattr(other[0].metrics, f), scale).strip()
                                    for f, title, scale in MEASURES})
                report = {"summary": summary, "q": run.qs[::stride],
                          "q_lower": setup.model.lowerPositionLimit,
                          "q_upper": setup.model.upperPositionLimit,
                          "tau": run.taus[::stride], "tau_limit": setup.model.effortLimit}
                export_html(str(out), setup.model, setup.visual_model, run.qs[::stride],
                            float(run.ts[1] - run.ts[0]) * stride, target=run.p_goal,
                            path_frame=setup.frame, report=report,
                            title=f"{key}: {law!r}")
            return [out for out, _, _ in pages]
        except Exception as exc:  # a visualization problem must not lose the results
            log.warning("export_html failed (%s); writing the inline-SVG page instead", exc)
    svg_path = pages[0][0]
    write_svg_html(svg_path, comparison, text)
    return [svg_path]


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(message)s")
    try:
        setup = reaching.panda_setup()
        starts = reaching.random_starts(setup, n=args.starts, seed=args.seed)
        comparison = reaching.compare_controllers(setup, starts=starts, dt=args.dt,
                                                  duration=args.duration)
        rows = [(f"lookahead smooth (L={comparison.lookahead_law.potential.length_scale})",
                 comparison.lookahead),
                (f"PD kp={comparison.pd_law.kp:.1f} kd={comparison.pd_law.kd:.1f}",
                 comparison.pd)]
        variants = {}
        if not args.no_variants:
            h = comparison.lookahead_law.h
            for label, potential in (("lookahead |x|", la.Distance(eps=1e-4)),
                                     (f"lookahead |x|+{h / 4:g}|xd|",
                                      la.DistanceSpeed(gamma=h / 4, eps=1e-4))):
                law = la.LookaheadLaw(potential, h=h, lam=comparison.lookahead_law.lam)
                variants[label] = [reaching.simulate_reaching(setup, law, q, v, args.dt, args.duration)
                                   for q, v in starts]
                rows.append((label + " *", variants[label]))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    law = comparison.lookahead_law
    text = (
        f"{len(starts)} starts (seed {args.seed}), dt {args.dt} s, {args.duration} s each; "
        f"lookahead h={law.h} s, lam={law.lam}; PD peak-matched, critically damped\n"
        + table(rows)
        + ("\n* not peak-matched, for reference" if variants else "")
    )
    win = winners(comparison)
    text += "\nwinner (mean / worst): " + ", ".join(
        f"{f}: {w['mean']}/{w['worst']}" for f, w in win.items())
    if not args.quiet:
        print(text)
    if args.json:
        doc = {
            "settings": {"starts": len(starts), "seed": args.seed, "dt": args.dt,
                         "duration": args.duration, "h": law.h, "lam": law.lam,
                         "length_scale": law.potential.length_scale,
                         "kp": comparison.pd_law.kp, "kd": comparison.pd_law.kd,
                         "p_goal": setup.p_goal.tolist(), "frame": setup.frame},
            "lookahead": [{k: _finite(v) for k, v in dataclasses.asdict(r.metrics).items()}
                          for r in comparison.lookahead],
            "pd": [{k: _finite(v) for k, v in dataclasses.asdict(r.metrics).items()}
                   for r in comparison.pd],
            "variants": {k: [{f: _finite(v) for f, v in dataclasses.asdict(r.metrics).items()}
                             for r in runs] for k, runs in variants.items()},
            "summary": {k: {f: {s: _finite(v) for s, v in d.items()} for f, d in m.items()}
                        for k, m in comparison.summary().items()},
            "winners": win,
        }
        atomic_write_text(args.json, json.dumps(doc, indent=2))
    if args.html or args.pd_html:
        written = write_html(args.html and pathlib.Path(args.html), args.pd_html and pathlib.Path(args.pd_html),
                             setup, comparison, text)
        log.info("wrote %s", ", ".join(map(str, written)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
