"""Limits: what one step of a differential-IK solver must respect.

A *limit* describes the feasible set of one step; it never chooses or calls a solver. The
step variable ``x`` (dof,) is either

- a joint velocity ``v`` [rad/s] or [m/s] applied over a period ``dt`` [s] (``dt`` given: the
  *velocity level*, used by the per-step QP), or
- a joint increment ``dq`` [rad] or [m] (``dt is None``: the *position level*, used by the
  classical iterations and by a QP posed on the increment).

Each limit returns a box ``lb <= x <= ub`` (:meth:`Limit.bounds`) and/or inequalities
``G x <= h`` (:meth:`Limit.inequalities`) for one step, or ``None`` when it is *inactive*
(it constrains nothing at this step), as in mink. The limits are:

- :class:`JointPositionLimit`: ``q + v dt`` within the position limits, approached with a gain
  (Pink's and mink's configuration limit): ``gain (lower - q) / dt <= v <= gain (upper - q) /
  dt``; at the position level ``lower - q <= dq <= upper - q``. It also gives the bounds on
  ``q`` itself (:meth:`JointPositionLimit.position_bounds`, for an NLP or a compiled solver)
  and the clamping projector of the classical methods (:meth:`JointPositionLimit.projector`).
- :class:`JointVelocityLimit`: ``-vmax <= v <= vmax`` (inactive at the position level).
- :class:`LinearConstraint`: a user's ``A x <= b``.

:func:`step_constraints` (or a :class:`LimitSet`, bound once to a robot, inside a loop)
combines any number of limits into one :class:`StepConstraints`: the box and the stacked
inequalities, with the limit that produced each bound and row, for the evidence of a result.

Combination rule (joint-only limits never give an empty box):

1. The boxes of the position-type limits (every limit whose :attr:`Limit.rate_limit` is
   false, e.g. :class:`JointPositionLimit`) are intersected.
2. The boxes of the rate limits (:class:`JointVelocityLimit`) are intersected; this box
   always contains 0.
3. The position box is clipped into the rate box: ``lb = clip(lb_pos, -vmax, vmax)``, ``ub =
   clip(ub_pos, -vmax, vmax)``. Where the two overlap this is their intersection; where they
   do not (a start outside the position limits that would need more than ``vmax`` to recover
   within one step) **the velocity limit wins**: the box becomes ``[-vmax, -vmax]`` (above the
   upper bound) or ``[vmax, vmax]`` (below the lower bound), i.e. recover at full speed.
4. Only conflicting position-type boxes (disjoint user bounds, or nested bounds with different
   gains) can still leave ``lb > ub`` for a joint; the joint's box then collapses to the
   midpoint ``(lb + ub) / 2`` (clipped into the rate box). :attr:`StepConstraints.resolved`
   marks the joints where rule 3 or 4 changed the intersection.

A start outside the position limits therefore always moves toward the feasible set, never
away: above ``upper`` the box lies in ``v <= gain (upper - q) / dt < 0`` (or is exactly
``-vmax``); below ``lower``, symmetrically.

Unlimited joints (``lower = -inf`` and/or ``upper = +inf``, unknown velocity ``+inf``) give
``-inf`` / ``+inf`` bounds; a limit with no finite bound at all is inactive (``None``).

Cost: a limit reads the robot's arrays once, on first use with that robot, and keeps them in
a one-entry cache keyed on the robot object (a robot's limits never change after it is
built); a :class:`LimitSet` goes further and also pre-stacks the constant rows of every
:class:`LinearConstraint`, so one step allocates only its outputs and a few (dof,) arrays.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_array, as_configuration
from .exceptions import InvalidInputError, NonFiniteError, ShapeError
from .joints import Projector

if TYPE_CHECKING:  # pragma: no cover
    from .robot import Robot

__all__ = [
    "Box",
    "Inequalities",
    "JointPositionLimit",
    "JointVelocityLimit",
    "Limit",
    "LimitSet",
    "LinearConstraint",
    "StepConstraints",
    "default_limits",
    "step_bounds",
    "step_constraints",
    "step_inequalities",
]

Array = NDArray[np.float64]


class Box(NamedTuple):
    """Bounds ``lower <= x <= upper`` on the step, each (dof,) (``-inf``/``+inf`` = none)."""

    lower: Array
    upper: Array


class Inequalities(NamedTuple):
    """Inequalities ``G x <= h`` on the step: ``G`` (m, dof), ``h`` (m,)."""

    G: Array
    h: Array


# ---------------------------------------------------------------------------- validation
def check_dt(dt: float | None) -> float | None:
    """``dt`` [s] as a float (> 0, finite), or ``None`` (position level).

    Raises:
        InvalidInputError: ``dt`` is not a finite positive number.
    """
    if dt is None:
        return None
    try:
        d = float(dt)
    except (TypeError, ValueError, OverflowError):
        raise InvalidInputError(
            f"dt must be a positive number of seconds or None (position level), got {dt!r:.60}"
        ) from None
    if not (d > 0.0 and math.isfinite(d)):
        raise InvalidInputError(
            f"dt must be a finite positive number of seconds or None (position level), "
            f"got {dt!r}")
    return d


def _check_gain(gain: float) -> float:
    try:
        g = float(gain)
    except (TypeError, ValueError):
        raise InvalidInputError(f"gain must be a number in (0, 1], got {gain!r}") from None
    if not 0.0 < g <= 1.0:
        raise InvalidInputError(f"gain must be in (0, 1], got {gain!r}")
    return g


def _vector(x: ArrayLike, dof: int, name: str) -> Array:
    """``x`` (scalar or (dof,)) as a (dof,) float array that may hold +-inf but no NaN."""
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a numeric array ({exc})") from exc
    if a.ndim == 0:
        a = np.full(dof, float(a))
    if a.shape != (dof,):
        raise ShapeError(name, f"({dof},) or a scalar", a.shape)
    if np.isnan(a).any():
        raise NonFiniteError(name, np.flatnonzero(np.isnan(a)).tolist())
    return a


# ---------------------------------------------------------------------------- base class
class Limit(ABC):
    """What one step must respect: a box and/or inequalities on the step ``x``.

    Subclasses implement :meth:`bounds` and :meth:`inequalities`; either returns ``None`` when
    the limit is inactive at this step. ``q`` is the (dof,) current configuration, ``dt`` the
    period [s] (velocity level, ``x = v``) or ``None`` (position level, ``x = dq``).

    Attributes:
        name: A label for the evidence in results (defaults to the class name).
        rate_limit: Whether this limit's box wins over the others when the boxes conflict
            (see the module's combination rule); true for velocity limits only.
    """

    rate_limit: bool = False
    name: str

    def __init__(self, name: str | None = None) -> None:
        self.name = type(self).__name__ if name is None else str(name)
        self._robot: Robot | None = None
        self._data: Any = None

    def _bind(self, robot: Robot) -> Any:
        """The per-robot data (read once per robot; a one-entry cache on the robot object)."""
        if getattr(self, "_robot", None) is not robot:  # (a subclass may skip __init__)
            self._data = self._prepare(robot)
            self._robot = robot
        return self._data

    def _prepare(self, robot: Robot) -> Any:
        """Read what the limit needs from ``robot`` (called once per robot)."""
        return None

    @abstractmethod
    def bounds(self, robot: Robot, q: ArrayLike, dt: float | None) -> Box | None:
        """The box on the step, or ``None`` if this limit gives none at this step."""

    @abstractmethod
    def inequalities(self, robot: Robot, q: ArrayLike, dt: float | None
                     ) -> Inequalities | None:
        """``G x <= h`` on the step, or ``None`` if this limit gives none at this step."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


# ---------------------------------------------------------------------------- joint limits
class JointPositionLimit(Limit):
    """Joint position limits on the step, approached with a gain.

    Velocity level (``dt`` given): ``gain (lower - q) / dt <= v <= gain (upper - q) / dt``, so
    ``q + v dt`` stays within ``[lower, upper]`` and a joint covers at most the fraction
    ``gain`` of its distance to a bound in one step (it slows down near the bound). Position
    level (``dt is None``): ``lower - q <= dq <= upper - q`` (the gain is not applied). An
    unlimited side gives ``-inf``/``+inf``; with no finite bound at all the limit is inactive.

    Args:
        gain: Fraction in (0, 1] of the distance to a bound that one step may cover.
        lower: (dof,) or scalar lower bounds [rad] or [m] (default: the robot's limits;
            ``-inf`` allowed).
        upper: (dof,) or scalar upper bounds (default: the robot's limits; ``+inf`` allowed).
        name: A label for the evidence in results.

    Raises:
        InvalidInputError: ``gain`` not in (0, 1]; on first use with a robot, bounds with NaN,
            the wrong shape (:class:`ShapeError`) or ``lower > upper``.
    """

    def __init__(self, *, gain: float = 0.5, lower: ArrayLike | None = None,
                 upper: ArrayLike | None = None, name: str | None = None) -> None:
        super().__init__(name)
        self.gain = _check_gain(gain)
        self._lower_arg = None if lower is None else np.array(lower, dtype=float)
        self._upper_arg = None if upper is None else np.array(upper, dtype=float)

    def _prepare(self, robot: Robot) -> tuple[Array, Array, bool]:
        n = robot.dof
        lo = robot.lower if self._lower_arg is None else _vector(self._lower_arg, n, "lower")
        hi = robot.upper if self._upper_arg is None else _vector(self._upper_arg, n, "upper")
        bad = np.flatnonzero(~(lo <= hi) | (lo == np.inf) | (hi == -np.inf))
        if bad.size:
            raise InvalidInputError(
                f"position limits need -inf <= lower <= upper <= +inf with lower < +inf and "
                f"upper > -inf; joints {bad.tolist()} have lower={lo[bad].tolist()}, "
                f"upper={hi[bad].tolist()}")
        active = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        return lo, hi, active

    def position_bounds(self, robot: Robot) -> Box:
        """The bounds on the configuration ``q`` itself, each (dof,) (for an NLP's box).

        New arrays (the cache is not exposed); ``-inf``/``+inf`` where unlimited.
        """
        lo, hi, _ = self._bind(robot)
        return Box(lo.copy(), hi.copy())

    def projector(self, robot: Robot) -> Projector:
        """The projection into these bounds (:class:`optik.joints.Projector`).

        Revolute angles are shifted by 2 pi where that fits, then clipped (the classical
        methods' clamp).
        """
        lo, hi, _ = self._bind(robot)
        return Projector(robot, lo, hi)

    def bounds(self, robot: Robot, q: ArrayLike, dt: float | None) -> Box | None:
        """The box on the step (see the class); ``None`` if no joint has a finite bound.

        Raises:
            ShapeError, NonFiniteError: ``q`` is not a finite (dof,) array.
            InvalidInputError: ``dt`` is not positive and finite.
        """
        lo, hi, active = self._bind(robot)
        qa = as_configuration(q, robot.dof)
        dt = check_dt(dt)
        if not active:
            return None
        lb = lo - qa
        ub = hi - qa
        if dt is not None:
            s = self.gain / dt
            lb *= s
            ub *= s
        return Box(lb, ub)

    def inequalities(self, robot: Robot, q: ArrayLike, dt: float | None) -> None:
        """None: this limit is a box only."""
        return None


class JointVelocityLimit(Limit):
    """Joint velocity limits: ``-vmax <= v <= vmax`` at the velocity level.

    Inactive at the position level (``dt is None``: an increment has no period), and where no
    joint has a finite limit.

    Args:
        velocity: (dof,) or scalar limits [rad/s] or [m/s], >= 0 (default: the robot's
            ``velocity_limits``; ``+inf`` = unknown, no bound).
        name: A label for the evidence in results.

    Raises:
        InvalidInputError: A negative or NaN limit, or the wrong shape (on first use with a
            robot when the shape is needed).
    """

    rate_limit = True

    def __init__(self, *, velocity: ArrayLike | None = None, name: str | None = None) -> None:
        super().__init__(name)
        self._velocity_arg = None if velocity is None else np.array(velocity, dtype=float)
        if self._velocity_arg is not None:
            self._check(self._velocity_arg)

    @staticmethod
    def _check(v: Array) -> None:
        bad = np.flatnonzero(~(np.asarray(v) >= 0.0))
        if bad.size:
            raise InvalidInputError(
                f"velocity limits must be >= 0 (+inf = unlimited); entries {bad.tolist()} are "
                f"{np.ravel(v)[bad].tolist()}")

    def _prepare(self, robot: Robot) -> tuple[Array, Array, bool]:
        n = robot.dof
        vmax = (robot.velocity_limits if self._velocity_arg is None
                else _vector(self._velocity_arg, n, "velocity"))
        self._check(vmax)
        return -vmax, vmax, bool(np.isfinite(vmax).any())

    def velocity_bounds(self, robot: Robot) -> Box:
        """``(-vmax, vmax)``, each (dof,), new arrays."""
        lo, hi, _ = self._bind(robot)
        return Box(lo.copy(), hi.copy())

    def bounds(self, robot: Robot, q: ArrayLike, dt: float | None) -> Box | None:
        """``(-vmax, vmax)`` (new arrays), or ``None`` at the position level or if unlimited.

        Raises:
            ShapeError, NonFiniteError: ``q`` is not a finite (dof,) array.
            InvalidInputError: ``dt`` is not positive and finite.
        """
        lo, hi, active = self._bind(robot)
        as_configuration(q, robot.dof)
        if check_dt(dt) is None or not active:
            return None
        return Box(lo.copy(), hi.copy())

    def inequalities(self, robot: Robot, q: ArrayLike, dt: float | None) -> None:
        """None: this limit is a box only."""
        return None


class LinearConstraint(Limit):
    """A user's linear inequalities ``A x <= b`` on the step (``v`` or ``dq``).

    The rows apply to whichever step variable the solver uses (the velocity when ``dt`` is
    given, the increment otherwise); they do not depend on ``q``.

    Args:
        A: (m, dof) matrix, finite.
        b: (m,) right-hand side, finite.
        name: A label for the evidence in results.

    Raises:
        ShapeError: ``A`` not 2-D, ``b`` not (m,); on use, ``A`` without dof columns.
        NonFiniteError: NaN or inf entries.
    """

    def __init__(self, A: ArrayLike, b: ArrayLike, *, name: str | None = None) -> None:
        super().__init__(name)
        A_ = as_array(A, (-1, -1), "A")
        self.A = A_.copy()
        self.b = as_array(b, (A_.shape[0],), "b").copy()
        self.A.flags.writeable = False
        self.b.flags.writeable = False

    def _prepare(self, robot: Robot) -> None:
        if self.A.shape[1] != robot.dof:
            raise ShapeError("A", f"(m, {robot.dof}) for a robot of {robot.dof} joints",
                             self.A.shape)

    def bounds(self, robot: Robot, q: ArrayLike, dt: float | None) -> None:
        """None: this limit gives inequalities only."""
        return None

    def inequalities(self, robot: Robot, q: ArrayLike, dt: float | None) -> Inequalities:
        """``(A, b)`` (read-only views of the stored arrays)."""
        self._bind(robot)
        as_configuration(q, robot.dof)
        check_dt(dt)
        return Inequalities(self.A, self.b)


# ---------------------------------------------------------------------------- combination
@dataclass(slots=True, eq=False)
class StepConstraints:
    """Everything one step must respect, combined (see the module's combination rule).

    Attributes:
        lb: (dof,) lower bounds on the step (``-inf`` = none).
        ub: (dof,) upper bounds on the step (``+inf`` = none); ``lb <= ub`` always.
        G: (m, dof) inequality matrix, or ``None`` if no limit gives rows.
        h: (m,) right-hand side, or ``None``.
        lb_source: (dof,) index into :attr:`names` of the limit that set each lower bound,
            -1 where unbounded (``None`` when computed with ``evidence=False``).
        ub_source: (dof,) the same for the upper bounds.
        rows: ``(name, start, stop)`` of the rows of ``G`` each limit produced.
        names: The names of the limits, in the order given.
        resolved: (dof,) joints whose box was not the plain intersection (rules 3 and 4:
            the velocity limit won, or position boxes conflicted); ``None`` with
            ``evidence=False``.
        dt: The period [s], or ``None`` (position level).
    """

    lb: Array
    ub: Array
    G: Array | None
    h: Array | None
    lb_source: NDArray[np.intp] | None
    ub_source: NDArray[np.intp] | None
    rows: tuple[tuple[str, int, int], ...]
    names: tuple[str, ...]
    resolved: NDArray[np.bool_] | None
    dt: float | None = None

    def active(self, x: ArrayLike, *, tol: float = 1e-9) -> dict[str, list[int]]:
        """Which bounds and rows a step ``x`` (dof,) meets with equality (within ``tol``).

        Returns:
            ``{"lower": joints, "upper": joints, "rows": row indices of G}``.
        """
        xa = as_array(x, self.lb.shape, "x")
        out = {"lower": np.flatnonzero(np.abs(xa - self.lb) <= tol).tolist(),
               "upper": np.flatnonzero(np.abs(xa - self.ub) <= tol).tolist(), "rows": []}
        if self.G is not None and self.h is not None:
            out["rows"] = np.flatnonzero(self.G @ xa >= self.h - tol).tolist()
        return out

    def as_inequalities(self) -> Inequalities:
        """The box and the rows as one ``G x <= h`` (for a backend without bounds).

        The finite upper bounds first (rows of ``I``), then the finite lower bounds (rows of
        ``-I``), then :attr:`G`; an infinite bound gives no row. New arrays.
        """
        n = self.lb.size
        up = np.flatnonzero(np.isfinite(self.ub))
        lo = np.flatnonzero(np.isfinite(self.lb))
        eye = np.eye(n)
        Gs = [eye[up], -eye[lo]]
        hs = [self.ub[up], -self.lb[lo]]
        if self.G is not None and self.h is not None:
            Gs.append(self.G)
            hs.append(self.h)
        return Inequalities(np.vstack(Gs), np.concatenate(hs))

    def violation(self, x: ArrayLike) -> float:
        """The largest violation of the box and the rows by ``x`` (dof,) (0 if feasible)."""
        xa = as_array(x, self.lb.shape, "x")
        v = max(0.0, float(np.max(self.lb - xa)), float(np.max(xa - self.ub)))
        if self.G is not None and self.h is not None and self.h.size:
            v = max(v, float(np.max(self.G @ xa - self.h)))
        return v


class LimitSet:
    """A list of limits bound once to a robot; call it at every step.

    Pre-stacks the constant rows of the :class:`LinearConstraint` s, so a step only evaluates
    the q-dependent boxes. Measured on Panda with the default limits (2 shared cores): ~4 us
    per call with ``evidence=False``, ~22 us with the evidence.

    Args:
        robot: The robot.
        limits: The limits; ``None`` means :func:`default_limits` (position + velocity
            limits of the robot), ``[]`` means none.

    Raises:
        InvalidInputError: An entry is not a :class:`Limit`, or a limit does not fit the
            robot (see each limit).
    """

    def __init__(self, robot: Robot, limits: Sequence[Limit] | None = None) -> None:
        self.robot = robot
        self.limits: tuple[Limit, ...] = tuple(default_limits(robot) if limits is None
                                               else limits)
        for i, lim in enumerate(self.limits):
            if not isinstance(lim, Limit):
                raise InvalidInputError(
                    f"limits[{i}] must be an optik.limits.Limit (JointPositionLimit, "
                    f"JointVelocityLimit, LinearConstraint, ...), got {type(lim).__name__}")
            lim._bind(robot)
        self.names = tuple(getattr(lim, "name", type(lim).__name__) for lim in self.limits)
        self._n = robot.dof
        const = [(i, lim) for i, lim in enumerate(self.limits)
                 if type(lim) is LinearConstraint]
        self._varying = [(i, lim) for i, lim in enumerate(self.limits)
                         if type(lim) is not LinearConstraint]
        self._const_rows: list[tuple[int, str, Array, Array]] = [
            (i, lim.name, lim.A, lim.b) for i, lim in const]
        self._G_const: Array | None = None
        self._h_const: Array | None = None
        if const:
            self._G_const = np.vstack([lim.A for _, lim in const])
            self._h_const = np.concatenate([lim.b for _, lim in const])
        self._inf = np.full(self._n, np.inf)
        self._none = np.full(self._n, -1, dtype=np.intp)
        # fast path (no evidence): only the built-in limits, their arrays read once here
        self._fast = all(type(lim) in (JointPositionLimit, JointVelocityLimit, LinearConstraint)
                         for lim in self.limits)
        self._pos: list[tuple[float, Array, Array]] = []
        vmax = None
        for lim in self.limits:
            if type(lim) is JointPositionLimit:
                lo, hi, active = lim._bind(robot)
                if active:
                    self._pos.append((lim.gain, lo, hi))
            elif type(lim) is JointVelocityLimit:
                _, hi, active = lim._bind(robot)
                if active:
                    vmax = hi.copy() if vmax is None else np.minimum(vmax, hi)
        self._vmax = vmax
        self._vmin = None if vmax is None else -vmax
        rows, k = [], 0
        for _, name, A, _b in self._const_rows:
            rows.append((name, k, k + A.shape[0]))
            k += A.shape[0]
        self._const_names = tuple(rows)

    def position_bounds(self) -> Box:
        """The bounds on ``q`` itself: the intersection of the :class:`JointPositionLimit` s.

        Each (dof,), new arrays; unbounded (``-inf``/``+inf``) if there is none (for an NLP's
        box or a compiled solver).
        """
        lo, hi = -self._inf, self._inf.copy()
        for lim in self.limits:
            if isinstance(lim, JointPositionLimit):
                b = lim.position_bounds(self.robot)
                np.maximum(lo, b.lower, out=lo)
                np.minimum(hi, b.upper, out=hi)
        return Box(lo, hi)

    def projector(self) -> Projector:
        """The projection into :meth:`position_bounds` (:class:`optik.joints.Projector`)."""
        lo, hi = self.position_bounds()
        return Projector(self.robot, lo, hi)

    def __call__(self, q: ArrayLike, dt: float | None, *, evidence: bool = True
                 ) -> StepConstraints:
        """The combined constraints of one step at ``q`` (dof,) with period ``dt`` [s].

        Args:
            q: (dof,) current configuration [rad] or [m].
            dt: Period [s] (the step is a velocity) or ``None`` (an increment).
            evidence: Also record which limit set each bound (``lb_source``, ``ub_source``,
                ``resolved``). ``False`` leaves them ``None`` and, with only the built-in
                limits, takes a faster path (for the inner loop of a controller); the
                bounds and rows are the same.

        Raises:
            ShapeError, NonFiniteError: ``q`` is not a finite (dof,) array.
            InvalidInputError: ``dt`` is not positive and finite.
        """
        robot, n = self.robot, self._n
        qa = as_configuration(q, n)
        dt = check_dt(dt)
        if not evidence and self._fast:
            return self._fast_call(qa, dt)
        lb = -self._inf
        ub = self._inf.copy()
        lb_src = self._none.copy()
        ub_src = self._none.copy()
        # the rate box (lb, ub, lb_src, ub_src), made by the first rate limit
        rate: tuple[Array, Array, NDArray[np.intp], NDArray[np.intp]] | None = None
        blocks: list[tuple[int, str, Array, Array]] = []
        for i, lim in self._varying:
            box = lim.bounds(robot, qa, dt)
            if box is not None:
                if lim.rate_limit:
                    if rate is None:
                        rate = (-self._inf, self._inf.copy(), self._none.copy(),
                                 self._none.copy())
                    _tighten(*rate, box, i)
                else:
                    _tighten(lb, ub, lb_src, ub_src, box, i)
            ineq = lim.inequalities(robot, qa, dt)
            if ineq is not None:
                blocks.append((i, lim.name, *ineq))
        resolved = lb > ub  # rule 4: conflicting position boxes
        if resolved.any():
            mid = 0.5 * (lb[resolved] + ub[resolved])
            lb[resolved] = mid
            ub[resolved] = mid
        if rate is not None:  # rule 3: the position box clipped into the rate box
            rate_lb, rate_ub, rate_lb_src, rate_ub_src = rate
            low = lb < rate_lb  # the rate bound is the tighter lower bound
            high = ub > rate_ub
            over = ub < rate_lb  # the position box lies wholly below -vmax
            under = lb > rate_ub  # ... or wholly above vmax
            resolved |= over | under
            np.clip(lb, rate_lb, rate_ub, out=lb)
            np.clip(ub, rate_lb, rate_ub, out=ub)
            lb_src[low] = rate_lb_src[low]
            ub_src[high] = rate_ub_src[high]
            ub_src[over] = rate_lb_src[over]
            lb_src[under] = rate_ub_src[under]
        G, h, rows = self._stack(blocks)
        return StepConstraints(lb, ub, G, h, lb_src, ub_src, rows, self.names, resolved, dt)

    def _fast_call(self, qa: Array, dt: float | None) -> StepConstraints:
        pos = self._pos
        if not pos:
            lb, ub = -self._inf, self._inf.copy()
        else:
            g, lo, hi = pos[0]
            lb = np.subtract(lo, qa)
            ub = np.subtract(hi, qa)
            if dt is not None:
                lb *= g / dt
                ub *= g / dt
            for g, lo, hi in pos[1:]:
                t = np.subtract(lo, qa)
                if dt is not None:
                    t *= g / dt
                np.maximum(lb, t, out=lb)
                t = np.subtract(hi, qa, out=t)
                if dt is not None:
                    t *= g / dt
                np.minimum(ub, t, out=ub)
            if len(pos) > 1:  # rule 4 (a single box has lb <= ub)
                bad = lb > ub
                if bad.any():
                    lb[bad] = ub[bad] = 0.5 * (lb[bad] + ub[bad])
        vmin, vmax = self._vmin, self._vmax  # clip by hand: np.clip costs ~1 us more
        if dt is not None and vmin is not None and vmax is not None:  # rule 3
            np.minimum(np.maximum(lb, vmin, out=lb), vmax, out=lb)
            np.minimum(np.maximum(ub, vmin, out=ub), vmax, out=ub)
        return StepConstraints(lb, ub, self._G_const, self._h_const, None, None,
                               self._const_names, self.names, None, dt)

    def _stack(self, blocks: list[tuple[int, str, Array, Array]]
               ) -> tuple[Array | None, Array | None, tuple[tuple[str, int, int], ...]]:
        if not blocks:  # the common case: constant rows only (stacked once) or none
            return self._G_const, self._h_const, self._const_names
        allb = sorted(self._const_rows + blocks, key=lambda t: t[0])
        rows, k = [], 0
        for _, name, A, _b in allb:
            rows.append((name, k, k + A.shape[0]))
            k += A.shape[0]
        return (np.vstack([t[2] for t in allb]), np.concatenate([t[3] for t in allb]),
                tuple(rows))


def _tighten(lb: Array, ub: Array, lb_src: NDArray[np.intp], ub_src: NDArray[np.intp],
             box: Box, i: int) -> None:
    """Intersect ``[lb, ub]`` with ``box`` in place, recording limit ``i`` where it binds."""
    lo, hi = box
    m = lo > lb
    lb[m] = lo[m]
    lb_src[m] = i
    m = hi < ub
    ub[m] = hi[m]
    ub_src[m] = i


def default_limits(robot: Robot) -> list[Limit]:
    """The limits ``limits=None`` stands for: the robot's position and velocity limits.

    ``[JointPositionLimit(), JointVelocityLimit()]`` (gain 0.5); ``robot`` is accepted for
    symmetry with the solvers' signatures and to fail early on a non-robot.
    """
    if not hasattr(robot, "dof"):
        raise InvalidInputError(f"robot must be an optik.Robot, got {type(robot).__name__}")
    return [JointPositionLimit(), JointVelocityLimit()]


def step_constraints(robot: Robot, q: ArrayLike, dt: float | None,
                     limits: Sequence[Limit] | None = None) -> StepConstraints:
    """The combined constraints of one step (see :class:`LimitSet` for use inside a loop).

    Args:
        robot: The robot.
        q: (dof,) current configuration [rad] or [m].
        dt: Period [s] (the step is a velocity) or ``None`` (the step is an increment).
        limits: The limits; ``None`` = :func:`default_limits`, ``[]`` = none.
    """
    return LimitSet(robot, limits)(q, dt)


def step_bounds(robot: Robot, q: ArrayLike, dt: float | None,
                limits: Sequence[Limit] | None = None) -> Box:
    """The combined box ``(lb, ub)`` of one step, each (dof,); never empty for joint limits."""
    s = step_constraints(robot, q, dt, limits)
    return Box(s.lb, s.ub)


def step_inequalities(robot: Robot, q: ArrayLike, dt: float | None,
                      limits: Sequence[Limit] | None = None) -> Inequalities | None:
    """The stacked ``(G, h)`` of one step, or ``None`` if no limit gives inequalities."""
    s = step_constraints(robot, q, dt, limits)
    if s.G is None or s.h is None:
        return None
    return Inequalities(s.G, s.h)
