"""glTF import: kinrig's LBS of an imported character equals glTF's own skinning rule, computed here from the raw
file (pygltflib for the JSON and buffers, numpy for the rule), at rest and at every frame of its animation.

The shared characters (../shared/data/characters, read in place): CesiumMan and RiggedSimple by Cesium
(CC BY 4.0, via KhronosGroup/glTF-Sample-Models), the MakeHuman base human with MPFB2's game-engine rig (CC0).
"""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from conftest import ROOT

from kinrig.core.errors import InputError
from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.rig import Rig
from kinrig.io.clip import root_body
from kinrig.io.gltf_import import read_animation, read_skin, rest_pose
from kinrig.skinning import Skinner

pygltflib = pytest.importorskip("pygltflib")

CHARACTERS = ROOT.parent / "shared" / "data" / "characters"
FILES = {
    "CesiumMan": "CesiumMan/CesiumMan.glb",
    "RiggedSimple": "RiggedSimple/RiggedSimple.gltf",
    "RiggedSimple.glb": "RiggedSimple/RiggedSimple.glb",
    "MPFB2Human": "MPFB2Human/human_game_engine.glb",
}
_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def shared(name: str) -> Path:
    path = CHARACTERS / FILES[name]
    if not path.exists():
        pytest.skip(f"{path} not here (the shared characters)")
    return path


# --- glTF's rule, from the raw file -------------------------------------------------------------------------------


class Raw:
    """The file as pygltflib reads it, with accessors as float64 arrays."""

    def __init__(self, path: Path) -> None:
        self.gltf = pygltflib.GLTF2().load(str(path))
        if path.suffix == ".glb":
            self.blob = self.gltf.binary_blob()
        else:
            self.blob = base64.b64decode(self.gltf.buffers[0].uri.split(",", 1)[1])

    def accessor(self, index: int) -> np.ndarray:
        acc = self.gltf.accessors[index]
        view = self.gltf.bufferViews[acc.bufferView]
        width = _WIDTHS[acc.type]
        dtype = np.dtype(_DTYPES[acc.componentType])
        stride = view.byteStride or dtype.itemsize * width
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        array = np.ndarray((acc.count, width), dtype, self.blob, start, (stride, dtype.itemsize)).astype(np.float64)
        if acc.normalized:
            array /= float(np.iinfo(dtype.type).max)  # type: ignore[type-var]
        return array


def quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def channel_value(keys: np.ndarray, values: np.ndarray, t: float, rotation: bool) -> np.ndarray:
    """A LINEAR sampler at time t: lerp, or slerp on the shorter arc for a rotation (x, y, z, w)."""
    if t <= keys[0]:
        return values[0]
    if t >= keys[-1]:
        return values[-1]
    k = int(np.searchsorted(keys, t, side="right")) - 1
    u = (t - keys[k]) / (keys[k + 1] - keys[k])
    a, b = values[k], values[k + 1]
    if not rotation:
        return (1 - u) * a + u * b
    if a @ b < 0:
        b = -b
    angle = np.arccos(min(1.0, abs(float(a @ b))))
    if angle < 1e-9:
        return (1 - u) * a + u * b
    return (np.sin((1 - u) * angle) * a + np.sin(u * angle) * b) / np.sin(angle)


def animation_times(raw: Raw) -> np.ndarray:
    animation = raw.gltf.animations[0]
    return np.unique(np.concatenate([raw.accessor(s.input)[:, 0] for s in animation.samplers]))


def gltf_rule(raw: Raw, t: float | None) -> np.ndarray:
    """v' = Σ w_i · G_i · IBM_i · v over every primitive of every skinned mesh node, G from the nodes' TRS
    (or matrix) with the first animation at time t (None: the nodes as stored)."""
    gltf = raw.gltf
    trs: dict[int, list[np.ndarray]] = {}
    for i, node in enumerate(gltf.nodes):
        trs[i] = [
            np.array(node.translation or [0.0, 0.0, 0.0]),
            np.array(node.rotation or [0.0, 0.0, 0.0, 1.0]),
            np.array(node.scale or [1.0, 1.0, 1.0]),
        ]
    if t is not None:
        animation = gltf.animations[0]
        for channel in animation.channels:
            sampler = animation.samplers[channel.sampler]
            assert sampler.interpolation == "LINEAR"
            slot = {"translation": 0, "rotation": 1, "scale": 2}[channel.target.path]
            keys = raw.accessor(sampler.input)[:, 0]
            trs[channel.target.node][slot] = channel_value(keys, raw.accessor(sampler.output), t, slot == 1)
    world: dict[int, np.ndarray] = {}

    def visit(i: int, parent: np.ndarray) -> None:
        node = gltf.nodes[i]
        if node.matrix:
            matrix = np.array(node.matrix, dtype=np.float64).reshape(4, 4).T
        else:
            matrix = np.eye(4)
            matrix[:3, :3] = quat_matrix(trs[i][1]) * trs[i][2]
            matrix[:3, 3] = trs[i][0]
        world[i] = parent @ matrix
        for child in node.children or []:
            visit(child, world[i])

    for root in gltf.scenes[gltf.scene or 0].nodes:
        visit(root, np.eye(4))
    out = []
    for node in gltf.nodes:
        if node.mesh is None or node.skin is None:
            continue
        skin = gltf.skins[node.skin]
        ibm = raw.accessor(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
        joint_matrices = np.stack([world[j] for j in skin.joints]) @ ibm
        for primitive in gltf.meshes[node.mesh].primitives:
            positions = raw.accessor(primitive.attributes.POSITION)
            sets = [k for k in (0, 1) if getattr(primitive.attributes, f"JOINTS_{k}", None) is not None]
            joints = np.hstack([raw.accessor(getattr(primitive.attributes, f"JOINTS_{k}")) for k in sets])
            joints = joints.astype(np.int64)
            weights = np.hstack([raw.accessor(getattr(primitive.attributes, f"WEIGHTS_{k}")) for k in sets])
            blended = np.einsum("vk,vkij->vij", weights, joint_matrices[joints])
            out.append(np.einsum("vij,vj->vi", blended[:, :3, :3], positions) + blended[:, :3, 3])
    return np.concatenate(out)


# --- kinrig's side ------------------------------------------------------------------------------------------------


class KinrigSkin:
    """kinrig's LBS of the imported rig on its MuJoCo model: a pose is Euler degrees and the root's translation."""

    def __init__(self, rig: Rig) -> None:
        self.model = build_model(rig, mesh=False)
        self.index = RigIndex.from_model(self.model)
        self.skinner = Skinner(self.model, rig.vertices, rig.faces, rig.weights)
        self.data = mujoco.MjData(self.model)
        self.root = root_body(self.model)

    def positions(self, euler_deg: np.ndarray, root: np.ndarray, translations: np.ndarray | None = None) -> np.ndarray:
        """Skinned at the pose; ``translations`` (n, 3): every joint's body offset too (bones of other lengths)."""
        self.data.qpos[self.index.qpos] = np.radians(euler_deg)
        if translations is not None:
            self.model.body_pos[self.index.body] = translations
        self.model.body_pos[self.root] = root
        mujoco.mj_kinematics(self.model, self.data)
        return np.array(self.skinner.positions(self.data), dtype=np.float64)


@pytest.mark.parametrize("name", list(FILES))
def test_lbs_of_the_imported_rest_and_every_animation_frame_is_gltfs_rule(name: str) -> None:
    path = shared(name)
    skin = read_skin(path)
    rig = skin.rig
    raw = Raw(path)
    size = rig.size()
    kinrig = KinrigSkin(rig)
    assert rig.vertices.shape[0] == len(gltf_rule(raw, None))
    rest = rest_pose(skin)
    error = np.abs(kinrig.positions(rest.euler_deg, rest.root) - gltf_rule(raw, None)).max()
    assert error <= 1e-6 * size, error / size
    _, times, pose = read_animation(skin)
    expected_times = animation_times(raw)
    np.testing.assert_allclose(times, expected_times - expected_times[0], atol=1e-12)
    assert len(times) >= 3
    worst = rigid = 0.0
    for k, t in enumerate(expected_times):
        expected = gltf_rule(raw, float(t))
        got = kinrig.positions(pose.euler_deg[k], pose.root[k], pose.translations[k])
        worst = max(worst, float(np.abs(got - expected).max()))
        rigid = max(rigid, float(np.abs(kinrig.positions(pose.euler_deg[k], pose.root[k]) - expected).max()))
    assert worst <= 1e-6 * size, worst / size
    # a kinrig clip keeps the bones' rest lengths: exact where the animation does too; CesiumMan's animation
    # moves its arms' and legs' joints off their bind offsets (constant over the walk), which Pose.stretch reports
    if name == "CesiumMan":
        assert 1e-3 < pose.stretch < 5e-3 and rigid <= 2 * pose.stretch
    else:
        assert pose.stretch < 1e-6 * size and rigid <= 1e-6 * size, (pose.stretch, rigid)


# --- bad files ----------------------------------------------------------------------------------------------------


def critter_files(tmp_path: Path) -> tuple[dict[str, Any], bytearray]:
    """kinrig's own export of the bundled critter (JSON, binary buffer): a valid skinned glTF to break."""
    from kinrig.io.bundle import load_bundle
    from kinrig.io.gltf import gltf_document
    from kinrig.io.paths import default_bundle

    document, binary = gltf_document(load_bundle(default_bundle()))
    return document, bytearray(binary)


def write_split(folder: Path, document: dict[str, Any], binary: bytes, uri: str = "critter.bin") -> Path:
    """A .gltf with its buffer in a file of its own, named by ``uri``."""
    folder.mkdir(parents=True, exist_ok=True)
    document = json.loads(json.dumps(document))
    document["buffers"][0]["uri"] = uri
    (folder / "critter.bin").write_bytes(binary)
    path = folder / "critter.gltf"
    path.write_text(json.dumps(document))
    return path


def accessor_bytes(document: dict[str, Any], binary: bytearray, index: int, dtype: type) -> np.ndarray:
    """A writable view of accessor ``index``'s elements in ``binary``."""
    acc = document["accessors"][index]
    view = document["bufferViews"][acc["bufferView"]]
    width = _WIDTHS[acc["type"]]
    return np.frombuffer(binary, dtype=dtype, count=acc["count"] * width, offset=view["byteOffset"]).reshape(-1, width)


def test_the_critters_export_reads_back_from_a_split_gltf(tmp_path: Path) -> None:
    document, binary = critter_files(tmp_path)
    skin = read_skin(write_split(tmp_path / "ok", document, bytes(binary)))
    assert skin.rig.num_joints == len(document["skins"][0]["joints"])


def _mutations() -> dict[str, tuple[Any, str]]:
    def no_skin(d: dict[str, Any], b: bytearray) -> None:
        del d["nodes"][-1]["skin"]

    def two_roots(d: dict[str, Any], b: bytearray) -> None:
        d["skins"][0]["joints"][1] = len(d["nodes"]) - 1  # the mesh node: beside the root, not below it

    def weights_off(d: dict[str, Any], b: bytearray) -> None:
        attributes = d["meshes"][0]["primitives"][0]["attributes"]
        accessor_bytes(d, b, attributes["WEIGHTS_0"], np.float32)[5] *= 1.5

    def nan_position(d: dict[str, Any], b: bytearray) -> None:
        attributes = d["meshes"][0]["primitives"][0]["attributes"]
        accessor_bytes(d, b, attributes["POSITION"], np.float32)[7, 1] = np.nan

    def bad_accessor(d: dict[str, Any], b: bytearray) -> None:
        d["accessors"][d["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["count"] = 10**7

    def compressed(d: dict[str, Any], b: bytearray) -> None:
        d["extensionsRequired"] = ["KHR_draco_mesh_compression"]

    def cycle(d: dict[str, Any], b: bytearray) -> None:
        d["nodes"][1].setdefault("children", []).append(0)

    return {
        "no skin": (no_skin, "no skinned mesh"),
        "joints not a tree": (two_roots, "not one tree"),
        "weights": (weights_off, "do not sum to 1"),
        "NaN": (nan_position, "NaN"),
        "accessor": (bad_accessor, "do not fit"),
        "cycle": (cycle, "cycle"),
        "extension": (compressed, "extensions kinrig does not read: KHR_draco_mesh_compression"),
    }


@pytest.mark.parametrize("case", list(_mutations()))
def test_a_broken_file_is_one_line_naming_the_file_and_the_defect(case: str, tmp_path: Path) -> None:
    mutate, message = _mutations()[case]
    document, binary = critter_files(tmp_path)
    mutate(document, binary)
    path = write_split(tmp_path / "bad", document, bytes(binary))
    with pytest.raises(InputError) as raised:
        read_skin(path)
    text = str(raised.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text, text


@pytest.mark.parametrize(
    ("uri", "message"),
    [
        ("missing.bin", "not found"),
        ("../critter.bin", "outside"),
        ("/etc/passwd", "beside"),
        ("http://x/b.bin", "beside"),
    ],
)
def test_a_missing_buffer_or_one_outside_the_folder_is_refused(uri: str, message: str, tmp_path: Path) -> None:
    document, binary = critter_files(tmp_path)
    (tmp_path / "critter.bin").write_bytes(bytes(binary))  # a real file just outside the glTF's folder
    path = write_split(tmp_path / "inner", document, bytes(binary), uri)
    with pytest.raises(InputError, match=message) as raised:
        read_skin(path)
    assert str(raised.value).startswith(f"{path}: ")


def test_joints_named_as_the_models_own_bodies_are_renamed(tmp_path: Path) -> None:
    document, binary = critter_files(tmp_path)
    document["nodes"][0]["name"], document["nodes"][3]["name"] = "world", "target_0"
    skin = read_skin(write_split(tmp_path / "names", document, bytes(binary)))
    assert skin.rig.names is not None and skin.rig.names[0] == "world_0" and skin.rig.names[3] == "target_0_3"
    build_model(skin.rig)  # compiles: no name clashes with the world body or the handles' targets


def _ibm_accessor(document: dict[str, Any], binary: bytearray) -> np.ndarray:
    index = document["skins"][0]["inverseBindMatrices"]
    return accessor_bytes(document, binary, index, np.float32)


def test_a_skeleton_under_a_scaled_turned_parent_with_two_primitives_skins_as_gltf_says(tmp_path: Path) -> None:
    """Mixamo's layout: the skeleton under a non-joint 'Armature' node turned and scaled by 0.01, the inverse bind
    matrices scaled to match, the mesh in two primitives; rest and every animation frame against glTF's rule."""
    from kinrig.io.bundle import load_bundle
    from kinrig.io.gltf import glb_bytes, gltf_document
    from kinrig.io.paths import default_bundle

    rig = load_bundle(default_bundle())
    rng = np.random.default_rng(5)
    times = np.arange(6) / 10.0
    euler = np.radians(rig.rest_euler_deg) + rng.uniform(-0.6, 0.6, (6, rig.num_joints, 3))
    travel = rig.rest_translations[rig.root] + rng.uniform(-0.2, 0.2, (6, 3))
    document, raw_binary = gltf_document(rig, times=times, euler=euler, root=travel)
    binary = bytearray(raw_binary)
    n = rig.num_joints
    armature = np.eye(4)
    turn = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # 90° about y
    armature[:3, :3] = 0.01 * turn
    armature[:3, 3] = [0.3, 0.0, -0.2]
    ibm = _ibm_accessor(document, binary).reshape(n, 4, 4).transpose(0, 2, 1).astype(np.float64)
    scaled = (ibm @ np.linalg.inv(armature)).transpose(0, 2, 1).reshape(n, 16)
    _ibm_accessor(document, binary)[:] = scaled.astype(np.float32)
    top = document["scenes"][0]["nodes"]
    document["nodes"].append(
        {"name": "Armature", "children": [rig.root], "rotation": [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]}
    )
    document["nodes"][-1]["scale"] = [0.01, 0.01, 0.01]
    document["nodes"][-1]["translation"] = [0.3, 0.0, -0.2]
    document["scenes"][0]["nodes"] = [top[0], len(document["nodes"]) - 1]
    primitive = document["meshes"][0]["primitives"][0]
    faces = document["accessors"][primitive["indices"]]
    half = faces["count"] // 6 * 3
    second = dict(faces, count=faces["count"] - half, byteOffset=half * (2 if faces["componentType"] == 5123 else 4))
    document["accessors"][primitive["indices"]] = dict(faces, count=half)
    document["accessors"].append(second)
    document["meshes"][0]["primitives"].append(dict(primitive, indices=len(document["accessors"]) - 1))
    path = tmp_path / "armature.glb"
    path.write_bytes(glb_bytes(document, bytes(binary)))

    skin = read_skin(path)
    raw = Raw(path)
    size = skin.rig.size()
    assert skin.rig.vertices.shape[0] == 2 * rig.vertices.shape[0]  # each primitive's vertices
    kinrig = KinrigSkin(skin.rig)
    rest = rest_pose(skin)
    assert np.abs(kinrig.positions(rest.euler_deg, rest.root) - gltf_rule(raw, None)).max() <= 1e-6 * size
    _, _, pose = read_animation(skin)
    assert pose.stretch < 1e-6 * size
    for k, t in enumerate(animation_times(raw)):
        error = np.abs(kinrig.positions(pose.euler_deg[k], pose.root[k]) - gltf_rule(raw, float(t))).max()
        assert error <= 1e-6 * size, (k, error / size)
