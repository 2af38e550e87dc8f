"""C entries: a Python function's common call handed straight to a robot's thin C call.

:func:`c_entry` wraps :func:`optik.solvers.api.solve`, :func:`c_method` the methods
``Robot.fk`` / ``jacobian`` / ``fk_jacobian``, in the callable of ``c/entry.c`` (compiled once,
cached like every library; on the extension backend only). A call it recognises -- ``solve``
with the robot and the target positional and ``method`` ``"auto"`` / ``"lm"``; a method
called with ``q`` alone -- goes straight to the robot's thin C call (``robot._lm_thin`` with
the call's keywords as given; ``robot._fk_tip`` and the like), and everything else, and
whatever the thin call leaves (``None``), to the Python function with the same arguments: a
call the thin call answers costs no Python frame. The object carries the function's
attributes (``__doc__``, ``__wrapped__``, ``__name__``, ``__qualname__``, ``__module__``), so
``inspect.signature``, ``help()`` and pickling by name see the function, and binds as a
method like a function; the type checker reads the functions themselves (the wraps happen
outside ``TYPE_CHECKING``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from importlib import resources
from typing import Any

from ._library import build
from ._toolchain import BuildError, backend

__all__ = ["c_entry", "c_method", "entry_c"]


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


def _wrapped(impl: Callable[..., Any], *args: Any) -> Callable[..., Any]:
    make = _make()
    if make is None:
        return impl
    entry = make(impl, *args)
    functools.update_wrapper(entry, impl)
    return entry  # type: ignore[no-any-return]


def c_entry(impl: Callable[..., Any], robot_type: type) -> Callable[..., Any]:
    """``impl`` (``solve``) behind the C pre-dispatch of the thin LM solve, or ``impl``.

    ``impl`` itself where the extension backend is not this process's or the library does not
    build (no compiler, ``OPTIK_COMPILE=0``, ``OPTIK_EXTENSION=0``, an unwritable cache).
    """
    return _wrapped(impl, robot_type)


def c_method(impl: Callable[..., Any], robot_type: type, fast: str) -> Callable[..., Any]:
    """The method ``impl`` behind the C call of ``getattr(robot, fast)(q)``, or ``impl``.

    A call ``robot.meth(q)`` (nothing else) of an exact ``robot_type`` is that attribute's
    call; ``impl`` runs when it answers ``None`` and for every other call. ``impl`` itself
    where :func:`c_entry` gives its ``impl``.
    """
    return _wrapped(impl, robot_type, fast)
