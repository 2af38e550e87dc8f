"""The IK nonlinear program: built once per robot and constraint structure, re-solved.

``minimize_q  ½ (q - q_ref)ᵀ W (q - q_ref)``
``subject to  lbg <= g_i(q, p_i) <= ubg_i``  (the hard constraints of :mod:`optik.constraints`)
``            lower <= q <= upper``           (the joint limits, as simple bounds)

One CasADi ``nlpsol`` is made in the constructor (the kinematics inlined as ``SX``, so the
solver's derivative functions are plain expression graphs); the functions the plugin evaluates
(objective, constraints, their Jacobian, the Hessian of the Lagrangian) are generated as C and
compiled into a library cached on disk (the key is a hash of the code), which ``nlpsol`` then
loads. :meth:`NLPProblem.solve` only passes numbers: the start, ``q_ref`` and the constraints'
parameters ``p`` and bounds. Targets are re-solved by passing constraints of the same structure
(see :meth:`optik.constraints.Constraint.structure`).

Elastic rows (default with ``sqpmethod``): with joint limits as bounds, the linearised
constraints of a far start are often inconsistent, and a QP solver then returns a meaningless
step (measured: 7 % success on Panda poses instead of ~50 %). Each row ``i`` gets two slacks
``s+_i, s-_i >= 0``, ``lbg <= g(q) + s+ - s- <= ubg``, with ``penalty * sum(s+ + s-)`` in the
objective: an exact l1 penalty (``s = 0`` at a solution when the penalty exceeds the
multipliers), and every subproblem is feasible. A run that ends with a nonzero slack has not
met the constraints, and :meth:`NLPProblem.check` says so.

The slacks also carry a curvature: they cost ``penalty * sum(s + SLACK_CURVATURE / 2 * s^2)``
(over ``s+`` and ``s-``). That leaves the penalty exact (the quadratic's gradient is zero at
``s = 0``: a slack is still zero wherever the multiplier is below the penalty), but without
it the slacks are linear in every QP (their Hessian block is ``convexify``'s 1e-7 margin),
an almost-LP that qrqp solves badly: it returned steps that leave the slacks' bounds (a
slack of -1.2 for a QP whose answer is 0, reported as a success), so that from a start *at*
a solution sqpmethod walked away and hit its iteration limit, and from random starts it
stopped more often with a slack left. The curvature scales with the penalty, so that the
slack block of every QP has the same shape at every penalty of the continuation (a fixed
curvature of 100 met the penalty's 1e4 with the same wrong QP answers). Measured
(``benchmarks/nlp.py``'s Panda targets, one start, the default continuation): pose
189-190 -> 205-208 of 400 (two seeds), box 2 cm + 5 deg 172 -> 179 of 300.

Success is decided outside the solver: :meth:`NLPProblem.check` recomputes every constraint's
:meth:`~optik.constraints.Constraint.violation` from :meth:`optik.Robot.fk` and the joint limits.

The penalty is a parameter of the program (``solve(..., penalty=...)``): ``method="nlp"``
raises it from where an elastic run stopped with a slack left, without a rebuild. Soft tasks
(:class:`optik.tasks.Task`, ``tasks=``), a joint-centering and a manipulability term
(``centering=``, ``manipulability=``) extend the objective; the tasks' targets and weights
are parameters too (``update(tasks=...)``).

The building block of ``method="nlp"`` (:mod:`optik.solvers.nlp`), usable directly.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import math
import numbers
import os
import re
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_configuration
from ..build import BuildError, CompiledFunction, build, compile_functions, compiler, named_function
from ..constraints import Constraint, PoseEquality, PositionBox
from ..exceptions import InvalidInputError, InvalidOptionError, SolverNotFoundError
from ..robot import Robot
from ..tasks import Task
from .nlp_sqp import OPTIONS as SQP_OPTIONS
from .nlp_sqp import SQPMETHOD_NAMES, CompiledSQP
from .nlp_sqp import check_options as check_sqp_options
from .options import renamed, warn_deprecated

__all__ = ["NLP_PLUGINS", "NLPProblem", "check_option_values", "check_plugin_options",
           "default_plugin_options"]

#: The nlpsol plugins optik knows defaults for (``NLP_SOLVERS``: the deprecated name), and
#: ``"sqp"``: ``sqpmethod``'s loop compiled into one C call with DAQP
#: (:mod:`optik.solvers.nlp_sqp`).
NLP_PLUGINS = ("sqpmethod", "ipopt", "sqp")
#: QP plugins of the casadi wheel usable by ``sqpmethod`` (option ``qpsol``).
QP_SOLVERS = ("qrqp", "qpoases", "osqp", "proxqp", "daqp")
#: The QP plugin of ``sqpmethod`` by default (chosen by measurement: see :mod:`optik.solvers.nlp`).
DEFAULT_QPSOL = "qrqp"

FloatArray = NDArray[np.float64]

# Quiet, non-raising options of the QP plugins (sqpmethod's "qpsol_options").
_QP_DEFAULTS: dict[str, dict[str, Any]] = {
    "qrqp": {"print_iter": False, "print_header": False, "error_on_fail": False},
    "qpoases": {"printLevel": "none", "error_on_fail": False},
    "daqp": {"error_on_fail": False},
    "osqp": {"verbose": False, "error_on_fail": False},
    "proxqp": {"error_on_fail": False},
}


def default_plugin_options(plugin: str) -> dict[str, Any]:
    """The options optik passes to ``casadi.nlpsol`` for ``plugin`` (quiet, tight).

    ``sqpmethod``: exact Hessian made positive definite by eigenvalue reflection, the QP
    solved by :data:`DEFAULT_QPSOL` (qrqp); ``ipopt``: silent, ``tol`` 1e-10, the bounds
    kept exactly (``bound_relax_factor`` 0).

    Raises:
        SolverNotFoundError: ``plugin`` is not in :data:`NLP_PLUGINS`.
    """
    if plugin == "sqpmethod":
        return {
            "qpsol": DEFAULT_QPSOL,
            "qpsol_options": dict(_QP_DEFAULTS[DEFAULT_QPSOL]),
            "hessian_approximation": "exact",
            "convexify_strategy": "eigen-reflect",
            "max_iter": 50,
            "tol_pr": 1e-10,
            "tol_du": 1e-10,
            "min_step_size": 1e-12,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
        }
    if plugin == "sqp":
        return dict(SQP_OPTIONS)
    if plugin == "ipopt":
        return {
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10, "max_iter": 200,
                      "bound_relax_factor": 0.0,
                      "acceptable_tol": 1e-8},
        }
    raise SolverNotFoundError(plugin, NLP_PLUGINS, "nlpsol plugins with defaults in optik")


_RENAMED = {"NLP_SOLVERS": "NLP_PLUGINS", "default_solver_options": "default_plugin_options"}


def __getattr__(name: str) -> Any:
    """The deprecated module names (:data:`_RENAMED`), with a warning."""
    if name in _RENAMED:
        warn_deprecated(f"optik.solvers.nlp_problem.{name} is deprecated; use "
                        f"{_RENAMED[name]}")
        return globals()[_RENAMED[name]]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@contextlib.contextmanager
def _quiet_stdout(active: bool) -> Iterator[None]:
    """Silence the C-level standard output (qpOASES prints its licence banner when made)."""
    if not active:
        yield
        return
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real file behind sys.stdout
        fd = 1
    saved = os.dup(fd)
    try:
        # CasADi sends its plugins' text through Python's sys.stdout (a capture such as
        # pytest's, a notebook's), C's printf goes to the descriptor: both are silenced
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                sys.stdout.flush()
                os.dup2(saved, fd)
    finally:
        os.close(saved)


#: Compiler flags of the program's library: -O1 compiles 2-3x faster than -O2 for these
#: long straight-line functions (10 keep-out constraints of 3 points: 3.9 s instead of
#: 10.2 s), and -ffp-contract=off (the build layer's) keeps the answers those of the VM.
_NLP_FLAGS = ("-O1",)
#: The largest program (instructions of its functions) compiled by default: 15,000 (10
#: keep-out constraints of 3 points) compile in ~4 s; beyond ~16,000 the build layer writes the
#: largest functions as instruction tapes (optik.build._tape), so that the 170,000 of a
#: 100-joint arm's program compile in ~3 s of CPU (as straight-line code: 80 s).
_COMPILE_MAX = 2_000_000
#: The background compile threads started (see _finish_compiles).
_BACKGROUND: list[threading.Thread] = []
_ABANDONED = [False]


def abandon_background_compiles() -> None:
    """Let the process end without waiting for the NLP libraries still compiling.

    For an interrupted program (the command line's Ctrl-C): by default a process waits at
    exit for them, so that the next one finds them in the cache.
    """
    _ABANDONED[0] = True


@atexit.register
def _finish_compiles() -> None:
    """At exit: wait for the background compiles (unless abandoned; Ctrl-C stops the wait)."""
    for thread in list(_BACKGROUND):
        if _ABANDONED[0]:
            return
        thread.join()
#: A program of at most this many instructions whose library is in the disk cache already
#: (built by an earlier process) is generated and loaded in the constructor (the Panda's
#: pose program, 10,900: ~0.3 s of CPU) instead of in the background: its solves then all
#: run the same compiled program. A larger one still loads in the background (its code
#: generation alone would hold up a solve with a budget).
_SYNC_MAX = 20_000
#: The largest weight of the objective's W (1/2 d^T W d must stay finite).
_MAX_WEIGHT = 1e100
#: Curvature of the elastic slacks relative to the penalty: the slacks cost
#: ``penalty * sum(s + SLACK_CURVATURE / 2 * s^2)`` (see the module docstring) [1/m, 1/rad].
SLACK_CURVATURE = 1.0
#: Weight of the user constraints' elastic slacks relative to the target's rows: where the
#: constraints keep the target out of reach, the run ends on the constraints, short of the
#: target (a target slack ``s`` costs ``1 + SLACK_CURVATURE * s`` at the margin: below this
#: weight for any miss under 9 m or rad, so the constraints' slacks stay exactly zero).
CONSTRAINT_PRIORITY = 10.0


class _Deadline(ca.Callback):
    """An ``iteration_callback`` that stops the plugin once ``deadline`` has passed."""

    def __init__(self) -> None:
        ca.Callback.__init__(self)
        self.deadline: float | None = None
        self.construct("optik_nlp_deadline", {})

    def get_n_in(self) -> int:
        return int(ca.nlpsol_n_out())

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return str(ca.nlpsol_out(i))

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity(0, 0)  # nothing is read: no copies

    def eval(self, arg: Any) -> list[int]:
        d = self.deadline
        return [1 if d is not None and time.perf_counter() > d else 0]


#: CasADi option types and what a Python value of each must be.
_OPTION_TYPES: dict[str, tuple[str, Any]] = {
    "OT_BOOL": ("True or False", lambda v: isinstance(v, bool | np.bool_)),
    "OT_INT": ("an integer", lambda v: isinstance(v, numbers.Integral)
               and not isinstance(v, bool | np.bool_) and -2**63 <= int(v) < 2**63),
    "OT_DOUBLE": ("a number (not NaN)", lambda v: isinstance(v, numbers.Real)
                  and not isinstance(v, bool | np.bool_) and not math.isnan(float(v))),
    "OT_STRING": ("a string", lambda v: isinstance(v, str)),
    "OT_DICT": ("a dict with string keys", lambda v: isinstance(v, Mapping)
                and all(isinstance(k, str) for k in v)),
    "OT_FUNCTION": ("a casadi.Function", lambda v: isinstance(v, ca.Function)),
    "OT_STRINGVECTOR": ("a list of strings", lambda v: isinstance(v, list | tuple)
                        and all(isinstance(x, str) for x in v)),
}


def _leaf_ok(v: Any) -> bool:
    """A value CasADi can take: bool, number, string, Function, list or dict of those."""
    return _bad_value(v, "") is None


def _bad_value(v: Any, path: str) -> tuple[str, Any] | None:
    """The path and value of the first part of ``v`` CasADi cannot take, or ``None``."""
    if isinstance(v, bool | np.bool_ | str | ca.Function):
        return None
    if isinstance(v, numbers.Real):
        return (path, v) if isinstance(v, float | np.floating) and math.isnan(float(v)) \
            else None
    if isinstance(v, list | tuple):
        for i, x in enumerate(v):
            bad = _bad_value(x, f"{path}[{i}]")
            if bad is not None:
                return bad
        return None
    if isinstance(v, Mapping):
        for k, x in v.items():
            if not isinstance(k, str):
                return (f"{path}[{k!r}]", k)
            bad = _bad_value(x, f"{path}[{k!r}]")
            if bad is not None:
                return bad
        return None
    return path, v


def check_option_values(options: Any, name: str = "plugin_options") -> dict[str, Any] | None:
    """``options`` checked as casadi options: ``None``, or a dict (returned as a dict).

    Every value must be one CasADi can take: a bool, a number (not NaN), a string, a
    ``casadi.Function``, or a list or dict of those (string keys).

    Raises:
        InvalidOptionError: Another value (a set, an array, NaN, ...), named by its path.
    """
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise InvalidOptionError(f"option {name} must be a dict or None, got "
                                 f"{type(options).__name__}", option=name)
    bad = _bad_value(options, name)
    if bad is not None:
        path, value = bad
        raise InvalidOptionError(
            f"plugin option {path} must be a bool, a number (not NaN), a string, a "
            f"casadi.Function, or a list or dict of those (string keys), got "
            f"{type(value).__name__} {value!r:.60}", option=path)
    return dict(options)


def check_plugin_options(plugin: str, options: Mapping[str, Any]) -> None:
    """Check ``plugin_options`` against CasADi's own list of options of ``plugin``.

    Every name must be an option of the plugin (``casadi.nlpsol_option_type``), every value
    of its type; ``qpsol_options`` are checked against the QP plugin's options. What only the
    plugin itself knows (IPOPT's own options, inside ``"ipopt"``) is checked when the program
    is made, and a refusal is reported the same way.

    Raises:
        InvalidOptionError: The first bad option, named by its path (e.g.
            ``plugin_options['ipopt']['bogus_opt']``), with what is valid.
    """
    check_option_values(options)
    if plugin == "sqp":
        check_sqp_options(options)
        return
    _check_names(options, "plugin_options", f"nlpsol plugin {plugin!r}",
                 lambda k: ca.nlpsol_option_type(plugin, k), ca.nlpsol_options(plugin))
    qpsol = options.get("qpsol", DEFAULT_QPSOL if plugin == "sqpmethod" else None)
    sub = options.get("qpsol_options")
    if isinstance(sub, Mapping) and isinstance(qpsol, str) and qpsol in QP_SOLVERS:
        _check_names(sub, "plugin_options['qpsol_options']", f"QP plugin {qpsol!r}",
                     lambda k: ca.conic_option_type(qpsol, k), ca.conic_options(qpsol))


def _check_names(options: Mapping[str, Any], where: str, owner: str,
                 kind_of: Any, own: Any) -> None:
    """Every name of ``options`` an option of ``owner`` (``kind_of(name)``: its type)."""
    for key, value in options.items():
        path = f"{where}[{key!r}]"
        try:
            kind = str(kind_of(key))
        except RuntimeError:
            names = list(own)
            raise InvalidOptionError(
                f"plugin option {path} is not an option of the {owner} (its own: "
                f"{', '.join(names)}; and casadi's common options)", option=path,
                valid=names) from None
        what, ok = _OPTION_TYPES.get(kind, ("a value casadi takes", _leaf_ok))
        if not ok(value):
            raise InvalidOptionError(f"plugin option {path} must be {what} ({kind}), got "
                                     f"{value!r:.60}", option=path)


_PROBE: dict[str, Any] = {}


def _last_line(exc: BaseException) -> str:
    """CasADi's reason: the last line of its message, without the source location."""
    line = next((ln.strip() for ln in reversed(str(exc).splitlines()) if ln.strip()),
                "refused")
    return re.sub(r"^\S*\.[ch]pp:\d+:\s*", "", line)


def _refused(plugin: str, options: Mapping[str, Any], exc: RuntimeError
             ) -> InvalidOptionError:
    """The option ``casadi.nlpsol`` refused, found by trying each alone on a tiny program."""
    reason = _last_line(exc)
    if not _PROBE:
        x = ca.SX.sym("x")
        _PROBE.update(x=x, f=x * x, g=x)
    base = default_plugin_options(plugin)
    candidates: list[tuple[str, dict[str, Any]]] = []
    if not any(k.startswith("jit") or k == "compiler" for k in options):  # nothing compiled
        for key, value in options.items():
            if isinstance(value, Mapping) and (key == "ipopt"
                                               or isinstance(base.get(key), dict)):
                candidates += [(f"plugin_options[{key!r}][{k!r}]", {key: {k: v}})
                               for k, v in value.items()]
            else:
                candidates.append((f"plugin_options[{key!r}]", {key: value}))
    for path, one in candidates:
        try:
            with _quiet_stdout(True):
                ca.nlpsol("optik_probe", plugin, dict(_PROBE), _merge(base, one))
        except RuntimeError as sub:
            why = _last_line(sub)
            return InvalidOptionError(f"plugin option {path} is refused by {plugin!r}: {why}",
                                      option=path)
    return InvalidOptionError(f"the nlpsol plugin {plugin!r} refused plugin_options: {reason}",
                              option="plugin_options")


def _merge(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


class _RowProgram(NamedTuple):
    """``sqpmethod``'s program with its minimum-distance row in C (``NLPProblem._row_program``)."""

    nlp: dict[str, Any]
    jac_fg: ca.Function
    hess_lag: ca.Function | None
    hook: Any
    library: Any


class _CheckedPose(PoseEquality):
    """A :class:`~optik.constraints.PoseEquality` of a target its caller has checked.

    The same constraint (structure, rows, violation) without the check of ``T`` as a rigid
    transform (``optik.solve`` has checked the target: :func:`~optik.tasks.make_task`); its
    last row is set to ``[0, 0, 0, 1]`` as the check would.
    """

    def __init__(self, T: FloatArray, frame: str | None = None) -> None:
        M = np.array(T, dtype=float)
        M[3] = (0.0, 0.0, 0.0, 1.0)
        self.T = M
        self.frame = frame


class NLPProblem:
    """IK as one CasADi nonlinear program, built once and solved many times.

    Args:
        robot: The robot.
        constraints: Hard constraints (:class:`~optik.constraints.Constraint`), possibly none.
        target: Optional target of ``frame``, added as a hard constraint: a (4, 4) pose
            (:class:`~optik.constraints.PoseEquality`) or a (3,) position [m] (a
            :class:`~optik.constraints.PositionBox` with equal corners).
        frame: Frame of ``target`` (default: the robot's tip).
        W: Weights of the objective: (dof,) diagonal or (dof, dof) symmetric positive
            semidefinite (default: identity) [1/rad²].
        plugin: The nlpsol plugin, ``"sqpmethod"`` (default) or ``"ipopt"`` (see
            :data:`NLP_PLUGINS`).
        plugin_options: Options merged over :func:`default_plugin_options` (nested dicts
            merge), passed to ``casadi.nlpsol``; e.g. ``{"qpsol": "daqp"}`` or
            ``{"jit": True, "compiler": "shell"}``.
        solver, solver_options: Deprecated names of ``plugin`` and ``plugin_options``.
        elastic: l1-elastic constraint rows (see the module docstring); default: on for
            ``sqpmethod``, off for ``ipopt``.
        penalty: Weight of the l1 penalty of the elastic slacks (> 0).
        codegen: ``True``: generate the program's functions as C and compile them (cached
            on disk) before the constructor returns; ``None`` (default): the same in a
            background thread when the robot compiles its kinematics, a C compiler is found
            and the program is small enough to compile in seconds (see
            :attr:`compile_note`) -- the program solves on CasADi's virtual machine until
            the library is ready (the next solve after that uses it; :meth:`wait_compiled`
            waits), so that building never holds up a solve; ``False``: the virtual
            machine only. The answers are the same on both (bit for bit).
        tasks: Soft tasks (:class:`optik.tasks.Task`): ``1/2 ||e_w(q)||^2`` of each weighted
            residual is added to the objective, its targets and weights as parameters.
        centering: Weight (>= 0) of ``1/2 sum ((q_i - mid_i) / range_i)^2`` over the joints
            with finite limits [1].
        manipulability: Weight (>= 0) of ``-det(J Jᵀ)`` (``det(Jᵀ J)`` when J has more rows
            than columns), J the world Jacobian (6, dof) of ``manipulability_frame``.
        manipulability_frame: Frame of that Jacobian (default: the robot's tip).
        stoppable: Check a deadline (``solve(..., deadline=...)``) after every iteration of
            the plugin, through an ``iteration_callback`` (~50 us per iteration; without
            it a deadline is only checked between solves).
        load_cached: With ``codegen=None``, a library of this structure that is in the disk
            cache already (and small, :data:`_SYNC_MAX`) is loaded by the constructor
            (~0.3 s; every solve then runs it); ``False``: in the background like a new
            one (a caller with a time budget: ``method="nlp"`` with a ``timeout``).

    Attributes:
        robot: The robot.
        constraints: The constraints (the target's first, when given).
        plugin: The nlpsol plugin (``solver``: its deprecated name).
        nlpsol: The ``casadi.Function`` made by ``nlpsol``.
        n_g: Number of constraint rows.
        n_p: Length of the parameter vector ``[q_ref, p_1, ..., p_m, task values, penalty]``.
        builds: How many times the program was built (1: the constructor).
        evaluation: How the program's functions are evaluated now: ``"c"`` (generated,
            compiled) or ``"casadi"`` (CasADi's virtual machine, also while the library
            compiles in the background); ``backend``: its deprecated name.
        compile_note: Why the program is not compiled (``""``: it is, or its library is
            still compiling): no compiler, too large to compile cheaply, a failed build.
        elastic: Whether the rows are elastic.
        companions: Programs of the same structure for another plugin, kept with this one
            by their user (``method="nlp"`` keeps its rescue's ``sqpmethod`` program here).

    Example:
        >>> import numpy as np, optik
        >>> from optik.constraints import KeepOut
        >>> robot = optik.robots.load("panda")
        >>> T = robot.fk(np.full(7, 0.3) - [0, 0, 0, 2.0, 0, -1.5, 0])
        >>> prob = NLPProblem(robot, [KeepOut([0.6, 0.0, 0.8], 0.1, points=[("link4", (0, 0, 0))])],
        ...                   target=T)
        >>> q, stats = prob.solve(np.full(7, 0.2) - [0, 0, 0, 2.0, 0, -1.5, 0])
        >>> bool(stats["violation"] < 1e-9 and stats["within_limits"])
        True
        >>> T2 = robot.fk(np.full(7, 0.25) - [0, 0, 0, 2.0, 0, -1.5, 0])
        >>> q2, _ = prob.solve(q, target=T2)  # same program, new target
        >>> prob.builds
        1
    """

    def __init__(
        self,
        robot: Robot,
        constraints: Sequence[Constraint] = (),
        *,
        target: ArrayLike | None = None,
        frame: str | None = None,
        W: ArrayLike | None = None,
        plugin: str | None = None,
        plugin_options: Mapping[str, Any] | None = None,
        elastic: bool | None = None,
        penalty: float = 100.0,
        codegen: bool | None = None,
        tasks: Sequence[Task] = (),
        centering: float = 0.0,
        manipulability: float = 0.0,
        manipulability_frame: str | None = None,
        stoppable: bool = False,
        solver: str | None = None,
        solver_options: Mapping[str, Any] | None = None,
        load_cached: bool = True,
    ) -> None:
        plugin = renamed(plugin, solver, new_name="plugin", old_name="solver",
                         default="sqpmethod", where="NLPProblem")
        plugin_options = renamed(plugin_options, solver_options, new_name="plugin_options",
                                 old_name="solver_options", default=None, where="NLPProblem")
        self.robot = robot
        cons = list(constraints)
        for i, c in enumerate(cons):
            if not isinstance(c, Constraint):
                raise InvalidInputError(
                    f"constraints[{i}] must be an optik.constraints.Constraint, got {c!r}")
        if target is not None:
            cons.insert(0, self._target_constraint(target, frame))
        self._has_target = target is not None
        self.constraints = cons
        if not isinstance(plugin, str) or plugin not in NLP_PLUGINS:
            raise SolverNotFoundError(str(plugin), NLP_PLUGINS,
                                      "nlpsol plugins with defaults in optik")
        self.plugin = plugin
        opts = default_plugin_options(plugin)
        if plugin == "sqp" and plugin_options is not None:
            if not isinstance(plugin_options, Mapping):
                raise InvalidOptionError("plugin_options must be a dict",
                                         option="plugin_options")
            opts = check_sqp_options(plugin_options)
        elif plugin_options is not None:
            if not isinstance(plugin_options, Mapping):
                raise InvalidOptionError("plugin_options must be a dict",
                                         option="plugin_options")
            check_plugin_options(plugin, plugin_options)
            # the default QP plugin's own options do not apply to another one
            if plugin_options.get("qpsol", DEFAULT_QPSOL) != DEFAULT_QPSOL:
                opts["qpsol_options"] = dict(_QP_DEFAULTS.get(plugin_options["qpsol"], {}))
            opts = _merge(opts, plugin_options)
        if plugin == "sqpmethod" and opts.get("qpsol") not in QP_SOLVERS:
            raise InvalidOptionError(
                f"unknown qpsol {opts.get('qpsol')!r}; valid: {list(QP_SOLVERS)}",
                option="qpsol", valid=QP_SOLVERS)
        self.options = opts
        self.elastic = (plugin in ("sqpmethod", "sqp")) if elastic is None else bool(elastic)
        self.penalty = float(as_array(penalty, (), "penalty"))
        if self.penalty <= 0:
            raise InvalidInputError(f"penalty must be > 0, got {self.penalty}")
        self._codegen = codegen
        self._load_cached = bool(load_cached)
        self.tasks = list(tasks)
        for i, t in enumerate(self.tasks):
            if not isinstance(t, Task):
                raise InvalidInputError(f"tasks[{i}] must be an optik.tasks.Task, got {t!r:.60}")
        self.centering = float(as_array(centering, (), "centering"))
        self.manipulability = float(as_array(manipulability, (), "manipulability"))
        if self.centering < 0 or self.manipulability < 0:
            raise InvalidInputError("centering and manipulability weights must be >= 0, got "
                                    f"{self.centering} and {self.manipulability}")
        self.manipulability_frame = manipulability_frame
        self._lock = threading.Lock()
        self._compiled = threading.Event()  # set once no compiled program is on its way
        self._thread: threading.Thread | None = None  # the background compile, if any
        # compiled, not yet used: the library path (or the sqp plugin's loop) and the rows
        self._library: tuple[Any, CompiledFunction] | None = None
        self._sqp: CompiledSQP | None = None  # the sqp plugin's compiled loop, once used
        self._sqp_opts = np.array(list(opts.values()), dtype=float) if plugin == "sqp" \
            else np.zeros(0)
        self._deadline: float | None = None
        self.companions: dict[Any, NLPProblem] = {}
        self.compile_note = ""
        #: Why the minimum-distance row is not evaluated in C by the compiled loop ("": it
        #: is, or there is none; see nlp_collision.CompiledRow).
        self.c_row_note = ""
        self._nlp_c_row: dict[str, Any] | None = None
        self._c_row = (0, 0)
        self._row: Any = None  # the CompiledRow of the compiled program in use, if any
        # a user's own iteration callback stays; else the budget is checked per iteration
        self._stopper: _Deadline | None = None
        if stoppable and "iteration_callback" not in self.options:
            self._stopper = _Deadline()
        n = robot.dof
        self._W = self._weights(W, n)
        self.builds = 0
        self._build()

    @property
    def solver(self) -> str:
        """Deprecated name of :attr:`plugin`."""
        warn_deprecated("NLPProblem.solver is deprecated; use NLPProblem.plugin")
        return self.plugin

    @property
    def backend(self) -> str:
        """Deprecated name of :attr:`evaluation`."""
        warn_deprecated("NLPProblem.backend is deprecated; use NLPProblem.evaluation")
        return self.evaluation

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _target_constraint(target: ArrayLike, frame: str | None, checked: bool = False
                           ) -> Constraint:
        t = np.asarray(target, dtype=float)
        if t.shape == (4, 4):
            return _CheckedPose(t, frame) if checked else PoseEquality(t, frame)
        if t.shape == (3,):
            p = as_array(t, (3,), "target")
            return PositionBox(p, p, frame)
        raise InvalidInputError(f"target must be a (4, 4) pose or a (3,) position, got "
                                f"shape {t.shape}")

    @staticmethod
    def _same_target(old: Constraint, target: ArrayLike) -> bool:
        """Whether ``target`` is the one ``old`` holds (a continuation, a restart): kept."""
        t = np.asarray(target)
        if t.dtype != np.float64:
            return False
        if t.shape == (4, 4) and isinstance(old, PoseEquality):
            return bool(np.array_equal(t, old.T))
        if t.shape == (3,) and isinstance(old, PositionBox):
            return bool(np.array_equal(t, old.lower) and np.array_equal(t, old.upper))
        return False

    @staticmethod
    def _weights(W: ArrayLike | None, n: int) -> FloatArray:
        if W is None:
            return np.eye(n)
        w = np.asarray(W, dtype=float)
        if w.shape == (n,):
            w = np.diag(as_array(w, (n,), "W"))
        else:
            w = as_array(w, (n, n), "W")
        if np.abs(w).max(initial=0.0) > _MAX_WEIGHT:
            raise InvalidInputError(f"W must hold weights within +-{_MAX_WEIGHT:g} (the "
                                    f"objective 1/2 d^T W d must stay finite), got "
                                    f"{np.abs(w).max():g}")
        if not np.allclose(w, w.T) or np.linalg.eigvalsh(0.5 * (w + w.T)).min() < -1e-12:
            raise InvalidInputError("W must be symmetric positive semidefinite")
        return 0.5 * (w + w.T)

    def _build(self) -> None:
        robot = self.robot
        n = robot.dof
        q = ca.SX.sym("q", n)
        q_ref = ca.SX.sym("q_ref", n)
        ps, gs, self._slices = [q_ref], [], []
        k = 0
        offsets = []  # where each constraint's parameters start in P
        for c in self.constraints:
            p = ca.SX.sym(f"p{len(ps)}", c.n_params)
            e = c.expression(robot, q, p)
            offsets.append(sum(int(v.numel()) for v in ps))
            ps.append(p)
            gs.append(e.g)
            self._slices.append((k, k + e.g.numel()))
            k += e.g.numel()
        d = q - q_ref
        f = 0.5 * ca.dot(d, ca.mtimes(ca.DM(self._W), d)) + self._secondary(q, ps)
        rho = ca.SX.sym("rho")  # the l1 penalty: a parameter (raised by a continuation)
        ps.append(rho)
        P = ca.vertcat(*ps)
        G = ca.vertcat(*gs) if gs else ca.SX(0, 1)
        # the compiled loop's program when a row is evaluated in C (the minimum-distance
        # row, nlp_collision.CompiledRow): that row's value left out of the generated code
        crow = self._c_row_index()
        G0 = None
        if crow is not None:
            gs0 = list(gs)
            gs0[crow] = ca.SX.zeros(gs[crow].shape)
            G0 = ca.vertcat(*gs0)
            self._c_row = (crow, offsets[crow])
        # one graph for the objective and the rows: the frames' kinematics that many
        # constraints and terms repeat is evaluated once (and so are its derivatives)
        f_plain = f
        f, G = ca.cse([f, G])
        self.n_g, self.n_p = int(G.numel()), int(P.numel())
        self._structure = tuple(c.structure() for c in self.constraints)
        # the rows alone (to start the elastic slacks): on the VM, compiled with the program
        self._g = CompiledFunction(named_function("optik_nlp_g", [q, P], [G]),
                                   compile=False)
        x, f, G = self._elastic(q, rho, f, G)
        self._hess_lag = self._hessian(x, P, f, G)
        self._jac_fg = self._jacobian(x, P, f, G)
        if G0 is not None:
            x0, f0, G0 = self._elastic(q, rho, *ca.cse([f_plain, G0]))
            self._nlp_c_row = {"x": x0, "p": P, "f": f0, "g": G0,
                               "hess_lag": self._hessian(x0, P, f0, G0),
                               "jac_fg": self._jacobian(x0, P, f0, G0)}
        self._make_solver({"x": x, "p": P, "f": f, "g": G})
        nx = int(x.numel())
        self._lbx = np.concatenate([robot.lower, np.zeros(nx - n)])
        self._ubx = np.concatenate([robot.upper, np.full(nx - n, math.inf)])
        self._values(self.constraints)
        self.builds += 1

    def _elastic(self, q: ca.SX, rho: ca.SX, f: ca.SX, G: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """The decision variables, the objective and the rows with the elastic slacks."""
        if not (self.elastic and self.n_g):
            return q, f, G
        # l1 elastic rows: g(q) + s+ - s- within the bounds, s+- >= 0, penalty * sum(s):
        # every linearised subproblem is feasible, and s = 0 at a solution once the
        # penalty exceeds the multipliers (an exact penalty).
        sp, sn = ca.SX.sym("s_plus", self.n_g), ca.SX.sym("s_minus", self.n_g)
        x = ca.vertcat(q, sp, sn)
        # plus a curvature: the slacks' QP block well-conditioned (the penalty stays exact)
        # with a target, the user's constraints weigh CONSTRAINT_PRIORITY times its rows:
        # a target the constraints keep out of reach is missed, the constraints are not
        # (with the curvature, equal weights would split the gap between the two)
        w = np.ones(self.n_g)
        if self._has_target:
            w[self._slices[0][1]:] = CONSTRAINT_PRIORITY
        wd = ca.DM(w)
        f = f + rho * (ca.dot(wd, sp + sn) + (0.5 * SLACK_CURVATURE) * (
            ca.dot(wd, sp * sp + sn * sn)))
        return x, f, G + sp - sn

    def _c_row_index(self) -> int | None:
        """The constraint the compiled loop evaluates in C, or ``None``.

        With ``plugin="sqp"`` or ``"sqpmethod"`` and
        :data:`optik.solvers.nlp_collision.COMPILED_ROW`: the one constraint of one row that
        has a ``compiled_row`` (the minimum-distance row); none when there are several.
        """
        from . import nlp_collision

        if self.plugin not in ("sqp", "sqpmethod") or not nlp_collision.COMPILED_ROW:
            return None
        found = [i for i, c in enumerate(self.constraints)
                 if callable(getattr(c, "compiled_row", None))]
        if len(found) != 1:
            return None
        a, b = self._slices[found[0]]
        return found[0] if b - a == 1 else None

    def _row_hook(self) -> Any:
        """The compiled row's hook of the one constraint that has a ``compiled_row``."""
        i, par = self._c_row
        row_fn = self.constraints[i].compiled_row  # type: ignore[attr-defined]
        return row_fn(self.robot, row=self._slices[i][0], par=par, ng=self.n_g)

    def _compiled_sqp(self) -> CompiledSQP:
        """The sqp plugin's compiled loop: with the row in C where there is one, else plain.

        Raises:
            BuildError: The loop does not compile.
        """
        nlp = self._nlp
        assert nlp is not None
        c_row = getattr(self, "_nlp_c_row", None)
        if c_row is not None:
            try:
                hook = self._row_hook()
                return CompiledSQP(c_row["x"], c_row["p"], c_row["f"], c_row["g"],
                                   hess_lag=c_row["hess_lag"], jac_fg=c_row["jac_fg"],
                                   flags=_NLP_FLAGS, external=hook)
            except BuildError as exc:  # the symbolic row, compiled
                self.c_row_note = f"the row in C did not build: {_last_line(exc)}"
        return CompiledSQP(nlp["x"], nlp["p"], nlp["f"], nlp["g"], hess_lag=self._hess_lag,
                           jac_fg=self._jac_fg, flags=_NLP_FLAGS)

    def _row_program(self) -> _RowProgram | None:
        """``sqpmethod``'s program with the minimum-distance row in C, or ``None``.

        The functions of the program without that row's value (``(x, p) -> (f, g)``, the
        derivatives, the Hessian of the Lagrangian) are generated into one library with
        ``nlp_collision.c``, which adds the row; ``sqpmethod`` then runs an ``MX`` program
        calling them (``casadi.external``), the derivatives as its ``jac_fg`` and
        ``hess_lag``. ``None`` (the symbolic row compiled as before) when there is no such
        row or it does not build (``c_row_note`` says why).
        """
        c_row = self._nlp_c_row
        if c_row is None or self.plugin != "sqpmethod":
            return None
        x, P, f0, G0 = c_row["x"], c_row["p"], c_row["f"], c_row["g"]
        try:
            hook = self._row_hook()
            cse = {"cse": True}
            fg = named_function("optik_nlp_row_fg", [x, P], [f0, G0], ["x", "p"], ["f", "g"],
                                cse)
            jac = c_row["jac_fg"]
            if jac is None:
                gf, J = ca.gradient(f0, x), ca.jacobian(G0, x)
            else:
                _, gf, _, J = jac(x, P)
            jac = named_function("optik_nlp_row_jac", [x, P], [f0, ca.densify(gf), G0,
                                                                ca.densify(J)],
                                 ["x", "p"], ["f", "grad_f_x", "g", "jac_g_x"], cse)
            hess = c_row["hess_lag"]
            if hess is not None:
                lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.n_g)
                hess = named_function("optik_nlp_row_hess", [x, P, lam_f, lam_g],
                                      [hess(x, P, lam_f, lam_g)],
                                      ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"], cse)
            prefix = f"{jac.name()}"[:120]
            ext_c, (fg_name, jac_name) = hook.source(prefix, fg, jac, external=True)
            lib = build([fg, jac] + ([hess] if hess is not None else []), extra_c=ext_c,
                        name="nlp_row", flags=list(_NLP_FLAGS), backend="ctypes")
            hook.bind(lib, prefix)
            path = str(lib.path)
            # (x, p) -> (f, g) has no derivatives of its own: sqpmethod takes them from
            # jac_fg and hess_lag, and builds (never evaluates) a gradient for lam_p, which
            # is not computed (calc_lam_p False); finite differences stand in for it
            fg_ext = ca.external(fg_name, path, {"enable_fd": True})
            jac_ext = ca.external(jac_name, path)
            hess_ext = None if hess is None else ca.external(hess.name(), path)
        except (BuildError, RuntimeError, OSError) as exc:
            self.c_row_note = f"the row in C did not build: {_last_line(exc)}"
            return None
        X = ca.MX.sym("x", x.numel())
        Pm = ca.MX.sym("p", P.numel())
        fx, gx = fg_ext(X, Pm)
        return _RowProgram({"x": X, "p": Pm, "f": fx, "g": gx}, jac_ext, hess_ext, hook, lib)

    def _hessian(self, x: ca.SX, P: ca.SX, f: ca.SX, G: ca.SX) -> ca.Function | None:
        """The Hessian of the Lagrangian without the rows of constraints that ask for it.

        A constraint with ``curvature = False`` (:attr:`optik.constraints.Constraint.
        curvature`) is linearised at every step: its second derivatives are left out of the
        Hessian (``None``: no such constraint, the plugin's own exact Hessian).
        """
        flat = [self._slices[i] for i, c in enumerate(self.constraints)
                if not getattr(c, "curvature", True)]
        if not flat:
            return None
        keep = np.ones(self.n_g, dtype=bool)
        for a, b in flat:
            keep[a:b] = False
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.n_g)
        rows = np.flatnonzero(keep).tolist()
        L = lam_f * f + (ca.dot(lam_g[rows], G[rows]) if rows else 0)
        H = ca.hessian(L, x)[0]
        if self.plugin == "ipopt":  # IPOPT takes the upper triangle only
            H = ca.triu(H)
        return ca.Function("nlp_hess_l", [x, P, lam_f, lam_g], [H],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"], {"cse": True})

    def _jacobian(self, x: ca.SX, P: ca.SX, f: ca.SX, G: ca.SX) -> ca.Function | None:
        """The objective's gradient and the rows' Jacobian, large rows by reverse sweeps.

        A constraint with ``curvature = False`` is a large scalar graph over every frame (the
        minimum-distance row of :mod:`~optik.solvers.nlp_collision`: 945 ball rows on the
        Panda in a scene of ten objects); CasADi's own Jacobian of all rows sweeps it
        forward, once per direction. Its row's gradient by one reverse sweep each is less
        than half of that (Panda in the benchmark scene: 72,000 instructions instead of
        167,000), so such a program gets this Jacobian (``None``: no such constraint, the
        plugin's own).
        """
        if not any(not getattr(c, "curvature", True) for c in self.constraints):
            return None
        big = np.zeros(self.n_g, dtype=bool)
        for c, (a, b) in zip(self.constraints, self._slices, strict=True):
            if not getattr(c, "curvature", True):
                big[a:b] = True
        blocks: list[ca.SX] = []
        i = 0
        while i < self.n_g:  # consecutive rows of one kind, in order
            j = i
            while j < self.n_g and big[j] == big[i]:
                j += 1
            if big[i]:
                blocks.extend(ca.gradient(G[k], x).T for k in range(i, j))
            else:
                blocks.append(ca.jacobian(G[i:j], x))
            i = j
        J = ca.vertcat(*blocks)
        return ca.Function("nlp_jac_fg", [x, P], [f, ca.gradient(f, x), G, J], ["x", "p"],
                           ["f", "grad_f_x", "g", "jac_g_x"], {"cse": True})

    def _secondary(self, q: ca.SX, ps: list[ca.SX]) -> ca.SX:
        """Soft tasks, joint centering and manipulability terms; their parameters into ``ps``."""
        robot = self.robot
        f = ca.SX(0)
        self._task_slices = []
        for t in self.tasks:
            e, params, _ = t.symbolic(robot, q)
            self._task_slices.append(len(ps))
            ps.extend(ca.vec(p) for p in params)
            f = f + 0.5 * ca.sumsqr(e)
        if self.centering > 0:
            lo, hi = robot.lower, robot.upper
            fin = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
            idx = [int(i) for i in np.flatnonzero(fin)]
            if idx:
                mid = ca.DM(0.5 * (lo[idx] + hi[idx]))
                span = ca.DM(hi[idx] - lo[idx])
                f = f + 0.5 * self.centering * ca.sumsqr((q[idx] - mid) / span)
        if self.manipulability > 0:
            # det(J J^T) (Yoshikawa's measure squared) as the product of the squared diagonal
            # of R in J^T = Q R: a small graph (ca.det's expansion of a 6 x 6 makes a Hessian
            # that takes minutes to generate and compile)
            J = robot.jacobian_expr(self.manipulability_frame, "world")
            rows = min(J.shape)
            _, R = ca.qr(J.T if J.shape[0] <= J.shape[1] else J)
            m2 = ca.SX(1)
            for i in range(rows):
                m2 = m2 * R[i, i] ** 2
            m2 = ca.Function("m2", [robot.q_sym], [m2])(q)
            f = f - self.manipulability * m2
        return f

    @staticmethod
    def task_structure(robot: Robot, task: Task) -> tuple:
        """Hashable key of what shapes ``task``'s residual on ``robot`` (not its targets)."""
        return (f"{type(task).__module__}.{type(task).__qualname__}", task._structure(robot),
                task.rows(robot))

    def _nlpsol(self, what: Any) -> ca.Function:
        """``casadi.nlpsol`` of the program (an expression dict or a library path).

        Raises:
            InvalidOptionError: The plugin refused an option (named, see
                :func:`check_plugin_options`).
        """
        plugin, opts = self.plugin, dict(self.options)
        if plugin == "sqp":  # the same loop on CasADi's VM (until the C loop is compiled),
            # its QPs solved by qpOASES: exactly, as DAQP's answers polished (qrqp's answers
            # of these QPs can violate their bounds, so that its steps differ)
            plugin = "sqpmethod"
            opts = _merge({**default_plugin_options(plugin), "qpsol": "qpoases",
                           "qpsol_options": dict(_QP_DEFAULTS["qpoases"])},
                          {k: int(v) if isinstance(v, float) and k in ("max_iter", "min_iter",
                                                                       "max_iter_ls") else v
                           for k, v in opts.items() if k in SQPMETHOD_NAMES})
        if self._stopper is not None:
            opts["iteration_callback"] = self._stopper
        if isinstance(what, _RowProgram):  # the minimum-distance row in C (_row_program)
            opts["jac_fg"] = what.jac_fg
            opts["calc_lam_p"] = False
            if what.hess_lag is not None:
                opts["hess_lag"] = what.hess_lag
            what = what.nlp
        elif isinstance(what, dict) and getattr(self, "_hess_lag", None) is not None:
            opts["hess_lag"] = self._hess_lag
        if isinstance(what, dict) and "jac_fg" not in opts and plugin == "sqpmethod" and \
                getattr(self, "_jac_fg", None) is not None:  # (IPOPT has no such option)
            opts["jac_fg"] = self._jac_fg
        with _quiet_stdout(True):  # qpOASES's banner, IPOPT's text about a refused option
            try:
                return ca.nlpsol("optik_nlp", plugin, what, opts)
            except RuntimeError as exc:
                if not isinstance(what, dict):
                    raise
                raise _refused(plugin, opts, exc) from None

    def _make_solver(self, nlp: dict[str, Any]) -> None:
        """The nlpsol on CasADi's VM now; its functions compiled as C (now or in the back)."""
        self.nlpsol = self._nlpsol(nlp)
        self._marker = None  # where its library is noted (_marker_path)
        self._nlp = nlp if self.plugin == "sqp" else None  # what the C loop is built from
        self.evaluation = "casadi"
        use_c = self.robot.compiles if self._codegen is None else self._codegen
        if not use_c or self.options.get("jit", False) or compiler() is None:
            self.compile_note = "not compiled: no C compiler, OPTIK_COMPILE=0 or codegen=False"
            self._compiled.set()
            return
        size = sum(int(self.nlpsol.get_function(n).n_instructions())
                   for n in self.nlpsol.get_function())
        if self._codegen is None and size > _COMPILE_MAX:
            self.compile_note = (f"not compiled: {size} instructions (more than "
                                 f"{_COMPILE_MAX}) would take long to compile; the VM runs "
                                 "(codegen=True compiles anyway)")
            self._compiled.set()
            return
        self._marker = self._marker_path(nlp)
        if self._codegen or (self._load_cached and size <= _SYNC_MAX
                             and self._built_before()):
            # codegen=True, or this structure's library is in the disk cache (built by an
            # earlier process) and small (_SYNC_MAX): generated and loaded here, so that
            # every solve runs the same compiled program (the VM's stand-ins take other
            # steps: two seeded calls would differ across the switch)
            self._compile(self.nlpsol)
            self._switch()
        else:  # CasADi lets the solving thread run while this one generates the C;
            # a process that ends meanwhile finishes the library (seconds, see _COMPILE_MAX)
            # so that the next one finds it in the cache -- unless it was interrupted
            # (abandon_background_compiles): a daemon, waited for at exit (_finish_compiles)
            thread = threading.Thread(target=self._compile, args=(self.nlpsol,), daemon=True,
                                      name="optik-nlp-compile")
            self._thread = thread
            _BACKGROUND[:] = [t for t in _BACKGROUND if t.is_alive()]
            _BACKGROUND.append(thread)
            thread.start()

    def _marker_path(self, nlp: dict[str, Any]) -> Any:
        """Where this structure's built library is noted (``None``: not noted).

        A file in :func:`~optik.build.cache_dir` named by a digest of the program (its
        serialized ``(x, p) -> (f, g)``, the plugin and its options, the constraint and
        task structures, the hand-written C it compiles with) whose text is the path of the
        library that was built for it: :meth:`_built_before` reads it. The library itself
        is still found by :func:`~optik.build.build`'s own key (a stale note costs a
        compile in the constructor, never a wrong library).
        """
        from ..build import cache_dir
        from ..build._names import content_digest

        try:
            fg = ca.Function("optik_nlp_key", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
            parts = [fg.serialize(), self.plugin, repr(sorted(self.options.items())),
                     repr(self._structure),
                     repr([self.task_structure(self.robot, t) for t in self.tasks]),
                     repr(getattr(self, "_c_row", None) is not None)]
            if self.plugin == "sqp":
                from .nlp_sqp import sqp_c

                parts.append(sqp_c())
            if getattr(self, "_c_row", None) is not None:
                from importlib import resources

                parts.append(resources.files(__package__).joinpath(
                    "nlp_collision.c").read_text(encoding="utf-8"))
            return cache_dir() / f"nlp_built_{content_digest(chr(0).join(parts), digits=24)}"
        except (RuntimeError, OSError, ValueError, TypeError):
            return None

    def _built_before(self) -> bool:
        """Whether this structure's library was built before and is still in the cache."""
        from pathlib import Path

        m = self._marker
        try:
            return m is not None and Path(m.read_text(encoding="utf-8").strip()).is_file()
        except (OSError, ValueError):
            return False

    def _note_built(self, lib: Any) -> None:
        """Note the library built for this structure (see :meth:`_marker_path`)."""
        # the sqpmethod plugin's library is a path, the others' a Library (its .path)
        path = lib if isinstance(lib, str) else getattr(getattr(lib, "library", None),
                                                        "path", None)
        if self._marker is None or path is None:
            return
        try:
            tmp = self._marker.with_name(f"{self._marker.name}.{os.getpid()}.tmp")
            tmp.write_text(str(path), encoding="utf-8")
            os.replace(tmp, self._marker)
        except OSError:
            pass

    def _compile(self, vm: ca.Function) -> None:
        """Generate and compile ``vm``'s functions (the switch to them is :meth:`_switch`).

        Runs in the background thread: nothing here writes to the process's file
        descriptors or makes a plugin (qpOASES prints its banner when made).
        """
        try:
            # what solver.generate_dependencies writes, kept in memory: the oracle and the
            # derivative functions the plugin evaluates
            lib: Any
            if self._nlp is not None:  # the sqp plugin: the whole loop in C
                lib = self._compiled_sqp()
            else:
                lib = self._row_program()
                if lib is None:
                    fs = [vm.oracle(), *(vm.get_function(name) for name in vm.get_function())]
                    lib = str(compile_functions(fs, name="optik_nlp", flags=_NLP_FLAGS))
            if isinstance(lib, _RowProgram) or getattr(lib, "external", None) is not None:
                g = self._g  # unused: the rows come from the program's own (with its row in C)
            else:
                g = CompiledFunction(self._g.function, compile=True)
                g(np.zeros(self.robot.dof), np.zeros(self.n_p))  # built here, not in a solve
        except (BuildError, RuntimeError, OSError) as exc:
            why = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
            self.compile_note = f"not compiled: {why}"
        else:
            self._library = (lib, g)
            self._note_built(lib)
        finally:
            self._compiled.set()

    def _switch(self) -> None:
        """Use the compiled library once it is there (the caller holds the lock)."""
        ready, self._library = self._library, None
        if ready is None:
            return
        if isinstance(ready[0], CompiledSQP):
            self._sqp, self._g = ready
            self._row = ready[0].external
            self.evaluation = "c"
            return
        try:
            self.nlpsol = self._nlpsol(ready[0])
        except (RuntimeError, InvalidOptionError) as exc:
            self.compile_note = f"not compiled: {_last_line(exc)}"
            return
        self._g = ready[1]
        if isinstance(ready[0], _RowProgram):
            self._row = ready[0].hook
        self.evaluation = "c"

    def runs_compiled(self) -> bool:
        """Whether the next solve runs compiled C (the library is there or in use)."""
        return self.evaluation == "c" or self._library is not None

    def wait_compiled(self, timeout: float | None = None) -> bool:
        """Wait for the background compilation; whether the program now runs compiled C.

        Args:
            timeout: The longest wait [s] (``None``: until it is done).
        """
        self._compiled.wait(timeout)
        thread = getattr(self, "_thread", None)
        if thread is not None and self._compiled.is_set():
            # its last lines run after the event: joined, the thread no longer holds this
            # program (and so its robot) once this returns
            thread.join(timeout)
            if not thread.is_alive():
                self._thread = None
        with self._lock:
            self._switch()
        return self.evaluation == "c"

    def _values(self, constraints: Sequence[Constraint]) -> None:
        """Store the parameters and bounds of ``constraints`` (same structure as built)."""
        ps, lb, ub = [], [], []
        for c in constraints:
            ps.append(np.asarray(c.parameters(), dtype=float).ravel())
            lo, hi = c.bounds()
            lb.append(lo)
            ub.append(hi)
        self._p = np.concatenate([*ps, self._task_values()]) if ps else self._task_values()
        self._lbg = np.concatenate(lb) if lb else np.zeros(0)
        self._ubg = np.concatenate(ub) if ub else np.zeros(0)
        if self._lbg.shape != (self.n_g,):  # an Expression's scalar bounds
            lb = [np.broadcast_to(lo, (b - a,)) for lo, (a, b) in zip(lb, self._slices,
                                                                       strict=True)]
            ub = [np.broadcast_to(hi, (b - a,)) for hi, (a, b) in zip(ub, self._slices,
                                                                       strict=True)]
            self._lbg, self._ubg = np.concatenate(lb), np.concatenate(ub)

    def _task_values(self) -> FloatArray:
        vals = [np.zeros(0)]
        for t in self.tasks:
            vals.extend(np.asarray(v, dtype=float).ravel(order="F")
                        for v in [*t._parameter_values(self.robot), t.weight_vector(self.robot)])
        return np.concatenate(vals)

    # ------------------------------------------------------------------ solving
    def update(self, constraints: Sequence[Constraint] | None = None, *,
               target: ArrayLike | None = None, tasks: Sequence[Task] | None = None,
               target_checked: bool = False) -> None:
        """New values for the same structure: new constraints and/or a new target.

        Args:
            constraints: Constraints with the same :meth:`~Constraint.structure` as those the
                problem was built with (without the target's).
            target: A new target of the same kind (when the problem was built with one).
            tasks: Soft tasks of the same structure (see :meth:`task_structure`) with new
                targets or weights.
            target_checked: ``target`` is a (4, 4) pose its caller has checked as a rigid
                transform (``optik.solve`` does, :func:`~optik.tasks.make_task`): not
                checked again (~10 numpy calls per target).

        Raises:
            InvalidInputError: A different structure (build a new :class:`NLPProblem`).
        """
        if tasks is not None:
            tasks = list(tasks)
            if [self.task_structure(self.robot, t) for t in tasks] != [
                    self.task_structure(self.robot, t) for t in self.tasks]:
                raise InvalidInputError("the tasks differ in structure from those the problem "
                                        "was built with; build a new NLPProblem")
            self.tasks = tasks
        cons = list(self.constraints[1:] if self._has_target else self.constraints)
        if constraints is not None:
            cons = list(constraints)
        head = []
        if self._has_target:
            old = self.constraints[0]
            head = [old if target is None or self._same_target(old, target)
                    else self._target_constraint(target, getattr(old, "frame", None),
                                                 target_checked)]
        elif target is not None:
            raise InvalidInputError("the problem was built without a target")
        new = head + cons
        if tuple(c.structure() for c in new) != self._structure:
            raise InvalidInputError(
                "the constraints differ in structure from those the problem was built with; "
                "build a new NLPProblem")
        self.constraints = new
        self._values(new)

    def solve(self, q0: ArrayLike, *, q_ref: ArrayLike | None = None,
              constraints: Sequence[Constraint] | None = None,
              target: ArrayLike | None = None, tasks: Sequence[Task] | None = None,
              penalty: float | None = None, deadline: float | None = None,
              check: bool = True, relax: float = 0.0, target_checked: bool = False
              ) -> tuple[FloatArray, dict[str, Any]]:
        """Solve from ``q0``.

        Thread-safe: an ``nlpsol`` object is not re-entrant, so the update of the values and
        the solve hold the problem's lock (concurrent solves of one problem run one by one).

        Args:
            q0: (dof,) start [rad]/[m] (clipped into the joint limits).
            q_ref: (dof,) reference of the objective (default: ``q0``).
            constraints: New constraint values of the same structure (see :meth:`update`).
            target: A new target (see :meth:`update`).
            tasks: New soft-task values of the same structure (see :meth:`update`).
            penalty: The l1 penalty of the elastic slacks for this solve (a parameter of the
                program; default: the ``penalty`` it was built with).
            deadline: ``time.perf_counter()`` value after which a ``stoppable`` program stops
                at its next iteration (return status ``User_Requested_Stop``).
            check: Recompute the violation at the answer (``stats["violation"]``,
                ``stats["within_limits"]``); ``False`` leaves them out, for a caller that
                checks the answer itself (``method="nlp"`` does, once per start).
            relax: Widen the joint bounds of this solve by this fraction (>= 0) of each
                finite joint range on both sides (0: the limits): a path through the
                limits for a continuation, whose answer may lie outside them (a solve
                within them from the clipped answer finishes it).
            target_checked: See :meth:`update`.

        Returns:
            ``(q, stats)``: the solver's final (dof,) ``q`` and its statistics
            (``casadi`` ``stats()``) plus ``"violation"`` (the largest constraint violation,
            m or rad, from :meth:`check`), ``"within_limits"``, ``"f"``, ``"slack"`` (the
            largest elastic slack) and ``"phases"``: the CPU seconds of the calling thread
            (``time.thread_time``) of this call in ``"values"`` (the new values, the start,
            the parameter vector), ``"solve"`` (the ``nlpsol`` call with its statistics)
            and ``"check"``.
        """
        t0 = time.thread_time()
        relax = float(relax)
        if not (math.isfinite(relax) and relax >= 0):
            raise InvalidInputError(f"relax must be a finite number >= 0 (a fraction of the "
                                    f"joint ranges), got {relax!r}")
        with self._lock:
            if self._library is not None:
                self._switch()
            if constraints is not None or target is not None or tasks is not None:
                self.update(constraints, target=target, tasks=tasks,
                            target_checked=target_checked)
            if self._stopper is not None:
                self._stopper.deadline = deadline
            self._deadline = deadline
            try:
                return self._solve(q0, q_ref,
                                   self.penalty if penalty is None else float(penalty),
                                   check, t0, relax)
            finally:
                self._deadline = None
                if self._stopper is not None:
                    self._stopper.deadline = None

    def _solve(self, q0: ArrayLike, q_ref: ArrayLike | None, penalty: float, check: bool,
               t0: float, relax: float = 0.0) -> tuple[FloatArray, dict[str, Any]]:
        robot = self.robot
        n = robot.dof
        lbx, ubx = self._lbx, self._ubx
        if relax > 0:
            lbx, ubx = lbx.copy(), ubx.copy()
            span = ubx[:n] - lbx[:n]
            wide = np.where(np.isfinite(span), relax * span, 0.0)
            lbx[:n] -= wide
            ubx[:n] += wide
        x0 = np.clip(as_configuration(q0, n, "q0"), lbx[:n], ubx[:n])
        ref = x0 if q_ref is None else as_configuration(q_ref, n, "q_ref")
        P = np.concatenate([ref, self._p, [penalty]])
        if self._lbx.shape[0] > n:  # elastic: start the slacks where the rows are satisfied
            row = self._row  # the compiled program's own rows when its row is in C
            g0 = self._g(x0, P)[0] if row is None else \
                row.rows(np.concatenate([x0, np.zeros(self._lbx.shape[0] - n)]), P)
            x0 = np.concatenate([x0, np.maximum(self._lbg - g0, 0.0),
                                 np.maximum(g0 - self._ubg, 0.0)])
        t1 = time.thread_time()
        if self._sqp is not None:  # the sqp plugin's compiled loop: one C call
            d = self._deadline
            budget = 0.0 if d is None else max(d - time.perf_counter(), 1e-12)
            xs, stats = self._sqp.solve(x0, P, lbx, ubx, self._lbg, self._ubg,
                                        self._sqp_opts, budget)
            f_val, error = float(stats["f"]), ""
        else:
            try:
                sol = self.nlpsol(x0=x0, p=P, lbx=lbx, ubx=ubx, lbg=self._lbg,
                                  ubg=self._ubg)
                xs = np.array(sol["x"], dtype=float).ravel()
                f_val = float(sol["f"])
                error = ""
            except RuntimeError as exc:  # a plugin that raises instead of returning a status
                xs, f_val, error = x0, math.nan, str(exc)
            try:
                stats = dict(self.nlpsol.stats())
            except RuntimeError:  # casadi leaves no status after some internal failures
                stats = {"return_status": "unknown", "success": False}
        if error:
            stats.update(return_status="error", success=False, error=error)
        qs = xs[:n]
        stats["slack"] = float(np.abs(xs[n:]).max()) if xs.shape[0] > n else 0.0
        stats["f"] = f_val
        t2 = time.thread_time()
        if not check:
            pass
        elif np.isfinite(qs).all():
            stats["violation"] = self.check(qs)
            stats["within_limits"] = robot.within_limits(qs, tol=1e-9)
        else:
            stats["violation"] = math.inf
            stats["within_limits"] = False
        stats["phases"] = {"values": t1 - t0, "solve": t2 - t1,
                           "check": time.thread_time() - t2}
        return qs, stats

    def check(self, q: ArrayLike) -> float:
        """Largest :meth:`~optik.constraints.Constraint.violation` at ``q`` (0 if none)."""
        return max([0.0, *(c.violation(self.robot, q) for c in self.constraints)])
