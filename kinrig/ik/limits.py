"""Joint ranges from the model, and the rule that keeps every step inside them.

A hinge d with ``jnt_limited`` has the range [lo_d, hi_d] (``jnt_range``, radians). After a step rule
proposes Δθ, any DOF whose θ_d + Δθ_d would leave its range is *held*: its Jacobian column is zeroed (so the
rules give it Δθ_d = 0, and the other DOFs take up its share of the motion) and the step is solved again.
A few rounds of that, then a final clip θ ← clip(θ + Δθ, lo, hi), so no solve ever returns an angle outside
its range (the clip only acts on rounding or when the rounds ran out).

The ranges are per DOF (:func:`kinrig.core.index.dof_ranges`: hinges and slides with ``jnt_limited``); the checks
run on the pose in DOF space (:meth:`kinrig.ik.coordinates.Coordinates.position`), and :meth:`JointLimits.clip_pose`
clips a whole qpos. A ball joint with a range (its largest rotation angle, MuJoCo's ``range="0 φ_max"``) is not
held: after each step its rotation is shortened to φ_max about the same axis (a projection onto the cone).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.arrays import FloatArray
from kinrig.core.index import dof_ranges

HOLD_ROUNDS = 3


class JointLimits:
    """Per-DOF ranges (nv,), ±inf where free, and the same per qpos number (nq,) for :meth:`clip_pose`.

    The checks run on whole (nv,) vectors with preallocated buffers: cheaper than indexing the limited DOFs.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.lower, self.upper = dof_ranges(model)
        if model.nq == model.nv:  # qpos order == dof order (no ball or free joint): one set of bounds
            self.pose_lower, self.pose_upper = self.lower, self.upper
        else:
            self.pose_lower, self.pose_upper = np.full(model.nq, -np.inf), np.full(model.nq, np.inf)
            for j in range(model.njnt):
                if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                    dof, address = model.jnt_dofadr[j], model.jnt_qposadr[j]
                    self.pose_lower[address], self.pose_upper[address] = self.lower[dof], self.upper[dof]
        self.limited = np.flatnonzero(np.isfinite(self.lower) | np.isfinite(self.upper))
        #: (qpos address, largest angle) of each ball joint with a range: its rotation angle is clipped
        self.balls = [
            (int(model.jnt_qposadr[j]), float(model.jnt_range[j][1]))
            for j in range(model.njnt)
            if model.jnt_limited[j] and int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_BALL)
        ]
        #: False when no DOF has a range: the solver then skips this module entirely
        self.active = bool(self.limited.size) or bool(self.balls)
        self._after = np.zeros(model.nv)
        self._below = np.zeros(model.nv, dtype=bool)
        self._above = np.zeros(model.nv, dtype=bool)
        self._marked = np.zeros(model.nv, dtype=bool)

    def clip(self, position: FloatArray) -> None:
        """Clip ``position`` (nv,) into the ranges, in place (free DOFs have ±inf bounds)."""
        np.maximum(position, self.lower, out=position)
        np.minimum(position, self.upper, out=position)

    def clip_pose(self, qpos: FloatArray) -> None:
        """Clip a whole pose ``qpos`` (nq,) into the ranges, in place; a ball joint's rotation q = (cos φ/2,
        sin φ/2 · u) beyond its largest angle φ_max is brought back to (cos φ_max/2, sin φ_max/2 · u)."""
        np.maximum(qpos, self.pose_lower, out=qpos)
        np.minimum(qpos, self.pose_upper, out=qpos)
        for address, largest in self.balls:
            quat = qpos[address : address + 4]
            if quat[0] < 0:
                quat *= -1.0  # the same rotation, the short way round
            sine = math.hypot(quat[1], quat[2], quat[3])
            if 2.0 * math.atan2(sine, quat[0]) > largest:
                quat[1:] *= math.sin(largest / 2) / sine
                quat[0] = math.cos(largest / 2)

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
