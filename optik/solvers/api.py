"""Public entry points: :func:`solve` and :func:`solve_all`, with per-method option checking."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_configuration
from ..exceptions import InvalidOptionError, SolverNotFoundError
from ..joints import Projector, default_start, same_configuration, wrap_into_limits
from ..robot import Robot
from .iterative import IterationOutcome, iterate
from .result import History, IKResult, Status
from .task import Task, make_task

__all__ = ["METHODS", "method_options", "solve", "solve_all"]

_TASK_OPTIONS: dict[str, Any] = {"frame": None, "task": None, "error": "rotvec", "weights": None}
_COMMON: dict[str, Any] = {
    **_TASK_OPTIONS,
    "tol": 1e-6,
    "tol_q": 1e-10,
    "max_iter": 100,
    "norm": "2",
    "restarts": 0,
    "seed": 0,
    "clamp_limits": False,
}

#: Options each method takes, with their defaults (read-only; see :func:`method_options`).
METHODS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    name: MappingProxyType(spec) for name, spec in {
        "newton": {**_COMMON, "singular_tol": None},
        "dls": {**_COMMON, "damping": "adaptive"},
        "transpose": {**_COMMON, "alpha": 1.0, "gain": None, "line_search": None},
        "hybrid": {**_COMMON, "alpha": 1.0, "gain": None, "line_search": None,
                   "singular_tol": 1e-3, "switch_tol": 1.0},
        "analytic": {"limits": "flag", "phi": None, "tol": 1e-9},
    }.items()
})
_SOLVE_ALL_EXTRA = {"dedup_tol": 1e-4}
_SOLVE_ALL_RESTARTS = 50


def method_options(method: str) -> dict[str, Any]:
    """The options ``method`` accepts, with their defaults.

    Raises:
        SolverNotFoundError: Unknown method (lists the available ones).
    """
    if method not in METHODS:
        raise SolverNotFoundError(method, METHODS)
    return dict(METHODS[method])


def _options(method: str, given: dict[str, Any], extra: dict[str, Any] | None = None
             ) -> dict[str, Any]:
    spec = method_options(method)
    if extra:
        spec.update(extra)
    bad = sorted(set(given) - set(spec))
    if bad:
        raise InvalidOptionError(
            f"method {method!r} does not take option(s) {bad}; it takes: {sorted(spec)}",
            option=bad[0], valid=spec,
        )
    opts = {**spec, **given}
    _check(opts)
    return opts


def _positive(opts: dict[str, Any], name: str, *, allow_zero: bool = False) -> None:
    if name not in opts:
        return
    v = opts[name]
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and (
        v >= 0 if allow_zero else v > 0)
    if not ok:
        raise InvalidOptionError(f"option {name} must be a finite number "
                                 f"{'>= 0' if allow_zero else '> 0'}, got {v!r}", option=name)


def _check(o: dict[str, Any]) -> None:
    _positive(o, "tol")
    _positive(o, "tol_q", allow_zero=True)
    _positive(o, "alpha")
    _positive(o, "switch_tol")
    _positive(o, "dedup_tol")
    for name in ("max_iter", "restarts"):
        if name in o and (not isinstance(o[name], int | np.integer) or isinstance(o[name], bool)
                          or o[name] < (1 if name == "max_iter" else 0)):
            raise InvalidOptionError(f"option {name} must be an integer "
                                     f"{'>= 1' if name == 'max_iter' else '>= 0'}, "
                                     f"got {o[name]!r}", option=name)
    if "norm" in o and o["norm"] not in ("2", "max"):
        raise InvalidOptionError(f"option norm must be '2' or 'max', got {o['norm']!r}",
                                 option="norm", valid=("2", "max"))
    if o.get("line_search") not in (None, "armijo"):
        raise InvalidOptionError(f"option line_search must be 'armijo' or None, got "
                                 f"{o['line_search']!r}", option="line_search",
                                 valid=("armijo",))
    if o.get("singular_tol") is not None:
        _positive(o, "singular_tol")
    if "damping" in o and o["damping"] != "adaptive":
        _positive(o, "damping", allow_zero=True)
    if "limits" in o and o["limits"] not in ("flag", "filter"):
        raise InvalidOptionError(f"option limits must be 'flag' or 'filter', got "
                                 f"{o['limits']!r}", option="limits", valid=("flag", "filter"))
    seed = o.get("seed")
    if seed is not None and (not isinstance(seed, int | np.integer) or isinstance(seed, bool)
                             or seed < 0):
        raise InvalidOptionError(f"option seed must be an integer >= 0 or None, got {seed!r}",
                                 option="seed")
    if "clamp_limits" in o and not isinstance(o["clamp_limits"], bool | np.bool_):
        raise InvalidOptionError("option clamp_limits must be True or False",
                                 option="clamp_limits")


def _gain(g: Any, m: int) -> NDArray[np.float64] | None:
    if g is None:
        return None
    K = np.asarray(g, dtype=float)
    if K.ndim == 0:
        K = float(K) * np.eye(m)
    elif K.shape == (m,):
        K = np.diag(K)
    if K.shape != (m, m) or not np.isfinite(K).all():
        raise InvalidOptionError(f"option gain must be a scalar, ({m},) or ({m}, {m}), got "
                                 f"shape {np.shape(g)}", option="gain")
    if np.min(np.linalg.eigvalsh(0.5 * (K + K.T))) <= 0:
        raise InvalidOptionError("option gain must be positive definite", option="gain")
    return K


def _package(robot: Robot, task: Task, out: IterationOutcome, method: str, q0: NDArray,
             t0: float, starts: int, tol: float) -> IKResult:
    q = wrap_into_limits(robot, out.q)
    within = robot.within_limits(q)
    pos, ang = task.errors(out.T)
    success = out.status == Status.CONVERGED and within
    msg = {
        Status.CONVERGED: "task error below tol" + ("" if within else
                                                    ", but q is outside the joint limits"),
        Status.MAX_ITERATIONS: "max_iter reached before the error met tol",
        Status.STALLED: "joint increment below tol_q before the error met tol",
        Status.SINGULAR: "singularity check stopped the method before the step",
        Status.DIVERGED: "the iteration blew up; the last finite iterate is returned",
        Status.UNREACHABLE: "came to rest at a least-squares stationary point with the error "
                            "above tol (target out of reach, or a local minimum): best effort",
    }.get(out.status, "")
    return IKResult(
        q=q, success=success, status=out.status, iterations=out.iterations,
        position_error=pos, orientation_error=ang, error_norm=out.error_norm,
        within_limits=within,
        history=History(np.array(out.q_hist), np.array(out.e_hist)),
        time=time.perf_counter() - t0, method=method, starts=starts, q0=q0.copy(),
        info={**out.info, "tol": tol}, message=msg,
    )


def _starts(robot: Robot, q0: ArrayLike | None, seed: int | None, *, random_first: bool
            ) -> tuple[NDArray[np.float64], Callable[[], NDArray[np.float64]]]:
    """The first start and a generator of seeded random starts within the limits."""
    state: list = []  # the generator and bounds, made on the first draw

    def draw() -> NDArray[np.float64]:
        if not state:
            state.extend([np.random.default_rng(seed), *robot.sampling_bounds()])
        return state[0].uniform(state[1], state[2])

    if q0 is not None:
        first = as_configuration(q0, robot.dof, "q0")
    else:
        first = draw() if random_first else default_start(robot)
    return first, draw


def _solve_iterative(robot: Robot, target: ArrayLike, method: str, q0: ArrayLike | None,
                     opts: dict[str, Any], *, keep_all: bool = False) -> list[IKResult]:
    """Run ``method`` from q0 and up to ``restarts`` random starts.

    With ``keep_all`` every run is returned (and, without ``q0``, every start is random);
    otherwise the first success, or the best attempt.
    """
    t0 = time.perf_counter()
    task = make_task(robot, target, frame=opts["frame"], task=opts["task"],
                     error=opts["error"], weights=opts["weights"])
    K = _gain(opts.get("gain"), len(task.rows))
    clamp = Projector(robot) if opts["clamp_limits"] else None
    kw: dict[str, Any] = {"tol": opts["tol"], "tol_q": opts["tol_q"],
                          "max_iter": opts["max_iter"], "norm": opts["norm"], "clamp": clamp}
    for name in ("singular_tol", "damping", "alpha", "line_search", "switch_tol"):
        if name in opts:
            kw[name] = opts[name]
    if K is not None:
        kw["gain"] = K
    first, draw = _starts(robot, q0, opts["seed"], random_first=keep_all)
    results: list[IKResult] = []
    best: IKResult | None = None
    total_iter = 0
    for s in range(opts["restarts"] + 1):
        start = first if s == 0 else draw()
        ts = time.perf_counter()
        out = iterate(task, start, method, **kw)
        total_iter += out.iterations
        res = _package(robot, task, out, method, start, ts if keep_all else t0, s + 1,
                       opts["tol"])
        if keep_all:
            results.append(res)
            continue
        if best is None or (res.success and not best.success) or (
                res.success == best.success and res.error_norm < best.error_norm):
            best = res
        if res.success:
            break
    if keep_all:
        return results
    assert best is not None
    best.starts = s + 1
    best.time = time.perf_counter() - t0
    best.info["total_iterations"] = total_iter
    return [best]


def _solve_analytic(robot: Robot, target: ArrayLike, opts: dict[str, Any]) -> list[IKResult]:
    from .analytic import analytic_solve

    t0 = time.perf_counter()
    outcome = analytic_solve(robot, target, phi=opts["phi"])
    task = make_task(robot, target)  # for the independent FK check of every solution
    results: list[IKResult] = []
    elapsed = time.perf_counter() - t0
    if not outcome.reachable:
        q = outcome.best_effort if outcome.best_effort is not None else default_start(robot)
        e, _, T = task.evaluate(q)
        pos, ang = task.errors(T)
        return [IKResult(q=q, success=False, status=Status.UNREACHABLE, iterations=0,
                         position_error=pos, orientation_error=ang,
                         error_norm=float(np.linalg.norm(e)),
                         within_limits=robot.within_limits(q),
                         history=History(q[None, :].copy(), np.array([np.linalg.norm(e)])),
                         time=elapsed, method="analytic", message=outcome.message,
                         info={"closed_form": True})]
    for sol in outcome.solutions:
        q = wrap_into_limits(robot, np.asarray(sol.q, dtype=float))
        within = robot.within_limits(q)
        if opts["limits"] == "filter" and not within:
            continue
        e, _, T = task.evaluate(q)  # one compiled call: error and pose
        pos, ang = task.errors(T)
        reached = pos <= opts["tol"] and ang <= opts["tol"]
        info: dict[str, Any] = {"closed_form": True}
        if sol.singular:
            info["singular"] = sol.singular
        if not reached:
            info["fk_check_failed"] = True
        results.append(IKResult(
            q=q, success=reached and within,
            status=Status.CONVERGED if reached else Status.STALLED, iterations=0,
            position_error=pos, orientation_error=ang, error_norm=float(np.linalg.norm(e)),
            within_limits=within,
            history=History(q[None, :].copy(), np.array([np.linalg.norm(e)])),
            time=elapsed, method="analytic", label=sol.label, info=info,
            message=outcome.message or ("" if within else "outside the joint limits")))
    return results


def solve(robot: Robot, target: ArrayLike, *, method: str = "dls",
          q0: ArrayLike | None = None, **options: Any) -> IKResult:
    """Solve one IK problem.

    Args:
        robot: The robot.
        target: (3,) position, (2,) planar x-y position, or (4, 4) pose of the tip (or of
            ``frame``) in the base frame [m].
        method: ``"newton"``, ``"dls"``, ``"transpose"``, ``"hybrid"`` or ``"analytic"``
            (closed form; returns the first solution, see :func:`solve_all` for all).
        q0: (dof,) start (default: the middle of the joint limits, 0 where unlimited).
        **options: Method options (see :data:`METHODS` / :func:`method_options`):
            ``tol`` (task-error tolerance), ``tol_q`` (joint-increment tolerance),
            ``max_iter``, ``norm`` (``"2"`` or ``"max"``), ``frame``, ``task``
            (``"pose"``, ``"position"``, ``"orientation"``), ``weights`` (per component),
            ``error`` (orientation error: ``"rotvec"``, ``"cross"``, ``"quaternion"``,
            ``"rpy"``, ``"zyz"``, ``"body_twist"``), ``restarts`` (extra seeded random
            starts, stopping at the first success), ``seed``, ``clamp_limits`` (keep every
            iterate within the limits: revolute angles are first wrapped by multiples of
            2 pi, then clipped);
            newton: ``singular_tol``; dls: ``damping`` (lambda or ``"adaptive"``);
            transpose: ``alpha``, ``gain`` (K), ``line_search`` (``"armijo"``);
            hybrid: those and ``switch_tol``; analytic: ``limits`` (``"flag"`` or
            ``"filter"``), ``phi`` (tool pitch for ``rexarm4``).

    Returns:
        The :class:`IKResult` (the best attempt when restarts are used).

    Raises:
        SolverNotFoundError: Unknown method (lists the available ones).
        InvalidOptionError: An option the method does not take (lists the ones it does),
            or a bad option value.
        ShapeError, NonFiniteError: Bad target or ``q0``.
    """
    opts = _options(method, options)
    if method == "analytic":
        sols = _solve_analytic(robot, target, opts)
        if not sols:
            return _solve_analytic(robot, target, {**opts, "limits": "flag"})[0]
        return sols[0]
    return _solve_iterative(robot, target, method, q0, opts)[0]


def solve_all(robot: Robot, target: ArrayLike, *, method: str,
              q0: ArrayLike | None = None, **options: Any) -> list[IKResult]:
    """Every distinct solution found.

    Closed form (``method="analytic"``): all solutions, labelled. Numerical methods: runs
    from ``q0`` (if given, else a seeded random start) and from ``restarts`` (default 50)
    further seeded random starts within the limits; the successful results, deduplicated
    with angles taken modulo 2 pi (``dedup_tol``, default 1e-4 rad / m).

    Args:
        robot: The robot.
        target: As for :func:`solve`.
        method: As for :func:`solve`.
        q0: Optional first start.
        **options: As for :func:`solve`, plus ``dedup_tol``.

    Returns:
        The distinct solutions (possibly empty for a numerical method; for the closed form an
        unreachable target gives one result with status ``unreachable``).
    """
    if method == "analytic":
        return _solve_analytic(robot, target, _options(method, options))
    given = dict(options)
    given.setdefault("restarts", _SOLVE_ALL_RESTARTS)
    opts = _options(method, given, _SOLVE_ALL_EXTRA)
    runs = _solve_iterative(robot, target, method, q0, opts, keep_all=True)
    found: list[IKResult] = []
    for r in runs:
        if r.success and not any(same_configuration(robot, r.q, f.q, opts["dedup_tol"])
                                 for f in found):
            found.append(r)
    return found
