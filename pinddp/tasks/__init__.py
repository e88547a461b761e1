"""Task files: the TOML schema, the loader that builds a problem and a solver, the catalogue."""
from .loader import Task, TaskResult, load_task, solve_task

__all__ = ["Task", "TaskResult", "load_task", "solve_task"]
