"""Robots on screen: ``kinrig render ROBOT.xml`` draws the robot's own geoms and meshes (offscreen, real EGL),
posed by a clip of its own joints; the staging (floor, light, fallback geoms) and the demo clip."""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from PIL import Image
from test_bvh import WALK

from kinrig.cli import main
from kinrig.core.rotations import quat_multiply
from kinrig.io.clip import Clip, clip_from_poses, read_clip
from kinrig.render.offscreen import Offscreen, render_robot_clip
from kinrig.scene.character import is_robot_file, load_scene
from kinrig.scene.robot import DEMO_PERIOD, FLOOR, RobotScene, demo_clip, drawn_geoms, load_robot_scene

ROBOTS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robots"
PATHS = {
    "op3": ROBOTS / "op3" / "op3.xml",
    "toddlerbot": ROBOTS / "toddlerbot" / "toddy_mocap.xml",
    "gym_humanoid": ROBOTS / "gym_humanoid" / "humanoid.xml",
}
pytestmark = pytest.mark.skipif(not PATHS["gym_humanoid"].exists(), reason="shared robot models not present")
#: A pixel shows something when a channel differs from the empty scene's by more than this (JPEG noise: ~10).
THRESHOLD = 20


@pytest.fixture(autouse=True)
def _egl(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))


def two_frame_clip(scene: RobotScene) -> Clip:
    """Two frames 1/15 s apart: the demo's pose at t = 0 and half a period later (every hinge moved)."""
    demo = demo_clip(scene)
    half = int(round(DEMO_PERIOD / 2 * 15))
    rows = demo.qpos[[0, half]]
    return clip_from_poses(scene.model, [0.0, 1.0 / 15.0], rows, dofs=demo.dofs, character=scene.source, fps=15.0)


def empty_frame(scene: RobotScene, folder: Path) -> np.ndarray:
    """The same scene with the robot's drawn geoms made transparent: floor and sky only."""
    model = scene.model
    drawn = drawn_geoms(model)
    saved, matid = model.geom_rgba.copy(), model.geom_matid.copy()
    model.geom_rgba[drawn, 3] = 0.0
    model.geom_matid[drawn] = -1
    try:
        clip = clip_from_poses(model, [0.0], scene.robot.posture[None], dofs=[], fps=15.0)
        render_robot_clip(scene, clip, folder, show_progress=False)
    finally:
        model.geom_rgba[:] = saved
        model.geom_matid[:] = matid
    return np.asarray(Image.open(folder / "000.jpg"), dtype=np.int16)


def robot_pixels(
    scene: RobotScene, qpos: np.ndarray, camera: mujoco.MjvCamera | None = None, size: tuple[int, int] = (800, 600)
) -> np.ndarray:
    """(height, width) bool: where MuJoCo's segmentation rendering puts the robot's geoms in pose ``qpos`` seen
    by ``camera`` (default: the scene's, as the renderer uses it)."""
    model = scene.model
    data = scene.new_data()
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    width, height = size
    offscreen = Offscreen(model, width, height)
    try:
        offscreen.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        offscreen.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        offscreen.draw(data, camera or scene.camera(width / height), mujoco.MjrRect(0, 0, width, height))
        rgb = offscreen.read().astype(np.int64)
        ngeom = offscreen.scene.ngeom
        objects = np.array([(g.objtype, g.objid) for g in offscreen.scene.geoms[:ngeom]] + [(-1, -1)])
    finally:
        offscreen.close()
    segment = rgb[..., 0] + 256 * rgb[..., 1] + 65536 * rgb[..., 2] - 1  # the scene geom's index; -1: none
    found = objects[np.where((segment >= 0) & (segment < ngeom), segment, ngeom)]
    return (found[..., 0] == mujoco.mjtObj.mjOBJ_GEOM) & np.isin(found[..., 1], drawn_geoms(model))


@pytest.mark.parametrize("name", sorted(PATHS))
def test_render_draws_the_robot_moving_and_in_frame(name: str, tmp_path: Path) -> None:
    path = PATHS[name]
    scene = load_robot_scene(path)
    clip = two_frame_clip(scene)
    clip.write(tmp_path / "clip.csv")
    assert read_clip(tmp_path / "clip.csv", scene.model).dofs == clip.dofs  # the robot's own joint names
    argv = ["render", str(path), "--clip", str(tmp_path / "clip.csv"), "-o", str(tmp_path / "f"), "--no-progress"]
    assert main(argv) == 0
    empty = empty_frame(scene, tmp_path / "empty")
    masks = [robot_pixels(scene, qpos) for qpos in scene.poses(clip)]
    height, width = masks[0].shape
    for k, mask in enumerate(masks):
        assert mask.mean() > 0.02, f"{name}: the robot covers {mask.mean():.3%} of the frame"
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        # in frame: clear of every edge, and tall (the camera frames the robot's height)
        assert rows[0] > 5 and rows[-1] < height - 6 and cols[0] > 5 and cols[-1] < width - 6, name
        assert rows[-1] - rows[0] > 0.5 * height, name
        # the JPEG shows it: where the robot is, the frame differs from the empty scene
        frame = np.asarray(Image.open(tmp_path / "f" / f"{k:03d}.jpg"), dtype=np.int16)
        changed = np.abs(frame - empty).max(axis=2) > THRESHOLD
        assert changed[mask].mean() > 0.6, f"{name}: frame {k} shows {changed[mask].mean():.1%} of the robot"
    moved = (masks[0] ^ masks[1]).sum() / (masks[0] | masks[1]).sum()
    assert moved > 0.1, f"{name}: only {moved:.1%} of the silhouette changed between the two frames"


def test_staging_adds_a_floor_under_the_feet_and_draws_bodies_without_visual_geoms() -> None:
    scene = load_robot_scene(PATHS["op3"])  # no floor, no visual geoms on its torso and thighs
    model = scene.model
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR)
    assert floor >= 0 and model.geom_pos[floor, 2] == pytest.approx(scene.low[2])
    drawn_bodies = set(model.geom_bodyid[drawn_geoms(model)].tolist())
    assert set(range(1, model.nbody)) <= drawn_bodies  # every body is drawn (the torso by its collision meshes)
    gym = load_robot_scene(PATHS["gym_humanoid"])  # has its own floor and light: nothing added
    assert mujoco.mj_name2id(gym.model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR) < 0
    assert gym.model.nlight == 1


@pytest.mark.parametrize("name", sorted(PATHS))
def test_the_demo_clip_moves_every_named_hinge_inside_its_range(name: str) -> None:
    scene = load_robot_scene(PATHS[name])
    clip = demo_clip(scene)
    hinges = {j.name: j for j in scene.robot.joints}
    assert len(clip.dofs) == len(hinges)
    for column, dof in enumerate(clip.dofs):
        angles = clip.qpos[:, clip.addresses[column]]
        assert np.ptp(angles) > np.radians(5.0), dof
        limits = hinges[dof].range
        if limits is not None:
            assert limits[0] <= angles.min() and angles.max() <= limits[1], dof


def test_the_loader_tells_robots_from_kinrig_models(tmp_path: Path) -> None:
    assert is_robot_file(PATHS["op3"])
    assert not is_robot_file(Path(__file__).resolve().parents[1] / "models" / "critter.xml")
    assert isinstance(load_scene(PATHS["gym_humanoid"]), RobotScene)
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body><geom size='x'/></body></worldbody></mujoco>")
    assert is_robot_file(broken)


def test_render_of_a_broken_robot_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    broken = tmp_path / "robot.xml"
    broken.write_text("<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1' bogus='1'/></body>")
    assert main(["render", str(broken), "--demo", "-o", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(broken) in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="needs ffmpeg")
def test_render_writes_the_movie_alone_with_an_mp4_output(tmp_path: Path) -> None:
    movie = tmp_path / "demo.mp4"
    clip = two_frame_clip(load_robot_scene(PATHS["gym_humanoid"]))
    clip.write(tmp_path / "c.csv")
    argv = ["render", str(PATHS["gym_humanoid"]), "--clip", str(tmp_path / "c.csv"), "-o", str(movie)]
    assert main([*argv, "--no-progress"]) == 0
    assert movie.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.csv", "demo.mp4"]  # no frames left behind


def test_render_demo_writes_its_clip_which_export_then_finds_the_robot_by(tmp_path: Path) -> None:
    path = PATHS["gym_humanoid"]
    clip_path, frames = tmp_path / "demo.csv", tmp_path / "frames"
    assert main(["render", str(path), "--demo", "--clip", str(clip_path), "-o", str(frames), "--no-progress"]) == 0
    scene = load_robot_scene(path)
    clip = read_clip(clip_path, scene.model)
    assert len(list(frames.glob("*.jpg"))) == clip.num_frames == 91
    assert set(clip.dofs) == {j.name for j in scene.robot.joints}
    # the clip names its robot: export finds it without being told
    assert main(["export", "--clip", str(clip_path), "-o", str(tmp_path / "demo.glb")]) == 0
    assert (tmp_path / "demo.glb").read_bytes()[:4] == b"glTF"


@pytest.mark.parametrize("command", ["render", "export"])
def test_a_broken_robot_file_is_one_line_and_nothing_is_written(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = PATHS["gym_humanoid"].read_text()
    for k, broken in enumerate([text[: len(text) // 2], text.replace('type="hinge"', 'type="hinge" bogus="1"', 1)]):
        path = tmp_path / f"broken{k}.xml"
        path.write_text(broken)
        out = tmp_path / ("out" if command == "render" else "out.glb")
        argv = [command, str(path), "-o", str(out)] + (["--demo", "--no-progress"] if command == "render" else [])
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0], err
        assert not out.exists()


def test_render_turns_the_free_root_as_the_clip_says(tmp_path: Path) -> None:
    """A clip whose ``root_rx/ry/rz`` turn OP3 by 90° about up: the frame shows the turned robot, and nothing
    where only the unturned one would be."""
    scene = load_robot_scene(PATHS["op3"])
    address = scene.free_address
    assert address is not None
    quarter = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    turned = quat_multiply(quarter, scene.robot.posture[address + 3 : address + 7])
    clip = clip_from_poses(scene.model, [0.0], scene.robot.posture[None], dofs=[], fps=15.0, root_quats=turned[None])
    clip.write(tmp_path / "turn.csv")
    assert "root_rz" in (tmp_path / "turn.csv").read_text()
    argv = ["render", str(PATHS["op3"]), "--clip", str(tmp_path / "turn.csv"), "-o", str(tmp_path / "f")]
    assert main([*argv, "--no-progress"]) == 0
    frame = np.asarray(Image.open(tmp_path / "f" / "000.jpg"), dtype=np.int16)
    changed = np.abs(frame - empty_frame(scene, tmp_path / "empty")).max(axis=2) > THRESHOLD
    (pose,) = scene.poses(read_clip(tmp_path / "turn.csv", scene.model))
    shown, unturned = robot_pixels(scene, pose), robot_pixels(scene, scene.robot.posture)
    assert changed[shown].mean() > 0.6
    only_unturned = unturned & ~shown
    assert only_unturned.sum() > 0.01 * only_unturned.size  # the turn changes the silhouette
    assert changed[only_unturned].mean() < 0.1


def figure_pixels(frame: np.ndarray) -> np.ndarray:
    """(height, width) bool: the stick figure's blue (:class:`kinrig.render.offscreen.StickFigure`)."""
    frame = frame.astype(np.int16)
    return (frame[..., 2] > 150) & (frame[..., 2] - frame[..., 0] > 80)


@pytest.mark.skipif(not WALK.exists(), reason="the shared CMU walk is not present")
def test_render_draws_the_capture_beside_a_retargeted_robot(tmp_path: Path) -> None:
    """``render ROBOT.xml --clip WALK.csv --side-by-side-source WALK.bvh``: the capture's skeleton stands to the
    robot's right on screen in every frame, both in frame, and moves with the capture."""
    clip = tmp_path / "walk.csv"
    op3 = str(PATHS["op3"])
    assert main(["retarget", str(WALK), op3, "-o", str(clip), "--frames", "0:240", "--quiet"]) == 0
    argv = ["render", op3, "--clip", str(clip), "--no-progress", "--side-by-side-source", str(WALK)]
    assert main([*argv, "-o", str(tmp_path / "f")]) == 0
    frames = [np.asarray(Image.open(path)) for path in sorted((tmp_path / "f").glob("*.jpg"))]
    assert len(frames) == 30
    figures = []
    for frame in frames:
        figure = figure_pixels(frame)
        assert figure.mean() > 0.002
        rows, cols = np.flatnonzero(figure.any(axis=1)), np.flatnonzero(figure.any(axis=0))
        assert rows[0] > 5 and rows[-1] < frame.shape[0] - 6 and cols[-1] < frame.shape[1] - 6
        assert cols[0] > frame.shape[1] / 2  # right of the centre: the robot is left of it
        figures.append(figure)
    assert (figures[0] ^ figures[-1]).sum() > 0.2 * figures[0].sum()  # the capture moves
    plain = tmp_path / "plain"
    assert main(["render", op3, "--clip", str(clip), "--no-progress", "-o", str(plain)]) == 0
    assert figure_pixels(np.asarray(Image.open(plain / "000.jpg"))).mean() < 1e-4  # the robot has no such blue
