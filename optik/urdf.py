"""URDF parsing into a :class:`~optik.model.KinematicModel`.

Only kinematics is read: joint types, origins, axes and limits. Geometry, inertia and
transmissions are ignored.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import numpy as np

from .exceptions import UnsupportedJointError, URDFError
from .model import Joint, KinematicModel
from .spatial import make_transform, matrix_from_rpy

__all__ = ["load_urdf"]

_SUPPORTED = {"revolute", "continuous", "prismatic", "fixed"}


def _floats(text: str | None, n: int, default: Sequence[float], src: str, what: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        vals = [float(v) for v in text.split()]
    except ValueError as exc:
        raise URDFError(src, f"{what}: cannot read numbers from {text!r}") from exc
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise URDFError(src, f"{what}: expected {n} finite numbers, got {text!r}")
    return np.array(vals)


def _attr_float(el: ET.Element | None, key: str, default: float, src: str, what: str) -> float:
    if el is None or el.get(key) is None:
        return default
    try:
        v = float(el.get(key))  # type: ignore[arg-type]
    except ValueError as exc:
        raise URDFError(src, f"{what}: {key}={el.get(key)!r} is not a number") from exc
    if math.isnan(v):
        raise URDFError(src, f"{what}: {key} is NaN")
    return v


def load_urdf(
    urdf: str | os.PathLike,
    *,
    base: str | None = None,
    tip: str | Sequence[str] | None = None,
) -> KinematicModel:
    """Read a URDF file (or XML string) into a kinematic model.

    Args:
        urdf: Path of a ``.urdf`` file, or the XML text itself.
        base: Root frame of the model (default: the URDF's root link).
        tip: End frame, or several end frames. The model keeps the chains from ``base`` to
            them. Default: every link below ``base`` (a single chain when the tree has one leaf).

    Returns:
        The model, with joints ordered depth-first from the base.

    Raises:
        URDFError: The file is missing or malformed, or the frames are not connected
            (the message names the file and the cause).
        UnsupportedJointError: A selected joint is mimic, floating or planar, or the tree
            has a closed loop (the message names the joint).
    """
    text = os.fspath(urdf)
    if text.lstrip().startswith("<"):
        src, xml = "<string>", text
    else:
        src = text
        try:
            with open(text, encoding="utf-8") as fh:
                xml = fh.read()
        except OSError as exc:
            raise URDFError(src, f"cannot read file ({exc.strerror or exc})") from exc
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise URDFError(src, f"invalid XML ({exc})") from exc
    if root.tag != "robot":
        raise URDFError(src, f"root element is <{root.tag}>, expected <robot>")
    raw_links = [ln.get("name") for ln in root.findall("link")]
    if any(n is None for n in raw_links):
        raise URDFError(src, "a <link> has no name")
    links: list[str] = [n for n in raw_links if n is not None]
    dup = sorted({n for n in links if links.count(n) > 1})
    if dup:
        raise URDFError(src, f"duplicate link name(s) {dup}")
    jnames = [el.get("name") for el in root.findall("joint")]
    dupj = sorted({n for n in jnames if n is not None and jnames.count(n) > 1})
    if dupj:
        raise URDFError(src, f"duplicate joint name(s) {dupj}")
    if not links:
        raise URDFError(src, "no <link> elements")
    link_set = set(links)

    children: dict[str, list[ET.Element]] = {n: [] for n in links}
    parent_of: dict[str, str] = {}
    for el in root.findall("joint"):
        name = el.get("name")
        jtype = el.get("type")
        if name is None or jtype is None:
            raise URDFError(src, "a <joint> has no name or no type")
        p_el, c_el = el.find("parent"), el.find("child")
        if p_el is None or c_el is None or p_el.get("link") is None or c_el.get("link") is None:
            raise URDFError(src, f"joint {name!r} has no parent or child link")
        p, c = p_el.get("link"), c_el.get("link")
        for ln in (p, c):
            if ln not in link_set:
                raise URDFError(src, f"joint {name!r} refers to unknown link {ln!r}")
        if c in parent_of:
            raise UnsupportedJointError(src, name, f"closed loop: link {c!r} has two parents")
        parent_of[c] = name  # type: ignore[index]
        children[p].append(el)  # type: ignore[index]
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise URDFError(src, f"expected one root link, found {roots or 'none (a cycle)'}")
    base_link: str = roots[0] if base is None else base
    if base_link not in link_set:
        raise URDFError(src, f"base link {base_link!r} not found; links: {sorted(link_set)}")

    # Depth-first pre-order traversal from base_link; collect every link below it.
    order: list[ET.Element] = []
    below = {base_link}

    def visit(ln: str) -> None:
        for el in children[ln]:
            order.append(el)
            kid = el.find("child").get("link")  # type: ignore[union-attr]
            below.add(kid)  # type: ignore[arg-type]
            visit(kid)  # type: ignore[arg-type]

    visit(base_link)

    joint_child = {el.get("name"): el.find("child").get("link") for el in order}  # type: ignore[union-attr]
    joint_parent = {el.find("child").get("link"): el for el in order}  # type: ignore[union-attr]
    if tip is None:
        keep_links = below
        tips = None
    else:
        tips = [tip] if isinstance(tip, str) else list(tip)
        keep_links = {base_link}
        for t in tips:
            if t not in link_set:
                raise URDFError(src, f"tip link {t!r} not found; links: {sorted(link_set)}")
            if t not in below:
                raise URDFError(src, f"tip link {t!r} is not below base link {base_link!r}")
            f = t
            while f != base_link:
                keep_links.add(f)
                f = joint_parent[f].find("parent").get("link")  # type: ignore[union-attr,assignment]

    joints: list[Joint] = []
    for el in order:
        name = el.get("name")
        child = joint_child[name]
        if child not in keep_links:
            continue
        jtype = el.get("type")
        if el.find("mimic") is not None:
            raise UnsupportedJointError(src, name, "mimic joint")  # type: ignore[arg-type]
        if jtype not in _SUPPORTED:
            raise UnsupportedJointError(src, name, f"type {jtype!r}")  # type: ignore[arg-type]
        what = f"joint {name!r}"
        o = el.find("origin")
        xyz = _floats(o.get("xyz") if o is not None else None, 3, (0, 0, 0), src, what + " origin")
        rpy = _floats(o.get("rpy") if o is not None else None, 3, (0, 0, 0), src, what + " origin")
        a = el.find("axis")
        axis = _floats(a.get("xyz") if a is not None else None, 3, (1, 0, 0), src, what + " axis")
        lim = el.find("limit")
        lower, upper, vel = -math.inf, math.inf, math.inf
        if jtype in ("revolute", "prismatic"):
            if lim is None:
                raise URDFError(src, f"{what} of type {jtype} has no <limit>")
            lower = _attr_float(lim, "lower", 0.0, src, what)
            upper = _attr_float(lim, "upper", 0.0, src, what)
            if lower > upper:
                raise URDFError(src, f"{what}: lower limit {lower} > upper limit {upper}")
        if lim is not None and jtype != "fixed":
            vel = _attr_float(lim, "velocity", math.inf, src, what)
        if jtype != "fixed":
            nrm = float(np.linalg.norm(axis))
            if nrm < 1e-12:
                raise URDFError(src, f"{what} has a zero axis")
            axis = axis / nrm
        joints.append(
            Joint(
                name=name,  # type: ignore[arg-type]
                kind=jtype,  # type: ignore[arg-type]
                parent=el.find("parent").get("link"),  # type: ignore[union-attr,arg-type]
                child=child,  # type: ignore[arg-type]
                origin=make_transform(matrix_from_rpy(rpy), xyz),
                axis=axis,
                lower=lower,
                upper=upper,
                velocity=vel,
            )
        )
    return KinematicModel(
        root.get("name") or "urdf",
        base_link,
        joints,
        tips=tips,
        meta={"source": "urdf", "file": src},
    )
