"""PlaCo's side of ``benchmarks/diffik.py``, run by a Python that has ``placo`` (own venv).

    <placo python> benchmarks/_diffik_placo.py

A line-oriented worker: it reads one JSON command per line on stdin and answers one JSON line.
``{"setup": {urdf, frame, joints, dt, posture, q_ref}}`` builds the solver (floating base
pinned, a soft frame task of weights 1/1, a soft joints task of weight ``posture`` towards
``q_ref``, joint and velocity limits); ``{"velocities": {qs, targets}}`` returns PlaCo's joint
velocity at each state and target (the QP check; its ``solve`` gives the displacement of the
step, the velocity times ``dt``); ``{"time": {qs, targets, mode, min_time}}``
returns the median µs per step over the states, wall and this thread's CPU time (``mode``
``"fixed"``: the first target;
``"retarget"``: a new target each step, the setter included). A step is: the joint positions
set, ``update_kinematics()``, ``solve(False)``. Imports neither optik nor numpy's random.
"""

from __future__ import annotations

import time

import numpy as np
import placo
from _benchlib import serve


class Worker:
    def setup(self, urdf: str, frame: str, joints: list[str], dt: float, posture: float,
              q_ref: list[float]) -> dict:
        self.robot = placo.RobotWrapper(urdf, placo.Flags.ignore_collisions)
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.dt = dt
        self.frame = self.solver.add_frame_task(frame, np.eye(4))
        self.frame.configure(frame, "soft", 1.0, 1.0)
        self.posture = self.solver.add_joints_task()
        self.posture.set_joints({n: float(v) for n, v in zip(joints, q_ref, strict=True)})
        self.posture.configure("posture", "soft", posture)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self.offset = self.robot.model.nq - len(joints)  # the pinned floating base first
        self.voffset = self.robot.model.nv - len(joints)
        from importlib import metadata

        return {"placo": metadata.version("placo")}

    def _step(self, q: np.ndarray) -> np.ndarray:
        self.robot.state.q[self.offset:] = q
        self.robot.update_kinematics()
        return self.solver.solve(False)

    def velocities(self, qs: list, targets: list) -> dict:
        out = []
        for q, T in zip(qs, targets, strict=True):
            self.frame.T_world_frame = np.asarray(T)
            # solve() gives the step's displacement: the velocity times dt
            out.append((self._step(np.asarray(q))[self.voffset:] / self.solver.dt).tolist())
        return {"v": out}

    def time(self, qs: list, targets: list, mode: str, min_time: float) -> dict:
        Q = [np.asarray(q, dtype=float) for q in qs]
        Ts = [np.asarray(T, dtype=float) for T in targets]
        frame, step = self.frame, self._step
        frame.T_world_frame = Ts[0]
        n = len(Q)
        runs, cpu = [], []
        t_end = time.perf_counter() + min_time
        while time.perf_counter() < t_end or len(runs) < 3:
            t, c = time.perf_counter(), time.thread_time()
            if mode == "fixed":
                for q in Q:
                    step(q)
            else:
                for q, T in zip(Q, Ts, strict=True):
                    frame.T_world_frame = T
                    step(q)
            runs.append((time.perf_counter() - t) / n * 1e6)
            cpu.append((time.thread_time() - c) / n * 1e6)
        return {"us": float(np.median(runs)), "cpu_us": float(np.median(cpu))}


if __name__ == "__main__":
    serve(Worker())
