r"""Which pairs are near, how near, and how fast they approach: what a per-step limit reads.

A :class:`Proximity` watches the checked pairs of one robot (its self pairs, and every link
against the objects of a scene) for a per-step collision limit
(:class:`optik.limits.CollisionLimit`), in three stages of growing cost:

1. **The screen** (:meth:`Proximity.screen`): one conservative lower bound per pair, written
   once symbolically so that a solver compiles it into its own per-step call. Each link is
   covered by capsules fixed in its frame (:func:`_link_capsules`: the link's own spheres,
   capsules and cylinders as capsules, exact for the usual primitive links; otherwise one
   capsule containing every covering ball of
   :meth:`~optik.collision.RobotCollision.spheres`, hence the link); a self pair's bound is
   the exact distance of the two links' nearest capsules, a scene pair's that of the capsule to the
   obstacle (planes, spheres and capsules exactly, a cylinder through the capsule that
   contains it, a box through the tangent lines of its convex distance at the segment's
   ends, a mesh through its bounding ball), the obstacle's pose and size being inputs. Each
   formula is one small C function called per pair (never inlined), so the step's code
   stays small. A pair whose bound is at least the influence distance is not near: a step
   with no such pair costs the screen only.
2. **Distances** (:meth:`Proximity.near`) of the shape pairs of the pairs the screen lets
   through: pruned with each shape's bounding ball when there are many, then computed by
   coal, signed, with witness points and the normal -- on the geometry as given
   (``geometry="exact"``), or on the covering balls (``geometry="spheres"``: coal's
   sphere-primitive distances, a lower bound of the exact ones since the balls contain the
   links). ``geometry="capsules"`` skips coal: the rows are the screen's capsule bounds and
   their gradients (:meth:`Proximity.capsule_rows`, one compiled call; against a box the
   exact capsule-box distance, :func:`capsule_box_distance`, not the screen's bound) --
   exact where a link is its capsules (a cylinder with a sphere of its radius at each end)
   against a plane, a ball, a capsule, a box or another such link, a lower bound elsewhere
   (a cylinder, a mesh), so a barrier on them is conservative.
3. **Witness-point Jacobians** (:meth:`Proximity.rates`): the rate of each distance,
   ``d_dot = n^T (J_b(p_b) - J_a(p_a)) v`` with ``J(p) = J_v - [p - o]_x J_w`` the Jacobian
   of the point ``p`` rigidly attached to the frame ``o`` of its link (a scene object is
   fixed), from one compiled call that gives every robot shape's pose and every collision
   frame's origin and world Jacobian. For two convex solids apart this is the exact
   derivative of the distance (the witness points are where it is attained).

Everything per robot and scene *structure* (the kinds of the obstacles, their names and the
links each allows) is built once; a scene of the same structure with other poses and sizes
reuses it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..build import CompiledFunction, named_function
from ..exceptions import GeometryError
from ..geometry import Box, Capsule, Cylinder, Mesh, Plane, Shape, Sphere
from .scene import Scene

if TYPE_CHECKING:  # pragma: no cover
    from ..robot import Robot

__all__ = ["GEOMETRIES", "NearPairs", "Proximity", "capsule_box_distance", "obstacle_parameters"]

FArr = NDArray[np.float64]
IArr = NDArray[np.int64]

#: The geometry a :class:`Proximity` measures: the shapes as given, or their covering balls.
GEOMETRIES = ("exact", "spheres", "capsules")
#: Numbers per obstacle in the screen's input: rotation (9, column-major), origin (3), size (3).
OBSTACLE_SIZE = 15
#: Obstacle slots the compiled functions of a :class:`Proximity` are built for, at least (a
#: scene with more objects: the next power of two). Every scene of at most that many objects
#: -- any kinds, sizes, allowed links -- shares them (:attr:`Proximity.compiled_structure`).
SLOTS = 4
#: The screen's kinds as the compiled functions number them (an unused slot: -1).
KIND_CODES = {"plane": 0, "sphere": 1, "capsule": 2, "box": 3}
#: Numbers of the table's head in :meth:`Proximity.screen_parameters`, after the slots: its
#: stamp, the objects, the obstacle pairs, the capsule pairs, whether some pair is inexact.
_HEAD = 5
#: Pieces of a capsule's segment in its bound to a box (tighter with more, each a few flops).
BOX_PIECES = 4
#: How far [m] a cylinder's end ball may be off its end and radius for the link to count as
#: its capsule (:func:`_capsules_exact`; a URDF's rounding, ``rpy="1.57 0 0"``, is ~1e-4).
CAPPED = 1e-4
#: Capsules longer than this [m] add rows for their end balls (:meth:`Proximity.capsule_pairs`).
END_BALLS = 1e-3
#: Shape pairs above which :meth:`Proximity.near` prunes with bounding balls before coal.
_PRUNE = 24
#: Below this distance [m] a pair counts as touching: its normal is read from coal, not
#: from the witness points.
_APART = 1e-6
_NO_INT, _NO_FLOAT, _NO_POINTS = np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3))
for _a in (_NO_INT, _NO_FLOAT, _NO_POINTS):
    _a.flags.writeable = False
_SCREEN_KINDS = {"sphere": "sphere", "box": "box", "capsule": "capsule",
                 "cylinder": "capsule", "plane": "plane", "mesh": "sphere"}


def obstacle_parameters(obj: Shape) -> tuple[str, FArr]:
    """The screen's kind of an obstacle and its 15 numbers (pose and size).

    A cylinder is screened as the capsule of the same radius and length (which contains it),
    a mesh as its bounding ball.
    """
    T = obj._pose
    size = np.zeros(3)
    if isinstance(obj, Mesh):
        c, r = obj.bounding_sphere()
        T = np.eye(4)
        T[:3, 3] = c
        size[0] = r
    elif isinstance(obj, Sphere):
        size[0] = obj.radius
    elif isinstance(obj, Box):
        size[:] = 0.5 * obj.size
    elif isinstance(obj, Capsule | Cylinder):
        size[:2] = obj.radius, 0.5 * obj.length
    elif not isinstance(obj, Plane):
        raise GeometryError(type(obj).__name__, "is not an obstacle kind",
                            valid=", ".join(_SCREEN_KINDS))
    return _SCREEN_KINDS[obj.kind], np.concatenate([T[:3, :3].flatten(order="F"), T[:3, 3],
                                                    size])


def _clamp01(x: Any) -> Any:
    return ca.fmin(ca.fmax(x, 0.0), 1.0)


def _segment_distance(p1: Any, q1: Any, p2: Any, q2: Any) -> Any:
    """Distance between the segments ``[p1, q1]`` and ``[p2, q2]`` (exact; lengths > 0).

    The closest points by the clamped closed form of the two-segment problem (Ericson,
    *Real-Time Collision Detection*, 5.1.9): the parameter ``s`` of the lines' closest points
    clamped to [0, 1], ``t`` from it, and ``s`` recomputed when ``t`` is clamped.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = ca.dot(d1, d1), ca.dot(d2, d2), ca.dot(d2, r)
    c, b = ca.dot(d1, r), ca.dot(d1, d2)
    den = a * e - b * b
    s0 = ca.if_else(den > 1e-12 * a * e, _clamp01((b * f - c * e) / den), 0.0)
    t0 = (b * s0 + f) / e
    s = ca.if_else(t0 < 0, _clamp01(-c / a), ca.if_else(t0 > 1, _clamp01((b - c) / a), s0))
    t = _clamp01(t0)
    return ca.norm_2(p1 + s * d1 - p2 - t * d2)


def _point_segment_distance(x: Any, p: Any, q: Any) -> Any:
    """Distance from the point ``x`` to the segment ``[p, q]`` (length > 0)."""
    d = q - p
    t = _clamp01(ca.dot(x - p, d) / ca.dot(d, d))
    return ca.norm_2(x - p - t * d)


def _box_sdf(x: Any, h: Any) -> tuple[Any, Any]:
    """The signed distance of ``x`` (box frame) to the box of half sizes ``h``, and its gradient.

    Inside the box the gradient is a sub-gradient (along the axis of the nearest face).
    """
    ax = ca.fabs(x)
    d = ax - h
    o = ca.fmax(d, 0.0)
    out = ca.sqrt(ca.dot(o, o) + 1e-30)
    m = ca.fmax(ca.fmax(d[0], d[1]), d[2])
    sgn = ca.sign(x) + (x == 0)
    g_out = sgn * o / out
    g_in = sgn * ca.vertcat(d[0] >= m, ca.if_else(d[0] >= m, 0, d[1] >= m),
                            ca.if_else(ca.fmax(d[0], d[1]) >= m, 0, 1))
    outside = m > 0
    return (ca.if_else(outside, out, m), ca.if_else(outside, g_out, g_in))


def _capsule_obstacle(kind: str, a: Any, b: Any, r: Any, p: Any) -> Any:
    """Lower bound of the distance from the capsule ``[a, b]``, radius ``r``, to an obstacle.

    Planes, spheres and capsules exactly; a box by the two tangent lines of the (convex)
    distance along the segment at its ends, whose lower envelope bounds its minimum.
    """
    R = ca.reshape(p[0:9], 3, 3)
    t, s = p[9:12], p[12:15]
    xa, xb = ca.mtimes(R.T, a - t), ca.mtimes(R.T, b - t)  # in the obstacle's frame
    if kind == "plane":
        return ca.fmin(xa[2], xb[2]) - r
    if kind == "sphere":
        return _point_segment_distance(ca.DM.zeros(3), xa, xb) - s[0] - r
    if kind == "capsule":
        e = ca.vertcat(0, 0, s[1])
        return _segment_distance(xa, xb, -e - ca.vertcat(0, 0, 1e-9), e) - s[0] - r
    # the segment in BOX_PIECES pieces: on each, the lower envelope of the tangent lines at
    # its ends (the distance to a convex set is convex), the smallest of them
    pts = [xa + (k / BOX_PIECES) * (xb - xa) for k in range(BOX_PIECES + 1)]
    fg = [_box_sdf(x, s) for x in pts]
    d = (xb - xa) / BOX_PIECES
    lows = []
    for (fa, ga), (fb, gb) in itertools.pairwise(fg):
        sa, sb = ca.dot(ga, d), ca.dot(gb, d)  # slopes along the piece (t in [0, 1])
        ts = (fb - sb - fa) / (sa - sb + 1e-30)
        lows.append(ca.if_else(sa >= 0, fa, ca.if_else(sb <= 0, fb, fa + sa * _clamp01(ts))))
    return ca.mmin(ca.vertcat(*lows)) - r


#: The sign patterns of the pieces of a segment's squared distance to a box (per axis: below
#: the slab, inside it, above it; not all inside): :func:`_segment_box`'s candidates.
_BOX_PATTERNS = [s for s in itertools.product((-1, 0, 1), repeat=3) if any(s)]


def _mn(x: Any, y: Any) -> Any:
    """``min(x, y)`` as a select (inline in the generated C, where ``fmin`` is a call)."""
    return ca.if_else(x < y, x, y)


def _mx(x: Any, y: Any) -> Any:
    """``max(x, y)`` as a select."""
    return ca.if_else(x > y, x, y)


def _clip01(x: Any) -> Any:
    return _mn(_mx(x, 0.0), 1.0)


def _sign1(x: Any) -> Any:
    """The sign of ``x``, +1 at 0."""
    return ca.sign(x) + (x == 0)


def _segment_box(xa: Any, xb: Any, h: Any) -> tuple[Any, Any, Any]:
    """The exact signed distance of the segment ``[xa, xb]`` to the box ``|x_i| <= h_i``.

    In the box's frame. Returns ``(sd, t, m)``: the distance (negative: minus the penetration
    depth, the shortest translation that separates them), the parameter ``t`` in [0, 1] of the
    segment's witness point ``xa + t (xb - xa)`` and the unit direction ``m`` moving it away
    from the box (so ``d sd / d xa = (1 - t) m``, ``d sd / d xb = t m``).

    Apart: the squared distance along the segment is convex and continuously differentiable,
    a quadratic on each piece where the same axes lie outside the slab on the same sides;
    its minimum is an end or the stationary point of the quadratic of the piece it lies in,
    so the smallest of the true distance at both ends and at the clamped stationary points of
    all 26 such quadratics is the minimum (each candidate is evaluated exactly; a wrong
    piece's point only gives a larger value). Intersecting: the depth is the distance of
    the origin to the boundary of the box swept by the reversed segment, a zonotope whose
    facets are normal to the box's axes and to ``u x e_i``; the smallest support value over
    those 12 normals (separating axis theorem: positive for every one exactly when they
    intersect).
    """
    u = xb - xa
    # ---- apart: the candidates' parameters, the true squared distance at each
    c = {(i, s): (xa[i] - s * h[i]) * u[i] for i in range(3) for s in (-1, 1)}
    q = [u[i] * u[i] for i in range(3)]
    best_f: Any = ca.SX(np.inf)
    best_t: Any = ca.SX(0.0)
    cands: list[Any] = [ca.SX(0.0), ca.SX(1.0)]
    for pat in _BOX_PATTERNS:
        num = sum(c[(i, s)] for i, s in enumerate(pat) if s)
        den = sum(q[i] for i, s in enumerate(pat) if s)
        cands.append(_clip01(-num / _mx(den, 1e-300)))
    for tc in cands:
        x = xa + tc * u
        o = _mx(ca.fabs(x) - h, 0.0)
        f = ca.dot(o, o)
        better = f < best_f
        best_t = ca.if_else(better, tc, best_t)
        best_f = _mn(f, best_f)
    x = xa + best_t * u
    ax = ca.fabs(x)
    o = _mx(ax - h, 0.0)
    dist = ca.sqrt(ca.dot(o, o) + 1e-30)
    m_out = _sign1(x) * o / dist
    # ---- intersecting: the support values of the swept box over its facets' normals
    lo, hi = _mn(xa, xb), _mx(xa, xb)
    # where the segment lies in each slab (a face's witness lies in the others': the deepest
    # end, moved into them when the segment runs along the face)
    slab = []
    for j in range(3):
        flat = ca.fabs(u[j]) < 1e-300
        uj = ca.if_else(flat, 1.0, u[j])
        t1, t2 = (-h[j] - xa[j]) / uj, (h[j] - xa[j]) / uj
        slab.append((ca.if_else(flat, -1e300, _mn(t1, t2)), ca.if_else(flat, 1e300, _mx(t1, t2))))
    depth: Any = ca.SX(np.inf)
    t_in: Any = ca.SX(0.0)
    m_in: Any = ca.SX.zeros(3)
    for i in range(3):
        e = ca.DM.zeros(3)
        e[i] = 1.0
        j, k = (i + 1) % 3, (i + 2) % 3
        t_lo = _mx(_mx(slab[j][0], slab[k][0]), 0.0)
        t_hi = _mn(_mn(slab[j][1], slab[k][1]), 1.0)
        for sg, val, te in ((1.0, h[i] - lo[i], ca.if_else(xa[i] <= xb[i], 0.0, 1.0)),
                            (-1.0, h[i] + hi[i], ca.if_else(xa[i] >= xb[i], 0.0, 1.0))):
            tv = _mn(_mx(te, t_lo), t_hi)
            better = val < depth
            t_in = ca.if_else(better, tv, t_in)
            m_in = ca.if_else(better, sg * e, m_in)
            depth = _mn(val, depth)
    uu = q[0] + q[1] + q[2]
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        cc = q[j] + q[k]  # |u x e_i|^2
        ok = cc > 1e-24 * uu
        n = ca.sqrt(_mx(cc, 1e-300))
        m = ca.SX.zeros(3)  # u x e_i / |u x e_i|
        m[j], m[k] = u[k] / n, -u[j] / n
        w = ca.dot(m, xa)
        mm = _sign1(w) * m  # the side the segment leaves by
        val = ca.if_else(ok, ca.fabs(m[j]) * h[j] + ca.fabs(m[k]) * h[k] - ca.fabs(w), 1e300)
        # its witness: where the segment's line passes the box's edge along e_i on that side
        v0 = ca.SX.zeros(3)
        v0[j], v0[k] = _sign1(mm[j]) * h[j], _sign1(mm[k]) * h[k]
        w0 = xa - v0
        tv = _clip01(-(u[j] * w0[j] + u[k] * w0[k]) / _mx(cc, 1e-300))
        better = val < depth
        t_in = ca.if_else(better, tv, t_in)
        m_in = ca.if_else(better, mm, m_in)
        depth = _mn(val, depth)
    inside = depth > 0
    return (ca.if_else(inside, -depth, dist), ca.if_else(inside, t_in, best_t),
            ca.if_else(inside, m_in, m_out))


def _ball_obstacle(kind: str, x: Any, r: Any, p: Any) -> Any:
    """Lower bound of the distance from the ball ``(x, r)`` to an obstacle.

    Planes, spheres and capsules exactly, a box by its signed distance (the obstacle kinds
    of the screen: a cylinder as its capsule, a mesh as its bounding ball).
    """
    R = ca.reshape(p[0:9], 3, 3)
    t, s = p[9:12], p[12:15]
    xl = ca.mtimes(R.T, x - t)
    if kind == "plane":
        return xl[2] - r
    if kind == "sphere":
        return ca.norm_2(xl) - s[0] - r
    if kind == "capsule":
        e = ca.vertcat(0, 0, s[1])
        return _point_segment_distance(xl, -e - ca.vertcat(0, 0, 1e-9), e) - s[0] - r
    return _box_sdf(xl, s)[0] - r


_HELPERS: dict[str, ca.Function] = {}


def _bound_expr(kind: str) -> tuple[list, Any, list]:
    """The bound ``kind`` in fresh symbols: ``(inputs, value, segments' ends)``."""
    a, b = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    c, d = ca.SX.sym("c", 3), ca.SX.sym("d", 3)
    r = ca.SX.sym("r")
    p = ca.SX.sym("p", OBSTACLE_SIZE)
    if kind == "segments":
        return [a, b, c, d, r], _segment_distance(a, b, c, d) - r, [a, b, c, d]
    if kind == "ball_segment":
        return [a, c, d, r], _point_segment_distance(a, c, d) - r, [a, c, d]
    if kind.startswith("ball_"):
        return [a, r, p], _ball_obstacle(kind[5:], a, r, p), [a]
    return [a, b, r, p], _capsule_obstacle(kind[8:], a, b, r, p), [a, b]


def _helper(kind: str) -> ca.Function:
    """One small function per bound, called (never inlined) from the screens.

    The screens' code then holds one copy of each formula and a call per pair, not the
    formula inlined per pair: a few kB instead of tens of kB of straight-line code, which
    keeps the step's one compiled call in the instruction cache.
    """
    f = _HELPERS.get(kind)
    if f is None:
        ins, out, _ = _bound_expr(kind)
        f = _HELPERS[kind] = ca.Function(f"optik_bound_{kind}", ins, [out],
                                         {"never_inline": True, "cse": True})
    return f


def _capsule_box(a: Any, b: Any, r: Any, p: Any) -> tuple[Any, Any, Any, Any]:
    """The exact signed distance of the capsule ``[a, b]``, radius ``r``, to the box ``p``.

    World frame (``p``: the box's 15 numbers, :func:`obstacle_parameters`). Returns
    ``(d, t, n, x)``: the distance (negative: minus the penetration depth, as coal's), the
    parameter of the segment's witness point ``x = a + t (b - a)`` and the unit normal ``n``
    from the capsule toward the box (``d d / d a = -(1 - t) n``, ``d d / d b = -t n``); the
    capsule's witness point is ``x + r n``, the box's ``x + (d + r) n``.
    """
    R = ca.reshape(p[0:9], 3, 3)
    t, s = p[9:12], p[12:15]
    xa, xb = ca.mtimes(R.T, a - t), ca.mtimes(R.T, b - t)
    sd, tt, m = _segment_box(xa, xb, s)
    return sd - r, tt, -ca.mtimes(R, m), a + tt * (b - a)


def capsule_box_distance(a: ArrayLike, b: ArrayLike, radius: float, box: Box
                         ) -> tuple[float, FArr, FArr, FArr]:
    """The exact signed distance of a capsule to a box, its witness points and normal.

    The formulas of the compiled rows of a link's capsule against a box
    (:meth:`Proximity.capsule_rows`), evaluated once (a reference: slow).

    Args:
        a: (3,) one end of the capsule's segment [m].
        b: (3,) the other end [m].
        radius: The capsule's radius [m].
        box: The :class:`~optik.geometry.Box` (its pose and size).

    Returns:
        ``(distance [m], point on the capsule (3,), point on the box (3,), normal (3,))``, as
        coal reports them: negative distance = penetration depth, the normal from the capsule
        toward the box, ``point_box - point_capsule = distance * normal``.
    """
    f = _HELPERS.get("capsule_box_distance")
    if f is None:
        sa, sb = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
        sr, sp = ca.SX.sym("r"), ca.SX.sym("p", OBSTACLE_SIZE)
        d, _, n, x = _capsule_box(sa, sb, sr, sp)
        f = _HELPERS["capsule_box_distance"] = ca.Function(
            "optik_capsule_box_distance", [sa, sb, sr, sp], [d, x + sr * n, x + (d + sr) * n, n])
    out = f(np.asarray(a, float), np.asarray(b, float), float(radius),
            obstacle_parameters(box)[1])
    return (float(out[0]), np.array(out[1]).reshape(3), np.array(out[2]).reshape(3),
            np.array(out[3]).reshape(3))


def _gradient_helper(kind: str) -> ca.Function:
    """:func:`_helper` with the bound's gradient in its segments' ends: ``(value, g)``.

    ``g`` (12,) is ``d value / d[a; b; c; d]`` of two segments, (6,) ``d / d[a; b]`` against
    an obstacle (reverse mode inside the helper: one call per pair gives its row's data).
    ``"capsule_box_exact"``: the exact distance of a capsule to a box (:func:`_capsule_box`)
    and its gradient at the witness point.
    """
    key = "grad_" + kind
    f = _HELPERS.get(key)
    if f is None and kind == "capsule_box_exact":
        ins = [ca.SX.sym("a", 3), ca.SX.sym("b", 3), ca.SX.sym("r"),
               ca.SX.sym("p", OBSTACLE_SIZE)]
        d, tt, n, _ = _capsule_box(*ins)
        f = _HELPERS[key] = ca.Function(f"optik_bound_grad_{kind}", ins,
                                        [d, ca.vertcat(-(1 - tt) * n, -tt * n)],
                                        {"never_inline": True, "cse": True})
    if f is None:
        ins, out, ends = _bound_expr(kind)
        g = ca.gradient(out, ca.vertcat(*ends))
        f = _HELPERS[key] = ca.Function(f"optik_bound_grad_{kind}", ins, [out, g],
                                        {"never_inline": True, "cse": True})
    return f


def _wrench(g: Any, arms: list[Any]) -> Any:
    """(24,) the wrenches ``[g_e; (e - o) x g_e]`` of a bound's gradient in four ends.

    ``arms``: per end its arm ``e - o`` (None: an obstacle's end, zero); ``g[3 k: 3 k + 3]``
    is the gradient in end ``k``.
    """
    w = []
    for k, arm in enumerate(arms):
        if arm is None:
            w.append(ca.SX.zeros(6, 1))
            continue
        gs = g[3 * k:3 * k + 3]
        w.append(ca.vertcat(gs, ca.cross(arm, gs)))
    return ca.vertcat(*w)


def _row_switch(what: str) -> ca.Function:
    """The row of a capsule or an end ball against an obstacle whose kind is an input.

    ``what="capsule"``: ``(kind, a, b, o_a, o_b, r, p)``; ``"ball"``: ``(kind, e, o_e, r,
    p)``; ``kind`` of :data:`KIND_CODES`. Returns ``(v, w (24,))``, the bound and its ends'
    wrenches (:meth:`Proximity.capsule_rows_function`); another kind (an unused slot):
    zeros. A switch: only the kind's formula is evaluated.
    """
    key = "row_switch_" + what
    f = _HELPERS.get(key)
    if f is None:
        a, b, oa, ob = (ca.SX.sym(x, 3) for x in ("a", "b", "oa", "ob"))
        r, p = ca.SX.sym("r"), ca.SX.sym("p", OBSTACLE_SIZE)
        ins = [a, b, oa, ob, r, p] if what == "capsule" else [a, oa, r, p]
        cases = []
        for kind in KIND_CODES:
            if what == "capsule":
                name = "capsule_box_exact" if kind == "box" else "capsule_" + kind
                v, g = _gradient_helper(name)(a, b, r, p)
                w = _wrench(g, [a - oa, b - ob, None, None])
            else:
                v, g = _gradient_helper("ball_" + kind)(a, r, p)
                w = _wrench(g, [a - oa, None, None, None])
            cases.append(ca.Function(f"optik_row_{what}_{kind}", ins, [v, w]))
        none = ca.Function(f"optik_row_{what}_none", ins, [ca.SX(0.0), ca.SX.zeros(24, 1)])
        f = _HELPERS[key] = ca.Function.conditional(f"optik_row_{what}", cases, none)
    return f


def _enclosing_capsule(centres: FArr, radii: FArr) -> tuple[FArr, FArr, float]:
    """A capsule ``(a, b, r)`` containing the balls ``(centres[i], radii[i])``.

    The segment runs along the principal axis of the centres between the extreme ones (at
    least 1 um long); the radius is the farthest reach of a ball from it.
    """
    m = centres.mean(axis=0)
    if len(radii) > 1:
        _, _, vt = np.linalg.svd(centres - m)
        u = vt[0]
    else:
        u = np.array([0.0, 0.0, 1.0])
    s = (centres - m) @ u
    lo, hi = float(s.min()), float(s.max())
    if hi - lo < 1e-6:
        lo, hi = lo - 5e-7, hi + 5e-7
    a, b = m + lo * u, m + hi * u
    d = b - a
    t = np.clip((centres - a) @ d / (d @ d), 0.0, 1.0)
    r = float(np.max(np.linalg.norm(centres - (a + t[:, None] * d), axis=1) + radii))
    return a, b, r


def _point_segment(x: FArr, a: FArr, b: FArr) -> float:
    d = b - a
    dd = float(d @ d)
    t = float(np.clip((x - a) @ d / dd, 0.0, 1.0)) if dd > 0 else 0.0
    return float(np.linalg.norm(x - a - t * d))


def _contains(big: tuple[FArr, FArr, float], small: tuple[FArr, FArr, float]) -> bool:
    """Whether the capsule ``small`` lies in ``big``.

    Both ends of its segment within ``r_big - r_small`` of the other segment: the distance to
    a segment is convex, so the whole segment is.
    """
    a, b, r = big
    room = r - small[2] + 1e-12
    return room >= 0 and all(_point_segment(x, a, b) <= room for x in small[:2])


def _link_capsules(link: Any, centres: FArr, radii: FArr, geometry: str
                   ) -> list[tuple[FArr, FArr, float]]:
    """Capsules (model frame) that together contain what a link's distances are measured on.

    On the shapes as given (``geometry`` ``"exact"`` or ``"capsules"``), for a link of
    spheres, capsules and cylinders: each shape's own
    capsule (a sphere's is a point, a cylinder's has its axis and radius, hence contains
    it), those inside another dropped -- exact for the usual cylinder-with-two-end-spheres
    links, where one capsule enclosing everything would add centimetres. Otherwise (a box, a
    mesh, or the covering balls themselves) one capsule enclosing the covering balls
    (:func:`_enclosing_capsule`). Every segment is at least 1 um long (padding one only
    grows it).
    """
    caps: list[tuple[FArr, FArr, float]] = []
    if geometry != "spheres" and all(isinstance(s, Sphere | Capsule | Cylinder)
                                   for s in link.shapes):
        for s in link.shapes:
            T = link.offset @ s._pose
            c = T[:3, 3]
            h = np.zeros(3) if isinstance(s, Sphere) else 0.5 * s.length * T[:3, 2]
            caps.append((c - h, c + h, float(s.radius)))
    else:
        caps.append(_enclosing_capsule(centres, radii))
    kept: list[tuple[FArr, FArr, float]] = []
    for cap in caps:
        if any(_contains(k, cap) for k in kept):
            continue
        kept = [k for k in kept if not _contains(cap, k)] + [cap]
    out = []
    for a, b, r in kept:
        if np.linalg.norm(b - a) < 1e-6:
            pad = np.array([0.0, 0.0, 5e-7])
            a, b = a - pad, b + pad
        out.append((a, b, r))
    return out


def _capsules_exact(shapes: list[tuple[FArr, Shape]]) -> bool:
    """Whether a link's capsules (:func:`_link_capsules`) are its shapes, within :data:`CAPPED`.

    Balls and capsules are their own capsules; a cylinder's capsule (its hemispherical caps)
    is inside the link when a ball of the cylinder's radius sits on each end (the usual
    cylinder-and-two-balls links of URDFs): within :data:`CAPPED` of the radius and of the
    end, the capsule then exceeds the link by less than about twice that.
    """
    balls = [(T[:3, 3], s.radius) for T, s in shapes if isinstance(s, Sphere)]
    for T, s in shapes:
        if isinstance(s, Sphere | Capsule):
            continue
        if not isinstance(s, Cylinder):
            return False
        h = 0.5 * s.length * T[:3, 2]
        for e in (T[:3, 3] - h, T[:3, 3] + h):
            if not any(abs(r - s.radius) <= CAPPED and np.linalg.norm(c - e) <= CAPPED
                       for c, r in balls):
                return False
    return True


@dataclass(eq=False)
class NearPairs:
    """The shape pairs closer than the influence distance at one configuration.

    Attributes:
        item: (k,) index of each shape pair in :attr:`Proximity.items`.
        pair: (k,) the body pair it belongs to (index into :attr:`Proximity.pairs`).
        distance: (k,) signed distances [m] (coal's; negative: penetration depth).
        point_a: (k, 3) witness points on the robot shape, base frame [m].
        point_b: (k, 3) witness points on the other shape (a link or an obstacle) [m].
        normal: (k, 3) unit normals from the first shape to the second (coal's).
        screened: Pairs the screen let through.
        computed: Shape pairs whose distance coal computed.
    """

    item: IArr
    pair: IArr
    distance: FArr
    point_a: FArr
    point_b: FArr
    normal: FArr
    screened: int = 0
    computed: int = 0

    def __len__(self) -> int:
        return int(self.item.shape[0])


class Proximity:
    """The checked pairs of a robot (and a scene), watched step by step (see the module).

    Args:
        robot: A robot with collision geometry (:attr:`optik.Robot.collision`).
        scene: Obstacles (a :class:`~optik.collision.Scene`), or None.
        self_collision: Watch the self pairs too.
        geometry: ``"exact"`` (the shapes as given) or ``"spheres"`` (their covering balls).

    Attributes:
        pairs: The body pairs, named as in :class:`~optik.collision.DistanceResult` (self
            pairs first, then each link against each object).
        is_self: (n,) whether each pair is a self pair.
        items: (m, 2) the shape pairs: robot shape, and the other robot shape or ``-1 - o``
            for scene object ``o``; grouped by body pair.
        item_pair: (m,) the body pair of each shape pair.
        frames: The model frames the collision links move with (rows of the Jacobians).
        capsule_exact: (n,) the body pairs whose capsule bounds (:meth:`capsule_rows`) are
            their exact distances (``geometry="exact"``; see :meth:`_set_exact_pairs`).

    Raises:
        NoCollisionGeometryError: The robot has no collision shapes.
        GeometryError: A scene object allows a link the robot does not have; an unknown
            ``geometry``.
    """

    def __init__(self, robot: Robot, scene: Scene | None, *, self_collision: bool = True,
                 geometry: str = "exact") -> None:
        rc = robot.collision
        rc._require()
        if geometry not in GEOMETRIES:
            raise GeometryError("geometry", f"unknown geometry {geometry!r}",
                                valid=GEOMETRIES)
        self.robot = robot
        self.geometry = geometry
        self.self_collision = bool(self_collision)
        links = list(rc)
        self.links = tuple(g.link for g in links)
        frames: list[str] = []
        for g in links:
            if g.frame not in frames:
                frames.append(g.frame)
        self.frames = tuple(frames)
        # the robot's shapes (or balls), each in its model frame
        sm = rc.spheres()
        shape_frame, shape_link, shape_T, shapes = [], [], [], []
        for li, g in enumerate(links):
            if geometry != "spheres":
                own = [(g.offset @ s._pose, s) for s in g.shapes]
            else:
                m = sm.link_index == li
                own = []
                for c, r in zip(sm.centers[m], sm.radii[m], strict=True):
                    T = np.eye(4)
                    T[:3, 3] = g.offset[:3, :3] @ c + g.offset[:3, 3]
                    own.append((T, Sphere(float(r))))
            for T, s in own:
                shape_frame.append(frames.index(g.frame))
                shape_link.append(li)
                shape_T.append(T)
                shapes.append(s)
        self._shapes = shapes
        self._geoms = [s.coal_geometry() for s in shapes]
        import coal

        self._pool = [coal.Transform3s() for _ in shapes]
        self._req, self._res = coal.DistanceRequest(), coal.DistanceResult()
        self._fns: dict[int, Any] = {}  # item -> coal.ComputeDistance (_functor)
        self._frame_cols: IArr | None = None  # rates()' index tables, built on first use
        self._item_frames: tuple[IArr, IArr]
        self._origins: FArr
        # witness points on curved surfaces are only as good as sqrt(2 R tol): 1e-9 m keeps
        # them within ~1e-5 m (the rows' Jacobians depend on them), at no measurable cost
        self._req.gjk_tolerance = 1e-9
        self.shape_frame = np.array(shape_frame, dtype=np.int64)
        self.shape_link = np.array(shape_link, dtype=np.int64)
        self._shape_T = np.array(shape_T).reshape(-1, 4, 4)
        bc, br = [], []
        for s in shapes:
            c, r = s._bound()
            bc.append(c)
            br.append(r)
        # bounding ball of each shape, in its model frame
        self._ball_local = np.array(bc).reshape(-1, 3)  # in each shape's own frame
        self._ball_r = np.array(br)
        # the capsules of each link (together containing what its distances are measured
        # on), model frame: see _link_capsules
        self._link_caps: list[list[tuple[FArr, FArr, float]]] = []
        for li, g in enumerate(links):
            m = sm.link_index == li
            c = sm.centers[m] @ g.offset[:3, :3].T + g.offset[:3, 3]
            self._link_caps.append(_link_capsules(g, c, sm.radii[m], geometry))
        # the links their capsules measure exactly (each cylinder capped by balls of its radius)
        self._link_exact = [geometry == "exact" and _capsules_exact(
            [(g.offset @ s._pose, s) for s in g.shapes]) for g in links]
        # the pairs
        index = {n: i for i, n in enumerate(self.links)}
        by_link: dict[int, list[int]] = {}
        for k, li in enumerate(shape_link):
            by_link.setdefault(li, []).append(k)
        pairs: list[tuple[str, str]] = []
        is_self: list[bool] = []
        body: list[tuple[int, int]] = []  # link a, link b or -1 - object
        items: list[tuple[int, int]] = []
        item_pair: list[int] = []
        if self.self_collision:
            for a, b in rc.pairs:
                ia, ib = index[a], index[b]
                for sa in by_link[ia]:
                    for sb in by_link[ib]:
                        items.append((sa, sb))
                        item_pair.append(len(pairs))
                pairs.append((a, b))
                is_self.append(True)
                body.append((ia, ib))
        kinds: list[str] = []
        allows: list[tuple[str, ...]] = []
        if scene is not None:
            if not isinstance(scene, Scene):
                scene = Scene(scene)
            for oi, obj in enumerate(scene):
                for n in obj.allow:
                    rc._check_link(n, f"Scene object {obj.name!r} allow")
                kinds.append(obstacle_parameters(obj)[0])
                allows.append(tuple(sorted(obj.allow)))
                for li, link in enumerate(self.links):
                    if link in obj.allow:
                        continue
                    for sa in by_link[li]:
                        items.append((sa, -1 - oi))
                        item_pair.append(len(pairs))
                    pairs.append((link, obj.name or ""))
                    is_self.append(False)
                    body.append((li, -1 - oi))
        self.pairs = tuple(pairs)
        self.is_self = np.array(is_self, dtype=bool)
        self._body = np.array(body, dtype=np.int64).reshape(-1, 2)
        self.items = np.array(items, dtype=np.int64).reshape(-1, 2)
        self.item_pair = np.array(item_pair, dtype=np.int64)
        starts = np.searchsorted(self.item_pair, np.arange(len(pairs) + 1))
        self._ranges = [(int(starts[i]), int(starts[i + 1])) for i in range(len(pairs))]
        # per body pair, its shape pairs (item, shape a, shape b or -1 - object): near()'s
        # work list, plain Python
        self._work = [[(i, int(self.items[i, 0]), int(self.items[i, 1])) for i in range(*r)]
                      for r in self._ranges]
        self.kinds = tuple(kinds)
        self._structure = (robot.name, self.links, self.self_collision, geometry,
                           tuple(zip(kinds, allows, strict=True)))
        #: the obstacle slots of the compiled functions (:data:`SLOTS` or the next power of
        #: two above the scene's objects)
        self.slots = max(SLOTS, 1 << max(0, len(kinds) - 1).bit_length())
        self._n_self = int(np.count_nonzero(self.is_self))
        self._cap_out: IArr | None = None
        self.scene = scene
        self._set_exact_pairs()
        self._kin: CompiledFunction | None = None
        self._detail: CompiledFunction | None = None
        self._poses: CompiledFunction | None = None
        self._screen_fn: CompiledFunction | None = None
        self._cap_fn: CompiledFunction | None = None
        self._cap_pairs: tuple[IArr, IArr, IArr] | None = None
        self._param_cache: tuple[Any, FArr] | None = None
        self._scene_cache: tuple[Any, list, FArr, FArr, FArr, NDArray[np.bool_]] | None = None

    def __len__(self) -> int:
        return len(self.pairs)

    def __repr__(self) -> str:
        return (f"Proximity({len(self.pairs)} pairs, {len(self.items)} shape pairs, "
                f"geometry={self.geometry!r})")

    @property
    def structure(self) -> tuple:
        """What shapes the screen (robot, links, self pairs, obstacle kinds and allows)."""
        return self._structure

    @property
    def compiled_structure(self) -> tuple:
        """What the compiled capsule rows and the C step's collision data depend on.

        The robot, its links, the self pairs, the geometry and the obstacle :attr:`slots`:
        the obstacles' kinds, sizes, poses, names and allowed links are runtime data
        (:meth:`screen_parameters`), so every scene of at most :attr:`slots` objects shares
        the compiled functions.
        """
        return (self.robot.name, self.links, self.self_collision, self.geometry, self.slots)

    def same_structure(self, scene: Scene | None) -> bool:
        """Whether ``scene`` has the kinds and allowed links of this one (same pairs)."""
        mine = self.scene
        if (scene is None) != (mine is None):
            return False
        if scene is None or mine is None:
            return True
        if len(scene) != len(mine):
            return False
        return all(obstacle_parameters(a)[0] == obstacle_parameters(b)[0]
                   and sorted(a.allow) == sorted(b.allow) and a.name == b.name
                   for a, b in zip(scene, mine, strict=True))

    def rebind(self, scene: Scene | None) -> None:
        """Watch ``scene`` instead (of the same structure: :meth:`same_structure`)."""
        if scene is not None and not isinstance(scene, Scene):
            scene = Scene(scene)
        if not self.same_structure(scene):
            raise GeometryError("scene", "has other kinds of objects, names or allowed links "
                                "than the scene this was built for: build a new one")
        self.scene = scene
        self._scene_cache = None
        self._set_exact_pairs()

    def _set_exact_pairs(self) -> None:
        """:attr:`capsule_exact`: the body pairs whose capsule bounds are their exact distances.

        Both links measured exactly by their capsules (:func:`_capsules_exact`), or such a
        link against a plane, a ball, a capsule or a box (the rows' exact capsule-box
        distance, :func:`_segment_box`; the bound to a cylinder or a mesh is a lower bound
        only).
        """
        objs = list(self.scene) if self.scene is not None else []
        ok = [isinstance(o, Plane | Sphere | Capsule | Box) for o in objs]
        ex = self._link_exact
        self.capsule_exact = np.array([ex[a] and (ex[b] if b >= 0 else ok[-1 - b])
                                       for a, b in self._body.tolist()], dtype=bool)

    # ------------------------------------------------------------------ the screen
    @property
    def parameter_size(self) -> int:
        """The length of :meth:`screen_parameters` (fixed by :attr:`compiled_structure`)."""
        K, nl = self.slots, len(self.links)
        return (OBSTACLE_SIZE * K + _HEAD + K + 2 * nl * K + self._n_self + nl * K
                + 6 * self._capsule_capacity())

    def screen_parameters(self) -> FArr:
        """(:attr:`parameter_size`,) the obstacles' data, the input of the compiled functions.

        Per slot (:attr:`slots`; the scene's objects first, the others zero) its 15 numbers
        (:func:`obstacle_parameters`: pose and size), then the table of the scene's structure
        that the compiled C step reads (``cstep_screen.c``): a stamp (a hash of the table),
        the numbers of objects, obstacle pairs and capsule pairs, whether some pair's capsule
        bound is not its exact distance; per slot its kind (:data:`KIND_CODES`, -1 unused);
        the obstacle pairs (link, object); per body pair whether its capsule bounds are taken
        as its distance; per capsule pair (:meth:`capsule_pairs`) its body pair, its four
        ends and its row in :meth:`capsule_rows_function`. Computed once per scene (scenes
        do not change; a new one is rebound).
        """
        got = self._param_cache
        if got is None or got[0] is not self.scene:
            got = self._param_cache = (self.scene, self._parameters())
        return got[1]

    def _parameters(self) -> FArr:
        import hashlib

        K, nl, ns = self.slots, len(self.links), self._n_self
        slots = np.zeros((K, OBSTACLE_SIZE))
        for o, obj in enumerate(self.scene if self.scene is not None else []):
            slots[o] = obstacle_parameters(obj)[1]
        kinds = np.full(K, -1.0)
        kinds[:len(self.kinds)] = [KIND_CODES[k] for k in self.kinds]
        pairs = np.zeros((nl * K, 2))
        obs = self._body[ns:]
        pairs[:len(obs)] = np.column_stack([obs[:, 0], -1 - obs[:, 1]]) if len(obs) else 0.0
        take = np.zeros(ns + nl * K)
        if self.geometry == "capsules":
            take[:len(self._body)] = 1.0
        else:
            take[:len(self._body)] = self.capsule_exact
        pair, ends, _ = self.capsule_pairs()
        cp = np.zeros((self._capsule_capacity(), 6))
        cp[:len(pair), 0] = pair
        cp[:len(pair), 1:5] = ends
        cp[:len(pair), 5] = self.capsule_outputs()
        mixed = float(not take[:len(self._body)].all())
        table = np.concatenate([[len(self.kinds), len(obs), len(pair), mixed], kinds,
                                pairs.reshape(-1), take, cp.reshape(-1)])
        # (the stamp: the C step's certificates start afresh when it changes)
        stamp = float(int(hashlib.sha256(table.tobytes()).hexdigest()[:13], 16))
        return np.concatenate([slots.reshape(-1), [stamp], table])

    def screen(self, p: ca.SX) -> ca.SX:
        """(n_pairs, 1) lower bounds of every pair's distance [m], in ``robot.q_sym`` and ``p``.

        Each link covered by capsules (:func:`_link_capsules`); a self pair's bound is the
        exact distance of the two links' nearest capsules, a scene pair's that of the nearest
        capsule to the obstacle (:func:`_capsule_obstacle`).

        Args:
            p: (:attr:`parameter_size`, 1) symbol of :meth:`screen_parameters` (the screen
                reads the first 15 n_objects).
        """
        robot = self.robot
        caps = []  # per link: (end 0, end 1, radius) of each capsule, base frame
        for li, link in enumerate(self.links):
            g = robot.collision[link]
            T = robot.fk_expr(g.frame)
            caps.append([(T[:3, 3] + ca.mtimes(T[:3, :3], ca.DM(e0)),
                          T[:3, 3] + ca.mtimes(T[:3, :3], ca.DM(e1)), r)
                         for e0, e1, r in self._link_caps[li]])
        rows = []
        seg = _helper("segments")
        for (ia, ib) in self._body.tolist():
            if ib >= 0:
                b = [seg(a0, a1, b0, b1, ra + rb) for a0, a1, ra in caps[ia]
                     for b0, b1, rb in caps[ib]]
            else:
                o = -1 - ib
                f = _helper("capsule_" + self.kinds[o])
                po = p[OBSTACLE_SIZE * o: OBSTACLE_SIZE * (o + 1)]
                b = [f(a0, a1, ra, po) for a0, a1, ra in caps[ia]]
            rows.append(b[0] if len(b) == 1 else ca.mmin(ca.vertcat(*b)))
        return ca.vertcat(*rows) if rows else ca.SX.zeros(0, 1)

    def _kinematics_expr(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        robot = self.robot
        O = ca.vertcat(*[robot.fk_expr(f)[:3, 3].T for f in self.frames])
        R = ca.vertcat(*[robot.fk_expr(f)[:3, :3] for f in self.frames])
        J = ca.vertcat(*[robot.jacobian_expr(f, "world") for f in self.frames])
        return O, R, J

    def _shapes_expr(self) -> ca.SX:
        """(3 n_shapes, 4) ``[R | t]`` of every robot shape in the base frame."""
        robot = self.robot
        Ts = [robot.fk_expr(f) for f in self.frames]
        return ca.vertcat(*[ca.mtimes(Ts[f], ca.DM(T))[:3, :] for f, T in
                            zip(self.shape_frame.tolist(), self._shape_T, strict=True)])

    def kinematics(self) -> CompiledFunction:
        """The compiled ``q -> (O, R, J)`` of the collision frames (one call).

        ``O`` (n_frames, 3) the origins, ``R`` (3 n_frames, 3) the rotations stacked, ``J``
        (6 n_frames, dof) the world Jacobians (rows [linear; angular] per frame); base frame.
        """
        if self._kin is None:
            robot = self.robot
            O, R, J = self._kinematics_expr()
            fn = named_function("optik_collision_kinematics", [robot.q_sym],
                                [ca.densify(O), ca.densify(R), ca.densify(J)], ["q"],
                                ["O", "R", "J"], {"cse": True})
            self._kin = robot.cached_function(("collision_kinematics", fn.name()), lambda: fn,
                                              matrix_outputs=("O", "R", "J"))
        return self._kin

    def screen_function(self) -> CompiledFunction:
        """:meth:`screen` compiled on its own: ``(q, p) -> lb`` (cached on the robot)."""
        if self._screen_fn is None:
            robot = self.robot
            p = ca.SX.sym("obstacles", self.parameter_size)
            fn = named_function("optik_collision_screen", [robot.q_sym, p],
                                [ca.densify(self.screen(p))], ["q", "obstacles"], ["lb"],
                                {"cse": True})
            self._screen_fn = robot.cached_function(("collision_screen", fn.name()),
                                                    lambda: fn)
        return self._screen_fn

    def _capsule_ends(self) -> tuple[list[int], list[int], list[bool]]:
        """The robot's part of the rows' layout.

        Per link the index of its first capsule end, per end its collision frame, per capsule
        whether it is long (:data:`END_BALLS`: it has end balls).
        """
        start, frame_of = [], []
        n = 0
        for li, caps in enumerate(self._link_caps):
            start.append(n)
            f = self.frames.index(self.robot.collision[self.links[li]].frame)
            frame_of += [f] * (2 * len(caps))
            n += 2 * len(caps)
        long = [float(np.linalg.norm(b - a)) > END_BALLS for caps in self._link_caps
                for a, b, _ in caps]
        return start, frame_of, long

    def _capsule_capacity(self) -> int:
        """The number of rows of :meth:`capsule_rows_function`.

        The self pairs' capsule pairs, then per obstacle slot every capsule and every end
        ball of a long capsule.
        """
        _, _, long = self._capsule_ends()
        self.capsule_pairs()
        n_self = int(np.count_nonzero(self._cap_pairs[0] < self._n_self))  # type: ignore[index]
        return n_self + self.slots * (len(long) + 2 * sum(long))

    def capsule_pairs(self) -> tuple[IArr, IArr, IArr]:
        """The capsule pairs of :meth:`capsule_rows` (built once).

        Every two capsules of a body pair, then the *end balls* of its capsules (the ball of
        a capsule's radius at each end of a segment longer than :data:`END_BALLS`) against
        the other capsule or the obstacle: the ball is inside the capsule, so its bound is
        never below the capsule's, and its row keeps that end away where the capsule's own
        row, linearized at one witness point, does not see it -- a capsule nearly parallel
        to the other capsule or to a face, its nearest point jumping from one end to the
        other from step to step.

        Returns:
            ``pair`` (n_cp,) the body pair of each capsule pair; ``ends`` (n_cp, 4) the
            indices of its segments' ends in the function's ``E`` (the first capsule's two,
            then the other's, ``-1`` for an obstacle; an end ball: its end, ``-1``, then
            the other capsule's ends or ``-1, -1``); ``end_frame`` (n_ends,) the collision
            frame each end moves with (index into :attr:`frames`).
        """
        if self._cap_pairs is None:
            start, frame_of, long_cap = self._capsule_ends()
            first = np.cumsum([0, *map(len, self._link_caps)]).tolist()
            nc = len(long_cap)
            lidx = np.cumsum([0, *long_cap]).tolist()  # each capsule's first end ball
            # (rows of capsule_rows_function: the self entries in order, then per slot o
            # its capsules, then its end balls)
            pair, ends, outs, balls = [], [], [], []
            for i, (ia, ib) in enumerate(self._body.tolist()):
                for ka in range(len(self._link_caps[ia])):
                    c = first[ia] + ka
                    ea = [start[ia] + 2 * ka, start[ia] + 2 * ka + 1]
                    if ib >= 0:
                        for kb in range(len(self._link_caps[ib])):
                            eb = [start[ib] + 2 * kb, start[ib] + 2 * kb + 1]
                            pair.append(i)
                            ends.append([*ea, *eb])
                            outs.append(-1)
                            balls += [(i, [e, -1, *eb], -1) for e in ea if long_cap[c]]
                            balls += [(i, [e, -1, *ea], -1) for e in eb
                                      if long_cap[first[ib] + kb]]
                    else:
                        o = -1 - ib
                        pair.append(i)
                        ends.append([*ea, -1, -1])
                        outs.append(o * nc + c)
                        balls += [(i, [e, -1, -1, -1], o * 2 * lidx[-1] + 2 * lidx[c] + s)
                                  for s, e in enumerate(ea) if long_cap[c]]
            pair += [b[0] for b in balls]
            ends += [b[1] for b in balls]
            outs += [b[2] for b in balls]
            out = np.array(outs, dtype=np.int64)
            own = out < 0
            base_o = int(np.count_nonzero(own))
            is_ball = np.zeros(len(out), dtype=bool)
            is_ball[len(pair) - len(balls):] = True
            out[own] = np.arange(base_o)
            out[~own & ~is_ball] += base_o
            out[~own & is_ball] += base_o + self.slots * nc
            self._cap_out = out
            self._cap_pairs = (np.array(pair, dtype=np.int64),
                               np.array(ends, dtype=np.int64).reshape(-1, 4),
                               np.array(frame_of, dtype=np.int64))
        return self._cap_pairs

    def capsule_outputs(self) -> IArr:
        """(n_cp,) the row of each capsule pair (:meth:`capsule_pairs`) in the rows' outputs.

        The rows of :meth:`capsule_rows_function`, which covers every scene of at most
        :attr:`slots` objects.
        """
        self.capsule_pairs()
        return self._cap_out  # type: ignore[return-value]

    def capsule_rows_function(self) -> CompiledFunction:
        """The compiled ``(q, p) -> (v, W, J)``: the data of ``geometry="capsules"``'s rows.

        Per row (the self pairs' capsule pairs, then per obstacle slot of ``p``, the
        :meth:`screen_parameters`, each capsule of the robot and each end ball of its long
        capsules against that slot's object, of the kind the slot gives; an unused slot's
        rows are zero; :meth:`capsule_outputs` says which row is which capsule pair of
        :meth:`capsule_pairs`) its bound ``v`` and, per end ``e`` of its two segments (world
        frame), the wrench ``w_e = [g_e; (e - o) x g_e]`` of the bound's gradient ``g_e`` in
        that end about the origin ``o`` of its frame: ``W`` (n_rows, 24), zero for an
        obstacle's; and the collision frames' world Jacobians ``J`` (6 n_frames, dof). A row
        is ``sum_e w_e^T J_frame(e)`` (:meth:`capsule_rows`): the derivative of the bound,
        since ``d e = (J_v - [e - o]_x J_w) dq``. One call; built once per
        :attr:`compiled_structure` (cached on the robot): every scene of at most
        :attr:`slots` objects uses the same compiled function.
        """
        if self._cap_fn is None:
            robot = self.robot
            key = ("collision_capsule_rows", self.compiled_structure)
            self._cap_fn = robot.cached_function(key, self._capsule_rows_expr,
                                                 matrix_outputs=("J",))
        return self._cap_fn

    def _capsule_rows_expr(self) -> ca.Function:
        robot = self.robot
        E, Orig = [], []
        for li, link in enumerate(self.links):
            T = robot.fk_expr(robot.collision[link].frame)
            for e0, e1, _ in self._link_caps[li]:
                E += [T[:3, 3] + ca.mtimes(T[:3, :3], ca.DM(e0)),
                      T[:3, 3] + ca.mtimes(T[:3, :3], ca.DM(e1))]
                Orig += [T[:3, 3], T[:3, 3]]
        radius = [r for caps in self._link_caps for _, _, r in caps for _ in (0, 1)]
        pair, ends, _ = self.capsule_pairs()
        vals, wrenches = [], []
        seg = _gradient_helper("segments")
        for i, e in zip(pair.tolist(), ends.tolist(), strict=True):
            if i >= self._n_self:  # (the obstacles' rows: per slot, below)
                continue
            if e[1] < 0:  # an end ball: the gradient in its centre (and the segment's)
                v, g = _gradient_helper("ball_segment")(
                    E[e[0]], E[e[2]], E[e[3]], radius[e[0]] + radius[e[2]])
                g = ca.vertcat(g[0:3], ca.SX.zeros(3, 1), g[3:9])
            else:
                v, g = seg(E[e[0]], E[e[1]], E[e[2]], E[e[3]], radius[e[0]] + radius[e[2]])
            vals.append(v)
            wrenches.append(_wrench(g, [E[x] - Orig[x] if x >= 0 else None for x in e]))
        _, _, J = self._kinematics_expr()
        _, _, long_cap = self._capsule_ends()
        nc = len(long_cap)
        balls = [e for c in range(nc) if long_cap[c] for e in (2 * c, 2 * c + 1)]

        def cols(xs: list) -> Any:
            return ca.densify(ca.horzcat(*xs)) if xs else ca.SX.zeros(3, 0)

        own = ca.Function("optik_collision_capsule_rows_robot", [robot.q_sym], [
            cols(E[0::2]), cols(E[1::2]), cols(Orig[0::2]), cols(Orig[1::2]),
            cols([E[e] for e in balls]), cols([Orig[e] for e in balls]),
            ca.densify(ca.horzcat(*vals)) if vals else ca.SX.zeros(1, 0),
            ca.densify(ca.horzcat(*wrenches)) if wrenches else ca.SX.zeros(24, 0),
            ca.densify(J)], {"cse": True})
        # the obstacles' rows: per slot, each capsule and each end ball of a long capsule
        # against the slot's object, by a switch on its kind (one formula each, called per
        # row; an unused slot's rows: zero)
        K = self.slots
        q = ca.MX.sym("q", robot.dof)
        p = ca.MX.sym("obstacles", self.parameter_size)
        A, B, OA, OB, EB, OB_, v_own, W_own, Jm = own(q)
        kind0 = OBSTACLE_SIZE * K + _HEAD
        v_rows, W_rows = [v_own], [W_own]
        parts: list[tuple[str, int, list[Any]]] = [
            ("capsule", nc, [A, B, OA, OB, ca.DM(radius[0::2]).T]),
            ("ball", len(balls), [EB, OB_, ca.DM([radius[e] for e in balls]).T])]
        for what, n, args in parts:
            if not n:
                continue
            rows = _row_switch(what).map(n)
            for slot in range(K):  # (the slot's kind and numbers shared by its n rows)
                v, W = rows(p[kind0 + slot], *args,
                            p[OBSTACLE_SIZE * slot:OBSTACLE_SIZE * (slot + 1)])
                v_rows.append(v)
                W_rows.append(W)
        # (W: the (24, n) wrenches column by column, i.e. the (n, 24) rows row-major, as
        # the C step reads them; no transposition)
        return named_function("optik_collision_capsule_rows", [q, p],
                              [ca.horzcat(*v_rows).T, ca.vec(ca.horzcat(*W_rows)), Jm],
                              ["q", "obstacles"], ["v", "W", "J"])

    def capsule_rows(self, q: FArr, influence: float, parameters: FArr | None = None
                     ) -> tuple[IArr, FArr, FArr]:
        """The capsule pairs below ``influence`` [m]: their indices, bounds and rows.

        Returns:
            ``(index (k,) into capsule_pairs(), bound (k,) [m], rows (k, dof) d bound / dq)``.
        """
        act, bound, rows, _ = self.capsule_rows_jacobians(q, influence, parameters)
        return act, bound, rows

    def capsule_rows_jacobians(self, q: FArr, influence: float, parameters: FArr | None = None
                               ) -> tuple[IArr, FArr, FArr, FArr]:
        """:meth:`capsule_rows` and the collision frames' world Jacobians it evaluated.

        Returns:
            ``(index, bound, rows, J)``, ``J`` (6 n_frames, dof) as :meth:`shape_kinematics`'
            (give it to :meth:`distance_rows` so the Jacobians are evaluated once).
        """
        p = self.screen_parameters() if parameters is None else parameters
        v, W, J = self.capsule_rows_function()(q, p)
        out = self.capsule_outputs()
        v, W = v.reshape(-1)[out], W.reshape(-1, 24)[out]
        act = np.flatnonzero(v < influence)
        k = act.shape[0]
        dof = J.shape[1]
        if not k:
            return act, v[act], np.zeros((0, dof)), J
        _, ends, end_frame = self.capsule_pairs()
        # an obstacle's "ends" (-1) read some frame: their wrenches are zero
        J6 = J.reshape(-1, 6, dof)[end_frame[ends[act]]]  # (k, 4, 6, dof)
        # the products summed in order along the 24 (numpy sums along an outer axis one term
        # after the other): the very sums of the compiled DiffIK step's rows (cstep_rows.c)
        rows = (W[act].reshape(k, 24, 1) * J6.reshape(k, 24, dof)).sum(axis=1)
        return act, v[act], rows, J

    def shape_kinematics(self) -> CompiledFunction:
        """The compiled ``q -> (S, O, J)``: what the distances and their rates need.

        ``S`` (3 n_shapes, 4) the pose ``[R | t]`` of every robot shape, ``O`` (n_frames, 3)
        the collision frames' origins, ``J`` (6 n_frames, dof) their world Jacobians; base
        frame.
        """
        if self._detail is None:
            robot = self.robot
            O, _, J = self._kinematics_expr()
            fn = named_function("optik_collision_shapes", [robot.q_sym],
                                [ca.densify(self._shapes_expr()), ca.densify(O), ca.densify(J)],
                                ["q"], ["S", "O", "J"], {"cse": True})
            self._detail = robot.cached_function(("collision_shapes", fn.name()), lambda: fn,
                                                 matrix_outputs=("S", "O", "J"))
        return self._detail

    def shape_poses(self) -> CompiledFunction:
        """The compiled ``q -> (S, O)``: :meth:`shape_kinematics` without the Jacobians."""
        if self._poses is None:
            robot = self.robot
            O, _, _ = self._kinematics_expr()
            fn = named_function("optik_collision_shape_poses", [robot.q_sym],
                                [ca.densify(self._shapes_expr()), ca.densify(O)],
                                ["q"], ["S", "O"], {"cse": True})
            self._poses = robot.cached_function(("collision_shape_poses", fn.name()),
                                                lambda: fn, matrix_outputs=("S", "O"))
        return self._poses

    # ------------------------------------------------------------------ distances
    def _scene_data(self) -> tuple[list, FArr, FArr, FArr, NDArray[np.bool_]]:
        """Per object: coal transform, bounding-ball centre and radius, plane normal/offset."""
        sc = self._scene_cache
        scene = self.scene
        if sc is None or sc[0] is not scene:
            objs = list(scene) if scene is not None else []
            tr = scene.coal_transforms() if scene is not None else []
            m = len(objs)
            cen, rad, nrm = np.zeros((m, 3)), np.zeros(m), np.zeros((m, 4))
            plane = np.zeros(m, dtype=bool)
            for i, o in enumerate(objs):
                if isinstance(o, Plane):
                    plane[i] = True
                    nrm[i, :3], nrm[i, 3] = o.normal, o.offset
                else:
                    cen[i], rad[i] = o.bounding_sphere()
            self._obj_geoms = [o.coal_geometry() for o in objs]
            self._fns = {it: f for it, f in self._fns.items() if self.items[it, 1] >= 0}
            sc = self._scene_cache = (scene, tr, cen, rad, nrm, plane)
        return sc[1], sc[2], sc[3], sc[4], sc[5]

    def near(self, q: FArr, lower: FArr | None, influence: float, *,
             shapes: FArr | None = None) -> NearPairs:
        """The shape pairs closer than ``influence`` [m] at ``q`` (exact signed distances).

        Args:
            q: (dof,) configuration (finite float64, not checked).
            lower: (n_pairs,) lower bounds of the pairs' distances at ``q`` (pairs at or above
                ``influence`` are skipped), or None to look at every pair.
            influence: The influence distance [m].
            shapes: The robot shapes' poses ``[R | t]`` (3 n_shapes, 4) at ``q`` (from
                :meth:`shape_kinematics`), or None to compute them.

        Returns:
            A :class:`NearPairs` (shape pairs in item order).
        """
        cand = range(len(self.pairs)) if lower is None else \
            np.flatnonzero(lower < influence).tolist()
        work = self._work
        idx = [w for p in cand for w in work[p]]
        if not idx:
            return NearPairs(_NO_INT, _NO_INT, _NO_FLOAT, _NO_POINTS, _NO_POINTS, _NO_POINTS,
                             len(cand), 0)
        if shapes is None:
            shapes = self.shape_kinematics()(q)[0]
        S = shapes.reshape(-1, 3, 4)
        trs = self._scene_data()[0]
        if len(idx) > _PRUNE:
            idx = self._pruned(idx, S, influence)
        pool = self._pool
        # contiguous copies: coal reads a strided view several times slower
        R, t = list(np.ascontiguousarray(S[:, :, :3])), list(np.ascontiguousarray(S[:, :, 3]))
        for u in {x for _, a, b in idx for x in (a, b) if x >= 0}:
            pool[u].setTransform(R[u], t[u])
        req, res = self._req, self._res
        fns = self._fns
        got: list[int] = []
        dist: list[float] = []
        pts: list[float] = []
        touch = False
        for it, a, b in idx:
            fn = fns.get(it)
            if fn is None:
                fn = fns[it] = self._functor(a, b)
            res.clear()
            d = fn(pool[a], pool[b] if b >= 0 else trs[-1 - b], req, res)
            if d < influence:
                got.append(it)
                dist.append(d)
                pts += res.getNearestPoint1().tolist()  # (copies)
                pts += res.getNearestPoint2().tolist()
                if d < _APART:
                    touch = True
        k = len(got)
        item = np.array(got, dtype=np.int64)
        P = np.array(pts).reshape(k, 2, 3)
        D = np.array(dist)
        if not touch:
            # apart, coal's normal is the unit vector from one witness point to the other
            N = (P[:, 1] - P[:, 0]) / D[:, None]
        else:
            N = self._normals(idx, got, pool, trs)
        return NearPairs(item, self.item_pair[item], D, P[:, 0], P[:, 1], N, len(cand),
                         len(idx))

    def _normals(self, idx: list[tuple[int, int, int]], got: list[int], pool: list,
                 trs: list) -> FArr:
        """(k, 3) coal's normals of the shape pairs ``got`` (a pair touches or penetrates)."""
        which = set(got)
        req, res = self._req, self._res
        out: list[float] = []
        for it, a, b in idx:
            if it in which:
                res.clear()
                self._fns[it](pool[a], pool[b] if b >= 0 else trs[-1 - b], req, res)
                out += res.normal.tolist()
        return np.array(out).reshape(-1, 3)

    def _pruned(self, idx: list[tuple[int, int, int]], S: FArr, influence: float
                ) -> list[tuple[int, int, int]]:
        """The shape pairs of ``idx`` whose bounding balls are closer than ``influence``."""
        _, oc, orad, onrm, oplane = self._scene_data()
        ii = np.array([w[0] for w in idx])
        sa, sb = self.items[ii, 0], self.items[ii, 1]
        own = sb >= 0
        c = np.einsum("kij,kj->ki", S[sa, :, :3], self._ball_local[sa]) + S[sa, :, 3]
        lb = np.empty(len(ii))
        if own.any():
            sbo = sb[own]
            cb = np.einsum("kij,kj->ki", S[sbo, :, :3], self._ball_local[sbo]) + S[sbo, :, 3]
            lb[own] = np.sqrt(((c[own] - cb) ** 2).sum(axis=1)) - self._ball_r[sa[own]] \
                - self._ball_r[sbo]
        if not own.all():
            o = -1 - sb[~own]
            co = c[~own]
            lb[~own] = np.where(oplane[o], (co * onrm[o, :3]).sum(axis=1) - onrm[o, 3],
                                np.sqrt(((co - oc[o]) ** 2).sum(axis=1)) - orad[o]) \
                - self._ball_r[sa[~own]]
        return [w for w, keep in zip(idx, (lb < influence).tolist(), strict=True) if keep]

    def _functor(self, a: int, b: int) -> Any:
        """The coal distance functor of the shape pair ``(a, b)`` (``b < 0``: object ``-1 - b``).

        It keeps the pair's dispatch (and its solver's last state) between steps: a third of
        the time of ``coal.distance`` on a primitive pair.
        """
        import coal

        other = self._geoms[b] if b >= 0 else self._obj_geoms[-1 - b]
        return coal.ComputeDistance(self._geoms[a], other)

    def rates(self, near: NearPairs, O: FArr, J: FArr) -> FArr:
        """(k, dof) the rows ``d_dot / v`` of the near shape pairs (witness-point Jacobians).

        Args:
            near: From :meth:`near`.
            O: (n_frames, 3) the collision frames' origins (from :meth:`shape_kinematics`).
            J: (6 n_frames, dof) their world Jacobians.

        Returns:
            ``n^T (J(p_b) - J(p_a))`` per shape pair, with ``J(p) = J_v - [p - o]_x J_w``
            (zero for a scene object): ``n . (v + w x r) = [n; r x n] . [v; w]``.
        """
        k = len(near)
        dof = J.shape[1]
        if not k:
            return np.zeros((0, dof))
        it = near.item
        nf = len(self.frames)
        if self._frame_cols is None:
            # per shape pair the frames its two shapes move with (an object: the zero block
            # nf); per frame its six columns in the wrenches' matrix
            f = np.append(self.shape_frame, nf)
            self._item_frames = (f[self.items[:, 0]], f[np.where(self.items[:, 1] >= 0,
                                                                   self.items[:, 1], -1)])
            self._frame_cols = 6 * np.arange(nf + 1)[:, None] + _SIX
            self._origins = np.zeros((nf + 1, 3))
        fa, fb = self._item_frames[0][it], self._item_frames[1][it]
        Oe = self._origins
        Oe[:nf] = O
        n = near.normal
        # the wrenches [n; (p - o) x n] of both witness points (the object's into the zero
        # block), one (k, 6 (nf + 1)) matrix, times J: one product
        P = np.concatenate((near.point_a - Oe[fa], near.point_b - Oe[fb]))
        N = np.concatenate((n, n))
        c = P[:, _YZX] * N[:, _ZXY] - P[:, _ZXY] * N[:, _YZX]
        W = np.zeros((k, 6 * (nf + 1)))
        rk = _rows_of(k)
        W[rk, self._frame_cols[fa]] = -np.concatenate((n, c[:k]), axis=1)
        W[rk, self._frame_cols[fb]] += np.concatenate((n, c[k:]), axis=1)
        return W[:, :6 * nf].dot(J)  # type: ignore[no-any-return]

    def distance_rows(self, q: FArr, lower: FArr | None, influence: float, *,
                      parameters: FArr | None = None, jacobians: FArr | None = None
                      ) -> tuple[NearPairs, FArr]:
        """The near shape pairs and their rows (distances and witness-point Jacobians).

        One compiled call for the shapes' poses and the kinematics (:meth:`shape_kinematics`),
        :meth:`near` on the pairs the screen lets through and :meth:`rates`.

        Args:
            q: (dof,) configuration (finite float64).
            lower: (n_pairs,) the screen's bounds at ``q`` (:meth:`screen`), or None to
                compute them.
            influence: The influence distance [m].
            parameters: :meth:`screen_parameters` (default: computed).
            jacobians: (6 n_frames, dof) the collision frames' world Jacobians at ``q``
                when already evaluated (:meth:`capsule_rows_jacobians`): the shapes' poses
                are then computed alone (:meth:`shape_poses`).
        """
        if lower is None:
            p = self.screen_parameters() if parameters is None else parameters
            lower = self.screen_function()(q, p)[0]
        if jacobians is None:
            S, O, J = self.shape_kinematics()(q)
        else:
            (S, O), J = self.shape_poses()(q), jacobians
        near = self.near(q, lower, influence, shapes=S)
        return near, self.rates(near, O, J)

    def labels(self, near: NearPairs) -> list[str]:
        """One label per near shape pair: ``"link - other (shape i - j)"``."""
        out = []
        for it, p in zip(near.item.tolist(), near.pair.tolist(), strict=True):
            a, b = self.pairs[p]
            sa, sb = self.items[it]
            ia = self._shape_in_link(int(sa))
            ib = self._shape_in_link(int(sb)) if sb >= 0 else 0
            out.append(f"{a} - {b} (shapes {ia}, {ib})")
        return out

    def _shape_in_link(self, s: int) -> int:
        first = np.searchsorted(self.shape_link, self.shape_link[s])  # grouped by link
        return int(s - int(first))


_SIX = np.arange(6)
_YZX, _ZXY = np.array([1, 2, 0]), np.array([2, 0, 1])
_ROWS: list[IArr] = []


def _rows_of(k: int) -> IArr:
    """(k, 1) row indices ``0 .. k-1`` (kept: built once per size)."""
    while len(_ROWS) <= k:
        _ROWS.append(np.arange(len(_ROWS))[:, None])
    return _ROWS[k]
