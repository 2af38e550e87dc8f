/* optik.solve's C entry: the pre-dispatch of the thin LM solve (optik/build/_entry.py).

   optik_entry_make(impl, robot_type) returns a callable object that stands for the Python
   function impl (optik.solvers.api.solve; its attributes -- __doc__, __wrapped__, __name__,
   ... -- are set on it from Python, so inspect.signature, help() and pickling by name work as
   for impl; it binds as a method like a function). A call solve(robot, target, method=...,
   q0=..., **options) whose robot is an exact robot_type, with two positional arguments and
   method "auto" (the default) or "lm", is handed to robot._lm_thin(target, **keywords) --
   q0=, method= and the options as the call gave them, no copy (driver.c's thin call: the
   checks, the loop and the result in C); every other call, and one the thin call answers
   None, is impl's, with the very same arguments (impl tries the thin call again: its answer
   is the same None). A call thus costs no Python frame when the thin call answers it.

   (Not for methods such as Robot.fk: there the interpreter's own specialised call of a
   Python method and its attribute reads cost what this entry saves.)

   Kept warning-free under -Wall -Wextra (tests/test_thin_entry_points.py compiles it so). */
#ifdef OPTIK_EXTENSION
#include <stddef.h>

typedef struct {
  PyObject_HEAD
  vectorcallfunc vectorcall;
  PyObject* dict; /* the instance's attributes (__doc__, __wrapped__, ...) */
  PyObject* impl;
  PyObject* robot_type;
  PyObject *s_method, *s_auto, *s_lm, *s_thin; /* interned */
} oe_entry;

/* whether k is the interned str s (by identity; two interned strs that differ in identity
   differ, and keywords and literals are interned) */
static int oe_same(PyObject* k, PyObject* s) {
  return k == s || (PyUnicode_CheckExact(k) && !PyUnicode_CHECK_INTERNED(k)
                    && PyUnicode_Compare(k, s) == 0);
}

static PyObject* oe_call(PyObject* self, PyObject* const* args, size_t nargsf,
                         PyObject* kwnames) {
  oe_entry* e = (oe_entry*)self;
  Py_ssize_t i, nkw = kwnames ? PyTuple_GET_SIZE(kwnames) : 0;
  PyObject *thin, *res;
  if (PyVectorcall_NARGS(nargsf) != 2 || (PyObject*)Py_TYPE(args[0]) != e->robot_type)
    goto full;
  for (i = 0; i < nkw; ++i) /* another method: impl at once */
    if (oe_same(PyTuple_GET_ITEM(kwnames, i), e->s_method)) {
      PyObject* m = args[2 + i];
      if (!oe_same(m, e->s_auto) && !oe_same(m, e->s_lm)) goto full;
      break;
    }
  thin = PyObject_GetAttr(args[0], e->s_thin);
  if (!thin) {
    PyErr_Clear();
    goto full;
  }
  /* thin(target, **keywords): q0= and method= among the keywords, as given */
  res = PyObject_Vectorcall(thin, args + 1, 1, kwnames);
  Py_DECREF(thin);
  if (res != Py_None) return res; /* the answer, or NULL with the thin call's error set */
  Py_DECREF(res);
full:
  return PyObject_Vectorcall(e->impl, args, nargsf, kwnames);
}

static PyObject* oe_descr_get(PyObject* self, PyObject* obj, PyObject* type) {
  (void)type; /* as a function: bound when read from an instance */
  if (obj == NULL || obj == Py_None) {
    Py_INCREF(self);
    return self;
  }
  return PyMethod_New(self, obj);
}

static int oe_traverse(PyObject* self, visitproc visit, void* arg) {
  oe_entry* e = (oe_entry*)self;
  Py_VISIT(e->dict);
  Py_VISIT(e->impl);
  Py_VISIT(e->robot_type);
  return 0;
}

static int oe_clear(PyObject* self) {
  oe_entry* e = (oe_entry*)self;
  Py_CLEAR(e->dict);
  Py_CLEAR(e->impl);
  Py_CLEAR(e->robot_type);
  return 0;
}

static void oe_dealloc(PyObject* self) {
  oe_entry* e = (oe_entry*)self;
  PyObject_GC_UnTrack(self);
  oe_clear(self);
  Py_XDECREF(e->s_method);
  Py_XDECREF(e->s_auto);
  Py_XDECREF(e->s_lm);
  Py_XDECREF(e->s_thin);
  PyObject_GC_Del(self);
}

static PyObject* oe_repr(PyObject* self) {
  return PyUnicode_FromFormat("<optik C entry of %R>", ((oe_entry*)self)->impl);
}

/* pickled (and copied) by name, as the function it stands for */
static PyObject* oe_reduce(PyObject* self, PyObject* unused) {
  (void)unused;
  return PyObject_GetAttrString(self, "__qualname__");
}

static PyMethodDef oe_methods[] = {
    {"__reduce__", oe_reduce, METH_NOARGS, "pickled by its qualified name"},
    {NULL, NULL, 0, NULL}};

static PyGetSetDef oe_getset[] = {
    {"__dict__", PyObject_GenericGetDict, PyObject_GenericSetDict, NULL, NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static PyTypeObject oe_type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "optik.build._entry.CEntry",
    .tp_basicsize = sizeof(oe_entry),
    .tp_dealloc = oe_dealloc,
    .tp_vectorcall_offset = offsetof(oe_entry, vectorcall),
    .tp_repr = oe_repr,
    .tp_call = PyVectorcall_Call,
    .tp_getattro = PyObject_GenericGetAttr,
    .tp_setattro = PyObject_GenericSetAttr,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "optik.solve's C entry (optik/build/c/entry.c)",
    .tp_traverse = oe_traverse,
    .tp_clear = oe_clear,
    .tp_methods = oe_methods,
    .tp_getset = oe_getset,
    .tp_descr_get = oe_descr_get,
    .tp_dictoffset = offsetof(oe_entry, dict),
};

/* optik_entry_make(impl, robot_type): the entry standing for impl (see above) */
static PyObject* optik_entry_make(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  oe_entry* e;
  (void)self;
  if (nargs != 2 || !PyCallable_Check(args[0]) || !PyType_Check(args[1])) {
    PyErr_SetString(PyExc_TypeError, "optik_entry_make(impl, robot_type)");
    return NULL;
  }
  if (!(oe_type.tp_flags & Py_TPFLAGS_READY) && PyType_Ready(&oe_type) < 0) return NULL;
  e = PyObject_GC_New(oe_entry, &oe_type);
  if (!e) return NULL;
  e->vectorcall = oe_call;
  e->dict = NULL;
  Py_INCREF(args[0]);
  e->impl = args[0];
  Py_INCREF(args[1]);
  e->robot_type = args[1];
  e->s_method = PyUnicode_InternFromString("method");
  e->s_auto = PyUnicode_InternFromString("auto");
  e->s_lm = PyUnicode_InternFromString("lm");
  e->s_thin = PyUnicode_InternFromString("_lm_thin");
  PyObject_GC_Track((PyObject*)e);
  if (!e->s_method || !e->s_auto || !e->s_lm || !e->s_thin) {
    Py_DECREF(e);
    return NULL;
  }
  return (PyObject*)e;
}
#endif
