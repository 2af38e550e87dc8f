"""Elbow arms: base yaw with a shoulder offset, then a planar 2R to the wrist centre.

``elbow_offset``: three revolute joints (Spong's articulated arm with shoulder offset
``d[1]``); target the wrist-centre position. 4 solutions (shoulder left / right x elbow up /
down). The arm (shoulder and elbow) is shared with the spherical-wrist 6R
arm in :mod:`._assembly`, and so are its texts here (:func:`arm_notes`).
"""

from __future__ import annotations

import numpy as np

from ...spatial._generic import NP
from ._assembly import Branch, elbow_offset
from ._base import Cand, DHTable
from ._present import NAMES, Names, candidates, elbow_note, shoulder_note

__all__ = ["arm_notes", "solve_elbow_offset"]

_NAMES = NAMES["elbow_offset"]


def arm_notes(b: Branch, names: Names) -> list[str]:
    """The singular notes of the shoulder and the elbow of an elbow arm's branch."""
    out = [shoulder_note(b.part_bits[0], names),
           elbow_note(b.part_bits[1], int(b.parts[1][0]), names)]
    return [n for n in out if n]


def solve_elbow_offset(t: DHTable, p: np.ndarray, phi: float | None, tol: float,
                       clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``[q1, q2, q3]`` reaching the wrist-centre position ``p`` [m].

    The assembly of :func:`._assembly.elbow_offset` in numpy, with the texts.

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    return candidates(elbow_offset(NP, t, p.tolist(), [0.0] * 3, tol, phi), clip,
                      lambda b: arm_notes(b, _NAMES), _NAMES)
