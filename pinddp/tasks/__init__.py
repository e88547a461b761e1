"""Task files: the TOML schema, the loader that builds a problem and a solver, the catalogue,
and results saved with their task (results)."""
from .loader import Task, TaskResult, load_task, solve_task
from .results import SavedResult, load_result, save_result

__all__ = ["SavedResult", "Task", "TaskResult", "load_result", "load_task", "save_result", "solve_task"]
