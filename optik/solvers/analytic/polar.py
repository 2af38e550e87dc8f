"""The RRP polar (spherical) arm: base yaw, shoulder pitch, prismatic reach.

``rrp_polar``: target the tip position; 4 solutions ``q3 = +-rho`` (``rho`` the distance from
the shoulder point (0, 0, d[0])), each with the base facing the target or turned away
(``(q1, q2) -> (q1 + pi, pi - q2)`` gives the same direction).
"""

from __future__ import annotations

import numpy as np

from ...spatial._generic import NP
from ._assembly import Branch, rrp_polar
from ._base import Cand, DHTable
from ._present import candidates
from ._subproblems import AXIS_FAMILY, POINT_FAMILY

__all__ = ["solve_rrp_polar"]

_POINT = ("q1, q2 arbitrary: target at the shoulder point (0, 0, d1), q3 = 0; "
          "q1 = q2 = 0 shown")
_AXIS = "q1 arbitrary: target on the z axis (px^2 + py^2 = 0); q1 = 0 shown"
_AXIS_LABELS = {0: "prismatic extended (q3 > 0), q1 = 0", 2: "prismatic reversed (q3 < 0), q1 = 0"}


def solve_rrp_polar(t: DHTable, p: np.ndarray, phi: float | None, tol: float,
                    clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``[q1, q2, q3]`` reaching the tip position ``p`` [m] (always reachable).

    The assembly of :func:`._assembly.rrp_polar` in numpy, with the texts.

    Returns:
        The candidates and a failure message (``None``: always reachable).
    """
    def notes(b: Branch) -> list[str]:
        return [_POINT] if b.bits == POINT_FAMILY else [_AXIS] if b.bits == AXIS_FAMILY else []

    cands, fail = candidates(rrp_polar(NP, t, p.tolist(), [0.0] * 3, tol, phi), clip, notes,
                             {})
    for c in cands:  # on the axis the branch is one member of the q1 family: say so
        if c.notes == [_AXIS]:
            c.labels = [_AXIS_LABELS[0 if c.q[2] > 0 else 2]]
    return cands, fail
