"""Contact-aware retargeting: the feet stay where the capture plants them, on the ground.

Three passes around the per-frame IK of :mod:`kinrig.retarget.solve`, each over all frames at once (numpy; the
third, and the world frames it and the report read, in pieces on a long clip: :func:`settled_paths`):

1. **Facing.** The capture's facing ψ(t) (left − right of a pair of its joints, every frame) carries the
   capture's sway and marker noise; it is smoothed by a centred Gaussian of σ = :data:`FACING_SIGMA_S` seconds
   before the targets are made (the handles far from the root, hands and head, swing with every wobble of ψ).

2. **Plant** (:func:`plant`, before IK). The root's travel r(t) is first moved along up by the given ground's
   height above the feet's rest height (0 with the default ground). For each foot handle and each of the
   capture's contacts (the frames of :func:`kinrig.retarget.feet.capture_contacts`), the foot's world target
   w(t) = r(t) + H(t)(target(t) − c_root) is held at h = w(b) of the contact's first frame b, its height along up
   set to
   g + o_f (g the ground, o_f the foot joint's height above the foot's lowest point at rest: a foot held level
   touches the ground). The displacement δ(t) = h − w(t) inside a contact fades out after it and in before the
   next one with quintic blends s(x) = 10x³ − 15x⁴ + 6x⁵ over R = min(:data:`BLEND_S`, half the gap) seconds,

       δ(t) = s(1 − (t − e)/R)₊ δ(e) + s(1 − (b' − t)/R)₊ δ(b'),

   e the last frame of the contact before t and b' the first of the one after (position and velocity
   continuous, and zero acceleration at both ends). Then the root is lowered where a held foot would be out of
   the leg's reach: with the hip at r(t) + H(t)(c_hip − c_root), v its height above the foot target and d the
   horizontal distance, the drop is max(0, v − √(ℓ² − d²)), ℓ = :data:`REACH` × the summed bone lengths from
   hip to foot; the largest over the feet, a running maximum over ±R and a Gaussian of σ = R/2 (no pops). The
   other handles' targets keep their place relative to the root (the body drops with it, knees bend).

3. **Settle** (:func:`settle`, after IK). In the contact frames the foot joint and the joints below it (toe) are
   turned so that they are as level as at rest: the rotation Q taking R_w R_restᵀ·up to up (its smallest), by
   the blend weight of the frame, is applied to the joint's world rotation R_w and the result written back as
   the joint's Euler angles (within its limits). Turning a joint does not move it: the foot handle stays on
   its target.

``--no-contacts`` skips all three (the retargeting of kinrig before them).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from kinrig.core.arrays import FloatArray
from kinrig.core.naming import RigIndex
from kinrig.core.rig import Rig
from kinrig.core.rotations import euler_angles, euler_matrix
from kinrig.retarget.align import Alignment, turn_points
from kinrig.retarget.feet import FeetPaths, Foot, Stance, world_frames

#: σ of the Gaussian on the capture's facing (seconds)
FACING_SIGMA_S = 0.02
#: the length of a contact's blend in and out (seconds)
BLEND_S = 0.1
#: a held foot is kept within this fraction of the leg's summed bone lengths from the hip
REACH = 1.0
#: the root is lowered by at most this many leg lengths (a foot held farther away than that is beyond help: it
#: floats rather than the body sinking into a crouch)
MAX_DROP = 0.1
#: the settle pass levels a foot whose lowest point is more than this far below the ground (leg lengths), by
#: this many times the share a straight line through "as solved" and "level" says lifts it out
SETTLE_TOLERANCE, SETTLE_MARGIN = 1e-4, 1.2


def smooth_facing(alignment: Alignment, fps: float, sigma_s: float = FACING_SIGMA_S) -> Alignment:
    """``alignment`` with its facing ψ(t) smoothed (module docstring, pass 1)."""
    heading = gaussian_filter1d(alignment.heading, sigma_s * fps, mode="nearest")
    return replace(alignment, heading=heading)


def quintic(x: FloatArray) -> FloatArray:
    """s(x) = 10x³ − 15x⁴ + 6x⁵ on x clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return np.asarray(x * x * x * (10.0 + x * (-15.0 + 6.0 * x)))


@dataclass
class Hold:
    """One foot's plan: ``weight`` (T,) 1 in its contacts, blended to 0 between them; ``displacement`` δ (T, 3)."""

    weight: FloatArray
    displacement: FloatArray


def hold(world: FloatArray, planted: np.ndarray, height: float, up: FloatArray, fps: float) -> Hold:
    """The held displacement of one foot (module docstring, pass 2): ``world`` (T, 3) its world target,
    ``planted`` (T,) its contacts, ``height`` g + o_f."""
    frames = len(world)
    index = np.arange(frames)
    if not planted.any():
        return Hold(np.zeros(frames), np.zeros((frames, 3)))
    starts = np.flatnonzero(planted & ~np.concatenate([[False], planted[:-1]]))
    run = np.cumsum(np.isin(index, starts)) - 1  # the contact each frame is in or after (-1: before the first)
    held = world[starts].copy()
    held += np.outer(height - held @ up, up)
    inside = held[np.maximum(run, 0)] - world
    delta = np.where(planted[:, None], inside, 0.0)
    # the last contact frame at or before t, the first at or after t (−1 / frames: none)
    last = np.maximum.accumulate(np.where(planted, index, -1))
    first = np.minimum.accumulate(np.where(planted, index, frames)[::-1])[::-1]
    gap = np.where((last >= 0) & (first < frames), first - last, np.inf)
    ramp = np.maximum(np.minimum(BLEND_S * fps, gap / 2.0), 0.5)  # (inside a contact: not used)
    after = np.where(last >= 0, quintic(1.0 - (index - last) / ramp), 0.0)
    before = np.where(first < frames, quintic(1.0 - (first - index) / ramp), 0.0)
    free = ~planted
    contributions = after[:, None] * delta[np.maximum(last, 0)] + before[:, None] * delta[np.minimum(first, frames - 1)]
    delta[free] = contributions[free]
    weight = np.where(planted, 1.0, np.maximum(after, before))
    return Hold(weight, delta)


@dataclass
class Plan:
    """What :func:`plant` did: each foot's :class:`Hold` and the root's ``drop`` (T,) along up."""

    feet: list[Foot]
    holds: list[Hold]
    drop: FloatArray
    fps: float


def plant(
    root: int,
    stance: Stance,
    targets: FloatArray,
    travel: FloatArray,
    turns: FloatArray,
    rest: FloatArray,
    fps: float,
) -> tuple[FloatArray, FloatArray, Plan]:
    """(targets, travel, plan): the IK targets (T, k, 3) (facing taken out, as
    :func:`kinrig.retarget.align.handle_targets` makes them) with the feet held and the root's travel (T, 3)
    lowered (module docstring, pass 2); ``rest`` the rest joint positions (the feet's joints index them),
    ``root`` the root joint among them (a rig's, a robot's free root)."""
    feet, planted, up, ground = stance.feet, stance.planted, stance.up, stance.ground
    travel = travel + (ground - stance.rest_ground) * up  # the character stands on the given ground
    centre = rest[root]
    joints = [foot.handle for foot in feet]
    world = travel[:, None] + turn_points(turns, targets[:, joints] - centre)  # (T, f, 3)
    holds = []
    for f, foot in enumerate(feet):
        offset = float(rest[foot.joint] @ up) - foot.rest_lowest
        holds.append(hold(world[:, f], planted[f], ground + offset, up, fps))
    held = world + np.stack([h.displacement for h in holds], axis=1)
    floors = np.array([ground + float(rest[foot.joint] @ up) - foot.rest_lowest for foot in feet])
    held += np.maximum(floors - held @ up, 0.0)[..., None] * up  # no foot joint below its height on the ground
    drops = np.zeros((len(travel), len(feet)))
    for f, foot in enumerate(feet):
        hip = foot.chain[0]
        hip_world = travel + turn_points(turns, np.broadcast_to(rest[hip] - centre, (len(travel), 1, 3)))[:, 0]
        reach = REACH * sum(
            float(np.linalg.norm(rest[a] - rest[b])) for a, b in zip(foot.chain, foot.chain[1:], strict=False)
        )
        gap = hip_world - held[:, f]
        height = gap @ up
        across = np.linalg.norm(gap - np.outer(height, up), axis=1)
        drops[:, f] = np.maximum(height - np.sqrt(np.maximum(reach**2 - across**2, 0.0)), 0.0) * holds[f].weight
    drop = np.minimum(drops.max(axis=1), MAX_DROP * stance.leg) if len(feet) else np.zeros(len(travel))
    span = max(1, round(BLEND_S * fps))
    drop = gaussian_filter1d(maximum_filter1d(drop, 2 * span + 1, mode="nearest"), span / 2.0, mode="nearest")
    travel = travel - np.outer(drop, up)
    out = targets.copy()
    out[:, joints] = centre + turn_points(turns, held - travel[:, None], inverse=True)
    return out, travel, Plan(feet, holds, drop, fps)


#: :func:`settled_paths` takes a clip up to WHOLE_FRAMES long in one piece (its world frames made once), a
#: longer one in pieces of CHUNK_FRAMES
WHOLE_FRAMES, CHUNK_FRAMES = 16384, 4096


def settled_paths(
    rig: Rig,
    model: mujoco.MjModel,
    index: RigIndex,
    qpos: FloatArray,
    travel: FloatArray,
    stance: Stance,
    plan: Plan | None,
    handles: list[int],
) -> FeetPaths:
    """Settle the feet of poses ``qpos`` (T, nq) in place (module docstring, pass 3; ``plan`` None: not) and
    return the paths the artifact report reads (:class:`~kinrig.retarget.feet.FeetPaths`), the settled feet's
    included; ``travel`` (T, 3) the root's translation, ``handles`` the handles' rig joints. The world frames
    (:func:`~kinrig.retarget.feet.world_frames`) are made only for the joints read (the handles, the feet's
    joints, their parents and the skin's influences), at once for a clip up to :data:`WHOLE_FRAMES` long, else
    :data:`CHUNK_FRAMES` frames at a time and twice (the levelling weights need every frame's lowest point
    first): a long clip never holds them whole. The pieces change the result only by rounding (the products'
    blocks differ)."""
    feet = stance.feet
    joints = sorted({*handles, *(j for foot in feet for j in _foot_joints(rig, foot))})
    columns = {j: c for c, j in enumerate(joints)}
    frames = len(qpos)
    chunk = frames if frames <= WHOLE_FRAMES else CHUNK_FRAMES
    pieces = [(start, min(start + chunk, frames)) for start in range(0, frames, chunk)]
    whole = world_frames(model, index, qpos, travel, joints) if len(pieces) == 1 else None

    def frames_of(start: int, stop: int) -> tuple[FloatArray, FloatArray]:
        return whole if whole is not None else world_frames(model, index, qpos[start:stop], travel[start:stop], joints)

    def poses_of(start: int, stop: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        return (qpos[start:stop][:, index.qpos], *frames_of(start, stop))

    weights = [] if plan is None else level_weights(rig, plan, stance, poses_of, pieces, columns)
    handle_paths = np.empty((len(handles), frames, 3)).transpose(1, 0, 2)  # each path contiguous, as indexed
    paths = FeetPaths(np.empty((len(feet), frames, 3)), np.empty((len(feet), frames)), handle_paths)
    for start, stop in pieces:
        rotations, positions = frames_of(start, stop)
        if plan is not None:
            euler = qpos[start:stop][:, index.qpos]
            part = [weight[start:stop] for weight in weights]
            qpos[start:stop, index.qpos] = level(rig, feet, part, stance, euler, rotations, positions, columns)
        for f, foot in enumerate(feet):
            paths.feet[f, start:stop] = positions[:, columns[foot.joint]]
            paths.lowest[f, start:stop] = foot.lowest(stance.up, rotations, positions, stance.rest, columns)
        paths.handles[start:stop] = positions[:, [columns[j] for j in handles]]
    return paths


def _foot_joints(rig: Rig, foot: Foot) -> list[int]:
    """The joints whose world frames levelling ``foot`` reads: its joints, their parents, the skin's influences."""
    return sorted({*foot.joints, *foot.influences, *(int(rig.parents[j]) for j in foot.joints)})


def level_weights(
    rig: Rig,
    plan: Plan,
    stance: Stance,
    poses_of: Callable[[int, int], tuple[FloatArray, FloatArray, FloatArray]],
    pieces: list[tuple[int, int]],
    columns: dict[int, int] | None = None,
) -> list[FloatArray]:
    """(T,) each foot's levelling weight (module docstring, pass 3): its blend weight, raised where levelling
    by it would put the foot's lowest point below the ground. ``poses_of(start, stop)``: (Euler angles
    (t, n, 3), world rotations, positions) of those frames (with ``columns`` {joint: column} only some joints'
    frames, in those columns), taken in the (start, stop) ``pieces``. Each foot's weight is found on the
    poses as solved (not on another foot's levelled ones)."""
    lows = [np.empty(len(held.weight)) for held in plan.holds]
    lefts: list[list[FloatArray]] = [[] for _ in plan.feet]
    for start, stop in pieces:
        euler, rotations, positions = poses_of(start, stop)
        for f, (foot, held) in enumerate(zip(plan.feet, plan.holds, strict=True)):
            weight = held.weight[start:stop]
            low = _levelled(rig, foot, rotations, positions, euler, weight, stance, columns=columns)[1]
            lows[f][start:stop] = low
            sunk = np.flatnonzero(low < stance.ground - SETTLE_TOLERANCE * stance.leg)
            if sunk.size:  # the lowest points with the foot levelled all the way there (the secant step's end)
                full = weight.copy()
                full[sunk] = 1.0
                lefts[f].append(_levelled(rig, foot, rotations, positions, euler, full, stance, sunk, columns)[1])
    span = max(1, round(BLEND_S * plan.fps))
    out = []
    for f, held in enumerate(plan.holds):
        weight = held.weight.copy()
        low = lows[f]
        below = low < stance.ground - SETTLE_TOLERANCE * stance.leg
        if below.any():  # the share of levelling that lifts the foot out of the ground: one secant step
            frames = np.flatnonzero(below)
            full = weight.copy()
            full[frames] = 1.0
            depth = stance.ground - low[frames]  # > 0
            left = stance.ground - np.concatenate(lefts[f])
            share = np.where(left < depth, depth / np.maximum(depth - left, 1e-12), 1.0)  # d(λ) ≈ linear in λ
            needed = np.zeros(len(weight))
            needed[frames] = weight[frames] + (1.0 - weight[frames]) * np.minimum(SETTLE_MARGIN * share, 1.0)
            needed = gaussian_filter1d(maximum_filter1d(needed, 2 * span + 1, mode="nearest"), span / 2.0)
            weight = np.maximum(weight, np.minimum(needed, 1.0))
        out.append(weight)
    return out


def level(
    rig: Rig,
    feet: list[Foot],
    weights: list[FloatArray],
    stance: Stance,
    euler: FloatArray,
    rotations: FloatArray,
    positions: FloatArray,
    columns: dict[int, int] | None = None,
) -> FloatArray:
    """A copy of ``euler`` (T, n, 3) radians with each foot levelled by its weight (T,) (module docstring,
    pass 3); ``rotations``, ``positions`` the poses' world frames (:func:`kinrig.retarget.feet.world_frames`;
    with ``columns`` {joint: column} only some joints', in those columns), updated in place."""
    out = euler.copy()
    at = (lambda joint: joint) if columns is None else columns.__getitem__
    for foot, weight in zip(feet, weights, strict=True):
        moved = np.flatnonzero(weight > 0)  # the other frames stay exactly as solved
        angles, _, world_r, world_p = _levelled(rig, foot, rotations, positions, out, weight, stance, moved, columns)
        for joint, value in angles.items():
            out[moved, joint] = value
            rotations[moved, at(joint)], positions[moved, at(joint)] = world_r[joint], world_p[joint]
    return out


def settle(
    rig: Rig, plan: Plan, stance: Stance, euler: FloatArray, rotations: FloatArray, positions: FloatArray
) -> FloatArray:
    """A copy of ``euler`` (T, n, 3) radians with the feet levelled (module docstring, pass 3); ``rotations``,
    ``positions`` every joint's world frames in those poses (:func:`kinrig.retarget.feet.world_frames`), updated
    in place (:func:`level` with :func:`level_weights` over all frames at once)."""
    weights = level_weights(rig, plan, stance, lambda start, stop: (euler, rotations, positions), [(0, len(euler))])
    return level(rig, plan.feet, weights, stance, euler, rotations, positions)


def _levelled(
    rig: Rig,
    foot: Foot,
    rotations: FloatArray,
    positions: FloatArray,
    euler: FloatArray,
    weight: FloatArray,
    stance: Stance,
    frames: np.ndarray | None = None,
    columns: dict[int, int] | None = None,
) -> tuple[dict[int, FloatArray], FloatArray, dict[int, FloatArray], dict[int, FloatArray]]:
    """({joint: Euler angles (T', 3)}, the foot's lowest point (T',), {joint: world rotation}, {joint: world
    position}) with the foot's joints levelled by ``weight`` (T,) in ``frames`` (default all); ``rotations``,
    ``positions`` the poses' world frames (only the foot's joints, their parent and the skin's influences are
    read; with ``columns`` {joint: column}, in those columns)."""
    chosen = slice(None) if frames is None else frames
    needed = _foot_joints(rig, foot)
    at = (lambda joint: joint) if columns is None else columns.__getitem__
    world_r = {j: rotations[chosen, at(j)] for j in needed}
    world_p = {j: positions[chosen, at(j)] for j in needed}
    share = weight[chosen]
    up = stance.up
    angles = {}
    for joint in foot.joints:  # parents before children: a toe levels in its foot's new frame
        parent = int(rig.parents[joint])
        orient = euler_matrix(np.radians(rig.joint_orients_deg[joint]), "xyz")  # R_orient
        world_p[joint] = world_p[parent] + world_r[parent] @ rig.rest_translations[joint]
        current = world_r[parent] @ orient @ euler_matrix(euler[chosen, joint], rig.rotate_orders[joint])
        pointing = current @ stance.rest.rotations[joint].T @ up  # where the rest pose's up now points
        axis = np.cross(pointing, up)
        length = np.linalg.norm(axis, axis=1)
        angle = np.arctan2(length, pointing @ up) * share
        axis = np.where(length[:, None] > 1e-12, axis / np.maximum(length, 1e-12)[:, None], up)
        levelled = turns_about(axis, angle) @ current
        local = orient.T @ world_r[parent].transpose(0, 2, 1) @ levelled
        order = rig.rotate_orders[joint]
        angles[joint] = _within_limits(rig, joint, euler_angles(local, order), euler[chosen, joint])
        world_r[joint] = world_r[parent] @ orient @ euler_matrix(angles[joint], order)
    stacked = {j: c for c, j in enumerate(needed)}
    stacked_r = np.stack([world_r[j] for j in needed], axis=1)
    stacked_p = np.stack([world_p[j] for j in needed], axis=1)
    return angles, foot.lowest(up, stacked_r, stacked_p, stance.rest, stacked), world_r, world_p


def turns_about(axes: FloatArray, angles: FloatArray) -> FloatArray:
    """(T, 3, 3) turns by ``angles`` (T,) about the unit vectors ``axes`` (T, 3) (Rodrigues, one axis a frame)."""
    cross = np.zeros((len(axes), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
    cross -= cross.transpose(0, 2, 1)
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.asarray(np.eye(3) + s * cross + (1 - c) * (cross @ cross))


def _within_limits(rig: Rig, joint: int, angles: FloatArray, before: FloatArray) -> FloatArray:
    """``angles`` (T, 3) radians shifted by whole turns to be nearest ``before`` and clipped to the joint's ranges."""
    angles = angles - math.tau * np.round((angles - before) / math.tau)
    for a, axis in enumerate("xyz"):
        limit = rig.limit(joint, axis)
        if limit is not None:
            angles[:, a] = np.clip(angles[:, a], math.radians(limit.lower), math.radians(limit.upper))
    return angles
