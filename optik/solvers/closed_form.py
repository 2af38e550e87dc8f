"""The ``analytic`` method: closed-form IK, every solution checked by the robot's own FK.

The closed forms themselves live in :mod:`optik.solvers.analytic` (chosen by the kinematic
structure of the robot's DH table); this module wraps their outcome as :class:`IKResult`s.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..joints import default_start, wrap_into_limits
from ..robot import Robot
from ..tasks import make_task
from . import options as op
from .registry import Method, register
from .result import History, IKResult, Status

__all__ = ["METHOD"]

OPTIONS = op.OptionSpec(
    op.Option("limits", "flag", op.choice("flag", "filter"),
              "'flag' solutions outside the joint limits, or 'filter' them out"),
    op.Option("phi", None, op.anything, "tool pitch [rad] (planar-wrist 4R arms only)"),
    op.Option("tol", 1e-9, op.number(), "FK check of every solution [m] / [rad]"),
)


def _results(robot: Robot, target: ArrayLike, opts: dict[str, Any]) -> list[IKResult]:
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


def _run(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
         ) -> IKResult:
    sols = _results(robot, target, opts)
    if not sols:  # every solution filtered out: report the first one, flagged
        return _results(robot, target, {**opts, "limits": "flag"})[0]
    return sols[0]


def _run_all(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
             ) -> list[IKResult]:
    return _results(robot, target, opts)


METHOD = register(Method("analytic", OPTIONS, _run, _run_all,
                         summary="closed form: every solution, labelled by branch"))
