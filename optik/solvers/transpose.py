"""The Jacobian-transpose (gradient) method: ``dq = alpha J^T K e``.

``alpha`` is the step, ``gain`` the matrix K (scalar, (m,) diagonal or (m, m), positive
definite; default identity); ``line_search="armijo"`` backtracks on the merit
``1/2 e^T K e`` from ``alpha`` (halving, up to 40 times).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validate import square_matrix
from ..exceptions import InvalidInputError, InvalidOptionError
from . import options as op
from .iterative import Context, Stepper, iterative_method
from .registry import register
from .result import Status

__all__ = ["GRADIENT_OPTIONS", "GradientStep", "gain_matrix"]

FArr = NDArray[Any]


def gain_matrix(g: Any, m: int) -> FArr | None:
    """The (m, m) gain K from a scalar, an (m,) diagonal or an (m, m) matrix (None: identity).

    Raises:
        InvalidOptionError: Wrong shape, non-numeric, non-finite or not positive definite.
    """
    if g is None:
        return None
    try:
        K = square_matrix(g, m, "gain")
    except InvalidInputError as exc:
        raise InvalidOptionError(f"option {exc}", option="gain") from None
    if np.min(np.linalg.eigvalsh(0.5 * (K + K.T))) <= 0:
        raise InvalidOptionError("option gain must be positive definite", option="gain")
    return K


class GradientStep(Stepper):
    """One gradient step ``alpha J^T K e``, with the optional Armijo backtracking."""

    def __init__(self, ctx: Context) -> None:
        super().__init__(ctx)
        self.alpha = ctx.options["alpha"]
        self.armijo = ctx.options["line_search"] == "armijo"
        self.gain = gain_matrix(ctx.options["gain"], ctx.dim)
        self.steps: list[float] = []

    def gradient_step(self, q: FArr, e: FArr, J: FArr) -> tuple[FArr, FArr, FArr]:
        """The gradient step from ``q`` (with the line search if asked)."""
        K = self.gain
        d = J.T @ (K @ e if K is not None else e)
        ev, project = self.ctx.evaluate, self.ctx.project
        t = self.alpha
        if self.armijo:
            f0, slope = self.merit(e), float(d @ d)
            for _ in range(40):
                qt = project(q + t * d)
                et, Jt = ev(qt)
                if np.isfinite(et).all() and self.merit(et) <= f0 - 1e-4 * t * slope:
                    self.record(self.steps, t)
                    return qt, et, Jt
                t *= 0.5
            self.record(self.steps, t)
            return qt, et, Jt
        self.record(self.steps, t)
        qt = project(q + t * d)
        return (qt, *ev(qt))

    def merit(self, e: FArr) -> float:
        """``1/2 e^T K e``."""
        K = self.gain
        return 0.5 * float(e @ (K @ e if K is not None else e))

    def step(self, q: FArr, e: FArr, J: FArr, k: int) -> tuple[FArr, FArr, FArr] | Status:
        """See :meth:`Stepper.step`."""
        return self.gradient_step(q, e, J)

    def finish(self) -> None:
        """See :meth:`Stepper.finish`."""
        if self.steps:
            self.ctx.info["step_sizes"] = self.steps


#: The options of the gradient step (shared with the hybrid method).
GRADIENT_OPTIONS = (
    op.Option("alpha", 1.0, op.number(), "gradient step size"),
    op.Option("gain", None, op.anything, "gain matrix K: scalar, (m,) or (m, m), SPD"),
    op.Option("line_search", None, op.optional(op.choice("armijo")),
              "'armijo' backtracking on 1/2 e^T K e, or None"),
)

METHOD = register(iterative_method("transpose", GradientStep, *GRADIENT_OPTIONS,
                                   summary="Jacobian transpose (gradient) alpha J^T K e"))
