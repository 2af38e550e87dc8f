"""The ``analytic`` method: closed-form IK, every solution checked by the robot's own FK.

The closed forms themselves are the rest of this package (chosen by the kinematic structure
of the robot's DH table). The fast path evaluates the robot's compiled closed form
(:mod:`.compiled`: every branch, its FK check, the wrapping into the limits, the deduplication
and the choice of the closest or first solution, in one C call) and only wraps the valid rows
as :class:`IKResult` objects here. Where no branch is valid (an unreachable target, or an FK
check that fails) the numpy closed form (:func:`.solve.analytic_solve`) gives the best effort
and the message. (This module was ``optik.solvers.closed_form``, which still imports.)

Options: ``limits`` (``"flag"`` or ``"filter"`` the solutions outside the joint limits),
``phi`` (tool pitch of a planar-wrist 4R arm), ``tol`` [m] and ``tol_angle`` [rad] (the FK
check of every solution, position and orientation; ``tol_angle=None``: ``tol``). With ``q0``,
:func:`optik.solve` returns the solution nearest to ``q0`` (Euclidean, revolute angles shifted
by whole turns to the representative nearest to ``q0`` within the limits; an unlimited joint's
angle is then wrapped to (-pi, pi], as in every result), and the free
joint of a continuous family (a wrist or shoulder singularity) is taken from ``q0``; without
it, the first solution within the limits (else the first) and free joints at 0. Results of a
continuous family carry ``info["continuous"] = True`` and ``info["free_joint"]`` (the
0-based index of the arbitrary joint, or a tuple of them).
"""

from __future__ import annotations

import math
import time
from dataclasses import fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..._validate import as_configuration
from ...joints import default_start, wrap_into_limits
from ...robot import Robot
from ...tasks import make_task
from .. import options as op
from ..collision import COLLISION_OPTIONS, judge, requirement
from ..registry import Method, register
from ..result import History, IKResult, Status
from ._base import AnalyticOutcome
from .compiled import INFO, closed_form, unreachable
from .solve import analytic_solve, check_pitch

__all__ = ["METHOD", "ClosedFormResult"]

OPTIONS = op.OptionSpec(
    op.Option("limits", "flag", op.choice("flag", "filter"),
              "'flag' solutions outside the joint limits, or 'filter' them out"),
    op.Option("phi", None, op.anything, "tool pitch [rad] (planar-wrist 4R arms only)"),
    op.Option("tol", 1e-9, op.number(), "FK check of every solution: position [m]"),
    op.Option("tol_angle", None, op.optional(op.number()),
              "FK check of every solution: rotation angle [rad] (None: tol)"),
).extend(*COLLISION_OPTIONS)


def _tol_angle(opts: dict[str, Any]) -> float:
    """The orientation tolerance of the FK check [rad] (``tol`` when not given)."""
    return float(opts["tol"] if opts["tol_angle"] is None else opts["tol_angle"])


def _results(robot: Robot, target: ArrayLike, opts: dict[str, Any],
             out: tuple[Any, ...] | None = None) -> list[IKResult]:
    """The slow path: the numpy closed form, each solution checked by a task's FK call.

    ``out``: an evaluation of the compiled closed form (:func:`_evaluate`) in which no branch
    is valid; where the compiled diagnostics say why (:func:`.compiled.unreachable`), the
    unreachable result's message and best effort come from them instead.
    """
    t0 = time.perf_counter()
    made = None if out is None or out[3][0] != -1 else unreachable(robot, out[0], out[1],
                                                                   out[2])
    outcome = AnalyticOutcome([], False, made[0], made[1]) if made is not None else \
        analytic_solve(robot, target, phi=opts["phi"])
    task = make_task(robot, target)  # for the independent FK check of every solution
    bound = task.bind(robot, jacobian="geometric")
    elapsed = time.perf_counter() - t0

    def evidence(q: np.ndarray) -> tuple[float, float, float]:
        e, _, T = bound.call(q)  # one compiled call: error and pose
        pos, ang = task.pose_errors(T)
        return pos, ang, float(np.linalg.norm(e))

    if not outcome.reachable:
        q = outcome.best_effort if outcome.best_effort is not None else default_start(robot)
        pos, ang, en = evidence(q)
        return [IKResult(q=q, success=False, status=Status.UNREACHABLE, iterations=0,
                         position_error=pos, orientation_error=ang, error_norm=en,
                         within_limits=robot.within_limits(q),
                         history=History(q[None, :].copy(), np.array([en])),
                         time=elapsed, method="analytic", message=outcome.message,
                         info={"closed_form": True, **({"compiled": True} if made else {})})]
    results: list[IKResult] = []
    for sol in outcome.solutions:
        q = wrap_into_limits(robot, np.asarray(sol.q, dtype=float))
        within = robot.within_limits(q)
        if opts["limits"] == "filter" and not within:
            continue
        pos, ang, en = evidence(q)
        reached = pos <= opts["tol"] and ang <= _tol_angle(opts)
        info: dict[str, Any] = {"closed_form": True}
        if sol.singular:
            info["singular"] = sol.singular
        if not reached:
            info["fk_check_failed"] = True
        results.append(IKResult(
            q=q, success=reached and within,
            status=Status.CONVERGED if reached else Status.STALLED, iterations=0,
            position_error=pos, orientation_error=ang, error_norm=en, within_limits=within,
            history=History(q[None, :].copy(), np.array([en])),
            time=elapsed, method="analytic", label=sol.label, info=info,
            message=outcome.message or ("" if within else "outside the joint limits")))
    return results


# ---------------------------------------------------------------------------- fast path
_new = object.__new__
_zeros: dict[int, np.ndarray] = {}
_pars: dict[tuple, np.ndarray] = {}


class _Lazy:
    """A field computed on first access from the result's shared row (then kept in ``_d``).

    The Python reference of the fields; where the closed form's library has the CPython
    entry points, the C descriptors of ``thin.c`` (:func:`_fast_fields`) take their place:
    the same values, read in C, the same ``_d`` for what is set or cached.
    """

    __slots__ = ("fn", "name")

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self.name = fn.__name__

    def __get__(self, obj: Any, cls: Any = None) -> Any:
        if obj is None:
            return self
        try:
            d = obj._d
        except AttributeError:
            d = obj._d = {}
        try:
            return d[self.name]
        except KeyError:
            v = d[self.name] = self.fn(obj)
            return v

    def __set__(self, obj: Any, value: Any) -> None:
        try:
            obj._d[self.name] = value
        except AttributeError:
            obj._d = {self.name: value}


class _LazyQ(_Lazy):
    """:class:`_Lazy` for ``q``, kept in its own slot ``_q`` (the field every user reads)."""

    __slots__ = ()

    def __get__(self, obj: Any, cls: Any = None) -> Any:
        if obj is None:
            return self
        try:
            return obj._q
        except AttributeError:
            v = obj._q = self.fn(obj)
            return v

    def __set__(self, obj: Any, value: Any) -> None:
        obj._q = value


_NI = len(INFO)  # columns of a compiled info row


class ClosedFormResult(IKResult):
    """An :class:`IKResult` of a verified closed-form solution, its fields made on access.

    The same fields as every result, read on first access from the outputs of the compiled
    closed form it came from (a closed-form solve is so short that building 16 fields for
    each of 8 solutions would cost more than the solve itself). Made by the ``analytic``
    method (by the thin C entry points of ``thin.c``, or by the Python path here, the same
    way); pickles (and copies) as a plain :class:`IKResult`. Where a closed form's library has
    the CPython entry points, the fields are read in C (``thin.c``'s descriptors: ``q`` a
    view of the row, made once; a read costs about what a plain attribute's does); the
    Python functions here are their reference (:data:`REFERENCE_FIELDS`). A field set on a
    result is kept (``_d``, ``q`` in ``_q``) and read back as set.
    """

    __slots__ = ("_d", "_i", "_q", "_s")
    # _s = (A, closed form, elapsed [s], q0, message, message outside the limits), shared by
    # the results of one call: row _i of A is [q (dof), info row (compiled.INFO: valid,
    # within, pos, ang, label, bits, dist, ...)]; _d: the fields set or cached (made on need),
    # _q: q (cached or set)
    _s: tuple[Any, ...]
    _i: int
    _d: dict[str, Any]
    _q: np.ndarray
    status = Status.CONVERGED
    iterations = 0
    starts = 1
    method = "analytic"

    @_LazyQ
    def q(self) -> np.ndarray:  # type: ignore[override]
        """``q``, from the compiled outputs (see :class:`IKResult`)."""
        return self._s[0][self._i, :-_NI]

    @_Lazy
    def success(self) -> bool:  # type: ignore[override]
        """``success``, from the compiled outputs (see :class:`IKResult`)."""
        return bool(self._s[0][self._i, 1 - _NI] == 1.0)

    @_Lazy
    def within_limits(self) -> bool:  # type: ignore[override]
        """``within_limits``, from the compiled outputs (see :class:`IKResult`)."""
        return bool(self._s[0][self._i, 1 - _NI] == 1.0)

    @_Lazy
    def position_error(self) -> float:  # type: ignore[override]
        """``position_error``, from the compiled outputs (see :class:`IKResult`)."""
        return float(self._s[0][self._i, 2 - _NI])

    @_Lazy
    def orientation_error(self) -> float:  # type: ignore[override]
        """``orientation_error``, from the compiled outputs (see :class:`IKResult`)."""
        return float(self._s[0][self._i, 3 - _NI])

    @_Lazy
    def error_norm(self) -> float:  # type: ignore[override]
        """``error_norm``, from the compiled outputs (see :class:`IKResult`)."""
        row = self._s[0][self._i]
        p, a = float(row[2 - _NI]), float(row[3 - _NI])
        return math.sqrt(p * p + a * a)

    @_Lazy
    def label(self) -> str:  # type: ignore[override]
        """``label``, from the compiled outputs (see :class:`IKResult`)."""
        return self._s[1].labels[int(self._s[0][self._i, 4 - _NI])]  # type: ignore[no-any-return]

    @_Lazy
    def time(self) -> float:  # type: ignore[override]
        """``time``, from the compiled outputs (see :class:`IKResult`)."""
        return self._s[2]  # type: ignore[no-any-return]

    @_Lazy
    def q0(self) -> Any:  # type: ignore[override]
        """``q0``, from the compiled outputs (see :class:`IKResult`)."""
        return self._s[3]

    @_Lazy
    def message(self) -> str:  # type: ignore[override]
        """``message``, from the compiled outputs (see :class:`IKResult`)."""
        s = self._s
        return s[4] if s[0][self._i, 1 - _NI] == 1.0 else s[5]  # type: ignore[no-any-return]

    @_Lazy
    def history(self) -> History:  # type: ignore[override]
        """``history``, from the compiled outputs (see :class:`IKResult`)."""
        return History.single(self.q, self.error_norm)

    @_Lazy
    def info(self) -> dict[str, Any]:  # type: ignore[override]
        """``closed_form``, ``compiled``; ``singular``, ``continuous``, ``free_joint``."""
        return _info(self._s[1], int(self._s[0][self._i, 5 - _NI]))

    def __reduce__(self) -> Any:
        return (_plain, (IKResult, {f.name: getattr(self, f.name) for f in fields(IKResult)}))


def _plain(cls: type, values: dict[str, Any]) -> IKResult:
    return cls(**values)


#: The fields of :class:`ClosedFormResult` read in C where the library has the CPython entry
#: points: name -> (kind, cached) of ``thin.c``'s ``optik_cf_lazy`` (``CF_K_*``: 0 the row's
#: q, a view; 1 its "within" flag; 2, 3 its errors; 4 their norm; 5 its label; 6, 7, 8 the
#: call's time, q0 and message; 9 the field's Python function). Cached: kept in ``_d``
#: (``q`` in its slot ``_q``).
_FIELDS = {"q": (0, True), "success": (1, False), "within_limits": (1, False),
           "position_error": (2, False), "orientation_error": (3, False),
           "error_norm": (4, False), "label": (5, False), "time": (6, False),
           "q0": (7, False), "message": (8, False), "history": (9, True), "info": (9, True)}
#: The Python fields (:class:`_Lazy`), the reference of the C ones.
REFERENCE_FIELDS: dict[str, _Lazy] = {n: vars(ClosedFormResult)[n] for n in _FIELDS}
_fast = [False]


def _fast_fields(make: Any) -> None:
    """Put the C field descriptors (``make``: ``thin.c``'s ``optik_cf_lazy``) on the class.

    Once per process (every library's descriptors read any robot's rows: the row's width
    says its ``dof``); the results made before read the same ``_d``.
    """
    if _fast[0]:
        return
    slots = (ClosedFormResult._s, ClosedFormResult._i, ClosedFormResult._d, ClosedFormResult._q)
    made = {n: make(ClosedFormResult, n, REFERENCE_FIELDS[n].fn, kind, cache, slots)
            for n, (kind, cache) in _FIELDS.items()}
    for n, d in made.items():
        setattr(ClosedFormResult, n, d)
    _fast[0] = True


def _evaluate(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any],
              mode: float) -> tuple[Any, np.ndarray, np.ndarray, list[float], Any] | None:
    """One call of the compiled closed form: ``(cf, Q, info, best as a list, best)``.

    ``None`` where it cannot evaluate (a target or ``q0`` the slow path refuses precisely);
    ``best[0] < 0`` where no branch is valid (-1) or an input is not finite (-2).
    """
    cf = closed_form(robot)
    if cf.entries is not None and _THIN_ALL not in vars(robot):
        _install(robot, cf)
    phi = opts["phi"]
    st = cf.structure
    if phi is not None or st.target == "pitch":
        phi = check_pitch(st, robot.name, phi)
    x = target
    if not (type(x) is np.ndarray and x.dtype == np.float64
            and x.shape == ((4, 4) if st.pose else (3,))):
        if isinstance(x, np.ndarray) and x.dtype.kind not in "fiu":
            return None  # complex, text, objects: the slow path refuses them precisely
        try:
            x = np.asarray(target, dtype=float)
        except (TypeError, ValueError, OverflowError):
            return None  # the slow path raises the precise error
        if st.target == "planar" and x.shape == (2,):
            x = np.array([x[0], x[1], 0.0])
        if x.shape != ((4, 4) if st.pose else (3,)):
            return None  # the slow path raises the shape error
    dof = robot.dof
    if q0 is None:
        start = _zeros.get(dof)
        if start is None:
            start = _zeros[dof] = np.zeros(dof)
    else:
        start = as_configuration(q0, dof, "q0")
    key = (mode, opts["tol"], phi, opts["tol_angle"])
    par = _pars.get(key)
    if par is None:
        if len(_pars) > 256:
            _pars.clear()
        par = _pars[key] = np.array([mode, float(opts["tol"]), 0.0 if phi is None else phi,
                                     _tol_angle(opts)])
    Q, info, best = (cf.closest if mode else cf.function)(x, start, par)
    return cf, Q, info, best.tolist(), best


#: The robot attributes that hold the thin entry points (see :func:`_install`).
_THIN_ALL, _THIN_ONE = "_analytic_all", "_analytic_one"


def _install(robot: Robot, cf: Any) -> None:
    """Put the thin C entry points of ``cf`` on the robot, bound to their constants.

    ``robot._analytic_all(target, q0)`` and ``robot._analytic_one(target, q0)`` (``thin.c``)
    are what :func:`optik.solve_all` / :func:`optik.solve` with ``method="analytic"`` and no
    option call first: one C call that checks the target and the start, evaluates the
    closed form and builds the :class:`ClosedFormResult` s with the defaults of
    :data:`OPTIONS`; ``None`` (anything else) sends the call down the Python path. An
    attribute of the robot, so no per-call cache lookup.
    """
    bind = cf.entries[2]
    _fast_fields(cf.entries[3])
    d = OPTIONS.validate({}, method="analytic")
    tol = float(d["tol"])
    tol_angle = _tol_angle(d)
    nb = cf.n_branches
    msgs = tuple(f"{n} solution{'s' if n != 1 else ''}" for n in range(nb + 1))
    first = np.array([0.0, tol, 0.0, tol_angle])
    near = np.array([1.0, tol, 0.0, tol_angle])
    out = "; outside the joint limits (no solution within them)"
    slots = (ClosedFormResult._s, ClosedFormResult._i)
    state_all = (ClosedFormResult, slots, cf, first, msgs,
                 tuple(m + "; outside the joint limits" for m in msgs))
    state_one = (ClosedFormResult, slots, cf, first, near,
                 "the closed-form solution nearest to q0",
                 "the closed-form solution nearest to q0" + out,
                 "the first closed-form solution", "the first closed-form solution" + out)
    setattr(robot, _THIN_ONE, bind(1, state_one))
    setattr(robot, _THIN_ALL, bind(0, state_all))


def _info(cf: Any, bits: int) -> dict[str, Any]:
    inf: dict[str, Any] = {"closed_form": True, "compiled": True}
    if bits:
        note, free, continuous = cf.notes(bits)
        if note:
            inf["singular"] = note
        if continuous:
            inf["continuous"] = True
            inf["free_joint"] = free[0] if len(free) == 1 else free
    return inf


def _judged(robot: Robot, target: ArrayLike, opts: dict[str, Any], check: Any
            ) -> tuple[list[IKResult], bool]:
    """Every closed-form solution judged by coal: ``(results, whether any is free)``.

    The closed form gives every solution of the target; when each of them collides (and
    none is one member of a continuous family, whose other members were not checked),
    every solution collides: each is then ``infeasible``, with its own clearance as the
    evidence.
    """
    t0 = time.perf_counter()
    sols = [_plain(IKResult, {f.name: getattr(r, f.name) for f in fields(IKResult)})
            for r in _run_all(robot, target, None, {**opts, "limits": "flag", "scene": None,
                                                    "self_collision": None})]
    for r in sols:
        r.info = dict(r.info)
        judge(r, check, reached=r.success)
    free = any(r.success for r in sols)
    proven = bool(sols) and not any(r.info.get("continuous") for r in sols)
    reached = [r for r in sols if r.status is not Status.UNREACHABLE]
    if not free and proven and reached:
        n = len(reached)
        for r in reached:
            r.status = Status.INFEASIBLE
            r.info["colliding_solutions"] = n
            r.message = (f"every closed-form solution collides or leaves the limits ({n} "
                         f"solution(s)): this one at min distance {r.info['min_distance']:.4g}"
                         f" m ({' - '.join(r.info['closest'] or ())}), margin "
                         f"{check.margin:g} m (coal)")
    for r in sols:
        r.time = time.perf_counter() - t0
    return sols, free


def _run_scene(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any],
               check: Any) -> IKResult:
    """The collision-free solution nearest to ``q0`` (else the first), or the clearest one."""
    sols, free = _judged(robot, target, opts, check)
    if free:
        good = [r for r in sols if r.success]
        if q0 is None:
            return good[0]
        start = as_configuration(q0, robot.dof, "q0")
        return min(good, key=lambda r: float(np.linalg.norm(r.q - start)))
    return max(sols, key=lambda r: r.info.get("min_distance", -math.inf))


def _run(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
         ) -> IKResult:
    check = requirement(robot, opts)
    if check is not None:
        return _run_scene(robot, target, q0, opts, check)
    t0 = time.perf_counter()
    out = _evaluate(robot, target, q0, opts, 0.0 if q0 is None else 1.0)
    if out is None or out[3][0] < 0:
        sols = _results(robot, target, opts, out)
        if not sols:  # every solution filtered out: report the first one, flagged
            return _results(robot, target, {**opts, "limits": "flag"})[0]
        return sols[0]
    cf, _Q, info, b, best = out
    r = info[int(b[0])].tolist()
    within = r[1] == 1.0
    msg = "the closed-form solution nearest to q0" if q0 is not None else \
        "the first closed-form solution"
    if not within:
        msg += "; outside the joint limits (no solution within them)"
    res = _new(ClosedFormResult)
    res._s = (np.concatenate([best[1:], info[int(b[0])]])[None], cf, time.perf_counter() - t0,
              q0, msg, msg)
    res._i = 0
    return res


def _run_all(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
             ) -> list[IKResult]:
    check = requirement(robot, opts)
    if check is not None:
        sols, free = _judged(robot, target, opts, check)
        if free and opts["limits"] == "filter":
            return [r for r in sols if r.success]
        return sols  # flagged: the colliding ones are the evidence
    t0 = time.perf_counter()
    out = _evaluate(robot, target, q0, opts, 0.0)
    if out is None or out[3][0] < 0:
        return _results(robot, target, opts, out)
    cf, Q, info, _b, _best = out
    keep = opts["limits"] == "filter"
    rows = [(i, r) for i, r in enumerate(info.tolist())
            if r[0] == 1.0 and (r[1] == 1.0 or not keep)]
    n = len(rows)
    msg = f"{n} solution{'s' if n != 1 else ''}"
    results: list[IKResult] = []
    keep_rows = [i for i, _ in rows]
    shared = (np.concatenate([Q[keep_rows], info[keep_rows]], axis=1), cf,
              time.perf_counter() - t0, q0, msg, msg + "; outside the joint limits")
    for k in range(n):
        res = _new(ClosedFormResult)
        res._s, res._i = shared, k
        results.append(res)
    return results


METHOD = register(Method("analytic", OPTIONS, _run, _run_all,
                         summary="closed form: every solution, labelled by branch"))
