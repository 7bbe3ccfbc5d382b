"""The per-frame pipeline shared by the live viewer and the offscreen renderer:

    targets (k, 3) → IK (warm-started from the last pose, sub-stepped on long moves) → qpos
                   → skinning (LBS or DQS) → deformed mesh: positions (V, 3), world frame.

No normals: the display skin gets MuJoCo's, computed from the faces as it draws (:mod:`~kinrig.scene.stage`).

It runs on an ``MjData`` the caller owns. The renderer runs it inline; the viewer runs it on a worker thread
at the rate the targets change (see :mod:`kinrig.viewer.threads`).

Handles: the model's joint handles (one mocap target each), then the vertex handles (mesh vertices moved
through their skin weights, :class:`kinrig.ik.VertexHandle`), each on a spare target slot of the staged model
(:mod:`kinrig.scene.stage`). :attr:`Session.target_mocap` lists the targets' mocap ids in handle order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray, RealArray
from kinrig.core.pose import reset_to_rest
from kinrig.ik import METHODS as IK_METHODS
from kinrig.ik import IKSolver, VertexHandle
from kinrig.scene.character import Character
from kinrig.scene.stage import VERTEX_SLOTS, vertex_target_name
from kinrig.skinning import METHODS as SKINNING_METHODS
from kinrig.skinning import Skinner

#: Longest target move IK takes in one sub-step, as a fraction of the character's size.
MAX_SUBSTEP = 0.05
#: A light pull towards the rest pose in the handles' null space: redundant joints drift back to rest instead of
#: wandering as the user drags (docs/viewer.md).
POSTURE = 0.05


@dataclass
class Frame:
    """One solved and skinned pose."""

    qpos: FloatArray
    positions: RealArray | None  # (V, 3) deformed vertices, world frame (None: not skinned)
    targets: FloatArray  # (k, 3) what IK was asked to reach
    errors: FloatArray  # (k,) distance from each handle to its target after IK
    iterations: int
    converged: bool
    ik_seconds: float
    skin_seconds: float
    ik_method: str
    skinning: str
    root: FloatArray | None = None  # the root's translation (bundle frame) of a clip with root travel
    time: float | None = None  # the clip time of a played clip's pose (seconds)


class Session:
    """IK solver and skinner of one character, with switchable methods."""

    def __init__(self, character: Character, ik_method: str = "dls", skinning: str = "lbs") -> None:
        check_choice("ik_method", ik_method, IK_METHODS)
        check_choice("skinning", skinning, SKINNING_METHODS)
        self.character = character
        self.model = character.model
        self.index = character.index
        rig = character.rig
        self.joint_handles = [h for h in character.index.handles if h >= 0]
        self.slot_mocap = np.array(
            [self.model.body_mocapid[self._body(vertex_target_name(s))] for s in range(VERTEX_SLOTS)], dtype=np.int64
        )
        #: mesh vertex of each vertex-handle slot (None: free)
        self.slots: list[int | None] = [None] * VERTEX_SLOTS
        #: joint handles with an orientation target (the model's ``kinrig_orient`` ones to start with) and the
        #: pinned rig joints: kept when the solver is rebuilt for a vertex handle
        self.oriented: set[int] = set(self.joint_handles) & set(character.index.orient)
        self.pinned: set[int] = set()
        for vertex in character.vertex_handles[:VERTEX_SLOTS]:
            self.slots[self.slots.index(None)] = vertex
        self.solver = self._solver(ik_method)
        # the upright vertices (character.py), not rig.vertices: the model's world frame is turned
        # float32: half the time of float64 and within 1e-5 of MuJoCo's own skin (tests/test_skinning.py)
        self.skinner = Skinner(self.model, character.vertices, rig.faces, rig.weights, dtype=np.float32)
        self.skinning = skinning

    def _body(self, name: str) -> int:
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body < 0:
            raise ValueError(f"the model has no body {name!r}: load it with load_character")
        return int(body)

    def _solver(self, method: str) -> IKSolver:
        rig = self.character.rig
        assert rig.weights is not None
        vertex_handles = [VertexHandle.from_mesh(v, self.character.vertices, rig.weights) for v in self.vertices]
        handles: list[int | VertexHandle] = [*self.joint_handles, *vertex_handles]
        return IKSolver(
            self.model,
            handles=handles,
            method=method,
            max_substep=MAX_SUBSTEP * rig.size(),
            posture_weight=POSTURE,
            pinned=self.pinned,
            orientation_weights=[1.0 if h in self.oriented else 0.0 for h in self.joint_handles]
            + [0.0] * len(vertex_handles),
        )

    def set_oriented(self, handle: int, on: bool) -> None:
        """Orientation target on or off for joint handle ``handle`` (a rig joint id); the solver keeps its
        warm state."""
        (self.oriented.add if on else self.oriented.discard)(handle)
        self.solver.set_orientation(self.joint_handles.index(handle), 1.0 if on else 0.0)

    def set_pinned(self, joint: int, on: bool) -> None:
        """Pin (freeze) or unpin rig joint ``joint``."""
        (self.pinned.add if on else self.pinned.discard)(joint)
        self.solver.pin(joint, on)

    def goal(self, data: mujoco.MjData) -> FloatArray:
        """(k, 7) the targets in ``data``: position, then orientation (w, x, y, z), in handle order."""
        mocap = self.target_mocap
        return np.hstack([data.mocap_pos[mocap], data.mocap_quat[mocap]])

    @property
    def vertices(self) -> list[int]:
        """The vertex handles' mesh vertices, in handle order."""
        return [v for v in self.slots if v is not None]

    @property
    def target_mocap(self) -> IntArray:
        """Mocap ids of the handles' targets, in handle order: joint handles, then used vertex slots."""
        used = [s for s, v in enumerate(self.slots) if v is not None]
        return np.concatenate([self.index.mocap, self.slot_mocap[used]]).astype(np.int64)

    def add_vertex(self, vertex: int) -> int:
        """Make mesh vertex ``vertex`` a handle; its slot (ValueError: all slots taken or already a handle)."""
        if not 0 <= vertex < len(self.character.vertices):
            raise ValueError(f"vertex {vertex} is out of range 0..{len(self.character.vertices) - 1}")
        if vertex in self.slots:
            raise ValueError(f"vertex {vertex} is already a handle")
        if None not in self.slots:
            raise ValueError(f"all {VERTEX_SLOTS} vertex handles are in use (Delete removes one)")
        slot = self.slots.index(None)
        self.slots[slot] = vertex
        self.solver = self._solver(self.ik_method)
        return slot

    def remove_slot(self, slot: int) -> int | None:
        """Free vertex slot ``slot``; the vertex it held (None if it was free)."""
        vertex, self.slots[slot] = self.slots[slot], None
        if vertex is not None:
            self.solver = self._solver(self.ik_method)
        return vertex

    def slot_of_body(self, body: int) -> int | None:
        """The vertex slot whose target is body ``body``, if any."""
        mocap = int(self.model.body_mocapid[body]) if 0 <= body < self.model.nbody else -1
        hits = np.flatnonzero(self.slot_mocap == mocap) if mocap >= 0 else np.zeros(0, dtype=np.int64)
        return int(hits[0]) if hits.size else None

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
        """Data in the rest pose, targets at their rest positions (a vertex handle's on its rest vertex),
        kinematics done."""
        data = mujoco.MjData(self.model)
        reset_to_rest(self.model, data)
        for slot, vertex in enumerate(self.slots):
            if vertex is not None:
                data.mocap_pos[self.slot_mocap[slot]] = self.character.vertices[vertex]
        return data

    def rest_targets(self) -> FloatArray:
        data = self.new_data()
        return data.mocap_pos[self.target_mocap].copy()

    def step(
        self,
        data: mujoco.MjData,
        targets: FloatArray,
        skinning: str | None = None,
        skin: bool = True,
        orientations: FloatArray | None = None,
    ) -> Frame:
        """Solve IK for ``targets`` (and ``orientations`` (k, 4), for the handles with orientation on; default
        their rest orientations) from the pose in ``data`` (in place) and, if ``skin``, skin the result."""
        targets = np.asarray(targets, dtype=np.float64).reshape(self.solver.count, 3)
        start = time.perf_counter()
        result = self.solver.solve(data, targets, orientations)
        solved = time.perf_counter()
        positions = self.skin(data, skinning or self.skinning) if skin else None
        done = time.perf_counter()
        return Frame(
            qpos=data.qpos.copy(),
            positions=positions,
            targets=targets.copy(),
            errors=np.asarray(result.errors, dtype=np.float64),
            iterations=int(result.iterations),
            converged=bool(result.converged),
            ik_seconds=solved - start,
            skin_seconds=done - solved,
            ik_method=self.ik_method,
            skinning=skinning or self.skinning,
        )

    def pose_frame(self, data: mujoco.MjData, skin: bool = True) -> Frame:
        """The pose already in ``data.qpos`` (set by someone else: the servo puppet, a clip), no IK; skinned if
        ``skin``. Its ``targets`` are where the handles are."""
        start = time.perf_counter()
        handles = self.solver.positions(data)  # runs mj_kinematics
        positions = self.skin(data) if skin else None
        return Frame(
            qpos=data.qpos.copy(),
            positions=positions,
            targets=handles,
            errors=np.zeros(len(handles)),
            iterations=0,
            converged=True,
            ik_seconds=0.0,
            skin_seconds=time.perf_counter() - start,
            ik_method="puppet",
            skinning=self.skinning,
        )

    def skin(self, data: mujoco.MjData, method: str | None = None) -> RealArray:
        """(V, 3) positions of the mesh in the pose of ``data`` (kinematics up to date), a new array."""
        return self.skinner.positions(data, method=method or self.skinning)


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r}: use one of {', '.join(choices)}")
