"""Configuration-dependent rows of the per-step QP: Cartesian barriers and collision avoidance.

Oracles: finite differences of the constraint functions and of coal's exact distances; coal
(``robot.distances``) along every trajectory for "never a penetration"; the NLP's own check
(``Constraint.violation``) for the barriers; DAQP feasibility for the conflicting rows named.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import optik
from optik.collision.proximity import Proximity
from optik.constraints import AxisCone, Gaze, HalfSpace, PositionBall, PositionBox
from optik.geometry import Box, Capsule, Cylinder, Plane, Sphere
from optik.limits import Barrier, CollisionLimit, JointPositionLimit, JointVelocityLimit
from optik.solvers.differential import InfeasibleStepError
from optik.spatial import exp_so3, make_transform

from .conftest import SLOW, erd_robots_dir

PANDA = optik.robots.load("panda")
Q0 = np.array([0.1, -0.3, 0.2, -2.0, 0.1, 1.8, 0.8])
DT = 0.01
ROBOTS = erd_robots_dir()
needs_erd = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data not installed")


def joint_limits():
    return [JointPositionLimit(), JointVelocityLimit()]


def run(ik, q, steps, dt=DT, each=None):
    q = q.copy()
    for _ in range(steps):
        q = q + dt * ik.step(q, dt)
        if each is not None:
            each(q)
    return q


# ------------------------------------------------------------------------------ barriers
def frame_toward(offset, q=Q0, gain=10.0):
    T = PANDA.fk(q).copy()
    T[:3, 3] += offset
    return optik.FrameTask(T, gain=gain)


def test_box_barrier_stops_at_the_wall_and_slides_along_it():
    p0 = PANDA.fk(Q0)[:3, 3]
    box = PositionBox(p0 - 0.1, p0 + np.array([0.05, 0.1, 0.1]))
    target = np.array([0.2, 0.05, -0.03])  # beyond the +x wall, inside in y and z
    frame = frame_toward(target)
    ik = optik.DiffIK(PANDA, [frame, optik.PostureTask(Q0, weight=1e-3)],
                      limits=[*joint_limits(), Barrier(box)])
    past = []
    q = run(ik, Q0, 400, each=lambda q: past.append(PANDA.fk(q)[0, 3] - box.upper[0]))
    p = PANDA.fk(q)[:3, 3]
    assert max(past) <= 1e-3  # at most 1 mm past the wall, ever
    assert abs(p[0] - box.upper[0]) <= 1e-3  # it stopped at the wall ...
    assert np.allclose(p[1:] - p0[1:], target[1:], atol=1e-3)  # ... and slid to the target
    assert box.violation(PANDA, q) <= 1e-3
    res = ik.solve_step(q, DT)
    assert any("Barrier(PositionBox) row 0 <=" in n for n in res.active_limits)


@pytest.mark.parametrize("make", [
    lambda p0: PositionBall(p0 + np.array([0.05, 0.0, 0.0]), 0.08),
    lambda p0: HalfSpace([0.0, 0.0, 1.0], p0[2] + 0.02, points=[(None, (0.0, 0.0, 0.0))]),
    lambda p0: HalfSpace([1.0, 0.2, 0.0], float(np.dot([1.0, 0.2, 0.0], p0)) / np.hypot(1, 0.2)
                         + 0.03, points=[(None, (0, 0, 0)), ("link7", (0, 0, 0))]),
], ids=["ball", "half-space", "half-space, two points"])
def test_position_barriers_keep_the_nlp_condition(make):
    p0 = PANDA.fk(Q0)[:3, 3]
    con = make(p0)
    ik = optik.DiffIK(PANDA, [frame_toward([0.2, -0.1, 0.15]),
                              optik.PostureTask(Q0, weight=1e-3)],
                      limits=[*joint_limits(), Barrier(con, gain=0.5)])
    worst = []
    run(ik, Q0, 300, each=lambda q: worst.append(con.violation(PANDA, q)))
    assert max(worst) <= 1e-3


@pytest.mark.parametrize("make, bound", [
    (lambda R: AxisCone([0, 0, 1], R[:, 2], np.radians(10)), np.radians(10)),
    (lambda R: Gaze([0, 0, 1], [0.6, 0.1, 0.0], max_angle=np.radians(15)), np.radians(15)),
], ids=["axis cone", "gaze cone"])
def test_angular_barriers_keep_the_cone(make, bound):
    R0 = PANDA.fk(Q0)[:3, :3]
    con = make(R0)
    T = PANDA.fk(Q0).copy()
    T[:3, :3] = exp_so3([0.0, 0.9, 0.0]) @ R0  # tilted far outside the cone
    T[:3, 3] += [0.05, 0.05, -0.1]
    frame = optik.FrameTask(T, gain=10.0)
    start = Q0
    if isinstance(con, Gaze):  # start inside the gaze cone
        inner = Gaze(con.axis, con.point, max_angle=0.5 * con.max_angle)
        start = optik.solve(PANDA, None, method="nlp", q0=Q0, constraints=[inner], seed=0).q
    ik = optik.DiffIK(PANDA, [frame, optik.PostureTask(start, weight=1e-3)],
                      limits=[*joint_limits(), Barrier(con)])
    assert con.violation(PANDA, start) <= 1e-9
    worst = []
    run(ik, start, 300, each=lambda q: worst.append(con.violation(PANDA, q)))
    assert max(worst) <= 2e-3  # [rad]


def test_the_same_constraint_serves_the_nlp_exactly_and_the_qp_as_a_barrier():
    p0 = PANDA.fk(Q0)[:3, 3]
    box = PositionBox(p0 - 0.05, p0 + 0.05)
    T = PANDA.fk(Q0).copy()
    T[:3, 3] += [0.2, 0.0, 0.0]
    res = optik.solve(PANDA, T[:3, 3], method="nlp", q0=Q0, constraints=[box], seed=0)
    assert box.violation(PANDA, res.q) <= 1e-6  # the NLP: exact
    ik = optik.DiffIK(PANDA, [optik.FrameTask(T[:3, 3], gain=10.0),
                              optik.PostureTask(Q0, weight=1e-3)],
                      limits=[*joint_limits(), Barrier(box)])
    q = run(ik, Q0, 300)
    assert box.violation(PANDA, q) <= 1e-3  # the QP: at the wall
    # both end at the wall nearest the target
    assert abs(PANDA.fk(q)[0, 3] - PANDA.fk(res.q)[0, 3]) <= 2e-3


def test_barrier_rows_are_the_linearized_condition():
    """G = -d(g - lbg)/dq (and +dg/dq for an upper bound), h = gain (margin) / dt: vs FD."""
    c = PANDA.fk(Q0)[:3, 3] + [0.02, 0.0, 0.0]
    ball = PositionBall(c, 0.1)
    bar = Barrier(ball, gain=0.4)
    q = Q0 + 0.05
    ineq = bar.inequalities(PANDA, q, DT)
    assert ineq.G.shape == (1, 7)  # |p - c|^2 <= r^2: one finite bound

    def g(x):
        d = PANDA.fk(x)[:3, 3] - c
        return float(d @ d)

    eps = 1e-6
    grad = np.array([(g(q + eps * e) - g(q - eps * e)) / (2 * eps) for e in np.eye(7)])
    assert np.allclose(ineq.G[0], grad, atol=1e-6)
    assert ineq.h[0] == pytest.approx(0.4 / DT * (0.1 ** 2 - g(q)), rel=1e-9)
    # the position level: the increment form, gain * margin
    assert bar.inequalities(PANDA, q, None).h[0] == pytest.approx(0.4 * (0.01 - g(q)))
    assert bar.labels() == ["Barrier(PositionBall) row 0 <= 0.01"]


def test_user_barrier_from_casadi_derived_once_and_retargeted_without_rebuild():
    zmin = PANDA.fk(Q0)[2, 3] - 0.05

    def above(q):  # h(q) = z(q) - zmin >= 0, written in CasADi by the user
        return PANDA.function("fk").function(q)[2, 3] - zmin

    bar = Barrier(above)
    frame = frame_toward([0.0, 0.1, -0.3])
    ik = optik.DiffIK(PANDA, [frame, optik.PostureTask(Q0, weight=1e-3)],
                      limits=[*joint_limits(), bar])
    zs = []
    q = run(ik, Q0, 250, each=lambda q: zs.append(PANDA.fk(q)[2, 3]))
    assert min(zs) >= zmin - 1e-3
    assert PANDA.fk(q)[2, 3] == pytest.approx(zmin, abs=1e-3)
    builds = ik.builds
    frame.target = PANDA.fk(q + 0.1)
    run(ik, q, 20)
    assert ik.builds == builds  # nothing rebuilt: the Jacobian was derived once
    # a box whose corners move: bounds are read at every step, nothing rebuilt either
    box = PositionBox(PANDA.fk(Q0)[:3, 3] - 0.1, PANDA.fk(Q0)[:3, 3] + 0.1)
    ik.limits = [*joint_limits(), Barrier(box)]
    b0 = ik.builds
    for _ in range(5):
        box.upper = box.upper + 0.01
        ik.step(Q0, DT)
    assert ik.builds == b0


def test_infeasible_combination_names_the_conflicting_rows():
    p0 = PANDA.fk(Q0)[:3, 3]
    box = PositionBox(p0 - 0.05, p0 + 0.05)
    far = p0 + np.array([0.3, 0.0, 0.0])
    ik = optik.DiffIK(PANDA, [optik.PostureTask(Q0, weight=1e-3)],
                      equality=[optik.FrameTask(far, gain=10.0)],
                      limits=[JointVelocityLimit(), Barrier(box, gain=0.1)])
    with pytest.raises(InfeasibleStepError) as err:
        ik.step(Q0, DT)
    conflict = err.value.result.conflict
    assert any(c.startswith("Barrier(PositionBox) row 0 <=") for c in conflict)
    assert any(c.startswith("equality[0] (FrameTask)") for c in conflict)
    assert "conflicting constraints" in str(err.value)
    # two barriers that cannot hold together (disjoint half-spaces), no hard task
    lo = HalfSpace([1, 0, 0], p0[0] - 0.1, points=[(None, (0, 0, 0))])
    hi = HalfSpace([-1, 0, 0], -(p0[0] + 0.1), points=[(None, (0, 0, 0))])
    ik = optik.DiffIK(PANDA, [optik.PostureTask(Q0, weight=1e-3)],
                      limits=[Barrier(lo, name="left"), Barrier(hi, name="right")])
    res = ik.solve_step(Q0, DT)
    assert not res.found and res.status == "infeasible"
    assert sorted(c.split(" ")[0] for c in res.conflict) == ["left", "right"]


def test_barrier_refuses_junk():
    with pytest.raises(optik.InvalidInputError, match="Constraint"):
        Barrier(3.0)
    with pytest.raises(optik.InvalidInputError, match="gain"):
        Barrier(PositionBall([0, 0, 0.5], 0.1), gain=2.0)


# ------------------------------------------------------------------------------ collision
def panda_collision(**kw):
    P = ROBOTS / "panda_description"
    return optik.Robot.from_urdf(P / "urdf" / "panda_collision.urdf", "panda_link0",
                                 "panda_hand_tcp", srdf=P / "srdf" / "panda.srdf", **kw)


@pytest.fixture(scope="module")
def robot():
    if ROBOTS is None:
        pytest.skip("example-robot-data not installed")
    return panda_collision()


FLOOR = Plane(offset=0.0, name="floor", allow=["panda_link0", "panda_link1"])
QC = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


def scene_of(*objects):
    return optik.Scene([FLOOR, *objects])


def track_line(robot, scene, start, goal, steps, *, limit=None, q0=QC, dt=DT, **ik_kw):
    """A frame task retargeted along a straight line; returns q's and exact min distances."""
    T0 = robot.fk(q0)
    frame = optik.FrameTask(T0, gain=10.0)
    lim = limit or CollisionLimit(scene, margin=0.01, influence=0.05)
    ik = optik.DiffIK(robot, [frame, optik.PostureTask(q0, weight=1e-3)],
                      limits=[*joint_limits(), lim], **ik_kw)
    q = q0.copy()
    qs, dmin = [q], [robot.distances(q, scene).min_distance]
    for k in range(steps):
        s = min(1.0, (k + 1) / (0.7 * steps))
        T = T0.copy()
        T[:3, 3] = (1 - s) * np.asarray(start) + s * np.asarray(goal)
        frame.target = T
        q = q + dt * ik.step(q, dt)
        qs.append(q)
        dmin.append(robot.distances(q, scene).min_distance)
    return np.array(qs), np.array(dmin), ik


@needs_erd
def test_witness_point_jacobian_is_the_derivative_of_the_exact_distance(robot):
    scene = scene_of(Box([0.4, 0.6, 0.04], make_transform(exp_so3([0.1, 0.2, 0.0]),
                                                          [0.55, 0.0, 0.2]), name="table"),
                     Sphere(0.06, center=[0.35, 0.3, 0.5], name="ball"),
                     Capsule(0.04, 0.3, make_transform(exp_so3([1.2, 0, 0]),
                                                       [0.3, -0.3, 0.6]), name="bar"),
                     Cylinder(0.05, 0.3, [-0.3, 0.3, 0.5], name="post"))
    px = Proximity(robot, scene)
    rng = np.random.default_rng(3)
    checked = 0
    for q in robot.random_configurations(40, rng=rng):
        near, rows = px.distance_rows(q, None, 0.4)
        apart = near.distance > 5e-3
        if not apart.any():
            continue

        def dist(x, near=near):
            n2 = px.near(x, None, 10.0)
            m = dict(zip(n2.item.tolist(), n2.distance.tolist(), strict=True))
            return np.array([m[i] for i in near.item.tolist()])

        h = 1e-4  # (coal's GJK meets distances to ~1e-9 m: a smaller step is noise)
        fd = np.stack([(dist(q + h * e) - dist(q - h * e)) / (2 * h) for e in np.eye(7)],
                      axis=1)
        err = np.abs(fd - rows)[apart]
        assert err.max() <= 2e-4, (err.max(), np.array(px.pairs)[near.pair[apart]])
        checked += int(apart.sum())
        if checked > 150:
            break
    assert checked > 50


@needs_erd
@pytest.mark.parametrize("geometry", ["exact", "spheres"])
def test_screen_is_a_lower_bound_and_lets_every_near_pair_through(robot, geometry):
    scene = scene_of(Box([0.6, 1.0, 0.04], make_transform(exp_so3([0.1, 0.2, 0.3]),
                                                          [0.6, 0.0, 0.3]), name="table"),
                     Sphere(0.06, center=[0.4, 0.25, 0.55], name="ball"),
                     Cylinder(0.05, 0.4, [-0.3, 0.3, 0.5], name="post"),
                     Capsule(0.04, 0.3, make_transform(exp_so3([1.2, 0, 0]),
                                                       [0.3, -0.3, 0.6]), name="bar"))
    px = Proximity(robot, scene, geometry=geometry)
    screen = px.screen_function()
    p = px.screen_parameters()
    for q in robot.random_configurations(60, rng=11):
        lb = screen(q, p)[0]
        ex = robot.distances(q, scene)
        assert ex.pairs == px.pairs
        assert np.all(lb <= np.maximum(ex.distance, 0.0) + 1e-9)
        near = px.near(q, lb, 0.05)
        for i in np.flatnonzero(ex.distance < 0.05):
            assert i in near.pair
        if geometry == "spheres":  # the balls contain the links: never farther
            for i in set(near.pair.tolist()):
                d = near.distance[near.pair == i].min()
                assert d <= max(ex.distance[i], 0.0) + 1e-9


def random_scene(rng):
    """Obstacles in front of the Panda near the line the tool follows."""
    objs = []
    for k in range(int(rng.integers(1, 4))):
        c = np.array([rng.uniform(0.35, 0.6), rng.uniform(-0.25, 0.25), rng.uniform(0.2, 0.6)])
        kind = rng.integers(3)
        if kind == 0:
            objs.append(Sphere(rng.uniform(0.03, 0.08), center=c, name=f"o{k}"))
        elif kind == 1:
            objs.append(Box(rng.uniform(0.04, 0.15, 3), make_transform(
                exp_so3(rng.normal(size=3) * 0.5), c), name=f"o{k}"))
        else:
            objs.append(Capsule(rng.uniform(0.02, 0.05), rng.uniform(0.1, 0.3), make_transform(
                exp_so3(rng.normal(size=3)), c), name=f"o{k}"))
    return scene_of(*objs)


@needs_erd
@pytest.mark.parametrize("seed", range(12 if SLOW else 1))
def test_no_penetration_on_random_obstacle_scenes(robot, seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        scene = random_scene(rng)
        if robot.distances(QC, scene).min_distance > 0.02:
            break
    start = robot.fk(QC)[:3, 3]
    goal = np.array([rng.uniform(0.35, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(0.15, 0.6)])
    _, dmin, _ = track_line(robot, scene, start, goal, 150)
    assert dmin.min() >= 0.01 - 1e-3, (seed, dmin.min())


def library_loads(monkeypatch):
    """The libraries built (compiled, or loaded from the cache) from now on: their paths.

    Every library new to this process goes through the build layer's one load; one it
    already has is not loaded again. A new scene's own library would show here however
    warm the cache directory is.
    """
    from optik.build import _library

    loads = []
    load = _library._load_verified

    def counted(path, *args, **kw):
        loads.append(path.name)
        return load(path, *args, **kw)

    monkeypatch.setattr(_library, "_load_verified", counted)
    return loads


@needs_erd
def test_a_new_scene_builds_nothing(robot, monkeypatch):
    """Issue 22: a CollisionLimit's compiled step and rows serve every scene of at most
    Proximity.slots objects. Once scene A ran, scene B -- resized, one more obstacle of
    another kind, other kinds and allowed links, A's own limit given B -- builds no
    library; its steps are those of a DiffIK built for B alone and of the Python step
    (the twin without the C step), to the bit, and keep the margin by coal."""
    from .test_cstep_collision import python_only

    start = robot.fk(QC)[:3, 3]
    goal = start + np.array([0.0, 0.0, -0.3])
    low = start + np.array([0.0, 0.0, -0.17])

    def limit(sc):
        return CollisionLimit(sc, margin=0.01, influence=0.05, geometry="capsules")

    A = scene_of(Sphere(0.05, center=low, name="ball"))
    lim_a = limit(A)
    _, _, ik_a = track_line(robot, A, start, goal, 30, limit=lim_a)  # (everything built)
    loads = library_loads(monkeypatch)
    scenes = [scene_of(Sphere(0.07, center=low, name="ball")),
              scene_of(Sphere(0.05, center=low, name="ball"),
                       Box([0.12, 0.12, 0.06], low + np.array([0.12, 0.0, 0.02]), name="block")),
              optik.Scene([Plane(offset=-0.2, name="ground", allow=["panda_link0"]),
                           Capsule(0.03, 0.3, make_transform(exp_so3([np.pi / 2, 0.0, 0.0]),
                                                             low), name="bar")])]
    runs = []
    for B in scenes:
        lim = limit(B)
        qs, dmin, ik = track_line(robot, B, start, goal, 150, limit=lim)
        assert dmin.min() >= 0.01 - 1e-3
        runs.append((B, qs, ik, lim))
    lim_a.scene = scenes[1]  # (another structure: A's DiffIK rebuilt, nothing compiled)
    ik_a.step(QC, DT)
    assert loads == []
    for B, qs, ik, lim in runs:  # (the twin's Python screen is compiled per scene: after)
        twin = python_only(optik.DiffIK(robot, ik.tasks, limits=[*joint_limits(), limit(B)]))
        near = 0
        for q in qs[::5]:
            v = ik.step(q, DT)
            near += lim.last is not None
            assert np.array_equal(v, twin.step(q, DT))
            if B is scenes[1]:
                assert np.array_equal(v, ik_a.step(q, DT))
        assert near >= 3  # (rows were in the QP)


@needs_erd
def test_rows_come_and_go_without_a_rebuild_and_far_away_nothing_changes(robot):
    start = robot.fk(QC)[:3, 3]
    scene = scene_of(Sphere(0.05, center=start + np.array([0.0, 0.0, -0.17]), name="ball"))
    qs, dmin, ik = track_line(robot, scene, start, start + np.array([0.0, 0.0, -0.3]), 200)
    assert dmin.min() >= 0.009
    builds = ik.builds
    counts = []
    for q in qs[::10]:
        res = ik.solve_step(q, DT)
        counts.append(sum(n.startswith("CollisionLimit") for n in res.constraints.labels or ()))
    assert max(counts) > 0 and min(counts) == 0  # rows appeared and disappeared
    assert ik.builds == builds
    # far from everything the step is today's step, to the bit
    far = optik.Scene([Sphere(0.05, center=[-2.0, 2.0, 2.0], name="ball")])
    lim = CollisionLimit(far, self_collision=False)
    T = robot.fk(QC + 0.1)
    plain = optik.DiffIK(robot, [optik.FrameTask(T), optik.PostureTask(QC, weight=1e-3)])
    with_cl = optik.DiffIK(robot, [optik.FrameTask(T), optik.PostureTask(QC, weight=1e-3)],
                           limits=[*joint_limits(), lim])
    assert np.array_equal(plain.step(QC, DT), with_cl.step(QC, DT))
    assert lim.last is None


@needs_erd
@pytest.mark.parametrize("geometry", ["exact", "capsules"])
def test_self_collision_stops_at_the_margin(robot, geometry):
    # the hand driven toward the robot's own base column, nearly parallel to link 2 at the
    # end (one capsule row alone, its witness point jumping end to end, let it 1.2 mm in)
    start = robot.fk(QC)[:3, 3]
    _, dmin, _ = track_line(robot, None, start, [0.05, 0.05, 0.35], 250,
                             limit=CollisionLimit(None, margin=0.02, influence=0.06,
                                                  geometry=geometry))
    assert dmin.min() >= 0.02 - 1e-3
    assert dmin.min() <= 0.03  # it did come close: the limit was at work


@needs_erd
@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
def test_other_backends_take_the_varying_rows(robot, backend):
    pytest.importorskip({"proxqp": "proxsuite", "quadprog": "quadprog"}[backend])
    scene = scene_of(Box([0.6, 1.0, 0.04], [0.6, 0.0, 0.2], name="table"))
    start = robot.fk(QC)[:3, 3]
    _, dmin, _ = track_line(robot, scene, start, [0.55, 0.0, 0.1], 150, backend=backend)
    assert dmin.min() >= 0.01 - 1e-3


@needs_erd
def test_damper_form_and_sphere_geometry(robot):
    scene = scene_of(Box([0.6, 1.0, 0.04], [0.6, 0.0, 0.2], name="table"))
    start = robot.fk(QC)[:3, 3]
    for lim in (CollisionLimit(scene, form="damper", gain=0.3),
                CollisionLimit(scene, geometry="spheres")):
        _, dmin, _ = track_line(robot, scene, start, [0.55, 0.0, 0.1], 150, limit=lim)
        assert dmin.min() >= 0.01 - 1e-3


@needs_erd
def test_collision_limit_evidence_and_scene_swap(robot):
    scene = scene_of(Box([0.6, 1.0, 0.04], [0.6, 0.0, 0.2], name="table"))
    lim = CollisionLimit(scene)
    qs, _, ik = track_line(robot, scene, robot.fk(QC)[:3, 3], [0.55, 0.0, 0.1], 150, limit=lim)
    res = ik.solve_step(qs[-1], DT)
    assert any("- table" in n for n in res.active_limits)
    assert lim.last is not None and (lim.last.distance < 0.05).all()
    # a scene of the same kinds and names: rebound, nothing rebuilt
    builds = ik.builds
    lim.scene = scene_of(Box([0.6, 1.0, 0.04], [0.6, 0.0, 0.15], name="table"))
    ik.step(qs[-1], DT)
    assert ik.builds == builds
    # another structure: rebuilt at the next step
    lim.scene = scene_of(Sphere(0.05, center=[0.5, 0.0, 0.2], name="ball"))
    ik.step(qs[-1], DT)
    assert ik.builds == builds + 1


def test_collision_limit_refuses_junk():
    with pytest.raises(optik.InvalidInputError, match="influence"):
        CollisionLimit(None, margin=0.05, influence=0.02)
    with pytest.raises(optik.InvalidInputError, match="form"):
        CollisionLimit(None, form="spring")
    with pytest.raises(optik.InvalidInputError, match="geometry"):
        CollisionLimit(None, geometry="mesh")
    with pytest.raises(optik.InvalidInputError, match="margin"):
        CollisionLimit(None, margin=-0.01)
    with pytest.raises(optik.NoCollisionGeometryError):
        optik.DiffIK(PANDA, [optik.PostureTask(Q0)], limits=[CollisionLimit(None)])


def test_symbolic_limit_expressions_compile_with_the_tasks():
    """The barrier's g and J come out of the DiffIK's one compiled call."""
    box = PositionBox(PANDA.fk(Q0)[:3, 3] - 0.1, PANDA.fk(Q0)[:3, 3] + 0.1)
    ik = optik.DiffIK(PANDA, [optik.PostureTask(Q0)], limits=[Barrier(box)])
    out = ik.evaluate(Q0)
    g, J = out[-2], out[-1]
    assert np.allclose(g, PANDA.fk(Q0)[:3, 3])
    assert np.allclose(J, PANDA.jacobian(Q0)[:3], atol=1e-12)
    assert isinstance(ca.SX, type)


# ------------------------------------------------------------------------------ capsule rows
def capsule_scene():
    return scene_of(Box([0.3, 0.3, 0.03], [0.45, 0.0, 0.30], name="board"),
                    Sphere(0.06, center=[0.35, -0.25, 0.45], name="ball"))


@needs_erd
def test_capsule_rows_are_the_gradient_of_lower_bounds_of_the_exact_distance(robot):
    """geometry="capsules": each row is d bound / dq (central differences) and each body
    pair's smallest capsule bound is at most coal's exact distance of that pair."""
    scene = capsule_scene()
    px = Proximity(robot, scene, geometry="capsules")
    rng = np.random.default_rng(4)
    for q in robot.random_configurations(3, rng=rng):
        act, bound, rows = px.capsule_rows(q, np.inf)
        h = 1e-6
        fd = np.array([(px.capsule_rows(q + h * e, np.inf)[1]
                        - px.capsule_rows(q - h * e, np.inf)[1]) / (2 * h)
                       for e in np.eye(robot.dof)]).T
        assert np.abs(fd - rows).max() < 1e-6
        best = np.full(len(px.pairs), np.inf)
        np.minimum.at(best, px.capsule_pairs()[0][act], bound)
        exact = robot.distances(q, scene)
        by_name = {tuple(p): d for p, d in zip(exact.pairs, exact.distance, strict=True)}
        for i, pair in enumerate(px.pairs):
            assert best[i] <= by_name[tuple(pair)] + 1e-9, pair


@needs_erd
def test_exact_pairs_measured_by_their_capsules_are_coals_distances(robot):
    """geometry="exact" takes the capsule rows for the pairs whose capsules are their shapes
    (the Panda's cylinder-and-balls links, against each other, the floor and a ball): there
    the smallest capsule bound is coal's exact distance (within the URDF's rounding, 0.1 mm,
    never above it); the board's pairs are among them (the exact capsule-box distance), a
    cylinder obstacle's are not (coal)."""
    scene = capsule_scene()
    px = Proximity(robot, scene)
    assert px.capsule_exact.all()
    post = Proximity(robot, scene_of(Cylinder(0.05, 0.4, make_transform(
        np.eye(3), [0.4, 0.3, 0.2]), name="post")))
    assert not any(post.capsule_exact[i] for i, p in enumerate(post.pairs) if p[1] == "post")
    worst = 0.0
    for q in robot.random_configurations(20, rng=np.random.default_rng(9)):
        act, bound, _ = px.capsule_rows(q, np.inf)
        best = np.full(len(px.pairs), np.inf)
        np.minimum.at(best, px.capsule_pairs()[0][act], bound)
        exact = robot.distances(q, scene)
        by_name = {tuple(p): d for p, d in zip(exact.pairs, exact.distance, strict=True)}
        for i in np.flatnonzero(px.capsule_exact):
            d = by_name[tuple(px.pairs[i])]
            assert best[i] <= d + 1e-9
            if d >= 0:  # (penetrating, a capsule's depth can exceed each of its shapes')
                worst = max(worst, d - best[i])
    assert worst <= 2e-4, worst
    # the rows' labels say which way each pair was measured
    lim = CollisionLimit(scene)
    qs, _, ik = track_line(robot, scene, robot.fk(QC)[:3, 3], [0.45, 0.0, 0.12], 120,
                           limit=lim)
    labels = ik.solve_step(qs[-1], DT).constraints.labels or ()
    assert any("(capsules)" in x for x in labels) or any("board (shapes" in x for x in labels)


@needs_erd
def test_capsule_geometry_keeps_the_margin_and_names_its_rows(robot):
    scene = capsule_scene()
    lim = CollisionLimit(scene, geometry="capsules")
    qs, dmin, ik = track_line(robot, scene, robot.fk(QC)[:3, 3], [0.45, 0.0, 0.12], 150,
                              limit=lim)
    assert dmin.min() >= 0.01 - 1e-3
    res = ik.solve_step(qs[-1], DT)
    assert any("capsule bound" in n for n in res.constraints.labels or ())


# ------------------------------------------------------------------------------ direction
@pytest.mark.parametrize("make", [lambda: optik.LookAtTask(PANDA.fk(Q0)[:3, 3] + [0.3, 0.2, -0.4]),
                                  lambda: optik.AxisAlignTask([0.3, -0.2, -1.0], axis=[1, 0, 0])])
def test_direction_task_jacobian_and_rank(make):
    task = make()
    e, J = task.evaluate(PANDA, Q0)
    h = 1e-6
    fd = np.array([-(task.evaluate(PANDA, Q0 + h * d)[0] - task.evaluate(PANDA, Q0 - h * d)[0])
                   / (2 * h) for d in np.eye(7)]).T
    assert J.shape == (2, 7) and np.abs(J - fd).max() < 1e-7
    assert np.linalg.matrix_rank(J, 1e-8) == 2
    assert abs(np.linalg.norm(e) - task.angle(PANDA, Q0)) < 1e-12


def test_direction_tasks_as_hard_equalities_and_the_roll_stays_free():
    point = PANDA.fk(Q0)[:3, 3] + [0.3, 0.2, -0.4]
    look = optik.LookAtTask(point, gain=5.0)
    ik = optik.DiffIK(PANDA, [optik.PostureTask(Q0, weight=1e-3)], equality=[look])
    q = run(ik, Q0, 300)
    T = PANDA.fk(q)
    ray = (point - T[:3, 3]) / np.linalg.norm(point - T[:3, 3])
    assert np.degrees(np.arccos(np.clip(T[:3, 2] @ ray, -1, 1))) < 0.05
    # the roll about the axis is free: a frame task's rotation about z is reached on top
    align = optik.AxisAlignTask([0.0, 0.0, -1.0], gain=5.0)
    R = exp_so3([0.0, 0.0, 0.6]) @ PANDA.fk(Q0)[:3, :3]
    goal = make_transform(R, PANDA.fk(Q0)[:3, 3])
    ik = optik.DiffIK(PANDA, [optik.FrameTask(goal, gain=5.0, weights=[1, 1, 1, 0, 0, 1])],
                      equality=[align])
    q = run(ik, Q0, 400)
    assert align.angle(PANDA, q) < 1e-3


# ------------------------------------------------------------------------------ acceleration
def test_acceleration_limit_step_to_step_braking_and_track_reports_it():
    from optik.limits import JointAccelerationLimit

    acc = JointAccelerationLimit(3.0)
    T = PANDA.fk(Q0).copy()
    T[:3, 3] += [0.25, 0.25, -0.25]
    ik = optik.DiffIK(PANDA, [optik.FrameTask(T, gain=30.0), optik.PostureTask(Q0, weight=1e-3)],
                      limits=[*joint_limits(), acc])
    res = ik.track(Q0, lambda t: T, DT, steps=150)
    a = res.qddot
    assert a.shape == res.qdot.shape and np.abs(a).max() <= 3.0 + 1e-6
    assert np.abs(a).max() > 2.9  # the limit was at work
    assert np.allclose(a[0], res.qdot[0] / DT)  # from rest
    assert np.allclose(ik.previous_velocity, res.qdot[-1])
    # braking: joint 0 driven at its upper limit at full speed stops inside it
    q = PANDA.upper - 0.05
    q[1:] = Q0[1:]
    brake = JointAccelerationLimit(3.0)
    post = optik.PostureTask(np.where(np.arange(7) == 0, PANDA.upper[0] + 1.0, Q0), weight=1.0)
    ik = optik.DiffIK(PANDA, [post], limits=[JointPositionLimit(gain=1.0), JointVelocityLimit(),
                                             brake])
    ik.previous_velocity = np.where(np.arange(7) == 0, 0.5, 0.0)
    v_prev = ik.previous_velocity
    for _ in range(200):
        v = ik.step(q, DT)
        assert np.abs(v - v_prev).max() <= 3.0 * DT + 1e-9
        q = q + DT * v
        v_prev = v
        assert q[0] <= PANDA.upper[0] + 1e-9
    assert abs(v[0]) < 1e-3  # stopped


def test_low_acceleration_and_joint_velocity_tasks():
    ref = np.linspace(-0.2, 0.2, 7)
    ik = optik.DiffIK(PANDA, [optik.JointVelocityTask(ref)], limits=[])
    assert np.allclose(ik.step(Q0, DT), ref, atol=1e-9)
    T = PANDA.fk(Q0).copy()
    T[:3, 3] += [0.2, 0.0, 0.0]
    plain = optik.DiffIK(PANDA, [optik.FrameTask(T, gain=30.0)])
    smooth = optik.DiffIK(PANDA, [optik.FrameTask(T, gain=30.0),
                                  optik.LowAccelerationTask(weight=3.0)])
    peak = [np.abs(ik.track(Q0, lambda t: T, DT, steps=60).qddot).max() for ik in (plain, smooth)]
    assert peak[1] < 0.5 * peak[0]


# ------------------------------------------------------------------------------ method="qp"
@needs_erd
def test_collision_free_ik_through_the_step_qp(robot):
    from .test_collision_ik import free_targets, table_scene

    scene = table_scene()
    _, T, S = free_targets(robot, scene, 3, seed=5)
    for i in range(3):
        res = optik.solve(robot, T[i], q0=S[i], method="qp", scene=scene, margin=0.01,
                          restarts=5)
        d = robot.distances(res.q, scene)
        assert res.info["min_distance"] == pytest.approx(d.min_distance, abs=1e-9)
        if res.success:
            assert d.min_distance >= 0.01 - 1e-6
            assert np.linalg.norm(robot.fk(res.q)[:3, 3] - T[i][:3, 3]) < 1e-6
    got = optik.solve_batch(robot, T, method="qp", scene=scene, margin=0.01, restarts=5)
    for q, ok in zip(got.q, got.success, strict=True):
        if ok:
            assert robot.distances(q, scene).min_distance >= 0.01 - 1e-6
    assert got.success.sum() >= 2


# ------------------------------------------------------------------------------ problem file
@needs_erd
def test_a_scene_tracking_problem_runs_in_compare_and_is_checked_by_coal():
    from pathlib import Path

    from optik.problems import ProblemFileError, load_problem

    path = Path(__file__).parent.parent / "problems" / "tracking_obstacle.toml"
    problem = load_problem(path)
    lim = next(x for x in problem.limits if isinstance(x, CollisionLimit))
    assert lim.scene is problem.collision.scene and lim.margin == 0.01
    report = optik.compare(path, max_steps=120)
    (rec,) = report.records
    assert rec.success and rec.metrics["collides"] == 0
    # the record's distance is coal's over the run's samples
    qs = rec.q_history
    exact = min(problem.robot.distances(q, problem.collision.scene).min_distance for q in qs)
    assert rec.metrics["min_distance"] == pytest.approx(exact, abs=1e-9)
    assert 0.009 <= exact <= 0.02  # the board was in the way and the margin held
    assert "min dist" in report.to_markdown()
    assert "CollisionLimit rows keep it" in problem.solvers[0].note
    text = path.read_text()
    with pytest.raises(ProblemFileError) as e:
        load_problem("bad.toml", text=text.replace('type = "box"', 'type = "cone"'))
    assert e.value.key == "scene.objects[1].type"


@needs_erd
def test_collision_rows_win_over_the_acceleration_limit_and_the_step_says_so(robot):
    from optik.limits import JointAccelerationLimit

    scene = capsule_scene()
    acc = JointAccelerationLimit(5.0)
    ik = optik.DiffIK(robot, [optik.FrameTask(robot.fk(QC), gain=10.0),
                              optik.PostureTask(QC, weight=1e-3)],
                      limits=[*joint_limits(), CollisionLimit(scene, margin=0.01,
                                                              influence=0.05), acc])
    relaxed = None
    q = QC.copy()
    for k in range(60):
        s = min(1.0, (k + 1) / 42)
        T = robot.fk(QC)
        T[:3, 3] = (1 - s) * T[:3, 3] + s * np.array([0.43, 0.0, 0.1])
        ik.tasks[0].target = T
        res = ik.solve_step(q, DT)
        assert res.found
        if res.relaxed and relaxed is None:
            relaxed = res
        q = q + DT * res.v
        assert robot.distances(q, scene).min_distance >= 0.01 - 1e-3
    assert relaxed is not None and relaxed.relaxed == ["JointAccelerationLimit"]
    assert any(c.startswith("JointAccelerationLimit") for c in relaxed.conflict)
    assert any(c.startswith("CollisionLimit") for c in relaxed.conflict)


def _acceleration_excess(acc, robot, q, v, v_prev, dt=DT):
    acc.previous_velocity = v_prev
    box = acc.bounds(robot, q, dt)
    return np.maximum(np.maximum(box.lower - v, v - box.upper), 0.0) / dt, box


@needs_erd
def test_a_relaxed_step_exceeds_the_acceleration_limit_by_the_least_and_reports_it(robot):
    """Braking at a_max cannot keep the margin: the step keeps the collision rows exactly and
    exceeds the acceleration box by the least-squares smallest excess (an independent SLSQP
    oracle over the same hard constraints), reported per joint."""
    from scipy.optimize import minimize

    from optik.limits import JointAccelerationLimit

    scene = capsule_scene()

    def make(acc):
        return optik.DiffIK(robot, [optik.FrameTask(robot.fk(QC), gain=10.0),
                                    optik.PostureTask(QC, weight=1e-3)],
                            limits=[*joint_limits(), CollisionLimit(scene, margin=0.01,
                                                                    influence=0.05),
                                    *([acc] if acc else [])])

    acc = JointAccelerationLimit(5.0)
    ik, free_ik = make(acc), make(None)
    q = QC.copy()
    checked = 0
    for k in range(60):
        s = min(1.0, (k + 1) / 42)
        T = robot.fk(QC)
        T[:3, 3] = (1 - s) * T[:3, 3] + s * np.array([0.43, 0.0, 0.1])
        ik.tasks[0].target = T
        v_prev = ik.previous_velocity.copy()
        res = ik.solve_step(q, DT)
        assert res.found
        if not res.relaxed:
            assert not res.acceleration_excess.any()
        else:
            got, box = _acceleration_excess(JointAccelerationLimit(5.0), robot, q, res.v, v_prev)
            assert np.allclose(res.acceleration_excess, got, atol=1e-6)
            assert got.max() > 0 and "exceeded by up to" in res.message
            # the hard constraints of the step (without the acceleration limit) hold exactly
            free_ik.tasks[0].target = T
            hard = free_ik.solve_step(q, DT).constraints
            assert hard.violation(res.v) <= 1e-7
            # the least excess: SLSQP on the squared excess over the same constraints
            cons = [{"type": "ineq", "fun": lambda v, G=hard.G, h=hard.h: h - G @ v,
                     "jac": lambda v, G=hard.G: -G}] if hard.G is not None else []

            def f(v, lo=box.lower, hi=box.upper):
                e = np.maximum(np.maximum(lo - v, v - hi), 0.0)
                return float(e @ e) / DT**2, (2 * np.where(v < lo, -e, e)) / DT**2

            opt = minimize(f, hard.lb * 0 + np.clip(res.v, hard.lb, hard.ub), jac=True,
                           bounds=list(zip(hard.lb, hard.ub, strict=True)),
                           constraints=cons, method="SLSQP",
                           options={"ftol": 1e-14, "maxiter": 500})
            best = np.sqrt(max(opt.fun, 0.0))
            assert np.linalg.norm(got) <= best * (1 + 1e-3) + 1e-6, (np.linalg.norm(got), best)
            # dropping the limit altogether (the old answer) exceeds it by more
            dropped = _acceleration_excess(JointAccelerationLimit(5.0), robot, q,
                                           free_ik.solve_step(q, DT).v, v_prev)[0]
            assert np.linalg.norm(got) <= np.linalg.norm(dropped) + 1e-9
            checked += 1
        q = q + DT * res.v
        assert robot.distances(q, scene).min_distance >= 0.01 - 1e-3
    assert checked >= 1


def test_infeasible_even_without_the_acceleration_limit_names_the_rows():
    from optik.limits import JointAccelerationLimit

    p0 = PANDA.fk(Q0)[:3, 3]
    box = PositionBox(p0 - 0.05, p0 + 0.05)
    ik = optik.DiffIK(PANDA, [optik.PostureTask(Q0, weight=1e-3)],
                      equality=[optik.FrameTask(p0 + np.array([0.3, 0.0, 0.0]), gain=10.0)],
                      limits=[JointVelocityLimit(), Barrier(box, gain=0.1),
                              JointAccelerationLimit(2.0)])
    with pytest.raises(InfeasibleStepError) as err:
        ik.step(Q0, DT)
    res = err.value.result
    assert "even without JointAccelerationLimit" in res.message
    assert any(c.startswith("Barrier(PositionBox) row 0 <=") for c in res.conflict)
    assert any(c.startswith("equality[0] (FrameTask)") for c in res.conflict)
    assert not any(c.startswith("JointAccelerationLimit") for c in res.conflict)


# ------------------------------------------------------------------------------ tracking
@needs_erd
def test_every_qp_scheme_keeps_the_scene_along_a_tracked_path(robot):
    """The schemes that solve a QP keep the margin on a line through the board (coal on every
    sample); the closed-form ones refuse a scene, naming the ones that can."""
    from optik.solvers.differential.tracking import SchemeCannotKeepSceneError

    scene = capsule_scene()
    T0 = robot.fk(QC)
    traj = optik.clik.line(T0[:3, 3], [0.43, 0.0, 0.1], 1.0, orientation=T0[:3, :3])
    posture = optik.PostureTask(QC, weight=1e-3)

    def clearance(qs):
        return min(robot.distances(q, scene).min_distance for q in qs)

    runs = {}
    for name, lim in (("given a CollisionLimit", CollisionLimit(scene, margin=0.01)),
                      ("given the scene", scene)):
        res = optik.clik.track(robot, optik.clik.DiffIKScheme(gain=10.0, tasks=[posture]),
                               traj, q0=QC, dt=DT, duration=1.5, scene=lim)
        runs[name] = res
    ik = optik.DiffIK(robot, [optik.FrameTask(T0, gain=10.0), posture],
                      limits=[*joint_limits(), CollisionLimit(scene, margin=0.01)])
    runs["DiffIK.track"] = ik.track(QC, lambda t: traj(t)[0], DT, steps=150)
    for name, res in runs.items():
        d = clearance(res.q)
        assert d >= 0.01 - 1e-3, (name, d)
        assert d <= 0.02, (name, d)  # the board was in the way: the rows were at work
    # without the scene the same scheme runs into the board (the test can fail)
    free = optik.clik.track(robot, optik.clik.DiffIKScheme(gain=10.0, tasks=[posture]), traj,
                            q0=QC, dt=DT, duration=1.5)
    assert clearance(free.q) < 0.0
    for scheme in (optik.clik.PseudoInverse(), optik.clik.Transpose(),
                   optik.clik.OnlineNewton(), optik.clik.AngleAxis()):
        with pytest.raises(SchemeCannotKeepSceneError, match="DiffIKScheme") as e:
            optik.clik.track(robot, scheme, traj, q0=QC, dt=DT, steps=3, scene=scene)
        assert isinstance(e.value, optik.InvalidInputError) and "solves no QP" in str(e.value)


def test_a_tracking_problem_refuses_the_scene_for_a_scheme_without_a_qp():
    from pathlib import Path

    from optik.problems import ProblemFileError, load_problem

    path = Path(__file__).parent.parent / "problems" / "tracking_obstacle.toml"
    if ROBOTS is None:
        pytest.skip("example-robot-data not installed")
    text = path.read_text() + '\n[[solvers]]\nlabel = "pinv"\nmethod = "clik_pinv"\nscene = true\n'
    with pytest.raises(ProblemFileError) as e:
        load_problem("bad.toml", text=text)
    assert e.value.key == "solvers[1].scene" and "qp" in str(e.value)
    ok = load_problem("ok.toml", text=text.replace("scene = true\n", ""))
    assert "runs without the scene" in ok.solvers[1].note
