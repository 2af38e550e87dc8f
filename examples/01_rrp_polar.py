"""RRP polar arm: Newton and gradient IK from a regular, a singular and a doubly singular start.

The arm (d1 = 0.5) has p = (q3 c2 c1, q3 c2 s1, d1 + q3 s2); the target is p_d = (1, 1, 1).
From q0 = (0, 0, 1) Newton converges quadratically; at q2 = pi/2 the arm points straight up,
q1 no longer moves the tip and det J = q3^2 c2 = 0 (singular); with q3 = 0 as well the
Jacobian loses a second rank (doubly singular). The gradient method (J^T e) has no inverse
to blow up but is only linearly convergent, and with too large a step (alpha = 1) it cycles.

Run: python examples/01_rrp_polar.py [--quick] [--out DIR]
"""

from __future__ import annotations

import math
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from _common import angle_distance, cycle_period, fk_errors, parse_args, save, table

import optik

D1 = 0.5
TARGET = np.array([1.0, 1.0, 1.0])
COMMON = {"tol": 1e-5, "tol_q": 1e-6}
SHORT, LONG = 15, 100
STARTS = {
    "regular": (0.0, 0.0, 1.0),
    "singular": (-math.pi / 4, math.pi / 2, 1.0),
    "doubly singular": (0.0, math.pi / 2, 0.0),
}
METHODS = {  # display name -> (method, options)
    "Newton (no check)": ("newton", {}),
    "Newton + check": ("newton", {"singular_tol": 1e-4}),
    "gradient a=1": ("transpose", {"alpha": 1.0}),
    "gradient a=0.7": ("transpose", {"alpha": 0.7}),
}
STYLES = {  # one line style per method, so that coinciding runs stay visible
    "Newton (no check)": {"color": "C0", "marker": "s", "ms": 6, "ls": "--", "mfc": "none"},
    "Newton + check": {"color": "C1", "marker": "o", "ms": 3, "ls": "-"},
    "gradient a=1": {"color": "C2", "marker": "o", "ms": 3, "ls": "-"},
    "gradient a=0.7": {"color": "C3", "marker": "^", "ms": 4, "ls": "-"},
}


def note(res: optik.IKResult) -> str:
    """A short reason for how the run ended."""
    if res.status == optik.Status.SINGULAR:
        kind = res.info.get("singularity_measure", "det")
        return f"{kind} J = {res.info.get(kind, float('nan')):.1e} < 1e-4"
    if res.status == optik.Status.DIVERGED:
        return f"step blew up at k = {res.info.get('diverged_at', '?')}"
    if res.status == optik.Status.STALLED and res.info.get("saddle"):
        return "stuck: J^T e = 0 (saddle)"
    if res.status == optik.Status.MAX_ITERATIONS:
        p = cycle_period(res.history.q)
        if p:
            return f"{p}-cycle: no convergence"
        e = res.history.error
        return "still converging" if e[-1] < 0.9 * e[max(len(e) - 6, 0)] else "not converging"
    return ""


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv, __doc__.splitlines()[0])
    robot = optik.robots.load("rrp_polar", d1=D1)

    # Closed form, for reference; each checked by FK here.
    closed = optik.solve_all(robot, TARGET, method="analytic")
    analytic = []
    for i, r in enumerate(closed, start=1):
        pos, _ = fk_errors(robot, r.q, TARGET)
        analytic.append({"id": f"S{i}", "label": r.label, "q": r.q.copy(),
                         "position_error": pos, "status": str(r.status)})

    def which(q: np.ndarray) -> str:
        for a in analytic:
            if angle_distance(robot, q, a["q"]) < 1e-3:
                return a["id"]
        return "other"

    rows, results, runs = [], {}, {}
    for sname, q0 in STARTS.items():
        for mname, (method, opts) in METHODS.items():
            for max_iter in (SHORT, LONG):
                res = optik.solve(robot, TARGET, method=method, q0=q0, max_iter=max_iter,
                                  **COMMON, **opts)
                runs[sname, mname, max_iter] = res
                if max_iter == LONG and runs[sname, mname, SHORT].status != \
                        optik.Status.MAX_ITERATIONS:
                    continue  # the longer run only matters where 15 iterations ran out
                # the textbook's "final q" is the last iterate (res.q is the best one when
                # a run ends at max_iter)
                q_last = res.history.q[-1]
                pos, _ = fk_errors(robot, q_last, TARGET)
                reached = pos <= COMMON["tol"]
                sol = which(q_last) if reached else "-"
                results[sname, mname, max_iter] = {
                    "status": str(res.status), "iterations": res.iterations,
                    "q": q_last.copy(), "position_error": pos, "solution": sol,
                    "reached": reached}
                rows.append([f"{sname} {q0_str(q0)}", mname, max_iter, str(res.status),
                             res.iterations, q_last, pos, sol, note(res)])
    for a in analytic:
        rows.append(["(closed form)", "analytic", "-", a["status"], 0, a["q"],
                     a["position_error"], a["id"], a["label"]])
    table(["start q0", "method", "max_iter", "status", "iter", "final q",
           "|p(q) - p_d| (FK)", "solution", "note"], rows,
          title=f"RRP polar arm, d1 = {D1}, target p_d = (1, 1, 1), tol = 1e-5, tol_q = 1e-6")
    print("solution: the closed-form solution reached (final q compared modulo 2 pi); errors "
          "are recomputed here from robot.fk.\nS1, S2 (q3 > 0) are the two physical solutions; "
          "S3, S4 mirror them with the prismatic joint reversed (q3 < 0).")

    figures = []
    for i, (sname, q0) in enumerate(STARTS.items(), start=1):
        fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
        ax_e, ax_q = axes[0, 0], [axes[0, 1], axes[1, 0], axes[1, 1]]
        for mname in METHODS:
            res = runs[sname, mname, LONG]
            k = np.arange(len(res.history.error))
            style = {**STYLES[mname], "lw": 1.2,
                     "label": f"{mname} ({res.status}, {res.iterations} it.)"}
            ax_e.semilogy(k, np.maximum(res.history.error, 1e-16), **style)
            for j in range(3):
                ax_q[j].plot(k, res.history.q[:, j], **{**style, "label": mname})
        for a in analytic:
            if a["q"][2] > 0:  # the two physical solutions
                for j in range(3):
                    ax_q[j].axhline(a["q"][j], color="k", ls=":", lw=1)
        ax_e.axhline(COMMON["tol"], color="gray", ls="--", lw=1, label="tol")
        ax_e.set(xlabel="iteration k", ylabel="||e(q^k)||", title="error norm")
        ax_e.legend(fontsize=7)
        for j, name in enumerate(("q1 [rad]", "q2 [rad]", "q3 [m]")):
            ax_q[j].set(xlabel="iteration k", ylabel=name,
                        title=f"{name.split()[0]} (dotted: closed form, q3 > 0)")
            ax_q[j].set_xlim(-1, 40)
        ax_q[0].legend(fontsize=7)
        fig.suptitle(f"RRP polar arm, start {sname} q0 = {q0_str(q0)}, target (1, 1, 1)")
        fig.tight_layout()
        figures.append(save(fig, args.out, f"01_rrp_start{i}_{sname.replace(' ', '_')}.png"))

    return {"analytic": analytic, "results": results, "figures": figures}


def q0_str(q0) -> str:
    names = {math.pi / 2: "pi/2", -math.pi / 4: "-pi/4"}
    return "(" + ", ".join(names.get(v, f"{v:g}") for v in q0) + ")"


if __name__ == "__main__":
    main(sys.argv[1:])
