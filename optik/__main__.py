"""Command line: ``python -m optik`` (or ``optik``).

Sub-commands:
    demo      load a built-in robot, print its FK and Jacobian, and compare IK solvers
    robots    list the built-in robots and their parameters
    fk        print the pose and Jacobian of a built-in robot at a configuration
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from . import robots
from .exceptions import OptikError


def _print_kinematics(name: str, q: np.ndarray | None, frame: str | None) -> None:
    robot = robots.load(name)
    if q is None:
        q = 0.5 * (robot.sampling_bounds()[0] + robot.sampling_bounds()[1]) + 0.3
    T, J = robot.fk_jacobian(q, frame)
    with np.printoptions(precision=4, suppress=True, linewidth=120):
        print(f"{robot!r}  (kinematics backend: {robot.backend})")
        print(f"joints: {robot.joint_names}")
        print(f"q = {np.asarray(q)}")
        print(f"pose of {frame or robot.tip!r} in {robot.base!r}:\n{T}")
        print(f"geometric Jacobian (rows [linear; angular], world reference):\n{J}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = argparse.ArgumentParser(prog="optik", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd")
    d = sub.add_parser("demo", help="kinematics and IK solvers on built-in robots")
    d.add_argument("--robot", default="ur5")
    sub.add_parser("robots", help="list the built-in robots")
    f = sub.add_parser("fk", help="pose and Jacobian of a built-in robot")
    f.add_argument("robot")
    f.add_argument("q", nargs="*", type=float)
    f.add_argument("--frame", default=None)
    args = parser.parse_args(argv)
    try:
        if args.cmd == "robots":
            for n in robots.names():
                print(robots.describe(n))
        elif args.cmd == "fk":
            _print_kinematics(args.robot, np.array(args.q) if args.q else None, args.frame)
        else:
            from .demo import run_demo

            name = getattr(args, "robot", "ur5")
            _print_kinematics(name, None, None)
            run_demo(name)
    except OptikError as exc:
        print(f"optik: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
