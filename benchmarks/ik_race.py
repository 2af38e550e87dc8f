"""IK race: optik's classical methods against TRAC-IK and Robotics Toolbox, one protocol.

    python3 benchmarks/ik_race.py [--n N] [--robots panda,ur5,xarm7] [--seed S] [--quick]

The protocol of ``/work/shared/PEERS.md`` (TRAC-IK style). For each robot (the URDF chains of
``_benchlib.RACE``, trimmed to the base -> tip chain so that every library loads exactly the same
kinematics): ``numpy.random.default_rng(seed)`` draws N joint configurations uniformly within
the URDF limits, then N starts the same way (the same starts for every solver). The target is
the full pose of the tip in the base frame by Pinocchio's FK. Each answer is re-checked outside
the solver with one checker (Pinocchio FK): within the joint limits (1e-6 rad slack), position
error < 1e-6 m and rotation error ||log(R^T R_d)|| < 1e-5 rad ("tight"), or < 1e-4 m and
< 1e-3 rad ("loose"). Time is ``perf_counter`` around the solve call only (targets are handed
over in each solver's own format, prepared beforehand); failures count in the times. One
untimed warm-up solve per solver precedes its run. A success counts when the solver reports one
*and* the checker agrees ("claimed %" is the solver's own verdict).

Solvers: TRAC-IK (pytracik, Speed, eps 1e-7, timeout 5 ms), RTB ``ets.ik_LM`` (ilimit 30,
slimit 100, tol 1e-12 on E = 1/2 e^T e, joint limits on; C ``rand()`` seeded with ``srand(0)``),
and optik ``dls`` / ``newton`` (clamped to the limits, tol 1e-9, max_iter 100, 20 restarts or
one start). A peer that fails to import is reported and skipped.

Per robot: a table of tight / loose success, median and 90th percentile time per solve, and
each median over the fastest peer's median in the same run (> 1: slower than that peer).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _benchlib import RACE, environment, erd_dir

import optik

LIMIT_SLACK = 1e-6  # rad; pytracik reports the limits rounded to float32
TIGHT = (1e-6, 1e-5)  # position [m], rotation [rad]
LOOSE = (1e-4, 1e-3)
TRACIK_TIMEOUT = 5e-3  # s
TRACIK_EPS = 1e-7
RTB_KW = {"ilimit": 30, "slimit": 100, "tol": 1e-12, "joint_limits": True}
OPTIK_KW = {"clamp_limits": True, "tol": 1e-9, "max_iter": 100}
# PEERS.md, 1000 targets, tight success and median time: (TRAC-IK eps 1e-7, RTB ik_LM 1e-12)
PEERS_MD = {
    "panda": ((98.3, 0.35), (99.7, 0.12)),
    "ur5": ((98.1, 0.22), (98.6, 0.06)),
    "xarm7": ((99.6, 0.30), (99.3, 0.08)),
}


# ---------------------------------------------------------------------------------- the chain
def trim_urdf(path: str, base: str, tip: str) -> str:
    """The URDF text of the ``base`` -> ``tip`` chain only: bare links, the chain's joints.

    No meshes, no inertia (KDL refuses a root link with one), no transmissions: every library
    then reads the same kinematics from the same text.
    """
    root = ET.parse(path).getroot()
    by_child = {}
    for j in root.findall("joint"):  # direct children only: not ros2_control / transmissions
        child = j.find("child")
        if j.get("type") is not None and child is not None:
            by_child[child.get("link")] = j
    chain = []
    link = tip
    while link != base:
        if link not in by_child:
            raise SystemExit(f"{path}: no chain from {base!r} to {tip!r} (stuck at {link!r})")
        j = by_child[link]
        chain.append(j)
        link = j.find("parent").get("link")
    chain.reverse()
    out = ET.Element("robot", name=root.get("name", "robot"))
    ET.SubElement(out, "link", name=base)
    for j in chain:
        ET.SubElement(out, "link", name=j.find("child").get("link"))
    for j in chain:
        nj = ET.SubElement(out, "joint", name=j.get("name"), type=j.get("type"))
        for tag in ("origin", "parent", "child", "axis", "limit"):
            e = j.find(tag)
            if e is not None:
                ET.SubElement(nj, tag, dict(e.attrib))
    return ET.tostring(out, encoding="unicode")


@dataclass
class Reference:
    """Pinocchio model of the chain: the independent FK of the targets and of the checker."""

    xml: str
    tip: str
    model: object = field(init=False)
    data: object = field(init=False)
    fid: int = field(init=False)
    lower: np.ndarray = field(init=False)
    upper: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        import pinocchio as pin

        self.model = pin.buildModelFromXML(self.xml)
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(self.tip)
        if self.model.nq != self.model.nv:
            raise SystemExit("the race expects revolute / prismatic joints only")
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)

    @property
    def dof(self) -> int:
        return int(self.model.nq)

    @property
    def joint_names(self) -> list[str]:
        return list(self.model.names)[1:]

    def fk(self, q: np.ndarray) -> np.ndarray:
        import pinocchio as pin

        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[self.fid].homogeneous.copy()

    def errors(self, q: object, T_d: np.ndarray) -> tuple[float, float, bool]:
        """Position error [m], rotation error [rad], within the limits; inf for a bad q."""
        import pinocchio as pin

        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.dof,) or not np.isfinite(q).all():
            return np.inf, np.inf, False
        T = self.fk(q)
        pos = float(np.linalg.norm(T[:3, 3] - T_d[:3, 3]))
        rot = float(np.linalg.norm(pin.log3(T[:3, :3].T @ T_d[:3, :3])))
        within = bool(np.all(q >= self.lower - LIMIT_SLACK) and
                      np.all(q <= self.upper + LIMIT_SLACK))
        return pos, rot, within


# ---------------------------------------------------------------------------------- solvers
@dataclass
class Entrant:
    """One row of the table.

    ``prepare(T) -> target`` (untimed), ``solve(target, q0) -> raw`` (timed), ``read(raw) ->
    (claimed success, q)`` (untimed).
    """

    label: str
    peer: bool
    prepare: Callable[[np.ndarray], object]
    solve: Callable[[object, np.ndarray], object]
    read: Callable[[object], tuple[bool, np.ndarray]]
    fk: Callable[[np.ndarray], np.ndarray] | None = None  # for the consistency check
    before: Callable[[], None] | None = None  # called once before the timed run


def tracik_entrant(xml: str, base: str, tip: str) -> Entrant:
    import pytracik

    s = pytracik.TRAC_IK(base, tip, xml, TRACIK_TIMEOUT, TRACIK_EPS, pytracik.SolveType.Speed)

    def prepare(T: np.ndarray) -> tuple[float, ...]:
        import pinocchio as pin

        x, y, z, w = pin.Quaternion(T[:3, :3]).coeffs()
        return (*map(float, T[:3, 3]), float(x), float(y), float(z), float(w))

    def solve(target: tuple[float, ...], q0: np.ndarray) -> np.ndarray:
        return pytracik.ik(s, q0, *target)

    def read(r: np.ndarray) -> tuple[bool, np.ndarray]:
        return bool(r[0] >= 0), np.asarray(r[1:], dtype=float)

    return Entrant(f"TRAC-IK Speed eps {TRACIK_EPS:g} {TRACIK_TIMEOUT * 1e3:g} ms", True,
                   prepare, solve, read, fk=lambda q: np.asarray(pytracik.fk(s, q)))


def rtb_entrant(xml: str, base: str, tip: str) -> Entrant:
    import roboticstoolbox as rtb

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Robot.URDF: still the way in 1.5
        path = os.path.join(tmp, "chain.urdf")  # RTB reads a URDF from a file
        with open(path, "w") as f:
            f.write(xml)
        ets = rtb.Robot.URDF(path).ets(start=base, end=tip)
    libc = ctypes.CDLL(None)

    def solve(T: np.ndarray, q0: np.ndarray) -> object:
        return ets.ik_LM(T, q0=q0, **RTB_KW)

    def read(sol: object) -> tuple[bool, np.ndarray]:
        return bool(sol.success), np.asarray(sol.q, dtype=float)

    return Entrant("RTB ik_LM tol 1e-12 (30 it x 100 searches)", True, lambda T: T, solve,
                   read, fk=lambda q: np.asarray(ets.eval(q)), before=lambda: libc.srand(0))


def optik_entrants(robot: optik.Robot) -> list[Entrant]:
    rows = [("dls", 20, "optik dls, 20 restarts"),
            ("dls", 0, "optik dls, single start"),
            ("newton", 20, "optik newton, 20 restarts")]
    out = []
    for method, restarts, label in rows:
        counter = iter(range(1 << 62))  # a fresh restart seed per problem, repeatable

        def solve(T: np.ndarray, q0: np.ndarray, method: str = method, restarts: int = restarts,
                  counter: object = counter) -> optik.IKResult:
            return optik.solve(robot, T, method=method, q0=q0, restarts=restarts,
                               seed=next(counter), **OPTIK_KW)

        out.append(Entrant(label, False, lambda T: T, solve,
                           lambda r: (bool(r.success), np.asarray(r.q, dtype=float)),
                           fk=robot.fk))
    return out


# ---------------------------------------------------------------------------------- the race
def load_entrants(xml: str, base: str, tip: str, robot: optik.Robot) -> list[Entrant]:
    entrants = []
    for name, make in (("pytracik", tracik_entrant), ("roboticstoolbox", rtb_entrant)):
        try:
            entrants.append(make(xml, base, tip))
        except Exception as e:  # a peer missing or broken: say why, skip its row
            print(f"  skipping {name}: {type(e).__name__}: {e}")
    return entrants + optik_entrants(robot)


def run(entrant: Entrant, ref: Reference, targets: list[np.ndarray], starts: np.ndarray
        ) -> dict:
    prepared = [entrant.prepare(T) for T in targets]
    entrant.solve(prepared[0], starts[0])  # warm-up, untimed
    if entrant.before is not None:
        entrant.before()
    times = np.empty(len(targets))
    raws = []
    for i, (tgt, q0) in enumerate(zip(prepared, starts, strict=True)):
        t = time.perf_counter()
        raw = entrant.solve(tgt, q0)
        times[i] = time.perf_counter() - t
        raws.append(raw)
    answers = [entrant.read(r) for r in raws]
    claimed = np.array([c for c, _ in answers])
    errs = np.array([ref.errors(q, T) for (_, q), T in zip(answers, targets, strict=True)])
    pos, rot, within = errs[:, 0], errs[:, 1], errs[:, 2].astype(bool)
    # success: the solver says so *and* the checker agrees
    tight = claimed & within & (pos < TIGHT[0]) & (rot < TIGHT[1])
    loose = claimed & within & (pos < LOOSE[0]) & (rot < LOOSE[1])
    return {"tight": 100 * float(tight.mean()), "loose": 100 * float(loose.mean()),
            "claimed": 100 * float(claimed.mean()),
            "median_ms": 1e3 * float(np.median(times)),
            "p90_ms": 1e3 * float(np.percentile(times, 90)),
            "mean_ms": 1e3 * float(times.mean()), "total_s": float(times.sum())}


def check_fk(entrants: list[Entrant], ref: Reference, Q: np.ndarray) -> None:
    """Every library's FK of a few configurations against Pinocchio's (same chain, order)."""
    for e in entrants:
        if e.fk is None:
            continue
        err = max(float(np.abs(e.fk(q) - ref.fk(q)).max()) for q in Q)
        if err > 1e-9:
            raise SystemExit(f"{e.label}: FK differs from Pinocchio's by {err:.2e}: the "
                             "libraries do not load the same chain")


def race_robot(name: str, n: int, seed: int) -> dict:
    rel, base, tip = RACE[name]
    xml = trim_urdf(str(erd_dir() / rel), base, tip)
    ref = Reference(xml, tip)
    robot = optik.Robot.from_urdf(xml, base=base, tip=tip)
    if robot.joint_names != ref.joint_names:
        raise SystemExit(f"{name}: joint order differs: {robot.joint_names} vs "
                         f"{ref.joint_names}")
    rng = np.random.default_rng(seed)
    Q = rng.uniform(ref.lower, ref.upper, size=(n, ref.dof))
    starts = rng.uniform(ref.lower, ref.upper, size=(n, ref.dof))
    targets = [ref.fk(q) for q in Q]
    entrants = load_entrants(xml, base, tip, robot)
    check_fk(entrants, ref, Q[:5])
    rows = {}
    for e in entrants:
        t = time.perf_counter()
        rows[e.label] = {**run(e, ref, targets, starts), "peer": e.peer,
                         "wall_s": time.perf_counter() - t}
    peers = [k for k, v in rows.items() if v["peer"]]
    fastest = min(peers, key=lambda k: rows[k]["median_ms"]) if peers else None
    for v in rows.values():
        v["ratio"] = v["median_ms"] / rows[fastest]["median_ms"] if fastest else float("nan")
    return {"dof": ref.dof, "n": n, "rows": rows, "fastest_peer": fastest}


def print_robot(name: str, res: dict) -> None:
    rows, fastest = res["rows"], res["fastest_peer"]
    print(f"\n{name} ({res['dof']} dof, N = {res['n']}); ratio = median / median of the "
          f"fastest peer ({fastest or 'none'})")
    w = max(len(k) for k in rows)
    print(f"{'solver':{w}s} {'tight %':>8s} {'loose %':>8s} {'median ms':>10s} "
          f"{'p90 ms':>8s} {'ratio':>7s} {'claimed %':>10s}")
    for k, v in rows.items():
        print(f"{k:{w}s} {v['tight']:8.1f} {v['loose']:8.1f} {v['median_ms']:10.3f} "
              f"{v['p90_ms']:8.3f} {v['ratio']:7.2f} {v['claimed']:10.1f}")
    ours = {k: v for k, v in rows.items() if not v["peer"]}
    best = max(ours, key=lambda k: (ours[k]["tight"], -ours[k]["median_ms"]))
    b = ours[best]
    line = f"summary {name}: best optik row '{best}': {b['tight']:.1f} % tight, median " \
           f"{b['median_ms']:.3f} ms"
    if fastest:
        f = rows[fastest]
        line += f" = {b['ratio']:.1f}x the fastest peer ('{fastest}': {f['tight']:.1f} % " \
                f"tight, {f['median_ms']:.3f} ms)"
    print(line)
    if name in PEERS_MD and res["n"] >= 500:  # flag a peer far from PEERS.md's figures
        for k, (ref_tight, _) in zip(
                [k for k in rows if k.startswith("TRAC-IK")] + [k for k in rows
                                                                if k.startswith("RTB")],
                PEERS_MD[name], strict=False):
            if abs(rows[k]["tight"] - ref_tight) > 3:
                print(f"  note: {k} at {rows[k]['tight']:.1f} % tight, PEERS.md says "
                      f"{ref_tight:.1f} %")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="targets per robot (default 1000)")
    ap.add_argument("--robots", default=",".join(RACE), help="comma-separated, of: "
                    + ", ".join(RACE))
    ap.add_argument("--seed", type=int, default=0, help="seed of targets and starts")
    ap.add_argument("--quick", action="store_true", help="N = 50 (every robot and solver)")
    args = ap.parse_args(argv)
    n = 50 if args.quick else args.n
    names = [r.strip() for r in args.robots.split(",") if r.strip()]
    bad = [r for r in names if r not in RACE]
    if bad or n < 1:
        ap.error(f"unknown robot(s) {bad}; choose from {list(RACE)}" if bad else "--n >= 1")
    t0 = time.perf_counter()
    print(environment())
    out: dict = {"n": n, "seed": args.seed, "robots": {}}
    for name in names:
        res = race_robot(name, n, args.seed)
        out["robots"][name] = res
        print_robot(name, res)
    out["wall_s"] = time.perf_counter() - t0
    print(f"\ntotal {out['wall_s']:.1f} s")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
