"""Differential IK on Panda: µs per control step per QP backend, against Pink, in one run.

    python3 benchmarks/diffik.py [--quick] [--poses N] [--backends daqp,quadprog,...]

Part 1, one control step: a frame task on the flange (pose, gain 1) plus a posture task of
weight 1e-3, position limits (gain 0.5) and velocity limits, ``dt = 10 ms``. optik times
``ik.step(q, dt)`` (one compiled call for the tasks, the limit box, one QP); Pink
(``pin-pink``) times ``configuration.update(q)`` + ``solve_ik(...)`` with its
``ConfigurationLimit`` and ``VelocityLimit`` on the same URDF model of the Panda from
example-robot-data. The same 64 seeded configurations within the limits and targets are
cycled through three times: with a fixed target, with a new target every step (the task's
setter included), and with a new target, posture reference and frame weights every step
(``frame.target``, ``posture.q_ref``, ``frame.weights``; Pink: ``set_target`` of both tasks,
``set_position_cost`` / ``set_orientation_cost`` with the squared weights); optik and Pink are
timed in turn, round-robin, so that both see the same load of the machine. The tables give
the median µs per step and the ratio to Pink with DAQP.

Part 0, the same QP as PlaCo (``placo``, C++ with eiquadprog; it pins its own Pinocchio, so
it runs in its own venv: ``--placo-python`` or ``OPTIK_PLACO_PYTHON`` names its Python):
the chain-trimmed Panda URDF loaded by both, a frame task (weights 1, 1) and a posture task
(optik weight 1e-3, PlaCo 1e-6: optik squares its weights) towards a fixed reference, hard
position limits (gain 1) and velocity limits, PlaCo's 1e-8 regularisation as optik's
``damping``, the geometric Jacobian, and PlaCo's per-step task gain as optik's ``gain =
1 / dt``. The joint velocities of both are compared on 200 seeded states before any timing
(they must agree to 1e-6), then ``ik.step(q, dt)`` and PlaCo's step (joint positions set,
``update_kinematics()``, ``solve(False)``) are timed in turn, round-robin, with a fixed target
and with a new target each step (its setter included, as a control loop runs it: optik's
``frame.target = T``, PlaCo's ``T_world_frame = T``); the table gives the medians and
optik / PlaCo, in wall time and in each side's thread CPU time (which the other processes of
a loaded machine do not inflate; the load average is printed). Then the steps per second of
``ik.step_batch`` for N = 1, 100 and 10,000 on 1 and 2 threads, wall and per CPU second
(each row first checked equal to a single step, and 1 worker equal to 2), and of
``ik.track_batch`` (2,000 runs of 50 steps).

Part 2, IK to convergence: ``optik.solve(robot, T, method="qp", backend=b, restarts=20)`` on
N seeded reachable Panda poses (the FK of random configurations within the limits), tight
tolerances 1e-6 m / 1e-5 rad; every success is re-checked with ``robot.fk`` here and within
the limits. Columns: success %, the median and 99th-percentile time per pose [ms].
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _benchlib import RACE, Peer, environment, erd_dir, per_call

import optik
from optik.qp import available_backends
from optik.solvers.qp import ACCURATE_OPTIONS

DT = 0.01
#: Pink steps that raised NoSolutionFound, per backend (reported, not timed apart).
PINK_FAILURES: dict[str, int] = {}
POSTURE = 1e-3
#: Frame weights alternated by the third scenario (every row kept: same structure).
WEIGHTS = (np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5]), np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0]))
#: The scenarios of part 1: what changes at every step.
SCENARIOS = {"fixed": "fixed target", "retarget": "new target every step",
             "all": "new target, posture reference and weights every step"}


def optik_steps(backends: list[str], qs: np.ndarray, targets: list, mode: str
                ) -> dict[str, Callable[[], None]]:
    """One closure per backend: a control step at the next configuration (and target)."""
    robot = optik.robots.load("panda")
    out = {}
    for b in backends:
        frame = optik.FrameTask(targets[0])
        posture = optik.PostureTask(qs[0], weight=POSTURE)
        try:
            ik = optik.DiffIK(robot, [frame, posture], backend=b)
        except optik.OptikError as exc:
            print(f"  optik {b}: {exc}")
            continue
        k = [0]

        def one(ik=ik, frame=frame, posture=posture, k=k) -> None:
            i = k[0] = (k[0] + 1) % len(qs)
            if mode != "fixed":
                frame.target = targets[i]
            if mode == "all":
                posture.q_ref = qs[i - 1]
                frame.weights = WEIGHTS[i % 2]
            ik.step(qs[i], DT)

        out[b] = one
    return out


def pink_steps(backends: list[str], seed: int, mode: str
               ) -> dict[str, Callable[[], None]] | None:
    """The same with Pink: ``configuration.update(q)`` + ``solve_ik`` (+ ``set_target``)."""
    try:
        import pinocchio as pin
        import qpsolvers
        from pink import Configuration, solve_ik
        from pink.exceptions import NoSolutionFound
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask, PostureTask
    except ImportError:
        print("  Pink not installed: pip install pin-pink (the 'bench' extra)")
        return None
    try:
        urdf = erd_dir() / "panda_description/urdf/panda.urdf"
    except SystemExit as exc:
        print(f"  Pink skipped: {exc}")
        return None
    model = pin.buildModelFromUrdf(str(urdf))
    # the 7 arm joints only (the fingers locked), as optik's Panda
    lock = [model.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")
            if model.existJointName(n)]
    model = pin.buildReducedModel(model, lock, pin.neutral(model))
    data = model.createData()
    rng = np.random.default_rng(seed)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    qs = rng.uniform(lo, hi, size=(64, model.nq))
    tg = rng.uniform(lo, hi, size=(64, model.nq))
    frame_name = "panda_link8" if model.existFrame("panda_link8") else model.frames[-1].name
    targets = []
    for q in tg:
        pin.framesForwardKinematics(model, data, q)
        targets.append(data.oMf[model.getFrameId(frame_name)].copy())
    out = {}
    failures: dict[str, int] = PINK_FAILURES
    for b in backends:
        if b not in qpsolvers.available_solvers:
            continue
        config = Configuration(model, data, qs[0])
        ft = FrameTask(frame_name, position_cost=1.0, orientation_cost=1.0)
        ft.set_target(targets[0])
        pt = PostureTask(cost=POSTURE)
        pt.set_target(qs[0])
        limits = [ConfigurationLimit(model), VelocityLimit(model)]
        k = [0]

        def one(b=b, config=config, ft=ft, pt=pt, limits=limits, k=k) -> None:
            i = k[0] = (k[0] + 1) % len(qs)
            config.update(qs[i])
            if mode != "fixed":
                ft.set_target(targets[i])
            if mode == "all":
                pt.set_target(qs[i - 1])
                w2 = WEIGHTS[i % 2] ** 2
                ft.set_position_cost(w2[:3])
                ft.set_orientation_cost(w2[3:])
            try:
                solve_ik(config, [ft, pt], DT, solver=b, limits=limits, safety_break=False)
            except NoSolutionFound:
                failures[b] = failures.get(b, 0) + 1

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                one()
            out[b] = one
        except Exception as exc:
            print(f"  Pink {b}: {type(exc).__name__}: {exc}")
    return out


def batch_rates(sizes: tuple[int, ...], min_time: float) -> dict[str, dict[str, float]]:
    """Steps per second of ``ik.step_batch`` (Panda, frame + posture, default limits, a new
    target per row) for each N, on 1 and 2 threads, wall and per CPU second (the process's
    CPU time over every thread: what the rows cost, whatever else runs on the machine);
    rows checked against single steps, the same for any worker count."""
    robot = optik.robots.load("panda")
    rng = np.random.default_rng(5)
    nmax = max(sizes)
    Q = robot.random_configurations(nmax, rng=rng)
    T = robot.fk_batch(np.clip(Q + rng.normal(0.0, 0.05, Q.shape), robot.lower, robot.upper))
    ik = optik.DiffIK(robot, [optik.FrameTask(T[0], gain=1.0 / DT),
                              optik.PostureTask(robot.q("middle"), weight=POSTURE)])
    V = ik.step_batch(Q[:64], DT, targets=T[:64], workers=2)
    for i in range(64):
        ik.tasks[0].target = T[i]
        if not np.array_equal(V[i], ik.step(Q[i], DT)):
            raise SystemExit(f"step_batch row {i} differs from step")
    if not np.array_equal(ik.step_batch(Q[:999], DT, targets=T[:999], workers=1),
                          ik.step_batch(Q[:999], DT, targets=T[:999], workers=2)):
        raise SystemExit("step_batch differs between 1 and 2 workers")
    out = {}
    for n in sizes:
        for w in (1, 2):
            def run(n=n, w=w) -> None:
                ik.step_batch(Q[:n], DT, targets=T[:n], workers=w)

            walls, cpus = [], []
            for _ in range(3):
                k = max(1, int(min_time * 2e5 / n))
                t, c = time.perf_counter(), time.process_time()
                for _ in range(k):
                    run()
                walls.append((time.perf_counter() - t) / k)
                cpus.append((time.process_time() - c) / k)
            out[f"N={n}, {w} thread{'s' if w > 1 else ''}"] = {
                "wall": n / float(np.median(walls)), "cpu": n / float(np.median(cpus))}
    return out


def track_rate(n: int, steps: int) -> dict[str, float]:
    """Steps per second of ``ik.track_batch`` (n runs of ``steps`` steps, 1 and 2 threads)."""
    robot = optik.robots.load("panda")
    rng = np.random.default_rng(6)
    Q0 = robot.random_configurations(n, rng=rng)
    Qg = np.clip(Q0 + rng.normal(0.0, 0.2, Q0.shape), robot.lower, robot.upper)
    targets = np.stack([robot.fk_batch(Q0 + s * (Qg - Q0))
                        for s in np.linspace(0.0, 1.0, steps + 1)])
    ik = optik.DiffIK(robot, [optik.FrameTask(targets[0, 0], gain=1.0 / DT),
                              optik.PostureTask(robot.q("middle"), weight=POSTURE)])
    out = {}
    for w in (1, 2):
        t = time.perf_counter()
        ik.track_batch(Q0, targets, DT, workers=w)
        out[f"{w} thread{'s' if w > 1 else ''}"] = n * steps / (time.perf_counter() - t)
    return out


def _placo_python(arg: str | None) -> str | None:
    """The Python to run PlaCo with: the option, ``OPTIK_PLACO_PYTHON``, or this one."""
    py = arg or os.environ.get("OPTIK_PLACO_PYTHON")
    if py:
        return py
    try:
        import placo  # noqa: F401
    except ImportError:
        return None
    return sys.executable


def placo_same_qp(python: str | None, rounds: int, min_time: float) -> dict | None:
    """Part 0: optik and PlaCo on the same QP, checked equal, timed round-robin."""
    from optik.limits import JointPositionLimit, JointVelocityLimit

    if python is None:
        print("  PlaCo not found: pip install placo in its own venv and pass --placo-python "
              "(or set OPTIK_PLACO_PYTHON)")
        return None
    from ik_race import trim_urdf

    rel, base, tip = RACE["panda"]
    folder = tempfile.mkdtemp(prefix="optik-placo-")
    urdf = os.path.join(folder, "robot.urdf")
    with open(urdf, "w") as f:
        f.write(trim_urdf(str(erd_dir() / rel), base, tip))
    robot = optik.Robot.from_urdf(urdf, base=base, tip=tip)
    rng = np.random.default_rng(23)
    qs = robot.random_configurations(200, rng=rng)
    # targets a few mrad away (a tracking step): most velocities strictly inside their limits,
    # so that the comparison sees the whole QP, not only the velocity box
    near = np.clip(qs + rng.normal(0.0, 0.004, qs.shape), robot.lower, robot.upper)
    targets = robot.fk_batch(near)
    # the middle of the limits: |q_ref - q| < pi for every state (optik's posture error wraps
    # revolute angles into [-pi, pi], PlaCo's does not: a reference further away is another QP)
    q_ref = robot.q("middle")
    with Peer(python, Path(__file__).with_name("_diffik_placo.py")) as peer:
        ask = peer.ask
        info = ask(setup={"urdf": urdf, "frame": tip, "joints": robot.joint_names, "dt": DT,
                          "posture": POSTURE ** 2, "q_ref": q_ref.tolist()})
        frame = optik.FrameTask(targets[0], gain=1.0 / DT)
        posture = optik.PostureTask(q_ref, weight=POSTURE, gain=1.0 / DT)
        ik = optik.DiffIK(robot, [frame, posture], damping=1e-8, jacobian="geometric",
                          limits=[JointPositionLimit(gain=1.0), JointVelocityLimit()])
        theirs = np.array(ask(velocities={"qs": qs.tolist(),
                                          "targets": targets.tolist()})["v"])
        ours = []
        for q, T in zip(qs, targets, strict=True):
            frame.target = T
            ours.append(ik.step(q, DT))
        gap = float(np.abs(np.array(ours) - theirs).max())
        vmax = robot.velocity_limits
        inside = float(np.mean(np.abs(np.array(ours)) < vmax - 1e-9))
        c_step = ik._cstep is not None and ik._cstep[2] is not None
        print(f"  PlaCo {info['placo']}: the same QP on {len(qs)} states ({100 * inside:.0f} % of "
              f"the velocities inside their limits), joint velocities agree to {gap:.2g} "
              f"rad/s; optik's step in C: {c_step}")
        if gap > 1e-6:
            raise SystemExit(f"optik and PlaCo pose different QPs (velocities differ by {gap})")
        out: dict = {"agreement": gap, "c_step": c_step, "placo": info["placo"]}
        Q, Ts = qs[:64], targets[:64]
        load0 = os.getloadavg()[0]
        for mode in ("fixed", "retarget"):
            runs: dict[str, list[float]] = {"optik": [], "placo": [], "optik_cpu": [],
                                            "placo_cpu": []}
            k = [0]

            def one(mode=mode, k=k) -> None:
                i = k[0] = (k[0] + 1) % len(Q)
                if mode == "retarget":
                    frame.target = Ts[i]
                ik.step(Q[i], DT)

            frame.target = Ts[0]
            for _ in range(rounds):
                wall, cpu = wall_and_cpu(one, len(Q), min_time)
                runs["optik"].append(wall)
                runs["optik_cpu"].append(cpu)
                theirs = ask(time={"qs": Q.tolist(), "targets": Ts.tolist(), "mode": mode,
                                   "min_time": min_time})
                runs["placo"].append(theirs["us"])
                runs["placo_cpu"].append(theirs["cpu_us"])
            med = {key: float(np.median(v)) for key, v in runs.items()}
            out[mode] = {"optik_us": med["optik"], "placo_us": med["placo"],
                         "ratio": med["optik"] / med["placo"], "optik_cpu_us": med["optik_cpu"],
                         "placo_cpu_us": med["placo_cpu"],
                         "cpu_ratio": med["optik_cpu"] / med["placo_cpu"]}
        out["load"] = (load0, os.getloadavg()[0])
        out["glue"] = glue(ik, frame, Q, Ts, 51 if rounds > 3 else 11)
        print(f"{'scenario':<24} {'optik us':>9} {'PlaCo us':>9} {'optik/PlaCo':>12} "
              f"{'CPU us optik':>13} {'PlaCo':>7} {'CPU ratio':>10}")
        for mode in ("fixed", "retarget"):
            r = out[mode]
            print(f"{SCENARIOS[mode]:<24} {r['optik_us']:>9.2f} {r['placo_us']:>9.2f} "
                  f"{r['ratio']:>12.2f} {r['optik_cpu_us']:>13.2f} {r['placo_cpu_us']:>7.2f} "
                  f"{r['cpu_ratio']:>10.2f}")
        print(f"  (both sides: medians over runs of {len(Q)} steps; wall, and this thread's CPU "
              f"time, which the other processes of a loaded machine do not inflate; load "
              f"{out['load'][0]:.2f} -> {out['load'][1]:.2f})")
        g = out["glue"]
        if g:
            print(f"  glue of ik.step (a call's time less its compiled kernel's, measured in the "
                  f"same calls; best of {g['rounds']} interleaved runs of {g['chunk']} steps): "
                  f"fixed target {g['fixed']['best']:.2f} us (median {g['fixed']['median']:.2f}), "
                  f"new target, the setter included {g['retarget']['best']:.2f} us (median "
                  f"{g['retarget']['median']:.2f}; the target setter alone "
                  f"{g['setter']['best']:.2f} us); load {g['load'][0]:.2f} -> {g['load'][1]:.2f}")
        return out


def glue(ik: optik.DiffIK, frame: optik.FrameTask, Q: np.ndarray, Ts: np.ndarray,
         rounds: int, chunk: int = 16) -> dict | None:
    """The glue of ``ik.step``: its time per call less the time its compiled kernel
    (``cs_solve``: the tasks, the box, the QP, the clip) took in the same calls, by the C step's
    own clock (:func:`optik.solvers.differential.cstep.kernel_clock`); the fixed-target and
    new-target scenarios and the target setter alone timed in turn on runs of ``chunk``
    states (short runs: on a shared machine, most are not interrupted), ``rounds`` times over
    every run; the best and the median run (the new-target steps with their setter: what a
    control loop pays a tick). None where the step does not run in C."""
    from optik.solvers.differential import cstep

    clock = cstep.kernel_clock(ik)
    if clock is None:
        return None
    qs, ts = list(Q), list(Ts)
    parts = [(qs[i:i + chunk], ts[i:i + chunk]) for i in range(0, len(qs), chunk)]

    def fixed(qp: list, _: list) -> None:
        for q in qp:
            ik.step(q, DT)

    def retarget(qp: list, tp: list) -> None:
        for q, T in zip(qp, tp, strict=True):
            frame.target = T
            ik.step(q, DT)

    def setter(_: list, tp: list) -> None:
        for T in tp:
            frame.target = T

    runs: dict[str, list[float]] = {"fixed": [], "retarget": [], "setter": []}
    load0 = os.getloadavg()[0]
    for _ in range(rounds):
        for qp, tp in parts:
            for name, fn in (("setter", setter), ("retarget", retarget), ("fixed", fixed)):
                if name == "fixed":
                    frame.target = Ts[0]
                clock(True)
                t = time.perf_counter()
                fn(qp, tp)
                wall = time.perf_counter() - t
                kernel, calls = clock(False)
                if name != "setter" and calls != len(qp):
                    return None  # (a step went the Python way: no glue to measure)
                runs[name].append((wall - kernel) / len(qp) * 1e6)
    out: dict = {name: {"best": float(min(v)), "median": float(np.median(v))}
                 for name, v in runs.items()}
    return out | {"rounds": rounds * len(parts), "chunk": chunk,
                  "load": (load0, os.getloadavg()[0])}


def wall_and_cpu(fn: Callable[[], None], calls: int, min_time: float) -> tuple[float, float]:
    """µs per call of ``fn``: the medians over runs of ``calls`` calls for ``min_time`` [s]
    (at least 3 runs), wall and thread CPU -- as PlaCo's worker times its steps."""
    runs, cpu = [], []
    t_end = time.perf_counter() + min_time
    while time.perf_counter() < t_end or len(runs) < 3:
        t, c = time.perf_counter(), time.thread_time()
        for _ in range(calls):
            fn()
        runs.append((time.perf_counter() - t) / calls * 1e6)
        cpu.append((time.thread_time() - c) / calls * 1e6)
    return float(np.median(runs)), float(np.median(cpu))


def interleaved(fns: dict[str, Callable[[], None]], rounds: int) -> dict[str, float]:
    """Median µs per call, the closures timed in turn (round-robin: the same machine load)."""
    runs: dict[str, list[float]] = {k: [] for k in fns}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(rounds):
            for k, f in fns.items():
                runs[k].append(per_call(f, repeat=1, min_time=0.05) * 1e6)
    return {k: float(np.median(v)) for k, v in runs.items()}


def convergence(backends: list[str], n: int, restarts: int) -> dict[str, dict]:
    robot = optik.robots.load("panda")
    qs = robot.random_configurations(n, rng=2024)
    out = {}
    for b in backends:
        ok = 0
        times = []
        for i, qg in enumerate(qs):
            T = robot.fk(qg)
            t = time.perf_counter()
            res = optik.solve(robot, T, method="qp", backend=b, restarts=restarts, seed=i,
                              tol=1e-6, tol_angle=1e-5)
            times.append(time.perf_counter() - t)
            Tq = robot.fk(res.q)
            hit = (np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6
                   and optik.spatial.angle_between(Tq[:3, :3], T[:3, :3]) <= 1e-5
                   and robot.within_limits(res.q))
            if res.success and not hit:
                raise AssertionError(f"{b}: success claimed but the FK check fails at pose {i}")
            ok += hit
        ts = np.array(times) * 1e3
        out[b] = {"success": ok / n, "median_ms": float(np.median(ts)),
                  "p99_ms": float(np.percentile(ts, 99)), "options": ACCURATE_OPTIONS.get(b)}
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer poses (50)")
    p.add_argument("--poses", type=int, default=None, help="poses of part 2 (default 1000)")
    p.add_argument("--backends", default=None, help="comma-separated (default: installed)")
    p.add_argument("--restarts", type=int, default=20)
    p.add_argument("--placo-python", default=None,
                   help="a Python with placo installed (default: OPTIK_PLACO_PYTHON, or this "
                        "one if it has placo)")
    p.add_argument("--placo-only", action="store_true", help="part 0 only")
    p.add_argument("--batch", action="store_true",
                   help="with --placo-only: the batched steps too")
    args = p.parse_args(argv)
    backends = args.backends.split(",") if args.backends else available_backends()
    n = args.poses or (50 if args.quick else 1000)
    print(environment())
    print("\nPart 0: the same QP as PlaCo (frame + posture, hard position limits and velocity "
          "limits), median us per step, timed in turn")
    same = placo_same_qp(_placo_python(args.placo_python), 3 if args.quick else 7,
                         0.05 if args.quick else 0.2)
    if args.placo_only and not args.batch:
        return {"placo": same}
    print("\nstep_batch: Panda steps per second (frame + posture, default limits, a new target "
          "per row; rows equal to single steps)")
    load0 = os.getloadavg()[0]
    rates = batch_rates((1, 100, 10_000) if not args.quick else (1, 100, 1000),
                        0.05 if args.quick else 0.3)
    print(f"  {'':<22} {'wall steps/s':>13} {'per CPU second':>15}")
    for k, v in rates.items():
        print(f"  {k:<22} {v['wall']:>13,.0f} {v['cpu']:>15,.0f}")
    tr = track_rate(200 if args.quick else 2000, 20 if args.quick else 50)
    print("  track_batch (" + ", ".join(f"{k}: {v:,.0f}" for k, v in tr.items())
          + f" steps/s); load {load0:.2f} -> {os.getloadavg()[0]:.2f}")
    if args.placo_only:
        return {"placo": same, "batch": rates, "track_batch": tr}
    robot = optik.robots.load("panda")
    qs = robot.random_configurations(64, rng=7)
    targets = [robot.fk(q) for q in robot.random_configurations(64, rng=8)]
    print("\nPart 1: one control step (frame + posture 1e-3, position + velocity limits), "
          "median us, optik and Pink timed in turn")
    part1 = {}
    for mode, title in SCENARIOS.items():
        fns = {("optik", b): f for b, f in optik_steps(backends, qs, targets, mode).items()}
        fns.update({("pink", b): f for b, f in (pink_steps(backends, 7, mode)
                                                or {}).items()})
        t = interleaved(fns, 3 if args.quick else 7)  # type: ignore[arg-type]
        ours = {b: t[("optik", b)] for b in backends if ("optik", b) in t}
        pink = {b: t[("pink", b)] for b in backends if ("pink", b) in t}
        ref = pink.get("daqp")
        print(f"\n{title}")
        print(f"{'backend':<10} {'optik us':>10} {'Pink us':>10} {'optik/Pink(daqp)':>17}")
        print("-" * 50)
        for b in backends:
            o, pk = ours.get(b), pink.get(b)
            ratio = f"{o / ref:.3f}" if (o and ref) else "-"
            print(f"{b:<10} {o if o else float('nan'):>10.1f} "
                  f"{pk if pk else float('nan'):>10.1f} {ratio:>17}")
        if ours and ref:
            best = min(ours, key=ours.get)  # type: ignore[arg-type]
            print(f"fastest optik backend {best}: {ours[best]:.1f} us = "
                  f"{ours[best] / ref:.3f} x Pink with DAQP ({ref:.1f} us)")
        part1[mode] = {"optik_us": ours, "pink_us": pink}
    print(f"\nPart 2: method='qp', {args.restarts} restarts, {n} reachable Panda poses, "
          "1e-6 m / 1e-5 rad (FK-checked)")
    conv = convergence(backends, n, args.restarts)
    print(f"{'backend':<10} {'success %':>10} {'median ms':>10} {'p99 ms':>10}")
    print("-" * 44)
    for b, r in conv.items():
        print(f"{b:<10} {100 * r['success']:>10.2f} {r['median_ms']:>10.2f} "
              f"{r['p99_ms']:>10.2f}")
    return {"placo": same, "batch": rates, "track_batch": tr, "steps": part1,
            "convergence": conv}


if __name__ == "__main__":
    main()
