"""Clips: the CSV format read, written, resampled and checked against a real model (kinrig.io.clip)."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import ROOT as REPO_ROOT
from conftest import random_poses

from kinrig.core.errors import InputError, KinrigError
from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_qpos
from kinrig.core.rotations import euler_to_quat
from kinrig.io.bundle import load_bundle, write_bundle
from kinrig.io.clip import (
    ROOT_ORDER,
    ClipRecorder,
    clip_character,
    clip_from_poses,
    read_clip,
    rig_dofs,
    root_body,
    root_euler_angles,
)
from kinrig.io.paths import default_bundle

HARDWARE = REPO_ROOT / "hardware"


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return build_model(load_bundle(default_bundle()), mesh=False)


def test_a_written_clip_reads_back_with_its_header_and_root(model: mujoco.MjModel, tmp_path: Path) -> None:
    poses = random_poses(model, 20)
    times = np.arange(20) / 15.0
    root = np.random.default_rng(1).normal(size=(20, 3))
    clip = clip_from_poses(
        model, times, poses, root=root, character="somewhere/skin.config", fps=15, metadata=["retarget: ok", ""]
    )
    path = tmp_path / "c.csv"
    clip.write(path)
    assert not [p for p in tmp_path.iterdir() if p != path]  # no temporary file left beside it
    back = read_clip(path, model)
    assert back.character == "somewhere/skin.config" and back.fps == 15.0
    assert back.metadata == ("retarget: ok", "")
    assert back.dofs == clip.dofs and len(back.dofs) == model.nq
    np.testing.assert_allclose(back.times, times, atol=1e-6)
    np.testing.assert_allclose(back.qpos, poses, atol=math.radians(1e-6))
    assert back.root is not None
    np.testing.assert_allclose(back.root, root, rtol=1e-8, atol=1e-9)
    header = [line for line in path.read_text().splitlines() if not line.startswith("#")][0]
    assert header.startswith("t,root_tx,root_ty,root_tz,joint_0_x,joint_0_y,joint_0_z,")


def test_the_puppet_pose_csv_is_a_clip(model: mujoco.MjModel) -> None:
    clip = read_clip(HARDWARE / "critter_wave.csv", model)
    index = RigIndex.from_model(model)
    address = index.qpos[17, 2]  # joint_17_z
    assert clip.dofs[0] == "joint_17_z" and clip.addresses[0] == address
    assert clip.fps is None and clip.root is None and clip.metadata  # its comment lines are kept
    untouched = np.setdiff1d(np.arange(model.nq), clip.addresses)
    np.testing.assert_array_equal(clip.qpos[:, untouched], np.tile(rest_qpos(model)[untouched], (clip.num_frames, 1)))
    middle = 0.5 * (clip.times[0] + clip.times[1])
    assert math.isclose(clip.at(middle)[address], clip.qpos[:2, address].mean())
    assert np.array_equal(clip.at(clip.times[-1] + 5.0), clip.qpos[-1])  # clamped


def test_a_hinge_may_be_named_by_its_own_name(model: mujoco.MjModel, tmp_path: Path) -> None:
    path = tmp_path / "named.csv"
    path.write_text("t,upper_arm_L_y\n0,10\n1,20\n")
    clip = read_clip(path, model)
    index = RigIndex.from_model(model)
    assert clip.addresses[0] == index.qpos[12, 1]
    assert math.isclose(math.degrees(clip.qpos[1, index.qpos[12, 1]]), 20.0)


@pytest.mark.parametrize(
    ("text", "needle", "line"),
    [
        ("# kinrig clip 1\nt,joint_17_z\n0,1\n0,2\n", "does not increase", 4),
        ("t,joint_17_z\n0,1\n0.5,1\n0.4,2\n", "does not increase", 4),
        ("# c\nt,joint_99_z\n0,1\n", "joint_99_z", 2),
        ("t,joint_17_z,joint_17_z\n0,1,1\n", "appears twice", 1),
        ("t,root_tx,joint_17_z\n0,1,1\n", "root travel needs", 1),
        ("t,root_rx,root_rz,joint_17_z\n0,1,1,1\n", "orientation needs all of root_rx, root_ry, root_rz", 1),
        ("t,joint_17_z\n0,abc\n", "'abc' is not a number", 2),
        ("t,joint_17_z\n0,nan\n", "joint_17_z must be finite", 2),
        ("t,joint_17_z\n0,1\n1,inf\n", "must be finite", 3),
        ("t,joint_17_z\n0,1,2\n", "expected 2 values, got 3", 2),
        ("t,joint_17_z\n0,10\n1,100.5\n", "joint_17_z = 100.5° is outside the joint's limits [-60, 100]", 3),
        ("t,joint_13_z\n0,-0.5\n", "outside the joint's limits", 2),
        ("time,joint_17_z\n", "first column must be 't'", 1),
        ("# fps: fast\nt,joint_17_z\n0,1\n", "fps 'fast' is not a number", 1),
        ("# fps: 0\nt,joint_17_z\n0,1\n", "fps must be > 0", 1),
        ("t,joint_17_z\n", "no poses after the header", 1),
        ("# only a comment\n\n", "empty clip", None),
    ],
)
def test_bad_clips_are_located(model: mujoco.MjModel, tmp_path: Path, text: str, needle: str, line: int) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=needle.replace("[", r"\[").replace("]", r"\]")) as info:
        read_clip(path, model)
    assert info.value.line == line
    assert str(info.value).startswith(f"{path}:{line}: " if line else f"{path}: ")


def test_missing_clip_is_one_input_error(model: mujoco.MjModel, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="clip not found"):
        read_clip(tmp_path / "none.csv", model)
    with pytest.raises(InputError, match="directory"):
        read_clip(tmp_path, model)


def test_angles_at_a_limit_survive_the_rounding_of_writing(model: mujoco.MjModel, tmp_path: Path) -> None:
    index = RigIndex.from_model(model)
    pose = rest_qpos(model)
    address = index.qpos[17, 2]
    joint = int(np.flatnonzero(model.jnt_qposadr == address)[0])
    pose[address] = model.jnt_range[joint, 1] + 1e-12  # IK's clip leaves values like this
    clip = clip_from_poses(model, [0.0, 1.0], np.stack([pose, pose]))
    clip.write(tmp_path / "edge.csv")
    assert read_clip(tmp_path / "edge.csv", model).num_frames == 2


def test_resampling_keeps_the_motion(model: mujoco.MjModel) -> None:
    poses = random_poses(model, 5, seed=3)
    clip = clip_from_poses(model, [0.0, 0.3, 1.0, 1.1, 2.05], poses, root=np.arange(15.0).reshape(5, 3))
    fixed = clip.resample(15)
    assert fixed.fps == 15.0 and fixed.num_frames == 31  # 0 .. 2.0 s; 2.05 falls between frames
    np.testing.assert_allclose(np.diff(fixed.times), 1 / 15)
    for k in (0, 7, 16, 30):
        np.testing.assert_allclose(fixed.qpos[k], clip.at(fixed.times[k]))
        root = clip.root_at(fixed.times[k])
        assert fixed.root is not None and root is not None
        np.testing.assert_allclose(fixed.root[k], root)
    np.testing.assert_allclose(fixed.qpos[0], poses[0])
    with pytest.raises(KinrigError, match="fps"):
        clip.resample(0)


def test_a_clip_read_back_on_its_grid_keeps_its_frames(model: mujoco.MjModel, tmp_path: Path) -> None:
    poses = random_poses(model, 16, seed=6)
    clip_from_poses(model, np.arange(16) / 15.0, poses, fps=15).write(tmp_path / "g.csv")
    back = read_clip(tmp_path / "g.csv", model)  # times rounded to 1e-6 s
    again = back.resample(15)
    np.testing.assert_array_equal(again.qpos, back.qpos)  # no interpolation over the rounding
    np.testing.assert_allclose(again.times, np.arange(16) / 15.0, rtol=0, atol=1e-15)


def test_the_recorder_keeps_poses_in_time_order(model: mujoco.MjModel) -> None:
    recorder = ClipRecorder(model, capacity=4)
    poses = random_poses(model, 10, seed=4)
    for k, pose in enumerate(poses):
        assert recorder.append(100.0 + 0.1 * k, pose)
    assert not recorder.append(100.0, poses[0])  # not after the last time: skipped
    assert len(recorder) == 10
    clip = recorder.clip()
    np.testing.assert_allclose(clip.times, 0.1 * np.arange(10), atol=1e-12)
    np.testing.assert_array_equal(clip.qpos, poses)
    assert clip.root is None
    assert recorder.clip(fps=20).num_frames == 19
    recorder.clear()
    with pytest.raises(KinrigError, match="nothing recorded"):
        recorder.clip()


def test_apply_writes_the_pose_and_moves_the_root(model: mujoco.MjModel) -> None:
    model = build_model(load_bundle(default_bundle()), mesh=False)  # apply changes body_pos: our own copy
    poses = random_poses(model, 2, seed=5)
    root = np.array([[0.0, 0.0, 0.5], [0.3, -0.2, 0.6]])
    clip = clip_from_poses(model, [0.0, 1.0], poses, root=root)
    data = mujoco.MjData(model)
    up = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    clip.apply(data, 1, model, up=up)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_array_equal(data.qpos, poses[1])
    np.testing.assert_allclose(data.xpos[root_body(model)], up @ root[1])
    assert root_body(model) == RigIndex.from_model(model).body[0]
    clip.apply_at(data, 0.25, model)  # a quarter of the way, no turn
    np.testing.assert_allclose(data.qpos, 0.75 * poses[0] + 0.25 * poses[1])
    np.testing.assert_allclose(model.body_pos[root_body(model)], 0.75 * root[0] + 0.25 * root[1])


def test_clips_from_poses_are_checked(model: mujoco.MjModel) -> None:
    pose = rest_qpos(model)
    with pytest.raises(KinrigError, match="increase"):
        clip_from_poses(model, [0.0, 0.0], np.stack([pose, pose]))
    with pytest.raises(KinrigError, match="finite"):
        clip_from_poses(model, [0.0], np.full((1, model.nq), np.nan))
    with pytest.raises(KinrigError, match="read back"):
        clip_from_poses(model, [0.0], pose[None], metadata=["fps: 3"])
    names, addresses = rig_dofs(model)
    assert len(names) == model.nq and sorted(addresses.tolist()) == list(range(model.nq))


SHORT_SCRIPT = """seconds = 1
[[move]]
handle = 0
motion = "reach"
offset = [0.0, -0.1, 0.15]
"""


def frames_of(directory: Path) -> list[np.ndarray]:
    from PIL import Image

    return [np.asarray(Image.open(p), dtype=np.float64) for p in sorted(directory.glob("[0-9][0-9][0-9].jpg"))]


def test_render_writes_the_clip_of_its_script_and_renders_it_back(tmp_path: Path) -> None:
    """``render --script S --clip C`` then ``render --clip C``: the same 15 poses, so the same pictures."""
    from kinrig.cli import main

    script = tmp_path / "s.toml"
    script.write_text(SHORT_SCRIPT)
    clip_path = tmp_path / "c.csv"
    assert (
        main(["render", "--script", str(script), "--clip", str(clip_path), "-o", str(tmp_path / "a"), "--no-progress"])
        == 0
    )
    clip = read_clip(clip_path, model := build_model(load_bundle(default_bundle()), mesh=False))
    assert clip.num_frames == 15 and clip.fps == 15.0 and clip.character == "critter"
    assert clip.metadata == (f"made by: kinrig render --script {script}",)
    hand = RigIndex.from_model(model).qpos[12:14].ravel()  # the left arm moved
    assert np.abs(clip.qpos[-1, hand] - clip.qpos[0, hand]).max() > 0.05
    assert main(["render", "--clip", str(clip_path), "-o", str(tmp_path / "b"), "--no-progress"]) == 0
    scripted, played = frames_of(tmp_path / "a"), frames_of(tmp_path / "b")
    assert len(scripted) == len(played) == 15
    for a, b in zip(scripted, played, strict=True):
        assert np.abs(a - b).mean() < 1.0  # JPEG noise and the targets (on the target vs on the handle)
    # and the motion shows (the arm alone: with the critter's stiff trunk the body stays put)
    assert np.abs(played[0] - played[-1]).mean() > 0.5


def test_render_plays_the_root_travel_and_refuses_long_clips(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from kinrig.cli import main

    model = build_model(load_bundle(default_bundle()), mesh=False)
    rest = rest_qpos(model)
    root = load_bundle(default_bundle()).rest_translations[0]
    travel = root + np.outer([0.0, 1.0], [0.3, 0.0, 0.0])  # 0.3 m to the right (+x) over the clip
    clip = clip_from_poses(model, [0.0, 1.0], np.stack([rest, rest]), root=travel)
    clip.write(tmp_path / "walk.csv")
    render = ["render", "--clip", str(tmp_path / "walk.csv"), "--no-progress", "-o"]
    assert main([*render, str(tmp_path / "w"), "--camera", "fixed"]) == 0
    images = frames_of(tmp_path / "w")
    assert len(images) == 16  # 0 .. 1 s at 15 fps

    def centre_x(image: np.ndarray) -> float:
        mask = image[..., 0] - image[..., 2] > 25  # the tan skin against the blue-grey backdrop
        return float(np.argwhere(mask)[:, 1].mean())

    assert centre_x(images[-1]) - centre_x(images[0]) > 40  # pixels: the character moved right
    assert main([*render, str(tmp_path / "t")]) == 0  # the default camera follows a steady travel exactly
    tracked = frames_of(tmp_path / "t")
    assert abs(centre_x(tracked[-1]) - centre_x(tracked[0])) < 1.0 and np.allclose(tracked[0], images[0], atol=8)
    long = clip_from_poses(model, [0.0, 41.0], np.stack([rest, rest]))
    long.write(tmp_path / "long.csv")
    assert main(["render", "--clip", str(tmp_path / "long.csv"), "-o", str(tmp_path / "l"), "--no-progress"]) == 2
    assert "616 frames at 15 fps" in capsys.readouterr().err
    assert main(["render", "-o", str(tmp_path / "n")]) == 2
    assert "give --script FILE.toml, --demo or --clip CLIP" in capsys.readouterr().err


def test_a_clip_names_the_bundled_character_critter(
    model: mujoco.MjModel, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """However the bundled character is reached (its skin.config, its folder, through the checkout's links or the
    puppet config's ``../data``, relative), its clips say ``critter``: an absolute path would point nowhere on
    another machine or in another venv. Reading back finds the bundled character again."""
    monkeypatch.chdir(REPO_ROOT)
    ways: list[str | Path] = [default_bundle(), default_bundle().parent, HARDWARE / "../data/critter/skin.config"]
    ways += [Path("data/critter/skin.config"), Path("data/critter"), "critter"]
    path = tmp_path / "c.csv"
    for way in ways:
        clip_from_poses(model, [0.0, 0.5], random_poses(model, 2), character=way).write(path)
        assert path.read_text().splitlines()[1] == "# character: critter", way
        assert read_clip(path, model).character == "critter"
        assert clip_character(path) == default_bundle()


def test_a_clip_names_another_bundle_by_the_path_given(
    model: mujoco.MjModel, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another bundle keeps the path it was given by, relative stays relative (``render`` used to write it
    resolved); ``clip_character`` finds it from there. An older clip naming an absolute path still works if the
    bundle is there; one naming a bundle that is gone names none."""
    write_bundle(load_bundle(default_bundle()), tmp_path / "other")
    (tmp_path / "s.toml").write_text(SHORT_SCRIPT)
    monkeypatch.chdir(tmp_path)
    from kinrig.cli import main

    args = ["render", "other/skin.config", "--script", "s.toml", "--clip", "c.csv", "-o", "a", "--no-progress"]
    assert main(args) == 0
    assert Path("c.csv").read_text().splitlines()[1] == "# character: other/skin.config"
    assert clip_character("c.csv") == Path("other/skin.config")
    old = Path("old.csv")
    for named, found in [(tmp_path / "other" / "skin.config", tmp_path / "other" / "skin.config"), ("gone", None)]:
        old.write_text(f"# kinrig clip 1\n# character: {named}\nt,joint_0_x\n0,0\n")
        assert clip_character(old) == found
    Path("critter").write_text("")  # a file of that name is not the bundled character
    assert clip_from_poses(model, [0.0], random_poses(model, 1), character="critter").character == "./critter"


def test_a_free_roots_orientation_is_written_continuous() -> None:
    """``root_rx/ry/rz`` of a root that spins twice about up while rocking: the Euler angles (xyz) are the
    rotations given, and no row steps by more than the motion does, also where the heading passes ±180°."""
    t = np.linspace(0.0, 4 * np.pi, 200)
    given = np.stack([0.3 * np.sin(t), 0.2 * np.cos(t), t], axis=1)
    angles = root_euler_angles(euler_to_quat(given, ROOT_ORDER))
    np.testing.assert_allclose(angles, given, atol=1e-12)
    assert np.abs(np.diff(angles, axis=0)).max() < 0.07
