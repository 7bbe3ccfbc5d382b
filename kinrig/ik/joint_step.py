"""The joint step Δθ from the weighted rows: the step rule with stiffness, pins, the posture pull and joint
ranges around it.

**Stiffness and pinning.** With a per-DOF stiffness K = diag(k) (:mod:`kinrig.ik.stiffness`) the damped step
is ``(JᵀJ + λK) Δθ = Jᵀr``. It is solved by substitution: with S = K^-½, J̃ = J S and Δθ = S Δφ it becomes the
plain rule on J̃, ``(J̃ᵀJ̃ + λI) Δφ = J̃ᵀr``, so the dual form is ``Δθ = K⁻¹Jᵀ(JK⁻¹Jᵀ + λI)⁻¹ r``; ``pinv`` and
``transpose`` take the same weighting (pinv: the step of least Σ k_d Δθ_d² that solves JΔθ = r; transpose:
Δθ = γ K⁻¹Jᵀr). A pinned DOF has s = 0 (k = ∞): its column is 0, its step 0, and the posture pull leaves it
alone, so it never moves. K = I skips the scaling: the step is then exactly the one without stiffness.
:meth:`JointStep.relax` switches a solve to K = I (pins stay); :mod:`kinrig.ik.levenberg` says when.

**Posture.** With ``posture`` β_p > 0 the step also pulls towards the rest pose θ_r, inside the null space of
the handle task only (it does not fight the handles)::

    m = β_p (θ_r ⊖ θ),    Δθ = m + rule(J_w, r − J_w m)

(θ_r ⊖ θ = θ_r − θ on hinges and slides; on balls and free joints the step between the poses,
:mod:`kinrig.ik.coordinates`)

(for ``pinv`` exactly m + J⁺(r − J m) = J⁺ r + (I − J⁺J) m).

**Joint ranges** (:mod:`kinrig.ik.limits`): DOFs whose θ + Δθ would leave their range are moved to the bound
and held (their columns zeroed), the rest re-solved, for up to ``HOLD_ROUNDS`` rounds, then a final clip.

**The cap.** ‖Δθ‖₂ is capped at ``max_step`` radians. The undamped rules (pinv, transpose) take the damping
boost μ of a rejected step as a shortening to 1/μ of the capped step instead (:meth:`JointStep.shorten`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.ik.coordinates import Coordinates
from kinrig.ik.limits import HOLD_ROUNDS, JointLimits
from kinrig.ik.steps import DampedLeastSquares, StepRule


class JointStep:
    """Δθ into :attr:`step` (nv,), for a model of ``coordinates`` (its nv DOFs) with ranges ``limits`` and rest
    pose ``rest`` (qpos).

    Set by the solver: :attr:`rule` (:meth:`set_rule`), :attr:`posture` β_p, :attr:`max_step`, and the
    stiffness scale (:meth:`set_stiffness`)."""

    def __init__(self, coordinates: Coordinates, limits: JointLimits, rest: FloatArray) -> None:
        nv = coordinates.model.nv
        self.coordinates, self.limits, self.rest = coordinates, limits, rest
        self.posture, self.max_step = 0.0, 1.0
        self.step = np.zeros(nv)
        self._pull = np.zeros(nv)
        self._fixed = np.zeros(nv)  # the limited path's buffers (see constrained)
        self._held = np.zeros(nv, dtype=bool)
        self._newly = np.zeros(nv, dtype=bool)
        self._keep = np.ones(nv)
        self._bounded = np.zeros(nv)
        self._to_bound = np.zeros(nv)
        self.scale = np.ones(nv)  # s = K^-½ per DOF, 0 where pinned
        self.active_scale = self.scale  # scale, or free once relaxed
        self._rows = -1

    def set_rule(self, rule: StepRule) -> None:
        """The step rule (its rows: the number of residual rows); row-sized buffers follow it."""
        self.rule = rule
        if rule.rows != self._rows:
            self._rows = rule.rows
            self._work = np.zeros(rule.rows)
            self._left = np.zeros(rule.rows)
            self._jac_scaled = np.zeros((rule.rows, rule.cols))

    def set_stiffness(self, stiffness: FloatArray, pinned_dofs: IntArray) -> None:
        """K (nv,) > 0 and the pinned DOFs (k = ∞)."""
        scale = 1.0 / np.sqrt(stiffness)
        self.pinned_dofs = pinned_dofs
        scale[pinned_dofs] = 0.0
        self.scale[:] = scale
        self.scale2 = scale * scale  # S² = K⁻¹ (0 where pinned), for the dual dls step
        #: the stiffness scaling is in use (some s ≠ 1)
        self.scaled = not bool((scale == 1.0).all())
        self.free = np.where(scale > 0, 1.0, 0.0)  # the relaxed scale: K = 1, pinned DOFs still 0
        self.has_pins = bool(pinned_dofs.size)
        #: ‖Δθ‖ ≤ √bound2 · ‖r‖ / (2√λ) for dls, stiff or relaxed
        self.bound2 = max(1.0, float((scale * scale).max()))

    def stiffen(self) -> None:
        """Use the stiffness (the start of every solve)."""
        if self.active_scale is not self.scale:
            self.active_scale = self.scale

    def relax(self) -> bool:
        """K = I for the rest of the solve (pins stay); True if a scaling is still needed (pins)."""
        self.active_scale = self.free
        return self.has_pins

    def scaled_rule(self, jac: FloatArray, residual: FloatArray, damping: float, out: FloatArray) -> None:
        """The rule on J̃ = J S, then Δθ = S Δφ with S = K^-½ (0 on pinned DOFs)."""
        scale, rule = self.active_scale, self.rule
        if isinstance(rule, DampedLeastSquares) and rule.dual:  # Δθ = S²Jᵀ(JS²Jᵀ + λI)⁻¹r: no J̃ formed
            rule.weighted(jac, self.free if scale is self.free else self.scale2, residual, damping, out)
            return
        np.multiply(jac, scale, out=self._jac_scaled)
        rule(self._jac_scaled, residual, damping, out)
        out *= scale

    def shorten(self, step: FloatArray, shrink: float) -> None:
        """Cap ``step`` at ``max_step``, then scale it by ``shrink`` (the undamped rules' step control: a
        near-singular pinv step is far longer than the cap, so only shortening the capped step helps)."""
        length = float(np.sqrt(step @ step))
        if length > self.max_step:
            shrink *= self.max_step / length
        step *= shrink

    def constrained(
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
        bound and held, the rest re-solved), written into :attr:`step`; ``scaling``: with the stiffness
        scaling, ``pulling``: with the posture pull. True if θ + Δθ is inside every range as computed."""
        limits, step = self.limits, self.step
        self.posture_step(qpos, jac, residual, damping, None, shrink, scaling, pulling)
        if not limits.active:
            return False
        position = self.coordinates.position(qpos)  # (qpos itself on hinge models)
        bad = limits.violations(position, step)
        if not bad.size:
            return not limits.balls  # the common case: inside every range (a ball's cone is checked after the step)
        fixed, held, work = self._fixed, self._held, self._work  # preallocated: this runs on most retarget frames
        newly, keep, bounded, to_bound = self._newly, self._keep, self._bounded, self._to_bound
        # whole-vector operations with masks (no fancy indexing: cheaper on these small arrays)
        fixed.fill(0.0)  # steps of held DOFs (to their bounds)
        held.fill(False)
        np.copyto(work, residual)
        np.copyto(newly, limits.mask(bad))
        for _ in range(HOLD_ROUNDS):
            np.add(position, step, out=bounded)
            limits.clip(bounded)
            np.subtract(bounded, position, out=to_bound)  # each DOF's step to its bound (its step if inside)
            to_bound *= newly
            fixed += to_bound
            held |= newly
            work -= jac @ to_bound  # the newly held DOFs' share of the motion
            np.logical_not(held, out=newly)
            np.copyto(keep, newly)
            jac *= keep  # held DOFs' columns 0
            self.posture_step(qpos, jac, work, damping, held, shrink, scaling, pulling)
            step *= keep
            step += fixed
            if not limits.outside(position, step, newly):  # newly: the free DOFs that now leave their range
                break
        limits.clip_step(position, step)
        return False

    def posture_step(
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
        """:attr:`step` = m + rule(J, r − J m) with m = β_p (θ_r ⊖ θ) (0 on held DOFs), or rule(J, r) (not
        ``pulling``); the rule on J S if ``scaling`` (the stiffness); then capped and shortened by ``shrink``
        (< 1 only for the undamped rules, see :meth:`shorten`)."""
        rule = self.scaled_rule if scaling else self.rule
        step = self.step
        if not (self.posture and pulling):
            rule(jac, residual, damping, step)
        else:
            pull = self._pull
            self.coordinates.difference(pull, qpos, self.rest)
            pull *= self.posture
            if held is not None:
                pull[held] = 0.0
            if self.has_pins:
                pull[self.pinned_dofs] = 0.0
            left = self._left  # r − J m, in place
            np.dot(jac, pull, out=left)
            np.subtract(residual, left, out=left)
            rule(jac, left, damping, step)
            step += pull
        if shrink < 1.0:
            self.shorten(step, shrink)
