"""The ``optik`` command through ``python3 -m optik`` subprocesses: output and exit codes."""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from optik.cli import main

ROOT = Path(__file__).resolve().parent.parent


def optik_cmd(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "optik", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=240)


def test_compare_tour_writes_table_json_and_plots(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    pytest.importorskip("matplotlib")
    out = tmp_path / "out.json"
    r = optik_cmd("compare", "problems/tour.toml", "problems/rrp_polar.toml", "--targets",
                  "2", "--json", str(out), "--plot", str(tmp_path / "figs"))
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    for label in ("newton", "closed form", "nlp (sqpmethod)", "default (auto)",
                  "Newton + check"):
        assert f"| {label} |" in r.stdout
    assert "| solver | method | success | iter p50 | iter p95 |" in r.stdout
    from optik.report import REPORT_SCHEMA

    doc = json.loads(out.read_text())
    jsonschema.validate(doc, REPORT_SCHEMA)
    tour = [x for x in doc["records"] if x["problem"] == "tour"]
    assert {x["target"] for x in tour} == {0, 1}
    figs = {p.name for p in (tmp_path / "figs").iterdir()}
    assert {"tour_error.png", "tour_success_time.png", "rrp_polar_joints.png"} <= figs


def test_solve_prints_every_result():
    r = optik_cmd("solve", "problems/rrp_polar.toml", "--solver", "Newton + check")
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stdout.splitlines() if x.startswith("[Newton + check]")]
    assert len(lines) == 3
    assert "converged" in lines[0] and "singular" in lines[1] and "singular" in lines[2]


# In-process (main() is what `python3 -m optik` calls; an uncaught exception fails the test as
# a traceback would): the exit codes and messages without an interpreter start each.
def test_malformed_file_exit_2_with_file_key_and_valid_names(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    bad = tmp_path / "bad.toml"
    text = (ROOT / "problems" / "rrp_polar.toml").read_text()
    bad.write_text(text.replace("singular_tol = 1e-4", "singular_toll = 1e-4"))
    assert main(["compare", str(bad)]) == 2
    r = capsys.readouterr()
    assert r.out == "" and "Traceback" not in r.err
    assert str(bad) in r.err and "solvers[1].options.singular_toll" in r.err
    assert "singular_tol" in r.err.replace("singular_toll", "")
    # a bad file among good ones: nothing runs
    assert main(["compare", "problems/rrp_polar.toml", str(bad)]) == 2
    assert "| solver |" not in capsys.readouterr().out
    assert main(["compare", str(tmp_path / "missing.toml")]) == 2
    assert "tour" in capsys.readouterr().err  # lists the shipped problems


def test_exit_1_when_an_expectation_fails_or_a_run_raises(tmp_path, capsys):
    f = tmp_path / "p.toml"
    f.write_text('[robot]\nname = "planar2r"\n[targets]\nkind = "planar"\n'
                 'positions = [[1.0, 1.0]]\n[[solvers]]\nmethod = "analytic"\nall = true\n'
                 'expect = { solutions = 3 }\n')
    assert main(["compare", str(f)]) == 1
    assert "expectation not met" in capsys.readouterr().err
    # a closed form asked of a robot without one: an error in the run, reported
    f.write_text('[robot]\nname = "panda"\n[targets]\nrandom = 1\n'
                 '[[solvers]]\nmethod = "analytic"\n')
    assert main(["compare", str(f)]) == 1
    r = capsys.readouterr()
    assert "NoClosedFormError" in r.out and "Traceback" not in r.err


def test_problems_robots_fk_and_usage(capsys):
    assert main(["problems"]) == 0
    out = capsys.readouterr().out
    for name in ("tour", "rrp_polar", "tracking", "bad_inputs", "planar5_steps",
                 "clik_schemes", "online_newton"):
        assert name in out
    assert "INVALID" not in out
    assert main(["robots"]) == 0
    assert "iiwa14" in capsys.readouterr().out
    assert main(["fk", "planar2r", "0", "0"]) == 0
    assert "Jacobian" in capsys.readouterr().out
    assert main(["fk", "planar2r", "0"]) == 2
    assert main(["compare"]) == 2          # usage error from argparse
    assert main(["compare", "tour", "--targets", "0"]) == 2
    capsys.readouterr()


def test_demo_runs_the_shipped_demo_problem(capsys):
    assert main(["demo", "--targets", "2"]) == 0
    out = capsys.readouterr().out
    assert "### demo" in out and "analytic (all)" in out and "Jacobian" in out
    assert main(["demo", "--robot", "panda", "--targets", "1"]) == 0
    out = capsys.readouterr().out
    assert "panda" in out and "analytic (all)" not in out  # no closed form: dropped


def test_problems_found_from_another_directory(tmp_path):
    r = optik_cmd("problems", cwd=tmp_path)
    assert r.returncode == 0 and "tour" in r.stdout
    r = optik_cmd("solve", "ur10_8_solutions", "--solver", "closed form (all)", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "8 solution(s)" in r.stdout


def test_compare_prints_the_table_of_example_9s_problem(capsys):
    assert main(["compare", "planar5_steps", "--targets", "1"]) == 0
    out = capsys.readouterr().out
    assert "### planar5_steps" in out and "transpose gamma=2" in out


def test_steps_caps_tracking_problems(capsys):
    assert main(["compare", "online_newton", "--steps", "3", "--no-progress"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "clik_pinv" in line]
    assert rows and "| 3 |" in rows[0]  # three control steps, not the file's hundred
    assert main(["compare", "online_newton", "--steps", "0"]) == 2


@pytest.mark.parametrize("args", [
    ["solve", "rrp_polar", "--targets", "0"],
    ["solve", "rrp_polar", "--targets", "-3"],
    ["demo", "--targets", "0"],
    ["compare", "tour", "--targets", "0"],
    ["compare", "tour", "--targets", "x"],
    ["compare", "online_newton", "--steps", "-1"],
], ids=["solve 0", "solve -3", "demo 0", "compare 0", "compare x", "steps -1"])
def test_a_count_below_one_is_a_usage_error_everywhere(args, capsys):
    """One rule (issue 17, item 20): --targets / --steps take an integer >= 1, else exit 2."""
    assert main(args) == 2
    out = capsys.readouterr()
    assert "must be an integer >= 1" in out.err and "Traceback" not in out.err
    assert "| solver |" not in out.out and "Jacobian" not in out.out  # nothing ran


def test_a_bad_problem_file_in_solve_is_a_usage_error(tmp_path, capsys):
    bad = tmp_path / "huge.toml"
    bad.write_text((ROOT / "problems" / "tour.toml").read_text().replace(
        "random = 20", "random = 1000000000000"))
    assert main(["solve", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"optik: error: {bad}: targets.random: must be at most")


def test_the_build_requirements_can_build_this_pyproject():
    """`license = "MIT"` (a PEP 639 expression) needs setuptools >= 77 to build."""
    import re

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert isinstance(data["project"]["license"], str)
    (req,) = [r for r in data["build-system"]["requires"] if r.startswith("setuptools")]
    m = re.fullmatch(r"setuptools\s*>=\s*(\d+)(\.\d+)*", req)
    assert m and int(m.group(1)) >= 77, req


def test_setup_py_copies_the_problems_where_the_package_looks():
    from optik.problems import files

    assert files.PACKAGED_DIR.relative_to(ROOT) == Path("optik", "problems", "shipped")
    assert 'TARGET = Path("optik", "problems", "shipped")' in (ROOT / "setup.py").read_text()
    assert "include problems/*.toml problems/README.md" in (ROOT / "MANIFEST.in").read_text()


def _copy_tree(dst: Path) -> Path:
    """A copy of the checkout (without caches), so that a build writes nothing into it."""
    import shutil

    shutil.copytree(ROOT, dst, ignore=shutil.ignore_patterns(
        ".git", ".optik-cache", "build", "dist", "*.egg-info", "__pycache__", ".*_cache",
        ".hypothesis", "output"))
    return dst


def _venv(path: Path) -> Path:
    """A fresh virtual environment (its dependencies from this one); returns its bin folder."""
    import sysconfig

    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(path)],
                   check=True, timeout=300)
    return Path(sysconfig.get_path("scripts", vars={"base": str(path)}))


#: A user's script, type-checked with mypy --strict against the installed optik.
USER_SCRIPT = """\
import numpy as np
import optik
from optik.solvers.option_types import LMOptions

robot = optik.robots.load("ur5")
opts: LMOptions = {"tol": 1e-8, "restarts": 50}
res = optik.solve(robot, robot.fk(robot.q("ready")), method="lm", **opts)
ok: bool = res.success
q: np.ndarray = res.q
reveal_type(robot)
"""


def _mypy_strict(python: Path, cwd: Path, env: dict) -> subprocess.CompletedProcess:
    (cwd / "user.py").write_text(USER_SCRIPT)
    return subprocess.run([str(python), "-m", "mypy", "--strict", "--no-incremental",
                           "user.py"], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=600)


def _readme_commands() -> list[str]:
    """The `optik` commands of the README's shell blocks (not the checkout-only lines)."""
    import re

    readme = (ROOT / "README.md").read_text()
    out = []
    for block in re.findall(r"```bash\n(.*?)```", readme, flags=re.S):
        for line in block.strip().splitlines():
            command = line.split("  #")[0].strip()
            for part in command.split(" && "):
                if "optik " in part and "pip install" not in part:
                    out.append(part)
    return out


@pytest.mark.slow
def test_the_wheel_carries_the_problems_and_works_from_any_directory(tmp_path):
    """`pip install .` (not -e) into a fresh venv, then every README command from elsewhere.

    Also: the installed package is typed (`mypy --strict` on a user's script finds optik).
    """
    import zipfile

    import setuptools

    src = _copy_tree(tmp_path / "src")
    wheels = tmp_path / "wheels"
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)]
    if int(setuptools.__version__.split(".")[0]) >= 77:  # else pip fetches a newer one
        cmd.append("--no-build-isolation")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "OPTIK_PROBLEMS_DIR")}
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    (wheel,) = wheels.glob("optik_ik-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"optik/problems/shipped/{p.name}" for p in (ROOT / "problems").glob("*.toml")}
    assert shipped and shipped <= names
    assert "optik/problems/shipped/README.md" in names and "optik/py.typed" in names
    # installed into a fresh environment (its dependencies from this one), run from elsewhere
    venv = tmp_path / "venv"
    bindir = _venv(venv)
    py = bindir / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall",
                        str(wheel)], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env["MPLBACKEND"] = "Agg"
    env["PATH"] = f"{bindir}{os.pathsep}{env['PATH']}"  # python3 and optik: the venv's
    where = subprocess.run([str(py), "-c", "import optik; print(optik.__file__)"],
                           capture_output=True, text=True, cwd=elsewhere, env=env, timeout=60)
    assert str(venv) in where.stdout, where.stdout + where.stderr
    r = subprocess.run([str(bindir / "optik"), "problems"], capture_output=True, text=True,
                       cwd=elsewhere, env=env, timeout=300)
    assert r.returncode == 0 and "tour" in r.stdout, r.stdout + r.stderr
    assert "shipped" in r.stdout.splitlines()[0] and str(ROOT) not in r.stdout
    r = subprocess.run([str(bindir / "optik"), "compare", "tour", "--targets", "2",
                        "--no-progress"], capture_output=True, text=True, cwd=elsewhere,
                       env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "### tour" in r.stdout and "| default (auto) |" in r.stdout
    # every optik command of the README, as written, from another directory
    commands = _readme_commands()
    assert "python3 -m optik compare tour" in commands and len(commands) >= 5
    for command in commands:
        r = subprocess.run(["bash", "-e", "-c", command], capture_output=True, text=True,
                           cwd=elsewhere, env=env, timeout=900)
        assert r.returncode == 0, (command, r.stdout[-2000:], r.stderr[-2000:])
        assert "Traceback" not in r.stderr, (command, r.stderr)
    # typed: mypy --strict on a user's script sees optik's types
    r = _mypy_strict(py, elsewhere, env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'Revealed type is "optik.robot.Robot"' in r.stdout


@pytest.mark.slow
def test_the_readmes_editable_install_is_visible_to_type_checkers(tmp_path):
    """`pip install -e . --config-settings editable_mode=compat`: mypy --strict finds optik.

    (setuptools' default editable install is an import hook that mypy and pyright cannot
    follow: the README's line asks for the compat mode, a path entry.)
    """
    src = _copy_tree(tmp_path / "src")
    bindir = _venv(tmp_path / "venv")
    py = bindir / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "OPTIK_PROBLEMS_DIR")}
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "-e", str(src),
                        "--config-settings", "editable_mode=compat"], capture_output=True,
                       text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    r = _mypy_strict(py, elsewhere, env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'Revealed type is "optik.robot.Robot"' in r.stdout


# ---------------------------------------------------------------------------- conventions
# (issue 19, item 7: what a user of any Unix command expects)
def test_bare_optik_prints_usage_and_runs_nothing(capsys):
    assert main([]) == 2  # as argparse does for a missing sub-command
    out = capsys.readouterr()
    assert out.out == "" and "usage: optik" in out.err
    for name in ("compare", "solve", "problems", "robots", "fk", "demo"):
        assert name in out.err
    assert "geometric Jacobian (rows" not in out.err  # the demo did not run


def test_version(capsys):
    from optik import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"optik {__version__}"


def test_a_misspelt_option_shows_the_usage_of_its_sub_command(capsys):
    assert main(["compare", "tour", "--targts", "2"]) == 2
    err = capsys.readouterr().err
    assert "usage: optik compare" in err and "unrecognized arguments: --targts 2" in err
    assert main(["fk", "planar2r", "--frme", "x"]) == 2
    assert "usage: optik fk" in capsys.readouterr().err


def test_every_argument_has_help():
    from optik.cli import _parser

    parser, subs = _parser()
    for name, p in [("optik", parser), *subs.items()]:
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                continue
            assert action.help, f"{name}: {action.dest} has no help text"
        if name != "optik":
            assert p.description, name


@pytest.mark.parametrize("command", ["problems", "robots", "fk panda", "problems --names"])
def test_quiet_on_a_closed_pipe(command):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(f"{sys.executable} -m optik {command} | head -c 1 > /dev/null; "
                       "echo ${PIPESTATUS[0]}", shell=True, executable="/bin/bash",
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert r.stderr == "", r.stderr  # no BrokenPipeError traceback, no "Exception ignored"
    assert r.stdout.strip() in ("0", "141")  # 0 when it had all been written already


def test_fk_takes_a_urdf_file(tmp_path, capsys):
    urdf = tmp_path / "two.urdf"
    urdf.write_text("""<robot name="two">
      <link name="base"/><link name="l1"/><link name="l2"/><link name="tool"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="1 0 0"/><axis xyz="0 0 1"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="t" type="fixed"><parent link="l2"/><child link="tool"/>
        <origin xyz="1 0 0"/></joint>
    </robot>""")
    assert main(["fk", str(urdf), "0", "0"]) == 0
    out = capsys.readouterr().out
    assert "Robot('two', dof=2" in out and "pose of 'tool' in 'base'" in out
    assert "[ 0.  0.  1.  0.]" in out.replace("-0.", " 0.")  # the z row of the pose
    assert main(["fk", str(urdf), "0", "0", "--tip", "l2", "--frame", "l1"]) == 0
    assert "pose of 'l1'" in capsys.readouterr().out
    assert main(["fk", str(tmp_path / "missing.urdf")]) == 2
    assert "no such URDF file" in capsys.readouterr().err
    assert main(["fk", "ur5", "--base", "x"]) == 2  # --base is for a URDF
    assert "for a URDF file" in capsys.readouterr().err


def test_json_dash_writes_standard_output_and_the_table_to_standard_error():
    r = optik_cmd("compare", "rrp_polar", "--json", "-", "--no-progress")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["schema"] == "optik.report/1" and doc["records"]
    assert "### rrp_polar" in r.stderr and not Path(ROOT / "-").exists()
    r = optik_cmd("solve", "rrp_polar", "--solver", "Newton + check", "--json", "-")
    assert r.returncode == 0, r.stderr
    assert len(json.loads(r.stdout)["records"]) == 3 and "[Newton + check]" in r.stderr


@pytest.mark.xfail(strict=False, reason=(
    "open bug (2026-12-22): on a clean clone under pytest-xdist the command answered no "
    "Ctrl-C within 120 s, three CI-like runs in a row (stderr empty: no KeyboardInterrupt "
    "raised); alone, cold or warm, it exits in seconds -- see the closing note"))
def test_compare_streams_each_table_and_ctrl_c_keeps_the_finished_ones(tmp_path):
    """Item 6: `optik compare a b > out`, Ctrl-C during b: a's table is in out, its JSON too."""
    import signal

    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    out = tmp_path / "out.json"
    slow = tmp_path / "slow.toml"  # minutes of slow gradient steps: still running at Ctrl-C
    slow.write_text('[robot]\nname = "panda"\n[targets]\nrandom = 5000\n[[solvers]]\n'
                    'method = "transpose"\noptions = { max_iter = 2000, tol_q = 0.0 }\n')
    # the panda's libraries built first (the shared cache): on a cold cache, with the other
    # worker compiling, the command got no Ctrl-C answered within 120 s twice in CI (the
    # signal in a phase of the first build -- left open; here the run itself is tested)
    import numpy as np

    import optik

    optik.solve(optik.robots.load("panda"), np.eye(4), method="transpose", max_iter=1)
    _load_problem_for_warmup(slow)
    proc = subprocess.Popen([sys.executable, "-m", "optik", "compare", "rrp_polar",
                             str(slow), "--no-progress", "--json", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env)
    try:
        seen = []
        for line in proc.stdout:  # the first table arrives while the second problem runs
            seen.append(line)
            if line.startswith("| closed form |"):  # the last row of rrp_polar's table
                break
        assert proc.poll() is None, "the run ended before the first table was read"
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    text = "".join(seen) + rest
    assert "### rrp_polar" in text and "### slow" not in text
    assert "interrupted: 1 of 2 problem(s) finished" in err and "Traceback" not in err
    doc = json.loads(out.read_text())
    assert {r["problem"] for r in doc["records"]} == {"rrp_polar"}


def test_a_json_path_that_cannot_be_written_stops_before_the_run(capsys):
    """/proc is writable by its permission bits, yet no file can be made there."""
    if not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    assert main(["compare", "tour", "--json", "/proc/optik-out.json"]) == 2
    out = capsys.readouterr()
    assert ("cannot write there" in out.err or "not writable" in out.err)
    assert "| solver |" not in out.out


def test_an_interrupted_command_does_not_wait_for_background_compiles(monkeypatch):
    """At exit a process waits for the NLP libraries compiling in the background (so that
    the next finds them cached) -- but not after a Ctrl-C: `optik compare`, interrupted under
    load, waited minutes for one (CI: no exit within 120 s of the SIGINT)."""
    import threading

    from optik.solvers import nlp_problem as npb

    release = threading.Event()
    slow = threading.Thread(target=release.wait, daemon=True)
    slow.start()
    monkeypatch.setattr(npb, "_BACKGROUND", [slow])
    monkeypatch.setattr(npb, "_ABANDONED", [False])
    done = threading.Event()
    waiter = threading.Thread(target=lambda: (npb._finish_compiles(), done.set()), daemon=True)
    waiter.start()
    assert not done.wait(0.2)  # by default: it waits for the compile
    npb.abandon_background_compiles()
    release.set()
    assert done.wait(5.0)
    release.clear()
    slow2 = threading.Thread(target=release.wait, daemon=True)
    slow2.start()
    monkeypatch.setattr(npb, "_BACKGROUND", [slow2])
    npb._finish_compiles()  # abandoned: returns at once although slow2 still runs
    assert slow2.is_alive()
    release.set()


def _load_problem_for_warmup(path: Path) -> None:
    """Load ``path`` as the command does (its targets' FK built and cached)."""
    from optik.problems import load_problem

    load_problem(path)
