"""URDF parsing: joint kinds, chain selection, trees, and clear errors on bad files."""

import math
import re

import numpy as np
import pytest

import optik


@pytest.fixture(autouse=True)
def _on_the_vm(monkeypatch):
    """The parser is under test: CasADi's VM evaluates (bit-identical to the compiled path,
    which tests/test_robot.py and the URDF sweep cover), no small library compiled per test."""
    monkeypatch.setenv("OPTIK_COMPILE", "0")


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
         LIM + '<mimic joint="zz"/>'), "'m'.*mimic of 'zz'.*not a joint",
         optik.UnsupportedJointError),
        (J("f", "fixed", "a", "b") + J("m", "revolute", "b", "c", LIM + '<mimic joint="f"/>'),
         "'m'.*mimic of 'f'.*fixed", optik.UnsupportedJointError),
        (J("j1", "revolute", "a", "b", LIM + '<mimic joint="j2"/>')
         + J("j2", "revolute", "b", "c", LIM + '<mimic joint="j1"/>'), "cycle", optik.URDFError),
        (J("j1", "revolute", "a", "b", '<limit lower="-1" upper="1" velocity="-2"/>'),
         "velocity limit -2.0 is negative", optik.URDFError),
        (J("j1", "revolute", "a", "b", LIM + '<mimic joint="j1" multiplier="x"/>'),
         "multiplier='x' is not a number", optik.URDFError),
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


# ---------------------------------------------------------------- mimic joints
def _fd_jacobian(robot, q, frame, h=1e-6):
    """World Jacobian by central differences of FK: [d p; axial(dR R^T)]."""
    J = np.zeros((6, robot.dof))
    for i in range(robot.dof):
        e = np.zeros(robot.dof)
        e[i] = h
        Tp, Tm = robot.fk(q + e, frame), robot.fk(q - e, frame)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ robot.fk(q, frame)[:3, :3].T
        J[3:, i] = [W[2, 1], W[0, 2], W[1, 0]]
    return J


MIMIC_ARM = urdf(
    J("j1", "revolute", "a", "b", LIM + '<origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>')
    + J("j2", "revolute", "b", "c", LIM + '<origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>')
    + J("m1", "revolute", "c", "d", LIM + '<origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>'
        '<mimic joint="j2" multiplier="-2" offset="0.1"/>')
    + J("m2", "prismatic", "d", "e", LIM + '<origin xyz="0.2 0 0"/><axis xyz="1 0 0"/>'
        '<mimic joint="m1" multiplier="0.5"/>')  # a mimic of a mimic
    + J("f", "fixed", "e", "tool", '<origin xyz="0 0 0.1"/>'))


def test_mimic_joints_follow_their_master():
    r = optik.Robot.from_urdf(MIMIC_ARM)
    assert r.dof == 2 and r.joint_names == ["j1", "j2"] and r.tip == "tool"
    # m2 = 0.5 * m1 = 0.5 * (-2 j2 + 0.1): resolved to the independent joint
    assert r.mimic_joints == {"m1": ("j2", -2.0, 0.1), "m2": ("j2", -1.0, 0.05)}
    free = optik.Robot.from_urdf(MIMIC_ARM.replace('<mimic joint="j2" multiplier="-2" '
                                                   'offset="0.1"/>', "")
                                 .replace('<mimic joint="m1" multiplier="0.5"/>', ""))
    assert free.dof == 4
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1, 1, (5, 2)):
        mq = r.mimic_positions(q)
        assert mq == pytest.approx({"m1": -2 * q[1] + 0.1, "m2": -q[1] + 0.05})
        q_free = [q[0], q[1], mq["m1"], mq["m2"]]
        for frame in ("d", "e", "tool"):
            np.testing.assert_allclose(r.fk(q, frame), free.fk(q_free, frame), atol=1e-12)
        # the mimics' motion is folded into j2's column: chain rule on the free robot
        Jf = free.jacobian(q_free, "tool")
        folded = np.c_[Jf[:, 0], Jf[:, 1] - 2 * Jf[:, 2] - Jf[:, 3]]
        np.testing.assert_allclose(r.jacobian(q, "tool"), folded, atol=1e-12)
        np.testing.assert_allclose(r.jacobian(q, "tool"), _fd_jacobian(r, q, "tool"),
                                   atol=1e-7)
    # the robot's limits are the independent joints' (the mimics' own are documented as unused)
    np.testing.assert_allclose(r.lower, [-1, -1])


def test_mimic_of_a_joint_outside_the_selected_chain():
    text = urdf(J("j0", "revolute", "w", "a", LIM)
                + J("g1", "prismatic", "a", "left", LIM + '<axis xyz="0 1 0"/>')
                + J("g2", "prismatic", "a", "right", LIM + '<axis xyz="0 -1 0"/>'
                    '<mimic joint="g1"/>')
                + J("other", "revolute", "w", "z", LIM))
    r = optik.Robot.from_urdf(text, tip="right")  # the master's branch joins the model
    assert r.joint_names == ["j0", "g1"] and r.tips == ("right",) and "left" in r.frames
    np.testing.assert_allclose(r.fk([0.0, 0.3])[:3, 3], [0, -0.3, 0], atol=1e-15)
    np.testing.assert_allclose(r.jacobian([0.0, 0.3])[:3, 1], [0, -1, 0])
    with pytest.raises(optik.UnsupportedJointError, match=r"'g2'.*mimic of 'g1'.*not below"):
        optik.Robot.from_urdf(text.replace('parent link="a"/><child link="left"',
                                           'parent link="z"/><child link="left"'),
                              base="a")  # the master hangs from another branch


# ---------------------------------------------------------------- whole files, bases
def test_floating_and_planar_root_name_the_fixed_base_part():
    for kind in ("floating", "planar"):
        text = urdf(J("root_joint", kind, "world", "pelvis")
                    + J("j1", "revolute", "pelvis", "arm", LIM))
        with pytest.raises(optik.UnsupportedJointError,
                           match=rf"'root_joint'.*{kind}.*base='pelvis'") as info:
            optik.Robot.from_urdf(text)
        assert info.value.joint == "root_joint"
        r = optik.Robot.from_urdf(text, base="pelvis")  # the fixed-base part below it
        assert r.dof == 1 and r.base == "pelvis"


def test_cycle_not_connected_to_the_root_is_refused():
    text = urdf(J("j1", "revolute", "a", "b", LIM) + J("c1", "revolute", "c", "d", LIM)
                + J("c2", "revolute", "d", "c", LIM))
    with pytest.raises(optik.UnsupportedJointError, match=r"closed loop.*'c'.*'d'.*root"):
        optik.Robot.from_urdf(text)


def test_huge_axis_is_normalised():
    r = optik.Robot.from_urdf(urdf(J("j1", "revolute", "a", "b",
                                     LIM + '<axis xyz="1e200 1e200 0"/>')))
    np.testing.assert_allclose(r.model.joints[0].axis, [2 ** -0.5, 2 ** -0.5, 0], rtol=1e-15)
    R = r.fk([0.5])[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R @ [1, 1, 0], [1, 1, 0], atol=1e-15)  # rotates about it


def test_tiny_axis_is_normalised():
    r = optik.Robot.from_urdf(urdf(J("j1", "prismatic", "a", "b",
                                     LIM + '<axis xyz="0 3e-300 0"/>')))
    np.testing.assert_allclose(r.fk([0.5])[:3, 3], [0, 0.5, 0])


def test_names_with_unicode_and_double_underscores_load():
    text = urdf(J("jöint__1", "revolute", "bäse", "tool__0", LIM)).replace('name="t"',
                                                                            'name="my robot!"')
    r = optik.Robot.from_urdf(text)
    assert r.joint_names == ["jöint__1"] and r.tip == "tool__0" and r.base == "bäse"


# ---------------------------------------------------------------- inputs and files
def test_paths_of_every_kind(tmp_path):
    f = tmp_path / "arm.urdf"
    text = urdf(J("j1", "revolute", "a", "b", LIM))
    f.write_text(text, encoding="utf-8")
    for path in (f, str(f), bytes(f), text, text.encode()):
        assert optik.Robot.from_urdf(path).dof == 1
    with pytest.raises(optik.InvalidInputError, match="file path"):
        optik.Robot.from_urdf(12)  # type: ignore[arg-type]


def test_non_utf8_file_names_the_file(tmp_path):
    f = tmp_path / "latin.urdf"
    body = urdf(J("j1", "revolute", "a", "b", LIM)).replace('name="t"', 'name="bras\xe9"')
    for head in ("", '<?xml version="1.0" encoding="ISO-8859-1"?>'):
        f.write_bytes((head + body).encode("latin-1"))
        with pytest.raises(optik.URDFError, match=r"latin\.urdf.*not UTF-8.*0xe9"):
            optik.Robot.from_urdf(f)


def test_zero_dof_file_names_the_file(tmp_path):
    f = tmp_path / "still.urdf"
    f.write_text(urdf(J("f", "fixed", "a", "b")))
    with pytest.raises(optik.InvalidInputError, match=r"still\.urdf.*no moving joint"):
        optik.Robot.from_urdf(f)


def test_complex_and_string_input_refused():
    r = optik.Robot.from_urdf(urdf(J("j1", "revolute", "a", "b", LIM)))
    with pytest.raises(optik.InvalidInputError, match="complex"):
        r.fk(np.array([0.5 + 1e-3j]))
    with pytest.raises(optik.InvalidInputError, match="complex"):
        r.fk([0.5j])
    with pytest.raises(optik.InvalidInputError, match="numeric"):
        r.fk(["0.5"])
    np.testing.assert_array_equal(r.fk(np.array([0.5 + 0j]).real), r.fk([0.5]))


def test_xml_text_with_a_byte_order_mark():
    r = optik.Robot.from_urdf("\ufeff" + urdf(J("j1", "revolute", "a", "b", LIM)))
    assert r.dof == 1


@pytest.mark.parametrize("kw", [{"tip": 5}, {"tip": []}, {"tip": ["b", 3]}, {"base": 1.5}])
def test_bad_base_or_tip_type(kw):
    with pytest.raises(optik.InvalidInputError, match="link name"):
        optik.Robot.from_urdf(urdf(J("j1", "revolute", "a", "b", LIM)), **kw)
