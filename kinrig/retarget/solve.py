"""The per-frame IK loop and the quality report of a retargeted clip.

Each frame is solved by :class:`kinrig.ik.IKSolver` warm-started from the previous frame's pose (the first
from the rest pose, long and sub-stepped), a few steps a frame, with the model's joint limits and a posture
term (a pull towards the rest pose in the handles' null space, so joints no handle needs stay put). The
solver's steps never raise the handle error within a frame and are capped in length, and a frame's joint
change is capped (:func:`solve_frames`), so consecutive poses differ only as much as the targets move: no
flips.

Quality, for each handle: the distance between the handle and its target in every frame, as a fraction of
the character's size L (bounding-box diagonal of the rest pose), its median and maximum, and the maximum
over the frames where the target is within reach (closer to the root than the summed bone lengths from the
root to the handle: a bound that ignores joint limits); the frames that did not converge (within the
solver's tolerance); the largest change of one joint angle between consecutive frames.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.naming import RigIndex
from kinrig.core.rig import Rig
from kinrig.core.rotations import euler_angles, euler_matrix, matrix_angle, quat_angle_from_dot
from kinrig.ik import IKResult, IKSolver
from kinrig.retarget.skeleton import Skeleton

#: defaults of the IK per frame: tolerance in character sizes, steps per frame, posture weight
TOL_SCALE = 1e-3
MAX_ITERS = 20  # not 5: a frame stopped short at the cap catches up in the next, a shake (docs/clips.md)
POSTURE = 0.1
#: the root's Euler angles stay within this many degrees of rest in the capture's facing frame
ROOT_SPAN_DEG = 15.0
#: the largest change of one joint angle between consecutive frames (degrees)
MAX_CHANGE_DEG = 20.0
#: a capture "jumps" in a frame where one of its joints turns by more than this (degrees)
JUMP_DEG = 20.0
#: the first frame (from rest, maybe far away): steps per sub-step, sub-step length in model sizes, and
#: how often a settled solve is restarted while that still lowers the error. Short and coarse: a piece whose
#: target is out of reach spends all its steps creeping along the valley of closest poses (docs/clips.md)
FIRST_ITERS, FIRST_SUBSTEP, FIRST_REPEATS = 20, 0.1, 50
#: frames per call of ``IKSolver.follow`` in :func:`solve_frames`, and per piece of the joint changes in
#: :func:`quality`: a long clip's per-frame work arrays stay this long (the poses alone are kept whole)
FOLLOW_FRAMES = 4096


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
            f"not converged: {count_frames(self.not_converged)} ({self.capped} of them capped at "
            f"{MAX_CHANGE_DEG:g} deg of joint change where the capture does not jump)",
            f"largest joint change per frame: {self.max_change_deg:.2f} deg ({self.max_change_dof}, frame "
            f"{self.max_change_frame}); {self.max_change_smooth_deg:.2f} deg where the capture turns no joint by "
            f"more than {JUMP_DEG:g} deg a frame (it does in {count_frames(self.capture_jumps)})",
        ]
        for h, label in enumerate(self.labels):
            out_of_reach = round((1 - self.reachable[h]) * self.frames)
            reach = f", out of reach in {count_frames(out_of_reach)}" if out_of_reach else ""
            out.append(
                f"handle {label}: median {100 * self.median[h]:.3f} %, max {100 * self.max[h]:.3f} %, max within "
                f"reach {100 * self.max_reachable[h]:.3f} % of size{reach}"
            )
        return out


def count_frames(count: int) -> str:
    """``count`` frames in words: "1 frame", "3 frames"."""
    return f"{count} frame" if count == 1 else f"{count} frames"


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
    pinned: Iterable[int] = (),
    stiffness: float | None = 1.0,
    settle_jumps: bool = False,
) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """IK for every frame of ``targets`` (F, k, 3): (qpos (F, nq), handle errors (F, k), converged (F,),
    capped (F,)); ``tol`` in model units (default TOL_SCALE × the model's size).

    No joint angle changes by more than ``max_change_deg`` from one frame to the next (None: no cap): a
    frame whose solve would change one more is moved only part of the way, θ ← θ_prev + (c / max|Δθ|)·Δθ
    (a pose between two poses inside the joint ranges, so inside them too), and is marked capped; the
    next frames catch up from there. ``jumps`` (F − 1,) marks the frames where the capture itself jumps
    (a joint turning more than JUMP_DEG): there the pose follows uncapped. With ``turn`` the poses are
    solved with the capture's facing taken out and returned turned (:class:`RootTurn`); the cap is lowered
    by twice the capture's turn in that frame, room for the root angles' share of it. ``pinned``: joints the
    solve does not move (a robot's free root, held where the caller put it in the model's rest pose);
    ``stiffness``: the solver's (None: its default rule, :mod:`kinrig.ik.stiffness`). With ``settle_jumps`` a
    frame where the capture jumps is solved like the first one (long, sub-stepped, from the previous pose):
    a capture that starts with a calibration pose (the CMU clips' first frame is a T-pose) then leaves a robot
    that starts from a T-pose to settle into the walk at once, not over frames of a few steps each."""
    # stiffness 1: the capture says how the trunk moves (the default stiffness keeps it still for posing by hand,
    # and with a few steps a frame the pelvis then lags behind: docs/clips.md)
    solver = IKSolver(
        model,
        joints,
        handle_weights=weights,
        posture_weight=posture,
        max_iters=max_iters,
        stiffness=stiffness,
        pinned=pinned,
    )
    solver.tol = TOL_SCALE * solver.size if tol is None else tol
    data = solver.new_data()  # at rest
    cap = math.inf if max_change_deg is None else math.radians(max_change_deg)
    headings = np.zeros(len(targets)) if turn is None else turn.heading_change()
    limits = cap - 2.0 * headings[1:]  # room for the root's share of the capture's own turn
    if jumps is not None:
        limits[jumps] = math.inf  # where the capture jumps, the pose follows uncapped
    frames = len(targets)
    starts = [0]
    if settle_jumps and jumps is not None:
        starts += [int(f) + 1 for f in np.flatnonzero(jumps)]
    qpos = np.empty((frames, model.nq))
    errors = np.empty(targets.shape[:2])
    converged = np.empty(frames, dtype=bool)
    capped = np.zeros(frames, dtype=bool)
    for start, end in zip(starts, [*starts[1:], frames], strict=True):
        result = _settle(solver, data, targets[start], max_iters)
        qpos[start], errors[start], converged[start] = data.qpos, result.errors, result.converged
        for first in range(start + 1, end, FOLLOW_FRAMES):  # follow() carries its warm start between pieces
            stop = min(first + FOLLOW_FRAMES, end)
            track = solver.follow(data, targets[first:stop], max_change=limits[first - 1 : stop - 1])
            qpos[first:stop], errors[first:stop] = track.poses, track.errors
            converged[first:stop], capped[first:stop] = track.converged, track.capped
    if turn is not None:
        turn(qpos, out=qpos)
    return qpos, errors, converged, capped


def _settle(solver: IKSolver, data: mujoco.MjData, target: FloatArray, max_iters: int) -> IKResult:
    """Solve ``target`` from ``data``'s pose, maybe far away: long and sub-stepped, restarted while that still
    lowers the error (the first frame's solve); the solver's per-frame settings are put back afterwards."""
    solver.max_iters, solver.max_substep = FIRST_ITERS, FIRST_SUBSTEP * solver.size
    result = solver.solve(data, target)
    for _ in range(FIRST_REPEATS):  # a settled solve restarts with fresh damping: repeat while that still helps
        before = float(result.errors.max())
        if result.converged:
            break
        result = solver.solve(data, target)
        if float(result.errors.max()) > before * (1 - 1e-6):
            break
    solver.max_iters, solver.max_substep = max_iters, None
    return result


class RootTurn:
    """Turns solved poses by H(t) about the root, through the root joint's Euler angles:
    R_euler' = R_orientᵀ · H · R_orient · R_euler (the root's world rotation is R_orient · R_euler). Of the two
    Euler solutions of a rotation, a = (α, β, γ) and b = (α + π, π − β, γ + π) in rotate order, each frame takes
    the one nearest (mod 2π, largest component) to the previous frame's, shifted by whole turns to be nearest
    to it, so the angles stay continuous through any turn.

    Vectorised over frames: the distances are symmetric, d(b_t, b_t−1) = d(a_t, a_t−1) and d(b_t, a_t−1) =
    d(a_t, b_t−1), so whether frame t changes solution does not depend on which one frame t − 1 took, and
    the solution taken is the parity of the changes so far; the whole turns are then a running sum
    (``np.unwrap``)."""

    def __init__(self, rig: Rig, model: mujoco.MjModel, turns: FloatArray) -> None:
        root = rig.root
        self.order = rig.rotate_orders[root]
        orient = euler_matrix(np.radians(rig.joint_orients_deg[root]), "xyz")
        self.address = RigIndex.from_model(model).qpos[root]  # the x, y, z angles
        self.turns = orient.T @ turns @ orient  # (T, 3, 3): H in the root's parent-side frame
        self.headings = turns

    def __call__(self, qpos: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """The turned copy of poses ``qpos`` (T, nq), one turn per frame (into ``out``, which may be ``qpos``)."""
        out = qpos.copy() if out is None else out
        angles = qpos[:, self.address]
        first = euler_angles(self.turns @ euler_matrix(angles, self.order), self.order)
        i, j, k = ("xyz".index(a) for a in self.order)
        second = first.copy()
        second[:, [i, k]] += np.pi
        second[:, j] = np.pi - first[:, j]
        # the first frame: the solution nearest to the pose as given; then a change wherever b_t−1 is nearer
        stay = _turn_distance(first[1:], first[:-1]) <= _turn_distance(first[1:], second[:-1])
        start = _turn_distance(first[:1], angles[:1]) > _turn_distance(second[:1], angles[:1])
        chosen = np.where((np.cumsum(np.concatenate([start, ~stay])) % 2 == 1)[:, None], second, first)
        chosen[0] -= math.tau * np.round((chosen[0] - angles[0]) / math.tau)
        out[:, self.address] = np.unwrap(chosen, axis=0)
        return out

    def heading_change(self) -> FloatArray:
        """(T,) radians: the turn from each frame's H to the next (0 for the first frame)."""
        return np.concatenate([[0.0], matrix_angle(self.headings[:-1], self.headings[1:])])


def _turn_distance(a: FloatArray, b: FloatArray) -> FloatArray:
    """(T,) the largest difference (mod 2π) between the angles of ``a`` and ``b`` (T, 3)."""
    return np.asarray(np.abs(np.remainder(a - b + math.pi, math.tau) - math.pi).max(axis=1))


def capture_turns(local: FloatArray) -> FloatArray:
    """(F − 1,) degrees: the largest turn of any joint's local rotation (F, J, 4) (unit quaternions) between
    consecutive frames: the angle of q(t)⁻¹ ⊗ q(t + 1), 2 arccos |q(t) · q(t + 1)| (either sign of a
    quaternion is the same rotation)."""
    if len(local) < 2:
        return np.zeros(0)
    smallest = np.abs(np.einsum("fjk,fjk->fj", local[:-1], local[1:])).min(axis=1)  # the largest turn: one arccos
    return np.degrees(quat_angle_from_dot(smallest))


def capture_jumps(source_turns: FloatArray) -> np.ndarray:
    """(F − 1,) True where the capture turns a joint by more than JUMP_DEG between frames."""
    return np.asarray(source_turns > JUMP_DEG)


def quality(
    skeleton: Skeleton,
    joints: list[int],
    labels: list[str],
    targets: FloatArray,
    errors: FloatArray,
    converged: np.ndarray,
    qpos: FloatArray,
    dof_names: list[str],
    source_turns: FloatArray,
    capped: np.ndarray,
) -> Quality:
    """The report (module docstring) of a solved clip onto ``skeleton``."""
    root = skeleton.rest[skeleton.root]
    distance = np.linalg.norm(targets - root, axis=2)  # (F, k)
    within = distance <= np.array([skeleton.reach(j) for j in joints]) * (1 + 1e-9)
    relative = errors / skeleton.size
    masked = np.where(within, relative, -np.inf).max(axis=0)
    jumps = capture_jumps(source_turns)
    largest, frame, dof, smooth = 0.0, 0, 0, 0.0  # the largest |Δθ| and where (the first), and outside the jumps
    for start in range(0, len(qpos) - 1, FOLLOW_FRAMES):
        changes = np.abs(np.diff(qpos[start : start + FOLLOW_FRAMES + 1], axis=0))
        at = int(np.argmax(changes))
        if changes.flat[at] > largest:
            row, dof = (int(i) for i in np.unravel_index(at, changes.shape))
            largest, frame = float(changes.flat[at]), start + row
        calm = ~jumps[start : start + FOLLOW_FRAMES]
        if calm.any():
            smooth = max(smooth, float(changes[calm].max()))
    return Quality(
        frames=len(qpos),
        labels=labels,
        median=np.median(relative, axis=0),
        max=relative.max(axis=0),
        max_reachable=np.where(np.isfinite(masked), masked, np.nan),
        reachable=within.mean(axis=0),
        not_converged=int((~converged).sum()),
        max_change_deg=float(np.degrees(largest)),
        max_change_frame=int(frame) + 1 if len(qpos) > 1 else 0,
        max_change_dof=dof_names[dof],
        capped=int(capped.sum()),
        capture_jumps=int(jumps.sum()),
        max_change_smooth_deg=float(np.degrees(smooth)),
    )
