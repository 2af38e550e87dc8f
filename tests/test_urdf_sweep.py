"""Every URDF of example-robot-data, loaded whole, vs Pinocchio: FK and both Jacobians of every
frame to 1e-9 (mimic joints included), and one IK solve per file verified by FK.

Pinocchio is built with ``mimic=True`` (mimic joints without a coordinate of their own, as in
optik). For the few files it refuses that way (a mimic listed before its master), it is built
with ``mimic=False`` and the mimic relation is applied here, by hand: still an independent check.
The fast run covers a sample; ``OPTIK_SLOW=1`` runs every file.
"""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest

import optik

from .conftest import erd_robots_dir

pin = pytest.importorskip("pinocchio")
ROBOTS = erd_robots_dir()
pytestmark = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data not installed")

FILES = sorted(str(p.relative_to(ROBOTS)) for p in ROBOTS.rglob("*.urdf")) if ROBOTS else []
FAST = {
    "panda_description/urdf/panda.urdf",  # arm + two fingers, one a mimic
    "kinova_description/robots/kinova.urdf",  # continuous joints
    "talos_data/robots/talos_left_arm.urdf",  # a gripper of mimic joints (multiplier -1)
    "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
    "so_arm_description/urdf/so100.urdf",
    "hector_description/robots/quadrotor_base.urdf",  # one link: refused, naming the file
}


def _pin_model(path: str):
    """(model, mimic_folded_by_pinocchio) or (None, None) when Pinocchio cannot read it."""
    try:
        return pin.buildModelFromUrdf(path, mimic=True), True
    except Exception:
        pass
    try:
        return pin.buildModelFromUrdf(path), False
    except Exception:
        return None, None


def _pin_q(model, names, q):
    """Pinocchio's configuration for joint positions by name (continuous: cos, sin)."""
    qp = pin.neutral(model)
    for name, qi in zip(names, q, strict=True):
        jm = model.joints[model.getJointId(name)]
        if jm.nq == 2:
            qp[jm.idx_q], qp[jm.idx_q + 1] = np.cos(qi), np.sin(qi)
        else:
            qp[jm.idx_q] = qi
    return qp


def _pin_columns(model, robot, folded):
    """(6, nv) Pinocchio Jacobian -> (6, dof) optik Jacobian, as a (nv, dof) matrix."""
    M = np.zeros((model.nv, robot.dof))
    for i, name in enumerate(robot.joint_names):
        M[model.joints[model.getJointId(name)].idx_v, i] = 1.0
    if not folded:  # d q_mimic / d q_master = multiplier
        for name, (master, a, _) in robot.mimic_joints.items():
            M[model.joints[model.getJointId(name)].idx_v, robot.joint_names.index(master)] += a
    return M


def _all_frames(robot):
    """One function q -> (FK of every frame, world Jacobian of every frame), stacked."""
    frames = list(robot.frames)
    T = ca.vertcat(*[robot.fk_expr(f) for f in frames])
    J = ca.vertcat(*[robot.jacobian_expr(f) for f in frames])
    Jl = ca.vertcat(*[robot.jacobian_expr(f, "local") for f in frames])
    fn = ca.Function("sweep", [robot.q_sym], [ca.densify(T), ca.densify(J), ca.densify(Jl)])
    return frames, fn


def _check_against_pinocchio(robot, model, folded, Q):
    frames, fn = _all_frames(robot)
    data = model.createData()
    bid = model.getFrameId(robot.base, pin.BODY)
    M = _pin_columns(model, robot, folded)
    names = robot.joint_names + ([] if folded else list(robot.mimic_joints))
    for q in Q:
        mq = robot.mimic_positions(q)
        qp = _pin_q(model, names, [*q, *(mq[n] for n in names[robot.dof:])])
        pin.forwardKinematics(model, data, qp)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, qp)
        T_all, J_all, Jl_all = (np.asarray(x) for x in fn(q))
        oMb = data.oMf[bid]
        Rb = oMb.rotation.T
        for k, f in enumerate(frames):
            assert model.existFrame(f, pin.BODY), f
            fid = model.getFrameId(f, pin.BODY)
            T_pin = oMb.actInv(data.oMf[fid]).homogeneous
            np.testing.assert_allclose(T_all[4 * k:4 * k + 4], T_pin, atol=1e-9, err_msg=f)
            Jp = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)
            Jp = np.vstack([Rb @ Jp[:3], Rb @ Jp[3:]]) @ M
            np.testing.assert_allclose(J_all[6 * k:6 * k + 6], Jp, atol=1e-9, err_msg=f)
            Jp = pin.getFrameJacobian(model, data, fid, pin.LOCAL).reshape(6, -1) @ M
            np.testing.assert_allclose(Jl_all[6 * k:6 * k + 6], Jp, atol=1e-9, err_msg=f)


def _arm_frame(robot):
    """The end of the longest arm chain: a chain to a tip, cut before any gripper joint (a
    mimic joint or the master of one), with the most joint coordinates."""
    grip = set(robot.mimic_joints) | {m for m, _, _ in robot.mimic_joints.values()}
    best, n_best = robot.base, 0
    for tip in robot.tips:
        frame, n = robot.base, 0
        for j in robot.model.chain(tip):
            if j.name in grip:
                break
            frame, n = j.child, n + j.moving
        if n > n_best:
            best, n_best = frame, n
    return best


def _check_ik(robot, rng, draws=3):
    """DLS from a random start to the pose of a random configuration (interior of the limits).

    DLS is local: from a random start, with 5 restarts, it reaches ~90 % of such targets on
    the 7-8 dof arms here (the rest stall at a limit), so up to ``draws`` targets are drawn and
    one must be reached. Success is checked by FK, independently of the solver's report.
    """
    frame = _arm_frame(robot)
    lo, hi = robot.sampling_bounds()
    messages = []
    for _ in range(draws):
        q_true = rng.uniform(0.9 * lo + 0.1 * hi, 0.1 * lo + 0.9 * hi)
        q0 = robot.random_configurations(1, rng=rng)[0]
        T = robot.fk(q_true, frame)
        res = optik.solve(robot, T, method="dls", frame=frame, q0=q0, restarts=5,
                          clamp_limits=True)
        T_got = robot.fk(res.q, frame)
        dp = np.linalg.norm(T_got[:3, 3] - T[:3, 3])
        R_err = T_got[:3, :3].T @ T[:3, :3]
        dr = np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1))
        assert res.position_error == pytest.approx(dp, abs=1e-9)
        if res.success:
            assert robot.within_limits(res.q) and dp < 1e-5 and dr < 1e-4
            return
        messages.append(res.message)
    pytest.fail(f"no IK success on frame {frame!r}: {messages}")


@pytest.mark.parametrize(
    "rel", [pytest.param(f, marks=() if f in FAST else pytest.mark.slow) for f in FILES])
def test_whole_file_matches_pinocchio(rel):
    path = str(ROBOTS / rel)
    model, folded = _pin_model(path)
    if model is None:  # optik reads it or refuses it with an error naming the file
        try:
            optik.Robot.from_urdf(path, compile=False)
        except optik.OptikError as exc:
            assert path in str(exc)
        pytest.skip("Pinocchio cannot read this file")
    if model.nq == 0:  # no joint, or a floating base only: nothing to solve for
        with pytest.raises(optik.InvalidInputError, match=re.escape(path)):
            optik.Robot.from_urdf(path, compile=False)
        return
    if not folded:  # Pinocchio refuses its mimic joints: optik follows them, or says why not
        try:
            optik.Robot.from_urdf(path, compile=False)
        except optik.UnsupportedJointError as exc:
            assert path in str(exc) and "mimic of" in str(exc) and exc.joint in str(exc)
            assert "not a joint of the file" in str(exc)
            return
    robot = optik.Robot.from_urdf(path, compile=False)
    assert model.nv == robot.dof + (0 if folded else len(robot.mimic_joints))
    rng = np.random.default_rng(11)
    _check_against_pinocchio(robot, model, folded, robot.random_configurations(3, rng=rng))
    _check_ik(robot, rng)


def test_panda_whole_arm_and_fingers():
    """The acceptance case: the arm and both fingers, one finger the other's mimic."""
    robot = optik.Robot.from_urdf(str(ROBOTS / "panda_description/urdf/panda.urdf"))
    assert robot.dof == 8 and robot.joint_names[-1] == "panda_finger_joint1"
    assert robot.mimic_joints == {"panda_finger_joint2": ("panda_finger_joint1", 1.0, 0.0)}
    assert {"panda_leftfinger", "panda_rightfinger", "panda_hand_tcp"} <= set(robot.tips)
    q = np.r_[np.zeros(7), 0.03]
    gap = robot.fk(q, "panda_leftfinger")[:3, 3] - robot.fk(q, "panda_rightfinger")[:3, 3]
    assert np.linalg.norm(gap) == pytest.approx(0.06, abs=1e-12)
    J = robot.jacobian(q, "panda_rightfinger")
    assert np.linalg.norm(J[:3, 7]) == pytest.approx(1.0)  # the finger slides with q[7]
