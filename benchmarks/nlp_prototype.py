"""Prototype NLP IK (optik.solvers.nlp_problem) on Panda pose targets: success and time.

Protocol of shared/PEERS.md: seeded reachable targets (FK of random configurations), one
random start each, tight success (1e-6 m, 1e-5 rad, within limits) re-checked by robot.fk.
Run: python3 benchmarks/nlp_prototype.py [--n 100] [--case pose|box_cone]
"""

import argparse
import time

import numpy as np

import optik
from optik.constraints import AxisCone, Orientation, PoseEquality, PositionBox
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


def make_constraints(case, T):
    if case == "pose":
        return [PoseEquality(T)]
    if case == "box_cone":  # Drake's second case: a 2 cm box, orientation within 5 deg
        return [PositionBox(T[:3, 3] - 0.01, T[:3, 3] + 0.01),
                Orientation(T[:3, :3], np.radians(5.0))]
    if case == "box_axis":
        return [PositionBox(T[:3, 3] - 0.01, T[:3, 3] + 0.01),
                AxisCone([0, 0, 1], T[:3, 2], np.radians(5.0))]
    raise ValueError(case)


def run(robot, case, name, n, seed=0):
    solver, opts, kw = CONFIGS[name]
    rng = np.random.default_rng(seed)
    q_t = robot.random_configurations(n, rng=rng)
    q_s = robot.random_configurations(n, rng=rng)
    Ts = [robot.fk(q) for q in q_t]
    t0 = time.perf_counter()
    prob = NLPProblem(robot, make_constraints(case, Ts[0]), solver=solver,
                      solver_options=opts, **kw)
    build = time.perf_counter() - t0
    prob.solve(q_s[0])  # warm-up (jit loading)
    times, ok, iters = [], 0, []
    for T, q0 in zip(Ts, q_s, strict=True):
        cons = make_constraints(case, T)
        t = time.perf_counter()
        q, st = prob.solve(q0, constraints=cons)
        times.append(time.perf_counter() - t)
        iters.append(st.get("iter_count", -1))
        if not robot.within_limits(q, tol=1e-6):
            continue
        if case == "pose":
            Tq = robot.fk(q)
            good = (np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
                    and angle_between(Tq[:3, :3], T[:3, :3]) < 1e-5)
        else:
            good = max(c.violation(robot, q) for c in cons) < 1e-6
        ok += good
    assert prob.builds == 1
    return ok / n, 1e3 * float(np.median(times)), float(np.median(iters)), build


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--case", default="pose")
    ap.add_argument("--configs", default="sqp-qrqp,sqp-qrqp-vm,sqp-daqp,ipopt,ipopt-vm")
    args = ap.parse_args(argv)
    robot = optik.robots.load("panda")
    out = {}
    for name in args.configs.split(","):
        rate, ms, it, build = run(robot, args.case, name, args.n)
        out[name] = (rate, ms)
        print(f"{args.case:9s} {name:14s} success {100 * rate:5.1f} %  median {ms:6.3f} ms  "
              f"median iters {it:4.0f}  build {build:5.2f} s", flush=True)
    return out


if __name__ == "__main__":
    main()
