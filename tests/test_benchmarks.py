"""Smoke runs of the benchmark scripts that need only the test extras (no timing asserted)."""

import importlib.util
import sys
from pathlib import Path

import pytest

from .conftest import erd_robots_dir

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def load(name):
    """Import a benchmark script by path, without leaving its folder on sys.path."""
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # dataclasses look their module up while it runs
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(BENCH))
        sys.modules.pop("_benchlib", None)
        sys.modules.pop(f"bench_{name}", None)


def test_kinematics_benchmark_runs(capsys):
    pytest.importorskip("pinocchio")
    if erd_robots_dir() is None:
        pytest.skip("example-robot-data not installed")
    out = load("kinematics").main(["--quick"])
    assert set(out) == {"panda", "ur5", "load"}  # load: before and after the run
    assert len(out.pop("load")) == 2
    for row in out.values():
        assert all(row[k] > 0 for k in ("single_optik", "single_pin", "batch_optik", "batch_pin"))
    assert "ratio" in capsys.readouterr().out


def test_ik_race_quick_runs(capsys):
    """The race's smoke run: optik's default and whatever peers are installed, same checker."""
    pytest.importorskip("pinocchio")
    if erd_robots_dir() is None:
        pytest.skip("example-robot-data not installed")
    from optik.build import backend

    if backend() == "casadi":
        pytest.skip("the race of the compiled default needs a C compiler (dls is ~1000x slower)")
    out = load("ik_race").main(["--quick", "--peers", "tracik"])
    assert set(out["robots"]) == {"panda", "ur5"}
    for res in out["robots"].values():
        rows = res["rows"]
        ours = rows["optik default (auto -> lm)"]
        assert ours["false_claims"] == 0  # every claimed success re-checked by Pinocchio
        assert ours["tight"] == 100.0  # reachable targets, 500 seeded restarts
        for row in rows.values():
            assert row["median_us"] > 0 and row["p95_us"] >= row["median_us"]
            assert set(row["ratio"]) == {k for k, v in rows.items() if v["peer"]}
    for (_, _), row in out["batch"]["panda"].items():
        assert row["identical"] and row["false_claims"] == 0 and row["per_s"] > 0
    text = capsys.readouterr().out
    assert "summary panda" in text and "solves/s" in text


def test_diffik_benchmark_runs(capsys):
    out = load("diffik").main(["--quick", "--poses", "3", "--backends", "daqp"])
    assert out["steps"]["fixed"]["optik_us"]["daqp"] > 0
    assert out["convergence"]["daqp"]["success"] == 1.0  # FK-checked inside the script
    # step_batch rows checked inside (equal to single steps, 1 worker to 2)
    assert all(v["wall"] > 0 and v["cpu"] > 0 for v in out["batch"].values())
    assert all(v > 0 for v in out["track_batch"].values())
    assert "Part 2" in capsys.readouterr().out


def test_nlp_benchmark_runs_without_drake(capsys):
    pytest.importorskip("pinocchio")
    if erd_robots_dir() is None:
        pytest.skip("example-robot-data not installed")
    out = load("nlp").main(["--quick", "--cases", "pose,keepout", "--configs", "default"])
    assert set(out) == {"pose|default", "keepout|default"}  # no Drake rows: skipped
    for row in out.values():  # success re-checked by Pinocchio inside the script
        assert 0.0 <= row["success"] <= 1.0 and row["median_ms"] > 0
        assert row["worst"] <= 1e-5  # what the solver claimed met the constraints
    assert "ratio" in capsys.readouterr().out
    assert load("nlp").drake_python("/nonexistent/python") is None


def test_analytic_benchmark_runs(capsys):
    from optik.build import compiler

    if compiler() is None:
        pytest.skip("no C compiler")
    out = load("analytic").main(["--quick", "--n", "8"])
    for row in out["ur"].values():  # empty without ur-analytic-ik
        assert row["optik_none"] == 0 and row["optik_worst_fk"] < 1e-9
        assert row["all_optik_us"] > 0 and row["closest_optik_us"] > 0
    assert set(out["textbook"]) == {"puma560", "planar2r", "rrp_polar", "elbow_offset",
                                    "rexarm4"}
    assert "closed form" in capsys.readouterr().out


def test_reach_benchmark_quick_runs(capsys):
    from optik.build import backend

    if backend() == "casadi":
        pytest.skip("the map's batches need a C compiler")
    out = load("reach").main(["--quick"])
    assert out["solves"] > 0 and all(x > 0 for x in out["rows"].values())
    assert set(out["projection_s"]) == {1, 8, 64}
    assert "vs peer" in capsys.readouterr().out
