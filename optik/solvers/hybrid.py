"""The hybrid method: gradient steps far from the target, then Newton steps.

Gradient steps until ``||e|| <= switch_tol`` and ``sigma_min(J) >= singular_tol``, then
Newton steps.
A Newton step that does not decrease the error is replaced by a gradient step; conditioning
lost in the Newton phase returns to the gradient. ``info["phases"]`` records each step's kind
and ``info["switched_at"]`` the first Newton iteration.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import options as op
from .iterative import Context, iterative_method
from .newton import newton_step
from .registry import register
from .result import Status
from .transpose import GRADIENT_OPTIONS, GradientStep

__all__ = ["HybridStep"]

FArr = NDArray[Any]


def _sigma_min(J: FArr) -> float:
    s = np.linalg.svd(J, compute_uv=False)
    return float(s[-1]) if s.size else 0.0


class HybridStep(GradientStep):
    """Gradient steps far from the target, Newton steps near it."""

    def __init__(self, ctx: Context) -> None:
        super().__init__(ctx)
        self.singular_tol = ctx.options["singular_tol"]
        self.switch_tol = ctx.options["switch_tol"]
        self.newton_phase = False
        self.phases: list[str] = []

    def step(self, q: FArr, e: FArr, J: FArr, k: int) -> tuple[FArr, FArr, FArr] | Status:
        """See :meth:`Stepper.step`."""
        nrm = self.ctx.norm
        well_conditioned = _sigma_min(J) >= (self.singular_tol or 0.0)
        if not self.newton_phase and well_conditioned and nrm(e) <= self.switch_tol:
            self.newton_phase = True
            self.ctx.info.setdefault("switched_at", k)
        elif self.newton_phase and not well_conditioned:
            self.newton_phase = False  # conditioning lost: back to the gradient
        if self.newton_phase:
            q_new = self.ctx.project(q + newton_step(J, e))
            e_new, J_new = self.ctx.evaluate(q_new)
            if np.isfinite(e_new).all() and nrm(e_new) < nrm(e):
                self.record(self.phases, "newton")
                return q_new, e_new, J_new
        self.record(self.phases, "gradient")
        return self.gradient_step(q, e, J)

    def finish(self) -> None:
        """See :meth:`Stepper.finish`."""
        super().finish()
        if self.phases:
            self.ctx.info["phases"] = self.phases


METHOD = register(iterative_method(
    "hybrid", HybridStep, *GRADIENT_OPTIONS,
    op.Option("singular_tol", 1e-3, op.optional(op.number()),
              "sigma_min(J) needed to take Newton steps"),
    op.Option("switch_tol", 1.0, op.number(), "error norm below which Newton steps start"),
    summary="gradient steps, then Newton near the target"))
