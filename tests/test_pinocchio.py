"""FK and both Jacobians of URDF models vs Pinocchio (an independent implementation).

Six real URDFs from example-robot-data, 100 seeded random configurations each, to 1e-10.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import optik

from .conftest import SLOW, erd_robots_dir

pin = pytest.importorskip("pinocchio")
ROBOTS = erd_robots_dir()
pytestmark = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data not installed")

# (file, base, tip) -- base None: the URDF root.
CASES = {
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_link8"),
    "panda_hand_tcp": ("panda_description/urdf/panda.urdf", None, "panda_hand_tcp"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "base_link", "tool0"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_base", "link_eef"),
    "kinova": ("kinova_description/robots/kinova.urdf", None, "j2s6s200_end_effector"),
    "talos_left_arm": ("talos_data/robots/talos_left_arm.urdf", None, "gripper_left_base_link"),
    "z1": ("z1_description/urdf/z1.urdf", None, "link06"),
}


def _pin_configuration(model, robot, q):
    """Pinocchio's q for our q: continuous joints are (cos, sin) there."""
    qp = pin.neutral(model)
    cols = []
    for name, qi in zip(robot.joint_names, q, strict=True):
        jm = model.joints[model.getJointId(name)]
        if jm.nq == 2:
            qp[jm.idx_q], qp[jm.idx_q + 1] = np.cos(qi), np.sin(qi)
        else:
            qp[jm.idx_q] = qi
        cols.append(jm.idx_v)
    return qp, cols


def _compare(robot, model, frames, Q, atol=1e-10):
    """Batch FK and both Jacobians of ``frames`` vs Pinocchio, relative to robot.base."""
    data = model.createData()
    bid = model.getFrameId(robot.base)
    for frame in frames:
        fid = model.getFrameId(frame)
        T_all, J_all = robot.fk_jacobian_batch(Q, frame)
        Jl_all = robot.jacobian_batch(Q, frame, reference="local")
        for k, q in enumerate(Q):
            qp, cols = _pin_configuration(model, robot, q)
            pin.forwardKinematics(model, data, qp)
            pin.updateFramePlacements(model, data)
            pin.computeJointJacobians(model, data, qp)
            oMb = data.oMf[bid]
            np.testing.assert_allclose(T_all[k], oMb.actInv(data.oMf[fid]).homogeneous,
                                       atol=atol)
            # (eigenpy returns a 6 x 1 Jacobian as a vector)
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)
            J = J[:, cols]
            Rb = oMb.rotation.T
            np.testing.assert_allclose(J_all[k], np.vstack([Rb @ J[:3], Rb @ J[3:]]), atol=atol)
            Jl = pin.getFrameJacobian(model, data, fid, pin.LOCAL).reshape(6, -1)[:, cols]
            np.testing.assert_allclose(Jl_all[k], Jl, atol=atol)


@pytest.mark.parametrize("case", sorted(CASES))
def test_fk_and_jacobians_match_pinocchio(case):
    rel, base, tip = CASES[case]
    path = str(ROBOTS / rel)
    robot = optik.Robot.from_urdf(path, base=base, tip=tip)
    model = pin.buildModelFromUrdf(path)
    Q = robot.random_configurations(100, rng=np.random.default_rng(7))
    _compare(robot, model, [tip], Q)
    # the single-call path agrees with the batch one
    T, J = robot.fk_jacobian_batch(Q[:1])
    np.testing.assert_allclose(robot.fk(Q[0]), T[0], atol=1e-14)
    np.testing.assert_allclose(robot.jacobian(Q[0]), J[0], atol=1e-14)


def test_whole_tree_with_several_end_frames():
    path = str(ROBOTS / "panda_description/urdf/panda.urdf")
    robot = optik.Robot.from_urdf(path)  # the whole tree: the arm and both fingers (a mimic)
    assert robot.tip is None and robot.dof == 8 and "panda_finger_joint2" in robot.mimic_joints
    model = pin.buildModelFromUrdf(path, mimic=True)
    Q = robot.random_configurations(5, rng=np.random.default_rng(5))
    _compare(robot, model, ["panda_hand_tcp", "panda_rightfinger"], Q)


def test_dh_panda_matches_urdf(rng):
    urdf = optik.Robot.from_urdf(str(ROBOTS / CASES["panda"][0]), "panda_link0", "panda_link8")
    dh = optik.robots.load("panda")
    for q in dh.random_configurations(50, rng=rng):
        np.testing.assert_allclose(dh.fk(q), urdf.fk(q), atol=1e-10)
        np.testing.assert_allclose(dh.jacobian(q), urdf.jacobian(q), atol=1e-10)
        for k in range(1, 8):  # the DH link frames are the URDF links
            np.testing.assert_allclose(dh.fk(q, f"link{k}"), urdf.fk(q, f"panda_link{k}"),
                                       atol=1e-10)
    assert np.allclose(dh.lower, urdf.lower) and np.allclose(dh.upper, urdf.upper)


# example-robot-data's UR10 URDF carries the pre-CB3 table (d1 = 0.1273, a2 = 0.612, ...),
# not the CB3 one of the built-in ur10: compare it with a DH robot of its own table.
UR10_PRE_CB3 = {"a": [0, -0.612, -0.5723, 0, 0, 0], "d": [0.1273, 0, 0, 0.163941, 0.1157, 0.0922]}


@pytest.mark.parametrize("name", ["ur5", "ur10"])
def test_dh_ur_matches_urdf(name, rng):
    """UR URDFs express base_link rotated by pi about z from the DH base, and tool0 fixed."""
    urdf = optik.Robot.from_urdf(str(ROBOTS / f"ur_description/urdf/{name}_robot.urdf"),
                                 "base_link", "tool0")
    if name == "ur5":
        dh = optik.robots.load(name)
    else:
        dh = optik.Robot.from_dh(alpha=[np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0],
                                 **UR10_PRE_CB3)
    A = np.diag([-1.0, -1.0, 1.0, 1.0])  # Rz(pi)
    B = np.linalg.inv(dh.fk(np.zeros(6))) @ np.linalg.inv(A) @ urdf.fk(np.zeros(6))
    np.testing.assert_allclose(B[:3, 3], 0, atol=1e-9)  # tool0 is the DH flange, re-oriented
    for q in dh.random_configurations(50, rng=rng):
        np.testing.assert_allclose(A @ dh.fk(q) @ B, urdf.fk(q), atol=1e-9)


def test_tree_with_several_end_frames_matches_pinocchio():
    """Talos upper body and a leg: one model, four end frames, a shared torso."""
    path = str(ROBOTS / "talos_data/robots/talos_reduced.urdf")
    tips = ["arm_left_7_link", "arm_right_7_link", "leg_left_6_link", "head_2_link"]
    robot = optik.Robot.from_urdf(path, tip=tips)
    assert robot.tip is None and robot.tips == tuple(tips) and robot.dof == 24
    model = pin.buildModelFromUrdf(path)
    Q = robot.random_configurations(20, rng=np.random.default_rng(3))
    _compare(robot, model, [*tips, "torso_2_link"], Q)
    # the legs do not move the arms
    J = robot.jacobian(Q[0], "arm_left_7_link")
    legs = [i for i, n in enumerate(robot.joint_names) if n.startswith("leg_")]
    assert np.all(J[:, legs] == 0)


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_thorough_1000_configurations(case):
    rel, base, tip = CASES[case]
    path = str(ROBOTS / rel)
    robot = optik.Robot.from_urdf(path, base=base, tip=tip)
    model = pin.buildModelFromUrdf(path)
    _compare(robot, model, [tip], robot.random_configurations(1000, rng=np.random.default_rng(1)))


@st.composite
def random_urdf(draw):
    """A random serial chain: any joint kind, origin (xyz, rpy) and axis direction."""
    n = draw(st.integers(1, 7))
    num = st.floats(-1.5, 1.5, allow_nan=False)
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = []
    for i in range(n):
        kind = draw(st.sampled_from(["revolute", "continuous", "prismatic", "fixed"]))
        xyz = " ".join(f"{draw(num):.6f}" for _ in range(3))
        rpy = " ".join(f"{2 * draw(num):.6f}" for _ in range(3))
        axis = np.array([draw(num) for _ in range(3)])
        if np.linalg.norm(axis) < 0.1:
            axis = np.array([0.0, 0.0, 1.0])
        ax = " ".join(f"{v:.6f}" for v in axis)
        lim = '<limit lower="-2" upper="2" velocity="1" effort="1"/>' \
            if kind in ("revolute", "prismatic") else ""
        joints.append(f'<joint name="j{i}" type="{kind}"><parent link="l{i}"/>'
                      f'<child link="l{i + 1}"/><origin xyz="{xyz}" rpy="{rpy}"/>'
                      f'<axis xyz="{ax}"/>{lim}</joint>')
    if all("fixed" in j for j in joints):
        joints[0] = joints[0].replace('type="fixed"', 'type="continuous"')
    return f'<robot name="rand">{links}{"".join(joints)}</robot>', f"l{n}"


@settings(max_examples=200 if SLOW else 40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(random_urdf(), st.integers(0, 1000))
def test_random_urdf_chains_match_pinocchio(spec, seed):
    xml, tip = spec
    robot = optik.Robot.from_urdf(xml, compile=False)
    assert robot.tip == tip
    model = pin.buildModelFromXML(xml)
    Q = robot.random_configurations(3, rng=np.random.default_rng(seed))
    _compare(robot, model, [tip], Q, atol=1e-9)
