"""Skinning on real MuJoCo models: rest pose, rigid motion, MuJoCo's own skin, the candy wrapper, DQS vs Kavan."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import synthetic_rig

from kinrig.core.errors import KinrigError
from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.normals import vertex_normals
from kinrig.core.pose import reset_to_rest
from kinrig.core.rig import Rig, SkinWeights
from kinrig.core.rotations import matrix_to_quat
from kinrig.skinning import Skinner, lbs
from kinrig.skinning.native import NativeSkin, native_skin_model
from kinrig.skinning.weights import bone_heat_weights

METHODS = ("lbs", "dqs")


@pytest.fixture(scope="module")
def skinned(course_rigs: dict[str, Rig]) -> dict[str, tuple[Rig, mujoco.MjModel]]:
    """The armadillo and the hand, each with its model carrying MuJoCo's skin of the same mesh and weights."""
    return {name: (course_rigs[name], native_skin_model(course_rigs[name])) for name in ("armadillo", "hand")}


@pytest.fixture(scope="module")
def dragon(course_rigs: dict[str, Rig]) -> tuple[Rig, SkinWeights, mujoco.MjModel]:
    """The dragon (shipped without weights) with automatic bone-heat weights and MuJoCo's skin of them."""
    rig = course_rigs["dragon"]
    weights = bone_heat_weights(rig)
    return rig, weights, native_skin_model(rig, weights)


def random_pose(model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator, spread: float) -> None:
    reset_to_rest(model, data)
    data.qpos[:] += rng.uniform(-spread, spread, model.nq)
    mujoco.mj_kinematics(model, data)


@pytest.mark.parametrize("name", ["armadillo", "hand"])
@pytest.mark.parametrize("method", METHODS)
def test_rest_pose_gives_the_rest_mesh(skinned, name, method):
    rig, model = skinned[name]
    skinner = Skinner.from_rig(model, rig)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    positions, normals = skinner.deform(data, method)
    assert np.abs(positions - rig.vertices).max() <= 1e-12
    assert np.abs(normals - vertex_normals(rig.vertices, rig.faces)).max() <= 1e-12


def test_dragon_with_automatic_weights(dragon):
    rig, weights, model = dragon
    assert rig.weights is None  # the course ships none: these are bone heat's
    skinner = Skinner(model, rig.vertices, rig.faces, weights)
    native = NativeSkin(model)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    for method in METHODS:
        assert np.abs(skinner.deform(data, method)[0] - rig.vertices).max() <= 1e-12
    random_pose(model, data, np.random.default_rng(8), spread=0.5)
    positions, normals = skinner.deform(data, "lbs")
    assert np.abs(positions - native.deform(data)[0]).max() <= 1e-5
    dqs_positions, dqs_normals = skinner.deform(data, "dqs")
    assert np.isfinite(dqs_positions).all()
    assert np.abs(np.linalg.norm(dqs_normals, axis=1) - 1).max() <= 1e-9  # unit normals
    # rotated with the blend, they stay near the normals of the deformed triangles (within a few degrees)
    cosine = np.einsum("ij,ij->i", dqs_normals, vertex_normals(dqs_positions, rig.faces))
    assert np.median(cosine) > 0.99 and np.percentile(cosine, 5) > 0.9
    # the two blends agree where one joint dominates and differ (but stay near) elsewhere
    assert np.median(np.linalg.norm(dqs_positions - positions, axis=1)) <= 1e-2 * rig.size()


def rigid_root_case(rig: Rig, seed: int):
    """A model of ``rig`` whose root is turned by its hinges and moved (body_pos/quat edited after the skinner
    took its rest frames), and the rigid map (R, t) that the root underwent."""
    model = build_model(rig)
    skinner = {normals: Skinner.from_rig(model, rig, normals=normals) for normals in ("mesh", "transform")}
    index = RigIndex.from_model(model)
    root, root_body = rig.root, int(index.body[rig.root])
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    rest_r, rest_t = data.xmat[root_body].reshape(3, 3).copy(), data.xpos[root_body].copy()
    rng = np.random.default_rng(seed)
    model.body_pos[root_body] += rng.uniform(-2, 2, 3) * rig.size()
    turn = rng.normal(size=4)
    model.body_quat[root_body] = turn / np.linalg.norm(turn)
    data.qpos[index.qpos[root]] = rng.uniform(-np.pi, np.pi, 3)
    mujoco.mj_kinematics(model, data)
    r = data.xmat[root_body].reshape(3, 3) @ rest_r.T
    t = data.xpos[root_body] - r @ rest_t
    return skinner, data, r, t


@pytest.mark.parametrize("rig_name", ["synthetic", "armadillo"])
@pytest.mark.parametrize("method", METHODS)
def test_rigid_root_motion_moves_every_vertex_rigidly(course_rigs, rig_name, method):
    rig = synthetic_rig(3) if rig_name == "synthetic" else course_rigs[rig_name]
    skinners, data, r, t = rigid_root_case(rig, seed=7)
    assert np.linalg.det(r) == pytest.approx(1.0) and np.abs(r - np.eye(3)).max() > 0.1  # really moved
    expected = rig.vertices @ r.T + t
    expected_normals = vertex_normals(rig.vertices, rig.faces) @ r.T
    for normals, skinner in skinners.items():
        positions, result_normals = skinner.deform(data, method)
        assert np.abs(positions - expected).max() <= 1e-10 * rig.size(), normals
        assert np.abs(result_normals - expected_normals).max() <= 1e-9, normals


@pytest.mark.parametrize("name", ["armadillo", "hand"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_lbs_equals_mujoco_native_skin(skinned, name, dtype):
    rig, model = skinned[name]
    skinner = Skinner.from_rig(model, rig, dtype=dtype, normals="mesh")  # MuJoCo's normals: from the triangles
    native = NativeSkin(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(11)
    for _ in range(5):
        random_pose(model, data, rng, spread=0.8)
        theirs, their_normals = native.deform(data)
        ours, our_normals = skinner.deform(data, "lbs")
        assert np.abs(ours - rig.vertices).max() > 0.01 * rig.size()  # the pose really deforms the mesh
        assert np.abs(ours - theirs).max() <= 1e-5
        # MuJoCo's normals are float32 area-weighted sums too; they differ only at near-degenerate vertices
        assert np.percentile(np.linalg.norm(our_normals - their_normals, axis=1), 99) <= 1e-4


def candy_wrapper(twist: float, samples: int = 41):
    """A cylinder (radius 0.2, along x from 0 to 2) on two bones meeting at x = 1, weights ramping from bone 0
    to bone 1 over 0.5 ≤ x ≤ 1.5; bone 1 twisted by ``twist`` about the cylinder's axis."""
    radius, around = 0.2, 32
    xs = np.linspace(0.0, 2.0, samples)
    angles = np.linspace(0, 2 * np.pi, around, endpoint=False)
    ring = np.stack([np.zeros(around), radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    vertices = np.vstack([ring + [x, 0, 0] for x in xs])
    faces = []
    for i in range(samples - 1):
        for k in range(around):
            a, b = i * around + k, i * around + (k + 1) % around
            faces += [[a, b, b + around], [a, b + around, a + around]]
    w1 = np.clip(vertices[:, 0] - 0.5, 0.0, 1.0)
    count = vertices.shape[0]
    weights = SkinWeights.from_triples(
        np.repeat(np.arange(count), 2), np.tile([0, 1], count), np.stack([1 - w1, w1], axis=1).ravel(), count, 2
    )
    zeros = np.zeros((2, 3))
    rig = Rig(np.array([-1, 0]), np.array([[0.0, 0, 0], [1.0, 0, 0]]), zeros, zeros, ["xyz", "xyz"],
              vertices, np.array(faces), weights, [1])  # fmt: skip
    model = build_model(rig)
    index = RigIndex.from_model(model)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    data.qpos[index.qpos[1, 0]] = twist  # joint 1's x hinge: the cylinder's axis
    mujoco.mj_kinematics(model, data)
    middle = np.abs(vertices[:, 0] - 1.0) < 1e-9
    return rig, model, data, middle, radius


def test_candy_wrapper_lbs_collapses_and_dqs_keeps_the_radius():
    rig, model, data, middle, radius = candy_wrapper(np.pi)
    skinner = Skinner.from_rig(model, rig)
    measured = {}
    for method in METHODS:
        positions, normals = skinner.deform(data, method)
        distance = np.linalg.norm(positions[:, 1:], axis=1)  # from the cylinder's axis
        measured[method] = (distance[middle].mean() / radius, distance.min() / radius, distance.max() / radius)
        assert np.abs(np.linalg.norm(normals, axis=1) - 1).max() <= 1e-9  # unit normals
        if method == "dqs":  # the twisted tube keeps its shape: side normals point away from the axis
            side = np.abs(rig.vertices[:, 0] - rig.vertices[:, 0].mean()) < 0.5
            radial = positions[side, 1:] / distance[side, None]
            assert np.einsum("ij,ij->i", normals[side, 1:], radial).min() > 0.9
    lbs_middle, _, _ = measured["lbs"]
    dqs_middle, dqs_min, dqs_max = measured["dqs"]
    assert lbs_middle < 0.1, measured  # LBS loses most of the radius at the middle (it averages y and -y)
    assert abs(dqs_middle - 1) <= 0.1 and dqs_min >= 0.9 and dqs_max <= 1.1, measured


def quaternion_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.array(
        [
            p[0] * q[0] - p[1:] @ q[1:],
            *(p[0] * q[1:] + q[0] * p[1:] + np.cross(p[1:], q[1:])),
        ]
    )


def kavan_reference(linear, offset, weights: SkinWeights, vertices, ids, rest_normals):
    """Kavan et al.'s algorithm written out per vertex (a literal oracle, not our vectorised blend):
    (positions, normals), the normals being the rest normals turned by each vertex's blended rotation."""
    dense = weights.dense()
    dominant = weights.dominant_joint()
    real = [matrix_to_quat(a) for a in linear]
    dual = [0.5 * quaternion_product(np.array([0.0, *b]), q) for b, q in zip(offset, real, strict=True)]
    result, turned = [], []
    for v in ids:
        blend_r, blend_d = np.zeros(4), np.zeros(4)
        for j in np.flatnonzero(dense[v]):
            sign = -1.0 if real[j] @ real[dominant[v]] < 0 else 1.0
            blend_r += dense[v, j] * sign * real[j]
            blend_d += dense[v, j] * sign * dual[j]
        norm = np.linalg.norm(blend_r)
        r, d = blend_r / norm, blend_d / norm
        rotated = quaternion_product(quaternion_product(r, np.array([0.0, *vertices[v]])), r * [1, -1, -1, -1])
        translation = 2 * quaternion_product(d, r * [1, -1, -1, -1])[1:]
        result.append(rotated[1:] + translation)
        normal = quaternion_product(quaternion_product(r, np.array([0.0, *rest_normals[v]])), r * [1, -1, -1, -1])
        turned.append(normal[1:])
    return np.array(result), np.array(turned)


@pytest.mark.parametrize(("spread", "exact_signs"), [(0.5, False), (np.pi, True)])
def test_dqs_equals_kavan_written_out(skinned, spread, exact_signs):
    """Moderate poses take the shortcut signs (each joint agrees with its parent); uniformly random ones put
    co-influencing joints in opposite hemispheres, so the exact per-vertex signs take over. Both give Kavan's."""
    rig, model = skinned["hand"]
    skinner = Skinner.from_rig(model, rig)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5)
    ids = rng.choice(rig.vertices.shape[0], 300, replace=False)
    for frame in range(1, 5):
        random_pose(model, data, rng, spread)
        positions, normals = skinner.deform(data, "dqs")
        assert skinner._dqs.exact_sign_frames == (frame if exact_signs else 0)
        rest_normals = vertex_normals(rig.vertices, rig.faces)
        expected, expected_normals = kavan_reference(
            *skinner.transforms(data), rig.weights, rig.vertices, ids, rest_normals
        )
        assert np.abs(positions[ids] - expected).max() <= 1e-9 * rig.size()
        assert np.abs(normals[ids] - expected_normals).max() <= 1e-9


def test_dqs_maps_are_rigid(skinned):
    rig, model = skinned["armadillo"]
    skinner = Skinner.from_rig(model, rig)
    data = mujoco.MjData(model)
    random_pose(model, data, np.random.default_rng(2), spread=1.5)
    linear = skinner.maps(data, "dqs").reshape(3, 4, -1)[:, :3].transpose(2, 0, 1)
    gram = linear @ linear.transpose(0, 2, 1)
    assert np.abs(gram - np.eye(3)).max() <= 1e-12
    assert np.abs(np.linalg.det(linear) - 1).max() <= 1e-12


@pytest.mark.parametrize("normals", ["mesh", "transform"])
def test_out_buffers_are_filled_and_returned(skinned, normals):
    rig, model = skinned["hand"]
    skinner = Skinner.from_rig(model, rig, dtype=np.float32, normals=normals)
    data = mujoco.MjData(model)
    random_pose(model, data, np.random.default_rng(4), spread=0.7)
    count = rig.vertices.shape[0]
    layouts = {
        "fortran": skinner.buffers(),
        "c": (np.empty((count, 3), np.float32), np.empty((count, 3), np.float32)),
        "strided": (np.empty((count, 6), np.float32)[:, ::2], np.empty((count, 6), np.float32)[:, 1::2]),
    }
    for method in METHODS:
        fresh = skinner.deform(data, method)
        for name, buffers in layouts.items():
            returned = skinner.deform(data, method, out=buffers)
            assert returned[0] is buffers[0] and returned[1] is buffers[1], name
            np.testing.assert_array_equal(returned[0], fresh[0])
            np.testing.assert_array_equal(returned[1], fresh[1])
            alone = skinner.positions(data, method, out=buffers[0])  # positions without normals: the same
            assert alone is buffers[0]
            np.testing.assert_array_equal(alone, fresh[0])
        np.testing.assert_array_equal(skinner.positions(data, method), fresh[0])
        assert np.abs(np.linalg.norm(fresh[1], axis=1) - 1).max() <= 1e-5
    with pytest.raises(ValueError, match="out normals must be a"):
        skinner.deform(data, out=(layouts["c"][0], np.empty((count, 3))))  # float64 for a float32 skinner


def test_transformed_normals_stay_close_to_mesh_normals(skinned):
    rig, model = skinned["armadillo"]
    mesh, moved = (Skinner.from_rig(model, rig, normals=n) for n in ("mesh", "transform"))
    data = mujoco.MjData(model)
    random_pose(model, data, np.random.default_rng(9), spread=0.5)
    for method in METHODS:
        exact, approximate = mesh.deform(data, method)[1], moved.deform(data, method)[1]
        cosine = np.einsum("ij,ij->i", exact, approximate)
        assert np.median(cosine) > 0.99 and np.percentile(cosine, 5) > 0.9  # within a few degrees


def test_sparse_weight_storage_gives_the_same_frames(skinned, monkeypatch):
    """Rigs too big for a dense weight matrix use scipy CSR; force that path and compare."""
    rig, model = skinned["hand"]
    dense = Skinner.from_rig(model, rig)
    monkeypatch.setattr(lbs, "DENSE_LIMIT", 0)
    sparse = Skinner.from_rig(model, rig)
    assert sparse._lbs._sparse is not None and dense._lbs._sparse is None
    data = mujoco.MjData(model)
    for spread in (0.5, np.pi):  # the second also takes DQS's exact-sign path
        random_pose(model, data, np.random.default_rng(6), spread)
        for method in METHODS:
            for ours, theirs in zip(sparse.deform(data, method), dense.deform(data, method), strict=True):
                assert np.abs(ours - theirs).max() <= 1e-12


def test_bad_arguments_are_named(skinned):
    rig, model = skinned["hand"]
    skinner = Skinner.from_rig(model, rig)
    data = mujoco.MjData(model)
    with pytest.raises(ValueError, match="method"):
        skinner.deform(data, "slerp")
    with pytest.raises(ValueError, match="out positions"):
        skinner.deform(data, out=(np.empty((3, 3)), np.empty((3, 3))))
    with pytest.raises(ValueError, match="dtype must be float32 or float64"):
        Skinner.from_rig(model, rig, dtype=np.float16)
    with pytest.raises(ValueError, match="normals must be one of"):
        Skinner.from_rig(model, rig, normals="flat")
    with pytest.raises(ValueError, match="weights are for"):
        Skinner(model, rig.vertices[:-1], rig.faces[:10], rig.weights)
    with pytest.raises(ValueError, match="faces refer to vertices"):
        Skinner(model, rig.vertices, rig.faces + rig.vertices.shape[0], rig.weights)
    with pytest.raises(KinrigError, match="kinrig weights"):
        Skinner(model, rig.vertices, rig.faces, None)
