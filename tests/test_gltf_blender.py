"""Each shared character with the CMU walk retargeted onto it (handles found on its own), exported as a .glb:
validator-clean, and Blender's own glTF importer plays it as kinrig skins it: the skinned mesh's evaluated
vertices (Blender's depsgraph, its armature modifier) at two keyframes equal kinrig's LBS of the same clip frames.

RiggedSimple is a two-joint cylinder with no left or right to retarget a walk onto; it goes through Blender with
its own animation (import-clip), the same check.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from test_export import validate
from test_gltf_import import KinrigSkin, shared

from kinrig.cli import main
from kinrig.io.clip import read_clip
from kinrig.io.gltf import Z_UP_TO_Y_UP
from kinrig.scene.character import load_character

WALK = ROOT.parent / "shared" / "data" / "motion" / "cmu_12_01_walk.bvh"
FRAMES = "100:130"  # a step of the walk, after the capture's T-pose start

# Blender: import, then at two keyframes (the second and the last) every skinned mesh's evaluated vertices in
# its world (z-up: Blender's importer turns glTF's y-up), saved as float64
READER = """
import sys
import numpy
numpy.bool = bool  # Blender 3.4's importer still says np.bool, which numpy 1.24 (Debian 12's) removed
import bpy
glb, out = sys.argv[sys.argv.index("--") + 1 :]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
scene = bpy.context.scene
actions = [o.animation_data.action for o in scene.objects if o.animation_data and o.animation_data.action]
keys = sorted({p.co[0] for a in actions for c in a.fcurves for p in c.keyframe_points})
meshes = [o for o in scene.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
result = {"keys": numpy.array(keys) / (scene.render.fps / scene.render.fps_base)}
for i, frame in enumerate((keys[1], keys[-1])):
    scene.frame_set(int(frame), subframe=frame - int(frame))
    graph = bpy.context.evaluated_depsgraph_get()
    parts = []
    for o in meshes:
        evaluated = o.evaluated_get(graph)
        mesh = evaluated.to_mesh()
        co = numpy.empty(3 * len(mesh.vertices), dtype=numpy.float32)
        mesh.vertices.foreach_get("co", co)
        world = numpy.array(evaluated.matrix_world, dtype=numpy.float64)
        parts.append(co.reshape(-1, 3).astype(numpy.float64) @ world[:3, :3].T + world[:3, 3])
        evaluated.to_mesh_clear()
    result[f"frame{i}"] = numpy.concatenate(parts)
numpy.savez(out, **result)
"""


@pytest.mark.skipif(shutil.which("blender") is None, reason="Blender is not installed")
@pytest.mark.parametrize("name", ["CesiumMan", "MPFB2Human", "RiggedSimple"])
def test_blender_plays_the_exported_retarget_as_kinrig_skins_it(name: str, tmp_path: Path) -> None:
    path = shared(name)
    clip_path, glb = tmp_path / "clip.csv", tmp_path / f"{name}.glb"
    if name == "RiggedSimple":
        assert main(["import-clip", str(path), "-o", str(clip_path)]) == 0
    else:
        if not WALK.exists():
            pytest.skip(f"{WALK} not here (the shared motion)")
        assert main(["retarget", str(WALK), str(path), "--frames", FRAMES, "--quiet", "-o", str(clip_path)]) == 0
    assert main(["export", "--clip", str(clip_path), "-o", str(glb)]) == 0  # the clip names its character
    for report in validate(glb):
        assert (report["errors"], report["warnings"]) == (0, 0), report["messages"]

    script, out = tmp_path / "read.py", tmp_path / "blender.npz"
    script.write_text(READER)
    command = ["blender", "--background", "--factory-startup", "--python", str(script), "--", str(glb), str(out)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and out.exists(), result.stdout[-2000:] + result.stderr[-2000:]
    blender = np.load(out)

    character = load_character(path, verbose=False)
    clip = read_clip(clip_path, character.model)
    # Blender keys every clip frame, at the clip's times (seconds from the first)
    np.testing.assert_allclose(blender["keys"], clip.times - clip.times[0], atol=1e-5)
    rig = character.rig
    size = rig.size()
    skin = KinrigSkin(rig)
    root = rig.rest_translations[rig.root]
    to_blender = Z_UP_TO_Y_UP.T  # glTF's y-up (kinrig's frame of an imported character) to Blender's z-up
    frames = (1, clip.num_frames - 1)
    ours = []
    for k in frames:
        euler = np.degrees(clip.qpos[k][character.index.qpos])
        ours.append(skin.positions(euler, clip.root[k] if clip.root is not None else root) @ to_blender.T)
    assert np.abs(ours[1] - ours[0]).max() > 0.05 * size  # the two keyframes are different poses
    for i, k in enumerate(frames):
        theirs = blender[f"frame{i}"]
        assert theirs.shape == ours[i].shape  # Blender keeps every vertex, in the file's order
        # float32 in the file (positions, inverse bind matrices, rotations ~6e-8 relative each) and in Blender's
        # matrices: a vertex at the end of a chain of ~12 joints lands within a few 1e-7 of the size
        error = np.abs(theirs - ours[i]).max() / size
        assert error <= 1e-5, (name, k, error)
