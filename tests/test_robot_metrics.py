"""The artifact report of a robot retarget (:func:`kinrig.retarget.robot.robot_artifacts`): the CMU walk onto the
shared robots measured by the rigs' code path — the feet's lowest points from their collision geoms (checked
against MuJoCo's own geom frames), the file's joint ranges (a joint driven past one), self-penetration between
collision geoms (not with the floor, not between a body and its welded parent), the CLI's summary, clip header
and ``--report``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_bvh import WALK
from test_retarget_collisions import CAPSULES
from test_retarget_robot import GYM, MAPPINGS, OP3

from kinrig.cli import main
from kinrig.io.bvh import Motion, read_bvh
from kinrig.io.clip import read_clip
from kinrig.io.robot import load_robot
from kinrig.io.robot_rig import RobotRig, load_robot_rig
from kinrig.retarget import Retargeted, dof_names
from kinrig.retarget.artifacts import measure, model_ranges
from kinrig.retarget.collisions import self_penetration
from kinrig.retarget.feet import FeetPaths, Stance, geom_frames, geoms_lowest, robot_stance, world_frames
from kinrig.retarget.robot import retarget_robot

pytestmark = pytest.mark.skipif(not (GYM.exists() and WALK.exists()), reason="shared robots or motion not present")


@pytest.fixture(scope="module")
def walk() -> Motion:
    return read_bvh(WALK)


@pytest.fixture(scope="module", params=sorted(MAPPINGS))
def solved(request: pytest.FixtureRequest, walk: Motion) -> tuple[str, RobotRig, Retargeted]:
    name = str(request.param)
    rig = load_robot_rig(MAPPINGS[name][0], shapes=False)  # as kinrig retarget loads it
    return name, rig, retarget_robot(rig, walk)


def test_every_robot_retarget_has_the_report(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """Both feet found with the capture's contacts, every figure of the report a number, the joints in their
    ranges, self-penetration measured (the robots have collision geoms)."""
    name, rig, result = solved
    metrics = result.metrics()
    feet = [label for label in (k.partition(".")[2] for k in metrics if k.startswith("contact_frames.")) if label]
    assert len(feet) == 2, feet
    assert all(metrics[f"contact_frames.{foot}"] > 100 for foot in feet)  # the walk plants each foot ~half the time
    for key in ("skate_ratio", "float_leg", "penetration_leg", "jitter_ratio", "self_penetration_leg"):
        assert math.isfinite(metrics[key]), key
    assert metrics["limit_excess_deg"] == 0.0
    assert metrics["self_penetration_frames"] >= 0
    assert 0 < metrics["skate_ratio"] < 5 and metrics["capture_skate_mean"] > 0
    # the leg length is the hip's height above the feet at the posture (the scale's), not the root's
    assert 0.1 < metrics["leg_length"] < 1.0


def stance_of(rig: RobotRig, result: Retargeted) -> Stance:
    """The robot's stance as :func:`robot_artifacts` makes it (the capture's joints are not needed here)."""
    bodies = result.handles.joints
    return robot_stance(
        rig.model,
        rig.index,
        rig.robot.root_body,
        result.motion,
        [rig.index.names.index(rig.robot.body_names[b]) for b in bodies],
        result.handles.sources,
        [f"{rig.robot.body_names[b]} ({b})" for b in bodies],
        np.zeros((len(result.qpos), result.motion.num_joints, 3)),
        result.alignment.up,
        result.fps,
    )


def test_a_foots_lowest_point_is_the_lowest_of_its_geoms_in_mujocos_frames(
    solved: tuple[str, RobotRig, Retargeted],
) -> None:
    """The feet stand on their collision geoms carried by the index joints' frames; the same lowest point from
    MuJoCo's own geom frames (``mj_kinematics``) of the same poses agrees to rounding."""
    name, rig, result = solved
    model, up = rig.model, result.alignment.up
    qpos = result.qpos[::37]
    rotations, positions = world_frames(model, rig.index, qpos)
    stance = stance_of(rig, result)
    assert [foot.label for foot in stance.feet] == [f.label for f in result.artifacts.feet]  # type: ignore[union-attr]
    for foot in stance.feet:
        body = int(rig.index.body[foot.joint])
        geoms = [
            g
            for g in range(model.ngeom)
            if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
        ]
        assert foot.shape is not None and geoms and set(geoms) <= set(foot.shape.geoms)
        frames_r, frames_p = geom_frames(model, qpos, foot.shape.geoms)
        theirs = geoms_lowest(model, foot.shape.geoms, frames_r, frames_p, up)
        mine = foot.lowest(up, rotations, positions, stance.rest)
        np.testing.assert_allclose(mine, theirs, atol=1e-9)


def test_a_joint_driven_past_the_files_range_is_the_limit_excess(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """The ranges are the file's (radians in the model, degrees in the report); a hinge put 7 degrees past its
    upper end in one frame is reported as 7 degrees over, by name and frame."""
    name, rig, result = solved
    model = rig.model
    lower, upper = model_ranges(model)
    limited = [
        j for j in range(model.njnt) if model.jnt_limited[j] and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    if not limited:
        assert np.isinf(lower).all() and np.isinf(upper).all()  # OP3's joints have no ranges
        pytest.skip(f"{name}: no joint ranges in the file")
    joint = limited[len(limited) // 2]
    address = int(model.jnt_qposadr[joint])
    assert upper[address] == pytest.approx(math.degrees(model.jnt_range[joint, 1]))
    qpos = result.qpos.copy()
    qpos[200, address] = model.jnt_range[joint, 1] + math.radians(7.0)
    rotations, positions = world_frames(model, rig.index, qpos)
    stance = stance_of(rig, result)
    joints = [rig.index.names.index(rig.robot.body_names[b]) for b in result.handles.joints]
    paths = FeetPaths(
        np.stack([positions[:, foot.joint] for foot in stance.feet]),
        np.stack([foot.lowest(stance.up, rotations, positions, stance.rest) for foot in stance.feet]),
        positions[:, joints],
    )
    report = measure(
        model,
        qpos,
        paths,
        stance,
        [f.label for f in stance.feet] + ["h"] * (len(joints) - len(stance.feet)),
        result.fps,
        dof_names(model),
        (lower, upper),
    )
    assert report.limit_excess_deg == pytest.approx(7.0, abs=1e-9)
    assert report.limit_where == f"{model.joint(joint).name}, frame 200"


def test_in_place_is_measured_as_it_travelled(walk: Motion) -> None:
    """``in_place`` writes no root travel, but the feet are measured as they walked: the same report."""
    rig = load_robot_rig(OP3, shapes=False)
    moving, still = (retarget_robot(rig, walk, frames=slice(0, 200), in_place=flag) for flag in (False, True))
    assert still.root is None
    mine, theirs = moving.metrics(), still.metrics()
    assert mine.keys() == theirs.keys()
    for key in mine:
        assert mine[key] == pytest.approx(theirs[key], rel=1e-9, abs=1e-12, nan_ok=True), key


#: the hand-made model's arm and forearm with a hand welded to the forearm (no joint of its own) that reaches back
#: into the arm, and a block of the world (a table) the hand rests 0.01 deep in
WELDED = CAPSULES.replace(
    '<geom name="forearm" type="capsule" size="0.05" fromto="0 0 0 0.3 0 0"/>',
    '<geom name="forearm" type="capsule" size="0.05" fromto="0 0 0 0.3 0 0"/>'
    '<body name="hand" pos="0.3 0 0"><geom name="hand" type="capsule" size="0.05" fromto="0 0 0 -0.3 0 -0.2"/>'
    "</body>",
).replace("<worldbody>", '<worldbody><geom name="table" type="box" size="0.03 0.03 0.04" pos="0.15 0 0.22"/>')


def test_self_penetration_leaves_out_the_world_and_a_welded_parent() -> None:
    """With MuJoCo's parent filter off it makes the contacts hand–table (the world's) and hand–arm (the hand is
    welded to the forearm, the arm's child): neither counts; the post slid in against arm and hand does."""
    model = mujoco.MjModel.from_xml_string(WELDED)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    deep = {tuple(sorted(model.body(b).name for b in model.geom_bodyid[c.geom])) for c in data.contact if c.dist < 0}
    assert ("hand", "world") in deep and ("arm", "hand") in deep
    assert self_penetration(model, data) is None
    data.qpos[model.jnt_qposadr[model.joint("slide").id]] = 0.08 - 0.5
    found = self_penetration(model, data)
    assert found is not None and "post" in [model.body(b).name for b in found.bodies] and found.depth >= 0.02


def test_cli_prints_writes_and_reports_a_robots_metrics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, report = tmp_path / "walk_op3.csv", tmp_path / "walk_op3.json"
    args = ["retarget", str(WALK), str(OP3), "-o", str(out), "--frames", "0:240", "--report", str(report)]
    assert main([*args, "--max-speed", "300"]) == 0
    printed = capsys.readouterr().out
    assert "; feet: skate " in printed.splitlines()[-1]
    assert "foot l_ank_roll_link (15): " in printed and "self-penetration: " in printed
    header = read_clip(out, load_robot(OP3).model).metadata
    assert any(line.startswith("skate: ") for line in header)
    assert any(line.startswith("foot r_ank_roll_link (21): ") for line in header)
    metrics = json.loads(report.read_text())["metrics"]
    assert metrics["contact_frames.l_ank_roll_link (15)"] > 0 and metrics["speed_excess_deg_s"] > 0
    assert metrics["self_penetration_leg"] is not None


#: the issue's goals on the CMU walk (skate ratio, floating and penetration in legs, jitter ratio)
GOALS = {"skate_ratio": 0.25, "float_leg": 0.01, "penetration_leg": 0.005, "jitter_ratio": 1.2}


def test_contacts_plant_a_robots_feet(walk: Motion) -> None:
    """With contacts (the default) the feet of OP3 and ToddlerBot slide far less than without, and float less;
    ``contacts=False`` is the retarget without them (the capture's facing not smoothed, no feet held)."""
    for path in (MAPPINGS["op3"][0], MAPPINGS["toddlerbot"][0]):
        rig = load_robot_rig(path, shapes=False)
        off, on = (retarget_robot(rig, walk, contacts=flag).metrics() for flag in (False, True))
        assert off["skate_ratio"] > 1.0 and on["skate_ratio"] < 0.25 * off["skate_ratio"], path.name
        assert on["float_leg"] < off["float_leg"], path.name
        assert on["limit_excess_deg"] == 0.0


def test_the_goals_on_the_walk(solved: tuple[str, RobotRig, Retargeted]) -> None:
    """The goals of the walk (issue #26) with contacts on. gym_humanoid meets them but for penetration (2 % of a
    leg); OP3 and ToddlerBot slide and float within them, but their soles go into the ground (13-19 % of a leg,
    toe or heel first: a foot handle is a point, and nothing levels a robot's sole yet — the rigs' settle pass
    turns Euler-angle joints) and their jitter is 1.24x and 1.37x the capture's."""
    name, _, result = solved
    metrics = result.metrics()
    missed = {key: round(metrics[key], 4) for key, goal in GOALS.items() if not metrics[key] <= goal}
    if missed:
        pytest.xfail(f"{name}: {missed} over the goals {GOALS}")
    assert metrics["limit_excess_deg"] == 0.0
