"""glTF 2.0 import: a skinned character (``.glb`` or ``.gltf``) read as a kinrig :class:`~kinrig.core.rig.Rig`,
and its animations as poses of that rig (format notes: docs/formats.md).

The file. A ``.glb`` is the 12-byte header, a JSON chunk and an optional BIN chunk (the buffer without a
``uri``); a ``.gltf`` is the JSON alone. A buffer's ``uri`` is a ``data:`` URI (base64) or a file relative to
the glTF file's folder; a URI that leaves that folder (``..``, an absolute path, another scheme) is refused.

The skin. The file's skinned mesh nodes must all use one skin; every primitive of them (triangles, strips
or fans) is merged into one mesh, with its ``JOINTS_0``/``WEIGHTS_0`` (and ``JOINTS_1``/``WEIGHTS_1``, up to 8
influences). glTF's skinning rule is

    v' = Σ_i w_i · G_i · IBM_i · v,

G_i the joint node's global transform (its ancestors' transforms composed, joints or not), IBM_i its inverse
bind matrix (default I); the mesh node's own transform is ignored. So the mesh ``v`` lives at the bind pose
B_i = IBM_i⁻¹ (in the mesh's own space). kinrig's rest pose is that bind pose, placed in the world as the nodes
place the root joint r: with A = G_r · IBM_r (at the nodes' own TRS), the rest mesh is A·v and each joint's
rest frame K_i is A·B_i with its uniform scale taken out (:func:`rigid_frames`). Rig joint i then has

    R_orient(i) = R_K(parent)ᵀ · R_K(i),   t(i) = R_K(parent)ᵀ · (p_K(i) − p_K(parent)),   rest Euler = 0,

the root's parent being the world (non-joint ancestors are folded in this way), rotate order ``xyz``. The
skin's joints must form one tree (one joint without a joint above it). kinrig's LBS of any pose gives
M_i(pose) · K_i⁻¹ · A·v per joint; glTF's G_i(pose) · B_i⁻¹ · v is the same whenever G_i has A·B_i's scale
(``[sR_a | p_a] · [sR_b | p_b]⁻¹ = [R_a R_bᵀ | p_a − R_a R_bᵀ p_b]``). A pose — the nodes' own TRS, or a frame
of an animation — is read as rig Euler angles by :func:`pose_of_frames`: joint i's local rotation
R_K(parent)ᵀ R_K(i) with its orient taken out, in its rotate order, and the root joint's world position.

What kinrig cannot hold is refused, or reported: a joint whose node scale (its global scale) is not uniform
or not the bind's is refused (kinrig's joints are rigid); a non-root joint whose local translation in a
pose is not its bind translation cannot move so in kinrig — :class:`Pose.stretch` reports the largest such gap.

Names: joint i is named after its node (``joint_<i>`` for a node without a name; repeats, and names the model
uses itself (:data:`RESERVED_NAMES`), get ``_<i>``). A file that requires an extension not in
:data:`READ_EXTENSIONS` (compressed geometry) is refused.
Handles: see :func:`find_gltf_handles`. glTF has no joint limits: none are assumed.

Every defect is one :class:`~kinrig.core.errors.InputError` naming the file and what is wrong.
"""

from __future__ import annotations

import base64
import binascii
import json
import re
import struct
import urllib.parse
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import InputError
from kinrig.core.rig import Rig, SkinWeights
from kinrig.core.rotations import euler_angles, euler_matrices, quat_to_matrix
from kinrig.io.clip import Clip, clip_from_poses
from kinrig.io.robot import Robot, describe
from kinrig.io.robot_handles import Found, Missing, find_handles

SUFFIXES = (".glb", ".gltf")
#: A vertex's weights may miss 1 by this much (glTF: "as close as reasonably possible to 1"); rows are
#: then renormalised. Normalised integer weights may also miss it by their rounding (half a step per slot).
WEIGHT_SUM_TOLERANCE = 1e-3
#: A joint's global scale may differ from 1 (or from its bind scale) by this much, relative (float32 TRS).
SCALE_TOLERANCE = 1e-4
ROTATE_ORDER = "xyz"
#: The largest magnitude of a number the reader accepts (larger ones would overflow the transforms' products).
LARGEST = 1e15

#: Required extensions the reader handles: quantized attributes are read as the accessors say; the others
#: change only materials and textures, which kinrig does not read. Any other (Draco, meshopt) is refused.
READ_EXTENSIONS = frozenset({"KHR_mesh_quantization", "KHR_texture_transform", "KHR_materials_unlit"})
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = b"glTF", 0x4E4F534A, 0x004E4942
_COMPONENTS: dict[int, tuple[str, float | None]] = {
    5120: ("<i1", 127.0),
    5121: ("<u1", 255.0),
    5122: ("<i2", 32767.0),
    5123: ("<u2", 65535.0),
    5125: ("<u4", None),
    5126: ("<f4", None),
}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6


class Document:
    """A glTF file's JSON and its buffers, with checked access to both (every defect an InputError)."""

    def __init__(self, path: Path, gltf: dict[str, Any], binary: bytes | None) -> None:
        self.path = path
        self.gltf = gltf
        self._binary = binary
        self._buffers: dict[int, bytes] = {}

    def fail(self, message: str) -> InputError:
        return InputError(self.path, message)

    def items(self, key: str) -> list[Any]:
        value = self.gltf.get(key, [])
        if not isinstance(value, list):
            raise self.fail(f"'{key}' is not an array")
        return value

    def item(self, key: str, index: Any, what: str) -> dict[str, Any]:
        items = self.items(key)
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(items):
            raise self.fail(f"{what}: {key} index {index!r} is out of range 0..{len(items) - 1}")
        item = items[index]
        if not isinstance(item, dict):
            raise self.fail(f"{key}[{index}] is not an object")
        return item

    def buffer(self, index: int, what: str) -> bytes:
        if index in self._buffers:
            return self._buffers[index]
        entry = self.item("buffers", index, what)
        length = _count(self, entry.get("byteLength"), f"buffers[{index}].byteLength")
        uri = entry.get("uri")
        if uri is None:
            if index != 0 or self._binary is None:
                raise self.fail(f"buffers[{index}] has no uri and the file has no GLB binary chunk")
            data = self._binary
        elif not isinstance(uri, str):
            raise self.fail(f"buffers[{index}].uri is not a string")
        elif uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            if not head.endswith(";base64"):
                raise self.fail(f"buffers[{index}]: a data URI must be base64")
            try:
                data = base64.b64decode(payload, validate=True)
            except (binascii.Error, ValueError):
                raise self.fail(f"buffers[{index}]: the data URI is not valid base64") from None
        else:
            data = self._external(index, uri)
        if len(data) < length:
            raise self.fail(f"buffers[{index}] holds {len(data)} bytes, less than its byteLength {length}")
        self._buffers[index] = data
        return data

    def _external(self, index: int, uri: str) -> bytes:
        """The bytes of a buffer file named relative to the glTF file; outside its folder is refused."""
        parsed = urllib.parse.urlsplit(uri)
        relative = urllib.parse.unquote(parsed.path)
        folder = self.path.resolve().parent
        if parsed.scheme or parsed.netloc or not relative or Path(relative).is_absolute():
            raise self.fail(f"buffers[{index}]: uri {uri!r} is not a file beside the glTF (only relative paths)")
        target = (folder / relative).resolve()
        if not target.is_relative_to(folder):
            raise self.fail(f"buffers[{index}]: uri {uri!r} points outside the glTF file's folder")
        try:
            return target.read_bytes()
        except FileNotFoundError:
            raise self.fail(f"buffers[{index}]: buffer file {relative!r} not found") from None
        except OSError as err:
            raise self.fail(f"buffers[{index}]: cannot read {relative!r} ({err.strerror})") from None

    def accessor(self, index: Any, what: str, types: tuple[str, ...]) -> np.ndarray:
        """Accessor ``index`` as (count,) or (count, width) numbers: floats (normalised integers scaled to
        [0, 1] or [−1, 1]) as float64, other integers as int64; sparse substitutions applied; NaN refused."""
        acc = self.item("accessors", index, what)
        name = f"accessors[{index}] ({what})"
        kind = acc.get("type")
        if kind not in types:
            raise self.fail(f"{name}: type {kind!r}, expected {' or '.join(types)}")
        component = acc.get("componentType")
        if not isinstance(component, int) or component not in _COMPONENTS:
            raise self.fail(f"{name}: unknown componentType {component!r}")
        dtype, scale = _COMPONENTS[component]
        width = _WIDTHS[kind]
        count = _count(self, acc.get("count"), f"{name}.count")
        if count == 0:
            raise self.fail(f"{name}: count is 0")
        item_size = np.dtype(dtype).itemsize * width
        if kind.startswith("MAT") and np.dtype(dtype).itemsize < 4 and kind != "MAT4":
            raise self.fail(f"{name}: {kind} of {np.dtype(dtype).itemsize}-byte components is not supported")
        if "bufferView" in acc:
            values = self._view_values(acc, name, dtype, width, count, item_size)
        else:
            values = np.zeros((count, width), dtype=dtype)
        if "sparse" in acc:
            values = self._sparse(acc["sparse"], name, values, dtype, width)
        normalized = acc.get("normalized", False) is True
        if np.dtype(dtype).kind == "f":
            out = values.astype(np.float64)
            if not np.isfinite(out).all():
                raise self.fail(f"{name}: holds NaN or infinite numbers")
            if np.abs(out).max(initial=0.0) > LARGEST:
                raise self.fail(f"{name}: holds a number beyond ±{LARGEST:g}")
        elif normalized and scale is not None:
            out = np.maximum(values.astype(np.float64) / scale, -1.0)
        else:
            out = values.astype(np.int64)
        return out[:, 0] if width == 1 else out

    def _view_values(
        self, acc: dict[str, Any], name: str, dtype: str, width: int, count: int, item_size: int
    ) -> np.ndarray:
        view_index = acc["bufferView"]
        view = self.item("bufferViews", view_index, name)
        data = self.buffer(_count(self, view.get("buffer"), f"bufferViews[{view_index}].buffer"), name)
        view_offset = _count(self, view.get("byteOffset", 0), f"bufferViews[{view_index}].byteOffset")
        view_length = _count(self, view.get("byteLength"), f"bufferViews[{view_index}].byteLength")
        if view_offset + view_length > len(data):
            raise self.fail(f"bufferViews[{view_index}] runs past the end of its buffer ({len(data)} bytes)")
        stride = _count(self, view.get("byteStride", item_size), f"bufferViews[{view_index}].byteStride")
        offset = _count(self, acc.get("byteOffset", 0), f"{name}.byteOffset")
        if stride < item_size:
            raise self.fail(f"bufferViews[{view_index}]: byteStride {stride} is below the element size {item_size}")
        if offset + stride * (count - 1) + item_size > view_length:
            raise self.fail(f"{name}: {count} elements do not fit in bufferViews[{view_index}] ({view_length} bytes)")
        component = np.dtype(dtype).itemsize
        array = np.ndarray(
            (count, width), dtype=dtype, buffer=data, offset=view_offset + offset, strides=(stride, component)
        )
        return array.copy()

    def _sparse(self, sparse: Any, name: str, values: np.ndarray, dtype: str, width: int) -> np.ndarray:
        if not isinstance(sparse, dict) or not isinstance(sparse.get("indices"), dict):
            raise self.fail(f"{name}: sparse is not an object with indices and values")
        count = _count(self, sparse.get("count"), f"{name}.sparse.count")
        parts = []
        for key, part_dtype, part_width in (("indices", None, 1), ("values", dtype, width)):
            part = sparse.get(key)
            if not isinstance(part, dict):
                raise self.fail(f"{name}: sparse.{key} is not an object")
            if part_dtype is None:
                component = part.get("componentType")
                if component not in (5121, 5123, 5125):
                    raise self.fail(f"{name}: sparse.indices componentType {component!r} is not an unsigned integer")
                part_dtype = _COMPONENTS[component][0]
            size = np.dtype(part_dtype).itemsize * part_width
            parts.append(self._view_values(part, f"{name} sparse {key}", part_dtype, part_width, count, size))
        indices = parts[0][:, 0].astype(np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= len(values)):
            raise self.fail(f"{name}: a sparse index is out of range 0..{len(values) - 1}")
        values = values.copy()
        values[indices] = parts[1]
        return values


def _count(doc: Document, value: Any, what: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise doc.fail(f"{what} is {value!r}, not a non-negative integer")
    return value


def read_document(path: str | Path) -> Document:
    """The JSON and binary chunk of a ``.glb`` or ``.gltf`` file (buffers are read when first used)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "glTF file not found") from None
    except IsADirectoryError:
        raise InputError(path, "is a directory, not a glTF file") from None
    except OSError as err:
        raise InputError(path, f"cannot read the glTF file: {err.strerror}") from None
    binary: bytes | None = None
    if data[:4] == _GLB_MAGIC:
        text, binary = _glb_chunks(path, data)
    elif path.suffix.lower() == ".glb":
        raise InputError(path, "not a binary glTF (the file does not start with 'glTF')")
    else:
        text = data
    try:
        gltf = json.loads(text.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise InputError(path, "the glTF JSON is not UTF-8 text") from None
    except json.JSONDecodeError as err:
        raise InputError(path, f"the glTF JSON does not parse ({err.msg} at line {err.lineno})") from None
    if not isinstance(gltf, dict):
        raise InputError(path, "the glTF JSON is not an object")
    asset = gltf.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str) or version.split(".")[0] != "2":
        raise InputError(path, f"not glTF 2.0 (asset.version {version!r})")
    required = gltf.get("extensionsRequired", [])
    if not isinstance(required, list) or not all(isinstance(name, str) for name in required):
        raise InputError(path, "extensionsRequired is not an array of names")
    unread = [name for name in required if name not in READ_EXTENSIONS]
    if unread:
        raise InputError(path, f"needs glTF extensions kinrig does not read: {', '.join(unread)}")
    return Document(path, gltf, binary)


def _glb_chunks(path: Path, data: bytes) -> tuple[bytes, bytes | None]:
    if len(data) < 20:
        raise InputError(path, "the GLB file is too short for its header")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise InputError(path, f"GLB container version {version}, expected 2")
    if length != len(data):
        raise InputError(path, f"the GLB header says {length} bytes, the file has {len(data)}")
    chunks: list[tuple[int, bytes]] = []
    offset = 12
    while offset < len(data):
        if offset + 8 > len(data):
            raise InputError(path, "a GLB chunk header is cut off")
        size, kind = struct.unpack_from("<II", data, offset)
        if offset + 8 + size > len(data):
            raise InputError(path, "a GLB chunk runs past the end of the file")
        chunks.append((kind, data[offset + 8 : offset + 8 + size]))
        offset += 8 + size + (-size % 4)
    if not chunks or chunks[0][0] != _JSON_CHUNK:
        raise InputError(path, "the GLB file's first chunk is not JSON")
    binary = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _BIN_CHUNK else None
    return chunks[0][1], binary


# ---------------------------------------------------------------------------------------------- nodes


@dataclass(frozen=True)
class NodeTree:
    """Every node's parent (-1 at a scene root) and local TRS (translation, unit quaternion w-x-y-z, scale)."""

    parents: IntArray
    translation: FloatArray  # (N, 3)
    rotation: FloatArray  # (N, 4) w, x, y, z
    scale: FloatArray  # (N, 3)
    names: list[str | None]

    def globals(
        self, translation: FloatArray | None = None, rotation: FloatArray | None = None, scale: FloatArray | None = None
    ) -> FloatArray:
        """(…, N, 4, 4) every node's global transform G = G(parent) · T · R · S (the given TRS, (…, N, k),
        in place of the nodes' own)."""
        t = self.translation if translation is None else translation
        r = self.rotation if rotation is None else rotation
        s = self.scale if scale is None else scale
        shape = np.broadcast_shapes(t.shape[:-1], r.shape[:-1], s.shape[:-1])
        local = np.zeros((*shape, 4, 4))
        local[..., :3, :3] = quat_to_matrix(r) * s[..., None, :]
        local[..., :3, 3] = t
        local[..., 3, 3] = 1.0
        world = np.empty_like(local)
        for node in self.order():
            parent = self.parents[node]
            world[..., node, :, :] = (
                local[..., node, :, :] if parent < 0 else world[..., parent, :, :] @ local[..., node, :, :]
            )
        return world

    def order(self) -> list[int]:
        """Nodes with every parent before its children."""
        done: list[int] = []
        seen = np.zeros(self.parents.size, dtype=bool)
        for start in range(self.parents.size):
            chain = []
            node = start
            while node >= 0 and not seen[node]:
                chain.append(node)
                node = int(self.parents[node])
            for node in reversed(chain):
                seen[node] = True
                done.append(node)
        return done


def read_nodes(doc: Document) -> NodeTree:
    """The node hierarchy (each node at most one parent, no cycles) and every node's local TRS; a ``matrix``
    is split into TRS (it must be a rotation with a positive scale per axis, no shear)."""
    nodes = doc.items("nodes")
    count = len(nodes)
    if count == 0:
        raise doc.fail("the file has no nodes")
    parents = np.full(count, -1, dtype=np.int64)
    translation = np.zeros((count, 3))
    rotation = np.tile([1.0, 0.0, 0.0, 0.0], (count, 1))
    scale = np.ones((count, 3))
    names: list[str | None] = []
    for index, node in enumerate(nodes):
        if not isinstance(node, dict):
            raise doc.fail(f"nodes[{index}] is not an object")
        name = node.get("name")
        names.append(name if isinstance(name, str) and name else None)
        children = node.get("children", [])
        if not isinstance(children, list):
            raise doc.fail(f"nodes[{index}].children is not an array")
        for child in children:
            if not isinstance(child, int) or isinstance(child, bool) or not 0 <= child < count:
                raise doc.fail(f"nodes[{index}]: child {child!r} is out of range 0..{count - 1}")
            if parents[child] >= 0 or child == index:
                raise doc.fail(f"nodes[{child}] has more than one parent (the nodes are not a tree)")
            parents[child] = index
        if "matrix" in node:
            translation[index], rotation[index], scale[index] = _split_matrix(doc, node["matrix"], index)
        else:
            translation[index] = _vector(doc, node.get("translation", [0, 0, 0]), 3, f"nodes[{index}].translation")
            xyzw = _vector(doc, node.get("rotation", [0, 0, 0, 1]), 4, f"nodes[{index}].rotation")
            rotation[index] = _unit_quaternion(doc, xyzw, f"nodes[{index}].rotation")
            scale[index] = _vector(doc, node.get("scale", [1, 1, 1]), 3, f"nodes[{index}].scale")
    for start in range(count):
        node, steps = start, 0
        while node >= 0:
            node, steps = int(parents[node]), steps + 1
            if steps > count:
                raise doc.fail(f"nodes[{start}] is on a cycle of children")
    return NodeTree(parents, translation, rotation, scale, names)


def _vector(doc: Document, value: Any, size: int, what: str) -> FloatArray:
    if not isinstance(value, list) or len(value) != size or not all(_is_number(v) for v in value):
        raise doc.fail(f"{what} is not {size} numbers")
    array = np.array(value, dtype=np.float64)
    if not np.isfinite(array).all():
        raise doc.fail(f"{what} holds NaN or infinite numbers")
    if np.abs(array).max(initial=0.0) > LARGEST:
        raise doc.fail(f"{what} holds a number beyond ±{LARGEST:g}")
    return array


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _unit_quaternion(doc: Document, xyzw: FloatArray, what: str) -> FloatArray:
    length = float(np.linalg.norm(xyzw))
    if length < 1e-6:
        raise doc.fail(f"{what} is a zero quaternion")
    return np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]) / length


def _split_matrix(doc: Document, value: Any, index: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    from kinrig.core.rotations import matrix_to_quat

    matrix = _vector(doc, value, 16, f"nodes[{index}].matrix").reshape(4, 4).T  # column-major
    if not np.allclose(matrix[3], [0, 0, 0, 1], atol=1e-9):
        raise doc.fail(f"nodes[{index}].matrix is not affine (its last row is not 0 0 0 1)")
    linear = matrix[:3, :3]
    scale = np.linalg.norm(linear, axis=0)
    if (scale < 1e-12).any():
        raise doc.fail(f"nodes[{index}].matrix is singular")
    rotation = linear / scale
    if np.linalg.det(rotation) < 0 or not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-5):
        raise doc.fail(f"nodes[{index}].matrix is a mirror or a shear, not rotation and scale")
    return matrix[:3, 3].copy(), matrix_to_quat(rotation), scale


# ---------------------------------------------------------------------------------------------- skin


@dataclass
class GltfSkin:
    """What the reader takes from the file: the node tree, the skin's joint nodes, the rig and its bind frames."""

    document: Document
    nodes: NodeTree
    joints: list[int]  # node of each rig joint (skin order)
    rig: Rig
    bind: FloatArray  # (n, 4, 4) rigid bind frames K_i (module docstring)
    bind_scale: FloatArray  # (n,) the uniform scale of each B_i


@dataclass(frozen=True)
class Pose:
    """A pose of the rig read from node transforms: Euler degrees (n, 3) or (T, n, 3), the root joint's
    translation (3,) or (T, 3), and ``stretch``: the largest gap (model units) between a non-root joint's
    local translation in the pose and its rest one (kinrig's bones keep their length)."""

    euler_deg: FloatArray
    root: FloatArray
    stretch: float
    #: each joint's local translation in the pose (…, n, 3), in its rig parent's frame (the root's: world)
    translations: FloatArray


def rigid_frames(doc: Document, matrices: FloatArray, names: list[str], what: str) -> tuple[FloatArray, FloatArray]:
    """(rigid frames [R | p] (…, n, 4, 4), uniform scales (…, n)) of affine ``matrices``: R from the nearest
    rotation of the linear part, which must be a rotation times a uniform scale (within :data:`SCALE_TOLERANCE`)."""
    if not np.isfinite(matrices).all():
        raise doc.fail(f"{what}: the joints' transforms overflow (no finite pose)")
    linear = matrices[..., :3, :3]
    u, sigma, vt = np.linalg.svd(linear)
    if (np.linalg.det(linear) <= 0).any():
        bad = np.argwhere(np.linalg.det(linear) <= 0)[0]
        raise doc.fail(f"{what}: joint '{names[int(bad[-1])]}' is mirrored or singular (kinrig's joints are rigid)")
    spread = (sigma.max(axis=-1) - sigma.min(axis=-1)) / sigma.max(axis=-1)
    if (spread > SCALE_TOLERANCE).any():
        bad = np.argwhere(spread > SCALE_TOLERANCE)[0]
        raise doc.fail(
            f"{what}: joint '{names[int(bad[-1])]}' is scaled unevenly "
            f"(scales {np.round(sigma[tuple(bad)], 6).tolist()}); kinrig's joints are rigid"
        )
    frames = np.zeros_like(matrices)
    frames[..., :3, :3] = u @ vt
    frames[..., :3, 3] = matrices[..., :3, 3]
    frames[..., 3, 3] = 1.0
    return frames, sigma.mean(axis=-1)


def read_skin(path: str | Path) -> GltfSkin:
    """Read the skinned character at ``path`` (module docstring); every defect one InputError."""
    with np.errstate(all="ignore"):  # an overflow shows as a non-finite pose, refused in one line
        return _read_skin(path)


def _read_skin(path: str | Path) -> GltfSkin:
    doc = read_document(path)
    nodes = read_nodes(doc)
    skinned = [
        i for i, node in enumerate(doc.items("nodes")) if isinstance(node, dict) and "mesh" in node and "skin" in node
    ]
    if not skinned:
        raise doc.fail("no skinned mesh (no node has both a mesh and a skin): kinrig needs a skinned character")
    skins = sorted(
        {repr(doc.items("nodes")[i]["skin"]): doc.items("nodes")[i]["skin"] for i in skinned}.values(), key=repr
    )
    if len(skins) > 1:
        raise doc.fail(f"the skinned meshes use {len(skins)} skins ({skins}); kinrig reads one")
    skin = doc.item("skins", skins[0], f"nodes[{skinned[0]}].skin")
    joints = skin.get("joints")
    if not isinstance(joints, list) or not joints:
        raise doc.fail(f"skins[{skins[0]}] has no joints")
    for joint in joints:
        if not isinstance(joint, int) or isinstance(joint, bool) or not 0 <= joint < nodes.parents.size:
            raise doc.fail(f"skins[{skins[0]}]: joint node {joint!r} is out of range 0..{nodes.parents.size - 1}")
    if len(set(joints)) != len(joints):
        raise doc.fail(f"skins[{skins[0]}] lists a joint node twice")
    n = len(joints)
    names = _joint_names(nodes, joints)
    parents = _joint_parents(doc, nodes, joints, names)
    if "inverseBindMatrices" in skin:
        ibm = doc.accessor(skin["inverseBindMatrices"], f"skins[{skins[0]}].inverseBindMatrices", ("MAT4",))
        if len(ibm) < n:
            raise doc.fail(f"skins[{skins[0]}]: {len(ibm)} inverse bind matrices for {n} joints")
        ibm = ibm[:n].reshape(n, 4, 4).transpose(0, 2, 1)  # column-major
    else:
        ibm = np.tile(np.eye(4), (n, 1, 1))
    if np.abs(np.linalg.det(ibm[:, :3, :3])).min() < 1e-12 or not np.allclose(ibm[:, 3], [0, 0, 0, 1], atol=1e-6):
        raise doc.fail(f"skins[{skins[0]}]: an inverse bind matrix is singular or not affine")
    root = int(np.flatnonzero(parents < 0)[0])
    world = nodes.globals()[joints[root]] @ ibm[root]  # A: the bind space as the nodes place the root joint
    bind, bind_scale = rigid_frames(doc, world @ np.linalg.inv(ibm), names, "the bind pose")
    vertices, faces, weights = _mesh(doc, skinned, n)
    vertices = vertices @ world[:3, :3].T + world[:3, 3]
    rig = _rig(bind, parents, vertices, faces, weights, names)
    if not all(np.isfinite(a).all() for a in (rig.rest_translations, rig.joint_orients_deg, rig.vertices)):
        raise doc.fail("the node transforms and bind matrices give no finite rest pose")
    return GltfSkin(doc, nodes, list(joints), rig, bind, bind_scale)


#: Body names the model kinrig builds uses itself: a joint named so gets ``_<i>`` (as a repeated name does).
RESERVED_NAMES = re.compile(r"world|(?:vertex_)?target_\d+")


def _joint_names(nodes: NodeTree, joints: list[int]) -> list[str]:
    names: list[str] = []
    for i, node in enumerate(joints):
        name = nodes.names[node] or f"joint_{i}"
        names.append(f"{name}_{i}" if name in names or RESERVED_NAMES.fullmatch(name) else name)
    return names


def _joint_parents(doc: Document, nodes: NodeTree, joints: list[int], names: list[str]) -> IntArray:
    """Each joint's nearest joint ancestor (-1: none); exactly one joint may have none."""
    joint_of = {node: i for i, node in enumerate(joints)}
    parents = np.full(len(joints), -1, dtype=np.int64)
    for i, node in enumerate(joints):
        above = int(nodes.parents[node])
        while above >= 0 and above not in joint_of:
            above = int(nodes.parents[above])
        parents[i] = joint_of.get(above, -1)
    roots = [names[i] for i in np.flatnonzero(parents < 0)]
    if len(roots) != 1:
        raise doc.fail(
            f"the skin's joints are not one tree: {len(roots)} joints have no joint above them "
            f"({', '.join(roots[:4])}{' …' if len(roots) > 4 else ''})"
        )
    return parents


def _rig(
    bind: FloatArray, parents: IntArray, vertices: FloatArray, faces: IntArray, weights: SkinWeights, names: list[str]
) -> Rig:
    n = parents.size
    parent_frames = np.where(parents[:, None, None] >= 0, bind[parents.clip(0)], np.eye(4))
    rotation = parent_frames[:, :3, :3].transpose(0, 2, 1) @ bind[:, :3, :3]
    translation = np.einsum("nji,nj->ni", parent_frames[:, :3, :3], bind[:, :3, 3] - parent_frames[:, :3, 3])
    orients = np.degrees(euler_angles(rotation, "xyz"))
    return Rig(
        parents,
        translation,
        np.zeros((n, 3)),
        orients,
        [ROTATE_ORDER] * n,
        vertices,
        faces,
        weights,
        [],
        names,
    )


def _mesh(doc: Document, skinned: list[int], n: int) -> tuple[FloatArray, IntArray, SkinWeights]:
    """All primitives of the skinned mesh nodes, merged: vertices, triangles, weights."""
    points, triangles, vertex_ids, joint_ids, weight_values = [], [], [], [], []
    offset = 0
    nodes = doc.items("nodes")
    for node_index in skinned:
        mesh_index = nodes[node_index]["mesh"]
        mesh = doc.item("meshes", mesh_index, f"nodes[{node_index}].mesh")
        primitives = mesh.get("primitives")
        if not isinstance(primitives, list) or not primitives:
            raise doc.fail(f"meshes[{mesh_index}] has no primitives")
        for p, primitive in enumerate(primitives):
            where = f"meshes[{mesh_index}].primitives[{p}]"
            if not isinstance(primitive, dict) or not isinstance(primitive.get("attributes"), dict):
                raise doc.fail(f"{where} has no attributes")
            attributes = primitive["attributes"]
            if "POSITION" not in attributes:
                raise doc.fail(f"{where} has no POSITION")
            position = doc.accessor(attributes["POSITION"], f"{where} POSITION", ("VEC3",))
            count = len(position)
            indices = (
                doc.accessor(primitive["indices"], f"{where} indices", ("SCALAR",)).astype(np.int64)
                if "indices" in primitive
                else np.arange(count)
            )
            if indices.size and (indices.min() < 0 or indices.max() >= count):
                raise doc.fail(f"{where}: an index is out of range 0..{count - 1}")
            triangles.append(_triangles(doc, indices, primitive.get("mode", _TRIANGLES), where) + offset)
            v, j, w = _influences(doc, attributes, where, count, n)
            vertex_ids.append(v + offset)
            joint_ids.append(j)
            weight_values.append(w)
            points.append(position)
            offset += count
    vertices = np.concatenate(points)
    faces = np.concatenate(triangles)
    weights = SkinWeights.from_triples(
        np.concatenate(vertex_ids), np.concatenate(joint_ids), np.concatenate(weight_values), len(vertices), n
    )
    return vertices, faces, weights


def _triangles(doc: Document, indices: IntArray, mode: Any, where: str) -> IntArray:
    if mode == _TRIANGLES:
        if indices.size % 3:
            raise doc.fail(f"{where}: {indices.size} indices is not a whole number of triangles")
        return indices.reshape(-1, 3)
    if mode in (_STRIP, _FAN) and indices.size >= 3:
        k = np.arange(indices.size - 2)
        if mode == _FAN:
            return np.stack([indices[k + 1], indices[k + 2], np.full(k.size, indices[0])], axis=1)
        even = k % 2 == 0
        first = np.where(even, indices[k], indices[k + 1])
        second = np.where(even, indices[k + 1], indices[k])
        return np.stack([first, second, indices[k + 2]], axis=1)
    raise doc.fail(f"{where}: mode {mode!r} is not triangles (kinrig skins triangle meshes)")


def _influences(
    doc: Document, attributes: dict[str, Any], where: str, count: int, n: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """(vertex, joint, weight) triples of a primitive's JOINTS_k/WEIGHTS_k sets, rows checked and renormalised."""
    sets = sorted(int(key[7:]) for key in attributes if key.startswith("JOINTS_") and key[7:].isdigit())
    if not sets or "WEIGHTS_0" not in attributes:
        raise doc.fail(f"{where} has no JOINTS_0/WEIGHTS_0: the mesh is not skinned")
    joints, weights, steps = [], [], []
    for k in sets:
        if f"WEIGHTS_{k}" not in attributes:
            raise doc.fail(f"{where} has JOINTS_{k} but no WEIGHTS_{k}")
        joint = doc.accessor(attributes[f"JOINTS_{k}"], f"{where} JOINTS_{k}", ("VEC4",))
        weight = doc.accessor(attributes[f"WEIGHTS_{k}"], f"{where} WEIGHTS_{k}", ("VEC4",))
        if len(joint) != count or len(weight) != count:
            raise doc.fail(
                f"{where}: JOINTS_{k}/WEIGHTS_{k} have {len(joint)}/{len(weight)} entries for {count} vertices"
            )
        if joint.dtype.kind == "f" or weight.dtype.kind != "f":
            raise doc.fail(f"{where}: JOINTS_{k} must be integers and WEIGHTS_{k} floats or normalised integers")
        accessor = doc.item("accessors", attributes[f"WEIGHTS_{k}"], where)
        scale = _COMPONENTS[accessor["componentType"]][1]
        steps.append(0.0 if accessor["componentType"] == 5126 or scale is None else 0.5 / scale)
        joints.append(joint)
        weights.append(weight)
    joint = np.concatenate(joints, axis=1)
    weight = np.concatenate(weights, axis=1)
    if (weight < 0).any():
        vertex = int(np.argwhere(weight < 0)[0, 0])
        raise doc.fail(f"{where}: vertex {vertex} has a negative weight")
    used = weight > 0
    if ((joint < 0) | (joint >= n))[used].any():
        vertex = int(np.argwhere(used & ((joint < 0) | (joint >= n)))[0, 0])
        raise doc.fail(f"{where}: vertex {vertex} names joint {int(joint[vertex].max())}, the skin has {n}")
    sums = weight.sum(axis=1)
    tolerance = WEIGHT_SUM_TOLERANCE + 4 * sum(steps)
    off = np.abs(sums - 1.0) > tolerance
    if off.any():
        vertex = int(np.argmax(np.abs(sums - 1.0)))
        raise doc.fail(
            f"{where}: the weights of {int(off.sum())} vertices do not sum to 1 (vertex {vertex}: {sums[vertex]:.6g})"
        )
    rows, slots = np.nonzero(used)
    return rows, joint[rows, slots], (weight / sums[:, None])[rows, slots]


# ---------------------------------------------------------------------------------------------- poses


def pose_of_frames(skin: GltfSkin, frames: FloatArray) -> Pose:
    """The rig pose of joint frames (…, n, 4, 4) (the joint nodes' global transforms; module docstring)."""
    rig = skin.rig
    names = rig.names or []
    rigid, scale = rigid_frames(skin.document, frames, names, "a pose")
    ratio = scale / skin.bind_scale
    if (np.abs(ratio - 1.0) > SCALE_TOLERANCE).any():
        bad = np.argwhere(np.abs(ratio - 1.0) > SCALE_TOLERANCE)[0]
        raise skin.document.fail(
            f"joint '{names[int(bad[-1])]}' is scaled {float(ratio[tuple(bad)]):.6g} times its bind scale in a pose; "
            "kinrig's joints are rigid"
        )
    parents = rig.parents
    parent_frames = np.where(parents[:, None, None] >= 0, rigid[..., parents.clip(0), :, :], np.eye(4))
    local_rotation = np.swapaxes(parent_frames[..., :3, :3], -1, -2) @ rigid[..., :3, :3]
    orient = euler_matrices(np.radians(rig.joint_orients_deg), ["xyz"] * rig.num_joints)
    relative = np.swapaxes(orient, -1, -2) @ local_rotation
    euler = np.empty((*frames.shape[:-2], 3))
    for order in sorted(set(rig.rotate_orders)):
        chosen = [j for j, o in enumerate(rig.rotate_orders) if o == order]
        euler[..., chosen, :] = euler_angles(relative[..., chosen, :, :], order)
    local_t = np.einsum(
        "...nji,...nj->...ni", parent_frames[..., :3, :3], rigid[..., :3, 3] - parent_frames[..., :3, 3]
    )
    gap = np.linalg.norm(local_t - rig.rest_translations, axis=-1)[..., parents >= 0]
    return Pose(np.degrees(euler), rigid[..., rig.root, :3, 3].copy(), float(gap.max(initial=0.0)), local_t)


def rest_pose(skin: GltfSkin) -> Pose:
    """The pose the file's nodes hold without animation."""
    return pose_of_frames(skin, skin.nodes.globals()[skin.joints])


# ---------------------------------------------------------------------------------------------- animations

_PATHS = {"translation": 3, "rotation": 4, "scale": 3}


def animation_names(doc: Document) -> list[str]:
    """Each animation's name (``animation_<k>`` for one without a name)."""
    return [
        a["name"] if isinstance(a, dict) and isinstance(a.get("name"), str) and a["name"] else f"animation_{k}"
        for k, a in enumerate(doc.items("animations"))
    ]


def read_animation(skin: GltfSkin, name: str | None = None) -> tuple[str, FloatArray, Pose]:
    """(name, times (T,) from 0, the rig's pose at each) of the animation ``name`` (its name or its index;
    default the first). Frames are the union of its channels' keyframe times; each channel is sampled there
    by its interpolation (LINEAR: lerp, slerp for rotations; STEP; CUBICSPLINE: Hermite), clamped outside
    its range. Morph-weight channels are ignored."""
    with np.errstate(all="ignore"):  # an overflow shows as a non-finite pose, refused in one line
        return _read_animation(skin, name)


def _read_animation(skin: GltfSkin, name: str | None) -> tuple[str, FloatArray, Pose]:
    doc = skin.document
    names = animation_names(doc)
    if not names:
        raise doc.fail("the file has no animation")
    if name is None:
        index = 0
    elif name in names:
        index = names.index(name)
    elif name.isdigit() and int(name) < len(names):
        index = int(name)
    else:
        raise doc.fail(f"no animation {name!r} (animations: {', '.join(names)})")
    animation = doc.item("animations", index, "animation")
    where = f"animations[{index}]"
    channels = animation.get("channels")
    samplers = animation.get("samplers")
    if not isinstance(channels, list) or not isinstance(samplers, list) or not channels:
        raise doc.fail(f"{where} has no channels or samplers")
    tracks: list[tuple[int, str, str, FloatArray, FloatArray]] = []
    for c, channel in enumerate(channels):
        target = channel.get("target") if isinstance(channel, dict) else None
        if not isinstance(target, dict):
            raise doc.fail(f"{where}.channels[{c}] has no target")
        path = target.get("path")
        if path == "weights":
            continue
        if not isinstance(path, str) or path not in _PATHS:
            raise doc.fail(f"{where}.channels[{c}]: unknown target path {path!r}")
        node = target.get("node")
        if not isinstance(node, int) or isinstance(node, bool) or not 0 <= node < skin.nodes.parents.size:
            raise doc.fail(f"{where}.channels[{c}]: target node {node!r} is out of range")
        sampler_index = channel.get("sampler")
        if (
            not isinstance(sampler_index, int)
            or isinstance(sampler_index, bool)
            or not 0 <= sampler_index < len(samplers)
        ):
            raise doc.fail(f"{where}.channels[{c}]: sampler {sampler_index!r} is out of range")
        sampler = samplers[sampler_index]
        if not isinstance(sampler, dict):
            raise doc.fail(f"{where}.samplers[{sampler_index}] is not an object")
        interpolation = sampler.get("interpolation", "LINEAR")
        if interpolation not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise doc.fail(f"{where}.samplers[{sampler_index}]: unknown interpolation {interpolation!r}")
        times = doc.accessor(sampler.get("input"), f"{where}.samplers[{sampler_index}].input", ("SCALAR",))
        if times.dtype.kind != "f" or np.any(np.diff(times) <= 0):
            raise doc.fail(f"{where}.samplers[{sampler_index}]: input times must be floats, strictly increasing")
        kind = "VEC4" if path == "rotation" else "VEC3"
        values = doc.accessor(sampler.get("output"), f"{where}.samplers[{sampler_index}].output", (kind,))
        per_key = 3 if interpolation == "CUBICSPLINE" else 1
        if len(values) != per_key * len(times):
            raise doc.fail(
                f"{where}.samplers[{sampler_index}]: {len(values)} outputs for {len(times)} input times"
                + (" (CUBICSPLINE: 3 per time)" if per_key == 3 else "")
            )
        values = values.astype(np.float64)
        if path == "rotation":
            values = values[:, [3, 0, 1, 2]]  # (w, x, y, z)
        tracks.append((node, path, interpolation, times, values))
    if not tracks:
        raise doc.fail(f"{where} moves no node")
    times = np.unique(np.concatenate([track[3] for track in tracks]))
    trs = {
        "translation": np.repeat(skin.nodes.translation[None], times.size, axis=0),
        "rotation": np.repeat(skin.nodes.rotation[None], times.size, axis=0),
        "scale": np.repeat(skin.nodes.scale[None], times.size, axis=0),
    }
    for node, path, interpolation, keys, values in tracks:
        sampled = sample(keys, values, interpolation, times)
        if path == "rotation":
            length = np.linalg.norm(sampled, axis=-1, keepdims=True)
            if (length < 1e-6).any():
                raise doc.fail(f"{where}: a rotation of node {node} is a zero quaternion")
            sampled = sampled / length
        trs[path][:, node] = sampled
    world = skin.nodes.globals(trs["translation"], trs["rotation"], trs["scale"])
    pose = pose_of_frames(skin, world[:, skin.joints])
    euler = np.unwrap(pose.euler_deg, period=360.0, axis=0)
    return names[index], times - times[0], Pose(euler, pose.root, pose.stretch, pose.translations)


def sample(keys: FloatArray, values: FloatArray, interpolation: str, at: FloatArray) -> FloatArray:
    """(T, k) a glTF sampler's values at times ``at`` (clamped to its keys; rotations (w, x, y, z) slerped
    along the shorter arc for LINEAR)."""
    count = keys.size
    if interpolation == "CUBICSPLINE":
        in_tangent, value, out_tangent = values[0::3], values[1::3], values[2::3]
    else:
        value = values
    if count == 1:
        return np.repeat(value[:1], at.size, axis=0)
    k = np.clip(np.searchsorted(keys, at, side="right") - 1, 0, count - 2)
    span = keys[k + 1] - keys[k]
    u = np.clip((at - keys[k]) / span, 0.0, 1.0)[:, None]
    a, b = value[k], value[k + 1]
    if interpolation == "STEP":
        return np.where(at[:, None] >= keys[k + 1][:, None], b, a)
    if interpolation == "CUBICSPLINE":
        u2, u3 = u * u, u * u * u
        return (
            (2 * u3 - 3 * u2 + 1) * a
            + (u3 - 2 * u2 + u) * span[:, None] * out_tangent[k]
            + (-2 * u3 + 3 * u2) * b
            + (u3 - u2) * span[:, None] * in_tangent[k + 1]
        )
    if values.shape[1] != 4:
        return (1 - u) * a + u * b
    dot = np.einsum("ti,ti->t", a, b)[:, None]
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    small = angle < 1e-8
    sin = np.where(small, 1.0, np.sin(angle))
    wa = np.where(small, 1 - u, np.sin((1 - u) * angle) / sin)
    wb = np.where(small, u, np.sin(u * angle) / sin)
    return wa * a + wb * b


@dataclass(frozen=True)
class AnimationClip:
    """An animation as a kinrig clip, with what the clip cannot hold (:attr:`Pose.stretch`, model units)."""

    clip: Clip
    name: str
    stretch: float
    size: float


#: Frame spacings equal to this (seconds) make a clip with a frame rate.
EVEN_SPACING = 1e-6


def animation_clip(path: str | Path, name: str | None = None, skin: GltfSkin | None = None) -> AnimationClip:
    """The animation ``name`` of the character at ``path`` (:func:`read_animation`) as a clip of its rig:
    every joint's Euler angles (degrees, in its rotate order) and the root joint's translation, at the
    animation's keyframe times from 0 (with a frame rate when they are evenly spaced)."""
    from kinrig.core.mjcf import build_model
    from kinrig.core.naming import RigIndex
    from kinrig.core.pose import rest_qpos

    skin = read_skin(path) if skin is None else skin
    chosen, times, pose = read_animation(skin, name)
    model = build_model(skin.rig, mesh=False)
    index = RigIndex.from_model(model)
    qpos = np.tile(rest_qpos(model), (times.size, 1))
    qpos[:, index.qpos] = np.radians(pose.euler_deg)
    steps = np.diff(times)
    fps = None
    if steps.size and np.abs(steps - steps.mean()).max() <= EVEN_SPACING:
        fps = float(np.round(1.0 / steps.mean(), 6))
    size = skin.rig.size()
    notes = [f"from glTF animation '{chosen}' of {Path(path).name}"]
    if pose.stretch > 1e-6 * size:
        notes.append(
            f"the animation moves joints off their bind offsets by up to {pose.stretch:.3g} "
            f"({100 * pose.stretch / size:.2g}% of the size); kinrig's bones keep their rest lengths"
        )
    clip = clip_from_poses(model, times, qpos, root=pose.root, character=path, fps=fps, metadata=notes)
    return AnimationClip(clip, chosen, pose.stretch, size)


# ---------------------------------------------------------------------------------------------- handles

#: glTF's world: +Y is up and a character faces +Z, so its left is +X.
GLTF_LEFT = np.array([1.0, 0.0, 0.0])
GLTF_UP = np.array([0.0, 1.0, 0.0])


def find_gltf_handles(
    path: str | Path, rig: Rig, given: list[str] | None = None
) -> tuple[Robot, list[Found], list[Missing]]:
    """The head, hands and feet of an imported rig, by :func:`kinrig.io.robot_handles.find_handles` (names, else
    the skeleton's shape) on the rig's model at rest, sides and heights in glTF's world (:data:`GLTF_LEFT`,
    :data:`GLTF_UP`); ``given`` joint names override. A skeleton with none of them (not a humanoid) gets every
    chain end."""
    from kinrig.core.mjcf import build_model

    robot = describe(path, build_model(replace(rig, handles=[]), mesh=False))
    found, missing = find_handles(robot, given, frame=(GLTF_LEFT, GLTF_UP))
    if not found:  # not a humanoid: every chain end is a handle
        found = [
            Found(f"end {k}", name, "shape", "a chain end (no head, hands or feet found)")
            for k, name in enumerate(n for j, n in enumerate(rig.names or []) if not rig.children(j))
        ]
    return robot, found, missing


def load_gltf(path: str | Path) -> Rig:
    """The rig of the skinned glTF at ``path`` (:func:`read_skin`) with the handles :func:`find_gltf_handles`
    finds (head, hands, feet in that order)."""
    rig = read_skin(path).rig
    _, found, _ = find_gltf_handles(path, rig)
    names = rig.names or []
    rig.handles = [names.index(hit.body) for hit in found]
    return rig
