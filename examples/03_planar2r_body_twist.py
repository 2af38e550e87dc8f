"""Planar 2R: Newton-Raphson on the body twist, iterate by iterate (after Lynch & Park).

L1 = L2 = 1. The target is the tip pose at theta_d = (30 deg, 90 deg), the start is
theta^0 = (0 deg, 30 deg). Each iteration solves J_b(theta) dtheta = V_b with the body twist
V_b = log(T(theta)^-1 T_d); of its six components only the planar ones (v_x, v_y, w_z) are
used (weights [1, 1, 0, 0, 0, 1]), so J_b has 3 rows for 2 joints and the step is the
pseudo-inverse one (exact here: the planar twist of a reachable pose is in the range of J_b).
The printed columns are those of the textbook's table: theta^k, the tip (x, y), ||w_b||, ||v_b||.

Run: python examples/03_planar2r_body_twist.py [--quick] [--out DIR]
"""

from __future__ import annotations

import math
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import fk_errors, parse_args, save, table

import optik
from optik.spatial import body_twist

THETA_D = np.radians([30.0, 90.0])
THETA_0 = np.radians([0.0, 30.0])
WEIGHTS = [1, 1, 0, 0, 0, 1]  # (v_x, v_y, v_z, w_x, w_y, w_z): the planar twist


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv, __doc__.splitlines()[0])
    robot = optik.robots.load("planar2r", l1=1.0, l2=1.0)
    T_d = robot.fk(THETA_D)
    res = optik.solve(robot, T_d, method="newton", q0=THETA_0, error="body_twist",
                      weights=WEIGHTS, tol=1e-6, max_iter=20)

    rows, iterates = [], []
    for k, th in enumerate(res.history.q):
        T = robot.fk(th)  # recomputed here, not taken from the solver
        V = body_twist(T, T_d)  # [v; w], in the tip frame
        w_norm, v_norm = float(np.linalg.norm(V[3:])), float(np.linalg.norm(V[:3]))
        iterates.append({"k": k, "theta_deg": np.degrees(th), "xy": T[:2, 3].copy(),
                         "w_norm": w_norm, "v_norm": v_norm})
        rows.append([k, f"({np.degrees(th[0]):7.2f}, {np.degrees(th[1]):7.2f})",
                     f"({T[0, 3]:.4f}, {T[1, 3]:.4f})",
                     f"({V[0]:+.3g}, {V[1]:+.3g}, {V[5]:+.3g})", f"{w_norm:.3e}",
                     f"{v_norm:.3e}"])
    x_d, y_d = T_d[0, 3], T_d[1, 3]
    table(["k", "theta^k [deg]", "(x, y) [m]", "V_b (v_x, v_y, w_z)", "||w_b|| [rad]",
           "||v_b|| [m]"], rows,
          title=f"Newton-Raphson on the body twist, planar 2R, target theta_d = (30, 90) deg, "
                f"i.e. (x, y) = ({x_d:.4f}, {y_d:.4f}), start (0, 30) deg")
    pos, ang = fk_errors(robot, res.q, T_d)
    th = np.degrees(res.q)
    print(f"status {res.status} after {res.iterations} iterations; final theta = "
          f"({th[0]:.6f}, {th[1]:.6f}) deg; FK check: position error {pos:.2e} m, "
          f"orientation error {ang:.2e} rad")

    fig, (ax_a, ax_e) = plt.subplots(1, 2, figsize=(11, 4.8))
    cmap = plt.get_cmap("viridis")
    n = len(res.history.q)
    for k, thk in enumerate(res.history.q):
        x1, y1 = math.cos(thk[0]), math.sin(thk[0])
        x2, y2 = robot.fk(thk)[:2, 3]
        ax_a.plot([0, x1, x2], [0, y1, y2], "-o", color=cmap(k / max(n - 1, 1)), lw=2, ms=4,
                  label=f"k = {k}: ({np.degrees(thk[0]):.2f}, {np.degrees(thk[1]):.2f}) deg")
    ax_a.plot(x_d, y_d, "r*", ms=14, label="target tip")
    ax_a.set(xlabel="x [m]", ylabel="y [m]", title="arm at each iterate", aspect="equal")
    ax_a.grid(alpha=0.3)
    ax_a.legend(fontsize=8, loc="upper right")
    k = np.arange(n)
    ax_e.semilogy(k, [max(it["w_norm"], 1e-17) for it in iterates], "o-", label="||w_b||")
    ax_e.semilogy(k, [max(it["v_norm"], 1e-17) for it in iterates], "s-", label="||v_b||")
    ax_e.set(xlabel="iteration k", ylabel="norm", title="body twist V_b = log(T^-1 T_d)",
             xticks=k)
    ax_e.grid(alpha=0.3)
    ax_e.legend()
    fig.suptitle("Planar 2R: Newton-Raphson on the body twist (Lynch & Park)")
    fig.tight_layout()
    figure = save(fig, args.out, "03_planar2r_body_twist.png")
    return {"status": str(res.status), "iterations": res.iterations, "iterates": iterates,
            "q": res.q.copy(), "position_error": pos, "orientation_error": ang,
            "figures": [figure]}


if __name__ == "__main__":
    main(sys.argv[1:])
