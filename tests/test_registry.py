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
    T[:3, 3] = [1.15, 0.0, 0.0]  # out of reach, within the reach bound: the budget decides
    t = time.perf_counter()
    res = optik.solve(ur5, T, method="transpose", alpha=1e-9, tol_q=0.0, max_iter=2_000_000,
                      timeout=0.05)
    assert time.perf_counter() - t < 0.5
    assert res.status == optik.Status.TIMEOUT and not res.success
    assert res.iterations < 2_000_000
    assert len(res.history) <= 10_001 + 1
    assert np.isfinite(res.q).all()
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.0]  # far out of reach: every one of the 50 updates runs
    short = optik.solve(ur5, far, method="dls", max_iter=50, history=False)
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


# ---------------------------------------------------------------------------- one vocabulary
ITERATIVE_METHODS = ["auto", "lm", "newton", "dls", "transpose", "hybrid", "qp", "nlp"]


@pytest.mark.parametrize("method", ITERATIVE_METHODS)
def test_every_iterative_method_takes_the_shared_names(method):
    """Issue 18: newton refused tol_angle, nlp had no max_iter; one name per concept."""
    opts = optik.method_options(method)
    assert {"tol", "tol_angle", "max_iter", "restarts", "seed", "timeout"} <= set(opts)
    assert opts["seed"] == 0
    spec = optik.solvers.get(method).options
    assert spec.canonical("max_iterations") == "max_iter"  # the status's word, an alias


@pytest.mark.parametrize("method", ["newton", "dls", "transpose", "hybrid"])
def test_classical_tol_angle_is_the_rotation_tolerance(ur5, method):
    rng = np.random.default_rng(8)
    opts = {"transpose": {"line_search": "armijo", "max_iter": 2000},
            "hybrid": {"max_iter": 500}}.get(method, {})
    for q in ur5.random_configurations(4, rng=rng):
        T = ur5.fk(q)
        q0 = q + 0.05
        loose = optik.solve(ur5, T, method=method, q0=q0, tol=1e-6, tol_angle=1e-2, **opts)
        strict = optik.solve(ur5, T, method=method, q0=q0, tol=1e-6, tol_angle=1e-10, **opts)
        same = optik.solve(ur5, T, method=method, q0=q0, tol=1e-6, **opts)
        assert loose.info["tol_angle"] == 1e-2 and same.info["tol_angle"] == 1e-6
        for res, ta in ((loose, 1e-2), (strict, 1e-10), (same, 1e-6)):
            if res.success:
                assert res.position_error <= 1e-6 and res.orientation_error <= ta
        assert loose.iterations <= same.iterations <= strict.iterations


def _runs_here(method):
    why = optik.solvers.get(method).unavailable()
    if why is not None:
        pytest.skip(why)


@pytest.mark.parametrize("method", ITERATIVE_METHODS)
def test_max_iterations_is_max_iter(ur5, method):
    _runs_here(method)
    T = ur5.fk(np.full(6, 0.4))
    a = optik.solve(ur5, T, method=method, q0=np.full(6, 0.1), max_iterations=2)
    b = optik.solve(ur5, T, method=method, q0=np.full(6, 0.1), max_iter=2)
    assert np.array_equal(a.q, b.q) and a.iterations == b.iterations
    with pytest.raises(optik.InvalidOptionError, match="same option"):
        optik.solve(ur5, T, method=method, max_iter=2, max_iterations=3)


@pytest.mark.parametrize("method", ITERATIVE_METHODS)
def test_seed_none_is_a_fresh_seed_in_every_method(ur5, method):
    """Issue 18: seed=None was accepted by newton and refused by lm: one rule."""
    _runs_here(method)
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.0]
    kw = {"restarts": 2, "max_iter": 2}
    runs = [optik.solve(ur5, far, method=method, seed=None, **kw) for _ in range(2)]
    assert all(np.isfinite(r.q).all() and not r.success for r in runs)
    if method == "nlp":  # the same program on both calls: not one on the VM, one compiled
        optik.solvers.nlp.wait_compiled(300)
    seeded = [optik.solve(ur5, far, method=method, seed=5, **kw) for _ in range(2)]
    assert np.array_equal(seeded[0].q, seeded[1].q)
    with pytest.raises(optik.InvalidOptionError, match="seed"):
        optik.solve(ur5, far, method=method, seed=-1)


def test_seed_none_draws_a_new_seed():
    seeds = {op.seed("seed", None) for _ in range(8)}
    assert len(seeds) > 1 and all(0 <= s <= op.SEED_MAX for s in seeds)


@pytest.mark.parametrize("old, new, value", [
    ("solver", "backend", "daqp"), ("solver_options", "backend_options", {}),
    ("constraints", "limits", [])])
def test_qp_old_option_names_are_deprecated_aliases(ur5, old, new, value):
    T = ur5.fk(np.full(6, 0.3))
    q0 = np.full(6, 0.25)
    with pytest.warns(DeprecationWarning, match=f"'{old}'.*use '{new}'") as rec:
        a = optik.solve(ur5, T, method="qp", q0=q0, **{old: value})
    assert rec[0].filename == __file__  # attributed to the caller
    b = optik.solve(ur5, T, method="qp", q0=q0, **{new: value})
    assert a.success and np.array_equal(a.q, b.q)
    with pytest.raises(optik.InvalidOptionError, match="same option"):
        optik.solve(ur5, T, method="qp", **{old: value, new: value})


@pytest.mark.parametrize("old, new, value", [
    ("solver", "plugin", "sqpmethod"), ("solver_options", "plugin_options", {})])
def test_nlp_old_option_names_are_deprecated_aliases(ur5, old, new, value):
    T = ur5.fk(np.full(6, 0.3))
    q0 = np.full(6, 0.25)
    with pytest.warns(DeprecationWarning, match=f"'{old}'.*use '{new}'"):
        a = optik.solve(ur5, T, method="nlp", q0=q0, **{old: value})
    b = optik.solve(ur5, T, method="nlp", q0=q0, **{new: value})
    assert a.success and np.array_equal(a.q, b.q)
    assert b.info["plugin"] == "sqpmethod" and b.info["evaluation"] in ("c", "casadi")


def test_nlp_max_iter_is_the_plugins_limit(ur5):
    T = ur5.fk(np.full(6, 0.3))
    res = optik.solve(ur5, T, method="nlp", q0=np.full(6, -0.5), max_iter=1,
                      penalty_updates=0)
    assert res.info["stats"]["iter_count"] <= 1 and not res.success
    assert res.status == optik.Status.MAX_ITERATIONS
    for bad in (0, 1.5, "3"):
        with pytest.raises(optik.InvalidOptionError, match="max_iter"):
            optik.solve(ur5, T, method="nlp", max_iter=bad)


def test_unknown_option_lists_the_aliases(ur5):
    with pytest.raises(optik.InvalidOptionError, match=r"also accepted.*solver.*backend"):
        optik.solve(ur5, np.eye(4), method="qp", slover="daqp")


def test_alias_of_no_option_is_a_spec_error():
    with pytest.raises(ValueError, match="alias"):
        OptionSpec(Option("a", 1, op.anything), aliases=[op.Alias("b", "c")])
    spec = OptionSpec(Option("a", 1, op.anything), aliases=[op.Alias("b", "a")])
    assert "b" in spec.extend(Option("c", 2, op.anything)) and "b" not in spec.without("a")
