"""Property-based fuzz of the public API (issue 7).

Random robots (DH tables, URDF text with random chains, trees, mimics and names), random targets
(reachable, unreachable, degenerate), random starts (inside and outside the limits, singular),
random options of every registered method, and junk of every type for every argument.

Properties, for every call:

- nothing but an :class:`optik.OptikError` is ever raised (no crash, no raw Python error);
- every result field is finite (no NaN), of the documented shape;
- a success is real: FK of ``q`` (``robot.fk``) reaches the target within the method's
  tolerances [m] / [rad] on the components the task constrains, and ``q`` is within the limits;
- the same call gives the same answer (seeded restarts), on every evaluation path (C extension,
  ctypes, CasADi's virtual machine; a subprocess per path on a fixed sample).

Methods come from the registry (``optik.solvers.method_names()``): a method registered later is
fuzzed automatically, with the options its ``method_options`` lists (:func:`generic_options`)
unless :data:`OPTION_GENERATORS` has a generator for it. CI runs a derandomized profile (see
tests/conftest.py); ``OPTIK_SLOW=1`` runs ten times more examples and the larger three-path
sample.
"""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest import mock
from xml.sax.saxutils import quoteattr

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

import optik
from optik._validate import real_array
from optik.solvers import method_names, registry

# a complex number silently made real is a wrong answer (issue 7 item 5): fail on it
pytestmark = pytest.mark.filterwarnings("error::numpy.exceptions.ComplexWarning")

SLOW = os.environ.get("OPTIK_SLOW", "0") == "1"
ROOT = Path(__file__).resolve().parents[1]
HAS_CC = optik.build.backend() != "casadi"


def budget(n: int) -> settings:
    """``n`` examples (ten times more under OPTIK_SLOW=1), no deadline (first builds compile)."""
    return settings(max_examples=n * (10 if SLOW else 1), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


# ============================================================================ independent FK
def _rz(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _tr(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def _rot(axis: np.ndarray, t: float) -> np.ndarray:
    """Rodrigues: rotation by ``t`` about ``axis`` (any non-zero length, even 1e300)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.abs(a).max()
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(4)
    R[:3, :3] = np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K
    return R


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    R = np.eye(4)
    R[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    return R


def dh_fk(spec: dict, q: np.ndarray) -> np.ndarray:
    """FK of a DH spec (as given to ``Robot.from_dh``), written from the textbook formulas."""
    T = np.eye(4) if spec.get("base") is None else np.asarray(spec["base"], dtype=float)
    types = spec.get("joint_types") or "R" * len(spec["a"])
    theta = spec.get("theta") or [0.0] * len(spec["a"])
    for i, (a, d, al, th) in enumerate(zip(spec["a"], spec["d"], spec["alpha"], theta,
                                           strict=True)):
        th_i, d_i = (th + q[i], d) if types[i] == "R" else (th, d + q[i])
        if spec.get("convention", "standard") == "standard":
            T = T @ _rz(th_i) @ _tr(z=d_i) @ _tr(x=a) @ _rx(al)
        else:
            T = T @ _rx(al) @ _tr(x=a) @ _rz(th_i) @ _tr(z=d_i)
    if spec.get("tool") is not None:
        T = T @ np.asarray(spec["tool"], dtype=float)
    return T


def urdf_fk(spec: dict, robot: optik.Robot, q: np.ndarray, link: str) -> np.ndarray:
    """FK of a generated URDF spec at ``q`` (in ``robot.joint_names`` order), by hand."""
    joints = {j["child"]: j for j in spec["joints"]}
    by_name = {j["name"]: j for j in spec["joints"]}
    pos = dict(zip(robot.joint_names, q.tolist(), strict=True))

    def position(name: str) -> float:
        j = by_name[name]
        if j.get("mimic"):
            master, m, o = j["mimic"]
            return m * position(master) + o
        return pos[name]

    chain = []
    f = link
    while f in joints:
        chain.append(joints[f])
        f = joints[f]["parent"]
    T = np.eye(4)
    for j in reversed(chain):
        T = T @ _tr(*j["xyz"]) @ _rpy(*j["rpy"])
        if j["type"] in ("revolute", "continuous"):
            T = T @ _rot(np.array(j["axis"]), position(j["name"]))
        elif j["type"] == "prismatic":
            a = np.array(j["axis"], dtype=float)
            a = a / np.abs(a).max()
            a = a / np.linalg.norm(a)
            T = T @ _tr(*(a * position(j["name"])))
    return T


def angle(R: np.ndarray, Rd: np.ndarray) -> float:
    """Rotation angle of R^T Rd [rad], accurate near 0 and near pi."""
    M = R.T @ Rd
    v = np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    return math.atan2(0.5 * float(np.linalg.norm(v)), 0.5 * (float(np.trace(M)) - 1.0))


# ============================================================================ robots
NAME_CHARS = [*"abcxyzAZ_019-. ", "ü", "é", "日", "本", "工", "具", "!", "#", "&", "<",
                                         ">", "'", '"', "\\", "/", "__", "$", "%", "*", "="]
NAMES = st.lists(st.sampled_from(NAME_CHARS), min_size=1, max_size=6).map("".join).filter(
    lambda s: s.strip() == s and s != "")


def rigid(rng: np.random.Generator, scale: float = 0.3) -> np.ndarray:
    """A random rigid transform."""
    qv = rng.normal(size=4)
    w, x, y, z = qv / np.linalg.norm(qv)
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = rng.uniform(-scale, scale, 3)
    return T


@st.composite
def dh_specs(draw: Callable, max_dof: int = 6) -> dict:
    """A random DH table (sometimes with limits, velocities, base and tool)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, max_dof))
    zero_some = rng.random(n) < 0.3

    def col(lo: float, hi: float) -> list[float]:
        return np.where(zero_some & (rng.random(n) < 0.5), 0.0, rng.uniform(lo, hi, n)).tolist()

    spec: dict[str, Any] = {"a": col(-0.6, 0.6), "d": col(-0.4, 0.6),
                            "alpha": rng.choice([0, math.pi / 2, -math.pi / 2, 0.3, 1.1],
                                                n).tolist(),
                            "theta": col(-1.0, 1.0),
                            "convention": draw(st.sampled_from(["standard", "modified"])),
                            "joint_types": "".join(rng.choice(["R", "R", "R", "P"], n)),
                            "name": draw(NAMES)}
    if draw(st.booleans()):
        lo = rng.uniform(-3.0, 0.0, n)
        hi = lo + np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0.1, 4.0, n))  # 0: locked
        unlimited = rng.random(n) < 0.2
        spec["lower"] = np.where(unlimited, -np.inf, lo).tolist()
        spec["upper"] = np.where(unlimited, np.inf, hi).tolist()
    if draw(st.booleans()):
        spec["velocity"] = rng.uniform(0.1, 3.0, n).tolist()
    if draw(st.booleans()):
        spec["base"] = rigid(rng)
    if draw(st.booleans()):
        spec["tool"] = rigid(rng, 0.1)
    return spec


#: DH tables of the structures with a closed form: their non-zero lengths are rescaled at random.
ANALYTIC = ["planar2r", "rrp_polar", "elbow_offset", "puma560", "ur5", "rexarm4"]


@st.composite
def analytic_specs(draw: Callable) -> dict:
    """A built-in closed-form robot with its DH lengths rescaled (same structure)."""
    name = draw(st.sampled_from(ANALYTIC))
    r = optik.robots.load(name)
    dh = r.model.meta["dh"]
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    a = (dh["a"] * rng.uniform(0.5, 2.0, r.dof)).tolist()
    d = (dh["d"] * rng.uniform(0.5, 2.0, r.dof)).tolist()
    spec = {"a": a, "d": d, "alpha": dh["alpha"].tolist(), "theta": dh["theta"].tolist(),
            "convention": dh["convention"], "joint_types": dh["joint_types"],
            "name": f"fz_{name}"}
    if draw(st.booleans()):
        spec["lower"], spec["upper"] = r.lower.tolist(), r.upper.tolist()
    return spec


def build_dh(spec: dict, *, compile: bool = False) -> optik.Robot:
    return optik.Robot.from_dh(spec["a"], spec["d"], spec["alpha"], spec.get("theta"),
                               convention=spec.get("convention", "standard"),
                               joint_types=spec.get("joint_types"), lower=spec.get("lower"),
                               upper=spec.get("upper"), velocity=spec.get("velocity"),
                               base=spec.get("base"), tool=spec.get("tool"),
                               name=spec.get("name", "dh"),
                               joint_names=spec.get("joint_names"), compile=compile)


@st.composite
def urdf_specs(draw: Callable, max_joints: int = 6) -> dict:
    """A random URDF as a spec (joints with origins, axes, limits, mimics) and its text."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, max_joints))
    names = draw(st.lists(NAMES, min_size=2 * n + 2, max_size=2 * n + 2, unique=True))
    links, jnames, robot_name = names[: n + 1], names[n + 1: 2 * n + 1], names[-1]
    tree = draw(st.booleans())
    joints: list[dict] = []
    moving: list[str] = []
    for i in range(n):
        kind = draw(st.sampled_from(["revolute", "revolute", "continuous", "prismatic",
                                     "fixed"]))
        scale = 10.0 ** float(rng.choice([0, 0, 0, -150, 200]))
        axis = (rng.normal(size=3) * scale).tolist()
        lo = float(rng.uniform(-3, 0))
        j = {"name": jnames[i], "type": kind, "child": links[i + 1],
             "parent": links[int(rng.integers(0, i + 1))] if tree else links[i],
             "xyz": rng.uniform(-0.5, 0.5, 3).tolist(),
             "rpy": rng.uniform(-math.pi, math.pi, 3).tolist(), "axis": axis,
             "lower": lo, "upper": lo + (0.0 if rng.random() < 0.1 else float(rng.uniform(0.2, 4))),
             "velocity": float(rng.uniform(0.1, 5)), "mimic": None}
        if kind != "fixed" and moving and rng.random() < 0.25:
            j["mimic"] = (moving[int(rng.integers(len(moving)))],
                          float(rng.uniform(-2, 2)), float(rng.uniform(-0.3, 0.3)))
        if kind != "fixed":
            moving.append(j["name"])
        joints.append(j)
    spec = {"name": robot_name, "links": links, "joints": joints}
    spec["text"] = urdf_text(spec)
    return spec


def urdf_text(spec: dict) -> str:
    out = [f"<robot name={quoteattr(spec['name'])}>"]
    out += [f"<link name={quoteattr(x)}/>" for x in spec["links"]]
    for j in spec["joints"]:
        body = (f"<parent link={quoteattr(j['parent'])}/><child link={quoteattr(j['child'])}/>"
                f"<origin xyz=\"{' '.join(map(repr, j['xyz']))}\" "
                f"rpy=\"{' '.join(map(repr, j['rpy']))}\"/>")
        if j["type"] != "fixed":
            body += f"<axis xyz=\"{' '.join(map(repr, j['axis']))}\"/>"
            lim = (f"lower=\"{j['lower']!r}\" upper=\"{j['upper']!r}\" "
                   if j["type"] != "continuous" else "")
            body += f"<limit {lim}velocity=\"{j['velocity']!r}\" effort=\"1\"/>"
        if j["mimic"]:
            m, a, b = j["mimic"]
            body += f"<mimic joint={quoteattr(m)} multiplier=\"{a!r}\" offset=\"{b!r}\"/>"
        out.append(f"<joint name={quoteattr(j['name'])} type=\"{j['type']}\">{body}</joint>")
    out.append("</robot>")
    return "".join(out)


FIXED_URDF = urdf_text({
    "name": "fuzz arm ü!", "links": ["base", "l1", "l_2", "l__3", "工具", "_tool"],
    "joints": [
        {"name": "j1", "type": "revolute", "parent": "base", "child": "l1", "xyz": [0, 0, 0.2],
         "rpy": [0, 0, 0], "axis": [0, 0, 1], "lower": -2.5, "upper": 2.5, "velocity": 2.0,
         "mimic": None},
        {"name": "j 2", "type": "revolute", "parent": "l1", "child": "l_2",
         "xyz": [0.05, 0, 0.1], "rpy": [0.3, 0, 0], "axis": [0, 1, 1e-3], "lower": -1.5,
         "upper": 1.8, "velocity": 2.0, "mimic": None},
        {"name": "j__3", "type": "prismatic", "parent": "l_2", "child": "l__3",
         "xyz": [0.3, 0, 0], "rpy": [0, 0.2, 0], "axis": [1e200, 0, 1e200], "lower": -0.1,
         "upper": 0.3, "velocity": 1.0, "mimic": None},
        {"name": "j4", "type": "continuous", "parent": "l__3", "child": "工具",
         "xyz": [0.1, 0.05, 0], "rpy": [0, 0, 0.5], "axis": [1, 0, 0], "lower": 0,
         "upper": 0, "velocity": 3.0, "mimic": None},
        {"name": "jm", "type": "revolute", "parent": "工具", "child": "_tool",
         "xyz": [0.08, 0, 0], "rpy": [0, 0, 0], "axis": [0, 0, 1], "lower": -3, "upper": 3,
         "velocity": 3.0, "mimic": ("j1", 0.5, 0.1)},
    ]})
FIXED_DH = {"a": [0.1, 0.4, 0.0, 0.3], "d": [0.3, 0.0, 0.1, 0.05],
            "alpha": [math.pi / 2, 0.0, -math.pi / 2, 0.4], "theta": [0, 0.2, 0, 0],
            "joint_types": "RRPR", "lower": [-2.5, -2.0, 0.0, -3.0], "upper": [2.5, 2.0, 0.4, 3.0],
            "name": "fuzz dh__4"}
#: Fixed robots, built once per process: compiled for the compiled methods (one C library per
#: robot and task kind), else on CasADi's VM (no compile per task kind; the compiled paths of
#: every method are compared in test_every_method_gives_the_same_answer_on_the_three_paths).
POOL = ["ur5", "panda", "rrp_polar", "planar2r", "fixed_dh", "fixed_urdf"]


@functools.cache
def pool_robot(name: str, compiled: bool = False) -> optik.Robot:
    if name == "fixed_dh":
        return build_dh(FIXED_DH, compile=compiled)
    if name == "fixed_urdf":
        return optik.Robot.from_urdf(FIXED_URDF, compile=compiled)
    return optik.robots.load(name, compile=compiled)


# ============================================================================ targets, starts
def draw_config(rng: np.random.Generator, robot: optik.Robot) -> np.ndarray:
    lo, hi = robot.sampling_bounds()
    return rng.uniform(lo, hi)


def draw_target(data: Any, robot: optik.Robot, frame: str | None) -> tuple[Any, np.ndarray]:
    """A target (and the configuration it came from, or a start-like one)."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="target seed"))
    q = draw_config(rng, robot)
    kind = data.draw(st.sampled_from(["pose", "pose", "position", "planar", "far_pose",
                                      "far_position", "identity", "origin", "zero_q"]),
                     label="target kind")
    f = frame if frame is not None else robot.tip
    if kind == "zero_q":
        q = np.zeros(robot.dof)
    T = robot.fk(q, f) if f is not None else np.eye(4)
    if kind in ("pose", "zero_q"):
        return T, q
    if kind == "position":
        return T[:3, 3].copy(), q
    if kind == "planar":
        return T[:2, 3].copy(), q
    if kind == "far_pose":
        T = T.copy()
        T[:3, 3] = 10.0 * T[:3, 3] + rng.choice([-5.0, 5.0], 3)
        return T, q
    if kind == "far_position":
        return 10.0 * T[:3, 3] + 7.0, q
    if kind == "identity":
        return np.eye(4), q
    return np.zeros(3), q


def draw_start(data: Any, robot: optik.Robot, q_target: np.ndarray) -> np.ndarray | None:
    kind = data.draw(st.sampled_from(["none", "random", "random", "outside", "zeros",
                                      "target", "lower"]), label="start kind")
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="start seed"))
    lo, hi = robot.sampling_bounds()
    if kind == "none":
        return None
    if kind == "random":
        return rng.uniform(lo, hi)
    if kind == "outside":
        return np.where(np.isfinite(robot.upper), robot.upper + rng.uniform(0.1, 1.0), hi + 7)
    if kind == "zeros":
        return np.zeros(robot.dof)
    if kind == "target":
        return q_target.copy()
    return lo.copy()


# ============================================================================ options
Draw = Callable[..., Any]
#: Option generators by method name: ``gen(draw, robot, target) -> options``. A method without
#: one gets :func:`generic_options` (its defaults, numbers and flags perturbed).
OPTION_GENERATORS: dict[str, Callable[[Draw, optik.Robot, Any], dict[str, Any]]] = {}


def options_for(*names: str) -> Callable:
    def deco(fn: Callable) -> Callable:
        for n in names:
            OPTION_GENERATORS[n] = fn
        return fn
    return deco


def _maybe(draw: Draw, value: Any) -> dict:
    return value if draw(st.booleans()) else {}


def task_options(draw: Draw, robot: optik.Robot, target: Any) -> dict[str, Any]:
    """task / error / weights for a target, valid or not (an invalid mix must raise)."""
    shape = np.shape(target)
    out: dict[str, Any] = {}
    if shape == (4, 4) and draw(st.booleans()):
        out["task"] = draw(st.sampled_from(["pose", "position", "orientation"]))
    if shape == (4, 4) and draw(st.booleans()):
        out["error"] = draw(st.sampled_from(optik.tasks.ERRORS))
    if draw(st.integers(0, 3)) == 0:
        kind = out.get("task", "pose" if shape == (4, 4) else "position")
        n = {(2,): 2}.get(shape, 6 if kind == "pose" else 3)
        w = np.array(draw(st.lists(st.floats(0.1, 10.0), min_size=n, max_size=n)))
        pattern = draw(st.sampled_from(["all", "no_position", "no_orientation", "one_row",
                                        "tiny"]))
        if pattern == "tiny":
            w = np.full(n, 1e-7)
        elif n == 6 and pattern == "no_position":
            w[:3] = 0
        elif n == 6 and pattern == "no_orientation":
            w[3:] = 0
        elif pattern == "one_row" and n > 1:
            w[0 if n < 6 else 1] = 0
        out["weights"] = w.tolist()
    return out


COMMON = {
    "jacobian": st.sampled_from(["geometric", "exact"]),
    "tol": st.sampled_from([1e-8, 1e-6, 1e-4, 1e-3, np.float32(1e-5)]),
    "tol_q": st.sampled_from([0.0, 1e-12, 1e-10]),
    "max_iter": st.integers(1, 150),
    "norm": st.sampled_from(["2", "max"]),
    "restarts": st.integers(0, 3),
    "seed": st.integers(0, 2**40),
    "clamp_limits": st.booleans(),
    "history": st.booleans(),
}


def _pick(draw: Draw, table: dict[str, Any]) -> dict[str, Any]:
    keys = draw(st.lists(st.sampled_from(sorted(table)), unique=True, max_size=len(table)))
    return {k: draw(table[k]) for k in keys}


@options_for("newton", "dls", "transpose", "hybrid")
def iterative_options(draw: Draw, robot: optik.Robot, target: Any, method: str = "") -> dict:
    extra = {
        "newton": {"singular_tol": st.sampled_from([None, 1e-9, 1e-4, 1e-2])},
        "dls": {"damping": st.sampled_from(["adaptive", 0.0, 1e-4, 0.05, 1.0, np.float32(0.1)])},
        "transpose": {"alpha": st.sampled_from([1e-3, 0.1, 0.5, 1.0]),
                      "line_search": st.sampled_from([None, "armijo"]),
                      "gain": st.sampled_from([None, 0.5, 2.0])},
        "hybrid": {"alpha": st.sampled_from([0.1, 1.0]),
                   "line_search": st.sampled_from([None, "armijo"]),
                   "singular_tol": st.sampled_from([1e-6, 1e-3]),
                   "switch_tol": st.sampled_from([1e-3, 0.1, 1.0, 10.0])},
    }[method]
    return {**task_options(draw, robot, target), **_pick(draw, {**COMMON, **extra}),
            "timeout": 2.0}


@options_for("lm", "auto")
def compiled_options(draw: Draw, robot: optik.Robot, target: Any, method: str = "") -> dict:
    table = {"tol": st.sampled_from([1e-8, 1e-6, 1e-4]),
             "tol_angle": st.sampled_from([1e-7, 1e-5, 1e-3]),
             "max_iter": st.integers(1, 40), "restarts": st.integers(0, 40),
             "seed": st.integers(0, 2**40), "select": st.sampled_from(["first", "closest",
                                                                       "manipulability"])}
    out = {**_pick(draw, table), "timeout": None}  # deterministic: the starts bound the work
    if method == "auto":
        out.update(task_options(draw, robot, target))
    return out


@options_for("analytic")
def analytic_options(draw: Draw, robot: optik.Robot, target: Any, method: str = "") -> dict:
    out = _pick(draw, {"limits": st.sampled_from(["flag", "filter"]),
                       "tol": st.sampled_from([1e-9, 1e-6])})
    if robot.name.endswith("rexarm4"):
        out["phi"] = draw(st.floats(-math.pi, math.pi))
    return out


@options_for("nlp")
def nlp_options(draw: Draw, robot: optik.Robot, target: Any, method: str = "") -> dict:
    return {**_pick(draw, {"tol": st.sampled_from([1e-6, 1e-4]),
                           "tol_angle": st.sampled_from([1e-5, 1e-3]),
                           "restarts": st.integers(0, 1), "seed": st.integers(0, 100),
                           "relax_limits": st.sampled_from([0.0, 0.1, 0.5]),
                           "elastic_restarts": st.integers(0, 2),
                           "rescue": st.sampled_from([None, False])}),
            "timeout": 5.0}


def generic_options(draw: Draw, robot: optik.Robot, target: Any, method: str = "") -> dict:
    """For a method without a generator: its numeric defaults scaled, its flags flipped."""
    out: dict[str, Any] = {}
    for name, default in optik.method_options(method).items():
        if not draw(st.booleans()):
            continue
        if isinstance(default, bool):
            out[name] = not default
        elif isinstance(default, float) and name != "timeout":
            out[name] = default * draw(st.sampled_from([0.5, 2.0]))
    if "timeout" in optik.method_options(method):
        out["timeout"] = 5.0
    return out


def draw_options(draw: Draw, method: str, robot: optik.Robot, target: Any) -> dict:
    gen = OPTION_GENERATORS.get(method, generic_options)
    return gen(draw, robot, target, method=method)


def tolerances(method: str, opts: dict) -> tuple[float, float]:
    """The success tolerances [m], [rad] a method promises with ``opts``."""
    d = optik.method_options(method)
    tol = float(opts.get("tol", d.get("tol", 1e-6)))
    angle = opts.get("tol_angle", d.get("tol_angle"))
    return tol, float(tol if angle is None else angle)  # classical: None follows tol


# ============================================================================ checks
def _finite_number(x: Any, what: str) -> None:
    assert isinstance(x, float | int | np.floating | np.integer) and not isinstance(x, bool), \
        (what, x)
    assert math.isfinite(float(x)) and float(x) >= 0, (what, x)


def task_errors(robot: optik.Robot, q: np.ndarray, target: Any, opts: dict,
                frame: str | None) -> tuple[float, float | None]:
    """Position [m] and orientation [rad] errors at ``q`` on the constrained components, by
    robot.fk; the orientation is ``None`` when only some rotation rows are weighted."""
    T = robot.fk(q, frame)
    t = np.asarray(target, dtype=float)
    w = None if opts.get("weights") is None else np.asarray(opts["weights"], dtype=float)
    if t.shape in ((2,), (3,)):
        rows = [i for i in range(t.shape[0]) if w is None or w[i] > 0]
        return float(np.linalg.norm((t - T[: t.shape[0], 3])[rows])), 0.0
    task = opts.get("task") or "pose"
    full = {"pose": 6, "position": 3, "orientation": 3}[task]
    w = np.ones(full) if w is None else w
    lin_w = w[:3] if task in ("pose", "position") else np.zeros(3)
    ang_w = w[-3:] if task in ("pose", "orientation") else np.zeros(3)
    dp = t[:3, 3] - T[:3, 3]
    if opts.get("error") == "body_twist":
        dp = T[:3, :3].T @ dp
    pos = float(np.linalg.norm(dp[lin_w > 0]))
    if (ang_w > 0).all():
        return pos, angle(T[:3, :3], t[:3, :3])
    return pos, (0.0 if not (ang_w > 0).any() else None)


def check_result(robot: optik.Robot, res: Any, target: Any, method: str, opts: dict,
                 frame: str | None) -> None:
    """Every field finite and typed; a success is real (FK of q vs the target, the limits)."""
    assert isinstance(res, optik.IKResult), type(res)
    q = res.q
    assert isinstance(q, np.ndarray) and q.shape == (robot.dof,) and q.dtype == np.float64
    assert np.isfinite(q).all(), q
    for f in ("position_error", "orientation_error", "error_norm", "time"):
        _finite_number(getattr(res, f), f)
    assert isinstance(res.status, optik.Status)
    assert isinstance(res.success, bool | np.bool_)
    assert isinstance(res.iterations, int | np.integer) and res.iterations >= 0
    assert np.isfinite(res.history.q).all() and np.isfinite(res.history.error).all()
    if res.success:
        tol_p, tol_r = tolerances(method, opts)
        pos, rot = task_errors(robot, q, target, opts, frame)
        slack = 1.0 + 1e-7
        assert pos <= tol_p * slack + 1e-13, ("false success: position", pos, tol_p, res)
        if rot is not None:
            assert rot <= tol_r * slack + 1e-12, ("false success: rotation", rot, tol_r, res)
        lo, hi = robot.lower, robot.upper
        assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9), ("outside limits", q, res)
        assert res.status == optik.Status.CONVERGED, res


def call(fn: Callable, *args: Any, **kwargs: Any) -> Any:
    """``fn(...)``, or ``None`` when it raised an OptikError (anything else propagates)."""
    name = getattr(fn, "__name__", "call")
    try:
        out = fn(*args, **kwargs)
    except optik.OptikError as exc:
        assert str(exc), type(exc)  # every error says what is wrong
        event(f"{name}: {type(exc).__name__}")
        return None
    event(f"{name}: " + (f"{out.status} success={out.success}"
                         if isinstance(out, optik.IKResult) else "ok"))
    return out


def robot_for(data: Any, method: str) -> optik.Robot:
    """A robot for ``method``: random (CasADi VM, no compile) or from the compiled pool."""
    kind = data.draw(st.sampled_from(["pool", "dh", "analytic", "urdf"]), label="robot kind")
    compiled = method in ("lm", "auto") and HAS_CC
    if compiled:
        kind = "pool"  # one C library per robot: the pool keeps the compile count small
    if kind == "pool":
        return pool_robot(data.draw(st.sampled_from(POOL), label="pool robot"), compiled)
    if kind == "urdf":
        spec = data.draw(urdf_specs(max_joints=5), label="urdf")
        r = call(optik.Robot.from_urdf, spec["text"], compile=False)
        return r if r is not None else pool_robot("fixed_urdf")  # no moving joint
    spec = data.draw(dh_specs(5) if kind == "dh" else analytic_specs(), label="dh")
    return build_dh(spec)


def frame_for(data: Any, robot: optik.Robot) -> str | None:
    if robot.tip is not None and data.draw(st.integers(0, 3)) > 0:
        return None
    return data.draw(st.sampled_from(sorted(robot.frames)), label="frame")


# ============================================================================ robots
@budget(25)
@given(spec=dh_specs())
def test_dh_robots_match_the_textbook_formulas(spec):
    r = build_dh(spec)
    rng = np.random.default_rng(0)
    for q in (np.zeros(r.dof), draw_config(rng, r)):
        T = r.fk(q)
        np.testing.assert_allclose(T, dh_fk(spec, q), atol=1e-10)
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-10)
        J = r.jacobian(q)
        h = 1e-6
        for i in range(r.dof):
            dq = np.zeros(r.dof)
            dq[i] = h
            Tp, Tm = dh_fk(spec, q + dq), dh_fk(spec, q - dq)
            np.testing.assert_allclose(J[:3, i], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-6)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T
            np.testing.assert_allclose(J[3:, i], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-6)
    assert r.dof == len(spec["a"])
    np.testing.assert_array_equal(r.velocity_limits, spec.get("velocity", [np.inf] * r.dof))


@budget(25)
@given(spec=urdf_specs(), data=st.data())
def test_urdf_robots_load_or_raise_and_match_a_hand_written_fk(spec, data):
    moving = [j for j in spec["joints"] if j["type"] != "fixed"]
    try:
        r = optik.Robot.from_urdf(spec["text"], compile=False)
    except optik.OptikError as exc:
        assert not moving, exc  # a valid generated file only fails without a moving joint
        assert "no moving joint" in str(exc)
        return
    assert r.name == spec["name"]
    assert r.dof == sum(1 for j in moving if not j["mimic"])
    assert set(r.frames) == set(spec["links"])
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    q = draw_config(rng, r)
    for link in spec["links"]:
        np.testing.assert_allclose(r.fk(q, link), urdf_fk(spec, r, q, link), atol=1e-9,
                                   err_msg=link)
    tip = data.draw(st.sampled_from(sorted(r.tips)))
    J = r.jacobian(q, tip)
    h = 1e-6
    for i in range(r.dof):
        dq = np.zeros(r.dof)
        dq[i] = h
        fd = (urdf_fk(spec, r, q + dq, tip)[:3, 3] - urdf_fk(spec, r, q - dq, tip)[:3, 3]) / (2 * h)
        np.testing.assert_allclose(J[:3, i], fd, atol=1e-6)


# ============================================================================ solve
@budget(60)
@given(method=st.sampled_from(method_names()), data=st.data())
@example(method="dls", data=None)  # issue 7 item 2 and this fuzz's finds: _explicit_examples
def test_solve_never_lies_and_never_crashes(method, data):
    if data is None:  # the explicit examples
        return _explicit_examples()
    robot = robot_for(data, method)
    frame = frame_for(data, robot)
    target, q_t = draw_target(data, robot, frame)
    q0 = draw_start(data, robot, q_t)
    opts = draw_options(data.draw, method, robot, target)
    if frame is not None:
        opts["frame"] = frame
    res = call(optik.solve, robot, target, method=method, q0=q0, **opts)
    if res is not None:
        check_result(robot, res, target, method, opts, frame)
        if opts.get("weights") is None:  # the reported errors are the true ones
            pos, rot = task_errors(robot, res.q, target, opts, frame)
            assert res.position_error == pytest.approx(pos, rel=1e-6, abs=1e-9)
            if rot is not None:
                assert res.orientation_error == pytest.approx(rot, rel=1e-6, abs=1e-8)
        again = optik.solve(robot, target, method=method, q0=q0, **opts)
        if optik.Status.TIMEOUT in (res.status, again.status):
            # the time budget (a clock) cut one of the two runs: where it stopped them is the
            # machine's load, not the seed (the CI draw: 76 transpose steps, 0.9 s quiet, over
            # the 2 s budget loaded)
            event("solve: timeout, not compared")
            return
        assert again.q.tobytes() == res.q.tobytes(), "same seed, different answer"
        assert again.status == res.status and again.success == res.success


def _explicit_examples() -> None:
    """Failing cases of issue 7 and of this fuzz, kept as explicit examples."""
    p = pool_robot("panda", True)
    rng = np.random.default_rng(0)
    q, q0 = rng.uniform(p.lower, p.upper), rng.uniform(p.lower, p.upper)
    T = p.fk(q)
    for method in ("newton", "dls", "transpose", "hybrid", "auto"):
        for opts in ({"weights": [1e-7] * 6}, {"error": "quaternion", "tol": 1e-3}):
            res = optik.solve(p, T, method=method, q0=q0, **opts)
            check_result(p, res, T, method, opts, None)
        res = optik.solve(p, T[:2, 3], method=method)
        check_result(p, res, T[:2, 3], method, {}, None)


@budget(20)
@given(method=st.sampled_from([m for m in method_names()
                               if registry.get(m).run_all is not None]), data=st.data())
def test_solve_all_returns_only_real_distinct_solutions(method, data):
    robot = robot_for(data, method)
    frame = frame_for(data, robot)
    target, _ = draw_target(data, robot, frame)
    opts = draw_options(data.draw, method, robot, target)
    if "restarts" in optik.method_options(method, all_solutions=True):
        opts["restarts"] = data.draw(st.integers(0, 4))
    if frame is not None:
        opts["frame"] = frame
    sols = call(optik.solve_all, robot, target, method=method, **opts)
    if sols is None:
        return
    assert isinstance(sols, list)
    for res in sols:
        check_result(robot, res, target, method, opts, frame)


@budget(15)
@given(method=st.sampled_from(["auto", "lm", "dls"]), data=st.data())
def test_solve_batch_rows_are_real_and_independent_of_workers(method, data):
    if method == "lm" and not HAS_CC:
        return
    robot = pool_robot(data.draw(st.sampled_from(POOL)), method != "dls" and HAS_CC)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n = data.draw(st.integers(0, 5))
    Q = robot.random_configurations(n, rng=rng)
    Ts = robot.fk_batch(Q) if n else np.zeros((0, 4, 4))
    targets = Ts if data.draw(st.booleans()) else Ts[:, :3, 3]
    if n and data.draw(st.booleans()):
        targets = targets.copy()
        if targets.ndim == 3:  # one far target
            targets[0, :3, 3] = 9.0
        else:
            targets[0] = 9.0
    q0 = data.draw(st.sampled_from([None, "shared", "rows"]))
    q0 = {None: None, "shared": np.zeros(robot.dof),
          "rows": robot.random_configurations(n, rng=rng)}[q0]
    opts = {"restarts": data.draw(st.integers(0, 20)), "seed": data.draw(st.integers(0, 9))}
    out = call(optik.solve_batch, robot, targets, q0=q0, method=method, workers=1, **opts)
    if out is None:
        return
    assert len(out) == n and out.q.shape == (n, robot.dof) and np.isfinite(out.q).all()
    assert np.isfinite(out.position_error).all() and np.isfinite(out.orientation_error).all()
    tol_p, tol_r = tolerances(method, opts)
    for i in np.flatnonzero(out.success):
        pos, rot = task_errors(robot, out.q[i], targets[i], {}, None)
        assert pos <= tol_p * (1 + 1e-7) and (rot is None or rot <= tol_r * (1 + 1e-7)), i
        assert robot.within_limits(out.q[i])
    two = optik.solve_batch(robot, targets, q0=q0, method=method, workers=2, **opts)
    assert two.q.tobytes() == out.q.tobytes()


# ============================================================================ junk
class Weird:
    """An object that pretends to be a number and is not."""

    def __float__(self) -> Any:
        return "not a float"

    def __index__(self) -> Any:
        return "not an int"


JUNK = st.one_of(
    st.sampled_from([None, True, False, "", "abc", "dls", "pose", "adaptive", b"x", 0, -1, 1,
                     0.0, -0.5, 1e308, -1e308, 10**400, -(10**400), math.nan, math.inf,
                     -math.inf, 1j, complex(math.nan, 1), {}, {"a": 1}, set(), (1, 2), [],
                     [[]], [None], [[0] * 7, [0] * 6], ["1", "2", "3"], object(), Weird(),
                     Ellipsis, type, len, slice(1), np.float32(1e-6), np.int64(2), np.bool_(1),
                     np.array([]), np.zeros((2, 2)), np.array(["a", "b", "c"]), np.full(7, np.nan),
                     np.full((4, 4), np.inf), np.array([1 + 1j] * 3), np.zeros(7, dtype=object),
                     np.datetime64("2020-01-01"), np.zeros(3, dtype=[("x", "f8")]),
                     np.full(6, 1e300), np.eye(4) * 1e300, np.ones((4, 4))]),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=8),
    st.lists(st.lists(st.integers(-2, 2), max_size=4), max_size=4),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=3),
    st.integers(), st.floats(),
)


# Bugs the fuzz found in code other workers owned, each with its example below; all fixed at
# their causes now (no input is skipped any more).
KNOWN_OWNER_BUGS: list[tuple[Callable[[str, str, Any], bool], str]] = []
KNOWN_EXAMPLES = [("auto", "frame", ["tool"]), ("lm", "frame", {"a": 1}), ("nlp", "W", ""),
                  ("lm", "target", np.array([[1, 0, 0, 1e300], [0, 1, 0, 0], [0, 0, 1, 0],
                                             [0, 0, 0, 1.0]])),
                  ("analytic", "target", 10**400), ("auto", "target", [[], [0]]),
                  ("auto", "target", np.array([1 + 1j] * 3)),
                  ("analytic", "target", np.array([[1 + 1j] * 4] * 4)),
                  ("solve_batch", "frame", ["tool"]), ("solve_batch", "workers", "abc"),
                  ("nlp", "W", 1j), ("solve_batch", "targets", ""),
                  ("solve_batch", "targets", [[object()]]), ("solve_batch", "q0", "x")]


def known_bug(fn: str, arg: str, junk: Any) -> bool:
    return any(pred(fn, arg, junk) for pred, _ in KNOWN_OWNER_BUGS)


def _huge(x: Any) -> bool:
    if isinstance(x, int) and not isinstance(x, bool):
        return abs(x) > 1e300
    try:
        a = real_array(x, "x")
    except optik.OptikError:
        return False
    return bool(np.any(np.abs(a[np.isfinite(a)]) > 1e150)) if a.size else False


def _real(x: Any) -> bool:
    """Whether ``x`` is an array of real numbers (what a target must be)."""
    try:
        real_array(x, "x")
    except optik.OptikError:
        return False
    return True


def _hashable(x: Any) -> bool:
    try:
        hash(x)
    except TypeError:
        return False
    return True


def _junk_call(method: str, arg: str, junk: Any, robot: optik.Robot) -> None:
    target = robot.fk(np.full(robot.dof, 0.2))
    kwargs: dict[str, Any] = {}
    spec = optik.method_options(method)
    if "timeout" in spec and arg != "timeout":
        kwargs["timeout"] = 0.3  # junk max_iter / restarts (10**400) stay bounded in time
    if method == "lm" or method == "auto":
        kwargs.setdefault("restarts", 20)
    args: dict[str, Any] = {"robot": robot, "target": target, "method": method, "q0": None}
    if arg in args:
        args[arg] = junk
    else:
        kwargs[arg] = junk
    if arg == "restarts" and "timeout" not in spec:
        return
    if known_bug(method, arg, junk):
        return  # reported to the owner, kept failing as an xfail test below
    res = call(optik.solve, args["robot"], args["target"], method=args["method"],
               q0=args["q0"], **kwargs)
    if res is not None:
        m = args["method"]
        check_result(robot, res, args["target"], m, kwargs, kwargs.get("frame"))


@budget(150)
@given(method=st.sampled_from(method_names()), data=st.data(), junk=JUNK)
@example(method="dls", data=None, junk=[[0] * 7, [0] * 6])
def test_junk_in_any_argument_is_an_optik_error_or_a_true_result(method, data, junk):
    robot = pool_robot("panda" if method != "analytic" else "ur5", method in ("lm", "auto"))
    if data is None:
        with pytest.raises(optik.OptikError):
            robot.fk(junk)
        return
    names = ["robot", "target", "method", "q0", *optik.method_options(method), "bogus_option"]
    arg = data.draw(st.sampled_from(names), label="argument")
    _junk_call(method, arg, junk, robot)


@pytest.mark.parametrize("method, arg, junk", KNOWN_EXAMPLES,
                         ids=[f"{m}-{a}-{i}" for i, (m, a, _) in enumerate(KNOWN_EXAMPLES)])
def test_former_owner_bugs_are_fixed(method, arg, junk):
    robot = pool_robot("panda" if method != "analytic" else "ur5",
                       method in ("lm", "auto", "solve_batch") and HAS_CC)
    T = robot.fk(np.full(robot.dof, 0.2))
    if method == "solve_batch":
        with pytest.raises(optik.OptikError):
            optik.solve_batch(robot, **{"targets": T[None], arg: junk})
        return
    kwargs = {"target": T, arg: junk}
    try:
        res = optik.solve(robot, kwargs.pop("target"), method=method, **kwargs)
    except optik.OptikError:
        return
    check_result(robot, res, T if arg != "target" else junk, method, kwargs, None)


@budget(60)
@given(junk=JUNK, data=st.data())
def test_junk_to_the_robot_api_is_an_optik_error(junk, data):
    r = pool_robot("fixed_urdf")
    fn = data.draw(st.sampled_from(["fk", "jacobian", "fk_jacobian", "fk_batch", "frame",
                                    "reference", "from_urdf", "from_dh", "method_options",
                                    "solve_all", "solve_batch", "q0_batch", "all_option",
                                    "batch_option"]))
    q = np.full(r.dof, 0.1)
    if fn in ("fk", "jacobian", "fk_jacobian", "fk_batch"):
        out = call(getattr(r, fn), junk)
    elif fn == "frame":
        out = call(r.fk, q, frame=junk)
    elif fn == "reference":
        out = call(r.jacobian, q, reference=junk)
    elif fn == "from_urdf":
        out = call(optik.Robot.from_urdf, junk, compile=False)
    elif fn == "from_dh":
        key = data.draw(st.sampled_from(["a", "d", "alpha", "theta", "joint_types", "lower",
                                         "upper", "velocity", "base", "tool", "name",
                                         "joint_names", "convention"]))
        out = call(build_dh, {**FIXED_DH, key: junk})
    elif fn == "method_options":
        out = call(optik.method_options, junk)
    elif fn == "solve_all":
        out = call(optik.solve_all, r, junk, method="dls", restarts=2)
    elif fn == "solve_batch":
        if known_bug("solve_batch", "targets", junk):
            return
        out = call(optik.solve_batch, r, junk, method="lm" if HAS_CC else "dls", restarts=5)
    elif fn == "q0_batch":
        if known_bug("solve_batch", "q0", junk):
            return
        out = call(optik.solve_batch, r, r.fk(q)[None], q0=junk, restarts=5)
    elif fn == "all_option":
        m = data.draw(st.sampled_from([m for m in method_names()
                                       if registry.get(m).run_all is not None]))
        key = data.draw(st.sampled_from(sorted(optik.method_options(m, all_solutions=True))))
        opts = {"restarts": 2, "timeout": 0.3} if m != "analytic" else {}
        opts[key] = junk
        robot = r if m != "analytic" else pool_robot("ur5")
        sols = call(optik.solve_all, robot, robot.fk(np.full(robot.dof, 0.1)), method=m,
                    **opts)
        for res in sols or []:
            check_result(robot, res, robot.fk(np.full(robot.dof, 0.1)), m, opts, opts.get(
                "frame") if isinstance(opts.get("frame"), str) else None)
        return
    else:
        key = data.draw(st.sampled_from(["workers", "restarts", "seed", "tol", "tol_angle",
                                         "max_iter", "select", "timeout", "frame", "bogus"]))
        if known_bug("solve_batch", key, junk):
            return
        opts = {"restarts": 5, "timeout": 0.3, key: junk}
        out = call(optik.solve_batch, r, r.fk(np.stack([q, -q])), **opts)
        if out is not None:
            assert np.isfinite(out.q).all()
        return
    if out is not None and fn in ("fk", "fk_batch"):
        assert np.isfinite(np.asarray(out)).all()


# ============================================================================ three paths
_PATHS = r"""
import json, math, sys, numpy as np, optik
sys.path.insert(0, sys.argv[1])
from tests.test_fuzz import FIXED_DH, FIXED_URDF, build_dh
large = sys.argv[2] == "1"
make = {"panda": lambda: optik.robots.load("panda"), "ur5": lambda: optik.robots.load("ur5"),
        "fixed_dh": lambda: build_dh(FIXED_DH, compile=True),
        "fixed_urdf": lambda: optik.Robot.from_urdf(FIXED_URDF)}
robots = {n: make[n]() for n in (make if large else ("ur5",))}
skip = {"auto", "lm"} if optik.build.backend() == "casadi" else set()
out = {"backend": optik.build.backend()}
for name, r in robots.items():
    rng = np.random.default_rng(11)
    for k in range(4 if large else 2):
        q, q0 = r.random_configurations(2, rng=rng)
        T = r.fk(q)
        for m in optik.solvers.method_names():
            if m in skip:
                continue
            d = optik.method_options(m)
            opts = {"timeout": None} if "timeout" in d else {}
            if "restarts" in d:
                opts["restarts"] = 2
            if m == "nlp":  # the default's compiled loop has no VM twin (its rescue,
                opts["plugin"] = "sqpmethod"  # sqpmethod, runs alone until it compiles)
            for tgt in ((T, T[:3, 3]) if large else (T,)):
                key = f"{name}/{k}/{m}/{np.shape(tgt)}"
                try:
                    res = optik.solve(r, tgt, method=m, q0=q0, **opts)
                    out[key] = [res.q.tobytes().hex(), str(res.status), bool(res.success)]
                except optik.OptikError as exc:
                    out[key] = type(exc).__name__
print(json.dumps(out))
"""


def _paths_run(extra: dict[str, str], large: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OPTIK_EXTENSION", "OPTIK_COMPILE")}
    env.update(extra)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    p = subprocess.run([sys.executable, "-c", _PATHS, str(ROOT), "1" if large else "0"],
                       env=env, capture_output=True, text=True, timeout=600, check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not HAS_CC, reason="needs a C compiler for the compiled paths")
@pytest.mark.parametrize("large", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_every_method_gives_the_same_answer_on_the_three_paths(large):
    runs = {label: _paths_run(extra, large) for label, extra in [
        ("extension", {}), ("ctypes", {"OPTIK_EXTENSION": "0"}),
        ("casadi", {"OPTIK_COMPILE": "0"})]}
    assert runs["ctypes"].pop("backend") == "ctypes"
    assert runs["casadi"].pop("backend") == "casadi"
    runs["extension"].pop("backend")
    assert runs["extension"] == runs["ctypes"]
    common = runs["casadi"].keys()
    assert len(common) >= 10
    diff = {k: (runs["extension"][k], runs["casadi"][k]) for k in common
            if runs["extension"][k] != runs["casadi"][k]}
    assert not diff, diff


# ============================================================================ DiffIK
@budget(25)
@given(data=st.data())
def test_diffik_steps_are_finite_and_within_the_limits(data):
    robot = pool_robot(data.draw(st.sampled_from(["panda", "ur5", "fixed_dh", "fixed_urdf"])))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    lo, hi = robot.sampling_bounds()
    q = rng.uniform(lo, hi)
    T = robot.fk(rng.uniform(lo, hi))
    task = optik.FrameTask(T if data.draw(st.booleans()) else T[:3, 3])
    tasks = [task]
    if data.draw(st.booleans()):
        tasks.append(optik.PostureTask(rng.uniform(lo, hi), weight=1e-3))
    ik = call(optik.DiffIK, robot, tasks)
    if ik is None:
        return
    dt = data.draw(st.sampled_from([1e-3, 0.04, 0.5]))
    v = call(ik.step, q, dt)
    if v is not None:
        assert v.shape == (robot.dof,) and np.isfinite(v).all()
        q1 = q + v * dt
        assert np.all(q1 >= robot.lower - 1e-6) and np.all(q1 <= robot.upper + 1e-6)
        vel = robot.velocity_limits
        assert np.all(np.abs(v) <= vel * (1 + 1e-6) + 1e-9)
    junk = data.draw(JUNK)
    which = data.draw(st.sampled_from(["q", "dt"]))
    out = call(ik.step, junk if which == "q" else q, junk if which == "dt" else dt)
    if out is not None:
        assert np.isfinite(out).all()


# ============================================================================ batch sizes and
# continuous joints on every method (issue 17 items 4 and 19)
#: ``workers`` values solve_batch refuses, whatever the method (optik.solvers.batch).
BAD_WORKERS = [-1, 0, True, False, 1.5, "2", 10**6, np.float64(2.0), [2]]


def in_one_turn(robot: optik.Robot, q: np.ndarray) -> bool:
    """Whether the unlimited revolute angles of ``q`` (dof,) or (N, dof) are in (-pi, pi]."""
    free = robot.revolute & np.isinf(robot.lower) & np.isinf(robot.upper)
    a = np.atleast_2d(q)[:, free]
    return bool(np.all((a > -math.pi) & (a <= math.pi)))


@budget(20)
@given(method=st.sampled_from(method_names()), data=st.data())
@example(method="analytic", data=None)  # what the hostile fuzz of issue 17 found
def test_batches_of_any_size_follow_one_rule_on_every_method(method, data):
    if registry.get(method).unavailable():
        return
    if data is None:
        ur5 = pool_robot("ur5")
        out = optik.solve_batch(ur5, np.zeros((0, 4, 4)), method=method)
        assert len(out) == 0 and out.q.shape == (0, 6)
        with pytest.raises(optik.InvalidOptionError, match="workers"):
            optik.solve_batch(ur5, ur5.fk(np.zeros(6))[None], method=method, workers=-1)
        return
    robot = pool_robot(data.draw(st.sampled_from(POOL)), method in ("lm", "auto") and HAS_CC)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n = data.draw(st.integers(0, 3))
    Ts = robot.fk_batch(robot.random_configurations(n, rng=rng)) if n else np.zeros((0, 4, 4))
    targets = Ts if data.draw(st.booleans()) else Ts[:, :3, 3].copy()
    q0 = {None: None, "shared": np.zeros(robot.dof),
          "rows": robot.random_configurations(n, rng=rng)}[
        data.draw(st.sampled_from([None, "shared", "rows"]))]
    d = optik.method_options(method)
    opts = {k: v for k, v in (("restarts", 1), ("timeout", 2.0)) if k in d}
    if method in ("lm", "auto"):
        opts["timeout"] = None
    workers = data.draw(st.one_of(st.none(), st.integers(1, 4), st.sampled_from(BAD_WORKERS)))
    if workers in (None, 1, 2, 3, 4) and type(workers) in (int, type(None)):
        out = call(optik.solve_batch, robot, targets, q0=q0, method=method, workers=workers,
                   **opts)
    else:  # refused first, by every method, whatever else is wrong
        with pytest.raises(optik.InvalidOptionError, match="workers"):
            optik.solve_batch(robot, targets, q0=q0, method=method, workers=workers, **opts)
        return
    if out is None:
        return
    assert len(out) == n and out.q.shape == (n, robot.dof) and np.isfinite(out.q).all()
    for f in ("success", "status", "iterations", "position_error", "orientation_error",
              "starts"):
        assert getattr(out, f).shape == (n,), f
    assert in_one_turn(robot, out.q)


@budget(25)
@given(method=st.sampled_from(method_names()), data=st.data())
@example(method="auto", data=None)  # the default, on unlimited joints (issue 17 item 4)
def test_unlimited_revolute_angles_stay_in_one_turn_on_every_method(method, data):
    if registry.get(method).unavailable():
        return
    if data is None:
        r = pool_robot("planar2r", HAS_CC)
        q = np.array([0.4, -2.2])
        res = optik.solve(r, r.fk(q), method=method, q0=q + np.array([2 * math.pi, -4 * math.pi]))
        assert res.success and in_one_turn(r, res.q), res.q
        return
    robot = robot_for(data, method)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="seed"))
    free = robot.revolute & np.isinf(robot.lower) & np.isinf(robot.upper)
    event(f"unlimited joints: {int(free.sum())}")
    q_t = draw_config(rng, robot)
    frame = None if robot.tip is not None else sorted(robot.tips)[0]
    T = robot.fk(q_t, frame)
    target = T if data.draw(st.booleans()) else T[:3, 3].copy()
    # a start some whole turns away from the answer on every unlimited joint
    q0 = q_t + 2 * math.pi * rng.integers(-3, 4, robot.dof) * free \
        + rng.uniform(-1e-3, 1e-3, robot.dof)
    opts = draw_options(data.draw, method, robot, target)
    if frame is not None:
        opts["frame"] = frame
    res = call(optik.solve, robot, target, method=method, q0=q0, **opts)
    if res is not None:
        assert in_one_turn(robot, res.q), (method, res.q)
    if registry.get(method).run_all is not None:
        sols = call(optik.solve_all, robot, target, method=method, q0=q0,
                    **{**opts, **({"restarts": 2} if "restarts" in opts else {})})
        for s in sols or []:
            assert in_one_turn(robot, s.q), (method, "solve_all", s.q)
    B = call(optik.solve_batch, robot, np.stack([target, target]), q0=np.stack([q0, q_t]),
             method=method, **opts)
    if B is not None:
        assert in_one_turn(robot, B.q), (method, "solve_batch", B.q)


# ============================================================================ NLP plugin options
# Issue 17, item 17: unknown or mistyped plugin options reached CasADi (multi-line assertion
# text) or raised TypeError; every one is now an InvalidOptionError naming its path.
_NLP_OPTION_NAMES = {
    "sqpmethod": ["max_iter", "tol_pr", "tol_du", "min_step_size", "print_time", "qpsol",
                  "qpsol_options", "hessian_approximation", "convexify_strategy",
                  "error_on_fail", "foo", "maxiter", "", "max_iter "],
    "ipopt": ["ipopt", "print_time", "error_on_fail", "bound_consistency", "bogus"],
}
_IPOPT_NAMES = ["max_iter", "tol", "print_level", "acceptable_tol", "mu_strategy",
                "bogus_opt", "linear_solver", "max_wall_time"]
_QPSOL_NAMES = ["max_iter", "print_iter", "constr_viol_tol", "bogus"]
_PLUGIN_VALUES = st.one_of(
    st.sampled_from([None, True, False, 0, 1, -1, 50, 2.5, 1e-8, math.nan, math.inf,
                     10**30, "x", "qrqp", "qpoases", "exact", "adaptive", "", {1, 2},
                     frozenset(), (), [1, "a"], b"x", object(), np.float64(1e-6),
                     np.int64(3), np.array([1.0])]),
    st.integers(), st.floats(), st.text(max_size=4))


@st.composite
def plugin_options(draw: Draw, plugin: str) -> dict:
    out: dict[Any, Any] = {}
    for key in draw(st.lists(st.sampled_from(_NLP_OPTION_NAMES[plugin]), max_size=3)):
        if key == "ipopt":
            out[key] = {k: draw(_PLUGIN_VALUES) for k in draw(
                st.lists(st.sampled_from(_IPOPT_NAMES), min_size=1, max_size=2))}
        elif key == "qpsol_options":
            out[key] = {k: draw(_PLUGIN_VALUES) for k in draw(
                st.lists(st.sampled_from(_QPSOL_NAMES), min_size=1, max_size=2))}
        else:
            out[key] = draw(_PLUGIN_VALUES)
    if draw(st.booleans()) and not out:
        out[draw(st.sampled_from([1, None, ("a",)]))] = 1
    return out


@budget(30)
@given(data=st.data())
def test_nlp_plugin_options_are_an_option_error_or_a_true_result(data):
    robot = pool_robot("ur5")
    plugin = data.draw(st.sampled_from(["sqpmethod", "ipopt"]))
    options = data.draw(plugin_options(plugin))
    q = np.array([0.3, -1.0, 1.2, 0.1, 0.5, 0.2])
    target = robot.fk(q)[:3, 3]
    try:
        res = optik.solve(robot, target, method="nlp", plugin=plugin, plugin_options=options,
                          q0=q + 0.1)
    except optik.InvalidOptionError as exc:
        assert exc.option and "\n" not in str(exc), str(exc)
        event(f"nlp options: InvalidOptionError {exc.option.split('[')[0]}")
        return
    except optik.OptikError as exc:  # e.g. an unknown qpsol: a SolverNotFoundError
        assert str(exc) and "\n" not in str(exc)
        event(f"nlp options: {type(exc).__name__}")
        return
    event(f"nlp options: {res.status}")
    assert np.isfinite(res.q).all() and isinstance(res.status, optik.Status)
    if res.success:
        assert np.linalg.norm(robot.fk(res.q)[:3, 3] - target) <= 1e-6


# ============================================================================ DiffIK setters, CLIK
# arguments (issue 17 items 5, 6, 14, 16): every change is applied or refused with an
# OptikError, and what runs afterwards is finite (never NaN, never a raw Python error).
def _robot_and_configurations(data: Any) -> tuple[optik.Robot, Callable[[], np.ndarray]]:
    """A pool robot and a drawer of seeded configurations within its sampling bounds."""
    robot = pool_robot(data.draw(st.sampled_from(["panda", "ur5", "fixed_dh"])))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    lo, hi = robot.sampling_bounds()
    return robot, lambda: rng.uniform(lo, hi)


_DIFFIK_TARGETS = ["ik.damping", "ik.lm_damping", "ik.W", "ik.jacobian", "ik.tasks",
                   "ik.equality", "ik.limits", "ik.robot", "ik.qp", "ik.solver",
                   "frame.gain", "frame.weights", "frame.target", "frame.frame", "frame.error",
                   "frame.kind", "frame.priority", "posture.q_ref", "posture.weight",
                   "posture.gain", "ik.tasks[0]", "ik.tasks.append"]


@budget(40)
@given(data=st.data(), junk=JUNK)
def test_diffik_setters_apply_or_refuse_and_steps_stay_finite(data, junk):
    robot, draw = _robot_and_configurations(data)
    q = draw()
    frame = optik.FrameTask(robot.fk(draw()))
    posture = optik.PostureTask(draw(), weight=1e-3)
    ik = optik.DiffIK(robot, [frame, posture])
    target = data.draw(st.sampled_from(_DIFFIK_TARGETS))
    obj = {"ik": ik, "frame": frame, "posture": posture}[target.split(".")[0]]
    attr = target.split(".", 1)[1]
    if attr == "tasks[0]":
        call(ik.tasks.__setitem__, 0, junk)
    elif attr == "tasks.append":
        ik.tasks.append(junk)
    else:
        call(setattr, obj, attr, junk)
    dt = data.draw(st.sampled_from([1e-3, 0.04]))
    v = call(ik.step, q, dt)
    if v is not None:
        assert v.shape == (robot.dof,) and np.isfinite(v).all()
    res = call(ik.solve_step, q, dt)  # never raises on a failed QP: only on bad input
    if res is not None:
        assert np.isfinite(res.v).all() and res.status in optik.qp.STATUSES
        if res.found and v is not None and any(  # junk = [] removes the limits: allowed
                isinstance(lim, optik.JointVelocityLimit) for lim in ik.limits.limits):
            vel = ik.limits.robot.velocity_limits
            assert np.all(np.abs(res.v) <= vel * (1 + 1e-6) + 1e-9)
    out = call(ik.track, q, lambda t: frame.target, dt, steps=2)
    if out is not None:
        assert np.isfinite(out.q).all() and np.isfinite(out.qdot).all()


_CLIK_ARGS = ["dt", "steps", "duration", "q0", "frame", "weights", "tol", "tol_angle",
              "stop_at_tol", "max_speed", "x_d", "xdot_d", "gain", "damping", "singular_tol",
              "secondary"]


@budget(40)
@given(data=st.data(), junk=JUNK)
def test_clik_arguments_junk_is_an_optik_error_or_a_true_run(data, junk):
    from optik import clik

    robot, draw = _robot_and_configurations(data)
    q0 = draw()
    x_d = robot.fk(draw())[:3, 3]
    arg = data.draw(st.sampled_from(_CLIK_ARGS))
    kind = data.draw(st.sampled_from(["pinv", "transpose", "newton", "qp"]))
    make, takes = {"pinv": (clik.PseudoInverse, ("gain", "damping", "singular_tol", "secondary")),
                   "transpose": (clik.Transpose, ("gain",)),
                   "newton": (clik.OnlineNewton, ("singular_tol",)),
                   "qp": (clik.DiffIKScheme, ("gain",))}[kind]
    scheme = call(make, **({arg: junk} if arg in takes else {}))
    if scheme is None:
        return
    xd_value = junk if arg == "xdot_d" else None
    x_value = junk if arg == "x_d" else x_d

    def trajectory(t):
        return x_value, xd_value

    kw: dict[str, Any] = {"q0": q0, "dt": 0.04, "steps": 3}
    if arg in ("dt", "steps", "q0", "frame", "weights", "tol", "tol_angle", "stop_at_tol",
               "max_speed"):
        kw[arg] = junk
    elif arg == "duration":
        kw.pop("steps")
        kw["duration"] = junk
    # a junk integer or float for steps / duration is often a valid count of up to a million
    # steps (one clean-clone run spent 14 minutes in one such draw): the run's size limit is
    # lowered for the fuzz, so that both sides of it are drawn and a run stays short
    from optik.solvers.differential import tracking

    with mock.patch.object(tracking, "MAX_STEPS", 300):
        res = call(clik.track, robot, scheme, trajectory, **kw)
    if res is not None:
        assert res.status in clik.RUN_STATUSES
        assert np.isfinite(res.q).all() and np.isfinite(res.qdot).all()
        assert res.q.shape[0] == res.qdot.shape[0] + 1 == res.t.shape[0]
        assert res.steps <= 300


# ============================================================================ scenes in solve,
# solve_batch (every success re-checked by FK and by coal's exact distances >= margin - 1e-6)
#: coal may find a success this far below the margin [m] (CollisionCheck's tolerance).
COLLISION_TOL = 1e-6
_ERD = None


def _erd_dir() -> Path | None:
    global _ERD
    if _ERD is None:
        from .conftest import erd_robots_dir

        _ERD = erd_robots_dir() or False
    return _ERD or None


@functools.cache
def collision_robot(name: str) -> optik.Robot:
    """``panda``: the Panda of panda_collision.urdf with its SRDF (compiled); ``ur5``: the
    built-in UR5 (closed form) with a ball on every link."""
    from optik.geometry import Sphere

    if name == "ur5":
        ur5 = optik.robots.load("ur5", compile=HAS_CC)
        for f in ur5.frames[1:]:
            ur5.collision.add(f, Sphere(0.05))
        return ur5
    d = _erd_dir()
    assert d is not None
    return optik.Robot.from_urdf(d / "panda_description/urdf/panda_collision.urdf",
                                 "panda_link0", "panda_hand_tcp",
                                 srdf=d / "panda_description/srdf/panda.srdf")


@st.composite
def scenes(draw: Draw, robot: optik.Robot) -> Any:
    """A random scene (an ``optik.Scene``, a list of shapes, one shape) of every kind the rows
    know, some allowing a link; sometimes junk in one object."""
    from optik.geometry import Box, Capsule, Cylinder, Plane, Sphere
    from optik.spatial import exp_so3, make_transform

    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    objs: list[Any] = []
    for i in range(draw(st.integers(0, 4))):
        kind = draw(st.sampled_from(["sphere", "box", "capsule", "cylinder", "plane"]))
        pose = make_transform(exp_so3(rng.normal(size=3)),
                              [rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7),
                               rng.uniform(0.0, 1.0)])
        name = f"o{i}"
        if kind == "sphere":
            objs.append(Sphere(float(rng.uniform(0.02, 0.15)), center=pose[:3, 3], name=name))
        elif kind == "box":
            objs.append(Box(rng.uniform(0.02, 0.4, 3), pose, name=name))
        elif kind == "capsule":
            objs.append(Capsule(float(rng.uniform(0.01, 0.08)), float(rng.uniform(0.05, 0.5)),
                                pose, name=name))
        elif kind == "cylinder":
            objs.append(Cylinder(float(rng.uniform(0.01, 0.08)),
                                 float(rng.uniform(0.05, 0.5)), pose, name=name))
        else:
            objs.append(Plane(offset=float(rng.uniform(-0.3, 0.05)),
                              allow=list(robot.frames[:2]), name=name))
    form = draw(st.sampled_from(["scene", "scene", "list", "one", "none"]))
    if form == "none":
        return None
    if form == "one" and objs:
        return objs[0]
    return optik.Scene(objs) if form == "scene" else objs


def _distance_check(robot: optik.Robot, q: np.ndarray, scene: Any, margin: float,
                    self_collision: Any) -> None:
    """coal, every checked pair: the minimum signed distance at ``q`` is >= margin - 1e-6."""
    sc = None if scene is None else (scene if isinstance(scene, optik.Scene)
                                     else optik.Scene(scene))
    own = bool(self_collision) if self_collision is not None else sc is not None
    if sc is None and not own:
        return  # nothing asked: the plain solve
    d = robot.distances(q, sc, self_collision=bool(own))
    if len(d.distance):
        assert d.min_distance >= margin - COLLISION_TOL, ("false success: collision",
                                                          d.min_distance, margin, d.closest)


def _scene_call_options(data: Any, robot: optik.Robot, method: str) -> tuple[dict, Any, float]:
    """scene / margin / self_collision (valid, or junk in one of them) and a few options."""
    scene = data.draw(scenes(robot), label="scene")
    margin = data.draw(st.sampled_from([0.0, 0.005, 0.01, 0.03]), label="margin")
    own = data.draw(st.sampled_from([None, None, True, False]), label="self_collision")
    opts: dict[str, Any] = {"scene": scene, "margin": margin, "self_collision": own}
    junk_in = data.draw(st.sampled_from([None] * 9 + ["scene", "margin", "self_collision"]),
                        label="junk in")
    if junk_in is not None:
        opts[junk_in] = data.draw(JUNK, label="junk")
    if method in ("lm", "auto"):
        opts.update(restarts=data.draw(st.integers(0, 30)), timeout=None)
    elif method in ("nlp", "qp"):
        opts.update(restarts=data.draw(st.integers(0, 1)), timeout=2.0)
        if method == "qp":
            opts["max_iter"] = 40
        else:  # the compiled SQP loop too (its minimum-distance row in C once compiled)
            opts["plugin"] = data.draw(st.sampled_from(["sqpmethod", "sqp"]), label="plugin")
    return opts, opts["scene"], opts["margin"]


_SCENE_METHODS = ["lm", "auto", "nlp", "qp", "analytic"]


@pytest.mark.skipif(not HAS_CC, reason="the collision loops need a C compiler")
@budget(10)
@given(method=st.sampled_from(_SCENE_METHODS), data=st.data())
def test_scene_solves_are_collision_free_or_no_success(method, data):
    if method != "analytic" and _erd_dir() is None:
        return
    robot = collision_robot("ur5" if method == "analytic" else "panda")
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="seed"))
    q_t = draw_config(rng, robot)
    T = robot.fk(q_t)
    target = T if method == "analytic" or data.draw(st.booleans()) else T[:3, 3].copy()
    opts, scene, margin = _scene_call_options(data, robot, method)
    q0 = draw_config(rng, robot) if data.draw(st.booleans()) else None
    res = call(optik.solve, robot, target, method=method, q0=q0, **opts)
    if res is None:
        return
    check_result(robot, res, target, method, opts, None)
    if res.success:
        _distance_check(robot, res.q, scene, float(margin), opts["self_collision"])
        if "min_distance" in res.info:
            assert math.isfinite(res.info["min_distance"])
    if method == "analytic":
        for s in call(optik.solve_all, robot, target, method=method, **opts) or []:
            check_result(robot, s, target, method, opts, None)
            if s.success:
                _distance_check(robot, s.q, scene, float(margin), opts["self_collision"])


@pytest.mark.skipif(not HAS_CC, reason="the collision loops need a C compiler")
@budget(8)
@given(data=st.data())
def test_scene_batches_are_collision_free_row_by_row(data):
    if _erd_dir() is None:
        return
    robot = collision_robot("panda")
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="seed"))
    n = data.draw(st.integers(0, 4), label="rows")
    Ts = robot.fk_batch(robot.random_configurations(n, rng=rng)) if n else np.zeros((0, 4, 4))
    targets = Ts if data.draw(st.booleans()) else Ts[:, :3, 3].copy()
    opts, scene, margin = _scene_call_options(data, robot, "lm")
    q0 = robot.random_configurations(n, rng=rng) if data.draw(st.booleans()) else None
    workers = data.draw(st.sampled_from([1, 2]))
    out = call(optik.solve_batch, robot, targets, q0=q0, method="lm", workers=workers, **opts)
    if out is None:
        return
    assert len(out) == n and out.q.shape == (n, robot.dof) and np.isfinite(out.q).all()
    for f in ("position_error", "orientation_error"):
        assert np.isfinite(getattr(out, f)).all(), f
    tol_p, tol_r = tolerances("lm", opts)
    for i in np.flatnonzero(out.success):
        pos, rot = task_errors(robot, out.q[i], targets[i], {}, None)
        assert pos <= tol_p * (1 + 1e-7) and (rot is None or rot <= tol_r * (1 + 1e-7)), i
        assert robot.within_limits(out.q[i])
        _distance_check(robot, out.q[i], scene, float(margin), opts["self_collision"])


# ============================================================================ DiffIK: the
# configuration-dependent limits, the direction tasks, accelerations, step_batch
_JUNK_FIELDS = ["scene", "margin", "influence", "gain", "form", "geometry", "lower",
                "condition", "acceleration", "braking", "target", "axis", "weight"]


def _maybe_junk(data: Any, label: str, value: Any) -> Any:
    """``value``, or junk in its place when ``label`` is the example's junk field."""
    return data.draw(JUNK, label=label) if data.junk_field == label else value


def _free_configuration(robot: optik.Robot, scene: Any, rng: np.random.Generator,
                        clearance: float) -> np.ndarray | None:
    for _ in range(20):
        q = robot.random_configurations(1, rng=rng)[0]
        if scene is False or robot.distances(q, scene).min_distance >= clearance:
            return q
    return None


@budget(10)
@given(data=st.data())
def test_diffik_configuration_limits_are_never_crossed(data):
    """CollisionLimit, Barrier, JointAccelerationLimit with the direction tasks: junk in the
    constructors is an OptikError, steps are finite, and over a run no limit is crossed (coal
    for the pairs, FK for the barrier's box, the finite-difference acceleration)."""
    from optik.constraints import PositionBox

    with_coal = _erd_dir() is not None
    robot = collision_robot("panda") if with_coal else pool_robot("panda")
    data.junk_field = data.draw(st.sampled_from([None] * 26 + _JUNK_FIELDS), label="junk in")
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="seed"))
    margin = data.draw(st.sampled_from([0.0, 0.005, 0.01]), label="margin")
    scene = data.draw(scenes(robot), label="scene") if with_coal else False
    q = _free_configuration(robot, scene if with_coal else False, rng, margin + 0.01)
    if q is None:
        return
    dt = data.draw(st.sampled_from([0.005, 0.01]), label="dt")
    limits: list[Any] = [optik.JointPositionLimit(), optik.JointVelocityLimit()]
    p0 = robot.fk(q)[:3, 3]
    half = rng.uniform(0.05, 0.4, 3)
    kinds = data.draw(st.lists(st.sampled_from(["collision", "barrier", "accel"]), unique=True),
                      label="limits")
    made: dict[str, Any] = {}
    for kind in kinds:
        if kind == "collision" and with_coal:
            lim = call(optik.CollisionLimit, _maybe_junk(data, "scene", scene),
                       margin=_maybe_junk(data, "margin", margin),
                       influence=_maybe_junk(data, "influence", margin + 0.05),
                       gain=_maybe_junk(data, "gain", data.draw(st.sampled_from([0.2, 0.5, 1.0]))),
                       form=_maybe_junk(data, "form", "barrier"),
                       geometry=_maybe_junk(data, "geometry", data.draw(
                           st.sampled_from(["exact", "spheres", "capsules"]))))
        elif kind == "barrier":
            box = call(PositionBox, _maybe_junk(data, "lower", p0 - half), p0 + half)
            lim = None if box is None else call(
                optik.Barrier, _maybe_junk(data, "condition", box),
                gain=_maybe_junk(data, "gain", data.draw(st.sampled_from([0.1, 0.5, 1.0]))))
        elif kind == "accel":
            lim = call(optik.JointAccelerationLimit,
                       _maybe_junk(data, "acceleration", data.draw(st.sampled_from(
                           [1.0, 5.0, 50.0, np.full(robot.dof, 3.0)]))),
                       braking=_maybe_junk(data, "braking", data.draw(st.booleans())))
        else:
            continue
        if lim is not None:
            limits.append(lim)
            made[kind] = lim
    target = robot.fk(robot.random_configurations(1, rng=rng)[0])
    tasks: list[Any] = [optik.FrameTask(target if data.draw(st.booleans()) else target[:3, 3],
                                        gain=data.draw(st.sampled_from([1.0, 20.0])))]
    equality: list[Any] = []
    direction = data.draw(st.sampled_from([None, "look", "align"]), label="direction task")
    if direction is not None:
        aim = rng.normal(size=3)
        make = optik.LookAtTask if direction == "look" else optik.AxisAlignTask
        t = call(make, _maybe_junk(data, "target", p0 + aim if direction == "look" else aim),
                 axis=_maybe_junk(data, "axis", rng.normal(size=3)),
                 weight=_maybe_junk(data, "weight", 1.0))
        if t is not None:
            (equality if data.draw(st.booleans(), label="hard") else tasks).append(t)
    if data.draw(st.booleans()):
        tasks.append(optik.LowAccelerationTask(weight=0.1))
    tasks.append(optik.PostureTask(q, weight=1e-3))
    ik = call(optik.DiffIK, robot, tasks, limits=limits, equality=equality)
    if ik is None:
        return
    d_prev = robot.distances(q, made["collision"].scene).min_distance \
        if "collision" in made and made["collision"].scene is not None else None
    v_prev = np.zeros(robot.dof)
    vel = robot.velocity_limits
    for _ in range(data.draw(st.integers(1, 6), label="steps")):
        res = call(ik.solve_step, q, dt)
        if res is None:
            return
        v = res.v
        assert v.shape == (robot.dof,) and np.isfinite(v).all(), res
        if not res.found:
            return  # infeasible (a hard direction against a barrier): reported, not stepped
        q1 = q + v * dt
        assert np.all(q1 >= robot.lower - 1e-6) and np.all(q1 <= robot.upper + 1e-6), res
        assert np.all(np.abs(v) <= vel * (1 + 1e-6) + 1e-9), res
        if "accel" in made:  # a relaxed step: beyond a_max by the excess it reports
            a = made["accel"].acceleration(robot) + res.acceleration_excess
            assert np.all(np.abs(v - v_prev) <= a * dt * (1 + 1e-6) + 1e-9), (v - v_prev, res)
        if "barrier" in made:
            p = robot.fk(q1)[:3, 3]
            assert np.all(p >= p0 - half - 1e-3) and np.all(p <= p0 + half + 1e-3), p
        if d_prev is not None:
            d = robot.distances(q1, made["collision"].scene).min_distance
            assert d >= min(d_prev, made["collision"].margin) - 1e-3, (d, d_prev)
            d_prev = d
        q, v_prev = q1, v


@budget(12)
@given(data=st.data())
def test_step_batch_row_i_is_step_on_row_i(data):
    robot = pool_robot(data.draw(st.sampled_from(["panda", "ur5", "fixed_dh"])))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n = data.draw(st.integers(0, 5), label="rows")
    Q = robot.random_configurations(n, rng=rng) if n else np.zeros((0, robot.dof))
    if n and data.draw(st.booleans(), label="one row outside the limits"):
        Q[0] = np.where(np.isfinite(robot.upper), robot.upper + 0.2, Q[0])
    frame = optik.FrameTask(robot.fk(draw_config(rng, robot)),
                            gain=data.draw(st.sampled_from([1.0, 10.0])))
    tasks: list[Any] = [frame, optik.PostureTask(draw_config(rng, robot), weight=1e-3)]
    limits: list[Any] = [optik.JointPositionLimit(), optik.JointVelocityLimit()]
    if data.draw(st.booleans(), label="acceleration limit"):
        limits.append(optik.JointAccelerationLimit(5.0))
    ik = optik.DiffIK(robot, tasks, limits=limits)
    Ts = robot.fk_batch(robot.random_configurations(n, rng=rng)) if n else np.zeros((0, 4, 4))
    targets = Ts if data.draw(st.booleans(), label="targets") else None
    dt = data.draw(st.sampled_from([1e-3, 0.01, 0.3]))
    workers = data.draw(st.sampled_from([1, 2, 3]))
    which = data.draw(st.sampled_from([None] * 6 + ["Q", "dt", "targets", "workers"]),
                      label="junk in")
    junk = data.draw(JUNK, label="junk") if which else None
    args = {"Q": Q, "dt": dt, "targets": targets, "workers": workers}
    if which:
        args[which] = junk
    before = frame.target.copy()
    V = call(ik.step_batch, args["Q"], args["dt"], targets=args["targets"],
             workers=args["workers"])
    np.testing.assert_array_equal(frame.target, before)  # left as it was, even on an error
    if V is None:
        return
    Qa = np.asarray(args["Q"], dtype=float)
    assert V.shape == Qa.shape and np.isfinite(V).all()
    for i in range(Qa.shape[0]):
        if args["targets"] is not None:
            frame.target = args["targets"][i]
        ik.reset()
        v = call(ik.step, Qa[i], args["dt"])
        assert v is not None and v.tobytes() == V[i].tobytes(), (i, v, V[i])
    frame.target = before


@pytest.mark.skipif(not HAS_CC, reason="reach runs the compiled lm loop")
@budget(10)
@given(data=st.data())
def test_reach_tiny_maps_are_true_or_an_optik_error(data):
    robot = pool_robot(data.draw(st.sampled_from(["planar2r", "ur5", "rrp_polar"])), True)
    r = robot.reach()
    kw: dict[str, Any] = {
        "workspace": ([-r, -r, -r * 0.2], [r, r, r * 0.2]),
        "resolution": data.draw(st.sampled_from([0.6 * r, r, 2.5 * r])),
        "orientations": data.draw(st.integers(1, 3)), "kind": data.draw(
            st.sampled_from(["pose", "position"])),
        "restarts": data.draw(st.integers(0, 3)), "seed": data.draw(st.integers(0, 9)),
        "chunk_size": data.draw(st.sampled_from([1, 7, 20000])), "progress": False}
    which = data.draw(st.sampled_from([None, None, "workspace", "resolution", "orientations",
                                       "rolls", "kind", "seed", "frame", "restarts",
                                       "max_iter", "tol", "tol_angle", "margin", "prefilter",
                                       "chunk_size", "workers", "manipulability_rows",
                                       "self_collision"]), label="junk in")
    if which is not None:
        kw[which] = data.draw(JUNK, label="junk")
    m = call(optik.reach, robot, **kw)
    if m is None:
        return
    assert m.index.ndim == 1 and np.isfinite(m.index).all()
    assert np.all((m.index >= 0) & (m.index <= 1))
    solved = ~np.isnan(m.q).any(axis=-1)
    assert np.isfinite(m.q[solved]).all()
    assert not (m.reachable & ~solved).any()
    for f in ("manipulability", "limit_margin"):
        a = getattr(m, f)
        assert np.isfinite(a[m.reachable]).all(), f
    m.verify(robot)
    for idx in zip(*np.nonzero(m.reachable), strict=True):
        q = m.q[idx]
        assert robot.within_limits(q)


def test_what_the_new_family_blocks_found_stays_fixed():
    """An empty scene without the self pairs is the plain solve (it raised in the NLP and
    gave an infinite ``min_distance`` elsewhere); junk corners of a PositionBox are an
    OptikError; ``step_batch`` with an acceleration limit starts every row from the same
    previous velocity."""
    from optik.constraints import Expression, KeepOut, PositionBox

    for bad in ("", 0j, [[0] * 7, [0] * 6]):
        with pytest.raises(optik.InvalidInputError, match="lower"):
            PositionBox(bad, [1.0, 1.0, 1.0])
        with pytest.raises(optik.InvalidInputError, match="lower"):
            Expression(lambda q: q[0], bad, 1.0)
    with pytest.raises(optik.InvalidInputError, match="center"):
        KeepOut(["a", "b", "c"], 0.1, points=[(None, [0.0, 0.0, 0.0])])
    robot = pool_robot("panda")
    Q = robot.random_configurations(3, rng=np.random.default_rng(0))
    ik = optik.DiffIK(robot, [optik.FrameTask(robot.fk(Q[0] + 0.3))],
                      limits=[optik.JointPositionLimit(), optik.JointVelocityLimit(),
                              optik.JointAccelerationLimit(5.0)])
    V = ik.step_batch(Q, 1e-3)
    np.testing.assert_array_equal(ik.previous_velocity, np.zeros(robot.dof))
    for i in range(3):
        ik.reset()
        assert ik.step(Q[i], 1e-3).tobytes() == V[i].tobytes(), i
    if _erd_dir() is None or not HAS_CC:
        return
    for method in ("lm", "nlp", "qp"):
        r = collision_robot("panda")
        q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
        res = optik.solve(r, r.fk(q)[:3, 3], method=method, q0=q + 0.05,
                          scene=optik.Scene([]), self_collision=False)
        assert "min_distance" not in res.info, (method, res.info)
    ur5 = collision_robot("ur5")
    res = optik.solve(ur5, ur5.fk(np.full(6, 0.3)), method="analytic", scene=[],
                      self_collision=False)
    assert res.success and "min_distance" not in res.info


# ============================================================================ the sqp plugin
_SQP_VALUES = st.one_of(st.sampled_from([0, 1, 2, 3, 50, 0.5, 0.8, 1e-4, 1e-12, 1.5, -1.0,
                                         float("nan"), float("inf"), True, "x", None]),
                        st.integers(-3, 60), st.floats(allow_nan=True))


@budget(20)
@given(data=st.data())
def test_nlp_sqp_plugin_never_lies_and_honours_its_budget(data):
    """plugin="sqp" (the compiled SQP loop, with and without the default's rescue): a success
    is real by FK, every field finite, a time budget honoured, bad options an
    InvalidOptionError naming them."""
    from time import perf_counter

    from optik.solvers.nlp_sqp import OPTIONS

    robot = pool_robot("ur5", HAS_CC)  # one program (position targets): one library to compile
    target, q_t = draw_target(data, robot, None)
    if np.shape(target) == (4, 4):
        target = target[:3, 3].copy()
    elif np.shape(target) == (2,):
        target = np.append(target, 0.3)
    q0 = draw_start(data, robot, q_t)
    junk = data.draw(st.booleans(), label="junk options")
    names = data.draw(st.lists(st.sampled_from([*OPTIONS, "qpsol"]), max_size=2), label="opts")
    options = {k: data.draw(_SQP_VALUES, label=k) for k in names} if junk else {}
    timeout = data.draw(st.sampled_from([None, 1e-4, 0.02, 5.0]), label="timeout")
    opts = {"plugin": "sqp", "plugin_options": options, "timeout": timeout,
            "restarts": data.draw(st.integers(0, 3), label="restarts"),
            # the default's rescue (sqpmethod + qrqp from the start of a failed run)
            "rescue": data.draw(st.sampled_from([None, True, False]), label="rescue")}
    if not junk:  # the C loop, not the VM that runs while it compiles
        optik.solve(robot, target, method="nlp", **opts)
        optik.solvers.nlp.wait_compiled(300)
    t0 = perf_counter()
    try:
        res = optik.solve(robot, target, method="nlp", q0=q0, **opts)
    except optik.InvalidOptionError as exc:
        assert exc.option and "\n" not in str(exc), str(exc)
        event("sqp: InvalidOptionError")
        return
    except optik.OptikError as exc:  # a start outside the limits, ...
        assert str(exc) and "\n" not in str(exc)
        event(f"sqp: {type(exc).__name__}")
        return
    wall = perf_counter() - t0
    event(f"sqp: {res.status} ({res.info.get('evaluation')})")
    check_result(robot, res, target, "nlp", {}, None)
    if timeout is not None and timeout < 1.0 and res.info.get("evaluation") == "c":
        # the loop checks the budget every iteration; FK checks and packaging come on top
        assert wall <= timeout + 0.25, (wall, timeout, res)
