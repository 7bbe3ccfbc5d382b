"""IK with joint ranges, handle weights, the posture term and sub-steps; and 10,000 random drags (far targets,
straight-limb singular starts) during which qpos stays finite and inside every range."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import load_course

from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.core.rig import JointLimit, Rig
from kinrig.ik import IKSolver
from kinrig.ik.limits import JointLimits
from kinrig.ik.substeps import piece_count, substep_targets

SPAN_DEG = 40.0


def straight_chain(links: int = 5, limit_deg: float | None = 120.0) -> Rig:
    """A straight arm along x (every joint at zero angles: a singular pose for a target along the arm)."""
    parents = np.arange(-1, links - 1)
    translations = np.zeros((links, 3))
    translations[1:, 0] = 0.25
    zeros = np.zeros((links, 3))
    limits = {}
    if limit_deg is not None:
        limits = {j: {axis: JointLimit(-limit_deg, limit_deg) for axis in "xyz"} for j in range(1, links)}
    return Rig(
        parents,
        translations,
        zeros,
        zeros.copy(),
        ["xyz"] * links,
        np.zeros((0, 3)),
        np.zeros((0, 3), dtype=np.int64),
        None,
        [links - 1, 2],
        limits=limits,
    )


@pytest.fixture(scope="module")
def armadillo_limited() -> mujoco.MjModel:
    return build_model(load_course("armadillo").limited_around_rest(SPAN_DEG), mesh=False)


def within(model: mujoco.MjModel, qpos: np.ndarray) -> bool:
    limits = JointLimits(model)
    return bool(((qpos >= limits.lower) & (qpos <= limits.upper)).all())


def targets_of(solver: IKSolver, qpos: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(solver.model)
    data.qpos[:] = qpos
    return solver.positions(data)


# -- limits -------------------------------------------------------------------------------------------------


def test_limits_come_from_the_model(armadillo_limited: mujoco.MjModel) -> None:
    limits = JointLimits(armadillo_limited)
    assert limits.active and limits.limited.size == armadillo_limited.nv
    assert np.allclose(limits.upper - limits.lower, np.radians(2 * SPAN_DEG))
    free = JointLimits(build_model(load_course("armadillo"), mesh=False))
    assert not free.active and np.isinf(free.lower).all()


def test_reachable_targets_inside_the_ranges_converge_without_leaving_them(armadillo_limited: mujoco.MjModel) -> None:
    model = armadillo_limited
    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    for method in ("dls", "pinv"):
        solver = IKSolver(model, method=method, max_iters=200)
        for _ in range(6):
            # the goal pose sits near the ranges' edges, so the solve has to run along them
            goal = rest_qpos(model) + np.radians(rng.uniform(-0.95 * SPAN_DEG, 0.95 * SPAN_DEG, model.nv))
            targets = targets_of(solver, goal)
            reset_to_rest(model, data)
            result = solver.solve(data, targets)
            assert within(model, data.qpos)
            assert result.converged, (method, result)


def test_unreachable_targets_stop_at_the_ranges(armadillo_limited: mujoco.MjModel) -> None:
    model = armadillo_limited
    solver = IKSolver(model, max_iters=60)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    targets = solver.positions(data) + np.array([0.0, 0.0, 3.0])  # every handle far forward
    result = solver.solve(data, targets)
    assert not result.converged and within(model, data.qpos)
    limits = JointLimits(model)
    at_bound = np.isclose(data.qpos, limits.lower) | np.isclose(data.qpos, limits.upper)
    assert at_bound.sum() >= 3  # the pose was pushed into the ranges' edges, not left short of them


def test_a_start_outside_the_ranges_is_brought_inside(armadillo_limited: mujoco.MjModel) -> None:
    model = armadillo_limited
    solver = IKSolver(model, max_iters=5)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    targets = solver.positions(data)
    data.qpos[:] = rest_qpos(model) + np.radians(3 * SPAN_DEG)
    solver.solve(data, targets)
    assert within(model, data.qpos)


# -- weights, posture, sub-steps ----------------------------------------------------------------------------


def test_handle_weights_make_a_weighted_least_squares_compromise() -> None:
    """One joint as two handles with targets t0, t1 and weights w0, w1: the weighted least-squares solution
    puts the joint at the weighted mean (w0 t0 + w1 t1) / (w0 + w1)."""
    model = build_model(load_course("armadillo"), mesh=False)
    data = mujoco.MjData(model)
    for weights in ((3.0, 1.0), (1.0, 4.0)):
        reset_to_rest(model, data)
        solver = IKSolver(model, [15, 15], handle_weights=weights, max_iters=100)
        start = solver.positions(data)[0]
        targets = np.array([start + [0.0, 0.0, 0.05], start + [0.0, 0.08, 0.0]])
        result = solver.solve(data, targets)
        mean = (weights[0] * targets[0] + weights[1] * targets[1]) / sum(weights)
        assert not result.converged  # the two targets cannot both be met
        assert np.linalg.norm(solver.positions(data)[0] - mean) < 1e-6


def test_a_zero_weight_handle_is_ignored() -> None:
    model = build_model(load_course("armadillo"), mesh=False)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    solver = IKSolver(model, [15, 19], handle_weights=[1.0, 0.0], max_iters=100)
    rest = solver.positions(data)
    point = rest[0] + np.array([0.0, 0.0, 0.3])  # the left hand reaches it; the right hand stays away
    result = solver.solve(data, np.array([point, point]))
    assert result.converged and result.errors[0] <= solver.tol and result.errors[1] > 0.5
    assert np.allclose(solver.handle_weights, [1.0, 0.0])


def test_posture_term_stays_closer_to_rest_and_still_converges() -> None:
    model = build_model(load_course("armadillo"), mesh=False)
    rng = np.random.default_rng(3)
    rest = rest_qpos(model)
    data = mujoco.MjData(model)
    for _ in range(4):
        goal = rest + np.radians(rng.uniform(-25, 25, model.nv))
        distance = {}
        for weight in (0.0, 0.5):
            solver = IKSolver(model, posture_weight=weight, max_iters=100)
            reset_to_rest(model, data)
            assert solver.solve(data, targets_of(solver, goal)).converged
            distance[weight] = np.linalg.norm(data.qpos - rest)
        assert distance[0.5] < distance[0.0]


def test_substep_targets_split_the_move_evenly() -> None:
    start = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    end = start + np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 0.0]])
    assert piece_count(start, end, 0.25) == 4 and piece_count(start, start, 0.25) == 1
    pieces = substep_targets(start, end, 0.3)
    assert len(pieces) == 4 and np.array_equal(pieces[-1], end)
    for before, after in zip([start, *pieces[:-1]], pieces, strict=True):
        assert (np.linalg.norm(after - before, axis=1) <= 0.3 + 1e-12).all()
    # a target thrown far away: pieces of 0.3 over the first 1.0 (the reach), then one jump to the target
    far = start + np.array([[0.0, 0.0, 1e9], [0.0, 0.0, 0.0]])
    pieces = substep_targets(start, far, 0.3, reach=1.0)
    assert len(pieces) == piece_count(start, far, 0.3, reach=1.0) == 5 and np.array_equal(pieces[-1], far)
    assert np.allclose([p[0, 2] for p in pieces[:-1]], [0.25, 0.5, 0.75, 1.0])


def test_substeps_solve_each_piece_from_the_last() -> None:
    model = build_model(load_course("armadillo"), mesh=False)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    plain = IKSolver(model, max_iters=50)
    goal = rest_qpos(model) + np.radians(np.random.default_rng(4).uniform(-25, 25, model.nv))
    targets = targets_of(plain, goal)
    longest = np.linalg.norm(targets - plain.positions(data), axis=1).max()
    stepped = IKSolver(model, max_iters=50, max_substep=longest / 6)
    result = stepped.solve(data, targets)
    assert result.converged and result.iterations >= 6  # at least one step for each of the 6 pieces
    # one piece at a time stays near each piece's target: the first piece's solve moves a handle ≈ 1/6 of the way
    reset_to_rest(model, data)
    start = stepped.positions(data)
    stepped.max_iters = 50
    first = IKSolver(model, max_iters=50).solve(data, start + (targets - start) / 6)
    assert first.converged


# -- random drags -------------------------------------------------------------------------------------------


def test_ten_thousand_random_drags_keep_qpos_finite_and_in_range(armadillo_limited: mujoco.MjModel) -> None:
    rng = np.random.default_rng(2026)
    chain = straight_chain()
    models = [
        armadillo_limited,
        build_model(chain, mesh=False),
        build_model(straight_chain(limit_deg=None), mesh=False),
    ]
    scenes = []
    for model in models:
        solvers = [
            IKSolver(model, method=method, max_iters=3, posture_weight=posture)
            for method in ("dls", "pinv", "transpose")
            for posture in (0.0, 0.3)
        ]
        solvers.append(
            IKSolver(model, max_iters=3, max_substep=0.4, handle_weights=[3.0] + [1.0] * (len(solvers[0].handles) - 1))
        )
        solvers.append(IKSolver(model, max_iters=3, alpha=0.0, error_damping=0.0))  # undamped: singular J
        data = mujoco.MjData(model)
        reset_to_rest(model, data)
        scenes.append((model, solvers, data, solvers[0].positions(data), JointLimits(model)))
    for drag in range(10_000):
        model, solvers, data, targets, limits = scenes[drag % len(scenes)]
        solver = solvers[rng.integers(len(solvers))]
        size = solver.size
        kind = rng.random()
        if kind < 0.6:  # a drag: the targets move a little
            targets += rng.normal(0.0, 0.03 * size, targets.shape)
        elif kind < 0.75:  # far away
            targets[:] = rng.normal(0.0, 1.0, targets.shape) * size * 10.0 ** rng.integers(1, 7)
        elif kind < 0.9:  # straight limbs (all angles zero) and targets along them, out of reach
            data.qpos[:] = 0.0
            reached = solver.positions(data)
            targets[:] = reached * rng.uniform(1.0, 3.0)
        else:  # back near the rest targets
            reset_to_rest(model, data)
            targets[:] = solver.positions(data) + rng.normal(0.0, 0.1 * size, targets.shape)
        solver.solve(data, targets)
        assert np.isfinite(data.qpos).all(), drag
        assert ((data.qpos >= limits.lower) & (data.qpos <= limits.upper)).all(), drag


def test_substeps_stop_splitting_once_out_of_reach() -> None:
    model = build_model(load_course("armadillo"), mesh=False)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    solver = IKSolver(model, max_iters=20, max_substep=0.02 * 2.26)
    start = solver.positions(data)
    targets = start + np.array([0.0, 0.0, 4.0])  # out of reach: pieces of 0.045 over 2·L, then the rest
    assert solver.max_substep is not None
    pieces = piece_count(start, targets, solver.max_substep, 2 * solver.size)
    result = solver.solve(data, targets)
    assert not result.converged and np.isfinite(data.qpos).all()
    # the reachable pieces take a few steps each; after the first failing piece one more solve follows
    # (without that rule every later piece would use all 20 iterations: > 10 per piece)
    assert pieces > 50 and result.iterations < 4 * pieces


@pytest.mark.parametrize("vertex", [False, True])
def test_undamped_dls_from_a_straight_singular_start(vertex: bool) -> None:
    """α = β_e = 0 at a straight arm: JJᵀ is singular (no motion along the arm), the Cholesky solve fails
    and the least-squares fallback still steps, and the bent goal pose's targets are reached."""
    rig = straight_chain(limit_deg=None)
    model = build_model(rig, mesh=False)
    handles: list = [4, 2]
    if vertex:  # a 'vertex' halfway along the last bone, skinned to it and its parent
        from kinrig.ik import VertexHandle

        handles[1] = VertexHandle(0, [0.875, 0.0, 0.0], [3, 4], [0.5, 0.5])
    solver = IKSolver(model, handles, alpha=0.0, error_damping=0.0, max_iters=100)
    data = mujoco.MjData(model)
    goal = np.radians(np.random.default_rng(5).uniform(-40, 40, model.nv))
    targets = targets_of(solver, goal)
    data.qpos[:] = 0.0  # straight
    result = solver.solve(data, targets)
    assert result.converged and np.isfinite(data.qpos).all()
