"""Bone-heat skinning weights (Baran & Popović 2007, "Automatic rigging and animation of 3D characters").

Treat the character as a heat-conducting body in which each bone, held at temperature 1 for its joint j and 0
for the others, heats the nearest surface. The equilibrium temperature on the surface is joint j's weight:

    (−Δ + H) w_j = H p_j,

Δ the cotangent Laplace–Beltrami operator and H diagonal with H_ii = k c / d_i², where d_i is the distance
from vertex i to its nearest bone, k the number of bones at that distance and c = :data:`DEFAULT_HEAT`;
p_j^i = 1/k for each of those nearest bones that joint j drives, else 0 (:mod:`kinrig.skinning.weights.bones` says
which joint drives which bone). With −Δ = M⁻¹L (:mod:`kinrig.skinning.weights.laplacian`) we solve the symmetric
positive definite system

    (L + M H) w_j = M H p_j

for every joint that drives a bone: one sparse LU factorisation, one back-substitution per joint. Because
Σ_j p_j = 1 and L·1 = 0, the exact weights of a vertex sum to 1 (to rounding); we clip negatives (negative
cotangents of obtuse triangles allow them), keep the ``max_influences`` largest, drop weights below
:data:`DROP_BELOW` and renormalise.

Visibility (Baran's rule, as in the authors' code): a vertex attaches only to those nearest bones it can see,
i.e. the segment from the vertex to the bone stays inside the mesh (:mod:`kinrig.skinning.weights.visibility`). Where
the body lies against another limb the limb's bone is often the nearer one, seen through two layers of skin:
vertices that see none of their nearest bones get no H, and the heat equation fills them in from their
neighbours (without the test the body there follows the limb: docs/skinning.md). Two guards keep the system
non-singular on meshes that are not closed or are in several components:
a connected component in which no vertex sees a bone keeps its nearest bones, and a vertex that no triangle
touches gets a tiny mass, which makes its row w = p (the nearest bone's joint). ``visibility=False`` skips
the test (every vertex attaches to its nearest bones).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from kinrig.core.rig import FloatArray, IntArray, Rig, SkinWeights
from kinrig.io.progress import progress as progress_bar
from kinrig.skinning.weights.bones import Bones
from kinrig.skinning.weights.laplacian import cotangent_laplacian
from kinrig.skinning.weights.visibility import mesh_raycaster

#: Bones within this relative margin of the nearest distance count as equally near (ties share p and H).
TIE_TOLERANCE = 1e-6
#: Weights below this (after keeping the largest ones) are dropped before the final normalisation.
DROP_BELOW = 1e-4
#: Baran's c in our normalisation (mass = barycentric area). The authors' code (Pinocchio) divides by the whole
#: one-ring area, three times our mass, with c = 1: that is c = 3 here.
DEFAULT_HEAT = 3.0
#: Distances are floored at this fraction of the character's size (a vertex on a bone would make H infinite).
MIN_DISTANCE = 1e-4


def nearest_bones(
    rig: Rig, bones: Bones, laplacian: sp.csr_matrix, visibility: bool = True, progress: bool = False
) -> tuple[FloatArray, np.ndarray, IntArray]:
    """(d (V,), attach (V, B) bool, fallback (V,)): each vertex's distance to its nearest bone, the nearest bones
    it attaches to (ties within :data:`TIE_TOLERANCE`, minus those it cannot see) and the nearest bone's joint.

    With ``visibility``, a vertex whose nearest bones are all hidden attaches to none (Baran's rule: the heat
    equation then fills it in from its neighbours), unless its whole component would be left with no attached
    vertex (a loose vertex, an island the visibility test rejects, a vertex whose only triangles are
    degenerate): such a component keeps its nearest bones, so the system stays non-singular. Components are
    those of ``laplacian``'s couplings (its non-zero off-diagonal entries), not of the faces: a degenerate
    triangle joins its corners in the mesh but couples nothing in the heat equation.
    """
    vertices = rig.vertices
    distances = bones.distances(vertices)  # (V, B)
    nearest = distances.min(axis=1)
    attach = distances <= nearest[:, None] * (1.0 + TIE_TOLERANCE)
    fallback = bones.owner[np.argmin(distances, axis=1)]
    raycaster = mesh_raycaster(vertices, rig.faces) if visibility else None
    if raycaster is not None:
        vertex, bone = np.nonzero(attach)
        ends = bones.closest_points(vertices[vertex], bone)
        chunks = np.array_split(np.arange(vertex.size), max(1, vertex.size // 4096))
        blocked = np.concatenate(
            [raycaster(vertices[vertex[c]], ends[c]) for c in progress_bar(chunks, len(chunks), "visibility", progress)]
        )
        seen = attach.copy()
        seen[vertex[blocked], bone[blocked]] = False
        coupled = (laplacian != 0).astype(np.int8)
        _, component = connected_components(coupled, directed=False)
        held = np.bincount(component, weights=seen.any(axis=1), minlength=component.max() + 1) > 0
        attach = np.where(held[component][:, None], seen, attach)
    return nearest, attach, fallback


def heat_constraints(
    rig: Rig, bones: Bones, nearest: FloatArray, attach: np.ndarray, heat: float = DEFAULT_HEAT
) -> tuple[FloatArray, sp.csr_matrix]:
    """(H (V,), p (V, n) sparse): H_ii = k c / d_i² and p_j^i = 1/k for the k bones vertex i attaches to."""
    ties = attach.sum(axis=1)
    floor = MIN_DISTANCE * max(rig.size(), np.finfo(float).tiny)
    h = heat * ties / np.maximum(nearest, floor) ** 2
    vertex, bone = np.nonzero(attach)
    p = sp.coo_matrix(
        (1.0 / ties[vertex], (vertex, bones.owner[bone])), shape=(rig.vertices.shape[0], rig.num_joints)
    ).tocsr()  # two tied bones of one joint sum to that joint's share
    return h, p


def sparsify(dense: FloatArray, max_influences: int, fallback: IntArray) -> SkinWeights:
    """Clip to ≥ 0, keep each row's ``max_influences`` largest entries, drop tiny ones, rows to sum 1.

    The kept entries are lowered by the first dropped one, w_i ← w_i − w_(k+1): where two joints swap rank k
    and k+1 across the surface both are near w_(k+1) there, so the cut is continuous instead of a seam.
    A row left with nothing (only possible if the solve failed there) takes joint ``fallback[i]`` with weight 1.
    """
    count, joints = dense.shape
    weights = np.where(np.isfinite(dense), np.clip(dense, 0.0, None), 0.0)
    if max_influences < joints:
        order = np.argpartition(weights, joints - max_influences - 1, axis=1)
        first_dropped = np.take_along_axis(weights, order[:, joints - max_influences - 1 : joints - max_influences], 1)
        np.put_along_axis(weights, order[:, : joints - max_influences], 0.0, axis=1)
        lowered = np.clip(weights - first_dropped, 0.0, None)
        # keep the plain top-k where lowering would empty a row (all k tied with the next)
        weights = np.where(lowered.sum(axis=1, keepdims=True) > 0, lowered, weights)
    sums = weights.sum(axis=1, keepdims=True)
    weights = np.divide(weights, sums, out=np.zeros_like(weights), where=sums > 0)
    weights[weights < DROP_BELOW] = 0.0
    empty = weights.sum(axis=1) == 0.0
    weights[empty, fallback[empty]] = 1.0
    weights /= weights.sum(axis=1, keepdims=True)
    vertex, joint = np.nonzero(weights)
    return SkinWeights.from_triples(vertex, joint, weights[vertex, joint], count, joints)


def heat_system(
    rig: Rig,
    bones: Bones,
    laplacian: sp.csr_matrix,
    mass: FloatArray,
    nearest: FloatArray,
    attach: np.ndarray,
    heat: float = DEFAULT_HEAT,
) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """(A, B): the SPD matrix A = L + M H and the right-hand sides B = M H P (V, n), one column per joint."""
    positive = mass[mass > 0]
    mass = np.maximum(mass, 1e-9 * (positive.mean() if positive.size else 1.0))  # untouched vertices: w = p
    h, p = heat_constraints(rig, bones, nearest, attach, heat)
    screen = mass * h
    return (laplacian + sp.diags(screen)).tocsc(), p.multiply(screen[:, None]).tocsc()


def factorise(system: sp.csc_matrix) -> spla.SuperLU:
    """Sparse LU of the SPD heat matrix.

    A symmetric fill-reducing ordering with diagonal pivots (the matrix is SPD, so they are safe); splu's
    default partial pivoting would exchange rows and destroy the ordering's sparsity (docs/skinning.md).
    """
    return spla.splu(system, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})


def bone_heat_weights(
    rig: Rig, max_influences: int = 4, progress: bool = False, *, heat: float = DEFAULT_HEAT, visibility: bool = True
) -> SkinWeights:
    """Automatic skinning weights of ``rig``'s mesh by bone heat diffusion (see the module docstring).

    ``max_influences`` (≥ 1) caps the joints per vertex; ``progress`` draws bars on stderr over the visibility
    rays and the per-joint solves; ``heat`` is the constant c of H (see :data:`DEFAULT_HEAT`); ``visibility``
    turns Baran's visibility test on (:func:`nearest_bones`). Every vertex gets at least one influence and its
    weights sum to 1.
    """
    if not isinstance(max_influences, (int, np.integer)) or isinstance(max_influences, bool) or max_influences < 1:
        raise ValueError(f"max_influences must be an integer ≥ 1, got {max_influences!r}")
    if not np.isfinite(heat) or heat <= 0:
        raise ValueError(f"heat must be a positive number, got {heat!r}")
    count = rig.vertices.shape[0]
    if count == 0:
        raise ValueError("the rig's mesh has no vertices")
    bones = Bones.of_rig(rig)
    laplacian, mass = cotangent_laplacian(rig.vertices, rig.faces)
    nearest, attach, fallback = nearest_bones(rig, bones, laplacian, visibility, progress)
    system, rhs = heat_system(rig, bones, laplacian, mass, nearest, attach, heat)
    lu = factorise(system)
    drivers = np.unique(bones.owner)  # leaf joints drive no bone: their weights stay 0
    dense = np.zeros((count, rig.num_joints))
    for joint in progress_bar(drivers.tolist(), drivers.size, "bone heat", enabled=progress):
        dense[:, joint] = lu.solve(rhs[:, joint].toarray().ravel())
    return sparsify(dense, int(max_influences), fallback)
