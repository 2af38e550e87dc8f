"""The compiled one-shot solver, ``method="lm"``: a Levenberg-Marquardt loop with restarts, in C.

Python costs ~16 us per iteration; a whole IK solve of the peers takes 60-350 us. So here the
*whole* solve runs in C: one CasADi function per robot, frame and task kind evaluates the task
error and its Jacobian from the robot's own model,

    e = [p_d - p; log(R_d R^T)] (3 or 6 rows),   J = de/dq (geometric),

and a hand-written C loop (``driver.c`` in this package, with a generated header for the
per-robot part: :mod:`.compiled`, built through :mod:`optik.build`) takes damped
least-squares steps on the weighted error ``W e`` (rotation rows times 0.5 m/rad),

    dq = J_W^T (J_W J_W^T + lambda I)^-1 W e   (a 6 x 6 Cholesky for n >= 6),
    lambda = 0.1 * 1/2 |W e|^2 + 1e-9,

with the joint limits as bounds: a joint the step pushes through a limit stops there and the
other joints are solved again for the rest of the error (an active set, up to 3 passes);
revolute joints with a range wider than a turn are wrapped by whole turns instead of clipped.
It iterates from ``q0`` and then from seeded random starts within the limits, with early exit
at the tolerances (metres for the position, radians for the rotation angle), a restart after
two steps in a row that cut the error by less than 10 % or after ``max_iter`` steps, and a time
budget (the solving thread's CPU time, so that a solve the OS preempts is not cut short; it is
counted once a window of wall time -- a sixteenth of the budget, at most 0.1 ms -- has passed,
so that a short solve never reads the thread's CPU clock, a system call as long as the solve:
a solve takes at least the budget and at most the budget plus the window in CPU time).
``select`` chooses among the solutions found: the first (speed), the closest to ``q0``
(continuity) or the highest manipulability. ``benchmarks/ik_race.py --ablation`` measures what
each of these choices is worth.

:func:`solve_batch_lm` (what :func:`optik.solve_batch` runs for ``lm`` and ``auto``) loops
over many targets in C, on several threads (ctypes releases the GIL), each target with its
own seed derived from its index: the same answers for any number of workers. A long solve or
batch (more than ~0.1 s of work by its bounds) runs its C loop on worker threads while the
caller waits interruptibly: Ctrl-C raises KeyboardInterrupt at once, and the loops stop before
their next start.

With ``scene=`` or ``self_collision=True`` the collision build runs (:mod:`.collision`,
``collision.c``): the ball rows of :mod:`optik.collision` and their gradients in the same C
loop, solutions accepted only when every row clears the margin (the rows are lower bounds of
the exact distances), candidates that reach the target too close pushed along the null space
of the task or replaced by the next start, and every answer judged on the exact geometry by
coal (:func:`optik.solvers.collision.judge`).

Modules: :mod:`.compiled` (the C driver and :class:`CompiledIK`), :mod:`.collision` (the
collision build and the rows' layout), :mod:`.method` (the options, the results, the
registration).
"""

from .compiled import PARAMS, STATS, STATUS, CompiledIK, compiled_ik, driver_header
from .method import METHOD, MODES, OPTIONS, solve_batch_lm

__all__ = ["METHOD", "MODES", "OPTIONS", "PARAMS", "STATS", "STATUS", "CompiledIK",
           "compiled_ik", "driver_header", "solve_batch_lm"]
