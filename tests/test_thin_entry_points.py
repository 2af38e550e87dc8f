"""The thin entry points of issue 23: ``robot.fk``, ``jacobian``, ``fk_jacobian``, ``fk_batch``
and the default ``optik.solve`` take one validated C call for the common input (the default
frame, a float64 array, no options), and the checked Python path for everything else.

The Python path is the reference: every thin call must give its answer bit for bit, and every
input the C checks refuse must reach the Python path's precise error.
"""

import copy
import pickle
import struct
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
    stats = list(struct.unpack(f"{len(res._x) // 8}d", res._x))
    out = lm_method._result(res._raw.copy(), stats[:-1], res.q0, 0.0)
    if stats[-1]:
        out.info["requested"] = "auto"
    if not out.success:
        solver = robot._default_ik[res._pose]
        settle_unreachable_at(robot, out, res._target, frame=solver.frame, tol=1e-6)
    out = finish(robot, out)
    out.time = res.time
    return out


def test_the_lazy_result_equals_the_eager_one_field_by_field(robot):
    """The thin result (slots set in C, info / history / error norm made on access) against
    the Python path's eager one made from the same loop output, failures included; pickles
    and copies are plain IKResults equal to it."""
    rng = np.random.default_rng(5)
    reach = robot.reach()
    seen = set()
    wrapped = 0
    for k in range(10):
        q = robot.random_configurations(1, rng=rng)[0]
        T = robot.fk(q)
        targets = [T, np.ascontiguousarray(T[:3, 3])]
        if np.isfinite(reach):
            far = T.copy()
            far[:3, 3] *= 2.5 * reach / max(np.linalg.norm(far[:3, 3]), 1e-9)
            targets.append(far)
        for target in targets:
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
