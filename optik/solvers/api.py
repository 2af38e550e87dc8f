"""Public entry points: :func:`solve`, :func:`solve_all`, :func:`solve_batch`, method_options.

All dispatch through the method registry (:mod:`optik.solvers.registry`); each method
validates its own options. :func:`solve_batch` runs a method's batch kernel where it has one
(``lm`` and ``auto``: the C loop over targets; ``analytic``: the compiled closed form over
targets) and :func:`solve` target by target otherwise, with one set of rules for the workers,
the targets and the starts (:mod:`optik.solvers.batch`).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from ..build._entry import c_entry
from ..exceptions import InvalidInputError, InvalidOptionError
from ..joints import default_start
from ..robot import Robot
from . import registry
from .analytic import solve_batch_analytic
from .batch import batch_starts, batch_targets, check_workers, empty_batch
from .collision import COLLISION_KEYS, refuse
from .lm import OPTIONS as LM_OPTIONS
from .lm import solve_batch_lm
from .result import BatchResult, IKResult, finish, wrap_unlimited

if TYPE_CHECKING:  # pragma: no cover
    from typing_extensions import Unpack

    from .option_types import (
        AnalyticOptions,
        AutoOptions,
        DLSOptions,
        HybridOptions,
        LMOptions,
        NewtonOptions,
        NLPOptions,
        QPOptions,
        TransposeOptions,
    )

__all__ = ["method_options", "solve", "solve_all", "solve_batch"]


def method_options(method: str, *, all_solutions: bool = False) -> dict[str, Any]:
    """The options ``method`` accepts, with their defaults.

    Args:
        method: A registered method name.
        all_solutions: The options of :func:`solve_all` instead of :func:`solve`.

    Raises:
        SolverNotFoundError: Unknown method (lists the available ones).
    """
    m = registry.get(method)
    spec = (m.all_options or m.options) if all_solutions else m.options
    return dict(spec.defaults)


def _no_thin(target: Any, q0: Any) -> None:
    """The thin path of the closed forms of a robot without one: nothing (``_install``)."""
    return None


def _no_thin_solve(target: Any, q0: Any, method: Any, **options: Any) -> None:
    """The thin default solve of an object that is not a robot: nothing (the full path)."""
    return None


def _check_robot(robot: Any) -> Robot:
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be an optik.Robot, got {type(robot).__name__}")
    return robot


# One signature per built-in method, so that an editor completes (and a type checker reads)
# each method's options (optik.solvers.option_types); the last one takes any registered name.
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["auto"] = "auto",
          q0: ArrayLike | None = None, **options: Unpack[AutoOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["lm"],
          q0: ArrayLike | None = None, **options: Unpack[LMOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["newton"],
          q0: ArrayLike | None = None, **options: Unpack[NewtonOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["dls"],
          q0: ArrayLike | None = None, **options: Unpack[DLSOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["transpose"],
          q0: ArrayLike | None = None, **options: Unpack[TransposeOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["hybrid"],
          q0: ArrayLike | None = None, **options: Unpack[HybridOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["analytic"],
          q0: ArrayLike | None = None, **options: Unpack[AnalyticOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["nlp"],
          q0: ArrayLike | None = None, **options: Unpack[NLPOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: Literal["qp"],
          q0: ArrayLike | None = None, **options: Unpack[QPOptions]) -> IKResult: ...
@overload
def solve(robot: Robot, target: ArrayLike, *, method: str,
          q0: ArrayLike | None = None, **options: Any) -> IKResult: ...


def solve(robot: Robot, target: ArrayLike, *, method: str = "auto",
          q0: ArrayLike | None = None, **options: Any) -> IKResult:
    """Solve one IK problem.

    Args:
        robot: The robot.
        target: (3,) position, (2,) planar x-y position, or (4, 4) pose of the tip (or of
            ``frame``) in the base frame [m].
        method: A registered method (:func:`optik.solvers.method_names`): ``"auto"``
            (default: the compiled ``"lm"`` loop for position and pose targets, with seeded
            restarts, a 5 ms budget and early exit; ``res.method`` says what ran),
            ``"lm"``, ``"nlp"`` (hard constraints), ``"newton"``, ``"dls"``,
            ``"transpose"``, ``"hybrid"`` or ``"analytic"`` (closed form; returns the first
            solution, see :func:`solve_all` for all).
        q0: (dof,) start (default: the middle of the joint limits, 0 where unlimited).
        **options: The method's options (:func:`method_options` lists them with their
            defaults; the README's "Solving IK" has the table of names). Iterative
            methods: ``tol`` [m] and ``tol_angle`` [rad] (a success needs the target
            reached within both; classical methods: ``tol_angle=None`` follows ``tol``, and
            ``||e|| <= max(tol, tol_angle)`` is their norm test), ``tol_q``
            (joint-increment tolerance), ``max_iter`` (alias ``max_iterations``), ``norm``
            (``"2"`` or ``"max"``),
            ``frame``, ``task`` (``"pose"``, ``"position"``, ``"orientation"``),
            ``weights`` (per component), ``error`` (``"rotvec"``, ``"cross"``,
            ``"quaternion"``, ``"rpy"``, ``"zyz"``, ``"body_twist"``), ``restarts`` (extra
            seeded random starts, stopping at the first success), ``seed`` (an integer,
            or ``None`` for a fresh one),
            ``clamp_limits`` (keep every iterate within the limits: revolute angles are
            first wrapped by multiples of 2 pi, then clipped), ``timeout`` [s] (status
            ``timeout`` with the best effort), ``history`` (keep the iterates, at most
            10,000); newton: ``singular_tol``; dls: ``damping`` (lambda or
            ``"adaptive"``); transpose: ``alpha``, ``gain`` (K), ``line_search``
            (``"armijo"``); hybrid: those and ``switch_tol``; analytic: ``limits``
            (``"flag"`` or ``"filter"``), ``phi`` (tool pitch of a planar-wrist 4R arm).
            Collision avoidance (``auto``, ``lm``; every other method refuses it, naming
            these): ``scene`` (an :class:`optik.Scene` or a list of shapes), ``margin`` [m]
            (the exact minimum signed distance a success keeps, default 0) and
            ``self_collision`` (``None``: the self pairs too whenever a scene is given;
            ``True`` alone: the self pairs only; ``False``: the scene only); ``success``
            then also means the margin holds on the exact geometry (coal), and ``info``
            carries ``min_distance`` and ``closest`` (:mod:`optik.solvers.collision`).

    Returns:
        The :class:`IKResult` (the best attempt when restarts are used).

    Raises:
        SolverNotFoundError: Unknown method (lists the available ones).
        InvalidOptionError: An option the method does not take (lists the ones it does),
            or a bad option value; ``scene`` / ``self_collision`` / ``margin`` for a method
            that cannot enforce them (lists those that can).
        ShapeError, NonFiniteError, InvalidInputError: Bad robot, target or ``q0``.
        GeometryError: A bad ``scene`` (``NoCollisionGeometryError``: a robot without
            collision geometry asked for collision avoidance).
    """
    if not options:  # the thin paths: one C call each, None for what they do not take
        if type(method) is str and method == "analytic":  # (analytic.method)
            res = (robot._analytic_one if type(robot) is Robot else
                   getattr(robot, "_analytic_one", _no_thin))(target, q0)
            if res is not None:
                return res  # type: ignore[no-any-return]
        else:  # "auto" and "lm" (lm.method.install_thin: an exact Robot's, else None)
            try:
                thin = robot._lm_thin
            except AttributeError:  # not a robot: the full path says so
                thin = _no_thin_solve
            res = thin(target, q0, method)
            if res is not None:
                return res  # type: ignore[no-any-return]
    elif type(method) is str and method != "analytic":  # "auto" / "lm", plain options: C
        try:
            thin = robot._lm_thin
        except AttributeError:
            thin = _no_thin_solve
        res = thin(target, q0, method, **options)
        if res is not None:
            return res  # type: ignore[no-any-return]
    m = registry.get(method)
    if options and not COLLISION_KEYS.isdisjoint(options) and "scene" not in m.options:
        options = refuse(method, options)
    opts = m.validate(options)
    robot = _check_robot(robot)
    return finish(robot, m.run(robot, target, q0, opts))


def solve_all(robot: Robot, target: ArrayLike, *, method: str,
              q0: ArrayLike | None = None, **options: Any) -> list[IKResult]:
    """Every distinct solution found.

    Closed form (``method="analytic"``): all solutions, labelled. Numerical methods: runs
    from ``q0`` (if given, else a seeded random start) and from ``restarts`` (default 50)
    further seeded random starts within the limits; the successful results, deduplicated
    with angles taken modulo 2 pi (``dedup_tol``, default 1e-4 rad / m).

    Args:
        robot: The robot.
        target: As for :func:`solve`.
        method: As for :func:`solve`.
        q0: Optional first start.
        **options: As for :func:`solve` (see ``method_options(method, all_solutions=True)``).

    Returns:
        The distinct solutions (possibly empty for a numerical method; for the closed form an
        unreachable target gives one result with status ``unreachable``).

    Raises:
        SolverNotFoundError: Unknown method, or one that returns a single solution only.
    """
    if method == "analytic" and not options:  # the thin path: one C call (analytic.method)
        out = (robot._analytic_all if type(robot) is Robot else
               getattr(robot, "_analytic_all", _no_thin))(target, q0)
        if out is not None:
            return out  # type: ignore[no-any-return]
    m = registry.get(method)
    if m.run_all is None:
        from ..exceptions import SolverNotFoundError

        multi = [n for n in registry.method_names() if registry.get(n).run_all is not None]
        raise SolverNotFoundError(method, multi, "this method returns one solution; "
                                  "solve_all takes one of these", kind="method for solve_all")
    if not COLLISION_KEYS.isdisjoint(options) and "scene" not in (m.all_options or m.options):
        options = refuse(method, options)
    opts = m.validate(options, all_solutions=True)
    robot = _check_robot(robot)
    return [finish(robot, r) for r in m.run_all(robot, target, q0, opts)]


def solve_batch(robot: Robot, targets: ArrayLike, *, q0: ArrayLike | None = None,
                method: str = "auto", workers: int | None = None, **options: Any
                ) -> BatchResult:
    """Solve many IK problems at once, the loop over targets in C on every core.

    Args:
        robot: The robot.
        targets: (N, 4, 4) poses or (N, 3) positions of the tip (or ``frame``) [m]; N may be
            0 (an empty result).
        q0: One (dof,) start shared by all, (N, dof) starts, or ``None`` (the default start).
        method: ``"auto"`` or ``"lm"`` run in C, ``"analytic"`` its compiled closed form
            over all targets (:func:`~optik.solvers.analytic.solve_batch_analytic`); any
            other registered method runs target by target through :func:`optik.solve`.
        workers: Threads of the C loop of ``auto`` / ``lm`` (default: the number of CPU
            cores); an integer from 1 to 1024 or ``None`` for every method (the others run
            on the calling thread). The answers do not depend on it: target ``i`` uses a seed
            derived from ``seed`` and ``i`` (as long as no target runs into a time budget:
            ``timeout`` per target is ``None`` by default here, the starts bound the work).
        **options: The method's options (for ``lm``: ``tol``, ``tol_angle``, ``max_iter``,
            ``restarts``, ``timeout`` per target, ``seed``, ``select``, ``frame``, and
            ``scene``, ``margin``, ``self_collision`` as for :func:`solve`: the result's
            ``min_distance`` and ``closest`` are then filled, coal run only for the answers
            the ball rows could not prove free).

    Returns:
        The :class:`~optik.solvers.result.BatchResult`.

    Raises:
        SolverNotFoundError: Unknown method.
        InvalidOptionError: A bad option, or ``workers`` not an integer from 1 to 1024.
        ShapeError, NonFiniteError, InvalidInputError: Bad targets or starts.
    """
    t0 = time.perf_counter()
    robot = _check_robot(robot)
    m = registry.get(method)  # an unknown method raises here, listing the registered ones
    workers = check_workers(workers)
    if not COLLISION_KEYS.isdisjoint(options) and "scene" not in m.options:
        options = refuse(method, options)
    if method == "analytic" and options.get("scene") is None and \
            not options.get("self_collision"):  # the compiled closed form, its loop in C
        opts = m.validate(options)
        return solve_batch_analytic(robot, targets, q0=q0, phi=opts["phi"], tol=opts["tol"])
    out = _batch(robot, targets, q0, method, m, workers, options, t0)
    out.q = wrap_unlimited(robot, out.q)  # as finish() does for each result of solve()
    return out


def _batch(robot: Robot, targets: ArrayLike, q0: ArrayLike | None, method: str,
           m: registry.Method, workers: int | None, options: dict[str, Any], t0: float
           ) -> BatchResult:
    """:func:`solve_batch` of every method but ``analytic`` (which wraps its own rows)."""
    arr, rows = batch_targets(targets, [(4, 4), (3,)])
    n = arr.shape[0]
    starts, shared = batch_starts(q0, n, robot.dof, default_start(robot))
    plain = method == "lm" or not ({"task", "error", "weights"} & set(options))
    if method in ("auto", "lm"):  # no time budget by default here: repeatable
        options = {"timeout": None, **options}
        if not plain and (options.get("scene") is not None or options.get("self_collision")):
            raise InvalidOptionError(
                "solve_batch with collision avoidance runs the compiled lm loop: it takes "
                "no task, error or weights options", option="scene",
                valid=list(LM_OPTIONS.names))
    if method in ("auto", "lm") and plain:
        opts = LM_OPTIONS.validate(options, method=method)
        kind = "pose" if arr.ndim == 3 else "position"
        out = solve_batch_lm(robot, rows, kind, starts, shared=shared, opts=opts,
                             workers=workers, t0=t0, original=arr)
        if out is not None:
            return out
    else:
        m.validate(options)  # a bad option fails before the first target, also for N = 0
    if n == 0:
        return empty_batch(robot.dof, method, t0)
    results = [solve(robot, arr[i], method=method, q0=starts if shared else starts[i],
                     **options) for i in range(n)]
    return BatchResult(
        np.array([r.q for r in results]).reshape(n, robot.dof),
        np.array([r.success for r in results], dtype=bool),
        np.array([r.status for r in results], dtype=object),
        np.array([r.iterations for r in results], dtype=np.int64),
        np.array([r.position_error for r in results]),
        np.array([r.orientation_error for r in results]),
        np.array([r.starts for r in results], dtype=np.int64), time.perf_counter() - t0,
        results[0].method)


if not TYPE_CHECKING:  # a call the thin LM solve answers skips the Python frame (build._entry)
    solve = c_entry(solve, Robot)
