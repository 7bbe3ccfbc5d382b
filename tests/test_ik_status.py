"""How a solve ended (issue 23): every :class:`~kinrig.ik.Status` is reached by a real solve on the bundled
critter, ``converged`` is exactly ``status is WITHIN_TOLERANCE``, and :meth:`IKSolver.follow` reports a status
per frame."""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest

from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.core.rig import Rig
from kinrig.ik import IKResult, IKSolver, Status
from kinrig.ik.stiffness import limb
from kinrig.io.bundle import load_bundle
from kinrig.io.paths import default_bundle
from kinrig.scene.session import MAX_SUBSTEP, POSTURE


@pytest.fixture(scope="module")
def critter() -> tuple[Rig, mujoco.MjModel]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rig = load_bundle(default_bundle())
    return rig, build_model(rig, mesh=False)


def posed_targets(solver: IKSolver, seed: int) -> np.ndarray:
    """The handles of a random pose within ±25° of rest: reachable targets."""
    data = mujoco.MjData(solver.model)
    data.qpos[:] = rest_qpos(solver.model) + np.radians(np.random.default_rng(seed).uniform(-25, 25, solver.model.nv))
    return solver.positions(data)


def test_reachable_targets_end_within_tolerance(critter: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = critter
    solver = IKSolver(model)
    for seed in range(3):
        data = solver.new_data() if seed == 0 else mujoco.MjData(model)
        reset_to_rest(model, data)
        result = solver.solve(data, posed_targets(solver, seed))
        assert result.status is Status.WITHIN_TOLERANCE and result.converged
        assert 0 < result.iterations < solver.max_iters
        assert (result.errors <= solver.tol).all()


def test_a_solve_cut_short_ends_at_the_iteration_cap(critter: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = critter
    solver = IKSolver(model, max_iters=2)
    data = solver.new_data()
    result = solver.solve(data, posed_targets(solver, 0))
    assert result.status is Status.ITERATION_CAP and not result.converged
    assert result.iterations == 2 and result.errors.max() > solver.tol
    assert "max_iters" in result.status.message


def test_a_limb_stretched_out_of_reach_ends_stationary(critter: tuple[Rig, mujoco.MjModel]) -> None:
    """One foot's target half a size beyond it with the rest of the body pinned: the leg settles at the closest
    pose, where no step lowers the error, long before the iteration cap."""
    rig, model = critter
    foot = 2  # handle number (rig joint rig.handles[2])
    outside = set(range(rig.num_joints)) - set(limb(rig.parents, rig.handles, rig.handles[foot]))
    solver = IKSolver(model, max_iters=1000, pinned=outside)
    data = solver.new_data()
    targets = solver.positions(data)
    away = targets[foot] - targets.mean(axis=0)
    targets[foot] += 0.5 * solver.size * away / np.linalg.norm(away)
    result = solver.solve(data, targets)
    assert result.status is Status.STATIONARY and not result.converged
    assert result.iterations < solver.max_iters
    assert result.errors[foot] > 0.1 * solver.size
    settled = data.qpos.copy()
    again = solver.solve(data, targets)  # held: no step lowers the error, so the pose stays exactly
    assert again.status in (Status.STATIONARY, Status.STALLED)
    assert np.array_equal(data.qpos, settled) and np.array_equal(again.errors, result.errors)


def test_held_targets_out_of_reach_stall(critter: tuple[Rig, mujoco.MjModel]) -> None:
    """The viewer's solver with every target a size out of reach, solved again and again (the viewer while
    nothing is dragged): it stops at the iteration cap while it still gains, then stalls, still."""
    rig, model = critter
    solver = IKSolver(model, max_substep=MAX_SUBSTEP * rig.size(), posture_weight=POSTURE)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    rest = data.mocap_pos[solver.index.mocap].copy()
    directions = np.random.default_rng(0).normal(size=rest.shape)
    targets = rest + solver.size * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    statuses = [solver.solve(data, targets).status for _ in range(8)]
    assert statuses[0] is Status.ITERATION_CAP
    assert statuses[-1] is Status.STALLED
    pose = data.qpos.copy()
    result = solver.solve(data, targets)
    assert result.status is Status.STALLED and not result.converged
    assert np.array_equal(data.qpos, pose)


@pytest.mark.parametrize("max_substep", [None, 0.05])
def test_a_non_finite_pose_ends_without_a_step(critter: tuple[Rig, mujoco.MjModel], max_substep: float | None) -> None:
    """NaN in the starting pose: no step is taken and nothing new is written (with sub-steps too, which used to
    fail on the NaN move length)."""
    _, model = critter
    solver = IKSolver(model, max_substep=None if max_substep is None else max_substep * 1.0)
    data = solver.new_data()
    targets = solver.positions(data) + 0.05 * solver.size
    data.qpos[3] = np.nan
    result = solver.solve(data, targets)
    assert result.status is Status.NON_FINITE and not result.converged and result.iterations == 0
    assert np.flatnonzero(np.isnan(data.qpos)).tolist() == [3]


def test_follow_reports_each_frame(critter: tuple[Rig, mujoco.MjModel]) -> None:
    """A path that jumps half-way: the frames up to the jump converge, the jump is capped by ``max_change``, the
    frames after catch up; every frame's status agrees with ``converged`` and ``capped``."""
    _, model = critter
    solver = IKSolver(model)
    data = solver.new_data()
    near, far = posed_targets(solver, 1), posed_targets(solver, 2)
    assert solver.solve(data, near).converged  # the path starts where the pose is
    path = np.array([near] * 4 + [far] * 16)
    track = solver.follow(data, path, max_change=np.radians(10.0))
    statuses = [Status(code) for code in track.status]
    assert statuses[:4] == [Status.WITHIN_TOLERANCE] * 4
    assert statuses[4] is Status.CHANGE_CAPPED
    assert statuses[-1] is Status.WITHIN_TOLERANCE
    assert np.array_equal(track.converged, track.status == Status.WITHIN_TOLERANCE)
    assert np.array_equal(track.capped, track.status == Status.CHANGE_CAPPED)


def test_converged_and_status_agree() -> None:
    errors = np.zeros(2)
    assert IKResult(0, errors, True).status is Status.WITHIN_TOLERANCE
    assert IKResult(5, errors, False, errors, Status.ITERATION_CAP).status is Status.ITERATION_CAP
    with pytest.raises(ValueError, match="status"):
        IKResult(5, errors, False)  # not converged needs its reason
    with pytest.raises(ValueError, match="status"):
        IKResult(5, errors, True, errors, Status.STALLED)
