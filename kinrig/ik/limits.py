"""Joint ranges from the model, and the rule that keeps every step inside them.

A hinge d with ``jnt_limited`` has the range [lo_d, hi_d] (``jnt_range``, radians). After a step rule
proposes Δθ, any DOF whose θ_d + Δθ_d would leave its range is *held*: its Jacobian column is zeroed (so the
rules give it Δθ_d = 0, and the other DOFs take up its share of the motion) and the step is solved again.
A few rounds of that, then a final clip θ ← clip(θ + Δθ, lo, hi), so no solve ever returns an angle outside
its range (the clip only acts on rounding or when the rounds ran out).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.arrays import FloatArray

HOLD_ROUNDS = 3


class JointLimits:
    """Per-DOF ranges (qpos order == dof order for the hinge models kinrig builds); ±inf where free.

    The checks run on whole (nv,) vectors with preallocated buffers: cheaper than indexing the limited DOFs.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.lower = np.full(model.nv, -np.inf)
        self.upper = np.full(model.nv, np.inf)
        ranged = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        for j in range(model.njnt):
            if model.jnt_limited[j] and int(model.jnt_type[j]) in ranged:
                dof = model.jnt_dofadr[j]
                self.lower[dof], self.upper[dof] = model.jnt_range[j]
        self.limited = np.flatnonzero(np.isfinite(self.lower) | np.isfinite(self.upper))
        #: False when no DOF has a range: the solver then skips this module entirely
        self.active = bool(self.limited.size)
        self._after = np.zeros(model.nv)
        self._below = np.zeros(model.nv, dtype=bool)
        self._above = np.zeros(model.nv, dtype=bool)
        self._marked = np.zeros(model.nv, dtype=bool)

    def clip(self, position: FloatArray) -> None:
        """Clip ``position`` (nv,) into the ranges, in place (free DOFs have ±inf bounds)."""
        np.maximum(position, self.lower, out=position)
        np.minimum(position, self.upper, out=position)

    def violations(self, position: FloatArray, step: FloatArray) -> NDArray[np.int64]:
        """DOFs (indices) whose θ + Δθ leaves the range."""
        after = np.add(position, step, out=self._after)
        below = np.less(after, self.lower, out=self._below)
        above = np.greater(after, self.upper, out=self._above)
        np.logical_or(below, above, out=below)
        return np.flatnonzero(below) if np.count_nonzero(below) else _NONE  # (count_nonzero: ⅓ of .any()'s time)

    def mask(self, dofs: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(nv,) True at ``dofs``, in a preallocated buffer."""
        self._marked.fill(False)
        self._marked[dofs] = True
        return self._marked

    def outside(self, position: FloatArray, step: FloatArray, where: NDArray[np.bool_]) -> bool:
        """Whether θ + Δθ leaves the range on a DOF where ``where`` is True; ``where`` becomes those DOFs."""
        after = np.add(position, step, out=self._after)
        below = np.less(after, self.lower, out=self._below)
        above = np.greater(after, self.upper, out=self._above)
        np.logical_or(below, above, out=below)
        np.logical_and(below, where, out=where)
        return bool(np.count_nonzero(where))

    def clip_step(self, position: FloatArray, step: FloatArray) -> None:
        """Shorten ``step`` in place so that θ + Δθ stays in range."""
        after = np.add(position, step, out=self._after)
        self.clip(after)
        np.subtract(after, position, out=step)


_NONE = np.zeros(0, dtype=np.int64)
