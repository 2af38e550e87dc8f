"""optik.solve's C entry: a call the thin LM solve answers costs no Python frame.

:func:`c_entry` wraps :func:`optik.solvers.api.solve` in the callable of ``entry.c``
(compiled once, cached like every library; on the extension backend only): a call with the
robot and the target positional and ``method`` ``"auto"`` / ``"lm"`` goes straight to the
robot's thin C call (``robot._lm_thin``, :func:`optik.solvers.lm.method.install_thin`) with
its options, and everything else -- and whatever the thin call leaves (``None``) -- to the
Python function with the same arguments. The object carries the function's attributes
(``__doc__``, ``__wrapped__``, ``__name__``, ``__qualname__``, ``__module__``), so
``inspect.signature``, ``help()`` and pickling by name see the function; the type checker reads
the function's overloads (the wrap happens outside ``TYPE_CHECKING``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from importlib import resources
from typing import Any

from ..build import BuildError, backend, build

__all__ = ["c_entry", "entry_c"]


@functools.cache
def entry_c() -> str:
    """The text of ``entry.c`` (package data)."""
    return resources.files(__package__).joinpath("entry.c").read_text(encoding="utf-8")


def c_entry(impl: Callable[..., Any], robot_type: type) -> Callable[..., Any]:
    """``impl`` behind the C pre-dispatch of ``entry.c``, or ``impl`` itself.

    ``impl`` itself where the extension backend is not this process's or the library does not
    build (no compiler, ``OPTIK_COMPILE=0``, ``OPTIK_EXTENSION=0``, an unwritable cache).
    """
    if backend() != "extension":
        return impl
    try:
        lib = build([], extra_c=entry_c(), name="optik_entry", methods=["optik_entry_make"],
                    column_major=False)
    except BuildError:
        return impl
    make = lib.method("optik_entry_make")
    if make is None:  # pragma: no cover - the library fell back to ctypes
        return impl
    entry = make(impl, robot_type)
    functools.update_wrapper(entry, impl)
    return entry  # type: ignore[no-any-return]
