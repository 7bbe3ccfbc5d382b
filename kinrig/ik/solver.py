"""The IK solver: handle targets (world positions, optionally orientations) → joint angles, in place on
``data.qpos``.

:class:`IKSolver` holds the parts and the settings; each part is its own module:

- :mod:`kinrig.ik.settings` — the scalar settings (:class:`~kinrig.ik.settings.IKSettings`, frozen, validated);
- :mod:`kinrig.ik.rows` — the stacked residual r = W^½ (t − p) and Jacobian J_w = W^½ J of the handles'
  position and orientation targets;
- :mod:`kinrig.ik.levenberg` — the iteration of one piece: the damping λ = α + β_e‖r‖², the acceptance test
  that keeps only steps lowering the error, the damping boost, when a solve ends (its
  :class:`~kinrig.ik.result.Status`);
- :mod:`kinrig.ik.joint_step` — the step Δθ: the rule (:mod:`kinrig.ik.steps`) with stiffness, pins, the
  posture pull and joint ranges;
- :mod:`kinrig.ik.sequence` — a solve as sub-steps, a clip frame by frame, warm starts and held targets.

The reasons behind the rules, with their measurements, are in ``docs/ik.md``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any, Generic, TypeVar

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from kinrig.core.arrays import FloatArray
from kinrig.core.naming import RigIndex, model_index
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.ik.coordinates import Coordinates
from kinrig.ik.handles import Handle, HandleSet, VertexHandle
from kinrig.ik.joint_step import JointStep
from kinrig.ik.levenberg import (
    BOOST_DOWN,
    BOOST_UP,
    MAX_BOOST,
    ORIENTATION_DAMPING,
    RELAX_RATIO,
    STALL,
    PieceSolver,
    piece_solver,
)
from kinrig.ik.limits import JointLimits
from kinrig.ik.result import IKResult, Status, Track
from kinrig.ik.rows import Rows
from kinrig.ik.sequence import SUBSTEP_REACH, Sequencer
from kinrig.ik.settings import ALPHA_SCALE, TOL_SCALE, IKSettings, model_size
from kinrig.ik.steps import StepRule, make_rule
from kinrig.ik.stiffness import dof_stiffness

#: (the constants stay importable from here, where they were before the solver was split)
__all__ = [
    "ALPHA_SCALE",
    "BOOST_DOWN",
    "BOOST_UP",
    "MAX_BOOST",
    "ORIENTATION_DAMPING",
    "RELAX_RATIO",
    "STALL",
    "SUBSTEP_REACH",
    "TOL_SCALE",
    "IKResult",
    "IKSettings",
    "IKSolver",
    "Status",
    "Track",
    "model_size",
]

T = TypeVar("T")


class _Setting(Generic[T]):
    """A field of the solver's :class:`IKSettings` as an attribute: reading gives the field, assigning replaces
    the settings with a validated copy (ValueError naming the setting, the old settings kept)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, solver: Any, owner: type | None = None) -> T:
        if solver is None:
            return self  # type: ignore[return-value]  # (the class attribute: for documentation tools)
        return getattr(solver._settings, self.name)  # type: ignore[no-any-return]

    def __set__(self, solver: IKSolver, value: T) -> None:
        change: dict[str, Any] = {self.name: value}
        solver.settings = dataclasses.replace(solver._settings, **change)


class IKSolver:
    """Damped-least-squares / pseudoinverse / Jacobian-transpose IK on a kinrig rig's model or on a robot model
    loaded by :func:`kinrig.io.robot_rig.load_robot_rig` (the joints and DOFs the solver sees:
    :mod:`kinrig.core.index`, :attr:`index`; hinges with any axis, slides, balls and a free root).

    ``handles``: joint ids of the index (ints: the site at that joint's body; a rig's joint ``i`` is body
    ``joint_<i>``), joint body names (str), and/or :class:`~kinrig.ik.VertexHandle`\\ s; default: the model's
    IK handles (``index.handles``). The scalar settings — ``method``, ``alpha``,
    ``max_iters``, ``tol``, ``max_substep``, ``posture_weight``, ``error_damping``, ``max_step``, ``max_error``,
    ``orientation_length``, ``orientation_tol`` — are those of :class:`~kinrig.ik.settings.IKSettings` (their
    meaning there; ``None`` for ``alpha``, ``tol``, ``max_error``, ``orientation_length``: scaled to the model's
    size L). They are held as one frozen :attr:`settings` value and can be changed at any time, one
    (``solver.method = "pinv"``, ``solver.tol = …``) or all (``solver.settings = replace(solver.settings, …)``),
    each change checked. ``handle_weights`` (k,): relative importance of each handle (0 ignores one);
    ``orientation_weights`` (k,): the weight of each handle's orientation target; ``stiffness`` and ``pinned``:
    per-DOF stiffness and frozen joints (:mod:`kinrig.ik.joint_step`).

    A step is kept only if it lowers the weighted handle error; otherwise it is undone and retried with more
    damping (Levenberg–Marquardt, :mod:`kinrig.ik.levenberg`), so a solve never ends with a larger error than
    it started with: warm-started frame by frame, the error changes only as much as the targets move, and a
    target out of reach is settled at the closest reachable pose. A solve reports how it ended
    (:attr:`IKResult.status <kinrig.ik.result.IKResult.status>`).
    """

    method = _Setting[str]()
    alpha = _Setting[float]()
    max_iters = _Setting[int]()
    tol = _Setting[float]()
    max_substep = _Setting[float | None]()
    posture_weight = _Setting[float]()
    error_damping = _Setting[float]()
    max_step = _Setting[float]()
    max_error = _Setting[float]()
    orientation_length = _Setting[float]()
    orientation_tol = _Setting[float]()

    def __init__(
        self,
        model: mujoco.MjModel,
        handles: Sequence[Handle | str] | None = None,
        method: str = "dls",
        alpha: float | None = None,
        max_iters: int = 50,
        tol: float | None = None,
        max_substep: float | None = None,
        handle_weights: ArrayLike | None = None,
        posture_weight: float = 0.0,
        *,
        error_damping: float = 0.25,
        max_step: float = 1.0,
        max_error: float | None = None,
        stiffness: ArrayLike | None = None,
        pinned: Iterable[int] = (),
        orientation_weights: ArrayLike | None = None,
        orientation_length: float | None = None,
        orientation_tol: float = TOL_SCALE,
    ) -> None:
        requested = IKSettings(
            method=method,
            alpha=alpha,
            max_iters=max_iters,
            tol=tol,
            max_substep=max_substep,
            posture_weight=posture_weight,
            error_damping=error_damping,
            max_step=max_step,
            max_error=max_error,
            orientation_length=orientation_length,
            orientation_tol=orientation_tol,
        )
        self.model = model
        self.index = model_index(model)
        if handles is None:
            handles = self.index.handles
            if any(h < 0 for h in handles):
                raise ValueError("handles: the model does not list its IK handles; pass handles=[joint ids]")
        chosen = [self._joint_named(h) if isinstance(h, str) else h for h in handles]
        self.handle_set = HandleSet(model, self.index, chosen)
        self.handles = self.handle_set.handles
        self.count = self.handle_set.count
        rest_data = mujoco.MjData(model)  # the one MjData of the set-up; see new_data
        reset_to_rest(model, rest_data)
        self.size = model_size(model, rest_data)
        self.limits = JointLimits(model)
        self.rest = rest_qpos(model)
        #: the body of each joint handle's site (its frame); -1 for vertex handles (no orientation)
        self._frame_bodies = np.array(
            [-1 if isinstance(h, VertexHandle) else int(model.site_bodyid[self.index.site[h]]) for h in self.handles],
            dtype=np.int64,
        )
        #: (k, 4) each handle's world orientation at rest (identity for vertex handles)
        self.rest_orientations = np.where(
            self._frame_bodies[:, None] >= 0, rest_data.xquat[np.maximum(self._frame_bodies, 0)], [1.0, 0, 0, 0]
        )
        self._rest_data: mujoco.MjData | None = rest_data  # handed out by the first new_data()
        self._rows = Rows(model, self.handle_set, self._frame_bodies)
        self._joint_step = JointStep(Coordinates(model), self.limits, self.rest)
        mocap = self.index.mocap if self.index.mocap.size == self.count else None
        self._sequence = Sequencer(
            model, self._rows, self.limits, self.size, mocap, self.rest_orientations, self._start, self._build_piece
        )
        self._rules: dict[tuple[str, int], StepRule] = {}
        self._settings = requested.resolved(self.size)
        self._weights = np.ones(self.count)
        self._orient_weights = np.zeros(self.count)
        self._pinned: frozenset[int] = frozenset()
        self.orientation_weights = orientation_weights  # type: ignore[assignment]
        self.handle_weights = handle_weights  # type: ignore[assignment]
        self._stiffness = dof_stiffness(model, self.index, self.handles, stiffness)
        self.pinned = pinned  # type: ignore[assignment]
        self._apply_settings()

    def _joint_named(self, name: str) -> int:
        try:
            return self.index.joint_of(name)
        except ValueError as err:
            raise ValueError(f"handles: {err}") from None

    @property
    def rig_index(self) -> RigIndex:
        """:attr:`index` as a kinrig rig's :class:`~kinrig.core.naming.RigIndex` (three hinges per joint: Euler
        angles); ValueError on a robot model."""
        if not isinstance(self.index, RigIndex):
            raise ValueError("the model is not a kinrig rig (its joints are not three hinges each)")
        return self.index

    # -- settings ------------------------------------------------------------------------------------------

    @property
    def settings(self) -> IKSettings:
        """The scalar settings, resolved for this model (no ``None`` but ``max_substep``). Assign a new
        :class:`IKSettings` to change several at once; its ``None`` fields are scaled to the model again."""
        return self._settings

    @settings.setter
    def settings(self, value: IKSettings) -> None:
        if not isinstance(value, IKSettings):
            raise ValueError(f"settings must be an IKSettings, got {type(value).__name__}")
        self._settings = value.resolved(self.size)
        self._apply_settings()

    def _apply_settings(self) -> None:
        settings = self._settings
        assert settings.orientation_length is not None
        self._rows.length = settings.orientation_length
        self._joint_step.posture, self._joint_step.max_step = settings.posture_weight, settings.max_step
        self._sequence.settings = settings
        self._set_rule()

    def _set_rule(self) -> None:
        """The step rule for the method and the number of rows (made once per pair); the next solve is fresh."""
        key = (self._settings.method, self._rows.rows)
        if key not in self._rules:
            self._rules[key] = make_rule(key[0], key[1], self.model.nv)
        self._joint_step.set_rule(self._rules[key])
        self._sequence.forget()

    def _build_piece(self) -> PieceSolver:
        return piece_solver(self.model, self._settings, self.size, self._rows, self._joint_step, self.limits)

    @property
    def stiffness(self) -> FloatArray:
        """Per-DOF stiffness K (nv,) of the step (:mod:`kinrig.ik.joint_step`), a copy. Set it to an (nv,)
        array (per DOF), an (n,) array (per joint of the index, for all its DOFs), a number, or None: the model's
        own (:func:`kinrig.ik.stiffness.model_stiffness`: its ``kinrig_stiffness`` numeric, else the default
        rule from the handles). Positive and finite; pinning (infinite stiffness) is :attr:`pinned`."""
        return self._stiffness.copy()

    @stiffness.setter
    def stiffness(self, value: ArrayLike | None) -> None:
        self._stiffness = dof_stiffness(self.model, self.index, self.handles, value)
        self._update_scale()

    @property
    def pinned(self) -> frozenset[int]:
        """Joint ids (of :attr:`index`) whose DOFs are frozen (stiffness ∞): no solve moves them. Assign any iterable of
        joint ids, or use :meth:`pin` / :meth:`unpin`; takes effect at the next solve, no rebuild."""
        return self._pinned

    @pinned.setter
    def pinned(self, joints: Iterable[int]) -> None:
        chosen = frozenset(int(j) for j in joints)
        outside = sorted(j for j in chosen if not 0 <= j < self.index.num_joints)
        if outside:
            raise ValueError(f"pinned: joint {outside[0]} is outside 0..{self.index.num_joints - 1}")
        self._pinned = chosen
        self._update_scale()

    def pin(self, joint: int, pinned: bool = True) -> None:
        """Pin (or with ``pinned=False`` unpin) rig joint ``joint``."""
        self.pinned = self._pinned | {joint} if pinned else self._pinned - {joint}

    def unpin(self, joint: int) -> None:
        self.pin(joint, False)

    def _update_scale(self) -> None:
        frozen = np.array(sorted(self._pinned), dtype=np.int64)
        self._joint_step.set_stiffness(self._stiffness, self.index.dofs(frozen))
        self._sequence.forget()

    @property
    def _scaled(self) -> bool:
        """The stiffness scaling is in use (some DOF's stiffness ≠ 1, or a pin)."""
        return self._joint_step.scaled

    @property
    def handle_weights(self) -> FloatArray:
        return self._weights.copy()

    @handle_weights.setter
    def handle_weights(self, value: ArrayLike | None) -> None:
        weights = np.ones(self.count) if value is None else np.array(value, dtype=np.float64)
        if weights.shape != (self.count,):
            raise ValueError(f"handle_weights must have shape ({self.count},), got {weights.shape}")
        if not np.isfinite(weights).all() or (weights < 0).any():
            raise ValueError(f"handle_weights must be finite and non-negative, got {weights.tolist()}")
        if not (weights > 0).any() and not (self._orient_weights > 0).any():
            raise ValueError("handle_weights: all 0 and no orientation target: nothing to solve for")
        self._weights = weights
        self._update_rows()

    @property
    def orientation_weights(self) -> FloatArray:
        """(k,) weight of each handle's orientation target (0: position only; the default is the model's
        ``kinrig_orient`` handles at weight 1). One radian of orientation error weighs as much as
        ``orientation_length`` (default: the model's size L) of position error, times this weight. Set it at
        any time, e.g. ``w = solver.orientation_weights; w[h] = 1.0; solver.orientation_weights = w``, or with
        :meth:`set_orientation`; vertex handles have no orientation."""
        return self._orient_weights.copy()

    @orientation_weights.setter
    def orientation_weights(self, value: ArrayLike | None) -> None:
        if value is None:
            marked = set(self.index.orient)
            value = [1.0 if not isinstance(h, VertexHandle) and h in marked else 0.0 for h in self.handles]
        weights = np.array(value, dtype=np.float64)
        if weights.shape != (self.count,):
            raise ValueError(f"orientation_weights must have shape ({self.count},), got {weights.shape}")
        if not np.isfinite(weights).all() or (weights < 0).any():
            raise ValueError(f"orientation_weights must be finite and non-negative, got {weights.tolist()}")
        if (weights[self._frame_bodies < 0] > 0).any():
            raise ValueError("orientation_weights: a vertex handle has no orientation")
        if not (weights > 0).any() and not (self._weights > 0).any():
            raise ValueError("orientation_weights: all 0 and every handle weight 0: nothing to solve for")
        self._orient_weights = weights
        self._update_rows()

    def set_orientation(self, handle: int, weight: float = 1.0) -> None:
        """Give handle number ``handle`` (its index in :attr:`handles`) an orientation target of ``weight``
        (0 turns it off); the next solve uses it, the solver is not rebuilt."""
        weights = self._orient_weights.copy()
        weights[handle] = weight
        self.orientation_weights = weights

    def _update_rows(self) -> None:
        self._rows.set_weights(self._weights, self._orient_weights)
        self._set_rule()  # (a rule sized for the rows, if their number changed)

    # -- solving -------------------------------------------------------------------------------------------

    def new_data(self) -> mujoco.MjData:
        """An ``MjData`` of the model in the rest pose, kinematics run. The first call hands over the one the
        solver made for its set-up (so a caller that needs one data pays for one)."""
        data = self._rest_data
        if data is None:
            data = mujoco.MjData(self.model)
            reset_to_rest(self.model, data)
        else:
            self._rest_data = None
        return data

    def positions(self, data: mujoco.MjData) -> FloatArray:
        """(k, 3) world positions of the handles at ``data``'s pose (runs ``mj_kinematics``)."""
        self._sequence.check_data(data)
        mujoco.mj_kinematics(self.model, data)
        out = np.empty((self.count, 3))
        self.handle_set.positions(data, out)
        return out

    def orientations(self, data: mujoco.MjData) -> FloatArray:
        """(k, 4) world orientations (w, x, y, z) of the handles' frames at ``data``'s pose (runs
        ``mj_kinematics``; identity for vertex handles). A viewer that turns a handle's orientation on starts
        its target here: ``data.mocap_quat[index.mocap[h]] = solver.orientations(data)[h]``."""
        self._sequence.check_data(data)
        mujoco.mj_kinematics(self.model, data)
        return np.where(self._frame_bodies[:, None] >= 0, data.xquat[np.maximum(self._frame_bodies, 0)], [1.0, 0, 0, 0])

    def _start(self, data: mujoco.MjData) -> tuple[FloatArray, FloatArray]:
        """Where a fresh sub-stepped solve starts: the handles' positions and the oriented ones' orientations."""
        return self.positions(data), self.orientations(data)[self._rows.oriented]

    def solve(
        self, data: mujoco.MjData, targets: ArrayLike | None = None, orientations: ArrayLike | None = None
    ) -> IKResult:
        """Move ``data.qpos`` so the handles reach ``targets`` (k, 3); warm-started from the current pose.

        ``targets`` default to the model's mocap targets (``data.mocap_pos`` of ``target_<k>``).
        ``orientations`` (k, 4): target orientations as unit quaternions (w, x, y, z) in world coordinates,
        used for the handles with an orientation weight (other rows are ignored); default: each handle's
        rest orientation (:attr:`rest_orientations`). On return ``data`` holds the final pose with
        ``mj_kinematics`` run on it; the result says how the solve ended (:class:`~kinrig.ik.result.Status`).
        Sub-steps, warm starts and held targets: :mod:`kinrig.ik.sequence`.
        """
        return self._sequence.solve(data, targets, orientations)

    def follow(
        self,
        data: mujoco.MjData,
        targets: ArrayLike,
        orientations: ArrayLike | None = None,
        max_change: ArrayLike | float | None = None,
    ) -> Track:
        """Solve a sequence of targets (F, k, 3) frame by frame, each frame warm-started from the last: the
        poses of ``for t in targets: solve(data, t)`` with ``max_substep`` None (a frame's solve takes no
        sub-steps), without a solve's per-call checks and bookkeeping. ``orientations`` (F, k, 4): per-frame
        target orientations (default: the rest orientations).

        ``max_change`` (radians; a number or (F,) per frame; None or inf: no cap): no DOF moves further than
        that from the previous frame's pose (``data``'s pose on entry for the first frame). A frame whose solve
        would move one further is moved only part of the way, θ ← θ_prev ⊕ (c / max|Δθ|)·Δθ (⊕: + on hinges and
        slides, :mod:`kinrig.ik.coordinates`; a pose between
        two poses inside the joint ranges, so inside them too; c < 0 counts as 0), and is marked capped (status
        ``CHANGE_CAPPED``) and not converged; the next frames go on from there. On return ``data`` holds the
        last frame's pose with its kinematics run, and the next :meth:`solve` is warm-started from it."""
        return self._sequence.follow(data, targets, orientations, max_change)
