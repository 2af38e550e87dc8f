"""The ``nlp`` method: IK as one CasADi nonlinear program with hard constraints.

``minimize 1/2 ||q - q_ref||^2_W + 1/2 sum ||e_task||^2 + centering + manipulability terms``
subject to the target (a pose equality, or a position), the constraints of
:mod:`optik.constraints`, and the joint limits as bounds; solved by ``"sqp"``:
``sqpmethod``'s loop compiled in C with DAQP (:mod:`~optik.solvers.nlp_sqp`), a failed run
rescued by ``sqpmethod`` + qrqp (the default where a C compiler is found), by
``sqpmethod`` (exact Hessian, eigen-reflected, QP plugin qrqp; the default without one, or
with ``plugin_options``), or IPOPT.

Options beyond the target: ``constraints=[...]`` (hard), ``tasks=[...]`` (soft, any
:class:`optik.tasks.Task`: its weighted residual squared in the objective, targets as
parameters), ``centering=w`` (``w/2 sum ((q_i - mid_i) / range_i)^2`` over the joints with
finite limits), ``manipulability=w`` (``-w det(J J^T)`` of the target frame's Jacobian,
Yoshikawa's measure squared, maximised), ``W``/``q_ref`` (the regularisation),
``plugin``/``plugin_options`` (the nlpsol plugin and its options; ``solver`` /
``solver_options`` are their deprecated names), ``rescue`` (see below), ``max_iter`` (the
plugin's iteration limit per solve), ``penalty``/``penalty_updates``/``elastic_restarts``
(the elastic rows).

One :class:`~optik.solvers.nlp_problem.NLPProblem` is built per robot, constraint structure,
soft-task structure, secondary-term weights, plugin and options, and cached: a new target or
new constraint/task values of the same structure re-solve the same program (parameters and
bounds change, nothing is rebuilt). The cached program is shared by threads; its solves are
serialised by a lock (an ``nlpsol`` is not re-entrant). Seeded restarts within the limits
stop at the first success (the one restart loop, :mod:`~optik.solvers.multistart`); with a
target, each restart is the nearest to it (by FK) of :data:`_CANDIDATES` seeded draws.

The time budget: a program is built in ~0.1-1 s on CasADi's virtual machine and solves
there at once, while its C library compiles in the background (used from the next solve
once it is ready; ``info["evaluation"]`` says which ran, :func:`wait_compiled` waits);
with a ``timeout`` the program also checks the deadline after every iteration of the
plugin (a separate cached program, ~50 us per iteration), so a solve stops at the budget,
not at ``max_iter``. A large constraint set
stays one small graph (each frame's kinematics once, common subexpressions shared); for
hundreds of spheres, one :class:`~optik.constraints.KeepOut` with ``influence=`` keeps the
program at one row.

Elastic continuation: with ``sqpmethod`` the constraint rows are l1-elastic (see
:mod:`~optik.solvers.nlp_problem`); a run that stops with a slack left (a local minimum of
the penalty function) is continued from where it stopped with the penalty x10, up to
``penalty_updates`` times (the penalty is a parameter of the program: nothing is rebuilt).
With restarts the continuation is deferred: a start that stops with a slack left is not
continued at once (a new start is the cheaper try: on pose targets ~50 % of fresh starts
succeed, ~15 % of continued ones); once no start succeeded, the runs are continued from
where they stopped, the least violated first, until one succeeds (``info["continued"]``):
the continuations of the immediate schedule, paid only by a target no fresh start reached.
Where the runs stop with a slack left, 2-3 joints are mostly at their limits (measured on
the benchmark's failures): a local minimum of the infeasibility *within the limits*, where
the exact continuation stays (raising the penalty only shrinks the slack; qrqp, whose QP
answers can leave the QP's bounds, gets out of some by accident: from the same stopping
points its continuation succeeded on 10 of 20 keep-out targets, the exact one's on none).
So the continuation runs through joint bounds widened by ``relax_limits`` (default 0.1) of
each finite range, and its answer is then finished by a solve within the limits (from it
clipped); a run still left with a slack is restarted from its *start* the same way with
the first penalty x10 (x100, ... : ``elastic_restarts``, default 1; none with
``penalty_updates=0``, one call per start), that answer kept when it ends with less slack
(``info["elastic_restart"]``). Every answer is still checked
within the limits. Measured (``benchmarks/nlp.py``'s 300 Panda targets, one start; pose /
box + orientation / keep-out; seed 0 and, not tuned on, seed 1): the default 151 / 175 /
236 -> 177 / 208 / 264 and 150 / 178 / 233 -> 178 / 206 / 249 successes, ``plugin="sqp"``
153 / 164 / 223 -> 177 / 209 / 246 and 146 / 161 / 204 -> 174 / 194 / 231, at ~1.5 more
calls per target (paid by the runs that fail: a failure is 6 calls).

A run that ends without a slack is one ``nlpsol`` call: every success from a start near a
solution, and ~87 % of the successes from random starts (Panda pose targets, one start);
``info["solves"]`` counts the calls of the whole solve (every start), ``info["run_solves"]``
those of the returned run. A larger first penalty (300, 1000) or a x100 step found fewer.
``info["phases"]``: the CPU seconds of the calling thread per phase of the solve
(:data:`PHASES`: the cached program found, the values, the ``nlpsol`` calls, the checks of
each answer, the result), summed over the starts.

Why ``sqpmethod``'s QP plugin is qrqp (the default plugin until the compiled loop with its
rescue replaced it; ``benchmarks/nlp.py``: Panda, 100 seeded targets,
one start each, tight 1e-6 m / 1e-5 rad, limits hard, Pinocchio-checked; one run on a shared
2-core machine, median CPU time per solve; Drake + SNOPT in the same run):

=====================  ==================  ==================  ==================
solver                 pose                box 2 cm + 5 deg    20 restarts, pose
=====================  ==================  ==================  ==================
sqpmethod + qpOASES    58 %, 1.65 ms       64 %, 1.32 ms       100 %, 1.87 ms
sqpmethod + qrqp       55 %, 1.53 ms       67 %, 1.94 ms       100 %, 1.63 ms
IPOPT                  52 %, 8.35 ms       66 %, 5.94 ms       100 %, 14.4 ms
Drake + SNOPT          14 %, 3.13 ms       62 %, 2.18 ms       --
=====================  ==================  ==================  ==================

qpOASES and qrqp are within a few points of each other (either way between cases), both at
or under SNOPT's time. qpOASES is the faster on the constrained cases (0.61 of SNOPT's time,
qrqp 0.89), but CasADi hot-starts it from the previous solve's last QP, so the same call
twice differs in the last bits (a repeated solve must give the same answer): qrqp, which
starts afresh every solve, is the default; ``plugin_options={"qpsol": "qpoases"}`` selects
qpOASES (its licence banner is silenced). IPOPT's own work (~0.1 ms per iteration) makes
it 4-8x slower; ``plugin="ipopt"`` keeps the bounds exact (``bound_relax_factor`` 0) so its
answers pass the limit check. DAQP inside sqpmethod measured 35 % (it hits ``max_iter``
often); OSQP and ProxQP are not exact enough for 1e-6 m. The elastic continuation
(``penalty_updates=2``) raised sqpmethod's one-start rate from 50-58 % to 55-67 %. (The
table is from before the slacks' curvature, :data:`~optik.solvers.nlp_problem.
SLACK_CURVATURE`; with it, 400 pose / 300 box + cone targets, one start: qrqp 205-208 /
179, DAQP 194-205 / 162 (with the first solve's curvature, 100, at every penalty) -- DAQP
no longer runs into ``max_iter``, the slack block being strictly convex now -- so qrqp
stays the default.)

``plugin="sqp"`` (:mod:`~optik.solvers.nlp_sqp`, opt-in): ``sqpmethod``'s loop compiled into
one C call per solve, its QPs solved by DAQP and made exact from DAQP's working set: the
same steps as ``sqpmethod`` + qpOASES (whose success rates it matches). One run of
``benchmarks/nlp.py`` (300 targets, one start, CPU time per target, load 3.1-5.5 on the 2
cores): pose 51.0 %, 1.29 ms; box + orientation 54.7 %, 1.04 ms; keep-out 74.3 %, 1.05 ms;
20 restarts 100 %, 1.75 ms -- ``sqpmethod`` + qrqp 50.3 / 58.3 / 78.7 %, 3.53 / 3.50 / 2.49
ms, 99.7 % 3.32 ms; Drake + SNOPT 15.0 / 56.0 / 70.0 %, 3.75 / 2.62 / 2.70 ms (the plugin:
0.34 / 0.40 / 0.39 of Drake's time). With the relaxed continuation and the elastic restart
(above; 300 targets, load 9-12): 59.0 / 69.7 / 82.0 % at 0.31 / 0.47 / 0.44 of Drake's CPU
time, qrqp 59.0 / 69.3 / 88.0 % at 0.60 / 2.45 / 0.87. On the keep-out set it solved 18
of 300 targets fewer than qrqp, whose inexact answers to some QPs take other paths (with
qpOASES's exact answers ``sqpmethod`` takes the plugin's steps).

The default (``plugin=None``) is therefore the compiled loop with a rescue: a run whose
whole schedule (continuation, elastic restart) fails is run again from its start by
``sqpmethod`` + qrqp (the same schedule; a program of the same structure, built at the
first rescue, not when less than :data:`_RESCUE_BUILD` s of a budget are left), and that
answer is returned when it succeeds (``info["rescue"]``: whether it was; ``info["plugin"]``
then ``"sqpmethod"``; ``info["solves"]`` counts both runs' calls): about the union of both
plugins' successes at the loop's cost on the targets it solves. Continuing qrqp from the
loop's stopping point instead (its q and penalty) rescued fewer (100 targets: 68 / 78 / 88
successes against 69 / 83 / 90 from the start). ``rescue=False`` turns it off,
``plugin="sqp"`` alone runs without it (``rescue=True`` adds it), ``plugin="sqpmethod"``
and ``"ipopt"`` are unchanged; without a C compiler the default is ``sqpmethod``, and
until a structure's loop is compiled (in the background, seconds after its first solve)
the default runs the rescue's program alone (``sqpmethod`` + qrqp: the same answers on the
VM and compiled, where the loop's VM stand-in, ``sqpmethod`` + qpOASES, hot-starts its QPs
from the last solve's).
Measured (``benchmarks/nlp.py --n 300``, one start, CPU time, one run at load 9.5-11 on the
2 cores; pose / box + orientation / keep-out): the default 62.7 / 81.0 / 92.3 % at 0.60 /
0.45 / 0.51 of Drake + SNOPT's median CPU time (4.86 / 2.64 / 2.44 ms), the loop alone
59.0 / 69.7 / 82.0 % at 0.49 / 0.39 / 0.47, ``sqpmethod`` + qrqp alone (the default
before) 59.0 / 69.3 / 88.0 % at 0.99 / 1.80 / 0.96, Drake + SNOPT 15.0 / 56.0 / 70.0 %;
0 false successes. A failed target now costs both schedules (10-12 calls instead of 6),
which raises the pose median (the loop alone: 0.49). Lighter schedules measured (200
targets, pose / box + orientation successes, mean calls per target): the full one 119 /
164, 6.04 / 4.42; the rescue without its elastic restart 118 / 158, 5.21 / 4.00; the loop
without its elastic restart 117 / 157, 5.18 / 3.90 (the loop alone 107 / 134): fewer
successes for ~15 % fewer calls, so both schedules stay whole.

Success is decided outside the solver: the target reached in metres and radians (FK), every
constraint's violation (numpy, from FK) at most ``tol_constraints``, the joint limits met.
Statuses: ``converged`` (success); ``infeasible`` (at least three starts came to rest at
no point meeting the constraints -- a start stopped by the iteration limit does not count,
nor does it undo the others' evidence: the largest violation and the slack are in
``info``); ``stalled``
(one or two starts came to rest where the constraints are not met, or the solver's own
success or local infeasibility (IPOPT) was rejected by the check); ``max_iterations``
(the solver's limit); ``diverged`` (IPOPT's diverging iterates / invalid numbers);
``timeout`` (the budget stopped the restarts or a continuation; ``infeasible`` from the
starts that ran is kept). See :data:`RETURN_CODES`. ``res.info`` keeps the plugin's
``return_status``, its statistics (``info["stats"]``, casadi's ``stats()`` without the
per-iteration arrays), the largest constraint violation, the slack, the final penalty, the
plugin (``info["plugin"]``) and how the program was evaluated (``info["evaluation"]``:
``"c"`` or ``"casadi"``; ``info["solver"]`` and ``info["backend"]`` are their old keys).
"""

from __future__ import annotations

import math
import threading
import time
import weakref
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_configuration, real_array
from ..build import compiler
from ..collision.check import TOLERANCE
from ..constraints import Constraint
from ..exceptions import InvalidInputError, InvalidOptionError
from ..joints import wrap_into_limits
from ..robot import Robot
from ..tasks import Task, make_task
from . import options as op
from .collision import COLLISION_OPTIONS, fixed_clearance, judge, requirement
from .multistart import Runs, Starts, multistart
from .nlp_collision import DEFAULT_INFLUENCE, MinimumDistance
from .nlp_problem import NLP_PLUGINS, NLPProblem, check_option_values, check_plugin_options
from .reach import settle_unreachable
from .registry import Method, register
from .result import History, IKResult, Status, distinct_successes, finish_best

__all__ = ["METHOD", "RETURN_CODES", "problem_for", "wait_compiled"]

FArr = NDArray[np.float64]
#: A problem no start could satisfy is called infeasible after this many starts.
_INFEASIBLE_AFTER = 3
#: Whether a solve with restarts defers the elastic continuation (see the module docstring).
_DEFER = True
#: Random draws per restart, of which the nearest to the target is the start (_NearStarts).
_CANDIDATES = 16
#: The weight of the rotation angle in that distance [m/rad].
_ANGLE_WEIGHT = 0.3
#: The rescue's program is not built when less of the budget than this is left [s] (its
#: build, ~0.1-1 s on CasADi's VM, would overrun it).
_RESCUE_BUILD = 2.0
#: The phases of ``info["phases"]`` [s]: finding (or building) the cached program, the new
#: values and start, the ``nlpsol`` calls, the checks of the answer (FK, coal), the result.
PHASES = ("build", "values", "solve", "recheck", "package")


_constraints = op.instances(Constraint, "optik.constraints objects")
_tasks = op.instances(Task, "optik.tasks objects")


OPTIONS = op.OptionSpec(
    op.Option("frame", None, op.optional(op.anything), "frame of the target (default: tip)"),
    op.Option("constraints", (), _constraints, "hard constraints (optik.constraints)"),
    op.Option("plugin", None, op.optional(op.choice(*NLP_PLUGINS)),
              "the nlpsol plugin (None: 'sqp' with the rescue where a C compiler is found, "
              "else 'sqpmethod'; 'sqpmethod' with plugin_options)"),
    op.Option("rescue", None, op.optional(op.boolean),
              "plugin 'sqp': a failed run continued by sqpmethod + qrqp from where it "
              "stopped (None: on for the default plugin)"),
    op.Option("plugin_options", None, lambda name, v: check_option_values(v, name),
              "options merged into the plugin's (e.g. {'qpsol': 'qpoases'})"),
    op.Option("max_iter", None, op.optional(op.integer(minimum=1)),
              "the plugin's iteration limit per solve (None: 50 sqpmethod, 200 IPOPT)"),
    op.Option("W", None, op.anything, "objective weights: (dof,) or (dof, dof)"),
    op.Option("q_ref", None, op.anything, "reference of the objective (default: the start)"),
    op.Option("tol", 1e-6, op.number(), "position tolerance of the target [m]"),
    op.Option("tol_angle", 1e-5, op.number(), "rotation-angle tolerance of the target [rad]"),
    op.Option("tol_constraints", 1e-6, op.number(), "largest constraint violation [m]/[rad]"),
    op.Option("restarts", 0, op.integer(minimum=0), "extra seeded random starts"),
    op.Option("seed", 0, op.seed, "seed of the random starts (None: a fresh one)"),
    op.Option("timeout", None, op.optional(op.number()), "time budget of the solve [s]"),
    op.Option("elastic", None, op.optional(op.boolean),
              "l1-elastic constraint rows (default: on for sqpmethod)"),
    op.Option("penalty", 100.0, op.number(), "weight of the l1 penalty of the elastic slacks"),
    op.Option("penalty_updates", 2, op.integer(minimum=0),
              "re-solves from where an elastic run stopped with the constraints unmet, the "
              "penalty x10 each"),
    op.Option("relax_limits", 0.1, op.number(strict=False),
              "the continuation's joint bounds widened by this fraction of each finite range "
              "(its answer then re-solved within the limits; 0: the limits)"),
    op.Option("elastic_restarts", 1, op.integer(minimum=0),
              "re-solves from the start with the first penalty x10, x100, ... once the "
              "continuation from where an elastic run stopped left the constraints unmet "
              "(none with penalty_updates=0: one call per start)"),
    op.Option("tasks", (), _tasks, "soft tasks (optik.tasks) added to the objective"),
    op.Option("centering", 0.0, op.number(strict=False), "weight of the joint-centering term"),
    op.Option("manipulability", 0.0, op.number(strict=False),
              "weight of the manipulability term (maximised) of the target frame"),
    aliases=[op.Alias("solver", "plugin"), op.Alias("solver_options", "plugin_options")],
).extend(*COLLISION_OPTIONS, op.Option(
    "influence", DEFAULT_INFLUENCE, op.number(),
    "with a scene: how far beyond the margin a ball row enters the minimum-distance row [m]"))
_ALL = OPTIONS.extend(
    op.Option("dedup_tol", 1e-4, op.number(), "two solutions closer than this are one"),
).extend(op.Option("restarts", 20, op.integer(minimum=0), "seeded random starts"),
         replace=True)

#: Every program built (for :func:`wait_compiled`); each is also cached on its robot.
_programs: weakref.WeakSet[NLPProblem] = weakref.WeakSet()
_lock = threading.Lock()


def _freeze(x: Any) -> Any:
    if isinstance(x, Mapping):
        return tuple(sorted((k, _freeze(v)) for k, v in x.items()))
    if isinstance(x, list | tuple):
        return tuple(_freeze(v) for v in x)
    if isinstance(x, np.ndarray):
        return (x.shape, x.tobytes())
    return x


def problem_for(robot: Robot, target_kind: str | None, frame: str | None,
                constraints: Sequence[Constraint], *, plugin: str | None = None,
                plugin_options: Mapping[str, Any] | None = None, W: Any = None,
                elastic: bool | None = None, tasks: Sequence[Task] = (),
                centering: float = 0.0, manipulability: float = 0.0,
                penalty: float = 100.0, stoppable: bool = False,
                solver: str | None = None,
                solver_options: Mapping[str, Any] | None = None,
                load_cached: bool = True) -> NLPProblem:
    """The cached program for this structure (built on first use).

    ``target_kind`` is ``"pose"``, ``"position"`` or ``None`` (constraints only). The key:
    the target kind and frame, each constraint's and each soft task's structure, the plugin
    and its options, ``W``, ``elastic``, the centering and manipulability weights and
    ``stoppable`` (a program that checks a deadline at every iteration; see
    :class:`NLPProblem`).
    ``solver`` and ``solver_options`` are the deprecated names of ``plugin`` and
    ``plugin_options``. ``load_cached`` (not part of the key): see :class:`NLPProblem`.
    """
    plugin = op.renamed(plugin, solver, new_name="plugin", old_name="solver",
                        default="sqpmethod", where="problem_for")
    plugin_options = op.renamed(plugin_options, solver_options, new_name="plugin_options",
                                old_name="solver_options", default=None, where="problem_for")
    if plugin == "sqp":  # its C loop takes the budget itself: one program with and without
        stoppable = True
    w = None
    if W is not None:  # real and finite here; its shape is checked by NLPProblem
        w_raw = real_array(W, "W")
        w = as_array(w_raw, w_raw.shape, "W")
    key = (target_kind, frame, tuple(c.structure() for c in constraints),
           tuple(NLPProblem.task_structure(robot, t) for t in tasks), plugin,
           _freeze(plugin_options or {}), _freeze(w), elastic, float(centering),
           float(manipulability), float(penalty), bool(stoppable))
    def build() -> NLPProblem:
        dummy: FArr | None = None
        if target_kind == "pose":
            dummy = np.eye(4)
        elif target_kind == "position":
            dummy = np.zeros(3)
        prog = NLPProblem(robot, constraints, target=dummy, frame=frame, W=w,
                          plugin=plugin, plugin_options=plugin_options,
                          elastic=elastic, tasks=tasks, centering=centering,
                          manipulability=manipulability, manipulability_frame=frame,
                          penalty=penalty, stoppable=stoppable, load_cached=load_cached)
        with _lock:
            _programs.add(prog)
        return prog

    return robot.cached(("nlp", *key), build)


def wait_compiled(timeout: float | None = None) -> bool:
    """Wait until no cached program is still compiling; whether all of them run compiled C.

    A program solves on CasADi's VM while its library compiles in the background (see
    :class:`~optik.solvers.nlp_problem.NLPProblem`); a benchmark times the compiled one.

    Args:
        timeout: The longest wait per program [s] (``None``: until each is done).
    """
    with _lock:
        progs = list(_programs)
    return all([p.wait_compiled(timeout) for p in progs])


#: The solvers' return codes (``stats()["return_status"]``, lower case) and their statuses;
#: every other code (a step too small, a failed QP or restoration phase, ...) is ``stalled``.
#: A code of success whose answer fails the FK check is ``stalled`` too.
RETURN_CODES: dict[str, Status] = {
    # sqpmethod
    "maximum_iterations_exceeded": Status.MAX_ITERATIONS,
    "search_direction_becomes_too_small": Status.STALLED,
    "solve_succeeded": Status.STALLED,
    # IPOPT
    "solved_to_acceptable_level": Status.STALLED,
    # a local infeasibility (a stationary point of the violation) from this start, not a proof:
    # infeasible is said only after _INFEASIBLE_AFTER starts
    "infeasible_problem_detected": Status.STALLED,
    "maximum_cputime_exceeded": Status.TIMEOUT,
    # optik's deadline stopped the plugin (a program built with a timeout)
    "user_requested_stop": Status.TIMEOUT,
    "maximum_walltime_exceeded": Status.TIMEOUT,
    "diverging_iterates": Status.DIVERGED,
    "invalid_number_detected": Status.DIVERGED,
    "restoration_failed": Status.STALLED,
    "error_in_step_computation": Status.STALLED,
    # the sqp plugin's compiled loop (optik.solvers.nlp_sqp.STATUS)
    "non_regular_sensitivities": Status.DIVERGED,
    "qp_failed": Status.STALLED,
}


def _with_max_iter(opts: dict[str, Any]) -> Mapping[str, Any] | None:
    """The plugin options with the ``max_iter`` option merged in (it wins)."""
    n = opts["max_iter"]
    if n is None:
        return opts["plugin_options"]
    extra: dict[str, Any] = {"max_iter": n} if opts["plugin"] in ("sqpmethod", "sqp") else {
        "ipopt": {"max_iter": n}}
    base = dict(opts["plugin_options"] or {})
    for k, v in extra.items():
        base[k] = {**base[k], **v} if isinstance(v, dict) and isinstance(base.get(k),
                                                                          Mapping) else v
    return base


def _status(stats: dict[str, Any]) -> Status:
    """The common status of a run the FK check rejected, from the solver's return code."""
    rs = str(stats.get("return_status", "")).lower()
    if rs in RETURN_CODES:
        return RETURN_CODES[rs]
    if "maximum" in rs and "iter" in rs:
        return Status.MAX_ITERATIONS
    return Status.STALLED


def _runs(robot: Robot, target: ArrayLike | None, q0: ArrayLike | None,
          opts: dict[str, Any], *, keep_all: bool) -> list[IKResult]:
    t0 = time.perf_counter()
    deadline = None if opts["timeout"] is None else t0 + opts["timeout"]
    task = None
    kind = None
    if target is not None:
        task = make_task(robot, target, frame=opts["frame"])
        kind = task.kind
        if kind not in ("pose", "position") or np.shape(target) == (2,):
            raise InvalidInputError("method 'nlp' takes a (4, 4) pose or a (3,) position "
                                    "target, or None with constraints")
    user_cons = list(opts["constraints"])
    check = requirement(robot, opts)
    mind = None if check is None else MinimumDistance(check, influence=opts["influence"])
    cons = user_cons + ([mind] if mind is not None else [])
    if task is None and not cons:
        raise InvalidInputError("method 'nlp' needs a target or constraints (or both)")
    opts = dict(opts)
    default = opts["plugin"] is None
    opts["plugin"], use_rescue = _plugin_and_rescue(robot, opts)
    if opts["plugin_options"] is not None:  # before they key the cache
        check_plugin_options(opts["plugin"], opts["plugin_options"])
    phases = dict.fromkeys(PHASES, 0.0)  # seconds of the whole solve, per phase
    tb = time.thread_time()

    def program(plugin: str, plugin_options: Mapping[str, Any] | None) -> NLPProblem:
        return problem_for(robot, kind, opts["frame"], cons, plugin=plugin,
                           plugin_options=plugin_options, W=opts["W"],
                           elastic=opts["elastic"], tasks=opts["tasks"],
                           centering=opts["centering"],
                           manipulability=opts["manipulability"],
                           penalty=opts["penalty"], stoppable=deadline is not None,
                           # with a budget a cached library loads in the background too
                           load_cached=deadline is None)

    prob = program(opts["plugin"], _with_max_iter(opts))

    def rescue_program() -> NLPProblem | None:
        """The rescue's ``sqpmethod`` program, kept on ``prob``: built at its first use.

        Not built (``None``) when less than :data:`_RESCUE_BUILD` seconds of the budget
        are left.
        """
        key = ("rescue", opts["max_iter"])
        got = prob.companions.get(key)
        if got is None:
            if deadline is not None and deadline - time.perf_counter() < _RESCUE_BUILD:
                return None
            tr = time.thread_time()
            got = prob.companions[key] = program("sqpmethod", _with_max_iter(
                {**opts, "plugin": "sqpmethod", "plugin_options": None}))
            phases["build"] += time.thread_time() - tr
        return got

    if default and use_rescue and not prob.runs_compiled():
        # until the loop's C is compiled (seconds after a structure's first solve), the
        # default runs the rescue's program, sqpmethod + qrqp (the same answers on the VM
        # and compiled; the loop's VM stand-in, sqpmethod + qpOASES, hot-starts its QPs)
        alone = rescue_program()
        if alone is not None:
            prob, use_rescue = alone, False
    phases["build"] = time.thread_time() - tb
    tgt = None if task is None else np.asarray(target, dtype=float)
    soft = list(opts["tasks"])
    q_ref = None if opts["q_ref"] is None else as_configuration(opts["q_ref"], robot.dof,
                                                                 "q_ref")
    starts = (Starts(robot, q0, opts["seed"], random_first=keep_all)
              if task is None or keep_all else
              _NearStarts(robot, q0, opts["seed"], target=np.asarray(target, dtype=float),
                          frame=opts["frame"]))
    continuation_cut = False  # the budget stopped a penalty continuation
    colliding = 0  # starts that reached the target only in collision (coal)
    solves = 0  # nlpsol calls of the whole solve

    # with restarts, a start that stops with a slack left is not continued at once: a new
    # start is the cheaper try, and the continuation is kept for the best run once no start
    # succeeded (solve_all continues every start, as without restarts)
    defer = _DEFER and opts["restarts"] > 0 and not keep_all
    finals: dict[int, tuple[FArr, FArr, float]] = {}  # id(run) -> (its last q, q_ref, penalty)
    ran: list[IKResult] = []  # every run, in order

    def run(x: FArr, ref: FArr, start: FArr, pen: float, updates: int, ts: float,
            fresh: int = 0, rescue: bool = False, prob: NLPProblem = prob) -> IKResult:
        """One run: solved from ``x``, continued, restarted from ``start``; packaged.

        The solve at penalty ``pen``, up to ``updates`` continuations, then up to ``fresh``
        restarts of the elastic phase from ``start``; with ``rescue``, a run that failed is
        then run again from ``start`` by the ``sqpmethod`` program (the rescue).
        """
        nonlocal continuation_cut, colliding, solves
        run_phases = dict.fromkeys(("values", "solve", "check"), 0.0)
        count = [0, 0]  # nlpsol calls and iterations of this run

        def one(y: FArr, p: float, relax: float = 0.0) -> tuple[FArr, dict[str, Any]]:
            # values and solve in one locked call: the cached program may be shared by
            # threads; the answer is checked once, by _package
            qy, st = prob.solve(y, q_ref=ref, constraints=cons, target=tgt, tasks=soft,
                                penalty=p, deadline=deadline, check=False, relax=relax,
                                target_checked=True)
            count[0] += 1
            count[1] += int(st.get("iter_count", 0) or 0)
            for k, v in st["phases"].items():
                run_phases[k] += v
            return qy, st

        def unmet(st: dict[str, Any]) -> bool:
            """A slack left, and the budget not spent (else the cut is recorded)."""
            nonlocal continuation_cut
            if st["slack"] <= opts["tol_constraints"]:
                return False
            if deadline is not None and time.perf_counter() > deadline:
                continuation_cut = True
                return False
            return True

        def relaxed(y: FArr, p: float, relax: float) -> tuple[FArr, dict[str, Any]]:
            # through joint bounds widened by relax_limits of each range, then within the
            # limits from that answer clipped: the stopping points are mostly at the limits
            # (2-3 joints), where a solve within them stays
            qy, st = one(y, p, relax)
            if relax > 0 and not (deadline is not None and time.perf_counter() > deadline):
                qy, st = one(qy, p)
            return qy, st

        q, stats = one(x, pen)
        relax = opts["relax_limits"] if prob.elastic else 0.0
        done = 0  # continuations
        while done < (updates if prob.elastic else 0) and unmet(stats):
            # an elastic run that stopped with a slack left: a local minimum of the penalty
            # function with this penalty; continue from there with a larger one (through
            # the relaxed limits; finished within them below)
            pen *= 10.0
            done += 1
            q, stats = one(q, pen, relax)
        if done and relax > 0 and not (deadline is not None and time.perf_counter() > deadline):
            q, stats = one(q, pen)
        restarted = False
        for j in range(fresh if prob.elastic else 0):
            # still a slack left: the continuation stayed at a local minimum of the
            # infeasibility; the elastic phase restarted from the start with a larger
            # penalty takes another path (kept when it ends with less slack)
            if not unmet(stats):
                break
            p2 = prob.penalty * 10.0 ** (j + 1)
            q2, st2 = relaxed(start, p2, relax)
            if st2["slack"] < stats["slack"]:
                q, stats, pen, restarted = q2, st2, p2, True
        calls, iters = count
        solves += calls
        stats["iter_count"], stats["penalty"] = iters, pen
        tc = time.thread_time()
        res = _package(robot, task, prob, cons, q, stats, start, opts, ts)
        if mind is not None and not res.success:
            if _reached(robot, res, user_cons, opts) and mind.violation(robot, res.q) > 0:
                colliding += 1
                res.info["collides"] = True
        if mind is not None and keep_all:
            judge(res, mind.check, reached=_reached(robot, res, user_cons, opts),
                  clearance=mind.clearance(robot, res.q))
        run_phases["recheck"] = res.info.pop("_recheck") + (
            time.thread_time() - res.info.pop("_packaged"))
        run_phases["package"] = time.thread_time() - tc - run_phases["recheck"]
        res.info["solves"] = calls
        if restarted:
            res.info["elastic_restart"] = True
        res.info["phases"] = {k: run_phases.get(k, 0.0) for k in PHASES}
        for k in PHASES:
            phases[k] += res.info["phases"][k]
        finals[id(res)] = (q, ref, pen)
        ran.append(res)
        if rescue:
            res.info["rescue"] = False
        if not rescue or res.success or res.status == Status.TIMEOUT or (
                deadline is not None and time.perf_counter() > deadline):
            return res
        rp = rescue_program()
        if rp is None:
            return res
        # the compiled loop's run failed: the run again from its start by sqpmethod + qrqp,
        # whose inexact QP answers take other paths (leaving some of the limit-bound
        # stopping points the exact steps stay at); its answer kept when it succeeds.
        # Measured (benchmarks/nlp.py, 100 targets, one start; pose / box + orientation /
        # keep-out): from the start 69 / 83 / 90 successes, from the loop's stopping point
        # (its q and penalty) 68 / 78 / 88, the loop alone 68 / 72 / 82, qrqp alone 66 / 71 / 82
        before = colliding
        upd = opts["penalty_updates"]
        alt = run(start, ref, start, prob.penalty, upd, ts,
                  opts["elastic_restarts"] if upd else 0, False, rp)
        best = alt if alt.success else res  # a failed rescue: the loop's own verdict
        colliding = before + int(bool(best.info.get("collides"))) - int(
            bool(res.info.get("collides")))
        best.info["rescue"] = best is alt
        best.info["solves"] = res.info["solves"] + alt.info["solves"]
        best.info["phases"] = {k: res.info["phases"][k] + alt.info["phases"][k]
                               for k in PHASES}
        best.iterations = res.iterations + alt.iterations
        best.time = time.perf_counter() - ts
        return best

    def attempt(start: FArr, index: int) -> IKResult:
        ref = q_ref if q_ref is not None else (start if starts.first_is_random
                                               else starts.first)
        return run(start, ref, start, prob.penalty, 0 if defer else opts["penalty_updates"],
                   time.perf_counter(),
                   0 if defer or opts["penalty_updates"] == 0 else opts["elastic_restarts"],
                   use_rescue and not defer)

    def verdict(best: IKResult, runs: Runs) -> None:
        runs.cut = runs.cut or continuation_cut
        unmet = (best.info["constraint_violation"] > opts["tol_constraints"]
                 or best.info["slack"] > opts["tol_constraints"])
        # the starts that came to rest (not stopped by a limit) where the constraints or the
        # target are not met: each a local minimum of the infeasibility
        rested = sum(st == Status.STALLED for st in runs.statuses)
        if best.success or not unmet or (
                best.status in (Status.MAX_ITERATIONS, Status.TIMEOUT)
                and rested < _INFEASIBLE_AFTER):
            return
        # from enough starts, the set is infeasible (a run stopped by its iteration limit
        # does not undo what the others found)
        evidence = (f"largest violation {best.info['constraint_violation']:.3g} (m / rad), "
                    f"slack {best.info['slack']:.3g}, from {runs.starts} start(s)")
        if rested >= _INFEASIBLE_AFTER:
            best.status = Status.INFEASIBLE
            best.message = "no start met the constraints: " + evidence
        else:
            best.status = Status.STALLED
            best.message = ("the solver came to rest where the constraints are not met (a "
                            "local minimum of the violation; restarts may find a solution): "
                            + evidence)

    restarts = opts["restarts"]
    proof = None
    if mind is not None and kind == "pose" and tgt is not None:
        # the links a pose target fixes: their clearance is known before any solve
        proof = fixed_clearance(mind.check, tgt, opts["frame"],
                                _rigid(robot, opts["frame"], kind), below=mind.check.margin)
        if proof is not None and proof[0] >= mind.check.margin - TOLERANCE:
            proof = None
        if proof is not None:
            restarts = 0  # every solution collides: one start gives the candidate
    runs = multistart(attempt, starts, restarts=restarts, t0=t0, deadline=deadline,
                      keep_all=keep_all, key="violation_total", verdict=verdict)
    if defer:
        runs = [_continue_failed(runs[0], ran, run, finals, opts, prob, deadline, t0,
                                 rescue=use_rescue)]
    if not keep_all:  # the whole solve's counts: every start's
        runs[0].info["run_solves"] = runs[0].info["solves"]
        runs[0].info["solves"] = solves
        runs[0].info["phases"] = phases
    if mind is not None and not keep_all:  # the verdict on the given geometry (coal)
        best = runs[0]
        t_best = best.time
        tj = time.thread_time()
        judge(best, mind.check, reached=_reached(robot, best, user_cons, opts),
              colliding=colliding, fixed=_rigid(robot, opts["frame"], kind),
              info={"influence": mind.influence}, clearance=mind.clearance(robot, best.q))
        if proof is not None and not best.success:
            d, (link, obj) = proof
            best.status = Status.INFEASIBLE
            best.info["fixed_clearance"] = d
            best.info["fixed_pair"] = (link, obj)
            best.message = (f"every solution collides: {link} is where it is at every "
                            f"solution of this target, {d:.4g} m from {obj} (margin "
                            f"{mind.check.margin:g} m; coal)")
        phases["recheck"] += time.thread_time() - tj
        best.time = t_best
    if not keep_all and task is not None:  # a target beyond the reach bound: proven
        settle_unreachable(robot, runs[0], task, tol=opts["tol"])
    return runs


class _NearStarts(Starts):
    """Restarts drawn as the nearest of :data:`_CANDIDATES` draws to the target (by FK).

    Each restart draws ``_CANDIDATES`` configurations from the same seeded stream and keeps
    the one whose frame is nearest the target (metres, plus :data:`_ANGLE_WEIGHT` m per
    radian of rotation for a pose): ~0.3 ms per restart for fewer restarts. Measured
    (Panda, 20 restarts, interleaved with uniform draws, CPU of the thread): pose targets
    2.6 starts per target instead of 3.8 (median time the same, p90 13 ms instead of 18);
    with the benchmark scene (``scene=``) the median 38 ms instead of 53, p90 165 instead of
    443. ``solve_all`` keeps uniform draws (distinct solutions).
    """

    def __init__(self, robot: Robot, q0: ArrayLike | None, seed: int | None, *,
                 target: FArr, frame: str | None) -> None:
        super().__init__(robot, q0, seed)
        self._target = np.asarray(target, dtype=float)
        self._frame = frame

    def draw(self) -> FArr:
        """The nearest of the candidates to the target (see the class)."""
        if not self._state:
            self._state.extend([np.random.default_rng(self._seed),
                                *self._robot.sampling_bounds()])
        rng, lo, hi = self._state
        cands = rng.uniform(lo, hi, size=(_CANDIDATES, lo.shape[0]))  # the same stream as
        # _CANDIDATES draws of Starts.draw, in one call
        T = self._robot.fk_batch(cands, self._frame)
        t = self._target
        if t.shape == (4, 4):
            dp = np.linalg.norm(T[:, :3, 3] - t[:3, 3], axis=1)
            cos = (np.einsum("kij,ij->k", T[:, :3, :3], t[:3, :3]) - 1.0) / 2.0
            score = dp + _ANGLE_WEIGHT * np.arccos(np.clip(cos, -1.0, 1.0))
        else:
            score = np.linalg.norm(T[:, :3, 3] - t, axis=1)
        return np.asarray(cands[int(np.argmin(score))])


def _continue_failed(best: IKResult, ran: list[IKResult], run: Any,
                     finals: dict[int, tuple[FArr, FArr, float]], opts: dict[str, Any],
                     prob: NLPProblem, deadline: float | None, t0: float, *,
                     rescue: bool = False) -> IKResult:
    """The deferred continuation: the failed starts continued, best first, until one succeeds.

    ``best`` is the finished best run of a solve with restarts and ``ran`` every run. When
    no start succeeded, each run that stopped with a slack left is continued from its last
    point (``finals``: that point, its ``q_ref`` and penalty) with the penalty x10, up to
    ``penalty_updates`` times, in the order of their violation, until one succeeds or the
    budget ends: the same continuations as without restarts, run only for a target that no
    fresh start reached. A success replaces ``best`` (with the solve's totals); otherwise
    ``best`` stays, with the verdict of the starts. With ``rescue`` (the default plugin),
    the least violated run's continuation is rescued by ``sqpmethod`` when it fails.
    """
    if best.success or not prob.elastic or opts["penalty_updates"] <= 0:
        return best
    iterations = int(best.info.get("total_iterations", best.iterations))
    todo = sorted((r for r in ran if r.info["slack"] > opts["tol_constraints"]),
                  key=lambda r: r.info["violation_total"])
    for i, failed in enumerate(todo):
        if deadline is not None and time.perf_counter() > deadline:
            break
        q, ref, pen = finals[id(failed)]
        more: IKResult = run(q, ref, failed.q0, 10.0 * pen, opts["penalty_updates"] - 1,
                             time.perf_counter(), opts["elastic_restarts"], rescue and i == 0)
        iterations += more.iterations
        if more.success:
            more.info["continued"] = True  # a failed start, continued after the others
            return finish_best(more, starts=best.starts, t0=t0, iterations=iterations)
    best.info["total_iterations"] = iterations
    best.time = time.perf_counter() - t0
    return best


def _plugin_and_rescue(robot: Robot, opts: dict[str, Any]) -> tuple[str, bool]:
    """The plugin of this solve and whether a failed run is rescued by ``sqpmethod``.

    ``plugin=None`` (the default): ``"sqp"`` with the rescue where its loop compiles (a C
    compiler, the robot's kinematics compiled), else ``"sqpmethod"``; with
    ``plugin_options`` (``sqpmethod``'s, as before the compiled loop was the default),
    ``"sqpmethod"``. ``rescue=None``: on for the default plugin only.

    Raises:
        InvalidOptionError: ``rescue=True`` with a plugin other than ``"sqp"``.
    """
    plugin, rescue = opts["plugin"], opts["rescue"]
    default = plugin is None
    if default:
        plugin = "sqp" if (opts["plugin_options"] is None and robot.compiles
                           and compiler() is not None) else "sqpmethod"
    if rescue and plugin != "sqp":
        raise InvalidOptionError(
            f"option rescue=True takes plugin 'sqp' (or the default plugin where it is "
            f"'sqp'), got plugin {plugin!r}", option="rescue", valid=["sqp"])
    return plugin, bool(plugin == "sqp" and (default if rescue is None else rescue))


def _reached(robot: Robot, res: IKResult, cons: Sequence[Constraint], opts: dict[str, Any]
             ) -> bool:
    """The target reached within the tolerances and limits, every user constraint met."""
    return bool(res.position_error <= opts["tol"] and res.orientation_error <= opts["tol_angle"]
                and res.within_limits and all(c.violation(robot, res.q) <= opts["tol_constraints"]
                                              for c in cons))


def _rigid(robot: Robot, frame: str | None, kind: str | None) -> frozenset[str]:
    """Links at the same pose at every solution (see :func:`~.lm.collision.rigid_links`)."""
    from .lm.collision import rigid_links

    key = (frame if frame is not None else robot.tip) if kind == "pose" else None
    return robot.cached(("collision_rigid_links", key), lambda: rigid_links(robot, key))


def _package(robot: Robot, task: Any, prob: NLPProblem, cons: Sequence[Constraint], q: FArr,
             stats: dict[str, Any], start: FArr, opts: dict[str, Any], t0: float) -> IKResult:
    tr = time.thread_time()
    finite = bool(np.isfinite(q).all())
    if not finite:
        q = start.copy()
    lo, hi, free = _limits(robot)
    if not free and bool(((q >= lo) & (q <= hi)).all()):
        q, within = np.array(q, dtype=float), True  # nothing to wrap (wrap_into_limits)
    else:
        q = wrap_into_limits(robot, q)
        within = robot.within_limits(q)
    # the constraints other than the target, checked from FK
    viol = max([0.0, *(c.violation(robot, q) for c in cons)])
    pos, ang = (0.0, 0.0) if task is None else _target_errors(robot, task, q)
    reached = pos <= opts["tol"] and ang <= opts["tol_angle"]
    t_check = time.thread_time() - tr
    ok = finite and within and reached and viol <= opts["tol_constraints"]
    status = Status.CONVERGED if ok else _status(stats)
    iters = int(stats.get("iter_count", 0) or 0)
    err = math.hypot(pos, ang)
    info = {"return_status": stats.get("return_status"), "solver_success":
            bool(stats.get("success", False)), "constraint_violation": viol,
            "slack": float(stats.get("slack", 0.0)), "objective": stats.get("f"),
            "violation_total": viol + pos + ang, "plugin": prob.plugin,
            "evaluation": prob.evaluation, "solver": prob.plugin, "backend": prob.evaluation,
            "builds": prob.builds, "stats": _plain_stats(stats), "_recheck": t_check}
    if ok:
        msg = "target reached and every constraint met (checked by FK)"
    elif not within:
        msg = "outside the joint limits"
    else:
        msg = (f"solver: {stats.get('return_status')}; position error {pos:.3g} m, "
               f"orientation error {ang:.3g} rad, constraint violation {viol:.3g}")
    res = IKResult(q=q, success=ok, status=status, iterations=iters, position_error=pos,
                   orientation_error=ang, error_norm=err, within_limits=within,
                   history=History.single(q, err), time=time.perf_counter() - t0,
                   method="nlp", q0=start.copy(), info=info, message=msg)
    info["_packaged"] = time.thread_time()  # what follows until the run returns: re-checks
    return res


def _limits(robot: Robot) -> tuple[FArr, FArr, bool]:
    """The joint limits and whether a revolute joint is unlimited (then wrapped), cached."""
    def make() -> tuple[FArr, FArr, bool]:
        lo, hi = np.array(robot.lower, dtype=float), np.array(robot.upper, dtype=float)
        return lo, hi, bool((robot.revolute & ~np.isfinite(lo) & ~np.isfinite(hi)).any())

    return robot.cached(("nlp_limits",), make)  # type: ignore[no-any-return]


def _target_errors(robot: Robot, task: Any, q: FArr) -> tuple[float, float]:
    """``task.errors(robot, q)`` of the task :func:`~optik.tasks.make_task` made of the target.

    A pose target (every row, the default of ``method="nlp"``): the position error [m] and
    the rotation angle of ``R^T R_d`` [rad] as ``atan2(|skew part| / 2, (tr - 1) / 2)``
    (accurate at every angle), from one FK; other tasks: their own ``errors``.
    """
    Td = getattr(task, "target_pose", None) if task.kind == "pose" else None
    if not isinstance(Td, np.ndarray) or Td.shape != (4, 4) or not bool(
            (task.weights > 0).all()):
        return task.errors(robot, q)  # type: ignore[no-any-return]
    T = robot.fk(q, task.frame)
    pos = math.hypot(*(Td[:3, 3] - T[:3, 3]).tolist())
    (a, b, c), (d, e, f), (g, h, i) = (T[:3, :3].T @ Td[:3, :3]).tolist()
    ang = math.atan2(0.5 * math.sqrt((h - f) ** 2 + (c - g) ** 2 + (d - b) ** 2),
                     0.5 * (a + e + i - 1.0))
    return pos, ang


def _plain_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """The solver's statistics without its per-iteration arrays (kept small)."""
    return {k: v for k, v in stats.items() if k not in ("iterations", "phases")}


def _run(robot: Robot, target: ArrayLike | None, q0: ArrayLike | None, opts: dict[str, Any]
         ) -> IKResult:
    return _runs(robot, target, q0, opts, keep_all=False)[0]


def _run_all(robot: Robot, target: ArrayLike | None, q0: ArrayLike | None,
             opts: dict[str, Any]) -> list[IKResult]:
    return distinct_successes(robot, _runs(robot, target, q0, opts, keep_all=True),
                              opts["dedup_tol"])


METHOD = register(Method("nlp", OPTIONS, _run, _run_all, _ALL,
                         summary="one CasADi NLP: target and constraints hard, limits as "
                                 "bounds (the SQP loop in C with a sqpmethod rescue, "
                                 "sqpmethod or IPOPT)"))
