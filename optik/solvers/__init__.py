"""IK solvers. Every one returns an :class:`~optik.solvers.result.IKResult`."""

from .api import METHODS, method_options, solve, solve_all
from .result import History, IKResult, Status
from .task import ERRORS, TASKS, Task, make_task

__all__ = ["ERRORS", "METHODS", "TASKS", "History", "IKResult", "Status", "Task", "make_task",
           "method_options", "solve", "solve_all"]
