"""What touches what (kinrig.retarget.collisions): self-penetration by MuJoCo's own collision detection on a small
hand-made MJCF, over one pose and over the frames of a clip."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kinrig.io.bundle import load_bundle
from kinrig.io.paths import default_bundle
from kinrig.retarget import ik_model
from kinrig.retarget.collisions import clip_self_penetration, has_collision_geoms, self_penetration

#: an arm (hinge at the origin, vertical, 0.4 long) with a forearm (its child, along x at the top, overlapping it
#: at the elbow), and a post (vertical, 0.25 long: below the forearm) that slides along x beside the arm;
#: capsules of radius 0.05
CAPSULES = """
<mujoco>
  <worldbody>
    <body name="arm">
      <joint name="shoulder" type="hinge" axis="0 1 0"/>
      <geom name="arm" type="capsule" size="0.05" fromto="0 0 0 0 0 0.4"/>
      <body name="forearm" pos="0 0 0.4">
        <joint name="elbow" type="hinge" axis="0 1 0"/>
        <geom name="forearm" type="capsule" size="0.05" fromto="0 0 0 0.3 0 0"/>
      </body>
    </body>
    <body name="post" pos="0.5 0 0">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom name="post" type="capsule" size="0.05" fromto="0 0 0 0 0 0.25"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_two_capsules_that_intersect_are_found_at_their_depth() -> None:
    """The post slid to 0.08 from the arm (two parallel capsules of radius 0.05): they overlap by 0.02, between
    the bodies arm and post; slid away, nothing (the arm and its forearm overlap at the elbow, but they are
    parent and child)."""
    model = mujoco.MjModel.from_xml_string(CAPSULES)
    assert has_collision_geoms(model)
    data = mujoco.MjData(model)
    slide = model.jnt_qposadr[model.joint("slide").id]
    data.qpos[slide] = 0.08 - 0.5
    found = self_penetration(model, data)
    assert found is not None
    assert found.depth == pytest.approx(0.02, abs=1e-9)
    assert sorted(model.body(b).name for b in found.bodies) == ["arm", "post"]
    data.qpos[slide] = 0.0
    assert self_penetration(model, data) is None
    # with MuJoCo's own parent filter off, its contacts include the elbow's; ours still leave them out
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    assert data.ncon > 0 and (data.contact.dist[: data.ncon] < 0).any()
    assert self_penetration(model, data) is None


def test_a_clip_of_the_post_sliding_in_is_deepest_at_its_last_frame() -> None:
    model = mujoco.MjModel.from_xml_string(CAPSULES)
    qpos = np.zeros((11, model.nq))
    qpos[:, model.jnt_qposadr[model.joint("slide").id]] = np.linspace(0.0, 0.08 - 0.5, 11)
    found, frame, count = clip_self_penetration(model, qpos)
    assert found is not None and frame == 10 and found.depth == pytest.approx(0.02, abs=1e-9)
    assert count == 1  # only the last frame brings the post within 0.1 of the arm
    assert clip_self_penetration(model, qpos[:3]) == (None, 0, 0)


def test_the_critters_geoms_are_visual_only() -> None:
    model = ik_model(load_bundle(default_bundle()))
    assert not has_collision_geoms(model)
