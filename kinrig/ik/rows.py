"""The stacked rows of the IK system: the residual r and its Jacobian J for every handle target.

For k handles, o of them with an orientation weight, there are m = 3(k + o) rows:

- **positions** (3 per handle, rows 3h … 3h+2): r_h = t_h − p_h, the target minus the handle's world position
  (model units), with the handle Jacobian ∂p_h/∂θ (:mod:`kinrig.ik.handles`);
- **orientations** (3 per oriented handle, after all position rows): ℓ · v with v = R_tᵀ e, where
  e = log(q_t ⊗ q̄_h) is the rotation vector still to turn from the handle's frame q_h to its target q_t
  (:mod:`kinrig.ik.frames`), and ℓ = ``orientation_length`` makes radians lengths. Their Jacobian is ℓ R_tᵀ J_r
  (J_r: ``mj_jacSite``'s rotational Jacobian, world). Written in the target's frame R_t (fixed for a piece)
  the system is that of ℓ·e and ℓ·J_r with those rows turned, which changes no norm and no step (JᵀJ, Jᵀr and
  the dual step are unchanged) and is cheaper: v is MuJoCo's ``mju_subQuat(v, q_t, q_h)`` (q_h ⊗ exp(v) = q_t)
  straight from ``xquat``, because q_e = q_h exp(v) q̄_h = q_t exp(v) q̄_t gives e = R_h v = R_t v.

The weights W = diag(w_h three times each, then the orientation weights w_o three times each) enter as
r_w = W^½ r and J_w = W^½ J (``row_scale`` = the diagonal of W^½); the weighted error Σ w‖r‖² is the
solver's merit. A handle with position weight 0 does not count towards convergence.

Every buffer is preallocated and rebuilt only when the set of oriented handles changes; the hot functions
(:meth:`Rows.measurer`, :meth:`Rows.jacobian_filler`) are closures over those buffers, so an iteration
allocates nothing.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.ik.handles import HandleSet

#: fills the residual at ``data``'s kinematics for a flat goal (3k,): see :meth:`Rows.measurer`
Measure = Callable[[FloatArray], None]
#: fills J (unweighted) at ``data``'s kinematics after ``mj_comPos``: see :meth:`Rows.jacobian_filler`
FillJacobian = Callable[[mujoco.MjData], None]


@functools.cache
def _ball_joints(count: int) -> mujoco.MjModel:
    """A model of ``count`` bodies on ball joints: its ``mj_differentiatePos(v, 1, q₁, q₂)`` is
    ``mju_subQuat(v_i, q₂_i, q₁_i)`` for every joint i (q₁_i ⊗ exp(v_i) = q₂_i; both normalised first)."""
    body = '<body><joint type="ball"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>'
    return mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{body * count}</worldbody></mujoco>")


class Rows:
    """The residual and Jacobian buffers of ``handle_set``'s handles; ``frame_bodies`` (k,): the body whose
    frame each handle turns with (-1 for vertex handles, which have no orientation)."""

    def __init__(self, model: mujoco.MjModel, handle_set: HandleSet, frame_bodies: IntArray) -> None:
        self.model = model
        self.handle_set = handle_set
        self.count = handle_set.count
        self.frame_bodies = frame_bodies
        #: ℓ, the length one radian of orientation error counts as (the solver sets it from its settings)
        self.length = 1.0
        self.rows = 0
        self.oriented: IntArray = np.zeros(0, dtype=np.int64)
        self.position = np.zeros((self.count, 3))  # the handles' positions p
        self.position_flat = self.position.reshape(-1)

    def set_weights(self, weights: FloatArray, orientation_weights: FloatArray) -> bool:
        """Position weights w_h (k,) and orientation weights w_o (k,), both checked by the caller; True when
        the number of rows or the oriented handles changed (the buffers were rebuilt)."""
        oriented = np.flatnonzero(orientation_weights > 0)
        rebuilt = self.rows != 3 * (self.count + oriented.size) or not np.array_equal(oriented, self.oriented)
        if rebuilt:
            self._build(oriented)
        self.row_scale = np.concatenate(
            [np.repeat(np.sqrt(weights), 3), np.repeat(np.sqrt(orientation_weights[oriented]), 3)]
        )
        self.uniform = bool((self.row_scale == 1.0).all())
        self.counted = weights > 0  # handles that must reach their targets to converge
        self.all_counted = bool(self.counted.all())
        self.all_oriented = oriented.size == self.count
        self.targeted = self.counted | (orientation_weights > 0)  # handles with a target of some kind
        self.several = int(self.targeted.sum()) > 1
        return rebuilt

    def _build(self, oriented: IntArray) -> None:
        count, cols = self.count, self.model.nv
        rows = 3 * (count + oriented.size)
        self.rows, self.oriented = rows, oriented
        self.residual = np.zeros(rows)  # every row: position (length), then ℓ · rotation vector
        self.error = self.residual[: 3 * count].reshape(count, 3)  # the position rows, per handle
        self.positions = self.residual[: 3 * count]  # the position rows, flat
        self.triples = self.residual.reshape(-1, 3)  # (position, then orientation) row triples
        self.rot_error = self.residual[3 * count :].reshape(oriented.size, 3)
        self.weighted = np.zeros(rows)  # W^½ r
        self.jac = np.zeros((rows, cols))
        self.jac_rows = self.handle_set.jacobian_rows(self.jac[: 3 * count])
        #: J_r of each oriented handle as mj_jacSite gives it (world); its rows are ℓ R_tᵀ J_r
        self.jacr = np.zeros((oriented.size, 3, cols))
        self.jacr_rows = list(self.jacr)
        self.jac_turn = self.jac[3 * count :].reshape(oriented.size, 3, cols)
        jacr = dict(zip(oriented.tolist(), self.jacr_rows, strict=True))
        #: (position block, orientation block or None, site) per joint handle, for the inlined mj_jacSite calls
        blocks = zip(self.jac_rows, self.handle_set.sites, strict=True)
        self.jac_site_blocks = (
            [(b, jacr.get(h), s) for h, (b, s) in enumerate(blocks)] if self.handle_set.only_joints else []
        )
        self.orient_bodies = self.frame_bodies[oriented]
        self.turns = _ball_joints(oriented.size)
        #: the target orientations q_t are the ball joints' qpos, so mj_kinematics gives R_t (the bodies' xmat);
        #: no MjData without orientation rows (one is costly to make)
        self.turn_data = mujoco.MjData(self.turns) if oriented.size else None
        if self.turn_data is not None:
            self.goal_quats = self.turn_data.qpos.reshape(oriented.size, 4)
            self.goal_transposed = self.turn_data.xmat[1:].reshape(oriented.size, 3, 3).transpose(0, 2, 1)
        else:
            self.goal_quats, self.goal_transposed = np.zeros((0, 4)), np.zeros((0, 3, 3))
        self.goal_frames = np.zeros((oriented.size, 3, 3))  # ℓ R_tᵀ, for the whole piece
        self.frame_quats = np.zeros((oriented.size, 4))  # the handles' frames q_h, gathered from xquat
        self.frame_flat, self.goal_flat = self.frame_quats.reshape(-1), self.goal_quats.reshape(-1)
        self.turn_rows = self.rot_error.reshape(-1)  # a view: the orientation rows, flat

    # -- filling the rows ----------------------------------------------------------------------------------

    def set_goal_quats(self, quats: FloatArray) -> None:
        """The piece's target orientations q_t (o, 4), and ℓ R_tᵀ (the rotation of the orientation rows)."""
        if self.turn_data is None:
            return  # no orientation rows
        np.copyto(self.goal_quats, quats)
        mujoco.mj_kinematics(self.turns, self.turn_data)  # R_t of every target in one call
        np.multiply(self.goal_transposed, self.length, out=self.goal_frames)

    def orientation_rows(self, data: mujoco.MjData) -> None:
        """ℓ · v for each oriented handle into the orientation rows: all handles in one call, since
        ``mj_differentiatePos`` on a model of one ball joint per handle (:func:`_ball_joints`) is
        ``mju_subQuat`` for each, divided by its time step (1/ℓ here: the division does the scaling)."""
        data.xquat.take(self.orient_bodies, axis=0, out=self.frame_quats)
        mujoco.mj_differentiatePos(self.turns, self.turn_rows, 1.0 / self.length, self.frame_flat, self.goal_flat)

    def measurer(self, data: mujoco.MjData) -> Measure:
        """``measure(goal_flat)``: the rows r at ``data``'s kinematics (``mj_kinematics`` run), goal (3k,) flat.
        Joint handles only: one fancy-indexed subtraction from ``site_xpos`` (its flat view, made here once)."""
        positions, oriented = self.positions, self.oriented.size > 0
        orientation_rows, subtract = self.orientation_rows, np.subtract
        if self.handle_set.only_joints:
            site_coords, sites = data.site_xpos.reshape(-1), self.handle_set.site_coordinates

            def measure(goal_flat: FloatArray) -> None:
                subtract(goal_flat, site_coords[sites], out=positions)
                if oriented:
                    orientation_rows(data)

        else:
            handle_positions, position, position_flat = self.handle_set.positions, self.position, self.position_flat

            def measure(goal_flat: FloatArray) -> None:
                handle_positions(data, position)
                subtract(goal_flat, position_flat, out=positions)
                if oriented:
                    orientation_rows(data)

        return measure

    def evaluate(self, data: mujoco.MjData, goal: FloatArray) -> None:
        """``mj_kinematics`` and the rows at the pose in ``data`` (goal (k, 3))."""
        mujoco.mj_kinematics(self.model, data)
        self.handle_set.positions(data, self.position)
        np.subtract(goal, self.position, out=self.error)
        if self.oriented.size:
            self.orientation_rows(data)

    def jacobian_filler(self) -> FillJacobian:
        """``fill(data)``: the unweighted J into :attr:`jac` at ``data``'s pose (``mj_kinematics`` and
        ``mj_comPos`` run), the orientation rows turned into the target's frame, ℓ R_tᵀ J_r."""
        model, handle_set, oriented = self.model, self.handle_set, self.oriented.size > 0
        jac_site, matmul = mujoco.mj_jacSite, np.matmul
        goal_frames, jacr, jac_turn = self.goal_frames, self.jacr, self.jac_turn
        if handle_set.only_joints:
            blocks = self.jac_site_blocks

            def fill(data: mujoco.MjData) -> None:
                for block, turning, site in blocks:
                    jac_site(model, data, block, turning, site)
                if oriented:
                    matmul(goal_frames, jacr, out=jac_turn)

        else:
            jac_rows, jacr_rows = self.jac_rows, self.jacr_rows
            oriented_sites = [handle_set.sites[handle_set.joint_rows.index(h)] for h in self.oriented.tolist()]

            def fill(data: mujoco.MjData) -> None:
                handle_set.jacobian(data, jac_rows, same_pose=True)
                for turning, site in zip(jacr_rows, oriented_sites, strict=True):
                    jac_site(model, data, None, turning, site)
                if oriented:
                    matmul(goal_frames, jacr, out=jac_turn)

        return fill

    # -- reading the rows ------------------------------------------------------------------------------------

    def position_merit(self) -> float:
        """Σ w_h‖t_h − p_h‖², the position rows' part of the weighted error (after :attr:`weighted` is set)."""
        rows = self.weighted[: 3 * self.count]
        return float(rows @ rows)

    def all_within(self, tol2: float, turn2: float = math.inf) -> bool:
        """Every counted handle within √tol2 of its target and every orientation row triple within √turn2."""
        per_handle = (self.error * self.error).sum(axis=1)
        if not (per_handle[self.counted] <= tol2).all():
            return False
        return bool(((self.rot_error * self.rot_error).sum(axis=1) <= turn2).all())

    def all_moved(self, tol2: float, turn2: float) -> bool:
        """Every handle that has a target (a weight, or an orientation weight) is out of tolerance, and there
        are at least two: no handle is held."""
        if not self.several:
            return False
        lengths = np.hypot.reduce(self.error, axis=1)
        if self.all_counted and float(np.minimum.reduce(lengths)) ** 2 > tol2:
            return True  # the common case: every position out of tolerance
        out = lengths * lengths > tol2
        out &= self.counted
        if self.oriented.size:
            out[self.oriented] |= (self.rot_error * self.rot_error).sum(axis=1) > turn2
        return bool(out[self.targeted].all())

    def distances(self) -> tuple[FloatArray, FloatArray]:
        """(each handle's distance to its target (k,), each angle to its orientation target (k,), 0 where none)."""
        norms = np.hypot.reduce(self.triples, axis=1)  # each row triple's length, one call
        oriented = self.oriented
        if not oriented.size:
            return norms, np.zeros(self.count)
        errors = norms[: self.count]
        if self.all_oriented:
            angles = norms[self.count :]
            angles /= self.length
        else:
            angles = np.zeros(self.count)
            angles[oriented] = norms[self.count :] / self.length
        return errors, angles
