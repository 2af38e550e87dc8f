"""The lecture notes (the specification of optik's classical part, ../shared/seeds), line by line.

Each test recomputes a formula or a number of the notes by hand in numpy and compares it
with optik: the textbook Newton iteration at singular starts (notes 000, RRP tests 2 and 3),
the step size gamma (notes 003), the tolerances, the closed forms of the offset elbow arm, the
PUMA-type arm and the RexArm under the documented angle conventions, and the UR10 pose table.
"""

import functools
import math
import runpy
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import optik
from optik import robots

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
RRP_TARGET = np.array([1.0, 1.0, 1.0])  # notes 000: p_d = (1, 1, 1), d1 = 0.5


@functools.cache
def example(stem: str) -> types.SimpleNamespace:
    """The functions and tables of ``examples/<stem>.py`` (its ``main`` not run)."""
    pytest.importorskip("matplotlib")
    sys.path.insert(0, str(EXAMPLES))
    try:
        return types.SimpleNamespace(**runpy.run_path(str(EXAMPLES / f"{stem}.py"),
                                                      run_name=f"example_{stem}"))
    finally:
        sys.path.remove(str(EXAMPLES))


@pytest.fixture(scope="module")
def rrp():
    return robots.load("rrp_polar")


@pytest.fixture(scope="module")
def arm5():
    return robots.load("planar_nr", n=5)


def _rrp_jacobian(q, d1=0.5):
    """The RRP Jacobian by hand from p = (q3 c2 c1, q3 c2 s1, d1 + q3 s2)."""
    q1, q2, q3 = q
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    return np.array([[-q3 * c2 * s1, -q3 * s2 * c1, c2 * c1],
                     [q3 * c2 * c1, -q3 * s2 * s1, c2 * s1],
                     [0.0, q3 * c2, s2]])


# ---------------------------------------------------------------------- Newton, notes 000
def test_newton_plain_inverse_regular_start_is_the_textbook_iteration(rrp):
    q = np.array([0.0, 0.0, 1.0])  # test 1
    res = optik.solve(rrp, RRP_TARGET, method="newton", q0=q, inverse="inverse", tol=1e-5,
                      tol_q=1e-6, max_iter=15)
    for k in range(res.iterations):  # every iterate = q + J^-1 (p_d - f(q)), by hand
        e = RRP_TARGET - rrp.fk(q)[:3, 3]
        q = q + np.linalg.solve(_rrp_jacobian(q), e)
        np.testing.assert_allclose(res.history.q[k + 1], q, atol=1e-12)
    assert res.status == "converged" and res.iterations == 5  # the notes' 5 iterations
    np.testing.assert_allclose(res.q, [0.7854, 0.3398, 1.5], atol=1e-4)  # q*
    assert len(res.info["singularity_history"]) == 5 and res.info["det"] > 0.1


def test_newton_plain_inverse_at_the_double_singular_start_is_singular(rrp):
    """Test 3, q0 = (0, pi/2, 0): J has two zero columns; J^-1 does not exist (NaN in Matlab)."""
    q0 = np.array([0.0, math.pi / 2, 0.0])
    assert abs(np.linalg.det(_rrp_jacobian(q0))) == 0.0
    res = optik.solve(rrp, RRP_TARGET, method="newton", q0=q0, inverse="inverse", tol=1e-5,
                      tol_q=1e-6, max_iter=15)
    assert res.status == "singular" and res.iterations == 0 and not res.success
    assert res.info["singular_at"] == 0 and res.info["det"] == 0.0
    assert res.info["step_norm"] == math.inf
    assert np.isfinite(res.q).all() and np.allclose(res.q, q0)  # never NaN
    # the default ('auto') takes the pseudo-inverse step instead: not the textbook iteration
    auto = optik.solve(rrp, RRP_TARGET, method="newton", q0=q0, tol=1e-5, tol_q=1e-6,
                       max_iter=15)
    assert auto.iterations >= 1 and auto.status != "singular"


def test_newton_plain_inverse_at_the_singular_start_explodes(rrp):
    """Test 2, q0 = (-pi/4, pi/2, 1): c2 = 6e-17, det J ~ 1e-16, a step of ~1e16: diverged."""
    q0 = np.array([-math.pi / 4, math.pi / 2, 1.0])
    np.testing.assert_allclose(rrp.jacobian(q0)[:3], _rrp_jacobian(q0), atol=1e-15)
    # the step is decided by entries of rounding size (c2 = cos(pi/2) = 6e-17): take optik's J
    J = rrp.jacobian(q0)[:3]
    step = np.linalg.solve(J, RRP_TARGET - rrp.fk(q0)[:3, 3])
    res = optik.solve(rrp, RRP_TARGET, method="newton", q0=q0, inverse="inverse", tol=1e-5,
                      tol_q=1e-6, max_iter=15)
    assert res.status == "diverged" and res.info["diverged_at"] == 0
    assert math.isclose(res.info["rejected_step_norm"], np.linalg.norm(step), rel_tol=1e-6)
    assert res.info["rejected_step_norm"] > 1e15
    assert math.isclose(res.info["det"], abs(np.linalg.det(J)), rel_tol=1e-6)
    assert res.info["det"] < 1e-15 and np.isfinite(res.q).all()
    # with the notes' check |det J| <= 1e-4 it stops before the step
    chk = optik.solve(rrp, RRP_TARGET, method="newton", q0=q0, inverse="inverse",
                      singular_tol=1e-4, max_iter=15)
    assert chk.status == "singular" and chk.iterations == 0


def test_newton_inverse_option_is_checked(rrp, arm5):
    with pytest.raises(optik.InvalidOptionError, match="inverse"):
        optik.solve(rrp, RRP_TARGET, method="newton", inverse="lu")
    with pytest.raises(optik.InvalidOptionError, match="square"):
        optik.solve(arm5, [0.6, 0.5], method="newton", inverse="inverse")
    for bad in (0, -1, float("nan"), "half"):
        with pytest.raises(optik.InvalidOptionError, match="gamma"):
            optik.solve(rrp, RRP_TARGET, method="newton", gamma=bad)


# ---------------------------------------------------------------------- step gamma, notes 003
def test_newton_step_gamma_on_the_five_link_arm(arm5):
    """q_{n+1} = q_n + alpha J^T (J J^T)^-1 dx with alpha = 0.5 (the 5-link case study)."""
    q = np.full(5, math.radians(20))
    A = np.array([0.6, 0.5])
    res = optik.solve(arm5, A, method="newton", q0=q, inverse="pinv", gamma=0.5,
                      max_iter=100)
    for k in range(3):
        J = arm5.jacobian(q)[:2]
        q = q + 0.5 * J.T @ np.linalg.solve(J @ J.T, A - arm5.fk(q)[:2, 3])
        np.testing.assert_allclose(res.history.q[k + 1], q, atol=1e-12)
    assert res.status == "converged" and res.iterations == 19
    full = optik.solve(arm5, A, method="newton", q0=np.full(5, math.radians(20)),
                       inverse="pinv", max_iter=100)
    assert full.status == "converged" and full.iterations < res.iterations
    np.testing.assert_allclose(res.info["step_norms"][0],
                               0.5 * np.linalg.norm(full.history.q[1] - full.history.q[0]),
                               rtol=1e-12)


# ---------------------------------------------------------------------- tolerances, notes 000
def test_every_method_has_a_position_and_an_orientation_tolerance():
    """'Cartesian error (possibly separate for position and orientation)': tol and tol_angle."""
    for name in optik.solvers.method_names():
        opts = optik.method_options(name)
        assert "tol" in opts and "tol_angle" in opts, name
        docs = {o.name: o.doc for o in optik.solvers.get(name).options}
        assert "[m]" in docs["tol"] and "[rad]" in docs["tol_angle"], (name, docs["tol"])


def test_separate_tolerances_decide_success():
    """A tight tol_angle with a loose tol needs more iterations, and the reverse."""
    ur5 = robots.load("ur5")
    q = np.array([0.3, -1.2, 1.1, -0.4, 1.2, 0.3])
    T = ur5.fk(q)
    q0 = q + 0.2
    for method in ("newton", "dls", "hybrid"):
        loose = optik.solve(ur5, T, method=method, q0=q0, tol=1e-2, tol_angle=1e-2)
        ang = optik.solve(ur5, T, method=method, q0=q0, tol=1e-2, tol_angle=1e-11)
        pos = optik.solve(ur5, T, method=method, q0=q0, tol=1e-11, tol_angle=1e-2)
        for r, (tp, ta) in ((loose, (1e-2, 1e-2)), (ang, (1e-2, 1e-11)), (pos, (1e-11, 1e-2))):
            assert r.success and r.position_error <= tp and r.orientation_error <= ta, method
        assert ang.iterations > loose.iterations and pos.iterations > loose.iterations, method
    # the closed form's FK check takes the two tolerances too (its errors are ~3e-16)
    ok = optik.solve(ur5, T, method="analytic", tol=1e-9, tol_angle=1e-9)
    ang = optik.solve(ur5, T, method="analytic", tol=1e-9, tol_angle=1e-30)
    pos = optik.solve(ur5, T, method="analytic", tol=1e-30, tol_angle=1e-9)
    assert ok.success and ok.orientation_error > 1e-30 and ok.position_error > 1e-30
    assert not ang.success and not pos.success and ang.info.get("fk_check_failed")


# ---------------------------------------------------------------------- closed forms, conventions
def _wrap(x):
    return (np.asarray(x, dtype=float) + math.pi) % (2 * math.pi) - math.pi


def _match(sols, q):
    """The optik solution nearest to ``q`` (angles modulo 2 pi) and its distance."""
    d = [float(np.abs(_wrap(s.q - q)).max()) for s in sols]
    i = int(np.argmin(d))
    return sols[i], d[i]


def _spong_elbow(pc, d1, a2, a3, d_notes):
    """The notes' (Spong's) elbow arm with shoulder offset: 4 solutions by hand, labelled.

    The notes write Spong's two-argument arctangent ``A tan(x, y) = atan2(y, x)``.
    """
    xc, yc, zc = pc
    r2 = xc * xc + yc * yc
    phi = math.atan2(yc, xc)  # A tan(x_c, y_c)
    right = phi - math.atan2(d_notes, math.sqrt(r2 - d_notes ** 2))  # alpha = A tan(sqrt, d)
    left = phi + math.atan2(-d_notes, -math.sqrt(r2 - d_notes ** 2))  # + A tan(-sqrt, -d)
    out = []
    for arm, th1 in (("right", right), ("left", left)):
        u = xc * math.cos(th1) + yc * math.sin(th1)  # reach in the arm's plane (signed)
        s = zc - d1
        D = (u * u + s * s - a2 * a2 - a3 * a3) / (2 * a2 * a3)
        for sg in (1.0, -1.0):
            th3 = math.atan2(sg * math.sqrt(1 - D * D), D)
            th2 = math.atan2(s, u) - math.atan2(a3 * math.sin(th3), a2 + a3 * math.cos(th3))
            out.append((arm, np.array([th1, th2, th3])))
    return out


@pytest.mark.parametrize("d", [0.2, -0.2, 0.35])
def test_notes_elbow_offset_formulas_reproduce_optik(d):
    """Notes 000 'EX 3': theta1 = phi - alpha (right arm) and its mirror, with d_notes = -d."""
    robot = robots.load("elbow_offset", d=d)
    rng = np.random.default_rng(4)
    for q in robot.random_configurations(6, rng=rng):
        pc = robot.fk(q)[:3, 3]
        sols = optik.solve_all(robot, pc, method="analytic")
        assert len(sols) == 4
        for arm, qn in _spong_elbow(pc, 0.5, 1.0, 1.0, d_notes=-d):
            s, dist = _match(sols, qn)
            assert dist < 1e-9, (arm, qn, [x.q for x in sols])
            side = s.label.split(",")[0]
            # the notes name the side by the formula, optik by the geometry
            expect = ("shoulder right" if d > 0 else "shoulder left") if arm == "right" else (
                "shoulder left" if d > 0 else "shoulder right")
            assert side == expect, (d, arm, s.label)
        # with the notes' d taken as optik's d the formulas miss (the issue's 0.2-0.4 rad)
        wrong = _spong_elbow(pc, 0.5, 1.0, 1.0, d_notes=d)
        assert min(_match(sols, qn)[1] for _, qn in wrong) > 0.05


def test_notes_puma_shoulder_formulas_reproduce_optik():
    """Notes 001 'Case 2': theta1 = atan2(p_y, p_x) - atan2(d1, sqrt(r^2 - d1^2)), d1 = -d3."""
    robot = robots.load("puma560")
    d1 = -0.15005  # Lynch & Park's offset is optik's -d3
    rng = np.random.default_rng(6)
    for q in robot.random_configurations(8, rng=rng):
        T = robot.fk(q)
        pw = T[:3, 3]  # d6 = 0: the tip is the wrist centre
        sols = optik.solve_all(robot, T, method="analytic")
        px, py = pw[0], pw[1]
        u = math.sqrt(px * px + py * py - d1 * d1)
        first = math.atan2(py, px) - math.atan2(d1, u)
        second = math.pi + math.atan2(py, px) + math.atan2(d1, u)
        printed = math.pi + math.atan2(py, px) + math.atan2(-u, d1)  # as the notes print it
        by_q1 = {}
        for s in sols:
            by_q1.setdefault(round(float(_wrap(s.q[0])), 9), set()).add(s.label.split(",")[0])
        q1s = np.array(sorted(by_q1))
        for th1, side in ((first, "shoulder right"), (second, "shoulder left")):
            k = int(np.argmin(np.abs(_wrap(q1s - th1))))
            assert abs(_wrap(q1s[k] - th1)) < 1e-9 and by_q1[q1s[k]] == {side}
        assert np.min(np.abs(_wrap(q1s - printed))) > 0.1  # not a solution: ...
        assert abs(abs(_wrap(printed - second)) - math.pi / 2) < 1e-9


def test_notes_rexarm_formulas_reproduce_optik():
    """Notes 003: theta1 = atan2(y, x), cos theta3 = ..., theta2 = pi/2 - beta -/+ psi, ...

    The formulas are those of ``examples/14_closed_forms_notes.py`` (``rexarm_notes``)."""
    robot = robots.load("rexarm4")
    params = robot.model.meta["params"]
    assert [params[k] for k in ("l1", "l2", "l3", "l4")] == [0.12, 0.1, 0.1, 0.11]
    notes = example("14_closed_forms_notes")
    rng = np.random.default_rng(1)
    seen = set()
    for q in robot.random_configurations(12, rng=rng):
        T = robot.fk(q)
        phi, dr, branches = notes.rexarm_notes(robot, T)
        sols = optik.solve_all(robot, T[:3, 3], method="analytic", phi=phi)
        for notes_up, _, q_mapped in branches:
            s, dist = _match(sols, q_mapped)
            assert dist < 1e-9 and s.label.startswith("base facing the target")
            optik_up = s.label.endswith("elbow up")
            assert optik_up == (notes_up == (dr > 0))  # names agree in front of the base axis
            seen.add(dr > 0)
    assert seen == {True, False}  # both cases were met


# ---------------------------------------------------------------------- the UR10 table, notes 000
def test_notes_ur10_table_is_the_manual_table_and_optik_labels_it():
    """The table and the label mapping of ``examples/04_ur10_closed_form.py``."""
    ur10 = example("04_ur10_closed_form")
    manual, cb3, e = (robots.load(n) for n in ("ur10_manual", "ur10", "ur10e"))
    Q = np.array([q for _, q in ur10.NOTES])
    spread = {r.name: max(float(np.abs(r.fk(q) - r.fk(Q[3])).max()) for q in Q)
              for r in (manual, cb3, e)}
    assert spread["ur10_manual"] < 5e-5  # one pose, to the table's 4 decimals
    assert spread["ur10"] > 5e-4 and spread["ur10e"] > 5e-3  # not on the other tables
    T = manual.fk(np.array([math.pi / 3, -2 * math.pi / 3, math.pi / 6, 0, math.pi / 2, 0]))
    np.testing.assert_allclose(T[:3, 3], [0.23727, 0.08316, 1.31241], atol=1e-5)
    sols = optik.solve_all(manual, T, method="analytic")
    assert len(sols) == 8
    for name, q in ur10.NOTES:
        s, dist = _match(sols, np.array(q))
        assert dist < 1e-4  # the 4 printed decimals
        assert s.label == ur10.optik_label(name), (name, s.label)


def test_ur10_tables_are_ur_published_ones():
    """CB3 (UR's article, Corke's toolbox) and e-Series, written here independently."""
    alpha = [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0]
    tables = {"ur10": ([0, -0.612, -0.5723, 0, 0, 0], [0.1273, 0, 0, 0.163941, 0.1157, 0.0922]),
              "ur10e": ([0, -0.6127, -0.57155, 0, 0, 0],
                        [0.1807, 0, 0, 0.17415, 0.11985, 0.11655]),
              "ur10_manual": ([0, -0.6127, -0.5716, 0, 0, 0],
                              [0.118, 0, 0, 0.1639, 0.1157, 0.0922])}
    rng = np.random.default_rng(2)
    for name, (a, d) in tables.items():
        mine = optik.Robot.from_dh(a=a, d=d, alpha=alpha, compile=False)
        built = robots.load(name)
        for q in built.random_configurations(5, rng=rng):
            np.testing.assert_allclose(built.fk(q), mine.fk(q), atol=1e-14)
        assert optik.solvers.analytic.structure_of(built) == "ur_6r"


# ---------------------------------------------------------------------- product of exponentials
def _space_screws(robot):
    """``S`` (6, n) of a robot from its world Jacobian at home: ``S_i = (w_i, J_v,i - w_i x p)``."""
    q0 = np.zeros(robot.dof)
    J, p = robot.jacobian(q0), robot.fk(q0)[:3, 3]
    w, Jv = J[3:], J[:3]
    return np.vstack([w, Jv - np.cross(w.T, p).T])


@pytest.mark.parametrize("name", ["planar2r", "rrp_polar", "elbow_offset", "puma560", "ur10",
                                  "panda"])
def test_from_screws_equals_the_dh_form_of_the_same_arm(name):
    dh = robots.load(name)
    poe = optik.Robot.from_screws(_space_screws(dh), dh.fk(np.zeros(dh.dof)), name=f"poe_{name}",
                                  lower=dh.lower, upper=dh.upper)
    assert poe.dof == dh.dof and poe.tip == "tip"
    assert list(poe.revolute) == list(dh.revolute)
    rng = np.random.default_rng(9)
    for q in dh.random_configurations(10, rng=rng):
        np.testing.assert_allclose(poe.fk(q), dh.fk(q), atol=1e-12)
        np.testing.assert_allclose(poe.jacobian(q), dh.jacobian(q), atol=1e-12)
        np.testing.assert_allclose(poe.jacobian(q, reference="local"),
                                   dh.jacobian(q, reference="local"), atol=1e-12)


def test_from_screws_is_the_product_of_exponentials_and_lynch_parks_2r():
    """The notes' 2R (L1 = L2 = 1, Lynch & Park Fig. 6.8), written as screws by hand."""
    S = np.array([[0, 0, 1, 0, 0, 0], [0, 0, 1, 0, -1, 0]], dtype=float).T  # (w, v) columns
    M = np.eye(4)
    M[0, 3] = 2.0
    arm = optik.Robot.from_screws(S, M)
    dh = robots.load("planar2r")

    def expm(s, t):  # exp([S] t) by hand (Rodrigues), w unit, v = -w x r
        w, v = s[:3], s[3:]
        K = optik.spatial.skew(w)
        R = np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K
        G = np.eye(3) * t + (1 - math.cos(t)) * K + (t - math.sin(t)) * K @ K
        return optik.spatial.make_transform(R, G @ v)

    for q in ([0.3, 0.9], [-1.2, 2.5], [math.radians(30), math.radians(90)]):
        T = expm(S[:, 0], q[0]) @ expm(S[:, 1], q[1]) @ M
        np.testing.assert_allclose(arm.fk(q), T, atol=1e-14)
        np.testing.assert_allclose(arm.fk(q), dh.fk(q), atol=1e-14)
    # the notes' Newton-Raphson step on the body twist: (0, 30) deg -> (34.23, 79.18) deg
    goal = arm.fk(np.radians([30.0, 90.0]))
    res = optik.solve(arm, goal, method="newton", q0=np.radians([0.0, 30.0]), error="body_twist",
                      weights=[1, 1, 0, 0, 0, 1], max_iter=1)
    np.testing.assert_allclose(np.degrees(res.history.q[1]), [34.23, 79.18], atol=0.01)


def test_from_screws_refuses_what_is_not_a_chain_of_joints():
    M = np.eye(4)
    good = np.array([0, 0, 1, 0, 0, 0], dtype=float)
    for S, match in ((np.zeros((5, 2)), "screw axes"), ([[0, 0, 2, 0, 0, 0]], "unit w"),
                     ([[0, 0, 1, 0, 0, 0.1]], "pitch"), ([[0, 0, 0, 0, 2, 0]], "unit v"),
                     ([[0, 0, 1, 0, 0, float("nan")]], "finite"), ("abc", "numeric")):
        with pytest.raises(optik.InvalidInputError, match=match):
            optik.Robot.from_screws(S, M)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(optik.InvalidInputError, match="rigid"):
        optik.Robot.from_screws(good, bad)
    with pytest.raises(optik.InvalidInputError, match="joint_names"):
        optik.Robot.from_screws(good, M, joint_names=["a", "b"])
    with pytest.raises(optik.InvalidInputError, match="lower"):
        optik.Robot.from_screws(good, M, lower=[1.0], upper=[0.0])
    one = optik.Robot.from_screws(good, M)  # a single (6,) screw
    assert one.dof == 1
