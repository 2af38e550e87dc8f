"""The fast paths of the per-step setters: same values, same errors, no rebuild, fresh weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import optik
from optik.exceptions import OptikError
from optik.spatial import exp_so3
from optik.tasks import DampingTask, FrameTask, JointTask, PostureTask
from optik.tasks.frame import _fast_pose, _parse_target_full, parse_target

PANDA = optik.robots.load("panda")
Q0 = np.array([0.1, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6])
T0 = PANDA.fk(Q0)


class _Sub(np.ndarray):
    pass


def _error(fn):
    """``(type, message)`` of what ``fn()`` raises, or None."""
    try:
        fn()
    except Exception as exc:  # compared, not swallowed
        return type(exc), str(exc)
    return None


def _set(obj, name, value):
    return lambda: setattr(obj, name, value)


def _reference_target(task, value):
    """The setter of before the fast path: the full parse, then the kind checks."""
    T_d, default_kind, planar = _parse_target_full(value)
    if task.kind != "position" and default_kind == "position":
        raise optik.InvalidInputError(f"a {task.kind} task needs a (4, 4) pose target, got "
                                      f"shape {np.shape(value)}")
    if default_kind == "position" and planar != task.planar:
        raise optik.InvalidInputError(
            f"this task takes a ({2 if task.planar else 3},) position or a (4, 4) pose, got "
            f"shape {np.shape(value)}")
    return T_d


def _bad_poses():
    skew = T0.copy()
    skew[:3, :3] *= 1.1
    row = T0.copy()
    row[3] = [0, 0, 0.5, 1]
    refl = T0.copy()
    refl[:3, 0] *= -1  # orthonormal, det -1
    off = T0.copy()
    off[0, 1] += 2e-6  # just outside 1e-6
    nan_p, inf_r = T0.copy(), T0.copy()
    nan_p[1, 3] = np.nan
    inf_r[2, 2] = np.inf
    return [skew, row, refl, off, nan_p, inf_r, T0.astype(np.float32) * 1.1,
            T0.astype(complex), np.zeros((4, 3)), np.zeros(5), "abc", [[1, 2], [3]],
            np.full(3, np.nan), np.array([1.0, np.inf, 0.0]), np.zeros(2), np.zeros(3)]


@pytest.mark.parametrize("kind", ["pose", "position", "orientation"])
def test_setter_errors_unchanged(kind):
    for planar in ((False, True) if kind == "position" else (False,)):
        task = FrameTask(T0[:2, 3].copy() if planar else T0, kind=kind)
        for bad in _bad_poses():
            got = _error(_set(task, "target", bad))
            ref = _error(lambda bad=bad, task=task: _reference_target(task, bad))
            assert got == ref, (kind, planar, bad)
            if ref is not None:
                assert issubclass(got[0], OptikError)


def test_fast_pose_same_value_as_the_full_check():
    rng = np.random.default_rng(0)
    for _ in range(200):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = exp_so3(rng.normal(size=3) * 2), rng.normal(size=3)
        fast = _fast_pose(T)
        assert fast is not None and fast is not T
        np.testing.assert_array_equal(fast, _parse_target_full(T)[0])
    T = T0.copy()
    T[3, :3] = -0.0  # the full check snaps -0.0 to 0.0: so does the fast path
    out = _fast_pose(T)
    assert out is not None and not np.signbit(out[3]).any()
    for view in (T0.T.T, np.asfortranarray(T0)):  # layout does not matter
        np.testing.assert_array_equal(parse_target(view)[0], T0)
    # not a plain float64 (4, 4): the fast path declines, the full path decides
    for other in (T0.tolist(), T0.astype(np.float32), T0.view(_Sub)):
        assert _fast_pose(other) is None
    near = T0.copy()
    near[3, 0] = 1e-12  # accepted in full (and snapped), not by the fast path
    assert _fast_pose(near) is None
    np.testing.assert_array_equal(parse_target(near)[0], T0)


@settings(max_examples=200, deadline=None)
@given(rv=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
       i=st.integers(0, 2), j=st.integers(0, 2),
       eps=st.floats(-3e-6, 3e-6), scale=st.floats(0.9999990, 1.0000010))
def test_fast_pose_never_accepts_what_the_full_check_rejects(rv, i, j, eps, scale):
    T = np.eye(4)
    T[:3, :3] = exp_so3(np.array(rv)) * scale
    T[i, j] += eps
    fast = _fast_pose(T)
    full = _error(lambda: _parse_target_full(T))
    if fast is not None:
        assert full is None
        np.testing.assert_array_equal(fast, _parse_target_full(T)[0])


def test_setters_keep_a_copy_and_the_values():
    task = FrameTask(T0)
    T = PANDA.fk(Q0 + 0.1)
    task.target = T
    T[0, 3] += 1.0  # the task keeps its own copy
    np.testing.assert_array_equal(task.target, PANDA.fk(Q0 + 0.1))
    pos = FrameTask(T0[:3, 3].copy())
    p = np.array([0.1, 0.2, 0.3])
    pos.target = p
    np.testing.assert_array_equal(pos.target_pose, _parse_target_full(p)[0])
    pos.target = T0  # a pose: only its translation
    np.testing.assert_array_equal(pos.target, T0[:3, 3])
    planar = FrameTask(np.array([0.5, 0.25]))
    planar.target = np.array([0.1, -0.2])
    np.testing.assert_array_equal(planar.target, [0.1, -0.2])
    post = PostureTask(Q0)
    q = Q0 + 0.2
    post.q_ref = q
    q[0] = 9.0
    np.testing.assert_array_equal(post.q_ref, Q0 + 0.2)


def test_weight_and_q_ref_errors_unchanged():
    from optik.tasks.joint import _weights

    frame = FrameTask(T0)
    for bad in (np.zeros(6), -np.ones(6), np.array([1.0, np.nan, 1, 1, 1, 1]),
                np.full(6, np.inf), np.ones(5), np.ones((2, 2)), "x", [1, 2]):
        before = frame.weights
        got = _error(_set(frame, "weights", bad))
        assert got is not None and issubclass(got[0], optik.InvalidOptionError), bad
        np.testing.assert_array_equal(frame.weights, before)  # unchanged on error
    post, joint, damp = PostureTask(Q0), JointTask(0, 0.1), DampingTask(1.0)
    for bad in (0.0, -1.0, math.nan, math.inf, np.zeros(7), np.array([1.0, -1.0]),
                np.full(2, np.nan), np.zeros(0), "heavy", np.ones((2, 2)), 10**400):
        ref = _error(lambda bad=bad: _weights(bad, "weight"))
        for t in (post, damp):
            assert _error(_set(t, "weight", bad)) == ref, bad
        if ref is not None:
            assert _error(_set(joint, "weight", bad)) == ref, bad
    assert _error(_set(joint, "weight", np.ones(2)))[0] is optik.InvalidInputError
    for bad in (np.array([1.0, np.nan]), np.array([1e200, 1e200]), np.zeros((2, 2)), "q",
                np.array([1j])):
        got = _error(_set(post, "q_ref", bad))
        ref = _error(lambda bad=bad: np.array(optik._validate.as_array(bad, (-1,), "q_ref")))
        assert got == ref, bad
    post.q_ref = np.array([1e200, 1e200])  # q.q overflows: the full check accepts it
    for bad in (math.nan, math.inf, 10**400, "x", [1.0]):
        ref = _error(lambda bad=bad: optik._validate.as_array(bad, (), "value"))
        assert _error(_set(joint, "value", bad)) == ref, bad
    joint.value = 3
    assert joint.value == 3.0 and isinstance(joint.value, float)


def test_weights_values_only_no_rebuild_and_used():
    frame = FrameTask(PANDA.fk(Q0 + 0.05))
    post = PostureTask(Q0 - 0.05, weight=1e-3)
    ik = optik.DiffIK(PANDA, [frame, post])
    ik.step(Q0, 0.01)
    cases = ((np.array([1, 1, 1, 0.3, 0.3, 0.3]), 0.5, 1),
             (np.array([2.0, 1, 1, 1, 1, 1]), 2, 1),
             ([1, 1, 1, 1, 1, 0.5], np.full(7, 0.2), 2),  # (1,) to (7,): rebuilt once
             (np.array([1, 1, 1, 1, 1, 0.5]), np.linspace(0.1, 1, 7), 2))
    for k, (wf, wp, builds) in enumerate(cases):
        frame.weights = wf
        post.weight = wp
        frame.weights = wf  # several value-only changes between two steps
        v = ik.step(Q0, 0.01)
        assert ik.builds == builds, k
        fresh = optik.DiffIK(PANDA, [FrameTask(PANDA.fk(Q0 + 0.05), weights=wf),
                                     PostureTask(Q0 - 0.05, weight=wp)])
        np.testing.assert_allclose(v, fresh.step(Q0, 0.01), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ik.solve_step(Q0, 0.01).v, v, rtol=1e-12, atol=1e-12)
    # a bound task sees the new weights too (it rebuilds on every bump)
    b = frame.bind(PANDA)
    frame.weights = np.full(6, 3.0)
    np.testing.assert_allclose(b.evaluate(Q0)[0],
                               3.0 * FrameTask(PANDA.fk(Q0 + 0.05)).evaluate(PANDA, Q0)[0],
                               rtol=1e-12)
    # dropping a row, or any other bump, rebuilds
    frame.weights = np.array([1, 1, 1, 1, 1, 0.0])
    ik.step(Q0, 0.01)
    assert ik.builds == 3
    frame.weights = np.array([1, 1, 1, 1, 1, 2.0])
    frame._version += 1  # e.g. a subclass changing its structure
    ik.step(Q0, 0.01)
    assert ik.builds == 4
    assert ik.step(Q0, 0.01).shape == (7,) and ik.builds == 4
