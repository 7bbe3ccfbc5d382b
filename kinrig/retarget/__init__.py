"""Retargeting motion capture (BVH) onto any kinrig rig by IK on its handles.

    from kinrig.io.bvh import read_bvh
    from kinrig.retarget import retarget
    result = retarget(rig, read_bvh("walk.bvh"))        # Retargeted: qpos per frame, root travel, quality
    result.clip(model, character="data/critter/skin.config").write("walk.csv")

Steps: match handles to BVH joints (:mod:`~kinrig.retarget.mapping`, names in
:mod:`~kinrig.retarget.names`), put the capture into the character's frame and scale and make the handles'
target paths (:mod:`~kinrig.retarget.align`), solve IK frame by frame and measure the result
(:mod:`~kinrig.retarget.solve`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import KinrigError
from kinrig.core.mjcf import build_model
from kinrig.core.names import parse_name
from kinrig.core.naming import RigIndex
from kinrig.core.rig import JointLimit, Rig
from kinrig.io.bvh import Motion
from kinrig.io.clip import Clip, clip_from_poses
from kinrig.retarget.align import (
    ARM_LEGS,
    Alignment,
    Limb,
    align,
    find_limbs,
    handle_targets,
    leg_length,
    limb_targets,
    root_path,
    turn_points,
)
from kinrig.retarget.artifacts import Artifacts, measure, rig_ranges, speed_limits
from kinrig.retarget.contacts import plant, settled_paths, smooth_facing
from kinrig.retarget.feet import Stance
from kinrig.retarget.mapping import HandleMap, map_handles
from kinrig.retarget.skeleton import Skeleton
from kinrig.retarget.solve import (
    MAX_CHANGE_DEG,
    MAX_ITERS,
    POSTURE,
    ROOT_SPAN_DEG,
    TOL_SCALE,
    Quality,
    RootTurn,
    capture_jumps,
    capture_turns,
    quality,
    solve_frames,
)
from kinrig.retarget.source import SourceSkeleton, source_metadata

__all__ = [
    "Placed",
    "Retargeted",
    "Skeleton",
    "SourceSkeleton",
    "capture_frames",
    "frame_range",
    "ik_model",
    "place",
    "retarget",
    "sample_positions",
]

#: a character's hands are placed from its shoulders (:func:`place` ``limbs``) where its arms have a person's
#: proportions (:mod:`kinrig.retarget.align`); the feet keep the median rule
HANDS = ("hand",)


@dataclass
class Retargeted:
    """A retargeted clip: ``qpos`` (T, nq) at ``times`` (T,) seconds, the root's translation ``root`` (T, 3)
    (its rest position plus the capture's scaled travel; None with ``in_place``), the handles' ``targets``
    (T, k, 3) and ``errors`` (T, k), the capture's joints ``capture`` (T, J, 3) (BVH frame and units, at
    ``times``) and in the character's frame :attr:`source`, and the ``quality`` report."""

    motion: Motion
    handles: HandleMap
    alignment: Alignment
    times: FloatArray
    fps: float
    qpos: FloatArray
    root: FloatArray | None
    targets: FloatArray
    errors: FloatArray
    capture: FloatArray
    quality: Quality
    mapping: list[str]  # 'hand_L (14) <- LeftHand' for each handle
    frames: slice  # the BVH frames used
    origin: FloatArray  # the character's root at rest
    dofs: list[str] | None = None  # the clip's columns (None: every rig DOF)
    artifacts: Artifacts | None = None  # feet, limits, speeds, jitter (kinrig.retarget.artifacts)
    root_quats: FloatArray | None = None  # (T, 4) a robot's free root orientation, for the clip (w, x, y, z)

    def metrics(self) -> dict[str, float]:
        """The artifact report as one flat ``{name: float}`` (names: :mod:`kinrig.retarget.artifacts`)."""
        return {} if self.artifacts is None else self.artifacts.metrics()

    @property
    def source(self) -> FloatArray:
        """(T, J, 3) the capture's joints in the character's frame, its root where the character's root is
        (for drawing beside it): computed when asked for."""
        base = self.origin if self.root is None else self.root
        a = self.alignment
        return np.asarray(base[..., None, :] + a.scale * (self.capture - self.capture[:, :1]) @ a.rotation.T)

    def clip(self, model: mujoco.MjModel, character: str | Path | None = None) -> Clip:
        """The result in kinrig's clip format, with the quality report in its header; ``character`` the bundle's
        path as given (see :func:`~kinrig.io.clip.clip_from_poses`)."""
        a = self.alignment
        header = [
            f"retargeted from: {self.motion.path.name} ({self.motion.num_frames} frames at {self.motion.fps:g} fps)",
            f"scale: {a.scale:.6g}",
            *(f"handle: {line}" for line in self.mapping),
            *self.quality.lines(),
            *(self.artifacts.lines() if self.artifacts is not None else []),
            *source_metadata(self.motion, self.frames, a.scale, a.rotation, self.origin),
        ]
        return clip_from_poses(
            model,
            self.times,
            self.qpos,
            dofs=self.dofs,
            root=self.root,
            character=character,
            fps=self.fps,
            metadata=header,
            root_quats=self.root_quats,
        )


def ik_model(rig: Rig, root_span: float | None = ROOT_SPAN_DEG) -> mujoco.MjModel:
    """The model IK solves on: ``rig``'s, with the root's Euler angles limited to rest ± ``root_span``
    degrees (None: as the rig has them). The capture's facing is put into the root afterwards
    (:class:`~kinrig.retarget.solve.RootTurn`), so this keeps the pelvis square to the capture's facing:
    without it, minimum-norm IK steps reach a long stride by swinging the whole body about the pelvis
    (docs/clips.md)."""
    if root_span is None:
        return build_model(rig, mesh=False)
    root = rig.root
    own = rig.limits.get(root, {})
    held = {}
    for axis, rest in zip("xyz", rig.rest_euler_deg[root].tolist(), strict=True):
        low, high = rest - root_span, rest + root_span
        if axis in own:  # the rig's own range too
            low, high = max(low, own[axis].lower), min(high, own[axis].upper)
        held[axis] = JointLimit(low, high)
    return build_model(replace(rig, limits={**rig.limits, root: held}), mesh=False)


def frame_range(text: str | None, count: int) -> slice:
    """``'A:B'`` (Python slice bounds, either may be empty) → a slice of ``count`` frames; KinrigError if empty."""
    if not text:
        return slice(None)
    start_text, sep, stop_text = text.partition(":")
    try:
        start = int(start_text) if start_text.strip() else None
        stop = int(stop_text) if stop_text.strip() else None
    except ValueError:
        raise KinrigError(f"--frames: {text!r} is not A:B (frame numbers)") from None
    if not sep:
        raise KinrigError(f"--frames: {text!r} is not A:B (frame numbers)")
    chosen = slice(start, stop)
    if len(range(count)[chosen]) < 1:
        raise KinrigError(f"--frames {text}: no frames of the {count} in the file")
    return chosen


def sample_positions(positions: FloatArray, fps_in: float, fps_out: float) -> tuple[FloatArray, FloatArray]:
    """(times (T,), positions (T, J, 3)): joint positions resampled from ``fps_in`` to ``fps_out``, linearly."""
    frames = positions.shape[0]
    duration = (frames - 1) / fps_in
    count = int(math.floor(duration * fps_out + 1e-9)) + 1
    times = np.arange(count) / fps_out
    if fps_out == fps_in:  # every frame as it is (the common case: no copy)
        return times, positions[:count]
    u = np.clip(times * fps_in, 0, frames - 1)
    k = np.minimum(np.floor(u).astype(np.int64), max(frames - 2, 0))
    w = (u - k)[:, None, None] if frames > 1 else np.zeros((count, 1, 1))
    upper = np.minimum(k + 1, frames - 1)
    return times, (1 - w) * positions[k] + w * positions[upper]


#: frames of BVH forward kinematics at a time in :func:`capture_frames`
CHUNK_FRAMES = 4096


def capture_frames(motion: Motion, frames: slice, fps: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(times (T,), joint positions (T, J, 3), capture turns (T − 1,)) of ``motion``'s ``frames`` at ``fps``:
    the positions resampled by :func:`sample_positions`, the turns :func:`~kinrig.retarget.solve.capture_turns`
    of the local rotations at the nearest source frames. The forward kinematics runs on
    :data:`CHUNK_FRAMES` frames at a time (each chunk's last frame again at the start of the next, for the
    turn between them), so only the positions are held for the whole clip, never its rotations; at another
    frame rate the turns take a second pass over the nearest frames."""
    chosen = np.arange(motion.num_frames)[frames]
    count = chosen.size
    positions = np.empty((count, motion.num_joints, 3))
    same = fps == motion.fps
    turns = np.empty(max(count - 1, 0))
    for start in range(0, count, CHUNK_FRAMES):
        part = chosen[max(start - 1, 0) : start + CHUNK_FRAMES]  # from the previous chunk's last frame
        chunk, local = motion.positions_and_local(part)
        positions[start : start + CHUNK_FRAMES] = chunk[1:] if start else chunk
        if same:
            turns[max(start - 1, 0) : start + CHUNK_FRAMES - 1] = capture_turns(local)
    times, positions = sample_positions(positions, motion.fps, fps)
    if same:
        return times, positions, turns
    nearest = chosen[np.minimum(np.round(times * motion.fps).astype(np.int64), count - 1)]
    turns = np.empty(max(len(times) - 1, 0))
    for start in range(0, len(turns), CHUNK_FRAMES):
        turns[start : start + CHUNK_FRAMES] = capture_turns(
            motion.positions_and_local(nearest[start : start + CHUNK_FRAMES + 1])[1]
        )
    return times, positions, turns


def retarget(
    rig: Rig,
    motion: Motion,
    *,
    mapping: dict[int, int | None] | None = None,
    handles: list[int] | None = None,
    limb_weight: float = 0.0,
    scale: float | None = None,
    fps: float | None = None,
    frames: slice = slice(None),
    in_place: bool = False,
    posture: float = POSTURE,
    tol_scale: float = TOL_SCALE,
    max_iters: int = MAX_ITERS,
    max_change_deg: float | None = MAX_CHANGE_DEG,
    root_span: float | None = ROOT_SPAN_DEG,
    model: mujoco.MjModel | None = None,
    contacts: bool = True,
    ground: float | None = None,
    max_speed: float | dict[str, float] | None = None,
) -> Retargeted:
    """Retarget ``motion`` onto ``rig`` (see the package and module docstrings). ``model``: the IK model,
    default :func:`ik_model` (``rig`` with the root held within ``root_span`` degrees of rest). ``contacts``:
    keep the capture's planted feet planted (:mod:`~kinrig.retarget.contacts`) on the ground at height
    ``ground`` along up (default: the feet's lowest point at rest); ``max_speed``: the joint speed limit in
    deg/s, one for every DOF or by DOF name, for the report's speed excess."""
    skeleton = Skeleton.from_rig(rig)
    placed = place(
        skeleton,
        motion,
        mapping,
        handles,
        limb_weight,
        scale,
        fps,
        frames,
        limbs=True,
        smooth=contacts,
        limb_kinds=HANDS,
        arm_legs=ARM_LEGS,
    )
    if model is None:
        model = ik_model(rig, root_span)
    handle_map, alignment = placed.handles, placed.alignment
    rest, root = skeleton.rest, skeleton.root
    names = [rig.joint_name(j) for j in handle_map.joints]
    index = RigIndex.from_model(model)
    stance = Stance.of(
        rig,
        model,
        index,
        motion,
        handle_map.joints,
        handle_map.sources,
        names,
        placed.positions,
        alignment.scale,
        alignment.rotation,
        alignment.up,
        placed.fps,
        ground,
    )
    travel = rest[root] + root_path(placed.positions, alignment)
    targets, plan = placed.targets, None
    if contacts:
        targets, travel, plan = plant(rig.root, stance, targets, travel, placed.turns, rest, placed.fps)
        placed = replace(placed, targets=targets)  # (the unplanted targets are not needed again)
    qpos, errors, converged, capped = solve_frames(
        model,
        handle_map.joints,
        handle_map.weights,
        targets,
        posture=posture,
        tol=tol_scale * skeleton.size,
        max_iters=max_iters,
        max_change_deg=max_change_deg,
        jumps=capture_jumps(placed.source_turns),
        turn=RootTurn(rig, model, placed.turns),
    )
    paths = settled_paths(rig, model, index, qpos, travel, stance, plan, handle_map.joints)
    artifacts = measure(
        model,
        qpos,
        paths,
        stance,
        names,
        placed.fps,
        dof_names(model),
        rig_ranges(rig, index.qpos, model.nq),
        speed_limits(model, max_speed),
        skip=index.qpos[root].tolist(),
    )
    del paths, stance, plan  # before the result's arrays are made (a long clip's peak memory)
    result = placed.result(motion, frames, model, qpos, errors, converged, capped, in_place, travel=travel)
    result.artifacts = artifacts
    return result


def dof_names(model: mujoco.MjModel) -> list[str]:
    """(nq,) the name of the joint each qpos entry belongs to, at its first address ("" elsewhere)."""
    names = [""] * model.nq
    for j, address in enumerate(model.jnt_qposadr.tolist()):
        names[address] = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
    return names


@dataclass
class Placed:
    """A capture placed onto a :class:`~kinrig.retarget.skeleton.Skeleton`, ready for IK: the handle
    mapping, the alignment, the clip's ``times`` at ``fps``, the capture's joints ``positions`` (T, J, 3) at
    those times, the capture's own largest joint turn per frame ``source_turns`` (T − 1,) degrees, the
    handles' ``targets`` (T, k, 3) with the capture's facing taken out and that facing's ``turns``
    H(t) (T, 3, 3) (:mod:`~kinrig.retarget.align`)."""

    skeleton: Skeleton
    handles: HandleMap
    alignment: Alignment
    times: FloatArray
    fps: float
    positions: FloatArray
    source_turns: FloatArray
    targets: FloatArray
    turns: FloatArray
    limbs: list[Limb] = field(default_factory=list)  # the hands and feet placed from their limbs' roots

    def result(
        self,
        motion: Motion,
        frames: slice,
        model: mujoco.MjModel,
        qpos: FloatArray,
        errors: FloatArray,
        converged: np.ndarray,
        capped: np.ndarray,
        in_place: bool,
        dofs: list[str] | None = None,
        targets: FloatArray | None = None,
        travel: FloatArray | None = None,
    ) -> Retargeted:
        """The :class:`Retargeted` of poses ``qpos`` (T, nq) solved on ``model`` for these targets (turned by
        H(t)), with the quality report; ``dofs`` the clip's columns, hinge or slide names (default every rig
        DOF), the ones the largest joint change is taken over."""
        skeleton, handle_map = self.skeleton, self.handles
        rest = skeleton.rest
        root = skeleton.root
        targets = rest[root] + turn_points(self.turns, (self.targets if targets is None else targets) - rest[root])
        if travel is None:
            travel = rest[root] + root_path(self.positions, self.alignment)
        if in_place:
            travel = None
        labels = [skeleton.label(j) for j in handle_map.joints]
        if dofs is None:
            angles, columns = qpos, dof_names(model)
        else:  # the clip's columns only (a robot's free root is no angle)
            joint_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, d) for d in dofs]
            angles, columns = qpos[:, model.jnt_qposadr[joint_ids]], list(dofs)
        turns = self.source_turns
        report = quality(
            skeleton, handle_map.joints, labels, targets, errors, converged, angles, columns, turns, capped
        )
        return Retargeted(
            motion,
            handle_map,
            self.alignment,
            self.times,
            self.fps,
            qpos,
            travel,
            targets,
            errors,
            self.positions,
            report,
            handle_map.describe(skeleton, motion),
            frames,
            rest[root].copy(),
            dofs=dofs,
        )


def place(
    skeleton: Skeleton,
    motion: Motion,
    mapping: dict[int, int | None] | None = None,
    handles: list[int] | None = None,
    limb_weight: float = 0.0,
    scale: float | None = None,
    fps: float | None = None,
    frames: slice = slice(None),
    limbs: bool = False,
    smooth: bool = False,
    limb_kinds: tuple[str, ...] = ("hand", "foot"),
    arm_legs: float | None = None,
) -> Placed:
    """Map the handles, resample the capture to ``fps``, align and scale it onto ``skeleton`` and make the
    handles' targets (the steps before IK, the same for every kind of character). With ``limbs`` the hands
    and feet follow the capture's from the character's shoulders and hips, scaled by limb length
    (:func:`~kinrig.retarget.align.limb_targets`): those of ``limb_kinds``, and with ``arm_legs`` only a limb
    whose reach at rest is at most that many leg lengths (the others keep the median rule). With ``smooth``
    the capture's facing is smoothed first (:func:`~kinrig.retarget.contacts.smooth_facing`)."""
    handle_map = map_handles(skeleton, motion, mapping, limb_weight, handles)
    out_fps = motion.fps if fps is None else float(fps)
    if not (math.isfinite(out_fps) and out_fps > 0):
        raise KinrigError(f"--fps must be a positive number, got {fps}")
    times, positions, source_turns = capture_frames(motion, frames, out_fps)
    rest = skeleton.rest
    root = skeleton.root
    bvh_parts = [parse_name(n)[:2] for n in motion.names]
    rig_parts = [part[:2] for part in skeleton.parts]
    for joint, source in zip(handle_map.joints, handle_map.sources, strict=True):
        rig_parts[joint] = bvh_parts[source]  # the mapping says what a handle is, also on unnamed rigs
    pairs = list(zip(handle_map.joints, handle_map.sources, strict=True))
    leg_top = root if skeleton.leg_top is None else skeleton.leg_top
    alignment = align(positions, bvh_parts, rest, rig_parts, pairs, leg_top, scale)
    if smooth:
        alignment = smooth_facing(alignment, out_fps)
    targets = handle_targets(positions, handle_map.sources, alignment, rest, handle_map.joints, root)
    found = find_limbs(skeleton, motion, handle_map, bvh_parts, positions[0], limb_kinds) if limbs else []
    if arm_legs is not None:  # only limbs of a person's proportions
        leg = leg_length(rest, alignment.up, pairs, bvh_parts, leg_top)
        found = [limb for limb in found if limb.reach <= arm_legs * leg]
    for limb in found:
        targets[:, limb.handle] = limb_targets(positions, limb, alignment, rest)
    return Placed(
        skeleton, handle_map, alignment, times, out_fps, positions, source_turns, targets, alignment.turns(), found
    )
