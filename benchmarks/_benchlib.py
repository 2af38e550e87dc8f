"""Shared helpers for the benchmarks: environment report, timing, the robots of the race."""

from __future__ import annotations

import math
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

RACE = {  # name: (URDF under example-robot-data's robots folder, base, tip)
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_link8"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_base", "link_eef"),
}


def erd_dir() -> Path:
    """example-robot-data's robots folder (installed by the pip package)."""
    for p in sys.path:
        d = Path(p) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    raise SystemExit("example-robot-data is not installed: pip install -e '.[bench]'")


def environment() -> str:
    """One paragraph: machine, Python and library versions."""
    import casadi

    import optik

    lines = [
        f"machine: {platform.machine()} {platform.processor() or ''} cores={os.cpu_count()}",
        f"python {platform.python_version()}, numpy {np.__version__}, casadi "
        f"{casadi.__version__}, optik {optik.__version__}",
    ]
    try:
        import pinocchio

        lines.append(f"pinocchio {pinocchio.__version__}")
    except ImportError:
        pass
    return "\n".join(lines)


def _calls_per_run(fn: Callable[[], object], min_time: float) -> int:
    """How many calls of ``fn`` (called once first: warm) take about ``min_time`` [s]."""
    fn()
    n = 1
    while True:
        t = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t
        if dt >= min_time / 4:
            break
        n *= 4
    return max(1, int(n * (min_time / max(dt, 1e-9))))


def per_call(fn: Callable[[], object], *, repeat: int = 5, min_time: float = 0.2) -> float:
    """Median over ``repeat`` runs of the time per call [s], each run >= ``min_time``."""
    n = _calls_per_run(fn, min_time)
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t) / n)
    return float(np.median(runs))


def interleaved(fns: dict[str, Callable[[], object]], *, repeat: int = 15,
                min_time: float = 0.02) -> dict[str, float]:
    """The best time per call [s] of each of ``fns`` over ``repeat`` interleaved runs.

    Each run of each function lasts about ``min_time``; the runs of the functions alternate,
    so that a change of the machine's load hits all of them alike, and the minimum is the
    figure least disturbed by the other processes of a shared machine.
    """
    counts = {k: _calls_per_run(fn, min_time) for k, fn in fns.items()}
    best = dict.fromkeys(fns, math.inf)
    for _ in range(repeat):
        for k, fn in fns.items():
            n = counts[k]
            t = time.perf_counter()
            for _ in range(n):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t) / n)
    return best


def serve(worker: object) -> None:
    """A peer's worker loop (run in the peer's own venv): one JSON command per stdin line.

    ``{"method": {kwargs}}`` calls ``worker.method(**kwargs)`` and writes its dict as one JSON
    line; an exception is written back as ``{"error": "..."}`` for the benchmark to print.
    """
    import json

    for line in sys.stdin:
        (name, args), = json.loads(line).items()
        try:
            out = getattr(worker, name)(**args)
        except Exception as exc:  # reported to the benchmark, which prints it
            out = {"error": f"{type(exc).__name__}: {exc}"}
        sys.stdout.write(json.dumps(out) + "\n")
        sys.stdout.flush()


class Peer:
    """A peer's worker (see :func:`serve`) in its own Python, asked one command at a time.

    ``with Peer(python, script) as peer: peer.ask(setup={...})``; an error of the worker
    ends the benchmark with its message.
    """

    def __init__(self, python: str, script: Path) -> None:
        import subprocess

        self.proc = subprocess.Popen([python, str(script)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)

    def ask(self, **cmd: dict) -> dict:
        import json

        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        out = json.loads(self.proc.stdout.readline())
        if "error" in out:
            raise SystemExit(f"{Path(str(self.proc.args[1])).stem}: {out['error']}")
        return out

    def __enter__(self) -> Peer:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=30)
