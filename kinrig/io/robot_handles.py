"""End effectors of a robot model found without configuration: by body names, else by the skeleton's shape.

The handles are :data:`ROLES`: the head, the hands and the feet. Each found handle records why (:class:`Found`);
each role not found says why not (:class:`Missing`), and the rest go on.

**Names** (:func:`kinrig.core.names.parse_body_name`, the synonym table shared with retargeting). For each role
the best-ranked body of its part is taken, the deepest in the tree on a tie:

* hand: a ``hand``/``wrist`` body; else the arm's last link, a forearm/elbow body (``l_el_link``,
  ``left_lower_arm``), else an arm body (``arm_joint_L__2_``), that ends its chain (no child body);
* foot: a ``foot``/``ankle``/``ank_roll`` body; else a toe body; else a leg/shin body that ends its chain;
* head: a ``head``/``head_tilt`` body; else a neck body that ends its chain.

A name's side word (``l_``, ``left_``, ``_R`` …) gives its side; a name without one (ToddlerBot's ``hand`` and
``hand_2``) takes the side of the body's place: its lateral offset from the root in the root's frame at the
posture, ``(x_b − x_root) · R_root e_y``, positive = left (a robot facing +x with +z up, MuJoCo's convention).

**Shape**, for a role the names do not fill. The chain ends are the bodies without a child body below the root;
ranked by depth (bodies from the root), ties by height:

* feet: the lowest end on each side;
* hands: the two deepest ends left, one on each side;
* a hand's or foot's end that is a finger or a toe is replaced by the body above it where the limb fans out into
  three or more chains, all on its side (the palm);
* head: the highest end left, above the hands' chains' first bodies (the shoulders).

A body already taken by another role is not taken again. ``handles=["BODY", …]`` (``--handles``) overrides it all:
those bodies, in that order, each role read from its name or the body's name itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import InputError
from kinrig.core.names import LIMB_END_OF, parse_body_name
from kinrig.io.robot import Robot

ROLES = ("head", "left_hand", "right_hand", "left_foot", "right_foot")
#: role kind → the parts whose bodies stand for it, best first; ``True`` = only a chain end may stand
PARTS: dict[str, tuple[tuple[str, bool], ...]] = {
    kind: own + tuple((part, True) for part, end in LIMB_END_OF.items() if end == kind)
    for kind, own in (
        ("hand", (("hand", False),)),
        ("foot", (("foot", False), ("toe", False))),
        ("head", (("head", False),)),
    )
}
#: |lateral offset| below which a body is on neither side (model units)
MIDLINE = 1e-6


@dataclass(frozen=True)
class Found:
    role: str
    body: str
    rule: str  # "name", "shape" or "--handles"
    why: str


@dataclass(frozen=True)
class Missing:
    role: str
    why: str


def find_handles(
    robot: Robot, handles: list[str] | None = None, frame: tuple[FloatArray, FloatArray] | None = None
) -> tuple[list[Found], list[Missing]]:
    """The handles of ``robot`` and the roles not found (see the module docstring); ``frame`` = (left, up),
    world directions, for a model whose root frame's +y is not its left (default: the root's +y, world +z)."""
    if handles:
        return _given(robot, handles), []
    lateral, height = _placement(robot, frame)
    depth = _depths(robot)
    found: dict[str, Found] = {}
    for role in ROLES:
        hit = _by_name(robot, role, lateral, depth)
        if hit is not None and all(hit.body != f.body for f in found.values()):
            found[role] = hit
    for role, hit in _by_shape(robot, lateral, height, depth, taken={f.body for f in found.values()}).items():
        if role not in found:
            found[role] = hit
    missing = [Missing(role, _why_missing(role)) for role in ROLES if role not in found]
    return [found[role] for role in ROLES if role in found], missing


def _why_missing(role: str) -> str:
    kind = role.split("_")[-1]
    parts = " or ".join(part for part, _ in PARTS[kind])
    return f"no body named as a {parts}, and no chain end in the skeleton's shape for it"


def _given(robot: Robot, handles: list[str]) -> list[Found]:
    found = []
    for name in handles:
        if robot.body_id(name) is None:
            raise InputError(
                "--handles", f"no body '{name}' in {robot.path} (bodies: {', '.join(robot.body_names[1:])})"
            )
        part, side, _ = parse_body_name(name)
        role = f"{ {'L': 'left_', 'R': 'right_'}.get(side or '', '') }{part}" if part else name
        found.append(Found(role, name, "--handles", "given on the command line"))
    return found


def _placement(robot: Robot, frame: tuple[FloatArray, FloatArray] | None) -> tuple[np.ndarray, np.ndarray]:
    """Each body's lateral offset from the root (root frame's +y, or ``frame``'s left) and height (world z, or
    ``frame``'s up), at the posture."""
    data = robot.posed()
    root = robot.root_body
    offset = data.xpos - data.xpos[root]
    if frame is not None:
        return offset @ np.asarray(frame[0]), data.xpos @ np.asarray(frame[1])
    lateral = offset @ data.xmat[root].reshape(3, 3)[:, 1]
    return lateral, np.array(data.xpos[:, 2])


def _depths(robot: Robot) -> list[int]:
    parents = robot.parents
    depth = [0] * len(parents)
    for b in range(1, len(parents)):
        depth[b] = depth[parents[b]] + 1
    return depth


def _side_word(lateral: float) -> str | None:
    if lateral > MIDLINE:
        return "left"
    if lateral < -MIDLINE:
        return "right"
    return None


def _by_name(robot: Robot, role: str, lateral: np.ndarray, depth: list[int]) -> Found | None:
    side_wanted, _, kind = role.rpartition("_")
    names = robot.body_names
    for part, end_only in PARTS[kind]:
        best: tuple[int, int, int, str] | None = None  # (rank, -depth, body, how the side was read)
        for b in range(1, len(names)):
            found_part, side, rank = parse_body_name(names[b])
            if found_part != part or (end_only and robot.children(b)):
                continue
            if side_wanted:
                side_word = {"L": "left", "R": "right"}.get(side or "") or _side_word(float(lateral[b]))
                if side_word != side_wanted:
                    continue
                how = "its name's side" if side else f"its place ({float(lateral[b]):+.3f} lateral: {side_word})"
            else:
                how = ""
            key = (rank, -depth[b], b, how)
            if best is None or key < best:
                best = key
        if best is not None:
            body, how = best[2], best[3]
            why = f"'{names[body]}' names a {part}"
            if part != kind:
                why += f" (no {kind} body; the {part} ends its chain)" if end_only else f" (no {kind} body)"
            if how:
                why += f"; side from {how}"
            return Found(role, names[body], "name", why)
    return None


def _by_shape(
    robot: Robot, lateral: np.ndarray, height: np.ndarray, depth: list[int], taken: set[str]
) -> dict[str, Found]:
    names = robot.body_names
    root = robot.root_body
    below = _subtree(robot, root)
    ends = [b for b in below if b != root and not robot.children(b)]
    ends.sort(key=lambda b: (-depth[b], height[b], b))
    left = list(ends)
    found: dict[str, Found] = {}

    def pair(kind: str, what: str, lowest: bool = False) -> None:
        sides: dict[str, int] = {}
        for b in sorted(left, key=lambda b: (height[b], -depth[b], b)) if lowest else left:
            side = _side_word(float(lateral[b]))
            if side is not None and side not in sides:
                sides[side] = b
        if len(sides) < 2:
            return
        for side in ("left", "right"):
            end = sides[side]
            left.remove(end)
            b = _palm(robot, end, lateral)
            if names[b] in taken:
                continue
            palm = f" ('{names[end]}' ends it: this body fans out into {len(robot.children(b))})" if b != end else ""
            found[f"{side}_{kind}"] = Found(
                f"{side}_{kind}",
                names[b],
                "shape",
                f"the end of {what}, {depth[b] - depth[root]} bodies from the root, on the {side}{palm}",
            )

    pair("foot", "a leg (the lowest chain end on each side)", lowest=True)
    hands_before = set(left)
    pair("hand", "an arm (the longest chains left)")
    hand_ends = hands_before - set(left)
    if hand_ends and left:
        shoulders = [_first_below(robot, root, b) for b in hand_ends]
        top = max(left, key=lambda b: (height[b], -b))
        if height[top] > max(height[s] for s in shoulders) and names[top] not in taken:
            found["head"] = Found("head", names[top], "shape", "the highest chain end above the arms' shoulders")
    return found


def _palm(robot: Robot, end: int, lateral: np.ndarray) -> int:
    """The body above chain end ``end`` where its limb fans out into three or more chains all on ``end``'s side
    (a hand's fingers, a foot's toes), else ``end`` itself."""
    side = _side_word(float(lateral[end]))
    body = robot.parents[end]
    while body > 0 and body != robot.root_body:
        inside = _subtree(robot, body)
        if any(_side_word(float(lateral[b])) != side for b in inside):
            return end
        if len(robot.children(body)) >= 3:
            return body
        body = robot.parents[body]
    return end


def _subtree(robot: Robot, top: int) -> list[int]:
    parents = robot.parents
    inside = {top}
    for b in range(top + 1, len(parents)):  # MuJoCo numbers a body after its parent
        if parents[b] in inside:
            inside.add(b)
    return sorted(inside)


def _first_below(robot: Robot, root: int, body: int) -> int:
    """The body on the path from ``root`` to ``body`` just below ``root``."""
    parents = robot.parents
    while parents[body] != root and body != 0:
        body = parents[body]
    return body
