"""Elbow arms: base yaw with a shoulder offset, then a planar 2R to the wrist centre.

``elbow_offset``: three revolute joints (Spong's articulated arm with shoulder offset
``d[1]``); target the wrist-centre position. 4 solutions (shoulder left / right x elbow up /
down). :func:`elbow_arm` is shared with the spherical-wrist 6R arm.
"""

from __future__ import annotations

import numpy as np

from ._base import Cand, DHTable, failure
from ._subproblems import shoulder, two_link

__all__ = ["elbow_arm", "solve_elbow_offset"]


def elbow_arm(
    pw: np.ndarray, d1: float, off: float, a2: float, b3: float, tol: float, clip: bool, *,
    off_name: str, names: tuple[str, str],
) -> tuple[list[Cand], str | None]:
    """Shoulder yaw plus planar elbow to the wrist centre ``pw``: candidates ``[q1, q2, th3]``.

    ``th3`` is the planar elbow angle of a forearm of length ``b3``.
    """
    sh, fail = shoulder(pw[0], pw[1], off, tol, what="wrist centre", off_name=off_name,
                        clip=clip)
    out: list[Cand] = []
    fails = [fail] if fail else []
    for q1, u, slab, snote in sh:
        el, efail = two_link(u, pw[2] - d1, a2, b3, tol, joints=("q2", "q3"), names=names,
                             what="wrist centre", clip=clip)
        if efail:
            fails.append(efail)
        for th2, th3, elab, enote in el:
            out.append(Cand([q1, th2, th3], [slab, elab], [n for n in (snote, enote) if n]))
    return out, (failure(fails) if fails and (clip or not out) else None)


def solve_elbow_offset(t: DHTable, p: np.ndarray, phi: float | None, tol: float,
                       clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``[q1, q2, q3]`` reaching the wrist-centre position ``p`` [m].

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    return elbow_arm(p, t.d[0], t.d[1], t.a[1], t.a[2], tol, clip, off_name="d",
                     names=("a2", "a3"))
