"""Shared helpers for the benchmarks: environment report, timing, the robots of the race."""

from __future__ import annotations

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


def per_call(fn: Callable[[], object], *, repeat: int = 5, min_time: float = 0.2) -> float:
    """Median over ``repeat`` runs of the time per call [s], each run >= ``min_time``."""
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
    n = max(1, int(n * (min_time / max(dt, 1e-9))))
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t) / n)
    return float(np.median(runs))
