"""A static figure of a solve (`pinddp solve --plot FILE.png`): joint positions, velocities
and torques against their URDF limits, one row per joint, and the convergence.

Matplotlib is optional (the `plot` extra). The figure is a bare `matplotlib.figure.Figure`
drawn by the Agg canvas: no pyplot, no display, no global backend change.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..errors import InputError

try:  # the optional `plot` extra
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator
except ImportError:  # pragma: no cover - exercised only without matplotlib
    FigureCanvasAgg = Figure = MaxNLocator = None

__all__ = ["HAVE_MATPLOTLIB", "plot_solution", "figure_size_px"]

HAVE_MATPLOTLIB = Figure is not None

WIDTH_IN, ROW_IN, GAP_IN, CONVERGENCE_IN, HEADER_IN, DPI = 13.0, 1.25, 0.3, 3.4, 0.45, 100
_NO_LIMIT = 1e9  # Pinocchio marks a missing limit with +-max float (or 0 for efforts)
_LIMIT_STYLE = dict(color="0.35", linestyle="--", linewidth=1.0)
_EXCESS_STYLE = dict(color="#d62728", alpha=0.45, linewidth=0)


def figure_size_px(nrows: int) -> tuple[int, int]:
    """(width, height) in pixels of the figure for `nrows` joint rows (max(nq, nv))."""
    return (round(WIDTH_IN * DPI), round((ROW_IN * nrows + GAP_IN + CONVERGENCE_IN + HEADER_IN) * DPI))


def plot_solution(problem_or_task, result, path=None, title: str | None = None):
    """One figure of a solved trajectory; returns the matplotlib Figure (saved to `path`
    as PNG/SVG/PDF by its suffix when given).

    problem_or_task: a pinddp.tasks.Task or a ShootingProblem on a StateMultibody;
    result: anything with xs (T+1, nx), us (T, nu) and history (the per-iteration records,
    docs/design.md section 0): a TaskResult or a SolverResult. Columns: positions q [rad, m]
    (nq), velocities v [rad/s, m/s] (nv), torques [N m] (nv: S u under forward dynamics,
    RNEA(q, v, u) under inverse dynamics), each with its limits dashed and the excess shaded
    red; below, cost and stop measure per iteration (log scales), AL rounds marked.
    Size: figure_size_px(max(nq, nv)) at 100 dpi.
    """
    if not HAVE_MATPLOTLIB:
        raise InputError("plot_solution needs matplotlib: pip install pinddp[plot]")
    problem = problem_or_task.build_problem() if hasattr(problem_or_task, "build_problem") else problem_or_task
    model = problem.state.model
    xs, us = np.asarray(result.xs, dtype=float), np.asarray(result.us, dtype=float)
    if xs.ndim != 2 or xs.shape[1] != model.nq + model.nv or us.ndim != 2 or len(us) != len(xs) - 1:
        raise InputError(f"plot_solution: xs {xs.shape} / us {us.shape} do not fit the robot "
                         f"(nx = {model.nq + model.nv}, xs (T+1, nx), us (T, nu))")
    dt = float(problem.running_models[0].dt) if problem.running_models else 1.0
    rows = max(model.nq, model.nv)
    width, height = figure_size_px(rows)
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    # a spacer row keeps the last time axis label clear of the convergence title
    grid = fig.add_gridspec(rows + 2, 3, height_ratios=[ROW_IN] * rows + [GAP_IN, CONVERGENCE_IN],
                            left=0.1, right=0.98, top=1 - (HEADER_IN + 0.3) / (height / DPI), bottom=0.5 / (height / DPI),
                            hspace=0.45, wspace=0.25)
    q_names, v_names = _coordinate_names(model)
    nq = model.nq
    tau = _torques(problem, xs, us)
    tau = np.vstack([tau, tau[-1:]])  # the last control holds until the last knot (a step plot)
    t_x, t_u = dt * np.arange(len(xs)), dt * np.arange(len(tau))
    columns = (
        ("position [rad, m]", t_x, xs[:, :nq], model.lowerPositionLimit, model.upperPositionLimit, q_names),
        ("velocity [rad/s, m/s]", t_x, xs[:, nq:], -model.velocityLimit, model.velocityLimit, v_names),
        (_torque_title(problem), t_u, tau, -model.effortLimit, model.effortLimit, v_names),
    )
    for c, (label, t, values, lower, upper, names) in enumerate(columns):
        column_axes = None  # the column's first panel: the others share its time axis
        for i in range(values.shape[1]):
            # one time axis per column, labelled at its foot (tick labels are most of the drawing time)
            ax = fig.add_subplot(grid[i, c], sharex=column_axes)
            column_axes = column_axes or ax
            ax.tick_params(labelbottom=i == values.shape[1] - 1)
            _joint_panel(ax, t, values[:, i], float(lower[i]), float(upper[i]), step=c == 2)
            if c == 0 or model.nq != model.nv:  # one label per row when the columns align
                ax.set_ylabel(names[i], fontsize=7)
            if i == 0:
                ax.set_title(label, fontsize=10)
            if i == values.shape[1] - 1:
                ax.set_xlabel("time [s]", fontsize=8)
    header_y = 1 - 0.12 / (height / DPI)
    fig.text(0.99, header_y, "dashed: limits (URDF); red: beyond them", ha="right", va="top", fontsize=8,
             color="0.3")
    if title:
        fig.text(0.01, header_y, title, ha="left", va="top", fontsize=11)
    _convergence_panel(fig.add_subplot(grid[rows + 1, :]), list(getattr(result, "history", []) or []))
    if path is not None:
        fig.savefig(path, dpi=DPI)
    return fig


def _coordinate_names(model: pin.Model) -> tuple[list[str], list[str]]:
    """Labels of the nq configuration and nv velocity coordinates (joint name, [k] when a
    joint has several)."""
    q_names, v_names = [""] * model.nq, [""] * model.nv
    for jid in range(1, model.njoints):
        joint, name = model.joints[jid], model.names[jid]
        for names, start, size in ((q_names, joint.idx_q, joint.nq), (v_names, joint.idx_v, joint.nv)):
            for k in range(size):
                names[start + k] = name if size == 1 else f"{name}[{k}]"
    return q_names, v_names


def _torque_title(problem) -> str:
    kind = problem.running_models[0].dynamics.kind if problem.running_models else "forward"
    return "torque RNEA(q, v, u) [N m]" if kind == "inverse" else "torque [N m]"


def _torques(problem, xs, us) -> np.ndarray:
    """(T, nv) joint torques per knot: RNEA(q, v, u) under inverse dynamics, S u under
    dynamics with an actuation (forward, contact), NaN (not drawn) at impulse knots."""
    model = problem.state.model
    tau = np.full((len(us), model.nv), np.nan)
    data, nq = model.createData(), model.nq
    for t, action in enumerate(problem.running_models):
        dynamics = action.dynamics
        if dynamics.kind == "inverse":
            tau[t] = pin.rnea(model, data, xs[t, :nq], xs[t, nq:], us[t])
        elif getattr(dynamics, "actuation", None) is not None:
            tau[t] = dynamics.actuation.S @ us[t]
    return tau


def _limit(value: float, zero_is_none: bool) -> float | None:
    """The limit to draw, or None: +-max float marks a missing limit, and so does an effort of 0."""
    if not math.isfinite(value) or abs(value) >= _NO_LIMIT or (zero_is_none and value == 0):
        return None
    return value


def _joint_panel(ax, t, y, lower: float, upper: float, step: bool) -> None:
    """One coordinate against time, its limits dashed, the part beyond them shaded red;
    step: piecewise-constant torques (whose 0 limit means none)."""
    draw = ax.step if step else ax.plot
    kwargs = {"where": "post"} if step else {}
    draw(t, y, color="#1f77b4", linewidth=1.4, **kwargs)
    lo, hi = _limit(lower, zero_is_none=step), _limit(upper, zero_is_none=step)
    for bound, beyond in ((hi, y > (hi if hi is not None else np.inf)), (lo, y < (lo if lo is not None else -np.inf))):
        if bound is None:
            continue
        ax.axhline(bound, **_LIMIT_STYLE)
        if beyond.any():
            ax.fill_between(t, y, bound, where=beyond, interpolate=not step, **_EXCESS_STYLE)
    finite = [b for b in (lo, hi) if b is not None]
    shown = finite + [float(v) for v in (np.nanmin(y), np.nanmax(y))] if np.isfinite(y).any() else finite
    if finite:  # show the limits, and the excess in full (NaN: impulse knots, not drawn)
        span = max(max(shown) - min(shown), 1e-9)
        ax.set_ylim(min(shown) - 0.05 * span, max(shown) + 0.05 * span)
    ax.tick_params(labelsize=7)
    ax.yaxis.set_major_locator(MaxNLocator(4))
    if len(t):
        ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1)


def _convergence_panel(ax, history: list) -> None:
    """Cost and stop measure per iteration (log scales); AL round boundaries dotted."""
    it = np.arange(1, len(history) + 1)
    for key, color, label in (("cost", "#1f77b4", "cost"), ("stop", "#ff7f0e", "stop measure"),
                              ("max_violation", "#2ca02c", "max violation")):
        values = np.array([float(r.get(key, np.nan)) for r in history], dtype=float)
        shown = np.where(np.isfinite(values) & (values > 0), values, np.nan)
        if np.isfinite(shown).any():
            ax.plot(it, shown, color=color, marker="o", markersize=2.5, linewidth=1.3, label=label)
    rounds = [r.get("al_round") for r in history]
    for i in range(1, len(rounds)):
        if rounds[i] is not None and rounds[i] != rounds[i - 1]:
            ax.axvline(i + 0.5, color="0.5", linestyle=":", linewidth=1.0)
    if any(r is not None for r in rounds):
        ax.plot([], [], color="0.5", linestyle=":", label="AL round")
    if any(len(line.get_xdata()) for line in ax.get_lines()):
        ax.set_yscale("log")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("iteration (over all AL rounds)", fontsize=8)
    ax.set_title("convergence", fontsize=10)
    ax.tick_params(labelsize=7)
