/* The collision rows of the compiled DiffIK step (optik.CollisionLimit, issue 22).
 *
 * Follows cstep.c when the DiffIK has CollisionLimits (cstep_screen.c precedes it). A step
 * whose screen finds a pair near (cs_solve returns 2) is solved here when every near limit
 * has geometry="capsules": the rows are the capsule bounds below the influence distance and
 * their gradients (the limit's compiled capsule-row function, called here through
 * cs_col_rows_eval, which cstep.py writes), d_dot = w^T J per capsule pair as
 * Proximity.capsule_rows computes them, the right-hand side that of CollisionLimit._fill
 * (barrier: gain / dt (d - margin); damper: gain (d - margin) / (influence - margin)),
 * appended to the constant rows; one DAQP solve with however many rows there are. A limit
 * with geometry="exact" is taken so too when the pairs near are all pairs its capsules
 * measure exactly (Proximity.capsule_exact: the rows of CollisionLimit._exact_rows, those
 * capsule pairs only); any other near limit (coal's exact distances) returns 1: the Python
 * path runs that step.
 *
 * After a step solved in C, each limit's `last` is what the Python step leaves: None when no
 * pair was near, else the NearPairs of its rows (CollisionLimit._rows_from_c). */

/* (the limits' settings: cs_col_settings, cstep_screen.c; the QP's and the rows' buffers: cs_col_buf, cstep_screen.c; the single steps' is
   cs_col_buf_1, each batch thread has its own) */

/* The capsule-row functions of the limits with geometry="capsules" (each in its own
   library: (q, obstacles) -> (v, W, J), row-major) and their work arrays, bound by cstep.py. */
typedef int (*cs_col_rows_t)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*);
static cs_col_rows_t cs_col_rows_fn[CS_NCOL];

int CS_COL_BIND(int j, void* fn, void* iw, void* w, long niw, long nw) {
  if (j < 0 || j >= CS_NCOL) return 1;
  cs_col_rows_fn[j] = (cs_col_rows_t)fn;
  cs_col_buf_1.iw[j] = (casadi_int*)iw;
  cs_col_buf_1.w[j] = (casadi_real*)w;
  cs_col_rows_niw[j] = niw;
  cs_col_rows_nw[j] = nw;
  return 0;
}

static int cs_col_rows_eval(int j, const casadi_real** in, casadi_real** out, cs_col_buf* b) {
  return cs_col_rows_fn[j] ? cs_col_rows_fn[j](in, out, b->iw[j], b->w[j]) : 1;
}

/* Whether a pair of a limit that its capsule rows do not measure exactly (its table's take
   false: a cylinder or a mesh obstacle, a link of boxes, ... with geometry="exact"; a box
   obstacle is measured exactly, Proximity's exact capsule-box distance) is closer than
   the influence by the screen's
   bound (cs_col_pair): its step then goes the Python way (coal's distances). cert: the
   limit's certificate (its scene's table, as its screen just read it), F: the frames' poses
   of the limit, p: its obstacles' parameters. */
static int cs_col_inexact_near(const cs_col_cert_t* cert, const casadi_real* F,
                               const casadi_real* p, casadi_real influence) {
  const cs_col_t* c = &cert->c;
  casadi_real centre[3 * CS_COL_MAXL], ends[6 * CS_COL_MAXC], obj[4 * CS_COL_MAXO];
  signed char have[CS_COL_MAXL];
  int i, near = 0;
  for (i = 0; i < c->nl; ++i) have[i] = 0;
  cs_col_objects(c, p, obj);
  for (i = 0; i < c->npair; ++i) {
    if (cert->take[i]) continue;
    cs_col_pair(c, i, F, p, obj, centre, ends, have, influence, &near);
    if (near) return 1;
  }
  return 0;
}

/* The state at which cs_col_step last handed a step to the Python path: its q, each limit's
   influence and obstacles. That decision depends on nothing else (the screen's and
   cs_col_inexact_near's bounds), so the step call that follows a declined thin step at the
   same state (DiffIK.step: the thin step, then _command's step call; the obstacles: their
   slots and the stamp of their table) declines at once
   instead of evaluating the tasks and the screen a second time (cs_col_declined). */
static struct {
  int set;
  casadi_real q[CS_N], influence[CS_NCOL], p[CS_NCOL][CS_COL_OBST * CS_COL_MAXO + 1];
} cs_col_memo;

static void cs_col_remember(const casadi_real** in) {
  int j;
  memcpy(cs_col_memo.q, in[0], sizeof(cs_col_memo.q));
  for (j = 0; j < CS_NCOL; ++j) {
    cs_col_memo.influence[j] = cs_col_set.influence[j];
    memcpy(cs_col_memo.p[j], in[CS_COL[j].pin], sizeof(casadi_real) * (CS_COL[j].head + 1));
  }
  cs_col_memo.set = 1;
}

/* Whether the step at `in` (the limits' influences read) is the one last declined (the
   memo is used once). */
static int cs_col_declined(const casadi_real** in) {
  int j;
  if (!cs_col_memo.set) return 0;
  cs_col_memo.set = 0;
  if (memcmp(cs_col_memo.q, in[0], sizeof(cs_col_memo.q))) return 0;
  for (j = 0; j < CS_NCOL; ++j)
    if (!(cs_col_memo.influence[j] == cs_col_set.influence[j])
        || memcmp(cs_col_memo.p[j], in[CS_COL[j].pin], sizeof(casadi_real) * (CS_COL[j].head + 1)))
      return 0;
  return 1;
}

/* The step of a screen that found a pair near (right after cs_solve returned 2 on the same
   k: its tasks' outputs are used as they are), with the rows in the QP: 0 with the clipped
   answer in k->x; 1 when the Python path must run. */
static int cs_col_step(const casadi_real** in, casadi_real dt, const casadi_real* Hreg,
                       const casadi_real* G, const casadi_real* h, cs_work* k) {
  const casadi_real* arg[2];
  casadi_real* res[CS_NOUT];
  casadi_real dt_inv = 1.0 / dt;
  DAQPProblem qp;
  DAQPResult r;
  cs_col_buf* b = k->buf ? k->buf : &cs_col_buf_1;
  const cs_col_settings* set = k->col.set ? k->col.set : &cs_col_set;
  int i, j, m = CS_M;
  for (j = 0; j < CS_NCOL; ++j) { /* coal's distances (or a table not taken): Python */
    const cs_col_cert_t* ct = k->col.cert + j;
    if (k->col.near[j] && (!CS_COL_ROWS[j] || !ct->valid || (ct->mixed && cs_col_inexact_near(
            ct, k->e + CS_COL[j].fout, in[CS_COL[j].pin], set->influence[j])))) {
      if (b == &cs_col_buf_1) cs_col_remember(in); /* (a batch thread: nothing kept) */
      return 1;
    }
  }
  /* (k->H, k->c and k->e: the tasks as cs_solve evaluated them, just before its screen) */
  arg[0] = in[0];
  arg[1] = &dt_inv;
  res[0] = b->bl;
  res[1] = b->bu;
  if (CS_BOX_RM(arg, res, k->iw, k->w)) return 1;
  for (i = 0; i < CS_N; ++i)
    if (b->bl[i] > CS_HUGE || b->bu[i] < -CS_HUGE) return 1;
  for (i = 0; i < CS_N * CS_N; ++i) k->H[i] += Hreg[i];
  if (CS_M) memcpy(b->A, G, sizeof(casadi_real) * CS_M * CS_N);
  for (i = 0; i < CS_M; ++i) b->bu[CS_N + i] = h[i];
  for (j = 0; j < CS_NCOL; ++j) {
    const cs_col_form_t* f = set->form + j;
    const cs_col_cert_t* ct = k->col.cert + j;
    casadi_real infl = set->influence[j];
    int ncp = ct->ncp, p, e, s, d;
    const int* frame = CS_COL_EFRAME[j];
    casadi_real rate = f->barrier ? f->gain / dt : 0.0;
    b->nact[j] = 0;
    if (!k->col.near[j]) continue;
    arg[0] = in[0];
    arg[1] = in[CS_COL[j].pin];
    res[0] = b->v;
    res[1] = b->W;
    res[2] = b->J;
    if (cs_col_rows_eval(j, arg, res, b)) return 1;
    for (p = 0; p < ncp; ++p) {
      const int* cp = ct->cp + 6 * p; /* (body pair, its 4 ends, its row of the function) */
      casadi_real* row;
      casadi_real gap, v = b->v[cp[5]];
      if (!(v < infl) || !ct->take[cp[0]]) continue; /* (as _exact_rows keeps) */
      row = b->A + (long)m * CS_N;
      for (d = 0; d < CS_N; ++d) row[d] = 0.0;
      for (s = 0; s < 4; ++s) { /* sum over its ends of w_e^T J_frame(e) */
        const casadi_real* w = b->W + 24 * cp[5] + 6 * s;
        const casadi_real* J;
        if (cp[1 + s] < 0) continue;
        J = b->J + 6 * CS_N * frame[cp[1 + s]];
        for (e = 0; e < 6; ++e)
          for (d = 0; d < CS_N; ++d) row[d] += w[e] * J[e * CS_N + d];
      }
      for (d = 0; d < CS_N; ++d) row[d] = -row[d];
      gap = v - f->margin;
      b->bu[CS_N + m] = f->barrier ? rate * gap : f->gain * gap / (infl - f->margin);
      b->act[j][b->nact[j]] = p;
      b->bound[j][b->nact[j]++] = v;
      ++m;
    }
  }
  for (i = 0; i < m; ++i) b->bl[CS_N + i] = -INFINITY;
  memset(b->sense, 0, sizeof(b->sense));
  qp.n = CS_N;
  qp.m = CS_N + m;
  qp.ms = CS_N;
  qp.H = k->H;
  qp.f = k->c;
  qp.A = m ? b->A : 0;
  qp.bupper = b->bu;
  qp.blower = b->bl;
  qp.sense = b->sense;
  qp.break_points = 0;
  qp.nh = 0;
  qp.problem_type = 0;
  memset(&r, 0, sizeof(r));
  r.x = k->x;
  r.lam = b->lam;
  dk_quadprog(&r, &qp, &dk_defaults);
  if (r.exitflag != 1 && r.exitflag != 2) return 1;
  for (i = 0; i < CS_N; ++i) {
    casadi_real v = k->x[i];
    if (!(v >= -CS_HUGE && v <= CS_HUGE)) return 1;
  }
  for (i = 0; i < CS_N; ++i) {
    casadi_real v = k->x[i];
    v = v < b->bl[i] ? b->bl[i] : v;
    k->x[i] = v > b->bu[i] ? b->bu[i] : v;
  }
  return 0;
}

#ifdef OPTIK_EXTENSION
static PyObject *cs_col_s_influence, *cs_col_s_margin, *cs_col_s_gain, *cs_col_s_form,
    *cs_col_s_last, *cs_col_s_params, *cs_col_s_from_c, *cs_col_s_barrier;

static int cs_col_intern(void) {
  PyObject** const vars[8] = {&cs_col_s_influence, &cs_col_s_margin, &cs_col_s_gain,
                              &cs_col_s_form, &cs_col_s_last, &cs_col_s_params,
                              &cs_col_s_from_c, &cs_col_s_barrier};
  static const char* const names[8] = {"influence", "margin", "gain", "form", "last",
                                       "_params", "_rows_from_c", "barrier"};
  int i;
  for (i = 0; i < 8; ++i)
    if (!(*vars[i] = PyUnicode_InternFromString(names[i]))) return 1;
  return 0;
}

/* What the C step last read of each limit's __dict__, kept while that dict is unchanged:
   CPython before 3.12 gives every dict a version tag (PEP 509) that changes with each
   modification of it, so an equal tag on the same dict means the same entries (the
   settings, _version, _params, _robot, last) and nothing is looked up again. Later
   versions read the entries at every step. */
#if PY_VERSION_HEX < 0x030C0000
#define CS_COL_TAG(d) (((PyDictObject*)(d))->ma_version_tag)
#else
#define CS_COL_TAG(d) ((uint64_t)0)
#endif
typedef struct {
  PyObject* dict;           /* (borrowed: compared, never used) */
  uint64_t tag;             /* its version tag when read */
  PyObject *version, *params, *robot; /* as read (borrowed from the dict: alive while the
                                         tag stands) */
  int inputs, idle;         /* those read; `last` known to be None */
} cs_col_seen_t;
static cs_col_seen_t cs_col_seen[CS_NCOL];

/* Whether limit j's dict d is as the C step last read it. */
static int cs_col_unchanged(int j, PyObject* d) {
  return PY_VERSION_HEX < 0x030C0000 && cs_col_seen[j].dict == d
         && cs_col_seen[j].tag == CS_COL_TAG(d);
}

/* A float entry of a dict (exactly a float), else NaN. */
static double cs_col_float(PyObject* d, PyObject* key) {
  PyObject* x = cs_get(d, key);
  return x && PyFloat_CheckExact(x) ? PyFloat_AS_DOUBLE(x) : NAN;
}

/* Read the limits' settings for one step (their __dict__s, borrowed, in ds): 0, or 1 when
   one is not as the C step takes it (the Python path then runs). */
static int cs_col_read(PyObject* const* ds) {
  int j;
  if (!cs_col_s_influence && cs_col_intern()) { PyErr_Clear(); return 1; }
  for (j = 0; j < CS_NCOL; ++j) {
    PyObject* form;
    cs_col_form_t* f = cs_col_set.form + j;
    casadi_real infl;
    if (cs_col_unchanged(j, ds[j])) continue; /* the settings as read last */
    cs_col_seen[j].dict = 0;
    form = cs_get(ds[j], cs_col_s_form);
    infl = cs_col_float(ds[j], cs_col_s_influence);
    f->margin = cs_col_float(ds[j], cs_col_s_margin);
    f->gain = cs_col_float(ds[j], cs_col_s_gain);
    if (!form || !PyUnicode_Check(form) || !(infl > f->margin) || !(f->margin >= 0.0)
        || !(f->gain > 0.0))
      return 1;
    f->barrier = form == cs_col_s_barrier || PyUnicode_CompareWithASCIIString(form, "barrier") == 0;
    cs_col_set.influence[j] = infl;
    cs_col_seen[j].dict = ds[j];
    cs_col_seen[j].tag = CS_COL_TAG(ds[j]);
    cs_col_seen[j].inputs = cs_col_seen[j].idle = 0;
  }
  return 0;
}

/* After a step solved in C: each limit's `last` as the Python step leaves it. 0, or -1 with
   a Python exception. */
static int cs_col_finish(PyObject* const* lims, PyObject* const* ds) {
  int j;
  for (j = 0; j < CS_NCOL; ++j) {
    PyObject* last;
    if (!cs_work_1.col.near[j]) { /* no pair near: CollisionLimit._idle */
      int same = cs_col_unchanged(j, ds[j]);
      if (same && cs_col_seen[j].idle) continue;
      last = cs_get(ds[j], cs_col_s_last);
      if (last != Py_None && PyDict_SetItem(ds[j], cs_col_s_last, Py_None)) return -1;
      if (same) { /* (only `last` written: the rest as read) */
        cs_col_seen[j].tag = CS_COL_TAG(ds[j]);
        cs_col_seen[j].idle = 1;
      }
      continue;
    }
    cs_col_seen[j].dict = 0; /* (_rows_from_c writes the dict) */
    {
      npy_intp n = cs_col_buf_1.nact[j];
      PyObject *act = PyArray_SimpleNew(1, &n, NPY_LONGLONG), *bound, *got;
      if (!act) return -1;
      bound = PyArray_SimpleNew(1, &n, NPY_DOUBLE);
      if (!bound) { Py_DECREF(act); return -1; }
      memcpy(PyArray_DATA((PyArrayObject*)act), cs_col_buf_1.act[j], sizeof(long long) * n);
      memcpy(PyArray_DATA((PyArrayObject*)bound), cs_col_buf_1.bound[j], sizeof(casadi_real) * n);
      got = PyObject_CallMethodObjArgs(lims[j], cs_col_s_from_c, act, bound, NULL);
      Py_DECREF(act);
      Py_DECREF(bound);
      if (!got) return -1;
      Py_DECREF(got);
    }
  }
  return 0;
}
/* The limits' dicts (new references in ds, NULL where none) released. */
static void cs_col_release(PyObject** ds) {
  int j;
  for (j = 0; j < CS_NCOL; ++j) Py_XDECREF(ds[j]), ds[j] = 0;
}

/* The limits of `seq` (a list of (index, limit) of DiffIK._clims when `pairs`, else a tuple
   of limits): lims[j] (borrowed) and their dicts ds[j] (new), their settings read. 0, or 1
   (the Python path; ds may hold references to release). */
static int cs_col_limits(PyObject* seq, int pairs, PyObject** lims, PyObject** ds) {
  int j;
  if (pairs ? !PyList_CheckExact(seq) : !PyTuple_CheckExact(seq)) return 1;
  if (PySequence_Fast_GET_SIZE(seq) != CS_NCOL) return 1;
  for (j = 0; j < CS_NCOL; ++j) {
    PyObject* x = PySequence_Fast_GET_ITEM(seq, j);
    if (pairs) {
      if (!PyTuple_CheckExact(x) || PyTuple_GET_SIZE(x) != 2) return 1;
      x = PyTuple_GET_ITEM(x, 1);
    }
    lims[j] = x;
    ds[j] = PyObject_GenericGetDict(x, NULL);
    if (!ds[j]) { PyErr_Clear(); return 1; }
  }
  return cs_col_read(ds);
}

/* The thin step's inputs of the limits (DiffIK._args: each limit's _parameter_values, its
   obstacles' parameters), after the tasks' at in[*k]: 0, or 1 for the Python path (a limit
   changed since the build, or bound to another robot). */
static int cs_col_inputs(PyObject* d, PyObject* robot, PyObject* clims, PyObject* versions,
                         const casadi_real** in, Py_ssize_t* k, PyObject** lims,
                         PyObject** ds) {
  int j;
  if (!versions || !PyList_CheckExact(versions) || PyList_GET_SIZE(versions) != CS_NCOL
      || cs_col_limits(clims, 1, lims, ds))
    return 1;
  (void)d;
  for (j = 0; j < CS_NCOL; ++j) {
    cs_col_seen_t* seen = cs_col_seen + j;
    PyObject *v, *p, *r;
    int same;
    if (seen->inputs && cs_col_unchanged(j, ds[j])) {
      v = seen->version, p = seen->params, r = seen->robot;
    } else {
      v = cs_get(ds[j], cs_s_version); /* (the thin step's names) */
      p = cs_get(ds[j], cs_col_s_params);
      r = cs_get(ds[j], cs_s_robot);
      if (cs_col_unchanged(j, ds[j])) {
        seen->version = v, seen->params = p, seen->robot = r;
        seen->inputs = v && p && r;
      }
    }
    if (!v || !p || r != robot || *k >= CS_NIN) return 1;
    same = v == PyList_GET_ITEM(versions, j)
        || PyObject_RichCompareBool(v, PyList_GET_ITEM(versions, j), Py_EQ) == 1;
    if (PyErr_Occurred()) PyErr_Clear();
    if (!same) return 1;
    in[*k] = cs_vector(p, CS_NUMEL[*k]);
    if (!in[*k]) return 1;
    ++*k;
  }
  return 0;
}

/* screen(inputs: list, influences: tuple of floats) -> tuple of bools (a pair near, per
   limit), or None: the C screen alone (for tests against the Python one). */
static PyObject* CS_SCREEN_CALL(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  const casadi_real* in[CS_NIN];
  casadi_real* res[CS_NOUT];
  PyObject* out;
  Py_ssize_t i;
  (void)self;
  if (nargs != 2 || !PyList_CheckExact(args[0]) || PyList_GET_SIZE(args[0]) != CS_NIN
      || !PyTuple_CheckExact(args[1]) || PyTuple_GET_SIZE(args[1]) != CS_NCOL)
    Py_RETURN_NONE;
  for (i = 0; i < CS_NIN; ++i) {
    in[i] = cs_vector(PyList_GET_ITEM(args[0], i), CS_NUMEL[i]);
    if (!in[i]) Py_RETURN_NONE;
  }
  for (i = 0; i < CS_NCOL; ++i) {
    cs_col_seen[i].dict = 0; /* (the next step reads the limit's own influence) */
    cs_col_set.influence[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(args[1], i));
    if (PyErr_Occurred()) return NULL;
  }
  res[0] = cs_work_1.H;
  res[1] = cs_work_1.c;
  for (i = 2; i < CS_NOUT; ++i) res[i] = cs_work_1.e + CS_EOFF[i - 2];
  if (CS_TASKS_RM(in, res, cs_work_1.iw, cs_work_1.w)) Py_RETURN_NONE;
  cs_col_screen(&cs_work_1.col, in, cs_work_1.e);
  out = PyTuple_New(CS_NCOL);
  if (!out) return NULL;
  for (i = 0; i < CS_NCOL; ++i) {
    PyObject* b = cs_work_1.col.near[i] ? Py_True : Py_False;
    Py_INCREF(b);
    PyTuple_SET_ITEM(out, i, b);
  }
  return out;
}
#endif
