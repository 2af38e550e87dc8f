"""The classical iterative IK methods, exactly as the textbooks write them.

All methods iterate ``q^(k+1) = q^k + dq^k`` on the compiled task ``(e, J) = task(q)`` (one
compiled call per evaluation) and stop at the first ``k`` with ``||e(q^k)|| <= tol``, or
``||q^k - q^(k-1)|| <= tol_q``, or ``k = max_iter``:

- ``newton``: ``dq = J^-1 e`` (square ``J``), ``J^+ e`` otherwise. With ``singular_tol`` set,
  it stops with status ``singular`` *before* a step where ``|det J|`` (square) or the smallest
  singular value (non-square) is below it. Without the check an exactly singular ``J`` is
  handled by the pseudo-inverse, so the iteration never produces NaN.
- ``dls``: damped least squares ``dq = J^T (J J^T + lambda^2 I)^-1 e``, with a fixed
  ``damping`` lambda or ``"adaptive"`` (lambda^2 = 1/2 ||e||^2 + 1e-6, after Sugihara).
- ``transpose``: the gradient method ``dq = alpha J^T K e`` (gain matrix ``K``), with an
  optional Armijo backtracking on ``1/2 e^T K e``.
- ``hybrid``: gradient steps until ``||e|| <= switch_tol`` (default 1) and
  ``sigma_min(J) >= singular_tol``, then Newton steps (a Newton step that increases the
  error is replaced by a gradient step).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .result import Status
from .task import Task

__all__ = ["IterationOutcome", "iterate"]

FArr = NDArray[Any]
_DIVERGE = 1e8  # ||e|| or ||q|| beyond this is a blow-up


@dataclass
class IterationOutcome:
    """What one run of an iterative method produced (before packaging as an IKResult)."""

    q: FArr
    status: Status
    iterations: int
    q_hist: list[FArr]
    e_hist: list[float]
    e: FArr
    J: FArr
    T: FArr
    info: dict[str, Any] = field(default_factory=dict)
    error_norm: float = 0.0  # norm of e at q


def _norm_fn(norm: str) -> Callable[[FArr], float]:
    if norm == "max":
        return lambda v: float(np.max(np.abs(v))) if v.size else 0.0
    return lambda v: float(math.sqrt(float(v @ v)))


def _pinv_step(J: FArr, e: FArr) -> FArr:
    return np.linalg.lstsq(J, e, rcond=None)[0]


def _newton_step(J: FArr, e: FArr) -> FArr:
    if J.shape[0] == J.shape[1]:
        try:
            dq = np.linalg.solve(J, e)
            if np.isfinite(dq).all():
                return dq
        except np.linalg.LinAlgError:
            pass
    return _pinv_step(J, e)


def _singularity(J: FArr) -> tuple[str, float]:
    """The textbook singularity measure: |det J| (square) or sigma_min (otherwise)."""
    if J.shape[0] == J.shape[1]:
        return "det", float(abs(np.linalg.det(J)))
    s = np.linalg.svd(J, compute_uv=False)
    return "sigma_min", float(s[-1]) if s.size else 0.0


def _sigma_min(J: FArr) -> float:
    s = np.linalg.svd(J, compute_uv=False)
    return float(s[-1]) if s.size else 0.0


def _min_curvature(ev: Callable, q: FArr, K: FArr | None, h: float = 1e-5) -> float:
    """Smallest eigenvalue of the Hessian of 1/2 e^T K e at ``q``, relative to its norm.

    Central differences of the gradient -J^T K e (2 dof evaluations).
    """
    n = q.shape[0]
    H = np.zeros((n, n))
    for i in range(n):
        dq = np.zeros(n)
        dq[i] = h
        gp = [(-J.T @ (K @ e if K is not None else e)) for e, J, _ in (ev(q + dq), ev(q - dq))]
        H[:, i] = (gp[0] - gp[1]) / (2 * h)
    H = 0.5 * (H + H.T)
    lam = np.linalg.eigvalsh(H)
    scale = max(float(np.max(np.abs(lam))), 1e-12)
    return float(lam[0] / scale)


def _dls_step(J: FArr, e: FArr, lam2: float) -> FArr:
    m, n = J.shape
    if m <= n:
        return J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(m), e)
    return np.linalg.solve(J.T @ J + lam2 * np.eye(n), J.T @ e)


def iterate(
    task: Task,
    q0: FArr,
    method: str,
    *,
    tol: float,
    tol_q: float,
    max_iter: int,
    norm: str,
    clamp: Callable[[FArr], FArr] | None,
    singular_tol: float | None = None,
    damping: float | str = "adaptive",
    alpha: float = 1.0,
    gain: FArr | None = None,
    line_search: str | None = None,
    switch_tol: float = 1.0,
) -> IterationOutcome:
    """Run one iterative method from ``q0``.

    Args:
        task: The compiled task.
        q0: (dof,) start.
        method: ``"newton"``, ``"dls"``, ``"transpose"`` or ``"hybrid"``.
        tol: Task-error tolerance (in ``norm``).
        tol_q: Joint-increment tolerance (in ``norm``).
        max_iter: Maximum number of updates.
        norm: ``"2"`` or ``"max"``.
        clamp: Projection keeping every iterate within the limits
            (:class:`optik.joints.Projector`), or ``None``.
        singular_tol: Singularity threshold (newton: ``None`` disables the check; hybrid:
            the conditioning needed to switch to Newton).
        damping: DLS damping lambda, or ``"adaptive"``.
        alpha: Gradient step (transpose, hybrid).
        gain: (m, m) gain matrix K (default identity).
        line_search: ``"armijo"`` or ``None``.
        switch_tol: Hybrid: error norm below which Newton steps start.

    Returns:
        The outcome, with the whole history.
    """
    nrm = _norm_fn(norm)
    ev = task.evaluate

    def project(q: FArr) -> FArr:
        return q if clamp is None else clamp(q)

    q = project(np.array(q0, dtype=float))
    e, J, T = ev(q)
    q_hist, e_hist = [q.copy()], [nrm(e)]
    info: dict[str, Any] = {}
    measures: list[float] = []
    steps: list[float] = []
    lambdas: list[float] = []
    phases: list[str] = []
    K = gain

    def grad_dir(J: FArr, e: FArr) -> FArr:
        return J.T @ (K @ e if K is not None else e)

    def merit(e: FArr) -> float:
        return 0.5 * float(e @ (K @ e if K is not None else e))

    def gradient_step(q: FArr, e: FArr, J: FArr):
        d = grad_dir(J, e)
        t = alpha
        if line_search == "armijo":
            f0, slope = merit(e), float(d @ d)
            for _ in range(40):
                qt = project(q + t * d)
                et, Jt, Tt = ev(qt)
                if np.isfinite(et).all() and merit(et) <= f0 - 1e-4 * t * slope:
                    steps.append(t)
                    return qt, et, Jt, Tt
                t *= 0.5
            steps.append(t)
            return qt, et, Jt, Tt
        steps.append(t)
        qt = project(q + t * d)
        return (qt, *ev(qt))

    status = Status.MAX_ITERATIONS
    k = 0
    if e_hist[0] <= tol:
        status = Status.CONVERGED
    else:
        newton_phase = False
        while k < max_iter:
            if method == "newton":
                if singular_tol is not None:
                    kind, val = _singularity(J)
                    measures.append(val)
                    info["singularity_measure"] = kind
                    if val < singular_tol:
                        status = Status.SINGULAR
                        info[kind] = val
                        break
                q_new = project(q + _newton_step(J, e))
                e_new, J_new, T_new = ev(q_new)
            elif method == "dls":
                lam2 = (0.5 * float(e @ e) + 1e-6) if damping == "adaptive" \
                    else float(damping) ** 2
                lambdas.append(math.sqrt(lam2))
                q_new = project(q + _dls_step(J, e, lam2))
                e_new, J_new, T_new = ev(q_new)
            elif method == "transpose":
                q_new, e_new, J_new, T_new = gradient_step(q, e, J)
            elif method == "hybrid":
                well_conditioned = _sigma_min(J) >= (singular_tol or 0.0)
                if not newton_phase and well_conditioned and nrm(e) <= switch_tol:
                    newton_phase = True
                    info.setdefault("switched_at", k)
                elif newton_phase and not well_conditioned:
                    newton_phase = False  # conditioning lost: back to the gradient
                if newton_phase:
                    q_new = project(q + _newton_step(J, e))
                    e_new, J_new, T_new = ev(q_new)
                    if not (np.isfinite(e_new).all() and nrm(e_new) < nrm(e)):
                        q_new, e_new, J_new, T_new = gradient_step(q, e, J)
                        phases.append("gradient")
                    else:
                        phases.append("newton")
                else:
                    q_new, e_new, J_new, T_new = gradient_step(q, e, J)
                    phases.append("gradient")
            else:  # pragma: no cover - guarded by the API
                raise ValueError(method)
            # one cheap test for NaN, inf and blow-up (NaN fails every comparison)
            if not (float(q_new @ q_new) < _DIVERGE**2 and float(e_new @ e_new) < _DIVERGE**2
                    and math.isfinite(float(J_new.sum()))):
                status = Status.DIVERGED
                info["diverged_at"] = k
                with np.errstate(all="ignore"):
                    info["rejected_step_norm"] = float(np.linalg.norm(q_new - q))
                break
            dq = q_new - q
            q, e, J, T = q_new, e_new, J_new, T_new
            k += 1
            q_hist.append(q.copy())
            e_hist.append(nrm(e))
            if e_hist[-1] <= tol:
                status = Status.CONVERGED
                break
            if nrm(dq) <= tol_q:
                status = Status.STALLED
                break
    if status in (Status.MAX_ITERATIONS, Status.DIVERGED):
        # The last iterate of a run that neither converged nor came to rest is arbitrary
        # (a cycle, a blow-up): the best effort is the iterate with the smallest error.
        kbest = int(np.argmin(e_hist))
        if e_hist[kbest] < e_hist[-1]:
            info["best_iteration"] = kbest
            info["last_q"] = q.copy()
            q = q_hist[kbest].copy()
            e, J, T = ev(q)
    if status in (Status.STALLED, Status.MAX_ITERATIONS):
        # Evidence of a least-squares stationary point: e is orthogonal to range(J).
        g = J.T @ e
        smax = float(np.linalg.norm(J, 2)) if J.size else 0.0
        cosine = float(np.linalg.norm(g)) / (smax * float(np.linalg.norm(e)) + 1e-300)
        info["gradient_cosine"] = cosine
        if cosine <= 1e-6 and status == Status.STALLED:
            # Stationary: a local minimum of 1/2 ||e||^2 (the least-squares best effort) or a
            # saddle (typically a singular configuration from which the target is reachable).
            lam = _min_curvature(ev, q, K)
            info["min_curvature"] = lam
            if lam >= -1e-6:
                status = Status.UNREACHABLE
            else:
                info["saddle"] = True
    if measures:
        info["singularity_history"] = measures
    if steps:
        info["step_sizes"] = steps
    if lambdas:
        info["damping"] = lambdas
    if phases:
        info["phases"] = phases
    return IterationOutcome(q, status, k, q_hist, e_hist, e, J, T, info, nrm(e))
