"""`QPSolver`: a backend built once, called every control step, answers checked here.

Two entry points: :meth:`QPSolver.solve` takes a validated :class:`QPProblem`;
:meth:`QPSolver.solve_arrays` is the hot path for a caller (DiffIK) that already holds finite
float arrays of the right shapes and skips every check of the inputs.
"""

from __future__ import annotations

import time as _time
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import InvalidInputError
from .backends import Backend, RawResult, default_backend, make_backend
from .problem import QPProblem, QPSolution, violations

__all__ = ["QPSolver", "solve_qp"]

_Array = NDArray[np.float64]
_perf = _time.perf_counter


class QPSolver:
    """A QP backend held for repeated solves (build once, call every control step).

    Args:
        backend: A name from :func:`~optik.qp.available_backends` (``"daqp"``, ``"proxqp"``,
            ``"osqp"``, ...), ``"qpsolvers:NAME"`` to force the qpsolvers route, or None for
            :func:`~optik.qp.default_backend`.
        options: The backend's own options (a mapping; e.g. ``{"eps_abs": 1e-9}`` for ProxQP,
            ``{"iter_limit": 100}`` for DAQP). Unknown names raise here.
        native: Use the native path of daqp / proxqp / quadprog (False: through qpsolvers).
        tol: Tolerance of the independent constraint check and of the active sets [units of
            x and of the constraint right-hand sides].

    Raises:
        SolverNotFoundError: Unknown or missing backend (the message lists the installed ones
            and how to install a known missing one).
        InvalidOptionError: ``options`` is not a mapping or names an option the backend lacks.

    Example:
        >>> s = QPSolver("daqp")
        >>> sol = s.solve(QPProblem(np.eye(2), np.array([1.0, -1.0]), lb=np.zeros(2),
        ...                         ub=np.ones(2)))
        >>> sol.status, sol.x
        ('optimal', array([0., 1.]))
    """

    def __init__(self, backend: str | None = None, *, options: Mapping[str, Any] | None = None,
                 native: bool = True, tol: float = 1e-6) -> None:
        if not (isinstance(tol, (int, float)) and tol >= 0):
            raise InvalidInputError(f"tol must be a number >= 0, got {tol!r}")
        self.backend: Backend = make_backend(backend if backend is not None
                                             else default_backend(), options, native=native)
        self.name = self.backend.name
        self.tol = float(tol)
        self._exact = self.backend.exact

    def __repr__(self) -> str:
        return f"QPSolver({self.name!r}, options={self.backend.options!r})"

    def solve(self, problem: QPProblem, *, warm_start: ArrayLike | None = None) -> QPSolution:
        """Solve ``problem``; the answer's constraints are re-checked within ``self.tol``.

        Args:
            problem: The QP.
            warm_start: (n,) an initial primal guess, or None (backends that keep their own
                state, like ProxQP, warm-start from their previous result anyway).

        Returns:
            The solution: ``found=True`` with status ``"optimal"`` or ``"inaccurate"`` (the
            check failed), else ``"infeasible"``, ``"unbounded"``, ``"max_iter"``,
            ``"nonconvex"`` or ``"numerical_error"`` with a finite best-effort ``x`` and the
            evidence in ``message`` and ``violated_*``. Never raises on a failed solve.

        Raises:
            ShapeError, NonFiniteError: A malformed ``warm_start``.
        """
        if not isinstance(problem, QPProblem):
            raise InvalidInputError(f"problem must be a QPProblem, got {type(problem).__name__}")
        x0 = None
        if warm_start is not None:
            from .._validate import as_array

            x0 = as_array(warm_start, (problem.n,), "warm_start")
        return self._run(problem.H, problem.c, problem.lb, problem.ub, problem.G, problem.h,
                         problem.A, problem.b, x0, True)

    def solve_arrays(self, H: _Array, c: _Array, lb: _Array | None = None,
                     ub: _Array | None = None, G: _Array | None = None, h: _Array | None = None,
                     A: _Array | None = None, b: _Array | None = None, *,
                     warm_start: _Array | None = None, verify: bool = True) -> QPSolution:
        """The hot path: no validation of the inputs at all.

        The caller guarantees finite float64 arrays of consistent shapes (H (n, n), c (n,),
        lb/ub (n,) with ±inf allowed, G (m, n) with h (m,), A (p, n) with b (p,)); anything else
        is undefined behaviour of the backend. Use :meth:`solve` for untrusted input.

        Args:
            H: (n, n) cost matrix.
            c: (n,) cost vector.
            lb: (n,) lower bounds or None.
            ub: (n,) upper bounds or None.
            G: (m, n) inequality matrix or None.
            h: (m,) inequality right-hand side (with G).
            A: (p, n) equality matrix or None.
            b: (p,) equality right-hand side (with A).
            warm_start: (n,) initial primal guess or None.
            verify: Re-check the constraints (and, for the approximate backends, the KKT
                conditions from their multipliers: the exact active-set ones meet them by
                construction when they report an optimum) and downgrade ``"optimal"`` to
                ``"inaccurate"`` on failure; for the approximate backends crossed bounds
                ``lb > ub`` give ``"infeasible"`` without calling the backend. False trusts
                the backend's status (sound for the exact active-set backends daqp and
                quadprog, whose ``primal_tol`` is 1e-6);
                the residual properties of the answer still compute lazily on access. With
                False, crossed bounds go to the backend as they are (ProxQP then iterates to
                its limit: tens of ms).

        Returns:
            As :meth:`solve`.
        """
        return self._run(H, c, lb, ub, G, h, A, b, warm_start, verify)

    def _run(self, H: _Array, c: _Array, lb: _Array | None, ub: _Array | None,
             G: _Array | None, h: _Array | None, A: _Array | None, b: _Array | None,
             x0: _Array | None, verify: bool) -> QPSolution:
        if verify and not self._exact and lb is not None and ub is not None \
                and (lb > ub).any():
            # crossed bounds: infeasible by inspection (first-order solvers would iterate
            # to their limit before saying so; the active-set ones say so at once)
            return self._failed(None, "infeasible", 0, 0.0, "", H, c, lb, ub, G, h, A, b)
        t0 = _perf()
        raw: RawResult = self.backend.solve(H, c, lb, ub, G, h, A, b, x0)
        dt = _perf() - t0
        x, status, z_box, z, y, its, msg = raw
        if status == "optimal" and x is not None:
            sol = QPSolution(x, status, True, self.name, z_box, z, y, its, dt, self.tol, msg,
                             H, c, lb, ub, G, h, A, b)
            if verify:
                if not sol.check():
                    sol.status = "inaccurate"
                    sol.message = (
                        f"the backend reports an optimum but it violates the constraints by "
                        f"{sol.primal_residual:.3g} > tol {self.tol:g} (bounds "
                        f"{sol.bound_violation:.3g}, inequalities "
                        f"{sol.inequality_violation:.3g}, equalities "
                        f"{sol.equality_violation:.3g})")
                elif not self._exact and sol.check_optimality() is False:
                    sol.status = "inaccurate"
                    sol.message = (
                        f"the backend reports an optimum; x is feasible but its multipliers "
                        f"miss the KKT conditions (stationarity {sol.stationarity:.3g}, "
                        f"complementarity {sol.complementarity:.3g}, tol {self.tol:g} scaled)")
            return sol
        return self._failed(x, status, its, dt, msg, H, c, lb, ub, G, h, A, b)

    def _failed(self, x: Any, status: str, its: int, dt: float, msg: str, H: _Array, c: _Array,
                lb: _Array | None, ub: _Array | None, G: _Array | None, h: _Array | None,
                A: _Array | None, b: _Array | None) -> QPSolution:
        """A failed solve as a result: finite best-effort x, a status, the evidence."""
        n = c.shape[0]
        xb = np.zeros(n)
        if x is not None:  # the backend's iterate, if finite and no worse than zeros
            xa = np.asarray(x, dtype=float)
            if xa.shape == (n,) and np.isfinite(xa).all() and \
                    max(violations(xa, lb, ub, G, h, A, b)) <= \
                    max(violations(xb, lb, ub, G, h, A, b)):
                xb = xa.copy()
        crossed = np.zeros(0, dtype=np.intp)
        if lb is not None and ub is not None:
            crossed = np.flatnonzero(lb > ub)
        if lb is not None or ub is not None:  # a best effort inside the box where there is one
            lo = lb if lb is not None else -np.inf
            up = ub if ub is not None else np.inf
            ok = lo <= up
            xb = np.where(ok, np.minimum(np.maximum(xb, lo), up), xb)
        if not status:  # the backend did not say why: test feasibility independently
            status = _feasibility_status(n, lb, ub, G, h, A, b)
            msg += (" (no reason given; an independent DAQP test finds the constraints "
                    + ("infeasible)" if status == "infeasible" else "feasible)"))
        if crossed.size:
            status = "infeasible"
            msg = (msg + "; " if msg else "") + f"lb > ub at indices {crossed.tolist()}"
        sol = QPSolution(xb, status, False, self.name, None, None, None, its, dt, self.tol, "",
                         H, c, lb, ub, G, h, A, b)
        vb, vi, ve = violations(xb, lb, ub, G, h, A, b)
        sol.message = (f"{msg or status}; at the best-effort x: bound violation {vb:.3g} "
                       f"(indices {sol.violated_bounds.tolist()}), inequality violation "
                       f"{vi:.3g} (rows {sol.violated_inequalities.tolist()}), equality "
                       f"violation {ve:.3g} (rows {sol.violated_equalities.tolist()})")
        return sol


def _feasibility_status(n: int, lb: _Array | None, ub: _Array | None, G: _Array | None,
                        h: _Array | None, A: _Array | None, b: _Array | None) -> str:
    """"infeasible" if DAQP finds the constraint set empty, else "numerical_error"."""
    try:
        from .backends import DaqpBackend

        raw = DaqpBackend().solve(np.eye(n), np.zeros(n), lb, ub, G, h, A, b, None)
    except ImportError:
        return "numerical_error"
    return "infeasible" if raw[1] == "infeasible" else "numerical_error"


def solve_qp(problem: QPProblem, backend: str | None = None, *,
             options: Mapping[str, Any] | None = None, tol: float = 1e-6) -> QPSolution:
    """One-off solve: ``QPSolver(backend, options=options, tol=tol).solve(problem)``.

    Build a :class:`QPSolver` once instead when solving many QPs.
    """
    return QPSolver(backend, options=options, tol=tol).solve(problem)
