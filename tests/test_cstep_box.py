"""Boxes in the compiled collision rows (issue 22): the exact capsule-box distance.

A link measured exactly by its capsules (the Panda's cylinder-and-balls links) against a box
takes the compiled capsule rows (:meth:`optik.collision.proximity.Proximity.capsule_rows`)
with the exact signed distance of a capsule to a box (``proximity._segment_box``) and its
gradient at the witness point, so a step with a box near never leaves the compiled DiffIK
step. The oracles: coal's capsule-box and sphere-box distances, witness points and normals
(signed: a penetration is minus coal's depth), central differences of coal's distance, the
Python step of a twin DiffIK with the C step switched off, and coal's exact distances along
a tracked run through the board.
"""

from __future__ import annotations

import coal
import numpy as np
import pytest

import optik
from optik.collision import proximity
from optik.geometry import Box, Cylinder, Plane, Sphere
from optik.limits import CollisionLimit

from .conftest import erd_robots_dir
from .test_cstep_collision import _same_last, make, python_only, states, target

ROBOTS = erd_robots_dir()
needs_erd = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data not installed")
needs_ext = pytest.mark.skipif(optik.build.backend() != "extension",
                               reason="the C step runs on the extension backend")
DT = 0.01
QC = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


def _coal_request():
    req = coal.DistanceRequest()
    req.gjk_tolerance = 1e-12
    req.epa_tolerance = 1e-12
    return req, coal.DistanceResult()


def _frame_along(z):
    """A rotation whose third column is the unit vector ``z``."""
    x = np.cross(z, [1.0, 0.0, 0.0])
    if np.linalg.norm(x) < 1e-3:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _coal_capsule_box(a, b, r, box):
    """coal's signed distance, witness points and normal of the capsule [a, b], r to box."""
    req, res = _coal_request()
    L = float(np.linalg.norm(b - a))
    T = box._pose
    d = coal.distance(coal.Capsule(r, L), coal.Transform3s(_frame_along((b - a) / L),
                                                           0.5 * (a + b)),
                      coal.Box(*box.size), coal.Transform3s(T[:3, :3].copy(), T[:3, 3].copy()),
                      req, res)
    return d, res.getNearestPoint1().copy(), res.getNearestPoint2().copy(), res.normal.copy()


def _random_box(rng):
    T = np.eye(4)
    T[:3, :3] = optik.spatial.exp_so3(rng.normal(size=3))
    T[:3, 3] = rng.normal(0.0, 0.1, 3)
    return Box(rng.uniform(0.02, 0.4, 3), T)


def _random_capsule(rng, box, along=0.15):
    """A capsule near ``box``: apart, touching and penetrating ones; long and 1 um short
    (a ball's capsule), a fraction ``along`` along a face of the box (a witness point not
    unique)."""
    c = rng.normal(0.0, 0.2, 3)
    ax = rng.normal(size=3)
    if rng.uniform() < along:  # parallel to a face of the box
        R = box._pose[:3, :3]
        ax = ax - (ax @ R[:, rng.integers(3)]) * R[:, rng.integers(3)]
    ax /= np.linalg.norm(ax)
    L = 1e-6 if rng.uniform() < 0.2 else rng.uniform(0.01, 0.4)
    return c - 0.5 * L * ax, c + 0.5 * L * ax, rng.uniform(0.005, 0.08)


def _on_box(p, box, tol):
    """Whether ``p`` lies on the surface of ``box`` (within ``tol``)."""
    x = box._pose[:3, :3].T @ (p - box._pose[:3, 3])
    h = 0.5 * box.size
    return bool(np.all(np.abs(x) <= h + tol) and np.min(h - np.abs(x)) <= tol)


def _on_capsule(p, a, b, r, tol):
    u = b - a
    t = np.clip((p - a) @ u / (u @ u), 0.0, 1.0)
    return abs(np.linalg.norm(p - a - t * u) - r) <= tol


def test_capsule_box_distance_witness_points_and_normal_are_coals():
    """Seeded random poses, apart and penetrating: the distance to 1e-9 of coal's (signed:
    minus its depth when they intersect), the witness points and the normal to 1e-9 where
    they are unique; on the shapes, ``point_box - point_capsule = d n`` always."""
    rng = np.random.default_rng(2026)
    seen = {"apart": 0, "penetrating": 0, "ball": 0, "along a face": 0}
    for _ in range(1500):
        box = _random_box(rng)
        a, b, r = _random_capsule(rng, box)
        d, pa, pb, n = proximity.capsule_box_distance(a, b, r, box)
        dc, ca_, cb_, nc = _coal_capsule_box(a, b, r, box)
        assert abs(d - dc) <= 1e-9, (a, b, r, d, dc)
        assert abs(np.linalg.norm(n) - 1.0) <= 1e-12
        np.testing.assert_allclose(pb - pa, d * n, rtol=0, atol=1e-12)
        assert _on_box(pb, box, 1e-9) and _on_capsule(pa, a, b, r, 1e-9)
        R = box._pose[:3, :3]
        along = np.abs(R.T @ (b - a)).min() < 1e-9 * np.linalg.norm(b - a)
        if not along:  # (unique witness points)
            assert np.abs(pa - ca_).max() <= 1e-9 and np.abs(pb - cb_).max() <= 1e-9
            assert np.abs(n - nc).max() <= 1e-9
        seen["penetrating" if dc < 0 else "apart"] += 1
        seen["ball"] += np.linalg.norm(b - a) < 1e-5
        seen["along a face"] += along
    assert min(seen.values()) >= 50, seen


def test_ball_box_distance_is_coals():
    """A capsule's end ball against a box (the rows' ``ball_box``): coal's signed distance."""
    rng = np.random.default_rng(7)
    f = proximity._gradient_helper("ball_box")
    req, res = _coal_request()
    inside = 0
    for _ in range(400):
        box = _random_box(rng)
        x, r = rng.normal(0.0, 0.2, 3), rng.uniform(0.005, 0.08)
        v = float(f(x, r, proximity.obstacle_parameters(box)[1])[0])
        T = box._pose
        res.clear()
        dc = coal.distance(coal.Sphere(r), coal.Transform3s(np.eye(3), x), coal.Box(*box.size),
                           coal.Transform3s(T[:3, :3].copy(), T[:3, 3].copy()), req, res)
        assert abs(v - dc) <= 1e-9
        inside += v < -r
    assert inside >= 10


def _fd(fun, x, h=1e-7):
    return np.array([(fun(x + h * e) - fun(x - h * e)) / (2 * h) for e in np.eye(x.size)])


def test_capsule_box_gradient_is_the_derivative_of_coals_distance():
    """The rows' gradient in the capsule's ends, ``-(1 - t) n`` and ``-t n``: central
    differences of coal's distance (apart and penetrating; random poses, where the distance
    is differentiable)."""
    rng = np.random.default_rng(11)
    f = proximity._gradient_helper("capsule_box_exact")
    kinds = {"apart": 0, "penetrating": 0}
    for _ in range(300):
        box = _random_box(rng)
        a, b, r = _random_capsule(rng, box, along=0.0)
        if np.linalg.norm(b - a) < 1e-3:
            continue  # (a ball: its row is the end balls')
        v, g = f(a, b, r, proximity.obstacle_parameters(box)[1])
        g = np.array(g).reshape(6)
        fd = _fd(lambda x, r=r, box=box: _coal_capsule_box(x[:3], x[3:], r, box)[0],
                 np.concatenate([a, b]))
        assert np.abs(fd - g).max() <= 1e-6, (a, b, r, box, fd, g)
        kinds["penetrating" if float(v) < 0 else "apart"] += 1
    assert min(kinds.values()) >= 30, kinds


# ------------------------------------------------------------------------ the Panda's rows
@pytest.fixture(scope="module")
def robot():
    P_ = ROBOTS / "panda_description"
    return optik.Robot.from_urdf(P_ / "urdf" / "panda_collision.urdf", "panda_link0",
                                 "panda_hand_tcp", srdf=P_ / "srdf" / "panda.srdf")


def board_scene(post=False):
    box = np.eye(4)
    box[:3, :3] = optik.spatial.exp_so3([0.0, 0.1, 0.4])
    box[:3, 3] = [0.45, 0.0, 0.30]
    objs = [Plane(offset=0.0, allow=["panda_link0", "panda_link1"], name="floor"),
            Box([0.3, 0.3, 0.03], box, name="board"),
            Sphere(0.06, center=[0.35, -0.25, 0.45], name="ball")]
    if post:  # (a cylinder: not measured exactly by the capsule rows)
        T = np.eye(4)
        T[:3, 3] = [0.3, 0.2, 0.25]
        objs.append(Cylinder(0.03, 0.5, T, name="post"))
    return optik.Scene(objs)


@needs_erd
def test_board_pairs_rows_are_the_derivative_of_coals_distance(robot):
    """The rows of the board's capsule pairs (geometry="exact"): each one the derivative in
    q of coal's distance of that capsule to the board (central differences); the smallest
    bound per body pair coal's distance of the link (within the URDF's rounding)."""
    sc = board_scene()
    px = proximity.Proximity(robot, sc)
    board = sc[1]
    assert px.capsule_exact.all()
    pair, ends, _ = px.capsule_pairs()
    boards = np.array([px.pairs[p][1] == "board" for p in pair.tolist()])
    segs = ends[:, 1] >= 0  # (capsules, not end balls)
    E_of = _capsule_ends(robot, px)
    rng = np.random.default_rng(5)
    checked = 0
    for q in QC + rng.normal(0.0, 0.5, (12, robot.dof)):
        act, bound, rows = px.capsule_rows(q, 0.3)
        for k, cp in enumerate(act.tolist()):
            if not (boards[cp] and segs[cp]):
                continue
            e0, e1 = ends[cp, 0], ends[cp, 1]
            r = E_of(q)[2][e0]

            def dist(x, e0=e0, e1=e1, r=r):
                E = E_of(x)[0]
                return _coal_capsule_box(E[e0], E[e1], r, board)[0]

            assert abs(dist(q) - bound[k]) <= 1e-9
            fd = _fd(dist, q, 1e-7)
            assert np.abs(fd - rows[k]).max() <= 1e-6 * max(1.0, np.abs(fd).max()), (q, cp)
            checked += 1
        best = np.full(len(px.pairs), np.inf)
        np.minimum.at(best, pair[act], bound)
        exact = robot.distances(q, sc)
        by_name = {tuple(p): d for p, d in zip(exact.pairs, exact.distance, strict=True)}
        for i, p in enumerate(px.pairs):
            if p[1] == "board" and by_name[tuple(p)] < 0.3:
                # (penetrating, a capsule's depth can exceed that of each of its shapes)
                assert best[i] <= by_name[tuple(p)] + 1e-9
                assert by_name[tuple(p)] < 0 or by_name[tuple(p)] - best[i] <= 2e-4
    assert checked >= 10


def _capsule_ends(robot, px):
    """``q -> (E (n_ends, 3) the capsules' ends, world; frames; radius per end)``."""
    caps = [(li, e0, e1, r) for li, cs in enumerate(px._link_caps) for e0, e1, r in cs]
    radius = np.array([r for *_, r in caps for _ in (0, 1)])

    def of(q):
        E = []
        for li, e0, e1, _ in caps:
            T = robot.fk(q, robot.collision[px.links[li]].frame)
            E += [T[:3, :3] @ e0 + T[:3, 3], T[:3, :3] @ e1 + T[:3, 3]]
        return np.array(E), None, radius
    return of


@needs_erd
@needs_ext
def test_steps_with_the_board_near_are_solved_in_c_as_the_python_step(robot):
    """geometry="exact" with the board near: every step in C (none handed to Python), its
    answer 1e-12 of the Python step's (the same rows, CollisionLimit._exact_rows), ``last``
    the same pairs and bounds."""
    a, la = make(robot, "exact", sc=board_scene())
    b, lb = make(robot, "exact", sc=board_scene())
    python_only(b)
    qs, rng = states(robot, 60, 3)
    board_near = 0
    for q in qs:
        a.tasks[0].target = b.tasks[0].target = target(robot, q, rng)
        v_c = a._cstep[5](a, q, DT)
        try:
            v_p = b.step(q, DT)
        except optik.InfeasibleStepError:  # (a start in collision the step cannot leave)
            assert v_c is None
            continue
        assert v_c is not None and np.abs(v_c - v_p).max() <= 1e-12 * max(
            1.0, float(np.abs(v_p).max()))
        _same_last(la, lb)
        board_near += la.last is not None and any(
            la.proximity.pairs[p][1] == "board" for p in la.last.pair.tolist())
    assert board_near >= 5


@needs_erd
@needs_ext
def test_a_run_through_the_board_stays_in_c_and_keeps_the_margin_by_coal(robot):
    """The benchmark's path down through the board: every step solved by the compiled step
    (the board's steps too), the exact minimum distance (coal) never below margin - 1 mm."""
    sc = board_scene()
    ik, lim = make(robot, "exact", sc=sc)
    T0 = robot.fk(QC)
    way = np.array([T0[:3, 3], [0.45, 0.0, 0.15], [0.40, -0.30, 0.40]])
    q = QC.copy()
    dmin, board_steps = np.inf, 0
    for i in range(len(way) - 1):
        for k in range(50):
            s = 0.5 - 0.5 * np.cos(np.pi * (k + 1) / 50)
            T = T0.copy()
            T[:3, 3] = (1 - s) * way[i] + s * way[i + 1]
            ik.tasks[0].target = T
            v = ik._cstep[5](ik, q, DT)
            assert v is not None  # never the Python path
            board_steps += lim.last is not None and any(
                lim.proximity.pairs[p][1] == "board" for p in lim.last.pair.tolist())
            q = q + DT * v
            dmin = min(dmin, robot.distances(q, sc).min_distance)
    assert dmin >= 0.01 - 1e-3
    assert board_steps >= 20


@needs_erd
def test_mixed_near_pairs_evaluate_the_jacobians_once(robot):
    """A cylinder obstacle (coal's rows) and capsule-exact pairs near at once: the rows of
    _exact_rows are those of the two parts evaluated on their own (1e-12), and the frames'
    Jacobians come from the capsule rows' call alone (shape_kinematics not called)."""
    sc = board_scene(post=True)
    lim = CollisionLimit(sc, margin=0.01, influence=0.3)
    lim._bind(robot)
    px = lim.proximity
    exact = px.capsule_exact
    assert exact.any() and not exact.all()
    screen = px.screen_function()
    rng = np.random.default_rng(9)
    mixed = 0
    for q in QC + rng.normal(0.0, 0.4, (20, robot.dof)):
        lower = np.asarray(screen(q, lim._params)).reshape(-1)
        near = lower < lim.influence
        if not ((near & exact).any() and (near & ~exact).any()):
            continue
        act, bound, rows = px.capsule_rows(q, lim.influence, lim._params)
        keep = exact[px.capsule_pairs()[0][act]]
        dn, dr = px.distance_rows(q, np.where(exact, np.inf, lower), lim.influence,
                                  parameters=lim._params)
        kin, px.shape_kinematics = px.shape_kinematics, None  # (must not be called)
        try:
            got, grows = lim._exact_rows(px, q, lower)
        finally:
            px.shape_kinematics = kin
        k = int(keep.sum())
        np.testing.assert_allclose(got.distance, np.concatenate([bound[keep], dn.distance]),
                                   rtol=0, atol=1e-15)
        np.testing.assert_allclose(grows, np.concatenate([rows[keep], dr]), rtol=0,
                                   atol=1e-12)
        assert len(got) == k + len(dn)
        mixed += len(dn) > 0
    assert mixed >= 3
