"""Rotation matrices and Maya rotate orders.

A rotate order names the axes in the order a point turns about them. For order ``"xyz"`` a point turns
about x first, then y, then z, so

    R_euler = R_z(θz) · R_y(θy) · R_x(θx).

In general, for order ``abc``: ``R_euler = R_c · R_b · R_a``. Joint orients always use ``"xyz"``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

ROTATE_ORDERS: tuple[str, ...] = ("xyz", "yzx", "zxy", "xzy", "yxz", "zyx")
AXES = "xyz"


def axis_rotation(axis: str, angle: float) -> NDArray[np.float64]:
    """The 3×3 matrix of a right-handed rotation by ``angle`` radians about ``axis`` ('x', 'y' or 'z')."""
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    if axis == "z":
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    raise ValueError(f"axis must be 'x', 'y' or 'z', not {axis!r}")


def euler_matrix(angles: NDArray[np.float64] | list[float], order: str = "xyz") -> NDArray[np.float64]:
    """R_euler for ``angles = (θx, θy, θz)`` in radians, composed in rotate order ``order``."""
    if order not in ROTATE_ORDERS:
        raise ValueError(f"unknown rotate order {order!r}; expected one of {', '.join(ROTATE_ORDERS)}")
    rotation = np.eye(3)
    for axis in order:  # the first axis acts first, so it stands rightmost
        rotation = axis_rotation(axis, float(angles[AXES.index(axis)])) @ rotation
    return rotation


def euler_matrices(angles: NDArray[np.float64], orders: list[str]) -> NDArray[np.float64]:
    """(n, 3, 3): :func:`euler_matrix` of each row of ``angles`` (n, 3) in its own rotate order, for all rows
    at once (stacks of axis rotations, R ← R_axis · R from the identity: the same products, the same numbers)."""
    unknown = sorted(set(orders) - set(ROTATE_ORDERS))
    if unknown:
        raise ValueError(f"unknown rotate order {unknown[0]!r}; expected one of {', '.join(ROTATE_ORDERS)}")
    count = len(orders)
    c, s = np.cos(angles), np.sin(angles)
    turns = np.zeros((3, count, 3, 3))  # every row's rotations about x, y and z (as axis_rotation builds them)
    for axis in range(3):
        i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane the rotation turns: (y, z), (z, x), (x, y)
        turn = turns[axis]
        turn[:, axis, axis] = 1.0
        turn[:, i, i] = turn[:, j, j] = c[:, axis]
        turn[:, i, j] = -s[:, axis]
        turn[:, j, i] = s[:, axis]
    rows = np.arange(count)
    rotation: NDArray[np.float64] = np.broadcast_to(np.eye(3), (count, 3, 3))
    for position in range(3):
        axes = np.array([AXES.index(order[position]) for order in orders], dtype=np.int64)
        rotation = turns[axes, rows] @ rotation
    return rotation


def hinge_axis_sequence(order: str) -> str:
    """The axes of a body's three hinges in MJCF listing order for a rotate order.

    MuJoCo composes a body's joints left to right (``R = R_1 · R_2 · R_3`` for joints listed 1, 2, 3),
    and the axis that acts first on a point must stand rightmost: the hinges are listed in reverse order.
    """
    if order not in ROTATE_ORDERS:
        raise ValueError(f"unknown rotate order {order!r}")
    return order[::-1]


def matrix_to_quat(rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method), w ≥ 0."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_to_matrix(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_angles(rotation: NDArray[np.float64], order: str = "xyz") -> NDArray[np.float64]:
    """The Euler angles (θx, θy, θz) in radians with ``euler_matrix(angles, order) == rotation``.

    For order abc (axes i, j, k), R = R_k(γ) · R_j(β) · R_i(α) and, with s = +1 for the cyclic orders
    (xyz, yzx, zxy) and −1 for the others: β = asin(−s·R_ki), α = atan2(s·R_kj, R_kk),
    γ = atan2(s·R_ji, R_ii); β ∈ [−π/2, π/2] (the other solution is (α + π, π − β, γ + π)).
    """
    if order not in ROTATE_ORDERS:
        raise ValueError(f"unknown rotate order {order!r}")
    i, j, k = (AXES.index(a) for a in order)
    s = 1.0 if order in ("xyz", "yzx", "zxy") else -1.0
    m = rotation
    angles = np.empty(3)
    angles[j] = np.arcsin(np.clip(-s * m[k, i], -1.0, 1.0))
    angles[i] = np.arctan2(s * m[k, j], m[k, k])
    angles[k] = np.arctan2(s * m[j, i], m[i, i])
    return angles
