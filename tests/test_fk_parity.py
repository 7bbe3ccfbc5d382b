"""MuJoCo's forward kinematics of the converted model against an independent numpy/scipy implementation of
the course's formulas:

    M_local = [R_orient(xyz) · R_euler(order) | t],   M_child = M_parent · M_local,
    M_skin  = M_global · M_restglobal⁻¹.

R_euler comes from scipy's extrinsic Euler sequences (a point turns about the order's first axis first),
not from kinrig.core.rotations, so the two sides share no code.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import COURSE_BUNDLES, load_course, synthetic_rig
from scipy.spatial.transform import Rotation

from kinrig.core.mjcf import build_spec
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_frames, skin_transforms
from kinrig.core.rig import Rig
from kinrig.core.rotations import ROTATE_ORDERS
from kinrig.io.model import write_model

TOLERANCE = 1e-9


def course_fk(rig: Rig, euler_deg: np.ndarray) -> np.ndarray:
    """(n, 4, 4) world transforms by the course's recursion."""
    world: list[np.ndarray | None] = [None] * rig.num_joints

    def compute(i: int) -> np.ndarray:
        if world[i] is None:
            local = np.eye(4)
            orient = Rotation.from_euler("xyz", rig.joint_orients_deg[i], degrees=True).as_matrix()
            order = rig.rotate_orders[i]
            angles = [euler_deg[i, "xyz".index(axis)] for axis in order]
            local[:3, :3] = orient @ Rotation.from_euler(order, angles, degrees=True).as_matrix()
            local[:3, 3] = rig.rest_translations[i]
            parent = rig.parents[i]
            world[i] = local if parent < 0 else compute(parent) @ local
        done = world[i]
        assert done is not None
        return done

    return np.array([compute(i) for i in range(rig.num_joints)])


def mujoco_fk(model: mujoco.MjModel, euler_deg: np.ndarray) -> np.ndarray:
    index = RigIndex.from_model(model)
    data = mujoco.MjData(model)
    index.set_euler(data.qpos, np.radians(euler_deg))
    mujoco.mj_kinematics(model, data)
    world = np.tile(np.eye(4), (index.num_joints, 1, 1))
    world[:, :3, :3] = data.xmat[index.body].reshape(-1, 3, 3)
    world[:, :3, 3] = data.xpos[index.body]
    np.testing.assert_allclose(data.site_xpos[index.site], world[:, :3, 3], atol=TOLERANCE)
    return world


def random_poses(rig: Rig, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rig.rest_euler_deg + rng.uniform(-90, 90, rig.rest_euler_deg.shape) for _ in range(count)]


def assert_parity(rig: Rig, model: mujoco.MjModel, seed: int) -> None:
    for euler in [rig.rest_euler_deg, *random_poses(rig, 20, seed)]:
        expected, actual = course_fk(rig, euler), mujoco_fk(model, euler)
        np.testing.assert_allclose(actual[:, :3, 3], expected[:, :3, 3], rtol=0, atol=TOLERANCE * rig.size())
        np.testing.assert_allclose(actual[:, :3, :3], expected[:, :3, :3], rtol=0, atol=TOLERANCE)


@pytest.mark.parametrize("name", COURSE_BUNDLES)
def test_fk_matches_course_formulas_in_memory_and_from_file(name: str, tmp_path) -> None:
    rig = load_course(name)
    spec, _ = build_spec(rig)
    assert_parity(rig, spec.compile(), seed=1)
    path = tmp_path / "sub dir" / f"{name}.xml"
    write_model(rig, path)
    assert_parity(rig, mujoco.MjModel.from_xml_path(str(path)), seed=2)


def test_every_rotate_order_on_a_synthetic_skeleton(tmp_path) -> None:
    rig = synthetic_rig()
    assert set(rig.rotate_orders) == set(ROTATE_ORDERS)
    spec, _ = build_spec(rig)
    assert_parity(rig, spec.compile(), seed=3)
    write_model(rig, tmp_path / "synthetic.xml")
    assert_parity(rig, mujoco.MjModel.from_xml_path(str(tmp_path / "synthetic.xml")), seed=4)


@pytest.mark.parametrize("name", ["armadillo", "hand"])
def test_skin_transforms_are_global_times_rest_global_inverse(name: str) -> None:
    rig = load_course(name)
    model = build_spec(rig, mesh=False)[0].compile()
    index = RigIndex.from_model(model)
    rest_rotations, rest_positions = rest_frames(model, index)
    rest_world = course_fk(rig, rig.rest_euler_deg)
    for euler in random_poses(rig, 5, seed=5):
        expected = course_fk(rig, euler) @ np.linalg.inv(rest_world)
        data = mujoco.MjData(model)
        index.set_euler(data.qpos, np.radians(euler))
        mujoco.mj_kinematics(model, data)
        linear, offset = skin_transforms(data, index, rest_rotations, rest_positions)
        np.testing.assert_allclose(linear, expected[:, :3, :3], atol=TOLERANCE)
        np.testing.assert_allclose(offset, expected[:, :3, 3], atol=TOLERANCE * rig.size())


def test_numpy_fk_of_the_rig_matches_the_course_recursion() -> None:
    rig = synthetic_rig(seed=7)
    for euler in random_poses(rig, 5, seed=8):
        np.testing.assert_allclose(rig.global_transforms(euler), course_fk(rig, euler), atol=1e-12)
