"""The capture's skeleton in the character's frame, for drawing beside a retargeted clip.

``kinrig retarget`` writes how it placed the capture into the clip's header::

    # source frames: 0:524             the BVH frames used (a Python slice)
    # source scale: 0.0215877…         S, BVH units → model units
    # source rotation: r00 r01 … r22   A, BVH axes → the bundle's axes (row by row)
    # source origin: x y z             the character's root at rest

so that, with the BVH file, the capture's joints at clip time t are

    p_j(t) = r(t) + S·A·(b_j(t) − b_root(t)),

r(t) the clip's root translation (the origin for an in-place clip) and b(t) the BVH's world positions
interpolated at frame ``start + t·fps``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import KinrigError
from kinrig.io.bvh import Motion
from kinrig.io.clip import Clip

KEYS = ("source frames", "source scale", "source rotation", "source origin")


def source_metadata(motion: Motion, frames: slice, scale: float, rotation: FloatArray, origin: FloatArray) -> list[str]:
    """The header lines (module docstring) of a capture placed with ``scale``, ``rotation`` at ``origin``."""
    chosen = range(motion.num_frames)[frames]
    return [
        f"source frames: {chosen.start}:{chosen.stop}" + ("" if chosen.step == 1 else f":{chosen.step}"),
        f"source scale: {scale!r}",
        "source rotation: " + " ".join(repr(float(v)) for v in np.asarray(rotation).ravel()),
        "source origin: " + " ".join(repr(float(v)) for v in np.asarray(origin).ravel()),
    ]


@dataclass
class SourceSkeleton:
    """The capture's joints (``parents`` as in the BVH) at any clip time, in the bundle's frame."""

    parents: IntArray
    positions: FloatArray  # (F, J, 3) BVH world positions of the frames used
    fps: float
    scale: float
    rotation: FloatArray
    origin: FloatArray
    clip: Clip

    @staticmethod
    def from_clip(clip: Clip, motion: Motion) -> SourceSkeleton:
        """The capture of ``clip`` (a clip written by ``kinrig retarget`` from ``motion``)."""
        fields: dict[str, str] = {}
        for line in clip.metadata:
            key, _, value = line.partition(":")
            if key.strip() in KEYS:
                fields[key.strip()] = value.strip()
        missing = [k for k in KEYS if k not in fields]
        if missing:
            raise KinrigError(
                f"the clip's header has no '{missing[0]}' line: only clips written by 'kinrig retarget' can show "
                "their capture beside them"
            )
        try:
            parts = [int(p) if p else None for p in fields["source frames"].split(":")]
            scale = float(fields["source scale"])
            rotation = np.array([float(v) for v in fields["source rotation"].split()]).reshape(3, 3)
            origin = np.array([float(v) for v in fields["source origin"].split()]).reshape(3)
        except ValueError as err:
            raise KinrigError(f"the clip's source lines cannot be read: {err}") from None
        chosen = range(motion.num_frames)[slice(*parts)]
        if len(chosen) < 1 or chosen.stop > motion.num_frames:
            raise KinrigError(
                f"the clip was made from frames {fields['source frames']} of a capture; {motion.path} has "
                f"{motion.num_frames}: is it the same file?"
            )
        positions, _ = motion.forward(slice(chosen.start, chosen.stop, chosen.step))
        fps = motion.fps / chosen.step
        return SourceSkeleton(motion.parents, positions, fps, scale, rotation, origin, clip)

    def at(self, t: float) -> FloatArray:
        """(J, 3) the capture's joints at clip time ``t`` (module docstring), in the bundle's frame."""
        count = len(self.positions)
        u = min(max(t * self.fps, 0.0), count - 1.0)
        k = min(int(u), max(count - 2, 0))
        w = u - k if count > 1 else 0.0
        b = (1 - w) * self.positions[k] + w * self.positions[min(k + 1, count - 1)]
        root = self.clip.root_at(t)
        start = self.origin if root is None else root
        return np.asarray(start + self.scale * (b - b[0]) @ self.rotation.T)
