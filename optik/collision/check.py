"""What a collision-free answer must satisfy, and the check of it on the exact geometry.

A :class:`CollisionCheck` names the pairs checked (a scene's objects against the links they
do not allow, the robot's self pairs or both) and the ``margin``; :meth:`CollisionCheck.verify`
measures a configuration with coal (:meth:`RobotCollision.nearest`, the exact distance of the
closest pair only) and says whether it is free: the exact minimum signed distance over every
checked pair is at least ``margin - TOLERANCE``. Every solver that enforces collision
avoidance approximately (balls, smoothed norms) is judged by this one rule.

The ball approximation's rows (:class:`~optik.collision.ApproximateDistances`) are lower
bounds of the exact distances, so "every row >= margin" already proves "free": solvers use it
as a filter, and :meth:`verify` takes the rows' pair minima as the bounds of its search, which
then usually needs one or two coal queries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import GeometryError
from ..geometry import Shape
from .model import ApproximateDistances, Robot
from .scene import Scene

__all__ = ["TOLERANCE", "Clearance", "CollisionCheck", "as_scene"]

#: How far below the margin an exact distance may be and still count as free [m] (coal's
#: GJK / EPA work to ~1e-8 m on these shapes).
TOLERANCE = 1e-6


def as_scene(scene: Any, field: str = "scene") -> Scene | None:
    """``scene`` as a :class:`Scene`: one already, a shape, or a list of shapes (``None`` stays).

    Raises:
        GeometryError: Anything else (the field named, the valid kinds listed), or a list
            with something that is not a shape.
    """
    if scene is None or isinstance(scene, Scene):
        return scene
    if isinstance(scene, Shape):
        return Scene([scene])
    valid = "optik.Scene([...]) or a list of Box, Sphere, Capsule, Cylinder, Plane, Mesh"
    if isinstance(scene, str | bytes | dict) or not hasattr(scene, "__iter__"):
        raise GeometryError(field, f"must be an optik.Scene or a list of shapes, got "
                            f"{type(scene).__name__}", valid=valid)
    items = list(scene)
    for i, item in enumerate(items):
        if not isinstance(item, Shape):
            raise GeometryError(f"{field}[{i}]", f"is a {type(item).__name__}, not a shape",
                                valid=valid)
    return Scene(items)


@dataclass(frozen=True)
class Clearance:
    """The exact clearance of one configuration (see :meth:`CollisionCheck.verify`).

    Attributes:
        min_distance: The smallest exact signed distance over the checked pairs [m] (``inf``
            when no pair is checked).
        closest: The names of the closest pair (``None`` when no pair is checked).
        point_a: (3,) its witness point on the first body, base frame [m].
        point_b: (3,) its witness point on the second body, base frame [m].
        margin: The margin asked for [m].
        free: ``min_distance >= margin - TOLERANCE``.
        queries: How many coal distance queries it took.
    """

    min_distance: float
    closest: tuple[str, str] | None
    point_a: NDArray[np.float64]
    point_b: NDArray[np.float64]
    margin: float
    free: bool
    queries: int

    def info(self) -> dict[str, Any]:
        """The entries a result's ``info`` carries: ``min_distance``, ``closest``, ..."""
        return {"min_distance": self.min_distance, "closest": self.closest,
                "closest_points": (self.point_a, self.point_b), "margin": self.margin,
                "collision_free": self.free}


class CollisionCheck:
    """The collision requirement of a solve: the pairs checked and the margin.

    Args:
        robot: The robot (with collision geometry).
        scene: Obstacles in the base frame (a :class:`Scene`, a shape or a list of shapes),
            or ``None``.
        self_collision: Check the robot's self pairs; ``None``: yes.
        margin: The smallest signed distance a free configuration keeps [m], >= 0.

    Raises:
        NoCollisionGeometryError: The robot has no collision shapes.
        GeometryError: A scene that is not one, or an object allowing an unknown link.
        InvalidInputError: ``margin`` not a finite number >= 0, ``self_collision`` not a
            boolean or ``None``, or nothing to check (no scene and no self pairs).
    """

    def __init__(self, robot: Robot, scene: Any = None, *, self_collision: bool | None = None,
                 margin: float = 0.0) -> None:
        from .._validate import real_number

        if self_collision is not None and not isinstance(self_collision, bool | np.bool_):
            raise GeometryError("self_collision", f"must be True, False or None, got "
                                f"{self_collision!r:.40}")
        self.margin = real_number(margin, "margin", minimum=0.0)
        self.scene = as_scene(scene)
        self.self_collision = True if self_collision is None else bool(self_collision)
        if self.scene is None and not self.self_collision:
            raise GeometryError("scene", "nothing to check: no scene and self_collision=False")
        self.robot = robot
        self.collision = robot.collision
        self.collision._require()
        if self.scene is not None:
            self.collision._plan(self.scene, self.self_collision)  # an unknown allowed link

    def __repr__(self) -> str:
        what = []
        if self.scene is not None:
            what.append(f"{len(self.scene)} scene objects")
        if self.self_collision:
            what.append("self pairs")
        return f"CollisionCheck({' + '.join(what)}, margin={self.margin:g})"

    def pairs(self) -> int:
        """How many body pairs are checked (0: nothing to check, e.g. an empty scene)."""
        return len(self.collision._plan(self.scene, self.self_collision))

    def approximate(self) -> ApproximateDistances:
        """The ball approximation of the checked pairs (built once per scene, cached)."""
        return self.collision.approximate(self.scene, self_collision=self.self_collision)

    def verify(self, q: ArrayLike, bounds: ArrayLike | None = None) -> Clearance:
        """The exact clearance of ``q`` with coal, and whether it is free.

        Args:
            q: (dof,) joint positions.
            bounds: Per pair a lower bound ``b <= max(d, 0)`` of its exact distance ``d``
                (e.g. the approximation's pair minima), to prune the search; ``None``: each
                shape's bounding ball.
        """
        res = self.collision.nearest(q, self.scene, self_collision=self.self_collision,
                                     bounds=bounds)
        queries = self.collision.last_queries
        if not len(res):
            return Clearance(math.inf, None, np.zeros(3), np.zeros(3), self.margin, True,
                             queries)
        d = float(res.distance[0])
        return Clearance(d, res.pairs[0], res.point_a[0], res.point_b[0], self.margin,
                         d >= self.margin - TOLERANCE, queries)
