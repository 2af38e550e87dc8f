"""The compiled DiffIK step with collision limits (issue 22): the screen and the rows in C.

A DiffIK with :class:`optik.CollisionLimit` s runs its step in C: the screen of every pair
(``cstep_screen.c``: per-link and per-capsule ball tests, then the screen's own capsule
bounds) and, where no pair is within the influence distance, the very step without the
limit; with ``geometry="capsules"`` the near steps too, their rows in the QP
(``cstep_rows.c``). The references: the Python screen (the compiled SX screen of
:mod:`optik.collision.proximity`), the Python step of a twin DiffIK with the C step switched
off, and coal's exact distances along tracked runs.
"""

from __future__ import annotations

import numpy as np
import pytest

import optik
from optik.geometry import Box, Capsule, Cylinder, Plane, Sphere
from optik.limits import CollisionLimit, JointPositionLimit, JointVelocityLimit
from optik.solvers.differential import cstep

from .conftest import erd_robots_dir

ROBOTS = erd_robots_dir()
pytestmark = [
    pytest.mark.skipif(optik.build.backend() != "extension",
                       reason="the C step runs on the extension backend"),
    pytest.mark.skipif(ROBOTS is None, reason="example-robot-data not installed")]
DT = 0.01
QC = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


@pytest.fixture(scope="module")
def robot():
    P = ROBOTS / "panda_description"
    return optik.Robot.from_urdf(P / "urdf" / "panda_collision.urdf", "panda_link0",
                                 "panda_hand_tcp", srdf=P / "srdf" / "panda.srdf")


def scene(shift=(0.0, 0.0, 0.0), pole=Capsule):
    """Every kind the screen knows: a plane, a box (turned), a ball, a capsule (tilted; or a
    cylinder, ``pole=Cylinder``: a pair the capsule rows do not measure exactly)."""
    s = np.asarray(shift)
    box = np.eye(4)
    box[:3, :3] = optik.spatial.exp_so3([0.0, 0.0, 0.4])
    box[:3, 3] = np.array([0.45, 0.0, 0.30]) + s
    T = np.eye(4)
    T[:3, :3] = optik.spatial.exp_so3([np.pi / 2, 0.0, 0.3])
    T[:3, 3] = np.array([0.1, -0.45, 0.45]) + s
    return optik.Scene([
        Plane(offset=0.0, allow=["panda_link0", "panda_link1"], name="floor"),
        Box([0.3, 0.3, 0.03], box, name="board"),
        Sphere(0.06, center=np.array([0.35, -0.25, 0.45]) + s, name="ball"),
        pole(0.04, 0.5, T, name="pole")])


def make(robot, geometry="capsules", form="barrier", gain=0.5, sc=None):
    frame = optik.FrameTask(robot.fk(QC), gain=50.0)
    lim = CollisionLimit(scene() if sc is None else sc, margin=0.01, influence=0.05,
                         gain=gain, form=form, geometry=geometry)
    ik = optik.DiffIK(robot, [frame, optik.PostureTask(QC, weight=1e-3)],
                      limits=[JointPositionLimit(), JointVelocityLimit(), lim], damping=1e-12)
    ik.step(QC, DT)  # (the C step resolved)
    return ik, lim


def python_only(ik):
    ik._cstep = (ik._fn, ik._box, None, None, None, None, None, None)
    return ik


def states(robot, n, seed):
    """Random configurations and, half of them, configurations near QC (free and near)."""
    rng = np.random.default_rng(seed)
    qs = robot.random_configurations(n, rng=rng)
    qs[::2] = QC + rng.normal(0.0, 0.4, (len(qs[::2]), robot.dof))
    return np.clip(qs, robot.lower, robot.upper), rng


def _low(lim, robot, q):
    """The Python screen's smallest bound at ``q`` [m]."""
    return float(np.asarray(lim.evaluate(robot, q)[1]).reshape(-1)[0])


def target(robot, q, rng):
    T = robot.fk(q).copy()
    T[:3, 3] += rng.uniform(-0.15, 0.15, 3)
    return T


def screen_of(ik):
    """The C screen of ``ik``'s step: ``screen(q) -> (near per limit)``."""
    col = cstep._collision_parts(ik, ik._fn.function)
    m = ik._cstep[3].shape[0] if ik._cstep[3] is not None else 0
    cs = cstep.compiled_step(ik.robot, col.tasks, ik._box_fn.function, m, col)
    lims = [lim for _, lim in ik._clims]
    return lambda q, infl: cs.screen(ik._args(q, None, DT), tuple(infl for _ in lims))


@pytest.mark.parametrize("geometry", ["capsules", pytest.param("exact", marks=pytest.mark.slow),
                                      pytest.param("spheres", marks=pytest.mark.slow)])
def test_the_c_screen_decides_as_the_python_screen(robot, geometry):
    ik, lim = make(robot, geometry)
    screen = screen_of(ik)
    qs, _ = states(robot, 150, 1)
    seen = set()
    for shift in ((0.0, 0.0, 0.0), (-0.1, 0.2, 0.15)):
        lim.scene = scene(shift)  # the same structure: moved obstacles, nothing rebuilt
        for q in qs:
            low = _low(lim, robot, q)
            for infl in (0.02, 0.05, 0.2):
                near = low < infl
                if abs(low - infl) > 1e-12:
                    assert screen(q, infl) == (near,), (q, infl, low)
                    seen.add(near)
    assert seen == {True, False}



def test_the_c_screen_decides_as_the_python_screen_along_a_smooth_path(robot):
    """Small steps (a few mm of link motion each): the screen's certificate re-references
    the links that moved as it goes, and decides every step as the Python screen."""
    ik, lim = make(robot)
    screen = screen_of(ik)
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(3):
        a, b = QC + rng.normal(0.0, 0.5, (2, robot.dof))
        for s in np.linspace(0.0, 1.0, 120):
            q = np.clip((1 - s) * a + s * b, robot.lower, robot.upper)
            low = _low(lim, robot, q)
            for infl in (0.03, 0.08):
                if abs(low - infl) > 1e-12:
                    assert screen(q, infl) == (low < infl,), (q, infl, low)
                    seen.add(low < infl)
    assert seen == {True, False}

def _same_last(a, b):
    if a.last is None or b.last is None:
        assert a.last is None and b.last is None
        return
    np.testing.assert_array_equal(a.last.pair, b.last.pair)
    np.testing.assert_allclose(a.last.distance, b.last.distance, rtol=0, atol=1e-15)
    assert a.labels() == b.labels()


@pytest.mark.parametrize("form", ["barrier", "damper"])
def test_c_step_equals_the_python_step_free_and_near(robot, form):
    """geometry="capsules": every step in C (the rows of the near ones too), 1e-12 of the
    Python step; ``last`` and the labels as the Python step leaves them."""
    a, la = make(robot, "capsules", form, gain=0.5 if form == "barrier" else 0.3)
    b, lb = make(robot, "capsules", form, gain=0.5 if form == "barrier" else 0.3)
    python_only(b)
    qs, rng = states(robot, 80, 2)
    kinds = {"free": 0, "near": 0}
    for q in qs:
        T = target(robot, q, rng)
        a.tasks[0].target = T
        b.tasks[0].target = T
        v_c = a._cstep[5](a, q, DT)
        try:
            v_p = b.step(q, DT)
        except optik.InfeasibleStepError:  # (a start in collision the step cannot leave)
            assert v_c is None
            with pytest.raises(optik.InfeasibleStepError):
                a.step(q, DT)
            continue
        assert v_c is not None  # solved in C
        scale = max(1.0, float(np.abs(v_p).max()))
        assert np.abs(v_c - v_p).max() <= 1e-12 * scale
        _same_last(la, lb)
        kinds["free" if lb.last is None else "near"] += 1
        # the public step and its feed-forward path give the same answer
        np.testing.assert_array_equal(a.step(q, DT), v_c)
        ff = [rng.normal(0.0, 0.1, 6), None]
        v_f = a.step(q, DT, feedforward=ff)
        assert np.abs(v_f - b.step(q, DT, feedforward=ff)).max() <= 1e-12 * max(
            1.0, float(np.abs(v_f).max()))
    assert kinds["free"] >= 10 and kinds["near"] >= 10, kinds


def _inexact_near(lim, robot, q):
    """Whether a pair the capsule rows do not measure exactly is near by the Python screen."""
    lower = np.asarray(lim.evaluate(robot, q)[0]).reshape(-1)
    return bool((lower < lim.influence)[~lim.proximity.capsule_exact].any())


def test_exact_geometry_steps_in_c_unless_an_inexact_pair_is_near(robot):
    """geometry="exact": free steps, and near steps whose near pairs are all measured
    exactly by their capsules (the box's too; a cylinder obstacle's not), in C at 1e-12 of
    the Python step (the rows of CollisionLimit._exact_rows); a step with the cylinder near
    in Python."""
    a, la = make(robot, "exact", sc=scene(pole=Cylinder))
    b, lb = make(robot, "exact", sc=scene(pole=Cylinder))
    python_only(b)
    assert la.proximity.capsule_exact.any() and not la.proximity.capsule_exact.all()
    qs, rng = states(robot, 80, 3)
    kinds = {"free": 0, "near in C": 0, "python": 0}
    for q in qs:
        T = target(robot, q, rng)
        a.tasks[0].target = b.tasks[0].target = T
        v_c = a._cstep[5](a, q, DT)
        try:
            v_p = b.step(q, DT)
        except optik.InfeasibleStepError:
            assert v_c is None
            continue
        near = _low(la, robot, q) < la.influence
        assert (v_c is None) == (near and _inexact_near(la, robot, q))
        if v_c is not None:
            kinds["near in C" if near else "free"] += 1
            assert np.abs(v_c - v_p).max() <= 1e-12 * max(1.0, float(np.abs(v_p).max()))
            _same_last(la, lb)
            assert (la.last is None) == (not near)
        else:
            kinds["python"] += 1
        np.testing.assert_array_equal(a.step(q, DT), v_p)
        _same_last(la, lb)
    assert min(kinds.values()) >= 3, kinds


def test_a_declined_step_is_declined_once_and_only_at_its_state(robot):
    """After the thin step hands a step to Python (the cylinder near), the step call at that
    very state declines without a second look; at another state it looks again (and
    solves a free step as the thin step does)."""
    a, la = make(robot, "exact", sc=scene(pole=Cylinder))
    b, _ = make(robot, "exact", sc=scene(pole=Cylinder))
    python_only(b)
    qs, _ = states(robot, 60, 5)
    declined = [q for q in qs if _low(la, robot, q) < la.influence
                and _inexact_near(la, robot, q)]
    free = [q for q in qs if _low(la, robot, q) >= la.influence + 0.01]
    assert declined and free
    cs = a._cstep
    for q in declined[:4]:
        assert cs[5](a, q, DT) is None
        args = a._args(q, None, DT)
        assert cs[2](args, 1.0 / DT, a._Hreg, cs[3], cs[4]) is None
        assert cs[5](a, q, DT) is None
        v = cs[2](a._args(free[0], None, DT), 1.0 / DT, a._Hreg, cs[3], cs[4])
        assert v is not None  # (the memo is not another state's)
        np.testing.assert_array_equal(v, cs[5](a, free[0], DT))
        try:  # the public step (thin, step call, Python) as the Python twin
            v_p = b.step(q, DT)
        except optik.InfeasibleStepError:  # (a start in collision the step cannot leave)
            with pytest.raises(optik.InfeasibleStepError):
                a.step(q, DT)
            continue
        np.testing.assert_array_equal(a.step(q, DT), v_p)


def test_settings_and_scene_changes_are_read_every_step(robot):
    a, la = make(robot, "capsules")
    b, lb = make(robot, "capsules")
    python_only(b)
    q = QC + np.array([0.0, -0.2, 0.0, 0.3, 0.0, -0.2, 0.0])
    solved = 0
    # (the C step keeps what it read of a limit while its __dict__ is unchanged: every
    # setting written between two steps must be seen by the next)
    for infl, gain, shift, form in ((0.05, 0.5, (0, 0, 0), "barrier"),
                                    (0.3, 0.2, (0, 0, 0), "barrier"),
                                    (0.3, 0.2, (0, 0, 0), "damper"),
                                    (0.3, 0.2, (0.0, 0.1, 0.25), "damper"),
                                    (0.3, 0.2, (0.0, 0.1, 0.25), "barrier"),
                                    (0.02, 0.9, (-0.1, 0, 0.1), "barrier"),
                                    (0.15, 0.7, (0.0, 0.0, 0.3), "barrier")):
        for lim in (la, lb):
            lim.influence, lim.gain, lim.form = infl, gain, form
            lim.scene = scene(shift)
        v = a._cstep[5](a, q, DT)
        try:
            v_p = b.step(q, DT)
        except optik.InfeasibleStepError:
            assert v is None
            continue
        assert v is not None
        solved += 1
        assert np.abs(v - v_p).max() <= 1e-12 * max(1.0, float(np.abs(v).max()))
        _same_last(la, lb)
    assert solved >= 4


@pytest.mark.parametrize("geometry", ["capsules", "exact"])
def test_tracked_run_keeps_the_margin_by_coal(robot, geometry):
    """A path down through the board and in toward the base: exact distances (coal) of the
    C-stepped run never below margin - 1 mm; the run and the screen's decisions at every
    step are the Python step's."""
    sc = scene()
    a, la = make(robot, geometry, sc=sc)
    b, lb = make(robot, geometry, sc=sc)
    python_only(b)
    T0 = robot.fk(QC)
    way = np.array([T0[:3, 3], [0.45, 0.0, 0.15], [0.40, -0.30, 0.40], [0.12, -0.12, 0.35]])
    qa = qb = QC.copy()
    dmin = np.inf
    in_c = 0
    for i in range(len(way) - 1):
        for k in range(60):
            s = 0.5 - 0.5 * np.cos(np.pi * (k + 1) / 60)
            T = T0.copy()
            T[:3, 3] = (1 - s) * way[i] + s * way[i + 1]
            a.tasks[0].target = b.tasks[0].target = T
            v = a._cstep[5](a, qa, DT)
            in_c += v is not None
            if v is None:
                v = a.step(qa, DT)
            qa = qa + DT * v
            qb = qb + DT * b.step(qb, DT)
            # the screen's decision along a smooth run (its certificate kept between steps)
            assert (la.last is None) == (lb.last is None)
            dmin = min(dmin, robot.distances(qa, sc).min_distance)
    assert dmin >= 0.01 - 1e-3
    assert np.abs(qa - qb).max() < 1e-9
    assert in_c >= (180 if geometry == "capsules" else 10)  # (exact: the free steps)


def test_the_collision_step_c_compiles_without_warnings(robot, tmp_path):
    """cstep_screen.c, cstep.c and cstep_rows.c as the build assembles them for a DiffIK with
    a CollisionLimit (its generated header; the CasADi functions stubbed), -Wall -Wextra
    -Werror, Python's, numpy's and DAQP's headers as system headers."""
    import subprocess
    import sysconfig
    from pathlib import Path

    from optik.build import _codegen, compiler

    inc = sysconfig.get_paths()["include"]
    if not (Path(inc) / "Python.h").is_file():
        pytest.skip("no Python headers")
    ik, _ = make(robot)
    col = cstep._collision_parts(ik, ik._fn.function)
    assert col is not None
    box = ik._box_fn.function
    m = ik._cstep[3].shape[0] if ik._cstep[3] is not None else 0
    prefix = f"lint_{col.digest}"
    stub = ["#define casadi_real double", "#define casadi_int long long int"]
    for f in (col.tasks, box):  # what build() generates before the step's C
        n = f.name()
        stub += [f"#define {n}_OPTIK_SZ_IW 4", f"#define {n}_OPTIK_SZ_W 4",
                 f"static int {n}_optik_rm(const casadi_real** in, casadi_real** out, "
                 "casadi_int* iw, casadi_real* w) { (void)in; (void)out; (void)iw; (void)w; "
                 "return 0; }"]
    sig = "PyObject* (*const lint_{0})(PyObject*, PyObject* const*, Py_ssize_t) = {1}_{0};\n"
    text = (_codegen.EXT_PRELUDE + "\n".join(stub) + "\n"
            + cstep._header(prefix, col.tasks, box, m, col.n) + col.header
            + cstep.step_c("cstep_screen.c") + cstep.step_c() + cstep.step_c("cstep_rows.c")
            + "".join(sig.format(x, prefix) for x in ("step", "thin", "batch", "clock",
                                                          "screen")))
    src = tmp_path / "cstep_unit.c"
    src.write_text(text)
    proc = subprocess.run([compiler(), "-O2", "-fPIC", "-pthread", "-Wall", "-Wextra",
                           "-Werror", "-isystem", inc, "-isystem", np.get_include(),
                           "-isystem", str(cstep._VENDOR / "include"), "-c", str(src),
                           "-o", str(tmp_path / "c.o")], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


def _batch_status(ik, Q, T, workers=1):
    """The C batch loop's own status per row (0 solved in C, 1 left to the DiffIK's step),
    or None."""
    cs = ik._cstep
    out = cs[7](ik._args(Q[0], None, DT), Q, 1.0 / DT, ik._Hreg, cs[3], cs[4], 1, T, workers)
    return None if out is None else out[1]


@pytest.mark.parametrize("geometry", ["capsules", pytest.param("exact", marks=pytest.mark.slow)])
def test_step_batch_with_collision_rows_equals_step_on_any_worker_count(robot, geometry):
    """step_batch with a CollisionLimit: the C loop screens every row (each thread its own
    certificates and buffers) and solves the free ones and, with geometry="capsules", the
    near ones (their rows in the QP); row i is ``step`` on row i bit for bit (free and near
    rows), for 1, 2 and 3 workers; ``last`` and the target as they were."""
    ik, lim = make(robot, geometry)
    one, _ = make(robot, geometry)
    qs, rng = states(robot, 400, 11)
    T = [target(robot, q, rng) for q in qs]
    ok = []  # (the rows whose step is feasible: a start in collision may not be)
    for q, t in zip(qs, T, strict=True):
        one.tasks[0].target = t
        try:
            one.step(q, DT)
            ok.append(True)
        except optik.InfeasibleStepError:
            ok.append(False)
    Q = np.ascontiguousarray(qs[ok][:300])
    T = np.ascontiguousarray(np.array(T)[ok][:300])
    st = _batch_status(ik, Q, T)
    near = np.array([screen_of(ik)(q, 0.05)[0] for q in Q])
    assert near.sum() >= 60 and (~near).sum() >= 60, near.sum()
    assert st is not None and not st[~near].any()  # the free rows: in the C loop
    if geometry == "capsules":  # the near rows too, their rows in the QP
        assert (st[near] == 0).mean() >= 0.9, np.bincount(st[near])
    lim.last = "kept"  # (a sentinel: the batch leaves it)
    keep = ik.tasks[0].target
    V = {w: ik.step_batch(Q, DT, targets=T, workers=w) for w in (1, 2, 3)}
    assert lim.last == "kept"
    np.testing.assert_array_equal(ik.tasks[0].target, keep)
    np.testing.assert_array_equal(V[2], V[1])
    np.testing.assert_array_equal(V[3], V[1])
    for i in range(len(Q)):
        one.tasks[0].target = T[i]
        np.testing.assert_array_equal(V[1][i], one.step(Q[i], DT), err_msg=f"row {i}")
    # the same batch again (the threads' certificates kept from the first): the same rows
    np.testing.assert_array_equal(ik.step_batch(Q, DT, targets=T, workers=2), V[1])
    # obstacles moved in place between batches: the certificates start afresh
    one2, l2 = make(robot, geometry)
    l2.scene = scene((0.0, 0.0, 0.3))
    want, rows = [], []
    for i in range(120):
        one2.tasks[0].target = T[i]
        try:
            want.append(one2.step(Q[i], DT))
            rows.append(i)
        except optik.InfeasibleStepError:
            continue
    lim.scene = scene((0.0, 0.0, 0.3))
    got = ik.step_batch(Q[rows], DT, targets=T[rows], workers=1)
    np.testing.assert_array_equal(got, np.array(want))
    assert len(rows) >= 60


def test_track_batch_with_a_scene_keeps_the_margin_by_coal(robot):
    """track_batch of runs down through the board: each run the single track bit for bit,
    1 worker as 2, and the exact distance (coal) of every recorded configuration at least
    margin - 1 mm."""
    sc = scene()
    ik, _ = make(robot, "capsules", sc=sc)
    rng = np.random.default_rng(5)
    N, K = 260, 40
    Q0 = np.clip(QC + rng.normal(0.0, 0.05, (N, robot.dof)), robot.lower, robot.upper)
    T0 = robot.fk_batch(Q0)
    goal = np.array([0.45, 0.0, 0.15]) + rng.uniform(-0.1, 0.1, (N, 3))
    targets = np.repeat(T0[None], K + 1, axis=0)
    for k in range(K + 1):
        s = 0.5 - 0.5 * np.cos(np.pi * k / K)
        targets[k, :, :3, 3] = (1 - s) * T0[:, :3, 3] + s * goal
    r1 = ik.track_batch(Q0, targets, DT)
    r2 = ik.track_batch(Q0, targets, DT, workers=2)
    np.testing.assert_array_equal(r1.q, r2.q)
    for i in (0, 1, N - 1):
        one, _ = make(robot, "capsules", sc=sc)
        tr = one.track(Q0[i], lambda t, i=i: targets[round(t / DT), i], DT, steps=K,
                       feedforward=False)
        np.testing.assert_array_equal(r1.q[i], tr.q, err_msg=f"run {i}")
    near = 0
    for i in range(0, N, 13):
        d = np.array([robot.distances(q, sc).min_distance for q in r1.q[i]])
        assert d.min() >= 0.01 - 1e-3, (i, d.min())
        near += d.min() < 0.05
    assert near >= 5  # (runs that came within the influence distance)


def test_step_batch_reads_its_own_limits_settings(robot):
    """Two DiffIKs of one structure (one compiled step) whose limits differ in influence,
    gain and form: each batch is its own DiffIK's single steps, whichever ran last."""
    a, _ = make(robot, "capsules")
    b, lb = make(robot, "capsules", form="damper", gain=0.3)
    lb.influence = 0.2
    assert a._cstep[5] is not None and a._cstep[5] is b._cstep[5]  # (one library)
    rng = np.random.default_rng(3)
    Q = np.clip(QC + rng.normal(0.0, 0.05, (60, robot.dof)), robot.lower, robot.upper)
    T = np.array([target(robot, q, rng) for q in Q])
    ok = []  # (rows whose step is feasible for both)
    for q, t in zip(Q, T, strict=True):
        try:
            for ik in (a, b):
                ik.tasks[0].target = t
                ik.step(q, DT)
            ok.append(True)
        except optik.InfeasibleStepError:
            ok.append(False)
    Q, T = np.ascontiguousarray(Q[ok]), np.ascontiguousarray(T[ok])
    assert len(Q) >= 30
    Va = a.step_batch(Q, DT, targets=T)
    Vb = b.step_batch(Q, DT, targets=T)
    assert np.abs(Va - Vb).max() > 1e-6  # (the settings matter)
    np.testing.assert_array_equal(a.step_batch(Q, DT, targets=T), Va)
    for ik, V in ((b, Vb), (a, Va)):
        for i in range(len(Q)):
            ik.tasks[0].target = T[i]
            np.testing.assert_array_equal(V[i], ik.step(Q[i], DT), err_msg=f"row {i}")
