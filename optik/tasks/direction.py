r"""Direction tasks: point a frame axis at a point, or along a direction, the roll left free.

Both tasks have the same two-row residual, written in the driven frame's own coordinates.
With ``a`` the unit axis (frame coordinates), ``u`` the unit direction it should take
(frame coordinates: ``u = R^T d`` for :class:`AxisAlignTask`, ``u = R^T (x - p) / |x - p|``
for :class:`LookAtTask`) and ``b_1, b_2`` a fixed orthonormal basis of the plane normal to
``a``:

.. math::  e = \frac{\theta}{\sin\theta}\,\bigl[\,b_1 \cdot (a \times u),\;
           b_2 \cdot (a \times u)\,\bigr],\qquad \theta = \angle(a, u),

the rotation vector that turns ``a`` onto ``u`` (the shortest rotation, about ``a x u``,
which lies in the plane of ``b_1, b_2``), in components: ``|e| = theta`` [rad], zero only
when the axis points where it should (an anti-parallel axis is the one singular point).
The rotation about ``a`` does not enter: the Jacobian ``J = -de/dq`` (exact, by automatic
differentiation) has rank 2, and the roll is free for the other tasks. Target minus current,
as every task (:mod:`optik.tasks.base`): a QP drives ``J v = K e``.

Both are soft tasks (``DiffIK(robot, [task, ...])``) or hard ones (``equality=[task]``: two
equality rows), and, through :meth:`~optik.tasks.Task.symbolic`, NLP residuals.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array
from ..exceptions import InvalidInputError
from .base import Expressions, _scalar_weight, _ScalarWeight, structural
from .frame import _check_frame_name, resolve_frame

if TYPE_CHECKING:  # pragma: no cover
    from ..robot import Robot

__all__ = ["AxisAlignTask", "LookAtTask"]

FArr = NDArray[np.float64]


def _unit3(x: ArrayLike, name: str) -> FArr:
    v = np.array(as_array(x, (3,), name), dtype=float)
    n = float(np.linalg.norm(v))
    if not (n > 1e-12 and math.isfinite(n)):
        raise InvalidInputError(f"{name} must be a finite nonzero (3,) vector, got "
                                f"{v.tolist()}")
    return v / n


def _check_axis(task: Any, axis: Any, name: str) -> tuple[float, float, float]:
    a = _unit3(axis, name)
    return (float(a[0]), float(a[1]), float(a[2]))


def perpendicular_basis(a: FArr) -> tuple[FArr, FArr]:
    """Two unit vectors completing the unit vector ``a`` to a right-handed orthonormal basis."""
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    b1 = np.cross(a, e)
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(a, b1)


def direction_residual(a: FArr, u: Any) -> Any:
    """The two-row residual (see the module) of the unit axis ``a`` toward ``u`` (CasADi)."""
    b1, b2 = perpendicular_basis(a)
    w = ca.cross(ca.DM(a), u)
    s2 = ca.dot(w, w)
    c = ca.dot(ca.DM(a), u)
    s = ca.sqrt(s2 + 1e-300)
    # theta / sin(theta): its series near the aligned axis, the ratio elsewhere
    k = ca.if_else(ca.logic_and(s < 1e-4, c > 0), 1.0 + s2 / 6.0,
                   ca.atan2(s, c) / ca.fmax(s, 1e-12))
    return k * ca.vertcat(ca.dot(ca.DM(b1), w), ca.dot(ca.DM(b2), w))


class _DirectionTask(_ScalarWeight):
    """Shared: the frame, the axis, a scalar weight on both rows, the 3-vector target."""

    frame = structural(_check_frame_name)
    axis = structural(_check_axis)
    _target_name = "direction"

    def __init__(self, target: ArrayLike, axis: ArrayLike, frame: str | None, *,
                 weight: float, gain: float) -> None:
        super().__init__(gain=gain)
        self.frame = frame
        self.axis = axis
        self._set_target(target)
        self._w = _scalar_weight(weight)

    def _set_target(self, value: ArrayLike) -> None:
        raise NotImplementedError

    def _structure(self, robot: Robot) -> tuple:
        return (resolve_frame(robot, self.frame), self.axis)

    def _raw_weights(self, robot: Robot) -> FArr:
        return np.full(2, float(self._w[0]))

    def _parameter_specs(self, robot: Robot) -> list[tuple[str, tuple[int, int]]]:
        return [(self._target_name, (3, 1))]

    def angle(self, robot: Robot, q: ArrayLike) -> float:
        """The angle [rad] between the axis and where it should point, at ``q`` (dof,)."""
        e = self.evaluate(robot, q)[0]
        return float(np.linalg.norm(e)) / max(float(self._w[0]), 1e-300)


class AxisAlignTask(_DirectionTask):
    """Align a frame axis with a direction of the base frame, the rotation about it free.

    Args:
        direction: (3,) the direction in the base frame (normalized; settable as
            ``task.direction`` or ``task.target``: nothing rebuilt).
        axis: (3,) the axis in the frame's own coordinates (default z).
        frame: The frame (default: the robot's tip).
        weight: Weight of both rows (> 0).
        gain: QP task gain ``K`` [1/s].

    The residual is the rotation vector turning the axis onto the direction (two rows, in
    the frame's coordinates; see :mod:`optik.tasks.direction`), ``|e| = angle`` [rad].

    Raises:
        InvalidInputError: A zero or non-finite direction or axis, a bad weight or gain.
    """

    _target_name = "direction"

    def __init__(self, direction: ArrayLike, axis: ArrayLike = (0.0, 0.0, 1.0),
                 frame: str | None = None, *, weight: float = 1.0, gain: float = 1.0) -> None:
        super().__init__(direction, axis, frame, weight=weight, gain=gain)

    def _set_target(self, value: ArrayLike) -> None:
        self._d = _unit3(value, "direction").reshape(3, 1)

    @property
    def direction(self) -> FArr:
        """(3,) unit direction in the base frame (settable)."""
        return self._d.reshape(3).copy()

    @direction.setter
    def direction(self, value: ArrayLike) -> None:
        self._set_target(value)

    target = direction

    def _parameter_values(self, robot: Robot) -> list[FArr]:
        return [self._d]

    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        f = resolve_frame(robot, self.frame)
        (d,) = params
        R = robot.fk_expr(f)[:3, :3]
        return Expressions(direction_residual(np.array(self.axis), ca.mtimes(R.T, d)))

    def __repr__(self) -> str:
        return (f"AxisAlignTask(direction={self.direction.tolist()}, axis={list(self.axis)}, "
                f"frame={self.frame!r}, weight={self.weight:g})")


class LookAtTask(_DirectionTask):
    """Point a frame axis at a point of the base frame (a camera's gaze), the roll free.

    Args:
        point: (3,) the point in the base frame [m] (settable as ``task.point`` or
            ``task.target``: nothing rebuilt).
        axis: (3,) the axis in the frame's own coordinates (default z, a camera's optical
            axis).
        frame: The frame (default: the robot's tip).
        weight: Weight of both rows (> 0).
        gain: QP task gain ``K`` [1/s].

    The residual is the rotation vector turning the axis onto the ray from the frame's
    origin to the point (two rows, frame coordinates; see :mod:`optik.tasks.direction`); it
    depends on the frame's position too, which the Jacobian accounts for. Undefined with the
    frame's origin on the point.

    Raises:
        InvalidInputError: A non-finite point, a zero or non-finite axis, a bad weight or gain.
    """

    _target_name = "point"

    def __init__(self, point: ArrayLike, axis: ArrayLike = (0.0, 0.0, 1.0),
                 frame: str | None = None, *, weight: float = 1.0, gain: float = 1.0) -> None:
        super().__init__(point, axis, frame, weight=weight, gain=gain)

    def _set_target(self, value: ArrayLike) -> None:
        self._x = np.array(as_array(value, (3,), "point"), dtype=float).reshape(3, 1)

    @property
    def point(self) -> FArr:
        """(3,) the point in the base frame [m] (settable)."""
        return self._x.reshape(3).copy()

    @point.setter
    def point(self, value: ArrayLike) -> None:
        self._set_target(value)

    target = point

    def _parameter_values(self, robot: Robot) -> list[FArr]:
        return [self._x]

    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        f = resolve_frame(robot, self.frame)
        (x,) = params
        T = robot.fk_expr(f)
        v = ca.mtimes(T[:3, :3].T, x - T[:3, 3])
        u = v / ca.sqrt(ca.dot(v, v) + 1e-24)
        return Expressions(direction_residual(np.array(self.axis), u))

    def __repr__(self) -> str:
        return (f"LookAtTask(point={self.point.tolist()}, axis={list(self.axis)}, "
                f"frame={self.frame!r}, weight={self.weight:g})")
