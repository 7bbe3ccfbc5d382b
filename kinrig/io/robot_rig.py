"""A robot MJCF made ready for the IK: the user's model as it is, plus kinrig's sites and targets.

:func:`load_robot_rig` reads the file through ``MjSpec`` (:func:`kinrig.io.robot.read_spec`; the file on disk is
never edited), finds its end effectors (:func:`kinrig.io.robot_handles.find_handles`, or the bodies given), and
adds, in memory only (the robot contract of :mod:`kinrig.core.index`):

- the index's joints: every body that carries a joint (hinge, slide, ball, or the root's free joint) and every
  handle body, in body order (a parent before its children); a site ``kinrig_site_<i>`` at each one's origin
  (group 5: hidden by default, no mass, no collision);
- a mocap body ``kinrig_target_<k>`` per handle, where the handle is at the posture (a sphere in group 2 with
  ``contype = conaffinity = 0`` and no mass: drawn and draggable, never in contact);
- the custom text ``kinrig_robot_handles`` (the handles' joint ids) and the keyframe ``rest`` = the robot's
  posture (:mod:`kinrig.io.robot`: ``home``, ``stand``…; a ``rest`` keyframe of the file is replaced by it), the
  pose the IK's posture term pulls towards and the solver starts from.

With ``shapes=False`` (retargeting: kinematics and the artifact report) the file's visual mesh geoms
(``contype`` = ``conaffinity`` = 0) and their meshes are left out of the model (MuJoCo keeps every mesh's
vertices and faces in the model: on ToddlerBot 300,000 vertices, most of the model's memory and of the time to
make its data), each body that loses geoms keeping the mass and inertia it had. Collision meshes stay (coarse
as a rule: OP3's 25 have 3,192 vertices together): the feet stand on them and self-penetration is found with
them (:mod:`kinrig.retarget.artifacts`).

It then compiles the model and indexes it (:meth:`kinrig.core.index.KinematicIndex.from_model`), so
``IKSolver(rig.model)`` solves for the handles with ``data.mocap_pos`` of the targets as default targets.

**The root.** A free root is the index's joint ``index.root`` with its 6 DOFs (position, then a rotation in
the root's frame). The solver moves it like any joint: by the default stiffness rule it carries every handle,
so it is the stiffest joint, and it turns freely when every handle moves (:mod:`kinrig.ik.stiffness`). To hold
it where the caller puts it (retargeting: the root follows the capture's), set its qpos and pin it
(``pinned={index.root}``). A fixed base has ``index.root == -1``.

Bad input is one line (:class:`~kinrig.core.errors.InputError`) naming the file: MuJoCo's message, no movable
joint, no end effector found (with the reasons per role), or a name of the file that starts with ``kinrig_``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from kinrig.core.errors import InputError
from kinrig.core.index import PREFIX, ROBOT_HANDLES_TEXT, KinematicIndex, robot_target_name, site_name
from kinrig.core.naming import JOINTS_TEXT, REST_KEY
from kinrig.io.robot import Robot, bodies_in_id_order, delete_element, describe, mujoco_message, read_spec
from kinrig.io.robot_handles import Found, Missing, find_handles

#: the sites' and targets' radii as fractions of the robot's size (its bodies' bounding-box diagonal)
SITE_RADIUS, TARGET_RADIUS = 0.01, 0.02
SITE_GROUP, TARGET_GROUP = 5, 2


@dataclass(frozen=True)
class RobotRig:
    """A robot ready for the IK: ``model`` (the user's with kinrig's additions) and its ``index``; ``robot``
    describes the user's model as the file has it; ``found``/``missing`` the handles and the roles not found
    (handle k is ``found[k]``, joint ``index.handles[k]``, target ``kinrig_target_<k>``)."""

    robot: Robot
    model: mujoco.MjModel
    index: KinematicIndex
    found: list[Found]
    missing: list[Missing]


def load_robot_rig(path: str | Path, handles: list[str] | None = None, *, shapes: bool = True) -> RobotRig:
    """The robot at ``path`` made ready for the IK (see the module docstring); ``handles``: body names to use
    as handles instead of the ones found (``--handles``); ``shapes=False``: without its mesh geoms."""
    path = Path(path)
    spec, plain = read_spec(path)
    if not shapes:
        _drop_meshes(spec, plain)
    robot = describe(path, plain)
    if mujoco.mj_name2id(plain, mujoco.mjtObj.mjOBJ_TEXT, JOINTS_TEXT) >= 0:
        raise InputError(path, "a model kinrig made from a bundle (kinrig convert): give the bundle's skin.config")
    clash = _kinrig_names(plain)
    if clash:
        raise InputError(path, f"the name {clash!r} starts with {PREFIX!r}, which kinrig keeps for its own additions")
    found, missing = find_handles(robot, handles)
    if not found:
        reasons = "; ".join(f"{m.role}: {m.why}" for m in missing)
        raise InputError(path, f"no end effector found among {plain.nbody - 1} bodies ({reasons})")
    handle_bodies = [int(mujoco.mj_name2id(plain, mujoco.mjtObj.mjOBJ_BODY, hit.body)) for hit in found]
    joints = sorted({int(b) for b in plain.jnt_bodyid} | set(handle_bodies))
    posed = robot.posed()
    size = _size(posed)
    bodies = bodies_in_id_order(spec)
    for i, b in enumerate(joints):
        bodies[b].add_site(name=site_name(i), size=[SITE_RADIUS * size, 0, 0], group=SITE_GROUP)
    for k, b in enumerate(handle_bodies):
        target = spec.worldbody.add_body(name=robot_target_name(k), mocap=True, pos=posed.xpos[b].tolist())
        target.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[TARGET_RADIUS * size, 0, 0],
            contype=0,
            conaffinity=0,
            mass=0,
            group=TARGET_GROUP,
            rgba=[1, 0.15, 0.1, 0.9],
        )
    spec.add_text(name=ROBOT_HANDLES_TEXT, data=" ".join(str(joints.index(b)) for b in handle_bodies))
    targets = [posed.xpos[b].tolist() for b in handle_bodies]
    for key in list(spec.keys):
        if key.name == REST_KEY:
            delete_element(spec, key)
        elif len(key.mpos):  # the file's keyframe gives its own mocap bodies: ours go on after them (MuJoCo 3.3
            key.mpos = [*key.mpos, *(x for point in targets for x in point)]  # refuses a short one)
            if len(key.mquat):
                key.mquat = [*key.mquat, *([1.0, 0.0, 0.0, 0.0] * len(targets))]
    spec.add_key(name=REST_KEY, qpos=robot.posture.tolist())
    try:
        model = spec.compile()
    except (ValueError, mujoco.FatalError) as err:
        raise InputError(path, f"MuJoCo cannot compile it with kinrig's targets: {mujoco_message(err)}") from None
    return RobotRig(robot, model, KinematicIndex.from_model(model), found, missing)


def _drop_meshes(spec: mujoco.MjSpec, plain: mujoco.MjModel) -> None:
    """Delete the visual mesh geoms of ``spec`` and the meshes no geom uses then; a body that loses a geom keeps
    the compiled ``plain`` model's mass and inertia (explicitly), so the model compiles and weighs as before."""
    bodies = bodies_in_id_order(spec)
    for b, body in enumerate(bodies):
        meshes = [g for g in body.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH and not (g.contype or g.conaffinity)]
        if not meshes:
            continue
        for geom in meshes:
            delete_element(spec, geom)
        body.explicitinertial = True
        body.mass = float(plain.body_mass[b])
        body.ipos = plain.body_ipos[b].tolist()
        body.iquat = plain.body_iquat[b].tolist()
        body.inertia = plain.body_inertia[b].tolist()
    used = {g.meshname for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH}
    for mesh in list(spec.meshes):
        if mesh.name not in used:
            delete_element(spec, mesh)


def _kinrig_names(model: mujoco.MjModel) -> str | None:
    """The first name of the model's that starts with ``kinrig_``, if any."""
    start = 0
    names = bytes(model.names)
    while start < len(names):
        end = names.index(b"\0", start)
        name = names[start:end].decode(errors="replace")
        if name.startswith(PREFIX):
            return name
        start = end + 1
    return None


def _size(data: mujoco.MjData) -> float:
    """The bounding-box diagonal of the bodies' origins (1 for a model of one point)."""
    points = data.xpos[1:]
    size = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0
    return size if size > 0 else 1.0
