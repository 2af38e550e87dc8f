/* The thin entry points of a robot's compiled closed form (optik.solvers.analytic.compiled).
 *
 * optik.solve_all(robot, T, method="analytic") and optik.solve(..., method="analytic") with no
 * option reach the compiled closed form through one C call each (robot._analytic_all and
 * robot._analytic_one: the functions of optik_cf_bind bound to their constants): the target
 * and the start are checked here, the closed form is evaluated, and the results are built
 * here too (the ClosedFormResult objects of optik.solvers.analytic.method: one shared tuple
 * (A, closed form, elapsed, q0, message, message outside the limits) whose array A has row i
 * = [q (dof), info (CF_NINFO)] of result i, the fields read from it lazily). Anything this does not take (another type, shape or dtype, a non-finite
 * entry, a target without a verified solution) returns None without a Python error, and the
 * Python path (the reference) answers.
 *
 * The fields of those results are read through the descriptors of optik_cf_lazy (installed on
 * ClosedFormResult once per process): a field set or cached on the result lives in its slot _d
 * (a dict, made on first need; q in its own slot _q); any other field is read from the shared
 * row in C (q: a view of the row, cached; the scalars: made on each access) -- the Python
 * function of the field
 * (the same value, the reference) answers for a row this code does not recognise, and gives
 * info and history (cached).
 *
 * Compiled into the closed form's library after the generated code, with a generated header
 * that defines:
 *   CF_NB, CF_DOF, CF_NX     branches, joints, target entries (16: a pose, 3: a position)
 *   CF_PLANAR                1 where a (2,) target is accepted too (z = 0)
 *   CF_EVAL_FIRST(in, out)   the first-solution function on row-major buffers (0: success)
 *   CF_EVAL_CLOSEST(in, out) the closest-solution function
 *   CF_NINFO                 columns of the info output
 *   CF_ANY_UNLIMITED         1 where the robot has an unlimited revolute joint, and then
 *   cf_unlimited[CF_DOF]     1 for an unlimited revolute joint (wrapped into (-pi, pi])
 */
#ifdef OPTIK_EXTENSION
#include <math.h>
#include <structmember.h>
#include <time.h>

static double cf_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* the target into xb (row-major): 0, or 1 when the fast path does not take it */
static int cf_target(PyObject* x, double* xb) {
  PyArrayObject* a;
  const char* p;
  npy_intp i, j;
  if (!PyArray_CheckExact(x)) return 1;
  a = (PyArrayObject*)x;
  if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(a)) return 1;
  p = (const char*)PyArray_DATA(a);
#if CF_NX == 16
  if (PyArray_NDIM(a) != 2 || PyArray_DIM(a, 0) != 4 || PyArray_DIM(a, 1) != 4) return 1;
  for (i = 0; i < 4; ++i)
    for (j = 0; j < 4; ++j)
      xb[4 * i + j] = *(const double*)(p + i * PyArray_STRIDE(a, 0) + j * PyArray_STRIDE(a, 1));
#else
  if (PyArray_NDIM(a) != 1) return 1;
  j = PyArray_DIM(a, 0);
  if (!(j == CF_NX || (CF_PLANAR && j == 2))) return 1;
  for (i = 0; i < CF_NX; ++i)
    xb[i] = i < j ? *(const double*)(p + i * PyArray_STRIDE(a, 0)) : 0.0;
#endif
  return 0;
}

/* the start into qb (zeros for None): 0, or 1 when the fast path does not take it */
static int cf_start(PyObject* q, double* qb) {
  PyArrayObject* a;
  const char* p;
  npy_intp i;
  if (q == Py_None) {
    for (i = 0; i < CF_DOF; ++i) qb[i] = 0.0;
    return 0;
  }
  if (!PyArray_CheckExact(q)) return 1;
  a = (PyArrayObject*)q;
  if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(a) || PyArray_NDIM(a) != 1
      || PyArray_DIM(a, 0) != CF_DOF)
    return 1;
  p = (const char*)PyArray_DATA(a);
  for (i = 0; i < CF_DOF; ++i) qb[i] = *(const double*)(p + i * PyArray_STRIDE(a, 0));
  return 0;
}

#if CF_ANY_UNLIMITED
/* optik.joints.wrap_angle of an angle outside (-pi, pi] (numpy's mod, operation by operation) */
static double cf_wrap(double x) {
  const double two_pi = 2.0 * M_PI;
  double a = M_PI - x;
  double m = fmod(a, two_pi);
  double w;
  if (m != 0.0) {
    if (m < 0.0) m += two_pi;
  } else {
    m = 0.0;
  }
  w = M_PI - m;
  if (w <= -M_PI) w += two_pi;
  return w;
}
#endif

/* optik.solvers.result.wrap_unlimited of one configuration, in place (nothing to do for a
   robot without an unlimited revolute joint) */
static void cf_wrap_unlimited(double* q) {
#if CF_ANY_UNLIMITED
  int j;
  for (j = 0; j < CF_DOF; ++j)
    if (cf_unlimited[j] && (q[j] <= -M_PI || q[j] > M_PI)) q[j] = cf_wrap(q[j]);
#else
  (void)q;
#endif
}

/* the offsets of the slots (_s, _i[, _d]) of the result class, from their member
   descriptors (a tuple of n); 0 when they are not object slots */
static int cf_offsets_n(PyObject* descs, Py_ssize_t* off, Py_ssize_t n) {
  Py_ssize_t i;
  if (!PyTuple_CheckExact(descs) || PyTuple_GET_SIZE(descs) != n) return 0;
  for (i = 0; i < n; ++i) {
    PyObject* d = PyTuple_GET_ITEM(descs, i);
    PyMemberDef* m;
    if (Py_TYPE(d) != &PyMemberDescr_Type) return 0;
    m = ((PyMemberDescrObject*)d)->d_member;
    if (m->type != T_OBJECT_EX || (m->flags & READONLY)) return 0;
    off[i] = m->offset;
  }
  return 1;
}

/* the offsets of _s and _i (state[1]) */
static int cf_offsets(PyObject* descs, Py_ssize_t* off) { return cf_offsets_n(descs, off, 2); }

/* a new instance of cls with its slots set to s and i (new references, not consumed) */
static PyObject* cf_result(PyTypeObject* cls, const Py_ssize_t* off, PyObject* s, PyObject* i) {
  PyObject* r = cls->tp_alloc(cls, 0);
  if (!r) return NULL;
  Py_INCREF(s);
  Py_INCREF(i);
  *(PyObject**)((char*)r + off[0]) = s;
  *(PyObject**)((char*)r + off[1]) = i;
  return r;
}

static PyObject* cf_new_matrix(npy_intp rows, npy_intp cols) {
  npy_intp dims[2];
  dims[0] = rows;
  dims[1] = cols;
  return PyArray_SimpleNew(2, dims, NPY_DOUBLE);
}

#define CF_W (CF_DOF + CF_NINFO) /* a row of the results' array: q, then its info row */

/* Every verified solution (a new list), or None. state = (cls, slot descriptors, closed
   form, par (4,), messages (CF_NB + 1,), the same outside the limits). */
static PyObject* cf_all(PyObject* state, PyObject* x, PyObject* q0) {
  double xb[CF_NX], qb[CF_DOF], best[CF_DOF + 1], Qb[CF_NB * CF_DOF], ib[CF_NB * CF_NINFO];
  const double* in[3];
  double* out[3];
  PyObject *A = NULL, *list = NULL, *shared = NULL, *el;
  PyTypeObject* cls;
  double t0 = cf_now(), *ad;
  Py_ssize_t i, k, c, n = 0, off[2];
  if (!PyTuple_CheckExact(state) || PyTuple_GET_SIZE(state) != 6
      || !cf_offsets(PyTuple_GET_ITEM(state, 1), off))
    Py_RETURN_NONE;
  if (cf_target(x, xb) || cf_start(q0, qb)) Py_RETURN_NONE;
  in[0] = xb;
  in[1] = qb;
  in[2] = (const double*)PyArray_DATA((PyArrayObject*)PyTuple_GET_ITEM(state, 3));
  out[0] = Qb;
  out[1] = ib;
  out[2] = best;
  if (CF_EVAL_FIRST(in, out)) {
    PyErr_SetString(PyExc_FloatingPointError, "evaluation of the closed form failed");
    return NULL;
  }
  if (best[0] < 0) Py_RETURN_NONE; /* no verified solution, or a non-finite input */
  for (i = 0; i < CF_NB; ++i) n += ib[i * CF_NINFO] == 1.0;
  A = cf_new_matrix(n, CF_W);
  if (!A) return NULL;
  ad = (double*)PyArray_DATA((PyArrayObject*)A);
  for (i = 0, k = 0; i < CF_NB; ++i) {
    if (ib[i * CF_NINFO] != 1.0) continue;
    for (c = 0; c < CF_DOF; ++c) ad[k * CF_W + c] = Qb[i * CF_DOF + c];
    for (c = 0; c < CF_NINFO; ++c) ad[k * CF_W + CF_DOF + c] = ib[i * CF_NINFO + c];
    cf_wrap_unlimited(ad + k * CF_W);
    ++k;
  }
  el = PyFloat_FromDouble(cf_now() - t0);
  if (!el) goto fail;
  shared = PyTuple_Pack(6, A, PyTuple_GET_ITEM(state, 2), el, q0,
                        PyTuple_GET_ITEM(PyTuple_GET_ITEM(state, 4), n),
                        PyTuple_GET_ITEM(PyTuple_GET_ITEM(state, 5), n));
  Py_DECREF(el);
  if (!shared) goto fail;
  list = PyList_New(n);
  if (!list) goto fail;
  cls = (PyTypeObject*)PyTuple_GET_ITEM(state, 0);
  for (k = 0; k < n; ++k) {
    PyObject *r, *idx = PyLong_FromSsize_t(k);
    if (!idx) goto fail;
    r = cf_result(cls, off, shared, idx);
    Py_DECREF(idx);
    if (!r) goto fail;
    PyList_SET_ITEM(list, k, r);
  }
  Py_DECREF(A);
  Py_DECREF(shared);
  return list;
fail:
  Py_XDECREF(A);
  Py_XDECREF(shared);
  Py_XDECREF(list);
  return NULL;
}

/* The first solution (q0 None) or the one nearest to q0 (a new result), or None. state =
   (cls, slot descriptors, closed form, par first (4,), par closest (4,), messages: nearest
   to q0, the same outside the limits, the first, the same outside the limits). */
static PyObject* cf_one(PyObject* state, PyObject* x, PyObject* q0) {
  double xb[CF_NX], qb[CF_DOF], best[CF_DOF + 1], Qb[CF_NB * CF_DOF], ib[CF_NB * CF_NINFO];
  const double* in[3];
  double* out[3];
  PyObject *A = NULL, *shared = NULL, *el, *zero, *msg, *r = NULL;
  double t0 = cf_now(), *ad;
  int closest, rc;
  Py_ssize_t j, c, off[2];
  if (!PyTuple_CheckExact(state) || PyTuple_GET_SIZE(state) != 9
      || !cf_offsets(PyTuple_GET_ITEM(state, 1), off))
    Py_RETURN_NONE;
  if (cf_target(x, xb) || cf_start(q0, qb)) Py_RETURN_NONE;
  closest = q0 != Py_None;
  in[0] = xb;
  in[1] = qb;
  in[2] = (const double*)PyArray_DATA((PyArrayObject*)PyTuple_GET_ITEM(state, closest ? 4 : 3));
  out[0] = Qb;
  out[1] = ib;
  out[2] = best;
  rc = closest ? CF_EVAL_CLOSEST(in, out) : CF_EVAL_FIRST(in, out);
  if (rc) {
    PyErr_SetString(PyExc_FloatingPointError, "evaluation of the closed form failed");
    return NULL;
  }
  if (best[0] < 0) Py_RETURN_NONE;
  j = (Py_ssize_t)best[0];
  A = cf_new_matrix(1, CF_W);
  if (!A) return NULL;
  ad = (double*)PyArray_DATA((PyArrayObject*)A);
  for (c = 0; c < CF_DOF; ++c) ad[c] = best[1 + c];
  for (c = 0; c < CF_NINFO; ++c) ad[CF_DOF + c] = ib[j * CF_NINFO + c];
  cf_wrap_unlimited(ad);
  msg = PyTuple_GET_ITEM(state, (closest ? 5 : 7) + (ib[j * CF_NINFO + 1] == 1.0 ? 0 : 1));
  el = PyFloat_FromDouble(cf_now() - t0);
  if (!el) goto done;
  shared = PyTuple_Pack(6, A, PyTuple_GET_ITEM(state, 2), el, q0, msg, msg);
  Py_DECREF(el);
  if (!shared) goto done;
  zero = PyLong_FromLong(0);
  if (!zero) goto done;
  r = cf_result((PyTypeObject*)PyTuple_GET_ITEM(state, 0), off, shared, zero);
  Py_DECREF(zero);
done:
  Py_XDECREF(A);
  Py_XDECREF(shared);
  return r;
}

/* ---- the fields of ClosedFormResult (optik_cf_lazy) ---- */

/* what a field is, read from row i of the results' array A = [q (dof), info (CF_NINFO)] */
enum {
  CF_K_Q,        /* q: a view of the row's first dof entries (cached, or set, in _q) */
  CF_K_SUCCESS,  /* success and within_limits: info "within" == 1 */
  CF_K_POS,      /* position_error: info "position_error" */
  CF_K_ANG,      /* orientation_error: info "orientation_error" */
  CF_K_NORM,     /* error_norm: sqrt(pos^2 + ang^2) */
  CF_K_LABEL,    /* label: closed form.labels[info "label"] */
  CF_K_TIME,     /* time: shared[2] */
  CF_K_Q0,       /* q0: shared[3] */
  CF_K_MESSAGE,  /* message: shared[4], or shared[5] outside the limits */
  CF_K_PY,       /* the Python function of the field (info, history) */
  CF_K_N
};

typedef struct {
  PyObject_HEAD
  PyTypeObject* owner; /* the result class */
  PyObject* name;      /* the field's name: its key in _d */
  PyObject* fn;        /* fn(result): the field's value, the reference */
  int kind;            /* CF_K_* */
  int cache;           /* 1: a computed value is kept in _d */
  Py_ssize_t off[4];   /* the offsets of the slots _s, _i, _d, _q */
} cf_lazy;

static PyObject* cf_labels_name = NULL; /* "labels" */

static void cf_lazy_dealloc(PyObject* self) {
  cf_lazy* L = (cf_lazy*)self;
  PyTypeObject* tp = Py_TYPE(self);
  Py_XDECREF(L->owner);
  Py_XDECREF(L->name);
  Py_XDECREF(L->fn);
  tp->tp_free(self);
  Py_DECREF(tp); /* a heap type */
}

#define CF_SLOT(obj, k) (*(PyObject**)((char*)(obj) + L->off[k]))

/* the field computed in C from the shared row (a new reference), or the field's Python
   function's value where the row is not the layout this code knows */
static PyObject* cf_lazy_compute(cf_lazy* L, PyObject* obj) {
  PyObject *s = CF_SLOT(obj, 0), *io = CF_SLOT(obj, 1), *A;
  PyArrayObject* a;
  const double* row;
  Py_ssize_t i, w, dof;
  if (L->kind == CF_K_PY || !s || !io || !PyTuple_CheckExact(s) || PyTuple_GET_SIZE(s) != 6
      || !PyLong_CheckExact(io))
    return PyObject_CallOneArg(L->fn, obj);
  A = PyTuple_GET_ITEM(s, 0);
  if (!PyArray_CheckExact(A)) return PyObject_CallOneArg(L->fn, obj);
  a = (PyArrayObject*)A;
  if (PyArray_NDIM(a) != 2 || PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISCARRAY_RO(a)
      || !PyArray_ISNOTSWAPPED(a) || PyArray_DIM(a, 1) <= CF_NINFO)
    return PyObject_CallOneArg(L->fn, obj);
  i = PyLong_AsSsize_t(io);
  if (i < 0 || i >= PyArray_DIM(a, 0)) {
    PyErr_Clear();
    return PyObject_CallOneArg(L->fn, obj);
  }
  w = PyArray_DIM(a, 1);
  dof = w - CF_NINFO;
  row = (const double*)PyArray_DATA(a) + i * w;
  switch (L->kind) {
    case CF_K_Q: {
      npy_intp dims[1];
      PyObject* v;
      PyArray_Descr* descr = PyArray_DESCR(a);
      dims[0] = dof;
      Py_INCREF(descr); /* stolen */
      v = PyArray_NewFromDescr(&PyArray_Type, descr, 1, dims, NULL, (void*)row,
                               PyArray_FLAGS(a) & (NPY_ARRAY_CARRAY), NULL);
      if (!v) return NULL;
      Py_INCREF(A);
      if (PyArray_SetBaseObject((PyArrayObject*)v, A) < 0) {
        Py_DECREF(v);
        return NULL;
      }
      return v;
    }
    case CF_K_SUCCESS:
      return PyBool_FromLong(row[dof + 1] == 1.0);
    case CF_K_POS:
      return PyFloat_FromDouble(row[dof + 2]);
    case CF_K_ANG:
      return PyFloat_FromDouble(row[dof + 3]);
    case CF_K_NORM: {
      double p = row[dof + 2], g = row[dof + 3];
      return PyFloat_FromDouble(sqrt(p * p + g * g));
    }
    case CF_K_LABEL: {
      PyObject *labels, *v;
      double x = row[dof + 4];
      if (!cf_labels_name) {
        cf_labels_name = PyUnicode_InternFromString("labels");
        if (!cf_labels_name) return NULL;
      }
      labels = PyObject_GetAttr(PyTuple_GET_ITEM(s, 1), cf_labels_name);
      if (!labels) return NULL;
      if (!PyTuple_CheckExact(labels) || !(x >= 0.0 && x < (double)PyTuple_GET_SIZE(labels))) {
        Py_DECREF(labels);
        return PyObject_CallOneArg(L->fn, obj);
      }
      v = PyTuple_GET_ITEM(labels, (Py_ssize_t)x);
      Py_INCREF(v);
      Py_DECREF(labels);
      return v;
    }
    case CF_K_TIME:
    case CF_K_Q0:
    case CF_K_MESSAGE: {
      PyObject* v = PyTuple_GET_ITEM(
          s, L->kind == CF_K_TIME ? 2 : L->kind == CF_K_Q0 ? 3 : row[dof + 1] == 1.0 ? 4 : 5);
      Py_INCREF(v);
      return v;
    }
    default:
      return PyObject_CallOneArg(L->fn, obj);
  }
}

static PyObject* cf_lazy_get(PyObject* self, PyObject* obj, PyObject* type) {
  cf_lazy* L = (cf_lazy*)self;
  PyObject *d, *v;
  (void)type;
  if (obj == NULL) {
    Py_INCREF(self);
    return self;
  }
  if (!PyObject_TypeCheck(obj, L->owner)) {
    PyErr_Format(PyExc_TypeError, "descriptor %R of %s does not apply to a %s", L->name,
                 L->owner->tp_name, Py_TYPE(obj)->tp_name);
    return NULL;
  }
  if (L->kind == CF_K_Q) { /* its own slot: no dict for the field every user reads */
    v = CF_SLOT(obj, 3);
    if (!v) {
      v = cf_lazy_compute(L, obj);
      if (!v) return NULL;
      if (!CF_SLOT(obj, 3)) { /* (the Python fallback may have set it) */
        Py_INCREF(v);
        CF_SLOT(obj, 3) = v;
      }
      return v;
    }
    Py_INCREF(v);
    return v;
  }
  d = CF_SLOT(obj, 2);
  if (d) {
    if (!PyDict_Check(d)) return PyObject_CallOneArg(L->fn, obj);
    v = PyDict_GetItemWithError(d, L->name);
    if (v) {
      Py_INCREF(v);
      return v;
    }
    if (PyErr_Occurred()) return NULL;
  }
  v = cf_lazy_compute(L, obj);
  if (v && L->cache) {
    d = CF_SLOT(obj, 2);
    if (!d) {
      d = CF_SLOT(obj, 2) = PyDict_New();
      if (!d) {
        Py_DECREF(v);
        return NULL;
      }
    }
    if (PyDict_Check(d) && PyDict_SetItem(d, L->name, v) < 0) {
      Py_DECREF(v);
      return NULL;
    }
  }
  return v;
}

/* r.field = value keeps value in _d; del r.field is refused (as the Python path does) */
static int cf_lazy_set(PyObject* self, PyObject* obj, PyObject* value) {
  cf_lazy* L = (cf_lazy*)self;
  PyObject* d;
  if (!PyObject_TypeCheck(obj, L->owner)) {
    PyErr_Format(PyExc_TypeError, "descriptor %R of %s does not apply to a %s", L->name,
                 L->owner->tp_name, Py_TYPE(obj)->tp_name);
    return -1;
  }
  if (value == NULL) {
    PyErr_Format(PyExc_AttributeError, "cannot delete the field %R of a result", L->name);
    return -1;
  }
  if (L->kind == CF_K_Q) {
    PyObject* old = CF_SLOT(obj, 3);
    Py_INCREF(value);
    CF_SLOT(obj, 3) = value;
    Py_XDECREF(old);
    return 0;
  }
  d = CF_SLOT(obj, 2);
  if (!d) {
    d = CF_SLOT(obj, 2) = PyDict_New();
    if (!d) return -1;
  }
  if (!PyDict_Check(d)) {
    PyErr_SetString(PyExc_TypeError, "the slot _d of a result holds a dict");
    return -1;
  }
  return PyDict_SetItem(d, L->name, value);
}

static PyObject* cf_lazy_doc(PyObject* self, void* closure) {
  (void)closure;
  return PyObject_GetAttrString(((cf_lazy*)self)->fn, "__doc__");
}

static PyObject* cf_lazy_fn(PyObject* self, void* closure) {
  (void)closure;
  Py_INCREF(((cf_lazy*)self)->fn);
  return ((cf_lazy*)self)->fn;
}

static PyGetSetDef cf_lazy_getset[] = {
    {"__doc__", cf_lazy_doc, NULL, NULL, NULL},
    {"fn", cf_lazy_fn, NULL, "the field's Python function (the reference)", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyType_Slot cf_lazy_slots[] = {
    {Py_tp_dealloc, (void*)cf_lazy_dealloc},
    {Py_tp_descr_get, (void*)cf_lazy_get},
    {Py_tp_descr_set, (void*)cf_lazy_set},
    {Py_tp_getset, (void*)cf_lazy_getset},
    {0, NULL},
};

static PyType_Spec cf_lazy_spec = {"optik.solvers.analytic.method._Field", sizeof(cf_lazy), 0,
                                   Py_TPFLAGS_DEFAULT, cf_lazy_slots};

static PyObject* cf_lazy_type = NULL; /* made on first use */

/* optik_cf_lazy(owner, name, fn, kind, cache, (_s, _i, _d, _q member descriptors)): the
   field descriptor */
static PyObject* optik_cf_lazy(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  cf_lazy* L;
  long kind;
  Py_ssize_t off[4];
  (void)self;
  if (nargs != 6 || !PyType_Check(args[0]) || !PyUnicode_Check(args[1])
      || !PyCallable_Check(args[2]) || !PyLong_CheckExact(args[3])
      || !cf_offsets_n(args[5], off, 4)) {
    PyErr_SetString(PyExc_TypeError,
                    "optik_cf_lazy(owner, name, fn, kind, cache, (_s, _i, _d, _q slots))");
    return NULL;
  }
  kind = PyLong_AsLong(args[3]);
  if (kind < 0 || kind >= CF_K_N) {
    PyErr_SetString(PyExc_ValueError, "optik_cf_lazy: unknown kind");
    return NULL;
  }
  if (!cf_lazy_type) {
    cf_lazy_type = PyType_FromSpec(&cf_lazy_spec);
    if (!cf_lazy_type) return NULL;
  }
  L = PyObject_New(cf_lazy, (PyTypeObject*)cf_lazy_type);
  if (!L) return NULL;
  Py_INCREF(args[0]);
  L->owner = (PyTypeObject*)args[0];
  Py_INCREF(args[1]);
  L->name = args[1];
  Py_INCREF(args[2]);
  L->fn = args[2];
  L->kind = (int)kind;
  L->cache = PyObject_IsTrue(args[4]) == 1;
  L->off[0] = off[0];
  L->off[1] = off[1];
  L->off[2] = off[2];
  L->off[3] = off[3];
  return (PyObject*)L;
}

/* optik_cf_all(state, target, q0) and optik_cf_one(state, target, q0) */
static PyObject* optik_cf_all(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  (void)self;
  if (nargs != 3) Py_RETURN_NONE;
  return cf_all(args[0], args[1], args[2]);
}

static PyObject* optik_cf_one(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  (void)self;
  if (nargs != 3) Py_RETURN_NONE;
  return cf_one(args[0], args[1], args[2]);
}

/* the same bound to their state (self): f(target, q0), no partial in between */
static PyObject* cf_all_bound(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  if (nargs != 2) Py_RETURN_NONE;
  return cf_all(self, args[0], args[1]);
}

static PyObject* cf_one_bound(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  if (nargs != 2) Py_RETURN_NONE;
  return cf_one(self, args[0], args[1]);
}

static PyMethodDef cf_bound_defs[2] = {
    {"analytic_all", (PyCFunction)(void (*)(void))cf_all_bound, METH_FASTCALL,
     "analytic_all(target, q0): every verified closed-form solution, or None"},
    {"analytic_one", (PyCFunction)(void (*)(void))cf_one_bound, METH_FASTCALL,
     "analytic_one(target, q0): the first or the nearest solution, or None"},
};

/* optik_cf_bind(which, state): analytic_all (which 0) or analytic_one (1) bound to state */
static PyObject* optik_cf_bind(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  long which;
  (void)self;
  if (nargs != 2 || !PyLong_CheckExact(args[0])) {
    PyErr_SetString(PyExc_TypeError, "optik_cf_bind(which, state)");
    return NULL;
  }
  which = PyLong_AsLong(args[0]);
  if (which != 0 && which != 1) {
    PyErr_SetString(PyExc_ValueError, "optik_cf_bind: which is 0 (all) or 1 (one)");
    return NULL;
  }
  return PyCFunction_New(&cf_bound_defs[which], args[1]);
}
#endif /* OPTIK_EXTENSION */
