"""What the viewer and the renderer change in the model to show a pose: the skin mesh and the skeleton.

Mesh. MuJoCo's compiler re-centres every mesh on its centre of mass and turns it to its principal axes
(``mesh_pos``, ``mesh_quat``) and folds that into the pose of the geom that shows it. For a geom of the world
body at p with rotation R (``geom_pos``, ``geom_quat``: the re-centring and any pose the geom was given), a
world-frame vertex v is stored as

    v_mesh = Rᵀ (v − p)   (row vectors: (V − p) · R),     and a normal n as  n_mesh = Rᵀ n.

Normals are stored separately from vertices: triangle f's corner c uses ``mesh_normal[facenormal[f, c]]``
while its position is ``mesh_vert[face[f, c]]``. MuJoCo 4.0.1 builds one normal per vertex for our meshes
(``facenormal == face``), but we follow the index map rather than assume it. MuJoCo does not recompute
normals at run time: without ours the shading would stay that of the rest pose.

This is the only place that writes ``mesh_vert`` / ``mesh_normal``. After a write, the GPU copy must be
refreshed: ``viewer.update_mesh(id)`` in the passive viewer (outside its lock), ``mjr_uploadMesh`` offscreen.

Skeleton. The MJCF draws bones as capsules and joints as spheres (sites), both in geom/site group 1, and the
IK targets in group 2. :class:`SkeletonStyle` recolours a picked joint and its descendants, makes the mesh
translucent while the skeleton shows (the joints are inside it) and keeps the mesh out of mouse picking, so
that a double-click selects the target or bone under the cursor rather than the skin around it.
"""

from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.arrays import FloatArray
from kinrig.naming import SKIN_MESH, RigIndex

#: Geom group the skin is moved to: the viewer's option leaves it hidden (so mouse picks go through the
#: mesh) and the mesh is drawn into the user scene instead (:meth:`SkeletonStyle.add_skin`).
SKIN_GROUP = 5
BONE_GROUP = 1
TARGET_GROUP = 2
HIGHLIGHT_RGBA = np.array([0.1, 0.85, 0.3, 1.0])
HIGHLIGHT_SCALE = 1.4  # stays inside the (larger) target sphere of a handle
#: Mesh opacity while the skeleton is shown (the joints sit inside the mesh).
TRANSLUCENT_ALPHA = 0.45


def _rotation(quat: FloatArray) -> FloatArray:
    matrix = np.empty(9)
    mujoco.mju_quat2Mat(matrix, np.asarray(quat, dtype=np.float64))
    return matrix.reshape(3, 3)


class MeshWriter:
    """Writes world-frame positions and normals of one mesh into ``model.mesh_vert`` / ``mesh_normal``."""

    def __init__(self, model: mujoco.MjModel, mesh_id: int) -> None:
        if not 0 <= mesh_id < model.nmesh:
            raise ValueError(f"mesh_id={mesh_id} is not a mesh of the model (it has {model.nmesh})")
        self.model = model
        self.mesh_id = mesh_id
        shown_by = np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_MESH) & (model.geom_dataid == mesh_id))
        if shown_by.size and model.geom_bodyid[shown_by[0]] == 0:
            self.offset = model.geom_pos[shown_by[0]].copy()
            self.rotation = _rotation(model.geom_quat[shown_by[0]])
        else:  # no world geom shows it: the mesh's own frame
            self.offset = model.mesh_pos[mesh_id].copy()
            self.rotation = _rotation(model.mesh_quat[mesh_id])
        vert, nvert = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
        normal, nnormal = int(model.mesh_normaladr[mesh_id]), int(model.mesh_normalnum[mesh_id])
        face, nface = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
        self.vertices = slice(vert, vert + nvert)
        self.normals = slice(normal, normal + nnormal)
        self.num_vertices = nvert
        faces = model.mesh_face[face : face + nface]
        face_normals = model.mesh_facenormal[face : face + nface]
        # the vertex whose normal each stored normal is (every stored normal is used by some face corner)
        self.normal_source = np.zeros(nnormal, dtype=np.int64)
        self.normal_source[face_normals.ravel()] = faces.ravel()
        self.faces = faces.astype(np.int64)

    @staticmethod
    def of_skin(model: mujoco.MjModel) -> MeshWriter:
        mesh_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MESH, SKIN_MESH)
        if mesh_id < 0:
            raise ValueError(f"the model has no mesh named {SKIN_MESH!r}")
        return MeshWriter(model, mesh_id)

    def world_vertices(self) -> FloatArray:
        """The mesh's current vertices in world coordinates: v = R v_mesh + p."""
        return np.asarray(self.model.mesh_vert[self.vertices], dtype=np.float64) @ self.rotation.T + self.offset

    def prepare(self, positions: FloatArray, normals: FloatArray) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(mesh_vert rows, mesh_normal rows) for (V, 3) world positions and unit normals (one per vertex, in
        mesh vertex order): the arithmetic of :meth:`write`, so a caller can do it outside a lock."""
        positions = np.asarray(positions)
        normals = np.asarray(normals)
        if positions.shape != (self.num_vertices, 3) or normals.shape != (self.num_vertices, 3):
            raise ValueError(
                f"positions {positions.shape} and normals {normals.shape} must both be ({self.num_vertices}, 3)"
            )
        vert = ((positions - self.offset) @ self.rotation).astype(np.float32)
        normal = (normals[self.normal_source] @ self.rotation).astype(np.float32)
        return vert, normal

    def store(self, prepared: tuple[NDArray[np.float32], NDArray[np.float32]]) -> None:
        """Copy the output of :meth:`prepare` into the model."""
        self.model.mesh_vert[self.vertices] = prepared[0]
        self.model.mesh_normal[self.normals] = prepared[1]

    def write(self, positions: FloatArray, normals: FloatArray) -> None:
        """Store (V, 3) world positions and (V, 3) unit normals (one per vertex, in mesh vertex order)."""
        self.store(self.prepare(positions, normals))


class SkeletonStyle:
    """Colours and visibility of the skeleton, the targets and the skin, written into the model."""

    def __init__(self, model: mujoco.MjModel, index: RigIndex, parents: NDArray[np.int64]) -> None:
        self.model = model
        self.index = index
        self.parents = np.asarray(parents)
        self.skin_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, SKIN_MESH)
        self.skin_rgba = model.geom_rgba[self.skin_geom].copy() if self.skin_geom >= 0 else None
        body_of_joint = {int(b): j for j, b in enumerate(index.body)}
        #: rig joint of each bone geom (the body holding it), and the bone geoms' own colours
        self.bone_geoms = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in body_of_joint]
        self.bone_joint = np.array([body_of_joint[int(model.geom_bodyid[g])] for g in self.bone_geoms], dtype=int)
        self.bone_rgba = model.geom_rgba[self.bone_geoms].copy()
        self.site_rgba = model.site_rgba[index.site].copy()
        self.site_size = model.site_size[index.site].copy()
        self.highlighted: list[int] = []
        if self.skin_geom >= 0:
            model.geom_group[self.skin_geom] = SKIN_GROUP
        self.skin_option = mujoco.MjvOption()
        self.skin_option.geomgroup[:] = 0
        self.skin_option.geomgroup[SKIN_GROUP] = 1
        self.skin_option.sitegroup[:] = 0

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
        chosen = np.isin(self.bone_joint, self.highlighted)
        self.model.geom_rgba[self.bone_geoms] = np.where(chosen[:, None], HIGHLIGHT_RGBA, self.bone_rgba)
        sites = np.isin(np.arange(self.index.num_joints), self.highlighted)
        self.model.site_rgba[self.index.site] = np.where(sites[:, None], HIGHLIGHT_RGBA, self.site_rgba)
        # bigger spheres too: a picked leaf (a handle) has no bone to colour and sits inside its target
        self.model.site_size[self.index.site] = np.where(sites[:, None], HIGHLIGHT_SCALE, 1.0) * self.site_size

    def set_skin(self, visible: bool, translucent: bool) -> None:
        """Show or hide the skin; translucent lets the skeleton inside show through."""
        if self.skin_geom < 0 or self.skin_rgba is None:
            return
        rgba = self.skin_rgba.copy()
        rgba[3] = 0.0 if not visible else (TRANSLUCENT_ALPHA if translucent else self.skin_rgba[3])
        self.model.geom_rgba[self.skin_geom] = rgba

    def add_skin(self, data: mujoco.MjData, scene: mujoco.MjvScene) -> None:
        """Append the skin geom to ``scene`` (the viewer's ``user_scn``); picking never sees it there."""
        if self.skin_geom >= 0:
            mujoco.mjv_addGeoms(
                self.model, data, self.skin_option, mujoco.MjvPerturb(), mujoco.mjtCatBit.mjCAT_ALL, scene
            )

    @staticmethod
    def show_skeleton(option: mujoco.MjvOption, visible: bool) -> None:
        option.geomgroup[BONE_GROUP] = int(visible)
        option.sitegroup[BONE_GROUP] = int(visible)
        option.geomgroup[TARGET_GROUP] = 1


#: The default view: from the front (the course's characters face +z, which the upright turn makes −y),
#: a little from above.
CAMERA_AZIMUTH = 90.0
CAMERA_ELEVATION = -10.0
FRAME_MARGIN = 1.05


def default_camera(model: mujoco.MjModel, vertices: FloatArray, aspect: float = 4.0 / 3.0) -> mujoco.MjvCamera:
    """A free camera looking at the centre of ``vertices``' bounding box, far enough to fit it:

    d = margin · max(h/2, (w/2)/aspect) / tan(fovy/2) + depth/2   (w, h, depth: box extents seen from the front).
    """
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = high - low
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = 0.5 * (low + high)
    camera.azimuth, camera.elevation = CAMERA_AZIMUTH, CAMERA_ELEVATION
    half_fovy = np.radians(model.vis.global_.fovy) / 2.0
    fit = max(extent[2] / 2.0, extent[0] / 2.0 / aspect) / np.tan(half_fovy)
    camera.distance = FRAME_MARGIN * fit + extent[1] / 2.0
    return camera


def copy_camera(source: mujoco.MjvCamera, target: mujoco.MjvCamera) -> None:
    target.type, target.lookat[:] = source.type, source.lookat
    target.azimuth, target.elevation, target.distance = source.azimuth, source.elevation, source.distance
