"""The MJCF naming contract, and an index that finds a rig's parts in a compiled model.

- joint i → body ``joint_<i>`` (or its name from the joint info file), at its rest translation, turned by
  its joint orient; hinges ``<body>_x``, ``<body>_y``, ``<body>_z`` whose qpos are the Euler angles (radians),
  listed in reverse rotate order so their product is R_euler; a site named like the body at its origin;
- IK handle k (skin.config order) → mocap body ``target_<k>`` at the handle's rest position;
- keyframe ``rest`` holds the rest Euler angles; mesh ``skin`` is the mesh at rest, in world coordinates;
- custom texts ``kinrig_joints`` (body names in joint order) and ``kinrig_handles`` (handle joint ids) let
  a model file be used without its bundle;
- custom numeric ``kinrig_stiffness`` (optional): the IK stiffness of each joint, in joint order, 0 where the
  bundle gives none (the IK's default rule applies there); custom text ``kinrig_orient`` (optional): the
  handle joint ids that take an orientation target by default.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.index import ROBOT_HANDLES_TEXT, KinematicIndex, custom_text
from kinrig.core.rotations import AXES

SKIN_MESH = "skin"
REST_KEY = "rest"
JOINTS_TEXT = "kinrig_joints"
HANDLES_TEXT = "kinrig_handles"
STIFFNESS_NUMERIC = "kinrig_stiffness"
ORIENT_TEXT = "kinrig_orient"


def hinge_name(body: str, axis: str) -> str:
    return f"{body}_{axis}"


def target_name(k: int) -> str:
    return f"target_{k}"


def _custom_numeric(model: mujoco.MjModel, name: str) -> NDArray[np.float64] | None:
    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if index < 0:
        return None
    start, size = model.numeric_adr[index], model.numeric_size[index]
    return np.array(model.numeric_data[start : start + size], dtype=np.float64)


@dataclass(frozen=True)
class RigIndex(KinematicIndex):
    """Ids of a rig's bodies, hinges, sites and targets in a compiled model (joint order = rig order): the
    :class:`~kinrig.core.index.KinematicIndex` of a kinrig rig, whose joints have three hinges each (so their
    qpos and DOF addresses are (n, 3) arrays too) and no free root."""

    qpos: NDArray[np.int64]  # (n, 3) qpos address of the x, y, z hinge of each joint
    dof: NDArray[np.int64]  # (n, 3) dof address of the x, y, z hinge
    mesh: int  # mesh id of the skin mesh, -1 if the model has none

    @staticmethod
    def from_model(model: mujoco.MjModel) -> RigIndex:
        listed = custom_text(model, JOINTS_TEXT)
        if listed is not None:
            names = listed.split()
        else:  # a model written by someone else: take the joint_<i> bodies
            numbered = {}
            for b in range(model.nbody):
                match = re.fullmatch(r"joint_(\d+)", model.body(b).name)
                if match:
                    numbered[int(match.group(1))] = model.body(b).name
            names = [numbered[i] for i in sorted(numbered)]
        if not names:
            raise ValueError(
                "the model has no kinrig joint bodies (joint_<i>) and no kinrig sites: load a robot's MJCF with "
                "kinrig.io.robot_rig.load_robot_rig"
            )
        handles_text = custom_text(model, HANDLES_TEXT)
        handles = [int(h) for h in handles_text.split()] if handles_text else []

        def lookup(kind: mujoco.mjtObj, name: str) -> int:
            index = mujoco.mj_name2id(model, kind, name)
            if index < 0:
                raise ValueError(f"the model has no {kind.name[6:].lower()} named {name!r}")
            return index

        body = np.array([lookup(mujoco.mjtObj.mjOBJ_BODY, n) for n in names], dtype=np.int64)
        hinges = np.array(
            [[lookup(mujoco.mjtObj.mjOBJ_JOINT, hinge_name(n, a)) for a in AXES] for n in names], dtype=np.int64
        )
        site = np.array([lookup(mujoco.mjtObj.mjOBJ_SITE, n) for n in names], dtype=np.int64)
        if not handles:
            count = 0
            while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, target_name(count)) >= 0:
                count += 1
            handles = [-1] * count
        mocap = np.array(
            [model.body_mocapid[lookup(mujoco.mjtObj.mjOBJ_BODY, target_name(k))] for k in range(len(handles))],
            dtype=np.int64,
        )
        joint_of_body = {int(b): i for i, b in enumerate(body)}
        parents = np.array([joint_of_body.get(int(model.body_parentid[b]), -1) for b in body], dtype=np.int64)
        stiffness = _custom_numeric(model, STIFFNESS_NUMERIC)
        if stiffness is not None and stiffness.shape != (len(names),):
            raise ValueError(f"custom numeric {STIFFNESS_NUMERIC} has {stiffness.size} values for {len(names)} joints")
        orient_text = custom_text(model, ORIENT_TEXT)
        dof = model.jnt_dofadr[hinges].astype(np.int64)
        dof_joint = np.full(model.nv, -1, dtype=np.int64)
        dof_joint[dof] = np.arange(len(names))[:, None]
        return RigIndex(
            names=names,
            handles=handles,
            body=body,
            qpos=model.jnt_qposadr[hinges].astype(np.int64),
            dof=dof,
            site=site,
            mocap=mocap,
            mesh=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MESH, SKIN_MESH),
            parents=parents,
            stiffness=stiffness,
            orient=[int(h) for h in orient_text.split()] if orient_text else [],
            dof_joint=dof_joint,
            root=-1,
        )

    def euler(self, qpos: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 3) Euler angles (x, y, z, radians) of each joint from a qpos vector."""
        return np.asarray(qpos)[self.qpos]

    def set_euler(self, qpos: NDArray[np.float64], euler: NDArray[np.float64]) -> None:
        """Write (n, 3) Euler angles (radians) into a qpos vector, in place."""
        qpos[self.qpos] = euler


def model_index(model: mujoco.MjModel) -> KinematicIndex:
    """The index of any model the IK can solve on: a robot prepared by :mod:`kinrig.io.robot_rig` (it carries
    the ``kinrig_robot_handles`` text) gives a :class:`~kinrig.core.index.KinematicIndex`, anything else is read
    as a kinrig rig (:class:`RigIndex`; ValueError saying what is missing)."""
    if custom_text(model, ROBOT_HANDLES_TEXT) is not None:
        return KinematicIndex.from_model(model)
    return RigIndex.from_model(model)


#: A DOF named by the contract: rig joint i's hinge about an axis.
DOF_NAME = re.compile(r"joint_(\d+)_([xyz])")


def dof_name(joint: int, axis: str) -> str:
    """``joint_<i>_<axis>``: the contract's name of rig joint i's hinge about ``axis``, whatever the body's name."""
    return f"joint_{joint}_{axis}"


def dof_hinge(model: mujoco.MjModel, dof: str, index: RigIndex | None = None) -> int:
    """Joint id of the hinge a DOF name means: the hinge's own name, or ``joint_<i>_<axis>`` = rig joint i's
    hinge about that axis (so files also fit characters whose joints have names). ValueError if absent."""
    joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, dof)
    if joint >= 0:
        if model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"joint {dof!r} is not a hinge")
        return int(joint)
    match = DOF_NAME.fullmatch(dof)
    if match and index is not None and int(match.group(1)) < index.num_joints:
        address = index.qpos[int(match.group(1)), "xyz".index(match.group(2))]
        return int(np.flatnonzero(model.jnt_qposadr == address)[0])
    raise ValueError(f"the model has no DOF {dof!r}")
