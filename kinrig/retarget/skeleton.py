"""What retargeting reads from the character it retargets onto, whatever it is: a :class:`Skeleton`.

A skeleton is a tree of points (a rig's joints, a robot's bodies), point i with

* ``names[i]`` (``[]`` for a rig without joint names: the course's armadillo) and ``parts[i]``, its
  (part, side) in :mod:`kinrig.core.names`' table, (None, None) when the name says nothing;
* ``parents[i]`` (-1 above the root), ``rest[i]`` its position in the rest pose (model frame);
* ``root``: the point whose travel is the capture's root travel, ``handles`` the points that follow the
  capture by default, ``size`` the character's size L (handle errors and tolerances are fractions of it);
* ``leg_top``: the point whose height above the feet is the leg length of the scale (None: the root, the
  hips of a rig).

:meth:`Skeleton.from_rig` reads a CS520 rig (every joint a point, the names parsed by
:func:`~kinrig.core.names.parse_name`, the handles the bundle's IK handles); the robot side
(:mod:`kinrig.retarget.robot`) builds one from an MJCF's bodies. The mapping, alignment and quality code reads
only this, so both go through one copy of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import KinrigError
from kinrig.core.names import FALLBACK, parse_name
from kinrig.core.rig import Rig

#: (part, side, rank) of a point: as :func:`kinrig.core.names.parse_name` reads a name
Part = tuple[str | None, str | None, int]


@dataclass(frozen=True)
class Skeleton:
    """A retargeting target (module docstring)."""

    names: list[str]
    parts: list[Part]
    parents: list[int]
    rest: FloatArray  # (n, 3)
    root: int
    handles: list[int]
    size: float
    kind: str = "rig"  # what a point is called in messages: "rig" (joints) or "robot" (bodies)
    leg_top: int | None = None  # the point whose height above the feet is the leg length (None: the root)

    @property
    def num_points(self) -> int:
        return len(self.parents)

    @staticmethod
    def from_rig(rig: Rig) -> Skeleton:
        """The skeleton of a CS520 rig: its joints, names, rest pose, IK handles and size."""
        rest = rig.rest_joint_positions()
        names = list(rig.names or [])
        parts: list[Part] = [parse_name(n) for n in names] if names else [(None, None, 0)] * rig.num_joints
        return Skeleton(
            names=names,
            parts=parts,
            parents=[int(p) for p in rig.parents],
            rest=rest,
            root=rig.root,
            handles=list(rig.handles),
            size=rig.size(rest),
        )

    def label(self, point: int) -> str:
        """``'hand_L (14)'``, or ``'joint 14'`` without names."""
        return f"{self.names[point]} ({point})" if self.names else f"joint {point}"

    def point(self, token: str) -> int:
        """A point by id or name (``--map`` HANDLE); KinrigError listing the names when there is none."""
        what = "joint" if self.kind == "rig" else "body"
        if token.lstrip("-").isdigit():
            point = int(token)
            if not 0 <= point < self.num_points:
                raise KinrigError(f"--map: {what} {point} is out of range 0..{self.num_points - 1}")
            return point
        if self.names and token in self.names:
            return self.names.index(token)
        named = ", ".join(n for n in self.names if n)
        known = f"its names: {named}" if self.names else "it has no joint names: use ids"
        raise KinrigError(f"--map: the {self.kind} has no {what} {token!r} ({known})")

    def find(self, part: str, side: str | None) -> int | None:
        """The best-ranked point of ``part`` and ``side`` (falling back along
        :data:`~kinrig.core.names.FALLBACK`, as :func:`~kinrig.core.names.find_part` does on names), or None."""
        while True:
            ranked = [(rank, i) for i, (p, s, rank) in enumerate(self.parts) if p == part and s == side]
            if ranked:
                return min(ranked)[1]
            if part not in FALLBACK:
                return None
            part = FALLBACK[part]

    def reach(self, point: int) -> float:
        """Summed bone lengths from the root's side of the tree down to ``point`` (rest positions)."""
        total = 0.0
        while self.parents[point] >= 0 and point != self.root:
            parent = self.parents[point]
            total += float(np.linalg.norm(self.rest[point] - self.rest[parent]))
            point = parent
        return total


def skeleton_of(target: Rig | Skeleton) -> Skeleton:
    """``target`` as a :class:`Skeleton` (a rig is read by :meth:`Skeleton.from_rig`)."""
    return target if isinstance(target, Skeleton) else Skeleton.from_rig(target)


def chain(parents: list[int], point: int) -> list[int]:
    """``point`` and its ancestors (the top last)."""
    out = [point]
    while parents[out[-1]] >= 0:
        out.append(parents[out[-1]])
    return out


def limb_top(parents: list[int], end: int, other: int) -> int | None:
    """The first point of the limb that ``end`` ends, the limb paired with ``other``'s: on ``end``'s chain, the
    point just below the two ends' nearest common ancestor (a hip for two feet, a shoulder for two hands);
    None if ``end`` is that ancestor."""
    common = set(chain(parents, other))
    below = None
    for point in chain(parents, end):
        if point in common:
            return below
        below = point
    return None


def limb_length(parents: list[int], points: FloatArray, end: int, top: int | None) -> float:
    """The summed bone lengths from ``end`` up to its ancestor ``top`` (``points`` (n, 3) positions; 0 for
    None)."""
    total, point = 0.0, end
    while top is not None and point != top:
        parent = parents[point]
        total += float(np.linalg.norm(points[point] - points[parent]))
        point = parent
    return total
