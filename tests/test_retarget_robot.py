"""Retargeting the shared CMU walk onto the shared robots (MJCF) with no per-robot file: the mapping of the
capture's end effectors onto the robots' handle bodies, the scale from the legs, the facing, a missing limb;
the solved walk (handle paths shaped like the capture's, joints in range, no jumps the capture lacks) and the
clip ``kinrig retarget`` writes."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_bvh import WALK

from kinrig.cli import main
from kinrig.io.bvh import Motion, read_bvh
from kinrig.io.clip import read_clip
from kinrig.io.robot import load_robot
from kinrig.io.robot_rig import RobotRig, load_robot_rig
from kinrig.retarget import Retargeted, place
from kinrig.retarget.align import turn_points
from kinrig.retarget.robot import RobotTargets, clip_dofs, free_root_address, retarget_robot, robot_targets
from kinrig.retarget.solve import JUMP_DEG, MAX_CHANGE_DEG, capture_turns
from kinrig.scene.robot import load_robot_scene

ROBOTS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robots"
OP3 = ROBOTS / "op3" / "op3.xml"
TODDY = ROBOTS / "toddlerbot" / "toddy_mocap.xml"
GYM = ROBOTS / "gym_humanoid" / "humanoid.xml"
pytestmark = pytest.mark.skipif(not (GYM.exists() and WALK.exists()), reason="shared robots or motion not present")
#: each robot's handle bodies and the CMU joints they follow, found with no configuration
MAPPINGS = {
    "op3": (
        OP3,
        {
            "head_tilt_link": "Head",
            "l_el_link": "LeftHand",
            "r_el_link": "RightHand",
            "l_ank_roll_link": "LeftFoot",
            "r_ank_roll_link": "RightFoot",
        },
    ),
    "toddlerbot": (
        TODDY,
        {
            "head": "Head",
            "hand": "LeftHand",
            "hand_2": "RightHand",
            "ank_roll_link": "LeftFoot",
            "ank_roll_link_2": "RightFoot",
        },
    ),
    "gym_humanoid": (
        GYM,
        {
            "left_lower_arm": "LeftHand",
            "right_lower_arm": "RightHand",
            "left_foot": "LeftFoot",
            "right_foot": "RightFoot",
        },
    ),
}


@pytest.fixture(scope="module")
def walk() -> Motion:
    return read_bvh(WALK)


@pytest.fixture(scope="module", params=sorted(MAPPINGS))
def robot(request: pytest.FixtureRequest) -> tuple[str, RobotTargets]:
    name = str(request.param)
    return name, robot_targets(load_robot(MAPPINGS[name][0]))


def test_the_walks_end_effectors_map_onto_the_robots_handles_by_name(
    robot: tuple[str, RobotTargets], walk: Motion
) -> None:
    name, targets = robot
    placed = place(targets.skeleton, walk)
    skeleton = targets.skeleton
    pairs = {
        skeleton.names[j]: walk.names[s] for j, s in zip(placed.handles.joints, placed.handles.sources, strict=True)
    }
    assert pairs == MAPPINGS[name][1]


def test_the_capture_is_turned_onto_the_robots_rest_facing_and_scaled_by_leg_length(
    robot: tuple[str, RobotTargets], walk: Motion
) -> None:
    _, targets = robot
    skeleton = targets.skeleton
    placed = place(skeleton, walk)
    a = placed.alignment
    np.testing.assert_allclose(a.up, [0, 0, 1])  # MuJoCo's z up
    np.testing.assert_allclose(a.forward, [1, 0, 0], atol=1e-9)  # these robots face +x at rest
    # the rotation takes the capture's up (BVH y) onto z
    np.testing.assert_allclose(a.rotation @ [0, 1, 0], [0, 0, 1], atol=1e-9)
    # leg length: the robot's hip (the leg's first body) above its feet = S x the capture's root above its feet
    feet = [j for j, s in zip(placed.handles.joints, placed.handles.sources, strict=True) if "Foot" in walk.names[s]]
    sources = [s for s in placed.handles.sources if "Foot" in walk.names[s]]
    assert skeleton.leg_top is not None
    robot_leg = skeleton.rest[skeleton.leg_top][2] - skeleton.rest[feet][:, 2].mean()
    first = walk.positions_and_local(slice(0, 1))[0][0]
    capture_leg = first[0, 1] - first[sources, 1].mean()
    assert a.scale == pytest.approx(robot_leg / capture_leg, rel=1e-9)
    # the hip is not above the root body (the torso on these robots)
    assert skeleton.rest[skeleton.leg_top][2] <= skeleton.rest[skeleton.root][2]


def test_a_robot_without_a_head_retargets_the_rest_and_says_so(walk: Motion) -> None:
    targets = robot_targets(load_robot(GYM))
    assert [m.role for m in targets.missing] == ["head"]
    assert "head: none (" in targets.lines()[-1] and "retargeted without it" in targets.lines()[-1]
    placed = place(targets.skeleton, walk)
    assert "Head" not in [walk.names[s] for s in placed.handles.sources]


@pytest.fixture(scope="module", params=sorted(MAPPINGS))
def solved(request: pytest.FixtureRequest, walk: Motion) -> tuple[str, RobotRig, Retargeted]:
    name = str(request.param)
    rig = load_robot_rig(MAPPINGS[name][0], shapes=False)  # as kinrig retarget loads it
    return name, rig, retarget_robot(rig, walk)


def handle_paths(rig: RobotRig, result: Retargeted) -> tuple[np.ndarray, np.ndarray]:
    """(robot, capture): each handle's path relative to the root (T, k, 3), the robot's by MuJoCo's FK of the
    solved poses, the capture's as S·H(t)·A·(b_h − b_root) (its joint's path scaled and turned, world frame)."""
    model, data = rig.model, mujoco.MjData(rig.model)
    bodies, root = result.handles.joints, rig.robot.root_body  # body ids
    robot = np.empty((len(result.qpos), len(bodies), 3))
    for t, qpos in enumerate(result.qpos):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        robot[t] = data.xpos[bodies] - data.xpos[root]
    a = result.alignment
    capture = result.capture
    scaled = a.scale * (capture[:, result.handles.sources] - capture[:, :1]) @ a.rotation.T
    return robot, turn_points(a.turns(), scaled)


def test_each_handle_follows_the_shape_of_the_captures_path(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """Shape, not size: the cosine ρ between the robot's and the capture's centred paths (3 coordinates x all
    frames) is 1 for the same shape at any scale, 0 for unrelated paths (a robot standing still, one moving
    its feet out of step). Feet are followed almost exactly (ρ ≥ 0.99; they measure ≥ 0.996 here); hands
    ρ ≥ 0.8 (0.87-0.99 here: on OP3 and the Gymnasium humanoid the "hand" is the elbow link, which keeps its
    distance from the shoulder while the capture's hand comes closer as the elbow bends). The head is left
    out: on a robot whose trunk is held square to the walk it moves only with the neck (ToddlerBot's is one
    yaw joint)."""
    name, rig, result = solved
    robot, capture = handle_paths(rig, result)
    labels = []
    for h, source in enumerate(result.handles.sources):
        joint = result.motion.names[source]
        if joint == "Head":
            continue
        x = robot[:, h] - robot[:, h].mean(axis=0)
        y = capture[:, h] - capture[:, h].mean(axis=0)
        rho = float((x * y).sum() / math.sqrt((x * x).sum() * (y * y).sum()))
        labels.append(joint)
        assert rho >= (0.99 if "Foot" in joint else 0.8), (name, joint, rho)
    assert sorted(labels) == ["LeftFoot", "LeftHand", "RightFoot", "RightHand"]


def test_no_joint_leaves_its_range(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """Every hinge within the file's range (OP3's have none: within one turn of its zero)."""
    _, rig, result = solved
    model = rig.model
    for joint in rig.robot.joints:
        angle = result.qpos[:, model.jnt_qposadr[joint.id]]
        assert np.isfinite(angle).all()
        low, high = joint.range if joint.range is not None else (-math.pi, math.pi)
        assert low - 1e-9 <= angle.min() and angle.max() <= high + 1e-9, (joint.name, angle.min(), angle.max())


def test_no_frame_to_frame_jump_the_capture_does_not_have(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """Outside the frames where the capture itself turns a joint by more than JUMP_DEG (the CMU walk's first
    frame), no hinge changes by more than MAX_CHANGE_DEG, at most 1 % of the frames are held at that cap, and
    the 99th percentile of the largest change per frame is at most the capture's own
    (the capture's largest joint turn per frame, at its 99th percentile)."""
    name, rig, result = solved
    model = rig.model
    addresses = [
        model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in clip_dofs(rig.robot)
    ]
    change = np.degrees(np.abs(np.diff(result.qpos[:, addresses], axis=0))).max(axis=1)  # (T - 1,)
    turns = capture_turns(result.motion.positions_and_local(slice(None))[1])
    smooth = turns <= JUMP_DEG
    assert change[smooth].max() <= MAX_CHANGE_DEG + 1e-9
    assert result.quality.capped <= 0.01 * len(result.qpos)
    assert np.percentile(change[smooth], 99) <= np.percentile(turns[smooth], 99)


def test_the_robot_turns_and_travels_with_the_capture(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """The free root's position is the clip's root travel; its heading turns by the capture's facing ψ(t)."""
    _, rig, result = solved
    assert result.root is not None
    address = int(rig.model.jnt_qposadr[0])
    np.testing.assert_allclose(result.qpos[:, address : address + 3], result.root, atol=1e-12)
    travel = result.root[-1] - result.root[0]
    assert travel[0] > 0.5 * np.linalg.norm(travel)  # forward, the robot's +x
    w, z = result.qpos[:, address + 3], result.qpos[:, address + 6]
    yaw = 2 * np.arctan2(z, w)  # these robots' posture is upright and unturned: the quaternion is a yaw
    posture_yaw = 2 * math.atan2(rig.robot.posture[address + 6], rig.robot.posture[address + 3])
    np.testing.assert_allclose(yaw - posture_yaw, result.alignment.heading, atol=1e-9)


def test_cli_writes_a_clip_of_the_robots_joints(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "walk_op3.csv"
    assert main(["retarget", str(WALK), str(OP3), "-o", str(out), "--frames", "0:120", "--fps", "30"]) == 0
    printed = capsys.readouterr().out
    assert "l_el_link (6) <- LeftHand" in printed and f"wrote {out}" in printed
    robot = load_robot(OP3)
    clip = read_clip(out, robot.model)
    assert list(clip.dofs) == [j.name for j in robot.joints]  # its 20 hinges by their own names
    assert clip.num_frames == 30 and clip.root is not None
    assert any("handle: head_tilt_link (3) <- Head" in line for line in clip.metadata)


def test_cli_handles_override_and_a_missing_limb_is_said(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "walk_gym.csv"
    assert main(["retarget", str(WALK), str(GYM), "-o", str(out), "--frames", "0:40", "--in-place"]) == 0
    assert "head: none (" in capsys.readouterr().out
    clip = read_clip(out, load_robot(GYM).model)
    assert clip.root is None
    assert any(line.startswith("handle: head: none (") for line in clip.metadata)
    feet = "l_ank_roll_link,r_ank_roll_link"
    assert main(["retarget", str(WALK), str(OP3), "-o", str(out), "--frames", "0:40", "--handles", feet]) == 0
    mapping = [line for line in read_clip(out, load_robot(OP3).model).metadata if line.startswith("handle: ")]
    assert [line.partition(" (from ")[0] for line in mapping] == [
        "handle: l_ank_roll_link (15) <- LeftFoot",
        "handle: r_ank_roll_link (21) <- RightFoot",
    ]
    assert "(from l_hip_yaw_link <- LeftUpLeg, limb scale " in mapping[0]
    capsys.readouterr()
    bad = tmp_path / "bad.csv"
    assert main(["retarget", str(WALK), str(OP3), "-o", str(bad), "--handles", "l_paw"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "l_paw" in err and not bad.exists()


def test_a_handle_no_joint_can_move_is_left_out_and_said(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """ToddlerBot's head sits on its neck's yaw axis: with the root held no joint moves it, so it is not
    followed (it would only add an error no pose can lower) and the report says so; the others keep theirs."""
    name, _, result = solved
    said = [line for line in result.mapping if "cannot move with the root held" in line]
    if name == "toddlerbot":
        assert said == [
            "head: head cannot move with the root held (its joints only turn it about its own origin); not followed"
        ]
        assert "Head" not in [result.motion.names[s] for s in result.handles.sources]
    else:
        assert said == []


def test_cli_map_drops_a_robot_handle_and_bad_input_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "walk.csv"
    assert main(["retarget", str(WALK), str(OP3), "-o", str(out), "--frames", "0:30", "--map", "head_tilt_link=-"]) == 0
    mapping = [line for line in read_clip(out, load_robot(OP3).model).metadata if line.startswith("handle: ")]
    assert len(mapping) == 4 and not any("Head" in line for line in mapping)
    capsys.readouterr()
    for args in (
        [str(tmp_path / "none.xml")],
        [str(OP3), "--map", "l_paw_link=LeftHand"],
        [str(OP3), "--root-span", "10"],
    ):
        bad = tmp_path / "bad.csv"
        assert main(["retarget", str(WALK), *args, "-o", str(bad)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and not bad.exists(), err


def test_the_feet_stand_where_they_do_at_rest(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """The root height: at its median over the walk, the lower foot is as high as the feet at rest (within 1 %
    of the leg: the robot neither floats nor sinks), while the feet follow the capture's from the hips."""
    _, rig, result = solved
    model, data = rig.model, mujoco.MjData(rig.model)
    feet = [rig.robot.body_id(f.body) for f in rig.found if f.role.endswith("_foot")]
    lowest = np.empty(len(result.qpos))
    for t, qpos in enumerate(result.qpos):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        lowest[t] = data.xpos[feet, 2].min()
    rest = rig.robot.posed()
    leg = rest.xpos[rig.robot.root_body, 2] - rest.xpos[feet, 2].min()
    assert abs(np.median(lowest) - rest.xpos[feet, 2].min()) <= 0.01 * leg


@pytest.mark.parametrize("name", sorted(MAPPINGS))
def test_a_robot_loaded_without_meshes_keeps_its_kinematics_and_masses(name: str) -> None:
    """``load_robot_rig(shapes=False)``: no visual mesh geom left, every collision geom kept (meshes too: the
    feet stand on them), every body where it was at the posture and as heavy as before, the same index."""
    full, bare = (load_robot_rig(MAPPINGS[name][0], shapes=shapes) for shapes in (True, False))

    def collision(model: mujoco.MjModel) -> list[tuple[int, str]]:
        hits = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        return [(int(model.geom_type[g]), model.body(model.geom_bodyid[g]).name) for g in np.flatnonzero(hits)]

    mesh = mujoco.mjtGeom.mjGEOM_MESH
    visual = (bare.model.geom_contype == 0) & (bare.model.geom_conaffinity == 0)
    assert mesh not in bare.model.geom_type[visual].tolist()
    assert collision(bare.model) == collision(full.model)
    assert bare.model.nmesh == len(
        {int(bare.model.geom_dataid[g]) for g in np.flatnonzero(bare.model.geom_type == mesh)}
    )
    assert bare.index.names == full.index.names and bare.index.handles == full.index.handles
    assert (bare.model.nq, bare.model.nv, bare.model.nbody) == (full.model.nq, full.model.nv, full.model.nbody)
    np.testing.assert_allclose(bare.model.body_mass, full.model.body_mass, rtol=1e-12)
    data = [mujoco.MjData(rig.model) for rig in (full, bare)]
    for rig, d in zip((full, bare), data, strict=True):
        d.qpos[:] = rig.robot.posture
        mujoco.mj_kinematics(rig.model, d)
    np.testing.assert_allclose(data[1].xpos, data[0].xpos, atol=1e-12)


def test_after_the_captures_calibration_pose_the_robot_settles_at_once(
    solved: tuple[str, RobotRig, Retargeted],
) -> None:
    """The CMU walk starts with a T-pose frame, then jumps into the walk: that frame is solved like the first
    (``settle_jumps``), so no later frame is held at the per-frame cap catching up (OP3, starting from its own
    T-pose, was, for a few frames)."""
    _, _, result = solved
    assert result.quality.capture_jumps == 1
    assert result.quality.capped == 0


def test_the_clip_turns_the_root_as_the_solved_poses_do(
    solved: tuple[str, RobotRig, Retargeted], tmp_path: Path
) -> None:
    """The clip carries the free root's orientation (``root_rx/ry/rz``): read back and posed as render, view and
    export pose it, every frame's root quaternion and every body's position are the solved pose's."""
    name, rig, result = solved
    path = tmp_path / "walk.csv"
    result.clip(rig.model, MAPPINGS[name][0]).write(path)
    scene = load_robot_scene(MAPPINGS[name][0])
    clip = read_clip(path, scene.model)
    assert clip.root_euler is not None
    poses = scene.poses(clip)
    address = free_root_address(rig.model)
    solved_quats = result.qpos[:, address + 3 : address + 7]
    dots = np.abs(np.sum(poses[:, address + 3 : address + 7] * solved_quats, axis=1))
    assert np.degrees(2 * np.arccos(np.minimum(dots, 1.0))).max() < 1e-5  # the 1e-6° of the written angles
    heading = np.degrees(np.ptp(result.alignment.heading))
    assert heading > 5.0, f"{name}: the walk turns by {heading:.1f}° only"  # the root does turn
    mine, theirs = mujoco.MjData(scene.model), mujoco.MjData(rig.model)
    for k in range(0, clip.num_frames, 25):
        mine.qpos[:] = poses[k]
        theirs.qpos[:] = result.qpos[k]
        mujoco.mj_kinematics(scene.model, mine)
        mujoco.mj_kinematics(rig.model, theirs)
        nbody = rig.robot.model.nbody
        np.testing.assert_allclose(mine.xpos[:nbody], theirs.xpos[:nbody], atol=1e-6 * scene.size())
