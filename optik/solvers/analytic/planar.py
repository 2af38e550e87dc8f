"""Planar structures: the 2R arm, and the 4-DOF arm with a planar wrist (tool pitch).

* ``planar_2r``: two revolute joints with parallel axes (alpha = 0), lengths ``a[0]``,
  ``a[1]``; target the tip position in the plane. 2 solutions (elbow up / down).
* ``planar_wrist_4r``: a base yaw, then three parallel pitch joints (the rexarm): the target
  is the tip position plus the tool pitch ``phi``. Up to 4 solutions (base facing the target
  or turned away, x elbow up / down).

The RexArm of the lecture notes (003) measures its angles from the vertical ``z0``, clockwise
in the arm's plane, and its tool angle ``phi`` below the horizontal; optik's rexarm4 measures
``q2`` from the horizontal, counter-clockwise (elevation), and ``phi`` above it. The mapping
(checked in ``tests/test_seeds.py``)::

    theta1 = q1,  theta2 = pi/2 - q2,  theta3 = -q3,  theta4 = -q4,  phi_notes = -phi

under which the notes' ``theta1 = atan2(y_g, x_g)``, ``cos theta3 = (dz^2 + dr^2 - L2^2 -
L3^2) / (2 L2 L3)``, ``theta2 = pi/2 - beta -/+ psi`` and ``theta4 = phi - theta2 - theta3 +
pi/2`` are optik's "base facing the target" solutions (the notes do not list the base turned
away). Their "elbow up" (``theta3 >= 0``, i.e. ``q3 <= 0``) is optik's "elbow up" (the elbow
above the line from the shoulder to the wrist point) when the wrist point is in front of the
base axis (``dr > 0``); behind it the two names swap, optik's staying geometric.
"""

from __future__ import annotations

import numpy as np

from ...spatial._generic import NP
from ._assembly import Branch, planar_2r, planar_wrist_4r
from ._base import Cand, DHTable
from ._present import NAMES, candidates, elbow_note

__all__ = ["solve_planar_2r", "solve_planar_wrist_4r"]

_NAMES_2R = NAMES["planar_2r"]
_NAMES_4R = NAMES["planar_wrist_4r"]
_AXIS_4R = ("q1 arbitrary: target on the base z axis (px^2 + py^2 = 0); the tool heading "
            "turns with q1; shown for the heading +x (q1 = 0 or pi)")


def solve_planar_2r(t: DHTable, p: np.ndarray, phi: float | None, tol: float,
                    clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``[q1, q2]`` reaching the tip position ``p`` (x, y used) [m].

    The assembly of :func:`._assembly.planar_2r` in numpy, with the texts.

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    def notes(b: Branch) -> list[str]:
        n = elbow_note(b.part_bits[0], int(b.parts[0][0]), _NAMES_2R)
        return [n] if n else []

    return candidates(planar_2r(NP, t, p.tolist(), [0.0, 0.0], tol, phi), clip, notes,
                      _NAMES_2R)


def solve_planar_wrist_4r(t: DHTable, p: np.ndarray, phi: float | None, tol: float,
                          clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``[q1..q4]`` reaching the tip position ``p`` [m] at the tool pitch ``phi``.

    ``phi`` [rad]: the last link points along ``cos(phi) h + sin(phi) z``, ``h`` the
    horizontal unit vector from the base axis toward the target. The assembly of
    :func:`._assembly.planar_wrist_4r` in numpy, with the texts.

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    assert phi is not None

    def notes(b: Branch) -> list[str]:
        out = [_AXIS_4R] if b.part_bits[0] else []
        n = elbow_note(b.part_bits[1], int(b.parts[1][0]), _NAMES_4R)
        return [*out, n] if n else out

    return candidates(planar_wrist_4r(NP, t, p.tolist(), [0.0] * 4, tol, phi), clip, notes,
                      _NAMES_4R)
