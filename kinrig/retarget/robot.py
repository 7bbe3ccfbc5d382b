"""Retargeting motion capture onto a robot model (MJCF), with no per-robot file.

The robot is read as it is (:func:`kinrig.io.robot.load_robot`), its end effectors found by name or shape
(:func:`kinrig.io.robot_handles.find_handles`, ``handles=[BODY, …]`` overrides). :func:`robot_skeleton` makes the
:class:`~kinrig.retarget.skeleton.Skeleton` the shared retargeting steps read (:func:`kinrig.retarget.place`):

* the points are the robot's bodies (ids as in the model), at the robot's **posture** (its ``home``/``stand``
  keyframe, else the first, else ``qpos0``: :mod:`kinrig.io.robot`), which is the rest pose the capture's median
  pose lands on and the pose the IK's posture term pulls towards;
* each body's (part, side) is read from its name (:func:`kinrig.core.names.parse_body_name`), and a handle's from its
  role (``left_hand`` → hand, left), so a handle named ``hand_2`` or ``left_lower_arm`` maps onto the capture's
  ``LeftHand``; the up axis and the facing come from these parts as on a rig (:mod:`kinrig.retarget.align`):
  the robot's rest facing is the one the capture's mean facing is turned onto;
* the **leg length** for the scale is the height of the leg's first body (the body below the feet's nearest
  common ancestor on the first foot's chain: the hip) above the mean of the feet, against the capture's root
  height above its feet (a robot's root body is often its torso, above the hips); with no feet found, the
  mapped points' height ratio (:mod:`kinrig.retarget.align`);
* the size L is the bounding-box diagonal of the robot's bodies at the posture.

A role with no body (Gymnasium's humanoid has no head) is left out and reported (:attr:`RobotTargets.missing`);
the other handles are retargeted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinrig.core.names import parse_body_name
from kinrig.io.robot import Robot
from kinrig.io.robot_handles import Found, Missing, find_handles
from kinrig.retarget.skeleton import Part, Skeleton

#: a handle role's (part, side): ``left_hand`` → ("hand", "L"), ``head`` → ("head", None)
_SIDES = {"left": "L", "right": "R"}


@dataclass(frozen=True)
class RobotTargets:
    """A robot as a retargeting target: its skeleton, the handles found (with why) and the roles missing."""

    robot: Robot
    skeleton: Skeleton
    found: list[Found]
    missing: list[Missing]

    def lines(self) -> list[str]:
        """``'left_hand: left_lower_arm (name: …)'`` per handle, ``'head: none (…); retargeted without it'``."""
        out = [f"{f.role}: {f.body} ({f.rule}: {f.why})" for f in self.found]
        out += [f"{m.role}: none ({m.why}); retargeted without it" for m in self.missing]
        return out


def role_part(role: str) -> Part:
    """(part, side, rank 0) of a handle role: ``left_foot`` → ("foot", "L", 0); a ``--handles`` body's role
    (its own name when the table does not know it) is read as a body name."""
    side, _, kind = role.rpartition("_")
    if side in _SIDES and kind in ("hand", "foot"):
        return kind, _SIDES[side], 0
    if role == "head":
        return "head", None, 0
    part, found_side, _ = parse_body_name(role)
    return part, found_side, 0


def robot_targets(robot: Robot, handles: list[str] | None = None) -> RobotTargets:
    """The retargeting target of ``robot`` (module docstring); ``handles`` body names override the found ones."""
    found, missing = find_handles(robot, handles)
    return RobotTargets(robot, robot_skeleton(robot, found), found, missing)


def robot_skeleton(robot: Robot, found: list[Found]) -> Skeleton:
    """The :class:`Skeleton` of ``robot`` at its posture with the handles ``found`` (module docstring)."""
    model = robot.model
    data = robot.posed()
    names = robot.body_names
    parents = [-1 if b in (0, robot.root_body) else int(p) for b, p in enumerate(robot.parents)]
    parts: list[Part] = [parse_body_name(n) for n in names]
    parts[0] = (None, None, 0)  # the world
    handle_ids = []
    for f in found:
        body = robot.body_id(f.body)
        assert body is not None  # find_handles names bodies of the model
        parts[body] = role_part(f.role)
        handle_ids.append(body)
    inside = _subtree(parents, robot.root_body, model.nbody)
    rest = np.array(data.xpos, dtype=np.float64)
    points = rest[inside]
    size = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) or 1.0
    feet = [robot.body_id(f.body) for f in found if f.role.endswith("_foot")]
    leg = _leg_top(parents, [b for b in feet if b is not None])
    return Skeleton(
        names=names,
        parts=parts,
        parents=parents,
        rest=rest,
        root=robot.root_body,
        handles=handle_ids,
        size=size,
        kind="robot",
        leg_top=leg,
    )


def _subtree(parents: list[int], top: int, count: int) -> list[int]:
    inside = {top}
    for b in range(top + 1, count):  # MuJoCo numbers a body after its parent
        if parents[b] in inside:
            inside.add(b)
    return sorted(inside)


def _chain(parents: list[int], body: int) -> list[int]:
    """``body`` and its ancestors up to the root (the root last)."""
    out = [body]
    while parents[out[-1]] >= 0:
        out.append(parents[out[-1]])
    return out


def _leg_top(parents: list[int], feet: list[int]) -> int | None:
    """The first body of the first foot's leg: on its chain, the body just below the feet's nearest common
    ancestor (None with fewer than two feet)."""
    if len(feet) < 2:
        return None
    chains = [_chain(parents, f) for f in feet]
    common = set(chains[0]).intersection(*chains[1:])
    first = chains[0]
    for i, body in enumerate(first):
        if body in common:
            return first[i - 1] if i > 0 else None
    return None
