"""optik.tasks: exact Jacobians against finite differences, the geometric variant against the
classical task of the solvers, retargeting without rebuilds, QP terms, errors in task units."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import optik
from optik import joints, robots
from optik.exceptions import (
    InvalidInputError,
    InvalidOptionError,
    NonFiniteError,
    OptikError,
    ShapeError,
)
from optik.spatial import angle_between, exp_so3, log_so3, orientation_error
from optik.tasks import (
    ERRORS,
    DampingTask,
    FrameTask,
    JointTask,
    PostureTask,
    RelativeFrameTask,
    StackedObjective,
    make_task,
)

ORIENT = [e for e in ERRORS if e != "body_twist"]


@pytest.fixture(scope="module")
def bots():
    return {n: robots.load(n, compile=False) for n in ("ur5", "panda")}


def fd(fun, q, h=1e-6):
    """Central differences of fun (R^dof -> R^m): (m, dof)."""
    cols = [(fun(q + h * d) - fun(q - h * d)) / (2 * h) for d in np.eye(q.shape[0])]
    return np.array(cols).T


def check_exact(task, robot, q, tol=2e-6):
    b = task.bind(robot)
    e, J = b.evaluate(q)
    J_fd = -fd(lambda x: b.evaluate(x)[0], q)
    assert e.shape == (task.dim(robot),) and J.shape == (task.dim(robot), robot.dof)
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(J, J_fd, atol=tol * max(1.0, np.abs(J).max()))


def rotated(T, angle, rng):
    """T with its rotation turned by ``angle`` about a random axis (world frame)."""
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    out = T.copy()
    out[:3, :3] = exp_so3(angle * u) @ T[:3, :3]
    return out


def targets(robot, q, rng):
    """A far target, one near the current pose, one a near half turn away, the pose itself."""
    far = robot.fk(robot.random_configurations(1, rng=rng)[0])
    near = rotated(robot.fk(q), 1e-3, rng)
    near[:3, 3] += 1e-3
    half = rotated(robot.fk(q), math.pi - 0.05, rng)
    return {"far": far, "near": near, "half": half, "zero": robot.fk(q)}


# ---------------------------------------------------------------------- exact Jacobians
@pytest.mark.parametrize("name", ["ur5", "panda"])
@pytest.mark.parametrize("error", ERRORS)
def test_exact_jacobian_frame_task(bots, name, error):
    robot = bots[name]
    rng = np.random.default_rng(7)
    kinds = ["pose"] if error == "body_twist" else ["pose", "orientation"]
    for q in robot.random_configurations(2, rng=rng):
        for T in targets(robot, q, rng).values():
            for kind in kinds:
                check_exact(FrameTask(T, kind=kind, error=error), robot, q)
    q = robot.random_configurations(1, rng=rng)[0]
    check_exact(FrameTask(T[:3, 3]), robot, q)
    check_exact(FrameTask(T[:2, 3]), robot, q)
    w = rng.uniform(0.1, 3.0, 6)
    w[2] = 0.0
    check_exact(FrameTask(T, error=error, weights=w), robot, q)


@pytest.mark.parametrize("error", ERRORS)
def test_exact_jacobian_relative_task(bots, error):
    rng = np.random.default_rng(3)
    for robot, f, r in ((bots["panda"], "tool", "link3"), (bots["ur5"], "link6", "link2")):
        for q in robot.random_configurations(2, rng=rng):
            Tr = RelativeFrameTask(np.eye(4), f, r).current_pose(robot, q)
            for T in (rotated(Tr, 0.7, rng), rotated(Tr, 1e-3, rng),
                      rotated(Tr, math.pi - 0.05, rng)):
                check_exact(RelativeFrameTask(T, f, r, error=error), robot, q)
            if error != "body_twist":
                check_exact(RelativeFrameTask(T, f, r, kind="orientation", error=error),
                            robot, q)
        check_exact(RelativeFrameTask(T[:3, 3], f, r), robot, q)


def test_exact_jacobian_joint_tasks(bots):
    rng = np.random.default_rng(5)
    for robot in bots.values():
        q = robot.random_configurations(1, rng=rng)[0]
        # a reference several turns away: the wrapped difference is still differentiable
        q_ref = robot.random_configurations(1, rng=rng)[0] + 4 * math.pi
        check_exact(PostureTask(q_ref, weight=rng.uniform(0.5, 2, robot.dof)), robot, q)
        check_exact(JointTask(2, 7.0, weight=3.0), robot, q)
        check_exact(JointTask(robot.joint_names[-1], -0.3), robot, q)


def test_rpy_zyz_geometric_is_exact_and_rotvec_is_not(bots):
    robot = bots["ur5"]
    q, q1 = robot.random_configurations(2, rng=11)
    T = robot.fk(q1)
    for error in ("rpy", "zyz"):
        task = FrameTask(T, error=error)
        np.testing.assert_allclose(task.evaluate(robot, q, jacobian="geometric")[1],
                                   task.evaluate(robot, q)[1], atol=1e-9)
    for error in ("rotvec", "cross", "quaternion", "body_twist"):
        task = FrameTask(T, error=error)
        e_g, J_g = task.evaluate(robot, q, jacobian="geometric")
        e_x, J_x = task.evaluate(robot, q)
        np.testing.assert_array_equal(e_g, e_x)
        assert np.abs(J_g - J_x).max() > 0.1  # the issue: 0.6-1.7 on UR5


def test_relative_geometric_jacobian_is_relative_twist(bots):
    """Angular rows: the relative angular velocity (reference frame) / body velocity."""
    robot = bots["panda"]
    q = robot.random_configurations(1, rng=2)[0]
    f, r = "tool", "link2"
    probe = RelativeFrameTask(np.eye(4), f, r)
    Rrel = lambda x: probe.current_pose(robot, x)[:3, :3]  # noqa: E731
    h = 1e-6
    W = np.array([log_so3(Rrel(q + h * d) @ Rrel(q - h * d).T) / (2 * h)
                  for d in np.eye(robot.dof)]).T
    Wb = np.array([log_so3(Rrel(q - h * d).T @ Rrel(q + h * d)) / (2 * h)
                   for d in np.eye(robot.dof)]).T
    P = fd(lambda x: probe.current_pose(robot, x)[:3, 3], q)
    T = rotated(probe.current_pose(robot, q), 0.4, np.random.default_rng(0))
    _, J = RelativeFrameTask(T, f, r).evaluate(robot, q, jacobian="geometric")
    np.testing.assert_allclose(J[:3], P, atol=1e-8)
    np.testing.assert_allclose(J[3:], W, atol=1e-8)
    _, Jb = RelativeFrameTask(T, f, r, error="body_twist").evaluate(robot, q,
                                                                    jacobian="geometric")
    np.testing.assert_allclose(Jb[3:], Wb, atol=1e-8)
    # relative to the base it is the plain frame task
    T = robot.fk(robot.random_configurations(1, rng=4)[0])
    a = RelativeFrameTask(T, f, "base").evaluate(robot, q, jacobian="geometric")
    b = FrameTask(T, f).evaluate(robot, q, jacobian="geometric")
    np.testing.assert_allclose(a[0], b[0], atol=1e-14)
    np.testing.assert_allclose(a[1], b[1], atol=1e-14)


# ---------------------------------------------------------------------- the textbook J
@pytest.mark.parametrize("compiled", [False, True])
def test_geometric_variant_is_the_textbook_jacobian(compiled):
    """Geometric J: the robot's world (or, for body_twist, body) Jacobian rows, weighted;
    for Euler angles the analytical Jacobian, which is then the exact one. e: the numpy
    spatial errors, weighted. An oracle independent of the task code."""
    from optik.spatial import body_twist, orientation_error

    rng = np.random.default_rng(1)
    for name in ("ur5", "panda"):
        robot = robots.load(name, compile=compiled)
        q, q1 = robot.random_configurations(2, rng=rng)
        T_d = robot.fk(q1)
        T = robot.fk(q)
        Jw, Jb = robot.jacobian(q), robot.jacobian(q, reference="local")
        w = rng.uniform(0.2, 2.0, 6)
        errors = ("rotvec",) if compiled else ERRORS  # a C build costs ~1 s on a cold cache
        for error in errors:
            task = make_task(robot, T_d, error=error, weights=w)
            e, J, Tn = task.bind(robot, jacobian="geometric").call(q)
            np.testing.assert_array_equal(Tn, T)
            if error == "body_twist":
                e_ref, J_ref = body_twist(T, T_d), Jb
            else:
                e_ref = np.r_[T_d[:3, 3] - T[:3, 3], orientation_error(T[:3, :3], T_d[:3, :3],
                                                                        error)]
                J_ref = Jw
            np.testing.assert_allclose(e, w * e_ref, atol=1e-12)
            if error in ("rpy", "zyz"):
                np.testing.assert_allclose(J[:3], w[:3, None] * Jw[:3], atol=1e-12)
                _, J_exact = task.evaluate(robot, q)
                np.testing.assert_allclose(J, J_exact, atol=1e-9)
            else:
                np.testing.assert_allclose(J, w[:, None] * J_ref, atol=1e-12)
        # position and planar tasks: the linear rows
        e, J, _ = make_task(robot, T_d[:3, 3]).bind(robot, jacobian="geometric").call(q)
        np.testing.assert_allclose(J, Jw[:3], atol=1e-12)
        e, J, _ = make_task(robot, T_d[:2, 3]).bind(robot, jacobian="geometric").call(q)
        np.testing.assert_allclose(e, T_d[:2, 3] - T[:2, 3], atol=1e-12)
        np.testing.assert_allclose(J, Jw[:2], atol=1e-12)


# ---------------------------------------------------------------------- build once
def test_retarget_does_not_rebuild():
    robot = robots.load("panda", compile=False)  # a fresh robot: count its functions
    qs = robot.random_configurations(30, rng=9)
    task = FrameTask(robot.fk(qs[0]), error="quaternion")
    bound = task.bind(robot)
    bound.evaluate(qs[0])
    n = len(robot._functions)
    for q in qs:
        task.target = robot.fk(q)
        e, _ = bound.evaluate(q)
        np.testing.assert_allclose(e, 0.0, atol=1e-12)
        task.weights = np.full(6, 2.0)  # new values, same active rows
        FrameTask(robot.fk(q), error="quaternion").evaluate(robot, q)  # a new equal task
    assert len(robot._functions) == n
    # a zero weight changes the structure: one new function, picked by the bound task
    task.weights = [1, 1, 0, 1, 1, 1]
    assert bound.evaluate(qs[1])[0].shape == (5,) and bound.dim() == 5
    assert len(robot._functions) == n + 1


def test_bound_task_reads_parameters(bots):
    robot = bots["ur5"]
    q, q1 = robot.random_configurations(2, rng=1)
    task = FrameTask(robot.fk(q1), weights=[1, 2, 3, 4, 5, 6])
    b = task.bind(robot)
    T_d, w = b.parameters()
    np.testing.assert_array_equal(T_d, robot.fk(q1))
    np.testing.assert_array_equal(w, [1, 2, 3, 4, 5, 6])
    e, J = b.function(q, *b.parameters())[:2]
    np.testing.assert_array_equal(e, b.evaluate(q)[0])
    # the weights multiply the rows
    e1, J1 = FrameTask(robot.fk(q1)).evaluate(robot, q)
    np.testing.assert_allclose(e, w * e1, rtol=1e-14)
    np.testing.assert_allclose(J, w[:, None] * J1, rtol=1e-13, atol=1e-15)


# ---------------------------------------------------------------------- QP terms
def test_qp_objective_by_hand_and_min_norm(bots):
    robot = bots["panda"]
    rng = np.random.default_rng(4)
    q, q1 = robot.random_configurations(2, rng=rng)
    w = rng.uniform(0.3, 3.0, 6)
    task = FrameTask(robot.fk(q1), weights=w, gain=0.7)
    e, J = FrameTask(robot.fk(q1)).evaluate(robot, q)  # unweighted
    W = np.diag(w**2)
    ff = rng.normal(size=6)
    H, c = task.qp_objective(robot, q, feedforward=ff)
    np.testing.assert_allclose(H, J.T @ W @ J, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c, -J.T @ W @ (ff + 0.7 * e), rtol=1e-12, atol=1e-12)
    H2, c2 = task.qp_objective(robot, q, gain=2.0, lm_damping=0.1)
    ew = w * e
    np.testing.assert_allclose(H2, J.T @ W @ J + 0.1 * (ew @ ew) * np.eye(7), atol=1e-12)
    np.testing.assert_allclose(c2, -J.T @ W @ (2.0 * e), atol=1e-12)
    # one equality-like task, no limits: the QP minimizer (tiny regularization) is the
    # minimum-norm solution J^+ (K e), whatever the (positive) weights
    H, c = task.qp_objective(robot, q)
    v = np.linalg.solve(H + 1e-9 * np.eye(7), -c)
    np.testing.assert_allclose(v, np.linalg.pinv(J) @ (0.7 * e), atol=1e-5)
    np.testing.assert_allclose(J @ v, 0.7 * e, atol=1e-6)
    # the symbolic twin gives the same terms in one call
    for kw in (dict(), dict(gain=2.0, lm_damping=0.1, feedforward=ff)):
        b = task.bind(robot)
        Hs, cs, es, Js = task.qp_function(robot)(
            q, *b.parameters(), np.asarray(kw.get("feedforward", np.zeros(6))),
            np.array([kw.get("gain", task.gain)]), np.array([kw.get("lm_damping", 0.0)]))
        Hn, cn = task.qp_objective(robot, q, **kw)
        np.testing.assert_array_equal(es, b.evaluate(q)[0])
        np.testing.assert_allclose(Js, b.evaluate(q)[1], atol=1e-14)
        np.testing.assert_allclose(Hs, Hn, atol=1e-12)
        np.testing.assert_allclose(cs, cn, atol=1e-12)


def test_stacked_objective_is_the_sum_in_one_call():
    robot = robots.load("panda", compile=False)
    q, q1, q2 = robot.random_configurations(3, rng=21)
    frame = FrameTask(robot.fk(q1), weights=[1, 1, 1, 0.5, 0.5, 0.5], gain=0.8)
    tasks = [frame, PostureTask(q2, weight=1e-3), DampingTask(1e-4)]
    stack = StackedObjective(robot, tasks)
    ff = [np.arange(6.0), None, None]
    H, c, es = stack.evaluate(q, feedforward=ff, lm_damping=[0.1, 0.0, 0.0])
    parts = [t.qp_objective(robot, q, feedforward=f, lm_damping=mu)
             for t, f, mu in zip(tasks, ff, [0.1, 0.0, 0.0], strict=True)]
    np.testing.assert_allclose(H, sum(p[0] for p in parts), atol=1e-12)
    np.testing.assert_allclose(c, sum(p[1] for p in parts), atol=1e-12)
    for t, e in zip(tasks, es, strict=True):
        np.testing.assert_array_equal(e, t.evaluate(robot, q)[0])
    n = len(robot._functions)
    for qq in robot.random_configurations(10, rng=1):
        frame.target = robot.fk(qq)
        tasks[1].q_ref = qq
        H, c, es = stack.evaluate(qq)
        np.testing.assert_allclose(es[0], 0.0, atol=1e-12)
        np.testing.assert_allclose(c, 0.0, atol=1e-12)  # every task met: a zero step
    assert len(robot._functions) == n
    frame.weights = [1, 1, 1, 0, 0, 0]
    assert stack.evaluate(q)[2][0].shape == (3,)
    with pytest.raises(InvalidInputError):
        StackedObjective(robot, [])
    with pytest.raises(InvalidInputError, match="one entry per task"):
        stack.evaluate(q, lm_damping=[0.0])


def test_damping_and_posture_qp_terms(bots):
    robot = bots["panda"]
    q = robot.random_configurations(1, rng=3)[0]
    H, c = DampingTask(0.3).qp_objective(robot, q)
    np.testing.assert_allclose(H, 0.3 * np.eye(7), atol=1e-15)
    np.testing.assert_array_equal(c, np.zeros(7))
    e, J = DampingTask([0.0, 1, 1, 1, 1, 1, 4.0]).evaluate(robot, q)
    assert e.shape == (6,) and J.shape == (6, 7) and J[-1, -1] == 2.0 and not J[:, 0].any()
    q_ref = q + 0.1
    H, c = PostureTask(q_ref, weight=2.0).qp_objective(robot, q)
    np.testing.assert_allclose(H, 4.0 * np.eye(7), atol=1e-15)
    np.testing.assert_allclose(np.linalg.solve(H, -c), q_ref - q, atol=1e-12)


# ---------------------------------------------------------------------- joint tasks
def test_posture_wraps_like_optik_joints(bots):
    robot = bots["ur5"]
    rng = np.random.default_rng(8)
    q = robot.random_configurations(1, rng=rng)[0]
    q_ref = q + rng.uniform(-20, 20, robot.dof)
    task = PostureTask(q_ref)
    e, J = task.evaluate(robot, q)
    np.testing.assert_allclose(e, joints.difference(robot, q_ref, q), atol=1e-12)
    np.testing.assert_allclose(J, np.eye(robot.dof), atol=0)
    task.q_ref = q
    np.testing.assert_array_equal(task.evaluate(robot, q)[0], np.zeros(robot.dof))
    e, J = PostureTask(q_ref, weight=[1, 0, 1, 1, 0, 1]).evaluate(robot, q, jacobian="geometric")
    assert e.shape == (4,) and J.shape == (4, 6)
    with pytest.raises(InvalidInputError, match=r"\(6,\)"):
        PostureTask(np.zeros(7)).evaluate(robot, q)


def test_joint_task(bots):
    robot = bots["panda"]
    q = robot.random_configurations(1, rng=1)[0]
    t = JointTask("joint4" if "joint4" in robot.joint_names else 3, 0.5, weight=2.0)
    i = t.index(robot)
    e, J = t.evaluate(robot, q)
    np.testing.assert_allclose(e, [2.0 * joints.wrap_angle(0.5 - q[i])], atol=1e-12)
    assert J.shape == (1, 7) and J[0, i] == 2.0 and np.count_nonzero(J) == 1
    t.value = q[i]
    np.testing.assert_allclose(t.evaluate(robot, q)[0], 0.0, atol=1e-15)
    with pytest.raises(InvalidInputError, match="valid joints"):
        JointTask("nope", 0.0).evaluate(robot, q)
    with pytest.raises(InvalidInputError, match="out of range"):
        JointTask(7, 0.0).evaluate(robot, q)


# ---------------------------------------------------------------------- NLP residual
@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_symbolic_residual(bots, sym):
    robot = bots["panda"]
    q, q1 = robot.random_configurations(2, rng=6)
    for task in (FrameTask(robot.fk(q1), error="quaternion", weights=[1, 2, 3, 0, 1, 1]),
                 RelativeFrameTask(np.eye(4), "tool", "link4", error="body_twist"),
                 PostureTask(q1, weight=0.5), JointTask(1, 0.2)):
        x = sym.sym("x", robot.dof)
        e, params, values = task.symbolic(robot, x)
        assert isinstance(e, sym) and all(isinstance(p, sym) for p in params)
        f = ca.Function("f", [x, *params], [e, -ca.jacobian(e, x)])
        e_s, J_s = (np.array(v) for v in f(q, *values))
        e_n, J_n = task.evaluate(robot, q)
        np.testing.assert_allclose(e_s.ravel(), e_n, atol=1e-14)
        np.testing.assert_allclose(J_s, J_n, atol=1e-12)
    with pytest.raises(ShapeError):
        PostureTask(q1).symbolic(robot, ca.SX.sym("x", 3))


# ---------------------------------------------------------------------- errors in units
def test_tiny_weights_do_not_make_a_missed_target_reached(bots):
    robot = bots["panda"]
    q, q0 = robot.random_configurations(2, rng=12)
    T = robot.fk(q)
    task = FrameTask(T, weights=[1e-7] * 6)
    e, _ = task.evaluate(robot, q0)
    assert np.linalg.norm(e) < 1e-6  # the weighted residual is tiny ...
    pos, rot = task.errors(robot, q0)  # ... the errors are not
    T0 = robot.fk(q0)
    assert pos == pytest.approx(np.linalg.norm(T[:3, 3] - T0[:3, 3]), rel=1e-12)
    assert rot == pytest.approx(angle_between(T0[:3, :3], T[:3, :3]), rel=1e-12)
    assert pos > 0.01 and not task.reached(robot, q0, tol_p=1e-3, tol_r=1e-3)
    assert not task.pose_reached(T0, tol_p=1e-3, tol_r=1e-3)
    assert task.pose_errors(T0) == (pos, rot)
    # the solver-loop call gives the same numbers as the checked one
    b = task.bind(robot)
    for x, y in zip(b.call(q0), b.call_unchecked(q0), strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ShapeError):
        b.evaluate(q0[:3])
    with pytest.raises(NonFiniteError):
        b.evaluate(np.full(7, np.nan))
    assert task.reached(robot, q, tol_p=1e-9, tol_r=1e-9)


def test_quaternion_reached_tests_the_angle(bots):
    robot = bots["ur5"]
    q = robot.random_configurations(1, rng=2)[0]
    rng = np.random.default_rng(0)
    T_miss = rotated(robot.fk(q), 1.5e-3, rng)
    task = FrameTask(T_miss, error="quaternion")
    e, _ = task.evaluate(robot, q)
    assert np.linalg.norm(e[3:]) < 1e-3  # sin(theta / 2) ~ 7.5e-4
    assert task.errors(robot, q)[1] == pytest.approx(1.5e-3, rel=1e-9)
    assert not task.reached(robot, q, tol_p=1e-6, tol_r=1e-3)
    task.target = rotated(robot.fk(q), 0.8e-3, rng)
    assert task.reached(robot, q, tol_p=1e-6, tol_r=1e-3)


def test_errors_only_on_constrained_components(bots):
    robot = bots["panda"]
    q, q1 = robot.random_configurations(2, rng=13)
    T, T0 = robot.fk(q1), robot.fk(q)
    dp = T[:3, 3] - T0[:3, 3]
    ang = angle_between(T0[:3, :3], T[:3, :3])
    assert FrameTask(T, kind="position").errors(robot, q) == pytest.approx(
        (np.linalg.norm(dp), 0.0))
    assert FrameTask(T[:2, 3]).errors(robot, q) == pytest.approx((np.linalg.norm(dp[:2]), 0.0))
    assert FrameTask(T, kind="orientation").errors(robot, q) == pytest.approx((0.0, ang))
    for error in ERRORS:
        assert FrameTask(T, error=error).errors(robot, q) == pytest.approx(
            (np.linalg.norm(dp), ang))
    # a subset of the orientation rows: those components of the rotation vector
    rv = orientation_error(T0[:3, :3], T[:3, :3], "rotvec")
    got = FrameTask(T, weights=[1, 0, 1, 1, 1, 0]).errors(robot, q)
    assert got == pytest.approx((np.linalg.norm(dp[[0, 2]]), np.linalg.norm(rv[:2])))
    rel = RelativeFrameTask(np.eye(4), "tool", "link2")
    Tr = rel.current_pose(robot, q)
    rel.target = Tr
    assert rel.errors(robot, q) == pytest.approx((0.0, 0.0), abs=1e-12)


# ---------------------------------------------------------------------- validation
def test_make_task_validation(bots):
    robot = bots["ur5"]
    T = robot.fk(np.zeros(6))
    bad_row = T.copy()
    bad_row[3] = [0, 0, 0.5, 1]
    with pytest.raises(InvalidInputError, match="last row"):
        make_task(robot, bad_row)
    skewed = T.copy()
    skewed[:3, :3] *= 1.1
    with pytest.raises(InvalidInputError, match="rotation matrix") as info:
        make_task(robot, skewed)
    assert not isinstance(info.value, TypeError)
    for junk in ("abc", ["a", "b", "c"], [[1, 2], [3]], b"xyz", {"x": 1}):
        with pytest.raises(OptikError):
            make_task(robot, junk)
    with pytest.raises(InvalidInputError):
        make_task(robot, "abc")
    for cplx in (np.array([1j, 0, 0]), [1j, 0.0, 0.0]):  # never drop an imaginary part
        with pytest.raises(InvalidInputError):
            make_task(robot, cplx)
    with pytest.raises(ShapeError):
        make_task(robot, np.zeros(5))
    with pytest.raises(NonFiniteError):
        make_task(robot, [np.nan, 0, 0])
    with pytest.raises(optik.FrameNotFoundError):
        make_task(robot, T, frame="nope")
    # the classical API's errors name the option and what is valid
    for kw, option, text in ((dict(task="twist"), "task", "valid tasks"),
                             (dict(error="euler"), "error", "valid"),
                             (dict(task="orientation", error="body_twist"), "error", "pose"),
                             (dict(weights=[1, 2]), "weights", "6 entries"),
                             (dict(weights=[0] * 6), "weights", "not all zero"),
                             (dict(weights=[-1] * 6), "weights", ">= 0")):
        with pytest.raises(InvalidOptionError, match=text) as new:
            make_task(robot, T, **kw)
        assert new.value.option == option
    with pytest.raises(InvalidOptionError, match="needs a"):
        make_task(robot, T[:3, 3], task="pose")
    with pytest.raises(InvalidOptionError, match="jacobian"):
        FrameTask(T).bind(robot, jacobian="analytic")


def test_target_setter_validation():
    T = np.eye(4)
    t = FrameTask(T)
    with pytest.raises(InvalidInputError, match=r"\(4, 4\)"):
        t.target = [1.0, 2.0, 3.0]
    p = FrameTask([1.0, 2.0, 3.0])
    p.target = T  # a pose for a position task: its translation
    np.testing.assert_array_equal(p.target, np.zeros(3))
    with pytest.raises(InvalidInputError):
        p.target = [1.0, 2.0]
    with pytest.raises(InvalidInputError):
        FrameTask(T, gain=-1.0)
    with pytest.raises(InvalidInputError):
        PostureTask(np.zeros(3), weight="heavy")
    with pytest.raises(InvalidInputError):
        DampingTask(0.0)


def test_public_names():
    for name in optik.tasks.__all__:
        assert getattr(optik.tasks, name) is not None
    for name in ("FrameTask", "PostureTask", "RelativeFrameTask", "JointTask", "DampingTask",
                 "Task"):
        assert getattr(optik, name) is getattr(optik.tasks, name)


# ---------------------------------------------------------------------- properties
_UR5 = robots.load("ur5", compile=False)
_floats = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(rv=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
       p=st.lists(_floats, min_size=3, max_size=3),
       w=st.lists(st.floats(0.0, 3.0), min_size=6, max_size=6).filter(lambda w: max(w) > 0.01),
       error=st.sampled_from(ERRORS), seed=st.integers(0, 2**16))
def test_property_random_targets_and_weights(rv, p, w, error, seed):
    robot = _UR5
    q = robot.random_configurations(1, rng=seed)[0]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = exp_so3(np.array(rv)), p
    w = np.where(np.array(w) < 0.01, 0.0, w)
    task = FrameTask(T, error=error, weights=w)
    e, J = task.evaluate(robot, q)
    kept = w[w > 0]
    e1, _ = FrameTask(T, error=error).evaluate(robot, q)
    np.testing.assert_allclose(e, kept * e1[w > 0], rtol=1e-13, atol=1e-15)
    e_g, _ = task.evaluate(robot, q, jacobian="geometric")
    np.testing.assert_array_equal(e, e_g)
    d = np.random.default_rng(seed).normal(size=6)
    h = 1e-6
    b = task.bind(robot)
    de = (b.evaluate(q + h * d)[0] - b.evaluate(q - h * d)[0]) / (2 * h)
    np.testing.assert_allclose(-J @ d, de, atol=1e-5 * max(1.0, np.abs(J).max()))
    pos, rot = task.errors(robot, q)
    assert pos >= 0 and 0 <= rot <= math.pi * math.sqrt(3) + 1e-12  # Euler subsets: a norm
    task.target = robot.fk(q)
    np.testing.assert_allclose(task.evaluate(robot, q)[0], 0.0, atol=1e-9)
    assert task.reached(robot, q, tol_p=1e-9, tol_r=1e-6)


class HeightTask(optik.Task):
    """A toy task written from scratch: the height of the tip toward h."""

    def __init__(self, h):
        super().__init__()
        self.h = np.array([float(h)])

    def _structure(self, robot):
        return ()

    def _raw_weights(self, robot):
        return np.ones(1)

    def _parameter_specs(self, robot):
        return [("h", (1, 1))]

    def _parameter_values(self, robot):
        return [self.h]

    def _expressions(self, robot, params, jacobian):
        return optik.tasks.Expressions(params[0] - robot.fk_expr()[2, 3])


def test_a_new_task_kind_gets_everything_from_the_base(bots):
    robot = bots["ur5"]
    q = robot.random_configurations(1, rng=0)[0]
    task = HeightTask(0.3)
    check_exact(task, robot, q)
    e, J = task.evaluate(robot, q)
    np.testing.assert_allclose(e, [0.3 - robot.fk(q)[2, 3]], atol=1e-14)
    np.testing.assert_allclose(J, robot.jacobian(q)[2:3], atol=1e-12)  # dz/dq
    np.testing.assert_array_equal(task.evaluate(robot, q, jacobian="geometric")[1], J)
    H, c = task.qp_objective(robot, q)
    np.testing.assert_allclose(H, J.T @ J, atol=1e-14)
    np.testing.assert_allclose(c, -J.T @ e, atol=1e-14)
    x = ca.SX.sym("x", 6)
    assert task.symbolic(robot, x)[0].shape == (1, 1)
