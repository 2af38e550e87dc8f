"""The QP layer: one place that talks to QP solvers; everything above it sees numpy.

>>> import numpy as np
>>> from optik.qp import QPProblem, QPSolver
>>> solver = QPSolver("daqp")                      # built once
>>> sol = solver.solve(QPProblem(np.eye(2), np.array([1.0, -1.0]),
...                              lb=np.zeros(2), ub=np.ones(2)))
>>> sol.found, sol.status, sol.x.tolist()
(True, 'optimal', [0.0, 1.0])

``QPSolver.solve_arrays(H, c, lb, ub, G, h, A, b)`` is the unchecked hot path for a control
loop. See :mod:`optik.qp.backends` for the backends and :mod:`optik.qp.problem` for the data.
"""

from .backends import INSTALL_HINTS, available_backends, default_backend, make_backend
from .problem import STATUSES, QPProblem, QPSolution, violations
from .solver import QPSolver, solve_qp

__all__ = [
    "INSTALL_HINTS",
    "STATUSES",
    "QPProblem",
    "QPSolution",
    "QPSolver",
    "available_backends",
    "default_backend",
    "make_backend",
    "solve_qp",
    "violations",
]
