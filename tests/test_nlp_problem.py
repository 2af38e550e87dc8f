"""The prototype NLPProblem: built once, constraints met (checked by FK), infeasible found."""

import numpy as np
import pytest

import optik
from optik.constraints import (
    AxisCone,
    Expression,
    Gaze,
    HalfSpace,
    KeepOut,
    Orientation,
    PoseEquality,
    PositionBall,
    PositionBox,
)
from optik.joints import distance
from optik.solvers.nlp_problem import NLPProblem
from optik.spatial import angle_between


@pytest.fixture(scope="module")
def panda():
    return optik.robots.load("panda")


def _pose_error(robot, q, T):
    Tq = robot.fk(q)
    return np.linalg.norm(Tq[:3, 3] - T[:3, 3]), angle_between(Tq[:3, :3], T[:3, :3])


def test_pose_targets_reached_with_one_build(panda, rng, monkeypatch):
    prob = NLPProblem(panda, target=np.eye(4) @ panda.fk(np.full(7, 0.1)), codegen=False)
    import casadi

    made = []
    real = casadi.nlpsol
    monkeypatch.setattr(casadi, "nlpsol", lambda *a, **k: made.append(a) or real(*a, **k))
    lo, hi = panda.sampling_bounds()
    n_ok = 0
    for q_t in panda.random_configurations(6, rng=rng):
        T = panda.fk(q_t)
        q0 = np.clip(q_t + 0.2 * rng.normal(size=7), lo, hi)
        q, st = prob.solve(q0, target=T)
        dp, da = _pose_error(panda, q, T)
        ok = dp < 1e-8 and da < 1e-8 and panda.within_limits(q)
        n_ok += ok
        assert ok == (st["violation"] < 1e-8 and st["within_limits"])
    assert n_ok >= 5
    assert prob.builds == 1 and made == []  # no solver made per target


def test_each_constraint_type_is_met(panda, rng):
    """A constrained reach; every condition re-checked from FK here, not by the solver."""
    q_t = np.array([0.3, 0.4, -0.2, -1.8, 0.1, 2.0, 0.5])
    T = panda.fk(q_t)
    p, z = T[:3, 3], T[:3, 2]
    elbow = panda.fk(q_t, "link4")[:3, 3]
    cons = [
        PositionBox(p - 0.02, p + 0.02),
        PositionBall(p + np.array([0.0, 0.0, 0.03]), 0.04),
        Orientation(T[:3, :3], np.radians(10)),
        AxisCone([0, 0, 1], z, np.radians(5)),
        Gaze([0, 0, 1], p + 0.5 * z, max_angle=np.radians(3)),
        KeepOut(elbow + np.array([0.0, 0.0, 0.25]), 0.12, points=[("link4", (0, 0, 0)),
                                                        ("link5", (0, 0, 0))]),
        HalfSpace([0, 0, -1], -0.05, points=[(None, (0, 0, 0)), ("link4", (0, 0, 0))]),
        Expression(lambda q: q[0] - q[2], 0.3, 1.0),
    ]
    prob = NLPProblem(panda, cons, codegen=False)
    n_ok = 0
    for q0 in np.clip(q_t + 0.15 * rng.normal(size=(4, 7)), *panda.sampling_bounds()):
        q, st = prob.solve(q0)
        if st["violation"] > 1e-7:  # a local failure: possible, and then reported
            assert max(c.violation(panda, q) for c in cons) > 1e-7
            continue
        n_ok += 1
        Tq = panda.fk(q)
        x, zq = Tq[:3, 3], Tq[:3, 2]
        assert np.all(x >= p - 0.02 - 1e-7) and np.all(x <= p + 0.02 + 1e-7)
        assert np.linalg.norm(x - p - [0, 0, 0.03]) <= 0.04 + 1e-7
        assert angle_between(Tq[:3, :3], T[:3, :3]) <= np.radians(10) + 1e-7
        assert np.arccos(np.clip(zq @ z, -1, 1)) <= np.radians(5) + 1e-6
        v = p + 0.5 * z - x
        assert np.arccos(np.clip(zq @ v / np.linalg.norm(v), -1, 1)) <= np.radians(3) + 1e-6
        for f in ("link4", "link5"):
            assert np.linalg.norm(panda.fk(q, f)[:3, 3] - elbow - [0, 0, 0.25]) >= 0.12 - 1e-7
        assert x[2] >= 0.05 - 1e-7 and panda.fk(q, "link4")[2, 3] >= 0.05 - 1e-7
        assert 0.3 - 1e-7 <= q[0] - q[2] <= 1.0 + 1e-7
        assert panda.within_limits(q)
    assert n_ok >= 3


def test_infeasible_set_is_not_reported_as_met(panda):
    cons = [PositionBall([3.0, 0.0, 0.5], 0.1)]  # 3 m away: out of reach
    for solver in ("sqpmethod", "ipopt"):
        prob = NLPProblem(panda, cons, plugin=solver, codegen=False)
        q, st = prob.solve(np.array([0, 0, 0, -1.5, 0, 1.5, 0.0]))
        assert st["violation"] > 1.5  # metres outside the ball, from FK
        assert prob.check(q) == pytest.approx(
            np.linalg.norm(panda.fk(q)[:3, 3] - [3.0, 0.0, 0.5]) - 0.1)


def test_ur5_pose_equality_lands_on_a_closed_form_solution(rng):
    ur5 = optik.robots.load("ur5")
    prob = NLPProblem(ur5, [PoseEquality(np.eye(4))], codegen=False)
    hits = 0
    for q_t in ur5.random_configurations(4, rng=rng):
        T = ur5.fk(q_t)
        q, st = prob.solve(q_t + 0.3 * rng.normal(size=6), constraints=[PoseEquality(T)])
        if st["violation"] > 1e-8:
            continue
        closed = [r.q for r in optik.solve_all(ur5, T, method="analytic")]
        assert min(distance(ur5, q, c) for c in closed) < 1e-6
        hits += 1
    assert hits >= 3


def test_compiled_program_matches_the_virtual_machine():
    ur5 = optik.robots.load("ur5")
    q_t = np.array([0.3, -1.0, 1.2, 0.1, 0.5, 0.2])
    cons = [PositionBox(ur5.fk(q_t)[:3, 3] - 0.01, ur5.fk(q_t)[:3, 3] + 0.01)]
    a = NLPProblem(ur5, cons, codegen=True)
    b = NLPProblem(ur5, cons, codegen=False)
    assert b.evaluation == "casadi"
    if optik.build.compiler() is not None:
        assert a.evaluation == "c"
    q0 = q_t + 0.2
    qa, sa = a.solve(q0)
    qb, _ = b.solve(q0)
    assert sa["violation"] < 1e-9 and np.allclose(qa, qb, atol=1e-9)


def test_options_and_structure_are_checked(panda):
    T = panda.fk(np.zeros(7))
    with pytest.raises(optik.SolverNotFoundError, match="sqpmethod"):
        NLPProblem(panda, target=T, plugin="snopt")
    with pytest.raises(optik.InvalidOptionError, match="qrqp"):
        NLPProblem(panda, target=T, plugin_options={"qpsol": "nope"})
    with pytest.raises(optik.InvalidInputError):
        NLPProblem(panda, ["not a constraint"])
    with pytest.raises(optik.InvalidInputError):
        NLPProblem(panda, target=np.zeros(5))
    prob = NLPProblem(panda, [PositionBall([0.3, 0, 0.5], 0.1)], codegen=False)
    with pytest.raises(optik.InvalidInputError, match="structure"):
        prob.solve(np.zeros(7), constraints=[PositionBox([0] * 3, [1] * 3)])
    with pytest.raises(optik.InvalidInputError, match="target"):
        prob.solve(np.zeros(7), target=T)
    with pytest.raises(optik.ShapeError):
        prob.solve(np.zeros(6))
    # a new value of the same structure is used
    q, _ = prob.solve(np.array([0, 0, 0, -1.5, 0, 1.5, 0.0]),
                      constraints=[PositionBall([0.4, 0.1, 0.4], 0.05)])
    assert np.linalg.norm(panda.fk(q)[:3, 3] - [0.4, 0.1, 0.4]) <= 0.05 + 1e-7
    assert prob.builds == 1



def test_soft_task_values_and_penalty_are_parameters():
    from optik.tasks import JointTask, PostureTask

    panda = optik.robots.load("panda")
    q = np.array([0.1, 0.3, -0.2, -1.8, 0.1, 1.7, 0.4])
    p = panda.fk(q)[:3, 3]
    qa, qb = q + 0.3, q - 0.3
    prob = NLPProblem(panda, target=p, tasks=[PostureTask(qa, weight=3.0)])
    xa, _ = prob.solve(q)
    xb, _ = prob.solve(q, tasks=[PostureTask(qb, weight=3.0)])
    assert prob.builds == 1
    for x in (xa, xb):  # the hard target holds, by FK
        assert np.linalg.norm(panda.fk(x)[:3, 3] - p) <= 1e-6
    assert np.linalg.norm(xa - qa) < np.linalg.norm(xb - qa)
    assert np.linalg.norm(xb - qb) < np.linalg.norm(xa - qb)
    with pytest.raises(optik.InvalidInputError, match="structure"):
        prob.update(tasks=[JointTask(0, 0.2)])
    _, s2 = prob.solve(q, tasks=[PostureTask(qb, weight=3.0)], penalty=1e4)
    assert s2["violation"] <= 1e-9 and prob.builds == 1
    with pytest.raises(optik.InvalidInputError, match=">= 0"):
        NLPProblem(panda, target=p, centering=-1.0)


def test_default_qp_plugin_is_quiet(capfd):
    from optik.solvers.nlp_problem import DEFAULT_QPSOL

    panda = optik.robots.load("panda")
    q = np.array([0.1, 0.3, -0.2, -1.8, 0.1, 1.7, 0.4])
    c = panda.fk(q)[:3, 3] + np.array([0.03, 0.0, 0.0])
    prob = NLPProblem(panda, [PositionBall(c, 0.02)], target=None,
                      W=np.full(7, 2.0))  # a structure of its own: built here
    _, st = prob.solve(q)
    assert prob.options["qpsol"] == DEFAULT_QPSOL and st["violation"] <= 1e-9
    out = capfd.readouterr()
    assert "qpOASES" not in out.out and "qpOASES" not in out.err


def test_old_names_of_the_plugin_are_deprecated_aliases(panda):
    """Issue 18: the NLP plugin is ``plugin`` (``solver`` also named the QP backend)."""
    from optik.solvers import nlp_problem

    T = panda.fk(np.zeros(7))
    with pytest.warns(DeprecationWarning, match="solver= is deprecated; use plugin="):
        prob = NLPProblem(panda, target=T, solver="ipopt", codegen=False)
    assert prob.plugin == "ipopt"
    with pytest.warns(DeprecationWarning, match="plugin"):
        assert prob.solver == "ipopt"
    with pytest.warns(DeprecationWarning, match="evaluation"):
        assert prob.backend == prob.evaluation == "casadi"
    with pytest.warns(DeprecationWarning, match="NLP_PLUGINS"):
        assert nlp_problem.NLP_SOLVERS == nlp_problem.NLP_PLUGINS
    with pytest.warns(DeprecationWarning, match="default_plugin_options"):
        assert nlp_problem.default_solver_options("ipopt") == \
            nlp_problem.default_plugin_options("ipopt")
    with pytest.raises(optik.InvalidOptionError, match="not both"):
        NLPProblem(panda, target=T, solver="ipopt", plugin="ipopt")


@pytest.mark.skipif(optik.build.compiler() is None or optik.build.backend() == "casadi",
                    reason="needs a C compiler")
def test_the_vm_solves_while_the_library_compiles(panda):
    """Issue 17, item 11: the constructor compiled the program first (seconds to minutes)."""
    T = panda.fk(np.full(7, 0.2) - [0, 0, 0, 2.0, 0, -1.5, 0])
    cons = [KeepOut([0.6, 0.0, 0.8], 0.1, points=[("link4", (0, 0, 0.0123))])]
    prob = NLPProblem(panda, cons, target=T)
    q0 = np.full(7, 0.15) - [0, 0, 0, 2.0, 0, -1.5, 0]
    first = prob.evaluation
    qa, sa = prob.solve(q0)
    assert prob.wait_compiled(300) and prob.evaluation == "c" and not prob.compile_note
    qb, sb = prob.solve(q0)
    assert first in ("casadi", "c")
    assert np.array_equal(qa, qb) and sa["iter_count"] == sb["iter_count"]  # the same path
    assert NLPProblem(panda, cons, target=T, codegen=False).compile_note.startswith(
        "not compiled")


@pytest.mark.skipif(optik.build.compiler() is None or optik.build.backend() == "casadi",
                    reason="needs a C compiler")
def test_a_library_in_the_disk_cache_is_loaded_at_once(panda, tmp_path, monkeypatch):
    """The library of a structure built before is loaded by the constructor: every solve runs
    compiled (two seeded calls the same from the first); a note whose library is gone (the
    cache cleared) compiles in the background as before."""
    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    T = panda.fk(np.array([0.1, 0.3, -0.2, -1.8, 0.1, 1.7, 0.4]))
    first = NLPProblem(panda, target=T, plugin="sqp")
    assert first.evaluation == "casadi" and not first._built_before()  # nothing built yet
    assert first.wait_compiled(300) and first._built_before()
    again = NLPProblem(panda, target=T, plugin="sqp")
    assert again.evaluation == "c" and again._marker == first._marker
    q0 = np.array([0.4, 0.1, 0.0, -1.5, 0.3, 1.2, 0.0])
    (qa, sa), (qb, sb) = again.solve(q0), first.solve(q0)
    assert np.array_equal(qa, qb) and sa["iter_count"] == sb["iter_count"]
    # a caller with a time budget (method "nlp" with a timeout): in the background as ever
    assert NLPProblem(panda, target=T, plugin="sqp", load_cached=False).evaluation == "casadi"
    first._marker.write_text(str(tmp_path / "gone.so"), encoding="utf-8")
    stale = NLPProblem(panda, target=T, plugin="sqp")
    assert stale.evaluation == "casadi"
    assert stale.wait_compiled(300) and stale.evaluation == "c"


def test_a_program_too_large_to_compile_quickly_stays_on_the_vm(panda, monkeypatch):
    from optik.solvers import nlp_problem

    monkeypatch.setattr(nlp_problem, "_COMPILE_MAX", 10)
    prob = NLPProblem(panda, target=panda.fk(np.zeros(7)))
    assert prob.wait_compiled(0) is False and prob.evaluation == "casadi"
    assert "instructions" in prob.compile_note or "not compiled" in prob.compile_note


@pytest.mark.parametrize("options", [{"foo": 1}, {"max_iter": "x"}, {"max_iter": {1, 2}},
                                     {"qpsol_options": {"bogus": 1}}])
def test_plugin_options_are_checked_by_the_program_too(panda, options):
    """Issue 17, item 17, for code that builds NLPProblem directly."""
    with pytest.raises(optik.InvalidOptionError, match="plugin_options"):
        NLPProblem(panda, target=panda.fk(np.zeros(7)), plugin_options=options, codegen=False)


def test_weights_that_overflow_the_objective_are_refused(panda):
    """Issue 17, item 18: W=1e300 gave NaN and a NonFiniteError about a q0 nobody passed."""
    with pytest.raises(optik.InvalidInputError, match="W must hold weights"):
        NLPProblem(panda, target=panda.fk(np.zeros(7)), W=[1e300] * 7, codegen=False)
    NLPProblem(panda, target=panda.fk(np.zeros(7)), W=[1e100] * 7, codegen=False)


def test_a_relaxed_solve_widens_the_joint_bounds_only_by_the_fraction(panda):
    # a target just beyond joint 4's upper limit: within the limits the program cannot
    # reach it; with the bounds widened by 0.1 of each range it does, and the answer lies
    # outside the limits by less than that widening (the bounds are honoured)
    q = np.array([0.2, 0.3, -0.1, panda.upper[3] + 0.1, 0.2, 1.8, 0.3])
    T = panda.fk(q)
    prob = NLPProblem(panda, target=T, codegen=False)
    q0 = np.clip(q, panda.lower, panda.upper)
    qa, sa = prob.solve(q0)
    assert sa["slack"] > 1e-6 and panda.within_limits(qa)
    qb, sb = prob.solve(q0, relax=0.1)
    span = panda.upper - panda.lower
    assert sb["slack"] <= 1e-9 and sb["violation"] <= 1e-6 and not panda.within_limits(qb)
    assert np.all(qb >= panda.lower - 0.1 * span - 1e-9)
    assert np.all(qb <= panda.upper + 0.1 * span + 1e-9)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(optik.InvalidInputError, match="relax"):
            prob.solve(q0, relax=bad)
    with pytest.raises(optik.InvalidOptionError, match="relax_limits"):
        optik.solve(panda, T, method="nlp", relax_limits=-1.0)
