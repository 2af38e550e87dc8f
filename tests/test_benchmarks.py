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
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(BENCH))
        sys.modules.pop("_benchlib", None)


def test_kinematics_benchmark_runs(capsys):
    pytest.importorskip("pinocchio")
    if erd_robots_dir() is None:
        pytest.skip("example-robot-data not installed")
    out = load("kinematics").main(["--quick"])
    assert set(out) == {"panda", "ur5"}
    for row in out.values():
        assert all(row[k] > 0 for k in ("single_optik", "single_pin", "batch_optik", "batch_pin"))
    assert "ratio" in capsys.readouterr().out


def test_c_loop_probe_runs():
    from optik.build import compiler

    if compiler() is None:
        pytest.skip("no C compiler")
    out = load("probe_c_loop").main(["ur5", "--n", "20"])
    assert out["success"] >= 0.9  # every success re-checked by robot.fk inside the probe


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
