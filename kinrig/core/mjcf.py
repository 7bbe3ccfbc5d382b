"""Turn a :class:`~kinrig.core.rig.Rig` into an MJCF model (the one place that does; contract in
:mod:`kinrig.core.naming`).

We write the XML text ourselves and parse it into an ``MjSpec`` (``MjSpec.to_xml`` rounds to 6 significant
digits, and the digits would be MuJoCo's, not ours: docs/formats.md). Numbers the rig
holds (translations, angles and limits in radians, vertices, stiffness) are written at full precision
(``repr``). Numbers kinrig computes from them are rounded, because their last bits depend on the machine (the
BLAS kernel and SIMD maths numpy picks for the CPU):

- the rig's size to 6 significant digits (the visual radii and the tiny inertia are exact products of it);
- joint-orient quaternions to 11 decimals, first non-zero component positive (MuJoCo renormalises; a turn
  moves by at most ~2e-11 rad);
- the targets' rest positions (forward kinematics) to 11 significant digits at the scale of the size.

So a rig gives the same bytes on any machine and with any MuJoCo, unless a value lies within a few units in the
last place of a rounding boundary. The mesh is inlined, so the file needs no other file and opens from wherever
it is written.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from kinrig.core.errors import KinrigError
from kinrig.core.naming import (
    HANDLES_TEXT,
    JOINTS_TEXT,
    ORIENT_TEXT,
    REST_KEY,
    SKIN_MESH,
    STIFFNESS_NUMERIC,
    hinge_name,
    target_name,
)
from kinrig.core.rig import Rig
from kinrig.core.rotations import euler_matrix, hinge_axis_sequence, matrix_to_quat

AXIS_VECTORS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
OFFSCREEN_SIZE = (1600, 1200)  # two 800x600 frames side by side fit, and 800x600 needs at least this much
SIZE_DIGITS = 6  # significant digits of the rig's size
QUAT_DECIMALS = 11  # decimals of a joint orient's quaternion components
POSITION_DIGITS = 11  # significant digits, at the size's scale, of a world position kinrig computes


def _numbers(values: Iterable[float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _rounded(values: Iterable[float], decimals: int) -> str:
    """:func:`_numbers` of ``values`` rounded to ``decimals`` places (−0.0 written as 0.0)."""
    return _numbers(np.round(np.fromiter(values, dtype=np.float64), decimals) + 0.0)


def _quat(quat: np.ndarray) -> str:
    """A unit quaternion rounded to QUAT_DECIMALS, signed so that its first non-zero component is positive (q and
    −q are one turn; for a half turn w is ±1e-17 or so, and its sign is noise)."""
    q = np.round(quat, QUAT_DECIMALS)
    return _numbers((q if q[np.flatnonzero(q)[0]] > 0 else -q) + 0.0)  # + 0.0: no -0.0


def mjcf_xml(rig: Rig, *, mesh: bool = True, model_name: str = "kinrig") -> str:
    """The MJCF text of ``rig``: a body per joint, three hinges per body in the rotate order, sites,
    mocap targets, a ``rest`` keyframe, visual-only bone geoms and (if ``mesh``) the rest mesh."""
    size = float(f"{rig.size():.{SIZE_DIGITS}g}")
    # decimals that keep POSITION_DIGITS significant digits of a length of about the size
    position_decimals = POSITION_DIGITS - 1 - (math.floor(math.log10(size)) if size > 0 else 0)
    rest_world = rig.global_transforms()
    bone_radius, site_radius, target_radius = 0.006 * size, 0.01 * size, 0.016 * size
    # qpos and mpos of the rest keyframe, in the order the bodies and hinges are written
    rest_qpos: list[float] = []

    lines = [
        f"<mujoco model={quoteattr(model_name)}>",
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option gravity="0 0 0"/>',
        "  <visual>",
        f'    <global offwidth="{OFFSCREEN_SIZE[0]}" offheight="{OFFSCREEN_SIZE[1]}"/>',
        '    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>',
        "  </visual>",
        "  <default>",
        '    <geom contype="0" conaffinity="0" mass="0"/>',
        '    <site type="sphere" rgba="0.95 0.75 0.1 1" group="1"/>',
        '    <default class="bone"><geom type="capsule" rgba="0.9 0.9 0.95 1" group="1"/></default>',
        '    <default class="target"><geom type="sphere" rgba="1 0.15 0.1 0.9" group="2"/></default>',
        '    <default class="skin"><geom type="mesh" rgba="0.75 0.62 0.5 1" group="0"/></default>',
        "  </default>",
    ]
    if mesh:
        lines += [
            "  <asset>",
            f'    <mesh name="{SKIN_MESH}" inertia="shell" vertex="{_numbers(rig.vertices.ravel())}"',
            f'          face="{" ".join(str(int(i)) for i in rig.faces.ravel())}"/>',
            "  </asset>",
        ]
    lines += ["  <worldbody>", '    <light pos="0 0 10" dir="0 0 -1" directional="true" diffuse="0.4 0.4 0.4"/>']
    if mesh:
        lines.append(f'    <geom name="{SKIN_MESH}" class="skin" mesh="{SKIN_MESH}"/>')

    def write_body(joint: int, depth: int) -> None:
        pad = "    " + "  " * depth
        name = rig.joint_name(joint)
        orient = matrix_to_quat(euler_matrix(np.radians(rig.joint_orients_deg[joint]), "xyz"))
        lines.append(
            f'{pad}<body name={quoteattr(name)} pos="{_numbers(rig.rest_translations[joint])}" quat="{_quat(orient)}">'
        )
        tiny = 1e-6 * size**2
        lines.append(f'{pad}  <inertial pos="0 0 0" mass="0.001" diaginertia="{tiny!r} {tiny!r} {tiny!r}"/>')
        for axis in hinge_axis_sequence(rig.rotate_orders[joint]):
            limit = rig.limit(joint, axis)
            span = f' range="{_numbers(np.radians([limit.lower, limit.upper]))}"' if limit else ""
            lines.append(
                f'{pad}  <joint name={quoteattr(hinge_name(name, axis))} type="hinge" '
                f'axis="{_numbers(AXIS_VECTORS[axis])}"{span}/>'
            )
            rest_qpos.append(float(np.radians(rig.rest_euler_deg[joint, "xyz".index(axis)])))
        lines.append(f'{pad}  <site name={quoteattr(name)} size="{site_radius!r}"/>')
        for child in rig.children(joint):
            offset = rig.rest_translations[child]
            if np.linalg.norm(offset) > 1e-9 * size:
                lines.append(f'{pad}  <geom class="bone" size="{bone_radius!r}" fromto="0 0 0 {_numbers(offset)}"/>')
        for child in rig.children(joint):
            write_body(child, depth + 1)
        lines.append(f"{pad}</body>")

    write_body(rig.root, 0)
    targets = [rest_world[h, :3, 3] for h in rig.handles]
    for k, position in enumerate(targets):
        # The explicit inertial frame at the body's origin: MuJoCo's compiler would put a massless body's
        # frame at its pos (far off the body), and its rotate gesture turns a mocap body about that frame.
        lines.append(
            f'    <body name="{target_name(k)}" mocap="true" pos="{_rounded(position, position_decimals)}">'
            '<inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>'
            f'<geom class="target" size="{target_radius!r}"/></body>'
        )
    lines.append("  </worldbody>")
    joint_names = " ".join(rig.joint_name(i) for i in range(rig.num_joints))
    mpos = f' mpos="{_rounded(np.ravel(targets), position_decimals)}"' if targets else ""
    lines += [
        "  <keyframe>",
        f'    <key name="{REST_KEY}" qpos="{_numbers(rest_qpos)}"{mpos}/>',
        "  </keyframe>",
        "  <custom>",
        f'    <text name="{JOINTS_TEXT}" data={quoteattr(joint_names)}/>',
    ]
    if rig.handles:
        lines.append(f'    <text name="{HANDLES_TEXT}" data="{" ".join(str(h) for h in rig.handles)}"/>')
    if rig.orient:
        lines.append(f'    <text name="{ORIENT_TEXT}" data="{" ".join(str(h) for h in rig.orient)}"/>')
    if rig.stiffness:  # 0: not given, the IK's default rule applies (kinrig.ik.stiffness)
        values = [rig.stiffness.get(i, 0.0) for i in range(rig.num_joints)]
        lines.append(f'    <numeric name="{STIFFNESS_NUMERIC}" size="{rig.num_joints}" data="{_numbers(values)}"/>')
    lines += ["  </custom>", "</mujoco>", ""]
    return "\n".join(lines)


def build_spec(rig: Rig, *, mesh: bool = True) -> tuple[mujoco.MjSpec, str]:
    """(spec, xml): the rig's model as an editable ``MjSpec`` and the full-precision MJCF it came from."""
    xml = mjcf_xml(rig, mesh=mesh)
    try:
        return mujoco.MjSpec.from_string(xml), xml
    except ValueError as err:
        raise KinrigError(f"MuJoCo refused the converted model: {_first_line(err)}") from None


def build_model(rig: Rig, *, mesh: bool = True) -> mujoco.MjModel:
    """The compiled model of ``rig``."""
    return compile_spec(build_spec(rig, mesh=mesh)[0])


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """``spec.compile()``, with MuJoCo's complaint (for example a degenerate mesh) as a KinrigError."""
    try:
        return spec.compile()
    except ValueError as err:
        raise KinrigError(f"MuJoCo cannot compile the converted model: {_first_line(err)}") from None


def _first_line(err: Exception) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
