"""Small helpers shared by the case-study scripts: arguments, tables, figures, FK checks."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
try:
    import optik  # noqa: F401
except ImportError:  # run from a checkout without installing optik
    sys.path.insert(0, str(ROOT))

DEFAULT_OUT = Path(__file__).resolve().parent / "output"


def parse_args(argv: Sequence[str] | None, description: str) -> argparse.Namespace:
    """``--quick`` (small run) and ``--out DIR`` (where figures go; created)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="a small, fast run")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                   help="output folder for the figures (default: examples/output)")
    args = p.parse_args(list(argv) if argv is not None else None)
    args.out.mkdir(parents=True, exist_ok=True)
    return args


def fmt(x: object, digits: int = 4) -> str:
    """A compact cell: floats with ``digits`` significant digits, arrays as (a, b, c)."""
    if isinstance(x, np.ndarray | list | tuple):
        return "(" + ", ".join(fmt(v, digits) for v in x) + ")"
    if isinstance(x, float | np.floating):
        v = float(x)
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e4):
            return f"{v:.{max(digits - 2, 1)}e}"
        return f"{v:.{digits}g}" if abs(v) >= 1 else f"{v:.{digits}f}".rstrip("0").rstrip(".")
    return str(x)


def table(headers: Sequence[str], rows: Sequence[Sequence[object]], title: str = "") -> str:
    """Print (and return) a plain-text table with left-aligned columns."""
    cells = [[str(h) for h in headers]] + [[c if isinstance(c, str) else fmt(c) for c in r]
                                           for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    text = (f"\n{title}\n" if title else "\n") + "\n".join(lines)
    print(text)
    return text


def save(fig, out: Path, name: str) -> Path:
    """Save a matplotlib figure as ``out/name`` (PNG) and close it."""
    import matplotlib.pyplot as plt

    path = Path(out) / name
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    print(f"saved {path}")
    return path


def fk_errors(robot, q, target) -> tuple[float, float]:
    """Position [m] and orientation [rad] error of ``robot.fk(q)`` w.r.t. ``target``.

    Computed here from the forward kinematics alone, independently of any solver. ``target``
    is a (2,) planar position, a (3,) position (orientation error 0) or a (4, 4) pose.
    """
    T = robot.fk(np.asarray(q, dtype=float))
    tgt = np.asarray(target, dtype=float)
    if tgt.shape in ((2,), (3,)):
        return float(np.linalg.norm(T[: tgt.shape[0], 3] - tgt)), 0.0
    E = T[:3, :3].T @ tgt[:3, :3]
    s = 0.5 * np.linalg.norm([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    c = 0.5 * (np.trace(E) - 1.0)
    return float(np.linalg.norm(T[:3, 3] - tgt[:3, 3])), float(math.atan2(s, c))


def wrap(q) -> np.ndarray:
    """Angles brought to [-pi, pi)."""
    return np.remainder(np.asarray(q, dtype=float) + math.pi, 2 * math.pi) - math.pi


def angle_distance(robot, a, b) -> float:
    """Max-norm distance between two configurations, revolute joints taken modulo 2 pi."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    rev = np.asarray(robot.revolute, dtype=bool)
    d[rev] = wrap(d[rev])
    return float(np.max(np.abs(d)))


def cycle_period(qh, max_period: int = 6, tol: float = 1e-6) -> int | None:
    """Smallest p >= 2 with q[-1-j] == q[-1-j-p] (to tol) for j < p: a p-cycle."""
    for p in range(2, max_period + 1):
        if len(qh) > 2 * p and all(np.max(np.abs(qh[-1 - j] - qh[-1 - j - p])) < tol
                                   for j in range(p)):
            return p
    return None
