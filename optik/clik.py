r"""Closed-loop inverse kinematics (CLIK): velocity schemes run at a period ``T`` along ``r_d(t)``.

Siciliano's schemes, one object each, all driven by one loop, :func:`track`:

- :class:`PseudoInverse`: ``qdot = J^+ (xdot_d + K e) + (I - J^+ J) qdot0`` -- feed-forward of
  the reference velocity, feedback gain ``K``, and a secondary objective ``qdot0`` (e.g. the
  gradient of a joint-centering or posture cost, :class:`JointCentering`, :class:`Posture`)
  projected into the null space of ``J``. With ``J`` of full row rank and a constant target the
  error obeys ``e_dot = -K e``: it decays exponentially when ``-K`` is Hurwitz (every
  eigenvalue of ``K`` in the right half plane); integrated with the period ``T`` (Euler,
  ``e_{k+1} = (I - T K) e_k``) when the spectral radius of ``I - T K`` is below 1.
- :class:`Transpose`: ``qdot = J^T P e`` -- no inverse. For a constant target,
  ``V = 1/2 e^T P e`` decreases, ``V_dot = -e^T P J J^T P e <= 0``, when ``P`` is symmetric
  positive definite; the scheme *gets stuck* (``qdot = 0`` with ``e != 0``) where ``P e`` lies
  in the null space of ``J^T``. The step reports it (status ``"stuck"``).
- :class:`OnlineNewton`: at ``t_k = t_{k-1} + T`` start from the previous solution and run a
  few Newton iterations ``dq = J^+ e`` (usually 1-2) on the reference of ``t_k``; the
  iterations of every step are counted.
- :class:`DiffIKScheme`: the per-step QP of :class:`optik.DiffIK` (joint limits, velocity
  limits, priorities) in the same loop -- a hook that works once ``optik.DiffIK`` exists.

A scheme reads its task through :mod:`optik.tasks`: the loop builds an
:class:`optik.FrameTask` for the trajectory's kind of target and the scheme binds it, so each
evaluation of ``(e, J)`` (``e`` = target - current, ``J = -de/dq``) is one compiled call.

Example:
    >>> robot = optik.robots.load("panda")
    >>> ref = optik.clik.circle(center, 0.1, 4.0, orientation=R)   # t -> (T_d, twist_d)
    >>> res = optik.clik.track(robot, optik.clik.PseudoInverse(gain=10.0), ref, T=0.04,
    ...                        q0=q0, duration=4.0)
    >>> res.status, res.position_error.max(), res.summary()
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_array, as_configuration, square_matrix
from .exceptions import InvalidInputError, OptikError, SolverNotFoundError
from .solvers.newton import newton_step
from .tasks import FrameTask, PostureTask, Task
from .tasks.base import BoundTask, check_gain, check_jacobian
from .tasks.frame import parse_target

if TYPE_CHECKING:  # pragma: no cover
    from .robot import Robot

__all__ = [
    "RUN_STATUSES",
    "DiffIKScheme",
    "JointCentering",
    "OnlineNewton",
    "Posture",
    "PseudoInverse",
    "Scheme",
    "Stability",
    "StepInfo",
    "TaskGradient",
    "TrackingResult",
    "Transpose",
    "circle",
    "constant",
    "diffik_available",
    "left_pinv",
    "line",
    "right_pinv",
    "track",
]

FArr = NDArray[np.float64]
#: A reference: ``trajectory(t) -> (x_d, xdot_d)`` (``xdot_d`` may be ``None``) or ``-> x_d``.
Trajectory = Callable[[float], Any]

#: What :attr:`TrackingResult.status` can be.
RUN_STATUSES = ("reached", "not_reached", "stuck", "diverged")


# ---------------------------------------------------------------------- pseudo-inverses
def _rank_check(J: FArr, need: int, what: str, tol: float | None) -> None:
    s = np.linalg.svd(J, compute_uv=False)
    t = (max(J.shape) * np.finfo(float).eps * (s[0] if s.size else 0.0)) if tol is None else tol
    rank = int(np.sum(s > t))
    if rank < need:
        raise InvalidInputError(
            f"J {J.shape} has rank {rank} < {need}: the {what} pseudo-inverse needs full "
            f"{'column' if what == 'left' else 'row'} rank (use numpy.linalg.pinv, or a "
            "damped inverse, at a singularity)")


def left_pinv(J: ArrayLike, *, rank_tol: float | None = None) -> FArr:
    """The left pseudo-inverse ``(J^T J)^-1 J^T`` of a tall ``J`` (m >= n) of full column rank.

    ``J^+ J = I_n``: ``J^+ e`` is the least-squares solution of ``J dq = e`` (overdetermined:
    more task rows than joints).

    Args:
        J: (m, n) matrix, m >= n.
        rank_tol: Singular values at most this count as zero (default: numpy's rule).

    Raises:
        InvalidInputError: Not 2-D, wider than tall, or of rank < n.
    """
    A = as_array(J, (-1, -1), "J")
    m, n = A.shape
    if m < n:
        raise InvalidInputError(f"the left pseudo-inverse is for a tall J (m >= n), got {A.shape}"
                                "; use right_pinv")
    _rank_check(A, n, "left", rank_tol)
    return cast(FArr, np.linalg.solve(A.T @ A, A.T))  # float64 in, float64 out


def right_pinv(J: ArrayLike, *, rank_tol: float | None = None) -> FArr:
    """The right pseudo-inverse ``J^T (J J^T)^-1`` of a wide ``J`` (m <= n) of full row rank.

    ``J J^+ = I_m``: ``J^+ e`` is the minimum-norm solution of ``J dq = e`` (redundant: more
    joints than task rows).

    Args:
        J: (m, n) matrix, m <= n.
        rank_tol: Singular values at most this count as zero (default: numpy's rule).

    Raises:
        InvalidInputError: Not 2-D, taller than wide, or of rank < m.
    """
    A = as_array(J, (-1, -1), "J")
    m, n = A.shape
    if m > n:
        raise InvalidInputError(f"the right pseudo-inverse is for a wide J (m <= n), got "
                                f"{A.shape}; use left_pinv")
    _rank_check(A, m, "right", rank_tol)
    return cast(FArr, np.linalg.solve(A @ A.T, A).T)


# ---------------------------------------------------------------------- gains, stability
def _gain_matrix(g: Any, m: int, name: str) -> FArr:
    """An (m, m) finite gain from a scalar, an (m,) diagonal or an (m, m) matrix."""
    return square_matrix(g, m, f"{name} (for this task of {m} rows)")


@dataclass(frozen=True)
class Stability:
    """The notes' stability conditions of a scheme's gain, checked numerically.

    Attributes:
        condition: What was checked, in words.
        continuous: The continuous-time condition holds (``-K`` Hurwitz; ``P`` symmetric
            positive definite).
        discrete: The sampled loop at period ``T`` is stable to first order (spectral radius of
            the error map below 1), or ``None`` when it was not checked.
        eigenvalues: Eigenvalues of ``K`` (pseudo-inverse; complex when ``K`` has complex
            eigenvalues) or of the symmetric part of ``P`` (transpose; real).
        spectral_radius: Of the error map ``I - T K`` / ``I - T J J^T P`` (``nan`` if not
            checked).
    """

    condition: str
    continuous: bool
    discrete: bool | None
    eigenvalues: NDArray[np.inexact[Any]]
    spectral_radius: float = math.nan


# ---------------------------------------------------------------------- secondary objectives
class TaskGradient:
    """A secondary velocity from a task: ``qdot0 = gain * J_s^T e_s``.

    That is minus the gradient of the cost ``1/2 ||e_s(q)||^2`` of the task ``s`` (weighted
    residual ``e_s``, Jacobian ``J_s = -de_s/dq``), scaled by ``gain`` [1/s]: the secondary
    objective of :class:`PseudoInverse`, projected into the null space of the primary task.

    Args:
        task: Any :class:`optik.tasks.Task` (e.g. a :class:`optik.PostureTask`).
        gain: ``k0 >= 0`` [1/s].
    """

    def __init__(self, task: Task, *, gain: float = 1.0) -> None:
        if not isinstance(task, Task):
            raise InvalidInputError(f"task must be an optik.tasks.Task, got {type(task).__name__}")
        self.task = task
        self.gain = check_gain(gain)
        self._bound: BoundTask | None = None

    def bind(self, robot: Robot) -> TaskGradient:
        """Compile the task on ``robot`` (once); returns ``self``."""
        self._bound = self.task.bind(robot, jacobian="exact")
        self._bound.call(np.zeros(robot.dof))  # load the compiled code now
        return self

    def cost(self, q: ArrayLike) -> float:
        """The cost ``1/2 ||e_s(q)||^2`` at ``q`` (dof,)."""
        e = self._need().evaluate(q)[0]
        return 0.5 * float(e @ e)

    def _need(self) -> BoundTask:
        if self._bound is None:
            raise InvalidInputError("bind the secondary objective to a robot first (.bind(robot))")
        return self._bound

    def __call__(self, q: FArr) -> FArr:
        """``qdot0`` (dof,) at ``q`` (dof,)."""
        e, J = self._need().call_unchecked(q)[:2]
        return self.gain * (J.T @ e)


class Posture(TaskGradient):
    """``qdot0 = gain * (q_ref - q)`` (revolute differences wrapped): toward a posture.

    Args:
        q_ref: (dof,) reference configuration.
        gain: ``k0 >= 0`` [1/s].
    """

    def __init__(self, q_ref: ArrayLike, *, gain: float = 1.0) -> None:
        super().__init__(PostureTask(q_ref), gain=gain)


class JointCentering(TaskGradient):
    r"""Siciliano's distance from the joint limits as the secondary objective.

    ``w(q) = -1/(2n) sum_i ((q_i - qbar_i) / (q_iM - q_im))^2`` (``qbar`` the mid-range),
    ``qdot0 = gain * dw/dq``; a :class:`optik.PostureTask` toward ``qbar`` with the weights
    ``1 / (sqrt(n) (q_iM - q_im))``.

    Args:
        gain: ``k0 >= 0`` [1/s].

    Raises:
        InvalidInputError: (at :meth:`bind`) a joint without finite limits.
    """

    def __init__(self, *, gain: float = 1.0) -> None:
        self.gain = check_gain(gain)
        self._bound = None
        self.task = None  # type: ignore[assignment]

    def bind(self, robot: Robot) -> JointCentering:
        """Build the posture task from ``robot``'s limits and compile it; returns ``self``."""
        lo, hi = robot.lower, robot.upper
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            bad = [robot.joint_names[i] for i in np.flatnonzero(~(np.isfinite(lo)
                                                                   & np.isfinite(hi)))]
            raise InvalidInputError(f"JointCentering needs finite joint limits; joints {bad} of "
                                    f"robot {robot.name!r} have none (use Posture(q_ref))")
        n = robot.dof
        self.task = PostureTask(0.5 * (lo + hi), weight=1.0 / (math.sqrt(n) * (hi - lo)))
        return super().bind(robot)  # type: ignore[return-value]


# ---------------------------------------------------------------------- schemes
@dataclass
class StepInfo:
    """What one step of a scheme did.

    Attributes:
        status: ``"ok"``; ``"singular"`` (pseudo-inverse: smallest singular value of ``J``
            below ``singular_tol``); ``"stuck"`` (transpose: ``P e`` in the null space of
            ``J^T`` with ``e`` above tolerance); on-line Newton: ``"converged"``,
            ``"max_iterations"`` or ``"singular"``; the QP: its status.
        iterations: Newton iterations of the step (1 for a velocity scheme).
        measure: The scheme's evidence: ``sigma_min(J)`` (pseudo-inverse),
            ``||J^T P e|| / (||J||_F ||P e||)`` (transpose), the final error norm (Newton).
    """

    status: str = "ok"
    iterations: int = 1
    measure: float = math.nan


def _kind_rows(task: FrameTask) -> tuple[int, ...]:
    if task.planar:
        return (0, 1)
    return {"pose": (0, 1, 2, 3, 4, 5), "position": (0, 1, 2), "orientation": (3, 4, 5)}[
        task.kind]


class Scheme(ABC):
    """A closed-loop IK scheme: ``step(q, x_d, xdot_d, dt) -> qdot`` on a bound frame task.

    :func:`track` calls :meth:`bind` once, then :meth:`step` at every sample. Used alone:
    ``scheme.bind(robot, optik.FrameTask(x_d))`` first.

    Attributes:
        name: A label for tables.
        target_time: ``"current"``: a velocity scheme, given the reference at ``t_k`` and
            integrated over ``[t_k, t_k + T]``; ``"next"``: a position-level scheme
            (on-line Newton) whose step computes the configuration for ``t_{k+1}``, given the
            reference of ``t_{k+1}``.
        last: The :class:`StepInfo` of the last step.
    """

    target_time: ClassVar[str] = "current"

    def __init__(self, *, name: str, jacobian: str = "geometric") -> None:
        self.name = str(name)
        self.jacobian = check_jacobian(jacobian)
        self.last = StepInfo()
        self.robot: Robot | None = None
        self.task: FrameTask | None = None

    def bind(self, robot: Robot, task: FrameTask) -> Scheme:
        """Bind the scheme to ``robot`` and its (own) frame ``task``; returns ``self``.

        The task's target is overwritten at every step; its weights are kept.

        Raises:
            InvalidInputError: ``task`` is not a :class:`optik.FrameTask`, or a gain that does
                not fit the task.
        """
        if not isinstance(task, FrameTask):
            raise InvalidInputError(f"task must be an optik.FrameTask, got {type(task).__name__}")
        self.robot, self.task = robot, task
        self._bound = task.bind(robot, jacobian=self.jacobian)  # type: ignore[arg-type]
        self._bound.call(np.zeros(robot.dof))  # load the compiled code now, not in a step
        self._dim = task.dim(robot)
        self._w = task.weight_vector(robot)
        base = _kind_rows(task)
        kept = [r for r in task.rows(robot) if r in base]
        self._full = len(base)
        self._sel = np.array([base.index(r) for r in kept], dtype=int)
        self._zero = np.zeros(self._dim)
        self._setup(robot)
        return self

    def _setup(self, robot: Robot) -> None:  # noqa: B027 (optional hook)
        """Scheme-specific preparation at :meth:`bind` (gains of the right size, ...)."""

    def _xdot(self, xdot_d: ArrayLike | None) -> FArr:
        """The unweighted feed-forward of the kept rows, (dim,)."""
        if xdot_d is None:
            return self._zero
        v = np.asarray(xdot_d, dtype=float)
        if v.shape == (self._full,) and self._full != self._dim:
            v = v[self._sel]
        return as_array(v, (self._dim,), "xdot_d")

    def step(self, q: ArrayLike, x_d: ArrayLike, xdot_d: ArrayLike | None, dt: float) -> FArr:
        """The joint velocity (dof,) for one period at ``q`` toward the reference.

        Args:
            q: (dof,) configuration.
            x_d: The reference (whatever the bound task's target takes: (4, 4), (3,), (2,)).
            xdot_d: Its velocity: the kept rows (dim,) or all the rows of the task's kind
                ((6,) twist ``[v; omega]`` in the base frame for a pose, (3,) / (2,) for a
                position), or ``None`` (no feed-forward).
            dt: Period ``T`` [s].

        Raises:
            InvalidInputError: Not bound, or bad inputs.
        """
        if self.task is None or self.robot is None:
            raise InvalidInputError(f"scheme {self.name!r} is not bound: call "
                                    "scheme.bind(robot, optik.FrameTask(x_d)) or use clik.track")
        qa = as_configuration(q, self.robot.dof)
        dt_ = float(dt)
        if not (math.isfinite(dt_) and dt_ > 0):
            raise InvalidInputError(f"dt must be a positive, finite period [s], got {dt!r}")
        self.task.target = x_d
        qdot, self.last = self._step(qa, self._xdot(xdot_d), dt_)
        return qdot

    @abstractmethod
    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        """``(qdot, info)`` for the bound task (target set); ``xdot_d`` unweighted (dim,)."""

    def stability(self, dt: float | None = None, q: ArrayLike | None = None) -> Stability:
        """The scheme's stability conditions (see :class:`Stability`), if it has any."""
        return Stability("none (no gain condition for this scheme)", True, None, np.zeros(0))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class PseudoInverse(Scheme):
    """``qdot = J^+ (xdot_d + K e) + (I - J^+ J) qdot0``: CLIK with the pseudo-inverse.

    ``J^+`` is the Moore-Penrose pseudo-inverse (by SVD; for a ``J`` of full row rank the
    right pseudo-inverse ``J^T (J J^T)^-1``), or with ``damping`` ``lambda > 0`` the damped
    one ``J^T (J J^T + lambda^2 I)^-1``.

    Args:
        gain: ``K`` [1/s]: scalar, (dim,) diagonal or (dim, dim) matrix (in the task's
            weighted units). Stable when ``-K`` is Hurwitz (see :meth:`stability`); it is not
            required, so an unstable gain can be shown.
        secondary: The secondary velocity ``qdot0``: a :class:`TaskGradient`
            (:class:`JointCentering`, :class:`Posture`, ...) or a callable ``q -> qdot0``
            (dof,); ``None`` for none.
        damping: ``lambda >= 0`` [task units].
        singular_tol: The step reports ``"singular"`` when ``sigma_min(J)`` is below it.
        jacobian: ``"geometric"`` (textbook; the feed-forward twist is exact for it) or
            ``"exact"``.
        name: Label.
    """

    def __init__(self, *, gain: ArrayLike = 10.0,
                 secondary: TaskGradient | Callable[[FArr], ArrayLike] | None = None,
                 damping: float = 0.0, singular_tol: float = 1e-6,
                 jacobian: str = "geometric", name: str | None = None) -> None:
        super().__init__(name=name or ("pseudo-inverse" if not damping else "damped pinv"),
                         jacobian=jacobian)
        self.gain = gain
        if secondary is not None and not callable(secondary):
            raise InvalidInputError("secondary must be a TaskGradient or a callable q -> qdot0")
        self.secondary = secondary
        self.damping = check_gain(damping, "damping")
        self.singular_tol = check_gain(singular_tol, "singular_tol")

    def _setup(self, robot: Robot) -> None:
        self.K = _gain_matrix(self.gain, self._dim, "gain")
        if isinstance(self.secondary, TaskGradient):
            self.secondary.bind(robot)

    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        e, J = self._bound.call_unchecked(q)[:2]
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
        if self.damping > 0:
            inv = s / (s * s + self.damping ** 2)
        else:
            cut = max(J.shape) * np.finfo(float).eps * (s[0] if s.size else 0.0)
            inv = np.where(s > cut, 1.0 / np.where(s > cut, s, 1.0), 0.0)
        Jp = (Vt.T * inv) @ U.T
        qdot = Jp @ (self._w * xdot_d + self.K @ e)
        if self.secondary is not None:
            q0 = as_array(self.secondary(q), (q.shape[0],), "qdot0 (the secondary velocity)")
            qdot = qdot + q0 - Jp @ (J @ q0)
        smin = float(s[-1]) if s.size else 0.0
        return qdot, StepInfo("singular" if smin < self.singular_tol else "ok", 1, smin)

    def stability(self, dt: float | None = None, q: ArrayLike | None = None) -> Stability:
        """``-K`` Hurwitz (continuous time) and ``rho(I - dt K) < 1`` (sampled at ``dt``).

        Valid where ``J`` has full row rank (then ``e_dot = -K e``); needs :meth:`bind` (or
        a matrix gain) to know the size.
        """
        K = _gain_matrix(self.gain, getattr(self, "_dim", np.shape(self.gain)[0]
                                            if np.ndim(self.gain) else 1), "gain")
        lam = np.linalg.eigvals(K)
        cont = bool(np.all(lam.real > 0))
        disc, rho = None, math.nan
        if dt is not None:
            rho = float(np.max(np.abs(np.linalg.eigvals(np.eye(K.shape[0]) - dt * K))))
            disc = rho < 1.0
        return Stability("-K Hurwitz (Re eig(K) > 0); sampled: rho(I - T K) < 1", cont, disc,
                         lam, rho)


class Transpose(Scheme):
    """``qdot = J^T P e``: CLIK with the Jacobian transpose (no inverse, no feed-forward).

    Args:
        gain: ``P`` [1/s]: scalar, (dim,) diagonal or (dim, dim); stable (constant target)
            when symmetric positive definite (see :meth:`stability`; not required).
        stuck_tol: The step reports ``"stuck"`` when
            ``||J^T P e|| <= stuck_tol ||J||_F ||P e||``
            (``P e`` in the null space of ``J^T``) while the target is not reached.
        tol, tol_angle: What "reached" means for that check [m], [rad] (default
            ``tol_angle = tol``).
        jacobian: ``"geometric"`` or ``"exact"``.
        name: Label.
    """

    def __init__(self, *, gain: ArrayLike = 10.0, stuck_tol: float = 1e-6, tol: float = 1e-6,
                 tol_angle: float | None = None, jacobian: str = "geometric",
                 name: str = "transpose") -> None:
        super().__init__(name=name, jacobian=jacobian)
        self.gain = gain
        self.stuck_tol = check_gain(stuck_tol, "stuck_tol")
        self.tol = check_gain(tol, "tol")
        self.tol_angle = self.tol if tol_angle is None else check_gain(tol_angle, "tol_angle")

    def _setup(self, robot: Robot) -> None:
        self.P = _gain_matrix(self.gain, self._dim, "gain")

    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        e, J, T = self._bound.call_unchecked(q)
        Pe = self.P @ e
        qdot = J.T @ Pe
        den = math.sqrt(float(np.vdot(J, J)) * float(Pe @ Pe))  # ||J||_F ||P e||
        ratio = math.sqrt(float(qdot @ qdot)) / den if den > 0 else 0.0
        status = "ok"
        if ratio <= self.stuck_tol and not self.task.pose_reached(  # type: ignore[union-attr]
                T, tol_p=self.tol, tol_r=self.tol_angle):
            status = "stuck"
        return qdot, StepInfo(status, 1, ratio)

    def stability(self, dt: float | None = None, q: ArrayLike | None = None) -> Stability:
        """``P`` symmetric positive definite, and the sampled loop at ``dt``.

        The sampled condition ``rho(I - dt J J^T P) < 1`` is checked at ``q`` (after
        :meth:`bind`), where ``e_{k+1} = (I - dt J J^T P) e_k`` to first order.
        """
        m = getattr(self, "_dim", np.shape(self.gain)[0] if np.ndim(self.gain) else 1)
        P = _gain_matrix(self.gain, m, "gain")
        sym = bool(np.allclose(P, P.T, atol=1e-12 * max(1.0, float(np.abs(P).max()))))
        lam = np.linalg.eigvalsh(0.5 * (P + P.T))
        cont = sym and bool(np.all(lam > 0))
        disc, rho = None, math.nan
        if dt is not None and q is not None and self.robot is not None:
            J = self._bound.evaluate(q)[1]
            rho = float(np.max(np.abs(np.linalg.eigvals(np.eye(m) - dt * J @ J.T @ P))))
            disc = rho < 1.0
        return Stability("P symmetric positive definite; sampled: rho(I - T J J^T P) < 1 at q0",
                         cont, disc, lam, rho)


class OnlineNewton(Scheme):
    """On-line repeated Newton: from the previous solution, ``dq = J^+ e`` up to ``max_iter``.

    At each sample the reference of ``t_{k+1}`` is solved from ``q_k`` (``target_time =
    "next"``); the velocity returned is ``(q_{k+1} - q_k) / T``, so that the loop's
    integration lands on the Newton iterate. Iterations stop when the target is reached
    (``tol`` [m], ``tol_angle`` [rad], checked on the pose of the same compiled call).

    Args:
        max_iter: Newton iterations per step (1-2 in the notes).
        tol, tol_angle: Reached when the position error <= ``tol`` and the rotation angle
            <= ``tol_angle`` (default ``tol``).
        singular_tol: Stop the step (status ``"singular"``) before an iteration whose
            ``sigma_min(J)`` is below it (0: never).
        clamp_limits: Clip every iterate to the joint limits (a step at a limit then cannot
            converge: status ``"max_iterations"``).
        jacobian: ``"geometric"`` or ``"exact"``.
        name: Label.
    """

    target_time: ClassVar[str] = "next"

    def __init__(self, *, max_iter: int = 2, tol: float = 1e-6, tol_angle: float | None = None,
                 singular_tol: float = 0.0, clamp_limits: bool = False,
                 jacobian: str = "geometric", name: str | None = None) -> None:
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) \
                or max_iter < 1:
            raise InvalidInputError(f"max_iter must be an integer >= 1, got {max_iter!r}")
        super().__init__(name=name or f"on-line Newton ({max_iter} it.)", jacobian=jacobian)
        self.max_iter = int(max_iter)
        self.tol = check_gain(tol, "tol")
        self.tol_angle = self.tol if tol_angle is None else check_gain(tol_angle, "tol_angle")
        self.singular_tol = check_gain(singular_tol, "singular_tol")
        self.clamp_limits = bool(clamp_limits)

    def _setup(self, robot: Robot) -> None:
        self._lo, self._hi = robot.lower, robot.upper

    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        task = self.task
        assert task is not None
        qk = q.copy()
        its, status, err = 0, "max_iterations", math.nan
        for i in range(self.max_iter + 1):
            e, J, T = self._bound.call_unchecked(qk)
            err = float(np.linalg.norm(e))
            if task.pose_reached(T, tol_p=self.tol, tol_r=self.tol_angle):
                status = "converged"
                break
            if i == self.max_iter:
                break
            if self.singular_tol > 0 and np.linalg.svd(J, compute_uv=False)[-1] \
                    < self.singular_tol:
                status = "singular"
                break
            qk = qk + newton_step(J, e)
            if self.clamp_limits:
                qk = np.clip(qk, self._lo, self._hi)
            its += 1
        return (qk - q) / dt, StepInfo(status, its, err)


def diffik_available() -> bool:
    """Whether this optik has the per-step QP :class:`optik.DiffIK` (for :class:`DiffIKScheme`)."""
    try:
        from . import diffik  # noqa: F401
    except ImportError:
        return False
    return True


class DiffIKScheme(Scheme):
    """The per-step QP :class:`optik.DiffIK` as a CLIK scheme (the hook for the QP family).

    At :meth:`bind`, ``optik.DiffIK(robot, [task, *tasks], **options)`` is built once with the
    tracked frame task (its gain set to ``gain``); each step sets the task's target and
    returns ``DiffIK.step(q, dt, feedforward=...)`` (joint and velocity limits enforced by the
    QP). A failed QP commands zero velocity with status ``"infeasible"``.

    Args:
        gain: Task gain ``K`` [1/s] (scalar).
        tasks: Further soft tasks (e.g. an :class:`optik.PostureTask` with a small weight).
        name: Label.
        **options: Passed to ``optik.DiffIK`` (``limits``, ``solver``, ``damping``, ...).

    Raises:
        SolverNotFoundError: (at :meth:`bind`) this optik has no ``optik.DiffIK``.
    """

    def __init__(self, *, gain: float = 10.0, tasks: Sequence[Task] = (), name: str = "QP (DiffIK)",
                 jacobian: str = "geometric", **options: Any) -> None:
        super().__init__(name=name, jacobian=jacobian)
        self.gain = check_gain(gain)
        self.tasks = list(tasks)
        self.options = dict(options)

    def _setup(self, robot: Robot) -> None:
        if not diffik_available():
            raise SolverNotFoundError("DiffIK", [], "optik.DiffIK (the per-step QP) is not part "
                                      "of this optik version", kind="CLIK scheme")
        from .diffik import DiffIK

        assert self.task is not None
        self.task.gain = self.gain
        opts = {"jacobian": self.jacobian, **self.options}
        self._ik = DiffIK(robot, [self.task, *self.tasks], **opts)
        self._ik.evaluate(np.zeros(robot.dof))  # load the compiled code now, not in a step
        self._ff: list[Any] = [None] * (1 + len(self.tasks))

    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        self._ff[0] = xdot_d
        try:
            v = self._ik.step(q, dt, feedforward=self._ff)
        except OptikError as exc:  # InfeasibleStepError: the QP found no velocity
            res = getattr(exc, "result", None)
            return np.zeros(q.shape[0]), StepInfo(str(getattr(res, "status", "infeasible")), 1)
        return np.asarray(v, dtype=float), StepInfo("ok", 1)


# ---------------------------------------------------------------------- trajectories
def _split(ref: Any) -> tuple[Any, Any]:
    if isinstance(ref, tuple) and len(ref) == 2:
        return ref
    return ref, None


def constant(x_d: ArrayLike) -> Trajectory:
    """A constant reference ``t -> (x_d, None)`` (regulation: no feed-forward).

    Args:
        x_d: (4, 4) pose, (3,) or (2,) position [m].
    """
    parse_target(x_d)
    x = np.array(x_d, dtype=float)
    return lambda t: (x, None)


def _pose_or_position(p: FArr, R: FArr | None) -> FArr:
    if R is None:
        return p
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _orientation(orientation: ArrayLike | None, dim: int) -> FArr | None:
    if orientation is None:
        return None
    if dim != 3:
        raise InvalidInputError("an orientation needs 3-D positions")
    R = as_array(orientation, (3, 3), "orientation")
    parse_target(_pose_or_position(np.zeros(3), R))  # checks it is a rotation
    return R


def line(p0: ArrayLike, p1: ArrayLike, duration: float, *,
         orientation: ArrayLike | None = None) -> Trajectory:
    """A straight line from ``p0`` to ``p1`` in ``duration`` [s], quintic (rest-to-rest) timing.

    ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = t / duration`` clipped to [0, 1].

    Args:
        p0: (3,) or (2,) start position [m].
        p1: End position, same shape [m].
        duration: [s].
        orientation: (3, 3) constant orientation: the reference is then a pose (4, 4) with
            the twist ``[p_dot; 0]``.

    Returns:
        ``t -> (x_d, xdot_d)``.
    """
    a = as_array(p0, (-1,), "p0")
    b = as_array(p1, (a.shape[0],), "p1")
    if a.shape[0] not in (2, 3):
        raise InvalidInputError(f"p0, p1 must be (2,) or (3,) positions, got {a.shape}")
    D = check_gain(duration, "duration")
    if D <= 0:
        raise InvalidInputError("duration must be > 0")
    R = _orientation(orientation, a.shape[0])

    def ref(t: float) -> tuple[FArr, FArr]:
        tau = min(max(float(t) / D, 0.0), 1.0)
        s = tau ** 3 * (10 - 15 * tau + 6 * tau * tau)
        ds = 30 * tau * tau * (1 - tau) ** 2 / D
        p, v = a + s * (b - a), ds * (b - a)
        return _pose_or_position(p, R), (v if R is None else np.concatenate([v, np.zeros(3)]))

    return ref


def circle(center: ArrayLike, radius: float, period: float, *,
           axes: ArrayLike | None = None, orientation: ArrayLike | None = None,
           phase: float = 0.0) -> Trajectory:
    """A circle at constant speed: ``p = c + r (cos(w t + phase) u + sin(w t + phase) v)``.

    Args:
        center: (3,) or (2,) centre [m].
        radius: [m].
        period: One turn [s] (``w = 2 pi / period``).
        axes: (2, 3) orthonormal ``u, v`` of the plane (default the x-y plane).
        orientation: (3, 3) constant orientation (a pose reference, twist ``[p_dot; 0]``).
        phase: [rad].

    Returns:
        ``t -> (x_d, xdot_d)``.
    """
    c = as_array(center, (-1,), "center")
    n = c.shape[0]
    if n not in (2, 3):
        raise InvalidInputError(f"center must be (2,) or (3,), got {c.shape}")
    r, P = check_gain(radius, "radius"), check_gain(period, "period")
    if P <= 0:
        raise InvalidInputError("period must be > 0")
    if axes is None:
        uv = np.eye(n)[:2]
    else:
        uv = as_array(axes, (2, n), "axes")
        if not np.allclose(uv @ uv.T, np.eye(2), atol=1e-9):
            raise InvalidInputError("axes must be two orthonormal vectors")
    R = _orientation(orientation, n)
    w = 2 * math.pi / P

    def ref(t: float) -> tuple[FArr, FArr]:
        a = w * float(t) + phase
        p = c + r * (math.cos(a) * uv[0] + math.sin(a) * uv[1])
        v = r * w * (-math.sin(a) * uv[0] + math.cos(a) * uv[1])
        return _pose_or_position(p, R), (v if R is None else np.concatenate([v, np.zeros(3)]))

    return ref


# ---------------------------------------------------------------------- the loop
@dataclass(eq=False)
class TrackingResult:
    """Time series of :func:`track` over ``K`` steps (``K`` = steps run).

    Attributes:
        scheme: The scheme's name.
        T: Period [s].
        status: One of :data:`RUN_STATUSES`: ``"reached"`` (the last sample within ``tol``,
            ``tol_angle``), ``"not_reached"``, ``"stuck"`` (not reached and the last step
            reported ``"stuck"``: ``qdot = 0`` with ``e != 0``), ``"diverged"`` (a
            non-finite or huge velocity: the run stopped there).
        t: (K + 1,) sample times [s].
        q: (K + 1, dof) configurations.
        qdot: (K, dof) joint velocities commanded.
        position_error: (K + 1,) ``||p_d(t_k) - p(q_k)||`` [m] (kept rows).
        orientation_error: (K + 1,) rotation angle between ``R(q_k)`` and ``R_d(t_k)`` [rad]
            (0 for a position task).
        limit_margin: (K + 1, dof) distance of each joint to its nearer position limit
            (negative: outside; ``inf`` unlimited) [rad] / [m].
        velocity_margin: (K,) smallest ``vmax_i - |qdot_i|`` (``inf`` without limits).
        iterations: (K,) Newton iterations per step (1 for velocity schemes).
        step_time: (K,) wall time of each ``scheme.step`` [s].
        step_status: (K,) each step's :attr:`StepInfo.status`.
        measure: (K,) each step's :attr:`StepInfo.measure`.
        position: (K + 1, 3) the frame's position (from the FK).
        target: (K + 1, 3) the reference position.
        info: ``{"stability": Stability at q0, "reached_at": first sample within tolerance
            or None, "diverged_at": the step whose velocity diverged (not integrated;
            excluded from the arrays) or None}``.
    """

    scheme: str
    T: float
    status: str
    t: FArr
    q: FArr
    qdot: FArr
    position_error: FArr
    orientation_error: FArr
    limit_margin: FArr
    velocity_margin: FArr
    iterations: NDArray[np.int64]
    step_time: FArr
    step_status: list[str]
    measure: FArr
    position: FArr
    target: FArr
    info: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"TrackingResult(scheme={self.scheme!r}, status={self.status!r}, "
                f"steps={self.steps}, T={self.T:g}, max_position_error="
                f"{float(self.position_error.max()):.3g}, max_orientation_error="
                f"{float(self.orientation_error.max()):.3g})")

    @property
    def steps(self) -> int:
        """Steps run ``K``."""
        return int(self.qdot.shape[0])

    @property
    def min_limit_margin(self) -> FArr:
        """(K + 1,) smallest joint-limit margin at each sample."""
        return self.limit_margin.min(axis=1)

    def path_length(self) -> float:
        """``sum_k ||q_{k+1} - q_k||``: the length of the path in joint space."""
        return float(np.linalg.norm(np.diff(self.q, axis=0), axis=1).sum())

    def summary(self) -> dict[str, Any]:
        """The comparison row: errors, margins, iterations, time per step, failed steps."""
        ok = {"ok", "converged", "optimal"}
        st = np.asarray(self.step_time)
        return {
            "scheme": self.scheme, "status": self.status, "steps": self.steps,
            "max_position_error": float(self.position_error.max()),
            "rms_position_error": float(np.sqrt(np.mean(self.position_error ** 2))),
            "max_orientation_error": float(self.orientation_error.max()),
            "min_limit_margin": float(self.min_limit_margin.min()),
            "mean_iterations": float(self.iterations.mean()) if self.steps else 0.0,
            "max_iterations": int(self.iterations.max()) if self.steps else 0,
            "mean_step_time": float(st.mean()) if st.size else 0.0,
            "median_step_time": float(np.median(st)) if st.size else 0.0,
            "failed_steps": int(sum(s not in ok for s in self.step_status)),
        }


def track(robot: Robot, scheme: Scheme, trajectory: Trajectory, *, q0: ArrayLike,
          T: float = 0.04, steps: int | None = None, duration: float | None = None,
          frame: str | None = None, weights: ArrayLike | None = None, tol: float = 1e-6,
          tol_angle: float | None = None, stop_at_tol: bool = False,
          max_speed: float = 1e6) -> TrackingResult:
    """Run ``scheme`` along ``trajectory`` at the period ``T``: ``q_{k+1} = q_k + T qdot_k``.

    At sample ``t_k = k T`` the reference ``(x_d, xdot_d) = trajectory(t_k)`` is recorded
    against ``q_k`` (errors from the FK), then ``qdot_k = scheme.step(q_k, x_d, xdot_d, T)``
    (a scheme with ``target_time == "next"`` gets the reference of ``t_{k+1}``) and the
    configuration is integrated (explicit Euler, as a sampled controller does). With
    ``T = 1`` and a :func:`constant` target this is the classical iteration
    ``q_{k+1} = q_k + step`` (e.g. ``gamma J^T e`` or ``alpha J^+ e``).

    Args:
        robot: The robot.
        scheme: A :class:`Scheme` (bound here to a new :class:`optik.FrameTask`).
        trajectory: ``t -> (x_d, xdot_d)`` or ``t -> x_d``: (4, 4) pose with a (6,) twist
            ``[v; omega]`` (base frame), (3,) or (2,) position with its velocity; a ``None``
            velocity means no feed-forward. See :func:`line`, :func:`circle`,
            :func:`constant`.
        q0: (dof,) start.
        T: Period [s].
        steps: Number of steps ``N`` (or ``duration``).
        duration: ``N = ceil(duration / T)``.
        frame: Tracked frame (default: the tip).
        weights: Row weights of the frame task (see :class:`optik.FrameTask`).
        tol: A sample is "reached" when its position error is at most ``tol`` [m] ...
        tol_angle: ... and its rotation angle at most ``tol_angle`` [rad] (default ``tol``).
        stop_at_tol: Stop at the first sample within ``tol`` (an iterative solve).
        max_speed: A commanded joint speed above this [rad/s] counts as divergence.

    Returns:
        The :class:`TrackingResult`.

    Raises:
        InvalidInputError: Bad period, steps, start, trajectory output or gains.
    """
    if not isinstance(scheme, Scheme):
        raise InvalidInputError(f"scheme must be an optik.clik.Scheme, got {type(scheme).__name__}")
    T_ = float(T)
    if not (math.isfinite(T_) and T_ > 0):
        raise InvalidInputError(f"T must be a positive, finite period [s], got {T!r}")
    if (steps is None) == (duration is None):
        raise InvalidInputError("give exactly one of steps and duration")
    if steps is not None:
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise InvalidInputError(f"steps must be an integer >= 1, got {steps!r}")
        N = int(steps)
    else:
        D = check_gain(duration, "duration")
        N = max(1, math.ceil(D / T_ - 1e-9))
    tp = check_gain(tol, "tol")
    tr = tp if tol_angle is None else check_gain(tol_angle, "tol_angle")
    n = robot.dof
    q = np.array(as_configuration(q0, n, "q0"), dtype=float)
    x0, _ = _split(trajectory(0.0))
    task = FrameTask(x0, frame, weights=weights)
    monitor = FrameTask(x0, frame, weights=weights)
    scheme.bind(robot, task)
    fk = robot.function("fk", task.frame)
    lo, hi, vmax = robot.lower, robot.upper, robot.velocity_limits
    stab = scheme.stability(T_, q)

    qs = np.zeros((N + 1, n))
    qd = np.zeros((N, n))
    pe, oe = np.zeros(N + 1), np.zeros(N + 1)
    margin = np.zeros((N + 1, n))
    vm = np.full(N, np.inf)
    its = np.zeros(N, dtype=np.int64)
    times, meas = np.zeros(N), np.full(N, np.nan)
    pos, tgt = np.zeros((N + 1, 3)), np.zeros((N + 1, 3))
    sts: list[str] = []
    status = ""
    reached_at: int | None = None
    diverged_at: int | None = None
    nxt = _split(trajectory(0.0))
    K = N
    for k in range(N + 1):
        ref = nxt
        monitor.target = ref[0]
        out = fk(q)
        Tq = out[0] if isinstance(out, tuple) else out
        qs[k] = q
        pe[k], oe[k] = monitor.pose_errors(Tq)
        pos[k] = Tq[:3, 3]
        tgt[k] = monitor.target_pose[:3, 3]
        margin[k] = np.minimum(q - lo, hi - q)
        reached = pe[k] <= tp and oe[k] <= tr
        if reached and reached_at is None:
            reached_at = k
        if k == N or (stop_at_tol and reached):
            K = k
            break
        nxt = _split(trajectory((k + 1) * T_))
        x, xd = nxt if scheme.target_time == "next" else ref
        t0 = time.perf_counter()
        v = scheme.step(q, x, xd, T_)
        times[k] = time.perf_counter() - t0
        info = scheme.last
        sts.append(info.status)
        its[k], meas[k] = info.iterations, info.measure
        if not np.isfinite(v).all() or float(np.abs(v).max(initial=0.0)) > max_speed:
            status, K = "diverged", k
            diverged_at = k
            break
        qd[k] = v
        vm[k] = float(np.min(vmax - np.abs(v)))
        q = q + T_ * v
    if status != "diverged":
        final_reached = pe[K] <= tp and oe[K] <= tr
        if final_reached:
            status = "reached"
        elif sts and sts[-1] == "stuck":
            status = "stuck"
        else:
            status = "not_reached"
    steps_run = K
    return TrackingResult(
        scheme=scheme.name, T=T_, status=status, t=np.arange(K + 1, dtype=float) * T_, q=qs[:K + 1],
        qdot=qd[:steps_run], position_error=pe[:K + 1], orientation_error=oe[:K + 1],
        limit_margin=margin[:K + 1], velocity_margin=vm[:steps_run], iterations=its[:steps_run],
        step_time=times[:steps_run], step_status=sts[:steps_run], measure=meas[:steps_run],
        position=pos[:K + 1], target=tgt[:K + 1],
        info={"stability": stab, "reached_at": reached_at, "diverged_at": diverged_at})
