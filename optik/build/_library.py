"""``build``: CasADi functions plus hand-written C, compiled once, cached, verified, loaded.

Everything goes into one translation unit, compiled into a shared library in the cache under a
hash of its source.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from . import _toolchain
from ._names import c_name
from ._toolchain import BuildError, cache_dir, compiler, extension_flags

if TYPE_CHECKING:
    from ._function import CompiledFunction

__all__ = ["Library", "build"]

# -ffp-contract=off: no fused multiply-adds, so the compiled code rounds exactly as CasADi's
# virtual machine does (bit-identical results on every evaluation path and machine).
_FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off")
_VERSION = "2"

_EXT_PRELUDE = """\
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#define OPTIK_EXTENSION 1
"""


def _is_matrix(r: int, c: int) -> bool:
    return r > 1 and c > 1


def _row_major_twin(f: ca.Function) -> ca.Function | None:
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


def _wrappers(f: ca.Function, twin: ca.Function | None) -> str:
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


def _entry_point(f: ca.Function, vec: Sequence[bool]) -> str:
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

static PyObject* {n}_optik_call(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {{
  const casadi_real* in[{max(1, n_in)}] = {{0}};
  casadi_real* out[{max(1, n_out)}] = {{0}};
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
  for (i = 0; i < {n_out}; ++i) {{
    outs[i] = PyArray_SimpleNew({n}_optik_nd[i], {n}_optik_dims[i], NPY_DOUBLE);
    if (!outs[i]) goto fail;
    out[i] = (casadi_real*)PyArray_DATA((PyArrayObject*)outs[i]);
  }}
  if ({n}_optik_rm_(in, out, {n}_optik_iw, {n}_optik_w)) {{
    PyErr_SetString(PyExc_FloatingPointError, "evaluation of {n} failed");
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
"""


def _module_def(module: str, entries: Sequence[tuple[str, str]]) -> str:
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


# ---------------------------------------------------------------------------- the disk cache
def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _sidecar(lib: Path) -> Path:
    return lib.with_name(lib.name + ".sha256")


def _verified(lib: Path) -> bool:
    """Whether ``lib`` exists and matches the checksum written after it."""
    try:
        expected = _sidecar(lib).read_text().strip()
        return bool(expected) and _sha256_file(lib) == expected
    except OSError:
        return False


def _discard(lib: Path) -> None:
    for p in (_sidecar(lib), lib):
        try:
            p.unlink()
        except OSError:
            pass


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".optik-tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _compile_into(cc: str, src: str, lib: Path, flags: Sequence[str]) -> None:
    """Compile ``src`` into ``lib`` atomically, then write its checksum file."""
    d = lib.parent
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=d, prefix=".optik-tmp") as tmp:
            c_file = Path(tmp) / "src.c"
            c_file.write_text(src)
            out = Path(tmp) / "lib.so"
            proc = subprocess.run([cc, *_FLAGS, *flags, str(c_file), "-o", str(out), "-lm"],
                                  capture_output=True, text=True, timeout=600, check=False)
            if proc.returncode != 0:
                raise BuildError(f"{Path(cc).name} failed on {lib.stem} (exit code "
                                 f"{proc.returncode}):\n{proc.stderr[-3000:]}")
            if _verified(lib):  # another process finished the same library meanwhile
                return
            digest = _sha256_file(out)
            os.replace(out, lib)
            _atomic_write(_sidecar(lib), digest + "\n")
    except subprocess.SubprocessError as e:
        raise BuildError(f"compiling {lib.stem} failed: {e}") from e
    except OSError as e:
        raise BuildError(f"cannot write the compiled library {lib} ({e}); set OPTIK_CACHE_DIR "
                         "to a writable folder") from e


# ---------------------------------------------------------------------------- the library
class Library:
    """A loaded shared library made by :func:`build`.

    Attributes:
        path: The cached ``.so`` file.
        backend: ``"extension"`` (CPython entry points compiled in) or ``"ctypes"``.
        functions: The CasADi functions compiled into it, by name.
        matrix_outputs: The output names its CPython entry points return as matrices even
            with one column.
    """

    def __init__(self, path: Path, backend: str, functions: dict[str, ca.Function],
                 cdll: ctypes.CDLL, module: Any | None) -> None:
        self.path = path
        self.backend = backend
        self.functions = functions
        self._cdll = cdll
        self._module = module
        self._compiled: dict[tuple, CompiledFunction] = {}
        self._lock = threading.Lock()
        self.matrix_outputs: frozenset[str] = frozenset()
        self.work_sizes: dict[str, tuple[int, int]] = {}

    def __repr__(self) -> str:
        return f"Library({self.path.name!r}, backend={self.backend!r}, " \
               f"functions={sorted(self.functions)})"

    def function(self, name: str, *, matrix_outputs: Collection[str] = ()
                 ) -> CompiledFunction:
        """The evaluator of one compiled CasADi function (made once per name and options).

        Args:
            name: The ``casadi.Function``'s name.
            matrix_outputs: Outputs returned as matrices even with one column (see
                :class:`~optik.build.CompiledFunction`).

        Raises:
            BuildError: No function of that name in this library (the message lists them).
        """
        from ._function import CompiledFunction

        f = self.functions.get(name)
        if f is None:
            raise BuildError(f"no function {name!r} in {self.path.name}; it has "
                             f"{sorted(self.functions)}")
        key = (name, tuple(sorted(matrix_outputs)))
        with self._lock:
            cf = self._compiled.get(key)
            if cf is None:
                cf = self._compiled[key] = CompiledFunction(
                    f, matrix_outputs=matrix_outputs, library=self)
        return cf

    def symbol(self, name: str, restype: Any = ctypes.c_int, argtypes: Sequence[Any] = ()
               ) -> Any:
        """A C symbol of the library (e.g. a function of ``extra_c``) as a ctypes function.

        Args:
            name: The C name.
            restype: Its ctypes return type (``None`` for ``void``).
            argtypes: Its ctypes argument types.

        Raises:
            BuildError: The library has no such symbol.
        """
        try:
            fn = getattr(self._cdll, name)
        except AttributeError as e:
            raise BuildError(f"no C symbol {name!r} in {self.path.name}") from e
        fn.restype = restype
        fn.argtypes = list(argtypes)
        return fn

    def method(self, name: str) -> Callable[..., Any] | None:
        """A CPython entry point compiled into the library, or ``None`` on the ctypes backend.

        Args:
            name: One of ``methods=`` of :func:`build`, or a CasADi function's name.
        """
        return None if self._module is None else getattr(self._module, name, None)


_libraries: dict[str, Library] = {}
_build_lock = threading.RLock()


def build(functions: ca.Function | Sequence[ca.Function], *, extra_c: str = "",
          name: str | None = None, methods: Sequence[str] = (),
          matrix_outputs: Collection[str] = (), flags: Sequence[str] = (),
          backend: str | None = None) -> Library:
    """Generate C for CasADi functions and hand-written C, compile once, load.

    All functions go into one translation unit with, for each function ``f``: CasADi's
    ``f(arg, res, iw, w, mem)``, size macros (``f_SZ_ARG``, ``f_SZ_RES``, ``f_SZ_IW``,
    ``f_SZ_W``), ``f_optik_rm`` (row-major inputs and outputs, work arrays of
    ``f_OPTIK_SZ_IW`` / ``f_OPTIK_SZ_W``) and ``f_optik_batch`` (a C loop). ``extra_c``
    follows and may call all of them by name (CasADi's column-major ``f`` itself is compiled
    in only when ``extra_c`` is given; SX functions are otherwise generated row-major). On
    the extension backend the unit starts with ``Python.h`` and numpy's headers and defines
    ``OPTIK_EXTENSION``; ``extra_c`` can then define its own ``METH_FASTCALL`` entry points
    (guarded by ``#ifdef OPTIK_EXTENSION``) and list them in ``methods``.

    The library is cached in :func:`~optik.build.cache_dir` under a hash of its whole source,
    the compiler and the flags, written atomically with a checksum file that is checked before
    every load; a damaged or unloadable library is deleted and rebuilt. In one process a
    library is built and loaded once.

    Args:
        functions: The ``casadi.Function`` (s), with distinct valid C names
            (see :func:`~optik.build.c_name`).
        extra_c: C code appended after the generated code.
        name: A readable stem for the file name (default: the first function's name).
        methods: C names of CPython fast-call entry points defined in ``extra_c``
            (``PyObject* f(PyObject* self, PyObject* const* args, Py_ssize_t nargs)``);
            registered only on the extension backend, reached with :meth:`Library.method`.
        matrix_outputs: Output names the CPython entry points return as matrices even with
            one column (other (n, 1) outputs are returned as (n,) vectors).
        flags: Extra compiler flags.
        backend: ``"extension"`` or ``"ctypes"`` to force a path (default: from
            :func:`~optik.build.backend`; ``"ctypes"`` when that is ``"casadi"``).

    Returns:
        The loaded :class:`Library`.

    Raises:
        BuildError: No compiler (or ``OPTIK_COMPILE=0``), a compile error, an unwritable cache,
            or a library that cannot be loaded even after a rebuild.
    """
    fs = [functions] if isinstance(functions, ca.Function) else list(functions)
    names = [f.name() for f in fs]
    if len(set(names)) != len(names):
        raise BuildError(f"function names must be distinct, got {names}")
    cc = compiler()
    if cc is None:
        raise BuildError("no C compiler: install cc/gcc/clang (or set CC), and do not set "
                         "OPTIK_COMPILE=0")
    if backend is None:
        b = "extension" if _toolchain.backend() == "extension" else "ctypes"
    elif backend in ("extension", "ctypes"):
        b = backend
    else:
        raise BuildError(f"backend must be 'extension' or 'ctypes', got {backend!r}")
    ext = extension_flags() if b == "extension" else None
    if ext is None:
        b = "ctypes"
    if fs:
        cg = ca.CodeGenerator(f"{names[0]}.c", {"with_header": False,
                                                 "casadi_int": "long long int"})
        twins = [_row_major_twin(f) for f in fs]
        for f, t in zip(fs, twins, strict=True):
            if t is None or extra_c:  # extra C may call f itself, by name
                cg.add(f)
            if t is not None:
                cg.add(t)
        code = cg.dump() + "".join(_wrappers(f, t) for f, t in zip(fs, twins, strict=True))
    else:
        code = "#include <math.h>\n"
    stem = c_name(name)[:40] if name is not None else (names[0][:40] if names else "optik")
    if b == "extension":
        vecs = {f.name(): [f.size2_out(i) == 1 and f.name_out(i) not in matrix_outputs
                           for i in range(f.n_out())] for f in fs}
        body = _EXT_PRELUDE + code + "".join(_entry_point(f, vecs[f.name()]) for f in fs) \
            + "\n" + extra_c + "\n"
        tag = f"{sys.version}|{np.__version__}|{'|'.join(ext or [])}|{','.join(methods)}"
    else:
        body = code + "\n" + extra_c + "\n"
        tag = ""
    key = hashlib.sha256("\0".join([_VERSION, b, cc, " ".join(_FLAGS), " ".join(flags), tag,
                                    body]).encode()).hexdigest()[:24]
    with _build_lock:
        module = f"_optik_{key}"
        src = body
        if b == "extension":
            entries = [(n, f"{n}_optik_call") for n in names] + [(m, m) for m in methods]
            src = body + _module_def(module, entries)
        path = cache_dir() / f"{stem}_{key}.so"
        lib = _libraries.get(key)
        if lib is not None:
            if lib.path != path or not _verified(path):  # cache cleared or moved: refill it
                try:
                    _discard(path)
                    _compile_into(cc, src, path, [*flags, *(ext or [])])
                except BuildError:
                    pass  # the loaded library stays usable
            return lib
        try:
            lib = _load_verified(path, cc, src, [*flags, *(ext or [])], b, module,
                                 dict(zip(names, fs, strict=True)))
            lib.work_sizes = {f.name(): work_sizes(f, t)[2:] for f, t in zip(fs, twins,
                                                                            strict=True)}
            lib.matrix_outputs = frozenset(matrix_outputs)
        except BuildError:
            if b != "extension" or backend == "extension":
                raise
            # The entry points did not compile or load (broken headers): plain C instead.
            return build(fs, extra_c=extra_c, name=name, methods=methods,
                         matrix_outputs=matrix_outputs, flags=flags, backend="ctypes")
        _libraries[key] = lib
        return lib


def _load_verified(path: Path, cc: str, src: str, flags: list[str], b: str, module: str,
                   functions: dict[str, ca.Function]) -> Library:
    """Load ``path`` if its checksum matches, else (re)build it; rebuild once on a bad load."""
    err: Exception | None = None
    for _attempt in range(2):
        if not _verified(path):
            if _sidecar(path).exists():  # a damaged library (or checksum file): delete both
                _discard(path)
            # (a library without its checksum may be another process's write in progress: it
            # is replaced atomically, never loaded)
            _compile_into(cc, src, path, flags)
        try:
            mod = None
            if b == "extension":
                spec = importlib.util.spec_from_file_location(module, path)
                if spec is None or spec.loader is None:
                    raise ImportError(f"cannot import {path}")
                mod = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(mod)
            cdll = ctypes.CDLL(str(path))
            return Library(path, b, functions, cdll, mod)
        except (ImportError, OSError) as e:
            err = e
            _discard(path)
    raise BuildError(f"the compiled library {path.name} cannot be loaded: {err}")


def compile_source(source: str, *, name: str, flags: Sequence[str] = ()) -> Path:
    """Compile hand-made C (e.g. what a CasADi plugin loads) into a cached, verified library.

    For code that is loaded by something else than :func:`build` (``casadi.nlpsol`` takes
    the path of a library of its generated functions): the same content-hashed cache, atomic
    writes and checksum verification, no loading here.

    Args:
        source: The complete C translation unit.
        name: A readable stem for the file name.
        flags: Extra compiler flags.

    Returns:
        The path of the verified ``.so`` in :func:`~optik.build.cache_dir`.

    Raises:
        BuildError: No compiler, a compile error or an unwritable cache.
    """
    cc = compiler()
    if cc is None:
        raise BuildError("no C compiler: install cc/gcc/clang (or set CC), and do not set "
                         "OPTIK_COMPILE=0")
    key = hashlib.sha256("\0".join([_VERSION, "source", cc, " ".join(_FLAGS), " ".join(flags),
                                    source]).encode()).hexdigest()[:24]
    path = cache_dir() / f"{c_name(name)[:40]}_{key}.so"
    with _build_lock:
        if not _verified(path):
            _discard(path)
            _compile_into(cc, source, path, list(flags))
    return path
