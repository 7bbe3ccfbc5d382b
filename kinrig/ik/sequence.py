"""The solve sequence: one solve as pieces (sub-steps), a clip of targets frame by frame, and what a solve
remembers for the next one (warm starts, held targets, where sub-steps start).

**A solve** moves ``data.qpos`` from its pose towards the targets. With ``max_substep`` s the move is split
into pieces (:mod:`kinrig.ik.substeps`: the longest handle move D, orientation turns counted as angle × ℓ,
cut into ⌈min(D, ``SUBSTEP_REACH`` · L) / s⌉ pieces along straight lines and slerps), each iterated by
:mod:`kinrig.ik.levenberg` from where the last ended; the first piece that does not converge ends the
sub-stepping (the later ones are out of reach too) and the rest of the move is solved in one piece. The
steps of all pieces are summed and the status is the last piece's.

**Warm starts.** A solve that starts from the pose the last solve left, in the same ``MjData``, with its
bodies' ``xpos`` and ``xquat`` still as that solve left them, skips the clip into the joint ranges (that pose is
inside them) and the first ``mj_kinematics`` (``mj_kinematics`` reads nothing but qpos and the mocap targets,
and its other outputs follow from the bodies' frames). If such a solve ends without a step, ``mj_kinematics``
runs once at its end, so moved mocap targets are drawn where they are.

**Held targets.** A solve *holds* when it gets the same targets as the last solve, from the pose that solve
left (the viewer's case while nothing is dragged): then it takes no sub-steps and passes ``STALL`` · tol to
the iteration, which keeps a pose still instead of walking a flat valley of closest poses. Any change of a
setting (:meth:`Sequencer.forget`) makes the next solve a fresh one.

**A clip** (:meth:`Sequencer.follow`) is ``for t in targets: solve(data, t)`` without sub-steps and without a
solve's per-call checks, each frame warm-started from the last, with an optional cap on each DOF's change
from frame to frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.ik.coordinates import Coordinates
from kinrig.ik.frames import angle_between, slerp, unit_quaternions
from kinrig.ik.levenberg import STALL, PieceSolver
from kinrig.ik.limits import JointLimits
from kinrig.ik.result import IKResult, Status, Track
from kinrig.ik.rows import Rows
from kinrig.ik.settings import IKSettings
from kinrig.ik.substeps import longest_move, substep_fractions

#: sub-steps cover the first SUBSTEP_REACH · L of a move (see kinrig.ik.substeps)
SUBSTEP_REACH = 2.0
#: the (0, 4) target orientations of a solve without orientation targets
_NO_QUATS = np.zeros((0, 4))
_WITHIN, _CAPPED = Status.WITHIN_TOLERANCE, Status.CHANGE_CAPPED


class Sequencer:
    """Solves and clips on ``model`` (of size L = ``size``) with the rows ``rows`` and ranges ``limits``;
    ``mocap`` (k,): the mocap targets' ids when every handle has one (the default targets), else None;
    ``rest_orientations`` (k, 4): the default target orientations; ``start(data)``: the handles' positions
    (k, 3) and the oriented handles' orientations (o, 4) at ``data``'s pose (runs ``mj_kinematics``), where
    sub-steps start on a fresh solve; ``build()``: the piece iteration for the current settings.

    The solver sets :attr:`settings` (resolved) and calls :meth:`forget` after any change."""

    def __init__(
        self,
        model: mujoco.MjModel,
        rows: Rows,
        limits: JointLimits,
        size: float,
        mocap: IntArray | None,
        rest_orientations: FloatArray,
        start: Callable[[mujoco.MjData], tuple[FloatArray, FloatArray]],
        build: Callable[[], PieceSolver],
    ) -> None:
        self.model, self.rows, self.limits, self.size = model, rows, limits, size
        self.coordinates = Coordinates(model)
        self.mocap, self.rest_orientations, self.start, self.build = mocap, rest_orientations, start, build
        self.settings = IKSettings().resolved(size)
        self.piece: PieceSolver | None = None
        self._has_mocap = model.nmocap > 0
        self._qpos_shape = (model.nq,)
        #: the targets of the last solve and the pose it left (sub-steps continue from those targets)
        self._last_goal, self._last_qpos = b"", b""
        #: the data the last solve ran on, and its bodies' xpos and xquat as that solve left them
        self._last_frames: tuple[Any, bytes, bytes] = (None, b"", b"")
        self._last_targets: tuple[FloatArray, FloatArray] | None = None

    def forget(self) -> None:
        """A setting changed: the iteration is built again and the next solve is not a held one."""
        self.piece = None
        self._last_qpos = b""

    def solve(self, data: mujoco.MjData, targets: ArrayLike | None, orientations: ArrayLike | None) -> IKResult:
        """:meth:`kinrig.ik.IKSolver.solve`."""
        qpos = data.qpos
        if qpos.shape != self._qpos_shape:
            self.check_data(data)  # raises
        rows, settings = self.rows, self.settings
        piece = self.piece or self._rebuild()
        oriented = rows.oriented
        plain = settings.max_substep is None
        goal = self._targets(data, targets, check_finite=not plain)
        if oriented.size:
            quats = self.rest_orientations if orientations is None else unit_quaternions(orientations, rows.count)
            goal_quats = quats if rows.all_oriented else quats[oriented]
            key = goal.tobytes() + goal_quats.tobytes()
        else:  # positions only (the retargeting loop): skip the empty orientation work
            if orientations is not None:
                unit_quaternions(orientations, rows.count)  # still checked
            goal_quats = _NO_QUATS
            key = goal.tobytes()
        warm = self._warm(data)
        start_pose = qpos.tobytes()
        if not warm and self.limits.active:  # (a pose a solve left is inside the ranges)
            self.limits.clip_pose(qpos)
            start_pose = qpos.tobytes()
        held = start_pose == self._last_qpos and key == self._last_goal
        stall = STALL * settings.tol if held else 0.0  # type: ignore[operator]
        if plain or held:
            if oriented.size:
                rows.set_goal_quats(goal_quats)
            iterations, status = piece(data, goal, stall, warm)
            if plain and iterations == 0 and status is not _WITHIN and not np.isfinite(goal).all():
                # checked lazily: a non-finite target makes the first error non-finite, and no step is taken
                raise ValueError("targets must be finite (got NaN or inf)")
        else:
            iterations, status = self._substeps(piece, data, goal, goal_quats, warm)
            warm = True
        if warm and iterations == 0 and self._has_mocap:
            mujoco.mj_kinematics(self.model, data)  # no kinematics ran: bring the mocap bodies up to date
        self._last_goal = key
        self._remember(data)
        if not plain:
            self._last_targets = (goal.copy(), goal_quats.copy())
        errors, angles = rows.distances()
        return IKResult(iterations, errors, status is _WITHIN, angles, status)

    def _substeps(
        self, piece: PieceSolver, data: mujoco.MjData, goal: FloatArray, goal_quats: FloatArray, warm: bool
    ) -> tuple[int, Status]:
        """The move to ``goal`` in pieces (see the module docstring): (steps of all pieces, the last's status)."""
        rows, settings = self.rows, self.settings
        start, start_quats = self._substep_start(data)
        iterations, status = 0, _WITHIN
        turn = float(angle_between(start_quats, goal_quats).max(initial=0.0)) * rows.length
        assert settings.max_substep is not None
        move = max(longest_move(start, goal), turn)
        # a non-finite move (NaN in the pose) is one piece, which ends NON_FINITE without a step
        fractions = (
            substep_fractions(move, settings.max_substep, SUBSTEP_REACH * self.size) if math.isfinite(move) else [1.0]
        )
        for fraction in fractions:
            last = fraction == 1.0
            rows.set_goal_quats(goal_quats if last else slerp(start_quats, goal_quats, fraction))
            used, status = piece(data, goal if last else start + (goal - start) * fraction, 0.0, warm)
            warm = True  # a piece ends with the kinematics of its pose
            iterations += used
            if status is not _WITHIN and not last:
                # this piece is already out of reach, so the rest are too: head straight for the target
                rows.set_goal_quats(goal_quats)
                used, status = piece(data, goal, 0.0, True)
                iterations += used
                break
        return iterations, status

    def follow(
        self,
        data: mujoco.MjData,
        targets: ArrayLike,
        orientations: ArrayLike | None,
        max_change: ArrayLike | float | None,
    ) -> Track:
        """:meth:`kinrig.ik.IKSolver.follow`."""
        rows, model = self.rows, self.model
        count = rows.count
        goals = np.asarray(targets, dtype=np.float64)
        frames = goals.shape[0] if goals.ndim == 3 else 0
        if goals.shape != (frames, count, 3):
            raise ValueError(f"targets must have shape (F, {count}, 3), got {goals.shape}")
        if not np.isfinite(goals).all():
            raise ValueError("targets must be finite (got NaN or inf)")
        caps = np.broadcast_to(np.inf if max_change is None else np.asarray(max_change, dtype=np.float64), (frames,))
        if np.isnan(caps).any():
            raise ValueError("max_change must be numbers (radians) or inf, got NaN")
        limits = caps.tolist()
        self.check_data(data)
        piece = self.piece or self._rebuild()
        oriented = rows.oriented
        quats, suffix = None, b""  # suffix: the fixed target orientations' part of a frame's key (as in solve)
        if orientations is not None:
            quats = np.asarray(orientations, dtype=np.float64)
            if quats.shape != (frames, count, 4):
                raise ValueError(f"orientations must have shape (F, {count}, 4), got {quats.shape}")
            quats = np.array([unit_quaternions(q, count)[oriented] for q in quats]).reshape(frames, -1, 4)
        elif oriented.size:
            rest_quats = self.rest_orientations[oriented]
            rows.set_goal_quats(rest_quats)
            suffix = rest_quats.tobytes()
        qpos = data.qpos
        warm = self._warm(data)
        if not warm and self.limits.active:
            self.limits.clip_pose(qpos)
        poses = np.empty((frames, model.nq))
        triples = np.empty((frames, *rows.triples.shape))
        iterations: list[int] = []
        statuses: list[Status] = []
        pose_rows, triple_rows, goal_rows = list(poses), list(triples), list(goals)  # row views: cheap per frame
        step, dot = np.empty(model.nv), np.dot
        difference, integrate, flat = self.coordinates.difference, self.coordinates.integrate, self.coordinates.flat
        stall = STALL * self.settings.tol  # type: ignore[operator]
        previous_pose = qpos.copy()
        previous_goal = self._last_goal if warm else b""  # held: the same targets again
        for f, (goal, pose, row, limit) in enumerate(zip(goal_rows, pose_rows, triple_rows, limits, strict=True)):
            key = goal.tobytes() + suffix
            if quats is not None:
                rows.set_goal_quats(quats[f])
                key += quats[f].tobytes()
            used, status = piece(data, goal, stall if key == previous_goal else 0.0, warm)
            warm, previous_goal = True, key
            pose[:] = qpos
            if limit != math.inf:
                difference(step, previous_pose, pose)
                if not (limit >= 0 and float(dot(step, step)) <= limit * limit):  # max|Δθ| ≤ ‖Δθ‖₂ ≤ c: common
                    largest = float(np.abs(step).max())
                    if largest > limit:
                        if flat:
                            pose[:] = previous_pose + step * (max(limit, 0.0) / largest)
                        else:  # θ_prev ⊕ (c / max|Δθ|)·Δθ
                            pose[:] = previous_pose
                            integrate(pose, step * (max(limit, 0.0) / largest))
                        qpos[:] = pose
                        rows.evaluate(data, goal)
                        status, previous_goal = _CAPPED, b""  # (not the pose the solve left: no held next frame)
            row[:] = rows.triples
            iterations.append(used)
            statuses.append(status)
            previous_pose = pose
        self._last_goal = previous_goal
        if frames:  # where sub-steps of a following solve start (see _substep_start)
            last_quats = quats[-1] if quats is not None else self.rest_orientations[oriented]
            self._last_targets = (goals[-1].copy(), last_quats.copy())
        self._remember(data)
        norms = np.sqrt(np.einsum("fri,fri->fr", triples, triples))
        angles = np.zeros((frames, count))
        angles[:, oriented] = norms[:, count:] / rows.length
        status_codes = np.array(statuses, dtype=np.int8)
        return Track(
            poses,
            norms[:, :count],
            status_codes == _WITHIN,
            status_codes == _CAPPED,
            np.array(iterations, dtype=np.int64),
            angles,
            status_codes,
        )

    def _rebuild(self) -> PieceSolver:
        self.piece = self.build()
        return self.piece

    def _remember(self, data: mujoco.MjData) -> None:
        """The pose and frames ``data`` holds now: what the next solve's warm start and hold compare with."""
        self._last_qpos = data.qpos.tobytes()
        self._last_frames = (data, data.xpos.tobytes(), data.xquat.tobytes())

    def _warm(self, data: mujoco.MjData) -> bool:
        """Whether ``data`` still holds the pose the last solve left, and that pose's kinematics."""
        last_data, last_xpos, last_xquat = self._last_frames
        return (
            data is last_data
            and data.qpos.tobytes() == self._last_qpos
            and data.xpos.tobytes() == last_xpos
            and data.xquat.tobytes() == last_xquat
        )

    def _substep_start(self, data: mujoco.MjData) -> tuple[FloatArray, FloatArray]:
        """Where sub-steps start: the last solve's targets when ``data`` holds the pose that solve left (a
        warm-started sequence: the pieces split the targets' own move), else the handles' positions and
        orientations."""
        last = self._last_targets
        if (
            last is not None
            and data.qpos.tobytes() == self._last_qpos
            and last[1].shape == (self.rows.oriented.size, 4)
        ):
            return last
        return self.start(data)

    def check_data(self, data: mujoco.MjData) -> None:
        """ValueError unless ``data`` is of a model with this one's nq."""
        if data.qpos.shape != self._qpos_shape:
            raise ValueError(f"data: qpos has shape {data.qpos.shape}, the model needs {self._qpos_shape}")

    def _targets(self, data: mujoco.MjData, targets: ArrayLike | None, check_finite: bool = True) -> FloatArray:
        count = self.rows.count
        if targets is None:
            if self.mocap is None:
                raise ValueError("targets: required (the model has no mocap target per handle)")
            return data.mocap_pos[self.mocap].copy()
        try:
            goal = np.asarray(targets, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("targets must be a (k, 3) array of numbers") from None
        if goal.shape != (count, 3):
            raise ValueError(f"targets must have shape ({count}, 3), got {goal.shape}")
        if check_finite and not np.isfinite(goal).all():
            raise ValueError("targets must be finite (got NaN or inf)")
        return goal
