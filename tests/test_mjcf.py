"""The MJCF naming contract, checked on compiled models."""

from __future__ import annotations

import mujoco
import numpy as np
from conftest import load_course, synthetic_rig

from kinrig.core.mjcf import build_model, build_spec
from kinrig.core.naming import RigIndex
from kinrig.core.pose import reset_to_rest
from kinrig.core.rig import JointLimit
from kinrig.core.rotations import quat_to_matrix


def test_bodies_hinges_sites_and_targets_follow_the_contract() -> None:
    rig = load_course("armadillo")
    model = build_model(rig)
    for i in range(rig.num_joints):
        body = model.body(f"joint_{i}")
        hinges = [model.joint(j) for j in range(model.njnt) if model.jnt_bodyid[j] == body.id]
        # listed so that R_euler = R_last · ... : for order xyz the z hinge comes first
        assert [h.name for h in hinges] == [f"joint_{i}_{axis}" for axis in rig.rotate_orders[i][::-1]]
        assert all(h.type == mujoco.mjtJoint.mjJNT_HINGE for h in hinges)
        np.testing.assert_allclose(body.pos, rig.rest_translations[i], atol=1e-15)
        assert model.site(f"joint_{i}").bodyid == body.id
        parent = rig.parents[i]
        assert model.body_parentid[body.id] == (0 if parent < 0 else model.body(f"joint_{parent}").id)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    rest = rig.rest_joint_positions()
    for k, handle in enumerate(rig.handles):
        target = model.body(f"target_{k}")
        assert model.body_mocapid[target.id] == k
        np.testing.assert_allclose(data.mocap_pos[k], rest[handle], atol=1e-12)
        np.testing.assert_allclose(data.xpos[target.id], rest[handle], atol=1e-12)
    index = RigIndex.from_model(model)
    np.testing.assert_allclose(index.euler(data.qpos), np.radians(rig.rest_euler_deg), atol=1e-15)


def test_a_turned_target_turns_about_its_own_centre() -> None:
    """MuJoCo's rotate gesture turns a mocap body about its inertial frame (``xipos``): it must be the target's
    centre, not the far point the compiler picks for a massless body."""
    model = build_model(load_course("armadillo"))
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    data.mocap_quat[:] = [np.cos(0.5), np.sin(0.5), 0.0, 0.0]  # 1 rad about x
    mujoco.mj_kinematics(model, data)
    for k in range(model.nmocap):
        target = model.body(f"target_{k}").id
        np.testing.assert_allclose(data.xipos[target], data.mocap_pos[k], atol=1e-12)


def test_every_geom_is_visual_only_and_bodies_carry_mass() -> None:
    model = build_model(load_course("hand"))
    assert (model.geom_contype == 0).all() and (model.geom_conaffinity == 0).all()
    assert (model.body_mass[RigIndex.from_model(model).body] > 0).all()
    mujoco.mj_step(model, mujoco.MjData(model))  # a moving body without inertia would refuse to step


def test_mesh_lands_on_the_rest_vertices_despite_recentring() -> None:
    rig = load_course("armadillo")
    model = build_model(rig)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    geom = model.geom("skin")
    mesh = model.mesh("skin")
    start, count = model.mesh_vertadr[mesh.id], model.mesh_vertnum[mesh.id]
    assert count == rig.vertices.shape[0]  # MuJoCo kept every vertex and its order
    local = model.mesh_vert[start : start + count].astype(np.float64)
    world = local @ data.geom_xmat[geom.id].reshape(3, 3).T + data.geom_xpos[geom.id]
    # mesh_vert is float32: agreement to float32 precision of the model's size
    np.testing.assert_allclose(world, rig.vertices, atol=1e-6 * rig.size())
    rotation = quat_to_matrix(model.mesh_quat[mesh.id])
    np.testing.assert_allclose((rig.vertices - model.mesh_pos[mesh.id]) @ rotation, local, atol=1e-6 * rig.size())


def test_limits_become_joint_ranges() -> None:
    rig = synthetic_rig()
    rig.limits = {2: {"y": JointLimit(-30.0, 45.0)}}
    model = build_spec(rig)[0].compile()
    hinge = model.joint("joint_2_y")
    assert hinge.limited and np.allclose(hinge.range, np.radians([-30.0, 45.0]))
    assert not model.joint("joint_2_x").limited


def test_names_file_renames_bodies_hinges_and_sites() -> None:
    rig = synthetic_rig()
    rig.names = ["pelvis", "spine", "neck", "head", "arm", "hand", "leg", "foot"]
    model = build_model(rig)
    index = RigIndex.from_model(model)
    assert index.names == rig.names
    assert model.joint("hand_z").bodyid == model.body("hand").id == index.body[5]
    assert model.site("foot").id == index.site[7]


def test_offscreen_buffer_fits_800x600() -> None:
    model = build_model(synthetic_rig())
    assert model.vis.global_.offwidth >= 800 and model.vis.global_.offheight >= 600
