"""Round trips through glTF: import(export(critter)) skins as the critter does at every clip frame, and
export(import(character)) writes the same skeleton, mesh and weights back, validator-clean."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import ROOT, random_poses
from test_export import validate
from test_gltf_import import KinrigSkin, shared

from kinrig.cli import main
from kinrig.core.mjcf import build_model
from kinrig.io.clip import Clip, clip_from_poses, read_clip
from kinrig.io.gltf import Z_UP_TO_Y_UP
from kinrig.io.gltf_import import read_animation, read_skin
from kinrig.io.paths import default_bundle
from kinrig.scene.character import load_character
from kinrig.scene.stage import upright_turn
from kinrig.skinning import Skinner


def critter_clips(tmp_path: Path) -> list[Path]:
    """The critter's wave (hardware/critter_wave.csv) and random poses that travel (the root's translation)."""
    character = load_character(default_bundle(), verbose=False)
    model, rig = character.model, character.rig
    poses = np.tile(model.key_qpos[0], (12, 1))
    poses[:, character.index.qpos.ravel()] = random_poses(model, 12, seed=3)[:, character.index.qpos.ravel()]
    root = rig.rest_translations[rig.root] + np.linspace(0, 0.3, 12)[:, None] * [1.0, -0.5, 0.2]
    travel = clip_from_poses(model, np.arange(12) / 15.0, poses, root=root, fps=15, character=character.source)
    path = tmp_path / "travel.csv"
    travel.write(path)
    return [ROOT / "hardware" / "critter_wave.csv", path]


class CritterSkin:
    """The critter's own LBS (its bundle, its weights) at a clip's frames."""

    def __init__(self) -> None:
        self.rig = load_character(default_bundle(), verbose=False).rig
        self.model = build_model(self.rig, mesh=False)
        self.skinner = Skinner(self.model, self.rig.vertices, self.rig.faces, self.rig.weights)
        self.data = mujoco.MjData(self.model)

    def positions(self, clip: Clip, k: int) -> np.ndarray:
        clip.apply(self.data, k, self.model)
        mujoco.mj_kinematics(self.model, self.data)
        return np.array(self.skinner.positions(self.data), dtype=np.float64)


@pytest.mark.parametrize("which", [0, 1], ids=["wave", "travel"])
def test_import_of_the_exported_critter_skins_as_the_critter(which: int, tmp_path: Path) -> None:
    clip_path = critter_clips(tmp_path)[which]
    out = tmp_path / "critter.glb"
    assert main(["export", str(default_bundle()), "--clip", str(clip_path), "-o", str(out)]) == 0
    critter = CritterSkin()
    rig = critter.rig
    clip = read_clip(clip_path, critter.model)
    turn = Z_UP_TO_Y_UP @ upright_turn(rig.vertices)[0]  # how export stands the z-up critter in glTF's y-up
    skin = read_skin(out)
    assert skin.rig.names == rig.names and np.array_equal(skin.rig.parents, rig.parents)
    _, times, pose = read_animation(skin)
    assert times.size == clip.num_frames
    imported = KinrigSkin(skin.rig)
    size = rig.size()
    for k in range(clip.num_frames):
        expected = critter.positions(clip, k) @ turn.T
        error = np.abs(imported.positions(pose.euler_deg[k], pose.root[k]) - expected).max()
        assert error <= 1e-6 * size, (k, error / size)


@pytest.mark.parametrize("name", ["CesiumMan", "MPFB2Human", "RiggedSimple"])
def test_export_of_an_imported_character_writes_it_back(name: str, tmp_path: Path) -> None:
    path = shared(name)
    out = tmp_path / "back.glb"
    assert main(["export", str(path), "-o", str(out), "-o", str(tmp_path / "back.gltf")]) == 0
    first, second = read_skin(path).rig, read_skin(out).rig
    size = first.size()
    assert second.names == first.names and np.array_equal(second.parents, first.parents)
    np.testing.assert_allclose(second.global_transforms(), first.global_transforms(), atol=1e-6 * size)
    np.testing.assert_allclose(second.vertices, first.vertices, atol=1e-6 * size)
    assert np.array_equal(second.faces, first.faces)
    assert first.weights is not None and second.weights is not None
    np.testing.assert_allclose(second.weights.dense(), first.weights.dense(), atol=1e-6)
    for report in validate(out, tmp_path / "back.gltf"):
        assert (report["errors"], report["warnings"]) == (0, 0), report["messages"]


def test_a_character_lying_flat_in_gltfs_world_goes_back_as_it_lay(tmp_path: Path) -> None:
    """RiggedSimple without its root node's z-up turn lies along z (thinnest along y): shown and exported in
    glTF's own y-up frame all the same, not stood up by the shape rule bundles need."""
    import json

    document = json.loads(shared("RiggedSimple").read_text())
    del document["nodes"][0]["matrix"]
    path = tmp_path / "lying.gltf"
    path.write_text(json.dumps(document))
    out = tmp_path / "back.glb"
    assert main(["export", str(path), "-o", str(out)]) == 0
    first, second = read_skin(path).rig, read_skin(out).rig
    extent = np.ptp(first.vertices, axis=0)
    assert extent[1] <= extent.min()  # flat along y, as bundles are that lie down
    np.testing.assert_allclose(second.vertices, first.vertices, atol=1e-6 * first.size())
    np.testing.assert_allclose(second.global_transforms(), first.global_transforms(), atol=1e-6 * first.size())
