"""What every closed form shares: the result types, the DH table, candidates and their assembly.

The solvers of :mod:`optik.solvers.analytic` work on a :class:`DHTable`: the robot's DH table
in the *standard* convention (a modified/Craig table is rewritten into its standard equivalent
by :mod:`.structure`), plus the robot itself for chains of link transforms (evaluated by its own
compiled kinematics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...joints import difference, wrap_angle

__all__ = ["AnalyticOutcome", "AnalyticSolution"]

FloatArray = NDArray[np.float64]

_DEDUP_TOL = 1e-9
#: A wrist (or a ZYZ decomposition) with ``|sin| <= _ROT_TOL`` is singular.
ROT_TOL = 1e-12


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class AnalyticSolution:
    """One closed-form IK solution.

    Attributes:
        q: (dof,) joint values [rad] or [m]; revolute angles wrapped to (-pi, pi].
        label: The branch, e.g. ``"shoulder left, elbow down, wrist flip"``.
        singular: ``None`` for a regular solution; otherwise why it is special, e.g. the
            solution is one member of an infinite family (which joint is arbitrary and the
            representative chosen), or two branches coincide here.
    """

    q: np.ndarray
    label: str
    singular: str | None = None


@dataclass(frozen=True)
class AnalyticOutcome:
    """Everything the closed form says about one target.

    Attributes:
        solutions: All distinct solutions (empty when the target is unreachable).
        reachable: Whether the target can be reached exactly.
        best_effort: (dof,) when unreachable: a closest-ish configuration (the arm stretched
            or folded toward the target, every out-of-range cosine clipped); else ``None``.
        message: Human-readable summary, e.g. ``"target at r=2.5 beyond reach l1+l2=2"``.
    """

    solutions: list[AnalyticSolution]
    reachable: bool
    best_effort: np.ndarray | None
    message: str


# ---------------------------------------------------------------------------- transforms
def rz(t: float) -> FloatArray:
    """(3, 3) rotation by ``t`` [rad] about z."""
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ry(t: float) -> FloatArray:
    """(3, 3) rotation by ``t`` [rad] about y."""
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def dh_row(a: float, d: float, alpha: float, theta: float) -> FloatArray:
    """Standard DH link transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, (4, 4)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def inv(T: FloatArray) -> FloatArray:
    """Inverse of a (4, 4) rigid transform."""
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


# ---------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class DHTable:
    """A robot's DH table in the standard convention, in numpy, and the robot itself.

    Single link transforms (:meth:`row`) are part of the closed-form derivations; chains of
    them (:meth:`fk`) are evaluated by the robot's own compiled kinematics.

    Attributes:
        a: (n,) link lengths [m] (standard convention).
        d: (n,) link offsets [m].
        alpha: (n,) link twists [rad].
        theta: (n,) joint angle offsets [rad].
        types: ``"R"``/``"P"`` per joint.
        convention: The convention the robot was *built* with (``"standard"`` or
            ``"modified"``); the arrays above are standard in both cases.
        base: (4, 4) world -> standard DH frame 0, or ``None`` for the identity.
        tool: (4, 4) last DH frame -> tip, or ``None``.
        posts: ``{k: P}``: the standard frame ``k`` is the robot's frame ``link<k>`` times
            ``P`` (for a modified table, k < n; for a tool folded into the last row, k = n).
        robot: The robot (for :meth:`fk`); ``None`` for a bare table.
    """

    a: FloatArray
    d: FloatArray
    alpha: FloatArray
    theta: FloatArray
    types: str
    convention: str = "standard"
    base: FloatArray | None = None
    tool: FloatArray | None = None
    posts: dict[int, FloatArray] = field(default_factory=dict)
    robot: Any = None

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.types)

    @cached_property
    def base_inv(self) -> FloatArray | None:
        """Inverse of :attr:`base` (``None`` for the identity)."""
        return None if self.base is None else inv(self.base)

    def row(self, i: int, qi: float) -> FloatArray:
        """Transform of row ``i`` (0-based) at joint value ``qi``."""
        if self.types[i] == "R":
            return dh_row(self.a[i], self.d[i], self.alpha[i], self.theta[i] + qi)
        return dh_row(self.a[i], self.d[i] + qi, self.alpha[i], self.theta[i])

    def fk(self, q: ArrayLike, upto: int | None = None) -> FloatArray:
        """(4, 4) pose of the standard DH frame ``upto`` (default: the last) in DH frame 0."""
        n = self.n if upto is None else upto
        T = self.robot.fk(np.asarray(q, dtype=float), f"link{n}")
        if n in self.posts:
            T = T @ self.posts[n]
        return T if self.base_inv is None else self.base_inv @ T

    @property
    def size(self) -> float:
        """A length scale of the robot [m]: sum of ``|a|`` and ``|d|``."""
        return float(np.abs(self.a).sum() + np.abs(self.d).sum())


# ---------------------------------------------------------------------------- candidates
@dataclass
class Cand:
    """A candidate solution under construction."""

    q: list[float]
    labels: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def fmt(x: float) -> str:
    """A length or angle for a message."""
    return f"{x:.6g}"


def failure(fails: list[str]) -> str:
    """One message for the branches that failed: the first reason, and how many more."""
    more = len(fails) - 1
    return fails[0] + (f" (and {more} more branch{'es' if more > 1 else ''} out of reach)"
                       if more else "")


def finalize(cands: list[Cand], robot: Any) -> list[AnalyticSolution]:
    """Wrap, deduplicate (angles modulo 2 pi) and freeze the candidates of ``robot``."""
    if not cands:
        return []
    raw = np.array([c.q for c in cands], dtype=float)
    Q = np.where(robot.revolute, wrap_angle(raw), raw)
    sols: list[AnalyticSolution] = []
    kept: list[int] = []
    for i, c in enumerate(cands):
        q = Q[i]
        if kept and np.min(np.max(np.abs(difference(robot, Q[kept], q)), axis=1)) <= _DEDUP_TOL:
            continue
        kept.append(i)
        notes = list(dict.fromkeys(c.notes))
        sols.append(AnalyticSolution(q=q, label=", ".join(c.labels),
                                     singular="; ".join(notes) if notes else None))
    return sols
