"""Joint-space tasks: a posture, one joint, damping of the step.

Revolute differences are taken modulo 2 pi, as :func:`optik.joints.difference` does: the
residual ``q_ref - q`` of a revolute joint is wrapped to [-pi, pi), so the task pulls toward
the nearest equivalent angle (``d - 2 pi floor((d + pi) / (2 pi))``, whose derivative is 1
away from the jump at pi). Its Jacobian is the identity (rows of the constrained joints),
exact and geometric alike.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array
from ..exceptions import InvalidInputError
from ..joints import wrap
from .base import (
    _BIG,
    Expressions,
    Task,
    _bump_weights,
    _fast_weights,
    _same_rows,
    _scalar_weight,
    _ScalarWeight,
    _weights,
    structural,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..robot import Robot

__all__ = ["DampingTask", "JointTask", "PostureTask"]



def _wrap(d: Any) -> Any:
    """Symbolic ``d`` wrapped to [-pi, pi) (the rule of :func:`optik.joints.difference`)."""
    return wrap(d, "[-pi, pi)")


def _per_joint(w: NDArray[np.float64], robot: Robot, name: str) -> NDArray[np.float64]:
    if w.shape == (1,):
        return np.full(robot.dof, float(w[0]))
    if w.shape != (robot.dof,):
        raise InvalidInputError(f"{name} must be a scalar or ({robot.dof},) for robot "
                                f"{robot.name!r}, got shape {w.shape}")
    return w


class _PerJointWeights(Task):
    """A joint-space task with a scalar or per-joint weight (settable ``.weight``)."""

    _w: NDArray[np.float64]

    @property
    def weight(self) -> NDArray[np.float64]:
        """Weights: (1,) for a scalar, else (dof,)."""
        return self._w.copy()

    @weight.setter
    def weight(self, value: ArrayLike) -> None:
        old = self._w
        w = _fast_weights(value)
        if w is None:
            w = _weights(value, "weight")
        self._w = w
        _bump_weights(self, _same_rows(w, old))


class PostureTask(_PerJointWeights):
    """Pull the configuration toward ``q_ref``: ``e = q_ref - q`` (revolute wrapped), ``J = I``.

    Args:
        q_ref: (dof,) reference configuration [rad] / [m] (settable: ``task.q_ref = ...``,
            or ``task.target``; nothing is rebuilt).
        weight: Row weight ``w`` (scalar, or (dof,) per joint; 0 drops a joint): the QP cost
            is ``1/2 w^2 ||v - K e||^2``.
        gain: QP task gain [1/s].
        gain_per_step: The gain as the fraction of the error corrected per step (Pink's
            convention; see :class:`optik.FrameTask`), or ``None``.
    """

    _q_ref: NDArray[np.float64]  # (set by the q_ref setter)

    def __init__(self, q_ref: ArrayLike, *, weight: ArrayLike = 1.0, gain: float = 1.0,
                 gain_per_step: float | None = None) -> None:
        super().__init__(gain=gain, gain_per_step=gain_per_step)
        self.q_ref = q_ref
        self._w = _weights(weight, "weight")

    @property
    def q_ref(self) -> NDArray[np.float64]:
        """(dof,) reference configuration."""
        return self._q_ref.copy()

    @q_ref.setter
    def q_ref(self, value: ArrayLike) -> None:
        _set_q_ref(self, value)  # (the property's fset is _set_q_ref itself: use_c_setter)

    target = q_ref

    def _structure(self, robot: Robot) -> tuple:
        return (tuple(bool(r) for r in robot.revolute),)

    def _raw_weights(self, robot: Robot) -> NDArray[np.float64]:
        return _per_joint(self._w, robot, "weight")

    def _parameter_specs(self, robot: Robot) -> list[tuple[str, tuple[int, int]]]:
        return [("q_ref", (robot.dof, 1))]

    def _parameter_values(self, robot: Robot) -> list[NDArray[np.float64]]:
        if self._q_ref.shape != (robot.dof,):
            raise InvalidInputError(f"q_ref must have shape ({robot.dof},) for robot "
                                    f"{robot.name!r}, got {self._q_ref.shape}")
        return [self._q_ref]

    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        (q_ref,) = params
        d = q_ref - robot.q_sym
        e = ca.vertcat(*[_wrap(d[i]) if r else d[i] for i, r in enumerate(robot.revolute)])
        return Expressions(e, ca.SX.eye(robot.dof) if jacobian == "geometric" else None)

    def __repr__(self) -> str:
        return f"PostureTask(weight={self._w.tolist()})"


def _set_q_ref(self: PostureTask, value: ArrayLike) -> None:
    """The Python setter of ``PostureTask.q_ref`` (also the C setter's fallback: every error)."""
    if type(value) is np.ndarray and value.dtype.char == "d" and value.ndim == 1 \
            and math.isfinite(sum(value.tolist())):
        self._q_ref = value.copy()  # fast path (an overflowing sum is checked in full)
        return
    self._q_ref = np.array(as_array(value, (-1,), "q_ref"), dtype=float)


def use_c_setter(setter: Any) -> None:
    """Make ``setter`` the ``fset`` of ``PostureTask.q_ref`` and of its alias ``target``.

    ``cstep.c``'s ``set_q_ref`` (installed by the first compiled DiffIK step loaded) stores
    what the fast path of :func:`_set_q_ref` takes, the same value, written into the task's
    own array where no one else holds it, and hands everything else to :func:`_set_q_ref`.
    """
    prop = PostureTask.__dict__["q_ref"]
    new = property(prop.fget, setter, None, prop.__doc__)
    type.__setattr__(PostureTask, "q_ref", new)
    type.__setattr__(PostureTask, "target", new)


use_c_setter(_set_q_ref)  # (the Python setter without a frame of its own in between)


def _check_joint(task: Any, joint: Any, name: str) -> str | int:
    if isinstance(joint, bool | np.bool_) or not isinstance(joint, (str, int, np.integer)):
        raise InvalidInputError(f"{name} must be a joint name or an index, got {joint!r:.60}")
    return joint if isinstance(joint, str) else int(joint)


class JointTask(_ScalarWeight):
    """Drive one joint to ``value``: ``e = value - q_i`` (wrapped if revolute), ``J = e_i^T``.

    Args:
        joint: Joint name (see :attr:`optik.Robot.joint_names`) or index in ``q``.
        value: Target position [rad] / [m] (settable).
        weight: Row weight ``w > 0``.
        gain: QP task gain [1/s].
        gain_per_step: The gain as the fraction of the error corrected per step (Pink's
            convention; see :class:`optik.FrameTask`), or ``None``.
    """

    joint = structural(_check_joint)

    def __init__(self, joint: str | int, value: float, *, weight: float = 1.0,
                 gain: float = 1.0, gain_per_step: float | None = None) -> None:
        super().__init__(gain=gain, gain_per_step=gain_per_step)
        self.joint = joint
        self.value = value
        self._w = _scalar_weight(weight)

    @property
    def value(self) -> float:
        """Target position of the joint [rad] / [m]."""
        return float(self._value[0])

    @value.setter
    def value(self, v: float) -> None:
        if (type(v) is float or type(v) is int) and -_BIG < v < _BIG:
            self._value = np.array([float(v)])  # fast path
            return
        self._value = np.array(as_array(v, (), "value"), dtype=float).reshape(1)

    target = value

    def index(self, robot: Robot) -> int:
        """The index of the joint in ``q``.

        Raises:
            InvalidInputError: No such joint (the message lists the valid names).
        """
        names = robot.joint_names
        if isinstance(self.joint, str):
            if self.joint not in names:
                raise InvalidInputError(f"unknown joint {self.joint!r}; valid joints: {names}")
            return names.index(self.joint)
        i = int(self.joint)
        if not 0 <= i < robot.dof:
            raise InvalidInputError(f"joint index {i} out of range [0, {robot.dof}) for "
                                    f"robot {robot.name!r} (joints: {names})")
        return i

    def _structure(self, robot: Robot) -> tuple:
        i = self.index(robot)
        return (i, bool(robot.revolute[i]))

    def _raw_weights(self, robot: Robot) -> NDArray[np.float64]:
        return self._w

    def _parameter_specs(self, robot: Robot) -> list[tuple[str, tuple[int, int]]]:
        return [("value", (1, 1))]

    def _parameter_values(self, robot: Robot) -> list[NDArray[np.float64]]:
        return [self._value]

    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        i, revolute = self._structure(robot)
        d = params[0] - robot.q_sym[i]
        e = _wrap(d) if revolute else d
        J = ca.SX.zeros(1, robot.dof)
        J[0, i] = 1.0
        return Expressions(e, J if jacobian == "geometric" else None)

    def __repr__(self) -> str:
        return f"JointTask({self.joint!r}, weight={self.weight})"


class DampingTask(_PerJointWeights):
    """Damp the step: ``e = 0``, ``J = sqrt(w) I``, i.e. ``1/2 w ||v||^2`` in a QP.

    Not a function of ``q``: it regularizes the step (the damping of damped least squares),
    so its Jacobian is ``I`` by definition, in both variants, and its symbolic residual is 0.

    Args:
        weight: ``w >= 0`` [cost / (rad/s)^2], scalar or (dof,) per joint (0 drops a joint).
            Unlike the other tasks' weights it is the cost itself: the rows are weighted by
            ``sqrt(w)``.
    """

    def __init__(self, weight: ArrayLike = 1.0) -> None:
        super().__init__(gain=0.0)
        self._w = _weights(weight, "weight")

    def _structure(self, robot: Robot) -> tuple:
        return ()

    def _raw_weights(self, robot: Robot) -> NDArray[np.float64]:
        return np.sqrt(_per_joint(self._w, robot, "weight"))

    def _parameter_specs(self, robot: Robot) -> list[tuple[str, tuple[int, int]]]:
        return []

    def _parameter_values(self, robot: Robot) -> list[NDArray[np.float64]]:
        return []

    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        return Expressions(ca.SX.zeros(robot.dof, 1), ca.SX.eye(robot.dof))

    def __repr__(self) -> str:
        return f"DampingTask(weight={self._w.tolist()})"
