"""Collision avoidance in the per-step QP: optik's ``CollisionLimit`` against Pink and mink.

    python3 benchmarks/diffik_collision.py [--peers-python PATH] [--no-peers] [--repeat 5]
                                           [--json out.json] [--quick]

The scenario (one for everyone): the Panda of example-robot-data's ``panda_collision.urdf``
(cylinders and spheres) with ``panda.srdf``, ``panda_link0`` -> ``panda_hand_tcp``, the
fingers held closed, at a 10 ms control period, its tool's target moved (orientation held)
through waypoints: down through a board, past a ball, then in toward the robot's own base
column (a self-collision approach) and back -- a path that passes through an obstacle and
close to the robot itself. The floor is a half-space that links 0 and 1 stand on.

The same QP for everyone (the per-step gains map as in ``/work/shared/PEERS.md``: optik's
task gain ``K = g / dt``, Pink's and mink's the fraction ``g`` per step; optik's and the
peers' costs are both squared): a frame task (position and orientation weight 1,
``g = 0.5``), a posture task toward the start (1e-3), position limits (gain 0.5), the URDF's
velocity limits, Tikhonov 1e-12, DAQP; collision rows for every checked pair (the SRDF's and
adjacency's allowed pairs skipped, the same geometry pairs for everyone) with margin 1 cm,
influence 5 cm and the per-step barrier gain 0.5:

- optik: ``optik.CollisionLimit(scene, margin=0.01, influence=0.05, gain=0.5)``
  (``d_dot dt >= -0.5 (d - margin)`` from the exact distances and their gradients: the
  Panda's links are their capsules, so every pair here -- the board's too, by the exact
  capsule-box distance -- takes the compiled capsule rows, and every step is solved in C;
  a compiled capsule screen decides which pairs are near);
- mink 1.3: ``CollisionAvoidanceLimit(model, pairs, gain=0.5,
  minimum_distance_from_collisions=0.01, collision_detection_distance=0.05)`` on the same
  URDF loaded by MuJoCo (the same rows: ``d_dot dt >= -gain (d - d_min)``);
- Pink 4: ``SelfCollisionBarrier(n_pairs, gain=0.5 / dt, d_min=0.01)`` over every pair of a
  Pinocchio ``GeometryModel`` holding the self pairs and the link/obstacle pairs (Pink has
  no influence distance: every pair is a row at every step).

Each runs its own closed loop from the same start through the same targets; a step's time is
the peer's whole step (``configuration.update`` + ``solve_ik`` for the peers, ``ik.step``
for optik). Every trajectory is then checked here with coal (``robot.distances``: every
checked pair, the geometry as given): its minimum distance along the run (the goal: never
below ``margin - 1 mm``). Reported: the median and the mean step time over the steps where
some pair is within the influence distance ("active", by the exact distance at that step's
configuration; both also for the active steps with the board within it and for the other
active steps, against the peer's steps of the same class) and the median over the others
("free"); the tracking error (tool position against the
target) over the free steps; and, for optik, the free steps replayed through a DiffIK
without the collision limit (today's step) and with it, interleaved, ``--repeat`` times
(the cost of a limit that has no active pair: the compiled step screens every pair in C
and, none being near, runs the step without the limit; the active steps are solved in C
too, their rows in the QP). Last, the steps per second of ``ik.step_batch`` on the run's
states (N = 100 and 1,000 rows, 1 and 2 workers) without the limit and with it, and how many
rows the C loop solved (a row with a pair near that needs coal runs the DiffIK's own step).

The peers run in their own Python (``pip install pin-pink mink`` in a venv; they pin their
own Pinocchio and MuJoCo) as a subprocess (``benchmarks/_diffik_peers.py``): give it with
``--peers-python`` or ``OPTIK_PEERS_PYTHON`` (default ``/work/venvs/pinkmink/bin/python``
when it exists). The machine may be shared: the load average is printed before and after;
quote ratios from one run.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _benchlib import environment
from collision import TIP, files, load_robot

import optik
from optik.geometry import Box, Plane, Sphere
from optik.limits import CollisionLimit, JointPositionLimit, JointVelocityLimit

HERE = Path(__file__).resolve().parent
DEFAULT_PEERS = "/work/venvs/pinkmink/bin/python"
DT = 0.01
MARGIN, INFLUENCE, GAIN = 0.01, 0.05, 0.5
FRAME_GAIN, POSTURE, LIMIT_GAIN = 0.5, 1e-3, 0.5
Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


def make_scene() -> optik.Scene:
    """The floor, a board the path passes through, a ball beside it."""
    return optik.Scene([
        Plane(offset=0.0, allow=["panda_link0", "panda_link1"], name="floor"),
        Box([0.3, 0.3, 0.03], [0.45, 0.0, 0.30], name="board"),
        Sphere(0.06, center=[0.35, -0.25, 0.45], name="ball"),
    ])


#: The tool's waypoints [m]: the start, below the board, past the ball, near the base, back.
WAYPOINTS = [[0.45, 0.0, 0.15], [0.40, -0.30, 0.40], [0.12, -0.12, 0.35]]


def targets(robot: optik.Robot, per_segment: int) -> np.ndarray:
    """(N, 4, 4) tool targets: smooth (cosine) segments between the waypoints."""
    T0 = robot.fk(Q0)
    W = np.array([T0[:3, 3], *WAYPOINTS, T0[:3, 3]])
    out = []
    for i in range(len(W) - 1):
        for k in range(per_segment):
            s = 0.5 - 0.5 * np.cos(np.pi * (k + 1) / per_segment)
            T = T0.copy()
            T[:3, 3] = (1 - s) * W[i] + s * W[i + 1]
            out.append(T)
    return np.array(out)


def peer_urdf() -> str:
    """The URDF for the peers: visuals dropped, the finger joints fixed closed (as optik's)."""
    text = files()[0].read_text()
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    for j in ("panda_finger_joint1", "panda_finger_joint2"):
        text = re.sub(rf'(<joint name="{j}") type="prismatic"', r'\1 type="fixed"', text)
    return text


def scene_json(scene: optik.Scene) -> list[dict]:
    out = []
    for o in scene:
        d = {"name": o.name, "kind": o.kind, "allow": sorted(o.allow),
             "pose": o._pose.reshape(-1).tolist()}
        if isinstance(o, Plane):
            d.update(normal=np.asarray(o.normal).tolist(), offset=float(o.offset))
        elif isinstance(o, Box):
            d["size"] = np.asarray(o.size).tolist()
        elif isinstance(o, Sphere):
            d["radius"] = float(o.radius)
        else:
            d.update(radius=float(o.radius), length=float(o.length))
        out.append(d)
    return out


# ------------------------------------------------------------------------------ optik
def optik_ik(robot: optik.Robot, scene: optik.Scene | None, geometry: str = "exact"
             ) -> tuple[optik.DiffIK, list]:
    frame = optik.FrameTask(robot.fk(Q0), gain=FRAME_GAIN / DT)
    limits: list = [JointPositionLimit(gain=LIMIT_GAIN), JointVelocityLimit()]
    if scene is not None:
        limits.append(CollisionLimit(scene, margin=MARGIN, influence=INFLUENCE, gain=GAIN,
                                     geometry=geometry))
    ik = optik.DiffIK(robot, [frame, optik.PostureTask(Q0, weight=POSTURE)], limits=limits,
                      damping=1e-12)
    return ik, limits


def run_optik(robot: optik.Robot, scene: optik.Scene, Ts: np.ndarray, geometry: str = "exact"
              ) -> dict:
    ik, _ = optik_ik(robot, scene, geometry)
    frame = ik.tasks[0]
    q = Q0.copy()
    qs, times = [q.copy()], []
    for T in Ts:
        frame.target = T
        t0 = time.perf_counter()
        v = ik.step(q, DT)
        times.append(time.perf_counter() - t0)
        q = q + DT * v
        qs.append(q.copy())
    return {"q": qs, "times": times}


def replay_free(robot: optik.Robot, scene: optik.Scene, Ts: np.ndarray, qs: np.ndarray,
                free: np.ndarray, repeat: int, geometry: str) -> tuple[float, float, int]:
    """Median step time [s] on the free steps: the plain C step (no limit) vs one with the
    limit, interleaved; and how many of those steps the compiled step solved (its screen
    finding no pair near)."""
    plain, _ = optik_ik(robot, None)
    coll, lims = optik_ik(robot, scene, geometry)
    idx = np.flatnonzero(free)
    coll.step(qs[0], DT)
    in_c = 0
    for k in idx:  # (untimed) the compiled step's own call: None where it let Python run
        coll.tasks[0].target = Ts[k]
        in_c += coll._cstep is not None and coll._cstep[5] is not None and \
            coll._cstep[5](coll, qs[k], DT) is not None
    tp, tc = [], []
    for _ in range(repeat):
        for ik, out in ((plain, tp), (coll, tc)):
            f = ik.tasks[0]
            for k in idx:
                f.target = Ts[k]
                t0 = time.perf_counter()
                ik.step(qs[k], DT)
                out.append(time.perf_counter() - t0)
    assert lims[-1].last is None or not len(lims[-1].last)
    return float(np.median(tp)), float(np.median(tc)), int(in_c)


def batch_rates(robot: optik.Robot, scene: optik.Scene, qs: np.ndarray, Ts: np.ndarray,
                sizes: tuple[int, ...], rounds: int) -> dict[str, dict]:
    """Steps per second of ``step_batch`` on the run's states (its configurations and
    targets, repeated up to the size): the DiffIK without the limit and with it (both
    geometries), 1 and 2 workers, best of ``rounds``; with the limit, how many rows the C
    loop solved (the others: a pair near, the DiffIK's own step)."""
    out: dict[str, dict] = {}
    n_max = max(sizes)
    reps = -(-n_max // len(Ts))
    Q = np.ascontiguousarray(np.tile(qs[:len(Ts)], (reps, 1))[:n_max])
    T = np.ascontiguousarray(np.tile(Ts, (reps, 1, 1))[:n_max])
    for name, sc, geometry in (("no limit", None, "exact"), ("exact", scene, "exact"),
                               ("capsules", scene, "capsules")):
        ik, _ = optik_ik(robot, sc, geometry)
        ik.step(Q[0], DT)
        row: dict = {}
        for n in sizes:
            for w in (1, 2):
                best = np.inf
                for _ in range(rounds):
                    t0 = time.perf_counter()
                    ik.step_batch(Q[:n], DT, targets=T[:n], workers=w)
                    best = min(best, time.perf_counter() - t0)
                row[f"N={n} w={w}"] = n / best
            if sc is not None:
                cs = ik._cstep
                got = None if cs is None or cs[7] is None else cs[7](
                    ik._args(Q[0], None, DT), Q[:n], 1.0 / DT, ik._Hreg, cs[3], cs[4], 1, T[:n],
                    1)
                row[f"N={n} in C"] = int((got[1] == 0).sum()) if got is not None else 0
        out[name] = row
    return out


# ------------------------------------------------------------------------------ checks
def check_run(robot: optik.Robot, scene: optik.Scene, Ts: np.ndarray, qs: np.ndarray,
              times: np.ndarray) -> dict:
    """Exact minimum distances along a run, active/free step times, tracking error."""
    before = [robot.distances(q, scene) for q in qs[:-1]]
    d_before = np.array([r.min_distance for r in before])
    d_after = np.array([robot.distances(q, scene).min_distance for q in qs])
    active = d_before < INFLUENCE
    # the active steps with the board (a box) within the influence, and the others
    board = np.array([any(p[1] == "board" and d < INFLUENCE for p, d in
                          zip(r.pairs, r.distance, strict=True)) for r in before])
    err = np.array([np.linalg.norm(robot.fk(q)[:3, 3] - T[:3, 3])
                    for q, T in zip(qs[1:], Ts, strict=True)])
    free = ~active
    k = int(np.argmin(d_after))
    res = robot.distances(qs[k], scene)
    closest = " - ".join(res.pairs[int(np.argmin(res.distance))])
    return {"min_distance": float(d_after.min()), "closest": closest,
            "active_steps": int(active.sum()),
            "steps": len(Ts),
            "active_us": float(np.median(times[active]) * 1e6) if active.any() else None,
            "active_mean_us": float(np.mean(times[active]) * 1e6) if active.any() else None,
            "classes": {c: {"steps": int(m.sum()), "median_us": float(np.median(times[m]) * 1e6),
                            "mean_us": float(np.mean(times[m]) * 1e6)}
                        for c, m in (("board near", active & board),
                                     ("others near", active & ~board)) if m.any()},
            "free_us": float(np.median(times[free]) * 1e6) if free.any() else None,
            "free_error_median_mm": float(np.median(err[free]) * 1e3) if free.any() else None,
            "free_error_max_mm": float(err[free].max() * 1e3) if free.any() else None,
            "active": active}


def run_peers(python: str, robot: optik.Robot, scene: optik.Scene, Ts: np.ndarray,
              peers: list[str]) -> dict:
    rc = robot.collision
    from optik.collision.proximity import Proximity

    px = Proximity(robot, None)
    S = px.shape_kinematics()(Q0)[0].reshape(-1, 3, 4)
    # each shape: link, kind, centre, radius, half-length and axis at Q0 (the peers check
    # their geometry against it)
    shapes = [[px.links[px.shape_link[i]], s.kind, *S[i, :, 3].tolist(),
               float(getattr(s, "radius", 0.0)), 0.5 * float(getattr(s, "length", 0.0)),
               *S[i, :, 2].tolist()] for i, s in enumerate(px._shapes)]
    tip_in_parent = np.linalg.inv(robot.fk(Q0, "panda_link7")) @ robot.fk(Q0)
    p = {"shapes": shapes, "tip_parent": "panda_link7",
         "tip_in_parent": tip_in_parent.reshape(-1).tolist(), "urdf": peer_urdf(),
         "links": list(px.links), "self_pairs": [list(x) for x in rc.pairs],
         "scene": scene_json(scene), "q0": Q0.tolist(), "dt": DT, "frame": TIP,
         "frame_gain": FRAME_GAIN, "posture": POSTURE, "limit_gain": LIMIT_GAIN,
         "gain": GAIN, "margin": MARGIN, "influence": INFLUENCE,
         "vmax": robot.velocity_limits.tolist(), "targets": [T.tolist() for T in Ts],
         "peers": peers}
    with tempfile.TemporaryDirectory() as d:
        src, dst = Path(d) / "in.json", Path(d) / "out.json"
        src.write_text(json.dumps(p))
        proc = subprocess.run([python, str(HERE / "_diffik_peers.py"), str(src), str(dst)],
                              capture_output=True, text=True, timeout=3600)
        if proc.returncode:
            print(f"peers failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
            return {}
        return json.loads(dst.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--peers-python", default=os.environ.get("OPTIK_PEERS_PYTHON"))
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--peers", default="mink,pink")
    ap.add_argument("--per-segment", type=int, default=150)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="short segments, no peers")
    a = ap.parse_args()
    if a.quick:
        a.per_segment, a.repeat, a.no_peers = 40, 1, True
    print(environment())
    print(f"load average before: {os.getloadavg()}")
    robot, scene = load_robot(), make_scene()
    Ts = targets(robot, a.per_segment)
    print(f"{len(Ts)} steps of {DT * 1e3:g} ms; margin {MARGIN} m, influence {INFLUENCE} m, "
          f"barrier gain {GAIN}; {len(robot.collision.pairs)} self pairs + "
          f"{len(scene)} obstacles")
    rows: dict[str, dict] = {}
    runs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for geometry, name in (("exact", "optik"), ("capsules", "optik-capsules")):
        o = run_optik(robot, scene, Ts, geometry)
        runs[name] = (np.array(o["q"]), np.array(o["times"]))
    python = a.peers_python or (DEFAULT_PEERS if Path(DEFAULT_PEERS).exists() else None)
    if not a.no_peers and python:
        got = run_peers(python, robot, scene, Ts, a.peers.split(","))
        for name, r in got.items():
            if "error" in r:
                print(f"{name}: {r['error']}\n{r.get('trace', '')}")
                continue
            runs[name] = (np.array(r["q"]), np.array(r["times"]))
            rows.setdefault(name, {})["note"] = r.get("note", "")
            rows[name]["geometry"] = r.get("geometry", "")
    elif not a.no_peers:
        print("no peers' Python (--peers-python / OPTIK_PEERS_PYTHON): optik alone")
    for name, (qs, times) in runs.items():
        rows.setdefault(name, {}).update(check_run(robot, scene, Ts, qs, times))
    for geometry, name in (("exact", "optik"), ("capsules", "optik-capsules")):
        free = ~rows[name]["active"]
        if free.any():
            plain, coll, in_c = replay_free(robot, scene, Ts, runs[name][0], free, a.repeat,
                                            geometry)
            rows[name]["replay_free_plain_us"] = plain * 1e6
            rows[name]["replay_free_limit_us"] = coll * 1e6
            rows[name]["replay_free_in_c"] = f"{in_c}/{int(free.sum())}"
    print(f"\n{'':14} {'min d [mm]':>10} {'active':>7} {'active med/mean':>16} "
          f"{'free step':>10} {'free err med/max [mm]':>22}")
    for name, r in rows.items():
        act = "-" if r["active_us"] is None else \
            f"{r['active_us']:.0f} / {r['active_mean_us']:.0f} us"
        fr = "-" if r["free_us"] is None else f"{r['free_us']:.0f} us"
        err = "-" if r["free_error_median_mm"] is None else \
            f"{r['free_error_median_mm']:.2f} / {r['free_error_max_mm']:.2f}"
        ok = "" if r["min_distance"] >= MARGIN - 1e-3 else \
            f"  PENETRATES the margin ({r['closest']})"
        print(f"{name:14} {r['min_distance'] * 1e3:10.2f} {r['active_steps']:7d} {act:>16} "
              f"{fr:>10} {err:>22}{ok}")
    for name in ("mink", "pink"):
        if rows.get(name, {}).get("geometry"):
            print(f"{name}'s geometry: {rows[name]['geometry']}")
    print()
    for name in ("optik", "optik-capsules"):
        r = rows[name]
        if "replay_free_plain_us" in r:
            print(f"{name} free steps replayed (no pair within the influence): the plain C "
                  f"step (no limit) {r['replay_free_plain_us']:.1f} us, with the "
                  f"CollisionLimit {r['replay_free_limit_us']:.1f} us (ratio "
                  f"{r['replay_free_limit_us'] / r['replay_free_plain_us']:.3f}; "
                  f"{r['replay_free_in_c']} of them screened and solved in C)")
        for peer in ("mink", "pink"):
            if peer in rows and rows[peer]["active_us"] and r["active_us"]:
                o = rows[peer]
                print(f"active step: {name} / {peer} = median "
                      f"{r['active_us'] / o['active_us']:.3f}, mean "
                      f"{r['active_mean_us'] / o['active_mean_us']:.3f}  "
                      f"({o.get('note', '')})")
                for c, x in r["classes"].items():
                    y = o["classes"].get(c)
                    if y:
                        print(f"  {c:12}: {name} {x['steps']} steps median "
                              f"{x['median_us']:.0f} / mean {x['mean_us']:.0f} us, {peer} "
                              f"{y['steps']} steps {y['median_us']:.0f} / {y['mean_us']:.0f} "
                              f"us: ratio median {x['median_us'] / y['median_us']:.3f}, mean "
                              f"{x['mean_us'] / y['mean_us']:.3f}")
    print(f"\nstep_batch steps/s on the run's states (load {os.getloadavg()[0]:.2f}):")
    rates = batch_rates(robot, scene, runs["optik-capsules"][0], Ts, (100, 1000),
                        2 if a.quick else 5)
    for name, row in rates.items():
        print(f"  {name:9} " + ", ".join(
            f"{k}: {v:,.0f}" if "in C" not in k else f"{k}: {v}" for k, v in row.items()))
    rows["batch"] = rates
    print(f"load average after: {os.getloadavg()}")
    if a.json:
        for v in rows.values():
            v.pop("active", None)
        Path(a.json).write_text(json.dumps({"rows": rows, "load": os.getloadavg()}, indent=1))


if __name__ == "__main__":
    main()
