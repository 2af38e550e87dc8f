"""The compiled DiffIK step: a whole :meth:`optik.DiffIK.step` QP step in one C call.

For the common configuration of a :class:`~optik.DiffIK` -- one priority level, no hard
tasks, limits whose box is one compiled call (at most one joint position limit, velocity
limits, constant linear rows), DAQP with its default settings, no ``verify`` -- the step's
task terms, its box, ``H + W + damping I``, the QP, its solve by DAQP and the clip of the
answer into the box run in C (``cstep.c``, next to this module), the same operations in the
same order as the Python path (``DiffIK._fast``). The QP goes to ``daqp_quadprog`` of the
``daqp`` module's own library when its version is that of DAQP's C sources vendored under
``optik/_vendor/daqp`` (MIT; their headers give the structures), so that both paths run the
same machine code and agree bit for bit; otherwise the vendored sources are compiled once
into their own cached library. Each step library is given DAQP's entry points when loaded.

Anything else -- an input the C code cannot take as it is, a box out of scale, a QP DAQP does
not solve, an answer out of scale -- returns ``None`` and the Python path runs, so a step
keeps its guarantees and its errors. :func:`compiled_step` returns ``None`` where no C step
applies (another configuration, no extension backend, no compiler): the Python path then
runs every step.
"""

from __future__ import annotations

import ctypes
import hashlib
import threading
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from ...build import BuildError, backend, build, compile_source
from ...tasks.base import MUTATIONS_ADDRESS

if TYPE_CHECKING:  # pragma: no cover
    from ...robot import Robot

__all__ = ["DAQP_VERSION", "compiled_step", "daqp_library", "kernel_clock", "step_c"]

#: The version of the vendored DAQP sources.
DAQP_VERSION = "0.11.0"
#: DAQP's own compiler flags (its Python wheel is built with them, less its timers), so that
#: the vendored copy computes as the ``daqp`` module does.
DAQP_FLAGS = ("-O3", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math")

_VENDOR = Path(__file__).resolve().parent.parent.parent / "_vendor" / "daqp"
_SOURCES = ("api.c", "auxiliary.c", "avi.c", "bnb.c", "daqp.c", "daqp_prox.c", "eq_elim.c",
            "factorization.c", "hierarchical.c", "presolve.c", "utils.c")
_lock = threading.Lock()
_daqp: list[Any] = []


def step_c(name: str = "cstep.c") -> str:
    """The C of the step: ``cstep.c`` (and ``cstep_screen.c``, ``cstep_rows.c``), package data."""
    return with_daqp_kept(resources.files(__package__).joinpath(name).read_text())


#: The line of a C file that stands for ``optik/build/c/daqp_kept.c`` (DAQP's kept workspace,
#: shared by the C step and the compiled SQP loop).
DAQP_KEPT_LINE = '#include "daqp_kept.c"\n'


def with_daqp_kept(text: str) -> str:
    """``text`` with its ``#include "daqp_kept.c"`` line replaced by that file's text.

    Put in as text, not included by the compiler, so that the library's content-derived
    name covers it.
    """
    if DAQP_KEPT_LINE not in text:
        return text
    kept = resources.files("optik.build").joinpath("c/daqp_kept.c").read_text()
    return text.replace(DAQP_KEPT_LINE, kept, 1)


def _vendor_digest() -> str:
    h = hashlib.sha256()
    for p in sorted(_VENDOR.rglob("*")):
        if p.suffix in (".c", ".h"):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _include_flag() -> str:
    return f"-I{_VENDOR / 'include'}"


def daqp_library() -> ctypes.CDLL:
    """The DAQP whose ``daqp_quadprog`` the C step calls, loaded once.

    The ``daqp`` Python module's own library where its version is that of the vendored
    headers (the same structures; the same machine code as the Python path's solves, so the
    same answers bit for bit), else the vendored sources compiled into a cached library.

    Raises:
        BuildError: No usable DAQP module and no compiler, or the sources do not compile.
    """
    with _lock:
        if _daqp:
            return _daqp[0]
        lib = _daqp_module()
        if lib is None:
            src = f"/* DAQP {DAQP_VERSION}, sources {_vendor_digest()} */\n" + "".join(
                f'#include "{_VENDOR / "src" / s}"\n' for s in _SOURCES)
            path = compile_source(src, name="daqp", flags=[*DAQP_FLAGS, _include_flag()])
            lib = ctypes.CDLL(str(path))
        _daqp.append(lib)
        return lib


def _daqp_module() -> ctypes.CDLL | None:
    """The ``daqp`` module's library if it is DAQP :data:`DAQP_VERSION` with its C API."""
    try:
        from importlib import metadata

        import daqp

        if metadata.version("daqp") != DAQP_VERSION:
            return None
        lib = ctypes.CDLL(daqp.__file__)
        lib.daqp_quadprog, lib.daqp_default_settings  # noqa: B018 (both exported)
        return lib
    except (ImportError, OSError, AttributeError, ValueError):
        return None


#: DAQP's functions the C step calls: the one-shot solve and its settings, then those of
#: the persistent workspace (cstep.c's cs_daqp; without them every step calls the first).
_ENTRY_POINTS = ("daqp_quadprog", "daqp_default_settings", "setup_daqp_main",
                 "daqp_update_ldp", "daqp_solve", "free_daqp_workspace", "free_daqp_ldp")


def _entry_points(lib: ctypes.CDLL) -> list[int | None]:
    """The addresses of :data:`_ENTRY_POINTS` in ``lib`` (``None`` for a missing one)."""
    out: list[int | None] = []
    for name in _ENTRY_POINTS:
        try:
            out.append(ctypes.cast(getattr(lib, name), ctypes.c_void_p).value)
        except AttributeError:
            out.append(None)
    if None in out[:2]:
        raise BuildError("DAQP's library lacks daqp_quadprog / daqp_default_settings")
    return out


def _header(prefix: str, tasks: ca.Function, box: ca.Function, m: int, ncol: int = 0) -> str:
    n = tasks.size1_in(0)
    numel = [tasks.numel_in(i) for i in range(tasks.n_in())]
    errors = [tasks.numel_out(i) for i in range(2, tasks.n_out())]
    offsets = np.concatenate([[0], np.cumsum(errors)]).astype(int).tolist()
    return "\n".join([
        f"/* the compiled DiffIK step {prefix}; DAQP {DAQP_VERSION} {_vendor_digest()} */",
        '#include "api.h"',
        f"#define CS_N {n}", f"#define CS_M {m}", f"#define CS_NIN {len(numel)}",
        f"#define CS_NE {max(1, sum(errors))}", f"#define CS_NOUT {tasks.n_out()}",
        f"#define CS_TASKS {tasks.name()}", f"#define CS_BOX {box.name()}",
        f"#define CS_STEP_CALL {prefix}_step", f"#define CS_BIND {prefix}_bind",
        f"#define CS_THIN_CALL {prefix}_thin", f"#define CS_BATCH_CALL {prefix}_batch",
        f"#define CS_SCREEN_CALL {prefix}_screen",
        f"#define CS_CLOCK_CALL {prefix}_clock", f"#define CS_COL_BIND {prefix}_bind_rows",
        f"#define CS_NCOL {ncol}", f"#define CS_EPOCH_BIND {prefix}_bind_epoch",
        f"#define CS_PY_BIND {prefix}_bind_python",
        f"#define CS_SET_TARGET_CALL {prefix}_set_target", f"#define CS_BOUND_CALL {prefix}_bound",
        f"#define CS_SET_QREF_CALL {prefix}_set_q_ref",
        "#ifdef OPTIK_EXTENSION",
        f"static const npy_intp CS_NUMEL[{len(numel)}] = {{{', '.join(map(str, numel))}}};",
        "#endif",
        f"static const int CS_EOFF[{max(1, len(errors))}] = "
        f"{{{', '.join(map(str, offsets[:-1] or [0]))}}};",
        ""])


class CompiledStep:
    """The C step of one task structure and box.

    ``step(inputs, dt_inv, Hreg, G, h)``: ``inputs`` is the list of the task function's
    inputs (``q`` first, as ``DiffIK._args`` makes it); returns the (dof,) velocity, or
    ``None`` when the Python path must run. ``thin(ik, q, dt)``: the whole
    :meth:`~optik.DiffIK.step` of ``ik`` in one call -- ``q`` and ``dt`` checked, the task
    structure checked unchanged, the task inputs read from the tasks, the step, ``ik``'s
    previous velocity set to the answer -- or ``None`` for anything it does not take as it
    is (the full path then runs). DAQP's workspace is kept from call to call (one for the
    single steps, one per thread of a batch) and reset before every solve: the answers are
    those of a fresh ``daqp_quadprog``, bit for bit.
    """

    def __init__(self, tasks: ca.Function, box: ca.Function, m: int,
                 collision: _CollisionParts | None = None) -> None:
        prefix = f"optik_cstep_{tasks.name()}_{box.name()}_{m}"
        methods = [f"{prefix}_step", f"{prefix}_thin", f"{prefix}_batch", f"{prefix}_clock"]
        extra = [box]
        ncol = 0
        code = step_c()
        if collision is not None:
            prefix += f"_{collision.digest}"
            methods = [f"{prefix}_step", f"{prefix}_thin", f"{prefix}_batch",
                       f"{prefix}_clock", f"{prefix}_screen"]
            ncol = collision.n
            code = collision.header + step_c("cstep_screen.c") + code + step_c("cstep_rows.c")
        methods += [f"{prefix}_{x}" for x in _GLUE]
        lib = build([tasks, *extra], extra_c=_header(prefix, tasks, box, m, ncol) + code,
                    name="diffik_step", methods=methods,
                    matrix_outputs=("H0",), flags=[_include_flag(), "-pthread"],
                    backend="extension")
        fn = lib.method(f"{prefix}_step")
        thin = lib.method(f"{prefix}_thin")
        batch = lib.method(f"{prefix}_batch")
        if fn is None or thin is None or batch is None:
            raise BuildError("the compiled DiffIK step needs the extension backend")
        daqp = daqp_library()
        bind = lib.symbol(f"{prefix}_bind", ctypes.c_int, [ctypes.c_void_p] * 7)
        bind(*_entry_points(daqp))
        # the thin step's handle lives while no Task attribute is assigned (see cstep.c)
        lib.symbol(f"{prefix}_bind_epoch", ctypes.c_int, [ctypes.c_void_p])(MUTATIONS_ADDRESS)
        glue = [lib.method(f"{prefix}_{x}") for x in _GLUE]
        bind_python, set_target, set_q_ref, bound = glue
        if bind_python is None or set_target is None or set_q_ref is None or bound is None:
            raise BuildError("the compiled DiffIK step needs the extension backend")
        _install_glue(bind_python, set_target, set_q_ref, bound)
        self.step: Callable[..., Any] = fn
        self.thin: Callable[..., Any] = thin
        self.batch: Callable[..., Any] = batch
        #: ``clock(on) -> (seconds, calls)``: the thin steps' time in their compiled kernel
        #: (the tasks, the box, the QP and its clip: ``cs_solve``) since the last call, reset;
        #: counted while on (benchmarks/diffik.py: a call's glue is its time less the kernel's)
        clock = lib.method(f"{prefix}_clock")
        if clock is None:
            raise BuildError("the compiled DiffIK step needs the extension backend")
        self.clock: Callable[..., Any] = clock
        _CLOCKS[thin] = clock
        #: ``screen(inputs, influences) -> (near, ...)``: the collision screen alone, or None
        self.screen: Callable[..., Any] | None = None
        self.library = lib
        if collision is not None:
            self.screen = lib.method(f"{prefix}_screen")
            self._rows = collision.functions  # (their work arrays are the C step's)
            bind_rows = lib.symbol(f"{prefix}_bind_rows", ctypes.c_int,
                                   [ctypes.c_int] + [ctypes.c_void_p] * 3
                                   + [ctypes.c_long] * 2)
            for j, cf in collision.functions.items():
                cf._prepare()
                if getattr(cf, "_lib", None) is None:
                    raise BuildError("the capsule rows did not compile")
                # (the sizes: a batch thread allocates work arrays of its own)
                bind_rows(j, ctypes.cast(cf._fn, ctypes.c_void_p), cf._iw.ctypes.data,
                          cf._w.ctypes.data, int(cf._iw.size), int(cf._w.size))


#: The entry points of cstep.c's glue: the Python fallbacks' binding, the pose tasks' target
#: setter, the DiffIK's own step (see _install_glue).
_GLUE = ("bind_python", "set_target", "set_q_ref", "bound")
#: ``bound(ik, step, step_full, doc)`` of the first step library loaded (see bound_step)
_BOUND: list[Callable[..., Any]] = []


def _install_glue(bind_python: Callable[..., Any], set_target: Callable[..., Any],
                  set_q_ref: Callable[..., Any], bound: Callable[..., Any]) -> None:
    """A step library's glue bound to its Python fallbacks; the first one's installed.

    The C setters become the ``fset`` of the pose tasks' ``target`` (``FrameTask``,
    ``RelativeFrameTask``: see :func:`optik.tasks.frame.use_c_setter`) and of
    ``PostureTask.q_ref`` (:func:`optik.tasks.joint.use_c_setter`), and its ``bound`` makes
    the DiffIKs' own steps (:func:`bound_step`). Every step library has them (the same code);
    the first loaded serves the process.
    """
    from ...tasks import frame, joint

    bind_python(frame._set_target, joint._set_q_ref)
    with _lock:
        if _BOUND:
            return
        _BOUND.append(bound)
    frame.use_c_setter(set_target)
    joint.use_c_setter(set_q_ref)


def bound_step(ik: Any, DiffIK: Any) -> Any:
    """``ik.step`` as a C function bound to ``ik`` (``cstep.c`` ``cs_bound_step``), or None.

    It runs ``ik._cstep``'s thin step (one C call from Python's call to the answer) and,
    where the thin step says None, the rest of :meth:`~optik.DiffIK.step`; any other call
    (``feedforward=``) is :meth:`~optik.DiffIK.step` itself. None before a step library is
    loaded and for a subclass with its own ``step``. ``DiffIK``: the class (passed by it:
    this module is below :mod:`.diffik` in the import graph).
    """
    if not _BOUND or type(ik).step is not DiffIK.step:
        return None
    return _BOUND[0](ik, DiffIK.step, DiffIK._step_full, _STEP_DOC[0] if _STEP_DOC else
                     _step_doc(DiffIK.step))


_STEP_DOC: list[str] = []


def _step_doc(step: Any) -> str:
    """The bound step's ``__doc__`` with its text signature (for ``inspect.signature``)."""
    import inspect

    doc = "step($self, q, dt, *, feedforward=None)\n--\n\n" + (inspect.getdoc(step) or "")
    _STEP_DOC.append(doc)
    return doc


#: thin step -> its library's kernel clock (CompiledStep.clock)
_CLOCKS: dict[Any, Callable[..., Any]] = {}


def kernel_clock(ik: Any) -> Callable[..., Any] | None:
    """The kernel clock of ``ik``'s thin C step (:attr:`CompiledStep.clock`), or None.

    None before the DiffIK's first step and where no thin C step applies.
    """
    cs = getattr(ik, "_cstep", None)
    return None if cs is None or cs[5] is None else _CLOCKS.get(cs[5])


def compiled_step(robot: Robot, tasks: ca.Function, box: ca.Function, m: int,
                  collision: _CollisionParts | None = None) -> CompiledStep | None:
    """The C step of a task function and box function (cached per robot), or ``None``.

    ``None`` where it cannot be built: no extension backend (``OPTIK_EXTENSION=0``, no
    Python headers), no compiler (``OPTIK_COMPILE=0``), a compile error.

    Args:
        robot: The robot (its cache keeps the step).
        tasks: The DiffIK's compiled task function (one level, no hard tasks: outputs
            ``H0, c0, e...``).
        box: Its box function ``(q, dt_inv) -> (lb, ub)``.
        m: The number of constant inequality rows.
        collision: The screen and rows of the DiffIK's collision limits (``tasks`` then
            also returns their frames' poses), or None.
    """
    if backend() != "extension" or not robot.compiles:
        return None

    def make() -> CompiledStep | None:
        try:
            return CompiledStep(tasks, box, m, collision)
        except (BuildError, OSError, AttributeError):
            return None

    return robot.cached(("diffik_cstep", tasks.name(), box.name(), m,
                         None if collision is None else collision.digest), make)


def _parameter_attributes(task: Any) -> tuple[Any, tuple[str, ...] | None]:
    """``(task, names)``: what ``task._parameter_values`` returns, as attribute names.

    The instance attributes it returns as they are (the thin step reads them without calling
    it), or ``None`` for another method.
    """
    if not _KNOWN:
        from ...tasks.frame import _PoseTask
        from ...tasks.joint import PostureTask

        _KNOWN.update({_PoseTask._parameter_values: ("_T_d",),
                       PostureTask._parameter_values: ("_q_ref",)})
    return task, _KNOWN.get(getattr(type(task), "_parameter_values", None))


#: ``_parameter_values`` methods -> the attributes they return (see _parameter_attributes)
_KNOWN: dict[Any, tuple[str, ...]] = {}


def resolve(ik: Any) -> tuple[Any, ...]:
    """``(task function, box, step, G, h, thin, attrs)`` for a :class:`~optik.DiffIK` as it is.

    The DiffIK keeps it and calls ``step(inputs, 1 / dt, Hreg, G, h, dt)`` (or ``thin(ik,
    q, dt)``) while its task function and box stay the same objects; ``None`` for both calls
    where the C step does not apply (see the module's docstring). ``attrs``: per task (in
    ``ik._all``'s order), ``(task, names)`` of :func:`_parameter_attributes` (the thin step
    uses it only for the very task object it was made for).
    """
    fn, box = ik._fn, ik._box
    none = (fn, box, None, None, None, None, None, None)
    qp = ik._qp
    box_fn = getattr(ik, "_box_fn", None)
    clims = getattr(ik, "_clims", ())
    if (ik._nL != 1 or ik._n_eq or qp.name != "daqp" or qp.backend.options or ik._verify
            or box_fn is None or getattr(ik, "_stateful", ())):
        return none  # (velocity-dependent terms: Python)
    lim = getattr(ik, "_box_limits", ik.limits)
    G, h = lim._G_const, lim._h_const
    m = 0 if G is None else int(G.shape[0])
    if m:
        G = np.ascontiguousarray(G, dtype=float)
        h = np.ascontiguousarray(h, dtype=float)
    tasks = fn.function
    if tasks.n_out() < 2 or tasks.name_out(0) != "H0":
        return none
    col = None
    if clims:  # collision limits screened in C; other configuration-dependent rows: Python
        col = _collision_parts(ik, tasks)
        if col is None:
            return none
        tasks = col.tasks
    cs = compiled_step(ik.robot, tasks, box_fn.function, m, col)
    if cs is None:
        return none
    step = cs.step
    batch: Callable[..., Any] | None = cs.batch
    if col is not None:
        lims = tuple(lim for _, lim in clims)
        fn_step, fn_batch = cs.step, cs.batch

        def step(inputs: list, dt_inv: float, Hreg: Any, G: Any, h: Any, *dt: float) -> Any:
            return fn_step(inputs, dt_inv, Hreg, G, h, lims, *dt)

        def batch(inputs: list, Q: Any, dt_inv: float, Hreg: Any, G: Any, h: Any, tk: int,
                  T: Any, workers: int, dt: float | None = None) -> Any:
            # (dt: the period itself, for the rows' rates gain / dt bit for bit as step's)
            return fn_batch(inputs, Q, dt_inv, Hreg, G, h, tk, T, workers, lims,
                            1.0 / dt_inv if dt is None else dt)
    return (fn, box, step, G, h, cs.thin if _counted(ik._all) else None,
            tuple(_parameter_attributes(t) for t in ik._all), batch)


def _counted(tasks: list) -> bool:
    """Whether every change of what the thin step keeps of ``tasks`` is counted.

    The thin step keeps each task's gain, gain per step and priority from step to step while
    :data:`optik.tasks.base.MUTATIONS` stands still; :class:`~optik.tasks.Task`'s setters of
    them count. A task class with its own ``gain``, ``gain_per_step`` or ``priority`` (a
    property that may not count, a class attribute that shadows Task's) runs the full step.
    """
    from ...tasks.base import Task

    own = Task.__dict__
    return all(getattr(type(t), name, None) is own[name]
               for t in tasks for name in ("gain", "gain_per_step", "priority"))


class _CollisionParts:
    """What the C step of a DiffIK with :class:`~optik.limits.CollisionLimit` s adds.

    ``tasks``: the DiffIK's task function with, instead of each limit's screen outputs, the
    poses of the limit's collision frames (12 numbers per frame: R row-major, then t; the FK
    the tasks compute anyway, shared by CSE); ``header``: the C data of each limit's screen
    (``cstep_screen.c``) and rows (``cstep_rows.c``); ``functions``: by limit, the compiled
    capsule-row functions of those with ``geometry="capsules"``, or ``"exact"`` with pairs
    their capsules measure exactly (``Proximity.capsule_exact``) (their own libraries, which
    the C step calls: compiled with the step, they would make it too big for straight-line
    code); ``digest``: of all of it.
    """

    def __init__(self, tasks: ca.Function, header: str, functions: dict[int, Any],
                 n: int) -> None:
        self.tasks, self.header, self.functions, self.n = tasks, header, functions, n
        self.digest = hashlib.sha256((tasks.name() + header).encode()).hexdigest()[:12]


def _up(x: float) -> float:
    """``x`` [m] rounded up (by a relative 1e-12 and 1e-12 m): a radius that stays one."""
    return x * (1 + 1e-12) + 1e-12


def _c_array(ctype: str, name: str, values: Any) -> str:
    vals = np.asarray(values).reshape(-1).tolist() or [0]
    text = ", ".join(repr(float(v)) if ctype == "casadi_real" else str(int(v)) for v in vals)
    return f"static const {ctype} {name}[{len(vals)}] = {{{text}}};"


def _collision_parts(ik: Any, tasks: ca.Function) -> _CollisionParts | None:
    """The C step's collision screen and rows for ``ik``'s configuration limits, or None.

    None unless every configuration limit is a :class:`~optik.limits.CollisionLimit` (an
    exact type) and ``tasks`` is an SX function whose outputs end with each limit's screen
    outputs (``l{j}_lb``, ``l{j}_min``). Built once per task function and limits' structure
    (cached on the robot).
    """
    from ...limits import CollisionLimit

    lims = [lim for _, lim in ik._clims]
    if not all(type(lim) is CollisionLimit for lim in lims) or not tasks.is_a("SXFunction"):
        return None
    robot = ik.robot
    ne = 2 + ik._n_err
    if tasks.name_out()[ne:] != [f"l{j}_{x}" for j in range(len(lims)) for x in ("lb", "min")]:
        return None
    key = ("diffik_cstep_collision", tasks.name(), ne,
           tuple(lim._bind(robot).compiled_structure for lim in lims))
    return robot.cached(key, lambda: _build_collision_parts(robot, tasks, lims, ne))


def _build_collision_parts(robot: Robot, tasks: ca.Function, lims: list, ne: int
                           ) -> _CollisionParts:
    from ...build import named_function

    names_in, names_out = tasks.name_in(), tasks.name_out()
    ins = tasks.sx_in()
    outs = tasks.call(ins)[:ne]
    onames = names_out[:ne]
    code: list[str] = []
    table: list[str] = []
    rows_fns: dict[int, Any] = {}
    size = {"MAXL": 1, "MAXC": 1, "MAXO": 1, "MAXF": 1, "MAXP": 1, "MAXCP": 1, "MAXJ": 1,
            "MAXR": 1}
    off = sum(tasks.numel_out(i) for i in range(2, ne))
    for j, lim in enumerate(lims):
        px = lim._bind(robot)
        poses = []
        for fr in px.frames:
            T = robot.fk_expr(fr)
            poses += [ca.reshape(T[:3, :3].T, 9, 1), T[:3, 3]]
        frames = ca.Function("f", [robot.q_sym], [ca.vertcat(*poses)])
        outs.append(ca.densify(frames(ins[0])))
        onames.append(f"l{j}_frames")
        # the compiled capsule rows: every pair's (geometry="capsules"), or those of the pairs
        # they measure exactly (geometry="exact", Proximity.capsule_exact, a table of the
        # scene's, read at run time; a step with another pair near goes the Python way)
        rows = lim.geometry == "capsules" or (lim.geometry == "exact"
                                              and any(px._link_exact))
        data, entry = _limit_data(robot, px, j, off, names_in.index(f"l{j}_obstacles"))
        code += data
        table.append(entry)
        off += 12 * len(px.frames)
        ncp = px._capsule_capacity() if rows else 0
        for name, v in (("MAXL", len(px.links)), ("MAXC", sum(map(len, px._link_caps))),
                        ("MAXO", px.slots), ("MAXF", len(px.frames)),
                        ("MAXP", px._n_self + len(px.links) * px.slots), ("MAXCP", ncp),
                        ("MAXJ", 6 * len(px.frames) * robot.dof), ("MAXR", ncp)):
            size[name] = max(size[name], v) if name != "MAXR" else size[name] + v
        if rows:
            rows_fns[j] = px.capsule_rows_function()
        code += [f"#define CS_COL_ROWS_{j} {int(rows)}"]
    n = len(lims)

    def table_of(ctype: str, name: str, entry: str) -> str:
        return (f"static const {ctype} {name}[CS_NCOL] = {{"
                + ", ".join(entry.format(j=j) for j in range(n)) + "};")

    header = "\n".join([
        "/* the collision limits of the step (cstep_screen.c, cstep_rows.c) */",
        *(f"#define CS_COL_{k} {v}" for k, v in size.items()),
        "#define CS_COL_TABLE {" + ", ".join(table) + "}", *code,
        table_of("int", "CS_COL_ROWS", "CS_COL_ROWS_{j}"),
        table_of("int* const", "CS_COL_EFRAME", "cs_col_eframe_{j}"), ""])
    derived = named_function("optik_cstep_tasks", ins, outs, names_in, onames, {"cse": True})
    return _CollisionParts(derived, header, rows_fns, n)


def _limit_data(robot: Robot, px: Any, j: int, off: int, pin: int) -> tuple[list[str], str]:
    """The C arrays of limit ``j``'s screen (``cs_col_t`` in ``cstep_screen.c``) and rows.

    The robot's part only (its links' capsules and balls, the self pairs, the frame of each
    capsule end): the obstacles' come with their poses (``Proximity.screen_parameters``).
    Returns the arrays' definitions and the limit's ``cs_col_fixed_t`` initializer (``off``:
    the offset of its frames' poses in the tasks' outputs; ``pin``: its obstacles' input).
    """
    from ...collision.proximity import _HEAD, BOX_PIECES, OBSTACLE_SIZE

    lf = [px.frames.index(robot.collision[ln].frame) for ln in px.links]
    ball, lcap, cap = [], [0], []
    for caps in px._link_caps:
        ends = np.array([e for a, b, _ in caps for e in (a, b)])
        c = ends.mean(axis=0)
        rho = max(float(np.linalg.norm(e - c)) + r for a, b, r in caps for e in (a, b))
        piece = max(float(np.linalg.norm(b - a)) for a, b, _ in caps) / BOX_PIECES
        reach = max(float(np.linalg.norm(e)) for e in ends)  # (|c| is at most it too)
        ball += [*c, _up(rho), _up(piece), _up(reach)]
        for a, b, r in caps:
            half = 0.5 * float(np.linalg.norm(b - a))
            cap += [*a, *b, r, _up(half + r), _up(1.5 * half + r)]
        lcap.append(lcap[-1] + len(caps))
    _, _, eframe = px.capsule_pairs()
    ns, K, nl = px._n_self, px.slots, len(px.links)
    data = [_c_array("int", f"cs_col_lf_{j}", lf),
            _c_array("casadi_real", f"cs_col_ball_{j}", ball),
            _c_array("int", f"cs_col_lcap_{j}", lcap),
            _c_array("casadi_real", f"cs_col_cap_{j}", cap),
            _c_array("int", f"cs_col_spair_{j}", px._body[:ns]),
            _c_array("int", f"cs_col_eframe_{j}", eframe)]
    head = OBSTACLE_SIZE * K  # (the stamp, then the table: Proximity.screen_parameters)
    o_kind = head + _HEAD
    o_pair = o_kind + K
    o_take = o_pair + 2 * nl * K
    o_cp = o_take + ns + nl * K
    entry = (f"{{{nl}, {ns}, {K}, {len(px.frames)}, {off}, {pin}, {head}, {o_kind}, "
             f"{o_pair}, {o_take}, {o_cp}, "
             + ", ".join(f"cs_col_{x}_{j}" for x in ("lf", "ball", "lcap", "cap", "spair"))
             + "}")
    return data, entry


def step_batch(ik: Any, Q: Any, dt: Any, *, targets: Any = None, workers: int = 1
               ) -> np.ndarray:
    """:meth:`optik.DiffIK.step_batch`: ``N`` steps in one C call where the C step applies.

    Row ``i`` is ``ik.step(Q[i], dt)`` with ``ik.tasks[0].target = targets[i]`` (when given);
    rows the C loop does not solve (and every row where no C step applies) run that very
    step. The tasks and ``ik.previous_velocity`` are left as they were.
    """
    from ..._validate import as_configurations, period

    Qa = _taken(Q, ik._dof)
    if Qa is None:
        Qa = np.ascontiguousarray(as_configurations(Q, ik._dof), dtype=float)
    dt = period(dt)
    T = _batch_targets(ik, targets, Qa.shape[0])
    return rows(ik, Qa, dt, T, _workers(workers), hold=False)[0]


def _taken(x: Any, n: int, tail: tuple[int, ...] = ()) -> np.ndarray | None:
    """``x`` itself if it is a finite C-contiguous float64 (N, n, *tail) array, else None.

    None: the caller checks it in full (the error, or a converted copy).
    """
    if (type(x) is not np.ndarray or x.dtype.char != "d" or x.ndim != 2 + len(tail)
            or x.shape[1] != n or x.shape[2:] != tail or not x.flags.c_contiguous):
        return None
    total = float(x.sum())
    return x if total - total == 0.0 else None  # NaN for a NaN or inf entry (or overflow)


def _workers(workers: Any) -> int:
    if type(workers) is int and 1 <= workers <= 64:
        return workers
    from ..._validate import count

    return count(workers, "workers", minimum=1, maximum=64)


def _batch_targets(ik: Any, targets: Any, N: int) -> np.ndarray | None:
    """``targets`` checked as (N, 4, 4) poses of ``ik.tasks[0]`` (a FrameTask), or None."""
    from ..._validate import as_array
    from ...exceptions import InvalidInputError
    from ...tasks.frame import FrameTask

    if targets is None:
        return None
    if not ik.tasks or not isinstance(ik.tasks[0], FrameTask):
        got = type(ik.tasks[0]).__name__ if ik.tasks else "no task"
        raise InvalidInputError("targets= sets tasks[0].target per row: tasks[0] must be "
                                f"a FrameTask, got {got}")
    T = _taken(targets, 4, (4,))
    if T is not None and T.shape[0] == N:
        return T
    return np.ascontiguousarray(as_array(targets, (N, 4, 4), "targets"), dtype=float)


def rows(ik: Any, Qa: np.ndarray, dt: float, T: np.ndarray | None, workers: int, *,
         hold: bool, previous: np.ndarray | None = None
         ) -> tuple[np.ndarray, list[str] | None]:
    """``(V (N, dof), statuses)``: the steps of the rows of ``Qa`` (checked, C-contiguous).

    The C loop where it applies; every other row through the DiffIK's own step, one by one:
    ``ik.step`` (``hold`` false: a failed row raises its
    :class:`~optik.exceptions.InfeasibleStepError`; ``statuses`` None), or the step of
    :meth:`~optik.DiffIK.track` (``hold``: a failed row commands 0, ``statuses[i]`` each
    row's QP status). Each such row starts from ``ik.previous_velocity`` as it was, or from
    ``previous[i]`` (N, dof) when given (the C loop runs only where nothing reads it). With
    collision limits the C loop screens every row (each thread its own certificates) and
    solves the free ones; a row with a pair near runs the DiffIK's own step. The tasks,
    ``ik.previous_velocity`` and the collision limits' ``last`` are left as they were.
    """
    N = Qa.shape[0]
    V = np.zeros((N, ik._dof))
    sts: list[str] | None = ["optimal"] * N if hold else None
    if N == 0:
        return V, sts
    with ik._lock:
        if ik._stale():
            ik._refresh()
        cs = ik._cstep
        if cs is None or cs[0] is not ik._fn or cs[1] is not ik._box:
            cs = ik._cstep = resolve(ik)
        todo = np.ones(N, dtype=bool)
        tk = 1
        usable = cs[7] is not None and not ik._updaters
        if usable and T is not None:
            usable = _parameter_attributes(ik.tasks[0])[1] == ("_T_d",)
        if usable:
            kw = {"dt": dt} if getattr(ik, "_clims", ()) else {}  # (collision rows' rates)
            out = cs[7](ik._args(Qa[0], None, dt), Qa, 1.0 / dt, ik._Hreg, cs[3], cs[4], tk,
                        T, workers, **kw)
            if out is not None:
                V, status = out
                todo = status  # (a target the C loop takes is rigid as the setter's)
        if todo.any():
            left = np.flatnonzero(todo)
            task = ik.tasks[0] if T is not None else None
            saved = task._T_d if task is not None else None
            v_prev = getattr(ik, "_v_prev", None)
            lasts = [(lim, {k: lim.__dict__[k] for k in ("last", "_last_labels")
                            if k in lim.__dict__}) for _, lim in getattr(ik, "_clims", ())]
            try:
                for i in left.tolist():
                    if task is not None and T is not None:
                        task.target = T[i]
                    if previous is not None:  # the row's own state (an acceleration limit
                        ik._v_prev = previous[i].copy()  # reads the previous velocity)
                    elif v_prev is not None:  # every row from the same state
                        ik._v_prev = v_prev
                    if sts is None:
                        V[i] = ik.step(Qa[i], dt)
                        continue
                    v, st, res = ik._command(Qa[i], dt, None)
                    if res is not None and not res.found:
                        v = 0.0  # held: the robot stopped (as DiffIK.track)
                    V[i] = v
                    sts[i] = st
            finally:
                if task is not None:
                    task._T_d = saved
                if v_prev is not None:
                    ik._v_prev = v_prev
                for lim, kept in lasts:  # (a collision limit's rows: as before the batch)
                    lim.__dict__.update(kept)
    return V, sts
