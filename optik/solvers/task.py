"""IK targets and task errors: what a solver drives to zero, and its Jacobian.

A target is a position (3 numbers; 2 for a planar x-y task) or a pose ((4, 4)). The task error
``e(q)`` and its Jacobian ``J(q)`` (``e`` decreases along ``+J^-1 e`` steps, i.e. ``J`` is the
Jacobian of the *task coordinates*, ``de/dq = -J``) are written once, symbolically, and compiled
into one function per (frame, task, orientation error, active rows) that returns everything one
iteration needs: ``(e, J, T)``. Targets and weights are inputs, so nothing is rebuilt per target.

Orientation errors (option ``error``):

- ``"rotvec"`` (default): ``log(R_d R^T)``, world frame; Jacobian: geometric ``J_omega``.
- ``"cross"``: ``1/2 (n x n_d + s x s_d + a x a_d)``; geometric ``J_omega`` (valid below a
  half turn, where it is also zero).
- ``"quaternion"``: vector part of the quaternion error; geometric ``J_omega``.
- ``"rpy"`` / ``"zyz"``: Euler-angle difference; analytical Jacobian ``E(phi)^-1 J_omega``.
- ``"body_twist"``: ``V_b = log(T(q)^-1 T_d)`` (6 rows, [v; w]) with the body Jacobian: the
  Newton-Raphson of Lynch & Park on SE(3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array
from ..build import CompiledFunction, c_name
from ..exceptions import InvalidOptionError, ShapeError
from ..robot import Robot
from ..spatial import angle_between, sym

__all__ = ["ERRORS", "TASKS", "Task", "make_task"]

#: Orientation-error kinds.
ERRORS = ("rotvec", "cross", "quaternion", "rpy", "zyz", "body_twist")
#: Task kinds.
TASKS = ("pose", "position", "orientation")
_I3 = np.eye(3)


def _inv3(E: Any) -> Any:
    """Inverse of a symbolic 3x3 matrix by cofactors, with a guarded determinant."""
    c = [[E[(i + 1) % 3, (j + 1) % 3] * E[(i + 2) % 3, (j + 2) % 3]
          - E[(i + 1) % 3, (j + 2) % 3] * E[(i + 2) % 3, (j + 1) % 3] for j in range(3)]
         for i in range(3)]
    det = E[0, 0] * c[0][0] + E[0, 1] * c[0][1] + E[0, 2] * c[0][2]
    det = ca.if_else(ca.fabs(det) < 1e-9, ca.if_else(det < 0, -1e-9, 1e-9), det)
    adjT = ca.vertcat(*[ca.horzcat(*[c[j][i] for j in range(3)]) for i in range(3)])
    return adjT / det


def _build(robot: Robot, frame: str, error: str, rows: tuple[int, ...]) -> ca.Function:
    q = robot.q_sym
    Td = ca.SX.sym("T_d", 4, 4)
    w = ca.SX.sym("w", len(rows))
    T = robot.fk_expr(frame)
    e6: Any
    J6: Any
    J_o: Any
    if error == "body_twist":
        e6 = sym.body_twist(T, Td)
        J6 = robot.jacobian_expr(frame, "local")
    else:
        Jw = robot.jacobian_expr(frame, "world")
        R, Rd = T[:3, :3], Td[:3, :3]
        e_o: Any = sym.orientation_error(R, Rd, error)
        J_o = Jw[3:, :]
        if error == "rpy":
            J_o = ca.mtimes(_inv3(sym.rpy_rate_matrix(sym.rpy_from_matrix(R))), J_o)
        elif error == "zyz":
            J_o = ca.mtimes(_inv3(sym.zyz_rate_matrix(sym.zyz_from_matrix(R))), J_o)
        e6 = ca.vertcat(Td[:3, 3] - T[:3, 3], e_o)
        J6 = ca.vertcat(Jw[:3, :], J_o)
    idx = list(rows)
    e = e6[idx] * w
    J = ca.mtimes(ca.diag(w), J6[idx, :])
    name = f"optik_{robot.name}_task_{frame}_{error}_" + "".join(str(r) for r in rows)
    return ca.Function(c_name(name), [q, Td, w], [ca.densify(e), ca.densify(J), ca.densify(T)],
                       ["q", "T_d", "w"], ["e", "J", "T"], {"cse": True})


@dataclass(frozen=True)
class Task:
    """A compiled IK task: target pose, active rows and weights.

    Attributes:
        robot: The robot.
        frame: The driven frame.
        kind: ``"pose"``, ``"position"`` or ``"orientation"``.
        error: The orientation-error kind (see module docs).
        rows: Active rows of the 6-vector error (0-2 position/linear, 3-5 orientation).
        weights: (len(rows),) weight of each active row.
        T_d: (4, 4) target pose (only the translation matters for a position task).
        function: The compiled ``(q, T_d, w) -> (e, J, T)`` function.
    """

    robot: Robot
    frame: str
    kind: str
    error: str
    rows: tuple[int, ...]
    weights: NDArray[np.float64]
    T_d: NDArray[np.float64]
    function: CompiledFunction

    def evaluate(self, q: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """``(e, J, T)`` at ``q``: weighted error (m,), its Jacobian (m, dof), pose (4, 4)."""
        e, J, T = self.function(q, self.T_d, self.weights)
        return e, J, T

    def errors(self, T: NDArray[np.float64]) -> tuple[float, float]:
        """Position error [m] and orientation error [rad] of pose ``T`` w.r.t. the target."""
        pos = float(np.linalg.norm(self.T_d[:3, 3] - T[:3, 3])) if self.kind != "orientation" \
            else 0.0
        ang = angle_between(T[:3, :3], self.T_d[:3, :3]) if self.kind != "position" else 0.0
        return pos, float(ang)

    def reached(self, T: NDArray[np.float64], *, tol_p: float, tol_r: float) -> bool:
        """Whether pose ``T`` is within ``tol_p`` [m] / ``tol_r`` [rad] of the target.

        Only the components this task constrains are checked.
        """
        d = np.zeros(6)
        d[:3] = self.T_d[:3, 3] - T[:3, 3]
        if any(r >= 3 for r in self.rows):
            from ..spatial import orientation_error

            d[3:] = orientation_error(T[:3, :3], self.T_d[:3, :3], "rotvec")
        act = np.array(self.rows)
        lin, ang = act[act < 3], act[act >= 3]
        return bool(np.all(np.abs(d[lin]) <= tol_p) and np.linalg.norm(d[ang]) <= tol_r) \
            if ang.size else bool(np.linalg.norm(d[lin]) <= tol_p)


def make_task(
    robot: Robot,
    target: ArrayLike,
    *,
    frame: str | None = None,
    task: str | None = None,
    error: str = "rotvec",
    weights: ArrayLike | None = None,
) -> Task:
    """Parse a target into a compiled :class:`Task`.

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
        InvalidOptionError: Unknown task or error kind, or a bad combination / weights.
    """
    f = robot._frame(frame)
    arr = np.asarray(target, dtype=float) if not isinstance(target, np.ndarray) else target
    if arr.shape in ((2,), (3,)):
        vec = as_array(arr, arr.shape, "target")
        T_d = np.eye(4)
        T_d[: vec.shape[0], 3] = vec
        default_kind = "position"
        planar = vec.shape[0] == 2
    elif arr.shape == (4, 4):
        T_d = as_array(arr, (4, 4), "target")
        Rd = T_d[:3, :3]
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = Rd.tolist()
        det = (r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20)
               + r02 * (r10 * r21 - r11 * r20))
        if float(np.abs(Rd.T @ Rd - _I3).max()) > 1e-6 or det < 0:
            raise InvalidOptionError("target pose: the rotation block is not a rotation matrix",
                                     option="target")
        default_kind = "pose"
        planar = False
    else:
        raise ShapeError("target", "(3,) position, (2,) planar position or (4, 4) pose",
                         arr.shape)
    kind = task or default_kind
    if kind not in TASKS:
        raise InvalidOptionError(f"unknown task {kind!r}; valid tasks: {list(TASKS)}",
                                 option="task", valid=TASKS)
    if kind != "position" and default_kind == "position":
        raise InvalidOptionError(f"task {kind!r} needs a (4, 4) pose target", option="task")
    if error not in ERRORS:
        raise InvalidOptionError(f"unknown orientation error {error!r}; valid: {list(ERRORS)}",
                                 option="error", valid=ERRORS)
    if error == "body_twist" and kind != "pose":
        raise InvalidOptionError("error='body_twist' needs task='pose'", option="error")
    base_rows = {"pose": (0, 1, 2, 3, 4, 5), "position": (0, 1, 2),
                 "orientation": (3, 4, 5)}[kind]
    if planar:
        base_rows = (0, 1)
    if weights is None:
        w_full = np.ones(len(base_rows))
    else:
        w_full = np.asarray(weights, dtype=float).reshape(-1)
        n_expected = 6 if kind == "pose" else 3
        if w_full.shape != (n_expected,) and not (planar and w_full.shape == (2,)):
            raise InvalidOptionError(
                f"weights for a {kind} task must have {n_expected} entries, got {w_full.shape}",
                option="weights")
        if planar and w_full.shape == (3,):
            w_full = w_full[:2]
        if not np.isfinite(w_full).all() or (w_full < 0).any() or not (w_full > 0).any():
            raise InvalidOptionError("weights must be finite, >= 0, and not all zero",
                                     option="weights")
    rows = tuple(r for r, wi in zip(base_rows, w_full, strict=True) if wi > 0)
    w = np.array([wi for wi in w_full if wi > 0])
    fn = robot.cached_function(("task", f, error, rows), lambda: _build(robot, f, error, rows))
    return Task(robot, f, kind, error, rows, w, T_d, fn)
