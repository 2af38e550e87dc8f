"""The RRP polar (spherical) arm: base yaw, shoulder pitch, prismatic reach.

``rrp_polar``: target the tip position; 4 solutions ``q3 = +-rho`` (``rho`` the distance from
the shoulder point (0, 0, d[0])), each with the base facing the target or turned away
(``(q1, q2) -> (q1 + pi, pi - q2)`` gives the same direction).
"""

from __future__ import annotations

import math

import numpy as np

from ._base import Cand, DHTable

__all__ = ["solve_rrp_polar"]

_PI = math.pi


def solve_rrp_polar(t: DHTable, p: np.ndarray, phi: float | None, tol: float,
                    clip: bool) -> tuple[list[Cand], str | None]:
    """Candidates ``[q1, q2, q3]`` reaching the tip position ``p`` [m] (always reachable).

    Returns:
        The candidates and a failure message (``None`` if reachable).
    """
    dx, dy, dz = p[0], p[1], p[2] - t.d[0]
    h = math.hypot(dx, dy)
    rho = math.hypot(h, dz)
    if rho <= tol:
        note = ("q1, q2 arbitrary: target at the shoulder point (0, 0, d1), q3 = 0; "
                "q1 = q2 = 0 shown")
        return [Cand([0.0, 0.0, 0.0], ["prismatic retracted (q3 = 0)"], [note])], None
    if h <= tol:
        note = "q1 arbitrary: target on the z axis (px^2 + py^2 = 0); q1 = 0 shown"
        s = 1.0 if dz > 0 else -1.0
        return [
            Cand([0.0, s * _PI / 2, rho], ["prismatic extended (q3 > 0), q1 = 0"], [note]),
            Cand([0.0, -s * _PI / 2, -rho], ["prismatic reversed (q3 < 0), q1 = 0"], [note]),
        ], None
    t1 = math.atan2(dy, dx)
    t2 = math.atan2(dz, h)
    return [
        Cand([t1, t2, rho], ["prismatic extended (q3 > 0), base facing the target"]),
        Cand([t1 + _PI, _PI - t2, rho],
             ["prismatic extended (q3 > 0), base turned away (over the top)"]),
        Cand([t1, t2 + _PI, -rho], ["prismatic reversed (q3 < 0), base facing the target"]),
        Cand([t1 + _PI, -t2, -rho], ["prismatic reversed (q3 < 0), base turned away"]),
    ], None
