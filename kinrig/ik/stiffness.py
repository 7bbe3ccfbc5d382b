"""Per-DOF stiffness K of the IK step, and the default rule that makes posing local.

The damped step of :mod:`kinrig.ik.joint_step` is ``(JᵀJ + λK) Δθ = Jᵀr`` with K = diag(k_d) > 0 — the course's
Tikhonov term with a weight per DOF: a DOF of stiffness k moves as if the damping were k times larger, so
stiff joints (the trunk) leave the work to light ones (the limb being dragged). K = I is the course's rule.

**Where K comes from** (per joint of the index, for all its DOFs: a rig joint's three hinges, a robot body's
joints): an explicit ``stiffness=`` argument; else the
model's custom numeric ``kinrig_stiffness`` (the converter writes it from ``jointInfo.txt``'s ``stiffness K``
entries), where it is > 0; else the default rule

    k_j = min(G^(h_j − 1), K_max),    G = ``GROWTH`` = 100, K_max = ``MAX_STIFFNESS`` = 10⁶,

with h_j the number of the solver's handles that joint j moves (a joint handle is moved by its strict
ancestors, a vertex handle by its skinning joints and their ancestors). A limb's own joints (h ≤ 1) keep
k = 1; a spine carrying both arms is 100 times stiffer, a pelvis carrying five handles 10⁶. The solver
relaxes the stiffness to 1 for a solve in which no handle is held, and within a solve when the light joints
cannot make the move (see :mod:`kinrig.ik.levenberg`), so even that pelvis still turns when every target moves
with the whole body.

Why this rule, and the measurements that chose G: docs/ik.md ("Stiffness is a preference").

**Pinning** is k = ∞: the DOF is left out of the step entirely (its column scale below is 0).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.index import KinematicIndex
from kinrig.ik.handles import Handle, VertexHandle

GROWTH = 100.0
MAX_STIFFNESS = 1e6


def ancestors(parents: IntArray, joint: int) -> list[int]:
    """The strict ancestors of ``joint``, nearest first."""
    found, j = [], int(parents[joint])
    while j >= 0:
        found.append(j)
        j = int(parents[j])
    return found


def movers(parents: IntArray, handle: Handle) -> set[int]:
    """The rig joints whose rotation moves ``handle``."""
    if isinstance(handle, VertexHandle):
        joints = {int(j) for j in handle.joints}
        for j in list(joints):
            joints.update(ancestors(parents, j))
        return joints
    return set(ancestors(parents, int(handle)))


def default_stiffness(parents: IntArray, handles: Sequence[Handle]) -> FloatArray:
    """(n,) k_j = min(GROWTH^(h_j − 1), MAX_STIFFNESS) (1 where h_j ≤ 1), h_j the number of ``handles`` joint j
    moves."""
    count = np.zeros(parents.size)
    for handle in handles:
        for j in movers(parents, handle):
            count[j] += 1
    return np.asarray(np.minimum(GROWTH ** np.maximum(count - 1.0, 0.0), MAX_STIFFNESS), dtype=np.float64)


def joint_stiffness(index: KinematicIndex, handles: Sequence[Handle]) -> FloatArray:
    """(n,) the model's stiffness per rig joint: its ``kinrig_stiffness`` where > 0, else the default rule."""
    rule = default_stiffness(index.parents, handles)
    if index.stiffness is None:
        return rule
    return np.where(index.stiffness > 0, index.stiffness, rule)


def dof_stiffness(
    model: mujoco.MjModel, index: KinematicIndex, handles: Sequence[Handle], value: ArrayLike | None
) -> FloatArray:
    """(nv,) per-DOF stiffness from ``value``: None (the model's, :func:`joint_stiffness`), a number, an (n,)
    array per rig joint or an (nv,) array per DOF. Raises ValueError unless positive and finite."""
    per_joint = joint_stiffness(index, handles) if value is None else np.array(value, dtype=np.float64)
    if per_joint.ndim == 0:
        per_joint = np.full(index.num_joints, float(per_joint))
    if per_joint.shape == (index.num_joints,):
        given = np.ones(model.nv)  # (a DOF of no joint of the index keeps 1)
        owned = index.dof_joint >= 0
        given[owned] = per_joint[index.dof_joint[owned]]
    else:
        given = per_joint
    if given.shape != (model.nv,):
        raise ValueError(
            f"stiffness must be a number or have shape ({index.num_joints},) per joint or ({model.nv},) per DOF, "
            f"got {given.shape}"
        )
    if not np.isfinite(given).all() or (given <= 0).any():
        raise ValueError("stiffness must be positive and finite (pin a joint to freeze it)")
    return given


def limb(parents: IntArray, handles: Sequence[int], handle: int) -> list[int]:
    """The limb of joint handle ``handle``: it and its ancestors up to (not including) the first ancestor
    of another of ``handles`` — the joints a drag of that handle alone should move."""
    shared: set[int] = set()
    for other in handles:
        if other != handle:
            shared.update([other, *ancestors(parents, other)])
    chain = []
    for joint in [handle, *ancestors(parents, handle)]:
        if joint in shared:
            break
        chain.append(joint)
    return chain
