"""Which BVH joint drives which IK handle of the character.

The handles are the rig's IK handles (``*IKJointIDs``: hands, feet, head on the critter) plus any joint
named in ``--map``. Each is matched by name (:mod:`kinrig.retarget.names`: the same part on the same side)
unless ``--map HANDLE=BVHJOINT`` says otherwise (HANDLE a rig joint id or name; ``HANDLE=-`` drops a
handle). Rigs without joint names (the course's armadillo) need ``--map`` with joint ids.

Limb handles: with ``limb_weight`` w > 0, each mapped hand or foot whose rig has a named elbow or knee on
that side (part ``forearm`` / ``shin``) and whose BVH has one too gets that joint as an extra handle of
weight w (the end handles weigh 1): it keeps elbows and knees bending the way the capture's do.
"""

from __future__ import annotations

from dataclasses import dataclass

from kinrig.core.errors import InputError, KinrigError
from kinrig.core.names import LIMB_END_OF, LIMB_ENDS, find_part, parse_body_name, parse_name
from kinrig.core.rig import Rig
from kinrig.io.bvh import Motion
from kinrig.retarget.skeleton import Skeleton, skeleton_of

#: the elbow or knee part of a limb end
_LIMB_MIDDLE = {"hand": "forearm", "hand_tip": "forearm", "foot": "shin", "toe": "shin", "toe_tip": "shin"}


@dataclass(frozen=True)
class HandleMap:
    """Handles in order: rig joint ids, the BVH joint (index into ``motion.names``) each follows, its IK
    weight, and whether it is a limb handle (an elbow or knee)."""

    joints: list[int]
    sources: list[int]
    weights: list[float]
    limb: list[bool]

    def describe(self, rig: Rig | Skeleton, motion: Motion) -> list[str]:
        """``'hand_L (14) <- LeftHand'`` for each handle."""
        skeleton = skeleton_of(rig)
        return [
            f"{skeleton.label(j)} <- {motion.names[s]}" + (f" (limb, weight {w:g})" if is_limb else "")
            for j, s, w, is_limb in zip(self.joints, self.sources, self.weights, self.limb, strict=True)
        ]


def handle_label(rig: Rig | Skeleton, joint: int) -> str:
    return skeleton_of(rig).label(joint)


def parse_map(text: str | None, rig: Rig | Skeleton, motion: Motion) -> dict[int, int | None]:
    """``'15=LeftHand,hand_R=RightWrist,5=-'`` → {rig joint (a skeleton's point): BVH joint index or None
    (dropped)}."""
    mapping: dict[int, int | None] = {}
    if not text:
        return mapping
    skeleton = skeleton_of(rig)
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        handle_text, sep, joint_text = item.partition("=")
        if not sep or not handle_text.strip() or not joint_text.strip():
            raise KinrigError(f"--map: {item!r} is not HANDLE=BVHJOINT")
        joint = skeleton.point(handle_text.strip())
        name = joint_text.strip()
        if joint in mapping:
            raise KinrigError(f"--map: handle {handle_text.strip()} is mapped twice")
        mapping[joint] = None if name == "-" else bvh_joint(name, motion)
    return mapping


def bvh_joint(name: str, motion: Motion) -> int:
    """A BVH joint by exact name, else by a unique case-insensitive match."""
    if name in motion.names:
        return motion.names.index(name)
    folded = [i for i, n in enumerate(motion.names) if n.lower() == name.lower()]
    if len(folded) == 1:
        return folded[0]
    raise InputError(motion.path, f"--map: no joint {name!r}; the BVH's joints: {', '.join(motion.names)}")


def map_handles(
    rig: Rig | Skeleton,
    motion: Motion,
    explicit: dict[int, int | None] | None = None,
    limb_weight: float = 0.0,
    handles: list[int] | None = None,
) -> HandleMap:
    """Match each handle (``handles``, default the rig's, plus ``explicit``'s keys) to a BVH joint."""
    skeleton = skeleton_of(rig)
    explicit = dict(explicit or {})
    wanted = list(skeleton.handles if handles is None else handles)
    wanted += [j for j in explicit if j not in wanted]
    joints: list[int] = []
    sources: list[int] = []
    missing: list[int] = []
    for joint in wanted:
        if joint in explicit:
            source = explicit[joint]
            if source is None:
                continue  # dropped
        else:
            source = _by_name(skeleton, motion, joint)
            if source is None:
                missing.append(joint)
                continue
        joints.append(joint)
        sources.append(source)
    if missing:
        labels = ", ".join(skeleton.label(j) for j in missing)
        raise InputError(
            motion.path,
            f"no BVH joint matches handle{'s' if len(missing) > 1 else ''} {labels}; the BVH's joints: "
            f"{', '.join(motion.names)}; map them with --map HANDLE=BVHJOINT,... (HANDLE: a rig joint id or name; "
            "HANDLE=- drops one)",
        )
    if not joints:
        raise InputError(motion.path, "no handle is left to retarget (every one was dropped)")
    weights = [1.0] * len(joints)
    limb = [False] * len(joints)
    if limb_weight > 0:
        for source in list(sources):
            extra = _limb_pair(skeleton, motion, source)
            if extra is not None and extra[0] not in joints:
                joints.append(extra[0])
                sources.append(extra[1])
                weights.append(limb_weight)
                limb.append(True)
    return HandleMap(joints, sources, weights, limb)


def _by_name(skeleton: Skeleton, motion: Motion, joint: int) -> int | None:
    part, side, _ = skeleton.parts[joint]
    if (
        part is None and skeleton.names
    ):  # a skin's or robot's name (``leg_joint_R_5``): its limb's end when it ends a chain
        part, side, _ = parse_body_name(skeleton.names[joint])
        if part is not None and joint not in skeleton.parents:
            part = LIMB_END_OF.get(part, part)
    return None if part is None else find_part(motion.names, part, side)


def _limb_pair(skeleton: Skeleton, motion: Motion, source: int) -> tuple[int, int] | None:
    """(rig elbow/knee, BVH elbow/knee) for a limb-end handle, if both are named."""
    part, side, _ = parse_name(motion.names[source])
    if part not in LIMB_ENDS or side is None or not skeleton.names:
        return None
    middle = _LIMB_MIDDLE[part]
    rig_middle = skeleton.find(middle, side)
    bvh_middle = find_part(motion.names, middle, side)
    if rig_middle is None or bvh_middle is None:
        return None
    return rig_middle, bvh_middle
