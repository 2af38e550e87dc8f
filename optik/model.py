"""The kinematic model: a tree of frames connected by joints, independent of its source.

URDF files, DH tables and the built-in library all produce a :class:`KinematicModel`; the
:class:`~optik.robot.Robot` turns it into CasADi expressions once.

Every joint moves its child frame relative to its parent frame as::

    T_child = T_parent @ origin @ motion(q) @ post

where ``motion`` is a rotation about ``axis`` (revolute, continuous) or a translation along it
(prismatic), and ``post`` is a constant transform (identity for URDF joints; the trailing part
of a DH row).

A *mimic* joint moves but has no coordinate of its own: its position is
``multiplier * q[master] + offset`` (a chain of mimics is resolved to the independent joint at
its end), and its motion enters the Jacobians through the master's column. Its own limits are
kept on the :class:`Joint` but not enforced: the robot's limits are those of the independent
joints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .exceptions import FrameNotFoundError, InvalidInputError

__all__ = ["JOINT_KINDS", "Joint", "KinematicModel"]

#: The joint kinds optik models.
JOINT_KINDS = ("revolute", "continuous", "prismatic", "fixed")

_I4 = np.eye(4)


@dataclass(frozen=True)
class Joint:
    """One joint of a kinematic tree.

    Attributes:
        name: Joint name (unique in the model).
        kind: One of :data:`JOINT_KINDS`.
        parent: Name of the parent frame.
        child: Name of the child frame.
        origin: (4, 4) constant transform from the parent frame to the joint frame.
        axis: (3,) unit axis of motion, in the joint frame.
        post: (4, 4) constant transform applied after the motion.
        lower: Lower position limit [rad] or [m] (``-inf`` when unlimited).
        upper: Upper position limit [rad] or [m] (``+inf`` when unlimited).
        velocity: Velocity limit [rad/s] or [m/s] (``+inf`` when unknown).
        mimic: ``(master, multiplier, offset)`` when the joint follows another one
            (position ``multiplier * q_master + offset``, offset in [rad] or [m]), else ``None``.
    """

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray = field(default_factory=lambda: np.eye(4))
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    post: np.ndarray = field(default_factory=lambda: np.eye(4))
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf
    mimic: tuple[str, float, float] | None = None

    @property
    def moving(self) -> bool:
        """Whether the joint moves (a mimic joint moves, with no coordinate of its own)."""
        return self.kind != "fixed"

    @property
    def independent(self) -> bool:
        """Whether the joint has a coordinate of its own in ``q`` (moving and not a mimic)."""
        return self.kind != "fixed" and self.mimic is None

    @property
    def revolute(self) -> bool:
        """Whether the joint rotates (revolute or continuous)."""
        return self.kind in ("revolute", "continuous")


class KinematicModel:
    """A kinematic tree rooted at one base frame.

    Args:
        name: Model name.
        base: Name of the root frame; every pose is expressed in it.
        joints: The joints, each with its parent already defined (base first).
        tips: Names of the end frames (default: the leaves of the tree).
        meta: Source information (e.g. the DH table) for solvers that need it.

    Attributes:
        moving_joints: The independent moving joints, in the order of ``q``.
        index: Column of each independent joint in ``q``.
        mimic_joints: For each mimic joint, ``(master, multiplier, offset)`` with ``master``
            an independent joint (chains of mimics resolved).

    Raises:
        InvalidInputError: The joints do not form a tree rooted at ``base``, or a mimic joint
            follows a joint that is not a moving joint of the model (or a cycle of mimics).
    """

    def __init__(
        self,
        name: str,
        base: str,
        joints: Sequence[Joint],
        *,
        tips: Sequence[str] | None = None,
        meta: dict | None = None,
    ) -> None:
        self.name = name
        self.base = base
        self.meta: dict = dict(meta or {})
        frames = [base]
        parent_joint: dict[str, Joint] = {}
        for j in joints:
            if j.kind not in JOINT_KINDS:
                raise InvalidInputError(f"joint {j.name!r}: unknown kind {j.kind!r}")
            if j.parent not in parent_joint and j.parent != base:
                raise InvalidInputError(
                    f"joint {j.name!r}: parent frame {j.parent!r} is not defined before it"
                )
            if j.child in parent_joint or j.child == base:
                raise InvalidInputError(f"joint {j.name!r}: frame {j.child!r} has two parents")
            parent_joint[j.child] = j
            frames.append(j.child)
        names = [j.name for j in joints]
        if len(set(names)) != len(names):
            raise InvalidInputError("joint names must be unique")
        self.joints: tuple[Joint, ...] = tuple(joints)
        self.frames: tuple[str, ...] = tuple(frames)
        self._parent_joint = parent_joint
        moving = [j for j in joints if j.independent]
        self.moving_joints: tuple[Joint, ...] = tuple(moving)
        self.index: dict[str, int] = {j.name: i for i, j in enumerate(moving)}
        self.mimic_joints: dict[str, tuple[str, float, float]] = _resolve_mimics(joints)
        has_child = {j.parent for j in joints}
        leaves = [f for f in frames if f not in has_child]
        self.tips: tuple[str, ...] = tuple(tips) if tips is not None else tuple(leaves)
        for t in self.tips:
            self.check_frame(t)

    @property
    def dof(self) -> int:
        """Number of degrees of freedom (independent moving joints; mimics excluded)."""
        return len(self.moving_joints)

    def check_frame(self, frame: str) -> str:
        """Return ``frame`` if it exists.

        Raises:
            FrameNotFoundError: Listing the valid frame names.
        """
        if not isinstance(frame, str) or frame not in self.frames:
            raise FrameNotFoundError(frame, self.frames)
        return frame

    def chain(self, frame: str) -> list[Joint]:
        """The joints from the base to ``frame``, base first."""
        self.check_frame(frame)
        out: list[Joint] = []
        f = frame
        while f != self.base:
            j = self._parent_joint[f]
            out.append(j)
            f = j.parent
        out.reverse()
        return out


def _resolve_mimics(joints: Sequence[Joint]) -> dict[str, tuple[str, float, float]]:
    """Each mimic joint as ``(independent master, multiplier, offset)``."""
    by_name = {j.name: j for j in joints}
    out: dict[str, tuple[str, float, float]] = {}
    for j in joints:
        if j.mimic is None:
            continue
        if j.kind == "fixed":
            raise InvalidInputError(f"joint {j.name!r}: a fixed joint cannot be a mimic joint")
        a, b = 1.0, 0.0  # q_j = a * q_cur + b
        cur, seen = j, [j.name]
        while cur.mimic is not None:
            master, mult, off = cur.mimic
            if not (math.isfinite(mult) and math.isfinite(off)):
                raise InvalidInputError(
                    f"joint {cur.name!r}: mimic multiplier and offset must be finite")
            m = by_name.get(master)
            if m is None or not m.moving:
                why = "not in the model" if m is None else "a fixed joint"
                raise InvalidInputError(
                    f"joint {cur.name!r} mimics {master!r}, which is {why}; a mimic joint must "
                    "follow a moving joint of the model")
            a, b = a * mult, a * off + b
            if master in seen:
                raise InvalidInputError(f"joints {seen} mimic each other in a cycle")
            seen.append(master)
            cur = m
        out[j.name] = (cur.name, a, b)
    return out
