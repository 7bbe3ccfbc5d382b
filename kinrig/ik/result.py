"""What a solve reports: how it ended (:class:`Status`), its steps and the handles' remaining errors.

A solve (each piece of a sub-stepped one, each frame of :meth:`~kinrig.ik.IKSolver.follow`) ends in exactly one
way; the reasons are those of the iteration in :mod:`kinrig.ik.levenberg`. ``converged`` is
``status is Status.WITHIN_TOLERANCE``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from kinrig.core.arrays import FloatArray, IntArray


class Status(enum.IntEnum):
    """How a solve ended; with sub-steps, how its last piece ended. An ``IntEnum``, so a :class:`Track`'s
    per-frame codes compare with it directly (``track.status == Status.STALLED``)."""

    #: every weighted handle within ``tol`` of its target, every oriented one within ``orientation_tol``
    WITHIN_TOLERANCE = 0
    #: ``max_iters`` steps taken (rejected ones count) and some handle still out of tolerance
    ITERATION_CAP = 1
    #: no step lowers the weighted error any more (the damping boost passed its cap): a stationary point of the
    #: error, the closest reachable pose to targets out of reach
    STATIONARY = 2
    #: held targets (the same again, from the pose the last solve left): the best step lowers the error norm by
    #: less than ``STALL`` · tol, so the pose stays where it is
    STALLED = 3
    #: a non-finite error or step (NaN or inf in the pose or the targets): nothing non-finite is applied
    NON_FINITE = 4
    #: :meth:`~kinrig.ik.IKSolver.follow` only: the frame's solve would move a DOF further than ``max_change``,
    #: so the frame was moved only part of the way
    CHANGE_CAPPED = 5

    @property
    def message(self) -> str:
        """One line saying what happened."""
        return _MESSAGES[self]


_MESSAGES = {
    Status.WITHIN_TOLERANCE: "every handle within tolerance",
    Status.ITERATION_CAP: "stopped at the iteration cap (max_iters)",
    Status.STATIONARY: "no step lowers the error: the closest reachable pose",
    Status.STALLED: "held targets: no step worth taking, the pose is kept",
    Status.NON_FINITE: "a non-finite error or step: stopped without applying it",
    Status.CHANGE_CAPPED: "moved only part of the way (max_change)",
}


@dataclass(slots=True)
class IKResult:
    """What a solve did: steps taken (all sub-steps together), the final distance of each handle to its target
    (k,) in model units, whether every weighted handle ended within ``tol`` (and every orientation within
    ``orientation_tol``), the final angle to each orientation target (k,) in radians (0 for handles without
    one), and how it ended (``converged`` is ``status is Status.WITHIN_TOLERANCE``; the default status suits a
    converged result only)."""

    iterations: int
    errors: FloatArray
    converged: bool
    orientation_errors: FloatArray = field(default_factory=lambda: np.zeros(0))
    status: Status = Status.WITHIN_TOLERANCE

    def __post_init__(self) -> None:
        if bool(self.converged) != (self.status is Status.WITHIN_TOLERANCE):
            raise ValueError(f"status: {self.status.name} contradicts converged={self.converged}")


@dataclass(slots=True)
class Track:
    """What :meth:`~kinrig.ik.IKSolver.follow` did, per frame: the poses (F, nq), each handle's distance to its
    target (F, k) in model units, whether every handle ended within tolerance (F,), whether the frame was capped
    by ``max_change`` (F,), the steps taken (F,), the angle to each orientation target (F, k) in radians, and
    how each frame ended (F,): :class:`Status` codes (``Status(track.status[f])``; a capped frame is
    ``CHANGE_CAPPED``)."""

    poses: FloatArray
    errors: FloatArray
    converged: NDArray[np.bool_]
    capped: NDArray[np.bool_]
    iterations: IntArray
    orientation_errors: FloatArray
    status: NDArray[np.int8] = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
