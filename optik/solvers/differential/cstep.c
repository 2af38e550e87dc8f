/* optik's compiled DiffIK step: one QP step of optik.DiffIK in one C call.
 *
 * For the common configuration of a DiffIK (one priority level, no hard tasks, the compiled
 * box of the limits, constant inequality rows, DAQP with its default settings): the task
 * terms (H, c of the summed soft tasks, CS_TASKS), the box of the limits (lb, ub, CS_BOX),
 * H + W + damping I, the QP
 *
 *     min 1/2 v' H v + c' v   s.t.   lb <= v <= ub,  G v <= h
 *
 * solved by DAQP (compiled apart, reached through the pointers of CS_bind), the answer
 * checked in scale and clipped into the box -- the same operations, in the same order, as
 * DiffIK._fast in Python. Anything the Python path would treat differently (an input that
 * is not a float64 vector of the right size, a box that forces a speed beyond 1e150, a QP
 * DAQP does not solve, an answer out of scale) makes the step return None without a
 * result: the Python path then runs and says why.
 *
 * The per-structure part precedes this file in the translation unit (cstep.py writes it):
 * CS_N (joints), CS_M (constant rows), CS_NIN (inputs of CS_TASKS), CS_NE (entries of the
 * task errors), CS_NOUT (outputs of CS_TASKS), CS_TASKS / CS_BOX (the CasADi functions'
 * names), CS_NUMEL (the inputs' sizes), CS_EOFF (offsets of the errors) and the exported
 * names CS_STEP_CALL, CS_BIND.
 */
#include <math.h>
#include <string.h>

#define CS_HUGE 1e150
#define CS_CAT2(a, b) a##b
#define CS_CAT(a, b) CS_CAT2(a, b)
#define CS_TASKS_RM CS_CAT(CS_TASKS, _optik_rm)
#define CS_BOX_RM CS_CAT(CS_BOX, _optik_rm)
#define CS_TASKS_IW CS_CAT(CS_TASKS, _OPTIK_SZ_IW)
#define CS_TASKS_W CS_CAT(CS_TASKS, _OPTIK_SZ_W)
#define CS_BOX_IW CS_CAT(CS_BOX, _OPTIK_SZ_IW)
#define CS_BOX_W CS_CAT(CS_BOX, _OPTIK_SZ_W)

/* DAQP with a kept workspace (dk_daqp, dk_solve, dk_drop, dk_bind): the text of
   optik/build/c/daqp_kept.c, put here by the Python side (cstep.with_daqp_kept). */
#include "daqp_kept.c"

/* DAQP's entry points (from the library cstep.py compiles from the vendored sources, or the
   daqp module's): daqp_quadprog and daqp_default_settings, then (all or none, else every
   step calls daqp_quadprog) setup_daqp_main, daqp_update_ldp, daqp_solve,
   free_daqp_workspace and free_daqp_ldp for the kept workspace (daqp_kept.c). */
int CS_BIND(void* quadprog, void* default_settings, void* setup, void* update, void* solve,
            void* free_ws, void* free_ldp) {
  dk_bind(quadprog, default_settings, setup, update, solve, free_ws, free_ldp);
  return 0;
}


/* Work of one step (the GIL is held: one step at a time). */
typedef struct cs_work {
  casadi_int iw[CS_TASKS_IW > CS_BOX_IW ? CS_TASKS_IW : CS_BOX_IW];
  casadi_real w[CS_TASKS_W > CS_BOX_W ? CS_TASKS_W : CS_BOX_W];
  casadi_real H[CS_N * CS_N], c[CS_N], e[CS_NE > 0 ? CS_NE : 1];
  casadi_real bu[CS_N + CS_M], bl[CS_N + CS_M], lam[CS_N + CS_M], x[CS_N];
  int sense[CS_N + CS_M];
  dk_daqp daqp; /* DAQP's workspace, kept from step to step */
#if CS_NCOL
  cs_col_state col; /* the collision screens' certificates (cstep_screen.c) */
  cs_col_buf* buf;  /* its collision steps' buffers (NULL: the single steps', cs_col_buf_1) */
#endif
} cs_work;

/* The step from evaluated inputs: 0 with the clipped answer in x; 1 when the Python path
   must run (box out of scale, QP not solved, answer out of scale); 2 when a CollisionLimit's
   screen finds a pair near (cs_col_step, cstep_rows.c, then solves it). */
static int cs_solve(const casadi_real** in, casadi_real dt_inv, const casadi_real* Hreg,
                    const casadi_real* G, const casadi_real* h, cs_work* k) {
  const casadi_real* arg[2];
  casadi_real* res[CS_NOUT];
  DAQPProblem qp;
  DAQPResult r;
  int i;
  res[0] = k->H;
  res[1] = k->c;
  for (i = 2; i < CS_NOUT; ++i) res[i] = k->e + CS_EOFF[i - 2];
  if (CS_TASKS_RM(in, res, k->iw, k->w)) return 1;
#if CS_NCOL
  if (cs_col_screen(&k->col, in, k->e)) return 2; /* no pair near: the step without the limits */
#endif
  arg[0] = in[0];
  arg[1] = &dt_inv;
  res[0] = k->bl;
  res[1] = k->bu;
  if (CS_BOX_RM(arg, res, k->iw, k->w)) return 1;
  for (i = 0; i < CS_N; ++i)
    if (k->bl[i] > CS_HUGE || k->bu[i] < -CS_HUGE) return 1; /* Python refuses q */
  for (i = 0; i < CS_N * CS_N; ++i) k->H[i] += Hreg[i];
  for (i = 0; i < CS_M; ++i) {
    k->bu[CS_N + i] = h[i];
    k->bl[CS_N + i] = -INFINITY;
  }
  memset(k->sense, 0, sizeof(k->sense));
  qp.n = CS_N;
  qp.m = CS_N + CS_M;
  qp.ms = CS_N;
  qp.H = k->H;
  qp.f = k->c;
  qp.A = CS_M ? (casadi_real*)G : 0;
  qp.bupper = k->bu;
  qp.blower = k->bl;
  qp.sense = k->sense;
  qp.break_points = 0;
  qp.nh = 0;
  qp.problem_type = 0;
  memset(&r, 0, sizeof(r));
  r.x = k->x;
  r.lam = k->lam;
  if (!k->daqp.ready) k->daqp.settings = dk_defaults; /* DAQP's defaults: the step's */
  dk_solve(&k->daqp, &r, &qp, CS_N);
  if (r.exitflag != 1 && r.exitflag != 2) return 1;
  for (i = 0; i < CS_N; ++i) {
    casadi_real v = k->x[i];
    if (!(v >= -CS_HUGE && v <= CS_HUGE)) return 1; /* NaN or beyond 1e150 */
  }
  for (i = 0; i < CS_N; ++i) { /* max(x, lb) then min(., ub), as numpy does */
    casadi_real v = k->x[i];
    v = v < k->bl[i] ? k->bl[i] : v;
    k->x[i] = v > k->bu[i] ? k->bu[i] : v;
  }
  return 0;
}

/* ---- batched steps: rows [lo, hi) of N configurations (and N targets), on one thread ---- */
#include <pthread.h>
#include <stdlib.h>

typedef struct {
  const casadi_real* const* in; /* the inputs of one step (q and the target replaced per row) */
  const casadi_real* Q;         /* (N, CS_N) */
  const casadi_real* targets;   /* (N, 16) poses of input `tk`, or NULL */
  int tk;
  long lo, hi;
  casadi_real dt_inv, dt;
  const casadi_real *Hreg, *G, *h;
  casadi_real* out;             /* (N, CS_N) */
  signed char* status;          /* (N,): 0 solved here, 1 for the Python path */
  const void* set;              /* the collision limits' settings (cs_col_settings), or NULL */
  cs_work* k;                   /* its work (kept in cs_pool), or NULL: one of its own */
} cs_job;

/* The work of each thread of a batch, kept from batch to batch (DAQP's workspace with it):
   taken by one batch at a time (cs_pool_lock; a batch that finds it taken allocates its
   own). Each thread's cs_work is a separate allocation: no two threads write a cache line. */
static cs_work* cs_pool[64];
static pthread_mutex_t cs_pool_lock = PTHREAD_MUTEX_INITIALIZER;

static cs_work* cs_work_new(void) {
  cs_work* k = (cs_work*)malloc(sizeof(cs_work));
  if (!k) return 0;
  k->daqp.ready = 0;
#if CS_NCOL
  {
    int j;
    for (j = 0; j < CS_NCOL; ++j) k->col.cert[j].valid = 0;
    k->buf = cs_col_buf_new();
    if (!k->buf) {
      free(k);
      return 0;
    }
  }
#endif
  return k;
}

/* Whether the pose T (4, 4) is one FrameTask.target's fast check takes as it is (tasks/frame.py
   _fast_pose, the same products in the same order): finite, the last row exactly [0, 0, 0, 1]
   (no -0.0), the columns of R orthonormal within 0.999e-6, det R > 0. Any other row goes the
   Python way (the setter's full check: its error, or its normalized copy). */
static int cs_rigid(const casadi_real* T) {
  const double tol = 0.999e-6;
  double a = T[0], b = T[1], c = T[2], d = T[4], e = T[5], f = T[6], g = T[8], h = T[9],
         i = T[10];
  int k;
  for (k = 0; k < 16; ++k)
    if (!isfinite(T[k])) return 0;
  if (T[12] != 0.0 || T[13] != 0.0 || T[14] != 0.0 || T[15] != 1.0 || signbit(T[12])
      || signbit(T[13]) || signbit(T[14]))
    return 0;
  return fabs(a * a + d * d + g * g - 1.0) < tol && fabs(b * b + e * e + h * h - 1.0) < tol
         && fabs(c * c + f * f + i * i - 1.0) < tol && fabs(a * b + d * e + g * h) < tol
         && fabs(a * c + d * f + g * i) < tol && fabs(b * c + e * f + h * i) < tol
         && a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) > 0.0;
}

static void* cs_rows(void* arg) {
  cs_job* j = (cs_job*)arg;
  cs_work* k = j->k ? j->k : cs_work_new();
  const casadi_real* in[CS_NIN];
  long r;
  int i;
  if (!k) {
    for (r = j->lo; r < j->hi; ++r) j->status[r] = 1;
    return 0;
  }
  for (i = 0; i < CS_NIN; ++i) in[i] = j->in[i];
#if CS_NCOL
  k->col.set = (const cs_col_settings*)j->set; /* (the batch's copy, for its rows) */
#endif
  for (r = j->lo; r < j->hi; ++r) {
    in[0] = j->Q + r * CS_N;
    if (j->targets) {
      in[j->tk] = j->targets + 16 * r;
      if (!cs_rigid(in[j->tk])) {
        j->status[r] = 1;
        continue;
      }
    }
    j->status[r] = (signed char)cs_solve(in, j->dt_inv, j->Hreg, j->G, j->h, k);
#if CS_NCOL /* a pair near: the step with the rows, as the single step (status 1: Python) */
    if (j->status[r] == 2 && !cs_col_step(in, j->dt, j->Hreg, j->G, j->h, k)) j->status[r] = 0;
#endif
    if (!j->status[r]) memcpy(j->out + r * CS_N, k->x, sizeof(k->x));
  }
#if CS_NCOL
  k->col.set = 0;
#endif
  if (!j->k) {
    dk_drop(&k->daqp);
#if CS_NCOL
    cs_col_buf_free(k->buf);
#endif
    free(k);
  }
  return 0;
}

/* The fewest rows a thread is started for (a thread costs about as much as tens of rows). */
#define CS_MIN_ROWS 128

/* N steps split over `workers` threads (the calling one included); each row is computed as
   one step is, so the answers do not depend on the split. 0, or 1 if a thread failed to
   start (its rows then run on the calling thread). */
static int cs_batch(const casadi_real* const* in, const casadi_real* Q,
                    const casadi_real* targets, int tk, long n, casadi_real dt_inv, casadi_real dt,
                    const casadi_real* Hreg, const casadi_real* G, const casadi_real* h,
                    casadi_real* out, signed char* status, int workers, const void* set) {
  cs_job jobs[64];
  pthread_t th[64];
  int started[64];
  long chunk;
  int w, pooled;
  if (workers < 1) workers = 1;
  if (workers > 64) workers = 64;
  if (workers > n / CS_MIN_ROWS) workers = n >= 2 * CS_MIN_ROWS ? (int)(n / CS_MIN_ROWS) : 1;
  chunk = (n + workers - 1) / workers;
  pooled = pthread_mutex_trylock(&cs_pool_lock) == 0;
  for (w = 0; w < workers; ++w) {
    cs_job* j = jobs + w;
    if (pooled && !cs_pool[w]) cs_pool[w] = cs_work_new();
    j->k = pooled ? cs_pool[w] : 0;
    j->in = in, j->Q = Q, j->targets = targets, j->tk = tk, j->dt_inv = dt_inv, j->dt = dt;
    j->Hreg = Hreg, j->G = G, j->h = h, j->out = out, j->status = status, j->set = set;
    j->lo = w * chunk;
    j->hi = j->lo + chunk < n ? j->lo + chunk : n;
    if (j->lo > j->hi) j->lo = j->hi;
    started[w] = w > 0 && pthread_create(th + w, 0, cs_rows, j) == 0;
  }
  cs_rows(jobs);
  for (w = 1; w < workers; ++w) {
    if (started[w]) pthread_join(th[w], 0);
    else cs_rows(jobs + w);
  }
  if (pooled) pthread_mutex_unlock(&cs_pool_lock);
  return 0;
}

#ifdef OPTIK_EXTENSION
#include <time.h>
static cs_work cs_work_1;

/* The kernel's clock (for benchmarks/diffik.py's glue line): while on, the time the thin
   step spends in cs_solve (and cs_col_step), summed, and the number of such calls. */
static int cs_clock_on;
static long long cs_clock_ns, cs_clock_calls;

static long long cs_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (long long)t.tv_sec * 1000000000LL + t.tv_nsec;
}

/* clock(on: bool) -> (seconds, calls): the kernel's time and calls since the last call (then
   reset); counts from now on while `on`. */
static PyObject* CS_CLOCK_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  PyObject* out;
  (void)self;
  if (nargs != 1) {
    PyErr_SetString(PyExc_TypeError, "clock(on) takes one argument");
    return NULL;
  }
  out = Py_BuildValue("(dL)", 1e-9 * (double)cs_clock_ns, cs_clock_calls);
  cs_clock_ns = cs_clock_calls = 0;
  cs_clock_on = PyObject_IsTrue(args[0]) > 0;
  return out;
}


/* A float64, aligned, native, C-contiguous array of n entries: its data, else NULL. */
static const casadi_real* cs_vector(PyObject* o, npy_intp n) {
  PyArrayObject* a;
  if (!PyArray_CheckExact(o)) return 0;
  a = (PyArrayObject*)o;
  if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISCARRAY_RO(a) || !PyArray_ISNOTSWAPPED(a)
      || PyArray_SIZE(a) != n)
    return 0;
  return (const casadi_real*)PyArray_DATA(a);
}

/* Hreg (CS_N, CS_N) and, with constant rows, G (CS_M, CS_N) and h (CS_M,): 0 when valid. */
static int cs_qp_data(PyObject* hreg, PyObject* g, PyObject* hh, const casadi_real** Hreg,
                      const casadi_real** G, const casadi_real** h) {
  *Hreg = cs_vector(hreg, CS_N * CS_N);
  if (!*Hreg) return 1;
  if (CS_M) {
    *G = cs_vector(g, CS_N * CS_M);
    *h = cs_vector(hh, CS_M);
    if (!*G || !*h) return 1;
  }
  return 0;
}

/* step(inputs: list, dt_inv: float, Hreg, G, h[, lims][, dt: float]) -> (CS_N,) array, or
   None (Python path). `lims`: the DiffIK's CollisionLimits (with them only); `dt`: the
   period 1 / dt_inv was computed from, which the collision rows take as it is (default
   1 / dt_inv, which may differ from it in the last bit). */
static PyObject* CS_STEP_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  const casadi_real* in[CS_NIN];
  const casadi_real *Hreg, *G = 0, *h = 0;
  double dt_inv, dt;
  PyObject* out;
  Py_ssize_t i;
  int r;
#if CS_NCOL
  PyObject *clim[CS_NCOL], *cds[CS_NCOL] = {0};
#endif
  (void)self;
  const Py_ssize_t nfix = 5 + (CS_NCOL > 0);
  if ((nargs != nfix && (nargs != nfix + 1 || !PyFloat_Check(args[nfix])))
      || !PyList_CheckExact(args[0])
      || PyList_GET_SIZE(args[0]) != CS_NIN || !PyFloat_CheckExact(args[1]) || !dk_quadprog)
    Py_RETURN_NONE;
  for (i = 0; i < CS_NIN; ++i) {
    in[i] = cs_vector(PyList_GET_ITEM(args[0], i), CS_NUMEL[i]);
    if (!in[i]) Py_RETURN_NONE;
  }
  dt_inv = PyFloat_AS_DOUBLE(args[1]);
  dt = nargs > nfix ? PyFloat_AS_DOUBLE(args[nfix]) : 1.0 / dt_inv;
  (void)dt;
  if (cs_qp_data(args[2], args[3], args[4], &Hreg, &G, &h)) Py_RETURN_NONE;
#if CS_NCOL /* args[5]: the DiffIK's CollisionLimits */
  if (cs_col_limits(args[5], 0, clim, cds) || cs_col_declined(in)) {
    cs_col_release(cds); /* (declined: as the thin step just did at this very state) */
    Py_RETURN_NONE;
  }
#endif
  r = cs_solve(in, dt_inv, Hreg, G, h, &cs_work_1);
#if CS_NCOL
  if (r == 2) r = cs_col_step(in, dt, Hreg, G, h, &cs_work_1);
  if (r) cs_col_release(cds);
#endif
  if (r) Py_RETURN_NONE;
  {
    npy_intp dim = CS_N;
    out = PyArray_SimpleNew(1, &dim, NPY_DOUBLE);
  }
#if CS_NCOL
  if (out && cs_col_finish(clim, cds)) Py_CLEAR(out);
  cs_col_release(cds);
#endif
  if (!out) return NULL;
  memcpy(PyArray_DATA((PyArrayObject*)out), cs_work_1.x, sizeof(cs_work_1.x));
  return out;
}

/* The DiffIK attributes the thin step reads (interned once). */
static PyObject *cs_s_cstep, *cs_s_fn, *cs_s_box, *cs_s_tasks, *cs_s_equality, *cs_s_all,
    *cs_s_versions, *cs_s_prio, *cs_s_updaters, *cs_s_w, *cs_s_zero, *cs_s_gains, *cs_s_mus,
    *cs_s_hreg, *cs_s_robot, *cs_s_version, *cs_s_priority, *cs_s_gain, *cs_s_params,
    *cs_s_per_step, *cs_s_clims, *cs_s_stateful, *cs_s_v_prev, *cs_s_lim_versions,
    *cs_s_lock, *cs_s_handle, *cs_s_acquire, *cs_s_release;

static int cs_intern(void) {
#define CS_INTERN(var, text) if (!(var = PyUnicode_InternFromString(text))) return 1;
  CS_INTERN(cs_s_cstep, "_cstep") CS_INTERN(cs_s_fn, "_fn") CS_INTERN(cs_s_box, "_box")
  CS_INTERN(cs_s_tasks, "_tasks") CS_INTERN(cs_s_equality, "_equality")
  CS_INTERN(cs_s_all, "_all") CS_INTERN(cs_s_versions, "_versions")
  CS_INTERN(cs_s_prio, "_prio") CS_INTERN(cs_s_updaters, "_updaters") CS_INTERN(cs_s_w, "_w")
  CS_INTERN(cs_s_zero, "_zero_ff") CS_INTERN(cs_s_gains, "_gains") CS_INTERN(cs_s_mus, "_mus")
  CS_INTERN(cs_s_hreg, "_Hreg") CS_INTERN(cs_s_robot, "_robot")
  CS_INTERN(cs_s_version, "_version") CS_INTERN(cs_s_priority, "priority")
  CS_INTERN(cs_s_gain, "_gain") CS_INTERN(cs_s_params, "_parameter_values")
  CS_INTERN(cs_s_per_step, "_gain_per_step") CS_INTERN(cs_s_clims, "_clims")
  CS_INTERN(cs_s_stateful, "_stateful") CS_INTERN(cs_s_v_prev, "_v_prev")
  CS_INTERN(cs_s_lim_versions, "_lim_versions") CS_INTERN(cs_s_lock, "_lock")
  CS_INTERN(cs_s_handle, "_cs_handle") CS_INTERN(cs_s_acquire, "acquire")
  CS_INTERN(cs_s_release, "release")
#undef CS_INTERN
  return 0;
}

/* d[key] (borrowed) or NULL, no exception left set (PyDict_GetItem less its saving and
   restoring of the error state: keys are interned str). */
static PyObject* cs_get(PyObject* d, PyObject* key) {
  PyObject* x = PyDict_GetItemWithError(d, key);
  if (!x && PyErr_Occurred()) PyErr_Clear();
  return x;
}

/* A list entry of the DiffIK's dict (borrowed), or NULL. */
static PyObject* cs_list(PyObject* d, PyObject* key) {
  PyObject* x = cs_get(d, key);
  return x && PyList_CheckExact(x) ? x : 0;
}

/* Whether attribute `name` of `t` (default `dflt` when missing) equals `ref`. */
#if PY_VERSION_HEX >= 0x030D0000
#define CS_LOOKUP PyObject_GetOptionalAttr
#else
#define CS_LOOKUP _PyObject_LookupAttr
#endif
static int cs_same(PyObject* t, PyObject* td, PyObject* name, PyObject* ref, int has_default) {
  PyObject* v = 0;
  int same, owned = 1;
  PyTypeObject* tp = Py_TYPE(t);
  if (td && tp->tp_getattro == PyObject_GenericGetAttr) {
    /* getattr's own order, without its call: a data descriptor of the type first (then the
       full getattr), the instance dict, a plain class attribute */
    PyObject* descr = _PyType_Lookup(tp, name);
    if (!descr || !Py_TYPE(descr)->tp_descr_set) {
      v = cs_get(td, name);
      if (!v && descr && !Py_TYPE(descr)->tp_descr_get) v = descr;
      if (!v && !descr) { /* missing */
        if (!has_default) return 0;
        return PyLong_CheckExact(ref) && PyLong_AsLong(ref) == 0 && !PyErr_Occurred();
      }
      if (v) owned = 0;
    }
  }
  if (owned) {
    if (CS_LOOKUP(t, name, &v) < 0) { PyErr_Clear(); return 0; }
    if (!v) { /* missing, no exception raised */
      if (!has_default) return 0;
      v = PyLong_FromLong(0);
      if (!v) { PyErr_Clear(); return 0; }
    }
  }
  same = v == ref ? 1 : PyObject_RichCompareBool(v, ref, Py_EQ);
  if (owned) Py_DECREF(v);
  if (same < 0) { PyErr_Clear(); return 0; }
  return same;
}

/* float(getattr(t, name)) the way cs_same reads it: 0, or 1 (no exception left set). */
static int cs_float_attr(PyObject* t, PyObject* td, PyObject* name, double* out) {
  PyObject* v = 0;
  PyTypeObject* tp = Py_TYPE(t);
  if (td && tp->tp_getattro == PyObject_GenericGetAttr) {
    PyObject* descr = _PyType_Lookup(tp, name);
    if (!descr || !Py_TYPE(descr)->tp_descr_set) {
      v = cs_get(td, name);
      if (!v && descr && !Py_TYPE(descr)->tp_descr_get) v = descr;
    }
  }
  if (v && PyFloat_CheckExact(v)) {
    *out = PyFloat_AS_DOUBLE(v);
    return 0;
  }
  v = PyObject_GetAttr(t, name);
  if (!v) { PyErr_Clear(); return 1; }
  *out = PyFloat_AsDouble(v);
  Py_DECREF(v);
  if (*out == -1.0 && PyErr_Occurred()) { PyErr_Clear(); return 1; }
  return 0;
}

/* ik._v_prev = a copy of v, as every found step sets it: written in place when the DiffIK's
   dict holds the only reference to a float64 (CS_N,) array (no one can see the change), else
   a new array. 0, or 1 with an exception set (no memory). */
static int cs_set_previous(PyObject* d, const casadi_real* v) {
  PyObject* old = cs_get(d, cs_s_v_prev);
  PyObject* a;
  npy_intp dim = CS_N;
  int err;
  if (old && Py_REFCNT(old) == 1 && cs_vector(old, CS_N)
      && PyArray_NDIM((PyArrayObject*)old) == 1
      && PyArray_ISWRITEABLE((PyArrayObject*)old)) {
    memcpy(PyArray_DATA((PyArrayObject*)old), v, CS_N * sizeof(casadi_real));
    return 0;
  }
  a = PyArray_SimpleNew(1, &dim, NPY_DOUBLE);
  if (!a) return 1;
  memcpy(PyArray_DATA((PyArrayObject*)a), v, CS_N * sizeof(casadi_real));
  err = PyDict_SetItem(d, cs_s_v_prev, a);
  Py_DECREF(a);
  return err < 0;
}

#define CS_MAXTASKS 64
#define CS_NOUTS 3

/* An answer's array, (CS_N,) float64, as PyArray_SimpleNew makes it. */
static PyObject* cs_new_out(void) {
  npy_intp dim = CS_N;
  return PyArray_SimpleNew(1, &dim, NPY_DOUBLE);
}

/* One of the handle's arrays that no one but the handle holds (no reference, no weak
   reference, no buffer: its refcount is the handle's), still a writeable (CS_N,) float64
   array, as a new reference; else a new array, which takes the place of one of the held
   ones in the pool (in turn: `own`, the handle's list, holds the pool's arrays at the
   indices `at`), so that a caller who keeps answers for a while (a list of them) makes the
   pool follow its latest: the next answer it drops is reused. What a reused array held is
   overwritten: nothing can see it. */
static PyObject* cs_out(PyObject** pool, const Py_ssize_t* at, int* next, PyObject* own) {
  PyObject* o;
  int j;
  for (j = 0; j < CS_NOUTS; ++j) {
    o = pool[j];
    if (o && Py_REFCNT(o) == 1 && cs_vector(o, CS_N) && PyArray_NDIM((PyArrayObject*)o) == 1
        && PyArray_ISWRITEABLE((PyArrayObject*)o)
        && !((PyArrayObject_fields*)o)->weakreflist && !PyArray_BASE((PyArrayObject*)o)) {
      Py_INCREF(o);
      return o;
    }
  }
  o = cs_new_out();
  j = *next;
  if (o && own && PyList_CheckExact(own) && at[j] < PyList_GET_SIZE(own)
      && PyList_GET_ITEM(own, at[j]) == pool[j]) {
    Py_INCREF(o);
    PyList_SetItem(own, at[j], o); /* (drops the list's reference to the held one) */
    pool[j] = o;
    *next = (j + 1) % CS_NOUTS;
  }
  return o;
}

/* ---- the thin step's handle: what it reads of a DiffIK, validated once ----

   The first thin step at a state of the DiffIK (and the first after any change) reads and
   checks everything as the full path would (cs_thin_read); where the DiffIK has no
   collision limit it keeps what it read in a handle, the tuple ik._cs_handle = (a bytearray
   holding a cs_handle, the objects it points into). Later steps use the handle as long as
   optik.tasks.base.MUTATIONS (cs_epoch: bumped by every attribute assignment of a Task, by
   DiffIK._refresh, _set_limits and its setters) is the count the handle was made at, and
   the task lists hold the very tasks they held (a list changed in place: append, [i] = t,
   del). Per step, the handle re-reads only what a step may change without an assignment to
   a Task attribute: the tasks' targets (the instance attributes their _parameter_values
   returns, e.g. FrameTask._T_d, which the target setters write without counting), a task's
   _parameter_values of another kind (called), and the DiffIK's in-place buffers (weights,
   lm_damping: read through the pointers). */
typedef struct cs_handle {
  long long epoch;             /* *cs_epoch when made */
  const void* lib;             /* &cs_work_1: the library that made it */
  PyObject *dict, *tasks, *eq, *cs, *robot, *lock; /* borrowed: the tuple holds them */
  Py_ssize_t nt;
  PyObject* task[CS_MAXTASKS];
  PyObject* pcall[CS_MAXTASKS]; /* the task, where its _parameter_values is called per step */
  int ncall;                    /* how many such tasks */
  int pfirst[CS_MAXTASKS];      /* its first input */
  PyObject* kdict[CS_NIN];      /* per input read per step: the task's __dict__ ... */
  PyObject* key[CS_NIN];        /* ... and the attribute (NULL: in[k] is fixed) */
  const casadi_real* in[CS_NIN];
  casadi_real* gp[CS_MAXTASKS]; /* the DiffIK's gain buffers, and the gains written in */
  double gv[CS_MAXTASKS];
  const casadi_real *Hreg, *G, *h;
  PyObject* out[CS_NOUTS];      /* the answers' arrays, reused once nothing else holds one */
  Py_ssize_t out_at[CS_NOUTS];  /* their indices in the handle's list */
  int out_next;                 /* the one a new array replaces next (see cs_out) */
} cs_handle;

/* optik.tasks.base.MUTATIONS[0] (its buffer), bound by cstep.py; NULL: no handle. */
static const long long* cs_epoch;

int CS_EPOCH_BIND(const void* epoch) {
  cs_epoch = (const long long*)epoch;
  return 0;
}

/* The DiffIK's lock (a threading.RLock), taken without blocking through its own methods
   (the descriptors of its type, looked up once): 1 taken, 0 held by another thread (the
   caller then runs the Python path, which waits for it), -1 not a lock of that type. */
static PyTypeObject* cs_lock_type;
static PyObject *cs_lock_acq, *cs_lock_rel;

static int cs_lock(PyObject* lock) {
  PyObject* a[2];
  PyObject* r;
  if (!lock) return -1;
  if (!cs_lock_type) {
    PyObject* acq = _PyType_Lookup(Py_TYPE(lock), cs_s_acquire);
    PyObject* rel = _PyType_Lookup(Py_TYPE(lock), cs_s_release);
    if (!acq || !rel || !PyObject_TypeCheck(acq, &PyMethodDescr_Type)
        || !PyObject_TypeCheck(rel, &PyMethodDescr_Type))
      return -1;
    Py_INCREF(acq);
    Py_INCREF(rel);
    cs_lock_acq = acq, cs_lock_rel = rel;
    cs_lock_type = Py_TYPE(lock);
    Py_INCREF(cs_lock_type);
  }
  if (Py_TYPE(lock) != cs_lock_type) return -1;
  a[0] = lock;
  a[1] = Py_False;
  r = PyObject_Vectorcall(cs_lock_acq, a, 2, NULL);
  if (!r) { PyErr_Clear(); return -1; }
  Py_DECREF(r);
  return r == Py_True;
}

/* Whether `lock` is free or held by this thread, read from the RLock itself where its layout
   is that of CPython 3.11 / 3.12's _thread.RLock (checked on the lock at its first use,
   cs_peek_check): 1 yes, 0 held by another thread, -1 unknown (then cs_lock). The caller
   holds the GIL and runs no Python code until it has done: no thread can take it meanwhile. */
#if PY_VERSION_HEX < 0x030D0000
typedef struct {
  PyObject_HEAD
  PyThread_type_lock rlock_lock;
  unsigned long rlock_owner;
  unsigned long rlock_count;
} cs_rlock_view;
static int cs_peek_ok; /* 1: the layout checked out, -1: it did not */
static unsigned long cs_peek_count; /* (the count seen while checking) */
#endif

static int cs_peek(PyObject* lock) {
#if PY_VERSION_HEX < 0x030D0000
  const cs_rlock_view* v = (const cs_rlock_view*)lock;
  if (cs_peek_ok != 1 || !lock || Py_TYPE(lock) != cs_lock_type) return -1;
  return v->rlock_count == 0 || v->rlock_owner == PyThread_get_thread_ident();
#else
  (void)lock;
  return -1;
#endif
}

/* With `lock` just taken by cs_lock (once per process): whether cs_peek reads it right (held
   by this thread now, its count one less after the release the caller does right after). */
static void cs_peek_check(PyObject* lock) {
#if PY_VERSION_HEX < 0x030D0000
  const cs_rlock_view* v = (const cs_rlock_view*)lock;
  if (cs_peek_ok || Py_TYPE(lock) != cs_lock_type) return;
  cs_peek_count = v->rlock_count;
  cs_peek_ok = (v->rlock_count >= 1 && v->rlock_count < 1000
                && v->rlock_owner == PyThread_get_thread_ident()) ? 2 : -1;
#else
  (void)lock;
#endif
}

static void cs_peek_after(PyObject* lock) {
#if PY_VERSION_HEX < 0x030D0000
  const cs_rlock_view* v = (const cs_rlock_view*)lock;
  if (cs_peek_ok == 2) cs_peek_ok = v->rlock_count == cs_peek_count - 1 ? 1 : -1;
#else
  (void)lock;
#endif
}

static void cs_unlock(PyObject* lock) {
  PyObject* r = PyObject_Vectorcall(cs_lock_rel, &lock, 1, NULL);
  if (!r) PyErr_Clear();
  Py_XDECREF(r);
}

/* What cs_thin_read gathers beyond in[]: the references to drop after the step. */
typedef struct {
  PyObject* keep[2 * CS_MAXTASKS + 2];
  Py_ssize_t nkeep;
} cs_refs;

/* The thin step's full read of the DiffIK's state (its __dict__ d), the inputs into in[]:
   0 when the C step applies as things are, 1 when the full path must run. With `hd`, the
   handle is filled as well (its objects into `own`, a list). */
static int cs_thin_read(PyObject* d, const casadi_real** in, const casadi_real** Hreg,
                        const casadi_real** G, const casadi_real** h, cs_refs* rf,
                        cs_handle* hd, PyObject* own
#if CS_NCOL
                        , PyObject** clim, PyObject** cds
#endif
                        ) {
  PyObject* tds[CS_MAXTASKS];
  PyObject *cs, *tasks, *all, *versions, *prios, *upd, *ws, *zero, *gains, *mus, *robot;
  PyObject *eq, *hreg_o, *pattrs, *clims;
  Py_ssize_t i, j, k = 1, nt;
  cs = cs_get(d, cs_s_cstep);
  if (!cs || !PyTuple_CheckExact(cs) || PyTuple_GET_SIZE(cs) < 7
      || PyTuple_GET_ITEM(cs, 0) != cs_get(d, cs_s_fn)
      || PyTuple_GET_ITEM(cs, 1) != cs_get(d, cs_s_box))
    return 1;
  {
    PyObject** const keys[10] = {&cs_s_tasks, &cs_s_equality, &cs_s_all, &cs_s_versions,
                                 &cs_s_prio, &cs_s_updaters, &cs_s_w, &cs_s_zero, &cs_s_gains,
                                 &cs_s_mus};
    PyObject* lists[10];
    for (i = 0; i < 10; ++i)
      if (!(lists[i] = cs_list(d, *keys[i]))) return 1;
    tasks = lists[0], eq = lists[1], all = lists[2], versions = lists[3], prios = lists[4];
    upd = lists[5], ws = lists[6], zero = lists[7], gains = lists[8], mus = lists[9];
  }
  {
    PyObject* stateful = cs_list(d, cs_s_stateful);
    clims = cs_list(d, cs_s_clims);
    if (!clims || !stateful || PyList_GET_SIZE(clims) != CS_NCOL || PyList_GET_SIZE(stateful))
      return 1;
  }
  robot = cs_get(d, cs_s_robot);
  hreg_o = cs_get(d, cs_s_hreg);
  if (!robot || !hreg_o || cs_get(d, cs_s_per_step) != Py_False) return 1;
  nt = PyList_GET_SIZE(tasks);
  if (PyList_GET_SIZE(eq) || PyList_GET_SIZE(upd) || nt > CS_MAXTASKS
      || PyList_GET_SIZE(all) != nt || PyList_GET_SIZE(versions) != nt
      || PyList_GET_SIZE(prios) != nt || PyList_GET_SIZE(ws) != nt
      || PyList_GET_SIZE(zero) != nt || PyList_GET_SIZE(gains) != nt
      || PyList_GET_SIZE(mus) != nt)
    return 1;
  for (i = 0; i < nt; ++i) { /* DiffIK._stale, its common case */
    PyObject* t = PyList_GET_ITEM(tasks, i);
    PyObject* td;
    if (t != PyList_GET_ITEM(all, i)) return 1;
    td = tds[i] = PyObject_GenericGetDict(t, NULL); /* (NULL: no __dict__, getattr below) */
    if (!td) PyErr_Clear();
    else rf->keep[rf->nkeep++] = td;
    if (!cs_same(t, td, cs_s_version, PyList_GET_ITEM(versions, i), 0)
        || !cs_same(t, td, cs_s_priority, PyList_GET_ITEM(prios, i), 1)
        || !cs_same(t, td, cs_s_per_step, Py_None, 0)) /* its gain is gain, not alpha / dt */
      return 1;
  }
  pattrs = PyTuple_GET_ITEM(cs, 6);
  if (!PyTuple_CheckExact(pattrs) || PyTuple_GET_SIZE(pattrs) != nt) return 1;
  if (hd) {
    memset(hd, 0, sizeof(*hd));
    hd->dict = d, hd->tasks = tasks, hd->eq = eq, hd->cs = cs, hd->robot = robot;
    hd->nt = nt;
    if (PyList_Append(own, tasks) || PyList_Append(own, eq) || PyList_Append(own, cs)
        || PyList_Append(own, robot) || PyList_Append(own, hreg_o))
      return -1;
    for (j = 0; j < CS_NOUTS; ++j) {
      PyObject* o = cs_new_out();
      if (!o || PyList_Append(own, o)) { Py_XDECREF(o); return -1; }
      Py_DECREF(o); /* (own holds it) */
      hd->out[j] = o;
      hd->out_at[j] = PyList_GET_SIZE(own) - 1;
    }
  }
  for (i = 0; i < nt; ++i) { /* DiffIK._args */
    PyObject* t = PyList_GET_ITEM(tasks, i);
    PyObject* pa = PyTuple_GET_ITEM(pattrs, i);
    double gv;
    casadi_real* gp;
    if (hd) {
      hd->task[i] = t;
      hd->pfirst[i] = (int)k;
      if (PyList_Append(own, t)) return -1;
    }
    if (PyTuple_CheckExact(pa) && PyTuple_GET_SIZE(pa) == 2 && PyTuple_GET_ITEM(pa, 0) == t
        && PyTuple_CheckExact(PyTuple_GET_ITEM(pa, 1))) {
      /* the instance attributes its _parameter_values returns as they are */
      PyObject* names = PyTuple_GET_ITEM(pa, 1);
      PyObject* td = tds[i];
      if (!td) return 1;
      if (hd && PyList_Append(own, td)) return -1;
      for (j = 0; j < PyTuple_GET_SIZE(names); ++j) {
        PyObject* x = cs_get(td, PyTuple_GET_ITEM(names, j));
        if (k >= CS_NIN || !x) return 1;
        in[k] = cs_vector(x, CS_NUMEL[k]);
        if (!in[k]) return 1;
        if (hd) hd->kdict[k] = td, hd->key[k] = PyTuple_GET_ITEM(names, j);
        ++k;
      }
    } else {
      PyObject* pv = PyObject_CallMethodOneArg(t, cs_s_params, robot);
      if (!pv) { PyErr_Clear(); return 1; }
      rf->keep[rf->nkeep++] = pv;
      if (!PyList_CheckExact(pv)) return 1;
      if (hd) hd->pcall[i] = t, ++hd->ncall;
      for (j = 0; j < PyList_GET_SIZE(pv); ++j) {
        if (k >= CS_NIN) return 1;
        in[k] = cs_vector(PyList_GET_ITEM(pv, j), CS_NUMEL[k]);
        if (!in[k]) return 1;
        ++k;
      }
    }
    if (k + 4 > CS_NIN) return 1;
    if (cs_float_attr(t, tds[i], cs_s_gain, &gv)) return 1;
    in[k] = cs_vector(PyList_GET_ITEM(ws, i), CS_NUMEL[k]);
    in[k + 1] = cs_vector(PyList_GET_ITEM(zero, i), CS_NUMEL[k + 1]);
    gp = (casadi_real*)cs_vector(PyList_GET_ITEM(gains, i), 1);
    in[k + 2] = gp;
    in[k + 3] = cs_vector(PyList_GET_ITEM(mus, i), 1);
    if (!in[k] || !in[k + 1] || !gp || !in[k + 3]
        || !PyArray_ISWRITEABLE((PyArrayObject*)PyList_GET_ITEM(gains, i)))
      return 1;
    gp[0] = gv; /* as _args: g[0] = t.gain */
    if (hd) {
      hd->gp[i] = gp, hd->gv[i] = gv;
      for (j = 0; j < 4; ++j) {
        hd->in[k + j] = in[k + j];
        if (PyList_Append(own, PyList_GET_ITEM(j == 0 ? ws : j == 1 ? zero : j == 2 ? gains
                                               : mus, i)))
          return -1;
      }
    }
    k += 4;
  }
#if CS_NCOL /* the CollisionLimits' inputs (cstep_rows.c) */
  if (cs_col_inputs(d, robot, clims, cs_get(d, cs_s_lim_versions), in, &k, clim, cds))
    return 1;
#endif
  if (k != CS_NIN) return 1;
  if (cs_qp_data(hreg_o, PyTuple_GET_ITEM(cs, 3), PyTuple_GET_ITEM(cs, 4), Hreg, G, h))
    return 1;
  if (hd) hd->Hreg = *Hreg, hd->G = *G, hd->h = *h;
  return 0;
}

/* The inputs from a handle still valid (see cs_handle): 0, or 1 (then the full read). */
static int cs_thin_fast(const cs_handle* hd, const casadi_real** in, cs_refs* rf) {
  Py_ssize_t i, j, k;
  if (PyList_GET_SIZE(hd->tasks) != hd->nt || PyList_GET_SIZE(hd->eq)) return 1;
  for (i = 0; i < hd->nt; ++i)
    if (PyList_GET_ITEM(hd->tasks, i) != hd->task[i]) return 1;
  memcpy(in + 1, hd->in + 1, sizeof(hd->in) - sizeof(hd->in[0])); /* (in[0]: q) */
  for (k = 1; k < CS_NIN; ++k)
    if (hd->key[k]) {
      in[k] = cs_vector(cs_get(hd->kdict[k], hd->key[k]), CS_NUMEL[k]);
      if (!in[k]) return 1;
    }
  for (i = 0; i < hd->nt; ++i) {
    *hd->gp[i] = hd->gv[i];
    if (hd->pcall[i]) { /* its _parameter_values, called as _args calls it */
      PyObject* pv = PyObject_CallMethodOneArg(hd->pcall[i], cs_s_params, hd->robot);
      if (!pv) { PyErr_Clear(); return 1; }
      rf->keep[rf->nkeep++] = pv;
      k = hd->pfirst[i];
      if (!PyList_CheckExact(pv) || k + PyList_GET_SIZE(pv) + 4 > CS_NIN) return 1;
      for (j = 0; j < PyList_GET_SIZE(pv); ++j, ++k) {
        in[k] = cs_vector(PyList_GET_ITEM(pv, j), CS_NUMEL[k]);
        if (!in[k] || hd->in[k] || hd->key[k]) return 1; /* (its inputs' count unchanged) */
      }
      if (!hd->in[k]) return 1;
    }
  }
  return 0;
}

/* thin(ik, q, dt) -> (CS_N,) array, or None: the whole DiffIK.step in one call.

   Holds ik._lock while it runs (taken without waiting: None when another thread holds it).
   Reads the DiffIK's own state (its __dict__, through its handle where it has a valid one,
   see cs_handle): None unless its C step is this one and still bound to its task function
   and box, no task changed in structure since the build (identity, _version, priority), no
   task has an update(q) hook, there are no hard tasks, q is a finite float64 (CS_N,) array
   and dt a finite float > 0. The task inputs are those DiffIK._args builds (each task's
   _parameter_values, weights, zero feed-forward, gain, LM damping); the gains are written
   into the DiffIK's gain buffers as _args writes them. A gain per step (the DiffIK's
   gain_per_step, a task's gain_per_step), velocity-dependent terms (_stateful) and
   configuration limits other than CollisionLimits go the full way. */
static PyObject* CS_THIN_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  const casadi_real* in[CS_NIN];
  cs_refs rf;
  PyObject *d = 0, *hobj, *lock = 0, *out = 0, *ret = Py_None, *own = 0;
  cs_handle* hd = 0;
#if CS_NCOL
  PyObject *clim[CS_NCOL], *cds[CS_NCOL] = {0};
#endif
  PyArrayObject* qa;
  const casadi_real *Hreg, *G = 0, *h = 0;
  double dt, acc = 0.0;
  Py_ssize_t i;
  int r, locked = 0;
  (void)self;
  rf.nkeep = 0;
  if (nargs != 3 || !dk_quadprog || !PyFloat_CheckExact(args[2])) Py_RETURN_NONE;
  if (!cs_s_cstep && cs_intern()) return NULL;
  dt = PyFloat_AS_DOUBLE(args[2]);
  if (!(dt > 0.0) || !isfinite(dt)) Py_RETURN_NONE;
  if (!PyArray_CheckExact(args[1])) Py_RETURN_NONE;
  qa = (PyArrayObject*)args[1];
  if (PyArray_TYPE(qa) != NPY_DOUBLE || !PyArray_ISCARRAY_RO(qa) || !PyArray_ISNOTSWAPPED(qa)
      || PyArray_NDIM(qa) != 1 || PyArray_DIM(qa, 0) != CS_N)
    Py_RETURN_NONE;
  in[0] = (const casadi_real*)PyArray_DATA(qa);
  for (i = 0; i < CS_N; ++i) acc += in[0][i] * 0x1p-600;
  if (!isfinite(acc)) Py_RETURN_NONE;
  d = PyObject_GenericGetDict(args[0], NULL);
  if (!d) { PyErr_Clear(); Py_RETURN_NONE; }
  hobj = cs_get(d, cs_s_handle);
  if (!CS_NCOL && cs_epoch && hobj && PyTuple_CheckExact(hobj) && PyTuple_GET_SIZE(hobj) == 2
      && PyByteArray_CheckExact(PyTuple_GET_ITEM(hobj, 0))
      && PyByteArray_GET_SIZE(PyTuple_GET_ITEM(hobj, 0)) == (Py_ssize_t)sizeof(cs_handle)) {
    hd = (cs_handle*)PyByteArray_AS_STRING(PyTuple_GET_ITEM(hobj, 0));
    if (hd->epoch != *cs_epoch || hd->dict != d || hd->lib != (const void*)&cs_work_1) hd = 0;
  }
  if (hd && cs_get(d, cs_s_tasks) != hd->tasks) hd = 0; /* (ik._tasks assigned) */
  lock = hd ? hd->lock : cs_get(d, cs_s_lock);
  {
    int take = !hd || hd->ncall;
    if (!take) { /* no Python code runs: the lock free (or ours) is enough */
      int p = cs_peek(lock);
      if (p == 0) goto done;
      take = p < 0;
    }
    if (take) {
      if (cs_lock(lock) != 1) goto done;
      locked = 1;
      cs_peek_check(lock);
    }
  }
  if (hd) {
    if (cs_thin_fast(hd, in, &rf)) goto done; /* (a list changed in place, a bad target) */
    Hreg = hd->Hreg, G = hd->G, h = hd->h;
  } else {
    PyObject* ba = 0;
    int bad;
    if (!CS_NCOL && cs_epoch) { /* a new handle (the old one, if any, dropped) */
      if (hobj && PyDict_DelItem(d, cs_s_handle)) { ret = 0; goto done; }
      ba = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(cs_handle));
      own = PyList_New(0);
      if (!ba || !own) { Py_XDECREF(ba); ret = 0; goto done; }
      hd = (cs_handle*)PyByteArray_AS_STRING(ba);
    }
    bad = cs_thin_read(d, in, &Hreg, &G, &h, &rf, hd, own
#if CS_NCOL
                       , clim, cds
#endif
                       );
    if (bad < 0) { Py_XDECREF(ba); ret = 0; goto done; }
    if (bad) { Py_XDECREF(ba); goto done; }
    if (hd) {
      PyObject* tup;
      hd->lock = lock; /* (not NULL: taken above) */
      hd->lib = &cs_work_1;
      if (PyList_Append(own, lock)) { Py_DECREF(ba); ret = 0; goto done; }
      hd->epoch = *cs_epoch;
      tup = PyTuple_Pack(2, ba, own);
      Py_DECREF(ba);
      if (!tup || PyDict_SetItem(d, cs_s_handle, tup)) { Py_XDECREF(tup); ret = 0; goto done; }
      Py_DECREF(tup);
    }
  }
  out = hd ? cs_out(hd->out, hd->out_at, &hd->out_next, own ? own : PyTuple_GET_ITEM(hobj, 1))
           : cs_new_out();
  if (!out) { ret = 0; goto done; }
  {
    long long t0 = cs_clock_on ? cs_now() : 0;
    r = cs_solve(in, 1.0 / dt, Hreg, G, h, &cs_work_1);
#if CS_NCOL
    if (r == 2) r = cs_col_step(in, dt, Hreg, G, h, &cs_work_1);
#endif
    if (cs_clock_on) cs_clock_ns += cs_now() - t0, ++cs_clock_calls;
  }
  if (r) { Py_CLEAR(out); goto done; }
  memcpy(PyArray_DATA((PyArrayObject*)out), cs_work_1.x, sizeof(cs_work_1.x));
#if CS_NCOL
  if (cs_col_finish(clim, cds)) { Py_CLEAR(out); ret = 0; goto done; }
#endif
  if (cs_set_previous(d, (const casadi_real*)PyArray_DATA((PyArrayObject*)out))) {
    Py_CLEAR(out);
    ret = 0;
    goto done;
  }
  ret = out;
done:
#if CS_NCOL
  cs_col_release(cds);
#endif
  if (locked) {
    cs_unlock(lock);
    cs_peek_after(lock);
  }
  for (i = 0; i < rf.nkeep; ++i) Py_DECREF(rf.keep[i]);
  Py_XDECREF(own);
  Py_XDECREF(d);
  if (ret == Py_None) Py_INCREF(Py_None);
  return ret;
}

/* batch(inputs: list, Q (N, CS_N), dt_inv, Hreg, G, h, tk: int, targets (N, 4, 4) or None,
   workers: int[, limits: tuple, dt: float]) -> (V (N, CS_N), status (N,) int8) or None;
   the GIL is released meanwhile. With CollisionLimits (their tuple and the period last:
   their settings read once for the batch), each thread screens its rows with its own
   certificates (cstep_screen.c) and solves a row with a pair near as the single step
   does (cs_col_step, its own buffers); a row that step declines has status 1 (the caller
   runs that row's step). */
static PyObject* CS_BATCH_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  const casadi_real* in[CS_NIN];
  const casadi_real *Q, *Hreg, *G = 0, *h = 0, *targets = 0;
  PyArrayObject* qa;
  PyObject *V, *S;
  npy_intp dims[2];
  double dt_inv, dt;
  long n, tk, workers;
  Py_ssize_t i;
#if CS_NCOL
  cs_col_settings set; /* (the limits' settings for this batch's threads) */
  const void* setp = &set;
#else
  const void* setp = 0;
#endif
  (void)self;
  if (nargs != 9 + 2 * (CS_NCOL > 0) || !PyList_CheckExact(args[0]) || PyList_GET_SIZE(args[0]) != CS_NIN
      || !PyFloat_CheckExact(args[2]) || !PyLong_CheckExact(args[6])
      || !PyLong_CheckExact(args[8]) || !dk_quadprog || !PyArray_CheckExact(args[1]))
    Py_RETURN_NONE;
  for (i = 1; i < CS_NIN; ++i) {
    in[i] = cs_vector(PyList_GET_ITEM(args[0], i), CS_NUMEL[i]);
    if (!in[i]) Py_RETURN_NONE;
  }
  qa = (PyArrayObject*)args[1];
  if (PyArray_TYPE(qa) != NPY_DOUBLE || !PyArray_ISCARRAY_RO(qa) || !PyArray_ISNOTSWAPPED(qa)
      || PyArray_NDIM(qa) != 2 || PyArray_DIM(qa, 1) != CS_N)
    Py_RETURN_NONE;
  n = (long)PyArray_DIM(qa, 0);
  Q = (const casadi_real*)PyArray_DATA(qa);
  in[0] = Q;
  dt_inv = PyFloat_AS_DOUBLE(args[2]);
  if (cs_qp_data(args[3], args[4], args[5], &Hreg, &G, &h)) Py_RETURN_NONE;
  tk = PyLong_AsLong(args[6]);
  workers = PyLong_AsLong(args[8]);
  if (args[7] != Py_None) {
    targets = cs_vector(args[7], 16 * (npy_intp)n);
    if (!targets || tk < 1 || tk >= CS_NIN || CS_NUMEL[tk] != 16) Py_RETURN_NONE;
  }
  dt = 1.0 / dt_inv;
#if CS_NCOL /* args[9]: the DiffIK's CollisionLimits, their settings read for the batch;
               args[10]: dt (the rows' rates: gain / dt, as the single step's) */
  if (!PyFloat_CheckExact(args[10])) Py_RETURN_NONE;
  dt = PyFloat_AS_DOUBLE(args[10]);
  {
    PyObject *clim[CS_NCOL], *cds[CS_NCOL] = {0};
    int bad = cs_col_limits(args[9], 0, clim, cds);
    cs_col_release(cds);
    if (bad) Py_RETURN_NONE;
    set = cs_col_set;
  }
#endif
  dims[0] = n;
  dims[1] = CS_N;
  V = PyArray_ZEROS(2, dims, NPY_DOUBLE, 0);
  S = PyArray_ZEROS(1, dims, NPY_INT8, 0);
  if (!V || !S) { Py_XDECREF(V); Py_XDECREF(S); return NULL; }
  Py_BEGIN_ALLOW_THREADS
  cs_batch(in, Q, targets, (int)tk, n, dt_inv, dt, Hreg, G, h,
           (casadi_real*)PyArray_DATA((PyArrayObject*)V),
           (signed char*)PyArray_DATA((PyArrayObject*)S), (int)workers, setp);
  Py_END_ALLOW_THREADS
  return Py_BuildValue("(NN)", V, S);
}
/* ---- the pose tasks' target setter and the DiffIK's own step, in C ----

   Python functions these entry points fall back to (CS_PY_BIND, once per library): the
   Python setters of _PoseTask.target (tasks/frame.py _set_target) and PostureTask.q_ref
   (tasks/joint.py _set_q_ref), which check every other input and raise their errors. */
static PyObject *cs_py_set_target, *cs_py_set_q_ref, *cs_s_T_d, *cs_s_q_ref;

/* bind_python(set_target, set_q_ref): the Python setters the C ones fall back to. */
PyObject* CS_PY_BIND(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  (void)self;
  if (nargs != 2 || !PyCallable_Check(args[0]) || !PyCallable_Check(args[1])) {
    PyErr_SetString(PyExc_TypeError, "bind_python(set_target, set_q_ref): the Python setters");
    return NULL;
  }
  if (!cs_s_T_d && !(cs_s_T_d = PyUnicode_InternFromString("_T_d"))) return NULL;
  if (!cs_s_q_ref && !(cs_s_q_ref = PyUnicode_InternFromString("_q_ref"))) return NULL;
  Py_INCREF(args[0]);
  Py_XSETREF(cs_py_set_target, args[0]);
  Py_INCREF(args[1]);
  Py_XSETREF(cs_py_set_q_ref, args[1]);
  Py_RETURN_NONE;
}

/* task.<key> = a float64 array of the given shape holding v (n entries), as a setter stores
   it: written into the array the task's __dict__ holds under `key` where no one else can see
   it (the dict holds its only reference; a float64 C-contiguous array of that shape owning
   its data, writeable, no view, no weak reference), else as a new array. 0, 1 when the task
   has no plain __dict__ entry for it (then the Python setter runs), -1 with an exception
   set (no memory). */
static int cs_store(PyObject* task, PyObject* key, const double* v, int nd,
                    const npy_intp* dims) {
  npy_intp n = nd == 2 ? dims[0] * dims[1] : dims[0];
  PyObject *d, *old;
  int err = 0;
  if (_PyType_Lookup(Py_TYPE(task), key)) return 1; /* (a class attribute of that name) */
  d = PyObject_GenericGetDict(task, NULL);
  if (!d) {
    PyErr_Clear();
    return 1;
  }
  old = cs_get(d, key);
  if (old && Py_REFCNT(old) == 1 && cs_vector(old, n) && PyArray_NDIM((PyArrayObject*)old) == nd
      && PyArray_DIM((PyArrayObject*)old, 0) == dims[0]
      && PyArray_CHKFLAGS((PyArrayObject*)old, NPY_ARRAY_OWNDATA | NPY_ARRAY_WRITEABLE)
      && !PyArray_BASE((PyArrayObject*)old) && !((PyArrayObject_fields*)old)->weakreflist) {
    if (n) memcpy(PyArray_DATA((PyArrayObject*)old), v, (size_t)n * sizeof(double));
  } else {
    PyObject* arr = PyArray_SimpleNew(nd, (npy_intp*)dims, NPY_DOUBLE);
    if (!arr) {
      err = -1;
    } else {
      if (n) memcpy(PyArray_DATA((PyArrayObject*)arr), v, (size_t)n * sizeof(double));
      err = PyDict_SetItem(d, key, arr) ? -1 : 0;
      Py_DECREF(arr);
    }
  }
  Py_DECREF(d);
  return err;
}

/* set_target(task, value): _PoseTask.target's setter (cstep.py installs it as the property's
   fset). A float64 (4, 4) array (any strides, native byte order) that cs_rigid takes -- the
   check of the Python setter's fast path, _fast_pose, the same products in the same order --
   is stored as task._T_d (cs_store: in place where no one else can see it). Everything else
   (lists, other dtypes or shapes, a position, a -0.0 in the last row, a pose the check does
   not take, a task whose _T_d is not a plain instance attribute) goes to the Python setter:
   its check in full, its errors. Like the Python setter, it does not count in MUTATIONS (the
   step reads the target anew). */
PyObject* CS_SET_TARGET_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  (void)self;
  if (!cs_py_set_target) {
    PyErr_SetString(PyExc_RuntimeError, "set_target: bind_python was not called");
    return NULL;
  }
  if (nargs == 2 && PyArray_CheckExact(args[1])) {
    PyArrayObject* a = (PyArrayObject*)args[1];
    double T[16];
    if (PyArray_TYPE(a) == NPY_DOUBLE && PyArray_NDIM(a) == 2 && PyArray_DIM(a, 0) == 4
        && PyArray_DIM(a, 1) == 4 && PyArray_ISALIGNED(a) && PyArray_ISNOTSWAPPED(a)) {
      const char* p = (const char*)PyArray_DATA(a);
      npy_intp s0 = PyArray_STRIDE(a, 0), s1 = PyArray_STRIDE(a, 1);
      const npy_intp dims[2] = {4, 4};
      int i, j, r;
      for (i = 0; i < 4; ++i)
        for (j = 0; j < 4; ++j) T[4 * i + j] = *(const double*)(p + i * s0 + j * s1);
      if (cs_rigid(T)) {
        r = cs_store(args[0], cs_s_T_d, T, 2, dims);
        if (r < 0) return NULL;
        if (!r) Py_RETURN_NONE;
      }
    }
  }
  return PyObject_Vectorcall(cs_py_set_target, args, (size_t)nargs, NULL);
}

/* set_q_ref(task, value): PostureTask.q_ref's (and .target's) setter. A float64 1-D array
   (any stride, native byte order) of finite entries whose sum is finite (the Python fast
   path's check) is stored as task._q_ref (cs_store); everything else goes to the Python
   setter. */
PyObject* CS_SET_QREF_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  (void)self;
  if (!cs_py_set_q_ref) {
    PyErr_SetString(PyExc_RuntimeError, "set_q_ref: bind_python was not called");
    return NULL;
  }
  if (nargs == 2 && PyArray_CheckExact(args[1])) {
    PyArrayObject* a = (PyArrayObject*)args[1];
    if (PyArray_TYPE(a) == NPY_DOUBLE && PyArray_NDIM(a) == 1 && PyArray_DIM(a, 0) >= 1
        && PyArray_DIM(a, 0) <= 64 && PyArray_ISALIGNED(a) && PyArray_ISNOTSWAPPED(a)) {
      double v[64], sum = 0.0;
      const char* p = (const char*)PyArray_DATA(a);
      npy_intp n = PyArray_DIM(a, 0), st = PyArray_STRIDE(a, 0), i;
      int r;
      for (i = 0; i < n; ++i) sum += v[i] = *(const double*)(p + i * st);
      if (isfinite(sum)) { /* (NaN for a NaN or inf entry, or an overflow: checked in full) */
        r = cs_store(args[0], cs_s_q_ref, v, 1, &n);
        if (r < 0) return NULL;
        if (!r) Py_RETURN_NONE;
      }
    }
  }
  return PyObject_Vectorcall(cs_py_set_q_ref, args, (size_t)nargs, NULL);
}

/* ik.step as an attribute of the DiffIK itself (cstep.py bound_step): `self` is the tuple
   (ik, DiffIK.step, DiffIK._step_full). step(q, dt) calls ik._cstep's thin step (the fifth
   entry, whichever library it is in: the DiffIK may have changed since) and, where it says
   None, ik._step_full(q, dt) -- DiffIK.step's own path after its thin step; any other call
   (feedforward=, other arguments) is DiffIK.step's, as it is, with its errors. */
static PyObject* cs_bound_step(PyObject* self, PyObject* const* args, size_t nargsf,
                               PyObject* kwnames) {
  PyObject* ik = PyTuple_GET_ITEM(self, 0);
  Py_ssize_t n = PyVectorcall_NARGS(nargsf);
  Py_ssize_t nk = kwnames ? PyTuple_GET_SIZE(kwnames) : 0, i;
  PyObject* a[8];
  PyObject* r;
  if (n == 2 && !nk) {
    PyObject* d = PyObject_GenericGetDict(ik, NULL);
    PyObject* thin = 0;
    a[0] = ik, a[1] = args[0], a[2] = args[1];
    if (!d) return NULL;
    if (!cs_s_cstep && cs_intern()) { Py_DECREF(d); return NULL; }
    {
      PyObject* cs = cs_get(d, cs_s_cstep);
      if (cs && PyTuple_CheckExact(cs) && PyTuple_GET_SIZE(cs) > 5) {
        thin = PyTuple_GET_ITEM(cs, 5);
        Py_INCREF(thin); /* (the step may replace ik._cstep) */
      }
    }
    Py_DECREF(d);
    if (thin && thin != Py_None) {
      r = PyObject_Vectorcall(thin, a, 3, NULL);
      Py_DECREF(thin);
      if (r != Py_None) return r; /* the answer, or NULL: an error */
      Py_DECREF(r);
    } else {
      Py_XDECREF(thin);
    }
    return PyObject_Vectorcall(PyTuple_GET_ITEM(self, 2), a, 3, NULL);
  }
  if (n + nk + 1 > 8) { /* (no step takes that many: DiffIK.step says so) */
    PyObject* t = PyTuple_New(n + 1);
    if (!t) return NULL;
    Py_INCREF(ik);
    PyTuple_SET_ITEM(t, 0, ik);
    for (i = 0; i < n; ++i) {
      Py_INCREF(args[i]);
      PyTuple_SET_ITEM(t, i + 1, args[i]);
    }
    r = PyObject_Call(PyTuple_GET_ITEM(self, 1), t, NULL);
    Py_DECREF(t);
    return r;
  }
  a[0] = ik;
  for (i = 0; i < n + nk; ++i) a[i + 1] = args[i];
  return PyObject_Vectorcall(PyTuple_GET_ITEM(self, 1), a, (size_t)(n + 1), kwnames);
}

static PyMethodDef cs_bound_def = {"step", (PyCFunction)(void (*)(void))cs_bound_step,
                                   METH_FASTCALL | METH_KEYWORDS, NULL};
static PyObject* cs_bound_doc; /* (kept: cs_bound_def's doc points into it) */

/* bound(ik, step, step_full, doc: str) -> the builtin step of ik (see cs_bound_step); `doc`
   (its text signature and docstring) is read at the first call of the library. */
PyObject* CS_BOUND_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  PyObject *t, *f;
  (void)self;
  if (nargs != 4 || !PyCallable_Check(args[1]) || !PyCallable_Check(args[2])
      || !PyUnicode_Check(args[3])) {
    PyErr_SetString(PyExc_TypeError, "bound(ik, step, step_full, doc)");
    return NULL;
  }
  if (!cs_bound_doc) {
    const char* doc = PyUnicode_AsUTF8(args[3]);
    if (!doc) return NULL;
    Py_INCREF(args[3]);
    cs_bound_doc = args[3];
    cs_bound_def.ml_doc = doc;
  }
  t = PyTuple_Pack(3, args[0], args[1], args[2]);
  if (!t) return NULL;
  f = PyCFunction_NewEx(&cs_bound_def, t, NULL);
  Py_DECREF(t);
  return f;
}
#endif
