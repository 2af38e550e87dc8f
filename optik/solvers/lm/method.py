"""The ``lm`` method: its options, one solve, many solves, and its registration.

The C loop itself is :mod:`optik.solvers.lm.compiled` (``driver.c``); here its statistics
become an :class:`~optik.solvers.result.IKResult` (one target) or the rows of a
:class:`~optik.solvers.result.BatchResult` (:func:`solve_batch_lm`, many targets). With
``scene=`` or ``self_collision=True`` (:mod:`optik.solvers.collision`) the collision build
runs (:mod:`.collision`) and every answer is judged on the exact geometry
(:func:`~optik.solvers.collision.judge`).
"""

from __future__ import annotations

import math
import os
import struct
import sys
import time
import weakref
from collections.abc import Callable
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validate import as_configuration, real_array
from ...build import BuildError, backend
from ...exceptions import InvalidInputError, InvalidOptionError, ShapeError
from ...joints import default_start
from ...robot import Robot
from ...spatial import pose_distance
from .. import options as op
from ..collision import COLLISION_OPTIONS, INFEASIBLE_AFTER, judge, requirement
from ..reach import settle_unreachable_at
from ..registry import Method, register
from ..result import BatchResult, History, IKResult, Status, finish, made_on_access
from .compiled import (
    _N_STATS,
    DIRECT_BUDGET,
    DIRECT_WORK,
    ON_DEFAULT,
    ON_FRAME,
    CompiledIK,
    cached,
    compiled_ik,
)

if TYPE_CHECKING:
    from ...collision import Clearance, CollisionCheck

__all__ = ["METHOD", "MODES", "OPTIONS", "CompiledLMResult", "install_thin", "solve_batch_lm",
           "solve_collision", "solve_with"]

FArr = NDArray[np.float64]
#: ``select`` -> the C loop's mode.
MODES = {"first": 0, "closest": 1, "manipulability": 2}
_STATUS = {0: Status.CONVERGED, 1: Status.MAX_ITERATIONS, 2: Status.TIMEOUT}
_MESSAGES = {
    Status.CONVERGED: "target reached within tol",
    Status.MAX_ITERATIONS: "no start reached the target: best effort",
    Status.TIMEOUT: "the time budget ran out before a start reached the target: best effort",
}


def _frame_name(name: str, v: Any) -> str:
    if not isinstance(v, str):
        raise InvalidOptionError(f"option {name} must be a frame name (a string), got "
                                 f"{type(v).__name__}", option=name)
    return v


OPTIONS = op.OptionSpec(
    op.Option("frame", None, op.optional(_frame_name), "driven frame (default: the tip)"),
    op.Option("tol", 1e-6, op.number(), "position tolerance [m]"),
    op.Option("tol_angle", 1e-5, op.number(), "rotation-angle tolerance [rad]"),
    op.Option("max_iter", 20, op.integer(minimum=1), "steps per start"),
    op.Option("restarts", 500, op.integer(minimum=0), "seeded random starts after q0"),
    op.Option("timeout", 0.005, op.optional(op.number()),
              "time budget of the solve [s], CPU time of the solving thread (None: the starts "
              "alone bound it)"),
    op.Option("seed", 0, op.seed, "seed of the random starts (None: a fresh one)"),
    op.Option("select", "first", op.choice(*MODES),
              "'first' solution found, 'closest' to q0, or highest 'manipulability' "
              "(the last two search until the starts or the budget are used up)"),
    *COLLISION_OPTIONS,
)


def target_vector(target: ArrayLike) -> tuple[FArr, str]:
    """The target as a C-contiguous float vector (16 row-major or 3) and its kind."""
    a = target if type(target) is np.ndarray and target.dtype == np.float64 else None
    if a is None:
        a = real_array(target, "target")  # refuses complex, text, ragged and huge integers
    if a.shape == (4, 4):
        return np.ascontiguousarray(a).reshape(16), "pose"
    if a.shape == (3,):
        return np.ascontiguousarray(a), "position"
    raise ShapeError("target", "(4, 4) pose or (3,) position", a.shape)


def start_vector(robot: Robot, q0: ArrayLike | None) -> FArr:
    """q0 as a C-contiguous (dof,) float array (its finiteness is checked in C)."""
    if q0 is None:
        return default_start(robot)
    if type(q0) is np.ndarray and q0.dtype == np.float64 and q0.shape == (robot.dof,) \
            and q0.flags.c_contiguous:
        return q0
    return np.ascontiguousarray(as_configuration(q0, robot.dof, "q0"))


def _invalid(robot: Robot, target: ArrayLike, q0: FArr, *, raise_anyway: bool = True) -> None:
    """Raise the precise error for a target or start the C check refused."""
    from ...tasks import make_task

    as_configuration(q0, robot.dof, "q0")  # raises for a non-finite start
    make_task(robot, target)  # raises for NaN, a non-rigid pose, ...
    if raise_anyway:
        raise InvalidInputError("target is not a finite position or rigid pose")


_new_result = IKResult.__new__
_new_history = History.__new__
_OUTCOME = {code: (status, status is Status.CONVERGED, _MESSAGES[status])
            for code, status in _STATUS.items()}


def _result(q: FArr, st: list[float], q0: FArr, t0: float) -> IKResult:
    code, iters, starts, pos, ang, found, _, manip, sol_iter = st
    status, success, message = _OUTCOME[int(code)]
    err = math.hypot(pos, ang)
    hist = _new_history(History)
    hist._single = (q, err)  # History.single(q, err), inlined
    # the dataclass's fields set directly: the same object as IKResult(...), ~1 us faster
    res = _new_result(IKResult)
    res.__dict__.update(
        q=q, success=success, status=status, iterations=int(iters), position_error=pos,
        orientation_error=ang, error_norm=err, within_limits=True, history=hist,
        time=time.perf_counter() - t0, method="lm", label=None, starts=int(starts), q0=q0,
        info={"solutions": int(found), "manipulability_log": manip,
              "solution_iteration": int(sol_iter), "compiled": True},
        message=message)
    return res


def solve_with(solver: CompiledIK, target: ArrayLike, td: FArr, start: FArr,
               opts: dict[str, Any], t0: float) -> IKResult:
    """One solve of ``solver``, as an :class:`IKResult`.

    ``td`` comes from :func:`target_vector`, ``start`` from :func:`start_vector`, ``opts`` is
    validated by :data:`OPTIONS`; ``t0`` is ``time.perf_counter()`` at the start.
    """
    args = (opts["max_iter"], opts["restarts"] + 1, opts["tol"], opts["tol_angle"],
            opts["timeout"] or 0.0, opts["seed"], MODES[opts["select"]])
    if solver._call is not None and 0.0 < args[4] <= DIRECT_BUDGET:  # short: the hot path
        q, st = solver._call(td, start, *args, solver.params)
    else:  # CompiledIK.solve decides where it runs (a long solve stays interruptible)
        q, st = solver.solve(td, start, max_iter=args[0], starts=args[1], tol_p=args[2],
                             tol_r=args[3], timeout=args[4], seed=args[5], mode=args[6])
    stats = st.tolist()
    if stats[0] == 3:
        _invalid(solver.robot, target, start)
    if not math.isfinite(stats[3] + stats[4]):  # squares overflow for a target beyond 1e154 m
        stats[3], stats[4] = _errors(solver, td, q)
    res = _result(q, stats, start, t0)
    if not res.success:  # a target beyond the reach bound: unreachable, proven
        settle_unreachable_at(solver.robot, res, td[[3, 7, 11]] if solver.tdim == 16 else td,
                              frame=solver.frame, tol=opts["tol"])
    return res


_DEFAULT_ARGS: tuple | None = None  # the C loop's arguments of the default options
_STATS_TAIL = struct.Struct(f"{_N_STATS + 1}d")  # the end of a thin result's _x


def thin_stats(res: CompiledLMResult) -> tuple[float, ...]:
    """The loop's statistics of a thin result (:data:`STATS`), then 1.0 or 0.0.

    The last number is 1.0 when ``"auto"`` was asked for; they are the end of its ``_x``.
    """
    return _STATS_TAIL.unpack_from(res._x, len(res._x) - _STATS_TAIL.size)


def _lm_info(res: CompiledLMResult) -> dict[str, Any]:
    """The info of a thin result (as :func:`_result` makes it), from its statistics."""
    st = thin_stats(res)
    info: dict[str, Any] = {"solutions": int(st[5]), "manipulability_log": st[7],
            "solution_iteration": int(st[8]), "compiled": True}
    if st[_N_STATS]:
        info["requested"] = "auto"
    return info


class CompiledLMResult(IKResult):
    """The :class:`IKResult` of the thin default solve, built in C (``driver.c``).

    The same fields and values as the result of the full path (:func:`_result`; equal field
    by field): the scalar ones in slots set by the C call, ``error_norm``, ``history`` and
    ``info`` made on first access from the solve's statistics (then plain attributes). A
    default solve returns the result of a call shorter than the Python objects of a whole
    result would take to make. Pickles and copies as a plain :class:`IKResult`.
    """

    __slots__ = ("_raw", "_x", "iterations", "message", "orientation_error", "position_error",
                 "q", "q0", "starts", "status", "success", "time")
    # _raw: q as the loop returned it (before any wrapping: the history's); _x: float64 bytes,
    # _raw's own memory (its base), then the loop's statistics (STATS) and 1.0 when "auto"
    # was asked for (thin_stats)
    _raw: NDArray[np.float64]
    _x: bytes
    within_limits = True
    method = "lm"
    label = None
    error_norm = made_on_access(  # type: ignore[assignment]
        lambda r: math.hypot(r.position_error, r.orientation_error), "error_norm")
    history = made_on_access(  # type: ignore[assignment]
        lambda r: History.single(r._raw, r.error_norm), "history")
    info = made_on_access(_lm_info, "info")  # type: ignore[assignment]

    def __reduce__(self) -> Any:
        return (_plain, (IKResult, {f.name: getattr(self, f.name) for f in fields(IKResult)}))


def _plain(cls: type, values: dict[str, Any]) -> IKResult:
    return cls(**values)  # type: ignore[no-any-return]


#: The slots the C call sets, in the order of driver.c's LMT_* enum.
_THIN_SLOTS = tuple(getattr(CompiledLMResult, n) for n in (
    "q", "success", "status", "iterations", "position_error", "orientation_error", "time",
    "starts", "q0", "message", "_raw", "_x"))


#: The keyword options the thin C call reads (driver.c's LMO_* enum, in its order), and the
#: names of ``select`` (in the order of :data:`MODES`).
_THIN_OPTIONS = tuple(sys.intern(n) for n in (
    "frame", "tol", "tol_angle", "max_iter", "max_iterations", "restarts", "timeout", "seed",
    "select", "q0", "method"))
_THIN_SELECTS = tuple(sys.intern(n) for n in MODES)


def _fresh_seed() -> int:
    """A fresh seed, as ``seed=None`` draws it on the Python path."""
    return op.seed("seed", None)  # type: ignore[no-any-return]


def install_thin(robot: Robot, solver: CompiledIK, frame: str | None = None) -> None:
    """Bind the thin solve of ``solver`` (one frame, one kind) and put it on the robot.

    ``robot._lm_thin(target, q0, method, **options)`` is what :func:`optik.solve` of
    ``"auto"`` / ``"lm"`` calls first (``driver.c``'s thin entry: the checks of the input and
    of the loop's plain options, the loop and the result in one C call, no lookup); it
    returns ``None`` for what it does not take, and the full path answers. The tip's solvers
    (``frame`` None) are the robot's attribute; a named frame's are in
    ``robot._lm_thin_at[frame]``, which the tip's call consults for ``frame=``. The first kind
    built is the entry and the second its partner (a target of the other shape is handed to
    it in C). Nothing on the ctypes backend, nor for a subclass of :class:`~optik.Robot` (what
    a solve does may be changed there: the full path runs).
    """
    if solver._bind_thin is None or solver._thin is not None or type(robot) is not Robot \
            or (frame is not None and frame == robot.tip):  # (the tip's call takes that)
        return
    if solver._default_start is None:
        solver._default_start = default_start(robot)
    pose = solver.tdim == 16
    frame_name = solver.frame

    # (weakly: the solver holds the bound call, whose state holds this function, and the
    # capsule between them is invisible to the garbage collector)
    ref = weakref.ref(solver)
    free = solver._free

    def finish_thin(res: IKResult, target: FArr, tol: float) -> IKResult:
        """A failed thin solve (the reach bound) or one with an angle to wrap."""
        owner = ref()
        if owner is None:  # pragma: no cover - the solver's call outlived it
            return res
        r = owner.robot
        if not res.success:  # a target beyond the reach bound: unreachable, proven
            settle_unreachable_at(r, res, target[:3, 3] if pose else target, frame=frame_name,
                                  tol=tol)
        return res if free is None else finish(r, res)

    unlimited = tuple(int(i) for i in np.flatnonzero(robot._free_revolute))
    state = (CompiledLMResult, _THIN_SLOTS, solver._default_start, solver.params,
             _default_args(), tuple(_OUTCOME[c] for c in range(3)), solver._partner,
             finish_thin, unlimited, "auto", "lm", _THIN_OPTIONS, _THIN_SELECTS,
             sys.intern(frame_name if frame is None else frame),
             robot._lm_thin_at if frame is None else None, _fresh_seed,
             (float(DIRECT_BUDGET), float(DIRECT_WORK)))
    solver._thin = solver._bind_thin(state)
    entry: Callable[..., Any] | None
    if frame is None:
        other = robot._default_ik[not pose]
        entry = robot._lm_thin
    else:
        other = cached(robot, frame, "position" if pose else "pose")
        entry = robot._lm_thin_at.get(frame)
    if other is not None and other._thin is not None and entry is other._thin:
        other._partner[0] = solver._thin
    elif frame is None:
        robot._lm_thin = solver._thin
    else:
        robot._lm_thin_at[frame] = solver._thin


ON_DEFAULT.append(install_thin)
ON_FRAME.append(install_thin)


def solve_default(robot: Robot, target: Any, q0: Any, requested: str) -> IKResult | None:
    """``optik.solve(robot, target, q0=q0)`` without options, thin, or ``None``.

    For a float64 (4, 4) or (3,) ndarray target, ``q0`` None or a float64 (dof,) ndarray, and
    the tip's compiled solver built before (its extension entries): the compiled loop's one
    call (``robot._lm_thin``, :func:`install_thin`), which checks the target and the start and
    builds the result in C, with no option validation and no cache lookup. ``None`` for
    anything else (and for input the C check refuses): then the full path runs, and says
    what is wrong. The same answer as the full path, bit for bit
    (tests/test_thin_entry_points.py).
    """
    return robot._lm_thin(target, q0, requested)  # type: ignore[no-any-return]


def _default_args() -> tuple:
    """The C loop's arguments of the default options (computed once)."""
    global _DEFAULT_ARGS
    d = OPTIONS.validate({}, method="lm")
    _DEFAULT_ARGS = (d["max_iter"], d["restarts"] + 1, d["tol"], d["tol_angle"],
                     d["timeout"], d["seed"], MODES[d["select"]])
    return _DEFAULT_ARGS


def _errors(solver: CompiledIK, td: FArr, q: FArr) -> tuple[float, float]:
    """Position [m] and rotation [rad] errors of ``q``, computed without overflow."""
    T = solver.robot.fk(q, solver.frame)
    if solver.tdim == 16:
        return pose_distance(T, td.reshape(4, 4))
    return math.hypot(*(float(a) - float(b) for a, b in zip(td, T[:3, 3], strict=True))), 0.0


def needs_c() -> str | None:
    """Why ``lm`` cannot run in this process (no C compiler), or ``None``."""
    if backend() == "casadi":
        return ("method 'lm' runs in C and this process has no C compiler (or OPTIK_COMPILE=0); "
                "method 'auto' falls back to damped least squares")
    return None


def _collision_solver(robot: Robot, frame: str | None, kind: str,
                      check_input: Callable[[], None] | None = None) -> Any:
    """The collision build for ``frame`` and ``kind``.

    Raises:
        BuildError: No C compiler (after ``check_input()``, which raises for bad input).
    """
    from .collision import cached_collision, collision_ik

    got = cached_collision(robot, frame, kind)  # a loop built before is used as is
    if got is not None:
        return got
    if backend() == "casadi":
        if check_input is not None:
            check_input()  # bad input first, precisely
        raise BuildError("collision-free IK runs in C (method 'lm') and this process has no C "
                         "compiler (or OPTIK_COMPILE=0)")
    return collision_ik(robot, frame, kind)


def _retry_seed(seed: int, index: int) -> int:
    """The seed of the second phase of a collision solve (of target ``index`` in a batch)."""
    return (seed * 6364136223846793005 + 1442695040888963407 * (index + 2)) % (2**63)


def _gave_up(stats: list[float], starts: int, give_up: float) -> bool:
    """Whether a collision run returned early for the exact check (see ``give_up``)."""
    extra = stats[_N_STATS:]
    return stats[0] == 1 and extra[3] == 1 and give_up > 0 and extra[2] >= give_up \
        and stats[2] < starts


def _bounds(solver: Any, q: FArr, packed: Any, stats: list[float]) -> FArr:
    """Per pair a lower bound of its exact distance at ``q`` for the exact check's search.

    Pairs are culled 3 cm above the rows' minimum at ``q`` (from the loop's statistics): the
    exact minimum is within the balls' excess of it, so the culled pairs' bounds still prune.
    """
    low = min(stats[_N_STATS], stats[_N_STATS + 5])
    return solver.pair_bounds(q, packed, (low if math.isfinite(low) else 0.0) + 0.03)


def solve_collision(robot: Robot, target: ArrayLike, td: FArr, kind: str, start: FArr,
                    opts: dict[str, Any], check: CollisionCheck, t0: float) -> IKResult:
    """One collision-free solve (the collision build), judged with coal.

    ``td`` and ``kind`` come from :func:`target_vector`, ``start`` from :func:`start_vector`,
    ``opts`` is validated by :data:`OPTIONS`, ``check`` is the requirement
    (:func:`~optik.solvers.collision.requirement`); ``t0`` is ``time.perf_counter()`` at the
    start.

    Two phases at most: the C loop returns early when ``give_up`` starts in a row reached
    the target only in collision by the ball rows (conservative by up to the balls' excess);
    its best candidate is then checked exactly, and only if coal finds it colliding too does
    the loop go on, with the remaining starts and budget, from another seed.
    """
    from .collision import COLLISION_PARAMS, pack_rows

    solver = _collision_solver(robot, opts["frame"], kind, lambda: _invalid(
        robot, target, start, raise_anyway=False))
    packed = pack_rows(check.approximate(), solver.rigid)
    par = solver.with_margin(check.margin)
    total = opts["restarts"] + 1
    budget = opts["timeout"] or 0.0
    args = {"max_iter": opts["max_iter"], "tol_p": opts["tol"], "tol_r": opts["tol_angle"],
            "mode": MODES[opts["select"]], "col": packed.data}
    q, st = solver.solve(td, start, starts=total, timeout=budget, seed=opts["seed"],
                         params=par, **args)
    stats = st.tolist()
    if stats[0] == 3:
        _invalid(robot, target, start)
    bounds = _bounds(solver, q, packed, stats)
    clr = check.verify(q, bounds) if _gave_up(stats, total, COLLISION_PARAMS["give_up"]) \
        else None
    if clr is not None and not clr.free:
        used = time.perf_counter() - t0
        if not budget or used < budget:
            seed2 = _retry_seed(opts["seed"], -1)
            first = robot.random_configurations(1, rng=seed2)[0]
            q2, st2 = solver.solve(td, first, starts=total - int(stats[2]),
                                   timeout=max(budget - used, 1e-6) if budget else 0.0,
                                   seed=seed2, params=solver.tuned(margin=check.margin,
                                                                   give_up=0), **args)
            s2 = st2.tolist()
            s2[1] += stats[1]
            s2[2] += stats[2]
            s2[_N_STATS + 2] += stats[_N_STATS + 2]
            s2[_N_STATS + 4] += stats[_N_STATS + 4]
            if s2[0] == 0 or s2[_N_STATS + 3] == 1 or stats[_N_STATS + 3] != 1:
                q, stats = q2, s2  # else the first phase's candidate stays the answer
                bounds, clr = _bounds(solver, q, packed, stats), None
            else:
                stats[1], stats[2] = s2[1], s2[2]
                stats[_N_STATS + 2], stats[_N_STATS + 4] = s2[_N_STATS + 2], s2[_N_STATS + 4]
                stats[0] = s2[0]
    base, extra = stats[:_N_STATS], stats[_N_STATS:]
    if not math.isfinite(base[3] + base[4]):
        base[3], base[4] = _errors(solver, td, q)
    res = _result(q, base, start, t0)
    approx_min, _, colliding, candidate, evals, rigid_min, _ = extra
    judge(res, check, reached=base[0] == 0 or candidate == 1, colliding=int(colliding),
          bounds=bounds, fixed=solver.rigid, clearance=clr,
          info={"approx_min_distance": min(approx_min, rigid_min),
                "collision_evaluations": int(evals)})
    res.time = time.perf_counter() - t0
    return res


def _run(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
         ) -> IKResult:
    t0 = time.perf_counter()
    td, kind = target_vector(target)
    start = start_vector(robot, q0)
    if opts["scene"] is not None or opts["self_collision"]:
        check = requirement(robot, opts)
        if check is not None:
            return solve_collision(robot, target, td, kind, start, opts, check, t0)
    if cached(robot, opts["frame"], kind) is None and backend() == "casadi":
        _invalid(robot, target, start, raise_anyway=False)  # bad input first, precisely
        raise BuildError(needs_c() or "")
    solver = cached(robot, opts["frame"], kind) or compiled_ik(robot, opts["frame"], kind)
    return solve_with(solver, target, td, start, opts, t0)


METHOD = register(Method("lm", OPTIONS, _run,
                         summary="compiled Levenberg-Marquardt loop with restarts, in C",
                         requires=needs_c))


def solve_batch_lm(robot: Robot, targets: FArr, kind: str, starts: FArr, *, shared: bool,
                   opts: dict[str, Any], workers: int | None, t0: float,
                   original: ArrayLike) -> BatchResult | None:
    """Many targets through the C loop, or ``None`` where it cannot be built here.

    With ``scene=`` / ``self_collision=True`` in ``opts``: the collision build, each answer
    judged as :func:`~optik.solvers.collision.judge` does (coal only where the ball rows do
    not prove the margin), and the result's ``min_distance`` / ``closest`` filled.

    Args:
        robot: The robot.
        targets: (N, 16) row-major poses or (N, 3) positions, C-contiguous float64.
        kind: ``"pose"`` or ``"position"``.
        starts: One (dof,) start (``shared``) or (N, dof) starts, C-contiguous float64.
        shared: Whether ``starts`` is one start for all.
        opts: The options, validated by :data:`OPTIONS`.
        workers: Threads (``None``: the number of CPU cores).
        t0: ``time.perf_counter()`` at the start of the batch.
        original: The targets as given (for the precise error of a bad one).

    Raises:
        ShapeError, NonFiniteError, InvalidInputError: A bad target or start.
        BuildError: Collision avoidance asked for without a C compiler.
    """
    check = requirement(robot, opts)
    if check is not None:
        return _batch_collision(robot, targets, kind, starts, shared=shared, opts=opts,
                                workers=workers, t0=t0, original=original, check=check)
    if backend() == "casadi":
        return None
    try:
        solver = compiled_ik(robot, opts["frame"], kind)
    except BuildError:
        return None
    Q, S = solver.batch(targets, starts, shared_start=shared, max_iter=opts["max_iter"],
                        starts=opts["restarts"] + 1, tol_p=opts["tol"],
                        tol_r=opts["tol_angle"], timeout=opts["timeout"] or 0.0,
                        seed=opts["seed"], mode=MODES[opts["select"]],
                        workers=workers or os.cpu_count() or 1)
    bad = np.flatnonzero(S[:, 0] == 3)
    if bad.size:
        _invalid(robot, np.asarray(original)[bad[0]], starts if shared else starts[bad[0]])
    codes = S[:, 0].astype(int)
    status = np.array([_STATUS[c] for c in codes], dtype=object)
    failed = np.flatnonzero(codes != 0)
    if failed.size:  # targets beyond the reach bound: unreachable, proven
        p = targets[failed][:, [3, 7, 11]] if kind == "pose" else targets[failed]
        far = np.linalg.norm(p, axis=1) > robot.reach(opts["frame"]) + opts["tol"]
        status[failed[far]] = Status.UNREACHABLE
    return BatchResult(Q, codes == 0, status, S[:, 1].astype(np.int64), S[:, 3].copy(),
                       S[:, 4].copy(), S[:, 2].astype(np.int64), time.perf_counter() - t0,
                       "lm")


def _batch_collision(robot: Robot, targets: FArr, kind: str, starts: FArr, *, shared: bool,
                     opts: dict[str, Any], workers: int | None, t0: float,
                     original: ArrayLike, check: CollisionCheck) -> BatchResult:
    """:func:`solve_batch_lm` with collision avoidance.

    The phases of :func:`solve_collision`, target by target where needed.
    """
    from .collision import COLLISION_PARAMS, pack_rows

    solver = _collision_solver(robot, opts["frame"], kind)
    packed = pack_rows(check.approximate(), solver.rigid)
    total = opts["restarts"] + 1
    budget = opts["timeout"] or 0.0
    Q, S = solver.batch(targets, starts, shared_start=shared, max_iter=opts["max_iter"],
                        starts=total, tol_p=opts["tol"],
                        tol_r=opts["tol_angle"], timeout=budget,
                        seed=opts["seed"], mode=MODES[opts["select"]],
                        workers=workers or os.cpu_count() or 1,
                        params=solver.with_margin(check.margin), col=packed.data)
    bad = np.flatnonzero(S[:, 0] == 3)
    if bad.size:
        _invalid(robot, np.asarray(original)[bad[0]], starts if shared else starts[bad[0]])
    verdicts: dict[int, Clearance] = {}  # target -> its exact clearance, where coal ran
    for i in range(len(S)):
        stats = S[i].tolist()
        if not _gave_up(stats, total, COLLISION_PARAMS["give_up"]):
            continue
        clr = check.verify(Q[i], _bounds(solver, Q[i], packed, stats))
        if clr.free:
            verdicts[i] = clr
            continue
        seed2 = _retry_seed(opts["seed"], i)
        q2, st2 = solver.solve(targets[i], robot.random_configurations(1, rng=seed2)[0],
                               max_iter=opts["max_iter"], starts=total - int(stats[2]),
                               tol_p=opts["tol"], tol_r=opts["tol_angle"],
                               timeout=max(budget - stats[6], 1e-6) if budget else 0.0,
                               seed=seed2, mode=MODES[opts["select"]],
                               params=solver.tuned(margin=check.margin, give_up=0),
                               col=packed.data)
        for k in (1, 2, _N_STATS + 2, _N_STATS + 4):
            st2[k] += stats[k]
        if st2[0] == 0 or st2[_N_STATS + 3] == 1:
            Q[i], S[i] = q2, st2
        else:  # the first phase's candidate stays the answer
            S[i, [0, 1, 2, _N_STATS + 2, _N_STATS + 4]] = st2[[0, 1, 2, _N_STATS + 2,
                                                              _N_STATS + 4]]
            verdicts[i] = clr
    codes = S[:, 0].astype(int)
    status = np.array([_STATUS[c] for c in codes], dtype=object)
    base = _N_STATS
    rigid_min = S[:, base + 5]
    use_rigid = rigid_min < S[:, base]
    min_d = np.where(use_rigid, rigid_min, S[:, base])
    pair = np.where(use_rigid, S[:, base + 6], S[:, base + 1]).astype(np.int64)
    colliding = S[:, base + 2].astype(np.int64)
    closest = np.array([packed.pairs[k] if k >= 0 else None for k in pair.tolist()] + [()],
                       dtype=object)[:-1]
    # proven free where the C loop said converged and the rows of the links rigid with the
    # target clear the margin too; coal decides every other answer that reaches the target
    proven = (codes == 0) & (rigid_min >= check.margin)
    success = proven.copy()
    for i in np.flatnonzero(~proven & ((codes == 0) | (S[:, base + 3] == 1))).tolist():
        if i in verdicts:
            clr = verdicts[i]
        else:
            clr = check.verify(Q[i], _bounds(solver, Q[i], packed, S[i].tolist()))
        min_d[i], closest[i] = clr.min_distance, clr.closest
        if clr.free:
            success[i], status[i] = True, Status.CONVERGED
        else:
            decided = clr.closest is not None and clr.closest[0] in solver.rigid and \
                clr.closest[1] not in check.collision
            if decided or colliding[i] >= INFEASIBLE_AFTER:
                status[i] = Status.INFEASIBLE
            elif status[i] is Status.CONVERGED:
                status[i] = Status.STALLED
    out = BatchResult(Q, success, status, S[:, 1].astype(np.int64), S[:, 3].copy(),
                      S[:, 4].copy(), S[:, 2].astype(np.int64), time.perf_counter() - t0, "lm")
    out.min_distance, out.closest = min_d, closest
    return out
