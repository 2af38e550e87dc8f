"""The method registry: every IK method is a name, an options spec and two run functions.

:func:`optik.solve`, :func:`optik.solve_all` and :func:`optik.method_options` dispatch through
this registry and nothing else. A method lives in one module that builds a :class:`Method`
and calls :func:`register` once; adding a method is that module and its import in
:mod:`optik.solvers` (or, from user code or a test, one :func:`register` call).

Example:
    >>> from optik.solvers import Method, OptionSpec, register
    >>> register(Method("mine", OptionSpec(), run=my_run))  # doctest: +SKIP
    >>> optik.solve(robot, T, method="mine")  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..exceptions import InvalidOptionError, SolverNotFoundError
from .options import OptionSpec

if TYPE_CHECKING:  # pragma: no cover
    from numpy.typing import ArrayLike

    from ..robot import Robot
    from .result import IKResult

__all__ = ["Method", "get", "method_names", "register", "unregister"]

#: run(robot, target, q0, options) -> IKResult
RunOne = Callable[["Robot", "ArrayLike", "ArrayLike | None", dict[str, Any]], "IKResult"]
#: run_all(robot, target, q0, options) -> list[IKResult]
RunAll = Callable[["Robot", "ArrayLike", "ArrayLike | None", dict[str, Any]], "list[IKResult]"]


@dataclass(frozen=True)
class Method:
    """One IK method.

    Attributes:
        name: The name callers pass as ``method=``.
        options: What :func:`optik.solve` accepts for it (with defaults).
        run: ``run(robot, target, q0, options) -> IKResult``; ``options`` holds every option
            of ``options``, already validated.
        run_all: ``run_all(robot, target, q0, options) -> list[IKResult]`` for
            :func:`optik.solve_all` (the distinct solutions), or ``None`` if the method
            returns one solution only.
        all_options: The spec :func:`optik.solve_all` validates against (default:
            ``options``); e.g. more restarts by default and a deduplication tolerance.
        summary: One line for listings.
        requires: ``requires() -> str | None``: why the method cannot run in this process
            (e.g. no C compiler), or ``None`` when it can; ``None`` for a method that always
            runs. Problem files skip such a method with the reason.
    """

    name: str
    options: OptionSpec
    run: RunOne
    run_all: RunAll | None = None
    all_options: OptionSpec | None = None
    summary: str = ""
    requires: Callable[[], str | None] | None = None

    def unavailable(self) -> str | None:
        """Why the method cannot run here, or ``None`` (see ``requires``)."""
        return None if self.requires is None else self.requires()

    def validate(self, given: Mapping[str, Any], *, all_solutions: bool = False
                 ) -> dict[str, Any]:
        """The options of one call, checked (see :meth:`OptionSpec.validate`)."""
        spec = (self.all_options or self.options) if all_solutions else self.options
        return spec.validate(given, method=self.name)


_REGISTRY: dict[str, Method] = {}


def register(method: Method, *, replace: bool = False) -> Method:
    """Make ``method`` available by its name; returns it.

    Raises:
        InvalidOptionError: The name is taken (pass ``replace=True`` to replace it).
    """
    if not isinstance(method, Method):
        raise InvalidOptionError(f"register() takes a Method, got {type(method).__name__}")
    if method.name in _REGISTRY and not replace:
        raise InvalidOptionError(f"method {method.name!r} is already registered",
                                 option="method", valid=_REGISTRY)
    _REGISTRY[method.name] = method
    return method


def unregister(name: str) -> None:
    """Remove a method (e.g. one a test registered)."""
    _REGISTRY.pop(name, None)


def get(name: Any) -> Method:
    """The method called ``name``.

    Raises:
        SolverNotFoundError: Unknown (or non-string) name; the message lists the methods.
    """
    if not isinstance(name, str) or name not in _REGISTRY:
        raise SolverNotFoundError(name if isinstance(name, str) else repr(name), _REGISTRY,
                                  kind="method")
    return _REGISTRY[name]


def method_names() -> list[str]:
    """The registered method names, sorted."""
    return sorted(_REGISTRY)
