"""The map as a chunked, resumable job: :func:`reach`, on local threads or on Ray.

The samples (``V * K``, in sample order) are cut into chunks of ``chunk_size``; chunk ``c``
is solved by one :func:`optik.solve_batch` call with its own seed, derived from the job's
``seed`` and ``c`` alone (:func:`chunk_seed`): the chunk's samples go to the batch in an
order drawn from that seed (so that each thread's share mixes cheap reachable samples with
costly unreachable ones, which cluster by voxel), and target ``i`` of the batch uses a seed
derived from it and ``i`` (the batch's own rule). So the map depends on the grid, the
sampling, the solver's options, ``seed`` and ``chunk_size`` -- never on how many workers
ran the chunks, on which machines, or in what order.

With ``out=``, each finished chunk is written at once to ``<out>.parts/chunk_NNNNNN.npz``
(written to a temporary name, then renamed: a killed job leaves whole chunks or none), next
to ``job.json``, the job's description; ``resume=True`` keeps the chunks of the same job and
solves only the others, so a job killed at any moment (even by SIGKILL) resumed gives the
map an uninterrupted run gives. When every chunk is done the map is written to ``out`` and
the parts are removed.

**Local** (default): the chunks one after the other, each batch on ``workers`` threads of
the compiled loop. **Ray** (``ray=True`` for the running or a new local cluster, or
``ray="ADDRESS"``; ``pip install "optik-ik[ray]"``): one Ray task per chunk (one CPU, one
thread each), at most two per CPU of the cluster in flight; the robot travels as its model
and each worker loads the compiled libraries from the on-disk cache (``OPTIK_CACHE_DIR``,
passed on to the workers; shared by the nodes of a cluster, or rebuilt on a node without it),
never as pickled code.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._version import __version__
from ..build._names import content_digest
from ..exceptions import InvalidInputError, InvalidOptionError
from ..solvers.api import solve_batch
from ..solvers.batch import check_workers
from ..solvers.options import boolean
from ..solvers.result import Status
from .map import STATUSES, ReachabilityMap
from .sampling import Grid, OrientationSampling

__all__ = ["DEFAULT_CHUNK", "chunk_seed", "limit_margin", "reach", "read_job", "robot_digest"]

FArr = NDArray[np.float64]
#: Samples per chunk by default (about 0.1-1 s of solving on one core).
DEFAULT_CHUNK = 20_000
_KINDS = ("pose", "position")
_UNREACHABLE = STATUSES.index(Status.UNREACHABLE.value)
_CODE = {s: i for i, s in enumerate(STATUSES)}


def chunk_seed(seed: int, chunk: int) -> int:
    """The seed of chunk ``chunk`` of a job seeded ``seed``: in ``[0, 2**63)``."""
    a, b = np.random.SeedSequence([int(seed), int(chunk)]).generate_state(2, np.uint32)
    return (int(a) << 31 ^ int(b)) % (2**63)


def robot_digest(robot: Any) -> str:
    """A content hash of the robot's kinematics: joints, frames, axes, offsets and limits."""
    m = robot.model
    parts = [m.base, ",".join(m.tips)]
    for j in m.joints:
        parts.append("|".join([j.name, j.kind, j.parent, j.child,
                               ",".join(repr(float(x)) for x in np.ravel(j.origin)),
                               ",".join(repr(float(x)) for x in np.ravel(j.axis)),
                               ",".join(repr(float(x)) for x in np.ravel(j.post)),
                               repr(float(j.lower)), repr(float(j.upper)), repr(j.mimic)]))
    return content_digest("\n".join(parts), digits=16)


def _workspace(robot: Any, frame: str | None, workspace: Any, resolution: float) -> Grid:
    if isinstance(workspace, Grid):
        return workspace
    if workspace is None:
        r = robot.reach(frame)
        if not math.isfinite(r):
            raise InvalidInputError("workspace: the robot's reach is unbounded (an unlimited "
                                    "prismatic joint); give workspace=(lower, upper)")
        return Grid.make([-r] * 3, [r] * 3, resolution)
    try:
        lo, hi = workspace
    except (TypeError, ValueError):
        raise InvalidInputError("workspace must be (lower (3,), upper (3,)) corners [m], a "
                                f"Grid or None, got {workspace!r:.80}") from None
    return Grid.make(lo, hi, resolution)


def _spec(robot: Any, frame: str | None, grid: Grid, sampling: OrientationSampling | None,
          solver: dict[str, Any], collision: dict[str, Any] | None, prefilter: bool,
          chunk_size: int, rows: str) -> dict[str, Any]:
    return {
        "robot": {"name": robot.name, "hash": robot_digest(robot), "base": robot.base,
                  "frame": frame or robot.tip, "joints": list(robot.joint_names),
                  "dof": robot.dof, "reach_bound": robot.reach(frame)},
        "grid": grid.to_dict(),
        "sampling": None if sampling is None else sampling.to_dict(),
        "kind": "position" if sampling is None else "pose",
        "solver": solver, "collision": collision, "prefilter": prefilter,
        "manipulability_rows": rows, "chunk_size": chunk_size,
        "optik_version": __version__,
    }


class _Job:
    """A job's fixed parts: what every chunk needs to build its targets and solve them."""

    def __init__(self, spec: dict[str, Any], collision_options: dict[str, Any]) -> None:
        self.spec = spec
        self.grid = Grid.from_dict(spec["grid"])
        self.sampling = (None if spec["sampling"] is None
                         else OrientationSampling.from_dict(spec["sampling"]))
        self.K = 1 if self.sampling is None else self.sampling.orientations
        self.total = self.grid.size * self.K
        self.chunk_size = int(spec["chunk_size"])
        self.n_chunks = max(1, -(-self.total // self.chunk_size))
        self.collision_options = collision_options
        self._R: FArr | None = None

    def rotations(self) -> FArr:
        if self._R is None:
            self._R = np.eye(3)[None] if self.sampling is None else self.sampling.rotations()
        return self._R

    def chunk_range(self, c: int) -> tuple[int, int]:
        a = c * self.chunk_size
        return a, min(self.total, a + self.chunk_size)

    def solve(self, robot: Any, c: int, workers: int | None) -> dict[str, NDArray[Any]]:
        """Chunk ``c``: its samples' outcomes (the arrays of a chunk file)."""
        a, b = self.chunk_range(c)
        s = np.arange(a, b)
        v, o = s // self.K, s % self.K
        nx, ny, nz = self.grid.shape
        ijk = np.unravel_index(v, (nx, ny, nz))
        pos = np.stack([self.grid.axis_centres(ax)[ijk[ax]] for ax in range(3)], axis=1)
        spec, n, dof = self.spec, b - a, robot.dof
        solver = spec["solver"]
        frame = spec["robot"]["frame"]
        todo = np.ones(n, dtype=bool)
        if spec["prefilter"]:  # beyond the reach bound: proven unreachable, not solved
            todo = np.linalg.norm(pos, axis=1) <= spec["robot"]["reach_bound"] + solver["tol"]
        out = {"reachable": np.zeros(n, dtype=bool), "solved": todo.copy(),
               "status": np.full(n, _UNREACHABLE, dtype=np.int8),
               "position_error": np.full(n, np.nan), "orientation_error": np.full(n, np.nan),
               "q": np.full((n, dof), np.nan), "manipulability": np.full(n, np.nan),
               "limit_margin": np.full(n, np.nan), "solve_time": np.zeros(1)}
        if self.collision_options:
            out["min_distance"] = np.full(n, np.nan)
        idx = np.flatnonzero(todo)
        if not len(idx):
            return out
        seed = chunk_seed(solver["seed"], c)
        # the batch in a seeded order: the threads' slices of the batch then mix reachable
        # (cheap) and unreachable (every start used) samples, which cluster by voxel
        idx = idx[np.random.default_rng(seed).permutation(len(idx))]
        if self.sampling is None:
            targets = np.ascontiguousarray(pos[idx])
        else:
            targets = np.zeros((len(idx), 4, 4))
            targets[:, :3, :3] = self.rotations()[o[idx]]
            targets[:, :3, 3] = pos[idx]
            targets[:, 3, 3] = 1.0
        res = solve_batch(robot, targets, method="lm", workers=workers, frame=frame,
                          tol=solver["tol"], tol_angle=solver["tol_angle"],
                          restarts=solver["restarts"], max_iter=solver["max_iter"],
                          seed=seed, **self.collision_options)
        out["solve_time"][0] = res.time
        out["reachable"][idx] = res.success
        out["status"][idx] = [_CODE[st.value if isinstance(st, Status) else str(st)]
                              for st in res.status]
        out["position_error"][idx] = res.position_error
        out["orientation_error"][idx] = res.orientation_error
        out["q"][idx] = res.q
        rows: Any = spec["manipulability_rows"]
        out["manipulability"][idx] = robot.manipulability(res.q, frame, rows=rows)
        out["limit_margin"][idx] = limit_margin(robot, res.q)
        if self.collision_options and res.min_distance is not None:
            out["min_distance"][idx] = res.min_distance
        return out


def limit_margin(robot: Any, q: ArrayLike) -> FArr:
    """(N,) the smallest distance of a joint to its nearer limit over half its range.

    1 with every limited joint at mid-range, 0 with one at a limit, negative beyond;
    joints without both limits do not count (1 when none has both).
    """
    qa = np.atleast_2d(np.asarray(q, dtype=float))
    lo, hi = robot.lower, robot.upper
    lim = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    if not lim.any():
        return np.ones(len(qa))
    half = 0.5 * (hi[lim] - lo[lim])
    d = np.minimum(qa[:, lim] - lo[lim], hi[lim] - qa[:, lim]) / half
    return np.asarray(d.min(axis=1))


# ---------------------------------------------------------------------------- chunk files
def _parts(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _chunk_file(parts: Path, c: int) -> Path:
    return parts / f"chunk_{c:06d}.npz"


def _write_chunk(parts: Path, c: int, data: dict[str, NDArray[Any]]) -> None:
    path = _chunk_file(parts, c)
    tmp = parts / f".chunk_{c:06d}.{os.getpid()}.tmp.npz"
    try:
        np.savez(tmp, **data)  # type: ignore[arg-type]
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _read_chunk(parts: Path, c: int) -> dict[str, NDArray[Any]] | None:
    try:
        with np.load(_chunk_file(parts, c), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError):  # absent (or unreadable: solved again)
        return None


def _differences(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    keys = sorted(set(a) | set(b))
    out = []
    for k in keys:
        if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
            out += _differences(a[k], b[k], f"{prefix}{k}.")
        elif a.get(k) != b.get(k):
            out.append(f"{prefix}{k}: {a.get(k)!r} (finished chunks) vs {b.get(k)!r}")
    return out


def read_job(out: str | os.PathLike) -> dict[str, Any]:
    """The description of the unfinished job writing ``out`` (its ``job.json``).

    Raises:
        InvalidInputError: No unfinished job writes there.
    """
    f = _parts(Path(out)) / "job.json"
    try:
        return dict(json.loads(f.read_text()))
    except (OSError, ValueError):
        raise InvalidInputError(f"no unfinished job writes {out} ({f} is missing or "
                                "unreadable): nothing to resume") from None


# ---------------------------------------------------------------------------- runners
def _run_local(job: _Job, robot: Any, pending: list[int], workers: int | None
               ) -> Iterator[tuple[int, dict[str, NDArray[Any]]]]:
    for c in pending:
        yield c, job.solve(robot, c, workers)


def _ray_chunk(job: _Job, robot: Any, c: int) -> dict[str, NDArray[Any]]:
    """One chunk in a Ray worker (one thread: the task holds one CPU)."""
    return job.solve(robot, c, 1)


def _run_ray(job: _Job, robot: Any, pending: list[int], address: str | bool
             ) -> Iterator[tuple[int, dict[str, NDArray[Any]]]]:
    try:
        import ray
    except ImportError:
        raise InvalidOptionError("ray= needs Ray: pip install 'optik-ik[ray]'",
                                 option="ray") from None
    env = {k: os.environ[k] for k in ("OPTIK_CACHE_DIR", "OPTIK_COMPILE") if k in os.environ}
    started = False
    if not ray.is_initialized():
        ray.init(address=None if address is True else str(address),
                 runtime_env={"env_vars": env} if env else None,
                 include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1)(_ray_chunk)
        robot_ref, job_ref = ray.put(robot), ray.put(job)
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        todo = list(pending)
        flight: dict[Any, int] = {}
        while todo or flight:
            while todo and len(flight) < 2 * cpus:
                c = todo.pop(0)
                flight[task.remote(job_ref, robot_ref, c)] = c
            done, _ = ray.wait(list(flight), num_returns=1)
            for ref in done:
                yield flight.pop(ref), ray.get(ref)
    finally:
        if started:
            ray.shutdown()


def _progress(total: int, done: int, show: bool | None) -> Any:
    import sys

    from tqdm.auto import tqdm

    disable = not (sys.stderr.isatty() if show is None else show)
    return tqdm(total=total, initial=done, unit="solve", unit_scale=True, desc="optik reach",
                disable=disable, smoothing=0.1)


# ---------------------------------------------------------------------------- reach
def reach(robot: Any, workspace: Any = None, *, resolution: float = 0.1,
          orientations: int = 50, rolls: int = 1, kind: str = "pose", seed: int = 0,
          frame: str | None = None, restarts: int = 20, max_iter: int = 20,
          tol: float = 1e-6, tol_angle: float = 1e-5, scene: Any = None,
          margin: float = 0.0, self_collision: bool | None = None, prefilter: bool = True,
          manipulability_rows: str | None = None, chunk_size: int = DEFAULT_CHUNK,
          workers: int | None = None, ray: str | bool | None = None,
          out: str | os.PathLike | None = None, resume: bool = False,
          progress: bool | None = None, note: dict[str, Any] | None = None
          ) -> ReachabilityMap:
    """A reachability (capability) map: IK of every voxel x orientation sample.

    For each voxel centre of a grid over ``workspace`` and each orientation of a seeded
    sampling (:mod:`optik.reachability.sampling`: Fibonacci sphere directions x roll angles),
    the compiled ``lm`` loop of :func:`optik.solve_batch` solves for ``frame``; each sample
    records the outcome, the answer and its quality (manipulability, joint-limit margin and,
    with a ``scene``, the clearance), each voxel its reachability index (the fraction of
    orientations reached, Zacharias et al. 2007). The work runs as a chunked, resumable job
    (:mod:`optik.reachability.job`), locally or on Ray, with the same map either way.

    Args:
        robot: The robot (:class:`optik.Robot`).
        workspace: ``(lower, upper)``: the box's corners in the base frame [m] (an axis
            with ``lower == upper``: one layer on that coordinate, e.g. a planar arm's
            plane); a :class:`~optik.reachability.Grid`; ``None``: the cube of half-edge
            ``robot.reach(frame)``.
        resolution: The voxels' edge [m].
        orientations: Orientations per voxel (``kind="pose"``).
        rolls: Turns about each approach direction (it divides ``orientations``).
        kind: ``"pose"`` (position and orientation) or ``"position"`` (one sample per
            voxel, the orientation free).
        seed: Seeds the orientation sampling and the solver's random starts.
        frame: The frame that reaches (default: the tip).
        restarts: Random starts after the first, per sample (the ``lm`` option; fewer than
            :func:`optik.solve`'s 500, for a map is mostly spent on what cannot be reached).
        max_iter: Steps per start.
        tol: Position tolerance of success [m].
        tol_angle: Rotation tolerance of success [rad].
        scene: Obstacles (:class:`optik.Scene`): a sample is then reached only with the
            answer ``margin`` clear of them (and of itself, unless ``self_collision=False``).
        margin: The clearance [m] with a scene.
        self_collision: Check the robot's self pairs (``None``: with a scene).
        prefilter: Mark voxels farther from the base origin than the reach bound
            (:meth:`optik.Robot.reach`) ``unreachable`` without solving (proven).
        manipulability_rows: The Jacobian rows of the manipulability (default ``"all"``
            for poses, ``"position"`` for positions; see :meth:`optik.Robot.manipulability`).
        chunk_size: Samples per chunk (with ``seed``, it fixes the random starts).
        workers: Threads of each local batch (default: every core); not used on Ray.
        ray: ``None``/``False``: local; ``True``: on Ray (the running cluster, or a new
            local one); an address (``"auto"``, ``"ray://host:10001"``): that cluster.
        out: Write the map there (``.parquet`` or ``.npz``), chunk by chunk through
            ``<out>.parts/`` (the job is then resumable).
        resume: Keep the finished chunks of the same job in ``<out>.parts/`` (a job with
            other settings there is an error); ``False`` starts afresh.
        progress: A progress bar on standard error (default: when it is a terminal).
        note: JSON-ready data recorded in the job and the map's metadata (``meta["note"]``;
            ``optik reach`` records how the robot was named there, to resume).

    Returns:
        The :class:`~optik.reachability.ReachabilityMap`.

    Raises:
        InvalidInputError: A bad workspace or resolution, or ``resume`` over another job.
        InvalidOptionError: A bad option (kind, counts, a solver option, ``ray`` without
            Ray, an ``out`` that is not ``.parquet``/``.npz``, Parquet without pyarrow).
    """
    from ..robot import Robot

    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be an optik.Robot, got {type(robot).__name__}")
    if not isinstance(kind, str) or kind not in _KINDS:
        raise InvalidOptionError(f"kind must be one of {list(_KINDS)}, got {kind!r:.60}",
                                 option="kind", valid=list(_KINDS))
    prefilter, resume = boolean("prefilter", prefilter), boolean("resume", resume)
    if progress is not None:
        progress = boolean("progress", progress)
    if self_collision is not None:
        self_collision = boolean("self_collision", self_collision)
    if frame is not None:
        robot.model.check_frame(frame)
    elif robot.tip is None:
        raise InvalidOptionError(f"robot {robot.name!r} has several end frames "
                                 f"{list(robot.tips)}: choose one with frame=",
                                 option="frame", valid=list(robot.tips))
    workers = check_workers(workers)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise InvalidOptionError(f"chunk_size must be an integer >= 1, got {chunk_size!r}",
                                 option="chunk_size")
    rows: Any = manipulability_rows or ("all" if kind == "pose" else "position")
    robot.manipulability(robot.configurations["middle"], frame, rows=rows)  # checks rows
    grid = _workspace(robot, frame, workspace, resolution)
    sampling = OrientationSampling.make(orientations, rolls, seed) if kind == "pose" else None
    solver = {"method": "lm", "tol": tol, "tol_angle": tol_angle, "restarts": restarts,
              "max_iter": max_iter, "seed": seed}
    copts: dict[str, Any] = {}
    if scene is not None or self_collision:
        copts = {"scene": scene, "margin": margin, "self_collision": self_collision}
    collision = None if not copts else {"scene": repr(scene), "margin": margin,
                                        "self_collision": self_collision}
    spec = _spec(robot, frame, grid, sampling, solver, collision, bool(prefilter),
                 chunk_size, rows)
    if note is not None:
        try:
            spec["note"] = json.loads(json.dumps(note))
        except (TypeError, ValueError):
            raise InvalidOptionError("note must be JSON-ready data (dict, list, str, "
                                     "numbers)", option="note") from None
    # the solver's options checked once, before any chunk (a bad one fails here)
    solve_batch(robot, np.empty((0, 3)), method="lm", frame=frame, tol=tol,
                tol_angle=tol_angle, restarts=restarts, max_iter=max_iter, seed=seed)
    if ray is not None and not isinstance(ray, bool | str):
        raise InvalidOptionError(f"ray must be None, True or a cluster address (a string), "
                                 f"got {ray!r:.60}", option="ray")
    if resume and out is None:
        raise InvalidOptionError("resume=True needs out= (the file the interrupted job "
                                 "writes)", option="resume")
    out_path = Path(out) if out is not None else None
    if out_path is not None:
        from .map import _suffix

        _suffix(out_path)
    job = _Job(spec, copts)
    t0 = time.perf_counter()
    chunks: dict[int, dict[str, NDArray[Any]]] = {}
    parts = _parts(out_path) if out_path is not None else None
    if parts is not None:
        chunks = _prepare_parts(parts, spec, job, resume)
    pending = [c for c in range(job.n_chunks) if c not in chunks]
    done_samples = sum(len(d["reachable"]) for d in chunks.values())
    runner = (_run_local(job, robot, pending, workers) if not ray
              else _run_ray(job, robot, pending, ray))
    with _progress(job.total, done_samples, progress) as bar:
        for c, data in runner:
            if parts is not None:
                _write_chunk(parts, c, data)
            chunks[c] = data
            bar.update(len(data["reachable"]))
    rmap = _assemble(job, chunks, spec)
    rmap.meta["elapsed"] = time.perf_counter() - t0
    rmap.meta["resumed_chunks"] = job.n_chunks - len(pending)
    rmap.meta["runner"] = "ray" if ray else "local"
    if out_path is not None and parts is not None:
        rmap.save(out_path)
        shutil.rmtree(parts, ignore_errors=True)
    return rmap


def _prepare_parts(parts: Path, spec: dict[str, Any], job: _Job, resume: bool
                   ) -> dict[int, dict[str, NDArray[Any]]]:
    """The finished chunks to keep (``resume``), after checking they are of this job."""
    chunks: dict[int, dict[str, NDArray[Any]]] = {}
    jf = parts / "job.json"
    if resume and jf.is_file():
        old = json.loads(jf.read_text())
        diff = _differences(old, spec)
        if diff:
            raise InvalidInputError(f"resume: {parts} holds chunks of another job: "
                                    + "; ".join(diff[:5]))
        for stale in parts.glob(".chunk_*.tmp.npz"):  # a write cut short by the kill
            stale.unlink(missing_ok=True)
        for c in range(job.n_chunks):
            d = _read_chunk(parts, c)
            if d is not None:
                chunks[c] = d
    else:
        shutil.rmtree(parts, ignore_errors=True)
    parts.mkdir(parents=True, exist_ok=True)
    tmp = parts / f".job.{os.getpid()}.json"
    tmp.write_text(json.dumps(spec, indent=1))
    os.replace(tmp, jf)
    return chunks


def _assemble(job: _Job, chunks: dict[int, dict[str, NDArray[Any]]],
              spec: dict[str, Any]) -> ReachabilityMap:
    V, K = job.grid.size, job.K
    order = [chunks[c] for c in range(job.n_chunks)]

    def cat(name: str) -> NDArray[Any]:
        return np.concatenate([d[name] for d in order])

    dof = int(spec["robot"]["dof"])
    solve_time = float(sum(float(d["solve_time"][0]) for d in order))
    solved = cat("solved")
    meta = {**spec, "solve_time": solve_time, "solves": int(solved.sum()),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    return ReachabilityMap(
        job.grid, job.sampling, list(spec["robot"]["joints"]),
        cat("reachable").reshape(V, K), solved.reshape(V, K),
        cat("status").astype(np.int8).reshape(V, K), cat("position_error").reshape(V, K),
        cat("orientation_error").reshape(V, K), cat("q").reshape(V, K, dof),
        cat("manipulability").reshape(V, K), cat("limit_margin").reshape(V, K),
        cat("min_distance").reshape(V, K) if "min_distance" in order[0] else None, meta)
