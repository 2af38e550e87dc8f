"""6R arms whose position and orientation decouple: the spherical wrist and the UR type.

* ``spherical_wrist_6r`` (PUMA type): an elbow arm with offsets to the wrist centre, then
  three wrist axes through one point; target the tip pose. Up to 8 solutions (shoulder x
  elbow x wrist flip).
* ``ur_6r`` (Universal Robots type): axes 2, 3 and 4 parallel; target the tip pose. Up to 8
  solutions (shoulder x wrist up / down x elbow).
"""

from __future__ import annotations

import numpy as np

from ...spatial._generic import NP
from ._assembly import Branch, spherical_wrist_6r, ur_6r
from ._base import Cand, DHTable
from ._present import NAMES, candidates, elbow_note, shoulder_note
from .elbow import arm_notes

__all__ = ["solve_spherical_wrist_6r", "solve_ur_6r"]

_PUMA = NAMES["spherical_wrist_6r"]
_UR = NAMES["ur_6r"]


def solve_spherical_wrist_6r(t: DHTable, T: np.ndarray, phi: float | None, tol: float,
                             clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``q`` (6,) reaching the tip pose ``T`` (4, 4), in DH frame 0, tool removed.

    The assembly of :func:`._assembly.spherical_wrist_6r` in numpy, with the texts.

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    def notes(b: Branch) -> list[str]:
        out = arm_notes(b, _PUMA)
        if b.part_bits[2]:  # R36 = Rz(q4) Ry(-q5) Rz(q6): q5 = 0 or -pi
            up = b.q[4] == 0.0
            out.append(f"wrist singular (q5 = {'0' if up else 'pi'}): only q4 "
                       f"{'+' if up else '-'} q6 is determined; q4 = 0 shown")
        return out

    return candidates(spherical_wrist_6r(NP, t, T.tolist(), [0.0] * 6, tol, phi), clip,
                      notes, _PUMA)


def solve_ur_6r(t: DHTable, T: np.ndarray, phi: float | None, tol: float,
                clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``q`` (6,) reaching the tip pose ``T`` (4, 4), in DH frame 0, tool removed.

    The assembly of :func:`._assembly.ur_6r` in numpy, with the texts.

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    def notes(b: Branch) -> list[str]:
        out = [shoulder_note(b.part_bits[0], _UR),
               elbow_note(b.part_bits[1], int(b.parts[1][0]), _UR)]
        if b.part_bits[2]:
            q6 = float(b.q[5])
            shown = "q6 = 0 shown" if q6 == 0.0 else (
                f"q6 = {q6:.6g} shown (q6 = 0 puts the elbow out of reach)")
            out.append(f"wrist singular (sin q5 = 0, q5 = {'0' if b.q[4] == 0.0 else 'pi'}): "
                       "q6 arbitrary (axis 6 parallel to axes 2, 3, 4; q2, q3, q4 follow q6); "
                       + shown)
        return [n for n in out if n]

    return candidates(ur_6r(NP, t, T.tolist(), [0.0] * 6, tol, phi), clip, notes, _UR)
