"""The thin path of the closed forms (analytic/thin.c) against the Python path, the reference.

``optik.solve_all`` / ``optik.solve`` with ``method="analytic"`` and no option call one C entry
point (the checks, the compiled closed form and the results in one call); the Python path of
``optik.solvers.analytic.method`` answers everything it does not take. Here both answer the
same targets (seeded random poses, wrist-, elbow- and shoulder-singular ones, unreachable
ones) and must agree field by field, bit for bit; every solution is checked by the robot's own
FK.
"""

import copy
import math
import pickle
import subprocess
import sysconfig
from dataclasses import fields
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import optik
from optik import robots
from optik.build import _codegen, backend, compiler
from optik.exceptions import NonFiniteError, ShapeError
from optik.robot import Robot
from optik.solvers.analytic import closed_form
from optik.solvers.analytic.method import METHOD, REFERENCE_FIELDS, ClosedFormResult, _results
from optik.solvers.result import IKResult, finish
from optik.spatial import pose_distance

H = math.pi / 2
THIN = ("ur5", "puma560", "planar2r", "rrp_polar", "elbow_offset", "ur_free")

pytestmark = pytest.mark.skipif(backend() != "extension",
                                reason="the thin path needs the CPython extension backend")


def _load(name):
    if name == "ur_free":  # unlimited joints: the thin path wraps them into (-pi, pi]
        return Robot.from_dh([0, -0.612, -0.5723, 0, 0, 0], [0.1273, 0, 0, 0.163941, 0.1157,
                                                              0.0922],
                             alpha=[H, 0, 0, H, -H, 0], name="ur_free")
    return robots.load(name)


@pytest.fixture(scope="module")
def bots():
    out = {n: _load(n) for n in THIN}
    for r in out.values():  # the first call builds the closed form and installs the path
        x = r.fk(np.zeros(r.dof))
        optik.solve_all(r, x if r.dof == 6 else x[:3, 3], method="analytic")
    return out


def _targets(name, robot, rng):
    """Seeded targets: random, singular (wrist, elbow, shoulder / axis) and unreachable."""
    Q = robot.random_configurations(12, rng=rng)
    if robot.dof == 6:
        Q[0, 4] = 0.0  # wrist singular
        Q[1, 4] = math.pi if name != "puma560" else 0.0
        Q[2, 2] = 0.0  # elbow straight
        Q[3, 4] = 1e-13
    elif robot.dof >= 2:
        Q[0, -1] = 0.0  # elbow straight (planar), or the prismatic retracted
    Ts = [robot.fk(q) for q in Q]
    out = [T if robot.dof == 6 else (T[:2, 3].copy() if name == "planar2r" else
                                     T[:3, 3].copy()) for T in Ts]
    far = out[5].copy()  # unreachable (not for the RRP arm: every point is reachable)
    if far.shape == (4, 4):
        far[:3, 3] *= 6.0
    else:
        far *= 6.0
    out.append(far)
    if name in ("elbow_offset", "rrp_polar"):
        out.append(np.array([0.0, 0.0, 0.4]))  # on the base axis: a q1 family
    if name == "planar2r":
        out.append(np.array([0.0, 0.0]))  # the base (l1 = l2): a q1 family
    return out, Q


def _fields(r):
    return {f.name: getattr(r, f.name) for f in fields(IKResult)}


def _same(a, b):
    fa, fb = _fields(a), _fields(b)
    assert np.array_equal(fa.pop("q"), fb.pop("q"))
    ha, hb = fa.pop("history"), fb.pop("history")
    assert np.array_equal(ha.q, hb.q) and np.array_equal(ha.error, hb.error)
    fa.pop("time"), fb.pop("time")
    qa, qb = fa.pop("q0"), fb.pop("q0")
    assert (qa is None and qb is None) or np.array_equal(qa, qb)
    assert fa == fb


def _reference_all(robot, target, q0):
    opts = METHOD.validate({}, all_solutions=True)
    return [finish(robot, r) for r in METHOD.run_all(robot, target, q0, opts)]


def _reference_one(robot, target, q0):
    return finish(robot, METHOD.run(robot, target, q0, METHOD.validate({})))


def _fk_ok(robot, r, target):
    F = robot.fk(r.q)
    if target.shape == (4, 4):
        return np.abs(F - target).max() < 1e-9
    k = target.shape[0]
    return np.abs(F[:k, 3] - target).max() < 1e-9


@pytest.mark.parametrize("name", THIN)
def test_thin_equals_the_python_path(bots, name):
    robot = bots[name]
    assert callable(robot._analytic_all) and callable(robot._analytic_one)
    rng = np.random.default_rng(23)
    targets, _ = _targets(name, robot, rng)
    starts = [None, *robot.random_configurations(2, rng=rng)]
    fast_hits = 0
    for target in targets:
        for q0 in starts:
            thin = robot._analytic_all(target, q0)
            ref = _reference_all(robot, target, q0)
            public = optik.solve_all(robot, target, method="analytic", q0=q0)
            if thin is None:  # no verified solution: the Python path answers (message, effort)
                assert len(ref) == 1 and ref[0].status == "unreachable"
                assert not ref[0].success and ref[0].message
            else:
                fast_hits += 1
                assert len(thin) == len(ref) and thin
                for a, b in zip(thin, ref, strict=True):
                    _same(a, b)
                    assert a.status == "converged" and _fk_ok(robot, a, target), a.label
                    if robot.dof == 6:
                        assert np.all(np.abs(a.q[np.isinf(robot.lower)]) <= math.pi)
            assert len(public) == len(ref)
            for a, b in zip(public, ref, strict=True):
                _same(a, b)
            one = robot._analytic_one(target, q0)
            ref1 = _reference_one(robot, target, q0)
            pub1 = optik.solve(robot, target, method="analytic", q0=q0)
            _same(pub1, ref1)
            if one is None:
                assert ref1.status == "unreachable"
            else:
                _same(one, ref1)
                assert _fk_ok(robot, one, target)
    assert fast_hits >= len(starts) * (len(targets) - 2)


@pytest.mark.parametrize("name", ["ur5", "puma560", "ur_free"])
def test_the_compiled_kernel_equals_the_numpy_closed_form(bots, name):
    """The compiled closed form (every branch, its FK check, the deduplication) against the
    numpy one (no compiled code): the same solutions in the same order, to 1e-12, the same
    labels and statuses, on seeded poses, wrist- and elbow-singular ones and an unreachable
    one; the errors the kernel reports are those of the robot's FK to 1e-12."""
    robot = bots[name]
    rng = np.random.default_rng(5)
    targets, _ = _targets(name, robot, rng)
    opts = METHOD.validate({}, all_solutions=True)
    for target in targets:
        fast = optik.solve_all(robot, target, method="analytic")
        slow = [finish(robot, r) for r in _results(robot, target, opts)]
        assert [r.label for r in fast] == [r.label for r in slow]
        assert [r.status for r in fast] == [r.status for r in slow]
        assert [r.within_limits for r in fast] == [r.within_limits for r in slow]
        for a, b in zip(fast, slow, strict=True):
            assert np.abs(a.q - b.q).max() < 1e-12, a.label
            pos, ang = pose_distance(robot.fk(a.q), target)
            assert abs(a.position_error - pos) < 1e-12
            assert abs(a.orientation_error - ang) < 1e-12
            if a.status == "converged":
                assert max(pos, ang) < 1e-9


def test_the_rotation_angle_of_the_fk_check():
    """The kernel's rotation angle (trace and skew part) equals pose_distance's (through the
    quaternion) from 0 to pi, within 1e-12."""
    import casadi as ca

    from optik.solvers.analytic.compiled import _rotation_angle
    from optik.spatial import exp_so3

    F, T = ca.SX.sym("F", 4, 4), ca.SX.sym("T", 4, 4)
    f = ca.Function("angle", [F, T], [_rotation_angle(F, T)])
    rng = np.random.default_rng(2)
    for th in [0.0, 1e-15, 1e-9, 1e-3, 0.5, 2.0, math.pi - 1e-6, math.pi - 1e-12, math.pi]:
        for _ in range(5):
            axis = rng.standard_normal(3)
            A = np.eye(4)
            A[:3, :3] = exp_so3(rng.standard_normal(3))
            B = A.copy()
            B[:3, :3] = A[:3, :3] @ exp_so3(th * axis / np.linalg.norm(axis))
            got = float(f(A, B))
            assert abs(got - pose_distance(A, B)[1]) < 1e-12, th
            assert abs(got - th) < 1e-9


def test_the_thin_path_is_what_optik_calls(bots):
    robot = bots["ur5"]
    T = robot.fk(np.full(6, 0.3))
    sols = optik.solve_all(robot, T, method="analytic")
    assert sols and all(type(s).__name__ == "ClosedFormResult" for s in sols)
    shared = {id(s._s) for s in sols}  # made by thin.c: one shared tuple per call
    assert len(shared) == 1 and len(sols) == 8
    res = optik.solve(robot, T, method="analytic", q0=np.full(6, 0.3))
    np.testing.assert_allclose(res.q, np.full(6, 0.3), atol=1e-12)
    assert res.message == "the closed-form solution nearest to q0"


@pytest.mark.parametrize("bad", ["list", "int", "float32", "nan", "shape", "q0_list",
                                 "q0_short", "q0_nan", "view"])
def test_what_the_thin_path_does_not_take_goes_down_the_python_path(bots, bad):
    robot = bots["ur5"]
    T = robot.fk(np.full(6, 0.2))
    q0 = None
    if bad == "list":
        target = T.tolist()
    elif bad == "int":
        target = np.eye(4, dtype=np.int64)
    elif bad == "float32":
        target = T.astype(np.float32)
    elif bad == "nan":
        target = T.copy()
        target[0, 3] = np.nan
    elif bad == "shape":
        target = T[:3]
    elif bad == "view":  # a non-contiguous float64 view: taken, the same answers
        big = np.zeros((8, 8))
        big[::2, ::2] = T
        target = big[::2, ::2]
    else:
        target = T
        q0 = {"q0_list": [0.1] * 6, "q0_short": np.zeros(5),
              "q0_nan": np.array([0.1, np.nan, 0, 0, 0, 0])}[bad]
    thin = robot._analytic_all(target, q0)
    if bad == "view":
        ref = robot._analytic_all(np.ascontiguousarray(target), None)
        assert thin is not None and len(thin) == len(ref)
        for a, b in zip(thin, ref, strict=True):
            _same(a, b)
        return
    assert thin is None and robot._analytic_one(target, q0) is None
    if bad in ("nan", "q0_nan"):
        with pytest.raises(NonFiniteError):
            optik.solve_all(robot, target, method="analytic", q0=q0)
    elif bad in ("shape", "q0_short"):
        with pytest.raises(ShapeError):
            optik.solve(robot, target, method="analytic", q0=q0)
    elif bad == "int":
        sols = optik.solve_all(robot, target, method="analytic")
        assert len(sols) == 1 and sols[0].status == "unreachable"
    else:  # the Python path takes them: the same answers as the float64 array
        want = [s.q for s in optik.solve_all(robot, T, method="analytic",
                                             q0=None if q0 is None else np.asarray(q0))]
        got = [s.q for s in optik.solve_all(robot, target, method="analytic", q0=q0)]
        assert len(got) == len(want)
        for a, b in zip(got, want, strict=True):
            assert np.abs(a - b).max() < (1e-6 if bad == "float32" else 1e-12)


def test_thin_results_pickle_and_copy_as_plain_results(bots):
    robot = bots["ur5"]
    sols = optik.solve_all(robot, robot.fk(np.full(6, 0.4)), method="analytic")
    for s in sols:
        for c in (pickle.loads(pickle.dumps(s)), copy.deepcopy(s), copy.copy(s)):
            assert type(c) is IKResult
            _same(c, s)


def _same_value(name, a, b):
    if name == "q":
        assert type(a) is np.ndarray and a.dtype == b.dtype and a.shape == b.shape
        assert a.flags.writeable == b.flags.writeable and a.flags.c_contiguous
        assert np.array_equal(a, b) and a.base is b.base
    elif name == "history":
        assert np.array_equal(a.q, b.q) and np.array_equal(a.error, b.error)
    elif name == "q0":
        assert a is b  # the caller's, shared
    else:
        assert type(a) is type(b) and a == b, name


@pytest.mark.parametrize("name", THIN)
def test_the_fields_read_in_c_equal_their_python_functions(bots, name):
    """Every field of every result (thin and Python path) against its Python function."""
    robot = bots[name]
    assert type(vars(ClosedFormResult)["q"]).__name__ == "_Field"  # the C descriptors
    rng = np.random.default_rng(5)
    targets, _ = _targets(name, robot, rng)
    seen = 0
    for target in targets:
        for q0 in (None, robot.random_configurations(1, rng=rng)[0]):
            made = [*(robot._analytic_all(target, q0) or ()),
                    *_reference_all(robot, target, q0),
                    *([robot._analytic_one(target, q0)] if robot._analytic_one(target, q0)
                      else []), _reference_one(robot, target, q0)]
            for r in made:
                if not isinstance(r, ClosedFormResult):
                    continue  # an unreachable target's plain result
                seen += 1
                for n, ref in REFERENCE_FIELDS.items():
                    d = getattr(r, "_d", {})
                    if n in d and n not in ("q", "info", "history"):
                        continue  # set (finish wraps unlimited angles): not computed
                    if n == "q" and getattr(r, "_q", r.q).base is not r._s[0]:
                        continue  # set by finish (unlimited angles wrapped)
                    _same_value(n, getattr(r, n), ref.fn(r))
    assert seen > 3 * len(targets)


def test_the_c_fields_cache_set_refuse_and_fall_back_as_the_python_ones(bots):
    robot = bots["ur5"]
    T = robot.fk(np.full(6, 0.3))
    r = optik.solve_all(robot, T, method="analytic")[0]
    assert r.q is r.q and r.info is r.info and r.history is r.history  # cached
    r.q[0] += 1.0  # the cached array is the field
    assert r.q[0] == r._s[0][r._i, 0]
    r.success, r.label, r.q = False, "mine", np.zeros(6)  # set: kept in _d
    assert r.success is False and r.label == "mine" and not r.q.any()
    assert not r and r.within_limits  # the others still read from the row
    with pytest.raises(AttributeError):
        del r.position_error
    with pytest.raises(TypeError):
        ClosedFormResult.q.__get__(IKResult.__new__(IKResult))
    assert ClosedFormResult.q.__doc__ and ClosedFormResult.q.fn is REFERENCE_FIELDS["q"].fn
    # a row the C code does not know (Fortran-ordered): the Python functions answer
    s = optik.solve_all(robot, T, method="analytic")[3]
    odd = object.__new__(ClosedFormResult)
    odd._s, odd._i = (np.asfortranarray(s._s[0]), *s._s[1:]), s._i
    for n, ref in REFERENCE_FIELDS.items():
        _same_value(n, getattr(odd, n), ref.fn(odd)) if n != "q" else \
            np.testing.assert_array_equal(odd.q, s.q)
    _same(odd, s)
    fresh = ClosedFormResult(**_fields(s))  # built by __init__: every field set
    _same(fresh, s)


def test_no_thin_path_where_an_option_is_needed_or_nothing_is_compiled():
    rex = robots.load("rexarm4")  # the tool pitch phi is required
    optik.solve_all(rex, rex.fk(np.zeros(4))[:3, 3], method="analytic", phi=0.0)
    assert closed_form(rex).entries is None and "_analytic_all" not in vars(rex)
    plain = robots.load("planar2r", compile=False)  # CasADi's virtual machine
    sols = optik.solve_all(plain, [1.0, 0.5], method="analytic")
    assert sols and closed_form(plain).entries is None and "_analytic_all" not in vars(plain)


@pytest.mark.parametrize("unlimited", [0, 1])
def test_thin_c_compiles_without_warnings(tmp_path, unlimited):
    """thin.c with a stub header, -Wall -Wextra -Werror, Python's and numpy's headers."""
    inc = sysconfig.get_paths()["include"]
    if not (Path(inc) / "Python.h").is_file():
        pytest.skip("no Python headers")
    text = resources.files("optik.solvers.analytic").joinpath("thin.c").read_text()
    stub = """
#define CF_NB 8
#define CF_DOF 6
#define CF_NX 16
#define CF_NINFO 7
#define CF_PLANAR 0
#define CF_ANY_UNLIMITED {unlimited}
static int stub_eval(const double** in, double** out) { (void)in; (void)out; return 0; }
#define CF_EVAL_FIRST(in, out) stub_eval(in, out)
#define CF_EVAL_CLOSEST(in, out) stub_eval(in, out)
""".replace("{unlimited}", str(unlimited))
    if unlimited:
        stub += "static const int cf_unlimited[6] = {0, 0, 0, 0, 0, 1};\n"
    sig = "PyObject* (*const {})(PyObject*, PyObject* const*, Py_ssize_t) = {};\n"
    tail = (sig.format("lint_all", "optik_cf_all") + sig.format("lint_one", "optik_cf_one")
            + sig.format("lint_bind", "optik_cf_bind") + sig.format("lint_lazy", "optik_cf_lazy"))
    src = tmp_path / "thin_unit.c"
    src.write_text(_codegen.EXT_PRELUDE + stub + text + tail)
    proc = subprocess.run([compiler(), "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror",
                           "-isystem", inc, "-isystem", np.get_include(), "-c", str(src),
                           "-o", str(tmp_path / "t.o")], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    pyproject = (Path(__file__).parent.parent / "pyproject.toml").read_text()
    assert "solvers/analytic/*.c" in pyproject  # package data: a wheel carries it
