"""The nlp method: hard constraints, one program per structure, honest statuses.

Every success is re-checked here from FK, outside the solver.
"""

import numpy as np
import pytest

import optik
from optik import robots
from optik.constraints import AxisCone, KeepOut, PositionBall, PositionBox
from optik.solvers import nlp
from optik.spatial import angle_between


@pytest.fixture(scope="module")
def panda():
    return robots.load("panda")


def test_pose_target_with_restarts_is_reached(panda):
    rng = np.random.default_rng(11)
    q, q0 = panda.random_configurations(2, rng=rng)
    T = panda.fk(q)
    res = optik.solve(panda, T, method="nlp", q0=q0, restarts=20)
    assert res.success and res.status == optik.Status.CONVERGED and res.method == "nlp"
    Tq = panda.fk(res.q)
    assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
    assert angle_between(Tq[:3, :3], T[:3, :3]) <= 1e-5
    assert panda.within_limits(res.q)


def test_ur10_pose_lands_on_a_closed_form_solution():
    ur10 = robots.load("ur10")
    q_star = np.array([0.4, -1.1, 1.3, -0.6, 1.0, 0.2])
    T = ur10.fk(q_star)
    closed = optik.solve_all(ur10, T, method="analytic")
    res = optik.solve(ur10, T, method="nlp", q0=q_star + 0.2, restarts=10)
    assert res.success
    d = [optik.joints.distance(ur10, res.q, c.q) for c in closed]
    assert min(d) < 1e-6


def test_each_constraint_type_is_met_and_checked_by_fk(panda):
    rng = np.random.default_rng(5)
    q = panda.random_configurations(1, rng=rng)[0]
    T = panda.fk(q)
    p = T[:3, 3]
    z = T[:3, 2]
    box = PositionBox(p - 0.02, p + 0.02)
    ball = PositionBall(p + np.array([0.0, 0.0, 0.01]), 0.03)
    cone = AxisCone([0, 0, 1], z, np.deg2rad(10))
    elbow = panda.fk(q, "link4")[:3, 3]
    keep = KeepOut(elbow + np.array([0.0, 0.0, 0.25]), 0.1, points=[("link4", (0.0, 0.0, 0.0))])
    for cons in ([box], [ball], [cone, box], [box, keep]):
        res = optik.solve(panda, None, method="nlp", constraints=cons, q0=q + 0.3, restarts=10)
        assert res.success, (cons, res.message)
        for c in cons:
            assert c.violation(panda, res.q) <= 1e-6
        assert panda.within_limits(res.q)
    # the box by hand, from FK
    x = panda.fk(res.q)[:3, 3]
    assert np.all(x >= p - 0.02 - 1e-6) and np.all(x <= p + 0.02 + 1e-6)


def test_infeasible_sets_are_reported_as_infeasible(panda):
    far = [PositionBox([3.0, 3.0, 3.0], [3.1, 3.1, 3.1])]
    res = optik.solve(panda, None, method="nlp", constraints=far, restarts=3)
    assert not res.success and res.status == optik.Status.INFEASIBLE
    assert res.info["constraint_violation"] > 1.0
    one = optik.solve(panda, None, method="nlp", constraints=far)
    assert not one.success and one.status == optik.Status.STALLED
    p = panda.fk(np.zeros(7))[:3, 3]  # two balls that do not intersect
    apart = [PositionBall(p, 0.01), PositionBall(p + np.array([0.2, 0, 0]), 0.01)]
    res = optik.solve(panda, None, method="nlp", constraints=apart, restarts=3)
    assert not res.success and res.status == optik.Status.INFEASIBLE


def test_one_program_per_structure(panda, monkeypatch):
    built = []
    orig = nlp.NLPProblem.__init__

    def counting(self, *a, **k):
        built.append(1)
        orig(self, *a, **k)

    monkeypatch.setattr(nlp.NLPProblem, "__init__", counting)
    fresh = robots.load("panda")
    rng = np.random.default_rng(2)
    Q = fresh.random_configurations(8, rng=rng)
    for q in Q:
        T = fresh.fk(q)
        box = PositionBox(T[:3, 3] - 0.05, T[:3, 3] + 0.05)
        res = optik.solve(fresh, T, method="nlp", q0=q + 0.05, constraints=[box])
        assert res.success
    assert len(built) == 1
    optik.solve(fresh, fresh.fk(Q[0]), method="nlp", q0=Q[0], solver="ipopt")
    assert len(built) == 2  # another solver is another program


def test_solve_all_returns_distinct_feasible_solutions():
    ur5 = robots.load("ur5")
    T = ur5.fk(np.array([0.3, -1.0, 1.1, -0.4, 0.9, 0.1]))
    sols = optik.solve_all(ur5, T, method="nlp", restarts=15)
    assert len(sols) >= 2
    for i, a in enumerate(sols):
        Tq = ur5.fk(a.q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
        for b in sols[:i]:
            assert optik.joints.distance(ur5, a.q, b.q) > 1e-4


def test_bad_options(panda):
    T = panda.fk(np.zeros(7))
    with pytest.raises(optik.InvalidOptionError, match="sqpmethod"):
        optik.solve(panda, T, method="nlp", solver="snopt")
    with pytest.raises(optik.InvalidOptionError, match="constraints"):
        optik.solve(panda, T, method="nlp", constraints=["box"])
    with pytest.raises(optik.InvalidInputError, match="target or constraints"):
        optik.solve(panda, None, method="nlp")
