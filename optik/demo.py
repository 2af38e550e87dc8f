"""The demo behind ``python -m optik demo``: IK solvers compared on one built-in robot."""

from __future__ import annotations

import time

import numpy as np

from . import robots
from .solvers import solve, solve_all
from .spatial import angle_between

__all__ = ["run_demo"]


def run_demo(name: str = "ur5", *, n_targets: int = 20, seed: int = 0) -> dict[str, dict]:
    """Solve ``n_targets`` seeded random reachable poses with every method; print a table.

    Every success is re-checked here by forward kinematics (position < 1e-6 m, rotation
    < 1e-6 rad, joint limits), not trusted from the solver.

    Args:
        name: A built-in robot.
        n_targets: Number of targets (FK of seeded random configurations).
        seed: Seed of the targets and starts.

    Returns:
        Per method: success rate, median iterations and median time per solve [s].
    """
    robot = robots.load(name)
    rng = np.random.default_rng(seed)
    targets = robot.fk_batch(robot.random_configurations(n_targets, rng=rng))
    starts = robot.random_configurations(n_targets, rng=rng)
    methods: dict[str, dict] = {
        "newton": {}, "dls": {}, "transpose": {"alpha": 0.5, "line_search": "armijo"},
        "hybrid": {}, "dls + 5 restarts": {"restarts": 5},
    }
    has_closed_form = name in ("ur5", "ur10", "puma560")
    print(f"\nIK on {name}: {n_targets} random reachable poses, one random start each "
          "(max_iter 200)")
    print(f"{'method':18s} {'success':>8s} {'median iter':>12s} {'median time':>12s}")
    out: dict[str, dict] = {}
    for label, opts in methods.items():
        method = label.split(" ")[0]
        ok, iters, times = 0, [], []
        for T, q0 in zip(targets, starts, strict=True):
            t = time.perf_counter()
            res = solve(robot, T, method=method, q0=q0, max_iter=200, **opts)
            times.append(time.perf_counter() - t)
            Tq = robot.fk(res.q)
            reached = (np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
                       and angle_between(Tq[:3, :3], T[:3, :3]) < 1e-6
                       and robot.within_limits(res.q))
            ok += bool(res.success and reached)
            iters.append(res.iterations)
        out[label] = {"success": ok / n_targets, "iterations": float(np.median(iters)),
                      "time": float(np.median(times))}
        print(f"{label:18s} {100 * ok / n_targets:7.0f}% {np.median(iters):12.0f} "
              f"{1e3 * np.median(times):10.2f} ms")
    if has_closed_form:
        t = time.perf_counter()
        counts = [len(solve_all(robot, T, method="analytic", limits="filter")) for T in targets]
        dt = (time.perf_counter() - t) / n_targets
        out["analytic"] = {"solutions": float(np.mean(counts)), "time": dt}
        print(f"{'analytic (all)':18s} {np.mean(counts):6.1f} solutions per pose, "
              f"{1e3 * dt:.2f} ms per pose")
    return out
