"""A 20-link planar arm using its redundancy: the tip tracks a circle, a posture objective
shapes the other 18 degrees of freedom.

``optik.robots.load("planar_nr", n=20)`` (links of 0.05 m, no position limits) tracks a
circle with its tip (a planar position task: 2 rows) by per-step QP differential IK at 20 ms,
velocity limits 2 rad/s, three ways:

- no secondary objective (only a tiny damping): the null-space motion is whatever the
  minimum-norm step gives; the configuration drifts;
- a posture objective (toward an S-shaped arm; the start is a curled arc), weighted 0.1 on
  the same level;
- the same posture objective strictly prioritized (level 1, solved in the null space of the
  tip task: the tip's commanded velocity is exactly that of the tip task alone; what tip
  error remains comes from integrating the fast null-space motion over 20 ms).

Printed: tip tracking error and distance to the reference posture; plotted: the arm at a few
instants and both errors over time.

Run: python examples/07_planar20_redundancy.py [--quick] [--out DIR]
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import parse_args, save, table

import optik
from optik.limits import JointVelocityLimit

N = 20
DT = 0.02


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv, __doc__.splitlines()[0])
    robot = optik.robots.load("planar_nr", n=N)
    q0 = np.full(N, 0.12)  # start: a curled arc
    q_ref = np.where(np.arange(N) < N // 2, 0.3, -0.2)  # the posture wanted: an S
    p0 = robot.fk(q0)[:2, 3]
    centre, radius, period = p0 - np.array([0.15, 0.0]), 0.15, 4.0

    def circle(t: float) -> tuple[np.ndarray, np.ndarray]:
        w = 2 * np.pi / period
        p = centre + radius * np.array([np.cos(w * t), np.sin(w * t)])
        return p, radius * w * np.array([-np.sin(w * t), np.cos(w * t)])

    steps = round((period / 2 if args.quick else period * 2) / DT)
    limits = [JointVelocityLimit(velocity=2.0)]
    runs, rows = {}, []
    for name in ("no objective", "posture, weighted", "posture, priority 1"):
        tip = optik.FrameTask(p0, gain=10.0)
        tasks: list = [tip]
        if name != "no objective":
            posture = optik.PostureTask(q_ref, weight=0.1 if "weighted" in name else 1.0,
                                        gain=2.0)
            posture.priority = 1 if "priority" in name else 0
            tasks.append(posture)
        ik = optik.DiffIK(robot, tasks, limits=limits, damping=1e-6)
        out = ik.track(q0, circle, DT, steps=steps)
        dist = np.linalg.norm(out.q - q_ref, axis=1)
        runs[name] = (out, dist)
        rows.append([name, float(out.position_error[5:].max()), float(dist[-1]),
                     float(dist.max()), float(np.median(out.step_time) * 1e6)])
    table(["variant", "max tip error [m]", "final |q - q_ref| [rad]", "max |q - q_ref|",
           "median step [us]"], rows, f"{N}-link planar arm, tip on a circle, dt = 20 ms")

    fig, ax = plt.subplots(1, 4, figsize=(18, 4.2))
    for a, (name, (out, _)) in zip(ax[:3], runs.items(), strict=True):
        for k in np.linspace(0, len(out.q) - 1, 5).astype(int):
            pts = np.array([[0.0, 0.0]] + [robot.fk(out.q[k], f"link{i}")[:2, 3]
                                           for i in range(1, N + 1)])
            a.plot(pts[:, 0], pts[:, 1], "-o", ms=2, alpha=0.4 + 0.6 * k / len(out.q))
        c = np.array([circle(t)[0] for t in np.linspace(0, period, 100)])
        a.plot(c[:, 0], c[:, 1], "k--", lw=1)
        a.set(title=name, aspect="equal", xlabel="x [m]", ylabel="y [m]")
    for name, (out, dist) in runs.items():
        ax[3].plot(out.t, dist, label=name)
    ax[3].set(xlabel="t [s]", ylabel="|q - q_ref| [rad]", title="posture error")
    ax[3].legend(fontsize=8)
    figs = [save(fig, args.out, "07_planar20_redundancy.png")]
    return {"figures": figs, "rows": rows,
            "runs": {k: {"tip_error": v[0].position_error, "posture_distance": v[1]}
                     for k, v in runs.items()}}


if __name__ == "__main__":
    main(sys.argv[1:])
