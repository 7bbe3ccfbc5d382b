"""Orientation handles (issue 16): the rotation-vector error and its Jacobian (mj_jacSite's jacr), reachable
frame targets converge on the armadillo's four handles with every step rule, unreachable ones stay finite
and in range, orientation-only handles, sub-steps along the geodesic and run-time switching."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import load_course

from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.ik import IKSolver
from kinrig.ik.frames import angle_between, rotation_error, slerp

HANDLES = [15, 19, 4, 8]


@pytest.fixture(scope="module")
def limited() -> mujoco.MjModel:
    return build_model(load_course("armadillo").limited_around_rest(30.0), mesh=False)


def frame_targets(solver: IKSolver, seed: int, spread: float = 25.0) -> tuple[np.ndarray, np.ndarray]:
    """Positions and orientations of the handles at a random pose within ±spread° of rest: reachable."""
    model = solver.model
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos(model) + np.radians(np.random.default_rng(seed).uniform(-spread, spread, model.nv))
    return solver.positions(data), solver.orientations(data)


def random_quats(rng: np.random.Generator, count: int) -> np.ndarray:
    q = rng.normal(size=(count, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_rotation_error_is_the_rotation_vector() -> None:
    rng = np.random.default_rng(0)
    axis = rng.normal(size=(5, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.array([0.0, 1e-9, 0.5, 2.0, np.pi - 1e-6])
    start = random_quats(rng, 5)
    turn = np.column_stack([np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]])
    goal = np.array([mujoco_mul(t, s) for t, s in zip(turn, start, strict=True)])  # R_t = R_turn R_start
    error = rotation_error(goal, start, np.empty((5, 3)))
    np.testing.assert_allclose(error, axis * angle[:, None], atol=1e-8)
    np.testing.assert_allclose(rotation_error(-goal, start, np.empty((5, 3))), error, atol=1e-8)  # q ≡ −q
    np.testing.assert_allclose(angle_between(start, goal), angle, atol=1e-6)
    middle = slerp(start, goal, 0.25)
    np.testing.assert_allclose(angle_between(start, middle), angle / 4, atol=1e-6)
    np.testing.assert_allclose(angle_between(middle, goal), 3 * angle / 4, atol=1e-6)


def mujoco_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def test_rotational_jacobian_matches_finite_differences(armadillo_skeleton: mujoco.MjModel) -> None:
    model = armadillo_skeleton
    solver = IKSolver(model, HANDLES, orientation_weights=[1.0] * 4)
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos(model) + np.radians(np.random.default_rng(1).uniform(-30, 30, model.nv))
    base = solver.orientations(data)
    mujoco.mj_comPos(model, data)
    jacr = np.zeros((3, model.nv))
    eps = 1e-6
    for h, site in enumerate(solver.handle_set.sites):
        mujoco.mj_jacSite(model, data, None, jacr, site)
        numeric = np.zeros_like(jacr)
        for d in range(model.nv):
            moved = mujoco.MjData(model)
            moved.qpos[:] = data.qpos
            moved.qpos[d] += eps
            turned = solver.orientations(moved)[h : h + 1]
            numeric[:, d] = rotation_error(turned, base[h : h + 1], np.empty((1, 3)))[0] / eps
        np.testing.assert_allclose(numeric, jacr, atol=1e-5)


@pytest.mark.parametrize("method", ["dls", "pinv"])
def test_reachable_frame_targets_converge(armadillo_skeleton: mujoco.MjModel, method: str) -> None:
    model = armadillo_skeleton
    solver = IKSolver(model, HANDLES, method=method, orientation_weights=[1.0] * 4, max_iters=200)
    data = mujoco.MjData(model)
    for seed in range(6):
        positions, orientations = frame_targets(solver, seed)
        reset_to_rest(model, data)
        result = solver.solve(data, positions, orientations)
        assert result.converged, (seed, result)
        assert result.errors.max() <= 1e-4 * solver.size and result.orientation_errors.max() <= 1e-4
        reached = angle_between(solver.orientations(data), orientations)
        assert reached.max() <= 1e-4 and np.allclose(reached, result.orientation_errors, atol=1e-7)  # arccos: ~1e-8


def test_transpose_lowers_a_frame_error(armadillo_skeleton: mujoco.MjModel) -> None:
    model = armadillo_skeleton
    solver = IKSolver(model, HANDLES, method="transpose", orientation_weights=[1.0] * 4, max_iters=30)
    data = mujoco.MjData(model)
    positions, orientations = frame_targets(solver, 7, spread=10.0)
    reset_to_rest(model, data)
    before = angle_between(solver.orientations(data), orientations).max()
    result = solver.solve(data, positions, orientations)
    assert result.orientation_errors.max() < 0.5 * before


def test_one_step_is_dls_on_the_stacked_rows(armadillo_skeleton: mujoco.MjModel) -> None:
    """Rows [J_p; ℓ J_r] and residual [t − p; ℓ e]: (JᵀJ + αI)Δθ = Jᵀr (24 rows < 66 DOFs: the dual form)."""
    model = armadillo_skeleton
    weights = np.array([1.0, 0.0, 2.0, 0.5])  # handle 1: position only
    solver = IKSolver(
        model, HANDLES, alpha=0.05, error_damping=0.0, max_iters=1, orientation_weights=weights, stiffness=1.0
    )
    positions, orientations = frame_targets(solver, 3, spread=10.0)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    start = data.qpos.copy()
    now, turned = solver.positions(data), solver.orientations(data)
    mujoco.mj_comPos(model, data)
    rows, residual = [], []
    for h, site in enumerate(solver.handle_set.sites):
        jacp = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, None, site)
        rows.append(jacp)
        residual.append(positions[h] - now[h])
    length = solver.orientation_length
    for h in np.flatnonzero(weights).tolist():
        jacr = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, None, jacr, solver.handle_set.sites[h])
        rows.append(np.sqrt(weights[h]) * length * jacr)
        error = rotation_error(orientations[h : h + 1], turned[h : h + 1], np.empty((1, 3)))[0]
        residual.append(np.sqrt(weights[h]) * length * error)
    jac, r = np.vstack(rows), np.concatenate(residual)
    solver.solve(data, positions, orientations)
    expected = np.linalg.solve(jac.T @ jac + 0.05 * np.eye(model.nv), jac.T @ r)
    np.testing.assert_allclose(data.qpos - start, expected, atol=1e-10)


def test_only_the_position_rows_are_shortened_to_max_error(armadillo_skeleton: mujoco.MjModel) -> None:
    """Targets 3 L away and turned: one step is the dls step on [E · (t − p)/‖t − p‖; ℓ e] (E = max_error =
    L), the orientation rows at their full length."""
    model = armadillo_skeleton
    solver = IKSolver(
        model, HANDLES, alpha=0.05, error_damping=0.0, max_iters=1, max_step=10.0, orientation_weights=[1.0] * 4
    )
    solver.stiffness = 1.0
    _, orientations = frame_targets(solver, 6, spread=20.0)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    start, now, turned = data.qpos.copy(), solver.positions(data), solver.orientations(data)
    positions = now + np.array([3.0, 0.0, 0.0]) * solver.size / 2.0  # ‖t − p‖ = 3 L over the four handles
    mujoco.mj_comPos(model, data)
    rows, turns = [], []
    for site in solver.handle_set.sites:
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        rows.append(jacp)
        turns.append(solver.orientation_length * jacr)
    moved = (positions - now).ravel()
    error = rotation_error(orientations, turned, np.empty((4, 3))).ravel() * solver.orientation_length
    residual = np.concatenate([moved * solver.size / np.linalg.norm(moved), error])
    jac = np.vstack(rows + turns)
    solver.solve(data, positions, orientations)
    expected = jac.T @ np.linalg.solve(jac @ jac.T + 0.05 * np.eye(24), residual)
    assert np.linalg.norm(expected) < solver.max_step  # not capped by max_step either
    np.testing.assert_allclose(data.qpos - start, expected, atol=1e-10)


def test_orientation_only_handles(armadillo_skeleton: mujoco.MjModel) -> None:
    model = armadillo_skeleton
    solver = IKSolver(model, HANDLES, handle_weights=[0.0] * 4, orientation_weights=[1.0] * 4, max_iters=200)
    _, orientations = frame_targets(solver, 4)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    far = np.full((4, 3), 1e3)  # position targets are ignored
    result = solver.solve(data, far, orientations)
    assert result.converged and result.orientation_errors.max() <= 1e-4


def test_unreachable_frames_stay_finite_and_in_range(limited: mujoco.MjModel) -> None:
    solver = IKSolver(limited, HANDLES, orientation_weights=[1.0] * 4, posture_weight=0.05, max_substep=0.05)
    rng = np.random.default_rng(5)
    data = mujoco.MjData(limited)
    reset_to_rest(limited, data)
    for _ in range(5):
        targets = solver.positions(data) + rng.normal(0.0, solver.size, (4, 3))
        result = solver.solve(data, targets, random_quats(rng, 4))
        assert np.isfinite(data.qpos).all() and np.isfinite(result.orientation_errors).all()
        assert (data.qpos >= solver.limits.lower - 1e-12).all() and (data.qpos <= solver.limits.upper + 1e-12).all()


def test_a_long_turn_is_sub_stepped_along_the_geodesic(armadillo_skeleton: mujoco.MjModel) -> None:
    """A 90° turn of a hand in place, split into pieces of 0.05 L (= 0.05 rad at ℓ = L), converges."""
    model = armadillo_skeleton
    solver = IKSolver(model, HANDLES, orientation_weights=[1.0, 0, 0, 0], max_substep=0.05 * 1.0)
    solver.max_substep = 0.05 * solver.size
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    positions, orientations = solver.positions(data), solver.orientations(data)
    turn = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])
    orientations[0] = mujoco_mul(turn, orientations[0])
    result = solver.solve(data, positions, orientations)
    assert result.converged and result.iterations >= 30  # about 32 pieces
    assert angle_between(solver.orientations(data)[:1], orientations[:1])[0] <= 1e-4


def test_orientation_is_switched_at_run_time(armadillo_skeleton: mujoco.MjModel) -> None:
    model = armadillo_skeleton
    solver = IKSolver(model, HANDLES)
    assert solver.orientation_weights.tolist() == [0.0] * 4  # the course's bundle marks none
    data = mujoco.MjData(model)
    positions, orientations = frame_targets(solver, 8, spread=15.0)
    reset_to_rest(model, data)
    assert solver.solve(data, positions, orientations).orientation_errors.tolist() == [0.0] * 4
    solver.set_orientation(0)
    solver.set_orientation(2, 2.0)
    result = solver.solve(data, positions, orientations)
    assert result.converged and result.orientation_errors[[0, 2]].max() <= 1e-4
    solver.set_orientation(0, 0.0)
    assert solver.orientation_weights.tolist() == [0.0, 0.0, 2.0, 0.0]
    with pytest.raises(ValueError, match="orientations"):
        solver.solve(data, positions, np.zeros((4, 4)))
