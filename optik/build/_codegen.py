"""C source for CasADi functions: row-major wrappers, batch loops, CPython entry points.

CasADi generates column-major code; numpy arrays are row-major (C order). For each function
``f`` of a library, :func:`wrappers` adds size macros, ``f_optik_rm`` (one evaluation on
C-ordered arrays) and ``f_optik_batch`` (a C loop); :func:`entry_point` adds a CPython
fast-call entry, and :func:`module_def` the module table that registers them.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca

from . import _tape

__all__ = [
    "EXT_PRELUDE",
    "checked_batch_entry",
    "checked_entry",
    "entry_point",
    "external_unit",
    "has_checked_entry",
    "module_def",
    "row_major_twin",
    "unit",
    "work_sizes",
    "wrappers",
]

#: What a translation unit with CPython entry points starts with.
EXT_PRELUDE = """\
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#define OPTIK_EXTENSION 1
"""


def _is_matrix(r: int, c: int) -> bool:
    return r > 1 and c > 1


def row_major_twin(f: ca.Function) -> ca.Function | None:
    """``f`` with its matrix inputs and outputs stored row-major, or ``None``.

    For an SX function, CasADi then generates code that reads and writes C-ordered arrays
    directly (the same operations in the same order: bit-identical results). ``None`` when
    ``f`` has no matrix input or output, or is not an SX function.
    """
    ins = [(f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())]
    outs = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
    if not any(_is_matrix(r, c) for r, c in ins + outs) or not f.is_a("SXFunction"):
        return None
    syms = [ca.SX.sym(f"x{k}", c, r) if _is_matrix(r, c) else ca.SX.sym(f"x{k}", r, c)
            for k, (r, c) in enumerate(ins)]
    res = f.call([x.T if _is_matrix(r, c) else x for x, (r, c) in zip(syms, ins, strict=True)])
    return ca.Function(f"{f.name()}_optik_rmf", syms,
                       [o.T if _is_matrix(r, c) else o for o, (r, c) in zip(res, outs,
                                                                            strict=True)])


def work_sizes(f: ca.Function, twin: ca.Function | None) -> tuple[int, int, int, int]:
    """(sz_arg, sz_res, sz_iw, sz_w) that fit both ``f`` and its row-major twin."""
    gs = [f] if twin is None else [f, twin]
    return (max(1, *(g.sz_arg() for g in gs)), max(1, *(g.sz_res() for g in gs)),
            max(1, *(g.sz_iw() for g in gs)), max(1, *(g.sz_w() for g in gs)))


def _transposing_body(n: str, ins: list[tuple[int, int]], outs: list[tuple[int, int]]
                      ) -> list[str]:
    """The body of ``<n>_optik_rm_`` that transposes matrices around CasADi's ``n``."""
    t_in = sum(r * c for r, c in ins if _is_matrix(r, c))
    t_out = sum(r * c for r, c in outs if _is_matrix(r, c))
    lines = [f"  casadi_real t_in[{max(1, t_in)}]; casadi_real t_out[{max(1, t_out)}];"]
    off = 0
    for k, (r, c) in enumerate(ins):
        if _is_matrix(r, c):
            lines += [f"  if (in[{k}]) {{",
                      f"    for (i = 0; i < {r}; ++i) for (j = 0; j < {c}; ++j)",
                      f"      t_in[{off} + j * {r} + i] = in[{k}][i * {c} + j];",
                      f"    arg[{k}] = t_in + {off};", "  }"]
            off += r * c
        else:
            lines.append(f"  arg[{k}] = in[{k}];")
    off = 0
    post = []
    for k, (r, c) in enumerate(outs):
        if _is_matrix(r, c):
            lines.append(f"  res[{k}] = out[{k}] ? t_out + {off} : 0;")
            post += [f"  if (out[{k}]) for (i = 0; i < {r}; ++i) for (j = 0; j < {c}; ++j)",
                     f"    out[{k}][i * {c} + j] = t_out[{off} + j * {r} + i];"]
            off += r * c
        else:
            lines.append(f"  res[{k}] = out[{k}];")
    lines += [f"  if ({n}(arg, res, iw, w, 0)) return 1;", *post, "  return 0;", "}"]
    return lines


def wrappers(f: ca.Function, twin: ca.Function | None) -> str:
    """Size macros, a row-major wrapper ``<name>_optik_rm`` and a batch loop for ``f``.

    CasADi's generated code is column-major; numpy arrays are row-major (C order). The
    wrapper calls the row-major twin where there is one, else transposes the matrix inputs
    and outputs through stack buffers, so that every evaluation path reads and returns
    C-ordered arrays.
    """
    n = f.name()
    ins = [(f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())]
    outs = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
    sz_arg, sz_res, sz_iw, sz_w = work_sizes(f, twin)
    lines = [
        f"\n/* ---- optik wrappers of {n} ---- */",
        f"#define {n}_SZ_ARG {max(1, f.sz_arg())}", f"#define {n}_SZ_RES {max(1, f.sz_res())}",
        f"#define {n}_SZ_IW {max(1, f.sz_iw())}", f"#define {n}_SZ_W {max(1, f.sz_w())}",
        f"#define {n}_N_IN {f.n_in()}", f"#define {n}_N_OUT {f.n_out()}",
        f"#define {n}_OPTIK_SZ_IW {sz_iw}", f"#define {n}_OPTIK_SZ_W {sz_w}",
        "/* one evaluation on row-major (C-ordered) inputs and outputs; 0 on success */",
        f"static int {n}_optik_rm_(const casadi_real** in, casadi_real** out, casadi_int* iw,",
        "    casadi_real* w) {",
        f"  const casadi_real* arg[{sz_arg}]; casadi_real* res[{sz_res}];",
        "  casadi_int i, j;",
        "  (void)i; (void)j;",
        f"  for (i = 0; i < {sz_arg}; ++i) arg[i] = 0;",
        f"  for (i = 0; i < {sz_res}; ++i) res[i] = 0;",
    ]
    if twin is not None:
        lines += [f"  for (i = 0; i < {len(ins)}; ++i) arg[i] = in[i];",
                  f"  for (i = 0; i < {len(outs)}; ++i) res[i] = out[i];",
                  f"  return {twin.name()}(arg, res, iw, w, 0) ? 1 : 0;", "}"]
    else:
        lines += _transposing_body(n, ins, outs)
    lines += [f"int {n}_optik_rm(const casadi_real** in, casadi_real** out, casadi_int* iw,",
              f"    casadi_real* w) {{ return {n}_optik_rm_(in, out, iw, w); }}", ""]
    lines += [
        "/* n evaluations; input/output i of evaluation k at in[i] + k * in_stride[i] (stride 0",
        "   broadcasts an input); 0 on success */",
        f"int {n}_optik_batch(const casadi_real** in, casadi_real** out,",
        "    const casadi_int* in_stride, const casadi_int* out_stride, casadi_int n,",
        "    casadi_int* iw, casadi_real* w) {",
        f"  const casadi_real* a[{max(1, len(ins))}]; casadi_real* r[{max(1, len(outs))}];",
        "  casadi_int k, i;",
        "  for (k = 0; k < n; ++k) {",
        f"    for (i = 0; i < {len(ins)}; ++i) a[i] = in[i] ? in[i] + k * in_stride[i] : 0;",
        f"    for (i = 0; i < {len(outs)}; ++i) r[i] = out[i] ? out[i] + k * out_stride[i] : 0;",
        f"    if ({n}_optik_rm_(a, r, iw, w)) return 1;",
        "  }",
        "  return 0;",
        "}",
    ]
    return "\n".join(lines) + "\n"


def entry_point(f: ca.Function, vec: Sequence[bool]) -> str:
    """The CPython fast-call entry ``<name>_optik_call(*inputs) -> tuple of arrays``.

    It runs with the GIL held (so static work arrays are safe), accepts anything numpy can
    turn into a float array with the input's number of entries, and returns new C-ordered
    arrays: (r,) for the outputs flagged in ``vec``, (r, c) otherwise.
    """
    n = f.name()
    n_in, n_out = f.n_in(), f.n_out()
    numel = ", ".join(str(f.numel_in(i)) for i in range(n_in)) or "0"
    nd = ", ".join("1" if v else "2" for v in vec) or "0"
    dims = ", ".join(f"{{{f.size1_out(i)}, {f.size2_out(i)}}}" for i in range(n_out)) or "{0, 0}"
    return f"""
static casadi_int {n}_optik_iw[{n}_OPTIK_SZ_IW];
static casadi_real {n}_optik_w[{n}_OPTIK_SZ_W];
static const npy_intp {n}_optik_numel[{max(1, n_in)}] = {{{numel}}};
static const int {n}_optik_nd[{max(1, n_out)}] = {{{nd}}};
static npy_intp {n}_optik_dims[{max(1, n_out)}][2] = {{{dims}}};

/* new output arrays in outs, evaluated at in; 0, or 1 with a Python error set */
static int {n}_optik_eval(const casadi_real** in, PyObject** outs) {{
  casadi_real* out[{max(1, n_out)}] = {{0}};
  Py_ssize_t i;
  for (i = 0; i < {n_out}; ++i) {{
    outs[i] = PyArray_SimpleNew({n}_optik_nd[i], {n}_optik_dims[i], NPY_DOUBLE);
    if (!outs[i]) return 1;
    out[i] = (casadi_real*)PyArray_DATA((PyArrayObject*)outs[i]);
  }}
  if ({n}_optik_rm_(in, out, {n}_optik_iw, {n}_optik_w)) {{
    PyErr_SetString(PyExc_FloatingPointError, "evaluation of {n} failed");
    return 1;
  }}
  return 0;
}}

static PyObject* {n}_optik_call(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {{
  const casadi_real* in[{max(1, n_in)}] = {{0}};
  PyObject* ins[{max(1, n_in)}] = {{0}};
  PyObject* outs[{max(1, n_out)}] = {{0}};
  PyObject* tuple = NULL;
  Py_ssize_t i;
  (void)self;
  if (nargs != {n_in}) {{
    PyErr_Format(PyExc_TypeError, "{n} takes {n_in} inputs, got %zd", nargs);
    return NULL;
  }}
  for (i = 0; i < {n_in}; ++i) {{
    ins[i] = PyArray_FROM_OTF(args[i], NPY_DOUBLE, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED);
    if (!ins[i]) goto fail;
    if (PyArray_SIZE((PyArrayObject*)ins[i]) != {n}_optik_numel[i]) {{
      PyErr_Format(PyExc_ValueError, "input %zd of {n} has %zd entries, expected %zd", i,
                   (Py_ssize_t)PyArray_SIZE((PyArrayObject*)ins[i]),
                   (Py_ssize_t){n}_optik_numel[i]);
      goto fail;
    }}
    in[i] = (const casadi_real*)PyArray_DATA((PyArrayObject*)ins[i]);
  }}
  if ({n}_optik_eval(in, outs)) goto fail;
  tuple = PyTuple_New({n_out});
  if (!tuple) goto fail;
  for (i = 0; i < {n_out}; ++i) {{ PyTuple_SET_ITEM(tuple, i, outs[i]); outs[i] = NULL; }}
fail:
  for (i = 0; i < {n_in}; ++i) Py_XDECREF(ins[i]);
  for (i = 0; i < {n_out}; ++i) Py_XDECREF(outs[i]);
  return tuple;
}}
""" + (checked_entry(f) if has_checked_entry(f) else "")


def has_checked_entry(f: ca.Function) -> bool:
    """Whether :func:`entry_point` adds the validated fast call (one column input)."""
    return f.n_in() == 1 and f.size2_in(0) == 1


def checked_entry(f: ca.Function) -> str:
    """The validated fast call ``<name>_optik_q(q)`` of a function of one column input.

    It evaluates when ``q`` is a float64 numpy vector or a list/tuple of Python floats/ints
    of the input's length with finite entries, and returns the output (one output) or the
    tuple of outputs; for anything else (another shape, dtype or type, a non-finite entry) it
    returns ``None`` and computes nothing, so that the caller's full validation says what is
    wrong. Static work arrays: it runs with the GIL held.
    """
    n = f.name()
    n_out = f.n_out()
    m = f.numel_in(0)
    tail = "return r;" if n_out == 1 else (
        f"for (i = 0; i < {n_out}; ++i) Py_DECREF(outs[i]);\n  return r;")
    ret = "outs[0]" if n_out == 1 else "PyTuple_Pack(" + str(n_out) + ", " + ", ".join(
        f"outs[{i}]" for i in range(n_out)) + ")"
    return f"""
static PyObject* {n}_optik_q(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {{
  casadi_real qbuf[{m}];
  const casadi_real* in[1];
  PyObject* outs[{max(1, n_out)}] = {{0}};
  PyObject* x;
  PyObject* r;
  Py_ssize_t i;
  double acc = 0.0;
  (void)self;
  if (nargs != 1) Py_RETURN_NONE;
  x = args[0];
  if (PyArray_CheckExact(x)) {{
    PyArrayObject* a = (PyArrayObject*)x;
    if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(a) || PyArray_NDIM(a) != 1
        || PyArray_DIM(a, 0) != {m})
      Py_RETURN_NONE;
    if (PyArray_ISCARRAY_RO(a)) {{
      in[0] = (const casadi_real*)PyArray_DATA(a);
    }} else {{
      const char* p = (const char*)PyArray_DATA(a);
      npy_intp st = PyArray_STRIDE(a, 0);
      for (i = 0; i < {m}; ++i) qbuf[i] = *(const double*)(p + i * st);
      in[0] = qbuf;
    }}
  }} else if (PyList_CheckExact(x) || PyTuple_CheckExact(x)) {{
    PyObject** items;
    if (PySequence_Fast_GET_SIZE(x) != {m}) Py_RETURN_NONE;
    items = PySequence_Fast_ITEMS(x);
    for (i = 0; i < {m}; ++i) {{
      if (PyFloat_CheckExact(items[i])) qbuf[i] = PyFloat_AS_DOUBLE(items[i]);
      else if (PyLong_CheckExact(items[i])) {{
        qbuf[i] = PyLong_AsDouble(items[i]);
        if (qbuf[i] == -1.0 && PyErr_Occurred()) {{ PyErr_Clear(); Py_RETURN_NONE; }}
      }} else Py_RETURN_NONE;
    }}
    in[0] = qbuf;
  }} else {{
    Py_RETURN_NONE;
  }}
  /* finite entries: a sum of the entries scaled by 2^-600 is finite exactly then */
  for (i = 0; i < {m}; ++i) acc += in[0][i] * 0x1p-600;
  if (!isfinite(acc)) Py_RETURN_NONE;
  if ({n}_optik_eval(in, outs)) goto fail;
  r = {ret};
  {tail}
fail:
  for (i = 0; i < {n_out}; ++i) Py_XDECREF(outs[i]);
  return NULL;
}}
""" + checked_batch_entry(f)


def checked_batch_entry(f: ca.Function) -> str:
    """The validated batch call ``<name>_optik_Q(Q)`` of a function of one column input.

    For a float64 numpy array ``Q`` of shape (N, m), N >= 1, m the input's length, with
    finite entries (any strides), it evaluates every row in one C loop and returns the
    outputs stacked, (N, *shape) each (the shapes of the single call); for anything else it
    returns ``None`` and computes nothing (the caller's full validation says what is wrong).
    Static work arrays: it runs with the GIL held.
    """
    n = f.name()
    n_out = f.n_out()
    m = f.numel_in(0)
    numel = ", ".join(str(f.numel_out(i)) for i in range(n_out))
    ret = "outs[0]" if n_out == 1 else "PyTuple_Pack(" + str(n_out) + ", " + ", ".join(
        f"outs[{i}]" for i in range(n_out)) + ")"
    tail = "return r;" if n_out == 1 else (
        f"for (i = 0; i < {n_out}; ++i) Py_DECREF(outs[i]);\n  return r;")
    return f"""
static PyObject* {n}_optik_Q(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {{
  static const npy_intp numel[{n_out}] = {{{numel}}};
  casadi_real qbuf[{m}];
  const casadi_real* in[1];
  casadi_real* out[{n_out}];
  casadi_real* data[{n_out}];
  PyObject* outs[{n_out}] = {{0}};
  PyArrayObject* a;
  PyObject* r;
  const char* base;
  npy_intp N, k, s0, s1, dims[3];
  Py_ssize_t i, j;
  double acc = 0.0;
  (void)self;
  if (nargs != 1 || !PyArray_CheckExact(args[0])) Py_RETURN_NONE;
  a = (PyArrayObject*)args[0];
  if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(a) || PyArray_NDIM(a) != 2
      || PyArray_DIM(a, 1) != {m} || PyArray_DIM(a, 0) < 1)
    Py_RETURN_NONE;
  N = PyArray_DIM(a, 0);
  base = (const char*)PyArray_DATA(a);
  s0 = PyArray_STRIDE(a, 0);
  s1 = PyArray_STRIDE(a, 1);
  /* finite entries: a sum of the entries scaled by 2^-600 is finite exactly then */
  for (k = 0; k < N; ++k)
    for (j = 0; j < {m}; ++j) acc += *(const double*)(base + k * s0 + j * s1) * 0x1p-600;
  if (!isfinite(acc)) Py_RETURN_NONE;
  for (i = 0; i < {n_out}; ++i) {{
    dims[0] = N;
    dims[1] = {n}_optik_dims[i][0];
    dims[2] = {n}_optik_dims[i][1];
    outs[i] = PyArray_SimpleNew({n}_optik_nd[i] + 1, dims, NPY_DOUBLE);
    if (!outs[i]) goto fail;
    data[i] = (casadi_real*)PyArray_DATA((PyArrayObject*)outs[i]);
  }}
  in[0] = qbuf;
  for (k = 0; k < N; ++k) {{
    for (j = 0; j < {m}; ++j) qbuf[j] = *(const double*)(base + k * s0 + j * s1);
    for (i = 0; i < {n_out}; ++i) out[i] = data[i] + k * numel[i];
    if ({n}_optik_rm_(in, out, {n}_optik_iw, {n}_optik_w)) {{
      PyErr_SetString(PyExc_FloatingPointError, "batch evaluation of {n} failed");
      goto fail;
    }}
  }}
  r = {ret};
  {tail}
fail:
  for (i = 0; i < {n_out}; ++i) Py_XDECREF(outs[i]);
  return NULL;
}}
"""


def module_def(module: str, entries: Sequence[tuple[str, str]]) -> str:
    rows = "".join(
        f'  {{"{py}", (PyCFunction)(void (*)(void)){cfn}, METH_FASTCALL, NULL}},\n'
        for py, cfn in entries)
    return f"""
static PyMethodDef optik_methods[] = {{
{rows}  {{NULL, NULL, 0, NULL}}
}};
static struct PyModuleDef optik_module = {{PyModuleDef_HEAD_INIT, "{module}", NULL, -1,
                                           optik_methods}};
PyMODINIT_FUNC PyInit_{module}(void) {{
  import_array();
  return PyModule_Create(&optik_module);
}}
"""


def unit(functions: Sequence[ca.Function], *, column_major: bool = False
         ) -> tuple[str, list[ca.Function | None], tuple[str, ...]]:
    """The C code of ``functions`` with their row-major wrappers, and their row-major twins.

    The largest SX functions of a library too big to compile as straight-line code are
    written as tapes (:mod:`._tape`: same results, compiled in a fraction of the time); they
    have no twin (the wrapper transposes their matrices).

    Args:
        functions: CasADi functions with distinct C names.
        column_major: Also compile CasADi's column-major ``f`` of every function that has a
            row-major twin (hand-written C may call it by name).

    Returns:
        The code (CasADi's, the tapes, then the wrappers of :func:`wrappers`), per function
        its row-major twin or ``None``, and the compiler flags the code needs (those of
        :data:`._tape.FLAGS` when it has tapes).
    """
    if not functions:
        return "#include <math.h>\n", [], ()
    tapes = _tapes(functions)
    cg = ca.CodeGenerator(f"{functions[0].name()}.c", {"with_header": False,
                                                        "casadi_int": "long long int"})
    twins = [None if f.name() in tapes else row_major_twin(f) for f in functions]
    for f, t in zip(functions, twins, strict=True):
        if f.name() in tapes:
            continue
        if t is None or column_major:
            cg.add(f)
        if t is not None:
            cg.add(t)
    code = cg.dump() + _tape_code(functions, tapes) + "".join(
        wrappers(f, t) for f, t in zip(functions, twins, strict=True))
    return code, twins, _tape.FLAGS if tapes else ()


def external_unit(functions: Sequence[ca.Function], *, name: str
                  ) -> tuple[str, tuple[str, ...]]:
    """C code of ``functions`` under CasADi's external API only, huge ones as tapes.

    What ``casadi.nlpsol`` and ``casadi.external`` load from a library.

    Args:
        functions: CasADi functions with distinct C names.
        name: The code generator's name (the prefix of CasADi's internal symbols).

    Returns:
        The code and the compiler flags it needs (see :func:`unit`).
    """
    tapes = _tapes(functions)
    cg = ca.CodeGenerator(name, {"with_header": False, "casadi_int": "long long int"})
    for f in functions:
        if f.name() not in tapes:
            cg.add(f)
    return cg.dump() + _tape_code(functions, tapes), _tape.FLAGS if tapes else ()


def _tapes(functions: Sequence[ca.Function]) -> dict[str, str]:
    """The tapes (by function name) of the functions :func:`._tape.choose` picks."""
    out = {}
    chosen = _tape.choose(functions)
    for f in functions:
        if f.name() in chosen:
            src = _tape.source(f)
            if src is not None:
                out[f.name()] = src
    return out


def _tape_code(functions: Sequence[ca.Function], tapes: dict[str, str]) -> str:
    if not tapes:
        return ""
    return _tape.runtime() + "".join(tapes[f.name()] for f in functions if f.name() in tapes)
