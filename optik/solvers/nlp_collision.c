/* optik's minimum-distance row in the compiled SQP loop (plugin "sqp" of method "nlp").

   The program's generated functions (x, p) -> (f, g) and (x, p) -> (f, grad f, g, dg/dx)
   leave the value of the one minimum-distance row out (it is 0 there, plus its elastic
   slacks); the two functions here call them and add it:

     v(q) = sum_i phi((d_i(q) - margin) * inv),   phi(u) = 0 (u >= 1), (1 - u)^2 / 2 on
                                                  [0, 1), 1/2 - u below 0,

   and its gradient sum_i phi'(u_i) inv dd_i/dq, over the ball rows d_i of the approximation
   (optik/solvers/nlp_collision.py). The rows come from the collision library of method "lm"
   (optik/solvers/lm/collision.c, its `active` entry point, bound at load time by
   COLNLP_BIND): the rows below margin + 1 / inv with their gradients, each pair culled by
   its links' bounding balls. A row at or beyond margin + 1 / inv has phi = 0 and phi' = 0,
   and a culled pair's rows are all there (its bound is a lower bound of them), so the sum is
   the one over every row -- what the symbolic row of CasADi's virtual machine computes.

   Compiled after the generated header, which defines COLNLP_N (joints: the first entries of
   x), COLNLP_NG (rows of g), COLNLP_ROW (the row), COLNLP_PAR (where the constraint's
   parameters start in p: margin, inv, ...), COLNLP_COL (where the packed rows of
   collision.c's layout start in p), COLNLP_ROWS (ball rows), COLNLP_FG / COLNLP_JAC (the
   generated functions) and the names of the entry points COLNLP_EXT_FG, COLNLP_EXT_JAC and
   COLNLP_BIND. */
#include <stdlib.h>
#include <string.h>

typedef int (*colnlp_active_fn)(const double* q, const double* col, double influence,
                                int cap, double* d, double* G, double* pair);
static colnlp_active_fn colnlp_active = 0;

/* Rows kept on the stack; more than that go to the heap. */
#define COLNLP_STACK_ROWS 128

/* Binds the collision library's `active` entry point. Returns 0. */
int COLNLP_BIND(void* active) {
  memcpy(&colnlp_active, &active, sizeof(colnlp_active));
  return 0;
}

/* The row's value at x into *v and (grad not NULL) its gradient with respect to q
   (COLNLP_N) into grad. Returns 0, or 1 when nothing is bound, the rows fail or memory is
   short. */
static int colnlp_row(const double* x, const double* p, double* v, double* grad) {
  double margin = p[COLNLP_PAR], inv = p[COLNLP_PAR + 1];
  double d0[COLNLP_STACK_ROWS], G0[COLNLP_STACK_ROWS * COLNLP_N], pair0[COLNLP_STACK_ROWS];
  double *d = d0, *G = G0, *pair = pair0, *heap = 0, sum = 0.0;
  int n, i, k, cap = COLNLP_STACK_ROWS;
  /* a hair above the reach of phi: rows there are computed (phi = 0), none is lost */
  double reach = margin + 1.0 / inv;
  reach += 1e-9 * (1.0 + (reach < 0.0 ? -reach : reach));
  if (!colnlp_active) return 1;
  n = colnlp_active(x, p + COLNLP_COL, reach, cap, d, G, pair);
  if (n > cap) {
    heap = (double*)malloc((size_t)n * (COLNLP_N + 2) * sizeof(double));
    if (!heap) return 1;
    d = heap;
    pair = heap + n;
    G = heap + 2 * n;
    cap = n;
    n = colnlp_active(x, p + COLNLP_COL, reach, cap, d, G, pair);
  }
  if (n < 0 || n > cap) {
    free(heap);
    return 1;
  }
  if (grad) for (k = 0; k < COLNLP_N; ++k) grad[k] = 0.0;
  for (i = 0; i < n; ++i) {
    double u = (d[i] - margin) * inv, dphi;
    if (u >= 1.0) continue;
    if (u >= 0.0) {
      sum += 0.5 * ((1.0 - u) * (1.0 - u));
      dphi = -(1.0 - u);
    } else {
      sum += 0.5 - u;
      dphi = -1.0;
    }
    if (grad)
      for (k = 0; k < COLNLP_N; ++k) grad[k] += (dphi * inv) * G[(size_t)i * COLNLP_N + k];
  }
  free(heap);
  *v = sum;
  return 0;
}

int COLNLP_FG(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
              int mem);
int COLNLP_JAC(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
               int mem);

/* (x, p) -> (f, g): the generated function, the row's value added to g[COLNLP_ROW]. */
int COLNLP_EXT_FG(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
                  int mem) {
  double v;
  if (COLNLP_FG(arg, res, iw, w, mem)) return 1;
  if (!res[1]) return 0;
  if (colnlp_row(arg[0], arg[1], &v, 0)) return 1;
  res[1][COLNLP_ROW] += v;
  return 0;
}

/* (x, p) -> (f, grad f, g, dg/dx (dense, column-major)): the generated function, the row's
   value and gradient added. */
int COLNLP_EXT_JAC(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
                   int mem) {
  double v, grad[COLNLP_N];
  int k;
  if (COLNLP_JAC(arg, res, iw, w, mem)) return 1;
  if (!res[2] && !res[3]) return 0;
  if (colnlp_row(arg[0], arg[1], &v, grad)) return 1;
  if (res[2]) res[2][COLNLP_ROW] += v;
  if (res[3])
    for (k = 0; k < COLNLP_N; ++k) res[3][COLNLP_ROW + (size_t)k * COLNLP_NG] += grad[k];
  return 0;
}

#ifdef COLNLP_EXTERNAL
/* The two functions under CasADi's external API (for casadi.external, sqpmethod's jac_fg and
   its program): every query delegated to the generated function they wrap. */
#define COLNLP_CAT_(a, b) a##b
#define COLNLP_CAT(a, b) COLNLP_CAT_(a, b)
#define COLNLP_META(W, G)                                                                  \
  CASADI_SYMBOL_EXPORT int COLNLP_CAT(W, _checkout)(void) { return COLNLP_CAT(G, _checkout)(); } \
  CASADI_SYMBOL_EXPORT void COLNLP_CAT(W, _release)(int mem) { COLNLP_CAT(G, _release)(mem); } \
  CASADI_SYMBOL_EXPORT void COLNLP_CAT(W, _incref)(void) { COLNLP_CAT(G, _incref)(); }          \
  CASADI_SYMBOL_EXPORT void COLNLP_CAT(W, _decref)(void) { COLNLP_CAT(G, _decref)(); }          \
  CASADI_SYMBOL_EXPORT casadi_int COLNLP_CAT(W, _n_in)(void) { return COLNLP_CAT(G, _n_in)(); } \
  CASADI_SYMBOL_EXPORT casadi_int COLNLP_CAT(W, _n_out)(void) { return COLNLP_CAT(G, _n_out)(); } \
  CASADI_SYMBOL_EXPORT casadi_real COLNLP_CAT(W, _default_in)(casadi_int i) {                \
    return COLNLP_CAT(G, _default_in)(i);                                                    \
  }                                                                                          \
  CASADI_SYMBOL_EXPORT const char* COLNLP_CAT(W, _name_in)(casadi_int i) {                   \
    return COLNLP_CAT(G, _name_in)(i);                                                       \
  }                                                                                          \
  CASADI_SYMBOL_EXPORT const char* COLNLP_CAT(W, _name_out)(casadi_int i) {                  \
    return COLNLP_CAT(G, _name_out)(i);                                                      \
  }                                                                                          \
  CASADI_SYMBOL_EXPORT const casadi_int* COLNLP_CAT(W, _sparsity_in)(casadi_int i) {         \
    return COLNLP_CAT(G, _sparsity_in)(i);                                                   \
  }                                                                                          \
  CASADI_SYMBOL_EXPORT const casadi_int* COLNLP_CAT(W, _sparsity_out)(casadi_int i) {        \
    return COLNLP_CAT(G, _sparsity_out)(i);                                                  \
  }                                                                                          \
  CASADI_SYMBOL_EXPORT int COLNLP_CAT(W, _work)(casadi_int* sz_arg, casadi_int* sz_res,      \
                                                casadi_int* sz_iw, casadi_int* sz_w) {       \
    return COLNLP_CAT(G, _work)(sz_arg, sz_res, sz_iw, sz_w);                                \
  }                                                                                          \
  CASADI_SYMBOL_EXPORT int COLNLP_CAT(W, _work_bytes)(casadi_int* sz_arg, casadi_int* sz_res, \
                                                      casadi_int* sz_iw, casadi_int* sz_w) { \
    return COLNLP_CAT(G, _work_bytes)(sz_arg, sz_res, sz_iw, sz_w);                          \
  }
COLNLP_META(COLNLP_EXT_FG, COLNLP_FG)
COLNLP_META(COLNLP_EXT_JAC, COLNLP_JAC)
#endif
