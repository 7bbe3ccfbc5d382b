"""IK following a moving target frame by frame, warm-started, as the viewer runs it (sub-steps of 5 % of the
character's size): reachable frames converge in a few iterations, out-of-reach frames settle at a stationary
point of the error, and neither the error nor the pose jumps between frames by more than the targets moved.

Regression: on the course's hand (five fingertips sharing the palm) the viewer's demo script made DLS cycle
on out-of-reach frames, so every handle's error — also on targets that never moved — jumped between frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
from conftest import load_course

from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.core.rig import Rig
from kinrig.ik import IKSolver
from kinrig.scene.script import demo_script, limb_lengths

SUBSTEP = 0.05  # the viewer's sub-step, in character sizes
FRAMES = 90


@dataclass
class Track:
    """What a warm-started solver did along a path: per frame the targets (k, 3), handle errors (k,), pose,
    iterations, convergence, and the error gradient ratio ‖Jᵀr‖ / (‖J‖₂‖r‖) at the end (0 when r = 0)."""

    targets: np.ndarray
    errors: np.ndarray
    poses: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    gradient: np.ndarray


def viewer_solver(rig: Rig, model: mujoco.MjModel, stiffness: float | None = None) -> IKSolver:
    size = rig.size()
    return IKSolver(model, max_substep=SUBSTEP * size, tol=1e-4 * size, stiffness=stiffness)


#: most iterations per frame on a whole-body path (every DOF moves, the wrist too): K = 1, and the default
#: stiffness, which every frame of such a path relaxes from the first step (every handle moves: kinrig.ik.levenberg)
PATH_ITERATIONS = {1.0: 6, None: 6}


def follow(solver: IKSolver, path: list[np.ndarray]) -> Track:
    model = solver.model
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    jac = np.zeros((3 * solver.count, model.nv))
    rows = [jac[3 * h : 3 * h + 3] for h in range(solver.count)]
    sites = solver.index.site[np.asarray(solver.handles)]
    errors, poses, iterations, converged, gradient = [], [], [], [], []
    for targets in path:
        result = solver.solve(data, targets)
        errors.append(result.errors.copy())
        poses.append(data.qpos.copy())
        iterations.append(result.iterations)
        converged.append(result.converged)
        residual = (targets - data.site_xpos[sites]).reshape(-1)  # data holds the final pose's kinematics
        assert np.allclose(np.hypot.reduce(residual.reshape(-1, 3), axis=1), result.errors)
        mujoco.mj_comPos(model, data)
        for row, site in zip(rows, sites, strict=True):
            mujoco.mj_jacSite(model, data, row, None, site)
        scale = np.linalg.norm(jac, 2) * np.linalg.norm(residual)
        gradient.append(np.linalg.norm(jac.T @ residual) / scale if scale > 0 else 0.0)
    return Track(np.array(path), *(np.array(v) for v in (errors, poses, iterations, converged, gradient)))


def assert_smooth(track: Track, size: float) -> None:
    """No frame-to-frame jump beyond what the target motion explains, and the angles move smoothly.

    With the default stiffness a whole-hand path (the wrist must turn every frame) used to switch from frame
    to frame between light-joint steps and relaxed ones (median second difference ~0.16 rad); now every
    handle moves on every frame, so each frame is solved relaxed (kinrig.ik.levenberg, "Stiffness is a preference")
    and the angles are as smooth as with K = 1 (~0.008 rad)."""
    total = np.linalg.norm(track.errors, axis=1)  # ‖r‖ over all handles
    moved = np.linalg.norm((track.targets[1:] - track.targets[:-1]).reshape(len(total) - 1, -1), axis=1)
    # a solve never ends with a larger error than it started with, and it starts at the last frame's pose
    # (the sub-steps move on straight lines towards the targets), so the error grows at most by the move
    growth = total[1:] - total[:-1] - moved
    assert growth.max() <= 1e-6 * size, f"error grew by {growth.max() / size:.3g} L more than the targets moved"
    # no handle's error jumps: it changes per frame by at most about as much as the targets moved (the old
    # DLS: 0.05 → 0.25 → 0.17 on the hand for targets moving ~0.1 per frame, also on targets that never moved)
    change = np.abs(track.errors[1:] - track.errors[:-1]).max(axis=1)
    jump = (change - 1.5 * moved).max()
    assert jump <= 1e-3 * size, f"a handle's error jumped {jump / size:.3g} L beyond the targets' motion"
    # the pose moves smoothly: median second difference of the angles (the old DLS: ~0.2 rad)
    accel = np.abs(track.poses[2:] - 2 * track.poses[1:-1] + track.poses[:-2]).max(axis=1)
    assert np.median(accel) <= 0.05, f"the pose jitters: median second difference {np.median(accel):.3f} rad"


def assert_settled(track: Track) -> None:
    """Frames that did not converge ended at (nearly) a stationary point of ‖r‖²: the closest reachable pose.

    The frame on which a target first leaves the reachable set may need the next frame or two to settle
    (warm-started, each frame continues the descent), so single frames are allowed up to 0.1; typically they
    end well below 1e-2 (the old, jittering solver ended at 0.6–0.9).
    """
    open_frames = ~track.converged
    if open_frames.any():
        gradients = track.gradient[open_frames]
        assert np.median(gradients) <= 1e-2, np.median(gradients)
        assert gradients.max() <= 0.1, gradients.max()


@pytest.fixture(scope="module")
def course_models() -> dict[str, tuple[Rig, mujoco.MjModel]]:
    models = {}
    for name in ("hand", "armadillo", "dragon"):
        rig = load_course(name)
        models[name] = (rig, build_model(rig, mesh=False))
    return models


def fk_path(solver: IKSolver, seed: int, push: float = 0.0) -> tuple[list[np.ndarray], np.ndarray]:
    """Targets from FK of a smooth joint-space path around rest (each DOF ±5–20°, two periods over the
    frames), so every frame is reachable; with ``push`` (character sizes) handle 0's target is also pushed
    away from the root over the middle third (a smooth bump) and may be out of reach there. Returns the
    path and which frames are reachable for sure."""
    model = solver.model
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0.0, 2.0 * np.pi, model.nv)
    amplitude = np.radians(rng.uniform(5.0, 20.0, model.nv))
    rest = rest_qpos(model)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    root = data.xpos[solver.index.body[0]].copy()
    away = solver.positions(data)[0] - root
    away *= push * solver.size / np.linalg.norm(away)
    path, reachable = [], []
    for frame in range(FRAMES):
        data.qpos[:] = rest + amplitude * (np.sin(4.0 * np.pi * frame / FRAMES + phase) - np.sin(phase))
        targets = solver.positions(data)
        u = np.clip((frame - FRAMES / 3) / (FRAMES / 3), 0.0, 1.0)
        targets[0] += np.sin(np.pi * u) ** 2 * away
        path.append(targets)
        reachable.append(u in (0.0, 1.0))
    return path, np.array(reachable)


@pytest.mark.parametrize("stiffness", [1.0, None])
@pytest.mark.parametrize("name", ["hand", "armadillo"])
def test_a_reachable_smooth_path_converges_every_frame_in_few_iterations(
    course_models: dict[str, tuple[Rig, mujoco.MjModel]], name: str, stiffness: float | None
) -> None:
    rig, model = course_models[name]
    solver = viewer_solver(rig, model, stiffness)
    path, _ = fk_path(solver, seed=1)
    track = follow(solver, path)
    assert track.converged.all(), np.flatnonzero(~track.converged)
    assert track.iterations.max() <= PATH_ITERATIONS[stiffness], track.iterations
    assert_smooth(track, rig.size())


@pytest.mark.parametrize("stiffness", [1.0, None])
@pytest.mark.parametrize("name", ["hand", "armadillo"])
def test_a_target_pushed_out_of_reach_and_back_settles_smoothly(
    course_models: dict[str, tuple[Rig, mujoco.MjModel]], name: str, stiffness: float | None
) -> None:
    rig, model = course_models[name]
    solver = viewer_solver(rig, model, stiffness)
    path, reachable = fk_path(solver, seed=2, push=0.3)
    track = follow(solver, path)
    assert not track.converged.all()  # the push does take handle 0 out of reach
    assert track.converged[reachable].all(), np.flatnonzero(reachable & ~track.converged)
    back = np.flatnonzero(reachable)[np.flatnonzero(reachable) > FRAMES // 2]
    assert track.iterations[back[1:]].max() <= PATH_ITERATIONS[stiffness]  # back on a reachable path: a few
    assert_smooth(track, rig.size())
    assert_settled(track)


@pytest.mark.parametrize("name", ["hand", "armadillo", "dragon"])
def test_the_viewer_demo_script_never_jitters(course_models: dict[str, tuple[Rig, mujoco.MjModel]], name: str) -> None:
    """The viewer's built-in demo (handle 0 on a circle, 1 reaching out and back, 2 waving; 20 % of each
    limb): on the hand and the dragon many of its frames are out of reach (a straight finger asked to
    stretch; the dragon's joint 7 pulled away from its pinned grandchild 9)."""
    rig, model = course_models[name]
    solver = viewer_solver(rig, model)
    size = rig.size()
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    rest = solver.positions(data)
    script = demo_script(limb_lengths(rig))
    track = follow(solver, [script.targets(n, rest, size) for n in range(script.num_frames)])
    assert_smooth(track, size)
    assert_settled(track)
    if name == "armadillo":
        assert track.converged.all() and track.iterations.max() <= 4
    # the handles whose targets never move stay close to them, the moving ones go no further than they must
    still = np.flatnonzero(np.ptp(track.targets, axis=0).max(axis=1) == 0.0)
    assert track.errors[:, still].max() <= 0.02 * size
