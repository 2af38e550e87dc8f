"""Closed-loop IK schemes (optik.clik): pseudo-inverses, CLIK decay rates, the stuck transpose,
on-line Newton, and the tracking loop. Every claim is checked from the FK / Jacobian."""

import math

import numpy as np
import pytest

import optik
from optik import clik, spatial
from optik.solvers.differential.schemes import feedforward_function


@pytest.fixture(scope="module")
def arm5():
    return optik.robots.load("planar_nr", n=5)


@pytest.fixture(scope="module")
def arm2():
    return optik.robots.load("planar2r")


@pytest.fixture(scope="module")
def panda():
    return optik.robots.load("panda")


# ---------------------------------------------------------------------- pseudo-inverses
def test_left_right_pinv_match_numpy(arm5, arm2):
    rng = np.random.default_rng(0)
    tall, wide = rng.normal(size=(6, 4)), rng.normal(size=(2, 5))
    np.testing.assert_allclose(clik.left_pinv(tall), np.linalg.pinv(tall), atol=1e-12)
    np.testing.assert_allclose(clik.right_pinv(wide), np.linalg.pinv(wide), atol=1e-12)
    # the robots' own: the 5-link arm's (2, 5) position Jacobian, the 2R arm's (3, 2) x-y-phi
    q = np.array([0.3, -0.4, 0.8, 0.2, -0.1])
    Jw = arm5.jacobian(q)[:2]
    np.testing.assert_allclose(clik.right_pinv(Jw), np.linalg.pinv(Jw), atol=1e-12)
    np.testing.assert_allclose(Jw @ clik.right_pinv(Jw), np.eye(2), atol=1e-12)
    Jt = arm2.jacobian([0.4, 1.1])[[0, 1, 5]]
    np.testing.assert_allclose(clik.left_pinv(Jt), np.linalg.pinv(Jt), atol=1e-12)
    np.testing.assert_allclose(clik.left_pinv(Jt) @ Jt, np.eye(2), atol=1e-12)
    assert not np.allclose(Jt @ clik.left_pinv(Jt), np.eye(3))  # a projector, not I


def test_pinv_refuses_rank_deficient_and_wrong_shape(arm2):
    J = arm2.jacobian([0.0, 0.0])[:2]  # stretched: rank 1
    with pytest.raises(optik.InvalidInputError, match="rank 1 < 2"):
        clik.right_pinv(J)
    with pytest.raises(optik.InvalidInputError, match="tall"):
        clik.left_pinv(np.ones((2, 5)))
    with pytest.raises(optik.InvalidInputError, match="wide"):
        clik.right_pinv(np.ones((5, 2)))


# ---------------------------------------------------------------------- CLIK decay rate
def _fit_rate(t, e):
    """Slope of log(e) against t (least squares)."""
    return float(np.polyfit(t, np.log(e), 1)[0])


@pytest.mark.parametrize("jacobian", ["geometric", "exact"])
def test_pinv_clik_decays_at_the_gain_rate(arm5, jacobian):
    q0 = np.array([0.3, 0.4, 0.3, 0.2, 0.1])
    x = arm5.fk(q0 + np.array([0.2, -0.1, 0.15, 0.1, -0.2]))[:2, 3]
    T, steps = 1e-3, 600
    K = np.array([3.0, 8.0])  # diagonal gain: each error component at its own rate
    res = clik.track(arm5, clik.PseudoInverse(gain=K, jacobian=jacobian), clik.constant(x),
                     q0=q0, dt=T, steps=steps)
    assert res.position_error[-1] < 0.2 * res.position_error[0]
    # the error components from the FK, independently of the scheme
    p = np.array([arm5.fk(q)[:2, 3] for q in res.q])
    e = np.abs(x - p)
    sel = slice(5, 400)
    for i in range(2):
        rate = _fit_rate(res.t[sel], e[sel, i])
        expected = math.log(1 - K[i] * T) / T  # Euler: e_{k+1} = (1 - K T) e_k
        assert abs(rate - expected) < 0.01 * K[i], (i, rate, expected)
        assert abs(rate + K[i]) < 0.02 * K[i]  # the continuous-time rate, within O(K T)
    st = res.info["stability"]
    assert st.continuous and st.discrete and math.isclose(st.spectral_radius, 1 - 3.0 * T)


def test_pinv_gain_conditions_measured(arm5):
    q0 = np.array([0.3, 0.4, 0.3, 0.2, 0.1])
    x = arm5.fk(q0 + 0.1)[:2, 3]
    ref = clik.constant(x)
    bad = clik.PseudoInverse(gain=-2.0)  # -K not Hurwitz: the error grows
    res = clik.track(arm5, bad, ref, q0=q0, dt=0.01, steps=40)
    st = res.info["stability"]
    assert not st.continuous and not st.discrete
    assert res.position_error[-1] > 1.5 * res.position_error[0]
    fast = clik.PseudoInverse(gain=250.0)  # Hurwitz, but T K = 2.5 > 2: the sampled loop fails
    res = clik.track(arm5, fast, ref, q0=q0, dt=0.01, steps=30)
    st = res.info["stability"]
    assert st.continuous and not st.discrete and st.spectral_radius > 1
    assert res.position_error[1] > res.position_error[0]
    ok = clik.track(arm5, clik.PseudoInverse(gain=50.0), ref, q0=q0, dt=0.01, steps=60)
    assert ok.info["stability"].discrete and ok.status == "reached"


def test_null_space_term_keeps_the_task_and_centres_the_joints(panda):
    q0 = np.array([0.5, -0.3, 0.4, -2.0, 0.3, 1.8, 0.8])
    target = panda.fk(q0 + 0.05)[:3, 3]  # a position: a 4-dimensional null space
    ref = clik.constant(target)
    plain = clik.track(panda, clik.PseudoInverse(gain=5.0), ref, q0=q0, dt=0.02, steps=300)
    cent = clik.JointCentering(gain=500.0)
    with_ns = clik.track(panda, clik.PseudoInverse(gain=5.0, secondary=cent), ref, q0=q0,
                         dt=0.02, steps=300)
    assert plain.status == "reached" and with_ns.status == "reached"
    assert cent.cost(with_ns.q[-1]) < 0.8 * cent.cost(plain.q[-1])
    # Siciliano's w(q), computed here from the limits
    lo, hi = panda.lower, panda.upper
    mid = 0.5 * (lo + hi)

    def w(q):
        return -np.mean(((q - mid) / (hi - lo)) ** 2) / 2

    assert w(with_ns.q[-1]) > w(plain.q[-1])
    g = cent(q0)
    eps = 1e-6
    fd = np.array([(w(q0 + eps * d) - w(q0 - eps * d)) / (2 * eps) for d in np.eye(7)])
    np.testing.assert_allclose(g, 500.0 * fd, rtol=1e-6, atol=1e-9)


# ---------------------------------------------------------------------- transpose
def test_transpose_stuck_when_Pe_in_null_space_of_JT(arm2):
    q0 = np.zeros(2)  # stretched along x: null(J^T) = the radial direction
    x = np.array([1.2, 0.6])
    P = np.array([[1.0, 0.3], [0.3, 0.4]])  # symmetric positive definite
    e = x - arm2.fk(q0)[:2, 3]
    J = arm2.jacobian(q0)[:2]
    assert np.linalg.norm(J.T @ P @ e) < 1e-12 < np.linalg.norm(e)  # the stuck condition
    res = clik.track(arm2, clik.Transpose(gain=P), clik.constant(x), q0=q0, dt=0.05, steps=50)
    assert res.info["stability"].continuous  # P is PD: stuck despite the Lyapunov condition
    assert res.status == "stuck" and set(res.step_status) == {"stuck"}
    np.testing.assert_allclose(res.position_error, np.linalg.norm(e), rtol=1e-12)
    # the same start with P = I moves (J^T e != 0) and converges
    free = clik.track(arm2, clik.Transpose(gain=1.0), clik.constant(x), q0=q0, dt=0.05,
                      steps=3000, tol=1e-6, stop_at_tol=True)
    assert free.status == "reached" and "stuck" not in free.step_status
    p = arm2.fk(free.q[-1])[:2, 3]
    assert np.linalg.norm(p - x) <= 1e-6


def test_transpose_at_T1_is_the_classical_gradient_iteration(arm5):
    q0 = np.array([0.3, 0.4, 0.3, 0.2, 0.1])
    x = arm5.fk(q0 + 0.3)[:2, 3]
    gamma = 0.8
    res = clik.track(arm5, clik.Transpose(gain=gamma), clik.constant(x), q0=q0, dt=1.0,
                     steps=20)
    ref = optik.solve(arm5, x, method="transpose", alpha=gamma, q0=q0, max_iter=20, tol=1e-14,
                      tol_q=0.0)
    np.testing.assert_allclose(res.q, ref.history.q[:21], atol=1e-12)


# ---------------------------------------------------------------------- on-line Newton
def test_online_newton_warm_start_needs_at_most_two_iterations(panda):
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    T0 = panda.fk(q0)
    ref = clik.circle(T0[:3, 3] - [0.1, 0.0, 0.0], 0.1, 4.0, orientation=T0[:3, :3])
    res = clik.track(panda, clik.OnlineNewton(max_iter=10, tol=1e-6), ref, q0=q0, dt=0.04,
                     duration=4.0)
    assert res.steps == 100 and res.status == "reached"
    assert set(res.step_status) == {"converged"}
    assert res.iterations.max() <= 2 and res.iterations.min() >= 1
    for k in (10, 50, 100):  # independent check: FK of the configuration vs the circle
        Td = ref(res.t[k])[0]
        assert np.linalg.norm(panda.fk(res.q[k])[:3, 3] - Td[:3, 3]) < 1e-6
    assert res.min_limit_margin.min() > 0


def test_online_newton_fails_across_the_singularity(arm2):
    # a line through the base of the 2R arm (l1 = l2): q1 must flip by pi at the origin
    ref = clik.line([-0.5, 0.0], [0.5, 0.0], 2.0)
    q0 = optik.solve(arm2, [-0.5, 0.0], method="newton", q0=[0.1, 2.5]).q
    res = clik.track(arm2, clik.OnlineNewton(max_iter=2), ref, q0=q0, dt=0.04, duration=2.0)
    bad = [k for k, s in enumerate(res.step_status) if s != "converged"]
    assert bad  # some steps do not converge in two iterations ...
    t_bad = res.t[np.array(bad) + 1]
    assert np.all(np.abs(t_bad - 1.0) < 0.5)  # ... and only near the crossing (t = 1 s)
    far = np.abs(res.t[1:] - 1.0) > 0.5
    assert res.iterations[far].max() <= 2


def _around_base(robot, q0, rate):
    """The pose of q0 turned about the base z axis at ``rate`` [rad/s]: (T_d, twist)."""
    T0 = robot.fk(q0)

    def ref(t):
        c, s = math.cos(rate * t), math.sin(rate * t)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rz @ T0[:3, :3], Rz @ T0[:3, 3]
        p = T[:3, 3]
        return T, np.array([-rate * p[1], rate * p[0], 0.0, 0.0, 0.0, rate])

    return ref


def test_online_newton_at_joint_limits(panda):
    q0 = np.array([2.75, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])  # joint 1 near its limit 2.8973
    ref = _around_base(panda, q0, 0.5)  # turning about the base needs joint 1 past it
    free = clik.track(panda, clik.OnlineNewton(), ref, q0=q0, dt=0.04, duration=2.0)
    clamp = clik.track(panda, clik.OnlineNewton(clamp_limits=True), ref, q0=q0, dt=0.04,
                       duration=2.0)
    assert free.status == "reached" and free.position_error.max() < 1e-6
    assert free.min_limit_margin.min() < -0.1  # unconstrained Newton leaves the limits ...
    assert clamp.min_limit_margin.min() >= 0.0  # clamped, it stays inside ...
    assert clamp.step_status.count("max_iterations") > 10  # ... and then cannot converge
    assert clamp.position_error.max() > 1e-4


# ---------------------------------------------------------------------- loop, trajectories, hook
def test_trajectories_velocity_is_the_derivative():
    for ref in (clik.circle([0.3, 0.1, 0.5], 0.2, 3.0), clik.line([0, 0], [1, 2], 2.0),
                clik.circle([0.3, 0.1, 0.5], 0.2, 3.0, orientation=np.eye(3))):
        for t in (0.3, 1.1):
            h = 1e-6
            xa, xb = ref(t - h)[0], ref(t + h)[0]
            pa, pb = (xa[:3, 3], xb[:3, 3]) if np.ndim(xa) == 2 else (xa, xb)
            v = ref(t)[1]
            np.testing.assert_allclose(v[: pa.shape[0]], (pb - pa) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(clik.line([0, 0], [1, 2], 2.0)(5.0)[0], [1, 2])


def test_track_rejects_bad_input(arm5):
    s = clik.PseudoInverse()
    ref = clik.constant([0.5, 0.2])
    with pytest.raises(optik.InvalidInputError, match="exactly one"):
        clik.track(arm5, s, ref, q0=np.zeros(5))
    with pytest.raises(optik.InvalidInputError, match="period"):
        clik.track(arm5, s, ref, q0=np.zeros(5), dt=0.0, steps=3)
    with pytest.raises(optik.ShapeError):
        clik.track(arm5, s, ref, q0=np.zeros(4), steps=3)
    with pytest.raises(optik.InvalidInputError, match="gain"):
        clik.track(arm5, clik.PseudoInverse(gain=np.ones(3)), ref, q0=np.zeros(5), steps=3)
    with pytest.raises(optik.InvalidInputError, match="not bound"):
        clik.Transpose().step(np.zeros(5), [0.5, 0.2], None, 0.01)
    with pytest.raises(optik.InvalidInputError, match="finite joint limits"):
        clik.JointCentering().bind(arm5)
    with pytest.raises(optik.ShapeError, match="qdot0"):
        clik.track(arm5, clik.PseudoInverse(secondary=lambda q: np.ones(3)), ref,
                   q0=np.full(5, 0.3), steps=3)
    res = clik.track(arm5, s, ref, q0=np.full(5, 0.3), steps=3)
    assert "status=" in repr(res) and len(repr(res)) < 200


def test_diverged_run_is_a_status_not_nan(arm2):
    q0 = optik.solve(arm2, [-0.5, 0.0], method="newton", q0=[0.1, 2.5]).q
    res = clik.track(arm2, clik.PseudoInverse(gain=1.0), clik.constant([0.0, 0.0]), q0=q0,
                     dt=1.0, steps=50, max_speed=50.0)
    assert res.status in ("diverged", "not_reached", "reached")
    assert np.isfinite(res.q).all() and np.isfinite(res.qdot).all()
    assert res.q.shape[0] == res.qdot.shape[0] + 1 == res.t.shape[0]


@pytest.mark.parametrize("make", [lambda g: clik.Transpose(gain=g),
                                  lambda g: clik.PseudoInverse(gain=g)])
def test_an_overflowing_gain_stops_the_run_diverged_without_a_warning(make):
    # A gain of 1e160 [1/s] (a fuzz draw had 1.3e154) overflows (P e)^T (P e): the run must stop
    # "diverged" at step 0 with finite recorded states (RuntimeWarnings are errors here).
    panda = optik.robots.load("panda")
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    x = panda.fk(q0 + 0.3)[:3, 3]
    res = clik.track(panda, make(1e160), clik.constant(x), q0=q0, dt=0.04, steps=3)
    assert res.status == "diverged" and res.info["diverged_at"] == 0
    assert np.isfinite(res.q).all() and res.qdot.shape == (0, 7)
    np.testing.assert_array_equal(res.q[0], q0)


def test_diffik_hook(arm5):
    ref = clik.circle([0.5, 0.2], 0.1, 2.0)
    q0 = optik.solve(arm5, ref(0.0)[0], method="newton", q0=[0.3, 0.4, 0.3, 0.2, 0.1]).q
    assert clik.diffik_available()  # no longer optional
    res = clik.track(arm5, clik.DiffIKScheme(gain=10.0), ref, q0=q0, dt=0.04, duration=2.0)
    pinv = clik.track(arm5, clik.PseudoInverse(gain=10.0), ref, q0=q0, dt=0.04, duration=2.0)
    # no limit is active on this arm: the QP's answer is the pseudo-inverse's
    np.testing.assert_allclose(res.q, pinv.q, atol=1e-6)


def test_pose_feedforward_with_a_rotating_reference(panda):
    # a reference that turns about the base: the twist's angular part is fed forward
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    ref = _around_base(panda, q0, 0.5)
    ff = clik.track(panda, clik.PseudoInverse(gain=10.0), ref, q0=q0, dt=0.01, duration=1.0)
    fb = clik.track(panda, clik.PseudoInverse(gain=10.0), lambda t: (ref(t)[0], None), q0=q0,
                    dt=0.01, duration=1.0)
    assert ff.orientation_error.max() < 1e-3 and ff.position_error.max() < 1e-3
    assert fb.orientation_error.max() > 10 * ff.orientation_error.max()  # the lag w / K
    # independent check of the last sample from the FK
    R = panda.fk(ff.q[-1])[:3, :3]
    Rd = ref(ff.t[-1])[0][:3, :3]
    angle = math.acos(np.clip((np.trace(R.T @ Rd) - 1) / 2, -1, 1))
    assert abs(angle - ff.orientation_error[-1]) < 1e-9


# ---------------------------------------------------------------------- one home (issue 18)
def test_clik_is_an_alias_of_the_family_module():
    import sys
    import warnings

    from optik.solvers import differential

    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        import optik.clik as alias
    assert alias is clik is differential.clik is sys.modules["optik.clik"]
    for name in ("PseudoInverse", "Transpose", "OnlineNewton", "DiffIKScheme", "track",
                 "circle", "line", "constant", "left_pinv", "right_pinv", "RUN_STATUSES"):
        assert name in clik.__all__ and getattr(clik, name) is not None
    assert clik.DiffIKScheme is differential.DiffIKScheme
    assert clik.track is differential.tracking.track
    with pytest.warns(DeprecationWarning, match="TrackResult"):
        assert clik.TrackingResult is clik.TrackResult
    with pytest.raises(AttributeError):
        clik.no_such_name  # noqa: B018


def test_period_is_dt_and_T_is_a_deprecated_alias(arm5):
    q0 = np.array([0.3, 0.4, 0.3, 0.2, 0.1])
    ref = clik.constant(arm5.fk(q0 + 0.1)[:2, 3])
    new = clik.track(arm5, clik.PseudoInverse(gain=5.0), ref, q0=q0, dt=0.02, steps=20)
    with pytest.warns(DeprecationWarning, match="dt"):
        old = clik.track(arm5, clik.PseudoInverse(gain=5.0), ref, q0=q0, T=0.02, steps=20)
    np.testing.assert_array_equal(new.q, old.q)
    assert new.dt == 0.02 and isinstance(new, clik.TrackResult)
    with pytest.warns(DeprecationWarning, match="dt"):
        assert new.T == 0.02
    with pytest.warns(DeprecationWarning), pytest.raises(optik.InvalidInputError, match="once"):
        clik.track(arm5, clik.PseudoInverse(), ref, q0=q0, dt=0.02, T=0.02, steps=2)


def test_one_result_type_for_both_loops(arm5):
    q0 = np.array([0.3, 0.4, 0.3, 0.2, 0.1])
    ref = clik.circle([0.5, 0.2], 0.1, 2.0)
    q0 = optik.solve(arm5, ref(0.0)[0], method="newton", q0=q0).q
    a = clik.track(arm5, clik.DiffIKScheme(gain=10.0), ref, q0=q0, dt=0.04, steps=25)
    ik = optik.DiffIK(arm5, [optik.FrameTask(ref(0.0)[0], gain=10.0)], jacobian="geometric")
    b = ik.track(q0, ref, 0.04, steps=25)
    assert type(a) is type(b) is clik.TrackResult
    # the same loop: the same configurations, errors and margins
    np.testing.assert_allclose(a.q, b.q, atol=1e-9)
    np.testing.assert_allclose(a.position_error, b.position_error, atol=1e-9)
    np.testing.assert_allclose(a.limit_margin, b.limit_margin, atol=1e-9)
    assert a.status == b.status
    assert a.step_status == b.step_status and set(b.step_status) == {"optimal"}
    # the old names still work, with a warning
    with pytest.warns(DeprecationWarning, match="qdot"):
        np.testing.assert_array_equal(b.v, b.qdot)
    with pytest.warns(DeprecationWarning, match="min_limit_margin"):
        np.testing.assert_array_equal(b.position_margin, b.min_limit_margin)
    assert isinstance(b.status, str) and b.status in clik.RUN_STATUSES
    with pytest.warns(DeprecationWarning, match="step_status"):
        assert list(b.status) == b.step_status  # DiffIK.track's old status: the step list
    with pytest.warns(DeprecationWarning):
        assert len(b.status) == 25 and b.status[0] == "optimal"


def test_step_algebra_has_one_home():
    from optik.solvers import dls, hybrid, linalg, newton
    from optik.solvers.differential import schemes

    assert newton.newton_step is linalg.newton_step is hybrid.newton_step
    assert schemes.newton_step is linalg.newton_step
    assert newton.pinv_step is linalg.pinv_step and dls.dls_step is linalg.dls_step
    assert clik.left_pinv is linalg.left_pinv and clik.right_pinv is linalg.right_pinv
    assert schemes.pinv is linalg.pinv
    J = np.random.default_rng(1).normal(size=(2, 5))
    np.testing.assert_allclose(linalg.pinv(J)[0], np.linalg.pinv(J), atol=1e-12)
    lam = 0.3
    np.testing.assert_allclose(linalg.pinv(J, damping=lam)[0],
                               J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(2)), atol=1e-12)


# ---------------------------------------------------------------------- issue 17
def test_argument_junk_is_an_optik_error(arm5):
    """Issue 17 item 16: junk in every CLIK argument is an OptikError naming it."""
    q0 = np.full(5, 0.3)
    ref = clik.constant([0.5, 0.2])

    def run(**kw):
        args = {"q0": q0, "steps": 3, **kw}
        scheme = args.pop("scheme", None) or clik.PseudoInverse()
        return clik.track(arm5, scheme, args.pop("trajectory", ref), **args)

    bad = [
        {"dt": "abc"}, {"dt": [0.04]}, {"dt": 0.04j}, {"dt": True}, {"dt": 0}, {"dt": np.inf},
        {"dt": 10**400}, {"max_speed": "x"}, {"max_speed": np.nan}, {"max_speed": 0},
        {"max_speed": None}, {"steps": None, "duration": "1"}, {"steps": None, "duration": True},
        {"steps": None, "duration": np.inf}, {"steps": 2.0}, {"tol": "x"},
        {"tol_angle": np.nan}, {"stop_at_tol": "x"}, {"frame": 5}, {"weights": "x"},
        {"trajectory": lambda t: ([0.5, 0.2], ["a", "b"])},  # a text velocity
        {"trajectory": lambda t: ([0.5, 0.2], "ab")},
        {"trajectory": lambda t: ([0.5, 0.2], [1j, 0.0])},
        {"trajectory": 5}, {"scheme": 5},
    ]
    for kw in bad:
        with pytest.raises(optik.OptikError) as info:
            run(**kw)
        assert str(info.value), kw
    with pytest.warns(DeprecationWarning), pytest.raises(optik.InvalidInputError, match="dt"):
        run(T="abc")
    for make in (lambda: clik.PseudoInverse(damping="1"), lambda: clik.PseudoInverse(damping=True),
                 lambda: clik.PseudoInverse(singular_tol=np.nan),
                 lambda: clik.Transpose(stuck_tol="x"), lambda: clik.Transpose(tol="1"),
                 lambda: clik.OnlineNewton(clamp_limits="no"), lambda: clik.OnlineNewton(tol="1"),
                 lambda: clik.OnlineNewton(max_iter=2.0), lambda: clik.DiffIKScheme(gain="1"),
                 lambda: clik.DiffIKScheme(tasks=5), lambda: clik.DiffIKScheme(foo=1),
                 lambda: clik.Posture(q0, gain="1"), lambda: clik.JointCentering(gain=np.nan),
                 lambda: clik.circle([0, 0], "1", 1.0), lambda: clik.line([0, 0], [1, 1], True)):
        with pytest.raises(optik.OptikError):
            make()
    bound = clik.PseudoInverse().bind(arm5, optik.FrameTask([0.5, 0.2]))
    with pytest.raises(optik.InvalidInputError, match="dt"):
        bound.step(q0, [0.5, 0.2], None, "0.1")
    with pytest.raises(optik.InvalidInputError, match="dt"):
        bound.stability("x")
    # max_speed = inf is explicit: only a non-finite velocity is divergence
    assert run(max_speed=np.inf).steps == 3


def test_sizes_are_bounded_before_anything_is_allocated(arm5):
    """Issue 17 item 13 (CLIK and DiffIK): a run too large to record is refused at once."""
    import time as _time

    q0 = np.full(5, 0.3)
    ref = clik.constant([0.5, 0.2])
    ik = optik.DiffIK(arm5, [optik.FrameTask([0.5, 0.2])])
    calls = [
        lambda: clik.track(arm5, clik.PseudoInverse(), ref, q0=q0, steps=10**12),
        lambda: clik.track(arm5, clik.PseudoInverse(), ref, q0=q0, duration=1e12),
        lambda: clik.track(arm5, clik.PseudoInverse(), ref, q0=q0, dt=1e-300, duration=1.0),
        lambda: clik.track(arm5, clik.PseudoInverse(), ref, q0=q0, steps=clik.MAX_STEPS + 1),
        lambda: ik.track(q0, ref, 0.01, steps=10**12),
        lambda: ik.track(q0, ref, 1e-300, steps=10**7),
    ]
    for call in calls:
        t0 = _time.perf_counter()
        with pytest.raises(optik.InvalidInputError, match="more than a run records"):
            call()
        assert _time.perf_counter() - t0 < 1.0
    big = optik.robots.load("planar_nr", n=100)  # fewer steps for a long chain
    with pytest.raises(optik.InvalidInputError, match="recorded numbers"):
        clik.track(big, clik.PseudoInverse(), clik.constant([1.0, 2.0]), q0=np.zeros(100),
                   steps=clik.MAX_STEPS)


# ---------------------------------------------------------------------- orientation errors

ERROR_KINDS = ("rotvec", "cross", "quaternion", "rpy", "zyz", "body_twist")


@pytest.fixture(scope="module")
def ur10():
    return optik.robots.load("ur10")


def _rotations(n, seed=3, spread=0.6):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        R = spatial.exp_so3(rng.normal(size=3))
        out.append((R, spatial.exp_so3(spread * rng.normal(size=3)) @ R))
    return out


def test_l_matrix_is_siciliano_and_moves_the_cross_error():
    h = 1e-6
    for R, Rd in _rotations(20):
        S = spatial.skew
        n, s, a = R.T
        nd, sd, ad = Rd.T
        L_book = -0.5 * (S(nd) @ S(n) + S(sd) @ S(s) + S(ad) @ S(a))
        L = spatial.l_matrix(R, Rd)
        np.testing.assert_allclose(L, L_book, atol=1e-15)
        # e_O = 1/2 (n x nd + s x sd + a x ad) moves as L^T w_d - L w: central differences
        e = lambda R_, Rd_: spatial.orientation_error(R_, Rd_, "cross")  # noqa: E731
        np.testing.assert_allclose(e(R, Rd), 0.5 * (np.cross(n, nd) + np.cross(s, sd)
                                                    + np.cross(a, ad)), atol=1e-15)
        w, wd = np.array([0.3, -0.2, 0.5]), np.array([-0.4, 0.1, 0.2])
        Rp, Rm = spatial.exp_so3(h * w) @ R, spatial.exp_so3(-h * w) @ R
        Rdp, Rdm = spatial.exp_so3(h * wd) @ Rd, spatial.exp_so3(-h * wd) @ Rd
        fd = (e(Rp, Rdp) - e(Rm, Rdm)) / (2 * h)
        np.testing.assert_allclose(fd, L.T @ wd - L @ w, atol=1e-9)
    assert np.allclose(spatial.l_matrix(R, R), np.eye(3))
    np.testing.assert_allclose(np.array(spatial.sym.l_matrix(R, Rd)), L, atol=1e-15)


@pytest.mark.parametrize("kind", spatial.ORIENTATION_ERRORS)
def test_orientation_error_rates_match_finite_differences(kind):
    h = 1e-6
    for R, Rd in _rotations(10, seed=5):
        F, M = spatial.orientation_error_rates(R, Rd, kind)
        e = lambda R_, Rd_: spatial.orientation_error(R_, Rd_, kind)  # noqa: E731
        for i in range(3):
            d = np.zeros(3)
            d[i] = h
            dF = (e(R, spatial.exp_so3(d) @ Rd) - e(R, spatial.exp_so3(-d) @ Rd)) / (2 * h)
            dM = (e(spatial.exp_so3(d) @ R, Rd) - e(spatial.exp_so3(-d) @ R, Rd)) / (2 * h)
            np.testing.assert_allclose(dF, F[:, i], atol=2e-8)
            np.testing.assert_allclose(-dM, M[:, i], atol=2e-8)
        Fs, Ms = spatial.sym.orientation_error_rates(R, Rd, kind)
        np.testing.assert_allclose(np.array(Fs), F, atol=1e-14)
        np.testing.assert_allclose(np.array(Ms), M, atol=1e-14)


def test_feedforward_of_each_error_is_the_textbook_one():
    """The compiled feed-forward against the formulas written out in numpy."""
    rng = np.random.default_rng(11)
    for R, Rd in _rotations(5, seed=7):
        T, Td = np.eye(4), np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
        Td[:3, :3], Td[:3, 3] = Rd, rng.normal(size=3)
        v, w = rng.normal(size=3), rng.normal(size=3)
        tw = np.concatenate([v, w])

        def ff(error, exact, T=T, Td=Td, tw=tw):
            return feedforward_function(error, "pose", exact)(T, Td, tw)[0]

        L = spatial.l_matrix(R, Rd)
        q, qd = spatial.quat_from_matrix(R), spatial.quat_from_matrix(Rd)
        qd = qd if q @ qd >= 0 else -qd
        eta = qd[0] * q[0] + qd[1:] @ q[1:]
        eps = q[0] * qd[1:] - qd[0] * q[1:] - np.cross(qd[1:], q[1:])
        E_rpy = spatial.rpy_rate_matrix(spatial.rpy_from_matrix(Rd))
        E_zyz = spatial.zyz_rate_matrix(spatial.zyz_from_matrix(Rd))
        expect = {
            ("rpy", True): np.linalg.solve(E_rpy, w),  # E(phi_d)^-1 w_d
            ("zyz", True): np.linalg.solve(E_zyz, w),
            ("cross", True): L.T @ w,
            ("cross", False): np.linalg.solve(L, L.T @ w),
            ("rotvec", False): R @ Rd.T @ w,
            ("quaternion", True): 0.5 * (eta * w - np.cross(eps, w)),
            ("quaternion", False): np.linalg.solve(eta * np.eye(3) + spatial.skew(eps),
                                                   eta * w - np.cross(eps, w)),
        }
        for (error, exact), fo in expect.items():
            out = ff(error, exact)
            np.testing.assert_allclose(out[:3], v, atol=1e-12)
            np.testing.assert_allclose(out[3:], fo, atol=1e-10, err_msg=error)
        body = ff("body_twist", False)
        np.testing.assert_allclose(body[:3], R.T @ (v - np.cross(w, Td[:3, 3] - T[:3, 3])),
                                   atol=1e-12)
        np.testing.assert_allclose(body[3:], R.T @ w, atol=1e-12)


def _spin(robot, q0, rate, axis=(0.3, -0.5, 0.8)):
    """The tip pose of q0 turning about a tilted axis through the tip: (T_d, [0; w u])."""
    T0 = robot.fk(q0)
    u = np.asarray(axis, dtype=float) / np.linalg.norm(axis)

    def ref(t):
        T = T0.copy()
        T[:3, :3] = spatial.exp_so3(rate * t * u) @ T0[:3, :3]
        return T, np.concatenate([np.zeros(3), rate * u])

    return ref


UR10_Q0 = np.array([0.4, -1.1, 1.3, -0.6, 1.0, 0.2])


#: Every error with the geometric Jacobian, and the quaternion with the exact one (the pairing
#: where the raw twist's feed-forward turns wrong); the rest of the grid with OPTIK_SLOW=1.
_SPIN_SAMPLE = {(e, "geometric") for e in ERROR_KINDS} | {("quaternion", "exact")}


@pytest.mark.parametrize(("error", "jacobian"), [
    (e, j) if (e, j) in _SPIN_SAMPLE else pytest.param(e, j, marks=pytest.mark.slow)
    for e in ERROR_KINDS for j in ("geometric", "exact")])
def test_clik_tracks_a_rotating_target_with_every_error(ur10, error, jacobian):
    """0.6 rad/s, K = 20: the error's own feed-forward leaves the integration error, O(dt)."""
    ref = _spin(ur10, UR10_Q0, 0.6)

    def run(dt, feedforward):
        r = clik.track(ur10, clik.PseudoInverse(gain=20.0, jacobian=jacobian,
                                                feedforward=feedforward),
                       ref, q0=UR10_Q0, dt=dt, duration=0.8, error=error)
        assert r.steps == round(0.8 / dt)
        return r.orientation_error[r.t >= 0.3].max()  # past the transient (e^-6)

    e1, e2, none = run(0.004, "error"), run(0.002, "error"), run(0.004, "none")
    assert e1 < 1e-3 and 1.6 < e1 / e2 < 2.4  # halves with the period: integration error
    assert none > 30 * e1  # the lag w / K without a feed-forward
    twist = run(0.004, "twist")  # the raw w_d: right only to first order, for some pairings
    if error in ("rpy", "zyz", "body_twist") or (error == "quaternion" and jacobian == "exact"):
        assert twist > 10 * e1, twist
    else:
        assert twist < 1.1 * e1


def test_angle_axis_scheme(ur10):
    # constant target: e_O decays as (1 - dt K_O)^k to first order (L L^-1 = I)
    T0 = ur10.fk(UR10_Q0)
    Td = T0.copy()
    Td[:3, :3] = spatial.exp_so3([0.05, -0.03, 0.04]) @ T0[:3, :3]
    sch = clik.AngleAxis(gain_position=5.0, gain_orientation=8.0)
    r = clik.track(ur10, sch, clik.constant(Td), q0=UR10_Q0, dt=0.001, steps=200)
    assert sch.task.error == "cross" and r.status == "not_reached"
    ratio = r.orientation_error[200] / r.orientation_error[0]
    assert abs(math.log(ratio) / 0.2 + 8.0) < 0.1  # the rate is K_O
    st = sch.stability(0.001)
    assert st.continuous and st.discrete
    # a rotating target: within the integration error with L^T w_d, the lag without it
    ref = _spin(ur10, UR10_Q0, 0.6)
    err = {}
    for dt, ff in ((0.004, True), (0.002, True), (0.004, False)):
        res = clik.track(ur10, clik.AngleAxis(gain_position=20.0, gain_orientation=20.0,
                                              feedforward=ff), ref, q0=UR10_Q0, dt=dt,
                         duration=0.8)
        err[dt, ff] = res.orientation_error[res.t >= 0.3].max()
        assert set(res.step_status) == {"ok"}
    assert err[0.004, True] < 1e-3 and 1.6 < err[0.004, True] / err[0.002, True] < 2.4
    assert err[0.004, False] > 30 * err[0.004, True]
    # the same scheme as the pseudo-inverse on the exact Jacobian of the cross error
    pinv = clik.track(ur10, clik.PseudoInverse(gain=20.0, jacobian="exact"), ref,
                      q0=UR10_Q0, dt=0.004, duration=0.8, error="cross")
    assert abs(pinv.orientation_error[pinv.t >= 0.3].max() - err[0.004, True]) < 0.2 * err[
        0.004, True]


def test_angle_axis_and_feedforward_refuse_what_they_do_not_fit(ur10, arm5):
    ref = _spin(ur10, UR10_Q0, 0.6)
    with pytest.raises(optik.InvalidInputError, match="cross"):
        clik.track(ur10, clik.AngleAxis(), ref, q0=UR10_Q0, steps=2, error="rpy")
    with pytest.raises(optik.InvalidInputError, match="six rows"):
        clik.track(ur10, clik.AngleAxis(), ref, q0=UR10_Q0, steps=2,
                   weights=[1, 1, 1, 1, 1, 0])
    with pytest.raises(optik.InvalidInputError, match="pose target"):
        clik.track(arm5, clik.AngleAxis(), clik.constant([0.5, 0.3]), q0=np.zeros(5),
                   steps=2)
    with pytest.raises(optik.InvalidOptionError, match="feedforward"):
        clik.PseudoInverse(feedforward="exact")
    with pytest.raises(optik.InvalidInputError):
        clik.AngleAxis(feedforward="yes")
    with pytest.raises(optik.InvalidOptionError, match="error"):
        clik.track(ur10, clik.PseudoInverse(), ref, q0=UR10_Q0, steps=2, error="euler")
    assert "AngleAxis" in clik.__all__ and clik.FEEDFORWARDS == ("error", "twist", "none")
