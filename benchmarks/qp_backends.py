"""QP backends on a Panda-like IK step: µs per solve, native paths vs qpsolvers, one run.

    python3 benchmarks/qp_backends.py [--quick] [--problems N]

The QP is what one differential-IK step of a 7-joint arm solves: H = JᵀJ + 1e-3 I with J a
random (6, 7) matrix, c = −Jᵀ e, velocity bounds ±0.5 on every joint and 4 random
inequality rows G x <= h (a few of each active at the optimum). For every installed backend
it times the same N problems, cycled, through each route:

* ``library direct``: the solver's own Python API on pre-built arrays (``daqp.solve``; a
  persistent ``proxsuite.proxqp.dense.QP`` updated in place; ``quadprog.solve_qp``) — the floor;
* ``optik fast``: ``QPSolver(b).solve_arrays(..., verify=False)``;
* ``optik checked``: ``solve_arrays`` with the independent check (primal, + KKT for the
  approximate backends);
* ``optik problem``: ``QPSolver(b).solve(QPProblem)`` (problem validated beforehand, once);
* ``qpsolvers``: ``qpsolvers.solve_problem(Problem, solver=b)`` on a pre-built Problem;
* ``optik via qpsolvers``: ``QPSolver(b, native=False).solve_arrays``.

Columns: median µs per solve, the ratio to the qpsolvers route of the same backend and to the
fastest route of all, the largest distance to DAQP's answer and how many answers the check
flags ``inaccurate`` (or not found).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _benchlib import environment, per_call

from optik.qp import QPProblem, QPSolver, available_backends
from optik.qp.backends import NATIVE


def make_problems(n_problems: int, *, seed: int = 0, n: int = 7, m: int = 4) -> list[QPProblem]:
    """Panda-like IK steps: H = JᵀJ + 1e-3 I, c = −Jᵀe, |x| <= 0.5, G x <= h."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_problems):
        J = rng.standard_normal((6, n))
        e = rng.standard_normal(6)
        out.append(QPProblem(J.T @ J + 1e-3 * np.eye(n), -J.T @ e, lb=np.full(n, -0.5),
                             ub=np.full(n, 0.5), G=rng.standard_normal((m, n)),
                             h=rng.uniform(0.05, 0.3, m)))
    return out


def _cycle(problems: list[QPProblem], solve: Callable[[QPProblem], object]) -> Callable[[], None]:
    it = iter(())

    def step() -> None:
        nonlocal it
        try:
            p = next(it)
        except StopIteration:
            it = iter(problems)
            p = next(it)
        solve(p)

    return step


def _direct(name: str) -> Callable[[QPProblem], object] | None:
    """The library's own API, as lean as a hand-written call can be."""
    if name == "daqp":
        import daqp

        cache: dict[int, tuple] = {}

        def run(p: QPProblem) -> object:
            a = cache.get(id(p))
            if a is None:
                a = cache[id(p)] = (np.concatenate([p.ub, p.h]),
                                    np.concatenate([p.lb, np.full(p.m, -np.inf)]),
                                    np.zeros(p.n + p.m, dtype=np.intc))
            return daqp.solve(p.H, p.c, p.G, *a)
        return run
    if name == "proxqp":
        from proxsuite import proxqp

        state: dict[str, object] = {}

        def run(p: QPProblem) -> object:
            qp = state.get("qp")
            lin = np.full(p.m, -np.inf)
            if qp is None:
                qp = state["qp"] = proxqp.dense.QP(p.n, 0, p.m, True)
                qp.init(p.H, p.c, None, None, p.G, lin, p.h, p.lb, p.ub)
                qp.settings.initial_guess = proxqp.InitialGuess.COLD_START_WITH_PREVIOUS_RESULT
            else:
                qp.update(p.H, p.c, None, None, p.G, lin, p.h, p.lb, p.ub)
            qp.solve()
            return qp.results.x
        return run
    if name == "quadprog":
        import quadprog

        def run(p: QPProblem) -> object:
            eye = np.eye(p.n)
            C = np.vstack([-p.G, eye, -eye]).T
            d = np.concatenate([-p.h, p.lb, -p.ub])
            return quadprog.solve_qp(p.H, -p.c, C, d, 0)
        return run
    return None


def main(argv: list[str] | None = None) -> dict[str, dict[str, dict[str, float]]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short timing runs")
    ap.add_argument("--problems", type=int, default=20, help="distinct QPs cycled (default 20)")
    args = ap.parse_args(argv)
    min_time = 0.02 if args.quick else 0.3
    repeat = 3 if args.quick else 5
    problems = make_problems(args.problems)
    exact = QPSolver("daqp")
    ref = {id(p): exact.solve(p).x for p in problems}
    try:
        import qpsolvers

        qps_names = list(qpsolvers.available_solvers)
    except ImportError:  # pragma: no cover
        qpsolvers, qps_names = None, []

    print(environment())
    print(f"QP: n=7, 7 bounds, {problems[0].m} inequality rows, H = JᵀJ + 1e-3 I; "
          f"{len(problems)} problems cycled; median of {repeat} runs")
    results: dict[str, dict[str, dict[str, float]]] = {}
    for name in available_backends():
        routes: dict[str, Callable[[QPProblem], object]] = {}
        direct = _direct(name)
        if direct is not None:
            routes["library direct"] = direct
        native = QPSolver(name)
        if name in NATIVE:
            routes["optik fast"] = lambda p, s=native: s.solve_arrays(
                p.H, p.c, p.lb, p.ub, p.G, p.h, verify=False)
            routes["optik checked"] = lambda p, s=native: s.solve_arrays(
                p.H, p.c, p.lb, p.ub, p.G, p.h)
            routes["optik problem"] = native.solve
        if name in qps_names:
            qp_problems = {id(p): qpsolvers.Problem(p.H, p.c, p.G, p.h, lb=p.lb, ub=p.ub)
                           for p in problems}
            routes["qpsolvers"] = lambda p, q=qp_problems, b=name: qpsolvers.solve_problem(
                q[id(p)], solver=b)
            via = QPSolver(name, native=False)
            routes["optik via qpsolvers"] = lambda p, s=via: s.solve_arrays(
                p.H, p.c, p.lb, p.ub, p.G, p.h)
        rows: dict[str, dict[str, float]] = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for route, fn in routes.items():
                us = per_call(_cycle(problems, fn), repeat=repeat, min_time=min_time) * 1e6
                rows[route] = {"us": us}
            # accuracy of optik's answers on every problem (not timed)
            for route, solver in (("optik checked", native), ("optik via qpsolvers",
                                                              QPSolver(name, native=False)
                                                              if name in qps_names else None)):
                if route not in rows or solver is None:
                    continue
                sols = [solver.solve(p) for p in problems]
                rows[route]["err"] = max(float(np.abs(s.x - ref[id(p)]).max())
                                         for s, p in zip(sols, problems, strict=True))
                rows[route]["flagged"] = sum(s.status != "optimal" for s in sols)
        results[name] = rows

    best = min(r["us"] for rows in results.values() for r in rows.values())
    print(f"\n{'backend':<10} {'route':<20} {'us/solve':>9} {'/qpsolvers':>10} "
          f"{'/fastest':>9} {'max |x-x_daqp|':>15} {'flagged':>8}")
    for name, rows in results.items():
        base = rows.get("qpsolvers", {}).get("us")
        for route, r in rows.items():
            ratio = f"{r['us'] / base:.2f}" if base else "-"
            err = f"{r['err']:.1e}" if "err" in r else ""
            flagged = f"{int(r['flagged'])}/{len(problems)}" if "flagged" in r else ""
            print(f"{name:<10} {route:<20} {r['us']:>9.1f} {ratio:>10} {r['us'] / best:>9.2f} "
                  f"{err:>15} {flagged:>8}")
    return results


if __name__ == "__main__":
    main()
