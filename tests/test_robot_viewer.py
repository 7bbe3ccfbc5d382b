"""``kinrig view ROBOT.xml --clip CLIP`` under Xvfb (the harness of tests/test_viewer.py): the window shows the
robot (its pixels, read from the screen, where an offscreen render of the same camera and pose puts it), the clip
plays, pauses and steps, and the robot moves on screen with it."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_robot_render import PATHS, robot_pixels
from test_viewer import App, display  # noqa: F401  (the Xvfb fixture)

from kinrig.io.clip import Clip, clip_from_poses
from kinrig.render.offscreen import Offscreen
from kinrig.scene.robot import RobotScene, demo_clip, drawn_geoms, load_robot_scene

pytestmark = pytest.mark.skipif(not PATHS["gym_humanoid"].exists(), reason="shared robot models not present")
#: A pixel shows something when a channel differs by more than this (0–255; screenshots are lossless PNG).
THRESHOLD = 12
#: toddlerbot (638,000 mesh faces) draws at about a frame a second in the window under llvmpipe: the renderer's
#: tests show it; here the dark, partly collision-drawn op3 and the capsule humanoid.
ROBOTS = ("gym_humanoid", "op3")


def four_frame_clip(scene: RobotScene, path: Path) -> Clip:
    """The demo's poses at 0, 0.75, 1.5 and 2.25 s, one a second (slow enough to pause on a known frame)."""
    demo = demo_clip(scene)
    clip = clip_from_poses(
        scene.model, [0.0, 1.0, 2.0, 3.0], demo.qpos[[0, 11, 22, 34]], dofs=demo.dofs, character=scene.source
    )
    clip.write(path)
    return clip


def robot_on_view(scene: RobotScene, qpos: list[float], state: dict) -> np.ndarray:
    """Where the robot is in the viewer's view (its camera, its size) by offscreen renders: its geoms
    (segmentation) and whatever else it changes (its reflection in a shiny floor)."""
    model = scene.model
    width, height = state["viewport"]
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = state["camera"]["lookat"]
    for key in ("distance", "azimuth", "elevation"):
        setattr(camera, key, state["camera"][key])
    data = scene.new_data()
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    segments = robot_pixels(scene, np.asarray(qpos), camera, (width, height))
    offscreen = Offscreen(model, width, height)
    offscreen.option = mujoco.MjvOption()
    frames = []
    drawn = drawn_geoms(model)
    saved = model.geom_rgba[drawn, 3].copy()
    try:
        for alpha in (saved, 0.0):
            model.geom_rgba[drawn, 3] = alpha
            offscreen.draw(data, camera, mujoco.MjrRect(0, 0, width, height))
            frames.append(offscreen.read().astype(np.int16))
    finally:
        model.geom_rgba[drawn, 3] = saved
        offscreen.close()
    return segments | differs(frames[0], frames[1])


def differs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).max(axis=2) > THRESHOLD


@pytest.mark.parametrize("name", ROBOTS)
def test_the_viewer_shows_the_robot_playing_its_clip(
    display: str,  # noqa: F811
    name: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))  # the offscreen renders, in this process
    scene = load_robot_scene(PATHS[name])
    clip = four_frame_clip(scene, tmp_path / "clip.csv")
    app = App(display, [str(PATHS[name]), "--clip", str(tmp_path / "clip.csv")], tmp_path / "app")
    start = app.wait_ready()
    assert start["robot"] == str(PATHS[name]) and start["clip"]["frames"] == 4
    playing = app.state_when(lambda s: s["clip"]["frame"] != start["clip"]["frame"])
    assert playing["clip"]["playing"], "the clip does not play"

    app.xdo("key", "--window", app.window, "Pause")
    paused = app.state_when(lambda s: not s["clip"]["playing"])
    assert not paused["clip"]["playing"]
    # two paused frames: what changed on screen between them is where the robot moved, as offscreen renders of
    # the same camera and poses put it (lighting differs between the window and offscreen: compare changes only)
    shots: list[np.ndarray] = []
    robots: list[np.ndarray] = []
    for step in range(2):
        # Keypad + steps to the next frame: on a frame exactly (paused between two, the first step lands on one)
        app.xdo("key", "--window", app.window, "KP_Add")
        frame = (paused["clip"]["frame"] + 1 + step) % 4

        def on_frame(s: dict, f: int = frame) -> bool:
            return bool(s["clip"]["frame"] == f and np.allclose(s["qpos"], clip.qpos[f]))

        state = app.state_when(on_frame)
        assert state["clip"]["frame"] == frame and np.allclose(state["qpos"], clip.qpos[frame], atol=1e-9)
        robots.append(robot_on_view(scene, state["qpos"], state))
        assert robots[-1].mean() > 0.01, f"{name}: offscreen the robot covers {robots[-1].mean():.2%}"
        moved = robots[0] ^ robots[-1]
        previous: list[np.ndarray] = []

        def settled(
            pixels: np.ndarray, m: np.ndarray = moved, first: bool = not shots, previous: list = previous
        ) -> bool:
            """The first shot once two in a row agree (the stepped pose drawn); the second once it shows the move."""
            if first:
                same = bool(previous) and not differs(pixels, previous[-1]).any()
                previous.append(pixels)
                return same
            return pixels.shape[:2] == m.shape and (differs(pixels, shots[0]) & m).sum() > 0.5 * m.sum()

        shots.append(app.screenshot(tmp_path / f"shot{step}.png", until=settled))
        assert shots[-1].shape[:2] == robots[-1].shape, "the window is not the viewport's size"
    changed = differs(shots[0], shots[1])
    union, moved = robots[0] | robots[1], robots[0] ^ robots[1]
    assert changed.mean() > 0.005, f"{name}: the robot did not move on screen"
    assert (changed & union).sum() > 0.9 * changed.sum(), f"{name}: pixels away from the robot changed"
    # and most of where the silhouette moved changed on screen (a dark part over the dark floor may not)
    assert (changed & moved).sum() > 0.5 * moved.sum(), f"{name}: the screen does not show the robot's move"
    status, _, err = app.quit()
    assert status == 0, err
