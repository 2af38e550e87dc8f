"""The notes' closed forms -- offset elbow arm, PUMA-type arm, RexArm -- against optik's.

Reproduces three slides of the closed-form part of the notes, each formula written out here
and matched with optik's analytic solutions under the documented mapping of conventions:

- notes 000, "EX 3 (the robotic arm has offset d)" (after Spong): right arm
  theta1 = phi - alpha, left arm theta1 = phi + A tan(-sqrt(r^2 - d^2), -d), theta2 and theta3
  as for the articulated elbow. They hold on ``elbow_offset`` with d_notes = -d (the notes
  measure the offset along -z1). The notes name the side by the formula, optik by the
  geometry (the arm's plane right or left of the base axis, seen from above): for the notes'
  drawing, d_notes > 0, i.e. ``elbow_offset(d=-0.2)``, their "right arm" is optik's
  "shoulder left".
- notes 001, "Case 2 (d1 != 0)" (after Lynch and Park): theta1 = atan2(p_y, p_x) -
  atan2(d1, sqrt(r^2 - d1^2)) is optik's "shoulder right" on ``puma560`` with d1 = -d3; the
  other shoulder solution is pi + atan2(p_y, p_x) + atan2(d1, sqrt(r^2 - d1^2)). The notes
  print it with atan2(-sqrt(r^2 - d1^2), d1), which is a quarter turn away from it: not a
  solution.
- notes 003, the RexArm: theta1 = atan2(y, x), cos theta3 = (dz^2 + dr^2 - L2^2 -
  L3^2) / (2 L2 L3), theta2 = pi/2 - beta -/+ psi, theta4 = phi - theta2 - theta3 + pi/2, with
  angles from the vertical, clockwise: theta2 = pi/2 - q2, theta3 = -q3, theta4 = -q4,
  phi_notes = -phi on ``rexarm4``. Their "elbow up" (theta3 >= 0) is optik's "elbow up" when
  the wrist point is in front of the base axis.

Run: python examples/14_closed_forms_notes.py [--quick] [--out DIR]
"""

from __future__ import annotations

import math
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import angle_distance, fk_errors, parse_args, save, table, wrap

import optik


def spong_elbow(pc, d1, a2, a3, d):
    """The notes' 4 solutions of the elbow arm with shoulder offset ``d`` (notes' sign)."""
    xc, yc, zc = pc
    r2 = xc * xc + yc * yc
    phi = math.atan2(yc, xc)  # the notes' A tan(x_c, y_c)
    out = []
    for arm, th1 in (("right arm", phi - math.atan2(d, math.sqrt(r2 - d * d))),
                     ("left arm", phi + math.atan2(-d, -math.sqrt(r2 - d * d)))):
        u = xc * math.cos(th1) + yc * math.sin(th1)  # the reach in the arm's plane
        s = zc - d1
        D = (u * u + s * s - a2 * a2 - a3 * a3) / (2 * a2 * a3)
        for sg, el in ((1.0, "theta3 > 0"), (-1.0, "theta3 < 0")):
            th3 = math.atan2(sg * math.sqrt(1 - D * D), D)
            th2 = math.atan2(s, u) - math.atan2(a3 * math.sin(th3), a2 + a3 * math.cos(th3))
            out.append((f"{arm}, {el}", np.array([th1, th2, th3])))
    return out


def match(robot, sols, q):
    d = [angle_distance(robot, s.q, q) for s in sols]
    i = int(np.argmin(d))
    return sols[i], d[i]


def chain_points(robot, q):
    """The DH chain's corners: each origin, and the point after the row's d along z."""
    dh = robot.model.meta["dh"]
    pts = [np.zeros(3)]
    prev = np.eye(4)
    for i in range(robot.dof):
        pts.append(prev[:3, 3] + dh["d"][i] * prev[:3, 2])
        prev = robot.fk(q, f"link{i + 1}")
        pts.append(prev[:3, 3])
    return np.array(pts)


def elbow_case(q_case):
    rows, out = [], {}
    for d in (-0.2, 0.2):
        robot = optik.robots.load("elbow_offset", d=d)
        pc = robot.fk(q_case)[:3, 3]
        sols = optik.solve_all(robot, pc, method="analytic")
        for name, qn in spong_elbow(pc, 0.5, 1.0, 1.0, d=-d):
            s, dist = match(robot, sols, qn)
            pos, _ = fk_errors(robot, qn, pc)
            out[d, name] = {"label": str(s.label), "distance": dist, "fk_error": pos, "q": qn}
            rows.append([f"d = {d:+g} (d_notes = {-d:+g})", name, qn, str(s.label), dist, pos])
    table(["optik's robot", "notes' solution", "notes' q [rad]", "optik's label",
           "max |q - q_optik|", "|p(q) - p_c| (FK)"], rows,
          title="Offset elbow arm (notes 000, EX 3): the notes' formulas with d_notes = -d")
    return out


def puma_case(q_case):
    robot = optik.robots.load("puma560")
    T = robot.fk(q_case)
    pw = T[:3, 3]
    sols = optik.solve_all(robot, T, method="analytic")
    d1 = -robot.model.meta["dh"]["d"][2]  # Lynch & Park's offset is optik's -d3
    px, py = pw[0], pw[1]
    u = math.sqrt(px * px + py * py - d1 * d1)
    cands = {"theta1 = phi - alpha": math.atan2(py, px) - math.atan2(d1, u),
             "pi + phi + atan2(d1, sqrt(r^2 - d1^2))": math.pi + math.atan2(py, px)
             + math.atan2(d1, u),
             "pi + phi + atan2(-sqrt(r^2 - d1^2), d1) (as printed)": math.pi
             + math.atan2(py, px) + math.atan2(-u, d1)}
    rows, out = [], {}
    for name, th1 in cands.items():
        hits = [s for s in sols if abs(wrap(s.q[0] - th1)) < 1e-9]
        labels = sorted({str(s.label).split(",")[0] for s in hits})
        nearest = min(abs(float(wrap(s.q[0] - th1))) for s in sols)
        out[name] = {"theta1": th1, "solutions": len(hits), "sides": labels,
                     "nearest": nearest}
        rows.append([name, th1, len(hits), ", ".join(labels) or "-", nearest])
    table(["notes' theta1", "value [rad]", "optik's solutions with this q1", "optik's side",
           "nearest optik q1 [rad]"], rows,
          title=f"PUMA-type arm (notes 001, Case 2) on puma560, d1 = -d3 = {d1:g} m: "
                f"{len(sols)} closed-form solutions")
    return out, robot, sols


def rexarm_notes(robot, T):
    """The notes' (003) RexArm solutions of the pose ``T``, in the notes' angles and optik's.

    Returns ``(phi, dr, branches)``: optik's pitch ``phi`` (the notes' angle is ``-phi``), the
    wrist point's distance ``dr`` in front of the base axis, and per elbow ``(elbow_up,
    (theta1, theta2, theta3, theta4), q)`` with ``q`` the notes' angles mapped to optik's.
    """
    L1, L2, L3, L4 = (robot.model.meta["params"][k] for k in ("l1", "l2", "l3", "l4"))
    p = T[:3, 3]
    h = np.array([p[0], p[1], 0.0]) / math.hypot(p[0], p[1])
    phi = math.atan2(T[2, 0], T[:3, 0] @ h)  # optik's pitch: elevation of the last link
    dr = math.hypot(p[0], p[1]) - L4 * math.cos(phi)
    dz = p[2] - L4 * math.sin(phi) - L1
    th1 = math.atan2(p[1], p[0])
    c3 = (dz * dz + dr * dr - L2 * L2 - L3 * L3) / (2 * L2 * L3)
    beta = math.atan2(dz, dr)
    psi = math.acos((dz * dz + dr * dr + L2 * L2 - L3 * L3) / (2 * L2 * math.hypot(dz, dr)))
    branches = []
    for th3 in (math.acos(c3), -math.acos(c3)):
        th2 = math.pi / 2 - beta - psi if th3 >= 0 else math.pi / 2 - beta + psi
        th4 = -phi - th2 - th3 + math.pi / 2  # phi_notes = -phi
        branches.append((th3 >= 0, (th1, th2, th3, th4),
                         np.array([th1, math.pi / 2 - th2, -th3, -th4])))
    return phi, dr, branches


def rexarm_case(q_case):
    robot = optik.robots.load("rexarm4")
    T = robot.fk(q_case)
    phi, dr, branches = rexarm_notes(robot, T)
    sols = optik.solve_all(robot, T[:3, 3], method="analytic", phi=phi)
    rows, out = [], {}
    for up, notes, q_mapped in branches:
        name = "elbow up (theta3 >= 0)" if up else "elbow down (theta3 < 0)"
        s, dist = match(robot, sols, q_mapped)
        out[name] = {"label": str(s.label), "distance": dist, "q": q_mapped, "notes": notes}
        rows.append([name, np.array(notes), q_mapped, str(s.label), dist])
    table(["notes' solution", "notes' theta [rad]", "as optik's q (mapped)", "optik's label",
           "max |q - q_optik|"], rows,
          title=f"RexArm (notes 003), phi = {phi:.4f} rad (notes: {-phi:.4f}), wrist point "
                f"dr = {dr:.4f} m {'in front of' if dr > 0 else 'behind'} the base axis")
    return out, robot, sols, phi


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv, __doc__.splitlines()[0])
    elbow = elbow_case(np.array([0.6, 0.5, -1.1]))
    puma, puma_robot, puma_sols = puma_case(np.array([0.5, 0.4, -0.3, 0.6, 0.7, -0.2]))
    rexarm, rex_robot, _, phi = rexarm_case(np.array([0.3, 0.9, -1.2, -0.4]))

    fig, axes = plt.subplots(1, 3, figsize=(17, 6.8))
    below = {"fontsize": 7, "loc": "upper center", "bbox_to_anchor": (0.5, -0.2), "ncol": 1}
    # (a) elbow arm, the notes' drawing (d_notes = 0.2): top view, one solution per side
    robot = optik.robots.load("elbow_offset", d=-0.2)
    ax = axes[0]
    for k, name in enumerate(("right arm, theta3 > 0", "left arm, theta3 > 0")):
        v = elbow[-0.2, name]
        P = chain_points(robot, v["q"])
        ax.plot(P[:, 0], P[:, 1], "-o", ms=4, lw=2, color=f"C{k}",
                label=f"notes: {name.split(',')[0]}  =  optik: {v['label'].split(',')[0]}")
        ax.plot(P[2:4, 0], P[2:4, 1], "-", lw=6, color=f"C{k}", alpha=0.45)  # the offset d
    pc = robot.fk(elbow[-0.2, "right arm, theta3 > 0"]["q"])[:3, 3]
    ax.plot(*pc[:2], "k*", ms=14, label="wrist centre p_c (thick: the shoulder offset)")
    ax.plot([0, pc[0]], [0, pc[1]], "k:", lw=1, label="phi = atan2(y_c, x_c)")
    ax.plot(0, 0, "ko", ms=8, mfc="w", label="base axis")
    ax.set(aspect="equal", xlabel="x [m]", ylabel="y [m]",
           title="offset elbow arm, d_notes = 0.2\n(elbow_offset(d=-0.2)), seen from above")
    ax.legend(**below)
    # (b) PUMA: top view, one solution per shoulder side, and the notes' theta1 directions
    ax = axes[1]
    seen = set()
    for s in puma_sols:
        side = str(s.label).split(",")[0]
        if side in seen:
            continue
        seen.add(side)
        P = chain_points(puma_robot, s.q)
        ax.plot(P[:, 0], P[:, 1], "-o", ms=4, lw=2, label=f"optik: {side}")
    for (name, v), c in zip(puma.items(), ("C0", "C1", "C3"), strict=True):
        th = v["theta1"]
        ax.plot([0, 0.5 * math.cos(th)], [0, 0.5 * math.sin(th)], "--", lw=1.5, color=c,
                label=f"x1 at {name}" + ("" if v["solutions"] else ": not a solution"))
    ax.plot(0, 0, "ko", ms=8, mfc="w")
    ax.set(aspect="equal", xlabel="x [m]", ylabel="y [m]",
           title="PUMA-type arm (puma560, d1 = -d3), seen from above:\n"
                 "the notes' theta1 (dashed: the x1 direction)")
    ax.legend(**below)
    # (c) RexArm, side view in the arm's plane of the notes' two solutions
    ax = axes[2]
    for k, (name, v) in enumerate(rexarm.items()):
        P = np.array([rex_robot.fk(v["q"], f)[:3, 3] for f in rex_robot.frames])
        r = P[:, :2] @ np.array([math.cos(v["q"][0]), math.sin(v["q"][0])])
        th = v["notes"]
        ax.plot(r, P[:, 2], "-o", ms=4, lw=2, color=f"C{k}",
                label=f"notes: {name}, theta2..4 = ({th[1]:.2f}, {th[2]:.2f}, {th[3]:.2f})"
                      f"\n= optik: {v['label']}")
    ax.axvline(0, color="k", lw=0.6)
    ax.text(0.004, 0.01, "z0: theta2 = 0", fontsize=7, rotation=90)
    ax.set(aspect="equal", xlabel="r (toward the target) [m]", ylabel="z [m]",
           title="RexArm, in the arm's plane:\nthe notes' angles from the vertical, clockwise")
    ax.legend(**below)
    fig.suptitle("The notes' closed-form formulas, matched to optik's labelled solutions")
    fig.tight_layout()
    fig.subplots_adjust(bottom=0.3)
    figure = save(fig, args.out, "14_closed_forms_notes.png")
    return {"elbow": elbow, "puma": puma, "rexarm": rexarm, "rexarm_phi": phi,
            "figures": [figure]}


if __name__ == "__main__":
    main(sys.argv[1:])
