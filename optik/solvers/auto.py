"""The ``auto`` method, the default of :func:`optik.solve`: the fastest reliable method here.

It runs ``"lm"`` (:mod:`optik.solvers.lm`) for position and pose targets whenever a C compiler
is available (a robot whose loop is built keeps using it), and otherwise -- no compiler, an
orientation-only task, weights or another orientation-error kind -- damped least squares with
clamped iterates and restarts; the result's ``method`` says which ran, and
``info["requested"]`` is ``"auto"``. Collision avoidance (``scene=``, ``self_collision=True``)
always runs ``lm``'s collision build, so it needs a C compiler and a position or pose task
without weights or another orientation-error kind.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import real_array
from ..build import BuildError, backend
from ..exceptions import InvalidOptionError
from ..robot import Robot
from ..tasks import ERRORS
from . import options as op
from .collision import requirement
from .lm.compiled import cached, compiled_ik
from .lm.method import OPTIONS as LM_OPTIONS
from .lm.method import solve_collision, solve_with, start_vector, target_vector
from .registry import Method, get, register
from .result import IKResult

__all__ = ["METHOD", "OPTIONS"]


def _auto(robot: Robot, target: ArrayLike, q0: ArrayLike | None, opts: dict[str, Any]
          ) -> IKResult:
    t0 = time.perf_counter()
    kind = opts["task"]
    if type(target) is not np.ndarray:
        target = real_array(target, "target")
    if opts["scene"] is not None or opts["self_collision"]:
        return _auto_collision(robot, target, q0, opts, t0)
    if opts["weights"] is None and opts["error"] == "rotvec" and kind != "orientation":
        shape = target.shape
        if kind == "position" and shape == (4, 4):
            target, shape = np.asarray(target, dtype=float)[:3, 3], (3,)
        if (shape == (4, 4) and kind != "position") or (shape == (3,) and kind != "pose"):
            td, tkind = target_vector(target)
            # a solver built before is used as is; else only where C compiles
            solver = cached(robot, opts["frame"], tkind)
            if solver is None and backend() != "casadi":
                try:
                    solver = compiled_ik(robot, opts["frame"], tkind)
                except BuildError:
                    pass  # no usable compiler after all: the Python fallback below
            if solver is not None:
                res = solve_with(solver, target, td, start_vector(robot, q0), opts, t0)
                res.info["requested"] = "auto"
                return res
    dls = get("dls")
    budget = None if opts["timeout"] is None else 50 * opts["timeout"]
    sub = dls.validate({"frame": opts["frame"], "tol": min(opts["tol"], opts["tol_angle"]),
                        "clamp_limits": True, "restarts": min(opts["restarts"], 50),
                        "seed": opts["seed"], "timeout": budget, "task": kind,
                        "error": opts["error"], "weights": opts["weights"]})
    res = dls.run(robot, target, q0, sub)
    res.info["requested"] = "auto"
    res.time = time.perf_counter() - t0
    return res


def _auto_collision(robot: Robot, target: np.ndarray, q0: ArrayLike | None,
                    opts: dict[str, Any], t0: float) -> IKResult:
    """``auto`` with collision avoidance: the collision build of ``lm``."""
    kind = opts["task"]
    if opts["weights"] is not None or opts["error"] != "rotvec" or kind == "orientation":
        raise InvalidOptionError(
            "collision avoidance (scene=, self_collision=) runs the compiled lm loop: it takes "
            "a position or pose task without weights, task='orientation' or another "
            "orientation-error kind", option="scene", valid=["task", "tol", "tol_angle"])
    if kind == "position" and target.shape == (4, 4):
        target = np.asarray(target, dtype=float)[:3, 3]
    td, tkind = target_vector(target)
    if kind is not None and kind != tkind:
        raise InvalidOptionError(f"task={kind!r} does not match a target of shape "
                                 f"{target.shape}", option="task", valid=["pose", "position"])
    check = requirement(robot, opts)
    if check is None:  # pragma: no cover - the caller tested for it
        raise InvalidOptionError("no collision avoidance asked for", option="scene")
    res = solve_collision(robot, target, td, tkind, start_vector(robot, q0), opts, check, t0)
    res.info["requested"] = "auto"
    return res


OPTIONS = LM_OPTIONS.extend(
    op.Option("task", None, op.optional(op.choice("pose", "position", "orientation")),
              "'pose' (default for a (4, 4) target), 'position' or 'orientation'"),
    op.Option("error", "rotvec", op.choice(*ERRORS),
              "orientation-error kind (not rotvec: dls runs)"),
    op.Option("weights", None, op.anything, "per-component weights (given: dls runs)"),
)
METHOD = register(Method("auto", OPTIONS, _auto,
                         summary="the fastest reliable method for the problem (compiled lm, "
                                 "else dls with clamping and restarts)"))
