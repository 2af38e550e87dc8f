"""A 3-D view of a robot in the browser, on viser, served on localhost only.

``optik.view`` (:data:`view`, the class :class:`Viewer`) starts a viser server on ``127.0.0.1``
that a browser opens at :attr:`Viewer.url`. It draws the robot (its URDF's visual meshes, else
its collision shapes, else its link frames), moved by optik's own forward kinematics; the
target frame(s); joint sliders; the solutions of a solve (switchable); the iterates of a
classical method as a playback; a tracking run as an animation along its reference path; the
hard constraints of a nonlinear program; a scene and its closest pairs (exact distances, coal);
and a transform gizmo on the target that re-solves as it is dragged.

The server stops when :meth:`Viewer.close` is called, when the ``with`` block ends, or when
the process exits.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._extras import need
from .._validate import as_configuration
from ..collision import Scene
from ..exceptions import InvalidInputError, NonFiniteError, OptikError
from ..geometry import Mesh, Shape
from ..spatial import make_transform, quat_from_matrix
from ._meshes import DEFAULT_COLOR, GEOMETRIES, cone_mesh, robot_parts, shape_mesh, visual_glb

if TYPE_CHECKING:
    from ..constraints import Constraint
    from ..robot import Robot
    from ..solvers.differential.tracking import TrackResult
    from ..solvers.result import IKResult

__all__ = ["GEOMETRIES", "HOST", "Viewer", "view"]

FloatArray = NDArray[np.float64]

#: The only address the viewer listens on: the machine itself.
HOST = "127.0.0.1"

_GREEN = (40, 180, 70)
_RED = (220, 40, 40)
_TARGET = (250, 200, 0)
_BLUE = (60, 120, 230)
_GREY = (150, 150, 160)


def _wxyz(T: FloatArray) -> FloatArray:
    return quat_from_matrix(T[:3, :3])


def _kind(x: Any) -> str:
    """``"pose"``, ``"position"`` or ``"planar"``: what a target asks for."""
    return {16: "pose", 3: "position", 2: "planar"}.get(int(np.size(x)), "pose")


def _as_target(x: Any, i: int) -> FloatArray:
    """A target as a (4, 4) pose: a position (3,) or planar (2,) one gets the identity."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"target[{i}] must be numbers (a pose or a position), got "
                                f"{x!r:.60}") from None
    if not np.isfinite(a).all():
        raise NonFiniteError(f"target[{i}]", np.flatnonzero(~np.isfinite(a)).tolist())
    if a.shape == (4, 4):
        return a.copy()
    if a.shape in ((3,), (2,)):
        return make_transform(np.eye(3), np.pad(a, (0, 3 - a.size)))
    raise InvalidInputError(f"target[{i}] must be a (4, 4) pose, a (3,) position or a (2,) "
                            f"planar position, got shape {a.shape}")


class Viewer:
    """A running viewer of a robot in the browser (viser, on ``http://127.0.0.1:PORT/``).

    ``optik.view(robot, ...)`` is the same call. It returns at once with the server running;
    the server stops on :meth:`close`, at the end of a ``with`` block, or when the process
    exits (:meth:`wait` serves until Ctrl-C).

    Args:
        robot: The robot.
        q: (dof,) configuration drawn first [rad] or [m] (default: the first result's, the
            tracking run's start, else the robot's ``"ready"`` or middle configuration).
        target: A target, or several: (4, 4) poses, (3,) positions or (2,) planar positions
            in the base frame [m], drawn as frames; the first gets a transform gizmo that
            re-solves on each move (``method``, ``options``), starting from the drawn ``q``.
        results: One :class:`~optik.IKResult` or several (``solve_all``'s list): switchable
            in the panel; a result with a history (``history=True``) plays its iterates,
            its tip path drawn.
        track: A :class:`~optik.TrackResult` (``DiffIK.track``, ``optik.clik.track``):
            played as an animation, with the reference path and the path followed.
        constraints: :mod:`optik.constraints` objects, drawn: boxes, balls, keep-out
            spheres, half-spaces, axis cones (at the frame), gaze rays.
        scene: Obstacles (an :class:`optik.Scene` or shapes); with collision geometry the
            three closest pairs are drawn and updated (exact distances,
            :meth:`optik.Robot.distances`).
        geometry: ``"auto"`` (default: the URDF's visual meshes, else the collision shapes,
            else the link frames), ``"visual"``, ``"collision"`` or ``"frames"``.
        method: The method the gizmo re-solves with (default ``"auto"``).
        options: That method's options.
        frame: The target frame (default: the tip).
        gizmo: Put a transform gizmo on the first target.
        port: The port on 127.0.0.1 (default 8080; the next free one when taken; 0: any
            free port).
        title: A title for the panel.
        simple_lighting: Plain lights, no environment map and no shadows: far quicker to
            draw on a software renderer (a headless browser, a machine without a GPU).

    Raises:
        MissingExtraError: viser is not installed (``pip install "optik-ik[view]"``).
        GeometryError: A ``geometry`` the robot does not have, or an unknown one (lists
            the valid ones).
        InvalidInputError: A bad ``q``, ``target`` or ``port``.

    Attributes:
        robot: The robot.
        geometry: What is drawn of it: ``"visual"``, ``"collision"`` or ``"frames"``.
        results: The solutions shown (switchable in the panel).
        track: The tracking run shown, or ``None``.
        last_result: The result of the latest re-solve from the gizmo (``None`` before one).
        margin: A closest pair nearer than this [m] is drawn red (default 0: in contact).
        records: A problem view's records (:func:`~optik.viewer.view_problem`: one per
            solver and run); empty otherwise.
    """

    def __init__(self, robot: Robot, q: ArrayLike | None = None, *,
                 target: ArrayLike | Sequence[ArrayLike] | None = None,
                 results: IKResult | Sequence[IKResult] | None = None,
                 track: TrackResult | None = None,
                 constraints: Sequence[Constraint] = (),
                 scene: Scene | Iterable[Shape] | None = None,
                 geometry: str = "auto", method: str = "auto",
                 options: dict[str, Any] | None = None, frame: str | None = None,
                 gizmo: bool = True, port: int = 8080, title: str | None = None,
                 simple_lighting: bool = False) -> None:
        from ..robot import Robot

        if not isinstance(robot, Robot):
            raise InvalidInputError(f"robot must be an optik.Robot, got {type(robot).__name__}")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise InvalidInputError(f"port must be an integer in [0, 65535] (0: a free "
                                    f"port), got {port!r:.40}")
        self.robot = robot
        self.frame = robot._frame(frame) if frame is not None or robot.tip else None
        self.geometry, self._parts = robot_parts(robot, geometry)
        self.results: list[IKResult] = [] if results is None else (
            [results] if not isinstance(results, Sequence) else list(results))
        self.track = track
        self.constraints = list(constraints)
        _check_types(self.results, track, self.constraints)
        self.scene = None if scene is None else (scene if isinstance(scene, Scene)
                                                  else Scene(scene))
        self.method, self.options = method, dict(options or {})
        self.last_result: IKResult | None = None
        self.margin = 0.0
        self.records: list[Any] = []
        self._targets, self._target_kinds = self._target_list(target)
        self._target_colors = [_TARGET] * len(self._targets)
        self._active = 0  # the target the gizmo moves
        if q is None:
            q = self.results[0].q if self.results else (
                track.q[0] if track is not None else self._start())
        self._q = as_configuration(q, robot.dof)
        self._reach = float(min(robot.reach(self.frame), 3.0)) if robot.tip or self.frame \
            else 1.0
        if not math.isfinite(self._reach) or self._reach <= 0:
            self._reach = 1.0
        self._lock = threading.RLock()
        self._syncing = False
        self._closed = False
        self._stop = threading.Event()
        self._wake = threading.Event()  # set when a playback starts (and on close)
        self._playing: Callable[[], bool] | None = None
        self._solving = threading.Lock()
        self._gizmo_on = bool(gizmo)
        self._simple_lighting = bool(simple_lighting)

        viser = need("viser", "view", "the viewer (optik.view)")
        self._server = viser.ViserServer(host=HOST, port=port, verbose=False)
        try:
            self._build(title or f"optik: {robot.name}")
        except BaseException:
            self._server.stop()
            raise
        self._player = threading.Thread(target=self._play_loop, name="optik-viewer-player",
                                        daemon=True)
        self._player.start()

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        """The port the server listens on (on :data:`HOST`)."""
        return int(self._server.get_port())

    @property
    def url(self) -> str:
        """The address to open in a browser: ``http://127.0.0.1:PORT/``."""
        return f"http://{HOST}:{self.port}/"

    @property
    def closed(self) -> bool:
        """Whether the server has been stopped."""
        return self._closed

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake.set()
        self._server.stop()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else self.url
        return f"Viewer({self.robot.name!r}, geometry={self.geometry!r}, {state})"

    def wait(self, seconds: float | None = None) -> None:
        """Serve until Ctrl-C (or for ``seconds``), then close."""
        t_end = None if seconds is None else time.monotonic() + float(seconds)
        try:
            while not self._closed and (t_end is None or time.monotonic() < t_end):
                time.sleep(0.05 if t_end is None else min(0.05, max(t_end - time.monotonic(),
                                                                     0.0)))
        finally:
            self.close()

    @property
    def clients(self) -> int:
        """How many browsers are connected."""
        return len(self._server.get_clients())

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> FloatArray:
        """(dof,) the configuration drawn [rad] or [m]."""
        return self._q.copy()

    def set_q(self, q: ArrayLike) -> None:
        """Draw the robot at ``q`` (dof,): its links, the sliders, the closest pairs."""
        qa = as_configuration(q, self.robot.dof)
        with self._lock:
            self._q = qa
            self._draw_q()
            self._sync_sliders()

    def set_targets(self, targets: ArrayLike | Sequence[ArrayLike],
                    colors: Sequence[tuple[int, int, int]] | None = None) -> None:
        """Replace the target frames (poses (4, 4), positions (3,) or planar (2,))."""
        with self._lock:
            self._targets, self._target_kinds = self._target_list(targets)
            self._active = min(self._active, max(len(self._targets) - 1, 0))
            self._target_colors = list(colors) if colors is not None else \
                [_TARGET] * len(self._targets)
            self._draw_targets()

    @property
    def targets(self) -> list[FloatArray]:
        """The target poses (4, 4) drawn (a position target: identity rotation)."""
        return [T.copy() for T in self._targets]

    def _start(self) -> FloatArray:
        if "ready" in self.robot.configurations:
            return self.robot.q("ready")
        lo, hi = self.robot.sampling_bounds()
        return self.robot.clamp(0.5 * (lo + hi))

    @staticmethod
    def _target_list(target: Any) -> tuple[list[FloatArray], list[str]]:
        """The targets as poses, and what each asks for (pose, position, planar)."""
        if target is None:
            return [], []
        a = np.asarray(target, dtype=float) if not isinstance(target, list | tuple) or \
            all(np.ndim(t) == 0 for t in target) else None
        if a is not None and a.shape in ((4, 4), (3,), (2,)):
            return [_as_target(a, 0)], [_kind(a)]
        items = list(a) if a is not None else list(target)
        return [_as_target(t, i) for i, t in enumerate(items)], [_kind(t) for t in items]

    # ------------------------------------------------------------------ building
    def _build(self, title: str) -> None:
        s = self._server
        s.gui.configure_theme(show_share_button=False, control_width="medium")
        if self._simple_lighting:  # no image-based lighting, no shadows: cheap to draw
            s.scene.configure_environment_map(None)
            s.scene.configure_default_lights(True, cast_shadow=False)
        r = self._reach
        # from the front right, a little above; the robot left of the centre, clear of the
        # panel (which floats on the right)
        look = np.array([0.0, 0.0, 0.35 * r]) + 0.3 * r * np.array([0.7071, 0.7071, 0.0])
        s.initial_camera.fov = math.radians(45.0)
        s.initial_camera.look_at = tuple(look)
        s.initial_camera.position = tuple(look + 2.3 * r * np.array([0.64, -0.64, 0.42]))
        s.scene.add_grid("/grid", width=3 * r, height=3 * r, cell_size=0.1 if r > 0.5 else
                         0.02, section_size=1.0 if r > 0.5 else 0.1)
        self._status = s.gui.add_markdown(f"**{title}**  \n" + self._describe())
        self._build_robot()
        self._build_scene()
        self._build_constraints()
        self._draw_targets()
        self._build_results()
        self._build_track()
        self._build_sliders()
        if self._targets and self._gizmo_on:
            self._build_gizmo()
        self._draw_q()

    def _describe(self) -> str:
        return (f"{self.robot.dof} joints, geometry: {self.geometry}"
                + (f", {len(self.results)} solution(s)" if self.results else "")
                + (f", tracking run of {self.track.steps} steps" if self.track else ""))

    def _frames_used(self) -> list[str]:
        used = dict.fromkeys(p.frame for p in self._parts)
        return list(dict.fromkeys([*used, *self.robot.frames]))

    def _build_robot(self) -> None:
        s = self._server
        self._frame_nodes: dict[str, Any] = {}
        axes = 0.08 * self._reach
        show_axes = self.geometry == "frames"
        for f in self._frames_used():
            self._frame_nodes[f] = s.scene.add_frame(
                f"/robot/{f}", show_axes=show_axes, axes_length=axes,
                axes_radius=axes / 25, origin_radius=axes / 12 if show_axes else 0.0)
        for i, p in enumerate(self._parts):
            name = f"/robot/{p.frame}/part{i}"
            pos, wxyz = p.offset[:3, 3], _wxyz(p.offset)
            glb = visual_glb(p.shape) if self.geometry == "visual" and \
                isinstance(p.shape, Mesh) and p.color is None else None
            if glb is not None:
                s.scene.add_glb(name, glb, position=pos, wxyz=wxyz)
                continue
            v, fc = shape_mesh(p.shape, extent=self._reach)
            rgb = DEFAULT_COLOR if p.color is None else tuple(int(255 * c) for c in
                                                              p.color[:3])
            opacity = None if p.color is None or p.color[3] >= 1 else p.color[3]
            s.scene.add_mesh_simple(name, v, fc, color=rgb, opacity=opacity, position=pos,
                                    wxyz=wxyz)
        self._links: list[tuple[str, str]] = [
            (j.parent, j.child) for j in self.robot.model.joints
            if j.parent in self._frame_nodes and j.child in self._frame_nodes]
        self._sticks = None
        if self.geometry == "frames":
            self._sticks = s.scene.add_line_segments(
                "/robot_links", np.zeros((max(len(self._links), 1), 2, 3)), _BLUE,
                thickness=0.012 * self._reach)
        self._show_frames = s.gui.add_checkbox("link frames", show_axes)

        @self._show_frames.on_update
        def _(_: Any) -> None:
            for node in self._frame_nodes.values():
                node.show_axes = bool(self._show_frames.value)

    def _build_scene(self) -> None:
        self._pairs = None
        self._distance_text = None
        if self.scene is None:
            return
        s = self._server
        for k, obj in enumerate(self.scene):
            v, fc = shape_mesh(obj, extent=self._reach)
            T = obj.pose if obj.kind != "plane" else np.eye(4)
            s.scene.add_mesh_simple(f"/scene/{obj.name or k}", v, fc, color=_GREY,
                                    opacity=0.6 if obj.kind == "plane" else None,
                                    position=T[:3, 3], wxyz=_wxyz(T))
        if not self.robot.collision.empty:
            self._pairs = s.scene.add_line_segments("/closest", np.zeros((3, 2, 3)), _RED,
                                                    thickness=0.006 * self._reach)
            self._distance_text = s.gui.add_markdown("closest pairs: -")

    def _build_constraints(self) -> None:
        from .. import constraints as oc

        s = self._server
        self._moving: list[tuple[Any, Callable[[FloatArray], None]]] = []
        r = self._reach
        notes = []
        for k, c in enumerate(self.constraints):
            name = f"/constraints/{k}_{type(c).__name__}"
            if isinstance(c, oc.PositionBox):
                lo = np.clip(np.broadcast_to(c.lower, 3), -2 * r, 2 * r)
                hi = np.clip(np.broadcast_to(c.upper, 3), -2 * r, 2 * r)
                size = np.maximum(hi - lo, 0.002)
                s.scene.add_box(name, color=_BLUE, dimensions=tuple(size),
                                position=tuple(0.5 * (lo + hi)), opacity=0.25)
            elif isinstance(c, oc.PositionBall):
                s.scene.add_icosphere(name, radius=c.radius, color=_BLUE,
                                      position=tuple(c.center), opacity=0.25)
            elif isinstance(c, oc.KeepOut):
                for i, (cc, rr) in enumerate(zip(c._centers, c._radii, strict=True)):
                    s.scene.add_icosphere(f"{name}/{i}", radius=float(rr), color=_RED,
                                          position=tuple(cc), opacity=0.3)
            elif isinstance(c, oc.HalfSpace):
                v, fc = shape_mesh(_plane(c.normal, c.offset), extent=r)
                s.scene.add_mesh_simple(name, v, fc, color=_RED, opacity=0.2, side="double")
            elif isinstance(c, oc.AxisCone):
                v, fc = cone_mesh(c.max_angle, 0.25 * r, c.direction)
                node = s.scene.add_mesh_simple(name, v, fc, color=_BLUE, opacity=0.3,
                                               side="double")
                self._moving.append((node, self._at_frame(node, c.frame)))
            elif isinstance(c, oc.Gaze):
                s.scene.add_icosphere(f"{name}/point", radius=0.015 * r, color=_BLUE,
                                      position=tuple(c.point))
                line = s.scene.add_line_segments(f"{name}/ray", np.zeros((1, 2, 3)), _BLUE,
                                                 thickness=0.004 * r)
                self._moving.append((line, self._gaze_ray(line, c)))
            elif isinstance(c, oc.PoseEquality):
                self._targets.append(np.asarray(c.T, dtype=float))
                self._target_kinds.append("pose")
                self._target_colors.append(_TARGET)
            else:
                notes.append(type(c).__name__)
        if self.constraints:
            text = f"constraints: {len(self.constraints)}" + (
                f" (not drawn: {', '.join(notes)})" if notes else "")
            s.gui.add_markdown(text)

    def _at_frame(self, node: Any, frame: str | None) -> Callable[[FloatArray], None]:
        def move(q: FloatArray) -> None:
            node.position = self.robot.fk(q, frame)[:3, 3]

        return move

    def _gaze_ray(self, node: Any, c: Any) -> Callable[[FloatArray], None]:
        def move(q: FloatArray) -> None:
            p = self.robot.fk(q, c.frame)[:3, 3]
            node.points = np.array([[p, c.point]])

        return move

    def _draw_targets(self) -> None:
        s = self._server
        for node in getattr(self, "_target_nodes", []):
            node.remove()
        self._target_nodes = []
        a = 0.12 * self._reach
        for i, (T, color) in enumerate(zip(self._targets, self._target_colors, strict=True)):
            node = s.scene.add_frame(f"/targets/{i}", axes_length=a, axes_radius=a / 20,
                                     origin_radius=a / 6, origin_color=color,
                                     position=T[:3, 3], wxyz=_wxyz(T))
            self._target_nodes.append(node)

    def _build_results(self) -> None:
        s = self._server
        self._iterates = None
        self._history_q: FloatArray | None = None
        if not self.results:
            return
        labels = [self._result_label(i, r) for i, r in enumerate(self.results)]
        self._solution = s.gui.add_dropdown("solution", labels, initial_value=labels[0])
        self._tip_path = s.scene.add_line_segments("/iterates/path", np.zeros((1, 2, 3)),
                                                   _TARGET, thickness=0.004 * self._reach,
                                                   visible=False)

        @self._solution.on_update
        def _(_: Any) -> None:
            self._choose_result(labels.index(self._solution.value))

        self._choose_result(0, draw=False)

    @staticmethod
    def _result_label(i: int, r: IKResult) -> str:
        lab = f" {r.label}" if r.label else ""
        return f"{i + 1}{lab}: {r.status} ({r.method}, {r.iterations} it)"

    def _choose_result(self, i: int, *, draw: bool = True) -> None:
        res = self.results[i]
        hq = res.history.q if len(res.history) > 1 else None
        self._history_q = hq
        self._set_playback("iterate", hq)
        if hq is not None and (self.frame is not None or self.robot.tip):
            P = self.robot.fk_batch(hq, self.frame)[:, :3, 3]
            self._tip_path.points = np.stack([P[:-1], P[1:]], axis=1)
            self._tip_path.visible = True
        else:
            self._tip_path.visible = False
        if draw:
            self.set_q(res.q)

    def _build_track(self) -> None:
        tr = self.track
        if tr is None:
            return
        s = self._server
        t = 0.004 * self._reach
        for name, P, color in (("reference", tr.target, _TARGET), ("path", tr.position, _BLUE)):
            ok = np.isfinite(P).all(axis=1)
            if ok.sum() >= 2:
                Q = P[ok]
                s.scene.add_line_segments(f"/track/{name}", np.stack([Q[:-1], Q[1:]], axis=1),
                                          color, thickness=t)
        self._set_playback("step", tr.q, first=True)

    def _set_playback(self, what: str, qs: FloatArray | None, *, first: bool = False) -> None:
        """A slider over a sequence of configurations and a play button.

        The slider starts at the sequence's end (at its start with ``first``).
        """
        s = self._server
        if not hasattr(self, "_play_folder"):
            self._play_folder = s.gui.add_folder("playback")
            with self._play_folder:
                self._play_slider = s.gui.add_slider("iterate", 0, 1, 1, 0)
                self._play_button = s.gui.add_button("play")
            self._play_seq: FloatArray | None = None

            @self._play_slider.on_update
            def _(_: Any) -> None:
                seq = self._play_seq
                if seq is not None and not self._syncing:
                    k = int(min(max(self._play_slider.value, 0), len(seq) - 1))
                    self.set_q(seq[k])

            @self._play_button.on_click
            def _(_: Any) -> None:
                self.play()

        self._play_seq = qs
        self._play_folder.visible = qs is not None
        if qs is not None:
            with self._quiet():
                self._play_slider.max = len(qs) - 1
                self._play_slider.value = 0 if first else len(qs) - 1
            self._play_slider.label = what

    def play(self, fps: float = 30.0) -> None:
        """Play the iterates (or the tracking run) shown, from the first to the last."""
        seq = getattr(self, "_play_seq", None)
        if seq is None:
            return
        n = len(seq)
        step = max(1, n // 300)  # at most ~10 s
        state = {"k": 0, "next": time.monotonic()}

        def tick() -> bool:
            if time.monotonic() < state["next"]:
                return True
            k = min(state["k"], n - 1)
            self._play_slider.value = k  # on_update draws it
            state["k"] = k + step
            state["next"] = time.monotonic() + 1.0 / fps
            return k < n - 1

        self._playing = tick
        self._wake.set()

    def _play_loop(self) -> None:
        """Run the playback's ticks (idle, it sleeps until a playback starts)."""
        while not self._stop.is_set():
            tick = self._playing
            if tick is None:
                self._wake.wait()
                self._wake.clear()
                continue
            try:
                if not tick():
                    self._playing = None
            except Exception:  # a closed server mid-play: stop playing
                self._playing = None
            self._stop.wait(0.005)

    def _build_sliders(self) -> None:
        s = self._server
        lo, hi = self.robot.sampling_bounds()
        self._sliders = []
        with s.gui.add_folder("joints"):
            for i, name in enumerate(self.robot.joint_names):
                qi = float(np.clip(self._q[i], lo[i], hi[i]))
                sl = s.gui.add_slider(name, float(lo[i]), float(hi[i]),
                                      float((hi[i] - lo[i]) / 1000), qi)
                self._sliders.append(sl)

                @sl.on_update
                def _(_: Any) -> None:
                    if self._syncing:
                        return
                    q = np.array([float(x.value) for x in self._sliders])
                    self.set_q(q)

    def _build_gizmo(self) -> None:
        s = self._server
        T = self._targets[0]
        self._gizmo = s.scene.add_transform_controls(
            "/gizmo", scale=0.25 * self._reach, position=T[:3, 3], wxyz=_wxyz(T))
        self._gizmo_text = s.gui.add_markdown("drag the gizmo: the target follows, re-solved "
                                              f"with method {self.method!r}")
        self._gizmo_enabled = s.gui.add_checkbox("re-solve on drag", True)

        @self._gizmo.on_update
        def _(_: Any) -> None:
            if not self._gizmo_enabled.value or self._syncing:
                return
            from ..spatial import matrix_from_quat

            T = make_transform(matrix_from_quat(np.asarray(self._gizmo.wxyz)),
                               np.asarray(self._gizmo.position))
            self.move_target(T)

    def select_target(self, i: int) -> None:
        """Put the gizmo on target ``i`` (the one :meth:`move_target` moves)."""
        if not 0 <= i < len(self._targets):
            raise InvalidInputError(f"target index must be in [0, {len(self._targets) - 1}], "
                                    f"got {i}")
        self._active = i
        if hasattr(self, "_gizmo"):
            T = self._targets[i]
            with self._quiet():
                self._gizmo.position = T[:3, 3]
                self._gizmo.wxyz = _wxyz(T)

    def move_target(self, T: ArrayLike) -> IKResult | None:
        """Move the selected target to ``T`` (4, 4) and re-solve from the drawn configuration.

        With the viewer's ``method`` and ``options`` (the problem's solver in a problem view).
        Returns the result (also :attr:`last_result`), or ``None`` when a solve is running.
        """
        from ..solvers import solve

        Ta = _as_target(T, 0)
        if not self._solving.acquire(blocking=False):
            return None
        try:
            i = self._active
            with self._lock:
                kind = self._target_kinds[i]
                self._targets[i] = Ta if kind == "pose" else make_transform(np.eye(3),
                                                                            Ta[:3, 3])
                self._draw_targets()
            goal = Ta if kind == "pose" else Ta[:3, 3] if kind == "position" else Ta[:2, 3]
            opts = {k: v for k, v in self.options.items() if k not in ("history",)}
            t0 = time.perf_counter()
            try:
                res = solve(self.robot, goal, method=self.method, q0=self._q, **opts)
            except OptikError as exc:
                self._gizmo_text.content = f"re-solve raised: {exc}"
                return None
            dt = time.perf_counter() - t0
            self.last_result = res
            self._gizmo_text.content = (
                f"re-solved ({res.method}): **{res.status}**, {res.iterations} it, "
                f"{1e3 * dt:.1f} ms, pos {res.position_error:.1e} m")
            self._target_colors[i] = _GREEN if res.success else _RED
            with self._lock:
                self._draw_targets()
            self.set_q(res.q)
            return res
        finally:
            self._solving.release()

    # ------------------------------------------------------------------ drawing
    class _Quiet:
        def __init__(self, v: Viewer) -> None:
            self.v = v

        def __enter__(self) -> None:
            self.prev = self.v._syncing
            self.v._syncing = True

        def __exit__(self, *exc: object) -> None:
            self.v._syncing = self.prev

    def _quiet(self) -> Viewer._Quiet:
        return Viewer._Quiet(self)

    def _sync_sliders(self) -> None:
        with self._quiet():
            for sl, x in zip(self._sliders, self._q, strict=True):
                sl.value = float(np.clip(x, sl.min, sl.max))

    def _draw_q(self) -> None:
        q = self._q
        poses = {f: self.robot.fk(q, f) if f != self.robot.base else np.eye(4)
                 for f in self._frame_nodes}
        with self._server.atomic():
            for f, node in self._frame_nodes.items():
                T = poses[f]
                node.position = T[:3, 3]
                node.wxyz = _wxyz(T)
            if self._sticks is not None and self._links:
                self._sticks.points = np.array([[poses[a][:3, 3], poses[b][:3, 3]]
                                                for a, b in self._links])
            for _node, move in self._moving:
                move(q)
            if self._pairs is not None:
                self._draw_pairs(q)

    def _draw_pairs(self, q: FloatArray) -> None:
        d = self.robot.distances(q, self.scene)
        if not len(d) or self._pairs is None:
            return
        order = np.argsort(d.distance)[:3]
        self._pairs.points = np.stack([d.point_a[order], d.point_b[order]], axis=1)
        near = d.distance[order]
        colors = np.where((near <= self.margin)[:, None, None], np.array(_RED, float),
                          np.array(_TARGET, float)) * np.ones((len(order), 2, 3))
        self._pairs.colors = colors.astype(np.uint8)
        k = int(order[0])
        assert self._distance_text is not None
        self._distance_text.content = (f"closest pair: {d.pairs[k][0]} - {d.pairs[k][1]}, "
                                       f"{1e3 * d.distance[k]:.1f} mm")


def _check_types(results: list[Any], track: Any, constraints: list[Any]) -> None:
    from ..constraints import Constraint
    from ..solvers.differential.tracking import TrackResult
    from ..solvers.result import IKResult

    for i, r in enumerate(results):
        if not isinstance(r, IKResult):
            raise InvalidInputError(f"results[{i}] must be an optik.IKResult (from solve or "
                                    f"solve_all), got {type(r).__name__}")
    if track is not None and not isinstance(track, TrackResult):
        raise InvalidInputError("track must be an optik.TrackResult (from DiffIK.track or "
                                f"optik.clik.track), got {type(track).__name__}")
    for i, c in enumerate(constraints):
        if not isinstance(c, Constraint):
            raise InvalidInputError(f"constraints[{i}] must be an optik.constraints "
                                    f"constraint, got {type(c).__name__}")


def _plane(normal: FloatArray, offset: float) -> Shape:
    from ..geometry import Plane

    return Plane(normal, offset)


#: ``optik.view(robot, ...)``: open a 3-D view of ``robot`` in the browser (viser, on
#: ``http://127.0.0.1:PORT/``), the running :class:`Viewer` (the same arguments).
view = Viewer

