"""The compiled side of ``method="lm"``: the C driver, its generated header, and its caller.

The driver is the C source file ``driver.c`` next to this module (shipped as package data):
damped least-squares steps (a Cholesky solve of the smaller of ``J J^T + lambda I`` and
``J^T J + lambda I``, an active set for the joint limits, wrapping of wide revolute joints)
from ``q0`` and then from seeded random starts within the sampling bounds, until the target is
reached (position and rotation-angle tolerances, iterates always within the joint limits), the
starts are used up or the time budget (CPU time of the thread, counted after a short window
of wall time: ``driver.c``) is spent; three ways to choose among the solutions (first found,
closest to ``q0``, highest manipulability); the tuning is a runtime vector (:data:`PARAMS`).
It is the same C for every robot: :func:`driver_header` generates the per-robot part
(dimensions, joint limits, the CasADi function's name and work sizes, the exported symbol
names) that precedes it in the translation unit.

One library per robot, frame and task kind (:class:`CompiledIK`, built through
:func:`optik.build.build`) holds the CasADi function ``(q, T_d) -> (e, J)`` and the driver:

- ``<prefix>_solve``: one target;
- ``<prefix>_batch``: ``N`` targets, each with its own seed derived from the target's index
  (so a chunked or threaded run gives the same answers);
- ``<prefix>_call``: a CPython fast-call entry point around ``<prefix>_solve`` (extension
  backend).
"""

from __future__ import annotations

import ctypes
import functools
import itertools
import math
import weakref
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from importlib import resources

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ...build import Library, build, named_function
from ...exceptions import InvalidInputError
from ...robot import Robot
from ...spatial import sym

__all__ = ["PARAMS", "STATS", "STATUS", "CompiledIK", "compiled_ik", "driver_c",
           "driver_header"]

FArr = NDArray[np.float64]

#: Layout of the statistics vector each solve fills.
STATS = ("status", "iterations", "starts", "position_error", "rotation_error", "solutions",
         "time", "manipulability", "best_iterations")
#: Status codes of the C solver.
STATUS = {0: "converged", 1: "max_iterations", 2: "timeout", 3: "invalid target or start",
          4: "interrupted"}
#: The iteration's tuning, in the order of the C ``par`` vector, with the defaults.
PARAMS = {
    "lam_e": 0.1,  # damping lambda = lam_mul * (lam_e * E + lam_0), E = 1/2 |W e|^2
    "lam_0": 1e-9,
    "w_rot": 0.5,  # weight W of the rotation rows [m/rad]
    "max_step": 0.0,  # largest joint increment of a step [rad or m] (0: no cap)
    "stall_ratio": 0.9,  # a step that does not bring the scaled error below this fraction
    "stall": 2.0,  # ... this many times in a row ends the start
    "accept": 0.0,  # 1: reject steps that raise the error, lam_mul *= lam_up (else lam_down)
    "lam_up": 10.0,
    "lam_down": 0.1,
    "active": 3.0,  # passes of the active set (joints the step pushes through a limit)
    "wrap": 1.0,  # 1: wrap revolute joints with a range wider than a turn (else clip only)
}
_N_STATS = len(STATS)
#: Work (evaluations at most, times joints) up to which a solve, or a batch on one thread, runs
#: on the calling thread (< ~0.3 s). More, and the C loop runs on a worker thread while the
#: caller waits interruptibly: Ctrl-C then stops the loop before its next start.
DIRECT_WORK = 600_000
#: A time budget [s] per solve that bounds the work as well (the same rule).
DIRECT_BUDGET = 0.1


def _wait_interruptibly(jobs: list[Callable[[], object]], workers: int,
                        stop: NDArray[np.intc]) -> None:
    """Run ``jobs`` (C loops without the GIL) on ``workers`` threads; wait for them.

    The calling thread waits on their futures, which a signal interrupts: on any exception
    while it waits (KeyboardInterrupt on Ctrl-C) ``stop[0]`` is set, so that every C loop
    returns before its next start, and the exception propagates once they have.
    """
    pool = ThreadPoolExecutor(workers)
    try:
        for f in [pool.submit(job) for job in jobs]:
            f.result()
    except BaseException:
        stop[0] = 1
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@functools.cache
def driver_c() -> str:
    """The text of ``driver.c``, the robot-independent C driver (package data)."""
    return resources.files(__package__).joinpath("driver.c").read_text(encoding="utf-8")


def _c_array(values: Iterable[float]) -> str:
    out = []
    for v in values:
        if math.isinf(v):
            out.append("INFINITY" if v > 0 else "-INFINITY")
        else:
            out.append(repr(float(v)))
    return "{" + ", ".join(out) + "}"


def driver_header(prefix: str, step: ca.Function, *, tdim: int, lower: Iterable[float],
                  upper: Iterable[float], sample_lower: Iterable[float],
                  sample_upper: Iterable[float], wrap: Iterable[bool],
                  extra: dict[str, str] | None = None) -> str:
    """The generated header of one driver: the per-robot macros ``driver.c`` reads.

    Args:
        prefix: C prefix of the exported symbols (``<prefix>_solve``, ``_batch``, ``_call``).
        step: The CasADi function ``(q, T_d) -> (e, J)`` (task error (rows,) and its Jacobian
            (rows, dof), column-major).
        tdim: Numbers in a target (3 or 16).
        lower: (dof,) joint lower limits (-inf allowed).
        upper: (dof,) joint upper limits (+inf allowed).
        sample_lower: (dof,) finite lower bounds of the random restarts.
        sample_upper: (dof,) finite upper bounds of the random restarts.
        wrap: (dof,) joints wrapped by whole turns before clipping (revolute, with a range
            wider than a turn).
        extra: More macros (a collision build's, :mod:`.collision`), replacing defaults of
            the same name (``LM_NSTATS``, ``LM_NPARAMS``).

    Returns:
        C text: ``#define`` lines and the declaration of the step function.
    """
    sizes = {"LM_SZ_ARG": step.sz_arg(), "LM_SZ_RES": step.sz_res(),
             "LM_SZ_IW": step.sz_iw(), "LM_SZ_W": step.sz_w()}
    return header_text(prefix, step.name(), dof=step.size1_in(0), rows=step.size1_out(0),
                       tdim=tdim, sizes={k: str(max(1, v)) for k, v in sizes.items()},
                       lower=lower, upper=upper, sample_lower=sample_lower,
                       sample_upper=sample_upper, wrap=wrap, extra=extra)


def header_text(prefix: str, step: str, *, dof: int, rows: int, tdim: int,
                sizes: dict[str, str], lower: Iterable[float], upper: Iterable[float],
                sample_lower: Iterable[float], sample_upper: Iterable[float],
                wrap: Iterable[bool], extra: dict[str, str] | None = None) -> str:
    """:func:`driver_header` from the step function's C name, dimensions and work sizes.

    ``sizes`` maps ``LM_SZ_ARG``, ``LM_SZ_RES``, ``LM_SZ_IW`` and ``LM_SZ_W`` to C
    expressions (numbers, or the build layer's ``<step>_SZ_*`` macros); the other arguments
    are those of :func:`driver_header`.
    """
    macros = {
        "LM_N": str(dof), "LM_M": str(rows), "LM_TDIM": str(tdim), "LM_NSTATS": str(_N_STATS),
        "LM_NPARAMS": str(len(PARAMS)), "LM_STEP": step, **sizes,
        "LM_SOLVE": f"{prefix}_solve", "LM_BATCH": f"{prefix}_batch",
        "LM_CALL": f"{prefix}_call", "LM_RESULT": f"{prefix}_result",
        "LM_LOWER": _c_array(lower), "LM_UPPER": _c_array(upper),
        "LM_SAMPLE_LOWER": _c_array(sample_lower), "LM_SAMPLE_UPPER": _c_array(sample_upper),
        "LM_WRAP": "{" + ", ".join("1" if x else "0" for x in wrap) + "}",
        **(extra or {}),
    }
    lines = [f"/* ---- optik lm driver {prefix}: generated header ---- */",
             "#ifndef casadi_real", "#define casadi_real double", "#endif",
             "#ifndef casadi_int", "#define casadi_int long long int", "#endif"]
    lines += [f"#define {k} {v}" for k, v in macros.items()]
    lines.append(f"int {step}(const casadi_real** arg, casadi_real** res, casadi_int* iw, "
                 "casadi_real* w, int mem);")
    return "\n".join(lines) + "\n"


class CompiledIK:
    """The compiled solver of one robot, frame and task kind, built once.

    Args:
        robot: The robot.
        frame: The driven frame (default: the tip).
        kind: ``"pose"`` ((4, 4) targets) or ``"position"`` ((3,) targets).

    Raises:
        BuildError: No C compiler (or ``OPTIK_COMPILE=0``).
    """

    #: Extra compiler flags of the library (on top of the build layer's).
    FLAGS: tuple[str, ...] = ()

    def __init__(self, robot: Robot, frame: str | None = None, kind: str = "pose") -> None:
        if kind not in ("pose", "position"):
            raise InvalidInputError(f"kind must be 'pose' or 'position', got {kind!r}")
        # a weak reference: the per-robot cache below holds this solver while the robot lives,
        # and the solver must not keep the robot alive (it would never leave the cache)
        self._robot = weakref.ref(robot)
        self.dof = robot.dof
        # for the default solve's thin path (method.install_thin): the default start, built
        # on first use, and whether any revolute joint is unlimited (its answer then wrapped)
        self._default_start: NDArray[np.float64] | None = None
        self._free = True if robot._free_revolute.any() else None
        # the thin default solve of this solver (bound in C, method.install_thin), and the
        # list holding the other kind's (the target of the other shape goes there)
        self._thin: Callable[..., object] | None = None
        self._partner: list[object] = [None]
        name = robot.tip if frame is None else robot.model.check_frame(frame)
        if name is None:
            raise InvalidInputError(f"robot {robot.name!r} has several end frames "
                                    f"{list(robot.tips)}; pass frame=...")
        self.frame = name
        self.kind = kind
        self.tdim = 16 if kind == "pose" else 3
        self.rows = 6 if kind == "pose" else 3
        q = robot.q_sym
        td = ca.SX.sym("T_d", self.tdim)
        T = robot.fk_expr(frame)
        Jw = robot.jacobian_expr(frame)
        if kind == "pose":
            Td = ca.reshape(td, 4, 4).T  # the target arrives row-major
            e = sym.pose_error(T, Td)  # the one pose error (optik.spatial.pose_error)
            J = Jw
        else:
            e = td - T[:3, 3]
            J = Jw[:3, :]
        step = named_function(f"optik_{robot.name}_lm_{self.frame}_{kind}", [q, td], [e, J],
                              ["q", "T_d"], ["e", "J"], {"cse": True})
        tag = self._tag(robot, step.name())
        slo, shi = robot.sampling_bounds()
        lo, hi = robot.lower, robot.upper
        wrap = robot.revolute & (hi - lo > 2 * np.pi)
        self._prefix = f"{tag}_ik"
        header = functools.partial(driver_header, self._prefix, step, tdim=self.tdim, lower=lo,
                                   upper=hi, sample_lower=slo, sample_upper=shi, wrap=wrap)
        lib = self._build(robot, tag, step, header)
        self.library = lib
        self.params = np.array(list(PARAMS.values()), dtype=float)
        self._call = lib.method(f"{self._prefix}_call")
        # the bind of the thin default solve (driver.c's LM_RESULT; method.install_thin)
        self._bind_thin = lib.method(f"{self._prefix}_result")
        p, i, d, u = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_ulonglong
        # (ctypes releases the GIL around both: threads run them in parallel); a collision
        # build (.collision) takes one more pointer, the rows' data, after the parameters
        col = [p] * self._EXTRA_POINTERS
        self._solve = lib.symbol(f"{self._prefix}_solve", ctypes.c_int,
                                 [p, p, i, i, d, d, d, u, i, p, *col, p, p, p])
        self._batch = lib.symbol(f"{self._prefix}_batch", ctypes.c_int,
                                 [p, i, p, i, i, i, i, i, d, d, d, u, i, p, *col, p, p, p])

    #: Pointers the C solve takes after the parameters (the collision build's rows).
    _EXTRA_POINTERS = 0

    def _tag(self, robot: Robot, tag: str) -> str:
        """The C prefix of the library's functions (a subclass builds another library)."""
        return tag

    def _build(self, robot: Robot, tag: str, step: ca.Function,
               header: Callable[..., str]) -> Library:
        """The library: the step function and the driver.

        ``header(extra=...)`` makes the generated header.
        """
        return build([step], extra_c=header() + driver_c(), name=tag,
                     methods=[f"{self._prefix}_call", f"{self._prefix}_result"],
                     flags=self.FLAGS)

    def direct(self, n: int, starts: int, max_iter: int, timeout: float) -> bool:
        """Whether ``n`` solves are short enough for the calling thread (see DIRECT_WORK)."""
        return (0.0 < timeout and n * timeout <= DIRECT_BUDGET) or \
            n * starts * (max_iter + 1) * self.dof <= DIRECT_WORK

    @property
    def robot(self) -> Robot:
        """The robot this solver was built for.

        Raises:
            InvalidInputError: The robot no longer exists (keep it while using its solver).
        """
        r = self._robot()
        if r is None:
            raise InvalidInputError("the robot of this compiled solver no longer exists")
        return r

    def tuned(self, **params: float) -> NDArray[np.float64]:
        """The parameter vector of the C loop with some entries changed (see ``PARAMS``)."""
        bad = sorted(set(params) - PARAMS.keys())
        if bad:
            raise InvalidInputError(f"unknown loop parameter(s) {bad}; valid: {list(PARAMS)}")
        out = self.params.copy()
        for k, v in params.items():
            out[list(PARAMS).index(k)] = float(v)
        return out

    #: Length of the statistics vector of one solve.
    n_stats = _N_STATS

    def solve(self, target: FArr, q0: FArr, *, max_iter: int, starts: int, tol_p: float,
              tol_r: float, timeout: float, seed: int, mode: int,
              params: FArr | None = None, col: FArr | None = None) -> tuple[FArr, FArr]:
        """One solve: returns ``q`` (dof,) and the statistics (see :data:`STATS`).

        ``target`` is C-contiguous float64 with ``tdim`` entries, ``q0`` (dof,) likewise;
        ``timeout`` [s] 0 for none; ``params`` the loop's tuning (default :attr:`params`, see
        :meth:`tuned`); ``col`` the rows' data of a collision build (C-contiguous float64,
        :mod:`.collision`). A long solve (see :meth:`direct`) runs on a worker thread, the
        caller waiting interruptibly (Ctrl-C raises KeyboardInterrupt at once and stops the
        loop).
        """
        par = self.params if params is None else params
        extra = () if col is None else (col,)
        short = self.direct(1, starts, max_iter, timeout)
        if short and self._call is not None:
            return self._call(target, q0, max_iter, starts, tol_p, tol_r, timeout, seed, mode,
                              par, *extra)
        q = np.empty(self.dof)
        st = np.empty(self.n_stats)
        stop = np.zeros(1, dtype=np.intc)
        ptrs = [a.ctypes.data for a in extra]

        def run() -> None:
            self._solve(target.ctypes.data, q0.ctypes.data, max_iter, starts, tol_p, tol_r,
                        timeout, seed, mode, par.ctypes.data, *ptrs, stop.ctypes.data,
                        q.ctypes.data, st.ctypes.data)

        if short:
            run()
        else:
            _wait_interruptibly([run], 1, stop)
        return q, st

    def batch(self, targets: FArr, q0: FArr, *, shared_start: bool, max_iter: int,
              starts: int, tol_p: float, tol_r: float, timeout: float, seed: int, mode: int,
              workers: int, params: FArr | None = None, col: FArr | None = None
              ) -> tuple[FArr, FArr]:
        """N solves in C: targets (N, tdim) and starts (N, dof) (or one (dof,) start shared).

        The C loop runs without the GIL, on ``workers`` threads; the calling thread waits for
        them interruptibly: on Ctrl-C (or any exception while it waits) the loops stop at their
        next start and the exception propagates. A one-thread batch of little work (see
        :meth:`direct`) runs on the calling thread.

        ``col``: the rows' data of a collision build (see :meth:`solve`).

        Returns (N, dof) configurations and (N, n_stats) statistics.
        """
        n = targets.shape[0]
        dof = self.dof
        ns = self.n_stats
        Q = np.empty((n, dof))
        S = np.empty((n, ns))
        stride = 0 if shared_start else dof
        par = self.params if params is None else params
        stop = np.zeros(1, dtype=np.intc)
        ptrs = [] if col is None else [col.ctypes.data]

        def chunk(a: int, b: int) -> None:
            q0p = q0.ctypes.data + (0 if shared_start else a * dof * 8)
            self._batch(targets.ctypes.data + a * self.tdim * 8, self.tdim, q0p, stride,
                        b - a, a, max_iter, starts, tol_p, tol_r, timeout, seed, mode,
                        par.ctypes.data, *ptrs, stop.ctypes.data, Q.ctypes.data + a * dof * 8,
                        S.ctypes.data + a * ns * 8)

        workers = max(1, min(workers, n))
        if workers == 1 and self.direct(n, starts, max_iter, timeout):
            chunk(0, n)
            return Q, S
        # more chunks than workers, so that uneven targets balance out
        edges = [int(x) for x in np.linspace(0, n, 4 * workers + 1 if workers > 1 else 2)]
        _wait_interruptibly([functools.partial(chunk, a, b)
                             for a, b in itertools.pairwise(edges)], workers, stop)
        return Q, S


def compiled_ik(robot: Robot, frame: str | None = None, kind: str = "pose") -> CompiledIK:
    """The robot's :class:`CompiledIK` for ``frame`` and ``kind``, built once and cached.

    Kept by :meth:`Robot.cached` (key ``("lm", frame, kind)``): it lives as long as the
    robot; the solver refers to the robot weakly.
    """
    solver = robot.cached(("lm", frame, kind), lambda: CompiledIK(robot, frame, kind))
    if frame is None and robot._default_ik[kind == "pose"] is not solver:
        robot._default_ik[kind == "pose"] = solver
        for hook in ON_DEFAULT:  # the default solve's thin path (lm.method.install_thin)
            hook(robot, solver)
    elif frame is not None and solver._thin is None and solver._bind_thin is not None:
        for frame_hook in ON_FRAME:  # a named frame's thin path (lm.method.install_thin)
            frame_hook(robot, solver, frame)
    return solver


#: Called as ``hook(robot, solver)`` when the tip's solver of a kind is first handed out by
#: :func:`compiled_ik` (:mod:`.method` adds the install of the thin default solve).
ON_DEFAULT: list[Callable[[Robot, CompiledIK], None]] = []
#: Called as ``hook(robot, solver, frame)`` when a named frame's solver is handed out by
#: :func:`compiled_ik` before its thin call is bound (:mod:`.method`: the same install).
ON_FRAME: list[Callable[[Robot, CompiledIK, str], None]] = []


def cached(robot: Robot, frame: str | None, kind: str) -> CompiledIK | None:
    """The robot's compiled solver if it was built already (no lock, no build)."""
    got = robot.peek_cached(("lm", frame, kind))
    return got if isinstance(got, CompiledIK) else None
