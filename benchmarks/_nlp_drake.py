"""Drake side of ``benchmarks/nlp.py``: run in Drake's own Python, never imported by optik.

    /work/venvs/drake/bin/python benchmarks/_nlp_drake.py IN.json OUT.json

``IN.json`` (written by ``benchmarks/nlp.py``): the chain-trimmed URDF text, base and tip
names, the starts, and per case a list of problems, each a list of constraints::

    {"kind": "position", "frame": F, "lower": [3], "upper": [3]}
    {"kind": "orientation", "frame": F, "R": [[3x3]], "max_angle": rad}
    {"kind": "axis", "frame": F, "axis": [3], "direction": [3], "max_angle": rad}
    {"kind": "keepout", "frame": F, "point": [3], "center": [3], "radius": m}

and the solvers to run (``"snopt"``, ``"ipopt"``). For every problem: one
``InverseKinematics(plant, with_joint_limits=True)`` with the constraints, the cost
``|q - q0|^2`` and the start ``q0``, built untimed; only ``Solve`` is timed
(``perf_counter``, and ``process_time`` for the CPU time). ``OUT.json``: per case and solver
the final q, the wall and CPU times [s] and Drake's
own verdict (``is_success``); the caller checks every q itself (Pinocchio FK).
"""

from __future__ import annotations

import json
import sys
import time
import warnings

import numpy as np


def main(argv: list[str]) -> int:
    src, dst = argv
    with open(src) as f:
        spec = json.load(f)
    from pydrake.math import RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

    plant = MultibodyPlant(0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Parser(plant).AddModelsFromString(spec["urdf"], "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(spec["base"]))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    world = plant.world_frame()
    if plant.num_positions() != len(spec["starts"][0]):
        raise SystemExit(f"drake loaded {plant.num_positions()} positions, expected "
                         f"{len(spec['starts'][0])}")
    # joint order check: Drake's FK of a few configurations is compared by the caller
    fk_check = []
    for q in spec["fk_check"]:
        plant.SetPositions(ctx, np.asarray(q))
        fk_check.append(plant.CalcRelativeTransform(ctx, world, plant.GetFrameByName(
            spec["tip"])).GetAsMatrix4().tolist())
    solvers = {"snopt": SnoptSolver(), "ipopt": IpoptSolver()}
    opts = {"snopt": SolverOptions(), "ipopt": SolverOptions()}
    for k, v in spec.get("snopt_options", {}).items():
        opts["snopt"].SetOption(SnoptSolver().solver_id(), k, v)
    for k, v in spec.get("ipopt_options", {}).items():
        opts["ipopt"].SetOption(IpoptSolver().solver_id(), k, v)
    out: dict = {"fk_check": fk_check, "cases": {}}
    starts = [np.asarray(s, dtype=float) for s in spec["starts"]]
    for case, problems in spec["cases"].items():
        out["cases"][case] = {}
        for name in spec["solvers"]:
            solver = solvers[name]
            if not solver.available():
                out["cases"][case][name] = None
                continue
            qs, times, cpu, claimed = [], [], [], []
            for i, cons in enumerate(problems):
                q0 = starts[i]
                ik = InverseKinematics(plant, with_joint_limits=True)
                for c in cons:
                    fr = plant.GetFrameByName(c["frame"])
                    if c["kind"] == "position":
                        ik.AddPositionConstraint(fr, np.zeros(3), world, np.asarray(c["lower"]),
                                                 np.asarray(c["upper"]))
                    elif c["kind"] == "orientation":
                        ik.AddOrientationConstraint(fr, RotationMatrix(), world,
                                                    RotationMatrix(np.asarray(c["R"])),
                                                    float(c["max_angle"]))
                    elif c["kind"] == "axis":
                        ik.AddAngleBetweenVectorsConstraint(
                            fr, np.asarray(c["axis"]), world, np.asarray(c["direction"]),
                            0.0, float(c["max_angle"]))
                    elif c["kind"] == "keepout":
                        ik.AddPointToPointDistanceConstraint(
                            fr, np.asarray(c["point"]), world, np.asarray(c["center"]),
                            float(c["radius"]), np.inf)
                    else:
                        raise SystemExit(f"unknown constraint kind {c['kind']!r}")
                prog = ik.prog()
                prog.AddQuadraticErrorCost(np.eye(len(q0)), q0, ik.q())
                prog.SetInitialGuess(ik.q(), q0)
                if i == 0:  # untimed warm-up of the solver
                    solver.Solve(prog, q0, opts[name])
                c, t = time.process_time(), time.perf_counter()
                r = solver.Solve(prog, q0, opts[name])
                times.append(time.perf_counter() - t)
                cpu.append(time.process_time() - c)
                qs.append(np.asarray(r.GetSolution(ik.q()), dtype=float).tolist())
                claimed.append(bool(r.is_success()))
            out["cases"][case][name] = {"q": qs, "time": times, "cpu": cpu,
                                       "claimed": claimed}
    with open(dst, "w") as f:
        json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
