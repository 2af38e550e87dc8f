"""Newton's method on the task: ``dq = J^-1 e`` (square ``J``), ``J^+ e`` otherwise.

With ``singular_tol`` set it stops with status ``singular`` *before* a step where ``|det J|``
(square) or the smallest singular value (non-square) is below it -- the textbook
singularity check. Without it an exactly singular ``J`` is handled by the pseudo-inverse, so
the iteration never produces NaN.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import options as op
from .iterative import Context, Stepper, iterative_method
from .registry import register
from .result import Status

__all__ = ["NewtonStep", "newton_step", "singularity_measure"]

FArr = NDArray[Any]


def pinv_step(J: FArr, e: FArr) -> FArr:
    """The minimum-norm least-squares step ``J^+ e``."""
    return np.linalg.lstsq(J, e, rcond=None)[0]


def newton_step(J: FArr, e: FArr) -> FArr:
    """``J^-1 e`` for a square, invertible ``J``; ``J^+ e`` otherwise."""
    if J.shape[0] == J.shape[1]:
        try:
            dq = np.linalg.solve(J, e)
            if np.isfinite(dq).all():
                return dq
        except np.linalg.LinAlgError:
            pass
    return pinv_step(J, e)


def singularity_measure(J: FArr) -> tuple[str, float]:
    """The textbook singularity measure of ``J``.

    ``("det", |det J|)`` for a square ``J``, ``("sigma_min", smallest singular value)``
    otherwise.
    """
    if J.shape[0] == J.shape[1]:
        return "det", float(abs(np.linalg.det(J)))
    s = np.linalg.svd(J, compute_uv=False)
    return "sigma_min", float(s[-1]) if s.size else 0.0


class NewtonStep(Stepper):
    """The Newton update, with the optional singularity check (``singular_tol``)."""

    def __init__(self, ctx: Context) -> None:
        super().__init__(ctx)
        self.singular_tol = ctx.options["singular_tol"]
        self.measures: list[float] = []

    def step(self, q: FArr, e: FArr, J: FArr, k: int) -> tuple[FArr, FArr, FArr] | Status:
        """See :meth:`Stepper.step`."""
        if self.singular_tol is not None:
            kind, val = singularity_measure(J)
            self.record(self.measures, val)
            self.ctx.info["singularity_measure"] = kind
            if val < self.singular_tol:
                self.ctx.info[kind] = val
                return Status.SINGULAR
        q_new = self.ctx.project(q + newton_step(J, e))
        return (q_new, *self.ctx.evaluate(q_new))

    def finish(self) -> None:
        """See :meth:`Stepper.finish`."""
        if self.measures:
            self.ctx.info["singularity_history"] = self.measures


METHOD = register(iterative_method(
    "newton", NewtonStep,
    op.Option("singular_tol", None, op.optional(op.number()),
              "stop with 'singular' before a step where |det J| / sigma_min is below it"),
    summary="Newton-Raphson: J^-1 e (pseudo-inverse when J is not square)"))
