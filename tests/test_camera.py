"""The camera that follows a clip's root travel (:mod:`kinrig.scene.camera`): the smoothing on its own, and
``kinrig render --clip`` of the retargeted CMU walk measured from its pixels, tracked and fixed. (The viewer's
side: tests/test_viewer_clips.py.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_bvh import WALK, needs_motion
from test_render import skin_mask

from kinrig.cli import main
from kinrig.io.clip import clip_from_poses, root_body
from kinrig.io.paths import default_bundle
from kinrig.scene.camera import MOVES, SMOOTHING, CameraTrack, clip_track
from kinrig.scene.character import load_character
from kinrig.scene.stage import upright_turn

SPEED, SWAY, STRIDE = 0.35, 0.03, 1.2  # m/s forward, m sideways, s a stride (a walk's sideways rock)


def _walk(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(path, trend): a walk along −y at SPEED rocking sideways by SWAY once a stride, bobbing twice."""
    phase = 2 * np.pi * times / STRIDE
    bob = 0.01 * np.sin(2 * phase)
    path = np.column_stack([SWAY * np.sin(phase), -SPEED * times + bob, 0.4 + bob])
    trend = np.column_stack([0 * times, -SPEED * times, 0 * times])
    return path, trend


def test_the_track_follows_the_travel_not_the_sway() -> None:
    times = np.arange(0.0, 4.4, 1 / 120)
    path, trend = _walk(times)
    track = CameraTrack(times, path, reference=np.array([0.0, 0.0, 0.4]))
    shift = np.array([track.offset(t) for t in times])
    assert np.all(shift[:, 2] == 0.0), "the height is kept (the rest lookat's)"
    error = shift - trend
    inside = (times > 2 * SMOOTHING) & (times < times[-1] - 2 * SMOOTHING)
    assert np.abs(error[inside, 0]).max() < 0.05 * SWAY, "the sideways rock shakes the camera"
    assert np.abs(error[inside, 1]).max() < 0.05 * 0.01, "the bob's speed changes shake the camera"
    assert np.abs(error[:, :2]).max() < 0.5 * SWAY, "near the ends the camera leaves the walk"
    assert np.linalg.norm(error[-1]) < 0.5 * SWAY, "the camera lags behind at the end"
    travel = shift[-1] - shift[0]
    assert abs(travel[1] + SPEED * times[-1]) < 0.5 * SWAY and abs(travel[0]) < 0.5 * SWAY
    # a constant velocity (any direction, irregular times) passes exactly, ends included; the reference is r₀
    irregular = np.cumsum(np.random.default_rng(1).uniform(0.005, 0.05, 200))
    line = np.outer(irregular, [0.2, -0.3, 0.05]) + [1.0, 2.0, 0.5]
    straight = CameraTrack(irregular, line, reference=np.array([1.0, 2.0, 0.0]))
    for t, point in zip(irregular, line, strict=True):
        assert np.allclose(straight.offset(t), (point - [1.0, 2.0, 0.0]) * [1, 1, 0], atol=1e-9)
    assert np.allclose(straight.offset(irregular[-1] + 5.0), straight.offset(irregular[-1]))  # clamped
    single = CameraTrack(np.array([0.0]), np.array([[0.1, 0.2, 0.3]]), reference=np.zeros(3))
    assert np.allclose(single.offset(3.0), [0.1, 0.2, 0.0])


def test_the_camera_tracks_a_clip_that_moves_its_root_and_stays_for_one_that_does_not() -> None:
    character = load_character(default_bundle(), verbose=False)
    model = character.model
    up = upright_turn(character.rig.vertices)[0]
    rest = model.body_pos[root_body(model)].copy()  # world frame; a clip's root is in the bundle's: up.T · rest
    times = np.arange(31) / 15.0
    qpos = np.tile(model.key_qpos[0], (31, 1))
    sway = np.outer(np.sin(2 * np.pi * times / STRIDE), [0.5 * MOVES * character.size(), 0.0, 0.0])
    in_place = clip_from_poses(model, times, qpos, root=up.T @ rest + sway)
    assert clip_track(in_place, up, rest, character.size()) is None  # rocking, not going anywhere: fixed
    assert clip_track(in_place, up, rest, character.size(), "track") is not None
    walking = clip_from_poses(model, times, qpos, root=up.T @ rest + sway + np.outer(times, [0.3, 0.0, 0.0]))
    assert clip_track(walking, up, rest, character.size()) is not None
    assert clip_track(walking, up, rest, character.size(), "fixed") is None
    assert clip_track(clip_from_poses(model, times, qpos), up, rest, character.size(), "track") is None  # no root


def _coverage(folder: Path) -> np.ndarray:
    """The fraction of each frame's pixels that are the character (not the blue-grey backdrop)."""
    from PIL import Image

    return np.array([skin_mask(np.asarray(Image.open(f).convert("RGB"))).mean() for f in sorted(folder.glob("*.jpg"))])


@needs_motion
def test_a_rendered_walk_stays_in_the_picture(tmp_path: Path) -> None:
    """The CMU walk comes 1.5 m (a character size) towards the camera: tracked, the critter covers the same part
    of every frame; with ``--camera fixed`` it grows until it fills the picture (issue #22)."""
    clip = tmp_path / "walk.csv"
    assert main(["retarget", str(WALK), "-o", str(clip), "--fps", "30", "--quiet"]) == 0
    render = ["render", "--clip", str(clip), "--no-progress", "-o"]
    assert main([*render, str(tmp_path / "tracked")]) == 0  # the default: the clip moves its root
    assert main([*render, str(tmp_path / "fixed"), "--camera", "fixed"]) == 0
    tracked, fixed = _coverage(tmp_path / "tracked"), _coverage(tmp_path / "fixed")
    assert tracked.size == fixed.size > 60  # the whole clip, 4.4 s at 15 fps
    assert np.isclose(tracked[0], fixed[0], rtol=0.05)  # both start framed as at rest
    assert 0.08 < tracked.min() and tracked.max() < 1.15 * tracked.min(), f"tracked coverage {tracked.round(3)}"
    assert fixed[-1] > 4 * fixed[0], f"fixed coverage {fixed.round(3)}"


def test_camera_goes_with_a_clip(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["render", "--demo", "--camera", "track", "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--camera goes with --clip" in err
    assert not (tmp_path / "x").exists()
    assert main(["view", "--camera", "fixed"]) == 2  # before it looks for a display
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--camera goes with --clip" in err
