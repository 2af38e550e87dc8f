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
                       "04_ur10_closed_form", "05_panda_compare",
                       "07_constrained_reach", "08_one_pose_every_method"]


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


@pytest.mark.parametrize("stem", SCRIPTS)
def test_command_line(stem, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(EXAMPLES / f"{stem}.py"), "--quick", "--out",
                           str(tmp_path)], capture_output=True, text=True, env=env,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    pngs = list(tmp_path.glob("*.png"))
    assert pngs and all(p.stat().st_size > 1000 for p in pngs)
    assert "----" in proc.stdout  # a table was printed


def test_rrp_polar(run):
    res, out = run("01_rrp_polar")
    _check_figures(res, out)
    assert len(res["figures"]) == 3
    analytic = {a["id"]: a for a in res["analytic"]}
    assert all(a["position_error"] < 1e-12 for a in analytic.values())
    assert sum(a["q"][2] > 0 for a in analytic.values()) == 2  # the two physical solutions
    r = res["results"]
    for name in ("Newton (no check)", "Newton + check"):
        reg = r["regular", name, 15]
        assert reg["status"] == "converged" and reg["solution"] in analytic
        assert reg["position_error"] <= 1e-5 and reg["iterations"] <= 6
    for start in ("singular", "doubly singular"):
        assert r[start, "Newton + check", 15]["status"] == "singular"
        assert r[start, "Newton + check", 15]["iterations"] == 0
        assert not r[start, "Newton (no check)", 15]["reached"]
    # alpha = 1 cycles (also with 100 iterations); alpha = 0.7 converges from the regular start
    assert r["regular", "gradient a=1", 100]["status"] == "max_iterations"
    assert r["regular", "gradient a=0.7", 15]["status"] == "converged"
    assert r["singular", "gradient a=0.7", 15]["status"] == "stalled"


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
    assert res["matched"] == 8 and res["unmatched"] == 0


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


def test_constrained_reach(run):
    import optik
    from optik.constraints import KeepOut

    res, out = run("07_constrained_reach")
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

    res, out = run("08_one_pose_every_method")
    _check_figures(res, out)
    r = res["results"]
    expected = {"newton", "dls", "transpose", "hybrid", "analytic", "lm", "auto", "nlp"}
    assert expected <= set(r)
    robot = optik.robots.load("ur10")
    T = robot.fk(np.array([0.4, -1.1, 1.3, -0.6, 1.0, 0.2]))
    for m in ("newton", "dls", "analytic", "lm", "nlp"):
        assert r[m]["reached"] and r[m]["claimed"], m
        Tq = robot.fk(r[m]["q"])  # re-checked here
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-6, m
    for v in r.values():  # no method claims a success the FK check rejects
        assert v["reached"] or not v["claimed"]
