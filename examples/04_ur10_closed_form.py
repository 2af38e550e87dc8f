"""UR10: the 8 closed-form IK solutions of one pose, and the numerical solver finding them too.

The pose is the FK of a seeded random configuration. The closed form gives up to 8 solutions
(shoulder left / right x elbow up / down x wrist up / down); each is checked here by
``robot.fk``. Then Newton from many seeded random starts (``solve_all(..., method="newton",
restarts=...)``) collects the distinct solutions it converges to; each is matched to a
closed-form one (angles compared modulo 2 pi) and checked by FK as well.

Run: python examples/04_ur10_closed_form.py [--quick] [--out DIR]
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import angle_distance, fk_errors, parse_args, save, table, wrap

import optik

SEED = 2024
MATCH_TOL = 1e-4  # rad, max over the joints, modulo 2 pi


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv, __doc__.splitlines()[0])
    restarts = 100 if args.quick else 300
    robot = optik.robots.load("ur10")
    q_true = robot.random_configurations(1, rng=SEED)[0]
    T = robot.fk(q_true)
    print(f"UR10 target: FK of q* = {np.array2string(q_true, precision=4)} (seed {SEED})")

    closed = optik.solve_all(robot, T, method="analytic")
    sols, rows = [], []
    for r in closed:
        pos, ang = fk_errors(robot, r.q, T)
        is_true = angle_distance(robot, r.q, q_true) < 1e-6
        sols.append({"label": str(r.label), "q": r.q.copy(), "position_error": pos,
                     "orientation_error": ang})
        rows.append([r.label, wrap(r.q), pos, ang, "<- q*" if is_true else ""])
    table(["closed-form branch", "q [rad] (wrapped to [-pi, pi))", "pos. err [m] (FK)",
           "orient. err [rad] (FK)", ""], rows,
          title=f"{len(closed)} closed-form solutions, each verified by robot.fk")

    numeric = optik.solve_all(robot, T, method="newton", restarts=restarts, seed=SEED,
                              tol=1e-10)
    matched: dict[int, dict] = {}
    unmatched = []
    for r in numeric:
        pos, ang = fk_errors(robot, r.q, T)
        d = [angle_distance(robot, r.q, s["q"]) for s in sols]
        i = int(np.argmin(d)) if d else -1
        entry = {"q": r.q.copy(), "distance": d[i] if d else np.inf, "position_error": pos,
                 "orientation_error": ang}
        if i >= 0 and d[i] < MATCH_TOL and i not in matched:
            matched[i] = entry
        else:
            unmatched.append(entry)
    rows = []
    for i, s in enumerate(sols):
        m = matched.get(i)
        rows.append([s["label"], "yes" if m else "NO",
                     wrap(m["q"]) if m else "-", m["distance"] if m else "-",
                     m["position_error"] if m else "-", m["orientation_error"] if m else "-"])
    table(["closed-form branch", "found", "Newton's q [rad] (wrapped)", "max |dq| mod 2pi",
           "pos. err [m] (FK)", "orient. err [rad] (FK)"], rows,
          title=f"Newton (tol 1e-10) from 1 + {restarts} seeded random starts (solve_all): "
                f"{len(numeric)} distinct solutions, {len(matched)} of {len(sols)} "
                f"closed-form ones matched, {len(unmatched)} unmatched")

    fig, ax = plt.subplots(figsize=(11, 4.8))
    n, width = len(sols), 0.8 / max(len(sols), 1)
    joints = np.arange(1, robot.dof + 1)
    for i, s in enumerate(sols):
        x = joints - 0.4 + (i + 0.5) * width
        ax.bar(x, wrap(s["q"]), width, color=plt.get_cmap("tab10")(i), label=s["label"])
        if i in matched:
            ax.plot(x, wrap(matched[i]["q"]), "kx", ms=5)
    ax.plot([], [], "kx", label="Newton (solve_all), matched")
    ax.axhline(0, color="k", lw=0.6)
    ax.set(xlabel="joint", ylabel="angle [rad], wrapped to [-pi, pi)", xticks=joints,
           ylim=(-np.pi, np.pi),
           title=f"UR10: the {n} IK solutions of one pose (bars: closed form; x: Newton)")
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    figure = save(fig, args.out, "04_ur10_solutions.png")
    return {"q_true": q_true, "target": T, "closed_form": sols, "numeric_count": len(numeric),
            "matched": len(matched), "unmatched": len(unmatched), "restarts": restarts,
            "figures": [figure]}


if __name__ == "__main__":
    main(sys.argv[1:])
