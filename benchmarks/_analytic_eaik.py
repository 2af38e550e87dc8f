"""EAIK's side of ``benchmarks/analytic.py``, run by a Python that has ``EAIK`` (own venv).

    <eaik python> benchmarks/_analytic_eaik.py

A line-oriented worker: one JSON command per line on stdin, one JSON line back.
``{"setup": {alpha, a, d}}`` builds ``eaik.IK_DH.DhRobot(alpha, a, d)`` (the same DH table
as optik's); ``{"solve": {poses}}`` returns every solution of each pose (``IK(T).Q``) and
its least-squares flags; ``{"time": {poses, chunk}}`` returns, per chunk of poses, the time
of ``IK(T)`` over the chunk and of the same reading the solutions [s], and the time of
``IK_batched`` over all the poses on one thread (the caller keeps the best of its rounds).
Imports no optik.
"""

from __future__ import annotations

import time

import numpy as np
from _benchlib import serve
from eaik.IK_DH import DhRobot


class Worker:
    def setup(self, alpha: list, a: list, d: list) -> dict:
        from importlib import metadata

        self.bot = DhRobot(np.array(alpha, dtype=float), np.array(a, dtype=float),
                           np.array(d, dtype=float))
        return {"eaik": metadata.version("EAIK")}

    def solve(self, poses: list) -> dict:
        out = []
        for T in poses:
            s = self.bot.IK(np.array(T, dtype=float))
            out.append({"Q": np.asarray(s.Q).tolist(), "ls": np.asarray(s.is_LS).tolist()})
        return {"solutions": out}

    def time(self, poses: list, chunk: int) -> dict:
        """Per chunk: ``IK(T)`` over it; the same reading every solution (``.Q``) [s]; and
        ``IK_batched`` of the whole set on one thread [s] (its C++ loop over the poses)."""
        Ts = [np.array(T, dtype=float) for T in poses]
        ik = self.bot.IK
        times, read = [], []
        for a in range(0, len(Ts), chunk):
            t = time.perf_counter()
            for T in Ts[a:a + chunk]:
                ik(T)
            times.append(time.perf_counter() - t)
            t = time.perf_counter()
            for T in Ts[a:a + chunk]:
                ik(T).Q  # noqa: B018 - the solutions, as a user reads them
            read.append(time.perf_counter() - t)
        t = time.perf_counter()
        self.bot.IK_batched(Ts, 1)
        return {"times": times, "read": read, "batch": time.perf_counter() - t}


if __name__ == "__main__":
    serve(Worker())
