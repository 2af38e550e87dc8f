"""Closed-form solutions vs the numerical methods (each an oracle for the other)."""

import math

import numpy as np
import pytest

import optik
from optik import robots


def same_modulo_2pi(robot, a, b, tol):
    d = np.asarray(a, float) - np.asarray(b, float)
    rev = robot.revolute
    d[rev] = np.remainder(d[rev] + math.pi, 2 * math.pi) - math.pi
    return bool(np.max(np.abs(d)) <= tol)


def target_of(robot, q):
    T = robot.fk(q)
    return T if robot.name in ("ur10", "ur5", "puma560") else (
        T[:2, 3] if robot.name == "planar2r" else T[:3, 3])


@pytest.mark.parametrize("name", ["planar2r", "rrp_polar", "elbow_offset", "puma560", "ur5",
                                  "ur10"])
@pytest.mark.parametrize("method", ["newton", "dls"])
def test_numerical_methods_reach_the_closed_form_solutions_from_nearby(name, method):
    robot = robots.load(name)
    rng = np.random.default_rng(21)
    q_star = robot.random_configurations(1, rng=rng)[0]
    target = target_of(robot, q_star)
    sols = optik.solve_all(robot, target, method="analytic")
    assert sols and all(s.position_error < 1e-9 and s.orientation_error < 1e-9 for s in sols)
    for s in sols:
        q0 = s.q + 0.02 * rng.standard_normal(robot.dof)
        res = optik.solve(robot, target, method=method, q0=q0, tol=1e-10, max_iter=200)
        assert res.status == "converged", (s.label, res)
        assert same_modulo_2pi(robot, res.q, s.q, 1e-6), (s.label, res.q, s.q)


@pytest.mark.parametrize(("name", "seed"), [("ur10", 0), ("puma560", 5)])
def test_solve_all_finds_all_eight_closed_form_solutions(name, seed):
    robot = robots.load(name)
    q_star = robot.random_configurations(1, rng=np.random.default_rng(seed))[0]
    T = robot.fk(q_star)
    closed = optik.solve_all(robot, T, method="analytic", limits="filter")
    assert len(closed) == 8 and len({s.label for s in closed}) == 8
    for s in closed:
        Tq = robot.fk(s.q)  # independent check
        assert np.linalg.norm(Tq - T) < 1e-9 and robot.within_limits(s.q)
    numeric = optik.solve_all(robot, T, method="newton", restarts=200, seed=1, tol=1e-10)
    assert len(numeric) == 8
    for s in closed:
        assert sum(same_modulo_2pi(robot, n.q, s.q, 1e-6) for n in numeric) == 1, s.label
    for n in numeric:
        assert np.linalg.norm(robot.fk(n.q) - T) < 1e-8 and robot.within_limits(n.q)


def test_analytic_through_solve_flags_and_filters_limits():
    r = robots.load("rrp_polar")
    sols = optik.solve_all(r, [1.0, 1.0, 1.0], method="analytic")
    assert len(sols) == 4  # two regular solutions with q3 > 0, two mirrored with q3 < 0
    assert sum(s.success for s in sols) == 2
    assert all(not s.within_limits for s in sols if s.q[2] < 0)
    kept = optik.solve_all(r, [1.0, 1.0, 1.0], method="analytic", limits="filter")
    assert len(kept) == 2 and all(s.q[2] > 0 and s.success for s in kept)
    expected = [(math.pi / 4, math.atan2(0.5, math.sqrt(2)), 1.5),
                (-3 * math.pi / 4, math.pi - math.atan2(0.5, math.sqrt(2)), 1.5)]
    for e in expected:
        assert any(same_modulo_2pi(r, s.q, e, 1e-12) for s in kept)
    first = optik.solve(r, [1.0, 1.0, 1.0], method="analytic", limits="filter")
    assert first.success and first.label and first.iterations == 0
    # singular target on the z axis: a solution is still returned, and flagged
    on_axis = optik.solve_all(r, [0.0, 0.0, 1.3], method="analytic", limits="filter")
    assert on_axis and all("singular" in s.info for s in on_axis)
    for s in on_axis:
        np.testing.assert_allclose(r.fk(s.q)[:3, 3], [0, 0, 1.3], atol=1e-12)


def test_analytic_unreachable_and_unsupported():
    r = robots.load("planar2r")
    res = optik.solve_all(r, [2.5, 0.0], method="analytic")
    assert len(res) == 1 and res[0].status == "unreachable" and not res[0].success
    assert np.isfinite(res[0].q).all()
    np.testing.assert_allclose(res[0].position_error, 0.5, atol=1e-9)
    with pytest.raises(optik.NoClosedFormError, match="7 joints") as ei:
        optik.solve(robots.load("panda"), np.eye(4), method="analytic")
    assert "unknown method" not in str(ei.value) and "ur_6r" in str(ei.value)
    with pytest.raises(optik.InvalidOptionError, match="phi"):
        optik.solve(robots.load("rexarm4"), [0.2, 0.0, 0.2], method="analytic")
    with pytest.raises(optik.InvalidOptionError):
        optik.solve(r, [1.0, 1.0], method="analytic", limits="ignore")


def test_rexarm4_position_and_pitch():
    r = robots.load("rexarm4")
    q_star = np.array([0.3, 0.4, -0.6, 0.5])
    p = r.fk(q_star)[:3, 3]
    phi = q_star[1] + q_star[2] + q_star[3]
    sols = optik.solve_all(r, p, method="analytic", phi=phi)
    assert len(sols) >= 2
    assert any(same_modulo_2pi(r, s.q, q_star, 1e-9) for s in sols)
    for s in sols:
        assert np.linalg.norm(r.fk(s.q)[:3, 3] - p) < 1e-9
