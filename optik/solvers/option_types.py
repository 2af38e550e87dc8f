"""The options of each method as typed dictionaries, for editors and type checkers.

:func:`optik.solve` takes a method's options as keywords (``**options``), checked at run time
against the method's :class:`~optik.solvers.options.OptionSpec` (an unknown or misspelt one
raises an error listing the valid names; :func:`optik.method_options` lists them with their
defaults). For completion and static checks, each method family has a :class:`TypedDict`
here with every option, its type and its meaning (the same names, tested against the
registry)::

    from optik.solvers.option_types import LMOptions

    opts: LMOptions = {"tol": 1e-8, "restarts": 50, "select": "closest"}   # checked by mypy
    res = optik.solve(robot, T, method="lm", **opts)

:data:`BY_METHOD` maps each registered method to its dictionary type. :func:`optik.solve`
has one ``typing.overload`` per built-in method over these types (``method="lm"`` selects
``**options: Unpack[LMOptions]``), so an editor shows each method's options; a last overload
takes any registered name with any options (a method registered by user code).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal, TypedDict

from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from ..collision import Scene
    from ..constraints import Constraint
    from ..limits import LinearConstraint
    from ..tasks import Task

__all__ = ["BY_METHOD", "AnalyticOptions", "AutoOptions", "ClassicalOptions", "DLSOptions",
           "HybridOptions", "LMOptions", "NLPOptions", "NewtonOptions", "QPOptions",
           "TransposeOptions"]

TaskKind = Literal["pose", "position", "orientation"]
ErrorKind = Literal["rotvec", "cross", "quaternion", "rpy", "zyz", "body_twist"]


class CollisionOptions(TypedDict, total=False):
    """The collision options of the methods that enforce them (``enforcing_methods()``)."""

    scene: Scene | None
    """Obstacles (:class:`optik.Scene`) to keep ``margin`` from; self-collision is checked too
    when the robot has collision geometry (default ``None``: no collision check)."""
    margin: float
    """Smallest distance kept from obstacles and between links [m] (default 0)."""
    self_collision: bool | None
    """Check self-collision (``None``: with a scene when the robot has geometry)."""


class LMOptions(CollisionOptions, total=False):
    """``method="lm"``: the compiled Levenberg-Marquardt loop with seeded restarts."""

    frame: str | None
    """Driven frame (default: the tip)."""
    tol: float
    """Position tolerance of success [m] (default 1e-6)."""
    tol_angle: float
    """Rotation-angle tolerance of success [rad] (default 1e-5)."""
    max_iter: int
    """Steps per start (default 20)."""
    restarts: int
    """Seeded random starts after ``q0`` (default 500); the first success ends the solve."""
    timeout: float | None
    """Budget of the solve [s], CPU time of the solving thread (default 5 ms)."""
    seed: int | None
    """Seed of the random starts (default 0; ``None``: a fresh one)."""
    select: Literal["first", "closest", "manipulability"]
    """Which solution: the ``"first"`` found, the ``"closest"`` to ``q0``, the highest
    ``"manipulability"`` (the last two use up the starts or the budget)."""


class AutoOptions(LMOptions, total=False):
    """``method="auto"`` (the default): ``lm``, or damped least squares where it cannot run."""

    task: TaskKind | None
    """``"pose"`` (default for a (4, 4) target), ``"position"`` or ``"orientation"``."""
    error: ErrorKind
    """Orientation-error kind (not ``"rotvec"``: damped least squares runs)."""
    weights: ArrayLike | None
    """Per-component weights, (6,) or (3,) (given: damped least squares runs)."""


class ClassicalOptions(TypedDict, total=False):
    """What the classical iterations share (``newton``, ``dls``, ``transpose``, ``hybrid``)."""

    frame: str | None
    """Driven frame (default: the tip)."""
    task: TaskKind | None
    """``"pose"`` (default for a (4, 4) target), ``"position"`` or ``"orientation"``."""
    error: ErrorKind
    """Orientation-error kind (default ``"rotvec"``)."""
    weights: ArrayLike | None
    """Per-component weights, (6,) or (3,); a zero removes the component."""
    jacobian: Literal["geometric", "exact"]
    """``"geometric"`` (the textbook J, default) or ``"exact"`` (-de/dq of the error)."""
    tol: float
    """Position tolerance [m] (and of the error norm; default 1e-6)."""
    tol_angle: float | None
    """Rotation-angle tolerance [rad] (default ``None``: ``tol``)."""
    tol_q: float
    """Joint-increment tolerance: a smaller step ends the run (default 1e-10)."""
    max_iter: int
    """Most updates per start (default 100)."""
    norm: Literal["2", "max"]
    """Norm of the stopping rule (default ``"2"``)."""
    restarts: int
    """Extra seeded random starts (default 0); the first success ends the solve."""
    seed: int | None
    """Seed of the random starts (default 0; ``None``: a fresh one)."""
    clamp_limits: bool
    """Keep every iterate within the joint limits (default ``False``)."""
    timeout: float | None
    """Wall-time budget of the whole solve [s] (default ``None``: none)."""
    history: bool
    """Keep the iterates (at most 10,000; ``False``: the first and the last)."""


class NewtonOptions(ClassicalOptions, total=False):
    """``method="newton"``: J^-1 e (pseudo-inverse when J is not square)."""

    singular_tol: float | None
    """Stop with ``singular`` before a step where ``|det J|`` / sigma_min is below it."""
    inverse: Literal["auto", "inverse", "pinv"]
    """``"auto"`` (J^-1, J^+ where J^-1 does not exist), ``"inverse"`` (J^-1 only:
    ``singular`` at a singular J) or ``"pinv"`` (J^+ always)."""
    gamma: float
    """Step size: ``q <- q + gamma dq`` (default 1: the full Newton step)."""


class DLSOptions(ClassicalOptions, total=False):
    """``method="dls"``: damped least squares."""

    damping: float | Literal["adaptive"]
    """Damping lambda, or ``"adaptive"`` (lambda^2 = 1/2 ||e||^2 + 1e-6; the default)."""


class TransposeOptions(ClassicalOptions, total=False):
    """``method="transpose"``: the gradient step alpha J^T K e."""

    alpha: float
    """Step size (default 1)."""
    gain: ArrayLike | None
    """Gain matrix K: a scalar, (m,) or (m, m), symmetric positive definite."""
    line_search: Literal["armijo"] | None
    """``"armijo"``: backtracking on 1/2 e^T K e (default ``None``: fixed steps)."""


class HybridOptions(TransposeOptions, total=False):
    """``method="hybrid"``: gradient steps, then Newton once close and well conditioned."""

    singular_tol: float
    """sigma_min(J) needed to take Newton steps (default 1e-3)."""
    switch_tol: float
    """Error norm below which Newton steps start (default 1)."""


class AnalyticOptions(CollisionOptions, total=False):
    """``method="analytic"``: the closed forms of the textbook structures."""

    limits: Literal["flag", "filter"]
    """``"flag"`` solutions outside the joint limits (default) or ``"filter"`` them out."""
    phi: float | None
    """Tool pitch [rad] (planar-wrist 4R arms only)."""
    tol: float
    """FK check of every solution's position [m] (default 1e-9)."""
    tol_angle: float | None
    """FK check of every solution's orientation [rad] (default ``None``: ``tol``)."""


class NLPOptions(CollisionOptions, total=False):
    """``method="nlp"``: one CasADi nonlinear program, constraints hard."""

    frame: str | None
    """Frame of the target (default: the tip)."""
    constraints: Sequence[Constraint]
    """Hard constraints (:mod:`optik.constraints`)."""
    plugin: Literal["sqpmethod", "ipopt", "sqp"]
    """The ``nlpsol`` plugin (default ``"sqpmethod"``; ``"sqp"``: the compiled loop)."""
    plugin_options: Mapping[str, Any] | None
    """Options merged into the plugin's (e.g. ``{"qpsol": "qrqp"}``)."""
    max_iter: int | None
    """The plugin's iteration limit per solve (``None``: 50 sqpmethod, 200 IPOPT)."""
    W: ArrayLike | None
    """Objective weights: (dof,) or (dof, dof)."""
    q_ref: ArrayLike | None
    """Reference of the objective (default: the start)."""
    tol: float
    """Position tolerance of the target [m] (default 1e-6)."""
    tol_angle: float
    """Rotation-angle tolerance of the target [rad] (default 1e-5)."""
    tol_constraints: float
    """Largest constraint violation [m] / [rad] (default 1e-6)."""
    restarts: int
    """Extra seeded random starts (default 0)."""
    seed: int | None
    """Seed of the random starts (default 0; ``None``: a fresh one)."""
    timeout: float | None
    """Budget of the solve [s] (default ``None``: none)."""
    elastic: bool | None
    """l1-elastic constraint rows (default: on for sqpmethod)."""
    penalty: float
    """Weight of the l1 penalty of the elastic slacks (default 100)."""
    penalty_updates: int
    """Re-solves with the penalty x10 when an elastic run stopped with constraints unmet."""
    relax_limits: float
    """The continuation's joint bounds widened by this fraction of each range (default 0.1)."""
    elastic_restarts: int
    """Re-solves from the start with the penalty x10, x100, ... once that left them unmet
    (default 1)."""
    rescue: bool | None
    """A failed start run again by ``sqpmethod`` + qrqp, kept when it succeeds (default
    ``None``: on for the default plugin only; ``True`` adds it to ``plugin="sqp"``)."""
    tasks: Sequence[Task]
    """Soft tasks (:mod:`optik.tasks`) added to the objective."""
    centering: float
    """Weight of the joint-centering term (default 0)."""
    manipulability: float
    """Weight of the manipulability term (maximised) of the target frame (default 0)."""
    influence: float
    """Distance above ``margin`` [m] within which a pair enters the minimum-distance row."""


class QPOptions(CollisionOptions, total=False):
    """``method="qp"``: the per-step QP (:class:`optik.DiffIK`) iterated to convergence."""

    frame: str | None
    """Driven frame (default: the tip)."""
    task: TaskKind | None
    """``"pose"`` (default for a (4, 4) target), ``"position"`` or ``"orientation"``."""
    error: ErrorKind
    """Orientation-error kind (default ``"rotvec"``)."""
    weights: ArrayLike | None
    """Per-component weights, (6,) or (3,)."""
    backend: str
    """QP backend (:func:`optik.qp.available_backends`; default ``"daqp"``)."""
    backend_options: Mapping[str, Any] | None
    """The QP backend's options."""
    W: ArrayLike | None
    """Joint weights of 1/2 dq^T W dq: (dof,) or (dof, dof)."""
    lm_damping: float
    """Levenberg-Marquardt mu of mu ||e||^2 ||dq||^2 (default 1e-3)."""
    damping: float
    """Tikhonov lambda on ||dq||^2 (default 1e-12)."""
    max_step: float
    """Trust region: |dq_i| <= max_step [rad] / [m] (default 0.5)."""
    limit_gain: float
    """Fraction of the distance to a joint bound one step may cover (default 1)."""
    hard: bool
    """The target as an equality of every QP (default ``False``)."""
    limits: Sequence[LinearConstraint]
    """Extra rows A dq <= b (:class:`optik.LinearConstraint`)."""
    tol: float
    """Position tolerance of the target [m] (default 1e-6)."""
    tol_angle: float
    """Orientation tolerance of the target [rad] (default 1e-5)."""
    tol_q: float
    """Increment tolerance: a smaller step ends the run, ``stalled`` (default 1e-12)."""
    max_iter: int
    """Most QP steps per start (default 100)."""
    restarts: int
    """Extra seeded random starts (default 0)."""
    seed: int | None
    """Seed of the random starts (default 0; ``None``: a fresh one)."""
    timeout: float | None
    """Wall-time budget [s] (default ``None``: none)."""
    history: bool
    """Keep the iterates (``False``: the first and the last)."""
    influence: float
    """With a scene: pairs closer than ``margin + influence`` [m] give a row (default 0.1)."""
    collision_gain: float
    """With a scene: fraction in (0, 1] of the distance to the margin one step may cover
    (default 0.5)."""


#: Each method's options type (``tests/test_first_hour.py`` checks the keys against
#: :func:`optik.method_options` of every registered method).
BY_METHOD: dict[str, type] = {
    "auto": AutoOptions, "lm": LMOptions, "newton": NewtonOptions, "dls": DLSOptions,
    "transpose": TransposeOptions, "hybrid": HybridOptions, "analytic": AnalyticOptions,
    "nlp": NLPOptions, "qp": QPOptions,
}
