"""Frame tasks: drive the pose (or the position, or the orientation) of a frame to a target.

The residual of a pose task has six rows, ``[p_d - p; e_o(R, R_d)]``, with the orientation
error ``e_o`` of the kind ``error`` (see :func:`optik.spatial.orientation_error`):

- ``"rotvec"`` (default): ``log(R_d R^T)``, world frame;
- ``"cross"``: ``1/2 (n x n_d + s x s_d + a x a_d)`` (zero at a half turn too);
- ``"quaternion"``: the vector part of the quaternion error, ``sin(theta/2) u``;
- ``"rpy"`` / ``"zyz"``: Euler-angle differences, wrapped to (-pi, pi];
- ``"body_twist"``: ``V_b = log(T^-1 T_d)`` (6 rows ``[v; w]`` in the frame itself; pose only).

Geometric Jacobians (``jacobian="geometric"``): the geometric ``[J_v; J_omega]`` (world frame)
for rotvec, cross and quaternion, ``E(phi)^-1 J_omega`` for rpy / zyz (then exact), the body
Jacobian for body_twist. The exact one is ``-de/dq`` by automatic differentiation.

A position task keeps rows 0-2 (rows 0-1 for a planar (2,) target), an orientation task rows
3-5. Per-row weights multiply the rows; a zero weight drops its row.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, frame_name, real_array, rigid_transform
from ..exceptions import InvalidInputError, InvalidOptionError, ShapeError
from ..spatial import angle_between, orientation_error, sym
from .base import Expressions, Task, _bump_weights, _same_rows, check_gain, structural

if TYPE_CHECKING:  # pragma: no cover
    from ..robot import Robot

__all__ = ["ERRORS", "KINDS", "FrameTask", "RelativeFrameTask", "make_task"]

#: Orientation-error kinds.
ERRORS = ("rotvec", "cross", "quaternion", "rpy", "zyz", "body_twist")
#: Frame-task kinds.
KINDS = ("pose", "position", "orientation")
_I3 = np.eye(3)
_EYE4 = np.eye(4)
_LAST_ROW = [0.0, 0.0, 0.0, 1.0]
# The fast path accepts a little less than the full check (1e-6): near the boundary, where
# the two roundings of R^T R could disagree, the full check decides.
_ORTHO_FAST = 0.999e-6
_BASE_ROWS = {"pose": (0, 1, 2, 3, 4, 5), "position": (0, 1, 2), "orientation": (3, 4, 5)}


# ---------------------------------------------------------------------- parsing
def _numeric(x: ArrayLike, name: str) -> NDArray[np.float64]:
    if isinstance(x, np.ndarray) and x.dtype.kind in "fiu":
        return x
    if isinstance(x, (str, bytes)) or (isinstance(x, np.ndarray) and x.dtype.kind not in "fiu"):
        raise InvalidInputError(f"{name} must be a real numeric array, got "
                                f"{type(x).__name__} {x!r:.60}")
    return real_array(x, name)


def _fast_pose(x: Any) -> NDArray[np.float64] | None:
    """A copy of ``x`` if it is a float64 (4, 4) rigid transform, else None (then check in full).

    A handful of scalar operations on ``x.tolist()``: the last row exactly ``[0, 0, 0, 1]``, a
    finite translation, ``|R^T R - I| < 0.999e-6`` entry-wise and ``det R > 0`` (a NaN or an
    inf fails every comparison). Whatever it accepts, :func:`parse_target` accepts too, with
    the same result; everything else (lists, other dtypes, a last row off by 1e-12, bad input)
    goes the full way, which gives the error.
    """
    if type(x) is not np.ndarray or x.dtype.char != "d" or x.shape != (4, 4):
        return None
    (a, b, c, p), (d, e, f, s), (g, h, i, t), last = x.tolist()
    if last != _LAST_ROW or not math.isfinite(p + s + t):
        return None
    tol = _ORTHO_FAST
    if (abs(a * a + d * d + g * g - 1.0) < tol and abs(b * b + e * e + h * h - 1.0) < tol
            and abs(c * c + f * f + i * i - 1.0) < tol and abs(a * b + d * e + g * h) < tol
            and abs(a * c + d * f + g * i) < tol and abs(b * c + e * f + h * i) < tol
            and a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) > 0.0):
        out = x.copy()
        cs = math.copysign
        if cs(1.0, last[0]) + cs(1.0, last[1]) + cs(1.0, last[2]) != 3.0:
            out[3] = _LAST_ROW  # a -0.0 in the last row becomes 0.0, as in the full check
        return out
    return None


def parse_target(target: ArrayLike) -> tuple[NDArray[np.float64], str, bool]:
    """A target as ``(T_d (4, 4), default kind, planar)``.

    Args:
        target: (3,) position, (2,) planar x-y position, or (4, 4) pose [m].

    Raises:
        ShapeError: Neither (2,), (3,) nor (4, 4).
        NonFiniteError: NaN or inf.
        InvalidInputError: Not numeric; a pose whose last row is not ``[0, 0, 0, 1]``; a
            rotation block that is not a rotation matrix.
    """
    T_d = _fast_pose(target)
    if T_d is not None:
        return T_d, "pose", False
    return _parse_target_full(target)


def _parse_target_full(target: ArrayLike) -> tuple[NDArray[np.float64], str, bool]:
    """:func:`parse_target` without its fast path (every input, every error)."""
    arr = _numeric(target, "target")
    if arr.shape in ((2,), (3,)):
        vec = as_array(arr, arr.shape, "target")
        T_d = np.eye(4)
        T_d[: vec.shape[0], 3] = vec
        return T_d, "position", vec.shape[0] == 2
    if arr.shape == (4, 4):
        return rigid_transform(arr, "target pose"), "pose", False
    raise ShapeError("target", "(3,) position, (2,) planar position or (4, 4) pose", arr.shape)


def _check_kind_error(kind: str, error: str, default_kind: str, option: str) -> None:
    if not isinstance(kind, str) or kind not in KINDS:
        raise InvalidOptionError(f"unknown task {kind!r}; valid tasks: {list(KINDS)}",
                                 option=option, valid=KINDS)
    if kind != "position" and default_kind == "position":
        raise InvalidOptionError(f"task {kind!r} needs a (4, 4) pose target", option=option)
    if not isinstance(error, str) or error not in ERRORS:
        raise InvalidOptionError(f"unknown orientation error {error!r}; valid: {list(ERRORS)}",
                                 option="error", valid=ERRORS)
    if error == "body_twist" and kind != "pose":
        raise InvalidOptionError("error='body_twist' needs task='pose'", option="error")


def _parse_weights(weights: ArrayLike | None, kind: str, planar: bool) -> NDArray[np.float64]:
    """Per-row weights of the full residual of ``kind`` ((2,) for a planar position)."""
    n_base = 2 if planar else len(_BASE_ROWS[kind])
    if weights is None:
        return np.ones(n_base)
    if isinstance(weights, (str, bytes)):
        raise InvalidOptionError(f"weights must be numbers, got {weights!r:.40}",
                                 option="weights")
    try:
        w = real_array(weights, "weights").reshape(-1)
    except InvalidInputError as exc:
        raise InvalidOptionError(f"weights must be numbers ({exc})", option="weights") from exc
    n_expected = 6 if kind == "pose" else 3
    if w.shape != (n_expected,) and not (planar and w.shape == (2,)):
        raise InvalidOptionError(
            f"weights for a {kind} task must have {n_expected} entries, got {w.shape}",
            option="weights")
    if planar and w.shape == (3,):
        w = w[:2]
    if not np.isfinite(w).all() or (w < 0).any() or not (w > 0).any():
        raise InvalidOptionError("weights must be finite, >= 0, and not all zero",
                                 option="weights")
    return w.copy()


def resolve_frame(robot: Robot, frame: str | None) -> str:
    """``frame`` checked on ``robot``; ``None`` is the robot's single end frame."""
    if frame is None:
        tip = robot.tip
        if tip is None:
            raise InvalidInputError(f"robot {robot.name!r} has several end frames "
                                    f"{list(robot.tips)}; pass frame=...")
        return tip
    if not isinstance(frame, str):
        raise InvalidInputError(f"frame must be a frame name (str), got {frame!r:.60}; valid "
                                f"frames: {list(robot.frames)}")
    return robot.model.check_frame(frame)


def _inv3(E: Any) -> Any:
    """Inverse of a symbolic 3x3 matrix by cofactors, with a guarded determinant."""
    c = [[E[(i + 1) % 3, (j + 1) % 3] * E[(i + 2) % 3, (j + 2) % 3]
          - E[(i + 1) % 3, (j + 2) % 3] * E[(i + 2) % 3, (j + 1) % 3] for j in range(3)]
         for i in range(3)]
    det = E[0, 0] * c[0][0] + E[0, 1] * c[0][1] + E[0, 2] * c[0][2]
    det = ca.if_else(ca.fabs(det) < 1e-9, ca.if_else(det < 0, -1e-9, 1e-9), det)
    adjT = ca.vertcat(*[ca.horzcat(*[c[j][i] for j in range(3)]) for i in range(3)])
    return adjT / det


def _pose_residual(T: Any, Td: Any, error: str, jacobian: str, J_world: Any,
                   J_local: Any) -> tuple[Any, Any]:
    """The 6-row residual of pose ``T`` w.r.t. ``Td`` and its geometric Jacobian (or None).

    ``J_world`` / ``J_local`` are callables giving the (6, dof) geometric Jacobians of the
    motion of ``T`` (linear velocity of its origin and angular velocity, in the reference
    frame / in the frame itself); only the one needed is built.
    """
    geometric = jacobian == "geometric"
    e6 = sym.pose_error(T, Td, error)  # the one pose error (optik.spatial.pose_error)
    if error == "body_twist":
        return e6, (J_local() if geometric else None)
    R = T[:3, :3]
    if not geometric:
        return e6, None
    Jw = J_world()
    J_o = Jw[3:, :]
    if error == "rpy":
        J_o = ca.mtimes(_inv3(sym.rpy_rate_matrix(sym.rpy_from_matrix(R))), J_o)
    elif error == "zyz":
        J_o = ca.mtimes(_inv3(sym.zyz_rate_matrix(sym.zyz_from_matrix(R))), J_o)
    return e6, ca.vertcat(Jw[:3, :], J_o)


# ---------------------------------------------------------------------- tasks
def _check_error(task: Any, error: Any, name: str) -> str:
    _check_kind_error(task.kind, error, task.kind, name)
    return str(error)


def _check_frame_name(task: Any, frame: Any, name: str) -> str | None:
    return frame_name(frame, name)


def _check_frame_required(task: Any, frame: Any, name: str) -> str:
    return cast(str, frame_name(frame, name, required=True))


_NEW_TASK = "build a new task (its target, weights and rows depend on it)"


class _PoseTask(Task):
    """What frame and relative-frame tasks share: target, kind, error kind, weights.

    ``error`` (and the frames of the subclasses) may be changed after construction (checked,
    and the solvers bound to the task rebuild); ``kind`` and ``planar`` may not.
    """

    kind = structural(frozen=_NEW_TASK)
    planar = structural(frozen=_NEW_TASK)
    error = structural(_check_error)

    def __init__(self, target: ArrayLike, *, kind: str | None, error: str,
                 weights: ArrayLike | None, gain: float, gain_per_step: float | None = None,
                 _option: str = "kind") -> None:
        super().__init__(gain=gain, gain_per_step=gain_per_step)
        T_d, default_kind, planar = parse_target(target)
        k = default_kind if kind is None else kind
        _check_kind_error(k, error, default_kind, _option)
        self.kind = k
        self.error = error
        self.planar = planar
        self._T_d = T_d
        self._w_full = _parse_weights(weights, k, planar)

    # -- target and weights, settable
    @property
    def target(self) -> NDArray[np.float64]:
        """The target: (4, 4) pose, or (3,) / (2,) position for a position task [m].

        Setting it retargets every bound copy of the task, nothing is rebuilt. A pose or
        orientation task takes a (4, 4) pose; a position task its kind of position or a pose
        (of which only the translation is used).
        """
        if self.kind == "position":
            return self._T_d[: 2 if self.planar else 3, 3].copy()
        return self._T_d.copy()

    @target.setter
    def target(self, value: ArrayLike) -> None:
        _set_target(self, value)  # (the property's fset is _set_target itself: use_c_setter)

    @property
    def target_pose(self) -> NDArray[np.float64]:
        """The (4, 4) target pose (identity rotation for a position target)."""
        return self._T_d.copy()

    @property
    def weights(self) -> NDArray[np.float64]:
        """Per-row weights: (6,) pose, (3,) position / orientation, (2,) planar position."""
        return self._w_full.copy()

    @weights.setter
    def weights(self, value: ArrayLike | None) -> None:
        old = self._w_full
        w = None
        if type(value) is np.ndarray and value.dtype.char == "d" and not self.planar \
                and value.shape == old.shape:  # fast path: a valid float64 array
            ws = value.tolist()
            if math.isfinite(sum(ws)) and min(ws) >= 0.0 and max(ws) > 0.0:
                w = value.copy()
        if w is None:
            w = _parse_weights(value, self.kind, self.planar)
        self._w_full = w
        _bump_weights(self, _same_rows(w, old))

    # -- Task interface
    def _base_rows(self) -> tuple[int, ...]:
        return (0, 1) if self.planar else _BASE_ROWS[self.kind]

    def _raw_weights(self, robot: Robot) -> NDArray[np.float64]:
        if self.kind == "pose":
            return self._w_full.copy()  # all six rows
        w = np.zeros(6)
        w[list(self._base_rows())] = self._w_full
        return w

    def _error_key(self) -> str:
        # the orientation-error kind does not shape a position task's rows
        return self.error if self.kind != "position" else "rotvec"

    def _parameter_specs(self, robot: Robot) -> list[tuple[str, tuple[int, int]]]:
        return [("T_d", (4, 4))]

    def _parameter_values(self, robot: Robot) -> list[NDArray[np.float64]]:
        return [self._T_d]

    # -- errors in task units
    def current_pose(self, robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
        """The (4, 4) pose this task drives, at ``q`` (dof,)."""
        raise NotImplementedError

    def pose_errors(self, T: ArrayLike) -> tuple[float, float]:
        """Unweighted position error [m] and orientation error [rad] of the pose ``T`` (4, 4).

        Only the components this task constrains count (an unconstrained one gives 0):

        - position: the norm of ``p_d - p`` over the kept position rows (in the frame itself,
          ``R^T (p_d - p)``, for ``body_twist``);
        - orientation, all three rows kept: the rotation angle ``|log(R^T R_d)|`` (whatever
          the error kind; a quaternion's vector part is ``sin(theta/2)``, this is theta);
          some rows kept: the norm of those components of the rotation vector (world frame;
          frame's own for ``body_twist``) or, for Euler angles, of the wrapped angle
          differences.
        """
        T = as_array(T, (4, 4), "T")
        R, p, Rd, pd = T[:3, :3], T[:3, 3], self._T_d[:3, :3], self._T_d[:3, 3]
        rows = [r for r, w in zip(self._base_rows(), self._w_full, strict=True) if w > 0]
        lin = [r for r in rows if r < 3]
        ang = [r - 3 for r in rows if r >= 3]
        body = self.error == "body_twist"
        pos = 0.0
        if lin:
            dp = R.T @ (pd - p) if body else pd - p
            pos = math.hypot(*dp[lin].tolist())  # no overflow for a far target
        rot = 0.0
        if len(ang) == 3:
            rot = angle_between(R, Rd)
        elif ang:
            if body:
                d = orientation_error(np.eye(3), R.T @ Rd, "rotvec")
            elif self.error in ("rpy", "zyz"):
                d = orientation_error(R, Rd, self.error)
            else:
                d = orientation_error(R, Rd, "rotvec")
            rot = float(np.linalg.norm(d[ang]))
        return pos, float(rot)

    def pose_reached(self, T: ArrayLike, *, tol_p: float, tol_r: float) -> bool:
        """:meth:`reached` for a pose ``T`` (4, 4) already computed (see :meth:`pose_errors`)."""
        tp, tr = check_gain(tol_p, "tol_p"), check_gain(tol_r, "tol_r")
        pos, rot = self.pose_errors(T)
        return pos <= tp and rot <= tr

    def errors(self, robot: Robot, q: ArrayLike) -> tuple[float, float]:
        """Unweighted ``(position error [m], orientation error [rad])`` at ``q`` (dof,).

        See :meth:`pose_errors`; the weights never enter.
        """
        return self.pose_errors(self.current_pose(robot, q))

    def reached(self, robot: Robot, q: ArrayLike, *, tol_p: float, tol_r: float) -> bool:
        """Whether the target is reached at ``q``, in metres and radians.

        True when the position error is at most ``tol_p`` [m] and the orientation error at
        most ``tol_r`` [rad] (see :meth:`pose_errors`); the weights and the error kind do not
        enter, so a tiny weight never makes a missed target "reached".
        """
        return self.pose_reached(self.current_pose(robot, q), tol_p=tol_p, tol_r=tol_r)

    def _repr_fields(self) -> str:
        return f"kind={self.kind!r}, error={self.error!r}, weights={self._w_full.tolist()}"


def _set_target(self: _PoseTask, value: ArrayLike) -> None:
    """The Python setter of ``_PoseTask.target`` (also the C setter's fallback: every error)."""
    # fast path: a float64 array already valid (checked cheaply, see _fast_pose)
    T = _fast_pose(value)
    if T is not None:
        self._T_d = T
        return
    if self.kind == "position" and type(value) is np.ndarray and value.dtype.char == "d" \
            and value.shape == ((2,) if self.planar else (3,)):
        xs = value.tolist()
        if math.isfinite(sum(xs)):
            T = _EYE4.copy()
            T[: len(xs), 3] = xs
            self._T_d = T
            return
    T_d, default_kind, planar = _parse_target_full(value)
    if self.kind != "position" and default_kind == "position":
        raise InvalidInputError(f"a {self.kind} task needs a (4, 4) pose target, got "
                                f"shape {np.shape(value)}")
    if default_kind == "position" and planar != self.planar:
        raise InvalidInputError(
            f"this task takes a ({2 if self.planar else 3},) position or a (4, 4) pose, got "
            f"shape {np.shape(value)}")
    self._T_d = T_d


def use_c_setter(setter: Any) -> None:
    """Make ``setter`` (``cstep.c``'s ``set_target``) the ``fset`` of the pose tasks' target.

    The C setter stores what the Python fast path (:func:`_fast_pose`) takes -- checked as it
    checks, the same stored value, written into the task's own array where no one else holds
    it -- and hands everything else to :func:`_set_target`. Installed by the first compiled
    DiffIK step loaded (:mod:`optik.solvers.differential.cstep`).
    """
    prop = _PoseTask.__dict__["target"]
    type.__setattr__(_PoseTask, "target", property(prop.fget, setter, None, prop.__doc__))


use_c_setter(_set_target)  # (the Python setter without a frame of its own in between)


class FrameTask(_PoseTask):
    """Drive a frame's pose, position or orientation (in the base frame) to a target.

    Args:
        target: (4, 4) pose, (3,) position or (2,) planar x-y position [m].
        frame: The driven frame (default: the robot's tip).
        kind: ``"pose"`` (default for a pose target), ``"position"`` (default for a vector;
            also allowed with a pose target) or ``"orientation"`` (pose target only).
        error: Orientation-error kind, one of :data:`ERRORS` (see the module docs).
        weights: Per-row weights ``>= 0``: (6,) pose / twist, (3,) position or orientation
            ((2,) or (3,) for a planar target). A zero weight drops the row. Default: ones.
        gain: QP task gain ``K`` [1/s]: the CLIK gain, the error decays as ``e^(-K t)``.
            **Not Pink's gain**: Pink and mink mean the fraction of the error corrected per
            step; with ``gain=1`` and 10 ms steps optik corrects 1 % per step, Pink 100 %.
        gain_per_step: That per-step fraction (the Pink / mink / PlaCo convention,
            ``K = gain_per_step / dt`` at a step of period ``dt``); ``None``: use ``gain``.

    Raises:
        ShapeError, NonFiniteError, InvalidInputError: A bad target.
        InvalidOptionError: Unknown kind or error kind, a bad combination, bad weights.

    Example:
        >>> task = FrameTask(robot.fk(q), error="rotvec")
        >>> e, J = task.evaluate(robot, q)   # e = 0 at the target
        >>> task.target = T_new              # nothing is rebuilt
    """

    frame = structural(_check_frame_name)

    def __init__(self, target: ArrayLike, frame: str | None = None, *, kind: str | None = None,
                 error: str = "rotvec", weights: ArrayLike | None = None,
                 gain: float = 1.0, gain_per_step: float | None = None) -> None:
        super().__init__(target, kind=kind, error=error, weights=weights, gain=gain,
                         gain_per_step=gain_per_step)
        self.frame = frame

    def _structure(self, robot: Robot) -> tuple:
        return (resolve_frame(robot, self.frame), self._error_key())

    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        f = resolve_frame(robot, self.frame)
        (Td,) = params
        T = robot.fk_expr(f)
        e6, J6 = _pose_residual(T, Td, self._error_key(), jacobian,
                                lambda: robot.jacobian_expr(f, "world"),
                                lambda: robot.jacobian_expr(f, "local"))
        return Expressions(e6, J6, {"T": T})

    def current_pose(self, robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
        """The (4, 4) pose of the frame at ``q`` (dof,)."""
        return robot.fk(q, resolve_frame(robot, self.frame))

    def __repr__(self) -> str:
        return f"FrameTask(frame={self.frame!r}, {self._repr_fields()})"


class RelativeFrameTask(_PoseTask):
    """Drive the pose of ``frame`` expressed in ``relative_to`` to a target.

    The current pose is ``T_rel = T_ref^-1 T_frame``; the residual is that of a
    :class:`FrameTask` on ``T_rel`` (orientation errors in the frame ``relative_to``). Its
    geometric Jacobian is the relative one, ``[R_r^T (J_v,f - J_v,r + [p_f - p_r]x J_w,r);
    R_r^T (J_w,f - J_w,r)]`` (body Jacobian of ``T_rel`` for body_twist).

    Args:
        target: (4, 4) pose, (3,) position or (2,) planar position of ``frame`` in
            ``relative_to`` [m].
        frame: The driven frame.
        relative_to: The frame the target is expressed in.
        kind, error, weights, gain, gain_per_step: As for :class:`FrameTask`.
    """

    frame = structural(_check_frame_required)
    relative_to = structural(_check_frame_required)

    def __init__(self, target: ArrayLike, frame: str, relative_to: str, *,
                 kind: str | None = None, error: str = "rotvec",
                 weights: ArrayLike | None = None, gain: float = 1.0,
                 gain_per_step: float | None = None) -> None:
        super().__init__(target, kind=kind, error=error, weights=weights, gain=gain,
                         gain_per_step=gain_per_step)
        self.frame = frame
        self.relative_to = relative_to

    def _structure(self, robot: Robot) -> tuple:
        return (resolve_frame(robot, self.frame), resolve_frame(robot, self.relative_to),
                self._error_key())

    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        f, r = resolve_frame(robot, self.frame), resolve_frame(robot, self.relative_to)
        (Td,) = params
        Tf, Tr = robot.fk_expr(f), robot.fk_expr(r)
        T = ca.mtimes(sym.inverse_transform(Tr), Tf)

        def j_world() -> Any:
            Jf, Jr = robot.jacobian_expr(f, "world"), robot.jacobian_expr(r, "world")
            Rrt = Tr[:3, :3].T
            d = Tf[:3, 3] - Tr[:3, 3]
            Jv = ca.mtimes(Rrt, Jf[:3, :] - Jr[:3, :] + ca.mtimes(sym.skew(d), Jr[3:, :]))
            return ca.vertcat(Jv, ca.mtimes(Rrt, Jf[3:, :] - Jr[3:, :]))

        def j_local() -> Any:
            Jw, Rt = j_world(), T[:3, :3].T
            return ca.vertcat(ca.mtimes(Rt, Jw[:3, :]), ca.mtimes(Rt, Jw[3:, :]))

        e6, J6 = _pose_residual(T, Td, self._error_key(), jacobian, j_world, j_local)
        return Expressions(e6, J6, {"T": T})

    def current_pose(self, robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
        """The (4, 4) pose of ``frame`` in ``relative_to`` at ``q`` (dof,)."""
        Tr = robot.fk(q, resolve_frame(robot, self.relative_to))
        Tf = robot.fk(q, resolve_frame(robot, self.frame))
        Rt = Tr[:3, :3].T
        out = np.eye(4)
        out[:3, :3] = Rt @ Tf[:3, :3]
        out[:3, 3] = Rt @ (Tf[:3, 3] - Tr[:3, 3])
        return out

    def __repr__(self) -> str:
        return (f"RelativeFrameTask(frame={self.frame!r}, relative_to={self.relative_to!r}, "
                f"{self._repr_fields()})")


def make_task(
    robot: Robot,
    target: ArrayLike,
    *,
    frame: str | None = None,
    task: str | None = None,
    error: str = "rotvec",
    weights: ArrayLike | None = None,
) -> FrameTask:
    """Parse a target of the classical API into a :class:`FrameTask` (frame checked).

    Args:
        robot: The robot.
        target: (3,) position, (2,) planar x-y position, or (4, 4) pose of ``frame`` [m].
        frame: Driven frame (default: the tip).
        task: ``"pose"`` (default for a (4, 4) target), ``"position"`` (default for a vector;
            also allowed with a pose target) or ``"orientation"`` (pose target only).
        error: Orientation-error kind, one of :data:`ERRORS`.
        weights: Per-component weights: (6,) for a pose / twist, (3,) for a position or an
            orientation task. A zero weight removes that component.

    Raises:
        ShapeError: The target is neither (2,), (3,) nor (4, 4).
        NonFiniteError: The target has NaN or inf.
        InvalidInputError: A non-numeric target, a pose whose last row is not
            ``[0, 0, 0, 1]`` or whose rotation block is not a rotation; an unknown frame
            (:class:`~optik.exceptions.FrameNotFoundError`).
        InvalidOptionError: Unknown task or error kind, or a bad combination / weights.
    """
    f = resolve_frame(robot, frame)
    out = FrameTask.__new__(FrameTask)
    _PoseTask.__init__(out, target, kind=task, error=error, weights=weights, gain=1.0,
                       _option="task")
    out.frame = f
    return out
