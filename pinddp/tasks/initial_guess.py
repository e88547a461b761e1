"""Initial guesses of a solve ([solver] initial_guess, docs/design.md section 2).

- "static": the problem's default guess, xs = [x0] * (T+1), us = the quasi-static controls
  (Crocoddyl's; docs/design.md section 1).
- "ik": a kinematic warm start. Inverse kinematics (pinddp.multibody.ik.solve_ik, inside the
  joint limits, from x0's configuration) toward the terminal knot's frame targets (its
  frame_placement / frame_translation costs and terminal_frame_* equality constraints);
  xs goes from x0 to (q_ik, 0) on a minimum-jerk profile (pinddp.multibody.ik.reach_states),
  us[t] = the quasi-static controls of knot t's dynamics at xs[t] (the gravity torques).
- "multistart": solves from both, each with the whole iteration budget, and keeps the
  cheapest converged result (none converged: the cheapest; a solve interrupted by Ctrl-C
  ends the multistart with it).

    result, winner = solve_with_guess(solver, problem, "multistart")   # winner: "static" | "ik"
"""
from __future__ import annotations

import numpy as np

from ..core.problem import ShootingProblem
from ..errors import TaskError
from ..multibody.ik import FrameTarget, reach_states, solve_ik
from ..multibody.residuals import FramePlacementResidual, FrameTranslationResidual

__all__ = ["GUESSES", "frame_targets", "ik_guess", "solve_with_guess"]

GUESSES = ("static", "ik", "multistart")


def _target(residual, weight: float) -> FrameTarget | None:
    if isinstance(residual, FramePlacementResidual):
        return FrameTarget(residual.frame_id, residual.translation, residual.rotation, weight)
    if isinstance(residual, FrameTranslationResidual):
        return FrameTarget(residual.frame_id, residual.translation, None, weight)
    return None


def frame_targets(problem: ShootingProblem) -> list[FrameTarget]:
    """The terminal knot's frame targets: its active frame placement / translation costs of
    weight > 0 (scaled by sqrt(weight / the largest such weight)) and its equality
    constraints on such residuals (scale 1)."""
    term = problem.terminal_model
    costs = [t for t in term.costs.terms.values() if t.active and t.weight > 0]
    top = max((t.weight for t in costs if _target(t.residual, 1.0)), default=1.0)
    out = [_target(t.residual, float(np.sqrt(t.weight / top))) for t in costs]
    out += [_target(c.residual, 1.0) for c in term.constraints
            if getattr(c, "equality", False) and hasattr(c, "residual")]
    return [t for t in out if t is not None]


def ik_guess(problem: ShootingProblem, targets=None):
    """(xs (T+1, nx), us (T, nu), IKResult): the "ik" warm start (module docstring)."""
    targets = frame_targets(problem) if targets is None else list(targets)
    if not targets:
        raise TaskError("initial_guess = \"ik\" needs a frame target at the terminal knot (a frame_placement "
                        "or frame_translation cost with terminal_weight > 0, or a terminal_frame_* constraint); "
                        "the task has none: use initial_guess = \"static\"")
    model = problem.state.model
    x0 = problem.x0
    ik = solve_ik(model, targets, x0[: model.nq])
    xs = reach_states(model, x0, ik.q, [m.dt for m in problem.running_models])
    us = np.empty((problem.T, problem.nu))
    for t, m in enumerate(problem.running_models):
        us[t] = m.dynamics.quasi_static(xs[t])
    return xs, us, ik


def solve_with_guess(solver, problem: ShootingProblem, guess: str = "static"):
    """(result, the guess it came from) of solver.solve() from `guess` (GUESSES)."""
    if guess not in GUESSES:
        raise TaskError(f"unknown initial guess {guess!r}; allowed: {', '.join(GUESSES)}")
    if guess == "static":
        return solver.solve(), "static"
    xs, us, _ = ik_guess(problem)
    if guess == "ik":
        return solver.solve(xs, us), "ik"
    first = solver.solve()
    if first.status == "interrupted":
        return first, "static"
    second = solver.solve(xs, us)
    if second.status == "interrupted":
        return second, "ik"
    # the cheapest converged; a tie or none converged: the cheapest, static first
    ranked = sorted([(not first.converged, first.cost, 0, first, "static"),
                     (not second.converged, second.cost, 1, second, "ik")], key=lambda r: r[:3])
    return ranked[0][3], ranked[0][4]
