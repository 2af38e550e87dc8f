"""The per-step, time-driven family: one velocity (or increment) per control period ``dt``.

One home for every solver that commands a joint velocity at each sample of a reference and
integrates it:

- :mod:`.diffik`: :class:`DiffIK`, the per-step QP (weighted tasks, strict priorities, joint
  position / velocity limits and user rows, any QP backend), its :class:`StepResult`, and the
  classical :func:`projection_step` baseline; ``method="qp"`` (:mod:`optik.solvers.qp`)
  iterates it to convergence;
- :mod:`.schemes`: the lecture's closed-loop IK schemes (pseudo-inverse with feed-forward and
  a null-space term, Jacobian transpose, on-line Newton) and :class:`DiffIKScheme`, the QP as
  one of them;
- :mod:`.trajectories`: the references ``t -> (x_d, xdot_d)``;
- :mod:`.tracking`: the one tracking loop (:func:`track`, and :meth:`DiffIK.track`) and its
  one result type, :class:`TrackResult` (:class:`TrackBatchResult` for
  :meth:`DiffIK.track_batch`, ``N`` runs at once);
- :mod:`.clik`: the documented ``optik.clik`` namespace (schemes, trajectories, loop).

The step algebra they share with the classical iterations (pseudo-inverses, Newton and DLS
steps) is :mod:`optik.solvers.linalg`. Every period is named ``dt`` [s].
"""

from . import clik, diffik, schemes, tracking, trajectories
from .diffik import DiffIK, DiffIKScheme, InfeasibleStepError, StepResult, projection_step
from .tracking import RUN_STATUSES, TrackBatchResult, TrackResult, track

__all__ = [
    "RUN_STATUSES",
    "DiffIK",
    "DiffIKScheme",
    "InfeasibleStepError",
    "StepResult",
    "TrackBatchResult",
    "TrackResult",
    "clik",
    "diffik",
    "projection_step",
    "schemes",
    "track",
    "tracking",
    "trajectories",
]
