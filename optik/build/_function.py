"""``CompiledFunction``: a dense CasADi function evaluated from numpy on the process's path."""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable, Collection

import casadi as ca
import numpy as np

from . import _toolchain
from ._library import Library, build
from ._toolchain import BuildError

__all__ = ["CompiledFunction"]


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
                except BuildError:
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
        ext = lib.method(name) if lib.backend == "extension" else None
        if ext is not None and set(lib.matrix_outputs) != set(self.matrix_outputs):
            shapes = self._out_views_shape
            raw = ext

            def ext(*inputs: np.ndarray) -> tuple:  # another vector/matrix choice
                return tuple(np.reshape(o, s) for o, s in zip(raw(*inputs), shapes,
                                                              strict=True))
        self._ext = ext
        self.entry = "extension" if ext is not None else "ctypes"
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
