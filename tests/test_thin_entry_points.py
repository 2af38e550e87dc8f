"""The thin entry points of issue 23: ``robot.fk``, ``jacobian``, ``fk_jacobian``, ``fk_batch``
and the default ``optik.solve`` take one validated C call for the common input (the default
frame, a float64 array, no options), and the checked Python path for everything else.

The Python path is the reference: every thin call must give its answer bit for bit, and every
input the C checks refuse must reach the Python path's precise error.
"""

import numpy as np
import pytest

import optik
from optik.solvers import registry
from optik.solvers.result import finish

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
                    assert a.q.tobytes() == b.q.tobytes(), (method, k)
                    assert (a.status, a.success, a.iterations, a.starts, a.position_error,
                            a.orientation_error, a.info, a.message) == \
                        (b.status, b.success, b.iterations, b.starts, b.position_error,
                         b.orientation_error, b.info, b.message)
    assert robot._default_ik[1] is not None and robot._default_ik[0] is not None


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
