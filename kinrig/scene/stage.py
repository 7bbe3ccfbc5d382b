"""The model as the viewer and the renderer show it: turned upright, a backdrop, a display skin and spare targets.

Up axis. The course's characters are y-up (OpenGL), MuJoCo's free camera orbits about z. We show a character
turned by Q = +90° about x, (x, y, z) → (x, −z, y), so that it stands on the viewer's floor — unless it is
thinnest along y (the course's hand lies flat, fingers along z): then Q = I already shows it upright, facing
the default camera (which looks along +y). The bodies under the world (the skeleton's root and the targets),
the skin geom and the keyframe's target positions are turned in the model's spec; the rig's joints below the
root keep their local frames, so the pose (qpos) means what it meant.

Display skin (:data:`DISPLAY_SKIN`). The deformed mesh is shown by a MuJoCo ``<skin>`` whose vertices are all
bound with weight 1 to the world body at the identity bind pose (``bindpos = 0``, ``bindquat = 1``). MuJoCo
skins it in every ``mjv_updateScene`` — here the identity: the scene gets exactly the vertices written into
``model.skin_vert`` — and computes its normals from the faces; its renderer streams skin vertices to the GPU
every frame. So writing ``skin_vert`` (under ``viewer.lock()`` in the passive viewer) shows a new mesh in the
next drawn frame with no ``update_mesh`` upload and no wait (see docs/viewer.md). Our LBS/DQS compute the
vertices; MuJoCo only displays them. The model's mesh geom stays (a MODEL.xml's mesh is read back from it) but
is never drawn.

Vertex-handle targets. A model has one mocap target per joint handle; vertex handles, added at run time, get
:data:`VERTEX_SLOTS` spare mocap targets (``vertex_target_<s>``), hidden until used. Every target's inertial
frame is put at its origin (:func:`centre_targets`), about which MuJoCo's rotate gesture turns it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.rotations import quat_multiply

#: Q = +90° about x as a matrix and a unit quaternion (w, x, y, z): y-up characters stand up in MuJoCo's z-up.
UP_MATRIX = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
UP_QUAT = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])
DISPLAY_SKIN = "kinrig_display"
#: The display skin's geom/skin group: shown by every MjvOption's defaults (groups 0–2 are on).
DISPLAY_GROUP = 0
SKIN_RGBA = (0.75, 0.62, 0.5, 1.0)
VERTEX_SLOTS = 8
#: Geom group of the IK targets (the bones and joint spheres are group 1).
TARGET_GROUP = 2
VERTEX_TARGET_RGBA = (1.0, 0.55, 0.05, 0.9)
#: A free slot's target: invisible, so neither drawn nor picked (``mj_ray`` skips geoms with alpha 0).
FREE_SLOT_ALPHA = 0.0


def vertex_target_name(slot: int) -> str:
    return f"vertex_target_{slot}"


def upright_turn(vertices: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(matrix, quaternion) of the turn Q that shows a character upright (module docstring)."""
    extent = vertices.max(axis=0) - vertices.min(axis=0) if len(vertices) else np.ones(3)
    if extent[1] <= extent.min():
        return np.eye(3), np.array([1.0, 0.0, 0.0, 0.0])
    return UP_MATRIX, UP_QUAT


def stand_upright(spec: mujoco.MjSpec, matrix: FloatArray, quat: FloatArray) -> mujoco.MjSpec:
    """Turn everything under the world body by Q = ``matrix`` = ``quat`` (module docstring), in place."""
    for body in spec.worldbody.bodies:
        body.pos = matrix @ np.asarray(body.pos)
        if not body.mocap:  # a target is a sphere: only where it is matters
            body.quat = quat_multiply(quat, body.quat)
    for geom in spec.worldbody.geoms:
        geom.pos, geom.quat = matrix @ np.asarray(geom.pos), quat_multiply(quat, geom.quat)
    for key in spec.keys:
        mpos = np.asarray(list(key.mpos), dtype=np.float64)
        if mpos.size:
            key.mpos = list((mpos.reshape(-1, 3) @ matrix.T).ravel())
    return spec


def add_backdrop(spec: mujoco.MjSpec) -> None:
    """A soft gradient sky instead of black, for the viewer and the frames (unless the model has a skybox)."""
    if not any(t.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX for t in spec.textures):
        spec.add_texture(
            name="kinrig_sky",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=[0.55, 0.62, 0.72],
            rgb2=[0.12, 0.13, 0.16],
            width=64,
            height=64,
        )


def add_display_skin(spec: mujoco.MjSpec, vertices: FloatArray, faces: IntArray) -> None:
    """The display skin (module docstring) of the mesh ``vertices`` (V, 3, world frame) and ``faces``."""
    count = len(vertices)
    skin = spec.add_skin()
    skin.name = DISPLAY_SKIN
    skin.rgba = list(SKIN_RGBA)
    skin.group = DISPLAY_GROUP
    skin.vert = np.asarray(vertices, dtype=np.float64).ravel().tolist()
    skin.face = np.asarray(faces).ravel().tolist()
    skin.bodyname = ["world"]
    skin.bindpos = [0.0, 0.0, 0.0]
    skin.bindquat = [1.0, 0.0, 0.0, 0.0]
    skin.vertid = [list(range(count))]
    skin.vertweight = [[1.0] * count]


def add_vertex_targets(spec: mujoco.MjSpec, radius: float, centre: FloatArray) -> None:
    """:data:`VERTEX_SLOTS` spare mocap targets at ``centre`` (module docstring); the keyframes' target
    positions are extended to match."""
    for slot in range(VERTEX_SLOTS):
        body = spec.worldbody.add_body(name=vertex_target_name(slot), mocap=True, pos=list(centre))
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[radius, 0, 0],
            rgba=[*VERTEX_TARGET_RGBA[:3], FREE_SLOT_ALPHA],
            group=TARGET_GROUP,
            contype=0,
            conaffinity=0,
            mass=0,
        )
    for key in spec.keys:
        mpos = list(key.mpos)
        if mpos:
            key.mpos = mpos + list(np.tile(centre, VERTEX_SLOTS))


def centre_targets(spec: mujoco.MjSpec) -> None:
    """Put each mocap target's inertial frame at its origin. MuJoCo's compiler gives a body of massless geoms
    ``ipos`` = its ``pos`` (so ``xipos`` lies far off the body), and MuJoCo's rotate gesture (Ctrl+left-drag)
    turns a mocap body about ``xipos``: without this a turned target swings across the scene."""
    for body in spec.worldbody.bodies:
        if body.mocap:
            body.explicitinertial = True
            body.ipos = [0.0, 0.0, 0.0]


def show_vertex_targets(model: mujoco.MjModel, used: list[bool]) -> None:
    """Show the targets of the used vertex slots (``used[s]``), hide the free ones."""
    for slot, in_use in enumerate(used):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, vertex_target_name(slot))
        geoms = np.flatnonzero(model.geom_bodyid == body)
        model.geom_rgba[geoms, 3] = VERTEX_TARGET_RGBA[3] if in_use else FREE_SLOT_ALPHA
