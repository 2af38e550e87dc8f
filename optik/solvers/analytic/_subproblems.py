"""The geometric sub-problems the closed forms are built from, written once for both worlds.

* :func:`two_link`: a planar 2R chain to a point (elbow up / down).
* :func:`shoulder`: the base yaw of an arm whose point lies at a signed offset from the
  vertical plane through the base axis (shoulder left / right).
* :func:`zyz`: both ZYZ Euler decompositions of a rotation (a spherical wrist).

:func:`two_link_branches`, :func:`shoulder_branches` and :func:`zyz_branches` are the
formulas, written once over a backend (:mod:`optik.spatial._generic`'s numpy or CasADi
one, the pattern of :mod:`optik.spatial`): every branch, always the same number, selected
with ``if_else``. The structures' assemblies (:mod:`._assembly`) call them with either;
:func:`two_link`, :func:`shoulder` and :func:`zyz` call them with floats and add what a
person reads (labels, the singular notes and the failure messages with the structure's
names).

The planar sub-problem of the elbow arms lives in the vertical plane of frame 1, with
coordinates ``u`` (horizontal, along ``x1``) and ``v`` (vertical, along ``y1`` = world ``z``).
"elbow up" means the elbow lies above the straight line from the shoulder to the wrist.
"shoulder right" means the shoulder offset points to the right of the reaching direction
(``u`` and the offset have the same sign); "left" the opposite.

The lecture notes' conventions, mapped (each checked in ``tests/test_seeds.py``):

* UR10 (notes 000, the table of 8 solutions): "shoulderRight / Left", "elbowUp / Down",
  "wristUp / Down" are optik's "shoulder right / left", "elbow up / down", "wrist up / down"
  solution by solution (on :func:`optik.robots.ur10_manual`, the table the notes use).
* The elbow arm with shoulder offset (notes 000, after Spong) and the PUMA-type arm (notes
  001, after Lynch and Park) measure the offset along ``-z1``: their ``d`` is ``-d`` (resp.
  ``-d3``) of optik's table, and their first formula ``theta1 = phi - alpha`` (Spong's
  "right arm") is the solution labelled "shoulder right" when optik's offset is positive,
  "shoulder left" when it is negative (optik names the side by the geometry, the notes by the
  formula). See :func:`optik.robots.elbow_offset` and :func:`optik.robots.puma560`.
* The RexArm (notes 003): see :mod:`.planar`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ...spatial._generic import NP, _mul_abt, _mul_atb, _rot_y, _rot_z, _transpose
from ._base import ROT_TOL, FloatArray, fmt

__all__ = ["BITS", "ELBOW_LABELS", "offset_failure", "offset_note", "reach_failure",
           "reach_note", "shoulder", "shoulder_branches", "two_link", "two_link_branches", "zyz",
           "zyz_branches"]

_PI = math.pi

#: Singular bits of a branch: what is special about it.
WRIST_FAMILY = 1  # a wrist singularity: one joint arbitrary (a continuous family)
AXIS_FAMILY = 2  # the point on the base axis: q1 arbitrary (a continuous family)
SHOULDER_COINCIDE = 4  # the two shoulder branches coincide (no family)
ELBOW_BOUNDARY = 8  # the elbow at full stretch or folded: the two elbow branches coincide
POINT_FAMILY = 16  # the RRP target at the shoulder point: q1 and q2 arbitrary
BITS = (WRIST_FAMILY, AXIS_FAMILY, SHOULDER_COINCIDE, ELBOW_BOUNDARY, POINT_FAMILY)

#: The labels :func:`two_link_branches` indexes.
ELBOW_LABELS = ("elbow up", "elbow down", "elbow straight", "elbow folded")


# ---------------------------------------------------------------------------- written once
def _elbow_up(B: Any, u: Any, v: Any, a: float, th1: Any) -> Any:
    """Whether the elbow ``a (cos th1, sin th1)`` lies above the line from 0 to ``(u, v)``."""
    cross = u * a * B.sin(th1) - v * a * B.cos(th1)
    return B.if_else(B.fabs(u) > 1e-12 * B.sqrt(u * u + v * v), cross * u > 0, cross > 0)


@dataclass
class TwoLinkCase:
    """What :func:`two_link_branches` found about the target (backend scalars)."""

    r: Any
    outer: float
    inner: float
    reach: Any
    at_outer: Any
    boundary: Any
    on_centre: Any


def two_link_branches(B: Any, u: Any, v: Any, a: float, b: float, tol: Any, free1: Any
                      ) -> tuple[list[tuple[Any, Any, Any, Any, Any]], TwoLinkCase]:
    """Planar 2R ``(u, v) = a (c1, s1) + b (c12, s12)``: both elbow branches.

    Out of reach, the branches are the arm stretched (or folded) toward the target: every
    out-of-range cosine clipped (the best effort of the numpy closed form).

    Returns:
        Two ``(th1, th2, ok, label index into ELBOW_LABELS, bits)``; at the workspace
        boundary the second one does not exist (the branches coincide), and where the
        target is the first joint's centre (``a = b``) the first angle is ``free1``; and the
        :class:`TwoLinkCase`.
    """
    r2 = u * u + v * v
    r = B.sqrt(r2)
    outer, inner = abs(a) + abs(b), abs(abs(a) - abs(b))
    reach = B.logic_and(r <= outer + tol, r >= inner - tol)
    at_outer = r >= outer - tol
    at_inner = r <= inner + tol
    bnd = B.logic_or(at_outer, at_inner)
    same = a * b > 0
    th2_b = B.if_else(at_outer, 0.0 if same else _PI, _PI if same else 0.0)
    sq = B.sqrt(B.fmax(0.0, (outer * outer - r2) * (r2 - inner * inner)))
    cnum = (r2 - a * a - b * b) * (1.0 if same else -1.0)
    on_centre = B.logic_and(at_inner, r <= tol)
    out = []
    for k, sgn in enumerate((1.0, -1.0)):
        th2 = B.if_else(bnd, th2_b, B.atan2(sgn * sq, cnum))
        th1 = B.atan2(v, u) - B.atan2(b * B.sin(th2), a + b * B.cos(th2))
        th1 = B.if_else(on_centre, free1, th1)
        up = _elbow_up(B, u, v, a, th1)
        lab = B.if_else(bnd, B.if_else(at_outer, 2, 3), B.if_else(up, 0, 1))
        ok = reach if k == 0 else B.logic_and(reach, B.logic_not(bnd))
        bits = B.if_else(bnd, ELBOW_BOUNDARY, 0) + B.if_else(on_centre, AXIS_FAMILY, 0)
        out.append((th1, th2, ok, lab, bits))
    return out, TwoLinkCase(r, outer, inner, reach, at_outer, bnd, on_centre)


def shoulder_labels(off: float) -> tuple[str, ...]:
    """The labels :func:`shoulder_branches` indexes, for the offset ``off``."""
    if off == 0:
        sides = ("shoulder front", "shoulder back")
    else:
        sides = ("shoulder right", "shoulder left") if off > 0 else ("shoulder left",
                                                                     "shoulder right")
    return (*sides, "shoulder left = right", "shoulder on axis")


def shoulder_branches(B: Any, px: Any, py: Any, off: float, tol: Any, free0: Any,
                      size_tol: float) -> list[tuple[Any, Any, Any, Any, Any]]:
    """Base yaw with ``px s1 - py c1 = off``: both shoulder branches.

    Returns:
        Two ``(q1, u, ok, label index into shoulder_labels(off), bits)`` (``u`` the signed
        reach along ``x1``; the second branch does not exist where they coincide).
    """
    R2 = px * px + py * py
    R = B.sqrt(R2)
    reach = R >= abs(off) - tol
    u = B.sqrt(B.fmax(R2 - off * off, 0.0))
    phi = B.atan2(py, px)
    coincide = u <= tol
    axis = B.logic_and(R <= tol, abs(off) <= size_tol)
    out = []
    for k, su in enumerate((1.0, -1.0)):
        uu = su * u
        q1 = B.if_else(axis, free0, phi + B.atan2(off, uu))
        lab = B.if_else(axis, 3, B.if_else(coincide, 2, k))
        ok = reach if k == 0 else B.logic_and(reach, B.logic_not(coincide))
        bits = B.if_else(axis, AXIS_FAMILY, B.if_else(coincide, SHOULDER_COINCIDE, 0))
        out.append((q1, uu, ok, lab, bits))
    return out


# ---------------------------------------------------------------------------- the texts
def reach_failure(what: str, names: tuple[str, str], r: float, bound: float, beyond: bool
                  ) -> str:
    """The message of a planar 2R whose point (at ``r`` [m]) misses its reach ``bound``."""
    if beyond:
        return f"{what} at r={fmt(r)} beyond reach {names[0]}+{names[1]}={fmt(bound)}"
    return (f"{what} at r={fmt(r)} inside the unreachable inner radius "
            f"|{names[0]}-{names[1]}|={fmt(bound)}")


def reach_note(what: str, names: tuple[str, str], joints: tuple[str, str], *, centre: bool,
               outer: bool, inner: bool) -> str | None:
    """The singular note of a planar 2R: at its centre, or on the outer / inner boundary."""
    if centre:
        return (f"{joints[0]} arbitrary: {what} on the {joints[0]} axis (r = 0 with "
                f"{names[0]} = {names[1]}); {joints[0]} = 0 shown")
    if outer:
        return (f"{what} on the outer workspace boundary (r = {names[0]}+{names[1]}): "
                "elbow up and elbow down coincide")
    if inner:
        return (f"{what} on the inner workspace boundary (r = |{names[0]}-{names[1]}|): "
                "elbow up and elbow down coincide")
    return None


def offset_failure(what: str, off_name: str, dist: float, off: float) -> str:
    """The message of a shoulder whose point (at ``dist`` [m]) is closer than its offset."""
    return (f"{what} at distance {fmt(dist)} from the base z axis, closer than the shoulder "
            f"offset |{off_name}|={fmt(abs(off))}")


def offset_note(what: str, off_name: str, *, axis: bool, coincide: bool) -> str | None:
    """The singular note of a shoulder: the point on the base axis, or the two coincide."""
    if axis:
        return f"q1 arbitrary: {what} on the base z axis (px^2 + py^2 = 0); q1 = 0 shown"
    if coincide:
        return (f"shoulder singular: {what} at distance |{off_name}| from the base z axis "
                "(px^2 + py^2 = " + off_name + "^2); left and right arm coincide")
    return None


# ---------------------------------------------------------------------------- numpy: messages
def two_link(
    u: float, v: float, a: float, b: float, tol: float, *, joints: tuple[str, str],
    names: tuple[str, str], what: str, clip: bool,
) -> tuple[list[tuple[float, float, str, str | None]], str | None]:
    """Planar 2R: ``(u, v) = a (c1, s1) + b (c12, s12)`` with signed lengths ``a``, ``b``.

    :func:`two_link_branches` on floats, with the labels, notes and messages.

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
    branches, case = two_link_branches(NP, float(u), float(v), a, b, tol, 0.0)
    r, outer, inner = case.r, case.outer, case.inner
    fail = None
    if r > outer + tol:
        fail = reach_failure(what, names, r, outer, True)
    elif r < inner - tol:
        fail = reach_failure(what, names, r, inner, False)
    if fail is not None and not clip:
        return [], fail
    note = reach_note(what, names, joints, centre=bool(case.on_centre),
                      outer=bool(case.boundary and case.at_outer), inner=bool(case.boundary))
    keep = branches[:1] if case.boundary else branches
    return [(th1, th2, ELBOW_LABELS[lab], note) for th1, th2, _, lab, _ in keep], fail


def shoulder(
    px: float, py: float, off: float, tol: float, *, what: str, off_name: str, clip: bool,
) -> tuple[list[tuple[float, float, str, str | None]], str | None]:
    """Base yaw of an arm whose point ``p`` satisfies ``px s1 - py c1 = off``.

    That is the shoulder equation of every elbow arm here: the point lies at the signed
    distance ``off`` along ``z1 = (s1, -c1, 0)``, and at ``u = px c1 + py s1`` along ``x1``.
    :func:`shoulder_branches` on floats, with the labels, notes and messages.

    Returns:
        ``[(q1, u, label, singular_note), ...]`` and a failure message (``None`` if
        reachable).
    """
    branches = shoulder_branches(NP, float(px), float(py), off, tol, 0.0, tol)
    labels = shoulder_labels(off)
    (q1, u, ok, lab, bits), _ = branches
    if bits == AXIS_FAMILY:
        return [(q1, 0.0, labels[lab], offset_note(what, off_name, axis=True,
                                                   coincide=False))], None
    fail = None
    if not ok:
        fail = offset_failure(what, off_name, math.hypot(px, py), off)
        if not clip:
            return [], fail
    if bits == SHOULDER_COINCIDE:
        return [(q1, u, labels[lab], offset_note(what, off_name, axis=False,
                                                 coincide=True))], fail
    return [(q, uu, labels[la], None) for q, uu, _, la, _ in branches], fail


def zyz_branches(B: Any, M: list, free: Any) -> tuple[list[tuple[Any, Any, Any]], Any, Any,
                                                        Any]:
    """Both ZYZ decompositions ``M = Rz(phi) Ry(theta) Rz(psi)`` (theta > 0 first), generic.

    ``psi`` is computed from the residual ``(Rz(phi) Ry(theta))^T M``, which keeps the
    decomposition exact even close to the singularity.

    Args:
        B: The backend (:mod:`optik.spatial._generic`).
        M: The rotation, nested lists (3, 3) of backend scalars.
        free: ``phi`` of the representative at gimbal lock.

    Returns:
        The two ``(phi, theta, psi)``; ``sing`` (``sin theta`` ~ 0: gimbal lock); ``up``
        (``M[2][2] > 0``: theta = 0 at the lock, else pi); ``psi_s``, the lock's ``psi`` for
        ``phi = free``.
    """
    s = B.sqrt(M[0][2] ** 2 + M[1][2] ** 2)
    sing = s <= ROT_TOL
    up = M[2][2] > 0
    psi_s = B.if_else(up, B.atan2(M[1][0], M[0][0]) - free, B.atan2(M[1][0], M[1][1]) + free)
    out = []
    for sgn in (1.0, -1.0):
        f = B.atan2(sgn * M[1][2], sgn * M[0][2])
        theta = sgn * B.atan2(s, M[2][2])
        A = _mul_abt(_rot_z(B, f), _transpose(_rot_y(B, theta)))  # Rz(f) Ry(theta)
        N = _mul_atb(A, M)
        out.append((f, theta, B.atan2(N[1][0], N[0][0])))
    return out, sing, up, psi_s


def zyz(M: FloatArray) -> list[tuple[float, float, float, str | None]]:
    """Both ZYZ decompositions ``M = Rz(phi) Ry(theta) Rz(psi)``, theta > 0 first.

    At gimbal lock (``sin theta`` ~ 0) only one, with ``phi = 0`` and a singular note
    (:func:`zyz_branches` on floats).
    """
    branches, sing, up, psi_s = zyz_branches(NP, M.tolist(), 0.0)
    if sing:
        return [(0.0, 0.0, psi_s, "theta = 0")] if up else [(0.0, _PI, psi_s, "theta = pi")]
    return [(f, theta, psi, None) for f, theta, psi in branches]
