"""Read and write CS520 rig bundles: a ``skin.config`` naming the mesh, hierarchy, rest transforms,
weights and IK handles (format: docs/bundles.md).

Every defect raises :class:`~kinrig.core.errors.BundleError` naming the file and line. Weight rows that do not
sum to 1 (beyond 1e-6) are renormalised with a :class:`~kinrig.core.errors.BundleWarning`; a vertex with no
weight at all is refused. A weights file that is named but missing (the course's dragon) loads as
``weights=None`` with a warning; a missing mesh, hierarchy or rest-transforms file is an error.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinrig.core.errors import BundleError, BundleWarning
from kinrig.core.rig import JointLimit, Rig, SkinWeights
from kinrig.core.rotations import AXES, ROTATE_ORDERS
from kinrig.io.atomic import atomic_open, write_text_atomic
from kinrig.io.obj import read_obj, write_obj
from kinrig.io.textfile import finite_number, read_text

CONFIG_KEYS = (
    "meshFilename",
    "jointHierarchyFilename",
    "jointRestTransformsFilename",
    "jointWeightsFilename",
    "IKJointIDs",
    "jointInfoFilename",
)
REQUIRED_KEYS = ("meshFilename", "jointHierarchyFilename", "jointRestTransformsFilename")
ROW_SUM_TOLERANCE = 1e-6
NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")

Token = tuple[str, int]  # (text, line number)


def _tokens(text: str) -> Iterator[Token]:
    for number, line in enumerate(text.splitlines(), start=1):
        for token in line.split():
            yield token, number


def _last_line(text: str) -> int:
    return max(1, len(text.splitlines()))


def _number(path: Path, token: Token, what: str) -> float:
    return finite_number(token[0], what, path, token[1], BundleError)


def _integer(path: Path, token: Token, what: str) -> int:
    try:
        value = int(token[0])
    except ValueError:
        raise BundleError(path, f"{what}: {token[0]!r} is not an integer", token[1]) from None
    if abs(value) >= 2**31:  # no count or index is this large; numpy's int64 would overflow on some
        raise BundleError(path, f"{what}: {token[0]!r} is too large", token[1])
    return value


def read_config(path: str | Path) -> dict[str, tuple[str, int]]:
    """The ``*key`` → (value, line) entries of a skin.config; the value is the next non-comment line."""
    path = Path(path)
    lines = read_text(path, "skin.config", BundleError).splitlines()
    entries: dict[str, tuple[str, int]] = {}
    pending: tuple[str, int] | None = None
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("*"):
            if pending is not None:
                raise BundleError(path, f"key *{pending[0]} has no value", pending[1])
            key = line[1:].strip()
            if key not in CONFIG_KEYS:
                raise BundleError(path, f"unknown key *{key} (known: {', '.join(CONFIG_KEYS)})", number)
            if key in entries:
                raise BundleError(path, f"key *{key} given twice", number)
            pending = (key, number)
        elif pending is None:
            raise BundleError(path, f"value {line!r} without a *key line before it", number)
        else:
            entries[pending[0]] = (line, number)
            pending = None
    if pending is not None:
        raise BundleError(path, f"key *{pending[0]} has no value", pending[1])
    for key in REQUIRED_KEYS:
        if key not in entries:
            raise BundleError(path, f"missing key *{key}")
    return entries


def read_hierarchy(path: Path) -> np.ndarray:
    """Parent index per joint; exactly one root (-1), no cycles."""
    text = read_text(path, "joint hierarchy file", BundleError)
    tokens = list(_tokens(text))
    if not tokens:
        raise BundleError(path, "the joint hierarchy is empty")
    parents = np.array([_integer(path, t, "parent index") for t in tokens], dtype=np.int64)
    count = parents.size
    for index, (value, token) in enumerate(zip(parents.tolist(), tokens, strict=True)):
        if not -1 <= value < count:
            raise BundleError(path, f"joint {index}: parent {value} is out of range -1..{count - 1}", token[1])
        if value == index:
            raise BundleError(path, f"joint {index} is its own parent", token[1])
    roots = np.flatnonzero(parents == -1)
    if roots.size != 1:
        line = tokens[int(roots[1])][1] if roots.size > 1 else _last_line(text)
        raise BundleError(path, f"expected exactly one root (parent -1), found {roots.size}", line)
    for start in range(count):  # every joint must reach the root within `count` steps
        joint, steps = start, 0
        while joint != -1:
            joint, steps = int(parents[joint]), steps + 1
            if steps > count:
                raise BundleError(path, f"joint {start} is on a cycle of parents", tokens[start][1])
    return parents


def read_rest_transforms(path: Path, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(translations, Euler angles in degrees, joint orients in degrees, rotate orders) for ``count`` joints."""
    text = read_text(path, "rest transforms file", BundleError)
    tokens = list(_tokens(text))
    numeric = 9 * count
    if len(tokens) not in (numeric, numeric + count):
        line = tokens[numeric][1] if len(tokens) > numeric else _last_line(text)
        raise BundleError(
            path,
            f"expected {numeric} numbers (translations, Euler angles, orients of {count} joints) and optionally "
            f"{count} rotate orders, found {len(tokens)} tokens",
            line,
        )
    values = np.array([_number(path, t, "rest transform") for t in tokens[:numeric]]).reshape(3, count, 3)
    orders = []
    for index, token in enumerate(tokens[numeric:]):
        if token[0] not in ROTATE_ORDERS:
            raise BundleError(
                path, f"joint {index}: unknown rotate order {token[0]!r} (use {', '.join(ROTATE_ORDERS)})", token[1]
            )
        orders.append(token[0])
    return values[0], values[1], values[2], orders or ["xyz"] * count


def read_weights(path: Path, num_vertices: int, num_joints: int) -> SkinWeights:
    """Sparse weights; rows are renormalised (with a warning) when they do not sum to 1."""
    text = read_text(path, "joint weights file", BundleError)
    tokens = list(_tokens(text))
    if len(tokens) < 2:
        raise BundleError(path, "expected the vertex count and the joint count first", _last_line(text))
    declared_vertices = _integer(path, tokens[0], "vertex count")
    declared_joints = _integer(path, tokens[1], "joint count")
    if declared_vertices != num_vertices:
        raise BundleError(path, f"vertex count {declared_vertices} but the mesh has {num_vertices}", tokens[0][1])
    if declared_joints != num_joints:
        raise BundleError(path, f"joint count {declared_joints} but the hierarchy has {num_joints}", tokens[1][1])
    body = tokens[2:]
    if len(body) % 3:
        raise BundleError(path, "expected 'vertex joint weight' triples; the last one is incomplete", body[-1][1])
    if not body:
        raise BundleError(path, "the weights file has no weights", _last_line(text))
    vertex = np.empty(len(body) // 3, dtype=np.int64)
    joint = np.empty_like(vertex)
    weight = np.empty(vertex.size)
    for k in range(vertex.size):
        v_token, j_token, w_token = body[3 * k : 3 * k + 3]
        vertex[k] = _integer(path, v_token, "vertex index")
        joint[k] = _integer(path, j_token, "joint index")
        weight[k] = _number(path, w_token, "weight")
        if not 0 <= vertex[k] < num_vertices:
            raise BundleError(path, f"vertex {vertex[k]} is out of range 0..{num_vertices - 1}", v_token[1])
        if not 0 <= joint[k] < num_joints:
            raise BundleError(path, f"joint {joint[k]} is out of range 0..{num_joints - 1}", j_token[1])
        if weight[k] < 0:
            raise BundleError(path, f"negative weight {weight[k]}", w_token[1])
    sums = np.bincount(vertex, weights=weight, minlength=num_vertices)
    empty = np.flatnonzero(sums <= 0)
    if empty.size:
        raise BundleError(path, f"vertex {empty[0]} has no weight ({empty.size} vertices have none)")
    off = np.abs(sums - 1.0) > ROW_SUM_TOLERANCE
    if off.any():
        worst = int(np.argmax(np.abs(sums - 1.0)))
        warnings.warn(
            f"{path}: {int(off.sum())} vertices have weights not summing to 1 (vertex {worst}: "
            f"{sums[worst]:.6g}); renormalised",
            BundleWarning,
            stacklevel=2,
        )
        weight = weight / sums[vertex]
    return SkinWeights.from_triples(vertex, joint, weight, num_vertices, num_joints)


@dataclass
class JointInfo:
    """What a joint info file says: names (None: none given), limits, stiffness and orientation handles."""

    names: list[str] | None
    limits: dict[int, dict[str, JointLimit]]
    stiffness: dict[int, float]
    orient: list[int]


#: joint info keywords: ``stiffness K`` (the joint's IK stiffness) and ``orient`` (its handle takes orientation)
INFO_KEYWORDS = ("stiffness", "orient")


def read_joint_info(path: Path, count: int) -> JointInfo:
    """A joint info file: ``index [name|-] [axis lower upper]... [stiffness K] [orient]`` (degrees)."""
    text = read_text(path, "joint info file", BundleError)
    names: dict[int, str] = {}
    limits: dict[int, dict[str, JointLimit]] = {}
    stiffness: dict[int, float] = {}
    orient: list[int] = []
    seen: set[int] = set()
    for number, raw in enumerate(text.splitlines(), start=1):
        tokens = raw.split("#", 1)[0].split()
        if not tokens:
            continue
        index = _integer(path, (tokens[0], number), "joint index")
        if not 0 <= index < count:
            raise BundleError(path, f"joint {index} is out of range 0..{count - 1}", number)
        if index in seen:
            raise BundleError(path, f"joint {index} is listed twice", number)
        seen.add(index)
        rest = []
        words = iter(tokens[1:])
        for word in words:  # the keywords (never names: those may not be keywords) may stand anywhere
            if word == "orient":
                orient.append(index)
            elif word == "stiffness":
                value = _number(path, (next(words, "(missing)"), number), "stiffness")
                if value <= 0:
                    raise BundleError(path, f"stiffness {value} must be positive", number)
                stiffness[index] = value
            else:
                rest.append(word)
        if len(rest) % 3 == 1:
            if rest[0] != "-":
                if not NAME_PATTERN.match(rest[0]) or re.fullmatch(r"target_\d+", rest[0]) or rest[0] in INFO_KEYWORDS:
                    raise BundleError(path, f"{rest[0]!r} is not a usable joint name", number)
                names[index] = rest[0]
            rest = rest[1:]
        if len(rest) % 3:
            raise BundleError(path, "limits come as 'axis lower upper' triples", number)
        for k in range(0, len(rest), 3):
            axis = rest[k]
            if axis not in AXES:
                raise BundleError(path, f"limit axis {axis!r} is not x, y or z", number)
            lower = _number(path, (rest[k + 1], number), "lower limit")
            upper = _number(path, (rest[k + 2], number), "upper limit")
            if lower > upper:
                raise BundleError(path, f"limit {axis}: lower {lower} is above upper {upper}", number)
            limits.setdefault(index, {})[axis] = JointLimit(lower, upper)
    if not names:
        return JointInfo(None, limits, stiffness, orient)
    full = [names.get(i, f"joint_{i}") for i in range(count)]
    if len(set(full)) != count:
        raise BundleError(path, "joint names must be unique")
    return JointInfo(full, limits, stiffness, orient)


def _read_handles(path: Path, value: str, line: int, count: int) -> list[int]:
    handles = []
    for part in value.replace(",", " ").split():
        index = _integer(path, (part, line), "IK joint id")
        if not 0 <= index < count:
            raise BundleError(path, f"IK joint id {index} is out of range 0..{count - 1}", line)
        if index in handles:
            raise BundleError(path, f"IK joint id {index} is given twice", line)
        handles.append(index)
    return handles


def _named_file(config_path: Path, config: dict[str, tuple[str, int]], key: str) -> Path:
    """The file ``*key`` names, beside ``config_path``; a folder (``/``, ``.``) is refused at the config's line."""
    value, line = config[key]
    path = config_path.parent / value
    if path.is_dir():
        raise BundleError(config_path, f"*{key} names {value!r}, a directory, not a file", line)
    return path


def load_bundle(config_path: str | Path) -> Rig:
    """Load the rig a ``skin.config`` describes (files are resolved beside it)."""
    config_path = Path(config_path)
    if config_path.is_dir():
        config_path = config_path / "skin.config"
    config = read_config(config_path)
    folder = config_path.parent
    vertices, faces = read_obj(_named_file(config_path, config, "meshFilename"))
    parents = read_hierarchy(_named_file(config_path, config, "jointHierarchyFilename"))
    count = parents.size
    translations, euler, orients, orders = read_rest_transforms(
        _named_file(config_path, config, "jointRestTransformsFilename"), count
    )
    weights = None
    if "jointWeightsFilename" in config:
        weights_path = folder / config["jointWeightsFilename"][0]
        if weights_path.exists():
            weights = read_weights(_named_file(config_path, config, "jointWeightsFilename"), vertices.shape[0], count)
        else:
            warnings.warn(
                f"{weights_path}: weights file not found; loaded without weights (make some with 'kinrig weights')",
                BundleWarning,
                stacklevel=2,
            )
    handles: list[int] = []
    if "IKJointIDs" in config:
        handles = _read_handles(config_path, *config["IKJointIDs"], count)
    info = JointInfo(None, {}, {}, [])
    if "jointInfoFilename" in config:
        info = read_joint_info(_named_file(config_path, config, "jointInfoFilename"), count)
    return Rig(
        parents,
        translations,
        euler,
        orients,
        orders,
        vertices,
        faces,
        weights,
        handles,
        info.names,
        info.limits,
        info.stiffness,
        info.orient,
    )


def format_weights(weights: SkinWeights) -> str:
    """The course's weights file text, at full precision."""
    lines = [str(weights.num_vertices), str(weights.num_joints)]
    lines += [
        f"{v} {j} {w!r}"
        for v, j, w in zip(weights.vertex.tolist(), weights.joint.tolist(), weights.weight.tolist(), strict=True)
    ]
    return "\n".join(lines) + "\n"


def write_weights(path: str | Path, weights: SkinWeights) -> None:
    write_text_atomic(path, format_weights(weights))


def write_bundle(rig: Rig, folder: str | Path, mesh_name: str = "mesh.obj") -> Path:
    """Write ``rig`` as a bundle in ``folder`` (each file atomically); returns the skin.config path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)

    def numbers(rows: np.ndarray) -> str:
        return "\n".join(" ".join(repr(float(x)) for x in row) for row in rows)

    config = [
        ("meshFilename", mesh_name),
        ("jointHierarchyFilename", "jointHierarchy.txt"),
        ("jointRestTransformsFilename", "jointRestTransforms.txt"),
    ]
    write_obj(folder / mesh_name, rig.vertices, rig.faces)
    write_text_atomic(folder / "jointHierarchy.txt", " ".join(str(p) for p in rig.parents.tolist()) + "\n")
    transforms = [
        numbers(rig.rest_translations.reshape(1, -1)),
        numbers(rig.rest_euler_deg.reshape(1, -1)),
        numbers(rig.joint_orients_deg.reshape(1, -1)),
        " ".join(rig.rotate_orders),
    ]
    write_text_atomic(folder / "jointRestTransforms.txt", "\n".join(transforms) + "\n")
    if rig.weights is not None:
        write_weights(folder / "jointWeights.txt", rig.weights)
        config.append(("jointWeightsFilename", "jointWeights.txt"))
    config.append(("IKJointIDs", ", ".join(str(h) for h in rig.handles)))
    if rig.names or rig.limits or rig.stiffness or rig.orient:
        with atomic_open(folder / "jointInfo.txt") as handle:
            handle.write(
                "# kinrig joint info: index, name ('-' for none), 'axis lower upper' (degrees), 'stiffness K' (IK),"
                " 'orient' (the handle's target takes an orientation)\n"
            )
            for i in range(rig.num_joints):
                name = rig.names[i] if rig.names else "-"
                fields = [f"{axis} {lim.lower!r} {lim.upper!r}" for axis, lim in sorted(rig.limits.get(i, {}).items())]
                if i in rig.stiffness:
                    fields.append(f"stiffness {rig.stiffness[i]!r}")
                if i in rig.orient:
                    fields.append("orient")
                handle.write(" ".join([str(i), name, *fields]) + "\n")
        config.append(("jointInfoFilename", "jointInfo.txt"))
    if not rig.handles:
        config = [entry for entry in config if entry[0] != "IKJointIDs"]
    write_text_atomic(folder / "skin.config", "".join(f"*{key}\n{value}\n\n" for key, value in config))
    return folder / "skin.config"
