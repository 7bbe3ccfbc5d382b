"""The commands on glTF characters: import-clip writes the file's animation as a clip that plays back as glTF
defines it, export of the imported character with that clip writes the same motion, convert writes a model."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_gltf_import import KinrigSkin, Raw, animation_times, gltf_rule, shared

from kinrig.cli import main
from kinrig.io.clip import read_clip
from kinrig.io.gltf_import import read_skin
from kinrig.scene.character import load_character


@pytest.mark.parametrize("name", ["MPFB2Human", "RiggedSimple"])
def test_import_clip_then_export_plays_the_files_own_animation(name: str, tmp_path: Path) -> None:
    path = shared(name)
    clip_path, out = tmp_path / "clip.csv", tmp_path / "out.glb"
    assert main(["import-clip", str(path), "-o", str(clip_path)]) == 0
    character = load_character(path, verbose=False)
    clip = read_clip(clip_path, character.model)
    rig = character.rig
    size = rig.size()
    raw = Raw(path)
    times = animation_times(raw)
    assert clip.num_frames == times.size
    skin = KinrigSkin(rig)
    for k, t in enumerate(times):
        euler = np.degrees(clip.qpos[k][character.index.qpos])
        got = skin.positions(euler, clip.root[k] if clip.root is not None else rig.rest_translations[rig.root])
        assert np.abs(got - gltf_rule(raw, float(t))).max() <= 1e-6 * size, k
    assert main(["export", "--clip", str(clip_path), "-o", str(out)]) == 0  # the clip names its character
    exported = Raw(out)
    for k, t in enumerate(times):
        error = np.abs(gltf_rule(exported, float(t - times[0])) - gltf_rule(raw, float(t))).max()
        # two float32 files: each rotation is rounded to ~6e-8 rad, and a hand hangs from a chain of 12 joints
        assert error <= 2e-6 * size, (k, error / size)


def test_convert_writes_the_imported_rig_as_a_model(tmp_path: Path) -> None:
    path = shared("CesiumMan")
    assert main(["convert", str(path), "-o", str(tmp_path / "m.xml")]) == 0
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "m.xml"))
    rig = read_skin(path).rig
    assert model.njnt == 3 * rig.num_joints and model.nmocap == 5


def test_a_gltf_has_no_limits_unless_limits_gives_them(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = shared("CesiumMan")
    free, limited = tmp_path / "free.xml", tmp_path / "limited.xml"
    assert main(["convert", str(path), "-o", str(free)]) == 0
    assert not mujoco.MjModel.from_xml_path(str(free)).jnt_limited.any()
    limits = tmp_path / "limits.txt"
    limits.write_text("# joint info\n0 - x -10 10\n6 Skeleton_arm_joint_R z -30 45 stiffness 2\n")
    assert main(["convert", str(path), "--limits", str(limits), "-o", str(limited)]) == 0
    model = mujoco.MjModel.from_xml_path(str(limited))
    ranges = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j): tuple(np.degrees(model.jnt_range[j]).round(6))
        for j in np.flatnonzero(model.jnt_limited)
    }
    assert ranges == {"Skeleton_torso_joint_1_x": (-10.0, 10.0), "Skeleton_arm_joint_R_z": (-30.0, 45.0)}
    limits.write_text("6 - q 1 2\n")
    capsys.readouterr()
    assert main(["convert", str(path), "--limits", str(limits), "-o", str(tmp_path / "bad.xml")]) == 2
    assert capsys.readouterr().err == f"kinrig: error: {limits}:1: limit axis 'q' is not x, y or z\n"
    assert not (tmp_path / "bad.xml").exists()


def test_weights_of_a_gltf_write_the_character_with_them(tmp_path: Path) -> None:
    path = shared("RiggedSimple")
    out = tmp_path / "reweighted.glb"
    assert main(["weights", str(path), "--quiet", "-o", str(out)]) == 0
    before, after = read_skin(path).rig, read_skin(out).rig
    assert after.names == before.names and np.array_equal(after.faces, before.faces)
    np.testing.assert_allclose(after.vertices, before.vertices, atol=1e-6 * before.size())
    assert after.weights is not None and before.weights is not None
    assert np.abs(after.weights.dense() - before.weights.dense()).max() > 0.1  # bone heat's, not the file's


def test_eight_influences_go_out_and_come_back(tmp_path: Path) -> None:
    from conftest import course_config

    from kinrig.io.bundle import load_bundle
    from kinrig.io.gltf import influences

    rig = load_bundle(course_config("armadillo"))  # up to 5 influences a vertex
    out = tmp_path / "armadillo.glb"
    assert main(["export", str(course_config("armadillo")), "-o", str(out)]) == 0
    back = read_skin(out).rig
    assert back.weights is not None and int(np.bincount(back.weights.vertex).max()) == 5
    joints, weights = influences(rig, 8)
    expected = np.zeros((rig.vertices.shape[0], rig.num_joints))
    np.add.at(expected, (np.arange(len(joints))[:, None], joints), weights)
    np.testing.assert_allclose(back.weights.dense(), expected, atol=1e-6)
