"""optik.limits: the step bounds keep q within its limits, starts outside recover, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import optik
from optik import joints
from optik.exceptions import InvalidInputError, NonFiniteError, ShapeError
from optik.limits import (
    Box,
    Inequalities,
    JointPositionLimit,
    JointVelocityLimit,
    Limit,
    LimitSet,
    LinearConstraint,
    default_limits,
    step_bounds,
    step_constraints,
    step_inequalities,
)

PANDA = optik.robots.load("panda")
UR5 = optik.robots.load("ur5")
PLANAR = {n: optik.robots.load("planar_nr", n=n) for n in range(2, 9)}
TOL = 1e-9
FAST = settings(max_examples=60, deadline=None)


@st.composite
def scenarios(draw):
    """A robot with finite position and velocity limits, as the list of limits that give them.

    planar_nr has no limits: random ones are given through the limit objects.
    """
    kind = draw(st.sampled_from(["planar", "panda", "ur5"]))
    gain = draw(st.floats(0.01, 1.0))
    if kind == "planar":
        n = draw(st.integers(2, 8))
        robot = PLANAR[n]
        lo = np.array(draw(st.lists(st.floats(-3.0, 0.0), min_size=n, max_size=n)))
        width = np.array(draw(st.lists(st.floats(0.0, 4.0), min_size=n, max_size=n)))
        hi = lo + width
        vmax = np.array(draw(st.lists(st.floats(0.0, 5.0), min_size=n, max_size=n)))
        limits = [JointPositionLimit(gain=gain, lower=lo, upper=hi),
                  JointVelocityLimit(velocity=vmax)]
    else:
        robot = PANDA if kind == "panda" else UR5
        lo, hi, vmax = robot.lower, robot.upper, robot.velocity_limits
        limits = [JointPositionLimit(gain=gain), JointVelocityLimit()]
    return robot, lo, hi, vmax, limits


def _uniform(draw, lo, hi):
    t = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=lo.size, max_size=lo.size)))
    return lo + t * (hi - lo)


# --------------------------------------------------------------------------- properties
@FAST
@given(data=st.data(), sc=scenarios(), dt=st.floats(1e-3, 0.2))
def test_step_within_bounds_keeps_q_within_limits(data, sc, dt):
    robot, lo, hi, vmax, limits = sc
    q = _uniform(data.draw, lo, hi)
    s = step_constraints(robot, q, dt, limits)
    assert np.all(s.lb <= s.ub)
    assert np.all(s.lb <= TOL) and np.all(s.ub >= -TOL)  # standing still is allowed
    for v in (s.lb, s.ub, _uniform(data.draw, s.lb, s.ub)):
        q1 = q + v * dt
        assert np.all(q1 >= lo - TOL) and np.all(q1 <= hi + TOL)
        assert np.all(np.abs(v) <= vmax + TOL)
    # the fast path gives the same box
    f = LimitSet(robot, limits)(q, dt, evidence=False)
    np.testing.assert_array_equal(f.lb, s.lb)
    np.testing.assert_array_equal(f.ub, s.ub)


@FAST
@given(data=st.data(), sc=scenarios(), dt=st.floats(1e-3, 0.2))
def test_gain_limits_the_fraction_of_the_distance_covered(data, sc, dt):
    robot, lo, hi, _, limits = sc
    gain = limits[0].gain
    q = _uniform(data.draw, lo, hi)
    lb, ub = step_bounds(robot, q, dt, limits[:1])
    assert np.all(q + ub * dt - q <= gain * (hi - q) + TOL)
    assert np.all(q + lb * dt - q >= gain * (lo - q) - TOL)
    np.testing.assert_allclose(ub * dt, gain * (hi - q), atol=1e-12)


@FAST
@given(data=st.data(), sc=scenarios(), dt=st.floats(1e-3, 0.2),
       over=st.lists(st.floats(1e-3, 10.0), min_size=8, max_size=8),
       side=st.lists(st.booleans(), min_size=8, max_size=8))
def test_start_outside_recovers_and_never_moves_away(data, sc, dt, over, side):
    robot, lo, hi, vmax, limits = sc
    n = robot.dof
    q = _uniform(data.draw, lo, hi)
    out = np.array(side[:n])
    q = np.where(out, hi + np.array(over[:n]), q)  # some joints above their upper bound
    below = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))
    q = np.where(~out & np.array(below), lo - np.array(over[:n]), q)
    s = step_constraints(robot, q, dt, limits)
    assert np.all(s.lb <= s.ub)  # never empty
    gap = np.maximum(q - hi, 0) + np.maximum(lo - q, 0)
    for v in (s.lb, s.ub, _uniform(data.draw, s.lb, s.ub)):
        q1 = q + v * dt
        gap1 = np.maximum(q1 - hi, 0) + np.maximum(lo - q1, 0)
        assert np.all(gap1 <= gap + TOL)  # toward the set, never away
        assert np.all(np.abs(v) <= vmax + TOL)  # the velocity limit wins
        outside = gap > 0
        moving = vmax[outside] * dt > 1e-9
        assert np.all(gap1[outside][moving] < gap[outside][moving])  # strictly, if it can move
        # no overshoot beyond the other bound
        assert np.all(q1[q > hi] >= lo[q > hi] - TOL) and np.all(q1[q < lo] <= hi[q < lo] + TOL)


@FAST
@given(data=st.data(), sc=scenarios())
def test_position_level_bounds(data, sc):
    robot, lo, hi, _, limits = sc
    q = _uniform(data.draw, lo - 1.0, hi + 1.0)
    s = step_constraints(robot, q, None, limits)
    np.testing.assert_array_equal(s.lb, lo - q)  # no gain, no velocity limit
    np.testing.assert_array_equal(s.ub, hi - q)
    assert limits[1].bounds(robot, q, None) is None
    np.testing.assert_allclose(q + s.lb, lo, atol=1e-12)
    np.testing.assert_allclose(q + s.ub, hi, atol=1e-12)


# --------------------------------------------------------------------------- examples
def test_defaults_are_the_robots_limits():
    q = joints.default_start(PANDA)
    dt = 0.01
    lb, ub = step_bounds(PANDA, q, dt)  # limits=None
    pos = np.maximum(0.5 * (PANDA.lower - q) / dt, -PANDA.velocity_limits)
    np.testing.assert_allclose(lb, np.minimum(pos, PANDA.velocity_limits))
    assert [type(x) for x in default_limits(PANDA)] == [JointPositionLimit, JointVelocityLimit]
    assert JointPositionLimit().gain == 0.5
    # [] means no limits at all
    lb, ub = step_bounds(PANDA, q, dt, [])
    assert np.all(lb == -np.inf) and np.all(ub == np.inf)
    assert step_inequalities(PANDA, q, dt) is None


def test_velocity_bounds():
    q = np.zeros(7)
    lim = JointVelocityLimit()
    lb, ub = lim.bounds(PANDA, q, 0.01)
    np.testing.assert_array_equal(ub, PANDA.velocity_limits)
    np.testing.assert_array_equal(lb, -PANDA.velocity_limits)
    assert lim.bounds(PANDA, q, None) is None  # no period: inactive
    assert lim.inequalities(PANDA, q, 0.01) is None
    lb, ub = JointVelocityLimit(velocity=0.3).bounds(UR5, np.zeros(6), 0.1)
    np.testing.assert_array_equal(ub, np.full(6, 0.3))
    # the velocity box holds for any configuration inside the limits, far from the bounds
    lb, ub = step_bounds(PANDA, joints.default_start(PANDA), 1.0)
    assert np.all(np.abs(lb) <= PANDA.velocity_limits) and np.all(ub <= PANDA.velocity_limits)
    # a zero limit locks the joint
    vmax = np.array([0.0, 1.0, 1.0])
    lb, ub = step_bounds(PLANAR[3], np.zeros(3), 0.1, [JointVelocityLimit(velocity=vmax)])
    assert lb[0] == ub[0] == 0.0


def test_far_outside_velocity_wins_exactly():
    q = PANDA.upper + 1.0
    q[1] = PANDA.lower[1] - 1.0
    lims = [JointPositionLimit(gain=1.0), JointVelocityLimit()]
    s = step_constraints(PANDA, q, 0.01, lims)
    v = PANDA.velocity_limits
    expect = -v.copy()
    expect[1] = v[1]
    np.testing.assert_array_equal(s.lb, expect)
    np.testing.assert_array_equal(s.ub, expect)
    assert s.resolved is not None and s.resolved.all()
    assert s.lb_source is not None and s.ub_source is not None
    assert set(s.lb_source.tolist()) == {1} and set(s.ub_source.tolist()) == {1}
    # near the set, the position bound is the one that binds
    q = joints.default_start(PANDA)
    q[0] = PANDA.upper[0] + 1e-3
    s = step_constraints(PANDA, q, 0.01, lims)
    assert s.ub[0] == pytest.approx(-0.1)
    assert s.ub_source is not None and s.ub_source[0] == 0 and not s.resolved[0]


def test_conflicting_position_boxes_collapse_to_midpoint():
    r = PLANAR[2]
    wide = JointPositionLimit(gain=0.1, lower=[0, -1], upper=[10, 1], name="wide")
    narrow = JointPositionLimit(gain=1.0, lower=[4, -1], upper=[5, 1], name="narrow")
    q = np.array([6.0, 0.0])
    s = step_constraints(r, q, 1.0, [wide, narrow])
    # wide: [-0.6, 0.4]; narrow: [-2, -1]; disjoint -> midpoint of (-0.6, -1)
    assert s.lb[0] == s.ub[0] == pytest.approx(-0.8)
    assert s.resolved is not None and s.resolved[0] and not s.resolved[1]
    f = LimitSet(r, [wide, narrow])(q, 1.0, evidence=False)
    np.testing.assert_array_equal(f.lb, s.lb)
    np.testing.assert_array_equal(f.ub, s.ub)
    assert s.names == ("wide", "narrow")


def test_unlimited_joints():
    r = PLANAR[3]  # no position or velocity limits at all
    q = np.array([10.0, -7.0, 0.3])
    assert JointPositionLimit().bounds(r, q, 0.01) is None
    assert JointVelocityLimit().bounds(r, q, 0.01) is None
    lb, ub = step_bounds(r, q, 0.01)
    assert np.all(lb == -np.inf) and np.all(ub == np.inf)
    # one side unlimited
    lim = JointPositionLimit(lower=[-1.0, -np.inf, -np.inf], upper=[np.inf, 2.0, np.inf])
    lb, ub = lim.bounds(r, np.zeros(3), 0.1)
    np.testing.assert_allclose(lb, [-5.0, -np.inf, -np.inf])
    np.testing.assert_allclose(ub, [np.inf, 10.0, np.inf])
    lb, ub = lim.position_bounds(r)
    np.testing.assert_array_equal(lb, [-1.0, -np.inf, -np.inf])


def test_linear_constraint_rows():
    A = np.arange(14.0).reshape(2, 7)
    b = np.array([1.0, 2.0])
    A2 = np.ones((1, 7))
    lims = [JointPositionLimit(), LinearConstraint(A, b, name="user"),
            JointVelocityLimit(), LinearConstraint(A2, [3.0])]
    q = joints.default_start(PANDA)
    G, h = step_inequalities(PANDA, q, 0.01, lims)
    np.testing.assert_array_equal(G, np.vstack([A, A2]))
    np.testing.assert_array_equal(h, [1.0, 2.0, 3.0])
    s = step_constraints(PANDA, q, None, lims)
    assert s.rows == (("user", 0, 2), ("LinearConstraint", 2, 3))
    f = LimitSet(PANDA, lims)(q, None, evidence=False)
    np.testing.assert_array_equal(f.G, G)
    assert f.rows == s.rows
    one = LinearConstraint(A, b).inequalities(PANDA, q, 0.01)
    assert isinstance(one, Inequalities)
    np.testing.assert_array_equal(one.G, A)
    np.testing.assert_array_equal(one.h, b)
    A[0, 0] = 99.0  # the constraint keeps its own copy
    assert one.G[0, 0] == 0.0
    assert LinearConstraint(A, b).bounds(PANDA, q, 0.01) is None


class _Plane(Limit):
    """A q-dependent inequality: joint 0 may not pass q0 = 0.5 (one row, gain 1)."""

    def bounds(self, robot, q, dt):
        return None

    def inequalities(self, robot, q, dt):
        G = np.zeros((1, robot.dof))
        G[0, 0] = 1.0
        return Inequalities(G, np.array([(0.5 - q[0]) / (dt or 1.0)]))


def test_custom_limit_rows_are_stacked_in_order():
    r = PLANAR[3]
    lims = [LinearConstraint(np.ones((1, 3)), [1.0], name="sum"), _Plane()]
    s = step_constraints(r, np.array([0.2, 0.0, 0.0]), 0.1, lims)
    assert s.rows == (("sum", 0, 1), ("_Plane", 1, 2))
    np.testing.assert_allclose(s.h, [1.0, 3.0])
    f = LimitSet(r, lims)(np.array([0.2, 0.0, 0.0]), 0.1, evidence=False)
    np.testing.assert_allclose(f.h, s.h)
    x = np.array([3.0, 0.0, 0.0])
    assert s.violation(x) == pytest.approx(2.0)
    assert s.active(np.array([3.0, -2.0, 0.0]))["rows"] == [0, 1]


def test_as_inequalities_is_the_same_set():
    rng = np.random.default_rng(1)
    r = PLANAR[3]
    lims = [JointPositionLimit(lower=[-1.0, -np.inf, -2.0], upper=[1.0, 0.5, np.inf]),
            LinearConstraint(np.array([[1.0, 1.0, 1.0]]), [0.2])]
    s = step_constraints(r, np.zeros(3), 0.1, lims)
    G, h = s.as_inequalities()
    assert G.shape == (2 + 2 + 1, 3)  # two finite upper, two finite lower, one user row
    for _ in range(200):
        x = rng.uniform(-30, 30, 3)
        assert bool(np.all(G @ x <= h)) == (s.violation(x) == 0.0)


def test_position_bounds_and_projector():
    lim = JointPositionLimit()
    lb, ub = lim.position_bounds(PANDA)
    np.testing.assert_array_equal(lb, PANDA.lower)
    lb[0] = 0.0  # a copy: the cache is untouched
    np.testing.assert_array_equal(lim.position_bounds(PANDA).lower, PANDA.lower)
    rng = np.random.default_rng(0)
    proj = lim.projector(PANDA)
    assert isinstance(proj, joints.Projector)
    for _ in range(20):
        q = rng.uniform(-7, 7, 7)
        p = proj(q)
        assert PANDA.within_limits(p)
        np.testing.assert_array_equal(p, joints.project(PANDA, q))
    narrow = JointPositionLimit(lower=-0.1, upper=0.1)
    ls = LimitSet(PANDA, [lim, narrow])
    lb, ub = ls.position_bounds()
    np.testing.assert_array_equal(lb, np.maximum(PANDA.lower, -0.1))
    np.testing.assert_array_equal(ub, np.minimum(PANDA.upper, 0.1))
    assert np.all(np.abs(ls.projector()(rng.uniform(-3, 3, 7))) <= 0.1 + 1e-15)
    assert isinstance(ls.position_bounds(), Box)


def test_one_limit_object_serves_two_robots():
    lim = JointPositionLimit()
    assert lim.bounds(PANDA, np.zeros(7), 0.1)[0].shape == (7,)
    assert lim.bounds(UR5, np.zeros(6), 0.1)[0].shape == (6,)
    np.testing.assert_array_equal(lim.position_bounds(UR5).upper, UR5.upper)
    np.testing.assert_array_equal(lim.position_bounds(PANDA).upper, PANDA.upper)


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("gain", [0.0, -0.5, 1.5, math.nan, "x"])
def test_bad_gain(gain):
    with pytest.raises(InvalidInputError, match=r"\(0, 1\]"):
        JointPositionLimit(gain=gain)


@pytest.mark.parametrize("dt", [0.0, -0.1, math.inf, math.nan, "fast"])
def test_bad_dt(dt):
    with pytest.raises(InvalidInputError, match="dt"):
        step_bounds(PANDA, np.zeros(7), dt)
    with pytest.raises(InvalidInputError, match="dt"):
        JointPositionLimit().bounds(PANDA, np.zeros(7), dt)


def test_bad_q():
    with pytest.raises(NonFiniteError):
        step_bounds(PANDA, np.full(7, np.nan), 0.1)
    with pytest.raises(ShapeError):
        step_bounds(PANDA, np.zeros(6), 0.1)
    with pytest.raises(ShapeError):
        JointVelocityLimit().bounds(PANDA, np.zeros(6), 0.1)
    with pytest.raises(NonFiniteError):
        LimitSet(PANDA)(np.array([np.inf] * 7), 0.1, evidence=False)


def test_bad_velocity():
    with pytest.raises(InvalidInputError, match=">= 0"):
        JointVelocityLimit(velocity=-1.0)
    with pytest.raises(InvalidInputError, match=">= 0"):
        JointVelocityLimit(velocity=[1.0, math.nan, 1.0])
    with pytest.raises(ShapeError):
        JointVelocityLimit(velocity=[1.0, 2.0]).bounds(PANDA, np.zeros(7), 0.1)


def test_bad_position_bounds():
    with pytest.raises(InvalidInputError, match="lower <= upper"):
        JointPositionLimit(lower=1.0, upper=0.0).bounds(PANDA, np.zeros(7), 0.1)
    with pytest.raises(ShapeError):
        JointPositionLimit(lower=np.zeros(3)).bounds(PANDA, np.zeros(7), 0.1)
    with pytest.raises(NonFiniteError):
        JointPositionLimit(upper=[math.nan] * 7).bounds(PANDA, np.zeros(7), 0.1)
    with pytest.raises(InvalidInputError):
        JointPositionLimit(lower=np.inf).position_bounds(PLANAR[2])


def test_bad_linear_constraint():
    with pytest.raises(ShapeError):
        LinearConstraint(np.ones(7), [1.0])
    with pytest.raises(ShapeError):
        LinearConstraint(np.ones((2, 7)), [1.0])
    with pytest.raises(NonFiniteError):
        LinearConstraint(np.full((1, 7), np.inf), [1.0])
    with pytest.raises(NonFiniteError):
        LinearConstraint(np.ones((1, 7)), [np.nan])
    with pytest.raises(ShapeError, match="7 joints"):
        LimitSet(PANDA, [LinearConstraint(np.ones((1, 6)), [1.0])])


def test_bad_limits_list():
    with pytest.raises(InvalidInputError, match="Limit"):
        LimitSet(PANDA, [JointPositionLimit(), "velocity"])
    with pytest.raises(TypeError):
        Limit()  # abstract


def test_exported():
    assert optik.limits.JointPositionLimit is optik.JointPositionLimit
    assert optik.LinearConstraint is LinearConstraint
    assert optik.JointVelocityLimit is JointVelocityLimit
