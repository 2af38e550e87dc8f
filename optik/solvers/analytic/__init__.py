"""Closed-form (analytic) inverse kinematics, chosen by the robot's kinematic structure.

The closed form is picked from the *shape* of the robot's DH table (``robot.model.meta["dh"]``,
see :mod:`optik.dh`), never from its name: any robot built with :meth:`optik.Robot.from_dh`
whose table has a supported shape is solved, with its own lengths. :func:`structures` lists
the shapes and :func:`structure_of` names a robot's; :mod:`.structure` states the conditions of
each. A robot without one raises :class:`~optik.NoClosedFormError`, whose message says why
(no DH table, or which DH entry breaks the nearest structure).

Every solver returns *all* distinct solutions, each with a human-readable label of its branch
(shoulder, elbow, wrist). Joint limits are ignored: filtering is left to the caller. Modules:
:mod:`.structure` (classification), :mod:`.planar` (``planar_2r``, ``planar_wrist_4r``),
:mod:`.polar` (``rrp_polar``), :mod:`.elbow` (``elbow_offset``), :mod:`.wrist6r`
(``spherical_wrist_6r``, ``ur_6r``), with the shared sub-problems in ``_subproblems``.

Every closed form is assembled once (:mod:`._assembly`: every branch of a structure, written
over a backend: numpy floats or CasADi SX, with per-branch diagnostics of why a branch has no
solution) and evaluated two ways: by the numpy solvers above (:func:`analytic_solve`, the
reference: labelled outcomes with messages and best efforts, :mod:`._present` adding the
texts), and compiled per robot (:mod:`.compiled`: :func:`closed_form`): all branches, the FK
check of each by the robot's own kinematics, the wrapping into the joint limits, the
deduplication, the choice of the first or closest solution and the diagnostics in one C
call. The ``analytic`` method (:func:`optik.solve` / :func:`optik.solve_all`) and
:func:`solve_batch_analytic` (many targets, the loop in C) run the compiled one (with no
option, through one C entry point that also checks the inputs and builds the results:
``thin.c``); an unreachable target's message and best effort come from the compiled
diagnostics, and the numpy one answers what they do not cover.

Modules: :mod:`.solve` (:func:`analytic_solve`, the numpy closed forms), :mod:`.compiled` (the
compiled closed form and :func:`solve_batch_analytic`), :mod:`.method` (the ``analytic``
method, registered here; it was ``optik.solvers.closed_form``, which still imports).

Conventions shared by the solvers:

* Revolute angles are wrapped to (-pi, pi] (:func:`optik.joints.wrap_angle`); two solutions
  that agree within 1e-9 (modulo 2 pi for revolute joints) are reported once.
* A solution that is one member of an infinite family (a joint left arbitrary), or one in
  which two branches coincide (a workspace-boundary or wrist singularity), carries a
  ``singular`` text saying which; the representative chosen for an arbitrary joint is stated.
* Tolerances: lengths within ``1e-12`` times the robot's size (sum of ``|a|`` and ``|d|``, or the
  target distance if larger) are treated as equal; a wrist with ``|sin q5| <= 1e-12`` is
  singular.
* A robot is classified once (:func:`.structure.match` keeps the result per robot object).

Adding a structure: one :class:`~.structure.Structure` in ``structure.STRUCTURES`` (its DH
conditions and its kind of target), its assembly in ``_assembly.ASSEMBLIES`` and one solver in
``solve._SOLVERS`` with the signature :data:`Solver` (the assembly with the numpy backend,
plus its texts). A solver sees the robot through its :class:`~._base.DHTable` only (the
standard-equivalent ``a, d, alpha, theta``, base, tool, and :meth:`~._base.DHTable.fk` for
chains), so one compiled function per structure, with the table's entries as inputs, can serve
every robot of that structure.
"""

from ...exceptions import NoClosedFormError
from ._base import AnalyticOutcome, AnalyticSolution
from ._base import Cand as Cand  # the names below import from here as before the split
from ._base import DHTable as DHTable
from ._base import FloatArray as FloatArray
from ._base import finalize as finalize
from ._base import inv as inv
from .compiled import (
    AnalyticBatchResult,
    ClosedForm,
    closed_form,
    closed_form_function,
    solve_batch_analytic,
)
from .elbow import solve_elbow_offset as solve_elbow_offset
from .method import METHOD, ClosedFormResult
from .planar import solve_planar_2r as solve_planar_2r
from .planar import solve_planar_wrist_4r as solve_planar_wrist_4r
from .polar import solve_rrp_polar as solve_rrp_polar
from .solve import Solver, analytic_solve, check_pitch, supports
from .structure import Structure as Structure
from .structure import match as match
from .structure import structure_of, structures
from .wrist6r import solve_spherical_wrist_6r as solve_spherical_wrist_6r
from .wrist6r import solve_ur_6r as solve_ur_6r

_pitch = check_pitch  # the former private name

__all__ = [
    "METHOD",
    "AnalyticBatchResult",
    "AnalyticOutcome",
    "AnalyticSolution",
    "ClosedForm",
    "ClosedFormResult",
    "NoClosedFormError",
    "Solver",
    "analytic_solve",
    "check_pitch",
    "closed_form",
    "closed_form_function",
    "solve_batch_analytic",
    "structure_of",
    "structures",
    "supports",
]
