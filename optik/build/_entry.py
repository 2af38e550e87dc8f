"""optik.solve's C entry: a call the thin LM solve answers costs no Python frame.

:func:`c_entry` wraps :func:`optik.solvers.api.solve` in the callable of ``c/entry.c``
(compiled once, cached like every library; on the extension backend only): a call with the
robot and the target positional and ``method`` ``"auto"`` / ``"lm"`` goes straight to the
robot's thin C call (``robot._lm_thin``, :func:`optik.solvers.lm.method.install_thin`) with
the call's keywords as given, and everything else -- and whatever the thin call leaves
(``None``) -- to the Python function with the same arguments. The object carries the
function's attributes (``__doc__``, ``__wrapped__``, ``__name__``, ``__qualname__``,
``__module__``), so ``inspect.signature``, ``help()`` and pickling by name see the function,
and it binds as a method like a function; the type checker reads the function's overloads
(the wrap happens outside ``TYPE_CHECKING``). Methods such as ``Robot.fk`` stay Python
functions: the interpreter's specialised calls of them cost what such an entry saves
(measured: ``robot.fk(q)`` no faster, a named frame 0.2 us slower).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from importlib import resources
from typing import Any

from ._library import build
from ._toolchain import BuildError, backend

__all__ = ["c_entry", "entry_c"]


@functools.cache
def entry_c() -> str:
    """The text of ``c/entry.c`` (package data)."""
    return resources.files(__package__).joinpath("c/entry.c").read_text(encoding="utf-8")


@functools.cache
def _make() -> Callable[..., Any] | None:
    """``optik_entry_make`` of the compiled ``entry.c``, or ``None`` where it cannot be had."""
    if backend() != "extension":
        return None
    try:
        lib = build([], extra_c=entry_c(), name="optik_entry", methods=["optik_entry_make"],
                    column_major=False)
    except BuildError:
        return None
    return lib.method("optik_entry_make")


def c_entry(impl: Callable[..., Any], robot_type: type) -> Callable[..., Any]:
    """``impl`` (``solve``) behind the C pre-dispatch of the thin LM solve, or ``impl``.

    ``impl`` itself where the extension backend is not this process's or the library does not
    build (no compiler, ``OPTIK_COMPILE=0``, ``OPTIK_EXTENSION=0``, an unwritable cache).
    """
    make = _make()
    if make is None:
        return impl
    entry = make(impl, robot_type)
    functools.update_wrapper(entry, impl)
    return entry  # type: ignore[no-any-return]
