"""Solvers: DDP (Gauss-Newton or second order) and FDDP around one shared backward pass, and
the Augmented Lagrangian for constrained problems around either; all return a SolverResult.

SOLVERS maps a name to a solver class called as `SOLVERS[name](problem, options, callbacks, **kw)`
(MPC and the task loader build their solvers through it)."""
from .al import ALOptions, AugmentedLagrangian
from .base import ShootingSolver, SolverOptions
from .callbacks import CallbackLogger, CallbackVerbose
from .ddp import DDP
from .fddp import FDDP
from .result import STATUSES, SolverResult

SOLVERS = {"ddp": DDP, "fddp": FDDP, "al": AugmentedLagrangian}

__all__ = ["ALOptions", "AugmentedLagrangian", "CallbackLogger", "CallbackVerbose", "DDP", "FDDP", "SOLVERS",
           "STATUSES", "ShootingSolver", "SolverOptions", "SolverResult"]
