"""6R arms whose position and orientation decouple: the spherical wrist and the UR type.

* ``spherical_wrist_6r`` (PUMA type): an elbow arm with offsets to the wrist centre, then
  three wrist axes through one point; target the tip pose. Up to 8 solutions (shoulder x
  elbow x wrist flip).
* ``ur_6r`` (Universal Robots type): axes 2, 3 and 4 parallel; target the tip pose. Up to 8
  solutions (shoulder x wrist up / down x elbow).
"""

from __future__ import annotations

import math

import numpy as np

from ...joints import wrap_angle
from ._base import ROT_TOL, Cand, DHTable, failure, inv
from ._subproblems import shoulder, two_link, zyz
from .elbow import elbow_arm

__all__ = ["solve_spherical_wrist_6r", "solve_ur_6r"]


def solve_spherical_wrist_6r(t: DHTable, T: np.ndarray, phi: float | None, tol: float,
                             clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``q`` (6,) reaching the tip pose ``T`` (4, 4), in DH frame 0, tool removed.

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    R = T[:3, :3]
    pw = T[:3, 3] - t.d[5] * R[:, 2]
    a3, d4 = t.a[2], t.d[3]
    beta = math.atan2(d4, a3)
    arm, fail = elbow_arm(pw, t.d[0], t.d[2], t.a[1], math.hypot(a3, d4), tol, clip,
                          off_name="d3", names=("a2", "sqrt(a3^2+d4^2)"))
    out: list[Cand] = []
    for c in arm:
        q1, q2, q3 = c.q[0], c.q[1], c.q[2] - beta
        R03 = t.fk([q1, q2, q3, 0.0, 0.0, 0.0], upto=3)[:3, :3]
        for f, theta, psi, wnote in zyz(R03.T @ R):
            q5 = -theta  # R36 = Rz(q4) Ry(-q5) Rz(q6)
            if wnote is None:
                wlab, notes = ("wrist no flip" if q5 > 0 else "wrist flip"), c.notes
            else:
                s = "+" if theta == 0 else "-"
                wlab = "wrist singular"
                notes = [*c.notes, f"wrist singular (q5 = {'0' if theta == 0 else 'pi'}): only "
                                   f"q4 {s} q6 is determined; q4 = 0 shown"]
            out.append(Cand([q1, q2, q3, f, q5, psi], [*c.labels, wlab], list(notes)))
    return out, fail


def solve_ur_6r(t: DHTable, T: np.ndarray, phi: float | None, tol: float,
                clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``q`` (6,) reaching the tip pose ``T`` (4, 4), in DH frame 0, tool removed.

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    R = T[:3, :3]
    a2, a3 = t.a[1], t.a[2]
    d4, d6 = t.d[3], t.d[5]
    p5 = T[:3, 3] - d6 * R[:, 2]
    sh, fail = shoulder(p5[0], p5[1], d4, tol, what="wrist point (origin of frame 5)",
                        off_name="d4", clip=clip)
    fails = [fail] if fail else []
    out: list[Cand] = []
    for q1, _u, slab, snote in sh:
        z1 = np.array([math.sin(q1), -math.cos(q1), 0.0])
        w = R.T @ z1  # z1 in tool coordinates = (s5 c6, -s5 s6, c5)
        s5 = math.hypot(w[0], w[1])
        if s5 <= ROT_TOL:
            q5 = math.atan2(0.0, w[2])
            q6 = _singular_q6(t, T, q1, q5, abs(a2) + abs(a3), abs(abs(a2) - abs(a3)))
            shown = "q6 = 0 shown" if q6 == 0.0 else (
                f"q6 = {q6:.6g} shown (q6 = 0 puts the elbow out of reach)")
            wrists: list[tuple[float, float, str, str | None]] = [(q5, q6, "wrist singular",
                       f"wrist singular (sin q5 = 0, q5 = {'0' if w[2] > 0 else 'pi'}): "
                       "q6 arbitrary (axis 6 parallel to axes 2, 3, 4; q2, q3, q4 follow q6); "
                       + shown)]
        else:
            wrists = [(math.atan2(sg * s5, w[2]), math.atan2(-sg * w[1], sg * w[0]),
                       "wrist up" if sg > 0 else "wrist down", None) for sg in (1.0, -1.0)]
        A1i = inv(t.row(0, q1))
        for q5, q6, wlab, wnote in wrists:
            T14 = A1i @ T @ inv(t.row(5, q6)) @ inv(t.row(4, q5))
            q234 = math.atan2(T14[1, 0], T14[0, 0])
            el, efail = two_link(T14[0, 3], T14[1, 3], a2, a3, tol, joints=("q2", "q3"),
                                 names=("|a2|", "|a3|"), what="frame-4 origin", clip=clip)
            if efail:
                fails.append(efail)
            for q2, q3, elab, enote in el:
                out.append(Cand([q1, q2, q3, q234 - q2 - q3, q5, q6], [slab, elab, wlab],
                                [n for n in (snote, enote, wnote) if n]))
    return out, (failure(fails) if fails and (clip or not out) else None)


def _singular_q6(t: DHTable, T: np.ndarray, q1: float, q5: float, outer: float,
                 inner: float) -> float:
    """q6 of a UR wrist-singular family: 0 if the elbow then reaches, else nearest mid-reach.

    At ``sin q5 = 0`` the frame-4 origin (in frame 1) is affine in ``(cos q6, sin q6)`` (a
    circle of radius ``d5``): its squared distance from the shoulder is
    ``A + Bc cos q6 + Bs sin q6``.
    """
    A1iT = inv(t.row(0, q1)) @ T
    A5i = inv(t.row(4, q5))
    d6 = t.d[5]

    def p4(c: float, s: float) -> np.ndarray:
        A6i = np.array([[c, s, 0.0, 0.0], [-s, c, 0.0, 0.0], [0.0, 0.0, 1.0, -d6],
                        [0.0, 0.0, 0.0, 1.0]])  # inverse of Rz(q6) Tz(d6), affine in c, s
        return (A1iT @ A6i @ A5i)[:2, 3]

    P0 = p4(0.0, 0.0)
    Pc, Ps = p4(1.0, 0.0) - P0, p4(0.0, 1.0) - P0
    A = P0 @ P0 + 0.5 * (Pc @ Pc + Ps @ Ps)
    Bc, Bs = 2.0 * P0 @ Pc, 2.0 * P0 @ Ps
    r2 = A + Bc
    if inner * inner <= r2 <= outer * outer:
        return 0.0
    B = math.hypot(Bc, Bs)
    mid = 0.5 * (outer * outer + inner * inner)
    dl = math.acos(min(1.0, max(-1.0, (mid - A) / max(B, 1e-300))))
    bet = math.atan2(Bs, Bc)
    c1, c2 = bet + dl, bet - dl
    return float(wrap_angle(c1 if abs(wrap_angle(c1)) <= abs(wrap_angle(c2)) else c2))
