"""A Wavefront OBJ reader and writer for skinned meshes.

Ours rather than a general mesh loader because skinning weights index the ``v`` lines in file order:
general loaders (trimesh, meshio, Open3D) merge, split or reorder vertices when texture coordinates or
normals differ per corner, which silently breaks that indexing. We read only what skinning needs —
``v`` positions in order and faces (``v``, ``v/vt``, ``v//vn``, ``v/vt/vn``, negative indices, polygons
fan-triangulated) — and ignore texture coordinates, normals, groups and materials.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinrig.core.errors import BundleError
from kinrig.core.rig import FloatArray, IntArray
from kinrig.io.atomic import atomic_open
from kinrig.io.textfile import read_text


def read_obj(path: str | Path) -> tuple[FloatArray, IntArray]:
    """(vertices (V, 3), triangles (F, 3)) of an OBJ file; polygons are split into triangle fans."""
    path = Path(path)
    text = read_text(path, "mesh file", BundleError)
    vertices: list[tuple[float, float, float]] = []
    polygons: list[tuple[int, list[int]]] = []  # (line, 0-based vertex indices), resolved after reading
    for number, raw in enumerate(text.splitlines(), start=1):
        tokens = raw.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if tokens[0] == "v":
            if len(tokens) < 4:
                raise BundleError(path, "a 'v' line needs three coordinates", number)
            try:
                xyz = (float(tokens[1]), float(tokens[2]), float(tokens[3]))
            except ValueError:
                raise BundleError(path, f"non-numeric vertex coordinate in {raw.strip()!r}", number) from None
            if not all(np.isfinite(xyz)):
                raise BundleError(path, "vertex coordinate is not finite", number)
            vertices.append(xyz)
        elif tokens[0] == "f":
            if len(tokens) < 4:
                raise BundleError(path, "a face needs at least three vertices", number)
            corners = []
            for corner in tokens[1:]:
                head = corner.split("/", 1)[0]
                try:
                    index = int(head)
                except ValueError:
                    raise BundleError(path, f"bad face vertex {corner!r}", number) from None
                if index == 0:
                    raise BundleError(path, "face vertex index 0 (OBJ indices start at 1)", number)
                # a negative index counts back from the vertices read so far
                corners.append(index - 1 if index > 0 else len(vertices) + index)
            polygons.append((number, corners))
    if not vertices:
        raise BundleError(path, "the mesh has no vertices")
    if not polygons:
        raise BundleError(path, "the mesh has no faces")
    count = len(vertices)
    triangles: list[tuple[int, int, int]] = []
    for number, corners in polygons:
        for index in corners:
            if not 0 <= index < count:
                raise BundleError(path, f"face refers to vertex {index + 1}, the mesh has {count}", number)
        triangles.extend((corners[0], corners[k], corners[k + 1]) for k in range(1, len(corners) - 1))
    return np.asarray(vertices, dtype=np.float64), np.asarray(triangles, dtype=np.int64)


def write_obj(path: str | Path, vertices: FloatArray, faces: IntArray, comment: str = "") -> None:
    """Write vertices (full precision, so a read gives equal values) and faces, atomically."""
    with atomic_open(path) as handle:
        if comment:
            handle.writelines(f"# {line}\n" for line in comment.splitlines())
        handle.writelines(f"v {x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(vertices, dtype=np.float64).tolist())
        handle.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in np.asarray(faces).tolist())
