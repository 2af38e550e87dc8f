r"""Per-step QP differential IK: one small QP for the joint velocity at every control step.

At a configuration ``q`` (dof,) and period ``dt`` [s], :class:`DiffIK` solves

.. math::

    \min_v \tfrac12 v^\top (W + \lambda I) v
      + \sum_i \tfrac12 \| J_i v - (\dot x_{d,i} + K_i e_i) \|^2_{W_i}
    \quad\text{s.t.}\quad l_b(q, dt) \le v \le u_b(q, dt),\; G v \le h,\;
    J_j v = \dot x_{d,j} + K_j e_j \;(j \text{ hard}),

with each task's residual ``e_i`` (target minus current), Jacobian ``J_i = -de_i/dq``, row
weights ``W_i = diag(w_i^2)`` and gain ``K_i`` (see :mod:`optik.tasks`), the joint-weight
matrix ``W`` of the user, a Tikhonov ``damping`` ``lambda``, the box of the limits (position
limits approached with a gain, velocity limits; :mod:`optik.limits`) and the rows of the
:class:`~optik.limits.LinearConstraint` s. Hard tasks (``equality=[...]``) are equalities.
With one hard task, no other task and no active limit the answer is the weighted
minimum-norm velocity ``W^-1 J^T (J W^-1 J^T)^-1 (x_dot_d + K e)``.

Priorities: a task's integer attribute ``priority`` (default 0, the highest; set it on the
task, e.g. ``posture.priority = 1``) puts it on a level. Level ``k`` is solved with the
velocities ``J_l v`` of every level ``l < k`` held as equalities at their achieved values and
the limits at every level, so a lower level can never change what a higher one achieved.
Tasks on the same level are weighted (summed). With every task on level 0 (the default)
one QP is solved per step.

Everything a step needs from the tasks (the summed ``H`` and ``c`` of every level, the hard
rows ``A``, ``b``, each task's weighted error) comes out of one compiled C call, built once
per robot and task structure; ``task.target = T`` (or ``q_ref``, gains, feed-forward) changes
only its inputs. :attr:`DiffIK.builds` counts the builds. A change of structure (a task
replaced, added or removed, a task's frame or error kind, ``jacobian``) rebuilds at the next
step; ``W``, ``damping``, ``lm_damping`` and ``limits`` apply at once; junk is refused with
an :class:`~optik.OptikError` naming the attribute.

Configuration-dependent rows (:class:`~optik.limits.ConfigurationLimit`: a
:class:`~optik.limits.CollisionLimit`, a :class:`~optik.limits.Barrier`): what they need from
``q`` (a collision screen, a constraint and its Jacobian) is evaluated in the same compiled
call; each writes its active rows into one preallocated ``G`` (rows x dof) / ``h`` buffer of
the largest size (the constant rows first), so a step hands the QP a view of plain arrays
whose number of rows changes from step to step and nothing is rebuilt.
:attr:`DiffIK.previous_velocity` (the last step's ``v``) is the state the acceleration limits
and the low-acceleration task read; a step the acceleration limits make infeasible is solved
again with them relaxed by the least excess that keeps every other limit
(:attr:`StepResult.relaxed`, :attr:`StepResult.acceleration_excess`).

Robustness: a step is finite or fails honestly (:class:`StepResult` with ``found`` false, or
:class:`InfeasibleStepError` from :meth:`DiffIK.step`): a QP whose terms overflow is a
``"numerical_error"`` naming the tasks; a cost of extreme scale is normalized; a QP the
backend fails on is retried by DAQP with proximal iterations (a nearly singular cost makes
active-set backends call feasible steps infeasible); a first-order backend's optimum is
certified against the exact one (``"inaccurate"`` with the distance when it is not).

Example:
    >>> robot = optik.robots.load("panda")
    >>> frame = optik.FrameTask(robot.fk(q_goal))
    >>> ik = optik.DiffIK(robot, [frame, optik.PostureTask(q0, weight=1e-3)])
    >>> for k in range(100):
    ...     q = q + ik.step(q, 0.01) * 0.01
    ...     frame.target = next_target        # nothing rebuilt
"""

from __future__ import annotations

import functools
import inspect
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validate import (
    as_array,
    as_configuration,
    as_configurations,
    count,
    period,
    real_array,
    real_number,
)
from ...build import named_function
from ...exceptions import InvalidInputError, InvalidOptionError, OptikError
from ...limits import (
    Box,
    ConfigurationLimit,
    JointAccelerationLimit,
    JointPositionLimit,
    JointVelocityLimit,
    Limit,
    LimitSet,
    LinearConstraint,
    StepConstraints,
)
from ...qp import QPSolution, QPSolver
from ...spatial import orientation_error
from ...tasks import FrameTask, Task
from ...tasks.base import check_jacobian, mutated
from ..linalg import pinv
from . import cstep as _cstep
from .schemes import Scheme, StepInfo, _nonneg
from .tracking import TrackResult, frame_monitor, run

if TYPE_CHECKING:  # pragma: no cover
    from ...build import CompiledFunction
    from ...robot import Robot

__all__ = ["STEP_OPTIONS", "DiffIK", "DiffIKScheme", "InfeasibleStepError", "StepResult",
           "TrackResult", "projection_step"]

FArr = NDArray[np.float64]


class _Updating(Protocol):
    """A task with an ``update(q)`` hook, called with the configuration before each step."""

    def update(self, q: FArr) -> None: ...


class _Targeted(Protocol):
    """A task with a settable ``target`` (what :meth:`DiffIK.track` moves)."""

    target: Any


class InfeasibleStepError(OptikError, RuntimeError):
    """:meth:`DiffIK.step` found no velocity (the QP failed); ``.result`` holds the evidence.

    Attributes:
        result: The :class:`StepResult` (status, best-effort velocity, QP evidence).
    """

    def __init__(self, result: StepResult) -> None:
        self.result = result
        super().__init__(f"differential-IK step failed ({result.status}): {result.message}")


@dataclass(eq=False)
class StepResult:
    """One step of :class:`DiffIK`, with its evidence.

    Attributes:
        v: (dof,) joint velocity [rad/s] or [m/s] (a best effort within the box when not
            ``found``).
        status: The QP status of the first level (``"optimal"``, ``"inaccurate"``,
            ``"infeasible"``, ...; see :data:`optik.qp.STATUSES`).
        found: Whether a velocity meeting the constraints was found.
        errors: Each task's weighted error ``e_w`` (dim_i,), in the order of
            :attr:`DiffIK.tasks` then the hard tasks.
        error_norms: ``||e_w||`` of each, same order.
        active: ``{"lower": joints, "upper": joints, "rows": rows of G}`` met with equality.
        active_limits: The names of the limits that set the active bounds.
        constraints: The step's :class:`~optik.limits.StepConstraints` (with evidence).
        qp: The :class:`~optik.qp.QPSolution` of each level solved (first: level 0).
        levels: The priority levels, highest first.
        message: A summary; the evidence when not found.
        conflict: When the QP is infeasible: the constraints that conflict (a minimal set:
            without any one of them the rest is feasible), named -- a joint's bound, a row's
            label (a barrier's bound, a collision pair), a hard task's row.
        relaxed: The limits this step relaxed (the
            :class:`~optik.limits.JointAccelerationLimit` s, when braking at their bound
            could not keep the other rows: then ``conflict`` says why), else empty. A
            relaxed step keeps every other limit, row and hard task exactly and exceeds the
            acceleration box by the least it must (see :attr:`acceleration_excess`).
        acceleration_excess: (dof,) how far each joint's step lies beyond the acceleration
            limits' box (``|v - v_prev| <= a_max dt`` and the braking bound), over ``dt``
            [rad/s^2] / [m/s^2]: the least-squares smallest excess that lets the other
            limits hold; zeros when nothing was relaxed.
    """

    v: FArr
    status: str
    found: bool
    errors: list[FArr]
    error_norms: list[float]
    active: dict[str, list[int]]
    active_limits: list[str]
    constraints: StepConstraints
    qp: list[QPSolution]
    levels: tuple[int, ...]
    message: str = ""
    conflict: list[str] = field(default_factory=list)
    relaxed: list[str] = field(default_factory=list)
    acceleration_excess: FArr | None = None

    def __post_init__(self) -> None:
        if self.acceleration_excess is None:
            self.acceleration_excess = np.zeros(self.v.shape)


class _WidenedAcceleration(JointAccelerationLimit):
    """A relaxed step's acceleration box, widened by the least excess (a fixed rate box)."""

    def __init__(self, lower: FArr, upper: FArr) -> None:
        Limit.__init__(self, "JointAccelerationLimit (relaxed)")
        self._box = Box(lower, upper)

    def _prepare(self, robot: Any) -> Any:  # nothing to prepare: the box is fixed
        return None

    def bounds(self, robot: Any, q: ArrayLike, dt: float | None) -> Box | None:
        """The widened box (whatever ``q`` and ``dt``)."""
        return self._box


_Method = Callable[..., Any]


def _locked(method: _Method) -> _Method:
    """Run ``method`` holding the DiffIK's lock (its buffers and QP workspace are shared)."""

    @functools.wraps(method)
    def wrapper(self: DiffIK, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            return method(self, *args, **kwargs)

    return wrapper


class DiffIK:
    """Differential IK by one QP per control step (built once, called every step).

    Args:
        robot: The robot.
        tasks: The soft tasks (:mod:`optik.tasks`: FrameTask, PostureTask, objectives, ...),
            each with its ``priority`` attribute (default 0, the highest level).
        limits: The limits of every step; ``None`` = the robot's position and velocity limits
            (:func:`optik.limits.default_limits`), ``[]`` = none.
        backend: QP backend (:func:`optik.qp.available_backends`; default ``"daqp"``).
        backend_options: The backend's options (None: :data:`STEP_OPTIONS` for the
            first-order backends, the backend's defaults otherwise).
        solver: Deprecated name of ``backend``.
        solver_options: Deprecated name of ``backend_options``.
        W: Joint weights of ``1/2 v^T W v``: (dof,) diagonal or (dof, dof) symmetric positive
            (semi)definite; ``None`` = 0.
        equality: Hard tasks: ``J v = x_dot_d + K e`` as QP equalities (above every level).
        constraints: Extra :class:`~optik.limits.LinearConstraint` s ``A v <= b``, added to
            ``limits``.
        damping: Tikhonov ``lambda >= 0`` added to the diagonal of every level's Hessian
            [cost / (rad/s)^2] (keeps the QP strictly convex).
        lm_damping: Levenberg-Marquardt ``mu >= 0`` of every soft task
            (``mu ||e_w||^2 ||v||^2``; large far from the target, zero on it).
        jacobian: ``"exact"`` or ``"geometric"`` task Jacobians.
        verify: Re-check every QP answer against the constraints, and certify a first-order
            backend's optimum against the exact one (``None``: only for the approximate
            backends; the exact active-set ones, daqp and quadprog, meet them by
            construction). A failed QP is retried by DAQP with proximal iterations either way
            (a nearly singular cost can make an exact backend call a feasible step
            infeasible).
        tol: Tolerance of the QP check and of the active sets.
        gain_per_step: Read every task's ``gain`` as the fraction of its error corrected in
            one step (Pink's, mink's and PlaCo's convention: ``K = gain / dt``) instead of
            optik's CLIK gain ``K`` [1/s] (default). A task's own ``gain_per_step`` is read
            per step either way. With ``gain=1``, 10 ms steps and the default, a frame
            task corrects 1 % of its error per step (``e^(-K t)``: 14 % left after 2 s);
            Pink's ``gain=1`` corrects all of it.

    Raises:
        InvalidInputError: Bad tasks, limits, weights or damping.
        SolverNotFoundError: Unknown or missing backend (lists the installed ones).
        InvalidOptionError: Unknown backend option.

    Attributes:
        tasks: The soft tasks (retarget them in place: ``ik.tasks[0].target = T``).
        equality: The hard tasks.
        builds: How many times the compiled function was built (or taken from the robot's
            cache) by this object.

    Threads: one DiffIK may be shared; its calls (and the changes of its settings) hold a
    lock, one at a time, since its buffers and the QP backend's workspace are shared. For
    steps in parallel, use one DiffIK per thread.
    """

    #: (task function, box, C step or None, G, h, thin C step or None): see cstep.resolve
    _cstep: tuple | None = None

    def __init__(self, robot: Robot, tasks: Task | Sequence[Task], *,
                 limits: Limit | Sequence[Limit] | None = None,
                 backend: str | None = None, backend_options: Mapping[str, Any] | None = None,
                 W: ArrayLike | None = None, equality: Task | Sequence[Task] = (),
                 constraints: LinearConstraint | Sequence[LinearConstraint] = (),
                 damping: float = 1e-12, lm_damping: float = 0.0, jacobian: str = "exact",
                 verify: bool | None = None, tol: float = 1e-6, solver: str | None = None,
                 solver_options: Mapping[str, Any] | None = None,
                 gain_per_step: bool = False) -> None:
        from ...robot import Robot
        from ..options import renamed

        backend = renamed(backend, solver, new_name="backend", old_name="solver",
                          default="daqp", where="DiffIK")
        backend_options = renamed(backend_options, solver_options, new_name="backend_options",
                                  old_name="solver_options", default=None, where="DiffIK")

        if not isinstance(robot, Robot):
            raise InvalidInputError(f"robot must be an optik.Robot (optik.robots.load(name), "
                                    f"Robot.from_urdf, ...), got {type(robot).__name__}")
        self._robot = robot
        self._lock = threading.RLock()
        n = robot.dof
        self._dof = n
        self._tasks = _task_list(tasks, "tasks")
        self._equality = _task_list(equality, "equality")
        _need_a_task(self._tasks, self._equality)
        self._W = _check_W(W, n)
        self._damping = _nonneg(damping, "damping")
        self._lm_damping = _nonneg(lm_damping, "lm_damping")
        self._jacobian = check_jacobian(jacobian)
        if not isinstance(gain_per_step, bool | np.bool_):
            raise InvalidInputError(f"gain_per_step must be True or False, got "
                                    f"{gain_per_step!r:.60}")
        self._gain_per_step = bool(gain_per_step)
        lims = None if limits is None else _limit_list(limits, "limits", Limit)
        extra = _limit_list(constraints, "constraints", LinearConstraint)
        if extra:
            from ...limits import default_limits

            lims = (default_limits(robot) if lims is None else lims) + extra
        tol = real_number(tol, "tol (of the QP check) [units of v]", minimum=0.0)
        if backend_options is None and isinstance(backend, str):
            backend_options = STEP_OPTIONS.get(backend.lower())
        self._qp = QPSolver(backend, options=backend_options, tol=tol)
        if verify is not None and not isinstance(verify, bool | np.bool_):
            raise InvalidInputError(f"verify must be True, False or None, got {verify!r:.60}")
        self._verify = (not self._qp.backend.exact) if verify is None else bool(verify)
        # a first-order backend's optimum is certified against the exact one (see _checked)
        self._certify = self._verify and not self._qp.backend.exact
        self.builds = 0
        self._Hreg = self._W + self._damping * np.eye(n)
        self._structure_key: tuple | None = None
        self._v_prev = np.zeros(n)
        self._ready = False
        self._set_limits(lims)
        self._refresh()
        self._ready = True

    # ------------------------------------------------------------------ settings
    # Every attribute either applies a change (checked as the constructor checks it, what it
    # touches rebuilt) or refuses it: robot, qp and solver are fixed at construction.
    @property
    def robot(self) -> Robot:
        """The robot (fixed at construction)."""
        return self._robot

    @robot.setter
    def robot(self, value: Any) -> None:
        _fixed("robot")

    @property
    def qp(self) -> QPSolver:
        """The QP backend, built once (fixed at construction)."""
        return self._qp

    @qp.setter
    def qp(self, value: Any) -> None:
        _fixed("qp")

    @property
    def backend(self) -> str:
        """The QP backend's name (fixed at construction)."""
        return self._qp.name

    @backend.setter
    def backend(self, value: Any) -> None:
        _fixed("backend")

    @property
    def solver(self) -> str:
        """The QP backend's name (the old name of :attr:`backend`)."""
        return self._qp.name

    @solver.setter
    def solver(self, value: Any) -> None:
        _fixed("solver")

    @property
    def tasks(self) -> list[Task]:
        """The soft tasks (retarget them in place: ``ik.tasks[0].target = T``).

        Assigning a list, or changing the list in place (``ik.tasks[0] = t``, ``append``,
        ``clear``), rebuilds at the next step; a list that is not of tasks, or no task at
        all, is refused (at the assignment, or at that step).
        """
        return self._tasks

    @tasks.setter
    def tasks(self, value: Task | Sequence[Task]) -> None:
        ts = _task_list(value, "tasks")
        _need_a_task(ts, self._equality)
        with self._lock:
            self._tasks = ts
            self._refresh()

    @property
    def equality(self) -> list[Task]:
        """The hard tasks (as :attr:`tasks`: changes rebuild, junk is refused)."""
        return self._equality

    @equality.setter
    def equality(self, value: Task | Sequence[Task]) -> None:
        ts = _task_list(value, "equality")
        _need_a_task(self._tasks, ts)
        with self._lock:
            self._equality = ts
            self._refresh()

    @property
    def W(self) -> FArr:
        """(dof, dof) joint weights of ``1/2 v^T W v`` (a copy; assign to change them)."""
        return self._W.copy()

    @W.setter
    def W(self, value: ArrayLike | None) -> None:
        W = _check_W(value, self._dof)
        with self._lock:
            self._W = W
            self._Hreg = W + self._damping * np.eye(self._dof)
            mutated()

    @property
    def damping(self) -> float:
        """Tikhonov ``lambda >= 0`` on the diagonal of every level's Hessian."""
        return self._damping

    @damping.setter
    def damping(self, value: float) -> None:
        d = _nonneg(value, "damping")
        with self._lock:
            self._damping = d
            self._Hreg = self._W + d * np.eye(self._dof)
            mutated()

    @property
    def lm_damping(self) -> float:
        """Levenberg-Marquardt ``mu >= 0`` of every soft task."""
        return self._lm_damping

    @lm_damping.setter
    def lm_damping(self, value: float) -> None:
        mu = _nonneg(value, "lm_damping")
        with self._lock:
            self._lm_damping = mu
            for m in self._mus[:self._n_soft]:
                m[0] = mu
            mutated()

    @property
    def jacobian(self) -> str:
        """``"exact"`` or ``"geometric"`` task Jacobians (a change rebuilds)."""
        return self._jacobian

    @jacobian.setter
    def jacobian(self, value: str) -> None:
        j = check_jacobian(value)
        with self._lock:
            self._jacobian = j
            self._refresh()

    @property
    def previous_velocity(self) -> FArr:
        """(dof,) the velocity of the last step this DiffIK returned (its state; a copy).

        What :class:`~optik.limits.JointAccelerationLimit`,
        :class:`~optik.tasks.LowAccelerationTask` and every limit or task with a
        ``previous_velocity`` attribute see at the next step. Zero at construction and after
        :meth:`reset`; every found step (:meth:`step`, :meth:`solve_step`,
        :meth:`step_unchecked`, :meth:`track`) sets it, a failed one leaves it (a tracking
        run that holds after a failure sets it to 0: the robot stopped). Assign a (dof,)
        velocity to set it (e.g. the robot's measured one).
        """
        return self._v_prev.copy()

    @previous_velocity.setter
    def previous_velocity(self, value: ArrayLike | None) -> None:
        v = np.zeros(self._dof) if value is None else np.array(
            as_array(value, (self._dof,), "previous_velocity"), dtype=float)
        with self._lock:
            self._v_prev = v

    def reset(self, velocity: ArrayLike | None = None) -> None:
        """Forget the state: :attr:`previous_velocity` = ``velocity`` (default 0, at rest)."""
        self.previous_velocity = velocity

    @property
    def limits(self) -> LimitSet:
        """The limits of every step, bound to the robot (assign a list of limits to change)."""
        return self._limits

    @limits.setter
    def limits(self, value: Limit | Sequence[Limit] | None) -> None:
        lims = None if value is None else _limit_list(value, "limits", Limit)
        with self._lock:
            self._set_limits(lims)

    def _set_limits(self, lims: list[Limit] | None) -> None:
        robot, n = self._robot, self._dof
        self._limits = LimitSet(robot, lims)
        every = self._limits.limits
        # the configuration-dependent rows are evaluated in the step's one compiled call; the
        # box (and the constant rows) come from the other limits
        self._clims = [(i, lim) for i, lim in enumerate(every)
                       if isinstance(lim, ConfigurationLimit)]
        self._box_limits = LimitSet(robot, [lim for lim in every
                                            if not isinstance(lim, ConfigurationLimit)])
        self._lim_versions = [lim._version for _, lim in self._clims]
        self._box_versions = [lim._version for lim in self._box_limits.limits]
        for lim in self._box_limits.limits:
            lim._used_by(self)
        self._box = self._compiled_box()
        self._vmax = self._velocity_limits()
        self._box_bounded = bool(np.all(self._vmax <= _HUGE))
        G0, h0 = self._box_limits._G_const, self._box_limits._h_const
        m0 = 0 if G0 is None else G0.shape[0]
        self._caps = [lim.max_rows(robot) for _, lim in self._clims]
        cap = m0 + sum(self._caps)
        self._m0 = m0
        self._Gbuf = np.zeros((cap, n))
        self._hbuf = np.full(cap, np.inf)
        if m0:
            assert G0 is not None and h0 is not None
            self._Gbuf[:m0] = G0
            self._hbuf[:m0] = h0
        self._k_prev = cap
        self._fixed_rows = bool(getattr(self._qp.backend, "fixed_rows", False))
        self._stateful_limits = [lim for lim in every if hasattr(lim, "previous_velocity")]
        # the limits without the acceleration bounds (an infeasible step is tried again so)
        keep = [i for i, lim in enumerate(every) if not isinstance(lim, JointAccelerationLimit)]
        self._relaxed = None if len(keep) == len(every) else (
            LimitSet(robot, [every[i] for i in keep]), {i: j for j, i in enumerate(keep)})
        if self._ready:
            self._refresh()
        mutated()

    def _limit_changed(self) -> None:
        """One of the box limits changed a value (a gain, rows): the next step rebuilds.

        (The thin C step keeps the compiled box, so it is dropped here; the next step goes
        through :meth:`_stale`, which sees the limit's version.)
        """
        self._cstep = None

    # ------------------------------------------------------------------ build
    def _levels(self) -> tuple[int, ...]:
        levels = set()
        for i, t in enumerate(self.tasks):
            p = getattr(t, "priority", 0)
            if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or p < 0:
                raise InvalidInputError(f"tasks[{i}].priority must be an integer >= 0 (0 is "
                                        f"the highest), got {p!r}")
            levels.add(int(p))
        return tuple(sorted(levels)) or (0,)

    def _key(self) -> tuple:
        robot, jac = self.robot, self.jacobian
        return (tuple((t._key(robot, "qp", jac), int(getattr(t, "priority", 0)))
                      for t in self.tasks),
                tuple(t._key(robot, "qp", jac) for t in self.equality),
                tuple(lim.structure_key(robot) for _, lim in self._clims))

    def _refresh(self) -> None:
        """(Re)bind the compiled function for the current task structure (from the cache).

        The task lists are checked first (they may have been changed in place).
        """
        try:
            self._rebind()
        finally:
            mutated()  # the C step's handle re-reads everything (after the writes)

    def _rebind(self) -> None:
        for name, ts in (("tasks", self._tasks), ("equality", self._equality)):
            _task_list(ts, name)
        _need_a_task(self._tasks, self._equality)
        robot, jac, n = self.robot, self.jacobian, self._dof
        self._levels_t = self._levels()
        key = ("diffik", self._key())
        self._structure_key = key
        levels = self._levels_t
        multi = len(levels) > 1
        n_eq = len(self.equality)

        def build() -> ca.Function:
            ins: list = []
            names: list[str] = []
            Hs = {lv: ca.SX.zeros(n, n) for lv in levels}
            cs = {lv: ca.SX.zeros(n, 1) for lv in levels}
            Js: dict[int, list] = {lv: [] for lv in levels}
            es = []
            for i, t in enumerate(self.tasks):
                xs, ns, (Hi, ci, ei, Ji) = t._qp_expressions(robot, jac, f"t{i}_")
                lv = int(getattr(t, "priority", 0))
                ins += xs
                names += ns
                Hs[lv] += Hi
                cs[lv] += ci
                Js[lv].append(Ji)
                es.append(ca.densify(ei))
            A_rows, b_rows = [], []
            for j, t in enumerate(self.equality):
                xs, ns, (_, _, ej, Jj) = t._qp_expressions(robot, jac, f"eq{j}_")
                ins += xs
                names += ns
                w, xd, K = xs[-4], xs[-3], xs[-2]
                A_rows.append(Jj)
                b_rows.append(w * xd + K * ej)
                es.append(ca.densify(ej))
            outs = []
            onames = []
            for lv in levels:
                outs += [ca.densify(Hs[lv]), ca.densify(cs[lv])]
                onames += [f"H{lv}", f"c{lv}"]
            if multi:
                for lv in levels:
                    outs.append(ca.densify(ca.vertcat(*Js[lv])))
                    onames.append(f"J{lv}")
            if n_eq:
                outs += [ca.densify(ca.vertcat(*A_rows)), ca.densify(ca.vertcat(*b_rows))]
                onames += ["A", "b"]
            outs += es
            onames += [f"e{i}" for i in range(len(es))]
            for j, (_, lim) in enumerate(self._clims):
                ex = lim._expressions(robot, f"l{j}_")
                ins += ex.inputs
                names += ex.names
                outs += [ca.densify(o) for o in ex.outputs]
                onames += [f"l{j}_{nm}" for nm in ex.output_names]
            return named_function("optik_diffik", [robot.q_sym, *ins], outs, ["q", *names],
                                  onames, {"cse": True})

        lim_outs: list[str] = []
        spans: list[tuple[int, int]] = []
        pos = 2 * len(levels) + (len(levels) if multi else 0) + (2 if n_eq else 0) \
            + len(self.tasks) + n_eq
        for j, (_, lim) in enumerate(self._clims):
            # the number of outputs (without building the expressions twice)
            k = lim.n_outputs
            spans.append((pos, pos + k))
            pos += k
            lim_outs += [f"l{j}_{x}" for x in range(k)]
        self._lim_spans = spans
        self._row_plan = [(lim, a, z, cap) for (_, lim), (a, z), cap in
                          zip(self._clims, spans, self._caps, strict=True)]
        mats = tuple([f"H{lv}" for lv in levels] + [f"J{lv}" for lv in levels] + ["A"]
                     + [f"l{j}_J" for j in range(len(self._clims))])
        self._fn = robot.cached_function(key, build, matrix_outputs=mats)
        self.builds += 1
        self._all = self.tasks + self.equality
        self._versions = [t._version for t in self._all]
        self._w = [t.weight_vector(robot) for t in self._all]
        self._zero_ff = [np.zeros(w.shape[0]) for w in self._w]
        self._gains = [np.ones(1) for _ in self._all]
        self._mus = [np.full(1, self.lm_damping if i < len(self.tasks) else 0.0)
                     for i in range(len(self._all))]
        self._updaters = [cast(_Updating, t) for t in self._all
                          if callable(getattr(t, "update", None))]
        self._nL = len(levels)
        self._n_eq = n_eq
        self._ntasks = len(self._all)
        self._n_soft = len(self.tasks)
        self._prio = [getattr(t, "priority", 0) for t in self.tasks]
        self._n_err = len(self._all)
        self._lim_versions = [lim._version for _, lim in self._clims]
        self._stateful = [t for t in self._all if hasattr(t, "previous_velocity")] \
            + self._stateful_limits

    def _velocity_limits(self) -> FArr:
        """(dof,) the tightest :class:`~optik.limits.JointVelocityLimit` (``inf``: none)."""
        vmax = np.full(self._dof, np.inf)
        for lim in self._box_limits.limits:
            if isinstance(lim, JointVelocityLimit):
                np.minimum(vmax, lim.velocity_bounds(self.robot).upper, out=vmax)
        return vmax

    def _compiled_box(self) -> Callable[[FArr, float], Any] | None:
        """The step's box as one compiled call, for the usual limits; else LimitSet's fast path.

        For at most one :class:`~optik.limits.JointPositionLimit`, any number of
        :class:`~optik.limits.JointVelocityLimit` s and constant rows, the box of
        :class:`~optik.limits.LimitSet` (rules 1-3 of :mod:`optik.limits`) is
        ``clip(gain (lower - q) / dt, -vmax, vmax)`` / ``clip(gain (upper - q) / dt, ...)``,
        written once symbolically; the rows are LimitSet's pre-stacked constant ones.
        """
        from ...limits import JointPositionLimit

        lim, robot, n = self._box_limits, self.robot, self._dof
        self._box_fn: CompiledFunction | None = None  # the compiled box (for the C step)
        if not lim._fast:
            return None
        pos = lim._pos
        if len(pos) > 1 or any(type(x) not in (JointPositionLimit, JointVelocityLimit,
                                               LinearConstraint) for x in lim.limits):
            return lim._fast_call
        vmax = lim._vmax
        G, h = lim._G_const, lim._h_const
        key = ("diffik_box", tuple((g, lo.tobytes(), hi.tobytes()) for g, lo, hi in pos),
               None if vmax is None else vmax.tobytes())

        def build() -> ca.Function:
            q, inv = robot.q_sym, ca.SX.sym("dt_inv")
            lb: ca.SX | ca.DM
            ub: ca.SX | ca.DM
            if pos:
                g, lo, hi = pos[0]
                lb = g * inv * (ca.DM(lo) - q)
                ub = g * inv * (ca.DM(hi) - q)
            else:
                lb, ub = ca.DM(np.full(n, -np.inf)), ca.DM(np.full(n, np.inf))
            if vmax is not None:
                lb = ca.fmin(ca.fmax(lb, ca.DM(-vmax)), ca.DM(vmax))
                ub = ca.fmin(ca.fmax(ub, ca.DM(-vmax)), ca.DM(vmax))
            lb, ub = ca.SX(lb), ca.SX(ub)
            return named_function("optik_diffik_box", [q, inv], [ca.densify(lb), ca.densify(ub)],
                                  ["q", "dt_inv"], ["lb", "ub"], {"cse": True})

        fn = self._box_fn = robot.cached_function(key, build)

        def box(qa: FArr, dt: float) -> tuple[FArr, FArr, FArr | None, FArr | None]:
            lb, ub = fn(qa, np.array((1.0 / dt,)))  # a buffer per call: box() is public
            return lb, ub, G, h

        return box

    def _stale(self) -> bool:
        """Whether the task structure changed since the last build (cheap: every step).

        A task whose weights changed in value only (the same rows kept: its
        ``_values_only`` run covers the versions since the build) is not stale: its weight
        input is re-read here, nothing is rebuilt.
        """
        tasks, eq, built = self._tasks, self._equality, self._all
        n_soft = self._n_soft
        if len(tasks) != n_soft or len(eq) != self._n_eq:
            return True
        versions = self._versions
        for i, t in enumerate(built):
            if t is not (tasks[i] if i < n_soft else eq[i - n_soft]):
                return True  # an entry replaced in place
            tv, v = t._version, versions[i]
            if tv != v:
                run = getattr(t, "_values_only", None)
                if run is None or run[1] != tv or run[0] > v:
                    return True
                self._w[i] = t.weight_vector(self.robot)
                versions[i] = tv
        prio = self._prio
        for i, t in enumerate(tasks):
            p = getattr(t, "priority", 0)
            # (not ``!=`` alone: a priority set to an array must rebuild, where _levels
            # refuses it, not fail here on the array's truth value)
            if p is not prio[i] and not (isinstance(p, (int, np.integer)) and p == prio[i]):
                return True
        if self._clims:
            for (_, lim), v in zip(self._clims, self._lim_versions, strict=True):
                if lim._version != v:
                    self._set_limits(list(self._limits.limits))  # (and rebuild)
                    return False
        for blim, v in zip(self._box_limits.limits, self._box_versions, strict=True):
            if blim._version != v:  # a gain or rows set: the box and its rows made again
                self._set_limits(list(self._limits.limits))
                return False
        return False

    # ------------------------------------------------------------------ evaluation
    def _feedforward(self, feedforward: Any) -> list[FArr]:
        """Per task (soft, then hard), the x_dot_d input."""
        ffs = list(self._zero_ff)
        if feedforward is None:
            return ffs
        items: Any
        what = (f"feedforward must be one entry (x_dot_d or None) per task ({self._ntasks}: "
                "tasks then equality), or a mapping {task or index: x_dot_d}")
        if isinstance(feedforward, Mapping):
            items = feedforward.items()
        elif isinstance(feedforward, list | tuple) or (isinstance(feedforward, np.ndarray)
                                                       and feedforward.ndim >= 1):
            if len(feedforward) != self._ntasks:
                raise InvalidInputError(f"{what}; got {len(feedforward)} entries")
            items = enumerate(feedforward)
        else:
            raise InvalidInputError(f"{what}; got {type(feedforward).__name__}")
        for k, f in items:
            if isinstance(k, Task):
                idx = next((i for i, t in enumerate(self._all) if t is k), None)
                if idx is None:
                    raise InvalidInputError("feedforward names a task that is not in this "
                                            "DiffIK")
            else:
                idx = count(k, "a feedforward key (a task of this DiffIK or its index)",
                            minimum=0, maximum=self._ntasks - 1)
            if f is not None:
                ffs[idx] = as_array(f, ffs[idx].shape, f"feedforward[{idx}]")
        return ffs

    @_locked
    def evaluate(self, q: ArrayLike, *, feedforward: Any = None,
                 dt: float | None = None) -> tuple[FArr, ...]:
        """Every output of the compiled call at ``q`` (dof,), in order.

        ``dt`` [s]: the control period, needed by a gain given per step only.

        ``(H_l, c_l per level, [J_l per level if several], [A, b if hard tasks], e_w per
        task)``.

        ``H_l`` does not include ``W`` and the damping (see :meth:`solve_step`).

        Raises:
            ShapeError, NonFiniteError: ``q`` is not a finite (dof,) array.
        """
        qa = as_configuration(q, self._dof)
        if self._stale():
            self._refresh()
        return self._call(qa, self._feedforward(feedforward), dt)

    def _call(self, qa: FArr, ffs: list[FArr] | None, dt: float | None = None
              ) -> tuple[FArr, ...]:
        return self._fn(*self._args(qa, ffs, dt))

    def _args(self, qa: FArr, ffs: list[FArr] | None, dt: float | None = None
              ) -> list[FArr]:
        """The inputs of the compiled task function at ``qa`` (the tasks updated first)."""
        robot = self.robot
        for u in self._updaters:
            u.update(qa)
        for x in self._stateful:
            x.previous_velocity = self._v_prev
        args: list = [qa]
        zero = self._zero_ff
        for i, t in enumerate(self._all):
            args += t._parameter_values(robot)
            g = self._gains[i]
            g[0] = t.gain_at(dt, per_step=self._gain_per_step)
            args += (self._w[i], zero[i] if ffs is None else ffs[i], g, self._mus[i])
        for _, lim in self._clims:
            args += lim._parameter_values(robot)
        return args

    def _rows(self, qa: FArr, dt: float | None, out: tuple[FArr, ...]
              ) -> tuple[FArr | None, FArr | None]:
        """The step's rows: the constant ones, then each configuration limit's active ones.

        Written into one buffer of the largest size; the active rows are packed at its top
        and passed as a view (backends whose workspace has a fixed structure, like ProxQP,
        get every row, the inactive ones ``0 v <= inf``). Nothing is allocated per step.
        """
        G, h = self._Gbuf, self._hbuf
        k = self._m0
        for lim, a, z, cap in self._row_plan:
            vals = out[a:z]
            if not lim._idle(vals):
                k += lim._fill(self._robot, qa, dt, vals, G[k:k + cap], h[k:k + cap])
        if self._fixed_rows:
            if k < self._k_prev:
                G[k:self._k_prev] = 0.0
                h[k:self._k_prev] = np.inf
            self._k_prev = k
            return (G, h) if G.shape[0] else (None, None)
        if not k:
            return None, None
        return G[:k], h[:k]

    # ------------------------------------------------------------------ the step
    def step(self, q: ArrayLike, dt: float, *, feedforward: Any = None) -> FArr:
        """The joint velocity of one step, (dof,) [rad/s] / [m/s]: the fast path.

        Args:
            q: (dof,) current configuration.
            dt: Period [s].
            feedforward: Task velocities ``x_dot_d``: a sequence with one entry (or None)
                per task (soft tasks, then hard ones), or a mapping ``{task or index:
                x_dot_d}`` (each (dim_i,), unweighted task units per second).

        An approximate backend's answer that misses the check (status ``"inaccurate"``) is
        still returned; :meth:`solve_step` gives the status.

        Raises:
            ShapeError, NonFiniteError: ``q`` is not a finite (dof,) array.
            InvalidInputError: ``dt`` not a finite period > 0; ``q`` so far outside the
                joint limits that the step cannot be represented (see :meth:`solve_step`).
            InfeasibleStepError: The QP failed (infeasible hard tasks, ...); its ``result``
                has the evidence.
        """
        cs = self._cstep
        if cs is not None and feedforward is None:
            thin = cs[5]
            if thin is not None:
                # the whole step in one C call holding the lock, previous_velocity set
                # (cstep.c); None: below
                v = thin(self, q, dt)
                if v is not None:
                    if not self._bound_tried:  # ik.step itself in C from now on
                        self._bind_step()
                    return v  # type: ignore[no-any-return]
        return self._step_full(q, dt, feedforward)

    #: whether :meth:`_bind_step` ran (then ``step`` may be the DiffIK's own attribute)
    _bound_tried = False

    def _bind_step(self) -> None:
        """``self.step``: the C function of :func:`.cstep.bound_step`, where there is one.

        Set as the DiffIK's own attribute once a thin C step has answered: a call
        ``ik.step(q, dt)`` then runs C from Python's call to the answer (the thin step, else
        :meth:`_step_full`); with ``feedforward=`` it is this method.
        """
        self._bound_tried = True
        f = _cstep.bound_step(self, DiffIK)
        if f is not None:
            self.__dict__["step"] = f

    def _step_full(self, q: ArrayLike, dt: float, feedforward: Any = None) -> FArr:
        """:meth:`step` after its thin C step (which did not apply): the full path."""
        with self._lock:
            qa = as_configuration(q, self._dof)
            v, _, res = self._command(qa, period(dt), feedforward)
        if res is not None and not res.found:
            raise InfeasibleStepError(res)
        return v

    def step_batch(self, Q: ArrayLike, dt: float, *, targets: ArrayLike | None = None,
                   workers: int = 1) -> FArr:
        """``N`` steps at once: (N, dof) joint velocities, row ``i`` that of ``step(Q[i], dt)``.

        In one C call looping over the rows (on ``workers`` threads, the same answers for any
        number) where the step runs in C (see :mod:`.cstep`); other rows, and every row of
        another configuration, run :meth:`step` one by one.

        Args:
            Q: (N, dof) configurations.
            dt: Period [s].
            targets: (N, 4, 4) poses of ``tasks[0]`` (a :class:`~optik.FrameTask`), row ``i``
                for step ``i`` (``None``: every task as it is). ``tasks[0].target`` is left
                as it was.
            workers: Threads of the C loop (1-64).

        Raises:
            ShapeError, NonFiniteError: ``Q`` or ``targets`` of another shape, or not finite.
            InvalidInputError: ``dt`` not a period > 0, ``workers`` not in 1..64, ``targets``
                without a frame task first, a target that is not a rigid transform.
            InfeasibleStepError: A row's QP failed (as :meth:`step`).
        """
        return _cstep.step_batch(self, Q, dt, targets=targets, workers=workers)

    def _command(self, qa: FArr, dt: float, feedforward: Any
                 ) -> tuple[FArr, str, StepResult | None]:
        """``(v, status, the full result or None)``: the fast path, else the full step."""
        if self._stale():
            self._refresh()
        ffs = None if feedforward is None else self._feedforward(feedforward)
        if self._nL == 1:
            # the whole step in C where the configuration allows it (cstep.py); None: Python
            cs = self._cstep
            if cs is None or cs[0] is not self._fn or cs[1] is not self._box:
                cs = self._cstep = _cstep.resolve(self)
            if cs[2] is not None:
                v = cs[2](self._args(qa, ffs, dt), 1.0 / dt, self._Hreg, cs[3], cs[4], dt)
                if v is not None:
                    self._v_prev = v.copy()
                    return v, "optimal", None
            sol = self._fast(qa, dt, ffs)
            if sol is not None and sol.found:  # "optimal", or "inaccurate"
                self._v_prev = sol.x.copy()
                return sol.x, sol.status, None
        res = self._solve(qa, dt, ffs, None)
        if res.found:
            self._v_prev = res.v.copy()
        return res.v, res.status, res

    def _c_step(self, q: FArr, dt: float) -> FArr | None:
        """The step in one C call (the thin step of :mod:`.cstep`), or None.

        None where it does not apply as things are (then :meth:`step_unchecked` or
        :meth:`step`). For a solver's inner loop: no feed-forward; ``previous_velocity`` set.
        """
        cs = self._cstep
        if cs is None or cs[0] is not self._fn or cs[1] is not self._box:
            with self._lock:
                if self._stale():
                    self._refresh()
                cs = self._cstep = _cstep.resolve(self)
        if cs[5] is None:
            return None
        # (it takes the lock)
        return cs[5](self, q, dt)  # type: ignore[no-any-return]

    @_locked
    def step_unchecked(self, q: FArr, dt: float, *,
                       feedforward: Sequence[FArr | None] | None = None) -> QPSolution:
        """The QP of one step, for a solver's inner loop (the fast path of :meth:`step`).

        No check of ``q`` and ``dt`` (``q`` must be a finite float64 (dof,) array the caller
        made, ``dt`` a float > 0), no evidence: the compiled call, the box of the limits,
        one QP, its answer clipped into the box. A structure change is applied first, as in
        :meth:`step`. Used by ``method="qp"`` (:mod:`optik.solvers.qp`).

        Args:
            q: (dof,) configuration.
            dt: Period [s] (``1.0``: the step is an increment ``dq``).
            feedforward: Per task (soft, then hard), its ``x_dot_d`` or None.

        Returns:
            The backend's :class:`~optik.qp.QPSolution` (``found`` false with the evidence
            when it failed; status ``"numerical_error"`` when the QP's terms are not finite);
            where the step runs in C (:mod:`.cstep`, no feed-forward) only its ``x``, status
            ``"optimal"``, no multipliers and no QP data.

        Raises:
            InvalidInputError: Several priority levels (use :meth:`solve_step`), or ``q``
                so far outside the joint limits that the step cannot be represented.
        """
        if feedforward is None:
            v = self._c_step(q, dt)  # the whole step in one C call where it runs
            if v is not None:
                return QPSolution(x=v, status="optimal", found=True, backend=self._qp.name,
                                  tol=self._qp.tol, message="the compiled step (cstep)")
        if self._stale():
            self._refresh()
        if self._nL != 1:
            raise InvalidInputError(f"step_unchecked solves one level; this DiffIK has "
                                    f"{self._nL} priority levels {self._levels_t}: use "
                                    "solve_step")
        ffs = None if feedforward is None else self._feedforward(feedforward)
        sol = self._fast(q, dt, ffs)
        if sol is None:
            res = self._solve(q, dt, ffs, None)
            if res.found:
                self._v_prev = res.v.copy()
            return res.qp[0]
        if sol.found:
            self._v_prev = sol.x.copy()
        return sol

    def _fast(self, qa: FArr, dt: float, ffs: list[FArr] | None) -> QPSolution | None:
        """One level: compiled call, the limits' fast box, one QP (inputs already checked).

        None when the QP's terms are not finite (the full step says why).
        """
        out = self._call(qa, ffs, dt)
        lb, ub, G, h = self.box(qa, dt)
        if self._clims:
            G, h = self._rows(qa, dt, out)
        # the scale checks, on Python lists (a max over a short list beats numpy's reduction);
        # a box clipped by finite velocity limits needs none
        if not self._box_bounded:
            _check_box(qa, lb, ub)
        H = out[0]
        H += self._Hreg
        c = out[1]
        if self._verify:
            # the approximate backends take no NaN, and their answer is checked with products
            # of the data: non-finite terms go the full way, which says why
            if not (np.isfinite(H).all() and math.isfinite(sum(c.tolist()))):
                return None
            H, c = _scaled(H, c)  # a first-order method needs a cost of unit scale
            with np.errstate(over="ignore", invalid="ignore"):
                sol = self._solve_level(H, c, lb, ub, G, h, out, None)
        else:
            sol = self._solve_level(H, c, lb, ub, G, h, out, None)
        if sol.found:
            if not _in_scale(sol.x):
                return None  # H or c not finite, or the answer beyond 1e150 (the full step)
            if self._certify:
                A, b = (out[2], out[3]) if self._n_eq else (None, None)
                sol = self._checked(sol, H, c, lb, ub, G, h, A, b)
            # the backend's tolerance (~1e-6) must not carry q past a bound
            np.minimum(np.maximum(sol.x, lb, out=sol.x), ub, out=sol.x)
        return sol

    def _checked(self, sol: QPSolution, H: FArr, c: FArr, lb: FArr, ub: FArr,
                 G: FArr | None, h: FArr | None, A: FArr | None, b: FArr | None
                 ) -> QPSolution:
        """A failed solve rescued, an approximate optimum certified (by the proximal DAQP).

        An exact active-set backend can report a feasible QP infeasible or non-convex when its
        cost is nearly singular (a frame task alone, a start past the limits, a single-point
        box); DAQP with proximal iterations (``eps_prox``) solves it exactly, and its answer
        is taken (``message`` says so). A first-order backend's "optimal" can be far from the
        optimum along a nearly flat direction while its own residuals pass: it is labelled
        ``"inaccurate"`` with the measured distance when that exceeds the tolerance.
        """
        if sol.found and not self._certify:
            return sol
        if not sol.found and (lb > ub).any():
            return sol  # crossed bounds: infeasible by inspection
        cert = self._certifier()
        if cert is None:
            return sol
        with np.errstate(over="ignore", invalid="ignore"):  # checked just below
            ref = cert.solve_arrays(H, c, lb, ub, G, h, A, b,
                                    warm_start=sol.x if sol.found else None, verify=True)
        if not (ref.found and ref.status == "optimal" and _in_scale(ref.x)):
            if not sol.found:
                sol.message += f"; the proximal DAQP finds it {ref.status} too"
            return sol
        if not sol.found:
            ref.message = (f"{self.backend} reported {sol.status} ({sol.message.split(';')[0]}); "
                           f"the proximal DAQP (eps_prox {_PROX:g}) found the optimum")
            return ref
        d = float(np.abs(sol.x - ref.x).max(initial=0.0))
        tol = self._qp.tol * max(1.0, float(np.abs(ref.x).max(initial=0.0)))
        if d > tol:
            sol.status = "inaccurate"
            sol.message = (f"the backend reports an optimum {d:.3g} from the exact one (the "
                           f"proximal DAQP's, certified) > tol {tol:.3g}: its tolerances are "
                           "too loose for this step (see backend_options)")
        return sol

    def _certifier(self) -> QPSolver | None:
        """DAQP with proximal iterations, built on first use (None if DAQP is missing)."""
        cert = self.__dict__.get("_cert", False)
        if cert is False:
            try:
                cert = QPSolver("daqp", options={"eps_prox": _PROX}, tol=self._qp.tol)
            except OptikError:  # pragma: no cover (daqp is a dependency)
                cert = None
            self._cert = cert
        return cert

    def _solve_level(self, H: FArr, c: FArr, lb: FArr, ub: FArr, G: FArr | None,
                     h: FArr | None, out: tuple[FArr, ...], x0: FArr | None) -> QPSolution:
        """The one-level QP of :meth:`_fast` (with the hard rows of ``out`` if any)."""
        if self._n_eq:
            return self._qp.solve_arrays(H, c, lb, ub, G, h, out[2], out[3], warm_start=x0,
                                         verify=self._verify)
        return self._qp.solve_arrays(H, c, lb, ub, G, h, warm_start=x0, verify=self._verify)

    def box(self, qa: FArr, dt: float) -> tuple[FArr, FArr, FArr | None, FArr | None]:
        """``(lb, ub, G, h)`` of one step, no evidence (``qa`` a finite (dof,) float array).

        The same bounds as ``self.limits(qa, dt)`` (:class:`~optik.limits.LimitSet`), by the
        fastest route available (a compiled call for the usual limits).
        """
        box = self._box
        if box is not None:
            b = box(qa, dt)
            if type(b) is tuple:
                return b
            return b.lb, b.ub, b.G, b.h
        sc = self.limits(qa, dt, evidence=False)
        return sc.lb, sc.ub, sc.G, sc.h

    @_locked
    def solve_step(self, q: ArrayLike, dt: float, *, feedforward: Any = None,
                   warm_start: ArrayLike | None = None) -> StepResult:
        """One step with its evidence (status, active constraints, each task's error).

        Never raises on a failed QP: the result's ``found`` is false, ``v`` is the best effort
        (within the box) and ``message`` says why. A step whose QP terms are not finite
        (weights or gains so large that ``(w e)^2`` overflows) is such a failure, with status
        ``"numerical_error"`` and the tasks named.

        Args:
            q: (dof,) current configuration.
            dt: Period [s].
            feedforward: As for :meth:`step`.
            warm_start: (dof,) initial guess for the backend, or None.

        Raises:
            ShapeError, NonFiniteError: ``q`` (or ``warm_start``) is not a finite (dof,)
                array.
            InvalidInputError: ``dt`` not a finite period > 0; ``q`` so far outside the joint
                limits that the step would need joint speeds beyond 1e150 (the squares of the
                QP overflow): bring ``q`` near the limits, or add a velocity limit.
        """
        n = self._dof
        qa = as_configuration(q, n)
        dt_ = period(dt)
        x0 = None if warm_start is None else as_configuration(warm_start, n, "warm_start")
        if self._stale():
            self._refresh()
        res = self._solve(qa, dt_, self._feedforward(feedforward), x0)
        if res.found:
            self._v_prev = res.v.copy()
        return res

    def _solve(self, qa: FArr, dt_: float, ffs: list[FArr] | None, x0: FArr | None
               ) -> StepResult:
        """:meth:`solve_step` on checked inputs (``ffs`` None: no feed-forward).

        A step the acceleration limits make infeasible (the arm cannot brake in time for a
        barrier or a collision row) is solved again with them *relaxed*, by priority: every
        other limit and hard task kept exactly, the acceleration box widened per joint by
        the smallest excess (least squares) that lets them hold, then the tasks' best step
        within that (:meth:`_relax_acceleration`). The result says so (``relaxed``,
        ``acceleration_excess``, the message); the first answer's conflict is kept as the
        evidence. When even without the acceleration limits the step is infeasible, that
        result is returned (not found), its ``conflict`` naming the rows that clash.
        """
        res = self._solve_with(qa, dt_, ffs, x0, self._limits, None)
        if res.found or res.status != "infeasible" or self._relaxed is None:
            return res
        lims, index = self._relaxed
        names = [lim.name for lim in self._limits.limits
                 if isinstance(lim, JointAccelerationLimit)]
        free = self._solve_with(qa, dt_, ffs, x0, lims, index)
        if not free.found:
            free.message = (f"infeasible even without {', '.join(names)}: {free.message}")
            return free
        again = self._relax_acceleration(qa, dt_, ffs, x0, free) or free
        lo, hi = self._acceleration_box(qa, dt_)
        excess = np.maximum(np.maximum(lo - again.v, again.v - hi), 0.0) / dt_
        again.relaxed = names
        again.acceleration_excess = excess
        again.conflict = res.conflict
        worst = int(np.argmax(excess))
        again.message = (f"{again.message}; {', '.join(names)} relaxed (infeasible with them: "
                         f"{'; '.join(res.conflict) or res.message}): exceeded by up to "
                         f"{excess[worst]:.4g} rad/s^2 (joint {worst}), the least that keeps "
                         "the other limits")
        return again

    def _acceleration_box(self, qa: FArr, dt_: float) -> tuple[FArr, FArr]:
        """The acceleration limits' box on ``v`` at this step (their intersection)."""
        n = self._dof
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        for lim in self._limits.limits:
            if isinstance(lim, JointAccelerationLimit):
                box = lim.bounds(self.robot, qa, dt_)
                if box is not None:
                    np.maximum(lo, box.lower, out=lo)
                    np.minimum(hi, box.upper, out=hi)
        return lo, hi

    def _relax_acceleration(self, qa: FArr, dt_: float, ffs: list[FArr] | None,
                            x0: FArr | None, free: StepResult) -> StepResult | None:
        """The step with the acceleration box widened by the least excess, or None.

        ``free`` is the step without the acceleration limits (found): its constraints are the
        hard ones. One QP in ``(v, s)``: ``min |s|^2`` (and ``1e-8 |v - v_free|^2``, to make
        it strictly convex) over the hard box, rows and hard tasks with ``lo - s <= v <= hi
        + s``, ``s >= 0``; then the step itself with the acceleration box ``[lo - s, hi +
        s]`` (None if either fails: the caller keeps ``free``).
        """
        n = self._dof
        lo, hi = self._acceleration_box(qa, dt_)
        sc = free.constraints
        eps = 1e-8
        H = np.diag(np.r_[np.full(n, eps), np.ones(n)])
        c = np.r_[-eps * free.v, np.zeros(n)]
        eye = np.eye(n)
        up, dn = np.flatnonzero(np.isfinite(hi)), np.flatnonzero(np.isfinite(lo))
        Gs = [np.hstack([eye[up], -eye[up]]), np.hstack([-eye[dn], -eye[dn]])]
        hs = [hi[up], -lo[dn]]
        if sc.G is not None and sc.h is not None:
            Gs.append(np.hstack([sc.G, np.zeros_like(sc.G)]))
            hs.append(sc.h)
        A = b = None
        if self._n_eq:
            out = self._call(qa, ffs, dt_)
            pos = 2 * self._nL + (self._nL if self._nL > 1 else 0)
            A, b = np.hstack([out[pos], np.zeros_like(out[pos])]), out[pos + 1]
        sol = self.qp.solve_arrays(H, c, np.r_[sc.lb, np.zeros(n)], np.r_[sc.ub, np.full(
            n, np.inf)], np.vstack(Gs), np.concatenate(hs), A, b,
            warm_start=np.r_[free.v, np.zeros(n)], verify=True)
        if not sol.found:
            return None
        slack = np.maximum(sol.x[n:], 0.0)
        tol = 1e-9 * (1.0 + np.abs(np.where(np.isfinite(lo), lo, 0.0)) +
                      np.abs(np.where(np.isfinite(hi), hi, 0.0)))
        wide = _WidenedAcceleration(lo - slack - tol, hi + slack + tol)
        lims, index = self._relaxed  # type: ignore[misc]
        got = self._solve_with(qa, dt_, ffs, x0, LimitSet(self.robot, [*lims.limits, wide]),
                               index)
        return got if got.found else None

    def _solve_with(self, qa: FArr, dt_: float, ffs: list[FArr] | None, x0: FArr | None,
                    limits: LimitSet, index: dict[int, int] | None) -> StepResult:
        """:meth:`_solve` with these limits.

        ``index`` maps the configuration limits' positions in :attr:`limits` to theirs in
        ``limits`` (``None``: they are :attr:`limits`).
        """
        n = self._dof
        out = self._call(qa, ffs, dt_)
        rows: dict[int, tuple[FArr, FArr, Sequence[str]]] | None = None
        if self._clims:
            rows = {}
            robot = self.robot
            for (i, lim), (a, z), cap in zip(self._clims, self._lim_spans, self._caps,
                                             strict=True):
                Gi, hi = np.zeros((cap, n)), np.full(cap, np.inf)
                k = lim._fill(robot, qa, dt_, out[a:z], Gi, hi)
                rows[i if index is None else index[i]] = (Gi[:k], hi[:k], lim.labels())
        sc = limits(qa, dt_, evidence=True, rows=rows)
        _check_box(qa, sc.lb, sc.ub)
        nL = self._nL
        Hs = [out[2 * k] + self._Hreg for k in range(nL)]
        cs = [out[2 * k + 1] for k in range(nL)]
        pos = 2 * nL
        Js: list[FArr] = []
        if nL > 1:
            Js = list(out[pos:pos + nL])
            pos += nL
        A = b = None
        if self._n_eq:
            A, b = out[pos], out[pos + 1]
            pos += 2
        errors = [np.asarray(e, dtype=float).reshape(-1) for e in out[pos:pos + self._n_err]]
        overflow = self._overflow(Hs, cs, A, b, errors)
        if not overflow:  # the cost at unit scale (the same minimizer; backends converge)
            for k in range(nL):
                Hs[k], cs[k] = _scaled(Hs[k], cs[k])
        hard_residual = 0.0
        A0, b0 = A, b  # the hard tasks' own rows (for the evidence)
        if A is not None and b is not None and not overflow:
            A, b, hard_residual = _reduce_equalities(A, b)
        sols: list[QPSolution] = []
        v: FArr | None = None
        for k in range(nL):
            if k > 0:
                # the levels above held at what they achieved (an orthonormal basis of their
                # rows, so that redundant rows never make the active set degenerate)
                Jk = np.vstack([J for J in (A, *Js[:k]) if J is not None and J.size])
                _, s, vt = np.linalg.svd(Jk, full_matrices=False)
                r = int((s > 1e-10 * max(1.0, s[0] if s.size else 1.0)).sum())
                if r >= n:
                    break  # no freedom left: the lower levels are skipped
                Ak = vt[:r]
                assert v is not None
                bk = Ak @ v
                with np.errstate(over="ignore", invalid="ignore"):  # checked next
                    sol = self.qp.solve_arrays(Hs[k], cs[k], sc.lb, sc.ub, sc.G, sc.h, Ak, bk,
                                               warm_start=v, verify=True)
                sol = self._checked(sol, Hs[k], cs[k], sc.lb, sc.ub, sc.G, sc.h, Ak, bk)
                sols.append(sol)
                if sol.found and sol.status == "optimal":
                    v = sol.x
                continue  # a failed lower level keeps the higher levels' answer
            if overflow:
                sol = self._no_qp("numerical_error", overflow, sc)
            elif b is not None and hard_residual > self.qp.tol * (1.0 + float(np.abs(b).max(
                    initial=0.0))):
                sol = self._no_qp("infeasible", f"the hard tasks are inconsistent: "
                                  f"least-squares residual of J v = x_dot_d + K e is "
                                  f"{hard_residual:.3g}", sc)
            else:
                with np.errstate(over="ignore", invalid="ignore"):  # checked just below
                    sol = self.qp.solve_arrays(Hs[0], cs[0], sc.lb, sc.ub, sc.G, sc.h, A, b,
                                               warm_start=x0, verify=True)
                if not sol.found or _in_scale(sol.x):
                    sol = self._checked(sol, Hs[0], cs[0], sc.lb, sc.ub, sc.G, sc.h, A, b)
                if sol.found and not _in_scale(sol.x):
                    sol = self._no_qp("numerical_error", f"the backend's answer is beyond "
                                      f"{_HUGE:g} (|v| up to {_norm(sol.x):.3g}): the task "
                                      "errors are out of scale for this damping and these "
                                      "limits", sc)
            sols.append(sol)
            v = sol.x
            if not sol.found:
                break
        assert v is not None
        if sols[-1].found:  # the backend's tolerance must not carry q past a bound
            v = np.minimum(np.maximum(v, sc.lb), sc.ub)
        first = sols[0]
        active = sc.active(v, tol=max(self.qp.tol, 1e-9))
        names = []
        for j in active["lower"]:
            s_ = -1 if sc.lb_source is None else int(sc.lb_source[j])
            names.append(f"{sc.names[s_]} lower (joint {j})" if s_ >= 0 else f"lower {j}")
        for j in active["upper"]:
            s_ = -1 if sc.ub_source is None else int(sc.ub_source[j])
            names.append(f"{sc.names[s_]} upper (joint {j})" if s_ >= 0 else f"upper {j}")
        for r_ in active["rows"]:
            names.append(sc.row_label(r_))
        conflict: list[str] = []
        if first.found:
            msg = f"{first.status}; {len(names)} active constraint(s)"
        else:
            hard = ", ".join(repr(t) for t in self.equality) or "none"
            if first.status == "infeasible" and not overflow:
                conflict = self._conflict(sc, A0, b0)
            msg = (f"the QP is {first.status} (hard tasks: {hard}; resolved joints: "
                   f"{np.flatnonzero(sc.resolved).tolist() if sc.resolved is not None else []}"
                   f"): {first.message}")
            if conflict:
                msg += "; conflicting constraints: " + "; ".join(conflict)
        return StepResult(v=np.array(v, dtype=float), status=first.status, found=first.found,
                          errors=errors, error_norms=[_norm(e) for e in errors],
                          active=active, active_limits=names, constraints=sc, qp=sols,
                          levels=self._levels_t, message=msg, conflict=conflict)

    def _conflict(self, sc: StepConstraints, A: FArr | None, b: FArr | None) -> list[str]:
        """A minimal set of the step's constraints that cannot hold together, named.

        The deletion filter (Chinneck): drop each constraint in turn and keep it dropped while
        the rest stays infeasible; what is left conflicts, and without any one of its members
        the others are feasible. Each feasibility test is one DAQP solve on ``v``; only a
        failed step pays for it.
        """
        cert = self._certifier()
        if cert is None:
            return []
        n = self._dof
        cons: list[tuple[str, int, int]] = []  # (kind, index, side)
        lb, ub = sc.lb, sc.ub
        for j in range(n):
            if math.isfinite(lb[j]):
                cons.append(("lb", j, 0))
            if math.isfinite(ub[j]):
                cons.append(("ub", j, 0))
        mG = 0 if sc.G is None else sc.G.shape[0]
        cons += [("G", r, 0) for r in range(mG) if sc.h is not None
                 and math.isfinite(sc.h[r])]
        mA = 0 if A is None else A.shape[0]
        cons += [("A", r, 0) for r in range(mA)]
        H, c = np.eye(n), np.zeros(n)

        def feasible(keep: list[tuple[str, int, int]]) -> bool:
            lo, up = np.full(n, -np.inf), np.full(n, np.inf)
            g_rows, a_rows = [], []
            for kind, i, _ in keep:
                if kind == "lb":
                    lo[i] = lb[i]
                elif kind == "ub":
                    up[i] = ub[i]
                elif kind == "G":
                    g_rows.append(i)
                else:
                    a_rows.append(i)
            G_ = sc.G[g_rows] if g_rows and sc.G is not None else None
            h_ = sc.h[g_rows] if g_rows and sc.h is not None else None
            A_ = A[a_rows] if a_rows and A is not None else None
            b_ = b[a_rows] if a_rows and b is not None else None
            if A_ is not None and b_ is not None:  # keep an independent, consistent set
                A_, b_, res = _reduce_equalities(A_, b_)
                if res > self.qp.tol * (1.0 + float(np.abs(b_).max(initial=0.0))):
                    return False
            sol = cert.solve_arrays(H, c, lo, up, G_, h_, A_, b_, verify=True)
            return sol.found

        if feasible(cons):
            return []  # the backend's verdict is not reproducible: say nothing
        keep = list(cons)
        for item in list(cons):
            trial = [x for x in keep if x != item]
            if not feasible(trial):
                keep = trial
        names = []
        eq_names = self._equality_row_names()
        for kind, i, _ in keep:
            if kind in ("lb", "ub"):
                src = sc.lb_source if kind == "lb" else sc.ub_source
                s_ = -1 if src is None else int(src[i])
                side = "lower" if kind == "lb" else "upper"
                names.append(f"{sc.names[s_]} {side} (joint {i})" if s_ >= 0
                             else f"{side} bound (joint {i})")
            elif kind == "G":
                names.append(sc.row_label(i))
            else:
                names.append(eq_names[i] if i < len(eq_names) else f"hard row {i}")
        return names

    def _equality_row_names(self) -> list[str]:
        """One name per row of the hard tasks' stacked ``J v = x_dot_d + K e``."""
        out = []
        for j, t in enumerate(self.equality):
            for r in range(t.dim(self.robot)):
                out.append(f"equality[{j}] ({type(t).__name__}) row {r}")
        return out

    def _overflow(self, Hs: list[FArr], cs: list[FArr], A: FArr | None, b: FArr | None,
                  errors: list[FArr]) -> str:
        """Why the QP's terms are not finite (which tasks overflow), or ``""``."""
        ok = all(np.isfinite(H).all() and np.isfinite(c).all()
                 for H, c in zip(Hs, cs, strict=True))
        if ok and A is not None and b is not None:
            ok = bool(np.isfinite(A).all() and np.isfinite(b).all())
        if ok:
            return ""
        bad = []
        for i, (t, e) in enumerate(zip(self._all, errors, strict=True)):
            size = _norm(e)
            w = float(np.max(self._w[i], initial=0.0))
            if not (size < _SQRT_MAX and w * max(1.0, float(t.gain)) < _SQRT_MAX):
                what = "tasks" if i < self._n_soft else "equality"
                bad.append(f"{what}[{i if i < self._n_soft else i - self._n_soft}] "
                           f"({type(t).__name__}: ||weighted error|| {size:.3g}, weights "
                           f"up to {w:.3g}, gain {float(t.gain):.3g})")
        return ("the QP's terms are not finite (a product of weights, gains, errors and "
                "Jacobians overflows): " + ("; ".join(bad) if bad else "the task terms")
                + ". Keep the weights, gains and errors such that (w e)^2 and (w J)^2 stay "
                "finite (below 1e308)")

    def _no_qp(self, status: str, message: str, sc: StepConstraints) -> QPSolution:
        """A failed level decided without the backend.

        Its best effort is 0 clipped into the box (where the box is not empty).
        """
        lo, up = sc.lb, sc.ub
        x = np.where(lo <= up, np.minimum(np.maximum(0.0, lo), up), 0.0)
        return QPSolution(x, status, False, self.qp.name, tol=self.qp.tol, message=message)

    # ------------------------------------------------------------------ tracking
    @_locked
    def track(self, q0: ArrayLike, trajectory: Callable[[float], Any], dt: float, *,
              steps: int, task: int = 0, feedforward: bool = True,
              on_failure: str = "hold", tol: float = 1e-6,
              tol_angle: float | None = None) -> TrackResult:
        """Follow a reference ``r_d(t)`` at a fixed period, closed loop, with feed-forward.

        At ``t_k = k dt``: set ``tasks[task].target = r_d(t_k)``, solve the step with the
        feed-forward ``x_dot_d(t_k)`` and integrate ``q_{k+1} = q_k + qdot_k dt`` -- the one
        loop of :mod:`.tracking` (the same as ``optik.clik.track``'s).

        Args:
            q0: (dof,) start.
            trajectory: ``trajectory(t) -> target`` (whatever the task's ``target`` takes) or
                ``-> (target, x_dot_d)`` with ``x_dot_d`` the task velocity (the task's kept
                rows). Without ``x_dot_d`` and with ``feedforward``, a frame task's is the
                finite difference ``(r_d(t + dt) - r_d(t)) / dt`` (for a rotation
                ``log(R_d(t + dt) R_d(t)^T) / dt``, world frame).
            dt: Period [s].
            steps: Number of steps ``N`` (at most :data:`~.tracking.MAX_STEPS`).
            task: Index in :attr:`tasks` of the tracked task (one with a settable
                ``target``: a frame, posture or joint task).
            feedforward: Use ``x_dot_d`` (False: feedback ``K e`` only).
            on_failure: ``"hold"`` (a failed step commands ``qdot = 0``) or ``"raise"``.
            tol: The run's status is ``"reached"`` when the last sample's position error is
                at most ``tol`` [m] ...
            tol_angle: ... and its rotation angle at most ``tol_angle`` [rad] (default
                ``tol``).

        Returns:
            The :class:`~.tracking.TrackResult` (``status`` the run's; each step's QP status
            in ``step_status``).

        Raises:
            InvalidInputError: Bad ``dt``, ``steps``, ``task``, ``on_failure``, tolerances,
                ``q0`` or trajectory output.
            InfeasibleStepError: A failed step with ``on_failure="raise"``.
        """
        dt_ = period(dt)
        from .tracking import _RunStatus, sample_count

        if not callable(trajectory):
            raise InvalidInputError(f"trajectory must be a callable t -> target or "
                                    f"(target, x_dot_d), got {type(trajectory).__name__}")

        N = sample_count(steps, None, dt_, self._dof)
        if on_failure not in ("hold", "raise"):
            raise InvalidInputError(f"on_failure must be 'hold' or 'raise', got "
                                    f"{on_failure!r:.60}")
        if not isinstance(feedforward, bool | np.bool_):
            raise InvalidInputError(f"feedforward must be True or False, got "
                                    f"{feedforward!r:.60}")
        idx = count(task, "task (an index into DiffIK.tasks)", minimum=0,
                    maximum=max(len(self.tasks) - 1, 0))
        if idx >= len(self.tasks):
            raise InvalidInputError("task: this DiffIK has no soft task to track")
        tk = self.tasks[idx]
        if not isinstance(getattr(type(tk), "target", None), property):
            raise InvalidInputError(f"tasks[{idx}] ({type(tk).__name__}) has no target to "
                                    "track; track a FrameTask, RelativeFrameTask, PostureTask "
                                    "or JointTask")
        tp = real_number(tol, "tol [m]", minimum=0.0)
        tr = tp if tol_angle is None else real_number(tol_angle, "tol_angle [rad]",
                                                      minimum=0.0)
        q = np.array(as_configuration(q0, self._dof, "q0"), dtype=float)
        lo, hi = self.limits.position_bounds()
        vmax = self._vmax
        scheme = _Tracked(self, idx, on_failure)
        rate = None
        if isinstance(tk, FrameTask):
            rows = list(tk.rows(self.robot))

            def rate(a: Any, b: Any, dt: float) -> FArr:
                return _frame_rate(tk, a, b, dt)[rows]

        v0 = self._v_prev.copy()
        res = run(self.robot, scheme, trajectory, q0=q, dt=dt_, steps=N,
                  monitor=frame_monitor(self.robot, tk), lower=lo, upper=hi, vmax=vmax,
                  tol=tp, tol_angle=tr, feedforward=bool(feedforward), rate=rate)
        res.info["qdot0"] = v0
        res.status = _RunStatus(res.status, res.step_status)
        return res

    def track_batch(self, Q0: ArrayLike, targets: ArrayLike, dt: float, *, workers: int = 1,
                    tol: float = 1e-6, tol_angle: float | None = None) -> Any:
        """``N`` runs of :meth:`track` at once: ``tasks[0]`` (a frame task) along ``N`` paths.

        At ``t_k = k dt`` every run's frame target is ``targets[k, i]``; the ``N`` steps of
        a sample are one :meth:`step_batch` (one C loop over ``workers`` threads where the
        step runs in C), then ``Q += dt V``. Row ``i`` equals ``track(Q0[i], lambda t:
        targets[round(t / dt), i], dt, steps=K, feedforward=False)`` (feedback only: the
        batch takes no feed-forward); a failed step commands 0, as ``on_failure="hold"``.
        ``tasks[0].target`` and :attr:`previous_velocity` are left as they were.

        Args:
            Q0: (N, dof) starts.
            targets: (K + 1, N, 4, 4) poses of ``tasks[0]`` at the samples ``t_0 ... t_K``
                (``K`` steps).
            dt: Period [s].
            workers: Threads of the C loop (1-64; the same answers for any number).
            tol: A run is ``"reached"`` when its last sample's position error is at most
                ``tol`` [m] ...
            tol_angle: ... and its rotation angle at most ``tol_angle`` [rad] (default
                ``tol``).

        Returns:
            The :class:`~.tracking.TrackBatchResult` (arrays with the run first).

        Raises:
            ShapeError, NonFiniteError: ``Q0`` or ``targets`` of another shape, not finite.
            InvalidInputError: ``tasks[0]`` not a FrameTask, ``dt``, ``workers`` or a
                tolerance out of range, ``K`` beyond :data:`~.tracking.MAX_STEPS`.
        """
        from . import cstep
        from .tracking import MAX_STEPS, run_batch

        Qa = np.array(as_configurations(Q0, self._dof, "Q0"), dtype=float)
        dt_ = period(dt)
        T = np.asarray(targets)
        K1 = T.shape[0] if T.ndim == 4 else -1
        if K1 < 1 or K1 - 1 > MAX_STEPS:
            raise InvalidInputError(f"targets must be (K + 1, N, 4, 4) poses with 0 <= K <= "
                                    f"{MAX_STEPS}, got shape {T.shape}")
        T = np.ascontiguousarray(as_array(T, (K1, Qa.shape[0], 4, 4), "targets"), dtype=float)
        cstep._batch_targets(self, T[0], Qa.shape[0])  # tasks[0] a FrameTask
        w = cstep._workers(workers)
        tp = real_number(tol, "tol [m]", minimum=0.0)
        tr = tp if tol_angle is None else real_number(tol_angle, "tol_angle [rad]",
                                                      minimum=0.0)
        return run_batch(self, Qa, T, dt_, workers=w, tol=tp, tol_angle=tr)

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickle / deep-copy as the constructor's arguments of the current settings.

        The copy rebuilds its compiled function (from the cache) and its QP workspace; its
        lock is its own.
        """
        return _rebuild, ({"robot": self._robot, "tasks": list(self._tasks),
                           "equality": list(self._equality), "limits": list(self._limits.limits),
                           "backend": self._qp.name, "backend_options": dict(
                               self._qp.backend.options), "W": self._W,
                           "damping": self._damping, "lm_damping": self._lm_damping,
                           "jacobian": self._jacobian, "verify": self._verify,
                           "tol": self._qp.tol},)

    def __repr__(self) -> str:
        return (f"DiffIK(robot={self.robot.name!r}, tasks={self.tasks!r}, "
                f"equality={self.equality!r}, backend={self.backend!r}, levels={self._levels_t})")


def _check_W(W: ArrayLike | None, n: int) -> FArr:
    """The joint-weight matrix ``W`` (dof, dof): from (dof,) (a diagonal) or (dof, dof)."""
    if W is None:
        return np.zeros((n, n))
    a = real_array(W, "W")
    if a.shape == (n,):
        a = np.diag(a)
    if a.shape != (n, n) or not np.isfinite(a).all():
        raise InvalidInputError(f"W must be a finite ({n},) or ({n}, {n}) array, got "
                                f"shape {a.shape}")
    if not np.allclose(a, a.T, atol=1e-12) or np.linalg.eigvalsh(0.5 * (a + a.T)).min() \
            < -1e-12:
        raise InvalidInputError("W must be symmetric positive semidefinite")
    return 0.5 * (a + a.T)


def _list_of(value: Any, name: str, cls: type, what: str) -> list[Any]:
    """``value`` (one ``cls`` or a sequence of them) as a new list, every entry checked."""
    if isinstance(value, cls):
        return [value]
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | tuple):
        raise InvalidInputError(f"{name} must be an {what} or a list of them, got "
                                f"{type(value).__name__}")
    out = list(value)
    for i, x in enumerate(out):
        if not isinstance(x, cls):
            raise InvalidInputError(f"{name}[{i}] must be an {what}, got {type(x).__name__}")
    return out


def _task_list(value: Any, name: str) -> list[Task]:
    """``value`` (a task or a sequence of tasks) as a new list, every entry a Task."""
    return _list_of(value, name, Task, "optik.tasks.Task (FrameTask, PostureTask, ...)")


def _limit_list(value: Any, name: str, cls: type) -> list[Limit]:
    """``value`` (a limit or a sequence of them) as a new list, every entry a ``cls``."""
    return _list_of(value, name, cls, f"optik.limits.{cls.__name__}" + (
        " (JointPositionLimit, JointVelocityLimit, LinearConstraint, ...)" if cls is Limit
        else ""))


def _rebuild(kwargs: dict[str, Any]) -> DiffIK:
    """A :class:`DiffIK` from the arguments :meth:`DiffIK.__reduce__` kept."""
    robot, tasks = kwargs.pop("robot"), kwargs.pop("tasks")
    return DiffIK(robot, tasks, **kwargs)


def _fixed(name: str) -> None:
    raise InvalidInputError(f"DiffIK.{name} is fixed at construction: build a new DiffIK "
                            f"(its compiled function and QP workspace depend on it)")


def _need_a_task(tasks: list[Task], equality: list[Task]) -> None:
    if not tasks and not equality:
        raise InvalidInputError("DiffIK needs at least one task (tasks or equality)")


#: The largest magnitude a step's data may have: its squares (the QP's products) stay finite.
_HUGE = 1e150


#: The options of the first-order backends when ``backend_options`` is None: at their own
#: defaults (1e-3..1e-5) a step's answer lies up to ~1 rad/s from the optimum along the
#: nearly flat posture direction; with these, rarely more than 1e-3 (and such a step is
#: labelled ``"inaccurate"``, see :meth:`DiffIK.solve_step`).
STEP_OPTIONS: dict[str, dict[str, Any]] = {
    "proxqp": {"eps_abs": 1e-9},
    "qpsolvers:proxqp": {"eps_abs": 1e-9},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
    "qpsolvers:osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
}

#: The proximal regularization of the DAQP that rescues and certifies steps (see _checked).
_PROX = 1e-6

#: sqrt of the largest float: a product of two numbers below it is finite.
_SQRT_MAX = 1.3e154


def _scaled(H: FArr, c: FArr) -> tuple[FArr, FArr]:
    """``(H, c) / trace(H)`` when the trace is outside ``[1e-8, 1e8]`` (else as they are).

    The same minimizer; an extremely scaled cost (weights of 1e100) makes DAQP report a
    non-convex H and ProxQP iterate for minutes.
    """
    s = float(H.trace())
    if 1e-8 <= s <= 1e8 or not s > 0.0 or not math.isfinite(s):
        return H, c
    return H / s, c / s


def _in_scale(x: FArr) -> bool:
    """Whether every entry of ``x`` is finite and within ``+-_HUGE`` (a Python list: fast)."""
    xl = x.tolist()
    return not xl or (math.isfinite(sum(xl)) and -_HUGE <= min(xl) and max(xl) <= _HUGE)


def _norm(e: FArr) -> float:
    """``||e||`` without overflow (``inf`` when an entry is not finite)."""
    if not e.size:
        return 0.0
    m = float(np.abs(e).max())
    if not math.isfinite(m):
        return math.inf
    return m * float(np.linalg.norm(e / m)) if m > 0 else 0.0


def _check_box(qa: FArr, lb: FArr, ub: FArr) -> None:
    """Refuse a step whose box forces a joint speed beyond :data:`_HUGE`.

    That is ``q`` absurdly far outside the limits with no velocity limit (or ``dt`` absurdly
    small): the QP's squares would overflow.
    """
    if not lb.size or (max(lb.tolist()) <= _HUGE and min(ub.tolist()) >= -_HUGE):
        return
    bad = np.flatnonzero((lb > _HUGE) | (ub < -_HUGE)).tolist()
    raise InvalidInputError(
        f"q: joints {bad} (q = {qa[bad].tolist()}) are so far outside the joint limits for "
        f"this dt that one step would need joint speeds beyond {_HUGE:g} (box "
        f"[{lb[bad[0]]:.3g}, {ub[bad[0]]:.3g}]); the QP cannot represent it. Bring q near the "
        "limits, use a longer dt, or add a JointVelocityLimit (the step then recovers at full "
        "speed)")


class DiffIKScheme(Scheme):
    """The per-step QP :class:`DiffIK` as a CLIK scheme (in ``optik.clik.track``'s loop).

    At :meth:`bind`, ``optik.DiffIK(robot, [task, *tasks], **options)`` is built once with the
    tracked frame task (its gain set to ``gain``); each step sets the task's target and
    solves ``DiffIK``'s step with the feed-forward (joint and velocity limits enforced by the
    QP). A failed QP commands zero velocity, the step's status the QP's (``"infeasible"``,
    ...).

    Args:
        gain: Task gain ``K`` [1/s] (scalar).
        tasks: Further soft tasks (e.g. an :class:`optik.PostureTask` with a small weight).
        name: Label.
        jacobian: ``"geometric"`` or ``"exact"`` task Jacobians.
        **options: Passed to ``optik.DiffIK`` (``limits``, ``backend``, ``damping``, ...).
    """

    solves_qp = True

    def __init__(self, *, gain: float = 10.0, tasks: Sequence[Task] = (), name: str = "QP (DiffIK)",
                 jacobian: str = "geometric", **options: Any) -> None:
        super().__init__(name=name, jacobian=jacobian)
        self._extra_limits: list[Limit] = []  # a run's scene (track(scene=...)), per bind
        self.gain = real_number(gain, "gain", minimum=0.0)
        self.tasks = _task_list(tasks, "tasks")
        valid = [p for p in inspect.signature(DiffIK).parameters
                 if p not in ("robot", "tasks", "jacobian")]
        bad = sorted(set(options) - set(valid))
        if bad:
            raise InvalidOptionError(f"DiffIKScheme passes its options to optik.DiffIK, which "
                                     f"takes no {bad}; valid: {valid}", option=bad[0],
                                     valid=valid)
        self.options = dict(options)
        self._on_failure = "hold"
        self._index = 0

    def _setup(self, robot: Robot) -> None:
        assert self.task is not None
        self.task.gain = self.gain
        opts = {"jacobian": self.jacobian, **self.options}
        if self._extra_limits:
            own = opts.get("limits")
            own = [JointPositionLimit(), JointVelocityLimit()] if own is None else \
                ([own] if isinstance(own, Limit) else list(own))
            opts["limits"] = [*own, *self._extra_limits]
        self._ik = DiffIK(robot, [self.task, *self.tasks], **opts)
        self._ik.evaluate(np.zeros(robot.dof))  # load the compiled code now, not in a step
        self._ff: list[Any] = [None] * (1 + len(self.tasks))

    def _step(self, q: FArr, xdot_d: FArr, dt: float) -> tuple[FArr, StepInfo]:
        ff = self._ff
        ff[self._index] = xdot_d
        with self._ik._lock:
            v, status, res = self._ik._command(q, dt, ff)
        if res is not None and not res.found:
            if self._on_failure == "raise":
                raise InfeasibleStepError(res)
            self._ik._v_prev = np.zeros(q.shape[0])  # held: the robot stopped
            return np.zeros(q.shape[0]), StepInfo(res.status, 1)
        return v, StepInfo(status, 1)


class _Tracked(DiffIKScheme):
    """:meth:`DiffIK.track`'s scheme: one of an existing DiffIK's own tasks, retargeted."""

    def __init__(self, ik: DiffIK, index: int, on_failure: str) -> None:
        Scheme.__init__(self, name="DiffIK", jacobian=ik.jacobian)
        self._ik, self._index, self._on_failure = ik, index, on_failure
        self.robot, self._tk = ik.robot, ik.tasks[index]
        self._ff = [None] * len(ik.tasks + ik.equality)

    def step(self, q: ArrayLike, x_d: Any, xdot_d: ArrayLike | None, dt: float) -> FArr:
        """Retarget the task, then one step of the QP (``q`` (dof,), ``dt`` [s] checked)."""
        cast(_Targeted, self._tk).target = x_d
        qdot, self.last = self._step(cast(FArr, q), cast(FArr, xdot_d), dt)
        return qdot


def _reduce_equalities(A: FArr, b: FArr) -> tuple[FArr, FArr, float]:
    """``A v = b`` as independent orthonormal rows, and the residual of its least squares.

    Redundant rows (two hard tasks on the same frame, ...) would make an active-set solver's
    working set degenerate; the reduced system has the same solutions when it is consistent.
    """
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    r = int((s > 1e-10 * max(1.0, float(s[0]) if s.size else 1.0)).sum())
    Ub = U[:, :r].T @ b
    residual = float(np.linalg.norm(b - U[:, :r] @ Ub))
    return np.ascontiguousarray(Vt[:r]), Ub / s[:r], residual


def _frame_rate(task: FrameTask, a: Any, b: Any, dt: float) -> FArr:
    """The 6-row task velocity ``[p_dot; omega]`` (world) between two targets ``dt`` apart."""
    from ...tasks.frame import parse_target

    Ta, _, _ = parse_target(a)
    Tb, _, _ = parse_target(b)
    out = np.zeros(6)
    out[:3] = (Tb[:3, 3] - Ta[:3, 3]) / dt
    if task.error == "body_twist":
        out[:3] = Ta[:3, :3].T @ out[:3]
        out[3:] = orientation_error(np.eye(3), Ta[:3, :3].T @ Tb[:3, :3], "rotvec") / dt
    elif task.kind != "position":
        out[3:] = orientation_error(Ta[:3, :3], Tb[:3, :3], "rotvec") / dt
    return out


def projection_step(robot: Robot, task: Task, q: ArrayLike, *, v0: ArrayLike | None = None,
                    feedforward: ArrayLike | None = None, damping: float = 0.0) -> FArr:
    """The classical null-space projection ``v = J^+ (x_dot_d + K e) + (I - J^+ J) v0``.

    A baseline of the lecture notes (no limits): ``J^+`` is the Moore-Penrose pseudo-inverse
    (``damping > 0``: the damped one ``J^T (J J^T + damping^2 I)^-1``), ``e`` and ``J`` the
    task's weighted residual and Jacobian at ``q``, ``K`` its gain.

    Args:
        robot: The robot.
        task: The primary task.
        q: (dof,) configuration.
        v0: (dof,) secondary velocity (e.g. ``K_0 g(q)`` of an objective), or None.
        feedforward: The task's ``x_dot_d`` (dim,), unweighted, or None.
        damping: Damping of the pseudo-inverse [task units].

    Returns:
        (dof,) joint velocity.
    """
    qa = as_configuration(q, robot.dof)
    e, J = task.evaluate(robot, qa)
    xd = task.gain * e
    if feedforward is not None:
        xd = xd + task.weight_vector(robot) * as_array(feedforward, e.shape, "feedforward")
    Jp, _ = pinv(J, damping=_nonneg(damping, "damping"))
    v = Jp @ xd
    if v0 is not None:
        v0a = as_array(v0, (robot.dof,), "v0")
        v = v + v0a - Jp @ (J @ v0a)
    return v
