"""The README stays true: its quick start is what CI runs, and its Python examples run."""

import re
from pathlib import Path

import pytest

from .conftest import erd_robots_dir

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_quick_start_is_two_commands_and_ci_runs_the_second():
    start = README.index("## Quick start")
    bash = re.search(r"```bash\n(.*?)```", README[start:], flags=re.S).group(1).strip()
    commands = bash.splitlines()
    assert len(commands) == 2
    assert "optik compare problems/tour.toml" in commands[0] and "pytest" in commands[1]
    assert (ROOT / "problems" / "tour.toml").is_file()
    assert commands[1] in (ROOT / ".ci" / "run").read_text()


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_python_examples_run(k):
    robots = erd_robots_dir()
    if robots is None:
        pytest.skip("example-robot-data not installed")
    namespace = {"urdf_path": str(robots / "panda_description/urdf/panda.urdf")}
    exec(compile(BLOCKS[k], f"README.md block {k}", "exec"), namespace)
