"""IK solvers. Every one returns an :class:`~optik.solvers.result.IKResult`.

Methods are registered by name (:mod:`.registry`); importing this package registers the
built-in ones, one module each.
"""

from . import closed_form, dls, fast, hybrid, newton, nlp, qp, transpose
from .api import method_options, solve, solve_all
from .fast import BatchResult, solve_batch
from .iterative import COMMON_OPTIONS, Context, Stepper, iterative_method
from .options import Option, OptionSpec
from .registry import Method, get, method_names, register, unregister
from .result import History, IKResult, Status

__all__ = [
    "COMMON_OPTIONS", "BatchResult", "Context", "History", "IKResult", "Method", "Option",
    "OptionSpec", "Status", "Stepper", "closed_form", "dls", "fast", "get", "hybrid",
    "iterative_method", "method_names", "method_options", "newton", "nlp", "qp", "register",
    "solve", "solve_all", "solve_batch", "transpose", "unregister",
]
