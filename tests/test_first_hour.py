"""The first hour of a user who knows Pink, mink, TRAC-IK, the Robotics Toolbox and Drake.

Issue 19: the habits they bring (names at the top level, ``bool(result)``, short reprs,
narrowing limits, named configurations, manipulability, quaternion order, task gains,
editors completing options, honest answers for impossible targets, a logger, a warm-up) and
what optik does about each.
"""

import logging
import math
import os
import pickle
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import optik

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


@pytest.fixture(scope="module")
def ur5():
    return optik.robots.load("ur5")


@pytest.fixture(scope="module")
def panda():
    return optik.robots.load("panda")


# ---------------------------------------------------------------------------- item 8: names
def test_every_class_the_readme_names_bare_is_at_the_top_level():
    """A name the README writes without a module (`InfeasibleStepError`) is `optik.X`."""
    errors = README[README.index("## Errors"):]
    errors = errors[:errors.index("\n## ")]
    named = set(re.findall(r"`([A-Z][A-Za-z]+)`", errors))
    assert {"InfeasibleStepError", "BuildError", "ProblemFileError"} <= named
    for section in ("### Per-step QP differential IK", "## Solving IK"):
        text = README[README.index(section):]
        named |= set(re.findall(r"`([A-Z][A-Za-z]+Task|[A-Z][A-Za-z]+Result)`", text))
    assert {"GradientTask", "ManipulabilityTask", "JointCenteringTask", "TrackResult"} <= named
    missing = sorted(n for n in named if not hasattr(optik, n))
    assert not missing, missing
    for n in named:
        assert n in optik.__all__, n


def test_compare_takes_one_name_as_a_problem():
    report = optik.compare("rrp_polar", n_targets=1)
    assert [p.name for p in report.problems] == ["rrp_polar"]


# ---------------------------------------------------------------------------- item 5
def test_bool_of_a_result_is_its_success(ur5):
    ok = optik.solve(ur5, ur5.fk(ur5.q("ready")))
    far = optik.solve(ur5, [5.0, 0.0, 0.0], method="dls", max_iter=5)
    assert ok.success and bool(ok) is True
    assert not far.success and bool(far) is False
    assert "success=False" in repr(far) and len(repr(far)) < 300


def test_a_report_prints_a_short_summary_with_the_data_one_attribute_away():
    report = optik.compare(["tour"], n_targets=2)
    text = str(report)
    assert text == repr(report) and len(text) < 2000
    assert text.startswith("Report: 1 problem(s), ")
    for s in report.problems[0].solvers:
        if s.available:
            assert s.label in text
    assert ".to_markdown()" in text and len(report.to_markdown()) > len(text)
    assert len(report.records) == 2 * sum(s.available for s in report.problems[0].solvers)


def test_the_results_a_person_prints_are_short(panda):
    q = panda.q("ready")
    T = panda.fk(q)
    ik = optik.DiffIK(panda, [optik.FrameTask(T, gain=10.0)])
    track = ik.track(q, lambda t: (T, np.zeros(6)), 0.01, steps=300)
    assert len(repr(track)) < 400 and "steps=300" in repr(track)
    record = optik.compare("rrp_polar", n_targets=1).records[0]
    assert len(repr(record)) < 1500  # the histories are not printed
    assert len(repr(optik.load_problem("tour"))) < 400


# ---------------------------------------------------------------------------- item 8: limits
def test_with_limits_narrows_a_solve_and_shares_the_compiled_kinematics(panda):
    q = panda.q("ready")
    T = panda.fk(q)
    narrow = panda.with_limits(lower={"joint1": 0.3})
    assert narrow.lower[0] == 0.3 and panda.lower[0] == pytest.approx(-2.8973)
    assert narrow.function("fk") is panda.function("fk")  # nothing recompiled
    np.testing.assert_array_equal(narrow.fk(q), T)
    for method in ("dls", "auto"):
        res = optik.solve(narrow, T, method=method, restarts=20, seed=1)
        assert res.success and res.q[0] >= 0.3 - 1e-12, (method, res)
    assert optik.solve(panda, T, method="dls").success  # the original is untouched
    again = pickle.loads(pickle.dumps(narrow))
    np.testing.assert_array_equal(again.lower, narrow.lower)
    arr = panda.with_limits(upper=panda.upper - 0.1, velocity=panda.velocity_limits / 2)
    np.testing.assert_allclose(arr.upper, panda.upper - 0.1)
    np.testing.assert_allclose(arr.velocity_limits, panda.velocity_limits / 2)


def test_with_limits_refuses_what_makes_no_sense(panda):
    with pytest.raises(optik.InvalidOptionError, match=r"unknown joint 'elbow'.*joint1"):
        panda.with_limits(upper={"elbow": 1.0})
    with pytest.raises(optik.InvalidInputError, match=r"lower limit is above.*joint2"):
        panda.with_limits(lower={"joint2": 2.0}, upper={"joint2": 1.0})
    with pytest.raises(optik.ShapeError):
        panda.with_limits(lower=[0.0, 1.0])
    with pytest.raises(optik.InvalidInputError, match="NaN"):
        panda.with_limits(lower=np.full(7, np.nan))
    with pytest.raises(optik.InvalidInputError, match="velocity"):
        panda.with_limits(velocity={"joint1": 0.0})


# ---------------------------------------------------------------------------- configurations
@pytest.mark.parametrize("name", optik.robots.names())
def test_every_built_in_robot_has_a_ready_configuration_away_from_singularities(name):
    # CasADi's VM: the same Jacobians bit for bit, and no library compiled for each robot
    robot = optik.robots.load(name, compile=False)
    confs = robot.configurations
    assert {"zero", "middle", "ready"} <= set(confs)
    ready = robot.q("ready")
    assert robot.within_limits(ready)
    Js = robot.jacobian(robot.random_configurations(100, rng=0))
    rank = max(np.linalg.matrix_rank(J, tol=1e-8) for J in Js)
    typical = np.median([np.linalg.svd(J, compute_uv=False)[rank - 1] for J in Js])
    sigma = np.linalg.svd(robot.jacobian(ready), compute_uv=False)[rank - 1]
    assert sigma > 0.3 * typical, (sigma, typical)
    np.testing.assert_array_equal(confs["zero"], np.zeros(robot.dof))


def test_named_configurations_can_be_added_and_travel_with_the_robot(ur5):
    robot = optik.robots.load("ur5")
    robot.add_configuration("home", [0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    assert robot.q("home")[1] == -1.57
    assert pickle.loads(pickle.dumps(robot)).q("home")[1] == -1.57
    assert robot.with_limits(upper={"joint1": 1.0}).q("home")[1] == -1.57
    with pytest.raises(optik.InvalidOptionError, match=r"no configuration 'qr'.*'ready'"):
        robot.q("qr")
    with pytest.raises(optik.InvalidInputError):
        robot.add_configuration("zero", np.ones(6))
    with pytest.raises(optik.ShapeError):
        robot.add_configuration("bad", [1.0])
    # "middle" follows the limits
    assert robot.with_limits(lower={"joint1": 0.0}, upper={"joint1": 1.0}).q("middle")[0] == 0.5


# ---------------------------------------------------------------------------- manipulability
def test_manipulability_is_yoshikawas_measure(panda, ur5):
    q = panda.q("ready")
    J = panda.jacobian(q)
    assert panda.manipulability(q) == pytest.approx(math.sqrt(np.linalg.det(J @ J.T)))
    assert panda.manipulability(q, rows="position") == pytest.approx(
        math.sqrt(np.linalg.det(J[:3] @ J[:3].T)))
    assert ur5.manipulability(np.zeros(6)) < 1e-12  # a UR's zero is singular
    qs = panda.random_configurations(5, rng=0)
    np.testing.assert_allclose(panda.manipulability(qs),
                               [panda.manipulability(x) for x in qs])
    planar = optik.robots.load("planar2r")
    assert planar.manipulability([0.0, 1.0]) == 0.0  # six rows, two joints
    assert planar.manipulability([0.0, 1.0], rows="planar") == 0.0  # three rows, two joints
    assert planar.manipulability([0.0, 1.0], rows="position") == 0.0
    J2 = planar.jacobian([0.0, 1.0])[:2]
    assert abs(np.linalg.det(J2)) == pytest.approx(math.sin(1.0))
    with pytest.raises(optik.InvalidOptionError, match="rows must be one of"):
        panda.manipulability(q, rows="trans")


# ---------------------------------------------------------------------------- item 9
def test_the_reach_bound_holds_and_is_tight_for_a_planar_arm(ur5, panda):
    assert optik.robots.load("planar2r", l1=1.0, l2=0.8).reach() == pytest.approx(1.8)
    for robot in (ur5, panda, optik.robots.load("rrp_polar")):
        qs = robot.random_configurations(2000, rng=3)
        far = np.linalg.norm(robot.fk_batch(qs)[:, :3, 3], axis=1).max()
        assert far <= robot.reach() + 1e-12
    assert ur5.reach() < 1.3
    rrp = optik.robots.load("rrp_polar")
    assert rrp.reach() == math.inf  # an unlimited prismatic joint


@pytest.mark.parametrize("method", ["newton", "dls", "transpose", "hybrid", "qp", "nlp"])
def test_a_target_beyond_reach_is_unreachable_for_every_method(ur5, method):
    res = optik.solve(ur5, [5.0, 0.0, 0.0], method=method)
    assert res.status == optik.Status.UNREACHABLE and not res
    assert res.info["reach"] == pytest.approx(ur5.reach())
    assert res.info["target_distance"] == pytest.approx(5.0)
    assert res.info["run_status"] in ("max_iterations", "stalled", "timeout")
    assert "beyond the reach" in res.message and np.isfinite(res.q).all()


def test_the_reach_proof_says_nothing_it_cannot_prove(ur5):
    from optik.solvers.reach import beyond_reach

    T = np.eye(4)
    T[:3, 3] = [5.0, 0.0, 0.0]
    # the position not constrained: orientation only
    res = optik.solve(ur5, T, method="dls", task="orientation")
    assert res.status != optik.Status.UNREACHABLE
    # x not constrained: (0, 0) of (y, z) is within reach
    res = optik.solve(ur5, [5.0, 0.0, 0.3], method="dls", weights=[0.0, 1.0, 1.0])
    assert res.status != optik.Status.UNREACHABLE or res.info.get("reach") is None
    assert beyond_reach(ur5, [5.0, 0.0, 0.0]) == pytest.approx(5.0 - ur5.reach())
    assert beyond_reach(ur5, [0.5, 0.0, 0.0]) < 0
    assert beyond_reach(ur5, [5.0, 0.0, 0.0], axes=[False, True, True]) < 0
    # just within the bound plus the tolerance: no proof
    edge = optik.robots.load("planar2r")
    res = optik.solve(edge, [2.0 + 1e-7, 0.0], method="dls", max_iter=3)
    assert res.status != optik.Status.UNREACHABLE or res.info.get("reach") is None


# ---------------------------------------------------------------------------- conventions
def test_quaternion_order_converts_to_and_from_scipy_and_ros(panda):
    from scipy.spatial.transform import Rotation

    from optik.conventions import pose_from_xyzw, pose_to_xyzw, quat_to_wxyz, quat_to_xyzw
    from optik.spatial import quat_from_matrix

    T = panda.fk(panda.q("ready"))
    xyzw = Rotation.from_matrix(T[:3, :3]).as_quat()  # scipy: scalar last
    wxyz = quat_to_wxyz(xyzw)
    ours = quat_from_matrix(T[:3, :3])
    np.testing.assert_allclose(wxyz * np.sign(wxyz[0]), ours, atol=1e-12)
    np.testing.assert_allclose(quat_to_xyzw(ours), xyzw * np.sign(xyzw[3]), atol=1e-12)
    np.testing.assert_allclose(pose_from_xyzw(T[:3, 3], xyzw), T, atol=1e-12)
    p, q = pose_to_xyzw(T)
    np.testing.assert_allclose(p, T[:3, 3])
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), T[:3, :3], atol=1e-12)
    batch = quat_to_wxyz(np.tile(xyzw, (5, 1)))
    assert batch.shape == (5, 4)
    with pytest.raises(optik.ShapeError):
        quat_to_wxyz([1.0, 0.0, 0.0])
    with pytest.raises(optik.InvalidInputError, match="nonzero"):
        pose_from_xyzw([0, 0, 0], [0, 0, 0, 0])
    assert "(w, x, y, z)" in README and "(x, y, z, w)" in README


def test_pinks_per_step_gain_is_optiks_gain_times_dt(panda):
    """Pink / mink `gain=alpha` corrects alpha of the error per step: optik's K = alpha / dt."""
    from optik.conventions import gain_from_per_step, per_step_from_gain

    dt, alpha = 0.01, 0.5
    assert gain_from_per_step(alpha, dt) == pytest.approx(50.0)
    assert per_step_from_gain(50.0, dt) == pytest.approx(alpha)
    q = panda.q("ready")
    target = panda.fk(q)
    target[:3, 3] += [1e-3, -2e-3, 1e-3]
    task = optik.FrameTask(target, gain=gain_from_per_step(alpha, dt))
    ik = optik.DiffIK(panda, [task], limits=[])
    q1 = q + dt * ik.step(q, dt)
    before = np.linalg.norm(target[:3, 3] - panda.fk(q)[:3, 3])
    after = np.linalg.norm(target[:3, 3] - panda.fk(q1)[:3, 3])
    assert after / before == pytest.approx(1 - alpha, abs=0.01)
    with pytest.raises(optik.InvalidInputError):
        gain_from_per_step(1.5, dt)
    assert "gain_from_per_step" in README


# ---------------------------------------------------------------------------- typed options
def test_the_typed_options_of_each_method_are_its_options():
    from optik.solvers import method_names
    from optik.solvers.option_types import BY_METHOD

    assert set(BY_METHOD) == set(method_names())
    for m, td in BY_METHOD.items():
        keys = set(td.__required_keys__) | set(td.__optional_keys__)
        assert keys == set(optik.method_options(m)), m


# ---------------------------------------------------------------------------- item 10
def test_the_optik_logger_reports_compiles(caplog):
    from optik import _log

    assert any(isinstance(h, logging.NullHandler) for h in logging.getLogger("optik").handlers)
    with caplog.at_level(logging.DEBUG, logger="optik"):
        _log.compiled("optik_demo_fk", 1.25, path="/tmp/x.so")
        _log.compiled("optik_demo_fk", 0.002, cached=True)
        _log.long_build("symbolic model of 'big'", 3.0)
    recs = [(r.name, r.levelname, r.getMessage()) for r in caplog.records]
    assert ("optik.build", "INFO", "compiled optik_demo_fk in 1.25 s (/tmp/x.so)") in recs
    assert any(lvl == "DEBUG" and "from the cache" in msg for _, lvl, msg in recs)
    assert any(lvl == "INFO" and "took 3.00 s" in msg for _, lvl, msg in recs)


def test_warm_up_pays_the_first_call_before_timing(panda):
    t = panda.warmup()
    assert t >= 0.0
    took = optik.warmup(panda, methods=("dls",))
    assert set(took) == {"kinematics", "dls"}
    with pytest.raises(optik.InvalidInputError, match="sequence"):
        optik.warmup(panda, methods="dls")


# ---------------------------------------------------------------------------- item 12
def _import_optik(extra_path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(extra_path), str(ROOT)]))
    return subprocess.run([sys.executable, "-W", "always", "-c", "import optik"],
                          capture_output=True, text=True, env=env, timeout=120)


def _installed(site: Path, name: str, version: str, summary: str) -> None:
    """The metadata pip leaves for an installed distribution, in the folder ``site``."""
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n"
                                   f"Summary: {summary}\n")


def test_import_warns_when_another_optik_is_installed(tmp_path):
    r = _import_optik(tmp_path)
    assert "ImportNameClashWarning" not in r.stderr, r.stderr
    _installed(tmp_path, "optik-py", "0.5.0",
               "An optimizing IK solver based on the Lie group of rigid transforms SE(3)")
    r = _import_optik(tmp_path)
    assert r.returncode == 0, r.stderr
    assert "ImportNameClashWarning" in r.stderr and "optik-py 0.5.0" in r.stderr
    assert "separate virtual environments" in r.stderr


def test_import_warns_about_the_2006_optik_but_not_about_this_project(tmp_path):
    old, ours = tmp_path / "old", tmp_path / "ours"
    old.mkdir()
    ours.mkdir()
    _installed(old, "Optik", "1.5", "Powerful, flexible, easy-to-use, command-line parsing "
               "library")
    r = _import_optik(old)
    assert "ImportNameClashWarning" in r.stderr and "Optik 1.5" in r.stderr
    _installed(ours, "optik", "0.1.0", "Constrained inverse kinematics of robot manipulators, "
               "posed as optimization, on one CasADi model")
    r = _import_optik(ours)  # this project under its old distribution name
    assert "ImportNameClashWarning" not in r.stderr, r.stderr


def test_the_distribution_name_is_not_the_import_name_someone_else_owns():
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert data["project"]["name"] == "optik-ik"
    assert "pip install optik-ik" in README and "optik-py" in README
    assert all("optik-ik[" in x for x in data["project"]["optional-dependencies"]["all"])


# ---------------------------------------------------------------------------- item 4
def _figure_texts(monkeypatch):
    """Record, for every figure saved, its file name, axes labels, titles and texts."""
    from optik.problems import figures

    seen: dict[str, dict] = {}
    original = figures._finish

    def spy(fig, out, filename, plt, **kw):
        axes = [a for a in fig.axes if a.get_visible()]
        seen[filename] = {
            "xlabels": [a.get_xlabel() for a in axes],
            "titles": [a.get_title() for a in axes],
            "texts": [t.get_text() for a in axes for t in a.texts]
            + [t.get_text() for t in fig.texts],
            "lines": [len(a.lines) + len(a.images) for a in axes],
            "notes": list(kw.get("notes", ())),
            "legend": kw.get("legend"),
        }
        path = original(fig, out, filename, plt, **kw)
        seen[filename]["size"] = _png_size(path)
        return path

    monkeypatch.setattr(figures, "_finish", spy)
    return seen


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()[16:24]
    return int.from_bytes(data[:4], "big"), int.from_bytes(data[4:], "big")


def test_figures_read_as_a_person_would(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    seen = _figure_texts(monkeypatch)
    report = optik.compare(["tour", "planar2r", "online_newton", "constrained"],
                           n_targets=2, max_steps=20)
    notes: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no matplotlib warning leaks
        from optik.problems.figures import save_figures

        save_figures(report.problems, report.records, report.basins, tmp_path,
                     note=notes.append)
    for name, fig in seen.items():
        w, h = fig["size"]
        assert w <= 1700 and w / h <= 3.2, (name, w, h)  # no strips
        for lines, texts in zip(fig["lines"], fig["titles"], strict=True):
            assert lines or texts  # (checked below: an empty panel says why)
        if not all(fig["lines"]):
            assert any("no " in t for t in fig["texts"]), name
    # x axes say what they count
    assert all("iteration" in x for x in seen["tour_error.png"]["xlabels"])
    assert all(x == "control step k" for x in seen["online_newton_joints.png"]["xlabels"])
    assert "time [s]" in seen["online_newton_tracking.png"]["xlabels"][0]
    # solvers without history or without success are named, not dropped silently
    tour_notes = " ".join(seen["tour_error.png"]["notes"])
    for label in ("closed form", "default (auto)", "nlp (sqpmethod)"):
        assert label in tour_notes
    assert "0 % solved" in " ".join(seen["tour_success_time.png"]["notes"])
    # the basins have a colour legend naming each solution
    _, names = seen["planar2r_basins.png"]["legend"]
    assert any(n.startswith("solution 1: q = (") for n in names)
    assert any("no convergence" in n for n in names) and any("stuck" in n for n in names)
    # titles fit: no line longer than the panel holds
    for fig in seen.values():
        for t in fig["titles"]:
            assert all(len(line) <= 60 for line in t.splitlines()), t


def test_a_problem_whose_solvers_keep_no_history_says_so(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    f = tmp_path / "p.toml"
    f.write_text('[robot]\nname = "ur5"\n[targets]\nrandom = 2\n[[solvers]]\nmethod = "auto"\n'
                 '[[solvers]]\nmethod = "analytic"\n')
    report = optik.compare([str(f)])
    notes: list[str] = []
    from optik.problems.figures import save_figures

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = save_figures(report.problems, report.records, report.basins, tmp_path,
                             note=notes.append)
    assert [p.name for p in paths] == ["p_success_time.png"]
    assert notes and "no solver kept an iteration history" in notes[0]


def test_a_budget_cut_solve_beyond_reach_says_unreachable_and_keeps_the_cut(ur5):
    T = np.eye(4)
    T[:3, 3] = [5.0, 0.0, 0.0]
    res = optik.solve(ur5, T, method="transpose", alpha=1e-9, tol_q=0.0, max_iter=2_000_000,
                      timeout=0.05)
    assert res.status == optik.Status.UNREACHABLE and res.info["run_status"] == "timeout"


def test_the_reach_rule_for_solvers_that_know_only_the_position(ur5):
    """The hook the compiled `lm` loop calls (optik.solvers.reach.settle_unreachable_at)."""
    from optik.solvers.reach import settle_unreachable_at

    res = optik.solve(ur5, [5.0, 0.0, 0.0], method="lm")
    settle_unreachable_at(ur5, res, [5.0, 0.0, 0.0], frame=None, tol=1e-6)
    assert res.status == optik.Status.UNREACHABLE and res.info["run_status"] in (
        "max_iterations", "timeout", "unreachable")
    ok = optik.solve(ur5, ur5.fk(ur5.q("ready")), method="lm")
    assert settle_unreachable_at(ur5, ok, [5.0, 0.0, 0.0], frame=None, tol=1e-6).success


def test_a_batch_result_prints_a_summary_not_its_arrays():
    robot = optik.robots.load("panda")
    b = optik.solve_batch(robot, robot.fk(robot.random_configurations(100, rng=0)))
    text = repr(b)
    assert len(text) < 200 and "n=100" in text and "success=" in text and "converged" in text
    assert b.q.shape == (100, 7)  # the data stays one attribute away
