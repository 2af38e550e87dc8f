"""The ``sqp`` plugin of ``method="nlp"``: CasADi's SQP iteration compiled into one C call.

The loop of ``sqpmethod`` as optik configures it (exact Hessian of the Lagrangian, made
positive definite by eigenvalue reflection per strongly connected block, an l1-merit
backtracking line search, the same stopping tests and tolerances) is the C file
``nlp_sqp.c`` next to this module; its QP goes to DAQP (the build that
:func:`optik.solvers.differential.cstep.daqp_library` loads: the ``daqp`` module's library or
the vendored MIT sources). CasADi generates the program's functions -- ``(x, p) -> (f, g)``,
``(x, p) -> (f, grad f, g, dg/dx)`` and the Hessian of the Lagrangian -- into the same
library (:func:`optik.build.build`), and one :meth:`CompiledSQP.solve` runs the whole
iteration there: no Python, no CasADi virtual machine between the iterations.

The same program, the same algorithm as ``sqpmethod``: the answers agree with
``plugin="sqpmethod"`` where both converge (the QP is strictly convex, so its solution does
not depend on the QP solver beyond rounding; ``tests/test_nlp_sqp.py`` compares them). What
differs is where the time goes: ``benchmarks/nlp.py`` has both in one run. One step differs
by default (``augment=1``): an indefinite Hessian is first made positive definite as
``B + rho A_E^T A_E`` over the QP's equality rows (the pose target's), which leaves the QP's
minimizer as it is where ``B`` is positive definite on their null space, and only else
eigen-reflected as ``sqpmethod`` does; the reflection alone changes ``B`` on that null space
and made the local convergence linear (the Panda's pose targets from random starts: the
gradient of the Lagrangian halved per iteration, one-call successes in 18 iterations at the
median, 13 with the augmentation; the successes the same). ``augment=0`` takes
``sqpmethod``'s steps exactly (the tests' step-by-step comparison).

:class:`~optik.solvers.nlp_problem.NLPProblem` builds a :class:`CompiledSQP` for
``plugin="sqp"`` (in the background, like the library of the other plugins; until it is
ready, and where nothing compiles, ``sqpmethod`` runs the same program on CasADi's virtual
machine, ``info["evaluation"] == "casadi"``).
"""

from __future__ import annotations

import ctypes
import functools
import math
import threading
from collections.abc import Mapping
from importlib import resources
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..build import build, named_function
from ..exceptions import InvalidOptionError, ShapeError

__all__ = ["OPTIONS", "STATS", "STATUS", "CompiledSQP", "check_options", "sqp_c"]

FArr = NDArray[np.float64]

#: The loop's options and their defaults, in the order of the C ``opt`` vector. The first
#: nine are ``sqpmethod``'s options of the same name (and optik's values of them);
#: ``qp_primal_tol`` is DAQP's primal feasibility tolerance (0: DAQP's own default, 1e-6),
#: ``max_iter_eig`` the sweeps of the Jacobi eigenvalue iteration per block, ``augment``
#: (1) an indefinite Hessian augmented on the equality rows before it is reflected (0:
#: reflected, ``sqpmethod``'s steps; see the module docstring).
OPTIONS: dict[str, float] = {
    "max_iter": 50,
    "min_iter": 0,
    "tol_pr": 1e-10,
    "tol_du": 1e-10,
    "min_step_size": 1e-12,
    "max_iter_ls": 3,
    "beta": 0.8,
    "c1": 1e-4,
    "convexify_margin": 1e-7,
    "qp_primal_tol": 1e-9,
    "max_iter_eig": 50,
    "warm_start": 1,
    "qp_curvature": 1e-3,
    "augment": 1,
}
#: Options that are whole numbers.
_INTEGER = ("max_iter", "min_iter", "max_iter_ls", "max_iter_eig", "warm_start", "augment")
#: The options ``sqpmethod`` takes under the same names (the fallback on CasADi's VM).
SQPMETHOD_NAMES = ("max_iter", "min_iter", "tol_pr", "tol_du", "min_step_size", "max_iter_ls",
                   "beta", "c1", "convexify_margin", "max_iter_eig")
#: The statistics vector of a solve.
STATS = ("status", "iter_count", "f", "pr_inf", "du_inf", "ls_failed", "qp_iter", "sigma",
         "polished", "cold_starts", "t_eval", "t_hessian", "t_qp", "t_polish",
         "qp_exitflag")
#: The statistics that are counts (whole numbers).
_COUNTS = frozenset(("iter_count", "ls_failed", "qp_iter", "polished", "cold_starts",
                     "qp_exitflag"))
#: The arguments of :meth:`CompiledSQP.solve` that go to C, in order.
_ARGS = ("x0", "p", "lbx", "ubx", "lbg", "ubg", "opts")
#: The C loop's status codes, as ``sqpmethod``'s return statuses (and optik's own).
STATUS = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded",
          2: "Search_Direction_Becomes_Too_Small", 3: "User_Requested_Stop",
          4: "Non_Regular_Sensitivities", 5: "QP_Failed", 6: "Out_Of_Memory",
          7: "No_QP_Solver"}


@functools.cache
def sqp_c() -> str:
    """The text of ``nlp_sqp.c``, the program-independent C loop (package data)."""
    from .differential.cstep import with_daqp_kept

    return with_daqp_kept(resources.files(__package__).joinpath("nlp_sqp.c").read_text(
        encoding="utf-8"))


def check_options(options: Mapping[str, Any], where: str = "plugin_options") -> dict[str, float]:
    """``options`` checked against :data:`OPTIONS`; the merged option vector as a dict.

    Raises:
        InvalidOptionError: An unknown name (the message lists the valid ones) or a value
            that is not a finite number of the option's kind (integers >= 0 where counted,
            ``beta`` and ``c1`` in (0, 1), tolerances >= 0).
    """
    out = dict(OPTIONS)
    for key, value in options.items():
        path = f"{where}[{key!r}]"
        if key not in OPTIONS:
            raise InvalidOptionError(f"plugin option {path} is not an option of the 'sqp' "
                                     f"plugin; valid: {', '.join(OPTIONS)}", option=path,
                                     valid=list(OPTIONS))
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
            raise InvalidOptionError(f"plugin option {path} must be a number, got {value!r:.60}",
                                     option=path)
        v = float(value)
        ok = math.isfinite(v) and v >= 0
        if key in _INTEGER:
            ok = ok and v == int(v)
        if key in ("beta", "c1"):
            ok = ok and 0 < v < 1
        if key in ("max_iter", "max_iter_eig"):
            ok = ok and v >= 1
        if not ok:
            kind = ("a whole number >= 1" if key in ("max_iter", "max_iter_eig") else
                    "a whole number >= 0" if key in _INTEGER else
                    "a number in (0, 1)" if key in ("beta", "c1") else "a finite number >= 0")
            raise InvalidOptionError(f"plugin option {path} must be {kind}, got {value!r:.60}",
                                     option=path)
        out[key] = v
    return out


def _blocks(H: ca.SX) -> tuple[list[int], list[int]]:
    """The strongly connected blocks of the Hessian's sparsity: offsets and the indices."""
    sp = H.sparsity() + H.sparsity().T
    _, idx, off = sp.scc()
    return [int(i) for i in off], [int(i) for i in idx]


def _header(prefix: str, fg: ca.Function, jac: ca.Function, hess: ca.Function, nx: int,
            ng: int, npar: int, blocks: tuple[list[int], list[int]],
            entries: tuple[str, str] | None = None) -> str:
    off, idx = blocks
    sizes = max(off[i + 1] - off[i] for i in range(len(off) - 1)) if len(off) > 1 else 1
    fs = (fg.name(), jac.name(), hess.name())
    called = entries or fs[:2]  # the loop's (f, g) and derivative functions

    def most(what: str) -> str:
        return _max([f"{n}_SZ_{what}" for n in fs])

    lines = [f"/* ---- optik compiled SQP {prefix}: generated header ---- */",
             '#include "api.h"',
             f"#define SQP_NX {nx}", f"#define SQP_NG {ng}", f"#define SQP_NP {npar}",
             f"#define SQP_FG {called[0]}", f"#define SQP_JAC {called[1]}",
             f"#define SQP_HESS {fs[2]}",
             f"#define SQP_SZ_ARG {most('ARG')}", f"#define SQP_SZ_RES {most('RES')}",
             f"#define SQP_SZ_IW {most('IW')}", f"#define SQP_SZ_W {most('W')}",
             f"#define SQP_NBLK {len(off) - 1}", f"#define SQP_BLK_MAX {max(1, sizes)}",
             "#define SQP_BLK_OFF {" + ", ".join(map(str, off)) + "}",
             "#define SQP_BLK_IDX {" + ", ".join(map(str, idx or [0])) + "}",
             f"#define SQP_SOLVE {prefix}_solve", f"#define SQP_BIND {prefix}_bind", ""]
    return "\n".join(lines)


def _max(terms: list[str]) -> str:
    out = terms[0]
    for t in terms[1:]:
        out = f"(({out}) > ({t}) ? ({out}) : ({t}))"
    return out


class CompiledSQP:
    """The compiled SQP loop of one program ``min f(x, p) s.t. bounds on x and g(x, p)``.

    Args:
        x: The (nx, 1) ``SX`` decision variables.
        p: The (np, 1) ``SX`` parameters.
        f: The scalar ``SX`` objective.
        g: The (ng, 1) ``SX`` rows.
        hess_lag: A ``casadi.Function`` ``(x, p, lam_f, lam_g) -> H`` to use as the Hessian
            of the Lagrangian (``sqpmethod``'s ``hess_lag``), or ``None`` for the exact one.
        jac_fg: A ``casadi.Function`` ``(x, p) -> (f, grad f, g, dg/dx)`` to use for the
            derivatives (``sqpmethod``'s ``jac_fg``: the problem's own, e.g. a large row's
            gradient by a reverse sweep), or ``None`` for CasADi's ``jacobian`` of ``g``.
        flags: Extra compiler flags of the library.
        external: Rows whose values the generated functions leave out and hand-written C
            adds (:class:`optik.solvers.nlp_collision.CompiledRow`, the minimum-distance
            row): its ``source(prefix, fg, jac)`` (the generated functions) gives the C of
            the two functions the loop calls instead of them and their names,
            ``bind(library, prefix)``
            is called once the library is loaded; ``None``: the generated functions alone.

    Raises:
        BuildError: No compiler, a compile error, or no DAQP to bind.
    """

    def __init__(self, x: ca.SX, p: ca.SX, f: ca.SX, g: ca.SX, *,
                 hess_lag: ca.Function | None = None, jac_fg: ca.Function | None = None,
                 flags: tuple[str, ...] = (), external: Any = None) -> None:
        from .differential.cstep import _entry_points, _include_flag, daqp_library

        self.nx, self.ng, self.np = int(x.numel()), int(g.numel()), int(p.numel())
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.ng)
        if hess_lag is None:
            H = ca.hessian(lam_f * f + (ca.dot(lam_g, g) if self.ng else 0), x)[0]
        else:
            H = hess_lag(x, p, lam_f, lam_g)
        blocks = _blocks(H)
        cse = {"cse": True}
        fg = named_function("optik_sqp_fg", [x, p], [f, g], ["x", "p"], ["f", "g"], cse)
        if jac_fg is None:
            gf, J = ca.gradient(f, x), ca.jacobian(g, x)
        else:
            _, gf, _, J = jac_fg(x, p)
        jac = named_function("optik_sqp_jac", [x, p], [f, ca.densify(gf), g, ca.densify(J)],
                             ["x", "p"], ["f", "gf", "g", "J"], cse)
        hess = named_function("optik_sqp_hess", [x, p, lam_f, lam_g], [ca.densify(H)],
                              ["x", "p", "lam_f", "lam_g"], ["H"], cse)
        prefix = f"{hess.name()}_{jac.name()}"[:120]
        ext_c, entries = ("", None) if external is None else \
            external.source(prefix, fg, jac)
        header = _header(prefix, fg, jac, hess, self.nx, self.ng, self.np, blocks, entries)
        daqp = daqp_library()
        lib = build([fg, jac, hess], extra_c=header + ext_c + sqp_c(), name="nlp_sqp",
                    flags=[_include_flag(), *flags], backend="ctypes")
        if external is not None:
            external.bind(lib, prefix)
        self.external = external
        ptr = ctypes.c_void_p
        bind = lib.symbol(f"{prefix}_bind", ctypes.c_int, [ptr] * 7)
        bind(*_entry_points(daqp))  # DAQP's one-shot call and those of the kept workspace
        self._solve = lib.symbol(f"{prefix}_solve", ctypes.c_int,
                                 [ptr] * 7 + [ctypes.c_double, ptr, ptr])
        self.library = lib
        self.blocks = blocks
        self._local = threading.local()

    def options(self, **changes: Any) -> FArr:
        """The option vector of the C loop (:data:`OPTIONS` with ``changes``, checked)."""
        return np.array(list(check_options(changes).values()), dtype=float)

    def solve(self, x0: FArr, p: FArr, lbx: FArr, ubx: FArr, lbg: FArr, ubg: FArr,
              opts: FArr, budget: float = 0.0) -> tuple[FArr, dict[str, Any]]:
        """One solve from ``x0`` (within the bounds): the last iterate and its statistics.

        Args:
            x0: (nx,) start.
            p: (np,) parameters.
            lbx: (nx,) lower bounds of ``x`` (``-inf`` allowed).
            ubx: (nx,) upper bounds of ``x`` (``inf`` allowed).
            lbg: (ng,) lower bounds of the rows.
            ubg: (ng,) upper bounds of the rows.
            opts: The option vector (:meth:`options`).
            budget: Wall-time budget [s], checked once per iteration (0: none; a budget
                that is already spent stops before the first QP).

        Returns:
            ``(x, stats)``: stats has ``return_status`` (``sqpmethod``'s names, see
            :data:`STATUS`), ``success``, ``iter_count``, ``f``, ``pr_inf``, ``du_inf``,
            ``ls_failed`` (line searches that ended at their trial limit), ``qp_iter``
            (DAQP's iterations in all) and ``sigma`` (the merit function's final penalty).
        """
        views, ptrs = self._buffers()
        ins = (x0, p, lbx, ubx, lbg, ubg, opts)
        for name, a, v in zip(_ARGS, ins, views[:7], strict=True):
            shape = np.shape(a)
            if shape != v.shape:
                raise ShapeError(name, f"({v.shape[0]},)", shape)
            v[:] = a
        self._solve(*ptrs[:6], ptrs[6], float(budget), ptrs[7], ptrs[8])
        x = views[7].copy()
        st = views[8].tolist()
        code = int(st[0])
        stats: dict[str, Any] = {"return_status": STATUS.get(code, f"status {code}"),
                                 "success": code == 0}
        for name, v in zip(STATS[1:], st[1:], strict=True):
            stats[name] = int(v) if name in _COUNTS else v
        return x, stats

    def _buffers(self) -> tuple[list[FArr], list[int]]:
        """This thread's argument buffers of the C call and their addresses (made once).

        One array holds ``x0, p, lbx, ubx, lbg, ubg, opts`` and the outputs ``x, stats``:
        a solve copies its arguments in and its answer out, so that no array's address is
        asked for per solve (numpy's ``.ctypes``: ~2 us each, nine per solve). Per thread:
        solves in several threads run at once (ctypes releases the GIL).
        """
        got: tuple[list[FArr], list[int]] | None = getattr(self._local, "buffers", None)
        if got is None:
            sizes = (self.nx, self.np, self.nx, self.nx, self.ng, self.ng, len(OPTIONS),
                     self.nx, len(STATS))
            buf = np.zeros(sum(sizes) + 1)  # (+1: a zero-length view still points inside)
            base = int(buf.ctypes.data)
            views, ptrs, at = [], [], 0
            for n in sizes:
                views.append(buf[at:at + n])
                ptrs.append(base + 8 * at)
                at += n
            got = self._local.buffers = (views, ptrs)
            self._local.array = buf
        return got
