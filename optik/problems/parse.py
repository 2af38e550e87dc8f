"""Parse: a problem file (TOML) -> a checked :class:`~optik.problems.spec.ProblemSpec`.

The first step of the pipeline (:mod:`optik.problems`). :func:`load_problem` reads and checks
a file completely before anything runs: every error names the file, the key and what is
valid (:class:`ProblemFileError`). The solvers are checked through the method registry
(:func:`optik.solvers.get`, each method's :class:`~optik.solvers.OptionSpec`), the plugin
options a file may set through an allow-list (:mod:`optik._file_options`), the robot through
:func:`optik.robots.load` / :meth:`optik.Robot.from_urdf`, the constraints, tasks and limits
through their own constructors, and every size (targets, starts, control steps, grid points)
against a bound before anything is allocated.

Two kinds of problem:

* ``"ik"`` (default): every solver runs on every (target, start) pair with
  :func:`optik.solve` (or :func:`optik.solve_all` with ``all = true``);
* ``"tracking"``: a trajectory (circle, line or constant target) followed at a fixed period
  by the lecture schemes of :mod:`optik.clik` (``"clik_pinv"``, ``"clik_transpose"``,
  ``"online_newton"``) and the per-step QP (``"qp"``, ``optik.DiffIK``), all in the same
  loop, :func:`optik.clik.track`.
"""

from __future__ import annotations

import inspect
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import _file_options
from .. import constraints as _constraints
from .. import geometry as _geometry
from .. import registries as _registries
from .. import robots as _robots
from .. import tasks as _tasks
from ..collision import CollisionCheck, Scene
from ..exceptions import (
    FrameNotFoundError,
    GeometryError,
    NoCollisionGeometryError,
    OptikError,
    SolverNotFoundError,
    SRDFError,
)
from ..geometry import Shape
from ..limits import CollisionLimit
from ..robot import Robot
from ..solvers import registry
from ..solvers.collision import COLLISION_KEYS, enforcing_methods
from ..solvers.differential import DiffIK
from ..spatial import matrix_from_rpy
from .files import problems_dir, shipped_problems
from .spec import (
    KINDS,
    MAX_GRID,
    MAX_RUNS,
    MAX_STEPS,
    NAME_PATTERN,
    TARGET_KINDS,
    TRAJECTORY_TARGETS,
    TRAJECTORY_TYPES,
    Check,
    FArr,
    ProblemFileError,
    ProblemSpec,
    Run,
    SolverConfig,
    Trajectory,
    make_scheme,
    safe_name,
    tracking_scheme,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "SCHEME_OPTIONS",
    "TRACKING_METHODS",
    "load_problem",
    "problem_from_dict",
    "read_problem_data",
    "resolve_path",
]

#: The shortest control period a tracking problem may ask for [s] (1 MHz).
MIN_PERIOD = 1e-6


def resolve_path(name: str | os.PathLike) -> Path:
    """A problem file: a path, or the name of a shipped problem (``"tour"``).

    Raises:
        ProblemFileError: Neither a file nor a shipped problem (lists the shipped ones).
    """
    p = Path(name)
    if p.is_file():
        return p
    d = problems_dir()
    if d is not None and p.suffix in ("", ".toml") and len(p.parts) == 1:
        cand = d / (p.stem + ".toml")
        if cand.is_file():
            return cand
    shipped = [s.stem for s in shipped_problems()]
    raise ProblemFileError(str(name), "", "no such file, nor a shipped problem",
                           valid=shipped)


# ---------------------------------------------------------------------------- reading
_TYPE_NAMES = {str: "a string", bool: "true or false", int: "an integer",
               float: "a number", dict: "a table", list: "an array"}


class _Reader:
    """Typed access to one table of the file, every error naming file and key."""

    def __init__(self, file: str, table: Mapping[str, Any], prefix: str,
                 allowed: Sequence[str]) -> None:
        self.file = file
        self.table = table
        self.prefix = prefix
        unknown = [k for k in table if k not in allowed]
        if unknown:
            raise ProblemFileError(file, self.key(unknown[0]), "unknown key",
                                   valid=sorted(allowed))

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, message: str, valid: Sequence[str] = ()) -> ProblemFileError:
        return ProblemFileError(self.file, self.key(name), message, valid)

    def has(self, name: str) -> bool:
        return name in self.table

    def get(self, name: str, kind: type, default: Any = None, *, required: bool = False
            ) -> Any:
        if name not in self.table:
            if required:
                raise self.error(name, "required key is missing")
            return default
        v = self.table[name]
        ok = isinstance(v, kind) and not (kind in (int, float) and isinstance(v, bool))
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            ok, v = True, float(v)
        if not ok:
            raise self.error(name, f"must be {_TYPE_NAMES.get(kind, kind.__name__)}, "
                                   f"got {_describe(v)}")
        return v

    def number(self, name: str, default: float | None = None, *, positive: bool = True,
               required: bool = False) -> Any:
        v = self.get(name, float, default, required=required)
        if v is not None and (not math.isfinite(v) or (positive and v <= 0)):
            raise self.error(name, f"must be a finite number{' > 0' if positive else ''}, "
                                   f"got {v!r}")
        return v

    def count(self, name: str, default: int | None = None, *, minimum: int = 1,
              maximum: int | None = None, what: str = "") -> Any:
        v = self.get(name, int, default)
        if v is not None and v < minimum:
            raise self.error(name, f"must be an integer >= {minimum}, got {v!r}")
        if v is not None and maximum is not None and v > maximum:
            raise self.error(name, f"must be at most {maximum:,}{what}, got {v:,}")
        return v

    def line(self, name: str, default: str | None = None) -> Any:
        """A one-line text: no line break or other control character (it is a table cell)."""
        v = self.get(name, str, default)
        if v is not None and any(not c.isprintable() for c in v):
            raise self.error(name, f"must be one line of printable text, got {v!r:.60}")
        return v

    def choice(self, name: str, values: Sequence[str], default: str | None = None) -> Any:
        v = self.get(name, str, default)
        if v is not None and v not in values:
            raise self.error(name, f"unknown value {v!r}", valid=values)
        return v

    def array(self, name: str, *, ndim: int, size: int | None = None,
              default: Any = None, required: bool = False) -> Any:
        if name not in self.table:
            if required:
                raise self.error(name, "required key is missing")
            return default
        return _array(self.file, self.key(name), self.table[name], ndim=ndim, size=size)

    def tables(self, name: str) -> list[Mapping[str, Any]]:
        """An array of tables (``[[name]]``), each checked to be a table."""
        v = self.get(name, list, [])
        for i, t in enumerate(v):
            if not isinstance(t, dict):
                raise ProblemFileError(self.file, f"{self.key(name)}[{i}]",
                                       f"must be a table, got {_describe(t)}")
        return v


def _describe(v: Any) -> str:
    for t, n in ((bool, "a boolean"), (str, "a string"), (int, "an integer"),
                 (float, "a number"), (dict, "a table"), (list, "an array")):
        if isinstance(v, t):
            return f"{n} ({v!r:.40})"
    return type(v).__name__


def _array(file: str, key: str, v: Any, *, ndim: int, size: int | None = None) -> FArr:
    shape = {1: "an array of numbers", 2: "an array of arrays of numbers",
             3: "an array of matrices"}[ndim]
    try:
        if isinstance(v, bool) or not isinstance(v, list):
            raise TypeError
        a = np.asarray(v, dtype=float)
        if a.dtype == object or any(isinstance(x, bool) for x in np.ravel(np.asarray(v,
                                                                                  dtype=object))):
            raise TypeError
    except (TypeError, ValueError):
        raise ProblemFileError(file, key, f"must be {shape}, got {_describe(v)}") from None
    if a.ndim != ndim or (ndim > 1 and a.size == 0):
        raise ProblemFileError(file, key, f"must be {shape} (rectangular), got shape {a.shape}")
    if size is not None and a.shape[-1] != size:
        raise ProblemFileError(file, key, f"each entry must have {size} numbers, got "
                                          f"{a.shape[-1]}")
    if not np.all(np.isfinite(a)):
        raise ProblemFileError(file, key, "must hold finite numbers only")
    return a


_TOP = ("name", "description", "kind", "robot", "targets", "starts", "solvers", "constraints",
        "check", "plot", "tasks", "limits", "trajectory", "scene")


def load_problem(path: str | os.PathLike, *, text: str | None = None) -> ProblemSpec:
    """Read and check a problem file (:func:`optik.load_problem` also gives it ``solve``).

    Args:
        path: The TOML file, or the name of a shipped problem (``"tour"``).
        text: The file's content (then ``path`` only names it in messages and is the base of
            relative URDF paths).

    Returns:
        The :class:`~optik.problems.spec.ProblemSpec`.

    Raises:
        ProblemFileError: Malformed file; the message names the file, the key and what is
            valid (unknown key, wrong type, unknown method / backend / robot / option, a
            size beyond its bound).
    """
    if text is None:
        p = resolve_path(path)
        file = str(p)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ProblemFileError(file, "", f"cannot be read ({exc})") from None
    else:
        p = Path(path)
        file = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemFileError(file, "", f"is not valid TOML: {exc}") from None
    return _build(file, p.parent, p.stem, data)


def problem_from_dict(data: Mapping[str, Any], *, source: str | os.PathLike = "<dict>"
                      ) -> ProblemSpec:
    """A problem from the parsed content of a file (same checks as :func:`load_problem`).

    Args:
        data: The TOML document as Python objects.
        source: Names it in messages; its folder is the base of relative URDF paths.
    """
    p = Path(source)
    return _build(str(source), p.parent, p.stem, data)


def read_problem_data(path: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """``(file, content)`` of a problem file, parsed but not checked."""
    p = resolve_path(path)
    try:
        return p, tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ProblemFileError(str(p), "", f"cannot be read as TOML ({exc})") from None


def _build(file: str, base_dir: Path, stem: str, data: Mapping[str, Any]) -> ProblemSpec:
    top = _Reader(file, data, "", _TOP)
    name = top.get("name", str, safe_name(stem))
    if not NAME_PATTERN.fullmatch(name):
        raise top.error("name", f"invalid problem name {name!r}: it names the report's rows "
                                "and figure files, so it takes 1-100 letters, digits and "
                                "'_', '-', '+', '.', starting with a letter or digit (no "
                                "path separators)")
    description = top.line("description", "")
    kind = top.choice("kind", KINDS, "ik")
    scene_table = top.get("scene", dict, None)
    allow = _scene_allow(file, scene_table) if scene_table is not None else []
    robot, robot_spec = _robot(file, base_dir, top.get("robot", dict, required=True), allow)
    scene, margin, own = _scene(file, base_dir, scene_table, robot)
    collision = None if scene_table is None else CollisionCheck(robot, scene,
                                                                self_collision=own,
                                                                margin=margin)
    check = _check(file, top.get("check", dict, {}))
    plot_table = top.get("plot", dict, {})
    cons = tuple(_objects(file, top, "constraints", _constraint_types(), robot))
    if kind == "tracking":
        for k in ("targets", "starts"):
            if top.has(k):
                raise top.error(k, "a tracking problem takes [trajectory], not [targets] / "
                                   "[starts]", valid=["trajectory", "tasks", "limits"])
        traj = _trajectory(file, top.get("trajectory", dict, required=True), robot)
        tasks = _objects(file, top, "tasks", _task_types(), robot, start=traj.start)
        frames = [t for t in tasks if isinstance(t, _tasks.FrameTask)]
        if len(frames) > 1:
            raise top.error("tasks", "a tracking problem takes at most one FrameTask (it "
                                     "follows the trajectory; its gain is the QP's)",
                            valid=list(_task_types()))
        if frames and traj.frame is None and frames[0].frame is not None:
            traj = replace(traj, frame=frames[0].frame)
        given = {} if collision is None else {  # a CollisionLimit keeps the [scene]
            "scene": collision.scene, "margin": collision.margin,
            "self_collision": collision.self_collision}
        lims = _objects(file, top, "limits", _limit_types(), robot, defaults=given) \
            if top.has("limits") else None
        enforced = any(isinstance(x, CollisionLimit) for x in lims or ())
        solvers = _solvers(file, top, kind, frame=None, constraints=(), trajectory=traj,
                           collision=collision, enforced=enforced)
        plot = _plot(file, plot_table, robot=robot, kind=kind, target_kind=traj.target)
        problem = ProblemSpec(name, description, kind, robot, robot_spec, [], traj.target,
                              traj.frame, solvers, cons, check, plot, tasks, lims, traj, file,
                              collision=collision)
        _check_schemes(file, problem)
        return problem
    for k in ("trajectory", "tasks", "limits"):
        if top.has(k):
            raise top.error(k, "only a tracking problem (kind = \"tracking\") takes this; an "
                               "IK problem sets its task per solver (options task, weights)",
                            valid=[k for k in _TOP if k not in ("trajectory", "tasks",
                                                                 "limits")])
    runs, target_kind, frame = _runs(file, top.get("targets", dict, required=True),
                                     top.get("starts", dict, None), robot, collision)
    solvers = _solvers(file, top, kind, frame=frame, constraints=cons, collision=collision)
    plot = _plot(file, plot_table, robot=robot, kind=kind, target_kind=target_kind)
    return ProblemSpec(name, description, kind, robot, robot_spec, runs, target_kind, frame,
                       solvers, cons, check, plot, source=file, collision=collision)


_ROBOT_CACHE: dict[tuple, Robot] = {}


#: How a problem file names a file of the example-robot-data package (``robot.urdf``,
#: ``robot.srdf``): this prefix, then the path below its ``robots/`` folder.
ERD_PREFIX = "example-robot-data:"


def _file(r: _Reader, name: str, base_dir: Path, *, required: bool = False) -> Path | None:
    """A file the problem names: relative to the problem's folder, or in example-robot-data."""
    text = r.get(name, str, required=required)
    if text is None:
        return None
    if text.startswith(ERD_PREFIX):
        try:
            return Path(_robots.example_robot_data(text[len(ERD_PREFIX):]))
        except OptikError as exc:
            raise r.error(name, str(exc)) from None
    path = Path(text)
    if not path.is_absolute():
        path = base_dir / path
    if not path.is_file():
        raise r.error(name, f"no such file: {path} (a path relative to the problem file, or "
                            f"{ERD_PREFIX}<path> for a file of example-robot-data)")
    return path


def _robot(file: str, base_dir: Path, table: Mapping[str, Any],
           allow: Sequence[tuple[str, str]] = ()) -> tuple[Robot, str]:
    r = _Reader(file, table, "robot", ("name", "params", "urdf", "base", "tip", "srdf",
                                       "package_dirs", "fixed_joints"))
    if r.has("name") == r.has("urdf"):
        raise r.error("name", "give exactly one of robot.name (built-in) and robot.urdf "
                              "(a file)", valid=_robots.names())
    if r.has("name"):
        name = r.get("name", str)
        for k in ("base", "tip", "srdf", "package_dirs", "fixed_joints"):
            if r.has(k):
                raise r.error(k, f"only a URDF robot takes {k}", valid=["name", "params"])
        params = r.get("params", dict, {})
        for k, v in params.items():
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ProblemFileError(file, f"robot.params.{k}", f"must be a number, got "
                                                                  f"{_describe(v)}")
        key = (name, tuple(sorted(params.items())))
        if key not in _ROBOT_CACHE:
            try:
                _ROBOT_CACHE[key] = _robots.load(name, **params)
            except OptikError as exc:
                valid = getattr(exc, "names", None) or getattr(exc, "valid", None) or ()
                opt = getattr(exc, "option", "")
                k = f"params.{opt}" if opt else ("name" if getattr(exc, "names", None)
                                                 else "params")
                raise r.error(k, str(exc), valid=valid) from None
        spec = name + (f"({', '.join(f'{k}={v}' for k, v in params.items())})" if params
                       else "")
        if allow:
            raise ProblemFileError(file, "scene.allow", "a built-in robot has no collision "
                                   "geometry; collision avoidance needs a robot.urdf with "
                                   "<collision> elements")
        return _ROBOT_CACHE[key], spec
    if r.has("params"):
        raise r.error("params", "only a built-in robot takes params", valid=["urdf", "base",
                                                                              "tip"])
    urdf = _file(r, "urdf", base_dir, required=True)
    assert urdf is not None
    base = r.get("base", str)
    tip = r.get("tip", str)
    srdf = _file(r, "srdf", base_dir)
    dirs: list[str] = []
    for i, d in enumerate(r.get("package_dirs", list, [])):
        if not isinstance(d, str):
            raise ProblemFileError(file, f"robot.package_dirs[{i}]", f"must be a folder (a "
                                   f"string), got {_describe(d)}")
        dp = Path(d) if Path(d).is_absolute() else base_dir / d
        if not dp.is_dir():
            raise ProblemFileError(file, f"robot.package_dirs[{i}]", f"no such folder: {dp}")
        dirs.append(str(dp))
    fixed = r.get("fixed_joints", dict, None)
    if fixed is not None:
        for k, v in fixed.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ProblemFileError(file, f"robot.fixed_joints.{k}", f"must be a finite "
                                       f"number [rad] or [m], got {_describe(v)}")
        fixed = {k: float(v) for k, v in fixed.items()}
    ukey: tuple = (str(urdf.resolve()), base, tip, str(srdf.resolve()) if srdf else None,
                   tuple(dirs) if r.has("package_dirs") else None,
                   tuple(sorted(fixed.items())) if fixed is not None else None, tuple(allow))
    if ukey not in _ROBOT_CACHE:
        try:
            robot = Robot.from_urdf(urdf, base, tip, srdf=srdf,
                                    package_dirs=dirs if r.has("package_dirs") else None,
                                    fixed_joints=fixed)
        except GeometryError as exc:  # collision geometry: the SRDF, a mesh, a held joint
            where = ("srdf" if isinstance(exc, SRDFError) else
                     "fixed_joints" if "fixed_joints" in exc.field else
                     "package_dirs" if r.has("package_dirs") and "Mesh" in exc.field else
                     "urdf")
            raise r.error(where, str(exc), valid=_valid(exc)) from None
        except OptikError as exc:
            raise r.error("urdf", str(exc), valid=getattr(exc, "frames", ())) from None
        if allow:
            try:
                robot.collision.allow(list(allow), reason="problem file")
            except GeometryError as exc:
                m = re.match(r"allow\[(\d+)\](\[\d\])?", exc.field)
                k = f"scene.allow[{m.group(1)}]" if m else "scene.allow"
                raise ProblemFileError(file, k, str(exc), valid=_valid(exc)) from None
        _ROBOT_CACHE[ukey] = robot
    return _ROBOT_CACHE[ukey], f"urdf:{urdf.name}"


def _valid(exc: Exception) -> Sequence[str]:
    v = getattr(exc, "valid", ())
    return [] if isinstance(v, str) else list(v or ())


#: The kinds of ``[[scene.objects]]`` and the keys each takes besides ``type``, ``name``,
#: ``allow`` and its pose (``position`` and ``rpy``, or ``pose``).
SCENE_OBJECTS: dict[str, tuple[str, ...]] = {
    "box": ("size",),
    "sphere": ("radius",),
    "capsule": ("radius", "length"),
    "cylinder": ("radius", "length"),
    "plane": ("normal", "offset"),
    "mesh": ("path", "scale", "convex"),
}
_SCENE_KEYS = ("objects", "margin", "self_collision", "allow")
_POSE_KEYS = ("position", "rpy", "pose")


def _scene_allow(file: str, table: Mapping[str, Any]) -> list[tuple[str, str]]:
    """``scene.allow``: extra self pairs the robot may touch, ``[[link, link], ...]``."""
    v = table.get("allow", [])
    if not isinstance(v, list):
        raise ProblemFileError(file, "scene.allow", f"must be an array of [link, link] pairs, "
                                                    f"got {_describe(v)}")
    out = []
    for i, pair in enumerate(v):
        if not (isinstance(pair, list) and len(pair) == 2
                and all(isinstance(x, str) and x for x in pair)):
            raise ProblemFileError(file, f"scene.allow[{i}]", f"must be a pair of link names "
                                                              f"[a, b], got {_describe(pair)}")
        out.append((pair[0], pair[1]))
    return out


def _scene(file: str, base_dir: Path, table: Mapping[str, Any] | None, robot: Robot
           ) -> tuple[Scene | None, float, bool | None]:
    """``[scene]``: ``(scene, margin, self_collision)``; ``(None, 0, None)`` without one.

    Every key is checked; the collision requirement is built once against the robot (a
    robot without collision geometry, an object allowing an unknown link: the key named).
    """
    if table is None:
        return None, 0.0, None
    r = _Reader(file, table, "scene", _SCENE_KEYS)
    if robot.collision.empty:
        raise ProblemFileError(file, "scene", f"robot {robot.name!r} has no collision "
                               "geometry: collision avoidance needs a robot.urdf with "
                               "<collision> elements")
    margin = r.number("margin", 0.0, positive=False)
    if margin < 0:
        raise r.error("margin", f"must be >= 0 [m], got {margin!r}")
    own = r.get("self_collision", bool, None)
    objs: list[Shape] = []
    for i, entry in enumerate(r.tables("objects")):
        prefix = f"scene.objects[{i}]"
        typ = entry.get("type")
        if not isinstance(typ, str) or typ not in SCENE_OBJECTS:
            raise ProblemFileError(file, f"{prefix}.type", f"missing or unknown type {typ!r}",
                                   valid=list(SCENE_OBJECTS))
        own_keys = SCENE_OBJECTS[typ]
        pose_keys = () if typ == "plane" else _POSE_KEYS
        o = _Reader(file, entry, prefix, ("type", "name", "allow", *pose_keys, *own_keys))
        kw: dict[str, Any] = {}
        if o.has("name"):
            kw["name"] = o.line("name")
        if o.has("allow"):
            allow = entry["allow"]
            if isinstance(allow, str):
                allow = [allow]
            if not (isinstance(allow, list) and all(isinstance(x, str) for x in allow)):
                raise o.error("allow", f"must be a link name or an array of link names, got "
                                       f"{_describe(entry['allow'])}")
            for x in allow:
                if x not in robot.collision._names:
                    raise o.error("allow", f"unknown link {x!r}",
                                  valid=list(robot.collision._names))
            kw["allow"] = allow
        if o.has("pose") and (o.has("position") or o.has("rpy")):
            raise o.error("pose", "give pose (a 4x4 matrix) or position / rpy, not both")
        pose: Any = None
        if o.has("pose"):
            pose = o.array("pose", ndim=2, size=4)
        elif o.has("position") or o.has("rpy"):
            pose = np.eye(4)
            pose[:3, 3] = o.array("position", ndim=1, size=3, default=np.zeros(3))
            pose[:3, :3] = matrix_from_rpy(o.array("rpy", ndim=1, size=3,
                                                   default=np.zeros(3)))
        try:
            if typ == "box":
                obj: Shape = _geometry.Box(o.array("size", ndim=1, size=3, required=True),
                                           pose, **kw)
            elif typ == "sphere":
                obj = _geometry.Sphere(o.number("radius", required=True), pose=pose, **kw)
            elif typ in ("capsule", "cylinder"):
                cls = _geometry.Capsule if typ == "capsule" else _geometry.Cylinder
                obj = cls(o.number("radius", required=True), o.number("length", required=True),
                          pose, **kw)
            elif typ == "plane":
                obj = _geometry.Plane(o.array("normal", ndim=1, size=3,
                                              default=np.array([0.0, 0.0, 1.0])),
                                      o.number("offset", 0.0, positive=False), **kw)
            else:
                path = Path(o.get("path", str, required=True))
                if not path.is_absolute():
                    path = base_dir / path
                if not path.is_file():
                    raise o.error("path", f"no such file: {path}")
                scale = entry.get("scale", 1.0)
                if isinstance(scale, list):
                    scale = o.array("scale", ndim=1, size=3)
                else:
                    scale = o.number("scale", 1.0)
                obj = _geometry.Mesh(path, scale=scale, pose=pose,
                                     convex=o.get("convex", bool, None), **kw)
        except GeometryError as exc:
            field = exc.field.rsplit(".", 1)[-1] if "." in exc.field else ""
            key = {"center": "position"}.get(field, field)
            if key == "pose" and not o.has("pose"):
                key = "rpy" if o.has("rpy") else "position"
            where = f"{prefix}.{key}" if key in entry or key in ("position", "rpy") else prefix
            raise ProblemFileError(file, where, f"{typ}: {exc}") from None
        objs.append(obj)
    if not objs and not own:
        raise r.error("objects", "a [scene] needs at least one [[scene.objects]] entry, or "
                                 "self_collision = true (self pairs only)",
                      valid=list(SCENE_OBJECTS))
    try:
        scene = Scene(objs) if objs else None
        CollisionCheck(robot, scene, self_collision=own, margin=margin)
    except NoCollisionGeometryError as exc:
        raise ProblemFileError(file, "scene", f"{exc} (collision avoidance needs a URDF "
                                              "robot with <collision> elements)") from None
    except GeometryError as exc:
        m = re.match(r"Scene\.objects\[(\d+)\]", exc.field)
        key = f"scene.objects[{m.group(1)}].name" if m else "scene"
        raise ProblemFileError(file, key, str(exc)) from None
    return scene, float(margin), own


def _check(file: str, table: Mapping[str, Any]) -> Check:
    names = [f.name for f in Check.__dataclass_fields__.values()]
    r = _Reader(file, table, "check", names)
    return Check(**{n: r.number(n, getattr(Check, n), positive=n != "tracking_settle")
                    for n in names})


#: Most runs whose iterates a problem keeps for its figures (a panel each).
MAX_PLOT_RUNS = 12


def _plot(file: str, table: Mapping[str, Any], *, robot: Robot, kind: str,
          target_kind: str) -> dict[str, Any]:
    """The ``[plot]`` settings; ``basins`` resolved: whether the run computes a basins grid.

    The default: a basins grid for a 2-dof IK problem with position targets.
    """
    r = _Reader(file, table, "plot", ("basins", "grid", "runs"))
    basins = r.get("basins", bool, None)
    if basins and (kind != "ik" or robot.dof != 2):
        raise r.error("basins", "a basins figure is drawn over a grid of (q1, q2) starts: it "
                                f"needs an IK problem of a 2-dof robot (this is a {kind} "
                                f"problem of a {robot.dof}-dof robot)")
    if basins is None:
        basins = kind == "ik" and robot.dof == 2 and target_kind in ("planar", "position")
    return {"basins": basins,
            "grid": r.count("grid", 25, minimum=2, maximum=MAX_GRID,
                            what=" (a solve per grid point and solver, grid**2 points)"),
            "runs": r.count("runs", 3, maximum=MAX_PLOT_RUNS, what=" (a panel each)")}


def _target_of(robot: Robot, q: FArr, kind: str, frame: str | None) -> FArr:
    T = robot.fk(q, frame)
    if kind == "pose":
        return T
    if kind == "position":
        return T[:3, 3].copy()
    return T[:2, 3].copy()


def _free_configurations(t: _Reader, robot: Robot, n: int, seed: int,
                         collision: CollisionCheck) -> list[FArr]:
    """``n`` seeded random configurations, each collision-free (coal, on the given geometry)."""
    rng = np.random.default_rng(seed)
    out: list[FArr] = []
    tries = 0
    while len(out) < n:
        if tries >= MAX_FREE_DRAWS * n:
            raise t.error("collision_free", f"only {len(out)} of {tries:,} random "
                                            f"configurations keep the margin "
                                            f"{collision.margin:g} m: the scene leaves "
                                            "too little free space")
        k = max(2 * (n - len(out)), 8)
        tries += k
        for q in robot.random_configurations(k, rng=rng):
            if collision.verify(q).free:
                out.append(q)
                if len(out) == n:
                    break
    return out


#: Random draws per target a ``collision_free`` problem may make before it gives up.
MAX_FREE_DRAWS = 200


def _runs(file: str, table: Mapping[str, Any], starts: Mapping[str, Any] | None,
          robot: Robot, collision: CollisionCheck | None = None
          ) -> tuple[list[Run], str, str | None]:
    t = _Reader(file, table, "targets", ("kind", "frame", "random", "seed", "q", "poses",
                                         "positions", "list", "collision_free"))
    kind = t.choice("kind", TARGET_KINDS, "pose")
    assert kind is not None
    frame = t.get("frame", str)
    if frame is not None and frame not in robot.frames:
        raise t.error("frame", f"unknown frame {frame!r}", valid=list(robot.frames))
    targets: list[tuple[FArr, str | None, list[FArr] | None]] = []
    n_random = t.count("random", None, maximum=MAX_RUNS,
                       what=" (the most runs a problem may have)")
    seed = t.count("seed", 0, minimum=0)
    free = t.get("collision_free", bool, False)
    if free and collision is None:
        raise t.error("collision_free", "needs a [scene] (what the configurations are free of)",
                      valid=["scene"])
    if free and n_random is None:
        raise t.error("collision_free", "applies to targets.random (the configurations drawn)",
                      valid=["random"])
    if n_random is not None:
        qs = (_free_configurations(t, robot, n_random, seed, collision) if free and collision
              else robot.random_configurations(n_random, rng=seed))
        targets += [(_target_of(robot, q, kind, frame), None, None) for q in qs]
    if t.has("q"):
        for q in t.array("q", ndim=2, size=robot.dof):
            targets.append((_target_of(robot, q, kind, frame), None, None))
    if t.has("poses"):
        if kind != "pose":
            raise t.error("poses", f"targets.kind is {kind!r}: give 'positions'",
                          valid=["positions", "q", "random"])
        a = t.array("poses", ndim=3)
        if a.shape[1:] != (4, 4):
            raise t.error("poses", f"each pose must be 4 x 4, got {a.shape[1:]}")
        targets += [(T, None, None) for T in a]
    if t.has("positions"):
        size = 2 if kind == "planar" else 3
        if kind == "pose":
            raise t.error("positions", "targets.kind is 'pose' (the default): set "
                                       "kind = 'position' or 'planar' for positions",
                          valid=list(TARGET_KINDS))
        targets += [(p, None, None) for p in t.array("positions", ndim=2, size=size)]
    for i, entry in enumerate(t.tables("list")):
        e = _Reader(file, entry, f"targets.list[{i}]", ("label", "q", "pose", "position",
                                                       "starts"))
        given = [k for k in ("q", "pose", "position") if e.has(k)]
        if len(given) != 1:
            raise e.error("q", "give exactly one of q, pose, position",
                          valid=["q", "pose", "position"])
        if given[0] == "q":
            tgt = _target_of(robot, e.array("q", ndim=1, size=robot.dof), kind, frame)
        elif given[0] == "pose":
            tgt = e.array("pose", ndim=2, size=4)
            if tgt.shape != (4, 4):
                raise e.error("pose", f"must be 4 x 4, got {tgt.shape}")
        else:
            tgt = e.array("position", ndim=1, size=2 if kind == "planar" else 3)
        own = list(e.array("starts", ndim=2, size=robot.dof)) if e.has("starts") else None
        targets.append((tgt, e.line("label"), own))
    if not targets:
        raise t.error("random", "no targets: give random, q, poses, positions or [[targets.list]]",
                      valid=["random", "q", "poses", "positions", "list"])
    shared = _starts(file, starts, robot, [own for _, _, own in targets])
    runs = []
    for i, (tgt, lab, own) in enumerate(targets):
        these: list[FArr | None] = list(own) if own is not None else shared[i]
        runs += [Run(i, j, tgt, q0, lab) for j, q0 in enumerate(these)]
    return runs, kind, frame


def _starts(file: str, table: Mapping[str, Any] | None, robot: Robot,
            own: Sequence[list[FArr] | None]) -> list[list[FArr | None]]:
    """The starts of each target without its own (``own[i]`` is ``None``), sizes checked first.

    The number of runs (every start of every target) is bounded by :data:`MAX_RUNS` before
    a random start is drawn.
    """
    n = len(own)
    n_own = sum(len(o) for o in own if o is not None)
    n_shared = sum(o is None for o in own)
    s = _Reader(file, table or {}, "starts", ("q", "random", "seed"))
    if table is not None and s.has("q") == s.has("random"):
        raise s.error("q", "give exactly one of starts.q (every target from each) and "
                           "starts.random (that many seeded random starts per target)",
                      valid=["q", "random"])
    qs = list(s.array("q", ndim=2, size=robot.dof)) if s.has("q") else None
    k = s.count("random", None)
    per_target = len(qs) if qs is not None else (k if k is not None else 1)
    runs = n_own + n_shared * per_target
    drawn = n * k if k is not None else 0  # every target draws its random starts (seeded)
    if max(runs, drawn) > MAX_RUNS:
        key = "random" if k is not None else ("q" if qs is not None else "")
        raise ProblemFileError(file, s.key(key) if key else "targets",
                               f"{n:,} target(s) x {per_target:,} start(s) is {runs:,} runs; a "
                               f"problem may have at most {MAX_RUNS:,}")
    if table is None:
        return [[None] for _ in range(n)]
    if qs is not None:
        return [list(qs) for _ in range(n)]
    assert k is not None
    rng = np.random.default_rng(s.count("seed", 1, minimum=0))
    return [list(robot.random_configurations(k, rng=rng)) for _ in range(n)]


_TRAJ_KEYS = {"circle": ("center_offset", "radius", "normal", "period"),
              "line": ("offset", "move_time"),
              "constant": ("offset",)}


def _trajectory(file: str, table: Mapping[str, Any], robot: Robot) -> Trajectory:
    common = ("type", "target", "frame", "start", "duration", "dt")
    every = sorted({*common, *(k for ks in _TRAJ_KEYS.values() for k in ks)})
    r = _Reader(file, table, "trajectory", every)
    typ = r.choice("type", TRAJECTORY_TYPES, "circle")
    assert typ is not None
    for k in table:
        if k not in common and k not in _TRAJ_KEYS[typ]:
            raise r.error(k, f"not a key of a {typ!r} trajectory",
                          valid=[*common, *_TRAJ_KEYS[typ]])
    target = r.choice("target", TRAJECTORY_TARGETS, "pose")
    assert target is not None
    frame = r.get("frame", str)
    if frame is not None and frame not in robot.frames:
        raise r.error("frame", f"unknown frame {frame!r}", valid=list(robot.frames))
    start = r.array("start", ndim=1, size=robot.dof, required=True)
    dim = 2 if target == "planar" else 3
    normal = r.array("normal", ndim=1, size=3, default=np.array([1.0, 0.0, 0.0]))
    if np.linalg.norm(normal) < 1e-9:
        raise r.error("normal", "must be a non-zero vector")
    period = float(r.number("period", 4.0))
    offset = r.array("offset", ndim=1, size=dim, default=None)
    if typ in ("line", "constant") and offset is None:
        raise r.error("offset", f"required key of a {typ!r} trajectory is missing (the "
                                f"{'end' if typ == 'line' else 'target'} minus the start "
                                f"position, {dim} numbers [m])")
    duration = r.number("duration", period if typ == "circle" else None,
                        required=typ != "circle")
    move_time = r.number("move_time", None)
    dt = float(r.number("dt", 0.04))
    _check_steps(file, "trajectory.dt" if r.has("dt") else "trajectory.duration",
                 "trajectory.duration", float(duration), dt)
    return Trajectory(r.array("center_offset", ndim=1, size=dim, default=np.zeros(dim)),
                      float(r.number("radius", 0.1)), normal / np.linalg.norm(normal),
                      period, float(duration), dt, start,
                      type=typ, target=target, offset=offset,
                      move_time=None if move_time is None else float(move_time), frame=frame)


def _check_steps(file: str, period_key: str, duration_key: str, duration: float,
                 period: float) -> None:
    """Refuse a run of more than :data:`MAX_STEPS` control steps before anything is allocated.

    A period below :data:`MIN_PERIOD` is blamed on the period's key, else too long a run on the
    duration's.
    """
    if period < MIN_PERIOD:
        raise ProblemFileError(file, period_key, f"a control period must be >= {MIN_PERIOD:g} s, "
                                                 f"got {period:g}")
    steps = duration / period
    if steps > MAX_STEPS:
        raise ProblemFileError(file, duration_key, f"{duration:g} s at T = {period:g} s is "
                                                   f"{steps:.3g} control steps; a tracking run "
                                                   f"may have at most {MAX_STEPS:,}")


# ---------------------------------------------------------------------------- objects
def _constraint_types() -> dict[str, type]:
    return _registries.constraint_types()


def _task_types() -> dict[str, type]:
    return _registries.task_types()


def _limit_types() -> dict[str, type]:
    return _registries.limit_types()


def _objects(file: str, top: _Reader, section: str, types: Mapping[str, type], robot: Robot,
             *, start: FArr | None = None, defaults: Mapping[str, Any] | None = None
             ) -> list[Any]:
    out = []
    for i, entry in enumerate(top.tables(section)):
        prefix = f"{section}[{i}]"
        typ = entry.get("type")
        if not isinstance(typ, str) or typ not in types:
            raise ProblemFileError(file, f"{prefix}.type", "missing or unknown type "
                                   f"{typ!r}", valid=sorted(types))
        cls = types[typ]
        params = [p for p in inspect.signature(cls).parameters.values()
                  if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
        names = [p.name for p in params]
        r = _Reader(file, entry, prefix, ["type", *names])
        kwargs: dict[str, Any] = {}
        for k, v in entry.items():
            if k == "type":
                continue
            if k == "points":
                v = _points(file, f"{prefix}.points", v)
            elif isinstance(v, list):
                v = _array(file, r.key(k), v, ndim=np.asarray(v, dtype=object).ndim)
            kwargs[k] = v
        frame = kwargs.get("frame")
        if isinstance(frame, str) and frame not in robot.frames:
            raise r.error("frame", f"unknown frame {frame!r} of robot {robot.name!r}",
                          valid=list(robot.frames))
        missing = [p.name for p in params if p.default is p.empty and p.name not in kwargs
                   and not (start is not None and p.name in ("target", "q_ref"))]
        if missing:
            raise r.error(missing[0], f"required key of {typ} is missing", valid=names)
        given = list(kwargs)
        try:
            # a tracking problem's tasks start at the trajectory's start
            if start is not None and "target" in names and "target" not in kwargs:
                kwargs["target"] = robot.fk(start, kwargs.get("frame"))
            if start is not None and "q_ref" in names and "q_ref" not in kwargs:
                kwargs["q_ref"] = start
            for k, v in (defaults or {}).items():  # e.g. a CollisionLimit's [scene]
                if k in names and k not in kwargs:
                    kwargs[k] = v
            obj = cls(**kwargs)
            if isinstance(obj, _constraints.Constraint):
                obj.violation(robot, np.clip(np.zeros(robot.dof), robot.lower, robot.upper))
        except FrameNotFoundError as exc:
            where = "points" if "points" in kwargs else "frame"
            raise ProblemFileError(file, f"{prefix}.{where}", str(exc), valid=exc.frames
                                   ) from None
        except (OptikError, TypeError) as exc:
            key = _blame(exc, given)
            valid = getattr(exc, "valid", None) or (() if key else names)
            raise ProblemFileError(file, f"{prefix}.{key}" if key else prefix,
                                   f"{typ}: {exc}", valid=valid) from None
        out.append(obj)
    return out


def _blame(exc: Exception, given: Sequence[str]) -> str:
    """The key of a table an error of its constructor is about (``""``: the whole table).

    The argument the error names (``option`` / ``name``), else the first key given in the
    file that its message mentions.
    """
    for attr in ("option", "name"):
        k = getattr(exc, attr, None)
        if isinstance(k, str) and k in given:
            return k
    text = str(exc)
    hits = [(m.start(), k) for k in given if (m := re.search(rf"\b{re.escape(k)}\b", text))]
    return min(hits)[1] if hits else ""


def _points(file: str, key: str, v: Any) -> list[tuple[str | None, FArr]]:
    if not isinstance(v, list) or not v:
        raise ProblemFileError(file, key, "must be a non-empty array of tables "
                                          "{frame = ..., offset = [x, y, z]}")
    out = []
    for i, p in enumerate(v):
        if not isinstance(p, dict):
            raise ProblemFileError(file, f"{key}[{i}]", f"must be a table {{frame = ..., "
                                                       f"offset = [x, y, z]}}, got {_describe(p)}")
        r = _Reader(file, p, f"{key}[{i}]", ("frame", "offset"))
        out.append((r.get("frame", str), r.array("offset", ndim=1, size=3,
                                                 default=np.zeros(3))))
    return out


def _solvers(file: str, top: _Reader, kind: str, *, frame: str | None,
             constraints: Sequence[_constraints.Constraint],
             trajectory: Trajectory | None = None,
             collision: CollisionCheck | None = None, enforced: bool = False
             ) -> list[SolverConfig]:
    entries = top.tables("solvers")
    if not entries:
        raise top.error("solvers", "at least one [[solvers]] entry is required",
                        valid=registry.method_names())
    out: list[SolverConfig] = []
    seen: set[str] = set()
    for i, entry in enumerate(entries):
        prefix = f"solvers[{i}]"
        r = _Reader(file, entry, prefix, ("label", "method", "solver", "options", "all",
                                          "optional", "expect", "scene"))
        method = r.get("method", str, "auto" if kind == "ik" else "qp")
        if kind == "tracking" and method not in TRACKING_METHODS:
            raise r.error("method", f"unknown method {method!r} of a tracking problem",
                          valid=list(TRACKING_METHODS))
        label = r.line("label", method)
        if not label.strip():
            raise r.error("label", "must not be empty (it names the table's row)")
        if label in seen:
            raise r.error("label", f"label {label!r} is used twice; labels must be unique",
                          valid=sorted(seen))
        seen.add(label)
        backend = r.get("solver", str)
        opts = dict(r.get("options", dict, {}))
        all_solutions = r.get("all", bool, False)
        optional = r.get("optional", bool, False)
        ex = _Reader(file, r.get("expect", dict, {}), f"{prefix}.expect",
                     ("success", "solutions"))
        expect = {k: v for k, v in (("success", ex.number("success", None)),
                                    ("solutions", ex.count("solutions", None))) if v is not None}
        if "success" in expect and expect["success"] > 1:
            raise ex.error("success", "is a rate in [0, 1]")
        use_scene = r.get("scene", bool, True)
        if r.has("scene") and collision is None:
            raise r.error("scene", "the problem has no [scene]", valid=["scene"])
        for k in COLLISION_KEYS:
            if k in opts:
                raise ProblemFileError(file, f"{prefix}.options.{k}", f"set {k} in the "
                                       "problem's [scene] (every solver is judged against it; "
                                       "a solver's scene = false runs it without)")
        cfg = SolverConfig(label, method, backend, opts, all_solutions, optional, expect)
        if kind == "tracking":
            assert trajectory is not None
            cfg = _tracking_solver(file, r, cfg, trajectory)
            if r.has("scene") and use_scene and cfg.method != "qp":
                raise r.error("scene", f"method {cfg.method!r} is a closed-form velocity law "
                              "and solves no QP: it cannot keep the scene (it is judged "
                              "against it); only the per-step QP can, through a [[limits]] "
                              "CollisionLimit", valid=["qp"])
            if collision is not None and cfg.available:
                how = ("the problem's CollisionLimit rows keep it" if enforced
                       and cfg.method == "qp" else "runs without the scene (only the qp "
                       "scheme enforces it, through a [[limits]] CollisionLimit)")
                cfg = replace(cfg, note=_join(cfg.note, f"{how}; judged against it"))
            out.append(cfg)
        else:
            out.append(_ik_solver(file, r, cfg, frame=frame, constraints=constraints,
                                  collision=collision if use_scene else None,
                                  judged=collision is not None))
    return out


def _join(a: str, b: str) -> str:
    return f"{a}; {b}" if a else b


def _ik_solver(file: str, r: _Reader, cfg: SolverConfig, *, frame: str | None,
               constraints: Sequence[_constraints.Constraint],
               collision: CollisionCheck | None = None, judged: bool = False) -> SolverConfig:
    try:
        m = registry.get(cfg.method)
    except SolverNotFoundError:
        names = registry.method_names()
        if cfg.optional:
            return replace(cfg, available=False,
                           note=f"method {cfg.method!r} is not registered in this optik "
                                f"(registered: {', '.join(names)})")
        raise r.error("method", f"unknown method {cfg.method!r}", valid=names) from None
    spec = (m.all_options or m.options) if cfg.all_solutions else m.options
    if cfg.all_solutions and m.run_all is None:
        multi = [n for n in registry.method_names() if registry.get(n).run_all is not None]
        raise r.error("all", f"method {cfg.method!r} returns one solution; all = true takes "
                             "one of these", valid=multi)
    for k in ("constraints", "frame"):
        if k in cfg.options:
            raise ProblemFileError(file, f"{r.prefix}.options.{k}",
                                   f"set {k} in the problem ([[constraints]] / targets.frame), "
                                   "not per solver")
    # the method's own names for what the file gives (a file may use a method's older names)
    plugin = spec.canonical("solver")  # the backend / plugin choice: the file's `solver`
    written: dict[str, str] = {}
    opts: dict[str, Any] = {}
    given = ([("solver", cfg.backend)] if cfg.backend is not None else []) + \
        list(cfg.options.items())
    for n, (k, v) in enumerate(given):
        if n == 0 and cfg.backend is not None and plugin is None:
            with_backend = [x for x in registry.method_names() if
                            registry.get(x).options.canonical("solver") is not None]
            raise r.error("solver", f"method {cfg.method!r} has no backend choice; methods "
                                    f"with one: {with_backend}", valid=with_backend)
        name = spec.canonical(k) or k
        where = "solver" if n == 0 and cfg.backend is not None else f"options.{k}"
        if name in opts:
            raise r.error(where, f"{name!r} is given twice (as {written[name]} and {where})")
        opts[name] = v
        written[name] = where
    note = ""
    cname = spec.canonical("constraints")
    if constraints and cname is not None:
        trial = {**opts, cname: list(constraints)}
        try:
            spec.validate(trial, method=cfg.method)
            opts = trial
        except OptikError:  # its `constraints` option takes other objects (qp: limits)
            note = "runs without the problem's constraints (its constraints option takes " \
                   "other objects)"
    if collision is not None:
        if "scene" in spec:
            opts.update(scene=collision.scene, margin=collision.margin,
                        self_collision=collision.self_collision)
        else:
            can = enforcing_methods()
            what = "solve_all of " if cfg.all_solutions and "scene" in m.options else ""
            note = _join(note, f"runs without the scene ({what}{cfg.method!r} cannot enforce "
                               f"collision avoidance; methods that can: {', '.join(can)}); "
                               "judged against it")
    elif judged:
        note = _join(note, "runs without the scene (scene = false); judged against it")
    if cfg.backend is not None and cfg.method == "qp":
        _check_qp_backend(r, cfg.backend)
    _check_plugin_options(file, r, cfg.method, opts, written, plugin=plugin,
                          plugin_options=spec.canonical("solver_options"))
    if frame is not None and "frame" in spec:
        opts["frame"] = frame
    try:
        spec.validate(opts, method=cfg.method)
    except OptikError as exc:
        opt = getattr(exc, "option", "") or ""
        key = written.get(spec.canonical(opt) or opt, f"options.{opt}" if opt else "options")
        raise r.error(key, str(exc), valid=getattr(exc, "valid", ()) or ()) from None
    why = m.unavailable()
    if why is not None:  # e.g. the compiled solver without a C compiler: skipped, with why
        return replace(cfg, options=opts, available=False, note=why)
    return replace(cfg, options=opts, note=note)


def _check_plugin_options(file: str, r: _Reader, method: str, opts: Mapping[str, Any],
                          written: Mapping[str, str], *, plugin: str | None = None,
                          plugin_options: str | None = None) -> None:
    """Refuse plugin options a file may not set (commands, files, libraries: `_file_options`).

    A table-valued option is accepted from a file only where an allow-list covers it: the
    options of the NLP's plugin (``plugin_options``, the method's name for
    ``solver_options``) and of a QP backend (numbers and booleans only).

    Args:
        file: The file, for messages.
        r: The solver's table.
        method: The method (``"diffik"``: the per-step QP of a tracking problem).
        opts: The options, by the method's own names.
        written: For each, the key the file wrote (``options.solver_options``), for messages.
        plugin: The method's name for the plugin / backend choice (``None``: none).
        plugin_options: The method's name for the plugin's options (``None``: none).
    """
    for k, v in opts.items():
        if not isinstance(v, Mapping):
            continue
        try:
            if k == plugin_options and method == "nlp":
                chosen = opts.get(plugin, "sqpmethod") if plugin else "sqpmethod"
                _file_options.check_nlp_options(str(chosen), v)
            elif k == plugin_options:
                _file_options.check_qp_options(v)
            else:
                raise _file_options.UnsafeOptionError(
                    "", f"a table may not be given to option {k!r} of {method!r} in a "
                        "problem file", [])
        except _file_options.UnsafeOptionError as exc:
            key = f"{r.prefix}.{written.get(k, f'options.{k}')}" + (
                f".{exc.key}" if exc.key else "")
            raise ProblemFileError(file, key, str(exc), valid=exc.valid) from None


def _check_qp_backend(r: _Reader, backend: str) -> None:
    from ..qp import available_backends

    have = available_backends()
    if backend not in have:
        raise r.error("solver", f"unknown or missing QP backend {backend!r}; installed: "
                                f"{have}", valid=have)


def _gain_value(v: Any) -> Any:
    """A gain: a number, an (m,) diagonal or an (m, m) matrix (checked at bind)."""
    if isinstance(v, bool):
        raise TypeError
    if isinstance(v, int | float):
        if not math.isfinite(v):
            raise TypeError
        return float(v)
    a = np.asarray(v, dtype=float)  # ValueError / TypeError on ragged or non-numbers
    if a.ndim not in (1, 2) or a.size == 0 or not np.all(np.isfinite(a)):
        raise TypeError
    return a


def _nonneg(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
        raise TypeError
    return float(v)


def _positive(v: Any) -> float:
    if _nonneg(v) <= 0:
        raise TypeError
    return float(v)


def _count(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 10_000:
        raise TypeError
    return int(v)


def _flag(v: Any) -> bool:
    if not isinstance(v, bool):
        raise TypeError
    return v


def _one_of(*names: str) -> Any:
    def check(v: Any) -> str:
        if v not in names:
            raise TypeError
        return str(v)
    check.names = names  # type: ignore[attr-defined]
    return check


_GAIN = (_gain_value, "a number, an (m,) diagonal or an (m, m) matrix")
_NONNEG = (_nonneg, "a number >= 0")
_POS = (_positive, "a number > 0")
_JAC = (_one_of("geometric", "exact"), "one of 'geometric', 'exact'")
_COMMON_SCHEME = {"dt": (_positive, "the control period [s] (default: trajectory.dt)"),
                  "jacobian": _JAC}
#: Older names of scheme options a file may still use: ``{old: option}``.
_SCHEME_ALIASES = {"T": "dt"}
#: The lecture schemes a tracking problem runs (``optik.clik``), with the options each takes:
#: ``option -> (check, what is valid)``. ``"qp"`` (the per-step QP) takes ``optik.DiffIK``'s
#: keyword arguments besides these.
SCHEME_OPTIONS: dict[str, dict[str, tuple[Any, str]]] = {
    "clik_pinv": {"gain": _GAIN, "secondary": (_one_of("none", "posture", "centering"),
                                               "one of 'none', 'posture', 'centering'"),
                  "secondary_gain": _POS, "damping": _NONNEG, "singular_tol": _NONNEG,
                  "feedforward": (_flag, "true or false"), **_COMMON_SCHEME},
    "clik_transpose": {"gain": _GAIN, "stuck_tol": _NONNEG, "tol": _NONNEG,
                       "tol_angle": _NONNEG, **_COMMON_SCHEME},
    "online_newton": {"max_iter": (_count, "an integer in [1, 10000] (per step)"), "tol": _NONNEG,
                      "tol_angle": _NONNEG, "singular_tol": _NONNEG,
                      "clamp_limits": (_flag, "true or false"), **_COMMON_SCHEME},
    "qp": {"gain": (_nonneg, "a number >= 0 (default: the FrameTask's gain)"),
           "feedforward": (_flag, "true or false"), "dt": _COMMON_SCHEME["dt"]},
}
#: The methods of a tracking problem.
TRACKING_METHODS = tuple(SCHEME_OPTIONS)
_SCHEME_CLASS = {"clik_pinv": "optik.clik.PseudoInverse", "clik_transpose":
                 "optik.clik.Transpose", "online_newton": "optik.clik.OnlineNewton",
                 "qp": "optik.clik.DiffIKScheme / optik.DiffIK"}


def _tracking_solver(file: str, r: _Reader, cfg: SolverConfig, trajectory: Trajectory
                     ) -> SolverConfig:
    if cfg.method not in SCHEME_OPTIONS:
        raise r.error("method", f"unknown method {cfg.method!r} of a tracking problem",
                      valid=list(TRACKING_METHODS))
    if cfg.all_solutions:
        raise r.error("all", "a tracking problem follows one path; all is for IK problems")
    if cfg.backend is not None:
        if cfg.method != "qp":
            raise r.error("solver", f"method {cfg.method!r} has no backend; only the per-step "
                                    "QP (method = \"qp\") takes solver", valid=["qp"])
        _check_qp_backend(r, cfg.backend)
    spec = dict(SCHEME_OPTIONS[cfg.method])
    extra: list[str] = []
    note = ""
    if cfg.method == "qp":
        extra = [p for p in inspect.signature(DiffIK).parameters
                 if p not in ("robot", "tasks", "limits", "backend", "solver",
                              "solver_options")]  # the backend is the row's `solver`
    valid = sorted([*spec, *extra])
    opts: dict[str, Any] = {}
    for k0, v in cfg.options.items():
        key = f"{r.prefix}.options.{k0}"
        k = _SCHEME_ALIASES.get(k0, k0) if _SCHEME_ALIASES.get(k0) in spec else k0
        if k0 == "solver_options" and cfg.method == "qp":  # DiffIK's old name
            k = "backend_options"
        if k in opts:
            raise ProblemFileError(file, key, f"option {k} is given twice ({k0} is its older "
                                              "name)", valid=[k])
        if k in spec:
            check, what = spec[k]
            try:
                opts[k] = check(v)
            except (TypeError, ValueError):
                raise ProblemFileError(file, key, f"option {k} of {cfg.method!r} must be "
                                       f"{what}, got {_describe(v)}") from None
        elif k in extra:
            opts[k] = v
            if isinstance(v, Mapping):
                _check_plugin_options(file, r, "diffik", {k: v}, {k: f"options.{k0}"},
                                      plugin_options="backend_options")
        else:
            raise ProblemFileError(file, key, f"unknown option of {cfg.method!r} "
                                   f"({_SCHEME_CLASS[cfg.method]})", valid=valid)
    if cfg.method == "clik_pinv" and "secondary_gain" in opts and \
            opts.get("secondary", "none") == "none":
        raise ProblemFileError(file, f"{r.prefix}.options.secondary_gain",
                               "secondary_gain needs a secondary objective",
                               valid=["secondary = 'posture'", "secondary = 'centering'"])
    if "dt" in opts:
        key = f"{r.prefix}.options.{'T' if 'T' in cfg.options else 'dt'}"
        _check_steps(file, key, key, trajectory.duration, opts["dt"])
    try:  # built once here so that a bad value stops the load, not the run
        make_scheme(cfg.method, cfg.label, opts, start=None, tasks=(), limits=None,
                    backend=cfg.backend)
    except OptikError as exc:
        raise r.error("options", str(exc), valid=valid) from None
    return replace(cfg, options=opts, note=note)


def _check_schemes(file: str, problem: ProblemSpec) -> None:
    """Bind every scheme of a tracking problem once, to check what only the robot can judge.

    Gain sizes, a joint-centering objective without finite limits, the QP's options.
    """
    assert problem.trajectory is not None
    x0 = problem.trajectory.reference(problem.robot)(0.0)[0]
    for i, s in enumerate(problem.solvers):
        if not s.available:
            continue
        try:
            tracking_scheme(problem, s).bind(problem.robot,
                                             _tasks.FrameTask(x0, problem.frame))
        except (OptikError, TypeError, ValueError) as exc:
            raise ProblemFileError(file, f"solvers[{i}].options", f"{s.method!r}: {exc}",
                                   valid=sorted(SCHEME_OPTIONS[s.method])) from None
