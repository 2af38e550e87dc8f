/* optik's compiled one-shot IK driver (method "lm"): damped least-squares steps with restarts
   around one CasADi-generated function (q, T_d) -> (e, J).

   This file is compiled once per robot, frame and task kind, in one translation unit after the
   CasADi-generated code and a small generated header (optik/solvers/lm/compiled.py,
   driver_header) that defines the per-robot part:

     LM_N, LM_M, LM_TDIM       joints, rows of the task error (3 or 6), numbers in a target
     LM_NSTATS, LM_NPARAMS     lengths of the statistics and parameter vectors
     LM_STEP                   the CasADi function (declared there), and its work sizes
                               LM_SZ_ARG, LM_SZ_RES, LM_SZ_IW, LM_SZ_W
     LM_LOWER, LM_UPPER        (LM_N) joint limits, initializers ({...}; +-INFINITY allowed)
     LM_SAMPLE_LOWER/_UPPER    (LM_N) finite bounds of the random restarts
     LM_WRAP                   (LM_N) 1 for a revolute joint with a range wider than a turn
     LM_SOLVE, LM_BATCH        the exported names of lm_solve and lm_batch (unique per robot,
     LM_CALL                   so that no two libraries share a symbol), and of the CPython
     LM_RESULT                 entry points (extension backend only): the solve's call, and
                               the bind of the thin default solve (at the end of this file)

   A collision build (optik/solvers/lm/collision.py) also defines LM_COLLISION, and
   collision.c (the ball rows and the null-space step) precedes this file: the solve then
   takes the rows' data `col` after `par`, accepts a solution only when the smallest row is
   at least the margin (rows are lower bounds of the exact distances), pushes a solution that
   reaches the target but collides along the null space of the task, and reports the best
   such candidate when no start finds a free solution (see the loop below).

   Everything else here is the same for every robot. All state is on the stack: the functions
   are reentrant and thread-safe (ctypes releases the GIL around LM_BATCH, so threads run
   batches in parallel). Compiled with -ffp-contract=off (no fused multiply-adds): the results
   are bit-identical on every evaluation path. Kept warning-free under -Wall -Wextra
   (tests/test_fast.py compiles it so). */
#ifndef LM_N
#error "compile driver.c after its generated header (optik.solvers.lm.compiled.driver_header)"
#endif

#include <string.h>
#include <math.h>
#include <time.h>

#define LM_K (LM_M < LM_N ? LM_M : LM_N)
#define LM_TWO_PI 6.283185307179586
static const double lm_lo[LM_N] = LM_LOWER;
static const double lm_hi[LM_N] = LM_UPPER;
static const double lm_slo[LM_N] = LM_SAMPLE_LOWER;
static const double lm_shi[LM_N] = LM_SAMPLE_UPPER;
static const int lm_wrap[LM_N] = LM_WRAP; /* revolute with a range wider than a turn */

typedef unsigned long long lm_u64;

#ifdef LM_COLLISION
#define LM_COL_PARAM const double* col,
#define LM_COL_ARG col,
#else
#define LM_COL_PARAM
#define LM_COL_ARG
#endif

/* splitmix64: the random restarts, seeded per solve */
static lm_u64 lm_mix(lm_u64* s) {
  lm_u64 z = (*s += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}
static double lm_uniform(lm_u64* s) {
  return (double)(lm_mix(s) >> 11) * (1.0 / 9007199254740992.0);
}
static double lm_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}
static double lm_cpu(void) {
#ifdef CLOCK_THREAD_CPUTIME_ID
  struct timespec t;
  if (clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t) == 0)
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
#endif
  return lm_now();
}
/* The budget is CPU time of the solving thread. Its clock is a system call (~0.5 us on a VM,
   as long as a whole short solve), so it is first read once the solve has run for a window of
   wall time -- a sixteenth of the budget, at most LM_CPU_WINDOW -- and the budget is counted
   from there on: a solve shorter than the window never reads it, a longer one takes at most
   the budget plus the window in CPU time (never less than the budget; both to the checks'
   granularity, every 4 steps and at the end of each start). From then on the wall
   clock (cheap) is read at every check, and the thread's CPU clock only when the wall clock
   says the budget is over. A solve the OS preempts is thus not cut short (its wall time is the
   budget, the window and the time the CPU was taken away). */
#define LM_CPU_WINDOW 1e-4
typedef struct { double budget, cpu0, deadline; int counting; } lm_clock;
static void lm_clock_start(lm_clock* c, double budget, double t0) {
  double window = budget / 16.0 < LM_CPU_WINDOW ? budget / 16.0 : LM_CPU_WINDOW;
  c->budget = budget;
  c->cpu0 = 0.0;
  c->counting = 0;
  c->deadline = budget > 0 ? t0 + window : 0.0;
}
static int lm_clock_over(lm_clock* c) {
  double now, used;
  if (!(c->budget > 0)) return 0;
  now = lm_now();
  if (now <= c->deadline) return 0;
  if (!c->counting) { /* the window is over: the budget counts from here */
    c->counting = 1;
    c->cpu0 = lm_cpu();
    c->deadline = now + c->budget;
    return 0;
  }
  used = lm_cpu() - c->cpu0;
  if (used >= c->budget) return 1;
  c->deadline = now + (c->budget - used);
  return 0;
}

/* whether a target is finite and, for a pose, a rigid transform (last row 0 0 0 1, the
   rotation block orthonormal within 1e-6 with determinant +1) */
static int lm_valid(const double* Td) {
  int i, j, k;
  for (i = 0; i < LM_TDIM; ++i) if (!isfinite(Td[i])) return 0;
  if (LM_TDIM == 16) {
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

/* In-place Cholesky of the SPD (n x n) row-major A; 1 if a pivot is not positive. */
static int lm_cholf(double* A, int n) {
  int i, j, k;
  for (j = 0; j < n; ++j) {
    double s = A[j * n + j];
    for (k = 0; k < j; ++k) s -= A[j * n + k] * A[j * n + k];
    if (!(s > 0.0)) return 1;
    s = sqrt(s);
    A[j * n + j] = s;
    for (i = j + 1; i < n; ++i) {
      double t = A[i * n + j];
      for (k = 0; k < j; ++k) t -= A[i * n + k] * A[j * n + k];
      A[i * n + j] = t / s;
    }
  }
  return 0;
}

/* Solve L L^T x = b with the factor of lm_cholf (b overwritten by x). */
static void lm_chols(const double* L, int n, double* b) {
  int i, k;
  for (i = 0; i < n; ++i) {
    double t = b[i];
    for (k = 0; k < i; ++k) t -= L[i * n + k] * b[k];
    b[i] = t / L[i * n + i];
  }
  for (i = n - 1; i >= 0; --i) {
    double t = b[i];
    for (k = i + 1; k < n; ++k) t -= L[k * n + i] * b[k];
    b[i] = t / L[i * n + i];
  }
}

/* In-place Cholesky of the SPD (K x K) row-major A and solve A x = b (b overwritten by x).
   Returns 0, or 1 when a pivot is not positive (A numerically singular). */
static int lm_chol_solve(double* A, double* b) {
  if (lm_cholf(A, LM_K)) return 1;
  lm_chols(A, LM_K, b);
  return 0;
}

/* The damped least-squares step dq = J^T (J J^T + lam I)^-1 e (M <= N: an M x M system) or
   (J^T J + lam I)^-1 J^T e (M > N), J col-major M x N. Returns nonzero if singular. */
static int lm_step(const double* J, const double* e, double lam, const int* fixed,
                   double* dq) {
  double A[LM_K * LM_K], b[LM_K];
  int i, j, k;
  if (LM_M <= LM_N) {
    for (i = 0; i < LM_M; ++i) {
      for (j = 0; j <= i; ++j) {
        double s = 0.0;
        for (k = 0; k < LM_N; ++k)
          if (!fixed[k]) s += J[i + k * LM_M] * J[j + k * LM_M];
        A[i * LM_K + j] = s;
        A[j * LM_K + i] = s;
      }
      A[i * LM_K + i] += lam;
      b[i] = e[i];
    }
    if (lm_chol_solve(A, b)) return 1;
    for (k = 0; k < LM_N; ++k) {
      double s = 0.0;
      if (!fixed[k]) for (i = 0; i < LM_M; ++i) s += J[i + k * LM_M] * b[i];
      dq[k] = s;
    }
  } else {
    for (i = 0; i < LM_N; ++i) {
      double s;
      for (j = 0; j <= i; ++j) {
        s = 0.0;
        if (!fixed[i] && !fixed[j])
          for (k = 0; k < LM_M; ++k) s += J[k + i * LM_M] * J[k + j * LM_M];
        A[i * LM_K + j] = s;
        A[j * LM_K + i] = s;
      }
      A[i * LM_K + i] += lam;
      s = 0.0;
      if (!fixed[i]) for (k = 0; k < LM_M; ++k) s += J[k + i * LM_M] * e[k];
      b[i] = s;
    }
    if (lm_chol_solve(A, b)) return 1;
    for (k = 0; k < LM_N; ++k) dq[k] = fixed[k] ? 0.0 : b[k];
  }
  return 0;
}

/* q + dq into the limits: revolute joints with a range wider than a turn are first wrapped
   by whole turns, then everything is clipped. */
static void lm_project(double* q, int wrap) {
  int i;
  for (i = 0; i < LM_N; ++i) {
    double v = q[i];
    if (wrap && lm_wrap[i] && (v < lm_lo[i] || v > lm_hi[i]) && isfinite(v)) {
      if (v > lm_hi[i]) v -= LM_TWO_PI * ceil((v - lm_hi[i]) / LM_TWO_PI);
      else v += LM_TWO_PI * ceil((lm_lo[i] - v) / LM_TWO_PI);
    }
    q[i] = v < lm_lo[i] ? lm_lo[i] : (v > lm_hi[i] ? lm_hi[i] : v);
  }
}

/* log det of the (K x K) Gram matrix of J (col-major M x N) by Cholesky; -inf if singular */
static double lm_logmanip(const double* J) {
  double G[LM_K * LM_K], b[LM_K];
  int i, j, k;
  double ld = 0.0;
  for (i = 0; i < LM_K; ++i) {
    b[i] = 0.0;
    for (j = 0; j < LM_K; ++j) {
      double s = 0.0;
      if (LM_M <= LM_N) { for (k = 0; k < LM_N; ++k) s += J[i + k * LM_M] * J[j + k * LM_M]; }
      else { for (k = 0; k < LM_M; ++k) s += J[k + i * LM_M] * J[k + j * LM_M]; }
      G[i * LM_K + j] = s;
    }
  }
  if (lm_chol_solve(G, b)) return -INFINITY;
  for (i = 0; i < LM_K; ++i) ld += 2.0 * log(G[i * LM_K + i]);
  return 0.5 * ld;
}

/* Tuning of the iteration (PARAMS in optik/solvers/lm/compiled.py, in this order). */
typedef struct {
  double lam_e, lam_0, w_rot, max_step, stall_ratio, lam_up, lam_down;
  int stall, accept, active, wrap;
} lm_par;

static void lm_read_par(const double* p, lm_par* o) {
  o->lam_e = p[0]; o->lam_0 = p[1]; o->w_rot = p[2]; o->max_step = p[3];
  o->stall_ratio = p[4]; o->stall = (int)p[5]; o->accept = (int)p[6];
  o->lam_up = p[7]; o->lam_down = p[8]; o->active = (int)p[9];
  o->wrap = (int)p[10];
}

/* squared position and rotation parts of the task error */
static void lm_errors(const double* e, double* ep, double* er) {
  int i;
  double a = 0.0, b = 0.0;
  for (i = 0; i < 3 && i < LM_M; ++i) a += e[i] * e[i];
  for (i = 3; i < LM_M; ++i) b += e[i] * e[i];
  *ep = a; *er = b;
}

/* One target. Td: the target, row-major (16 numbers for a pose, 3 for a position).
   q0: the first start (brought into the limits). mode 0: first solution; 1: the closest to q0
   (sum of squared joint differences); 2: the highest manipulability. par: tuning (PARAMS).
   stop: NULL, or a flag another thread may set to end the solve before its next start (a
   long solve the caller interrupts, e.g. on Ctrl-C). Writes q_out (LM_N) and stats
   (LM_NSTATS, see STATS). Returns 0 (a solution), 1 (none within the starts), 2 (none within
   the time budget), 3 (an invalid target or start: nothing done), 4 (stopped by the flag:
   the best so far).

   Collision build: `col` holds the rows (collision.c), par[LM_NPARAMS_BASE...] the margin
   and the push's tuning (COLLISION_PARAMS in collision.py). A start that reaches the target
   with its smallest row below the margin is not a solution: it is kept as a candidate (the
   one with the largest smallest row is returned when no start finds a free solution, flagged
   in the stats) and, once push_after starts before it did the same, pushed -- damped
   least-squares steps on the task plus a Gauss-Newton step of the rows below margin + buffer
   in the null space of the task -- for up to push_iter more steps, until it is free (a
   solution), or its smallest row stops growing for push_stall steps. The rows of the rigid
   groups (links moving with the driven frame against the scene: the same at every solution of
   a pose target) do not decide acceptance; their minimum is reported for the caller's exact
   check. After give_up colliding starts without a free solution the solve returns its best
   candidate for the exact check. */
int LM_SOLVE(const double* Td, const double* q0, int max_iter, int max_starts, double tol_p,
             double tol_r, double budget, lm_u64 seed, int mode, const double* par,
             LM_COL_PARAM const volatile int* stop, double* q_out, double* stats) {
  const casadi_real* arg[LM_SZ_ARG];
  casadi_real* res[LM_SZ_RES];
  casadi_int iw[LM_SZ_IW];
  casadi_real w[LM_SZ_W];
  double q[LM_N], qn[LM_N], dq[LM_N], best_q[LM_N], sol_q[LM_N];
  double e[LM_M], J[LM_M * LM_N], en[LM_M], Jn[LM_M * LM_N], we[LM_M];
  double Jw[LM_M * LM_N], fix_d[LM_N];
  int fixed[LM_N], pass;
  double t0 = lm_now(), best_err = INFINITY, sol_score = INFINITY;
  double ep, er, epn, ern, best_ep = INFINITY, best_er = INFINITY, sol_ep = 0.0;
  double sol_er = 0.0, sol_manip = -INFINITY, tp2 = tol_p * tol_p, tr2 = tol_r * tol_r;
  double wr, wr2, lam_mul;
  int r = 0, k, i, m, total = 0, found = 0, status = 1, stall, sol_iter = 0, ok;
  lm_u64 s = seed;
  lm_par P;
  lm_clock clk;
#ifdef LM_COLLISION
  lm_col_data D;
  double cH[LM_N * LM_N], cb[LM_N], dx[LM_N], cand_q[LM_N], cd_start;
  double cand_ep = 0.0, cand_er = 0.0;
  lm_col_min cm = {INFINITY, INFINITY, -1, -1}, sol_cm = cm, cand_cm = {-INFINITY, 0, -1, -1};
  double c_margin = par[LM_NPARAMS_BASE], c_infl = par[LM_NPARAMS_BASE] + par[LM_NPARAMS_BASE + 1];
  double c_mu = par[LM_NPARAMS_BASE + 4], c_step = par[LM_NPARAMS_BASE + 5];
  int c_iter = (int)par[LM_NPARAMS_BASE + 2], c_stall = (int)par[LM_NPARAMS_BASE + 3];
  int c_lazy = (int)par[LM_NPARAMS_BASE + 6], c_after = (int)par[LM_NPARAMS_BASE + 7];
  int c_give = (int)par[LM_NPARAMS_BASE + 8];
  double c_pen = par[LM_NPARAMS_BASE + 9];
  int cand_iter = 0, cfresh, cactive = 0;
  int reached, kc, cst, colliding = 0, nevals = 0;
#endif
  lm_clock_start(&clk, budget, t0);
  lm_read_par(par, &P);
  wr = P.w_rot; wr2 = wr * wr;
  ok = lm_valid(Td);
  for (i = 0; i < LM_N; ++i) if (!isfinite(q0[i])) ok = 0;
#ifdef LM_COLLISION
  if (lm_col_read(col, &D) || !(c_margin >= 0.0) || !isfinite(c_infl)) ok = 0;
#endif
  if (!ok) {
    for (i = 0; i < LM_NSTATS; ++i) stats[i] = 0.0;
    for (i = 0; i < LM_N; ++i) q_out[i] = q0[i];
    stats[0] = 3.0;
    return 3;
  }
  for (i = 0; i < LM_SZ_ARG; ++i) arg[i] = 0;
  for (i = 0; i < LM_SZ_RES; ++i) res[i] = 0;
  memcpy(q, q0, sizeof(q));
  lm_project(q, P.wrap);
  memcpy(best_q, q, sizeof(q));
  arg[1] = Td;
  for (r = 0; r < max_starts; ++r) {
    double cur; /* the error scaled by the tolerances at q */
    if (stop && *stop) { status = 4; goto done; }
    if (r > 0)
      for (i = 0; i < LM_N; ++i)
        q[i] = lm_slo[i] + (lm_shi[i] - lm_slo[i]) * lm_uniform(&s);
    stall = 0;
    lam_mul = 1.0;
    arg[0] = q; res[0] = e; res[1] = J;
    if (LM_STEP(arg, res, iw, w, 0)) { status = 1; goto done; }
    ++total;
    lm_errors(e, &ep, &er);
#ifdef LM_COLLISION
    cfresh = 0; reached = 0; kc = 0; cst = 0; cd_start = -INFINITY;
#endif
    for (k = 0; ; ++k) {
      double lam, errn;
      int conv = ep <= tp2 && er <= tr2;
#ifdef LM_COLLISION
      /* the rows: at a pose that reaches the target, and at every iterate once the start has
         reached it (or from the first iterate on, c_lazy = 0) */
      if (conv || reached || !c_lazy) {
        if (!cfresh) { /* the rows' values first: a free pose needs no gradient */
          cactive = lm_col_at(q, &D, c_infl, 0, 1, &cm, 0, 0, 0, 0);
          if (cactive < 0) { status = 1; goto done; }
          cfresh = 1; ++nevals;
          if (reached) {
            if (cm.dmin > cd_start + 1e-5) { cd_start = cm.dmin; cst = 0; } else ++cst;
          }
          if (!(conv && cm.dmin >= c_margin) && cm.dmin < c_infl) { /* a step follows */
            cactive = lm_col_at(q, &D, c_infl, 1, 1, &cm, cH, cb, 0, 0);
            if (cactive < 0) { status = 1; goto done; }
          } else {
            cactive = 0;
          }
        }
        if (conv && cm.dmin < c_margin) { /* reaches the target, but collides: a candidate */
          conv = 0;
          if (!reached) { reached = 1; cd_start = cm.dmin; }
          if (cm.dmin > cand_cm.dmin) {
            cand_cm = cm; cand_ep = ep; cand_er = er; cand_iter = total;
            memcpy(cand_q, q, sizeof(q));
          }
        }
      }
#endif
      if (conv) {
        double score = 0.0;
        ++found;
        if (mode == 1) {
          for (i = 0; i < LM_N; ++i) score += (q[i] - q0[i]) * (q[i] - q0[i]);
        } else if (mode == 2) {
          score = -lm_logmanip(J);
        }
        if (found == 1 || score < sol_score) {
          sol_score = score;
          memcpy(sol_q, q, sizeof(q));
          sol_ep = ep; sol_er = er; sol_iter = total;
          if (mode == 2) sol_manip = -score;
#ifdef LM_COLLISION
          sol_cm = cm;
#endif
        }
        status = 0;
#ifdef LM_COLLISION
        reached = 0; /* this start is not a colliding one */
#endif
        if (mode == 0) goto done;
        break; /* next start */
      }
      cur = ep / tp2 + er / tr2;
      if (cur < best_err) {
        best_err = cur; memcpy(best_q, q, sizeof(q)); best_ep = ep; best_er = er;
      }
#ifdef LM_COLLISION
      if (reached) { /* the push: its own step budget, ended when the rows stop improving;
                        only once c_after starts before this one reached the target in
                        collision (a fresh start is cheaper while free answers are common) */
        if (colliding < c_after || kc >= c_iter || cst >= c_stall) break;
        ++kc;
      } else
#endif
      if (k >= max_iter || stall >= P.stall) break;
      if ((k & 3) == 3 && lm_clock_over(&clk)) { if (!found) status = 2; goto done; }
      /* the damped step on the weighted error (rotation rows times w_rot) */
      memcpy(we, e, sizeof(e));
      memcpy(Jw, J, sizeof(J));
      if (wr != 1.0) {
        for (m = 3; m < LM_M; ++m) we[m] *= wr;
        for (i = 0; i < LM_N; ++i) for (m = 3; m < LM_M; ++m) Jw[m + i * LM_M] *= wr;
      }
      lam = lam_mul * (P.lam_e * 0.5 * (ep + wr2 * er) + P.lam_0);
      for (i = 0; i < LM_N; ++i) fixed[i] = 0;
      if (lm_step(Jw, we, lam, fixed, dq) && lm_step(Jw, we, lam + 1e-6, fixed, dq)) break;
      /* active set: a joint the step pushes through a limit stops at the limit, and the
         others are solved again for the rest of the error */
      for (pass = 0; pass < P.active; ++pass) {
        int more = 0;
        for (i = 0; i < LM_N; ++i) {
          double v = q[i] + dq[i], d;
          if (fixed[i] || (P.wrap && lm_wrap[i]) || (v >= lm_lo[i] && v <= lm_hi[i]))
            continue;
          d = (v < lm_lo[i] ? lm_lo[i] : lm_hi[i]) - q[i];
          for (m = 0; m < LM_M; ++m) we[m] -= Jw[m + i * LM_M] * d;
          fixed[i] = 1; fix_d[i] = d; more = 1;
        }
        if (!more) break;
        if (lm_step(Jw, we, lam, fixed, dq) && lm_step(Jw, we, lam + 1e-6, fixed, dq)) break;
        for (i = 0; i < LM_N; ++i) if (fixed[i]) dq[i] = fix_d[i];
      }
#ifdef LM_COLLISION
      /* the push: only while the rows are below the margin (above it, the task converges
         undisturbed); its target is margin + buffer */
      if (c_pen > 0.0 && !reached && cactive > 0) {
        /* the penalty (off by default; measured in benchmarks/collision.py --ablation):
           before the start reaches the target, the rows below margin + buffer join the
           least-squares problem with weight c_pen, in the full joint space */
        for (m = 0; m < LM_M; ++m) we[m] = m < 3 ? e[m] : wr * e[m];
        if (!lm_penalty_step(Jw, we, lam, cH, cb, c_pen, dx)) memcpy(dq, dx, sizeof(dq));
      } else if ((reached || !c_lazy) && cactive > 0 && cm.dmin < c_margin
                 && !lm_null_step(Jw, cH, cb, c_mu, c_step, dx))
        for (i = 0; i < LM_N; ++i) dq[i] += dx[i];
#endif
      if (P.max_step > 0) {
        double mx = 0.0;
        for (i = 0; i < LM_N; ++i) if (fabs(dq[i]) > mx) mx = fabs(dq[i]);
        if (mx > P.max_step) for (i = 0; i < LM_N; ++i) dq[i] *= P.max_step / mx;
      }
      for (i = 0; i < LM_N; ++i) qn[i] = q[i] + dq[i];
      lm_project(qn, P.wrap);
      arg[0] = qn; res[0] = en; res[1] = Jn;
      if (LM_STEP(arg, res, iw, w, 0)) { status = 1; goto done; }
      ++total;
      lm_errors(en, &epn, &ern);
      errn = epn / tp2 + ern / tr2;
      stall = errn < P.stall_ratio * cur ? 0 : stall + 1;
      if (P.accept) {
        if (!(epn + wr2 * ern < ep + wr2 * er)) { lam_mul *= P.lam_up; continue; }
        lam_mul *= P.lam_down;
        if (lam_mul < 1.0) lam_mul = 1.0;
      }
      memcpy(q, qn, sizeof(q)); memcpy(e, en, sizeof(e)); memcpy(J, Jn, sizeof(J));
      ep = epn; er = ern;
#ifdef LM_COLLISION
      cfresh = 0;
#endif
    }
#ifdef LM_COLLISION
    if (reached) {
      ++colliding; reached = 0;
      /* with no free answer yet, the candidates go to the exact check (the caller's) */
      if (!found && c_give > 0 && colliding >= c_give) goto done;
    }
#endif
    if (lm_clock_over(&clk)) { if (!found) status = 2; goto done; }
  }
done:
#ifdef LM_COLLISION
  if (reached) ++colliding; /* the start the budget or the flag ended */
  stats[LM_NSTATS_BASE + 3] = 0.0;
  if (found) cm = sol_cm;
  else if (cand_cm.dmin > -INFINITY) {
    memcpy(best_q, cand_q, sizeof(q)); best_ep = cand_ep; best_er = cand_er;
    sol_iter = cand_iter; cm = cand_cm;
    stats[LM_NSTATS_BASE + 3] = 1.0;
  } else if (lm_col_at(best_q, &D, c_infl, 0, 1, &cm, 0, 0, 0, 0) < 0) {
    cm.dmin = cm.rmin = -INFINITY; cm.pair = cm.rpair = -1;
  }
  stats[LM_NSTATS_BASE] = cm.dmin;
  stats[LM_NSTATS_BASE + 1] = (double)cm.pair;
  stats[LM_NSTATS_BASE + 2] = (double)colliding;
  stats[LM_NSTATS_BASE + 4] = (double)nevals;
  stats[LM_NSTATS_BASE + 5] = cm.rmin;
  stats[LM_NSTATS_BASE + 6] = (double)cm.rpair;
#endif
  if (found) { memcpy(q_out, sol_q, sizeof(q)); ep = sol_ep; er = sol_er; }
  else { memcpy(q_out, best_q, sizeof(q)); ep = best_ep; er = best_er; }
  stats[0] = (double)status;
  stats[1] = (double)total;
  stats[2] = (double)(r < max_starts ? r + 1 : max_starts);
  stats[3] = sqrt(ep);
  stats[4] = sqrt(er);
  stats[5] = (double)found;
  stats[6] = lm_now() - t0;
  stats[7] = sol_manip;
  stats[8] = (double)sol_iter;
  return status;
}

/* N targets (row-major, tdim numbers each); q0s: N x LM_N starts, or one shared start when
   q0_stride is 0. Target i uses the seed mixed from (seed, first + i), whatever the chunk.
   stop: as for LM_SOLVE. Returns the number of targets reached, or -1 when stopped by the
   flag (the rows from the stopped one on are not all written). */
int LM_BATCH(const double* Tds, int tdim, const double* q0s, int q0_stride, int n, int first,
             int max_iter, int max_starts, double tol_p, double tol_r, double budget,
             lm_u64 seed, int mode, const double* par, LM_COL_PARAM const volatile int* stop,
             double* q_out, double* stats) {
  int i, ok = 0, status;
  for (i = 0; i < n; ++i) {
    lm_u64 s = seed ^ (0xD1B54A32D192ED03ULL * (lm_u64)(first + i + 1));
    (void)lm_mix(&s);
    status = LM_SOLVE(Tds + (long long)i * tdim, q0s + (long long)i * q0_stride, max_iter,
                      max_starts, tol_p, tol_r, budget, s, mode, par, LM_COL_ARG stop,
                      q_out + (long long)i * LM_N, stats + (long long)i * LM_NSTATS);
    if (status == 4) return -1;
    if (status == 0) ++ok;
  }
  return ok;
}

#ifdef OPTIK_EXTENSION
/* call(Td, q0, max_iter, max_starts, tol_p, tol_r, budget, seed, mode, par) -> (q, stats);
   a collision build takes the rows' data `col` as an 11th argument */
#ifdef LM_COLLISION
#define LM_NARGS 11
#else
#define LM_NARGS 10
#endif
/* The arguments the entry points share: Td, q0 and par as C-ordered float arrays (new
   references, NULL when not made), the loop's scalars parsed. */
typedef struct {
  PyObject *td, *q0, *pa;
  long max_iter, max_starts, mode;
  double tol_p, tol_r, budget;
  unsigned long long seed;
} lm_args;

/* a's fields from args (Td, q0, max_iter, max_starts, tol_p, tol_r, budget, seed, mode, par);
   0, or -1 with an error set (the arrays made so far are in a: release them) */
static int lm_parse(PyObject* const* args, lm_args* a) {
  a->td = PyArray_FROM_OTF(args[0], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  a->q0 = PyArray_FROM_OTF(args[1], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  a->pa = PyArray_FROM_OTF(args[9], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  if (!a->td || !a->q0 || !a->pa) return -1;
  if (PyArray_SIZE((PyArrayObject*)a->td) != LM_TDIM
      || PyArray_SIZE((PyArrayObject*)a->q0) != LM_N
      || PyArray_SIZE((PyArrayObject*)a->pa) != LM_NPARAMS) {
    PyErr_SetString(PyExc_ValueError, "wrong target, start or parameter size");
    return -1;
  }
  a->max_iter = PyLong_AsLong(args[2]); a->max_starts = PyLong_AsLong(args[3]);
  a->tol_p = PyFloat_AsDouble(args[4]); a->tol_r = PyFloat_AsDouble(args[5]);
  a->budget = PyFloat_AsDouble(args[6]); a->seed = PyLong_AsUnsignedLongLongMask(args[7]);
  a->mode = PyLong_AsLong(args[8]);
  return PyErr_Occurred() ? -1 : 0;
}

static void lm_release(lm_args* a) {
  Py_XDECREF(a->td); Py_XDECREF(a->q0); Py_XDECREF(a->pa);
}

static PyObject* LM_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  lm_args a = {0};
  PyObject *q = NULL, *st = NULL, *out = NULL;
#ifdef LM_COLLISION
  PyObject* co = NULL;
#endif
  npy_intp nq = LM_N, ns = LM_NSTATS;
  (void)self;
  if (nargs != LM_NARGS) {
    PyErr_SetString(PyExc_TypeError, "wrong number of arguments");
    return NULL;
  }
  if (lm_parse(args, &a)) goto fail;
#ifdef LM_COLLISION
  co = PyArray_FROM_OTF(args[10], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
  if (!co) goto fail;
#endif
  q = PyArray_SimpleNew(1, &nq, NPY_DOUBLE);
  st = PyArray_SimpleNew(1, &ns, NPY_DOUBLE);
  if (!q || !st) goto fail;
  LM_SOLVE((const double*)PyArray_DATA((PyArrayObject*)a.td),
           (const double*)PyArray_DATA((PyArrayObject*)a.q0), (int)a.max_iter,
           (int)a.max_starts, a.tol_p, a.tol_r, a.budget, (lm_u64)a.seed, (int)a.mode,
           (const double*)PyArray_DATA((PyArrayObject*)a.pa),
#ifdef LM_COLLISION
           (const double*)PyArray_DATA((PyArrayObject*)co),
#endif
           NULL,
           (double*)PyArray_DATA((PyArrayObject*)q), (double*)PyArray_DATA((PyArrayObject*)st));
  out = PyTuple_Pack(2, q, st);
fail:
  lm_release(&a); Py_XDECREF(q); Py_XDECREF(st);
#ifdef LM_COLLISION
  Py_XDECREF(co);
#endif
  return out;
}
#endif

#if defined(OPTIK_EXTENSION) && defined(LM_RESULT) && !defined(LM_COLLISION)
#include <structmember.h>
/* The thin solve: optik.solve(robot, target, q0=q0, **options) (method "auto" or "lm", the
   loop's plain options) in one C call from Python. LM_RESULT(state) returns
   thin(target, q0, method, **options) bound to state, which robot._lm_thin holds (the tip's;
   a named frame's in the dict robot._lm_thin_at: optik.solvers.lm.method.install_thin).

   thin takes a float64 ndarray target ((4, 4) pose or (3,) position, any strides), q0 None or
   a float64 (LM_N,) ndarray, method "auto" or "lm" (positional, or as keywords after the
   target alone: thin(target, q0=..., method=..., **options), how optik.solve's C entry
   hands a call on: entry.c), and as keywords the options tol,
   tol_angle (exact floats or ints, finite, > 0), max_iter (or max_iterations; an int from 1
   to 2**30), restarts (an int from 0 to 2**30), timeout (None, or as tol), seed (None: a
   fresh one from state's fresh_seed(); or an int from 0 to 2**63 - 1), select ("first",
   "closest", "manipulability") and frame (None or a name: another frame's thin call, found in
   the dict state[14], takes the call); it checks them, runs LM_SOLVE and builds the result:
   an instance of state's class (CompiledLMResult) whose slots are set here (its info dict,
   history and error norm are made from them on first access). It returns None for anything
   else -- another type, shape, dtype, method or option, a value outside those (the Python
   path then raises its precise error), a solve long enough to run interruptibly on a worker
   thread (neither a budget within DIRECT_BUDGET nor work within DIRECT_WORK), a frame without
   a thin call yet, a target or start the C check refuses (status 3), errors that overflowed
   -- and the Python path then answers. A target of the other kind goes to the partner (the
   other kind's thin call, in the list state[6]) when there is one. A failed solve, or an
   answer with an unlimited revolute joint outside (-pi, pi], is handed to
   state[7](result, target, tol), which finishes it (the reach bound, the wrapping) and
   returns it.

   state = (cls, the member descriptors of its slots (LMT_NSLOTS, in the order of the enum),
            default start (LM_N,), par (LM_NPARAMS,), the defaults (max_iter, starts, tol_p,
            tol_r, budget, seed, mode), ((status, success, message) of the codes 0, 1, 2),
            [partner or None], finish, (indices of the unlimited revolute joints), "auto",
            "lm", the option names (LMT_NOPT, in the order of the enum below), the select
            names (3, in the order of the modes), this solver's frame name, the dict of the
            other frames' thin calls (or None: this is a named frame's own call), fresh_seed,
            (DIRECT_BUDGET, DIRECT_WORK)) */
enum { LMT_Q, LMT_SUCCESS, LMT_STATUS, LMT_ITERATIONS, LMT_POS, LMT_ANG, LMT_TIME, LMT_STARTS,
       LMT_Q0, LMT_MESSAGE, LMT_RAW, LMT_X, LMT_NSLOTS };
#define LMT_NSTATE 17
enum { LMO_FRAME, LMO_TOL, LMO_TOL_ANGLE, LMO_MAX_ITER, LMO_MAX_ITERATIONS, LMO_RESTARTS,
       LMO_TIMEOUT, LMO_SEED, LMO_SELECT, LMO_Q0, LMO_METHOD, LMT_NOPT };
/* the doubles of slot _x after q's LM_N: the stats, then 1.0 for "auto" */
#define LMT_NX (LM_NSTATS + 1)
#define LMT_CAPSULE "optik.lm.thin"

typedef struct {
  PyObject* state; /* owns everything below */
  PyTypeObject* cls;
  Py_ssize_t off[LMT_NSLOTS];
  PyObject *start, *partner, *finish, *auto_str, *lm_str, *own, *frames, *fresh_seed;
  PyObject* outcome[3][3];
  PyObject* names[LMT_NOPT];
  PyObject* selects[3];
  const double* par;
  int max_iter, starts, mode, nfree, free[LM_N];
  double tol_p, tol_r, budget, direct_budget, direct_work;
  lm_u64 seed;
} lmt_state;

/* the loop's arguments of one call */
typedef struct {
  int max_iter, starts, mode;
  double tol_p, tol_r, budget;
  lm_u64 seed;
} lmt_opts;

static void lmt_free(PyObject* capsule) {
  lmt_state* s = (lmt_state*)PyCapsule_GetPointer(capsule, LMT_CAPSULE);
  if (!s) return;
  Py_XDECREF(s->state);
  PyMem_Free(s);
}

/* x, a float64 ndarray of shape (d0,) (d1 = 0) or (d0, d1) and any strides, into out
   (row-major): 0, or 1 when it is anything else */
static int lmt_array(PyObject* x, npy_intp d0, npy_intp d1, double* out) {
  PyArrayObject* a = (PyArrayObject*)x;
  npy_intp i, j, s0, s1;
  const char* p;
  if (!PyArray_CheckExact(x) || PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(a)
      || !PyArray_ISALIGNED(a) || PyArray_NDIM(a) != (d1 ? 2 : 1) || PyArray_DIM(a, 0) != d0
      || (d1 && PyArray_DIM(a, 1) != d1))
    return 1;
  p = PyArray_BYTES(a);
  s0 = PyArray_STRIDE(a, 0);
  if (!d1) {
    if (s0 == (npy_intp)sizeof(double)) memcpy(out, p, (size_t)d0 * sizeof(double));
    else for (i = 0; i < d0; ++i) out[i] = *(const double*)(p + i * s0);
    return 0;
  }
  s1 = PyArray_STRIDE(a, 1);
  if (s1 == (npy_intp)sizeof(double) && s0 == d1 * s1)
    memcpy(out, p, (size_t)(d0 * d1) * sizeof(double));
  else
    for (i = 0; i < d0; ++i)
      for (j = 0; j < d1; ++j) out[i * d1 + j] = *(const double*)(p + i * s0 + j * s1);
  return 0;
}

#if LM_TDIM == 16
#define LMT_D0 4
#define LMT_D1 4
#else
#define LMT_D0 3
#define LMT_D1 0
#endif

/* whether x has the shape of the other kind of target ((3,) for a pose build, else (4, 4)) */
static int lmt_other_kind(PyObject* x) {
  PyArrayObject* a = (PyArrayObject*)x;
  if (!PyArray_CheckExact(x)) return 0;
  if (LM_TDIM == 16) return PyArray_NDIM(a) == 1 && PyArray_DIM(a, 0) == 3;
  return PyArray_NDIM(a) == 2 && PyArray_DIM(a, 0) == 4 && PyArray_DIM(a, 1) == 4;
}

/* slot k of r = v (a new reference, stolen); 0, or -1 when v is NULL (an error is set) */
static int lmt_put(const lmt_state* s, PyObject* r, int k, PyObject* v) {
  if (!v) return -1;
  *(PyObject**)((char*)r + s->off[k]) = v;
  return 0;
}

static PyObject* lmt_borrowed(PyObject* v) {
  Py_INCREF(v);
  return v;
}


/* whether a is the interned str b (by identity; keywords and literals are interned, and two
   interned strs that differ in identity differ) */
static int lmt_same(PyObject* a, PyObject* b) {
  return a == b || (PyUnicode_CheckExact(a) && !PyUnicode_CHECK_INTERNED(a)
                    && PyUnicode_Compare(a, b) == 0);
}

/* v, an exact int in [lo, hi], into out: 0, or 1 when it is anything else */
static int lmt_int(PyObject* v, long long lo, long long hi, long long* out) {
  int overflow = 0;
  long long x;
  if (!PyLong_CheckExact(v)) return 1;
  x = PyLong_AsLongLongAndOverflow(v, &overflow);
  if (overflow || (x == -1 && PyErr_Occurred())) {
    PyErr_Clear();
    return 1;
  }
  if (x < lo || x > hi) return 1;
  *out = x;
  return 0;
}

/* v, an exact float or int, finite and > 0, into out: 0, or 1 when it is anything else */
static int lmt_real(PyObject* v, double* out) {
  double x;
  if (PyFloat_CheckExact(v)) x = PyFloat_AS_DOUBLE(v);
  else if (PyLong_CheckExact(v)) {
    x = PyLong_AsDouble(v);
    if (x == -1.0 && PyErr_Occurred()) {
      PyErr_Clear();
      return 1;
    }
  } else return 1;
  if (!isfinite(x) || !(x > 0)) return 1;
  *out = x;
  return 0;
}

/* The keyword options of a call (values after args[nargs]) into o, the frame asked for
   (*frame: borrowed, NULL when not given), and q0 and the method when they come as keywords
   too (a call with the target alone; *q0 and *method keep what they are otherwise): 0; 1 for
   an option or a value the C path does not take (the Python path answers); -1 with an error
   set. */
static int lmt_options(const lmt_state* s, PyObject* const* vals, PyObject* kwnames,
                       int keywords, lmt_opts* o, PyObject** frame, PyObject** q0,
                       PyObject** method) {
  Py_ssize_t i, n = kwnames ? PyTuple_GET_SIZE(kwnames) : 0;
  long long x;
  int k, seen = 0;
  o->max_iter = s->max_iter; o->starts = s->starts; o->mode = s->mode;
  o->tol_p = s->tol_p; o->tol_r = s->tol_r; o->budget = s->budget; o->seed = s->seed;
  *frame = NULL;
  for (i = 0; i < n; ++i) {
    PyObject *key = PyTuple_GET_ITEM(kwnames, i), *v = vals[i];
    for (k = 0; k < LMT_NOPT && key != s->names[k]; ++k) {}
    if (k == LMT_NOPT && !PyUnicode_CHECK_INTERNED(key))
      for (k = 0; k < LMT_NOPT && !lmt_same(key, s->names[k]); ++k) {}
    if (k == LMT_NOPT) return 1;
    if (k == LMO_MAX_ITERATIONS) k = LMO_MAX_ITER;
    if (seen & (1 << k)) return 1; /* max_iter and max_iterations: the Python path says so */
    seen |= 1 << k;
    switch (k) {
      case LMO_FRAME:
        if (v != Py_None && !PyUnicode_CheckExact(v)) return 1;
        *frame = v;
        break;
      case LMO_Q0:
        if (!keywords) return 1;
        *q0 = v;
        break;
      case LMO_METHOD:
        if (!keywords) return 1;
        *method = v;
        break;
      case LMO_TOL:
        if (lmt_real(v, &o->tol_p)) return 1;
        break;
      case LMO_TOL_ANGLE:
        if (lmt_real(v, &o->tol_r)) return 1;
        break;
      case LMO_MAX_ITER:
        if (lmt_int(v, 1, 1LL << 30, &x)) return 1;
        o->max_iter = (int)x;
        break;
      case LMO_RESTARTS:
        if (lmt_int(v, 0, 1LL << 30, &x)) return 1;
        o->starts = (int)x + 1;
        break;
      case LMO_TIMEOUT:
        if (v == Py_None) o->budget = 0.0;
        else if (lmt_real(v, &o->budget)) return 1;
        break;
      case LMO_SEED:
        if (v == Py_None) { /* a fresh seed, as the Python path draws it */
          PyObject* fresh = PyObject_CallNoArgs(s->fresh_seed);
          if (!fresh) return -1;
          k = lmt_int(fresh, 0, 0x7FFFFFFFFFFFFFFFLL, &x);
          Py_DECREF(fresh);
          if (k) return 1;
        } else if (lmt_int(v, 0, 0x7FFFFFFFFFFFFFFFLL, &x)) return 1;
        o->seed = (lm_u64)x;
        break;
      default: /* LMO_SELECT */
        if (!PyUnicode_CheckExact(v)) return 1;
        for (k = 0; k < 3 && !lmt_same(v, s->selects[k]); ++k) {}
        if (k == 3) return 1;
        o->mode = k;
        break;
    }
  }
  /* a long solve runs interruptibly on a worker thread: the Python path */
  if (!((o->budget > 0 && o->budget <= s->direct_budget)
        || (double)o->starts * ((double)o->max_iter + 1.0) * LM_N <= s->direct_work))
    return 1;
  return 0;
}

static PyObject* lmt_forward(PyObject* fn, PyObject* const* args, Py_ssize_t nargs,
                             PyObject* kwnames) {
  PyObject* out;
  Py_INCREF(fn);
  out = PyObject_Vectorcall(fn, args, (size_t)nargs, kwnames);
  Py_DECREF(fn);
  return out;
}

static PyObject* lmt_call(PyObject* self, PyObject* const* args, Py_ssize_t nargs,
                          PyObject* kwnames) {
  double td[LM_TDIM], qb[LM_N], st[LM_NSTATS], *xd;
  const double* q0p;
  /* the state is the capsule's context too (no check of its name per call: the capsule is
     this function's own, made by LM_RESULT) */
  lmt_state* s = (lmt_state*)PyCapsule_GetContext(self);
  PyObject *m, *q, *x, *r, *q0, *frame, *const* out;
  npy_intp nq = LM_N;
  int code, i, want_auto, finish;
  lmt_opts o;
  if (!s) {
    if (!PyErr_Occurred()) PyErr_SetString(PyExc_SystemError, "the thin solve lost its state");
    return NULL;
  }
  if (nargs == 3) { /* thin(target, q0, method, **options) */
    q0 = args[1];
    m = args[2];
  } else if (nargs == 1) { /* thin(target, **options), q0= and method= among them */
    q0 = Py_None;
    m = s->auto_str;
  } else Py_RETURN_NONE;
  code = lmt_options(s, args + nargs, kwnames, nargs == 1, &o, &frame, &q0, &m);
  if (code < 0) return NULL;
  if (code) Py_RETURN_NONE;
  if (m == s->auto_str) want_auto = 1;
  else if (m == s->lm_str) want_auto = 0;
  else if (lmt_same(m, s->auto_str)) want_auto = 1;
  else if (lmt_same(m, s->lm_str)) want_auto = 0;
  else Py_RETURN_NONE;
  if (frame == NULL || frame == Py_None) {
    if (s->frames == Py_None) Py_RETURN_NONE; /* a named frame's call, asked for the tip */
  } else if (!lmt_same(frame, s->own)) { /* another frame: its own thin call, if built */
    PyObject* other;
    if (s->frames == Py_None) Py_RETURN_NONE;
    other = PyDict_GetItemWithError(s->frames, frame);
    if (!other) {
      if (PyErr_Occurred()) return NULL;
      Py_RETURN_NONE;
    }
    return lmt_forward(other, args, nargs, kwnames);
  }
  if (lmt_array(args[0], LMT_D0, LMT_D1, td)) {
    PyObject* partner = PyList_GET_ITEM(s->partner, 0);
    if (partner == Py_None || !lmt_other_kind(args[0])) Py_RETURN_NONE;
    return lmt_forward(partner, args, nargs, kwnames);
  }
  if (q0 == Py_None) {
    q0 = s->start;
    q0p = (const double*)PyArray_DATA((PyArrayObject*)q0);
  } else {
    if (lmt_array(q0, LM_N, 0, qb)) Py_RETURN_NONE;
    q0p = qb;
  }
  /* one block for q and the statistics (slot _x): q an array over its first LM_N doubles,
     the block its base (no allocation of numpy's own per call) */
  x = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)((LM_N + LMT_NX) * sizeof(double)));
  if (!x) return NULL;
  xd = (double*)PyBytes_AS_STRING(x);
  q = PyArray_NewFromDescr(&PyArray_Type, PyArray_DescrFromType(NPY_DOUBLE), 1, &nq, NULL, xd,
                           NPY_ARRAY_CARRAY, NULL);
  if (!q) {
    Py_DECREF(x);
    return NULL;
  }
  Py_INCREF(x);
  if (PyArray_SetBaseObject((PyArrayObject*)q, x) < 0) { /* (x's reference: taken) */
    Py_DECREF(q);
    Py_DECREF(x);
    return NULL;
  }
  LM_SOLVE(td, q0p, o.max_iter, o.starts, o.tol_p, o.tol_r, o.budget, o.seed, o.mode, s->par,
           NULL, xd, st);
  code = (int)st[0];
  if (code < 0 || code > 2 || !isfinite(st[3] + st[4])) {
    Py_DECREF(q);
    Py_DECREF(x);
    Py_RETURN_NONE; /* refused (the Python path raises precisely) or huge: the Python path */
  }
  r = s->cls->tp_alloc(s->cls, 0);
  if (!r) {
    Py_DECREF(q);
    Py_DECREF(x);
    return NULL;
  }
  for (i = 0; i < LM_NSTATS; ++i) xd[LM_N + i] = st[i];
  xd[LM_N + LM_NSTATS] = want_auto ? 1.0 : 0.0;
  out = s->outcome[code];
  Py_INCREF(q);
  if (lmt_put(s, r, LMT_Q, q) || lmt_put(s, r, LMT_RAW, q) || lmt_put(s, r, LMT_X, x)
      || lmt_put(s, r, LMT_STATUS, lmt_borrowed(out[0]))
      || lmt_put(s, r, LMT_SUCCESS, lmt_borrowed(out[1]))
      || lmt_put(s, r, LMT_MESSAGE, lmt_borrowed(out[2]))
      || lmt_put(s, r, LMT_Q0, lmt_borrowed(q0))
      || lmt_put(s, r, LMT_ITERATIONS, PyLong_FromDouble(st[1]))
      || lmt_put(s, r, LMT_STARTS, PyLong_FromDouble(st[2]))
      || lmt_put(s, r, LMT_POS, PyFloat_FromDouble(st[3]))
      || lmt_put(s, r, LMT_ANG, PyFloat_FromDouble(st[4]))
      || lmt_put(s, r, LMT_TIME, PyFloat_FromDouble(st[6]))) {
    Py_DECREF(r);
    return NULL;
  }
  finish = code != 0;
  for (i = 0; i < s->nfree; ++i) {
    double v = ((const double*)PyArray_DATA((PyArrayObject*)q))[s->free[i]];
    if (v <= -0.5 * LM_TWO_PI || v > 0.5 * LM_TWO_PI) finish = 1;
  }
  if (finish) { /* a failure (the reach bound) or an angle to wrap: the Python side */
    PyObject *done = NULL, *tol = PyFloat_FromDouble(o.tol_p);
    if (tol) done = PyObject_CallFunctionObjArgs(s->finish, r, args[0], tol, NULL);
    Py_XDECREF(tol);
    Py_DECREF(r);
    return done;
  }
  return r;
}

static PyMethodDef lmt_def = {
    "thin_solve", (PyCFunction)(void (*)(void))lmt_call, METH_FASTCALL | METH_KEYWORDS,
    "thin_solve(target, q0, method, **options): the solve's IKResult, or None"};

/* the byte offset of the object slot of member descriptor d: 0, or -1 when it is not one */
static int lmt_offset(PyObject* d, Py_ssize_t* off) {
  PyMemberDef* mem;
  if (Py_TYPE(d) != &PyMemberDescr_Type) return -1;
  mem = ((PyMemberDescrObject*)d)->d_member;
  if (mem->type != T_OBJECT_EX || (mem->flags & READONLY)) return -1;
  *off = mem->offset;
  return 0;
}

/* state's fields into s (borrowed: s->state owns them); 0, or -1 (not an error set) */
static int lmt_read(PyObject* state, lmt_state* s) {
  PyObject *slots, *a, *outs, *fr, *names, *sel, *direct;
  PyArrayObject *st0, *par;
  Py_ssize_t i, j;
  if (!PyTuple_CheckExact(state) || PyTuple_GET_SIZE(state) != LMT_NSTATE) return -1;
  s->cls = (PyTypeObject*)PyTuple_GET_ITEM(state, 0);
  slots = PyTuple_GET_ITEM(state, 1);
  s->start = PyTuple_GET_ITEM(state, 2);
  a = PyTuple_GET_ITEM(state, 4);
  outs = PyTuple_GET_ITEM(state, 5);
  s->partner = PyTuple_GET_ITEM(state, 6);
  s->finish = PyTuple_GET_ITEM(state, 7);
  fr = PyTuple_GET_ITEM(state, 8);
  s->auto_str = PyTuple_GET_ITEM(state, 9);
  s->lm_str = PyTuple_GET_ITEM(state, 10);
  names = PyTuple_GET_ITEM(state, 11);
  sel = PyTuple_GET_ITEM(state, 12);
  s->own = PyTuple_GET_ITEM(state, 13);
  s->frames = PyTuple_GET_ITEM(state, 14);
  s->fresh_seed = PyTuple_GET_ITEM(state, 15);
  direct = PyTuple_GET_ITEM(state, 16);
  if (!PyTuple_CheckExact(names) || PyTuple_GET_SIZE(names) != LMT_NOPT
      || !PyTuple_CheckExact(sel) || PyTuple_GET_SIZE(sel) != 3
      || !PyUnicode_CheckExact(s->own) || (s->frames != Py_None && !PyDict_CheckExact(s->frames))
      || !PyCallable_Check(s->fresh_seed) || !PyTuple_CheckExact(direct)
      || PyTuple_GET_SIZE(direct) != 2)
    return -1;
  for (i = 0; i < LMT_NOPT; ++i) {
    s->names[i] = PyTuple_GET_ITEM(names, i);
    if (!PyUnicode_CheckExact(s->names[i])) return -1;
  }
  for (i = 0; i < 3; ++i) {
    s->selects[i] = PyTuple_GET_ITEM(sel, i);
    if (!PyUnicode_CheckExact(s->selects[i])) return -1;
  }
  s->direct_budget = PyFloat_AsDouble(PyTuple_GET_ITEM(direct, 0));
  s->direct_work = PyFloat_AsDouble(PyTuple_GET_ITEM(direct, 1));
  if (!PyType_Check((PyObject*)s->cls) || !PyTuple_CheckExact(slots)
      || PyTuple_GET_SIZE(slots) != LMT_NSLOTS || !PyArray_CheckExact(s->start)
      || !PyArray_CheckExact(PyTuple_GET_ITEM(state, 3)) || !PyTuple_CheckExact(a)
      || PyTuple_GET_SIZE(a) != 7 || !PyTuple_CheckExact(outs) || PyTuple_GET_SIZE(outs) != 3
      || !PyList_CheckExact(s->partner) || PyList_GET_SIZE(s->partner) != 1
      || !PyCallable_Check(s->finish) || !PyTuple_CheckExact(fr)
      || PyTuple_GET_SIZE(fr) > LM_N || !PyUnicode_CheckExact(s->auto_str)
      || !PyUnicode_CheckExact(s->lm_str))
    return -1;
  for (i = 0; i < LMT_NSLOTS; ++i)
    if (lmt_offset(PyTuple_GET_ITEM(slots, i), &s->off[i])) return -1;
  st0 = (PyArrayObject*)s->start;
  par = (PyArrayObject*)PyTuple_GET_ITEM(state, 3);
  if (PyArray_TYPE(st0) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(st0)
      || PyArray_SIZE(st0) != LM_N || PyArray_TYPE(par) != NPY_DOUBLE
      || !PyArray_IS_C_CONTIGUOUS(par) || PyArray_SIZE(par) != LM_NPARAMS)
    return -1;
  s->par = (const double*)PyArray_DATA(par);
  for (i = 0; i < 3; ++i) {
    PyObject* o = PyTuple_GET_ITEM(outs, i);
    if (!PyTuple_CheckExact(o) || PyTuple_GET_SIZE(o) != 3) return -1;
    for (j = 0; j < 3; ++j) s->outcome[i][j] = PyTuple_GET_ITEM(o, j);
  }
  s->max_iter = (int)PyLong_AsLong(PyTuple_GET_ITEM(a, 0));
  s->starts = (int)PyLong_AsLong(PyTuple_GET_ITEM(a, 1));
  s->tol_p = PyFloat_AsDouble(PyTuple_GET_ITEM(a, 2));
  s->tol_r = PyFloat_AsDouble(PyTuple_GET_ITEM(a, 3));
  s->budget = PyFloat_AsDouble(PyTuple_GET_ITEM(a, 4));
  s->seed = (lm_u64)PyLong_AsUnsignedLongLongMask(PyTuple_GET_ITEM(a, 5));
  s->mode = (int)PyLong_AsLong(PyTuple_GET_ITEM(a, 6));
  s->nfree = (int)PyTuple_GET_SIZE(fr);
  for (i = 0; i < s->nfree; ++i) {
    long k = PyLong_AsLong(PyTuple_GET_ITEM(fr, i));
    if (k < 0 || k >= LM_N) return -1;
    s->free[i] = (int)k;
  }
  if (PyErr_Occurred()) {
    PyErr_Clear();
    return -1;
  }
  return 0;
}

/* LM_RESULT(state): thin(target, q0, method) bound to state (see above) */
static PyObject* LM_RESULT(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  lmt_state* s;
  PyObject *capsule, *fn;
  (void)self;
  if (nargs != 1) {
    PyErr_SetString(PyExc_TypeError, "the thin solve's bind takes one state tuple");
    return NULL;
  }
  s = (lmt_state*)PyMem_Calloc(1, sizeof(lmt_state));
  if (!s) return PyErr_NoMemory();
  if (lmt_read(args[0], s)) {
    PyMem_Free(s);
    PyErr_SetString(PyExc_TypeError, "a bad state for the thin solve (see driver.c)");
    return NULL;
  }
  Py_INCREF(args[0]);
  s->state = args[0];
  capsule = PyCapsule_New(s, LMT_CAPSULE, lmt_free);
  if (!capsule) {
    Py_DECREF(args[0]);
    PyMem_Free(s);
    return NULL;
  }
  if (PyCapsule_SetContext(capsule, s)) {
    Py_DECREF(capsule); /* (frees s and its reference to the state) */
    return NULL;
  }
  fn = PyCFunction_New(&lmt_def, capsule);
  Py_DECREF(capsule);
  return fn;
}
#endif
