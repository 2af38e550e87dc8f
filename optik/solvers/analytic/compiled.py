"""The closed form of a robot as one compiled function: every branch, checked, in one C call.

:func:`closed_form` builds, once per robot, two CasADi functions (one library)

    ``(x, q0, par) -> (Q, info, best)``

from the robot's structure (:mod:`._assembly` in SX, the DH lengths as constants) and its own FK
(``robot.fk_expr()``), compiled through :mod:`optik.build`; one chooses the first solution,
the other the one closest to ``q0``:

* ``x``: the target, world frame: 16 numbers (the (4, 4) pose, row-major) for the pose
  structures, 3 (a position) for the others;
* ``q0`` (dof,): the start; the free joint of a continuous family is taken from it, and the
  closest solution is measured to it (zeros when no start is given);
* ``par`` = ``[unused, tol, phi, tol_angle]``: ``tol`` the FK check of the position [m],
  ``tol_angle`` that of the orientation [rad]; ``phi`` the tool pitch
  (planar_wrist_4r).

Outputs, for the ``nb`` branches of the structure (fixed, see :attr:`ClosedForm.n_branches`):

* ``Q`` (nb, dof): each branch's solution, revolute angles wrapped to (-pi, pi] and then
  into the joint limits (:func:`optik.joints.wrap_into_limits`);
* ``info`` (nb, 11): per branch ``[valid, within_limits, position_error, orientation_error,
  label, bits, distance, exists, why, why_distance, why_bound]`` (:data:`INFO`): ``valid`` is
  1 for a branch that exists for this target, whose
  FK (evaluated in the same C function) meets the target within ``tol`` and that is not a
  duplicate (within 1e-9, angles modulo 2 pi) of an earlier valid branch; 0 otherwise.
  ``label`` indexes :attr:`ClosedForm.labels`, ``bits`` are the singular bits of
  :mod:`._subproblems`, ``distance`` (closest function only, else 0) the Euclidean distance
  to ``q0`` of the branch's representative nearest to ``q0`` within the limits (angles
  shifted by whole turns); the per-branch diagnostics (:class:`._assembly.Branch`):
  ``exists`` (1 where the branch exists when reach is ignored: its row is then a candidate
  of the best effort), ``why`` (0, or why it has no solution: :data:`._assembly.WHY_SHOULDER`,
  ``WHY_OUTER``, ``WHY_INNER``) and the distance and the bound of that failure [m];
* ``best`` (dof + 1,): the chosen branch's index (-1: none valid; -2: a non-finite input) and
  its configuration (for the closest function shifted by whole turns to the representative
  nearest to ``q0`` within the limits). Valid branches within the limits are preferred.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ...build import BuildError, CompiledFunction, backend, build, named_function
from ...joints import wrap_angle
from ...spatial import pose_distance
from ...spatial._generic import CA
from ..batch import batch_starts, batch_targets, empty_batch
from ..result import BatchResult, Status, wrap_unlimited
from ._assembly import ASSEMBLIES, Branch, wrap
from ._base import DHTable
from ._present import NAMES, candidates
from ._subproblems import (
    AXIS_FAMILY,
    ELBOW_BOUNDARY,
    POINT_FAMILY,
    SHOULDER_COINCIDE,
    WRIST_FAMILY,
)
from .solve import analytic_solve, check_pitch
from .structure import Structure, match

__all__ = ["AnalyticBatchResult", "ClosedForm", "closed_form", "closed_form_function",
           "solve_batch_analytic"]

_TWO_PI = 2.0 * math.pi
_DEDUP_TOL = 1e-9
_SLACK = 1e-12
_LEN_REL_TOL = 1e-12
#: Columns of the ``info`` output (the last four: the per-branch diagnostics).
INFO = ("valid", "within", "position_error", "orientation_error", "label", "bits", "distance",
        "exists", "why", "why_distance", "why_bound")


@dataclass(frozen=True)
class ClosedForm:
    """A robot's compiled closed form and what its outputs mean.

    Attributes:
        structure: The structure.
        table: The robot's standard DH table.
        function: The compiled ``(x, q0, par) -> (Q, info, best)`` choosing the first
            solution (``distance`` 0).
        closest: The same, choosing the solution closest to ``q0``.
        labels: Branch labels, indexed by ``info[:, 4]``.
        n_branches: Rows of ``Q`` and ``info``.
        target_size: 16 (pose) or 3 (position).
        free_joints: Singular bit -> the 0-based indices of the joints it leaves arbitrary.
        stages: Per branch, its elbow sub-problem (:attr:`._assembly.Branch.stage`: the
            failure messages count one per sub-problem).
        entries: The thin C entry points ``(all, one, bind, lazy)`` of the library
            (``thin.c``: the checks, the call and the results in one C call; ``lazy`` makes
            the results' field descriptors), or ``None`` (no CPython extension, or a
            structure that needs an option: the Python path answers).
    """

    structure: Structure
    table: DHTable
    function: CompiledFunction
    closest: CompiledFunction
    labels: tuple[str, ...]
    n_branches: int
    target_size: int
    free_joints: dict[int, tuple[int, ...]]
    entries: tuple[Callable[..., Any], ...] | None = None
    stages: tuple[tuple[int, ...], ...] = ()

    def notes(self, bits: int) -> tuple[str | None, tuple[int, ...], bool]:
        """``(singular note, free joints, continuous)`` of the singular ``bits`` of a branch."""
        hit = _NOTES.get((self.structure.name, bits))
        if hit is None:
            hit = _NOTES[(self.structure.name, bits)] = _describe(self, bits)
        return hit


_NOTES: dict[tuple[str, int], tuple[str | None, tuple[int, ...], bool]] = {}

_FREE: dict[str, dict[int, tuple[int, ...]]] = {  # structure -> {bit: free joints}
    "planar_2r": {AXIS_FAMILY: (0,)},
    "rrp_polar": {AXIS_FAMILY: (0,), POINT_FAMILY: (0, 1)},
    "elbow_offset": {AXIS_FAMILY: (0,)},
    "planar_wrist_4r": {AXIS_FAMILY: (0,)},
    "spherical_wrist_6r": {WRIST_FAMILY: (3,), AXIS_FAMILY: (0,)},
    "ur_6r": {WRIST_FAMILY: (5,), AXIS_FAMILY: (0,)},
}

_TEXT = {
    ("ur_6r", WRIST_FAMILY): "wrist singular (sin q5 = 0): q6 arbitrary within the elbow's "
                             "reach (axis 6 parallel to axes 2, 3, 4; q2, q3, q4 follow q6); "
                             "q6 taken from q0 (else 0) when in reach, else the nearest "
                             "value that puts the elbow mid-reach",
    ("spherical_wrist_6r", WRIST_FAMILY): "wrist singular (q5 = 0 or pi): only q4 + q6 (or "
                                          "q6 - q4) is determined; q4 taken from q0 (else 0)",
    ("*", AXIS_FAMILY): "q1 arbitrary: the point on the base z axis; q1 taken from q0 "
                        "(else 0)",
    ("planar_2r", AXIS_FAMILY): "q1 arbitrary: target at the base (r = 0 with l1 = l2); "
                                "q1 taken from q0 (else 0)",
    ("rrp_polar", POINT_FAMILY): "q1, q2 arbitrary: target at the shoulder point (0, 0, d1), "
                                 "q3 = 0; q1, q2 taken from q0 (else 0)",
    ("*", SHOULDER_COINCIDE): "shoulder singular: the point at the shoulder offset's distance "
                              "from the base z axis; left and right arm coincide",
    ("*", ELBOW_BOUNDARY): "elbow on the workspace boundary (full stretch or folded): elbow "
                           "up and elbow down coincide",
}


def _describe(cf: ClosedForm, bits: int) -> tuple[str | None, tuple[int, ...], bool]:
    notes: list[str] = []
    free: list[int] = []
    for bit in (WRIST_FAMILY, POINT_FAMILY, AXIS_FAMILY, SHOULDER_COINCIDE, ELBOW_BOUNDARY):
        if not bits & bit:
            continue
        if bit == AXIS_FAMILY and bits & POINT_FAMILY:
            continue
        text = _TEXT.get((cf.structure.name, bit)) or _TEXT.get(("*", bit))
        if text:
            notes.append(text)
        free += [j for j in cf.free_joints.get(bit, ()) if j not in free]
    return ("; ".join(notes) if notes else None), tuple(free), bool(free)


# ---------------------------------------------------------------------------- building
def _label_table(branches: list[Branch]) -> tuple[list[str], list[int]]:
    """All labels a branch can have, and each branch's offset into the list."""
    labels: list[str] = []
    offsets = []
    for b in branches:
        offsets.append(len(labels))
        labels += [", ".join(c) for c in itertools.product(*(opts for _, opts in b.parts))]
    return labels, offsets


def _label_index(b: Branch, offset: int) -> ca.SX:
    idx = ca.SX(0)
    stride = 1
    for sel, opts in reversed(b.parts):
        idx = idx + stride * sel
        stride *= len(opts)
    return offset + idx


def _rigid(v: Any) -> np.ndarray | None:
    return None if v is None else np.asarray(v, dtype=float)


def _build(robot: Any, structure: Structure, table: DHTable, closest: bool
           ) -> tuple[ca.Function, list[str], tuple[tuple[int, ...], ...]]:
    dof = robot.dof
    pose = structure.pose
    n_x = 16 if pose else 3
    x = ca.SX.sym("x", n_x)
    q0 = ca.SX.sym("q0", dof)
    par = ca.SX.sym("par", 4)
    tol, phi, tol_angle = par[1], par[2], par[3]
    Binv = _rigid(table.base_inv)
    if pose:
        Tw = ca.reshape(x, 4, 4).T
        T0 = Tw if Binv is None else ca.mtimes(ca.DM(Binv), Tw)
        if table.tool is not None:
            Ti = np.linalg.inv(np.asarray(table.tool, dtype=float))
            T0 = ca.mtimes(T0, ca.DM(Ti))
        target = T0
        p0 = T0[:3, 3]
    else:
        pw = x
        p0 = pw if Binv is None else ca.mtimes(ca.DM(Binv[:3, :3]), pw) + ca.DM(Binv[:3, 3])
        target = p0
    scale = ca.fmax(table.size, ca.norm_2(p0))
    ltol = _LEN_REL_TOL * ca.if_else(scale > 0, scale, 1.0)
    ent = CA.mat_entries(target) if pose else [target[i] for i in range(3)]
    branches = ASSEMBLIES[structure.name](CA, table, ent, [q0[j] for j in range(dof)], ltol,
                                          phi)
    labels, offsets = _label_table(branches)

    lo, hi, rev = robot.lower, robot.upper, robot.revolute
    fk = ca.Function("fk", [robot.q_sym], [robot.fk_expr()])
    if structure.target == "pitch":
        Bw = np.eye(4) if table.base is None else np.asarray(table.base, dtype=float)
        h = ca.sqrt(p0[0] ** 2 + p0[1] ** 2)
        on_axis = h <= ltol
        head = ca.if_else(on_axis, q0[0], ca.atan2(p0[1], p0[0]))
        d0 = ca.vertcat(ca.cos(phi) * ca.cos(head), ca.cos(phi) * ca.sin(head), ca.sin(phi))
        pitch_dir = ca.mtimes(ca.DM(Bw[:3, :3]), d0)

    def errors(q: ca.SX) -> tuple[ca.SX, ca.SX]:
        F = fk(q)
        if pose:  # the position distance and the rotation angle (see _rotation_angle)
            return ca.norm_2(F[:3, 3] - Tw[:3, 3]), _rotation_angle(F, Tw)
        if structure.target == "planar":
            return ca.norm_2(F[:2, 3] - x[:2]), ca.SX(0)
        pos = ca.norm_2(F[:3, 3] - x)
        if structure.target == "pitch":
            dd = ca.norm_2(F[:3, 0] - pitch_dir)
            return pos, 2.0 * ca.asin(ca.fmin(1.0, 0.5 * dd))
        return pos, ca.SX(0)

    Qrows, within, errs, dist, shifted = [], [], [], [], []
    for b in branches:
        qw, qs = [], []
        inside = ca.SX(1)
        for j in range(dof):
            v = b.q[j]
            if rev[j]:
                v = wrap(v)
                if not (lo[j] <= -math.pi and hi[j] >= math.pi):  # (-pi, pi] not within
                    fin_lo, fin_hi = math.isfinite(lo[j]), math.isfinite(hi[j])
                    mid = 0.5 * (lo[j] + hi[j]) if fin_lo and fin_hi else (
                        lo[j] if fin_lo else hi[j])
                    cand = v + _TWO_PI * ca.floor((mid - v) / _TWO_PI + 0.5)
                    v = ca.if_else(_inside(v, lo[j], hi[j]), v,
                                   ca.if_else(_inside(cand, lo[j], hi[j]), cand, v))
                    inside = ca.logic_and(inside, _inside(v, lo[j], hi[j]))
                if not closest:
                    qs.append(v)
                    qw.append(v)
                    continue
                # the whole-turn shift of v nearest to q0[j], moved back within the limits
                c = v + _TWO_PI * ca.floor((q0[j] - v) / _TWO_PI + 0.5)
                if math.isfinite(hi[j]):
                    c = ca.if_else(c > hi[j] + _SLACK, c - _TWO_PI, c)
                if math.isfinite(lo[j]):
                    c = ca.if_else(c < lo[j] - _SLACK, c + _TWO_PI, c)
                if math.isfinite(lo[j]) or math.isfinite(hi[j]):
                    c = ca.if_else(_inside(c, lo[j], hi[j]), c, v)
                qs.append(c)
            else:
                inside = ca.logic_and(inside, _inside(v, lo[j], hi[j]))
                qs.append(v)
            qw.append(v)
        qv = ca.vertcat(*qw)
        Qrows.append(qv)
        within.append(inside)
        # FK of the branch's own expressions (sharing their sines and cosines with the
        # closed form); the wrapped values differ by whole turns only
        errs.append(errors(ca.vertcat(*b.q)))
        qsv = ca.vertcat(*qs)
        shifted.append(qsv)
        dist.append(ca.norm_2(qsv - q0) if closest else ca.SX(0))

    # the joints whose values may be shifted out of (-pi, pi] into their limits
    wide = [bool(rev[k]) and not (lo[k] <= -math.pi and hi[k] >= math.pi) for k in range(dof)]
    valid: list[ca.SX] = []
    for i, b in enumerate(branches):
        pos, ang = errs[i]
        ok = ca.logic_and(b.ok, ca.logic_and(pos <= tol, ang <= tol_angle))
        for j in range(i):  # a duplicate of an earlier valid branch
            ki, kj = b.key, branches[j].key
            if ki and kj and sum(x != y for x, y in zip(ki, kj, strict=True)) != 1:
                continue
            d = Qrows[i] - Qrows[j]
            m = ca.SX(0)
            for k in range(dof):
                dk = ca.fabs(d[k])
                if rev[k] and wide[k]:  # both within limits of width <= 4 pi: |d| mod 2 pi
                    dk = ca.fmin(dk, ca.fmin(ca.fabs(dk - _TWO_PI), ca.fabs(dk - 2 * _TWO_PI)))
                elif rev[k]:  # both in (-pi, pi]: |d| < 2 pi, and |dk - 2 pi| = 2 pi - dk
                    dk = ca.fmin(dk, _TWO_PI - dk)
                m = dk if k == 0 else ca.fmax(m, dk)  # (a row of a valid branch is finite)
            ok = ca.logic_and(ok, ca.logic_not(ca.logic_and(valid[j], m <= _DEDUP_TOL)))
        valid.append(ok)

    finite = ca.SX(1)
    for e in ca.vertsplit(ca.vertcat(x, q0, par)):
        finite = ca.logic_and(finite, ca.fabs(e) < ca.inf)
    best_i, best_s = ca.SX(-1), ca.SX(ca.inf)
    for i in range(len(branches)):
        score = ca.if_else(within[i], 0.0, 1e30) + (dist[i] if closest else i)
        score = ca.if_else(valid[i], score, ca.inf)
        better = score < best_s
        best_i = ca.if_else(better, i, best_i)
        best_s = ca.if_else(better, score, best_s)
    best_i = ca.if_else(finite, best_i, -2)
    q_best = ca.SX.zeros(dof)
    for i in range(len(branches)):
        q_best = q_best + ca.if_else(best_i == i, shifted[i] if closest else Qrows[i],
                                     ca.SX.zeros(dof))
    Q = ca.horzcat(*Qrows).T
    info = ca.horzcat(*[ca.vertcat(valid[i], within[i], errs[i][0], errs[i][1],
                                   _label_index(b, offsets[i]), b.bits, dist[i], b.exists,
                                   b.why, b.at[0], b.at[1])
                        for i, b in enumerate(branches)]).T
    best = ca.vertcat(best_i, q_best)
    label = f"optik_{robot.name}_closed_form_{structure.name}_" + (
        "closest" if closest else "first")
    f = named_function(label, [x, q0, par], [ca.densify(Q), ca.densify(info), ca.densify(best)],
                       ["x", "q0", "par"], ["Q", "info", "best"], {"cse": True})
    return f, labels, tuple(b.stage for b in branches)


def _rotation_angle(F: ca.SX, T: ca.SX) -> ca.SX:
    """The angle [rad] of ``R^T R_d`` (the rotation blocks of ``F`` and ``T``), in [0, pi].

    ``atan2(|vee(M - M^T)| / 2, (tr M - 1) / 2)`` of ``M = R^T R_d``: the same angle as
    :func:`optik.spatial.pose_distance`'s (through the quaternion), to rounding (its sine and
    cosine are each exact to ~1e-16 absolute, so the angle is, at 0 and at pi alike), with
    a fraction of the operations (no four-way case selection of Shepperd's method).
    """
    def m(i: int, j: int) -> ca.SX:  # (R^T R_d)[i, j]
        return F[0, i] * T[0, j] + F[1, i] * T[1, j] + F[2, i] * T[2, j]

    tr = m(0, 0) + m(1, 1) + m(2, 2)
    v = ca.vertcat(m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1))
    return ca.atan2(0.5 * ca.norm_2(v), 0.5 * (tr - 1.0))


def _inside(v: ca.SX, lo: float, hi: float) -> ca.SX:
    ok = ca.SX(1)
    if math.isfinite(lo):
        ok = ca.logic_and(ok, v >= lo - _SLACK)
    if math.isfinite(hi):
        ok = ca.logic_and(ok, v <= hi + _SLACK)
    return ok


def closed_form(robot: Any) -> ClosedForm:
    """The robot's :class:`ClosedForm`, built (and compiled, on first use) once per robot.

    Kept by :meth:`Robot.cached` (key ``("analytic", "closed_form")``).

    Raises:
        NoClosedFormError: The robot has no supported structure.
    """
    structure, table = match(robot)

    def make() -> ClosedForm:
        fns, labels, entries, stages = _functions(robot, structure, table)
        return ClosedForm(structure, table, fns[0], fns[1], tuple(labels),
                          fns[0].function.size1_out(0), 16 if structure.pose else 3,
                          _FREE[structure.name], entries, stages)

    return cast(ClosedForm, robot.cached(("analytic", "closed_form"), make))


def _functions(robot: Any, structure: Structure, table: DHTable
               ) -> tuple[tuple[CompiledFunction, CompiledFunction], list[str],
                          tuple[Callable[..., Any], ...] | None, tuple[tuple[int, ...], ...]]:
    """The first- and closest-solution functions, compiled into one library when possible.

    The library also holds the thin entry points of ``thin.c`` (for the structures whose
    default options are complete: not the ``pitch`` ones, which need ``phi``).
    """
    f0, labels, stages = _build(robot, structure, table, closest=False)
    f1, _, _ = _build(robot, structure, table, closest=True)
    mats = ("Q", "info")
    if getattr(robot, "_compile", True) and backend() != "casadi":
        thin = structure.target != "pitch"
        try:
            lib = build([f0, f1], name=f0.name(), matrix_outputs=mats, flags=_FLAGS,
                        extra_c=_thin_source(robot, structure, f0, f1) if thin else "",
                        methods=_THIN if thin else (), column_major=False)
            entries = None
            if thin and lib.backend == "extension":
                got = [lib.method(m) for m in _THIN]
                entries = tuple(f for f in got if f is not None)
                entries = entries if len(entries) == len(_THIN) else None
            return (lib.function(f0.name(), matrix_outputs=mats),
                    lib.function(f1.name(), matrix_outputs=mats)), labels, entries, stages
        except BuildError:
            pass
    return (CompiledFunction(f0, compile=False, matrix_outputs=mats),
            CompiledFunction(f1, compile=False, matrix_outputs=mats)), labels, None, stages


#: The compiler flags of a closed form's library. Straight-line code: ``-O1`` compiles ~40 %
#: sooner than ``-O2``; with CasADi's small helpers (``casadi_sq``, ``casadi_fabs``,
#: ``casadi_fmin``, ...) inlined and called directly rather than through the PLT (no
#: interposition of the library's own symbols) it runs as fast as ``-O2`` (UR5: 5.9 against
#: 7.2 us a pose for ``-O1`` alone); neither changes a result (no reassociation, no FMA).
_FLAGS = ("-O1", "-finline-small-functions", "-fno-semantic-interposition")

#: The entry points of ``thin.c``.
_THIN = ("optik_cf_all", "optik_cf_one", "optik_cf_bind", "optik_cf_lazy")


def _thin_source(robot: Any, structure: Structure, f0: ca.Function, f1: ca.Function) -> str:
    """``thin.c`` after its generated header (the sizes, the two functions, the wrapping)."""
    unlimited = [int(bool(r) and not math.isfinite(lo) and not math.isfinite(hi))
                 for r, lo, hi in zip(robot.revolute, robot.lower, robot.upper, strict=True)]
    a, b = f0.name(), f1.name()
    head = "\n".join([
        "\n/* ---- the thin entry points of the closed form (thin.c) ---- */",
        f"#define CF_NB {f0.size1_out(0)}",
        f"#define CF_DOF {robot.dof}",
        f"#define CF_NX {16 if structure.pose else 3}",
        f"#define CF_NINFO {len(INFO)}",
        f"#define CF_PLANAR {int(structure.target == 'planar')}",
        f"#define CF_ANY_UNLIMITED {int(any(unlimited))}",
        f"#define CF_EVAL_FIRST(in, out) {a}_optik_rm_(in, out, {a}_optik_iw, {a}_optik_w)",
        f"#define CF_EVAL_CLOSEST(in, out) {b}_optik_rm_(in, out, {b}_optik_iw, {b}_optik_w)",
        *(["#ifdef OPTIK_EXTENSION",
           f"static const int cf_unlimited[{robot.dof}] = {{{', '.join(map(str, unlimited))}}};",
           "#endif"] if any(unlimited) else []), ""])
    return head + resources.files(__package__).joinpath("thin.c").read_text()


def closed_form_function(robot: Any, *, closest: bool = False) -> CompiledFunction:
    """The compiled ``(x, q0, par) -> (Q, info, best)`` of ``robot`` (see the module doc).

    Args:
        robot: A robot with a closed-form structure.
        closest: The function that chooses the solution closest to ``q0`` (else the first).
    """
    cf = closed_form(robot)
    return cf.closest if closest else cf.function


# ---------------------------------------------------------------------------- unreachable
def unreachable(robot: Any, cf: ClosedForm, Q: np.ndarray, info: np.ndarray
                ) -> tuple[np.ndarray, str] | None:
    """The best effort and the message of a target without a solution, from the outputs.

    From one evaluation (``Q`` (nb, dof), ``info`` (nb, 11)) in which no branch reaches the
    target (every ``why`` nonzero): the message from the per-branch diagnostics (as the
    numpy closed form words it, :mod:`._present`) and the best effort, the first of the
    existing branches nearest to the target (position error plus the robot's size times the
    orientation error, as the numpy closed form measures it). ``None`` where the numpy
    closed form must answer: a branch reaches the target but failed its FK check, a tool
    transform or a tool pitch (measured otherwise there), or a planar arm with a base.
    """
    st, table = cf.structure, cf.table
    if st.target == "pitch" or table.tool is not None or (
            st.target == "planar" and table.base is not None):
        return None
    why = info[:, 8]
    if not np.all(why != 0.0):
        return None
    exists = info[:, 7] == 1.0
    rows = [Branch([], 0, [], 0, exists=bool(exists[i]), why=int(why[i]),
                   at=(float(info[i, 9]), float(info[i, 10])), stage=cf.stages[i])
            for i in range(len(why))]
    _, fail = candidates(rows, False, lambda b: [], NAMES[st.name])
    message = fail or "target unreachable"
    idx = np.flatnonzero(exists)
    if idx.size == 0:
        return None
    err = info[idx, 2] + (table.size * info[idx, 3] if st.pose else 0.0)
    slack = 1e-12 * max(1.0, table.size)
    i = int(idx[int(np.flatnonzero(err <= err.min() + slack)[0])])
    q = np.where(robot.revolute, wrap_angle(Q[i]), Q[i])
    return q, message + "; best_effort is the arm stretched/folded toward the target"


# ---------------------------------------------------------------------------- batches
@dataclass
class AnalyticBatchResult(BatchResult):
    """:class:`~optik.solvers.result.BatchResult` of the closed form, with every solution.

    Attributes:
        solutions: (N, nb, dof) every branch's configuration (meaningful where ``valid``).
        valid: (N, nb) which branches are verified solutions (FK within ``tol``, distinct).
        n_solutions: (N,) number of valid branches per target.
        label: (N,) the label of the chosen branch (``None`` where unreachable).
    """

    solutions: np.ndarray
    valid: np.ndarray
    n_solutions: np.ndarray
    label: np.ndarray


def solve_batch_analytic(robot: Any, targets: ArrayLike, *, q0: ArrayLike | None = None,
                         phi: float | None = None, tol: float = 1e-9,
                         tol_angle: float | None = None) -> AnalyticBatchResult:
    """Closed-form IK of many targets at once, the loop over targets in C.

    Per target, the same answer as ``optik.solve(robot, T, method="analytic", q0=...)``: the
    solution nearest to ``q0`` (given) or the first one within the limits (else the first);
    a target without a verified solution gets the numpy closed form's best effort and status
    ``unreachable``.

    Args:
        robot: A robot with a closed-form structure.
        targets: (N, 4, 4) poses for the 6R structures, (N, 3) positions (or (N, 2) for
            ``planar_2r``) for the others [m].
        q0: One (dof,) start for all, (N, dof) starts, or ``None``.
        phi: Tool pitch [rad] (``planar_wrist_4r`` only).
        tol: FK check of the position [m].
        tol_angle: FK check of the orientation [rad] (default ``tol``).

    Returns:
        The :class:`AnalyticBatchResult`.

    Raises:
        NoClosedFormError, ShapeError, NonFiniteError, InvalidOptionError: As for
            :func:`~optik.solvers.analytic.analytic_solve`.
    """
    t0 = time.perf_counter()
    cf = closed_form(robot)
    st = cf.structure
    phi = check_pitch(st, str(robot.name), phi)
    shapes = [(4, 4)] if st.pose else [(3,), (2,)] if st.target == "planar" else [(3,)]
    _, X = batch_targets(targets, shapes)
    if X.shape[1] == 2:  # planar x-y targets
        X = np.concatenate([X, np.zeros((X.shape[0], 1))], axis=1)
    n, dof = X.shape[0], robot.dof
    starts, shared = batch_starts(q0, n, dof, np.zeros(dof))
    if n == 0:
        return AnalyticBatchResult(
            **vars(empty_batch(dof, "analytic", t0)), solutions=np.empty((0, cf.n_branches, dof)),
            valid=np.empty((0, cf.n_branches), dtype=bool), n_solutions=np.empty(0, dtype=int),
            label=np.empty(0, dtype=object))
    par = np.array([0.0 if q0 is None else 1.0, float(tol), 0.0 if phi is None else phi,
                    float(tol if tol_angle is None else tol_angle)])
    fn = cf.function if q0 is None else cf.closest
    Q, info, best = fn.batch(X, starts, par, broadcast=(False, shared, True))
    idx = best[:, 0].astype(np.int64)
    found = idx >= 0
    rows = info[np.arange(n), np.maximum(idx, 0)]
    q = np.ascontiguousarray(best[:, 1:])
    pos, ang = rows[:, 2].copy(), rows[:, 3].copy()
    within = found & (rows[:, 1] == 1.0)
    labels = np.array(cf.labels, dtype=object)[rows[:, 4].astype(np.int64)]
    labels[~found] = None
    for i in np.flatnonzero(~found):  # the best effort: from the diagnostics, else numpy
        target = X[i].reshape(4, 4) if st.pose else X[i]
        made = unreachable(robot, cf, Q[i], info[i]) if idx[i] == -1 else None
        if made is not None:
            qi = made[0]
        else:
            out = analytic_solve(robot, target, phi=phi)
            qi = out.best_effort if out.best_effort is not None else (
                out.solutions[0].q if out.solutions else np.zeros(dof))
        q[i] = qi
        F = robot.fk(qi)
        Tt = target if st.pose else None
        if Tt is not None:
            pos[i], ang[i] = pose_distance(F, Tt)
        else:
            k = 2 if st.target == "planar" else 3
            pos[i] = float(np.linalg.norm(F[:k, 3] - target[:k]))
            ang[i] = 0.0
        within[i] = False
    q = wrap_unlimited(robot, q)  # the promise of every result (see result.finish)
    status = np.array([Status.CONVERGED if f else Status.UNREACHABLE for f in found],
                      dtype=object)
    valid = info[:, :, 0] == 1.0
    return AnalyticBatchResult(
        q=q, success=within, status=status, iterations=np.zeros(n, dtype=np.int64),
        position_error=pos, orientation_error=ang, starts=np.ones(n, dtype=np.int64),
        time=time.perf_counter() - t0, method="analytic", solutions=Q, valid=valid,
        n_solutions=valid.sum(axis=1), label=labels)
