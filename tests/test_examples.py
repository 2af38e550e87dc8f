"""Smoke tests of the case-study scripts in examples/, plus a few checks of what they compute."""

import math
import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(p.stem for p in EXAMPLES.glob("[0-9][0-9]_*.py"))


def test_scripts_found():
    assert SCRIPTS == ["01_rrp_polar", "02_planar2r_basins", "03_planar2r_body_twist",
                       "04_ur10_closed_form", "05_panda_compare", "06_panda_circle_diffik",
                       "07_planar20_redundancy", "08_priorities",
                       "09_planar5_jacobian_steps", "10_clik_schemes",
                       "11_online_newton_compare", "12_constrained_reach",
                       "13_one_pose_every_method", "14_closed_forms_notes",
                       "15_weighted_min_norm", "16_rrp_gain_and_hybrid",
                       "17_clik_orientation_errors", "18_diffik_collision", "20_reachability",
                       "21_viewer"]

#: Scripts that draw no figure: the viewer serves a page instead (its test: test_viewer.py).
NO_FIGURES = {"21_viewer"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Run a script's main(["--quick", "--out", tmp]) in-process, once per module."""
    cache = {}
    sys.path.insert(0, str(EXAMPLES))
    try:
        def _run(stem):
            if stem not in cache:
                out = tmp_path_factory.mktemp(stem)
                ns = runpy.run_path(str(EXAMPLES / f"{stem}.py"), run_name=f"example_{stem}")
                cache[stem] = (ns["main"](["--quick", "--out", str(out)]), out)
            return cache[stem]

        yield _run
    finally:
        sys.path.remove(str(EXAMPLES))


def _check_figures(result, out):
    figs = result["figures"]
    assert figs
    for f in figs:
        f = Path(f)
        assert f.parent == out and f.suffix == ".png"
        assert f.is_file() and f.stat().st_size > 1000


#: Scripts whose command line is run in the default test run; every script's main() runs there
#: in-process (the tests below), so the command line of the others (the same main() behind an
#: argument parser) runs with OPTIK_SLOW=1, saving ~2 minutes of repeated solving. The command
#: lines of 01 (its full run) and 02 are examples/README.md's: tests/test_readme.py runs them.
COMMAND_LINE_SAMPLE = {"08_priorities", "15_weighted_min_norm"}
README_COMMANDS = {"01_rrp_polar", "02_planar2r_basins"}


def test_the_readme_runs_the_command_lines_left_out_here():
    text = (EXAMPLES / "README.md").read_text()
    for stem in README_COMMANDS:
        assert f"python3 examples/{stem}.py" in text, stem


def _in_process_tested() -> set[str]:
    text = Path(__file__).read_text()
    return {stem for stem in SCRIPTS if f'run("{stem}")' in text}


@pytest.mark.parametrize("stem", [
    s if s in COMMAND_LINE_SAMPLE or s not in _in_process_tested() | README_COMMANDS
    else pytest.param(s, marks=pytest.mark.slow) for s in SCRIPTS])
def test_command_line(stem, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(EXAMPLES / f"{stem}.py"), "--quick", "--out",
                           str(tmp_path)], capture_output=True, text=True, env=env,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    pngs = list(tmp_path.glob("*.png"))
    assert (pngs or stem in NO_FIGURES) and all(p.stat().st_size > 1000 for p in pngs)
    assert "----" in proc.stdout  # a table was printed


def test_rrp_polar(run):
    res, out = run("01_rrp_polar")
    _check_figures(res, out)
    assert len(res["figures"]) == 3
    analytic = {a["id"]: a for a in res["analytic"]}
    assert all(a["position_error"] < 1e-12 for a in analytic.values())
    assert sum(a["q"][2] > 0 for a in analytic.values()) == 2  # the two physical solutions
    r = res["results"]
    for name in ("Newton J^-1 (no check)", "Newton + check"):
        reg = r["regular", name, 15]
        assert reg["status"] == "converged" and reg["solution"] in analytic
        assert reg["position_error"] <= 1e-5 and reg["iterations"] == 5  # the notes' 5
    # test 2: the textbook J^-1 step explodes at k = 0 (det J ~ 1e-16), with the evidence
    t2 = r["singular", "Newton J^-1 (no check)", 15]
    assert t2["status"] == "diverged" and t2["info"]["diverged_at"] == 0
    assert t2["info"]["rejected_step_norm"] > 1e15 and t2["info"]["det"] < 1e-15
    # test 3: J^-1 does not exist (det J = 0): singular at k = 0, never NaN
    t3 = r["doubly singular", "Newton J^-1 (no check)", 15]
    assert t3["status"] == "singular" and t3["iterations"] == 0
    assert t3["info"]["det"] == 0.0 and t3["info"]["step_norm"] == math.inf
    assert np.isfinite(t3["q"]).all()
    for start in ("singular", "doubly singular"):
        assert r[start, "Newton + check", 15]["status"] == "singular"
        assert r[start, "Newton + check", 15]["iterations"] == 0
    # alpha = 1 cycles (also with 100 iterations); alpha = 0.7 converges from the regular start
    assert r["regular", "gradient a=1", 100]["status"] == "max_iterations"
    assert r["regular", "gradient a=0.7", 15]["status"] == "converged"
    assert r["regular", "gradient a=0.7", 15]["iterations"] == 11  # the notes' 11
    assert r["doubly singular", "gradient a=0.7", 100]["iterations"] == 19  # the notes' 19
    assert r["singular", "gradient a=0.7", 15]["status"] == "stalled"
    # "it never diverges" holds for a small step only: 0.7 < 2 / lambda_max = 0.889 < 1 < 5
    assert 0.7 < res["alpha_max"] < 1.0
    for start in ("regular", "singular", "doubly singular"):
        assert r[start, "gradient a=5", 100 if start == "regular" else 15]["status"] == \
            "diverged"


def test_planar2r_basins(run):
    res, out = run("02_planar2r_basins")
    _check_figures(res, out)
    assert res["n"] == 8 and sorted(res["labels"]) == ["elbow down", "elbow up"]
    for name, fr in res["fractions"].items():
        assert math.isclose(sum(fr.values()), 1.0), name
        assert res["maps"][name].shape == (8, 8)
    newton, grad = res["fractions"].values()
    assert newton["elbow up"] > 0 and newton["elbow down"] > 0
    assert grad["elbow up"] + grad["elbow down"] >= 0.9
    # the starts on the folded line q2 = +-pi (rows 0 and -1) make Newton blow up: stuck
    m = res["maps"]["Newton"]
    assert np.all(m[0] == 2) and np.all(m[-1] == 2)
    # the error surface: the gradient stuck at the saddle (pi/4, 0), escaping from beside it
    sf = res["surface"]
    stuck, beside = sf["paths"]["stuck (pi/4, 0)"], sf["paths"]["beside it (pi/4 + 0.01, 0)"]
    assert stuck["status"] == "stalled" and stuck["saddle"] and stuck["error"] > 0.5
    assert beside["status"] == "converged" and beside["iterations"] > 50  # slowly
    assert all(s["gradient"] < 1e-12 and s["H"] > 0.1 for s in sf["stationary"])
    assert len(res["figures"]) == 2


def test_planar2r_body_twist(run):
    res, out = run("03_planar2r_body_twist")
    _check_figures(res, out)
    assert res["status"] == "converged" and res["iterations"] == 3
    its = res["iterates"]
    # Lynch & Park's table: (34.23, 79.18) deg, (29.98, 90.22) deg, (30.00, 90.00) deg
    np.testing.assert_allclose(its[1]["theta_deg"], [34.23, 79.18], atol=0.01)
    np.testing.assert_allclose(its[2]["theta_deg"], [29.98, 90.22], atol=0.01)
    np.testing.assert_allclose(res["q"], np.radians([30, 90]), atol=1e-5)
    assert res["position_error"] < 1e-6 and res["orientation_error"] < 1e-6
    assert math.isclose(its[0]["w_norm"], math.pi / 2, rel_tol=1e-9)


def test_ur10_closed_form(run):
    res, out = run("04_ur10_closed_form")
    _check_figures(res, out)
    sols = res["closed_form"]
    assert len(sols) == 8 and len({s["label"] for s in sols}) == 8
    for s in sols:
        assert s["position_error"] < 1e-9 and s["orientation_error"] < 1e-9, s["label"]
        assert s["distance"] < 1e-4 and s["same_label"], s  # the notes' row, the notes' name
    assert res["matched"] == 8 and res["unmatched"] == 0
    sp = res["spread"]  # the notes' table is on the manual's DH table
    assert sp["ur10_manual"] < 5e-5 < 5e-4 < sp["ur10"] < sp["ur10e"]


def test_panda_compare(run):
    res, out = run("05_panda_compare")
    _check_figures(res, out)
    st = res["stats"]
    assert res["n"] == 10 and len(st) == 8
    for name, s in st.items():
        assert 0 <= s["success_rate"] <= s["reached_rate"] <= 1, name
        assert s["disagreements"] == 0, name  # solver's success flag == independent FK check
    assert st["dls, restarts=5"]["success_rate"] >= st["dls (adaptive damping)"]["success_rate"]
    assert st["dls, clamp_limits, restarts=5"]["success_rate"] >= 0.9
    assert st["newton"]["median_iterations"] < st["transpose (alpha 0.5, Armijo)"][
        "median_iterations"]


def test_panda_circle_diffik(run):
    res, out = run("06_panda_circle_diffik")
    _check_figures(res, out)
    lo = res["bounds"][0]
    for dt, r in res["runs"].items():
        qj = r.q[:, res["joint"]]
        assert qj.min() >= lo - 1e-9  # the narrowed bound holds ...
        assert np.sum(qj - lo < 1e-3) > 5  # ... and is active
        assert r.position_error.max() < (3e-3 if dt > 0.01 else 1e-4), dt
        assert set(r.step_status) == {"optimal"}


def test_planar20_redundancy(run):
    res, out = run("07_planar20_redundancy")
    _check_figures(res, out)
    r = res["runs"]
    none, weighted, strict = (r[k] for k in ("no objective", "posture, weighted",
                                             "posture, priority 1"))
    # the posture objective uses the redundancy: far closer to q_ref than without it
    assert strict["posture_distance"][-1] < 0.2 * none["posture_distance"][-1]
    assert weighted["posture_distance"][-1] < 0.2 * none["posture_distance"][-1]
    # weighting trades tip accuracy for it; strict priority far less
    assert strict["tip_error"][5:].max() < weighted["tip_error"][5:].max()


def test_priorities(run):
    res, out = run("08_priorities")
    _check_figures(res, out)
    r = res["runs"]
    assert res["primary_velocity_change"] < 1e-8
    assert r["strict"]["primary_error"].max() < 0.1 * r["weighted"]["primary_error"].max()
    assert r["weighted"]["posture_distance"][-1] < r["strict"]["posture_distance"][-1]
def test_planar5_jacobian_steps(run):
    res, out = run("09_planar5_jacobian_steps")
    _check_figures(res, out)
    assert len(res["figures"]) == 4
    runs = res["runs"]
    cons, aggr = runs["transpose gamma=0.5"], runs["transpose gamma=2"]
    pinv = runs["pinv alpha=0.5"]
    assert cons["status"] == "reached" and cons["increases"] == 0 and cons["error"] <= 1e-6
    assert aggr["status"] != "reached" and aggr["increases"] > 100  # too large a step oscillates
    assert 2.0 * res["lambda_max"] > 2 > 0.5 * res["lambda_max"]  # the linear step bound
    assert pinv["status"] == "reached" and pinv["iterations"] * 5 < cons["iterations"]  # slow
    assert pinv["path"] / pinv["chord"] < cons["path"] / cons["chord"]  # straighter in q
    assert pinv["path"] / pinv["chord"] < 1.05
    assert res["cost"]["J^T e (transpose)"] < res["cost"]["J^T (J J^T)^-1 e (right pinv)"]
    drift = res["loop"]["pinv alpha=0.5"]["drift"]  # not conservative: drift per loop
    assert res["loop"]["pinv alpha=0.5"]["all_reached"]
    assert drift[0] > 1e-3 and all(np.diff(drift) > 0)
    for p in res["pinv"].values():
        assert p["max_diff_numpy"] < 1e-12
    assert res["pinv"]["tall (2R, x-y-phi)"]["JpJ_identity"]
    assert not res["pinv"]["tall (2R, x-y-phi)"]["JJp_identity"]
    assert res["pinv"]["wide (5-link, x-y)"]["JJp_identity"]
    # the shortest path holds for the short step only: alpha = 1 is longer than the transpose
    full = runs["pinv alpha=1"]
    assert full["path"] / full["chord"] > cons["path"] / cons["chord"] > 1.1
    # the registry's transpose and newton (inverse='pinv', gamma) take the same iterates
    for name, v in res["same"].items():
        assert v["max_diff"] < 1e-12, name
    assert res["same"]["pinv alpha=0.5"]["iterations"] == pinv["iterations"] == 19
    # gamma = 2 oscillates toward A, but goes monotonically to C from the same start
    ag = res["aggressive"]
    assert ag["A"]["increases"] > 100 and ag["C"]["monotone"] and ag["C"]["status"] == "reached"


def test_clik_schemes(run):
    res, out = run("10_clik_schemes")
    _check_figures(res, out)
    tr = res["track"]
    ff, ff2 = tr["pinv + feed-forward, K=20"], tr["pinv + feed-forward, K=20, T/2"]
    noff = tr["pinv, no feed-forward, K=20"]
    assert 1.8 < ff["steady_max"] / ff2["steady_max"] < 2.2  # O(T) with the feed-forward
    assert abs(noff["steady_max"] - res["speed"] / res["K"]) < 0.05 * noff["steady_max"]
    assert tr["pinv + ff + null-space posture"]["drift"] < 1e-3 < ff["drift"]
    st = res["stability"]
    assert not st["pinv K=-2"]["continuous"] and not st["pinv K=-2"]["decays"]
    assert st["pinv K=20"]["decays"] and st["pinv K=20"]["discrete"]
    assert st["pinv K=[[5, 20], [0, 5]]"]["continuous"] and st["pinv K=[[5, 20], [0, 5]]"][
        "decays"]
    k250 = st["pinv K=250 (T K > 2)"]
    assert k250["continuous"] and not k250["discrete"] and k250["status"] == "diverged"
    assert not st["transpose P=diag(50, -5)"]["continuous"]
    assert not st["transpose P=diag(50, -5)"]["decays"]
    stuck = res["stuck"]
    s = stuck["transpose P=10 [[1, .3], [.3, .4]]"]
    assert s["pd"] and s["status"] == "stuck" and s["measure0"] < 1e-12
    assert abs(s["final_error"] - 1.0) < 1e-9
    assert stuck["transpose P=10 I"]["status"] == "reached"
    lr = stuck["long run"]
    assert lr["left_at"] is not None  # an unstable equilibrium
    # the error visibly leaves its stuck value later than the ratio passes 1e-6
    assert lr["error_leaves_at"] is not None and lr["error_leaves_at"] > lr["left_at"] + 100


def test_online_newton_compare(run):
    res, out = run("11_online_newton_compare")
    _check_figures(res, out)
    it4 = res["iterations"][4.0]
    assert it4["max"] <= 2 and it4["converged"] and it4["error_2"] < 1e-6
    assert it4["error_1"] > 10 * it4["error_2"]  # one iteration is not enough at 1e-6
    f = res["fails"]
    assert f["2R line 2 cm from the base"]["failed_2"] > 0
    assert f["2R line 2 cm from the base"]["max_iterations"] > 2
    assert f["Panda turn past joint 1's limit"]["min_margin_2"] < 0
    clamp = f["same, iterates clamped to the limits"]
    assert clamp["min_margin_2"] >= 0 and clamp["failed_2"] > 10
    c = res["compare"]
    newton = c["Panda circle (4 s) | on-line Newton (2 it.)"]
    pinv = c["Panda circle (4 s) | CLIK pinv + ff (K=10)"]
    assert newton["max_position_error"] < 1e-6 < pinv["max_position_error"] < 1e-3
    assert all(v["steps"] > 0 and v["median_step_time"] > 0 for v in c.values())
    # tracking is judged on the whole run: the 2R line's Newton ends "reached" but is not
    line = c["2R line 2 cm from the base | on-line Newton (2 it.)"]
    assert line["status"] == "reached" and not line["tracked"]
    assert line["max_position_error"] > 1e-2
    assert newton["tracked"] and pinv["tracked"]
    assert not c["Panda circle (4 s) | CLIK transpose (P=7.4)"]["tracked"]
    for k, v in c.items():
        assert v["tracked"] == (v["max_position_error"] <= 1e-3
                                and v["max_orientation_error"] <= 1e-3), k
    # the QP repeats the pseudo-inverse here (no active limit): said in the figure
    assert c["Panda circle (4 s) | QP (DiffIK, K=10)"]["same_as"] == "CLIK pinv + ff (K=10)"
    assert any("QP" in k for k in c) == res["diffik"]


def test_constrained_reach(run):
    import optik
    from optik.constraints import KeepOut

    res, out = run("12_constrained_reach")
    _check_figures(res, out)
    robot = optik.robots.load("panda")
    c, r = res["sphere"]
    free, kept = res["box + cone"], res["box + cone + keep-out"]
    assert free["met"] and kept["met"]  # box and cone by FK (the script's check)
    assert free["clearance"] < 0  # the sphere sits on the free answer's elbow
    assert kept["clearance"] >= -1e-6 and kept["result"].success
    # independently of the script: FK of link 4 outside the sphere, the tip pointing down
    q = kept["result"].q
    assert np.linalg.norm(robot.fk(q, "link4")[:3, 3] - c) >= r - 1e-6
    assert robot.fk(q)[2, 2] <= -math.cos(math.radians(10)) + 1e-6
    assert KeepOut(c, r, points=[("link4", (0, 0, 0))]).violation(robot, q) <= 1e-6


def test_one_pose_every_method(run):
    import optik

    res, out = run("13_one_pose_every_method")
    _check_figures(res, out)
    r = res["results"]
    runnable = {m for m in optik.solvers.method_names()
                if optik.solvers.get(m).unavailable() is None}  # lm needs a C compiler
    expected = {"newton", "dls", "transpose", "hybrid", "analytic", "lm", "auto", "nlp"}
    assert expected & runnable <= set(r)
    robot = optik.robots.load("ur10")
    T = robot.fk(np.array([0.4, -1.1, 1.3, -0.6, 1.0, 0.2]))
    for m in sorted({"newton", "dls", "analytic", "lm", "nlp"} & runnable):
        assert r[m]["reached"] and r[m]["claimed"], m
        Tq = robot.fk(r[m]["q"])  # re-checked here
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6, m
    for v in r.values():  # no method claims a success the FK check rejects
        assert v["reached"] or not v["claimed"]


def test_closed_forms_notes(run):
    res, out = run("14_closed_forms_notes")
    _check_figures(res, out)
    el = res["elbow"]
    assert len(el) == 8 and all(v["distance"] < 1e-9 and v["fk_error"] < 1e-9
                                for v in el.values())
    # the notes' right arm: optik's "shoulder left" on their drawing (d_notes > 0) ...
    assert el[-0.2, "right arm, theta3 > 0"]["label"].startswith("shoulder left")
    assert el[0.2, "right arm, theta3 > 0"]["label"].startswith("shoulder right")  # ... not here
    pu = res["puma"]
    first, second, printed = pu.values()
    assert first["solutions"] == second["solutions"] == 4
    assert first["sides"] == ["shoulder right"] and second["sides"] == ["shoulder left"]
    assert printed["solutions"] == 0 and printed["nearest"] > 0.1
    rx = res["rexarm"]
    assert all(v["distance"] < 1e-9 for v in rx.values())
    assert rx["elbow up (theta3 >= 0)"]["label"].endswith("elbow up")  # wrist in front


def test_weighted_min_norm(run):
    res, out = run("15_weighted_min_norm")
    _check_figures(res, out)
    eye, heavy = res["runs"]["W = I"], res["runs"]["W = diag(100, 100, 1, 1, 1)"]
    assert eye["formula_gap"] < 1e-9 and heavy["formula_gap"] < 1e-9  # the notes' formula
    assert heavy["share_12"] < 0.1 < 0.3 < eye["share_12"]  # the motion leaves joints 1-2
    assert heavy["travel"][2:].sum() > eye["travel"][2:].sum()
    for v in (eye, heavy):
        assert v["max_error"] < 1e-3 and v["end_error"] < 1e-3  # both track the line


def test_rrp_gain_and_hybrid(run):
    res, out = run("16_rrp_gain_and_hybrid")
    _check_figures(res, out)
    g = res["gain"]
    assert g["K = I, alpha = 0.3"]["status"] == "stalled"
    assert g["K = I, alpha = 0.7"]["status"] == "stalled"
    free = g["K = diag(2, 1, 1), alpha = 0.3"]
    assert free["status"] == "converged" and free["iterations"] == 33  # the 33
    assert g["K = diag(2, 1, 1), alpha = 0.7"]["status"] != "converged"  # too large a step
    h = res["hybrid"]
    assert h["regular", "hybrid (a=0.7)"]["iterations"] < h["regular", "Newton J^-1"][
        "iterations"] < h["regular", "gradient a=0.7"]["iterations"]
    assert h["doubly singular", "hybrid (a=0.7)"]["status"] == "converged"
    assert h["doubly singular", "hybrid (a=0.7)"]["iterations"] < h[
        "doubly singular", "gradient a=0.7"]["iterations"]
    assert h["singular", "hybrid (a=0.7)"]["status"] == "stalled"
    assert h["singular", "hybrid (a=0.3, K=diag(2,1,1))"]["status"] == "converged"


def test_clik_orientation_errors(run):
    res, out = run("17_clik_orientation_errors")
    _check_figures(res, out)
    r = res["results"]
    assert res["l_gap"] < 1e-8  # L against central differences of e_O
    for name, v in r.items():
        assert v["error"] < 1e-4, name  # the integration error with the right feed-forward
        assert 1.8 < v["error"] / v["error, T/2"] < 2.2, name  # O(T)
        assert v["none"] > 100 * v["error"], name  # the lag w_d / K without one
    for name in ("rpy", "zyz", "body_twist"):  # the twist w_d is the wrong feed-forward here
        assert r[name]["twist"] > 100 * r[name]["error"], name
    for name in ("rotvec", "cross", "quaternion"):  # ... and right to first order here
        assert r[name]["twist"] < 1.1 * r[name]["error"], name


def test_diffik_collision(run):
    pytest.importorskip("coal")
    from .conftest import erd_robots_dir

    if erd_robots_dir() is None:
        pytest.skip("example-robot-data not installed")
    res, out = run("18_diffik_collision")
    _check_figures(res, out)
    (_, dplain), (limited, dlim) = res["runs"].values()
    assert dplain.min() < 0  # without the rows the hand goes through the board
    assert dlim.min() >= res["margin"] - 1e-3  # with them: never closer than the margin
    assert dlim.min() <= res["margin"] + 2e-3  # ... and it did come to it
    assert limited.position_error[-1] < 1e-3  # tracking again once the path is free


def test_reachability(run):
    res, out = run("20_reachability")
    _check_figures(res, out)
    assert len(res["figures"]) == 2
    m = res["map"]
    assert m.reachable.sum() > 1000 and m.index.max() == 1.0
    assert res["fk_position_error"] <= 1e-6 and res["fk_rotation_error"] <= 1e-5 * 1.001
    best = res["placements"][0]
    assert best.verified_count == len(res["tasks"]) == 6  # IK reaches every shelf pose
    assert best.x <= 0.9  # in the region asked for: in front of the shelf
    import optik

    T = best.pose @ optik.robots.load("panda").fk_batch(best.q)  # FK from that base
    assert np.abs(T[:, :3, 3] - res["tasks"][:, :3, 3]).max() < 1e-6
