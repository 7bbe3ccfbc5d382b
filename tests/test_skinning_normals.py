"""Area-weighted vertex normals against a plain per-face loop, on the course meshes and awkward small meshes."""

from __future__ import annotations

import numpy as np
import pytest

from kinrig.core.normals import VertexNormals, vertex_normals


def reference_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Σ over incident faces of (p₁ − p₀) × (p₂ − p₀), normalised — one face at a time."""
    sums = np.zeros_like(vertices)
    for a, b, c in faces:
        n = np.cross(vertices[b] - vertices[a], vertices[c] - vertices[a])
        sums[a] += n
        sums[b] += n
        sums[c] += n
    length = np.linalg.norm(sums, axis=1, keepdims=True)
    return np.divide(sums, length, out=np.zeros_like(sums), where=length > 0)


@pytest.mark.parametrize("name", ["armadillo", "hand"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_course_meshes_match_the_face_loop(course_rigs, name, dtype):
    rig = course_rigs[name]
    rng = np.random.default_rng(0)
    moved = rig.vertices + rng.normal(0, 0.002 * rig.size(), rig.vertices.shape)  # not just the rest mesh
    expected = reference_normals(moved, rig.faces)
    normals = VertexNormals(rig.faces, moved.shape[0], dtype)
    got = normals(moved.astype(dtype))
    assert got.dtype == dtype
    tolerance = 1e-12 if dtype == np.float64 else 1e-3
    assert np.abs(got - expected).max() <= tolerance
    again = normals(moved.astype(dtype), out=np.empty_like(got))  # buffers reused: same answer
    np.testing.assert_array_equal(again, got)


def test_area_weighting_boundaries_and_isolated_vertices():
    # a big and a small triangle sharing vertex 0 at right angles, plus an unused vertex 5
    vertices = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 1], [0, 1, 0], [9, 9, 9]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 4, 3]])
    got = vertex_normals(vertices, faces)
    # face normals: (0, 0, 16) and (1, 0, 0): the big face dominates vertex 0 in proportion to its area
    np.testing.assert_allclose(got[0], np.array([1, 0, 16]) / np.sqrt(257), atol=1e-15)
    np.testing.assert_allclose(got[1], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(got[3], [1, 0, 0], atol=1e-15)
    np.testing.assert_array_equal(got[5], [0, 0, 0])  # no faces: zero, not NaN
    np.testing.assert_allclose(got, reference_normals(vertices, faces), atol=1e-15)


def test_random_soup_with_repeated_and_high_valence_vertices():
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(40, 3))
    faces = np.vstack([rng.choice(40, 3, replace=False) for _ in range(300)])  # valence up to ~35
    faces[:20, 0] = 7  # one vertex in many faces
    np.testing.assert_allclose(vertex_normals(vertices, faces), reference_normals(vertices, faces), atol=1e-12)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match=r"faces must be an \(F, 3\) integer array"):
        VertexNormals(np.zeros((4, 4), dtype=int), 10)
    with pytest.raises(ValueError, match="faces must be"):
        VertexNormals(np.zeros((4, 3)), 10)
    with pytest.raises(ValueError, match=r"outside 0\.\.9"):
        VertexNormals(np.array([[0, 1, 10]]), 10)
    with pytest.raises(ValueError, match="positions has shape"):
        VertexNormals(np.array([[0, 1, 2]]), 3)(np.zeros((4, 3)))
