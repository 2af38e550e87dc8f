"""Prototype NLP IK (optik.solvers.nlp_problem) on reachable targets: success and time.

Protocol of shared/PEERS.md: seeded reachable targets (FK of random configurations), one
random start each, tight success (1e-6 m, 1e-5 rad, within limits) re-checked by robot.fk.
Run: python3 benchmarks/nlp_prototype.py [--n 100] [--case pose|box_cone|box_axis|keepout]
     [--restarts 20] [--robot panda] [--configs sqp-qrqp,ipopt]
"""

import argparse
import time

import numpy as np

import optik
from optik.constraints import AxisCone, KeepOut, Orientation, PoseEquality, PositionBox
from optik.solvers.nlp_problem import NLPProblem
from optik.spatial import angle_between

_JIT = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}}
# name: (solver, solver_options, NLPProblem keywords)
CONFIGS = {
    "sqp-qrqp": ("sqpmethod", {}, {}),
    "sqp-qrqp-vm": ("sqpmethod", {}, {"codegen": False}),
    "sqp-qrqp-jit": ("sqpmethod", _JIT, {}),
    "sqp-qrqp-hard": ("sqpmethod", {}, {"elastic": False}),
    "sqp-daqp": ("sqpmethod", {"qpsol": "daqp"}, {}),
    "sqp-qpoases": ("sqpmethod", {"qpsol": "qpoases"}, {}),
    "ipopt": ("ipopt", {}, {}),
    "ipopt-vm": ("ipopt", {}, {"codegen": False}),
    "ipopt-elastic": ("ipopt", {}, {"elastic": True}),
}


KEEPOUT_POINTS = [("link4", (0, 0, 0)), ("link5", (0, 0, 0)), ("link6", (0, 0, 0))]


def make_constraints(case, T, robot=None, q_t=None, rng=None):
    if case == "pose":
        return [PoseEquality(T)]
    if case == "box_cone":  # Drake's second case: a 2 cm box, orientation within 5 deg
        return [PositionBox(T[:3, 3] - 0.01, T[:3, 3] + 0.01),
                Orientation(T[:3, :3], np.radians(5.0))]
    if case == "box_axis":
        return [PositionBox(T[:3, 3] - 0.01, T[:3, 3] + 0.01),
                AxisCone([0, 0, 1], T[:3, 2], np.radians(5.0))]
    if case == "keepout":  # box + axis cone + a keep-out sphere near the forearm
        pts = [robot.fk(q_t, f)[:3, 3] for f, _ in KEEPOUT_POINTS]
        u = rng.normal(size=3)
        c = pts[0] + 0.2 * u / np.linalg.norm(u)
        radius = min(0.15, 0.8 * min(np.linalg.norm(x - c) for x in pts))
        return [PositionBox(T[:3, 3] - 0.01, T[:3, 3] + 0.01),
                AxisCone([0, 0, 1], T[:3, 2], np.radians(5.0)),
                KeepOut(c, radius, points=KEEPOUT_POINTS)]
    raise ValueError(case)


def run(robot, case, name, n, seed=0, restarts=0):
    """(success rate, median ms, median iterations, build s, largest violation)."""
    solver, opts, kw = CONFIGS[name]
    rng = np.random.default_rng(seed)
    q_t = robot.random_configurations(n, rng=rng)
    q_s = robot.random_configurations(n, rng=rng)
    Ts = [robot.fk(q) for q in q_t]
    cons_all = [make_constraints(case, T, robot, q, rng) for T, q in zip(Ts, q_t, strict=True)]
    extra = np.random.default_rng(seed + 1)
    t0 = time.perf_counter()
    prob = NLPProblem(robot, cons_all[0], solver=solver, solver_options=opts, **kw)
    build = time.perf_counter() - t0
    prob.solve(q_s[0])  # warm-up (library loading)
    times, ok, iters, worst = [], 0, [], 0.0
    for T, q0, cons in zip(Ts, q_s, cons_all, strict=True):
        t = time.perf_counter()
        for k in range(restarts + 1):
            start = q0 if k == 0 else robot.random_configurations(1, rng=extra)[0]
            q, st = prob.solve(start, constraints=cons)
            if st["violation"] < 1e-6 and st["within_limits"]:
                break
        times.append(time.perf_counter() - t)
        iters.append(st.get("iter_count", -1))
        if not robot.within_limits(q, tol=1e-6):
            continue
        if case == "pose":  # re-checked here from FK, not from the solver's numbers
            Tq = robot.fk(q)
            good = (np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
                    and angle_between(Tq[:3, :3], T[:3, :3]) < 1e-5)
        else:
            v = max(c.violation(robot, q) for c in cons)
            good = v < 1e-6
            if good:
                worst = max(worst, v)
        ok += good
    assert prob.builds == 1
    return ok / n, 1e3 * float(np.median(times)), float(np.median(iters)), build, worst


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--case", default="pose", help="pose, box_cone, box_axis or keepout")
    ap.add_argument("--restarts", type=int, default=0)
    ap.add_argument("--robot", default="panda", help="a built-in robot (keepout: panda only)")
    ap.add_argument("--configs", default="sqp-qrqp,sqp-qrqp-vm,sqp-daqp,ipopt,ipopt-vm")
    args = ap.parse_args(argv)
    robot = optik.robots.load(args.robot)
    out = {}
    for name in args.configs.split(","):
        rate, ms, it, build, worst = run(robot, args.case, name, args.n,
                                         restarts=args.restarts)
        out[name] = (rate, ms)
        print(f"{args.robot:6s} {args.case:9s} {name:14s} restarts {args.restarts:2d} success "
              f"{100 * rate:5.1f} %  median {ms:6.3f} ms  median iters {it:4.0f}  "
              f"build {build:5.2f} s  largest violation of a success {worst:.1e}", flush=True)
    return out


if __name__ == "__main__":
    main()
