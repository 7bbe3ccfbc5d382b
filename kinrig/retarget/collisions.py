"""Self-penetration: MuJoCo's own collision detection over a model's collision geoms.

``mj_collision`` after ``mj_kinematics`` finds the contacts of a pose the model itself would make: its geoms'
``contype``/``conaffinity`` bits, its ``<exclude>`` and ``<pair>`` elements and its flags decide, as in a
simulation. Of those, a contact counts when its two bodies move apart from each other and from the world: with
w(b) the body a body is welded to (``body_weldid``: itself, or the nearest ancestor with a joint), neither w is
the world (a floor, the static scenery), the two w differ, and neither is the w of the other's parent (parent
and child: MuJoCo leaves those out by default too, unless its ``filterparent`` flag is off). A contact's depth
is −dist. The CS520 rigs' geoms are visual only (``contype`` = ``conaffinity`` = 0), so on them there is
nothing to measure; robot MJCFs have collision geoms.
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


def apart_bodies(model: mujoco.MjModel) -> np.ndarray:
    """(nbody, nbody) bool: whether a contact between two bodies counts (module docstring)."""
    weld = model.body_weldid
    parent = weld[model.body_parentid[weld]]  # the weld body of each body's weld body's parent
    one, two = weld[:, None], weld[None, :]
    return np.asarray((one != 0) & (two != 0) & (one != two) & (parent[:, None] != two) & (parent[None, :] != one))


def self_penetration(model: mujoco.MjModel, data: mujoco.MjData, apart: np.ndarray | None = None) -> SelfContact | None:
    """The deepest contact of ``data``'s pose between bodies that move apart (module docstring), None if there
    is none; runs ``mj_kinematics`` and ``mj_collision`` on ``data``; ``apart``: :func:`apart_bodies` of the
    model (made when not given)."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    if not data.ncon:
        return None
    contacts = data.contact
    depth = -contacts.dist
    if depth.max() <= 0:
        return None
    bodies = model.geom_bodyid[contacts.geom]  # (ncon, 2)
    table = apart_bodies(model) if apart is None else apart
    depth[~table[bodies[:, 0], bodies[:, 1]]] = -np.inf
    deepest = int(np.argmax(depth))
    if depth[deepest] <= 0:
        return None
    return SelfContact(float(depth[deepest]), (int(bodies[deepest, 0]), int(bodies[deepest, 1])))


def clip_self_penetration(model: mujoco.MjModel, qpos: FloatArray) -> tuple[SelfContact | None, int, int]:
    """(the deepest self-contact over the poses ``qpos`` (T, nq), the frame it is in, how many frames have
    one); (None, 0, 0) if none. The frames' contacts are gathered first and judged at once (the same rule as
    :func:`self_penetration`)."""
    data = mujoco.MjData(model)
    frames, dists, geoms = [], [], []
    for k, row in enumerate(qpos):
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        if data.ncon:
            contacts = data.contact
            frames.append(np.full(data.ncon, k))
            dists.append(contacts.dist.copy())
            geoms.append(contacts.geom.copy())
    if not frames:
        return None, 0, 0
    frame, depth = np.concatenate(frames), -np.concatenate(dists)
    bodies = model.geom_bodyid[np.concatenate(geoms)]
    counted = apart_bodies(model)[bodies[:, 0], bodies[:, 1]] & (depth > 0)
    if not counted.any():
        return None, 0, 0
    depth = np.where(counted, depth, -np.inf)
    deepest = int(np.argmax(depth))
    worst = SelfContact(float(depth[deepest]), (int(bodies[deepest, 0]), int(bodies[deepest, 1])))
    return worst, int(frame[deepest]), int(np.unique(frame[counted]).size)
