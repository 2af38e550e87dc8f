"""Closed-form IK: optik's compiled closed forms vs ``ur-analytic-ik``, and vs optik's numerics.

    python3 benchmarks/analytic.py [--quick] [--n N] [--seed S]

Part 1 (UR5, UR10; needs ``pip install ur-analytic-ik``, in the ``bench`` extra): the same
poses (FK of seeded random configurations; a second set with the wrist singular, q5 = 0)
solved by ``optik.solve_all(robot, T, method="analytic")`` and the peer's
``inverse_kinematics(T)``, and the closest solution by ``optik.solve(..., q0=...)`` and the
peer's ``inverse_kinematics_closest(T, *q0)`` (``q0`` the generating configuration plus
0.1 rad noise). Reported: solutions per pose, poses without a solution, the worst FK error
of any returned solution (evaluated by optik's ``robot.fk``: the same DH table), the time per
pose for all solutions and for the closest one, from Python (per chunk of 10 poses the best
of several rounds, the calls of both interleaved chunk by chunk), and the ratio optik / peer
(< 1: optik faster).
The peer's UR10 table is the one of Universal Robots' CB3 DH page; optik's built-in ``ur10``
differs (the FK mismatch is printed), so the UR10 rows use ``Robot.from_dh`` with the peer's
table. ``solve_batch_analytic`` (the loop over poses in C; the closest solution of each, one
call for the whole set) is timed too.

Part 1b (UR5; ``--eaik-python`` or ``OPTIK_EAIK_PYTHON`` names a Python with ``EAIK``, in its
own venv): all solutions of the same poses by optik, by EAIK (subproblem decomposition,
C++) given optik's own DH table, and by ``ur-analytic-ik`` when installed; solutions per pose,
poses without one (EAIK's least-squares answers not counted), the worst FK error, the time
per call and optik / peer; optik's compiled kernel alone (its C loop over the poses) and the
glue (the call minus the kernel; the peers have no call that times their kernel alone); and
the call plus reading every solution's ``q`` (EAIK: its ``Q``; ur-analytic-ik returns the
arrays), what a user pays. Every figure is timed chunk by chunk of 10 poses in the same
rounds (optik's alternate with the peers'), the best round per chunk kept for each.

Part 2 (PUMA 560, planar 2R, RRP polar, elbow arm, rexarm4): optik's closed form vs optik's
own numerical ``solve_all`` (Newton from seeded restarts) on a few poses: whether both find
the same solution sets (angles modulo 2 pi, 1e-6), and their times.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable

import numpy as np
from _benchlib import Peer, environment

import optik
from optik.solvers.analytic import solve_batch_analytic

H = math.pi / 2
UR_ALPHA = [H, 0, 0, H, -H, 0]
PEER_UR10 = ([0, -0.612, -0.5723, 0, 0, 0], [0.1273, 0, 0, 0.163941, 0.1157, 0.0922])


def wrapped_distance(a: np.ndarray, b: np.ndarray) -> float:
    d = np.asarray(a, float) - np.asarray(b, float)
    return float(np.max(np.abs(np.remainder(d + math.pi, 2 * math.pi) - math.pi)))


def fk_error(robot: optik.Robot, q: np.ndarray, T: np.ndarray) -> float:
    F = robot.fk(np.asarray(q, dtype=float))
    return float(max(np.abs(F[:3, 3] - T[:3, 3]).max(), np.abs(F[:3, :3] - T[:3, :3]).max()))


def best_round(fns: list[Callable[[int, int], object]], n: int, rounds: int,
               chunk: int = 10) -> list[float]:
    """Per function, the total over chunks of poses of the best of ``rounds`` times [s].

    ``fn(a, b)`` runs poses ``a:b``; the functions are interleaved chunk by chunk, so that a
    burst of load on a shared machine hits all of them alike, and the best round per chunk
    is kept.
    """
    total = [0.0] * len(fns)
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        best = [math.inf] * len(fns)
        for _ in range(rounds):
            for i, f in enumerate(fns):
                t = time.perf_counter()
                f(a, b)
                best[i] = min(best[i], time.perf_counter() - t)
        total = [x + y for x, y in zip(total, best, strict=True)]
    return total


def ur_rows(name: str, robot: optik.Robot, peer: object, Q: np.ndarray, rounds: int,
            rng: np.random.Generator) -> dict:
    Ts = [robot.fk(q) for q in Q]
    q0s = [q + 0.1 * rng.standard_normal(6) for q in Q]
    mine = [optik.solve_all(robot, T, method="analytic") for T in Ts]
    theirs = [peer.inverse_kinematics(T) for T in Ts]  # type: ignore[attr-defined]
    row: dict = {"poses": len(Ts)}
    row["optik_solutions"] = float(np.mean([sum(r.success for r in s) for s in mine]))
    row["peer_solutions"] = float(np.mean([len(s) for s in theirs]))
    row["optik_none"] = sum(not any(r.success for r in s) for s in mine)
    row["peer_none"] = sum(len(s) == 0 for s in theirs)
    row["optik_worst_fk"] = max((fk_error(robot, r.q, T) for s, T in zip(mine, Ts, strict=True)
                                 for r in s if r.success), default=0.0)
    row["peer_worst_fk"] = max((fk_error(robot, q, T) for s, T in zip(theirs, Ts, strict=True)
                                for q in s), default=0.0)
    # the same solution sets (the peer lists members of a singular family too)
    same = 0
    for s, t in zip(mine, theirs, strict=True):
        a = [r.q for r in s if r.success]
        same += len(a) == len(t) and all(min(wrapped_distance(x, y) for y in t) < 1e-6
                                         for x in a)
    row["same_sets"] = same
    closest_mine = [optik.solve(robot, T, method="analytic", q0=q0) for T, q0 in
                    zip(Ts, q0s, strict=True)]
    closest_theirs = [peer.inverse_kinematics_closest(T, *q0)  # type: ignore[attr-defined]
                      for T, q0 in zip(Ts, q0s, strict=True)]
    agree = 0
    for m, t in zip(closest_mine, closest_theirs, strict=True):
        agree += bool(t) and m.success and wrapped_distance(m.q, t[0]) < 1e-6
    row["closest_agree"] = agree

    def all_optik(a: int, b: int) -> None:
        for T in Ts[a:b]:
            optik.solve_all(robot, T, method="analytic")

    def all_peer(a: int, b: int) -> None:
        for T in Ts[a:b]:
            peer.inverse_kinematics(T)  # type: ignore[attr-defined]

    def near_optik(a: int, b: int) -> None:
        for T, q0 in zip(Ts[a:b], q0s[a:b], strict=True):
            optik.solve(robot, T, method="analytic", q0=q0)

    def near_peer(a: int, b: int) -> None:
        for T, q0 in zip(Ts[a:b], q0s[a:b], strict=True):
            peer.inverse_kinematics_closest(T, *q0)  # type: ignore[attr-defined]

    Tarr = np.array(Ts)
    Q0 = np.array(q0s)

    t = best_round([all_optik, all_peer, near_optik, near_peer], len(Ts), rounds)
    tb = math.inf  # the whole set in one call
    for _ in range(rounds):
        t0 = time.perf_counter()
        solve_batch_analytic(robot, Tarr, q0=Q0)
        tb = min(tb, time.perf_counter() - t0)
    t.append(tb)
    n = len(Ts)
    row.update(all_optik_us=1e6 * t[0] / n, all_peer_us=1e6 * t[1] / n,
               closest_optik_us=1e6 * t[2] / n, closest_peer_us=1e6 * t[3] / n,
               batch_us=1e6 * t[4] / n)
    row["all_ratio"] = row["all_optik_us"] / row["all_peer_us"]
    row["closest_ratio"] = row["closest_optik_us"] / row["closest_peer_us"]
    print(f"{name:22s} {n:5d} {row['optik_solutions']:5.2f} {row['peer_solutions']:5.2f} "
          f"{row['optik_none']:4d} {row['peer_none']:4d} {row['optik_worst_fk']:9.1e} "
          f"{row['peer_worst_fk']:9.1e} {same:5d} {agree:5d}   "
          f"{row['all_optik_us']:6.2f} {row['all_peer_us']:6.2f} {row['all_ratio']:5.2f}   "
          f"{row['closest_optik_us']:6.2f} {row['closest_peer_us']:6.2f} "
          f"{row['closest_ratio']:5.2f}   {row['batch_us']:6.2f}")
    return row


def part1(n: int, rounds: int, seed: int) -> dict:
    try:
        import ur_analytic_ik
    except ImportError:
        print("ur-analytic-ik is not installed (pip install ur-analytic-ik, or "
              "pip install -e '.[bench]'): part 1 skipped")
        return {}
    ur5 = optik.robots.load("ur5")
    ur10_builtin = optik.robots.load("ur10")
    ur10 = optik.Robot.from_dh(*PEER_UR10, alpha=UR_ALPHA, name="ur10_peer_table")
    rng = np.random.default_rng(seed)
    Qc = ur10.random_configurations(20, rng=rng)
    mismatch = max(np.abs(np.asarray(ur_analytic_ik.ur10.forward_kinematics(*q))
                          - ur10_builtin.fk(q)).max() for q in Qc)
    same = max(np.abs(np.asarray(ur_analytic_ik.ur10.forward_kinematics(*q))
                      - ur10.fk(q)).max() for q in Qc)
    m5 = max(np.abs(np.asarray(ur_analytic_ik.ur5.forward_kinematics(*q)) - ur5.fk(q)).max()
             for q in Qc)
    print(f"FK of the peer vs optik: ur5 {m5:.1e}; ur10 vs optik's built-in ur10 {mismatch:.1e} "
          f"(another table: d1 0.1273 vs 0.118, a2 -0.612 vs -0.6127, a3 -0.5723 vs -0.5716, "
          f"d4 0.163941 vs 0.1639); ur10 vs from_dh(peer's table) {same:.1e}")
    print(f"\n{'':22s} {'poses':>5s} {'sol/pose':>11s} {'no sol':>9s} {'worst FK err':>19s} "
          f"{'same':>5s} {'clos.':>5s}   {'all solutions [us]':>20s}   "
          f"{'closest [us]':>20s}   {'batch':>6s}")
    print(f"{'':22s} {'':5s} {'optik':>5s} {'peer':>5s} {'optik':>4s} {'peer':>4s} "
          f"{'optik':>9s} {'peer':>9s} {'sets':>5s} {'agree':>5s}   {'optik':>6s} {'peer':>6s} "
          f"{'ratio':>5s}   {'optik':>6s} {'peer':>6s} {'ratio':>5s}   {'[us]':>6s}")
    out = {}
    for name, robot, peer in (("ur5", ur5, ur_analytic_ik.ur5),
                              ("ur10", ur10, ur_analytic_ik.ur10)):
        optik.solve_all(robot, robot.fk(np.zeros(6)), method="analytic")  # build once
        optik.solve(robot, robot.fk(np.zeros(6)), method="analytic", q0=np.zeros(6))
        Q = robot.random_configurations(n, rng=rng)
        out[name] = ur_rows(name, robot, peer, Q, rounds, rng)
        Qs = robot.random_configurations(max(10, n // 10), rng=rng)
        Qs[:, 4] = 0.0
        out[name + "_wrist_singular"] = ur_rows(name + " q5 = 0", robot, peer, Qs, rounds, rng)
    return out


def part2(n: int, restarts: int, seed: int) -> dict:
    print(f"\noptik's closed form vs optik's numerical solve_all (newton, 1 + {restarts} "
          "seeded starts, tol 1e-10), solutions compared modulo 2 pi (1e-6)")
    print(f"{'robot':14s} {'poses':>5s} {'closed':>7s} {'numeric':>8s} {'same sets':>9s} "
          f"{'closed [us]':>12s} {'numeric [ms]':>13s}")
    out = {}
    rng = np.random.default_rng(seed)
    for name in ("puma560", "planar2r", "rrp_polar", "elbow_offset", "rexarm4"):
        robot = optik.robots.load(name)
        opts = {}
        nc = nn = same = 0
        tc = tn = 0.0
        Q = robot.random_configurations(n, rng=rng)
        first = True
        for q in Q:
            T = robot.fk(q)
            if name == "puma560":
                target = T
            elif name == "planar2r":
                target = T[:2, 3]
            else:
                target = T[:3, 3]
            if name == "rexarm4":
                p, x = T[:3, 3], T[:3, 0]
                opts = {"phi": math.atan2(x[2], (x[0] * p[0] + x[1] * p[1]) / math.hypot(
                    p[0], p[1]))}
            if first:  # build (and compile) the closed form outside the timing
                optik.solve_all(robot, target, method="analytic", **opts)
                first = False
            t = time.perf_counter()
            closed = [r for r in optik.solve_all(robot, target, method="analytic", **opts)
                      if r.status == "converged"]
            tc += time.perf_counter() - t
            if name == "rexarm4":  # the pitch is not a task of the numerical methods
                num = []
                tn += 0.0
            else:
                t = time.perf_counter()
                num = optik.solve_all(robot, target, method="newton", restarts=restarts,
                                      seed=seed, tol=1e-10)
                tn += time.perf_counter() - t
            nc += len(closed)
            nn += len(num)
            if name == "rexarm4":
                same += all(np.linalg.norm(robot.fk(r.q)[:3, 3] - target) < 1e-9
                            for r in closed)
                continue
            # the numerical set may miss solutions outside the limits (it clamps nothing,
            # but the starts are within the limits); compare the within-limits ones
            a = [r.q for r in closed if r.within_limits]
            b = [r.q for r in num if r.within_limits]
            match = len(a) == len(b) and all(
                min(wrapped_distance(x, y) for y in b) < 1e-6 for x in a)
            same += match
        row = {"poses": n, "closed": nc / n, "numeric": nn / n, "same_sets": same,
               "closed_us": 1e6 * tc / n, "numeric_ms": 1e3 * tn / n}
        out[name] = row
        print(f"{name:14s} {n:5d} {row['closed']:7.2f} {row['numeric']:8.2f} {same:9d} "
              f"{row['closed_us']:12.1f} {row['numeric_ms']:13.1f}"
              + ("   (pitch target: closed form FK-checked only)" if name == "rexarm4" else ""))
    return out


def kernel_loop(robot: optik.Robot, Ts: list[np.ndarray], repeat: int = 20, *,
                empty: bool = False) -> Callable[[], object]:
    """A call that runs optik's compiled closed form alone on the poses ``Ts``: all branches,
    the FK checks, the selection, with the defaults of ``solve_all`` -- its C loop over the
    poses (repeated ``repeat`` times, so that the one ctypes call is amortized), no Python
    per pose. Per pose it takes ``t / (repeat * len(Ts))``. ``empty``: the same call over no
    pose (the ctypes call's own time)."""
    import ctypes

    from optik.solvers.analytic import closed_form

    fn = closed_form(robot).function
    X = np.ascontiguousarray(np.tile(np.array([T.reshape(16) for T in Ts]), (repeat, 1)))
    z = np.zeros(robot.dof)
    par = np.array([0.0, 1e-9, 0.0, 1e-9])  # the defaults of solve_all
    ref = fn.batch(X, z, par, broadcast=(False, True, True))  # (also builds the library)
    ins = [X, z, par]
    outs = [np.empty_like(r) for r in ref]
    vp, ll = ctypes.c_void_p, ctypes.c_longlong
    in_p = (vp * 3)(*[x.ctypes.data for x in ins])
    out_p = (vp * len(outs))(*[o.ctypes.data for o in outs])
    in_s = (ll * 3)(16, 0, 0)
    out_s = (ll * len(outs))(*[int(np.prod(o.shape[1:])) for o in outs])
    iw, w = np.zeros_like(fn._iw), np.zeros_like(fn._w)
    args = (in_p, out_p, in_s, out_s, 0 if empty else len(X), iw.ctypes.data, w.ctypes.data)
    run = fn._batch
    run(*args)
    assert empty or all(np.array_equal(o, r) for o, r in zip(outs, ref, strict=True))
    keep = (ins, outs, iw, w, in_p, out_p, in_s, out_s)  # args holds their addresses only

    def kernel(keep: tuple = keep) -> None:
        run(*args)

    return kernel


def part_eaik(python: str | None, n: int, rounds: int, seed: int) -> dict:
    """UR5, all solutions: optik's closed form vs EAIK (its own venv), the same poses.

    EAIK (``pip install EAIK``, subproblem decomposition, C++) is given optik's own DH table
    (``DhRobot(alpha, a, d)``); its solutions are checked by optik's FK. Times: per chunk of
    10 poses, the best of ``rounds`` rounds, the two alternating round by round.
    """
    import os
    from pathlib import Path

    python = python or os.environ.get("OPTIK_EAIK_PYTHON")
    if not python:
        print("\nEAIK: pass --eaik-python (a Python with EAIK installed, own venv) or set "
              "OPTIK_EAIK_PYTHON: skipped")
        return {}
    try:
        from ur_analytic_ik import ur5 as uaik
    except ImportError:
        uaik = None
    ur5 = optik.robots.load("ur5")
    a, d = ur5.params["a"], ur5.params["d"]
    rng = np.random.default_rng(seed + 23)
    sets = {"ur5": ur5.random_configurations(n, rng=rng)}
    Qs = ur5.random_configurations(max(10, n // 10), rng=rng)
    Qs[:, 4] = 0.0
    sets["ur5 q5 = 0"] = Qs
    out: dict = {}
    with Peer(python, Path(__file__).with_name("_analytic_eaik.py")) as peer:
        ask = peer.ask
        info = ask(setup={"alpha": UR_ALPHA, "a": a, "d": d})
        print(f"\nUR5, all solutions, optik vs EAIK {info['eaik']} (optik's DH table) and "
              f"ur-analytic-ik{'' if uaik else ' (not installed)'}, per pose from Python [us]")
        print(f"{'':12s} {'poses':>5s} {'sol/pose':>11s} {'no sol':>9s} {'worst FK err':>19s} "
              f"{'call':>20s} {'ratio':>5s} {'u-a-ik':>6s} {'ratio':>5s}   "
              f"{'kernel':>6s} {'glue':>5s} {'EAIK batch':>10s}   {'call + every q':>20s}")
        print(f"{'':12s} {'':5s} {'optik':>5s} {'EAIK':>5s} {'optik':>4s} {'EAIK':>4s} "
              f"{'optik':>9s} {'EAIK':>9s} {'optik':>6s} {'EAIK':>6s} {'':6s} {'':5s} {'':6s} "
              f"{'':5s}   {'optik':>6s} {'optik':>5s} {'1 thread':>10s}   "
              f"{'optik':>6s} {'EAIK':>6s} {'u-a-ik':>6s}")
        for name, Q in sets.items():
            Ts = [ur5.fk(q) for q in Q]
            mine = [optik.solve_all(ur5, T, method="analytic") for T in Ts]
            theirs = ask(solve={"poses": [T.tolist() for T in Ts]})["solutions"]
            exact = [[q for q, ls in zip(s["Q"], s["ls"], strict=True) if not ls]
                     for s in theirs]
            row = {"poses": len(Ts),
                   "optik_solutions": float(np.mean([sum(r.success for r in s) for s in mine])),
                   "eaik_solutions": float(np.mean([len(s) for s in exact])),
                   "optik_none": sum(not any(r.success for r in s) for s in mine),
                   "eaik_none": sum(not s for s in exact),
                   "optik_worst_fk": max((fk_error(ur5, r.q, T) for s, T in zip(mine, Ts,
                                          strict=True) for r in s if r.success), default=0.0),
                   "eaik_worst_fk": max((fk_error(ur5, np.array(q), T) for s, T in
                                         zip(exact, Ts, strict=True) for q in s), default=0.0)}
            if uaik is not None:
                row["uaik_none"] = sum(not uaik.inverse_kinematics(T) for T in Ts)
            chunks = range(0, len(Ts), 10)
            kernels = [kernel_loop(ur5, Ts[i0:i0 + 10]) for i0 in chunks]
            once = [kernel_loop(ur5, Ts[i0:i0 + 10], 1) for i0 in chunks]
            empty = kernel_loop(ur5, Ts[:1], 1, empty=True)
            inf = [math.inf] * len(chunks)
            best = {k: list(inf) for k in ("o", "k", "k1", "z", "r", "u", "e", "er")}
            best_eb = math.inf
            solve_all = optik.solve_all
            for _ in range(rounds):
                for c, i0 in enumerate(chunks):  # the calls and the kernel, chunk by chunk
                    t0 = time.perf_counter()
                    for T in Ts[i0:i0 + 10]:
                        solve_all(ur5, T, method="analytic")
                    t1 = time.perf_counter()
                    kernels[c]()
                    t2 = time.perf_counter()
                    for T in Ts[i0:i0 + 10]:  # as a user reads them: every solution's q
                        [r.q for r in solve_all(ur5, T, method="analytic")]
                    t3 = time.perf_counter()
                    if uaik is not None:  # returns the solutions' arrays: call = read
                        for T in Ts[i0:i0 + 10]:
                            uaik.inverse_kinematics(T)
                    t4 = time.perf_counter()
                    once[c]()  # each pose once (the branch predictor has not seen it replayed)
                    t5 = time.perf_counter()
                    empty()
                    t6 = time.perf_counter()
                    for k, v in (("o", t1 - t0), ("k", (t2 - t1) / 20), ("r", t3 - t2),
                                 ("u", t4 - t3), ("k1", t5 - t4), ("z", t6 - t5)):
                        best[k][c] = min(best[k][c], v)
                te = ask(time={"poses": [T.tolist() for T in Ts], "chunk": 10})
                best["e"] = [min(x, y) for x, y in zip(best["e"], te["times"], strict=True)]
                best["er"] = [min(x, y) for x, y in zip(best["er"], te["read"], strict=True)]
                best_eb = min(best_eb, te["batch"])
            us = {k: 1e6 * sum(v) / len(Ts) for k, v in best.items()}
            row["kernel_once_us"] = us["k1"] - us["z"]  # without the ctypes call's own time
            row["glue_once_us"] = us["o"] - row["kernel_once_us"]
            row.update(optik_us=us["o"], eaik_us=us["e"], kernel_us=us["k"],
                       optik_read_us=us["r"], eaik_read_us=us["er"],
                       eaik_batch_us=1e6 * best_eb / len(Ts))
            row["ratio"] = row["optik_us"] / row["eaik_us"]
            row["glue_us"] = row["optik_us"] - row["kernel_us"]
            row["read_ratio"] = row["optik_read_us"] / row["eaik_read_us"]
            if uaik is not None:
                row["uaik_us"] = us["u"]
                row["uaik_ratio"] = row["optik_us"] / us["u"]
            out[name] = row
            u = (f"{row['uaik_us']:6.2f} {row['uaik_ratio']:5.2f}" if uaik is not None
                 else f"{'--':>6s} {'--':>5s}")
            print(f"{name:12s} {len(Ts):5d} {row['optik_solutions']:5.2f} "
                  f"{row['eaik_solutions']:5.2f} {row['optik_none']:4d} {row['eaik_none']:4d} "
                  f"{row['optik_worst_fk']:9.1e} {row['eaik_worst_fk']:9.1e}   "
                  f"{row['optik_us']:6.2f} {row['eaik_us']:6.2f} {row['ratio']:5.2f} {u}   "
                  f"{row['kernel_us']:6.2f} {row['glue_us']:5.2f} {row['eaik_batch_us']:10.2f}   "
                  f"{row['optik_read_us']:6.2f} {row['eaik_read_us']:6.2f} "
                  f"{row.get('uaik_us', math.nan):6.2f}")
            print(f"{'':12s} kernel over each pose once (not replayed; minus the ctypes call's "
                  f"own time) {row['kernel_once_us']:.2f} us, glue {row['glue_once_us']:.2f} us")
        print("(EAIK's answers flagged least-squares are not counted as solutions; ratio: "
              "optik / the peer, the same rounds; kernel: optik's compiled closed form alone, "
              "its C loop over each chunk of 10 poses (20 times, one ctypes call: the branch "
              "predictor sees the poses replayed), and over each pose once (one ctypes call a "
              "chunk, its own time subtracted); glue: the call minus the kernel. The peers "
              "have no call that runs their kernel alone "
              "(EAIK's IK_batched of the whole set on one thread, its C++ loop with its "
              "result objects and a worker pool, is no faster than its single calls; "
              "ur-analytic-ik has no batch): their glue is not separable. "
              "Every figure: chunk by chunk of 10 poses in the same rounds, the best round "
              "per chunk; call + every q: the call and reading each solution's q (EAIK: its "
              "Q; ur-analytic-ik returns the arrays))")
        print(f"load average {os.getloadavg()[0]:.1f} (1 min) on {os.cpu_count()} cores")
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short run (smoke test)")
    ap.add_argument("--n", type=int, default=None, help="poses per UR robot (default 500)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eaik-python", default=None,
                    help="a Python with EAIK installed (default: OPTIK_EAIK_PYTHON)")
    args = ap.parse_args(argv)
    n = args.n or (20 if args.quick else 500)
    print(environment())
    out = {"ur": part1(n, 3 if args.quick else 7, args.seed)}
    out["eaik"] = part_eaik(args.eaik_python, n, 3 if args.quick else 7, args.seed)
    out["textbook"] = part2(1 if args.quick else 8, 40 if args.quick else 200, args.seed)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
