"""glTF 2.0 export of a robot: rigid parts, one node per body, a clip as node animation (``.glb`` or ``.gltf``).

Written with :mod:`kinrig.io.gltf`'s pieces (its buffer of views and accessors, quaternion order and hemisphere
continuity, the ``.glb``/``.gltf`` atomic writer). What the file holds:

- node b = MuJoCo body b, named like it, its children the child bodies (the hierarchy is the body tree). Node 0
  is the world body; it carries the turn G from MuJoCo's z-up to glTF's y-up (:data:`~kinrig.io.gltf.Z_UP_TO_Y_UP`),
  so a node's global transform is G · [R_b | x_b], R_b and x_b the body's world frame (``xmat``, ``xpos``).
  Its TRS is the body's frame in its parent's from MuJoCo's kinematics of the first pose:
  t = R_pᵀ (x_b − x_p), q = q_p⁻¹ ⊗ q_b (``xquat``);
- the mesh of body b: one primitive per geom drawn (the caller's choice, e.g.
  :func:`kinrig.scene.robot.drawn_geoms`), its vertices in the body's frame, v_b = p_g + R_g v_g with
  (p_g, R_g) the geom's pose in the body (``geom_pos``, ``geom_quat``). A mesh geom is the model's mesh arrays
  (``mesh_vert``, ``mesh_face``; the compiler's re-centring is in the geom pose) with MuJoCo's own normal at each
  face corner (``mesh_normal`` by ``mesh_facenormal``; a vertex per position and normal pair), so the shading is
  MuJoCo's. Spheres,
  ellipsoids, capsules, cylinders and boxes are triangulated here (:func:`primitive_mesh`); planes, height fields
  and SDFs are skipped;
- materials: one per colour: the geom's rgba, or its material's when the geom keeps MuJoCo's default rgba
  (MuJoCo's rule); alpha below 1 is blended;
- with a clip, one animation: every body with a joint gets a translation and a rotation channel, LINEAR, sampled
  at the clip's frames (times from 0) from MuJoCo's kinematics of each pose, local as above; the quaternions of
  consecutive keys in one hemisphere. At each key the nodes' global transforms are G · MuJoCo's body frames.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from kinrig._version import __version__
from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import KinrigError
from kinrig.core.rotations import matrix_to_quat, quat_conjugate, quat_multiply, quat_to_matrix
from kinrig.io.gltf import _ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER, Z_UP_TO_Y_UP, _Buffer, _xyzw, continuous
from kinrig.io.robot import body_name

#: Segments around a round primitive, and rings from pole to pole of a sphere.
SEGMENTS = 24
RINGS = 12
#: MuJoCo's default geom rgba: a geom with a material and this rgba takes the material's.
DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)
_G = mujoco.mjtGeom


def _sphere_grid(thetas: FloatArray, offsets: FloatArray) -> tuple[FloatArray, FloatArray, IntArray]:
    """(vertices, unit normals, faces) of rings at polar angles ``thetas`` (0 = +z pole … π = −z pole) on the unit
    sphere, ring k moved by ``offsets[k]`` along z (a capsule's halves); faces wound outwards, none degenerate."""
    phi = np.linspace(0.0, 2 * np.pi, SEGMENTS + 1)
    sin_t, cos_t = np.sin(thetas)[:, None], np.cos(thetas)[:, None]
    normals = np.stack(
        [sin_t * np.cos(phi), sin_t * np.sin(phi), np.broadcast_to(cos_t, (thetas.size, phi.size))], axis=-1
    )
    vertices = normals + np.stack([np.zeros_like(offsets), np.zeros_like(offsets), offsets], axis=-1)[:, None]
    width = phi.size
    faces = []
    for i in range(thetas.size - 1):
        for j in range(SEGMENTS):
            a, b, c, d = i * width + j, (i + 1) * width + j, (i + 1) * width + j + 1, i * width + j + 1
            if thetas[i + 1] < np.pi - 1e-12:  # (a, b, c) is degenerate at the south pole
                faces.append((a, b, c))
            if thetas[i] > 1e-12:  # (a, c, d) at the north pole
                faces.append((a, c, d))
    return vertices.reshape(-1, 3), normals.reshape(-1, 3), np.array(faces, dtype=np.int64)


def _box(half: FloatArray) -> tuple[FloatArray, FloatArray, IntArray]:
    vertices: list[FloatArray] = []
    normals: list[FloatArray] = []
    faces: list[tuple[int, int, int]] = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)  # u × v = n: corners in the order below wind about n
            base = len(vertices)
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                vertices.append((n + du * u + dv * v) * half)
                normals.append(n)
            faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return np.array(vertices), np.array(normals), np.array(faces, dtype=np.int64)


def _cylinder(radius: float, half: float) -> tuple[FloatArray, FloatArray, IntArray]:
    side_v, side_n, side_f = _sphere_grid(np.array([np.pi / 2, np.pi / 2]), np.array([half, -half]))
    parts = [(side_v * [radius, radius, 1.0], side_n, side_f)]
    phi = np.linspace(0.0, 2 * np.pi, SEGMENTS + 1)[:-1]
    ring = np.stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros_like(phi)], axis=-1)
    for sign in (1.0, -1.0):
        vertices = np.vstack([[0.0, 0.0, sign * half], ring + [0.0, 0.0, sign * half]])
        normals = np.tile([0.0, 0.0, sign], (SEGMENTS + 1, 1))
        j = np.arange(SEGMENTS)
        faces = np.stack([np.zeros_like(j), 1 + j, 1 + (j + 1) % SEGMENTS], axis=-1)
        parts.append((vertices, normals, faces if sign > 0 else faces[:, [0, 2, 1]]))
    return _join(parts)


def _join(parts: list[tuple[FloatArray, FloatArray, IntArray]]) -> tuple[FloatArray, FloatArray, IntArray]:
    offsets = np.cumsum([0] + [len(v) for v, _, _ in parts[:-1]])
    return (
        np.vstack([v for v, _, _ in parts]),
        np.vstack([n for _, n, _ in parts]),
        np.vstack([f + o for (_, _, f), o in zip(parts, offsets, strict=True)]),
    )


def primitive_mesh(kind: int, size: FloatArray) -> tuple[FloatArray, FloatArray, IntArray] | None:
    """(vertices, unit normals, faces) of a MuJoCo primitive geom of ``size`` in its own frame (MuJoCo's sizes:
    sphere r; ellipsoid semi-axes; capsule and cylinder r, half-length along z; box half sizes); None for one that
    is not triangulated here (plane, height field, mesh, SDF)."""
    size = np.asarray(size, dtype=np.float64)
    if kind in (_G.mjGEOM_SPHERE, _G.mjGEOM_ELLIPSOID):
        axes = np.full(3, size[0]) if kind == _G.mjGEOM_SPHERE else size[:3]
        unit, normals, faces = _sphere_grid(np.linspace(0.0, np.pi, RINGS + 1), np.zeros(RINGS + 1))
        normals = normals / axes  # the normal of x²/a² + y²/b² + z²/c² = 1
        return unit * axes, normals / np.linalg.norm(normals, axis=1, keepdims=True), faces
    if kind == _G.mjGEOM_CAPSULE:
        half = RINGS // 2
        thetas = np.concatenate([np.linspace(0.0, np.pi / 2, half + 1), np.linspace(np.pi / 2, np.pi, half + 1)])
        offsets = np.concatenate([np.full(half + 1, size[1] / size[0]), np.full(half + 1, -size[1] / size[0])])
        unit, normals, faces = _sphere_grid(thetas, offsets)
        return unit * size[0], normals, faces
    if kind == _G.mjGEOM_CYLINDER:
        return _cylinder(float(size[0]), float(size[1]))
    if kind == _G.mjGEOM_BOX:
        return _box(size[:3])
    return None


def geom_mesh(model: mujoco.MjModel, geom: int) -> tuple[FloatArray, FloatArray, IntArray] | None:
    """(vertices, unit normals, faces) of ``geom`` in its body's frame (module docstring), or None."""
    kind = int(model.geom_type[geom])
    found: tuple[FloatArray, FloatArray, IntArray] | None
    if kind == _G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[geom])
        v0, f0 = int(model.mesh_vertadr[mesh]), int(model.mesh_faceadr[mesh])
        faces = model.mesh_face[f0 : f0 + int(model.mesh_facenum[mesh])].astype(np.int64)
        normal_of = model.mesh_facenormal[f0 : f0 + faces.shape[0]].astype(np.int64)
        # one vertex per (position, normal) pair the face corners use
        pairs, corners = np.unique(np.stack([faces.ravel(), normal_of.ravel()], axis=1), axis=0, return_inverse=True)
        n0 = int(model.mesh_normaladr[mesh])
        vertices = model.mesh_vert[v0 + pairs[:, 0]].astype(np.float64)
        normals = model.mesh_normal[n0 + pairs[:, 1]].astype(np.float64)
        found = vertices, normals, corners.reshape(-1, 3).astype(np.int64)
    else:
        found = primitive_mesh(kind, model.geom_size[geom])
    if found is None or found[2].size == 0:
        return None
    vertices, normals, faces = found
    rotation = quat_to_matrix(model.geom_quat[geom])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 1e-12, normals / np.where(length > 1e-12, length, 1.0), [0.0, 0.0, 1.0])
    return vertices @ rotation.T + model.geom_pos[geom], normals @ rotation.T, faces


def geom_colour(model: mujoco.MjModel, geom: int) -> tuple[float, float, float, float]:
    """The geom's rgba by MuJoCo's rule (module docstring)."""
    rgba = model.geom_rgba[geom]
    material = int(model.geom_matid[geom])
    if material >= 0 and np.allclose(rgba, DEFAULT_RGBA):
        rgba = model.mat_rgba[material]
    r, g, b, a = (float(round(float(c), 6)) for c in rgba)
    return (r, g, b, a)


def body_frames(model: mujoco.MjModel, qpos: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(translations (T, nbody, 3), quaternions (T, nbody, 4) w-first) of each body in its parent's frame, from
    MuJoCo's kinematics of each row of ``qpos`` (T, nq) (module docstring); the world's are the identity."""
    data = mujoco.MjData(model)
    qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    parents = model.body_parentid
    translations = np.zeros((qpos.shape[0], model.nbody, 3))
    quats = np.zeros((qpos.shape[0], model.nbody, 4))
    for k, row in enumerate(qpos):
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        xpos, xquat = data.xpos, data.xquat
        parent_matrix = data.xmat[parents].reshape(-1, 3, 3)
        translations[k] = np.einsum("bji,bj->bi", parent_matrix, xpos - xpos[parents])
        quats[k] = quat_multiply(quat_conjugate(xquat[parents]), xquat)
    translations[:, 0] = 0.0
    quats[:, 0] = [1.0, 0.0, 0.0, 0.0]
    return translations, quats


def robot_gltf_document(
    model: mujoco.MjModel,
    qpos: FloatArray,
    geoms: IntArray,
    *,
    times: FloatArray | None = None,
    name: str = "robot",
) -> tuple[dict[str, Any], bytes]:
    """(glTF JSON, binary buffer) of the robot ``model`` (module docstring): ``qpos`` (nq,) the pose of the nodes,
    or (T, nq) a clip's poses at ``times`` (T,) seconds; ``geoms`` the geoms to write."""
    qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    if times is not None and np.shape(times) != (qpos.shape[0],):
        raise ValueError(f"{np.shape(times)} times for {qpos.shape[0]} poses")
    translations, quats = body_frames(model, qpos)
    quats[:, 0] = matrix_to_quat(Z_UP_TO_Y_UP)
    buffer = _Buffer()
    colours: dict[tuple[float, float, float, float], int] = {}
    meshes: list[dict[str, Any]] = []
    mesh_of_body: dict[int, int] = {}
    for body in range(1, model.nbody):
        primitives = []
        for geom in (g for g in geoms if model.geom_bodyid[g] == body):
            found = geom_mesh(model, int(geom))
            if found is None:
                continue
            vertices, normals, faces = found
            colour = geom_colour(model, int(geom))
            material = colours.setdefault(colour, len(colours))
            index_type = np.uint16 if len(vertices) < 65535 else np.uint32
            primitives.append(
                {
                    "attributes": {
                        "POSITION": buffer.add(vertices.astype(np.float32), target=_ARRAY_BUFFER, bounds=True),
                        "NORMAL": buffer.add(normals.astype(np.float32), target=_ARRAY_BUFFER),
                    },
                    "indices": buffer.add(faces.astype(index_type).ravel(), target=_ELEMENT_ARRAY_BUFFER),
                    "material": material,
                }
            )
        if primitives:
            mesh_of_body[body] = len(meshes)
            meshes.append({"name": body_name(model, body), "primitives": primitives})

    nodes: list[dict[str, Any]] = []
    for body in range(model.nbody):
        node: dict[str, Any] = {
            "name": body_name(model, body),
            "translation": [float(v) for v in translations[0, body]],
            "rotation": [float(v) for v in _xyzw(quats[0, body])],
        }
        if body == 0:
            del node["translation"]
        children = [b for b in range(1, model.nbody) if model.body_parentid[b] == body]
        if children:
            node["children"] = children
        if body in mesh_of_body:
            node["mesh"] = mesh_of_body[body]
        nodes.append(node)
    materials = []
    for (r, g, b, a), _ in sorted(colours.items(), key=lambda item: item[1]):
        entry: dict[str, Any] = {
            "name": f"rgba {r:g} {g:g} {b:g} {a:g}",
            "pbrMetallicRoughness": {"baseColorFactor": [r, g, b, a], "metallicFactor": 0.0, "roughnessFactor": 0.7},
        }
        if a < 1.0:
            entry["alphaMode"] = "BLEND"
        materials.append(entry)

    document: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": f"kinrig {__version__}"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": [0]}],
        "nodes": nodes,
    }
    if meshes:
        document["meshes"] = meshes
        document["materials"] = materials
    if times is not None:
        times = np.asarray(times, dtype=np.float64)
        seconds = (times - times[0]).astype(np.float32)
        if times.size > 1 and np.any(np.diff(seconds) <= 0):
            raise KinrigError("clip frames are closer than float32 seconds can tell apart")
        when = buffer.add(seconds, bounds=True)
        samplers: list[dict[str, Any]] = []
        channels: list[dict[str, Any]] = []
        for body in range(1, model.nbody):
            if model.body_jntnum[body] == 0:
                continue
            for path, output in (
                ("translation", translations[:, body].astype(np.float32)),
                ("rotation", _xyzw(continuous(quats[:, body]))),
            ):
                samplers.append({"input": when, "output": buffer.add(output), "interpolation": "LINEAR"})
                channels.append({"sampler": len(samplers) - 1, "target": {"node": body, "path": path}})
        if channels:
            document["animations"] = [{"name": name, "samplers": samplers, "channels": channels}]

    return document, buffer.finish(document)
