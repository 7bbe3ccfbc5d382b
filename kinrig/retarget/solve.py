"""The per-frame IK loop and the quality report of a retargeted clip.

Each frame is solved by :class:`kinrig.ik.IKSolver` warm-started from the previous frame's pose (the first
from the rest pose), with the model's joint limits and a posture term (a pull towards the rest pose in the
handles' null space, so joints no handle needs stay put). The solver's steps never raise the handle error
within a frame and are capped in length, so consecutive poses differ only as much as the targets move:
no flips.

Quality, for each handle: the distance between the handle and its target in every frame, as a fraction of
the character's size L (bounding-box diagonal of the rest pose), its median and maximum, and the maximum
over the frames where the target is within reach (closer to the root than the summed bone lengths from the
root to the handle: a bound that ignores joint limits); the frames that did not converge (within the
solver's tolerance); the largest change of one joint angle between consecutive frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.arrays import FloatArray, IntArray
from kinrig.ik import IKSolver
from kinrig.naming import RigIndex
from kinrig.pose import reset_to_rest
from kinrig.rig import Rig
from kinrig.rotations import euler_angles, euler_matrix

#: defaults of the IK per frame: tolerance in character sizes, steps per frame, posture weight
TOL_SCALE = 2e-4
MAX_ITERS = 30
POSTURE = 0.1
#: the first frame: steps per sub-step, and the sub-step length in model sizes
#: the largest change of one joint angle between consecutive frames (degrees)
MAX_CHANGE_DEG = 20.0
#: shrinking rounds when a capped frame's turn still exceeds the cap
CAP_ROUNDS = 6
#: a capture "jumps" in a frame where one of its joints turns by more than this (degrees)
JUMP_DEG = 20.0
FIRST_ITERS, FIRST_SUBSTEP, FIRST_REPEATS = 200, 0.02, 50


@dataclass
class Quality:
    """The numbers of a retargeted clip (module docstring); distances are fractions of the character's size."""

    frames: int
    labels: list[str]
    median: FloatArray  # (k,)
    max: FloatArray  # (k,)
    max_reachable: FloatArray  # (k,) nan where a target is never within reach
    reachable: FloatArray  # (k,) fraction of frames whose target is within reach
    not_converged: int
    max_change_deg: float
    max_change_frame: int  # the later frame of the largest change
    max_change_dof: str
    capped: int  # frames moved only part of the way (the per-frame cap on joint change)
    capture_jumps: int  # frames in which the capture itself turns a joint by more than JUMP_DEG
    max_change_smooth_deg: float  # the largest joint change in the other frames

    def lines(self) -> list[str]:
        """The report as ``key: value`` lines (printed, and written into the clip's header)."""
        out = [
            f"frames: {self.frames}",
            f"not converged: {self.not_converged} frames ({self.capped} of them capped at "
            f"{MAX_CHANGE_DEG:g} deg of joint change where the capture does not jump)",
            f"largest joint change per frame: {self.max_change_deg:.2f} deg ({self.max_change_dof}, frame "
            f"{self.max_change_frame}); {self.max_change_smooth_deg:.2f} deg where the capture turns no joint by "
            f"more than {JUMP_DEG:g} deg a frame (it does in {self.capture_jumps} frames)",
        ]
        for h, label in enumerate(self.labels):
            out_of_reach = round((1 - self.reachable[h]) * self.frames)
            reach = f", out of reach in {out_of_reach} frames" if out_of_reach else ""
            out.append(
                f"handle {label}: median {100 * self.median[h]:.3f} %, max {100 * self.max[h]:.3f} %, max within "
                f"reach {100 * self.max_reachable[h]:.3f} % of size{reach}"
            )
        return out


def solve_frames(
    model: mujoco.MjModel,
    joints: list[int],
    weights: list[float],
    targets: FloatArray,
    *,
    posture: float = POSTURE,
    tol: float | None = None,
    max_iters: int = MAX_ITERS,
    max_change_deg: float | None = MAX_CHANGE_DEG,
    jumps: np.ndarray | None = None,
    turn: RootTurn | None = None,
) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """IK for every frame of ``targets`` (F, k, 3): (qpos (F, nq), handle errors (F, k), converged (F,),
    capped (F,)); ``tol`` in model units (default TOL_SCALE × the model's size).

    No joint angle changes by more than ``max_change_deg`` from one frame to the next (None: no cap): a
    frame whose solve would change one more is moved only part of the way, θ ← θ_prev + (c / max|Δθ|)·Δθ
    (a pose between two poses inside the joint ranges, so inside them too), and is marked capped; the
    next frames catch up from there. ``jumps`` (F − 1,) marks the frames where the capture itself jumps
    (a joint turning more than JUMP_DEG): there the pose follows uncapped. With ``turn`` the poses are
    solved with the capture's facing taken out and returned turned (:class:`RootTurn`); the cap holds on
    the turned poses."""
    solver = IKSolver(model, joints, handle_weights=weights, posture_weight=posture, max_iters=max_iters)
    solver.tol = TOL_SCALE * solver.size if tol is None else tol
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    frames = targets.shape[0]
    qpos = np.empty((frames, model.nq))
    errors = np.empty((frames, len(joints)))
    converged = np.empty(frames, dtype=bool)
    capped = np.zeros(frames, dtype=bool)
    cap = math.inf if max_change_deg is None else math.radians(max_change_deg)
    last = data.qpos.copy()
    for f in range(frames):
        if f < 2:  # the first frame starts from rest, maybe far away: long, sub-stepped (then back to normal)
            solver.max_iters = FIRST_ITERS if f == 0 else max_iters
            solver.max_substep = FIRST_SUBSTEP * solver.size if f == 0 else None
        result = solver.solve(data, targets[f])
        if f == 0:  # a settled solve restarts with fresh damping: repeat while that still helps
            for _ in range(FIRST_REPEATS):
                before = float(result.errors.max())
                if result.converged:
                    break
                result = solver.solve(data, targets[f])
                if float(result.errors.max()) > before * (1 - 1e-6):
                    break
        solved = data.qpos.copy()
        errors[f] = result.errors
        converged[f] = result.converged
        qpos[f] = solved if turn is None else turn(f, solved, qpos[f - 1] if f else None)
        if f and not (jumps is not None and jumps[f - 1]):
            largest = float(np.abs(qpos[f] - qpos[f - 1]).max())
            if largest > cap:
                share = 1.0
                for _ in range(CAP_ROUNDS):  # the turn adds the capture's own facing change: shrink until within
                    share *= cap / largest
                    data.qpos[:] = last + share * (solved - last)
                    qpos[f] = data.qpos if turn is None else turn(f, data.qpos, qpos[f - 1])
                    largest = float(np.abs(qpos[f] - qpos[f - 1]).max())
                    if largest <= cap * (1 + 1e-9):
                        break
                errors[f] = np.linalg.norm(solver.positions(data) - targets[f], axis=1)
                converged[f] = False
                capped[f] = True
        last = data.qpos.copy()  # the (heading-free) pose the next frame starts from
    return qpos, errors, converged, capped


class RootTurn:
    """Turns a solved pose by H(t) about the root, through the root joint's Euler angles:
    R_euler' = R_orientᵀ · H · R_orient · R_euler (the root's world rotation is R_orient · R_euler). Of the two
    Euler solutions of a rotation, (α, β, γ) and (α + π, π − β, γ + π) in rotate order, it takes the one
    nearest (mod 2π) to the previous frame's, so the angles stay continuous through any turn."""

    def __init__(self, rig: Rig, model: mujoco.MjModel, turns: FloatArray) -> None:
        root = rig.root
        self.order = rig.rotate_orders[root]
        orient = euler_matrix(np.radians(rig.joint_orients_deg[root]), "xyz")
        self.address = RigIndex.from_model(model).qpos[root]  # the x, y, z angles
        self.turns = orient.T @ turns @ orient  # (T, 3, 3): H in the root's parent-side frame
        flip = np.zeros(3)
        flip[["xyz".index(a) for a in self.order[::2]]] = np.pi  # α + π and γ + π
        self.flip = flip
        self.middle = "xyz".index(self.order[1])

    def __call__(self, frame: int, qpos: FloatArray, previous: FloatArray | None) -> FloatArray:
        """The turned copy of ``qpos`` for ``frame``, continuous with the turned ``previous`` pose."""
        out = qpos.copy()
        angles = qpos[self.address]
        first = euler_angles(self.turns[frame] @ euler_matrix(angles, self.order), self.order)
        second = first + self.flip
        second[self.middle] = np.pi - first[self.middle]
        near = angles if previous is None else previous[self.address]
        options = [_nearest_turn(first, near), _nearest_turn(second, near)]
        out[self.address] = min(options, key=lambda o: float(np.abs(o - near).max()))
        return out


def _nearest_turn(angles: FloatArray, near: FloatArray) -> FloatArray:
    """``angles`` shifted by whole turns to be nearest to ``near``."""
    return np.asarray(angles - 2 * np.pi * np.round((angles - near) / (2 * np.pi)))


def capture_turns(rotations: FloatArray, parents: IntArray) -> FloatArray:
    """(F − 1,) degrees: the largest turn of any joint's local rotation between consecutive frames of world
    rotations (F, J, 3, 3) (the angle of R_local(t)ᵀ R_local(t + 1))."""
    if len(rotations) < 2:
        return np.zeros(0)
    parent = np.where((parents >= 0)[None, :, None, None], rotations[:, np.maximum(parents, 0)], np.eye(3))
    local = np.einsum("fjki,fjkl->fjil", parent, rotations)
    relative = np.einsum("fjki,fjkl->fjil", local[:-1], local[1:])
    cosine = (np.trace(relative, axis1=2, axis2=3) - 1) / 2
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))).max(axis=1)


def capture_jumps(source_turns: FloatArray) -> np.ndarray:
    """(F − 1,) True where the capture turns a joint by more than JUMP_DEG between frames."""
    return np.asarray(source_turns > JUMP_DEG)


def reach(rig: Rig, joint: int) -> float:
    """Summed bone lengths from the root to ``joint`` (rest pose)."""
    positions = rig.rest_joint_positions()
    total = 0.0
    while rig.parents[joint] >= 0:
        parent = int(rig.parents[joint])
        total += float(np.linalg.norm(positions[joint] - positions[parent]))
        joint = parent
    return total


def quality(
    rig: Rig,
    joints: list[int],
    labels: list[str],
    targets: FloatArray,
    errors: FloatArray,
    converged: np.ndarray,
    qpos: FloatArray,
    dof_names: list[str],
    size: float,
    source_turns: FloatArray,
    capped: np.ndarray,
) -> Quality:
    """The report (module docstring) of a solved clip."""
    root = rig.rest_joint_positions()[rig.root]
    distance = np.linalg.norm(targets - root, axis=2)  # (F, k)
    within = distance <= np.array([reach(rig, j) for j in joints]) * (1 + 1e-9)
    relative = errors / size
    masked = np.where(within, relative, -np.inf).max(axis=0)
    changes = np.abs(np.diff(qpos, axis=0)) if len(qpos) > 1 else np.zeros((1, qpos.shape[1]))
    frame, dof = np.unravel_index(int(np.argmax(changes)), changes.shape)
    jumps = capture_jumps(source_turns)
    smooth = changes[~jumps] if len(qpos) > 1 and (~jumps).any() else np.zeros(1)
    return Quality(
        frames=len(qpos),
        labels=labels,
        median=np.median(relative, axis=0),
        max=relative.max(axis=0),
        max_reachable=np.where(np.isfinite(masked), masked, np.nan),
        reachable=within.mean(axis=0),
        not_converged=int((~converged).sum()),
        max_change_deg=float(np.degrees(changes[frame, dof])),
        max_change_frame=int(frame) + 1 if len(qpos) > 1 else 0,
        max_change_dof=dof_names[dof],
        capped=int(capped.sum()),
        capture_jumps=int(jumps.sum()),
        max_change_smooth_deg=float(np.degrees(smooth.max())),
    )
