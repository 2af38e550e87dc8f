"""optik.qp: reference QPs with hand-derived solutions, over every installed backend."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import optik.qp as oq
from optik.exceptions import (
    InvalidInputError,
    InvalidOptionError,
    NonFiniteError,
    ShapeError,
    SolverNotFoundError,
)
from optik.qp import QPProblem, QPSolution, QPSolver, available_backends
from optik.qp.backends import NATIVE, Backend

INSTALLED = available_backends()
try:
    import qpsolvers

    _QPS = list(qpsolvers.available_solvers)
except ImportError:  # pragma: no cover
    _QPS = []
# every native path, and the same solvers through qpsolvers
BACKENDS = INSTALLED + [f"qpsolvers:{n}" for n in NATIVE if n in _QPS]
NEEDS_PD = {"quadprog", "qpsolvers:quadprog"}  # strictly convex solvers only
inf = np.inf


# ---- reference problems: (problem, x*, note); every x* below is derived by hand ----------------
def _ref() -> dict[str, tuple[QPProblem, np.ndarray]]:
    return {
        # diagonal H: separable, x* = clip(-c/H_ii, -1, 1) = clip((2, 4, -1)) = (1, 1, -1)
        "box_only": (QPProblem(np.diag([1.0, 2.0, 4.0]), np.array([-2.0, -8.0, 4.0]),
                               lb=-np.ones(3), ub=np.ones(3)), np.array([1.0, 1.0, -1.0])),
        # projection of (1, 1) onto x1 + x2 <= 1: (0.5, 0.5), multiplier 0.5
        "inequality_only": (QPProblem(np.eye(2), np.array([-1.0, -1.0]),
                                      G=np.array([[1.0, 1.0]]), h=np.array([1.0])),
                            np.array([0.5, 0.5])),
        # min-norm point of x1 + x2 + x3 = 3: (1, 1, 1)
        "equality": (QPProblem(np.eye(3), np.zeros(3), A=np.ones((1, 3)), b=np.array([3.0])),
                     np.ones(3)),
        # ½|x - (2, 0)|², x2 = 0.5, x1 + x2 <= 2 (inactive), 0 <= x <= 1.2: x1 = 1.2
        "mixed": (QPProblem(np.eye(2), np.array([-2.0, 0.0]), lb=np.zeros(2),
                            ub=np.full(2, 1.2), G=np.array([[1.0, 1.0]]), h=np.array([2.0]),
                            A=np.array([[0.0, 1.0]]), b=np.array([0.5])),
                  np.array([1.2, 0.5])),
        # three constraints active at (0.5, 0.5), one redundant: degenerate vertex
        "degenerate": (QPProblem(np.eye(2), np.array([-1.0, -1.0]),
                                 G=np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]),
                                 h=np.array([0.5, 0.5, 1.0])), np.array([0.5, 0.5])),
        # infinite sides: x1 free, x2 >= 0; a row with h = +inf is absent: x* = (-3, 0)
        "unbounded_side": (QPProblem(np.eye(2), np.array([3.0, 2.0]), lb=np.array([-inf, 0.0]),
                                     ub=np.array([inf, inf]),
                                     G=np.array([[1.0, 0.0], [0.0, 1.0]]),
                                     h=np.array([inf, 10.0])), np.array([-3.0, 0.0])),
        # a 7-variable IK-like QP whose constraints are all inactive: x* = -H⁻¹c
        "interior7": (QPProblem(np.diag(np.arange(1.0, 8.0)), -np.arange(1.0, 8.0) * 0.1,
                                lb=-np.ones(7), ub=np.ones(7), G=np.ones((1, 7)),
                                h=np.array([5.0])), np.full(7, 0.1)),
    }


REFERENCE = _ref()
# semidefinite H: x1 has no curvature, c pushes x2 up to its bound: x* = (0, 2) (x1 free in
# the kernel of H with c1 = 0: any x1 in the box is optimal, the box is (-1, 1) so check x2)
SEMIDEFINITE = QPProblem(np.diag([0.0, 1.0]), np.array([0.0, -3.0]), lb=-np.ones(2),
                         ub=np.array([1.0, 2.0]))
INFEASIBLE = {
    "box": QPProblem(np.eye(2), np.zeros(2), lb=np.array([0.0, 1.0]), ub=np.array([1.0, 0.0])),
    "inequalities": QPProblem(np.eye(2), np.ones(2), G=np.array([[1.0, 1.0], [-1.0, -1.0]]),
                              h=np.array([-1.0, -1.0]), lb=-5 * np.ones(2), ub=5 * np.ones(2)),
    "equality_vs_box": QPProblem(np.eye(2), np.zeros(2), A=np.array([[1.0, 1.0]]),
                                 b=np.array([5.0]), lb=-np.ones(2), ub=np.ones(2)),
}


def _solver(name: str, **kw: object) -> QPSolver:
    return QPSolver(name, **kw)  # type: ignore[arg-type]


def _quiet(f, *a, **k):  # the approximate backends warn on failures
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return f(*a, **k)


# ---- agreement with the references ----------------------------------------------------------
@pytest.mark.parametrize("case", sorted(REFERENCE))
@pytest.mark.parametrize("backend", BACKENDS)
def test_reference_solution(backend: str, case: str) -> None:
    problem, x_star = REFERENCE[case]
    s = _solver(backend)
    sol = _quiet(s.solve, problem)
    tol = s.backend.tolerance
    assert sol.found, (sol.status, sol.message)
    assert sol.status in ("optimal", "inaccurate")
    assert np.allclose(sol.x, x_star, atol=tol), (sol.x, x_star)
    assert sol.primal_residual <= tol
    assert sol.check(tol)
    assert np.isfinite(sol.x).all() and sol.time > 0
    if s.backend.exact:
        assert sol.status == "optimal" and sol.primal_residual <= 1e-8


@pytest.mark.parametrize("backend", [b for b in BACKENDS if not b.startswith("qpsolvers:")])
def test_duals_certify_optimality(backend: str) -> None:
    """KKT of the mixed case from the backend's duals: stationarity and complementarity."""
    problem, _ = REFERENCE["mixed"]
    s = _solver(backend, options={"eps_abs": 1e-10} if backend == "proxqp" else None)
    sol = _quiet(s.solve, problem)
    if sol.z_box is None or sol.z is None or sol.y is None:
        pytest.skip(f"{backend} gives no duals")
    grad = problem.H @ sol.x + problem.c
    r = grad + problem.G.T @ sol.z + problem.A.T @ sol.y + sol.z_box
    atol = 1e-7 if s.backend.exact else s.backend.tolerance
    assert np.abs(r).max() <= atol, r
    assert (sol.z >= -atol).all()
    # by hand: x1 at its upper bound 1.2 with z_box[0] = 2 - 1.2 = 0.8; x2 fixed by the equality
    assert sol.z_box[0] == pytest.approx(0.8, abs=atol)
    assert sol.y[0] == pytest.approx(-0.5, abs=atol)


@pytest.mark.parametrize("backend", BACKENDS)
def test_inequality_multiplier(backend: str) -> None:
    problem, _ = REFERENCE["inequality_only"]
    s = _solver(backend)
    sol = _quiet(s.solve, problem)
    assert sol.found
    if sol.z is not None:
        assert sol.z[0] == pytest.approx(0.5, abs=max(s.backend.tolerance, 1e-7))
    assert sol.active_inequalities.tolist() == [0] or not s.backend.exact


@pytest.mark.parametrize("backend", BACKENDS)
def test_semidefinite_hessian(backend: str) -> None:
    sol = _quiet(_solver(backend).solve, SEMIDEFINITE)
    if backend in NEEDS_PD:
        assert not sol.found and sol.status in ("nonconvex", "numerical_error")
        assert np.isfinite(sol.x).all()
        return
    assert sol.found, sol.message
    assert sol.x[1] == pytest.approx(2.0, abs=1e-3)
    assert -1 - 1e-3 <= sol.x[0] <= 1 + 1e-3


# ---- infeasible problems fail cleanly --------------------------------------------------------
@pytest.mark.parametrize("case", sorted(INFEASIBLE))
@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible(backend: str, case: str) -> None:
    problem = INFEASIBLE[case]
    sol = _quiet(_solver(backend).solve, problem)
    assert not sol.found
    assert sol.status == "infeasible", sol.message
    assert np.isfinite(sol.x).all() and sol.x.shape == (problem.n,)
    assert not sol.check()  # no x can pass
    evidence = (sol.violated_bounds.size + sol.violated_inequalities.size
                + sol.violated_equalities.size)
    assert evidence > 0 or "lb > ub" in sol.message
    if case == "box":
        assert "lb > ub at indices [1]" in sol.message
    assert sol.z is None and sol.z_box is None  # no duals from a failed solve


def test_infeasible_best_effort_is_inside_the_box() -> None:
    sol = QPSolver("daqp").solve(INFEASIBLE["equality_vs_box"])
    assert (sol.x >= -1).all() and (sol.x <= 1).all()
    assert sol.violated_equalities.tolist() == [0]


# ---- the independent check downgrades a wrong "optimal" -------------------------------------
class _Sloppy(Backend):
    """A backend that claims optimality for an x outside the box by 1e-3."""

    name = "sloppy"

    def solve(self, H, c, lb, ub, G, h, A, b, x0):
        return ub + 1e-3, "optimal", None, None, None, 1, ""


def test_check_downgrades_to_inaccurate() -> None:
    s = QPSolver("daqp")
    s.backend = _Sloppy()
    problem, _ = REFERENCE["box_only"]
    sol = s.solve(problem)
    assert sol.found and sol.status == "inaccurate"
    assert sol.bound_violation == pytest.approx(1e-3)
    assert not sol.check(1e-4) and sol.check(1e-2)
    assert "violates" in sol.message
    fast = s.solve_arrays(problem.H, problem.c, problem.lb, problem.ub, verify=False)
    assert fast.status == "optimal" and not fast.check()  # unverified, but checkable


@pytest.mark.parametrize("backend", [b for b in BACKENDS if "osqp" in b or "proxqp" in b])
def test_loose_approximate_solver_is_flagged(backend: str) -> None:
    """At a loose tolerance the approximate solvers miss the box; the status must say so."""
    problem, x_star = REFERENCE["box_only"]
    opts = {"eps_abs": 1e-2, "eps_rel": 1e-2}
    if "osqp" in backend:
        opts["polishing"] = False
    try:
        s = _solver(backend, options=opts)
    except InvalidOptionError:
        opts.pop("polishing")
        opts["polish"] = False
        s = _solver(backend, options=opts)
    sol = _quiet(s.solve, problem)
    assert sol.found
    assert (sol.status == "inaccurate") == (sol.primal_residual > s.tol)
    assert sol.status == "inaccurate" or np.allclose(sol.x, x_star, atol=1e-6)


# ---- backends and options by name ------------------------------------------------------------
def test_unknown_backend_lists_installed() -> None:
    with pytest.raises(SolverNotFoundError) as err:
        QPSolver("no-such-solver")
    text = str(err.value)
    assert "QP backend" in text and "no-such-solver" in text
    for name in INSTALLED:
        assert repr(name) in text
    assert err.value.available == sorted(INSTALLED)


def test_missing_known_backend_says_how_to_install() -> None:
    missing = [n for n in oq.INSTALL_HINTS if n not in INSTALLED]
    if not missing:
        pytest.skip("every known backend is installed")
    with pytest.raises(SolverNotFoundError, match="pip install"):
        QPSolver(missing[0])


def test_available_and_default() -> None:
    assert "daqp" in INSTALLED  # a runtime dependency
    assert oq.default_backend() == "daqp"
    assert QPSolver().name == "daqp"
    assert QPSolver("daqp", native=False).name == "qpsolvers:daqp"
    assert QPSolver("qpsolvers:daqp").backend.native is False


@pytest.mark.parametrize("backend", BACKENDS)
def test_unknown_option_rejected(backend: str) -> None:
    with pytest.raises(InvalidOptionError):
        _quiet(_solver, backend, options={"no_such_option_xyz": 1})


@pytest.mark.parametrize("bad", [[("iter_limit", 3)], "iter_limit", 3])
def test_options_must_be_a_mapping(bad: object) -> None:
    with pytest.raises(InvalidOptionError, match="mapping"):
        QPSolver("daqp", options=bad)  # type: ignore[arg-type]


def test_valid_options_are_used() -> None:
    problem, _ = REFERENCE["box_only"]
    # DAQP with an iteration limit of 1 cannot reach the vertex (3 bounds to activate)
    sol = QPSolver("daqp", options={"iter_limit": 1}).solve(problem)
    assert sol.status == "max_iter" and not sol.found and np.isfinite(sol.x).all()
    if "proxqp" in INSTALLED:
        tight = QPSolver("proxqp", options={"eps_abs": 1e-10}).solve(problem)
        assert tight.status == "optimal"
        assert np.abs(tight.x - REFERENCE["box_only"][1]).max() < 1e-8


# ---- warm start and the persistent objects ---------------------------------------------------
def _ik_like(rng: np.random.Generator, n: int = 7, m: int = 3) -> QPProblem:
    J = rng.standard_normal((6, n))
    return QPProblem(J.T @ J + 1e-3 * np.eye(n), rng.standard_normal(n), lb=-0.5 * np.ones(n),
                     ub=0.5 * np.ones(n), G=rng.standard_normal((m, n)), h=0.2 * np.ones(m))


@pytest.mark.skipif("proxqp" not in INSTALLED, reason="proxsuite not installed")
def test_proxqp_persistent_object_is_reused_and_warm_started() -> None:
    rng = np.random.default_rng(3)
    s = QPSolver("proxqp", options={"eps_abs": 1e-9})
    exact = QPSolver("daqp")
    p0 = _ik_like(rng)
    first = s.solve(p0)
    qp = s.backend._qp
    # a nearby problem with the same structure: the same ProxQP object, updated
    p1 = QPProblem(p0.H, p0.c + 1e-3, lb=p0.lb, ub=p0.ub, G=p0.G, h=p0.h)
    again = s.solve(p1)
    assert s.backend._qp is qp
    assert first.status == again.status == "optimal"
    assert np.abs(first.x - exact.solve(p0).x).max() < 1e-6
    assert np.abs(again.x - exact.solve(p1).x).max() < 1e-6
    # an unrelated problem of the same structure after it: still right, and not slow
    # (ProxQP's own WARM_START_WITH_PREVIOUS_RESULT needs ~1e4 iterations here)
    p3 = _ik_like(np.random.default_rng(99))
    far = s.solve(p3)
    assert far.iterations < 100 and np.abs(far.x - exact.solve(p3).x).max() < 1e-6
    # another structure: a new object, still right
    p2 = _ik_like(rng, m=5)
    s.solve(p2)
    assert s.backend._qp is not qp
    assert np.abs(s.solve(p2).x - exact.solve(p2).x).max() < 1e-6


@pytest.mark.parametrize("backend", BACKENDS)
def test_warm_start_gives_the_same_answer(backend: str) -> None:
    rng = np.random.default_rng(4)
    p = _ik_like(rng)
    s = _solver(backend)
    exact = QPSolver("daqp").solve(p).x
    cold = _quiet(s.solve, p)
    warm = _quiet(s.solve, p, warm_start=exact)
    assert cold.found and warm.found
    for sol in (cold, warm):  # right, or flagged
        assert sol.status == "inaccurate" or np.abs(sol.x - exact).max() <= s.backend.tolerance
    if s.backend.exact:
        assert np.abs(warm.x - exact).max() <= 1e-9


TIGHT = {"proxqp": {"eps_abs": 1e-9}, "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9}}


@pytest.mark.parametrize("tight", [False, True], ids=["default", "tight"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_agrees_on_ik_like_steps(backend: str, tight: bool) -> None:
    """Random Panda-like steps (H = JᵀJ + 1e-3 I): each backend within its tolerance of DAQP,
    or flagged "inaccurate" by the independent KKT check; with tight options, always within.
    DAQP itself is certified by the KKT conditions from its duals."""
    rng = np.random.default_rng(5)
    opts = TIGHT.get(backend.split(":")[-1]) if tight else None
    if tight and opts is None:
        pytest.skip("no tighter settings needed or known")
    s = _solver(backend, options=opts)
    ref = QPSolver("daqp")
    for _ in range(5):
        p = _ik_like(rng)
        r = ref.solve(p)
        # independent certificate of the reference: stationarity and dual signs
        kkt = p.H @ r.x + p.c + p.G.T @ r.z + r.z_box
        assert np.abs(kkt).max() < 1e-8 and (r.z >= -1e-10).all()
        assert (r.z_box[r.x > p.lb + 1e-9] >= -1e-10).all()
        assert (r.z_box[r.x < p.ub - 1e-9] <= 1e-10).all()
        sol = _quiet(s.solve, p)
        assert sol.found
        err = np.abs(sol.x - r.x).max()
        if tight:
            assert sol.status == "optimal" and err <= 1e-5
        else:
            assert sol.status == "inaccurate" or err <= s.backend.tolerance, (sol.status, err)


def test_solve_arrays_matches_solve() -> None:
    rng = np.random.default_rng(6)
    p = _ik_like(rng)
    s = QPSolver("daqp")
    a = s.solve(p)
    b = s.solve_arrays(p.H, p.c, p.lb, p.ub, p.G, p.h)
    c = s.solve_arrays(p.H, p.c, p.lb, p.ub, p.G, p.h, verify=False)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.x, c.x)
    assert set(a.active_bounds) == set(b.active_bounds)
    assert a.active_inequalities.tolist() == c.active_inequalities.tolist()
    # structure change between calls (no inequalities, then equalities only)
    d = s.solve_arrays(p.H, p.c, p.lb, p.ub)
    e = s.solve_arrays(p.H, p.c, A=np.ones((1, 7)), b=np.array([0.3]))
    assert d.check() and e.check() and abs(e.x.sum() - 0.3) < 1e-9


# ---- broken input raises ---------------------------------------------------------------------
@pytest.mark.parametrize("field", ["H", "c", "lb", "ub", "G", "h", "A", "b"])
def test_nan_raises(field: str) -> None:
    problem, _ = REFERENCE["mixed"]
    data = {k: getattr(problem, k).copy() for k in "H c lb ub G h A b".split()}
    data[field].flat[0] = np.nan
    with pytest.raises(NonFiniteError) as err:
        QPProblem(**data)
    assert err.value.name == field


@pytest.mark.parametrize(("field", "value"), [("lb", inf), ("ub", -inf), ("h", -inf),
                                              ("H", inf), ("c", inf), ("b", inf)])
def test_meaningless_infinity_raises(field: str, value: float) -> None:
    problem, _ = REFERENCE["mixed"]
    data = {k: getattr(problem, k).copy() for k in "H c lb ub G h A b".split()}
    data[field].flat[0] = value
    with pytest.raises(NonFiniteError):
        QPProblem(**data)


def test_shapes_and_pairs() -> None:
    with pytest.raises(ShapeError):
        QPProblem(np.eye(3), np.zeros(2))
    with pytest.raises(ShapeError):
        QPProblem(np.eye(2), np.zeros(2), lb=np.zeros(3))
    with pytest.raises(ShapeError):
        QPProblem(np.eye(2), np.zeros(2), G=np.ones((2, 2)), h=np.ones(3))
    with pytest.raises(InvalidInputError, match="together"):
        QPProblem(np.eye(2), np.zeros(2), G=np.ones((1, 2)))
    with pytest.raises(InvalidInputError):
        QPProblem(np.eye(2), ["a", "b"])
    row = QPProblem(np.eye(2), np.zeros(2), G=np.ones(2), h=np.ones(1))  # one row as a vector
    assert row.G.shape == (1, 2) and row.m == 1 and row.p == 0
    with pytest.raises(InvalidInputError):
        QPSolver("daqp").solve("not a problem")  # type: ignore[arg-type]
    with pytest.raises(NonFiniteError):
        QPSolver("daqp").solve(REFERENCE["box_only"][0], warm_start=[np.nan, 0, 0])


def test_cost_and_public_names() -> None:
    problem, x_star = REFERENCE["equality"]
    assert problem.cost(x_star) == pytest.approx(1.5)
    for name in oq.__all__:
        assert getattr(oq, name) is not None
    assert isinstance(QPSolver("daqp").solve(problem), QPSolution)
    assert oq.solve_qp(problem, "daqp").status == "optimal"
    assert set(oq.STATUSES) >= {"optimal", "inaccurate", "infeasible", "max_iter"}


def test_docstring_examples() -> None:
    import doctest

    import optik.qp.solver

    for mod in (oq, optik.qp.solver):
        res = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert res.attempted > 0 and res.failed == 0


def test_benchmark_script_runs(capsys) -> None:
    import importlib.util
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parent.parent / "benchmarks"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location("bench_qp_backends",
                                                      bench / "qp_backends.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        out = mod.main(["--quick", "--problems", "3"])
    finally:
        sys.path.remove(str(bench))
        sys.modules.pop("_benchlib", None)
    assert "daqp" in out and out["daqp"]["library direct"]["us"] > 0
    assert out["daqp"]["optik checked"]["err"] == 0.0
    assert "/qpsolvers" in capsys.readouterr().out


@pytest.mark.parametrize("backend", BACKENDS)
def test_one_solver_across_structures(backend: str) -> None:
    """One solver object through every reference problem twice (its structure caches change)."""
    s = _solver(backend)
    for _ in range(2):
        for case in sorted(REFERENCE):
            problem, x_star = REFERENCE[case]
            sol = _quiet(s.solve, problem)
            assert sol.found and np.allclose(sol.x, x_star, atol=s.backend.tolerance), case
        bad = _quiet(s.solve, INFEASIBLE["inequalities"])
        assert bad.status == "infeasible"
