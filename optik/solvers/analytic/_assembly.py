"""Each structure's closed form, assembled once over a backend: every branch, always the same.

One function per structure (``planar_2r``, ``rrp_polar``, ``elbow_offset``,
``planar_wrist_4r``, ``spherical_wrist_6r``, ``ur_6r``: :data:`ASSEMBLIES`), written over a
backend ``B`` of :mod:`optik.spatial._generic` (the pattern of :mod:`optik.spatial`): with
``NP`` the scalars are Python floats and the numpy closed forms (:mod:`.planar`, :mod:`.polar`,
:mod:`.elbow`, :mod:`.wrist6r`) read the branches and add what a person reads (the labels'
texts, the singular notes, the failure messages, the best effort); with ``CA`` they are SX
expressions that :mod:`.compiled` turns into one C function. The sub-problems (the planar 2R,
the shoulder, the ZYZ wrist) come from :mod:`._subproblems`.

Each assembly takes the robot's standard :class:`~._base.DHTable` (numbers), the target in DH
frame 0 (tool removed: a point (3,) or a pose (4, 4), as nested lists of backend scalars), the
free-joint values ``free`` (dof,) (``q0``, or zeros: the representative of a continuous family
takes its free joint from there), a length tolerance and the tool pitch, and returns its
:class:`Branch` es, always the same number in the same order, whatever the target. Nothing
branches in Python on the target: a case (a singular wrist, a point on the base axis, an elbow
at full stretch) is selected with ``if_else``; a branch that does not exist for this target
has ``ok = 0``, and says why (:attr:`Branch.why`: the per-branch diagnostics the compiled
function outputs and the numpy messages are made from).

Branch order (the order :func:`optik.solve_all` lists the solutions in): shoulder, then wrist,
then elbow, as the numpy closed forms always listed them. At a wrist singularity the family's
representative takes the place of the first wrist branch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca

from ...spatial._generic import CA
from ._base import ROT_TOL, DHTable
from ._subproblems import (
    AXIS_FAMILY,
    ELBOW_LABELS,
    POINT_FAMILY,
    WRIST_FAMILY,
    shoulder_branches,
    shoulder_labels,
    two_link_branches,
    zyz_branches,
)

__all__ = ["ASSEMBLIES", "WHY_INNER", "WHY_OUTER", "WHY_SHOULDER", "Branch", "wrap"]

_PI = math.pi

#: Why a branch has no solution (:attr:`Branch.why`): none (0), the shoulder's point closer to
#: the base axis than the shoulder offset, the elbow's point beyond the outer reach, or inside
#: the inner radius.
WHY_SHOULDER, WHY_OUTER, WHY_INNER = 1, 2, 3


@dataclass
class Branch:
    """One branch of a closed form, as backend scalars.

    Attributes:
        q: (dof,) joint values (not yet wrapped); out of reach, the arm stretched or folded
            toward the target (every out-of-range cosine clipped: a best effort).
        ok: 1 where the branch exists for this target (reach conditions, singular case).
        parts: Label parts: ``(index, options)``; the label is ``", ".join`` of
            ``options[index]`` over the parts.
        bits: Singular bits (a sum of the constants of :mod:`._subproblems`).
        key: The branch's position in the product of the structure's choices (e.g.
            ``(shoulder, wrist, elbow)``); only branches whose keys differ in one place can
            coincide (others are told apart by construction). Empty: compare with all.
        exists: 1 where the branch exists when reach is ignored (its ``q`` is then one
            candidate of the best effort): 0 for the second of two coinciding branches.
        why: Why the branch has no solution: 0 (it has), :data:`WHY_SHOULDER`,
            :data:`WHY_OUTER` or :data:`WHY_INNER` (the first sub-problem that fails).
        at: ``(distance, bound)`` [m] of that failure (the point's distance from the base
            axis or the elbow's shoulder, and the offset or the reach it misses).
        stage: Which elbow sub-problem the branch belongs to (branches with the same stage
            share one elbow failure): its key without the elbow's own index.
        part_bits: The singular bits of each part of the label (the notes, per part).
    """

    q: list
    ok: Any
    parts: list[tuple[Any, tuple[str, ...]]]
    bits: Any
    key: tuple[int, ...] = ()
    exists: Any = 1
    why: Any = 0
    at: tuple[Any, Any] = (0.0, 0.0)
    stage: tuple[int, ...] = ()
    part_bits: list[Any] = field(default_factory=list)


# ---------------------------------------------------------------------------- helpers
def _is_ca(B: Any) -> bool:
    return B is CA


def _fmin(B: Any, a: Any, b: Any) -> Any:
    return ca.fmin(a, b) if _is_ca(B) else min(a, b)


def _acos(B: Any, x: Any) -> Any:
    return ca.acos(x) if _is_ca(B) else math.acos(x)


def _ceil(B: Any, x: Any) -> Any:
    return ca.ceil(x) if _is_ca(B) else float(math.ceil(x))


def wrap(x: Any, B: Any = CA) -> Any:
    """``x`` [rad] wrapped to (-pi, pi] (the formula of the compiled closed forms)."""
    return x - 2.0 * _PI * _ceil(B, (x - _PI) / (2.0 * _PI))


def _dh(a: float, d: Any, alpha: float, c: Any, s: Any) -> list[list[Any]]:
    """Standard DH transform with ``cos theta = c``, ``sin theta = s``, nested lists."""
    ca_, sa = math.cos(alpha), math.sin(alpha)
    if abs(ca_) < 1e-15:
        ca_ = 0.0
    if abs(sa) < 1e-15:
        sa = 0.0
    return [[c, -s * ca_, s * sa, a * c],
            [s, c * ca_, -c * sa, a * s],
            [0.0, sa, ca_, d],
            [0.0, 0.0, 0.0, 1.0]]


def _row(B: Any, t: DHTable, i: int, qi: Any) -> list[list[Any]]:
    """Transform of the standard row ``i`` at joint value ``qi``."""
    if t.types[i] == "R":
        th = t.theta[i] + qi
        return _dh(t.a[i], t.d[i], t.alpha[i], B.cos(th), B.sin(th))
    th = t.theta[i]
    return _dh(t.a[i], t.d[i] + qi, t.alpha[i], math.cos(th), math.sin(th))


def _mm(X: list, Y: list) -> list:
    """Product of two nested-list matrices."""
    n, m = len(Y), len(Y[0])
    return [[sum((X[i][k] * Y[k][j] for k in range(1, n)), X[i][0] * Y[0][j])
             for j in range(m)] for i in range(len(X))]


def _inv(T: list) -> list:
    """Inverse of a (4, 4) rigid transform, nested lists."""
    R = [[T[j][i] for j in range(3)] for i in range(3)]  # R^T
    p = [-(R[i][0] * T[0][3] + R[i][1] * T[1][3] + R[i][2] * T[2][3]) for i in range(3)]
    return [[*R[0], p[0]], [*R[1], p[1]], [*R[2], p[2]], [0.0, 0.0, 0.0, 1.0]]


def _two_link(B: Any, u: Any, v: Any, a: float, b: float, tol: Any, free1: Any
              ) -> list[tuple[Any, Any, Any, Any, Any, Any, Any, tuple[Any, Any]]]:
    """:func:`._subproblems.two_link_branches`, each with ``exists``, ``why`` and ``at``."""
    branches, case = two_link_branches(B, u, v, a, b, tol, free1)
    beyond = case.r > case.outer + tol
    why = B.if_else(beyond, WHY_OUTER, B.if_else(case.r < case.inner - tol, WHY_INNER, 0))
    at = (case.r, B.if_else(beyond, case.outer, case.inner))
    out = []
    for k, (th1, th2, ok, lab, bits) in enumerate(branches):
        exists = 1 if k == 0 else B.logic_not(case.boundary)
        out.append((th1, th2, ok, lab, bits, exists, why, at))
    return out


def _shoulder(B: Any, px: Any, py: Any, off: float, tol: Any, free0: Any, size_tol: float
              ) -> tuple[list[tuple[Any, Any, Any, Any, Any, Any]], tuple[str, ...], Any,
                         Any]:
    """:func:`._subproblems.shoulder_branches` with ``exists`` per branch, and more.

    The second branch exists unless the two coincide or the point is on the axis. Also
    returns the labels, the failure flag and the point's distance from the base axis.
    """
    sh = shoulder_branches(B, px, py, off, tol, free0, size_tol)
    out = [(q1, u, ok, lab, bits, 1 if k == 0 else bits == 0)
           for k, (q1, u, ok, lab, bits) in enumerate(sh)]
    return out, shoulder_labels(off), B.logic_not(sh[0][2]), B.sqrt(px * px + py * py)


# ---------------------------------------------------------------------------- structures
def planar_2r(B: Any, t: DHTable, p: list, free: list, tol: Any, phi: Any) -> list[Branch]:
    """``planar_2r``: elbow up / down to the tip position (x, y)."""
    out = []
    for th1, th2, ok, lab, bits, exists, why, at in _two_link(B, p[0], p[1], t.a[0], t.a[1],
                                                               tol, free[0]):
        out.append(Branch([th1, th2], ok, [(lab, ELBOW_LABELS)], bits, exists=exists, why=why,
                          at=at, part_bits=[bits]))
    return out


RRP_LABELS = ("prismatic extended (q3 > 0), base facing the target",
              "prismatic extended (q3 > 0), base turned away (over the top)",
              "prismatic reversed (q3 < 0), base facing the target",
              "prismatic reversed (q3 < 0), base turned away",
              "prismatic retracted (q3 = 0)")


def rrp_polar(B: Any, t: DHTable, p: list, free: list, tol: Any, phi: Any) -> list[Branch]:
    """``rrp_polar``: q3 = +-rho, base facing the target or turned away (always reachable)."""
    dx, dy, dz = p[0], p[1], p[2] - t.d[0]
    h = B.sqrt(dx * dx + dy * dy)
    rho = B.sqrt(h * h + dz * dz)
    at_point = rho <= tol
    on_axis = h <= tol
    t1 = B.if_else(on_axis, free[0], B.atan2(dy, dx))
    t2 = B.if_else(on_axis, B.if_else(dz > 0, 0.5 * _PI, -0.5 * _PI), B.atan2(dz, h))
    qs = [[t1, t2, rho], [t1 + _PI, _PI - t2, rho], [t1, t2 + _PI, -rho],
          [t1 + _PI, -t2, -rho]]
    out = []
    bits = B.if_else(at_point, POINT_FAMILY, B.if_else(on_axis, AXIS_FAMILY, 0))
    for k, q in enumerate(qs):
        if k == 0:
            q = [B.if_else(at_point, free[0], q[0]), B.if_else(at_point, free[1], q[1]),
                 B.if_else(at_point, 0.0, q[2])]
            ok: Any = 1
        elif k == 2:
            ok = B.logic_not(at_point)
        else:  # the turned-away branches belong to the q1 family on the axis
            ok = B.logic_not(on_axis)
        lab = B.if_else(at_point, 4, k) if k == 0 else k
        out.append(Branch(q, ok, [(lab, RRP_LABELS)], bits, exists=ok, part_bits=[bits]))
    return out


def _elbow_arm(B: Any, pw: list, d1: float, off: float, a2: float, b3: float, tol: Any,
               free: list, size_tol: float) -> list[Branch]:
    """Shoulder yaw plus planar elbow to ``pw``: branches of ``[q1, q2, th3]``."""
    sh, sopts, sfail, R = _shoulder(B, pw[0], pw[1], off, tol, free[0], size_tol)
    out: list[Branch] = []
    for k, (q1, u, sok, slab, sbits, sexists) in enumerate(sh):
        for ke, (th2, th3, eok, elab, ebits, eexists, ewhy, eat) in enumerate(
                _two_link(B, u, pw[2] - d1, a2, b3, tol, free[1])):
            ok = B.logic_and(sok, eok)
            if k == 1:  # on the axis the second shoulder branch is part of the q1 family
                ok = B.logic_and(ok, sbits != AXIS_FAMILY)
            why = B.if_else(sfail, WHY_SHOULDER, ewhy)
            at = (B.if_else(sfail, R, eat[0]), B.if_else(sfail, abs(off), eat[1]))
            out.append(Branch([q1, th2, th3], ok, [(slab, sopts), (elab, ELBOW_LABELS)],
                              sbits + ebits, (k, ke), B.logic_and(sexists, eexists), why, at,
                              (k,), [sbits, ebits]))
    return out


def elbow_offset(B: Any, t: DHTable, p: list, free: list, tol: Any, phi: Any) -> list[Branch]:
    """``elbow_offset``: shoulder x elbow to the wrist centre."""
    size_tol = 1e-12 * max(1.0, t.size)
    return _elbow_arm(B, p, t.d[0], t.d[1], t.a[1], t.a[2], tol, free, size_tol)


PLANAR_WRIST_BASES = ("base facing the target", "base turned away (reach over backwards)")


def planar_wrist_4r(B: Any, t: DHTable, p: list, free: list, tol: Any, phi: Any
                    ) -> list[Branch]:
    """``planar_wrist_4r``: base facing / turned away x elbow, at the tool pitch ``phi``."""
    l1, l2, l3, l4 = t.d[0], t.a[1], t.a[2], t.a[3]
    h = B.sqrt(p[0] * p[0] + p[1] * p[1])
    v = p[2] - l1
    on_axis = h <= tol
    heading = B.if_else(on_axis, free[0], B.atan2(p[1], p[0]))
    bases = ((heading, h, phi), (heading + _PI, -h, _PI - phi))
    out = []
    abits = B.if_else(on_axis, AXIS_FAMILY, 0)
    for k, (q1, u, q234) in enumerate(bases):
        uw, vw = u - l4 * B.cos(q234), v - l4 * B.sin(q234)
        for ke, (q2, q3, eok, elab, ebits, eexists, why, at) in enumerate(
                _two_link(B, uw, vw, l2, l3, tol, free[1])):
            out.append(Branch([q1, q2, q3, q234 - q2 - q3], eok,
                              [(k, PLANAR_WRIST_BASES), (elab, ELBOW_LABELS)], ebits + abits,
                              (k, ke), eexists, why, at, (k,), [abits, ebits]))
    return out


SPHERICAL_WRISTS = ("wrist flip", "wrist no flip", "wrist singular")


def spherical_wrist_6r(B: Any, t: DHTable, T: list, free: list, tol: Any, phi: Any
                       ) -> list[Branch]:
    """``spherical_wrist_6r`` (PUMA type): shoulder x elbow x wrist flip; q4 free at q5 = 0.

    At the wrist singularity (``sin q5 = 0``) the first wrist branch holds the family's
    representative (q4 from ``free``) and the second does not exist.
    """
    R = [row[:3] for row in T[:3]]
    pw = [T[i][3] - t.d[5] * R[i][2] for i in range(3)]
    a3, d4 = t.a[2], t.d[3]
    beta = math.atan2(d4, a3)
    size_tol = 1e-12 * max(1.0, t.size)
    arm = _elbow_arm(B, pw, t.d[0], t.d[2], t.a[1], math.hypot(a3, d4), tol, free, size_tol)
    out = []
    for a in arm:
        q1, q2, th3 = a.q
        q3 = th3 - beta
        R03 = [r[:3] for r in _mm(_mm(_row(B, t, 0, q1), _row(B, t, 1, q2)),
                                  _row(B, t, 2, q3))[:3]]
        M = [[sum((R03[k][i] * R[k][j] for k in range(1, 3)), R03[0][i] * R[0][j])
              for j in range(3)] for i in range(3)]  # R03^T R
        # q5 = 0 (M = Rz(q4 + q6)) or q5 = -pi (M = Ry(pi) Rz(q6 - q4)): q4 from free
        f_s = free[3]
        zyzs, sing, up, psi_s = zyz_branches(B, M, f_s)
        wbits = B.if_else(sing, WRIST_FAMILY, 0)
        for k, (f, theta, psi) in enumerate(zyzs):
            if k == 0:
                q = [q1, q2, q3, B.if_else(sing, f_s, f),
                     B.if_else(sing, B.if_else(up, 0.0, -_PI), -theta),
                     B.if_else(sing, psi_s, psi)]
                out.append(Branch(q, a.ok, [*a.parts, (B.if_else(sing, 2, 0),
                                                       SPHERICAL_WRISTS)],
                                  a.bits + wbits, (*a.key, k), a.exists, a.why, a.at,
                                  a.stage, [*a.part_bits, wbits]))
            else:
                nsing = B.logic_not(sing)
                out.append(Branch([q1, q2, q3, f, -theta, psi], B.logic_and(a.ok, nsing),
                                  [*a.parts, (1, SPHERICAL_WRISTS)], a.bits, (*a.key, k),
                                  B.logic_and(a.exists, nsing), a.why, a.at, a.stage,
                                  [*a.part_bits, 0]))
    return out


def _ur_singular_q6(B: Any, frame4: Callable[..., list], q5s: Any, q6f: Any, outer: float,
                    inner: float) -> Any:
    """q6 of the UR wrist-singular family: ``q6f`` if the elbow reaches, else nearest mid-reach.

    The frame-4 origin (in frame 1) is affine in ``(cos q6, sin q6)``: its squared distance
    from the shoulder is ``A + Bc cos q6 + Bs sin q6``.
    """
    F0 = frame4(0.0, 0.0, q5s)
    Fc = frame4(1.0, 0.0, q5s)
    Fs = frame4(0.0, 1.0, q5s)
    P0 = [F0[0][3], F0[1][3]]
    Pc = [Fc[0][3] - P0[0], Fc[1][3] - P0[1]]
    Ps = [Fs[0][3] - P0[0], Fs[1][3] - P0[1]]

    def dot(x: list, y: list) -> Any:
        return x[0] * y[0] + x[1] * y[1]

    A = dot(P0, P0) + 0.5 * (dot(Pc, Pc) + dot(Ps, Ps))
    Bc, Bs = 2.0 * dot(P0, Pc), 2.0 * dot(P0, Ps)
    r2f = A + Bc * B.cos(q6f) + Bs * B.sin(q6f)
    in_range = B.logic_and(r2f <= outer * outer, r2f >= inner * inner)
    Bn = B.sqrt(Bc * Bc + Bs * Bs)
    bet = B.atan2(Bs, Bc)
    mid = 0.5 * (outer * outer + inner * inner)
    dl = _acos(B, _fmin(B, 1.0, B.fmax(-1.0, (mid - A) / B.fmax(Bn, 1e-300))))
    c1, c2 = bet + dl, bet - dl
    pick = B.if_else(B.fabs(wrap(c1 - q6f, B)) <= B.fabs(wrap(c2 - q6f, B)), c1, c2)
    return B.if_else(in_range, q6f, wrap(pick, B))


UR_WRISTS = ("wrist up", "wrist down", "wrist singular")


def ur_6r(B: Any, t: DHTable, T: list, free: list, tol: Any, phi: Any) -> list[Branch]:
    """``ur_6r``: shoulder x wrist up / down x elbow; at sin q5 = 0 a q6 family per elbow.

    At the wrist singularity axis 6 is parallel to axes 2-4: q6 is arbitrary within the
    range that keeps the frame-4 origin (which circles with q6, radius ``d5``) within the
    elbow's reach. The representative takes q6 from ``free`` when that is in range, else the
    value nearest to it that puts the frame-4 origin at the middle of the reach; it takes
    the place of the "wrist up" branches, and the "wrist down" ones do not exist there.
    """
    R = [row[:3] for row in T[:3]]
    a2, a3 = t.a[1], t.a[2]
    d4, d6 = t.d[3], t.d[5]
    p5 = [T[i][3] - d6 * R[i][2] for i in range(3)]
    size_tol = 1e-12 * max(1.0, t.size)
    sh, sopts, sfail, Rax = _shoulder(B, p5[0], p5[1], d4, tol, free[0], size_tol)
    outer, inner = abs(a2) + abs(a3), abs(abs(a2) - abs(a3))
    out: list[Branch] = []
    for ks, (q1, _u, sok, slab, sbits, sexists) in enumerate(sh):
        z1 = (B.sin(q1), -B.cos(q1))
        w = [R[0][i] * z1[0] + R[1][i] * z1[1] for i in range(3)]  # R^T z1
        s5 = B.sqrt(w[0] * w[0] + w[1] * w[1])
        sing = s5 <= ROT_TOL
        A1iT = _mm(_inv(_row(B, t, 0, q1)), T)

        def frame4(c6: Any, s6: Any, q5: Any, A1iT: list = A1iT) -> list:
            A6i = _inv(_dh(t.a[5], t.d[5], t.alpha[5], c6, s6))
            return _mm(_mm(A1iT, A6i), _inv(_row(B, t, 4, q5)))

        q5s = B.if_else(w[2] > 0, 0.0, _PI)
        q6s = _ur_singular_q6(B, frame4, q5s, free[5], outer, inner)
        for k, sg in enumerate((1.0, -1.0)):
            q5 = B.atan2(sg * s5, w[2])
            q6 = B.atan2(-sg * w[1], sg * w[0])
            if k == 0:
                q5, q6 = B.if_else(sing, q5s, q5), B.if_else(sing, q6s, q6)
                wlab = B.if_else(sing, 2, 0)
                wbits = B.if_else(sing, WRIST_FAMILY, 0)
                wok: Any = 1
            else:
                wlab, wbits, wok = 1, 0, B.logic_not(sing)
            T14 = frame4(B.cos(q6), B.sin(q6), q5)
            q234 = B.atan2(T14[1][0], T14[0][0])
            for ke, (q2, q3, eok, elab, ebits, eexists, ewhy, eat) in enumerate(
                    _two_link(B, T14[0][3], T14[1][3], a2, a3, tol, free[1])):
                why = B.if_else(sfail, WHY_SHOULDER, ewhy)
                at = (B.if_else(sfail, Rax, eat[0]), B.if_else(sfail, abs(d4), eat[1]))
                out.append(Branch([q1, q2, q3, q234 - q2 - q3, q5, q6],
                                  B.logic_and(B.logic_and(sok, eok), wok),
                                  [(slab, sopts), (elab, ELBOW_LABELS), (wlab, UR_WRISTS)],
                                  sbits + ebits + wbits, (ks, k, ke),
                                  B.logic_and(B.logic_and(sexists, eexists), wok), why, at,
                                  (ks, k), [sbits, ebits, wbits]))
    return out


#: The assembly of every structure, by name.
ASSEMBLIES: dict[str, Callable[..., list[Branch]]] = {
    "planar_2r": planar_2r,
    "rrp_polar": rrp_polar,
    "elbow_offset": elbow_offset,
    "planar_wrist_4r": planar_wrist_4r,
    "spherical_wrist_6r": spherical_wrist_6r,
    "ur_6r": ur_6r,
}
