"""Closed-form (analytic) inverse kinematics of the built-in robots.

Every solver here is derived from the robot's standard DH table (see :mod:`optik.dh`) and
returns *all* distinct solutions, each with a human-readable label of its branch (shoulder,
elbow, wrist). Joint limits are ignored: filtering is left to the caller. Lengths are always
read from the DH table in ``robot.model.meta["dh"]``, so a built-in robot loaded with other
parameters (``optik.robots.load("planar2r", l1=2.0)``) is solved correctly.

Conventions shared by the solvers:

* Revolute angles are wrapped to (-pi, pi]; two solutions that agree within 1e-9 (modulo
  2 pi for revolute joints) are reported once.
* A solution that is one member of an infinite family (a joint left arbitrary), or one in
  which two branches coincide (a workspace-boundary or wrist singularity), carries a
  ``singular`` text saying which; the representative chosen for an arbitrary joint is stated.
* The planar sub-problem of the elbow arms lives in the vertical plane of frame 1, with
  coordinates ``u`` (horizontal, along ``x1``) and ``v`` (vertical, along ``y1`` = world ``z``).
  "elbow up" means the elbow lies above the straight line from the shoulder to the wrist.
  "shoulder right" means the shoulder offset points to the right of the reaching direction
  (``u`` and the offset have the same sign); "left" the opposite.
* Tolerances: lengths within ``1e-12`` times the robot's size (sum of ``|a|`` and ``|d|``, or the
  target distance if larger) are treated as equal; a wrist with ``|sin q5| <= 1e-12`` is
  singular.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array
from ..exceptions import (
    InvalidInputError,
    InvalidOptionError,
    NonFiniteError,
    ShapeError,
    SolverNotFoundError,
)

__all__ = [
    "AnalyticOutcome",
    "AnalyticSolution",
    "analytic_solve",
    "supported_robots",
    "supports",
]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_DEDUP_TOL = 1e-9
_LEN_REL_TOL = 1e-12
_ROT_TOL = 1e-12
_HINT = "closed-form IK exists for these built-in robots"

FloatArray = NDArray[np.float64]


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


# ---------------------------------------------------------------------------- structure specs
@dataclass(frozen=True)
class _Spec:
    """The DH structure a closed form assumes (standard convention, no tool for positions)."""

    types: str
    alpha: tuple[float, ...]
    theta: tuple[float, ...]
    zero_a: tuple[int, ...]
    zero_d: tuple[int, ...]
    nonzero_a: tuple[int, ...]
    pose: bool


_h = _PI / 2
_SPECS: dict[str, _Spec] = {
    "planar2r": _Spec("RR", (0, 0), (0, 0), (), (0, 1), (0, 1), False),
    "rrp_polar": _Spec("RRP", (_h, _h, 0), (0, _h, 0), (0, 1, 2), (1, 2), (), False),
    "elbow_offset": _Spec("RRR", (_h, 0, 0), (0, 0, 0), (0,), (2,), (1, 2), False),
    "puma560": _Spec("R" * 6, (_h, 0, -_h, _h, -_h, 0), (0,) * 6, (0, 3, 4, 5), (1, 4), (1,),
                     True),
    "ur5": _Spec("R" * 6, (_h, 0, 0, _h, -_h, 0), (0,) * 6, (0, 3, 4, 5), (1, 2), (1, 2), True),
    "ur10": _Spec("R" * 6, (_h, 0, 0, _h, -_h, 0), (0,) * 6, (0, 3, 4, 5), (1, 2), (1, 2), True),
    "rexarm4": _Spec("RRRR", (_h, 0, 0, 0), (0,) * 4, (0,), (1, 2, 3), (1, 2), False),
}


def supported_robots() -> list[str]:
    """Names of the built-in robots that have a closed-form solver, sorted."""
    return sorted(_SPECS)


def _structure_problem(robot: object) -> str | None:
    """Why ``robot`` cannot be solved in closed form (``None`` if it can)."""
    name = getattr(robot, "name", None)
    spec = _SPECS.get(name) if isinstance(name, str) else None
    if spec is None:
        return f"robot {name!r} has no closed-form solver"
    model = getattr(robot, "model", None)
    dh = getattr(model, "meta", {}).get("dh") if model is not None else None
    if not dh:
        return f"robot {name!r} was not built from a DH table"
    n = len(spec.types)
    try:
        a = np.asarray(dh["a"], dtype=float)
        d = np.asarray(dh["d"], dtype=float)
        alpha = np.asarray(dh["alpha"], dtype=float)
        theta = np.asarray(dh["theta"], dtype=float)
    except (KeyError, TypeError, ValueError):
        return f"robot {name!r} has an incomplete DH table"
    ok = (
        dh.get("convention") == "standard"
        and dh.get("joint_types") == spec.types
        and a.shape == d.shape == alpha.shape == theta.shape == (n,)
        and np.allclose(alpha, spec.alpha, atol=1e-12, rtol=0)
        and np.allclose(theta, spec.theta, atol=1e-12, rtol=0)
        and all(a[i] == 0 for i in spec.zero_a)
        and all(d[i] == 0 for i in spec.zero_d)
        and all(a[i] != 0 for i in spec.nonzero_a)
        and (spec.pose or dh.get("tool") is None)
    )
    if ok and name == "puma560" and math.hypot(a[2], d[3]) == 0:
        ok = False
    if not ok:
        return f"robot {name!r} does not have the DH structure of the built-in {name!r}"
    return None


def supports(robot: object) -> bool:
    """Whether :func:`analytic_solve` can solve ``robot`` (a built-in with its DH structure)."""
    return _structure_problem(robot) is None


# ---------------------------------------------------------------------------- small helpers
def _wrap(x: float) -> float:
    """Angle ``x`` [rad] wrapped to (-pi, pi]."""
    w = _PI - (_PI - x) % _TWO_PI
    return w + _TWO_PI if w <= -_PI else w


def _rz(t: float) -> FloatArray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(t: float) -> FloatArray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _dh_row(a: float, d: float, alpha: float, theta: float) -> FloatArray:
    """Standard DH link transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, (4, 4)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def _inv(T: FloatArray) -> FloatArray:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


@dataclass(frozen=True)
class _Table:
    """The DH table of a robot, in numpy (standard convention), and the robot itself.

    Single link transforms (:meth:`row`) are part of the closed-form derivations; chains of
    them (:meth:`fk`) are evaluated by the robot's own compiled kinematics.
    """

    a: FloatArray
    d: FloatArray
    alpha: FloatArray
    theta: FloatArray
    types: str
    robot: Any = None
    base_inv: FloatArray | None = None

    def row(self, i: int, qi: float) -> FloatArray:
        """Transform of row ``i`` (0-based) at joint value ``qi``."""
        if self.types[i] == "R":
            return _dh_row(self.a[i], self.d[i], self.alpha[i], self.theta[i] + qi)
        return _dh_row(self.a[i], self.d[i] + qi, self.alpha[i], self.theta[i])

    def fk(self, q: ArrayLike, upto: int | None = None) -> FloatArray:
        """(4, 4) pose of DH frame ``upto`` (default: the last) in DH frame 0."""
        n = len(self.types) if upto is None else upto
        T = self.robot.fk(np.asarray(q, dtype=float), f"link{n}")
        return T if self.base_inv is None else self.base_inv @ T

    @property
    def size(self) -> float:
        """A length scale of the robot [m]: sum of ``|a|`` and ``|d|``."""
        return float(np.abs(self.a).sum() + np.abs(self.d).sum())


@dataclass
class _Cand:
    """A candidate solution under construction."""

    q: list[float]
    labels: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _failure(fails: list[str]) -> str:
    """One message for the branches that failed: the first reason, and how many more."""
    more = len(fails) - 1
    return fails[0] + (f" (and {more} more branch{'es' if more > 1 else ''} out of reach)"
                       if more else "")


# ---------------------------------------------------------------------------- sub-problems
def _elbow_up(u: float, v: float, a: float, th1: float) -> bool:
    """Whether the elbow ``a (cos th1, sin th1)`` lies above the line from 0 to ``(u, v)``."""
    eu, ev = a * math.cos(th1), a * math.sin(th1)
    cross = u * ev - v * eu
    if abs(u) > 1e-12 * math.hypot(u, v):
        return cross * u > 0
    return cross > 0


def _two_link(
    u: float, v: float, a: float, b: float, tol: float, *, joints: tuple[str, str],
    names: tuple[str, str], what: str, clip: bool,
) -> tuple[list[tuple[float, float, str, str | None]], str | None]:
    """Planar 2R: ``(u, v) = a (c1, s1) + b (c12, s12)`` with signed lengths ``a``, ``b``.

    Args:
        u: Target coordinate along the first axis [m].
        v: Target coordinate along the second axis [m].
        a: First link length [m] (sign allowed, nonzero).
        b: Second link length [m] (sign allowed, nonzero).
        tol: Length tolerance [m].
        joints: Names of the two joints, for the messages.
        names: Names of the two lengths, for the messages.
        what: Name of the target point, for the messages.
        clip: When the target is out of reach, return the clipped (stretched or folded,
            pointing at the target) solution instead of none.

    Returns:
        ``[(th1, th2, label, singular_note), ...]`` and a failure message (``None`` if
        reachable).
    """
    r = math.hypot(u, v)
    outer = abs(a) + abs(b)
    inner = abs(abs(a) - abs(b))
    fail = None
    if r > outer + tol:
        fail = f"{what} at r={_fmt(r)} beyond reach {names[0]}+{names[1]}={_fmt(outer)}"
    elif r < inner - tol:
        fail = (f"{what} at r={_fmt(r)} inside the unreachable inner radius "
                f"|{names[0]}-{names[1]}|={_fmt(inner)}")
    if fail is not None and not clip:
        return [], fail
    at_outer = r >= outer - tol
    at_inner = r <= inner + tol
    same = a * b > 0
    if at_outer or at_inner:
        th2 = 0.0 if at_outer == same else _PI
        if at_outer:
            label = "elbow straight"
            note = (f"{what} on the outer workspace boundary (r = {names[0]}+{names[1]}): "
                    "elbow up and elbow down coincide")
        else:
            label = "elbow folded"
            note = (f"{what} on the inner workspace boundary (r = |{names[0]}-{names[1]}|): "
                    "elbow up and elbow down coincide")
        if at_inner and r <= tol:
            th1 = 0.0
            note = (f"{joints[0]} arbitrary: {what} on the {joints[0]} axis (r = 0 with "
                    f"{names[0]} = {names[1]}); {joints[0]} = 0 shown")
        else:
            th1 = math.atan2(v, u) - math.atan2(b * math.sin(th2), a + b * math.cos(th2))
        return [(th1, th2, label, note)], fail
    c = min(1.0, max(-1.0, (r * r - a * a - b * b) / (2.0 * a * b)))
    out: list[tuple[float, float, str, str | None]] = []
    for sgn in (1.0, -1.0):
        th2 = sgn * math.acos(c)
        th1 = math.atan2(v, u) - math.atan2(b * math.sin(th2), a + b * math.cos(th2))
        label = "elbow up" if _elbow_up(u, v, a, th1) else "elbow down"
        out.append((th1, th2, label, None))
    return out, fail


def _shoulder(
    px: float, py: float, off: float, tol: float, *, what: str, off_name: str, clip: bool,
) -> tuple[list[tuple[float, float, str, str | None]], str | None]:
    """Base yaw of an arm whose point ``p`` satisfies ``px s1 - py c1 = off``.

    That is the shoulder equation of every elbow arm here: the point lies at the signed
    distance ``off`` along ``z1 = (s1, -c1, 0)``, and at ``u = px c1 + py s1`` along ``x1``.

    Returns:
        ``[(q1, u, label, singular_note), ...]`` and a failure message (``None`` if
        reachable).
    """
    R = math.hypot(px, py)
    if R <= tol and abs(off) <= tol:
        return [(0.0, 0.0, "shoulder on axis",
                 f"q1 arbitrary: {what} on the base z axis (px^2 + py^2 = 0); q1 = 0 shown")], None
    fail = None
    if R < abs(off) - tol:
        fail = (f"{what} at distance {_fmt(R)} from the base z axis, closer than the shoulder "
                f"offset |{off_name}|={_fmt(abs(off))}")
        if not clip:
            return [], fail
    u = math.sqrt(max(R * R - off * off, 0.0))
    phi = math.atan2(py, px)
    if u <= tol:
        note = (f"shoulder singular: {what} at distance |{off_name}| from the base z axis "
                "(px^2 + py^2 = " + off_name + "^2); left and right arm coincide")
        return [(phi + math.atan2(off, u), u, "shoulder left = right", note)], fail
    out: list[tuple[float, float, str, str | None]] = []
    for uu in (u, -u):
        if off == 0:
            side = "shoulder front" if uu > 0 else "shoulder back"
        else:
            side = "shoulder right" if (uu > 0) == (off > 0) else "shoulder left"
        out.append((phi + math.atan2(off, uu), uu, side, None))
    return out, fail


def _zyz(M: FloatArray) -> list[tuple[float, float, float, str | None]]:
    """Both ZYZ decompositions ``M = Rz(phi) Ry(theta) Rz(psi)``, theta > 0 first.

    At gimbal lock (``sin theta`` ~ 0) only one, with ``phi = 0`` and a singular note.
    ``psi`` is computed from the residual ``(Rz(phi) Ry(theta))^T M``, which keeps the
    decomposition exact even close to the singularity.
    """
    s = math.hypot(M[0, 2], M[1, 2])
    if s <= _ROT_TOL:
        if M[2, 2] > 0:
            return [(0.0, 0.0, math.atan2(M[1, 0], M[0, 0]), "theta = 0")]
        return [(0.0, _PI, math.atan2(M[1, 0], M[1, 1]), "theta = pi")]
    out: list[tuple[float, float, float, str | None]] = []
    for sgn in (1.0, -1.0):
        phi = math.atan2(sgn * M[1, 2], sgn * M[0, 2])
        theta = sgn * math.atan2(s, M[2, 2])
        N = (_rz(phi) @ _ry(theta)).T @ M
        out.append((phi, theta, math.atan2(N[1, 0], N[0, 0]), None))
    return out


# ---------------------------------------------------------------------------- per robot
_Solver = Callable[["_Table", np.ndarray, "float | None", float, bool],
                   "tuple[list[_Cand], str | None]"]


def _solve_planar2r(t: _Table, p: np.ndarray, phi: float | None, tol: float,
                    clip: bool) -> tuple[list[_Cand], str | None]:
    sols, fail = _two_link(p[0], p[1], t.a[0], t.a[1], tol, joints=("q1", "q2"),
                           names=("l1", "l2"), what="target", clip=clip)
    return [_Cand([th1, th2], [lab], [n] if n else []) for th1, th2, lab, n in sols], fail


def _solve_rrp(t: _Table, p: np.ndarray, phi: float | None, tol: float,
               clip: bool) -> tuple[list[_Cand], str | None]:
    dx, dy, dz = p[0], p[1], p[2] - t.d[0]
    h = math.hypot(dx, dy)
    rho = math.hypot(h, dz)
    if rho <= tol:
        note = ("q1, q2 arbitrary: target at the shoulder point (0, 0, d1), q3 = 0; "
                "q1 = q2 = 0 shown")
        return [_Cand([0.0, 0.0, 0.0], ["prismatic retracted (q3 = 0)"], [note])], None
    if h <= tol:
        note = "q1 arbitrary: target on the z axis (px^2 + py^2 = 0); q1 = 0 shown"
        s = 1.0 if dz > 0 else -1.0
        return [
            _Cand([0.0, s * _PI / 2, rho], ["prismatic extended (q3 > 0), q1 = 0"], [note]),
            _Cand([0.0, -s * _PI / 2, -rho], ["prismatic reversed (q3 < 0), q1 = 0"], [note]),
        ], None
    t1 = math.atan2(dy, dx)
    t2 = math.atan2(dz, h)
    return [
        _Cand([t1, t2, rho], ["prismatic extended (q3 > 0), base facing the target"]),
        _Cand([t1 + _PI, _PI - t2, rho],
              ["prismatic extended (q3 > 0), base turned away (over the top)"]),
        _Cand([t1, t2 + _PI, -rho], ["prismatic reversed (q3 < 0), base facing the target"]),
        _Cand([t1 + _PI, -t2, -rho], ["prismatic reversed (q3 < 0), base turned away"]),
    ], None


def _elbow_arm(
    pw: np.ndarray, d1: float, off: float, a2: float, b3: float, tol: float, clip: bool, *,
    off_name: str, names: tuple[str, str],
) -> tuple[list[_Cand], str | None]:
    """Shoulder yaw plus planar elbow to the wrist centre ``pw``: candidates ``[q1, q2, th3]``.

    ``th3`` is the planar elbow angle of a forearm of length ``b3``.
    """
    sh, fail = _shoulder(pw[0], pw[1], off, tol, what="wrist centre", off_name=off_name,
                         clip=clip)
    out: list[_Cand] = []
    fails = [fail] if fail else []
    for q1, u, slab, snote in sh:
        el, efail = _two_link(u, pw[2] - d1, a2, b3, tol, joints=("q2", "q3"), names=names,
                              what="wrist centre", clip=clip)
        if efail:
            fails.append(efail)
        for th2, th3, elab, enote in el:
            out.append(_Cand([q1, th2, th3], [slab, elab], [n for n in (snote, enote) if n]))
    return out, (_failure(fails) if fails and (clip or not out) else None)


def _solve_elbow_offset(t: _Table, p: np.ndarray, phi: float | None, tol: float,
                        clip: bool) -> tuple[list[_Cand], str | None]:
    return _elbow_arm(p, t.d[0], t.d[1], t.a[1], t.a[2], tol, clip, off_name="d",
                      names=("a2", "a3"))


def _solve_puma(t: _Table, T: np.ndarray, phi: float | None, tol: float,
                clip: bool) -> tuple[list[_Cand], str | None]:
    R = T[:3, :3]
    pw = T[:3, 3] - t.d[5] * R[:, 2]
    a3, d4 = t.a[2], t.d[3]
    beta = math.atan2(d4, a3)
    arm, fail = _elbow_arm(pw, t.d[0], t.d[2], t.a[1], math.hypot(a3, d4), tol, clip,
                           off_name="d3", names=("a2", "sqrt(a3^2+d4^2)"))
    out: list[_Cand] = []
    for c in arm:
        q1, q2, q3 = c.q[0], c.q[1], c.q[2] - beta
        R03 = t.fk([q1, q2, q3, 0.0, 0.0, 0.0], upto=3)[:3, :3]
        for f, theta, psi, wnote in _zyz(R03.T @ R):
            q5 = -theta  # R36 = Rz(q4) Ry(-q5) Rz(q6)
            if wnote is None:
                wlab, notes = ("wrist no flip" if q5 > 0 else "wrist flip"), c.notes
            else:
                s = "+" if theta == 0 else "-"
                wlab = "wrist singular"
                notes = [*c.notes, f"wrist singular (q5 = {'0' if theta == 0 else 'pi'}): only "
                                   f"q4 {s} q6 is determined; q4 = 0 shown"]
            out.append(_Cand([q1, q2, q3, f, q5, psi], [*c.labels, wlab], list(notes)))
    return out, fail


def _solve_ur(t: _Table, T: np.ndarray, phi: float | None, tol: float,
              clip: bool) -> tuple[list[_Cand], str | None]:
    R = T[:3, :3]
    a2, a3 = t.a[1], t.a[2]
    d4, d6 = t.d[3], t.d[5]
    p5 = T[:3, 3] - d6 * R[:, 2]
    sh, fail = _shoulder(p5[0], p5[1], d4, tol, what="wrist point (origin of frame 5)",
                         off_name="d4", clip=clip)
    fails = [fail] if fail else []
    out: list[_Cand] = []
    for q1, _u, slab, snote in sh:
        z1 = np.array([math.sin(q1), -math.cos(q1), 0.0])
        w = R.T @ z1  # z1 in tool coordinates = (s5 c6, -s5 s6, c5)
        s5 = math.hypot(w[0], w[1])
        if s5 <= _ROT_TOL:
            q5 = math.atan2(0.0, w[2])
            wrists: list[tuple[float, float, str, str | None]] = [(q5, 0.0, "wrist singular",
                       f"wrist singular (sin q5 = 0, q5 = {'0' if w[2] > 0 else 'pi'}): "
                       "q6 arbitrary (axis 6 parallel to axes 2, 3, 4; q2, q3, q4 follow q6); "
                       "q6 = 0 shown")]
        else:
            wrists = [(math.atan2(sg * s5, w[2]), math.atan2(-sg * w[1], sg * w[0]),
                       "wrist up" if sg > 0 else "wrist down", None) for sg in (1.0, -1.0)]
        A1i = _inv(t.row(0, q1))
        for q5, q6, wlab, wnote in wrists:
            T14 = A1i @ T @ _inv(t.row(5, q6)) @ _inv(t.row(4, q5))
            q234 = math.atan2(T14[1, 0], T14[0, 0])
            el, efail = _two_link(T14[0, 3], T14[1, 3], a2, a3, tol, joints=("q2", "q3"),
                                  names=("|a2|", "|a3|"), what="frame-4 origin", clip=clip)
            if efail:
                fails.append(efail)
            for q2, q3, elab, enote in el:
                out.append(_Cand([q1, q2, q3, q234 - q2 - q3, q5, q6], [slab, elab, wlab],
                                 [n for n in (snote, enote, wnote) if n]))
    return out, (_failure(fails) if fails and (clip or not out) else None)


def _solve_rexarm(t: _Table, p: np.ndarray, phi: float | None, tol: float,
                  clip: bool) -> tuple[list[_Cand], str | None]:
    assert phi is not None
    l1, l2, l3, l4 = t.d[0], t.a[1], t.a[2], t.a[3]
    h = math.hypot(p[0], p[1])
    v = p[2] - l1
    notes: list[str] = []
    if h <= tol:
        heading = 0.0
        notes = ["q1 arbitrary: target on the base z axis (px^2 + py^2 = 0); the tool heading "
                 "turns with q1; shown for the heading +x (q1 = 0 or pi)"]
    else:
        heading = math.atan2(p[1], p[0])
    out: list[_Cand] = []
    fails: list[str] = []
    branches = ((heading, h, phi, "base facing the target"),
                (heading + _PI, -h, _PI - phi, "base turned away (reach over backwards)"))
    for q1, u, q234, blab in branches:
        uw, vw = u - l4 * math.cos(q234), v - l4 * math.sin(q234)
        el, efail = _two_link(uw, vw, l2, l3, tol, joints=("q2", "q3"), names=("l2", "l3"),
                              what="wrist point", clip=clip)
        if efail:
            fails.append(efail)
        for q2, q3, elab, enote in el:
            out.append(_Cand([q1, q2, q3, q234 - q2 - q3], [blab, elab],
                             [*notes, *([enote] if enote else [])]))
    return out, (_failure(fails) if fails and (clip or not out) else None)


_SOLVERS: dict[str, _Solver] = {
    "planar2r": _solve_planar2r,
    "rrp_polar": _solve_rrp,
    "elbow_offset": _solve_elbow_offset,
    "puma560": _solve_puma,
    "ur5": _solve_ur,
    "ur10": _solve_ur,
    "rexarm4": _solve_rexarm,
}


# ---------------------------------------------------------------------------- assembling
def _finalize(cands: list[_Cand], types: str) -> list[AnalyticSolution]:
    """Wrap, deduplicate and freeze the candidates."""
    rev = np.array([c == "R" for c in types])
    sols: list[AnalyticSolution] = []
    kept: list[np.ndarray] = []
    for c in cands:
        q = np.array([_wrap(x) if r else float(x) for x, r in zip(c.q, rev, strict=True)])
        dup = False
        for k in kept:
            d = q - k
            diff = np.where(rev, np.abs(np.remainder(d + _PI, _TWO_PI) - _PI), np.abs(d))
            if np.all(diff <= _DEDUP_TOL):
                dup = True
                break
        if dup:
            continue
        kept.append(q)
        notes = list(dict.fromkeys(c.notes))
        sols.append(AnalyticSolution(q=q, label=", ".join(c.labels),
                                     singular="; ".join(notes) if notes else None))
    return sols


def _pose_error(t: _Table, q: np.ndarray, T: np.ndarray, kind: str,
                phi_dir: np.ndarray | None) -> float:
    """Position error plus a length-weighted orientation error [m] of ``q``."""
    F = t.fk(q)
    err = float(np.linalg.norm(F[:3, 3] - T[:3, 3]))
    if kind == "planar":
        err = float(np.linalg.norm(F[:2, 3] - T[:2, 3]))
    elif kind == "pose":
        cosang = (np.trace(F[:3, :3].T @ T[:3, :3]) - 1.0) / 2.0
        err += t.size * math.acos(min(1.0, max(-1.0, cosang)))
    elif kind == "pitch" and phi_dir is not None:
        err += t.size * float(np.linalg.norm(F[:3, 0] - phi_dir))
    return err


def _target(target: ArrayLike, shapes: tuple[tuple[int, ...], ...]) -> FloatArray:
    try:
        a = np.asarray(target, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"target must be a numeric array ({exc})") from exc
    if a.shape not in shapes:
        raise ShapeError("target", " or ".join(str(s) for s in shapes), a.shape)
    return as_array(a, a.shape, "target")


def analytic_solve(robot: object, target: ArrayLike, *, phi: float | None = None
                   ) -> AnalyticOutcome:
    """All closed-form IK solutions of a built-in robot for one target.

    Dispatches on ``robot.name``; the lengths are read from the DH table in
    ``robot.model.meta["dh"]`` (a DH ``base`` transform is honoured; a ``tool`` transform is
    honoured for the 6R arms). Joint limits are ignored.

    Targets, in the robot's base frame:

    * ``planar2r``: tip position (2,) or (3,) [m] (z ignored). 2 solutions (elbow up/down).
    * ``rrp_polar``: tip position (3,) [m]. 4 solutions: ``q3 = +-rho`` (``rho`` the distance
      from the shoulder point (0, 0, d1)), each with the base facing the target or turned
      away (``(q1, q2) -> (q1 + pi, pi - q2)`` gives the same direction).
    * ``elbow_offset``: wrist-centre position (3,) [m]. 4 solutions (shoulder x elbow).
    * ``rexarm4``: tip position (3,) [m] plus ``phi`` [rad], the tool pitch: the last link
      points along ``cos(phi) h + sin(phi) z``, ``h`` the horizontal unit vector from the base
      axis toward the target. Reaching forward ``phi = q2 + q3 + q4``; reaching over
      backwards (``q1`` turned by pi) ``q2 + q3 + q4 = pi - phi``. Up to 4 solutions.
    * ``puma560``, ``ur5``, ``ur10``: pose (4, 4) of the tip frame. Up to 8 solutions
      (shoulder x elbow x wrist).

    Args:
        robot: A built-in :class:`~optik.Robot` (see :func:`supported_robots`).
        target: The target, shape as listed above.
        phi: Tool pitch [rad], required by (and only accepted for) ``rexarm4``.

    Returns:
        The :class:`AnalyticOutcome`.

    Raises:
        SolverNotFoundError: The robot has no closed form here (the message lists the
            supported robots).
        ShapeError: ``target`` has the wrong shape.
        NonFiniteError: ``target`` or ``phi`` contains NaN or inf.
        InvalidOptionError: ``phi`` missing for ``rexarm4``, or given for another robot.
    """
    problem = _structure_problem(robot)
    name = str(getattr(robot, "name", robot))
    if problem is not None:
        hint = _HINT if name not in _SPECS else f"{_HINT} ({problem})"
        raise SolverNotFoundError(name, supported_robots(), hint=hint)
    assert robot is not None
    meta_dh = robot.model.meta["dh"]  # type: ignore[attr-defined]
    spec = _SPECS[name]
    base = meta_dh.get("base")
    Tb_inv = np.eye(4) if base is None else _inv(np.asarray(base, float))
    table = _Table(np.asarray(meta_dh["a"], float), np.asarray(meta_dh["d"], float),
                   np.asarray(meta_dh["alpha"], float), np.asarray(meta_dh["theta"], float),
                   spec.types, robot, None if base is None else Tb_inv)

    if name == "rexarm4":
        if phi is None:
            raise InvalidOptionError("rexarm4 needs the tool pitch: analytic_solve(robot, "
                                     "position, phi=...)", option="phi", valid=("phi",))
        try:
            phi = float(phi)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"phi must be a real number, got {phi!r}") from exc
        if not math.isfinite(phi):
            raise NonFiniteError("phi", [0])
    elif phi is not None:
        raise InvalidOptionError(f"phi is only used by rexarm4, not by {name!r}",
                                 option="phi", valid=())

    if spec.pose:
        T = Tb_inv @ _target(target, ((4, 4),))
        tool = meta_dh.get("tool")
        if tool is not None:
            T = T @ _inv(np.asarray(tool, float))
        kind = "pose"
    else:
        shapes: tuple[tuple[int, ...], ...] = ((2,), (3,)) if name == "planar2r" else ((3,),)
        p = _target(target, shapes)
        T = np.eye(4)
        T[: len(p), 3] = p
        T = Tb_inv @ T
        kind = "planar" if name == "planar2r" else ("pitch" if name == "rexarm4" else "point")
    scale = max(table.size, float(np.linalg.norm(T[:3, 3])))
    tol = _LEN_REL_TOL * (scale if scale > 0 else 1.0)

    solver = _SOLVERS[name]
    arg = T if spec.pose else T[:3, 3]
    cands, fail = solver(table, arg, phi, tol, False)
    solutions = _finalize(cands, spec.types)
    if solutions:
        n = len(solutions)
        msg = f"{n} solution{'s' if n != 1 else ''}"
        notes = list(dict.fromkeys(s.singular for s in solutions if s.singular))
        if notes:
            msg += "; singular: " + "; ".join(notes)
        return AnalyticOutcome(solutions, True, None, msg)

    clipped, _ = solver(table, arg, phi, tol, True)
    phi_dir = None
    if name == "rexarm4":
        assert phi is not None
        h = math.hypot(T[0, 3], T[1, 3])
        hx, hy = (T[0, 3] / h, T[1, 3] / h) if h > tol else (1.0, 0.0)
        phi_dir = np.array([math.cos(phi) * hx, math.cos(phi) * hy, math.sin(phi)])
    best = None
    if clipped:
        qs = [s.q for s in _finalize(clipped, spec.types)]
        best = min(qs, key=lambda q: _pose_error(table, q, T, kind, phi_dir))
    message = fail or "target unreachable"
    if best is not None:
        message += "; best_effort is the arm stretched/folded toward the target"
    return AnalyticOutcome([], False, best, message)
