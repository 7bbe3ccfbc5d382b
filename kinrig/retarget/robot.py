"""Retargeting motion capture onto a robot model (MJCF), with no per-robot file.

The robot is read as it is (:func:`kinrig.io.robot.load_robot`), its end effectors found by name or shape
(:func:`kinrig.io.robot_handles.find_handles`, ``handles=[BODY, …]`` overrides). :func:`robot_skeleton` makes the
:class:`~kinrig.retarget.skeleton.Skeleton` the shared retargeting steps read (:func:`kinrig.retarget.place`):

* the points are the robot's bodies (ids as in the model), at the robot's **posture** (its ``home``/``stand``
  keyframe, else the first, else ``qpos0``: :mod:`kinrig.io.robot`), which is the rest pose the capture's median
  pose lands on and the pose the IK's posture term pulls towards;
* each body's (part, side) is read from its name (:func:`kinrig.core.names.parse_body_name`), and a handle's from its
  role (``left_hand`` → hand, left), so a handle named ``hand_2`` or ``left_lower_arm`` maps onto the capture's
  ``LeftHand``; the up axis and the facing come from these parts as on a rig (:mod:`kinrig.retarget.align`):
  the robot's rest facing is the one the capture's mean facing is turned onto;
* the **leg length** for the scale is the height of the leg's first body (the body below the feet's nearest
  common ancestor on the first foot's chain: the hip) above the mean of the feet, against the capture's root
  height above its feet (a robot's root body is often its torso, above the hips); with no feet found, the
  mapped points' height ratio (:mod:`kinrig.retarget.align`);
* the size L is the bounding-box diagonal of the robot's bodies at the posture.

The hands and feet follow the capture's from their shoulders and hips, scaled by limb length
(``place(limbs=True)``, :func:`kinrig.retarget.align.limb_targets`): a robot's limbs and rest pose seldom have a
person's proportions (OP3 stands in a T-pose, its arm ends at the elbow link).

A role with no body (Gymnasium's humanoid has no head) is left out and reported (:attr:`RobotTargets.missing`),
as is a handle no joint can move while the root is held (:func:`held_still`: ToddlerBot's head, on its neck's yaw
axis); the other handles are retargeted.

**Solving** (:func:`retarget_robot`): the robot made ready for the IK by :func:`kinrig.io.robot_rig.load_robot_rig`
(its handle sites and targets added at load; ``shapes=False`` is enough and faster), each frame solved as on a
rig (:func:`kinrig.retarget.solve.solve_frames`: warm-started, the joint ranges of the file held, the posture term
pulling towards the posture, the per-frame joint change capped) with the **free root pinned** at the posture, in
the capture's facing frame. Then, per frame,
the root is put where the capture's root is: its orientation turned by the capture's facing H(t) about up,
q_root(t) = q(H(t)) ⊗ q_posture, and its position the posture's plus the capture's scaled travel (the vertical
part about the median height, :func:`kinrig.retarget.align.root_path`), lowered so the feet stand where they
do at rest (:func:`foot_drop`); none with ``in_place``. Holding the root keeps the trunk square to the walk (IK
would otherwise reach a stride by swinging the whole body, as on a rig: docs/clips.md); the legs and arms do the
rest.

**Contacts** (``contacts=True``, the default, on a free root): the rigs' first two passes
(:mod:`kinrig.retarget.contacts`): the capture's facing smoothed, and before IK each foot's target held where
the capture's contact began, on the ground, blended in and out, the root's travel lowered where a held foot is
out of the leg's reach (the leg from the joint below the feet's nearest common ancestor). The solve then holds
the root at the posture as before, so the lowered travel bends the knees. The third pass (levelling the feet by
their joints' Euler angles) is a rig's only: a robot's sole is not levelled.

**Report** (:func:`robot_artifacts`): the artifact metrics of :mod:`kinrig.retarget.artifacts` by the rigs' own
:func:`~kinrig.retarget.artifacts.measure`, on the poses with the root's travel (also with ``in_place``): the feet
stand on their collision geoms (:func:`kinrig.retarget.feet.robot_stance`), L is the hip's height above the feet
at the posture, the ground the feet's lowest point at the posture (or ``ground``), the limits the file's ranges,
self-penetration MuJoCo's contacts between the collision geoms (:mod:`kinrig.retarget.collisions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import KinrigError
from kinrig.core.names import parse_body_name
from kinrig.core.rotations import matrix_to_quat, quat_multiply
from kinrig.io.bvh import Motion
from kinrig.io.robot import Robot
from kinrig.io.robot_handles import Found, Missing, find_handles
from kinrig.io.robot_rig import RobotRig
from kinrig.retarget import Placed, Retargeted, dof_names, place
from kinrig.retarget.align import root_path
from kinrig.retarget.artifacts import Artifacts, measure, model_ranges, speed_limits
from kinrig.retarget.contacts import plant
from kinrig.retarget.feet import FeetPaths, Stance, robot_stance, world_frames
from kinrig.retarget.skeleton import Part, Skeleton, limb_top
from kinrig.retarget.solve import MAX_CHANGE_DEG, MAX_ITERS, POSTURE, TOL_SCALE, capture_jumps, solve_frames

#: a handle role's (part, side): ``left_hand`` → ("hand", "L"), ``head`` → ("head", None)
_SIDES = {"left": "L", "right": "R"}


@dataclass(frozen=True)
class RobotTargets:
    """A robot as a retargeting target: its skeleton, the handles found (with why) and the roles missing."""

    robot: Robot
    skeleton: Skeleton
    found: list[Found]
    missing: list[Missing]

    def lines(self) -> list[str]:
        """``'left_hand: left_lower_arm (name: …)'`` per handle, ``'head: none (…); retargeted without it'``."""
        return [f"{f.role}: {f.body} ({f.rule}: {f.why})" for f in self.found] + self.missing_lines()

    def missing_lines(self) -> list[str]:
        """``'head: none (…); retargeted without it'`` for each role not found."""
        return [f"{m.role}: none ({m.why}); retargeted without it" for m in self.missing]


def role_part(role: str) -> Part:
    """(part, side, rank 0) of a handle role: ``left_foot`` → ("foot", "L", 0); a ``--handles`` body's role
    (its own name when the table does not know it) is read as a body name."""
    side, _, kind = role.rpartition("_")
    if side in _SIDES and kind in ("hand", "foot"):
        return kind, _SIDES[side], 0
    if role == "head":
        return "head", None, 0
    part, found_side, _ = parse_body_name(role)
    return part, found_side, 0


def robot_targets(robot: Robot, handles: list[str] | None = None) -> RobotTargets:
    """The retargeting target of ``robot`` (module docstring); ``handles`` body names override the found ones."""
    found, missing = find_handles(robot, handles)
    return RobotTargets(robot, robot_skeleton(robot, found), found, missing)


def robot_skeleton(robot: Robot, found: list[Found], model: mujoco.MjModel | None = None) -> Skeleton:
    """The :class:`Skeleton` of ``robot`` at its posture with the handles ``found`` (module docstring), posed on
    ``model``: one with the robot's bodies first, in their order and the same joints (a
    :class:`~kinrig.io.robot_rig.RobotRig`'s, cheaper to pose without its meshes), default the robot's own."""
    if model is None:
        model, data = robot.model, robot.posed()
    else:
        data = mujoco.MjData(model)
        data.qpos[:] = robot.posture
        mujoco.mj_kinematics(model, data)
    nbody = robot.model.nbody
    names = robot.body_names
    parents = [-1 if b in (0, robot.root_body) else int(p) for b, p in enumerate(robot.parents)]
    parts: list[Part] = [parse_body_name(n) for n in names]
    parts[0] = (None, None, 0)  # the world
    handle_ids = []
    for f in found:
        body = robot.body_id(f.body)
        assert body is not None  # find_handles names bodies of the model
        parts[body] = role_part(f.role)
        handle_ids.append(body)
    inside = _subtree(parents, robot.root_body, nbody)
    rest = np.array(data.xpos[:nbody], dtype=np.float64)
    points = rest[inside]
    size = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) or 1.0
    feet = [b for b in (robot.body_id(f.body) for f in found if f.role.endswith("_foot")) if b is not None]
    leg = limb_top(parents, feet[0], feet[1]) if len(feet) == 2 else None
    return Skeleton(
        names=names,
        parts=parts,
        parents=parents,
        rest=rest,
        root=robot.root_body,
        handles=handle_ids,
        size=size,
        kind="robot",
        leg_top=leg,
    )


def _subtree(parents: list[int], top: int, count: int) -> list[int]:
    inside = {top}
    for b in range(top + 1, count):  # MuJoCo numbers a body after its parent
        if parents[b] in inside:
            inside.add(b)
    return sorted(inside)


def clip_dofs(robot: Robot) -> list[str]:
    """The columns of a robot's clip: its hinges and slides by their own names (model order)."""
    return [j.name for j in robot.joints if j.kind in ("hinge", "slide")]


def retarget_robot(
    rig: RobotRig,
    motion: Motion,
    *,
    mapping: dict[int, int | None] | None = None,
    handles: list[int] | None = None,
    limb_weight: float = 0.0,
    scale: float | None = None,
    fps: float | None = None,
    frames: slice = slice(None),
    in_place: bool = False,
    posture: float = POSTURE,
    tol_scale: float = TOL_SCALE,
    max_iters: int = MAX_ITERS,
    max_change_deg: float | None = MAX_CHANGE_DEG,
    contacts: bool = True,
    ground: float | None = None,
    max_speed: float | dict[str, float] | None = None,
) -> Retargeted:
    """Retarget ``motion`` onto the robot ``rig`` (module docstring). ``mapping`` and ``handles`` name the
    skeleton's points, the model's body ids (:func:`~kinrig.retarget.mapping.parse_map` on
    :attr:`RobotTargets.skeleton` reads body names); the result's clip names the robot's own joints and says
    which roles had no body. Its artifact report (:func:`robot_artifacts`) measures the feet against the ground
    at height ``ground`` along up (default: the feet's lowest point at the posture) and the joint speeds
    against ``max_speed`` (deg/s, one for every hinge or by hinge name)."""
    targets = RobotTargets(rig.robot, robot_skeleton(rig.robot, rig.found, rig.model), rig.found, rig.missing)
    skeleton = targets.skeleton
    index, model = rig.index, rig.model
    pinned = [index.root] if index.root >= 0 else []
    wanted = list(skeleton.handles if handles is None else handles)
    still = held_still(rig, wanted, pinned, skeleton.size)
    placed = place(
        skeleton,
        motion,
        mapping,
        [b for b in wanted if b not in still],
        limb_weight,
        scale,
        fps,
        frames,
        limbs=True,
        smooth=contacts,
    )
    joints = []
    for body in placed.handles.joints:
        name = skeleton.names[body]
        if name not in index.names:
            raise KinrigError(f"--map: body {name!r} carries no joint and is no handle: map a body that moves")
        joints.append(index.names.index(name))
    stance = _stance(rig, placed, motion, joints, ground)
    drop = foot_drop(placed) * placed.alignment.up
    centre = skeleton.rest[skeleton.root]
    travel = centre + root_path(placed.positions, placed.alignment) - drop
    goals = placed.targets
    if contacts and rig.robot.root_joint is not None:
        rest = stance.rest.positions
        goals, travel, _ = plant(index.root, stance, goals, travel, placed.turns, rest, placed.fps)
    qpos, errors, converged, capped = solve_frames(
        model,
        joints,
        placed.handles.weights,
        goals,
        posture=posture,
        tol=tol_scale * skeleton.size,
        max_iters=max_iters,
        max_change_deg=max_change_deg,
        jumps=capture_jumps(placed.source_turns),
        pinned=pinned,
        settle_jumps=True,  # the capture's calibration pose, then the walk: settle at once (OP3 starts in a T-pose)
    )
    travelled = qpos
    if rig.robot.root_joint is not None:
        _place_root(model, qpos, placed.turns, None if in_place else travel - centre)
        if in_place:  # measured as it travelled
            address = free_root_address(model)
            travelled = qpos.copy()
            travelled[:, address : address + 3] += travel - centre
    dofs = clip_dofs(rig.robot)
    result = placed.result(
        motion, frames, model, qpos, errors, converged, capped, in_place, dofs, targets=goals, travel=travel
    )
    if rig.robot.root_joint is not None:  # the heading is in the free root's quaternion: the clip carries it
        address = free_root_address(model)
        result.root_quats = qpos[:, address + 3 : address + 7].copy()
    result.artifacts = robot_artifacts(rig, placed, stance, joints, travelled, max_speed)
    for limb in placed.limbs:  # the hands and feet placed from their limbs' roots
        result.mapping[limb.handle] += (
            f" (from {skeleton.names[limb.shoulder]} <- {motion.names[limb.source_shoulder]}, "
            f"limb scale {limb.scale:.6g})"
        )
    roles = {rig.robot.body_id(f.body): f.role for f in rig.found}
    result.mapping += [
        f"{roles.get(b, skeleton.names[b])}: {skeleton.names[b]} cannot move with the root held (its joints only "
        "turn it about its own origin); not followed"
        for b in still
    ]
    result.mapping += targets.missing_lines()
    return result


def _stance(rig: RobotRig, placed: Placed, motion: Motion, joints: list[int], ground: float | None) -> Stance:
    """The robot's feet, the capture's contacts and the ground (:func:`kinrig.retarget.feet.robot_stance`)."""
    skeleton, alignment = placed.skeleton, placed.alignment
    labels = [skeleton.label(j) for j in placed.handles.joints]
    capture = alignment.scale * placed.positions @ alignment.rotation.T
    top = skeleton.root if skeleton.leg_top is None else skeleton.leg_top
    sources = placed.handles.sources
    return robot_stance(
        rig.model, rig.index, top, motion, joints, sources, labels, capture, alignment.up, placed.fps, ground
    )


def robot_artifacts(
    rig: RobotRig,
    placed: Placed,
    stance: Stance,
    joints: list[int],
    qpos: FloatArray,
    max_speed: float | dict[str, float] | None = None,
) -> Artifacts:
    """The artifact report (:mod:`kinrig.retarget.artifacts`, as on a rig) of the robot's poses ``qpos`` (T, nq)
    on ``rig.model``, root travel included, the handles ``joints`` (index joints) of ``placed``: the feet of
    ``stance`` on their collision geoms (:func:`kinrig.retarget.feet.robot_stance`), the file's joint ranges
    (:func:`~kinrig.retarget.artifacts.model_ranges`), self-penetration between the model's collision geoms,
    speed limits ``max_speed`` as for a rig."""
    model, index, skeleton = rig.model, rig.index, placed.skeleton
    labels = [skeleton.label(j) for j in placed.handles.joints]
    rotations, positions = world_frames(model, index, qpos)
    paths = FeetPaths(
        np.stack([positions[:, foot.joint] for foot in stance.feet]) if stance.feet else np.zeros((0, len(qpos), 3)),
        np.stack([foot.lowest(stance.up, rotations, positions, stance.rest) for foot in stance.feet])
        if stance.feet
        else np.zeros((0, len(qpos))),
        positions[:, joints],
    )
    return measure(
        model,
        qpos,
        paths,
        stance,
        labels,
        placed.fps,
        dof_names(model),
        model_ranges(model),
        speed_limits(model, max_speed),
    )


def held_still(rig: RobotRig, bodies: list[int], pinned: list[int], size: float) -> list[int]:
    """Of ``bodies``, those whose origin no joint can move while the joints ``pinned`` (the root) are held: the
    position Jacobian of the body's origin (``mj_jacBody``, at the posture) without the pinned joints' DOFs is
    zero (below 1e-9 of the size per radian), e.g. ToddlerBot's head, turned by its neck's yaw about its own
    origin. Such a handle is left out: it could only add an error no pose can lower. ``size``: the robot's."""
    model = rig.model
    data = mujoco.MjData(model)
    data.qpos[:] = rig.robot.posture
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    held = rig.index.dofs(pinned)
    jacobian = np.zeros((3, model.nv))
    out = []
    for body in bodies:
        mujoco.mj_jacBody(model, data, jacobian, None, body)
        jacobian[:, held] = 0.0
        if np.abs(jacobian).max() <= 1e-9 * size:
            out.append(body)
    return out


def foot_drop(placed: Placed) -> float:
    """How far the root is lowered (model units along up) so that the lower foot's target, at its median over
    the clip, is as high as the lower foot at rest: d = median_t min_f (target_f(t) · up) − min_f (c_f · up), over
    the foot handles (0 without one). The feet's targets come from the hips (the limbs from their roots), a
    stance leg a little shorter than a rest pose's straight one, so without this the robot would float."""
    skeleton = placed.skeleton
    feet = [h for h, j in enumerate(placed.handles.joints) if skeleton.parts[j][0] == "foot"]
    if not feet:
        return 0.0
    up = placed.alignment.up
    joints = [placed.handles.joints[h] for h in feet]
    lowest = (placed.targets[:, feet] @ up).min(axis=1)
    return float(np.median(lowest) - (skeleton.rest[joints] @ up).min())


def free_root_address(model: mujoco.MjModel) -> int:
    """qpos address of the root's free joint (position, then the quaternion)."""
    for j in range(model.njnt):
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE) and model.body_parentid[model.jnt_bodyid[j]] == 0:
            return int(model.jnt_qposadr[j])
    raise KinrigError("the model has no free root joint")


def _place_root(model: mujoco.MjModel, qpos: FloatArray, turns: FloatArray, travel: FloatArray | None) -> None:
    """Turn each pose's free root by H(t) and move it by the capture's travel (module docstring), in place."""
    address = free_root_address(model)
    position = slice(address, address + 3)
    rotation = slice(address + 3, address + 7)
    qpos[:, rotation] = quat_multiply(matrix_to_quat(turns), qpos[:, rotation])
    if travel is not None:
        qpos[:, position] += travel
