"""URDF parsing: joint kinds, chain selection, trees, and clear errors on bad files."""

import math
import re

import numpy as np
import pytest

import optik


def urdf(joints: str, links=None) -> str:
    if links is None:  # every link the joints name
        links = sorted(set(re.findall(r'link="([^"]+)"', joints)))
    ls = "".join(f'<link name="{n}"/>' for n in links)
    return f'<robot name="t">{ls}{joints}</robot>'


def J(name, kind, parent, child, extra=""):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{extra}</joint>')


LIM = '<limit lower="-1" upper="2" velocity="3" effort="1"/>'


def test_kinds_origin_axis_limits():
    text = urdf(
        J("j1", "revolute", "a", "b", '<origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 2"/>'
          + LIM)
        + J("j2", "prismatic", "b", "c", '<origin xyz="1 0 0" rpy="0 0 1.5707963267948966"/>'
            '<axis xyz="1 0 0"/>' + LIM)
        + J("j3", "continuous", "c", "d", '<axis xyz="0 1 0"/><limit velocity="4"/>')
    )
    r = optik.Robot.from_urdf(text)
    assert r.dof == 3 and r.joint_names == ["j1", "j2", "j3"]
    assert r.tip == "d" and r.base == "a"
    np.testing.assert_allclose(r.lower, [-1, -1, -math.inf])
    np.testing.assert_allclose(r.upper, [2, 2, math.inf])
    np.testing.assert_allclose(r.velocity_limits, [3, 3, 4])
    # q1 = pi/2 about z, slide 0.5 along the rotated x (which is world y after q1 and rpy)
    T = r.fk([math.pi / 2, 0.5, 0.0])
    np.testing.assert_allclose(T[:3, 3], [-0.5, 1, 1], atol=1e-12)
    T = r.fk([0.0, 0.5, 0.0])
    np.testing.assert_allclose(T[:3, 3], [1, 0.5, 1], atol=1e-12)


def test_fixed_joints_and_chain_selection():
    text = urdf(J("j1", "revolute", "a", "b", LIM) + J("f", "fixed", "b", "c",
                '<origin xyz="0 0 0.5"/>') + J("j2", "revolute", "a", "d", LIM))
    whole = optik.Robot.from_urdf(text)
    assert whole.dof == 2 and whole.tip is None and set(whole.tips) == {"c", "d"}
    with pytest.raises(optik.InvalidInputError, match="several end frames"):
        whole.fk([0, 0])
    np.testing.assert_allclose(whole.fk([0, 0], "c")[:3, 3], [0, 0, 0.5])
    # a tree with several end frames: one Jacobian per frame, zero columns elsewhere
    assert np.all(whole.jacobian([0.1, 0.2], "c")[:, 1] == 0)
    chain = optik.Robot.from_urdf(text, tip="c")
    assert chain.dof == 1 and chain.tip == "c" and chain.joint_names == ["j1"]
    with pytest.raises(optik.InvalidInputError, match="no moving joint"):
        optik.Robot.from_urdf(text, base="b", tip="c")
    multi = optik.Robot.from_urdf(text, tip=["c", "d"])
    assert multi.dof == 2 and multi.tips == ("c", "d")


def test_sub_base():
    text = urdf(J("j1", "revolute", "a", "b", LIM + '<origin xyz="0 0 1"/>')
                + J("j2", "revolute", "b", "c", LIM + '<origin xyz="1 0 0"/>'), ("a", "b", "c"))
    r = optik.Robot.from_urdf(text, base="b")
    assert r.dof == 1 and r.base == "b"
    np.testing.assert_allclose(r.fk([0.0])[:3, 3], [1, 0, 0])


@pytest.mark.parametrize(
    ("joints", "match", "exc"),
    [
        (J("j1", "floating", "a", "b"), "j1.*floating", optik.UnsupportedJointError),
        (J("j1", "planar", "a", "b"), "j1.*planar", optik.UnsupportedJointError),
        (J("j1", "revolute", "a", "b", LIM) + J("m", "revolute", "b", "c",
         LIM + '<mimic joint="j1"/>'), "'m'.*mimic", optik.UnsupportedJointError),
        (J("j1", "revolute", "a", "b", LIM) + J("j2", "revolute", "c", "b", LIM),
         "j2.*closed loop", optik.UnsupportedJointError),
        (J("j1", "revolute", "a", "b"), "no <limit>", optik.URDFError),
        (J("j1", "revolute", "a", "zz", LIM) + J("j2", "revolute", "a", "b", LIM),
         "unknown link 'zz'", optik.URDFError),
        (J("j1", "revolute", "a", "b", LIM + '<axis xyz="0 0 0"/>'), "zero axis",
         optik.URDFError),
        (J("j1", "revolute", "a", "b", LIM + '<origin xyz="0 0"/>'), "3 finite numbers",
         optik.URDFError),
        (J("j1", "revolute", "a", "b", LIM + '<origin xyz="0 0 x"/>'), "cannot read",
         optik.URDFError),
        (J("j1", "revolute", "a", "b", '<limit lower="2" upper="1" velocity="1"/>'),
         "lower limit", optik.URDFError),
    ],
)
def test_bad_joints(joints, match, exc):
    links = ("a", "b", "c") if "zz" in joints else None
    with pytest.raises(exc, match=match):
        optik.Robot.from_urdf(urdf(joints, links))


def test_malformed_files(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'></robot>")
    with pytest.raises(optik.URDFError, match=r"bad\.urdf.*invalid XML"):
        optik.Robot.from_urdf(bad)
    with pytest.raises(optik.URDFError, match="cannot read file"):
        optik.Robot.from_urdf(tmp_path / "missing.urdf")
    with pytest.raises(optik.URDFError, match="expected <robot>"):
        optik.Robot.from_urdf("<link name='a'/>")
    two_roots = urdf(J("j1", "revolute", "a", "b", LIM), ("a", "b", "c"))  # c is loose
    with pytest.raises(optik.URDFError, match="one root"):
        optik.Robot.from_urdf(two_roots)
    good = urdf(J("j1", "revolute", "a", "b", LIM), ("a", "b"))
    with pytest.raises(optik.URDFError, match="tip link 'q' not found"):
        optik.Robot.from_urdf(good, tip="q")
    with pytest.raises(optik.URDFError, match="not below"):
        optik.Robot.from_urdf(good, base="b", tip="a")
    assert issubclass(optik.URDFError, optik.OptikError)


def test_duplicate_names():
    with pytest.raises(optik.URDFError, match="duplicate link"):
        optik.Robot.from_urdf(urdf(J("j1", "revolute", "a", "b", LIM), ("a", "b", "b")))
    with pytest.raises(optik.URDFError, match="duplicate joint"):
        optik.Robot.from_urdf(urdf(J("j1", "revolute", "a", "b", LIM)
                                   + J("j1", "revolute", "b", "c", LIM)))


def test_base_frame_is_identity_and_still():
    r = optik.Robot.from_urdf(urdf(J("j1", "revolute", "a", "b", LIM)))
    np.testing.assert_array_equal(r.fk([0.3], "a"), np.eye(4))
    np.testing.assert_array_equal(r.jacobian([0.3], "a"), np.zeros((6, 1)))


def test_unsupported_joint_outside_chain_is_ignored():
    text = urdf(J("j1", "revolute", "a", "b", LIM) + J("fl", "floating", "a", "c"),
                ("a", "b", "c"))
    r = optik.Robot.from_urdf(text, tip="b")
    assert r.dof == 1
