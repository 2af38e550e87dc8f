"""Panda: a constrained reach, the gripper pointing down into a box, the arm around an obstacle.

Hard constraints of ``method="nlp"`` (no target pose, only constraints):

- ``PositionBox``: the tip inside a 4 cm box in front of the robot;
- ``AxisCone``: the tip's z axis within 10 deg of straight down (free rotation about it);
- ``KeepOut``: points along the forearm and the wrist outside a sphere (the obstacle).

The same start is solved without the sphere and then with the sphere placed on the elbow of
that first answer: with it, the arm goes around. Every answer is checked here by FK alone: the box
corners, the cone angle and each point's distance to the sphere's centre.

Run: python examples/12_constrained_reach.py [--quick] [--out DIR]
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import parse_args, save, table

import optik
from optik.constraints import AxisCone, KeepOut, PositionBox

CENTER = np.array([0.5, 0.0, 0.45])  # box centre [m]
HALF = 0.02
CONE = np.deg2rad(10.0)
SPHERE_R = 0.1  # the obstacle: placed on the elbow of the unconstrained answer (see main)
# (frame, point in the frame [m]): along the forearm (link 4 -> 5) and the wrist
POINTS = [("link4", (0.0, 0.0, 0.0)), ("link5", (0.0, 0.0, -0.1)),
          ("link5", (0.0, 0.0, 0.0)), ("link6", (0.0, 0.0, 0.0)),
          ("link7", (0.0, 0.0, 0.0))]
CHAIN = ["base", *(f"link{i}" for i in range(1, 8)), "tool"]


def check(robot, q, SPHERE_C):
    """By FK alone: box excess [m], cone excess [rad], sphere penetration [m]."""
    T = robot.fk(q)
    p = T[:3, 3]
    box = float(max(0.0, np.max(np.abs(p - CENTER) - HALF)))
    cone = float(max(0.0, np.arccos(np.clip(-T[2, 2], -1, 1)) - CONE))
    pts = [robot.fk(q, f) @ np.array([*x, 1.0]) for f, x in POINTS]
    pen = float(max(0.0, max(SPHERE_R - np.linalg.norm(x[:3] - SPHERE_C) for x in pts)))
    return box, cone, pen


def chain_points(robot, q):
    return np.array([robot.fk(q, f)[:3, 3] for f in CHAIN])


def main(argv=None) -> dict:
    args = parse_args(argv, __doc__.split("\n")[0])
    robot = optik.robots.load("panda")
    q0 = np.array([-0.6, 0.6, 0.3, -1.6, 0.0, 2.0, 0.8])
    base = [PositionBox(CENTER - HALF, CENTER + HALF), AxisCone([0, 0, 1], [0, 0, -1], CONE)]
    restarts = 5 if args.quick else 20
    free = optik.solve(robot, None, method="nlp", constraints=base, q0=q0, restarts=restarts)
    # the obstacle where the free answer's elbow is (2 cm off it): that answer collides
    SPHERE_C = robot.fk(free.q, "link4")[:3, 3] + np.array([0.0, 0.0, 0.02])
    keep = KeepOut(SPHERE_C, SPHERE_R, points=POINTS)
    out, rows = {"sphere": (SPHERE_C, SPHERE_R)}, []
    for name, cons in (("box + cone", base), ("box + cone + keep-out", [*base, keep])):
        res = free if name == "box + cone" else optik.solve(
            robot, None, method="nlp", constraints=cons, q0=q0, restarts=restarts)
        box, cone, pen = check(robot, res.q, SPHERE_C)
        pen_ok = pen <= 1e-6 or name == "box + cone"  # the free answer ignores the sphere
        ok = box <= 1e-6 and pen_ok and cone <= 1e-5 and robot.within_limits(res.q)
        out[name] = {"result": res, "box": box, "cone": cone, "penetration": pen,
                     "met": ok, "clearance": float(min(
                         np.linalg.norm((robot.fk(res.q, f) @ np.array([*x, 1.0]))[:3]
                                        - SPHERE_C) for f, x in POINTS) - SPHERE_R)}
        rows.append([name, str(res.status), res.starts, f"{box:.1e}", f"{np.degrees(cone):.1e}",
                     f"{out[name]['clearance']:+.3f}", "yes" if ok else "no",
                     f"{1e3 * res.time:.1f}"])
    table(["constraints", "status", "starts", "box excess [m]", "cone excess [deg]",
           "sphere clearance [m]", "all met (FK)", "ms"], rows,
          title="Panda constrained reach (method='nlp', checked by FK)")
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
    ax.plot_wireframe(SPHERE_C[0] + SPHERE_R * np.cos(u) * np.sin(v),
                      SPHERE_C[1] + SPHERE_R * np.sin(u) * np.sin(v),
                      SPHERE_C[2] + SPHERE_R * np.cos(v), color="0.6", linewidth=0.4)
    for name, color in (("box + cone", "tab:red"), ("box + cone + keep-out", "tab:green")):
        P = chain_points(robot, out[name]["result"].q)
        ax.plot(P[:, 0], P[:, 1], P[:, 2], "o-", color=color, label=name)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    for i, a in enumerate(corners):  # the 12 edges of the box
        for b in corners[i + 1:]:
            if np.sum(a != b) == 1:
                e = CENTER + HALF * np.array([a, b])
                ax.plot(e[:, 0], e[:, 1], e[:, 2], "b-", lw=0.8)
    pts = np.vstack([chain_points(robot, out[k]["result"].q) for k in
                     ("box + cone", "box + cone + keep-out")] + [SPHERE_C + SPHERE_R,
                                                                 SPHERE_C - SPHERE_R])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    ax.set_box_aspect(hi - lo)  # equal scales: the sphere looks round
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left")
    ax.set_title("tip in the box, pointing down; arm outside the sphere (green)")
    out["figures"] = [save(fig, args.out, "12_constrained_reach.png")]
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
