"""``IKSolver.follow``: a sequence of targets solved frame by frame gives exactly the poses of one ``solve`` per
frame (the retargeting loop's contract), caps each frame's joint change when asked, refuses bad input, and
leaves the solver warm for the next solve."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import load_course

from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.ik import IKSolver

FRAMES = 40


@pytest.fixture(scope="module")
def models() -> dict[str, mujoco.MjModel]:
    return {
        "armadillo": build_model(load_course("armadillo").limited_around_rest(30.0), mesh=False),
        "hand": build_model(load_course("hand"), mesh=False),
    }


def path(solver: IKSolver, seed: int, push: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """(targets (F, k, 3), orientations (F, k, 4)) of the handles along a smooth joint-space path around rest,
    handle 0's target pushed up to ``push`` sizes away over the middle (out of reach there), and the middle
    frame repeated 16 times (held solves inside the sequence: the stall rule of kinrig.ik.levenberg ends them)."""
    model = solver.model
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0.0, 2.0 * np.pi, model.nv)
    amplitude = np.radians(rng.uniform(5.0, 25.0, model.nv))
    data = mujoco.MjData(model)
    targets, quats = [], []
    for frame in range(FRAMES):
        data.qpos[:] = rest_qpos(model) + amplitude * np.sin(3.0 * np.pi * frame / FRAMES + phase)
        points = solver.positions(data)
        points[0] += push * solver.size * np.sin(np.pi * frame / FRAMES) ** 4 * np.array([1.0, 0.3, 0.2])
        targets.append(points)
        quats.append(solver.orientations(data))
    out = np.array(targets)
    out[FRAMES // 2 + 1 : FRAMES // 2 + 17] = out[FRAMES // 2]
    return out, np.array(quats)


def solver_for(model: mujoco.MjModel, oriented: bool, posture: float = 0.1) -> IKSolver:
    solver = IKSolver(model, max_iters=5, posture_weight=posture, stiffness=1.0)
    if oriented:
        solver.set_orientation(0)
    return solver


@pytest.mark.parametrize(
    ("name", "oriented", "posture"), [("armadillo", False, 0.1), ("armadillo", True, 0.1), ("hand", False, 0.0)]
)
def test_follow_gives_the_poses_of_one_solve_per_frame(
    models: dict[str, mujoco.MjModel], name: str, oriented: bool, posture: float
) -> None:
    model = models[name]
    targets, quats = path(solver_for(model, oriented), seed=3, push=1.0)
    one, other = solver_for(model, oriented, posture), solver_for(model, oriented, posture)
    data, data_other = one.new_data(), other.new_data()
    track = one.follow(data, targets, quats if oriented else None)
    for f, goal in enumerate(targets):
        result = other.solve(data_other, goal, quats[f] if oriented else None)
        assert np.array_equal(track.poses[f], data_other.qpos), f"frame {f}"
        assert track.iterations[f] == result.iterations and track.converged[f] == result.converged
        np.testing.assert_allclose(track.errors[f], result.errors, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(track.orientation_errors[f], result.orientation_errors, rtol=1e-12, atol=1e-15)
    assert np.array_equal(data.qpos, data_other.qpos)
    assert not track.capped.any()
    assert (~track.converged).any() and track.converged.any()  # the pushed frames are out of reach, the others not
    if name == "hand":  # the held frames settle: the stall rule ends their solves early
        assert (track.iterations[FRAMES // 2 + 1 : FRAMES // 2 + 17] < 5).any()


def test_max_change_caps_every_frames_joint_change(models: dict[str, mujoco.MjModel]) -> None:
    """Targets that jump far between two frames: with a cap of c, no DOF moves more than c a frame; the frames
    held back are marked capped (and not converged), and the later frames catch up."""
    model = models["armadillo"]
    solver = solver_for(model, False)
    targets, _ = path(solver, seed=5, push=0.0)
    targets[FRAMES // 2 :] = targets[-1]  # a jump, then the same targets: time to catch up
    cap = np.radians(2.0)
    data = solver.new_data()
    start = data.qpos.copy()
    free = solver.follow(solver.new_data(), targets)
    track = solver.follow(data, targets, max_change=cap)
    change = np.abs(np.diff(np.vstack([start, track.poses]), axis=0)).max(axis=1)
    assert change.max() <= cap * (1 + 1e-12)
    assert np.abs(np.diff(free.poses, axis=0)).max() > 3 * cap  # (without the cap the jump is taken at once)
    assert track.capped.any() and not track.converged[track.capped].any()
    assert track.converged[-1] and not track.capped[-1]
    assert np.array_equal(track.capped, change >= cap * (1 - 1e-12))
    # a cap per frame: 0 (or below) holds the pose; inf lets that frame go
    caps = np.full(FRAMES, np.inf)
    caps[10:12] = [0.0, -1.0]
    held = solver.follow(solver.new_data(), targets, max_change=caps)
    assert np.array_equal(held.poses[10], held.poses[9]) and np.array_equal(held.poses[11], held.poses[9])
    assert held.capped[10:12].all() and held.capped.sum() == 2


def test_follow_leaves_the_solver_warm(models: dict[str, mujoco.MjModel]) -> None:
    """After ``follow`` the data holds the last pose's kinematics, and a solve of the last targets again is a held
    one: no step, the pose unchanged."""
    model = models["armadillo"]
    solver = solver_for(model, False)
    targets, _ = path(solver, seed=7, push=0.0)
    data = solver.new_data()
    track = solver.follow(data, targets)
    sites = data.site_xpos.copy()
    mujoco.mj_kinematics(model, data)
    assert np.array_equal(sites, data.site_xpos)
    pose = data.qpos.copy()
    result = solver.solve(data, targets[-1])
    assert result.iterations == 0 and np.array_equal(data.qpos, pose) and np.array_equal(pose, track.poses[-1])


@pytest.mark.parametrize(
    ("arguments", "word"),
    [
        ({"targets": np.zeros((3, 2, 3))}, "shape"),
        ({"targets": np.zeros((4, 3))}, "shape"),
        ({"targets": "nan"}, "finite"),
        ({"max_change": np.nan}, "NaN"),
        ({"orientations": np.ones((FRAMES, 2, 4))}, "orientations"),
    ],
)
def test_follow_refuses_bad_input(models: dict[str, mujoco.MjModel], arguments: dict, word: str) -> None:
    model = models["armadillo"]
    solver = solver_for(model, False)
    targets, _ = path(solver, seed=1, push=0.0)
    if isinstance(arguments.get("targets"), str):
        targets[5, 1, 2] = np.nan
        arguments = {"targets": targets}
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    pose = data.qpos.copy()
    with pytest.raises(ValueError, match=word):
        solver.follow(data, **{"targets": targets, **arguments})
    assert np.array_equal(data.qpos, pose)
