"""The compiled SQP loop (``plugin="sqp"``) against CasADi's ``sqpmethod``, checked by FK.

The reference is ``sqpmethod`` with qpOASES: both solve every QP exactly, so the loop with
sqpmethod's convexification (``augment=0``: eigenvalues reflected) takes the same steps and
both agree to rounding where they converge. The loop's default (``augment=1``: an indefinite
Hessian made positive definite on the equality rows' null space first) takes other steps
where that applies; its answers are compared with the reference's from near starts (the
same local solution) and its iterations counted. (``sqpmethod``'s default QP plugin,
qrqp, returns answers to some of these QPs that violate the QP's own bounds, and then its
path differs: ``test_qrqp_answers_violate_their_bounds`` shows one.)
"""

import time

import casadi as ca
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
from optik.solvers.nlp_problem import NLPProblem
from optik.spatial import angle_between

pytestmark = pytest.mark.skipif(optik.build.compiler() is None,
                                reason="the sqp plugin's loop needs a C compiler")

REFERENCE = {"plugin": "sqpmethod", "plugin_options": {"qpsol": "qpoases"}}


@pytest.fixture(scope="module")
def panda():
    return optik.robots.load("panda")


#: The compiled loop configured as sqpmethod (the same steps).
REFLECT = {"augment": 0}


def _pair(robot, cons=(), plugin_options=REFLECT, **kw):
    """The compiled loop's program and the reference's (on CasADi's VM: nothing compiled)."""
    c = NLPProblem(robot, cons, plugin="sqp", codegen=True, plugin_options=plugin_options,
                   **kw)
    assert c.evaluation == "c", c.compile_note
    r = NLPProblem(robot, cons, codegen=False, **REFERENCE, **kw)
    return c, r


def _met(robot, q, cons, T=None):
    """Every constraint from numpy FK (not the solver's), the limits, the target pose."""
    ok = robot.within_limits(q) and max([0.0, *(c.violation(robot, q) for c in cons)]) <= 1e-6
    if T is not None:
        Tq = robot.fk(q)
        ok = ok and np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6 and \
            angle_between(Tq[:3, :3], T[:3, :3]) <= 1e-5
    return bool(ok)


#: The reference's return statuses of a run that ended by its own tests (not by an error of
#: its QP plugin: qpOASES fails on a few of these QPs, sqpmethod then raises)
_CLEAN = ("Solve_Succeeded", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small")


def _compare(robot, c, r, starts, cons, targets=None):
    """Where the reference ran clean, both meet the constraints or neither does; where both
    do, the answers agree. Every success is checked by FK. Returns how many both solved."""
    both = 0
    for i, q0 in enumerate(starts):
        T = None if targets is None else targets[i]
        qc, sc = c.solve(q0, target=T)
        qr, sr = r.solve(q0, target=T)
        rows = c.constraints[1:] if T is not None else cons
        mc, mr = _met(robot, qc, rows, T), _met(robot, qr, rows, T)
        if mc:  # the program's own check says the same as FK
            assert sc["violation"] <= 1e-6 and sc["within_limits"]
        # (a reference "success" without slack that FK rejects: its QP plugin failed on the
        # way, and the status is not that of this run)
        odd = sr["return_status"] == "Solve_Succeeded" and not mr and sr["slack"] <= 1e-9
        if sr["return_status"] in _CLEAN and not odd:
            assert mc == mr, (i, sc["return_status"], sr["return_status"])
        if mc and mr:
            both += 1
            assert np.abs(qc - qr).max() <= 1e-8, i
    return both


def test_pose_targets_agree_with_sqpmethod(panda):
    rng = np.random.default_rng(3)
    lo, hi = panda.sampling_bounds()
    c, r = _pair(panda, target=np.eye(4))
    targets = [panda.fk(q) for q in rng.uniform(lo, hi, size=(12, 7))]
    starts = rng.uniform(lo, hi, size=(12, 7))
    both = _compare(panda, c, r, starts, (), targets)
    assert both >= 3  # from random starts about half converge


def test_the_augmented_hessian_converges_faster_to_the_same_answers(panda):
    """The default loop (augment=1) on pose targets from near starts: the reference's answer
    (within 1e-8, both checked by FK), converged by the loop's own tests (the gradient of
    the Lagrangian small: the multipliers shifted back right), in fewer iterations in all
    than the reflecting loop's."""
    rng = np.random.default_rng(21)
    lo, hi = panda.sampling_bounds()
    c, r = _pair(panda, target=np.eye(4))
    a, _ = _pair(panda, target=np.eye(4), plugin_options={})
    iters = {"reflect": 0, "augment": 0}
    solved = 0
    for _ in range(10):
        q_t = rng.uniform(lo, hi)
        T = panda.fk(q_t)
        q0 = np.clip(q_t + 0.6 * rng.normal(size=7), lo, hi)
        qa, sa = a.solve(q0, target=T)
        _, sc = c.solve(q0, target=T)
        qr, sr = r.solve(q0, target=T)
        if not (_met(panda, qa, (), T) and _met(panda, qr, (), T)):
            continue
        solved += 1
        # converged by its own tests (a step below min_step_size ends a few: the multipliers
        # of the augmented QP carry its conditioning's rounding, ~1e-9)
        assert sa["return_status"] in ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small")
        assert sa["du_inf"] < (1e-10 if sa["return_status"] == "Solve_Succeeded" else 1e-7)
        if sr["return_status"] == "Solve_Succeeded":
            assert np.abs(qa - qr).max() <= 1e-8
        iters["reflect"] += sc["iter_count"]
        iters["augment"] += sa["iter_count"]
    assert solved >= 5
    assert iters["augment"] < iters["reflect"], iters


def test_without_equality_rows_the_augmentation_changes_nothing(panda):
    """A box + orientation program has no equality rows: both settings take the same steps."""
    q_t = np.array([0.3, 0.4, -0.2, -1.8, 0.1, 2.0, 0.5])
    T = panda.fk(q_t)
    cons = [PositionBox(T[:3, 3] - 0.01, T[:3, 3] + 0.01), Orientation(T[:3, :3], 0.1)]
    c, _ = _pair(panda, cons)
    a, _ = _pair(panda, cons, plugin_options={})
    rng = np.random.default_rng(2)
    for q0 in np.clip(q_t + 0.8 * rng.normal(size=(4, 7)), *panda.sampling_bounds()):
        qc, sc = c.solve(q0)
        qa, sa = a.solve(q0)
        assert sc["iter_count"] == sa["iter_count"] and np.array_equal(qc, qa)


def _all_classes(robot):
    """One of each class around a reachable configuration (the pose's: its own test)."""
    q_t = np.array([-0.4, 0.5, 0.3, -2.0, -0.2, 2.2, -0.3])
    T = robot.fk(q_t)
    tip, axis = T[:3, 3], T[:3, 2]
    wrist = robot.fk(q_t, "link5")[:3, 3]
    deg = np.radians
    return q_t, [
        HalfSpace([0, 0, -1], -0.03, points=[("link4", (0, 0, 0)), (None, (0, 0, 0))]),
        Expression(lambda q: q[1] + q[3], -2.0, -1.0),
        PositionBall(tip - [0.02, 0.0, 0.0], 0.05),
        AxisCone([0, 0, 1], axis, deg(8)),
        KeepOut(wrist + np.array([0.0, 0.28, 0.0]), 0.15, points=[("link5", (0, 0, 0))]),
        Orientation(T[:3, :3], deg(15)),
        PositionBox(tip - [0.03, 0.03, 0.01], tip + np.array([0.03, 0.01, 0.03])),
        Gaze([0, 0, 1], tip + 0.4 * axis, max_angle=deg(4)),
    ]


def test_every_constraint_class_at_once_agrees(panda):
    """HalfSpace, Expression, PositionBall, AxisCone, KeepOut, Orientation, PositionBox, Gaze
    in one program (PoseEquality: the pose test), and a soft posture task."""
    from optik.tasks import PostureTask

    q_t, cons = _all_classes(panda)
    rng = np.random.default_rng(5)
    c, r = _pair(panda, cons, tasks=[PostureTask(q_t + 0.1, weight=2.0)])
    starts = np.clip(q_t + 0.3 * rng.normal(size=(6, 7)), *panda.sampling_bounds())
    assert _compare(panda, c, r, starts, cons) >= 3


@pytest.mark.slow
@pytest.mark.parametrize("which", range(8))
def test_each_constraint_class_agrees(panda, which):
    q_t, cons = _all_classes(panda)
    one = [cons[which]]
    rng = np.random.default_rng(which)
    c, r = _pair(panda, one, target=None)
    starts = np.clip(q_t + 0.4 * rng.normal(size=(6, 7)), *panda.sampling_bounds())
    assert _compare(panda, c, r, starts, one) >= 2


@pytest.mark.slow
def test_pose_equality_with_a_soft_task_agrees(panda):
    from optik.tasks import PostureTask

    rng = np.random.default_rng(11)
    lo, hi = panda.sampling_bounds()
    q_t = rng.uniform(lo, hi)
    cons = [PoseEquality(panda.fk(q_t))]
    c, r = _pair(panda, cons, tasks=[PostureTask(q_t, weight=0.5)], centering=0.1)
    starts = np.clip(q_t + 0.5 * rng.normal(size=(8, 7)), lo, hi)
    assert _compare(panda, c, r, starts, cons) >= 2


def test_method_nlp_with_the_plugin(panda):
    q_t = np.array([0.3, 0.4, -0.2, -1.8, 0.1, 2.0, 0.5])
    T = panda.fk(q_t)
    optik.solve(panda, T, q0=q_t + 0.1, method="nlp", plugin="sqp")  # builds it
    optik.solvers.nlp.wait_compiled()
    res = optik.solve(panda, T, q0=q_t + 0.1, method="nlp", plugin="sqp")
    assert res.success and res.info["plugin"] == "sqp" and res.info["evaluation"] == "c"
    assert res.info["return_status"] == "Solve_Succeeded" and _met(panda, res.q, (), T)
    assert res.info["stats"]["polished"] == res.iterations  # every QP answer made exact


def test_the_time_budget_is_honoured(panda):
    c, _ = _pair(panda, target=np.eye(4))
    rng = np.random.default_rng(9)
    lo, hi = panda.sampling_bounds()
    T = panda.fk(rng.uniform(lo, hi))
    # a deadline already passed: stopped at the first check, nothing solved
    _, st = c.solve(rng.uniform(lo, hi), target=T, deadline=time.perf_counter() - 1.0)
    assert st["return_status"] == "User_Requested_Stop" and st["iter_count"] == 0
    res = optik.solve(panda, T, q0=rng.uniform(lo, hi), method="nlp", plugin="sqp",
                      timeout=1e-4, restarts=50, seed=1)
    assert res.status in (optik.Status.TIMEOUT, optik.Status.CONVERGED)
    assert res.time < 0.5
    if res.success:
        assert _met(panda, res.q, (), T)


def test_junk_input_raises(panda):
    with pytest.raises(optik.InvalidOptionError, match="valid: max_iter"):
        NLPProblem(panda, target=np.eye(4), plugin="sqp", plugin_options={"qpsol": "daqp"})
    for bad in ({"max_iter": 0}, {"beta": 1.5}, {"tol_pr": float("nan")}, {"c1": "x"},
                {"max_iter_ls": 2.5}, {"warm_start": True}):
        with pytest.raises(optik.InvalidOptionError, match="plugin_options"):
            optik.solve(panda, np.eye(4), method="nlp", plugin="sqp", plugin_options=bad)
    with pytest.raises(optik.InvalidOptionError, match="sqp"):
        optik.solve(panda, np.eye(4), method="nlp", plugin="sqpp")
    c, _ = _pair(panda, target=np.eye(4))
    with pytest.raises(optik.ShapeError):
        c.solve(np.zeros(6), target=np.eye(4))
    with pytest.raises(optik.OptikError):
        c.solve(np.full(7, np.nan), target=np.eye(4))
    with pytest.raises(optik.ShapeError):
        c._sqp.solve(np.zeros(3), *([np.zeros(1)] * 5), c._sqp_opts)


def test_the_vm_runs_the_same_loop_until_compiled(panda):
    """Before its library is ready the plugin runs sqpmethod + qpOASES on the VM."""
    q_t = np.array([0.1, 0.3, -0.2, -1.8, 0.1, 1.7, 0.4])
    T = panda.fk(q_t)
    vm = NLPProblem(panda, target=T, plugin="sqp", codegen=False, plugin_options=REFLECT)
    assert vm.evaluation == "casadi" and vm.options["max_iter"] == 50
    c, _ = _pair(panda, target=T)
    qa, sa = vm.solve(q_t + 0.2)
    qb, sb = c.solve(q_t + 0.2, target=T)
    assert sa["return_status"] == sb["return_status"] == "Solve_Succeeded"
    assert sa["iter_count"] == sb["iter_count"] and np.abs(qa - qb).max() <= 1e-8


def test_qrqp_answers_violate_their_bounds(panda):
    """Why the reference is qpOASES: qrqp's answer to a first QP of a Panda pose program."""
    rng = np.random.default_rng(0)
    lo, hi = panda.sampling_bounds()
    for _ in range(4):
        q_t, q0 = rng.uniform(lo, hi), rng.uniform(lo, hi)
    prob = NLPProblem(panda, target=panda.fk(q_t), plugin="sqp", codegen=False)
    n = panda.dof
    x, p, f, g = (prob._nlp[k] for k in ("x", "p", "f", "g"))
    P = np.concatenate([q0, prob._p, [prob.penalty]])
    g0 = np.array(prob._g(q0, P)[0]).ravel()
    x0 = np.concatenate([q0, np.maximum(prob._lbg - g0, 0), np.maximum(g0 - prob._ubg, 0)])
    gf, gv, J = (np.array(v) for v in ca.Function("d", [x, p], [
        ca.gradient(f, x), g, ca.jacobian(g, x)])(x0, P))
    H = np.diag([1.0] * n + [1e-7] * (x0.size - n))  # the first Hessian, convexified
    lbd, ubd = prob._lbx - x0, prob._ubx - x0
    lba, uba = prob._lbg - gv.ravel(), prob._ubg - gv.ravel()
    viol = {}
    for qp, o in (("qrqp", {"print_iter": False, "print_header": False}),
                  ("qpoases", {"printLevel": "none"})):
        S = ca.conic("s", qp, {"h": ca.DM(H).sparsity(), "a": ca.DM(J).sparsity()},
                     {"error_on_fail": False, **o})
        d = np.array(S(h=H, g=gf, a=J, lbx=lbd, ubx=ubd, lba=lba, uba=uba)["x"]).ravel()
        a = J @ d
        viol[qp] = max(np.max(lbd - d), np.max(d - ubd), np.max(lba - a), np.max(a - uba))
    assert viol["qpoases"] < 1e-9 < viol["qrqp"]


@pytest.mark.slow
def test_collision_free_nlp_with_the_plugin_is_checked_by_coal():
    """The minimum-distance row (linearised: a custom Hessian) through the compiled loop."""
    from .test_collision_ik import free_targets, panda
    from .test_collision_nlp import check_answer, small_scene

    robot, scene = panda(), small_scene()
    _, T, S = free_targets(robot, scene, 4, seed=5)
    kw = {"method": "nlp", "scene": scene, "margin": 0.01, "self_collision": False,
          "restarts": 5, "plugin": "sqp"}
    optik.solve(robot, T[0], q0=S[0], **kw)
    assert optik.solvers.nlp.wait_compiled(600)
    ok = 0
    for i in range(len(T)):
        res = optik.solve(robot, T[i], q0=S[i], **kw)
        assert res.info["evaluation"] == "c"
        if res.success:
            ok += 1
            check_answer(robot, scene, T[i], res, 0.01, self_collision=False)
    assert ok >= 3


def test_the_loop_solves_in_several_threads_at_once(panda):
    """Each thread has its own argument buffers (and C workspace): solves of one compiled
    loop in four threads at once give what the same solves give one by one."""
    import threading

    c, _ = _pair(panda, target=np.eye(4))
    sqp = c._sqp
    rng = np.random.default_rng(13)
    lo, hi = panda.sampling_bounds()
    jobs = []
    for _ in range(8):
        T = panda.fk(rng.uniform(lo, hi))
        c.update(target=T)
        cap = {}
        orig = sqp.solve

        def grab(*a, _cap=cap, _orig=orig):
            _cap["a"] = [np.array(v, copy=True) if isinstance(v, np.ndarray) else v
                         for v in a]
            return _orig(*a)

        sqp.solve = grab
        c.solve(rng.uniform(lo, hi), check=False)
        del sqp.solve
        jobs.append(cap["a"])
    alone = [sqp.solve(*a) for a in jobs]
    got = [[] for _ in jobs]
    go = threading.Barrier(len(jobs))

    def work(k):
        go.wait()
        for _ in range(20):
            got[k].append(sqp.solve(*jobs[k]))

    threads = [threading.Thread(target=work, args=(k,)) for k in range(len(jobs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for (xa, sa), runs in zip(alone, got, strict=True):
        for xb, sb in runs:
            assert np.array_equal(xa, xb) and sa["iter_count"] == sb["iter_count"]
