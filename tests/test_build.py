"""The build layer: C names, build(functions, extra_c), the verified cache, array layout."""

import ast
import ctypes
import json
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import optik
from optik import build as ob

from .conftest import SLOW

ROOT = Path(__file__).resolve().parent.parent
needs_cc = pytest.mark.skipif(ob.compiler() is None, reason="no C compiler")


# ------------------------------------------------------------------ names
NASTY = ["tool_0", "tool__0", "_tool", "tool_", "my robot!", "0link", "9", "", "Werkzeug-ä",
         "工具", "a" * 500, "a" * 500 + "b", "casadi_f0", "int", "__", "x y\tz\n"]


def test_c_name_is_valid_and_unique():
    x = ca.SX.sym("x")
    names = [ob.c_name(t) for t in NASTY]
    assert len(set(names)) == len(names)
    for n in names:
        assert n.isascii() and n.isidentifier() and len(n) <= 64, n
        assert "__" not in n and not n.startswith("_") and n[0].isalpha()
        ca.Function(n, [x], [2 * x])  # CasADi accepts it
    assert ob.c_name("tool_0") == ob.c_name("tool_0")  # deterministic (cache keys)


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=80), st.text(max_size=80))
def test_c_name_fuzz(a, b):
    na, nb = ob.c_name(a), ob.c_name(b)
    ca.Function(na, [ca.SX.sym("x")], [ca.SX.sym("x") * 0])
    assert (na == nb) == (a == b)


# ------------------------------------------------------------------ one naming rule
def _planar(n, length=1.0):
    return optik.Robot.from_dh(a=[length] * n, d=[0.0] * n, alpha=[0.0] * n)


def test_function_names_follow_the_content():
    """Issue 18: a compiled function is named by its expressions, not by who asks for it."""
    a, b = _planar(3), _planar(3)  # two robots, both named "dh"
    assert a is not b and a.name == b.name == "dh"
    fa, fb = a.function("fk_jacobian").function, b.function("fk_jacobian").function
    assert fa.name() == fb.name()
    assert fa.name().startswith("optik_dh_fk_jacobian_")
    fc = _planar(3, length=0.5).function("fk_jacobian").function  # same name, other geometry
    assert fc.name() != fa.name() and fc.name().startswith("optik_dh_fk_jacobian_")
    x = ca.SX.sym("x", 2)
    f = ob.named_function("my robot!", [x], [ca.sin(x)], ["x"], ["y"])
    g = ob.named_function("my robot!", [x], [ca.cos(x)], ["x"], ["y"])
    assert f.name() != g.name() and f.name().startswith("my_robot_")
    assert f.name() == ob.named_function("my robot!", [x], [ca.sin(x)], ["x"], ["y"]).name()
    assert ob.content_name("tool_0", "abc") == ob.content_name("tool_0", b"abc")
    from optik.tasks import ManipulabilityTask

    m1, m2 = ManipulabilityTask(rows="planar"), ManipulabilityTask(rows="planar")
    q = np.array([0.3, -0.4, 0.5])
    assert m1.manipulability(a, q) == m2.manipulability(b, q)
    names = {k: cf.function.name() for k, cf in a._functions.items() if k[0] == "manipulability"}
    assert [n.startswith("optik_manipulability_") for n in names.values()] == [True]


_SAME_FUNCTIONS = """
import json, numpy as np, optik
from optik.tasks import FrameTask, ManipulabilityTask
r = optik.robots.load("planar3r")
q = np.array([0.3, -0.4, 0.5])
T, J = r.fk_jacobian(q)
m = ManipulabilityTask(rows="planar").manipulability(r, q)
bound = FrameTask(r.fk(q + 0.1)).bind(r)
e = bound.function(q, *bound.parameters())[0]
res = optik.solve(r, T[:3, 3], method="lm", q0=q + 0.2)
names = sorted(cf.function.name() for cf in r._functions.values())
print(json.dumps([names, m, e.tolist(), res.q.tolist()]))
"""


@needs_cc
def test_two_processes_share_one_cached_library_per_function(tmp_path):
    """Issue 18: a second process finds every library the first compiled, none is added.

    The manipulability objective named its function with Python's salted ``hash()``: each
    process compiled one more library.
    """
    env = _env(tmp_path)
    first = json.loads(_run(_SAME_FUNCTIONS, env))
    libs = sorted(p.name for p in tmp_path.glob("*.so"))
    assert len(libs) >= 4  # fk_jacobian, manipulability, the task, the lm loop
    second = json.loads(_run(_SAME_FUNCTIONS, env))
    assert sorted(p.name for p in tmp_path.glob("*.so")) == libs
    assert second == first  # the same names and values


# ------------------------------------------------------------------ build(functions, extra_c)
def _two_functions():
    x = ca.SX.sym("x", 2)
    M = ca.SX.sym("M", 2, 3)
    f = ca.Function("bt_lin", [M, x], [ca.mtimes(M.T, x), M * 2.0], ["M", "x"], ["y", "M2"])
    g = ca.Function("bt_sq", [x], [ca.dot(x, x)], ["x"], ["s"])
    return f, g


_EXTRA = r"""
/* sum of bt_sq over n points (calls the generated function by name) */
double bt_sum(const double* xs, int n) {
  const casadi_real* arg[bt_sq_SZ_ARG]; casadi_real* res[bt_sq_SZ_RES];
  casadi_int iw[bt_sq_SZ_IW]; casadi_real w[bt_sq_SZ_W];
  double s, total = 0.0; int k;
  for (k = 0; k < n; ++k) { arg[0] = xs + 2 * k; res[0] = &s; bt_sq(arg, res, iw, w, 0);
                            total += s; }
  return total;
}
#ifdef OPTIK_EXTENSION
static PyObject* bt_answer(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  (void)self; (void)args; (void)nargs;
  return PyFloat_FromDouble(42.0);
}
#endif
"""


@needs_cc
@pytest.mark.parametrize("path", ["extension", "ctypes"])
def test_build_functions_and_extra_c(path, monkeypatch, tmp_path):
    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    f, g = _two_functions()
    methods = ["bt_answer"] if path == "extension" else []
    lib = ob.build([f, g], extra_c=_EXTRA, name="build test", methods=methods, backend=path)
    assert set(lib.functions) == {"bt_lin", "bt_sq"} and any(tmp_path.glob("build_test_*.so"))
    assert ob.build([f, g], extra_c=_EXTRA, name="build test", methods=methods,
                    backend=path) is lib  # built and loaded once per process
    M = np.arange(6.0).reshape(2, 3)
    x = np.array([0.5, -2.0])
    y, M2 = lib.function("bt_lin")(M, x)
    np.testing.assert_array_equal(y, M.T @ x)
    np.testing.assert_array_equal(M2, 2 * M)
    assert y.shape == (3,) and M2.shape == (2, 3) and M2.flags.c_contiguous
    # batch in C, one input broadcast
    X = np.array([[1.0, 2.0], [3.0, -1.0], [0.0, 0.5]])
    Y, M2s = lib.function("bt_lin").batch(M, X, broadcast=(True, False))
    np.testing.assert_array_equal(Y, X @ M)
    assert M2s.shape == (3, 2, 3)
    (s,) = lib.function("bt_sq")(x)
    assert s.shape == (1,) and s[0] == x @ x
    bt_sum = lib.symbol("bt_sum", ctypes.c_double, [ctypes.c_void_p, ctypes.c_int])
    assert bt_sum(X.ctypes.data, 3) == pytest.approx(float(np.sum(X * X)), abs=0)
    cf = lib.function("bt_lin")
    assert cf.backend == "c" and cf.entry in ("extension", "ctypes")
    if lib.backend == "extension":
        assert cf.entry == "extension" and lib.method("bt_answer")() == 42.0
    else:
        assert cf.entry == "ctypes" and lib.method("bt_answer") is None
    with pytest.raises(ob.BuildError, match="bt_lin"):
        lib.function("nope")
    with pytest.raises(ob.BuildError, match="no C symbol"):
        lib.symbol("nope")


@needs_cc
def test_build_errors_are_optik_errors(monkeypatch, tmp_path):
    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    f, _ = _two_functions()
    with pytest.raises(ob.BuildError, match="failed") as e:
        ob.build([f], extra_c="this is not C;", backend="ctypes")
    assert isinstance(e.value, optik.OptikError)
    with pytest.raises(ob.BuildError, match="distinct"):
        ob.build([f, f])
    monkeypatch.setenv("OPTIK_COMPILE", "0")
    assert ob.backend() == "casadi"
    with pytest.raises(ob.BuildError, match="compiler"):
        ob.build([f])


def test_backend_follows_environment(monkeypatch):
    monkeypatch.setenv("OPTIK_COMPILE", "0")
    assert ob.backend() == "casadi"
    monkeypatch.setenv("OPTIK_COMPILE", "1")
    monkeypatch.setenv("OPTIK_EXTENSION", "0")
    assert ob.backend() == ("casadi" if ob.compiler() is None else "ctypes")


# ------------------------------------------------------------------ the verified cache
def _run(code, env):
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def _env(cache, **extra):
    env = dict(os.environ, OPTIK_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    env.update(extra)
    return env


_UR5_FK = ("import json, numpy as np, optik; u = optik.robots.load('ur5'); "
           "q = np.linspace(-1, 1, 6); print(json.dumps([u.fk(np.zeros(6)).tolist(), "
           "u.fk(q).tolist(), u.backend]))")


_COMPILE_SAME = r"""
import sys, time
from optik.build import compile_source
start = float(sys.argv[1])
time.sleep(max(0.0, start - time.time()))
src = "double lock_probe_%d(double x) { return x * %s; }\n" % (0, sys.argv[2])
src += "".join(f"double lock_fill_{k}(double x) {{ return x * {k}.5 + lock_probe_0(x); }}\n"
               for k in range(3000))
print(compile_source(src, name="lockprobe"))
"""


@needs_cc
def test_processes_sharing_a_cache_compile_a_library_once(tmp_path):
    """Three processes start the same first build at once: one compiles, two wait and load."""
    import shutil
    import time

    calls = tmp_path / "calls"
    wrapper = tmp_path / "cc"
    # (only the probe's compiles count: importing optik builds optik.solve's C entry once)
    wrapper.write_text("#!/bin/sh\nfor a in \"$@\"; do case \"$a\" in *.c) grep -q lock_probe "
                       f"\"$a\" && echo x >> {calls};; esac; done\n"
                       f"exec {shutil.which('cc') or 'gcc'} " '"$@"\n')
    wrapper.chmod(0o755)
    cache = tmp_path / "cache"
    env = {**_env(cache), "CC": str(wrapper)}
    start = str(time.time() + 3.0)
    procs = [subprocess.Popen([sys.executable, "-c", _COMPILE_SAME, start, "1.25"], env=env,
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(3)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e[-2000:] for _, e in outs]
    paths = {o.strip() for o, _ in outs}
    assert len(paths) == 1 and ob._cache.verified(Path(paths.pop()))
    assert calls.read_text().count("x") == 1  # one compile for three first builds
    assert list(cache.glob("*.so.lock"))  # the lock it held stays (cleared by clear_cache)


@needs_cc
@pytest.mark.parametrize("damage", ["truncate", pytest.param("checksum", marks=pytest.mark.slow),
                                    pytest.param("no_checksum", marks=pytest.mark.slow)])
def test_damaged_cache_heals_in_a_new_process(damage, tmp_path):
    """Issue 7 item 1: a damaged library is detected, deleted and rebuilt, never loaded."""
    env = _env(tmp_path)
    ref = json.loads(_run(_UR5_FK, env))
    libs = list(tmp_path.glob("*.so"))
    assert libs and all(Path(str(p) + ".sha256").is_file() for p in libs)
    for p in libs:
        if damage == "truncate":
            data = p.read_bytes()
            p.write_bytes(data[: len(data) // 2])
        elif damage == "checksum":
            Path(str(p) + ".sha256").write_text("0" * 64 + "\n")
        else:
            Path(str(p) + ".sha256").unlink()
    got = json.loads(_run(_UR5_FK, env))
    assert got[2] == "c"
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    u = optik.robots.load("ur5", compile=False)  # independent of the cache
    np.testing.assert_allclose(got[1], u.fk(np.linspace(-1, 1, 6)), atol=1e-14)
    import hashlib

    for p in libs:  # rebuilt and verified again
        digest = Path(str(p) + ".sha256").read_text().strip()
        assert hashlib.sha256(p.read_bytes()).hexdigest() == digest


@needs_cc
def test_concurrent_first_builds(tmp_path):
    """Three processes compile the same libraries into one fresh cache at the same time."""
    env = _env(tmp_path)
    procs = [subprocess.Popen([sys.executable, "-c", _UR5_FK], env=env, cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(3)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e[-2000:] for _, e in outs]
    res = [json.loads(o) for o, _ in outs]
    assert all(r == res[0] and r[2] == "c" for r in res)
    assert all(ob._cache.verified(p) for p in tmp_path.glob("*.so"))


@needs_cc
@pytest.mark.parametrize("damage", ["truncate", "checksum", "no_checksum", "garbage"])
def test_bad_library_is_rebuilt_not_loaded(damage, monkeypatch, tmp_path):
    """The same checks in-process (ctypes path: a fresh registry reloads from disk)."""
    import hashlib

    from optik.build import _library

    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(_library, "_libraries", {})
    f, _ = _two_functions()
    lib = ob.build([f], backend="ctypes")
    good = lib.path.read_bytes()
    side = Path(str(lib.path) + ".sha256")

    def replace(data):  # a new file: the loaded one (mapped in this process) stays intact
        tmp = tmp_path / "damaged"
        tmp.write_bytes(data)
        os.replace(tmp, lib.path)

    if damage == "truncate":
        replace(good[: len(good) // 2])
    elif damage == "checksum":
        side.write_text("f" * 64)
    elif damage == "no_checksum":
        side.unlink()
    else:  # a file that passes the checksum but is no library: the load fails, rebuild
        replace(b"not an ELF file")
        side.write_text(hashlib.sha256(b"not an ELF file").hexdigest())
    monkeypatch.setattr(_library, "_libraries", {})
    lib2 = ob.build([f], backend="ctypes")
    assert lib2 is not lib and lib2.path == lib.path
    assert hashlib.sha256(lib2.path.read_bytes()).hexdigest() == side.read_text().strip()
    M = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(lib2.function("bt_lin")(M, np.ones(2))[0], M.sum(axis=0))


@needs_cc
def test_clear_cache_removes_sidecars(monkeypatch, tmp_path):
    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    r = optik.robots.load("planar2r", l1=1.25)
    r.fk([0.1, 0.2])
    assert any(tmp_path.glob("*.so.sha256"))
    assert ob.clear_cache() >= 1
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ any name works
_URDF = """<?xml version="1.0" encoding="utf-8"?>
<robot name="my robot!">
  <link name="0 base"/>
  <link name="Glied_ä"/>
  <link name="工具"/>
  <link name="tool_0"/>
  <link name="tool__0"/>
  <link name="_tool"/>
  <link name="{long}"/>
  <joint name="j 1!" type="revolute">
    <parent link="0 base"/><child link="Glied_ä"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="__j2" type="revolute">
    <parent link="Glied_ä"/><child link="工具"/>
    <origin xyz="1 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="f0" type="fixed"><parent link="工具"/><child link="tool_0"/>
    <origin xyz="0.5 0 0"/></joint>
  <joint name="f1" type="fixed"><parent link="tool_0"/><child link="tool__0"/>
    <origin xyz="0.25 0 0"/></joint>
  <joint name="f2" type="fixed"><parent link="tool__0"/><child link="_tool"/>
    <origin xyz="0.125 0 0"/></joint>
  <joint name="f3" type="fixed"><parent link="_tool"/><child link="{long}"/>
    <origin xyz="0.0625 0 0"/></joint>
</robot>
"""
LONG = "link_" + "ü" * 40 + "x" * 300


def test_any_urdf_name_works(monkeypatch):
    """Issue 7 item 6: unicode, double/leading underscores, spaces, digits, long names."""
    r = optik.Robot.from_urdf(_URDF.format(long=LONG))
    assert r.name == "my robot!"
    q = np.array([0.4, -0.9])
    reach = {"工具": 1.0, "tool_0": 1.5, "tool__0": 1.75, "_tool": 1.875, LONG: 1.9375}
    for frame, L in reach.items():
        T = r.fk(q, frame)
        # planar 2R by hand: link 1 of length 1, the frame at L - 1 along link 2
        x = np.cos(q[0]) + (L - 1) * np.cos(q[0] + q[1])
        y = np.sin(q[0]) + (L - 1) * np.sin(q[0] + q[1])
        np.testing.assert_allclose(T[:3, 3], [x, y, 0.0], atol=1e-12)
        J = r.jacobian(q, frame)
        h = 1e-6
        fd = np.column_stack([(r.fk(q + h * e, frame)[:3, 3] - r.fk(q - h * e, frame)[:3, 3])
                              / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(J[:3], fd, atol=1e-8)
        np.testing.assert_allclose(J[5], [1.0, 1.0])
    target = r.fk(np.array([0.7, 0.5]), "tool__0")[:3, 3]
    res = optik.solve(r, target, frame="tool__0", task="position", q0=np.array([0.1, 0.1]))
    assert res.success
    np.testing.assert_allclose(r.fk(res.q, "tool__0")[:3, 3], target, atol=1e-6)


# ------------------------------------------------------------------ layout and determinism
def test_every_path_returns_c_ordered_identical_arrays(monkeypatch):
    """Issue 7 item 8: same shapes, C-contiguous float64, bit-identical values everywhere."""
    q = np.array([0.3, -0.2, 0.5, 1.0, -0.7, 0.4, 0.2])
    Q = q + np.linspace(-1, 1, 5)[:, None]
    T_d = optik.robots.load("panda").fk(q + 0.1)
    got = {}
    for label, ext, compile in [("extension", "1", True), ("ctypes", "0", True),
                                ("casadi", "1", False)]:
        monkeypatch.setenv("OPTIK_EXTENSION", ext)
        r = optik.robots.load("panda", compile=compile)
        from optik.tasks import make_task

        bound = make_task(r, T_d).bind(r, jacobian="geometric")
        fn, params = bound.function, bound.parameters()
        outs = [*r.fk_jacobian(q), *r.fk_jacobian_batch(Q), *fn(q, *params),
                *fn.batch(Q, *params, broadcast=(False, True, True))]
        got[label] = outs
        for o in outs:
            assert o.dtype == np.float64 and o.flags.c_contiguous, label
    for label in ("ctypes", "casadi"):
        for a, b in zip(got["extension"], got[label], strict=True):
            assert a.shape == b.shape
            np.testing.assert_array_equal(a, b)


_SOLVES = """
import json, numpy as np, optik
out = {}
for name in ("panda", "ur5"):
    r = optik.robots.load(name)
    rng = np.random.default_rng(7)
    targets = r.fk_batch(r.random_configurations(20, rng=rng))
    starts = r.random_configurations(20, rng=rng)
    for method in ("dls", "newton"):
        out[f"{name}-{method}"] = [optik.solve(r, T, method=method, q0=q0).q.tobytes().hex()
                                   for T, q0 in zip(targets, starts)]
out["backend"] = optik.build.backend()
print(json.dumps(out))
"""


@needs_cc
def test_seeded_solves_identical_on_three_paths(tmp_path):
    """Issue 7 item 8: 80 seeded dls/newton solves, bit for bit, in three processes."""
    runs = {}
    for label, extra in [("extension", {}), ("ctypes", {"OPTIK_EXTENSION": "0"}),
                         ("casadi", {"OPTIK_COMPILE": "0"})]:
        env = _env(os.environ.get("OPTIK_CACHE_DIR", tmp_path))
        env.pop("OPTIK_EXTENSION", None)
        env.pop("OPTIK_COMPILE", None)
        env.update(extra)
        runs[label] = json.loads(_run(_SOLVES, env))
    assert runs["ctypes"].pop("backend") == "ctypes"
    assert runs["casadi"].pop("backend") == "casadi"
    runs["extension"].pop("backend")
    for label in ("ctypes", "casadi"):
        for key, qs in runs["extension"].items():
            diff = sum(a != b for a, b in zip(qs, runs[label][key], strict=True))
            assert diff == 0, f"{key}: {diff} of {len(qs)} solves differ on {label}"


@needs_cc
@pytest.mark.parametrize("path", ["extension", "ctypes"])
def test_mx_function_is_transposed_in_c(path, monkeypatch, tmp_path):
    """A non-SX function (no row-major twin): the C wrapper transposes through buffers."""
    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    A = ca.MX.sym("A", 2, 3)
    v = ca.MX.sym("v", 3)
    f = ca.Function("bt_mx", [A, v], [ca.mtimes(A.T, A), ca.mtimes(A, v)], ["A", "v"],
                    ["G", "y"])
    cf = ob.build([f], backend=path).function("bt_mx")
    vm = ob.CompiledFunction(f, compile=False)
    M = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]])
    x = np.array([0.25, -1.0, 2.0])
    G, y = cf(M, x)
    np.testing.assert_allclose(G, M.T @ M, rtol=1e-15)
    np.testing.assert_allclose(y, M @ x, rtol=1e-15)
    assert G.flags.c_contiguous and y.shape == (2,)
    for a, b in zip((G, y), vm(M, x), strict=True):
        np.testing.assert_array_equal(a, b)
    Ms = np.stack([M, 2 * M, -M])
    Gs, ys = cf.batch(Ms, x, broadcast=(False, True))
    np.testing.assert_allclose(Gs, np.einsum("nij,nik->njk", Ms, Ms), rtol=1e-15)
    for a, b in zip((Gs, ys), vm.batch(Ms, x, broadcast=(False, True)), strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.flags.c_contiguous and b.flags.c_contiguous


# ------------------------------------------------------------------ huge functions as tapes
def _every_operation():
    """An SX function with every operation the tape evaluator has, a matrix in and out."""
    X = ca.SX.sym("X", 2, 2)
    y = ca.SX.sym("y", 4)
    x = ca.vec(X)
    u = ca.fabs(x) + 0.5  # a positive operand for log, sqrt, pow, acosh
    es = [x + y, x - y, x * y, x / y, -x, ca.exp(x), ca.log(u), u ** y, u ** 3.5, ca.sqrt(u),
          x ** 2, 2 * x, ca.sin(x), ca.cos(x), ca.tan(x), ca.asin(x / 3), ca.acos(x / 3),
          ca.atan(x), x < y, x <= y, x == y, x != y, ca.logic_not(x), ca.logic_and(x, y),
          ca.logic_or(x, y), ca.floor(x), ca.ceil(x), ca.fmod(x, y), ca.fabs(x), ca.sign(x),
          ca.copysign(x, y), ca.if_else(x > 0, y, 0), ca.erf(x), ca.fmin(x, y), ca.fmax(x, y),
          1 / x, ca.sinh(x), ca.cosh(x), ca.tanh(x), ca.asinh(x), ca.acosh(u + 1),
          ca.atanh(x / 3), ca.atan2(x, y), ca.log1p(u), ca.expm1(x), ca.hypot(x, y),
          ca.remainder(x, y), x * 0.1 + 1e300, ca.SX(np.inf) * (x - x + 1)]
    M = ca.horzcat(*es)  # (4, 49)
    return ca.Function("bt_ops", [X, y], [M, ca.mtimes(X, X.T)], ["X", "y"], ["M", "XXt"])


_OPS_IN = [np.array([[0.3, 0.0], [-0.7, 2.5]]), np.array([1.2, -0.4, 0.0, 0.5])]


@pytest.fixture
def tape_everything(monkeypatch):
    """Every SX function of at least one instruction becomes a tape."""
    from optik.build import _tape

    monkeypatch.setattr(_tape, "STRAIGHT_BUDGET", 0)
    monkeypatch.setattr(_tape, "REST_BUDGET", 0)
    monkeypatch.setattr(_tape, "MIN_INSTRUCTIONS", 1)


def test_tape_covers_every_operation_of_the_test_function():
    from optik.build import _codegen, _tape

    f = _every_operation()
    codes = {f.instruction_id(k) for k in range(f.n_instructions())}
    assert codes <= set(_tape._CODE) and len(codes) >= 50
    assert _tape.choose([f]) == set()  # small: straight-line code, as CasADi generates it
    assert "optik_tape_eval" not in _codegen.unit([f])[0]
    x = ca.SX.sym("x")
    assert _tape.source(ca.Function("bt_erfinv", [x], [ca.erfinv(x)])) is None  # no tape code


@needs_cc
@pytest.mark.parametrize("path", ["extension", "ctypes"])
def test_tape_is_bit_identical_to_casadi(path, tape_everything, monkeypatch, tmp_path):
    """Issue 18: a function evaluated from its tape gives CasADi's values, bit for bit."""
    from optik.build import _codegen

    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    f = _every_operation()
    code, twins, flags = _codegen.unit([f])
    assert "optik_tape_eval" in code and twins == [None] and flags == ("-O1",)
    cf = ob.build([f], backend=path).function("bt_ops", matrix_outputs=("M",))
    vm = ob.CompiledFunction(f, compile=False, matrix_outputs=("M",))
    got, ref = cf(*_OPS_IN), vm(*_OPS_IN)
    assert got[0].shape == (4, 49) and got[0].flags.c_contiguous
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    Xs = np.stack([_OPS_IN[0], -_OPS_IN[0], 3 * _OPS_IN[0]])
    for a, b in zip(cf.batch(Xs, _OPS_IN[1], broadcast=(False, True)),
                    vm.batch(Xs, _OPS_IN[1], broadcast=(False, True)), strict=True):
        np.testing.assert_array_equal(a, b)
    ext = ca.external("bt_ops", str(ob.compile_functions([f], name="bt_ops")))  # CasADi's API
    for a, b in zip(ext(*_OPS_IN), f(*_OPS_IN), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert ext.name_in() == ["X", "y"] and ext.sparsity_out(1).shape == (2, 2)


@needs_cc
def test_opt_level_changes_no_answer(monkeypatch):
    """OPTIK_OPT_LEVEL (the suite compiles at 1) changes build time and speed, no value."""
    from optik.build import _cache

    f = _every_operation()
    ref = ob.CompiledFunction(f, compile=False, matrix_outputs=("M",))(*_OPS_IN)
    rng = np.random.default_rng(7)
    vm = optik.robots.load("panda", compile=False)
    Q = rng.uniform(vm.lower, vm.upper, (200, 7))
    T_ref, J_ref = vm.fk_jacobian_batch(Q)
    paths = set()
    levels = ("1", "2", "0", "3") if SLOW else ("1", "2")  # the suite's, the users' default
    for level in levels:
        monkeypatch.setenv("OPTIK_OPT_LEVEL", level)
        assert _cache.base_flags()[0] == f"-O{level}"
        lib = ob.build([f], backend="ctypes")
        paths.add(lib.path)
        got = lib.function("bt_ops", matrix_outputs=("M",))(*_OPS_IN)
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_array_equal(a, b)
        robot = optik.robots.load("panda")
        assert robot.backend == "c"
        T, J = robot.fk_jacobian_batch(Q)
        np.testing.assert_array_equal(T, T_ref)
        np.testing.assert_array_equal(J, J_ref)
    assert len(paths) == len(levels)  # the level is part of the cache key
    monkeypatch.setenv("OPTIK_OPT_LEVEL", "fast")
    with pytest.raises(ob.BuildError, match=r"OPTIK_OPT_LEVEL must be one of 0, 1, 2"):
        ob.build([f])


@needs_cc
def test_tape_evaluator_compiles_clean_both_ways(tmp_path):
    """c/tape.c: no warning with -Wall -Wextra, the jump table and the switch agree."""
    from optik.build import _tape

    f = _every_operation()
    main = r"""
#include <stdio.h>
int main(void) {
  const double X[4] = {0.3, -0.7, 0.0, 2.5}, y[4] = {1.2, -0.4, 0.0, 0.5};
  const double* arg[2] = {X, y};
  double M[196], G[4], w[bt_ops_sz_w];
  double* res[2] = {M, G};
  int k;
  if (bt_ops(arg, res, 0, w, 0)) return 1;
  for (k = 0; k < 196; ++k) printf("%a\n", M[k]);
  for (k = 0; k < 4; ++k) printf("%a\n", G[k]);
  return 0;
}
"""
    src = _tape.runtime() + _tape.source(f) + f"#define bt_ops_sz_w {f.sz_w()}\n" + main
    (tmp_path / "t.c").write_text(src)
    outs = []
    for extra in ([], ["-DOPTIK_TAPE_SWITCH"]):
        exe = tmp_path / f"t{len(outs)}"
        proc = subprocess.run([ob.compiler(), "-O2", "-Wall", "-Wextra", "-Werror",
                               "-ffp-contract=off", *extra, str(tmp_path / "t.c"), "-o",
                               str(exe), "-lm"], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        outs.append(subprocess.run([str(exe)], capture_output=True, text=True,
                                   check=True).stdout.split())
    ref = f(*_OPS_IN)
    vals = [float.fromhex(v) for v in outs[0]]
    assert outs[0] == outs[1]
    np.testing.assert_array_equal(vals[:196], np.asarray(ref[0]).ravel(order="F"))
    np.testing.assert_array_equal(vals[196:], np.asarray(ref[1]).ravel(order="F"))


@needs_cc
def test_taped_step_solves_as_before(monkeypatch, tmp_path):
    """The lm loop calls its step by name: from a tape, the same answers, bit for bit."""
    from optik.build import _tape

    rng = np.random.default_rng(3)
    runs = []
    for budget in (10**9, 0):
        monkeypatch.setattr(_tape, "STRAIGHT_BUDGET", budget)
        monkeypatch.setattr(_tape, "REST_BUDGET", budget)
        monkeypatch.setattr(_tape, "MIN_INSTRUCTIONS", 1)
        if budget == 0:  # the straight-line loop is the suite's shared one (a cache hit)
            monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path / str(budget)))
        r = optik.robots.load("panda")  # a new robot: its own compiled loop
        if not runs:
            targets = r.fk_batch(r.random_configurations(12, rng=rng))
            starts = r.random_configurations(12, rng=rng)
        runs.append([optik.solve(r, T, method="lm", q0=q0, seed=5, timeout=1.0).q
                     for T, q0 in zip(targets, starts, strict=True)])
    assert any(lib.name.startswith("optik_panda_lm") for lib in (tmp_path / "0").glob("*.so"))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


@needs_cc
def test_taped_nlp_solves_as_the_virtual_machine(tape_everything, monkeypatch, tmp_path):
    """The NLP's functions as tapes (nlpsol loads them by name): the VM's answers exactly."""
    from optik.solvers.nlp_problem import NLPProblem

    monkeypatch.setenv("OPTIK_CACHE_DIR", str(tmp_path))
    r = _planar(8, length=0.125)
    target = r.fk(np.full(8, 0.2))[:3, 3]
    q0 = np.full(8, 0.05)
    got = {}
    for codegen in (True, False):
        prob = NLPProblem(r, target=target, codegen=codegen)
        assert prob.evaluation == ("c" if codegen else "casadi")
        got[codegen] = prob.solve(q0)[0]
    np.testing.assert_array_equal(got[True], got[False])
    np.testing.assert_allclose(r.fk(got[True])[:3, 3], target, atol=1e-9)


def _build_time_benchmark():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_build_time",
                                                  ROOT / "benchmarks" / "build_time.py")
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
        sys.modules.pop("_benchlib", None)
    return mod


#: CPU time of a cold build at 100 joints over that at 10, at most (linear growth without any
#: fixed cost would be 10; the NLP's dense Hessian grows as n^2, and at -O2 took minutes).
BUILD_RATIO = 15.0


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("what", ["lm", "nlp"])
def test_build_cost_grows_about_linearly_with_the_chain(what):
    """Issue 18: a cold build for 100 joints costs at most BUILD_RATIO times one for 10."""
    bench = _build_time_benchmark()
    small = bench.measure(10, what, timeout=300)
    assert small["ok"] and small["backend"] != "casadi"
    large = bench.measure(100, what, timeout=max(120.0, 3 * BUILD_RATIO * small["wall"]))
    assert large["cpu"] is not None, "the 100-joint build timed out"
    assert large["ok"]
    assert large["cpu"] <= BUILD_RATIO * small["cpu"], (small, large)


def test_build_time_benchmark_runs(capsys):
    out = _build_time_benchmark().main(["--n", "3", "--what", "fk_jacobian"])
    assert out[3]["fk_jacobian"]["wall"] > 0
    assert "| 3 |" in capsys.readouterr().out


# ------------------------------------------------------------------ no import cycle
def _optik_imports() -> dict[str, set[str]]:
    """Every optik module -> the optik modules it imports (lazily too), TYPE_CHECKING aside."""
    pkg = ROOT / "optik"
    mods = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
            for p in pkg.rglob("*.py")}

    def resolve(base: str, name: str | None, level: int, is_pkg: bool) -> str:
        parts = base.split(".")
        if level:
            parts = parts[: len(parts) - level + (1 if is_pkg else 0)]
        return ".".join(parts + ([name] if name else []))

    graph: dict[str, set[str]] = {}
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        edges: set[str] = set()

        def visit(node: ast.AST, mod=mod, is_pkg=is_pkg, edges=edges) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                    for sub in child.orelse:
                        visit(sub)
                    continue
                if isinstance(child, ast.Import):
                    edges.update(a.name for a in child.names if a.name.startswith("optik"))
                elif isinstance(child, ast.ImportFrom):
                    target = resolve(mod, child.module, child.level, is_pkg)
                    for a in child.names:
                        sub = f"{target}.{a.name}"
                        edges.add(sub if sub in mods else target)
                visit(child)

        visit(ast.parse(path.read_text()))
        graph[mod] = {e for e in edges if e in mods and e != mod}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def test_build_layer_has_no_import_cycle():
    """Issue 18: no optik.build module imports one that imports it back (lazily or not)."""
    graph = _optik_imports()
    bad = [c for c in _cycles(graph) if any(m.startswith("optik.build") for m in c)]
    assert bad == []
    assert graph["optik.build._library"] >= {"optik.build._cache", "optik.build._codegen"}
    below = {m: deps for m, deps in graph.items() if m.startswith("optik.build.")}
    for m, deps in below.items():  # the layer reaches nothing above it but the exceptions
        assert deps <= set(below) | {"optik.exceptions", "optik._log"}, (m, deps)  # leaves


# ------------------------------------------------------------------ the validated fast call
def test_validated_fast_call_equals_the_full_call_and_refuses_what_it_cannot_check():
    """Issue 23: fk / jacobian / fk_jacobian go through one C call that checks q.

    It gives the full call's arrays bit for bit, for every input form it takes; for any
    other input it computes nothing and the full validation raises its usual error.
    """
    r = optik.robots.load("panda")
    q = np.array([0.3, -0.2, 0.5, -1.0, -0.7, 1.4, 0.2])
    ref_T = r.function("fk")(q)[0]
    ref_T2, ref_J = r.function("fk_jacobian")(q)
    ref_Jl = r.function("jacobian_local")(q)[0]
    for _ in range(2):  # the first call binds the fast path, the second takes it
        for form in (q, list(q), tuple(q), np.asfortranarray(q), q.astype(">f8"),
                     np.r_[q, q][::2][:7] * 0 + q):
            np.testing.assert_array_equal(r.fk(form), ref_T)
            np.testing.assert_array_equal(r.jacobian(form), ref_J)
            np.testing.assert_array_equal(r.jacobian(form, reference="local"), ref_Jl)
            T, J = r.fk_jacobian(form)
            np.testing.assert_array_equal(T, ref_T2)
            np.testing.assert_array_equal(J, ref_J)
        assert r.fk(np.zeros(7, dtype=np.int64)).shape == (4, 4)
        assert r.fk([0, 0, 0, 0, 0, 0, 0]).shape == (4, 4)
        assert r.fk(np.stack([q, q])).shape == (2, 4, 4)
        with pytest.raises(optik.NonFiniteError, match="flat indices"):
            r.fk(np.r_[q[:6], np.nan])
        with pytest.raises(optik.NonFiniteError):
            r.jacobian([0.0] * 6 + [float("inf")])
        with pytest.raises(optik.ShapeError, match=r"\(7,\)"):
            r.fk(q[:6])
        with pytest.raises(optik.ShapeError):
            r.fk_jacobian([0.0] * 8)
        with pytest.raises(optik.InvalidInputError):
            r.fk([1, 2, "a", 4, 5, 6, 7])
        with pytest.raises(optik.InvalidOptionError):
            r.jacobian(q, reference="nowhere")
        with pytest.raises(optik.FrameNotFoundError):
            r.fk(q, "no_such_frame")
    cf = r.function("fk")
    if optik.build.backend() == "extension":
        assert cf.checked is not None and ("fk", None, None) in r._fast
        assert cf.checked(q[:6]) is None and cf.checked("q") is None
        assert cf.checked(np.r_[q[:6], np.nan]) is None
    else:
        assert cf.checked is None
