"""The one restart loop (optik.solvers.multistart), as every restarting method runs it.

Issue 18: when the time budget stopped a solve before its second start, the classical engine
and the QP reported ``starts=2`` (the NLP 1), and the QP then hid ``infeasible`` behind
``timeout``. ``starts`` now counts the starts actually run, in every method; the compiled
``lm`` loop (in C) follows the same rule.
"""

import numpy as np
import pytest

import optik
from optik import robots
from optik.build import backend
from optik.limits import LinearConstraint
from optik.solvers import iterative, multistart, nlp_problem, qp
from optik.solvers.multistart import Starts

S = optik.Status
CLASSICAL = ["newton", "dls", "transpose", "hybrid"]


@pytest.fixture(scope="module")
def ur5():
    return robots.load("ur5")


@pytest.fixture(scope="module")
def panda():
    return robots.load("panda")


def _far():
    T = np.eye(4)
    # out of reach of every arm here, yet within the reach bound (robot.reach(): 1.19 m for
    # the UR5), so that the budget, not the reach proof, decides the status
    T[:3, 3] = [1.15, 0.0, 0.0]
    return T


def _counting(monkeypatch, owner, name):
    """Count the calls of ``owner.name`` (one per start run)."""
    calls = []
    orig = getattr(owner, name)

    def wrapped(*args, **kwargs):
        calls.append(1)
        return orig(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapped)
    return calls


# ---------------------------------------------------------------------------- the budget
@pytest.mark.parametrize("method", CLASSICAL)
def test_classical_budget_within_the_first_start_counts_one(ur5, method, monkeypatch):
    runs = _counting(monkeypatch, iterative, "iterate")
    opts = {"dls": {"damping": 100.0}, "transpose": {"alpha": 1e-4},
            "hybrid": {"alpha": 1e-4}}.get(method, {})  # slow steps: no stop at rest
    res = optik.solve(ur5, _far(), method=method, q0=np.full(6, 0.3), max_iter=10**6,
                      tol_q=0.0, restarts=5, timeout=0.02, **opts)
    assert len(runs) == 1
    assert res.starts == 1 and res.status == S.TIMEOUT and not res.success


@pytest.mark.parametrize("method", CLASSICAL)
def test_classical_starts_count_the_runs_when_the_budget_ends_the_restarts(ur5, method,
                                                                           monkeypatch):
    # the budget is the whole solve's: a first solve of this task structure builds its
    # expressions (~0.1 s, more than the budget) -- built here first, so that the restarts
    # are what the budget ends (the test failed when run alone)
    optik.solve(ur5, _far(), method=method, max_iter=1)
    runs = _counting(monkeypatch, iterative, "iterate")
    res = optik.solve(ur5, _far(), method=method, max_iter=5, restarts=10**6, timeout=0.05)
    assert 1 < len(runs) < 10**6
    assert res.starts == len(runs) and res.status == S.TIMEOUT
    # what the best run itself ended with (unless the best is the run the budget cut)
    assert res.info.get("run_status", "max_iterations") == "max_iterations"


def test_qp_starts_count_the_runs_when_the_budget_ends_the_restarts(ur5, monkeypatch):
    optik.solve(ur5, _far(), method="qp", max_iter=1)  # built outside the budget
    runs = _counting(monkeypatch, qp, "_run_once")
    res = optik.solve(ur5, _far(), method="qp", max_iter=3, restarts=10**6, timeout=0.1)
    assert 1 < len(runs) < 10**6
    assert res.starts == len(runs) and res.status == S.TIMEOUT


def test_qp_budget_within_the_first_start_counts_one(ur5, monkeypatch):
    optik.solve(ur5, _far(), method="qp", max_step=1e-6, max_iter=1)  # built first
    runs = _counting(monkeypatch, qp, "_run_once")
    res = optik.solve(ur5, _far(), method="qp", max_step=1e-6, tol_q=0.0, max_iter=10**6,
                      restarts=5, timeout=0.05)
    assert len(runs) == 1 and res.starts == 1 and res.status == S.TIMEOUT


def test_qp_infeasible_from_every_start_the_budget_allowed(panda, monkeypatch):
    """The budget stopped the restarts; every start that ran was infeasible: so it says."""
    bad = LinearConstraint(np.array([[1.0] + [0] * 6, [-1.0] + [0] * 6]), np.array([-1, -1]))
    q = np.array([0.1, 0.2, 0.0, -1.5, 0.0, 1.6, 0.3])
    first = optik.solve(panda, panda.fk(q), method="qp", limits=[bad])  # built first
    assert first.status == S.INFEASIBLE
    runs = _counting(monkeypatch, qp, "_run_once")
    res = optik.solve(panda, panda.fk(q), method="qp", limits=[bad], restarts=10**6,
                      timeout=0.01)
    assert 1 <= len(runs) < 10**6 and res.starts == len(runs)
    # the last start may be stopped before its first step: it decides nothing
    assert res.status == S.INFEASIBLE and res.info["infeasible_starts"] >= len(runs) - 1


def test_nlp_starts_count_the_runs_when_the_budget_ends_the_restarts(panda, monkeypatch):
    runs = _counting(monkeypatch, nlp_problem.NLPProblem, "solve")
    far = [optik.constraints.PositionBox([3.0, 3.0, 3.0], [3.1, 3.1, 3.1])]
    for mi in (None, 1):  # built outside the budget (a program with a deadline check)
        optik.solve(panda, None, method="nlp", constraints=far, timeout=60.0, max_iter=mi,
                    penalty_updates=0)
    runs.clear()
    res = optik.solve(panda, None, method="nlp", constraints=far, restarts=10**6,
                      timeout=1.0, penalty_updates=0)  # > 3 runs even on a loaded machine
    assert 3 < len(runs) < 10**6
    # what the starts that ran established is kept over the budget: no start met the box
    assert res.starts == len(runs) and res.status == S.INFEASIBLE
    runs.clear()
    res = optik.solve(panda, None, method="nlp", constraints=far, restarts=10**6,
                      timeout=0.1, penalty_updates=0, max_iter=1)
    assert res.starts == len(runs) > 1 and res.status == S.TIMEOUT
    assert res.info.get("run_status", "max_iterations") == "max_iterations"


@pytest.mark.skipif(backend() == "casadi", reason="lm runs in C")
def test_lm_starts_count_the_starts_begun(ur5):
    """The C loop's count: its steps lie between those of n - 1 and of n whole starts."""
    T = _far()
    cut = optik.solve(ur5, T, method="lm", restarts=10**6, timeout=0.002)
    n = cut.starts
    assert cut.status == S.TIMEOUT and 2 < n < 10**6
    whole = optik.solve(ur5, T, method="lm", restarts=n - 1, timeout=None)
    fewer = optik.solve(ur5, T, method="lm", restarts=n - 2, timeout=None)
    assert whole.starts == n and fewer.starts == n - 1
    assert fewer.iterations < cut.iterations <= whole.iterations


@pytest.mark.parametrize("method", [*CLASSICAL, "qp", "nlp"])
def test_no_budget_runs_every_start(ur5, method, monkeypatch):
    runs = _counting(monkeypatch, iterative, "iterate")
    res = optik.solve(ur5, _far(), method=method, max_iter=3, restarts=4)
    assert res.starts == 5 and not res.success
    if method in CLASSICAL:
        assert len(runs) == 5


# ---------------------------------------------------------------------------- the starts
def test_starts_are_the_seeded_draws_within_the_sampling_bounds(ur5):
    a = Starts(ur5, None, 3)
    b = Starts(ur5, None, 3, random_first=True)
    assert np.array_equal(a.first, optik.joints.default_start(ur5)) and not a.first_is_random
    lo, hi = ur5.sampling_bounds()
    draws = [a(i) for i in range(1, 4)]
    assert b.first_is_random and np.array_equal(b.first, draws[0])
    assert all(((lo <= d) & (d <= hi)).all() for d in draws)
    assert np.array_equal(Starts(ur5, np.full(6, 0.1), 0)(0), np.full(6, 0.1))


def test_multistart_stops_at_the_first_success_and_keeps_the_best():
    def res(err, ok):
        return optik.IKResult(q=np.zeros(1), success=ok, status=S.CONVERGED if ok else
                              S.MAX_ITERATIONS, iterations=2, position_error=err,
                              orientation_error=0.0, error_norm=err, within_limits=True,
                              history=optik.solvers.History.single(np.zeros(1), err),
                              time=0.0, method="t")

    seq = [res(3.0, False), res(1.0, False), res(2.0, False), res(0.0, True), res(0.0, True)]
    robot = robots.load("planar2r")
    best, = multistart.multistart(lambda q, i: seq[i], Starts(robot, None, 0), restarts=4,
                                  t0=0.0, deadline=None)
    assert best is seq[3] and best.starts == 4 and best.info["total_iterations"] == 8
    seq[3] = res(0.5, False)
    best, = multistart.multistart(lambda q, i: seq[i], Starts(robot, None, 0), restarts=3,
                                  t0=0.0, deadline=None)
    assert best is seq[3] and best.starts == 4 and best.status == S.MAX_ITERATIONS
