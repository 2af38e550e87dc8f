"""Compiler discovery, the on-disk cache folder, and the evaluation path of this process."""

from __future__ import annotations

import os
import shutil
import sysconfig
import threading
from pathlib import Path
from typing import Literal

import numpy as np

from ..exceptions import OptikError

__all__ = ["Backend", "BuildError", "backend", "cache_dir", "clear_cache", "compiler"]

#: How compiled code is reached from Python.
Backend = Literal["extension", "ctypes", "casadi"]

_OFF = ("0", "false", "no", "off")


class BuildError(OptikError, RuntimeError):
    """C code could not be generated, compiled or loaded (no compiler, a compile error, ...).

    Compiled kinematics never raise it: they fall back to the CasADi virtual machine.
    """


def _disabled(var: str) -> bool:
    return os.environ.get(var, "1").strip().lower() in _OFF


def cache_dir() -> Path:
    """The folder where compiled libraries are cached.

    ``$OPTIK_CACHE_DIR``, default ``~/.cache/optik``.
    """
    d = os.environ.get("OPTIK_CACHE_DIR")
    return Path(d) if d else Path.home() / ".cache" / "optik"


def clear_cache() -> int:
    """Delete the compiled libraries in :func:`cache_dir`; returns how many were removed.

    Their checksum and lock files and any leftover temporary build folders go too. Libraries already
    loaded in this process stay usable; later ones are rebuilt on demand.
    """
    d = cache_dir()
    n = 0
    if not d.is_dir():
        return 0
    for f in d.iterdir():
        try:
            if f.suffix == ".so" and f.is_file():
                f.unlink()
                n += 1
            elif f.name.endswith((".so.sha256", ".so.lock")) or f.name.startswith(".optik-tmp"):
                if f.is_dir():
                    shutil.rmtree(f, ignore_errors=True)
                else:
                    f.unlink()
        except OSError:
            pass
    return n


_compilers: dict[tuple[str | None, ...], str | None] = {}


def compiler() -> str | None:
    """The C compiler optik uses, or ``None``.

    ``$CC``, else ``cc``, ``gcc``, ``clang``; ``None`` if compilation is disabled
    (``OPTIK_COMPILE=0``) or no compiler is found. Looked up once per value of
    ``OPTIK_COMPILE``, ``CC`` and ``PATH`` (the search is ~14 ``stat`` calls; a solver may ask
    at every call).
    """
    key = tuple(os.environ.get(k) for k in ("OPTIK_COMPILE", "CC", "PATH"))
    if key in _compilers:
        return _compilers[key]
    found = None
    if not _disabled("OPTIK_COMPILE"):
        cc = os.environ.get("CC")
        for c in ([cc] if cc else []) + ["cc", "gcc", "clang"]:
            found = shutil.which(c)
            if found:
                break
    _compilers[key] = found
    return found


def extension_flags() -> list[str] | None:
    """Include flags for a CPython entry point, or ``None``.

    ``None`` where Python's or numpy's headers are missing, or with ``OPTIK_EXTENSION=0``.
    """
    if _disabled("OPTIK_EXTENSION"):
        return None
    try:
        inc = sysconfig.get_paths()["include"]
        np_inc = np.get_include()
    except (KeyError, AttributeError, OSError):
        return None
    if not (Path(inc) / "Python.h").is_file() or not (
            Path(np_inc) / "numpy" / "arrayobject.h").is_file():
        return None
    return [f"-I{inc}", f"-I{np_inc}"]


_choice: dict[tuple, Backend] = {}
_choice_lock = threading.Lock()


def backend() -> Backend:
    """The evaluation path of this process, decided once.

    From ``OPTIK_COMPILE``, ``OPTIK_EXTENSION``, ``CC``, and whether a compiler and the headers
    exist (decided again only if one of these variables changes).

    Returns:
        ``"extension"``: compiled C called through a CPython entry point (~0.5 us a call);
        ``"ctypes"``: compiled C called through ctypes (~3 us; no Python headers, or
        ``OPTIK_EXTENSION=0``); ``"casadi"``: CasADi's virtual machine (no compiler, or
        ``OPTIK_COMPILE=0``). Results are bit-identical on every path.
    """
    key = tuple(os.environ.get(v) for v in ("OPTIK_COMPILE", "OPTIK_EXTENSION", "CC"))
    b = _choice.get(key)
    if b is None:
        with _choice_lock:
            if compiler() is None:
                b = "casadi"
            elif extension_flags() is None:
                b = "ctypes"
            else:
                b = "extension"
            _choice[key] = b
    return b
