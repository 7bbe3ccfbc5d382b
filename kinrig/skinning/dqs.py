"""Dual quaternion skinning (Kavan, Collins, Žára, O'Sullivan 2007, "Skinning with dual quaternions").

A rigid map p ↦ A p + b is the unit dual quaternion q̂ = q_r + ε q_d with q_r the rotation quaternion of A
and q_d = ½ (0, b) ⊗ q_r. Each vertex blends its joints' dual quaternions with its weights,

    b̂_v = Σ_j w_vj s_vj q̂_j,    s_vj = −1 if q_r,j · q_r,d(v) < 0 else +1,

where d(v) is the vertex's dominant joint (antipodality: q and −q are the same rotation, and blending
quaternions from opposite hemispheres would pass through zero). Dividing by ‖b_r‖ gives a unit dual
quaternion, i.e. a rigid map: rotation R(b̂_r) and translation t = 2 (w d⃗ − d_w r⃗ + r⃗ × d⃗) for
b̂_r = (w, r⃗), b̂_d = (d_w, d⃗). With the unnormalised blend (r, d) and s = 2 / ‖r‖²:

    R = I + s [[−(y²+z²), xy − wz, xz + wy], [xy + wz, −(x²+z²), yz − wx], [xz − wy, yz + wx, −(x²+y²)]],
    t = s (r_w d⃗ − d_w r⃗ + r⃗ × d⃗).

A frame: the joints' dual
quaternions straight from MuJoCo's ``xquat``/``xpos`` in one batched product (:class:`JointDualQuaternions`, no
matrix → quaternion conversion); the signs (below); one blend product (as in :mod:`kinrig.skinning.lbs`); then
the formulas above on (3, V) blocks of contiguous rows, written as coefficients C (4, 3, V) with
(L v)_i = C_0i v_i + C_1i v_i+1 + C_2i v_i+2 + C_3i (indices mod 3), so applying a vertex's map to a point or a
normal is one contraction with the rest data stacked as [v_i, v_i+1, v_i+2, 1] (:func:`shifted`, built once).
The blend carries the x, y (and d_x, d_y) rows twice, rows (w x y z x y | d_w d_x d_y d_z d_x d_y): blending
is linear, so the copies cost two rows of the product, and every cyclic shift (x y z), (y z x), (z x y) the
products need is then a plain slice.

The signs s_vj: per frame, joints get signs σ_j that make every joint agree with its parent (σ_j = σ_parent
flipped when q_r,j · q_r,parent < 0, a parity along the path to the root). Where σ_j σ_d(v) equals Kavan's
s_vj for every (joint, dominant joint) pair that occurs in the weights — the usual case — blending the
σ-signed quaternions gives b̂_v up to an overall sign per vertex, which is the same rigid map. The vertices
of a dominant joint d with a mismatched pair are blended again with Kavan's signs relative to d (a sparse
product over just those vertices), so every frame gives exactly Kavan's result. Most frames need none of this:
when every co-occurring pair already has q_r,j · q_r,d ≥ 0, σ = 1 (one Gram matrix, one comparison).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from numpy.typing import DTypeLike, NDArray

from kinrig.core.arrays import RealArray
from kinrig.core.rig import SkinWeights
from kinrig.core.rotations import matrix_to_quat, quat_conjugate, quat_left_matrix, quat_right_matrix
from kinrig.skinning.lbs import LinearBlend


def dual_quaternions(linear: RealArray, offset: RealArray) -> RealArray:
    """(n, 8) unit dual quaternions [q_r | q_d] of rigid maps p ↦ A p + b:  q_d = ½ (0, b) ⊗ q_r."""
    n = linear.shape[0]
    q = np.empty((n, 8))
    q[:, :4] = real = matrix_to_quat(linear)
    pure = np.zeros((n, 4))
    pure[:, 1:] = 0.5 * offset
    np.einsum("nij,nj->ni", quat_left_matrix(pure), real, out=q[:, 4:])  # L(½ (0, b)) q_r
    return q


# Blend rows (w x y z x y | d_w d_x d_y d_z d_x d_y): x y (d_x d_y) twice, so every cyclic shift of (x y z)
# is a slice; w and d_w once each, broadcast over (3, V) blocks (docs/skinning.md).
_BLEND_COLUMNS = np.array([0, 1, 2, 3, 1, 2, 4, 5, 6, 7, 5, 6])
#: the blend layout of a joint dual quaternion (n, 8) [w x y z | d_w d_x d_y d_z]: its columns ``BLEND_COLUMNS``
BLEND_COLUMNS = _BLEND_COLUMNS
_NONE = np.zeros(0, dtype=np.int64)
#: row of the (12, V) affine layout for coefficient (k, i): k = 0 → L_ii, 1 → L_i,i+1, 2 → L_i,i+2, 3 → t_i
MAP_ROWS = np.array([4 * i + (i + k) % 3 if k < 3 else 4 * i + 3 for k in range(4) for i in range(3)])


class JointDualQuaternions:
    """Per frame, the joints' skinning transforms as unit dual quaternions (n, 8), straight from MuJoCo's body
    quaternions and positions (``xquat``, ``xpos``): no matrix → quaternion conversion.

    With the joint's frame now (q, t) and at rest (q̄, t̄), the skinning transform is (q, t) ∘ (q̄, t̄)⁻¹:

        q_r = q ⊗ q̄*,    q_d = ½ (t ⊗ q_r − q_r ⊗ t̄)    (t, t̄ as pure quaternions).

    Both are linear in the entries of the outer product (1, t) ⊗ q, with coefficients fixed per joint: a frame
    is that outer product and one batched (8 × 16) · (16,) product. ``columns`` selects (and may repeat) entries
    of [q_r | q_d] for the result, e.g. :data:`BLEND_COLUMNS`: rows of the fixed matrix, so they cost nothing.
    """

    def __init__(
        self, rest_quaternions: RealArray, rest_positions: RealArray, columns: NDArray[np.integer] | None = None
    ) -> None:
        n = rest_quaternions.shape[0]
        rotate = quat_right_matrix(quat_conjugate(rest_quaternions))  # q ↦ q_r
        pure = np.zeros((n, 4))
        pure[:, 1:] = rest_positions
        fixed = np.zeros((n, 8, 4, 4))  # [row of (q_r | q_d), entry a of (1, t), entry b of q]
        fixed[:, :4, 0] = rotate
        fixed[:, 4:, 0] = -0.5 * (quat_right_matrix(pure) @ rotate)
        for a in range(1, 4):
            fixed[:, 4:, a] = 0.5 * (quat_left_matrix(np.eye(4)[[a] * n]) @ rotate)
        columns = np.arange(8) if columns is None else np.asarray(columns)
        self._fixed = np.ascontiguousarray(fixed.reshape(n, 8, 16)[:, columns])
        self._homogeneous = np.ones((n, 4))  # (1, t)
        self._outer = np.empty((n, 4, 4))
        self._quaternions = np.empty((n, 4))
        self._result = np.empty((n, columns.size, 1))

    def __call__(self, quaternions: RealArray, positions: RealArray) -> RealArray:
        """(n, 8) [q_r | q_d] (or its ``columns``) for the joints' ``quaternions`` (n, 4) and ``positions`` (n, 3)."""
        self._homogeneous[:, 1:] = positions
        return self._product(quaternions)

    def gather(self, xquat: RealArray, xpos: RealArray, bodies: NDArray[np.intp]) -> RealArray:
        """:meth:`__call__` for the rows ``bodies`` of MuJoCo's ``data.xquat`` and ``data.xpos``."""
        np.take(xquat, bodies, axis=0, out=self._quaternions, mode="clip")
        np.take(xpos, bodies, axis=0, out=self._homogeneous[:, 1:], mode="clip")
        return self._product(self._quaternions)

    def _product(self, quaternions: RealArray) -> RealArray:
        np.multiply(self._homogeneous[:, :, None], quaternions[:, None, :], out=self._outer)
        np.matmul(self._fixed, self._outer.reshape(-1, 16, 1), out=self._result)
        return self._result.reshape(self._result.shape[:2])


def shifted(vectors: RealArray, homogeneous: bool) -> RealArray:
    """The (3, V) ``vectors`` v as the (K, 3, V) stack [v_i, v_i+1, v_i+2 (, 1)] (indices mod 3) that
    :meth:`DualQuaternionBlend.apply` multiplies with the coefficients; K = 4 with ``homogeneous``."""
    rows = [vectors, np.roll(vectors, -1, axis=0), np.roll(vectors, -2, axis=0)]
    if homogeneous:
        rows.append(np.ones_like(vectors))
    return np.ascontiguousarray(np.stack(rows))


class DualQuaternionBlend:
    """Dual quaternion skinning of a rig's weights: per frame, the rigid map of every vertex."""

    def __init__(
        self,
        weights: SkinWeights,
        parents: NDArray[np.int64],
        dtype: DTypeLike = np.float64,
        blend: LinearBlend | None = None,
    ) -> None:
        """``blend``: an existing :class:`LinearBlend` of the same weights and dtype to share."""
        self.dtype = np.dtype(dtype)
        self.num_vertices = v = weights.num_vertices
        self.num_joints = n = weights.num_joints
        parents = np.asarray(parents, dtype=np.int64)
        if parents.shape != (n,):
            raise ValueError(f"parents has shape {parents.shape}, expected ({n},) for {n} joints")
        self._blend = LinearBlend(weights, self.dtype, max_rows=_BLEND_COLUMNS.size) if blend is None else blend
        if self._blend.dtype != self.dtype or self._blend.num_vertices != v:
            raise ValueError("blend must be a LinearBlend of the same weights and dtype")
        self.dominant = weights.dominant_joint()
        # path[j, k] = 1 when k is j or one of its ancestors (not the root: it has no parent to agree with)
        self._path = np.zeros((n, n), dtype=np.int64)
        for j in range(n):
            k = j
            while k >= 0 and parents[k] >= 0:
                self._path[j, k] = 1
                k = int(parents[k])
        pairs = np.unique(np.stack([weights.joint, self.dominant[weights.vertex]]), axis=1)
        self._pair_joint, self._pair_dominant = pairs[0], pairs[1]
        # per dominant joint: its vertices and their rows of W, for frames where σ is wrong for them
        matrix = sparse.csr_matrix(
            (self._blend.normalised.astype(self.dtype), (weights.vertex, weights.joint)), shape=(v, n)
        )
        self._groups = {}
        for d in np.unique(self.dominant).tolist():
            vertices = np.flatnonzero(self.dominant == d)
            self._groups[d] = (vertices, matrix[vertices])
        # Signs as parities: with f_k = [q_k · q_parent(k) < 0] and g_p = [q_j · q_d < 0] for pair p = (j, d),
        # σ_j = (−1)^(Σ_k path[j, k] f_k), and σ gets pair p right when (path_j + path_d) · f + g_p is even.
        # Both are one product of a fixed 0/1/2 matrix with the (n + pairs) indicators: exact small integers.
        parent_flat = np.arange(n) * n + np.where(parents >= 0, parents, np.arange(n))
        self._pair_flat = pair_flat = self._pair_joint * n + self._pair_dominant
        self._sign_entries = np.concatenate([parent_flat, pair_flat])
        count = pair_flat.size
        parity = np.zeros((n + count, n + count), dtype=np.float64)
        parity[:n, :n] = self._path
        parity[n:, :n] = self._path[self._pair_joint] + self._path[self._pair_dominant]
        parity[n:, n:] = np.eye(count)
        self._parity_matrix = parity
        self._indicators = np.empty(n + count)
        self._parities = np.empty(n + count)
        self._sigma = np.empty(n)
        self._ones = np.ones(n)
        self._rows = np.empty((_BLEND_COLUMNS.size, n), dtype=self.dtype)
        self._blended = np.empty((_BLEND_COLUMNS.size, v), dtype=self.dtype)
        self._scaled = np.empty((6, v), dtype=self.dtype)
        self._row = np.empty((2, v), dtype=self.dtype)
        self._coefficients = np.empty((4, 3, v), dtype=self.dtype)
        self._work = np.empty((2, 3, v), dtype=self.dtype)
        # fixed views of those buffers for coefficients(): blend rows (w x y z x y | d_w d_x d_y d_z d_x d_y)
        b, sb, c = self._blended, self._scaled, self._coefficients
        self._views = (
            *(b[0:4], b[0:6], b[0], b[1:4], b[2:5], b[3:6]),  # (w x y z), (w x y z x y), w, r⃗, r⃗₁, r⃗₂
            *(sb[0], sb[1:4], sb[2:5], sb[3:6]),  # s w, s r⃗, s r⃗₁, s r⃗₂
            *(b[6], b[7:10], b[8:11], b[9:12]),  # d_w, d⃗, d⃗₁, d⃗₂
            *(self._row[0], c[0], c[1], c[2], c[3], self._work[0], self._work[1]),
        )
        self._scale = np.empty(v, dtype=self.dtype)
        #: frames in which some vertices were re-blended with exact signs (σ disagreed with Kavan's for them)
        self.exact_sign_frames = 0

    def joint_signs(self, real: RealArray) -> tuple[RealArray, NDArray[np.int64]]:
        """(σ (n,), dominant joints whose vertices σ gets wrong): σ from parent agreement, checked against
        Kavan's sign for every (joint, dominant joint) pair that occurs in the weights."""
        n = self.num_joints
        gram = (real @ real.T).ravel()  # q_j · q_k for every pair (j, k), flattened
        if gram[self._pair_flat].min() >= 0.0:  # the usual frame: co-influencing joints already agree, σ = 1
            return self._ones, _NONE
        np.less(gram[self._sign_entries], 0.0, out=self._indicators)  # (the root is its own parent: never)
        parities = np.matmul(self._parity_matrix, self._indicators, out=self._parities)
        np.fmod(parities, 2.0, out=parities)
        sigma = np.multiply(parities[:n], -2.0, out=self._sigma)
        sigma += 1.0
        wrong = parities[n:]
        if not wrong.any():
            return sigma, _NONE
        return sigma, np.unique(self._pair_dominant[wrong != 0])

    def blend_quaternions(self, joint_rows: RealArray) -> RealArray:
        """(12, V): each vertex's blended dual quaternion b̂_v (unnormalised, Kavan's signs applied), as rows
        (w x y z x y | d_w d_x d_y d_z d_x d_y), from the joints' dual quaternions in that layout
        (``joint_rows`` (n, 12): columns :data:`BLEND_COLUMNS` of the (n, 8) [q_r | q_d])."""
        real = joint_rows[:, 0:4]  # (w x y z)
        sigma, wrong = self.joint_signs(real)
        np.multiply(joint_rows.T, sigma, out=self._rows)
        out = self._blend.blend_rows(self._rows, self._blended)
        if wrong.size:
            self.exact_sign_frames += 1
            # redo the vertices of each such dominant joint d with Kavan's signs relative to d itself
            for d in wrong.tolist():
                vertices, weights = self._groups[d]
                signs = np.where(real @ real[d] < 0, -1.0, 1.0)
                out[:, vertices] = (weights @ (joint_rows * signs[:, None]).astype(self.dtype)).T
        return out

    def coefficients(self, joint_rows: RealArray) -> RealArray:
        """(4, 3, V) per-vertex rigid maps blended from the joints' unit dual quaternions ``joint_rows`` (n, 12)
        (the layout of :meth:`blend_quaternions`), as coefficients C with  (L v)_i = C_0i v_i + C_1i v_i+1 +
        C_2i v_i+2  and  t_i = C_3i  (indices mod 3).

        With the blend (w, r⃗ | d_w, d⃗) and s = 2 / (w² + r⃗·r⃗) (module docstring):
        C_0 = s w² + s r_i² − 1,  C_1 = s (r_i r_i+1 − w r_i+2),  C_2 = s (r_i+2 r_i + w r_i+1),
        C_3 = s (w d⃗ − d_w r⃗ + r⃗ × d⃗).  An internal buffer.
        """
        self.blend_quaternions(joint_rows)  # into self._blended, which the views below read
        s, c = self._scale, self._coefficients
        real, head, w, r, r1, r2, sw, sr, sr1, sr2, dw, d, d1, d2, row, c0, c1, c2, c3, u, u_ = self._views
        mul, add, sub = np.multiply, np.add, np.subtract  # (positional out=: these run ~20 times a frame)
        np.einsum("iv,iv->v", real, real, out=s)
        np.divide(2.0, s, s)
        mul(head, s, self._scaled)  # s·(w x y z x y)
        mul(sw, w, row)
        sub(row, 1.0, row)
        mul(sr, r, c0)
        add(c0, row, c0)  # s r_i² + s w² − 1
        mul(sr, r1, u)
        mul(r2, sw, u_)
        sub(u, u_, c1)  # s (r_i r_i+1 − w r_i+2)
        mul(sr2, r, u)
        mul(r1, sw, u_)
        add(u, u_, c2)  # s (r_i+2 r_i + w r_i+1)
        mul(d, sw, c3)
        mul(sr, dw, u)
        sub(c3, u, c3)
        mul(sr1, d2, u)
        add(c3, u, c3)
        mul(sr2, d1, u)
        sub(c3, u, c3)  # s (w d⃗ − d_w r⃗ + r⃗ × d⃗)
        return c

    @staticmethod
    def apply(coefficients: RealArray, vectors: RealArray, out: RealArray) -> RealArray:
        """out (3, V) = L v + t for ``vectors`` from :func:`shifted` (homogeneous: (4, 3, V)), or L v for
        directions (3, 3, V): one contraction over the stack."""
        k = vectors.shape[0]
        return np.einsum("kiv,kiv->iv", coefficients[:k], vectors, out=out)

    def maps(self, linear: RealArray, offset: RealArray, out: RealArray) -> RealArray:
        """out (12, V): the per-vertex rigid maps blended from skinning transforms p ↦ A_j p + b_j."""
        c = self.coefficients(dual_quaternions(linear, offset)[:, _BLEND_COLUMNS])
        out[MAP_ROWS] = c.reshape(12, -1)
        return out
