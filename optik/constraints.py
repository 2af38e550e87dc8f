"""Hard constraints for nonlinear-program IK: one small class per geometric condition.

A constraint is made without a robot and only evaluated against one (as Drake's
inverse-kinematics constraints are): the frame names it refers to are checked when it is
evaluated (:class:`~optik.exceptions.FrameNotFoundError`), everything else when it is made.

Every constraint offers two independent views of the same condition:

* :meth:`Constraint.expression` -- the smooth CasADi form ``lbg <= g(q, p) <= ubg`` for a
  nonlinear program, written in the given symbol ``q`` (``SX`` or ``MX``);
* :meth:`Constraint.violation` -- how far a numeric ``q`` is from satisfying it, computed in
  numpy from :meth:`optik.Robot.fk` (not from the CasADi expression), in the constraint's own
  unit (metres or radians); 0 when satisfied. A solver's success check uses this one.

Design: *build once, re-solve with new values*. What an instance holds is split in three:

* **structure** (:meth:`Constraint.structure`): the constraint type, its frames, the link
  axes and link points attached to the robot, and the mode (an exact equality when an angle
  is 0). A nonlinear program is built once per robot and list of structures.
* **parameters** ``p`` (:meth:`Constraint.parameters`): the targets and the environment --
  target rotations and positions, directions, centres, normals -- enter ``g`` as a symbol.
* **bounds** (:meth:`Constraint.bounds`): scalar thresholds -- box limits, squared radii,
  cosines of angles, offsets -- are the numeric ``lbg``/``ubg`` a nonlinear-program solver
  takes at every call.

Two constraints with equal :meth:`~Constraint.structure` share one ``g(q, p)``; solving with
the other's values only needs its :meth:`~Constraint.parameters` and
:meth:`~Constraint.bounds`. Every ``g`` is smooth where it matters: an angle limit is a
cosine (``trace(R_dᵀR) >= 1 + 2 cos θ``, ``(R a)·d >= cos θ``), never an ``acos``; an angle of
exactly 0 switches to a full-rank equality (a rotation vector, or the components orthogonal
to a direction) instead of an inequality at the maximum of a cosine, where the gradient
vanishes.

Example:
    >>> import numpy as np, optik
    >>> from optik.constraints import PositionBox, AxisCone
    >>> robot = optik.robots.load("panda")
    >>> box = PositionBox([0.3, -0.1, 0.2], [0.5, 0.1, 0.6])
    >>> cone = AxisCone([0, 0, 1], [0, 0, -1], np.radians(10))
    >>> v = box.violation(robot, np.zeros(7))          # metres outside the box
    >>> g, lbg, ubg, p, p_value = cone.expression(robot, robot.q_sym)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import (
    as_array,
    as_configuration,
    frame_name,
    real_array,
    rigid_transform,
    rotation_matrix,
)
from .exceptions import InvalidInputError, ShapeError
from .robot import Robot
from .spatial import angle_between, pose_distance, sym

__all__ = [
    "AxisCone",
    "Constraint",
    "ConstraintExpression",
    "Expression",
    "Gaze",
    "HalfSpace",
    "KeepOut",
    "Orientation",
    "PoseEquality",
    "PositionBall",
    "PositionBox",
]

FloatArray = NDArray[np.float64]
Sym = Any  # casadi SX or MX
_INF = math.inf
#: The largest finite length a constraint takes [m]: positions, centres, radii, offsets and
#: box corners; the squares the program forms then stay finite (an infinite box side is
#: allowed where it means "no bound").
MAX_LENGTH = 1e100


class ConstraintExpression(NamedTuple):
    """The CasADi form of a constraint: ``lbg <= g(q, p) <= ubg``.

    Attributes:
        g: (k, 1) CasADi expression in ``q`` and ``p`` (the type of ``q``: SX or MX).
        lbg: (k,) lower bounds (``-inf`` where none).
        ubg: (k,) upper bounds (``+inf`` where none).
        p: (n_p, 1) parameter symbol (the one passed in, or a new one); n_p may be 0.
        p_value: (n_p,) the constraint's current parameter values.
    """

    g: Sym
    lbg: FloatArray
    ubg: FloatArray
    p: Sym
    p_value: FloatArray


# --------------------------------------------------------------------------- validation
def _length_bounded(a: FloatArray, name: str, *, infinite: bool = False) -> FloatArray:
    """``a`` with every finite entry within ``MAX_LENGTH`` [m] (``infinite``: +-inf allowed)."""
    fin = np.isfinite(a)
    if (not infinite and not fin.all()) or (np.abs(a[fin]) > MAX_LENGTH).any():
        raise InvalidInputError(
            f"{name} must hold lengths within +-{MAX_LENGTH:g} m"
            + (" (or +-inf)" if infinite else "") + f", got {np.asarray(a).tolist()!r:.80}")
    return a


def _vec3(x: ArrayLike, name: str) -> FloatArray:
    return _length_bounded(as_array(x, (3,), name), name)


def _unit(x: ArrayLike, name: str) -> FloatArray:
    v = _vec3(x, name)
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise InvalidInputError(f"{name} must be a nonzero (3,) vector, got {v.tolist()}")
    return v / n


def _angle(x: float, name: str) -> float:
    a = float(as_array(x, (), name))
    if not 0.0 <= a <= math.pi:
        raise InvalidInputError(f"{name} must be in [0, pi] rad, got {a}")
    return a


def _positive(x: float, name: str) -> float:
    r = float(as_array(x, (), name))
    if not 0.0 < r <= MAX_LENGTH:
        raise InvalidInputError(f"{name} must be > 0 and <= {MAX_LENGTH:g} m, got {r}")
    return r


def _rotation(R: ArrayLike, name: str) -> FloatArray:
    return rotation_matrix(R, name)


def _transform(T: ArrayLike, name: str) -> FloatArray:
    return rigid_transform(T, name)


def _frame_name(frame: object, name: str = "frame") -> str | None:
    return frame_name(frame, name)


def _points(points: object) -> tuple[tuple[str | None, FloatArray], ...]:
    """``points`` as ((frame, offset (3,)), ...): at least one link point."""
    if points is None or isinstance(points, (str, bytes)):
        raise InvalidInputError(
            "points must be a non-empty list of (frame, (3,) offset) pairs, e.g. "
            "[('tool', (0, 0, 0))]")
    try:
        items = list(points)  # type: ignore[call-overload]
    except TypeError as exc:
        raise InvalidInputError(
            "points must be a non-empty list of (frame, (3,) offset) pairs") from exc
    if not items:
        raise InvalidInputError("points must contain at least one (frame, offset) pair")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, (tuple, list)) or len(item) != 2:
            raise InvalidInputError(
                f"points[{i}] must be a (frame, (3,) offset) pair, got {item!r}")
        out.append((_frame_name(item[0], f"points[{i}][0]"),
                    _vec3(item[1], f"points[{i}][1]")))
    return tuple(out)


def _perp_basis(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors completing the unit vector ``a`` to an orthonormal basis."""
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    b1 = np.cross(a, e)
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(a, b1)


def _vector_angle(u: FloatArray, v: FloatArray) -> float:
    """Angle [rad] in [0, pi] between two nonzero vectors (atan2 form: accurate near 0)."""
    return float(math.atan2(np.linalg.norm(np.cross(u, v)), float(np.dot(u, v))))


def _sym_like(q: Sym, name: str, n: int) -> Sym:
    return (ca.MX if isinstance(q, ca.MX) else ca.SX).sym(name, n)


def _fk_sym(robot: Robot, frame: str | None, q: Sym) -> Sym:
    """The (4, 4) pose of ``frame`` as an expression in ``q`` (SX or MX)."""
    return robot.function("fk", frame).function(q)


def _point_sym(robot: Robot, frame: str | None, offset: FloatArray, q: Sym) -> Sym:
    T = _fk_sym(robot, frame, q)
    return T[:3, 3] + ca.mtimes(T[:3, :3], ca.DM(offset))


def _point_num(robot: Robot, frame: str | None, offset: FloatArray, q: FloatArray) -> FloatArray:
    T = robot.fk(q, frame)
    return T[:3, 3] + T[:3, :3] @ offset


# --------------------------------------------------------------------------- base class
class Constraint:
    """Base class: a hard condition ``lbg <= g(q, p) <= ubg`` on the configuration.

    Subclasses define :meth:`_g` (the expression), :meth:`parameters`, :meth:`bounds`,
    :meth:`structure` and :meth:`violation`.
    """

    #: Number of parameters (length of :meth:`parameters`).
    n_params: int = 0
    #: Whether a nonlinear program puts the constraint's second derivatives in the Hessian
    #: of its Lagrangian (``False``: the rows are linearised at every step, for a row whose
    #: exact Hessian costs more than it helps, e.g. a sum over hundreds of ball pairs).
    curvature: bool = True

    def structure(self) -> tuple:
        """Hashable key of what fixes the form of ``g``: equal keys share one NLP."""
        raise NotImplementedError

    def parameters(self) -> FloatArray:
        """(n_params,) the current values of the parameter symbol ``p``."""
        return np.zeros(0)

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """(lbg (k,), ubg (k,)): the current numeric bounds of ``g``."""
        raise NotImplementedError

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        raise NotImplementedError

    def expression(self, robot: Robot, q: Sym, p: Sym | None = None) -> ConstraintExpression:
        """The CasADi form ``lbg <= g(q, p) <= ubg`` of the constraint.

        Args:
            robot: The robot whose frames the constraint refers to.
            q: (dof, 1) CasADi symbol or expression (``SX`` or ``MX``), e.g.
                :attr:`optik.Robot.q_sym`.
            p: (n_params, 1) parameter symbol of the same type, e.g. a slice of an NLP's
                parameter vector (default: a new symbol named after the class).

        Returns:
            A :class:`ConstraintExpression` ``(g, lbg, ubg, p, p_value)``.

        Raises:
            FrameNotFoundError: A frame of the constraint is not in ``robot``.
            ShapeError: ``q`` or ``p`` has the wrong shape.
        """
        if q.shape != (robot.dof, 1):
            raise ShapeError("q", f"({robot.dof}, 1)", q.shape)
        if p is None:
            p = _sym_like(q, "p_" + type(self).__name__, self.n_params)
        elif p.shape != (self.n_params, 1):
            raise ShapeError("p", f"({self.n_params}, 1)", p.shape)
        g = ca.vec(self._g(robot, q, p))
        lbg, ubg = self.bounds()
        return ConstraintExpression(g, lbg, ubg, p, self.parameters())

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """How far ``q`` is from satisfying the constraint, in its unit (m or rad); 0 if it does.

        Computed from :meth:`optik.Robot.fk` in numpy, independently of :meth:`expression`.

        Args:
            robot: The robot.
            q: (dof,) joint positions.

        Raises:
            FrameNotFoundError: A frame of the constraint is not in ``robot``.
            ShapeError: ``q`` is not (dof,).
        """
        raise NotImplementedError

    def _q(self, robot: Robot, q: ArrayLike) -> FloatArray:
        return as_configuration(q, robot.dof)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(structure={self.structure()[1:]}, n_params={self.n_params})"


# --------------------------------------------------------------------------- position
class PositionBox(Constraint):
    """The origin of a frame inside an axis-aligned box of the base frame.

    ``lower <= p(q) <= upper`` componentwise; ``lower == upper`` on an axis makes it an
    equality on that axis; ``-inf``/``+inf`` leave an axis free.

    Args:
        lower: (3,) lower corner [m] (``-inf`` allowed).
        upper: (3,) upper corner [m] (``+inf`` allowed); ``lower <= upper``.
        frame: Frame name (default: the robot's tip).

    Violation: Euclidean distance [m] from the frame origin to the box.
    """

    n_params = 0

    def __init__(self, lower: ArrayLike, upper: ArrayLike, frame: str | None = None) -> None:
        lo, hi = real_array(lower, "lower"), real_array(upper, "upper")
        for name, a in (("lower", lo), ("upper", hi)):
            if a.shape != (3,):
                raise ShapeError(name, "(3,)", a.shape)
            if np.isnan(a).any():
                raise InvalidInputError(f"{name} must not contain NaN")
            _length_bounded(a, name, infinite=True)
        self.lower = lo.copy()
        self.upper = hi.copy()
        if (self.lower > self.upper).any():
            raise InvalidInputError(
                f"lower must be <= upper componentwise, got {self.lower} and {self.upper}")
        if np.isposinf(self.lower).any() or np.isneginf(self.upper).any():
            raise InvalidInputError("lower cannot be +inf and upper cannot be -inf")
        self.frame = _frame_name(frame)

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        return ("PositionBox", self.frame)

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` [m]."""
        return self.lower.copy(), self.upper.copy()

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        return _fk_sym(robot, self.frame, q)[:3, 3]

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """Distance [m] from the frame origin to the box (0 inside)."""
        x = robot.fk(self._q(robot, q), self.frame)[:3, 3]
        d = np.maximum(np.maximum(self.lower - x, x - self.upper), 0.0)
        return math.hypot(*d.tolist())  # no overflow for a box far away


class PositionBall(Constraint):
    """The origin of a frame inside a ball: ``|p(q) - center|² <= radius²``.

    Args:
        center: (3,) centre in the base frame [m] (a parameter).
        radius: Radius [m], > 0.
        frame: Frame name (default: the robot's tip).

    Violation: ``max(0, |p - center| - radius)`` [m].
    """

    n_params = 3

    def __init__(self, center: ArrayLike, radius: float, frame: str | None = None) -> None:
        self.center = _vec3(center, "center")
        self.radius = _positive(radius, "radius")
        self.frame = _frame_name(frame)

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        return ("PositionBall", self.frame)

    def parameters(self) -> FloatArray:
        """``center`` (3,) [m]."""
        return self.center.copy()

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(-inf, radius²)`` [m²]."""
        return np.array([-_INF]), np.array([self.radius**2])

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        d = _fk_sym(robot, self.frame, q)[:3, 3] - p
        return ca.dot(d, d)

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """``max(0, |p - center| - radius)`` [m]."""
        x = robot.fk(self._q(robot, q), self.frame)[:3, 3]
        return max(0.0, float(np.linalg.norm(x - self.center)) - self.radius)


# --------------------------------------------------------------------------- orientation
class Orientation(Constraint):
    """The rotation of a frame within an angle of a target rotation.

    The rotation distance ``|log(R_dᵀ R(q))| <= max_angle``, written smoothly as
    ``trace(R_dᵀ R(q)) >= 1 + 2 cos(max_angle)``. With ``max_angle == 0`` it is the exact
    equality ``log(R_d R(q)ᵀ) = 0`` (3 rows, full rank) instead.

    Args:
        R: (3, 3) target rotation in the base frame (a parameter).
        max_angle: Largest rotation distance [rad], in [0, pi].
        frame: Frame name (default: the robot's tip).

    Violation: ``max(0, angle(R_d, R) - max_angle)`` [rad].
    """

    n_params = 9

    def __init__(self, R: ArrayLike, max_angle: float, frame: str | None = None) -> None:
        self.R = _rotation(R, "R")
        self.max_angle = _angle(max_angle, "max_angle")
        self.frame = _frame_name(frame)

    @property
    def _exact(self) -> bool:
        return self.max_angle == 0.0

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        return ("Orientation", self.frame, self._exact)

    def parameters(self) -> FloatArray:
        """``R`` (9,), column-major."""
        return self.R.flatten(order="F")

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Equality rows (exact) or ``(1 + 2 cos(max_angle), inf)`` on the trace."""
        if self._exact:
            return np.zeros(3), np.zeros(3)
        return np.array([1.0 + 2.0 * math.cos(self.max_angle)]), np.array([_INF])

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        R = _fk_sym(robot, self.frame, q)[:3, :3]
        Rd = ca.reshape(p, 3, 3)
        if self._exact:
            return sym.orientation_error(R, Rd, "rotvec")
        return ca.dot(Rd, R)  # trace(Rd^T R)

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """``max(0, angle(R_d, R) - max_angle)`` [rad]."""
        R = robot.fk(self._q(robot, q), self.frame)[:3, :3]
        return max(0.0, angle_between(self.R, R) - self.max_angle)


class AxisCone(Constraint):
    """A frame axis within an angle of a direction: ``(R(q) a) · d >= cos(max_angle)``.

    The rotation about the axis is free. With ``max_angle == 0`` it is the exact equality
    ``R(q) a = d``, written as the two components of ``R(q) a`` orthogonal to ``d`` equal to 0
    plus ``(R(q) a) · d >= 0`` (full rank).

    Args:
        axis: (3,) axis in the frame's coordinates (normalised; part of the structure).
        direction: (3,) direction in the base frame (normalised; a parameter).
        max_angle: Half-angle of the cone [rad], in [0, pi].
        frame: Frame name (default: the robot's tip).

    Violation: ``max(0, angle(R a, d) - max_angle)`` [rad].
    """

    n_params = 9

    def __init__(self, axis: ArrayLike, direction: ArrayLike, max_angle: float,
                 frame: str | None = None) -> None:
        self.axis = _unit(axis, "axis")
        self.direction = _unit(direction, "direction")
        self.max_angle = _angle(max_angle, "max_angle")
        self.frame = _frame_name(frame)

    @property
    def _exact(self) -> bool:
        return self.max_angle == 0.0

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        return ("AxisCone", self.frame, tuple(self.axis.tolist()), self._exact)

    def parameters(self) -> FloatArray:
        """``[d, b1, b2]`` (9,): the direction and two unit vectors orthogonal to it."""
        b1, b2 = _perp_basis(self.direction)
        return np.concatenate([self.direction, b1, b2])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(cos(max_angle), inf)`` on the cosine, or the exact rows."""
        if self._exact:
            return np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, _INF])
        return np.array([math.cos(self.max_angle)]), np.array([_INF])

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        n = ca.mtimes(_fk_sym(robot, self.frame, q)[:3, :3], ca.DM(self.axis))
        c = ca.dot(n, p[0:3])
        if self._exact:
            return ca.vertcat(ca.dot(n, p[3:6]), ca.dot(n, p[6:9]), c)
        return c

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """``max(0, angle(R a, d) - max_angle)`` [rad]."""
        R = robot.fk(self._q(robot, q), self.frame)[:3, :3]
        return max(0.0, _vector_angle(R @ self.axis, self.direction) - self.max_angle)


class Gaze(Constraint):
    """A frame axis pointing at a point: the ray from the frame origin along ``R(q) a``.

    With ``v = point - p(q)`` and ``n = R(q) a``: exact gaze (``max_angle == 0``): the two
    components of ``v`` orthogonal to the axis are 0 and ``n · v >= 0`` (full rank); with a
    cone half-angle: ``n · v - cos(max_angle) |v| >= 0`` [m] (Drake's
    ``GazeTargetConstraint`` with a cone).

    Args:
        axis: (3,) axis in the frame's coordinates (normalised; part of the structure).
        point: (3,) target point in the base frame [m] (a parameter).
        frame: Frame name (default: the robot's tip).
        max_angle: Cone half-angle [rad] in [0, pi] (default 0: exact).

    Violation: ``max(0, angle(n, v) - max_angle)`` [rad] (0 when the frame origin is at the
    point).
    """

    n_params = 3

    def __init__(self, axis: ArrayLike, point: ArrayLike, frame: str | None = None, *,
                 max_angle: float = 0.0) -> None:
        self.axis = _unit(axis, "axis")
        self.point = _vec3(point, "point")
        self.frame = _frame_name(frame)
        self.max_angle = _angle(max_angle, "max_angle")

    @property
    def _exact(self) -> bool:
        return self.max_angle == 0.0

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        return ("Gaze", self.frame, tuple(self.axis.tolist()), self._exact)

    def parameters(self) -> FloatArray:
        """``point`` (3,) [m]."""
        return self.point.copy()

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Exact rows ``[0, 0, 0] <= g <= [0, 0, inf]``, or ``(0, inf)`` for the cone [m]."""
        if self._exact:
            return np.zeros(3), np.array([0.0, 0.0, _INF])
        return np.array([0.0]), np.array([_INF])

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        T = _fk_sym(robot, self.frame, q)
        R = T[:3, :3]
        v = p - T[:3, 3]
        n = ca.mtimes(R, ca.DM(self.axis))
        if self._exact:
            b1, b2 = _perp_basis(self.axis)
            return ca.vertcat(ca.dot(ca.mtimes(R, ca.DM(b1)), v),
                              ca.dot(ca.mtimes(R, ca.DM(b2)), v), ca.dot(n, v))
        return ca.dot(n, v) - math.cos(self.max_angle) * ca.sqrt(ca.dot(v, v))

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """``max(0, angle(R a, point - p) - max_angle)`` [rad]."""
        T = robot.fk(self._q(robot, q), self.frame)
        v = self.point - T[:3, 3]
        if float(np.linalg.norm(v)) == 0.0:
            return 0.0
        return max(0.0, _vector_angle(T[:3, :3] @ self.axis, v) - self.max_angle)


# --------------------------------------------------------------------------- link points
class KeepOut(Constraint):
    """Link points outside spheres: ``|x_j(q) - c_i| >= r_i`` for each point and sphere.

    One constraint for any number of spheres and points, written as one vectorised
    expression over the points' kinematics (each frame's evaluated once in the program):

    * ``influence=None`` (default): one row per sphere and point, the exact
      ``|x_j - c_i|^2 >= r_i^2``;
    * ``influence=delta`` [m]: a single row for the whole set (Drake's
      ``MinimumDistanceLowerBoundConstraint``): ``sum_ij phi(u_ij) <= 1/2`` with
      ``u_ij = (|x_j - c_i|^2 - r_i^2) / ((r_i + delta)^2 - r_i^2)`` (0 on a sphere, 1 at
      ``delta`` outside it) and the smoothed hinge ``phi(u) = 0`` for ``u >= 1``,
      ``(1 - u)^2 / 2`` on ``[0, 1)``, ``1/2 - u`` below 0. A pair inside its sphere makes the
      row infeasible; pairs farther than ``delta`` do not enter it. It is conservative (two
      pairs near their spheres at once may be refused while both are outside), and one row
      keeps the program small for hundreds of spheres.

    Args:
        center: (3,) centre, or (N, 3) centres of N spheres, in the base frame [m] (a
            parameter).
        radius: Sphere radius [m], > 0, or (N,) radii (pad them by the link's own radius).
        points: Link points, a non-empty list of ``(frame, offset)`` pairs: ``offset`` (3,)
            [m] in the frame's coordinates (``frame`` None: the robot's tip).
        influence: ``None`` (exact rows), or the influence distance ``delta`` > 0 [m] of the
            single aggregated row.

    Attributes:
        center: (3,) as given for one sphere, else (N, 3).
        radius: A float for one sphere given as a number, else (N,).

    Violation: the largest ``max(0, r_i - |x_j - c_i|)`` [m] over the points and spheres (the
    exact condition, in both forms).
    """

    def __init__(self, center: ArrayLike, radius: ArrayLike, *,
                 points: Sequence[tuple[str | None, ArrayLike]],
                 influence: float | None = None) -> None:
        c = real_array(center, "center") if not isinstance(center, (str, bytes)) else None
        if c is not None and c.ndim == 2:
            if c.shape[0] < 1 or c.shape[1] != 3:
                raise ShapeError("center", "(3,) or (N, 3) with N >= 1", c.shape)
            centers = _length_bounded(as_array(c, c.shape, "center"), "center")
        else:
            centers = _vec3(center, "center").reshape(1, 3)
        n = centers.shape[0]
        if np.ndim(radius) == 0:
            r = _positive(radius, "radius")  # type: ignore[arg-type]
            radii = np.full(n, r)
        else:
            radii = as_array(radius, (n,), "radius")
            for i, ri in enumerate(radii):
                _positive(ri, f"radius[{i}]")
        self._centers, self._radii = centers, radii
        self.center = centers[0].copy() if c is None or c.ndim != 2 else centers.copy()
        self.radius = float(radii[0]) if np.ndim(radius) == 0 and n == 1 else radii.copy()
        self.points = _points(points)
        self.influence = None if influence is None else _positive(influence, "influence")
        self.n_params = (5 if self.aggregated else 3) * n

    @property
    def aggregated(self) -> bool:
        """Whether the set is one row (``influence`` given) rather than one per pair."""
        return self.influence is not None

    @property
    def n_spheres(self) -> int:
        """The number of spheres N."""
        return int(self._centers.shape[0])

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        pts = tuple((f, tuple(o.tolist())) for f, o in self.points)
        if self.aggregated:
            return ("KeepOut", pts, self.n_spheres, "aggregated")
        return ("KeepOut", pts) if self.n_spheres == 1 else ("KeepOut", pts, self.n_spheres)

    def parameters(self) -> FloatArray:
        """The centres (3N,) [m]; aggregated, then ``r_i^2`` (N,) and the scales (N,).

        The scale of sphere i is ``1 / (delta (2 r_i + delta))`` [1/m^2].
        """
        c = self._centers.ravel()
        if not self.aggregated:
            return c.copy()
        d = float(self.influence)  # type: ignore[arg-type]
        r = self._radii
        return np.concatenate([c, r * r, 1.0 / (d * (2.0 * r + d))])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(r_i^2, inf)`` [m^2] per sphere and point, or ``(-inf, 1/2)`` aggregated."""
        if self.aggregated:
            return np.array([-_INF]), np.array([0.5])
        k = len(self.points)
        return np.repeat(self._radii**2, k), np.full(k * self.n_spheres, _INF)

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        n = self.n_spheres
        X = [_point_sym(robot, f, o, q) for f, o in self.points]
        if n == 1 and not self.aggregated:
            rows = []
            for x in X:
                d = x - p
                rows.append(ca.dot(d, d))
            return ca.vertcat(*rows)
        # vectorised: a few matrix operations for all spheres, not one expression per pair
        C = ca.reshape(p[: 3 * n], 3, n)  # column i: centre i
        D2 = ca.vertcat(*[ca.sum1((ca.repmat(x, 1, n) - C) ** 2) for x in X])  # (P, N)
        if not self.aggregated:
            return ca.vec(D2)  # sphere by sphere, as bounds() lists them
        k = len(X)
        U = (D2 - ca.repmat(p[3 * n: 4 * n].T, k, 1)) * ca.repmat(p[4 * n: 5 * n].T, k, 1)
        phi = ca.if_else(U >= 1, 0, ca.if_else(U >= 0, 0.5 * (1 - U) ** 2, 0.5 - U))
        return ca.sum1(ca.sum2(phi))

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """Largest penetration depth [m] of a point into a sphere (0 if all are outside)."""
        qa = self._q(robot, q)
        X = np.array([_point_num(robot, f, o, qa) for f, o in self.points])  # (P, 3)
        dist = np.linalg.norm(X[None, :, :] - self._centers[:, None, :], axis=-1)  # (N, P)
        return max(0.0, float(np.max(self._radii[:, None] - dist)))


class HalfSpace(Constraint):
    """Link points in a half-space: ``normal · x_i(q) <= offset`` for each point.

    Args:
        normal: (3,) outward normal in the base frame (normalised; a parameter).
        offset: Signed distance of the plane from the base origin along ``normal`` [m].
        points: Link points, as for :class:`KeepOut`.

    Violation: the largest ``max(0, normal · x_i - offset)`` [m] over the points.
    """

    def __init__(self, normal: ArrayLike, offset: float, *,
                 points: Sequence[tuple[str | None, ArrayLike]]) -> None:
        self.normal = _unit(normal, "normal")
        self.offset = float(_length_bounded(as_array(offset, (), "offset"), "offset"))
        self.points = _points(points)
        self.n_params = 3

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        return ("HalfSpace", tuple((f, tuple(o.tolist())) for f, o in self.points))

    def parameters(self) -> FloatArray:
        """``normal`` (3,), unit."""
        return self.normal.copy()

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(-inf, offset)`` [m] per point."""
        k = len(self.points)
        return np.full(k, -_INF), np.full(k, self.offset)

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        return ca.vertcat(*[ca.dot(p, _point_sym(robot, f, o, q)) for f, o in self.points])

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """Largest distance [m] of a point beyond the plane (0 if all are inside)."""
        qa = self._q(robot, q)
        d = [float(self.normal @ _point_num(robot, f, o, qa)) - self.offset
             for f, o in self.points]
        return max(0.0, *d)


# --------------------------------------------------------------------------- pose
class PoseEquality(Constraint):
    """A frame exactly at a target pose.

    Rows: ``p(q) - p_d = 0`` [m] (3) and ``log(R_d R(q)ᵀ) = 0`` [rad] (3), the rotation
    vector of the world-frame rotation error: smooth, full rank, and zero only at the target
    (it is discontinuous only at a half turn from it).

    Args:
        T: (4, 4) target pose in the base frame (a parameter).
        frame: Frame name (default: the robot's tip).

    Violation: ``max(|p - p_d| [m], angle(R_d, R) [rad])``; see :meth:`errors` for both.
    """

    n_params = 12

    def __init__(self, T: ArrayLike, frame: str | None = None) -> None:
        self.T = _transform(T, "T")
        self.frame = _frame_name(frame)

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure`."""
        return ("PoseEquality", self.frame)

    def parameters(self) -> FloatArray:
        """``[R_d (9, column-major), p_d (3)]``."""
        return np.concatenate([self.T[:3, :3].flatten(order="F"), self.T[:3, 3]])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Zeros (6,): an equality."""
        return np.zeros(6), np.zeros(6)

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        T = _fk_sym(robot, self.frame, q)
        Rd = ca.reshape(p[0:9], 3, 3)
        Td = ca.vertcat(ca.horzcat(Rd, p[9:12]), ca.DM([[0.0, 0.0, 0.0, 1.0]]))
        e = sym.pose_error(T, Td, "rotvec")  # the one pose error (optik.spatial.pose_error)
        # the position rows as p - p_d (negation is exact): the sign the solver's path,
        # multipliers and the pinned answers were made with
        return ca.vertcat(-e[:3], e[3:])

    def errors(self, robot: Robot, q: ArrayLike) -> tuple[float, float]:
        """``(position error [m], rotation error [rad])`` of ``q`` w.r.t. the target."""
        return pose_distance(robot.fk(self._q(robot, q), self.frame), self.T)

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """``max(position error [m], rotation error [rad])``."""
        return max(self.errors(robot, q))


# --------------------------------------------------------------------------- user
class Expression(Constraint):
    """A user constraint ``lower <= fn(q) <= upper`` with ``fn`` a CasADi expression in q.

    Args:
        fn: ``fn(q) -> (k,)`` CasADi expression; it is called with the symbol of the problem
            (``SX`` or ``MX``, e.g. :attr:`optik.Robot.q_sym`) and, for :meth:`violation`,
            with a numeric ``casadi.DM``. Use CasADi operations only.
        lower: (k,) lower bounds, or a scalar for every row (``-inf`` allowed).
        upper: (k,) upper bounds, or a scalar (``+inf`` allowed).

    Violation: the largest bound violation of ``fn(q)``, in ``fn``'s unit.
    """

    n_params = 0

    def __init__(self, fn: Callable[[Sym], Sym], lower: ArrayLike, upper: ArrayLike) -> None:
        if not callable(fn):
            raise InvalidInputError(f"fn must be callable as fn(q) -> CasADi expression, got "
                                    f"{fn!r}")
        self.fn = fn
        lo = np.atleast_1d(real_array(lower, "lower"))
        hi = np.atleast_1d(real_array(upper, "upper"))
        for name, a in (("lower", lo), ("upper", hi)):
            if a.ndim != 1:
                raise ShapeError(name, "(k,) or a scalar", a.shape)
            if np.isnan(a).any():
                raise InvalidInputError(f"{name} must not contain NaN")
        if lo.shape != hi.shape and lo.size != 1 and hi.size != 1:
            raise ShapeError("upper", str(lo.shape), hi.shape)
        self._lo, self._hi = lo, hi
        if (np.broadcast_arrays(lo, hi)[0] > np.broadcast_arrays(lo, hi)[1]).any():
            raise InvalidInputError("lower must be <= upper")

    def structure(self) -> tuple:
        """See :meth:`Constraint.structure` (the function object identifies it)."""
        return ("Expression", id(self.fn))

    def _bounds(self, k: int) -> tuple[FloatArray, FloatArray]:
        if k == 0:
            raise InvalidInputError("fn(q) must return at least one row, got an empty "
                                    "expression")
        for name, a in (("lower", self._lo), ("upper", self._hi)):
            if a.size not in (1, k):
                raise ShapeError(name, f"({k},) to match fn(q), or a scalar", a.shape)
        return np.broadcast_to(self._lo, (k,)).copy(), np.broadcast_to(self._hi, (k,)).copy()

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` as given (a scalar is broadcast in :meth:`expression`)."""
        return self._lo.copy(), self._hi.copy()

    def _eval(self, q: Any) -> Any:
        try:
            out = self.fn(q)
        except Exception as exc:  # a user function: report what failed
            raise InvalidInputError(f"fn(q) failed: {exc}") from exc
        if isinstance(out, (list, tuple)):
            out = ca.vertcat(*out)
        if not isinstance(out, (ca.SX, ca.MX, ca.DM)):
            try:
                out = ca.DM(np.asarray(out, dtype=float))
            except (TypeError, ValueError, NotImplementedError) as exc:
                raise InvalidInputError(
                    f"fn(q) must return a CasADi expression, got {type(out).__name__}") from exc
        return out

    def expression(self, robot: Robot, q: Sym, p: Sym | None = None) -> ConstraintExpression:
        """See :meth:`Constraint.expression`."""
        if q.shape != (robot.dof, 1):
            raise ShapeError("q", f"({robot.dof}, 1)", q.shape)
        g = ca.vec(self._eval(q))
        lbg, ubg = self._bounds(g.numel())
        p0 = _sym_like(q, "p_Expression", 0) if p is None else p
        return ConstraintExpression(g, lbg, ubg, p0, np.zeros(0))

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """Largest bound violation of ``fn(q)`` (0 when every row is within its bounds)."""
        qa = self._q(robot, q)
        v = np.array(ca.DM(self._eval(ca.DM(qa))), dtype=float).ravel()
        lo, hi = self._bounds(v.size)
        if not np.isfinite(v).all():
            return _INF
        return float(max(0.0, np.max(lo - v), np.max(v - hi)))
