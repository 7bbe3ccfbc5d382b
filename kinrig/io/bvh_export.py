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
from kinrig.core.rotations import AXES, euler_angles

_CHANNEL = {"x": "Xrotation", "y": "Yrotation", "z": "Zrotation"}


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

    local = rig.local_rotations(euler)  # (T, n, 3, 3): R_orient · R_euler

    def channels(j: int) -> tuple[str, FloatArray]:
        order = rig.rotate_orders[j]
        listed = order[::-1]
        rotation = local[:, j]
        if j == rig.root:
            rotation = g @ rotation
        angles = euler_angles(rotation, order)[:, [AXES.index(a) for a in listed]]
        return " ".join(_CHANNEL[a] for a in listed), np.degrees(np.unwrap(angles, axis=0))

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
