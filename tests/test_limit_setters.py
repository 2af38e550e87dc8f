"""A limit's value set after a DiffIK has stepped applies from its next step.

The compiled step bakes a position limit's gain into its box function and stacks a
``LinearConstraint``'s rows once; before the setters told the DiffIK, a gain set in place was
ignored by every later step (the answer was the old gain's). Each case compares the step after
the change with a DiffIK built fresh with the new value, on the thin C path, the Python path
(``backend="proxqp"``) and :meth:`~optik.DiffIK.solve_step`.
"""

from __future__ import annotations

import numpy as np
import pytest

import optik
from optik.qp.backends import available_backends


def _panda() -> optik.Robot:
    return optik.robots.load("panda")


def _state(robot: optik.Robot) -> tuple[np.ndarray, np.ndarray]:
    q = (robot.lower + robot.upper) / 2
    q[0] = robot.upper[0] - 0.01  # near its upper limit, the target beyond it
    q2 = q.copy()
    q2[0] += 0.5
    return q, robot.fk(q2)


BACKENDS = ["daqp", pytest.param("proxqp", marks=pytest.mark.skipif(
    "proxqp" not in available_backends(), reason="proxsuite is not installed"))]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_position_gain_set_after_steps_applies_to_the_next(backend):
    robot = _panda()
    q, T = _state(robot)

    def make(gain: float) -> tuple[optik.DiffIK, optik.JointPositionLimit]:
        lim = optik.JointPositionLimit(gain=gain)
        return optik.DiffIK(robot, [optik.FrameTask(T, frame=robot.tip)],
                            limits=[lim, optik.JointVelocityLimit()], backend=backend), lim

    ik, lim = make(0.5)
    for _ in range(3):
        before = ik.step(q, 0.01)
    lim.gain = 0.01
    after = ik.step(q, 0.01)
    fresh = make(0.01)[0].step(q, 0.01)
    np.testing.assert_allclose(after, fresh, rtol=0, atol=1e-12)
    # joint 0 covers at most gain * (upper - q) in one step: 1 % of 1 cm
    assert after[0] * 0.01 <= 0.01 * (robot.upper[0] - q[0]) + 1e-12
    assert before[0] * 0.01 > 0.02 * (robot.upper[0] - q[0])  # the old gain let it go further
    np.testing.assert_allclose(ik.solve_step(q, 0.01).v, fresh, rtol=0, atol=1e-9)


def test_rows_set_after_steps_apply_and_bad_values_are_refused():
    robot = _panda()
    q, T = _state(robot)
    A = np.zeros((1, robot.dof))
    A[0, 0] = 1.0  # v_0 <= b
    row = optik.LinearConstraint(A, [1.0])
    ik = optik.DiffIK(robot, [optik.FrameTask(T, frame=robot.tip)], limits=[row])
    v = ik.step(q, 0.01)
    assert v[0] > 0.05
    row.b = [0.05]
    fresh = optik.DiffIK(robot, [optik.FrameTask(T, frame=robot.tip)],
                         limits=[optik.LinearConstraint(A, [0.05])]).step(q, 0.01)
    w = ik.step(q, 0.01)
    np.testing.assert_allclose(w, fresh, rtol=0, atol=1e-12)
    assert w[0] <= 0.05 + 1e-9
    row.A = -A  # -v_0 <= 0.05
    assert ik.step(q, 0.01)[0] == pytest.approx(v[0], abs=1e-9)
    with pytest.raises(optik.ShapeError, match="A"):
        row.A = np.zeros((2, robot.dof))
    with pytest.raises(optik.OptikError, match="b"):
        row.b = [np.nan]
    assert row.b.tolist() == [0.05] and not row.b.flags.writeable
    lim = optik.JointPositionLimit(gain=0.5)
    for bad in (0.0, 1.5, np.nan, "x"):
        with pytest.raises(optik.InvalidInputError, match="gain"):
            lim.gain = bad
    assert lim.gain == 0.5
