"""Picking through the skin: MuJoCo's double-click on the display skin, made to mean what the user sees.

MuJoCo's ``mjv_select`` intersects the mouse ray with the shown geoms *and* the shown skins and selects the
nearest hit; for a skin that is the body with the largest weight at the hit vertex — for our display skin the
world (``perturb.select = 0``, ``perturb.skinselect`` ≥ 0, ``perturb.localpos`` = the hit vertex, world frame).
So a translucent skin would hide the bones and targets inside it from picking. After such a pick we cast rays
again (``mj_ray``, the geoms the viewer shows: the skin is no geom) from the camera towards that vertex: a
bone or target hit is what the user picked (the selection is moved there, with its body-frame point); with
nothing hit, the user picked the surface itself (a vertex handle goes there, see :mod:`~kinrig.viewer.editing`).
MuJoCo reports the hit *vertex*, not the hit point, and the mouse ray passed within the vertex's 1-ring
(within its longest edge r): so the rays go through the vertex and through points on two rings of radii r/2
and r around it, perpendicular to the view, and the hit nearest the centre wins. With the skin opaque
(skeleton hidden), a skin pick is always the surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray


@dataclass(frozen=True)
class Pick:
    """What a double-click chose: ``body`` (0: nothing, or the skin when ``on_skin``) and ``point`` (world)."""

    body: int
    point: FloatArray
    on_skin: bool


def camera_position(camera: mujoco.MjvCamera) -> FloatArray:
    """Eye position of a free camera: lookat − distance · forward, forward from azimuth and elevation."""
    az, el = math.radians(camera.azimuth), math.radians(camera.elevation)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return np.asarray(camera.lookat, dtype=np.float64) - camera.distance * forward


#: Rays per ring around the picked vertex (module docstring).
RING_RAYS = 8


def behind_skin(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    option: mujoco.MjvOption,
    eye: FloatArray,
    vertex: FloatArray,
    reach: float,
) -> Pick | None:
    """The shown geom hit by a ray from ``eye`` towards the picked skin vertex ``vertex`` (world), or by one
    through a point within ``reach`` of it (module docstring); None if no ray hits one."""
    axis = np.asarray(vertex, dtype=np.float64) - eye
    length = float(np.linalg.norm(axis))
    if length < 1e-12:
        return None
    axis /= length
    side = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, axis)
    angles = 2 * np.pi * np.arange(RING_RAYS) / RING_RAYS
    ring = np.cos(angles)[:, None] * side + np.sin(angles)[:, None] * up
    points = np.vstack([vertex, vertex + 0.5 * reach * ring, vertex + reach * ring])
    geom = np.full(1, -1, dtype=np.int32)
    groups = np.asarray(option.geomgroup, dtype=np.uint8)
    static = int(option.flags[mujoco.mjtVisFlag.mjVIS_STATIC])
    for point in points:  # centre first, then outwards: the first hit is the nearest the centre
        direction = (point - eye) / np.linalg.norm(point - eye)
        distance = mujoco.mj_ray(model, data, eye, direction, groups, static, -1, geom)
        if distance >= 0 and geom[0] >= 0:
            return Pick(int(model.geom_bodyid[geom[0]]), eye + distance * direction, on_skin=False)
    return None


def vertex_reach(vertices: FloatArray, faces: IntArray) -> FloatArray:
    """(V,) the longest edge at each vertex: how far from it a ray that hit one of its triangles passed."""
    reach = np.zeros(len(vertices))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        length = np.linalg.norm(vertices[faces[:, a]] - vertices[faces[:, b]], axis=1)
        np.maximum.at(reach, faces[:, a], length)
        np.maximum.at(reach, faces[:, b], length)
    return reach


def local_point(data: mujoco.MjData, body: int, point: FloatArray) -> FloatArray:
    """``point`` (world) in the frame of ``body``: Rᵀ (p − x), what ``perturb.localpos`` holds."""
    rotation = data.xmat[body].reshape(3, 3)
    return rotation.T @ (np.asarray(point) - data.xpos[body])


def nearest_vertex(vertices: FloatArray, point: FloatArray) -> int:
    return int(np.argmin(np.einsum("ij,ij->i", vertices - point, vertices - point)))
