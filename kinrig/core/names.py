"""Joint names across capture dialects: a synonym table (data) and the left/right conventions.

A name is read as (part, side): the namespace is dropped (``mixamorig:LeftHand`` → ``LeftHand``, also
``a|b|LeftHand``), then the Rigify/Blender prefixes ``DEF-``, ``ORG-``, ``MCH-``; the side is found by the
first convention that matches:

====================  =====================================================
``LeftHand``           ``Left``/``Right`` prefix (CMU, Mixamo, HumanIK, MotionBuilder)
``Hand_Left``          ``Left``/``Right`` suffix after a separator or a lower-case letter
``l_hand``, ``L.hand``  one letter and a separator (``_ . - space``) in front, maybe after a
                       first word (3ds Max's ``Bip01 L Hand``)
``LHipJoint``          ``L``/``R`` in front of a capital (CMU)
``hand_L``, ``hand.R``  a separator and one letter at the end (Blender, Rigify, kinrig's critter)
====================  =====================================================

What is left, lower-cased without separators, is looked up in :data:`SIDED` (when a side was found) or
:data:`UNSIDED`. Earlier synonyms rank first when several joints of one file name the same part
(CMU's ``LeftHand`` before ``LeftFingerBase``). End Sites are read as ``<parent>_End`` (:mod:`kinrig.io.bvh`),
so ``Head_End`` is the head's top.

Robot bodies (MJCF, :func:`parse_body_name`) are named after their servo links: ``l_ank_roll_link``,
``neck_yaw_link_v2``, and a mirrored copy of a side-less part gets ``_2`` (ToddlerBot's ``hand``/``hand_2``).
The suffixes ``_link``, ``_v<N>`` and ``_<N>`` (and trailing separators) are dropped before the lookup, so are
the :data:`FILLER_WORDS` of glTF skins (``Skeleton_arm_joint_L__4_`` → ``arm``, side L), and a part is found with
or without a side word (a robot's ``hand`` has none; its side comes from where the body is, see
:mod:`kinrig.io.robot_handles`). The robot synonyms (``el``, ``ank_roll``, ``head_tilt`` …) rank after the
capture dialects' names.
"""

from __future__ import annotations

import re
from functools import lru_cache

#: part → base names (lower case, no separators) with a side, best first.
SIDED: dict[str, tuple[str, ...]] = {
    "clavicle": ("shoulder", "clavicle", "collar", "collarbone"),
    "upper_arm": ("arm", "upperarm", "uparm", "humerus", "shoulderjoint"),
    "forearm": ("forearm", "lowerarm", "lowarm", "elbow", "radius", "el", "elbowroll", "elbowpitch"),
    "hand": ("hand", "wrist", "fingerbase", "palm", "handroot", "wristyaw", "wristroll", "wristpitch"),
    "hand_tip": ("handtip", "handend", "handindex1end", "fingerbaseend", "handmiddle1", "middle1", "handindex1"),
    "thigh": ("upleg", "thigh", "upperleg", "femur", "hip"),
    "shin": ("leg", "shin", "calf", "lowerleg", "lowleg", "knee", "tibia"),
    "foot": ("foot", "ankle", "heel", "ankroll", "ankleroll", "ankpitch", "anklepitch"),
    "toe": ("toebase", "toe", "toes", "ball", "toe0"),
    "toe_tip": ("toetip", "toebaseend", "toeend", "toesend", "toeendsite"),
}

#: part → base names without a side, best first.
UNSIDED: dict[str, tuple[str, ...]] = {
    "hips": ("hips", "pelvis", "hip", "root"),
    "spine": ("spine", "lowerback", "abdomen", "spine0", "torso"),
    "chest": ("chest", "spine2", "spine1", "upperchest", "spine3", "thorax"),
    "neck": ("neck", "neck1", "neck01", "headpan", "headyaw", "neckyaw", "neckpitch"),
    "head": ("head", "headtilt", "headpitch"),
    "head_top": ("headtop", "headtopend", "headend", "headtip", "headnub", "headsite", "skull"),
}

#: When a file has no joint of a part, the nearest part it may stand for (a head for a head top, …).
FALLBACK: dict[str, str] = {
    "head_top": "head",
    "hand_tip": "hand",
    "toe_tip": "toe",
    "toe": "foot",
}

#: A joint named after a limb's part that ends its chain stands for the limb's end (``Skeleton_arm_joint_L__2_``,
#: the arm's last joint, is a hand; ``leg_joint_R_5`` a foot; a neck's last joint the head).
LIMB_END_OF: dict[str, str] = {"forearm": "hand", "upper_arm": "hand", "shin": "foot", "thigh": "foot", "neck": "head"}

#: Parts whose joints end a limb; their parents stand for elbows and knees (limb handles).
LIMB_ENDS = frozenset({"hand", "hand_tip", "foot", "toe", "toe_tip"})
#: Parts of the legs (below the hips): they set the up axis and the leg length.
LEG_PARTS = frozenset({"foot", "toe", "toe_tip", "shin"})
#: Parts whose left and right joints set the facing (left − right), best first.
PAIR_PARTS = ("thigh", "upper_arm", "clavicle", "shin", "forearm", "foot", "hand")

_SEP = r"[_.\- ]"
_SIDE_RULES = (
    re.compile(r"^(?P<side>left|right)" + _SEP + r"?(?P<rest>.+)$", re.IGNORECASE),
    re.compile(r"^(?P<rest>.+?)(?:" + _SEP + r"|(?<=[a-z]))(?P<side>left|right)$", re.IGNORECASE),
    re.compile(r"^(?:\S+" + _SEP + r")?(?P<side>[LlRr])" + _SEP + r"(?P<rest>.+)$"),
    re.compile(r"^(?P<side>[LR])(?P<rest>[A-Z].*)$"),
    re.compile(r"^(?P<rest>.+?)" + _SEP + r"(?P<side>[LlRr])$"),
)
_PREFIX = re.compile(r"^(?:DEF|ORG|MCH)[-_.]")
_SIDED_LOOKUP = {base: (part, rank) for part, bases in SIDED.items() for rank, base in enumerate(bases)}
_UNSIDED_LOOKUP = {base: (part, rank) for part, bases in UNSIDED.items() for rank, base in enumerate(bases)}


def split_side(name: str) -> tuple[str, str | None]:
    """(the name without namespace, prefix and side, side 'L' / 'R' / None)."""
    bare = re.split(r"[:|]", name)[-1]
    bare = _PREFIX.sub("", bare)
    for rule in _SIDE_RULES:
        match = rule.match(bare)
        if match:
            return match.group("rest"), match.group("side")[0].upper()
    return bare, None


def base_name(text: str) -> str:
    return re.sub(r"[^a-z0-9]", "", text.lower())


@lru_cache(maxsize=4096)
def parse_name(name: str) -> tuple[str | None, str | None, int]:
    """(part, side, rank) of a joint name: part None when the table does not know it; rank orders
    synonyms (0 = the best name for its part). Cached: a retarget reads every BVH and rig name, and
    mapping reads the BVH's names once a handle (five regular expressions a name)."""
    rest, side = split_side(name)
    base = base_name(rest)
    if side is not None:
        found = _SIDED_LOOKUP.get(base)
        if found is not None:
            return found[0], side, found[1]
        # a sided name of an unsided part ("Head_L"?) is no match; "hip_L" is a thigh (SIDED)
        return None, side, 0
    found = _UNSIDED_LOOKUP.get(base)
    if found is not None:
        return found[0], None, found[1]
    return None, None, 0


def find_part(names: list[str], part: str, side: str | None) -> int | None:
    """Index of the best-named joint of ``part`` and ``side`` in ``names`` (falling back along
    :data:`FALLBACK`), or None."""
    while True:
        best: tuple[int, int] | None = None
        for index, name in enumerate(names):
            found_part, found_side, rank = parse_name(name)
            if found_part == part and found_side == side and (best is None or rank < best[0]):
                best = (rank, index)
        if best is not None:
            return best[1]
        if part not in FALLBACK:
            return None
        part = FALLBACK[part]


_ROBOT_SUFFIX = re.compile(r"(?:[_.\-]?link|[_.\-]v\d+|[_.\-]+\d+|[_.\-]+)$", re.IGNORECASE)
#: Words of skin joint names that name no part: ``Skeleton_arm_joint_L__4_`` is an ``arm``, ``leg_joint_R_5`` a ``leg``.
FILLER_WORDS = frozenset({"skeleton", "armature", "joint", "jnt", "bone", "bn", "def", "rig"})
_WORD_SEP = re.compile(r"[_.\- ]+")


def strip_robot_suffixes(name: str) -> str:
    """``name`` without its trailing ``_link``, ``_v<N>``, ``_<N>`` and separators (in any order, repeatedly:
    ``arm_joint_L__4_`` → ``arm_joint_L``)."""
    while True:
        stripped = _ROBOT_SUFFIX.sub("", name)
        if stripped == name or not stripped:
            return name
        name = stripped


@lru_cache(maxsize=4096)
def parse_body_name(name: str) -> tuple[str | None, str | None, int]:
    """(part, side, rank) of a robot body name, like :func:`parse_name` but after
    :func:`strip_robot_suffixes` and with any part found with or without a side word (side None then)."""
    rest, side = split_side(strip_robot_suffixes(name))
    words = [word for word in _WORD_SEP.split(rest) if word.lower() not in FILLER_WORDS]
    base = base_name("".join(words) or rest)
    found = _SIDED_LOOKUP.get(base) or _UNSIDED_LOOKUP.get(base)
    if found is None:
        return None, side, 0
    return found[0], side, found[1]
