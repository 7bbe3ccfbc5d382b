"""Self-penetration: MuJoCo's own collision detection over a model's collision geoms.

``mj_collision`` after ``mj_kinematics`` finds the contacts of a pose; of those, the ones between geoms of two
bodies that are neither the same body nor parent and child count (MuJoCo leaves out parent–child pairs by
default too, unless its ``filterparent`` flag is off), a contact's depth being −dist. The CS520 rigs' geoms are
visual only (``contype`` = ``conaffinity`` = 0), so on them there is nothing to measure; robot MJCFs have
collision geoms.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray


@dataclass(frozen=True)
class SelfContact:
    """The deepest self-penetration of a pose: ``depth`` (model units, > 0) between bodies ``bodies``."""

    depth: float
    bodies: tuple[int, int]


def has_collision_geoms(model: mujoco.MjModel) -> bool:
    return bool(((model.geom_contype != 0) | (model.geom_conaffinity != 0)).any())


def self_penetration(model: mujoco.MjModel, data: mujoco.MjData) -> SelfContact | None:
    """The deepest contact of ``data``'s pose between bodies that are not parent and child (module docstring),
    None if there is none; runs ``mj_kinematics`` and ``mj_collision`` on ``data``."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    if not data.ncon:
        return None
    contacts = data.contact
    bodies = model.geom_bodyid[contacts.geom]  # (ncon, 2)
    first, second = bodies[:, 0], bodies[:, 1]
    parent = model.body_parentid
    apart = (first != second) & (parent[first] != second) & (parent[second] != first)
    depth = np.where(apart, -contacts.dist, -np.inf)
    deepest = int(np.argmax(depth))
    if not apart.any() or depth[deepest] <= 0:
        return None
    return SelfContact(float(depth[deepest]), (int(first[deepest]), int(second[deepest])))


def clip_self_penetration(model: mujoco.MjModel, qpos: FloatArray) -> tuple[SelfContact | None, int, int]:
    """(the deepest self-contact over the poses ``qpos`` (T, nq), the frame it is in, how many frames have
    one); (None, 0, 0) if none."""
    data = mujoco.MjData(model)
    worst: SelfContact | None = None
    frame = count = 0
    for k, row in enumerate(qpos):
        data.qpos[:] = row
        found = self_penetration(model, data)
        count += found is not None
        if found is not None and (worst is None or found.depth > worst.depth):
            worst, frame = found, k
    return worst, frame, count
