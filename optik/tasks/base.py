"""The task base class: a residual ``e(q; params)``, its Jacobian, and what solvers derive.

Conventions (every task, every solver):

- The residual is *target minus current*, ``e = x_d - x(q)`` (a posture task:
  ``e = q_ref - q``).
- The task Jacobian is ``J = -de/dq``, so that ``x_dot = J q_dot`` and the Newton step is
  ``dq = J^+ e``. Two variants are compiled on request:

  * ``jacobian="exact"`` (default): exactly ``-de/dq``, by CasADi's automatic differentiation of
    the symbolic residual (what an NLP differentiates);
  * ``jacobian="geometric"``: the textbook Jacobian a classical Newton iteration uses (for a
    frame task: the geometric Jacobian, ``E^-1 J_omega`` for Euler angles, the body Jacobian
    for ``body_twist``). It equals the exact one for positions and Euler angles only.

- Weights ``w >= 0`` multiply the rows: the compiled function returns ``e_w = w * e`` and
  ``J_w = w[:, None] * J``. Rows whose weight is 0 are *dropped* when the function is built
  (they are not part of ``e``; :meth:`Task.dim` counts the others). In the QP objective this
  is the norm ``||.||_W`` with ``W = diag(w**2)``.

A task is a robot-free specification (like Pink's): the robot is given when it is evaluated.
Its residual and Jacobian are written once, symbolically, and compiled into one function per
robot and task *structure* (kind, frames, active rows, ...), cached on the robot with
:meth:`optik.Robot.cached_function`. Targets and weights are inputs of that function, so
setting ``task.target = T`` never rebuilds anything.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_configuration, real_number
from ..build import CompiledFunction, named_function
from ..exceptions import InvalidInputError, InvalidOptionError, ShapeError

if TYPE_CHECKING:  # pragma: no cover
    from ..robot import Robot

__all__ = ["JACOBIANS", "BoundTask", "Expressions", "StackedObjective", "Task", "structural"]

#: The Jacobian variants a task compiles.
JACOBIANS = ("exact", "geometric")

JacobianKind = Literal["exact", "geometric"]


@dataclass
class Expressions:
    """What a task kind writes symbolically (unweighted, all rows).

    Attributes:
        e: (n, 1) residual, target minus current.
        J: (n, dof) Jacobian of the requested variant, or ``None`` to let the base take
            ``-de/dq`` by automatic differentiation (the exact variant).
        extras: Further named outputs of the compiled function (e.g. the pose ``"T"``).
    """

    e: Any
    J: Any = None
    extras: dict[str, Any] = field(default_factory=dict)


def check_jacobian(jacobian: str) -> str:
    """``jacobian`` if it is one of :data:`JACOBIANS`, else :class:`InvalidOptionError`."""
    if not isinstance(jacobian, str) or jacobian not in JACOBIANS:
        raise InvalidOptionError(
            f"unknown jacobian {jacobian!r}; valid: {list(JACOBIANS)}",
            option="jacobian", valid=JACOBIANS)
    return jacobian


def check_gain(gain: Any, name: str = "gain") -> float:
    """A finite, non-negative scalar gain as a float."""
    try:
        g = float(gain)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a non-negative number, got {gain!r}") from exc
    if not np.isfinite(g) or g < 0:
        raise InvalidInputError(f"{name} must be finite and >= 0, got {gain!r}")
    return g


_UNSET = object()

#: A count of the changes to tasks that the compiled DiffIK step keeps from step to step:
#: bumped by every setter of a task's gain, gain per step, priority, weights and structure
#: (see :func:`mutated`). The C step (``optik/solvers/differential/cstep.c``) reads it from
#: its buffer (:data:`MUTATIONS_ADDRESS`, pinned: the array is never resized) and re-reads
#: its DiffIK when it moved. A target setter does not count: the step reads targets anew.
MUTATIONS = array("q", [0])
_PINNED = memoryview(MUTATIONS)
MUTATIONS_ADDRESS: int = MUTATIONS.buffer_info()[0]


def mutated() -> None:
    """Count a change of what a bound solver keeps of a task (see :data:`MUTATIONS`)."""
    MUTATIONS[0] += 1


class structural:  # noqa: N801 (used like property)
    """A task attribute that shapes the compiled expressions (a frame, an error kind, ...).

    Set, it is checked as the constructor checks it (``check(task, value, name)``) and a
    change bumps the task's version, so that every solver bound to the task (a
    :class:`BoundTask`, :class:`optik.DiffIK`) rebuilds at its next call. ``frozen``: fixed
    at construction, a later change is refused with the reason (``frozen`` is the message).

    Args:
        check: ``check(task, value) -> value`` raising an :class:`~optik.OptikError`, or None.
        frozen: The reason a change is refused (e.g. what to do instead), or ``""``.
    """

    def __init__(self, check: Any = None, *, frozen: str = "") -> None:
        self.check = check
        self.frozen = frozen
        self.name = self.slot = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.slot = name, "_s_" + name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        try:
            return obj.__dict__[self.slot]
        except KeyError:
            raise AttributeError(self.name) from None

    def __set__(self, obj: Any, value: Any) -> None:
        old = obj.__dict__.get(self.slot, _UNSET)
        if old is not _UNSET and self.frozen:
            raise InvalidInputError(f"{type(obj).__name__}.{self.name} cannot change after "
                                    f"construction: {self.frozen}")
        v = self.check(obj, value, self.name) if self.check is not None else value
        obj.__dict__[self.slot] = v
        if old is not _UNSET and (type(old) is not type(v) or old != v):
            obj._values_only = None  # a structure change: every bound solver rebuilds
            obj._version = getattr(obj, "_version", 0) + 1
            mutated()


_BIG = 1e300  # the fast paths of the setters take plain numbers below it in magnitude


def _weights(weight: ArrayLike, name: str) -> NDArray[np.float64]:
    """A scalar or 1-D weight, finite and >= 0, not all zero (as a 1-D array)."""
    if isinstance(weight, (str, bytes)):
        raise InvalidInputError(f"{name} must be a number or an array of numbers, got "
                                f"{weight!r:.40}")
    try:
        w = np.asarray(weight, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be numeric ({exc})") from exc
    if w.ndim > 1:
        raise InvalidInputError(f"{name} must be a scalar or a (dof,) vector, got shape "
                                f"{w.shape}")
    if not np.isfinite(w).all() or (w < 0).any() or not (w > 0).any():
        raise InvalidInputError(f"{name} must be finite, >= 0, and not all zero, got "
                                f"{w.tolist()}")
    return w.reshape(-1)


def _fast_weights(value: Any) -> NDArray[np.float64] | None:
    """Weights of a fast path, or None (then :func:`_weights` checks in full).

    ``value`` as weights if it is a plain float / int or a float64 1-D array already valid
    (finite, >= 0, not all zero: a few scalar checks).
    """
    tv = type(value)
    if tv is float or tv is int:
        if 0 < value < _BIG:  # NaN fails, inf and huge ints too
            return np.array([float(value)])
        return None
    if tv is np.ndarray and value.dtype.char == "d" and value.ndim == 1 and value.size:
        ws = value.tolist()
        if math.isfinite(sum(ws)) and min(ws) >= 0.0 and max(ws) > 0.0:
            return value.copy()
    return None


def _same_rows(w: NDArray[np.float64], old: NDArray[np.float64]) -> bool:
    """Whether weights ``w`` keep the rows ``old`` kept (same shape, same zeros)."""
    return w.shape == old.shape and [x > 0 for x in w.tolist()] == [x > 0 for x in
                                                                   old.tolist()]


def _bump_weights(task: Any, same_rows: bool) -> None:
    """Bump ``task._version`` (a :class:`Task`) after a change of its weights.

    ``same_rows``: only the values changed, not which rows are kept. A run of such bumps is
    recorded in ``task._values_only = (first, last)`` versions, so that a solver bound to
    version ``first`` or later (:class:`optik.DiffIK`) only re-reads the weights instead of
    rebuilding; any other bump (or a change of rows) breaks the run.
    """
    v = task._version
    if same_rows:
        run = getattr(task, "_values_only", None)
        task._values_only = (run[0] if run is not None and run[1] == v else v, v + 1)
    else:
        task._values_only = None
    task._version = v + 1
    mutated()


def _scalar_weight(value: Any) -> NDArray[np.float64]:
    """A scalar weight, finite and > 0, as a (1,) array (the fast path first)."""
    w = _fast_weights(value)
    if w is None or w.shape != (1,):
        w = _weights(value, "weight")
    if w.shape != (1,):
        raise InvalidInputError(f"weight must be a scalar, got shape {w.shape}")
    return w


class Task(ABC):
    """A task: residual ``e(q; params)`` (target minus current) and its Jacobian ``-de/dq``.

    Subclasses write the residual once, symbolically (:meth:`_expressions`), and say which of
    its numeric values are inputs (:meth:`_parameter_specs`, :meth:`_parameter_values`) and
    how the rows are weighted (:meth:`_raw_weights`). Everything a solver needs is derived
    here: the compiled evaluation (:meth:`bind`), the symbolic residual of an NLP
    (:meth:`symbolic`) and the QP terms (:meth:`qp_objective`, :meth:`qp_function`).

    Attributes:
        gain: Task gain ``K`` [1/s] of the QP objective (default 1); set, it is checked as
            the constructor checks it (a finite number >= 0).
        gain_per_step: The gain as the fraction ``alpha`` in [0, 1] of the error corrected in
            one control step (the Pink / mink / PlaCo convention), or ``None`` (default: use
            ``gain``). Set, a step of period ``dt`` uses ``K = alpha / dt`` (see
            :meth:`gain_at`); ``alpha = 1`` removes the whole error in one step.

    Two conventions of the task gain: optik's ``gain`` is the CLIK gain ``K`` [1/s] (the
    error decays as ``e^(-K t)`` whatever the period), Pink's and mink's ``gain`` is the
    fraction of the error corrected per step (``alpha = K dt``). A Pink user writes
    ``FrameTask(T, gain_per_step=1.0)`` (or ``DiffIK(..., gain_per_step=True)`` to read
    every task's ``gain`` that way).
    """

    _gain: float = 1.0
    _gain_per_step: float | None = None
    _priority: Any = 0

    def __init__(self, *, gain: float = 1.0, gain_per_step: float | None = None) -> None:
        self.gain = gain
        self.gain_per_step = gain_per_step
        self._version = 0  # bumped when the structure (active rows) may have changed

    @property
    def gain(self) -> float:
        """Task gain ``K`` [1/s] (a finite number >= 0)."""
        return self._gain

    @gain.setter
    def gain(self, value: Any) -> None:
        self._gain = check_gain(value)
        mutated()

    @property
    def priority(self) -> Any:
        """The task's priority level in a :class:`~optik.DiffIK` (default 0, the highest).

        An integer >= 0 (checked by the DiffIK); set, the DiffIKs of the task rebuild.
        """
        return self._priority

    @priority.setter
    def priority(self, value: Any) -> None:
        self._priority = value
        mutated()

    @property
    def gain_per_step(self) -> float | None:
        """Fraction of the error corrected per control step (``None``: :attr:`gain` rules)."""
        return self._gain_per_step

    @gain_per_step.setter
    def gain_per_step(self, value: Any) -> None:
        self._gain_per_step = None if value is None else real_number(
            value, "gain_per_step (a fraction of the error per step)", minimum=0.0, maximum=1.0)
        mutated()

    def gain_at(self, dt: float | None, *, per_step: bool = False) -> float:
        """The gain ``K`` [1/s] of a step of period ``dt`` [s].

        :attr:`gain_per_step` ``/ dt`` when it is set, ``gain / dt`` when ``per_step`` (a
        :class:`~optik.DiffIK` made with ``gain_per_step=True`` reads every ``gain`` as a
        fraction per step), else :attr:`gain`.

        Raises:
            InvalidInputError: A per-step gain and no positive ``dt``, or a gain read per
                step that is not a fraction in [0, 1].
        """
        alpha = self._gain_per_step
        if alpha is None and per_step:  # the task's gain read as Pink's fraction per step
            alpha = real_number(self._gain, f"gain of {type(self).__name__} (read per step: "
                                "a fraction of the error, DiffIK(gain_per_step=True))",
                                minimum=0.0, maximum=1.0)
        if alpha is None:
            return self._gain
        if dt is None or not dt > 0:
            raise InvalidInputError(
                f"a gain per step needs the control period: dt must be > 0, got {dt!r} "
                f"(gain_per_step={alpha:g} of {type(self).__name__})")
        return alpha / float(dt)

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def _structure(self, robot: Robot) -> tuple:
        """Hashable key of everything that shapes the expressions (not targets/weights)."""

    @abstractmethod
    def _raw_weights(self, robot: Robot) -> NDArray[np.float64]:
        """(n,) row weights, ``>= 0``, of the full residual; zero rows are dropped."""

    @abstractmethod
    def _parameter_specs(self, robot: Robot) -> list[tuple[str, tuple[int, int]]]:
        """Names and (rows, cols) shapes of the numeric inputs (targets), weights excluded."""

    @abstractmethod
    def _parameter_values(self, robot: Robot) -> list[NDArray[np.float64]]:
        """Current values of the inputs of :meth:`_parameter_specs`, in order."""

    @abstractmethod
    def _expressions(self, robot: Robot, params: list[ca.SX], jacobian: str) -> Expressions:
        """The symbolic residual in ``robot.q_sym`` and ``params`` (see :class:`Expressions`).

        ``J`` is the geometric Jacobian for ``jacobian == "geometric"``; for ``"exact"`` it is
        usually ``None`` (automatic differentiation of ``e``). A task without a distinct
        geometric Jacobian may return ``None`` for both: the two variants then coincide.
        """

    # ------------------------------------------------------------------ structure
    def rows(self, robot: Robot) -> tuple[int, ...]:
        """Indices of the rows of the full residual kept (nonzero weight)."""
        return tuple(int(i) for i in np.flatnonzero(self._raw_weights(robot) > 0))

    def dim(self, robot: Robot) -> int:
        """Number of rows of ``e`` on ``robot`` (rows of zero weight excluded)."""
        return len(self.rows(robot))

    def weight_vector(self, robot: Robot) -> NDArray[np.float64]:
        """(dim,) weights of the kept rows (the ``w`` input of the compiled function)."""
        w = self._raw_weights(robot)
        return np.ascontiguousarray(w[w > 0], dtype=float)

    def _key(self, robot: Robot, what: str, jacobian: str) -> tuple:
        kind = f"{type(self).__module__}.{type(self).__qualname__}"
        return (what, kind, self._structure(robot), self.rows(robot), jacobian)

    def _symbols(self, robot: Robot, sym: Any = ca.SX) -> list:
        return [sym.sym(n, *s) for n, s in self._parameter_specs(robot)]

    def _weighted(self, robot: Robot, params: list[ca.SX], jacobian: str
                  ) -> tuple[Any, Any, dict[str, Any]]:
        """Weighted residual and Jacobian of the kept rows, symbolically, and ``w``."""
        rows = list(self.rows(robot))
        w = ca.SX.sym("w", len(rows))
        ex = self._expressions(robot, params, jacobian)
        e = ex.e[rows] * w
        if ex.J is None:
            J = -ca.jacobian(e, robot.q_sym)
        else:
            J = ca.mtimes(ca.diag(w), ex.J[rows, :])
        return e, J, {"w": w, **ex.extras}

    def _build(self, robot: Robot, key: tuple, jacobian: str) -> ca.Function:
        params = self._symbols(robot)
        e, J, extras = self._weighted(robot, params, jacobian)
        w = extras.pop("w")
        names_in = ["q", *(n for n, _ in self._parameter_specs(robot)), "w"]
        return named_function(
            f"optik_task_{key[0]}", [robot.q_sym, *params, w],
            [ca.densify(e), ca.densify(J), *(ca.densify(x) for x in extras.values())],
            names_in, ["e", "J", *extras], {"cse": True})

    def compiled(self, robot: Robot, *, jacobian: JacobianKind = "exact") -> CompiledFunction:
        """The compiled ``(q, *params, w) -> (e, J, *extras)`` function (cached on the robot).

        Args:
            robot: The robot.
            jacobian: ``"exact"`` or ``"geometric"`` (see the module docs).
        """
        check_jacobian(jacobian)
        key = self._key(robot, "eval", jacobian)
        return robot.cached_function(key, lambda: self._build(robot, key, jacobian))

    # ------------------------------------------------------------------ numeric use
    def bind(self, robot: Robot, *, jacobian: JacobianKind = "exact") -> BoundTask:
        """This task on ``robot``: a :class:`BoundTask` whose ``evaluate(q)`` is one call.

        Args:
            robot: The robot.
            jacobian: ``"exact"`` (``-de/dq``) or ``"geometric"`` (the textbook one).

        Raises:
            InvalidOptionError: Unknown ``jacobian``.
            InvalidInputError: The task does not fit the robot (frame, joint, shapes).
        """
        return BoundTask(self, robot, check_jacobian(jacobian))

    def evaluate(self, robot: Robot, q: ArrayLike, *, jacobian: JacobianKind = "exact"
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Weighted residual ``e_w`` (dim,) and Jacobian ``J_w`` (dim, dof) at ``q`` (dof,).

        A convenience for ``self.bind(robot, jacobian=jacobian).evaluate(q)``.
        """
        return self.bind(robot, jacobian=jacobian).evaluate(q)

    # ------------------------------------------------------------------ NLP
    def symbolic(self, robot: Robot, q: ca.SX | ca.MX) -> tuple[Any, list, list]:
        """The weighted residual as a CasADi expression in ``q``, targets as parameters.

        Args:
            robot: The robot.
            q: (dof, 1) ``SX`` or ``MX`` symbol (or expression) of the joint positions.

        Returns:
            ``(e, params, values)``: ``e`` (dim, 1), the weighted residual ``w * e(q; p)``, of
            the type of ``q``; ``params`` the list of new symbols (same type) it depends on
            besides ``q`` (the task's targets, then the weights ``w``); ``values`` their
            current numeric values (numpy arrays), in the same order. Differentiate ``e``
            freely (``casadi.jacobian``); set the values as NLP parameters.

        Raises:
            ShapeError: ``q`` is not (dof, 1).
        """
        if not isinstance(q, (ca.SX, ca.MX)):
            raise InvalidInputError("q must be a casadi SX or MX (dof, 1) symbol")
        if q.shape != (robot.dof, 1):
            raise ShapeError("q", f"({robot.dof}, 1)", q.shape)
        key = self._key(robot, "residual", "exact")

        def build() -> ca.Function:
            params = self._symbols(robot)
            rows = list(self.rows(robot))
            w = ca.SX.sym("w", len(rows))
            e = self._expressions(robot, params, "exact").e[rows] * w
            return named_function(f"optik_task_{key[0]}", [robot.q_sym, *params, w],
                                  [ca.densify(e)],
                                  ["q", *(n for n, _ in self._parameter_specs(robot)), "w"],
                                  ["e"], {"cse": True})

        f = robot.cached_function(key, build).function
        sym = ca.MX if isinstance(q, ca.MX) else ca.SX
        params = [*self._symbols(robot, sym), sym.sym("w", self.dim(robot))]
        values = [*self._parameter_values(robot), self.weight_vector(robot)]
        # all SX or all MX; CasADi's stubs type each in its own overload, never the union
        args: list[Any] = [q, *params]
        return f.call(args)[0], params, values

    # ------------------------------------------------------------------ QP
    def qp_objective(
        self,
        robot: Robot,
        q: ArrayLike,
        *,
        gain: float | None = None,
        feedforward: ArrayLike | None = None,
        lm_damping: float = 0.0,
        jacobian: JacobianKind = "exact",
        dt: float | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The terms ``(H, c)`` of this task in a QP over the joint velocity ``v`` (dof,).

        The task contributes ``1/2 v^T H v + c^T v`` (plus a constant), the expansion of

        ``1/2 || J v - (x_dot_d + K e) ||^2_W + 1/2 mu ||e_w||^2 ||v||^2``

        with ``W = diag(w**2)`` (the row weights), ``K = gain`` and ``mu = lm_damping``:
        ``H = J_w^T J_w + mu ||e_w||^2 I`` and ``c = -J_w^T (w * x_dot_d + K e_w)``, where
        ``e_w = w * e`` and ``J_w = w * J`` are what :meth:`evaluate` returns. The second
        term is the Levenberg-Marquardt regularization (large far from the target, zero on
        it).

        Args:
            robot: The robot.
            q: (dof,) joint positions.
            gain: ``K`` [1/s] (default: the task's, :meth:`gain_at` ``dt``).
            feedforward: Task velocity ``x_dot_d`` (dim,) in task units per second (the
                unweighted rows kept by the task), or ``None`` for zero.
            lm_damping: ``mu >= 0``.
            jacobian: ``"exact"`` or ``"geometric"``.
            dt: The control period [s] (needed by a :attr:`gain_per_step` only).

        Returns:
            ``H`` (dof, dof), symmetric positive semi-definite, and ``c`` (dof,).
        """
        K = self.gain_at(dt) if gain is None else check_gain(gain)
        mu = check_gain(lm_damping, "lm_damping")
        e, J = self.evaluate(robot, q, jacobian=jacobian)
        target = K * e
        if feedforward is not None:
            target = target + self.weight_vector(robot) * as_array(
                feedforward, (e.shape[0],), "feedforward")
        H = J.T @ J
        if mu > 0:
            H = H + (mu * float(e @ e)) * np.eye(robot.dof)
        return H, -(J.T @ target)

    def qp_function(self, robot: Robot, *, jacobian: JacobianKind = "exact"
                    ) -> CompiledFunction:
        """The symbolic twin of :meth:`qp_objective`, compiled: one call gives ``H`` and ``c``.

        Inputs ``(q, *params, w, x_dot_d (dim,), gain (1,), lm_damping (1,))`` (``params``
        and ``w`` as in :meth:`BoundTask.parameters`); outputs ``H`` (dof, dof), ``c``
        (dof,), ``e`` (dim,) and ``J`` (dim, dof), weighted.
        """
        check_jacobian(jacobian)
        key = self._key(robot, "qp", jacobian)

        def build() -> ca.Function:
            ins, names, (H, c, e, J) = self._qp_expressions(robot, jacobian, "")
            return named_function(f"optik_task_{key[0]}", [robot.q_sym, *ins],
                                  [ca.densify(H), ca.densify(c), ca.densify(e), ca.densify(J)],
                                  ["q", *names], ["H", "c", "e", "J"], {"cse": True})

        return robot.cached_function(key, build, matrix_outputs=("H", "J"))

    def _qp_expressions(self, robot: Robot, jacobian: str, prefix: str
                        ) -> tuple[list, list[str], tuple[Any, Any, Any, Any]]:
        """Symbolic QP terms: inputs after q, their names, and ``(H, c, e_w, J_w)``."""
        params = self._symbols(robot)
        e, J, extras = self._weighted(robot, params, jacobian)
        w = extras["w"]
        xd, K, mu = ca.SX.sym("xdot_d", e.shape[0]), ca.SX.sym("gain"), ca.SX.sym("lm")
        H = ca.mtimes(J.T, J) + mu * ca.dot(e, e) * ca.SX.eye(robot.dof)
        c = -ca.mtimes(J.T, w * xd + K * e)
        names = [*(n for n, _ in self._parameter_specs(robot)), "w", "xdot_d", "gain",
                 "lm_damping"]
        return [*params, w, xd, K, mu], [prefix + n for n in names], (H, c, e, J)


class BoundTask:
    """A task on one robot, with one Jacobian variant: ``evaluate(q)`` is one compiled call.

    The task's current targets and weights are read at each call, so ``task.target = T``
    retargets a bound task without rebuilding anything; a change of which rows are active
    (a weight set to or from 0) picks the function of the new structure from the robot's
    cache.

    Attributes:
        task: The task.
        robot: The robot.
        jacobian: ``"exact"`` or ``"geometric"``.
    """

    def __init__(self, task: Task, robot: Robot, jacobian: str) -> None:
        self.task = task
        self.robot = robot
        self.jacobian = jacobian
        self._dof = robot.dof
        self._refresh()

    def _refresh(self) -> None:
        self._version = self.task._version
        self._fn = self.task.compiled(self.robot, jacobian=self.jacobian)  # type: ignore[arg-type]
        self._w = self.task.weight_vector(self.robot)

    @property
    def function(self) -> CompiledFunction:
        """The compiled ``(q, *params, w) -> (e, J, *extras)`` function."""
        if self._version != self.task._version:
            self._refresh()
        return self._fn

    def dim(self) -> int:
        """Rows of ``e``."""
        if self._version != self.task._version:
            self._refresh()
        return int(self._w.shape[0])

    def parameters(self) -> list[NDArray[np.float64]]:
        """The current numeric inputs after ``q``: the task's targets, then the weights."""
        if self._version != self.task._version:
            self._refresh()
        return [*self.task._parameter_values(self.robot), self._w]

    def evaluate(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Weighted residual ``e_w`` (dim,) and Jacobian ``J_w`` (dim, dof) at ``q`` (dof,).

        Raises:
            ShapeError: ``q`` is not (dof,).
            NonFiniteError: ``q`` has NaN or inf.
        """
        out = self.call(q)
        return out[0], out[1]

    def call(self, q: ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """Every output of the compiled function at ``q``: ``(e, J, *extras)``.

        A frame task's extra output is its current pose ``T`` (4, 4).
        """
        if self._version != self.task._version:
            self._refresh()
        qa = as_configuration(q, self._dof)
        return self._fn(qa, *self.task._parameter_values(self.robot), self._w)

    def call_unchecked(self, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """:meth:`call` without the check of ``q``, for a solver's inner loop.

        ``q`` must be a finite float64 (dof,) array (an iterate the solver made itself).
        """
        if self._version != self.task._version:
            self._refresh()
        return self._fn(q, *self.task._parameter_values(self.robot), self._w)

    def __repr__(self) -> str:
        return f"BoundTask({self.task!r}, robot={self.robot.name!r}, jacobian={self.jacobian!r})"


class StackedObjective:
    """The summed QP terms of several tasks, out of one compiled call.

    ``H = sum_i H_i`` and ``c = sum_i c_i`` with each task's terms as in
    :meth:`Task.qp_objective` (its current targets, weights and gain are read at each call).
    What a QP step needs from its tasks, in one C call (the fast path of the QP method).

    Args:
        robot: The robot.
        tasks: The tasks (at least one).
        jacobian: ``"exact"`` or ``"geometric"``, for every task.

    Attributes:
        tasks: The tasks, in order.
        function: The compiled function ``(q, <per task: *params, w, xdot_d, gain,
            lm_damping>) -> (H, c, e_0, ..., e_{n-1})`` (each ``e_i`` weighted).
    """

    def __init__(self, robot: Robot, tasks: Sequence[Task], *,
                 jacobian: JacobianKind = "exact") -> None:
        self.robot = robot
        self.tasks = list(tasks)
        if not self.tasks or not all(isinstance(t, Task) for t in self.tasks):
            raise InvalidInputError("tasks must be a non-empty sequence of optik.tasks.Task")
        self.jacobian = check_jacobian(jacobian)
        self._dof = robot.dof
        self._refresh()

    def _refresh(self) -> None:
        robot, jac = self.robot, self.jacobian
        self._versions = [t._version for t in self.tasks]
        key = ("stack", tuple(t._key(robot, "qp", jac) for t in self.tasks))

        def build() -> ca.Function:
            ins: list = []
            names: list[str] = []
            H = ca.SX.zeros(robot.dof, robot.dof)
            c = ca.SX.zeros(robot.dof, 1)
            es = []
            for i, t in enumerate(self.tasks):
                xs, ns, (Hi, ci, ei, _) = t._qp_expressions(robot, jac, f"t{i}_")
                ins += xs
                names += ns
                H, c = H + Hi, c + ci
                es.append(ca.densify(ei))
            return named_function(f"optik_task_{key[0]}", [robot.q_sym, *ins],
                                  [ca.densify(H), ca.densify(c), *es],
                                  ["q", *names], ["H", "c", *(f"e{i}" for i in range(len(es)))],
                                  {"cse": True})

        self.function = robot.cached_function(key, build, matrix_outputs=("H",))
        self._w = [t.weight_vector(robot) for t in self.tasks]
        self._zero_ff = [np.zeros(w.shape[0]) for w in self._w]
        # per-task 1-element inputs, refilled at each call (gains are read from the tasks)
        self._gains = [np.ones(1) for _ in self.tasks]
        self._mus = [np.zeros(1) for _ in self.tasks]

    def evaluate(self, q: ArrayLike, *, feedforward: Sequence[ArrayLike | None] | None = None,
                 lm_damping: float | Sequence[float] = 0.0, dt: float | None = None
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], list[NDArray[np.float64]]]:
        """``(H (dof, dof), c (dof,), [e_w of each task])`` at ``q`` (dof,).

        Args:
            q: (dof,) joint positions.
            feedforward: Per task, its ``x_dot_d`` (dim_i,) or ``None`` (default: none).
            lm_damping: Levenberg-Marquardt ``mu >= 0``, one for all or one per task.
            dt: The control period [s] (needed by a task's ``gain_per_step`` only).
        """
        tasks, robot = self.tasks, self.robot
        for t, v in zip(tasks, self._versions, strict=True):
            if t._version != v:
                self._refresh()
                break
        qa = as_configuration(q, self._dof)
        n = len(tasks)
        scalar_mu = np.ndim(lm_damping) == 0
        mu_all = check_gain(lm_damping, "lm_damping") if scalar_mu else 0.0
        if (feedforward is not None and len(feedforward) != n) or (
                not scalar_mu and len(lm_damping) != n):  # type: ignore[arg-type]
            raise InvalidInputError(f"feedforward and lm_damping need one entry per task ({n})")
        args: list = [qa]
        for i, t in enumerate(tasks):
            args += t._parameter_values(robot)
            g, m = self._gains[i], self._mus[i]
            g[0] = t.gain_at(dt)
            m[0] = mu_all if scalar_mu else check_gain(lm_damping[i],  # type: ignore[index]
                                                       "lm_damping")
            f = None if feedforward is None else feedforward[i]
            z = self._zero_ff[i]
            args += (self._w[i], z if f is None else as_array(f, z.shape, "feedforward"), g, m)
        out = self.function(*args)
        return out[0], out[1], list(out[2:])


class _ScalarWeight(Task):
    """A task with one scalar weight on all its rows (settable ``.weight``, stored as ``_w``)."""

    _w: NDArray[np.float64]

    @property
    def weight(self) -> float:
        """The weight of the task's rows (the QP cost is ``1/2 w^2 ||J v - K e||^2``)."""
        return float(self._w[0])

    @weight.setter
    def weight(self, value: float) -> None:
        self._w = _scalar_weight(value)
        _bump_weights(self, True)  # the same rows, always kept (a weight > 0)
