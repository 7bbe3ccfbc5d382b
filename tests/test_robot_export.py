"""``kinrig export ROBOT.xml``: a glTF of rigid parts (one node per body, the clip as node animation), checked by
the Khronos validator and read back independently (pygltflib + numpy): every node's global transform at every key
equals MuJoCo's body frame, every part sits where MuJoCo puts its geom."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from test_bvh import WALK
from test_export import accessor, load_gltf, quat_matrix, validate

from kinrig.cli import main
from kinrig.io.bvh import read_bvh
from kinrig.io.clip import Clip, clip_from_poses
from kinrig.io.gltf import Z_UP_TO_Y_UP
from kinrig.io.gltf_robot import geom_mesh, primitive_mesh
from kinrig.io.robot_rig import load_robot_rig
from kinrig.retarget.robot import retarget_robot
from kinrig.scene.robot import RobotScene, demo_clip, drawn_geoms, load_robot_scene

ROBOTS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robots"
PATHS = {
    "op3": ROBOTS / "op3" / "op3.xml",
    "toddlerbot": ROBOTS / "toddlerbot" / "toddy_mocap.xml",
    "gym_humanoid": ROBOTS / "gym_humanoid" / "humanoid.xml",
}
needs_robots = pytest.mark.skipif(not PATHS["gym_humanoid"].exists(), reason="shared robot models not present")
KEYS = (0, 7, 22, 37, 60)  # demo frames exported as the test clip


def test_clip(scene: RobotScene) -> Clip:
    """Five frames of the robot's demo (every hinge inside its range), at uneven times, the root moved."""
    demo = demo_clip(scene)
    times = np.array([0.0, 0.2, 0.5, 1.1, 1.3])
    root = scene.root_position() + np.outer(times, [0.3, 0.1, 0.0])  # the free root walks
    return clip_from_poses(scene.model, times, demo.qpos[list(KEYS)], dofs=demo.dofs, root=root)


test_clip.__test__ = False  # type: ignore[attr-defined]  # a helper, not a test


def node_globals(gltf: Any, blob: bytes, key: int | None) -> list[np.ndarray]:
    """Each node's global 4x4 transform at animation key ``key`` (None: the nodes' own TRS)."""
    local = {
        i: [np.array(n.translation or [0.0] * 3), np.array(n.rotation or [0, 0, 0, 1.0])]
        for i, n in enumerate(gltf.nodes)
    }
    if key is not None:
        animation = gltf.animations[0]
        for channel in animation.channels:
            sampler = animation.samplers[channel.sampler]
            value = accessor(gltf, blob, sampler.output)[key]
            local[channel.target.node][0 if channel.target.path == "translation" else 1] = value
    parent = {c: i for i, n in enumerate(gltf.nodes) for c in n.children or []}
    out: list[np.ndarray] = [np.eye(4)] * len(gltf.nodes)
    for i in range(len(gltf.nodes)):  # parents come first: body ids are in tree order
        m = np.eye(4)
        m[:3, :3] = quat_matrix(*local[i][1])
        m[:3, 3] = local[i][0]
        out[i] = out[parent[i]] @ m if i in parent else m
    return out


def mujoco_globals(model: mujoco.MjModel, qpos: np.ndarray) -> list[np.ndarray]:
    """G · MuJoCo's body frames (G: z-up to glTF's y-up)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    g = np.eye(4)
    g[:3, :3] = Z_UP_TO_Y_UP
    frames = []
    for b in range(model.nbody):
        m = np.eye(4)
        m[:3, :3] = data.xmat[b].reshape(3, 3)
        m[:3, 3] = data.xpos[b]
        frames.append(g @ m)
    return frames


@needs_robots
@pytest.mark.parametrize("name", sorted(PATHS))
def test_export_is_validator_clean_and_its_nodes_follow_mujoco(name: str, tmp_path: Path) -> None:
    scene = load_robot_scene(PATHS[name])
    model = scene.model
    clip = test_clip(scene)
    clip.write(tmp_path / "clip.csv")
    glb, gltf_path = tmp_path / f"{name}.glb", tmp_path / f"{name}.gltf"
    argv = ["export", str(PATHS[name]), "--clip", str(tmp_path / "clip.csv"), "-o", str(glb), "-o", str(gltf_path)]
    assert main(argv) == 0
    for report in validate(glb, gltf_path):
        assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]

    gltf, blob = load_gltf(glb)
    # one node per body, named like it, the hierarchy the body tree
    assert [n.name for n in gltf.nodes] == [model.body(b).name or f"body{b}" for b in range(model.nbody)]
    parent = {c: i for i, n in enumerate(gltf.nodes) for c in n.children or []}
    assert parent == {b: int(model.body_parentid[b]) for b in range(1, model.nbody)}
    assert gltf.scenes[0].nodes == [0]
    times = accessor(gltf, blob, gltf.animations[0].samplers[0].input).ravel()
    np.testing.assert_allclose(times, clip.times - clip.times[0], atol=1e-7)

    tolerance = 1e-6 * scene.size()
    poses = scene.poses(clip)
    for key, qpos in enumerate(poses):
        expected = mujoco_globals(model, qpos)
        found = node_globals(gltf, blob, key)
        for b in range(model.nbody):
            assert np.abs(found[b][:3, 3] - expected[b][:3, 3]).max() < tolerance, (name, key, b)
            # a rotation error of e radians moves a point at the robot's size by e·size
            assert np.abs(found[b][:3, :3] - expected[b][:3, :3]).max() < 1e-6, (name, key, b)

    # every drawn geom is a primitive of its body's mesh, where MuJoCo draws it (first pose)
    data = mujoco.MjData(model)
    data.qpos[:] = poses[0]
    mujoco.mj_kinematics(model, data)
    globals0 = node_globals(gltf, blob, 0)
    written = 0
    for body in range(1, model.nbody):
        geoms = [int(g) for g in drawn_geoms(model) if model.geom_bodyid[g] == body]
        node = gltf.nodes[body]
        if not geoms:
            assert node.mesh is None
            continue
        primitives = gltf.meshes[node.mesh].primitives
        assert len(primitives) == len(geoms)
        for geom, primitive in zip(geoms, primitives, strict=True):
            local = accessor(gltf, blob, primitive.attributes.POSITION)
            world = local @ globals0[body][:3, :3].T + globals0[body][:3, 3]
            rotation = data.geom_xmat[geom].reshape(3, 3)
            if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH:  # the mesh's own vertices, posed by MuJoCo
                mesh = model.geom_dataid[geom]
                start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
                own = (model.mesh_vert[start : start + count] @ rotation.T + data.geom_xpos[geom]) @ Z_UP_TO_Y_UP.T
                np.testing.assert_allclose(world.min(axis=0), own.min(axis=0), atol=1e-5 * scene.size())
                np.testing.assert_allclose(world.max(axis=0), own.max(axis=0), atol=1e-5 * scene.size())
            else:  # in the geom's frame the primitive spans MuJoCo's box of it (geom_aabb) exactly
                in_geom = (world @ Z_UP_TO_Y_UP - data.geom_xpos[geom]) @ rotation
                centre, half = model.geom_aabb[geom, :3], model.geom_aabb[geom, 3:]
                np.testing.assert_allclose(in_geom.min(axis=0), centre - half, atol=1e-5 * scene.size())
                np.testing.assert_allclose(in_geom.max(axis=0), centre + half, atol=1e-5 * scene.size())
            written += 1
    assert written == len(drawn_geoms(model))


@needs_robots
def test_export_without_a_clip_holds_the_posture(tmp_path: Path) -> None:
    scene = load_robot_scene(PATHS["toddlerbot"])  # its posture is the 'home' keyframe, not qpos0
    assert main(["export", str(PATHS["toddlerbot"]), "-o", str(tmp_path / "t.glb")]) == 0
    (report,) = validate(tmp_path / "t.glb")
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
    gltf, blob = load_gltf(tmp_path / "t.glb")
    assert not gltf.animations
    expected = mujoco_globals(scene.model, scene.robot.posture)
    found = node_globals(gltf, blob, None)
    for b in range(scene.model.nbody):
        assert np.abs(found[b][:3, 3] - expected[b][:3, 3]).max() < 1e-6 * scene.size()


@needs_robots
def test_export_refuses_what_a_robot_has_not(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.bvh"
    assert main(["export", str(PATHS["gym_humanoid"]), "-o", str(out)]) == 2
    assert "glTF" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize(
    ("kind", "size", "volume"),
    [
        (mujoco.mjtGeom.mjGEOM_SPHERE, [0.3, 0, 0], 4 / 3 * np.pi * 0.3**3),
        (mujoco.mjtGeom.mjGEOM_ELLIPSOID, [0.1, 0.2, 0.3], 4 / 3 * np.pi * 0.1 * 0.2 * 0.3),
        (mujoco.mjtGeom.mjGEOM_CAPSULE, [0.1, 0.4, 0], np.pi * 0.1**2 * 0.8 + 4 / 3 * np.pi * 0.1**3),
        (mujoco.mjtGeom.mjGEOM_CYLINDER, [0.2, 0.1, 0], np.pi * 0.2**2 * 0.2),
        (mujoco.mjtGeom.mjGEOM_BOX, [0.1, 0.2, 0.3], 8 * 0.1 * 0.2 * 0.3),
    ],
)
def test_primitives_are_closed_outward_surfaces_of_their_size(kind: int, size: list[float], volume: float) -> None:
    found = primitive_mesh(kind, np.array(size))
    assert found is not None
    vertices, normals, faces = found
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    assert np.all(np.linalg.norm(cross, axis=1) > 0)  # no degenerate triangle
    signed = np.einsum("ij,ij->i", a, cross).sum() / 6.0  # the divergence theorem: > 0 when wound outwards
    assert signed == pytest.approx(volume, rel=0.03)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", normals, vertices) > 0)  # every normal points away from the centre
    # each face's normal agrees with its corners' (outward, as shaded)
    assert np.all(np.einsum("ij,ij->i", cross, normals[faces[:, 0]]) > 0)


def test_a_mesh_geom_keeps_mujoco_s_normals_and_pose() -> None:
    xml = """<mujoco><asset><mesh name="m" vertex="0 0 0  1 0 0  0 1 0  0 0 1  1 1 1  2 0 0"/></asset>
    <worldbody><body><joint type="hinge"/><geom type="mesh" mesh="m" pos="0.1 0.2 0.3" euler="0 30 90"/></body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    found = geom_mesh(model, 0)
    assert found is not None
    vertices, normals, faces = found
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # the body at the origin: its frame is the world's
    rotation = data.geom_xmat[0].reshape(3, 3)
    corners = model.mesh_vert[model.mesh_face] @ rotation.T + data.geom_xpos[0]  # (F, 3, 3) MuJoCo's, posed
    corner_normals = model.mesh_normal[model.mesh_facenormal] @ rotation.T
    assert faces.shape == model.mesh_face.shape
    np.testing.assert_allclose(vertices[faces], corners, atol=1e-6)
    np.testing.assert_allclose(normals[faces], corner_normals, atol=1e-6)


@needs_robots
@pytest.mark.skipif(shutil.which("blender") is None, reason="Blender is not installed")
def test_blender_imports_the_robot_and_plays_its_animation(tmp_path: Path) -> None:
    scene = load_robot_scene(PATHS["gym_humanoid"])
    clip = test_clip(scene)
    clip.write(tmp_path / "clip.csv")
    glb = tmp_path / "g.glb"
    assert main(["export", str(PATHS["gym_humanoid"]), "--clip", str(tmp_path / "clip.csv"), "-o", str(glb)]) == 0
    script = tmp_path / "read.py"
    script.write_text(
        "import numpy\n"
        "numpy.bool = bool  # Blender 3.4's importer still says np.bool, which numpy 1.24 (Debian 12's) removed\n"
        "import bpy\n"
        "bpy.ops.wm.read_factory_settings(use_empty=True)\n"
        f"bpy.ops.import_scene.gltf(filepath={str(glb)!r})\n"
        "scene = bpy.context.scene\n"
        "actions = [o.animation_data.action for o in scene.objects if o.animation_data and o.animation_data.action]\n"
        "start, end = min(a.frame_range[0] for a in actions), max(a.frame_range[1] for a in actions)\n"
        "for frame in (int(start), int(end)):\n"
        "    scene.frame_set(frame)\n"
        "    for o in scene.objects:\n"
        "        print('OBJ', frame, o.name, *[repr(v) for v in o.matrix_world.translation])\n"
    )
    result = subprocess.run(
        ["blender", "--background", "--factory-startup", "--python", str(script)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    rows = [line.split() for line in result.stdout.splitlines() if line.startswith("OBJ ")]
    model = scene.model
    bodies = [model.body(b).name for b in range(1, model.nbody)]
    first, last = min(int(r[1]) for r in rows), max(int(r[1]) for r in rows)
    at = {(int(r[1]), r[2]): np.array([float(v) for v in r[3:6]]) for r in rows}
    assert {name for frame, name in at if frame == first} >= set(bodies)
    # the first key: Blender's world positions (z-up again) are MuJoCo's; by the last one the robot has moved
    data = mujoco.MjData(model)
    data.qpos[:] = scene.poses(clip)[0]
    mujoco.mj_kinematics(model, data)
    for b, name in enumerate(bodies, 1):
        np.testing.assert_allclose(at[first, name], data.xpos[b], atol=1e-5 * scene.size())
    assert np.linalg.norm(at[last, bodies[0]] - at[first, bodies[0]]) > 0.1 * scene.size()


@needs_robots
@pytest.mark.skipif(not WALK.exists(), reason="the shared CMU walk is not present")
def test_the_exported_walk_turns_the_root_as_the_retarget_solved_it(tmp_path: Path) -> None:
    """The CMU walk retargeted onto OP3, then exported: the root node's rotation at each key is MuJoCo's
    ``xquat`` of the root in the solved pose (the heading the capture turns by), within 1e-6."""
    rig = load_robot_rig(PATHS["op3"], shapes=False)
    result = retarget_robot(rig, read_bvh(WALK), fps=15.0)
    clip_path, glb = tmp_path / "walk.csv", tmp_path / "walk.glb"
    result.clip(rig.model, PATHS["op3"]).write(clip_path)
    assert main(["export", str(PATHS["op3"]), "--clip", str(clip_path), "-o", str(glb)]) == 0
    for report in validate(glb):
        assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
    gltf, blob = load_gltf(glb)
    root = rig.robot.root_body
    (channel,) = [c for c in gltf.animations[0].channels if c.target.node == root and c.target.path == "rotation"]
    keys = accessor(gltf, blob, gltf.animations[0].samplers[channel.sampler].output)  # (T, 4) x, y, z, w
    data = mujoco.MjData(rig.model)
    assert len(keys) == len(result.qpos)
    for key, qpos in zip(keys, result.qpos, strict=True):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(rig.model, data)
        expected = data.xquat[root][[1, 2, 3, 0]]
        sign = 1.0 if np.dot(key, expected) >= 0 else -1.0
        np.testing.assert_allclose(sign * key, expected, atol=1e-6)
    turned = np.degrees(np.ptp(result.alignment.heading))
    assert turned > 5.0  # the walk's heading does change: the posture's orientation would not pass
