"""Collision-free IK, one vocabulary for every method: the options, the refusal, the verdict.

- :data:`COLLISION_OPTIONS`: ``scene``, ``margin``, ``self_collision``, the options a method
  that enforces collision avoidance adds to its :class:`~optik.solvers.options.OptionSpec`
  (``lm`` and ``auto`` today). Having them is what makes a method one that can
  (:func:`enforcing_methods`); :func:`optik.solve` refuses ``scene=`` for the others
  (:func:`refuse`), naming those that can.
- :func:`requirement`: the validated options as a :class:`~optik.collision.CollisionCheck`,
  or ``None`` when nothing is asked (no scene, ``self_collision`` not ``True``): the plain
  solve, unchanged.
- :func:`judge`: the last step of a collision-free solve, whatever the method. ``success``
  then also means that the exact minimum signed distance over every checked pair (coal, on
  the given geometry) is at least ``margin`` (within
  :data:`~optik.collision.check.TOLERANCE`); ``info`` carries ``min_distance``,
  ``closest``, ``closest_points``, ``margin``, ``collision_free`` and
  ``colliding_solutions``. A target reached only in collision from
  :data:`INFEASIBLE_AFTER` starts or more has status ``infeasible`` (as the NLP says of
  constraints no start could meet), with the closest candidate as ``q``.

A method gains collision avoidance in three steps (``lm`` is the example): extend its
:class:`~optik.solvers.options.OptionSpec` with :data:`COLLISION_OPTIONS`; in its run, take
``check = requirement(robot, opts)`` (``None``: the plain solve) and enforce
``check.approximate()`` as it can -- ``.expr`` is the rows as one CasADi column in
``robot.q_sym`` (smooth, each a lower bound of its pair's exact distance: ``rows >= margin``
as NLP constraints, or their gradients as velocity-damper rows of a step QP), ``.function``
its compiled form -- or, without compiling the rows' Jacobian,
``collision_ik(robot, frame, kind).active_rows(q, pack_rows(check.approximate(), rigid),
influence)`` (:mod:`optik.solvers.lm.collision`) gives the rows below ``influence`` and their
gradients from C in a few microseconds; and finish each result with
``judge(res, check, reached=..., colliding=...)``.
:func:`enforcing_methods` then lists it, and :func:`optik.solve` and
:func:`optik.solve_batch` (target by target for a method without a batch kernel) stop
refusing it.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any, cast

from numpy.typing import ArrayLike

from ..collision import Clearance, CollisionCheck
from ..collision.check import as_scene
from ..exceptions import InvalidOptionError
from ..geometry import Box
from ..robot import Robot
from . import options as op
from . import registry
from .result import IKResult, Status

__all__ = ["COLLISION_KEYS", "COLLISION_OPTIONS", "INFEASIBLE_AFTER", "enforcing_methods",
           "fixed_clearance", "judge", "refuse", "requirement"]

#: The option names of collision avoidance.
COLLISION_KEYS = frozenset({"scene", "margin", "self_collision"})
#: Colliding starts (each reached the target) from which a solve without a free answer says
#: ``infeasible``.
INFEASIBLE_AFTER = 3


def _scene(name: str, v: Any) -> Any:
    return as_scene(v, name)


def _self_collision(name: str, v: Any) -> bool | None:
    if v is None:
        return None
    try:
        return op.boolean(name, v)
    except InvalidOptionError:
        raise InvalidOptionError(f"option {name} must be True, False or None, got {v!r:.60}",
                                 option=name, valid=["True", "False", "None"]) from None


COLLISION_OPTIONS = (
    op.Option("scene", None, _scene,
              "obstacles in the base frame (optik.Scene or a list of shapes); with one the "
              "answer must keep `margin` from them and, unless self_collision=False, from itself"),
    op.Option("margin", 0.0, op.number(minimum=0.0, strict=False),
              "smallest signed distance [m] a collision-free answer keeps over the checked "
              "pairs"),
    op.Option("self_collision", None, _self_collision,
              "check the robot's self pairs (None: with a scene; True alone: self pairs only)"),
)


def enforcing_methods() -> list[str]:
    """The registered methods that enforce collision avoidance (those taking ``scene``)."""
    return [n for n in registry.method_names() if "scene" in registry.get(n).options]


def refuse(method: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` for a method without collision avoidance.

    Options that ask for nothing (``scene=None``, ``self_collision=None`` or ``False``) are
    dropped; anything else is refused.

    Raises:
        InvalidOptionError: ``scene`` given, ``self_collision=True`` or ``margin`` (the
            message names the methods that can enforce it).
    """
    asked = [k for k in sorted(COLLISION_KEYS & options.keys())
             if not (k in ("scene", "self_collision") and options[k] in (None, False))]
    if not asked:
        return {k: v for k, v in options.items() if k not in COLLISION_KEYS}
    can = enforcing_methods()
    raise InvalidOptionError(
        f"method {method!r} cannot enforce collision avoidance (option {asked[0]!r}); the "
        f"methods that can: {can}", option=asked[0], valid=can)


def requirement(robot: Robot, opts: Mapping[str, Any]) -> CollisionCheck | None:
    """The collision requirement of validated options, or ``None``.

    ``None``: nothing asked, or no pair to check (an empty scene without the self pairs).

    Raises:
        NoCollisionGeometryError: Asked of a robot without collision geometry.
        GeometryError: A scene object allowing a link the robot does not have.
    """
    scene = opts.get("scene")
    own = opts.get("self_collision")
    if scene is None and not own:
        return None
    check = CollisionCheck(robot, scene, self_collision=own, margin=opts.get("margin", 0.0))
    if not check.pairs():
        return None  # nothing to check (an empty scene without the self pairs): the plain solve
    return check


def judge(res: IKResult, check: CollisionCheck, *, reached: bool, colliding: int = 0,
          bounds: ArrayLike | None = None, fixed: Collection[str] = (),
          info: Mapping[str, Any] | None = None, clearance: Clearance | None = None
          ) -> IKResult:
    """The verdict of a collision-free solve on its answer, checked with coal.

    Args:
        res: The method's result (``res.q`` the answer).
        check: The requirement.
        reached: Whether ``res.q`` reaches the target within the tolerances and the joint
            limits, every other constraint met (collision aside).
        colliding: How many starts reached the target only in collision.
        bounds: Per checked pair a lower bound of its exact distance (see
            :meth:`CollisionCheck.verify`), or ``None``.
        fixed: Links whose pose is the same at every solution of the target (links that do
            not move, links rigid with the driven frame of a pose target): when the closest
            pair is one of them against a scene object, every solution collides --
            ``infeasible``, proven.
        info: More entries for ``res.info`` (the method's own evidence).
        clearance: ``check.verify(res.q)`` when the caller has it already.

    Returns:
        ``res``, with ``success``, ``status``, ``message`` and ``info`` set (see the module).
    """
    clr = clearance if clearance is not None else check.verify(res.q, bounds)
    res.info.update(clr.info())
    res.info["colliding_solutions"] = int(colliding)
    res.info["distance_queries"] = clr.queries
    if info:
        res.info.update(info)
    where = f"{clr.min_distance:.4g} m ({' - '.join(clr.closest)})" if clr.closest else "inf"
    if reached and clr.free:
        res.success = True
        res.status = Status.CONVERGED
        res.message = f"target reached within tol, collision-free: min distance {where}"
        return res
    res.success = False
    if reached:
        n = max(int(colliding), 1)
        res.info["colliding_solutions"] = n
        pair = clr.closest
        if pair is not None and pair[0] in fixed and pair[1] not in check.collision:
            res.status = Status.INFEASIBLE
            res.message = (f"every solution collides: {pair[0]} is where it is at every "
                           f"solution of this target, {clr.min_distance:.4g} m from {pair[1]} "
                           f"(margin {check.margin:g} m)")
            return res
        if n >= INFEASIBLE_AFTER:
            res.status = Status.INFEASIBLE
        elif res.status is Status.CONVERGED:
            res.status = Status.STALLED
        res.message = (f"the target was reached from {n} start(s), always closer than the "
                       f"margin {check.margin:g} m: min distance {where} (best candidate)")
    else:
        res.message += f"; min distance {where}"
    return res



def fixed_clearance(check: CollisionCheck, target: ArrayLike, frame: str | None,
                    fixed: Collection[str], *, below: float | None = None
                    ) -> tuple[float, tuple[str, str]] | None:
    """The exact clearance, at every solution of a pose target, of the links it fixes.

    A link that does not move, or moves rigidly with ``frame``, is at the same pose at every
    configuration reaching the pose ``target`` of ``frame``: its distance to each scene
    object is then known before any solve (coal, on the given geometry). Below the margin,
    every solution collides.

    Shape pairs are pruned by bounding balls (a pair whose bound cannot beat the closest one
    found is not computed), so that a hand far from everything costs few coal queries.

    Args:
        check: The requirement.
        target: (4, 4) pose of ``frame`` [m].
        frame: The target frame (``None``: the tip).
        fixed: The links whose pose every solution fixes (:func:`~.lm.collision.rigid_links`).
        below: Only pairs closer than this matter [m]: those whose bound is at least
            ``below`` are not computed (``None``: every pair may be the closest).

    Returns:
        ``(distance [m], (link, object))`` of the closest such pair (with ``below``: of the
        pairs closer than ``below``), or ``None`` (no scene, no fixed link with shapes, or
        none closer than ``below``).
    """
    import coal
    import numpy as np

    from ..collision.model import _scene_bounds

    scene = check.scene
    if scene is None or not fixed:
        return None
    shapes, H, still, radii = _fixed_poses(check, frame, fixed)
    if not shapes:
        return None
    Td = np.asarray(target, dtype=float)
    # every shape's bounding-ball centre in the base frame (a still link's is where it is)
    Cw = np.where(still[:, None], H[:, :3], H @ Td[:3, :3].T + Td[:3, 3])
    oc, orad, onrm, ooff, isplane = _scene_bounds(scene)
    # per shape and object a lower bound of the distance (<= max(d, 0)): the shape's
    # bounding ball against the object's, against a half-space or a box exactly
    diff = Cw[:, None, :] - oc[None, :, :]
    lbs = np.where(isplane[None, :], Cw @ onrm.T - ooff[None, :],
                   np.sqrt((diff * diff).sum(axis=2)) - orad[None, :]) - radii[:, None]
    objects = list(scene)
    boxes = [i for i, o in enumerate(objects) if isinstance(o, Box)]
    if boxes:  # the distance from the ball's centre to the box (0 inside)
        R = np.stack([objects[i]._pose[:3, :3] for i in boxes])
        t = np.stack([objects[i]._pose[:3, 3] for i in boxes])
        h = np.stack([0.5 * cast(Box, objects[i]).size for i in boxes])
        local = np.einsum("kbj,bji->kbi", Cw[:, None, :] - t[None], R)
        out = np.maximum(np.abs(local) - h[None], 0.0)
        lbs[:, boxes] = np.sqrt((out * out).sum(axis=2)) - radii[:, None]
    allowed = np.array([[link in o.allow for o in objects] for link, *_ in shapes],
                       dtype=bool).reshape(lbs.shape)
    cut = math.inf if below is None else float(below)
    order = np.argsort(np.where(allowed, math.inf, lbs), axis=None, kind="stable")
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    Tobj = scene.coal_transforms()
    best: tuple[float, tuple[str, str]] | None = None
    m = len(objects)
    flat = lbs.ravel().tolist()
    ok = (~allowed).ravel().tolist()
    for k in order.tolist():
        lb = flat[k]
        if not ok[k] or (lb > 0 and lb >= min(cut, best[0] if best else cut)):
            break  # in order of the bounds: no later pair can be closer (or below the cut)
        a, i = divmod(k, m)
        link, is_still, Trel, shp = shapes[a]
        P = Trel if is_still else Td @ Trel
        res.clear()
        d = float(coal.distance(shp.coal_geometry(), coal.Transform3s(P[:3, :3].copy(),
                                                                       P[:3, 3].copy()),
                                objects[i].coal_geometry(), Tobj[i], req, res))
        if d < cut and (best is None or d < best[0]):
            best = (d, (link, objects[i].name or ""))
    return best


def _fixed_poses(check: CollisionCheck, frame: str | None, fixed: Collection[str]
                 ) -> tuple[list[tuple[str, bool, Any, Any]], Any, Any, Any]:
    """The shapes of the fixed links, for :func:`fixed_clearance`.

    Returns:
        ``(shapes, H, still, radii)``: per shape its link, whether the link is still, its
        pose (in the base frame if still, else relative to ``frame``) and the shape; (k, 3)
        the centres of their bounding balls in the same frames; (k,) the still
        flags; (k,) the balls' radii. Cached per robot, frame and fixed links, for the
        robot's current collision model.
    """
    import numpy as np

    robot = cast(Robot, check.robot)  # the CollisionCheck of an optik.Robot
    rc = check.collision
    model = rc.spheres()  # a new object whenever the collision geometry changes

    def make() -> tuple[Any, tuple[list[tuple[str, bool, Any, Any]], Any, Any, Any]]:
        q1, q2 = robot.random_configurations(2, rng=0)
        inv = np.linalg.inv(robot.fk(q1, frame))
        shapes, H, radii = [], [], []
        for g in rc:
            if g.link not in fixed:
                continue
            T1 = robot.fk(q1, g.frame)
            still = bool(np.allclose(T1, robot.fk(q2, g.frame), atol=1e-9, rtol=0))
            Tg = (T1 if still else inv @ T1) @ g.offset
            for shp in g.shapes:
                Trel = Tg @ shp._pose
                c, r = shp._bound()
                shapes.append((g.link, still, Trel, shp))
                H.append(Trel[:3, :3] @ c + Trel[:3, 3])
                radii.append(r)
        out = (shapes, np.array(H, dtype=float).reshape(-1, 3),
               np.array([s[1] for s in shapes], dtype=bool), np.array(radii, dtype=float))
        return model, out  # the model kept alive with its entry: its id is not reused

    key = ("fixed_clearance_poses", frame, frozenset(fixed), id(model))
    got_model, poses = robot.cached(key, make)
    assert got_model is model
    return poses
