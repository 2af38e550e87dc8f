"""Libraries and their evaluators: :func:`build`, :class:`Library`, :class:`CompiledFunction`.

:func:`build` puts CasADi functions and hand-written C into one translation unit, compiles it
into a shared library cached under a digest of its source (:mod:`._cache`) and loads it as a
:class:`Library`; :meth:`Library.function` hands out a :class:`CompiledFunction`, the numpy
evaluator of one function, which builds its own library lazily when made directly. The three
live in one module because each needs the other: a library makes evaluators, an evaluator
made alone makes a library.
"""

from __future__ import annotations

import ctypes
import importlib.util
import sys
import threading
import warnings
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import _log
from ..exceptions import OptikWarning
from . import _cache, _codegen, _toolchain
from ._names import content_digest
from ._toolchain import BuildError, compiler, extension_flags

__all__ = ["CompiledFunction", "Library", "build", "compile_functions"]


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


def build(functions: ca.Function | Sequence[ca.Function], *, extra_c: str = "",
          name: str | None = None, methods: Sequence[str] = (),
          matrix_outputs: Collection[str] = (), flags: Sequence[str] = (),
          backend: str | None = None, column_major: bool | None = None) -> Library:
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

    A library too big to compile quickly as straight-line code (more than
    :data:`optik.build._tape.STRAIGHT_BUDGET` SX instructions in all) has its large functions
    evaluated from instruction tapes instead: the same C names and work sizes, the same
    results bit for bit, a build time that grows linearly in their size.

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
        column_major: Compile CasADi's column-major ``f`` of every function too (default:
            when ``extra_c`` is given); ``False`` for ``extra_c`` that calls only the
            row-major wrappers (half the code to compile).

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
    code, twins, code_flags = _codegen.unit(
        fs, column_major=bool(extra_c) if column_major is None else column_major)
    cflags = [*code_flags, *flags]  # the caller's last: they win
    label = name if name is not None else (names[0] if names else "optik")
    if b == "extension":
        vecs = {f.name(): [f.size2_out(i) == 1 and f.name_out(i) not in matrix_outputs
                           for i in range(f.n_out())] for f in fs}
        body = _codegen.EXT_PRELUDE + code + "".join(
            _codegen.entry_point(f, vecs[f.name()]) for f in fs) + "\n" + extra_c + "\n"
        tag = f"{sys.version}|{np.__version__}|{'|'.join(ext or [])}|{','.join(methods)}"
    else:
        body = code + "\n" + extra_c + "\n"
        tag = ""
    material = _cache.cache_key(b, cc, " ".join(_cache.base_flags()), " ".join(cflags), tag,
                                body)
    key = content_digest(material, digits=24)
    with _cache.build_lock:
        module = f"_optik_{key}"
        src = body
        if b == "extension":
            entries = [(n, f"{n}_optik_call") for n in names] + [(m, m) for m in methods]
            entries += [(f"{f.name()}_optik_{x}", f"{f.name()}_optik_{x}") for f in fs
                        if _codegen.has_checked_entry(f) for x in ("q", "Q")]
            src = body + _codegen.module_def(module, entries)
        path = _cache.library_path(label, material)
        lib = _libraries.get(key)
        if lib is not None:
            if lib.path != path or not _cache.verified(path):  # cache cleared or moved: refill it
                try:
                    _cache.discard(path)
                    _cache.compile_into(cc, src, path, [*cflags, *(ext or [])])
                except BuildError:
                    pass  # the loaded library stays usable
            return lib
        try:
            lib = _load_verified(path, cc, src, [*cflags, *(ext or [])], b, module,
                                 dict(zip(names, fs, strict=True)))
            lib.work_sizes = {f.name(): _codegen.work_sizes(f, t)[2:]
                              for f, t in zip(fs, twins, strict=True)}
            lib.matrix_outputs = frozenset(matrix_outputs)
        except BuildError:
            if b != "extension" or backend == "extension":
                raise
            # The entry points did not compile or load (broken headers): plain C instead.
            return build(fs, extra_c=extra_c, name=name, methods=methods,
                         matrix_outputs=matrix_outputs, flags=flags, backend="ctypes",
                         column_major=column_major)
        _libraries[key] = lib
        return lib


def compile_functions(functions: Sequence[ca.Function], *, name: str,
                      flags: Sequence[str] = ()) -> Path:
    """Generate CasADi functions as a library of CasADi's external API, compile, cache.

    For code loaded by CasADi itself: ``casadi.nlpsol(name, plugin, str(path), opts)`` with
    the functions of an ``nlpsol`` (its ``oracle()`` and every ``get_function(name)``), or
    ``casadi.external(f_name, str(path))``. The largest SX functions of a library too big to
    compile as straight-line code are written as tapes (see :mod:`optik.build._tape`: the
    same results, bit for bit, compiled in a fraction of the time); the cache is that of
    :func:`~optik.build.compile_source`.

    Args:
        functions: The functions, with distinct names.
        name: A readable label for the file name (and the code generator's name).
        flags: Extra compiler flags.

    Returns:
        The path of the verified ``.so``.

    Raises:
        BuildError: No compiler, a compile error or an unwritable cache.
    """
    fs = list(functions)
    names = [f.name() for f in fs]
    if len(set(names)) != len(names):
        raise BuildError(f"function names must be distinct, got {names}")
    if compiler() is None:
        raise BuildError("no C compiler: install cc/gcc/clang (or set CC), and do not set "
                         "OPTIK_COMPILE=0")
    code, code_flags = _codegen.external_unit(fs, name=name)
    return _cache.compile_source(code, name=name, flags=[*code_flags, *flags])


_fallbacks: set[str] = set()


def _fell_back(name: str, exc: BuildError) -> None:
    """Say once per cause that compiled code is not available (the VM is ~30x slower)."""
    why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if why in _fallbacks:
        return
    _fallbacks.add(why)
    msg = (f"{name} could not be compiled, so CasADi's virtual machine evaluates it (same "
           f"answers, ~30x slower): {why}")
    _log.get_logger("build").warning(msg)
    warnings.warn(msg, OptikWarning, stacklevel=4)


def _load_verified(path: Path, cc: str, src: str, flags: list[str], b: str, module: str,
                   functions: dict[str, ca.Function]) -> Library:
    """Load ``path`` if its checksum matches, else (re)build it; rebuild once on a bad load."""
    err: Exception | None = None
    for _attempt in range(2):
        if not _cache.verified(path):
            if _cache.sidecar(path).exists():  # a damaged library (or checksum file): delete both
                _cache.discard(path)
            # (a library without its checksum may be another process's write in progress: it
            # is replaced atomically, never loaded)
            _cache.compile_into(cc, src, path, flags)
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
            _cache.discard(path)
    raise BuildError(f"the compiled library {path.name} cannot be loaded: {err}")


class CompiledFunction:
    """A dense CasADi function evaluated from numpy, compiled to C where possible.

    Every input and output must be dense. Inputs are numpy arrays (already validated by the
    caller) of the input's shape ((n,) for a column); outputs are new C-contiguous float64
    arrays of the function's shapes, bit-identical on every evaluation path.

    Made by :meth:`optik.build.Library.function`, or directly: the library is then built
    lazily, on the first numeric call, with :func:`optik.build.build` (falling back to the
    CasADi virtual machine when that is impossible).

    Args:
        f: The CasADi function (dense inputs/outputs).
        compile: ``True`` to compile to C when :func:`optik.build.backend` allows it (the
            default), ``False`` to always use the CasADi virtual machine.
        matrix_outputs: Names of outputs returned as matrices even when they have one
            column (e.g. the Jacobian of a one-joint robot); other (n, 1) outputs are
            returned as (n,) vectors.
        library: A library from :func:`optik.build.build` that contains ``f``.

    Attributes:
        function: The wrapped ``casadi.Function`` (also usable symbolically).
        matrix_outputs: The ``matrix_outputs`` given.
        backend: ``"c"`` or ``"casadi"`` (known after the first call).
        entry: How a single call reaches the C code: ``"extension"`` (a CPython entry point,
            ~0.5 us), ``"ctypes"`` (~3 us), or ``None`` for the CasADi backend.
        checked: On the extension path, for a function of one column input (known after the
            first call): the validated fast call ``checked(q)``, which evaluates a finite
            float64 vector (or list/tuple of numbers) of the input's length and returns the
            output (the tuple of outputs when several), and returns ``None`` without
            evaluating for anything else (the caller's own validation then says why);
            ``None`` on the other paths.
        checked_batch: The same for (N, dof) float64 arrays, N >= 1 (one C loop, the
            outputs stacked, each (N, *shape)), or ``None``.
    """

    def __init__(self, f: ca.Function, *, compile: bool = True,
                 matrix_outputs: Collection[str] = (), library: Library | None = None) -> None:
        self.function = f
        self.matrix_outputs = tuple(matrix_outputs)
        self._in_shapes = [(f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())]
        self._out_shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
        # per output: returned as a vector (a column output not named in matrix_outputs)
        self._out_vec = [c == 1 and f.name_out(i) not in self.matrix_outputs
                         for i, (_, c) in enumerate(self._out_shapes)]
        self._out_views_shape = [(r,) if v else (r, c)
                                 for (r, c), v in zip(self._out_shapes, self._out_vec,
                                                      strict=True)]
        self._lock = threading.Lock()
        self._lib: Library | None = library
        self._ext: Callable[..., tuple] | None = None
        self._compile = compile
        self._ready = False
        self.backend = "casadi"
        self.entry: str | None = None
        self.checked: Callable[[Any], Any] | None = None
        self.checked_batch: Callable[[Any], Any] | None = None
        self._maps: dict[int, ca.Function] = {}

    def __repr__(self) -> str:
        return f"CompiledFunction({self.function.name()!r}, backend={self.backend!r}, " \
               f"entry={self.entry!r})"

    # Compilation is lazy: nothing is built until the first numeric call.
    def _prepare(self) -> None:
        with self._lock:
            if self._ready:
                return
            lib = self._lib
            if lib is None and self._compile and _toolchain.backend() != "casadi":
                try:
                    lib = build([self.function], matrix_outputs=self.matrix_outputs)
                except BuildError as exc:
                    _fell_back(self.function.name(), exc)
                    lib = None
            if lib is not None:
                self._bind(lib)
            self._ready = True

    def _bind(self, lib: Library) -> None:
        f = self.function
        name = f.name()
        self._lib = lib
        self._fn = lib.symbol(name + "_optik_rm", ctypes.c_int, [ctypes.c_void_p] * 4)
        self._batch = lib.symbol(name + "_optik_batch", ctypes.c_int,
                                 [ctypes.c_void_p] * 4 + [ctypes.c_longlong]
                                 + [ctypes.c_void_p] * 2)
        sz_iw, sz_w = lib.work_sizes[name]
        self._iw = np.zeros(sz_iw, dtype=np.int64)
        self._w = np.zeros(sz_w)
        self.backend = "c"
        ext = raw_ext = lib.method(name) if lib.backend == "extension" else None
        if ext is not None and set(lib.matrix_outputs) != set(self.matrix_outputs):
            shapes = self._out_views_shape
            raw = ext

            def ext(*inputs: np.ndarray) -> tuple:  # another vector/matrix choice
                return tuple(np.reshape(o, s) for o, s in zip(raw(*inputs), shapes,
                                                              strict=True))
        self._ext = ext
        self.entry = "extension" if ext is not None else "ctypes"
        if ext is not None and ext is raw_ext:
            self.checked = lib.method(name + "_optik_q")
            self.checked_batch = lib.method(name + "_optik_Q")
        if ext is None:
            # Persistent single-call buffers, C-ordered, of the functions' own shapes.
            self._in_bufs = [np.zeros((r,) if c == 1 else (r, c)) for r, c in self._in_shapes]
            self._out_bufs = [np.zeros(s) for s in self._out_views_shape]
            self._arg = (ctypes.c_void_p * max(1, len(self._in_bufs)))(
                *[b.ctypes.data for b in self._in_bufs])
            self._res = (ctypes.c_void_p * max(1, len(self._out_bufs)))(
                *[b.ctypes.data for b in self._out_bufs])
            self._iw_p, self._w_p = self._iw.ctypes.data, self._w.ctypes.data

    def __call__(self, *inputs: np.ndarray) -> tuple[np.ndarray, ...]:
        """Evaluate once.

        Args:
            *inputs: One array per function input, of the input's shape (vectors may be 1-D).

        Returns:
            One C-contiguous float64 array per output, of the output's shape; (n, 1) outputs
            not in ``matrix_outputs`` are returned as (n,).
        """
        if self._ext is not None:
            return self._ext(*inputs)
        if not self._ready:
            self._prepare()
            if self._ext is not None:
                return self._ext(*inputs)
        if self._lib is None:
            res = self.function.call([np.asarray(x, dtype=float).reshape(s)
                                      for x, s in zip(inputs, self._in_shapes, strict=True)])
            return tuple(np.ascontiguousarray(np.asarray(r, dtype=float).reshape(s))
                         for r, s in zip(res, self._out_views_shape, strict=True))
        with self._lock:
            for b, x in zip(self._in_bufs, inputs, strict=True):
                b[...] = np.reshape(x, b.shape)
            if self._fn(self._arg, self._res, self._iw_p, self._w_p):
                raise FloatingPointError(f"evaluation of {self.function.name()} failed")
            return tuple([b.copy() for b in self._out_bufs])

    def batch(self, *inputs: np.ndarray, broadcast: tuple[bool, ...] | None = None
              ) -> tuple[np.ndarray, ...]:
        """Evaluate on ``N`` inputs at once (a C loop on the compiled paths).

        Args:
            *inputs: One array per input, each of shape (N, *input_shape); an input marked in
                ``broadcast`` is given once, of the input's shape, and shared by all N.
            broadcast: Per input, whether it is shared.

        Returns:
            One C-contiguous array per output, of shape (N, *output_shape) ((N, n) for
            column outputs).
        """
        if not self._ready:
            self._prepare()
        bc = broadcast or (False,) * len(inputs)
        n = next(np.shape(x)[0] for x, b in zip(inputs, bc, strict=True) if not b)
        if n == 0:
            return tuple(np.empty((0, *s)) for s in self._out_views_shape)
        if self._lib is None:
            return self._batch_casadi(inputs, bc, n)
        ins, in_strides = [], []
        for x, (r, c), b in zip(inputs, self._in_shapes, bc, strict=True):
            if b:
                ins.append(np.ascontiguousarray(np.reshape(x, (r, c)), dtype=float))
                in_strides.append(0)
            else:
                ins.append(np.ascontiguousarray(np.reshape(x, (n, r, c)), dtype=float))
                in_strides.append(r * c)
        outs = [np.empty((n, *s)) for s in self._out_views_shape]
        in_p = (ctypes.c_void_p * max(1, len(ins)))(*[a.ctypes.data for a in ins])
        out_p = (ctypes.c_void_p * max(1, len(outs)))(*[a.ctypes.data for a in outs])
        in_s = (ctypes.c_longlong * max(1, len(ins)))(*in_strides)
        out_s = (ctypes.c_longlong * max(1, len(outs)))(*[r * c for r, c in self._out_shapes])
        iw = np.zeros_like(self._iw)
        w = np.zeros_like(self._w)
        if self._batch(in_p, out_p, in_s, out_s, n, iw.ctypes.data, w.ctypes.data):
            raise FloatingPointError(f"batch evaluation of {self.function.name()} failed")
        return tuple(outs)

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
        for o, (r, c), s in zip(res, self._out_shapes, self._out_views_shape, strict=True):
            a = np.asarray(o, dtype=float).reshape(r, n, c).transpose(1, 0, 2)
            outs.append(np.ascontiguousarray(a.reshape(n, *s)))
        return tuple(outs)
