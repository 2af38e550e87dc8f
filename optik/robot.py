"""The :class:`Robot`: one kinematic model in CasADi, evaluated through compiled functions.

The symbolic forward kinematics of every frame is built once per robot (CasADi ``SX``). From it,
``casadi.Function`` objects are made on demand -- per frame and kind -- cached, and compiled to C
(see :mod:`optik.build`). Every solver in optik evaluates these same functions; nothing is
derived twice.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal, TypeVar, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_configuration, as_configurations
from .build import CompiledFunction, named_function
from .exceptions import InvalidInputError, InvalidOptionError, NonFiniteError
from .model import Joint, KinematicModel

if TYPE_CHECKING:
    from .collision import DistanceResult, RobotCollision, Scene
    from .geometry import Shape

__all__ = ["FUNCTION_KINDS", "Robot"]

Reference = Literal["world", "local"]

#: Kinds of compiled function a robot provides per frame, with their outputs.
FUNCTION_KINDS: dict[str, tuple[str, ...]] = {
    "fk": ("T",),
    "jacobian": ("J",),
    "jacobian_local": ("J",),
    "fk_jacobian": ("T", "J"),
    "fk_jacobian_local": ("T", "J_local"),
}


def _axis_motion(joint: Joint, qi: ca.SX) -> ca.SX:
    """The (4, 4) motion of a joint at position ``qi`` (a symbolic scalar)."""
    a = np.asarray(joint.axis, dtype=float)
    M = ca.SX.eye(4)
    if joint.revolute:
        c, s = ca.cos(qi), ca.sin(qi)
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        aa = np.outer(a, a)
        for r in range(3):
            for k in range(3):
                # R = c I + s K + (1 - c) a a^T, written so that zero terms vanish.
                coef_c = (1.0 if r == k else 0.0) - aa[r, k]
                M[r, k] = aa[r, k] + coef_c * c + K[r, k] * s
    else:
        for r in range(3):
            M[r, 3] = a[r] * qi
    return M


T_obj = TypeVar("T_obj")
_MISSING = object()

#: Most configurations :meth:`Robot.random_configurations` draws in one call.
_MAX_SAMPLES = 10**8
#: Largest total length of a model's constant translations [m]: beyond it, sums of link
#: offsets (and products with them) could overflow to infinity in the kinematics.
_MAX_REACH = 1e100


def _check_finite_model(model: KinematicModel) -> None:
    """Refuse a model whose numbers are not finite or whose kinematics could overflow.

    Raises:
        NonFiniteError: A joint's origin, axis, post transform or mimic numbers are NaN / inf.
        InvalidInputError: A NaN limit, or the summed link offsets exceed :data:`_MAX_REACH`.
    """
    reach = 0.0
    for j in model.joints:
        for what, value in (("origin", j.origin), ("axis", j.axis), ("post", j.post),
                            ("mimic", j.mimic[1:] if j.mimic else ())):
            a = np.asarray(value, dtype=float)
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            if bad:
                raise NonFiniteError(f"joint {j.name!r} {what} of model {model.name!r}", bad)
        if math.isnan(j.lower) or math.isnan(j.upper) or math.isnan(j.velocity):
            raise InvalidInputError(f"joint {j.name!r} of model {model.name!r} has a NaN limit")
        reach += float(np.abs(j.origin[:3, 3]).sum() + np.abs(j.post[:3, 3]).sum())
        if j.kind == "prismatic":
            reach += max(abs(x) for x in (j.lower, j.upper) if math.isfinite(x)) \
                if math.isfinite(j.lower) or math.isfinite(j.upper) else 0.0
    if not reach <= _MAX_REACH:
        raise InvalidInputError(
            f"model {model.name!r}: its link offsets sum to {reach:.3g} m (more than "
            f"{_MAX_REACH:g} m): the kinematics would overflow (check the model's units)")


def _rebuild(model: KinematicModel, compile: bool, name: str, params: dict,
             collision: Any = None, named: dict | None = None) -> Robot:
    robot = Robot(model, compile=compile, name=name)
    robot.params = dict(params)
    robot._named = dict(named or {})
    if isinstance(collision, tuple):  # the URDF source, not read yet
        robot._collision_source = collision
    elif collision is not None:
        robot._collision = collision._attach(robot)
    return robot


#: Rows of the world Jacobian each ``rows`` of :meth:`Robot.manipulability` takes.
_MANIPULABILITY_ROWS: dict[str, tuple[int, ...]] = {
    "all": (0, 1, 2, 3, 4, 5), "position": (0, 1, 2), "orientation": (3, 4, 5),
    "planar": (0, 1, 5)}


#: The frame arguments the validated fast calls are looked up by (see ``Robot._single``).
_NAMES = frozenset({str, type(None)})


def _unbound(q: Any) -> None:
    """The fast call of an entry point not bound yet: the full path runs."""
    return None


def _unbound_solve(target: Any, q0: Any = None, method: Any = None, **options: Any) -> None:
    """A thin solve before its compiled code is built: the full path runs."""
    return None


def _limit_number(v: Any, name: str) -> float:
    """A joint limit: a real number, infinities allowed, NaN not."""
    from ._validate import real_number

    return real_number(v, name, allow_inf=True)


def _batched(q: ArrayLike) -> bool:
    """Whether ``q`` is an (N, dof)-like batch (anything else is checked as one configuration)."""
    if type(q) is np.ndarray:
        return q.ndim == 2
    try:
        return np.ndim(q) == 2
    except (TypeError, ValueError):  # ragged nesting: refused by the configuration check
        return False


class Robot:
    """A robot manipulator: kinematic model plus compiled kinematics.

    Build one with :meth:`from_urdf`, :meth:`from_dh` or :func:`optik.robots.load`.

    Args:
        model: The kinematic model.
        compile: Compile the kinematics to C (cached on disk) when a C compiler is available
            (default ``None``: yes). The environment variable ``OPTIK_COMPILE=0`` turns it off
            everywhere. Results are identical either way; compiled calls are ~8x faster.
        name: Robot name (default: the model's).

    Attributes:
        model: The kinematic model.
        name: Robot name.
        params: The parameters a built-in robot was made with (empty otherwise).
    """

    # the thin closed forms, (target, q0) -> results or None: replaced per robot by the C
    # entries of its compiled closed form (optik.solvers.analytic.method._install)
    _analytic_all: Callable[[Any, Any], Any] = staticmethod(_unbound_solve)  # type: ignore[assignment]
    _analytic_one: Callable[[Any, Any], Any] = staticmethod(_unbound_solve)  # type: ignore[assignment]

    def __init__(
        self, model: KinematicModel, *, compile: bool | None = None, name: str | None = None
    ) -> None:
        if model.dof == 0:
            src = model.meta.get("file")
            where = f" (URDF {src})" if src else ""
            raise InvalidInputError(
                f"model {model.name!r}{where} has no moving joint below base {model.base!r} "
                "(fixed joints only): nothing to solve for")
        _check_finite_model(model)
        self.model = model
        self.name = name or model.name
        self.params: dict = dict(model.meta.get("params", {}))
        # OPTIK_COMPILE=0 turns compilation off globally (see optik.build.backend).
        self._compile = True if compile is None else bool(compile)
        joints = model.moving_joints
        self._lower = np.array([j.lower for j in joints], dtype=float)
        self._upper = np.array([j.upper for j in joints], dtype=float)
        self._vel = np.array([j.velocity for j in joints], dtype=float)
        self._rotates = np.array([j.revolute for j in joints], dtype=bool)
        self._revolute = self._rotates.copy()  # angles modulo 2 pi
        by_name = {j.name: j for j in model.joints}
        for name, (master, mult, _) in model.mimic_joints.items():
            if not (by_name[name].revolute and float(mult).is_integer()):
                # q_master + 2 pi moves this mimic by mult * 2 pi: not the same configuration
                self._revolute[model.index[master]] = False
        self._free_revolute = self._revolute & ~np.isfinite(self._lower) & ~np.isfinite(
            self._upper)
        self._q = ca.SX.sym("q", model.dof)
        self._T: dict[str, ca.SX] | None = None
        self._axes: dict[str, tuple[ca.SX, ca.SX]] = {}
        self._functions: dict[tuple, CompiledFunction] = {}
        # the validated fast calls of fk / jacobian / fk_jacobian, by (kind, frame, reference)
        # (see CompiledFunction.checked): one C call that checks q and evaluates
        self._fast: dict[tuple, Callable[[Any], Any]] = {}
        # the same for the default frame (and the world reference): attributes, no lookup;
        # for a named frame (world reference), one dict per entry point keyed by the name
        # (no tuple made per call); the batch entries likewise (CompiledFunction.checked_batch)
        self._fk_tip: Callable[[Any], Any] = _unbound
        self._jacobian_tip: Callable[[Any], Any] = _unbound
        self._fk_jacobian_tip: Callable[[Any], Any] = _unbound
        self._fk_batch_tip: Callable[[Any], Any] = _unbound
        self._jacobian_batch_tip: Callable[[Any], Any] = _unbound
        self._fk_jacobian_batch_tip: Callable[[Any], Any] = _unbound
        self._fk_at: dict[str, Callable[[Any], Any]] = {}
        self._jacobian_at: dict[str, Callable[[Any], Any]] = {}
        self._fk_jacobian_at: dict[str, Callable[[Any], Any]] = {}
        self._fk_batch_at: dict[str, Callable[[Any], Any]] = {}
        self._jacobian_batch_at: dict[str, Callable[[Any], Any]] = {}
        self._fk_jacobian_batch_at: dict[str, Callable[[Any], Any]] = {}
        # the compiled LM solvers of the tip, [position, pose] (optik.solvers.lm.method), and
        # the thin solve, _lm_thin(target, q0, method, **options) (lm.method.install_thin),
        # and those of named frames by name (the tip's call hands frame= to them, in C)
        self._default_ik: list[Any] = [None, None]
        self._lm_thin: Callable[..., Any] = _unbound_solve
        self._lm_thin_at: dict[str, Callable[..., Any]] = {}
        self._objects: dict[tuple, Any] = {}  # see cached()
        self._object_locks: dict[tuple, threading.Lock] = {}
        self._objects_lock = threading.Lock()
        self._collision: RobotCollision | None = None
        # (URDF source, XML text, package_dirs, fixed_joints): read on first use
        self._collision_source: tuple | None = None
        # named configurations beyond "zero" and "middle" (see configurations)
        self._named: dict[str, NDArray[np.float64]] = {}

    def __reduce__(self) -> tuple:
        """Pickle (and deep-copy) as the model (and the collision geometry).

        The copy rebuilds its symbols and reloads its compiled functions from the on-disk cache
        (no compile), so robots cross processes (multiprocessing, Ray).
        """
        coll = self._collision if self._collision is not None else self._collision_source
        return (_rebuild, (self.model, self._compile, self.name, self.params, coll,
                           self._named))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | bytes | os.PathLike,
        base: str | None = None,
        tip: str | Sequence[str] | None = None,
        *,
        compile: bool | None = None,
        srdf: str | bytes | os.PathLike | None = None,
        package_dirs: Sequence[str | os.PathLike] | None = None,
        fixed_joints: Mapping[str, float] | None = None,
    ) -> Robot:
        """Load a robot from a URDF file (or XML string).

        Args:
            path: File path (a UTF-8 file), or the URDF XML text.
            base: Base link (default: the root link).
            tip: End link, or several (default: every link below ``base``, each leaf an end
                frame; a single leaf is then the default frame).
            compile: See :class:`Robot`.
            srdf: An SRDF file (or its XML text) whose ``<disable_collisions>`` pairs are
                never checked (see :attr:`collision`).
            package_dirs: Folders where ``package://`` mesh paths are looked for (see
                :func:`optik.collision._urdf.resolve_mesh_path`).
            fixed_joints: Positions [rad] or [m] of joints *outside* the solved chains that
                collision links hang on (fingers beyond the tip, ...); default 0, clipped
                into the joint's limits.

        Mimic joints follow their master and have no entry in ``q`` (see
        :attr:`mimic_joints`). The collision geometry is read on first use of
        :attr:`collision` -- at once when ``srdf``, ``package_dirs`` or ``fixed_joints`` is
        given, so that their errors show here.

        Raises:
            URDFError: Malformed or non-UTF-8 file (the message names the file and the cause).
            UnsupportedJointError: A floating or planar joint (the message names the link to
                pass as ``base``), a mimic of a missing or fixed joint, or a closed loop.
            InvalidInputError: No moving joint below ``base`` (the message names the file).
            GeometryError: (with ``srdf``, ``package_dirs`` or ``fixed_joints``) bad collision
                geometry, a mesh not found, a bad ``fixed_joints`` entry.
            SRDFError: The SRDF is malformed or names links the URDF does not have.
        """
        from .urdf import _read, load_urdf

        robot = cls(load_urdf(path, base=base, tip=tip), compile=compile)
        src, xml = _read(path)
        robot._collision_source = (src, xml, tuple(os.fspath(d) for d in package_dirs or ()),
                                   dict(fixed_joints or {}))
        if srdf is not None or package_dirs is not None or fixed_joints is not None:
            coll = robot.collision
            if srdf is not None:
                coll.load_srdf(srdf)
        return robot

    @classmethod
    def from_dh(
        cls,
        a: ArrayLike,
        d: ArrayLike,
        alpha: ArrayLike,
        theta: ArrayLike | None = None,
        *,
        convention: Literal["standard", "modified"] = "standard",
        joint_types: str | Sequence[str] | None = None,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
        base: ArrayLike | None = None,
        tool: ArrayLike | None = None,
        name: str = "dh",
        joint_names: Sequence[str] | None = None,
        compile: bool | None = None,
    ) -> Robot:
        """Build a robot from a Denavit-Hartenberg table; see :func:`optik.dh.dh_model`."""
        from .dh import dh_model

        model = dh_model(
            a, d, alpha, theta, convention=convention, joint_types=joint_types, lower=lower,
            upper=upper, velocity=velocity, base=base, tool=tool, name=name,
            joint_names=joint_names,
        )
        return cls(model, compile=compile)

    @classmethod
    def from_screws(
        cls,
        S: ArrayLike,
        M: ArrayLike,
        *,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
        name: str = "poe",
        joint_names: Sequence[str] | None = None,
        compile: bool | None = None,
    ) -> Robot:
        """Build a robot from Lynch and Park's space-frame screw axes and home pose.

        ``T(q) = exp([S_1] q_1) ... exp([S_n] q_n) M``, ``S`` (6, n) columns ``(w, v)``
        (angular first); see :func:`optik.poe.poe_model`.
        """
        from .poe import poe_model

        model = poe_model(S, M, lower=lower, upper=upper, velocity=velocity, name=name,
                          joint_names=joint_names)
        return cls(model, compile=compile)

    # ------------------------------------------------------------------ properties
    @property
    def dof(self) -> int:
        """Number of degrees of freedom (length of ``q``)."""
        return self.model.dof

    @property
    def joint_names(self) -> list[str]:
        """Names of the independent moving joints, in the order of ``q`` (mimics excluded)."""
        return [j.name for j in self.model.moving_joints]

    @property
    def mimic_joints(self) -> dict[str, tuple[str, float, float]]:
        """The joints that follow another one: ``{name: (master, multiplier, offset)}``.

        A mimic joint has no entry in ``q``: its position is ``multiplier * q[master] + offset``
        ([rad] or [m]), ``master`` being one of :attr:`joint_names` (chains of mimics are
        resolved), and its motion is part of the master's column of every Jacobian. Its own
        limits are not enforced (:attr:`lower` and :attr:`upper` are the masters').
        """
        return dict(self.model.mimic_joints)

    def mimic_positions(self, q: ArrayLike) -> dict[str, float]:
        """The position of every mimic joint at ``q`` (dof,): ``{name: value}`` [rad] or [m]."""
        qa = as_configuration(q, self.dof)
        ix = self.model.index
        return {n: float(a * qa[ix[m]] + b) for n, (m, a, b) in self.model.mimic_joints.items()}

    @property
    def lower(self) -> NDArray[np.float64]:
        """(dof,) lower joint limits [rad] or [m]; ``-inf`` where unlimited."""
        return self._lower.copy()

    @property
    def upper(self) -> NDArray[np.float64]:
        """(dof,) upper joint limits [rad] or [m]; ``+inf`` where unlimited."""
        return self._upper.copy()

    @property
    def velocity_limits(self) -> NDArray[np.float64]:
        """(dof,) joint velocity limits [rad/s] or [m/s]; ``+inf`` where unknown."""
        return self._vel.copy()

    @property
    def revolute(self) -> NDArray[np.bool_]:
        """(dof,) whether each coordinate is a revolute angle, taken modulo 2 pi.

        False for a revolute master followed by a mimic joint that is prismatic or has a
        non-integer multiplier: adding 2 pi to it moves the mimic, so it is a different
        configuration.
        """
        return self._revolute.copy()

    @property
    def frames(self) -> tuple[str, ...]:
        """Names of all frames (base first)."""
        return self.model.frames

    @property
    def base(self) -> str:
        """Name of the base frame, in which every pose is expressed."""
        return self.model.base

    @property
    def tips(self) -> tuple[str, ...]:
        """Names of the end frames."""
        return self.model.tips

    @property
    def tip(self) -> str | None:
        """The default frame: the single end frame (``None`` for a tree with several)."""
        return self.model.tips[0] if len(self.model.tips) == 1 else None

    @property
    def compiles(self) -> bool:
        """Whether this robot's functions are compiled to C when a compiler is available.

        The ``compile`` argument of the constructor; ``OPTIK_COMPILE=0`` turns compilation
        off everywhere.
        """
        return self._compile

    @property
    def backend(self) -> str:
        """``"c"`` when kinematics is compiled to C, else ``"casadi"``."""
        f = self.function("fk")
        if not f._ready:
            f._prepare()
        return f.backend

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, dof={self.dof}, base={self.base!r}, tip={self.tip!r})"

    # ------------------------------------------------------------------ collision
    @property
    def collision(self) -> RobotCollision:
        """The robot's collision geometry (:class:`optik.collision.RobotCollision`), built once.

        From a URDF: every link's ``<collision>`` shapes (sphere, box, cylinder, capsule, mesh),
        including links outside the solved chains -- a hand fixed beyond the tip moves with
        the tip; links behind joints that ``q`` does not drive (fingers) are held with those
        joints at ``fixed_joints`` (default 0, clipped into the limits). Adjacent links and
        links rigidly attached to each other are never checked against each other; see
        :meth:`~optik.collision.RobotCollision.allow` and
        :meth:`~optik.collision.RobotCollision.load_srdf` for more. A robot from a DH table
        (or a URDF without ``<collision>``) has an empty model, to which shapes can be added;
        collision checks on it raise :class:`~optik.NoCollisionGeometryError`.
        """
        if self._collision is None:
            from .collision import LinkGeometry, RobotCollision
            from .collision._urdf import LinkTree, read_urdf_collision

            if self._collision_source is not None:
                src, xml, pdirs, fixed = self._collision_source
                data = read_urdf_collision(src, xml, self.model, package_dirs=pdirs,
                                           fixed_joints=fixed)
                links = [LinkGeometry(n, f, T, tuple(sh)) for n, f, T, sh in data.links]
                self._collision = RobotCollision(
                    self, links, names=data.names, tree=data.tree, held=data.held,
                    source=f"URDF {src}" if links else f"URDF {src} has no <collision> "
                    "elements")
            else:
                tree = LinkTree(
                    parent={j.child: (j.parent, j.name, "moving" if j.moving else "fixed")
                            for j in self.model.joints},
                    solved={j.name for j in self.model.joints if j.moving})
                why = "built from a DH table" if self.model.meta.get("source") == "dh" else \
                    "a model without collision geometry"
                self._collision = RobotCollision(self, [], names=self.model.frames, tree=tree,
                                                 source=why)
        return self._collision

    def distances(self, q: ArrayLike, scene: Scene | Iterable[Shape] | None = None, *,
                  self_collision: bool = True) -> DistanceResult:
        """Exact signed distances of every checked pair at ``q`` (coal, the geometry as given).

        Args:
            q: (dof,) joint positions [rad] or [m].
            scene: Obstacles in the base frame (an :class:`optik.Scene` or a list of shapes).
            self_collision: Check the robot's self pairs too (see :attr:`collision`).

        Returns:
            An :class:`optik.collision.DistanceResult`: per pair the signed distance [m]
            (negative: penetration depth), the witness points in the base frame, the names;
            ``.min_distance``, ``.closest``.

        Raises:
            NoCollisionGeometryError: The robot has no collision geometry.
        """
        return self.collision.distances(q, scene, self_collision=self_collision)

    # ------------------------------------------------------------------ limits
    def within_limits(self, q: ArrayLike, *, tol: float = 1e-9) -> bool:
        """Whether ``q`` (dof,) is within the joint limits, with a slack ``tol``."""
        qa = as_configuration(q, self.dof)
        return bool(np.all(qa >= self._lower - tol) and np.all(qa <= self._upper + tol))

    def clamp(self, q: ArrayLike) -> NDArray[np.float64]:
        """``q`` (dof,) clipped to the joint limits."""
        return np.clip(as_configuration(q, self.dof), self._lower, self._upper)

    def sampling_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Bounds for random configurations.

        The joint limits; [-pi, pi] (revolute) or [-1, 1] m (prismatic) where unlimited. A
        revolute range wider than a full turn is narrowed to the turn centred in it, which
        still contains every angle once.
        """
        span = np.where(self._rotates, math.pi, 1.0)
        lo = np.where(np.isfinite(self._lower), self._lower, -span)
        hi = np.where(np.isfinite(self._upper), self._upper, span)
        wide = self._revolute & (hi - lo > 2 * math.pi)
        if wide.any():
            mid = 0.5 * (lo + hi)
            lo = np.where(wide, mid - math.pi, lo)
            hi = np.where(wide, mid + math.pi, hi)
        return lo, hi

    def random_configurations(
        self, n: int, *, rng: np.random.Generator | int | None = None
    ) -> NDArray[np.float64]:
        """(n, dof) configurations drawn uniformly within :meth:`sampling_bounds`.

        Args:
            n: How many (an integer >= 0, at most 10**8).
            rng: A numpy ``Generator``, a seed (an integer >= 0) or ``None`` (fresh entropy).

        Raises:
            InvalidInputError: ``n`` or ``rng`` is not one of those.
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not \
                0 <= int(n) <= _MAX_SAMPLES:
            raise InvalidInputError(f"n must be an integer in [0, {_MAX_SAMPLES}], got {n!r:.40}")
        if isinstance(rng, np.random.Generator):
            gen = rng
        elif rng is None or (isinstance(rng, int | np.integer) and not isinstance(rng, bool)
                             and int(rng) >= 0):
            gen = np.random.default_rng(None if rng is None else int(rng))
        else:
            raise InvalidInputError("rng must be a numpy Generator, a seed (an integer >= 0) or "
                                    f"None, got {rng!r:.40}")
        lo, hi = self.sampling_bounds()
        return gen.uniform(lo, hi, size=(int(n), self.dof))

    def with_limits(self, *, lower: ArrayLike | Mapping[str, float] | None = None,
                    upper: ArrayLike | Mapping[str, float] | None = None,
                    velocity: ArrayLike | Mapping[str, float] | None = None) -> Robot:
        """The same robot with other joint limits, sharing the compiled kinematics.

        TRAC-IK's ``set_joint_limits``, the Robotics Toolbox's ``qlim``: every solver reads a
        robot's limits, so solving on ``robot.with_limits(...)`` narrows them for that solve
        without touching ``robot``. The forward kinematics and Jacobians already compiled
        (and the collision model) are shared, not rebuilt; a solver that bakes the limits
        into its own compiled code (the default ``lm`` loop) builds it once for the new
        limits (cached on disk like any compile).

        Args:
            lower: New lower limits [rad] or [m]: a (dof,) array (``-inf``: unlimited), or
                ``{joint_name: value}`` for some joints; ``None`` keeps the current ones.
            upper: New upper limits, the same way.
            velocity: New velocity limits [rad/s] or [m/s] (> 0, ``inf``: none), the same way.

        Returns:
            A new :class:`Robot` (same name, frames and kinematics).

        Raises:
            ShapeError: An array that is not (dof,).
            InvalidOptionError: A joint name that is not one of :attr:`joint_names`.
            InvalidInputError: NaN, a lower limit above its upper limit, a velocity <= 0.

        Example:
            >>> robot = optik.robots.load("panda")                       # doctest: +SKIP
            >>> narrow = robot.with_limits(upper={"panda_joint1": 0.5})   # doctest: +SKIP
            >>> optik.solve(narrow, T).q[0] <= 0.5                        # doctest: +SKIP
        """
        lo = self._limit_values(lower, self._lower, "lower")
        hi = self._limit_values(upper, self._upper, "upper")
        vel = self._limit_values(velocity, self._vel, "velocity")
        bad = [n for n, a, b in zip(self.joint_names, lo, hi, strict=True) if not a <= b]
        if bad:
            raise InvalidInputError(f"with_limits: the lower limit is above the upper one for "
                                    f"joint(s) {bad}")
        if not np.all(vel > 0):
            raise InvalidInputError("with_limits: velocity limits must be > 0 (inf: none), "
                                    f"got {vel.tolist()}")
        from dataclasses import replace

        ix = self.model.index
        joints = [replace(j, lower=float(lo[ix[j.name]]), upper=float(hi[ix[j.name]]),
                          velocity=float(vel[ix[j.name]])) if j.independent else j
                  for j in self.model.joints]
        m = self.model
        model = KinematicModel(m.name, m.base, joints, tips=m.tips, meta=m.meta)
        new = Robot(model, compile=self._compile, name=self.name)
        new.params = dict(self.params)
        # the kinematics is the same: share the symbols and the compiled functions built so
        # far (a solver's own functions are not shared: they may depend on the limits)
        new._q, new._T, new._axes = self._q, self._frames_sym(), self._axes
        new._functions = {k: f for k, f in self._functions.items() if k[0] in FUNCTION_KINDS}
        new._collision, new._collision_source = self._collision, self._collision_source
        new._named = dict(self._named)
        return new

    def _limit_values(self, value: ArrayLike | Mapping[str, float] | None,
                      current: NDArray[np.float64], name: str) -> NDArray[np.float64]:
        out = current.copy()
        if value is None:
            return out
        if isinstance(value, Mapping):
            for joint, v in value.items():
                if joint not in self.model.index:
                    raise InvalidOptionError(
                        f"with_limits: {name}: unknown joint {joint!r}; joints of "
                        f"{self.name!r}: {self.joint_names}", option=str(joint),
                        valid=self.joint_names)
                out[self.model.index[joint]] = _limit_number(v, f"{name}[{joint!r}]")
            return out
        from ._validate import real_array

        a = real_array(value, name)
        if a.shape != (self.dof,):
            from .exceptions import ShapeError

            raise ShapeError(name, f"({self.dof},)", a.shape)
        if np.isnan(a).any():
            raise InvalidInputError(f"with_limits: {name} contains NaN at "
                                    f"{np.flatnonzero(np.isnan(a)).tolist()}")
        return a.copy()

    # ------------------------------------------------------------------ named configurations
    @property
    def configurations(self) -> dict[str, NDArray[np.float64]]:
        """Named configurations, ``{name: (dof,) q}`` (the Robotics Toolbox's ``qz``, ``qr``).

        Every robot has ``"zero"`` (all joints at 0, possibly outside the limits: the Panda's
        joint 4) and ``"middle"`` (the middle of the limits, 0 where unlimited: the default
        start of the solvers). A built-in robot adds ``"ready"``, a configuration within the
        limits away from singularities (a good start, where a UR's zero is singular). Add your
        own with :meth:`add_configuration`.
        """
        lo, hi = self._lower, self._upper
        middle = np.clip(np.zeros(self.dof), lo, hi)
        both = np.isfinite(lo) & np.isfinite(hi)
        middle[both] = 0.5 * (lo[both] + hi[both])
        out = {"zero": np.zeros(self.dof), "middle": middle}
        out.update((k, v.copy()) for k, v in self._named.items())
        return out

    def q(self, name: str) -> NDArray[np.float64]:
        """The named configuration ``name`` (dof,), a copy (see :attr:`configurations`).

        Raises:
            InvalidOptionError: Unknown name (the message lists the robot's names).
        """
        confs = self.configurations
        if not isinstance(name, str) or name not in confs:
            raise InvalidOptionError(
                f"robot {self.name!r} has no configuration {name!r:.60}; its configurations: "
                f"{sorted(confs)}", option="name", valid=sorted(confs))
        return confs[name]

    def add_configuration(self, name: str, q: ArrayLike) -> None:
        """Name a configuration of this robot: ``robot.q(name)`` then returns it.

        Args:
            name: A name (not ``"zero"`` or ``"middle"``, which follow the limits).
            q: (dof,) joint positions [rad] or [m] (finite; outside the limits is allowed).

        Raises:
            InvalidInputError: ``name`` is not a non-empty string or is a reserved name.
            ShapeError: ``q`` is not (dof,).
            NonFiniteError: ``q`` has NaN or inf.
        """
        if not isinstance(name, str) or not name or name in ("zero", "middle"):
            raise InvalidInputError(f"add_configuration: name must be a non-empty string other "
                                    f"than 'zero' and 'middle', got {name!r:.60}")
        self._named[name] = as_configuration(q, self.dof).copy()

    # ------------------------------------------------------------------ measures
    def manipulability(self, q: ArrayLike, frame: str | None = None, *,
                       rows: Literal["all", "position", "orientation", "planar"] = "all"
                       ) -> float | NDArray[np.float64]:
        """Yoshikawa's manipulability ``sqrt(det(J J^T))`` of ``frame`` at ``q``.

        The product of the singular values of the chosen rows of the world Jacobian: 0 at a
        singularity of those rows (and whenever they outnumber the joints: a 2R arm's six
        rows), larger the further from one. The measure of the Robotics Toolbox's
        ``manipulability(q, axes=...)`` and of :class:`optik.tasks.ManipulabilityTask`
        (without its ``eps``).

        Args:
            q: (dof,) joint positions; an (N, dof) array gives (N,) values.
            frame: The frame (default: the tip).
            rows: ``"all"`` (the six rows), ``"position"`` (rows 0-2, RTB's ``"trans"``),
                ``"orientation"`` (rows 3-5, RTB's ``"rot"``) or ``"planar"`` (rows 0, 1, 5:
                x, y and the rotation about z of a planar arm).

        Returns:
            The measure (a float, or (N,) for a batch) [m^k rad^l, mixed units for ``"all"``].

        Raises:
            InvalidOptionError: ``rows`` is not one of those.
        """
        sel = _MANIPULABILITY_ROWS.get(rows) if isinstance(rows, str) else None
        if sel is None:
            raise InvalidOptionError(
                f"rows must be one of {list(_MANIPULABILITY_ROWS)}, got {rows!r:.60}",
                option="rows", valid=list(_MANIPULABILITY_ROWS))
        J = self.jacobian(q, frame)
        Jr = J[..., list(sel), :]
        if Jr.shape[-2] > Jr.shape[-1]:
            w = np.zeros(Jr.shape[:-2])
        else:
            w = np.prod(np.linalg.svd(Jr, compute_uv=False), axis=-1)
        return float(w) if np.ndim(w) == 0 else w

    def reach(self, frame: str | None = None) -> float:
        """An upper bound of the distance from the base origin to ``frame``'s origin [m].

        The sum, along the chain from the base to ``frame``, of every constant translation
        of the model (link offsets, DH ``a`` and ``d``) and of each prismatic joint's largest
        travel: by the triangle inequality no configuration puts the frame farther away. A
        position farther than this is out of reach, whatever the method (a solver then says
        ``unreachable``; :func:`optik.solvers.reach.beyond_reach`). The bound is exact for a
        stretched planar arm and a little generous for spatial ones (a UR5: 1.19 m for its
        0.95 m of real reach). ``inf`` with an unlimited prismatic joint.

        Args:
            frame: The frame (default: the tip).

        Raises:
            FrameNotFoundError: Unknown frame.
        """
        f = self._frame(frame)
        mimics = self.model.mimic_joints
        total = 0.0
        for j in self.model.chain(f):
            total += float(np.linalg.norm(j.origin[:3, 3]) + np.linalg.norm(j.post[:3, 3]))
            if j.kind != "prismatic":
                continue
            if j.name in mimics:
                master, a, b = mimics[j.name]
                i = self.model.index[master]
                ext = max(abs(a * x + b) for x in (self._lower[i], self._upper[i]))
            else:
                i = self.model.index[j.name]
                ext = max(abs(self._lower[i]), abs(self._upper[i]))
            total += float(ext)
        return total

    # ------------------------------------------------------------------ warm-up
    def warmup(self, frame: str | None = None) -> float:
        """Compile (or load) the kinematics of ``frame`` now and evaluate it once.

        The first call of a compiled function in a process loads its library (or compiles
        it, on a cold cache: 0.5-10 s, reported on the ``optik`` logger), so a first call
        costs milliseconds that later ones do not. Call this before timing anything; for a
        solver's own compiled code (the default ``lm`` loop, a ``DiffIK`` QP) run one solve
        or step, or use :func:`optik.warmup`.

        Args:
            frame: The frame (default: the tip; every end frame of a tree).

        Returns:
            The time it took [s].
        """
        import time

        t0 = time.perf_counter()
        frames = [frame] if frame is not None or self.tip is not None else list(self.tips)
        q = self.configurations["middle"]
        for f in frames:
            for kind in ("fk", "jacobian", "fk_jacobian"):
                fn = self.function(kind, f)
                fn(q)
                fn.batch(q[None, :])
        took = time.perf_counter() - t0
        from ._log import get_logger

        get_logger("robot").debug("warmed up the kinematics of %r in %.3f s", self.name, took)
        return took

    # ------------------------------------------------------------------ symbolic model
    @property
    def q_sym(self) -> ca.SX:
        """The (dof, 1) CasADi symbol every expression of this robot is written in."""
        return self._q

    def _frames_sym(self) -> dict[str, ca.SX]:
        if self._T is None:
            T: dict[str, ca.SX] = {self.model.base: ca.SX.eye(4)}
            for j in self.model.joints:
                Tj = ca.mtimes(T[j.parent], ca.DM(j.origin))
                if j.moving:
                    qi = self._joint_position(j)
                    self._axes[j.name] = (Tj[:3, 3], ca.mtimes(Tj[:3, :3], ca.DM(j.axis)))
                    Tj = ca.mtimes(Tj, _axis_motion(j, qi))
                T[j.child] = ca.mtimes(Tj, ca.DM(j.post)) if not np.allclose(j.post, np.eye(4),
                                                                          atol=0, rtol=0) else Tj
            self._T = T
        return self._T

    def _joint_position(self, j: Joint) -> ca.SX:
        """The symbolic position of a moving joint (a mimic's through its master)."""
        mim = self.model.mimic_joints.get(j.name)
        if mim is None:
            return self._q[self.model.index[j.name]]
        master, a, b = mim
        qm = self._q[self.model.index[master]]
        return qm if (a == 1.0 and b == 0.0) else a * qm + b

    def _frame(self, frame: str | None) -> str:
        if frame is None:
            if self.tip is None:
                raise InvalidInputError(
                    f"robot {self.name!r} has several end frames {list(self.tips)}; "
                    "pass frame=..."
                )
            return self.tip
        return self.model.check_frame(frame)

    def fk_expr(self, frame: str | None = None) -> ca.SX:
        """The (4, 4) symbolic pose of ``frame`` in the base frame, in :attr:`q_sym`."""
        return self._frames_sym()[self._frame(frame)]

    def jacobian_expr(self, frame: str | None = None, reference: Reference = "world") -> ca.SX:
        """The (6, dof) symbolic geometric Jacobian of ``frame``, rows [linear; angular].

        Args:
            frame: Frame name (default: the tip).
            reference: ``"world"``: velocity of the frame origin and angular velocity, both in
                base-frame coordinates (Pinocchio's LOCAL_WORLD_ALIGNED); ``"local"``: the body
                Jacobian, both in the frame's own coordinates (Pinocchio's LOCAL).
        """
        f = self._frame(frame)
        T = self._frames_sym()[f]
        p = T[:3, 3]
        J = ca.SX.zeros(6, self.dof)
        mimics = self.model.mimic_joints
        filled: set[int] = set()
        for j in self.model.chain(f):
            if not j.moving:
                continue
            pj, zj = self._axes[j.name]
            lin = ca.cross(zj, p - pj) if j.revolute else zj
            ang = zj if j.revolute else ca.SX.zeros(3, 1)
            if j.name in mimics:  # d q_j / d q_master = multiplier
                master, a, _ = mimics[j.name]
                i = self.model.index[master]
                if a != 1.0:
                    lin, ang = a * lin, a * ang
            else:
                i = self.model.index[j.name]
            if i in filled:  # a master and its mimic(s) on one chain: the motions add
                J[:3, i] = J[:3, i] + lin
                J[3:, i] = J[3:, i] + ang
            else:
                J[:3, i] = lin
                J[3:, i] = ang
                filled.add(i)
        if isinstance(reference, str) and reference == "world":
            return J
        if isinstance(reference, str) and reference == "local":
            Rt = T[:3, :3].T
            return ca.vertcat(ca.mtimes(Rt, J[:3, :]), ca.mtimes(Rt, J[3:, :]))
        raise InvalidOptionError(
            f"reference must be 'world' or 'local', got {reference!r}",
            option="reference", valid=("world", "local"),
        )

    def function(self, kind: str = "fk", frame: str | None = None) -> CompiledFunction:
        """The cached compiled function of one kind for one frame.

        Args:
            kind: One of :data:`FUNCTION_KINDS`: ``"fk"`` (q -> T), ``"jacobian"`` (q -> J in
                the world reference), ``"jacobian_local"`` (q -> body J), ``"fk_jacobian"``
                (q -> T, J: everything one solver step needs, in one call),
                ``"fk_jacobian_local"`` (q -> T, body J).
            frame: Frame name (default: the tip).

        Returns:
            A :class:`~optik.build.CompiledFunction`; its ``.function`` attribute is the
            ``casadi.Function`` (named input ``q``), usable on SX or MX symbols.
        """
        if frame is not None and not isinstance(frame, str):
            self.model.check_frame(frame)  # raises, listing the valid frames
        if not isinstance(kind, str) or kind not in FUNCTION_KINDS:
            raise InvalidOptionError(
                f"unknown function kind {kind!r}; valid kinds: {sorted(FUNCTION_KINDS)}",
                option="kind", valid=FUNCTION_KINDS,
            )
        cf = self._functions.get((kind, frame))  # fast path: frame=None or a known name
        if cf is not None:
            return cf
        f = self._frame(frame)
        key = (kind, f)
        cf = self._functions.get(key)
        if cf is not None:
            self._functions[(kind, frame)] = cf
            return cf
        if kind == "fk":
            outs = [self.fk_expr(f)]
        elif kind == "jacobian":
            outs = [self.jacobian_expr(f, "world")]
        elif kind == "jacobian_local":
            outs = [self.jacobian_expr(f, "local")]
        elif kind == "fk_jacobian":
            outs = [self.fk_expr(f), self.jacobian_expr(f, "world")]
        elif kind == "fk_jacobian_local":
            outs = [self.fk_expr(f), self.jacobian_expr(f, "local")]
        else:
            raise InvalidOptionError(
                f"unknown function kind {kind!r}; valid kinds: {sorted(FUNCTION_KINDS)}",
                option="kind", valid=FUNCTION_KINDS,
            )
        fn = named_function(f"optik_{self.name}_{kind}_{f}", [self._q],
                            [ca.densify(o) for o in outs], ["q"], list(FUNCTION_KINDS[kind]),
                            {"cse": True})
        cf = self._functions[key] = self._functions[(kind, frame)] = CompiledFunction(
            fn, compile=self._compile, matrix_outputs=("J", "J_local"))
        return cf

    def cached_function(
        self, key: tuple, build: Callable[[], ca.Function], *,
        matrix_outputs: Sequence[str] = ("J",),
    ) -> CompiledFunction:
        """A compiled function built once per robot and ``key`` (solvers' own functions).

        Args:
            key: Hashable key (e.g. ``("task", frame, kind, error, rows)``).
            build: Called once, on the first request, to make the ``casadi.Function``; it
                should be written in :attr:`q_sym` and the expressions of this robot.
            matrix_outputs: Outputs kept as matrices even with one column (see
                :class:`~optik.build.CompiledFunction`).
        """
        cf = self._functions.get(key)
        if cf is None:
            cf = self._functions[key] = CompiledFunction(build(), compile=self._compile,
                                                         matrix_outputs=matrix_outputs)
        return cf

    def cached(self, key: tuple, build: Callable[[], T_obj]) -> T_obj:
        """An object built once per robot and ``key``: the one cache of every solver.

        Compiled solvers, NLP programs, per-step QPs and closed forms are kept here, on the
        robot, so they live as long as it does and no longer (a module-level cache keyed by
        the robot would keep it alive through the objects that refer to it). Thread-safe: a
        key is built once even when threads ask for it at the same time; different keys
        build in parallel.

        Args:
            key: Hashable, its first entry the owner's name (e.g. ``("nlp", structure...)``).
            build: Called once, on the first request.
        """
        hit = self._objects.get(key, _MISSING)
        if hit is not _MISSING:
            return cast("T_obj", hit)
        with self._objects_lock:
            lock = self._object_locks.setdefault(key, threading.Lock())
        with lock:
            hit = self._objects.get(key, _MISSING)
            if hit is _MISSING:
                hit = self._objects[key] = build()
            return cast("T_obj", hit)

    def peek_cached(self, key: tuple) -> Any | None:
        """The object :meth:`cached` holds under ``key``, or ``None``: never builds, no lock.

        For a caller that must not build (e.g. a method that only uses a solver compiled
        before when this process has no C compiler).
        """
        hit = self._objects.get(key, None)
        return hit

    def cached_objects(self, owner: str) -> list[Any]:
        """The objects :meth:`cached` holds for keys whose first entry is ``owner``."""
        with self._objects_lock:
            return [v for k, v in list(self._objects.items()) if k and k[0] == owner]

    # ------------------------------------------------------------------ numeric API
    def fk(self, q: ArrayLike, frame: str | None = None) -> NDArray[np.float64]:
        """Pose of ``frame`` in the base frame.

        Args:
            q: (dof,) joint positions [rad] or [m]; an (N, dof) array is evaluated as a batch
                (see :meth:`fk_batch`).
            frame: Frame name (default: the tip).

        Returns:
            (4, 4) homogeneous transform ((N, 4, 4) for a batch).

        Raises:
            ShapeError: ``q`` is neither (dof,) nor (N, dof).
            NonFiniteError: ``q`` contains NaN or inf.
            FrameNotFoundError: Unknown frame (the message lists the valid ones).
        """
        if frame is None:
            r = self._fk_tip(q)  # the validated fast call (see _single)
            if r is not None:
                return r  # type: ignore[no-any-return]
        elif type(frame) is str:
            r = self._fk_at.get(frame, _unbound)(q)
            if r is not None:
                return r  # type: ignore[no-any-return]
        if _batched(q):
            return self.fk_batch(q, frame)
        qa = as_configuration(q, self.dof)
        return self._single("fk", frame, None, "fk", qa)[0]

    def jacobian(
        self, q: ArrayLike, frame: str | None = None, reference: Reference = "world"
    ) -> NDArray[np.float64]:
        """Geometric Jacobian of ``frame``: (6, dof), rows [linear; angular].

        Args:
            q: (dof,) joint positions; an (N, dof) array gives (N, 6, dof).
            frame: Frame name (default: the tip).
            reference: ``"world"`` (base-frame coordinates, velocity of the frame origin) or
                ``"local"`` (body Jacobian, the frame's own coordinates).
        """
        r = (self._jacobian_tip(q) if frame is None and type(reference) is str
             and reference == "world"
             else self._named_fast(self._jacobian_at, "jacobian", frame, reference, q))
        if r is not None:  # the validated fast call (see _single)
            return r  # type: ignore[no-any-return]
        if _batched(q):
            return self.jacobian_batch(q, frame, reference)
        qa = as_configuration(q, self.dof)
        return self._single("jacobian", frame, reference, self._jac_kind(reference), qa)[0]

    def fk_jacobian(
        self, q: ArrayLike, frame: str | None = None, reference: Reference = "world"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pose (4, 4) and Jacobian (6, dof) of ``frame`` in one compiled call.

        An (N, dof) ``q`` gives (N, 4, 4) and (N, 6, dof), as :meth:`fk_jacobian_batch`.
        """
        r = (self._fk_jacobian_tip(q) if frame is None and type(reference) is str
             and reference == "world"
             else self._named_fast(self._fk_jacobian_at, "fk_jacobian", frame, reference, q))
        if r is not None:  # the validated fast call (see _single)
            return r  # type: ignore[no-any-return]
        if _batched(q):
            return self.fk_jacobian_batch(q, frame, reference)
        qa = as_configuration(q, self.dof)
        kind = "fk_jacobian" if self._jac_kind(reference) == "jacobian" else "fk_jacobian_local"
        return self._single("fk_jacobian", frame, reference, kind,  # type: ignore[return-value]
                            qa)

    def _named_fast(self, at: dict[str, Callable[[Any], Any]], entry: str, frame: Any,
                    reference: Any, q: Any) -> Any:
        """The validated fast call of ``entry`` for a named frame or the local reference.

        ``at``: the entry's calls by frame name (world reference). ``None`` when not bound yet.
        """
        if type(frame) in _NAMES and type(reference) is str:
            if reference == "world" and frame is not None:
                return at.get(frame, _unbound)(q)  # one probe by name, no tuple
            return self._fast.get((entry, frame, reference), _unbound)(q)
        return None

    def _single(self, entry: str, frame: str | None, reference: str | None, kind: str,
                qa: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """One evaluation of a checked ``qa``; remembers the function's validated fast call.

        The next call of the entry point with the same ``frame`` and ``reference`` goes
        through :attr:`~optik.build.CompiledFunction.checked` (one C call that checks ``q``
        and evaluates) and comes here only for what that refuses.
        """
        cf = self.function(kind, frame)
        out = cf(qa)
        if cf.checked is not None and (frame is None or type(frame) is str):
            self._fast[(entry, frame, reference)] = cf.checked
            if reference in (None, "world"):
                if frame is None:
                    setattr(self, f"_{entry}_tip", cf.checked)
                else:
                    getattr(self, f"_{entry}_at")[frame] = cf.checked
        return out

    def _batch_fast(self, entry: str, frame: Any, q: Any) -> Any:
        """The validated batch call of ``entry`` (world reference), or None.

        ``None``: not bound yet, or input it refuses (the checked path then answers).
        """
        if frame is None:
            return getattr(self, f"_{entry}_tip")(q)
        if type(frame) is str:
            return getattr(self, f"_{entry}_at").get(frame, _unbound)(q)
        return None

    def _bind_batch(self, entry: str, frame: Any, cf: CompiledFunction) -> None:
        """Remember ``cf``'s validated batch call for ``entry`` and ``frame`` (world)."""
        if cf.checked_batch is None:
            return
        if frame is None:
            setattr(self, f"_{entry}_tip", cf.checked_batch)
        elif type(frame) is str:
            getattr(self, f"_{entry}_at")[frame] = cf.checked_batch

    def fk_batch(self, q: ArrayLike, frame: str | None = None) -> NDArray[np.float64]:
        """Poses for (N, dof) configurations: returns (N, 4, 4).

        A float64 (N, dof) array with N >= 1 takes one validated C call (shape, dtype and
        finiteness checked in C: the loop and the result built there), for the default frame
        and, once used, for a named one; anything else the checked Python path (the same
        values).
        """
        r = self._fk_batch_tip(q) if frame is None else self._batch_fast("fk_batch", frame, q)
        if r is not None:
            return r  # type: ignore[no-any-return]
        qa = as_configurations(q, self.dof)
        cf = self.function("fk", frame)
        out = cf.batch(qa)[0]
        self._bind_batch("fk_batch", frame, cf)
        return out

    def jacobian_batch(
        self, q: ArrayLike, frame: str | None = None, reference: Reference = "world"
    ) -> NDArray[np.float64]:
        """Jacobians for (N, dof) configurations: returns (N, 6, dof).

        In the world reference, a float64 (N, dof) array with N >= 1 takes one validated C
        call, as :meth:`fk_batch` does.
        """
        kind = self._jac_kind(reference)
        return self._batch_entry("jacobian_batch", kind, frame, q)[0]  # type: ignore[no-any-return]

    def fk_jacobian_batch(
        self, q: ArrayLike, frame: str | None = None, reference: Reference = "world"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Poses (N, 4, 4) and Jacobians (N, 6, dof) for (N, dof) configurations.

        In the world reference, a float64 (N, dof) array with N >= 1 takes one validated C
        call, as :meth:`fk_batch` does.
        """
        kind = "fk_jacobian" if self._jac_kind(reference) == "jacobian" else "fk_jacobian_local"
        return self._batch_entry("fk_jacobian_batch", kind, frame, q)  # type: ignore[return-value]

    def _batch_entry(self, entry: str, kind: str, frame: str | None, q: ArrayLike
                     ) -> tuple[NDArray[np.float64], ...]:
        """The outputs of the batch ``entry`` (function ``kind``): thin in the world reference."""
        world = kind in ("jacobian", "fk_jacobian")
        r = self._batch_fast(entry, frame, q) if world else None
        if r is not None:
            return r if type(r) is tuple else (r,)
        qa = as_configurations(q, self.dof)
        cf = self.function(kind, frame)
        out = cf.batch(qa)
        if world:
            self._bind_batch(entry, frame, cf)
        return out

    @staticmethod
    def _jac_kind(reference: str) -> str:
        if isinstance(reference, str) and reference == "world":
            return "jacobian"
        if isinstance(reference, str) and reference == "local":
            return "jacobian_local"
        raise InvalidOptionError(
            f"reference must be 'world' or 'local', got {reference!r}",
            option="reference", valid=("world", "local"),
        )
