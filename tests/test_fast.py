"""The compiled one-shot solver (method "lm"), the default "auto", and solve_batch.

Every success is re-checked outside the solver: FK of the answer against the target and the
joint limits (optik's own FK, and Pinocchio on the example-robot-data Panda URDF).
"""

import time
from pathlib import Path

import numpy as np
import pytest

import optik
from optik import robots
from optik.solvers import lm
from optik.spatial import angle_between

from .conftest import erd_robots_dir

compiled = pytest.mark.skipif(optik.build.backend() == "casadi",
                              reason="the compiled solver needs a C compiler")


def reached(robot, q, T, tol_p=1e-6, tol_r=1e-5, frame=None):
    Tq = robot.fk(q, frame)
    if np.shape(T) == (3,):
        return bool(np.linalg.norm(Tq[:3, 3] - T) <= tol_p and robot.within_limits(q))
    return bool(np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= tol_p
                and angle_between(Tq[:3, :3], T[:3, :3]) <= tol_r and robot.within_limits(q))


@pytest.fixture(scope="module", params=["panda", "ur5", "iiwa14"])
def case(request):
    robot = robots.load(request.param)
    rng = np.random.default_rng(7)
    targets = robot.fk_batch(robot.random_configurations(40, rng=rng))
    starts = robot.random_configurations(40, rng=rng)
    return robot, targets, starts


@compiled
def test_successes_are_real_and_failures_are_honest(case):
    robot, targets, starts = case
    n_ok = 0
    for T, q0 in zip(targets, starts, strict=True):
        res = optik.solve(robot, T, method="lm", q0=q0, timeout=None)
        assert np.isfinite(res.q).all() and robot.within_limits(res.q)
        assert res.success == reached(robot, res.q, T), res
        assert res.position_error <= 1e-6 or not res.success
        n_ok += res.success
    assert n_ok == len(targets)  # reachable targets, 500 starts: every one is found


@compiled
def test_loose_tolerances_and_single_starts_never_overclaim(case):
    """Success with tol 1e-3 / 1e-2 or from one start only: checked at those tolerances."""
    robot, targets, starts = case
    n_ok = 0
    for T, q0 in zip(targets, starts, strict=True):
        loose = optik.solve(robot, T, method="lm", q0=q0, tol=1e-3, tol_angle=1e-2)
        assert loose.success == reached(robot, loose.q, T, 1e-3, 1e-2), loose
        one = optik.solve(robot, T, method="lm", q0=q0, restarts=0, max_iter=3)
        assert one.success == reached(robot, one.q, T), one
        assert one.status in (optik.Status.CONVERGED, optik.Status.MAX_ITERATIONS)
        n_ok += one.success
    assert n_ok < len(targets)  # three steps from a random start: not always enough


def test_pinocchio_panda_urdf_with_mimic_fingers():
    """The example-robot-data Panda (finger joints, one a mimic, outside the chain)."""
    pin = pytest.importorskip("pinocchio")
    if erd_robots_dir() is None:
        pytest.skip("needs example-robot-data")
    compiled_here = optik.build.backend() != "casadi"  # else auto runs dls: fewer targets
    path = str(erd_robots_dir() / "panda_description/urdf/panda.urdf")
    robot = optik.Robot.from_urdf(path, base="panda_link0", tip="panda_link8")
    model = pin.buildModelFromUrdf(path)
    data = model.createData()
    fid = model.getFrameId("panda_link8")
    names = list(model.names)[1:]
    idx = [names.index(j) for j in robot.joint_names]  # the arm joints in Pinocchio's q
    lo, hi = model.lowerPositionLimit[idx], model.upperPositionLimit[idx]
    rng = np.random.default_rng(3)

    def fk(q):
        full = pin.neutral(model)
        full[idx] = q
        pin.framesForwardKinematics(model, data, full)
        return data.oMf[fid].homogeneous

    n = 30 if compiled_here else 4
    Q = rng.uniform(lo, hi, size=(n, robot.dof))
    starts = rng.uniform(lo, hi, size=(n, robot.dof))
    # a target whose own configuration breaks a limit (joint 4 above its upper bound)
    bad = Q[0].copy()
    bad[3] = hi[3] + 0.6
    targets = [fk(q) for q in Q] + [fk(bad)]
    starts = np.vstack([starts, starts[:1]])
    batch = optik.solve_batch(robot, np.array(targets), q0=starts, workers=2)
    for i, (T, q0) in enumerate(zip(targets, starts, strict=True)):
        res = optik.solve(robot, T, q0=q0)
        for q, ok in ((res.q, res.success), (batch.q[i], batch.success[i])):
            Tq = fk(q)
            real = (np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
                    and np.linalg.norm(pin.log3(Tq[:3, :3].T @ T[:3, :3])) < 1e-5
                    and np.all(q >= lo) and np.all(q <= hi))
            assert ok == real, (i, ok)
        if compiled_here:
            assert res.method == "lm"
            assert res.success or i == len(Q)  # reachable within the limits


@compiled
def test_default_method_is_auto_and_says_what_ran(case):
    robot, targets, starts = case
    res = optik.solve(robot, targets[0], q0=starts[0])
    assert res.method == "lm" and res.info["requested"] == "auto"
    assert res.success and reached(robot, res.q, targets[0])
    res = optik.solve(robot, targets[0][:3, 3], q0=starts[0])  # a position target
    assert res.method == "lm" and res.success and reached(robot, res.q, targets[0][:3, 3])


def test_auto_without_compiler_falls_back_to_dls(monkeypatch):
    monkeypatch.setenv("OPTIK_COMPILE", "0")
    robot = robots.load("ur5")  # a fresh robot: nothing compiled for it yet
    T = robot.fk(np.array([0.3, -1.0, 1.2, -0.5, 0.8, 0.2]))
    res = optik.solve(robot, T)
    assert res.method == "dls" and res.info["requested"] == "auto"
    assert res.success == reached(robot, res.q, T)


@compiled
def test_same_seed_same_answer_single_and_batch_any_workers(case):
    robot, targets, starts = case
    a = [optik.solve(robot, T, method="lm", q0=q0, seed=3, timeout=None).q
         for T, q0 in zip(targets[:10], starts[:10], strict=True)]
    b = [optik.solve(robot, T, method="lm", q0=q0, seed=3, timeout=None).q
         for T, q0 in zip(targets[:10], starts[:10], strict=True)]
    np.testing.assert_array_equal(a, b)
    batches = [optik.solve_batch(robot, targets, q0=starts, seed=3, workers=w) for w in (1, 2, 3)]
    for B in batches[1:]:
        np.testing.assert_array_equal(B.q, batches[0].q)
        np.testing.assert_array_equal(B.success, batches[0].success)
        np.testing.assert_array_equal(B.iterations, batches[0].iterations)
    B = batches[0]
    assert B.success.all() and len(B) == len(targets)
    for q, T, ok in zip(B.q, targets, B.success, strict=True):
        assert ok == reached(robot, q, T)
    other = optik.solve_batch(robot, targets, q0=starts, seed=4, workers=2)
    assert not np.array_equal(other.q, B.q)  # the seed matters (the restarts differ)


@compiled
def test_ctypes_path_gives_the_same_answers(monkeypatch):
    robot = robots.load("panda")
    rng = np.random.default_rng(5)
    T = robot.fk_batch(robot.random_configurations(8, rng=rng))
    starts = robot.random_configurations(8, rng=rng)
    ext = lm.compiled_ik(robot)
    monkeypatch.setenv("OPTIK_EXTENSION", "0")
    cty = lm.CompiledIK(robot)  # built again, on the ctypes path
    assert cty._call is None
    kw = {"max_iter": 20, "starts": 50, "tol_p": 1e-6, "tol_r": 1e-5, "timeout": 0.0,
          "seed": 1, "mode": 0}
    for Ti, q0 in zip(T, starts, strict=True):
        td = np.ascontiguousarray(Ti).reshape(16)
        qa, sa = ext.solve(td, q0, **kw)
        qb, sb = cty.solve(td, q0, **kw)
        np.testing.assert_array_equal(qa, qb)
        np.testing.assert_array_equal(sa[:6], sb[:6])  # all but the time


@compiled
def test_selection_closest_and_manipulability(case):
    robot, targets, starts = case
    T, q0 = targets[1], starts[1]
    kw = {"q0": q0, "timeout": None, "restarts": 40, "seed": 1}
    first = optik.solve(robot, T, method="lm", select="first", **kw)
    close = optik.solve(robot, T, method="lm", select="closest", **kw)
    manip = optik.solve(robot, T, method="lm", select="manipulability", **kw)
    for r in (first, close, manip):
        assert r.success and reached(robot, r.q, T)
    assert close.info["solutions"] >= 1
    assert np.sum((close.q - q0) ** 2) <= np.sum((first.q - q0) ** 2) + 1e-12

    def logm(q):
        J = robot.jacobian(q)
        return 0.5 * np.linalg.slogdet(J @ J.T if J.shape[0] <= J.shape[1] else J.T @ J)[1]

    assert logm(manip.q) >= logm(first.q) - 1e-9
    assert abs(manip.info["manipulability_log"] - logm(manip.q)) < 1e-6


@compiled
def test_fewer_joints_than_task_rows_and_prismatic_joints():
    """rrp_polar (3 dof, a prismatic joint): pose targets take the n x n system."""
    robot = robots.load("rrp_polar")
    rng = np.random.default_rng(4)
    for q, q0 in zip(robot.random_configurations(10, rng=rng),
                     robot.random_configurations(10, rng=rng), strict=True):
        T = robot.fk(q)
        res = optik.solve(robot, T, method="lm", q0=q0)
        assert res.success and reached(robot, res.q, T)
        T[:3, 3] += [0.0, 0.0, 5.0]  # this orientation at this position: out of reach
        res = optik.solve(robot, T, method="lm", q0=q0, restarts=3)
        assert not res.success and res.status == optik.Status.MAX_ITERATIONS
        assert not reached(robot, res.q, T) and robot.within_limits(res.q)
        assert res.position_error > 1e-3 or res.orientation_error > 1e-3


@compiled
def test_position_targets_and_other_frames():
    robot = robots.load("panda")
    rng = np.random.default_rng(2)
    q = robot.random_configurations(5, rng=rng)
    for qi in q:
        p = robot.fk(qi)[:3, 3]
        res = optik.solve(robot, p, method="lm")
        assert res.success and reached(robot, res.q, p)
        T4 = robot.fk(qi, "link4")
        res = optik.solve(robot, T4, method="lm", frame="link4")
        assert res.success and reached(robot, res.q, T4, frame="link4")
    B = optik.solve_batch(robot, robot.fk_batch(q)[:, :3, 3])
    assert B.success.all()
    for qi, p in zip(B.q, robot.fk_batch(q)[:, :3, 3], strict=True):
        assert reached(robot, qi, p)


@compiled
@pytest.mark.parametrize("method", ["lm", "auto"])
def test_time_budget_and_unreachable_targets(method):
    """The budget is the solving thread's CPU time: checked with time.thread_time."""
    robot = robots.load("panda")
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]  # beyond reach
    optik.solve(robot, T, method=method, restarts=0)  # the first call builds the library
    for budget in (0.002, 0.02):
        t, c = time.perf_counter(), time.thread_time()
        res = optik.solve(robot, T, method=method, timeout=budget, restarts=10**6)
        cpu, wall = time.thread_time() - c, time.perf_counter() - t
        assert budget <= cpu < 2 * budget + 0.003, cpu  # 2x plus the call overhead
        # the budget is CPU time; the wall clock only guards against a hang (on 2 cores at a
        # load of 10 the thread gets a fifth of a core: 0.04 s of CPU took 0.15 s of wall)
        assert wall < 10 * (2 * budget + 0.003) + 0.5
        # beyond the reach bound: unreachable, proven; what the loop said is kept
        assert res.status == optik.Status.UNREACHABLE and not res.success
        assert res.info["run_status"] == "timeout" and res.info["reach"] < 3.0
        assert np.isfinite(res.q).all() and robot.within_limits(res.q)
        assert res.position_error > 1.0  # the best effort says how far it is
    res = optik.solve(robot, T, method=method, timeout=None, restarts=5)
    assert res.status == optik.Status.UNREACHABLE and not res.success and res.starts == 6
    assert res.info["run_status"] == "max_iterations"
    c = time.thread_time()
    res = optik.solve(robot, T, method=method)  # the defaults: 500 restarts within 5 ms
    assert time.thread_time() - c < 0.013 and not res.success
    assert res.status == optik.Status.UNREACHABLE
    assert res.info["run_status"] in ("timeout", "max_iterations")


@compiled
@pytest.mark.parametrize("bad", [np.full((4, 4), np.nan), np.diag([1.0, 1.0, 1.0, 2.0]),
                                 np.diag([1.0, 2.0, 1.0, 1.0]), np.diag([-1.0, 1, 1, 1])])
def test_invalid_targets_raise(bad):
    robot = robots.load("ur5")
    with pytest.raises(optik.InvalidInputError):
        optik.solve(robot, bad, method="lm")
    with pytest.raises(optik.InvalidInputError):
        optik.solve(robot, bad)
    with pytest.raises(optik.InvalidInputError):
        optik.solve_batch(robot, np.stack([np.eye(4), bad]))
    with pytest.raises(optik.InvalidInputError):
        optik.solve(robot, "abc")
    with pytest.raises(optik.ShapeError):
        optik.solve_batch(robot, np.zeros((3, 4)))


@compiled
def test_nan_positions_and_starts_raise():
    robot = robots.load("panda")
    T = robot.fk(np.zeros(7))
    with pytest.raises(optik.InvalidInputError):
        optik.solve(robot, np.array([0.3, np.nan, 0.5]))
    q0 = np.zeros(7)
    q0[2] = np.nan
    for method in ("lm", "auto"):
        with pytest.raises(optik.InvalidInputError):
            optik.solve(robot, T, method=method, q0=q0)
        with pytest.raises(optik.InvalidInputError):
            optik.solve(robot, T, method=method, q0=np.zeros(6))
    with pytest.raises(optik.InvalidInputError):
        optik.solve_batch(robot, np.stack([T, T]), q0=np.stack([np.zeros(7), q0]))


@compiled
def test_loop_parameters():
    solver = lm.compiled_ik(robots.load("ur5"))
    par = solver.tuned(active=0, lam_e=1.0)
    assert par[list(lm.PARAMS).index("active")] == 0 and par is not solver.params
    with pytest.raises(optik.InvalidInputError, match="lam_e"):
        solver.tuned(damping=1.0)


def test_batch_falls_back_to_any_method():
    robot = robots.load("planar2r")
    targets = np.array([[1.2, 0.5], [0.3, 1.1]])
    B = optik.solve_batch(robot, np.c_[targets, np.zeros(2)], method="dls", restarts=5)
    assert B.method == "dls"
    for q, p in zip(B.q, targets, strict=True):
        np.testing.assert_allclose(robot.fk(q)[:2, 3], p, atol=1e-5)


# ---------------------------------------------------------------------------- the layout
def _driver_unit(extension):
    """The C driver of a UR5 position solver as its own translation unit."""
    import casadi as ca

    from optik.solvers.lm import compiled as lmc

    robot = robots.load("ur5")
    td = ca.SX.sym("T_d", 3)
    step = ca.Function("optik_lint_ej", [robot.q_sym, td],
                       [td - robot.fk_expr()[:3, 3], robot.jacobian_expr()[:3, :]])
    slo, shi = robot.sampling_bounds()
    src = lmc.driver_header("optik_lint_ik", step, tdim=3, lower=robot.lower,
                            upper=robot.upper, sample_lower=slo, sample_upper=shi,
                            wrap=robot.revolute) + lmc.driver_c()
    if not extension:
        return src
    # what the build layer puts first on the extension path; the entry point used as the
    # module table would use it
    return ("#define PY_SSIZE_T_CLEAN\n#include <Python.h>\n"
            "#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION\n#include <numpy/arrayobject.h>\n"
            "#define OPTIK_EXTENSION 1\n" + src
            + "PyObject* (*const optik_lint_entry)(PyObject*, PyObject* const*, Py_ssize_t)"
              " = LM_CALL;\n"
            + "PyObject* (*const optik_lint_result)(PyObject*, PyObject* const*, Py_ssize_t)"
              " = LM_RESULT;\n")


@compiled
@pytest.mark.parametrize("extension", [False, True])
def test_the_c_driver_compiles_without_warnings(extension, tmp_path):
    """driver.c with its generated header, -Wall -Wextra -Werror, optik's compiler."""
    import subprocess
    import sysconfig

    cc = optik.build.compiler()
    flags = []
    if extension:  # Python's and numpy's headers as system headers: our code is checked
        inc = sysconfig.get_paths()["include"]
        if not (Path(inc) / "Python.h").is_file():
            pytest.skip("no Python headers")
        flags = ["-isystem", inc, "-isystem", np.get_include()]
    src = tmp_path / "driver_unit.c"
    src.write_text(_driver_unit(extension))
    proc = subprocess.run([cc, "-O2", "-fPIC", "-ffp-contract=off", "-Wall", "-Wextra",
                           "-Werror", *flags, "-c", str(src), "-o", str(tmp_path / "d.o")],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


def test_the_c_driver_ships_as_a_c_file():
    from importlib import resources

    from optik.solvers.lm import compiled as lmc

    text = resources.files("optik.solvers.lm").joinpath("driver.c").read_text()
    assert text == lmc.driver_c() and "int LM_SOLVE(" in text
    assert "@P@" not in text  # no template left: the per-robot part is the header's macros
    pyproject = (Path(__file__).parent.parent / "pyproject.toml").read_text()
    assert "solvers/lm/*.c" in pyproject  # package data: a wheel carries it


def test_methods_live_in_modules_named_for_them():
    import importlib

    from optik.solvers import registry

    for name in registry.method_names():
        home = importlib.import_module(f"optik.solvers.{name}")
        assert home.METHOD is registry.get(name), name


def test_batch_result_lives_with_the_results():
    from optik.solvers import result
    from optik.solvers.analytic import AnalyticBatchResult

    assert optik.BatchResult is result.BatchResult is optik.solvers.BatchResult
    assert issubclass(AnalyticBatchResult, result.BatchResult)


def test_former_modules_import_with_a_deprecation_warning():
    import importlib
    import sys

    import optik.solvers.analytic.method as method
    import optik.solvers.lm.compiled as lmc

    for name in ("fast", "closed_form", "_fast_c"):
        sys.modules.pop(f"optik.solvers.{name}", None)
        optik.solvers.__dict__.pop(name, None)
        with pytest.warns(DeprecationWarning, match=f"optik.solvers.{name} is deprecated"):
            importlib.import_module(f"optik.solvers.{name}")
    from optik.solvers import _fast_c, closed_form, fast

    assert fast.BatchResult is optik.BatchResult and fast.solve_batch is optik.solve_batch
    assert fast.compiled_ik is lm.compiled_ik and fast.CompiledIK is lm.CompiledIK
    assert fast.PARAMS is lm.PARAMS and fast.METHOD is optik.solvers.get("lm")
    assert fast.AUTO is optik.solvers.get("auto")
    assert closed_form.METHOD is optik.solvers.get("analytic")
    assert closed_form.ClosedFormResult is method.ClosedFormResult
    assert _fast_c.STATS is lmc.STATS
    src = _fast_c.driver_source("p", "s", dof=2, rows=3, tdim=3, lower=[-1, -1], upper=[1, 1],
                                sample_lower=[-1, -1], sample_upper=[1, 1], wrap=[0, 0])
    assert "#define LM_SZ_W s_SZ_W" in src and src.endswith(lmc.driver_c())
    with pytest.raises(AttributeError):
        optik.solvers.no_such_module  # noqa: B018


def test_no_import_cycle_in_the_solvers():
    """Every import among optik.solvers modules (outside TYPE_CHECKING) points one way."""
    import ast

    root = Path(optik.__file__).parent
    mods = {}
    for p in (root / "solvers").rglob("*.py"):
        parts = p.with_suffix("").relative_to(root.parent).parts
        pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if pkg else parts)] = (p, pkg)
    graph = {m: set() for m in mods}
    for m, (p, pkg) in mods.items():
        tree = ast.parse(p.read_text())
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                       and "TYPE_CHECKING" in ast.unparse(node.test)
                       for sub in node.body for n in ast.walk(sub)}
        for node in ast.walk(tree):
            if id(node) in typing_only or not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                base = m.split(".") if pkg else m.split(".")[:-1]
                base = base[:len(base) - node.level + 1] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                names = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod
                         for a in node.names]
            for t in names:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != m:
                    graph[m].add(t)
    state = {}

    def visit(m, path):
        state[m] = 1
        for t in sorted(graph[m]):
            assert state.get(t) != 1, "import cycle: " + " -> ".join([*path, m, t])
            if t not in state:
                visit(t, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


# ---------------------------------------------------------------------------- issue 17
def _unlimited_ur5():
    """The UR5's DH table without joint limits: every joint continuous (and a closed form)."""
    dh = robots.load("ur5").model.meta["dh"]
    return optik.Robot.from_dh(dh["a"], dh["d"], dh["alpha"], name="ur5_continuous")


def _in_range(robot, q):
    free = robot.revolute & np.isinf(robot.lower) & np.isinf(robot.upper)
    q = np.atleast_2d(q)[:, free]
    return bool(np.all((q > -np.pi) & (q <= np.pi)))


def _quick(method):
    d = optik.method_options(method)
    return {"restarts": 2} if "restarts" in d else {}


def test_unlimited_revolute_angles_in_minus_pi_pi_on_every_method():
    """IKResult.q promises (-pi, pi] for unlimited joints: solve, solve_all, solve_batch."""
    robot = _unlimited_ur5()
    assert _in_range(robot, np.zeros(6)) and not _in_range(robot, np.full(6, 3.5))
    rng = np.random.default_rng(17)
    Q = rng.uniform(-np.pi, np.pi, (2, 6))
    T = robot.fk(Q)
    # starts a few turns away from the answers: a method that keeps its iterate's turn returns
    # angles outside (-pi, pi]
    starts = Q + 2 * np.pi * np.array([1, -1, 2, -2, 1, -1]) + 1e-3
    for m in optik.solvers.method_names():
        if optik.solvers.get(m).unavailable():
            continue  # lm without a C compiler
        opts = _quick(m)
        for i in range(2):
            res = optik.solve(robot, T[i], method=m, q0=starts[i], **opts)
            assert _in_range(robot, res.q), (m, res.q)
            assert np.allclose(robot.fk(res.q), robot.fk(res.q + 2 * np.pi), atol=1e-12)
        if optik.solvers.get(m).run_all is not None:
            for res in optik.solve_all(robot, T[0], method=m, q0=starts[0], **opts):
                assert _in_range(robot, res.q), (m, "solve_all", res.q)
        B = optik.solve_batch(robot, T, method=m, q0=starts, **opts)
        assert _in_range(robot, B.q), (m, "solve_batch", B.q)
    res = optik.solve(robot, T[0], method="analytic", q0=starts[0])  # still the nearest one
    assert res.success and np.allclose(res.q, Q[0], atol=1e-9)


def test_wrapping_keeps_angles_in_range_exactly():
    from optik.solvers.result import wrap_unlimited

    robot = _unlimited_ur5()
    q = np.array([np.pi, -np.pi, 3 * np.pi, 0.1, -0.2, 7.0])
    w = wrap_unlimited(robot, q)
    assert w[0] == np.pi and w[3] == 0.1 and w[4] == -0.2  # kept bit for bit
    assert w[1] == np.pi and abs(w[2] - np.pi) < 1e-12 and abs(w[5] - (7.0 - 2 * np.pi)) < 1e-15
    inside = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert wrap_unlimited(robot, inside) is inside
    ur5 = robots.load("ur5")  # limited joints: left alone
    assert wrap_unlimited(ur5, np.full(6, 5.0)) is not None
    np.testing.assert_array_equal(wrap_unlimited(ur5, np.full(6, 5.0)), np.full(6, 5.0))


def _interrupted(fn, delay=0.3):
    """Seconds from a SIGINT (sent by a timer thread after ``delay``) to the
    KeyboardInterrupt of ``fn()``: measured from the timer's start, so that a call holding
    the GIL (the timer thread could not even send the signal) counts in full."""
    import os
    import signal
    import threading

    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        pytest.skip("SIGINT is not Python's default handler here")
    timer = threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    try:
        fn()
    except KeyboardInterrupt:
        return time.perf_counter() - t0 - delay
    finally:
        timer.cancel()
        timer.join()
    pytest.fail("the call ended before the signal (make it longer)")


@compiled
@pytest.mark.parametrize("path", ["extension", "ctypes"])
@pytest.mark.parametrize("call", ["solve", "batch_1_worker", "batch_2_workers"])
def test_ctrl_c_stops_the_compiled_loops(monkeypatch, path, call):
    """Issue 17 item 12: KeyboardInterrupt within ~1 s of Ctrl-C, on both compiled paths."""
    if path == "ctypes":
        monkeypatch.setenv("OPTIK_EXTENSION", "0")
    elif optik.build.backend() != "extension":
        pytest.skip("no CPython entry points in this process")
    robot = robots.load("ur5")  # a fresh robot: its solver is built on this path
    T = robot.fk(np.zeros(6))
    T[:3, 3] = [10.0, 0.0, 0.0]  # out of reach: every start runs, ~10 s for 10**6 of them
    lm.compiled_ik(robot)
    assert (lm.compiled_ik(robot)._call is not None) == (path == "extension")
    if call == "solve":
        latency = _interrupted(lambda: optik.solve(robot, T, restarts=10**6, timeout=None))
    else:
        workers = 1 if call == "batch_1_worker" else 2
        latency = _interrupted(lambda: optik.solve_batch(robot, np.stack([T] * 3),
                                                         restarts=10**6, workers=workers))
    assert latency < 1.0
    res = optik.solve(robot, robot.fk(np.full(6, 0.3)))  # and the solver still works
    assert res.success


@compiled
def test_small_one_thread_batches_stay_on_the_calling_thread(monkeypatch):
    """A short batch with workers=1 starts no thread; a long one waits interruptibly."""
    from optik.solvers.lm import compiled as lmc

    pools = []
    real = lmc.ThreadPoolExecutor

    def pool(n):
        pools.append(n)
        return real(n)

    monkeypatch.setattr(lmc, "ThreadPoolExecutor", pool)
    robot = robots.load("ur5")
    T = robot.fk(robot.random_configurations(10, rng=np.random.default_rng(2)))
    B = optik.solve_batch(robot, T, workers=1, restarts=5)
    assert B.success.all() and pools == []
    C = optik.solve_batch(robot, T, workers=1)  # 10 x 501 starts x 21 steps at most
    assert pools == [1]
    np.testing.assert_array_equal(B.q, C.q)  # found at the same start either way


def test_batch_sizes_and_workers_follow_one_rule_on_every_method():
    """Issue 17 item 19: 0 targets, bad workers and bad starts, the same on every method."""
    robot = robots.load("ur5")
    T = robot.fk(np.zeros(6))
    for m in optik.solvers.method_names():
        if optik.solvers.get(m).unavailable():
            continue
        for empty in (np.empty((0, 4, 4)), np.empty((0, 3))):
            if m == "analytic" and empty.shape[1:] == (3,):
                continue  # the UR closed form takes poses only
            B = optik.solve_batch(robot, empty, method=m, workers=2)
            assert len(B) == 0 and B.q.shape == (0, 6) and B.success.shape == (0,), m
        for workers in (-1, 0, True, 1.5, "2", 10**6):
            with pytest.raises(optik.InvalidOptionError, match="workers"):
                optik.solve_batch(robot, T[None], method=m, workers=workers)
        for q0 in ("x", np.zeros(5), np.full(6, np.nan), [[0.0] * 6] * 2):
            with pytest.raises((optik.InvalidInputError, optik.ShapeError, optik.NonFiniteError)):
                optik.solve_batch(robot, T[None], method=m, q0=q0)
        with pytest.raises(optik.ShapeError):
            optik.solve_batch(robot, T, method=m)  # one target without the leading N


@compiled
def test_a_robot_is_not_kept_alive_by_its_compiled_solver():
    """The per-robot cache of compiled solvers is weak: a dropped robot is freed."""
    import gc
    import weakref

    robot = robots.load("ur5")
    solver = lm.compiled_ik(robot)
    assert solver.robot is robot and solver.dof == 6
    optik.solve(robot, robot.fk(np.full(6, 0.2)))
    optik.solve_batch(robot, robot.fk(np.full((2, 6), 0.2)))
    ref = weakref.ref(robot)
    del robot
    gc.collect()
    assert ref() is None
    with pytest.raises(optik.InvalidInputError, match="no longer exists"):
        solver.robot  # noqa: B018


@compiled
def test_solve_batch_says_unreachable_beyond_the_reach_bound():
    robot = robots.load("ur5")
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.0]
    near = robot.fk(np.full(6, 0.3))
    b = optik.solve_batch(robot, np.stack([far, near, far]), restarts=3)
    assert list(b.status) == [optik.Status.UNREACHABLE, optik.Status.CONVERGED,
                              optik.Status.UNREACHABLE]
    assert list(b.success) == [False, True, False]
    single = optik.solve(robot, far, restarts=3)
    assert single.status == optik.Status.UNREACHABLE
