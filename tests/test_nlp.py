"""The nlp method: hard constraints, one program per structure, honest statuses.

Every success is re-checked here from FK, outside the solver.
"""

import time

import casadi as ca
import numpy as np
import pytest

import optik
from optik import robots
from optik.constraints import AxisCone, KeepOut, PositionBall, PositionBox
from optik.solvers import nlp, nlp_problem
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


def _programs_per_structure(robot):
    """Programs the default builds per structure: the compiled loop and its rescue's
    ``sqpmethod`` program (which runs alone until the loop is compiled), or ``sqpmethod``."""
    return 2 if optik.build.compiler() is not None and robot.compiles else 1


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
    per = _programs_per_structure(fresh)
    first = len(built)  # (the rescue's program: not built when none ran, see below)
    assert 1 <= first <= per
    optik.solve(fresh, fresh.fk(Q[0]), method="nlp", q0=Q[0], plugin="ipopt")
    assert len(built) == first + 1  # another solver is another program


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
        optik.solve(panda, T, method="nlp", plugin="snopt")
    with pytest.raises(optik.InvalidOptionError, match="constraints"):
        optik.solve(panda, T, method="nlp", constraints=["box"])
    with pytest.raises(optik.InvalidInputError, match="target or constraints"):
        optik.solve(panda, None, method="nlp")


def test_soft_posture_task_pulls_the_redundancy(panda):
    from optik.tasks import PostureTask

    rng = np.random.default_rng(3)
    q, q0 = panda.random_configurations(2, rng=rng)
    p = panda.fk(q)[:3, 3]  # a position target: 4 redundant dof
    q_p = np.clip(q + 0.4, panda.lower, panda.upper)
    plain = optik.solve(panda, p, method="nlp", q0=q0, restarts=5)
    pulled = optik.solve(panda, p, method="nlp", q0=q0, restarts=5,
                         tasks=[PostureTask(q_p, weight=10.0)])
    assert plain.success and pulled.success
    for r in (plain, pulled):  # the hard target still holds, by FK
        assert np.linalg.norm(panda.fk(r.q)[:3, 3] - p) <= 1e-6
    assert np.linalg.norm(pulled.q - q_p) < np.linalg.norm(plain.q - q_p) - 0.1


def test_centering_term(panda):
    rng = np.random.default_rng(4)
    q, q0 = panda.random_configurations(2, rng=rng)
    p = panda.fk(q)[:3, 3]
    mid, span = 0.5 * (panda.lower + panda.upper), panda.upper - panda.lower

    def off_centre(x):
        return float(np.sum(((x - mid) / span) ** 2))

    plain = optik.solve(panda, p, method="nlp", q0=q0, restarts=5)
    centred = optik.solve(panda, p, method="nlp", q0=q0, restarts=5, centering=100.0)
    assert plain.success and centred.success
    assert np.linalg.norm(panda.fk(centred.q)[:3, 3] - p) <= 1e-6
    assert off_centre(centred.q) < off_centre(plain.q)


def test_manipulability_term():
    arm = robots.load("rexarm4")  # small: the Hessian of det(J^T J) stays cheap to build
    q = np.array([0.3, 0.5, 0.8, 0.6])  # inside the limits: a 1-dof family of solutions
    p = arm.fk(q)[:3, 3]

    def manip(x):
        J = arm.jacobian(x)
        return float(np.linalg.det(J.T @ J))

    plain = optik.solve(arm, p, method="nlp", q0=q + 0.1, restarts=5)
    dext = optik.solve(arm, p, method="nlp", q0=q + 0.1, manipulability=1e3, restarts=5)
    assert plain.success and dext.success
    assert np.linalg.norm(arm.fk(dext.q)[:3, 3] - p) <= 1e-6
    assert manip(dext.q) > 1.05 * manip(plain.q)


def test_tasks_are_part_of_the_structure(monkeypatch):
    from optik.tasks import PostureTask

    built = []
    orig = nlp.NLPProblem.__init__

    def counting(self, *a, **k):
        built.append(1)
        orig(self, *a, **k)

    monkeypatch.setattr(nlp.NLPProblem, "__init__", counting)
    fresh = robots.load("panda")
    Q = fresh.random_configurations(3, rng=np.random.default_rng(8))
    for q in Q:  # new task targets: the same program
        optik.solve(fresh, fresh.fk(q)[:3, 3], method="nlp", q0=q,
                    tasks=[PostureTask(q + 0.1, weight=1.0)])
    # one structure's programs: the loop's, and the rescue's where it ran (alone until the
    # loop is compiled, or for a failed run; none when the loop's library is in the disk
    # cache and every run succeeds)
    per = _programs_per_structure(fresh)
    first = len(built)
    assert 1 <= first <= per
    optik.solve(fresh, fresh.fk(Q[0])[:3, 3], method="nlp", q0=Q[0], centering=1.0,
                tasks=[PostureTask(Q[0], weight=1.0)])
    assert 1 <= len(built) - first <= per  # another structure: its own
    with pytest.raises(optik.InvalidOptionError, match="tasks"):
        optik.solve(fresh, fresh.fk(Q[0]), method="nlp", tasks=["posture"])


def test_status_mapping_stats_and_timeout(panda):
    S = optik.Status
    assert nlp._status({"return_status": "Maximum_Iterations_Exceeded"}) == S.MAX_ITERATIONS
    assert nlp._status({"return_status": "Infeasible_Problem_Detected"}) == S.STALLED
    assert nlp._status({"return_status": "Maximum_CpuTime_Exceeded"}) == S.TIMEOUT
    assert nlp._status({"return_status": "Invalid_Number_Detected"}) == S.DIVERGED
    far = [PositionBox([3.0, 3.0, 3.0], [3.1, 3.1, 3.1])]
    res = optik.solve(panda, None, method="nlp", constraints=far, restarts=50, timeout=1e-9)
    assert not res.success and res.status == S.TIMEOUT and res.starts == 1
    q = np.array([0.1, 0.2, 0.0, -1.5, 0.0, 1.6, 0.3])
    ok = optik.solve(panda, panda.fk(q), method="nlp", q0=q + 0.05)
    assert ok.success and ok.info["stats"]["iter_count"] == ok.iterations > 0
    assert ok.info["stats"]["return_status"] == ok.info["return_status"]
    assert "iterations" not in ok.info["stats"]


def test_shared_program_is_thread_safe(panda):
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(21)
    Q = panda.random_configurations(16, rng=rng)
    starts = np.clip(Q + 0.05, panda.lower, panda.upper)

    def one(i):
        T = panda.fk(Q[i])
        box = PositionBox(T[:3, 3] - 0.03, T[:3, 3] + 0.03)
        return optik.solve(panda, T, method="nlp", q0=starts[i], constraints=[box])

    sequential = [one(i) for i in range(len(Q))]
    with ThreadPoolExecutor(4) as ex:
        threaded = list(ex.map(one, range(len(Q))))
    assert sum(r.success for r in sequential) >= len(Q) // 2
    for i, (a, b) in enumerate(zip(sequential, threaded, strict=True)):
        # the same answer as alone (a shared, unguarded nlpsol mixes up runs)
        assert a.success == b.success and np.allclose(a.q, b.q, atol=1e-9), i
        if b.success:  # and it reaches its own target (by FK)
            assert np.linalg.norm(panda.fk(b.q)[:3, 3] - panda.fk(Q[i])[:3, 3]) <= 1e-6


# ---------------------------------------------------------------------------- issue 17
_LINKS = ("link3", "link4", "link5", "link6", "link7")
_Q = np.array([0.1, 0.2, 0.0, -1.5, 0.0, 1.6, 0.3])


def test_the_budget_holds_while_the_program_builds(tmp_path, monkeypatch):
    """Item 11: 10 KeepOut x 3 points, timeout=0.5: ~40 s of C generation and compile first."""
    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))  # nothing compiled yet
    arm = robots.load("panda")
    for f in (*_LINKS, None):
        arm.fk(_Q, f)  # the kinematics the FK check uses, built before the clock starts
    rng = np.random.default_rng(0)
    cons = [KeepOut(rng.uniform(-1, 1, 3) + np.array([0.0, 0.0, 2.5]), 0.1,
                    points=[(_LINKS[j], (0.0, 0.0, 0.01 * j)) for j in range(3)])
            for _ in range(10)]
    t = time.perf_counter()
    res = optik.solve(arm, arm.fk(_Q), method="nlp", q0=_Q + 0.05, constraints=cons,
                      timeout=1.0, restarts=20)
    assert time.perf_counter() - t < 5.0  # generous; it was ~40x the budget
    assert res.success or res.status == optik.Status.TIMEOUT
    assert res.info["evaluation"] == "casadi"  # the library compiles in the background
    assert np.isfinite(res.q).all()


def test_a_plugin_solve_stops_at_the_deadline(panda):
    """A solve is cut at the plugin's next iteration, not at its max_iter."""
    far = [PositionBox([3.0, 3.0, 3.0], [3.1, 3.1, 3.1])]
    prob = nlp_problem.NLPProblem(panda, far, codegen=False, stoppable=True,
                                  plugin_options={"max_iter": 10**6})
    _, st = prob.solve(_Q, deadline=time.perf_counter() - 1.0)
    assert st["return_status"] == "User_Requested_Stop" and st["iter_count"] <= 1
    assert nlp._status(st) == optik.Status.TIMEOUT
    _, st = prob.solve(_Q)  # no deadline: the plugin's own stop
    assert st["return_status"] != "User_Requested_Stop"


def test_hundreds_of_spheres_are_one_cheap_row(panda):
    """Item 11: 150 KeepOut spheres took 411 s to build, then 54 s per solve."""
    rng = np.random.default_rng(1)
    pts = [(f, (0.0, 0.0, 0.0)) for f in _LINKS[:3]]
    X = np.array([panda.fk(_Q, f)[:3, 3] for f, _ in pts])
    C = rng.uniform(-1, 1, (400, 3)) * [1.0, 1.0, 0.6] + [0.0, 0.0, 0.6]
    C = C[np.min(np.linalg.norm(C[:, None] - X[None], axis=-1), axis=1) > 0.25][:150]
    assert len(C) == 150
    keep = KeepOut(C, 0.1, points=pts, influence=0.05)
    t = time.perf_counter()
    res = optik.solve(panda, panda.fk(_Q), method="nlp", q0=_Q + 0.1, constraints=[keep],
                      timeout=10.0, restarts=5)
    assert time.perf_counter() - t < 20.0
    assert res.success and res.info["constraint_violation"] == 0.0
    assert keep.violation(panda, res.q) == 0.0
    Xs = np.array([panda.fk(res.q, f)[:3, 3] for f, _ in pts])
    assert np.min(np.linalg.norm(C[:, None] - Xs[None], axis=-1)) >= 0.1 - 1e-9
    # the exact rows of the same 150 spheres, one KeepOut each: the program builds quickly
    t = time.perf_counter()
    prob = nlp_problem.NLPProblem(panda, [KeepOut(c, 0.1, points=pts) for c in C],
                                  target=panda.fk(_Q), codegen=False)
    assert time.perf_counter() - t < 20.0 and prob.n_g == 6 + 450


@pytest.mark.parametrize("options, named", [
    ({"foo": 1}, "plugin_options['foo']"),
    ({"max_iter": "x"}, "plugin_options['max_iter']"),
    ({"max_iter": {1, 2}}, "plugin_options['max_iter']"),
    ({"print_time": 1}, "plugin_options['print_time']"),
    ({"tol_pr": float("nan")}, "plugin_options['tol_pr']"),
    ({"qpsol_options": {"bogus": 1}}, "plugin_options['qpsol_options']['bogus']"),
    ({1: 2}, "plugin_options[1]"),
])
def test_bad_plugin_options_are_named(panda, options, named):
    """Item 17: CasADi's multi-line assertion text or a TypeError; now the option, named."""
    with pytest.raises(optik.InvalidOptionError) as info:
        optik.solve(panda, panda.fk(_Q), method="nlp", plugin_options=options)
    assert info.value.option == named and named in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("options, named", [
    ({"ipopt": {"bogus_opt": 3}}, "plugin_options['ipopt']['bogus_opt']"),
    ({"ipopt": {"max_iter": "x"}}, "plugin_options['ipopt']['max_iter']"),
    ({"ipopt": {"tol": {1}}}, "plugin_options['ipopt']['tol']"),
])
def test_bad_ipopt_options_are_named(panda, options, named, capfd):
    with pytest.raises(optik.InvalidOptionError) as info:
        optik.solve(panda, panda.fk(_Q), method="nlp", plugin="ipopt", plugin_options=options)
    assert info.value.option == named and "\n" not in str(info.value)
    assert "IPOPT" not in capfd.readouterr().out  # IPOPT's own text stays quiet


@pytest.mark.parametrize("make", [
    lambda: KeepOut([0.5, 0.0, 0.5], 1e200, points=[("link4", (0, 0, 0))]),
    lambda: PositionBox([-1e308] * 3, [1e308] * 3),
    lambda: PositionBall([1e200, 0, 0], 0.1),
    lambda: optik.constraints.Expression(lambda q: ca.SX(0, 1), -1.0, 1.0),
])
def test_overflowing_constraints_are_optik_errors(panda, make):
    """Item 18: raw OverflowError, a NonFiniteError about q0, raw ValueError."""
    with pytest.raises(optik.OptikError):
        optik.solve(panda, panda.fk(_Q), method="nlp", constraints=[make()])


@pytest.mark.parametrize("W", [[1e300] * 7, np.diag([1e300] * 7)])
def test_an_overflowing_objective_weight_is_an_optik_error(panda, W):
    with pytest.raises(optik.InvalidInputError, match="W"):
        optik.solve(panda, panda.fk(_Q), method="nlp", W=W)


def _reached_by_fk(robot, q, T):
    Tq = robot.fk(q)
    return (np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
            and angle_between(Tq[:3, :3], T[:3, :3]) <= 1e-5 and robot.within_limits(q))


@pytest.mark.parametrize("plugin", ["sqpmethod", "sqp"])
def test_one_solve_per_target_from_a_good_start(panda, plugin):
    # a feasible pose target from a start near one of its solutions, or at it: one nlpsol
    # call (no continuation, no elastic restart), the count in info; at the solution itself
    # the solver stops well before its limit (without the slacks' curvature qrqp's first
    # step walked away from it and sqpmethod ran into max_iter)
    rng = np.random.default_rng(5)
    Q = panda.random_configurations(12, rng=rng)
    for k, q in enumerate(Q):
        T = panda.fk(q)
        q0 = q if k < 3 else np.clip(q + rng.normal(0.0, 0.1, 7), panda.lower, panda.upper)
        res = optik.solve(panda, T, method="nlp", q0=q0, plugin=plugin)
        assert res.success and _reached_by_fk(panda, res.q, T), (k, res.message)
        assert res.info["solves"] == 1 and res.info["run_solves"] == 1, k
        assert "elastic_restart" not in res.info, k
        assert res.iterations < 50, (k, res.iterations)


def _seeded_pose(k):
    """The k-th seeded (target configuration, start) pair of the rescue tests."""
    rng = np.random.default_rng(3)
    for _ in range(k + 1):
        q, q0 = robots.load("panda").random_configurations(2, rng=rng)
    return q, q0


@pytest.mark.parametrize("plugin", ["sqpmethod", "sqp"])
def test_the_relaxed_continuation_gets_out_of_the_limits(panda, plugin):
    # a seeded pose target whose one start stops with a slack left, where the continuation
    # within the limits stays; through the relaxed limits, then finished within them, it
    # reaches the target (FK and the limits checked here)
    q, q0 = _seeded_pose(12)
    T = panda.fk(q)
    res = optik.solve(panda, T, method="nlp", q0=q0, plugin=plugin, elastic_restarts=0)
    assert res.success and _reached_by_fk(panda, res.q, T), res.message
    assert res.info["solves"] == 4  # the start, x10 and x100 relaxed, within the limits
    hard = optik.solve(panda, T, method="nlp", q0=q0, plugin=plugin, elastic_restarts=0,
                       relax_limits=0)
    assert not hard.success and not _reached_by_fk(panda, hard.q, T)
    assert hard.info["solves"] == 3


@pytest.mark.parametrize("plugin", ["sqpmethod", "sqp"])
def test_the_elastic_restart_rescues_a_start_the_continuation_left(panda, plugin):
    # a seeded pose target whose one start and its continuation end with a slack left:
    # restarted from the start with the first penalty x10 (relaxed, then within the
    # limits), the run reaches the target (FK-checked here); without the restart it fails
    q, q0 = _seeded_pose(38)
    T = panda.fk(q)
    res = optik.solve(panda, T, method="nlp", q0=q0, plugin=plugin)
    assert res.success and _reached_by_fk(panda, res.q, T), res.message
    assert res.info["elastic_restart"] and res.info["solves"] == 6
    no = optik.solve(panda, T, method="nlp", q0=q0, plugin=plugin, elastic_restarts=0)
    assert not no.success and not _reached_by_fk(panda, no.q, T)
    assert no.info["solves"] == 4 and "elastic_restart" not in no.info


_HAS_CC = optik.build.compiler() is not None


@pytest.mark.skipif(not _HAS_CC, reason="the default is the compiled loop where C compiles")
def test_the_default_is_the_compiled_loop_and_its_answer(panda):
    # a feasible target from a good start: the loop's own answer, bit for bit, one call
    rng = np.random.default_rng(9)
    q, = panda.random_configurations(1, rng=rng)
    T = panda.fk(q)
    q0 = np.clip(q + 0.1, panda.lower, panda.upper)
    optik.solve(panda, T, method="nlp", q0=q0)
    nlp.wait_compiled()  # the C loop (until then sqpmethod runs the program on the VM)
    res = optik.solve(panda, T, method="nlp", q0=q0)
    own = optik.solve(panda, T, method="nlp", q0=q0, plugin="sqp")
    assert res.success and _reached_by_fk(panda, res.q, T)
    assert res.info["plugin"] == "sqp" and res.info["evaluation"] == "c"
    assert res.info["rescue"] is False and res.info["solves"] == 1
    assert np.array_equal(res.q, own.q) and "rescue" not in own.info
    # sqpmethod's options keep sqpmethod (as before the loop was the default), no rescue
    qp = optik.solve(panda, T, method="nlp", q0=q0, plugin_options={"qpsol": "qpoases"})
    assert qp.success and qp.info["plugin"] == "sqpmethod" and "rescue" not in qp.info
    for bad, kw in (("rescue", {"rescue": True, "plugin": "sqpmethod"}),
                    ("rescue", {"rescue": True, "plugin": "ipopt"}),
                    ("rescue", {"rescue": "yes"})):
        with pytest.raises(optik.InvalidOptionError, match=bad) as exc:
            optik.solve(panda, T, method="nlp", q0=q0, **kw)
        assert exc.value.option == bad


@pytest.mark.skipif(not _HAS_CC, reason="the default is the compiled loop where C compiles")
def test_the_rescue_solves_a_target_the_compiled_loop_fails(panda):
    # a seeded pose target the loop's whole schedule fails from its start: sqpmethod +
    # qrqp from the same start reaches it (FK and limits checked here), reported as such
    q, q0 = _seeded_pose(21)
    T = panda.fk(q)
    optik.solve(panda, T, method="nlp", q0=q0)
    nlp.wait_compiled()
    alone = optik.solve(panda, T, method="nlp", q0=q0, plugin="sqp")
    assert not alone.success and not _reached_by_fk(panda, alone.q, T)
    assert alone.info["evaluation"] == "c"
    res = optik.solve(panda, T, method="nlp", q0=q0)
    assert res.success and _reached_by_fk(panda, res.q, T), res.message
    assert res.info["rescue"] is True and res.info["plugin"] == "sqpmethod"
    assert res.info["solves"] > alone.info["solves"]  # the loop's calls and the rescue's
    ref = optik.solve(panda, T, method="nlp", q0=q0, plugin="sqpmethod")
    assert np.array_equal(res.q, ref.q)  # the rescue is sqpmethod's run from the start
    opted = optik.solve(panda, T, method="nlp", q0=q0, plugin="sqp", rescue=True)
    assert opted.success and np.array_equal(opted.q, res.q)
    off = optik.solve(panda, T, method="nlp", q0=q0, rescue=False)
    assert not off.success and "rescue" not in off.info and np.array_equal(off.q, alone.q)
    # an infeasible set: the loop's verdict stays (a failed rescue's answer is not kept),
    # the rescue's calls counted
    far = [PositionBox([3.0, 3.0, 3.0], [3.1, 3.1, 3.1])]
    optik.solve(panda, None, method="nlp", constraints=far)
    nlp.wait_compiled()
    bad = optik.solve(panda, None, method="nlp", constraints=far)
    own = optik.solve(panda, None, method="nlp", constraints=far, plugin="sqp")
    assert not bad.success and bad.info["rescue"] is False and bad.status == own.status
    assert np.array_equal(bad.q, own.q) and bad.info["solves"] == own.info["solves"] + 6
    # the budget: a rescue is not begun once it is spent
    cut = optik.solve(panda, T, method="nlp", q0=q0, timeout=1e-4)
    assert not cut.success and not cut.info.get("rescue")


def test_solve_counts_and_phases_are_reported(panda):
    rng = np.random.default_rng(8)
    q, = panda.random_configurations(1, rng=rng)
    T = panda.fk(q)
    far = [PositionBox([3.0, 3.0, 3.0], [3.1, 3.1, 3.1])]  # unreachable: every start fails
    t = time.perf_counter()
    res = optik.solve(panda, None, method="nlp", constraints=far, restarts=2,
                      plugin="sqpmethod")  # the schedule's counts (the rescue's: below)
    wall = time.perf_counter() - t
    assert not res.success and res.starts == 3
    # with restarts a start is not continued at once: three starts of one solve each, then
    # each of them continued (x10 from where it stopped, x100 through the relaxed limits,
    # finished within them: 3 solves) and restarted from its start (relaxed, finished: 2),
    # which fails too
    assert res.info["solves"] == 3 + 3 * 5 and res.info["run_solves"] == 1
    assert "continued" not in res.info
    # one start: at once the start, x10 and x100 relaxed, finished, the restart (2)
    alone = optik.solve(panda, None, method="nlp", constraints=far, plugin="sqpmethod")
    assert alone.info["solves"] == alone.info["run_solves"] == 6
    few = optik.solve(panda, None, method="nlp", constraints=far, elastic_restarts=0,
                      relax_limits=0, plugin="sqpmethod")
    assert few.info["solves"] == 3
    ph = res.info["phases"]
    assert set(ph) == set(nlp.PHASES) and all(v >= 0.0 for v in ph.values())
    assert ph["solve"] > 0.0 and sum(ph.values()) <= wall + 1e-3  # CPU within the wall time
    one = optik.solve(panda, T, method="nlp", q0=q, penalty_updates=0)
    assert one.info["solves"] == 1 and _reached_by_fk(panda, one.q, T)
    # NLPProblem.solve reports its own phases; check=False leaves the re-check out
    prob = nlp.problem_for(panda, "pose", None, [])
    _, st = prob.solve(q, target=T, check=False)
    assert "violation" not in st and set(st["phases"]) == {"values", "solve", "check"}
    _, st = prob.solve(q, target=T)
    assert st["violation"] <= 1e-6 and st["within_limits"]


def test_the_slacks_curvature_keeps_a_start_at_the_solution_there(panda):
    # from the exact solution the program's answer is that solution, at every penalty of
    # the continuation (the slack block of each QP is scaled with the penalty)
    q = np.array([0.3, -0.4, 0.2, -1.9, 0.1, 1.6, 0.5])
    T = panda.fk(q)
    prob = nlp.problem_for(panda, "pose", None, [])
    for pen in (100.0, 1e3, 1e4, 1e6):
        qs, st = prob.solve(q, target=T, penalty=pen)
        assert _reached_by_fk(panda, qs, T) and st["slack"] <= 1e-9, pen
        assert st["iter_count"] < 50 and np.max(np.abs(qs - q)) <= 1e-6, pen


def test_the_deferred_continuation_rescues_the_best_failed_start(panda):
    # seeded pose targets whose two starts both stop with a slack left: the best of them,
    # continued after the starts (penalty x10), reaches the target; checked by FK here
    rng = np.random.default_rng(3)
    rescued = 0
    for i in range(57):
        q, q0 = panda.random_configurations(2, rng=rng)
        if i not in (5, 56):
            continue
        T = panda.fk(q)
        res = optik.solve(panda, T, method="nlp", q0=q0, restarts=1)
        assert res.success and _reached_by_fk(panda, res.q, T), i
        assert res.info.get("continued") and res.starts == 2, i
        assert res.info["solves"] == 3 and res.info["run_solves"] == 1, i
        rescued += 1
    assert rescued == 2


def test_restarts_are_the_nearest_of_their_candidates(panda):
    # each restart is the draw nearest the target among _CANDIDATES draws of the same seeded
    # stream (by FK: metres + _ANGLE_WEIGHT m per radian); the first start is q0 itself
    from optik.solvers.multistart import Starts
    from optik.spatial import pose_distance

    rng = np.random.default_rng(4)
    q, q0 = panda.random_configurations(2, rng=rng)
    T = panda.fk(q)
    near = nlp._NearStarts(panda, q0, 7, target=T, frame=None)
    plain = Starts(panda, q0, 7)
    assert np.array_equal(near(0), q0)
    for _ in range(3):
        cands = [plain.draw() for _ in range(nlp._CANDIDATES)]
        dist = [sum(w * e for w, e in zip((1.0, nlp._ANGLE_WEIGHT),
                                           pose_distance(panda.fk(c), T), strict=True))
                for c in cands]
        got = near(1)
        assert np.array_equal(got, cands[int(np.argmin(dist))])
        assert panda.within_limits(got)
    # a position target: the position distance alone
    p = T[:3, 3]
    near_p = nlp._NearStarts(panda, q0, 9, target=p, frame=None)
    plain_p = Starts(panda, q0, 9)
    cands = [plain_p.draw() for _ in range(nlp._CANDIDATES)]
    best = cands[int(np.argmin([np.linalg.norm(panda.fk(c)[:3, 3] - p) for c in cands]))]
    assert np.array_equal(near_p(1), best)


def test_the_packaged_target_errors_are_the_tasks(panda):
    """The result's errors (one FK and an atan2, nlp._target_errors) are the task's own
    (task.errors: a quaternion's angle) at every distance, down to 1e-9 rad and up to a
    half turn."""
    from optik.tasks import make_task

    rng = np.random.default_rng(4)
    lo, hi = panda.sampling_bounds()
    for k in range(300):
        q_t = rng.uniform(lo, hi)
        q = q_t + rng.normal(size=7) * 10.0 ** (-9 + 9.5 * k / 300)
        task = make_task(panda, panda.fk(q_t))
        assert np.allclose(nlp._target_errors(panda, task, q), task.errors(panda, q),
                           rtol=1e-12, atol=1e-15)
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # a half turn about x
    task = make_task(panda, panda.fk(q_t) @ flip)
    assert abs(nlp._target_errors(panda, task, q_t)[1] - np.pi) < 1e-12
    pos = make_task(panda, panda.fk(q_t)[:3, 3])  # a position task: its own errors
    assert nlp._target_errors(panda, pos, q) == pos.errors(panda, q)
