"""Planar 2R: basins of attraction of Newton and of the gradient method over a grid of starts.

Target (1, 1) with l1 = l2 = 1 has two solutions, elbow up and elbow down. Each start of a
grid over [-pi, pi]^2 is coloured by the solution the method reached (identified by comparing
the final q modulo 2 pi with the closed-form solutions), or by how it failed: stuck (singular,
stalled, unreachable or diverged) or no convergence within max_iter (cycling / wandering).
Newton's basins are fractal-looking near the singular lines q2 = 0, +-pi; the gradient
method's are two smooth regions separated by the stable manifolds of its saddles.

Run: python examples/02_planar2r_basins.py [--quick] [--out DIR]
"""

from __future__ import annotations

import math
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import angle_distance, cycle_period, fk_errors, parse_args, save, table
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

import optik

TARGET = np.array([1.0, 1.0])
OPTS = {"tol": 1e-6, "max_iter": 200}
METHODS = {  # display name -> (method, options)
    "Newton": ("newton", {}),
    "gradient (alpha = 0.5)": ("transpose", {"alpha": 0.5}),
}
STUCK, NOCONV = 2, 3  # classes 0 and 1 are the two closed-form solutions
STUCK_STATUS = {"singular", "stalled", "unreachable", "diverged"}


def classify(robot, res: optik.IKResult, analytic: list[np.ndarray]) -> int:
    """0 / 1: the closed-form solution reached (checked by FK); 2: stuck; 3: no convergence."""
    pos, _ = fk_errors(robot, res.q, TARGET)
    if pos <= 10 * OPTS["tol"]:
        d = [angle_distance(robot, res.q, a) for a in analytic]
        i = int(np.argmin(d))
        if d[i] < 1e-3:
            return i
    return NOCONV if str(res.status) == "max_iterations" else STUCK


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv, __doc__.splitlines()[0])
    n = 8 if args.quick else 60
    robot = optik.robots.load("planar2r", l1=1.0, l2=1.0)

    closed = optik.solve_all(robot, TARGET, method="analytic")
    analytic = [r.q.copy() for r in closed]
    labels = [str(r.label) for r in closed]
    for lab, q in zip(labels, analytic, strict=True):
        pos, _ = fk_errors(robot, q, TARGET)
        print(f"closed form {lab:>10}: q = ({q[0]:+.4f}, {q[1]:+.4f}) rad, FK error {pos:.1e}")
    assert len(analytic) == 2, "expected two closed-form solutions"
    names = [*labels, "stuck", "no convergence"]

    grid = np.linspace(-math.pi, math.pi, n)
    maps, fractions, iters, cycles = {}, {}, {}, {}
    for mname, (method, opts) in METHODS.items():
        cls = np.empty((n, n), dtype=int)  # cls[i2, i1]: row = q2, column = q1
        its, periods = [], []
        for i1, a in enumerate(grid):
            for i2, b in enumerate(grid):
                res = optik.solve(robot, TARGET, method=method, q0=(a, b), **OPTS, **opts)
                cls[i2, i1] = classify(robot, res, analytic)
                if cls[i2, i1] < 2:
                    its.append(res.iterations)
                elif cls[i2, i1] == NOCONV:
                    periods.append(cycle_period(res.history.q))
        maps[mname] = cls
        fractions[mname] = {nm: float(np.mean(cls == c)) for c, nm in enumerate(names)}
        iters[mname] = float(np.median(its)) if its else float("nan")
        cycles[mname] = sum(p is not None for p in periods) / len(periods) if periods else None

    table(["method", *names, "of which cycles", "median iter (reached)"],
          [[m, *(f"{fractions[m][nm]:.1%}" for nm in names),
            "-" if cycles[m] is None else f"{cycles[m]:.0%}", f"{iters[m]:g}"]
           for m in METHODS],
          title=f"Planar 2R, target (1, 1): fraction of {n} x {n} starts over [-pi, pi]^2 "
                f"(tol {OPTS['tol']:g}, max_iter {OPTS['max_iter']})")

    cmap = ListedColormap(["#1f77b4", "#ff7f0e", "#444444", "#d9d9d9"])
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
    for ax, (mname, cls) in zip(axes, maps.items(), strict=True):
        ax.imshow(cls, origin="lower", extent=(-math.pi, math.pi, -math.pi, math.pi),
                  cmap=cmap, vmin=-0.5, vmax=3.5, interpolation="nearest", aspect="equal")
        for k, q in enumerate(analytic):
            w = np.remainder(q + math.pi, 2 * math.pi) - math.pi
            ax.plot(*w, marker="*", ms=16, color="w", mec="k", label=f"{labels[k]} solution")
        ax.set(xlabel="q1 start [rad]", ylabel="q2 start [rad]", title=mname)
    axes[1].legend(handles=[Patch(color=cmap(c), label=nm) for c, nm in enumerate(names)],
                   loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    fig.suptitle("Planar 2R (l1 = l2 = 1), target (1, 1): which solution each start reaches "
                 "(stars: the closed-form solutions)")
    fig.tight_layout()
    figure = save(fig, args.out, "02_planar2r_basins.png")
    return {"n": n, "labels": labels, "analytic": analytic, "fractions": fractions,
            "maps": maps, "median_iterations": iters, "cycle_share": cycles, "figures": [figure]}


if __name__ == "__main__":
    main(sys.argv[1:])
