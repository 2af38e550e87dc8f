"""Collision-free IK: optik's default, ``nlp`` and ``solve_batch`` with a scene, against Drake.

    python3 benchmarks/collision.py [--n 200] [--seed 0] [--margin 0.01] [--workers 1,2]
                                    [--repeat 10] [--drake-python PATH] [--no-drake]
                                    [--drake-restarts 10] [--nlp-n N] [--nlp-restarts 20]
                                    [--nlp-plugins sqpmethod,sqp]
                                    [--qp-n N] [--qp-restarts 20]
                                    [--infeasible 10] [--mesh] [--ablation]
                                    [--json out.json] [--quick]

The Panda of example-robot-data's ``panda_collision.urdf`` (cylinders and spheres) with
``panda.srdf`` (its ``<disable_collisions>`` pairs), ``panda_link0`` -> ``panda_hand_tcp``,
the fingers held closed, in a scene of our own: the floor (a half-space the base and link 1
stand on), a table, a shelf (two side panels, a back, two boards), a ball, a pole and a
pipe. ``numpy.random.default_rng(seed)`` draws configurations uniformly within the limits and
keeps the first N whose exact minimum distance (coal) is at least the margin; their tip poses
(Pinocchio's FK) are the targets, so every target has a collision-free solution. N starts are
drawn the same way: every solver starts target i from start i (its restarts are its own:
optik's seeded C restarts; for Drake a seeded list per target).

Every answer is checked outside the solver, with one checker: Pinocchio's FK for the pose
(position error and rotation angle ``|log(R^T R_d)|``), the joint limits (1e-6 rad slack),
and coal on the given geometry (``robot.distances``: every checked pair, self and scene)
for the margin (1e-6 m slack). Success at two tolerances: "tight" (1e-6 m, 1e-5 rad: optik's
own) and "common" (1e-4 m, 2e-3 rad: what Drake's zero-angle orientation constraint meets,
SNOPT holding it to ~1e-3 rad). A "false success" is a claimed success the checker rejects.

Rows:

- optik's default with ``scene=``, ``margin=`` (``optik.solve``: the compiled LM loop with the
  ball rows in C, coal confirming): success, false successes, time per solve (wall and CPU of
  the calling thread);
- optik's ``method="nlp"`` with ``scene=``, ``margin=`` and ``--nlp-restarts`` (default 20)
  seeded restarts (the smooth minimum-distance row of :mod:`optik.solvers.nlp_collision`,
  coal confirming), on the first ``--nlp-n`` targets (default: all), timed once its program
  runs compiled (built and compiled untimed); one row per ``--nlp-plugins`` entry (default
  ``sqpmethod,sqp``: CasADi's SQP with qrqp, and the SQP loop compiled in C with DAQP);
- optik's ``method="qp"`` (the per-step QP iterated, with its collision limit) with
  ``scene=`` and ``--qp-restarts`` (default 20), where ``qp`` takes ``scene=``, on the first
  ``--qp-n`` targets (default: all);
- optik without ``scene=``: how many plain answers collide (closer than the margin, and
  penetrating), self or scene;
- ``optik.solve_batch`` with the scene on 1 and 2 worker threads: collision-free solves per
  second of wall time (the best of ``--repeat`` runs), the answers compared across worker
  counts (they must be identical);
- Drake's ``InverseKinematics`` with ``AddMinimumDistanceLowerBoundConstraint(margin, 0.01)``,
  position equal to the target's, orientation within 0 rad, SNOPT, from start i and then its
  seeded restarts until Drake calls a run a success (``--drake-restarts``, default 10); time
  is ``Solve``'s alone (the program is built untimed), summed over the restarts.

``--mesh``: the same on ``panda.urdf``, whose collision geometry is convex meshes (each
covered by balls from a power diagram, so free for the balls is free for the mesh; coal
judges on the meshes), without Drake.

Targets whose every solution collides (``--infeasible``, default 10): the tip poses of
configurations whose hand (the links rigid with the tip, fixed by a pose target) is closer
to the scene than the margin per coal, so that no configuration reaching the pose is free.
Every solver must not claim success; optik's answer is expected to say ``infeasible`` with
the evidence (the hand's pair and its exact distance), which the table shows.

Drake runs in its own Python (``pip install drake`` in a venv) as a subprocess
(``benchmarks/_collision_drake.py``): give its interpreter with ``--drake-python`` or
``OPTIK_DRAKE_PYTHON`` (default ``/work/venvs/drake/bin/python`` when it exists); without one
the Drake row is skipped. ``--ablation``: the C loop's collision choices undone one at a time
(``optik.solvers.lm.collision.COLLISION_PARAMS``) on the same targets.

The machine may be shared: the load average is printed before and after; quote ratios from
one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _benchlib import environment, erd_dir

import optik
from optik.geometry import Box, Capsule, Cylinder, Plane, Sphere
from optik.spatial import exp_so3, make_transform

HERE = Path(__file__).resolve().parent
BASE, TIP = "panda_link0", "panda_hand_tcp"
TIGHT = (1e-6, 1e-5)  # position [m], rotation [rad]
COMMON = (1e-4, 2e-3)
LIMIT_SLACK = 1e-6  # rad
DISTANCE_SLACK = 1e-6  # m (CollisionCheck's tolerance)
INFLUENCE = 0.01  # m: Drake's influence_distance_offset
DEFAULT_DRAKE = "/work/venvs/drake/bin/python"


# ------------------------------------------------------------------------------ the problem
#: The URDF of the run: ``panda_collision.urdf`` (cylinders and spheres), or with ``--mesh``
#: ``panda.urdf`` (convex collision meshes).
URDF = "panda_collision.urdf"


def files() -> tuple[Path, Path]:
    d = erd_dir() / "panda_description"
    return d / "urdf" / URDF, d / "srdf" / "panda.srdf"


def load_robot() -> optik.Robot:
    urdf, srdf = files()
    return optik.Robot.from_urdf(urdf, base=BASE, tip=TIP, srdf=srdf)


def make_scene() -> optik.Scene:
    """The floor, a table, a shelf with two boards, a ball, a pole and a pipe."""
    return optik.Scene([
        Plane(offset=0.0, allow=["panda_link0", "panda_link1"], name="floor"),
        Box([0.8, 1.2, 0.05], [0.65, 0.0, 0.175], name="table"),
        Box([0.4, 0.3, 0.02], [0.5, 0.6, 0.5], name="board_low"),
        Box([0.4, 0.3, 0.02], [0.5, 0.6, 0.85], name="board_high"),
        Box([0.02, 0.3, 0.8], [0.3, 0.6, 0.6], name="side_near"),
        Box([0.02, 0.3, 0.8], [0.7, 0.6, 0.6], name="side_far"),
        Box([0.4, 0.02, 0.8], [0.5, 0.76, 0.6], name="back"),
        Sphere(0.07, center=[0.45, -0.35, 0.55], name="ball"),
        Capsule(0.04, 0.6, [-0.35, -0.35, 0.5], name="pole"),
        Cylinder(0.05, 0.4, make_transform(exp_so3([np.pi / 2, 0, 0]), [0.1, -0.6, 0.45]),
                 name="pipe"),
    ])


def drake_scene(scene: optik.Scene) -> list[dict]:
    """The scene for Drake: each object with its pose; the half-space as a 10 m box."""
    out = []
    for o in scene:
        item: dict = {"name": o.name, "pose": o.pose.tolist(), "allow": list(o.allow)}
        if isinstance(o, Plane):
            T = o.pose @ make_transform(np.eye(3), [0.0, 0.0, -0.5])
            item.update(kind="box", size=[10.0, 10.0, 1.0], pose=T.tolist())
        elif isinstance(o, Box):
            item.update(kind="box", size=o.size.tolist())
        elif isinstance(o, Sphere):
            item.update(kind="sphere", radius=o.radius)
        elif isinstance(o, Capsule):
            item.update(kind="capsule", radius=o.radius, length=o.length)
        elif isinstance(o, Cylinder):
            item.update(kind="cylinder", radius=o.radius, length=o.length)
        else:
            raise SystemExit(f"no Drake shape for {o!r}")
        out.append(item)
    return out


def fixed_urdf(robot: optik.Robot) -> str:
    """The URDF text without visuals, the joints outside q fixed where optik holds them."""
    urdf, _ = files()
    root = ET.fromstring(urdf.read_text())
    for link in root.iter("link"):
        for v in link.findall("visual"):
            link.remove(v)
    held = robot.collision.held_joints
    for j in root.iter("joint"):
        if j.get("name") in held:
            if held[j.get("name")] != 0.0:
                raise SystemExit("the Drake model holds the fingers at 0 only")
            j.set("type", "fixed")
            for tag in ("limit", "axis", "mimic", "dynamics"):
                for e in j.findall(tag):
                    j.remove(e)
    return ET.tostring(root, encoding="unicode")


def draw(robot: optik.Robot, scene: optik.Scene, n: int, seed: int, margin: float
         ) -> tuple[np.ndarray, np.ndarray, int]:
    """N collision-free configurations (coal, at least ``margin``), N starts, and the draws."""
    rng = np.random.default_rng(seed)
    Q, drawn = [], 0
    while len(Q) < n:
        q = robot.random_configurations(1, rng=rng)[0]
        drawn += 1
        if robot.distances(q, scene).min_distance >= margin:
            Q.append(q)
    return np.array(Q), robot.random_configurations(n, rng=rng), drawn


class Checker:
    """The one checker: Pinocchio's FK, the joint limits, coal's exact distances."""

    def __init__(self, robot: optik.Robot, urdf: str, scene: optik.Scene, margin: float):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(TIP)
        if self.model.nq != robot.dof:
            raise SystemExit(f"Pinocchio has {self.model.nq} positions, optik {robot.dof}")
        self.lower = np.array(self.model.lowerPositionLimit)
        self.upper = np.array(self.model.upperPositionLimit)
        self.robot, self.scene, self.margin = robot, scene, margin

    def fk(self, q: np.ndarray) -> np.ndarray:
        self.pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[self.fid].homogeneous.copy()

    def __call__(self, q: np.ndarray, T: np.ndarray) -> dict:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.model.nq,) or not np.isfinite(q).all():
            return {"pos": np.inf, "rot": np.inf, "limits": False, "distance": -np.inf,
                    "closest": None, "self": False}
        F = self.fk(q)
        d = self.robot.distances(q, self.scene)
        i = d.argmin
        return {"pos": float(np.linalg.norm(F[:3, 3] - T[:3, 3])),
                "rot": float(np.linalg.norm(self.pin.log3(F[:3, :3].T @ T[:3, :3]))),
                "limits": bool(np.all(q >= self.lower - LIMIT_SLACK)
                               and np.all(q <= self.upper + LIMIT_SLACK)),
                "distance": d.min_distance, "closest": d.closest,
                "self": bool(d.is_self[i]) if i is not None else False}

    def ok(self, c: dict, tol: tuple[float, float], margin: float | None = None) -> bool:
        m = self.margin if margin is None else margin
        return c["pos"] < tol[0] and c["rot"] < tol[1] and c["limits"] and \
            c["distance"] >= m - DISTANCE_SLACK


# ------------------------------------------------------------------------------ the entrants
def run_optik(robot, scene, T, S, margin, *, with_scene: bool, **more) -> list[dict]:
    kw = {"scene": scene, "margin": margin, **more} if with_scene else dict(more)
    optik.solve(robot, T[0], q0=S[0], **kw)  # untimed warm-up (builds the library)
    if kw.get("method") == "nlp":
        optik.solvers.nlp.wait_compiled()  # time the compiled program
    out = []
    for i in range(len(T)):
        c, t = time.thread_time(), time.perf_counter()
        res = optik.solve(robot, T[i], q0=S[i], **kw)
        wall, cpu = time.perf_counter() - t, time.thread_time() - c
        out.append({"q": res.q, "claimed": bool(res.success), "wall": wall, "cpu": cpu,
                    "status": str(res.status), "starts": res.starts,
                    "message": res.message, "info": res.info})
    return out


def hand_in_obstacles(robot, scene, n: int, seed: int, margin: float
                      ) -> tuple[np.ndarray, list[tuple[float, tuple[str, str]]]]:
    """N tip poses whose every solution collides: the hand (fixed by the pose) too close.

    Returns the poses and, per pose, the hand's exact clearance (coal) and pair.
    """
    from optik.collision import CollisionCheck
    from optik.solvers.collision import fixed_clearance
    from optik.solvers.lm.collision import rigid_links

    check = CollisionCheck(robot, scene, margin=margin)
    hand = rigid_links(robot, TIP)
    rng = np.random.default_rng(seed + 101)
    T, why = [], []
    while len(T) < n:
        q = robot.random_configurations(1, rng=rng)[0]
        Tq = robot.fk(q)
        fc = fixed_clearance(check, Tq, None, hand)
        if fc is not None and fc[0] < margin - 0.005:  # clearly inside: no solution is free
            T.append(Tq)
            why.append(fc)
    return np.array(T), why


def run_batch(robot, scene, T, S, margin, workers: int, repeat: int) -> dict:
    optik.solve_batch(robot, T[:2], q0=S[:2], scene=scene, margin=margin, workers=workers)
    best = None
    for _ in range(repeat):
        c, t = time.process_time(), time.perf_counter()
        b = optik.solve_batch(robot, T, q0=S, scene=scene, margin=margin, workers=workers)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        if best is None or wall < best["wall"]:
            best = {"result": b, "wall": wall, "cpu": cpu}
    assert best is not None
    return best


def run_drake(python: str, robot, urdf, scene, T, S, margin, restarts: int, seed: int
              ) -> dict | None:
    rng = np.random.default_rng(seed + 7)
    starts = [[S[i].tolist(), *robot.random_configurations(restarts, rng=rng).tolist()]
              for i in range(len(T))]
    fk = robot.random_configurations(3, rng=rng)
    spec = {"urdf": urdf, "base": BASE, "tip": TIP, "margin": margin, "influence": INFLUENCE,
            "allowed": [list(p) for p in robot.collision.allowed], "scene": drake_scene(scene),
            "targets": [t.tolist() for t in T], "starts": starts, "fk_check": fk.tolist()}
    with tempfile.TemporaryDirectory() as d:
        src, dst = Path(d) / "in.json", Path(d) / "out.json"
        src.write_text(json.dumps(spec))
        proc = subprocess.run([python, str(HERE / "_collision_drake.py"), str(src), str(dst)],
                              capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            print(f"drake failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
            return None
        out = json.loads(dst.read_text())
    if "error" in out:
        print(f"drake: {out['error']}")
        return None
    for q, F in zip(fk, out["fk_check"], strict=True):  # the same kinematics and joint order
        if not np.allclose(robot.fk(q), np.asarray(F), atol=1e-9):
            raise SystemExit("Drake's FK differs from optik's: joint order or model mismatch")
    return out


# ------------------------------------------------------------------------------ the table
def pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def ms(x: float) -> str:
    return f"{1e3 * x:.3g} ms"


def summarize(label: str, rec: list[dict], checks: list[dict], ck: Checker) -> dict:
    n = len(rec)
    tight = [ck.ok(c, TIGHT) for c in checks]
    common = [ck.ok(c, COMMON) for c in checks]
    claimed = [r["claimed"] for r in rec]
    false = sum(c and not t for c, t in zip(claimed, common, strict=True))
    cpu = np.array([r["cpu"] for r in rec])
    wall = np.array([r["wall"] for r in rec])
    return {"label": label, "n": n, "tight": sum(tight) / n, "common": sum(common) / n,
            "claimed": sum(claimed) / n, "false": false, "cpu_p50": float(np.median(cpu)),
            "cpu_p95": float(np.percentile(cpu, 95)), "wall_p50": float(np.median(wall)),
            "wall_p95": float(np.percentile(wall, 95))}


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark; print the tables; return the figures (rows, batches, ...)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--margin", type=float, default=0.01)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--drake-python", default=os.environ.get("OPTIK_DRAKE_PYTHON"))
    ap.add_argument("--no-drake", action="store_true")
    ap.add_argument("--drake-restarts", type=int, default=10)
    ap.add_argument("--nlp-n", type=int, default=None,
                    help="targets for method='nlp' (default: all; 0: skip)")
    ap.add_argument("--nlp-restarts", type=int, default=20)
    ap.add_argument("--nlp-plugins", default="sqpmethod,sqp",
                    help="method='nlp' plugins, one row each (default: sqpmethod,sqp)")
    ap.add_argument("--qp-n", type=int, default=None,
                    help="targets for method='qp' where it takes scene= (default: all; 0: skip)")
    ap.add_argument("--qp-restarts", type=int, default=20)
    ap.add_argument("--infeasible", type=int, default=10,
                    help="targets whose every solution collides (0: skip)")
    ap.add_argument("--mesh", action="store_true",
                    help="panda.urdf (mesh collision geometry; coal on the meshes), no Drake")
    ap.add_argument("--ablation", action="store_true")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--quick", action="store_true", help="20 targets, 1 repeat, no Drake")
    a = ap.parse_args(argv)
    if a.quick:
        a.n, a.repeat, a.no_drake = 20, 1, True
        a.nlp_n = 0 if a.nlp_n is None else a.nlp_n
        a.qp_n = 0 if a.qp_n is None else a.qp_n
        a.infeasible = min(a.infeasible, 3)
    global URDF
    URDF = "panda.urdf" if a.mesh else "panda_collision.urdf"
    if a.mesh:
        a.no_drake = True
    load0 = os.getloadavg()
    print(environment())
    print(f"load average before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    robot = load_robot()
    scene = make_scene()
    urdf = fixed_urdf(robot)
    ck = Checker(robot, urdf, scene, a.margin)
    Q, S, drawn = draw(robot, scene, a.n, a.seed, a.margin)
    T = np.array([ck.fk(q) for q in Q])
    print(f"{robot.collision}; scene of {len(scene)} objects; {a.n} targets from {drawn} draws "
          f"(collision-free at {a.margin} m: {a.n / drawn:.0%}); margin {a.margin} m")
    rows, extra = [], {}

    rec = run_optik(robot, scene, T, S, a.margin, with_scene=True)
    checks = [ck(r["q"], t) for r, t in zip(rec, T, strict=True)]
    rows.append(summarize("optik default, scene=", rec, checks, ck))
    statuses: dict[str, int] = {}
    for r in rec:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    extra["statuses"] = statuses
    extra["starts_p50"] = float(np.median([r["starts"] for r in rec]))

    n_nlp = a.n if a.nlp_n is None else min(a.nlp_n, a.n)
    has_qp = "scene" in optik.method_options("qp") if "qp" in optik.method_names() else False
    n_qp = (a.n if a.qp_n is None else min(a.qp_n, a.n)) if has_qp else 0
    plugins = [p for p in a.nlp_plugins.split(",") if p]
    for label, n_m, kw in ([(f"optik nlp {p}, scene=, {a.nlp_restarts} restarts", n_nlp,
                             {"method": "nlp", "plugin": p, "restarts": a.nlp_restarts})
                            for p in plugins]
                           + [(f"optik qp, scene=, {a.qp_restarts} restarts", n_qp,
                               {"method": "qp", "restarts": a.qp_restarts})]):
        if not n_m:
            continue
        mrec = run_optik(robot, scene, T[:n_m], S[:n_m], a.margin, with_scene=True, **kw)
        mchecks = [ck(r["q"], t) for r, t in zip(mrec, T, strict=False)]
        mrow = summarize(label, mrec, mchecks, ck)
        mst: dict[str, int] = {}
        for r in mrec:
            mst[r["status"]] = mst.get(r["status"], 0) + 1
        mrow["statuses"] = mst
        mrow["starts_p50"] = float(np.median([r["starts"] for r in mrec]))
        rows.append(mrow)

    plain = run_optik(robot, scene, T, S, a.margin, with_scene=False)
    pchecks = [ck(r["q"], t) for r, t in zip(plain, T, strict=True)]
    prow = summarize("optik default, no scene", plain, pchecks, ck)
    close = [c for c in pchecks if c["distance"] < a.margin]
    prow["colliding"] = len(close)
    prow["penetrating"] = sum(c["distance"] < 0 for c in pchecks)
    prow["self"] = sum(c["self"] for c in close)
    prow["tight_pose"] = sum(c["pos"] < TIGHT[0] and c["rot"] < TIGHT[1] for c in pchecks) / a.n
    rows.append(prow)

    batches = {}
    for w in [int(x) for x in a.workers.split(",")]:
        b = run_batch(robot, scene, T, S, a.margin, w, a.repeat)
        res = b["result"]
        bchecks = [ck(q, t) for q, t in zip(res.q, T, strict=True)]
        good = [ck.ok(c, TIGHT) for c in bchecks]
        false = sum(s and not g for s, g in zip(res.success, good, strict=True))
        batches[w] = {"q": res.q, "success": int(res.success.sum()), "tight": sum(good),
                      "false": false, "wall": b["wall"], "cpu": b["cpu"],
                      "per_s": sum(good) / b["wall"], "per_cpu_s": sum(good) / b["cpu"]}
    ws = sorted(batches)
    same = all(batches[w]["q"].tobytes() == batches[ws[0]]["q"].tobytes() for w in ws)

    drake = None
    python = a.drake_python or (DEFAULT_DRAKE if Path(DEFAULT_DRAKE).exists() else None)
    if a.no_drake:
        print("Drake: skipped (--no-drake)")
    elif python is None or not Path(python).exists():
        print("Drake: skipped (no interpreter: --drake-python or OPTIK_DRAKE_PYTHON)")
    else:
        out = run_drake(python, robot, urdf, scene, T, S, a.margin, a.drake_restarts, a.seed)
        if out is not None:
            drec = [{"q": np.asarray(t["q"]), "claimed": t["claimed"], "wall": t["wall"],
                     "cpu": t["cpu"], "starts": t["starts"]} for t in out["targets"]]
            dchecks = [ck(r["q"], t) for r, t in zip(drec, T, strict=True)]
            drake = summarize(f"Drake IK + MinimumDistanceLowerBound (SNOPT, <= "
                              f"{a.drake_restarts} restarts)", drec, dchecks, ck)
            drake["rot_p50"] = float(np.median([c["rot"] for c in dchecks]))
            drake["rot_p95"] = float(np.percentile([c["rot"] for c in dchecks], 95))
            drake["pos_p95"] = float(np.percentile([c["pos"] for c in dchecks], 95))
            drake["starts_p50"] = float(np.median([r["starts"] for r in drec]))
            drake["build_p50"] = float(np.median([t["build"] for t in out["targets"]]))
            rows.append(drake)

    infeasible = None
    if a.infeasible:
        TI, why = hand_in_obstacles(robot, scene, a.infeasible, a.seed, a.margin)
        SI = robot.random_configurations(len(TI), rng=a.seed + 202)
        infeasible = {"n": len(TI), "hand": [(d, list(p)) for d, p in why], "solvers": {}}
        entrants = [("optik default, scene=", {}),
                    *[(f"optik nlp {p}, scene=, {a.nlp_restarts} restarts",
                       {"method": "nlp", "plugin": p, "restarts": a.nlp_restarts})
                      for p in (plugins if n_nlp else [])],
                    *([(f"optik qp, scene=, {a.qp_restarts} restarts",
                        {"method": "qp", "restarts": a.qp_restarts})] if n_qp else [])]
        for label, kw in entrants:
            irec = run_optik(robot, scene, TI, SI, a.margin, with_scene=True, **kw)
            ichecks = [ck(r["q"], t) for r, t in zip(irec, TI, strict=True)]
            infeasible["solvers"][label] = {
                "claimed": sum(r["claimed"] for r in irec),
                "false": sum(r["claimed"] and not ck.ok(c, COMMON)
                             for r, c in zip(irec, ichecks, strict=True)),
                "statuses": [r["status"] for r in irec],
                "evidence": [r["message"] for r in irec],
                "cpu_p50": float(np.median([r["cpu"] for r in irec]))}
        if drake is not None and python is not None:
            dout = run_drake(python, robot, urdf, scene, TI, SI, a.margin, a.drake_restarts,
                             a.seed)
            if dout is not None:
                dq = [np.asarray(t["q"]) for t in dout["targets"]]
                infeasible["solvers"]["Drake"] = {
                    "claimed": sum(t["claimed"] for t in dout["targets"]),
                    "false": sum(t["claimed"] and not ck.ok(ck(q, Tt), COMMON)
                                 for t, q, Tt in zip(dout["targets"], dq, TI, strict=True)),
                    "statuses": ["success" if t["claimed"] else "failure"
                                 for t in dout["targets"]],
                    "evidence": [], "cpu_p50": float(np.median([t["cpu"] for t in
                                                                dout["targets"]]))}

    load1 = os.getloadavg()
    print("\n| solver | success tight | success common | false successes | CPU p50 | "
          "CPU p95 | wall p50 | wall p95 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['label']} | {pct(r['tight'])} | {pct(r['common'])} | {r['false']} | "
              f"{ms(r['cpu_p50'])} | {ms(r['cpu_p95'])} | {ms(r['wall_p50'])} | "
              f"{ms(r['wall_p95'])} |")
    print(f"\noptik with scene: statuses {statuses}, starts p50 {extra['starts_p50']:.0f}")
    for r in rows:
        if "statuses" in r:
            print(f"{r['label']}: statuses {r['statuses']}, starts p50 {r['starts_p50']:.0f}")
    print(f"optik without scene: {prow['colliding']} of {a.n} answers closer than {a.margin} m "
          f"({prow['penetrating']} penetrating; {prow['self']} self, "
          f"{prow['colliding'] - prow['self']} scene); pose reached {pct(prow['tight_pose'])}")
    print("\n| solve_batch, scene= | collision-free (tight) | false successes | wall | "
          "solves/s (wall) | solves/s (CPU) |")
    print("|---|---|---|---|---|---|")
    for w in ws:
        b = batches[w]
        print(f"| {w} worker{'s' if w > 1 else ''} | {b['tight']} / {a.n} | {b['false']} | "
              f"{ms(b['wall'])} | {b['per_s']:,.0f} | {b['per_cpu_s']:,.0f} |")
    print(f"same answers for workers {ws}: {same}")
    if drake is not None:
        print(f"\nDrake: rotation error p50 {drake['rot_p50']:.2g} rad, p95 "
              f"{drake['rot_p95']:.2g} rad; position p95 {drake['pos_p95']:.2g} m; starts p50 "
              f"{drake['starts_p50']:.0f}; program build p50 {ms(drake['build_p50'])} "
              f"(untimed)")
        print(f"optik / Drake median CPU time: {rows[0]['cpu_p50'] / drake['cpu_p50']:.3f}; "
              f"wall: {rows[0]['wall_p50'] / drake['wall_p50']:.3f}")
        for r in rows:
            if r["label"].startswith(("optik nlp", "optik qp")):
                print(f"{r['label']} / Drake median CPU time: "
                      f"{r['cpu_p50'] / drake['cpu_p50']:.3f}; wall: "
                      f"{r['wall_p50'] / drake['wall_p50']:.3f}")
    if infeasible is not None:
        print(f"\nTargets whose every solution collides ({infeasible['n']}: the hand, fixed by "
              "the pose, closer than the margin per coal; hand clearances "
              + ", ".join(f"{d:.3f} m ({p[0]} - {p[1]})" for d, p in infeasible["hand"][:3])
              + (", ..." if infeasible["n"] > 3 else "") + ")")
        print("\n| solver | claimed successes | false successes | statuses | CPU p50 |")
        print("|---|---|---|---|---|")
        for label, v in infeasible["solvers"].items():
            counts: dict[str, int] = {}
            for st in v["statuses"]:
                counts[st] = counts.get(st, 0) + 1
            print(f"| {label} | {v['claimed']} | {v['false']} | {counts} | "
                  f"{ms(v['cpu_p50'])} |")
        for label, v in infeasible["solvers"].items():
            if v["evidence"]:
                print(f"{label}, first: {v['evidence'][0]}")
    if a.ablation:
        ablation(robot, scene, T, S, a.margin, ck)
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    for v in batches.values():
        v.pop("q", None)
    summary = {"rows": rows, "batch": batches, "same_answers": same, "load_before": load0,
               "load_after": load1, "extra": extra, "infeasible": infeasible}
    if a.json:
        a.json.write_text(json.dumps(summary, indent=1, default=str))
    return summary


#: The collision choices of the C loop, each undone in turn (``COLLISION_PARAMS`` names).
ABLATION = {
    "default": {},
    "no push (rejection and restarts only)": {"push_after": 1e9},
    "push from the first colliding start": {"push_after": 0},
    "rows at every iterate (lazy=0)": {"lazy": 0},
    "rows at every iterate + full-space penalty 1": {"lazy": 0, "penalty": 1.0},
    "rows at every iterate + full-space penalty 10": {"lazy": 0, "penalty": 10.0},
    "no early exact check (give_up=0)": {"give_up": 0},
}


def ablation(robot, scene, T, S, margin, ck) -> None:
    """The C loop alone (no exact check), one thread, on the same targets and starts."""
    from optik.collision import CollisionCheck
    from optik.solvers.lm.collision import collision_ik, pack_rows

    check = CollisionCheck(robot, scene, margin=margin)
    solver = collision_ik(robot)
    packed = pack_rows(check.approximate(), solver.rigid)
    rows = np.ascontiguousarray(T.reshape(len(T), 16))
    print("\n| C loop (no exact check) | free by the rows | CPU per target | starts p50 | "
          "row evaluations per target |")
    print("|---|---|---|---|---|")
    n_stats = optik.solvers.lm.compiled._N_STATS
    for label, kw in ABLATION.items():
        c = time.process_time()
        _, St = solver.batch(rows, S, shared_start=False, max_iter=20, starts=501, tol_p=1e-6,
                              tol_r=1e-5, timeout=0.0, seed=0, mode=0, workers=1,
                              params=solver.tuned(margin=margin, **kw), col=packed.data)
        cpu = (time.process_time() - c) / len(T)
        free = (St[:, 0] == 0) & (St[:, n_stats + 5] >= margin)
        print(f"| {label} | {free.sum()} / {len(T)} | {1e6 * cpu:.0f} us | "
              f"{np.median(St[:, 2]):.0f} | {St[:, n_stats + 4].mean():.1f} |")


if __name__ == "__main__":
    main()
