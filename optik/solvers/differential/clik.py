"""``optik.clik``: the closed-loop IK schemes of the lecture notes, and their tracking loop.

The documented namespace of the CLIK family (``optik.clik`` is this module): the schemes
(:mod:`.schemes`: :class:`PseudoInverse`, :class:`AngleAxis` (Siciliano's angle-axis scheme
with ``L``), :class:`Transpose`, :class:`OnlineNewton`, the
secondary objectives :class:`Posture`, :class:`JointCentering`, :class:`TaskGradient`), the
per-step QP as a scheme (:class:`DiffIKScheme`), the reference trajectories
(:mod:`.trajectories`: :func:`constant`, :func:`line`, :func:`circle`), the one loop
(:func:`track`) with its one result type (:class:`TrackResult`, :mod:`.tracking`), and the
textbook pseudo-inverses (:func:`left_pinv`, :func:`right_pinv`, :mod:`optik.solvers.linalg`).

Example:
    >>> robot = optik.robots.load("panda")
    >>> ref = optik.clik.circle(center, 0.1, 4.0, orientation=R)   # t -> (T_d, twist_d)
    >>> res = optik.clik.track(robot, optik.clik.PseudoInverse(gain=10.0), ref, dt=0.04,
    ...                        q0=q0, duration=4.0)
    >>> res.status, res.position_error.max(), res.summary()
    >>> optik.clik.track(robot, optik.clik.PseudoInverse(), ref, q0=q0, duration=4.0,
    ...                  error="rpy")       # Euler angles: E(phi_d)^-1 w_d fed forward
    >>> optik.clik.track(robot, optik.clik.AngleAxis(), ref, q0=q0, duration=4.0)  # with L

Deprecated names: ``TrackingResult`` (now :class:`TrackResult`); ``track(..., T=...)`` (now
``dt=``).
"""

from __future__ import annotations

import warnings
from typing import Any

from ..linalg import left_pinv, right_pinv
from .diffik import DiffIKScheme
from .schemes import (
    FEEDFORWARDS,
    AngleAxis,
    JointCentering,
    OnlineNewton,
    Posture,
    PseudoInverse,
    Scheme,
    Stability,
    StepInfo,
    TaskGradient,
    Transpose,
)
from .tracking import (
    MAX_RECORDED,
    MAX_STEPS,
    RUN_STATUSES,
    SchemeCannotKeepSceneError,
    TrackResult,
    track,
)
from .trajectories import Trajectory, circle, constant, line

__all__ = [  # the namespace: every scheme, the loop, its result, trajectories, pseudo-inverses
    "FEEDFORWARDS", "MAX_RECORDED", "MAX_STEPS", "RUN_STATUSES", "AngleAxis", "DiffIKScheme",
    "JointCentering",
    "OnlineNewton", "Posture", "PseudoInverse", "Scheme", "SchemeCannotKeepSceneError", "Stability",
    "StepInfo",
    "TaskGradient", "TrackResult", "Trajectory", "Transpose", "circle", "constant",
    "diffik_available", "left_pinv", "line", "right_pinv", "track",
]


def diffik_available() -> bool:
    """True: the per-step QP :class:`optik.DiffIK` (and :class:`DiffIKScheme`) is part of optik.

    Kept for code written when it was optional.
    """
    return True


def __getattr__(name: str) -> Any:
    if name == "TrackingResult":
        warnings.warn("optik.clik.TrackingResult is deprecated; use optik.clik.TrackResult "
                      "(the one result of every tracking loop)", DeprecationWarning,
                      stacklevel=2)
        return TrackResult
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
