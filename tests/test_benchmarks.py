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
