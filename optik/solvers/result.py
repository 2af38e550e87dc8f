"""The results of optik's solvers: one solve (:class:`IKResult`), a batch (:class:`BatchResult`).

Solution, status, errors, history and evidence; and the rules every multi-start method shares
(:func:`better`, :func:`finish_best`, :func:`distinct_successes`).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..joints import wrap_angle

__all__ = ["BatchResult", "History", "IKResult", "Status", "better", "distinct_successes",
           "finish", "finish_best", "made_on_access", "wrap_unlimited"]


class Status(str, Enum):
    """Why a solver stopped.

    Attributes:
        CONVERGED: The task error met the tolerance.
        MAX_ITERATIONS: The iteration limit was reached first.
        STALLED: The method came to rest short of the target, with no proof of anything:
            the joint increment fell below ``tol_q`` (classical, ``qp``), or the inner
            solver could not progress (``qp``: a step QP that failed other than infeasible;
            ``nlp``: a step too small, a local infeasibility, a plugin success the FK check
            rejected). The inner solver's own word is in ``info``.
        SINGULAR: The singularity check stopped the method before a step.
        DIVERGED: The iteration blew up (non-finite or huge values); the last finite iterate
            is returned.
        UNREACHABLE: The target cannot be reached: proven by a closed form or by the reach
            bound (the target farther from the base than the summed link lengths,
            :mod:`optik.solvers.reach`), or the iteration came to rest at a least-squares
            stationary point (no joint motion reduces the error to first order) with the
            error above tolerance -- the result is then the least-squares best effort.
        INFEASIBLE: The constraints cannot be met (``qp``: the step QP of every start run
            was infeasible; ``nlp``: no start met them, from three starts on; collision-free
            IK (``scene=``): the target was reached from three starts or more, every time
            closer than ``margin`` -- ``q`` is the candidate with the largest clearance, the
            evidence in ``info``).
        TIMEOUT: The time budget (``timeout``) stopped the solve before a success -- a run
            cut short, or starts left unrun; the best effort is returned (its own status in
            ``info["run_status"]``).
    """

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    STALLED = "stalled"
    SINGULAR = "singular"
    DIVERGED = "diverged"
    UNREACHABLE = "unreachable"
    INFEASIBLE = "infeasible"
    TIMEOUT = "timeout"

    def __str__(self) -> str:
        return self.value


class History:
    """Per-iteration record: ``q[k]`` and ``error[k]`` for k = 0 .. iterations.

    Attributes:
        q: (iterations + 1, dof) iterates, ``q[0]`` is the start.
        error: (iterations + 1,) task-error norm at each iterate (in the solver's norm).
    """

    __slots__ = ("_error", "_q", "_single")

    def __init__(self, q: NDArray[np.float64], error: NDArray[np.float64]) -> None:
        self._q = q
        self._error = error
        self._single: tuple[NDArray[np.float64], float] | None = None

    @classmethod
    def single(cls, q: NDArray[np.float64], error: float) -> History:
        """The history of a solver that reports its final iterate only (arrays made lazily)."""
        h = cls.__new__(cls)
        h._single = (q, error)
        return h

    def _materialize(self) -> None:
        single = self._single
        if single is None:  # the callers check; nothing to make
            return
        q, e = single
        self._q = np.asarray(q, dtype=float).reshape(1, -1)
        self._error = np.array([float(e)])
        self._single = None

    @property
    def q(self) -> NDArray[np.float64]:
        """(iterations + 1, dof) iterates."""
        if self._single is not None:
            self._materialize()
        return self._q

    @property
    def error(self) -> NDArray[np.float64]:
        """(iterations + 1,) task-error norms."""
        if self._single is not None:
            self._materialize()
        return self._error

    def __len__(self) -> int:
        """Number of recorded iterates (iterations + 1)."""
        return int(self.error.shape[0])

    def __getitem__(self, k: int) -> tuple[NDArray[np.float64], float]:
        """``(q[k], error[k])``."""
        return self.q[k], float(self.error[k])

    def __iter__(self):
        return (self[k] for k in range(len(self)))

    def __repr__(self) -> str:
        return f"History({len(self)} iterates)"


class made_on_access:  # noqa: N801 - a descriptor, used like a decorator
    """A field of a result subclass computed on first access, then a plain attribute.

    ``fn(result)`` makes the value; it is stored in the instance's ``__dict__``, which wins
    over this (non-data) descriptor from then on: the next read is a plain attribute read,
    and an assignment simply replaces the value.
    """

    __slots__ = ("fn", "name")

    def __init__(self, fn: Any, name: str) -> None:
        self.fn = fn
        self.name = name

    def __get__(self, obj: Any, cls: Any = None) -> Any:
        if obj is None:
            return self
        v = obj.__dict__[self.name] = self.fn(obj)
        return v


def _same(a: Any, b: Any) -> bool:
    """Whether two field values are equal: arrays by shape and value, dicts item by item."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and \
            a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, History) and isinstance(b, History):
        return _same(a.q, b.q) and _same(a.error, b.error)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(v, b[k]) for k, v in a.items())
    return bool(a == b) or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


@dataclass(eq=False)
class IKResult:
    """The outcome of one IK solve (one solution).

    Attributes:
        q: (dof,) final joint positions: the last iterate or, when the run hit ``max_iter``
            or diverged, the iterate with the smallest error (the best effort; its index is
            ``info["best_iteration"]`` and the last iterate ``info["last_q"]``). Revolute
            angles are brought into the joint limits (or to (-pi, pi] for unlimited joints) by
            multiples of 2 pi when that is possible.
        success: Target reached within tolerance *and* ``q`` within the joint limits.
        status: Why the solver stopped (:class:`Status`).
        iterations: Number of updates q^k -> q^(k+1) (the start q^0 is not counted).
        position_error: Norm of the tip position error at ``q`` [m].
        orientation_error: Angle between the tip and target orientations at ``q`` [rad]
            (0 for a position-only task).
        error_norm: Norm of the weighted task error the solver drove, at ``q``.
        within_limits: Whether ``q`` respects the joint limits.
        history: Iterates and error norms.
        time: Wall time of the solve [s].
        method: The method name.
        label: Name of the solution branch (closed-form solvers), else ``None``.
        starts: Number of starts actually run (begun), the first included.
        q0: (dof,) the start of the returned attempt.
        info: Solver-specific evidence (e.g. ``det_J``, ``sigma_min``, damping, step sizes).
        message: A human-readable summary.

    ``bool(result)`` is ``result.success``.
    """

    q: NDArray[np.float64]
    success: bool
    status: Status
    iterations: int
    position_error: float
    orientation_error: float
    error_norm: float
    within_limits: bool
    history: History
    time: float
    method: str
    label: str | None = None
    starts: int = 1
    q0: NDArray[np.float64] | None = None
    info: dict[str, Any] = field(default_factory=dict)
    message: str = ""

    def __bool__(self) -> bool:
        """``res.success``: ``if optik.solve(robot, T): ...`` means "if it was solved".

        (A result is not a container: without this, every result -- a failure too -- would
        be true, as scipy's ``OptimizeResult`` and the Robotics Toolbox's ``IKSolution``
        are.)
        """
        return bool(self.success)

    def __eq__(self, other: object) -> bool:
        """Field by field (arrays by value, the history by its arrays), whatever the subclass.

        (A result built lazily -- the thin paths' -- equals the one the Python path makes.)
        """
        if not isinstance(other, IKResult):
            return NotImplemented
        return all(_same(getattr(self, f.name), getattr(other, f.name))
                   for f in fields(IKResult))

    __hash__ = None  # type: ignore[assignment]  # mutable, compared by value

    def __repr__(self) -> str:
        lab = f", label={self.label!r}" if self.label else ""
        return (
            f"IKResult(success={self.success}, status={self.status.value!r}, "
            f"iterations={self.iterations}, position_error={self.position_error:.3g}, "
            f"orientation_error={self.orientation_error:.3g}, method={self.method!r}{lab})"
        )


@dataclass
class BatchResult:
    """The outcome of :func:`optik.solve_batch`: one row per target.

    Attributes:
        q: (N, dof) solutions (or best efforts).
        success: (N,) whether each target was reached within tolerance and the limits.
        status: (N,) :class:`Status` values.
        iterations: (N,) steps used per target.
        position_error: (N,) [m].
        orientation_error: (N,) [rad].
        starts: (N,) starts used per target.
        time: Wall time of the whole batch [s].
        method: The method that ran.
        min_distance: Collision-free batches (``scene=``, ``self_collision=True``): (N,) a
            lower bound of each answer's exact minimum signed distance over the checked pairs
            [m] -- the ball approximation's smallest row, or coal's exact value where the
            approximation could not decide (an answer reaching the target whose rows are
            below the margin); else ``None``. ``success`` means the margin holds.
        closest: With ``min_distance``: (N,) the pair of that distance (names), or ``None``.
    """

    q: NDArray[np.float64]
    success: NDArray[np.bool_]
    status: NDArray[np.object_]
    iterations: NDArray[np.int64]
    position_error: NDArray[np.float64]
    orientation_error: NDArray[np.float64]
    starts: NDArray[np.int64]
    time: float
    method: str
    # set by collision-free batches after construction (not fields: subclasses add fields)
    min_distance = None  # type: NDArray[np.float64] | None
    closest = None  # type: NDArray[np.object_] | None

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def __repr__(self) -> str:
        """A summary (the arrays are the attributes): size, success rate, statuses, time."""
        n = len(self)
        counts: dict[str, int] = {}
        for st in self.status:
            key = st.value if isinstance(st, Status) else str(st)
            counts[key] = counts.get(key, 0) + 1
        rate = 100.0 * float(np.mean(self.success)) if n else 0.0
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda x: -x[1]))
        extra = ""
        if self.min_distance is not None and n:
            extra = f", min_distance >= {float(np.min(self.min_distance)):.3g} m"
        return (f"BatchResult(n={n}, method={self.method!r}, success={rate:.1f} %, "
                f"status={{{statuses}}}, time={self.time:.3g} s{extra})")


# robot id -> (weak reference to the robot, its unlimited revolute joints or None); read on
# every solve, so a plain dict (an entry leaves with its robot)
_unlimited: dict[int, tuple[weakref.ref, NDArray[np.bool_] | None]] = {}


def _unlimited_revolute(robot: Any) -> NDArray[np.bool_] | None:
    """The robot's revolute joints without limits on either side, or ``None`` (none such)."""
    hit = _unlimited.get(id(robot))
    if hit is not None and hit[0]() is robot:
        return hit[1]
    free = robot.revolute & ~np.isfinite(robot.lower) & ~np.isfinite(robot.upper)
    key = id(robot)

    def forget(ref: weakref.ref) -> None:  # the robot is gone (its id may be reused)
        if _unlimited.get(key, (None,))[0] is ref:
            del _unlimited[key]

    out = free if free.any() else None
    _unlimited[key] = (weakref.ref(robot, forget), out)
    return out


def wrap_unlimited(robot: Any, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``q`` (dof,) or (N, dof) with the unlimited revolute angles wrapped to (-pi, pi].

    Angles already in (-pi, pi] are kept exactly; ``q`` itself is returned when nothing
    moves (else a new array).
    """
    free = _unlimited_revolute(robot)
    if free is None:
        return q
    out = free & ((q <= -math.pi) | (q > math.pi))
    if not out.any():
        return q
    return np.where(out, wrap_angle(q), q)


def finish(robot: Any, res: IKResult) -> IKResult:
    """The last step of every method's result (:func:`optik.solve`, :func:`optik.solve_all`).

    Makes the promise of :attr:`IKResult.q` hold whatever the method: unlimited revolute
    angles in (-pi, pi] (a multiple of 2 pi changes nothing else: the pose, the errors and
    the limits are the same).
    """
    hit = _unlimited.get(id(robot))
    free = hit[1] if hit is not None and hit[0]() is robot else _unlimited_revolute(robot)
    if free is not None:
        q = res.q
        w = wrap_unlimited(robot, q)
        if w is not q:
            res.q = w
    return res


def better(res: IKResult, best: IKResult | None, *, key: str | None = None) -> bool:
    """Whether ``res`` is a better answer than ``best`` among the runs of one solve.

    A success beats a failure; between two of a kind, the smaller error wins: ``error_norm``,
    or ``info[key]`` when ``key`` is given (e.g. a total violation). Every multi-start method
    keeps its best run by this one rule.
    """
    if best is None:
        return True
    if res.success != best.success:
        return res.success
    if key is None:
        return res.error_norm < best.error_norm
    return res.info[key] < best.info[key]


def finish_best(best: IKResult | None, *, starts: int, t0: float, iterations: int
                ) -> IKResult:
    """The best run of a multi-start solve, with the solve's own totals.

    Sets ``starts`` (how many ran), ``time`` (of the whole solve, from ``t0`` =
    ``time.perf_counter()`` at its start) and ``info["total_iterations"]``.
    """
    import time

    if best is None:  # pragma: no cover - every multi-start solve runs one start at least
        raise RuntimeError("no run to report")
    best.starts = starts
    best.time = time.perf_counter() - t0
    best.info["total_iterations"] = iterations
    return best


def distinct_successes(robot: Any, runs: Iterable[IKResult], tol: float) -> list[IKResult]:
    """The successful runs, each solution kept once: what ``solve_all`` returns.

    Two runs closer than ``tol`` [rad] / [m] in every joint (revolute angles modulo 2 pi) are
    one solution; the first is kept.
    """
    from ..joints import same_configuration

    found: list[IKResult] = []
    for r in runs:
        if r.success and not any(same_configuration(robot, r.q, f.q, tol) for f in found):
            found.append(r)
    return found
