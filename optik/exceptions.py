"""The exceptions optik raises: every one derives from :class:`OptikError`.

A broken *input* is an exception; a solver that does not converge is not (it returns a
result with a status).
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "FrameNotFoundError",
    "InvalidInputError",
    "InvalidOptionError",
    "NonFiniteError",
    "OptikError",
    "ShapeError",
    "SolverNotFoundError",
    "URDFError",
    "UnknownRobotError",
    "UnsupportedJointError",
]


def _listing(names: Iterable[str]) -> str:
    return ", ".join(repr(n) for n in names)


class OptikError(Exception):
    """Base class of every error raised by optik."""


class InvalidInputError(OptikError, ValueError):
    """An argument has the wrong value (shape, finiteness, range, ...)."""


class ShapeError(InvalidInputError):
    """An array argument has the wrong shape.

    Attributes:
        name: The argument's name.
        expected: The expected shape, as text.
        actual: The shape received.
    """

    def __init__(self, name: str, expected: str, actual: tuple[int, ...]) -> None:
        self.name = name
        self.expected = expected
        self.actual = tuple(actual)
        super().__init__(f"{name} must have shape {expected}, got shape {self.actual}")


class NonFiniteError(InvalidInputError):
    """An array argument contains NaN or infinity.

    Attributes:
        name: The argument's name.
        indices: The flat indices of the non-finite entries.
    """

    def __init__(self, name: str, indices: list[int]) -> None:
        self.name = name
        self.indices = list(indices)
        super().__init__(
            f"{name} contains NaN or infinite values at flat indices {self.indices[:10]}"
            + (" ..." if len(self.indices) > 10 else "")
        )


class FrameNotFoundError(OptikError, KeyError):
    """A frame name is not part of the model.

    Attributes:
        frame: The name asked for.
        frames: The names that exist.
    """

    def __init__(self, frame: object, frames: Iterable[str]) -> None:
        self.frame = frame
        self.frames = list(frames)
        super().__init__(f"unknown frame {frame!r}; valid frames: [{_listing(self.frames)}]")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class URDFError(OptikError, ValueError):
    """A URDF file or string is malformed or cannot be used.

    Attributes:
        source: The file path (or ``"<string>"``).
        cause: What is wrong.
    """

    def __init__(self, source: str, cause: str) -> None:
        self.source = source
        self.cause = cause
        super().__init__(f"URDF {source}: {cause}")


class UnsupportedJointError(URDFError):
    """A URDF joint of a kind optik does not model (mimic, floating, planar, closed loop).

    Attributes:
        joint: The joint's name.
        kind: What makes it unsupported.
    """

    def __init__(self, source: str, joint: str, kind: str) -> None:
        self.joint = joint
        self.kind = kind
        super().__init__(source, f"joint {joint!r} is unsupported ({kind})")


class UnknownRobotError(OptikError, KeyError):
    """The name of a built-in robot is unknown.

    Attributes:
        name: The name asked for.
        names: The names that exist.
    """

    def __init__(self, name: str, names: Iterable[str]) -> None:
        self.name = name
        self.names = sorted(names)
        super().__init__(f"unknown robot {name!r}; built-in robots: [{_listing(self.names)}]")

    def __str__(self) -> str:
        return str(self.args[0])


class InvalidOptionError(OptikError, TypeError):
    """An option is not accepted, or has a value it cannot take.

    Attributes:
        option: The option's name.
        valid: The options (or values) that are accepted.
    """

    def __init__(self, message: str, *, option: str = "", valid: Iterable[str] = ()) -> None:
        self.option = option
        self.valid = sorted(valid)
        super().__init__(message)


class SolverNotFoundError(OptikError, ValueError):
    """The method or backend asked for does not exist or is not installed.

    Attributes:
        name: The name asked for.
        available: The names that can be used.
        kind: What was asked for (``"method"``, ``"QP backend"``), for the message.
    """

    def __init__(self, name: str, available: Iterable[str], hint: str = "", *,
                 kind: str = "method") -> None:
        self.name = name
        self.available = sorted(available)
        self.kind = kind
        msg = f"unknown {kind} {name!r}; available: [{_listing(self.available)}]"
        super().__init__(msg + (f". {hint}" if hint else ""))
