"""Collision-free IK in ``method="nlp"``: one smooth minimum-distance row, coal's verdict.

Every success is re-checked with ``robot.distances`` (every pair, coal, on the given
geometry) and by FK; the row's structure is built once and its values (margin, influence,
the obstacles' poses and sizes) are parameters.
"""

import math

import numpy as np
import pytest

import optik
from optik.geometry import Box, Capsule, Cylinder, Mesh, Plane, Sphere
from optik.solvers import nlp as nlp_method
from optik.solvers.nlp_collision import MinimumDistance

from .conftest import erd_robots_dir
from .test_collision_ik import TOL, assert_collision_free, free_targets, panda

ROBOTS = erd_robots_dir()
pytestmark = [
    pytest.mark.skipif(ROBOTS is None, reason="example-robot-data not installed"),
]


@pytest.fixture(scope="module")
def robot():
    return panda()


def small_scene(x=0.65):
    """A floor and a table: few rows, a program that builds in a second."""
    return optik.Scene([Plane(offset=0.0, allow=["panda_link0", "panda_link1"], name="floor"),
                        Box([0.8, 1.2, 0.05], [x, 0.0, 0.175], name="table")])


def check_answer(robot, scene, T, res, margin, self_collision=True):
    """An independent check of a claimed success: FK, limits, coal on every pair."""
    Tq = robot.fk(res.q)
    assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
    assert optik.spatial.angle_between(Tq[:3, :3], T[:3, :3]) <= 1e-5
    assert robot.within_limits(res.q)
    d = assert_collision_free(robot, scene, res.q, margin, self_collision)
    assert math.isclose(res.info["min_distance"], d.min_distance, abs_tol=1e-9)


def test_nlp_enforces_it_and_every_success_is_collision_free_by_coal(robot):
    scene = small_scene()
    _, T, S = free_targets(robot, scene, 4, seed=5)
    ok = 0
    for i in range(len(T)):
        res = optik.solve(robot, T[i], method="nlp", q0=S[i], scene=scene, margin=0.01,
                          self_collision=False, restarts=5)
        assert res.info["margin"] == 0.01 and "closest" in res.info
        if res.success:
            ok += 1
            check_answer(robot, scene, T[i], res, 0.01, self_collision=False)
    assert ok >= 3
    assert "nlp" in optik.solvers.collision.enforcing_methods()


def _colliding_elbow(robot, scene, rng):
    """A configuration whose hand is free but whose arm is in the table (a target reached
    in collision: the answer must move along the self-motion)."""
    for _ in range(20000):
        q = robot.random_configurations(1, rng=rng)[0]
        d = robot.distances(q, scene, self_collision=False)
        hand = [k for k, (a, _) in enumerate(d.pairs) if a.startswith(("panda_hand",
                                                                         "panda_left",
                                                                         "panda_right",
                                                                         "panda_link7"))]
        if d.min_distance < -0.005 and d.distance[hand].min() > 0.05:
            return q
    raise AssertionError("no such configuration")


def test_a_target_reached_in_collision_is_left_for_a_free_answer(robot):
    scene = small_scene()
    q = _colliding_elbow(robot, scene, np.random.default_rng(2))
    T = robot.fk(q)
    plain = optik.solve(robot, T, method="nlp", q0=q)
    assert plain.success and robot.distances(plain.q, scene, self_collision=False
                                             ).min_distance < 0  # the start itself
    res = optik.solve(robot, T, method="nlp", q0=q, scene=scene, margin=0.01,
                      self_collision=False, restarts=10)
    if res.success:
        check_answer(robot, scene, T, res, 0.01, self_collision=False)
    else:  # an honest verdict with the evidence
        assert res.status in (optik.Status.INFEASIBLE, optik.Status.STALLED)
        assert res.info["min_distance"] < 0.01 and res.info["closest"]


def test_the_program_is_built_once_margin_influence_and_poses_are_parameters(robot):
    _, T, S = free_targets(robot, small_scene(), 2, seed=9)
    optik.solve(robot, T[0], method="nlp", q0=S[0], scene=small_scene(), margin=0.01,
                self_collision=False)
    before = len(list(nlp_method._programs))
    for scene, margin, influence in ((small_scene(0.7), 0.02, 0.01),
                                     (small_scene(0.6), 0.0, 0.05)):
        res = optik.solve(robot, T[1], method="nlp", q0=S[1], scene=scene, margin=margin,
                          influence=influence, self_collision=False, restarts=3)
        if res.success:
            check_answer(robot, scene, T[1], res, margin, self_collision=False)
    assert len(list(nlp_method._programs)) == before
    # a new kind of object is a new structure
    a = MinimumDistance(optik.collision.CollisionCheck(robot, small_scene(),
                                                       self_collision=False))
    b = MinimumDistance(optik.collision.CollisionCheck(robot, [Sphere(0.1, [0.5, 0, 0.5])],
                                                       self_collision=False))
    assert a.structure() != b.structure()
    assert a.structure() == MinimumDistance(optik.collision.CollisionCheck(
        robot, small_scene(0.3), self_collision=False, margin=0.05)).structure()


def test_the_rows_are_those_of_the_approximation(robot):
    """The symbolic rows with the obstacles as parameters equal ApproximateDistances."""
    import casadi as ca

    scene = optik.Scene([
        Plane(normal=[0, 0.2, 1], offset=0.01, allow=["panda_link0", "panda_link1"]),
        Box([0.3, 0.4, 0.05], optik.spatial.make_transform(optik.spatial.exp_so3([0.1, 0.2,
                                                                                0.3]),
                                                         [0.5, 0.1, 0.3])),
        Sphere(0.07, center=[0.45, -0.35, 0.55]),
        Capsule(0.04, 0.6, optik.spatial.make_transform(optik.spatial.exp_so3([0.5, 0, 0]),
                                                        [-0.35, -0.35, 0.5])),
        Cylinder(0.05, 0.4, optik.spatial.make_transform(optik.spatial.exp_so3([0, 0.4, 0]),
                                                         [0.1, -0.6, 0.45]))])
    check = optik.collision.CollisionCheck(robot, scene)
    m = MinimumDistance(check)
    q = ca.SX.sym("q", robot.dof)
    p = ca.SX.sym("p", m.n_params)
    f = ca.Function("rows", [q, p], [m.rows(robot, q, p)])
    for qv in robot.random_configurations(5, rng=3):
        got = np.asarray(f(qv, m.parameters())).ravel()
        assert np.allclose(got, check.approximate()(qv), atol=1e-12)


def test_every_solution_colliding_is_infeasible_with_the_evidence(robot):
    q = np.array([0.0, 0.2, 0.0, -2.0, 0.0, 2.2, 0.8])
    T = robot.fk(q)
    box = Box([0.3, 0.3, 0.3], T[:3, 3], name="around_the_hand")
    res = optik.solve(robot, T, method="nlp", q0=q, scene=[box], margin=0.0,
                      self_collision=False, restarts=3)
    assert not res.success and res.status is optik.Status.INFEASIBLE
    assert "every solution collides" in res.message and "around_the_hand" in res.message
    # the evidence, checked with coal: at the start (a solution of the target) the hand's
    # pair is in the box, and so at every solution (the hand is fixed by the pose)
    d, (link, obj) = res.info["fixed_clearance"], res.info["fixed_pair"]
    assert d < 0 and obj == "around_the_hand"
    exact = robot.distances(q, [box], self_collision=False)
    k = exact.pairs.index((link, obj))
    assert math.isclose(exact.distance[k], d, abs_tol=1e-6)


def test_nlp_in_the_batch_and_bad_influence(robot):
    scene = small_scene()
    _, T, S = free_targets(robot, scene, 2, seed=21)
    b = optik.solve_batch(robot, T, q0=S, method="nlp", scene=scene, margin=0.01,
                          self_collision=False, restarts=3)
    for i in range(len(T)):
        if b.success[i]:
            assert robot.distances(b.q[i], scene, self_collision=False).min_distance >= \
                0.01 - TOL
    for bad in (0.0, -0.01, math.nan, "1cm"):
        with pytest.raises(optik.InvalidOptionError) as e:
            optik.solve(robot, T[0], method="nlp", scene=scene, influence=bad)
        assert e.value.option == "influence"


def _solve_all_free(robot, scene, n, seed):
    """n targets from free configurations, 20 restarts each: the successes, each checked."""
    _, T, S = free_targets(robot, scene, n, seed=seed)
    ok = 0
    for i in range(len(T)):
        res = optik.solve(robot, T[i], method="nlp", q0=S[i], scene=scene, margin=0.01,
                          restarts=20)
        if res.success:
            ok += 1
            check_answer(robot, scene, T[i], res, 0.01)
    return ok


@pytest.mark.slow
def test_nlp_on_the_full_panda_scene_with_self_pairs():
    from .test_collision_ik import table_scene

    assert _solve_all_free(panda(), table_scene(), 10, 41) >= 9


@pytest.mark.slow
def test_nlp_on_the_mesh_robot_is_conservative():
    """panda.urdf (meshes): no claimed success collides with the meshes per coal."""
    assert _solve_all_free(panda("panda.urdf"), small_scene(), 6, 43) >= 5


# ------------------------------------------------------------------------- solve_all
def _ur5_with_balls():
    ur5 = optik.robots.load("ur5")
    for f in ur5.frames[1:]:
        ur5.collision.add(f, Sphere(0.06))
    return ur5


def test_closed_form_solutions_are_judged_by_coal_with_the_evidence():
    ur5 = _ur5_with_balls()
    q = np.array([0.3, -1.2, 1.4, -1.5, -1.4, 0.2])
    T = ur5.fk(q)
    plain = optik.solve_all(ur5, T, method="analytic")
    elbows = [ur5.fk(s.q, "link3")[:3, 3] for s in plain]
    scene = [Sphere(0.05, center=elbows[2], name="post")]  # in some elbows' way
    sols = optik.solve_all(ur5, T, method="analytic", scene=scene, self_collision=False)
    assert len(sols) == len(plain) == 8
    n_free = 0
    for s in sols:
        d = ur5.distances(s.q, scene, self_collision=False).min_distance
        assert s.success == (d >= -TOL and s.within_limits)
        assert math.isclose(s.info["min_distance"], d, abs_tol=1e-9)
        n_free += s.success
    assert 0 < n_free < 8
    kept = optik.solve_all(ur5, T, method="analytic", scene=scene, self_collision=False,
                           limits="filter")
    assert len(kept) == n_free and all(s.success for s in kept)
    # one solve: the free solution nearest to q0, even from a colliding q0
    bad = next(s for s in sols if not s.success)
    one = optik.solve(ur5, T, method="analytic", q0=bad.q, scene=scene, self_collision=False)
    assert one.success and ur5.distances(one.q, scene, self_collision=False).min_distance >= 0
    # the tool in an obstacle: every closed-form solution collides, each says so
    box = [Box([0.2, 0.2, 0.2], T[:3, 3], name="around_the_tool")]
    every = optik.solve_all(ur5, T, method="analytic", scene=box, self_collision=False)
    assert every and all(not s.success and s.status is optik.Status.INFEASIBLE
                         and s.info["min_distance"] < 0 for s in every)
    assert "every closed-form solution collides" in every[0].message
    best = optik.solve(ur5, T, method="analytic", scene=box, self_collision=False)
    assert best.status is optik.Status.INFEASIBLE
    batch = optik.solve_batch(ur5, T[None], method="analytic", scene=scene,
                              self_collision=False)
    assert batch.success[0]


def test_solve_all_nlp_with_a_scene_keeps_the_free_solutions(robot):
    scene = small_scene()
    _, T, _ = free_targets(robot, scene, 1, seed=23)
    sols = optik.solve_all(robot, T[0], method="nlp", scene=scene, margin=0.01,
                           self_collision=False, restarts=4)
    assert sols
    for s in sols:
        assert s.success
        check_answer(robot, scene, T[0], s, 0.01, self_collision=False)


# ------------------------------------------------------- the row in C (the compiled SQP loop)
def _program(robot, scene, margin, influence, *, compiled=True, self_collision=True,
             plugin="sqp"):
    """NLPProblem of the minimum-distance row and a pose target, compiled (``compiled=False``:
    the symbolic row in the generated code, as before the row in C)."""
    from optik.solvers import nlp_collision
    from optik.solvers.nlp_problem import NLPProblem

    check = optik.collision.CollisionCheck(robot, scene, self_collision=self_collision,
                                           margin=margin)
    mind = MinimumDistance(check, influence=influence)
    before = nlp_collision.COMPILED_ROW
    nlp_collision.COMPILED_ROW = compiled
    try:
        prob = NLPProblem(robot, [mind], target=np.eye(4), plugin=plugin, codegen=True)
    finally:
        nlp_collision.COMPILED_ROW = before
    return prob, mind


def _crate_scene(shift=(0.0, 0.0, 0.0)):
    """Every primitive kind and a mesh, each moved by ``shift`` [m]."""
    from .test_collision_ik import _cube

    s = np.asarray(shift, dtype=float)
    v, f = _cube(0.1)
    R = optik.spatial.exp_so3([0, 0, 0.3 + s[0]])
    return optik.Scene([
        Plane(offset=s[2], allow=["panda_link0", "panda_link1"], name="floor"),
        Box([0.8, 1.2, 0.05], np.array([0.65, 0.0, 0.175]) + s, name="table"),
        Box([0.4, 0.3, 0.02], optik.spatial.make_transform(R, np.array([0.5, 0.6, 0.5]) + s),
            name="board"),
        Sphere(0.07, center=np.array([0.45, -0.35, 0.55]) + s, name="ball"),
        Capsule(0.04, 0.6, np.array([-0.35, -0.35, 0.5]) + s, name="pole"),
        Cylinder(0.05, 0.4, optik.spatial.make_transform(optik.spatial.exp_so3([1.5, 0, 0]),
                                                         np.array([0.1, -0.6, 0.45]) + s),
                 name="pipe"),
        Mesh(vertices=v + np.array([0.3, 0.3, 0.6]), faces=f, name="crate")])


@pytest.mark.skipif(optik.build.backend() == "casadi", reason="needs a C compiler")
@pytest.mark.parametrize("plugin", ["sqp", "sqpmethod"])
def test_the_row_in_c_is_the_symbolic_row_value_and_gradient(robot, plugin):
    """The compiled loop's derivative function (the row from C, pairs culled by bounding
    balls) equals the symbolic program's (every one of the rows) to 1e-12, at configurations
    with rows near, inside and beyond the margin's reach, for every kind of obstacle (a mesh
    among them) and the self pairs; and another scene's values re-use the library."""
    scene = _crate_scene()
    prob, mind = _program(robot, scene, 0.01, 0.05, plugin=plugin)
    assert prob.evaluation == "c" and prob._row is not None, prob.c_row_note
    hook = prob._row
    T = robot.fk(np.full(7, 0.3))
    prob.update([mind], target=T)
    n = robot.dof
    rng = np.random.default_rng(7)
    Q = robot.random_configurations(60, rng=rng)
    active = penetrating = 0
    for q in Q:
        P = np.concatenate([q, prob._p, [100.0]])
        x = np.concatenate([q, rng.uniform(0, 0.1, 2 * prob.n_g)])  # slacks enter too
        f, gf, g, J = hook.derivatives(x, P)
        ref = prob._jac_fg(x, P)
        assert math.isclose(f, float(ref[0]), rel_tol=1e-13, abs_tol=1e-13)
        assert np.allclose(gf, np.asarray(ref[1]).ravel(), rtol=0, atol=1e-12)
        assert np.allclose(g, np.asarray(ref[2]).ravel(), rtol=0, atol=1e-12)
        assert np.allclose(J, np.asarray(ca_dense(ref[3])), rtol=0, atol=1e-12)
        d = mind.approx(q)
        active += bool((d < 0.06).any())
        penetrating += bool((d < 0.0).any())
        row = g[-1] - x[n + prob.n_g - 1] + x[-1]  # the row without its slacks
        assert row >= -1e-15 and (row > 1e-12) == bool((d < 0.06).any())
    assert active >= 20 and penetrating >= 5  # the samples cover the row's pieces
    # the obstacles moved, another margin and influence: values only, the same library
    moved = _crate_scene((0.03, -0.02, 0.01))
    check2 = optik.collision.CollisionCheck(robot, moved, margin=0.03)
    mind2 = MinimumDistance(check2, influence=0.02)
    assert mind2.structure() == mind.structure()
    prob.update([mind2], target=T)
    for q in Q[:10]:
        P = np.concatenate([q, prob._p, [100.0]])
        x = np.concatenate([q, np.zeros(2 * prob.n_g)])
        _, _, g, J = hook.derivatives(x, P)
        ref = prob._jac_fg(x, P)
        assert np.allclose(g, np.asarray(ref[2]).ravel(), rtol=0, atol=1e-12)
        assert np.allclose(J, ca_dense(ref[3]), rtol=0, atol=1e-12)


def ca_dense(m):
    import casadi as ca

    return np.asarray(ca.DM(m).full())


@pytest.mark.skipif(optik.build.backend() == "casadi", reason="needs a C compiler")
@pytest.mark.parametrize("plugin", ["sqp", "sqpmethod"])
def test_the_compiled_loop_with_the_row_in_c_takes_the_steps_of_the_symbolic_program(robot,
                                                                                     plugin):
    """The row in C (the compiled SQP loop; sqpmethod on externals) against the same plugin
    on the symbolic row's generated code (every ball row evaluated): the same status and q
    within 1e-9 from every seeded start (the loop: the same iterations); every answer that
    meets the row is collision-free per coal."""
    scene = small_scene()
    c_prob, mind = _program(robot, scene, 0.01, 0.01, self_collision=False, plugin=plugin)
    s_prob, _ = _program(robot, scene, 0.01, 0.01, compiled=False, self_collision=False,
                         plugin=plugin)
    assert c_prob.evaluation == "c" and c_prob._row is not None, c_prob.c_row_note
    assert s_prob.evaluation == "c" and s_prob._row is None
    _, T, S = free_targets(robot, scene, 6, seed=31)
    met = 0
    for i in range(len(T)):
        qc, sc = c_prob.solve(S[i], constraints=[mind], target=T[i])
        qs, ss = s_prob.solve(S[i], constraints=[mind], target=T[i])
        assert sc["return_status"] == ss["return_status"]
        assert np.abs(qc - qs).max() <= 1e-9
        # the compiled loop's QPs are exact: the same steps; qrqp's stopping iterations at
        # the 1e-10 tolerances can differ by a few (a dense Jacobian instead of a sparse one)
        assert abs(sc["iter_count"] - ss["iter_count"]) <= (0 if plugin == "sqp" else 4)
        if sc["violation"] <= 1e-9 and sc["slack"] <= 1e-9:
            met += 1
            assert robot.distances(qc, scene, self_collision=False).min_distance >= \
                0.01 - TOL
    assert met >= 2


@pytest.mark.skipif(optik.build.backend() == "casadi", reason="needs a C compiler")
@pytest.mark.parametrize("plugin", ["sqp", "sqpmethod"])
def test_solves_with_the_row_in_c_have_no_false_success(robot, plugin):
    """method="nlp" (its program compiled, the row in C) on a seeded scene with every
    primitive kind and self pairs: every claimed success is collision-free per coal (every
    pair), reaches the target and is within the limits; most targets are solved."""
    from .test_collision_ik import table_scene

    scene = table_scene()
    _, T, S = free_targets(robot, scene, 6, seed=47)
    optik.solve(robot, T[0], method="nlp", plugin=plugin, q0=S[0], scene=scene, margin=0.01)
    assert nlp_method.wait_compiled()
    ok = 0
    for i in range(len(T)):
        res = optik.solve(robot, T[i], method="nlp", plugin=plugin, q0=S[i], scene=scene,
                          margin=0.01, restarts=20)
        assert res.info["evaluation"] == "c"
        if res.success:
            ok += 1
            check_answer(robot, scene, T[i], res, 0.01)
    assert ok >= 5


_META = """int {f}_checkout(void); void {f}_release(int mem); void {f}_incref(void);
void {f}_decref(void); casadi_int {f}_n_in(void); casadi_int {f}_n_out(void);
casadi_real {f}_default_in(casadi_int i); const char* {f}_name_in(casadi_int i);
const char* {f}_name_out(casadi_int i); const casadi_int* {f}_sparsity_in(casadi_int i);
const casadi_int* {f}_sparsity_out(casadi_int i);
int {f}_work(casadi_int* a, casadi_int* r, casadi_int* iw, casadi_int* w);
int {f}_work_bytes(casadi_int* a, casadi_int* r, casadi_int* iw, casadi_int* w);
"""


@pytest.mark.parametrize("external", [False, True])
def test_the_row_in_c_compiles_without_warnings(tmp_path, external):
    """nlp_collision.c after a stub of its generated header (with and without CasADi's
    external API for its two functions), -Wall -Wextra -Werror."""
    import subprocess

    from optik.solvers.nlp_collision import compiled_row_c

    cc = optik.build.compiler()
    if cc is None:
        pytest.skip("no C compiler")
    stub = "\n".join([
        "typedef double casadi_real;", "typedef long long int casadi_int;",
        "#define CASADI_SYMBOL_EXPORT", *(_META.format(f=f) for f in ("stub_fg", "stub_jac")),
        "#define COLNLP_N 7", "#define COLNLP_NG 7", "#define COLNLP_ROW 6",
        "#define COLNLP_PAR 7", "#define COLNLP_COL 9", "#define COLNLP_FG stub_fg",
        "#define COLNLP_JAC stub_jac", "#define COLNLP_EXT_FG stub_col_fg",
        "#define COLNLP_EXT_JAC stub_col_jac", "#define COLNLP_BIND stub_col_bind",
        *(["#define COLNLP_EXTERNAL 1"] if external else []), ""])
    unit = tmp_path / "nlp_collision_unit.c"
    unit.write_text(stub + compiled_row_c())
    proc = subprocess.run([cc, "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-c", str(unit),
                           "-o", str(tmp_path / "row.o")], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stderr == ""


def test_fixed_clearance_is_the_exact_minimum_over_the_fixed_links(robot):
    """fixed_clearance (pairs pruned by bounding balls, boxes exactly) against coal on every
    pair of the links a pose fixes, at the configuration itself (where those links are at
    their target poses); with ``below`` only the pairs closer than that."""
    from optik.solvers.collision import fixed_clearance
    from optik.solvers.lm.collision import rigid_links

    from .test_collision_ik import table_scene

    scene = table_scene()
    check = optik.collision.CollisionCheck(robot, scene, margin=0.01)
    fixed = rigid_links(robot, robot.tip)
    close = 0
    for q in robot.random_configurations(80, rng=5):
        d = robot.distances(q, scene, self_collision=False)
        mine = [k for k, (a, _) in enumerate(d.pairs) if a in fixed]
        k = min(mine, key=lambda k: d.distance[k])
        got = fixed_clearance(check, robot.fk(q), None, fixed)
        assert got is not None and math.isclose(got[0], d.distance[k], abs_tol=1e-9)
        assert got[1] == d.pairs[k] or math.isclose(
            d.distance[d.pairs.index(got[1])], got[0], abs_tol=1e-9)
        cut = fixed_clearance(check, robot.fk(q), None, fixed, below=0.05)
        if d.distance[k] < 0.05:
            close += 1
            assert cut is not None and math.isclose(cut[0], got[0], abs_tol=1e-12)
        else:
            assert cut is None
    assert close >= 10


def test_ipopt_takes_the_minimum_distance_row_too(robot):
    """plugin="ipopt" with scene= (its Hessian without the row's curvature, the upper
    triangle as IPOPT takes it): the successes are collision-free per coal."""
    scene = small_scene()
    _, T, S = free_targets(robot, scene, 3, seed=5)
    ok = 0
    for i in range(len(T)):
        res = optik.solve(robot, T[i], method="nlp", plugin="ipopt", q0=S[i], scene=scene,
                          margin=0.01, self_collision=False, restarts=3)
        if res.success:
            ok += 1
            check_answer(robot, scene, T[i], res, 0.01, self_collision=False)
    assert ok >= 2
