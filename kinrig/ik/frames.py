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
from kinrig.core.rotations import quat_angle as angle_between
from kinrig.core.rotations import quat_conjugate, quat_log, quat_multiply, slerp

__all__ = ["angle_between", "rotation_error", "slerp", "unit_quaternions"]


def rotation_error(goal: FloatArray, current: FloatArray, out: FloatArray) -> FloatArray:
    """Rotation vectors e (m, 3) of q_t ⊗ q̄_h for unit quaternions ``goal`` and ``current`` (m, 4); in ``out``."""
    return quat_log(quat_multiply(goal, quat_conjugate(current)), out)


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
