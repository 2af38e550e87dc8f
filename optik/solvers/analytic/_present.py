"""What the numpy closed forms add to the branches of :mod:`._assembly`: texts for a person.

The numpy closed forms (:mod:`.planar`, :mod:`.polar`, :mod:`.elbow`, :mod:`.wrist6r`) evaluate
their structure's assembly with the numpy backend (floats; the free joints at 0) and turn its
branches into candidates (:class:`~._base.Cand`: the configuration, the label's texts and the
singular notes) and a failure message made from the branches' diagnostics
(:attr:`~._assembly.Branch.why`), the same diagnostics the compiled closed form outputs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ._assembly import WHY_INNER, WHY_OUTER, WHY_SHOULDER, Branch
from ._base import Cand, failure
from ._subproblems import (
    AXIS_FAMILY,
    SHOULDER_COINCIDE,
    offset_failure,
    offset_note,
    reach_failure,
    reach_note,
)

__all__ = ["NAMES", "Names", "candidates", "elbow_note", "shoulder_note", "why_text"]

#: The names a structure's messages use: ``what`` (the elbow's point), ``names`` (the two
#: lengths), ``joints`` (the elbow's joints), ``shoulder`` (the shoulder's point) and
#: ``offset`` (the shoulder offset's name).
Names = dict[str, Any]

#: The names of each structure's messages (the planar-wrist arm's elbow and the UR arm's
#: frame-4 origin are the elbow's points; the RRP arm never fails).
NAMES: dict[str, Names] = {
    "planar_2r": {"what": "target", "names": ("l1", "l2"), "joints": ("q1", "q2")},
    "planar_wrist_4r": {"what": "wrist point", "names": ("l2", "l3"), "joints": ("q2", "q3")},
    "rrp_polar": {},
    "elbow_offset": {"what": "wrist centre", "names": ("a2", "a3"), "joints": ("q2", "q3"),
                     "shoulder": "wrist centre", "offset": "d"},
    "spherical_wrist_6r": {"what": "wrist centre", "names": ("a2", "sqrt(a3^2+d4^2)"),
                           "joints": ("q2", "q3"), "shoulder": "wrist centre", "offset": "d3"},
    "ur_6r": {"what": "frame-4 origin", "names": ("|a2|", "|a3|"), "joints": ("q2", "q3"),
              "shoulder": "wrist point (origin of frame 5)", "offset": "d4"},
}


def why_text(b: Branch, names: Names) -> str:
    """The failure message of a branch that has no solution (``b.why`` nonzero)."""
    dist, bound = float(b.at[0]), float(b.at[1])
    if b.why == WHY_SHOULDER:
        return offset_failure(names["shoulder"], names["offset"], dist, bound)
    assert b.why in (WHY_OUTER, WHY_INNER)
    return reach_failure(names["what"], names["names"], dist, bound, b.why == WHY_OUTER)


def elbow_note(bits: int, label: int, names: Names) -> str | None:
    """The singular note of a planar 2R sub-problem (its part bits and label index)."""
    return reach_note(names["what"], names["names"], names["joints"],
                      centre=bool(bits & AXIS_FAMILY), outer=label == 2, inner=label == 3)


def shoulder_note(bits: int, names: Names) -> str | None:
    """The singular note of a shoulder sub-problem (its part bits)."""
    return offset_note(names["shoulder"], names["offset"], axis=bits == AXIS_FAMILY,
                       coincide=bits == SHOULDER_COINCIDE)


def candidates(branches: list[Branch], clip: bool, notes: Callable[[Branch], list[str]],
               names: Names) -> tuple[list[Cand], str | None]:
    """The candidates of numpy branches and the failure message (``None`` if reachable).

    Args:
        branches: The structure's branches, evaluated with the numpy backend.
        clip: Out of reach, the clipped branches (the arm stretched or folded toward the
            target: the candidates of the best effort) instead of none.
        notes: The singular notes of a branch.
        names: The names of the messages (:data:`Names`).
    """
    keep = [b for b in branches if (b.exists if clip else b.ok)]
    cands = [Cand([float(x) for x in b.q], [opts[int(sel)] for sel, opts in b.parts],
                  notes(b)) for b in keep]
    shoulder = next((b for b in branches if b.why == WHY_SHOULDER), None)
    fails: list[str] = []
    if shoulder is not None:  # nothing beyond the shoulder is tried
        fails = [why_text(shoulder, names)]
    else:
        seen: set[tuple[int, ...]] = set()
        for b in branches:  # one message per elbow sub-problem tried (its first branch)
            if not b.exists or b.stage in seen:
                continue
            seen.add(b.stage)
            if b.why:
                fails.append(why_text(b, names))
    return cands, (failure(fails) if fails and (clip or not cands) else None)
