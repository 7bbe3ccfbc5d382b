"""What the viewer and the renderer change in the model to show a pose: the skin and the skeleton.

Skin. The deformed mesh goes into the display skin (:mod:`~kinrig.scene.stage`): :class:`SkinDisplay` writes
world-frame vertices into ``model.skin_vert``; MuJoCo's next ``mjv_updateScene`` shows them with normals it
computes from the faces, and its renderer uploads them with the frame. Nothing waits: no ``update_mesh`` in the
passive viewer, no ``mjr_uploadMesh`` offscreen. The model's mesh geom (the rest mesh) is kept in a geom group
no option shows; :func:`mesh_world_vertices` reads it back for a MODEL.xml.

Mesh frame. MuJoCo's compiler re-centres every mesh on its centre of mass and turns it to its principal axes
and folds that into the pose of the geom that shows it: for a geom of the world body at p with rotation R
(``geom_pos``, ``geom_quat``), a stored vertex is v_mesh = Rᵀ (v − p), so v = R v_mesh + p.

Skeleton. The MJCF draws bones as capsules and joints as spheres (sites), both in geom/site group 1, and the
IK targets in group 2. :class:`SkeletonStyle` recolours a picked joint and its descendants (green) and the
pinned joints (blue, their spheres larger; a pin shows over a pick) and makes the skin translucent while the
skeleton shows (the joints are inside it). A target with an orientation is drawn with a small frame (x red,
y green, z blue: :func:`draw_frames`, into the viewer's ``user_scn``). Picking through the translucent skin is
:mod:`~kinrig.viewer.picking`'s.
"""

from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.arrays import FloatArray, IntArray, RealArray
from kinrig.core.naming import SKIN_MESH, RigIndex
from kinrig.core.rotations import quat_to_matrix
from kinrig.scene.stage import DISPLAY_GROUP, DISPLAY_SKIN, TARGET_GROUP

#: Geom group of the model's mesh geom: no option shows it (the display skin does).
MESH_GROUP = 5
BONE_GROUP = 1
HIGHLIGHT_RGBA = np.array([0.1, 0.85, 0.3, 1.0])
HIGHLIGHT_SCALE = 1.4  # stays inside the (larger) target sphere of a handle
PINNED_RGBA = np.array([0.15, 0.35, 1.0, 1.0])
PINNED_SCALE = 1.7
#: An orientation target's frame: axis length and radius, as fractions of the character's size.
FRAME_LENGTH, FRAME_RADIUS = 0.08, 0.005
AXIS_RGBA = np.array([[0.95, 0.15, 0.1, 1.0], [0.1, 0.85, 0.2, 1.0], [0.15, 0.35, 1.0, 1.0]], dtype=np.float32)
#: Skin opacity while the skeleton is shown (the joints sit inside the mesh).
TRANSLUCENT_ALPHA = 0.45

__all__ = ["TARGET_GROUP", "SkeletonStyle", "SkinDisplay", "draw_frames", "mesh_world_vertices"]


def mesh_world_vertices(model: mujoco.MjModel, mesh_id: int) -> tuple[FloatArray, IntArray]:
    """(vertices (V, 3) in world coordinates, faces (F, 3)) of mesh ``mesh_id`` as its world geom shows it
    (module docstring); the mesh's own frame if no world geom shows it."""
    if not 0 <= mesh_id < model.nmesh:
        raise ValueError(f"mesh_id={mesh_id} is not a mesh of the model (it has {model.nmesh})")
    shown_by = np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_MESH) & (model.geom_dataid == mesh_id))
    if shown_by.size and model.geom_bodyid[shown_by[0]] == 0:
        offset, rotation = model.geom_pos[shown_by[0]], quat_to_matrix(model.geom_quat[shown_by[0]])
    else:
        offset, rotation = model.mesh_pos[mesh_id], quat_to_matrix(model.mesh_quat[mesh_id])
    start, count = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    face, nface = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
    vertices = np.asarray(model.mesh_vert[start : start + count], dtype=np.float64) @ rotation.T + offset
    return vertices, model.mesh_face[face : face + nface].astype(np.int64)


class SkinDisplay:
    """Writes world-frame vertex positions into the display skin's ``model.skin_vert`` (module docstring)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.skin_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SKIN, DISPLAY_SKIN)
        if self.skin_id < 0:
            raise ValueError(f"the model has no skin named {DISPLAY_SKIN!r} (load it with load_character)")
        start, count = int(model.skin_vertadr[self.skin_id]), int(model.skin_vertnum[self.skin_id])
        self.vertices = slice(start, start + count)
        self.num_vertices = count
        face, nface = int(model.skin_faceadr[self.skin_id]), int(model.skin_facenum[self.skin_id])
        self.faces = model.skin_face[face : face + nface].astype(np.int64)

    def write(self, positions: RealArray) -> None:
        """Show (V, 3) world positions (in mesh vertex order) from the next drawn frame on."""
        positions = np.asarray(positions)
        if positions.shape != (self.num_vertices, 3):
            raise ValueError(f"positions {positions.shape} must be ({self.num_vertices}, 3)")
        self.model.skin_vert[self.vertices] = positions

    def world_vertices(self) -> FloatArray:
        """The vertices shown now, world coordinates."""
        return np.asarray(self.model.skin_vert[self.vertices], dtype=np.float64)


class SkeletonStyle:
    """Colours and visibility of the skeleton, the targets and the skin, written into the model."""

    def __init__(self, model: mujoco.MjModel, index: RigIndex, parents: NDArray[np.int64]) -> None:
        self.model = model
        self.index = index
        self.parents = np.asarray(parents)
        self.skin_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SKIN, DISPLAY_SKIN)
        self.skin_rgba = model.skin_rgba[self.skin_id].copy() if self.skin_id >= 0 else None
        mesh_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, SKIN_MESH)
        body_of_joint = {int(b): j for j, b in enumerate(index.body)}
        #: rig joint of each bone geom (the body holding it), and the bone geoms' own colours
        self.bone_geoms = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in body_of_joint]
        self.bone_joint = np.array([body_of_joint[int(model.geom_bodyid[g])] for g in self.bone_geoms], dtype=int)
        self.bone_rgba = model.geom_rgba[self.bone_geoms].copy()
        self.site_rgba = model.site_rgba[index.site].copy()
        self.site_size = model.site_size[index.site].copy()
        self.highlighted: list[int] = []
        self.pinned: list[int] = []
        if mesh_geom >= 0:
            model.geom_group[mesh_geom] = MESH_GROUP

    def descendants(self, joint: int) -> list[int]:
        found, stack = [], [joint]
        while stack:
            current = stack.pop()
            found.append(current)
            stack.extend(int(c) for c in np.flatnonzero(self.parents == current))
        return sorted(found)

    def joint_of_body(self, body: int) -> int | None:
        """The rig joint a picked body stands for: its joint body, or for a target the handle joint."""
        hits = np.flatnonzero(self.index.body == body)
        if hits.size:
            return int(hits[0])
        mocap = int(self.model.body_mocapid[body]) if 0 <= body < self.model.nbody else -1
        targets = np.flatnonzero(self.index.mocap == mocap) if mocap >= 0 else np.zeros(0, dtype=np.int64)
        if targets.size and self.index.handles[int(targets[0])] >= 0:
            return int(self.index.handles[int(targets[0])])
        return None

    def highlight(self, joints: Iterable[int]) -> None:
        """Colour the bones and joint spheres of ``joints`` (others get their own colours back)."""
        self.highlighted = sorted(set(int(j) for j in joints))
        self._recolour()

    def pin(self, joints: Iterable[int]) -> None:
        """Colour ``joints`` as pinned (over the highlight), the others as before."""
        self.pinned = sorted(set(int(j) for j in joints))
        self._recolour()

    def _recolour(self) -> None:
        joints = np.arange(self.index.num_joints)
        bones = [np.isin(self.bone_joint, chosen) for chosen in (self.highlighted, self.pinned)]
        rgba = np.where(bones[0][:, None], HIGHLIGHT_RGBA, self.bone_rgba)
        self.model.geom_rgba[self.bone_geoms] = np.where(bones[1][:, None], PINNED_RGBA, rgba)
        lit, pinned = np.isin(joints, self.highlighted), np.isin(joints, self.pinned)
        rgba = np.where(lit[:, None], HIGHLIGHT_RGBA, self.site_rgba)
        self.model.site_rgba[self.index.site] = np.where(pinned[:, None], PINNED_RGBA, rgba)
        # bigger spheres too: a picked leaf (a handle) has no bone to colour and sits inside its target
        scale = np.where(pinned, PINNED_SCALE, np.where(lit, HIGHLIGHT_SCALE, 1.0))
        self.model.site_size[self.index.site] = scale[:, None] * self.site_size

    def set_skin(self, option: mujoco.MjvOption, visible: bool, translucent: bool) -> None:
        """Show or hide the skin (in ``option``: a hidden skin is neither drawn nor picked); translucent lets
        the skeleton inside show through."""
        option.skingroup[DISPLAY_GROUP] = int(visible)
        if self.skin_id < 0 or self.skin_rgba is None:
            return
        rgba = self.skin_rgba.copy()
        rgba[3] = TRANSLUCENT_ALPHA if translucent else self.skin_rgba[3]
        self.model.skin_rgba[self.skin_id] = rgba

    @staticmethod
    def show_skeleton(option: mujoco.MjvOption, visible: bool) -> None:
        option.geomgroup[BONE_GROUP] = int(visible)
        option.sitegroup[BONE_GROUP] = int(visible)
        option.geomgroup[TARGET_GROUP] = 1


def draw_frames(scene: mujoco.MjvScene, positions: FloatArray, quats: FloatArray, length: float) -> None:
    """Add to ``scene``'s geoms one frame per row of ``positions`` (m, 3) and ``quats`` (m, 4): three capsules of
    ``length`` along the rotated x, y, z axes (red, green, blue), drawn only (a user scene's geoms are not
    picked). The viewer draws them into its ``user_scn``, screenshots into the offscreen scene."""
    radius = FRAME_RADIUS / FRAME_LENGTH * length
    frames = quat_to_matrix(np.asarray(quats, dtype=np.float64).reshape(-1, 4)).transpose(0, 2, 1)
    for position, axes in zip(np.asarray(positions), frames, strict=True):  # rows: the frame's x, y, z axes
        for axis, rgba in zip(axes, AXIS_RGBA, strict=True):
            if scene.ngeom >= scene.maxgeom:
                return
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, position, position + length * axis)
            scene.ngeom += 1


#: The default view: from the front (the course's characters face +z, which the upright turn makes −y),
#: a little from above.
CAMERA_AZIMUTH = 90.0
CAMERA_ELEVATION = -10.0
FRAME_MARGIN = 1.05


def default_camera(
    model: mujoco.MjModel, vertices: FloatArray, aspect: float = 4.0 / 3.0, azimuth: float = CAMERA_AZIMUTH
) -> mujoco.MjvCamera:
    """A free camera at ``azimuth`` (degrees; 90 looks along +y) looking at the centre of ``vertices``' bounding
    box, far enough to fit it:

    d = margin · max(h/2, (w/2)/aspect) / tan(fovy/2) + depth/2,

    h the box's height (z), w and depth its extents across and along the view: w = |eₓ sin a| + |e_y cos a|,
    depth = |eₓ cos a| + |e_y sin a| (a = azimuth).
    """
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = high - low
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = 0.5 * (low + high)
    camera.azimuth, camera.elevation = azimuth, CAMERA_ELEVATION
    sin, cos = np.round([np.sin(np.radians(azimuth)), np.cos(np.radians(azimuth))], 15)  # exact at 90°, 180°
    across = abs(extent[0] * sin) + abs(extent[1] * cos)
    along = abs(extent[0] * cos) + abs(extent[1] * sin)
    half_fovy = np.radians(model.vis.global_.fovy) / 2.0
    fit = max(extent[2] / 2.0, across / 2.0 / aspect) / np.tan(half_fovy)
    camera.distance = FRAME_MARGIN * fit + along / 2.0
    return camera


def copy_camera(source: mujoco.MjvCamera, target: mujoco.MjvCamera) -> None:
    target.type, target.lookat[:] = source.type, source.lookat
    target.azimuth, target.elevation, target.distance = source.azimuth, source.elevation, source.distance
