"""FDDP: multiple-shooting DDP whose iterates may carry dynamics gaps (Mastalli et al. 2020).

The backward pass sees the gaps (V' = Vx' + Vxx' f), the forward pass closes a fraction
alpha of each gap, and the expected improvement has the gap terms; a full step (alpha = 1)
closes every gap, after which FDDP behaves as DDP. It accepts any warm start, feasible
or not. Everything else is the shared loop of `base.ShootingSolver`.
"""
from __future__ import annotations

from .base import ShootingSolver

__all__ = ["FDDP"]


class FDDP(ShootingSolver):
    """Feasibility-driven DDP. `FDDP(problem, max_iter=..., th_stop=...).solve(xs, us)`."""

    name = "fddp"
    gaps = True
