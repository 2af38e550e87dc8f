"""FK + Jacobian timing: optik (compiled CasADi) vs Pinocchio, side by side in one run.

    python3 benchmarks/kinematics.py [--quick]

For Panda and UR5 (URDFs of example-robot-data, base -> tip chains), prints the time per call of
FK alone (``robot.fk`` vs Pinocchio's ``forwardKinematics`` + ``updateFramePlacement``) and of
FK + frame Jacobian for one configuration and per configuration in a batch of 1000, for
optik and Pinocchio, and the ratio optik / Pinocchio (< 1: optik is faster). Goals: a single
call within 10 us, a batch within 1 us per configuration.

The glue table (issue 23) says per entry point -- ``robot.fk``, ``robot.jacobian``,
``robot.fk_jacobian``, ``robot.fk_batch`` (1000 configurations) and the default
``optik.solve`` (``method="lm"`` on a pose target, from a start 0.05 rad away) -- the time of
a call, the time of its compiled kernel and their difference, the glue (goal: <= 1 us). The
kernel of a single evaluation is the per-row time of the same function's C batch loop (the
evaluation alone: no argument checks, no result array); the kernel of ``fk_batch`` its C loop
over the 1000 rows; the kernel of ``solve`` the compiled LM loop's own call (checks, the
loop, the answer array). Each figure is the best of 41 interleaved runs (a shared machine's
load hits the call and its kernel alike).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _benchlib import RACE, environment, erd_dir, interleaved, per_call

import optik


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter timing runs")
    args = ap.parse_args(argv)
    min_time = 0.05 if args.quick else 0.3
    import pinocchio as pin

    print(environment())
    rows = []
    fk_rows = []
    out = {}
    for name in ("panda", "ur5"):
        rel, base, tip = RACE[name]
        path = str(erd_dir() / rel)
        robot = optik.Robot.from_urdf(path, base=base, tip=tip)
        model = pin.buildModelFromUrdf(path)
        data = model.createData()
        fid = model.getFrameId(tip)
        Q = robot.random_configurations(1000, rng=np.random.default_rng(0))
        # Pinocchio's q for each of ours (same joint order for these chains; check it).
        idx = [model.joints[model.getJointId(j)].idx_q for j in robot.joint_names]
        Qp = np.tile(pin.neutral(model), (len(Q), 1))
        Qp[:, idx] = Q
        q, qp = Q[0], Qp[0]
        pin.framesForwardKinematics(model, data, qp)
        np.testing.assert_allclose(robot.fk(q), data.oMf[fid].homogeneous, atol=1e-10)

        def pin_one(qp=qp, model=model, data=data, fid=fid):
            pin.framesForwardKinematics(model, data, qp)
            pin.computeJointJacobians(model, data, qp)
            return data.oMf[fid].homogeneous, pin.getFrameJacobian(
                model, data, fid, pin.LOCAL_WORLD_ALIGNED)

        def pin_batch(Qp=Qp, model=model, data=data, fid=fid):
            for x in Qp:
                pin.framesForwardKinematics(model, data, x)
                pin.computeJointJacobians(model, data, x)
                _ = data.oMf[fid].homogeneous
                pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)

        def pin_fk(qp=qp, model=model, data=data, fid=fid):
            pin.forwardKinematics(model, data, qp)
            return pin.updateFramePlacement(model, data, fid)

        t_f1 = per_call(lambda q=q, robot=robot: robot.fk(q), min_time=min_time)
        t_pf = per_call(pin_fk, min_time=min_time)
        t_o1 = per_call(lambda q=q, robot=robot: robot.fk_jacobian(q), min_time=min_time)
        t_p1 = per_call(pin_one, min_time=min_time)
        t_ob = per_call(lambda Q=Q, robot=robot: robot.fk_jacobian_batch(Q),
                        min_time=min_time) / len(Q)
        t_pb = per_call(pin_batch, min_time=min_time) / len(Q)
        out[name] = glue(robot, q, Q, min_time)
        rows.append((name, t_o1, t_p1, t_ob, t_pb))
        fk_rows.append((name, t_f1, t_pf))
        out[name] |= {"fk_optik": t_f1, "fk_pin": t_pf, "single_optik": t_o1,
                     "single_pin": t_p1, "batch_optik": t_ob, "batch_pin": t_pb,
                     "backend": robot.backend}
    print("\nFK + Jacobian, time per configuration [us] (optik backend: "
          f"{robot.backend})")
    print(f"{'robot':8s} {'single optik':>13s} {'pinocchio':>10s} {'ratio':>6s}   "
          f"{'batch optik':>12s} {'pinocchio':>10s} {'ratio':>6s}")
    for name, a, b, c, d in rows:
        print(f"{name:8s} {a * 1e6:13.2f} {b * 1e6:10.2f} {a / b:6.2f}   "
              f"{c * 1e6:12.3f} {d * 1e6:10.3f} {c / d:6.2f}")
    print("\nFK alone, one configuration [us]: robot.fk(q) vs Pinocchio's forwardKinematics + "
          "updateFramePlacement")
    print(f"{'robot':8s} {'optik':>8s} {'pinocchio':>10s} {'ratio':>6s}")
    for name, a, b in fk_rows:
        print(f"{name:8s} {a * 1e6:8.2f} {b * 1e6:10.2f} {a / b:6.2f}")
    print("\ngoals: single <= 10 us, batch <= 1 us per configuration; pinocchio's batch is a "
          "Python loop (it has no batch call)")
    print("\nGlue per entry point [us]: a call's time minus its compiled kernel's (goal <= 1 us; "
          "best of 41 interleaved runs)")
    print(f"{'robot':8s} {'entry point':32s} {'call':>10s} {'kernel':>10s} {'glue':>8s}")
    for name in out:
        for entry in GLUE_ENTRIES:
            c, k = out[name][f"call_{entry}"], out[name][f"kernel_{entry}"]
            print(f"{name:8s} {GLUE_ENTRIES[entry]:32s} {c * 1e6:10.3f} {k * 1e6:10.3f} "
                  f"{(c - k) * 1e6:8.3f}")
    return out


#: The entry points of the glue table and how they are called.
GLUE_ENTRIES = {"fk": "robot.fk(q)", "jacobian": "robot.jacobian(q)",
                "fk_jacobian": "robot.fk_jacobian(q)", "fk_batch": "robot.fk_batch(Q) (N=1000)",
                "solve": "optik.solve(robot, T, q0=q0)"}


def glue(robot: optik.Robot, q: np.ndarray, Q: np.ndarray, min_time: float) -> dict:
    """``call_<entry>`` and ``kernel_<entry>`` [s] of each of :data:`GLUE_ENTRIES`."""
    from optik.solvers import registry
    from optik.solvers.lm.method import MODES, cached, target_vector

    T = robot.fk(q)
    robot.jacobian(q), robot.fk_jacobian(q)  # compiled (and bound) before timing
    q0 = np.ascontiguousarray(q + 0.05)
    assert optik.solve(robot, T, q0=q0).success
    opts = registry.get("lm").validate({})
    solver = cached(robot, None, "pose")
    td, _ = target_vector(T)
    args = (opts["max_iter"], opts["restarts"] + 1, opts["tol"], opts["tol_angle"],
            opts["timeout"], opts["seed"], MODES[opts["select"]])
    assert solver._call is not None, "the compiled LM loop's extension entry"
    fns: dict = {"call_fk": lambda: robot.fk(q), "call_jacobian": lambda: robot.jacobian(q),
                 "call_fk_jacobian": lambda: robot.fk_jacobian(q),
                 "call_fk_batch": lambda: robot.fk_batch(Q),
                 "call_solve": lambda: optik.solve(robot, T, q0=q0),
                 "kernel_solve": lambda: solver._call(td, q0, *args, solver.params)}
    for entry, kind in (("fk", "fk"), ("jacobian", "jacobian"), ("fk_jacobian", "fk_jacobian")):
        loop = robot.function(kind).checked_batch
        assert loop is not None, "the C batch loop of the extension"
        fns[f"kernel_{entry}"] = lambda loop=loop: loop(Q)
    fns["kernel_fk_batch"] = fns["kernel_fk"]
    t = interleaved(fns, repeat=41, min_time=min_time / 60)
    for entry in ("fk", "jacobian", "fk_jacobian"):
        t[f"kernel_{entry}"] /= len(Q)
    return t


if __name__ == "__main__":
    main(sys.argv[1:])
