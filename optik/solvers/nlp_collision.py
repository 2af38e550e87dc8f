"""Collision avoidance in the ``nlp`` method: one smooth minimum-distance row (Drake's form).

The checked pairs (a scene's objects against the links they do not allow, the robot's self
pairs) enter the program through their ball approximation
(:class:`~optik.collision.ApproximateDistances`: every link covered by balls that contain it,
every row a smooth lower bound of its pair's exact signed distance), written symbolically in
``q``. As in Drake's ``MinimumDistanceLowerBoundConstraint``, all rows make **one**
constraint row, a smooth penalty over the rows within an influence distance of the margin:

``sum_i phi((d_i(q) - margin) / influence) <= 1/2``

with the smoothed hinge ``phi(u) = 0`` for ``u >= 1``, ``(1 - u)^2 / 2`` on ``[0, 1)`` and
``1/2 - u`` below 0 (:class:`optik.constraints.KeepOut`'s). A row below the margin makes the
constraint fail (``phi(u) > 1/2`` for ``u < 0``), rows farther than ``margin + influence``
do not enter it, and the program keeps one row however many pairs there are. It is
conservative twice: rows are lower bounds of the exact distances, and several rows near
the margin at once may be refused while each is above it.

Build once, solve many: the structure of the row (the robot's balls, the checked pairs,
the kinds of the scene's objects) keys the cached program
(:meth:`MinimumDistance.structure`); the values -- the margin, the influence distance,
each primitive obstacle's pose and size -- are parameters of the program
(:meth:`MinimumDistance.parameters`), so another margin or a scene whose objects moved
re-solves the same program (a mesh obstacle's covering balls are part of the structure).

In the compiled SQP loop (``plugin="sqp"``) the row's value and gradient are not CasADi
code: the generated functions leave the row's value out and ``nlp_collision.c`` adds it
(:class:`CompiledRow`), from the ball rows of the collision library of ``method="lm"``
(:mod:`optik.solvers.lm.collision`) below ``margin + influence``, each pair culled by its
links' bounding balls -- a row beyond that adds nothing to the sum or its gradient, and a
culled pair's bound is a lower bound of its rows, so the value is the sum over every row
(to rounding), at the cost of the rows near the margin instead of all of them. The rows'
layout (:func:`~optik.solvers.lm.collision.pack_rows`, with the obstacles' poses) is part
of the parameters, so that a moved obstacle still re-solves the same library.

The row is what the solver sees; what success means is decided on the given geometry:
:meth:`MinimumDistance.violation` is ``max(0, margin - exact minimum distance)`` (coal), and
:func:`optik.solvers.collision.judge` gives the verdict.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import threading
from importlib import resources
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..build import BuildError, Library
from ..collision import ApproximateDistances, Clearance, CollisionCheck
from ..collision.sdf import sphere_pair_distances
from ..constraints import Constraint
from ..exceptions import GeometryError
from ..geometry import Box, Capsule, Cylinder, Mesh, Plane, Shape, Sphere
from ..robot import Robot
from .lm.collision import PackedRows, pack_rows

__all__ = ["COMPILED_ROW", "DEFAULT_INFLUENCE", "CompiledRow", "MinimumDistance",
           "compiled_row_c"]

FArr = NDArray[np.float64]
Sym = Any
#: Default influence distance beyond the margin [m] (Drake's ``influence_distance_offset``).
DEFAULT_INFLUENCE = 0.01
#: Parameters per primitive obstacle: its rotation (9, column-major), position (3), sizes (3).
_OBJ_PARAMS = 15
#: Whether the compiled SQP loop evaluates the row in C (:class:`CompiledRow`); ``False``: the
#: generated code of the whole symbolic row, as before (for comparisons).
COMPILED_ROW = True


@functools.cache
def compiled_row_c() -> str:
    """The text of ``nlp_collision.c`` (package data)."""
    return resources.files(__package__).joinpath("nlp_collision.c").read_text(encoding="utf-8")


def _digest(*parts: Any) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(np.asarray(p).tobytes() if isinstance(p, np.ndarray) else repr(p).encode())
    return h.hexdigest()[:16]


def _sizes(obj: Shape) -> list[float]:
    """The sizes of a primitive that enter the program as parameters [m]."""
    if isinstance(obj, Box):
        return [0.5 * float(x) for x in obj.size]  # half sides
    if isinstance(obj, Sphere):
        return [obj.radius, 0.0, 0.0]
    if isinstance(obj, Capsule | Cylinder):
        return [obj.radius, 0.5 * obj.length, 0.0]
    return [0.0, 0.0, 0.0]  # a plane: its pose is all


class MinimumDistance(Constraint):
    """Every checked pair at least ``margin`` apart, as one smooth row (see the module).

    Args:
        check: The requirement (scene, self pairs, margin), from
            :func:`optik.solvers.collision.requirement`.
        influence: How far beyond the margin a row starts to count [m], > 0.

    Raises:
        GeometryError: ``influence`` not a finite number > 0.
    """

    #: The row's second derivatives (through the kinematics of every ball) would be most of
    #: the program's Hessian; they are left out (the row is linearised at every step).
    curvature = False

    def __init__(self, check: CollisionCheck, *, influence: float = DEFAULT_INFLUENCE) -> None:
        if isinstance(influence, bool) or not isinstance(influence, int | float) or \
                not math.isfinite(influence) or influence <= 0:
            raise GeometryError("influence", f"must be a finite number > 0 [m], got "
                                f"{influence!r:.40}")
        self.check = check
        self.influence = float(influence)
        self.approx: ApproximateDistances = check.approximate()
        scene = check.scene
        self._objects: list[Shape] = list(scene) if scene is not None else []
        self._prims = [i for i, o in enumerate(self._objects) if not isinstance(o, Mesh)]
        #: The rows in ``collision.c``'s layout (every pair, none set apart as rigid), read
        #: by :class:`CompiledRow` from the parameters.
        self.packed: PackedRows = pack_rows(self.approx)
        self.n_params = 2 + _OBJ_PARAMS * len(self._prims) + len(self.packed.data)
        self._structure: tuple | None = None
        self._params: FArr | None = None
        #: The last clearance computed (:meth:`clearance`) and its configuration.
        self.last: Clearance | None = None
        self._last_q: FArr | None = None

    # ---------------------------------------------------------------- structure and values
    def structure(self) -> tuple:
        """The balls, the rows (pairs), the objects' kinds; meshes by content.

        Computed once per instance (hashes of the ball arrays; every solve of a call, its
        continuations and restarts, compares it).
        """
        if self._structure is None:
            self._structure = self._make_structure()
        return self._structure

    def _make_structure(self) -> tuple:
        ad, sm = self.approx, self.approx.spheres
        kinds: list[tuple[str, ...]] = []
        for o in self._objects:
            if isinstance(o, Mesh):
                c, r = _mesh_balls(ad, self._objects.index(o))
                kinds.append(("mesh", _digest(c, r)))
            else:
                kinds.append((o.kind,))
        rows = _digest(ad.ball, ad.obstacle, ad.obstacle_ball, sm.centers, sm.radii,
                       sm.link_index)
        return ("MinimumDistance", ad.pairs, rows, ad.smoothing, tuple(kinds))

    def parameters(self) -> FArr:
        """``[margin, 1 / influence]``, per primitive obstacle its pose and sizes, the rows.

        The rows: :attr:`packed` (what :class:`CompiledRow` reads). Made once per instance.
        """
        if self._params is None:
            out = [self.check.margin, 1.0 / self.influence]
            for i in self._prims:
                o = self._objects[i]
                T = o._pose
                out += [*T[:3, :3].flatten(order="F"), *T[:3, 3], *_sizes(o)]
            self._params = np.concatenate([np.asarray(out, dtype=float), self.packed.data])
        return self._params

    def compiled_row(self, robot: Robot, *, row: int, par: int, ng: int) -> CompiledRow:
        """The row in C for the compiled SQP loop (see :class:`CompiledRow`).

        Raises:
            BuildError: No collision library (no compiler), or one of other balls.
        """
        return CompiledRow(self, robot, row=row, par=par, ng=ng)

    def bounds(self) -> tuple[FArr, FArr]:
        """``(-inf, 1/2)``: the penalty sum at most that of one row at the margin."""
        return np.array([-math.inf]), np.array([0.5])

    # ---------------------------------------------------------------- the row
    def rows(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        """(m, 1) the ball rows [m] in ``q``, the obstacles' values read from ``p``."""
        ad = self.approx
        rc = robot.collision
        C = ca.substitute(rc.sphere_centers_expr(ad.spheres), robot.q_sym, q)
        r = ad.spheres.radii
        s = ad.smoothing
        parts: list[tuple[np.ndarray, Sym]] = []
        sel = np.flatnonzero(ad.obstacle < 0)
        if len(sel):
            I, J = ad.ball[sel, 0], ad.ball[sel, 1]
            parts.append((sel, sphere_pair_distances(C[I.tolist(), :], r[I], C[J.tolist(), :],
                                                     r[J], smoothing=s)))
        slot = {o: k for k, o in enumerate(self._prims)}
        for oi, obj in enumerate(self._objects):
            sel = np.flatnonzero(ad.obstacle == oi)
            if not len(sel):
                continue
            I = ad.ball[sel, 0]
            X = C[I.tolist(), :]
            R = ca.DM(r[I].reshape(-1, 1))
            if isinstance(obj, Mesh):
                oc, orr = _mesh_balls(ad, oi)
                K = ad.obstacle_ball[sel]
                parts.append((sel, sphere_pair_distances(X, r[I], ca.DM(oc[K]), orr[K],
                                                         smoothing=s)))
                continue
            k = 2 + _OBJ_PARAMS * slot[oi]
            parts.append((sel, _primitive(obj, X, R, p[k:k + _OBJ_PARAMS], s)))
        order = np.concatenate([i for i, _ in parts])
        col = ca.vertcat(*[v for _, v in parts])
        return col[np.argsort(order, kind="stable").tolist()]

    def _g(self, robot: Robot, q: Sym, p: Sym) -> Sym:
        d = self.rows(robot, q, p)
        u = (d - p[0]) * p[1]
        phi = ca.if_else(u >= 1, 0, ca.if_else(u >= 0, 0.5 * (1 - u) ** 2, 0.5 - u))
        return ca.sum1(phi)

    def violation(self, robot: Robot, q: ArrayLike) -> float:
        """``max(0, margin - d)`` [m], ``d`` the exact minimum distance (coal, given geometry)."""
        clr = self.clearance(robot, q)
        return 0.0 if clr.free else max(0.0, self.check.margin - clr.min_distance)

    def clearance(self, robot: Robot, q: ArrayLike) -> Clearance:
        """The exact clearance at ``q`` (coal): the closest pair only.

        Pairs are searched in the order of the ball rows' bounds where the collision library
        of ``method="lm"`` is built (:func:`~optik.solvers.lm.collision.cached_collision`:
        1-5 coal queries), else of the shapes' bounding balls. The last one is kept
        (``last``) and returned again for the same ``q``.
        """
        qa = self._q(robot, q)
        if self.last is not None and self._last_q is not None and \
                np.array_equal(qa, self._last_q):
            return self.last
        clr = self.check.verify(qa, self._bounds(robot, qa))
        self.last, self._last_q = clr, qa.copy()
        return clr

    def _bounds(self, robot: Robot, q: FArr) -> FArr | None:
        """Per pair a lower bound of its exact distance at ``q`` (the ball rows), or None."""
        from .lm.collision import cached_collision

        solver = cached_collision(robot)
        if solver is None or solver.spheres is not self.approx.spheres:
            return None
        # pairs culled 3 cm above the rows' minimum: the exact minimum is within the balls'
        # excess of it, so the culled pairs' bounds still prune (as method "lm" does)
        low = solver.culled_minimum(q, self.packed, self.check.margin + self.influence)[0]
        return solver.pair_bounds(q, self.packed, (low if math.isfinite(low) else 0.0) + 0.03)

    def __repr__(self) -> str:
        return (f"MinimumDistance({self.check!r}, influence={self.influence:g}, "
                f"{len(self.approx)} ball rows)")


class CompiledRow:
    """The minimum-distance row of one program in C, for the compiled SQP loop.

    :class:`~optik.solvers.nlp_sqp.CompiledSQP` is built from the program with this row's
    value left out (0, plus its elastic slacks); :meth:`source` wraps the generated ``(f,
    g)`` and derivative functions with ``nlp_collision.c``, which adds the row's value and
    gradient from the collision library's ``active`` entry point
    (:meth:`optik.solvers.lm.collision.CollisionIK.active_rows`: the ball rows below
    ``margin + influence`` and their gradients, pairs culled by bounding balls), bound by
    :meth:`bind`. The library is that of ``method="lm"`` for the robot's tip (built once per
    robot, shared with the default solve with ``scene=``).

    Args:
        constraint: The row.
        robot: The robot of the program.
        row: Its index in the program's rows ``g``.
        par: Where its parameters start in the program's parameter vector.
        ng: The program's number of rows.

    Raises:
        BuildError: No collision library (no compiler), or one of other balls.
    """

    def __init__(self, constraint: MinimumDistance, robot: Robot, *, row: int, par: int,
                 ng: int) -> None:
        from .lm.collision import collision_ik

        solver = collision_ik(robot)
        if solver.spheres is not constraint.approx.spheres:
            raise BuildError("the collision library has other balls than the program's row")
        self.solver = solver
        self.row, self.par, self.ng, self.n = int(row), int(par), int(ng), robot.dof
        self.col = self.par + 2 + _OBJ_PARAMS * len(constraint._prims)
        self._active = ctypes.cast(solver._active_fn, ctypes.c_void_p).value
        self._fg_call: tuple | None = None
        self._lock = threading.Lock()

    def source(self, prefix: str, fg: ca.Function, jac: ca.Function, *,
               external: bool = False) -> tuple[str, tuple[str, str]]:
        """The C of the wrapped ``fg`` and ``jac`` (after their code) and their names.

        ``external``: under CasADi's whole external API (for ``casadi.external``).
        """
        names = (f"{prefix}_col_fg", f"{prefix}_col_jac")
        self._jac = (names[1], jac.sz_arg(), jac.sz_res(), jac.sz_iw(), jac.sz_w(),
                     jac.size1_in(0), jac.size1_out(2))
        self._fg = (names[0], fg.sz_arg(), fg.sz_res(), fg.sz_iw(), fg.sz_w(),
                    fg.size1_in(0), fg.size1_out(1))
        head = "\n".join([
            f"/* ---- the minimum-distance row in C; collision library "
            f"{self.solver.library.path.name} ---- */",
            f"#define COLNLP_N {self.n}", f"#define COLNLP_NG {self.ng}",
            f"#define COLNLP_ROW {self.row}", f"#define COLNLP_PAR {self.par}",
            f"#define COLNLP_COL {self.col}", f"#define COLNLP_FG {fg.name()}",
            f"#define COLNLP_JAC {jac.name()}", f"#define COLNLP_EXT_FG {names[0]}",
            f"#define COLNLP_EXT_JAC {names[1]}", f"#define COLNLP_BIND {prefix}_col_bind",
            *(["#define COLNLP_EXTERNAL 1"] if external else []), ""])
        return "\n" + head + compiled_row_c(), names

    def bind(self, lib: Library, prefix: str) -> None:
        """Point the loaded library at the collision library's rows."""
        lib.symbol(f"{prefix}_col_bind", ctypes.c_int, [ctypes.c_void_p])(self._active)
        self.library = lib

    def rows(self, x: ArrayLike, p: ArrayLike) -> FArr:
        """(ng,) the program's rows ``g(x, p)`` as the loop computes them (this one from C).

        Raises:
            BuildError: The function failed (a bad ``p``).
        """
        if self._fg_call is None:
            name, n_arg, n_res, n_iw, n_w, nx, ng = self._fg
            fn = self.library.symbol(name, ctypes.c_int, [ctypes.c_void_p] * 4 + [ctypes.c_int])
            work = (np.zeros(max(1, n_iw), dtype=np.int64), np.zeros(max(1, n_w)))
            self._fg_call = (fn, n_arg, n_res, work, nx, ng)
        fn, n_arg, n_res, (iw, w), nx, ng = self._fg_call
        xa = np.ascontiguousarray(x, dtype=float)
        pa = np.ascontiguousarray(p, dtype=float)
        f, g = np.zeros(1), np.zeros(ng)
        arg = (ctypes.c_void_p * max(1, n_arg))(xa.ctypes.data, pa.ctypes.data)
        res = (ctypes.c_void_p * max(1, n_res))(f.ctypes.data, g.ctypes.data)
        with self._lock:  # one work vector
            failed = fn(arg, res, iw.ctypes.data, w.ctypes.data, 0)
        if failed:
            raise BuildError(f"{name} failed")
        return g

    def derivatives(self, x: ArrayLike, p: ArrayLike) -> tuple[float, FArr, FArr, FArr]:
        """What the loop's derivative function computes at ``(x, p)``, for comparisons.

        Returns:
            ``(f, grad f (nx,), g (ng,), dg/dx (ng, nx))`` of the program (every row; the
            minimum-distance row from C).

        Raises:
            BuildError: The function failed (a bad ``p``).
        """
        name, n_arg, n_res, n_iw, n_w, nx, ng = self._jac
        fn = self.library.symbol(name, ctypes.c_int, [ctypes.c_void_p] * 4 + [ctypes.c_int])
        xa = np.ascontiguousarray(x, dtype=float)
        pa = np.ascontiguousarray(p, dtype=float)
        f, gf, g, J = np.zeros(1), np.zeros(nx), np.zeros(ng), np.zeros(ng * nx)
        arg = (ctypes.c_void_p * max(1, n_arg))(xa.ctypes.data, pa.ctypes.data)
        res = (ctypes.c_void_p * max(1, n_res))(f.ctypes.data, gf.ctypes.data, g.ctypes.data,
                                                J.ctypes.data)
        iw = np.zeros(max(1, n_iw), dtype=np.int64)
        w = np.zeros(max(1, n_w))
        if fn(arg, res, iw.ctypes.data, w.ctypes.data, 0):
            raise BuildError(f"{name} failed")
        return float(f[0]), gf, g, J.reshape(nx, ng).T


def _mesh_balls(ad: ApproximateDistances, oi: int) -> tuple[FArr, FArr]:
    got = ad.mesh_balls(oi)
    assert got is not None
    return got


def _primitive(obj: Shape, X: Sym, R: Sym, p: Sym, s: float) -> Sym:
    """Smooth signed distances from balls (centres X (n, 3), radii R) to a posed primitive.

    The formulas of :func:`optik.collision.sdf.sphere_shape_distances`, with the pose and
    sizes read from the parameters ``p`` (rotation column-major, position, sizes).
    """
    n = X.shape[0]
    Rot = ca.reshape(p[0:9], 3, 3)
    t = p[9:12]
    P = ca.mtimes(X - ca.repmat(t.T, n, 1), Rot)  # rows: the centres in the object's frame
    x, y, z = P[:, 0], P[:, 1], P[:, 2]

    def snorm(sq: Sym) -> Sym:
        return ca.sqrt(sq + s * s) - s

    if isinstance(obj, Plane):
        return z - R
    if isinstance(obj, Sphere):
        return snorm(x * x + y * y + z * z) - p[12] - R
    if isinstance(obj, Box):
        d = [ca.fabs(x) - p[12], ca.fabs(y) - p[13], ca.fabs(z) - p[14]]
        out = sum(ca.fmax(di, 0.0) ** 2 for di in d)
        inside = ca.fmin(ca.fmax(ca.fmax(d[0], d[1]), d[2]), 0.0)
        return snorm(out) + inside - R
    if isinstance(obj, Capsule):
        zc = ca.fmin(ca.fmax(z, -p[13]), p[13])
        return snorm(x * x + y * y + (z - zc) ** 2) - p[12] - R
    if isinstance(obj, Cylinder):
        dr = snorm(x * x + y * y) - p[12]
        dz = ca.fabs(z) - p[13]
        out = ca.fmax(dr, 0.0) ** 2 + ca.fmax(dz, 0.0) ** 2
        return snorm(out) + ca.fmin(ca.fmax(dr, dz), 0.0) - R
    raise GeometryError(type(obj).__name__, "has no closed-form ball distance",
                        valid="Sphere, Box, Capsule, Cylinder, Plane, Mesh")
