"""The C side of the compiled one-shot solver: a loop with restarts around one compiled step.

:func:`driver_source` returns the hand-written C appended to the CasADi-generated step
function (see :mod:`optik.solvers.fast`). It holds, per robot/frame/task structure:

- ``<P>_solve``: one target; Levenberg-Marquardt steps of the compiled step function from
  ``q0`` and then from seeded random starts within the sampling bounds, until the target is
  reached (position and rotation-angle tolerances, iterates always within the joint limits),
  the starts are used up or the time budget is spent; three ways to choose among the
  solutions (first found, closest to ``q0``, highest manipulability);
- ``<P>_batch``: the same over ``N`` targets, each with its own seed derived from the
  target's index (so a chunked or threaded run gives the same answers);
- ``<P>_call``: a CPython fast-call entry point around ``<P>_solve`` (extension backend).

Everything is on the stack: the functions are reentrant and thread-safe (ctypes releases the
GIL around ``<P>_batch``, so threads run batches in parallel).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["STATS", "STATUS", "driver_source"]

#: Layout of the statistics vector each solve fills.
STATS = ("status", "iterations", "starts", "position_error", "rotation_error", "solutions",
         "time", "manipulability", "best_iterations")
#: Status codes of the C solver.
STATUS = {0: "converged", 1: "max_iterations", 2: "timeout", 3: "invalid target"}


def _c_array(values: Sequence[float]) -> str:
    out = []
    for v in values:
        if math.isinf(v):
            out.append("INFINITY" if v > 0 else "-INFINITY")
        else:
            out.append(repr(float(v)))
    return "{" + ", ".join(out) + "}"


_TEMPLATE = r"""
/* ---- optik compiled one-shot IK: P ---- */
#include <string.h>
#include <math.h>
#include <time.h>

#define @P@_N @NDOF@
#define @P@_M @NROWS@
#define @P@_NSTATS @NSTATS@
static const double @P@_lo[@P@_N] = @LOWER@;
static const double @P@_hi[@P@_N] = @UPPER@;
static const double @P@_slo[@P@_N] = @SLOWER@;
static const double @P@_shi[@P@_N] = @SUPPER@;

typedef unsigned long long @P@_u64;

static @P@_u64 @P@_mix(@P@_u64* s) {
  @P@_u64 z = (*s += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}
static double @P@_uniform(@P@_u64* s) {
  return (double)(@P@_mix(s) >> 11) * (1.0 / 9007199254740992.0);
}
static double @P@_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* whether a target is finite and, for a pose, a rigid transform (last row 0 0 0 1, the
   rotation block orthonormal within 1e-6 with determinant +1) */
static int @P@_valid(const double* Td) {
  int i, j, k;
  for (i = 0; i < @TDIM@; ++i) if (!isfinite(Td[i])) return 0;
  if (@TDIM@ == 16) {
    double det;
    if (Td[12] != 0.0 || Td[13] != 0.0 || Td[14] != 0.0 || Td[15] != 1.0) return 0;
    for (i = 0; i < 3; ++i) for (j = 0; j < 3; ++j) {
      double s = 0.0;
      for (k = 0; k < 3; ++k) s += Td[4 * k + i] * Td[4 * k + j];
      if (fabs(s - (i == j ? 1.0 : 0.0)) > 1e-6) return 0;
    }
    det = Td[0] * (Td[5] * Td[10] - Td[6] * Td[9]) - Td[1] * (Td[4] * Td[10] - Td[6] * Td[8])
        + Td[2] * (Td[4] * Td[9] - Td[5] * Td[8]);
    if (det < 0) return 0;
  }
  return 1;
}

/* log det of the (m x m) Gram matrix of J (m = min(rows, cols)) by Cholesky; -inf if singular */
static double @P@_logmanip(const double* J /* col-major @P@_M x @P@_N */) {
  double G[@P@_M < @P@_N ? @P@_M * @P@_M : @P@_N * @P@_N];
  int m = @P@_M < @P@_N ? @P@_M : @P@_N, i, j, k;
  double s, ld = 0.0;
  for (i = 0; i < m; ++i) for (j = 0; j < m; ++j) {
    s = 0.0;
    if (@P@_M <= @P@_N) { for (k = 0; k < @P@_N; ++k) s += J[i + k * @P@_M] * J[j + k * @P@_M]; }
    else { for (k = 0; k < @P@_M; ++k) s += J[k + i * @P@_M] * J[k + j * @P@_M]; }
    G[i * m + j] = s;
  }
  for (j = 0; j < m; ++j) {
    s = G[j * m + j];
    for (k = 0; k < j; ++k) s -= G[j * m + k] * G[j * m + k];
    if (!(s > 0.0)) return -INFINITY;
    G[j * m + j] = sqrt(s);
    ld += log(s);
    for (i = j + 1; i < m; ++i) {
      double t = G[i * m + j];
      for (k = 0; k < j; ++k) t -= G[i * m + k] * G[j * m + k];
      G[i * m + j] = t / G[j * m + j];
    }
  }
  return 0.5 * ld;
}

/* One target. Td: the target, row-major (16 numbers for a pose, 3 for a position).
   q0: the first start (clipped into the limits). mode 0: first solution; 1: the closest to q0
   (sum of squared joint differences); 2: the highest manipulability. Writes q_out (@P@_N) and
   stats (@P@_NSTATS, see STATS). Returns 0 (a solution), 1 (none within the starts), 2 (none
   within the time budget), 3 (an invalid target: nothing done). */
int @P@_solve(const double* Td, const double* q0, int max_iter, int max_starts, double tol_p,
            double tol_r, double budget, @P@_u64 seed, int mode, double* q_out, double* stats) {
  const casadi_real* arg[@STEP_SZ@_ARG];
  casadi_real* res[@STEP_SZ@_RES];
  casadi_int iw[@STEP_SZ@_IW];
  casadi_real w[@STEP_SZ@_W];
  double q[@P@_N], qn[@P@_N], e[@P@_M], best_q[@P@_N], sol_q[@P@_N];
  double t0 = budget > 0 ? @P@_now() : 0.0, err, best_err = INFINITY, sol_score = INFINITY;
  double ep, er, best_ep = INFINITY, best_er = INFINITY, sol_ep = 0.0, sol_er = 0.0;
  double sol_manip = -INFINITY, tp2 = tol_p * tol_p, tr2 = tol_r * tol_r, prev, scale;
  int r, k, i, total = 0, found = 0, status = 1, stall, sol_iter = 0;
  @P@_u64 s = seed;
  scale = 1.0 / tp2;
  if (!@P@_valid(Td)) {
    for (i = 0; i < @P@_NSTATS; ++i) stats[i] = 0.0;
    for (i = 0; i < @P@_N; ++i) q_out[i] = q0[i];
    stats[0] = 3.0;
    return 3;
  }
  for (i = 0; i < @STEP_SZ@_ARG; ++i) arg[i] = 0;
  for (i = 0; i < @STEP_SZ@_RES; ++i) res[i] = 0;
  for (i = 0; i < @P@_N; ++i) {
    double v = q0[i];
    q[i] = v < @P@_lo[i] ? @P@_lo[i] : (v > @P@_hi[i] ? @P@_hi[i] : v);
    best_q[i] = q[i];
  }
  arg[0] = q; arg[1] = Td; res[0] = e; res[1] = qn;
  for (r = 0; r < max_starts; ++r) {
    if (r > 0)
      for (i = 0; i < @P@_N; ++i)
        q[i] = @P@_slo[i] + (@P@_shi[i] - @P@_slo[i]) * @P@_uniform(&s);
    prev = INFINITY;
    stall = 0;
    for (k = 0; k < max_iter; ++k) {
      if (@STEP@(arg, res, iw, w, 0)) { status = 1; goto done; }
      ++total;
      ep = 0.0; er = 0.0;
      for (i = 0; i < 3 && i < @P@_M; ++i) ep += e[i] * e[i];
      for (i = 3; i < @P@_M; ++i) er += e[i] * e[i];
      if (ep <= tp2 && er <= tr2) {
        double score = 0.0;
        ++found;
        if (mode == 1) {
          for (i = 0; i < @P@_N; ++i) score += (q[i] - q0[i]) * (q[i] - q0[i]);
        } else if (mode == 2) {
          casadi_real J[@P@_M * @P@_N];
          const casadi_real* ja[@JAC_SZ@_ARG];
          casadi_real* jr[@JAC_SZ@_RES];
          casadi_int jiw[@JAC_SZ@_IW];
          casadi_real jw[@JAC_SZ@_W];
          for (i = 0; i < @JAC_SZ@_ARG; ++i) ja[i] = 0;
          for (i = 0; i < @JAC_SZ@_RES; ++i) jr[i] = 0;
          ja[0] = q; jr[0] = J;
          if (@JAC@(ja, jr, jiw, jw, 0)) score = INFINITY;
          else score = -@P@_logmanip(J);
        }
        if (found == 1 || score < sol_score) {
          sol_score = score;
          memcpy(sol_q, q, sizeof(q));
          sol_ep = ep; sol_er = er; sol_iter = total;
          if (mode == 2) sol_manip = -score;
        }
        status = 0;
        if (mode == 0) goto done;
        break; /* next start */
      }
      err = ep * scale + er / tr2;
      if (err < best_err) {
        best_err = err; memcpy(best_q, q, sizeof(q)); best_ep = ep; best_er = er;
      }
      if (err > 0.999 * prev) { if (++stall >= @STALL@) break; } else stall = 0;
      prev = err;
      memcpy(q, qn, sizeof(q));
      if (budget > 0 && @P@_now() - t0 > budget) { if (!found) status = 2; goto done; }
    }
    if (budget > 0 && @P@_now() - t0 > budget) { if (!found) status = 2; goto done; }
  }
done:
  if (found) { memcpy(q_out, sol_q, sizeof(q)); ep = sol_ep; er = sol_er; }
  else { memcpy(q_out, best_q, sizeof(q)); ep = best_ep; er = best_er; }
  stats[0] = (double)status;
  stats[1] = (double)total;
  stats[2] = (double)(r < max_starts ? r + 1 : max_starts);
  stats[3] = sqrt(ep);
  stats[4] = sqrt(er);
  stats[5] = (double)found;
  stats[6] = budget > 0 ? @P@_now() - t0 : 0.0;
  stats[7] = sol_manip;
  stats[8] = (double)sol_iter;
  return status;
}

/* N targets (row-major, tdim numbers each); q0s: N x @P@_N starts, or one shared start when
   q0_stride is 0. Target i uses the seed mixed from (seed, first + i), whatever the chunk. */
int @P@_batch(const double* Tds, int tdim, const double* q0s, int q0_stride, int n, int first,
            int max_iter, int max_starts, double tol_p, double tol_r, double budget,
            @P@_u64 seed, int mode, double* q_out, double* stats) {
  int i, ok = 0;
  for (i = 0; i < n; ++i) {
    @P@_u64 s = seed ^ (0xD1B54A32D192ED03ULL * (@P@_u64)(first + i + 1));
    (void)@P@_mix(&s);
    if (@P@_solve(Tds + (long long)i * tdim, q0s + (long long)i * q0_stride, max_iter, max_starts,
                tol_p, tol_r, budget, s, mode, q_out + (long long)i * @P@_N,
                stats + (long long)i * @P@_NSTATS) == 0) ++ok;
  }
  return ok;
}

#ifdef OPTIK_EXTENSION
/* call(Td, q0, max_iter, max_starts, tol_p, tol_r, budget, seed, mode) -> (q, stats) */
static PyObject* @P@_call(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  PyObject *td = NULL, *q0 = NULL, *q = NULL, *st = NULL, *out = NULL;
  npy_intp nq = @P@_N, ns = @P@_NSTATS;
  long max_iter, max_starts;
  double tol_p, tol_r, budget;
  unsigned long long seed;
  long mode;
  (void)self;
  if (nargs != 9) { PyErr_SetString(PyExc_TypeError, "expected 9 arguments"); return NULL; }
  td = PyArray_FROM_OTF(args[0], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  q0 = PyArray_FROM_OTF(args[1], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  if (!td || !q0) goto fail;
  if (PyArray_SIZE((PyArrayObject*)td) != @TDIM@ || PyArray_SIZE((PyArrayObject*)q0) != @P@_N) {
    PyErr_SetString(PyExc_ValueError, "wrong target or start size");
    goto fail;
  }
  max_iter = PyLong_AsLong(args[2]); max_starts = PyLong_AsLong(args[3]);
  tol_p = PyFloat_AsDouble(args[4]); tol_r = PyFloat_AsDouble(args[5]);
  budget = PyFloat_AsDouble(args[6]); seed = PyLong_AsUnsignedLongLongMask(args[7]);
  mode = PyLong_AsLong(args[8]);
  if (PyErr_Occurred()) goto fail;
  q = PyArray_SimpleNew(1, &nq, NPY_DOUBLE);
  st = PyArray_SimpleNew(1, &ns, NPY_DOUBLE);
  if (!q || !st) goto fail;
  @P@_solve((const double*)PyArray_DATA((PyArrayObject*)td),
          (const double*)PyArray_DATA((PyArrayObject*)q0), (int)max_iter, (int)max_starts,
          tol_p, tol_r, budget, (@P@_u64)seed, (int)mode,
          (double*)PyArray_DATA((PyArrayObject*)q), (double*)PyArray_DATA((PyArrayObject*)st));
  out = PyTuple_Pack(2, q, st);
fail:
  Py_XDECREF(td); Py_XDECREF(q0); Py_XDECREF(q); Py_XDECREF(st);
  return out;
}
#endif
"""


def driver_source(prefix: str, step: str, jac: str, *, dof: int, rows: int, tdim: int,
                  lower: Sequence[float], upper: Sequence[float],
                  sample_lower: Sequence[float], sample_upper: Sequence[float],
                  stall: int = 6) -> str:
    """The C driver for one compiled step function.

    Args:
        prefix: C prefix of the driver's symbols (``<prefix>_solve``, ``_batch``, ``_call``).
        step: C name of the CasADi step function ``(q, T_d) -> (e, q_next)``.
        jac: C name of the CasADi Jacobian function ``q -> J`` (manipulability).
        dof: Number of joints.
        rows: Rows of the task error (3 position, 6 pose).
        tdim: Numbers in a target (3 or 16).
        lower: (dof,) joint lower limits (-inf allowed).
        upper: (dof,) joint upper limits (+inf allowed).
        sample_lower: (dof,) finite lower bounds of the random restarts.
        sample_upper: (dof,) finite upper bounds of the random restarts.
        stall: Restart after this many steps without a 0.1 % decrease of the scaled error.
    """
    src = _TEMPLATE
    for key, val in (("NDOF", str(dof)), ("NROWS", str(rows)), ("NSTATS", str(len(STATS))),
                     ("TDIM", str(tdim)), ("SLOWER", _c_array(sample_lower)),
                     ("SUPPER", _c_array(sample_upper)), ("LOWER", _c_array(lower)),
                     ("UPPER", _c_array(upper)), ("STALL", str(int(stall))),
                     ("STEP_SZ", f"{step}_SZ"), ("JAC_SZ", f"{jac}_SZ"), ("STEP", step),
                     ("JAC", jac), ("P", prefix)):
        src = src.replace(f"@{key}@", val)
    return src
