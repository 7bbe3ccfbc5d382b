"""The bones that bone-heat weights attach vertices to, and point-to-bone distances.

Convention (the CS520 one, read off the course's shipped weights: docs/skinning.md): the bone from joint j to
each of its children is driven by joint j, because weight on joint j moves a vertex with M_skin(j) and the
segment j → child turns rigidly with joint j's frame; leaf joints dominate no vertex. So:

- joint j owns one segment per child (the root of the armadillo owns three: both legs and the spine);
- a leaf joint owns no bone and gets no weight (turning an end effector's own frame moves nothing, as in
  the course data); vertices beyond a leaf go to the segment that ends there, i.e. to the leaf's parent;
- a rig with no segment at all (a single joint) gets a point bone at each joint so every vertex has one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinrig.core.rig import FloatArray, IntArray, Rig


@dataclass(frozen=True)
class Bones:
    """Segments start[b] → end[b] (world, rest pose), each driven by joint owner[b]."""

    start: FloatArray  # (B, 3)
    end: FloatArray  # (B, 3)
    owner: IntArray  # (B,)

    @property
    def count(self) -> int:
        return int(self.owner.size)

    @staticmethod
    def of_rig(rig: Rig) -> Bones:
        """One segment parent → child for every non-root joint, owned by the parent (module docstring)."""
        positions = rig.rest_joint_positions()
        children = np.flatnonzero(rig.parents >= 0)
        if children.size == 0:  # nothing but the root: point bones
            owners = np.arange(rig.num_joints, dtype=np.int64)
            return Bones(positions.copy(), positions.copy(), owners)
        owners = rig.parents[children].astype(np.int64)
        return Bones(positions[owners], positions[children], owners)

    def closest_points(self, points: FloatArray, bone: IntArray) -> FloatArray:
        """(K, 3): the point of bone ``bone[k]`` nearest to ``points[k]`` (pairwise)."""
        start, axis = self.start[bone], self.end[bone] - self.start[bone]
        length2 = np.einsum("ki,ki->k", axis, axis)
        along = np.einsum("ki,ki->k", points - start, axis)
        t = np.clip(np.divide(along, length2, out=np.zeros_like(along), where=length2 > 0), 0.0, 1.0)
        return start + t[:, None] * axis

    def distances(self, points: FloatArray) -> FloatArray:
        """(P, B) Euclidean distance from each point to each segment (clamped projection).

        d(p, [a, b]) = |p − (a + t (b − a))|,  t = clamp((p − a)·(b − a) / |b − a|², 0, 1).
        """
        points = np.asarray(points, dtype=np.float64)
        result = np.empty((points.shape[0], self.count))
        for b in range(self.count):  # one bone at a time keeps memory at O(P)
            axis = self.end[b] - self.start[b]
            length2 = float(axis @ axis)
            relative = points - self.start[b]
            t = np.clip(relative @ axis / length2, 0.0, 1.0) if length2 > 0.0 else np.zeros(points.shape[0])
            result[:, b] = np.linalg.norm(relative - t[:, None] * axis, axis=1)
        return result
