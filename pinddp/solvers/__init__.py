"""Solvers: DDP (Gauss-Newton or second order) and FDDP, around one shared backward pass."""
from .base import STATUSES, ShootingSolver, SolverOptions, SolverResult
from .ddp import DDP
from .fddp import FDDP

SOLVERS = {"ddp": DDP, "fddp": FDDP}

__all__ = ["DDP", "FDDP", "SOLVERS", "STATUSES", "ShootingSolver", "SolverOptions", "SolverResult"]
