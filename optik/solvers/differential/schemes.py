r"""The lecture's closed-loop IK (CLIK) schemes: velocity laws run at a period ``dt``.

Siciliano's schemes, one object each, all driven by one loop (:func:`~.tracking.track`):

- :class:`PseudoInverse`: ``qdot = J^+ (xdot_d + K e) + (I - J^+ J) qdot0`` -- feed-forward of
  the reference velocity, feedback gain ``K``, and a secondary objective ``qdot0`` (e.g. the
  gradient of a joint-centering or posture cost, :class:`JointCentering`, :class:`Posture`)
  projected into the null space of ``J``. With ``J`` of full row rank, a constant target and
  the feed-forward the error needs (below), the error obeys ``e_dot = -K e``: it decays
  exponentially when ``-K`` is Hurwitz (every eigenvalue of ``K`` in the right half plane);
  integrated with the period ``dt`` (Euler, ``e_{k+1} = (I - dt K) e_k``) when the spectral
  radius of ``I - dt K`` is below 1.
- :class:`AngleAxis`: Siciliano's scheme for the angle-axis ("cross") orientation error
  ``e_O = 1/2 (n x n_d + s x s_d + a x a_d)``, whose rate is ``e_O_dot = L^T w_d - L w``:
  ``qdot = J^+ [p_dot_d + K_P e_P; L^-1 (L^T w_d + K_O e_O)]`` with the geometric ``J``
  (``L``: :func:`optik.spatial.l_matrix`).
- :class:`Transpose`: ``qdot = J^T P e`` -- no inverse. For a constant target,
  ``V = 1/2 e^T P e`` decreases, ``V_dot = -e^T P J J^T P e <= 0``, when ``P`` is symmetric
  positive definite; the scheme *gets stuck* (``qdot = 0`` with ``e != 0``) where ``P e`` lies
  in the null space of ``J^T``. The step reports it (status ``"stuck"``).
- :class:`OnlineNewton`: at ``t_k = t_{k-1} + dt`` start from the previous solution and run a
  few Newton iterations ``dq = J^+ e`` (usually 1-2) on the reference of ``t_k``; the
  iterations of every step are counted.

**The feed-forward each orientation error needs.** The reference gives its velocity as a
twist ``[p_dot_d; w_d]`` (base frame). The error ``e`` of the task moves as
``e_dot = F w_d - M w`` (:func:`optik.spatial.orientation_error_rates`), and the task's
Jacobian is either exact (``-de/dq = M J_w``: ``jacobian="exact"``, and the analytical
Jacobian ``E(phi)^-1 J_w`` of the Euler-angle errors) or the geometric ``J_w``. The error
then follows ``e_dot = -K e`` exactly when the scheme feeds forward ``F w_d`` (exact
Jacobian) or ``M^-1 F w_d`` (geometric Jacobian), which is what :class:`PseudoInverse` does
by default (``feedforward="error"``):

==============  ==========================  ==================================================
error           Jacobian (geometric)        angular feed-forward
==============  ==========================  ==================================================
``rotvec``      ``J_w``                     ``R R_d^T w_d`` (``= w_d`` at the target)
``cross``       ``J_w``                     ``L^-1 L^T w_d`` (:class:`AngleAxis`: Siciliano's)
``quaternion``  ``J_w``                     ``(eta I + S(eps))^-1 (eta I - S(eps)) w_d``
``rpy, zyz``    ``E(phi)^-1 J_w`` (exact)   ``E(phi_d)^-1 w_d`` (the Euler-angle rates)
``body_twist``  body Jacobian               ``[R^T (p_dot_d - w_d x (p_d - p)); R^T w_d]``
==============  ==========================  ==================================================

With ``jacobian="exact"`` it is ``F w_d`` (e.g. ``L^T w_d`` for cross, ``1/2 (eta I -
S(eps)) w_d`` for the quaternion). ``feedforward="twist"`` passes the twist itself (``w_d``):
right to first order in the error for rotvec, cross and the geometric quaternion, wrong for
the Euler angles and every exact Jacobian (the lag it leaves is measured in
``tests/test_clik.py``); ``"none"`` feeds back only.

The per-step QP is a scheme too (:class:`~.diffik.DiffIKScheme`). A scheme reads its task
through :mod:`optik.tasks`: the loop builds an :class:`optik.FrameTask` for the trajectory's
kind of target (with the orientation error ``error``) and the scheme binds it, so each
evaluation of ``(e, J)`` (``e`` = target - current, ``J = -de/dq``) is one compiled call. The
step algebra (pseudo-inverses, the Newton step) is :mod:`optik.solvers.linalg`'s.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validate import as_array, as_configuration, period, real_array, real_number, square_matrix
from ...build import CompiledFunction
from ...exceptions import InvalidInputError, InvalidOptionError
from ...spatial import sym as _sym
from ...tasks import FrameTask, PostureTask, Task
from ...tasks.base import BoundTask, check_jacobian
from ..linalg import newton_step, pinv

if TYPE_CHECKING:  # pragma: no cover
    from ...robot import Robot

__all__ = [
    "FEEDFORWARDS",
    "AngleAxis",
    "JointCentering",
    "OnlineNewton",
    "Posture",
    "PseudoInverse",
    "Scheme",
    "Stability",
    "StepInfo",
    "TaskGradient",
    "Transpose",
    "feedforward_function",
]

FArr = NDArray[np.float64]
#: What :class:`PseudoInverse` feeds forward: the rate of its own error (``"error"``), the
#: reference twist as given (``"twist"``), or nothing (``"none"``).
FEEDFORWARDS = ("error", "twist", "none")


def _nonneg(x: Any, name: str) -> float:
    """A finite real number >= 0 (not a bool or text: the scheme's scalar options)."""
    return real_number(x, name, minimum=0.0)


def _feedforward_mode(mode: Any) -> str:
    if not isinstance(mode, str) or mode not in FEEDFORWARDS:
        raise InvalidOptionError(f"unknown feedforward {mode!r:.60}; valid: {list(FEEDFORWARDS)}",
                                 option="feedforward", valid=FEEDFORWARDS)
    return mode


def _stability_args(dt: Any, q: Any, robot: Robot | None) -> tuple[float | None, FArr | None]:
    """:meth:`Scheme.stability`'s ``dt`` and ``q`` checked (either may be None)."""
    d = None if dt is None else period(dt)
    qa = None if q is None or robot is None else as_configuration(q, robot.dof)
    return d, qa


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
        discrete: The sampled loop at period ``dt`` is stable to first order (spectral radius of
            the error map below 1), or ``None`` when it was not checked.
        eigenvalues: Eigenvalues of ``K`` (pseudo-inverse; complex when ``K`` has complex
            eigenvalues) or of the symmetric part of ``P`` (transpose; real).
        spectral_radius: Of the error map ``I - dt K`` / ``I - dt J J^T P`` (``nan`` if not
            checked).
    """

    condition: str
    continuous: bool
    discrete: bool | None
    eigenvalues: NDArray[np.inexact[Any]]
    spectral_radius: float = math.nan


# ---------------------------------------------------------------------- feed-forward
_FF_CACHE: dict[tuple[str, str, bool], CompiledFunction] = {}
_L_CACHE: list[CompiledFunction] = []


def _exact_jacobian(error: str, jacobian: str) -> bool:
    """Whether a frame task's Jacobian is ``-de/dq`` (the Euler angles' analytical one is)."""
    return jacobian == "exact" or error in ("rpy", "zyz")


def feedforward_function(error: str, kind: str, exact: bool) -> CompiledFunction:
    """The compiled map ``(T, T_d, v) -> f``: the feed-forward the error ``error`` needs.

    ``f`` is the rate the reference gives the task's residual while ``q`` stands still,
    ``F v`` (``exact``: the task's Jacobian is ``-de/dq``), or that rate in the units of the
    geometric Jacobian, ``M^-1 F v`` (see the module docs; ``F``, ``M`` from
    :func:`optik.spatial.orientation_error_rates`). Position rows are ``p_dot_d`` (world).

    Args:
        error: The task's orientation-error kind (:data:`optik.tasks.frame.ERRORS`).
        kind: ``"pose"`` (``v`` the (6,) twist ``[p_dot_d; w_d]``, ``f`` (6,)) or
            ``"orientation"`` (``v = w_d`` (3,), ``f`` (3,)).
        exact: The task's Jacobian is exact (see :func:`_exact_jacobian`).

    Returns:
        The compiled function of ``T`` (4, 4), ``T_d`` (4, 4) and ``v`` (C where a compiler
        is available, see :class:`optik.build.CompiledFunction`), built once per ``(error,
        kind, exact)`` and kept; ``.function`` is the ``casadi.Function``.
    """
    key = (error, kind, bool(exact))
    fn = _FF_CACHE.get(key)
    if fn is not None:
        return fn
    T, Td = ca.SX.sym("T", 4, 4), ca.SX.sym("T_d", 4, 4)
    n = 6 if kind == "pose" else 3
    v = ca.SX.sym("v", n)
    R, Rd, p, pd = T[:3, :3], Td[:3, :3], T[:3, 3], Td[:3, 3]
    w = v[3:] if n == 6 else v
    if error == "body_twist":
        # V_b = log(T^-1 T_d): the target's world twist seen in the frame, [R^T (p_dot_d -
        # w_d x (p_d - p)); R^T w_d], moves V_b by J_l^-1(V_b) times itself (exact case;
        # derived here by differentiating V_b along the target's motion).
        geo = ca.vertcat(ca.mtimes(R.T, v[:3] - ca.cross(w, pd - p)), ca.mtimes(R.T, w))
        if exact:
            eps = ca.SX.sym("eps")
            Tm = ca.vertcat(ca.horzcat(Rd + eps * ca.mtimes(_sym.skew(w), Rd),
                                       pd + eps * v[:3]), ca.horzcat(0, 0, 0, 1))
            f = ca.substitute(ca.jacobian(_sym.body_twist(T, Tm), eps), eps, 0)
        else:
            f = geo
    else:
        F, M = _sym.orientation_error_rates(R, Rd, error)
        fo = ca.mtimes(F, w)
        if not exact:
            fo = ca.solve(M, fo)
        f = ca.vertcat(v[:3], fo) if n == 6 else fo
    fn = CompiledFunction(ca.Function(f"optik_feedforward_{error}_{kind}_{int(exact)}",
                                      [T, Td, v], [ca.densify(f)], ["T", "T_d", "v"], ["f"],
                                      {"cse": True}))
    _FF_CACHE[key] = fn
    return fn


def _l_function() -> CompiledFunction:
    """``(R, R_d) -> L`` (3, 3), :func:`optik.spatial.l_matrix` compiled (built once)."""
    if not _L_CACHE:
        R, Rd = ca.SX.sym("R", 3, 3), ca.SX.sym("R_d", 3, 3)
        _L_CACHE.append(CompiledFunction(ca.Function(
            "optik_siciliano_l", [R, Rd], [ca.densify(_sym.l_matrix(R, Rd))], ["R", "R_d"],
            ["L"])))
    return _L_CACHE[0]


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
        self.gain = _nonneg(gain, "gain")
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
        self.gain = _nonneg(gain, "gain")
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

    :func:`~.tracking.track` calls :meth:`bind` once, then :meth:`step` at every sample. Used alone:
    ``scheme.bind(robot, optik.FrameTask(x_d))`` first.

    Attributes:
        name: A label for tables.
        target_time: ``"current"``: a velocity scheme, given the reference at ``t_k`` and
            integrated over ``[t_k, t_k + dt]``; ``"next"``: a position-level scheme
            (on-line Newton) whose step computes the configuration for ``t_{k+1}``, given the
            reference of ``t_{k+1}``.
        last: The :class:`StepInfo` of the last step.
    """

    target_time: ClassVar[str] = "current"
    #: The orientation error the scheme is written for (``None``: any; the loop's ``error``).
    error: ClassVar[str | None] = None
    #: Whether each step solves a QP, which can then keep limits and a scene (``scene=`` of
    #: :func:`~.tracking.track`): the per-step QP's :class:`~.diffik.DiffIKScheme` only; the
    #: closed-form velocity laws cannot.
    solves_qp: ClassVar[bool] = False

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
        self._v_full: FArr | None = None
        self._setup(robot)
        return self

    def _setup(self, robot: Robot) -> None:  # noqa: B027 (optional hook)
        """Scheme-specific preparation at :meth:`bind` (gains of the right size, ...)."""

    def _xdot(self, xdot_d: ArrayLike | None) -> FArr:
        """The unweighted reference velocity of the kept rows, (dim,).

        Also keeps the velocity of all the rows of the task's kind in ``self._v_full``
        (rows not kept count as zero when only the kept ones are given; ``None`` without a
        velocity), for the feed-forward of an orientation error.
        """
        if xdot_d is None:
            self._v_full = None
            return self._zero
        v = real_array(xdot_d, "xdot_d (the reference velocity)")
        if v.shape == (self._full,):
            self._v_full = v
            return v[self._sel] if self._full != self._dim else v
        v = as_array(v, (self._dim,), "xdot_d")
        full = np.zeros(self._full)
        full[self._sel] = v
        self._v_full = full
        return v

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
                                    "scheme.bind(robot, optik.FrameTask(x_d)) or use "
                                    "optik.clik.track")
        qa = as_configuration(q, self.robot.dof)
        dt_ = period(dt)
        self.task.target = x_d
        qdot, self.last = self._step(qa, self._xdot(xdot_d), dt_)
        return qdot

    def _setup_feedforward(self) -> None:
        """Prepare :meth:`_feedforward` for the bound task (call from :meth:`_setup`)."""
        task = self.task
        assert task is not None
        self._ff_fn: CompiledFunction | None = None
        if task.kind != "position" and not task.planar:
            self._ff_fn = feedforward_function(task.error, task.kind,
                                            _exact_jacobian(task.error, self.jacobian))
        self._ang = slice(3, 6) if task.kind == "pose" else slice(0, 3)
        self._turn_only = task.error != "body_twist"  # a still orientation needs no rate

    def _feedforward(self, T: FArr, xdot_d: FArr, mode: str) -> FArr:
        """The weighted feed-forward (dim,) of the reference velocity.

        Args:
            T: (4, 4) current pose of the frame (from the step's compiled call).
            xdot_d: (dim,) unweighted reference velocity of the kept rows.
            mode: One of :data:`FEEDFORWARDS`.
        """
        v = self._v_full
        if mode == "none" or v is None:
            return self._zero
        if mode == "twist" or self._ff_fn is None or (self._turn_only and not v[self._ang].any()):
            return self._w * xdot_d
        assert self.task is not None
        f = self._ff_fn(T, self.task.target_pose, v)[0]
        return self._w * (f[self._sel] if self._full != self._dim else f)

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

    ``xdot_d`` is the feed-forward of the task's own error (``feedforward="error"``, see the
    module docs): the reference twist for the position rows, and for the orientation rows
    the rate its error kind and Jacobian need (``E(phi_d)^-1 w_d`` for the Euler angles,
    ``R R_d^T w_d`` for the rotation vector with the geometric Jacobian, ...), so that
    ``e_dot = -K e`` holds for every error kind (where ``J`` has full row rank), and the
    tracking error of a moving reference is the integration error, O(``dt``).

    Args:
        gain: ``K`` [1/s]: scalar, (dim,) diagonal or (dim, dim) matrix (in the task's
            weighted units). Stable when ``-K`` is Hurwitz (see :meth:`stability`); it is not
            required, so an unstable gain can be shown.
        secondary: The secondary velocity ``qdot0``: a :class:`TaskGradient`
            (:class:`JointCentering`, :class:`Posture`, ...) or a callable ``q -> qdot0``
            (dof,); ``None`` for none.
        damping: ``lambda >= 0`` [task units].
        singular_tol: The step reports ``"singular"`` when ``sigma_min(J)`` is below it.
        jacobian: ``"geometric"`` (textbook: ``J_w`` for rotvec, cross and quaternion, the
            analytical ``E(phi)^-1 J_w`` for rpy / zyz, the body Jacobian for body_twist) or
            ``"exact"`` (``-de/dq``).
        feedforward: ``"error"`` (default: the rate the error needs), ``"twist"`` (the
            reference twist as given: the textbook ``w_d``, exact only to first order and
            only for the geometric rotvec / cross / quaternion) or ``"none"``.
        name: Label.

    Raises:
        InvalidOptionError: An unknown ``feedforward``.
    """

    def __init__(self, *, gain: ArrayLike = 10.0,
                 secondary: TaskGradient | Callable[[FArr], ArrayLike] | None = None,
                 damping: float = 0.0, singular_tol: float = 1e-6,
                 jacobian: str = "geometric", feedforward: str = "error",
                 name: str | None = None) -> None:
        super().__init__(name=name or ("pseudo-inverse" if not damping else "damped pinv"),
                         jacobian=jacobian)
        self.gain = gain
        if secondary is not None and not callable(secondary):
            raise InvalidInputError("secondary must be a TaskGradient or a callable q -> qdot0")
        self.secondary = secondary
        self.damping = _nonneg(damping, "damping")
        self.singular_tol = _nonneg(singular_tol, "singular_tol")
        self.feedforward = _feedforward_mode(feedforward)

    def _setup(self, robot: Robot) -> None:
        self.K = _gain_matrix(self.gain, self._dim, "gain")
        self._setup_feedforward()
        if isinstance(self.secondary, TaskGradient):
            self.secondary.bind(robot)

    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        e, J, T = self._bound.call_unchecked(q)
        Jp, s = pinv(J, damping=self.damping)
        qdot = Jp @ (self._feedforward(T, xdot_d, self.feedforward) + self.K @ e)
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
        dt, _ = _stability_args(dt, q, self.robot)
        K = _gain_matrix(self.gain, getattr(self, "_dim", np.shape(self.gain)[0]
                                            if np.ndim(self.gain) else 1), "gain")
        return _hurwitz(K, dt)


def _hurwitz(K: FArr, dt: float | None) -> Stability:
    """The stability of ``e_dot = -K e`` and of its Euler sampling at ``dt``."""
    lam = np.linalg.eigvals(K)
    cont = bool(np.all(lam.real > 0))
    disc, rho = None, math.nan
    if dt is not None:
        rho = float(np.max(np.abs(np.linalg.eigvals(np.eye(K.shape[0]) - dt * K))))
        disc = rho < 1.0
    return Stability("-K Hurwitz (Re eig(K) > 0); sampled: rho(I - dt K) < 1", cont, disc,
                     lam, rho)


class AngleAxis(Scheme):
    """Siciliano's CLIK with the angle-axis orientation error and the matrix ``L``.

    The orientation error is ``e_O = 1/2 (n x n_d + s x s_d + a x a_d)`` (``n, s, a`` the
    columns of the frame's rotation ``R``, ``n_d, s_d, a_d`` those of the reference ``R_d``;
    ``error="cross"`` of :class:`optik.FrameTask`), ``sin(theta) u`` for a rotation of
    ``theta`` about ``u``. It moves as ``e_O_dot = L^T w_d - L w`` with
    ``L = -1/2 (S(n_d) S(n) + S(s_d) S(s) + S(a_d) S(a))`` (:func:`optik.spatial.l_matrix`),
    and the scheme inverts that relation with the geometric Jacobian ``J``::

        qdot = J^+ [p_dot_d + K_P e_P; L^-1 (L^T w_d + K_O e_O)]

    so that ``e_P_dot = -K_P e_P`` and ``e_O_dot = -K_O e_O`` (``J`` of full row rank, ``L``
    invertible: orientations less than a quarter turn apart). ``J^+`` is ``J^-1`` for a 6-dof
    arm, the Moore-Penrose pseudo-inverse otherwise (damped with ``damping``).

    The scheme is written for a pose task with all six rows: :func:`~.tracking.track`
    builds it with ``error="cross"``; bound by hand, the task must be a (4, 4)
    :class:`optik.FrameTask` with ``error="cross"`` and unit weights.

    Args:
        gain_position: ``K_P`` [1/s]: scalar, (3,) diagonal or (3, 3).
        gain_orientation: ``K_O`` [1/s]: scalar, (3,) diagonal or (3, 3).
        damping: ``lambda >= 0`` of the pseudo-inverse.
        singular_tol: The step reports ``"singular"`` when ``sigma_min(J)`` or the smallest
            singular value of ``L`` is below it (``L`` is then inverted in the least-squares
            sense).
        feedforward: ``True``: ``p_dot_d`` and ``L^T w_d`` as above; ``False``: none.
        name: Label.
    """

    error: ClassVar[str | None] = "cross"

    def __init__(self, *, gain_position: ArrayLike = 10.0, gain_orientation: ArrayLike = 10.0,
                 damping: float = 0.0, singular_tol: float = 1e-6, feedforward: bool = True,
                 name: str = "angle-axis (L)") -> None:
        super().__init__(name=name, jacobian="geometric")
        self.gain_position = gain_position
        self.gain_orientation = gain_orientation
        self.damping = _nonneg(damping, "damping")
        self.singular_tol = _nonneg(singular_tol, "singular_tol")
        if not isinstance(feedforward, bool | np.bool_):
            raise InvalidInputError(f"feedforward must be True or False, got {feedforward!r:.60}")
        self.feedforward = bool(feedforward)

    def _setup(self, robot: Robot) -> None:
        task = self.task
        assert task is not None
        if task.kind != "pose" or task.error != "cross" or self._dim != 6 \
                or not np.all(self._w == 1.0):
            raise InvalidInputError(
                "AngleAxis is Siciliano's scheme for a (4, 4) pose target with the cross "
                f"(angle-axis) error and all six rows of unit weight; got kind={task.kind!r}, "
                f"error={task.error!r}, weights={task.weights.tolist()}")
        self.K_P = _gain_matrix(self.gain_position, 3, "gain_position")
        self.K_O = _gain_matrix(self.gain_orientation, 3, "gain_orientation")
        self._L = _l_function()

    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        assert self.task is not None
        e, J, T = self._bound.call_unchecked(q)
        L = self._L(np.ascontiguousarray(T[:3, :3]),
                    np.ascontiguousarray(self.task.target_pose[:3, :3]))[0]
        v = xdot_d if self.feedforward else self._zero
        rhs = L.T @ v[3:] + self.K_O @ e[3:]
        sl = np.linalg.svd(L, compute_uv=False)
        if sl[-1] >= self.singular_tol:
            r_o = np.linalg.solve(L, rhs)
        else:
            r_o = np.linalg.lstsq(L, rhs, rcond=None)[0]
        r = np.concatenate([v[:3] + self.K_P @ e[:3], r_o])
        Jp, s = pinv(J, damping=self.damping)
        smin = min(float(s[-1]) if s.size else 0.0, float(sl[-1]))
        return Jp @ r, StepInfo("singular" if smin < self.singular_tol else "ok", 1, smin)

    def stability(self, dt: float | None = None, q: ArrayLike | None = None) -> Stability:
        """``-diag(K_P, K_O)`` Hurwitz and ``rho(I - dt diag(K_P, K_O)) < 1``."""
        dt, _ = _stability_args(dt, q, self.robot)
        K = np.zeros((6, 6))
        K[:3, :3] = _gain_matrix(self.gain_position, 3, "gain_position")
        K[3:, 3:] = _gain_matrix(self.gain_orientation, 3, "gain_orientation")
        return _hurwitz(K, dt)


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
        self.stuck_tol = _nonneg(stuck_tol, "stuck_tol")
        self.tol = _nonneg(tol, "tol")
        self.tol_angle = self.tol if tol_angle is None else _nonneg(tol_angle, "tol_angle")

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
        dt, q = _stability_args(dt, q, self.robot)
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
        return Stability("P symmetric positive definite; sampled: rho(I - dt J J^T P) < 1 at q0",
                         cont, disc, lam, rho)


class OnlineNewton(Scheme):
    """On-line repeated Newton: from the previous solution, ``dq = J^+ e`` up to ``max_iter``.

    At each sample the reference of ``t_{k+1}`` is solved from ``q_k`` (``target_time =
    "next"``); the velocity returned is ``(q_{k+1} - q_k) / dt``, so that the loop's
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
        self.tol = _nonneg(tol, "tol")
        self.tol_angle = self.tol if tol_angle is None else _nonneg(tol_angle, "tol_angle")
        self.singular_tol = _nonneg(singular_tol, "singular_tol")
        if not isinstance(clamp_limits, bool | np.bool_):
            raise InvalidInputError(f"clamp_limits must be True or False, got {clamp_limits!r:.60}")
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
