"""The C side of the compiled one-shot solver: a loop with restarts around one compiled function.

:func:`driver_source` returns the hand-written C appended to the CasADi-generated function
``(q, T_d) -> (e, J)`` (see :mod:`optik.solvers.fast`). It holds, per robot/frame/task
structure:

- ``<P>_solve``: one target; damped least-squares steps (a Cholesky solve of the smaller of
  ``J J^T + lambda I`` and ``J^T J + lambda I``, an active set for the joint limits, wrapping
  of wide revolute joints) from ``q0`` and then from seeded random starts within the sampling
  bounds, until the target is reached (position and rotation-angle tolerances, iterates always
  within the joint limits), the starts are used up or the time budget (CPU time of the
  thread) is spent; three ways to choose among the solutions (first found, closest to ``q0``,
  highest manipulability); the tuning is a runtime vector (:data:`PARAMS`);
- ``<P>_batch``: the same over ``N`` targets, each with its own seed derived from the
  target's index (so a chunked or threaded run gives the same answers);
- ``<P>_call``: a CPython fast-call entry point around ``<P>_solve`` (extension backend).

Everything is on the stack: the functions are reentrant and thread-safe (ctypes releases the
GIL around ``<P>_batch``, so threads run batches in parallel).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

__all__ = ["PARAMS", "STATS", "STATUS", "driver_source"]

#: Layout of the statistics vector each solve fills.
STATS = ("status", "iterations", "starts", "position_error", "rotation_error", "solutions",
         "time", "manipulability", "best_iterations")
#: Status codes of the C solver.
STATUS = {0: "converged", 1: "max_iterations", 2: "timeout", 3: "invalid target or start"}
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


def _c_array(values: Iterable[float]) -> str:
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
#define @P@_K (@P@_M < @P@_N ? @P@_M : @P@_N)
#define @P@_NSTATS @NSTATS@
#define @P@_TWO_PI 6.283185307179586
static const double @P@_lo[@P@_N] = @LOWER@;
static const double @P@_hi[@P@_N] = @UPPER@;
static const double @P@_slo[@P@_N] = @SLOWER@;
static const double @P@_shi[@P@_N] = @SUPPER@;
static const int @P@_wrap[@P@_N] = @WRAP@; /* revolute with a range wider than a turn */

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
static double @P@_cpu(void) {
#ifdef CLOCK_THREAD_CPUTIME_ID
  struct timespec t;
  if (clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t) == 0)
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
#endif
  return @P@_now();
}
/* The budget is CPU time of the solving thread: the wall clock (cheap) is read often, and
   the thread's CPU clock (a system call) only when the wall clock says the budget is over. A
   solve the OS preempts is thus not cut short (its wall time is the budget plus the time the
   CPU was taken away). */
typedef struct { double budget, cpu0, deadline; } @P@_clock;
static void @P@_clock_start(@P@_clock* c, double budget) {
  c->budget = budget;
  if (budget > 0) { c->cpu0 = @P@_cpu(); c->deadline = @P@_now() + budget; }
}
static int @P@_clock_over(@P@_clock* c) {
  double now, used;
  if (!(c->budget > 0)) return 0;
  now = @P@_now();
  if (now <= c->deadline) return 0;
  used = @P@_cpu() - c->cpu0;
  if (used >= c->budget) return 1;
  c->deadline = now + (c->budget - used);
  return 0;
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

/* In-place Cholesky of the SPD (K x K) row-major A and solve A x = b (b overwritten by x).
   Returns 0, or 1 when a pivot is not positive (A numerically singular). */
static int @P@_chol_solve(double* A, double* b) {
  int i, j, k;
  for (j = 0; j < @P@_K; ++j) {
    double s = A[j * @P@_K + j];
    for (k = 0; k < j; ++k) s -= A[j * @P@_K + k] * A[j * @P@_K + k];
    if (!(s > 0.0)) return 1;
    s = sqrt(s);
    A[j * @P@_K + j] = s;
    for (i = j + 1; i < @P@_K; ++i) {
      double t = A[i * @P@_K + j];
      for (k = 0; k < j; ++k) t -= A[i * @P@_K + k] * A[j * @P@_K + k];
      A[i * @P@_K + j] = t / s;
    }
  }
  for (i = 0; i < @P@_K; ++i) {
    double t = b[i];
    for (k = 0; k < i; ++k) t -= A[i * @P@_K + k] * b[k];
    b[i] = t / A[i * @P@_K + i];
  }
  for (i = @P@_K - 1; i >= 0; --i) {
    double t = b[i];
    for (k = i + 1; k < @P@_K; ++k) t -= A[k * @P@_K + i] * b[k];
    b[i] = t / A[i * @P@_K + i];
  }
  return 0;
}

/* The damped least-squares step dq = J^T (J J^T + lam I)^-1 e (M <= N: an M x M system) or
   (J^T J + lam I)^-1 J^T e (M > N), J col-major M x N. Returns nonzero if singular. */
static int @P@_step(const double* J, const double* e, double lam, const int* fixed,
                    double* dq) {
  double A[@P@_K * @P@_K], b[@P@_K];
  int i, j, k;
  if (@P@_M <= @P@_N) {
    for (i = 0; i < @P@_M; ++i) {
      for (j = 0; j <= i; ++j) {
        double s = 0.0;
        for (k = 0; k < @P@_N; ++k)
          if (!fixed[k]) s += J[i + k * @P@_M] * J[j + k * @P@_M];
        A[i * @P@_K + j] = s;
        A[j * @P@_K + i] = s;
      }
      A[i * @P@_K + i] += lam;
      b[i] = e[i];
    }
    if (@P@_chol_solve(A, b)) return 1;
    for (k = 0; k < @P@_N; ++k) {
      double s = 0.0;
      if (!fixed[k]) for (i = 0; i < @P@_M; ++i) s += J[i + k * @P@_M] * b[i];
      dq[k] = s;
    }
  } else {
    for (i = 0; i < @P@_N; ++i) {
      double s;
      for (j = 0; j <= i; ++j) {
        s = 0.0;
        if (!fixed[i] && !fixed[j])
          for (k = 0; k < @P@_M; ++k) s += J[k + i * @P@_M] * J[k + j * @P@_M];
        A[i * @P@_K + j] = s;
        A[j * @P@_K + i] = s;
      }
      A[i * @P@_K + i] += lam;
      s = 0.0;
      if (!fixed[i]) for (k = 0; k < @P@_M; ++k) s += J[k + i * @P@_M] * e[k];
      b[i] = s;
    }
    if (@P@_chol_solve(A, b)) return 1;
    for (k = 0; k < @P@_N; ++k) dq[k] = fixed[k] ? 0.0 : b[k];
  }
  return 0;
}

/* q + dq into the limits: revolute joints with a range wider than a turn are first wrapped
   by whole turns, then everything is clipped. */
static void @P@_project(double* q, int wrap) {
  int i;
  for (i = 0; i < @P@_N; ++i) {
    double v = q[i];
    if (wrap && @P@_wrap[i] && (v < @P@_lo[i] || v > @P@_hi[i]) && isfinite(v)) {
      if (v > @P@_hi[i]) v -= @P@_TWO_PI * ceil((v - @P@_hi[i]) / @P@_TWO_PI);
      else v += @P@_TWO_PI * ceil((@P@_lo[i] - v) / @P@_TWO_PI);
    }
    q[i] = v < @P@_lo[i] ? @P@_lo[i] : (v > @P@_hi[i] ? @P@_hi[i] : v);
  }
}

/* log det of the (K x K) Gram matrix of J by Cholesky; -inf if singular */
static double @P@_logmanip(const double* J /* col-major @P@_M x @P@_N */) {
  double G[@P@_K * @P@_K], b[@P@_K];
  int i, j, k;
  double ld = 0.0;
  for (i = 0; i < @P@_K; ++i) {
    b[i] = 0.0;
    for (j = 0; j < @P@_K; ++j) {
      double s = 0.0;
      if (@P@_M <= @P@_N) { for (k = 0; k < @P@_N; ++k) s += J[i + k * @P@_M] * J[j + k * @P@_M]; }
      else { for (k = 0; k < @P@_M; ++k) s += J[k + i * @P@_M] * J[k + j * @P@_M]; }
      G[i * @P@_K + j] = s;
    }
  }
  if (@P@_chol_solve(G, b)) return -INFINITY;
  for (i = 0; i < @P@_K; ++i) ld += 2.0 * log(G[i * @P@_K + i]);
  return 0.5 * ld;
}

/* Tuning of the iteration (see PARAMS in _fast_c.py). */
typedef struct {
  double lam_e, lam_0, w_rot, max_step, stall_ratio, lam_up, lam_down;
  int stall, accept, active, wrap;
} @P@_par;

static void @P@_read_par(const double* p, @P@_par* o) {
  o->lam_e = p[0]; o->lam_0 = p[1]; o->w_rot = p[2]; o->max_step = p[3];
  o->stall_ratio = p[4]; o->stall = (int)p[5]; o->accept = (int)p[6];
  o->lam_up = p[7]; o->lam_down = p[8]; o->active = (int)p[9];
  o->wrap = (int)p[10];
}

static void @P@_errors(const double* e, double* ep, double* er) {
  int i;
  double a = 0.0, b = 0.0;
  for (i = 0; i < 3 && i < @P@_M; ++i) a += e[i] * e[i];
  for (i = 3; i < @P@_M; ++i) b += e[i] * e[i];
  *ep = a; *er = b;
}

/* One target. Td: the target, row-major (16 numbers for a pose, 3 for a position).
   q0: the first start (brought into the limits). mode 0: first solution; 1: the closest to q0
   (sum of squared joint differences); 2: the highest manipulability. par: tuning (PARAMS).
   Writes q_out (@P@_N) and stats (@P@_NSTATS, see STATS). Returns 0 (a solution), 1 (none
   within the starts), 2 (none within the time budget), 3 (an invalid target or start: nothing
   done). */
int @P@_solve(const double* Td, const double* q0, int max_iter, int max_starts, double tol_p,
              double tol_r, double budget, @P@_u64 seed, int mode, const double* par,
              double* q_out, double* stats) {
  const casadi_real* arg[@STEP_SZ@_ARG];
  casadi_real* res[@STEP_SZ@_RES];
  casadi_int iw[@STEP_SZ@_IW];
  casadi_real w[@STEP_SZ@_W];
  double q[@P@_N], qn[@P@_N], dq[@P@_N], best_q[@P@_N], sol_q[@P@_N];
  double e[@P@_M], J[@P@_M * @P@_N], en[@P@_M], Jn[@P@_M * @P@_N], we[@P@_M];
  double Jw[@P@_M * @P@_N], fix_d[@P@_N];
  int fixed[@P@_N], pass;
  double t0 = @P@_now(), best_err = INFINITY, sol_score = INFINITY;
  double ep, er, epn, ern, best_ep = INFINITY, best_er = INFINITY, sol_ep = 0.0;
  double sol_er = 0.0, sol_manip = -INFINITY, tp2 = tol_p * tol_p, tr2 = tol_r * tol_r;
  double wr, wr2, lam_mul;
  int r = 0, k, i, m, total = 0, found = 0, status = 1, stall, sol_iter = 0, ok;
  @P@_u64 s = seed;
  @P@_par P;
  @P@_clock clk;
  @P@_clock_start(&clk, budget);
  @P@_read_par(par, &P);
  wr = P.w_rot; wr2 = wr * wr;
  ok = @P@_valid(Td);
  for (i = 0; i < @P@_N; ++i) if (!isfinite(q0[i])) ok = 0;
  if (!ok) {
    for (i = 0; i < @P@_NSTATS; ++i) stats[i] = 0.0;
    for (i = 0; i < @P@_N; ++i) q_out[i] = q0[i];
    stats[0] = 3.0;
    return 3;
  }
  for (i = 0; i < @STEP_SZ@_ARG; ++i) arg[i] = 0;
  for (i = 0; i < @STEP_SZ@_RES; ++i) res[i] = 0;
  memcpy(q, q0, sizeof(q));
  @P@_project(q, P.wrap);
  memcpy(best_q, q, sizeof(q));
  arg[1] = Td;
  for (r = 0; r < max_starts; ++r) {
    double cur; /* the error scaled by the tolerances at q */
    if (r > 0)
      for (i = 0; i < @P@_N; ++i)
        q[i] = @P@_slo[i] + (@P@_shi[i] - @P@_slo[i]) * @P@_uniform(&s);
    stall = 0;
    lam_mul = 1.0;
    arg[0] = q; res[0] = e; res[1] = J;
    if (@STEP@(arg, res, iw, w, 0)) { status = 1; goto done; }
    ++total;
    @P@_errors(e, &ep, &er);
    for (k = 0; ; ++k) {
      double lam, errn;
      if (ep <= tp2 && er <= tr2) {
        double score = 0.0;
        ++found;
        if (mode == 1) {
          for (i = 0; i < @P@_N; ++i) score += (q[i] - q0[i]) * (q[i] - q0[i]);
        } else if (mode == 2) {
          score = -@P@_logmanip(J);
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
      cur = ep / tp2 + er / tr2;
      if (cur < best_err) {
        best_err = cur; memcpy(best_q, q, sizeof(q)); best_ep = ep; best_er = er;
      }
      if (k >= max_iter || stall >= P.stall) break;
      if ((k & 3) == 3 && @P@_clock_over(&clk)) { if (!found) status = 2; goto done; }
      /* the damped step on the weighted error (rotation rows times w_rot) */
      memcpy(we, e, sizeof(e));
      memcpy(Jw, J, sizeof(J));
      if (wr != 1.0) {
        for (m = 3; m < @P@_M; ++m) we[m] *= wr;
        for (i = 0; i < @P@_N; ++i) for (m = 3; m < @P@_M; ++m) Jw[m + i * @P@_M] *= wr;
      }
      lam = lam_mul * (P.lam_e * 0.5 * (ep + wr2 * er) + P.lam_0);
      for (i = 0; i < @P@_N; ++i) fixed[i] = 0;
      if (@P@_step(Jw, we, lam, fixed, dq) && @P@_step(Jw, we, lam + 1e-6, fixed, dq)) break;
      /* active set: a joint the step pushes through a limit stops at the limit, and the
         others are solved again for the rest of the error */
      for (pass = 0; pass < P.active; ++pass) {
        int more = 0;
        for (i = 0; i < @P@_N; ++i) {
          double v = q[i] + dq[i], d;
          if (fixed[i] || (P.wrap && @P@_wrap[i]) || (v >= @P@_lo[i] && v <= @P@_hi[i]))
            continue;
          d = (v < @P@_lo[i] ? @P@_lo[i] : @P@_hi[i]) - q[i];
          for (m = 0; m < @P@_M; ++m) we[m] -= Jw[m + i * @P@_M] * d;
          fixed[i] = 1; fix_d[i] = d; more = 1;
        }
        if (!more) break;
        if (@P@_step(Jw, we, lam, fixed, dq) && @P@_step(Jw, we, lam + 1e-6, fixed, dq)) break;
        for (i = 0; i < @P@_N; ++i) if (fixed[i]) dq[i] = fix_d[i];
      }
      if (P.max_step > 0) {
        double mx = 0.0;
        for (i = 0; i < @P@_N; ++i) if (fabs(dq[i]) > mx) mx = fabs(dq[i]);
        if (mx > P.max_step) for (i = 0; i < @P@_N; ++i) dq[i] *= P.max_step / mx;
      }
      for (i = 0; i < @P@_N; ++i) qn[i] = q[i] + dq[i];
      @P@_project(qn, P.wrap);
      arg[0] = qn; res[0] = en; res[1] = Jn;
      if (@STEP@(arg, res, iw, w, 0)) { status = 1; goto done; }
      ++total;
      @P@_errors(en, &epn, &ern);
      errn = epn / tp2 + ern / tr2;
      stall = errn < P.stall_ratio * cur ? 0 : stall + 1;
      if (P.accept) {
        if (!(epn + wr2 * ern < ep + wr2 * er)) { lam_mul *= P.lam_up; continue; }
        lam_mul *= P.lam_down;
        if (lam_mul < 1.0) lam_mul = 1.0;
      }
      memcpy(q, qn, sizeof(q)); memcpy(e, en, sizeof(e)); memcpy(J, Jn, sizeof(J));
      ep = epn; er = ern;
    }
    if (@P@_clock_over(&clk)) { if (!found) status = 2; goto done; }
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
  stats[6] = @P@_now() - t0;
  stats[7] = sol_manip;
  stats[8] = (double)sol_iter;
  return status;
}

/* N targets (row-major, tdim numbers each); q0s: N x @P@_N starts, or one shared start when
   q0_stride is 0. Target i uses the seed mixed from (seed, first + i), whatever the chunk. */
int @P@_batch(const double* Tds, int tdim, const double* q0s, int q0_stride, int n, int first,
              int max_iter, int max_starts, double tol_p, double tol_r, double budget,
              @P@_u64 seed, int mode, const double* par, double* q_out, double* stats) {
  int i, ok = 0;
  for (i = 0; i < n; ++i) {
    @P@_u64 s = seed ^ (0xD1B54A32D192ED03ULL * (@P@_u64)(first + i + 1));
    (void)@P@_mix(&s);
    if (@P@_solve(Tds + (long long)i * tdim, q0s + (long long)i * q0_stride, max_iter,
                  max_starts, tol_p, tol_r, budget, s, mode, par,
                  q_out + (long long)i * @P@_N, stats + (long long)i * @P@_NSTATS) == 0) ++ok;
  }
  return ok;
}

#ifdef OPTIK_EXTENSION
/* call(Td, q0, max_iter, max_starts, tol_p, tol_r, budget, seed, mode, par) -> (q, stats) */
static PyObject* @P@_call(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  PyObject *td = NULL, *q0 = NULL, *pa = NULL, *q = NULL, *st = NULL, *out = NULL;
  npy_intp nq = @P@_N, ns = @P@_NSTATS;
  long max_iter, max_starts;
  double tol_p, tol_r, budget;
  unsigned long long seed;
  long mode;
  (void)self;
  if (nargs != 10) { PyErr_SetString(PyExc_TypeError, "expected 10 arguments"); return NULL; }
  td = PyArray_FROM_OTF(args[0], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  q0 = PyArray_FROM_OTF(args[1], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  pa = PyArray_FROM_OTF(args[9], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  if (!td || !q0 || !pa) goto fail;
  if (PyArray_SIZE((PyArrayObject*)td) != @TDIM@ || PyArray_SIZE((PyArrayObject*)q0) != @P@_N
      || PyArray_SIZE((PyArrayObject*)pa) != @NPARAMS@) {
    PyErr_SetString(PyExc_ValueError, "wrong target, start or parameter size");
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
            (const double*)PyArray_DATA((PyArrayObject*)pa),
            (double*)PyArray_DATA((PyArrayObject*)q), (double*)PyArray_DATA((PyArrayObject*)st));
  out = PyTuple_Pack(2, q, st);
fail:
  Py_XDECREF(td); Py_XDECREF(q0); Py_XDECREF(pa); Py_XDECREF(q); Py_XDECREF(st);
  return out;
}
#endif
"""


def driver_source(prefix: str, step: str, *, dof: int, rows: int, tdim: int,
                  lower: Iterable[float], upper: Iterable[float],
                  sample_lower: Iterable[float], sample_upper: Iterable[float],
                  wrap: Iterable[bool]) -> str:
    """The C driver for one compiled error-and-Jacobian function.

    Args:
        prefix: C prefix of the driver's symbols (``<prefix>_solve``, ``_batch``, ``_call``).
        step: C name of the CasADi function ``(q, T_d) -> (e, J)`` (task error (rows,) and
            its Jacobian (rows, dof), column-major).
        dof: Number of joints.
        rows: Rows of the task error (3 position, 6 pose).
        tdim: Numbers in a target (3 or 16).
        lower: (dof,) joint lower limits (-inf allowed).
        upper: (dof,) joint upper limits (+inf allowed).
        sample_lower: (dof,) finite lower bounds of the random restarts.
        sample_upper: (dof,) finite upper bounds of the random restarts.
        wrap: (dof,) joints wrapped by whole turns before clipping (revolute, with a range
            wider than a turn).
    """
    src = _TEMPLATE
    for key, val in (("NDOF", str(dof)), ("NROWS", str(rows)), ("NSTATS", str(len(STATS))),
                     ("NPARAMS", str(len(PARAMS))), ("TDIM", str(tdim)),
                     ("SLOWER", _c_array(sample_lower)), ("SUPPER", _c_array(sample_upper)),
                     ("LOWER", _c_array(lower)), ("UPPER", _c_array(upper)),
                     ("WRAP", "{" + ", ".join("1" if x else "0" for x in wrap) + "}"),
                     ("STEP_SZ", f"{step}_SZ"), ("STEP", step), ("P", prefix)):
        src = src.replace(f"@{key}@", val)
    return src
