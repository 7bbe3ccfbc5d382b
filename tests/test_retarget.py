"""Retargeting the shared BVH captures onto the critter and the course armadillo: names, mapping, alignment,
tracking error, joint changes, and the clip it writes."""

from __future__ import annotations

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import course_config, load_course
from scipy.spatial.transform import Rotation
from test_bvh import PYBVH, WALK, needs_motion

from kinrig.cli import main
from kinrig.core.errors import InputError, KinrigError
from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.core.rig import Rig
from kinrig.core.rotations import euler_angles, euler_matrix
from kinrig.io.bundle import load_bundle
from kinrig.io.bvh import Motion, read_bvh
from kinrig.io.clip import read_clip, root_body
from kinrig.io.paths import default_bundle
from kinrig.retarget import Retargeted, frame_range, retarget
from kinrig.retarget.mapping import map_handles, parse_map
from kinrig.retarget.names import parse_name
from kinrig.retarget.solve import JUMP_DEG, MAX_CHANGE_DEG, RootTurn

ARMADILLO_MAP = "15=LeftHand,19=RightHand,4=LeftFoot,8=RightFoot"


@pytest.mark.parametrize(
    ("name", "part", "side"),
    [
        ("LeftHand", "hand", "L"),  # CMU, HumanIK, MotionBuilder
        ("LeftWrist", "hand", "L"),
        ("l_hand", "hand", "L"),
        ("hand_L", "hand", "L"),  # Blender, kinrig's critter
        ("DEF-hand.R", "hand", "R"),  # Rigify
        ("LeftFingerBase", "hand", "L"),
        ("mixamorig:RightHand", "hand", "R"),  # Mixamo
        ("mixamorig:HeadTop_End", "head_top", None),
        ("Head_End", "head_top", None),  # a BVH End Site below Head
        ("RightUpLeg", "thigh", "R"),
        ("thigh.L", "thigh", "L"),
        ("LeftLeg", "shin", "L"),
        ("Bip01 R Calf", "shin", "R"),  # 3ds Max biped
        ("RightForeArm", "forearm", "R"),
        ("lowerarm_l", "forearm", "L"),
        ("LeftArm", "upper_arm", "L"),
        ("LeftToeBase", "toe", "L"),
        ("Hips", "hips", None),
        ("LHipJoint", None, "L"),  # CMU's zero-length hip joint: a side, no part
        ("LowerBack", "spine", None),
    ],
)
def test_dialect_names(name: str, part: str | None, side: str | None) -> None:
    assert parse_name(name)[:2] == (part, side)


def test_synonyms_rank_the_plain_name_first() -> None:
    assert parse_name("LeftHand")[2] < parse_name("LeftFingerBase")[2]


@pytest.fixture(scope="module")
def critter() -> Rig:
    return load_bundle(default_bundle())


@pytest.fixture(scope="module")
def walk() -> Motion:
    if not WALK.exists():
        pytest.skip("shared motion data not found")
    return read_bvh(WALK)


@pytest.fixture(scope="module")
def walk_on_critter(critter: Rig, walk: Motion) -> Retargeted:
    return retarget(critter, walk)


@pytest.fixture(scope="module")
def walk_on_armadillo(walk: Motion) -> tuple[Rig, Retargeted]:
    rig = load_course("armadillo")
    return rig, retarget(rig, walk, mapping=parse_map(ARMADILLO_MAP, rig, walk))


@needs_motion
def test_critter_handles_match_the_walk_by_name(walk_on_critter: Retargeted) -> None:
    assert walk_on_critter.mapping == [
        "hand_L (14) <- LeftHand",
        "hand_R (19) <- RightHand",
        "foot_L (23) <- LeftFoot",
        "foot_R (28) <- RightFoot",
        "head_top (5) <- Head_End",
    ]


def renamed(path: Path, tmp_path: Path, rename: dict[str, str]) -> Motion:
    """The same capture with its joints renamed (another dialect), written and read back."""
    text = path.read_text()
    for old, new in rename.items():
        text = re.sub(rf"(JOINT|ROOT) {old}\b", rf"\1 {new}", text)
    out = tmp_path / f"renamed_{path.name}"
    out.write_text(text)
    return read_bvh(out)


@needs_motion
@pytest.mark.parametrize(
    ("rename", "expected"),
    [
        (  # Mixamo
            {n: f"mixamorig:{n}" for n in ("Hips", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "Head")},
            ["mixamorig:LeftHand", "mixamorig:RightHand", "mixamorig:LeftFoot", "mixamorig:RightFoot"],
        ),
        (  # Blender / Rigify
            {"LeftHand": "hand.L", "RightHand": "hand.R", "LeftFoot": "foot.L", "RightFoot": "foot.R"},
            ["hand.L", "hand.R", "foot.L", "foot.R"],
        ),
        (  # HumanIK wrists, lower-case prefixes
            {"LeftHand": "LeftWrist", "RightHand": "RightWrist", "LeftFoot": "l_foot", "RightFoot": "r_foot"},
            ["LeftWrist", "RightWrist", "l_foot", "r_foot"],
        ),
        (  # no hand joint: the finger base stands for it
            {"LeftHand": "LeftCarpus", "RightHand": "RightCarpus"},
            ["LeftFingerBase", "RightFingerBase", "LeftFoot", "RightFoot"],
        ),
    ],
)
def test_mapping_across_dialects(critter: Rig, tmp_path: Path, rename: dict[str, str], expected: list[str]) -> None:
    motion = renamed(WALK, tmp_path, rename)
    handles = map_handles(critter, motion)
    assert [motion.names[s] for s in handles.sources[:4]] == expected
    assert parse_name(motion.names[handles.sources[4]])[0] == "head_top"


@needs_motion
def test_unnamed_rig_needs_map(walk: Motion) -> None:
    rig = load_course("armadillo")
    with pytest.raises(InputError) as caught:
        map_handles(rig, walk)
    message = str(caught.value)
    assert "joint 15, joint 19, joint 4, joint 8" in message and "--map HANDLE=BVHJOINT" in message
    assert "LeftHand" in message and "\n" not in message
    handles = map_handles(rig, walk, parse_map("15=LeftHand,19=RightHand,4=LeftFoot,8=-,21=Head_End", rig, walk))
    assert handles.joints == [15, 19, 4, 21]
    with pytest.raises(InputError, match="no joint 'LeftPaw'"):
        parse_map("15=LeftPaw", rig, walk)
    with pytest.raises(KinrigError, match="out of range"):
        parse_map("99=LeftHand", rig, walk)


@needs_motion
def test_map_by_rig_joint_name_adds_a_handle(critter: Rig, walk: Motion) -> None:
    handles = map_handles(critter, walk, parse_map("forearm_L=LeftForeArm,head_top=Head", critter, walk))
    assert handles.joints == [14, 19, 23, 28, 5, 13]
    assert walk.names[handles.sources[4]] == "Head"


def assert_goals(result: Retargeted, main_handles: int) -> None:
    """The issue's goals: median ≤ 1 % of size, max ≤ 5 % where the target is within reach, no joint change
    over 20° a frame (except where the capture itself jumps)."""
    quality = result.quality
    assert (quality.median[:main_handles] <= 0.01).all(), quality.lines()
    reachable = quality.max_reachable[:main_handles]
    assert (reachable[np.isfinite(reachable)] <= 0.05).all(), quality.lines()
    assert quality.max_change_smooth_deg <= MAX_CHANGE_DEG + 1e-6
    changes = np.degrees(np.abs(np.diff(result.qpos, axis=0)).max(axis=1))
    assert np.isfinite(result.qpos).all()
    assert quality.max_change_deg == pytest.approx(changes.max())


@needs_motion
def test_walk_on_critter_meets_the_goals(walk_on_critter: Retargeted) -> None:
    assert_goals(walk_on_critter, 5)
    quality = walk_on_critter.quality
    assert quality.frames == 524
    assert quality.capture_jumps == 1  # the conversion's first frame is a T-pose, then the walk starts
    assert quality.max_change_smooth_deg < 15


@needs_motion
def test_walk_on_armadillo_meets_the_goals(walk_on_armadillo: tuple[Rig, Retargeted]) -> None:
    _, result = walk_on_armadillo
    assert_goals(result, 4)
    assert (result.quality.median < 1e-3).all()


@needs_motion
def test_pybvh_capture_on_critter_meets_the_goals(critter: Rig) -> None:
    result = retarget(critter, read_bvh(PYBVH))
    assert_goals(result, 5)
    # z-up file: its up maps onto the critter's up (z)
    np.testing.assert_allclose(result.alignment.rotation @ [0, 0, 1], [0, 0, 1], atol=1e-12)


@needs_motion
def test_walk_goes_forward_upright(walk_on_critter: Retargeted, critter: Rig) -> None:
    alignment = walk_on_critter.alignment
    np.testing.assert_allclose(alignment.rotation @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # y-up file, z-up critter
    assert alignment.forward @ [0, -1, 0] > 0.99  # the critter faces −y
    assert walk_on_critter.root is not None
    travel = walk_on_critter.root[-1] - walk_on_critter.root[0]
    assert travel @ alignment.forward > 0.5 * critter.size()  # it walks forwards, about a metre
    assert abs(travel[2]) < 0.01 * critter.size()
    # scale: the leg lengths (root above the feet) of the first frame and the rest pose agree
    rest = critter.rest_joint_positions()
    positions, _ = walk_on_critter.motion.forward(slice(0, 1))
    legs = [walk_on_critter.motion.index(n) for n in ("LeftFoot", "RightFoot")]
    bvh_leg = positions[0, 0, 1] - positions[0, legs, 1].mean()
    assert alignment.scale * bvh_leg == pytest.approx(rest[0, 2] - rest[[23, 28], 2].mean())


@needs_motion
def test_written_clip_reproduces_the_reported_errors(
    walk_on_armadillo: tuple[Rig, Retargeted], walk_on_critter: Retargeted, critter: Rig, tmp_path: Path
) -> None:
    """Played back from the file (root travel included), the handles are where the report says."""
    for rig, result in (walk_on_armadillo, (critter, walk_on_critter)):
        model = build_model(rig, mesh=False)
        path = tmp_path / "clip.csv"
        result.clip(model, character="somewhere/skin.config").write(path)
        clip = read_clip(path, model)
        assert clip.num_frames == result.quality.frames and clip.root is not None
        assert any(line.startswith("handle ") and "median" in line for line in clip.metadata)
        index = RigIndex.from_model(model)
        sites = index.site[result.handles.joints]
        data = mujoco.MjData(model)
        rest_root = model.body_pos[root_body(model)].copy()
        size = rig.size()
        for k in range(0, clip.num_frames, 37):
            clip.apply(data, k, model)
            mujoco.mj_kinematics(model, data)
            shown = data.site_xpos[sites] - (clip.root[k] - rest_root)
            distance = np.linalg.norm(shown - result.targets[k], axis=1)
            np.testing.assert_allclose(distance, result.errors[k], atol=1e-6 * size)


@needs_motion
def test_in_place_frames_and_fps(critter: Rig, walk: Motion) -> None:
    result = retarget(critter, walk, in_place=True, frames=frame_range("1:241", walk.num_frames), fps=30)
    assert result.root is None
    assert result.quality.frames == 60 and result.times[-1] == pytest.approx(59 / 30)
    assert result.quality.capture_jumps == 0  # the T-pose frame is cut off
    assert result.quality.max_change_deg <= MAX_CHANGE_DEG + 1e-6
    with pytest.raises(KinrigError, match="no frames"):
        frame_range("600:", walk.num_frames)


@needs_motion
def test_limb_handles_follow_elbows_and_knees(critter: Rig, walk: Motion) -> None:
    result = retarget(critter, walk, limb_weight=0.1, frames=slice(1, 121))
    assert result.mapping[5:] == [
        "forearm_L (13) <- LeftForeArm (limb, weight 0.1)",
        "forearm_R (18) <- RightForeArm (limb, weight 0.1)",
        "shin_L (22) <- LeftLeg (limb, weight 0.1)",
        "shin_R (27) <- RightLeg (limb, weight 0.1)",
    ]
    assert (result.quality.median[:5] <= 0.01).all()


@needs_motion
def test_cli_writes_a_clip_with_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "walk.csv"
    args = ["retarget", str(WALK), "-o", str(out), "--map", ARMADILLO_MAP, "--frames", ":120", "--in-place"]
    armadillo = str(course_config("armadillo"))
    assert main([*args[:2], armadillo, *args[2:]]) == 0
    printed = capsys.readouterr().out
    assert "handle joint 15 <- LeftHand" in printed and "kinrig retarget: wrote" in printed
    text = out.read_text()
    assert text.startswith("# kinrig clip 1\n") and "# frames: 120\n" in text and "root_tx" not in text
    assert f"more than {JUMP_DEG:g} deg" in text
    assert f"# character: {armadillo}\n" in text  # another bundle: the path it was given by
    assert main(["retarget", str(WALK), armadillo, "-o", str(tmp_path / "x.csv")]) == 2
    assert "--map HANDLE=BVHJOINT" in capsys.readouterr().err
    assert main(["retarget", str(WALK), "-o", str(tmp_path / "x.csv"), "--map", "hand_L"]) == 2
    assert main(["retarget", str(WALK), "-o", str(tmp_path / "x.csv"), "--scale", "-1"]) == 2
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("order", ["xyz", "yzx", "zxy", "xzy", "yxz", "zyx"])
def test_euler_angles_invert_euler_matrix(order: str) -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        angles = rng.uniform(-np.pi, np.pi, 3)
        matrix = Rotation.from_euler(order, angles[["xyz".index(a) for a in order]]).as_matrix()  # scipy: extrinsic
        np.testing.assert_allclose(euler_matrix(euler_angles(matrix, order), order), matrix, atol=1e-12)


def test_root_turn_is_continuous_through_two_full_turns(critter: Rig) -> None:
    """Turning the rest pose about up by 0 … 720°: the root's world rotation is H · R_rest in every frame
    and its Euler angles never jump (no flip between the two Euler solutions, no wrap at ±180°)."""
    model = build_model(critter, mesh=False)
    heading = np.linspace(0, 4 * np.pi, 200)
    up = np.array([0.0, 0.0, 1.0])
    turns = Rotation.from_rotvec(heading[:, None] * up).as_matrix()
    turn = RootTurn(critter, model, turns)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    rest_rotation = data.xmat[RigIndex.from_model(model).body[0]].reshape(3, 3).copy()
    rows = turn(np.tile(rest_qpos(model), (len(heading), 1)))
    body = RigIndex.from_model(model).body[0]
    for frame, row in enumerate(rows):
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.xmat[body].reshape(3, 3), turns[frame] @ rest_rotation, atol=1e-9)
    steps = np.degrees(np.abs(np.diff(rows, axis=0)).max())
    np.testing.assert_allclose(np.degrees(turn.heading_change()[1:]), 720 / 199)
    assert steps < 10  # 3.6° of heading a frame


def pelvis_yaw_range(rig: Rig, qpos: np.ndarray) -> float:
    """Degrees the root body turns about the critter's up (z) over the poses."""
    model = build_model(rig, mesh=False)
    data = mujoco.MjData(model)
    body = RigIndex.from_model(model).body[rig.root]
    angles, first = [], None
    for row in qpos:
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        rotation = data.xmat[body].reshape(3, 3).copy()
        first = rotation if first is None else first
        relative = rotation @ first.T  # the turn since the first pose, in world axes
        angles.append(np.arctan2(relative[1, 0], relative[0, 0]))
    return float(np.degrees(np.ptp(np.unwrap(angles))))


@needs_motion
def test_pelvis_stays_square_to_the_capture(critter: Rig, walk: Motion, walk_on_critter: Retargeted) -> None:
    """The capture's hips turn through about 11° in the walk; held within ±15° of its facing, the critter's
    pelvis turns through less than 40°, while free it would swing the body round to make the stride."""
    held = pelvis_yaw_range(critter, walk_on_critter.qpos[1:])
    # (without the feet held: held feet keep a free pelvis nearer square too, at 38°)
    free = pelvis_yaw_range(
        critter, retarget(critter, walk, root_span=None, frames=slice(1, None), contacts=False).qpos
    )
    assert held < 40 < 60 < free


@needs_motion
def test_render_clip_beside_its_capture(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``render --clip --side-by-side-source``: the capture's skeleton (blue) stands right of the critter."""
    from PIL import Image

    clip = tmp_path / "walk.csv"
    assert main(["retarget", str(WALK), "-o", str(clip), "--frames", "1:61", "--in-place", "--quiet"]) == 0
    out = tmp_path / "frames"
    args = ["render", "--clip", str(clip), "--side-by-side-source", str(WALK), "-o", str(out), "--no-progress"]
    assert main(args) == 0
    frames = sorted(out.glob("*.jpg"))
    assert len(frames) == 8  # 0.5 s at 15 fps
    pixels = np.asarray(Image.open(frames[4]).convert("RGB")).astype(int)
    blue = (pixels[..., 2] > 150) & (pixels[..., 2] > pixels[..., 0] + 80)
    columns = np.flatnonzero(blue.any(axis=0))
    assert blue.sum() > 500 and columns.min() > pixels.shape[1] // 2  # the figure, all in the right half
    capsys.readouterr()
    plain = tmp_path / "plain.csv"
    plain.write_text("t,joint_0_x\n0,4\n1,5\n")
    assert main([*args[:2], str(plain), *args[3:]]) == 2
    assert "kinrig retarget" in capsys.readouterr().err


@needs_motion
def test_a_rendered_clip_draws_the_targets_on_its_frame_s_handles(tmp_path: Path) -> None:
    """The walk's first frame is CMU's T-pose: its targets sit on the outstretched hands, hidden in the skin, not
    where the rest pose (arms down) has the hands, beside the hips."""
    from PIL import Image
    from scipy.ndimage import binary_dilation
    from test_render import skin_mask

    clip = tmp_path / "tpose.csv"
    assert main(["retarget", str(WALK), "-o", str(clip), "--frames", ":2", "--quiet"]) == 0
    assert main(["render", "--clip", str(clip), "-o", str(tmp_path / "frames"), "--no-progress"]) == 0
    pixels = np.asarray(Image.open(tmp_path / "frames" / "000.jpg").convert("RGB")).astype(int)
    red = (pixels[..., 0] > 150) & (pixels[..., 1] < 90) & (pixels[..., 2] < 90)
    near_skin = binary_dilation(skin_mask(pixels) & ~red, iterations=4)
    assert (red & ~near_skin).sum() < 10, "a target is drawn away from the character"


@needs_motion
def test_walk_plays_on_the_emulated_puppet_within_every_servo_speed(tmp_path: Path) -> None:
    """The retargeted walk (in place) on ``servo-sim``'s 12 servos with ``--fit``: every goal the bus gets is
    inside the servo's limits and no faster than its max_speed from one cycle to the next."""
    import os
    import subprocess
    import sys

    from kinrig.io.paths import puppet_config
    from kinrig.servo import EmulatedBus, load_puppet_config

    clip = tmp_path / "walk.csv"
    assert main(["retarget", str(WALK), "-o", str(clip), "--in-place", "--frames", "1:241", "--quiet"]) == 0
    config_path = puppet_config("critter")
    config = load_puppet_config(config_path)
    command = [sys.executable, "-m", "kinrig", "puppet", str(config_path), "--play", str(clip), "--fit"]
    with EmulatedBus.for_config(config) as bus:
        done = subprocess.run(
            [*command, "--port", bus.port], capture_output=True, text=True, timeout=180, env=dict(os.environ)
        )
        log = list(bus.emulator.goal_log)
    assert done.returncode == 0, done.stderr
    assert "played" in done.stdout
    dt = 1.0 / config.bus.rate_hz
    last: dict[int, int] = {}
    moved: set[int] = set()
    for _, servo_id, tick, outcome in log:
        servo = config.servo(servo_id)
        low, high = servo.tick_limits
        assert low <= tick <= high and outcome == "applied"
        if servo_id in last:
            assert abs(tick - last[servo_id]) <= servo.step_ticks(dt)
            if tick != last[servo_id]:
                moved.add(servo_id)
        last[servo_id] = tick
    assert len(moved) >= 8  # the walk moves the neck, the arms, the hips and the tail


@needs_motion
def test_readme_example_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    root = Path(__file__).resolve().parent.parent
    readme = (root / "README.md").read_text()
    section = readme.split("## Retargeting motion capture", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    course = course_config("armadillo").parent.parent
    code = code.replace("../shared/data/cs520", str(course)).replace("../shared/data/motion", str(WALK.parent))
    monkeypatch.chdir(tmp_path)
    exec(code, {})
    assert "handle joint 15: median" in capsys.readouterr().out
    assert read_clip(tmp_path / "walk.csv", build_model(load_course("armadillo"), mesh=False)).num_frames == 524


@needs_motion
def test_kinrig_export_bvh_retargets_back_onto_the_critter(tmp_path: Path, critter: Rig) -> None:
    """A retargeted clip exported as BVH by ``kinrig export`` (the critter's own joint names, its rotate
    orders as channel orders) reads back and retargets onto the critter by name, tracking within 0.5 %."""
    clip = tmp_path / "walk.csv"
    # (tracking alone: held feet leave the capture's path, and their bent knees change the leg ratio of the export)
    command = ["retarget", str(WALK), "-o", str(clip), "--frames", "1:241", "--in-place", "--quiet", "--no-contacts"]
    assert main(command) == 0
    exported = tmp_path / "walk.bvh"
    assert main(["export", "--clip", str(clip), "-o", str(exported)]) == 0
    motion = read_bvh(exported)
    assert sorted(n for n, end in zip(motion.names, motion.end, strict=True) if not end) == sorted(critter.names or [])
    again = retarget(critter, motion, contacts=False)
    assert [line.split(" <- ")[1] for line in again.mapping] == ["hand_L", "hand_R", "foot_L", "foot_R", "head_top"]
    assert (again.quality.max <= 0.005).all(), again.quality.lines()
