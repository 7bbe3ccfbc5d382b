"""Dual quaternion pieces: batched matrix → quaternion conversion, dual parts, and one-joint blends."""

from __future__ import annotations

import numpy as np
import pytest

from kinrig.core.rig import SkinWeights
from kinrig.core.rotations import euler_matrix, matrix_to_quat, quat_to_matrix
from kinrig.core.rotations import matrix_to_quat as rotation_quaternions
from kinrig.skinning.dqs import BLEND_COLUMNS, DualQuaternionBlend, JointDualQuaternions, dual_quaternions


def random_rotations(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rotations = [euler_matrix(a, "xyz") for a in rng.uniform(-np.pi, np.pi, (count, 3))]
    # the awkward ones: identity, half turns about each axis and a diagonal, a turn just short of half
    rotations += [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
    axis = np.array([1.0, 1, 1]) / np.sqrt(3)
    rotations += [2 * np.outer(axis, axis) - np.eye(3), euler_matrix([np.pi - 1e-9, 0.0, 0.0], "xyz")]
    return np.array(rotations)


def test_rotation_quaternions_match_the_scalar_conversion_up_to_sign():
    rotations = random_rotations(200, seed=1)
    batched = rotation_quaternions(rotations)
    scalar = np.array([matrix_to_quat(r) for r in rotations])
    assert np.abs(np.linalg.norm(batched, axis=1) - 1).max() <= 1e-15
    assert np.abs(np.abs(np.einsum("ni,ni->n", batched, scalar)) - 1).max() <= 1e-12


def quaternion_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.concatenate([[p[0] * q[0] - p[1:] @ q[1:]], p[0] * q[1:] + q[0] * p[1:] + np.cross(p[1:], q[1:])])


def test_dual_part_is_half_the_translation_times_the_rotation():
    rotations = random_rotations(50, seed=2)
    offsets = np.random.default_rng(2).normal(size=(len(rotations), 3))
    dual = dual_quaternions(rotations, offsets)
    for q, b in zip(dual, offsets, strict=True):
        np.testing.assert_allclose(q[4:], 0.5 * quaternion_product(np.concatenate([[0.0], b]), q[:4]), atol=1e-15)
        # and back: t = 2 q_d ⊗ q_r*
        conjugate = q[:4] * [1, -1, -1, -1]
        np.testing.assert_allclose(2 * quaternion_product(q[4:], conjugate)[1:], b, atol=1e-14)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_a_single_influence_reproduces_its_joint_map(dtype):
    """Every vertex on one joint: the blended rigid map must be that joint's own (A, b), in any dtype."""
    rotations = random_rotations(6, seed=3)
    offsets = np.random.default_rng(3).normal(size=(len(rotations), 3))
    n = len(rotations)
    weights = SkinWeights.from_triples(np.arange(n), np.arange(n), np.ones(n), n, n)
    blend = DualQuaternionBlend(weights, np.full(n, -1), dtype)
    maps = blend.maps(rotations, offsets, np.empty((12, n), dtype)).reshape(3, 4, n).transpose(2, 0, 1)
    tolerance = 1e-14 if dtype == np.float64 else 1e-6
    np.testing.assert_allclose(maps[:, :, :3], rotations, atol=tolerance)
    np.testing.assert_allclose(maps[:, :, 3], offsets, atol=10 * tolerance)


def test_parents_must_match_the_weights():
    weights = SkinWeights.from_triples(np.arange(3), np.arange(3), np.ones(3), 3, 3)
    with pytest.raises(ValueError, match="parents has shape"):
        DualQuaternionBlend(weights, np.array([-1, 0]))


def test_joint_dual_quaternions_from_body_frames_match_the_skinning_transforms():
    """(q, t) now and (q̄, t̄) at rest → the dual quaternion of p ↦ A p + b with A = R(q) R(q̄)ᵀ, b = t − A t̄."""
    rng = np.random.default_rng(4)
    n = 12
    rest_q, now_q = (q / np.linalg.norm(q, axis=1, keepdims=True) for q in rng.normal(size=(2, n, 4)))
    rest_t, now_t = rng.normal(size=(2, n, 3))
    linear = np.array([quat_to_matrix(q) @ quat_to_matrix(r).T for q, r in zip(now_q, rest_q, strict=True)])
    offset = now_t - np.einsum("nij,nj->ni", linear, rest_t)
    expected = dual_quaternions(linear, offset)
    got = JointDualQuaternions(rest_q, rest_t)(now_q, now_t)
    signs = np.sign(np.einsum("ni,ni->n", got[:, :4], expected[:, :4]))  # q and −q: the same rigid map
    np.testing.assert_allclose(got, expected * signs[:, None], atol=1e-14)
    laid_out = JointDualQuaternions(rest_q, rest_t, columns=BLEND_COLUMNS)(now_q, now_t)
    np.testing.assert_array_equal(laid_out, got[:, BLEND_COLUMNS])
    # and straight from MuJoCo-style arrays: rows ``bodies`` of (xquat, xpos)
    bodies = rng.permutation(n + 3)[:n]
    xquat, xpos = np.zeros((n + 3, 4)), np.zeros((n + 3, 3))
    xquat[bodies], xpos[bodies] = now_q, now_t
    np.testing.assert_array_equal(JointDualQuaternions(rest_q, rest_t).gather(xquat, xpos, bodies), got)
