"""The ``optik`` command (also ``python3 -m optik``).

Sub-commands:
    compare FILE...   run every solver of each problem; a table per problem as it finishes
                      (--json, --plot)
    solve FILE        run a problem's solvers and print every result
    problems          list the shipped problems (--names: one name per line)
    robots            list the built-in robots and their parameters
    fk ROBOT [Q...]   pose and Jacobian of a built-in robot or a URDF file at a configuration
    demo              a built-in robot's kinematics, then the shipped demo problem
    reach ROBOT       a reachability map of a built-in robot, a URDF file or a problem's robot
                      (--out map.parquet, --resume, --ray ADDRESS, --json, --plot)
    view WHAT         a 3-D view in the browser (on 127.0.0.1) of a built-in robot, a URDF
                      file or a problem file (needs viser: pip install "optik-ik[view]")

`optik` alone prints this help (exit 2); `optik COMMAND --help` the help of one command.
A problem FILE is a path or the name of a shipped problem (`optik compare tour`).
`--json -` writes the JSON to standard output (the table then goes to standard error).

Exit status: 0 when the run worked (every file valid, no solver raised an error, every
expectation written in the files met); 1 when a run raised an error or an expectation was
not met; 2 for bad input (a malformed file, an unknown robot, a bad argument: checked before
anything runs); 130 when interrupted (Ctrl-C: the tables of the problems that finished are
printed, their JSON written); 141 when standard output was closed early (`optik ... | head`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from . import robots
from ._version import __version__
from .exceptions import OptikError

__all__ = ["main"]

#: Exit status of a run whose standard output was closed early (128 + SIGPIPE, as a shell
#: reports a command killed by it).
EXIT_BROKEN_PIPE = 141
#: Exit status of a run interrupted by Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130


_DESCRIPTION = ("optik: constrained inverse kinematics posed as optimization -- compare "
                "solvers on problem files, print kinematics.")


class _UsageError(OptikError):
    """A bad command-line argument."""


def _integer(text: str, minimum: int) -> int:
    """An integer argument >= ``minimum``; anything else is a usage error (exit 2)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}"
                                         ) from None
    if n < minimum:
        raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {n}")
    return n


def _count(text: str) -> int:
    """An argument that counts something (``--targets``, ``--steps``): an integer >= 1.

    One rule for every sub-command: anything else is a usage error (exit 2).
    """
    return _integer(text, 1)


def _natural(text: str) -> int:
    """A seed or a count that may be 0 (``--seed``, ``--restarts``): an integer >= 0."""
    return _integer(text, 0)


def _number(text: str) -> float:
    """A joint position on the command line: a finite number."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not np.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return x


def _port(text: str) -> int:
    """A port on 127.0.0.1: an integer in [0, 65535] (0: any free port)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 65535], got {text!r}"
                                         ) from None
    if not 0 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 65535], got {n}")
    return n


def _duration(text: str) -> float:
    """A duration [s]: a finite number >= 0."""
    x = _number(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text!r}")
    return x


def _chain_arguments(p: argparse.ArgumentParser) -> None:
    """``--base`` and ``--tip``: the chain of a URDF file (``fk``, ``view``)."""
    p.add_argument("--base", metavar="LINK", default=None,
                   help="URDF only: the base link (default: the root link)")
    p.add_argument("--tip", metavar="LINK", default=None,
                   help="URDF only: the end link (default: every leaf below the base)")


def _parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """The parser and its sub-command parsers (by name), every argument with its help."""
    doc = (__doc__ or "").splitlines()
    parser = argparse.ArgumentParser(prog="optik", description=_DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(doc[2:]))
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}",
                        help="print the version of optik and exit")
    sub = parser.add_subparsers(dest="cmd", metavar="COMMAND")
    subs: dict[str, argparse.ArgumentParser] = {}

    def command(name: str, text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=text, description=text)
        subs[name] = p
        return p

    c = command("compare", "compare the solvers of problem files: one table per problem, "
                "printed as each problem finishes")
    c.add_argument("files", nargs="+", metavar="FILE",
                   help="problem files, or names of shipped problems (optik problems), e.g. "
                        "tour")
    c.add_argument("--json", metavar="OUT",
                   help="write one JSON record per solver and run to OUT ('-': standard "
                        "output; the tables then go to standard error)")
    c.add_argument("--plot", metavar="DIR",
                   help="save PNG figures of each problem to the folder DIR (made if "
                        "missing; needs matplotlib)")
    c.add_argument("--targets", metavar="N", type=_count,
                   help="use at most N targets per problem (an integer >= 1)")
    c.add_argument("--steps", metavar="N", type=_count,
                   help="run at most N control steps of each tracking problem (an integer "
                        ">= 1)")
    c.add_argument("--no-progress", action="store_true",
                   help="no progress bar (it shows only on a terminal anyway)")
    s = command("solve", "run a problem's solvers and print every result")
    s.add_argument("file", metavar="FILE",
                   help="a problem file, or the name of a shipped problem")
    s.add_argument("--solver", metavar="LABEL",
                   help="run only the solver with this label (default: every solver)")
    s.add_argument("--targets", metavar="N", type=_count,
                   help="use at most N targets (an integer >= 1)")
    s.add_argument("--json", metavar="OUT",
                   help="write the records as JSON to OUT ('-': standard output; the "
                        "results then go to standard error)")
    pr = command("problems", "list the shipped problems")
    pr.add_argument("--names", action="store_true",
                    help="print only their names, one per line (for scripts)")
    command("robots", "list the built-in robots and their parameters")
    f = command("fk", "pose and Jacobian of a built-in robot or of a URDF file")
    f.add_argument("robot", metavar="ROBOT",
                   help="a built-in robot (optik robots) or the path of a URDF file")
    f.add_argument("q", nargs="*", type=_number, metavar="Q",
                   help="joint positions [rad] or [m], one per joint (default: the middle "
                        "of the sampling range + 0.3)")
    f.add_argument("--frame", metavar="FRAME", default=None,
                   help="the frame whose pose is printed (default: the tip)")
    _chain_arguments(f)
    v = command("view", "a 3-D view in the browser, served on 127.0.0.1 until Ctrl-C: a "
                "built-in robot, a URDF file, or a problem file with what each solver found "
                '(needs viser: pip install "optik-ik[view]")')
    v.add_argument("what", metavar="ROBOT|URDF|PROBLEM",
                   help="a built-in robot (optik robots), the path of a URDF file, or a "
                        "problem file / shipped problem name (optik problems)")
    v.add_argument("q", nargs="*", type=_number, metavar="Q",
                   help="robot or URDF: joint positions [rad] or [m], one per joint "
                        "(default: the robot's ready or middle configuration)")
    v.add_argument("--port", metavar="PORT", type=_port, default=8080,
                   help="the port on 127.0.0.1 (default: 8080, the next free one when taken; "
                        "0: any free port)")
    v.add_argument("--geometry", choices=("auto", "visual", "collision", "frames"),
                   default="auto",
                   help="what to draw of the robot (default auto: the URDF's visual meshes, "
                        "else its collision shapes, else its link frames)")
    v.add_argument("--solver", metavar="LABEL",
                   help="problem: run only the solver with this label (default: every solver; "
                        "a tracking problem: the first)")
    v.add_argument("--targets", metavar="N", type=_count,
                   help="problem: use at most N targets (an integer >= 1)")
    _chain_arguments(v)
    v.add_argument("--simple-lighting", action="store_true",
                   help="plain lights, no environment map, no shadows (quicker to draw "
                        "without a GPU)")
    v.add_argument("--seconds", metavar="S", type=_duration, default=None,
                   help="serve for S seconds, then stop (default: until Ctrl-C)")
    d = command("demo", "a built-in robot's kinematics, then the shipped demo problem")
    d.add_argument("--robot", metavar="NAME", default="ur5",
                   help="the built-in robot (default: ur5; optik robots lists them)")
    d.add_argument("--targets", metavar="N", type=_count, default=20,
                   help="number of target poses (default: 20)")
    r = command("reach", "a reachability map: IK of every voxel x orientation of a grid, "
                "chunk by chunk (resumable), locally or on Ray")
    r.add_argument("robot", metavar="ROBOT", nargs="?",
                   help="a built-in robot (optik robots), a URDF file or a problem (its robot "
                        "and frame); not with --resume")
    r.add_argument("--resolution", metavar="M", type=_positive, default=0.1,
                   help="the voxels' edge [m] (default: 0.1)")
    r.add_argument("--orientations", metavar="N", type=_count, default=50,
                   help="orientations per voxel (default: 50)")
    r.add_argument("--rolls", metavar="N", type=_count, default=1,
                   help="turns about each approach direction; divides --orientations "
                        "(default: 1)")
    r.add_argument("--kind", choices=["pose", "position"], default="pose",
                   help="sample poses (default) or positions only")
    r.add_argument("--workspace", metavar="X", type=_number, nargs=6,
                   help="the box: x0 y0 z0 x1 y1 z1 [m] (default: the cube of the reach "
                        "bound)")
    r.add_argument("--frame", metavar="FRAME", default=None,
                   help="the frame that reaches (default: the tip)")
    r.add_argument("--base", metavar="LINK", default=None,
                   help="URDF only: the base link (default: the root link)")
    r.add_argument("--tip", metavar="LINK", default=None,
                   help="URDF only: the end link (default: every leaf below the base)")
    r.add_argument("--seed", metavar="N", type=_natural, default=0,
                   help="the seed of the orientations and of the solver (default: 0)")
    r.add_argument("--restarts", metavar="N", type=_natural, default=20,
                   help="random starts after the first, per sample (default: 20)")
    r.add_argument("--chunk-size", metavar="N", type=_count, default=20_000,
                   help="samples per chunk (default: 20000)")
    r.add_argument("--workers", metavar="N", type=_count, default=None,
                   help="threads of the local run (default: every core)")
    r.add_argument("--ray", metavar="ADDRESS", nargs="?", const="local", default=None,
                   help="run the chunks on Ray: a cluster's address ('auto', "
                        "'ray://host:10001') or nothing for a new local cluster (pip install "
                        "'optik-ik[ray]')")
    r.add_argument("--out", metavar="FILE",
                   help="write the map to FILE (.parquet, needs pyarrow: pip install "
                        "'optik-ik[reach]'; or .npz); the chunks go to FILE.parts/ as they "
                        "finish")
    r.add_argument("--resume", action="store_true",
                   help="finish the interrupted job writing --out (its settings are read "
                        "from FILE.parts/job.json)")
    r.add_argument("--json", metavar="OUT",
                   help="write a JSON summary to OUT ('-': standard output)")
    r.add_argument("--plot", metavar="DIR",
                   help="save a slice and a 3-D figure of the index to the folder DIR")
    r.add_argument("--no-progress", action="store_true",
                   help="no progress bar (it shows only on a terminal anyway)")
    return parser, subs


def _positive(text: str) -> float:
    """A length on the command line: a finite number > 0."""
    x = _number(text)
    if x <= 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return x


# ---------------------------------------------------------------------------- output paths
def _output_file(path: str, option: str) -> Path | None:
    """Check, before anything runs, that ``path`` can be written (``-``: standard output)."""
    if path == "-":
        return None
    p = Path(path)
    if p.is_dir():
        raise _UsageError(f"{option} {path}: is a folder; give a file name")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _UsageError(f"{option} {path}: cannot create its folder ({exc.strerror or exc})"
                          ) from None
    if not p.parent.is_dir():
        raise _UsageError(f"{option} {path}: {p.parent} is not a folder")
    if not os.access(p if p.exists() else p.parent, os.W_OK):
        raise _UsageError(f"{option} {path}: not writable")
    if not p.exists() or p.is_file():  # the atomic write makes a file beside it: try one now
        import tempfile

        try:
            with tempfile.NamedTemporaryFile(dir=p.parent, prefix=f".{p.name}.", suffix=".probe"):
                pass
        except OSError as exc:
            raise _UsageError(f"{option} {path}: cannot write there ({exc.strerror or exc})"
                              ) from None
    return p


def _output_dir(path: str, option: str) -> Path:
    """Check, before anything runs, that ``path`` is (or can be made) a writable folder."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise _UsageError(f"{option} {path}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _UsageError(f"{option} {path}: cannot create the folder ({exc.strerror or exc})"
                          ) from None
    if not os.access(p, os.W_OK):
        raise _UsageError(f"{option} {path}: not writable")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise _UsageError(f"{option} needs matplotlib: pip install 'optik-ik[plot]'") from None
    return p


def _write_json(report: Any, path: str) -> None:
    """Write the JSON records (``-``: standard output); a file is replaced atomically."""
    text = report.to_json(indent=1) + "\n"
    if path == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    p = Path(path)
    try:
        if p.exists() and not p.is_file():  # a device or a pipe: write in place
            with open(p, "w") as fh:
                fh.write(text)
        else:
            tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
            try:
                tmp.write_text(text)
                os.replace(tmp, p)
            finally:
                tmp.unlink(missing_ok=True)
    except OSError as exc:
        raise _UsageError(f"cannot write --json {path}: {exc.strerror or exc}") from None
    print(f"optik: wrote {path} ({len(report.records)} records)", file=sys.stderr)


def _finish(report: Any) -> int:
    for f in report.failures:
        print(f"optik: expectation not met: {f}", file=sys.stderr)
    if report.errors:
        print(f"optik: {len(report.errors)} run(s) raised an error (see the table)",
              file=sys.stderr)
    return 0 if report.ok else 1


# ---------------------------------------------------------------------------- commands
def _merged(reports: Sequence[Any]) -> Any:
    """One report of several (each of one problem), its expectations judged again."""
    from .problems.report import Report, unmet_expectations

    rep = Report([p for r in reports for p in r.problems],
                 [x for r in reports for x in r.records],
                 [x for r in reports for x in r.skipped],
                 basins=[b for r in reports for b in r.basins])
    rep.failures = unmet_expectations(rep)
    return rep


def _compare(args: argparse.Namespace) -> int:
    """Each problem run, its table printed (and its figures drawn) as soon as it finishes."""
    from .problems import compare, load_problem

    json_out = _output_file(args.json, "--json") if args.json else None
    plot_out = _output_dir(args.plot, "--plot") if args.plot else None
    problems = [load_problem(f) for f in args.files]  # every file checked before any runs
    table: IO[str] = sys.stderr if args.json == "-" else sys.stdout
    done: list[Any] = []
    figures = 0
    try:
        for p in problems:
            rep = compare([p], n_targets=args.targets, progress=not args.no_progress,
                          max_steps=args.steps, figure_data=plot_out is not None)
            done.append(rep)
            print(rep.to_markdown(), file=table, flush=True)
            if plot_out is not None:
                figures += _plot(rep, plot_out, args.plot)
    except KeyboardInterrupt:
        print(f"\noptik: interrupted: {len(done)} of {len(problems)} problem(s) finished"
              + (" (their JSON is written)" if done and args.json else ""), file=sys.stderr)
        if done and args.json:
            _write_json(_merged(done), args.json)
        _abandon_compiles()
        return EXIT_INTERRUPTED
    report = _merged(done)
    if json_out is not None or args.json == "-":
        _write_json(report, args.json)
    if plot_out is not None:
        print(f"optik: wrote {figures} figure(s) to {args.plot}", file=sys.stderr)
    return _finish(report)


def _plot(report: Any, folder: Path, given: str) -> int:
    """Draw one problem's figures, saying so on standard error; returns how many."""
    from .problems.figures import save_figures

    name = report.problems[0].name
    notes: list[str] = []
    t0 = time.perf_counter()
    print(f"optik: plotting {name} ...", end="", file=sys.stderr, flush=True)
    try:
        paths = save_figures(report.problems, report.records, report.basins, folder,
                             note=notes.append)
    except OSError as exc:
        print(file=sys.stderr)
        raise _UsageError(f"cannot write --plot {given}: {exc.strerror or exc}") from None
    print(f" {len(paths)} figure(s), {time.perf_counter() - t0:.1f} s", file=sys.stderr,
          flush=True)
    for n in notes:
        print(f"optik: {n}", file=sys.stderr)
    return len(paths)


def _solve(args: argparse.Namespace) -> int:
    from .problems import load_problem

    if args.json:
        _output_file(args.json, "--json")
    problem = load_problem(args.file)
    report = problem.solve(args.solver, n_targets=args.targets, progress=True,
                           figure_data=False)
    out: IO[str] = sys.stderr if args.json == "-" else sys.stdout
    print(f"{problem.name}: {problem.description}", file=out)
    with np.printoptions(precision=5, suppress=True, linewidth=200):
        for r in report.records:
            err = "" if r.position_error is None else (
                f"pos {r.position_error:.2e} m, rot {r.orientation_error:.2e} rad, ")
            sol = "" if r.solutions is None else f", {r.solutions} solution(s)"
            tgt = r.target_label or r.target
            print(f"[{r.solver}] target {tgt} start {r.start}: "
                  f"{'OK ' if r.success else 'FAIL'} {r.status}, {r.iterations} it, "
                  f"{err}{1e3 * r.time:.2f} ms{sol}"
                  + (f"\n    q = {r.q}" if r.q is not None else f"\n    {r.message}"),
                  file=out)
        for d in report.skipped:
            print(f"[{d['solver']}] skipped: {d['reason']}", file=out)
    if args.json:
        _write_json(report, args.json)
    return _finish(report)


def _problems(args: argparse.Namespace) -> int:
    from .problems import load_problem, problems_dir, shipped_problems

    d = problems_dir()
    if d is None:
        print("optik: no shipped problems found: neither in this installation of optik nor "
              "in ./problems (set OPTIK_PROBLEMS_DIR to a folder of problem files)",
              file=sys.stderr)
        return 2
    if args.names:
        for path in shipped_problems():
            print(path.stem)
        return 0
    print(f"shipped problems in {d}:")
    for path in shipped_problems():
        try:
            p = load_problem(path)
            print(f"  {path.stem:16s} {p.kind:9s} {p.robot_spec:22s} {p.description}")
        except OptikError as exc:
            print(f"  {path.stem:16s} INVALID: {exc}")
    return 0


def _is_urdf(text: str) -> bool:
    """Whether the ``ROBOT`` argument of ``optik fk`` names a URDF file (not a built-in)."""
    if text in robots.names():
        return False
    return text.lower().endswith((".urdf", ".xml")) or os.sep in text or Path(text).is_file()


def _fk(args: argparse.Namespace, fk_parser: argparse.ArgumentParser) -> int:
    from .robot import Robot

    if _is_urdf(args.robot):
        if not Path(args.robot).is_file():
            raise _UsageError(f"fk: {args.robot}: no such URDF file")
        robot = Robot.from_urdf(args.robot, base=args.base, tip=args.tip)
    else:
        if args.base is not None or args.tip is not None:
            fk_parser.error("--base and --tip are for a URDF file, not a built-in robot "
                            f"({args.robot!r})")
        robot = robots.load(args.robot)
    frame = args.frame
    if frame is None and robot.tip is None:
        raise _UsageError(f"fk: {args.robot} has several end frames {list(robot.tips)}: "
                          "choose one with --tip LINK (or --frame FRAME)")
    if args.q:
        q = np.array(args.q)
    else:
        lo, hi = robot.sampling_bounds()
        q = robot.clamp(0.5 * (lo + hi) + 0.3)
    T, J = robot.fk_jacobian(q, frame)
    with np.printoptions(precision=4, suppress=True, linewidth=120):
        print(f"{robot!r}  (kinematics backend: {robot.backend})")
        print(f"joints: {robot.joint_names}")
        print(f"q = {np.asarray(q)}")
        print(f"pose of {frame or robot.tip!r} in {robot.base!r}:\n{T}")
        print(f"geometric Jacobian (rows [linear; angular], world reference):\n{J}")
    return 0


def _reach_robot(spec: str, base: str | None, tip: str | None, frame: str | None
                 ) -> tuple[Any, str | None]:
    """The robot (and frame) of ``optik reach ROBOT``: a built-in, a URDF file or a problem."""
    from .robot import Robot

    if spec in robots.names():
        if base is not None or tip is not None:
            raise _UsageError(f"reach: --base and --tip are for a URDF file, not a built-in "
                              f"robot ({spec!r})")
        return robots.load(spec), frame
    if _is_urdf(spec) and not spec.lower().endswith(".toml"):
        if not Path(spec).is_file():
            raise _UsageError(f"reach: {spec}: no such URDF file")
        return Robot.from_urdf(spec, base=base, tip=tip), frame
    from .problems import load_problem

    problem = load_problem(spec)
    return problem.robot, frame if frame is not None else problem.frame


def _reach(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """``optik reach``: the map, its summary, its figures; 1 when a reached sample fails FK."""
    import json

    from .reachability import reach, read_job

    json_out = _output_file(args.json, "--json") if args.json else None
    plot_out = _output_dir(args.plot, "--plot") if args.plot else None
    if args.out:
        _output_file(args.out, "--out")
    if args.resume:
        if not args.out:
            parser.error("--resume needs --out FILE (the map the interrupted job writes)")
        if args.robot is not None:
            parser.error("--resume reads the robot and settings from FILE.parts/job.json: "
                         "give no ROBOT")
        job = read_job(args.out)
        note = job.get("note") or {}
        if not note.get("robot"):
            raise _UsageError(f"reach --resume: the job writing {args.out} was not started "
                              "by optik reach (its robot is not recorded): resume it with "
                              "optik.reach(robot, ..., out=..., resume=True)")
        robot, frame = _reach_robot(note.get("robot", ""), note.get("base"), note.get("tip"),
                                    job["robot"]["frame"])
        g, smp, sol = job["grid"], job["sampling"], job["solver"]
        kw: dict[str, Any] = dict(
            workspace=(g["lower"], g["upper"]), resolution=g["resolution"],
            kind=job["kind"], orientations=smp["orientations"] if smp else 1,
            rolls=smp["rolls"] if smp else 1, seed=sol["seed"], restarts=sol["restarts"],
            max_iter=sol["max_iter"], tol=sol["tol"], tol_angle=sol["tol_angle"],
            prefilter=job["prefilter"], manipulability_rows=job["manipulability_rows"],
            chunk_size=job["chunk_size"], note=note)
    else:
        if args.robot is None:
            parser.error("give ROBOT (a built-in robot, a URDF file or a problem), or "
                         "--resume --out FILE")
        robot, frame = _reach_robot(args.robot, args.base, args.tip, args.frame)
        ws = None if args.workspace is None else (args.workspace[:3], args.workspace[3:])
        kw = dict(workspace=ws, resolution=args.resolution, kind=args.kind,
                  orientations=args.orientations, rolls=args.rolls, seed=args.seed,
                  restarts=args.restarts, chunk_size=args.chunk_size,
                  note={"robot": args.robot, "base": args.base, "tip": args.tip})
    ray: Any = None if args.ray is None else (True if args.ray == "local" else args.ray)
    try:
        rmap = reach(robot, frame=frame, workers=args.workers, ray=ray, out=args.out,
                     resume=args.resume, progress=False if args.no_progress else None, **kw)
    except KeyboardInterrupt:
        if args.out:
            print(f"optik: interrupted: the finished chunks are in {args.out}.parts/; "
                  f"finish with: optik reach --resume --out {args.out}", file=sys.stderr)
        raise
    check = rmap.verify(robot)
    sol = rmap.meta["solver"]
    bad = check["position_error"] > sol["tol"] * (1 + 1e-9) or check["limits"] > 1e-9 or (
        check["orientation_error"] > sol["tol_angle"] * (1 + 1e-6))
    idx = rmap.index
    summary = {
        "robot": rmap.meta["robot"]["name"], "frame": rmap.meta["robot"]["frame"],
        "kind": rmap.kind, "grid": rmap.grid.to_dict(), "voxels": rmap.grid.size,
        "orientations": rmap.n_orientations, "samples": len(rmap),
        "solves": rmap.meta["solves"], "reachable": int(rmap.reachable.sum()),
        "voxels_reached": int((idx > 0).sum()), "mean_index": float(idx.mean()),
        "elapsed": rmap.meta["elapsed"], "solve_time": rmap.meta["solve_time"],
        "solves_per_second": rmap.meta["solves"] / max(rmap.meta["elapsed"], 1e-12),
        "resumed_chunks": rmap.meta["resumed_chunks"], "runner": rmap.meta["runner"],
        "fk_check": check, "out": args.out, "optik_version": __version__,
    }
    text = sys.stderr if args.json == "-" else sys.stdout
    print(f"{rmap!r}\n  {summary['voxels_reached']} of {summary['voxels']} voxels reached, "
          f"mean index {summary['mean_index']:.3f}; {summary['solves']} solves in "
          f"{summary['elapsed']:.2f} s ({summary['solves_per_second']:.0f}/s, "
          f"{summary['runner']}); FK check of {check['samples']} reached samples: "
          f"{check['position_error']:.1e} m, {check['orientation_error']:.1e} rad"
          + (f"\n  wrote {args.out}" if args.out else ""), file=text, flush=True)
    if args.json:
        out_text = json.dumps(summary, indent=1) + "\n"
        if json_out is None:
            sys.stdout.write(out_text)
        else:
            json_out.write_text(out_text)
            print(f"optik: wrote {args.json}", file=sys.stderr)
    if plot_out is not None:
        import matplotlib.pyplot as plt

        for name, draw in (("reach_slice.png", rmap.plot_slice), ("reach_3d.png",
                                                                  rmap.plot_3d)):
            ax = draw()
            ax.figure.savefig(plot_out / name, dpi=110, bbox_inches="tight")
            plt.close(ax.figure)
        print(f"optik: wrote 2 figure(s) to {args.plot}", file=sys.stderr)
    if bad:
        print(f"optik: a reached sample fails the FK check: {check}", file=sys.stderr)
    return 1 if bad else 0
def _is_problem(text: str) -> bool:
    """Whether the argument of ``optik view`` names a problem file (or a shipped problem)."""
    from .problems import shipped_problems

    if text.lower().endswith(".toml"):
        return True
    return not Path(text).is_file() and text in {p.stem for p in shipped_problems()}


def _view(args: argparse.Namespace, view_parser: argparse.ArgumentParser) -> int:
    from .robot import Robot
    from .viewer import view, view_problem

    what = args.what
    if what not in robots.names() and _is_problem(what):
        if args.q or args.base is not None or args.tip is not None:
            view_parser.error("Q, --base and --tip are for a robot or a URDF file, not a "
                              f"problem ({what!r})")
        print(f"optik: running the solvers of {what} ...", file=sys.stderr, flush=True)
        viewer = view_problem(what, solver=args.solver, targets=args.targets,
                              geometry=args.geometry, port=args.port,
                              simple_lighting=args.simple_lighting)
    else:
        if args.solver is not None or args.targets is not None:
            view_parser.error(f"--solver and --targets are for a problem file, not a robot "
                              f"({what!r})")
        if _is_urdf(what):
            if not Path(what).is_file():
                raise _UsageError(f"view: {what}: no such URDF file, built-in robot or "
                                  "problem")
            robot = Robot.from_urdf(what, base=args.base, tip=args.tip)
        else:
            if args.base is not None or args.tip is not None:
                view_parser.error("--base and --tip are for a URDF file, not a built-in "
                                  f"robot ({what!r})")
            robot = robots.load(what)
        viewer = view(robot, np.array(args.q) if args.q else None, geometry=args.geometry,
                      port=args.port, simple_lighting=args.simple_lighting)
    with viewer:
        print(f"optik: the viewer is at {viewer.url} (showing {viewer.geometry}); "
              + ("Ctrl-C stops it" if args.seconds is None else
                 f"stopping in {args.seconds:g} s"), flush=True)
        try:
            viewer.wait(args.seconds)
        except KeyboardInterrupt:  # the way to stop a viewer: not an interrupted run
            print("optik: viewer stopped", file=sys.stderr)
    return 0


def _run(args: argparse.Namespace, subs: dict[str, argparse.ArgumentParser]) -> int:
    if args.cmd == "reach":
        return _reach(args, subs["reach"])
    if args.cmd == "compare":
        return _compare(args)
    if args.cmd == "solve":
        return _solve(args)
    if args.cmd == "problems":
        return _problems(args)
    if args.cmd == "robots":
        for n in robots.names():
            print(robots.describe(n))
        return 0
    if args.cmd == "fk":
        return _fk(args, subs["fk"])
    if args.cmd == "view":
        return _view(args, subs["view"])
    from .demo import run_demo

    _fk(argparse.Namespace(robot=args.robot, q=None, frame=None, base=None, tip=None),
        subs["fk"])
    return _finish(run_demo(args.robot, n_targets=args.targets))


def _quiet_stdout() -> None:
    """After a closed pipe: standard output to /dev/null, so the exit flush stays silent."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # not a real file (a test's capture)
        pass


def _abandon_compiles() -> None:
    """An interrupted command ends at once: the NLP libraries still compiling are left."""
    from .solvers.nlp_problem import abandon_background_compiles

    abandon_background_compiles()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 ok, 1 a run failed or an expectation was not met, 2 bad input (usage), 130 interrupted,
    141 standard output closed early.
    """
    parser, subs = _parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if args.cmd is None:
            if extra:
                parser.error(f"unrecognized arguments: {' '.join(extra)}")
            parser.print_help(sys.stderr)
            return 2
        if extra:  # reported with the usage of the sub-command it was given to
            subs[args.cmd].error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # argparse: --help / --version (0) or a usage error (2)
        return int(exc.code or 0)
    try:
        status = _run(args, subs)
        sys.stdout.flush()  # a closed pipe shows here, not in the flush at exit
        return status
    except SystemExit as exc:  # a usage error found after parsing (fk_parser.error)
        return int(exc.code or 0)
    except OptikError as exc:
        print(f"optik: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `optik problems | head -1`: the reader is gone; stop quietly
        _quiet_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print("optik: interrupted", file=sys.stderr)
        _abandon_compiles()
        return EXIT_INTERRUPTED
