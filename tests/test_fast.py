"""The compiled one-shot solver (method "lm"), the default "auto", and solve_batch.

Every success is re-checked outside the solver: FK of the answer against the target and the
joint limits.
"""

import time

import numpy as np
import pytest

import optik
from optik import robots
from optik.spatial import angle_between

pytestmark = pytest.mark.skipif(optik.build.backend() == "casadi",
                                reason="the compiled solver needs a C compiler")


def reached(robot, q, T, tol_p=1e-6, tol_r=1e-5, frame=None):
    Tq = robot.fk(q, frame)
    if np.shape(T) == (3,):
        return bool(np.linalg.norm(Tq[:3, 3] - T) <= tol_p and robot.within_limits(q))
    return bool(np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= tol_p
                and angle_between(Tq[:3, :3], T[:3, :3]) <= tol_r and robot.within_limits(q))


@pytest.fixture(scope="module", params=["panda", "ur5", "iiwa14"])
def case(request):
    robot = robots.load(request.param)
    rng = np.random.default_rng(7)
    targets = robot.fk_batch(robot.random_configurations(40, rng=rng))
    starts = robot.random_configurations(40, rng=rng)
    return robot, targets, starts


def test_successes_are_real_and_failures_are_honest(case):
    robot, targets, starts = case
    n_ok = 0
    for T, q0 in zip(targets, starts, strict=True):
        res = optik.solve(robot, T, method="lm", q0=q0, timeout=None)
        assert np.isfinite(res.q).all() and robot.within_limits(res.q)
        assert res.success == reached(robot, res.q, T), res
        assert res.position_error <= 1e-6 or not res.success
        n_ok += res.success
    assert n_ok == len(targets)  # reachable targets, 500 starts: every one is found


def test_default_method_is_auto_and_says_what_ran(case):
    robot, targets, starts = case
    res = optik.solve(robot, targets[0], q0=starts[0])
    assert res.method == "lm" and res.info["requested"] == "auto"
    assert res.success and reached(robot, res.q, targets[0])


def test_same_seed_same_answer_single_and_batch_any_workers(case):
    robot, targets, starts = case
    a = [optik.solve(robot, T, method="lm", q0=q0, seed=3, timeout=None).q
         for T, q0 in zip(targets[:10], starts[:10], strict=True)]
    b = [optik.solve(robot, T, method="lm", q0=q0, seed=3, timeout=None).q
         for T, q0 in zip(targets[:10], starts[:10], strict=True)]
    np.testing.assert_array_equal(a, b)
    batches = [optik.solve_batch(robot, targets, q0=starts, seed=3, workers=w) for w in (1, 2, 3)]
    for B in batches[1:]:
        np.testing.assert_array_equal(B.q, batches[0].q)
        np.testing.assert_array_equal(B.success, batches[0].success)
    B = batches[0]
    assert B.success.all() and len(B) == len(targets)
    for q, T, ok in zip(B.q, targets, B.success, strict=True):
        assert ok == reached(robot, q, T)


def test_selection_closest_and_manipulability(case):
    robot, targets, starts = case
    T, q0 = targets[1], starts[1]
    kw = {"q0": q0, "timeout": None, "restarts": 40, "seed": 1}
    first = optik.solve(robot, T, method="lm", select="first", **kw)
    close = optik.solve(robot, T, method="lm", select="closest", **kw)
    manip = optik.solve(robot, T, method="lm", select="manipulability", **kw)
    for r in (first, close, manip):
        assert r.success and reached(robot, r.q, T)
    assert close.info["solutions"] >= 1
    assert np.sum((close.q - q0) ** 2) <= np.sum((first.q - q0) ** 2) + 1e-12

    def logm(q):
        J = robot.jacobian(q)
        return 0.5 * np.linalg.slogdet(J @ J.T if J.shape[0] <= J.shape[1] else J.T @ J)[1]

    assert logm(manip.q) >= logm(first.q) - 1e-9
    assert abs(manip.info["manipulability_log"] - logm(manip.q)) < 1e-6


def test_position_targets_and_other_frames():
    robot = robots.load("panda")
    rng = np.random.default_rng(2)
    q = robot.random_configurations(5, rng=rng)
    for qi in q:
        p = robot.fk(qi)[:3, 3]
        res = optik.solve(robot, p, method="lm")
        assert res.success and reached(robot, res.q, p)
        T4 = robot.fk(qi, "link4")
        res = optik.solve(robot, T4, method="lm", frame="link4")
        assert res.success and reached(robot, res.q, T4, frame="link4")
    B = optik.solve_batch(robot, robot.fk_batch(q)[:, :3, 3])
    assert B.success.all()


def test_time_budget_and_unreachable_targets():
    robot = robots.load("panda")
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]  # beyond reach
    optik.solve(robot, T, method="lm", restarts=0)  # the first call builds the library
    for budget in (0.002, 0.02):
        t = time.perf_counter()
        res = optik.solve(robot, T, method="lm", timeout=budget, restarts=10**6)
        elapsed = time.perf_counter() - t
        assert elapsed < 2 * budget + 0.002, elapsed
        assert res.status == optik.Status.TIMEOUT and not res.success
        assert np.isfinite(res.q).all() and robot.within_limits(res.q)
        assert res.position_error > 1.0  # the best effort says how far it is
    res = optik.solve(robot, T, method="lm", timeout=None, restarts=5)
    assert res.status == optik.Status.MAX_ITERATIONS and not res.success and res.starts == 6


@pytest.mark.parametrize("bad", [np.full((4, 4), np.nan), np.diag([1.0, 1.0, 1.0, 2.0]),
                                 np.diag([1.0, 2.0, 1.0, 1.0]), np.diag([-1.0, 1, 1, 1])])
def test_invalid_targets_raise(bad):
    robot = robots.load("ur5")
    with pytest.raises(optik.InvalidInputError):
        optik.solve(robot, bad, method="lm")
    with pytest.raises(optik.InvalidInputError):
        optik.solve_batch(robot, np.stack([np.eye(4), bad]))
    with pytest.raises(optik.InvalidInputError):
        optik.solve(robot, "abc")
    with pytest.raises(optik.ShapeError):
        optik.solve_batch(robot, np.zeros((3, 4)))


def test_batch_falls_back_to_any_method():
    robot = robots.load("planar2r")
    targets = np.array([[1.2, 0.5], [0.3, 1.1]])
    B = optik.solve_batch(robot, np.c_[targets, np.zeros(2)], method="dls", restarts=5)
    assert B.method == "dls"
    for q, p in zip(B.q, targets, strict=True):
        np.testing.assert_allclose(robot.fk(q)[:2, 3], p, atol=1e-5)
