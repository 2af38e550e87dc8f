"""Joint-space helpers, in one public place: angles modulo 2 pi, starts, projection.

Every solver family uses these (the classical iterations to clamp, the closed forms to wrap
their angles, the QP/NLP and the compiled solvers for their bounds and starts), so the rules
are written once:

- A revolute angle and the same angle plus a multiple of 2 pi are the same configuration.
  :func:`wrap_into_limits` picks the representative within the joint limits (or in
  (-pi, pi] for an unlimited joint).
- :func:`project` keeps a configuration within the limits: a revolute angle outside is first
  shifted by a multiple of 2 pi into them, and only clipped if none fits.
- :func:`distance` measures joint differences with revolute angles taken modulo 2 pi.
- :func:`wrap` is the one rule of wrapping an angle into one turn (numbers, arrays and CasADi
  expressions; the interval a parameter), which every other wrapping calls.

Each function takes the robot (reading only its public attributes) and (dof,) arrays in
[rad] (revolute) or [m] (prismatic).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, overload

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover
    from .robot import Robot

__all__ = [
    "Projector",
    "default_start",
    "difference",
    "distance",
    "project",
    "same_configuration",
    "wrap",
    "wrap_angle",
    "wrap_into_limits",
]

_TWO_PI = 2.0 * math.pi
_SLACK = 1e-12


#: The two intervals an angle can be wrapped to (:func:`wrap`).
INTERVALS = ("(-pi, pi]", "[-pi, pi)")


def wrap(x: Any, interval: str = "(-pi, pi]") -> Any:
    """Angle(s) ``x`` [rad] wrapped into one turn: the one definition every use calls.

    Args:
        x: A number, an array, or a CasADi expression (``SX``, ``MX``, ``DM``: then the
            same rule written with ``floor``/``ceil``, for compiled tasks and closed forms).
        interval: ``"(-pi, pi]"`` (angles of a configuration: :func:`wrap_angle`,
            :func:`wrap_into_limits`) or ``"[-pi, pi)"`` (differences: :func:`difference`,
            the joint tasks' errors).

    Returns:
        The wrapped angle(s): a float for a number, else the type of ``x``.

    Raises:
        InvalidInputError: An unknown ``interval`` (the message lists the valid ones).
    """
    upper = _closed_above(interval)
    if type(x).__module__.startswith("casadi"):
        import casadi as ca

        if upper:
            return x - _TWO_PI * ca.ceil((x - math.pi) / _TWO_PI)
        return x - _TWO_PI * ca.floor((x + math.pi) / _TWO_PI)
    a = np.asarray(x, dtype=float)
    if upper:
        w = math.pi - np.mod(math.pi - a, _TWO_PI)
        w = np.where(w <= -math.pi, w + _TWO_PI, w)
    else:
        w = np.remainder(a + math.pi, _TWO_PI) - math.pi
    return float(w) if np.ndim(w) == 0 else w


def _closed_above(interval: str) -> bool:
    if interval == INTERVALS[0]:
        return True
    if interval == INTERVALS[1]:
        return False
    from .exceptions import InvalidInputError

    raise InvalidInputError(f"interval must be one of {list(INTERVALS)}, got {interval!r:.40}")


@overload
def wrap_angle(x: float) -> float: ...


@overload
def wrap_angle(x: NDArray[np.float64]) -> NDArray[np.float64]: ...


def wrap_angle(x: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
    """Angle(s) ``x`` [rad] wrapped to (-pi, pi] (:func:`wrap`)."""
    return wrap(x)  # type: ignore[no-any-return]


def difference(robot: Robot, a: NDArray[np.float64], b: NDArray[np.float64]
               ) -> NDArray[np.float64]:
    """``a - b`` (dof,) with revolute differences wrapped to [-pi, pi) (:func:`wrap`)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    rev = robot.revolute
    d[..., rev] = wrap(d[..., rev], "[-pi, pi)")
    return d


def distance(robot: Robot, a: NDArray[np.float64], b: NDArray[np.float64], *,
             norm: str = "max") -> float:
    """Distance between two configurations, revolute angles modulo 2 pi.

    Args:
        robot: The robot.
        a: (dof,) configuration.
        b: (dof,) configuration.
        norm: ``"max"`` (largest joint difference) or ``"2"`` (Euclidean).
    """
    d = difference(robot, a, b)
    return float(np.max(np.abs(d))) if norm == "max" else float(np.linalg.norm(d))


def same_configuration(robot: Robot, a: NDArray[np.float64], b: NDArray[np.float64],
                       tol: float) -> bool:
    """Whether ``a`` and ``b`` agree within ``tol`` in every joint (angles modulo 2 pi)."""
    return distance(robot, a, b) <= tol


def wrap_into_limits(robot: Robot, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shift revolute angles by multiples of 2 pi into the limits (or to (-pi, pi]).

    An angle already within its limits is kept exactly; one outside is moved to the
    equivalent angle nearest to the middle of the limits (or to the finite bound), if that
    one is within them. Unlimited revolute joints are wrapped to (-pi, pi]. A new array is
    returned in every case.
    """
    lo, hi, rev = robot.lower, robot.upper, robot.revolute
    free = rev & ~np.isfinite(lo) & ~np.isfinite(hi)
    if not free.any() and bool(np.all((q >= lo - _SLACK) & (q <= hi + _SLACK))):
        return np.array(q, dtype=float)  # the common case: nothing to wrap
    fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
    turn = free & ((q <= -math.pi) | (q > math.pi))
    out = np.where(turn, wrap(q), q)  # to (-pi, pi]
    outside = rev & ~free & ((q < lo - _SLACK) | (q > hi + _SLACK))
    if outside.any():
        with np.errstate(invalid="ignore"):
            mid = np.where(fin_lo & fin_hi, 0.5 * (lo + hi), np.where(fin_lo, lo, hi))
        cand = q + _TWO_PI * np.round((mid - q) / _TWO_PI)
        ok = outside & (cand >= lo - _SLACK) & (cand <= hi + _SLACK)
        out = np.where(ok, cand, out)
    return np.asarray(out, dtype=float)


def default_start(robot: Robot) -> NDArray[np.float64]:
    """The default start (dof,): the middle of the limits.

    0, or the finite bound nearest to 0, where a joint is unlimited on one or both sides.
    """
    lo, hi = robot.lower, robot.upper
    q0 = np.clip(np.zeros(robot.dof), lo, hi)
    both = np.isfinite(lo) & np.isfinite(hi)
    q0[both] = 0.5 * (lo[both] + hi[both])
    return q0


class Projector:
    """:func:`project` with the robot's bounds read once (for use inside a loop).

    Args:
        robot: The robot.
        lower: (dof,) lower bounds (default: the joint limits).
        upper: (dof,) upper bounds (default: the joint limits).
    """

    def __init__(self, robot: Robot, lower: NDArray[np.float64] | None = None,
                 upper: NDArray[np.float64] | None = None) -> None:
        self.lower = robot.lower if lower is None else np.asarray(lower, dtype=float)
        self.upper = robot.upper if upper is None else np.asarray(upper, dtype=float)
        # revolute joints with finite limits: an angle outside is shifted by a turn first
        self._turn = robot.revolute & np.isfinite(self.lower) & np.isfinite(self.upper)
        self._any_turn = bool(self._turn.any())
        self._lo_t = np.where(self._turn, self.lower, 0.0)

    def __call__(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``q`` (dof,) brought within the bounds (a new array)."""
        lo, hi = self.lower, self.upper
        if self._any_turn:
            shifted = self._lo_t + np.mod(q - self._lo_t, _TWO_PI)
            q = np.where(self._turn & ((q < lo) | (q > hi)) & (shifted <= hi), shifted, q)
        return np.clip(q, lo, hi)


def project(robot: Robot, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``q`` (dof,) brought within the joint limits.

    Revolute angles are first shifted by multiples of 2 pi into them where possible, then
    clipped.
    """
    return Projector(robot)(np.asarray(q, dtype=float))
