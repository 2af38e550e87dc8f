"""The compiled DiffIK step (issue 23): the whole QP step in C equals the Python step.

The reference is the Python path of the same DiffIK object's twin (the C step switched off),
on seeded random states, targets, weights, gains, active limits and constant rows; every
answer is also checked independently: within the box of the limits, and optimal for the QP
the Python path poses (the KKT conditions, from DAQP's multipliers of the Python solve).
"""

from __future__ import annotations

import numpy as np
import pytest

import optik
from optik.limits import JointPositionLimit, JointVelocityLimit, LinearConstraint
from optik.solvers.differential import cstep

pytestmark = pytest.mark.skipif(optik.build.backend() != "extension",
                                reason="the C step runs on the extension backend")


def _python_only(ik: optik.DiffIK) -> optik.DiffIK:
    """``ik`` with its C step switched off (the Python path every step)."""
    ik._cstep = (ik._fn, ik._box, None, None, None, None, None, None)
    return ik


def _uses_c(ik: optik.DiffIK) -> bool:
    return ik._cstep is not None and ik._cstep[2] is not None


@pytest.fixture(scope="module")
def panda():
    return optik.robots.load("panda")


def _pair(robot, make):
    a = make()
    b = _python_only(make())
    return a, b


def _close(a, b, what):
    """Bit for bit where the C step calls the ``daqp`` module's own DAQP (the Python path's
    machine code); 1e-9 relative with the vendored copy compiled here (the same algorithm,
    another compiler: rounding differs on ill-conditioned QPs, seen up to 7e-11)."""
    if cstep._daqp_module() is not None:
        np.testing.assert_array_equal(a, b, err_msg=what)
        return
    tol = 1e-9 * max(1.0, float(np.abs(b).max()))
    assert np.abs(a - b).max() <= tol, f"{what}: {np.abs(a - b).max():.3g} > {tol:.3g}"


def test_c_step_equals_the_python_step_over_random_states(panda):
    rng = np.random.default_rng(23)
    lo, hi = panda.lower, panda.upper
    qs = panda.random_configurations(40, rng=rng)
    # states at and just beyond the limits: the position box is active or collapsed
    qs[::5] = np.clip(qs[::5], lo, hi) * 0 + np.where(rng.random((8, 7)) < 0.5, lo, hi)
    qs[1::5] = qs[1::5] + rng.uniform(-0.05, 0.05, (8, 7))
    targets = panda.fk_batch(panda.random_configurations(40, rng=rng))
    for k, (q, T) in enumerate(zip(qs, targets, strict=True)):
        gain = float(rng.choice([1.0, 10.0, 100.0]))
        post = float(rng.choice([1e-6, 1e-3, 1.0]))
        damping = float(rng.choice([1e-12, 1e-8, 1e-3]))

        def make(T=T, q=q, gain=gain, post=post, damping=damping):
            return optik.DiffIK(panda, [optik.FrameTask(T, gain=gain),
                                        optik.PostureTask(q[::-1].copy(), weight=post)],
                                damping=damping)

        a, b = _pair(panda, make)
        for dt in (1e-3, 0.01):
            v, ref = a.step(q, dt), b.step(q, dt)
            assert _uses_c(a) and not _uses_c(b)
            _close(v, ref, f"state {k}, dt {dt}")
            box = b.limits(q, dt)
            assert np.all(v >= box.lb - 1e-12) and np.all(v <= box.ub + 1e-12)


def test_the_answer_is_the_optimum_of_the_qp(panda):
    """Independent of both paths: the KKT conditions of the QP the step poses."""
    rng = np.random.default_rng(5)
    for q in panda.random_configurations(10, rng=rng):
        T = panda.fk(np.clip(q + rng.normal(0, 0.4, 7), panda.lower, panda.upper))
        ik = optik.DiffIK(panda, [optik.FrameTask(T), optik.PostureTask(q, weight=1e-3)],
                          damping=1e-6)
        v = ik.step(q, 0.01)
        assert _uses_c(ik)
        out = ik.evaluate(q)
        H, c = out[0] + ik._Hreg, out[1]
        lb, ub = ik.limits(q, 0.01).lb, ik.limits(q, 0.01).ub
        grad = H @ v + c  # = -z: z_i <= 0 at the lower bound, >= 0 at the upper, 0 inside
        tol = 1e-7 * max(1.0, float(np.abs(c).max()))
        for i in range(7):
            if v[i] <= lb[i] + 1e-9:
                assert grad[i] >= -tol
            elif v[i] >= ub[i] - 1e-9:
                assert grad[i] <= tol
            else:
                assert abs(grad[i]) <= tol


def test_retargets_feedforward_weights_and_constant_rows(panda):
    rng = np.random.default_rng(8)
    qs = panda.random_configurations(12, rng=rng)
    Ts = panda.fk_batch(panda.random_configurations(12, rng=rng))
    A = rng.normal(size=(3, 7))
    b = rng.uniform(0.05, 0.5, 3)

    def make():
        limits = [JointPositionLimit(gain=0.8), JointVelocityLimit(),
                  LinearConstraint(A, b, name="rows")]
        return optik.DiffIK(panda, [optik.FrameTask(Ts[0]),
                                    optik.PostureTask(qs[0], weight=1e-2)],
                            limits=limits, W=rng.uniform(0, 1e-3, 7))

    a, ref = _pair(panda, make)
    ref._W = a._W
    ref._Hreg = a._Hreg
    for i, q in enumerate(qs):
        for ik in (a, ref):
            ik.tasks[0].target = Ts[i]
            ik.tasks[0].weights = [1, 1, 1, 0.5 + 0.5 * (i % 2), 1, 1]
            ik.tasks[1].q_ref = qs[i - 1]
            ik.damping = 1e-6 * (1 + i)
        ff = [rng.normal(size=6), None]
        v, w = a.step(q, 0.01, feedforward=ff), ref.step(q, 0.01, feedforward=ff)
        assert _uses_c(a)
        _close(v, w, f"step {i}")
        assert np.all(A @ v <= b + 1e-6)


def test_other_configurations_run_the_python_path(panda):
    q = panda.random_configurations(1, rng=1)[0]
    T = panda.fk(q + 0.1)
    frame = optik.FrameTask(T)
    post = optik.PostureTask(q, weight=1e-3)
    prio = optik.PostureTask(q, weight=1e-3)
    prio.priority = 1
    others = {
        "hard task": optik.DiffIK(panda, [post], equality=[optik.FrameTask(T)]),
        "priorities": optik.DiffIK(panda, [frame, prio]),
        "verify": optik.DiffIK(panda, [frame, post], verify=True),
        "options": optik.DiffIK(panda, [frame, post], backend_options={"iter_limit": 500}),
        "two position limits": optik.DiffIK(panda, [frame, post], limits=[
            JointPositionLimit(), JointPositionLimit(gain=0.2)]),
    }
    if "quadprog" in optik.qp.available_backends():
        others["quadprog"] = optik.DiffIK(panda, [frame, post], backend="quadprog")
    for name, ik in others.items():
        ik.step(q, 0.01)
        assert not _uses_c(ik), name
    ik = optik.DiffIK(panda, [frame, post])
    ik.step(q, 0.01)
    assert _uses_c(ik)
    ik.limits = [JointPositionLimit(), JointPositionLimit(gain=0.2)]  # the C step let go
    ik.step(q, 0.01)
    assert not _uses_c(ik)
    ik.limits = None
    ik.step(q, 0.01)
    assert _uses_c(ik)


def test_errors_and_failures_are_those_of_the_python_path(panda):
    q = panda.random_configurations(1, rng=2)[0]
    ik = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q)), optik.PostureTask(q)])
    ik.step(q, 0.01)
    assert _uses_c(ik)
    with pytest.raises(optik.NonFiniteError):
        ik.step(np.r_[q[:6], np.nan], 0.01)
    with pytest.raises(optik.ShapeError):
        ik.step(q[:6], 0.01)
    with pytest.raises(optik.InvalidInputError, match="dt"):
        ik.step(q, -1.0)
    # far outside the limits with no velocity limit: the box is out of scale, Python says so
    far = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q))], limits=[JointPositionLimit()])
    far.step(q, 0.01)
    assert _uses_c(far)
    with pytest.raises(optik.InvalidInputError, match="outside the joint limits"):
        far.step(q + 1e160, 0.01)
    # crossed rows: infeasible, with the evidence of the Python path
    bad = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q))], limits=[
        JointVelocityLimit(), LinearConstraint(np.vstack([np.eye(7)[:1], -np.eye(7)[:1]]),
                                               [-1.0, -1.0])])
    with pytest.raises(optik.InfeasibleStepError) as exc:
        bad.step(q, 0.01)
    assert not exc.value.result.found and _uses_c(bad)


def test_no_c_step_without_the_extension(panda, monkeypatch):
    monkeypatch.setattr(cstep, "backend", lambda: "ctypes")
    q = panda.random_configurations(1, rng=3)[0]
    ik = optik.DiffIK(optik.robots.load("panda"), [optik.FrameTask(panda.fk(q))])
    v = ik.step(q, 0.01)
    assert not _uses_c(ik) and v.shape == (7,)


@pytest.mark.slow
def test_the_vendored_daqp_solves_as_the_module_does(panda, monkeypatch):
    """The fallback DAQP (vendored sources, compiled here) on the QPs of the first test."""
    monkeypatch.setattr(cstep, "_daqp_module", lambda: None)
    monkeypatch.setattr(cstep, "_daqp", [])
    lib = cstep.daqp_library()
    assert lib._name.endswith(".so") and "daqp" in lib._name
    rng = np.random.default_rng(4)
    cs = None
    try:
        for q in panda.random_configurations(20, rng=rng):
            T = panda.fk(panda.random_configurations(1, rng=rng)[0])
            a, b = _pair(panda, lambda T=T, q=q: optik.DiffIK(
                panda, [optik.FrameTask(T, gain=30.0), optik.PostureTask(q, weight=1e-4)]))
            cs = cstep.CompiledStep(a._fn.function, a._box_fn.function, 0)  # bound to the copy
            v = cs.step(a._args(q, None), 100.0, a._Hreg, None, None)
            ref = b.step(q, 0.01)
            assert np.abs(v - ref).max() <= 1e-9 * max(1.0, float(np.abs(ref).max()))
    finally:  # the library is shared: bound to the module's DAQP again
        monkeypatch.undo()
        cstep._daqp.clear()
        if cs is not None:
            cstep.CompiledStep(a._fn.function, a._box_fn.function, 0)


def test_the_vendored_daqp_is_credited():
    from pathlib import Path

    root = Path(optik.__file__).parent / "_vendor" / "daqp"
    assert "MIT License" in (root / "LICENSE").read_text()
    assert "Arnström" in (root / "LICENSE").read_text()
    assert (root / "src" / "api.c").exists() and cstep.DAQP_VERSION in (
        root / "README.md").read_text()


def test_the_thin_step_takes_what_the_full_step_takes(panda):
    """``ik.step`` in one C call: the same answer for every form of q and dt; the forms it
    does not take (a list, an int dt, a numpy float, feed-forward) run the full path."""
    rng = np.random.default_rng(11)
    q = panda.random_configurations(1, rng=rng)[0]
    T = panda.fk(panda.random_configurations(1, rng=rng)[0])
    a, b = _pair(panda, lambda: optik.DiffIK(panda, [optik.FrameTask(T, gain=5.0),
                                                     optik.PostureTask(q, weight=1e-2)]))
    ref = b.step(q, 0.01)
    a.step(q, 0.01)
    thin = a._cstep[5]
    assert thin is not None
    np.testing.assert_array_equal(thin(a, q, 0.01), ref)
    for qq, dt in ((q, 0.01), (list(q), 0.01), (q, np.float64(0.01)), (q.astype(">f8"), 0.01)):
        _close(a.step(qq, dt), ref, f"{type(qq).__name__}, {type(dt).__name__}")
    assert thin(a, list(q), 0.01) is None and thin(a, q, 1) is None and thin(a, q, -0.01) is None
    assert thin(a, np.r_[q[:6], np.inf], 0.01) is None and thin(a, q[:6], 0.01) is None
    _close(a.step(q, 1), b.step(q, 1), "int dt")
    ff = [np.ones(6), None]
    _close(a.step(q, 0.01, feedforward=ff), b.step(q, 0.01, feedforward=ff), "feedforward")
    # a change of structure: the thin step refuses until the full path has rebuilt
    a.tasks[0].gain = 50.0
    b.tasks[0].gain = 50.0
    _close(a.step(q, 0.01), b.step(q, 0.01), "gain")
    a.tasks[0].frame = "link7"
    b.tasks[0].frame = "link7"
    assert thin(a, q, 0.01) is None  # _version moved on: the full step rebuilds first
    _close(a.step(q, 0.01), b.step(q, 0.01), "frame")
    a.tasks[1].priority = 0
    a.tasks.append(optik.PostureTask(q, weight=1e-3))
    b.tasks.append(optik.PostureTask(q, weight=1e-3))
    _close(a.step(q, 0.01), b.step(q, 0.01), "a task appended in place")


def test_tasks_with_an_update_hook_run_their_hook(panda):
    """A task with ``update(q)`` is updated before every step, C step or not."""
    calls = []

    class Hooked(optik.PostureTask):
        def update(self, q):
            calls.append(np.array(q))

    q = panda.random_configurations(1, rng=5)[0]
    ik = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q)), Hooked(q)])
    for _ in range(3):
        ik.step(q, 0.01)
    assert len(calls) == 3 and all(np.array_equal(c, q) for c in calls)


def test_gains_per_step_go_the_full_way_with_the_same_answer(panda):
    """``DiffIK(gain_per_step=True)`` and a task's ``gain_per_step``: K = alpha / dt."""
    q = panda.random_configurations(1, rng=9)[0]
    T = panda.fk(panda.random_configurations(1, rng=9)[0])
    for kwargs, fgain in (({"gain_per_step": True}, {"gain": 0.5}), ({}, {"gain_per_step": 0.3})):
        def make(kwargs=kwargs, fgain=fgain):
            return optik.DiffIK(panda, [optik.FrameTask(T, **fgain),
                                        optik.PostureTask(q, weight=1e-2, gain=0.0)], **kwargs)

        a, b = _pair(panda, make)
        for dt in (0.01, 0.002):
            _close(a.step(q, dt), b.step(q, dt), f"{kwargs} {fgain} dt {dt}")
        assert _uses_c(a) and a._cstep[5](a, q, 0.01) is None


def test_step_batch_rows_equal_single_steps_on_any_worker_count(panda):
    rng = np.random.default_rng(31)
    Q = panda.random_configurations(60, rng=rng)
    Q[::7] = panda.upper  # some rows at the limits
    T = panda.fk_batch(panda.random_configurations(60, rng=rng))

    def make():
        return optik.DiffIK(panda, [optik.FrameTask(T[0], gain=20.0),
                                    optik.PostureTask(Q[0], weight=1e-3)])

    a, b = _pair(panda, make)
    keep = a.tasks[0].target
    V1 = a.step_batch(Q, 0.01, targets=T, workers=1)
    for w in (2, 3, 64):
        np.testing.assert_array_equal(a.step_batch(Q, 0.01, targets=T, workers=w), V1)
    np.testing.assert_array_equal(a.tasks[0].target, keep)  # left as it was
    for i in range(60):
        b.tasks[0].target = T[i]
        _close(V1[i], b.step(Q[i], 0.01), f"row {i}")
    b.tasks[0].target = keep
    V0 = a.step_batch(Q, 0.01)  # no targets: every row with the tasks as they are
    for i in range(0, 60, 6):
        _close(V0[i], b.step(Q[i], 0.01), f"row {i} without targets")
    # a configuration without the C step gives the same rows through step()
    slow = optik.DiffIK(panda, [optik.FrameTask(T[0], gain=20.0),
                                optik.PostureTask(Q[0], weight=1e-3)], verify=True)
    Vs = slow.step_batch(Q[:10], 0.01, targets=T[:10])
    assert not _uses_c(slow)
    np.testing.assert_allclose(Vs, V1[:10], atol=1e-9)
    assert a.step_batch(np.zeros((0, 7)), 0.01).shape == (0, 7)


def test_step_batch_refuses_bad_input_and_reports_failed_rows(panda):
    q = panda.random_configurations(3, rng=4)
    ik = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q[0])), optik.PostureTask(q[0])])
    with pytest.raises(optik.ShapeError):
        ik.step_batch(q[:, :6], 0.01)
    with pytest.raises(optik.NonFiniteError):
        ik.step_batch(np.r_[q[:2], [[np.nan] * 7]], 0.01)
    with pytest.raises(optik.ShapeError):
        ik.step_batch(q, 0.01, targets=np.zeros((2, 4, 4)))
    with pytest.raises(optik.InvalidInputError, match="workers"):
        ik.step_batch(q, 0.01, workers=0)
    with pytest.raises(optik.InvalidInputError, match="dt"):
        ik.step_batch(q, 0.0)
    bad = panda.fk_batch(q)
    bad[1, :3, :3] *= 2.0  # not a rotation: the target setter's own error
    with pytest.raises(optik.InvalidInputError):
        ik.step_batch(q, 0.01, targets=bad)
    post = optik.DiffIK(panda, [optik.PostureTask(q[0])])
    with pytest.raises(optik.InvalidInputError, match="FrameTask"):
        post.step_batch(q, 0.01, targets=panda.fk_batch(q))
    crossed = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q[0]))], limits=[
        JointVelocityLimit(), LinearConstraint(np.vstack([np.eye(7)[:1], -np.eye(7)[:1]]),
                                               [-1.0, -1.0])])
    with pytest.raises(optik.InfeasibleStepError):
        crossed.step_batch(q, 0.01)


def test_previous_velocity_and_velocity_dependent_limits(panda):
    """A C step sets ``previous_velocity`` as the Python step does; acceleration limits (which
    read it) and configuration-dependent rows run the Python path."""
    q = panda.random_configurations(1, rng=12)[0]
    T = panda.fk(panda.random_configurations(1, rng=13)[0])
    a, b = _pair(panda, lambda: optik.DiffIK(panda, [optik.FrameTask(T, gain=10.0),
                                                     optik.PostureTask(q, weight=1e-2)]))
    for _ in range(2):
        v, w = a.step(q, 0.01), b.step(q, 0.01)
        np.testing.assert_array_equal(a.previous_velocity, v)
        np.testing.assert_array_equal(b.previous_velocity, w)
        v[:] = 0.0  # the caller's array is not the state
        assert np.abs(a.previous_velocity).max() > 0
    keep = a.previous_velocity
    a.step_batch(panda.random_configurations(5, rng=1), 0.01)
    np.testing.assert_array_equal(a.previous_velocity, keep)
    acc = optik.DiffIK(panda, [optik.FrameTask(T)], limits=[
        JointPositionLimit(), JointVelocityLimit(), optik.JointAccelerationLimit(5.0)])
    acc.step(q, 0.01)
    assert not _uses_c(acc)


def test_the_kept_daqp_workspace_carries_nothing_from_step_to_step(panda):
    """DAQP's workspace is kept between solves (one per structure, shared by every DiffIK of
    it): steps of two DiffIKs in turn, a singular cost (proximal iterations), an infeasible
    box (the workspace dropped) and the steps after them equal fresh solves."""
    rng = np.random.default_rng(41)
    qs = panda.random_configurations(24, rng=rng)
    Ts = panda.fk_batch(panda.random_configurations(24, rng=rng))

    def make(k):
        return lambda: optik.DiffIK(panda, [optik.FrameTask(Ts[k], gain=30.0),
                                            optik.PostureTask(qs[k], weight=1e-3)],
                                    damping=1e-10,
                                    limits=[JointPositionLimit(), JointVelocityLimit()])

    pairs = [_pair(panda, make(0)), _pair(panda, make(1))]
    beyond = panda.upper + 0.5  # past the upper limits by more than vmax dt: lb = ub
    for i, q in enumerate(qs):
        a, b = pairs[i % 2]
        a.tasks[0].target = b.tasks[0].target = Ts[i]
        if i % 5 == 3:  # the posture and damping off: J^T J of the frame alone is singular
            a.tasks[1].weight = b.tasks[1].weight = 1e-200
            a.damping = b.damping = 0.0
        elif i % 5 == 4:
            a.tasks[1].weight = b.tasks[1].weight = 1e-3
            a.damping = b.damping = 1e-10
        _close(a.step(q, 0.01), b.step(q, 0.01), f"step {i}")
        assert _uses_c(a)
        if i % 7 == 2:
            _close(a.step(beyond, 0.01), b.step(beyond, 0.01), f"step {i}, a collapsed box")
            w = a.tasks[1].weight
            a.tasks[1].weight = b.tasks[1].weight = 1e200  # (w e)^2 overflows: H not finite
            for ik in (b, a):
                with pytest.raises(optik.InfeasibleStepError, match=r"numerical_error|finite"):
                    ik.step(q, 0.01)
            a.tasks[1].weight = b.tasks[1].weight = w


def test_track_batch_rows_equal_single_tracks(panda):
    rng = np.random.default_rng(17)
    N, K, dt = 5, 12, 0.01
    Q0 = panda.random_configurations(N, rng=rng)
    Q0[0] = panda.upper  # a run starting at the limits
    Qg = np.clip(Q0 + rng.normal(0.0, 0.3, Q0.shape), panda.lower, panda.upper)
    targets = np.stack([panda.fk_batch(Q0 + s * (Qg - Q0)) for s in np.linspace(0, 1, K + 1)])
    ik = optik.DiffIK(panda, [optik.FrameTask(targets[0, 0], gain=20.0),
                              optik.PostureTask(panda.q("middle"), weight=1e-3)])
    keep, v_keep = ik.tasks[0].target, ik.previous_velocity
    r1 = ik.track_batch(Q0, targets, dt)
    r2 = ik.track_batch(Q0, targets, dt, workers=2)
    np.testing.assert_array_equal(r1.q, r2.q)
    np.testing.assert_array_equal(ik.tasks[0].target, keep)
    np.testing.assert_array_equal(ik.previous_velocity, v_keep)
    assert r1.q.shape == (N, K + 1, 7) and r1.qdot.shape == (N, K, 7) and r1.steps == K
    for i in range(N):
        one = ik.track(Q0[i], lambda t, i=i: targets[round(t / dt), i], dt, steps=K,
                       feedforward=False)
        _close(r1.q[i], one.q, f"run {i} q")
        _close(r1.qdot[i], one.qdot, f"run {i} qdot")
        np.testing.assert_allclose(r1.position_error[i], one.position_error, atol=1e-12)
        np.testing.assert_allclose(r1.orientation_error[i], one.orientation_error, atol=1e-9)
        assert list(r1.step_status[i]) == list(one.step_status)
        assert r1.status[i] == str(one.status)
    # independent: the recorded errors are those of the FK of the recorded configurations
    Tq = panda.fk(r1.q[2, -1])
    assert abs(r1.position_error[2, -1]
               - np.linalg.norm(Tq[:3, 3] - targets[-1, 2, :3, 3])) <= 1e-12
    assert abs(r1.orientation_error[2, -1]
               - optik.spatial.angle_between(Tq[:3, :3], targets[-1, 2, :3, :3])) <= 1e-9
    assert np.all(r1.q >= panda.lower - 1e-9) and np.all(r1.q <= panda.upper + 1e-9)
    # limits that read the previous velocity: the Python step, each run from its own
    acc = optik.DiffIK(panda, [optik.FrameTask(targets[0, 0], gain=20.0)], limits=[
        JointPositionLimit(), JointVelocityLimit(), optik.JointAccelerationLimit(20.0)])
    ra = acc.track_batch(Q0[1:4], targets[:6, 1:4], dt)
    assert not _uses_c(acc)
    for i in range(3):
        one = acc.track(Q0[1 + i], lambda t, i=i: targets[round(t / dt), 1 + i], dt, steps=5,
                        feedforward=False)
        acc.previous_velocity = None
        np.testing.assert_array_equal(ra.q[i], one.q)
    with pytest.raises(optik.InvalidInputError, match="targets"):
        ik.track_batch(Q0, targets[0], dt)
    with pytest.raises(optik.ShapeError):
        ik.track_batch(Q0[:3], targets, dt)
    post = optik.DiffIK(panda, [optik.PostureTask(Q0[0])])
    with pytest.raises(optik.InvalidInputError, match="FrameTask"):
        post.track_batch(Q0, targets, dt)


def test_method_qp_iterates_the_c_step_with_the_python_answers(panda, monkeypatch):
    from optik.solvers.differential.diffik import DiffIK

    calls = []
    c_step = DiffIK._c_step

    def counted(self, q, dt):
        v = c_step(self, q, dt)
        calls.append(v is not None)
        return v

    qs = panda.random_configurations(4, rng=21)
    monkeypatch.setattr(DiffIK, "_c_step", counted)  # (step_unchecked's first try)
    fast = [optik.solve(panda, panda.fk(q), method="qp", seed=i, restarts=3)
            for i, q in enumerate(qs)]
    assert calls and all(calls)
    monkeypatch.setattr(DiffIK, "_c_step", lambda self, q, dt: None)  # the Python path
    slow = [optik.solve(panda, panda.fk(q), method="qp", seed=i, restarts=3)
            for i, q in enumerate(qs)]
    for i, (x, y) in enumerate(zip(fast, slow, strict=True)):
        assert x.success == y.success and x.iterations == y.iterations
        _close(x.q, y.q, f"pose {i}")
        T = panda.fk(x.q)
        if x.success:
            assert np.linalg.norm(T[:3, 3] - panda.fk(qs[i])[:3, 3]) <= 1e-6
            assert panda.within_limits(x.q)


def test_step_batch_takes_the_targets_the_setter_takes_as_they_are(panda):
    """The C loop's rigidity check (cstep.c cs_rigid) decides as FrameTask.target's fast
    check: poses near its tolerance, a -0.0 in the last row, each row as the setter has it."""
    rng = np.random.default_rng(50)
    Q = panda.random_configurations(24, rng=rng)
    T = panda.fk_batch(panda.random_configurations(24, rng=rng))
    for k in range(20):  # columns off orthonormal by 2e-7 ... 1.1e-6
        T[k, :3, :3] *= 1.0 + (k + 1) * 5.5e-8
    T[20, 3, :3] = -0.0
    T[21, 3, 0] = 1e-300
    ik = optik.DiffIK(panda, [optik.FrameTask(T[22], gain=20.0),
                              optik.PostureTask(Q[0], weight=1e-3)])
    ref = optik.DiffIK(panda, [optik.FrameTask(T[22], gain=20.0),
                               optik.PostureTask(Q[0], weight=1e-3)])
    _python_only(ref)
    ok = []
    for i in range(24):
        try:
            ref.tasks[0].target = T[i]
        except optik.InvalidInputError:
            continue
        ok.append((i, ref.step(Q[i], 0.01)))
    rows = [i for i, _ in ok]
    assert 10 <= len(rows) < 24  # both sides of the tolerance
    V = ik.step_batch(Q[rows], 0.01, targets=T[rows], workers=2)
    for k, (i, v) in enumerate(ok):
        _close(V[k], v, f"row {i}")


# ---------------------------------------------------------------- the thin step's handle
def _fresh(ik: optik.DiffIK, q: np.ndarray, dt: float) -> np.ndarray:
    """The Python path's answer for ``ik`` as it is now (``_fast``: the twin of the C step),
    ``ik``'s state left as it was."""
    with ik._lock:
        v_prev = ik._v_prev
        if ik._stale():
            ik._refresh()
        sol = ik._fast(q, dt, None)
        ik._v_prev = v_prev
    assert sol is not None and sol.found
    return sol.x.copy()


def _handle_used(ik: optik.DiffIK) -> bool:
    from optik.tasks.base import MUTATIONS

    h = ik.__dict__.get("_cs_handle")
    if h is None:
        return False
    return int(np.frombuffer(h[0], dtype=np.int64, count=1)[0]) == MUTATIONS[0]


def test_every_change_reaches_the_next_thin_step(panda):
    """Each mutation a user can make changes the next C step's answer as the Python path's
    (its twin ``_fast`` on the same object, 1e-12): through the handle where nothing counted
    changed, through a full read where something did."""
    rng = np.random.default_rng(41)
    Q = panda.random_configurations(30, rng=rng)
    Ts = panda.fk_batch(np.clip(Q + rng.normal(0, 0.05, Q.shape), panda.lower, panda.upper))
    frame = optik.FrameTask(Ts[0], gain=20.0)
    post = optik.PostureTask(Q[0], weight=1e-2, gain=2.0)
    ik = optik.DiffIK(panda, [frame, post], damping=1e-8)
    extra = optik.PostureTask(Q[3], weight=0.3)

    def set_limits_tight():
        ik.limits = [JointPositionLimit(gain=0.5), JointVelocityLimit(
            velocity=0.3 * panda.velocity_limits)]

    changes = [
        ("new target", lambda: setattr(frame, "target", Ts[5])),
        ("new target, same array refilled", lambda: setattr(frame, "target", Ts[6].copy())),
        ("new posture reference", lambda: setattr(post, "q_ref", Q[7])),
        ("posture target alias", lambda: setattr(post, "target", Q[8])),
        ("frame weights, same rows", lambda: setattr(frame, "weights", [1, 1, 1, .2, .2, .2])),
        ("frame weights, a row dropped", lambda: setattr(frame, "weights", [1, 1, 0, 1, 1, 1])),
        ("posture weight", lambda: setattr(post, "weight", 0.5)),
        ("frame gain", lambda: setattr(frame, "gain", 3.0)),
        ("posture gain", lambda: setattr(post, "gain", 0.0)),
        ("damping", lambda: setattr(ik, "damping", 1e-3)),
        ("W", lambda: setattr(ik, "W", rng.uniform(0, 1e-2, 7))),
        ("lm_damping", lambda: setattr(ik, "lm_damping", 1e-2)),
        ("a task appended in place", lambda: ik.tasks.append(extra)),
        ("a task replaced in place", lambda: ik.tasks.__setitem__(2, optik.PostureTask(
            Q[9], weight=0.1))),
        ("a task removed in place", lambda: ik.tasks.pop()),
        ("the task list assigned", lambda: setattr(ik, "tasks", [frame, post, extra])),
        ("the task list reordered in place", lambda: ik.tasks.reverse()),
        ("limits assigned", set_limits_tight),
        ("a limit added", lambda: setattr(ik, "limits", [*ik.limits.limits, LinearConstraint(
            rng.normal(size=(2, 7)), [0.3, 0.3])])),
        ("limits back to the default", lambda: setattr(ik, "limits", None)),
        ("jacobian", lambda: setattr(ik, "jacobian", "geometric")),
        ("frame error kind", lambda: setattr(frame, "error", "quaternion")),
        ("private target write", lambda: frame.__dict__.__setitem__("_T_d", Ts[11].copy())),
    ]
    for k, (what, change) in enumerate(changes):
        q = Q[10 + k % 20]
        ik.step(q, 0.01)
        ik.step(q, 0.01)  # (a handle made at this state)
        change()
        for j in range(3):  # the first step after the change, and the handle's next ones
            qj = Q[(k + 3 * j) % 30]
            ref = _fresh(ik, qj, 0.01)
            v = ik.step(qj, 0.01)
            np.testing.assert_allclose(v, ref, rtol=0, atol=1e-12, err_msg=f"{what}, step {j}")
            np.testing.assert_array_equal(ik.previous_velocity, v)
            box = ik.limits(qj, 0.01)
            assert np.all(v >= box.lb - 1e-12) and np.all(v <= box.ub + 1e-12), what
        if ik._nL == 1 and not ik._equality:
            assert _handle_used(ik), what  # (the steps after a change run in C again)


def test_priorities_and_hard_tasks_set_after_the_handle_leave_it(panda):
    rng = np.random.default_rng(43)
    q = panda.random_configurations(1, rng=rng)[0]
    T = panda.fk(np.clip(q + 0.05, panda.lower, panda.upper))
    frame, post = optik.FrameTask(T), optik.PostureTask(q[::-1].copy(), weight=1e-2)
    ik = optik.DiffIK(panda, [frame, post])
    ik.step(q, 0.01)
    ik.step(q, 0.01)
    assert _handle_used(ik)
    thin = ik._cstep[5]
    post.priority = 1  # two levels: the C step lets go, the Python path solves both
    assert thin(ik, q, 0.01) is None
    twin = optik.DiffIK(panda, [optik.FrameTask(T), optik.PostureTask(q[::-1].copy(),
                                                                      weight=1e-2)])
    twin.tasks[1].priority = 1
    np.testing.assert_array_equal(ik.step(q, 0.01), twin.step(q, 0.01))
    post.priority = 0
    ik.step(q, 0.01)
    ik.equality.append(optik.PostureTask(q, weight=1.0))  # a hard task, added in place
    assert thin(ik, q, 0.01) is None
    v = ik.step(q, 0.01)
    np.testing.assert_allclose(v, 0.0, atol=1e-9)  # (the hard posture holds q)


def test_the_thin_step_waits_for_a_lock_another_thread_holds(panda):
    import threading

    q = panda.random_configurations(1, rng=44)[0]
    ik = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q + 0.01))])
    v0 = ik.step(q, 0.01)
    ik.step(q, 0.01)
    thin = ik._cstep[5]
    held, go = threading.Event(), threading.Event()

    def hold():
        with ik._lock:
            held.set()
            go.wait(10)

    t = threading.Thread(target=hold)
    t.start()
    held.wait(10)
    try:
        assert thin(ik, q, 0.01) is None  # another thread holds it: the Python path waits
    finally:
        go.set()
        t.join()
    with ik._lock:  # held by this thread: the thin step runs
        np.testing.assert_array_equal(thin(ik, q, 0.01), v0)


def test_the_answers_arrays_are_never_shared(panda):
    """An answer the caller still holds (or a view of it, a weak reference to it) is never
    written again; a dropped one may be reused."""
    import weakref

    rng = np.random.default_rng(45)
    Q = panda.random_configurations(8, rng=rng)
    ik = optik.DiffIK(panda, [optik.FrameTask(panda.fk(Q[0])),
                              optik.PostureTask(Q[1], weight=1e-2)])
    ik.step(Q[0], 0.01)
    kept = [ik.step(q, 0.01) for q in Q]
    copies = [v.copy() for v in kept]
    a = ik.step(Q[0], 0.01)  # every array of the pool held: a new one joins it ...
    ia = id(a)
    del a
    assert id(ik.step(Q[0], 0.01)) == ia  # ... and comes back once dropped
    view = ik.step(Q[2], 0.01)[:3]
    vw = view.copy()
    ref = ik.step(Q[3], 0.01)
    wr = weakref.ref(ref)
    rc = ref.copy()
    for q in Q:
        ik.step(q, 0.01)  # answers dropped at once: their arrays come back
    assert all(np.array_equal(a, b) for a, b in zip(kept, copies, strict=True))
    assert len({id(v) for v in kept}) == len(kept)
    np.testing.assert_array_equal(view, vw)
    np.testing.assert_array_equal(wr(), rc)
    assert ik.previous_velocity is not ik.previous_velocity  # (a copy)


def step_c_stub(functions) -> str:
    """What build() generates before the step's C, for ``functions`` (stubs that do nothing)."""
    stub = ["#define casadi_real double", "#define casadi_int long long int"]
    for f in functions:
        n = f.name()
        stub += [f"#define {n}_OPTIK_SZ_IW 4", f"#define {n}_OPTIK_SZ_W 4",
                 f"static int {n}_optik_rm(const casadi_real** in, casadi_real** out, "
                 "casadi_int* iw, casadi_real* w) { (void)in; (void)out; (void)iw; (void)w; "
                 "return 0; }"]
    return "\n".join(stub) + "\n"


def lint_step_c(body: str, prefix: str, entries, tmp_path) -> None:
    """``body`` (the step's header and C) after the extension's prelude, its ``entries``
    used, compiled with -Wall -Wextra -Werror, Python's, numpy's and DAQP's headers as
    system headers: no warning."""
    import subprocess
    import sysconfig
    from pathlib import Path

    from optik.build import _codegen, compiler

    inc = sysconfig.get_paths()["include"]
    if not (Path(inc) / "Python.h").is_file() or compiler() is None:
        pytest.skip("no Python headers or no compiler")
    sig = "PyObject* (*const lint_{0})(PyObject*, PyObject* const*, Py_ssize_t) = {1}_{0};\n"
    src = tmp_path / "cstep_unit.c"
    src.write_text(_codegen.EXT_PRELUDE + body + "".join(sig.format(x, prefix)
                                                         for x in entries))
    proc = subprocess.run([compiler(), "-O2", "-fPIC", "-pthread", "-Wall", "-Wextra",
                           "-Werror", "-isystem", inc, "-isystem", np.get_include(),
                           "-isystem", str(cstep._VENDOR / "include"), "-c", str(src),
                           "-o", str(tmp_path / "c.o")], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stderr == ""


def test_the_step_c_compiles_without_warnings(panda, tmp_path):
    """cstep.c as the build assembles it for a DiffIK without collision limits (its generated
    header; the CasADi functions stubbed)."""
    ik = optik.DiffIK(panda, [optik.FrameTask(panda.fk(panda.q("middle"))),
                              optik.PostureTask(panda.q("middle"), weight=1e-3)])
    tasks, box = ik._fn.function, ik._box_fn.function
    lint_step_c(step_c_stub((tasks, box)) + cstep._header("lint_plain", tasks, box, 0)
                + cstep.step_c(), "lint_plain", ("step", "thin", "batch", "clock", *cstep._GLUE),
                tmp_path)


def test_a_task_class_with_its_own_priority_runs_the_full_step(panda):
    class Ranked(optik.PostureTask):
        priority = 0  # (a class attribute: its changes are not counted)

    q = panda.random_configurations(1, rng=46)[0]
    frame, post = optik.FrameTask(panda.fk(q + 0.01)), Ranked(q, weight=1e-2)
    ik = optik.DiffIK(panda, [frame, post])
    ik.step(q, 0.01)
    assert _uses_c(ik) and ik._cstep[5] is None  # the QP in C, the reads in Python
    post.priority = 1
    twin = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q + 0.01)),
                                optik.PostureTask(q, weight=1e-2)])
    twin.tasks[1].priority = 1
    np.testing.assert_array_equal(ik.step(q, 0.01), twin.step(q, 0.01))


# ---------------------------------------------------------------- the target setter in C
def _c_setter_installed(panda) -> None:
    """A step library loaded (its set_target is the pose tasks' target setter from then on)."""
    q = panda.q("middle")
    ik = optik.DiffIK(panda, [optik.FrameTask(panda.fk(q))])
    ik.step(q, 0.01)
    assert type(optik.FrameTask.target.fset).__name__ == "builtin_function_or_method"


def _poses(panda) -> list:
    """Inputs of every kind the setter sees: valid poses as arrays of every layout, poses near
    the rigidity tolerance, -0.0 and 1e-300 in the last row, bad poses, other shapes and types."""
    rng = np.random.default_rng(60)
    T = panda.fk_batch(panda.random_configurations(12, rng=rng))
    out: list = [T[0], T[1].copy(), np.asfortranarray(T[2]), T[3].T.copy().T,  # (strides)
                 T[4].astype(">f8"), T[5].astype(np.float32), T[6].tolist(),
                 np.ascontiguousarray(np.broadcast_to(T[7], (2, 4, 4))[1])]
    for k in range(8):  # columns off orthonormal by 2e-7 ... 1.1e-6: both sides of 0.999e-6
        S = T[8].copy()
        S[:3, :3] *= 1.0 + (k + 1) * 1.4e-7
        out.append(S)
    S = T[9].copy()
    S[3, :3] = -0.0
    out.append(S)
    S = T[9].copy()
    S[3, 1] = 1e-300
    out.append(S)
    for bad in (np.nan, np.inf, -np.inf):
        for at in ((0, 0), (1, 3), (3, 3)):
            S = T[10].copy()
            S[at] = bad
            out.append(S)
    S = T[11].copy()
    S[:3, 0] *= -1.0  # a reflection: det R < 0
    out.append(S)
    S = T[11].copy()
    S[:3, 3] = 1e308  # finite, its sum is not
    out.append(S)
    out += [np.eye(3), np.zeros(3), np.zeros(2), np.array([0.1, 0.2, 0.3]), np.zeros((4, 4)),
            np.eye(4, dtype=int), np.eye(4, dtype=complex), np.eye(4).astype(object), "pose",
            None, 3.0, [[1, 0, 0, 0]] * 4, np.eye(4)[None], np.eye(4)[:, :3]]
    return out


def _outcome(task, value):
    try:
        task.target = value
    except Exception as exc:  # (compared between both setters)
        return type(exc), str(exc)
    T = task._T_d
    return T.copy(), np.signbit(T).tolist(), task.target.tolist()


def test_the_c_target_setter_stores_or_refuses_as_the_python_setter(panda):
    """Every input, for every kind of pose task: the same stored target (bit for bit, the
    signs of its zeros too) or the same error, type and message, as the Python setter."""
    from optik.tasks.frame import _set_target

    _c_setter_installed(panda)
    c_set = optik.FrameTask.target.fset
    T0 = panda.fk(panda.q("middle"))
    makes = [lambda: optik.FrameTask(T0), lambda: optik.FrameTask(T0, kind="position"),
             lambda: optik.FrameTask(T0, kind="orientation"),
             lambda: optik.FrameTask(T0[:3, 3]), lambda: optik.FrameTask(T0[:2, 3]),
             lambda: optik.RelativeFrameTask(T0, "panda_link8", "panda_link0")]
    n = 0
    for make in makes:
        for value in _poses(panda):
            a, b = make(), make()
            try:
                ra = _outcome(a, value)  # (the C setter on a, the Python one on b)
                type.__setattr__(optik.tasks.frame._PoseTask, "target", property(
                    optik.tasks.frame._PoseTask.__dict__["target"].fget, _set_target))
                rb = _outcome(b, value)
            finally:
                optik.tasks.frame.use_c_setter(c_set)
            if isinstance(ra[0], type):
                assert ra == rb, (make().__repr__(), value)
            else:
                assert not isinstance(rb[0], type), (ra, rb)
                np.testing.assert_array_equal(ra[0], rb[0])
                assert ra[1:] == rb[1:]
                n += 1
    assert n >= 6 * 10  # (the valid inputs were taken)


def test_the_c_target_setter_writes_in_place_only_what_no_one_holds(panda):
    """The stored target is written into the task's own array when nothing else holds it
    (the step's parameter buffer: no new array per tick), never into an array someone
    holds (a value of _parameter_values, a bound task's parameters, a view, a weak
    reference, the pose given to the setter); the count of mutations does not move."""
    import weakref

    from optik.tasks.base import MUTATIONS

    _c_setter_installed(panda)
    rng = np.random.default_rng(61)
    T = panda.fk_batch(panda.random_configurations(8, rng=rng))
    frame = optik.FrameTask(T[0])
    frame.target = T[1]
    kept = frame._T_d
    del kept
    buf = frame._T_d
    addr = buf.ctypes.data
    del buf
    m0 = MUTATIONS[0]
    frame.target = T[2]
    assert frame._T_d.ctypes.data == addr  # (in place)
    np.testing.assert_array_equal(frame._T_d, T[2])
    holders = [lambda: frame._parameter_values(panda)[0],
               lambda: frame.bind(panda).parameters()[0], lambda: frame._T_d[:2],
               lambda: weakref.ref(frame._T_d)]
    for k, hold in enumerate(holders):
        h = hold()
        before = (h() if isinstance(h, weakref.ref) else h).copy()
        frame.target = T[3 + k]
        if isinstance(h, weakref.ref):
            assert h() is None  # (replaced, not written: then freed)
        else:
            np.testing.assert_array_equal(h, before)
        np.testing.assert_array_equal(frame._T_d, T[3 + k])
        del h
    given = T[7].copy()
    frame.target = given
    assert frame._T_d is not given
    frame.target = T[0]
    np.testing.assert_array_equal(given, T[7])
    assert MUTATIONS[0] == m0  # (the step reads the target anew: nothing counted)


# ---------------------------------------------------------------- ik.step bound in C
def test_the_bound_step_is_the_step_with_its_arguments_and_errors(panda):
    """After its first thin step a DiffIK's ``step`` is its own C function: the same answers
    as the Python path, ``feedforward=`` and every error as :meth:`DiffIK.step`'s, the same
    signature; a copy steps itself; a dropped DiffIK is freed."""
    import copy
    import gc
    import inspect
    import pickle
    import weakref

    rng = np.random.default_rng(62)
    Q = panda.random_configurations(6, rng=rng)
    T = panda.fk(np.clip(Q[0] + 0.05, panda.lower, panda.upper))

    def make():
        return optik.DiffIK(panda, [optik.FrameTask(T, gain=10.0),
                                    optik.PostureTask(Q[1], weight=1e-2)])

    ik, ref = make(), _python_only(make())
    for q in Q:
        _close(ik.step(q, 0.01), ref.step(q, 0.01), "step")
    assert type(ik.__dict__["step"]).__name__ == "builtin_function_or_method"
    assert "step" not in ref.__dict__ or ref._cstep[5] is None
    assert [(p.name, p.kind, p.default) for p in inspect.signature(ik.step).parameters.values()
            ] == [(p.name, p.kind, p.default)
                  for p in inspect.signature(ref.step).parameters.values()]
    assert "feedforward" in ik.step.__doc__
    ff = [np.array([0.01, 0, 0, 0, 0, 0.02]), None]
    _close(ik.step(Q[2], 0.01, feedforward=ff), ref.step(Q[2], 0.01, feedforward=ff), "ff")
    _close(ik.step(q=Q[3], dt=0.01), ref.step(q=Q[3], dt=0.01), "keywords")
    _close(ik.step(list(Q[4]), 0.01), ref.step(list(Q[4]), 0.01), "a list")
    for args, kw in [((Q[0],), {}), ((Q[0], 0.01, None), {}), ((), {"q": Q[0]}),
                     ((Q[0], 0.01), {"junk": 1}), ((Q[0],) * 9, {}),
                     ((Q[0][:3], 0.01), {}), ((np.full(7, np.nan), 0.01), {}),
                     ((Q[0], -0.01), {}), ((Q[0], "0.01"), {}), ((Q[0], np.inf), {})]:
        with pytest.raises(Exception) as a:
            ik.step(*args, **kw)
        with pytest.raises(Exception) as b:
            ref.step(*args, **kw)
        assert (a.type, str(a.value)) == (b.type, str(b.value)), (args, kw)
    del a, b  # (their tracebacks hold the DiffIK)
    for dup in (copy.deepcopy(ik), copy.copy(ik), pickle.loads(pickle.dumps(ik))):
        before = ik.previous_velocity
        v = dup.step(Q[5], 0.01)
        dup.step(Q[5], 0.01)
        np.testing.assert_array_equal(dup.previous_velocity, v)
        np.testing.assert_array_equal(ik.previous_velocity, before)
    _python_only(ik)  # (its C step switched off: the bound step runs the Python path)
    _close(ik.step(Q[0], 0.01), ref.step(Q[0], 0.01), "after the C step went")
    wr = weakref.ref(ik)
    del ik
    gc.collect()
    assert wr() is None


def test_a_subclass_step_is_never_shadowed(panda):
    class Counted(optik.DiffIK):
        calls = 0

        def step(self, q, dt, *, feedforward=None):
            type(self).calls += 1
            return super().step(q, dt, feedforward=feedforward)

    q = panda.random_configurations(1, rng=63)[0]
    ik = Counted(panda, [optik.FrameTask(panda.fk(q + 0.01))])
    for _ in range(4):
        ik.step(q, 0.01)
    assert Counted.calls == 4 and "step" not in ik.__dict__


def test_the_c_posture_setter_stores_or_refuses_as_the_python_setter(panda):
    """``PostureTask.q_ref`` (and its alias ``target``) in C: the same stored reference or
    the same error as the Python setter, on every kind of input; in place where no one
    holds the task's array."""
    from optik.tasks.joint import _set_q_ref, use_c_setter

    _c_setter_installed(panda)
    c_set = optik.PostureTask.q_ref.fset
    assert optik.PostureTask.target is optik.PostureTask.q_ref
    assert type(c_set).__name__ == "builtin_function_or_method"
    q = panda.random_configurations(3, rng=64)
    big = np.full(7, 1e308)
    values = [q[0], q[1].copy(), q[2][::-1], np.repeat(q[0], 2)[::2], q[0].astype(">f8"),
              q[0].astype(np.float32), q[0].tolist(), np.array([-0.0, 0.0, 1e-300]), big,
              np.array([np.nan] * 7), np.array([np.inf] + [0.0] * 6), np.zeros(0),
              np.zeros(65), np.zeros((7, 1)), np.eye(3), "q", None, 1.5, np.arange(7),
              np.zeros(7, dtype=complex)]
    for attr in ("q_ref", "target"):
        for value in values:
            a, b = optik.PostureTask(q[1]), optik.PostureTask(q[1])
            ra = _outcome_attr(a, attr, value)
            try:
                use_c_setter(_set_q_ref)
                rb = _outcome_attr(b, attr, value)
            finally:
                use_c_setter(c_set)
            if isinstance(ra[0], type):
                assert ra == rb, value
            else:
                assert not isinstance(rb[0], type), (ra, rb)
                np.testing.assert_array_equal(ra[0], rb[0])
                assert ra[1:] == rb[1:]
    post = optik.PostureTask(q[0])
    post.q_ref = q[1]
    addr = post._q_ref.ctypes.data
    post.q_ref = q[2]
    assert post._q_ref.ctypes.data == addr  # (in place)
    held = post._parameter_values(panda)[0]
    post.target = q[0]
    np.testing.assert_array_equal(held, q[2])  # (held: a new array instead)
    np.testing.assert_array_equal(post.q_ref, q[0])


def _outcome_attr(task, attr, value):
    try:
        setattr(task, attr, value)
    except Exception as exc:  # (compared between both setters)
        return type(exc), str(exc)
    r = task._q_ref
    return r.copy(), np.signbit(r).tolist(), r.dtype.str, task.q_ref.tolist()
