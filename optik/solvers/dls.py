"""Damped least squares: ``dq = J^T (J J^T + lambda^2 I)^-1 e``.

``damping`` is a fixed lambda, or ``"adaptive"``: ``lambda^2 = 1/2 ||e||^2 + 1e-6`` (after
Sugihara's Levenberg-Marquardt rule), large far from the target and small near it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import options as op
from .iterative import Context, Stepper, iterative_method
from .registry import register
from .result import Status

__all__ = ["DLSStep", "dls_step"]

FArr = NDArray[Any]


def dls_step(J: FArr, e: FArr, lam2: float) -> FArr:
    """The damped least-squares step for damping ``lam2`` = lambda^2 (>= 0).

    Solved in the smaller of the two normal-equation forms; at ``lam2 = 0`` and a singular
    ``J`` the minimum-norm least-squares step is returned instead of an error.
    """
    m, n = J.shape
    try:
        if m <= n:
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(m), e)
        else:
            dq = np.linalg.solve(J.T @ J + lam2 * np.eye(n), J.T @ e)
        if np.isfinite(dq).all():
            return dq
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(J, e, rcond=None)[0]


class DLSStep(Stepper):
    """The damped least-squares update (fixed or adaptive damping)."""

    def __init__(self, ctx: Context) -> None:
        super().__init__(ctx)
        d = ctx.options["damping"]
        self.fixed = None if d == "adaptive" else float(d) ** 2
        self.lambdas: list[float] = []

    def step(self, q: FArr, e: FArr, J: FArr, k: int) -> tuple[FArr, FArr, FArr] | Status:
        """See :meth:`Stepper.step`."""
        lam2 = (0.5 * float(e @ e) + 1e-6) if self.fixed is None else self.fixed
        self.record(self.lambdas, math.sqrt(lam2))
        q_new = self.ctx.project(q + dls_step(J, e, lam2))
        return (q_new, *self.ctx.evaluate(q_new))

    def finish(self) -> None:
        """See :meth:`Stepper.finish`."""
        if self.lambdas:
            self.ctx.info["damping"] = self.lambdas


METHOD = register(iterative_method(
    "dls", DLSStep,
    op.Option("damping", "adaptive",
              op.either(op.choice("adaptive"), op.number(strict=False, maximum=1e100),
                        doc="'adaptive' or a number in [0, 1e100]"),
              "damping lambda, or 'adaptive' (lambda^2 = 1/2 ||e||^2 + 1e-6)"),
    summary="damped least squares J^T (J J^T + lambda^2 I)^-1 e"))
