"""glTF export: the Khronos validator on exported characters, and glTF's own skinning rule read back with an
independent reader (pygltflib) equal to kinrig's LBS of the same poses."""

from __future__ import annotations

import base64
import json
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from conftest import ROOT as REPO_ROOT
from conftest import course_config, random_poses

from kinrig.cli import main
from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_qpos
from kinrig.core.rig import Rig, SkinWeights
from kinrig.core.rotations import axis_rotation
from kinrig.io.clip import Clip, clip_from_poses, read_clip
from kinrig.io.gltf import Z_UP_TO_Y_UP, gltf_document, influence_width, influences, write_gltf
from kinrig.io.paths import default_bundle
from kinrig.scene.character import Character, load_character
from kinrig.scene.stage import upright_turn
from kinrig.skinning import Skinner

pygltflib = pytest.importorskip("pygltflib")
VALIDATOR = REPO_ROOT / "tools" / "gltf_validate.mjs"
FRAMES = (0, 3, 7, 11)  # clip frames compared with LBS


def validate(*paths: Path) -> list[dict[str, Any]]:
    """The Khronos glTF Validator's report of each file (tools/gltf_validate.mjs)."""
    if shutil.which("node") is None or not (REPO_ROOT / "tools/gltf/node_modules/gltf-validator").is_dir():
        pytest.skip("the glTF validator is not installed (sh tools/setup-system.sh --test)")
    result = subprocess.run(["node", str(VALIDATOR), *map(str, paths)], capture_output=True, text=True, timeout=120)
    assert result.returncode in (0, 1), result.stderr
    return [json.loads(line) for line in result.stdout.splitlines()]


def character_of(name: str) -> Character:
    path = default_bundle() if name == "critter" else course_config(name)
    return load_character(path)


def random_clip_poses(model: mujoco.MjModel, count: int, seed: int) -> np.ndarray:
    """Poses within the joint ranges (free hinges: ±35° about rest), the first at rest."""
    poses = random_poses(model, count, seed, spread_deg=35.0)
    poses[0] = rest_qpos(model)  # the first frame at rest
    return poses


# --- an independent reading of the file: pygltflib for the structure, numpy for the accessors -------------------

_DTYPES = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTHS = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def load_gltf(path: Path) -> tuple[Any, bytes]:
    gltf = pygltflib.GLTF2().load(str(path))
    if path.suffix == ".glb":
        blob = gltf.binary_blob()
    else:
        uri = gltf.buffers[0].uri
        blob = base64.b64decode(uri.split(",", 1)[1])
    return gltf, blob


def accessor(gltf: Any, blob: bytes, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    width = _WIDTHS[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    array = np.frombuffer(blob, dtype=_DTYPES[acc.componentType], count=acc.count * width, offset=start)
    return array.reshape(acc.count, width).astype(np.float64)


def quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def gltf_skinned_vertices(gltf: Any, blob: bytes, frame: int | None) -> np.ndarray:
    """glTF's skinning rule at animation keyframe ``frame`` (None: the nodes as stored)."""
    local: dict[int, list[np.ndarray]] = {}
    for i, node in enumerate(gltf.nodes):
        local[i] = [np.array(node.translation or [0.0, 0.0, 0.0]), np.array(node.rotation or [0.0, 0.0, 0.0, 1.0])]
    if frame is not None:
        animation = gltf.animations[0]
        for channel in animation.channels:
            sampler = animation.samplers[channel.sampler]
            slot = {"translation": 0, "rotation": 1}[channel.target.path]
            local[channel.target.node][slot] = accessor(gltf, blob, sampler.output)[frame]
    world: dict[int, np.ndarray] = {}

    def visit(i: int, parent: np.ndarray) -> None:
        matrix = np.eye(4)
        matrix[:3, :3] = quat_matrix(*local[i][1])
        matrix[:3, 3] = local[i][0]
        world[i] = parent @ matrix
        for child in gltf.nodes[i].children or []:
            visit(child, world[i])

    for root in gltf.scenes[gltf.scene].nodes:
        visit(root, np.eye(4))
    skin = gltf.skins[0]
    inverse_bind = accessor(gltf, blob, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    joint_matrices = np.stack([world[j] for j in skin.joints]) @ inverse_bind
    primitive = gltf.meshes[0].primitives[0]
    positions = accessor(gltf, blob, primitive.attributes.POSITION)
    sets = [("JOINTS_0", "WEIGHTS_0")] + (
        [("JOINTS_1", "WEIGHTS_1")] if getattr(primitive.attributes, "JOINTS_1", None) else []
    )
    joints = np.hstack([accessor(gltf, blob, getattr(primitive.attributes, j)) for j, _ in sets]).astype(np.int64)
    weights = np.hstack([accessor(gltf, blob, getattr(primitive.attributes, w)) for _, w in sets])
    homogeneous = np.hstack([positions, np.ones((len(positions), 1))])
    blended = np.einsum("vk,vkij->vij", weights, joint_matrices[joints])
    return np.einsum("vij,vj->vi", blended, homogeneous)[:, :3]


def kinrig_lbs(rig: Rig, clip: Clip, k: int) -> np.ndarray:
    """kinrig's LBS (float64) of clip frame ``k`` on the rig in its own frame (root travel applied by
    ``Clip.apply``), with the file's ≤ 4 (or 8) weights per vertex."""
    model = build_model(rig, mesh=False)
    joints, weights = influences(rig, influence_width(rig))
    vertex = np.repeat(np.arange(rig.vertices.shape[0]), joints.shape[1])
    truncated = SkinWeights.from_triples(vertex, joints.ravel(), weights.ravel(), rig.vertices.shape[0], rig.num_joints)
    skinner = Skinner(model, rig.vertices, rig.faces, truncated)  # bound at rest, before the root moves
    data = mujoco.MjData(model)
    clip.apply(data, k, model)
    mujoco.mj_kinematics(model, data)
    return np.asarray(skinner.deform(data, "lbs")[0], dtype=np.float64)


# --- tests ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["critter", "armadillo", "dragon"])
def test_exported_clips_pass_the_validator_and_skin_as_kinrig_does(name: str, tmp_path: Path) -> None:
    character = character_of(name)
    rig, model = character.rig, character.model
    poses = random_clip_poses(model, 12, seed=len(name))
    root = None
    if name == "critter":  # the critter also travels: the root's translation channel
        root = rig.rest_translations[rig.root] + np.linspace(0, 0.3, 12)[:, None] * [1.0, -0.5, 0.2]
    clip = clip_from_poses(model, np.arange(12) / 15.0, poses, root=root, fps=15, character=character.source)
    clip_path = tmp_path / "clip.csv"
    clip.write(clip_path)
    glb, gltf_path = tmp_path / f"{name}.glb", tmp_path / f"{name}.gltf"
    for out in (glb, gltf_path):
        assert main(["export", str(character.source), "--clip", str(clip_path), "-o", str(out)]) == 0
    for report in validate(glb, gltf_path):
        assert (report["errors"], report["warnings"]) == (0, 0), report["messages"]
    turn = Z_UP_TO_Y_UP @ upright_turn(rig.vertices)[0]
    size = rig.size()
    expected = {k: kinrig_lbs(rig, clip, k) @ turn.T for k in FRAMES}
    for path in (glb, gltf_path):
        gltf, blob = load_gltf(path)
        assert [n.name for n in gltf.nodes[: rig.num_joints]] == [rig.joint_name(j) for j in range(rig.num_joints)]
        assert len(gltf.animations[0].channels) == rig.num_joints + 1
        for k in FRAMES:
            error = np.abs(gltf_skinned_vertices(gltf, blob, k) - expected[k]).max()
            assert error < 1e-5 * size, (path.name, k, error / size)


def test_the_rest_and_a_solved_pose_export_as_node_transforms(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    character = character_of("critter")
    rig = character.rig
    turn = Z_UP_TO_Y_UP @ upright_turn(rig.vertices)[0]
    assert main(["export", "-o", str(tmp_path / "rest.glb")]) == 0
    gltf, blob = load_gltf(tmp_path / "rest.glb")
    assert not gltf.animations
    np.testing.assert_allclose(gltf_skinned_vertices(gltf, blob, None), rig.vertices @ turn.T, atol=1e-6 * rig.size())
    # a 'kinrig solve' output: the Euler block (degrees), one line
    euler = np.degrees(random_clip_poses(character.model, 2, seed=9)[1][character.index.qpos])
    (tmp_path / "pose.txt").write_text(" ".join(repr(float(v)) for v in euler.ravel()) + "\n")
    assert main(["export", "--pose", str(tmp_path / "pose.txt"), "-o", str(tmp_path / "posed.gltf")]) == 0
    (report,) = validate(tmp_path / "posed.gltf")
    assert (report["errors"], report["warnings"]) == (0, 0), report["messages"]
    gltf, blob = load_gltf(tmp_path / "posed.gltf")
    qpos = rest_qpos(character.model)
    qpos[character.index.qpos] = np.radians(euler)
    clip = clip_from_poses(character.model, [0.0], qpos[None])
    expected = kinrig_lbs(rig, clip, 0) @ turn.T
    assert np.abs(gltf_skinned_vertices(gltf, blob, None) - expected).max() < 1e-5 * rig.size()


def test_bad_export_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    pose = tmp_path / "pose.txt"
    pose.write_text("1 2 3\n")
    assert main(["export", "--pose", str(pose), "-o", str(tmp_path / "x.glb")]) == 2
    assert f"{pose}: expected 117 Euler angles" in capsys.readouterr().err
    pose.write_text("0 " * 100 + "\n" + "0 " * 16 + "x\n")
    assert main(["export", "--pose", str(pose), "-o", str(tmp_path / "x.glb")]) == 2
    assert f"{pose}:2: 'x' is not a number" in capsys.readouterr().err
    clip = tmp_path / "c.csv"
    clip.write_text("t,joint_17_z\n0,1\n0,2\n")
    assert main(["export", "--clip", str(clip), "-o", str(tmp_path / "x.glb")]) == 2
    assert f"{clip}:3: t = 0 does not increase" in capsys.readouterr().err
    assert main(["export", "-o", str(tmp_path / "x.obj")]) == 2
    assert "must end in .glb, .gltf, .bvh" in capsys.readouterr().err
    assert not list(tmp_path.glob("x.*"))


def test_influences_are_four_and_sum_to_one_in_float32() -> None:
    rig = character_of("armadillo").rig  # the course's weights have up to 5 influences
    assert rig.weights is not None and np.bincount(rig.weights.vertex).max() > 4
    joints, weights = influences(rig)
    assert joints.shape == weights.shape == (rig.vertices.shape[0], 4)
    single = weights.astype(np.float32)
    assert np.abs(single.astype(np.float64).sum(axis=1) - 1.0).max() < 2e-7
    assert (joints[weights == 0] == 0).all() and (np.diff(weights, axis=1) <= 1e-7).all()
    dense = rig.weights.dense()
    top = np.argmax(dense, axis=1)
    assert (joints[:, 0] == top).all()


def test_the_validator_reports_a_broken_file(tmp_path: Path) -> None:
    """The validation tests can fail: a wrong POSITION bound is reported."""
    rig = character_of("critter").rig
    document, binary = gltf_document(rig)
    position = document["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    document["accessors"][position]["max"][0] += 0.5
    write_gltf(tmp_path / "broken.glb", document, binary)
    (report,) = validate(tmp_path / "broken.glb")
    assert report["errors"] > 0 and any("ACCESSOR_MAX_MISMATCH" in m for m in report["messages"])


def test_the_demo_animation_leaves_as_gltf(tmp_path: Path) -> None:
    """The issue's end-to-end check: ``render --demo --clip``, then ``export --clip`` (the clip names the
    character): the validator is silent and the file skins as kinrig does."""
    clip_path, glb = tmp_path / "c.csv", tmp_path / "c.glb"
    assert main(["render", "--demo", "--clip", str(clip_path), "-o", str(tmp_path / "r"), "--no-progress"]) == 0
    assert main(["export", "--clip", str(clip_path), "-o", str(glb)]) == 0
    (report,) = validate(glb)
    assert (report["errors"], report["warnings"]) == (0, 0), report["messages"]
    character = character_of("critter")
    rig = character.rig
    clip = read_clip(clip_path, character.model)
    assert clip.num_frames == 90
    gltf, blob = load_gltf(glb)
    turn = Z_UP_TO_Y_UP @ upright_turn(rig.vertices)[0]
    for k in (0, 30, 89):
        expected = kinrig_lbs(rig, clip, k) @ turn.T
        assert np.abs(gltf_skinned_vertices(gltf, blob, k) - expected).max() < 1e-5 * rig.size()


def bvh_joint_positions(path: Path) -> tuple[list[str], np.ndarray]:
    """(joint names, (T, n, 3) world positions) by reading a BVH as BVH readers do: per joint
    M = M_parent · T(offset) · R_1 · R_2 · R_3 for its channels in the listed order (the root also T(position))."""
    tokens = path.read_text().split()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    k = 1  # after HIERARCHY
    while tokens[k] != "MOTION":
        word = tokens[k]
        if word in ("ROOT", "JOINT"):
            names.append(tokens[k + 1])
            parents.append(stack[-1] if stack else -1)
            k += 2
        elif word == "End":  # End Site { OFFSET x y z }: skipped
            k += 8
        elif word == "{":
            stack.append(len(names) - 1)
            k += 1
        elif word == "}":
            stack.pop()
            k += 1
        elif word == "OFFSET":
            offsets.append(np.array([float(v) for v in tokens[k + 1 : k + 4]]))
            k += 4
        elif word == "CHANNELS":
            count = int(tokens[k + 1])
            channels.append(tokens[k + 2 : k + 2 + count])
            k += 2 + count
        else:
            raise AssertionError(f"unexpected BVH token {word!r}")
    frames = int(tokens[k + 2])
    values = np.array([float(v) for v in tokens[k + 6 :]]).reshape(frames, -1)
    positions = np.zeros((frames, len(names), 3))
    for f in range(frames):
        column = 0
        world: list[np.ndarray] = []
        for j, listed in enumerate(channels):
            local = np.eye(4)
            local[:3, 3] = offsets[j]
            for channel in listed:
                value = values[f, column]
                column += 1
                if channel.endswith("position"):
                    local[:3, 3] += value * np.eye(3)["XYZ".index(channel[0])]
                else:
                    turn = np.eye(4)
                    turn[:3, :3] = axis_rotation(channel[0].lower(), math.radians(value))
                    local = local @ turn
            world.append(local if parents[j] < 0 else world[parents[j]] @ local)
            positions[f, j] = world[j][:3, 3]
    return names, positions


def test_a_bvh_of_the_clip_moves_the_joints_as_kinrig_does(tmp_path: Path) -> None:
    """BVH FK (a reader's composition of each joint's channels) equals MuJoCo's joint positions, up-turned."""
    character = character_of("critter")
    rig, model = character.rig, character.model
    poses = random_clip_poses(model, 6, seed=11)
    root = rig.rest_translations[rig.root] + np.linspace(0, 0.2, 6)[:, None] * [0.0, 1.0, 0.0]
    clip = clip_from_poses(model, np.arange(6) / 15.0, poses, root=root, fps=15)
    clip.write(tmp_path / "c.csv")
    bvh = tmp_path / "c.bvh"
    assert main(["export", "--clip", str(tmp_path / "c.csv"), "-o", str(bvh)]) == 0
    names, positions = bvh_joint_positions(bvh)
    order = [names.index(rig.joint_name(j)) for j in range(rig.num_joints)]
    bundle_model = build_model(rig, mesh=False)
    data = mujoco.MjData(bundle_model)
    index = RigIndex.from_model(bundle_model)
    turn = Z_UP_TO_Y_UP @ upright_turn(rig.vertices)[0]
    for k in range(6):
        clip.apply(data, k, bundle_model)
        mujoco.mj_kinematics(bundle_model, data)
        expected = data.xpos[index.body] @ turn.T
        assert np.abs(positions[k][order] - expected).max() < 1e-6 * rig.size()
