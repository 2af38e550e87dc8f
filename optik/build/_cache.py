"""The on-disk cache: libraries compiled atomically, each with a checksum checked before a load.

A library is written to a temporary folder and moved into place, then its SHA-256 goes into a
``.sha256`` file next to it. :func:`verified` is what every load checks first: a damaged
library (or checksum file) is deleted and rebuilt, never loaded; a library without its
checksum may be another process's write in progress and is replaced atomically. Processes
sharing a cache (pytest-xdist workers, Ray workers, several notebooks) compile a library once:
the first holds a lock file next to it (``.so.lock``, POSIX ``flock``), the others wait and
load what it wrote.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from .. import _log
from ._names import content_name
from ._toolchain import BuildError, cache_dir, compiler

__all__ = ["FLAGS", "OPT_LEVELS", "VERSION", "base_flags", "compile_source"]

# -ffp-contract=off: no fused multiply-adds, so the compiled code rounds exactly as CasADi's
# virtual machine does (bit-identical results on every evaluation path and machine).
#: The compiler flags of every library (before a library's own).
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off")
#: The values ``$OPTIK_OPT_LEVEL`` may take (``-O<level>``).
OPT_LEVELS = ("0", "1", "2", "3", "s", "g")


def base_flags() -> tuple[str, ...]:
    """:data:`FLAGS` with the optimisation level of ``$OPTIK_OPT_LEVEL`` (default ``2``).

    The level applies to every library whose own flags name none (those that do, e.g. the
    tapes' ``-O1`` and DAQP's ``-O3``, keep theirs: their flags come later and win). Without
    ``-ffast-math`` every level rounds exactly alike, so a lower level (``1``: 55-75 % of the
    compile time of ``2`` for a large library, about the same for a small one) changes how
    long a first build takes and how fast the code runs, never an answer. The test suite
    compiles at ``1``. The level is part of the cache key.

    Raises:
        BuildError: ``OPTIK_OPT_LEVEL`` is none of :data:`OPT_LEVELS`.
    """
    level = os.environ.get("OPTIK_OPT_LEVEL", "2").strip() or "2"
    if level not in OPT_LEVELS:
        raise BuildError(f"OPTIK_OPT_LEVEL must be one of {', '.join(OPT_LEVELS)} (-O<level>), "
                         f"got {level!r}")
    return (f"-O{level}", *FLAGS[1:])


#: Part of every cache key: bump it when the generated code changes meaning.
VERSION = "2"

#: Held while a library is compiled or loaded in this process.
build_lock = threading.RLock()


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file, in hex."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sidecar(lib: Path) -> Path:
    """The checksum file of ``lib``."""
    return lib.with_name(lib.name + ".sha256")


def verified(lib: Path) -> bool:
    """Whether ``lib`` exists and matches the checksum written after it."""
    try:
        expected = sidecar(lib).read_text().strip()
        return bool(expected) and sha256_file(lib) == expected
    except OSError:
        return False


def discard(lib: Path) -> None:
    """Delete ``lib`` and its checksum file (what exists of them)."""
    for p in (sidecar(lib), lib):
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


def lock_file(lib: Path) -> Path:
    """The lock file of ``lib``'s build (held by the one process compiling it)."""
    return lib.with_name(lib.name + ".lock")


@contextlib.contextmanager
def _process_lock(lib: Path) -> Iterator[None]:
    """Hold ``lib``'s build lock against other processes (a no-op without ``fcntl``).

    The kernel releases it when its holder dies, so a killed build never blocks the next.
    """
    try:
        import fcntl
    except ImportError:  # no POSIX locks (Windows): two processes may both compile
        yield
        return
    try:
        fh = open(lock_file(lib), "a")  # closed below, after the unlock
    except OSError:  # a read-only cache folder fails later with its own message
        yield
        return
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
    finally:
        fh.close()


def compile_into(cc: str, src: str, lib: Path, flags: Sequence[str]) -> None:
    """Compile ``src`` into ``lib`` atomically, then write its checksum file.

    Another process compiling the same library holds its lock: this one waits for it and
    returns without compiling when the library it finished verifies.
    """
    d = lib.parent
    try:
        d.mkdir(parents=True, exist_ok=True)
        with _process_lock(lib), tempfile.TemporaryDirectory(dir=d, prefix=".optik-tmp") as tmp:
            if verified(lib):  # built by the process whose lock this one waited for
                return
            c_file = Path(tmp) / "src.c"
            c_file.write_text(src)
            out = Path(tmp) / "lib.so"
            t0 = time.perf_counter()
            proc = subprocess.run([cc, *base_flags(), *flags, str(c_file), "-o", str(out), "-lm"],
                                  capture_output=True, text=True, timeout=600, check=False)
            if proc.returncode != 0:
                raise BuildError(f"{Path(cc).name} failed on {lib.stem} (exit code "
                                 f"{proc.returncode}):\n{proc.stderr[-3000:]}")
            if verified(lib):  # another process finished the same library meanwhile
                return
            digest = sha256_file(out)
            os.replace(out, lib)
            _atomic_write(sidecar(lib), digest + "\n")
            _log.compiled(lib.stem, time.perf_counter() - t0, path=lib)
    except subprocess.SubprocessError as e:
        raise BuildError(f"compiling {lib.stem} failed: {e}") from e
    except OSError as e:
        raise BuildError(f"cannot write the compiled library {lib} ({e}); set OPTIK_CACHE_DIR "
                         "to a writable folder") from e


def library_path(label: str, material: str) -> Path:
    """Where the library identified by ``material`` (source, compiler, flags) is cached."""
    return cache_dir() / f"{content_name(label, material, digits=24)}.so"


def cache_key(*parts: str) -> str:
    """What identifies a library: the cache version, then its compiler, flags and source."""
    return "\0".join([VERSION, *parts])


def compile_source(source: str, *, name: str, flags: Sequence[str] = ()) -> Path:
    """Compile hand-made C (e.g. what a CasADi plugin loads) into a cached, verified library.

    For code that is loaded by something else than :func:`~optik.build.build`
    (``casadi.nlpsol`` takes the path of a library of its generated functions): the same
    content-named cache, atomic writes and checksum verification, no loading here.

    Args:
        source: The complete C translation unit.
        name: A readable label for the file name.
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
    path = library_path(name, cache_key("source", cc, " ".join(base_flags()), " ".join(flags),
                                               source))
    with build_lock:
        if not verified(path):
            discard(path)
            compile_into(cc, source, path, list(flags))
    return path
