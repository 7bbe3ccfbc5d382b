"""A robot's MJCF as the viewer and the renderer show it: its own geoms, meshes and materials, posed by a clip.

:func:`load_robot_scene` reads the file as :func:`kinrig.io.robot.load_robot` does (through ``MjSpec``; the file
on disk is never edited) and stages it at load time:

- the offscreen buffer at least kinrig's models' (:data:`~kinrig.core.mjcf.OFFSCREEN_SIZE`);
- kinrig's gradient sky (:func:`~kinrig.scene.stage.add_backdrop`) unless the model has a skybox;
- a light from above unless the model has one; kinrig's headlight (:data:`HEADLIGHT`, as its own models have)
  unless the file sets its own (MuJoCo's default is dim: dark robots vanish on the floor);
- a floor unless the model has a plane geom: an infinite checker plane at the lowest point of the robot's drawn
  geoms in its posture, its squares :data:`FLOOR_SQUARE` of the robot's size;
- the geoms drawn are MuJoCo's default groups 0–2 (the visual geoms; collision geoms are usually in group 3).
  A body with no geom in those groups but geoms in others (OP3's torso and thighs, whose visual meshes are
  missing upstream) has those drawn instead: they are moved to group :data:`FALLBACK_GROUP` in the compiled
  model. :func:`drawn_geoms` lists what is drawn; the glTF export takes the same geoms.

Robots are z-up (nothing is turned) and face +x (as :mod:`kinrig.io.robot_handles` assumes); the camera looks
at them from the front at azimuth :data:`ROBOT_AZIMUTH`, framing the box of their drawn geoms in the posture.

Clips (:mod:`kinrig.io.clip`) name the robot's hinges by their own names. A pose of a clip is the robot's
posture (:attr:`~kinrig.io.robot.Robot.posture`) with the clip's DOFs written in; root columns
(``root_tx, root_ty, root_tz``) are the free root joint's position (world frame, model units) and
``root_rx, root_ry, root_rz`` its orientation (:mod:`kinrig.io.clip`: Euler degrees, R = R_z R_y R_x), both
ignored for a fixed base; without the rotation columns the orientation stays the posture's.
:func:`demo_clip` is the robot's demo motion (``render --demo``): every hinge a sinusoid inside its range,

    q_j(t) = c_j + A_j sin(2π t / P + 2π j / n),   A_j = min(A, 0.45 (hi_j − lo_j)),
    c_j = clamp(p_j, lo_j + A_j, hi_j − A_j),

p_j the posture's angle, A = :data:`DEMO_AMPLITUDE_DEG`, P = :data:`DEMO_PERIOD`, n the number of hinges; a hinge
without a range swings ±A about p_j.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.mjcf import OFFSCREEN_SIZE
from kinrig.core.rotations import euler_to_quat
from kinrig.io.clip import ROOT_ORDER, Clip, clip_from_poses
from kinrig.io.robot import Robot, compile_robot, describe
from kinrig.scene.display import default_camera
from kinrig.scene.stage import add_backdrop

#: The camera's azimuth (degrees): MuJoCo's free camera at 180 looks along −x, at the front of a robot facing +x.
ROBOT_AZIMUTH = 150.0
#: Geom groups MuJoCo's viewer and renderer draw by default (``MjvOption.geomgroup``).
DRAWN_GROUPS = (0, 1, 2)
#: Where a body's geoms go when it has none in :data:`DRAWN_GROUPS` (module docstring).
FALLBACK_GROUP = 2
FLOOR = "kinrig_floor"
#: Floor checker square, as a fraction of the robot's size.
FLOOR_SQUARE = 0.25
FLOOR_RGB = ((0.62, 0.64, 0.68), (0.5, 0.52, 0.56))
#: (ambient, diffuse, specular) of kinrig's headlight, and MuJoCo's default one.
HEADLIGHT = ((0.35, 0.35, 0.35), (0.6, 0.6, 0.6), (0.1, 0.1, 0.1))
MUJOCO_HEADLIGHT = ((0.1, 0.1, 0.1), (0.4, 0.4, 0.4), (0.5, 0.5, 0.5))
DEMO_AMPLITUDE_DEG = 25.0
DEMO_PERIOD = 3.0
DEMO_SECONDS = 6.0
DEMO_FPS = 15.0


@dataclass(frozen=True)
class RobotScene:
    """A staged robot (module docstring): ``robot.model`` is the staged model; ``low``/``high`` the box of its
    drawn geoms in the posture (world frame)."""

    robot: Robot
    low: FloatArray
    high: FloatArray

    @property
    def model(self) -> mujoco.MjModel:
        return self.robot.model

    @property
    def source(self) -> Path:
        return self.robot.path

    def size(self) -> float:
        """The diagonal of the drawn geoms' box in the posture."""
        return float(np.linalg.norm(self.high - self.low))

    def corners(self) -> FloatArray:
        """(8, 3) the corners of that box."""
        return np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]) * (self.high - self.low) + self.low

    def camera(self, aspect: float = 4.0 / 3.0) -> mujoco.MjvCamera:
        """The default camera: the posture's box framed from the front (:data:`ROBOT_AZIMUTH`)."""
        return default_camera(self.model, self.corners(), aspect, ROBOT_AZIMUTH)

    @property
    def free_address(self) -> int | None:
        """qpos address of the free root joint (its position; the quaternion follows), None for a fixed base."""
        model, body = self.model, self.robot.root_body
        for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                return int(model.jnt_qposadr[j])
        return None

    def root_position(self) -> FloatArray:
        """The root body's world position in the posture."""
        return np.array(self.robot.posed().xpos[self.robot.root_body])

    def new_data(self) -> mujoco.MjData:
        """Data in the posture, kinematics done."""
        return self.robot.posed()

    def poses(self, clip: Clip) -> FloatArray:
        """(T, nq) the qpos of every clip frame (module docstring)."""
        qpos = np.tile(self.robot.posture, (clip.num_frames, 1))
        qpos[:, clip.addresses] = clip.qpos[:, clip.addresses]
        address = self.free_address
        if address is not None:
            if clip.root is not None:
                qpos[:, address : address + 3] = clip.root
            quats = clip.root_quats()
            if quats is not None:
                qpos[:, address + 3 : address + 7] = quats
        return qpos

    def pose_at(self, clip: Clip, t: float) -> FloatArray:
        """(nq,) the qpos at clip time ``t``, interpolated between frames (clamped to the clip)."""
        qpos = np.array(self.robot.posture)
        qpos[clip.addresses] = clip.at(t)[clip.addresses]
        root, euler, address = clip.root_at(t), clip.root_euler_at(t), self.free_address
        if address is not None:
            if root is not None:
                qpos[address : address + 3] = root
            if euler is not None:
                qpos[address + 3 : address + 7] = euler_to_quat(euler, ROOT_ORDER)
        return qpos


def drawn_geoms(model: mujoco.MjModel) -> IntArray:
    """The geoms of bodies (not the world's) that are drawn: in :data:`DRAWN_GROUPS`, not fully transparent."""
    rgba = model.geom_rgba.copy()
    with_material = model.geom_matid >= 0
    default = np.all(np.isclose(rgba, [0.5, 0.5, 0.5, 1.0]), axis=1)
    rgba[with_material & default] = model.mat_rgba[model.geom_matid[with_material & default]]
    shown = np.isin(model.geom_group, DRAWN_GROUPS) & (rgba[:, 3] > 0) & (model.geom_bodyid > 0)
    return np.flatnonzero(shown).astype(np.int64)


def geom_box(model: mujoco.MjModel, data: mujoco.MjData, geoms: IntArray) -> tuple[FloatArray, FloatArray]:
    """(low, high): the world box of ``geoms``' bounding boxes (``geom_aabb``) in the pose of ``data``;
    planes are left out."""
    geoms = np.asarray([g for g in geoms if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE], dtype=np.int64)
    if geoms.size == 0:
        at = data.xpos[1:] if model.nbody > 1 else np.zeros((1, 3))
        return at.min(axis=0), at.max(axis=0)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    aabb = model.geom_aabb[geoms]  # (G, 6): centre and half sizes in the geom's frame
    local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]  # (G, 8, 3)
    rotations = data.geom_xmat[geoms].reshape(-1, 3, 3)
    world = np.einsum("gij,gkj->gki", rotations, local) + data.geom_xpos[geoms][:, None]
    points = world.reshape(-1, 3)
    return points.min(axis=0), points.max(axis=0)


def _stage(spec: mujoco.MjSpec) -> None:
    """What the scene adds to the spec (module docstring); the floor's height and squares are set once compiled."""
    spec.visual.global_.offwidth = max(int(spec.visual.global_.offwidth), OFFSCREEN_SIZE[0])
    spec.visual.global_.offheight = max(int(spec.visual.global_.offheight), OFFSCREEN_SIZE[1])
    add_backdrop(spec)
    light = spec.visual.headlight
    if np.allclose([light.ambient, light.diffuse, light.specular], MUJOCO_HEADLIGHT):
        light.ambient, light.diffuse, light.specular = (list(part) for part in HEADLIGHT)
    if not spec.lights:
        spec.worldbody.add_light(
            name="kinrig_light",
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            pos=[0.0, 0.0, 10.0],
            dir=[0.0, 0.0, -1.0],
            diffuse=[0.5, 0.5, 0.5],
            castshadow=False,
        )
    if not any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.geoms):
        spec.add_texture(
            name=FLOOR,
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=list(FLOOR_RGB[0]),
            rgb2=list(FLOOR_RGB[1]),
            width=64,
            height=64,
        )
        material = spec.add_material(name=FLOOR, texuniform=True, reflectance=0.0)
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = FLOOR
        spec.worldbody.add_geom(
            name=FLOOR,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 1.0],
            material=FLOOR,
            contype=0,
            conaffinity=0,
            group=0,
        )


def _fall_back(model: mujoco.MjModel) -> None:
    """Draw the other geoms of bodies that have none drawn (module docstring), in the compiled model."""
    drawn = set(model.geom_bodyid[drawn_geoms(model)].tolist())
    for body in range(1, model.nbody):
        if body in drawn:
            continue
        own = np.flatnonzero(model.geom_bodyid == body)
        model.geom_group[own] = FALLBACK_GROUP


def load_robot_scene(path: str | Path) -> RobotScene:
    """The robot MJCF at ``path``, staged (module docstring); one-line InputError for a file MuJoCo refuses."""
    path = Path(path)
    model = compile_robot(path, _stage)
    _fall_back(model)
    robot = describe(path, model)
    data = robot.posed()
    low, high = geom_box(model, data, drawn_geoms(model))
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR)
    if floor >= 0:
        model.geom_pos[floor] = [0.5 * (low[0] + high[0]), 0.5 * (low[1] + high[1]), low[2]]
        material = int(model.geom_matid[floor])
        size = float(np.linalg.norm(high - low)) or 1.0
        model.mat_texrepeat[material] = 1.0 / (2.0 * FLOOR_SQUARE * size)  # a checker repeat is 2 squares
    return RobotScene(robot, low, high)


def demo_clip(scene: RobotScene, seconds: float = DEMO_SECONDS, fps: float = DEMO_FPS) -> Clip:
    """The demo motion of the robot's hinges (module docstring), as a clip of their own names."""
    robot = scene.robot
    named = {j.id for j in robot.joints if mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_JOINT, j.id)}
    hinges = [j for j in robot.joints if j.kind == "hinge" and j.id in named]
    times = np.arange(int(round(seconds * fps)) + 1) / fps
    qpos = np.tile(robot.posture, (times.size, 1))
    amplitude = np.radians(DEMO_AMPLITUDE_DEG)
    for k, joint in enumerate(hinges):
        address = int(scene.model.jnt_qposadr[joint.id])
        centre, swing = float(robot.posture[address]), amplitude
        if joint.range is not None:
            low, high = joint.range
            swing = min(amplitude, 0.45 * (high - low))
            centre = min(max(centre, low + swing), high - swing)
        qpos[:, address] = centre + swing * np.sin(2 * np.pi * times / DEMO_PERIOD + 2 * np.pi * k / len(hinges))
    return clip_from_poses(
        scene.model,
        times,
        qpos,
        dofs=[j.name for j in hinges],
        character=scene.source,
        fps=fps,
        metadata=["made by: kinrig's robot demo (every hinge a sinusoid inside its range)"],
    )
