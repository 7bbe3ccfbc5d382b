"""The feet of a retargeted clip: which handles are feet, their joints' world paths, and their lowest points.

A **foot handle** is a handle whose capture joint is a foot, toe or toe tip (by name, :mod:`kinrig.core.names`).
Its **foot joints** on the rig are the handle's joint and every joint below it (toe, toe tip); on the capture,
the BVH joint and the joints below it (End Sites included).

**Lowest point** of a rig's foot in a pose: the lowest (along up) of the skin's vertices that belong to the
foot (their largest weight is on a foot joint), each skinned by linear blend skinning,

    v'(t) = Σ_j w_j (A_j(t) v + b_j(t)),    A_j = R_j(t) R_j,restᵀ,   b_j = p_j(t) − A_j p_j,rest,

over all its weights (shin included); a rig without skin weights, or a foot without such vertices, falls back
to the lowest of its foot joints. The **ground** is the lowest point of the feet in the rest pose, unless given.

A robot's foot (an MJCF without a skin) stands on its geoms instead: :func:`foot_geoms` (the collision geoms of
the foot's bodies and those below, else all of theirs), :func:`geom_frames` and :func:`geoms_lowest` (each shape's
lowest point in closed form, a mesh's by its vertices), carried by each geom's nearest index joint at a fixed
offset (:class:`GeomShape`; the bodies between have no joint); :meth:`Stance.of_robot` makes a robot's feet so.
The CS520 rigs' geoms are bones for display.

Poses come as the IK model's qpos (T, nq) (each joint's Euler angles in radians at :attr:`RigIndex.qpos`),
the root's translation (T, 3) replacing the model's; their world frames by MuJoCo (:func:`world_frames`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.index import KinematicIndex
from kinrig.core.names import parse_name
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_frames, rest_qpos
from kinrig.core.rig import Rig
from kinrig.io.bvh import Motion
from kinrig.retarget import metrics
from kinrig.retarget.solve import FOLLOW_FRAMES
from kinrig.skinning.lbs import BLOCK_WORK

#: BVH parts that make a handle a foot
FOOT_PARTS = ("foot", "toe", "toe_tip")


def world_frames(
    model: mujoco.MjModel,
    index: KinematicIndex,
    qpos: FloatArray,
    root: FloatArray | None = None,
    joints: list[int] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(R (T, n, 3, 3), p (T, n, 3)): every rig joint's world rotation and position in the poses ``qpos``
    (T, nq) of ``model`` (MuJoCo's forward kinematics, ``mj_kinematics``, frame by frame: for a few dozen
    bodies faster than the same products over all frames in numpy); ``root`` (T, 3) the root's translation
    (default the model's: the translation moves every joint alike). With ``joints``, only those joints' frames,
    in that order (n = len(joints))."""
    data = mujoco.MjData(model)
    frames = len(qpos)
    bodies = index.body if joints is None else index.body[joints]
    rotations = np.empty((frames, len(bodies), 9))
    positions = np.empty((frames, len(bodies), 3))
    for k in range(frames):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        rotations[k] = data.xmat[bodies]
        positions[k] = data.xpos[bodies]
    if root is not None:  # the root body is a child of the world, at body_pos
        base = index.body[int(np.flatnonzero(index.parents < 0)[0])]
        positions += (np.asarray(root) - model.body_pos[base])[:, None]
    return rotations.reshape(frames, -1, 3, 3), positions


@dataclass
class FeetPaths:
    """What the artifact report reads of the poses' world frames: each foot joint's path ``feet`` (f, T, 3),
    each foot's lowest point ``lowest`` (f, T) (:meth:`Foot.lowest`), the handles' paths ``handles`` (T, k, 3)."""

    feet: FloatArray
    lowest: FloatArray
    handles: FloatArray


@dataclass
class Foot:
    """One foot handle: ``handle`` its index among the handles, ``joint`` the rig joint, ``joints`` the rig's
    foot joints, ``source`` the BVH joint and ``sources`` the capture's foot joints; ``vertices`` (V, 3) the
    rest positions of its skin vertices, ``weights`` (V, m) their weights on the joints ``influences`` (m,)."""

    label: str
    handle: int
    joint: int
    joints: list[int]
    source: int
    sources: list[int]
    vertices: FloatArray
    weights: FloatArray
    influences: list[int]
    chain: list[int]  # the leg from the joint below the root down to ``joint``
    rest_lowest: float = 0.0  # the lowest point's height at rest (set by :func:`find_feet`)
    shape: GeomShape | None = None  # a robot's foot: its geoms (then no skin vertices)
    _features: FloatArray | None = None  # (4m, V) [w_vm · v_v, w_vm], made once

    def lowest(
        self,
        up: FloatArray,
        rotations: FloatArray,
        positions: FloatArray,
        rest: RestFrames,
        columns: dict[int, int] | None = None,
    ) -> FloatArray:
        """(T,) the height along ``up`` of the foot's lowest point (module docstring) in the frames
        (``rotations`` (T, n, 3, 3), ``positions`` (T, n, 3) from :func:`world_frames`; with ``columns``
        {joint: column}, only some joints' frames, in those columns)."""
        at = (lambda joints: joints) if columns is None else (lambda joints: [columns[j] for j in joints])
        if self.shape is not None:
            shape = self.shape
            carriers = at(shape.carriers)
            frames_r = rotations[:, carriers] @ shape.rotations  # (T, g, 3, 3)
            frames_p = positions[:, carriers] + np.einsum("tgij,gj->tgi", rotations[:, carriers], shape.offsets)
            return geoms_lowest(shape.model, shape.geoms, frames_r, frames_p, up)
        if not len(self.vertices):
            return np.asarray((positions[:, at(self.joints)] @ up).min(axis=1))
        m = self.influences
        # up · (A v + b) = (up·R Rrᵀ) v + up·p − (up·R Rrᵀ) p_r: per joint and frame a row (3) and a shift (1),
        # then one product with the vertices' features [w_vm v_v, w_vm] (V, 4m), made once
        rows = np.einsum("tmj,mij->tmi", up @ rotations[:, at(m)], rest.rotations[m])  # (T, m, 3)
        shifts = positions[:, at(m)] @ up - np.einsum("tmi,mi->tm", rows, rest.positions[m])  # (T, m)
        if self._features is None:
            folded = (self.weights[:, :, None] * self.vertices[:, None, :]).reshape(len(self.vertices), -1)
            self._features = np.ascontiguousarray(np.hstack([folded, self.weights]).T)  # (4m, V)
        frames = np.hstack([rows.reshape(len(rows), -1), shifts])  # (T, 4m)
        lowest = np.empty(len(frames))
        step = max(BLOCK_WORK // self._features.size, 1)  # row blocks OpenBLAS runs on the calling thread
        for start in range(0, len(frames), step):
            lowest[start : start + step] = (frames[start : start + step] @ self._features).min(axis=1)
        return lowest


@dataclass
class GeomShape:
    """A robot foot's geoms ``geoms`` of ``model`` (:func:`foot_geoms`), each carried by index joint
    ``carriers[g]`` (its body's nearest ancestor-or-self in the index) at the fixed offset R_g = R_c ``rotations[g]``,
    p_g = p_c + R_c ``offsets[g]``."""

    model: mujoco.MjModel
    geoms: list[int]
    carriers: list[int]
    rotations: FloatArray  # (g, 3, 3)
    offsets: FloatArray  # (g, 3)

    @staticmethod
    def of(model: mujoco.MjModel, index: KinematicIndex, data: mujoco.MjData, bodies: list[int]) -> GeomShape:
        """The foot geoms of ``bodies`` and those below, their offsets read in ``data``'s pose (kinematics run)."""
        geoms = foot_geoms(model, bodies)
        joint_of = {int(b): i for i, b in enumerate(index.body.tolist())}
        carriers = []
        for geom in geoms:
            body = int(model.geom_bodyid[geom])
            while body not in joint_of and body > 0:
                body = int(model.body_parentid[body])
            carriers.append(joint_of[body])
        frames = data.xmat[index.body[carriers]].reshape(-1, 3, 3)
        origins = data.xpos[index.body[carriers]]
        rotations = frames.transpose(0, 2, 1) @ data.geom_xmat[geoms].reshape(-1, 3, 3)
        offsets = np.einsum("gji,gj->gi", frames, data.geom_xpos[geoms] - origins)
        return GeomShape(model, geoms, carriers, rotations, offsets)


@dataclass
class RestFrames:
    """The rig's rest world rotations (n, 3, 3) and positions (n, 3)."""

    rotations: FloatArray
    positions: FloatArray

    @staticmethod
    def of(model: mujoco.MjModel, index: KinematicIndex) -> RestFrames:
        return RestFrames(*rest_frames(model, index))


def find_feet(
    rig: Rig,
    motion: Motion,
    joints: list[int],
    sources: list[int],
    labels: list[str],
    up: FloatArray,
    rest: RestFrames,
) -> list[Foot]:
    """The foot handles among the handles (rig ``joints[h]`` following BVH ``sources[h]``), with their skin;
    ``rest`` the rig's rest frames."""
    weights: FloatArray | None = None
    dominant: np.ndarray | None = None
    if rig.weights is not None:  # the dense (V, n) weights (summed over repeated entries, as SkinWeights.dense)
        skin = rig.weights
        flat = np.bincount(skin.vertex * skin.num_joints + skin.joint, skin.weight, skin.num_vertices * skin.num_joints)
        weights = np.asarray(flat, dtype=np.float64).reshape(skin.num_vertices, skin.num_joints)
        dominant = np.argmax(weights, axis=1)
    feet = []
    for h, (joint, source) in enumerate(zip(joints, sources, strict=True)):
        if parse_name(motion.names[source])[0] not in FOOT_PARTS:
            continue
        below = rig.descendants(joint)
        vertices = np.zeros((0, 3))
        foot_weights = np.zeros((0, 0))
        influences: list[int] = []
        if weights is not None and dominant is not None:
            chosen = np.isin(dominant, below)
            if chosen.any():
                vertices = rig.vertices[chosen]
                used = weights[chosen]
                influences = np.flatnonzero(np.abs(used).sum(axis=0) > 0).tolist()
                foot_weights = used[:, influences]
        chain = [joint]
        while rig.parents[chain[0]] >= 0 and rig.parents[rig.parents[chain[0]]] >= 0:
            chain.insert(0, int(rig.parents[chain[0]]))
        foot = Foot(
            labels[h],
            h,
            joint,
            below,
            source,
            bvh_descendants(motion, source),
            vertices,
            foot_weights,
            influences,
            chain,
        )
        foot.rest_lowest = float(foot.lowest(up, rest.rotations[None], rest.positions[None], rest)[0])
        feet.append(foot)
    return feet


def bvh_descendants(motion: Motion, joint: int) -> list[int]:
    """BVH joint ``joint`` and every joint below it (parents come before children in a BVH)."""
    found = [joint]
    for j in range(joint + 1, motion.num_joints):
        if int(motion.parents[j]) in found:
            found.append(j)
    return found


def rest_ground(feet: list[Foot], rest: FloatArray, up: FloatArray) -> float:
    """The ground: the lowest point of the feet in the rest pose (the rest joints' lowest without feet;
    ``rest`` the rest joint positions)."""
    if not feet:
        return float((rest @ up).min())
    return min(foot.rest_lowest for foot in feet)


def capture_contacts(
    capture: FloatArray,
    feet: list[Foot],
    up: FloatArray,
    leg: float,
    fps: float,
    columns: dict[int, int] | None = None,
) -> tuple[np.ndarray, float, FloatArray]:
    """(planted (f, T), g_c, v (f, T)): the capture's contacts of each foot
    (:func:`kinrig.retarget.metrics.contact_frames`), its ground and its foot joints' horizontal speeds, from its
    joints ``capture`` (T, J, 3) scaled and turned into the character's frame (with ``columns`` {BVH joint:
    column}, only some joints, in those columns)."""
    at = (lambda joint: joint) if columns is None else columns.__getitem__
    heights = (
        np.stack([(capture[:, [at(j) for j in foot.sources]] @ up).min(axis=1) for foot in feet])
        if feet
        else np.zeros((0, len(capture)))
    )
    ground = float(heights.min()) if feet else 0.0
    planted = np.zeros(heights.shape, dtype=bool)
    speeds = np.zeros(heights.shape)
    for f, foot in enumerate(feet):
        speeds[f] = metrics.horizontal_speed(capture[:, at(foot.source)], up, fps)
        planted[f] = metrics.contact_frames(heights[f] - ground, speeds[f], leg, fps)
    return planted, ground, speeds


@dataclass
class Stance:
    """The feet of one retarget: the rig's ``feet``, what the report needs of the capture (scaled and turned into
    the character's frame): its foot joints' horizontal speeds ``capture_speed`` (f, T), its contacts ``planted``
    (f, T) and ground ``capture_ground`` and the jitter of the joints the handles follow ``capture_jitter`` (k,)
    (:func:`kinrig.retarget.metrics.jitter`); the character's ``ground`` (and ``rest_ground``, the feet's lowest
    point at rest), leg length ``leg`` (:func:`kinrig.retarget.metrics.leg_length`) and ``up``."""

    feet: list[Foot]
    capture_speed: FloatArray
    planted: np.ndarray
    capture_ground: float
    ground: float
    leg: float
    up: FloatArray
    rest: RestFrames
    rest_ground: float = 0.0  # the feet's lowest point at rest
    capture_jitter: FloatArray = field(default_factory=lambda: np.zeros(0))

    @staticmethod
    def of(
        rig: Rig,
        model: mujoco.MjModel,
        index: RigIndex,
        motion: Motion,
        joints: list[int],
        sources: list[int],
        labels: list[str],
        positions: FloatArray,
        scale: float,
        rotation: FloatArray,
        up: FloatArray,
        fps: float,
        ground: float | None = None,
    ) -> Stance:
        """The stance of handles ``joints`` following BVH ``sources`` (``model``: the rig's, ``index`` its
        :class:`~kinrig.core.naming.RigIndex`); the capture's joints ``positions`` (T, J, 3) in the BVH's frame
        and units, S·A·b in the character's (``scale`` S, ``rotation`` A), made only for the joints read (the
        handles' sources and the capture's feet), :data:`~kinrig.retarget.solve.FOLLOW_FRAMES` frames at a
        time, and not kept."""
        rest = RestFrames.of(model, index)
        feet = find_feet(rig, motion, joints, sources, labels, up, rest)
        kept = sorted({*sources, *(j for foot in feet for j in foot.sources)})
        columns = {j: c for c, j in enumerate(kept)}
        capture = np.empty((len(positions), len(kept), 3))
        for start in range(0, len(positions), FOLLOW_FRAMES):  # (each frame's product as over the whole clip)
            capture[start : start + FOLLOW_FRAMES] = (scale * positions[start : start + FOLLOW_FRAMES] @ rotation.T)[
                :, kept
            ]
        feet_rest = rest.positions[[foot.joint for foot in feet]] if feet else rest.positions
        leg = metrics.leg_length(rest.positions[rig.root], feet_rest, up)
        if not leg > 0:
            leg = rig.size(rest.positions)  # a rig whose "feet" are not below its root: its size instead
        planted, capture_ground, speeds = capture_contacts(capture, feet, up, leg, fps, columns)
        jitter = metrics.jitter(capture[:, [columns[j] for j in sources]], leg)
        at_rest = rest_ground(feet, rest.positions, up)
        floor = at_rest if ground is None else float(ground)
        return Stance(feet, speeds, planted, capture_ground, floor, leg, up, rest, at_rest, jitter)


def robot_stance(
    model: mujoco.MjModel,
    index: KinematicIndex,
    leg_top: int,
    motion: Motion,
    joints: list[int],
    sources: list[int],
    labels: list[str],
    capture: FloatArray,
    up: FloatArray,
    fps: float,
    ground: float | None = None,
) -> Stance:
    """The :class:`Stance` of a robot (``model`` with its collision geoms, ``index`` its
    :class:`~kinrig.core.index.KinematicIndex`, at its ``rest`` keyframe, the posture): the handles ``joints``
    (index joints) following BVH ``sources`` whose capture joint is a foot, standing on their geoms
    (:class:`GeomShape`), their legs (:attr:`Foot.chain`) from the joint below the feet's nearest common ancestor;
    the leg length L the height of body ``leg_top`` (the hip, as the retarget's scale takes it) above the feet at
    rest; the rest as :meth:`Stance.of`."""
    rest = RestFrames.of(model, index)
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos(model)
    mujoco.mj_kinematics(model, data)
    feet = []
    foot_joints = [j for j, s in zip(joints, sources, strict=True) if parse_name(motion.names[s])[0] in FOOT_PARTS]
    lines = [{a for a in range(index.num_joints) if _below(index.parents, j, a) and a != j} for j in foot_joints]
    common = set.intersection(*lines) if len(lines) > 1 else {int(np.flatnonzero(index.parents < 0)[0])}
    for h, (joint, source) in enumerate(zip(joints, sources, strict=True)):
        if parse_name(motion.names[source])[0] not in FOOT_PARTS:
            continue
        below = [j for j in range(index.num_joints) if _below(index.parents, j, joint)]
        chain = [joint]  # up to the hip: the joint below the feet's nearest common ancestor (else below the root)
        while index.parents[chain[0]] >= 0 and int(index.parents[chain[0]]) not in common:
            chain.insert(0, int(index.parents[chain[0]]))
        shape = GeomShape.of(model, index, data, [int(index.body[joint])])
        foot = Foot(
            labels[h],
            h,
            joint,
            below,
            source,
            bvh_descendants(motion, source),
            np.zeros((0, 3)),
            np.zeros((0, 0)),
            [],
            chain,
            shape=shape if shape.geoms else None,
        )
        foot.rest_lowest = float(foot.lowest(up, rest.rotations[None], rest.positions[None], rest)[0])
        feet.append(foot)
    feet_rest = rest.positions[[foot.joint for foot in feet]] if feet else rest.positions
    leg = metrics.leg_length(data.xpos[leg_top], feet_rest, up)
    if not leg > 0:
        leg = float(np.linalg.norm(rest.positions.max(axis=0) - rest.positions.min(axis=0))) or 1.0
    planted, capture_ground, speeds = capture_contacts(capture, feet, up, leg, fps)
    jitter = metrics.jitter(capture[:, sources], leg)
    at_rest = rest_ground(feet, rest.positions, up)
    floor = at_rest if ground is None else float(ground)
    return Stance(feet, speeds, planted, capture_ground, floor, leg, up, rest, at_rest, jitter)


def _below(parents: np.ndarray, joint: int, top: int) -> bool:
    """Whether ``joint`` is ``top`` or below it (``parents`` the index joints' parents)."""
    while joint >= 0:
        if joint == top:
            return True
        joint = int(parents[joint])
    return False


def foot_geoms(model: mujoco.MjModel, bodies: list[int]) -> list[int]:
    """The geoms of ``bodies`` and the bodies below them that a foot stands on: the collision geoms
    (``contype`` or ``conaffinity`` set), else every geom of theirs (planes and height fields left out)."""
    below = set(bodies)
    for body in range(model.nbody):  # parents come before children in a compiled model
        if int(model.body_parentid[body]) in below and body:
            below.add(body)
    mine = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in below]
    solid = [g for g in mine if model.geom_type[g] not in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)]
    colliding = [g for g in solid if model.geom_contype[g] or model.geom_conaffinity[g]]
    return colliding or solid


def geom_frames(model: mujoco.MjModel, qpos: FloatArray, geoms: list[int]) -> tuple[FloatArray, FloatArray]:
    """(R (T, g, 3, 3), p (T, g, 3)): the world frames of ``geoms`` in the poses ``qpos`` (T, nq)
    (``mj_kinematics`` frame by frame, as :func:`world_frames`)."""
    data = mujoco.MjData(model)
    rotations = np.empty((len(qpos), len(geoms), 9))
    positions = np.empty((len(qpos), len(geoms), 3))
    for k, row in enumerate(qpos):
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        rotations[k] = data.geom_xmat[geoms]
        positions[k] = data.geom_xpos[geoms]
    return rotations.reshape(len(qpos), len(geoms), 3, 3), positions


def geoms_lowest(
    model: mujoco.MjModel, geoms: list[int], rotations: FloatArray, positions: FloatArray, up: FloatArray
) -> FloatArray:
    """(T,) the lowest point along ``up`` of the geoms ``geoms`` in their world frames (:func:`geom_frames`).
    With a = Rᵀ up (up in the geom's frame), c = p · up and the geom's sizes s: sphere c − s₀; capsule
    c − |a_z| s₁ − s₀; cylinder c − |a_z| s₁ − s₀ √(1 − a_z²); box c − Σ|a_i| s_i; ellipsoid
    c − √(Σ (s_i a_i)²); mesh c + min_v v · a over its vertices (in the geom's frame)."""
    local = np.einsum("tgji,j->tgi", rotations, up)  # (T, g, 3)
    centre = positions @ up
    lowest = np.full(centre.shape, np.inf)
    for column, geom in enumerate(geoms):
        kind, size, a, c = model.geom_type[geom], model.geom_size[geom], local[:, column], centre[:, column]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            lowest[:, column] = c - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            lowest[:, column] = c - np.abs(a[:, 2]) * size[1] - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            lowest[:, column] = c - np.abs(a[:, 2]) * size[1] - size[0] * np.sqrt(np.maximum(1 - a[:, 2] ** 2, 0))
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            lowest[:, column] = c - np.abs(a) @ size
        elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            lowest[:, column] = c - np.linalg.norm(a * size, axis=1)
        elif kind == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = int(model.geom_dataid[geom])
            start, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
            vertices = np.asarray(model.mesh_vert[start : start + count], dtype=np.float64)
            lowest[:, column] = c + (a @ vertices.T).min(axis=1)
        else:
            lowest[:, column] = c
    return np.asarray(lowest.min(axis=1))
