"""The character rig: skeleton, mesh and skinning weights, as plain numpy data (no MuJoCo here).

Joint i has parent ``parents[i]`` (-1 for the root) and the local rest transform

    M_local(i) = [ R_orient(i) · R_euler(i) | t(i) ],

R_orient from the joint orient (order xyz), R_euler from the rest Euler angles in the joint's rotate
order (see :mod:`kinrig.core.rotations`). Globals compose down the tree: M_global(i) = M_global(parent) · M_local(i).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.rotations import AXES, euler_matrices, euler_matrix


@dataclass(frozen=True)
class SkinWeights:
    """Sparse skinning weights as sorted (vertex, joint, weight) triples, each row summing to 1."""

    vertex: IntArray
    joint: IntArray
    weight: FloatArray
    num_vertices: int
    num_joints: int

    def dense(self) -> FloatArray:
        """The (num_vertices, num_joints) weight matrix."""
        matrix = np.zeros((self.num_vertices, self.num_joints))
        np.add.at(matrix, (self.vertex, self.joint), self.weight)
        return matrix

    def dominant_joint(self) -> IntArray:
        """For each vertex, the joint with its largest weight."""
        return np.asarray(np.argmax(self.dense(), axis=1), dtype=np.int64)

    def padded(self, width: int | None = None) -> tuple[IntArray, FloatArray]:
        """(joints, weights), each (num_vertices, width): every vertex's influences, padded with weight 0.

        ``width`` defaults to the largest number of influences of any vertex.
        """
        counts = np.bincount(self.vertex, minlength=self.num_vertices)
        width = int(counts.max(initial=0)) if width is None else width
        if counts.max(initial=0) > width:
            raise ValueError(f"width={width} is below the largest influence count {counts.max()}")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        slot = np.arange(self.vertex.size) - starts[self.vertex]
        joints = np.zeros((self.num_vertices, width), dtype=np.int64)
        weights = np.zeros((self.num_vertices, width))
        joints[self.vertex, slot] = self.joint
        weights[self.vertex, slot] = self.weight
        return joints, weights

    @staticmethod
    def from_triples(
        vertex: IntArray, joint: IntArray, weight: FloatArray, num_vertices: int, num_joints: int
    ) -> SkinWeights:
        """Sorted by (vertex, joint), with repeated pairs summed and zero weights dropped."""
        key = np.asarray(vertex, dtype=np.int64) * num_joints + np.asarray(joint, dtype=np.int64)
        unique, inverse = np.unique(key, return_inverse=True)
        summed = np.bincount(inverse, weights=np.asarray(weight, dtype=np.float64))
        keep = summed != 0.0
        unique, summed = unique[keep], summed[keep]
        return SkinWeights(unique // num_joints, unique % num_joints, summed, num_vertices, num_joints)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SkinWeights):
            return NotImplemented
        return (
            self.num_vertices == other.num_vertices
            and self.num_joints == other.num_joints
            and np.array_equal(self.vertex, other.vertex)
            and np.array_equal(self.joint, other.joint)
            and np.array_equal(self.weight, other.weight)
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class JointLimit:
    """Range of one Euler angle, in degrees."""

    lower: float
    upper: float


@dataclass
class Rig:
    """A character: skeleton (angles in degrees, as in the files), triangle mesh and optional weights."""

    parents: IntArray
    rest_translations: FloatArray
    rest_euler_deg: FloatArray
    joint_orients_deg: FloatArray
    rotate_orders: list[str]
    vertices: FloatArray
    faces: IntArray
    weights: SkinWeights | None
    handles: list[int]
    names: list[str] | None = None
    #: ``limits[i][axis]`` for axis in "xyz"; joints or axes without an entry are free.
    limits: dict[int, dict[str, JointLimit]] = field(default_factory=dict)
    #: ``stiffness[i]``: the IK stiffness of joint i (> 0); joints without one take the IK's default rule.
    stiffness: dict[int, float] = field(default_factory=dict)
    #: joint ids (ascending) whose IK targets take an orientation by default when they are handles.
    orient: list[int] = field(default_factory=list)

    @property
    def num_joints(self) -> int:
        return int(self.parents.size)

    @property
    def root(self) -> int:
        return int(np.flatnonzero(self.parents < 0)[0])

    def joint_name(self, i: int) -> str:
        """The MJCF body name of joint ``i``: its name from the names file, else ``joint_<i>``."""
        return self.names[i] if self.names else f"joint_{i}"

    def children(self, i: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == i)]

    def topological_order(self) -> list[int]:
        """Joints ordered so that every parent comes before its children (depth by depth from the root)."""
        return [joint for level in self._depth_levels() for joint in level.tolist()]

    def descendants(self, i: int) -> list[int]:
        """Joint ``i`` and every joint below it."""
        found, stack = [], [i]
        while stack:
            joint = stack.pop()
            found.append(joint)
            stack.extend(self.children(joint))
        return sorted(found)

    def local_rotations(self, euler: FloatArray) -> FloatArray:
        """(…, n, 3, 3) each joint's rotation in its parent's frame, R_orient · R_euler, for Euler angles
        (…, n, 3) in radians (:func:`kinrig.core.rotations.euler_matrices`: all joints at once)."""
        return euler_matrix(np.radians(self.joint_orients_deg), "xyz") @ euler_matrices(euler, self.rotate_orders)

    def local_transforms(self, euler_deg: FloatArray | None = None) -> FloatArray:
        """(n, 4, 4) local transforms [R_orient · R_euler | t] for Euler angles in degrees (default: rest)."""
        local = np.tile(np.eye(4), (self.num_joints, 1, 1))
        local[:, :3, :3] = self.local_rotations(np.radians(self.rest_euler_deg if euler_deg is None else euler_deg))
        local[:, :3, 3] = self.rest_translations
        return local

    def global_transforms(self, euler_deg: FloatArray | None = None) -> FloatArray:
        """(n, 4, 4) world transforms M_global = M_global(parent) · M_local (default: the rest pose)."""
        local = self.local_transforms(euler_deg)
        world = np.empty_like(local)
        roots, *levels = self._depth_levels()
        world[roots] = local[roots]
        for level in levels:  # every joint of one depth at once
            world[level] = world[self.parents[level]] @ local[level]
        return world

    def _depth_levels(self) -> list[IntArray]:
        """The joints of depth 0 (the roots), 1, 2, … (each an index array)."""
        children: dict[int, list[int]] = {}
        for joint, parent in enumerate(self.parents.tolist()):
            children.setdefault(parent, []).append(joint)
        levels, level = [], children.get(-1, [])
        while level:
            levels.append(np.array(level, dtype=np.int64))
            level = [child for joint in level for child in children.get(joint, [])]
        return levels

    def rest_joint_positions(self) -> FloatArray:
        """(n, 3) world positions of the joints at rest."""
        return self.global_transforms()[:, :3, 3].copy()

    def size(self, rest: FloatArray | None = None) -> float:
        """A length scale of the character: the bounding-box diagonal of mesh and joints (``rest``: the
        joints' rest positions if the caller has them, :meth:`rest_joint_positions`)."""
        joints = self.rest_joint_positions() if rest is None else rest
        points = np.empty((len(self.vertices) + len(joints), 3), order="F")  # columns contiguous: fast max/min
        points[: len(self.vertices)] = self.vertices
        points[len(self.vertices) :] = joints
        return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))

    def limited_around_rest(self, span_deg: float) -> Rig:
        """A copy whose every Euler angle is limited to its rest value ± ``span_deg`` degrees."""
        limits = {
            j: {axis: JointLimit(rest - span_deg, rest + span_deg) for axis, rest in zip(AXES, angles, strict=True)}
            for j, angles in enumerate(self.rest_euler_deg.tolist())
        }
        return replace(self, limits=limits)

    def limit(self, joint: int, axis: str) -> JointLimit | None:
        assert axis in AXES
        return self.limits.get(joint, {}).get(axis)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Rig):
            return NotImplemented
        arrays = ("parents", "rest_translations", "rest_euler_deg", "joint_orients_deg", "vertices", "faces")
        return (
            all(np.array_equal(getattr(self, a), getattr(other, a)) for a in arrays)
            and self.rotate_orders == other.rotate_orders
            and self.weights == other.weights
            and self.handles == other.handles
            and self.names == other.names
            and self.limits == other.limits
            and self.stiffness == other.stiffness
            and self.orient == other.orient
        )

    __hash__ = None  # type: ignore[assignment]
