"""C names from arbitrary text: every robot, frame or link name gives a valid, unique symbol."""

from __future__ import annotations

import hashlib
import re

__all__ = ["c_name"]

_MAX_BODY = 48


def c_name(text: str, *, prefix: str = "f") -> str:
    """A valid C identifier (and ``casadi.Function`` name) for any text.

    The readable part keeps the ASCII letters and digits of ``text`` (every other run of
    characters becomes one ``_``), is cut to 48 characters, and is followed by a short hash of
    the *original* text, so that different texts (``"tool_0"`` and ``"tool__0"``, or two long
    names with a common beginning) never give the same name. The result starts with a letter,
    has no double or leading underscore and is at most ~60 characters long.

    Args:
        text: Any string (unicode, spaces, punctuation, leading digits, any length).
        prefix: Letter(s) put in front when the readable part does not start with a letter.

    Returns:
        The identifier, e.g. ``c_name("my robot!") == "my_robot_<10 hex digits>"``.
    """
    body = re.sub(r"[^0-9A-Za-z]+", "_", text).strip("_")[:_MAX_BODY].rstrip("_")
    if not body or not body[0].isalpha() or body.startswith("casadi"):
        body = f"{prefix}_{body}" if body else prefix
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:10]
    return f"{body}_{digest}"
