r"""The QP as data, and its solution checked independently of the backend that made it.

The problem is

.. math::

    \min_x \tfrac12 x^\top H x + c^\top x \quad\text{s.t.}\quad
    l_b \le x \le u_b,\; G x \le h,\; A x = b,

with every constraint block optional and infinite bounds allowed (a side that is ``±inf`` is
absent). :class:`QPSolution` re-evaluates the constraints at its ``x`` itself (it never takes a
backend's word for feasibility): approximate solvers (OSQP, ProxQP at default tolerances) miss
them by 1e-4..1e-3 and :meth:`QPSolution.check` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import InvalidInputError, NonFiniteError, ShapeError

__all__ = ["STATUSES", "QPProblem", "QPSolution", "violations"]

#: Every value :attr:`QPSolution.status` takes. ``found`` is true for the first two only.
STATUSES = (
    "optimal",  # the backend solved it and the independent check passed
    "inaccurate",  # the backend says solved but a constraint is violated by more than tol
    "infeasible",  # no x satisfies the constraints (primal infeasible)
    "unbounded",  # the cost is unbounded below on the feasible set (dual infeasible)
    "max_iter",  # iteration or time limit reached
    "nonconvex",  # H is not positive (semi)definite as the backend needs
    "numerical_error",  # anything else the backend reports (cycling, factorization, ...)
)

_Array = NDArray[np.float64]


def _matrix(a: ArrayLike, name: str, rows: int | None, cols: int) -> _Array:
    try:
        m = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a numeric matrix ({exc})") from exc
    if m.ndim == 1 and cols > 0 and m.shape[0] == cols and rows is None:
        m = m.reshape(1, cols)  # one constraint given as a row
    if m.ndim != 2 or m.shape[1] != cols or (rows is not None and m.shape[0] != rows):
        raise ShapeError(name, f"({'m' if rows is None else rows}, {cols})", m.shape)
    if not np.isfinite(m).all():
        raise NonFiniteError(name, np.flatnonzero(~np.isfinite(m)).tolist())
    return m


def _vector(a: ArrayLike, name: str, size: int, *, allow: str = "") -> _Array:
    """A (size,) float vector; ``allow`` is "" (finite), "+inf", "-inf" or "inf" (both)."""
    try:
        v = np.asarray(a, dtype=float).reshape(-1) if np.ndim(a) == 0 and size == 1 \
            else np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a numeric vector ({exc})") from exc
    if v.shape != (size,):
        raise ShapeError(name, f"({size},)", v.shape)
    bad = np.isnan(v)
    if allow in ("", "-inf"):
        bad |= v == np.inf
    if allow in ("", "+inf"):
        bad |= v == -np.inf
    if bad.any():
        raise NonFiniteError(name, np.flatnonzero(bad).tolist())
    return v


@dataclass(frozen=True, eq=False)
class QPProblem:
    r"""A convex QP :math:`\min \tfrac12 x^\top H x + c^\top x` s.t. bounds, Gx <= h, Ax = b.

    Every input is validated once here (shapes, finiteness); the backends then trust it.

    Args:
        H: (n, n) cost matrix, finite (symmetric positive semidefinite is the backends'
            requirement; an indefinite H gives ``status="nonconvex"`` or an approximate answer,
            depending on the backend).
        c: (n,) cost vector, finite.
        lb: (n,) lower bounds, ``-inf`` allowed (no bound), or None.
        ub: (n,) upper bounds, ``+inf`` allowed, or None.
        G: (m, n) inequality matrix, finite, or None (a (n,) vector is one row).
        h: (m,) inequality right-hand side, ``+inf`` allowed (an absent row); required with G.
        A: (p, n) equality matrix, finite, or None.
        b: (p,) equality right-hand side, finite; required with A.

    Raises:
        ShapeError: An array of the wrong shape.
        NonFiniteError: NaN anywhere, or an infinity where it has no meaning (H, c, G, A, b,
            ``lb = +inf``, ``ub = -inf``, ``h = -inf``).
        InvalidInputError: G without h (or A without b), or non-numeric input.
    """

    H: _Array
    c: _Array
    lb: _Array | None = None
    ub: _Array | None = None
    G: _Array | None = None
    h: _Array | None = None
    A: _Array | None = None
    b: _Array | None = None

    def __post_init__(self) -> None:
        try:
            c = np.asarray(self.c, dtype=float) if self.c is not None else None
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"c must be a numeric vector ({exc})") from exc
        if c is None or c.ndim != 1:
            raise ShapeError("c", "(n,)", () if c is None else c.shape)
        n = c.shape[0]
        put = object.__setattr__
        put(self, "H", _matrix(self.H, "H", n, n))
        put(self, "c", _vector(c, "c", n))
        if self.lb is not None:
            put(self, "lb", _vector(self.lb, "lb", n, allow="-inf"))
        if self.ub is not None:
            put(self, "ub", _vector(self.ub, "ub", n, allow="+inf"))
        for mat, rhs, allow in (("G", "h", "+inf"), ("A", "b", "")):
            m_val, r_val = getattr(self, mat), getattr(self, rhs)
            if (m_val is None) != (r_val is None):
                raise InvalidInputError(f"{mat} and {rhs} must be given together (or neither)")
            if m_val is not None:
                m = _matrix(m_val, mat, None, n)
                put(self, mat, m)
                put(self, rhs, _vector(r_val, rhs, m.shape[0], allow=allow))

    @property
    def n(self) -> int:
        """The number of variables."""
        return self.c.shape[0]

    @property
    def m(self) -> int:
        """The number of inequality rows ``G x <= h``."""
        return 0 if self.G is None else self.G.shape[0]

    @property
    def p(self) -> int:
        """The number of equality rows ``A x = b``."""
        return 0 if self.A is None else self.A.shape[0]

    def cost(self, x: ArrayLike) -> float:
        """The cost ½ xᵀHx + cᵀx at ``x`` (n,)."""
        x = np.asarray(x, dtype=float)
        return float(0.5 * x @ self.H @ x + self.c @ x)


def violations(x: _Array, lb: _Array | None, ub: _Array | None, G: _Array | None,
               h: _Array | None, A: _Array | None, b: _Array | None
               ) -> tuple[float, float, float]:
    """The largest violation of each constraint block at ``x`` (all >= 0, in the units of x).

    Returns:
        ``(bound, inequality, equality)``: max(lb − x, x − ub, 0), max(G x − h, 0),
        max |A x − b| (0 for an absent block; inf for a non-finite x).
    """
    if not math.isfinite(x.dot(x)):
        return math.inf, math.inf, math.inf
    vb = vi = ve = 0.0
    if lb is not None:
        vb = max(vb, _amax(lb - x))
    if ub is not None:
        vb = max(vb, _amax(x - ub))
    if G is not None and G.shape[0]:
        vi = max(0.0, _amax(G.dot(x) - h))
    if A is not None and A.shape[0]:
        ve = _amax(np.abs(A.dot(x) - b))
    return float(vb), float(vi), float(ve)


def _amax(a: _Array) -> float:
    # a Python max over a list beats ndarray.max's reduction setup below ~64 entries
    return max(a.tolist()) if a.shape[0] <= 64 else float(a.max())


_BIG = 1e300  # stands for an infinite slack: 0 * _BIG = 0 where inf would give NaN


def _rhs(v: _Array | None, name: str, matrix: str) -> _Array:
    """The right-hand side ``v`` of the rows of ``matrix``, which a solution must carry."""
    if v is None:
        raise InvalidInputError(f"QPSolution has {matrix} but {name} is None: give {matrix} "
                                f"and {name} together (or neither)")
    return v


@dataclass(eq=False, slots=True)
class QPSolution:
    """The answer of a QP backend, with constraint residuals computed here from ``x``.

    Never holds NaN: a backend that fails gives a best-effort ``x`` (its iterate, made finite and
    clipped into the bounds) or zeros, with ``found=False``.

    Attributes:
        x: (n,) the solution (or the best effort when ``found`` is false).
        status: One of :data:`STATUSES`.
        found: True for ``"optimal"`` and ``"inaccurate"`` (a solution exists; for
            ``"inaccurate"`` it misses a constraint by more than ``tol``).
        backend: The backend's name (``"daqp"``, ``"qpsolvers:osqp"``, ...).
        z_box: (n,) multipliers of the bounds (> 0 at an active upper bound, < 0 at a lower
            one), or None when the backend gives none.
        z: (m,) multipliers of ``G x <= h`` (>= 0), or None.
        y: (p,) multipliers of ``A x = b``, or None.
        iterations: The backend's iteration count (-1 when it does not say).
        time: Wall time of the backend call [s].
        tol: The tolerance of the check and of the active sets [units of x and of h].
        message: What the backend said, and the evidence when not found.
        H, c, lb, ub, G, h, A, b: The problem data the residuals are computed from (references,
            not copies).
    """

    x: _Array
    status: str
    found: bool
    backend: str
    z_box: _Array | None = None
    z: _Array | None = None
    y: _Array | None = None
    iterations: int = -1
    time: float = 0.0
    tol: float = 1e-6
    message: str = ""
    H: _Array | None = field(default=None, repr=False)
    c: _Array | None = field(default=None, repr=False)
    lb: _Array | None = field(default=None, repr=False)
    ub: _Array | None = field(default=None, repr=False)
    G: _Array | None = field(default=None, repr=False)
    h: _Array | None = field(default=None, repr=False)
    A: _Array | None = field(default=None, repr=False)
    b: _Array | None = field(default=None, repr=False)
    _viol: tuple[float, float, float] | None = field(default=None, init=False, repr=False)
    _kkt_cache: tuple[tuple[float, float] | None] | None = field(default=None, init=False,
                                                                 repr=False)

    @property
    def _violations(self) -> tuple[float, float, float]:
        v = self._viol
        if v is None:
            v = self._viol = violations(self.x, self.lb, self.ub, self.G, self.h, self.A,
                                        self.b)
        return v

    @property
    def bound_violation(self) -> float:
        """max(lb − x, x − ub, 0) [units of x]."""
        return self._violations[0]

    @property
    def inequality_violation(self) -> float:
        """max(G x − h, 0) [units of h]."""
        return self._violations[1]

    @property
    def equality_violation(self) -> float:
        """Max |A x − b| [units of b]."""
        return self._violations[2]

    @property
    def primal_residual(self) -> float:
        """The largest of the three violations."""
        return max(self._violations)

    def check(self, tol: float | None = None) -> bool:
        """Whether ``x`` satisfies every constraint within ``tol`` (default: ``self.tol``).

        Computed from ``x`` and the problem data alone, whatever the backend reported.
        """
        return bool(self.primal_residual <= (self.tol if tol is None else tol))

    @property
    def _kkt(self) -> tuple[float, float] | None:
        k = self._kkt_cache
        if k is None:
            k = self._kkt_cache = (self._compute_kkt(),)
        return k[0]

    def _compute_kkt(self) -> tuple[float, float] | None:
        x, zb, z, y = self.x, self.z_box, self.z, self.y
        G, A = self.G, self.A
        m = 0 if G is None else G.shape[0]
        p = 0 if A is None else A.shape[0]
        if self.H is None or self.c is None or (zb is None and (self.lb is not None
                                                               or self.ub is not None)) \
                or (z is None and m) or (y is None and p):
            return None  # the backend gave no (or only some) multipliers
        r = self.H.dot(x) + self.c
        comp = 0.0
        if zb is not None:
            r += zb
            up = np.maximum(zb, 0.0)
            lo = np.maximum(-zb, 0.0)
            su = _BIG if self.ub is None else np.minimum(self.ub - x, _BIG)
            sl = _BIG if self.lb is None else np.minimum(x - self.lb, _BIG)
            comp = max(comp, (up * su).max(), (lo * sl).max())
        if G is not None and z is not None and m:  # (z is None and m) returned above
            h = _rhs(self.h, "h", "G")
            r += G.T.dot(z)
            slack = np.minimum(np.abs(h - G.dot(x)), _BIG)
            comp = max(comp, (np.abs(z) * slack).max(), (-z).max())
        if A is not None and y is not None and p:  # (y is None and p) returned above
            r += A.T.dot(y)
        return float(np.abs(r).max()), float(comp)

    @property
    def stationarity(self) -> float | None:
        """Max |H x + c + Gᵀz + Aᵀy + z_box| from the backend's duals (None without duals)."""
        k = self._kkt
        return None if k is None else k[0]

    @property
    def complementarity(self) -> float | None:
        """Max of |z_i|·slack_i over every multiplier, and of −z for ``G x <= h``.

        None without duals. Zero at an exact optimum; large when a backend stops with the
        right feasible set but the wrong active set.
        """
        k = self._kkt
        return None if k is None else k[1]

    def check_optimality(self, tol: float | None = None) -> bool | None:
        """Whether the KKT conditions hold within ``tol`` (scaled by 1 + ‖c‖∞ + ‖H‖∞‖x‖∞).

        Independent of the backend's status: stationarity and complementarity from its duals,
        plus :meth:`check`. None when the backend gave no duals (only :meth:`check` applies).
        """
        k = self._kkt
        if k is None or self.H is None or self.c is None:
            return None
        t = self.tol if tol is None else tol
        scale = 1.0 + float(np.max(np.abs(self.c), initial=0.0)) + \
            float(np.max(np.abs(self.H), initial=0.0)) * float(np.max(np.abs(self.x),
                                                                     initial=0.0))
        return bool(self.check(t) and k[0] <= t * scale and k[1] <= t * scale)

    @property
    def active_bounds(self) -> NDArray[np.intp]:
        """Indices i with x_i within ``tol`` of lb_i or ub_i."""
        on = np.zeros(self.x.shape, dtype=bool)
        if self.lb is not None:
            on |= self.x <= self.lb + self.tol
        if self.ub is not None:
            on |= self.x >= self.ub - self.tol
        return np.flatnonzero(on)

    @property
    def active_inequalities(self) -> NDArray[np.intp]:
        """Indices j with (G x)_j >= h_j − ``tol``."""
        G = self.G
        if G is None or not G.shape[0]:
            return np.zeros(0, dtype=np.intp)
        return np.flatnonzero(G @ self.x >= _rhs(self.h, "h", "G") - self.tol)

    @property
    def violated_bounds(self) -> NDArray[np.intp]:
        """Indices i with x_i outside [lb_i, ub_i] by more than ``tol`` (evidence)."""
        out = np.zeros(self.x.shape, dtype=bool)
        if self.lb is not None:
            out |= self.x < self.lb - self.tol
        if self.ub is not None:
            out |= self.x > self.ub + self.tol
        return np.flatnonzero(out)

    @property
    def violated_inequalities(self) -> NDArray[np.intp]:
        """Indices j with (G x)_j > h_j + ``tol`` (evidence)."""
        G = self.G
        if G is None or not G.shape[0]:
            return np.zeros(0, dtype=np.intp)
        return np.flatnonzero(G @ self.x > _rhs(self.h, "h", "G") + self.tol)

    @property
    def violated_equalities(self) -> NDArray[np.intp]:
        """Indices k with |(A x)_k − b_k| > ``tol`` (evidence)."""
        A = self.A
        if A is None or not A.shape[0]:
            return np.zeros(0, dtype=np.intp)
        return np.flatnonzero(np.abs(A @ self.x - _rhs(self.b, "b", "A")) > self.tol)
