"""glTF 2.0 export: the character as a skinned mesh, with its clip as one animation (``.glb`` or ``.gltf``).

What the file holds (JSON plus one binary buffer, written here without a glTF library):

- node i = rig joint i, named from ``jointInfo.txt`` (else ``joint_<i>``), its local transform the rig's
  M_local(i) = [R_orient · R_euler(order) | t] (rest Euler angles, or the given pose) as translation + rotation;
  the skeleton's root node also carries the up turn G (below);
- node n = the skinned mesh, a root node without a transform (glTF ignores a skinned mesh node's transform);
- the skin: joints 0…n−1, skeleton = the root joint, inverse bind matrices IBM_j = (G · M_restglobal(j))⁻¹;
- the mesh: POSITION = G·v̄ and NORMAL = G·n̄ (rest mesh and its area-weighted normals), triangle indices,
  JOINTS_0/WEIGHTS_0: each vertex's 4 largest weights, and JOINTS_1/WEIGHTS_1 the next 4 when some vertex has
  more than 4 (at most 8 in all, renormalised: the dropped rest shared out);
- with a clip, one animation: per joint a rotation channel, and the root's translation, LINEAR, sampled at
  the clip's frames (times from 0). Rotations are composed as quaternions,
  q = q_orient ⊗ q_c ⊗ q_b ⊗ q_a for rotate order ``abc``, consecutive ones kept in one hemisphere.

glTF's skinning rule, jointMatrix_j = global(node_j) · IBM_j and v = Σ_j w_j · jointMatrix_j · v̄, then gives
G · M_skin(j) · G⁻¹ per joint: kinrig's LBS of the same pose, turned by G.

Up axis: glTF is y-up. G turns the character the way kinrig's viewer shows it, then from the viewer's z-up to
glTF's y-up (−90° about x): the course's y-up bundles come out as they are (G = I) and z-up characters
(the critter, the hand as the viewer stands it) are turned. G is baked into the mesh, the IBMs and the root
node, so the bind pose is consistent (every jointMatrix is I at rest).
"""

from __future__ import annotations

import base64
import builtins
import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from kinrig._version import __version__
from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import KinrigError
from kinrig.core.normals import vertex_normals
from kinrig.core.rig import Rig
from kinrig.core.rotations import axis_rotation, euler_matrix, euler_to_quat, matrix_to_quat, quat_multiply
from kinrig.io.atomic import write_bytes_atomic

#: From MuJoCo's (and kinrig's viewer's) z-up to glTF's y-up: −90° about x, (x, y, z) → (x, z, −y).
Z_UP_TO_Y_UP = axis_rotation("x", -np.pi / 2).round(15)
MAX_INFLUENCES = 4
#: With JOINTS_1/WEIGHTS_1: the most influences a vertex keeps.
MAX_INFLUENCES_TWO_SETS = 8
SKIN_COLOUR = [0.75, 0.62, 0.5, 1.0]  # the MJCF's skin rgba

_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_COMPONENTS = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint8): _UBYTE, np.dtype(np.uint16): _USHORT}
_COMPONENTS[np.dtype(np.uint32)] = _UINT
_TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


def local_quaternions(rig: Rig, euler: FloatArray) -> FloatArray:
    """(…, n, 4) quaternions (w, x, y, z) of R_orient · R_euler for Euler angles (…, n, 3) in radians:
    q = q_orient ⊗ q_euler."""
    euler = np.asarray(euler, dtype=np.float64)
    orients = matrix_to_quat(euler_matrix(np.radians(rig.joint_orients_deg), "xyz"))  # (n, 4)
    out = np.empty((*euler.shape[:-1], 4))
    for j, order in enumerate(rig.rotate_orders):
        out[..., j, :] = quat_multiply(orients[j], euler_to_quat(euler[..., j, :], order))
    return out


def continuous(quats: FloatArray) -> FloatArray:
    """(T, 4) quaternions with signs flipped so that each is in the hemisphere of the one before."""
    if len(quats) < 2:
        return quats
    flips = np.cumprod(np.where(np.einsum("ti,ti->t", quats[1:], quats[:-1]) < 0, -1.0, 1.0))
    out = quats.copy()
    out[1:] *= flips[:, None]
    return out


def influence_width(rig: Rig) -> int:
    """Influences a vertex keeps in the file: 4 (JOINTS_0), or 8 (also JOINTS_1) when some vertex has more than 4."""
    most = 0 if rig.weights is None else int(np.bincount(rig.weights.vertex).max(initial=0))
    return MAX_INFLUENCES if most <= MAX_INFLUENCES else MAX_INFLUENCES_TWO_SETS


def influences(rig: Rig, width: int = MAX_INFLUENCES) -> tuple[IntArray, FloatArray]:
    """(joints, weights) (V, width): each vertex's largest weights, largest first, renormalised to sum 1.

    Padding slots have joint 0 and weight 0 (the validator wants unused joint slots zero). The weights are
    rounded to float32 with the largest one set to 1 minus the others, so the float32 sum is 1.
    """
    if rig.weights is None:
        raise KinrigError("the character has no skinning weights (make some with 'kinrig weights')")
    joints, weights = rig.weights.padded()
    order = np.argsort(-weights, axis=1, kind="stable")[:, :width]
    joints = np.take_along_axis(joints, order, axis=1)
    weights = np.take_along_axis(weights, order, axis=1)
    if weights.shape[1] < width:
        pad = width - weights.shape[1]
        joints = np.pad(joints, ((0, 0), (0, pad)))
        weights = np.pad(weights, ((0, 0), (0, pad)))
    weights = weights / weights.sum(axis=1, keepdims=True)
    joints = np.where(weights > 0, joints, 0)
    rounded = weights.astype(np.float32).astype(np.float64)
    rounded[:, 0] = 1.0 - rounded[:, 1:].sum(axis=1)
    return joints.astype(np.int64), rounded


class _Buffer:
    """One binary buffer with its buffer views and accessors (each accessor in a view of its own)."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.length = 0
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def add(self, array: np.ndarray, *, target: int | None = None, bounds: bool = False) -> int:
        """Append ``array`` ((count,) or (count, k) of float32/uint8/uint16/uint32); returns its accessor index."""
        array = np.ascontiguousarray(array)
        width = 1 if array.ndim == 1 else int(np.prod(array.shape[1:]))
        data = array.tobytes()
        view: dict[str, Any] = {"buffer": 0, "byteOffset": self.length, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.parts.append(data + b"\0" * (-len(data) % 4))
        self.length += len(self.parts[-1])
        accessor: dict[str, Any] = {
            "bufferView": len(self.views) - 1,
            "componentType": _COMPONENTS[array.dtype],
            "count": int(array.shape[0]),
            "type": _TYPES[width],
        }
        if bounds:
            flat = array.reshape(array.shape[0], width)
            accessor["min"] = [_number(v) for v in flat.min(axis=0)]
            accessor["max"] = [_number(v) for v in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def bytes(self) -> bytes:
        return b"".join(self.parts)

    def finish(self, document: dict[str, Any]) -> builtins.bytes:
        """Put the buffer, its views and accessors into ``document``; the buffer's bytes (the BIN chunk)."""
        binary = self.bytes()
        document["buffers"] = [{"byteLength": len(binary)}]
        document["bufferViews"] = self.views
        document["accessors"] = self.accessors
        return binary


def _number(value: Any) -> float | int:
    return int(value) if np.issubdtype(type(value), np.integer) else float(value)


def _xyzw(quats: FloatArray) -> np.ndarray:
    """(w, x, y, z) → glTF's (x, y, z, w), unit length in float32."""
    q = quats[..., [1, 2, 3, 0]]
    return (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)


def gltf_document(
    rig: Rig,
    *,
    turn: FloatArray | None = None,
    pose: FloatArray | None = None,
    times: FloatArray | None = None,
    euler: FloatArray | None = None,
    root: FloatArray | None = None,
    name: str = "kinrig",
) -> tuple[dict[str, Any], bytes]:
    """(glTF JSON, binary buffer) of ``rig`` (module docstring).

    ``turn`` G (3, 3), default I; ``pose`` (n, 3) Euler angles in radians for the nodes (default: rest);
    a clip is ``times`` (T,) with ``euler`` (T, n, 3) radians and optionally ``root`` (T, 3), the root joint's
    translation in the rig's frame (default: its rest translation).
    """
    n = rig.num_joints
    g = np.eye(3) if turn is None else np.asarray(turn, dtype=np.float64)
    g_quat = matrix_to_quat(g)
    buffer = _Buffer()

    # mesh
    positions = (rig.vertices @ g.T).astype(np.float32)
    normals = vertex_normals(rig.vertices, rig.faces) @ g.T
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 0, normals / np.where(length > 0, length, 1.0), [0.0, 1.0, 0.0]).astype(np.float32)
    joints, weights = influences(rig, influence_width(rig))
    joint_type = np.uint8 if n <= 256 else np.uint16
    index_type = np.uint16 if len(positions) < 65535 else np.uint32
    attributes = {
        "POSITION": buffer.add(positions, target=_ARRAY_BUFFER, bounds=True),
        "NORMAL": buffer.add(normals, target=_ARRAY_BUFFER),
    }
    for k in range(joints.shape[1] // MAX_INFLUENCES):
        slots = slice(MAX_INFLUENCES * k, MAX_INFLUENCES * (k + 1))
        attributes[f"JOINTS_{k}"] = buffer.add(joints[:, slots].astype(joint_type), target=_ARRAY_BUFFER)
        attributes[f"WEIGHTS_{k}"] = buffer.add(weights[:, slots].astype(np.float32), target=_ARRAY_BUFFER)
    indices = buffer.add(rig.faces.astype(index_type).ravel(), target=_ELEMENT_ARRAY_BUFFER)

    # skeleton: rest (or posed) local transforms; the root carries G
    rest_world = rig.global_transforms()
    g4 = np.eye(4)
    g4[:3, :3] = g
    bind = g4 @ rest_world
    inverse_bind = np.zeros_like(bind)
    inverse_bind[:, :3, :3] = bind[:, :3, :3].transpose(0, 2, 1)
    inverse_bind[:, :3, 3] = -np.einsum("nji,nj->ni", bind[:, :3, :3], bind[:, :3, 3])
    inverse_bind[:, 3, 3] = 1.0
    ibm = buffer.add(inverse_bind.transpose(0, 2, 1).reshape(n, 16).astype(np.float32))  # column-major
    node_quats = local_quaternions(rig, np.radians(rig.rest_euler_deg) if pose is None else pose)
    node_quats[rig.root] = quat_multiply(g_quat, node_quats[rig.root])
    translations = rig.rest_translations.copy()
    translations[rig.root] = g @ translations[rig.root]
    nodes: list[dict[str, Any]] = []
    for j in range(n):
        node: dict[str, Any] = {
            "name": rig.joint_name(j),
            "translation": [float(v) for v in translations[j]],
            "rotation": [float(v) for v in _xyzw(node_quats[j])],
        }
        children = rig.children(j)
        if children:
            node["children"] = children
        nodes.append(node)
    nodes.append({"name": "skin", "mesh": 0, "skin": 0})

    document: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": f"kinrig {__version__}"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": [n, rig.root]}],
        "nodes": nodes,
        "meshes": [{"name": "skin", "primitives": [{"attributes": attributes, "indices": indices, "material": 0}]}],
        "materials": [
            {
                "name": "skin",
                "pbrMetallicRoughness": {"baseColorFactor": SKIN_COLOUR, "metallicFactor": 0.0, "roughnessFactor": 0.8},
            }
        ],
        "skins": [{"name": name, "joints": list(range(n)), "skeleton": rig.root, "inverseBindMatrices": ibm}],
    }

    if times is not None:
        if euler is None:
            raise ValueError("a clip needs its Euler angles")
        times = np.asarray(times, dtype=np.float64)
        euler = np.asarray(euler, dtype=np.float64)
        if euler.shape != (times.size, n, 3) or (root is not None and np.shape(root) != (times.size, 3)):
            raise ValueError(f"clip arrays do not match {times.size} frames of {n} joints")
        seconds = (times - times[0]).astype(np.float32)
        if times.size > 1 and np.any(np.diff(seconds) <= 0):
            raise KinrigError("clip frames are closer than float32 seconds can tell apart")
        when = buffer.add(seconds, bounds=True)
        quats = local_quaternions(rig, euler)  # (T, n, 4)
        quats[:, rig.root] = quat_multiply(g_quat, quats[:, rig.root])
        samplers: list[dict[str, Any]] = []
        channels: list[dict[str, Any]] = []
        for j in range(n):
            output = buffer.add(_xyzw(continuous(quats[:, j])))
            samplers.append({"input": when, "output": output, "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "rotation"}})
        travel = np.tile(rig.rest_translations[rig.root], (times.size, 1)) if root is None else np.asarray(root)
        samplers.append(
            {"input": when, "output": buffer.add((travel @ g.T).astype(np.float32)), "interpolation": "LINEAR"}
        )
        channels.append({"sampler": len(samplers) - 1, "target": {"node": rig.root, "path": "translation"}})
        document["animations"] = [{"name": name, "samplers": samplers, "channels": channels}]

    return document, buffer.finish(document)


def glb_bytes(document: dict[str, Any], binary: bytes) -> bytes:
    """The binary glTF container: a 12-byte header, the JSON chunk (space-padded), the BIN chunk (zero-padded)."""
    text = json.dumps(document, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join(
        [
            struct.pack("<4sII", b"glTF", 2, total),
            struct.pack("<I4s", len(text), b"JSON"),
            text,
            struct.pack("<I4s", len(binary), b"BIN\0"),
            binary,
        ]
    )


def gltf_text(document: dict[str, Any], binary: bytes) -> str:
    """The JSON glTF with its buffer embedded as a base64 data URI (one self-contained file)."""
    embedded = dict(document)
    embedded["buffers"] = [
        {"byteLength": len(binary), "uri": "data:application/octet-stream;base64," + base64.b64encode(binary).decode()}
    ]
    return json.dumps(embedded, indent=1) + "\n"


def write_gltf(path: str | Path, document: dict[str, Any], binary: bytes) -> int:
    """Write ``.glb`` (binary) or ``.gltf`` (JSON, buffer embedded) atomically by the suffix; returns the size."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".glb":
        data = glb_bytes(document, binary)
    elif suffix == ".gltf":
        data = gltf_text(document, binary).encode()
    else:
        raise KinrigError(f"{path}: a glTF file must end in .glb or .gltf")
    write_bytes_atomic(path, data)
    return len(data)
