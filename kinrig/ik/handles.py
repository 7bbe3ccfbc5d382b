"""IK handles — points of the character that follow targets — and their Jacobians.

A handle is a point p(θ) in world coordinates; its Jacobian ∂p/∂θ (3 × nv, θ = qpos in radians) is what
the step rules of :mod:`kinrig.ik.steps` invert. Two kinds:

- **Joint handle** (an int, the rig joint id ``i``): the site ``joint_<i>`` at the joint's origin. Its
  Jacobian is MuJoCo's site Jacobian (``mj_jacSite``); for a hinge d with world axis a_d through the anchor
  c_d that is an ancestor of the site, column d is a_d × (p − c_d), and 0 for any other hinge.
- **Vertex handle** (:class:`VertexHandle`): a mesh vertex v (rest position) skinned by linear blending,

      p(θ) = Σ_j w_j · p_j,     p_j = M_skin(j) v = A_j v + b_j,

  where (A_j, b_j) are the skinning transforms of :func:`kinrig.core.pose.skin_transforms`. Each p_j is the
  vertex carried rigidly by bone j, so ∂p_j/∂θ is the point Jacobian of body j at p_j (``mj_jac``), and

      ∂p/∂θ = Σ_j w_j · J_point(body_j, p_j),

  so IK acts through the skin (the course's extra credit).

:class:`HandleSet` evaluates all handles at once into preallocated buffers (no allocation per iteration
for joint handles). Jacobians need ``mj_kinematics`` and ``mj_comPos`` to have run on the pose.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinrig.core.arrays import FloatArray
from kinrig.core.index import KinematicIndex
from kinrig.core.pose import rest_frames, skin_transforms
from kinrig.core.rig import Rig, SkinWeights


@dataclass(frozen=True)
class VertexHandle:
    """A mesh vertex as an IK handle.

    ``rest_position`` is the vertex at rest (world coordinates), ``joints`` the rig joint ids that move it and
    ``weights`` their skin weights (non-negative, summing to 1). ``vertex`` is the vertex's index in the
    rig's mesh, kept for display; build one with :meth:`from_rig` or :meth:`from_mesh`.
    """

    vertex: int
    rest_position: FloatArray
    joints: NDArray[np.int64]
    weights: FloatArray

    def __init__(self, vertex: int, rest_position: ArrayLike, joints: ArrayLike, weights: ArrayLike) -> None:
        position = np.array(rest_position, dtype=np.float64)
        joint_ids = np.array(joints, dtype=np.int64).reshape(-1)
        blend = np.array(weights, dtype=np.float64).reshape(-1)
        if position.shape != (3,) or not np.isfinite(position).all():
            raise ValueError(f"rest_position must be 3 finite numbers, got {np.shape(rest_position)}")
        if joint_ids.size == 0 or joint_ids.shape != blend.shape:
            raise ValueError(
                f"joints and weights must be non-empty and of one length, got {joint_ids.size}, {blend.size}"
            )
        if not np.isfinite(blend).all() or (blend < 0).any() or abs(blend.sum() - 1.0) > 1e-6:
            raise ValueError(f"weights must be non-negative and sum to 1, got {blend.tolist()}")
        if (joint_ids < 0).any():
            raise ValueError(f"joints must be rig joint ids (>= 0), got {joint_ids.tolist()}")
        object.__setattr__(self, "vertex", int(vertex))
        object.__setattr__(self, "rest_position", position)
        object.__setattr__(self, "joints", joint_ids)
        object.__setattr__(self, "weights", blend)

    @staticmethod
    def from_mesh(vertex: int, vertices: ArrayLike, weights: SkinWeights) -> VertexHandle:
        """The handle of vertex ``vertex`` of the rest mesh ``vertices`` (V, 3), in the model's world frame,
        with its skin weights (use this when the model's frame differs from the rig files', e.g. turned)."""
        points = np.asarray(vertices, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] != weights.num_vertices:
            raise ValueError(f"vertices must have shape ({weights.num_vertices}, 3), got {points.shape}")
        if not 0 <= vertex < points.shape[0]:
            raise ValueError(f"vertex {vertex} is out of range 0..{points.shape[0] - 1}")
        row = weights.vertex == vertex
        return VertexHandle(vertex, points[vertex], weights.joint[row], weights.weight[row])

    @staticmethod
    def from_rig(rig: Rig, vertex: int) -> VertexHandle:
        """The handle of mesh vertex ``vertex`` of ``rig`` (its files' frame), with its skin weights."""
        if rig.weights is None:
            raise ValueError("the rig has no skin weights, so its vertices cannot be handles")
        return VertexHandle.from_mesh(vertex, rig.vertices, rig.weights)


Handle = int | VertexHandle


def describe(handle: Handle) -> str:
    return f"vertex {handle.vertex}" if isinstance(handle, VertexHandle) else f"joint {handle}"


class HandleSet:
    """Positions (k, 3) and stacked Jacobian (3k, nv) of k handles, rows 3h..3h+2 for handle h."""

    def __init__(self, model: mujoco.MjModel, index: KinematicIndex, handles: Sequence[Handle]) -> None:
        if len(handles) == 0:
            raise ValueError("handles must name at least one handle")
        self.model = model
        self.index = index
        self.handles = list(handles)
        self.count = len(self.handles)
        n = index.num_joints
        for h in self.handles:
            if not isinstance(h, VertexHandle) and (isinstance(h, bool) or not isinstance(h, (int, np.integer))):
                raise ValueError(f"handles: {h!r} is neither a rig joint id (int) nor a VertexHandle")
            ids = h.joints if isinstance(h, VertexHandle) else np.array([h])
            if not all(0 <= int(j) < n for j in ids):
                raise ValueError(f"handles: {describe(h)} names a joint outside 0..{n - 1}")
        self.joint_rows = [h for h, x in enumerate(self.handles) if not isinstance(x, VertexHandle)]
        self.vertex_rows = [h for h, x in enumerate(self.handles) if isinstance(x, VertexHandle)]
        #: site id of each joint handle (plain ints: the mj_jacSite binding is fastest with them)
        self.sites = [int(index.site[h]) for h in self.handles if not isinstance(h, VertexHandle)]
        self._site_array = np.array(self.sites, dtype=np.int64)
        #: indices of the joint handles' coordinates in ``site_xpos.reshape(-1)`` (1-D fancy indexing is
        #: about twice as fast as row indexing)
        self.site_coordinates = (3 * self._site_array[:, None] + np.arange(3)).reshape(-1)
        self._joint_rows_array = np.array(self.joint_rows, dtype=np.int64)
        self.only_joints = not self.vertex_rows
        if self.vertex_rows:
            self._init_vertices(model)

    def _init_vertices(self, model: mujoco.MjModel) -> None:
        """Flatten every vertex handle's influences (bone j, weight w_j) into arrays, so a pose costs one
        vectorised skinning op, one ``mj_jac`` per influence and one matrix product."""
        vertex_handles = [self.handles[h] for h in self.vertex_rows]
        joints = np.concatenate([h.joints for h in vertex_handles if isinstance(h, VertexHandle)])
        rest = np.vstack(
            [np.tile(h.rest_position, (h.joints.size, 1)) for h in vertex_handles if isinstance(h, VertexHandle)]
        )
        #: (vertex handles × influences) blend matrix: handle position = blend @ bone copies
        self._blend = np.zeros((len(vertex_handles), joints.size))
        start = 0
        for row, handle in enumerate(vertex_handles):
            assert isinstance(handle, VertexHandle)
            self._blend[row, start : start + handle.joints.size] = handle.weights
            start += handle.joints.size
        self._influence_joints = joints
        self._influence_bodies = [int(b) for b in self.index.body[joints]]
        self._influence_rest = rest
        self._rest = rest_frames(model, self.index)
        self._copies = np.zeros((joints.size, 3))  # p_j = A_j v + b_j for every influence
        self._copy_rows = list(self._copies)  # row views (contiguous), the points mj_jac takes
        self._point_jacobians = np.zeros((joints.size, 3, model.nv))
        self._point_jacobian_rows = list(self._point_jacobians)
        self._vertex_rows_array = np.array(self.vertex_rows, dtype=np.int64)

    def _bone_copies(self, data: mujoco.MjData) -> None:
        """Each influence's copy of its vertex, p_j = A_j v + b_j, with (A, b) from ``skin_transforms``."""
        linear, offset = skin_transforms(data, self.index, *self._rest)
        joints = self._influence_joints
        np.einsum("mij,mj->mi", linear[joints], self._influence_rest, out=self._copies)
        self._copies += offset[joints]

    def positions(self, data: mujoco.MjData, out: FloatArray) -> None:
        """Write the handles' world positions into ``out`` (k, 3); needs ``mj_kinematics``."""
        if self.only_joints:
            out[...] = data.site_xpos[self._site_array]
            return
        if self.joint_rows:
            out[self._joint_rows_array] = data.site_xpos[self._site_array]
        self._bone_copies(data)
        out[self._vertex_rows_array] = self._blend @ self._copies  # p = Σ_j w_j p_j

    def jacobian_rows(self, out: FloatArray) -> list[FloatArray]:
        """Views of ``out`` (3k, nv), one (3, nv) block per handle, for :meth:`jacobian`."""
        return [out[3 * h : 3 * h + 3] for h in range(self.count)]

    def jacobian(self, data: mujoco.MjData, rows: list[FloatArray], same_pose: bool = False) -> None:
        """Fill the blocks ``rows`` (from :meth:`jacobian_rows`); needs ``mj_kinematics`` and ``mj_comPos``.
        ``same_pose``: :meth:`positions` ran on this very pose, so its bone copies of the vertices are reused."""
        model = self.model
        for h, site in zip(self.joint_rows, self.sites, strict=True):
            mujoco.mj_jacSite(model, data, rows[h], None, site)
        if self.only_joints:
            return
        if not same_pose:
            self._bone_copies(data)
        jac = mujoco.mj_jac
        for block, point, body in zip(self._point_jacobian_rows, self._copy_rows, self._influence_bodies, strict=True):
            jac(model, data, block, None, point, body)  # the point Jacobian of bone j at its copy p_j
        blended = self._blend @ self._point_jacobians.reshape(len(self._influence_bodies), -1)  # Σ_j w_j J_j
        for row, h in enumerate(self.vertex_rows):
            rows[h][...] = blended[row].reshape(3, -1)
