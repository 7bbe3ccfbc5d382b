"""Rotations: Maya rotate orders and Euler angles, rotation matrices and unit quaternions, for stacks of them.

**Rotate orders.** A rotate order names the axes in the order a point turns about them. For order ``"xyz"`` a
point turns about x first, then y, then z, so

    R_euler = R_z(θz) · R_y(θy) · R_x(θx).

In general, for order ``abc``: ``R_euler = R_c · R_b · R_a``. Euler angles are always given as (θx, θy, θz),
whatever the order. Joint orients use ``"xyz"``.

**Quaternions** are (w, x, y, z) = (cos ½θ, sin ½θ · u) for the turn by θ about the unit axis u; q and −q are
the same rotation. The Hamilton product composes like matrices, R(p ⊗ q) = R(p) · R(q), and

    p ⊗ q = (p_w q_w − p⃗ · q⃗,  p_w q⃗ + q_w p⃗ + p⃗ × q⃗).

**Stacks.** Every function takes any number of leading axes (``…``) and treats each rotation alike; a single
rotation is the stack of shape (). Angles are in radians.

**Component kernels.** The ``*_into`` functions take quaternions component-first, as (4, …) arrays (or four
arrays), write into arrays they are given and make no temporaries: hot loops over whole (J, F) component
arrays (:mod:`kinrig.io.bvh_kinematics`) run them directly, and the stack functions run on them too, so each
formula is written once. Their sums are evaluated left to right in the order written in their docstrings.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from kinrig.core.arrays import FloatArray

ROTATE_ORDERS: tuple[str, ...] = ("xyz", "yzx", "zxy", "xzy", "yxz", "zyx")
AXES = "xyz"
#: the orders whose axes are a cyclic shift of x, y, z (the parity s = +1 of :func:`euler_angles`)
_CYCLIC = ("xyz", "yzx", "zxy")


def _check_order(order: str) -> None:
    if order not in ROTATE_ORDERS:
        raise ValueError(f"unknown rotate order {order!r}; expected one of {', '.join(ROTATE_ORDERS)}")


# -- matrices and Euler angles --------------------------------------------------------------------------------


def axis_rotation(axis: str, angle: ArrayLike) -> FloatArray:
    """(…, 3, 3) right-handed rotations by ``angle`` (…) radians about ``axis`` ('x', 'y' or 'z')."""
    if axis not in ("x", "y", "z"):
        raise ValueError(f"axis must be 'x', 'y' or 'z', not {axis!r}")
    k = AXES.index(axis)
    i, j = (k + 1) % 3, (k + 2) % 3  # the plane the rotation turns: (y, z), (z, x), (x, y)
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*angle.shape, 3, 3))
    out[..., k, k] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def euler_matrix(angles: ArrayLike, order: str = "xyz") -> FloatArray:
    """(…, 3, 3) R_euler for ``angles`` (…, 3) = (θx, θy, θz), composed in rotate order ``order``:
    R ← R_axis · R from the identity, for each axis of the order in turn."""
    _check_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    rotation: FloatArray = np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3))
    for axis in order:  # the first axis acts first, so it stands rightmost
        rotation = axis_rotation(axis, angles[..., AXES.index(axis)]) @ rotation
    return rotation


def euler_matrices(angles: ArrayLike, orders: Sequence[str]) -> FloatArray:
    """(…, n, 3, 3): :func:`euler_matrix` of each joint's angles (…, n, 3) in its own rotate order
    ``orders[j]`` (the same products, so the same numbers), one stack per distinct order."""
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[-2:] != (len(orders), 3):
        raise ValueError(
            f"angles of shape {angles.shape} do not fit {len(orders)} rotate orders: (…, {len(orders)}, 3)"
        )
    for order in sorted(set(orders)):
        _check_order(order)
    if len(set(orders)) == 1:
        return euler_matrix(angles, orders[0])
    out = np.empty((*angles.shape, 3))
    for order in sorted(set(orders)):
        joints = [j for j, name in enumerate(orders) if name == order]
        out[..., joints, :, :] = euler_matrix(angles[..., joints, :], order)
    return out


def euler_angles(rotation: ArrayLike, order: str = "xyz") -> FloatArray:
    """(…, 3) the Euler angles (θx, θy, θz) with ``euler_matrix(angles, order) == rotation`` (…, 3, 3).

    For order abc (axes i, j, k), R = R_k(γ) · R_j(β) · R_i(α) and, with s = +1 for the cyclic orders
    (xyz, yzx, zxy) and −1 for the others: β = asin(−s·R_ki), α = atan2(s·R_kj, R_kk),
    γ = atan2(s·R_ji, R_ii); β ∈ [−π/2, π/2] (the other solution is (α + π, π − β, γ + π)).
    """
    _check_order(order)
    i, j, k = (AXES.index(a) for a in order)
    s = 1.0 if order in _CYCLIC else -1.0
    m = np.asarray(rotation, dtype=np.float64)
    angles = np.empty((*m.shape[:-2], 3))
    angles[..., j] = np.arcsin(np.clip(-s * m[..., k, i], -1.0, 1.0))
    angles[..., i] = np.arctan2(s * m[..., k, j], m[..., k, k])
    angles[..., k] = np.arctan2(s * m[..., j, i], m[..., i, i])
    return angles


def hinge_axis_sequence(order: str) -> str:
    """The axes of a body's three hinges in MJCF listing order for a rotate order.

    MuJoCo composes a body's joints left to right (``R = R_1 · R_2 · R_3`` for joints listed 1, 2, 3),
    and the axis that acts first on a point must stand rightmost: the hinges are listed in reverse order.
    """
    if order not in ROTATE_ORDERS:
        raise ValueError(f"unknown rotate order {order!r}")
    return order[::-1]


def axis_angle_matrix(axis: ArrayLike, angle: ArrayLike) -> FloatArray:
    """(…, 3, 3) turns by ``angle`` (…) about the unit vector ``axis`` (3,) (Rodrigues):
    R = I + sin θ · K + (1 − cos θ) · K², K the cross-product matrix of the axis (K v = axis × v)."""
    u = np.asarray(axis, dtype=np.float64)
    cross = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    return np.eye(3) + s[..., None, None] * cross + (1 - c)[..., None, None] * (cross @ cross)


def matrix_angle(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """(…) the angle θ ∈ [0, π] of the rotation from ``a`` to ``b`` (…, 3, 3): cos θ = (tr(aᵀ b) − 1) / 2."""
    trace = (np.asarray(a) * np.asarray(b)).sum(axis=(-2, -1))
    return np.asarray(np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0)), dtype=np.float64)


# -- quaternions ----------------------------------------------------------------------------------------------

#: q̄ = q · CONJUGATE
CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """(…, 4) Hamilton products a ⊗ b of quaternions (…, 4), broadcast (:func:`multiply_into`)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    multiply_into(np.moveaxis(out, -1, 0), np.moveaxis(a, -1, 0), np.moveaxis(b, -1, 0), np.empty(out.shape[:-1]))
    return out


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """(…, 4) q̄ = (w, −x, −y, −z): the inverse of a unit quaternion."""
    return np.asarray(q, dtype=np.float64) * CONJUGATE


def quat_to_matrix(quat: ArrayLike, *, normalise: bool = True) -> FloatArray:
    """(…, 3, 3) rotation matrices of quaternions (…, 4) (w, x, y, z), normalised first unless
    ``normalise=False`` (then they must be unit quaternions):

        R = [[1 − 2(y² + z²), 2(xy − wz), 2(xz + wy)],
             [2(xy + wz), 1 − 2(x² + z²), 2(yz − wx)],
             [2(xz − wy), 2(yz + wx), 1 − 2(x² + y²)]].
    """
    q = np.asarray(quat, dtype=np.float64)
    if normalise:
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    rows = [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def matrix_to_quat(rotation: ArrayLike) -> FloatArray:
    """(…, 4) unit quaternions (w, x, y, z), w ≥ 0, of rotation matrices (…, 3, 3) (Shepperd's method).

    With t = tr R: if t > 0, 4w² = 1 + t is the pivot; else the largest diagonal entry R_ii is, by
    4q_i² = 1 + R_ii − R_jj − R_kk. With s = 2·√pivot, the pivot component is s/4 and the others are sums and
    differences of off-diagonal pairs over s (4wx = R_21 − R_12, 4xy = R_01 + R_10, …); then q is normalised.
    """
    m = np.asarray(rotation, dtype=np.float64)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    # the pivot: w where t > 0, else x, y or z, whichever diagonal entry is largest (ties to the later one)
    pivot = np.where(trace > 0, 0, np.where((m00 > m11) & (m00 > m22), 1, np.where(m11 > m22, 2, 3)))
    radicand = np.choose(pivot, [trace + 1.0, 1.0 + m00 - m11 - m22, 1.0 + m11 - m00 - m22, 1.0 + m22 - m00 - m11])
    s = 2.0 * np.sqrt(radicand)
    wx, wy, wz = m21 - m12, m02 - m20, m10 - m01
    xy, xz, yz = m01 + m10, m02 + m20, m12 + m21
    # row p: 4 q_p q_i for each component i (the diagonal entry, the pivot's own, is replaced by s / 4 below)
    products = np.stack(
        [
            np.stack([trace, wx, wy, wz], axis=-1),
            np.stack([wx, trace, xy, xz], axis=-1),
            np.stack([wy, xy, trace, yz], axis=-1),
            np.stack([wz, xz, yz, trace], axis=-1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(products, pivot[..., None, None], axis=-2)[..., 0, :] / s[..., None]
    np.put_along_axis(q, pivot[..., None], (0.25 * s)[..., None], axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] >= 0, q, -q)


def euler_to_quat(angles: ArrayLike, order: str = "xyz") -> FloatArray:
    """(…, 4) the unit quaternions of R_euler for ``angles`` (…, 3) in rotate order ``order``: for order abc,
    q = q_c ⊗ q_b ⊗ q_a with q_k = (cos ½θ_k, sin ½θ_k · e_k) (:func:`turn_into`)."""
    _check_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    out = np.empty((*angles.shape[:-1], 4))
    q = np.moveaxis(out, -1, 0)
    scratch = np.empty((3, *angles.shape[:-1]))
    for position, axis in enumerate(reversed(order)):  # the last axis of the order acts last: leftmost
        k = AXES.index(axis)
        half = np.multiply(angles[..., k], 0.5, out=np.empty(angles.shape[:-1]))
        turn_into(q, k, half, first=position == 0, scratch=scratch)
    return out


def quat_left_matrix(q: ArrayLike) -> FloatArray:
    """(…, 4, 4) the matrices L(q) with q ⊗ p = L(q) p, for quaternions q (…, 4)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    rows = ([w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w])
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def quat_right_matrix(q: ArrayLike) -> FloatArray:
    """(…, 4, 4) the matrices R(q) with p ⊗ q = R(q) p, for quaternions q (…, 4)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    rows = ([w, -x, -y, -z], [x, w, z, -y], [y, -z, w, x], [z, y, -x, w])
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def quat_rotate(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """(…, 3) the vectors v (…, 3) turned by unit quaternions q (…, 4): R(q) v (:func:`rotate_into`)."""
    q, v = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
    shape = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    out = np.empty((*shape, 3))
    vectors = np.moveaxis(v, -1, 0)
    rotate_into(
        np.moveaxis(out, -1, 0), np.moveaxis(q, -1, 0), vectors, 2 * vectors, np.empty((3, *shape)), np.empty(shape)
    )
    return out


def quat_log(q: ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """(…, 3) rotation vectors θ·u of unit quaternions (…, 4), the shorter way round (θ ∈ [0, π]: q and −q
    give the same vector): θ·u = 2·atan2(|q⃗|, |w|) · sign(w) · q⃗ / |q⃗| (2 q⃗ where |q⃗| ≤ 1e-12); into ``out``."""
    q = np.asarray(q, dtype=np.float64)
    w, v = q[..., 0], q[..., 1:]
    sine = np.sqrt((v * v).sum(axis=-1))
    angle = 2.0 * np.arctan2(sine, np.abs(w))  # |w|: the shorter way round (q and −q are one rotation)
    factor = np.where(sine > 1e-12, angle / np.maximum(sine, 1e-300), 2.0)
    factor = np.copysign(factor, w)
    return np.multiply(v, factor[..., None], out=out)


def quat_exp(vector: ArrayLike) -> FloatArray:
    """(…, 4) the unit quaternions exp(½v) = (cos ½|v|, sin ½|v| · v/|v|) of rotation vectors v (…, 3)
    (the inverse of :func:`quat_log`)."""
    half = 0.5 * np.asarray(vector, dtype=np.float64)
    angle = np.sqrt((half * half).sum(axis=-1))
    sinc = np.where(angle > 1e-12, np.sin(angle) / np.maximum(angle, 1e-300), 1.0)
    return np.concatenate([np.cos(angle)[..., None], half * sinc[..., None]], axis=-1)


def quat_angle(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """(…) the angles θ ∈ [0, π] of the rotations from orientations ``a`` to ``b`` (unit quaternions (…, 4)):
    θ = 2 arccos |a · b| (either sign of a quaternion is the same rotation)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return quat_angle_from_dot(np.einsum("...k,...k->...", a, b))


def quat_angle_from_dot(dot: ArrayLike) -> FloatArray:
    """(…) θ = 2 arccos min(|d|, 1): :func:`quat_angle` from the dot products d = a · b (…)."""
    return np.asarray(2.0 * np.arccos(np.clip(np.abs(dot), 0.0, 1.0)), dtype=np.float64)


def slerp(start: ArrayLike, end: ArrayLike, fraction: float) -> FloatArray:
    """(…, 4) the orientations a ``fraction`` of the way along the geodesics from ``start`` to ``end`` (unit
    quaternions (…, 4)), the shorter way: q_0 ⊗ exp(s · log(q̄_0 ⊗ q_1)), of constant angular speed."""
    relative = quat_multiply(quat_conjugate(start), end)
    return quat_multiply(start, quat_exp(fraction * quat_log(relative)))


# -- component kernels: quaternions as (4, …) arrays, written in place ---------------------------------------

#: q = a ⊗ b component by component, each a sum of terms (index into a, index into b, sign) in the order of
#: w = a_w b_w − a_x b_x − a_y b_y − a_z b_z (and x, y, z as in quaternion algebra), so that it rounds as written
_PRODUCT = (
    ((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)),
    ((0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)),
    ((0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)),
    ((0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)),
)


def multiply_into(out: FloatArray, a: FloatArray, b: FloatArray, scratch: FloatArray) -> FloatArray:
    """``out`` (4, …) = a ⊗ b for component-first quaternions a, b (4, …) (broadcast), summed left to right:

        w = a_w b_w − a_x b_x − a_y b_y − a_z b_z,    x = a_w b_x + a_x b_w + a_y b_z − a_z b_y,
        y = a_w b_y − a_x b_z + a_y b_w + a_z b_x,    z = a_w b_z + a_x b_y − a_y b_x + a_z b_w.

    ``scratch``: an array of one component's shape. ``out`` must not share memory with ``a`` or ``b``."""
    for row, terms in enumerate(_PRODUCT):
        target = out[row, ...]  # a view also where the quaternions are single (0-d components)
        (i, j, _), *others = terms
        np.multiply(a[i], b[j], out=target)
        for i, j, sign in others:
            np.multiply(a[i], b[j], out=scratch)
            (np.add if sign > 0 else np.subtract)(target, scratch, out=target)
    return out


def turn_into(
    q: FloatArray, axis: int, half: FloatArray, *, first: bool = False, scratch: FloatArray | None = None
) -> FloatArray:
    """q (4, …) ← q ⊗ (cos h, sin h · e_axis) in place, for half angles ``half`` (…) about axis 0/1/2 (x/y/z);
    with ``first``, q ← (cos h, sin h · e_axis). With (k, i, j) cyclic (k = ``axis``) and c, s of h:

        w ← w c − q_k s,   q_k ← q_k c + w s,   q_i ← q_i c + q_j s,   q_j ← q_j c − q_i s

    (the Hamilton product with the turn's zero components left out: the same numbers). ``half`` is
    overwritten (with sin h); ``scratch``: (3, …) for c and two products, or None to allocate them."""
    i, j = (axis + 1) % 3 + 1, (axis + 2) % 3 + 1
    w, qk, qi, qj = q[0, ...], q[axis + 1, ...], q[i, ...], q[j, ...]
    if first:  # q is 1: the product is the turn's own quaternion
        np.cos(half, out=w)
        np.sin(half, out=qk)
        qi[...] = 0.0
        qj[...] = 0.0
        return q
    c, t1, t2 = (
        np.empty((3, *np.shape(half))) if scratch is None else (scratch[0, ...], scratch[1, ...], scratch[2, ...])
    )
    np.cos(half, out=c)
    s = np.sin(half, out=half)
    np.multiply(w, s, out=t1)
    np.multiply(qk, s, out=t2)
    w *= c
    w -= t2  # w c − q_k s
    qk *= c
    qk += t1  # q_k c + w s
    np.multiply(qi, s, out=t1)
    np.multiply(qj, s, out=t2)
    qi *= c
    qi += t2  # q_i c + q_j s
    qj *= c
    qj -= t1  # q_j c − q_i s
    return q


def rotate_into(
    out: FloatArray, q: FloatArray, v: FloatArray, doubled: FloatArray, cross: FloatArray, scratch: FloatArray
) -> FloatArray:
    """``out`` (3, …) = R(q) v for component-first unit quaternions q (4, …) and vectors v (3, …), given
    ``doubled`` = 2v (exactly): with c = q⃗ × 2v, R(q) v = v + w c + q⃗ × c, summed left to right.

    ``cross``: (3, …) for c; ``scratch``: one component's shape. ``out`` must not share memory with the inputs."""
    w, x, y, z = q
    sx, sy, sz = doubled
    cx, cy, cz = cross[0, ...], cross[1, ...], cross[2, ...]
    np.subtract(np.multiply(y, sz, out=cx), np.multiply(z, sy, out=scratch), out=cx)
    np.subtract(np.multiply(z, sx, out=cy), np.multiply(x, sz, out=scratch), out=cy)
    np.subtract(np.multiply(x, sy, out=cz), np.multiply(y, sx, out=scratch), out=cz)
    for target, t, c0, c1, v1, c2, v2 in (
        (out[0, ...], v[0], cx, cz, y, cy, z),
        (out[1, ...], v[1], cy, cx, z, cz, x),
        (out[2, ...], v[2], cz, cy, x, cx, y),
    ):
        np.add(t, np.multiply(w, c0, out=scratch), out=target)
        np.add(target, np.multiply(v1, c1, out=scratch), out=target)
        np.subtract(target, np.multiply(v2, c2, out=scratch), out=target)
    return out
