"""The IK's view of any compiled model: its "joints" (bodies that move or are handles), their DOFs, sites,
parents and targets, for kinrig's own rigs and for any robot MJCF alike.

A **joint** i of the index is a body: ``body[i]``, with a site ``site[i]`` at the body's origin (a joint handle
is that site), and the DOFs of every movable joint on that body (``dof_joint[d] == i``; any number: a hinge or
slide has 1, a ball 3, a free joint 6; a handle body without a joint of its own has none). ``parents[i]`` is the
nearest ancestor body that is a joint of the index (-1: none). Handle k is joint ``handles[k]``, with its mocap
target ``mocap[k]``. ``root``: the joint carrying the free joint of the root, -1 for a fixed base.

Two contracts fill an index:

- kinrig's rigs (:class:`kinrig.core.naming.RigIndex`): joint i = body ``joint_<i>`` with three hinges;
- **a robot** as :mod:`kinrig.io.robot_rig` loads it (:meth:`KinematicIndex.from_model`): the loader adds to the
  user's model a site ``kinrig_site_<i>`` at each joint body (joint order = site order), a mocap body
  ``kinrig_target_<k>`` per handle, and the custom text ``kinrig_robot_handles`` (the handles' joint ids, in
  target order). The model's own names never start with ``kinrig_`` (the loader refuses one that does).

DOF ranges (:func:`dof_ranges`): [lo, hi] from ``jnt_range`` for a hinge or slide with ``jnt_limited``, ±inf
otherwise (a ball's range is a cone, a free joint has none).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray

#: the prefix of every name kinrig adds to a user's model
PREFIX = "kinrig_"
ROBOT_HANDLES_TEXT = "kinrig_robot_handles"


def site_name(joint: int) -> str:
    """The site kinrig adds at joint ``joint``'s body origin in a robot model."""
    return f"{PREFIX}site_{joint}"


def robot_target_name(k: int) -> str:
    """The mocap target body kinrig adds for handle ``k`` of a robot model."""
    return f"{PREFIX}target_{k}"


def custom_text(model: mujoco.MjModel, name: str) -> str | None:
    """The model's custom text ``name``, None if it has none."""
    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if index < 0:
        return None
    start, size = model.text_adr[index], model.text_size[index]
    return bytes(model.text_data[start : start + size - 1]).decode()


def dof_ranges(model: mujoco.MjModel) -> tuple[FloatArray, FloatArray]:
    """(lower (nv,), upper (nv,)): each DOF's range, ±inf where it has none (see the module docstring)."""
    lower, upper = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
    ranged = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for j in range(model.njnt):
        if model.jnt_limited[j] and int(model.jnt_type[j]) in ranged:
            dof = model.jnt_dofadr[j]
            lower[dof], upper[dof] = model.jnt_range[j]
    return lower, upper


def movable_joints(model: mujoco.MjModel) -> list[int]:
    """Ids of the joints that are not free (hinges, balls, slides)."""
    return [j for j in range(model.njnt) if int(model.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_FREE)]


@dataclass(frozen=True)
class KinematicIndex:
    """Ids of the IK's joints, sites, DOFs and targets in a compiled model (see the module docstring)."""

    names: list[str]  # (n,) body name of each joint
    handles: list[int]  # (k,) joint id of each handle (-1: the model does not list them)
    body: IntArray  # (n,) body id of each joint
    site: IntArray  # (n,) site id at each joint's body origin
    mocap: IntArray  # (k,) mocap index of each handle's target
    parents: IntArray  # (n,) parent joint of each joint, -1 for none
    stiffness: FloatArray | None  # (n,) IK stiffness per joint (0: not given), None if the model has none
    orient: list[int]  # handle joint ids that take an orientation target by default
    dof_joint: IntArray  # (nv,) the joint each DOF belongs to, -1 for a DOF of no joint of the index
    root: int  # the joint with the root's free joint, -1 for a fixed base

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def handle_names(self) -> list[str]:
        """The body name of each handle."""
        return [self.names[h] for h in self.handles]

    def dofs(self, joints: IntArray | list[int]) -> IntArray:
        """The DOF addresses of ``joints`` (ascending)."""
        return np.flatnonzero(np.isin(self.dof_joint, np.asarray(joints, dtype=np.int64))).astype(np.int64)

    def joint_of(self, name: str) -> int:
        """The joint id of the body ``name``; ValueError listing the joints when there is none."""
        if name in self.names:
            return self.names.index(name)
        raise ValueError(f"no joint body {name!r} (the joints: {', '.join(self.names)})")

    @staticmethod
    def from_model(model: mujoco.MjModel) -> KinematicIndex:
        """The index of a robot model as :mod:`kinrig.io.robot_rig` prepares it (the robot contract above).
        ValueError saying what the model has when it is not one."""
        sites: list[int] = []
        while (found := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site_name(len(sites)))) >= 0:
            sites.append(int(found))
        listed = custom_text(model, ROBOT_HANDLES_TEXT)
        if not sites or listed is None:
            raise ValueError(
                f"the model has no kinrig sites ({site_name(0)}, …) or no {ROBOT_HANDLES_TEXT} text: "
                "load a robot with kinrig.io.robot_rig.load_robot_rig"
            )
        body = model.site_bodyid[sites].astype(np.int64)
        joint_of_body = {int(b): i for i, b in enumerate(body)}
        parents = np.full(body.size, -1, dtype=np.int64)
        for i, b in enumerate(body):
            up = int(model.body_parentid[b])
            while up > 0 and up not in joint_of_body:
                up = int(model.body_parentid[up])
            parents[i] = joint_of_body.get(up, -1)
        dof_joint = np.full(model.nv, -1, dtype=np.int64)
        root = -1
        for j in range(model.njnt):
            joint = joint_of_body.get(int(model.jnt_bodyid[j]), -1)
            count = {int(mujoco.mjtJoint.mjJNT_FREE): 6, int(mujoco.mjtJoint.mjJNT_BALL): 3}.get(
                int(model.jnt_type[j]), 1
            )
            start = int(model.jnt_dofadr[j])
            dof_joint[start : start + count] = joint
            if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE) and joint >= 0 and root < 0:
                root = joint
        handles = [int(h) for h in listed.split()]
        if any(not 0 <= h < body.size for h in handles):
            raise ValueError(f"{ROBOT_HANDLES_TEXT} names a joint outside 0..{body.size - 1}: {listed}")
        mocap = []
        for k in range(len(handles)):
            target = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot_target_name(k))
            if target < 0 or model.body_mocapid[target] < 0:
                raise ValueError(f"the model has no mocap body {robot_target_name(k)} for handle {k}")
            mocap.append(int(model.body_mocapid[target]))
        return KinematicIndex(
            names=[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(b)) or f"body{b}" for b in body],
            handles=handles,
            body=body,
            site=np.array(sites, dtype=np.int64),
            mocap=np.array(mocap, dtype=np.int64),
            parents=parents,
            stiffness=None,
            orient=[],
            dof_joint=dof_joint,
            root=root,
        )
