"""optik.DiffIK: per-step QP differential IK, priorities, backends, tracking, method='qp'."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import optik
from optik.exceptions import InvalidInputError, NonFiniteError, SolverNotFoundError
from optik.limits import JointPositionLimit, JointVelocityLimit, LinearConstraint
from optik.qp import available_backends
from optik.solvers.differential import InfeasibleStepError, projection_step
from optik.solvers.qp import ACCURATE_OPTIONS
from optik.tasks import GradientTask, JointCenteringTask, ManipulabilityTask

PANDA = optik.robots.load("panda")
UR5 = optik.robots.load("ur5")
LO, HI, VMAX = PANDA.lower, PANDA.upper, PANDA.velocity_limits
Q0 = np.array([0.1, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6])
QG = np.array([0.5, 0.1, -0.3, -1.6, 0.4, 2.2, -0.2])
FAST = settings(max_examples=40, deadline=None)


def panda_ik(**kw):
    frame = optik.FrameTask(PANDA.fk(QG))
    posture = optik.PostureTask(Q0, weight=1e-3)
    return optik.DiffIK(PANDA, [frame, posture], **kw), frame, posture


IK, FRAME, POSTURE = panda_ik()


@FAST
@given(u=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
       g=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
       dt=st.floats(1e-3, 0.2))
def test_step_stays_within_position_and_velocity_bounds(u, g, dt):
    q = LO + np.asarray(u) * (HI - LO)
    FRAME.target = PANDA.fk(LO + np.asarray(g) * (HI - LO))
    v = IK.step(q, dt)
    assert np.isfinite(v).all()
    assert np.all(np.abs(v) <= VMAX + 1e-9)
    q1 = q + v * dt
    assert np.all(q1 >= LO - 1e-9) and np.all(q1 <= HI + 1e-9)
    res = IK.solve_step(q, dt)
    assert res.found and np.allclose(res.v, v, atol=1e-9)
    # what the evidence calls active is active
    for j in res.active["upper"]:
        assert abs(v[j] - res.constraints.ub[j]) <= 1e-6


def test_met_task_gives_zero_step():
    ik, frame, posture = panda_ik()
    frame.target = PANDA.fk(Q0)
    posture.q_ref = Q0
    v = ik.step(Q0, 0.01)
    assert np.abs(v).max() < 1e-9
    res = ik.solve_step(Q0, 0.01)
    assert max(res.error_norms) < 1e-12 and res.active_limits == []


def test_retarget_rebuilds_nothing():
    ik, frame, _ = panda_ik()
    v0 = ik.step(Q0, 0.01)
    builds = ik.builds
    for k in range(5):
        frame.target = PANDA.fk(Q0 + 0.05 * (k + 1))
        ik.tasks[1].q_ref = Q0 + 0.01 * k
        v = ik.step(Q0, 0.01)
    assert ik.builds == builds == 1
    assert np.abs(v - v0).max() > 1e-3  # the new target was used
    frame.weights = [1, 1, 1, 0.5, 0.5, 0.5]  # new values, the same rows: no rebuild
    ik.step(Q0, 0.01)
    assert ik.builds == 1
    frame.weights = [1, 1, 1, 0.5, 0.5, 0.0]  # a structure change (a row dropped) rebuilds once
    ik.step(Q0, 0.01)
    assert ik.builds == 2


def test_weighted_minimum_norm_closed_form():
    rng = np.random.default_rng(3)
    for robot, q in ((PANDA, Q0), (UR5, np.array([0.3, -1.1, 1.2, -0.5, 0.8, 0.2]))):
        n = robot.dof
        task = optik.FrameTask(robot.fk(q + 0.02), gain=0.7)
        M = rng.normal(size=(n, n))
        W = M @ M.T + n * np.eye(n)
        xd = rng.normal(size=6) * 0.1
        ik = optik.DiffIK(robot, [], equality=[task], W=W, limits=[], damping=0.0)
        v = ik.step(q, 0.01, feedforward=[xd])
        e, J = task.evaluate(robot, q)
        Wi = np.linalg.inv(W)
        expected = Wi @ J.T @ np.linalg.solve(J @ Wi @ J.T, xd + 0.7 * e)
        np.testing.assert_allclose(v, expected, atol=1e-9, rtol=1e-7)
        # W = I: the pseudo-inverse, and the projection baseline agrees
        ik = optik.DiffIK(robot, [], equality=[task], W=np.ones(n), limits=[], damping=0.0)
        v = ik.step(q, 0.01)
        np.testing.assert_allclose(v, np.linalg.pinv(J) @ (0.7 * e), atol=1e-9)
        np.testing.assert_allclose(projection_step(robot, task, q), v, atol=1e-9)


def test_projection_baseline_keeps_primary_velocity():
    task = optik.FrameTask(PANDA.fk(QG))
    v0 = np.linspace(-1, 1, 7)
    J = task.evaluate(PANDA, Q0)[1]
    a = projection_step(PANDA, task, Q0)
    b = projection_step(PANDA, task, Q0, v0=v0)
    np.testing.assert_allclose(J @ b, J @ a, atol=1e-9)
    assert np.abs(b - a).max() > 1e-2


def test_priorities_leave_the_primary_velocity_unchanged():
    q = Q0
    primary = optik.FrameTask(PANDA.fk(QG)[:3, 3], gain=2.0)  # position: 4 dof left
    base = optik.DiffIK(PANDA, [primary], damping=1e-9)
    v1 = base.step(q, 0.01)
    J = primary.evaluate(PANDA, q)[1]
    # two joints on level 1: level 0 (3 rows) + level 1 (2 rows) leave 2 dof to level 2
    posture = optik.PostureTask(LO + 0.3 * (HI - LO), weight=[1, 0, 0, 0, 0, 0, 1])
    posture.priority = 1
    manip = ManipulabilityTask(rows="position", weight=1.0, gain=5.0)
    manip.priority = 2
    center = JointCenteringTask(weight=1.0)
    center.priority = 2
    ik = optik.DiffIK(PANDA, [primary, posture, manip, center], damping=1e-9)
    assert ik.solve_step(q, 0.01).levels == (0, 1, 2)
    for dt in (0.01, 0.05):  # at 0.05 s some velocity limits are active
        v1 = base.step(q, dt)
        res = ik.solve_step(q, dt)
        assert res.found and len(res.qp) == 3
        np.testing.assert_allclose(J @ res.v, J @ v1, atol=1e-8)
        assert np.abs(res.v - v1).max() > 1e-3  # the lower levels did move the null space
        assert np.all(np.abs(res.v) <= VMAX + 1e-9)
    # weighted instead: the primary velocity changes
    weighted = optik.DiffIK(PANDA, [primary, optik.PostureTask(LO + 0.3 * (HI - LO))],
                            damping=1e-9)
    vw = weighted.step(q, 0.01)
    assert np.abs(J @ vw - J @ base.step(q, 0.01)).max() > 1e-4


BACKENDS = available_backends()


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_gives_the_same_step(backend):
    opts = ACCURATE_OPTIONS.get(backend)
    ik, frame, _ = panda_ik(backend=backend, backend_options=opts)
    ref = IK
    FRAME.target = frame.target
    tol = 1e-6 if ik.qp.backend.exact else ik.qp.backend.tolerance
    for dt in (0.01, 0.1):  # free, then with active velocity limits
        v = ik.step(Q0, dt)
        np.testing.assert_allclose(v, ref.step(Q0, dt), atol=tol)


def test_unknown_backend_lists_the_installed_ones():
    with pytest.raises(SolverNotFoundError, match="daqp"):
        optik.DiffIK(PANDA, [FRAME], backend="nope")


def test_infeasible_hard_tasks_give_evidence():
    p = PANDA.fk(Q0)[:3, 3]
    a = optik.FrameTask(p + np.array([0.1, 0, 0]), kind="position")
    b = optik.FrameTask(p - np.array([0.1, 0, 0]), kind="position", gain=3.0)
    ik = optik.DiffIK(PANDA, [optik.PostureTask(Q0, weight=1e-3)], equality=[a, b])
    res = ik.solve_step(Q0, 0.01)
    assert not res.found and res.status == "infeasible"
    assert "inconsistent" in res.message and "FrameTask" in res.message
    with pytest.raises(InfeasibleStepError) as info:
        ik.step(Q0, 0.01)
    assert info.value.result.status == "infeasible"
    # a hard task asking more than the velocity limits allow
    far = optik.FrameTask(p + np.array([1.0, 0, 0]), kind="position", gain=100.0)
    ik = optik.DiffIK(PANDA, [], equality=[far])
    assert ik.solve_step(Q0, 0.01).status == "infeasible"
    # method="qp": user rows the limits exclude
    bad = LinearConstraint(np.array([[1.0] + [0] * 6, [-1.0] + [0] * 6]), np.array([-1, -1]))
    res = optik.solve(PANDA, PANDA.fk(QG), method="qp", limits=[bad], restarts=2)
    assert res.status == optik.Status.INFEASIBLE and not res.success
    assert "infeasible" in res.message and res.info["infeasible_starts"] == 3


def test_start_outside_the_limits_recovers():
    q = Q0.copy()
    q[0] = HI[0] + 0.4
    q[3] = LO[3] - 0.2
    ik = optik.DiffIK(PANDA, [optik.PostureTask(Q0)])
    excess = []
    for _ in range(150):
        q = q + ik.step(q, 0.01) * 0.01
        excess.append(max(0.0, float(np.max(q - HI)), float(np.max(LO - q))))
    assert np.all(np.diff(excess) <= 1e-12)
    assert PANDA.within_limits(q)
    q0 = Q0.copy()
    q0[0] = HI[0] + 0.6
    res = optik.solve(PANDA, PANDA.fk(QG), method="qp", q0=q0)
    assert res.success and res.starts == 1 and PANDA.within_limits(res.q)


def test_singular_configuration_keeps_the_step_bounded():
    q = np.zeros(6)  # UR5: arm stretched, wrist aligned
    target = UR5.fk(q)
    target[:3, 3] *= 1.5  # out of reach, along the singular direction
    task = optik.FrameTask(target)
    v = optik.DiffIK(UR5, [task]).step(q, 0.01)
    assert np.isfinite(v).all() and np.all(np.abs(v) <= UR5.velocity_limits + 1e-9)
    v = optik.DiffIK(UR5, [task], limits=[], lm_damping=1e-2).step(q, 0.01)
    assert np.isfinite(v).all() and np.linalg.norm(v) < 1e3


def test_non_finite_input_raises():
    with pytest.raises(NonFiniteError):
        IK.step(np.full(7, np.nan), 0.01)
    with pytest.raises(InvalidInputError):
        IK.step(Q0, 0.0)
    with pytest.raises(InvalidInputError):
        IK.step(Q0, float("nan"))
    with pytest.raises(InvalidInputError):
        IK.solve_step(Q0, 0.01, feedforward=[np.full(6, np.inf), None])
    with pytest.raises(InvalidInputError):
        optik.DiffIK(PANDA, [FRAME], W=-np.eye(7))
    with pytest.raises(InvalidInputError):
        optik.DiffIK(PANDA, ["not a task"])


def test_objectives_gradients():
    m = ManipulabilityTask(rows="position")
    g = m.evaluate(PANDA, Q0)[0]
    h = 1e-6
    fd = np.array([(m.manipulability(PANDA, Q0 + h * e) - m.manipulability(PANDA, Q0 - h * e))
                   / (2 * h) for e in np.eye(7)])
    np.testing.assert_allclose(g, fd, atol=1e-6)
    user = GradientTask(lambda q: 2 * (q - QG), weight=1.0)
    ik = optik.DiffIK(PANDA, [user], limits=[], damping=0.0)
    np.testing.assert_allclose(ik.step(Q0, 0.01), -2 * (Q0 - QG), atol=1e-9)
    c = JointCenteringTask()
    mid, r = 0.5 * (LO + HI), 0.5 * (HI - LO)
    np.testing.assert_allclose(c.evaluate(PANDA, Q0)[0], (mid - Q0) / r**2, atol=1e-12)


def test_extra_linear_constraint_is_met():
    A = np.zeros((1, 7))
    A[0, 1] = 1.0
    ik = optik.DiffIK(PANDA, [optik.FrameTask(PANDA.fk(QG))],
                      constraints=[LinearConstraint(A, np.array([0.0]))])
    res = ik.solve_step(Q0, 0.01)
    assert res.found and res.v[1] <= 1e-9
    assert any("LinearConstraint" in s for s in res.active_limits)


def test_track_circle_with_feedforward():
    T0 = PANDA.fk(Q0)

    def circle(t):
        T = T0.copy()
        T[:3, 3] += 0.05 * np.array([np.cos(2 * t) - 1, np.sin(2 * t), 0])
        return T

    ik = optik.DiffIK(PANDA, [optik.FrameTask(T0, gain=20.0), optik.PostureTask(Q0, weight=1e-2)])
    out = ik.track(Q0, circle, 0.01, steps=60)
    assert out.q.shape == (61, 7) and out.qdot.shape == (60, 7)
    assert out.position_error.max() < 2e-3 and np.all(out.min_limit_margin > 0)
    assert np.all(out.velocity_margin >= -1e-9) and set(out.step_status) == {"optimal"}
    fb = ik.track(Q0, circle, 0.01, steps=60, feedforward=False)
    assert fb.position_error[10:].mean() > 2 * out.position_error[10:].mean()


@pytest.mark.parametrize("robot", [PANDA, UR5], ids=["panda", "ur5"])
def test_method_qp_reaches_poses_verified_by_fk(robot):
    qs = robot.random_configurations(8, rng=11)
    for i, qg in enumerate(qs):
        T = robot.fk(qg)
        res = optik.solve(robot, T, method="qp", restarts=20, seed=i)
        assert res.success and res.status == optik.Status.CONVERGED, res
        Tq = robot.fk(res.q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
        assert optik.spatial.angle_between(Tq[:3, :3], T[:3, :3]) <= 1e-5
        assert robot.within_limits(res.q) and res.method == "qp"


def test_method_qp_options_and_limits():
    with pytest.raises(optik.InvalidOptionError):
        optik.solve(PANDA, PANDA.fk(QG), method="qp", max_step=-1)
    res = optik.solve(PANDA, PANDA.fk(QG)[:3, 3], method="qp", q0=Q0)
    assert res.success and res.orientation_error == 0.0
    lim = [JointPositionLimit(), JointVelocityLimit()]
    assert optik.DiffIK(PANDA, [FRAME], limits=lim).step(Q0, 0.01).shape == (7,)


def test_method_qp_solve_all_and_options_listing():
    T = UR5.fk(np.array([0.3, -1.1, 1.2, -0.5, 0.8, 0.2]))
    sols = optik.solve_all(UR5, T, method="qp", restarts=12)
    assert sols
    for r in sols:
        Tq = UR5.fk(r.q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6 and r.success
    assert "backend" in optik.method_options("qp")


@FAST
@given(u=st.lists(st.floats(-0.2, 1.2), min_size=7, max_size=7), dt=st.floats(1e-3, 1.0))
def test_compiled_box_equals_limit_set(u, dt):
    q = LO + np.asarray(u) * (HI - LO)  # inside and outside the limits
    sc = IK.limits(q, dt)
    lb, ub, G, h = IK.box(q, dt)
    np.testing.assert_allclose(lb, sc.lb, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ub, sc.ub, rtol=1e-12, atol=1e-12)
    assert G is None and h is None


# ---------------------------------------------------------------------- one home (issue 18)
def test_old_module_path_warns_and_gives_the_same_objects():
    import importlib
    import sys

    from optik.solvers import differential

    sys.modules.pop("optik.diffik", None)
    with pytest.warns(DeprecationWarning, match="optik.diffik is deprecated"):
        old = importlib.import_module("optik.diffik")
    assert old.DiffIK is optik.DiffIK is differential.DiffIK
    assert old.InfeasibleStepError is InfeasibleStepError
    assert old.StepResult is differential.StepResult
    assert old.TrackResult is differential.TrackResult is optik.clik.TrackResult
    assert old.projection_step is projection_step


def test_qp_method_and_benchmark_use_no_private_diffik_names():
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    tree = ast.parse((root / "optik" / "solvers" / "qp.py").read_text())
    private = sorted({n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                      and isinstance(n.value, ast.Name) and n.value.id == "ik"
                      and n.attr.startswith("_")})
    assert private == []
    bench = ast.parse((root / "benchmarks" / "diffik.py").read_text())
    imported = [a.name for n in ast.walk(bench) if isinstance(n, ast.ImportFrom)
                and (n.module or "").startswith("optik") for a in n.names]
    assert imported and not [x for x in imported if x.startswith("_")]
    # what method="qp" uses instead: one QP of one step, on an unchecked q
    ik, frame, _ = panda_ik()
    sol = ik.step_unchecked(Q0, 0.01)
    assert sol.found and np.allclose(sol.x, ik.step(Q0, 0.01), atol=1e-12)
    strict = optik.PostureTask(Q0)
    strict.priority = 1
    with pytest.raises(InvalidInputError, match="solve_step"):
        optik.DiffIK(PANDA, [frame, strict]).step_unchecked(Q0, 0.01)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("big", [1e300, 1e306, -1e300, 1e200])
def test_huge_finite_q_gives_a_clear_error_or_a_finite_step(big):
    q = np.full(7, big)
    frame = optik.FrameTask(PANDA.fk(Q0))
    posture = optik.PostureTask(Q0, weight=1e-3)
    # no velocity limit: the box itself is beyond what a QP can square
    ik = optik.DiffIK(PANDA, [frame, posture], limits=[JointPositionLimit()])
    for f in (ik.step, ik.solve_step):
        with pytest.raises(InvalidInputError, match=r"q: joints .* so far outside"):
            f(q, 0.01)
    # with the velocity limits (the default): recover at full speed, a finite answer
    ik = optik.DiffIK(PANDA, [frame, posture])
    v = ik.step(q, 0.01)
    np.testing.assert_allclose(np.abs(v), VMAX)
    assert np.all(np.sign(v) == -np.sign(big))
    res = ik.solve_step(q, 0.01)
    assert res.found and np.allclose(res.v, v)


# ---------------------------------------------------------------------- issue 17
def _fresh_step(tasks, **kw):
    return optik.DiffIK(PANDA, tasks, **kw).step(Q0, 0.01)


def test_structure_changes_are_applied_or_refused():
    """Issue 17 item 5: every change rebuilds what it touches, or is refused."""
    T = PANDA.fk(QG)
    post = optik.PostureTask(Q0 - 0.1, weight=1e-2)
    cases = [  # (change, the DiffIK it must behave as)
        (lambda ik: setattr(ik.tasks[0], "frame", "link5"),
         lambda: _fresh_step([optik.FrameTask(T, "link5"), post])),
        (lambda ik: setattr(ik.tasks[0], "error", "rpy"),
         lambda: _fresh_step([optik.FrameTask(T, error="rpy"), post])),
        (lambda ik: ik.tasks.__setitem__(0, optik.FrameTask(T, frame="link5")),
         lambda: _fresh_step([optik.FrameTask(T, frame="link5"), post])),
        (lambda ik: setattr(ik, "tasks", [optik.FrameTask(T[:3, 3]), post]),
         lambda: _fresh_step([optik.FrameTask(T[:3, 3]), post])),
        (lambda ik: ik.tasks.__setitem__(0, optik.PostureTask(QG)),
         lambda: _fresh_step([optik.PostureTask(QG), post])),
        (lambda ik: setattr(ik, "damping", 10.0),
         lambda: _fresh_step([optik.FrameTask(T), post], damping=10.0)),
        (lambda ik: setattr(ik, "W", 10 * np.eye(7)),
         lambda: _fresh_step([optik.FrameTask(T), post], W=10 * np.eye(7))),
        (lambda ik: setattr(ik, "lm_damping", 0.5),
         lambda: _fresh_step([optik.FrameTask(T), post], lm_damping=0.5)),
        (lambda ik: setattr(ik, "jacobian", "geometric"),
         lambda: _fresh_step([optik.FrameTask(T), post], jacobian="geometric")),
        (lambda ik: setattr(ik, "limits", [JointVelocityLimit(velocity=0.1)]),
         lambda: _fresh_step([optik.FrameTask(T), post],
                             limits=[JointVelocityLimit(velocity=0.1)])),
        (lambda ik: setattr(ik.tasks[0], "gain", 3.0),
         lambda: _fresh_step([optik.FrameTask(T, gain=3.0), post])),
    ]
    for k, (change, expected) in enumerate(cases):
        ik = optik.DiffIK(PANDA, [optik.FrameTask(T), post])
        before = ik.step(Q0, 0.01)
        change(ik)
        v = ik.step(Q0, 0.01)
        np.testing.assert_allclose(v, expected(), atol=1e-10, err_msg=str(k))
        assert np.abs(v - before).max() > 1e-8, k  # the change did change the step
        np.testing.assert_allclose(ik.solve_step(Q0, 0.01).v, v, atol=1e-10)
    # refused: at the assignment, or (a list changed in place) at the next step
    ik = optik.DiffIK(PANDA, [optik.FrameTask(T), post])
    for attr, value in (("kind", "position"), ("planar", True)):
        with pytest.raises(InvalidInputError, match=f"FrameTask.{attr} cannot change"):
            setattr(ik.tasks[0], attr, value)
    for attr in ("robot", "qp", "solver"):
        with pytest.raises(InvalidInputError, match=f"DiffIK.{attr} is fixed"):
            setattr(ik, attr, None)
    for attr, value in (("damping", -1.0), ("damping", None), ("W", -np.eye(7)),
                        ("W", "abc"), ("lm_damping", np.nan), ("jacobian", "numeric"),
                        ("tasks", []), ("tasks", None), ("tasks", ["junk"]),
                        ("equality", 5), ("limits", 5), ("limits", ["junk"])):
        with pytest.raises(optik.OptikError):
            setattr(ik, attr, value)
    for attr, value in (("error", "nope"), ("frame", 5), ("gain", -1.0)):
        with pytest.raises(optik.OptikError):
            setattr(ik.tasks[0], attr, value)
    v = ik.step(Q0, 0.01)
    np.testing.assert_allclose(v, _fresh_step([optik.FrameTask(T), post]), atol=1e-12)
    ik.tasks.append("junk")
    with pytest.raises(InvalidInputError, match=r"tasks\[2\] must be an optik.tasks.Task"):
        ik.step(Q0, 0.01)
    ik.tasks.pop()
    ik.tasks.clear()
    with pytest.raises(InvalidInputError, match="at least one task"):
        ik.step(Q0, 0.01)
    with pytest.raises(InvalidInputError, match="at least one task"):
        ik.solve_step(Q0, 0.01)
    ik.tasks.append(optik.PostureTask(QG))
    np.testing.assert_allclose(ik.step(Q0, 0.01), _fresh_step([optik.PostureTask(QG)]),
                               atol=1e-12)
    # a frame that does not exist: refused at the next step, naming the frames
    ik.tasks[0] = optik.FrameTask(T, "nope")
    with pytest.raises(optik.FrameNotFoundError):
        ik.step(Q0, 0.01)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("backend", BACKENDS)
def test_no_nan_is_ever_commanded(backend):
    """Issue 17 item 6: setters check like constructors; a step is finite or fails honestly."""
    opts = ACCURATE_OPTIONS.get(backend)
    T = PANDA.fk(QG)
    frame, post = optik.FrameTask(T), optik.PostureTask(Q0, weight=1e-3)
    ik = optik.DiffIK(PANDA, [frame, post], backend=backend, backend_options=opts)
    v0 = ik.step(Q0, 0.01)
    for bad in (np.nan, None, np.inf, -1.0, "x", [1.0]):
        with pytest.raises(InvalidInputError, match="gain"):
            frame.gain = bad
    assert frame.gain == 1.0
    np.testing.assert_allclose(ik.step(Q0, 0.01), v0, atol=1e-6)
    # weights whose squares overflow: an honest failure, never NaN
    frame.weights = [1e200] * 6
    with pytest.raises(InfeasibleStepError, match=r"tasks\[0\] \(FrameTask") as info:
        ik.step(Q0, 0.01)
    assert info.value.result.status == "numerical_error"
    res = ik.solve_step(Q0, 0.01)  # never raises on a failed step
    assert not res.found and res.status == "numerical_error" and np.isfinite(res.v).all()
    out = ik.track(Q0, lambda t: T, 0.01, steps=3)  # holds still, finite
    assert set(out.step_status) == {"numerical_error"} and np.all(out.q == Q0)
    with pytest.raises(InfeasibleStepError):
        ik.track(Q0, lambda t: T, 0.01, steps=3, on_failure="raise")
    # extreme but representable weights: the same step as unit weights (the cost rescaled)
    big = optik.DiffIK(PANDA, [optik.FrameTask(T, weights=[1e100] * 6),
                               optik.PostureTask(Q0, weight=1e97)], backend=backend,
                       backend_options=opts)
    tol = 1e-6 if big.qp.backend.exact else 1e-3
    np.testing.assert_allclose(big.step(Q0, 0.01), v0, atol=tol)
    np.testing.assert_allclose(big.solve_step(Q0, 0.01).v, v0, atol=tol)


def _exact(tasks, q, dt, **kw):
    """The exact optimum: quadprog if installed (dual active set), else DAQP (proximal)."""
    name = "quadprog" if "quadprog" in BACKENDS else "daqp"
    opts = None if name == "quadprog" else {"eps_prox": 1e-6}
    return optik.DiffIK(PANDA, tasks, backend=name, backend_options=opts, **kw).solve_step(q, dt)


@pytest.mark.parametrize("backend", BACKENDS)
def test_feasible_steps_are_found_on_every_backend(backend):
    """Issue 17 item 7: a start past the limits, a zero velocity limit, a single-point box."""
    opts = ACCURATE_OPTIONS.get(backend)
    frame = optik.FrameTask(PANDA.fk(QG))
    cases = [  # (limits, q, damping)
        (None, HI + 0.001, 1e-12),  # every joint 1 mm past its upper limit
        (None, LO - 0.001, 1e-12),
        ([JointPositionLimit(), JointVelocityLimit(velocity=0.0)], Q0, 1e-12),
        ([JointPositionLimit(lower=Q0, upper=Q0, gain=1.0)], Q0, 1e-12),
        ([JointPositionLimit(lower=Q0, upper=Q0, gain=1.0)], Q0, 0.0),  # H singular too
        ([JointVelocityLimit(velocity=0.0)], Q0, 0.0),
    ]
    for k, (limits, q, damping) in enumerate(cases):
        ik = optik.DiffIK(PANDA, [frame], limits=limits, damping=damping, backend=backend,
                          backend_options=opts)
        res = ik.solve_step(q, 0.01)
        assert res.found, (k, res.message)
        sc = res.constraints
        assert np.all(res.v >= sc.lb - 1e-9) and np.all(res.v <= sc.ub + 1e-9), k
        v = ik.step(q, 0.01)
        atol = 1e-6 if ik.qp.backend.exact else 1e-4  # (a first-order one warm-starts)
        np.testing.assert_allclose(v, res.v, atol=atol, err_msg=str(k))
        ref = _exact([optik.FrameTask(PANDA.fk(QG))], q, 0.01, limits=limits,
                     damping=max(damping, 1e-12))
        assert ref.found
        if res.status == "optimal":  # certified: the exact optimum
            np.testing.assert_allclose(res.v, ref.v, atol=1e-5, err_msg=str(k))
    # past the limits, every joint moves back toward them
    ik = optik.DiffIK(PANDA, [frame], backend=backend, backend_options=opts)
    assert np.all(ik.step(HI + 0.001, 0.01) < 0) and np.all(ik.step(LO - 0.001, 0.01) > 0)
    # truly infeasible stays infeasible (crossed user bounds are resolved, rows are not)
    bad = LinearConstraint(np.array([[1.0] + [0] * 6, [-1.0] + [0] * 6]), np.array([-1, -1]))
    ik = optik.DiffIK(PANDA, [frame], constraints=[bad], backend=backend, backend_options=opts)
    res = ik.solve_step(Q0, 0.01)
    assert not res.found and res.status == "infeasible"


@pytest.mark.parametrize("backend", [b for b in ("osqp", "proxqp", "clarabel") if b in BACKENDS])
def test_first_order_optimum_is_certified(backend):
    """Issue 17 item 8: an "optimal" that is not is labelled inaccurate, with the distance."""
    rng = np.random.default_rng(5)
    tasks = [optik.FrameTask(PANDA.fk(QG)), optik.PostureTask(Q0, weight=1e-3)]
    for options, label in (({}, "the backend's defaults"), (None, "DiffIK's defaults")):
        ik = optik.DiffIK(PANDA, tasks, backend=backend, backend_options=options)
        statuses = []
        for _ in range(12):
            q = LO + rng.random(7) * (HI - LO)
            res = ik.solve_step(q, 0.05)
            ref = _exact(tasks, q, 0.05)
            d = float(np.abs(res.v - ref.v).max())
            statuses.append(res.status)
            tol = ik.qp.tol * max(1.0, float(np.abs(ref.v).max()))
            if res.status == "optimal":
                assert d <= tol + 1e-7, (label, d)
            else:
                assert res.status == "inaccurate" and "from the exact one" in res.qp[0].message
        if options is None:
            assert statuses.count("optimal") >= 8, (label, statuses)  # tightened


def test_one_diffik_shared_by_threads_gives_each_its_own_step():
    """Issue 17 item 10: steps with different dt from two threads never mix their bounds."""
    import sys
    import threading

    ik = optik.DiffIK(PANDA, [optik.FrameTask(PANDA.fk(Q0 + 0.3)),
                              optik.PostureTask(Q0, weight=1e-3)])
    qs = PANDA.random_configurations(50, rng=1)
    dts = (0.01, 0.2)  # different velocity-limit clipping: a mixed-up step is visible
    expected = {dt: [ik.step(q, dt) for q in qs] for dt in dts}
    assert max(np.abs(a - b).max() for a, b in zip(*expected.values(), strict=True)) > 0.1
    bad: list[tuple[float, int]] = []

    def work(dt):
        for _ in range(60):
            for i, q in enumerate(qs):
                if not np.allclose(ik.step(q, dt), expected[dt][i], atol=1e-9):
                    bad.append((dt, i))
                if not np.allclose(ik.box(q, dt)[1], expected_ub[dt][i]):
                    bad.append((dt, -i))

    expected_ub = {dt: [ik.box(q, dt)[1] for q in qs] for dt in dts}
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible
    try:
        threads = [threading.Thread(target=work, args=(dt,)) for dt in dts]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(old)
    assert bad == []


def test_argument_junk_is_an_optik_error():
    """Issue 17 item 14: junk in every DiffIK argument is an OptikError naming it."""
    frame, post = optik.FrameTask(PANDA.fk(QG)), optik.PostureTask(Q0, weight=1e-3)
    ik = optik.DiffIK(PANDA, [frame, post])
    T0 = PANDA.fk(Q0)
    calls = {
        "robot": lambda: optik.DiffIK(None, [frame]),
        "robot name": lambda: optik.DiffIK("panda", [frame]),
        "tasks": lambda: optik.DiffIK(PANDA, None),
        "tasks junk": lambda: optik.DiffIK(PANDA, [frame, 3]),
        "limits": lambda: optik.DiffIK(PANDA, [frame], limits=5),
        "constraints": lambda: optik.DiffIK(PANDA, [frame], constraints=["x"]),
        "W": lambda: optik.DiffIK(PANDA, [frame], W=np.ones(7) * 1j),
        "tol": lambda: optik.DiffIK(PANDA, [frame], tol=True),
        "tol inf": lambda: optik.DiffIK(PANDA, [frame], tol=np.inf),
        "verify": lambda: optik.DiffIK(PANDA, [frame], verify=5),
        "backend_options": lambda: optik.DiffIK(PANDA, [frame], backend_options=5),
        "feedforward key": lambda: ik.step(Q0, 0.01, feedforward={"a": 1}),
        "feedforward float key": lambda: ik.step(Q0, 0.01, feedforward={1.5: None}),
        "feedforward bool key": lambda: ik.step(Q0, 0.01, feedforward={True: np.zeros(7)}),
        "feedforward int": lambda: ik.step(Q0, 0.01, feedforward=5),
        "feedforward set": lambda: ik.step(Q0, 0.01, feedforward={1, 2}),
        "feedforward length": lambda: ik.step(Q0, 0.01, feedforward=[None]),
        "track task 5": lambda: ik.track(Q0, lambda t: T0, 0.01, steps=2, task=5),
        "track task '0'": lambda: ik.track(Q0, lambda t: T0, 0.01, steps=2, task="0"),
        "track task None": lambda: ik.track(Q0, lambda t: T0, 0.01, steps=2, task=None),
        "track task -1": lambda: ik.track(Q0, lambda t: T0, 0.01, steps=2, task=-1),
        "track trajectory": lambda: ik.track(Q0, 5, 0.01, steps=2),
        "track feedforward": lambda: ik.track(Q0, lambda t: T0, 0.01, steps=2,
                                              feedforward="yes"),
        "gradient text": lambda: optik.DiffIK(PANDA, [GradientTask(lambda q: "abcdefg")])
        .step(Q0, 0.01),
    }
    if "osqp" in BACKENDS:
        calls["osqp max_iter"] = lambda: optik.DiffIK(PANDA, [frame], backend="osqp",
                                                      backend_options={"max_iter": -1})
    for name, call in calls.items():
        with pytest.raises(optik.OptikError) as info:
            call()
        assert str(info.value), name
    # one Limit / LinearConstraint / Task, not in a list: taken as a list of one
    A = np.zeros((1, 7))
    A[0, 1] = 1.0
    one = optik.DiffIK(PANDA, frame, limits=JointPositionLimit(),
                       constraints=LinearConstraint(A, np.zeros(1)))
    assert one.solve_step(Q0, 0.01).v[1] <= 1e-9
    # the tracked task must have a target (a gradient objective has none)
    grad = optik.DiffIK(PANDA, [frame, GradientTask(lambda q: q)])
    with pytest.raises(InvalidInputError, match="no target"):
        grad.track(Q0, lambda t: T0, 0.01, steps=2, task=1)


def test_a_diffik_pickles_and_deep_copies_with_its_settings():
    """Issue 17 item 15 for the per-step QP (its lock and workspace are rebuilt)."""
    import copy
    import pickle

    ik, frame, _ = panda_ik()
    ik.damping = 1e-4
    ik.W = np.linspace(0.1, 1.0, 7)
    v = ik.step(Q0, 0.01)
    for clone in (copy.deepcopy(ik), pickle.loads(pickle.dumps(ik))):
        assert clone.damping == 1e-4 and clone.tasks[0] is not frame
        np.testing.assert_allclose(clone.step(Q0, 0.01), v, atol=1e-12)
        clone.tasks[0].target = PANDA.fk(Q0)  # its own tasks: the original is untouched
        np.testing.assert_allclose(ik.step(Q0, 0.01), v, atol=1e-12)


def test_backend_is_the_name_of_the_qp_backend_and_solver_its_old_name():
    ik = optik.DiffIK(PANDA, [optik.FrameTask(PANDA.fk(QG))], backend="daqp")
    assert ik.backend == "daqp" and "backend='daqp'" in repr(ik)
    with pytest.warns(DeprecationWarning, match="is deprecated; use backend"):
        old = optik.DiffIK(PANDA, [optik.FrameTask(PANDA.fk(QG))], solver="daqp",
                           solver_options={})
    assert old.backend == "daqp"
    v_new = ik.step(Q0, 0.01)
    assert np.array_equal(old.step(Q0, 0.01), v_new)
    with pytest.raises(optik.InvalidOptionError, match="not both"):
        optik.DiffIK(PANDA, [optik.FrameTask(PANDA.fk(QG))], backend="daqp", solver="daqp")
    with pytest.raises(optik.OptikError):
        ik.backend = "daqp"


def test_a_junk_priority_set_after_a_step_is_refused_by_the_next_step():
    # (a fuzz draw: frame.priority = np.array([]) made _stale fail on the array's truth value)
    r = optik.robots.load("panda")
    q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    frame = optik.FrameTask(r.fk(q + 0.1))
    ik = optik.DiffIK(r, [frame, optik.PostureTask(q, weight=1e-3)])
    v0 = ik.step(q, 0.01)
    for bad in (np.array([]), np.array([1, 2]), -1, 1.5, True):
        frame.priority = bad
        with pytest.raises(optik.InvalidInputError, match=r"tasks\[0\]\.priority"):
            ik.step(q, 0.01)
    frame.priority = np.int64(0)
    np.testing.assert_array_equal(ik.step(q, 0.01), v0)
