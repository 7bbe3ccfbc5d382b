"""BVH export: the skeleton and a clip as a Biovision hierarchy (``kinrig export -o OUT.bvh``).

Each rig joint is a BVH joint with OFFSET = its rest translation (in its parent's frame) and three rotation
channels in its rotate order: for order ``abc`` (a point turns about a first) kinrig's R_euler = R_c·R_b·R_a,
and BVH composes channels as listed (R = R_1·R_2·R_3), so they are listed ``c b a``. The joint orient is
folded in: the channels hold the angles of R_orient · R_euler decomposed in that order, so a BVH reader's
FK gives kinrig's joint frames. The root also has Xposition Yposition Zposition (its translation; root OFFSET
0 0 0) and carries the up turn G of :mod:`kinrig.io.gltf` (y-up, as BVH files usually are). Angles are unwrapped
over the frames (no ±360° jumps); leaves end in an ``End Site`` at the joint itself. Units: the model's.
"""

from __future__ import annotations

import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.rig import Rig
from kinrig.core.rotations import AXES
from kinrig.io.gltf import local_quaternions

_CHANNEL = {"x": "Xrotation", "y": "Yrotation", "z": "Zrotation"}


def listed_angles(rotation: FloatArray, listed: str) -> FloatArray:
    """Angles (…, 3) (radians, in ``listed`` order) with R = R_l0(a0) · R_l1(a1) · R_l2(a2) for rotations (…, 3, 3).

    For distinct axes i, j, k = ``listed`` with parity s (+1 for xyz, yzx, zxy):
    a1 = asin(s·R[i,k]), a0 = atan2(−s·R[j,k], R[k,k]), a2 = atan2(−s·R[i,j], R[i,i]).
    """
    i, j, k = (AXES.index(a) for a in listed)
    s = 1.0 if listed in ("xyz", "yzx", "zxy") else -1.0
    r = np.asarray(rotation)
    middle = np.arcsin(np.clip(s * r[..., i, k], -1.0, 1.0))
    first = np.arctan2(-s * r[..., j, k], r[..., k, k])
    last = np.arctan2(-s * r[..., i, j], r[..., i, i])
    return np.stack([first, middle, last], axis=-1)


def quat_matrices(quats: FloatArray) -> FloatArray:
    """Rotation matrices (…, 3, 3) of unit quaternions (…, 4) (w, x, y, z)."""
    w, x, y, z = np.moveaxis(np.asarray(quats), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def bvh_text(
    rig: Rig,
    euler: FloatArray,
    frame_time: float,
    *,
    turn: FloatArray | None = None,
    root: FloatArray | None = None,
) -> str:
    """The BVH of ``euler`` (T, n, 3) radians (kinrig's Euler angles), ``root`` (T, 3) translations (default
    rest), frames ``frame_time`` seconds apart (module docstring)."""
    g = np.eye(3) if turn is None else np.asarray(turn, dtype=np.float64)
    euler = np.asarray(euler, dtype=np.float64)
    frames, n = euler.shape[:2]
    columns: list[FloatArray] = []
    lines = ["HIERARCHY"]
    translation = np.tile(rig.rest_translations[rig.root], (frames, 1)) if root is None else np.asarray(root)

    local = quat_matrices(local_quaternions(rig, euler))  # (T, n, 3, 3): R_orient · R_euler

    def channels(j: int) -> tuple[str, FloatArray]:
        listed = rig.rotate_orders[j][::-1]
        rotation = local[:, j]
        if j == rig.root:
            rotation = g @ rotation
        angles = np.degrees(np.unwrap(listed_angles(rotation, listed), axis=0))
        return " ".join(_CHANNEL[a] for a in listed), angles

    def write(j: int, depth: int) -> None:
        pad = "  " * depth
        names, angles = channels(j)
        if j == rig.root:
            lines.extend(
                [
                    "ROOT " + rig.joint_name(j),
                    "{",
                    "  OFFSET 0 0 0",
                    "  CHANNELS 6 Xposition Yposition Zposition " + names,
                ]
            )
            columns.append(translation @ g.T)
        else:
            offset = " ".join(f"{v:.9g}" for v in rig.rest_translations[j])
            lines.extend(
                [f"{pad}JOINT {rig.joint_name(j)}", f"{pad}{{", f"{pad}  OFFSET {offset}", f"{pad}  CHANNELS 3 {names}"]
            )
        columns.append(angles)
        children = rig.children(j)
        for child in children:
            write(child, depth + 1)
        if not children:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 0 0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    write(rig.root, 0)
    table = np.hstack(columns)
    assert table.shape == (frames, 3 * n + 3)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time:.9g}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in table.tolist()]
    return "\n".join(lines) + "\n"
