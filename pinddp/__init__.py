"""pinddp: trajectory optimization for real robots.

DDP/FDDP (and an Augmented Lagrangian outer loop for hard constraints) in Python on top
of Pinocchio's analytic dynamics derivatives. Conventions follow Crocoddyl's (see
docs/design.md): x = (q, v), running cost dt * sum w a(r) (a = |r|^2/2 unless another
activation is given), symplectic Euler or RK4.
"""
from .core.action import ActionData, ActionModel
from .core.activations import (Activation, ActivationData, Quadratic, QuadraticBarrier,
                               WeightedQuadratic, WeightedQuadraticBarrier)
from .core.costs import CostSum, CostTerm
from .multibody.dynamics import Actuation, ForwardDynamics, InverseDynamics
from .multibody.effort import ActuationResidual, JointEffortResidual
from .errors import (FrameNotFound, InputError, JointNotFound, PinddpError, RobotNotFound,
                     SolverError, TaskError)
from .core.integrators import RK4, Euler
from .core.problem import ProblemData, ShootingProblem
from .core.user_residual import PythonResidual
from .multibody.residuals import (ControlGravityResidual, ControlResidual, FramePlacementResidual,
                        FrameRotationResidual, FrameTranslationResidual, FrameVelocityResidual,
                        StateResidual)
from .multibody.robots import Robot, load_robot
from .tasks.catalogue import bundled_tasks
from .solvers import DDP, FDDP, SOLVERS, CallbackLogger, CallbackVerbose, SolverOptions, SolverResult
from .multibody.state import StateMultibody
from .tasks.loader import Task, TaskResult, load_task, solve_task
from .tasks.results import SavedResult, load_result, save_result

__version__ = "0.1.0"

__all__ = [
    "ActionData", "ActionModel", "Activation", "ActivationData", "Actuation", "ActuationResidual",
    "CallbackLogger", "CallbackVerbose",
    "ControlGravityResidual", "ControlResidual", "CostSum", "CostTerm", "DDP", "Euler", "FDDP",
    "ForwardDynamics", "FrameNotFound", "FramePlacementResidual", "FrameRotationResidual",
    "FrameTranslationResidual", "FrameVelocityResidual", "InputError", "InverseDynamics",
    "JointEffortResidual", "JointNotFound", "PinddpError", "ProblemData", "PythonResidual", "Quadratic",
    "QuadraticBarrier", "RK4",
    "Robot", "RobotNotFound", "SOLVERS", "ShootingProblem", "SolverError", "SolverOptions",
    "SolverResult", "StateMultibody", "StateResidual", "Task", "TaskError", "TaskResult",
    "WeightedQuadratic", "WeightedQuadraticBarrier", "bundled_tasks", "load_robot", "load_task",
    "solve_task", "SavedResult", "load_result", "save_result", "__version__",
]
