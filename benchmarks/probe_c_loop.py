"""Probe for the fast-IK work: a C loop (early exit, restarts) around one compiled LM step.

    python3 benchmarks/probe_c_loop.py [panda|ur5|iiwa14|...] [--n N]

Not an optik API: it measures what the roadmap's compiled one-shot solver can reach on this
machine. The step is written with optik's own model (``robot.fk_expr``, ``jacobian_expr``,
``optik.spatial.sym``): ``dq = (J^T J + (E + 1e-9) I)^-1 J^T e`` with ``E = 1/2 e^T e``, then
clipped to the limits; CasADi generates its C code; a small C driver iterates it up to 30 times
per start, exits as soon as ``E < tol``, and restarts from xorshift-random configurations
within the limits (up to 50). Targets and starts follow the IK race protocol (seeded, FK of
random configurations); every success is re-checked by ``robot.fk`` (1e-6 m, 1e-5 rad, limits).
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time

import casadi as ca
import numpy as np

import optik
from optik.build import Library, build, compiler
from optik.spatial import angle_between, sym

_DRIVER = r"""
#include <string.h>
static unsigned long long optik_rng = 88172645463325252ULL;
static double optik_urand(void) {
  optik_rng ^= optik_rng << 13; optik_rng ^= optik_rng >> 7; optik_rng ^= optik_rng << 17;
  return (double)(optik_rng >> 11) * (1.0 / 9007199254740992.0);
}
int probe_solve(const double* q0, const double* Td, const double* lo, const double* hi, int n,
                int max_iter, int restarts, double tol, double* q_out, int* evals) {
  double q[64], qn[64], E = 0.0;
  const casadi_real* arg[lmstep_SZ_ARG]; casadi_real* res[lmstep_SZ_RES];
  casadi_int iw[lmstep_SZ_IW]; casadi_real w[lmstep_SZ_W];
  int r, k, i, total = 0;
  memcpy(q, q0, (size_t)n * sizeof(double));
  for (r = 0; r <= restarts; ++r) {
    if (r > 0) for (i = 0; i < n; ++i) q[i] = lo[i] + (hi[i] - lo[i]) * optik_urand();
    for (k = 0; k < max_iter; ++k) {
      arg[0] = q; arg[1] = Td; res[0] = qn; res[1] = &E;
      lmstep(arg, res, iw, w, 0);
      ++total;
      if (E < tol) { memcpy(q_out, q, (size_t)n * sizeof(double)); *evals = total; return r; }
      memcpy(q, qn, (size_t)n * sizeof(double));
    }
  }
  memcpy(q_out, q, (size_t)n * sizeof(double)); *evals = total; return -1;
}
"""


def build_probe(robot: optik.Robot) -> Library:
    q = robot.q_sym
    Td = ca.SX.sym("T_d", 4, 4)
    T, J = robot.fk_expr(), robot.jacobian_expr()
    e = ca.vertcat(Td[:3, 3] - T[:3, 3], sym.orientation_error(T[:3, :3], Td[:3, :3]))
    E = 0.5 * ca.dot(e, e)
    A = ca.mtimes(J.T, J) + (E + 1e-9) * ca.SX.eye(robot.dof)
    qn = ca.fmin(ca.fmax(q + ca.solve(A, ca.mtimes(J.T, e)), robot.lower), robot.upper)
    step = ca.Function("lmstep", [q, Td], [qn, E], {"cse": True})
    if compiler() is None:
        raise SystemExit("needs a C compiler")
    return build([step], extra_c=_DRIVER, name=f"probe_{robot.name}")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("robot", nargs="?", default="panda")
    ap.add_argument("--n", type=int, default=1000)
    args = ap.parse_args(argv)
    robot = optik.robots.load(args.robot)
    lib = build_probe(robot)
    solve = lib.symbol("probe_solve", ctypes.c_int, [ctypes.c_void_p] * 4 + [ctypes.c_int] * 3
                       + [ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p])
    rng = np.random.default_rng(0)
    targets = robot.fk_batch(robot.random_configurations(args.n, rng=rng))
    starts = robot.random_configurations(args.n, rng=rng)
    lo, hi = (np.ascontiguousarray(b) for b in robot.sampling_bounds())
    q_out, evals = np.zeros(robot.dof), ctypes.c_int(0)
    times, ok, counts = [], 0, []
    for T, q0 in zip(targets, starts, strict=True):
        TdF = np.asfortranarray(T)
        t = time.perf_counter()
        r = solve(q0.ctypes.data, TdF.ctypes.data, lo.ctypes.data, hi.ctypes.data,
                            robot.dof, 30, 50, 0.5e-13, q_out.ctypes.data, ctypes.byref(evals))
        times.append(time.perf_counter() - t)
        Tq = robot.fk(q_out)
        ok += bool(r >= 0 and np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
                   and angle_between(Tq[:3, :3], T[:3, :3]) < 1e-5 and robot.within_limits(q_out))
        counts.append(evals.value)
    out = {"success": ok / args.n, "median_us": 1e6 * float(np.median(times)),
           "p90_us": 1e6 * float(np.percentile(times, 90)),
           "median_steps": float(np.median(counts))}
    print(f"{args.robot}: C loop around a compiled LM step (30 iterations x up to 50 restarts), "
          f"N = {args.n}: tight success {100 * out['success']:.1f} %, median "
          f"{out['median_us']:.1f} us, p90 {out['p90_us']:.1f} us, median steps "
          f"{out['median_steps']:.0f}")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
