import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

SLOW = os.environ.get("OPTIK_SLOW", "0") == "1"

# ---------------------------------------------------------------- suite time (helper "suite")
# The suite compiles its libraries at -O1 (optik.build.base_flags): 55-75 % of the compile
# time of the default -O2 for a large library (a small one: about the same, header parsing
# dominates), bit-identical answers (no -ffast-math at any level; checked in
# tests/test_build.py::test_opt_level_changes_no_answer), the compiled code nearly as fast.
# Subprocesses (the CLI, examples, README commands) inherit it; set OPTIK_OPT_LEVEL=2 to test
# exactly what users build by default.
os.environ.setdefault("OPTIK_OPT_LEVEL", "1")

# CI runs the property tests on a fixed sequence of examples (reproducible); locally they
# explore new examples on every run.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def pytest_collection_modifyitems(config, items):
    if SLOW:
        return
    skip = pytest.mark.skip(reason="slow: set OPTIK_SLOW=1 to run")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def erd_robots_dir() -> Path | None:
    """Folder of example-robot-data's robots (installed with the cmeel prefix)."""
    for p in sys.path:
        d = Path(p) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    try:
        import example_robot_data  # type: ignore

        d = Path(example_robot_data.getModelPath("panda_description/urdf/panda.urdf"))
        return d if d.is_dir() else None
    except Exception:
        return None


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
