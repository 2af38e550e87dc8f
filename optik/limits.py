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
import weakref
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_array, as_configuration
from .exceptions import InvalidInputError, NonFiniteError, OptikError, ShapeError
from .joints import Projector

if TYPE_CHECKING:  # pragma: no cover
    from .robot import Robot

__all__ = [
    "COLLISION_FORMS",
    "Barrier",
    "Box",
    "CollisionLimit",
    "ConfigurationLimit",
    "Inequalities",
    "JointAccelerationLimit",
    "JointPositionLimit",
    "JointVelocityLimit",
    "Limit",
    "LimitExpressions",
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
#: The solvers (weakly) that built something from a limit: told of its changes.
_USERS: weakref.WeakKeyDictionary[Any, weakref.WeakSet[Any]] = weakref.WeakKeyDictionary()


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
    #: Counts the changes of what a solver built from this limit keeps (a setter bumps it).
    _version: int = 0

    def __init__(self, name: str | None = None) -> None:
        self.name = type(self).__name__ if name is None else str(name)
        self._robot: Robot | None = None
        self._data: Any = None

    def _changed(self) -> None:
        """Record a change of a value a solver may have built in (its next step re-reads)."""
        from .tasks.base import mutated

        self._version = self._version + 1
        for user in list(_USERS.get(self, ())):
            user._limit_changed()
        mutated()

    def _used_by(self, solver: Any) -> None:
        """Let ``solver`` know of this limit's changes (``solver._limit_changed()``)."""
        _USERS.setdefault(self, weakref.WeakSet()).add(solver)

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
        self._gain = _check_gain(gain)
        self._lower_arg = None if lower is None else np.array(lower, dtype=float)
        self._upper_arg = None if upper is None else np.array(upper, dtype=float)

    @property
    def gain(self) -> float:
        """Fraction in (0, 1] of the distance to a bound that one step may cover.

        Set, it is checked as the constructor checks it, and a :class:`optik.DiffIK` using
        this limit applies it from its next step.
        """
        return self._gain

    @gain.setter
    def gain(self, value: float) -> None:
        self._gain = _check_gain(value)
        self._changed()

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


def _frozen(value: ArrayLike, shape: tuple[int, ...], name: str) -> Array:
    """A read-only copy of ``value`` checked as ``shape`` (``-1``: any length)."""
    out = as_array(value, shape, name).copy()
    out.flags.writeable = False
    return out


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
        self._A = _frozen(A, (-1, -1), "A")
        self._b = _frozen(b, (self._A.shape[0],), "b")

    @property
    def A(self) -> Array:
        """(m, dof) the rows' matrix, read-only.

        Assign a new one of the same shape to change it: a :class:`optik.DiffIK` using this
        limit applies it from its next step.
        """
        return self._A

    @A.setter
    def A(self, value: ArrayLike) -> None:
        self._A = _frozen(value, self._A.shape, "A")
        self._changed()

    @property
    def b(self) -> Array:
        """(m,) the right-hand side (read-only; assign a new one of the same shape)."""
        return self._b

    @b.setter
    def b(self, value: ArrayLike) -> None:
        self._b = _frozen(value, self._b.shape, "b")
        self._changed()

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


class JointAccelerationLimit(Limit):
    r"""Joint acceleration limits, and the braking distance to the position limits.

    Velocity level (``dt`` given), with ``v_prev`` the previous step's velocity
    (:attr:`previous_velocity`; :class:`optik.DiffIK` sets it before each step to the velocity
    it returned last):

    - ``|v - v_prev| <= a_max dt`` (the finite-difference acceleration within ``a_max``);
    - braking (Flacco et al. 2015; Del Prete 2018; Pink's ``AccelerationLimit``): after this
      step the joint must still be able to stop before its position limit at ``a_max``. With
      ``D`` the distance left to the limit, moving at ``v`` for one step and then braking
      covers ``v dt + v^2 / (2 a_max)``, so ``v <= sqrt((a_max dt)^2 + 2 a_max D) - a_max dt``
      (and symmetrically toward the lower limit) -- the exact bound of the sampled motion,
      slightly tighter than the continuous ``sqrt(2 a_max D)``.

    Where the two conflict (moving too fast toward a limit to stop in time) the acceleration
    bound wins: the joint brakes at ``a_max``. The box is a *rate* box (see the module's
    combination rule): the position limits' box is clipped into it; against the velocity
    limits it is intersected, and where they are disjoint (``v_prev`` beyond ``vmax``, e.g.
    a velocity limit lowered) the velocity limit wins. Inactive at the position level.

    Args:
        acceleration: (dof,) or scalar ``a_max`` [rad/s^2] / [m/s^2], > 0 (``inf``: none).
        lower: (dof,) or scalar lower position limits of the braking bound (default: the
            robot's).
        upper: (dof,) or scalar upper position limits (default: the robot's).
        braking: Include the braking bound.
        name: A label for the evidence in results.

    Attributes:
        previous_velocity: (dof,) ``v_prev`` [rad/s] / [m/s], or None (at rest: zeros).

    Raises:
        InvalidInputError: A limit not > 0 or NaN; on first use with a robot, the wrong shape.
    """

    rate_limit = True
    previous_velocity: Array | None

    def __init__(self, acceleration: ArrayLike, *, lower: ArrayLike | None = None,
                 upper: ArrayLike | None = None, braking: bool = True,
                 name: str | None = None) -> None:
        super().__init__(name)
        try:
            a = np.array(acceleration, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"acceleration must be numeric [rad/s^2] ({exc})") from exc
        if a.ndim > 1 or not (a > 0).all():
            raise InvalidInputError(f"acceleration must be a scalar or a (dof,) vector of "
                                    f"limits > 0 [rad/s^2] (inf: none), got {a.tolist()!r:.80}")
        if not isinstance(braking, bool | np.bool_):
            raise InvalidInputError(f"braking must be True or False, got {braking!r:.40}")
        self._a_arg = a
        self.braking = bool(braking)
        self._pos = JointPositionLimit(lower=lower, upper=upper)
        self.previous_velocity = None

    def _prepare(self, robot: Robot) -> tuple[Array, Array, Array]:
        a = _vector(self._a_arg, robot.dof, "acceleration")
        lo, hi, _ = self._pos._bind(robot)
        return a, lo, hi

    def acceleration(self, robot: Robot) -> Array:
        """(dof,) ``a_max`` on ``robot`` (a copy)."""
        return self._bind(robot)[0].copy()

    def bounds(self, robot: Robot, q: ArrayLike, dt: float | None) -> Box | None:
        """The box on ``v`` (see the class), or ``None`` at the position level.

        Raises:
            ShapeError, NonFiniteError: ``q`` (or :attr:`previous_velocity`) is not a finite
                (dof,) array.
            InvalidInputError: ``dt`` is not positive and finite.
        """
        a, lo, hi = self._bind(robot)
        qa = as_configuration(q, robot.dof)
        dt = check_dt(dt)
        if dt is None:
            return None
        vp = self.previous_velocity
        v0 = np.zeros(robot.dof) if vp is None else as_array(vp, (robot.dof,),
                                                               "previous_velocity")
        ad = a * dt
        alo, ahi = v0 - ad, v0 + ad
        if not self.braking:
            return Box(alo, ahi)
        with np.errstate(invalid="ignore"):  # inf - inf where unlimited: no bound
            up = np.sqrt(ad * ad + 2.0 * a * np.maximum(hi - qa, 0.0)) - ad
            dn = np.sqrt(ad * ad + 2.0 * a * np.maximum(qa - lo, 0.0)) - ad
        up = np.where(np.isfinite(up), up, np.inf)
        dn = np.where(np.isfinite(dn), dn, np.inf)
        ub = np.minimum(ahi, up)
        lb = np.maximum(alo, -dn)
        # cannot stop in time: brake at a_max (the acceleration bound wins)
        ub = np.maximum(ub, alo)
        lb = np.minimum(lb, ahi)
        return Box(lb, ub)

    def inequalities(self, robot: Robot, q: ArrayLike, dt: float | None) -> None:
        """None: this limit is a box only."""
        return None


# ---------------------------------------------------------------------------- q-dependent rows
@dataclass(eq=False)
class LimitExpressions:
    """What a :class:`ConfigurationLimit` writes symbolically, for a solver to compile.

    Attributes:
        key: Hashable key of the structure (equal keys: the same expressions).
        inputs: The parameter symbols (``SX``) the outputs depend on besides ``robot.q_sym``.
        names: Their names (prefixed as asked).
        outputs: The expressions (``SX`` columns or matrices) :meth:`ConfigurationLimit._fill`
            reads, in order.
        output_names: Their names.
    """

    key: tuple
    inputs: list[Any]
    names: list[str]
    outputs: list[Any]
    output_names: list[str]


class ConfigurationLimit(Limit):
    """Rows ``G(q) x <= h(q, dt)`` that depend on the configuration: barriers, collisions.

    A subclass writes once, symbolically, what its rows need from ``q``
    (:meth:`_expressions`; e.g. a constraint function and its Jacobian, or a collision
    screen), and turns those values into rows at each step (:meth:`_fill`), at most
    :meth:`max_rows` of them (the number *active* may change from step to step). A solver
    may compile the expressions into its own per-step call -- :class:`optik.DiffIK` does:
    one compiled call gives its tasks' terms and these values -- and pass the values to
    :meth:`_fill`; used alone (:meth:`inequalities`) the limit evaluates its own compiled
    function.

    The rows' labels (:meth:`labels`) name what each one stands for (a pair of bodies, a
    constraint's bound), for the evidence of a step.
    """

    #: How many outputs :meth:`_expressions` gives.
    n_outputs: int = 2

    def __init__(self, name: str | None = None) -> None:
        super().__init__(name)
        self._version = 0
        self._last_labels: list[str] | None = []

    # -- to implement
    @abstractmethod
    def max_rows(self, robot: Robot) -> int:
        """The most rows one step can have on ``robot``."""

    @abstractmethod
    def _expressions(self, robot: Robot, prefix: str) -> LimitExpressions:
        """The symbolic values the rows need, in ``robot.q_sym`` and new parameter symbols."""

    @abstractmethod
    def _parameter_values(self, robot: Robot) -> list[Array]:
        """The current values of :attr:`LimitExpressions.inputs`, in order."""

    @abstractmethod
    def _fill(self, robot: Robot, q: Array, dt: float | None, values: Sequence[Array],
              G: Array, h: Array) -> int:
        """Write the step's rows into ``G[:k]``, ``h[:k]`` and return ``k`` (<= max_rows).

        ``values`` are the outputs of :meth:`_expressions` at ``q`` (finite float64 arrays),
        ``G`` (max_rows, dof) and ``h`` (max_rows,) buffers to write into.
        """

    def structure_key(self, robot: Robot) -> tuple:
        """The key of :meth:`_expressions` on ``robot`` (what a solver's compiled call keys on)."""
        return self._expressions(robot, "").key

    def _idle(self, values: Sequence[Array]) -> bool:
        """Whether the step has no row at all (checked before :meth:`_fill`; cheap).

        A subclass whose rows are usually absent (a collision limit far from everything) says
        so here from its values, without touching the buffers; the default is False.
        """
        return False

    # -- generic
    def labels(self) -> list[str]:
        """One label per row of the last :meth:`_fill` (or :meth:`inequalities`)."""
        return list(self._last_labels or [])

    def function(self, robot: Robot) -> Any:
        """The compiled ``(q, *inputs) -> outputs`` of :meth:`_expressions` (cached)."""
        import casadi as ca

        from .build import named_function

        ex = self._expressions(robot, "")

        def build() -> Any:
            return named_function("optik_limit", [robot.q_sym, *ex.inputs],
                                  [ca.densify(o) for o in ex.outputs], ["q", *ex.names],
                                  ex.output_names, {"cse": True})

        return robot.cached_function(("limit", *ex.key), build,
                                     matrix_outputs=tuple(ex.output_names))

    def evaluate(self, robot: Robot, q: ArrayLike) -> tuple[Array, ...]:
        """The outputs of :meth:`_expressions` at ``q`` (one compiled call)."""
        qa = as_configuration(q, robot.dof)
        self._bind(robot)
        out = self.function(robot)(qa, *self._parameter_values(robot))
        return out if isinstance(out, tuple) else (out,)

    def bounds(self, robot: Robot, q: ArrayLike, dt: float | None) -> None:
        """None: this limit gives inequalities only."""
        return None

    def inequalities(self, robot: Robot, q: ArrayLike, dt: float | None
                     ) -> Inequalities | None:
        """``G x <= h`` of the step at ``q`` (the active rows), or ``None`` when there is none.

        Raises:
            ShapeError, NonFiniteError: ``q`` is not a finite (dof,) array.
            InvalidInputError: ``dt`` is not positive and finite.
        """
        qa = as_configuration(q, robot.dof)
        dt = check_dt(dt)
        vals = self.evaluate(robot, qa)
        if self._idle(vals):
            self._last_labels = []
            return None
        m = self.max_rows(robot)
        G, h = np.zeros((m, robot.dof)), np.full(m, np.inf)
        k = self._fill(robot, qa, dt, vals, G, h)
        if not k:
            return None
        return Inequalities(G[:k].copy(), h[:k].copy())


def _step_rate(gain: float, dt: float | None) -> float:
    """``gain / dt`` (velocity level) or ``gain`` (position level: an increment)."""
    return gain if dt is None else gain / dt


class Barrier(ConfigurationLimit):
    r"""A condition on the configuration kept true step by step: a control-barrier row.

    For each bound of the condition ``lbg <= g(q) <= ubg`` -- an :mod:`optik.constraints`
    constraint (the same object an NLP enforces exactly: ``PositionBox``, ``PositionBall``,
    ``HalfSpace``, ``AxisCone``, ``Gaze``, ``KeepOut``, ``Orientation``, ``Expression``), or a
    user's ``h(q) >= 0`` written in CasADi -- the margin ``b = g - lbg`` (or ``ubg - g``) may
    shrink by at most the fraction ``gain`` per step:

    .. math::  \nabla b(q)\, v\, dt \ge -\text{gain}\; b(q)
       \quad\Longleftrightarrow\quad -\nabla b\, v \le \frac{\text{gain}}{dt}\, b,

    the discrete control-barrier condition (``gamma = gain / dt`` [1/s]); at the position
    level (``dt`` None) ``-nabla b dq <= gain b``. Linearized, a margin that starts >= 0 stays
    >= 0 up to the second-order term of one step, and one that starts < 0 is driven back
    (``b`` grows). ``g`` and its Jacobian are derived once from the constraint's own
    expression and compiled; the constraint's parameters (targets, centres) and bounds are
    read at every step, so changing them rebuilds nothing. An equality row (``lbg == ubg``,
    e.g. an exact ``Gaze``) becomes the equality ``nabla g v = gain (ubg - g) / dt``.

    Args:
        condition: An :class:`optik.constraints.Constraint`, or a callable ``h(q) -> (k,)``
            CasADi expression (``q`` a (dof, 1) symbol) meaning ``h(q) >= 0``.
        gain: Fraction in (0, 1] of the margin one step may consume.
        name: A label for the evidence (default: ``Barrier(<constraint class>)``).

    Raises:
        InvalidInputError: ``condition`` is neither, ``gain`` not in (0, 1].
    """

    def __init__(self, condition: Any, *, gain: float = 0.5, name: str | None = None) -> None:
        from .constraints import Constraint, Expression

        if isinstance(condition, Constraint):
            con = condition
        elif callable(condition):
            con = Expression(condition, 0.0, np.inf)
        else:
            raise InvalidInputError(
                f"Barrier takes an optik.constraints.Constraint (PositionBox, PositionBall, "
                f"HalfSpace, AxisCone, Gaze, KeepOut, ...) or a callable h(q) -> CasADi "
                f"expression (h >= 0), got {type(condition).__name__}")
        super().__init__(name if name is not None else f"Barrier({type(con).__name__})")
        self.constraint = con
        self.gain = _check_gain(gain)

    def _prepare(self, robot: Robot) -> dict[str, Any]:
        import casadi as ca

        from .build import named_function

        con = self.constraint
        p = ca.SX.sym("p", con.n_params)
        ce = con.expression(robot, robot.q_sym, p)
        g = ce.g
        J = ca.jacobian(g, robot.q_sym)
        fn = named_function("optik_barrier", [robot.q_sym, p], [ca.densify(g), ca.densify(J)],
                            ["q", "p"], ["g", "J"], {"cse": True})
        k = int(g.shape[0])
        return {"key": ("Barrier", fn.name()), "fn": fn, "k": k, "p": p, "g": g, "J": J,
                "lbg": np.broadcast_to(np.asarray(ce.lbg, dtype=float), (k,)),
                "ubg": np.broadcast_to(np.asarray(ce.ubg, dtype=float), (k,))}

    def structure_key(self, robot: Robot) -> tuple:
        """``("Barrier", content name of the compiled g and J)``."""
        return self._bind(robot)["key"]

    def max_rows(self, robot: Robot) -> int:
        """Two per row of ``g`` (its lower and upper bounds)."""
        return 2 * int(self._bind(robot)["k"])

    def _expressions(self, robot: Robot, prefix: str) -> LimitExpressions:
        import casadi as ca

        d = self._bind(robot)
        # the same expressions in fresh symbols named for the solver's function
        p = ca.SX.sym(prefix + "p", self.constraint.n_params)
        g, J = d["fn"](robot.q_sym, p)
        return LimitExpressions(d["key"], [p], [prefix + "p"], [g, J], ["g", "J"])

    def _parameter_values(self, robot: Robot) -> list[Array]:
        return [np.asarray(self.constraint.parameters(), dtype=float).reshape(-1)]

    def _current_bounds(self, robot: Robot) -> tuple[Array, Array]:
        d = self._bind(robot)
        from .constraints import Expression

        if isinstance(self.constraint, Expression):
            return d["lbg"], d["ubg"]
        lo, hi = self.constraint.bounds()
        k = d["k"]
        return (np.broadcast_to(np.asarray(lo, dtype=float), (k,)),
                np.broadcast_to(np.asarray(hi, dtype=float), (k,)))

    def _fill(self, robot: Robot, q: Array, dt: float | None, values: Sequence[Array],
              G: Array, h: Array) -> int:
        g, J = values[0].reshape(-1), values[1].reshape(-1, robot.dof)
        lo, hi = self._current_bounds(robot)
        s = _step_rate(self.gain, dt)
        k = 0
        for i in range(g.shape[0]):
            if math.isfinite(lo[i]):
                G[k] = -J[i]
                h[k] = s * (g[i] - lo[i])
                k += 1
            if math.isfinite(hi[i]):
                G[k] = J[i]
                h[k] = s * (hi[i] - g[i])
                k += 1
        self._bounds_used = (np.array(lo), np.array(hi))
        self._last_labels = None  # named on demand (labels())
        return k

    def labels(self) -> list[str]:
        """One label per row of the last step: the barrier, the row of ``g``, its bound."""
        if self._last_labels is None:
            lo, hi = self._bounds_used
            out = []
            for i in range(lo.shape[0]):
                if math.isfinite(lo[i]):
                    out.append(f"{self.name} row {i} >= {lo[i]:.6g}")
                if math.isfinite(hi[i]):
                    out.append(f"{self.name} row {i} <= {hi[i]:.6g}")
            self._last_labels = out
        return list(self._last_labels)

    def __repr__(self) -> str:
        return f"Barrier({self.constraint!r}, gain={self.gain:g})"


def _near_pairs(*args: Any) -> Any:
    """A :class:`~optik.collision.proximity.NearPairs` (the import paid once)."""
    global _NEAR_PAIRS
    if _NEAR_PAIRS is None:
        from .collision.proximity import NearPairs

        _NEAR_PAIRS = NearPairs
    return _NEAR_PAIRS(*args)


_NEAR_PAIRS: Any = None

#: How the distance of a pair may shrink, per :class:`CollisionLimit`.
COLLISION_FORMS = ("barrier", "damper")


class CollisionLimit(ConfigurationLimit):
    r"""Collision avoidance in the step: no checked pair closer than ``margin``.

    For every checked shape pair (the robot's self pairs of :attr:`optik.Robot.collision`,
    and each link against each object of ``scene``) closer than ``influence``, one row on
    the step from the exact signed distance ``d`` (coal) and its rate at the witness points,
    ``d_dot = n^T (J(p_b) - J(p_a)) v`` (:mod:`optik.collision.proximity`):

    - ``form="barrier"`` (default; the discrete control-barrier condition, mink's
      ``CollisionAvoidanceLimit``): ``d_dot dt >= -gain (d - margin)``, i.e. one step covers
      at most the fraction ``gain`` of the distance left to the margin;
    - ``form="damper"`` (the velocity damper of Faverjon & Tournassoud, Kanoun):
      ``d_dot >= -gain (d - margin) / (influence - margin)``, ``gain`` the approach speed
      [m/s] allowed at the influence distance.

    A pair closer than ``margin`` (or penetrating) is pushed apart at the same rate. Rows
    appear and disappear as pairs come near: the step's QP takes however many there are,
    nothing rebuilt. Which pairs are near is decided by a conservative screen compiled into
    the step's one call (a pair farther than ``influence`` costs nothing more), then coal on
    the pairs it lets through.

    Args:
        scene: Obstacles (an :class:`optik.Scene` or a list of shapes), or None (self
            collisions only).
        margin: The distance every pair keeps, ``d_s`` [m] (>= 0).
        influence: Pairs farther than this ``d_i`` [m] give no row (> ``margin``).
        gain: ``"barrier"``: fraction in (0, 1]; ``"damper"``: speed [m/s] > 0.
        form: ``"barrier"`` or ``"damper"``.
        self_collision: Check the robot's self pairs too.
        geometry: ``"exact"`` (the geometry as given: coal's distances and witness points;
            a pair whose links are their capsules -- each cylinder capped by balls of its
            radius, the usual URDF links -- against such a link, a plane, a ball, a capsule
            or a box by the compiled capsule rows, whose bounds are then its exact distances
            within the URDF's rounding, at most 0.2 mm and never above them: such a step
            never leaves the compiled step),
            ``"spheres"`` (its covering balls,
            :meth:`~optik.collision.RobotCollision.spheres`: conservative, the rows against
            balls) or ``"capsules"`` (no coal in the step: the rows are the compiled capsule
            bounds of the screen and their Jacobians, one per capsule pair and one per end
            ball of a capsule, which keeps a capsule's far end away when it lies nearly
            parallel to the other one -- exact for links
            made of a cylinder with a sphere of its radius at each end against planes,
            balls, capsules, boxes and such links, a lower bound of the exact distance
            elsewhere, e.g. against a cylinder or a mesh; the fastest, never less safe).
        name: A label for the evidence.

    Attributes:
        last: The :class:`~optik.collision.proximity.NearPairs` of the last step (the pairs
            near, their distances and witness points), or None.

    Raises:
        InvalidInputError: Bad margin, influence, gain, form or geometry.
        NoCollisionGeometryError: On first use, a robot without collision geometry.
        GeometryError: A scene object allows a link the robot does not have.
    """

    def __init__(self, scene: Any = None, *, margin: float = 0.01, influence: float = 0.05,
                 gain: float = 0.5, form: str = "barrier", self_collision: bool = True,
                 geometry: str = "exact", name: str | None = None) -> None:
        from ._validate import real_number
        from .collision import Scene
        from .collision.proximity import GEOMETRIES

        super().__init__(name)
        if scene is not None and not isinstance(scene, Scene):
            try:
                scene = Scene(scene)
            except OptikError as exc:
                raise InvalidInputError(f"scene: {exc}") from exc
        self._scene = scene
        self.margin = real_number(margin, "margin [m]", minimum=0.0)
        self.influence = real_number(influence, "influence [m]", minimum=self.margin,
                                     strict=True)
        if form not in COLLISION_FORMS:
            raise InvalidInputError(f"form must be one of {list(COLLISION_FORMS)}, got "
                                    f"{form!r:.40}")
        self.form = form
        self.gain = _check_gain(gain) if form == "barrier" else real_number(
            gain, "gain (the damper's speed) [m/s]", minimum=0.0, strict=True)
        if not isinstance(self_collision, bool | np.bool_):
            raise InvalidInputError(f"self_collision must be True or False, got "
                                    f"{self_collision!r:.40}")
        self.self_collision = bool(self_collision)
        if geometry not in GEOMETRIES:
            raise InvalidInputError(f"geometry must be one of {list(GEOMETRIES)}, got "
                                    f"{geometry!r:.40}")
        self.geometry = geometry
        self.last: Any = None

    @property
    def scene(self) -> Any:
        """The obstacles (set a new scene: one of the same kinds and names rebuilds nothing)."""
        return self._scene

    @scene.setter
    def scene(self, value: Any) -> None:
        from .collision import Scene

        if value is not None and not isinstance(value, Scene):
            value = Scene(value)
        px = self._data if getattr(self, "_robot", None) is not None else None
        self._scene = value
        if px is not None and px.same_structure(value):
            px.rebind(value)
            self._params = px.screen_parameters()
        else:
            self._robot = None  # rebound (and the solvers using it rebuilt) at the next step
            self._version += 1

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_robot"] = state["_data"] = None
        state["last"] = None
        return state

    def _prepare(self, robot: Robot) -> Any:
        from .collision.proximity import Proximity

        px = Proximity(robot, self._scene, self_collision=self.self_collision,
                       geometry=self.geometry)
        self._params = px.screen_parameters()
        return px

    @property
    def proximity(self) -> Any:
        """The :class:`~optik.collision.proximity.Proximity` of the robot last used."""
        return self._data

    def structure_key(self, robot: Robot) -> tuple:
        """``("CollisionLimit", the proximity's structure)``: the key of the DiffIK's tasks.

        The task function holds the screen's bound of each pair (the obstacles' kinds and
        allowed links: :attr:`Proximity.structure
        <optik.collision.proximity.Proximity.structure>`). The compiled C step and the
        capsule rows depend on less (:attr:`Proximity.compiled_structure
        <optik.collision.proximity.Proximity.compiled_structure>`: the obstacles are run-time
        data), so a new scene of at most that many objects compiles nothing for them.
        """
        return ("CollisionLimit", self._bind(robot).structure)

    def max_rows(self, robot: Robot) -> int:
        """One per checked shape pair (or capsule pair, ``geometry="capsules"``)."""
        px = self._bind(robot)
        if self.geometry == "capsules":
            return max(len(px.items), len(px.capsule_pairs()[0]))
        if self.geometry == "exact" and px.capsule_exact.any():
            return len(px.items) + len(px.capsule_pairs()[0])
        return len(px.items)

    def _expressions(self, robot: Robot, prefix: str) -> LimitExpressions:
        import casadi as ca

        px = self._bind(robot)
        p = ca.SX.sym(prefix + "obstacles", px.parameter_size)
        lb = px.screen(p)
        low = ca.mmin(lb) if lb.shape[0] else ca.SX(np.inf)
        return LimitExpressions(("CollisionLimit", px.structure), [p], [prefix + "obstacles"],
                                [lb, low], ["lb", "min"])

    def _parameter_values(self, robot: Robot) -> list[Array]:
        self._bind(robot)
        return [self._params]

    def _idle(self, values: Sequence[Array]) -> bool:
        # nothing near (the screen's smallest bound at least the influence): the common case
        if values[1][0] >= self.influence:
            self.last = None
            return True
        return False

    def labels(self) -> list[str]:
        """One label per row of the last step: the pair, the shapes, the distance."""
        near = self.last
        if near is None or not len(near):
            return []
        if self._last_labels is None:
            px = self._data
            if self.geometry == "capsules":
                labs = [f"{' - '.join(px.pairs[p])} (capsule bound)" for p in near.pair.tolist()]
            else:  # (a pair measured by its capsules has no witness points)
                labs = [f"{' - '.join(px.pairs[p])} (capsules)" if w else lab for lab, p, w in
                        zip(px.labels(near), near.pair.tolist(),
                            np.isnan(near.point_a[:, 0]).tolist(), strict=True)]
            self._last_labels = [f"{self.name}: {lab} at {d:.4g} m" for lab, d in
                                 zip(labs, near.distance.tolist(), strict=True)]
        return list(self._last_labels)

    def _fill(self, robot: Robot, q: Array, dt: float | None, values: Sequence[Array],
              G: Array, h: Array) -> int:
        if self._idle(values):
            return 0
        px = self._data
        if self.geometry == "capsules":
            near, rates = self._bound_rows(px, q)
        elif self.geometry == "exact" and px.capsule_exact.any():
            near, rates = self._exact_rows(px, q, values[0].reshape(-1))
        else:
            near, rates = px.distance_rows(q, values[0].reshape(-1), self.influence,
                                           parameters=self._params)
        self.last = near
        k = len(near)
        if not k:
            self._last_labels = []
            return 0
        gap = near.distance - self.margin
        if self.form == "barrier":
            h[:k] = _step_rate(self.gain, dt) * gap
        else:
            h[:k] = self.gain * gap / (self.influence - self.margin)
        G[:k] = -rates
        self._last_labels = None  # named on demand (labels()): a step need not pay for it
        return k

    def _bound_rows(self, px: Any, q: Array) -> tuple[Any, Array]:
        """``geometry="capsules"``: the capsule pairs below the influence distance as rows.

        Their bounds and gradients (one compiled call, no coal; no witness points).
        """
        act, bound, rows = px.capsule_rows(q, self.influence, self._params)
        return self._capsule_near(px, act, bound), rows

    def _exact_rows(self, px: Any, q: Array, lower: Array) -> tuple[Any, Array]:
        """``geometry="exact"``: the near pairs' rows, each pair the cheapest exact way.

        A body pair whose capsules are its shapes (:attr:`Proximity.capsule_exact
        <optik.collision.proximity.Proximity.capsule_exact>`: the usual cylinder-and-balls
        links, against each other, planes, balls and capsules) from the compiled capsule
        rows (their bounds are the exact distances, with the end balls' rows); the others
        (a cylinder or a mesh obstacle, a link of boxes, ...) from coal's distances and
        witness points.
        """
        exact = px.capsule_exact
        near = lower < self.influence
        parts: list[tuple[Any, Array]] = []
        J = None  # (the collision frames' Jacobians, evaluated once for both kinds of rows)
        if (near & exact).any():
            act, bound, rows, J = px.capsule_rows_jacobians(q, self.influence, self._params)
            keep = exact[px.capsule_pairs()[0][act]]
            parts.append((self._capsule_near(px, act[keep], bound[keep]), rows[keep]))
        if (near & ~exact).any():
            parts.append(px.distance_rows(q, np.where(exact, np.inf, lower), self.influence,
                                          parameters=self._params, jacobians=J))
        if len(parts) == 1:
            return parts[0]
        (a, ra), (b, rb) = parts
        return (_near_pairs(*(np.concatenate((getattr(a, f), getattr(b, f))) for f in (
            "item", "pair", "distance", "point_a", "point_b", "normal")),
            a.screened + b.screened, a.computed + b.computed), np.concatenate((ra, rb)))

    @staticmethod
    def _capsule_near(px: Any, act: Any, bound: Any) -> Any:
        """The NearPairs of the capsule pairs ``act`` (k,) at bounds ``bound`` (k,) [m]."""
        pair = px.capsule_pairs()[0][act]
        k = act.shape[0]
        first = np.array([px._ranges[r][0] for r in pair.tolist()], dtype=np.int64)
        nan = np.full((k, 3), np.nan)
        return _near_pairs(first, pair, bound, nan, nan, nan, k, 0)

    def _rows_from_c(self, act: Any, bound: Any) -> None:
        """:attr:`last` after a step the compiled DiffIK step solved with this limit's rows.

        ``act`` (k,) the capsule pairs of its rows (``geometry="capsules"``, or ``"exact"``
        with only pairs its capsules measure exactly near), ``bound`` (k,)
        their bounds [m] (:mod:`optik.solvers.differential.cstep`): as :meth:`_fill` leaves it.
        """
        self.last = self._capsule_near(self._data, act, bound)
        self._last_labels = None if act.shape[0] else []

    def __repr__(self) -> str:
        return (f"CollisionLimit(scene={self._scene!r}, margin={self.margin:g}, "
                f"influence={self.influence:g}, gain={self.gain:g}, form={self.form!r})")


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
        labels: One label per row of :attr:`G` (``"<limit> row j"``, or what a
            :class:`ConfigurationLimit` says the row stands for: a pair of bodies, a bound), or
            ``None`` without rows.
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
    labels: tuple[str, ...] | None = None

    def row_label(self, r: int) -> str:
        """What row ``r`` of :attr:`G` stands for (its label, else ``"<limit> row j"``)."""
        if self.labels is not None and 0 <= r < len(self.labels):
            return self.labels[r]
        for nm, a, z in self.rows:
            if a <= r < z:
                return f"{nm} row {r - a}"
        return f"G row {r}"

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
    the q-dependent boxes. It reads its limits' values once: after setting a limit's
    ``gain`` or rows, make a new one (:class:`optik.DiffIK` does so itself at its next step).
    Measured on Panda with the default limits (2 shared cores): ~4 us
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

    def __call__(self, q: ArrayLike, dt: float | None, *, evidence: bool = True,
                 rows: dict[int, tuple[Array, Array, Sequence[str]]] | None = None
                 ) -> StepConstraints:
        """The combined constraints of one step at ``q`` (dof,) with period ``dt`` [s].

        Args:
            q: (dof,) current configuration [rad] or [m].
            dt: Period [s] (the step is a velocity) or ``None`` (an increment).
            evidence: Also record which limit set each bound (``lb_source``, ``ub_source``,
                ``resolved``). ``False`` leaves them ``None`` and, with only the built-in
                limits, takes a faster path (for the inner loop of a controller); the
                bounds and rows are the same.
            rows: The rows ``(G, h, labels)`` of some :class:`ConfigurationLimit` s already
                computed at this ``q`` and ``dt`` (by index in :attr:`limits`: a solver that
                evaluates their expressions in its own call), used instead of asking them.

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
        blocks: list[tuple[Any, ...]] = []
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
            if isinstance(lim, ConfigurationLimit):
                got = rows.get(i) if rows is not None else None
                if got is None:
                    ineq = lim.inequalities(robot, qa, dt)
                    got = (ineq.G, ineq.h, lim.labels()) if ineq is not None else None
                if got is not None and got[1].size:
                    blocks.append((i, lim.name, got[0], got[1], tuple(got[2])))
                continue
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
            clash = rate_lb > rate_ub  # rate boxes disjoint: the velocity limit wins
            if clash.any():
                _resolve_rates(self, qa, dt, rate_lb, rate_ub, clash)
                resolved |= clash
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
        G, h, spans, labels = self._stack(blocks)
        return StepConstraints(lb, ub, G, h, lb_src, ub_src, spans, self.names, resolved, dt,
                               labels)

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

    def _stack(self, blocks: list[tuple[Any, ...]]
               ) -> tuple[Array | None, Array | None, tuple[tuple[str, int, int], ...],
                          tuple[str, ...] | None]:
        if not blocks:  # the common case: constant rows only (stacked once) or none
            labels = None if self._G_const is None else tuple(
                f"{nm} row {j}" for nm, a, z in self._const_names for j in range(z - a))
            return self._G_const, self._h_const, self._const_names, labels
        allb = sorted(self._const_rows + blocks, key=lambda t: t[0])
        rows, k = [], 0
        labs: list[str] = []
        for blk in allb:
            name, A = blk[1], blk[2]
            rows.append((name, k, k + A.shape[0]))
            k += A.shape[0]
            labs += list(blk[4]) if len(blk) > 4 else [f"{name} row {j}"
                                                       for j in range(A.shape[0])]
        return (np.vstack([t[2] for t in allb]), np.concatenate([t[3] for t in allb]),
                tuple(rows), tuple(labs))


def _resolve_rates(ls: LimitSet, qa: Array, dt: float | None, lb: Array, ub: Array,
                   clash: NDArray[np.bool_]) -> None:
    """Where the rate boxes are disjoint, keep the velocity limits' box alone (in place).

    That happens only with an acceleration box that lies outside ``[-vmax, vmax]`` (a previous
    velocity above the velocity limit): the joint moves at the velocity limit nearest to
    where the acceleration box lies.
    """
    vlo, vhi = np.full(lb.shape, -np.inf), np.full(lb.shape, np.inf)
    for lim in ls.limits:
        if lim.rate_limit and not isinstance(lim, JointAccelerationLimit):
            box = lim.bounds(ls.robot, qa, dt)
            if box is not None:
                np.maximum(vlo, box.lower, out=vlo)
                np.minimum(vhi, box.upper, out=vhi)
    # the acceleration box is above vmax where its lower bound is: take vmax, else -vmax
    above = lb >= vhi
    x = np.where(above, vhi, vlo)
    x = np.where(np.isfinite(x), x, 0.5 * (lb + ub))
    lb[clash] = x[clash]
    ub[clash] = x[clash]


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
