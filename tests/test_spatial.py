"""Tests of optik.spatial (numpy) and optik.spatial.sym (CasADi twins)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import optik.spatial as sp
import optik.spatial._generic as gen
import optik.spatial.sym as sy
from optik.exceptions import (
    InvalidInputError,
    InvalidOptionError,
    NonFiniteError,
    ShapeError,
)

PI = math.pi
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FEW = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
KINDS = sp.ORIENTATION_ERRORS


# ----------------------------------------------------------------- references
def ref_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues with a unit axis, independent of the library."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def ref_rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ref_ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def ref_rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def is_rotation(R, tol=1e-12):
    return np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1) < tol


# ----------------------------------------------------------------- strategies
coord = st.floats(-1.0, 1.0, allow_nan=False)
axes = (
    st.tuples(coord, coord, coord)
    .map(np.array)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: v / np.linalg.norm(v))
)
# angles in [0, pi], with weight on the delicate places
angles = st.one_of(
    st.floats(0.0, PI),
    st.just(0.0),
    st.just(PI),
    st.floats(-9.0, -3.0).map(lambda e: PI - 10.0**e),
    st.floats(-12.0, -3.0).map(lambda e: 10.0**e),
    st.floats(-3.0, 0.0).map(lambda e: 10.0**e),  # across the Taylor thresholds
)
rotations = st.builds(ref_rotation, axes, angles)
angles_lt_pi = st.one_of(
    st.floats(0.0, PI - 1e-9),
    st.just(0.0),
    st.floats(-9.0, -3.0).map(lambda e: PI - 10.0**e),
    st.floats(-12.0, -3.0).map(lambda e: 10.0**e),
    st.floats(-3.0, 0.0).map(lambda e: 10.0**e),
)
rotvecs_lt_pi = st.builds(lambda u, a: a * u, axes, angles_lt_pi)
translations = st.tuples(*[st.floats(-10.0, 10.0)] * 3).map(np.array)
transforms = st.builds(lambda R, p: sp.make_transform(R, p), rotations, translations)
quats = (
    st.tuples(coord, coord, coord, coord)
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)
angle_pm_pi = st.floats(-PI + 1e-9, PI)
rpy_regular = st.tuples(angle_pm_pi, st.floats(-PI / 2 + 1e-3, PI / 2 - 1e-3), angle_pm_pi).map(
    np.array
)
zyz_regular = st.tuples(angle_pm_pi, st.floats(1e-3, PI - 1e-3), angle_pm_pi).map(np.array)


def ang_diff(a, b):
    """Difference of angles, wrapped to [-pi, pi]."""
    return (np.asarray(a) - np.asarray(b) + PI) % (2 * PI) - PI


# ----------------------------------------------------------------- basic maps
def test_rot_xyz_match_reference():
    for a in (0.0, 0.3, -2.0, PI):
        np.testing.assert_allclose(sp.rot_x(a), ref_rx(a), atol=1e-15)
        np.testing.assert_allclose(sp.rot_y(a), ref_ry(a), atol=1e-15)
        np.testing.assert_allclose(sp.rot_z(a), ref_rz(a), atol=1e-15)
        np.testing.assert_allclose(sp.exp_so3([a, 0, 0]), ref_rx(a), atol=1e-15)


@SETTINGS
@given(st.tuples(coord, coord, coord).map(np.array), st.tuples(coord, coord, coord).map(np.array))
def test_skew_vee(w, u):
    S = sp.skew(w)
    np.testing.assert_allclose(S @ u, np.cross(w, u), atol=1e-15)
    np.testing.assert_array_equal(S, -S.T)
    np.testing.assert_array_equal(sp.vee(S), w)


@SETTINGS
@given(axes, angles)
def test_exp_so3_matches_rodrigues(axis, angle):
    R = sp.exp_so3(angle * axis)
    np.testing.assert_allclose(R, ref_rotation(axis, angle), atol=1e-14)
    assert is_rotation(R)


@SETTINGS
@given(rotations)
def test_exp_log_so3(R):
    w = sp.log_so3(R)
    assert np.linalg.norm(w) <= PI + 1e-15
    np.testing.assert_allclose(sp.exp_so3(w), R, atol=1e-12)


@SETTINGS
@given(rotvecs_lt_pi)
def test_log_exp_so3(w):
    np.testing.assert_allclose(sp.log_so3(sp.exp_so3(w)), w, rtol=0, atol=1e-12)


@SETTINGS
@given(axes, st.floats(-9.0, -3.0))
def test_log_so3_accuracy_near_pi(axis, e):
    angle = PI - 10.0**e
    w = sp.log_so3(ref_rotation(axis, angle))
    np.testing.assert_allclose(w, angle * axis, rtol=0, atol=1e-12)


def test_log_so3_exactly_pi_and_identity():
    np.testing.assert_array_equal(sp.log_so3(np.eye(3)), np.zeros(3))
    for R in (np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):
        w = sp.log_so3(R)
        assert abs(np.linalg.norm(w) - PI) < 1e-15
        np.testing.assert_allclose(sp.exp_so3(w), R, atol=1e-15)
    R = ref_rotation(np.array([1.0, 1.0, 1.0]), PI)
    np.testing.assert_allclose(sp.exp_so3(sp.log_so3(R)), R, atol=1e-14)


# ----------------------------------------------------------------- quaternions
@SETTINGS
@given(rotations)
def test_matrix_quat_matrix(R):
    q = sp.quat_from_matrix(R)
    assert q[0] >= 0
    assert abs(np.linalg.norm(q) - 1) < 1e-15
    np.testing.assert_allclose(sp.matrix_from_quat(q), R, atol=1e-14)


@SETTINGS
@given(quats, st.floats(1e-3, 1e3))
def test_quat_matrix_quat(q, scale):
    R = sp.matrix_from_quat(scale * q)  # normalizes
    assert is_rotation(R)
    q2 = sp.quat_from_matrix(R)
    assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-14


@SETTINGS
@given(quats, quats)
def test_quat_multiply_composes(a, b):
    ab = sp.quat_multiply(a, b)
    np.testing.assert_allclose(
        sp.matrix_from_quat(ab), sp.matrix_from_quat(a) @ sp.matrix_from_quat(b), atol=1e-14
    )


def test_quat_conventions():
    # scalar first: a quarter turn about z
    q = np.array([math.cos(PI / 4), 0, 0, math.sin(PI / 4)])
    np.testing.assert_allclose(sp.matrix_from_quat(q), ref_rz(PI / 2), atol=1e-15)
    np.testing.assert_allclose(sp.quat_from_matrix(np.eye(3)), [1, 0, 0, 0])
    np.testing.assert_allclose(
        sp.matrix_from_quat([1e-200, 1e-200, 0, 0]), ref_rx(PI / 2), atol=1e-15
    )
    np.testing.assert_allclose(sp.matrix_from_quat([1e200, 0, 0, 0]), np.eye(3))


# ----------------------------------------------------------------- Euler angles
@SETTINGS
@given(rpy_regular)
def test_rpy_roundtrip(rpy):
    R = sp.matrix_from_rpy(rpy)
    np.testing.assert_allclose(R, ref_rz(rpy[2]) @ ref_ry(rpy[1]) @ ref_rx(rpy[0]), atol=1e-15)
    back = sp.rpy_from_matrix(R)
    np.testing.assert_allclose(ang_diff(back, rpy), 0, atol=1e-9)
    assert np.all(back > -PI) and np.all(back <= PI)


@SETTINGS
@given(rotations)
def test_matrix_rpy_matrix_everywhere(R):
    rpy = sp.rpy_from_matrix(R)
    assert -PI < rpy[0] <= PI and -PI / 2 <= rpy[1] <= PI / 2 and -PI < rpy[2] <= PI
    np.testing.assert_allclose(sp.matrix_from_rpy(rpy), R, atol=1e-12)


@pytest.mark.parametrize("pitch", [PI / 2, -PI / 2])
@pytest.mark.parametrize("roll,yaw", [(0.3, -1.2), (2.0, 3.0), (0.0, PI)])
def test_rpy_gimbal_lock(pitch, roll, yaw):
    R = ref_rz(yaw) @ ref_ry(pitch) @ ref_rx(roll)  # lock up to rounding
    exact = ref_rz(yaw) @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]) @ ref_rx(roll)
    if pitch < 0:
        exact = ref_rz(yaw) @ np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]]) @ ref_rx(roll)
    np.testing.assert_allclose(R, exact, atol=1e-15)
    for M in (R, exact):
        rpy = sp.rpy_from_matrix(M)
        assert rpy[0] == 0.0 and rpy[1] == pitch
        np.testing.assert_allclose(sp.matrix_from_rpy(rpy), M, atol=1e-14)
    rpy = sp.rpy_from_matrix(R)
    rpy = sp.rpy_from_matrix(R)
    assert rpy[0] == 0.0
    np.testing.assert_allclose(sp.matrix_from_rpy(rpy), R, atol=1e-14)


near_lock = st.tuples(st.sampled_from([1.0, -1.0]), st.floats(-17.0, -3.0)).map(
    lambda t: t[0] * 10.0 ** t[1]
)


@SETTINGS
@given(angle_pm_pi, near_lock, angle_pm_pi)
def test_rpy_near_gimbal_lock_reconstructs(roll, gap, yaw):
    pitch = math.copysign(PI / 2, gap) - gap  # |pitch| just below pi/2
    R = ref_rz(yaw) @ ref_ry(pitch) @ ref_rx(roll)
    rpy = sp.rpy_from_matrix(R)
    np.testing.assert_allclose(sp.matrix_from_rpy(rpy), R, atol=1e-14)
    assert abs(rpy[1] - pitch) < 1e-8


@SETTINGS
@given(angle_pm_pi, near_lock, angle_pm_pi, st.sampled_from([1, -1]))
def test_zyz_near_gimbal_lock_reconstructs(phi, gap, psi, branch):
    theta = abs(gap) if gap > 0 else PI - abs(gap)
    R = ref_rz(phi) @ ref_ry(theta) @ ref_rz(psi)
    zyz = sp.zyz_from_matrix(R, branch=branch)
    np.testing.assert_allclose(sp.matrix_from_zyz(zyz), R, atol=1e-14)


@SETTINGS
@given(zyz_regular)
def test_zyz_roundtrip_and_branches(zyz):
    R = sp.matrix_from_zyz(zyz)
    np.testing.assert_allclose(R, ref_rz(zyz[0]) @ ref_ry(zyz[1]) @ ref_rz(zyz[2]), atol=1e-15)
    a = sp.zyz_from_matrix(R)
    np.testing.assert_allclose(ang_diff(a, zyz), 0, atol=1e-9)
    b = sp.zyz_from_matrix(R, branch=-1)
    assert 0 < a[1] < PI and -PI < b[1] < 0
    np.testing.assert_allclose(ang_diff(b, [a[0] + PI, -a[1], a[2] + PI]), 0, atol=1e-12)
    for e in (a, b):
        assert np.all(e > -PI) and np.all(e <= PI)
        np.testing.assert_allclose(sp.matrix_from_zyz(e), R, atol=1e-12)


@SETTINGS
@given(rotations, st.sampled_from([1, -1]))
def test_matrix_zyz_matrix_everywhere(R, branch):
    zyz = sp.zyz_from_matrix(R, branch=branch)
    np.testing.assert_allclose(sp.matrix_from_zyz(zyz), R, atol=1e-12)


@pytest.mark.parametrize("theta", [0.0, PI])
@pytest.mark.parametrize("branch", [1, -1])
def test_zyz_gimbal_lock(theta, branch):
    R = ref_rz(0.7) @ ref_ry(theta) @ ref_rz(-2.1)
    zyz = sp.zyz_from_matrix(R, branch=branch)
    assert zyz[1] == theta and zyz[2] == 0.0
    np.testing.assert_allclose(sp.matrix_from_zyz(zyz), R, atol=1e-14)


def _omega_fd(f, x, xdot, h=1e-6):
    """World angular velocity of R(x(t)), x(t) = x + t xdot, by central differences."""
    Rdot = (f(x + h * xdot) - f(x - h * xdot)) / (2 * h)
    return sp.vee(Rdot @ f(x).T)


@SETTINGS
@given(rpy_regular, st.tuples(coord, coord, coord).map(np.array))
def test_rpy_rate_matrix(rpy, rate):
    np.testing.assert_allclose(
        sp.rpy_rate_matrix(rpy) @ rate, _omega_fd(sp.matrix_from_rpy, rpy, rate), atol=1e-8
    )


@SETTINGS
@given(zyz_regular, st.tuples(coord, coord, coord).map(np.array))
def test_zyz_rate_matrix(zyz, rate):
    np.testing.assert_allclose(
        sp.zyz_rate_matrix(zyz) @ rate, _omega_fd(sp.matrix_from_zyz, zyz, rate), atol=1e-8
    )


# ----------------------------------------------------------------- SE(3)
@SETTINGS
@given(transforms)
def test_exp_log_se3(T):
    xi = sp.log_se3(T)
    np.testing.assert_allclose(sp.exp_se3(xi), T, atol=1e-11)


@SETTINGS
@given(translations, rotvecs_lt_pi)
def test_log_exp_se3(v, w):
    xi = np.concatenate([v, w])
    T = sp.exp_se3(xi)
    np.testing.assert_allclose(T[:3, :3], sp.exp_so3(w), atol=1e-15)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(sp.log_se3(T), xi, rtol=0, atol=1e-9)


def _hat(xi):
    X = np.zeros((4, 4))
    X[:3, :3] = sp.skew(xi[3:])
    X[:3, 3] = xi[:3]
    return X


@SETTINGS
@given(translations, rotvecs_lt_pi)
def test_exp_se3_matches_expm(v, w):
    from scipy.linalg import expm

    xi = np.concatenate([v, w])
    np.testing.assert_allclose(sp.exp_se3(xi), expm(_hat(xi)), rtol=0, atol=1e-13)
    np.testing.assert_allclose(sp.exp_so3(w), expm(sp.skew(w)), rtol=0, atol=1e-14)


# the Taylor thresholds are at theta^2 = 1e-2 (exp, log_se3) and |v|^2/w^2 = 1e-6 (log)
SWEEP = sorted(
    {*np.logspace(-9, 0.49, 30), *[0.1 * (1 + d) for d in (-1e-12, 0, 1e-12)]}
    | {2 * math.atan(1e-3) * (1 + d) for d in (-1e-12, 0, 1e-12)}
)


@pytest.mark.parametrize("angle", SWEEP)
def test_round_trips_across_thresholds(angle):
    axis = np.array([0.48, -0.6, 0.64])
    w = angle * axis
    p = np.array([3.0, -7.0, 5.0])
    np.testing.assert_allclose(sp.log_so3(sp.exp_so3(w)), w, rtol=0, atol=2e-16 * max(1, angle))
    xi = np.concatenate([p, w])
    np.testing.assert_allclose(sp.log_se3(sp.exp_se3(xi)), xi, rtol=0, atol=1e-14)
    np.testing.assert_allclose(sp.exp_so3(w), ref_rotation(axis, angle), rtol=0, atol=4e-15)


def test_exp_se3_pure_translation_and_screw():
    np.testing.assert_allclose(
        sp.exp_se3([1, 2, 3, 0, 0, 0]), sp.make_transform(np.eye(3), [1, 2, 3])
    )
    # screw about z through the origin: v = (0, 0, h), w = (0, 0, a)
    T = sp.exp_se3([0, 0, 2.0, 0, 0, PI / 2])
    np.testing.assert_allclose(T, sp.make_transform(ref_rz(PI / 2), [0, 0, 2.0]), atol=1e-15)
    # linear first: a rotation about z of the point offset by the linear part
    # a pure rotation about the axis (0, 0, 1) through q has v = -w x q, p = (I - R) q
    q = np.array([1.0 / PI, 0.0, 0.0])
    xi = np.concatenate([-np.cross([0, 0, PI], q), [0.0, 0.0, PI]])
    np.testing.assert_allclose(xi[:3], [0.0, -1.0, 0.0], atol=1e-15)
    T = sp.exp_se3(xi)
    np.testing.assert_allclose(T[:3, 3], (np.eye(3) - ref_rz(PI)) @ q, atol=1e-15)


@SETTINGS
@given(transforms, transforms)
def test_inverse_transform_and_body_twist(T, T_d):
    Ti = sp.inverse_transform(T)
    np.testing.assert_allclose(Ti @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(sp.body_twist(T, T), np.zeros(6), atol=1e-15)
    tw = sp.body_twist(T, T_d)
    np.testing.assert_allclose(T @ sp.exp_se3(tw), T_d, atol=1e-10)
    if not np.allclose(T, T_d, atol=1e-9):
        assert np.linalg.norm(tw) > 1e-10


# ----------------------------------------------------------------- errors
@SETTINGS
@given(rotations, st.sampled_from(["rotvec", "cross", "quaternion"]))
def test_orientation_error_zero_at_target(R, kind):
    np.testing.assert_allclose(sp.orientation_error(R, R, kind), 0, atol=1e-15)


@SETTINGS
@given(rpy_regular, st.sampled_from(["rpy", "zyz"]))
def test_euler_orientation_error_zero_at_target(rpy, kind):
    R = sp.matrix_from_rpy(rpy)
    np.testing.assert_array_equal(sp.orientation_error(R, R, kind), np.zeros(3))


@SETTINGS
@given(rotations, axes, angles)
def test_orientation_error_nonzero_and_magnitudes(R, axis, angle):
    R_d = ref_rotation(axis, angle) @ R  # world-frame rotation by angle about axis
    e_rv = sp.orientation_error(R, R_d, "rotvec")
    e_cr = sp.orientation_error(R, R_d, "cross")
    e_q = sp.orientation_error(R, R_d, "quaternion")
    # rotvec is the world-frame rotation vector: exp(e) R = R_d
    np.testing.assert_allclose(sp.exp_so3(e_rv) @ R, R_d, atol=1e-12)
    assert abs(np.linalg.norm(e_rv) - angle) < 1e-12
    # quaternion error = sin(angle/2) * axis (up to the sign of the axis at a half turn)
    assert abs(np.linalg.norm(e_q) - math.sin(angle / 2)) < 1e-12
    # cross error = sin(angle) * axis: zero again at a half turn
    assert abs(np.linalg.norm(e_cr) - math.sin(angle)) < 1e-12
    if angle < PI - 1e-9:
        np.testing.assert_allclose(e_q, math.sin(angle / 2) * axis, atol=1e-12)
        np.testing.assert_allclose(e_cr, math.sin(angle) * axis, atol=1e-12)
    if angle > 1e-9:
        assert np.linalg.norm(e_rv) > 0 and np.linalg.norm(e_q) > 0
        if angle < PI - 1e-3:
            assert np.linalg.norm(e_cr) > 0


@pytest.mark.parametrize("axis", [np.array([1.0, 0, 0]), np.array([1.0, -2.0, 0.5])])
def test_cross_error_vanishes_at_half_turn(axis):
    """The documented defect of the 'cross' error: zero at a half turn, others are not."""
    R = ref_rotation(np.array([0.3, 0.2, -1.0]), 0.8)
    R_d = ref_rotation(axis, PI) @ R
    assert np.linalg.norm(sp.orientation_error(R, R_d, "cross")) < 1e-15
    assert abs(np.linalg.norm(sp.orientation_error(R, R_d, "quaternion")) - 1) < 1e-14
    assert abs(np.linalg.norm(sp.orientation_error(R, R_d, "rotvec")) - PI) < 1e-14


@SETTINGS
@given(rpy_regular, rpy_regular)
def test_rpy_error(a, b):
    e = sp.orientation_error(sp.matrix_from_rpy(a), sp.matrix_from_rpy(b), "rpy")
    np.testing.assert_allclose(ang_diff(e, b - a), 0, atol=1e-9)
    assert np.all(e > -PI) and np.all(e <= PI)
    if np.abs(ang_diff(a, b)).max() > 1e-6:
        assert np.abs(e).max() > 0


@SETTINGS
@given(zyz_regular, zyz_regular)
def test_zyz_error(a, b):
    e = sp.orientation_error(sp.matrix_from_zyz(a), sp.matrix_from_zyz(b), "zyz")
    np.testing.assert_allclose(ang_diff(e, b - a), 0, atol=1e-9)
    if np.abs(ang_diff(a, b)).max() > 1e-6:
        assert np.abs(e).max() > 0


@SETTINGS
@given(rotations, rotations)
def test_angle_between(R1, R2):
    a = sp.angle_between(R1, R2)
    assert isinstance(a, float) and 0 <= a <= PI
    assert abs(a - np.linalg.norm(sp.log_so3(R1.T @ R2))) < 1e-12
    assert abs(a - sp.angle_between(R2, R1)) < 1e-12
    assert sp.angle_between(R1, R1) < 1e-15


# ----------------------------------------------------------------- CasADi twins
def _sx_function(fun, shapes, **kw):
    args = [ca.SX.sym(f"x{i}", *s) for i, s in enumerate(shapes)]
    return ca.Function("f", args, [fun(*args, **kw)])


def _to_num(x):
    return np.array(ca.DM(x), dtype=float)


CASES = [
    # name, numpy args builder from (R1, R2, T1, T2, w, xi, q1, q2, rpy), symbolic shapes
    ("skew", lambda d: (d["w"],), [(3, 1)]),
    ("vee", lambda d: (d["R1"],), [(3, 3)]),
    ("rot_x", lambda d: (d["w"][0],), [(1, 1)]),
    ("rot_y", lambda d: (d["w"][1],), [(1, 1)]),
    ("rot_z", lambda d: (d["w"][2],), [(1, 1)]),
    ("exp_so3", lambda d: (d["w"],), [(3, 1)]),
    ("log_so3", lambda d: (d["R1"],), [(3, 3)]),
    ("exp_se3", lambda d: (d["xi"],), [(6, 1)]),
    ("log_se3", lambda d: (d["T1"],), [(4, 4)]),
    ("make_transform", lambda d: (d["R1"], d["xi"][:3]), [(3, 3), (3, 1)]),
    ("inverse_transform", lambda d: (d["T1"],), [(4, 4)]),
    ("quat_from_matrix", lambda d: (d["R1"],), [(3, 3)]),
    ("matrix_from_quat", lambda d: (d["q1"],), [(4, 1)]),
    ("quat_multiply", lambda d: (d["q1"], d["q2"]), [(4, 1), (4, 1)]),
    ("rpy_from_matrix", lambda d: (d["R1"],), [(3, 3)]),
    ("matrix_from_rpy", lambda d: (d["rpy"],), [(3, 1)]),
    ("zyz_from_matrix", lambda d: (d["R1"],), [(3, 3)]),
    ("matrix_from_zyz", lambda d: (d["rpy"],), [(3, 1)]),
    ("rpy_rate_matrix", lambda d: (d["rpy"],), [(3, 1)]),
    ("zyz_rate_matrix", lambda d: (d["rpy"],), [(3, 1)]),
    ("angle_between", lambda d: (d["R1"], d["R2"]), [(3, 3), (3, 3)]),
    ("body_twist", lambda d: (d["T1"], d["T2"]), [(4, 4), (4, 4)]),
]
CASES += [
    (f"orientation_error[{k}]", lambda d: (d["R1"], d["R2"]), [(3, 3), (3, 3)]) for k in KINDS
]
CASES += [("zyz_from_matrix[-1]", lambda d: (d["R1"],), [(3, 3)])]


def _resolve(name):
    kw = {}
    if name.startswith("orientation_error["):
        kw = {"kind": name[len("orientation_error[") : -1]}
        name = "orientation_error"
    elif name == "zyz_from_matrix[-1]":
        kw = {"branch": -1}
        name = "zyz_from_matrix"
    return getattr(sp, name), getattr(sy, name), kw


SX_FUNCS = {
    name: _sx_function(_resolve(name)[1], shapes, **_resolve(name)[2]) for name, _, shapes in CASES
}

data = st.fixed_dictionaries(
    {
        "R1": rotations,
        "R2": rotations,
        "T1": transforms,
        "T2": transforms,
        "w": st.one_of(rotvecs_lt_pi, st.builds(lambda u, a: a * u, axes, st.floats(0, 20))),
        "xi": st.builds(lambda v, w: np.concatenate([v, w]), translations, rotvecs_lt_pi),
        "q1": quats,
        "q2": quats,
        "rpy": st.tuples(*[st.floats(-4.0, 4.0)] * 3).map(np.array),
    }
)


@pytest.mark.parametrize("name,build,shapes", CASES, ids=[c[0] for c in CASES])
@FEW
@given(d=data)
def test_casadi_twin_agrees_with_numpy(name, build, shapes, d):
    fnp, fsym, kw = _resolve(name)
    args = build(d)
    expected = np.asarray(fnp(*args, **kw), dtype=float)
    got = _to_num(SX_FUNCS[name](*args))
    if name == "log_so3" or name.startswith("orientation_error[rotvec") or name == "body_twist":
        # at exactly a half turn the axis sign may legitimately differ
        if abs(np.linalg.norm(expected[-3:]) - PI) < 1e-6:
            return
    np.testing.assert_allclose(got.reshape(expected.shape), expected, rtol=0, atol=1e-12)
    # DM input gives the same numbers without building a Function
    direct = _to_num(fsym(*[ca.DM(np.asarray(a, float)) for a in args], **kw))
    np.testing.assert_allclose(direct.reshape(expected.shape), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name,build,shapes", CASES, ids=[c[0] for c in CASES])
def test_casadi_twin_mx(name, build, shapes):
    fnp, fsym, kw = _resolve(name)
    rng = np.random.default_rng(7)
    d = {
        "R1": ref_rotation(rng.normal(size=3), 2.0),
        "R2": ref_rotation(rng.normal(size=3), 0.7),
        "T1": sp.make_transform(ref_rotation(rng.normal(size=3), 1.5), rng.normal(size=3)),
        "T2": sp.make_transform(ref_rotation(rng.normal(size=3), 3.0), rng.normal(size=3)),
        "w": rng.normal(size=3),
        "xi": rng.normal(size=6),
        "q1": rng.normal(size=4),
        "q2": rng.normal(size=4),
        "rpy": rng.normal(size=3),
    }
    args = build(d)
    syms = [ca.MX.sym(f"x{i}", *s) for i, s in enumerate(shapes)]
    f = ca.Function("f", syms, [fsym(*syms, **kw)])
    expected = np.asarray(fnp(*args, **kw), dtype=float)
    got = _to_num(f(*[np.asarray(a, float) for a in args]))
    np.testing.assert_allclose(got.reshape(expected.shape), expected, rtol=0, atol=1e-12)


def test_casadi_twin_mx_and_mixed_inputs():
    R = ref_rotation(np.array([0.2, 0.5, -1.0]), 2.5)
    R_d = ref_rotation(np.array([1.0, 0.1, 0.0]), 0.4)
    X = ca.MX.sym("X", 3, 3)
    for kind in KINDS:
        f = ca.Function("f", [X], [sy.orientation_error(X, R_d, kind)])  # MX with numpy
        np.testing.assert_allclose(
            _to_num(f(R)).ravel(), sp.orientation_error(R, R_d, kind), atol=1e-12
        )
    w = ca.MX.sym("w", 1, 3)  # a row is accepted
    f = ca.Function("f", [w], [sy.exp_so3(w)])
    np.testing.assert_allclose(
        _to_num(f(np.array([[0.1, 0.2, 0.3]]))), sp.exp_so3([0.1, 0.2, 0.3]), atol=1e-15
    )
    assert sy.log_so3(ca.SX.sym("R", 3, 3)).shape == (3, 1)
    assert sy.angle_between(np.eye(3), R).shape == (1, 1)


# ----------------------------------------------------------------- derivatives
H = 1e-6
TOL = 1e-6


def _fd(f, x, h=H):
    """Central finite-difference Jacobian of f (flat output) at x (flat)."""
    x = np.asarray(x, float).ravel()
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.ravel(f(x + e)) - np.ravel(f(x - e))) / (2 * h))
    return np.array(cols).T


def _jac_sx(fun, shape, x0):
    """casadi.jacobian of vec(fun(X)) w.r.t. vec(X) (column-major) at X = x0."""
    X = ca.SX.sym("X", *shape)
    y = fun(X)
    J = ca.Function("J", [X], [ca.jacobian(ca.vec(y), ca.vec(X))])
    return _to_num(J(np.asarray(x0, float).reshape(shape)))


def _vec_cm(M):
    return np.asarray(M, float).ravel(order="F")


def _check_jac(sym_fun, np_fun, shape, x0, tol=TOL):
    J = _jac_sx(sym_fun, shape, x0)
    assert np.all(np.isfinite(J))
    x0 = np.asarray(x0, float)

    def f(v):
        return _vec_cm(np_fun(v.reshape(shape, order="F").reshape(x0.shape)))

    J_fd = _fd(f, _vec_cm(x0.reshape(shape)))
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=tol)
    return J


def test_jacobian_exp_so3_at_zero():
    J = _check_jac(sy.exp_so3, sp.exp_so3, (3, 1), np.zeros(3))
    exact = np.column_stack([_vec_cm(sp.skew(e)) for e in np.eye(3)])
    np.testing.assert_allclose(J, exact, atol=1e-15)


@pytest.mark.parametrize("axis", [np.array([1.0, 0, 0]), np.array([0.3, -0.8, 0.5])])
def test_jacobian_exp_so3_near_pi(axis):
    w = (PI - 1e-6) * axis / np.linalg.norm(axis)
    _check_jac(sy.exp_so3, sp.exp_so3, (3, 1), w)


def test_jacobian_log_so3_at_identity():
    J = _check_jac(sy.log_so3, sp.log_so3, (3, 3), np.eye(3))
    # tangent space: d log(exp(d)) / dd = I at 0
    d = ca.SX.sym("d", 3)
    Jt = ca.Function("J", [d], [ca.jacobian(sy.log_so3(sy.exp_so3(d)), d)])
    np.testing.assert_allclose(_to_num(Jt(np.zeros(3))), np.eye(3), atol=1e-15)
    assert np.all(np.isfinite(J))


@pytest.mark.parametrize("gap", [1e-4, 1e-6])
@pytest.mark.parametrize("axis", [np.array([0.0, 0, 1]), np.array([-0.4, 0.7, 0.6])])
def test_jacobian_log_so3_near_pi(axis, gap):
    R0 = ref_rotation(axis, PI - gap)
    d = ca.SX.sym("d", 3)
    e = sy.log_so3(ca.mtimes(sy.exp_so3(d), R0))
    J = _to_num(ca.Function("J", [d], [ca.jacobian(e, d)])(np.zeros(3)))
    h = min(H, gap / 100)
    J_fd = _fd(lambda v: sp.log_so3(sp.exp_so3(v) @ R0), np.zeros(3), h=h)
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=TOL)
    if gap == 1e-4:  # entrywise too, away from the sign flip of w at pi
        _check_jac(sy.log_so3, sp.log_so3, (3, 3), R0)


def test_jacobian_log_se3_at_identity():
    _check_jac(sy.log_se3, sp.log_se3, (4, 4), np.eye(4))
    x = ca.SX.sym("x", 6)
    J = ca.Function("J", [x], [ca.jacobian(sy.log_se3(sy.exp_se3(x)), x)])
    np.testing.assert_allclose(_to_num(J(np.zeros(6))), np.eye(6), atol=1e-15)
    T0 = sp.exp_se3([0.5, -1.0, 2.0, 0.3, 1.2, -2.0])
    _check_jac(sy.log_se3, sp.log_se3, (4, 4), T0)


def test_second_derivatives_finite_at_identity():
    w = ca.SX.sym("w", 3)
    for expr in (
        ca.sumsqr(sy.exp_so3(w)),
        ca.sumsqr(sy.log_so3(sy.exp_so3(w))),
        ca.sumsqr(sy.log_se3(sy.exp_se3(ca.vertcat(w, w)))),
        ca.sumsqr(sy.orientation_error(sy.exp_so3(w), np.eye(3), "quaternion")),
    ):
        Hf = ca.Function("H", [w], [ca.hessian(expr, w)[0]])
        Hv = _to_num(Hf(np.zeros(3)))
        assert np.all(np.isfinite(Hv))
    # sumsqr(log(exp(w))) = |w|^2 has Hessian 2 I
    Hf = ca.Function("H", [w], [ca.hessian(ca.sumsqr(sy.log_so3(sy.exp_so3(w))), w)[0]])
    np.testing.assert_allclose(_to_num(Hf(np.zeros(3))), 2 * np.eye(3), atol=1e-12)


R_SAMPLE = ref_rotation(np.array([0.3, -0.5, 0.8]), 1.1)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("where", ["identity", "generic"])
def test_jacobian_orientation_error_at_target(kind, where):
    if kind == "zyz" and where == "identity":
        pytest.skip("the identity is a ZYZ gimbal lock (theta = 0)")
    R_d = np.eye(3) if where == "identity" else R_SAMPLE
    # entrywise, w.r.t. the 9 entries of R
    _check_jac(
        lambda X: sy.orientation_error(X, R_d, kind),
        lambda M: sp.orientation_error(M, R_d, kind),
        (3, 3),
        R_d,
    )
    # tangent: R = exp(d) R_d
    d = ca.SX.sym("d", 3)
    e = sy.orientation_error(ca.mtimes(sy.exp_so3(d), R_d), R_d, kind)
    J = _to_num(ca.Function("J", [d], [ca.jacobian(e, d)])(np.zeros(3)))
    if kind in ("rotvec", "cross"):
        expected = -np.eye(3)
    elif kind == "quaternion":
        expected = -0.5 * np.eye(3)
    elif kind == "rpy":
        expected = -np.linalg.inv(sp.rpy_rate_matrix(sp.rpy_from_matrix(R_d)))
    else:
        expected = -np.linalg.inv(sp.zyz_rate_matrix(sp.zyz_from_matrix(R_d)))
    np.testing.assert_allclose(J, expected, atol=1e-9)


def test_jacobian_body_twist_at_target():
    T_d = sp.exp_se3([0.5, -1.0, 2.0, 0.3, 1.2, -2.0])
    _check_jac(lambda X: sy.body_twist(X, T_d), lambda M: sp.body_twist(M, T_d), (4, 4), T_d)


# ----------------------------------------------------------------- bad input
NP_CALLS = [
    ("skew", ("w",), [(3,)]),
    ("vee", ("S",), [(3, 3)]),
    ("exp_so3", ("w",), [(3,)]),
    ("log_so3", ("R",), [(3, 3)]),
    ("exp_se3", ("xi",), [(6,)]),
    ("log_se3", ("T",), [(4, 4)]),
    ("make_transform", ("R", "p"), [(3, 3), (3,)]),
    ("inverse_transform", ("T",), [(4, 4)]),
    ("quat_from_matrix", ("R",), [(3, 3)]),
    ("matrix_from_quat", ("q",), [(4,)]),
    ("quat_multiply", ("a", "b"), [(4,), (4,)]),
    ("rpy_from_matrix", ("R",), [(3, 3)]),
    ("matrix_from_rpy", ("rpy",), [(3,)]),
    ("zyz_from_matrix", ("R",), [(3, 3)]),
    ("matrix_from_zyz", ("zyz",), [(3,)]),
    ("rpy_rate_matrix", ("rpy",), [(3,)]),
    ("zyz_rate_matrix", ("zyz",), [(3,)]),
    ("angle_between", ("R1", "R2"), [(3, 3), (3, 3)]),
    ("orientation_error", ("R", "R_d"), [(3, 3), (3, 3)]),
    ("body_twist", ("T", "T_d"), [(4, 4), (4, 4)]),
]


def _good(shape):
    if shape == (3, 3):
        return np.eye(3)
    if shape == (4, 4):
        return np.eye(4)
    return np.full(shape, 0.5)


@pytest.mark.parametrize("name,names,shapes", NP_CALLS, ids=[c[0] for c in NP_CALLS])
def test_numpy_bad_input(name, names, shapes):
    f = getattr(sp, name)
    f(*[_good(s) for s in shapes])  # sanity: good input works
    for i, (arg, shape) in enumerate(zip(names, shapes, strict=True)):
        args = [_good(s) for s in shapes]
        args[i] = np.zeros((*shape, 1))
        with pytest.raises(ShapeError) as exc:
            f(*args)
        assert exc.value.name == arg
        args[i] = np.zeros((2,))
        with pytest.raises(ShapeError):
            f(*args)
        bad = _good(shape).copy()
        bad.flat[1] = np.nan
        args[i] = bad
        with pytest.raises(NonFiniteError) as exc:
            f(*args)
        assert exc.value.name == arg and exc.value.indices == [1]
        bad.flat[1] = np.inf
        with pytest.raises(NonFiniteError):
            f(*args)
        args[i] = "not a number"
        with pytest.raises(InvalidInputError):
            f(*args)
        # the sym twin checks the shapes of numeric constants too
        args[i] = np.zeros((*shape, 2))
        with pytest.raises(ShapeError):
            getattr(sy, name)(*args)
        bad = _good(shape).copy()
        bad.flat[1] = np.nan
        args[i] = bad
        with pytest.raises(NonFiniteError):
            getattr(sy, name)(*args)


def test_bad_scalars_and_options():
    for f in (sp.rot_x, sp.rot_y, sp.rot_z):
        with pytest.raises(ShapeError):
            f([0.1, 0.2])
        with pytest.raises(NonFiniteError):
            f(float("nan"))
    with pytest.raises(InvalidInputError, match="nonzero"):
        sp.matrix_from_quat([0, 0, 0, 0])
    for mod in (sp, sy):
        with pytest.raises(InvalidOptionError) as exc:
            mod.orientation_error(np.eye(3), np.eye(3), kind="euler")
        for k in KINDS:
            assert repr(k) in str(exc.value)
        assert exc.value.option == "kind" and set(exc.value.valid) == set(KINDS)
        for b in (0, 2, True, "1"):
            with pytest.raises(InvalidOptionError):
                mod.zyz_from_matrix(np.eye(3), branch=b)
    with pytest.raises(ShapeError):
        sy.exp_so3(ca.SX.sym("w", 4))
    with pytest.raises(ShapeError):
        sy.log_so3(ca.SX.sym("R", 3, 2))
    with pytest.raises(ShapeError):
        sy.rot_x(ca.SX.sym("a", 2))


# ------------------------------------------------- untaken branches are really safe
class StrictCasadi(gen.CasadiBackend):
    """if_else as c*a + (1-c)*b: a NaN/inf in the untaken branch (value or derivative)
    propagates, instead of being masked as casadi.if_else does."""

    @staticmethod
    def if_else(cond, a, b):
        return cond * a + (1 - cond) * b


STRICT = StrictCasadi()
HALF_TURN = np.diag([1.0, -1.0, -1.0])
LOCK_RPY = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])


def _strict_value_and_jac(fun, shape, x0):
    X = ca.SX.sym("X", *shape)
    y = ca.vec(fun(X))
    f = ca.Function("f", [X], [y, ca.jacobian(y, ca.vec(X)), ca.hessian(ca.sumsqr(y), X)[0]])
    return [_to_num(v) for v in f(np.asarray(x0, float).reshape(shape))]


STRICT_CASES = [
    ("exp_so3 at 0", lambda X: gen.exp_so3(STRICT, X), (3, 1), np.zeros(3)),
    ("exp_so3 at pi", lambda X: gen.exp_so3(STRICT, X), (3, 1), [PI, 0, 0]),
    ("exp_se3 at 0", lambda X: gen.exp_se3(STRICT, X), (6, 1), np.zeros(6)),
    ("log_so3 at I", lambda X: gen.log_so3(STRICT, X), (3, 3), np.eye(3)),
    ("log_so3 at pi", lambda X: gen.log_so3(STRICT, X), (3, 3), HALF_TURN),
    ("log_se3 at I", lambda X: gen.log_se3(STRICT, X), (4, 4), np.eye(4)),
    ("quat at pi", lambda X: gen.quat_from_matrix(STRICT, X), (3, 3), HALF_TURN),
    ("rpy at I", lambda X: gen.rpy_from_matrix(STRICT, X), (3, 3), np.eye(3)),
    ("rpy at lock", lambda X: gen.rpy_from_matrix(STRICT, X), (3, 3), LOCK_RPY),
    ("zyz at I", lambda X: gen.zyz_from_matrix(STRICT, X, 1), (3, 3), np.eye(3)),
    ("zyz- at I", lambda X: gen.zyz_from_matrix(STRICT, X, -1), (3, 3), np.eye(3)),
    ("zyz at pi", lambda X: gen.zyz_from_matrix(STRICT, X, 1), (3, 3), np.diag([-1.0, 1, -1])),
    ("zyz at R", lambda X: gen.zyz_from_matrix(STRICT, X, 1), (3, 3), R_SAMPLE),
    ("quat->R at 0", lambda X: gen.matrix_from_quat(STRICT, X), (4, 1), np.zeros(4)),
    ("angle at I", lambda X: gen.angle_between(STRICT, X, np.eye(3)), (3, 3), np.eye(3)),
    ("body_twist", lambda X: gen.body_twist(STRICT, X, np.eye(4)), (4, 4), np.eye(4)),
]


def _strict_error(kind, R_d):
    return lambda X: gen.orientation_error(STRICT, X, R_d, kind)


STRICT_CASES += [
    (
        f"error {k} at R_d={n}",
        _strict_error(k, M),
        (3, 3),
        M,
    )
    for k in KINDS
    for n, M in (("I", np.eye(3)), ("R", R_SAMPLE), ("half turn", HALF_TURN))
]


@pytest.mark.parametrize("name,fun,shape,x0", STRICT_CASES, ids=[c[0] for c in STRICT_CASES])
def test_untaken_branches_are_finite(name, fun, shape, x0):
    value, jac, hess = _strict_value_and_jac(fun, shape, x0)
    assert np.all(np.isfinite(value)) and np.all(np.isfinite(jac)) and np.all(np.isfinite(hess))
