"""The IK solver: handle targets (world positions, optionally orientations) → joint angles, in place on
``data.qpos``.

Each iteration runs ``mj_kinematics`` (handle positions p), stops when every handle is within ``tol`` of its
target, else runs ``mj_comPos`` and takes the handle Jacobians J (3k × nv, :mod:`kinrig.ik.handles`) and
steps θ ← θ + Δθ by the chosen rule (:mod:`kinrig.ik.steps`) on the weighted error

    r = W^½ (t − p),    J_w = W^½ J,    W = diag(w_h, three times each),

**Orientation targets** add three rows per handle with an orientation weight w_o: ℓ·e with e = log(R_t R_hᵀ)
the rotation vector still to turn (:mod:`kinrig.ik.frames`), Jacobian ℓ·J_r (``mj_jacSite``'s ``jacr``) and
weight w_o — computed in the target's frame, ℓ R_tᵀe and ℓ R_tᵀJ_r, which is the same system with those rows
turned (no norm or step changes) and cheaper (see ``_orientation_rows``); ℓ = ``orientation_length``
(default L) makes radians lengths, and such a handle has converged when its angle is within
``orientation_tol`` too. Everything below applies to the stacked rows unchanged, except
that the error-dependent damping β_e‖r‖² counts the orientation rows at ``ORIENTATION_DAMPING`` (1/16) of
their share, as if ℓ were L/4 there: with ℓ = L a radian left to turn damped like a whole character's size
of distance, which held back the first steps of a whole-body frame pose (measured on the benchmark's frame
cases: the armadillo's 50 take 4.26 iterations on average instead of 4.94, the critter's a median of 5
instead of 7; counted at 0, 4.24 and 5 too).

with the damping (``dls``)

    λ = α + β_e · ‖r‖²

— α the course's Tikhonov constant (radians: (length/rad)²) and β_e ``error_damping``. The error-dependent
part (Sugihara's Levenberg–Marquardt rule) damps hard far from the solution, where the linearisation is poor
and a target may be out of reach (bounded steps), and vanishes near it, where the step becomes Gauss–Newton
and converges quadratically: this is what makes the solver need few iterations.

**Posture.** With ``posture_weight`` β_p > 0 the step also pulls towards the rest pose θ_r, inside the null
space of the handle task only (it does not fight the handles)::

    m = β_p (θ_r − θ),    Δθ = m + rule(J_w, r − J_w m)

(for ``pinv`` exactly m + J⁺(r − J m) = J⁺ r + (I − J⁺J) m).

**Monotone steps (why the solver cannot jitter).** A step is kept only if it lowers the weighted error
Σ w_h‖t_h − p_h‖² (Levenberg–Marquardt's acceptance test). A rejected step is undone and retried with the
damping boosted, λ = μ · max(α + β_e‖r‖², λ₀) (λ₀ = ``ALPHA_SCALE`` · L², so also an undamped α = β_e = 0
gets damped), μ ← 4μ; an accepted one lowers μ ← max(1, μ/3); μ = 1 (the plain rule above) at the start of
each solve. Boosting λ only shortens the step along the weak directions (singular values σ ≪ √λ) — the
ones whose linearisation failed — and keeps the Gauss–Newton step along the others, so the handles that
can reach their targets still converge quickly. ``pinv`` and ``transpose`` have no damping: their (capped) step is
shortened to 1/μ instead. Every rule gives a descent direction (dls: d/ds ½‖r − s JΔθ‖² =
−rᵀJJᵀ(JJᵀ + λI)⁻¹r ≤ 0; pinv: −rᵀJJ⁺r; transpose: −γ‖Jᵀr‖²), so some μ always lowers the error, and a
solve ends within ``tol``, after ``max_iters`` (rejected steps count), or when μ passes ``MAX_BOOST``: at a
stationary point of the error, the closest reachable pose. The error at the end of a solve is never above
the error at its start, so between warm-started frames it can grow only by as much as the targets moved.

Why this is needed: without the test a target out of reach (a straight finger asked to stretch) made DLS
cycle. The damped step along a nearly singular direction (a singular value σ ≈ √λ gives the longest step,
‖r‖ / 2√λ) overshoots where the linearisation is poor, the next step swings back, and a warm-started frame
stopped after ``max_iters`` at an arbitrary point of that cycle, so every handle's error — also on targets
that never moved, through the shared palm — jumped between frames. The damping itself was not wrongly
scaled: α ∝ L² and β_e‖r‖² are both in length², so the solver behaves the same at any model scale.

**Stiffness and pinning.** With a per-DOF stiffness K = diag(k) (:mod:`kinrig.ik.stiffness`: where it comes
from, and the default rule) the damped step is ``(JᵀJ + λK) Δθ = Jᵀr``. It is solved by substitution: with
S = K^-½, J̃ = J S and Δθ = S Δφ it becomes the plain rule on J̃, ``(J̃ᵀJ̃ + λI) Δφ = J̃ᵀr`` — so the dual form
is ``Δθ = K⁻¹Jᵀ(JK⁻¹Jᵀ + λI)⁻¹ r`` — and ``pinv`` and ``transpose`` take the same weighting: pinv gives the
step of least Σ k_d Δθ_d² that solves JΔθ = r, transpose Δθ = γ K⁻¹Jᵀr. A pinned DOF has s = 0 (k = ∞): its
column is 0, its step 0, and the posture pull leaves it alone, so it never moves. K = I skips the scaling
entirely: the solver is then exactly the one without stiffness.
Stiffness is a preference, not a constraint. It keeps the joints that carry *held* handles still, so a solve
in which no handle is held — at least two handles have targets and every one of them starts out of
tolerance, for example every target moved with the whole body — runs with K = I from its first step (pins
stay). Otherwise, when a step with it keeps more than ``RELAX_RATIO`` (¼) of the error — the light joints
cannot do the move alone — the rest of the solve runs with K = I. A one-limb drag (the other handles held)
converges on the first steps and never relaxes. The benchmark's random whole-body poses, which only
relaxed after a step or two of the light joints, took 5.06 iterations on average on the armadillo and
5.78 on the critter that way and take 4.2 and 4.46 relaxed from the start (K = I: 4.2 and 4.46 too).
The switch is per solve, so a path on which only some handles move but that needs the stiff joints every
frame alternates between stiff and relaxed frames, and its angles are less smooth than with K = I (the
errors stay smooth).
A step that is rejected is retried without the posture pull (a plain descent step, which a large enough
damping always makes acceptable; the pull alone can raise the error forever when the stiff joints cannot
undo it).

**Holding still.** A solve *holds* when it gets the same targets as the last solve, from the pose that solve
left (the viewer's case while nothing is dragged). Then it takes no sub-steps, and a step must lower the
weighted error norm by at least ``STALL`` · tol (5 % of the tolerance) to be kept; a smaller gain is undone and
ends the solve. The acceptance test above makes the error monotone, but monotone is not still: with a target
out of reach the closest poses form a flat valley (the dragon's root can turn a little further, forever
gaining 1e-5 of its size), and the held solve walked it by up to 1e-2 rad per frame; sub-steps that restarted
from the handles back out to the unchanged targets dragged the pose through a different valley each frame.
This stopping rule was chosen over a joint-motion cost (which would bias every pose, also the reachable ones,
and slow the drags) and over freezing a solve's result (stale as soon as a setting or the pose changes): it
changes nothing for moving targets, it is deterministic (a held pose that refused a step refuses it again,
so it stays exactly still), and it never stops a useful step — a Gauss–Newton step near a reachable target
gains about the whole remaining error, more than tol. Measured with the viewer's settings on the armadillo,
hand, dragon and critter, targets held up to 3 sizes out of reach: still (≤ 1e-6 rad per solve) after at
most 16 solves (tests/test_ik_hold.py: after 30).

**Warm starts.** A solve that starts from the pose the last solve left, in the same ``MjData``, with its
bodies' ``xpos`` and ``xquat`` still as that solve left them, skips the clip into the joint ranges (that pose
is inside them) and the first ``mj_kinematics`` (the data holds that pose's kinematics: ``mj_kinematics`` reads
nothing but qpos and the mocap targets, and its other outputs follow from the bodies' frames); if such a solve
ends without a step, ``mj_kinematics`` runs once at its end, so moved mocap targets are drawn where they are.
This saves ~2.5 µs of a retargeting frame's ~40 µs of IK (one step a frame on the armadillo).

**Bounded steps.** The position rows of the error are shortened to r ← r · min(1, E/‖r‖) (E =
``max_error``, default the model size L; ‖r‖ weighted) — the same stationary points, but a target far out
of reach pulls no harder than one at distance E. The orientation rows are bounded by π ℓ each on their own
and are not shortened: shortened with the positions, a whole-body frame pose (‖ℓe‖ ≈ 2L from its turns
alone) took 5.16 iterations instead of 4.26 on the armadillo (K = I, the benchmark's frame cases).
‖Δθ‖₂ is capped at ``max_step`` radians, and a non-finite step is never applied, so qpos stays finite
for any target. **Joint limits**: see :mod:`kinrig.ik.limits`. **Sub-steps**: see
:mod:`kinrig.ik.substeps`; the first piece that does not converge ends the sub-stepping (the later pieces
are out of reach too) and the rest of the move is solved in one piece.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.naming import RigIndex
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.ik.frames import angle_between, slerp, unit_quaternions
from kinrig.ik.handles import Handle, HandleSet, VertexHandle
from kinrig.ik.limits import HOLD_ROUNDS, JointLimits
from kinrig.ik.steps import METHODS, DampedLeastSquares, StepRule, make_rule
from kinrig.ik.stiffness import dof_stiffness
from kinrig.ik.substeps import longest_move, substep_fractions

#: α = ALPHA_SCALE · L² and tol = TOL_SCALE · L by default, L the model's size (bounding-box diagonal)
ALPHA_SCALE = 1e-5
TOL_SCALE = 1e-4
#: sub-steps cover the first SUBSTEP_REACH · L of a move (see kinrig.ik.substeps)
SUBSTEP_REACH = 2.0
#: the damping boost μ: × BOOST_UP on a rejected step, × BOOST_DOWN (down to 1) on an accepted one; a solve
#: whose μ passes MAX_BOOST without lowering the error has settled (a stationary point of the error)
BOOST_UP, BOOST_DOWN, MAX_BOOST = 4.0, 1.0 / 3.0, 4.0**10
#: a step that keeps more than RELAX_RATIO of the weighted error relaxes the stiffness to 1 for the rest of the
#: solve (see "Stiffness and pinning")
RELAX_RATIO = 0.25
#: the orientation rows' share of the error-dependent damping β_e‖r‖² is counted at this fraction (see
#: "Orientation targets")
ORIENTATION_DAMPING = 1.0 / 16.0
#: held targets: a step must lower the weighted error norm by STALL · tol to be kept (see "Holding still")
STALL = 0.05
#: assignment of internal state without IKSolver.__setattr__'s Python-level call (hot paths)
_set = object.__setattr__
#: the (0, 4) target quaternions of a solve without orientation targets
_NO_QUATS = np.zeros((0, 4))


@dataclass(slots=True)
class IKResult:
    """What a solve did: steps taken (all sub-steps together), the final distance of each handle to its
    target (k,) in model units, whether every weighted handle ended within ``tol`` (and every orientation
    within ``orientation_tol``), and the final angle to each orientation target (k,) in radians (0 for
    handles without one)."""

    iterations: int
    errors: FloatArray
    converged: bool
    orientation_errors: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass(slots=True)
class Track:
    """What :meth:`IKSolver.follow` did, per frame: the poses (F, nq), each handle's distance to its target
    (F, k) in model units, whether every handle ended within tolerance (F,), whether the frame was capped by
    ``max_change`` (F,), the steps taken (F,) and the angle to each orientation target (F, k) in radians."""

    poses: FloatArray
    errors: FloatArray
    converged: NDArray[np.bool_]
    capped: NDArray[np.bool_]
    iterations: IntArray
    orientation_errors: FloatArray


@functools.cache
def _ball_joints(count: int) -> mujoco.MjModel:
    """A model of ``count`` bodies on ball joints: its ``mj_differentiatePos(v, 1, q₁, q₂)`` is
    ``mju_subQuat(v_i, q₂_i, q₁_i)`` for every joint i (q₁_i ⊗ exp(v_i) = q₂_i; both normalised first)."""
    body = '<body><joint type="ball"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>'
    return mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{body * count}</worldbody></mujoco>")


def model_size(model: mujoco.MjModel, rest_data: mujoco.MjData | None = None) -> float:
    """Bounding-box diagonal of the rest pose: joint bodies, sites and (if any) the skin mesh's vertices.
    ``rest_data``: an ``MjData`` of ``model`` in the rest pose with its kinematics run, if the caller has one
    (else one is made: ~0.4 ms)."""
    data = rest_data
    if data is None:
        data = mujoco.MjData(model)
        reset_to_rest(model, data)
    points = [data.xpos[1:], data.site_xpos]
    for geom in range(model.ngeom):
        mesh = model.geom_dataid[geom]
        if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH and mesh >= 0:
            start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            local = model.mesh_vert[start : start + count].astype(np.float64)
            points.append(local @ data.geom_xmat[geom].reshape(3, 3).T + data.geom_xpos[geom])
    stacked = np.vstack(points)
    size = float(np.linalg.norm(stacked.max(axis=0) - stacked.min(axis=0)))
    return size if size > 0 else 1.0


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be a {kind} finite number, got {value!r}")
    return number


def _count(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


#: Settings checked on every assignment, also after construction (the viewer changes them at run time).
_SETTINGS: dict[str, Callable[[str, Any], Any]] = {
    "alpha": lambda name, v: _positive(name, v, allow_zero=True),
    "tol": _positive,
    "max_iters": _count,
    "max_substep": lambda name, v: None if v is None else _positive(name, v),
    "error_damping": lambda name, v: _positive(name, v, allow_zero=True),
    "max_step": _positive,
    "max_error": _positive,
    "orientation_tol": _positive,
}


class IKSolver:
    """Damped-least-squares / pseudoinverse / Jacobian-transpose IK on a kinrig MJCF model.

    ``handles``: rig joint ids (ints: the site ``joint_<i>``) and/or :class:`~kinrig.ik.VertexHandle`\\ s;
    default: the model's IK handles (``RigIndex.handles``). ``method``: ``"dls"`` (default), ``"pinv"`` or
    ``"transpose"``, switchable at any time (``solver.method = "pinv"``). ``alpha``: the Tikhonov damping α in
    radians, i.e. in (model length / radian)² (the course's α, in degrees, is α·(180/π)² here); default
    1e-5·L², L the model's bounding-box diagonal. ``max_iters``: steps per solve (per sub-step).
    ``tol``: a handle has converged within this distance (model units; default 1e-4·L). ``max_substep``:
    split a target move into pieces no longer than this (model units); None: no splitting.
    ``handle_weights`` (k,): relative importance of each handle (0 ignores one). ``posture_weight`` in
    [0, 1]: fraction of the distance to the rest pose removed per step, in the handles' null space.
    ``error_damping``: β_e of the adaptive damping λ = α + β_e‖r‖² (0: the course's fixed α).
    ``max_step``: cap on ‖Δθ‖₂ per step, radians. ``max_error``: the stacked position error is shortened to
    this length (model units, default L) before a step (orientation rows are not), so a target thrown far
    out of reach pulls as hard as one at distance L — with the adaptive damping it would otherwise pull ever
    more weakly.

    A step is kept only if it lowers the weighted handle error; otherwise it is undone and retried with more
    damping (Levenberg–Marquardt, see the module docstring), so a solve never ends with a larger error than
    it started with: warm-started frame by frame, the error changes only as much as the targets move, and a
    target out of reach is settled at the closest reachable pose instead of being chased back and forth.
    Rejected steps count as iterations.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        handles: Sequence[Handle] | None = None,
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
        kinds = set(model.jnt_type.tolist())
        if not kinds <= {int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)}:
            raise ValueError("model: IKSolver supports hinge and slide joints only (kinrig models have hinges)")
        self.model = model
        self.index = RigIndex.from_model(model)
        if handles is None:
            handles = self.index.handles
            if any(h < 0 for h in handles):
                raise ValueError("handles: the model does not list its IK handles; pass handles=[joint ids]")
        self.handle_set = HandleSet(model, self.index, list(handles))
        self.handles = self.handle_set.handles
        self.count = self.handle_set.count
        rest_data = mujoco.MjData(model)  # the one MjData of the set-up (each costs ~0.4 ms); see new_data
        reset_to_rest(model, rest_data)
        self.size = model_size(model, rest_data)
        self.alpha: float = ALPHA_SCALE * self.size**2 if alpha is None else alpha
        self.tol: float = TOL_SCALE * self.size if tol is None else tol
        self.max_iters: int = max_iters
        self.max_substep: float | None = max_substep
        self.error_damping: float = error_damping
        self.max_step: float = max_step
        self.max_error: float = self.size if max_error is None else max_error
        self.limits = JointLimits(model)
        self.rest = rest_qpos(model)
        self.orientation_length: float = self.size if orientation_length is None else orientation_length
        self.orientation_tol: float = orientation_tol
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

        cols = model.nv
        self._rules: dict[tuple[str, int], StepRule] = {}
        self._position = np.zeros((self.count, 3))
        self._step = np.zeros(cols)
        self._pull = np.zeros(cols)
        self._fixed = np.zeros(cols)  # the limited path's buffers (see _constrained_step)
        self._held = np.zeros(cols, dtype=bool)
        self._newly = np.zeros(cols, dtype=bool)
        self._keep = np.ones(cols)
        self._bounded = np.zeros(cols)
        self._to_bound = np.zeros(cols)
        self._saved = np.zeros(model.nq)  # the pose with the lowest error so far in a solve
        #: the targets of the last solve and the pose it left (sub-steps continue from those targets)
        self._last_goal, self._last_qpos = b"", b""
        #: the data the last solve ran on, and its bodies' xpos and xquat as that solve left them
        self._last_frames: tuple[Any, bytes, bytes] = (None, b"", b"")
        self._qpos_shape = (model.nq,)
        self._mocap = model.nmocap > 0
        self._scale = np.ones(cols)  # s = K^-½ per DOF, 0 where pinned (see "Stiffness and pinning")
        self._active_scale = self._scale
        self._plan: tuple[Any, ...] | None = None  # see _make_plan
        self._views: tuple[Any, ...] = (None,)  # (data, its qpos, its site_xpos flat) of the last piece
        self._pinned: frozenset[int] = frozenset()
        self._rows: int = 0  # set by _update_rows
        self._oriented: IntArray = np.zeros(0, dtype=np.int64)
        self._weights = np.ones(self.count)
        self._orient_weights = np.zeros(self.count)
        self._method = method
        self.orientation_weights = orientation_weights  # type: ignore[assignment]
        self.method = method
        self.handle_weights = handle_weights  # type: ignore[assignment]
        self.posture_weight = posture_weight
        self.stiffness = stiffness  # type: ignore[assignment]
        self.pinned = pinned  # type: ignore[assignment]

    # -- settings that can change between solves ---------------------------------------------------------

    def __setattr__(self, name: str, value: Any) -> None:
        if name[0] == "_":  # internal state: no check, not a setting
            object.__setattr__(self, name, value)
            return
        check = _SETTINGS.get(name)
        object.__setattr__(self, name, value if check is None else check(name, value))
        object.__setattr__(self, "_last_qpos", b"")  # a changed setting: the next solve is not a held one
        object.__setattr__(self, "_plan", None)  # ... and its constants are gathered again

    @property
    def stiffness(self) -> FloatArray:
        """Per-DOF stiffness K (nv,) of the step (see the module docstring), a copy. Set it to an (nv,)
        array (per DOF), an (n,) array (per rig joint, for its three hinges), a number, or None: the model's
        own (:func:`kinrig.ik.stiffness.model_stiffness`: its ``kinrig_stiffness`` numeric, else the default
        rule from the handles). Positive and finite; pinning (infinite stiffness) is :attr:`pinned`."""
        return self._stiffness.copy()

    @stiffness.setter
    def stiffness(self, value: ArrayLike | None) -> None:
        self._stiffness = dof_stiffness(self.model, self.index, self.handles, value)
        self._update_scale()

    @property
    def pinned(self) -> frozenset[int]:
        """Rig joint ids whose DOFs are frozen (stiffness ∞): no solve moves them. Assign any iterable of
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
        if not hasattr(self, "_stiffness"):
            return  # during __init__, before the stiffness is set
        scale = 1.0 / np.sqrt(self._stiffness)
        frozen = np.array(sorted(self._pinned), dtype=np.int64)
        self._pinned_dofs = self.index.dof[frozen].reshape(-1)
        scale[self._pinned_dofs] = 0.0
        self._scale[:] = scale
        self._scale2 = scale * scale  # S² = K⁻¹ (0 where pinned), for the dual dls step
        self._scaled = not bool((scale == 1.0).all())
        self._free = np.where(scale > 0, 1.0, 0.0)  # the relaxed scale: K = 1, pinned DOFs still 0
        self._has_pins = bool(self._pinned_dofs.size)
        #: ‖Δθ‖ ≤ √bound2 · ‖r‖ / (2√λ) for dls, stiff or relaxed
        self._bound2 = max(1.0, float((scale * scale).max()))

    @property
    def method(self) -> str:
        return self._method

    @method.setter
    def method(self, value: str) -> None:
        if value not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {value!r}")
        key = (value, self._rows)
        if key not in self._rules:
            self._rules[key] = make_rule(value, self._rows, self.model.nv)
        self._method, self._rule = value, self._rules[key]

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
        """The stacked rows: 3 position rows per handle, then 3 orientation rows (radians × ℓ) per handle
        with an orientation weight; buffers are rebuilt when their number changes."""
        oriented = np.flatnonzero(self._orient_weights > 0)
        rows = 3 * (self.count + oriented.size)
        if self._rows != rows or not np.array_equal(oriented, self._oriented):
            self._rows, self._oriented = rows, oriented
            cols = self.model.nv
            self._residual = np.zeros(rows)
            self._error_flat = self._residual  # every row: position (length) and ℓ · rotation vector
            self._error = self._residual[: 3 * self.count].reshape(self.count, 3)
            self._triples = self._residual.reshape(-1, 3)  # (position, then orientation) row triples
            self._rot_error = self._residual[3 * self.count :].reshape(oriented.size, 3)
            self._jac = np.zeros((rows, cols))
            self._jac_rows = self.handle_set.jacobian_rows(self._jac[: 3 * self.count])
            #: J_r of each oriented handle as mj_jacSite gives it (world); its rows are ℓ R_tᵀ J_r (_solve_piece)
            self._jacr = np.zeros((oriented.size, 3, cols))
            self._jacr_rows = list(self._jacr)
            self._jac_turn = self._jac[3 * self.count :].reshape(oriented.size, 3, cols)
            only_joints = self.handle_set.only_joints
            jacr = dict(zip(oriented.tolist(), self._jacr_rows, strict=True))
            #: (position block, orientation block or None, site) for the inlined mj_jacSite calls
            blocks = zip(self._jac_rows, self.handle_set.sites, strict=True)
            self._jac_site_blocks = [(b, jacr.get(h), s) for h, (b, s) in enumerate(blocks)] if only_joints else []
            self._weighted = np.zeros(rows)
            self._work = np.zeros(rows)
            self._left = np.zeros(rows)
            self._jac_scaled = np.zeros((rows, cols))
            self._orient_bodies = self._frame_bodies[oriented]
            self._turns = _ball_joints(oriented.size)
            #: the target orientations q_t are the ball joints' qpos, so mj_kinematics gives R_t (the bodies' xmat);
            #: none without orientation rows (an MjData costs ~0.4 ms, a tenth of a retargeting set-up)
            self._turn_data = mujoco.MjData(self._turns) if oriented.size else None
            if self._turn_data is not None:
                self._goal_quats = self._turn_data.qpos.reshape(oriented.size, 4)
                self._goal_transposed = self._turn_data.xmat[1:].reshape(oriented.size, 3, 3).transpose(0, 2, 1)
            else:
                self._goal_quats, self._goal_transposed = np.zeros((0, 4)), np.zeros((0, 3, 3))
            self._goal_frames = np.zeros((oriented.size, 3, 3))  # ℓ R_tᵀ, for the whole piece
            self._frame_quats = np.zeros((oriented.size, 4))  # the handles' frames q_h, gathered from xquat
            self._frame_flat, self._goal_flat = self._frame_quats.reshape(-1), self._goal_quats.reshape(-1)
            self._turn_rows = self._rot_error.reshape(-1)  # a view: the orientation rows, flat
            self._last_qpos = b""
            if hasattr(self, "_rule"):
                self.method = self._method  # a rule sized for the new rows
        weights = self._weights
        self._row_scale = np.concatenate(
            [np.repeat(np.sqrt(weights), 3), np.repeat(np.sqrt(self._orient_weights[oriented]), 3)]
        )
        self._uniform = bool((self._row_scale == 1.0).all())
        self._counted = weights > 0  # handles that must reach their targets to converge
        self._all_counted = bool(self._counted.all())
        self._all_oriented = oriented.size == self.count
        self._targeted = self._counted | (self._orient_weights > 0)  # handles with a target of some kind
        self._several = int(self._targeted.sum()) > 1

    @property
    def posture_weight(self) -> float:
        return self._posture

    @posture_weight.setter
    def posture_weight(self, value: float) -> None:
        weight = _positive("posture_weight", value, allow_zero=True)
        if weight > 1:
            raise ValueError(f"posture_weight must be in [0, 1], got {value!r}")
        self._posture = weight

    # -- solving -----------------------------------------------------------------------------------------

    def new_data(self) -> mujoco.MjData:
        """An ``MjData`` of the model in the rest pose, kinematics run. The first call hands over the one the
        solver made for its set-up (building one costs ~0.4 ms: a tenth of a retargeting run's set-up)."""
        data = self._rest_data
        if data is None:
            data = mujoco.MjData(self.model)
            reset_to_rest(self.model, data)
        else:
            self._rest_data = None
        return data

    def positions(self, data: mujoco.MjData) -> FloatArray:
        """(k, 3) world positions of the handles at ``data``'s pose (runs ``mj_kinematics``)."""
        self._check_data(data)
        mujoco.mj_kinematics(self.model, data)
        out = np.empty((self.count, 3))
        self.handle_set.positions(data, out)
        return out

    def orientations(self, data: mujoco.MjData) -> FloatArray:
        """(k, 4) world orientations (w, x, y, z) of the handles' frames at ``data``'s pose (runs
        ``mj_kinematics``; identity for vertex handles). A viewer that turns a handle's orientation on starts
        its target here: ``data.mocap_quat[index.mocap[h]] = solver.orientations(data)[h]``."""
        self._check_data(data)
        mujoco.mj_kinematics(self.model, data)
        return np.where(self._frame_bodies[:, None] >= 0, data.xquat[np.maximum(self._frame_bodies, 0)], [1.0, 0, 0, 0])

    def solve(
        self, data: mujoco.MjData, targets: ArrayLike | None = None, orientations: ArrayLike | None = None
    ) -> IKResult:
        """Move ``data.qpos`` so the handles reach ``targets`` (k, 3); warm-started from the current pose.

        ``targets`` default to the model's mocap targets (``data.mocap_pos`` of ``target_<k>``).
        ``orientations`` (k, 4): target orientations as unit quaternions (w, x, y, z) in world coordinates,
        used for the handles with an orientation weight (other rows are ignored); default: each handle's
        rest orientation (:attr:`rest_orientations`). On return ``data`` holds the final pose with
        ``mj_kinematics`` run on it.
        """
        qpos = data.qpos
        if qpos.shape != self._qpos_shape:
            self._check_data(data)  # raises
        oriented = self._oriented
        plain = self.max_substep is None
        goal = self._targets(data, targets, check_finite=not plain)
        if oriented.size:
            quats = self.rest_orientations if orientations is None else unit_quaternions(orientations, self.count)
            goal_quats = quats if self._all_oriented else quats[oriented]
            key = goal.tobytes() + goal_quats.tobytes()
        else:  # positions only (the retargeting loop): skip the empty orientation work, ~4 µs a solve
            if orientations is not None:
                unit_quaternions(orientations, self.count)  # still checked
            goal_quats = _NO_QUATS
            key = goal.tobytes()
        warm = self._warm(data)
        start_pose = qpos.tobytes()
        if not warm and self.limits.active:  # (a pose a solve left is inside the ranges)
            self.limits.clip(qpos)
            start_pose = qpos.tobytes()
        # held: the same targets again, from the pose the last solve left (see "Holding still")
        held = start_pose == self._last_qpos and key == self._last_goal
        stall = STALL * self.tol if held else 0.0
        if self.max_substep is None or held:
            if oriented.size:
                self._set_goal_quats(goal_quats)
            iterations, converged = self._solve_piece(data, goal, stall, warm)
            if plain and iterations == 0 and not converged and not np.isfinite(goal).all():
                # checked lazily: a non-finite target makes the first error non-finite, and no step is taken
                raise ValueError("targets must be finite (got NaN or inf)")
        else:
            start, start_quats = self._substep_start(data)
            iterations, converged = 0, False
            turn = float(angle_between(start_quats, goal_quats).max(initial=0.0)) * self.orientation_length
            fractions = substep_fractions(
                max(longest_move(start, goal), turn), self.max_substep, SUBSTEP_REACH * self.size
            )
            for fraction in fractions:
                last = fraction == 1.0
                self._set_goal_quats(goal_quats if last else slerp(start_quats, goal_quats, fraction))
                piece = goal if last else start + (goal - start) * fraction
                used, converged = self._solve_piece(data, piece, 0.0, warm)
                warm = True  # a piece ends with the kinematics of its pose
                iterations += used
                if not converged and not last:
                    # this piece is already out of reach, so the rest are too: head straight for the target
                    self._set_goal_quats(goal_quats)
                    used, converged = self._solve_piece(data, goal, 0.0, True)
                    iterations += used
                    break
        if warm and iterations == 0 and self._mocap:
            mujoco.mj_kinematics(self.model, data)  # no kinematics ran: bring the mocap bodies up to date
        _set(self, "_last_goal", key)  # (object.__setattr__: no settings check for internal state)
        _set(self, "_last_qpos", qpos.tobytes())
        _set(self, "_last_frames", (data, data.xpos.tobytes(), data.xquat.tobytes()))
        if not plain:
            self._last_targets = (goal.copy(), goal_quats.copy())
        norms = np.hypot.reduce(self._triples, axis=1)  # each row triple's length, one call
        if not oriented.size:
            return IKResult(iterations, norms, converged, np.zeros(self.count))
        errors = norms[: self.count]
        if self._all_oriented:
            angles = norms[self.count :]
            angles /= self.orientation_length
        else:
            angles = np.zeros(self.count)
            angles[oriented] = norms[self.count :] / self.orientation_length
        return IKResult(iterations, errors, converged, angles)

    def follow(
        self,
        data: mujoco.MjData,
        targets: ArrayLike,
        orientations: ArrayLike | None = None,
        max_change: ArrayLike | float | None = None,
    ) -> Track:
        """Solve a sequence of targets (F, k, 3) frame by frame, each frame warm-started from the last: the
        poses of ``for t in targets: solve(data, t)`` with ``max_substep`` None (a frame's solve takes no
        sub-steps), without a solve's per-call checks and bookkeeping (~5 µs of the ~30 a retargeting frame took).
        ``orientations`` (F, k, 4): per-frame target orientations (default: the rest orientations).

        ``max_change`` (radians; a number or (F,) per frame; None or inf: no cap): no DOF moves further than
        that from the previous frame's pose (``data``'s pose on entry for the first frame). A frame whose solve
        would move one further is moved only part of the way, θ ← θ_prev + (c / max|Δθ|)·Δθ (a pose between
        two poses inside the joint ranges, so inside them too; c < 0 counts as 0), and is marked capped and not
        converged; the next frames go on from there. On return ``data`` holds the last frame's pose with its
        kinematics run, and the next :meth:`solve` is warm-started from it."""
        goals = np.asarray(targets, dtype=np.float64)
        frames = goals.shape[0] if goals.ndim == 3 else 0
        if goals.shape != (frames, self.count, 3):
            raise ValueError(f"targets must have shape (F, {self.count}, 3), got {goals.shape}")
        if not np.isfinite(goals).all():
            raise ValueError("targets must be finite (got NaN or inf)")
        caps = np.broadcast_to(np.inf if max_change is None else np.asarray(max_change, dtype=np.float64), (frames,))
        if np.isnan(caps).any():
            raise ValueError("max_change must be numbers (radians) or inf, got NaN")
        limits = caps.tolist()
        self._check_data(data)
        oriented = self._oriented
        quats, suffix = None, b""  # suffix: the fixed target orientations' part of a frame's key (as in solve)
        if orientations is not None:
            quats = np.asarray(orientations, dtype=np.float64)
            if quats.shape != (frames, self.count, 4):
                raise ValueError(f"orientations must have shape (F, {self.count}, 4), got {quats.shape}")
            quats = np.array([unit_quaternions(q, self.count)[oriented] for q in quats]).reshape(frames, -1, 4)
        elif oriented.size:
            rest_quats = self.rest_orientations[oriented]
            self._set_goal_quats(rest_quats)
            suffix = rest_quats.tobytes()
        qpos = data.qpos
        warm = self._warm(data)
        if not warm and self.limits.active:
            self.limits.clip(qpos)
        poses = np.empty((frames, self.model.nq))
        rows = np.empty((frames, *self._triples.shape))
        iterations = np.zeros(frames, dtype=np.int64)
        converged = np.zeros(frames, dtype=bool)
        capped = np.zeros(frames, dtype=bool)
        piece, handle_set, error, position = self._solve_piece, self.handle_set, self._error, self._position
        pose_rows, row_rows, goal_rows = list(poses), list(rows), list(goals)  # row views: cheap per frame
        step, subtract, dot = np.empty(self.model.nv), np.subtract, np.dot
        stall = STALL * self.tol
        previous_pose = qpos.copy()
        previous_goal = self._last_goal if warm else b""  # held: the same targets again (see "Holding still")
        for f, (goal, pose, row, limit) in enumerate(zip(goal_rows, pose_rows, row_rows, limits, strict=True)):
            key = goal.tobytes() + suffix
            if quats is not None:
                self._set_goal_quats(quats[f])
                key += quats[f].tobytes()
            used, done = piece(data, goal, stall if key == previous_goal else 0.0, warm)
            warm, previous_goal = True, key
            pose[:] = qpos
            if limit != math.inf:
                subtract(pose, previous_pose, out=step)
                if not (limit >= 0 and float(dot(step, step)) <= limit * limit):  # max|Δθ| ≤ ‖Δθ‖₂ ≤ c: common
                    largest = float(np.abs(step).max())
                    if largest > limit:
                        pose[:] = previous_pose + step * (max(limit, 0.0) / largest)
                        qpos[:] = pose
                        mujoco.mj_kinematics(self.model, data)
                        handle_set.positions(data, position)
                        subtract(goal, position, out=error)
                        if oriented.size:
                            self._orientation_rows(data)
                        done, previous_goal = False, b""  # (not the pose the solve left: no held next frame)
                        capped[f] = True
            row[:] = self._triples
            iterations[f], converged[f] = used, done
            previous_pose = pose
        _set(self, "_last_goal", previous_goal)
        if frames:  # where sub-steps of a following solve start (see _substep_start)
            last_quats = quats[-1] if quats is not None else self.rest_orientations[oriented]
            self._last_targets = (goals[-1].copy(), last_quats.copy())
        _set(self, "_last_qpos", qpos.tobytes())
        _set(self, "_last_frames", (data, data.xpos.tobytes(), data.xquat.tobytes()))
        norms = np.sqrt(np.einsum("fri,fri->fr", rows, rows))
        angles = np.zeros((frames, self.count))
        angles[:, oriented] = norms[:, self.count :] / self.orientation_length
        return Track(poses, norms[:, : self.count], converged, capped, iterations, angles)

    def _warm(self, data: mujoco.MjData) -> bool:
        """Whether ``data`` still holds the pose the last solve left, and that pose's kinematics (see "Warm
        starts")."""
        last_data, last_xpos, last_xquat = self._last_frames
        return (
            data is last_data
            and data.qpos.tobytes() == self._last_qpos
            and data.xpos.tobytes() == last_xpos
            and data.xquat.tobytes() == last_xquat
        )

    def _substep_start(self, data: mujoco.MjData) -> tuple[FloatArray, FloatArray]:
        """Where sub-steps start: the last solve's targets when ``data`` holds the pose that solve left
        (a warm-started sequence: the pieces split the targets' own move), else the handles' positions and
        orientations."""
        last = getattr(self, "_last_targets", None)
        if last is not None and data.qpos.tobytes() == self._last_qpos and last[1].shape == (self._oriented.size, 4):
            return last
        return self.positions(data), self.orientations(data)[self._oriented]

    def _check_data(self, data: mujoco.MjData) -> None:
        if data.qpos.shape != (self.model.nq,):
            raise ValueError(f"data: qpos has shape {data.qpos.shape}, the model needs ({self.model.nq},)")

    def _targets(self, data: mujoco.MjData, targets: ArrayLike | None, check_finite: bool = True) -> FloatArray:
        if targets is None:
            if self.index.mocap.size != self.count:
                raise ValueError("targets: required (the model has no mocap target per handle)")
            return data.mocap_pos[self.index.mocap].copy()
        try:
            goal = np.asarray(targets, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("targets must be a (k, 3) array of numbers") from None
        if goal.shape != (self.count, 3):
            raise ValueError(f"targets must have shape ({self.count}, 3), got {goal.shape}")
        if check_finite and not np.isfinite(goal).all():
            raise ValueError("targets must be finite (got NaN or inf)")
        return goal

    def _solve_piece(
        self, data: mujoco.MjData, goal: FloatArray, stall: float = 0.0, warm: bool = False
    ) -> tuple[int, bool]:
        """Iterate towards ``goal``; (steps taken, converged). Hot loop: locals only, no allocation; the step
        itself is the rule's (:mod:`kinrig.ik.steps`), with posture and limits around it when they are on.
        ``warm``: ``data`` holds the kinematics of its pose (the first ``mj_kinematics`` is skipped). Every
        return leaves ``data`` with the kinematics of its final pose.

        A step that does not lower the weighted error is undone and retried with the damping boosted ×4
        (see the module docstring); a rejected step counts as an iteration."""
        (model, handle_set, rule, error, flat, jac, step, positions, oriented, sites, jac_blocks, tol2, turn2, quick,
         each, alpha, beta, max_step, reach2, cap2, uniform, row_scale, weighted, limits, limited, constrained,
         scaled, bound2, damped, dual, floor, last, saved) = self._plan or self._make_plan()  # fmt: skip
        kinematics, com_pos, jac_site = mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_jacSite
        subtract, dot, multiply, copyto, matmul = np.subtract, np.dot, np.multiply, np.copyto, np.matmul
        rot_share = 1.0 - ORIENTATION_DAMPING
        views = self._views
        if views[0] is not data:
            views = (data, data.qpos, data.site_xpos.reshape(-1))
            _set(self, "_views", views)
        qpos, site_coords = views[1], views[2]
        goal_flat = goal.reshape(-1)
        stiff = scaled  # the stiffness is in use (until relaxed; pinned DOFs stay pinned)
        if self._active_scale is not self._scale:
            _set(self, "_active_scale", self._scale)
        best = math.inf  # the weighted error Σ w‖e‖² at ``saved`` (inf: nothing kept yet)
        boost, retry = 1.0, False  # μ (see the module docstring); retry: this pass re-evaluates the kept pose
        for iteration in range(last + 1):
            if iteration or not warm:
                kinematics(model, data)
            if sites is not None:
                subtract(goal_flat, site_coords[sites], out=positions)
            else:
                handle_set.positions(data, self._position)
                subtract(goal, self._position, out=error)
            if oriented:
                self._orientation_rows(data)
            total = float(dot(flat, flat))
            if total <= quick or ((total <= each or quick < 0) and self._all_within(tol2, turn2)):
                return iteration, True
            if stiff and iteration == 0 and self._all_moved(tol2, turn2):
                stiff = False  # no handle is held: nothing for the stiffness to keep still (module docstring)
                _set(self, "_active_scale", self._free)
                scaled = self._has_pins
            if uniform:
                merit = total
            else:
                multiply(flat, row_scale, out=weighted)
                merit = float(dot(weighted, weighted))
            if not merit < best:  # the last step did not lower the error (or the error is not finite)
                if best == math.inf:
                    return iteration, False  # a non-finite first error (non-finite target): no step at all
                copyto(qpos, saved)  # undo it; the next pass re-evaluates the kept pose and damps harder
                boost *= BOOST_UP
                if boost > MAX_BOOST or iteration == last:
                    self._evaluate(data, goal)  # settled (a stationary point) or out of steps: end at the best
                    return iteration, False
                best, retry = math.inf, True
                continue
            if iteration == last:
                return iteration, False
            if stall and not retry and best - merit < stall * (math.sqrt(best) + math.sqrt(merit)):
                # held targets: a step that lowers the error norm by less than ``stall`` is not worth taking
                copyto(qpos, saved)  # √best − √merit < stall, written without a division
                if not stiff:
                    self._evaluate(data, goal)
                    return iteration, False
                stiff = False  # ... unless the stiff joints, relaxed, can make it worth it
                _set(self, "_active_scale", self._free)
                scaled = self._has_pins  # relaxed without pins: the plain rule
                best, retry = math.inf, True
                continue
            if stiff and not retry and merit > RELAX_RATIO * best:
                stiff = False  # the light joints alone are not getting there: let the stiff ones help
                _set(self, "_active_scale", self._free)
                scaled = self._has_pins  # relaxed without pins: the plain rule
            best = merit
            saved[:] = qpos  # (slice assignment: half the time of np.copyto here)
            if retry:
                retry = False
            elif boost > 1.0:
                boost = max(1.0, boost * BOOST_DOWN)
            if not oriented:
                span = total if uniform else merit  # the weighted error: zero-weight rows do not count
                if span > reach2:  # a target far out of reach pulls no harder than one at max_error
                    flat *= math.sqrt(reach2 / span)
                    total *= reach2 / span
            else:  # only the position rows are shortened (see "Bounded steps")
                span = float(dot(positions, positions)) if uniform else self._position_merit()
                if span > reach2:
                    positions *= math.sqrt(reach2 / span)
                    total = float(dot(flat, flat))
                    span = reach2  # the (weighted) position rows' part of ``total`` from here on
            com_pos(model, data)
            if jac_blocks is not None:
                for block, turning, site in jac_blocks:
                    jac_site(model, data, block, turning, site)
            else:
                handle_set.jacobian(data, self._jac_rows, same_pose=True)
                if oriented:
                    for turning, handle in zip(self._jacr_rows, self._oriented.tolist(), strict=True):
                        jac_site(model, data, None, turning, handle_set.sites[handle_set.joint_rows.index(handle)])
            if oriented:  # rows ℓ R_tᵀ J_r, of ℓ · the rotation vector in the target's frame
                matmul(self._goal_frames, self._jacr, out=self._jac_turn)
            residual = flat
            if not uniform:
                jac *= row_scale[:, None]
                residual = multiply(flat, row_scale, out=weighted)
                total = float(residual @ residual)
            damping = alpha + beta * total
            if oriented:  # the orientation rows count ORIENTATION_DAMPING of their share (module docstring)
                damping -= beta * rot_share * (total - span)
            if boost > 1.0 and damped:
                damping = boost * max(damping, floor)
            shrink = 1.0 if damped else 1.0 / boost  # pinv and transpose have no damping: shorter steps instead
            inside = False  # θ + Δθ is known to be inside every range (no clip needed after the step)
            if constrained:  # a retried step (boost > 1) is a plain descent step: no posture pull
                inside = self._constrained_step(qpos, jac, residual, damping, shrink, scaled, boost == 1.0)
            else:
                if scaled:
                    self._scaled_rule(jac, residual, damping, step)
                elif dual:
                    rule.weighted(jac, None, residual, damping, step)  # type: ignore[attr-defined]
                else:
                    rule(jac, residual, damping, step)
                if shrink < 1.0:
                    self._shorten(step, shrink)
                elif damped and total * bound2 <= 4.0 * damping * cap2:
                    # ‖S J̃ᵀ(J̃J̃ᵀ + λI)⁻¹r‖ ≤ max(s) ‖r‖ / (2√λ) (each singular value σ of J̃ = JS maps to
                    # σ/(σ² + λ) ≤ 1/(2√λ)): within max_step, so no check is needed (finite r, λ > 0 ⇒ finite)
                    qpos += step
                    continue
            length2 = float(dot(step, step))
            if not length2 <= cap2:
                if not math.isfinite(length2):
                    self._evaluate(data, goal)  # never write a non-finite step into qpos
                    return iteration, False
                step *= max_step / math.sqrt(length2)
            qpos += step
            if limited and not inside:
                # θ + (clip(θ + Δθ) − θ) can round past a bound by an ulp. Inside: θ + Δθ was in range as
                # computed, and θ + sΔθ (s < 1, the cap) lies between θ and it (rounding is monotone)
                limits.clip(qpos)
        return last, False

    def _make_plan(self) -> tuple[Any, ...]:
        """What :meth:`_solve_piece` needs that depends only on the settings, as one tuple: unpacked in one
        step (~40 attribute look-ups and some arithmetic less per piece). Rebuilt after a setting changes
        (``__setattr__`` drops it; every setting, also the properties, is assigned through it)."""
        handle_set, rule = self.handle_set, self._rule
        joints_only = handle_set.only_joints
        oriented = self._oriented.size > 0
        tol2 = self.tol * self.tol
        turn2 = (self.orientation_length * self.orientation_tol) ** 2  # an orientation row's tolerance, ℓ · tol_o
        # Σ‖e‖² ≤ min(tol², turn2) (tol² without orientation rows) ⇒ every handle is within tol; Σ‖e‖² > each
        # ⇒ some handle is not
        quick = (min(tol2, turn2) if oriented else tol2) if self._all_counted else -1.0
        each = self.count * tol2 + self._oriented.size * turn2
        damped = isinstance(rule, DampedLeastSquares)
        limits = self.limits
        plan = (
            self.model,
            handle_set,
            rule,
            self._error,
            self._error_flat,
            self._jac,
            self._step,
            self._error_flat[: 3 * self.count],  # the position rows (all of them without orientation targets)
            oriented,
            handle_set.site_coordinates if joints_only else None,
            self._jac_site_blocks if joints_only else None,
            tol2,
            turn2,
            quick,
            each,
            self.alpha,
            self.error_damping,
            self.max_step,
            self.max_error * self.max_error,
            self.max_step * self.max_step,
            self._uniform,
            self._row_scale,
            self._weighted,
            limits,
            limits.active,
            self._posture > 0 or limits.active,
            self._scaled,
            self._bound2,
            damped,
            damped and rule.dual,  # type: ignore[attr-defined]
            ALPHA_SCALE * self.size * self.size,
            self.max_iters,
            self._saved,
        )
        _set(self, "_plan", plan)
        return plan

    def _scaled_rule(self, jac: FloatArray, residual: FloatArray, damping: float, out: FloatArray) -> None:
        """The rule on J̃ = J S, then Δθ = S Δφ with S = K^-½ (0 on pinned DOFs; see the module docstring)."""
        scale, rule = self._active_scale, self._rule
        if isinstance(rule, DampedLeastSquares) and rule.dual:  # Δθ = S²Jᵀ(JS²Jᵀ + λI)⁻¹r: no J̃ formed
            rule.weighted(jac, self._free if scale is self._free else self._scale2, residual, damping, out)
            return
        np.multiply(jac, scale, out=self._jac_scaled)
        rule(self._jac_scaled, residual, damping, out)
        out *= scale

    def _evaluate(self, data: mujoco.MjData, goal: FloatArray) -> None:
        """Kinematics and the handle errors (``self._error``, orientation rows too) at the pose in ``data``."""
        mujoco.mj_kinematics(self.model, data)
        self.handle_set.positions(data, self._position)
        np.subtract(goal, self._position, out=self._error)
        if self._oriented.size:
            self._orientation_rows(data)

    def _set_goal_quats(self, quats: FloatArray) -> None:
        """The piece's target orientations q_t and ℓ R_tᵀ (the rotation of the orientation rows)."""
        if self._turn_data is None:
            return  # no orientation rows
        np.copyto(self._goal_quats, quats)
        mujoco.mj_kinematics(self._turns, self._turn_data)  # R_t of every target in one call
        np.multiply(self._goal_transposed, self.orientation_length, out=self._goal_frames)

    def _orientation_rows(self, data: mujoco.MjData) -> None:
        """ℓ · v for each oriented handle, into the orientation rows of the residual: v = R_tᵀ e, the rotation
        vector e = log(q_t ⊗ q̄_h) (kinrig.ik.frames) in the target's frame, which is MuJoCo's
        ``mju_subQuat(v, q_t, q_h)`` (q_h ⊗ exp(v) = q_t, the shorter way) straight from ``xquat``: q_e = q_h
        exp(v) q̄_h = q_t exp(v) q̄_t, so e = R_h v = R_t v. The rows' Jacobian is then ℓ R_tᵀ J_r (R_t fixed
        for the piece); the system is the same up to the rotation of those rows, which changes no norm and no
        step (JᵀJ, Jᵀr and the dual step are unchanged). All handles in one call: ``mj_differentiatePos`` on a
        model of one ball joint per handle (:func:`_ball_joints`) is ``mju_subQuat`` for each, divided by its
        time step (1/ℓ here). Measured: ~1.5 µs for four handles, 3.4 µs with a ``mju_subQuat`` call each and
        a scaling, 5.7 µs conjugating ``xquat`` first."""
        data.xquat.take(self._orient_bodies, axis=0, out=self._frame_quats)
        # ℓ · v: the "time step" 1/ℓ of the difference (v / dt) does the scaling
        mujoco.mj_differentiatePos(
            self._turns, self._turn_rows, 1.0 / self.orientation_length, self._frame_flat, self._goal_flat
        )

    def _position_merit(self) -> float:
        """Σ w_h‖t_h − p_h‖², the position rows' part of the weighted error (after ``weighted`` is set)."""
        rows = self._weighted[: 3 * self.count]
        return float(rows @ rows)

    def _all_moved(self, tol2: float, turn2: float) -> bool:
        """Every handle that has a target (a weight, or an orientation weight) is out of tolerance, and there
        are at least two: no handle is held."""
        if not self._several:
            return False
        lengths = np.hypot.reduce(self._error, axis=1)
        if self._all_counted and float(np.minimum.reduce(lengths)) ** 2 > tol2:
            return True  # the common case: every position out of tolerance
        out = lengths * lengths > tol2
        out &= self._counted
        if self._oriented.size:
            out[self._oriented] |= (self._rot_error * self._rot_error).sum(axis=1) > turn2
        return bool(out[self._targeted].all())

    def _all_within(self, tol2: float, turn2: float = math.inf) -> bool:
        per_handle = (self._error * self._error).sum(axis=1)
        if not (per_handle[self._counted] <= tol2).all():
            return False
        return bool(((self._rot_error * self._rot_error).sum(axis=1) <= turn2).all())

    def _shorten(self, step: FloatArray, shrink: float) -> None:
        """Cap ``step`` at ``max_step``, then scale it by ``shrink`` (the undamped rules' step control: a
        near-singular pinv step is far longer than the cap, so only shortening the capped step helps)."""
        length = float(np.sqrt(step @ step))
        if length > self.max_step:
            shrink *= self.max_step / length
        step *= shrink

    def _constrained_step(
        self,
        qpos: FloatArray,
        jac: FloatArray,
        residual: FloatArray,
        damping: float,
        shrink: float,
        scaling: bool,
        pulling: bool,
    ) -> bool:
        """Step with the posture term and/or joint limits (DOFs that would leave their range are moved to the
        bound and held, the rest re-solved), written into ``self._step``; ``scaling``: with the stiffness
        scaling, ``pulling``: with the posture pull. True if θ + Δθ is inside every range as computed."""
        limits, step = self.limits, self._step
        self._posture_step(qpos, jac, residual, damping, None, shrink, scaling, pulling)
        if not limits.active:
            return False
        bad = limits.violations(qpos, step)
        if not bad.size:
            return True  # the common case: inside every range
        fixed, held, work = self._fixed, self._held, self._work  # preallocated: this runs on most retarget frames
        newly, keep, bounded, to_bound = self._newly, self._keep, self._bounded, self._to_bound
        # whole-vector operations with masks (no fancy indexing: cheaper on these small arrays)
        fixed.fill(0.0)  # steps of held DOFs (to their bounds)
        held.fill(False)
        np.copyto(work, residual)
        np.copyto(newly, limits.mask(bad))
        for _ in range(HOLD_ROUNDS):
            np.add(qpos, step, out=bounded)
            limits.clip(bounded)
            np.subtract(bounded, qpos, out=to_bound)  # each DOF's step to its bound (its step if inside)
            to_bound *= newly
            fixed += to_bound
            held |= newly
            work -= jac @ to_bound  # the newly held DOFs' share of the motion
            np.logical_not(held, out=newly)
            np.copyto(keep, newly)
            jac *= keep  # held DOFs' columns 0
            self._posture_step(qpos, jac, work, damping, held, shrink, scaling, pulling)
            step *= keep
            step += fixed
            if not limits.outside(qpos, step, newly):  # newly: the free DOFs that now leave their range
                break
        limits.clip_step(qpos, step)
        return False

    def _posture_step(
        self,
        qpos: FloatArray,
        jac: FloatArray,
        residual: FloatArray,
        damping: float,
        held: NDArray[np.bool_] | None,
        shrink: float,
        scaling: bool,
        pulling: bool,
    ) -> None:
        """``self._step`` = m + rule(J, r − J m) with m = β_p (θ_r − θ) (0 on held DOFs), or rule(J, r) (not
        ``pulling``); the rule on J S if ``scaling`` (the stiffness); then capped and shortened by ``shrink``
        (< 1 only for the undamped rules, see :meth:`_shorten`)."""
        rule = self._scaled_rule if scaling else self._rule
        step = self._step
        if not (self._posture and pulling):
            rule(jac, residual, damping, step)
        else:
            pull = self._pull
            np.subtract(self.rest, qpos, out=pull)
            pull *= self._posture
            if held is not None:
                pull[held] = 0.0
            if self._has_pins:
                pull[self._pinned_dofs] = 0.0
            left = self._left  # r − J m, in place
            np.dot(jac, pull, out=left)
            np.subtract(residual, left, out=left)
            rule(jac, left, damping, step)
            step += pull
        if shrink < 1.0:
            self._shorten(step, shrink)
