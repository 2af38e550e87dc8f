"""The method registry: a method is one module and one registration; options check themselves."""

import time

import numpy as np
import pytest

import optik
from optik import robots
from optik.solvers import (
    Method,
    Option,
    OptionSpec,
    Stepper,
    iterative_method,
    register,
    unregister,
)
from optik.solvers import options as op


@pytest.fixture(scope="module")
def ur5():
    return robots.load("ur5")


class HalfNewton(Stepper):
    """A toy update rule: half a pseudo-inverse step (a damped Newton)."""

    def step(self, q, e, J, k):
        q_new = self.ctx.project(q + self.ctx.options["fraction"] * np.linalg.pinv(J) @ e)
        return (q_new, *self.ctx.evaluate(q_new))


@pytest.fixture
def toy():
    m = register(iterative_method(
        "toy_half_newton", HalfNewton,
        Option("fraction", 0.5, op.number(maximum=1.0), "fraction of the Newton step")))
    yield m
    unregister("toy_half_newton")


def test_a_toy_method_runs_through_solve_solve_all_and_method_options(toy, ur5):
    rng = np.random.default_rng(0)
    q_star = ur5.random_configurations(1, rng=rng)[0]
    T = ur5.fk(q_star)
    res = optik.solve(ur5, T, method="toy_half_newton", q0=q_star + 0.1, max_iter=200)
    assert res.success and res.method == "toy_half_newton"
    Tq = ur5.fk(res.q)
    assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
    # a half step converges linearly: more iterations than Newton's quadratic rate
    newton = optik.solve(ur5, T, method="newton", q0=q_star + 0.1)
    assert res.iterations > newton.iterations
    assert optik.method_options("toy_half_newton")["fraction"] == 0.5
    assert optik.method_options("toy_half_newton", all_solutions=True)["restarts"] == 50
    sols = optik.solve_all(ur5, T, method="toy_half_newton", restarts=8, max_iter=300)
    assert sols and all(s.success for s in sols)
    for s in sols:
        assert np.linalg.norm(ur5.fk(s.q)[:3, 3] - T[:3, 3]) <= 1e-6
    with pytest.raises(optik.InvalidOptionError, match="fraction"):
        optik.solve(ur5, T, method="toy_half_newton", fraction=2.0)
    with pytest.raises(optik.InvalidOptionError, match="it takes"):
        optik.solve(ur5, T, method="toy_half_newton", alpha=1.0)


def test_a_method_with_its_own_run_function(ur5):
    def run(robot, target, q0, opts):
        return optik.solve(robot, target, method="newton", q0=q0, tol=opts["tol"])

    register(Method("toy_wrapper", OptionSpec(Option("tol", 1e-8, op.number())), run))
    try:
        T = ur5.fk(np.full(6, 0.3))
        assert optik.solve(ur5, T, method="toy_wrapper", q0=np.full(6, 0.35)).success
        with pytest.raises(optik.SolverNotFoundError, match="solve_all"):
            optik.solve_all(ur5, T, method="toy_wrapper")
        with pytest.raises(optik.InvalidOptionError, match="already registered"):
            register(Method("toy_wrapper", OptionSpec(), run))
    finally:
        unregister("toy_wrapper")
    with pytest.raises(optik.SolverNotFoundError, match="unknown method 'toy_wrapper'"):
        optik.solve(ur5, T, method="toy_wrapper")


def test_unknown_and_non_string_methods_list_the_registered_ones(ur5):
    T = ur5.fk(np.zeros(6))
    for bad in ("nope", ["dls"], None, 3):
        with pytest.raises(optik.SolverNotFoundError) as exc:
            optik.solve(ur5, T, method=bad)
        assert "newton" in str(exc.value) and "analytic" in str(exc.value)
    with pytest.raises(optik.InvalidInputError, match=r"optik\.Robot"):
        optik.solve(None, T)


def test_numpy_scalars_are_accepted_as_numbers(ur5):
    T = ur5.fk(np.full(6, 0.2))
    res = optik.solve(ur5, T, method="newton", q0=np.full(6, 0.25), tol=np.float32(1e-6),
                      max_iter=np.int32(50))
    assert res.success


def test_timeout_bounds_the_time_and_history_is_capped(ur5):
    T = np.eye(4)
    T[:3, 3] = [5.0, 0.0, 0.0]  # far out of reach
    t = time.perf_counter()
    res = optik.solve(ur5, T, method="transpose", alpha=1e-9, tol_q=0.0, max_iter=2_000_000,
                      timeout=0.05)
    assert time.perf_counter() - t < 0.5
    assert res.status == optik.Status.TIMEOUT and not res.success
    assert res.iterations < 2_000_000
    assert len(res.history) <= 10_001 + 1
    assert np.isfinite(res.q).all()
    short = optik.solve(ur5, T, method="dls", max_iter=50, history=False)
    assert len(short.history) == 2 and short.iterations == 50
    assert short.info["history_truncated"]


def test_success_is_in_task_units_whatever_the_weights(ur5):
    rng = np.random.default_rng(4)
    q, q0 = ur5.random_configurations(2, rng=rng)
    T = ur5.fk(q)
    for method in ("newton", "dls"):
        res = optik.solve(ur5, T, method=method, q0=q0, weights=[1e-7] * 6)
        Tq = ur5.fk(res.q)
        reached = (np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
                   and optik.spatial.angle_between(Tq[:3, :3], T[:3, :3]) <= 1e-6)
        assert res.success == (reached and ur5.within_limits(res.q)), (method, res)
        if not res.success:
            assert res.iterations > 0  # the tiny weighted norm did not stop it at once


def test_zero_damping_at_a_singular_start_is_not_a_crash():
    r = robots.load("planar2r")
    res = optik.solve(r, [1.0, 1.0], method="dls", damping=0.0, q0=[0.0, 0.0])
    assert np.isfinite(res.q).all()
    assert isinstance(res.status, optik.Status)
