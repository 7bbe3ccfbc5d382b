"""Offscreen rendering (real EGL/OSMesa through Mesa), the mesh written into the model, animation scripts."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import course_config

from kinrig.core.errors import InputError, KinrigError
from kinrig.render.offscreen import FrameRenderer
from kinrig.scene.character import load_character
from kinrig.scene.display import TARGET_GROUP, SkinDisplay, mesh_world_vertices
from kinrig.scene.script import MAX_FRAMES, Move, load_script, parse_script
from kinrig.scene.session import Session
from kinrig.scene.stage import VERTEX_SLOTS


@pytest.fixture(scope="module")
def armadillo():
    return load_character(course_config("armadillo"), verbose=False)


@pytest.fixture(scope="module")
def renderer(armadillo):
    frames = FrameRenderer(armadillo)
    frames.offscreen.option.geomgroup[TARGET_GROUP] = 0  # the mesh alone: its pixels are what we compare
    yield frames
    frames.close()


def skin_mask(image: np.ndarray) -> np.ndarray:
    """Pixels of the tan mesh (the backdrop is blue-grey: blue above red)."""
    rgb = image.astype(np.int16)
    return rgb[..., 0] - rgb[..., 2] > 25


def pose(armadillo, moves: dict[int, np.ndarray]):
    """Targets at rest except ``moves`` (handle index → offset), solved and skinned: (data, frame)."""
    session = Session(armadillo)
    data = session.new_data()
    targets = session.rest_targets()
    for handle, offset in moves.items():
        targets[handle] += offset
    return data, session.step(data, targets)


def test_display_skin_shows_exactly_the_written_vertices(armadillo) -> None:
    """The display path: vertices written into the skin are what MuJoCo's scene holds, with no upload."""
    model = armadillo.model
    skin = SkinDisplay(model)
    index = armadillo.index
    vertices, faces = mesh_world_vertices(model, index.mesh)
    assert np.abs(vertices - armadillo.vertices).max() < 1e-6  # the mesh geom, upright turn included
    assert np.array_equal(skin.faces, faces)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    option, camera, scene = mujoco.MjvOption(), mujoco.MjvCamera(), mujoco.MjvScene(model, 2000)
    rng = np.random.default_rng(3)
    for _ in range(2):  # twice: the scene follows every write, not only the first
        moved = armadillo.vertices + rng.normal(scale=0.05, size=armadillo.vertices.shape)
        skin.write(moved)
        mujoco.mjv_updateScene(model, data, option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
        start = int(model.skin_vertadr[skin.skin_id])
        shown = np.asarray(scene.skinvert).reshape(-1, 3)[start : start + skin.num_vertices]
        assert np.abs(shown - moved).max() < 1e-6
        assert np.abs(skin.world_vertices() - moved).max() < 1e-6
    drawn = [g for g in scene.geoms[: scene.ngeom] if g.type == mujoco.mjtGeom.mjGEOM_SKIN]
    assert len(drawn) == 1  # drawn once: the mesh geom is not
    skin.write(armadillo.vertices)
    with pytest.raises(ValueError, match="must be"):
        skin.write(moved[:10])


def test_rest_and_dragged_pose_render_differently_and_right_moves_right(armadillo, renderer) -> None:
    rest_data, rest = pose(armadillo, {})
    image_rest = renderer.frame(rest_data, [rest.positions], [""])
    assert image_rest.shape == (600, 800, 3)
    # handle 0 (joint 15, the hand on the right of the picture) moved 0.2 m to the right: +x in the view
    dragged_data, dragged = pose(armadillo, {0: np.array([0.2, 0.0, 0.0])})
    assert dragged.errors.max() < 1e-3
    image_dragged = renderer.frame(dragged_data, [dragged.positions], [""])
    assert np.abs(image_dragged.astype(int) - image_rest).sum(axis=2).astype(bool).sum() > 1000
    columns = np.arange(800)
    mask_rest, mask_dragged = skin_mask(image_rest), skin_mask(image_dragged)
    assert mask_rest.sum() > 20000
    right_edge = [columns[mask.any(axis=0)].max() for mask in (mask_rest, mask_dragged)]
    centroid = [(mask * columns).sum() / mask.sum() for mask in (mask_rest, mask_dragged)]
    assert right_edge[1] > right_edge[0] + 20, right_edge
    assert centroid[1] > centroid[0], centroid
    # and to the left: the mesh's pixels go left
    left_data, left = pose(armadillo, {0: np.array([-0.2, 0.0, 0.0])})
    mask_left = skin_mask(renderer.frame(left_data, [left.positions], [""]))
    assert (mask_left * columns).sum() / mask_left.sum() < centroid[0]


def test_render_command_writes_the_course_frames(tmp_path: Path) -> None:
    script = tmp_path / "anim.toml"
    script.write_text(
        "seconds = 0.4\n"
        '[[move]]\nhandle = 0\nmotion = "circle"\nradius = 0.05\nperiod = 0.4\n'
        '[[move]]\njoint = 19\nmotion = "reach"\noffset = [-0.05, -0.05, 0.05]\n'
        '[[move]]\nhandle = 2\nmotion = "wave"\namplitude = 0.03\nperiod = 0.2\naxis = "x"\n'
    )
    out = tmp_path / "frames"
    command = [sys.executable, "-m", "kinrig", "render", str(course_config("armadillo")), "--script", str(script)]
    command += ["-o", str(out), "--side-by-side"]
    mp4 = tmp_path / "anim.mp4"
    if shutil.which("ffmpeg"):
        command += ["--mp4", str(mp4)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "6/6" in result.stderr  # the progress bar
    from PIL import Image

    frames = sorted(out.iterdir())
    assert [f.name for f in frames] == [f"{k:03d}.jpg" for k in range(6)]
    first, last = (np.asarray(Image.open(f)) for f in (frames[0], frames[-1]))
    assert Image.open(frames[0]).format == "JPEG" and first.shape == (600, 1600, 3)
    assert skin_mask(first[:, :800]).sum() > 20000 and skin_mask(first[:, 800:]).sum() > 20000  # LBS | DQS
    assert np.abs(first.astype(int) - last).sum(axis=2).astype(bool).sum() > 500  # it moves
    if shutil.which("ffmpeg"):
        assert mp4.stat().st_size > 1000 and "anim.mp4" in result.stdout
    # a plain render is 800x600; a shorter one removes the stale frames of the longer one
    short = tmp_path / "short.toml"
    short.write_text('seconds = 0.2\n[[move]]\nhandle = 1\nmotion = "reach"\noffset = [0, 0, 0.05]\n')
    command = [sys.executable, "-m", "kinrig", "render", str(course_config("armadillo")), "--script", str(short)]
    result = subprocess.run(
        command + ["-o", str(out), "--skinning", "dqs", "--no-progress"], capture_output=True, text=True
    )
    assert result.returncode == 0
    assert [f.name for f in sorted(out.iterdir())] == ["000.jpg", "001.jpg", "002.jpg"]
    assert Image.open(out / "000.jpg").size == (800, 600)


def test_script_motions_follow_their_formulas() -> None:
    circle = Move(0, "circle", 1.0, 5.0, radius=0.1, plane=(0, 2), period=2.0)
    assert np.allclose(circle.displacement(0.5), 0.0) and np.allclose(circle.displacement(1.0), 0.0)
    for t in np.linspace(1.0, 5.0, 17):  # on the circle of radius r through the rest position
        d = circle.displacement(float(t))
        assert d[1] == 0.0 and np.isclose(np.hypot(d[0] + 0.1, d[2]), 0.1)
    assert np.allclose(circle.displacement(2.0), [-0.2, 0.0, 0.0])  # half a turn: across the circle
    reach = Move(1, "reach", 0.0, 2.0, offset=(0.1, 0.2, 0.3), back=True)
    assert np.allclose(reach.displacement(1.0), [0.1, 0.2, 0.3]) and np.allclose(reach.displacement(2.0), 0.0)
    assert np.allclose(reach.displacement(0.5), 0.5 * np.array([0.1, 0.2, 0.3]))  # smoothstep(½) = ½
    wave = Move(2, "wave", 0.0, 4.0, axis=1, amplitude=0.05, period=1.0)
    assert np.allclose(wave.displacement(0.25), [0.0, 0.05, 0.0]) and np.allclose(wave.displacement(0.5), 0.0)
    moves = [{"handle": 0, "motion": "wave", "amplitude": 0.1, "period": 1}]
    script = parse_script({"seconds": 2, "fps": 4, "move": moves}, [5])
    assert script.num_frames == 8  # frame 1 is t = 0.25 s, the crest; lengths scale with the size (2)
    assert np.allclose(script.targets(1, np.ones((1, 3)), 2.0), [[1.0, 1.0, 1.2]])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("seconds = 40.07", "601 frames; the limit is 600"),
        ('seconds = 1\n[[move]]\nhandle = 7\nmotion = "wave"', "handle = 7 is not an index"),
        ('seconds = 1\n[[move]]\njoint = 3\nmotion = "wave"', "joint = 3 is not one of the handle joints"),
        ('seconds = 1\n[[move]]\nhandle = 0\nmotion = "spin"', "motion = 'spin'"),
        ('seconds = 1\n[[move]]\nhandle = 0\nmotion = "circle"\nradius = -1\nperiod = 1', "move 1: radius must"),
        ('seconds = 1\n[[move]]\nhandle = 0\nmotion = "reach"\noffset = [1, 2]', "offset"),
        ("seconds = 1\nspeed = 2", "unknown key 'speed'"),
        ("seconds = ", "not valid TOML"),
    ],
)
def test_bad_scripts_name_the_file_and_field(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match="bad.toml") as err:
        load_script(path, [15, 19])
    assert message in str(err.value)
    assert MAX_FRAMES == 600


def test_model_xml_and_handles_override(tmp_path: Path, armadillo) -> None:
    model_path = tmp_path / "armadillo.xml"
    convert = [sys.executable, "-m", "kinrig", "convert", str(course_config("armadillo")), "-o", str(model_path)]
    assert subprocess.run(convert, capture_output=True).returncode == 0
    from_xml = load_character(model_path, verbose=False)
    assert from_xml.handles == armadillo.handles
    data = mujoco.MjData(from_xml.model)
    mujoco.mj_resetDataKeyframe(from_xml.model, data, 0)
    mujoco.mj_kinematics(from_xml.model, data)
    reference = mujoco.MjData(armadillo.model)
    mujoco.mj_resetDataKeyframe(armadillo.model, reference, 0)
    mujoco.mj_kinematics(armadillo.model, reference)
    assert np.abs(data.xpos[from_xml.index.body] - reference.xpos[armadillo.index.body]).max() < 1e-5
    assert np.abs(from_xml.vertices - armadillo.vertices).max() < 1e-5
    assert from_xml.rig.weights is not None  # bone heat, since a MODEL.xml carries none
    with pytest.raises(KinrigError, match="--handles with joint ids needs a skin.config"):
        load_character(model_path, handles=[1, 2])
    custom = load_character(course_config("armadillo"), handles="15,4,v1234", verbose=False)
    assert custom.handles == [15, 4] and custom.vertex_handles == [1234]
    assert custom.model.nmocap == 2 + VERTEX_SLOTS  # the joint targets and the spare vertex targets
    bad_cases = [("15,x", "neither a joint id"), ("99", "out of range"), ("4,4", "repeats"), ("v99999", "out of range")]
    for bad, message in bad_cases:
        with pytest.raises(KinrigError, match=message):
            load_character(course_config("armadillo"), handles=bad, verbose=False)


def test_dragon_weights_are_computed_once_and_cached(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("KINRIG_CACHE_DIR", str(tmp_path))
    first = load_character(course_config("dragon"), verbose=False)
    cached = list((tmp_path / "weights").glob("*.txt"))
    assert len(cached) == 1
    stamp = cached[0].stat().st_mtime_ns
    second = load_character(course_config("dragon"), verbose=False)
    assert cached[0].stat().st_mtime_ns == stamp  # read, not recomputed
    assert first.rig.weights is not None and second.rig.weights is not None
    assert np.allclose(first.rig.weights.dense(), second.rig.weights.dense(), atol=1e-12)
    assert not any(Path(course_config("dragon")).parent.glob("*.cache*"))


def test_osmesa_fallback_renders_what_egl_renders(tmp_path: Path) -> None:
    import ctypes.util

    if ctypes.util.find_library("OSMesa") is None:
        pytest.skip("libOSMesa not installed (Debian: libosmesa6)")
    script = tmp_path / "one.toml"
    script.write_text('seconds = 0.07\n[[move]]\nhandle = 0\nmotion = "reach"\noffset = [0.1, 0, 0]\n')
    from PIL import Image

    frames = {}
    for backend in ("egl", "osmesa"):
        command = [sys.executable, "-m", "kinrig", "render", str(course_config("armadillo")), "--script", str(script)]
        env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
        env["MUJOCO_GL"] = backend
        result = subprocess.run(command + ["-o", str(tmp_path / backend)], capture_output=True, text=True, env=env)
        assert result.returncode == 0, result.stderr
        assert f", {backend})" in result.stdout  # the summary names the backend used
        frames[backend] = np.asarray(Image.open(tmp_path / backend / "000.jpg"), dtype=np.int16)
    assert np.abs(frames["egl"] - frames["osmesa"]).max() <= 8  # the same picture (JPEG noise aside)
