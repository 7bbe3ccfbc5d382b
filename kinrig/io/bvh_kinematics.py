"""Forward kinematics of a BVH skeleton: world frames of every joint in every frame, all frames at once.

A joint's local rotation is the product of its rotation channels **in the order they are listed**, the first
leftmost (intrinsic rotations: for ``Zrotation Yrotation Xrotation``, ``R = R_z(θz) · R_y(θy) · R_x(θx)``); its
local translation t_local is its ``OFFSET`` plus its position channels (zero without them). World frames follow
parent first, with rotations as unit quaternions (w, x, y, z)::

    q_j = q_parent ⊗ q_local,    p_j = p_parent + R(q_parent) · t_local.

Layout. The rotations are whole (4, J, F) component arrays and the products run on them with the in-place
kernels of :mod:`kinrig.core.rotations` (``multiply_into``, ``turn_into``, ``rotate_into``). The joints are put
in depth order once per skeleton (:func:`_plan`, cached), so one depth's joints are a slice of those arrays
(views, not gathers and scatters); the local rotations of all joints with the same channel axes are built
together (in place where they fill consecutive slots, the usual case); the leaves without rotation channels
(End Sites) come last, all in one step. Results go back to file order, frame-major, in one scatter each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.rotations import multiply_into, rotate_into, turn_into


@dataclass(frozen=True)
class _Plan:
    """How the FK of one skeleton runs. Slots: the joints in depth order (the joints of one depth are a
    slice), then the leaves without rotation channels (End Sites: their frames follow from their parents'
    once the rest is known, all in one step); the joints with rotation channels grouped by their axes."""

    order: IntArray  # (J,) slot -> file joint
    roots: int  # slots 0 .. roots - 1 hold the joints of depth 0
    #: each step after the roots: (first slot, end slot, its joints' parents: a slice of slots where they are
    #: consecutive, else their slots, and whether no joint of it has rotation channels)
    levels: list[tuple[int, int, slice | IntArray, bool]]
    groups: list[tuple[tuple[int, ...], IntArray, IntArray]]  # (axes, slots, columns (turns, joints))
    fixed: IntArray  # slots of the joints without rotation channels
    positions: list[tuple[int, int, int]]  # (axis, slot, column) of each position channel


@lru_cache(maxsize=16)
def _plan(parents: tuple[int, ...], channels: tuple[tuple[str, ...], ...], first: tuple[int, ...]) -> _Plan:
    count = len(parents)
    depth = [0] * count
    for j, parent in enumerate(parents):  # parents come first in a BVH file
        depth[j] = depth[parent] + 1 if parent >= 0 else 0
    rotating = [any(name.endswith("rotation") for name in names) for names in channels]
    parent_of_some = {parent for parent in parents if parent >= 0}
    tail = [j for j in range(count) if depth[j] > 0 and not rotating[j] and j not in parent_of_some]
    chain = sorted(set(range(count)) - set(tail), key=lambda j: (depth[j], j))
    order = np.array(chain + tail, dtype=np.int64)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(count)
    parent_array = np.array(parents, dtype=np.int64)

    def step(start: int, stop: int) -> tuple[int, int, slice | IntArray, bool]:
        parent_slots = inverse[parent_array[order[start:stop]]]
        low = int(parent_slots[0])
        consecutive = np.array_equal(parent_slots, np.arange(low, low + stop - start))
        parents_at = slice(low, low + stop - start) if consecutive else parent_slots  # a slice: views, no gathers
        return start, stop, parents_at, not any(rotating[j] for j in order[start:stop].tolist())

    chain_depth = [depth[j] for j in chain]
    roots = chain_depth.count(0)
    levels = [
        step(chain_depth.index(level), len(chain_depth) - chain_depth[::-1].index(level))
        for level in range(1, max(chain_depth, default=0) + 1)
    ]
    if tail:
        levels.append(step(len(chain), count))
    members: dict[tuple[int, ...], list[tuple[int, list[int]]]] = {}  # axes -> (slot, their columns)
    positions, fixed = [], []
    for slot, j in enumerate(order.tolist()):
        axes, columns = [], []
        for k, name in enumerate(channels[j]):
            if name.endswith("rotation"):
                axes.append("XYZ".index(name[0]))
                columns.append(first[j] + k)
            else:
                positions.append(("XYZ".index(name[0]), slot, first[j] + k))
        if axes:
            members.setdefault(tuple(axes), []).append((slot, columns))
        else:
            fixed.append(slot)
    groups = [
        (axes, np.array([slot for slot, _ in group]), np.array([columns for _, columns in group]).T)
        for axes, group in members.items()
    ]
    return _Plan(order, roots, levels, groups, np.array(fixed, dtype=np.int64), positions)


def _local_rotations(plan: _Plan, values: FloatArray) -> FloatArray:
    """(4, J, F) each joint's rotation (in depth order) in its parent's frame as unit quaternions: the
    product of its rotation channels in listed order, q ← q ⊗ (cos ½θ, sin ½θ · e_k) for each listed channel
    (axis e_k, angle θ), for all joints with the same channel axes at once."""
    frames = values.shape[0]
    local = np.empty((4, plan.order.size, frames))
    local[:, plan.fixed] = 0.0
    local[0, plan.fixed] = 1.0
    scale = math.radians(1.0) / 2  # ½θ = radians(θ) / 2, exactly
    for axes, slots, columns in plan.groups:
        low = int(slots[0])
        in_place = np.array_equal(slots, np.arange(low, low + slots.size))  # the usual case: one group
        q = local[:, low : low + slots.size] if in_place else np.empty((4, slots.size, frames))
        scratch = np.empty((3, slots.size, frames))
        for turn, k in enumerate(axes):
            half = np.multiply(values.T[columns[turn]], scale)
            turn_into(q, k, half, first=turn == 0, scratch=scratch)
        if not in_place:
            local[:, slots] = q
    return local


def forward_kinematics(
    parents: IntArray,
    offsets: FloatArray,
    channels: list[tuple[str, ...]],
    first: IntArray,
    values: FloatArray,
    world: bool = True,
) -> tuple[FloatArray, FloatArray | None, FloatArray]:
    """World positions (F, J, 3) and rotations (None unless ``world``), and local rotations, as unit
    quaternions (F, J, 4) (w, x, y, z), for channel ``values`` (F, C) (degrees, file units) of the skeleton
    ``parents`` (J,), ``offsets`` (J, 3), ``channels`` (names per joint) whose columns start at ``first`` (J,)
    (module docstring)."""
    plan = _plan(tuple(parents.tolist()), tuple(channels), tuple(first.tolist()))
    frames, joints, roots = values.shape[0], plan.order.size, plan.roots
    local = _local_rotations(plan, values)
    rest = offsets[plan.order].T[:, :, None]  # (3, J, 1)
    moving = any(slot >= roots for _, slot, _ in plan.positions)
    translations = np.repeat(rest, frames, axis=2) if moving else rest  # (3, J, F or 1)
    positions = np.empty((3, joints, frames))
    positions[:, :roots] = rest[:, :roots]
    for axis, slot, column in plan.positions:
        (positions if slot < roots else translations)[axis, slot] += values[:, column]
    rotations = np.empty((4, joints, frames))  # world rotations
    rotations[:, :roots] = local[:, :roots]
    doubled = 2 * translations
    width = max((stop - start for start, stop, _, _ in plan.levels), default=0)
    scratch, cross = np.empty((width, frames)), np.empty((3, width, frames))
    for start, stop, parent_slots, fixed in plan.levels:
        n = stop - start
        a, p = rotations[:, parent_slots], positions[:, parent_slots]  # views where the parents are consecutive
        q = rotations[:, start:stop]
        if fixed:  # no rotation channels: q = a ⊗ 1 = a
            q[...] = a
        else:
            multiply_into(q, a, local[:, start:stop], scratch[:n])
        out = positions[:, start:stop]
        rotate_into(out, a, translations[:, start:stop], doubled[:, start:stop], cross[:, :n], scratch[:n])
        np.add(p, out, out=out)

    def frame_major(array: FloatArray) -> FloatArray:
        out = np.empty((frames, joints, array.shape[0]))
        out.transpose(2, 1, 0)[:, plan.order] = array  # back to file order: a scatter, no temporary
        return out

    return frame_major(positions), frame_major(rotations) if world else None, frame_major(local)
