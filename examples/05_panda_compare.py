"""Panda (7 dof, redundant): Newton, DLS, gradient and hybrid on the same random pose targets.

N targets are the FK of seeded random configurations (so each is reachable within the joint
limits); every method starts from the same seeded random configuration for a given target.
A run counts as a success only if the final q reaches the target pose (position and rotation
error each <= 1e-6, recomputed here by robot.fk) *and* lies within the joint limits: the
iterative methods ignore the limits unless ``clamp_limits=True`` (after each step, angles
are wrapped by 2 pi into the limits where possible, then clipped to the box).
``restarts=5`` retries from up to 5 further seeded random starts.

Run: python examples/05_panda_compare.py [--quick] [--out DIR]
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import fk_errors, parse_args, save, table

import optik

SEED_TARGETS, SEED_STARTS = 1, 2
CHECK_TOL = 1e-6  # FK check of position [m] and rotation [rad]: the solver's tol
COMMON = {"tol": 1e-6, "max_iter": 1000}
VARIANTS = {  # display name -> (method, options)
    "newton": ("newton", {}),
    "dls (adaptive damping)": ("dls", {}),
    "transpose (alpha 0.5, Armijo)": ("transpose", {"alpha": 0.5, "line_search": "armijo"}),
    "hybrid": ("hybrid", {}),
    "dls, restarts=5": ("dls", {"restarts": 5}),
    "dls, clamp_limits": ("dls", {"clamp_limits": True}),
    "dls, clamp_limits, restarts=5": ("dls", {"clamp_limits": True, "restarts": 5}),
    "newton, clamp_limits, restarts=5": ("newton", {"clamp_limits": True, "restarts": 5}),
}
BASE = list(VARIANTS)[:4]


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv, __doc__.splitlines()[0])
    n = 10 if args.quick else 100
    robot = optik.robots.load("panda")
    lo, hi = robot.lower, robot.upper
    q_targets = robot.random_configurations(n, rng=SEED_TARGETS)
    starts = robot.random_configurations(n, rng=SEED_STARTS)
    targets = [robot.fk(q) for q in q_targets]

    stats, first_runs, rows = {}, {}, []
    for vname, (method, opts) in VARIANTS.items():
        ok, reached, its, times, disagree = [], [], [], [], 0
        for j, (T, q0) in enumerate(zip(targets, starts, strict=True)):
            res = optik.solve(robot, T, method=method, q0=q0, **COMMON, **opts)
            pos, ang = fk_errors(robot, res.q, T)
            hit = pos <= CHECK_TOL and ang <= CHECK_TOL
            inside = bool(np.all(res.q >= lo - 1e-9) and np.all(res.q <= hi + 1e-9))
            ok.append(hit and inside)
            reached.append(hit)
            disagree += (hit and inside) != res.success
            its.append(res.info.get("total_iterations", res.iterations))
            times.append(res.time)
            if j == 0:
                first_runs[vname] = res
        its_ok = [k for k, s in zip(its, ok, strict=True) if s]
        stats[vname] = {
            "success_rate": float(np.mean(ok)), "reached_rate": float(np.mean(reached)),
            "median_iterations": float(np.median(its)),
            "p90_iterations": float(np.percentile(its, 90)),
            "median_iterations_success": float(np.median(its_ok)) if its_ok else float("nan"),
            "median_time_ms": 1e3 * float(np.median(times)), "disagreements": disagree}
        s = stats[vname]
        rows.append([vname, f"{s['success_rate']:.0%}", f"{s['reached_rate']:.0%}",
                     f"{s['median_iterations']:g}", f"{s['p90_iterations']:g}",
                     f"{s['median_iterations_success']:g}", f"{s['median_time_ms']:.2f}",
                     disagree])
    table(["method", "success", "pose reached", "median it.", "90th pct it.",
           "median it. (successes)", "median ms/solve", "flag != FK check"], rows,
          title=f"Panda, {n} random reachable pose targets, tol {COMMON['tol']:g}, max_iter "
                f"{COMMON['max_iter']} (success = pose reached by FK check and q within "
                f"limits; iterations summed over restarts)")

    fig, ax = plt.subplots(figsize=(8, 4.8))
    for vname in BASE:
        res = first_runs[vname]
        e = np.maximum(res.history.error, 1e-16)
        ax.semilogy(np.arange(len(e)), e, lw=1.5,
                    label=f"{vname}: {res.status}, {res.iterations} it.")
    ax.axhline(COMMON["tol"], color="gray", ls="--", lw=1, label="tol")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlim(0, COMMON["max_iter"] * 1.1)
    ax.set(xlabel="iteration k (linear below 1, log above)", ylabel="||e(q^k)|| (pose error)",
           title="Panda, target 1: error norm per iteration, same start for every method")
    ax.legend(fontsize=8)
    fig.tight_layout()
    figure = save(fig, args.out, "05_panda_error_history.png")
    return {"n": n, "stats": stats, "figures": [figure]}


if __name__ == "__main__":
    main(sys.argv[1:])
