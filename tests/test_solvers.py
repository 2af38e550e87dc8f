"""The classical iterative IK methods: stopping rule, statuses, options, invariants.

Every success is re-checked independently by FK, never trusted from the solver.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import optik
from optik import robots
from optik.spatial import angle_between

from .conftest import SLOW

ITERATIVE = ["newton", "dls", "transpose", "hybrid"]


def check_reaches(robot, res, target, tol_p=1e-5, tol_r=1e-5):
    """Independent check of a result: FK of res.q against the target, and the limits."""
    assert np.isfinite(res.q).all()
    T = robot.fk(res.q)
    target = np.asarray(target, dtype=float)
    if target.shape == (4, 4):
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) <= tol_p
        assert angle_between(T[:3, :3], target[:3, :3]) <= tol_r
    else:
        assert np.linalg.norm(T[: target.shape[0], 3] - target) <= tol_p
    assert robot.within_limits(res.q)


@pytest.fixture(scope="module")
def ur5():
    return robots.load("ur5")


@pytest.mark.parametrize("method", ITERATIVE)
def test_each_method_converges_from_a_near_start(method, ur5):
    rng = np.random.default_rng(3)
    q_star = ur5.random_configurations(1, rng=rng)[0]
    T = ur5.fk(q_star)
    q0 = q_star + 0.05 * rng.standard_normal(6)
    opts = {"alpha": 0.5, "max_iter": 2000} if method == "transpose" else {}
    res = optik.solve(ur5, T, method=method, q0=q0, **opts)
    assert res.success, res
    assert res.status == optik.Status.CONVERGED
    check_reaches(ur5, res, T)
    assert res.iterations == len(res.history.q) - 1 == len(res.history.error) - 1
    np.testing.assert_allclose(res.history.q[0], q0)
    assert len(res.history) == res.iterations + 1
    q_last, e_last = res.history[-1]
    np.testing.assert_array_equal(q_last, res.history.q[-1])
    assert e_last == res.history.error[-1] == res.error_norm
    assert [e for _, e in res.history] == list(res.history.error)
    assert res.history.error[-1] <= 1e-6
    assert res.time > 0 and res.method == method
    assert np.isfinite(res.position_error) and np.isfinite(res.orientation_error)


@pytest.mark.parametrize("error", ["rotvec", "cross", "quaternion", "rpy", "zyz", "body_twist"])
def test_every_orientation_error_converges(error, ur5):
    rng = np.random.default_rng(5)
    q_star = ur5.random_configurations(1, rng=rng)[0]
    T = ur5.fk(q_star)
    res = optik.solve(ur5, T, method="newton", q0=q_star + 0.1, error=error)
    assert res.success, (error, res)
    check_reaches(ur5, res, T)


def test_stopping_rule_counts_updates(ur5):
    q = np.full(6, 0.4)
    T = ur5.fk(q)
    res = optik.solve(ur5, T, method="newton", q0=q)
    assert res.status == "converged" and res.iterations == 0  # q^0 already solves it
    res = optik.solve(ur5, T, method="newton", q0=q + 0.3, max_iter=1)
    assert res.iterations == 1 and res.status == "max_iterations" and not res.success
    res = optik.solve(ur5, T, method="newton", q0=q + 0.3, tol_q=10.0)
    assert res.iterations == 1 and res.status == "stalled"
    # the max norm is never larger than the 2-norm: it converges no later
    a = optik.solve(ur5, T, method="newton", q0=q + 0.3, tol=1e-4, norm="max")
    b = optik.solve(ur5, T, method="newton", q0=q + 0.3, tol=1e-4, norm="2")
    assert a.iterations <= b.iterations
    assert np.max(np.abs(a.history.error[-1])) <= 1e-4


def test_rrp_singular_starts_never_nan():
    r = robots.load("rrp_polar")
    target = [1.0, 1.0, 1.0]
    for q0 in [(-math.pi / 4, math.pi / 2, 1.0), (0.0, math.pi / 2, 0.0)]:
        res = optik.solve(r, target, method="newton", q0=q0, singular_tol=1e-4, tol=1e-5,
                          tol_q=1e-6, max_iter=15)
        assert res.status == "singular" and res.iterations == 0
        assert res.info["det"] < 1e-4
        np.testing.assert_allclose(res.q, np.array(q0) % (2 * np.pi) - (
            np.array(q0) % (2 * np.pi) > np.pi) * 2 * np.pi, atol=1e-12)
        for method in ITERATIVE:
            res = optik.solve(r, target, method=method, q0=q0, max_iter=15)
            assert np.isfinite(res.q).all() and np.isfinite(res.history.q).all()
            assert np.isfinite(res.history.error).all()
            assert isinstance(res.status, optik.Status)
    # the regular start converges to one of the two closed-form solutions
    res = optik.solve(r, target, method="newton", q0=(0, 0, 1), tol=1e-5, tol_q=1e-6,
                      max_iter=15)
    assert res.success
    check_reaches(r, res, target)
    np.testing.assert_allclose(res.q, [math.pi / 4, math.atan2(0.5, math.sqrt(2)), 1.5],
                               atol=1e-5)


def test_unreachable_target_gives_least_squares_best_effort():
    r = robots.load("planar2r")
    target = np.array([3.0, 0.5])  # |target| = 3.04 > l1 + l2 = 2
    res = optik.solve(r, target, method="dls", q0=[0.3, 0.2], max_iter=500)
    assert not res.success
    assert res.status == "unreachable"
    assert res.info["min_curvature"] >= -1e-6
    # best effort: the stretched arm pointing at the target
    np.testing.assert_allclose(res.position_error, np.linalg.norm(target) - 2.0, atol=1e-6)
    p = r.fk(res.q)[:2, 3]
    np.testing.assert_allclose(p / np.linalg.norm(p), target / np.linalg.norm(target),
                               atol=1e-6)
    for method in ITERATIVE:
        res = optik.solve(r, target, method=method, q0=[0.3, 0.2], max_iter=50)
        assert not res.success and np.isfinite(res.q).all()


def test_saddle_is_not_called_unreachable():
    r = robots.load("rrp_polar")
    res = optik.solve(r, [1.0, 1.0, 1.0], method="transpose", q0=(-math.pi / 4, math.pi / 2, 1),
                      max_iter=15, tol=1e-5, tol_q=1e-6)
    assert res.status == "stalled" and res.info.get("saddle")


def test_position_orientation_and_weighted_tasks(ur5):
    rng = np.random.default_rng(11)
    q_star = ur5.random_configurations(1, rng=rng)[0]
    T = ur5.fk(q_star)
    q0 = q_star + 0.2
    res = optik.solve(ur5, T[:3, 3], method="dls", q0=q0)
    assert res.success and res.orientation_error == 0.0
    check_reaches(ur5, res, T[:3, 3])
    res = optik.solve(ur5, T, method="dls", q0=q0, task="orientation")
    assert res.success and res.position_error == 0.0
    assert angle_between(ur5.fk(res.q)[:3, :3], T[:3, :3]) < 1e-6
    res = optik.solve(ur5, T, method="dls", q0=q0, weights=[1, 1, 1, 0, 0, 1])
    assert res.success
    Tq = ur5.fk(res.q)
    assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
    with pytest.raises(optik.InvalidOptionError):
        optik.solve(ur5, T, method="dls", weights=[1, 1, 1])
    with pytest.raises(optik.InvalidOptionError):
        optik.solve(ur5, T[:3, 3], method="dls", task="pose")


def test_clamping_keeps_every_iterate_in_limits():
    p = robots.load("panda")
    rng = np.random.default_rng(2)
    for _ in range(5):
        T = p.fk(p.random_configurations(1, rng=rng)[0])
        q0 = p.random_configurations(1, rng=rng)[0]
        res = optik.solve(p, T, method="dls", q0=q0, clamp_limits=True, max_iter=50)
        assert np.all(res.history.q >= p.lower - 1e-12)
        assert np.all(res.history.q <= p.upper + 1e-12)
        if res.success:
            check_reaches(p, res, T)


def test_armijo_decreases_the_merit_monotonically(ur5):
    rng = np.random.default_rng(8)
    T = ur5.fk(ur5.random_configurations(1, rng=rng)[0])
    res = optik.solve(ur5, T, method="transpose", q0=ur5.random_configurations(1, rng=rng)[0],
                      line_search="armijo", alpha=2.0, max_iter=100)
    err = res.history.error
    assert np.all(np.diff(err) <= 1e-12)
    assert len(res.info["step_sizes"]) == res.iterations
    K = np.diag([2.0, 2, 2, 1, 1, 1])
    res2 = optik.solve(ur5, T, method="transpose", q0=res.q0, gain=K, line_search="armijo",
                       max_iter=20)
    assert np.isfinite(res2.q).all()


def test_restarts_and_seed_are_deterministic():
    p = robots.load("panda")
    T = p.fk(p.random_configurations(1, rng=np.random.default_rng(4))[0])
    q0 = np.array([2.5, 1.5, -2.5, -0.1, 2.5, 0.0, 2.5])
    a = optik.solve(p, T, method="newton", q0=q0, restarts=20, seed=7, max_iter=30)
    b = optik.solve(p, T, method="newton", q0=q0, restarts=20, seed=7, max_iter=30)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.starts == b.starts and a.iterations == b.iterations
    if a.success:
        check_reaches(p, a, T)
    assert a.starts >= 1 and a.info["total_iterations"] >= a.iterations


def test_hybrid_switches_to_newton(ur5):
    rng = np.random.default_rng(9)
    q_star = ur5.random_configurations(1, rng=rng)[0]
    T = ur5.fk(q_star)
    res = optik.solve(ur5, T, method="hybrid", q0=q_star + 0.3, max_iter=500, switch_tol=0.5)
    assert res.success and res.history.error[0] > 0.5
    assert res.info["phases"][0] == "gradient" and res.info["phases"][-1] == "newton"
    assert res.info["switched_at"] >= 1
    near = optik.solve(ur5, T, method="hybrid", q0=q_star + 0.01)
    assert near.info["phases"][0] == "newton"  # already small and well conditioned


# ------------------------------------------------------------------------------- errors
def test_unknown_method_and_options(ur5):
    T = ur5.fk(np.zeros(6))
    with pytest.raises(optik.SolverNotFoundError) as ei:
        optik.solve(ur5, T, method="magic")
    assert "newton" in str(ei.value) and "dls" in str(ei.value)
    with pytest.raises(optik.InvalidOptionError) as ei:
        optik.solve(ur5, T, method="newton", alpha=0.5)
    assert "alpha" in str(ei.value) and "singular_tol" in str(ei.value)
    for bad in [{"tol": -1}, {"tol": float("nan")}, {"max_iter": 0}, {"max_iter": 2.5},
                {"norm": "inf"}, {"restarts": -1}, {"line_search": "wolfe"},
                {"gain": np.ones((2, 2))}, {"gain": -np.eye(6)}, {"error": "euler"},
                {"task": "speed"}, {"clamp_limits": "yes"}, {"seed": "abc"}, {"seed": -1},
                {"damping": -0.1}, {"alpha": 0}]:
        method = "transpose" if {"gain", "line_search", "alpha"} & set(bad) else "dls"
        with pytest.raises(optik.InvalidOptionError):
            optik.solve(ur5, T, method=method, **bad)
    assert optik.method_options("newton")["singular_tol"] is None
    with pytest.raises(TypeError):
        optik.solvers.get("newton").options.defaults["tol"] = 1.0  # read-only
    assert issubclass(optik.InvalidOptionError, optik.OptikError)


def test_bad_targets_and_starts(ur5):
    with pytest.raises(optik.ShapeError):
        optik.solve(ur5, np.zeros(5), method="dls")
    with pytest.raises(optik.NonFiniteError):
        optik.solve(ur5, [np.nan, 0, 0], method="dls")
    T = np.eye(4)
    T[0, 3] = np.inf
    with pytest.raises(optik.NonFiniteError):
        optik.solve(ur5, T, method="dls")
    with pytest.raises(optik.InvalidInputError, match="rotation") as exc:  # a value error
        optik.solve(ur5, np.diag([2.0, 1, 1, 1]), method="dls")
    assert isinstance(exc.value, ValueError) and not isinstance(exc.value, TypeError)
    for method in ("dls", "analytic"):  # not a rigid transform: the last row
        with pytest.raises(optik.InvalidInputError, match="last row"):
            optik.solve(ur5, np.diag([1.0, 1, 1, 2]), method=method)
    with pytest.raises(optik.ShapeError, match="q0"):
        optik.solve(ur5, [0.3, 0.1, 0.2], method="dls", q0=np.zeros(5))
    with pytest.raises(optik.NonFiniteError):
        optik.solve(ur5, [0.3, 0.1, 0.2], method="dls", q0=[0, 0, 0, 0, 0, np.nan])
    with pytest.raises(optik.FrameNotFoundError):
        optik.solve(ur5, [0.3, 0.1, 0.2], method="dls", frame="nope")


def test_solve_all_numeric_deduplicates():
    r = robots.load("planar2r")
    sols = optik.solve_all(r, [1.0, 1.0], method="newton", restarts=30, seed=1)
    assert len(sols) == 2  # elbow up and elbow down, each found once
    for s in sols:
        check_reaches(r, s, [1.0, 1.0])
    qs = sorted(tuple(np.round(s.q, 6)) for s in sols)
    np.testing.assert_allclose(qs, sorted([(0.0, math.pi / 2), (math.pi / 2, -math.pi / 2)]),
                               atol=1e-6)


# --------------------------------------------------------------- property-based invariants
@st.composite
def dh_robots(draw):
    n = draw(st.integers(2, 8))
    fl = st.floats(-1.0, 1.0, allow_nan=False)
    a = [draw(fl) for _ in range(n)]
    d = [draw(fl) for _ in range(n)]
    alpha = [draw(st.sampled_from([0.0, math.pi / 2, -math.pi / 2, 0.3])) for _ in range(n)]
    types = "".join(draw(st.sampled_from("RRRP")) for _ in range(n))
    conv = draw(st.sampled_from(["standard", "modified"]))
    return n, a, d, alpha, types, conv, draw(st.integers(0, 10_000))


@settings(max_examples=300 if SLOW else 30, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(dh_robots(), st.sampled_from(["dls", "newton", "hybrid"]), st.booleans())
def test_success_means_reached_and_in_limits(spec, method, pose):
    _, a, d, alpha, types, conv, seed = spec
    lim = np.where(np.array(list(types)) == "P", 1.0, 2.5)
    robot = optik.Robot.from_dh(a, d, alpha, joint_types=types, convention=conv,
                                lower=-lim, upper=lim, compile=False)
    rng = np.random.default_rng(seed)
    q_star = robot.random_configurations(1, rng=rng)[0]
    T = robot.fk(q_star)
    target = T if pose else T[:3, 3]  # reachable by construction
    res = optik.solve(robot, target, method=method, restarts=2, seed=seed, max_iter=60)
    assert np.isfinite(res.q).all() and np.isfinite(res.error_norm)
    if res.success:
        check_reaches(robot, res, target, tol_p=1e-5)
    again = optik.solve(robot, target, method=method, restarts=2, seed=seed, max_iter=60)
    np.testing.assert_array_equal(res.q, again.q)
    assert res.status == again.status


@pytest.mark.parametrize("name", robots.names())
def test_every_builtin_every_method_is_finite_from_zero_and_far(name):
    """q = 0 is singular for most arms (stretched, wrist aligned); far targets are out of
    reach. Neither may give NaN or an exception -- only a status."""
    robot = robots.load(name) if name != "planar_nr" else robots.load(name, n=6)
    rng = np.random.default_rng(0)
    T = robot.fk(robot.random_configurations(1, rng=rng)[0])
    far = T[:3, 3] * 0 + np.array([50.0, -40.0, 30.0])
    if robot.name.startswith("planar"):
        far = far[:2]
    for method in ITERATIVE:
        for target in (T[:3, 3], far):
            res = optik.solve(robot, target, method=method, q0=np.zeros(robot.dof),
                              max_iter=30)
            assert np.isfinite(res.q).all() and np.isfinite(res.error_norm)
            assert np.isfinite(res.history.q).all() and isinstance(res.status, optik.Status)
            if target is far and name != "rrp_polar":  # its q3 is unbounded: reachable
                assert not res.success
            elif res.success:
                check_reaches(robot, res, target)
        res = optik.solve(robot, far, method="newton", q0=np.zeros(robot.dof),
                          singular_tol=1e-6, max_iter=30)
        assert np.isfinite(res.q).all()
        assert res.success == (name == "rrp_polar" and res.status == "converged")


def test_clamping_wraps_full_turn_joints_instead_of_pinning_them(ur5):
    """UR joints span +-2 pi: an angle pushed past a limit is the same joint position as one
    2 pi inside it, so clamping must wrap it, not pin it at the bound."""
    rng = np.random.default_rng(12)
    ok = 0
    for _ in range(20):
        T = ur5.fk(ur5.random_configurations(1, rng=rng)[0])
        res = optik.solve(ur5, T, method="newton", q0=ur5.random_configurations(1, rng=rng)[0],
                          clamp_limits=True, tol=1e-9)
        assert np.all(np.abs(res.history.q) <= 2 * np.pi + 1e-12)
        if res.success:
            check_reaches(ur5, res, T)
            ok += 1
    assert ok >= 15  # pinned at +-2 pi, clamped Newton solved 4 % of such targets


def test_wrap_into_limits():
    from optik.joints import wrap_into_limits

    r = optik.Robot.from_dh([1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 0], joint_types="RRRP",
                            lower=[-np.inf, -1.0, 0.0, -1.0], upper=[np.inf, 1.0, 0.5, 1.0],
                            compile=False)
    q = np.array([3 * np.pi + 0.1, 0.5 + 2 * np.pi, 1.0, 5.0])
    w = wrap_into_limits(r, q)
    np.testing.assert_allclose(w[0], -np.pi + 0.1)  # unlimited: to (-pi, pi]
    np.testing.assert_allclose(w[1], 0.5)  # outside, with an equivalent angle inside
    assert w[2] == 1.0  # outside, no equivalent inside [0, 0.5]: kept (and flagged later)
    assert w[3] == 5.0  # prismatic: never wrapped
    inside = np.array([0.3, -0.9, 0.2, 0.1])
    np.testing.assert_array_equal(wrap_into_limits(r, inside), inside)
    assert wrap_into_limits(r, inside) is not inside
    np.testing.assert_allclose(wrap_into_limits(r, np.array([np.pi, 0, 0, 0]))[0], np.pi)
    for qq in (q, inside):  # same pose, whatever the wrapping
        np.testing.assert_allclose(r.fk(wrap_into_limits(r, qq)), r.fk(qq), atol=1e-12)


def test_wrap_is_one_rule_for_numbers_arrays_and_casadi_on_both_intervals():
    import casadi as ca

    from optik import joints
    from optik.tasks import JointTask, PostureTask

    x = np.array([-3 * np.pi, -np.pi, -np.pi + 1e-9, -1.0, 0.0, 2.0, np.pi, np.pi + 1e-9,
                  7.5, -1e3, 1e3])
    sx = ca.SX.sym("x")
    for interval, lo_closed in (("(-pi, pi]", False), ("[-pi, pi)", True)):
        w = joints.wrap(x, interval)
        assert w.shape == x.shape
        assert np.all(w >= -np.pi if lo_closed else w > -np.pi)
        assert np.all(w < np.pi if lo_closed else w <= np.pi)
        np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)  # the same angle
        np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-12)
        f = ca.Function("w", [sx], [joints.wrap(sx, interval)])
        symbolic = np.array([float(f(v)) for v in x])
        np.testing.assert_allclose(symbolic, w, atol=1e-12)  # one rule, compiled or not
        assert joints.wrap(float(x[-1]), interval) == pytest.approx(w[-1])
    assert joints.wrap(np.pi) == np.pi and joints.wrap(-np.pi) == np.pi
    assert joints.wrap(np.pi, "[-pi, pi)") == -np.pi
    assert joints.wrap_angle(x).tolist() == joints.wrap(x).tolist()  # the public alias
    with pytest.raises(optik.InvalidInputError, match=r"\(-pi, pi\]"):
        joints.wrap(1.0, "[0, 2pi)")
    # every use: the differences, the joint tasks' compiled errors, the limits' wrapping
    r = robots.load("ur5")
    rng = np.random.default_rng(3)
    q = r.random_configurations(1, rng=rng)[0]
    q_ref = q + rng.uniform(-20, 20, r.dof)
    d = joints.difference(r, q_ref, q)
    np.testing.assert_array_equal(d, joints.wrap(q_ref - q, "[-pi, pi)"))
    np.testing.assert_allclose(PostureTask(q_ref).evaluate(r, q)[0], d, atol=1e-12)
    e = JointTask(0, float(q_ref[0])).evaluate(r, q)[0]
    np.testing.assert_allclose(e, [d[0]], atol=1e-12)


def test_failed_runs_return_the_best_iterate():
    r = robots.load("planar2r")
    res = optik.solve(r, [3.0, 0.5], method="newton", q0=[0.3, 0.2], max_iter=100)
    # 3 m away from a 2 m arm: proven unreachable; the run itself hit max_iter
    assert res.status == "unreachable" and res.info["run_status"] == "max_iterations"
    assert not res.success
    assert res.error_norm == pytest.approx(res.history.error.min())
    k = res.info["best_iteration"]
    np.testing.assert_allclose(r.fk(res.q), r.fk(res.history.q[k]), atol=1e-12)
    np.testing.assert_allclose(r.fk(res.info["last_q"]), r.fk(res.history.q[-1]), atol=1e-12)
    assert res.position_error == pytest.approx(
        np.linalg.norm(r.fk(res.q)[:2, 3] - [3.0, 0.5]), abs=1e-12)
