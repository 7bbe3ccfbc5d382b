"""Orientation targets: the rotation-vector error of a handle's frame and the geodesic between two orientations.

A joint handle's frame is its site's (the joint body's) world rotation R_h, unit quaternion q_h (``xquat``; w, x,
y, z). For a target orientation q_t the error is the rotation vector of the rotation still to be made, in
world coordinates,

    e = log(R_t R_hᵀ) = θ · u,    q_e = q_t ⊗ q̄_h = (cos θ/2, sin θ/2 · u),  θ ∈ [0, π]

(q_e and −q_e are the same rotation: the one with w ≥ 0 gives the shorter way round). A small joint step Δθ
turns the frame by the world angular displacement ω = J_r Δθ (J_r: ``mj_jacSite``'s ``jacr``), so
R_t (exp(ω) R_h)ᵀ = R_e exp(−ω) and, to first order, e ← e − ω: the rows of the orientation task are J_r,
exactly as the position rows are J_p. The error is exact at any angle; its Jacobian is J_r to first order
in θ (the solver's step acceptance takes care of the rest).

Sub-steps move an orientation target along the geodesic: slerp(q_0, q_1, s) = q_0 ⊗ exp(s · log(q̄_0 ⊗ q_1)),
the rotation of constant angular speed from q_0 to q_1.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from kinrig.core.arrays import FloatArray


def left_matrices(q: FloatArray) -> FloatArray:
    """(m, 4, 4) the matrices L(q) with q ⊗ p = L(q) p, for (m, 4) quaternions (w, x, y, z)."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([w, -x, -y, -z], axis=1),
            np.stack([x, w, -z, y], axis=1),
            np.stack([y, z, w, -x], axis=1),
            np.stack([z, -y, x, w], axis=1),
        ],
        axis=1,
    )


#: q̄ = q · CONJUGATE
CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


def rotation_vectors(left: FloatArray, current: FloatArray, out: FloatArray) -> FloatArray:
    """Rotation vectors e (m, 3) of q_t ⊗ q̄_h, the goals given as ``left`` = L(q_t) (:func:`left_matrices`),
    into ``out``."""
    error = np.matmul(left, (current * CONJUGATE)[:, :, None])[:, :, 0]
    w, v = error[:, 0], error[:, 1:]
    sine = np.sqrt((v * v).sum(axis=1))
    angle = 2.0 * np.arctan2(sine, np.abs(w))  # |w|: the shorter way round (q and −q are one rotation)
    factor = np.where(sine > 1e-12, angle / np.maximum(sine, 1e-300), 2.0)
    factor = np.copysign(factor, w)
    np.multiply(v, factor[:, None], out=out)
    return out


def rotation_error(goal: FloatArray, current: FloatArray, out: FloatArray) -> FloatArray:
    """Rotation vectors e (m, 3) of q_t ⊗ q̄_h for unit quaternions ``goal`` and ``current`` (m, 4); in ``out``."""
    return rotation_vectors(left_matrices(goal), current, out)


def quaternion_product(a: FloatArray, b: FloatArray) -> FloatArray:
    """a ⊗ b for (m, 4) arrays of quaternions (w, x, y, z)."""
    w = a[:, 0] * b[:, 0] - (a[:, 1:] * b[:, 1:]).sum(axis=1)
    v = a[:, :1] * b[:, 1:] + b[:, :1] * a[:, 1:] + np.cross(a[:, 1:], b[:, 1:])
    return np.column_stack([w, v])


def conjugate(q: FloatArray) -> FloatArray:
    return q * CONJUGATE


def angle_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """(m,) the angles θ ∈ [0, π] of the rotations taking the orientations ``a`` to ``b``."""
    dot = np.abs((a * b).sum(axis=1))
    return np.asarray(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)), dtype=np.float64)


def slerp(start: FloatArray, end: FloatArray, fraction: float) -> FloatArray:
    """(m, 4) the orientations a ``fraction`` of the way along the geodesics from ``start`` to ``end``."""
    relative = quaternion_product(conjugate(start), end)
    relative *= np.where(relative[:, :1] < 0.0, -1.0, 1.0)  # the shorter way round
    vector = np.empty((start.shape[0], 3))
    rotation_error(relative, np.tile([1.0, 0.0, 0.0, 0.0], (start.shape[0], 1)), vector)
    half = 0.5 * fraction * vector
    angle = np.sqrt((half * half).sum(axis=1))
    sinc = np.where(angle > 1e-12, np.sin(angle) / np.maximum(angle, 1e-300), 1.0)
    step = np.column_stack([np.cos(angle), half * sinc[:, None]])
    return quaternion_product(start, step)


def unit_quaternions(value: ArrayLike, count: int, name: str = "orientations") -> FloatArray:
    """(count, 4) finite quaternions (w, x, y, z) normalised; ValueError otherwise."""
    try:
        quats = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a ({count}, 4) array of quaternions (w, x, y, z)") from None
    if quats.shape != (count, 4):
        raise ValueError(f"{name} must have shape ({count}, 4) (quaternions w, x, y, z), got {quats.shape}")
    squares = (quats * quats).sum(axis=1, keepdims=True)
    # a NaN fails the test, an infinite component too (its norm is infinite)
    if not all(1e-18 <= value < math.inf for value in squares.ravel().tolist()):
        raise ValueError(f"{name} must be finite, non-zero quaternions")
    quats /= np.sqrt(squares)
    return quats
