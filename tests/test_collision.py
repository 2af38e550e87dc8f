"""The robot's collision model: URDF geometry, allowed pairs, exact distances (Pinocchio + coal
as the oracle), scenes, and the conservative ball approximation (containment, lower bounds,
symbolic centres)."""

import math
import pickle

import casadi as ca
import coal
import numpy as np
import pytest

import optik
from optik.collision import sphere_pair_distances, sphere_shape_distances
from optik.collision.spheres import cover
from optik.geometry import Box, Capsule, Cylinder, Mesh, Plane, Sphere
from optik.spatial import exp_so3, make_transform

from .conftest import erd_robots_dir

pin = pytest.importorskip("pinocchio")

ROBOTS = erd_robots_dir()
pytestmark = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data not installed")
PANDA = "panda_description/urdf/"
SRDF = "panda_description/srdf/panda.srdf"


def panda(file="panda_collision.urdf", **kw):
    return optik.Robot.from_urdf(ROBOTS / PANDA / file, "panda_link0", "panda_hand_tcp",
                                 srdf=ROBOTS / SRDF, **kw)


@pytest.fixture(scope="module")
def robot():
    return panda()


@pytest.fixture(scope="module")
def mesh_robot():
    return panda("panda.urdf")


def scene5():
    return optik.Scene([
        Plane(offset=0.0, name="floor", allow="panda_link0"),
        Box([0.6, 1.0, 0.04], [0.6, 0.0, 0.3], name="table"),
        Sphere(0.06, center=[0.4, 0.25, 0.55], name="ball"),
        Capsule(0.04, 0.3, make_transform(exp_so3([1.2, 0, 0]), [0.3, -0.3, 0.6]), name="bar"),
        Cylinder(0.05, 0.4, [-0.3, 0.3, 0.5], name="post"),
    ])


def pinocchio_geometry(file, finger=0.0):
    urdf = str(ROBOTS / PANDA / file)
    m = pin.buildModelFromUrdf(urdf)
    g = pin.buildGeomFromUrdf(m, urdf, pin.COLLISION, package_dirs=[str(ROBOTS.parent.parent)])
    g.addAllCollisionPairs()
    pin.removeCollisionPairs(m, g, str(ROBOTS / SRDF))
    return m, g


def link_of(m, g, k):
    return m.frames[g.geometryObjects[k].parentFrame].name


def pinocchio_pair_distances(m, g, q7, finger=0.0):
    data, gd = m.createData(), g.createData()
    q = np.concatenate([q7, [finger, finger]])
    pin.computeDistances(m, data, g, gd, q)
    out: dict = {}
    for k, cp in enumerate(g.collisionPairs):
        key = frozenset((link_of(m, g, cp.first), link_of(m, g, cp.second)))
        out[key] = min(out.get(key, math.inf), gd.distanceResults[k].min_distance)
    return out


# ------------------------------------------------------------------ the model
def test_panda_links_shapes_and_held_fingers(robot):
    c = robot.collision
    assert c.links == ("panda_link0", "panda_link1", "panda_link2", "panda_link3", "panda_link4",
                       "panda_link5", "panda_link6", "panda_link7", "panda_hand",
                       "panda_leftfinger", "panda_rightfinger")
    assert c.num_shapes == 39  # 13 cylinders, 26 spheres
    assert {type(s).__name__ for g in c for s in g.shapes} == {"Cylinder", "Sphere"}
    # the hand is fixed beyond link8 (in the model); the fingers hang on joints q lacks
    assert c["panda_hand"].frame == "panda_hand"
    assert c["panda_leftfinger"].frame == "panda_hand"
    assert c.held_joints == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    assert "panda_leftfinger" in c.describe()


def test_allowed_pairs_from_adjacency_and_srdf_match_pinocchio(robot):
    c = robot.collision
    m, g = pinocchio_geometry("panda_collision.urdf")
    ref = {frozenset((link_of(m, g, p.first), link_of(m, g, p.second))) for p in g.collisionPairs}
    assert {frozenset(p) for p in c.pairs} == ref
    assert len(c.pairs) == 20 and len(c.allowed) == 55 - 20
    assert c.allowed[("panda_link6", "panda_link7")] == "adjacent"
    assert c.allowed[("panda_hand", "panda_link7")] == "adjacent"  # across fixed link8
    assert c.allowed[("panda_link0", "panda_link2")] == "srdf: Never"


def test_adjacency_without_srdf():
    r = optik.Robot.from_urdf(ROBOTS / PANDA / "panda_collision.urdf", "panda_link0",
                              "panda_hand_tcp")
    c = r.collision
    assert len(c.pairs) == 55 - len(c.allowed)
    why = c.allowed
    assert why[("panda_link0", "panda_link1")] == "adjacent"
    assert why[("panda_hand", "panda_link7")] == "adjacent"
    # the fingers are held: fixed to the hand and to each other
    assert why[("panda_leftfinger", "panda_rightfinger")].startswith("rigid")
    assert ("panda_link0", "panda_link2") not in why
    c.allow("panda_link0", "panda_link2", reason="mounted")
    assert c.allowed[("panda_link0", "panda_link2")] == "mounted"
    assert c.load_srdf(ROBOTS / SRDF) == 35
    assert len(c.pairs) == 20


def test_srdf_errors(robot, tmp_path):
    bad = tmp_path / "bad.srdf"
    bad.write_text('<robot name="x"><disable_collisions link1="panda_link0" link2="nope"/>'
                   "</robot>")
    with pytest.raises(optik.SRDFError, match="nope") as info:
        robot.collision.load_srdf(bad)
    assert "panda_link0" in info.value.valid
    with pytest.raises(optik.SRDFError, match="invalid XML"):
        robot.collision.load_srdf("<robot><disable_collisions")
    with pytest.raises(optik.SRDFError, match="cannot read"):
        robot.collision.load_srdf(tmp_path / "missing.srdf")
    with pytest.raises(optik.SRDFError):
        optik.Robot.from_urdf(ROBOTS / PANDA / "panda_collision.urdf", srdf=bad)
    with pytest.raises(optik.GeometryError, match="allow"):
        robot.collision.allow("panda_link0", "panda_link99")


def test_fixed_joints_move_the_fingers_like_pinocchio():
    r = panda(fixed_joints={"panda_finger_joint1": 0.03})
    assert r.collision.held_joints["panda_finger_joint2"] == pytest.approx(0.03)  # its mimic
    m, g = pinocchio_geometry("panda_collision.urdf")
    rng = np.random.default_rng(1)
    q = r.random_configurations(1, rng=rng)[0]
    data, gd = m.createData(), g.createData()
    pin.updateGeometryPlacements(m, data, g, gd, np.concatenate([q, [0.03, 0.03]]))
    ours = r.collision.shape_poses(q)
    names = [s.name for gl in r.collision for s in gl.shapes]
    assert len(names) == len(g.geometryObjects)
    for k, n in enumerate(names):  # the same name scheme: <link>_<index of <collision>>
        np.testing.assert_allclose(ours[k], gd.oMg[g.getGeometryId(n)].homogeneous, atol=1e-12)
    with pytest.raises(optik.GeometryError, match="fixed_joints"):
        panda(fixed_joints={"panda_joint1": 0.1})  # driven by q
    with pytest.raises(optik.GeometryError, match="limits"):
        panda(fixed_joints={"panda_finger_joint1": 0.5})
    with pytest.raises(optik.GeometryError, match="mimic"):
        panda(fixed_joints={"panda_finger_joint2": 0.01})


# ------------------------------------------------------------------ exact distances
@pytest.mark.parametrize("file, tol", [("panda_collision.urdf", 1e-7), ("panda.urdf", 1e-4)])
def test_self_distances_match_pinocchio(file, tol, robot, mesh_robot):
    r = robot if file == "panda_collision.urdf" else mesh_robot
    m, g = pinocchio_geometry(file)
    rng = np.random.default_rng(2)
    for q in r.random_configurations(8, rng=rng):
        ref = pinocchio_pair_distances(m, g, q)
        res = r.distances(q)
        assert res.is_self.all() and len(res) == 20
        for (a, b), d in zip(res.pairs, res.distance, strict=True):
            e = ref[frozenset((a, b))]
            if file == "panda.urdf" and min(d, e) < 1e-3:
                # Pinocchio keeps meshes as triangle surfaces (0 when they cross), optik
                # as their convex hulls (signed): both say "in contact"
                assert d < 1e-3 and e < 1e-3
                continue
            assert d == pytest.approx(e, abs=tol), (a, b)


def test_scene_distances_witnesses_and_allow(robot):
    scene = scene5()
    rng = np.random.default_rng(3)
    q = robot.random_configurations(1, rng=rng)[0]
    res = robot.distances(q, scene)
    scene_rows = ~res.is_self
    assert scene_rows.sum() == 11 * 5 - 1  # the floor may touch panda_link0
    assert ("panda_link0", "floor") not in res.pairs
    poses = robot.collision.shape_poses(q)
    table = robot.collision._shape_table()
    for i in np.flatnonzero(scene_rows):
        link, obj = res.pairs[i]
        li = robot.collision.links.index(link)
        best = math.inf
        for k, (lk, _, s) in enumerate(table):
            if lk != li:
                continue
            T = poses[k]
            d = coal.distance(s.coal_geometry(), coal.Transform3s(T[:3, :3], T[:3, 3]),
                              scene[obj].coal_geometry(),
                              coal.Transform3s(scene[obj].pose[:3, :3], scene[obj].pose[:3, 3]),
                              coal.DistanceRequest(), coal.DistanceResult())
            best = min(best, d)
        assert res.distance[i] == pytest.approx(best, abs=1e-9)
        if best > 1e-6:
            assert np.linalg.norm(res.point_b[i] - res.point_a[i]) == pytest.approx(best,
                                                                                     abs=1e-6)
            assert abs(scene[obj].point_distance(res.point_b[i])[0]) < 1e-6
    assert res.min_distance == res.distance.min() and res.closest == res.pairs[res.argmin]
    assert robot.distances(q, scene, self_collision=False).is_self.sum() == 0
    with pytest.raises(optik.GeometryError, match="allow"):
        robot.distances(q, [Sphere(0.1, [1, 1, 1], allow="panda_link42")])


def test_collision_flags_a_configuration_that_folds_into_itself(robot):
    q = np.array([0.0, 0.0, 0.0, -3.0, 0.0, 0.0, 0.0])  # elbow folded: link2 meets link6
    res = robot.distances(q)
    assert res.in_collision() and res.collisions
    free = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    assert robot.distances(free).min_distance > 0


def test_robot_without_collision_geometry():
    ur = optik.robots.load("ur5")
    assert ur.collision.empty
    with pytest.raises(optik.NoCollisionGeometryError, match="DH"):
        ur.distances(np.zeros(6))
    with pytest.raises(optik.NoCollisionGeometryError):
        ur.collision.spheres()
    frame = ur.frames[3]
    ur.collision.add(frame, Capsule(0.05, 0.3))
    ur.collision.add(ur.frames[-1], Sphere(0.05))
    res = ur.distances(np.zeros(6), [Sphere(0.1, [0.5, 0.5, 0.5])])
    assert np.isfinite(res.distance).all()
    with pytest.raises(optik.GeometryError, match="unknown link"):
        ur.collision.add("nowhere", Sphere(0.1))


def test_collision_pickles_with_the_robot(robot):
    q = np.array([0.1, -0.5, 0.2, -2.0, 0.1, 1.5, 0.3])
    r2 = pickle.loads(pickle.dumps(robot))
    assert r2.collision.pairs == robot.collision.pairs
    np.testing.assert_array_equal(r2.distances(q, scene5()).distance,
                                  robot.distances(q, scene5()).distance)
    lazy = optik.Robot.from_urdf(ROBOTS / PANDA / "panda_collision.urdf")  # not read yet
    assert pickle.loads(pickle.dumps(lazy)).collision.num_shapes == 39


def test_mesh_paths_resolve_like_pinocchio(tmp_path):
    text = (ROBOTS / PANDA / "panda.urdf").read_text()
    r = optik.Robot.from_urdf(text, "panda_link0", "panda_hand_tcp",
                              package_dirs=[ROBOTS.parent.parent])  # a string: no folder
    assert r.collision.shapes("panda_link3")[0].path.endswith("collision/link3.stl")
    with pytest.raises(optik.GeometryError, match="package_dirs"):
        optik.Robot.from_urdf(text, "panda_link0", "panda_hand_tcp", package_dirs=[tmp_path])
    # a relative path resolves against the URDF's folder
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "l.stl").write_bytes((ROBOTS / "panda_description/meshes/collision/"
                                            "link1.stl").read_bytes())
    urdf = tmp_path / "one.urdf"
    urdf.write_text('<robot name="one"><link name="a"/><link name="b"><collision><geometry>'
                    '<mesh filename="m/l.stl" scale="2 2 2"/></geometry></collision></link>'
                    '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
                    '<limit lower="-1" upper="1"/></joint></robot>')
    one = optik.Robot.from_urdf(urdf)
    (mesh,) = one.collision.shapes("b")
    assert mesh.path == str(tmp_path / "m" / "l.stl") and list(mesh.scale) == [2, 2, 2]
    urdf.write_text(urdf.read_text().replace('<mesh filename="m/l.stl" scale="2 2 2"/>',
                                             '<cylinder radius="-1" length="1"/>'))
    with pytest.raises(optik.GeometryError, match=r"link 'b'.*radius"):
        _ = optik.Robot.from_urdf(urdf).collision
    with pytest.raises(optik.GeometryError, match=r"link 'b'.*radius"):
        optik.Robot.from_urdf(urdf, fixed_joints={})  # asked for: checked at load


# ------------------------------------------------------------------ the ball approximation
def _link_points(robot, link, rng, n=300):
    pts = []
    for s in robot.collision.shapes(link):
        pts += [s.sample_surface(n, rng), s.sample_volume(n // 3, rng)]
    return np.concatenate(pts)


def test_balls_contain_every_link(robot):
    sm = robot.collision.spheres()
    assert sm.excess.max() <= sm.tolerance + 1e-12  # primitives: the fit reaches it
    rng = np.random.default_rng(4)
    for link in sm.links:
        c, r = sm.of(link)
        p = _link_points(robot, link, rng)
        inside = (np.linalg.norm(p[:, None] - c[None], axis=2) <= r[None] + 1e-12).any(axis=1)
        assert inside.all(), link
    assert 30 <= len(sm) <= 80


@pytest.mark.parametrize("name", ["link1.stl", "link5.stl"])
def test_mesh_balls_contain_the_mesh(name):
    m = Mesh(ROBOTS / "panda_description/meshes/collision" / name)
    c, r, ex = cover(m, m.point_distance, tolerance=0.01, max_spheres=8)
    rng = np.random.default_rng(5)
    p = np.concatenate([m.sample_surface(3000, rng), m.sample_volume(500, rng),
                        m.vertices])
    assert (np.linalg.norm(p[:, None] - c[None], axis=2) <= r[None] + 1e-12).any(axis=1).all()
    assert len(r) <= 8 and ex.max() < 0.05


def test_surface_mesh_balls_contain_it():
    rng = np.random.default_rng(6)
    v = rng.normal(size=(30, 3)) * [0.3, 0.1, 0.05]
    f = rng.integers(0, 30, size=(40, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    m = Mesh(vertices=v, faces=f, convex=False)
    c, r, _ = cover(m, m.point_distance, tolerance=0.01, max_spheres=10)
    p = m.sample_surface(3000, rng)
    assert (np.linalg.norm(p[:, None] - c[None], axis=2) <= r[None] + 1e-12).any(axis=1).all()


def test_symbolic_centres_equal_the_numeric_kinematics(robot):
    c = robot.collision
    sm = c.spheres()
    f = ca.Function("centres", [robot.q_sym], [c.sphere_centers_expr(sm)])
    rng = np.random.default_rng(7)
    vm = optik.Robot(robot.model, compile=False)  # the reference: no library per link frame
    for q in robot.random_configurations(5, rng=rng):
        ref = np.empty((len(sm), 3))
        for i, g in enumerate(c):
            m = sm.link_index == i
            T = vm.fk(q, g.frame) @ g.offset
            ref[m] = sm.centers[m] @ T[:3, :3].T + T[:3, 3]
        np.testing.assert_allclose(np.array(f(q)), ref, atol=1e-12)
        np.testing.assert_allclose(c.sphere_centers(q, sm), ref, atol=1e-12)


def test_approximation_is_conservative_on_random_configurations(robot):
    scene = scene5()
    ad = robot.collision.approximate(scene)
    assert ad is robot.collision.approximate(scene)  # built once
    rng = np.random.default_rng(8)
    worst_gap = 0.0
    for q in robot.random_configurations(25, rng=rng):
        exact = robot.distances(q, scene)
        lower = ad.pair_minimum(q)
        assert ad.pairs == exact.pairs
        e = exact.distance
        assert (lower <= np.maximum(e, 0.0) + 1e-12).all()
        assert (lower[e < 0] <= 0).all()  # an overlap is never missed
        free = e >= 0
        worst_gap = max(worst_gap, float((e[free] - lower[free]).max(initial=0)))
    assert worst_gap < 0.05


def test_symbolic_rows_equal_the_numeric_rows(robot):
    scene = optik.Scene([Box([0.2, 0.2, 0.2], [0.5, 0, 0.4]), Plane(offset=-0.02),
                         Mesh(ROBOTS / "panda_description/meshes/collision/link0.stl",
                              pose=[0.4, 0.4, 0.0])])
    ad = robot.collision.approximate(scene)
    f = ca.Function("rows", [robot.q_sym], [ad.expr])
    for q in robot.random_configurations(3, rng=9):
        np.testing.assert_allclose(np.array(f(q)).ravel(), ad(q), atol=1e-12)


@pytest.mark.parametrize("shape", [
    Sphere(0.1, [0.2, 0.1, 0.0]), Box([0.3, 0.2, 0.1], make_transform(exp_so3([0.3, 0.2, 1]),
                                                                      [0.1, 0, 0.2])),
    Capsule(0.05, 0.4, make_transform(exp_so3([1, 0, 0]), [0, 0.2, 0])),
    Cylinder(0.08, 0.3, make_transform(exp_so3([0, 1, 0.5]), [-0.1, 0, 0.1])),
    Plane([0.2, 0.3, 1.0], 0.05)])
def test_ball_distance_functions_bound_coal_from_below(shape):
    rng = np.random.default_rng(10)
    c = rng.uniform(-0.5, 0.5, (200, 3))
    r = rng.uniform(0.01, 0.1, 200)
    s = 1e-4
    ours = sphere_shape_distances(c, r, shape, smoothing=s)
    exact = np.array([optik.collision.shape_distance(Sphere(ri, ci), shape)[0]
                      for ci, ri in zip(c, r, strict=True)])
    within = 2 * s if isinstance(shape, Cylinder) else s  # radial and outer norms smoothed
    assert (ours <= exact + 1e-9).all() and (ours >= exact - within - 1e-9).all()
    C = ca.SX.sym("C", 200, 3)
    sym = ca.Function("d", [C], [sphere_shape_distances(C, r, shape, smoothing=s)])
    np.testing.assert_allclose(np.array(sym(c)).ravel(), ours, atol=1e-12)
    pair = sphere_pair_distances(c[:100], r[:100], c[100:], r[100:], smoothing=s)
    ref = np.linalg.norm(c[:100] - c[100:], axis=1) - r[:100] - r[100:]
    assert (pair <= ref + 1e-12).all() and (pair >= ref - s - 1e-12).all()


# ------------------------------------------------------------------ thorough
@pytest.mark.slow
def test_mesh_robot_approximation_is_conservative(mesh_robot):
    sm = mesh_robot.collision.spheres()
    rng = np.random.default_rng(11)
    for link in sm.links:
        c, r = sm.of(link)
        p = _link_points(mesh_robot, link, rng)
        assert (np.linalg.norm(p[:, None] - c[None], axis=2) <= r[None] + 1e-12).any(1).all()
    scene = scene5()
    ad = mesh_robot.collision.approximate(scene)
    for q in mesh_robot.random_configurations(25, rng=rng):
        e = mesh_robot.distances(q, scene).distance
        lower = ad.pair_minimum(q)
        assert (lower <= np.maximum(e, 0.0) + 1e-12).all() and (lower[e < 0] <= 0).all()


def _erd_files_with_collision():
    if ROBOTS is None:
        return []
    return sorted(p for p in ROBOTS.rglob("*.urdf") if "<collision" in p.read_text())


@pytest.mark.slow
@pytest.mark.parametrize("path", _erd_files_with_collision(), ids=lambda p: p.name)
def test_example_robot_data_collision_sweep(path):
    import xml.etree.ElementTree as ET

    dirs = [ROBOTS.parent.parent]
    try:
        r = optik.Robot.from_urdf(path, package_dirs=dirs, compile=False)
    except optik.UnsupportedJointError as exc:
        root = ET.parse(path).getroot()
        free = [j for j in root.iter("joint") if j.get("type") in ("floating", "planar")]
        if not free:
            pytest.skip(f"not loadable by optik: {exc}")
        r = optik.Robot.from_urdf(path, base=free[0].find("child").get("link"),
                                  package_dirs=dirs, compile=False)
    except optik.InvalidInputError as exc:
        pytest.skip(f"nothing to solve for: {exc}")
    c = r.collision
    assert not c.empty and c.num_shapes > 0
    q = r.random_configurations(1, rng=0)[0]
    res = r.distances(q, [Plane(offset=-5.0)])
    assert np.isfinite(res.distance).all() and len(res) >= len(c)
