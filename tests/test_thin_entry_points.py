"""The thin entry points of issue 23: ``robot.fk``, ``jacobian``, ``fk_jacobian``, ``fk_batch``
and the default ``optik.solve`` take one validated C call for the common input (the default
frame, a float64 array, no options), and the checked Python path for everything else.

The Python path is the reference: every thin call must give its answer bit for bit, and every
input the C checks refuse must reach the Python path's precise error.
"""

import copy
import os
import pickle
import subprocess
import sys
import time
from dataclasses import fields

import numpy as np
import pytest

import optik
from optik.solvers import registry
from optik.solvers.lm import method as lm_method
from optik.solvers.lm.method import CompiledLMResult
from optik.solvers.reach import settle_unreachable_at
from optik.solvers.result import IKResult, finish

pytestmark = pytest.mark.skipif(optik.build.backend() != "extension",
                                reason="the thin paths need the C extension")


@pytest.fixture(scope="module", params=["panda", "ur5", "planar2r", "rrp_polar"])
def robot(request):
    return optik.robots.load(request.param)


def test_kinematics_thin_calls_are_the_python_path_bit_for_bit(robot):
    rng = np.random.default_rng(0)
    Q = robot.random_configurations(7, rng=rng)
    for entry, kind in (("fk", "fk"), ("jacobian", "jacobian"),
                        ("fk_jacobian", "fk_jacobian")):
        fn = getattr(robot, entry)
        fn(Q[0])  # binds the thin call
        assert getattr(robot, f"_{entry}_tip").__name__.endswith("_optik_q"), entry
        ref = robot.function(kind)
        for q in Q:
            a, b = fn(q), ref(np.array(q))
            a = a if isinstance(a, tuple) else (a,)
            assert len(a) == len(b) and all(x.tobytes() == y.tobytes() for x, y in
                                            zip(a, b, strict=True)), entry
    robot.fk_batch(Q)
    assert robot._fk_batch_tip.__name__.endswith("_optik_Q")
    ref = robot.function("fk").batch(Q)[0]
    for X in (Q, np.asfortranarray(Q), Q[::2], Q.tolist(), Q[:1]):
        out = robot.fk_batch(X)
        want = ref[: len(Q)][:: 2] if X is not Q and np.shape(X)[0] == 4 else ref[: np.shape(X)[0]]
        assert out.shape == (np.shape(X)[0], 4, 4) and out.flags.c_contiguous
        np.testing.assert_array_equal(out, want)
        np.testing.assert_array_equal(out, np.stack([robot.fk(x) for x in np.asarray(X)]))


def test_what_the_c_checks_refuse_gets_the_python_paths_error(robot):
    n = robot.dof
    q = np.full(n, 0.1)
    robot.fk(q), robot.jacobian(q), robot.fk_jacobian(q), robot.fk_batch(q[None])
    for fn in (robot.fk, robot.jacobian, robot.fk_jacobian):
        with pytest.raises(optik.NonFiniteError):
            fn(np.full(n, np.nan))
        with pytest.raises(optik.ShapeError):
            fn(np.zeros(n + 1))
        np.testing.assert_array_equal(np.asarray(fn(q.astype(np.float32))[0]),
                                      np.asarray(fn(q.astype(np.float32).astype(float))[0]))
    with pytest.raises(optik.NonFiniteError):
        robot.fk_batch(np.stack([q, np.full(n, np.inf)]))
    with pytest.raises(optik.ShapeError):
        robot.fk_batch(np.zeros((2, n + 1)))
    assert robot.fk_batch(np.zeros((0, n))).shape == (0, 4, 4)
    np.testing.assert_array_equal(robot.fk(np.stack([q, q])), robot.fk_batch(np.stack([q, q])))


def test_the_default_solve_is_the_full_path_bit_for_bit(robot):
    rng = np.random.default_rng(1)
    reach = robot.reach()
    T0 = robot.fk(robot.random_configurations(1, rng=rng)[0])
    optik.solve(robot, T0), optik.solve(robot, np.ascontiguousarray(T0[:3, 3]))  # built
    for k in range(12):
        q = robot.random_configurations(1, rng=rng)[0]
        T = robot.fk(q)
        far = T.copy()
        if np.isfinite(reach):  # unreachable
            far[:3, 3] *= 3 * reach / max(np.linalg.norm(far[:3, 3]), 1e-9)
        for target in (T, np.ascontiguousarray(T[:3, 3]), far, np.asfortranarray(T)):
            for q0 in (None, q + 0.1, robot.random_configurations(1, rng=rng)[0]):
                for method in ("auto", "lm"):
                    a = optik.solve(robot, target, q0=q0, method=method)
                    m = registry.get(method)
                    b = finish(robot, m.run(robot, target, q0, m.validate({})))
                    if "timeout" in (a.info.get("run_status"), b.info.get("run_status")):
                        # the 5 ms budget (CPU time) ended one of the two: another run
                        assert a.status == b.status == "unreachable" and not a.success
                        continue
                    assert type(a) is CompiledLMResult, (method, k)
                    assert a.q.tobytes() == b.q.tobytes(), (method, k)
                    assert (a.status, a.success, a.iterations, a.starts, a.position_error,
                            a.orientation_error, a.error_norm, a.info, a.message) == \
                        (b.status, b.success, b.iterations, b.starts, b.position_error,
                         b.orientation_error, b.error_norm, b.info, b.message)
                    b.time = a.time
                    assert a == b and b == a  # every field (the arrays by value)
    assert robot._default_ik[1] is not None and robot._default_ik[0] is not None
    assert robot._lm_thin is robot._default_ik[1]._thin or \
        robot._lm_thin is robot._default_ik[0]._thin  # the other kind: its partner


def _eager(robot, res):
    """The result the Python path builds (lm.method._result, then what solve does after it)
    from the statistics of the thin result ``res``: the reference, field by field."""
    stats = list(lm_method.thin_stats(res))
    assert len(res._x) == 8 * (robot.dof + len(stats)) and res._raw.base is res._x
    out = lm_method._result(res._raw.copy(), stats[:-1], res.q0, 0.0)
    if stats[-1]:
        out.info["requested"] = "auto"
    if not out.success:
        solver = robot._default_ik[res._pose]
        settle_unreachable_at(robot, out, res._target, frame=solver.frame, tol=1e-6)
    out = finish(robot, out)
    out.time = res.time
    return out


def _targets(robot, rng, scale):
    """A seeded pose, its position, and (for a bounded reach) the pose moved ``scale`` times
    the reach from the base: unreachable."""
    T = robot.fk(robot.random_configurations(1, rng=rng)[0])
    targets = [T, np.ascontiguousarray(T[:3, 3])]
    reach = robot.reach()
    if np.isfinite(reach):
        far = T.copy()
        far[:3, 3] *= scale * reach / max(np.linalg.norm(far[:3, 3]), 1e-9)
        targets.append(far)
    return targets


def test_the_lazy_result_equals_the_eager_one_field_by_field(robot):
    """The thin result (slots set in C, info / history / error norm made on access) against
    the Python path's eager one made from the same loop output, failures included; pickles
    and copies are plain IKResults equal to it."""
    rng = np.random.default_rng(5)
    reach = robot.reach()
    seen = set()
    wrapped = 0
    for k in range(10):
        for target in _targets(robot, rng, 2.5):
            for q0 in (None, robot.random_configurations(1, rng=rng)[0] * 3.0):
                optik.solve(robot, target, q0=q0)  # (the first call may build the solver)
                a = optik.solve(robot, target, q0=q0, method=("auto", "lm")[k % 2])
                assert type(a) is CompiledLMResult
                a._pose = target.shape == (4, 4)
                a._target = target[:3, 3] if a._pose else target
                b = _eager(robot, a)
                seen.add(a.status.value)
                for f in fields(IKResult):
                    x, y = getattr(a, f.name), getattr(b, f.name)
                    if isinstance(x, np.ndarray):
                        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f.name
                    elif f.name == "history":
                        assert x.q.tobytes() == y.q.tobytes() and \
                            x.error.tobytes() == y.error.tobytes()
                    else:
                        assert x == y and type(x) is type(y), f.name
                assert a == b and repr(a) == repr(b) and bool(a) == bool(b)
                for c in (pickle.loads(pickle.dumps(a)), copy.copy(a), copy.deepcopy(a)):
                    assert type(c) is IKResult and c == a
                a.info["mine"] = 1  # made once, then a plain (mutable) attribute
                assert a.info["mine"] == 1 and a.history is a.history
                wrapped += a.q is not a._raw  # an unlimited angle wrapped (finish, in Python)
    assert "converged" in seen
    assert bool(wrapped) == bool(robot._free_revolute.any())
    if np.isfinite(reach):
        assert "unreachable" in seen


def test_the_thin_solve_takes_strided_input_and_leaves_the_rest(robot):
    """Strided float64 arrays are read in C (the same answer); other dtypes, lists and
    options go down the full path, with its answer."""
    rng = np.random.default_rng(9)
    q = robot.random_configurations(1, rng=rng)[0]
    T = robot.fk(q)
    q0 = q + 0.05
    ref = optik.solve(robot, T, q0=q0)
    wide = np.zeros((robot.dof, 3))
    wide[:, 1] = q0
    Tw = np.zeros((4, 8))
    Tw[:, ::2] = T
    for target, start in ((T, wide[:, 1]), (Tw[:, ::2], q0), (np.asfortranarray(T), q0)):
        res = optik.solve(robot, target, q0=start)
        assert type(res) is CompiledLMResult and res.q.tobytes() == ref.q.tobytes()
    for target, start in ((T.astype(np.float32), q0), (T, q0.tolist()), (T.tolist(), q0),
                          (T, q0.astype(np.float32))):
        res = optik.solve(robot, target, q0=start)
        assert type(res) is IKResult and res.success
    assert optik.solve(robot, T, q0=q0, method="dls").method == "dls"


def test_the_default_solve_refuses_what_the_full_path_refuses(robot):
    T = robot.fk(np.full(robot.dof, 0.2))
    optik.solve(robot, T)
    bad = T.copy()
    bad[3] = [5.0, 5.0, 5.0, 6.0]
    with pytest.raises(optik.InvalidInputError):
        optik.solve(robot, bad)
    with pytest.raises(optik.NonFiniteError):
        optik.solve(robot, T, q0=np.full(robot.dof, np.nan))
    with pytest.raises(optik.ShapeError):
        optik.solve(robot, T, q0=np.zeros(robot.dof + 1))
    with pytest.raises(optik.NonFiniteError):
        optik.solve(robot, np.full(3, np.nan))
    with pytest.raises(optik.InvalidInputError):
        optik.solve("robot", T)
    res = optik.solve(robot, T.tolist())  # not an ndarray: the full path, the same answer
    assert res.q.tobytes() == optik.solve(robot, T).q.tobytes()


def test_named_frames_and_the_jacobian_batches_take_the_checked_c_calls(robot):
    """A named frame (world reference) and jacobian_batch / fk_jacobian_batch are bound to
    their C entries on first use (one dict probe by name, no tuple per call): the Python
    path's values bit for bit, and its errors for what the C checks refuse."""
    rng = np.random.default_rng(3)
    Q = robot.random_configurations(6, rng=rng)
    frames = [f for f in robot.model.frames if f != robot.tip][-2:]
    for frame in [*frames, None]:
        for entry, kind in (("fk", "fk"), ("jacobian", "jacobian"),
                            ("fk_jacobian", "fk_jacobian")):
            fn = getattr(robot, entry)
            ref = robot.function(kind, frame)
            fn(Q[0], frame)
            if frame is not None:
                assert getattr(robot, f"_{entry}_at")[frame] is ref.checked, entry
            for q in Q:
                a, b = fn(q, frame), ref(np.array(q))
                a = a if isinstance(a, tuple) else (a,)
                assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))
            with pytest.raises(optik.NonFiniteError):
                fn(np.full(robot.dof, np.nan), frame)
            with pytest.raises(optik.ShapeError):
                fn(np.zeros(robot.dof + 1), frame)
        for entry, kind in (("fk_batch", "fk"), ("jacobian_batch", "jacobian"),
                            ("fk_jacobian_batch", "fk_jacobian")):
            fn = getattr(robot, entry)
            want = robot.function(kind, frame).batch(Q)
            first = fn(Q, frame)
            bound = getattr(robot, f"_{entry}_tip") if frame is None else \
                getattr(robot, f"_{entry}_at")[frame]
            assert bound is robot.function(kind, frame).checked_batch, entry
            for X in (Q, np.asfortranarray(Q), Q.tolist()):
                out = fn(X, frame)
                out = out if isinstance(out, tuple) else (out,)
                assert all(x.flags.c_contiguous and x.tobytes() == y.tobytes()
                           for x, y in zip(out, want, strict=True)), entry
            assert type(first) is type(fn(Q, frame))
            with pytest.raises(optik.NonFiniteError):
                fn(np.stack([Q[0], np.full(robot.dof, np.inf)]), frame)
            with pytest.raises(optik.ShapeError):
                fn(np.zeros((2, robot.dof + 1)), frame)
    # the local reference keeps its own (checked) path, the same values
    J = robot.jacobian_batch(Q, reference="local")
    np.testing.assert_array_equal(J[2], robot.jacobian(Q[2], reference="local"))


def test_a_robot_subclass_keeps_the_full_path():
    class Mine(optik.Robot):
        pass

    base = optik.robots.load("ur5")
    robot = Mine(base.model)
    T = robot.fk(np.full(6, 0.3))
    for _ in range(2):
        res = optik.solve(robot, T)
        assert type(res) is IKResult and res.success
    assert robot._lm_thin(T, None, "auto") is None


def test_a_robot_and_its_thin_solve_are_freed():
    """The bound C call refers to its solver weakly: nothing keeps a dropped robot alive."""
    import gc
    import weakref

    robot = optik.robots.load("ur5")
    T = robot.fk(np.full(6, 0.3))
    optik.solve(robot, T), optik.solve(robot, T[:3, 3].copy())
    assert type(optik.solve(robot, T)) is CompiledLMResult
    refs = [weakref.ref(robot), *(weakref.ref(s) for s in robot._default_ik)]
    del robot
    gc.collect()
    assert all(r() is None for r in refs)


#: The default options, passed explicitly (the thin C call reads them too).
_DEFAULTS = {"tol": 1e-6, "tol_angle": 1e-5, "max_iter": 20, "restarts": 500, "seed": 0}
#: An option the thin C call does not take and that changes nothing: the same solve down the
#: general path (option validation, the method's run, finish).
_GENERAL = {"scene": None}


def _key(v):
    """A field's value as something ``==`` compares exactly (arrays: dtype and bytes)."""
    if isinstance(v, np.ndarray):
        return ("array", v.dtype.str, v.shape, v.tobytes())
    if hasattr(v, "error") and hasattr(v, "q"):  # a History
        return ("history", _key(v.q), _key(v.error))
    return (type(v), v)


def _differing(a, b):
    """The fields of two results (``time`` aside) that differ in type or value."""
    return [f.name for f in fields(IKResult)
            if f.name != "time" and _key(getattr(a, f.name)) != _key(getattr(b, f.name))]


def test_the_fast_path_and_the_general_path_agree_field_by_field(robot):
    """``solve(robot, T, q0=q0)`` (the thin C call) against the same call down the general
    path (validation, the method, finish): every field equal, on seeded reachable,
    unreachable and position targets, strided or not; the default options spelt out take
    the thin call too, with the same answer."""
    rng = np.random.default_rng(11)
    reach = robot.reach()
    T0 = robot.fk(robot.random_configurations(1, rng=rng)[0])
    optik.solve(robot, T0), optik.solve(robot, np.ascontiguousarray(T0[:3, 3]))  # both built
    kinds = set()
    for _ in range(8):
        q = robot.random_configurations(1, rng=rng)[0]
        T = robot.fk(q)
        targets = [T, np.ascontiguousarray(T[:3, 3]), T[::-1].copy()[::-1]]
        if np.isfinite(reach):
            far = T.copy()
            far[:3, 3] *= 2.0 * reach / max(np.linalg.norm(far[:3, 3]), 1e-9)
            targets.append(far)
        for target in targets:
            for q0 in (None, q + 0.05, robot.random_configurations(1, rng=rng)[0][::-1][::-1]):
                for method in ("auto", "lm"):
                    # (an unreachable target runs all 500 restarts: ~3.7 ms of the 5 ms
                    # budget at -O2, over it in a loaded CI run at -O1; 50 keep it in)
                    few = {"restarts": 50} if target is targets[-1] and np.isfinite(reach) \
                        else {}
                    a = optik.solve(robot, target, q0=q0, method=method, **few)
                    b = optik.solve(robot, target, q0=q0, method=method, **_GENERAL, **few)
                    c = optik.solve(robot, target, q0=q0, method=method,
                                    **{**_DEFAULTS, **few})
                    if "timeout" in (a.info.get("run_status"), b.info.get("run_status"),
                                     c.info.get("run_status"), a.status, b.status, c.status):
                        continue  # the 5 ms budget ended one of them: another run
                    assert type(a) is CompiledLMResult and type(b) is IKResult
                    assert type(c) is CompiledLMResult
                    kinds.add(a.status.value)
                    assert a.time >= 0.0 and b.time >= 0.0
                    assert _differing(a, b) == [] and _differing(c, b) == [], \
                        (method, target, q0)
    assert "converged" in kinds
    if np.isfinite(reach):
        assert "unreachable" in kinds


def _error_of(call):
    try:
        call()
    except optik.OptikError as e:
        return type(e), str(e)
    raise AssertionError("no error")


def test_the_fast_path_and_the_general_path_raise_alike(robot):
    """Bad input through the default call and through the general path: the same error
    class and text, whatever the C checks refused."""
    n = robot.dof
    T = robot.fk(np.full(n, 0.2))
    optik.solve(robot, T), optik.solve(robot, np.ascontiguousarray(T[:3, 3]))
    bad_pose = T.copy()
    bad_pose[3] = [5.0, 5.0, 5.0, 6.0]
    mirrored = T @ np.diag([-1.0, 1.0, 1.0, 1.0])
    cases = [(bad_pose, None), (mirrored, None), (np.full((4, 4), np.nan), None),
             (np.full(3, np.inf), None), (np.zeros((3, 3)), None), (np.zeros(5), None),
             (T, np.full(n, np.nan)), (T, np.zeros(n + 1)), (T, np.zeros((n, 1))),
             (T[:3, 3].copy(), np.full(n, -np.inf)), (T.astype(complex), None),
             (np.array(["a"] * 3), None)]
    for target, q0 in cases:
        for method in ("auto", "lm"):
            fast = _error_of(lambda t=target, s=q0, m=method: optik.solve(robot, t, q0=s,
                                                                         method=m))
            full = _error_of(lambda t=target, s=q0, m=method: optik.solve(
                robot, t, q0=s, method=m, **_GENERAL))
            spelt = _error_of(lambda t=target, s=q0, m=method: optik.solve(
                robot, t, q0=s, method=m, **_DEFAULTS))
            assert fast == full == spelt, (target, q0, method)
    for opts in (_GENERAL, _DEFAULTS):
        assert _error_of(lambda: optik.solve("robot", T)) == \
            _error_of(lambda o=opts: optik.solve("robot", T, **o))
        assert _error_of(lambda: optik.solve(robot, T, method="nope")) == \
            _error_of(lambda o=opts: optik.solve(robot, T, method="nope", **o))


def test_strided_and_broadcast_input_is_read_in_c(robot):
    """Negative, zero and non-unit strides of the target and the start: the thin call reads
    them in C (a CompiledLMResult) with the contiguous copy's answer, bit for bit."""
    rng = np.random.default_rng(4)
    q = robot.random_configurations(1, rng=rng)[0]
    T = robot.fk(q)
    ref = optik.solve(robot, T, q0=np.full(robot.dof, 0.1))
    starts = [np.broadcast_to(np.float64(0.1), (robot.dof,)),  # stride 0, read-only
              np.full(robot.dof, 0.1)[::-1], np.repeat(np.full(robot.dof, 0.1), 2)[::2]]
    targets = [T, T[::-1].copy()[::-1], T.T.copy().T, np.repeat(T, 2, axis=1)[:, ::2],
               np.repeat(T, 3, axis=0)[::3]]
    for target in targets:
        for start in starts:
            res = optik.solve(robot, target, q0=start)
            assert type(res) is CompiledLMResult
            assert res.q.tobytes() == ref.q.tobytes() and res.iterations == ref.iterations
            assert res.q0.tobytes() == ref.q0.tobytes()
    p = np.ascontiguousarray(T[:3, 3])
    ref = optik.solve(robot, p)
    for target in (p[::-1].copy()[::-1], np.repeat(p, 2)[::2], T[:3, 3]):
        res = optik.solve(robot, target)
        assert type(res) is CompiledLMResult and res.q.tobytes() == ref.q.tobytes()


#: The loop's plain options the thin C call reads, in sets whose answers do not depend on the
#: machine's speed (a time budget that ends a run is skipped where it does).
_OPTION_SETS = [
    {"tol": 1e-8}, {"tol": 1e-3}, {"tol": 1}, {"tol_angle": 1e-7}, {"tol_angle": 0.01},
    {"max_iter": 1}, {"max_iter": 7}, {"max_iterations": 60}, {"restarts": 0},
    {"restarts": 3}, {"restarts": 2000, "timeout": 0.002}, {"seed": 7}, {"seed": 2**63 - 1},
    {"timeout": 0.05}, {"timeout": None, "restarts": 20}, {"timeout": 1, "restarts": 4},
    {"select": "first"}, {"select": "closest", "restarts": 8, "timeout": None},
    {"select": "manipulability", "restarts": 8, "timeout": None},
    {"tol": 1e-4, "tol_angle": 1e-3, "max_iter": 30, "restarts": 5, "seed": 3,
     "timeout": None, "select": "closest", "frame": None},
]


def _timed_out(*results):
    return any("timeout" in (r.status, r.info.get("run_status")) for r in results)


def _verified(robot, res, target, opts, frame=None):
    """An independent check of a success: the FK of q within the tolerances, q within the
    limits."""
    if not res.success:
        return
    T = robot.fk(res.q, frame)
    tol = opts.get("tol", 1e-6)
    assert np.all(res.q >= robot.lower - 1e-12) and np.all(res.q <= robot.upper + 1e-12)
    if np.shape(target) == (3,):
        assert np.linalg.norm(T[:3, 3] - target) <= tol * (1 + 1e-9)
        return
    pos, rot = optik.spatial.pose_distance(T, target)
    assert pos <= tol * (1 + 1e-9) and rot <= opts.get("tol_angle", 1e-5) * (1 + 1e-9)


def test_the_loops_options_take_the_thin_call_with_the_general_paths_answer(robot):
    """Every plain option of the loop (tol, tol_angle, max_iter / max_iterations, restarts,
    seed, timeout, select, frame=None) is read in C: the thin call's result equals the
    general path's field by field, on seeded reachable, unreachable and position targets;
    every success checked by FK."""
    rng = np.random.default_rng(21)
    T0 = robot.fk(robot.random_configurations(1, rng=rng)[0])
    optik.solve(robot, T0), optik.solve(robot, np.ascontiguousarray(T0[:3, 3]))  # both built
    compared = set()
    for k, opts in enumerate(_OPTION_SETS):
        for target in _targets(robot, rng, 1.5):
            for q0 in (None, robot.random_configurations(1, rng=rng)[0]):
                method = ("auto", "lm")[k % 2]
                a = optik.solve(robot, target, q0=q0, method=method, **opts)
                b = optik.solve(robot, target, q0=q0, method=method, **opts, **_GENERAL)
                assert type(a) is CompiledLMResult and type(b) is IKResult, opts
                if _timed_out(a, b):
                    continue  # the budget ended one of the two: another run
                assert _differing(a, b) == [], (opts, target, q0)
                _verified(robot, a, target, opts)
                compared.add(k)
    assert len(compared) >= len(_OPTION_SETS) - 1


def test_a_named_frame_takes_its_own_thin_call(robot):
    """frame= a named frame: its solver's thin call (bound when the general path builds it,
    in robot._lm_thin_at) takes the call from the tip's, pose and position; frame= the tip is
    the tip's call. The general path's answers, field by field."""
    rng = np.random.default_rng(23)
    frame = [f for f in robot.model.frames if f != robot.tip][-1]
    T0 = robot.fk(robot.random_configurations(1, rng=rng)[0])
    optik.solve(robot, T0), optik.solve(robot, np.ascontiguousarray(T0[:3, 3]))  # the tip's
    for name in (frame, robot.tip):
        for kind in ("pose", "position"):
            q = robot.random_configurations(1, rng=rng)[0]
            T = robot.fk(q, name)
            target = T if kind == "pose" else np.ascontiguousarray(T[:3, 3])
            optik.solve(robot, target, frame=name)  # (the first call may build the solver)
            for q0 in (None, q + 0.05):
                a = optik.solve(robot, target, q0=q0, frame=name, restarts=5, timeout=None)
                b = optik.solve(robot, target, q0=q0, frame=name, restarts=5, timeout=None,
                                **_GENERAL)
                assert type(a) is CompiledLMResult and type(b) is IKResult, (name, kind)
                assert _differing(a, b) == [], (name, kind)
                _verified(robot, a, target, {}, name)
    assert frame in robot._lm_thin_at and robot.tip not in robot._lm_thin_at
    # a name that is no frame: the general path's error, whichever call is asked
    assert _error_of(lambda: optik.solve(robot, T, frame="no such frame")) == \
        _error_of(lambda: optik.solve(robot, T, frame="no such frame", **_GENERAL))


#: Values of the loop's options the C call refuses: the general path raises for each.
_BAD = [("tol", 0), ("tol", -1e-3), ("tol", float("nan")), ("tol", float("inf")),
        ("tol", "1e-6"), ("tol", True), ("tol", 10**400), ("tol", None), ("tol", [1e-6]),
        ("tol_angle", None), ("tol_angle", 0), ("tol_angle", -1.0), ("max_iter", 0),
        ("max_iter", -3), ("max_iter", 1.5), ("max_iter", True), ("max_iter", 2**30 + 1),
        ("max_iter", "3"), ("max_iter", None), ("max_iterations", 0), ("restarts", -1),
        ("restarts", 2**30 + 1), ("restarts", 1.0), ("restarts", False), ("seed", -1),
        ("seed", 2**63), ("seed", 1.5), ("seed", "x"), ("seed", True), ("timeout", 0),
        ("timeout", -1), ("timeout", float("nan")), ("timeout", float("inf")),
        ("timeout", "x"), ("timeout", True), ("select", "best"), ("select", 1),
        ("select", None), ("select", "First"), ("frame", 3), ("frame", b"tip"),
        ("bogus", 1)]


def test_bad_option_values_get_the_general_paths_error(robot):
    """A value the C checks refuse computes nothing there (the call says None) and reaches
    the general path's InvalidOptionError, the same class and text as with an option the
    thin call never reads."""
    T = robot.fk(np.full(robot.dof, 0.2))
    optik.solve(robot, T)
    for name, value in [*_BAD, ("both", None)]:
        opts = {"max_iter": 5, "max_iterations": 5} if name == "both" else {name: value}
        for method in ("auto", "lm"):
            assert robot._lm_thin(T, None, method, **opts) is None, (name, value)
            fast = _error_of(lambda m=method, o=opts: optik.solve(robot, T, method=m, **o))
            full = _error_of(lambda m=method, o=opts: optik.solve(robot, T, method=m, **o,
                                                                  **_GENERAL))
            assert fast == full, (name, value)
            assert fast[0] is optik.InvalidOptionError, (name, value)
            assert (name if name != "both" else "max_iter") in fast[1], fast


def test_what_the_c_call_leaves_to_the_general_path_has_its_answer(robot):
    """numpy scalars, a long solve (run interruptibly on a worker thread) and options of
    other methods take the general path; its answer equals the thin call's for the same
    values as Python numbers. seed=None draws a fresh seed in C too."""
    q = robot.random_configurations(1, rng=np.random.default_rng(2))[0]
    T = robot.fk(q)
    optik.solve(robot, T)
    plain = {"tol": 1e-7, "max_iter": 25, "seed": 4, "restarts": 3, "timeout": 0.01}
    ref = optik.solve(robot, T, q0=q + 0.1, **plain)
    assert type(ref) is CompiledLMResult
    numpy = {"tol": np.float64(1e-7), "max_iter": np.int64(25), "seed": np.uint8(4),
             "restarts": np.int32(3), "timeout": np.float32(0.01).item()}
    for k in numpy:
        opts = {**plain, k: numpy[k]}
        res = optik.solve(robot, T, q0=q + 0.1, **opts)
        assert type(res) is (CompiledLMResult if k == "timeout" else IKResult), k
        if not _timed_out(res, ref):
            assert _differing(res, ref) == [], k
    for long in ({"timeout": None, "restarts": 10**6}, {"timeout": 0.2, "restarts": 10**5},
                 {"timeout": 100, "max_iter": 10**5}):
        assert robot._lm_thin(T, None, "auto", **long) is None, long
    assert robot._lm_thin(T, None, "auto", timeout=0.1) is not None
    assert robot._lm_thin(T, None, "auto", task="pose") is None
    assert robot._lm_thin(T, None, "lm", scene=None) is None
    for _ in range(2):
        res = optik.solve(robot, T, seed=None)
        assert type(res) is CompiledLMResult
        _verified(robot, res, T, {})


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs sched_setaffinity")
def test_the_budget_is_cpu_time_counted_after_its_window():
    """The loop's budget (driver.c's lm_clock) is the solving thread's CPU time, counted once
    a window of wall time (a sixteenth of the budget, at most 0.1 ms) has passed: with a busy
    process on the same core the solve takes at least its budget of CPU time (a budget of
    wall time would stop it at about half) and at most the budget plus the window (and the
    call's own overhead)."""
    robot = optik.robots.load("panda")
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]  # beyond reach: the loop runs until the budget ends it
    optik.solve(robot, T, restarts=0)  # built
    mask = os.sched_getaffinity(0)
    cpu = min(mask)
    busy = subprocess.Popen([sys.executable, "-c", f"import os\nos.sched_setaffinity(0, "
                             f"{{{cpu}}})\nwhile True:\n    pass"])
    try:
        os.sched_setaffinity(0, {cpu})
        time.sleep(0.05)  # the competitor runs
        for budget in (0.003, 0.02):
            for method in ("auto", "lm"):
                c, t = time.thread_time(), time.perf_counter()
                res = optik.solve(robot, T, method=method, timeout=budget, restarts=10**6)
                used, wall = time.thread_time() - c, time.perf_counter() - t
                assert res.info["run_status"] == "timeout" and not res.success
                window = min(budget / 16, 1e-4)
                assert budget <= used <= budget + window + 0.1 * budget + 0.002, \
                    (budget, used, wall)
    finally:
        os.sched_setaffinity(0, mask)
        busy.kill()
        busy.wait()


# ---------------------------------------------------------------------------- the C entry
def test_optik_solve_is_the_c_entry_and_still_reads_as_the_function():
    """optik.solve is entry.c's callable standing for the Python function: the same
    signature (inspect, help), docstring, name and module; pickled and copied by name; bound
    like a function when it is a class attribute; the function's own errors for a bad
    call."""
    import inspect
    import pydoc

    from optik.solvers import api

    entry, impl = optik.solve, optik.solve.__wrapped__
    assert type(entry).__name__ == "CEntry" and inspect.isfunction(impl)
    assert api.solve is entry and impl.__code__.co_name == "solve"
    assert inspect.signature(entry) == inspect.signature(impl)
    assert (entry.__doc__, entry.__name__, entry.__qualname__, entry.__module__) == \
        (impl.__doc__, "solve", "solve", "optik.solvers.api")
    text = pydoc.render_doc(entry, renderer=pydoc.plaintext)
    assert f"solve{inspect.signature(impl)}" in text and "Solve one IK problem." in text
    for c in (pickle.loads(pickle.dumps(entry)), copy.copy(entry), copy.deepcopy(entry)):
        assert c is entry

    class Holder:
        run = entry

    robot = optik.robots.load("ur5")
    T = robot.fk(np.full(6, 0.3))
    with pytest.raises(TypeError) as fast:
        entry(robot, T, None)
    with pytest.raises(TypeError) as slow:
        impl(robot, T, None)
    assert str(fast.value) == str(slow.value)
    with pytest.raises(optik.InvalidInputError, match=r"robot must be an optik\.Robot"):
        Holder().run(T)  # bound: the Holder is the robot
    assert Holder.run is entry


def test_the_c_entry_answers_as_the_function(robot):
    """Through the C entry (thin calls handed on with their keywords as given) and through
    the Python function: the same results field by field, default and with options, both
    kinds, any keyword order, other methods and keyword robots included; a subclass of
    Robot takes the function."""
    impl = optik.solve.__wrapped__
    rng = np.random.default_rng(31)
    T0 = robot.fk(robot.random_configurations(1, rng=rng)[0])
    optik.solve(robot, T0), optik.solve(robot, np.ascontiguousarray(T0[:3, 3]))
    for target in _targets(robot, rng, 1.5):
        q0 = robot.random_configurations(1, rng=rng)[0]
        calls = [((robot, target), {}), ((robot, target), {"q0": q0}),
                 ((robot, target), {"tol": 1e-7, "q0": q0, "method": "lm", "restarts": 3}),
                 ((robot, target), {"method": "auto", "seed": 5, "timeout": None,
                                    "restarts": 2, "q0": q0}),
                 ((robot, target), {"method": "dls", "q0": q0}),
                 ((), {"robot": robot, "target": target, "q0": q0}),
                 ((robot, target), {"q0": q0.tolist(), "max_iter": 9})]
        for args, kw in calls:
            a, b = optik.solve(*args, **kw), impl(*args, **kw)
            if _timed_out(a, b):
                continue
            assert type(a) is type(b) and _differing(a, b) == [], kw
            if kw.get("method", "auto") != "dls" and type(kw.get("q0")) is not list:
                assert type(a) is CompiledLMResult, kw

    class Mine(optik.Robot):
        pass

    mine = Mine(robot.model)
    assert type(optik.solve(mine, T0)) is IKResult


def test_the_c_entry_compiles_without_warnings(tmp_path):
    """entry.c after the build layer's prelude, -Wall -Wextra -Werror, optik's compiler."""
    import sysconfig

    from optik.build import _codegen
    from optik.build._entry import entry_c

    inc = sysconfig.get_paths()["include"]
    src = tmp_path / "entry_unit.c"
    src.write_text(_codegen.EXT_PRELUDE + entry_c()
                   + "\nPyObject* (*const optik_lint_make)(PyObject*, PyObject* const*, "
                     "Py_ssize_t) = optik_entry_make;\n")
    proc = subprocess.run([optik.build.compiler(), "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror",
                           "-isystem", inc, "-isystem", np.get_include(), "-c", str(src), "-o",
                           str(tmp_path / "e.o")], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


def test_without_the_extension_optik_solve_is_the_function():
    """OPTIK_EXTENSION=0: no C entry, optik.solve is the Python function, same answers."""
    code = ("import inspect, numpy as np, optik\n"
            "r = optik.robots.load('planar2r')\n"
            "assert inspect.isfunction(optik.solve), optik.solve\n"
            "print(optik.solve(r, r.fk(np.array([0.3, 0.4]))[:3, 3]).q.tobytes().hex())\n")
    env = {**os.environ, "OPTIK_EXTENSION": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=False, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    robot = optik.robots.load("planar2r")
    want = optik.solve(robot, robot.fk(np.array([0.3, 0.4]))[:3, 3])
    assert out.stdout.strip().splitlines()[-1] == want.q.tobytes().hex()



def test_a_junk_method_is_an_unknown_method_through_every_path():
    """A method that is no str (an empty or structured array, a number, None), with and
    without options, through the C entry and the function: SolverNotFoundError (an empty
    array once raised numpy's ValueError comparing it with "analytic")."""
    robot = optik.robots.load("ur5")
    T = robot.fk(np.full(6, 0.3))
    optik.solve(robot, T)
    for junk in (np.array([]), np.zeros(3, dtype=[("x", "<f8")]), 3, None):
        for opts in ({}, {"tol": 1e-6}):
            for fn in (optik.solve, optik.solve.__wrapped__):
                with pytest.raises(optik.SolverNotFoundError):
                    fn(robot, T, method=junk, **opts)
