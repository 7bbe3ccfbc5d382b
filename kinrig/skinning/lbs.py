"""Linear blend skinning: each vertex moves by the weighted sum of its joints' skinning transforms.

With M_j = [A_j | b_j] the skinning transform of joint j (rest world frame → current world frame) and
w_vj the weights (rows summing to 1),

    p_v = Σ_j w_vj (A_j p̄_v + b_j) = (Σ_j w_vj M_j) [p̄_v; 1].

So a frame is one matrix product: the per-vertex blended matrices, laid out (12, V) as in
:mod:`kinrig.skinning.affine`, are  maps = Tᵀ Wᵀ  with T (n, 12) the joints' flattened 3×4 matrices and W the
(V, n) weight matrix. Rows of W are renormalised to sum to 1 in the working precision (the rounding a weight
file carries would otherwise scale the rest mesh by as much).

Layout (why: docs/skinning.md): Wᵀ is stored dense (n, V), so the product lands directly in the contiguous
one-row-per-entry layout every later step wants. The product is cut into column blocks of at most
:data:`BLOCK_WORK` multiply-adds, which OpenBLAS runs on the calling thread. Rigs too big for a dense Wᵀ (n·V
above :data:`DENSE_LIMIT`) use a scipy CSR matrix instead.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from numpy.typing import DTypeLike, NDArray

from kinrig.core.rig import SkinWeights

#: Largest n·V kept as a dense Wᵀ (2·10⁷ entries: 80 MB in float32, 160 MB in float64).
DENSE_LIMIT = 20_000_000
#: Multiply-adds per block product; OpenBLAS uses one thread up to 4·65536 (GEMM_MULTITHREAD_THRESHOLD).
BLOCK_WORK = 1 << 18


class LinearBlend:
    """The weight matrix of ``weights`` in the layout a frame's blend needs, and the blend itself."""

    def __init__(self, weights: SkinWeights, dtype: DTypeLike = np.float64, max_rows: int = 12) -> None:
        self.dtype = np.dtype(dtype)
        self.num_vertices = v = weights.num_vertices
        self.num_joints = n = weights.num_joints
        sums = np.bincount(weights.vertex, weights=weights.weight, minlength=v)
        normalised = weights.weight / sums[weights.vertex]
        self._sparse: sparse.csr_matrix | None = None
        self._dense: NDArray[np.floating] | None = None
        self._blocks: dict[int, list[tuple[int, int, NDArray[np.floating]]]] = {}
        if n * v <= DENSE_LIMIT:
            self._dense = np.zeros((n, v), dtype=self.dtype)
            self._dense[weights.joint, weights.vertex] = normalised
            self._block_list(max_rows)
        else:
            self._sparse = sparse.csr_matrix((normalised.astype(self.dtype), (weights.vertex, weights.joint)), (v, n))
        self.normalised = normalised  #: the weights of ``weights``' entries, rows summing to 1
        self._joint_maps = np.zeros((n, 3, 4), dtype=self.dtype)

    def _block_list(self, rows: int) -> list[tuple[int, int, NDArray[np.floating]]]:
        """Column blocks of the dense Wᵀ small enough that a product with ``rows`` rows stays single-threaded."""
        blocks = self._blocks.get(rows)
        if blocks is None:
            assert self._dense is not None
            width = max(BLOCK_WORK // (rows * self.num_joints), 1)
            dense, v = self._dense, self.num_vertices
            blocks = [(a, min(a + width, v), np.ascontiguousarray(dense[:, a : a + width])) for a in range(0, v, width)]
            self._blocks[rows] = blocks
        return blocks

    def blend(self, joint_rows: NDArray[np.floating], out: NDArray[np.floating]) -> NDArray[np.floating]:
        """out (R, V): column v = Σ_j w_vj X_j for per-joint rows ``joint_rows`` (n, R)."""
        return self.blend_rows(np.ascontiguousarray(joint_rows.T, dtype=self.dtype), out)

    def blend_rows(self, rows: NDArray[np.floating], out: NDArray[np.floating]) -> NDArray[np.floating]:
        """out (R, V) = ``rows`` (R, n) · Wᵀ: :meth:`blend` for rows already laid out (R, n), C order, our dtype."""
        if self._sparse is not None:
            np.copyto(out, (self._sparse @ rows.T).T)
            return out
        for start, stop, block in self._block_list(rows.shape[0]):
            np.matmul(rows, block, out=out[:, start:stop])
        return out

    def maps(
        self, linear: NDArray[np.floating], offset: NDArray[np.floating], out: NDArray[np.floating]
    ) -> NDArray[np.floating]:
        """out (12, V): blended maps of skinning transforms p ↦ A_j p + b_j (``linear`` (n,3,3), ``offset`` (n,3))."""
        self._joint_maps[:, :, :3] = linear
        self._joint_maps[:, :, 3] = offset
        return self.blend(self._joint_maps.reshape(self.num_joints, 12), out)
