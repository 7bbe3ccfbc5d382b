"""Putting a capture into the character's frame: up axis, facing, scale, and the handles' target paths.

**Axes.** On each skeleton, up is the coordinate axis (±x, ±y, ±z) nearest to the mean of the upper-body
joints minus the mean of the leg joints (known by name, :mod:`kinrig.retarget.names`, or through the handle
mapping on rigs without names); left is left − right of the first named pair (thighs, upper arms, …,
hands) made orthogonal to up; forward = left × up. The BVH's are taken in every frame (its facing ψ(t));
its reference facing is the mean of those directions. The alignment A is the rotation taking the BVH's
(forward, left, up) to the character's rest (forward, left, up).

**Scale** S (unless given): the ratio of leg lengths, the height of the root above the mapped feet in the
character's rest pose (a robot's hip: :mod:`kinrig.retarget.robot`) and of the BVH's root in its first frame;
without mapped feet, the ratio of the mapped joints' heights (extent along up).

**Targets.** With d_h(t) = b_h(t) − b_root(t) (BVH world positions, the handle's joint minus the root),
e_h(t) = S·A·d_h(t), and H(t) the turn by ψ(t) about up::

    target_h(t) = c_root + e_h(t) + H(t)·o_h,    o_h = (c_h − c_root) − median_{t ∈ U} H(t)ᵀ e_h(t)

(c the character's rest positions): the handles move along the scaled BVH paths relative to the root, and
the capture's median upright pose lands on the character's rest pose, so different proportions (a critter's
short legs, an A-pose against a T-pose) do not put targets out of reach. U, the upright frames: those whose
lean λ(t) (the angle between up and the mean of the trunk's joints, spine to head top, minus the root) is within
``UPRIGHT_SPAN_DEG`` of the clip's smallest (all frames when no trunk joint is known by name). A capture
that leans through most of a clip (CMU 131_02: a median lean of 24°) would otherwise put its leaning pose on
the upright rest pose, and every upright frame's head target above the character's straight spine, out of
reach; a walk leans within a few degrees, so U is every frame and this is the plain median. The offset o_h
turns with the capture's facing. IK solves the targets with the facing taken out, H(t)ᵀ(target − c_root) +
c_root, and the turn H(t) is then put into the root joint's rotation: the character turns as the capture does,
and the posture term (a pull towards the rest pose) acts in the capture's facing instead of against a turn.

**Limbs from their roots** (robots, :func:`limb_targets`): a robot's limbs rarely have a person's proportions
or rest pose (OP3's zero pose is a T-pose, its arm ends at the elbow link; the Gymnasium humanoid stands on
straight legs), so placing the capture's median pose on the rest pose can leave a hand's or a foot's target
where the limb cannot go (a stance leg longer than the median one). There each hand and foot h follows the
capture's from its limb's root s, the shoulder or the hip::

    target_h(t) = c_s + S_h·H(t)ᵀ·A·(b_h(t) − b_s(t)),    S_h = |c_h − c_s| / ℓ_capture

with s the character's first point of the limb (:func:`~kinrig.retarget.skeleton.limb_top`) and the capture's
upper arm or thigh joint (else the same rule), ℓ_capture the capture's summed bone lengths from s to h and
|c_h − c_s| the character's root-to-end distance at rest (its reach when the rest pose's limb is straight; a
robot's chain of servo brackets zigzags, so its summed link lengths would overstate it): the target is within
that distance (|b_h − b_s| ≤ ℓ_capture), in the capture's direction. Its distance is then capped at
LIMB_REACH·|c_h − c_s|: a straight limb is a singular pose, where a target just out of reach makes a few IK steps
a frame flip the elbow or the hip back and forth (ToddlerBot's elbow did, ±5° a frame; the humanoid's hips and
abdomen, up to the 20° cap), so the targets stay just inside the reach.

**Characters' hands** are placed from their shoulders too where the arm has a person's proportions: its
root-to-end distance at rest at most ARM_LEGS = 0.8 leg lengths (a person's is 0.5-0.65; CesiumMan's 0.63).
The median rule puts the capture's median hand (arms hanging in a walk) on the rest pose's hand, so a
character in a T-pose walked with its hands near shoulder height; from the shoulder the arm hangs in the
capture's direction instead. A character of other proportions (the critter: 1.06, long arms on short legs)
keeps the median rule: the capture's arm directions there ask for hands out of reach of its IK. The feet keep
the median rule on every character (the planted feet, :mod:`kinrig.retarget.contacts`).

**Root travel** S·A·(b_root(t) − b_root(0)), its vertical part taken from the median height instead (so
feet in stance stay at the rest pose's height), becomes the clip's root translation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import KinrigError
from kinrig.core.names import LEG_PARTS, PAIR_PARTS, find_part
from kinrig.core.rotations import axis_angle_matrix
from kinrig.io.bvh import Motion
from kinrig.retarget.skeleton import Skeleton, chain, limb_length, limb_top

if TYPE_CHECKING:
    from kinrig.retarget.mapping import HandleMap

Parts = list[tuple[str | None, str | None]]
#: limbs from their roots: the targets stay within this share of the root-to-end distance at rest
LIMB_REACH = 0.95
#: a character's hand is placed from its shoulder where its arm's reach at rest is at most this many leg lengths
ARM_LEGS = 0.8
#: parts not used for the up axis (legs are the "lower" set, the hips sit between)
_MIDDLE_PARTS = frozenset({"hips", "thigh"})
#: the upright frames lean at most this many degrees more than the clip's most upright frame (module docstring)
UPRIGHT_SPAN_DEG = 10.0
#: the trunk's parts, whose lean tells the upright frames
_TRUNK_PARTS = frozenset({"spine", "chest", "neck", "head", "head_top"})


def snap_axis(vector: FloatArray) -> FloatArray:
    """The signed coordinate axis nearest to ``vector``."""
    axis = int(np.argmax(np.abs(vector)))
    out = np.zeros(3)
    out[axis] = np.sign(vector[axis]) or 1.0
    return out


def up_axis(positions: FloatArray, parts: Parts) -> FloatArray | None:
    """Up (a signed axis) from (J, 3) positions: upper-body joints minus leg joints; None if either is missing."""
    lower = [j for j, (part, _) in enumerate(parts) if part in LEG_PARTS]
    upper = [j for j, (part, _) in enumerate(parts) if part is not None and part not in LEG_PARTS | _MIDDLE_PARTS]
    if not lower or not upper:
        return None
    return snap_axis(positions[upper].mean(axis=0) - positions[lower].mean(axis=0))


def upright_frames(positions: FloatArray, parts: Parts, up: FloatArray) -> np.ndarray:
    """(F,) bool: the frames U of (F, J, 3) ``positions`` (root joint 0) whose lean is within UPRIGHT_SPAN_DEG of
    the smallest (module docstring); every frame when no trunk joint is named."""
    joints = [j for j, (part, _) in enumerate(parts) if part in _TRUNK_PARTS]
    if not joints:
        return np.ones(len(positions), dtype=bool)
    trunk = positions[:, joints].mean(axis=1) - positions[:, 0]
    length = np.linalg.norm(trunk, axis=1)
    lean = np.degrees(np.arccos(np.clip(trunk @ up / np.maximum(length, 1e-300), -1.0, 1.0)))
    return np.asarray(lean <= lean.min() + UPRIGHT_SPAN_DEG)


def left_vectors(positions: FloatArray, parts: Parts) -> FloatArray | None:
    """Left − right of the first part named on both sides: (..., 3) for positions (..., J, 3)."""
    for pair_part in PAIR_PARTS:
        left = [j for j, (part, side) in enumerate(parts) if part == pair_part and side == "L"]
        right = [j for j, (part, side) in enumerate(parts) if part == pair_part and side == "R"]
        if left and right:
            return np.asarray(positions[..., left[0], :] - positions[..., right[0], :])
    return None


def _horizontal(vectors: FloatArray, up: FloatArray) -> FloatArray:
    flat = vectors - np.multiply.outer(vectors @ up, up)
    length = np.linalg.norm(flat, axis=-1, keepdims=True)
    if (length < 1e-12).any():
        raise KinrigError("cannot tell the facing: left and right joints lie on the up axis")
    return np.asarray(flat / length)


def frame_of(up: FloatArray, left: FloatArray) -> FloatArray:
    """The 3×3 matrix with columns (forward, left, up) for up and a left vector (made horizontal)."""
    side = _horizontal(left, up)
    return np.column_stack([np.cross(side, up), side, up])


@dataclass
class Alignment:
    """BVH → character: ``rotation`` A (3×3), ``scale`` S, the character's ``up`` and ``forward``, the
    capture's facing ``heading`` ψ(t) (F,) in radians about up, relative to its mean facing, and its upright
    frames U ``upright`` (F,) bool (None: every frame)."""

    rotation: FloatArray
    scale: float
    up: FloatArray
    forward: FloatArray
    heading: FloatArray
    upright: np.ndarray | None = None

    def turns(self) -> FloatArray:
        """(F, 3, 3): H(t), the turn by ψ(t) about the character's up (Rodrigues)."""
        return axis_angle_matrix(self.up, self.heading)


def align(
    bvh_positions: FloatArray,
    bvh_parts: Parts,
    rest: FloatArray,
    rig_parts: Parts,
    pairs: list[tuple[int, int]],
    root: int,
    scale: float | None = None,
) -> Alignment:
    """The alignment of a capture (positions (F, J, 3), root joint 0) to a character's rest joint positions
    ``rest`` (n, 3); ``pairs`` (rig joint, BVH joint) are the mapped handles; ``root`` the character's point
    whose height above the feet is its leg length (module docstring)."""
    median = np.median(bvh_positions, axis=0)
    bvh_up = up_axis(median, bvh_parts)
    bvh_up = np.array([0.0, 1.0, 0.0]) if bvh_up is None else bvh_up  # BVH's own convention: y up
    up = up_axis(rest, rig_parts)
    if up is None:
        extent = rest.max(axis=0) - rest.min(axis=0)
        up = np.eye(3)[int(np.argmax(extent))]
    bvh_left = left_vectors(bvh_positions, bvh_parts)
    rig_left = left_vectors(rest, rig_parts)
    if bvh_left is None or rig_left is None:
        which = "BVH" if bvh_left is None else "character"
        raise KinrigError(f"cannot tell left from right on the {which}: map a left and a right hand or foot (--map)")
    character = frame_of(up, rig_left)
    forwards = np.cross(_horizontal(bvh_left, bvh_up), bvh_up)  # (F, 3)
    mean = forwards.mean(axis=0)
    if np.linalg.norm(mean) < 1e-9:
        mean = forwards[0]
    reference = frame_of(bvh_up, np.cross(bvh_up, mean))
    rotation = character @ reference.T
    turned = forwards @ rotation.T
    heading = np.unwrap(np.arctan2(turned @ character[:, 1], turned @ character[:, 0]))
    if scale is None:
        scale = _scale(bvh_positions[0], bvh_up, bvh_parts, rest, up, pairs, root)
    upright = upright_frames(bvh_positions, bvh_parts, bvh_up)
    return Alignment(rotation, float(scale), up, character[:, 0], heading, upright)


def _scale(
    first: FloatArray,
    bvh_up: FloatArray,
    bvh_parts: Parts,
    rest: FloatArray,
    up: FloatArray,
    pairs: list[tuple[int, int]],
    root: int,
) -> float:
    """Leg length ratio (root height over the mapped feet), else the mapped joints' height ratio."""
    feet = _feet(pairs, bvh_parts)
    if feet:
        rig_leg = leg_length(rest, up, pairs, bvh_parts, root)
        bvh_leg = float((first[0] - first[[b for _, b in feet]].mean(axis=0)) @ bvh_up)
        if rig_leg > 0 and bvh_leg > 0:
            return rig_leg / bvh_leg
    rig_heights = rest[[root] + [r for r, _ in pairs]] @ up
    bvh_heights = first[[0] + [b for _, b in pairs]] @ bvh_up
    rig_span, bvh_span = np.ptp(rig_heights), np.ptp(bvh_heights)
    if rig_span <= 0 or bvh_span <= 0:
        raise KinrigError("cannot work out the scale from the mapped joints: give --scale")
    return float(rig_span / bvh_span)


def _feet(pairs: list[tuple[int, int]], bvh_parts: Parts) -> list[tuple[int, int]]:
    return [(r, b) for r, b in pairs if bvh_parts[b][0] in ("foot", "toe", "toe_tip")]


def leg_length(rest: FloatArray, up: FloatArray, pairs: list[tuple[int, int]], bvh_parts: Parts, root: int) -> float:
    """The character's leg length: ``root``'s height above the mapped feet at rest (0 without mapped feet)."""
    feet = _feet(pairs, bvh_parts)
    return float((rest[root] - rest[[r for r, _ in feet]].mean(axis=0)) @ up) if feet else 0.0


def handle_targets(
    bvh_positions: FloatArray,
    sources: list[int],
    alignment: Alignment,
    rest: FloatArray,
    joints: list[int],
    root: int,
) -> FloatArray:
    """(F, k, 3) targets of the handles (rig joint ``joints[h]`` follows BVH joint ``sources[h]``) with the
    capture's facing taken out: c_root + H(t)ᵀ e_h(t) + o_h (o_h from the upright frames). Turned by H(t) about
    c_root they are the world targets of the module docstring; :func:`kinrig.retarget.solve.turn_root` puts
    that turn into the solved poses' root."""
    relative = bvh_positions[:, sources] - bvh_positions[:, :1]  # (F, k, 3)
    scaled = alignment.scale * relative @ alignment.rotation.T
    local = turn_points(alignment.turns(), scaled, inverse=True)  # Hᵀ e
    reference = local if alignment.upright is None or alignment.upright.all() else local[alignment.upright]
    offsets = rest[joints] - rest[root] - np.median(reference, axis=0)
    return rest[root] + local + offsets


def turn_points(turns: FloatArray, points: FloatArray, inverse: bool = False) -> FloatArray:
    """(F, k, 3): H(t) p (Hᵀ p with ``inverse``) for each frame's turn ``turns`` (F, 3, 3) and its points
    ``points`` (F, k, 3), as three products and two sums a coordinate (cheaper than ``einsum``: docs/clips.md)."""
    rows = turns.transpose(0, 2, 1) if inverse else turns
    out = np.empty(points.shape)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    for i in range(3):
        out[..., i] = rows[:, None, i, 0] * x + rows[:, None, i, 1] * y + rows[:, None, i, 2] * z
    return out


def root_path(bvh_positions: FloatArray, alignment: Alignment) -> FloatArray:
    """(F, 3) root translation: the scaled travel from the first frame, the vertical part from the median."""
    root = bvh_positions[:, 0] @ alignment.rotation.T * alignment.scale
    up = alignment.up
    travel = root - root[0]
    height = root @ up
    return travel - np.outer(travel @ up, up) + np.outer(height - np.median(height), up)


@dataclass(frozen=True)
class Limb:
    """A hand or foot handle placed from its limb's root: handle index ``handle``, the character's root point
    ``shoulder`` (a shoulder or a hip), the capture's end and root joints, S_h (model units per BVH unit) and
    the character's root-to-end distance at rest ``reach`` (module docstring)."""

    handle: int
    shoulder: int
    source: int
    source_shoulder: int
    scale: float
    reach: float


#: limb end parts → the capture's joint at the limb's root (its shoulder or hip)
LIMB_ROOTS = {"hand": "upper_arm", "hand_tip": "upper_arm", "foot": "thigh", "toe": "thigh", "toe_tip": "thigh"}
LIMB_KINDS = {"hand": "hand", "hand_tip": "hand", "foot": "foot", "toe": "foot", "toe_tip": "foot"}


def find_limbs(
    skeleton: Skeleton,
    motion: Motion,
    handles: HandleMap,
    bvh_parts: Parts,
    first: FloatArray,
    kinds: tuple[str, ...] = ("hand", "foot"),
) -> list[Limb]:
    """The mapped left and right hands and feet (of ``kinds``) as :class:`Limb`\\ s (none of a kind unless both
    sides are mapped and both skeletons have limb bones there); ``first`` the capture's first frame (J, 3)."""
    ends: dict[tuple[str, str], tuple[int, int, int]] = {}
    for h, (joint, source) in enumerate(zip(handles.joints, handles.sources, strict=True)):
        part, side = bvh_parts[source]
        kind = LIMB_KINDS.get(part or "")
        if kind in kinds and side in ("L", "R") and not handles.limb[h] and (kind, side) not in ends:
            ends[(kind, side or "")] = (h, joint, source)
    bvh_parents = [int(p) for p in motion.parents]
    arms = []
    for kind in kinds:
        if (kind, "L") not in ends or (kind, "R") not in ends:
            continue
        pair = []
        for side, other in (("L", "R"), ("R", "L")):
            h, joint, source = ends[(kind, side)]
            shoulder = limb_top(skeleton.parents, joint, ends[(kind, other)][1])
            base = find_part(motion.names, LIMB_ROOTS[bvh_parts[source][0] or ""], side)
            if base is None or base not in chain(bvh_parents, source):
                base = limb_top(bvh_parents, source, ends[(kind, other)][2])
            if shoulder is None or base is None or base == source:
                break
            ours = float(np.linalg.norm(skeleton.rest[joint] - skeleton.rest[shoulder]))
            theirs = limb_length(bvh_parents, first, source, base)
            if ours <= 0 or theirs <= 0:
                break
            pair.append(Limb(h, shoulder, source, base, ours / theirs, ours))
        if len(pair) == 2:
            arms += pair
    return arms


def limb_targets(bvh_positions: FloatArray, arm: Limb, alignment: Alignment, rest: FloatArray) -> FloatArray:
    """(F, 3) the hand's or foot's targets from its limb's root, the capture's facing taken out (module
    docstring)."""
    relative = bvh_positions[:, arm.source] - bvh_positions[:, arm.source_shoulder]  # (F, 3)
    scaled = arm.scale * relative @ alignment.rotation.T
    length = np.linalg.norm(scaled, axis=1, keepdims=True)
    scaled = scaled * np.minimum(1.0, LIMB_REACH * arm.reach / np.maximum(length, 1e-300))
    local = turn_points(alignment.turns(), scaled[:, None], inverse=True)[:, 0]
    return np.asarray(rest[arm.shoulder] + local)
