"""The CMU walk retargeted onto the shared glTF characters: the hands hang from the shoulders as the capture's do
and swing as they do. CesiumMan's rest pose is a T-pose; placed by the median rule (the capture's median pose on
the rest pose) its hands walked at shoulder height, 55° off the capture's arms."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from test_bvh import WALK
from test_gltf_import import shared

from kinrig.core.naming import RigIndex
from kinrig.io.bvh import read_bvh
from kinrig.retarget import ik_model, retarget
from kinrig.retarget.align import turn_points
from kinrig.retarget.skeleton import limb_top
from kinrig.scene.character import load_character

pytestmark = pytest.mark.skipif(not WALK.exists(), reason="shared motion not present")
SHOULDERS = {"LeftHand": "LeftArm", "RightHand": "RightArm"}  # the CMU skeleton's


@pytest.mark.parametrize("name", ["CesiumMan"])
def test_the_hands_hang_and_swing_from_the_shoulders_as_the_captures_do(name: str) -> None:
    """Per hand, its path from its shoulder (the character's by MuJoCo's FK of the solved poses, facing taken
    out; the capture's scaled and aligned the same way): the mean directions within 15° (they measure under 1°;
    the median rule's: 52-57°), and the paths' shape alike (the cosine ρ of the centred paths, as for robots,
    ≥ 0.85; 0.90-0.98 here)."""
    rig = load_character(shared(name), verbose=False).rig
    motion = read_bvh(WALK)
    model = ik_model(rig)
    result = retarget(rig, motion, model=model, frames=slice(100, 400))
    index, data = RigIndex.from_model(model), mujoco.MjData(model)
    a = result.alignment
    hands = {motion.names[s]: h for h, s in enumerate(result.handles.sources) if motion.names[s] in SHOULDERS}
    assert sorted(hands) == ["LeftHand", "RightHand"]
    joints = result.handles.joints
    for joint, h in hands.items():
        other = joints[hands["RightHand" if joint == "LeftHand" else "LeftHand"]]
        shoulder = limb_top(list(rig.parents), joints[h], other)
        assert shoulder is not None
        ours = np.empty((len(result.qpos), 3))
        for t, qpos in enumerate(result.qpos):
            data.qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            ours[t] = data.xpos[index.body[joints[h]]] - data.xpos[index.body[shoulder]]
        ours = turn_points(a.turns(), ours[:, None], inverse=True)[:, 0]  # the character's facing taken out
        source, top = motion.names.index(joint), motion.names.index(SHOULDERS[joint])
        theirs = (result.capture[:, source] - result.capture[:, top]) @ a.rotation.T
        theirs = turn_points(a.turns(), theirs[:, None], inverse=True)[:, 0]
        mean_ours, mean_theirs = ours.mean(axis=0), theirs.mean(axis=0)
        cosine = mean_ours @ mean_theirs / (np.linalg.norm(mean_ours) * np.linalg.norm(mean_theirs))
        angle = math.degrees(math.acos(min(1.0, float(cosine))))
        assert angle <= 15.0, (name, joint, angle)
        x, y = ours - mean_ours, theirs - mean_theirs
        rho = float((x * y).sum() / math.sqrt((x * x).sum() * (y * y).sum()))
        assert rho >= 0.85, (name, joint, rho)
