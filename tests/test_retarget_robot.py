"""Retargeting the shared CMU walk onto the shared robots (MJCF) with no per-robot file: the mapping of the
capture's end effectors onto the robots' handle bodies, the scale from the legs, the facing, a missing limb."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_bvh import WALK

from kinrig.io.bvh import Motion, read_bvh
from kinrig.io.robot import load_robot
from kinrig.retarget import place
from kinrig.retarget.robot import RobotTargets, robot_targets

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
