"""The cotangent Laplacian and lumped mass of a triangle mesh (scipy.sparse), robust to bad triangles.

For a triangle with corner angles α_k opposite edge (i, j), linear finite elements give the stiffness

    L_ij = −½ Σ_{triangles on (i,j)} cot α_k,        L_ii = −Σ_{j≠i} L_ij,

so that −Δf ≈ M⁻¹ L f with the lumped (barycentric) mass M_ii = ⅓ Σ_{triangles at i} area. L is symmetric
positive semi-definite for any mesh, manifold or not (it is a sum of per-triangle PSD matrices: the three
cotangents of a real triangle satisfy cot a·cot b + cot b·cot c + cot c·cot a = 1).

Bad input is handled per triangle: a triangle whose area is (numerically) zero or which has an angle so small
that |cot| exceeds :data:`MAX_COTANGENT` adds no stiffness (clamping single cotangents instead could break
the identity above and make L indefinite), while its area still counts in the mass. Vertices no triangle
touches get mass 0 and an empty row; callers add their own diagonal term for them.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from kinrig.core.rig import FloatArray, IntArray

#: Triangles with a cotangent beyond this (an angle below ~0.06°) are treated as degenerate.
MAX_COTANGENT = 1.0e3


def triangle_cotangents(vertices: FloatArray, faces: IntArray) -> tuple[FloatArray, FloatArray]:
    """(cot (F, 3), area (F,)): cot[:, k] is the cotangent of the angle at corner k (opposite edge k+1, k+2).

    cot at corner k = (u·v) / |u × v| with u, v the edges leaving it; degenerate triangles get cot 0.
    """
    corners = vertices[faces]  # (F, 3 corners, 3 xyz)
    cot = np.zeros(faces.shape, dtype=np.float64)
    double_area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    for k in range(3):
        u = corners[:, (k + 1) % 3] - corners[:, k]
        v = corners[:, (k + 2) % 3] - corners[:, k]
        dot = np.einsum("fi,fi->f", u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            cot[:, k] = dot / double_area
    # a triangle is degenerate if its area vanishes next to its edge lengths, or it has a needle angle
    longest = np.max(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2), axis=1)
    tiny = double_area <= 1e-12 * np.maximum(longest**2, np.finfo(float).tiny)
    bad = tiny | ~np.all(np.isfinite(cot), axis=1) | np.any(np.abs(cot) > MAX_COTANGENT, axis=1)
    cot[bad] = 0.0
    area = np.where(tiny, 0.0, 0.5 * double_area)
    return cot, area


def cotangent_laplacian(vertices: FloatArray, faces: IntArray) -> tuple[sp.csr_matrix, FloatArray]:
    """(L (V, V) symmetric PSD stiffness, mass (V,) lumped areas) of the mesh; see the module docstring."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    count = vertices.shape[0]
    cot, area = triangle_cotangents(vertices, faces)
    # the angle at corner k weighs the opposite edge (k+1, k+2)
    i = np.concatenate([faces[:, (k + 1) % 3] for k in range(3)])
    j = np.concatenate([faces[:, (k + 2) % 3] for k in range(3)])
    w = 0.5 * np.concatenate([cot[:, k] for k in range(3)])
    off = sp.coo_matrix((-w, (i, j)), shape=(count, count))
    off = (off + off.T).tocsr()  # repeated (i, j) pairs (shared edges, duplicate faces) are summed
    diagonal = -np.asarray(off.sum(axis=1)).ravel()
    laplacian = (off + sp.diags(diagonal)).tocsr()
    mass = np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=count).astype(np.float64)
    return laplacian, mass
