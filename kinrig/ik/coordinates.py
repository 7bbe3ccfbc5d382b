"""The pose θ = ``qpos`` (nq) and the step Δθ (nv, one per DOF): how a step moves a pose, and the step between poses.

For hinges and slides a DOF is one qpos number and a step adds, θ ← θ + Δθ. A ball joint's qpos is a unit
quaternion q (4 numbers, 3 DOFs: an angular velocity ω) and a free joint's a position and a quaternion (7
numbers, 6 DOFs), so for them

    θ ⊕ Δθ:  p ← p + Δp,   q ← q ⊗ exp(ω / 2)          (``mj_integratePos`` with dt = 1, q renormalised)
    θ₂ ⊖ θ₁: the Δθ with θ₁ ⊕ Δθ = θ₂                   (``mj_differentiatePos``)

(ω in the joint's local frame, MuJoCo's convention; the Jacobians ``mj_jac*`` give are columns of the same DOFs).
A model without balls and free joints (nq = nv: every kinrig rig) keeps the plain sum and difference, exactly.

:meth:`Coordinates.position` gives the pose in DOF space for the joint ranges (:mod:`kinrig.ik.limits`): the
qpos number of each hinge and slide DOF, 0 for the DOFs of balls and free joints (which have no range).
"""

from __future__ import annotations

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray


class Coordinates:
    """θ ⊕ Δθ and θ₂ ⊖ θ₁ on ``model`` (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        #: qpos and dof coincide (no ball or free joint): plain vector arithmetic
        self.flat = model.nq == model.nv
        scalar = [
            j
            for j in range(model.njnt)
            if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        ]
        self._scalar_dofs = model.jnt_dofadr[scalar].astype(np.int64)
        self._scalar_qpos = model.jnt_qposadr[scalar].astype(np.int64)
        self._position = np.zeros(model.nv)

    def integrate(self, qpos: FloatArray, step: FloatArray) -> None:
        """θ ← θ ⊕ Δθ, in place."""
        if self.flat:
            qpos += step
        else:
            mujoco.mj_integratePos(self.model, qpos, step, 1.0)

    def difference(self, out: FloatArray, start: FloatArray, end: FloatArray) -> FloatArray:
        """``out`` (nv,) = end ⊖ start: the step from pose ``start`` to pose ``end``."""
        if self.flat:
            np.subtract(end, start, out=out)
        else:
            mujoco.mj_differentiatePos(self.model, out, 1.0, start, end)
        return out

    def position(self, qpos: FloatArray) -> FloatArray:
        """The pose in DOF space (nv,): ``qpos`` itself when flat, else a buffer with each hinge's and slide's
        qpos number and 0 for the other DOFs (overwritten by the next call)."""
        if self.flat:
            return qpos
        self._position[self._scalar_dofs] = qpos[self._scalar_qpos]
        return self._position
