/* optik's compiled SQP loop (method "nlp", plugin "sqp"): the iteration of CasADi's
   sqpmethod for optik's IK programs, in C, one call per solve.

     minimize f(x, p)  subject to  lbx <= x <= ubx,  lbg <= g(x, p) <= ubg

   Each iteration (the order of sqpmethod's, so that both take the same steps): f, its
   gradient, g and its Jacobian at x (SQP_JAC); the convergence tests (primal infeasibility
   of [x; g] against the bounds below tol_pr, the inf-norm of the gradient of the Lagrangian
   below tol_du; the iteration limit; a step below min_step_size); the Hessian of the
   Lagrangian (SQP_HESS, lam_f = 1) made positive definite: with the option augment, first
   as B + rho A_E' A_E over the equality rows where that suffices (sqp_augment: the QP's
   minimizer unchanged), else -- and always without it, as sqpmethod -- block by block (the
   strongly connected blocks of its sparsity, given by the generated header: each block's
   eigenvalues replaced by max(margin, |lambda|), "eigen-reflect"; an empty 1x1 block
   becomes margin); the QP

     minimize 1/2 d' B d + gf' d  s.t.  lbx - x <= d <= ubx - x,  lbg - g <= J d <= ubg - g

   solved by DAQP (reached through the pointers of SQP_BIND; rows with equal bounds are
   equalities); an l1-merit line search (penalty sigma = max(sigma, 1.01 |lam_qp|_inf),
   Armijo with c1, backtracking by beta, at most max_iter_ls trials, the last trial taken);
   the multipliers moved by the same fraction t of the way to the QP's.

   The per-program part precedes this file in the translation unit (nlp_sqp.py writes it):
   SQP_NX, SQP_NG, SQP_NP (variables, rows, parameters), the CasADi functions SQP_FG
   (x, p -> f, g), SQP_JAC (x, p -> f, gf, g, J dense column-major) and SQP_HESS (x, p,
   lam_f, lam_g -> B dense), their work sizes, the blocks SQP_NBLK / SQP_BLK_OFF /
   SQP_BLK_IDX, and the exported names SQP_SOLVE, SQP_BIND.

   All state of a solve is in one heap block of the calling thread (kept for its next solve,
   DAQP's workspace in it): SQP_SOLVE is reentrant across threads (ctypes releases the GIL
   around it). Compiled with -ffp-contract=off. */
#ifndef SQP_NX
#error "compile nlp_sqp.c after its generated header (optik.solvers.nlp_sqp)"
#endif

#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define SQP_M (SQP_NX + SQP_NG)
#define SQP_INF 1e30 /* DAQP's infinity */

/* DAQP with a kept workspace (dk_daqp, dk_solve, dk_drop, dk_bind): the text of
   optik/build/c/daqp_kept.c, put here by the Python side (cstep.with_daqp_kept). */
#include "daqp_kept.c"

/* DAQP's entry points (the daqp module's library or the vendored sources, cstep.py):
   daqp_quadprog and daqp_default_settings, then (all or none; without them every QP is
   daqp_quadprog's one-shot call) setup_daqp_main, daqp_update_ldp, daqp_solve,
   free_daqp_workspace and free_daqp_ldp for the kept workspace (daqp_kept.c). */
int SQP_BIND(void* quadprog, void* default_settings, void* setup, void* update, void* solve,
             void* free_ws, void* free_ldp) {
  dk_bind(quadprog, default_settings, setup, update, solve, free_ws, free_ldp);
  return 0;
}


/* The options, in the order of nlp_sqp.OPTIONS. */
enum { O_MAX_ITER, O_MIN_ITER, O_TOL_PR, O_TOL_DU, O_MIN_STEP, O_MAX_ITER_LS, O_BETA, O_C1,
       O_MARGIN, O_QP_TOL, O_MAX_SWEEPS, O_WARM, O_QP_CURV, O_AUGMENT, O_N };
/* The statistics, in the order of nlp_sqp.STATS. */
enum { S_STATUS, S_ITER, S_F, S_PR_INF, S_DU_INF, S_LS_FAILED, S_QP_ITER, S_SIGMA, S_POLISHED,
       S_COLD, S_T_EVAL, S_T_HESS, S_T_QP, S_T_POLISH, S_QP_EXIT, S_N };
/* Return statuses (nlp_sqp.STATUS: sqpmethod's names). */
enum { R_SUCCEEDED, R_MAX_ITER, R_SMALL_STEP, R_STOP, R_NAN, R_QP_FAILED, R_NO_MEMORY,
       R_NO_QP };

static double sqp_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

typedef struct {
  casadi_int iw[SQP_SZ_IW];
  casadi_real w[SQP_SZ_W];
  const casadi_real* arg[SQP_SZ_ARG];
  casadi_real* res[SQP_SZ_RES];
  double x[SQP_NX], xc[SQP_NX], dx[SQP_NX], gf[SQP_NX], gl[SQP_NX];
  double lbz[SQP_M], ubz[SQP_M], z[SQP_M], lbd[SQP_M], ubd[SQP_M];
  double lam[SQP_M], dlam[SQP_M];
  double gc[SQP_NG > 0 ? SQP_NG : 1];
  double J[SQP_NG * SQP_NX > 0 ? SQP_NG * SQP_NX : 1];
  double A[SQP_NG * SQP_NX > 0 ? SQP_NG * SQP_NX : 1];
  double B[SQP_NX * SQP_NX], Bq[SQP_NX * SQP_NX];
  double K[SQP_M * SQP_M], rhs[SQP_M], dx0[SQP_NX], dlam0[SQP_M];
  int piv[SQP_M], where[SQP_M], ws[SQP_M];
  double blk[SQP_BLK_MAX * SQP_BLK_MAX], vec[SQP_BLK_MAX * SQP_BLK_MAX];
  int sense[SQP_M];
  double E[SQP_NX * SQP_NX], Bt[SQP_NX * SQP_NX], L[SQP_NX * SQP_NX];
  double rho; /* the augmentation of this iteration's B (0: none, see sqp_augment) */
  dk_daqp daqp; /* DAQP's workspace, kept from QP to QP and solve to solve */
} sqp_work;

/* Each thread's sqp_work of this program, kept from solve to solve (freed, DAQP's workspace
   with it, when the thread ends): a solve neither allocates nor sets DAQP up again. */
static pthread_key_t sqp_key;
static pthread_once_t sqp_once = PTHREAD_ONCE_INIT;
static int sqp_key_ok = 0;

static void sqp_release(void* p) {
  sqp_work* k = (sqp_work*)p;
  dk_drop(&k->daqp);
  free(k);
}

static void sqp_make_key(void) { sqp_key_ok = pthread_key_create(&sqp_key, sqp_release) == 0; }

static const int sqp_blk_off[SQP_NBLK + 1] = SQP_BLK_OFF;
static const int sqp_blk_idx[SQP_NX] = SQP_BLK_IDX;

/* Eigenvalues and vectors of the symmetric n x n a (column-major, overwritten: its diagonal
   ends as the eigenvalues), v the eigenvectors (columns): cyclic Jacobi rotations until the
   off-diagonal part is below 1e-15 of the matrix's size (or `sweeps` sweeps). */
static void sqp_jacobi(int n, double* a, double* v, int sweeps) {
  int i, j, k, s;
  double norm = 0.0;
  for (i = 0; i < n * n; ++i) norm += a[i] * a[i];
  for (i = 0; i < n * n; ++i) v[i] = 0.0;
  for (i = 0; i < n; ++i) v[i * n + i] = 1.0;
  for (s = 0; s < sweeps; ++s) {
    double off = 0.0;
    for (j = 0; j < n; ++j)
      for (i = 0; i < j; ++i) off += a[j * n + i] * a[j * n + i];
    if (!(2.0 * off > 1e-30 * norm)) break;
    for (j = 1; j < n; ++j) {
      for (i = 0; i < j; ++i) {
        double apq = a[j * n + i], app, aqq, theta, t, c, sn;
        if (apq == 0.0) continue;
        app = a[i * n + i];
        aqq = a[j * n + j];
        theta = (aqq - app) / (2.0 * apq);
        t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
        c = 1.0 / sqrt(t * t + 1.0);
        sn = t * c;
        /* a <- R' a R on rows/columns i, j */
        for (k = 0; k < n; ++k) {
          double aki = a[i * n + k], akj = a[j * n + k];
          a[i * n + k] = c * aki - sn * akj;
          a[j * n + k] = sn * aki + c * akj;
        }
        for (k = 0; k < n; ++k) {
          double aik = a[k * n + i], ajk = a[k * n + j];
          a[k * n + i] = c * aik - sn * ajk;
          a[k * n + j] = sn * aik + c * ajk;
        }
        a[j * n + i] = a[i * n + j] = 0.0;
        for (k = 0; k < n; ++k) {
          double vki = v[i * n + k], vkj = v[j * n + k];
          v[i * n + k] = c * vki - sn * vkj;
          v[j * n + k] = sn * vki + c * vkj;
        }
      }
    }
  }
}

/* Whether the symmetric n x n a (column-major) minus margin I is positive definite: a
   Cholesky factorization into w. */
static int sqp_above(int n, const double* a, double* w, double margin) {
  int i, j, c;
  for (j = 0; j < n; ++j) {
    for (i = j; i < n; ++i) {
      double s = a[j * n + i] - (i == j ? margin : 0.0);
      for (c = 0; c < j; ++c) s -= w[c * n + i] * w[c * n + j];
      if (i == j) {
        if (!(s > 0.0)) return 0;
        w[j * n + j] = sqrt(s);
      } else {
        w[j * n + i] = s / w[j * n + j];
      }
    }
  }
  return 1;
}

/* B (dense, symmetric) made positive definite, each block's eigenvalues max(margin, |l|). */
static void sqp_convexify(sqp_work* k, double margin, int sweeps) {
  int b, i, j, r;
  for (b = 0; b < SQP_NBLK; ++b) {
    const int* idx = sqp_blk_idx + sqp_blk_off[b];
    int n = sqp_blk_off[b + 1] - sqp_blk_off[b];
    if (n == 1) {
      double h = fabs(k->B[idx[0] * SQP_NX + idx[0]]);
      k->B[idx[0] * SQP_NX + idx[0]] = h > margin ? h : margin;
      continue;
    }
    for (j = 0; j < n; ++j)
      for (i = 0; i < n; ++i) k->blk[j * n + i] = k->B[idx[j] * SQP_NX + idx[i]];
    /* every eigenvalue above the margin (a Cholesky factor of block - margin I exists): the
       reflection leaves the block as it is */
    if (sqp_above(n, k->blk, k->vec, margin)) continue;
    sqp_jacobi(n, k->blk, k->vec, sweeps);
    for (r = 0; r < n; ++r) {
      double l = fabs(k->blk[r * n + r]);
      k->gl[r] = l > margin ? l : margin; /* gl: scratch here */
    }
    for (j = 0; j < n; ++j)
      for (i = 0; i <= j; ++i) {
        double s = 0.0;
        for (r = 0; r < n; ++r) s += k->vec[r * n + i] * k->gl[r] * k->vec[r * n + j];
        k->B[idx[j] * SQP_NX + idx[i]] = s;
        k->B[idx[i] * SQP_NX + idx[j]] = s;
      }
  }
}

/* Bt = B + rho E; whether Bt - margin I is positive definite (a Cholesky factor in L). */
static int sqp_shifted(sqp_work* k, double rho, double margin) {
  int i;
  for (i = 0; i < SQP_NX * SQP_NX; ++i) k->Bt[i] = k->B[i] + rho * k->E[i];
  return sqp_above(SQP_NX, k->Bt, k->L, margin);
}

/* B made positive definite without changing the QP's answer where that is possible:
   B + rho A_E' A_E, A_E the QP's equality rows (lbg == ubg). On the QP's feasible set
   1/2 d' A_E' A_E d = 1/2 |b_E|^2 is a constant, so the QP has the same minimizer; and
   B + rho A_E' A_E is positive definite for a large enough rho exactly when B is on the
   null space of A_E (Finsler). The eigenvalue reflection instead changes B on that null
   space too, which turns the SQP's local convergence linear (measured: the Panda's pose
   programs, the gradient of the Lagrangian halved per iteration near the solution, ~20
   iterations more). rho = `scale` (the largest entry of B, at least 1) or 100 scale, the
   smaller that leaves B + rho A_E' A_E - margin I a Cholesky factor; k->rho the rho
   taken (its QP multipliers are then shifted back: lam = lam' + rho A_E d). Returns 1
   when B was augmented, 0 when neither made it positive definite (B unchanged). */
static int sqp_augment(sqp_work* k, double margin) {
  int i, j, r, neq = 0;
  double scale = 1.0, rho;
  for (i = 0; i < SQP_NG; ++i) neq += k->lbz[SQP_NX + i] == k->ubz[SQP_NX + i];
  if (neq == 0) return 0;
  for (i = 0; i < SQP_NX * SQP_NX; ++i) scale = fabs(k->B[i]) > scale ? fabs(k->B[i]) : scale;
  for (j = 0; j < SQP_NX; ++j)
    for (i = 0; i <= j; ++i) {
      double s = 0.0;
      for (r = 0; r < SQP_NG; ++r)
        if (k->lbz[SQP_NX + r] == k->ubz[SQP_NX + r])
          s += k->J[i * SQP_NG + r] * k->J[j * SQP_NG + r];
      k->E[j * SQP_NX + i] = k->E[i * SQP_NX + j] = s;
    }
  /* rho = 100 scale first (measured on the Panda's pose programs: where 1e6 scale gives a
     positive definite B, 100 scale does in all but a few per cent of the iterations, and
     far from a solution most iterations have none: one factorization then); then scale */
  rho = 100.0 * scale;
  if (!sqp_shifted(k, rho, margin)) return 0;
  if (sqp_shifted(k, scale, margin)) rho = scale;
  else sqp_shifted(k, rho, margin);
  memcpy(k->B, k->Bt, sizeof(k->B));
  k->rho = rho;
  return 1;
}

static double sqp_sum_viol(const double* z, const double* lb, const double* ub) {
  int i;
  double s = 0.0;
  for (i = 0; i < SQP_M; ++i) {
    if (z[i] > ub[i]) s += z[i] - ub[i];
    if (z[i] < lb[i]) s += lb[i] - z[i];
  }
  return s;
}

static double sqp_max_viol(const double* z, const double* lb, const double* ub) {
  int i;
  double s = 0.0;
  for (i = 0; i < SQP_M; ++i) {
    if (z[i] - ub[i] > s) s = z[i] - ub[i];
    if (lb[i] - z[i] > s) s = lb[i] - z[i];
  }
  return s;
}

static double sqp_norm_inf(int n, const double* v) {
  int i;
  double s = 0.0;
  for (i = 0; i < n; ++i) s = fabs(v[i]) > s ? fabs(v[i]) : s;
  return s;
}

static int sqp_finite(int n, const double* v) {
  int i;
  for (i = 0; i < n; ++i) if (!isfinite(v[i])) return 0;
  return 1;
}

/* The QP's answer recomputed from DAQP's working set: DAQP solves the QP as a least-distance
   problem through the Cholesky factor of B, whose entries span margin (1e-7, the slacks) to
   ~1, so its answer carries errors of ~1e-7 where the bounds should be met exactly. The
   equality-constrained QP of the working set (the bounds held, the rows held as
   equalities) is solved here directly (LU with partial pivoting of its KKT matrix): the
   exact answer when the working set is the QP's. Kept only if it is feasible (within
   1e-9) and its multipliers have the working set's signs; else DAQP's answer stays.
   Returns 1 when it was kept. */
static int sqp_polish(sqp_work* k) {
  int i, j, c, n = 0;
  double tol = 1e-9;
  memcpy(k->dx0, k->dx, SQP_NX * sizeof(double));
  memcpy(k->dlam0, k->dlam, SQP_M * sizeof(double));
  /* where[i]: -1 free variable / inactive row, else the working set's side (0 lower, 1
     upper); the free variables and active rows get positions 0..n-1 in K */
  for (i = 0; i < SQP_M; ++i) {
    int held = k->sense[i] == 5 || k->dlam[i] != 0.0;
    k->where[i] = held ? (k->dlam[i] > 0.0 ? 1 : 0) : -1;
  }
  for (i = 0; i < SQP_NX; ++i) {
    if (k->where[i] >= 0) k->dx[i] = k->where[i] ? k->ubd[i] : k->lbd[i];
  }
  /* positions: free variables first, then held rows */
  for (i = 0; i < SQP_NX; ++i) k->piv[i] = k->where[i] < 0 ? n++ : -1;
  for (i = 0; i < SQP_NG; ++i) k->piv[SQP_NX + i] = k->where[SQP_NX + i] >= 0 ? n++ : -1;
  if (n == 0) return 1;
  memset(k->K, 0, (size_t)n * n * sizeof(double));
  /* [B_RR A_WR'; A_WR 0] [dx_R; lam_W] = [-gf_R - B_RF dx_F; b_W - A_WF dx_F] */
  for (i = 0; i < SQP_NX; ++i) {
    int r = k->piv[i];
    double s;
    if (r < 0) continue;
    s = -k->gf[i];
    for (j = 0; j < SQP_NX; ++j) {
      c = k->piv[j];
      if (c >= 0) k->K[r * n + c] = k->B[j * SQP_NX + i];
      else s -= k->B[j * SQP_NX + i] * k->dx[j];
    }
    k->rhs[r] = s;
  }
  for (i = 0; i < SQP_NG; ++i) {
    int r = k->piv[SQP_NX + i];
    double s;
    if (r < 0) continue;
    s = k->where[SQP_NX + i] ? k->ubd[SQP_NX + i] : k->lbd[SQP_NX + i];
    for (j = 0; j < SQP_NX; ++j) {
      double a = k->J[j * SQP_NG + i];
      c = k->piv[j];
      if (c >= 0) {
        k->K[r * n + c] = a;
        k->K[c * n + r] = a;
      } else {
        s -= a * k->dx[j];
      }
    }
    k->rhs[r] = s;
  }
  /* LU with partial pivoting, in place (row-major); where[] reused as the row order */
  {
    double big = 0.0;
    int perm[SQP_M];
    for (i = 0; i < n * n; ++i) big = fabs(k->K[i]) > big ? fabs(k->K[i]) : big;
    for (i = 0; i < n; ++i) perm[i] = i;
    for (c = 0; c < n; ++c) {
      int p = c;
      double m = fabs(k->K[c * n + c]);
      for (i = c + 1; i < n; ++i)
        if (fabs(k->K[i * n + c]) > m) { m = fabs(k->K[i * n + c]); p = i; }
      if (!(m > 1e-13 * big)) goto revert; /* singular: a degenerate working set */
      if (p != c) {
        double t;
        for (j = 0; j < n; ++j) {
          t = k->K[c * n + j]; k->K[c * n + j] = k->K[p * n + j]; k->K[p * n + j] = t;
        }
        t = k->rhs[c]; k->rhs[c] = k->rhs[p]; k->rhs[p] = t;
        j = perm[c]; perm[c] = perm[p]; perm[p] = j;
      }
      for (i = c + 1; i < n; ++i) {
        double l = k->K[i * n + c] / k->K[c * n + c];
        if (l == 0.0) continue;
        for (j = c + 1; j < n; ++j) k->K[i * n + j] -= l * k->K[c * n + j];
        k->rhs[i] -= l * k->rhs[c];
      }
    }
    for (i = n - 1; i >= 0; --i) {
      double s = k->rhs[i];
      for (j = i + 1; j < n; ++j) s -= k->K[i * n + j] * k->rhs[j];
      k->rhs[i] = s / k->K[i * n + i];
    }
  }
  for (i = 0; i < SQP_NX; ++i) if (k->piv[i] >= 0) k->dx[i] = k->rhs[k->piv[i]];
  for (i = 0; i < SQP_NG; ++i)
    k->dlam[SQP_NX + i] = k->piv[SQP_NX + i] >= 0 ? k->rhs[k->piv[SQP_NX + i]] : 0.0;
  /* the bounds' multipliers: -(B dx + gf + J' lam_g) on the held variables */
  for (i = 0; i < SQP_NX; ++i) {
    double s;
    if (k->piv[i] >= 0) { k->dlam[i] = 0.0; continue; }
    s = k->gf[i];
    for (j = 0; j < SQP_NX; ++j) s += k->B[j * SQP_NX + i] * k->dx[j];
    for (j = 0; j < SQP_NG; ++j) s += k->J[i * SQP_NG + j] * k->dlam[SQP_NX + j];
    k->dlam[i] = -s;
  }
  /* feasible, and the signs of the working set */
  for (i = 0; i < SQP_M; ++i) {
    double z = i < SQP_NX ? k->dx[i] : 0.0, scale;
    if (!isfinite(k->dlam[i])) goto revert;
    if (i >= SQP_NX) {
      for (j = 0; j < SQP_NX; ++j) z += k->J[j * SQP_NG + (i - SQP_NX)] * k->dx[j];
    }
    if (!isfinite(z)) goto revert;
    scale = 1.0 + fabs(z);
    if (z < k->lbd[i] - tol * scale || z > k->ubd[i] + tol * scale) goto revert;
    if (k->sense[i] != 5 && k->where[i] >= 0) {
      double lam = k->dlam[i];
      if (k->where[i] ? lam < -tol : lam > tol) goto revert;
    }
  }
  return 1;
revert:
  memcpy(k->dx, k->dx0, SQP_NX * sizeof(double));
  memcpy(k->dlam, k->dlam0, SQP_M * sizeof(double));
  return 0;
}

/* f, g at x (into *f, g): 0, or 1 on a failed or non-finite evaluation. */
static int sqp_fg(sqp_work* k, const double* x, const double* p, double* f, double* g) {
  k->arg[0] = x;
  k->arg[1] = p;
  k->res[0] = f;
  k->res[1] = g;
  if (SQP_FG(k->arg, k->res, k->iw, k->w, 0)) return 1;
  return !(isfinite(*f) && sqp_finite(SQP_NG, g));
}

/* One solve from x0 (within the bounds). opt: O_N options; budget [s] of wall time (0:
   none); x_out (SQP_NX) the last iterate, st (S_N) the statistics. Returns the status. */
int SQP_SOLVE(const double* x0, const double* p, const double* lbx, const double* ubx,
              const double* lbg, const double* ubg, const double* opt, double budget,
              double* x_out, double* st) {
  sqp_work* k = 0;
  DAQPProblem qp;
  DAQPResult r;
  int st_exit = 0, kept = 0;
  int i, j, ok, iter = 0, status, ls_failed = 0, qp_iter = 0, polished = 0, warm = 0, cold = 0;
  int max_iter = (int)opt[O_MAX_ITER], min_iter = (int)opt[O_MIN_ITER];
  int max_ls = (int)opt[O_MAX_ITER_LS], sweeps = (int)opt[O_MAX_SWEEPS];
  double tol_pr = opt[O_TOL_PR], tol_du = opt[O_TOL_DU], min_step = opt[O_MIN_STEP];
  double beta = opt[O_BETA], c1 = opt[O_C1], margin = opt[O_MARGIN], curv = opt[O_QP_CURV];
  int augment = opt[O_AUGMENT] != 0.0;
  double sigma = 0.0, f = 0.0, pr_inf = 0.0, du_inf = 0.0, one = 1.0;
  double deadline = budget > 0 ? sqp_now() + budget : 0.0;
  double tick = 0.0, t_eval = 0.0, t_hess = 0.0, t_qp = 0.0, t_polish = 0.0;
  memset(st, 0, S_N * sizeof(double));
  memcpy(x_out, x0, SQP_NX * sizeof(double));
  if (!dk_quadprog) { st[S_STATUS] = R_NO_QP; return R_NO_QP; }
  pthread_once(&sqp_once, sqp_make_key);
  if (sqp_key_ok) k = (sqp_work*)pthread_getspecific(sqp_key);
  if (k) { /* this thread's, from its last solve: what a solve reads before it writes */
    kept = 1;
    memset(k->lam, 0, sizeof(k->lam));
    memset(k->dlam, 0, sizeof(k->dlam));
    memset(k->dx, 0, sizeof(k->dx));
    memset(k->ws, 0, sizeof(k->ws));
  } else {
    k = (sqp_work*)calloc(1, sizeof(sqp_work));
    if (!k) { st[S_STATUS] = R_NO_MEMORY; return R_NO_MEMORY; }
    if (sqp_key_ok && pthread_setspecific(sqp_key, k) == 0) kept = 1;
  }
  k->daqp.settings = dk_defaults;
  if (opt[O_QP_TOL] > 0) k->daqp.settings.primal_tol = opt[O_QP_TOL];
  k->daqp.settings.eq_reduction = DAQP_EQ_REDUCTION_OFF;
  memcpy(k->x, x0, SQP_NX * sizeof(double));
  memcpy(k->lbz, lbx, SQP_NX * sizeof(double));
  memcpy(k->ubz, ubx, SQP_NX * sizeof(double));
  if (SQP_NG) {
    memcpy(k->lbz + SQP_NX, lbg, SQP_NG * sizeof(double));
    memcpy(k->ubz + SQP_NX, ubg, SQP_NG * sizeof(double));
  }
  qp.n = SQP_NX;
  qp.m = SQP_M;
  qp.ms = SQP_NX;
  qp.H = k->Bq;
  qp.f = k->gf;
  qp.A = SQP_NG ? k->A : 0;
  qp.bupper = k->ubd;
  qp.blower = k->lbd;
  qp.sense = k->sense;
  qp.break_points = 0;
  qp.nh = 0;
  qp.problem_type = 0;
  for (;;) {
    double dx_inf, l1_infeas, tl1, l1, t;
    int ls;
    tick = sqp_now();
    /* f, gf, g, J at x */
    memcpy(k->z, k->x, SQP_NX * sizeof(double));
    k->arg[0] = k->x;
    k->arg[1] = p;
    k->res[0] = &f;
    k->res[1] = k->gf;
    k->res[2] = k->z + SQP_NX;
    k->res[3] = k->J;
    if (SQP_JAC(k->arg, k->res, k->iw, k->w, 0) || !isfinite(f)
        || !sqp_finite(SQP_NX, k->gf) || !sqp_finite(SQP_NG, k->z + SQP_NX)
        || !sqp_finite(SQP_NG * SQP_NX, k->J)) { status = R_NAN; break; }
    /* the gradient of the Lagrangian: gf + J' lam_g + lam_x */
    for (j = 0; j < SQP_NX; ++j) {
      double s = k->gf[j];
      for (i = 0; i < SQP_NG; ++i) s += k->J[j * SQP_NG + i] * k->lam[SQP_NX + i];
      k->gl[j] = s + k->lam[j];
    }
    t_eval += sqp_now() - tick;
    pr_inf = sqp_max_viol(k->z, k->lbz, k->ubz);
    du_inf = sqp_norm_inf(SQP_NX, k->gl);
    dx_inf = sqp_norm_inf(SQP_NX, k->dx);
    if (deadline > 0 && sqp_now() > deadline) { status = R_STOP; break; }
    if (iter >= min_iter && pr_inf < tol_pr && du_inf < tol_du) { status = R_SUCCEEDED; break; }
    if (iter >= max_iter) { status = R_MAX_ITER; break; }
    if (iter >= 1 && iter >= min_iter && dx_inf <= min_step) { status = R_SMALL_STEP; break; }
    /* the Hessian of the Lagrangian, convexified */
    tick = sqp_now();
    k->arg[0] = k->x;
    k->arg[1] = p;
    k->arg[2] = &one;
    k->arg[3] = k->lam + SQP_NX;
    k->res[0] = k->B;
    if (SQP_HESS(k->arg, k->res, k->iw, k->w, 0) || !sqp_finite(SQP_NX * SQP_NX, k->B)) {
      status = R_NAN;
      break;
    }
    k->rho = 0.0;
    if (!augment) sqp_convexify(k, margin, sweeps);
    else if (!sqp_above(SQP_NX, k->B, k->L, margin) && !sqp_augment(k, margin))
      sqp_convexify(k, margin, sweeps); /* positive definite as it is, augmented, or reflected */
    t_hess += sqp_now() - tick;
    tick = sqp_now();
    /* the QP's bounds (DAQP's infinity for none) and its rows (row-major) */
    for (i = 0; i < SQP_M; ++i) {
      double lo = k->lbz[i] - k->z[i], hi = k->ubz[i] - k->z[i];
      k->lbd[i] = lo < -SQP_INF ? -SQP_INF : lo;
      k->ubd[i] = hi > SQP_INF ? SQP_INF : hi;
    }
    for (i = 0; i < SQP_NG; ++i)
      for (j = 0; j < SQP_NX; ++j) k->A[i * SQP_NX + j] = k->J[j * SQP_NG + i];
    ++iter;
    /* DAQP solves the QP with the decoupled variables' curvature (the slacks': margin)
       raised to qp_curvature (its least-distance form is ill-conditioned otherwise: it
       cycles), from the working set of the last QP; the answer of the true QP is then
       computed from DAQP's working set (sqp_polish) and kept when it meets the true QP's
       optimality conditions. Otherwise DAQP solves the true QP from an empty working set
       (and its own answer is kept where the polish fails). */
    memcpy(k->Bq, k->B, sizeof(k->B));
    for (i = 0; i < SQP_NBLK; ++i) {
      if (sqp_blk_off[i + 1] - sqp_blk_off[i] == 1) {
        int d = sqp_blk_idx[sqp_blk_off[i]] * (SQP_NX + 1);
        if (k->Bq[d] < curv) k->Bq[d] = curv;
      }
    }
    for (i = 0; i < SQP_M; ++i) {
      int eq = k->lbz[i] == k->ubz[i];
      k->sense[i] = eq ? 5 : warm ? k->ws[i] : 0;
    }
    memset(&r, 0, sizeof(r));
    r.x = k->dx;
    r.lam = k->dlam;
    dk_solve(&k->daqp, &r, &qp, SQP_NX);
    qp_iter += r.iter;
    t_qp += sqp_now() - tick;
    tick = sqp_now();
    ok = (r.exitflag == 1 || r.exitflag == 2 || r.exitflag == 4)
         && sqp_finite(SQP_NX, k->dx) && sqp_finite(SQP_M, k->dlam) && sqp_polish(k);
    t_polish += sqp_now() - tick;
    if (!ok) {
      tick = sqp_now();
      memcpy(k->Bq, k->B, sizeof(k->B));
      for (i = 0; i < SQP_M; ++i) k->sense[i] = (k->lbz[i] == k->ubz[i]) ? 5 : 0;
      memset(&r, 0, sizeof(r));
      r.x = k->dx;
      r.lam = k->dlam;
      dk_solve(&k->daqp, &r, &qp, SQP_NX);
      qp_iter += r.iter;
      cold++;
      if ((r.exitflag != 1 && r.exitflag != 2 && r.exitflag != 4)
          || !sqp_finite(SQP_NX, k->dx) || !sqp_finite(SQP_M, k->dlam)) {
        status = R_QP_FAILED;
        st_exit = r.exitflag;
        break;
      }
      t_qp += sqp_now() - tick;
      tick = sqp_now();
      ok = sqp_polish(k);
      t_polish += sqp_now() - tick;
    }
    polished += ok;
    if (k->rho > 0.0) /* the multipliers of the QP with B, from those with B + rho A_E' A_E */
      for (i = 0; i < SQP_NG; ++i)
        if (k->lbz[SQP_NX + i] == k->ubz[SQP_NX + i]) {
          double s = 0.0;
          for (j = 0; j < SQP_NX; ++j) s += k->J[j * SQP_NG + i] * k->dx[j];
          k->dlam[SQP_NX + i] += k->rho * s;
        }
    for (i = 0; i < SQP_M; ++i) /* the working set of this QP: the next one's start */
      k->ws[i] = k->dlam[i] > 0.0 ? 1 : k->dlam[i] < 0.0 ? 3 : 0;
    warm = (int)opt[O_WARM];
    if (max_ls <= 0) { /* no line search: the full step, the QP's multipliers */
      memcpy(k->lam, k->dlam, SQP_M * sizeof(double));
      for (j = 0; j < SQP_NX; ++j) k->x[j] += k->dx[j];
      continue;
    }
    /* l1-merit line search */
    {
      double s = 1.01 * sqp_norm_inf(SQP_M, k->dlam);
      sigma = s > sigma ? s : sigma;
    }
    l1_infeas = sqp_sum_viol(k->z, k->lbz, k->ubz);
    tl1 = -sigma * l1_infeas;
    for (j = 0; j < SQP_NX; ++j) tl1 += k->dx[j] * k->gf[j];
    l1 = f + sigma * l1_infeas;
    t = 1.0;
    for (ls = 1;; ++ls) {
      double fc, l1c;
      for (j = 0; j < SQP_NX; ++j) k->xc[j] = k->x[j] + t * k->dx[j];
      if (sqp_fg(k, k->xc, p, &fc, k->gc)) {
        if (ls >= max_ls) { ls_failed++; break; }
        t *= beta;
        continue;
      }
      memcpy(k->z, k->xc, SQP_NX * sizeof(double));
      memcpy(k->z + SQP_NX, k->gc, SQP_NG * sizeof(double));
      l1c = fc + sigma * sqp_sum_viol(k->z, k->lbz, k->ubz);
      if (l1c <= l1 + t * c1 * tl1) break;
      if (ls >= max_ls) { ls_failed++; break; }
      t *= beta;
    }
    for (i = 0; i < SQP_M; ++i) k->lam[i] = (1.0 - t) * k->lam[i] + t * k->dlam[i];
    for (j = 0; j < SQP_NX; ++j) {
      k->dx[j] *= t;
      k->x[j] += k->dx[j];
    }
  }
  memcpy(x_out, k->x, SQP_NX * sizeof(double));
  st[S_STATUS] = status;
  st[S_ITER] = iter;
  st[S_F] = f;
  st[S_PR_INF] = pr_inf;
  st[S_DU_INF] = du_inf;
  st[S_LS_FAILED] = ls_failed;
  st[S_QP_ITER] = qp_iter;
  st[S_SIGMA] = sigma;
  st[S_POLISHED] = polished;
  st[S_COLD] = cold;
  st[S_T_EVAL] = t_eval;
  st[S_T_HESS] = t_hess;
  st[S_T_QP] = t_qp;
  st[S_T_POLISH] = t_polish;
  st[S_QP_EXIT] = st_exit;
  if (!kept) {
    dk_drop(&k->daqp);
    free(k);
  }
  return status;
}
