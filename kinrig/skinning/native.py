"""MuJoCo's own skin of a rig: an independent linear blend to test against, and the speed peer.

MuJoCo skins a ``<deformable><skin>`` (here built with ``MjSpec.add_skin``) in ``mjv_updateScene`` when skin
drawing is on in ``MjvOption``: vertex v goes to Σ_b w_vb T_b T_bind,b⁻¹ v̄, with T_b the bone body's frame now
and T_bind,b its frame at bind time (``bindpos``, ``bindquat``, world coordinates, like the vertices). The
result lands in ``MjvScene.skinvert`` (float32, world frame) with area-weighted normals in ``skinnormal``.
No OpenGL context is needed.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.mjcf import build_spec
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_frames
from kinrig.core.rig import Rig, SkinWeights
from kinrig.core.rotations import matrix_to_quat

SKIN_NAME = "kinrig_skin"


def add_native_skin(spec: mujoco.MjSpec, model: mujoco.MjModel, rig: Rig, weights: SkinWeights) -> None:
    """Add to ``spec`` a skin of ``rig``'s rest mesh on its joint bodies, bound at the rest pose of ``model``
    (the model compiled from ``spec``)."""
    index = RigIndex.from_model(model)
    rotations, positions = rest_frames(model, index)
    skin = spec.add_skin()
    skin.name = SKIN_NAME
    skin.vert = rig.vertices.ravel().tolist()
    skin.face = rig.faces.ravel().tolist()
    order = np.argsort(weights.joint, kind="stable")
    bounds = np.searchsorted(weights.joint[order], np.arange(weights.num_joints + 1))
    bones = [j for j in range(weights.num_joints) if bounds[j + 1] > bounds[j]]  # MuJoCo refuses empty bones
    skin.bodyname = [index.names[j] for j in bones]
    skin.bindpos = positions[bones].ravel().tolist()
    skin.bindquat = np.concatenate([matrix_to_quat(rotations[j]) for j in bones]).tolist()
    skin.vertid = [weights.vertex[order[bounds[j] : bounds[j + 1]]].tolist() for j in bones]
    skin.vertweight = [weights.weight[order[bounds[j] : bounds[j + 1]]].tolist() for j in bones]


def native_skin_model(rig: Rig, weights: SkinWeights | None = None) -> mujoco.MjModel:
    """The rig's model (:func:`kinrig.core.mjcf.build_spec`) with a MuJoCo skin of its mesh and weights added."""
    weights = rig.weights if weights is None else weights
    if weights is None:
        raise ValueError("the rig has no skinning weights: pass weights")
    spec, _ = build_spec(rig)
    add_native_skin(spec, spec.compile(), rig, weights)
    return spec.compile()


class NativeSkin:
    """Runs MuJoCo's skinning of a :func:`native_skin_model` through ``mjv_updateScene`` (no GL context)."""

    def __init__(self, model: mujoco.MjModel, max_geoms: int = 2000) -> None:
        self.model = model
        self.skin = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SKIN, SKIN_NAME)
        if self.skin < 0:
            raise ValueError(f"the model has no skin named {SKIN_NAME!r} (build it with native_skin_model)")
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.perturb = mujoco.MjvPerturb()
        self.scene = mujoco.MjvScene(model, maxgeom=max_geoms)
        start = int(model.skin_vertadr[self.skin])
        self._span = slice(start, start + int(model.skin_vertnum[self.skin]))

    def update_scene(self, data: mujoco.MjData, skin: bool = True) -> None:
        """One ``mjv_updateScene`` with skin drawing on or off (for timing the skin alone)."""
        self.option.flags[mujoco.mjtVisFlag.mjVIS_SKIN] = skin
        mujoco.mjv_updateScene(
            self.model, data, self.option, self.perturb, self.camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene
        )

    def deform(self, data: mujoco.MjData) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(positions (V, 3), normals (V, 3)) as MuJoCo skins them for ``data`` (after ``mj_kinematics``)."""
        self.update_scene(data, skin=True)
        vertices = np.asarray(self.scene.skinvert).reshape(-1, 3)[self._span]
        normals = np.asarray(self.scene.skinnormal).reshape(-1, 3)[self._span]
        return vertices.copy(), normals.copy()
