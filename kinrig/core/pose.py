"""Joint transforms read from MuJoCo's data through the naming contract.

The skinning transform of joint j is M_skin(j) = M_global(j) · M_restglobal(j)⁻¹, where M_global is the
joint body's world frame now (``xpos``, ``xmat``) and M_restglobal the same at the ``rest`` keyframe.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.index import KinematicIndex
from kinrig.core.naming import REST_KEY


def rest_qpos(model: mujoco.MjModel) -> NDArray[np.float64]:
    """qpos of the ``rest`` keyframe (the model's qpos0 if it has none)."""
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, REST_KEY)
    return model.key_qpos[key].copy() if key >= 0 else model.qpos0.copy()


def reset_to_rest(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Put ``data`` in the rest pose (targets at their rest positions) and run kinematics."""
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, REST_KEY)
    if key >= 0:
        mujoco.mj_resetDataKeyframe(model, data, key)
    else:
        mujoco.mj_resetData(model, data)
    mujoco.mj_kinematics(model, data)


def joint_rotations(data: mujoco.MjData, index: KinematicIndex) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R (n,3,3), t (n,3)): world rotation and position of each joint body (after ``mj_kinematics``)."""
    return data.xmat[index.body].reshape(-1, 3, 3), data.xpos[index.body]


def rest_frames(model: mujoco.MjModel, index: KinematicIndex) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R (n,3,3), t (n,3)) of each joint body at the rest keyframe."""
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    rotations, positions = joint_rotations(data, index)
    return rotations.copy(), positions.copy()


def skin_transforms(
    data: mujoco.MjData,
    index: KinematicIndex,
    rest_rotations: NDArray[np.float64],
    rest_positions: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(A (n,3,3), b (n,3)) with M_skin(j) p = A_j p + b_j:  A = R Rᵣᵀ,  b = t − A tᵣ."""
    rotations, positions = joint_rotations(data, index)
    linear = rotations @ rest_rotations.transpose(0, 2, 1)
    offset = positions - np.einsum("nij,nj->ni", linear, rest_positions)
    return linear, offset
