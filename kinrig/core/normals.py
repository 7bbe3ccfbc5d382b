"""Area-weighted vertex normals of a triangle mesh, recomputed per frame without a Python loop over vertices.

For a triangle (p₀, p₁, p₂) the cross product n_f = (p₁ − p₀) × (p₂ − p₀) is normal to it with length twice its
area, so the vertex normal

    n_v = normalise( Σ_{f ∋ v} n_f )

weights each incident face by its area (what MuJoCo does for its skins). A frame is a gather of the face
corners, one cross product per face, a sum over each vertex's faces, and a normalisation.

Layout (the measurements behind it: docs/skinning.md):
- positions are packed four to a row as [x, y, z, x], and a row is gathered as one 16-byte (float32) or
  32-byte item;
- with that padding, a ⊗ roll(b) − roll(a) ⊗ b over the *flat* buffer is one contiguous pass and yields the
  cross product with its components rotated to (z, x, y) (the fourth lane is ignored);
- the sum over incident faces is a gather, not a scatter: vertices are ranked by their number of faces, and
  round s adds every vertex's s-th face to the first c_s rows (c_s = vertices with more than s faces).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike, NDArray

from kinrig.core.arrays import RealArray


def _rows(array: RealArray) -> NDArray[np.void]:
    """View a C-contiguous (m, 4) array as m opaque items (one row each), for fast row gathers."""
    return array.view(np.dtype((np.void, 4 * array.itemsize))).reshape(array.shape[0])


class VertexNormals:
    """Per-frame area-weighted vertex normals of a fixed triangle mesh (``faces`` (F, 3) vertex indices)."""

    def __init__(self, faces: NDArray[np.integer], num_vertices: int, dtype: DTypeLike = np.float64) -> None:
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
            raise ValueError(
                f"faces must be an (F, 3) integer array of vertex indices, got {faces.dtype} {faces.shape}"
            )
        if faces.size and (faces.min() < 0 or faces.max() >= num_vertices):
            raise ValueError(f"faces refer to vertices outside 0..{num_vertices - 1}")
        self.dtype = np.dtype(dtype)
        self.num_vertices = v = int(num_vertices)
        self.num_faces = f = int(faces.shape[0])
        self._corners = faces.T.astype(np.intp).ravel()  # all p₀, then all p₁, then all p₂
        self._packed = np.zeros((v, 4), dtype=self.dtype)
        self._edge1 = np.empty(4 * f, dtype=self.dtype)
        self._edge2 = np.empty(4 * f, dtype=self.dtype)
        self._cross = np.zeros((f, 4), dtype=self.dtype)
        self._cross_flat = self._cross.reshape(-1)
        self._scratch = np.empty(max(4 * f - 1, 0), dtype=self.dtype)
        # faces of each vertex, ranked by vertex degree (descending), one index array per round
        degree = np.bincount(self._corners, minlength=v)
        owner = np.tile(np.arange(f), 3)
        by_vertex = owner[np.argsort(self._corners, kind="stable")]
        starts = np.concatenate([[0], np.cumsum(degree)[:-1]])
        self._rank = np.argsort(-degree, kind="stable")  # ranked position → vertex
        self._unrank = np.empty(v, dtype=np.intp)  # vertex → ranked position
        self._unrank[self._rank] = np.arange(v)
        ranked_degree = degree[self._rank]
        self._rounds = [
            by_vertex[starts[self._rank[: int(np.count_nonzero(ranked_degree > s))]] + s].astype(np.intp)
            for s in range(int(degree.max(initial=0)))
        ]
        self._sums = np.zeros((v, 4), dtype=self.dtype)
        self._length = np.empty(v, dtype=self.dtype)

    def __call__(self, positions: RealArray, out: RealArray | None = None) -> RealArray:
        """Unit vertex normals (V, 3) of the mesh with vertex ``positions`` (V, 3); zero at isolated vertices."""
        v, dtype = self.num_vertices, self.dtype
        if positions.shape != (v, 3):
            raise ValueError(f"positions has shape {positions.shape}, expected ({v}, 3)")
        out = np.empty((v, 3), dtype=dtype) if out is None else out
        packed = self._packed
        packed[:, :3] = positions
        packed[:, 3] = positions[:, 0]
        corners = _rows(packed)[self._corners].view(dtype).reshape(3, -1)  # (3, 4F): p₀, p₁, p₂ rows
        e1, e2, u = self._edge1, self._edge2, self._cross_flat
        np.subtract(corners[1], corners[0], out=e1)
        np.subtract(corners[2], corners[0], out=e2)
        # u_k = e1_k e2_{k+1} − e1_{k+1} e2_k over [x y z x] lanes: (e1 × e2) as (z, x, y), lane 4 junk
        np.multiply(e1[:-1], e2[1:], out=u[:-1])
        np.multiply(e1[1:], e2[:-1], out=self._scratch)
        np.subtract(u[:-1], self._scratch, out=u[:-1])
        sums = self._sums
        sums[...] = 0.0
        flat = sums.reshape(-1)
        face_rows = _rows(self._cross)
        for faces in self._rounds:
            flat[: 4 * faces.size] += face_rows[faces].view(dtype)
        summed = _rows(sums)[self._unrank].view(dtype).reshape(v, 4)
        length = self._length
        np.multiply(summed[:, 0], summed[:, 0], out=length)
        length += summed[:, 1] * summed[:, 1]
        length += summed[:, 2] * summed[:, 2]
        np.sqrt(length, out=length)
        np.maximum(length, np.finfo(dtype).tiny, out=length)
        np.divide(summed[:, 1], length, out=out[:, 0])
        np.divide(summed[:, 2], length, out=out[:, 1])
        np.divide(summed[:, 0], length, out=out[:, 2])
        return out


def vertex_normals(vertices: RealArray, faces: NDArray[np.integer]) -> NDArray[np.float64]:
    """Area-weighted unit vertex normals (V, 3) of one mesh (float64)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    return np.asarray(VertexNormals(faces, vertices.shape[0])(vertices), dtype=np.float64)
