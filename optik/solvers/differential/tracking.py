r"""The one tracking loop of the per-step family, and its one result type.

Every time-driven solver of optik -- the CLIK schemes of :mod:`.schemes`, the per-step QP
(:class:`~.diffik.DiffIK` through :meth:`DiffIK.track <.diffik.DiffIK.track>` or
:class:`~.diffik.DiffIKScheme`) -- is run by :func:`run`: at the sample ``t_k = k dt`` the
reference ``(x_d, xdot_d) = trajectory(t_k)`` is recorded against ``q_k`` (errors from the
FK), the scheme commands ``qdot_k`` (a scheme with ``target_time == "next"`` gets the
reference of ``t_{k+1}``) and the configuration is integrated, ``q_{k+1} = q_k + dt qdot_k``
(explicit Euler, as a sampled controller does). :func:`track` is the CLIK entry point
(``optik.clik.track``): it builds the frame task, binds the scheme and runs the loop.

The vocabulary of :class:`TrackResult`, used by both entry points:

==================  ==========================================================================
``dt``              the period [s] (every entry point takes ``dt``; ``T`` is a deprecated alias)
``qdot``            (K, dof) the joint velocities commanded (deprecated alias: ``v``)
``status``          one run status of :data:`RUN_STATUSES`
``step_status``     (K,) each step's own status (a scheme's ``"ok"``, ``"singular"``,
                    ``"stuck"``; on-line Newton's ``"converged"``, ...; the QP's
                    ``"optimal"``, ``"inaccurate"``, ``"infeasible"``, ...)
``limit_margin``    (K + 1, dof) each joint's distance to its nearer position limit;
                    ``min_limit_margin`` the smallest per sample (deprecated alias:
                    ``position_margin``)
``velocity_margin`` (K,) the smallest ``vmax_i - |qdot_i|``
==================  ==========================================================================

Sizes are checked before anything is allocated: a run records at most :data:`MAX_STEPS`
steps and :data:`MAX_RECORDED` numbers.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validate import as_configuration, count, period, real_number
from ...exceptions import InvalidInputError
from ...robot import Robot
from ...tasks import FrameTask, RelativeFrameTask, Task
from .schemes import Scheme
from .trajectories import Trajectory, split

__all__ = ["MAX_RECORDED", "MAX_STEPS", "RUN_STATUSES", "SchemeCannotKeepSceneError",
           "TrackBatchResult", "TrackResult", "run", "run_batch", "sample_count", "track"]

FArr = NDArray[np.float64]

#: What :attr:`TrackResult.status` can be: ``"reached"`` (the last sample within ``tol``,
#: ``tol_angle``), ``"not_reached"``, ``"stuck"`` (not reached and the last step reported
#: ``"stuck"``: ``qdot = 0`` with ``e != 0``), ``"diverged"`` (a non-finite velocity, or one
#: above ``max_speed``: the run stopped there).
RUN_STATUSES = ("reached", "not_reached", "stuck", "diverged")
#: The most steps one run records (a control loop at 1 kHz for 1000 s).
MAX_STEPS = 1_000_000
#: The most numbers one run records (about 400 MB of float64).
MAX_RECORDED = 50_000_000


def _deprecated(old: str, new: str) -> None:
    warnings.warn(f"TrackResult.{old} is deprecated; use TrackResult.{new}", DeprecationWarning,
                  stacklevel=3)


class _RunStatus(str):
    """A run status that still iterates as the list of step statuses (deprecated).

    :meth:`DiffIK.track <.diffik.DiffIK.track>` used to return the per-step QP statuses as
    ``status``; now ``status`` is the run status (a ``str``) and the list is ``step_status``.
    Iterating, indexing (by an integer), ``len`` and ``count`` still give the list, with a
    :class:`DeprecationWarning`; comparisons, hashing and printing are those of the string.
    """

    steps: list[str]

    def __new__(cls, value: str, steps: list[str]) -> _RunStatus:
        obj = super().__new__(cls, value)
        obj.steps = steps
        return obj

    def _warn(self) -> list[str]:
        warnings.warn("DiffIK.track's status is now the run status (a str, one of "
                      f"{list(RUN_STATUSES)}); the per-step statuses are "
                      "TrackResult.step_status", DeprecationWarning, stacklevel=3)
        return self.steps

    def __iter__(self) -> Iterator[str]:  # type: ignore[override]
        return iter(self._warn())

    def __len__(self) -> int:
        return len(self._warn())

    def __getitem__(self, k: Any) -> Any:  # type: ignore[override]
        if isinstance(k, int | slice):
            return self._warn()[k]
        return str.__getitem__(self, k)

    def count(self, x: Any, *args: Any) -> int:  # type: ignore[override]
        return self._warn().count(x)


@dataclass(eq=False)
class TrackResult:
    """Time series of one tracking run over ``K`` steps (``K`` = steps run).

    The result of :func:`track` (``optik.clik.track``) and of :meth:`DiffIK.track
    <.diffik.DiffIK.track>` (see the module's table for the vocabulary).

    Attributes:
        scheme: The scheme's name.
        dt: Period [s].
        status: One of :data:`RUN_STATUSES`.
        t: (K + 1,) sample times [s].
        q: (K + 1, dof) configurations.
        qdot: (K, dof) joint velocities commanded [rad/s] / [m/s].
        position_error: (K + 1,) position error of the tracked task at ``t_k`` [m] (kept
            rows; a task that is not a frame task: the norm of its weighted residual).
        orientation_error: (K + 1,) rotation angle between the frame and the reference at
            ``t_k`` [rad] (0 for a position task).
        limit_margin: (K + 1, dof) distance of each joint to its nearer position limit
            (negative: outside; ``inf`` unlimited) [rad] / [m].
        velocity_margin: (K,) smallest ``vmax_i - |qdot_i|`` (``inf`` without velocity
            limits) [rad/s] / [m/s].
        iterations: (K,) iterations per step (Newton's for on-line Newton; 1 otherwise).
        step_time: (K,) wall time of each step [s].
        step_status: (K,) each step's status.
        measure: (K,) each step's evidence (:attr:`StepInfo.measure <.schemes.StepInfo>`).
        position: (K + 1, 3) the frame's position (from the FK; NaN for a task that is not
            a frame task).
        target: (K + 1, 3) the reference position (NaN likewise).
        info: ``{"stability": Stability at q0, "reached_at": first sample within tolerance
            or None, "diverged_at": the step whose velocity diverged (not integrated;
            excluded from the arrays) or None}``.
    """

    scheme: str
    dt: float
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
        return (f"TrackResult(scheme={self.scheme!r}, status={str(self.status)!r}, "
                f"steps={self.steps}, dt={self.dt:g}, max_position_error="
                f"{float(self.position_error.max()):.3g}, max_orientation_error="
                f"{float(self.orientation_error.max()):.3g})")

    @property
    def steps(self) -> int:
        """Steps run ``K``."""
        return int(self.qdot.shape[0])

    @property
    def qddot(self) -> FArr:
        """(K, dof) the joint accelerations commanded, ``(qdot_k - qdot_{k-1}) / dt``.

        The first against the velocity before the run, ``info["qdot0"]`` (zero when the run
        does not say: a start at rest).
        """
        if not self.steps:
            return np.zeros_like(self.qdot)
        v0 = np.asarray(self.info.get("qdot0", np.zeros(self.qdot.shape[1])), dtype=float)
        return np.diff(np.vstack([v0[None], self.qdot]), axis=0) / self.dt

    @property
    def min_limit_margin(self) -> FArr:
        """(K + 1,) smallest joint-limit margin at each sample [rad] / [m]."""
        return self.limit_margin.min(axis=1) if self.limit_margin.shape[1] else \
            np.full(self.limit_margin.shape[0], np.inf)

    # ---- deprecated names (the two result types this one replaces)
    @property
    def T(self) -> float:
        """Deprecated alias of :attr:`dt`."""
        _deprecated("T", "dt")
        return self.dt

    @property
    def v(self) -> FArr:
        """Deprecated alias of :attr:`qdot`."""
        _deprecated("v", "qdot")
        return self.qdot

    @property
    def position_margin(self) -> FArr:
        """Deprecated alias of :attr:`min_limit_margin`."""
        _deprecated("position_margin", "min_limit_margin")
        return self.min_limit_margin

    def path_length(self) -> float:
        """``sum_k ||q_{k+1} - q_k||``: the length of the path in joint space."""
        return float(np.linalg.norm(np.diff(self.q, axis=0), axis=1).sum())

    def summary(self) -> dict[str, Any]:
        """The comparison row: errors, margins, iterations, time per step, failed steps."""
        ok = {"ok", "converged", "optimal"}
        st = np.asarray(self.step_time)
        return {
            "scheme": self.scheme, "status": str(self.status), "steps": self.steps,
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


# ---------------------------------------------------------------------- sizes
def sample_count(steps: Any, duration: Any, dt: float, dof: int) -> int:
    """The number of steps ``N`` of a run, checked before anything is allocated.

    Args:
        steps: ``N`` (an integer >= 1), or None.
        duration: ``N = ceil(duration / dt)`` [s] (a finite number >= 0), or None.
        dt: The period [s] (already checked).
        dof: The robot's joints (the recorded arrays grow with ``N * dof``).

    Raises:
        InvalidInputError: Both or neither given, a bad value, or a run larger than
            :data:`MAX_STEPS` steps / :data:`MAX_RECORDED` recorded numbers.
    """
    if (steps is None) == (duration is None):
        raise InvalidInputError("give exactly one of steps and duration")
    if steps is not None:
        N = count(steps, "steps", maximum=2**62)
        what = f"steps={N:,}"
    else:
        D = real_number(duration, "duration [s]", minimum=0.0)
        n = D / dt
        if not n <= MAX_STEPS:  # also catches an overflow to inf
            raise InvalidInputError(
                f"duration={D:g} s at dt={dt:g} s is {n:.3g} steps, more than a run records "
                f"({MAX_STEPS:,}): shorten the run or lengthen dt")
        N = max(1, math.ceil(n - 1e-9))
        what = f"duration={D:g} s at dt={dt:g} s ({N:,} steps)"
    per_step = 3 * dof + 12  # q, qdot, limit_margin, and the per-step scalars
    if N > MAX_STEPS or (N + 1) * per_step > MAX_RECORDED:
        raise InvalidInputError(
            f"{what} is more than a run records (at most {MAX_STEPS:,} steps and "
            f"{MAX_RECORDED:,} recorded numbers, here {per_step} per step): split the run")
    return N


# ---------------------------------------------------------------------- monitors
Monitor = Callable[[FArr, Any], tuple[float, float, FArr, FArr]]
_NAN3 = np.full(3, np.nan)


def frame_monitor(robot: Robot, task: Task) -> Monitor:
    """``(q, x_d) -> (position error, orientation error, position, target position)``.

    Sets ``task.target = x_d`` and measures the task at ``q`` from the FK, in metres and
    radians (:meth:`optik.FrameTask.pose_errors`) for a frame task, as the norm of its
    weighted residual otherwise (positions then NaN).
    """
    if isinstance(task, FrameTask):
        fk = robot.function("fk", task.frame)

        def frame(q: FArr, x_d: Any) -> tuple[float, float, FArr, FArr]:
            task.target = x_d
            out = fk(q)
            Tq = out[0] if isinstance(out, tuple) else out
            pe, oe = task.pose_errors(Tq)
            return pe, oe, Tq[:3, 3], task.target_pose[:3, 3]

        return frame
    if isinstance(task, RelativeFrameTask):
        def pose(q: FArr, x_d: Any) -> tuple[float, float, FArr, FArr]:
            task.target = x_d
            Tq = task.current_pose(robot, q)
            pe, oe = task.pose_errors(Tq)
            return pe, oe, Tq[:3, 3], task.target_pose[:3, 3]

        return pose

    def residual(q: FArr, x_d: Any) -> tuple[float, float, FArr, FArr]:
        task.target = x_d  # type: ignore[attr-defined]
        e = task.evaluate(robot, q)[0]
        return float(np.linalg.norm(e)), 0.0, _NAN3, _NAN3

    return residual


# ---------------------------------------------------------------------- the loop
def run(robot: Robot, scheme: Scheme, trajectory: Trajectory, *, q0: FArr, dt: float,
        steps: int, monitor: Monitor, lower: FArr, upper: FArr, vmax: FArr, tol: float,
        tol_angle: float, stop_at_tol: bool = False, max_speed: float = math.inf,
        feedforward: bool = True,
        rate: Callable[[Any, Any, float], Any] | None = None) -> TrackResult:
    """The loop itself, on checked arguments (the entry points check them).

    Args:
        robot: The robot.
        scheme: A bound scheme: ``scheme.step(q, x_d, xdot_d, dt) -> qdot`` and
            ``scheme.last`` (a :class:`~.schemes.StepInfo`).
        trajectory: ``t -> (x_d, xdot_d)`` or ``t -> x_d``.
        q0: (dof,) finite start.
        dt: Period [s].
        steps: ``N`` (already bounded by :func:`sample_count`).
        monitor: What records the errors (see :func:`frame_monitor`).
        lower: (dof,) lower position limits of the margins.
        upper: (dof,) upper position limits of the margins.
        vmax: (dof,) velocity limits of the margins (``inf``: none).
        tol: A sample is reached within ``tol`` [m] ...
        tol_angle: ... and ``tol_angle`` [rad].
        stop_at_tol: Stop at the first sample reached.
        max_speed: A commanded joint speed above this [rad/s] / [m/s] counts as divergence.
        feedforward: Pass the reference velocity on (False: ``xdot_d = None``, feedback only).
        rate: ``rate(x_d(t_k), x_d(t_k + dt), dt) -> xdot_d`` for a reference that gives no
            velocity (a finite difference), or None (no feed-forward then).
    """
    N, n = steps, q0.shape[0]
    q = q0.copy()
    stab = scheme.stability(dt, q)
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
    nxt = split(trajectory(0.0))
    K = N
    for k in range(N + 1):
        ref = nxt
        qs[k] = q
        pe[k], oe[k], pos[k], tgt[k] = monitor(q, ref[0])
        margin[k] = np.minimum(q - lower, upper - q)
        reached = pe[k] <= tol and oe[k] <= tol_angle
        if reached and reached_at is None:
            reached_at = k
        if k == N or (stop_at_tol and reached):
            K = k
            break
        nxt = split(trajectory((k + 1) * dt))
        x, xd = nxt if scheme.target_time == "next" else ref
        if not feedforward:
            xd = None
        elif xd is None and rate is not None:
            xd = rate(x, nxt[0], dt)
        t0 = time.perf_counter()
        # A huge gain or reference may overflow the scheme's products: the velocity is then
        # not finite and the run stops "diverged" at this step (below), with no warning.
        with np.errstate(over="ignore", invalid="ignore"):
            v = scheme.step(q, x, xd, dt)
        times[k] = time.perf_counter() - t0
        info = scheme.last
        sts.append(info.status)
        its[k], meas[k] = info.iterations, info.measure
        if not np.isfinite(v).all() or float(np.abs(v).max(initial=0.0)) > max_speed:
            status, K = "diverged", k
            diverged_at = k
            break
        qd[k] = v
        vm[k] = float(np.min(vmax - np.abs(v), initial=np.inf))
        q = q + dt * v
    if status != "diverged":
        if pe[K] <= tol and oe[K] <= tol_angle:
            status = "reached"
        elif sts and sts[-1] == "stuck":
            status = "stuck"
        else:
            status = "not_reached"
    return TrackResult(
        scheme=scheme.name, dt=dt, status=status, t=np.arange(K + 1, dtype=float) * dt,
        q=qs[:K + 1], qdot=qd[:K], position_error=pe[:K + 1], orientation_error=oe[:K + 1],
        limit_margin=margin[:K + 1], velocity_margin=vm[:K], iterations=its[:K],
        step_time=times[:K], step_status=sts[:K], measure=meas[:K], position=pos[:K + 1],
        target=tgt[:K + 1],
        info={"stability": stab, "reached_at": reached_at, "diverged_at": diverged_at})


@dataclass
class TrackBatchResult:
    """``N`` tracking runs of :meth:`DiffIK.track_batch <.diffik.DiffIK.track_batch>`.

    Row ``i`` of every array is the run of :meth:`DiffIK.track <.diffik.DiffIK.track>`
    from ``Q0[i]`` along ``targets[:, i]`` with ``feedforward=False`` (``K`` steps each).

    Attributes:
        dt: Period [s].
        status: (N,) ``"reached"`` (the last sample within ``tol`` and ``tol_angle``) or
            ``"not_reached"``.
        t: (K + 1,) sample times [s].
        q: (N, K + 1, dof) configurations.
        qdot: (N, K, dof) joint velocities commanded [rad/s] / [m/s] (0 for a step held
            after a failed QP).
        position_error: (N, K + 1) position error of the tracked frame at ``t_k`` [m].
        orientation_error: (N, K + 1) its rotation angle to the reference [rad].
        step_status: (N, K) each step's QP status (``"optimal"`` in the C loop).
    """

    dt: float
    status: NDArray[np.str_]
    t: FArr
    q: FArr
    qdot: FArr
    position_error: FArr
    orientation_error: FArr
    step_status: NDArray[np.str_]

    def __repr__(self) -> str:
        n = self.q.shape[0]
        reached = int(np.count_nonzero(self.status == "reached"))
        return (f"TrackBatchResult(runs={n}, steps={self.steps}, dt={self.dt:g}, "
                f"reached={reached}/{n})")

    @property
    def steps(self) -> int:
        """Steps run ``K``."""
        return int(self.qdot.shape[1])


def _pose_errors(task: FrameTask, Tq: FArr, Td: FArr) -> tuple[FArr, FArr]:
    """:meth:`FrameTask.pose_errors` of (N, 4, 4) poses against (N, 4, 4) targets.

    Vectorized for a pose task with every row kept (the world-frame position distance and
    the rotation angle ``|log(R^T R_d)|``); row by row otherwise. ``task.target`` is left
    as it was.
    """
    rows = [r for r, w in zip(task._base_rows(), task._w_full, strict=True) if w > 0]
    if len(rows) == 6 and task.error != "body_twist":
        pe = np.linalg.norm(Td[:, :3, 3] - Tq[:, :3, 3], axis=1)
        M = np.matmul(Tq[:, :3, :3].transpose(0, 2, 1), Td[:, :3, :3])  # R^T R_d
        c = 0.5 * (M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2] - 1.0)
        w = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0],
                      M[:, 1, 0] - M[:, 0, 1]], axis=1)
        oe = np.arctan2(0.5 * np.linalg.norm(w, axis=1), c)
        return pe, oe
    saved = task._T_d
    pe, oe = np.zeros(Tq.shape[0]), np.zeros(Tq.shape[0])
    try:
        for i in range(Tq.shape[0]):
            task._T_d = Td[i]
            pe[i], oe[i] = task.pose_errors(Tq[i])
    finally:
        task._T_d = saved
    return pe, oe


def run_batch(ik: Any, Q0: FArr, targets: FArr, dt: float, *, workers: int, tol: float,
              tol_angle: float) -> TrackBatchResult:
    """The loop of :meth:`DiffIK.track_batch <.diffik.DiffIK.track_batch>` (checked inputs).

    ``Q0`` (N, dof), ``targets`` (K + 1, N, 4, 4) poses of ``ik.tasks[0]`` (a FrameTask)
    at ``t_k = k dt``: at every ``k < K`` all ``N`` steps in one batch (the C loop of
    :func:`.cstep.rows`, failed steps held at 0), then ``Q += dt V``; the errors of every
    sample from the FK.
    """
    from . import cstep

    task = ik.tasks[0]
    K = targets.shape[0] - 1
    N, n = Q0.shape
    qs = np.zeros((N, K + 1, n))
    qd = np.zeros((N, K, n))
    pe, oe = np.zeros((N, K + 1)), np.zeros((N, K + 1))
    sts = np.full((N, K), "optimal", dtype=object)
    fk = ik.robot.function("fk", task.frame)
    Q = Q0.copy()
    V = np.tile(ik._v_prev, (N, 1))  # each run's previous velocity, as track carries it
    for k in range(K + 1):
        qs[:, k] = Q
        Tq = fk.batch(Q)[0]
        pe[:, k], oe[:, k] = _pose_errors(task, Tq, targets[k])
        if k == K:
            break
        V, st = cstep.rows(ik, Q, dt, np.ascontiguousarray(targets[k]), workers, hold=True,
                           previous=V)
        qd[:, k] = V
        if st is not None and any(x != "optimal" for x in st):
            sts[:, k] = st
        Q = Q + dt * V
    reached = (pe[:, K] <= tol) & (oe[:, K] <= tol_angle)
    return TrackBatchResult(
        dt=dt, status=np.where(reached, "reached", "not_reached"),
        t=np.arange(K + 1, dtype=float) * dt, q=qs, qdot=qd, position_error=pe,
        orientation_error=oe, step_status=sts.astype(str))


def resolve_period(dt: Any, T: Any, default: float | None = None) -> float:
    """``dt`` checked, with the deprecated ``T`` accepted in its place (warning)."""
    if T is not None:
        warnings.warn("the period is dt now: T= is deprecated, pass dt=", DeprecationWarning,
                      stacklevel=3)
        if dt is not None:
            raise InvalidInputError("give the period once, as dt (T is its deprecated alias)")
        dt = T
    if dt is None:
        if default is None:
            raise InvalidInputError("dt (the period in seconds) is required")
        dt = default
    return period(dt)


def track(robot: Robot, scheme: Scheme, trajectory: Trajectory, *, q0: ArrayLike,
          dt: float | None = None, steps: int | None = None, duration: float | None = None,
          frame: str | None = None, weights: ArrayLike | None = None,
          error: str | None = None, tol: float = 1e-6,
          tol_angle: float | None = None, stop_at_tol: bool = False,
          max_speed: float = 1e6, scene: Any = None, T: float | None = None) -> TrackResult:
    """Run ``scheme`` along ``trajectory`` at the period ``dt``: ``q_{k+1} = q_k + dt qdot_k``.

    At sample ``t_k = k dt`` the reference ``(x_d, xdot_d) = trajectory(t_k)`` is recorded
    against ``q_k`` (errors from the FK), then ``qdot_k = scheme.step(q_k, x_d, xdot_d, dt)``
    (a scheme with ``target_time == "next"`` gets the reference of ``t_{k+1}``) and the
    configuration is integrated (explicit Euler, as a sampled controller does). With
    ``dt = 1`` and a :func:`~.trajectories.constant` target this is the classical iteration
    ``q_{k+1} = q_k + step`` (e.g. ``gamma J^T e`` or ``alpha J^+ e``).

    The tracked task is an :class:`optik.FrameTask` with the orientation error ``error``;
    the scheme feeds forward what that error needs (see :mod:`.schemes`: ``E(phi_d)^-1 w_d``
    for the Euler angles, ``L^T w_d`` for the cross error, ...).

    Args:
        robot: The robot.
        scheme: A :class:`~.schemes.Scheme` (bound here to a new :class:`optik.FrameTask`).
        trajectory: ``t -> (x_d, xdot_d)`` or ``t -> x_d``: (4, 4) pose with a (6,) twist
            ``[v; omega]`` (base frame), (3,) or (2,) position with its velocity; a ``None``
            velocity means no feed-forward. See :mod:`.trajectories`.
        q0: (dof,) start.
        dt: Period [s] (default 0.04).
        steps: Number of steps ``N`` (or ``duration``).
        duration: ``N = ceil(duration / dt)`` [s].
        frame: Tracked frame (default: the tip).
        weights: Row weights of the frame task (see :class:`optik.FrameTask`).
        error: The orientation error of the frame task, one of
            :data:`optik.tasks.frame.ERRORS` (``"rotvec"``, ``"cross"``, ``"quaternion"``,
            ``"rpy"``, ``"zyz"``, ``"body_twist"``); default: the scheme's own
            (:class:`~.schemes.AngleAxis`: ``"cross"``), else ``"rotvec"``.
        tol: A sample is "reached" when its position error is at most ``tol`` [m] ...
        tol_angle: ... and its rotation angle at most ``tol_angle`` [rad] (default ``tol``).
        stop_at_tol: Stop at the first sample within ``tol`` (an iterative solve).
        max_speed: A commanded joint speed above this [rad/s] counts as divergence (> 0;
            ``inf``: only a non-finite velocity does).
        scene: Obstacles to keep clear of: an :class:`optik.limits.CollisionLimit` (its
            margin, influence and gain), or a :class:`optik.Scene` / list of shapes (a
            ``CollisionLimit`` with its defaults: 1 cm margin, 5 cm influence); the robot's
            self pairs are kept too. Only a scheme that solves a QP (``scheme.solves_qp``:
            :class:`~.diffik.DiffIKScheme`) can: its QP gets the collision rows, added to its
            own limits for this run.
        T: Deprecated alias of ``dt``.

    Returns:
        The :class:`TrackResult`.

    Raises:
        InvalidInputError: Bad period, steps, duration, tolerances, start, trajectory output
            or gains; a run larger than :data:`MAX_STEPS` / :data:`MAX_RECORDED`; an
            ``error`` the scheme is not written for.
        InvalidOptionError: An unknown ``error``.
        SchemeCannotKeepSceneError: ``scene`` given to a scheme that solves no QP (it names
            the schemes that can).
    """
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be an optik.Robot, got {type(robot).__name__}")
    if not isinstance(scheme, Scheme):
        raise InvalidInputError(f"scheme must be an optik.clik.Scheme, got {type(scheme).__name__}")
    extra = _scene_limits(scheme, scene)
    if not callable(trajectory):
        raise InvalidInputError(f"trajectory must be a callable t -> (x_d, xdot_d), got "
                                f"{type(trajectory).__name__}")
    dt_ = resolve_period(dt, T, 0.04)
    n = robot.dof
    N = sample_count(steps, duration, dt_, n)
    tp = real_number(tol, "tol [m]", minimum=0.0)
    tr = tp if tol_angle is None else real_number(tol_angle, "tol_angle [rad]", minimum=0.0)
    speed = real_number(max_speed, "max_speed [rad/s]", minimum=0.0, strict=True,
                        allow_inf=True)
    if not isinstance(stop_at_tol, bool | np.bool_):
        raise InvalidInputError(f"stop_at_tol must be True or False, got {stop_at_tol!r:.60}")
    q = np.array(as_configuration(q0, n, "q0"), dtype=float)
    own = scheme.error
    err = error if error is not None else (own or "rotvec")
    if own is not None and err != own:
        raise InvalidInputError(f"scheme {scheme.name!r} ({type(scheme).__name__}) is written "
                                f"for error={own!r}, got error={err!r:.40}")
    x0, _ = split(trajectory(0.0))
    task = FrameTask(x0, frame, weights=weights, error=err)
    monitor = FrameTask(x0, frame, weights=weights, error=err)
    if scheme.solves_qp:
        scheme._extra_limits = extra  # type: ignore[attr-defined]
    scheme.bind(robot, task)
    return run(robot, scheme, trajectory, q0=q, dt=dt_, steps=N,
               monitor=frame_monitor(robot, monitor), lower=robot.lower, upper=robot.upper,
               vmax=robot.velocity_limits, tol=tp, tol_angle=tr, stop_at_tol=bool(stop_at_tol),
               max_speed=speed)


#: The schemes whose step solves a QP (and can keep a scene: :func:`track`'s ``scene``).
QP_SCHEMES = ("DiffIKScheme",)


class SchemeCannotKeepSceneError(InvalidInputError):
    """A scene (collision rows) given to a tracking scheme that solves no QP."""


def _scene_limits(scheme: Scheme, scene: Any) -> list[Any]:
    """The limits :func:`track`'s ``scene`` adds to ``scheme``'s QP (checked), or []."""
    if scene is None:
        return []
    if not scheme.solves_qp:
        raise SchemeCannotKeepSceneError(
            f"scene: scheme {scheme.name!r} ({type(scheme).__name__}) is a closed-form velocity "
            f"law and solves no QP, so it cannot keep collision rows; the schemes that can: "
            f"{', '.join(QP_SCHEMES)} (optik.clik.DiffIKScheme, method \"qp\" in a problem "
            "file)")
    from ...limits import CollisionLimit

    return [scene if isinstance(scene, CollisionLimit) else CollisionLimit(scene)]
