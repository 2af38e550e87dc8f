"""The READMEs stay true: every code block of README.md, problems/README.md and
examples/README.md runs as written, and what its comments say it returns is what it returns.

Python blocks run each in a fresh namespace (a reader copies one block); shell blocks run
through bash with an ``optik`` command that is this tree's (``python3 -m optik``); TOML blocks
load as problem files; the text block of error messages is what optik says for those
mistakes. The installed wheel running the README's commands from another directory is
``tests/test_cli.py::test_the_wheel_...`` (slow).
"""

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
PROBLEMS_README = (ROOT / "problems" / "README.md").read_text()
EXAMPLES_README = (ROOT / "examples" / "README.md").read_text()


def blocks(text: str, lang: str) -> list[tuple[str, str]]:
    """``(section heading, code)`` of every fenced block of ``lang``, in order."""
    out = []
    for m in re.finditer(rf"```{lang}\n(.*?)```", text, flags=re.S):
        heads = re.findall(r"^#+ (.+)$", text[:m.start()], flags=re.M)
        out.append((heads[-1] if heads else "", m.group(1)))
    return out


PY = blocks(README, "python")
#: Sections that use a `urdf_path` they do not define (none: every block says where it is).
NEEDS_URDF_PATH: set[str] = set()


def erd_panda() -> str:
    import optik

    try:
        return optik.robots.example_robot_data("panda_description/urdf/panda.urdf")
    except optik.InvalidInputError:
        pytest.skip("example-robot-data not installed")


# ---------------------------------------------------------------------------- quick start
def test_quick_start_is_three_commands_and_ci_runs_the_last():
    start = README.index("## Quick start")
    bash = re.search(r"```bash\n(.*?)```", README[start:], flags=re.S).group(1).strip()
    commands = [c.split("  #")[0].strip() for c in bash.splitlines()]
    assert len(commands) == 3
    assert commands[0].startswith("python3 -m venv .venv")
    assert commands[1] == "python3 -m pip install . && python3 -m optik compare tour"
    assert "pytest" in commands[2] and "editable_mode=compat" in commands[2]
    assert commands[2] in (ROOT / ".ci" / "run").read_text()
    assert (ROOT / "problems" / "tour.toml").is_file()


# ---------------------------------------------------------------------------- python blocks
def _run_block(k: int) -> dict:
    head, code = PY[k]
    namespace: dict = {"__name__": f"readme_block_{k}"}
    if head in NEEDS_URDF_PATH:
        namespace["urdf_path"] = erd_panda()
    elif "example_robot_data(" in code:
        erd_panda()  # skip without the package
    exec(compile(code, f"README.md block {k} ({head})", "exec"), namespace)
    return namespace


def _block(head: str) -> int:
    return next(k for k, (h, _) in enumerate(PY) if h == head)


#: Blocks a test below runs as written and then checks what their comments say: the
#: parametrized test leaves them out (running each block once keeps a cold-cache run short).
CHECKED = {_block(h) for h in ("Robot models", "Solving IK", "Per-step QP differential IK",
                               "Configuration-dependent limits: collisions, barriers, "
                               "directions, accelerations",
                               "Reachability maps and base placement")}
CHECKED.add(next(k for k, (_, c) in enumerate(PY) if "print(report)" in c))


def test_every_block_a_reader_can_copy_says_where_its_urdf_comes_from():
    for head, code in PY:
        if "urdf_path" in code and head not in NEEDS_URDF_PATH:
            assert "urdf_path = " in code, f"{head}: a block that uses urdf_path says where " \
                                           "it comes from"


@pytest.mark.parametrize("k", [k for k in range(len(PY)) if k not in CHECKED],
                         ids=[f"{k}-{h}" for k, (h, _) in enumerate(PY) if k not in CHECKED])
def test_python_blocks_run_as_written(k):
    _run_block(k)


def test_robot_models_block_returns_what_its_comments_say():
    ns = _run_block(_block("Robot models"))
    robot, q = ns["robot"], ns["q"]
    assert q.shape == (7,) and robot.within_limits(q)
    assert ns["T"].shape == (4, 4) and ns["J"].shape == (6, 7) and ns["Jb"].shape == (6, 7)
    assert ns["Ts"].shape == (1000, 4, 4) and ns["Js"].shape == (1000, 6, 7)
    assert set(robot.configurations) == {"zero", "middle", "ready"}
    assert round(ns["w"], 3) == 0.080 and round(ns["r"], 3) == 1.393
    assert ns["narrow"].upper[0] == 0.5 and robot.upper[0] > 0.5
    assert ns["seconds"] >= 0.0
    assert ns["from_file"].dof == 7 and ns["from_dh"].dof == 6


def test_solving_ik_block_returns_what_its_comments_say():
    import optik

    ns = _run_block(_block("Solving IK"))
    robot, T, q0 = ns["robot"], ns["T"], ns["q0"]
    res = optik.solve(robot, T, method="newton", q0=q0)
    assert res.success and res.iterations == 5
    assert res.history.q.shape == (6, 6) and res.history.error.shape == (6,)
    assert set(res.info) == {"tol", "tol_angle", "total_iterations", "step_norm", "step_norms"}
    assert "singularity_measure" in optik.solve(robot, T, method="newton", q0=q0,
                                                singular_tol=1e-6).info
    for kw in ({"error": "body_twist"}, {"error": "quaternion", "jacobian": "exact"}):
        assert optik.solve(robot, T, method="newton", q0=q0, **kw).success, kw
    tr = optik.solve(robot, T, method="transpose", q0=q0, alpha=0.5, line_search="armijo",
                     timeout=1.0)
    assert tr.status == "max_iterations" and "step_sizes" in tr.info
    assert optik.solve(robot, [5.0, 0.0, 0.0], method="dls").status == "unreachable"
    assert len(optik.solve_all(robot, T, method="analytic")) == 8
    assert len(optik.solve_all(robot, T, method="newton", restarts=200)) == 8
    nlp = ns["res"]
    assert nlp.success and nlp.status == "converged"
    assert 0.0 <= nlp.info["constraint_violation"] <= 1e-12
    assert ns["batch"].q.shape == (100, 6) and ns["batch"].success.shape == (100,)


def test_per_step_block_returns_what_its_comments_say():
    ns = _run_block(_block("Per-step QP differential IK"))
    assert ns["v"].shape == (7,) and ns["step"].found
    assert ns["frame"].gain == 1.0 and ns["pink_like"].gain == pytest.approx(100.0)
    assert ns["res"].success


def test_configuration_dependent_limits_block_returns_what_its_comments_say():
    erd_panda()
    import optik

    ns = _run_block(_block("Configuration-dependent limits: collisions, barriers, directions, "
                           "accelerations"))
    robot, scene, res = ns["robot"], ns["scene"], ns["res"]
    d = [robot.distances(x, scene).min_distance for x in res.q]
    assert min(d) >= 0.01 - 1e-3 and min(d) < 0.02  # the board was in the way
    assert res.qddot.shape == (100, 7)
    assert abs(res.qddot[:15]).max() <= 5.0 + 1e-6  # the acceleration bound, before the board
    assert any("board" in n for n in ns["step"].active_limits)
    assert ns["look"].angle(robot, ns["q"]) > 0.1 and ns["ik2"].step(ns["q"], 0.01).shape == (7,)
    sol = ns["sol"]
    assert sol.success and sol.info["min_distance"] >= 0.01 - 1e-6
    assert isinstance(ns["fast"], optik.CollisionLimit)


def test_the_first_python_block_prints_a_short_summary(capsys):
    k = next(k for k, (_, c) in enumerate(PY) if "print(report)" in c)
    ns = _run_block(k)
    out = capsys.readouterr().out
    assert out.startswith("Report: 1 problem(s)") and len(out) < 2000
    assert ns["table"].startswith("### tour") and json.loads(ns["doc"])["records"]


# ---------------------------------------------------------------------------- shell blocks
@pytest.fixture(scope="module")
def shell_env(tmp_path_factory):
    """An ``optik`` on PATH that runs this tree, and a working directory outside it."""
    bindir = tmp_path_factory.mktemp("bin")
    (bindir / "optik").write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} -m optik "$@"\n')
    (bindir / "optik").chmod(0o755)
    (bindir / "python3").symlink_to(sys.executable)
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg",
               PATH=f"{bindir}{os.pathsep}{os.environ['PATH']}")
    return env, tmp_path_factory.mktemp("elsewhere")


def _bash(command: str, env: dict, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-e", "-c", command], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=900)


def test_the_readme_commands_run_from_another_directory(shell_env):
    env, cwd = shell_env
    ((_, code),) = [b for b in blocks(README, "bash") if "optik problems --names" in b[1]]
    for line in code.strip().splitlines():
        command = line.split("  #")[0].strip()
        r = _bash(command, env, cwd)
        assert r.returncode == 0, (command, r.stderr)
        assert "Traceback" not in r.stderr, (command, r.stderr)
    doc = json.loads((cwd / "records.json").read_text())
    assert {x["problem"] for x in doc["records"]} == {"rrp_polar", "planar5_steps"}


def test_the_examples_readme_commands_run(shell_env, tmp_path):
    pytest.importorskip("matplotlib")
    env, _ = shell_env
    ((_, code),) = blocks(EXAMPLES_README, "bash")
    for line in code.strip().splitlines():
        command = line.split("  #")[0].strip().replace("/tmp/figs", str(tmp_path / "figs"))
        r = _bash(command, env, ROOT)  # "the scripts run from a checkout"
        assert r.returncode == 0, (command, r.stderr[-2000:])
    assert list((tmp_path / "figs").glob("02_*.png"))
    assert list((ROOT / "examples" / "output").glob("01_*.png"))


@pytest.mark.slow
def test_the_problems_readme_commands_run(shell_env, tmp_path):
    """`optik compare problems/*.toml ...`: from a folder where problems/ is the shipped one."""
    pytest.importorskip("matplotlib")
    env, _ = shell_env
    (tmp_path / "problems").symlink_to(ROOT / "problems")
    ((_, code),) = blocks(PROBLEMS_README, "bash")
    for line in code.strip().splitlines():
        command = line.split("  #")[0].strip()
        r = _bash(command, env, tmp_path)
        assert r.returncode == 0, (command, r.stderr[-2000:])
    assert json.loads((tmp_path / "out.json").read_text())["records"]
    assert len(list((tmp_path / "figs").glob("*.png"))) > 20


# ---------------------------------------------------------------------------- problem files
def test_the_format_blocks_of_the_problems_readme_load_and_run():
    import optik
    from optik.problems import problem_from_dict

    (_, ik), (_, scene), (_, tracking) = blocks(PROBLEMS_README, "toml")
    p = problem_from_dict(tomllib.loads(ik), source=ROOT / "problems" / "mini.toml")
    assert p.name == "mini" and p.kind == "ik" and p.robot.name == "planar2r"
    report = optik.compare([p], n_targets=2)
    assert report.records and not report.errors
    # the tracking block is the part a tracking file has instead of [targets] / [starts]
    doc = tomllib.loads('kind = "tracking"\n[robot]\nname = "panda"\n' + tracking)
    t = problem_from_dict(doc, source=ROOT / "problems" / "tr.toml")
    report = optik.compare([t], max_steps=3)
    assert {r.solver for r in report.records} == {"CLIK pinv + ff", "qp"}
    assert not report.errors
    # the scene block: a robot with collision geometry and its [scene], checked along the run
    erd_panda()
    doc = tomllib.loads('kind = "tracking"\n' + scene + tracking)
    t = problem_from_dict(doc, source=ROOT / "problems" / "sc.toml")
    assert t.collision is not None and t.collision.margin == 0.01
    report = optik.compare([t], max_steps=3)
    assert not report.errors and all("min_distance" in r.metrics for r in report.records)


#: A problem file that makes each documented mistake (the key of the message).
MISTAKES = {
    "solvers[0].options.max_itr": '[robot]\nname = "planar2r"\n[targets]\nkind = "planar"\n'
                                  'random = 1\n[[solvers]]\nmethod = "newton"\n'
                                  'options = { max_itr = 5 }\n',
    "robot.name": '[robot]\nname = "ur11"\n[targets]\nrandom = 1\n[[solvers]]\n'
                  'method = "dls"\n',
    "solvers[2].solver": '[robot]\nname = "ur5"\n[targets]\nrandom = 1\n[[solvers]]\n'
                         'method = "dls"\n[[solvers]]\nmethod = "newton"\n[[solvers]]\n'
                         'method = "nlp"\nsolver = "snopt"\n',
    "targets.random": '[robot]\nname = "ur5"\n[targets]\nrandom = 1000000000000\n'
                      '[[solvers]]\nmethod = "dls"\n',
    "tasks[0].frame": 'kind = "tracking"\n[robot]\nname = "panda"\n[trajectory]\n'
                      'type = "circle"\nstart = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]\n'
                      'dt = 0.04\nradius = 0.1\nperiod = 4.0\ncenter_offset = [0.0, 0.1, 0.0]\n'
                      'normal = [1.0, 0.0, 0.0]\n[[tasks]]\ntype = "FrameTask"\n'
                      'frame = "link99"\n[[solvers]]\nmethod = "qp"\n',
}


def test_the_error_messages_of_the_problems_readme_are_what_optik_says(tmp_path):
    ((_, text),) = blocks(PROBLEMS_README, "text")
    lines = text.strip().splitlines()
    assert len(lines) == len(MISTAKES)
    for line in lines:
        prefix = "optik: error: problems/mine.toml: "
        assert line.startswith(prefix), line
        key, message = line[len(prefix):].split(": ", 1)
        f = tmp_path / "mine.toml"
        f.write_text(MISTAKES[key])
        proc = subprocess.run([sys.executable, "-m", "optik", "compare", str(f)],
                              capture_output=True, text=True, timeout=300,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert proc.returncode == 2, proc.stderr
        said = proc.stderr.strip().replace(str(f), "problems/mine.toml")
        shown = message.split("...")[0].rstrip(", ")
        assert said.startswith(f"{prefix}{key}: {shown}"), (said, line)


def test_the_json_schema_block_is_the_codes():
    from optik.report import REPORT_SCHEMA

    ((_, doc),) = blocks(PROBLEMS_README, "json")
    assert json.loads(doc) == REPORT_SCHEMA


# ---------------------------------------------------------------------------- prose
def test_the_readme_says_how_long_the_tests_take_and_about_venvs():
    assert re.search(r"about \d+-\d+ minutes on 2 shared cores", README)
    assert "externally-managed-environment" in README and "python3 -m venv" in README
    assert "editable_mode=compat" in README


def test_no_stale_texts():
    for path in [ROOT / "README.md", ROOT / "problems" / "README.md",
                 *sorted((ROOT / "problems").glob("*.toml"))]:
        text = path.read_text()
        for stale in ("when `optik.DiffIK` exists", "where it is registered",
                      "where this optik registers it"):
            assert stale not in text, (path, stale)


def test_every_optik_name_the_readmes_mention_exists():
    import importlib

    import optik

    names = set()
    for text in (README, PROBLEMS_README, EXAMPLES_README):
        names |= set(re.findall(r"optik(?:\.[A-Za-z_][A-Za-z_0-9]*)+", text))
    missing = []
    for name in sorted(names):
        parts = name.split(".")
        obj = optik
        for i, part in enumerate(parts[1:], start=1):
            if hasattr(obj, part):
                obj = getattr(obj, part)
                continue
            try:
                obj = importlib.import_module(".".join(parts[:i + 1]))
            except ImportError:
                missing.append(name)
                break
    assert not missing, missing


def test_reachability_block_returns_what_its_comments_say():
    import numpy as np

    ns = _run_block(_block("Reachability maps and base placement"))
    m, robot = ns["m"], ns["robot"]
    assert m.index.shape == (180,) and m.reachable.shape == (180, 8)
    assert m.q.shape == (180, 8, 7) and m.manipulability.shape == (180, 8)
    assert np.isnan(m.q[~m.solved]).all() and not np.isnan(m.q[m.solved]).any()
    check = m.verify(robot)
    assert check["samples"] == m.reachable.sum() and check["position_error"] <= 1e-6
    assert ns["img"].shape == (6, 6) and ns["z"] == pytest.approx(0.45)
    assert np.array_equal(ns["same"].reachable, m.reachable)
    assert ns["data"]["q"].shape == (m.reachable.sum(), 7)
    best = ns["best"]
    assert len(best) == 3 and best[0].verified_count >= best[-1].verified_count
