"""Compiled evaluation of CasADi functions: generated C code, cached on disk.

A ``casadi.Function`` called from Python costs ~18 µs of overhead whatever it computes. For the
kinematics that is most of the time, so optik generates C code for each function once, compiles
it into a shared library cached under ``$OPTIK_CACHE_DIR`` (default ``~/.cache/optik``), and
calls it through a small CPython entry point compiled into the same library (~0.5 µs a call).
Where Python's or numpy's headers are missing (or ``OPTIK_EXTENSION=0``), the library is called
through ctypes with preallocated buffers instead (~3 µs). A batch entry point loops over many
inputs in C. Where no C compiler is available (or ``OPTIK_COMPILE=0``), the CasADi virtual
machine is used; results are identical.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Collection, Sequence
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["CompiledFunction", "cache_dir", "clear_cache", "compiler"]

_FLAGS = ("-O2", "-fPIC", "-shared")
_VERSION = "1"


def cache_dir() -> Path:
    """The folder where compiled kinematics libraries are cached."""
    d = os.environ.get("OPTIK_CACHE_DIR")
    return Path(d) if d else Path.home() / ".cache" / "optik"


def clear_cache() -> int:
    """Delete the compiled libraries in :func:`cache_dir`; returns how many were removed.

    Libraries already loaded in this process stay usable; later ones are rebuilt on demand.
    """
    d = cache_dir()
    n = 0
    if d.is_dir():
        for f in d.glob("*.so"):
            try:
                f.unlink()
                n += 1
            except OSError:
                pass
    return n


def compiler() -> str | None:
    """The C compiler optik uses, or ``None`` if compilation is disabled or impossible."""
    if os.environ.get("OPTIK_COMPILE", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    cc = os.environ.get("CC")
    for c in ([cc] if cc else []) + ["cc", "gcc", "clang"]:
        path = shutil.which(c)
        if path:
            return path
    return None


_DRIVER = """
/* optik batch driver: evaluates {name} on n inputs; stride 0 broadcasts an input. */
int {name}_optik_batch(const casadi_real** in, casadi_real** out, const casadi_int* in_stride,
                       const casadi_int* out_stride, casadi_int n, casadi_int* iw,
                       casadi_real* w) {{
  const casadi_real* arg[{sz_arg}];
  casadi_real* res[{sz_res}];
  casadi_int k, i;
  for (i = 0; i < {sz_arg}; ++i) arg[i] = 0;
  for (i = 0; i < {sz_res}; ++i) res[i] = 0;
  for (k = 0; k < n; ++k) {{
    for (i = 0; i < {n_in}; ++i) arg[i] = in[i] + k * in_stride[i];
    for (i = 0; i < {n_out}; ++i) res[i] = out[i] + k * out_stride[i];
    if ({name}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}
"""

# A CPython entry point appended to the generated code: `call(*inputs)` evaluates once with
# the GIL held (so the static work arrays are safe) and returns new numpy arrays. It saves the
# ~3 us that a ctypes call with buffer copies costs. Built only where Python.h and numpy's
# headers are available; otherwise the ctypes path is used.
_EXTENSION = """
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

static casadi_int optik_iw[{sz_iw}];
static casadi_real optik_w[{sz_w}];
static const npy_intp optik_in_numel[{n_in}] = {{{in_numel}}};
static const int optik_out_nd[{n_out}] = {{{out_nd}}};
static const npy_intp optik_out_dims[{n_out}][2] = {{{out_dims}}};

static PyObject* optik_call(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {{
  const casadi_real* arg[{sz_arg}] = {{0}};
  casadi_real* res[{sz_res}] = {{0}};
  PyObject* ins[{n_in}] = {{0}};
  PyObject* outs[{n_out}] = {{0}};
  PyObject* tuple = NULL;
  Py_ssize_t i;
  (void)self;
  if (nargs != {n_in}) {{
    PyErr_Format(PyExc_TypeError, "expected {n_in} inputs, got %zd", nargs);
    return NULL;
  }}
  for (i = 0; i < {n_in}; ++i) {{
    ins[i] = PyArray_FROM_OTF(args[i], NPY_DOUBLE, NPY_ARRAY_F_CONTIGUOUS | NPY_ARRAY_ALIGNED);
    if (!ins[i]) goto fail;
    if (PyArray_SIZE((PyArrayObject*)ins[i]) != optik_in_numel[i]) {{
      PyErr_Format(PyExc_ValueError, "input %zd has %zd entries, expected %zd", i,
                   (Py_ssize_t)PyArray_SIZE((PyArrayObject*)ins[i]),
                   (Py_ssize_t)optik_in_numel[i]);
      goto fail;
    }}
    arg[i] = (const casadi_real*)PyArray_DATA((PyArrayObject*)ins[i]);
  }}
  for (i = 0; i < {n_out}; ++i) {{
    outs[i] = PyArray_New(&PyArray_Type, optik_out_nd[i], (npy_intp*)optik_out_dims[i],
                          NPY_DOUBLE, NULL, NULL, 0, NPY_ARRAY_F_CONTIGUOUS, NULL);
    if (!outs[i]) goto fail;
    res[i] = (casadi_real*)PyArray_DATA((PyArrayObject*)outs[i]);
  }}
  if ({name}(arg, res, optik_iw, optik_w, 0)) {{
    PyErr_SetString(PyExc_FloatingPointError, "evaluation of {name} failed");
    goto fail;
  }}
  tuple = PyTuple_New({n_out});
  if (!tuple) goto fail;
  for (i = 0; i < {n_out}; ++i) {{ PyTuple_SET_ITEM(tuple, i, outs[i]); outs[i] = NULL; }}
fail:
  for (i = 0; i < {n_in}; ++i) Py_XDECREF(ins[i]);
  for (i = 0; i < {n_out}; ++i) Py_XDECREF(outs[i]);
  return tuple;
}}

static PyMethodDef optik_methods[] = {{
  {{"call", (PyCFunction)(void (*)(void))optik_call, METH_FASTCALL, "evaluate once"}},
  {{NULL, NULL, 0, NULL}}
}};
static struct PyModuleDef optik_module = {{PyModuleDef_HEAD_INIT, "{module}", NULL, -1,
                                           optik_methods}};
PyMODINIT_FUNC PyInit_{module}(void) {{
  import_array();
  return PyModule_Create(&optik_module);
}}
"""

_build_lock = threading.Lock()


def _extension_flags() -> list[str] | None:
    """Compiler flags for the CPython entry point, or None if the headers are missing.

    ``OPTIK_EXTENSION=0`` disables the entry point (the ctypes path is then used).
    """
    if os.environ.get("OPTIK_EXTENSION", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    try:
        import sysconfig

        inc = sysconfig.get_paths()["include"]
        np_inc = np.get_include()
    except (ImportError, KeyError, AttributeError):
        return None
    if not (Path(inc) / "Python.h").exists() or not Path(np_inc).is_dir():
        return None
    return [f"-I{inc}", f"-I{np_inc}"]


def _compile_cached(cc: str, src: str, lib: Path, extra: list[str]) -> bool:
    """Compile ``src`` into the shared library ``lib`` unless it is cached; True if it exists."""
    if lib.exists():
        return True
    d = lib.parent
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=d) as tmp:
            c_file = Path(tmp) / "src.c"
            c_file.write_text(src)
            out = Path(tmp) / "lib.so"
            subprocess.run([cc, *_FLAGS, *extra, str(c_file), "-o", str(out), "-lm"],
                           check=True, capture_output=True, timeout=300)
            os.replace(out, lib)
    except (OSError, subprocess.SubprocessError):
        return False
    return True


def _build_library(f: ca.Function, out_vec: Sequence[bool]
                   ) -> tuple[ctypes.CDLL | None, Callable[..., tuple] | None]:
    """Generate, compile (cached on disk) and load ``f``: (ctypes library, Python entry)."""
    cc = compiler()
    if cc is None:
        return None, None
    name = f.name()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_int": "long long int"})
    cg.add(f)
    sizes = {"name": name, "sz_arg": max(1, f.sz_arg()), "sz_res": max(1, f.sz_res()),
             "n_in": f.n_in(), "n_out": f.n_out()}
    src = cg.dump() + _DRIVER.format(**sizes)
    d = cache_dir()
    ext_flags = _extension_flags()
    if ext_flags is not None:
        shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
        ext_src = _EXTENSION.format(
            **sizes, sz_iw=max(1, f.sz_iw()), sz_w=max(1, f.sz_w()),
            in_numel=", ".join(str(f.numel_in(i)) for i in range(f.n_in())),
            out_nd=", ".join("1" if v else "2" for v in out_vec),
            out_dims=", ".join(f"{{{r}, {c}}}" for r, c in shapes), module="MODULE")
        tag = sys.version + np.__version__
        key = hashlib.sha256((src + ext_src + " ".join(_FLAGS) + cc + _VERSION + tag)
                             .encode()).hexdigest()[:24]
        module = f"_optik_{key}"
        lib = d / f"{name}_{key}.so"
        with _build_lock:
            if _compile_cached(cc, src + ext_src.replace("MODULE", module), lib, ext_flags):
                try:
                    spec = importlib.util.spec_from_file_location(module, lib)
                    if spec is not None and spec.loader is not None:
                        mod = importlib.util.module_from_spec(spec)
                        spec.loader.exec_module(mod)
                        return ctypes.CDLL(str(lib)), mod.call
                except (ImportError, OSError):
                    pass
    key = hashlib.sha256((src + " ".join(_FLAGS) + cc + _VERSION).encode()).hexdigest()[:24]
    lib = d / f"{name}_{key}.so"
    with _build_lock:
        if not _compile_cached(cc, src, lib, []):
            return None, None
        try:
            return ctypes.CDLL(str(lib)), None
        except OSError:
            return None, None


class CompiledFunction:
    """A dense CasADi function evaluated from numpy, compiled to C where possible.

    Every input and output must be dense. Inputs are given as numpy arrays (already validated
    by the caller); outputs are returned as new float arrays of the function's shapes.

    Args:
        f: The CasADi function (dense inputs/outputs).
        compile: ``True`` to compile to C when a compiler is available (the default),
            ``False`` to always use the CasADi virtual machine.
        matrix_outputs: Names of outputs returned as matrices even when they have one
            column (e.g. the Jacobian of a one-joint robot); other (n, 1) outputs are
            returned as (n,) vectors.

    Attributes:
        function: The wrapped ``casadi.Function`` (also usable symbolically).
        backend: ``"c"`` or ``"casadi"``.
        entry: How a single call reaches the C code: ``"extension"`` (a CPython entry point,
            ~0.5 us), ``"ctypes"`` (~3 us), or ``None`` for the CasADi backend.
    """

    def __init__(self, f: ca.Function, *, compile: bool = True,
                 matrix_outputs: Collection[str] = ()) -> None:
        self.function = f
        self._in_shapes = [(f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())]
        self._out_shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
        # per output: returned as a vector (a column output not named in matrix_outputs)
        self._out_vec = [c == 1 and f.name_out(i) not in matrix_outputs
                         for i, (_, c) in enumerate(self._out_shapes)]
        self._lock = threading.Lock()
        self._lib: ctypes.CDLL | None = None
        self._ext: Callable[..., tuple] | None = None
        self._compile = compile
        self._ready = False
        self.backend = "casadi"
        self.entry: str | None = None
        self._maps: dict[int, ca.Function] = {}

    # Compilation is lazy: nothing is built until the first numeric call.
    def _prepare(self) -> None:
        f = self.function
        lib, self._ext = _build_library(f, self._out_vec) if self._compile else (None, None)
        if lib is not None:
            fn = getattr(lib, f.name())
            fn.restype = ctypes.c_int
            fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
            batch = getattr(lib, f.name() + "_optik_batch")
            batch.restype = ctypes.c_int
            batch.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_longlong] + [ctypes.c_void_p] * 2
            self._fn, self._batch = fn, batch
            self._iw = np.zeros(max(1, f.sz_iw()), dtype=np.int64)
            self._w = np.zeros(max(1, f.sz_w()))
            self._lib = lib
            self.backend = "c"
            self.entry = "extension" if self._ext is not None else "ctypes"
        if lib is not None and self._ext is None:
            # Persistent single-call buffers, stored transposed (CasADi is column-major).
            self._in_bufs = [np.zeros((c, r)) for r, c in self._in_shapes]
            self._out_bufs = [np.zeros((c, r)) for r, c in self._out_shapes]
            self._arg = (ctypes.c_void_p * max(1, f.sz_arg()))()
            self._res = (ctypes.c_void_p * max(1, f.sz_res()))()
            for i, b in enumerate(self._in_bufs):
                self._arg[i] = b.ctypes.data
            for i, b in enumerate(self._out_bufs):
                self._res[i] = b.ctypes.data
            self._iw_p, self._w_p = self._iw.ctypes.data, self._w.ctypes.data
            # Views with the functions' own shapes ((n,) for a column) onto those buffers.
            self._in_views = [b[0] if b.shape[0] == 1 else b.T for b in self._in_bufs]
            self._out_views = [b[0] if v else b.T
                               for b, v in zip(self._out_bufs, self._out_vec, strict=True)]
        self._ready = True

    def __call__(self, *inputs: np.ndarray) -> tuple[np.ndarray, ...]:
        """Evaluate once.

        Args:
            *inputs: One array per function input, of the input's shape (vectors may be 1-D).

        Returns:
            One array per output, of the output's shape; (n, 1) outputs are returned as (n,).
        """
        if not self._ready:
            self._prepare()
        if self._ext is not None:
            return self._ext(*inputs)
        if self._lib is None:
            res = self.function.call([np.asarray(x, dtype=float).reshape(s, order="F")
                                      for x, s in zip(inputs, self._in_shapes, strict=True)])
            return tuple(self._shape_out(np.array(r), s, v) for r, s, v in zip(
                res, self._out_shapes, self._out_vec, strict=True))
        with self._lock:
            for v, x in zip(self._in_views, inputs, strict=True):
                v[...] = x
            if self._fn(self._arg, self._res, self._iw_p, self._w_p, 0):
                raise FloatingPointError(f"evaluation of {self.function.name()} failed")
            return tuple([v.copy() for v in self._out_views])

    @staticmethod
    def _shape_out(r: np.ndarray, shape: tuple[int, int], vec: bool) -> np.ndarray:
        r = r.reshape(shape)
        return r[:, 0] if vec else r

    def batch(self, *inputs: np.ndarray, broadcast: tuple[bool, ...] | None = None
              ) -> tuple[np.ndarray, ...]:
        """Evaluate on ``N`` inputs at once.

        Args:
            *inputs: One array per input, each of shape (N, *input_shape); an input marked in
                ``broadcast`` is given once, of the input's shape, and shared by all N.
            broadcast: Per input, whether it is shared.

        Returns:
            One array per output, of shape (N, *output_shape) ((N, n) for column outputs).
        """
        if not self._ready:
            self._prepare()
        bc = broadcast or (False,) * len(inputs)
        n = next(np.shape(x)[0] for x, b in zip(inputs, bc, strict=True) if not b)
        if n == 0:
            return tuple(np.empty((0, r) if v else (0, r, c))
                         for (r, c), v in zip(self._out_shapes, self._out_vec, strict=True))
        if self._lib is None:
            return self._batch_casadi(inputs, bc, n)
        ins, in_strides = [], []
        for x, (r, c), b in zip(inputs, self._in_shapes, bc, strict=True):
            x = np.asarray(x, dtype=float)
            if b:
                arr = np.ascontiguousarray(np.reshape(x, (r, c)).T)
                in_strides.append(0)
            else:
                arr = np.ascontiguousarray(np.reshape(x, (n, r, c)).transpose(0, 2, 1))
                in_strides.append(r * c)
            ins.append(arr)
        outs = [np.empty((n, c, r)) for r, c in self._out_shapes]
        in_p = (ctypes.c_void_p * len(ins))(*[a.ctypes.data for a in ins])
        out_p = (ctypes.c_void_p * len(outs))(*[a.ctypes.data for a in outs])
        in_s = (ctypes.c_longlong * len(ins))(*in_strides)
        out_s = (ctypes.c_longlong * len(outs))(*[r * c for r, c in self._out_shapes])
        iw = np.zeros_like(self._iw)
        w = np.zeros_like(self._w)
        if self._batch(in_p, out_p, in_s, out_s, n, iw.ctypes.data, w.ctypes.data):
            raise FloatingPointError(f"batch evaluation of {self.function.name()} failed")
        return tuple(
            o[:, 0, :] if v else o.transpose(0, 2, 1)
            for o, v in zip(outs, self._out_vec, strict=True)
        )

    def _batch_casadi(self, inputs: tuple, bc: tuple[bool, ...], n: int) -> tuple[np.ndarray, ...]:
        fm = self._maps.get(n)
        if fm is None:
            if len(self._maps) > 16:
                self._maps.clear()
            fm = self._maps[n] = self.function.map(n, "serial")
        args = []
        for x, (r, c), b in zip(inputs, self._in_shapes, bc, strict=True):
            x = np.asarray(x, dtype=float)
            if b:
                args.append(np.tile(np.reshape(x, (r, c)), (1, n)))
            else:
                args.append(np.reshape(x, (n, r, c)).transpose(1, 0, 2).reshape(r, n * c))
        res = fm.call(args)
        outs = []
        for o, (r, c), v in zip(res, self._out_shapes, self._out_vec, strict=True):
            a = np.array(o).reshape(r, n, c).transpose(1, 0, 2)
            outs.append(a[:, :, 0] if v else a)
        return tuple(outs)
