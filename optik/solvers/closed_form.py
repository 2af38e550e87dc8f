"""The ``analytic`` method: closed-form IK, every solution checked by the robot's own FK.

The closed forms themselves live in :mod:`optik.solvers.analytic` (chosen by the kinematic
structure of the robot's DH table). The fast path evaluates the robot's compiled closed form
(:mod:`optik.solvers.analytic.compiled`: every branch, its FK check, the wrapping into the
limits, the deduplication and the choice of the closest or first solution, in one C call) and
only wraps the valid rows as :class:`IKResult` objects here. Where no branch is valid (an
unreachable target, or an FK check that fails) the numpy closed form
(:func:`~optik.solvers.analytic.analytic_solve`) gives the best effort and the message.

Options: ``limits`` (``"flag"`` or ``"filter"`` the solutions outside the joint limits),
``phi`` (tool pitch of a planar-wrist 4R arm), ``tol`` (the FK check). With ``q0``,
:func:`optik.solve` returns the solution nearest to ``q0`` (Euclidean, revolute angles shifted
by whole turns to the representative nearest to ``q0`` within the limits), and the free
joint of a continuous family (a wrist or shoulder singularity) is taken from ``q0``; without
it, the first solution within the limits (else the first) and free joints at 0. Results of a
continuous family carry ``info["continuous"] = True`` and ``info["free_joint"]`` (the
0-based index of the arbitrary joint, or a tuple of them).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_configuration
from ..joints import default_start, wrap_into_limits
from ..robot import Robot
from ..tasks import make_task
from . import options as op
from .registry import Method, register
from .result import History, IKResult, Status

__all__ = ["METHOD", "ClosedFormResult"]

OPTIONS = op.OptionSpec(
    op.Option("limits", "flag", op.choice("flag", "filter"),
              "'flag' solutions outside the joint limits, or 'filter' them out"),
    op.Option("phi", None, op.anything, "tool pitch [rad] (planar-wrist 4R arms only)"),
    op.Option("tol", 1e-9, op.number(), "FK check of every solution [m] / [rad]"),
)


def _results(robot: Robot, target: ArrayLike, opts: dict[str, Any]) -> list[IKResult]:
    """The slow path: the numpy closed form, each solution checked by a task's FK call."""
    from .analytic import analytic_solve

    t0 = time.perf_counter()
    outcome = analytic_solve(robot, target, phi=opts["phi"])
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
                         info={"closed_form": True})]
    results: list[IKResult] = []
    for sol in outcome.solutions:
        q = wrap_into_limits(robot, np.asarray(sol.q, dtype=float))
        within = robot.within_limits(q)
        if opts["limits"] == "filter" and not within:
            continue
        pos, ang, en = evidence(q)
        reached = pos <= opts["tol"] and ang <= opts["tol"]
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
_closed_form: Any = None  # optik.solvers.analytic.closed_form, imported on first use
_check_pitch: Any = None


class ClosedFormResult(IKResult):
    """An :class:`IKResult` of a verified closed-form solution, its derived fields lazy.

    The same fields as every result; ``error_norm``, ``history`` and ``info`` are made on
    first access (a closed-form solve is so short that building them for each of 8 solutions
    would cost more than the solve itself). Made by the fast path of the ``analytic`` method.
    """

    status = Status.CONVERGED
    iterations = 0
    starts = 1
    method = "analytic"

    @property  # type: ignore[override]
    def error_norm(self) -> float:
        """``sqrt(position_error^2 + orientation_error^2)``."""
        d = self.__dict__
        en = d.get("_error_norm")
        if en is None:
            p, a = d["position_error"], d["orientation_error"]
            en = d["_error_norm"] = math.sqrt(p * p + a * a)
        return en

    @error_norm.setter
    def error_norm(self, value: float) -> None:
        self.__dict__["_error_norm"] = value

    @property  # type: ignore[override]
    def history(self) -> History:
        """The single iterate (the solution)."""
        d = self.__dict__
        h = d.get("_history")
        if h is None:
            h = d["_history"] = History.single(d["q"], self.error_norm)
        return h

    @history.setter
    def history(self, value: History) -> None:
        self.__dict__["_history"] = value

    @property  # type: ignore[override]
    def info(self) -> dict[str, Any]:
        """Evidence: ``closed_form``, ``compiled``, and where it applies ``singular``.

        At a singularity ``singular`` says why; a continuous family adds ``continuous``
        and ``free_joint``.
        """
        d = self.__dict__
        inf = d.get("_info")
        if inf is None:
            inf = d["_info"] = _info(d["_cf"], d["_bits"])
        return inf

    @info.setter
    def info(self, value: dict[str, Any]) -> None:
        self.__dict__["_info"] = value


def _evaluate(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any],
              mode: float) -> tuple[Any, np.ndarray, np.ndarray, list[float], Any] | None:
    """One call of the compiled closed form; ``None`` where the slow path must answer."""
    global _closed_form, _check_pitch
    if _closed_form is None:
        from .analytic import _pitch, closed_form

        _closed_form, _check_pitch = closed_form, _pitch
    cf = _closed_form(robot)
    phi = opts["phi"]
    st = cf.structure
    if phi is not None or st.target == "pitch":
        phi = _check_pitch(st, robot.name, phi)
    x = target
    if not (type(x) is np.ndarray and x.shape == ((4, 4) if st.pose else (3,))):
        try:
            x = np.asarray(target, dtype=float)
        except (TypeError, ValueError):
            return None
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
    key = (mode, opts["tol"], phi)
    par = _pars.get(key)
    if par is None:
        if len(_pars) > 256:
            _pars.clear()
        par = _pars[key] = np.array([mode, float(opts["tol"]), 0.0 if phi is None else phi])
    Q, info, best = (cf.closest if mode else cf.function)(x, start, par)
    b = best.tolist()
    if b[0] < 0:
        return None
    return cf, Q, info, b, best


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


def _run(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
         ) -> IKResult:
    t0 = time.perf_counter()
    out = _evaluate(robot, target, q0, opts, 0.0 if q0 is None else 1.0)
    if out is None:
        sols = _results(robot, target, opts)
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
    res.__dict__ = {"q": best[1:], "success": within, "position_error": r[2],
                    "orientation_error": r[3], "within_limits": within,
                    "time": time.perf_counter() - t0, "label": cf.labels[int(r[4])], "q0": q0,
                    "message": msg, "_cf": cf, "_bits": int(r[5])}
    return res


def _run_all(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
             ) -> list[IKResult]:
    t0 = time.perf_counter()
    out = _evaluate(robot, target, q0, opts, 0.0)
    if out is None:
        return _results(robot, target, opts)
    cf, Q, info, _b, _best = out
    keep = opts["limits"] == "filter"
    rows = [(i, r) for i, r in enumerate(info.tolist())
            if r[0] == 1.0 and (r[1] == 1.0 or not keep)]
    n = len(rows)
    msg = f"{n} solution{'s' if n != 1 else ''}"
    outside = msg + "; outside the joint limits"
    labels = cf.labels
    elapsed = time.perf_counter() - t0
    results: list[IKResult] = []
    for i, r in rows:
        w = r[1] == 1.0
        res = _new(ClosedFormResult)
        res.__dict__ = {"q": Q[i], "success": w, "position_error": r[2],
                        "orientation_error": r[3], "within_limits": w, "time": elapsed,
                        "label": labels[int(r[4])], "q0": q0, "message": msg if w else outside,
                        "_cf": cf, "_bits": int(r[5])}
        results.append(res)
    return results


METHOD = register(Method("analytic", OPTIONS, _run, _run_all,
                         summary="closed form: every solution, labelled by branch"))
