"""The skinner: a rig's rest mesh and weights, cached in the layout a frame needs, deformed by MuJoCo poses.

A frame is: the skinning transforms M_j = M_global(j) · M_restglobal(j)⁻¹ from ``data`` (after
``mj_kinematics``; what :func:`kinrig.core.pose.skin_transforms` computes), one blend giving every vertex an affine map
(:mod:`~kinrig.skinning.lbs` or :mod:`~kinrig.skinning.dqs`), that map applied to the rest vertices, and normals —
either recomputed from the deformed triangles (``normals="mesh"``, as MuJoCo does) or the rest normals moved
by each vertex's map (``normals="transform"``: LBS's blended linear part then renormalised, DQS's blended
rotation — the usual GPU-skinning normals, exact for rigid motion, cheaper).

A frame's per-joint work is a handful of numpy calls on preallocated buffers (on small meshes the fixed
per-call cost decides the frame time: docs/skinning.md): LBS gathers ``xmat``/``xpos`` into [R | t] and takes
one batched product with the fixed rest inverses, written straight into the blend's rows in the working dtype;
DQS takes its dual quaternions from ``xquat``/``xpos`` (:class:`~kinrig.skinning.dqs.JointDualQuaternions`).
:meth:`Skinner.transforms` (the (A, b) pairs, for callers and tests) goes through
:func:`kinrig.core.pose.skin_transforms`.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import DTypeLike, NDArray

from kinrig.core.arrays import RealArray
from kinrig.core.errors import KinrigError
from kinrig.core.naming import RigIndex
from kinrig.core.normals import VertexNormals, vertex_normals
from kinrig.core.pose import reset_to_rest, rest_frames, skin_transforms
from kinrig.core.rig import Rig, SkinWeights
from kinrig.skinning.affine import apply, apply_homogeneous, normalise
from kinrig.skinning.dqs import BLEND_COLUMNS, MAP_ROWS, DualQuaternionBlend, JointDualQuaternions, shifted
from kinrig.skinning.lbs import LinearBlend

METHODS: tuple[str, ...] = ("lbs", "dqs")
NORMALS: tuple[str, ...] = ("mesh", "transform")
#: "transform" is the default (a fraction of the cost of "mesh", and close to it on posed characters:
#: docs/skinning.md); "mesh" follows the deformed surface exactly (what MuJoCo does), e.g. where LBS collapses a
#: twisted joint.
DEFAULT_NORMALS = "transform"


def joint_parents(model: mujoco.MjModel, index: RigIndex) -> NDArray[np.int64]:
    """(n,) parent joint of each rig joint in ``model`` (-1 for a joint whose parent body is no joint)."""
    joint_of_body = {int(body): j for j, body in enumerate(index.body)}
    return np.array([joint_of_body.get(int(model.body_parentid[b]), -1) for b in index.body], dtype=np.int64)


class Skinner:
    """Deforms a rest mesh (world coordinates) with LBS or DQS from MuJoCo data of the rig's model.

    ``dtype`` is the arithmetic precision: float64 (default) reproduces the rest mesh to rounding error;
    float32 is faster and plenty for display (errors ~1e-7 of the model's size). ``normals`` is ``"transform"``
    (default) or ``"mesh"`` (module docstring). A skinner reuses internal buffers: one per thread.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        vertices: RealArray,
        faces: NDArray[np.integer],
        weights: SkinWeights | None,
        *,
        dtype: DTypeLike = np.float64,
        normals: str = DEFAULT_NORMALS,
    ) -> None:
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or vertices.shape[0] == 0:
            raise ValueError(f"vertices must be a non-empty (V, 3) array, got shape {vertices.shape}")
        if not np.isfinite(vertices).all():
            raise ValueError("vertices contain NaN or infinite coordinates")
        if normals not in NORMALS:
            raise ValueError(f"normals must be one of {', '.join(NORMALS)}, not {normals!r}")
        self.index = RigIndex.from_model(model)
        num_vertices, num_joints = vertices.shape[0], self.index.num_joints
        if weights is None:
            raise KinrigError("no skinning weights for the mesh (make some with 'kinrig weights')")
        if not isinstance(weights, SkinWeights):
            raise TypeError(f"weights must be a kinrig.core.rig.SkinWeights, not {type(weights).__name__}")
        if weights.num_vertices != num_vertices:
            raise ValueError(f"weights are for {weights.num_vertices} vertices, the mesh has {num_vertices}")
        if weights.num_joints != num_joints:
            raise ValueError(f"weights are for {weights.num_joints} joints, the model has {num_joints}")
        counts = np.bincount(weights.vertex, minlength=num_vertices)
        if (counts == 0).any():
            raise ValueError(f"vertex {int(np.argmax(counts == 0))} has no skinning weight")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be float32 or float64, not {self.dtype}")
        self.normal_mode = normals
        self.num_vertices = num_vertices
        self.vertices = vertices
        self._normals = VertexNormals(faces, num_vertices, self.dtype)  # validates faces
        self.faces = np.asarray(faces)
        self.rest_rotations, self.rest_positions = rest_frames(model, self.index)
        self._lbs = LinearBlend(weights, self.dtype)
        self._dqs = DualQuaternionBlend(weights, joint_parents(model, self.index), self.dtype, blend=self._lbs)
        rest = mujoco.MjData(model)
        reset_to_rest(model, rest)
        self._joint_dual_quaternions = JointDualQuaternions(
            rest.xquat[self.index.body], self.rest_positions, columns=BLEND_COLUMNS
        )
        # M_j = [R_j | t_j] · [[R̄_jᵀ, −R̄_jᵀ t̄_j], [0, 1]] (the rest frame's inverse, fixed): per frame, two gathers
        # into [R | t] and one batched product written straight into the blend's (12, n) rows, in our dtype
        inverse = np.zeros((num_joints, 4, 4))
        inverse[:, :3, :3] = self.rest_rotations.transpose(0, 2, 1)
        inverse[:, :3, 3:] = -(inverse[:, :3, :3] @ self.rest_positions[:, :, None])
        inverse[:, 3, 3] = 1.0
        self._rest_inverse = inverse
        self._body = np.asarray(self.index.body, dtype=np.intp)
        self._frames = np.empty((num_joints, 3, 4))
        self._joint_rows = np.empty((12, num_joints), dtype=self.dtype)
        self._joint_maps = self._joint_rows.T.reshape(num_joints, 3, 4)  # a view: (n, 3, 4) over those rows
        assert np.shares_memory(self._joint_maps, self._joint_rows)
        rest_points = np.ascontiguousarray(vertices.T, dtype=self.dtype)
        rest_normals = np.ascontiguousarray(vertex_normals(vertices, faces).T, dtype=self.dtype)
        self._rest = rest_points
        self._rest_normals = rest_normals
        self._rest_homogeneous = np.concatenate([rest_points, np.ones((1, num_vertices), dtype=self.dtype)])
        self._rest_shifted = shifted(rest_points, homogeneous=True)  # DQS's layouts (dqs.shifted)
        self._rest_normals_shifted = shifted(rest_normals, homogeneous=False)
        self._maps = np.empty((12, num_vertices), dtype=self.dtype)
        self._points = np.empty((3, num_vertices), dtype=self.dtype)
        self._directions = np.empty((3, num_vertices), dtype=self.dtype)
        self._scratch = np.empty(num_vertices, dtype=self.dtype)

    @classmethod
    def from_rig(cls, model: mujoco.MjModel, rig: Rig, **options: object) -> Skinner:
        """The skinner of ``rig``'s mesh and weights on its model (see :func:`kinrig.core.mjcf.build_model`)."""
        return cls(model, rig.vertices, rig.faces, rig.weights, **options)  # type: ignore[arg-type]

    def transforms(self, data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The joints' skinning transforms (A (n, 3, 3), b (n, 3)) for ``data`` after ``mj_kinematics``."""
        return skin_transforms(data, self.index, self.rest_rotations, self.rest_positions)

    def maps(self, data: mujoco.MjData, method: str = "lbs") -> RealArray:
        """Each vertex's affine map (12, V) (layout of :mod:`kinrig.skinning.affine`); an internal buffer."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
        if method == "lbs":
            return self._lbs.blend_rows(self._lbs_rows(data), self._maps)
        coefficients = self._dqs.coefficients(self._joint_quaternions(data))
        self._maps[MAP_ROWS] = coefficients.reshape(12, -1)
        return self._maps

    def _lbs_rows(self, data: mujoco.MjData) -> RealArray:
        """(12, n) the joints' skinning transforms [A_j | b_j] flattened, one column per joint, in our dtype."""
        frames = self._frames
        np.take(data.xmat.reshape(-1, 3, 3), self._body, axis=0, out=frames[:, :, :3], mode="clip")
        np.take(data.xpos, self._body, axis=0, out=frames[:, :, 3], mode="clip")
        np.matmul(frames, self._rest_inverse, out=self._joint_maps)
        return self._joint_rows

    def _joint_quaternions(self, data: mujoco.MjData) -> RealArray:
        """(n, 12) the joints' skinning transforms as unit dual quaternions, in the blend's layout."""
        return self._joint_dual_quaternions.gather(data.xquat, data.xpos, self._body)

    def buffers(self) -> tuple[RealArray, RealArray]:
        """A new (positions, normals) pair for ``deform(out=...)`` in the fastest layout: (V, 3) views of
        (3, V) rows (Fortran order), which the blend fills without a transposing copy."""
        v = self.num_vertices
        return np.empty((3, v), dtype=self.dtype).T, np.empty((3, v), dtype=self.dtype).T

    def positions(self, data: mujoco.MjData, method: str = "lbs", out: RealArray | None = None) -> RealArray:
        """(V, 3) skinned positions, world frame, without normals (for a display that computes its own, such as
        MuJoCo's skin); ``out`` as in :meth:`deform`."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
        positions = self.buffers()[0] if out is None else out
        self._deform_positions(data, method, positions)
        return positions

    def _deform_positions(self, data: mujoco.MjData, method: str, positions: RealArray) -> RealArray | None:
        """Write the skinned positions into ``positions``; the DQS blend coefficients (None for LBS)."""
        positions_rows = positions.T if positions.T.flags.c_contiguous else self._points
        coefficients = None
        if method == "lbs":
            self._lbs.blend_rows(self._lbs_rows(data), self._maps)
            apply_homogeneous(self._maps, self._rest_homogeneous, positions_rows)
        else:
            coefficients = self._dqs.coefficients(self._joint_quaternions(data))
            self._dqs.apply(coefficients, self._rest_shifted, positions_rows)
        if positions_rows is self._points:
            np.copyto(positions, positions_rows.T)
        return coefficients

    def deform(
        self,
        data: mujoco.MjData,
        method: str = "lbs",
        out: tuple[RealArray, RealArray] | None = None,
    ) -> tuple[RealArray, RealArray]:
        """(positions (V, 3), unit normals (V, 3)) of the skinned mesh, world frame, for ``data``.

        Without ``out`` the two arrays are new, from :meth:`buffers` (Fortran order). ``out=(positions,
        normals)`` writes into those (V, 3) arrays of the skinner's dtype instead; any memory layout works,
        the one of :meth:`buffers` is the fastest (a C-ordered array costs a transposing copy).
        """
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
        v = self.num_vertices
        if out is None:
            positions, normals = self.buffers()
        else:
            positions, normals = out
            for name, array in (("positions", positions), ("normals", normals)):
                if not isinstance(array, np.ndarray) or array.shape != (v, 3) or array.dtype != self.dtype:
                    raise ValueError(
                        f"out {name} must be a ({v}, 3) {self.dtype} array, "
                        f"got {getattr(array, 'dtype', type(array).__name__)} {getattr(array, 'shape', '')}"
                    )
        coefficients = self._deform_positions(data, method, positions)
        if self.normal_mode == "mesh":
            self._normals(positions, out=normals)
            return positions, normals
        rows = normals.T if normals.T.flags.c_contiguous else self._directions
        if method == "lbs":
            apply(self._maps, self._rest_normals, rows, translate=False)
            normalise(rows, self._scratch)  # a blend of rotations is not a rotation: renormalise
        else:
            assert coefficients is not None
            self._dqs.apply(coefficients, self._rest_normals_shifted, rows)
        if rows is self._directions:
            np.copyto(normals, rows.T)
        return positions, normals
