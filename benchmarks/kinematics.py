"""FK + Jacobian timing: optik (compiled CasADi) vs Pinocchio, side by side in one run.

    python3 benchmarks/kinematics.py [--quick]

For Panda and UR5 (URDFs of example-robot-data, base -> tip chains), prints the time per call of
FK alone (``robot.fk`` vs Pinocchio's ``forwardKinematics`` + ``updateFramePlacement``) and of
FK + frame Jacobian for one configuration and per configuration in a batch of 1000, for
optik and Pinocchio, and the ratio optik / Pinocchio (< 1: optik is faster). Goals: a single
call within 10 us, a batch within 1 us per configuration.

The glue table (issue 23) says per entry point -- ``robot.fk``, ``robot.jacobian``,
``robot.fk_jacobian``, the first two for a named frame, ``robot.fk_batch`` and
``robot.jacobian_batch`` (1000 configurations, per row) and the default ``optik.solve``
(on a pose target, from a start 0.05 rad away; also with the loop's default options spelt
out: the options path, goal <= 1.5 us; and through the Python function behind its C entry,
for comparison) -- the time of a call, the time of its compiled
kernel, their difference (the glue; goal: <= 1 us), Pinocchio's time for the same and the
ratio of the call to it, all in one interleaved run, with the machine's load. The
kernel of a single evaluation is the per-row time of the same function's C batch loop (the
evaluation alone: no argument checks, no result array); the kernel of a batch its C loop over
the rows; the kernel of ``solve`` the per-target time of the compiled LM loop's C batch over
copies of the same target and start (no Python per target). Each figure is the best of 41
interleaved runs (a shared machine's load hits the call and its kernel alike).
"""

from __future__ import annotations

import argparse
import os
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
    load0 = os.getloadavg()[0]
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
        named = robot.model.frames[-3]  # the named frame of the glue table (same name there)
        pid = model.getFrameId(named)
        pin.framesForwardKinematics(model, data, qp)
        np.testing.assert_allclose(robot.fk(q, named), data.oMf[pid].homogeneous, atol=1e-10)
        out[name] = glue(robot, q, Q, min_time, pin_glue(pin, model, data, (fid, pid), qp, Qp))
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
    out["load"] = (load0, os.getloadavg()[0])
    print("\ngoals: single <= 10 us, batch <= 1 us per configuration; pinocchio's batch is a "
          "Python loop (it has no batch call)")
    print("\nGlue per entry point [us]: a call's time minus its compiled kernel's (goal <= 1 us), "
          "and the call against Pinocchio's equivalent (best of 41 interleaved runs; load "
          f"average {out['load'][0]:.1f} before, {out['load'][1]:.1f} after, "
          f"{os.cpu_count()} cores)")
    print(f"{'robot':8s} {'entry point':48s} {'call':>9s} {'kernel':>9s} {'glue':>7s} "
          f"{'pinocchio':>10s} {'ratio':>6s}")
    for name in ("panda", "ur5"):
        for entry, label in GLUE_ENTRIES.items():
            c, k = out[name][f"call_{entry}"], out[name][f"kernel_{entry}"]
            p = out[name].get(f"pin_{entry}")
            peer = f"{p * 1e6:10.3f} {c / p:6.2f}" if p else f"{'--':>10s} {'--':>6s}"
            print(f"{name:8s} {label:48s} {c * 1e6:9.3f} {k * 1e6:9.3f} {(c - k) * 1e6:7.3f} "
                  f"{peer}")
    print("(kernel: fk / jacobian / fk_jacobian and their named-frame and batch forms, the "
          "per-row time of the function's C batch loop; solve, the per-target time of the "
          "compiled LM loop's C batch over the same target and start -- no Python per row. "
          "Pinocchio: forwardKinematics + updateFramePlacement; computeFrameJacobian; "
          "framesForwardKinematics + computeJointJacobians + getFrameJacobian; the batches "
          "as Python loops of those, per row; no peer for solve)")
    return out


#: The entry points of the glue table and how they are called.
GLUE_ENTRIES = {"fk": "robot.fk(q)", "jacobian": "robot.jacobian(q)",
                "fk_jacobian": "robot.fk_jacobian(q)",
                "fk_named": "robot.fk(q, frame) (a named frame)",
                "jacobian_named": "robot.jacobian(q, frame)",
                "fk_batch": "robot.fk_batch(Q) (per row, N=1000)",
                "jacobian_batch": "robot.jacobian_batch(Q) (per row)",
                "solve": "optik.solve(robot, T, q0=q0)",
                "solve_options": "the same, tol=1e-6, max_iter=20, timeout=0.005",
                "solve_python": "optik.solve's Python function (no C entry)"}


def pin_glue(pin: object, model: object, data: object, fids: tuple[int, int], qp: np.ndarray,
             Qp: np.ndarray) -> dict:
    """Pinocchio's equivalent of each entry point of :data:`GLUE_ENTRIES` (not ``solve``)."""
    fid, pid = fids
    P = pin  # (the module: attributes read once here)
    fk, upd, jac = P.forwardKinematics, P.updateFramePlacement, P.computeFrameJacobian  # type: ignore[attr-defined]
    world = P.LOCAL_WORLD_ALIGNED  # type: ignore[attr-defined]
    ffk, jj, gfj = (P.framesForwardKinematics, P.computeJointJacobians,  # type: ignore[attr-defined]
                    P.getFrameJacobian)  # type: ignore[attr-defined]

    def fk_jacobian() -> None:
        ffk(model, data, qp)
        jj(model, data, qp)
        gfj(model, data, fid, world)

    def fk_rows() -> None:
        for x in Qp:
            fk(model, data, x)
            upd(model, data, fid)

    def jacobian_rows() -> None:
        for x in Qp:
            jac(model, data, x, fid, world)

    return {"pin_fk": lambda: (fk(model, data, qp), upd(model, data, fid)),
            "pin_jacobian": lambda: jac(model, data, qp, fid, world),
            "pin_fk_jacobian": fk_jacobian,
            "pin_fk_named": lambda: (fk(model, data, qp), upd(model, data, pid)),
            "pin_jacobian_named": lambda: jac(model, data, qp, pid, world),
            "pin_fk_batch": fk_rows, "pin_jacobian_batch": jacobian_rows}


def lm_kernel(robot: optik.Robot, T: np.ndarray, q0: np.ndarray, n: int = 100
              ) -> tuple[object, int]:
    """A call of the compiled LM loop's C batch over ``n`` copies of one target and start
    (the default options; ctypes, no Python per row), and ``n``: the kernel of the default
    solve is its time / n. Checked to give the default solve's answer."""
    from optik.solvers.lm.method import _default_args, cached, target_vector

    solver = cached(robot, None, "pose")
    td, _ = target_vector(T)
    TD = np.ascontiguousarray(np.tile(td, (n, 1)))
    q0c = np.ascontiguousarray(q0)
    Q, S = np.empty((n, robot.dof)), np.empty((n, solver.n_stats))
    stop = np.zeros(1, dtype=np.intc)
    max_iter, starts, tol_p, tol_r, budget, seed, mode = _default_args()
    args = (TD.ctypes.data, 16, q0c.ctypes.data, 0, n, 0, max_iter, starts, tol_p, tol_r,
            budget, seed, mode, solver.params.ctypes.data, stop.ctypes.data, Q.ctypes.data,
            S.ctypes.data)
    run = solver._batch
    run(*args)
    res = optik.solve(robot, T, q0=q0)
    assert Q[0].tobytes() == res.q.tobytes() and S[0, 1] == res.iterations
    keep = (TD, q0c, Q, S, stop, solver.params)  # args holds their addresses only

    def kernel(keep: tuple = keep) -> None:
        run(*args)

    return kernel, n


def glue(robot: optik.Robot, q: np.ndarray, Q: np.ndarray, min_time: float, pin_fns: dict
         ) -> dict:
    """``call_<entry>``, ``kernel_<entry>`` and ``pin_<entry>`` [s] of :data:`GLUE_ENTRIES`
    (per row for the batches), measured in one interleaved run."""
    frame = robot.model.frames[-3]  # a named frame (not the tip)
    T = robot.fk(q)
    q0 = np.ascontiguousarray(q + 0.05)
    assert optik.solve(robot, T, q0=q0).success and optik.solve(robot, T, q0=q0).success
    for entry in ("fk", "jacobian", "fk_jacobian"):  # compiled and bound before timing
        getattr(robot, entry)(q), getattr(robot, entry)(q, frame)
    robot.fk_batch(Q), robot.jacobian_batch(Q)
    solve_kernel, n = lm_kernel(robot, T, q0)
    solve = optik.solve
    python_solve = getattr(solve, "__wrapped__", solve)  # (the function behind the C entry)
    fns: dict = {"call_fk": lambda: robot.fk(q), "call_jacobian": lambda: robot.jacobian(q),
                 "call_fk_jacobian": lambda: robot.fk_jacobian(q),
                 "call_fk_named": lambda: robot.fk(q, frame),
                 "call_jacobian_named": lambda: robot.jacobian(q, frame),
                 "call_fk_batch": lambda: robot.fk_batch(Q),
                 "call_jacobian_batch": lambda: robot.jacobian_batch(Q),
                 "call_solve": lambda: solve(robot, T, q0=q0), "kernel_solve": solve_kernel,
                 "call_solve_options": lambda: solve(robot, T, q0=q0, tol=1e-6, max_iter=20,
                                                     timeout=0.005),
                 "call_solve_python": lambda: python_solve(robot, T, q0=q0),
                 **pin_fns}
    for entry, kind, at in (("fk", "fk", None), ("jacobian", "jacobian", None),
                            ("fk_jacobian", "fk_jacobian", None), ("fk_named", "fk", frame),
                            ("jacobian_named", "jacobian", frame)):
        loop = robot.function(kind, at).checked_batch
        assert loop is not None, "the C batch loop of the extension"
        fns[f"kernel_{entry}"] = lambda loop=loop: loop(Q)
    fns["kernel_fk_batch"] = fns["kernel_fk"]
    fns["kernel_jacobian_batch"] = fns["kernel_jacobian"]
    t = interleaved(fns, repeat=41, min_time=min_time / 60)
    rows = len(Q)
    for key in list(t):
        if (key.startswith("kernel_") and key != "kernel_solve") or key in (
                "call_fk_batch", "call_jacobian_batch", "pin_fk_batch", "pin_jacobian_batch"):
            t[key] /= rows
    t["kernel_solve"] /= n
    t["kernel_solve_options"] = t["kernel_solve"]  # (the defaults spelt out: the same loop)
    t["kernel_solve_python"] = t["kernel_solve"]
    return t


if __name__ == "__main__":
    main(sys.argv[1:])
