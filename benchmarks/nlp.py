"""NLP IK: optik's ``method="nlp"`` against Drake's ``InverseKinematics`` (SNOPT, IPOPT).

    python3 benchmarks/nlp.py [--n 100] [--seed 0] [--drake-python PATH] [--no-drake]
                              [--configs default,qrqp,ipopt,ipopt-elastic] [--quick]

Protocol of ``/work/shared/PEERS.md``: the Panda chain of example-robot-data, trimmed to
``panda_link0 -> panda_link8`` (the same URDF text for optik, Pinocchio and Drake);
``numpy.random.default_rng(seed)`` draws N configurations within the limits, then N starts (the
same starts for every solver, one start each unless said otherwise); targets by Pinocchio's FK.
Every answer is checked by Pinocchio, not by the solver: joint limits (1e-6 rad slack), and

- ``pose``: the tip pose as an equality, position error < 1e-6 m, rotation error < 1e-5 rad;
- ``box+orient``: the tip position in a 2 cm box around the target's and its orientation
  within 5 deg of the target's (Drake: ``AddPositionConstraint`` + ``AddOrientationConstraint``);
- ``keepout``: the 2 cm box, the tip z axis within 5 deg of the target's, and the origins of
  links 4, 5, 6 outside a sphere placed 0.2 m from the target configuration's link 4 (Drake:
  ``AddAngleBetweenVectorsConstraint`` + ``AddPointToPointDistanceConstraint``);

constraints met to 1e-6 m / 1e-5 rad. Objective ``|q - q0|^2`` everywhere (optik's default
``q_ref`` is the start). Time: ``perf_counter`` around ``optik.solve`` (all of the method:
options, the cached program, the FK check) and around Drake's ``Solve`` only (its program is
built untimed, per target), wall (``perf_counter``) and CPU (``process_time``: on a shared
machine, the fairer of the two, since Drake and optik run one after the other). ``pose x20``:
20 seeded restarts inside ``optik.solve``.

Drake runs in its own Python (``pip install drake`` in a venv) as a subprocess
(``benchmarks/_nlp_drake.py``), so optik's environment needs no drake: give its interpreter
with ``--drake-python`` or ``OPTIK_DRAKE_PYTHON``; without one the Drake rows are skipped.
Ratios: each median time over Drake + SNOPT's in the same run (< 1: faster than Drake).
A second table splits optik's time per target into its phases (``res.info["phases"]``: the
cached program found, the new values, the ``nlpsol`` calls, the re-checks, the result, and
the rest of the call), CPU time of the calling thread, with the Python share (all but the
``nlpsol`` calls) and the ``nlpsol`` calls per target (``res.info["solves"]``); a third
their histogram per row (over all targets and over the solved ones); then the machine's
empty-loop cost (ns per iteration of ``for i in range(1000): pass``, the Python speed the
glue's share depends on) and the load average before and after. Each row of the first table
carries the 1-min load and the empty-loop cost around its own runs (the mean of before and
after them), so that every ratio comes with the machine's state when it was measured.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _benchlib import RACE, environment, erd_dir
from ik_race import LIMIT_SLACK, Reference, trim_urdf

import optik
from optik.constraints import AxisCone, KeepOut, Orientation, PositionBox
from optik.solvers.nlp import PHASES

TOL_POS, TOL_ANG = 1e-6, 1e-5
BOX = 0.01  # half side [m]: a 2 cm box
ANGLE = np.deg2rad(5.0)
KEEPOUT_LINKS = ("panda_link4", "panda_link5", "panda_link6")
# name: options of optik.solve(method="nlp") (besides constraints, q0, restarts)
CONFIGS: dict[str, dict] = {
    "default": {},  # the compiled loop with its sqpmethod + qrqp rescue (optik.solvers.nlp)
    "qrqp": {"plugin": "sqpmethod", "plugin_options": {"qpsol": "qrqp"}},  # the old default
    "qpoases": {"plugin": "sqpmethod", "plugin_options": {"qpsol": "qpoases"}},
    "ipopt": {"plugin": "ipopt"},
    "ipopt-elastic": {"plugin": "ipopt", "elastic": True},
    "sqp": {"plugin": "sqp"},  # the loop alone, no rescue (optik.solvers.nlp_sqp)
    # the loop with sqpmethod's convexification (no augmented Hessian: its steps exactly)
    "sqp-reflect": {"plugin": "sqp", "plugin_options": {"augment": 0}},
}
# Drake's SNOPT defaults. Measured (40 pose targets): tightening "Major feasibility tolerance"
# to 1e-9 left tight success at 10 %, adding "Major optimality tolerance" 1e-9 cut SNOPT's own
# success to 2.5 %: its orientation equality (theta = 0) is degenerate at the solution.
SNOPT_OPTIONS: dict[str, float] = {}
# Drake's IPOPT stops at 3000 iterations by default (seconds per failed pose solve); 200 as
# optik's IPOPT
IPOPT_OPTIONS: dict[str, float] = {"max_iter": 200}
HERE = Path(__file__).resolve().parent


# ------------------------------------------------------------------------------ the problems
def make_cases(ref: Reference, Q: np.ndarray, targets: list[np.ndarray], tip: str, seed: int
               ) -> dict[str, list[dict]]:
    """Per case, per target: the optik constraints, the Drake description, the checker's."""
    rng = np.random.default_rng(seed + 1)
    cases: dict[str, list[dict]] = {"pose": [], "box+orient": [], "keepout": []}
    for q, T in zip(Q, targets, strict=True):
        p, R = T[:3, 3], T[:3, :3]
        cases["pose"].append({"target": T, "optik": [], "drake": [
            {"kind": "position", "frame": tip, "lower": p.tolist(), "upper": p.tolist()},
            {"kind": "orientation", "frame": tip, "R": R.tolist(), "max_angle": 0.0}]})
        box = [{"kind": "position", "frame": tip, "lower": (p - BOX).tolist(),
                "upper": (p + BOX).tolist()}]
        cases["box+orient"].append({"target": None, "optik": [
            PositionBox(p - BOX, p + BOX), Orientation(R, ANGLE)], "drake": [
            *box, {"kind": "orientation", "frame": tip, "R": R.tolist(),
                   "max_angle": float(ANGLE)}]})
        pts = [frame_pose(ref, q, f)[:3, 3] for f in KEEPOUT_LINKS]
        u = rng.normal(size=3)
        c = pts[0] + 0.2 * u / np.linalg.norm(u)
        r = float(min(0.15, 0.8 * min(np.linalg.norm(x - c) for x in pts)))
        cases["keepout"].append({"target": None, "optik": [
            PositionBox(p - BOX, p + BOX), AxisCone([0, 0, 1], R[:, 2], ANGLE),
            KeepOut(c, r, points=[(f, (0.0, 0.0, 0.0)) for f in KEEPOUT_LINKS])], "drake": [
            *box, {"kind": "axis", "frame": tip, "axis": [0.0, 0.0, 1.0],
                   "direction": R[:, 2].tolist(), "max_angle": float(ANGLE)},
            *({"kind": "keepout", "frame": f, "point": [0.0, 0.0, 0.0], "center": c.tolist(),
               "radius": r} for f in KEEPOUT_LINKS)]})
    return cases


def frame_pose(ref: Reference, q: np.ndarray, name: str) -> np.ndarray:
    """(4, 4) pose of frame ``name`` at ``q`` by Pinocchio."""
    import pinocchio as pin

    pin.framesForwardKinematics(ref.model, ref.data, np.asarray(q, dtype=float))
    return ref.data.oMf[ref.model.getFrameId(name)].homogeneous.copy()


def violation(ref: Reference, q: np.ndarray, drake_cons: list[dict]) -> float:
    """Largest violation [m] or [rad] of the constraints at ``q``, by Pinocchio FK.

    Position rows in metres, angles in radians; the joint limits (beyond the 1e-6 rad slack)
    count as their excess.
    """
    import pinocchio as pin

    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (ref.dof,) or not np.isfinite(q).all():
        return np.inf
    v = max(0.0, float(np.max(ref.lower - LIMIT_SLACK - q)),
            float(np.max(q - ref.upper - LIMIT_SLACK)))
    for c in drake_cons:
        T = frame_pose(ref, q, c["frame"])
        if c["kind"] == "position":
            x = T[:3, 3]
            v = max(v, float(np.max(np.asarray(c["lower"]) - x)),
                    float(np.max(x - np.asarray(c["upper"]))))
        elif c["kind"] == "orientation":
            ang = float(np.linalg.norm(pin.log3(T[:3, :3].T @ np.asarray(c["R"]))))
            v = max(v, ang - c["max_angle"])
        elif c["kind"] == "axis":
            a = T[:3, :3] @ np.asarray(c["axis"])
            d = np.asarray(c["direction"])
            cosang = float(a @ d / (np.linalg.norm(a) * np.linalg.norm(d)))
            v = max(v, float(np.arccos(np.clip(cosang, -1.0, 1.0))) - c["max_angle"])
        elif c["kind"] == "keepout":
            x = T[:3, :3] @ np.asarray(c["point"]) + T[:3, 3]
            v = max(v, c["radius"] - float(np.linalg.norm(x - np.asarray(c["center"]))))
    return v


def success(ref: Reference, q: np.ndarray, problem: dict) -> tuple[bool, float]:
    """(success, largest violation) of ``q`` for one problem, by Pinocchio."""
    if problem["target"] is not None:
        pos, rot, within = ref.errors(q, problem["target"])
        return bool(pos < TOL_POS and rot < TOL_ANG and within), max(pos, rot)
    v = violation(ref, q, problem["drake"])
    # positions in m (1e-6) and angles in rad (1e-5): the angle rows get their own tolerance
    return bool(v <= TOL_POS or (v <= TOL_ANG and _angles_only(ref, q, problem))), v


def _angles_only(ref: Reference, q: np.ndarray, problem: dict) -> bool:
    lin = [c for c in problem["drake"] if c["kind"] in ("position", "keepout")]
    return violation(ref, q, lin) <= TOL_POS


# ------------------------------------------------------------------------------ the runners
def run_optik(robot: optik.Robot, ref: Reference, problems: list[dict], starts: np.ndarray,
              opts: dict, restarts: int) -> dict:
    """Success rate, times, iterations and the largest violation of optik's answers."""
    def call(pb: dict, q0: np.ndarray) -> optik.IKResult:
        return optik.solve(robot, pb["target"], method="nlp", q0=q0, constraints=pb["optik"],
                           restarts=restarts, **opts)

    call(problems[0], starts[0])  # untimed warm-up: builds (or loads) the program
    optik.solvers.nlp.wait_compiled()  # the C library compiles in the background: time it
    times, cpu, ok, worst, claimed, iters, solves, goods = [], [], 0, 0.0, 0, [], [], []
    phases: dict[str, list[float]] = {k: [] for k in (*PHASES, "other")}
    for pb, q0 in zip(problems, starts, strict=True):
        c, t, th = time.process_time(), time.perf_counter(), time.thread_time()
        res = call(pb, q0)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        thread = time.thread_time() - th
        good, v = success(ref, res.q, pb)
        ok += good
        goods.append(good)
        claimed += res.success
        iters.append(res.info.get("total_iterations", res.iterations))
        solves.append(res.info.get("solves", 1))
        got = res.info.get("phases", {})
        for k in PHASES:
            phases[k].append(got.get(k, 0.0))
        # the rest of the call (options, the restart loop, the result): the calling
        # thread's CPU time less the phases optik measured (in the same clock)
        phases["other"].append(thread - sum(got.get(k, 0.0) for k in PHASES))
        if res.success:
            worst = max(worst, v)
    return {"success": ok / len(problems), "claimed": claimed / len(problems),
            "median_ms": 1e3 * float(np.median(times)),
            "p90_ms": 1e3 * float(np.percentile(times, 90)),
            "cpu_ms": 1e3 * float(np.median(cpu)),
            "iters": float(np.median(iters)), "worst": worst,
            "solves": float(np.mean(solves)),
            "solves_hist": {int(k): int(v) for k, v in zip(*np.unique(solves, return_counts=True),
                                                           strict=True)},
            "solves_ok": float(np.mean([s for s, g in zip(solves, goods, strict=True) if g]
                                       or [float("nan")])),
            "phases_ms": {k: 1e3 * float(np.mean(v)) for k, v in phases.items()}}


def run_drake(python: str, xml: str, base: str, tip: str, cases: dict[str, list[dict]],
              starts: np.ndarray, fk_check: np.ndarray, ref: Reference) -> dict:
    """Drake's rows, per case and solver (run in ``python``, checked here)."""
    spec = {"urdf": xml, "base": base, "tip": tip, "starts": starts.tolist(),
            "fk_check": fk_check.tolist(), "solvers": ["snopt", "ipopt"],
            "snopt_options": SNOPT_OPTIONS, "ipopt_options": IPOPT_OPTIONS,
            "cases": {k: [pb["drake"] for pb in v] for k, v in cases.items()}}
    with tempfile.TemporaryDirectory() as d:
        src, dst = Path(d) / "in.json", Path(d) / "out.json"
        src.write_text(json.dumps(spec))
        subprocess.run([python, str(HERE / "_nlp_drake.py"), str(src), str(dst)], check=True)
        out = json.loads(dst.read_text())
    for q, T in zip(fk_check, out["fk_check"], strict=True):
        if not np.allclose(ref.fk(q), np.asarray(T), atol=1e-9):
            raise SystemExit("Drake and Pinocchio disagree on FK: not the same chain")
    rows: dict[str, dict] = {}
    for case, per in out["cases"].items():
        for name, r in per.items():
            if r is None:
                continue
            oks, worst = [], 0.0
            for q, pb, cl in zip(r["q"], cases[case], r["claimed"], strict=True):
                good, v = success(ref, np.asarray(q), pb)
                oks.append(good)
                if cl:
                    worst = max(worst, v)
            rows[f"{case}|drake-{name}"] = {
                "success": float(np.mean(oks)), "claimed": float(np.mean(r["claimed"])),
                "median_ms": 1e3 * float(np.median(r["time"])),
                "p90_ms": 1e3 * float(np.percentile(r["time"], 90)),
                "cpu_ms": 1e3 * float(np.median(r["cpu"])), "iters": float("nan"),
                "worst": worst}
    return rows


def drake_python(arg: str | None) -> str | None:
    """The Drake interpreter from ``--drake-python`` or ``OPTIK_DRAKE_PYTHON``, if usable."""
    path = arg or os.environ.get("OPTIK_DRAKE_PYTHON")
    if not path or path == "none":
        return None
    if not Path(path).is_file():
        print(f"drake: {path} not found, Drake rows skipped")
        return None
    probe = subprocess.run([path, "-c", "import pydrake.multibody.inverse_kinematics"],
                           capture_output=True)
    if probe.returncode != 0:
        print(f"drake: {path} cannot import pydrake, Drake rows skipped")
        return None
    return path


# ------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drake-python", default=None, help="Drake's interpreter ('none': skip)")
    ap.add_argument("--no-drake", action="store_true")
    ap.add_argument("--configs", default="default,qrqp,sqp,ipopt,ipopt-elastic")
    ap.add_argument("--cases", default="pose,box+orient,keepout")
    ap.add_argument("--restarts", type=int, default=20, help="restarts of the 'pose x' rows")
    ap.add_argument("--restart-configs", default="default,sqp,ipopt")
    ap.add_argument("--quick", action="store_true", help="5 targets, no Drake, no restarts")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.no_drake, args.restart_configs = 5, True, ""
    print(environment())
    load0 = os.getloadavg()
    rel, base, tip = RACE["panda"]
    xml = trim_urdf(str(erd_dir() / rel), base, tip)
    ref = Reference(xml, tip)
    robot = optik.Robot.from_urdf(xml, base=base, tip=tip)
    rng = np.random.default_rng(args.seed)
    Q = rng.uniform(ref.lower, ref.upper, size=(args.n, ref.dof))
    starts = rng.uniform(ref.lower, ref.upper, size=(args.n, ref.dof))
    targets = [ref.fk(q) for q in Q]
    for q in Q[:3]:
        if not np.allclose(robot.fk(q), ref.fk(q), atol=1e-10):
            raise SystemExit("optik and Pinocchio disagree on FK")
    cases = make_cases(ref, Q, targets, tip, args.seed)
    cases = {k: v for k, v in cases.items() if k in args.cases.split(",")}
    rows: dict[str, dict] = {}
    py = None if args.no_drake else drake_python(args.drake_python)
    if py is not None:
        t = time.perf_counter()
        before = machine()
        drake = run_drake(py, xml, base, tip, cases, starts, Q[:3], ref)
        for r in drake.values():
            r["machine"] = machine(before)
        rows.update(drake)
        print(f"drake: {time.perf_counter() - t:.1f} s wall")
    for case, problems in cases.items():
        for name in args.configs.split(","):
            before = machine()
            rows[f"{case}|{name}"] = run_optik(robot, ref, problems, starts, CONFIGS[name], 0)
            rows[f"{case}|{name}"]["machine"] = machine(before)
    if "pose" in cases:
        for name in filter(None, args.restart_configs.split(",")):
            before = machine()
            rows[f"pose x{args.restarts}|{name}"] = run_optik(
                robot, ref, cases["pose"], starts, CONFIGS[name], args.restarts)
            rows[f"pose x{args.restarts}|{name}"]["machine"] = machine(before)
    print_table(rows, args.n)
    print_phases(rows)
    print_solves(rows)
    print(f"empty Python loop on this machine: {empty_loop_ns():.1f} ns per iteration "
          f"(python3 -m timeit -n 2000 'for i in range(1000): pass', best of 5 / 1000)")
    load1 = os.getloadavg()
    print(f"load average (1, 5, 15 min) before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}; "
          f"after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} (2-core machine: compare "
          f"ratios within one run)")
    return rows


def print_phases(rows: dict[str, dict]) -> None:
    """Per optik row, where the time goes: one column per phase (mean CPU ms per target)."""
    print("\nWhere optik's time goes (mean CPU ms per target, the calling thread): build = the "
          "cached program found, values = new values, start and parameters, solve = the nlpsol "
          "calls (CasADi: sqpmethod + QP + the compiled functions), recheck = FK / coal checks "
          "of each answer, package = the result, other = options and the restart loop; "
          "python = all but solve, as a share of the total; solves = nlpsol calls per target")
    cols = (*PHASES, "other")
    print(f"{'case':12s} {'solver':14s} " + " ".join(f"{c:>8s}" for c in cols)
          + f" {'total':>8s} {'python':>7s} {'solves':>7s}")
    for key, r in rows.items():
        ph = r.get("phases_ms")
        if not ph:
            continue
        case, name = key.split("|")
        total = sum(ph.values())
        py = (total - ph["solve"]) / total if total > 0 else float("nan")
        print(f"{case:12s} {name:14s} " + " ".join(f"{ph[c]:8.3f}" for c in cols)
              + f" {total:8.3f} {100 * py:6.1f}% {r['solves']:7.2f}")


def print_solves(rows: dict[str, dict]) -> None:
    """Per optik row, the ``nlpsol`` calls per target: their histogram, the mean over all
    targets and over those solved (``res.info["solves"]``)."""
    print("\nnlpsol calls per target (res.info['solves']): {calls: targets}, mean over all, "
          "mean over the solved ones")
    for key, r in rows.items():
        if "solves_hist" not in r:
            continue
        case, name = key.split("|")
        print(f"{case:12s} {name:14s} {r['solves_hist']}  all {r['solves']:.2f}  solved "
              f"{r['solves_ok']:.2f}")


def machine(before: tuple[float, float] | None = None) -> tuple[float, float]:
    """(1-min load average, empty-loop ns) now, or the mean of ``before`` and now: the
    machine's state around one row's runs, printed with its ratio."""
    now = (os.getloadavg()[0], empty_loop_ns(repeat=3))
    if before is None:
        return now
    return (0.5 * (before[0] + now[0]), 0.5 * (before[1] + now[1]))


def empty_loop_ns(repeat: int = 5) -> float:
    """The CPython cost of one empty loop iteration [ns] (the machine's Python speed)."""
    import timeit

    best = min(timeit.repeat("for i in range(1000): pass", number=2000, repeat=repeat))
    return best / 2000 / 1000 * 1e9


def print_table(rows: dict[str, dict], n: int) -> None:
    print(f"\nPanda, {n} targets, tight (1e-6 m, 1e-5 rad), Pinocchio-checked; ratios = median "
          f"over Drake+SNOPT's of the same case (pose x: over the one-start pose row), of the "
          f"wall time and of the CPU time (process_time; insensitive to other load)")
    print(f"{'case':12s} {'solver':14s} {'success':>8s} {'claimed':>8s} {'median ms':>10s} "
          f"{'p90 ms':>8s} {'cpu ms':>7s} {'iters':>6s} {'ratio':>6s} {'cpu ratio':>9s} "
          f"{'worst viol.':>11s} {'load':>5s} {'loop ns':>7s}")
    for key, r in rows.items():
        case, name = key.split("|")
        base = rows.get(f"{case.split(' x')[0]}|drake-snopt")
        ratio = r["median_ms"] / base["median_ms"] if base else float("nan")
        cratio = r["cpu_ms"] / base["cpu_ms"] if base else float("nan")
        m = r.get("machine", (float("nan"), float("nan")))
        print(f"{case:12s} {name:14s} {100 * r['success']:7.1f}% {100 * r['claimed']:7.1f}% "
              f"{r['median_ms']:10.3f} {r['p90_ms']:8.3f} {r['cpu_ms']:7.3f} {r['iters']:6.0f} "
              f"{ratio:6.2f} {cratio:9.2f} {r['worst']:11.1e} {m[0]:5.1f} {m[1]:7.1f}")
    print("claimed: the solver's own verdict; worst viol.: the largest violation (Pinocchio) "
          "among the answers the solver claimed; load, loop ns: the 1-min load average and "
          "the empty-loop cost (ns per iteration, the machine's Python speed) around the "
          "row's runs (the mean of before and after)")


if __name__ == "__main__":
    main()
