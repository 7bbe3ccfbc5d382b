"""kinrig.core.rotations: round trips in all six rotate orders, MuJoCo's own conversions and products as the
reference, stacks against singles (the same numbers), and the in-place kernels against the stack functions."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
import pytest

from kinrig.core.rotations import (
    AXES,
    ROTATE_ORDERS,
    axis_angle_matrix,
    axis_rotation,
    euler_angles,
    euler_matrices,
    euler_matrix,
    euler_to_quat,
    matrix_angle,
    matrix_to_quat,
    multiply_into,
    quat_angle,
    quat_conjugate,
    quat_exp,
    quat_left_matrix,
    quat_log,
    quat_multiply,
    quat_right_matrix,
    quat_rotate,
    quat_to_matrix,
    rotate_into,
    slerp,
    turn_into,
)


def unit_quats(rng: np.random.Generator, count: int) -> np.ndarray:
    q = rng.normal(size=(count, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def mj(function: Callable[..., Any], size: int, *args: np.ndarray | str) -> np.ndarray:
    """One MuJoCo ``mju_*`` call writing ``size`` numbers."""
    out = np.empty(size)
    function(out, *args)
    return out


def awkward_matrices() -> np.ndarray:
    """Rotations where a matrix → quaternion conversion changes pivot: the identity, half turns about each axis
    and about diagonals (trace −1), and turns whose trace is just above and below 0."""
    turns = [np.eye(3)]
    for axis in ("x", "y", "z"):
        turns += [axis_rotation(axis, np.pi), axis_rotation(axis, np.pi - 1e-9)]
    for direction in ([1.0, 1.0, 0.0], [1.0, -1.0, 1.0], [0.0, 1.0, 1.0]):
        u = np.array(direction) / np.linalg.norm(direction)
        turns += [axis_angle_matrix(u, np.pi), axis_angle_matrix(u, 2 * np.pi / 3 + 1e-12)]
        turns += [axis_angle_matrix(u, 2 * np.pi / 3 - 1e-12)]
    return np.array(turns)


@pytest.mark.parametrize("order", ROTATE_ORDERS)
def test_euler_angles_and_matrices_are_inverse_in_every_order(order: str) -> None:
    rng = np.random.default_rng(1)
    angles = rng.uniform(-np.pi, np.pi, (500, 3))
    middle = AXES.index(order[1])
    angles[:, middle] = rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, 500)  # β's principal range
    matrices = euler_matrix(angles, order)
    np.testing.assert_allclose(euler_angles(matrices, order), angles, atol=1e-12)
    # any rotation: decompose and recompose (also the other solution (α + π, π − β, γ + π))
    rotations = quat_to_matrix(unit_quats(rng, 500))
    found = euler_angles(rotations, order)
    np.testing.assert_allclose(euler_matrix(found, order), rotations, atol=1e-12)
    other = found.copy()
    first, last = AXES.index(order[0]), AXES.index(order[2])
    other[:, [first, last]] += np.pi
    other[:, middle] = np.pi - found[:, middle]
    np.testing.assert_allclose(euler_matrix(other, order), rotations, atol=1e-12)


@pytest.mark.parametrize("order", ROTATE_ORDERS)
def test_euler_matrix_turns_about_the_first_axis_first(order: str) -> None:
    angles = np.array([0.3, -0.7, 1.1])
    a, b, c = (axis_rotation(axis, angles[AXES.index(axis)]) for axis in order)
    np.testing.assert_array_equal(euler_matrix(angles, order), c @ (b @ a))


@pytest.mark.parametrize("order", ROTATE_ORDERS)
def test_euler_quaternions_match_mujoco_and_the_matrices(order: str) -> None:
    """kinrig's order abc is MuJoCo's intrinsic sequence "cba" (and its extrinsic "ABC")."""
    rng = np.random.default_rng(2)
    angles = rng.uniform(-np.pi, np.pi, (300, 3))
    quats = euler_to_quat(angles, order)
    columns = [AXES.index(a) for a in order]
    intrinsic = np.array([mj(mujoco.mju_euler2Quat, 4, a[columns[::-1]], order[::-1]) for a in angles])
    extrinsic = np.array([mj(mujoco.mju_euler2Quat, 4, a[columns], order.upper()) for a in angles])
    np.testing.assert_allclose(quats, intrinsic, atol=1e-15)
    np.testing.assert_allclose(quats, extrinsic, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(quats), euler_matrix(angles, order), atol=1e-15)


def test_quaternion_products_conjugates_and_matrices_match_mujoco() -> None:
    rng = np.random.default_rng(3)
    a, b = unit_quats(rng, 400), unit_quats(rng, 400)
    product = quat_multiply(a, b)
    np.testing.assert_allclose(
        product, [mj(mujoco.mju_mulQuat, 4, p, q) for p, q in zip(a, b, strict=True)], atol=1e-15
    )
    np.testing.assert_array_equal(quat_conjugate(a), [mj(mujoco.mju_negQuat, 4, q) for q in a])
    matrices = quat_to_matrix(a)
    np.testing.assert_allclose(matrices, [mj(mujoco.mju_quat2Mat, 9, q).reshape(3, 3) for q in a], atol=1e-15)
    # R(p ⊗ q) = R(p) R(q); L and R matrices of the product
    np.testing.assert_allclose(quat_to_matrix(product), matrices @ quat_to_matrix(b), atol=1e-14)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", quat_left_matrix(a), b), product, atol=1e-15)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", quat_right_matrix(b), a), product, atol=1e-15)
    vectors = rng.normal(size=(400, 3))
    turned = quat_rotate(a, vectors)
    np.testing.assert_allclose(
        turned, [mj(mujoco.mju_rotVecQuat, 3, v, q) for v, q in zip(vectors, a, strict=True)], atol=1e-14
    )
    np.testing.assert_allclose(turned, np.einsum("nij,nj->ni", matrices, vectors), atol=1e-14)


def test_quat_to_matrix_normalises_unless_told_the_quaternions_are_unit() -> None:
    q = np.array([2.0, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(quat_to_matrix(q), axis_rotation("z", np.pi / 2), atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(q / np.linalg.norm(q), normalise=False), quat_to_matrix(q), atol=1e-15)
    assert quat_to_matrix(q, normalise=False)[0, 0] == 1 - 2 * (0 + 4)  # taken as it is: not a rotation


def test_matrix_to_quat_inverts_quat_to_matrix_on_every_pivot() -> None:
    rng = np.random.default_rng(4)
    quats = unit_quats(rng, 1000)
    back = matrix_to_quat(quat_to_matrix(quats))
    assert (back[:, 0] >= 0).all()
    np.testing.assert_allclose(back, quats * np.sign(quats[:, :1]), atol=1e-14)
    awkward = awkward_matrices()
    found = matrix_to_quat(awkward)
    np.testing.assert_allclose(np.linalg.norm(found, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(found), awkward, atol=1e-14)
    reference = np.array([mj(mujoco.mju_mat2Quat, 4, m.ravel()) for m in awkward])
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", found, reference)), 1.0, atol=1e-14)  # ± the same


def test_stacks_give_the_numbers_of_single_rotations() -> None:
    """Every function on a (4, 5) stack is the function on each rotation, to the last bit."""
    rng = np.random.default_rng(5)
    angles = rng.uniform(-np.pi, np.pi, (4, 5, 3))
    quats = unit_quats(rng, 20).reshape(4, 5, 4)
    other = unit_quats(rng, 20).reshape(4, 5, 4)
    vectors = rng.normal(size=(4, 5, 3))
    matrices = quat_to_matrix(quats)
    cases: list[tuple[Callable[..., np.ndarray], tuple[np.ndarray, ...]]] = [
        (lambda a: euler_matrix(a, "yxz"), (angles,)),
        (lambda a: euler_to_quat(a, "zxy"), (angles,)),
        (lambda m: euler_angles(m, "xzy"), (matrices,)),
        (lambda a: axis_rotation("y", a), (angles[..., 0],)),
        (lambda a: axis_angle_matrix([0.6, 0.0, 0.8], a), (angles[..., 0],)),
        (quat_to_matrix, (quats,)),
        (matrix_to_quat, (matrices,)),
        (quat_multiply, (quats, other)),
        (quat_conjugate, (quats,)),
        (quat_rotate, (quats, vectors)),
        (quat_log, (quats,)),
        (quat_exp, (vectors,)),
        (quat_angle, (quats, other)),
        (matrix_angle, (matrices, quat_to_matrix(other))),
        (quat_left_matrix, (quats,)),
        (quat_right_matrix, (quats,)),
        (lambda a, b: slerp(a, b, 0.3), (quats, other)),
    ]
    for function, arguments in cases:
        stacked = function(*arguments)
        for i in range(4):
            for j in range(5):
                single = function(*(argument[i, j] for argument in arguments))
                np.testing.assert_array_equal(stacked[i, j], single)


def test_euler_matrices_take_each_joint_in_its_own_order() -> None:
    rng = np.random.default_rng(6)
    orders = [ROTATE_ORDERS[j % 6] for j in range(9)]
    angles = rng.uniform(-np.pi, np.pi, (7, 9, 3))  # (frames, joints, 3)
    stacked = euler_matrices(angles, orders)
    for j, order in enumerate(orders):
        np.testing.assert_array_equal(stacked[:, j], euler_matrix(angles[:, j], order))
    np.testing.assert_array_equal(euler_matrices(angles[0], ["zyx"] * 9), euler_matrix(angles[0], "zyx"))
    with pytest.raises(ValueError, match="'abc'"):
        euler_matrices(angles[0], ["abc"] * 9)
    with pytest.raises(ValueError, match="do not fit 8 rotate orders"):
        euler_matrices(angles[0], orders[:-1])
    with pytest.raises(ValueError, match="'xxy'"):
        euler_to_quat(angles[0], "xxy")


def test_log_exp_angle_and_slerp() -> None:
    rng = np.random.default_rng(7)
    start, end = unit_quats(rng, 300), unit_quats(rng, 300)
    vectors = quat_log(start)
    assert (np.linalg.norm(vectors, axis=1) <= np.pi + 1e-12).all()
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", quat_exp(vectors), start)), 1.0, atol=1e-14)
    np.testing.assert_array_equal(quat_log(-start), vectors)  # q and −q: one rotation, one vector
    # against MuJoCo's mju_subQuat: the rotation vector v with b ⊗ exp(v) = a
    mine = quat_log(quat_multiply(quat_conjugate(end), start))
    np.testing.assert_allclose(
        mine, [mj(mujoco.mju_subQuat, 3, a, b) for a, b in zip(start, end, strict=True)], atol=1e-12
    )
    angle = quat_angle(start, end)
    np.testing.assert_allclose(angle, np.linalg.norm(mine, axis=1), atol=1e-12)
    np.testing.assert_allclose(angle, matrix_angle(quat_to_matrix(start), quat_to_matrix(end)), atol=1e-7)
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", slerp(start, end, 0.0), start)), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", slerp(start, end, 1.0), end)), 1.0, atol=1e-14)
    for fraction in (0.25, 0.5, 0.9):  # constant angular speed along the shorter way
        middle = slerp(start, end, fraction)
        np.testing.assert_allclose(quat_angle(start, middle), fraction * angle, atol=1e-12)
        np.testing.assert_allclose(quat_angle(middle, end), (1 - fraction) * angle, atol=1e-12)


def test_axis_angle_matrix_is_the_axis_rotation_about_a_coordinate_axis() -> None:
    angles = np.linspace(-4.0, 4.0, 17)
    for k, axis in enumerate(AXES):
        np.testing.assert_allclose(axis_angle_matrix(np.eye(3)[k], angles), axis_rotation(axis, angles), atol=1e-15)
    with pytest.raises(ValueError, match="'w'"):
        axis_rotation("w", 0.0)


def test_the_kernels_are_the_stack_functions_on_component_arrays() -> None:
    """multiply_into, turn_into and rotate_into on (4, J, F) arrays (the BVH layout), to the last bit; turn_into
    is the full Hamilton product with the turn quaternion (its zero components change nothing)."""
    rng = np.random.default_rng(8)
    a, b = unit_quats(rng, 60).reshape(6, 10, 4), unit_quats(rng, 60).reshape(6, 10, 4)
    out, scratch = np.empty((4, 6, 10)), np.empty((6, 10))
    multiply_into(out, np.moveaxis(a, -1, 0), np.moveaxis(b, -1, 0), scratch)
    np.testing.assert_array_equal(np.moveaxis(out, 0, -1), quat_multiply(a, b))
    half = rng.uniform(-2, 2, (6, 10))
    for axis in range(3):
        turn = np.zeros((6, 10, 4))
        turn[..., 0], turn[..., axis + 1] = np.cos(half), np.sin(half)
        q = np.moveaxis(a, -1, 0).copy()
        turn_into(q, axis, half.copy())
        np.testing.assert_array_equal(np.moveaxis(q, 0, -1), quat_multiply(a, turn))
        turn_into(q, axis, half.copy(), first=True)
        np.testing.assert_array_equal(np.moveaxis(q, 0, -1), turn)
    vectors = rng.normal(size=(3, 6, 10))
    turned, cross = np.empty((3, 6, 10)), np.empty((3, 6, 10))
    rotate_into(turned, np.moveaxis(a, -1, 0), vectors, 2 * vectors, cross, scratch)
    np.testing.assert_array_equal(np.moveaxis(turned, 0, -1), quat_rotate(a, np.moveaxis(vectors, 0, -1)))
