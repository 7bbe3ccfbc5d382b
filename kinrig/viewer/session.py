"""The per-frame pipeline shared by the live viewer and the offscreen renderer:

    targets (k, 3) → IK (warm-started from the last pose, sub-stepped on long moves) → qpos
                   → skinning (LBS or DQS) → deformed mesh: positions and normals (V, 3), world frame.

It runs on an ``MjData`` the caller owns. The renderer runs both halves inline; the viewer runs IK on a
worker thread at the rate the targets change and skins the newest pose only when the display can show it
(see :mod:`kinrig.viewer.interactive`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.arrays import FloatArray
from kinrig.pose import reset_to_rest
from kinrig.viewer.character import Character

IK_METHODS = ("dls", "pinv", "transpose")
SKINNING_METHODS = ("lbs", "dqs")
#: Longest target move IK takes in one sub-step, as a fraction of the character's size.
MAX_SUBSTEP = 0.05
#: A light pull towards the rest pose in the handles' null space: redundant joints drift back to rest instead of
#: wandering as the user drags (the critter's demo ends 2° from rest instead of 15°).
POSTURE = 0.05


@dataclass
class Frame:
    """One solved and skinned pose."""

    qpos: FloatArray
    positions: FloatArray | None  # (V, 3) deformed vertices, world frame (None: not skinned yet)
    normals: FloatArray | None  # (V, 3) unit vertex normals
    targets: FloatArray  # (k, 3) what IK was asked to reach
    errors: FloatArray  # (k,) distance from each handle to its target after IK
    iterations: int
    converged: bool
    ik_seconds: float
    skin_seconds: float
    ik_method: str
    skinning: str


class Session:
    """IK solver and skinner of one character, with switchable methods."""

    def __init__(self, character: Character, ik_method: str = "dls", skinning: str = "lbs") -> None:
        from kinrig.ik import IKSolver  # imported late: the CLI stays usable while they are being built
        from kinrig.skinning import Skinner

        check_choice("ik_method", ik_method, IK_METHODS)
        check_choice("skinning", skinning, SKINNING_METHODS)
        self.character = character
        self.model = character.model
        self.index = character.index
        self.solver = IKSolver(
            self.model, method=ik_method, max_substep=MAX_SUBSTEP * character.rig.size(), posture_weight=POSTURE
        )
        rig = character.rig
        # the upright vertices (character.py), not rig.vertices: the model's world frame is turned
        # float32: half the time of float64 and within 1e-5 of MuJoCo's own skin (tests/test_skinning.py)
        self.skinner = Skinner(self.model, character.vertices, rig.faces, rig.weights, dtype=np.float32)
        self.skinning = skinning

    @property
    def ik_method(self) -> str:
        return str(self.solver.method)

    @ik_method.setter
    def ik_method(self, method: str) -> None:
        check_choice("ik_method", method, IK_METHODS)
        self.solver.method = method

    def next_ik_method(self) -> str:
        self.ik_method = IK_METHODS[(IK_METHODS.index(self.ik_method) + 1) % len(IK_METHODS)]
        return self.ik_method

    def next_skinning(self) -> str:
        self.skinning = SKINNING_METHODS[(SKINNING_METHODS.index(self.skinning) + 1) % len(SKINNING_METHODS)]
        return self.skinning

    def new_data(self) -> mujoco.MjData:
        """Data in the rest pose, targets at their rest positions, kinematics done."""
        data = mujoco.MjData(self.model)
        reset_to_rest(self.model, data)
        return data

    def rest_targets(self) -> FloatArray:
        data = self.new_data()
        return data.mocap_pos[self.index.mocap].copy()

    def step(self, data: mujoco.MjData, targets: FloatArray, skinning: str | None = None, skin: bool = True) -> Frame:
        """Solve IK for ``targets`` from the pose in ``data`` (in place) and, if ``skin``, skin the result."""
        targets = np.asarray(targets, dtype=np.float64).reshape(len(self.index.mocap), 3)
        start = time.perf_counter()
        result = self.solver.solve(data, targets)
        solved = time.perf_counter()
        positions, normals = self.skin(data, skinning or self.skinning) if skin else (None, None)
        done = time.perf_counter()
        return Frame(
            qpos=data.qpos.copy(),
            positions=positions,
            normals=normals,
            targets=targets.copy(),
            errors=np.asarray(result.errors, dtype=np.float64),
            iterations=int(result.iterations),
            converged=bool(result.converged),
            ik_seconds=solved - start,
            skin_seconds=done - solved,
            ik_method=self.ik_method,
            skinning=skinning or self.skinning,
        )

    def pose_frame(self, data: mujoco.MjData) -> Frame:
        """The pose already in ``data.qpos`` (set by someone else: the servo puppet), not skinned, no IK.
        Its ``targets`` are where the handles are."""
        mujoco.mj_kinematics(self.model, data)
        start = time.perf_counter()
        positions, normals = None, None
        handles = data.site_xpos[self.index.site[np.asarray(self.character.handles)]].copy()
        return Frame(
            qpos=data.qpos.copy(),
            positions=positions,
            normals=normals,
            targets=handles,
            errors=np.zeros(len(handles)),
            iterations=0,
            converged=True,
            ik_seconds=0.0,
            skin_seconds=time.perf_counter() - start,
            ik_method="puppet",
            skinning=self.skinning,
        )

    def skin(self, data: mujoco.MjData, method: str | None = None) -> tuple[FloatArray, FloatArray]:
        """(positions, normals) (V, 3) of the mesh in the pose of ``data`` (kinematics up to date)."""
        positions, normals = self.skinner.deform(data, method=method or self.skinning)
        return np.asarray(positions), np.asarray(normals)


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r}: use one of {', '.join(choices)}")
