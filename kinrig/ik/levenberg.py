"""The iteration of one piece of a solve: Levenberg–Marquardt steps that are kept only if they lower the error.

Each iteration runs ``mj_kinematics`` (handle positions p), stops when every handle is within ``tol`` of its
target (and every oriented one within ``orientation_tol``), else runs ``mj_comPos``, stacks the rows
(:mod:`kinrig.ik.rows`: r = W^½ (t − p), J_w = W^½ J) and steps θ ← θ + Δθ (θ ⊕ Δθ where the model has balls
or a free joint: :mod:`kinrig.ik.coordinates`) by the rule
(:mod:`kinrig.ik.steps`, with stiffness, posture and ranges: :mod:`kinrig.ik.joint_step`) with the damping

    λ = α + β_e · ‖r‖²

— α the course's Tikhonov constant (radians: (length/rad)²) and β_e ``error_damping``. The error-dependent part
(Sugihara's Levenberg–Marquardt rule) damps hard far from the solution, where the linearisation is poor and a
target may be out of reach, and vanishes near it, where the step becomes Gauss–Newton and converges
quadratically. The orientation rows count ``ORIENTATION_DAMPING`` of their share of β_e‖r‖² (as if ℓ were L/4
there): λ = α + β_e (‖r_p‖² + ``ORIENTATION_DAMPING`` · ‖r_o‖²).

**Acceptance (monotone steps).** A step is kept only if it lowers the weighted error Σ w‖r‖². A rejected step
is undone and retried with the damping boosted, λ = μ · max(α + β_e‖r‖², λ₀) (λ₀ = ``ALPHA_SCALE`` · L², so an
undamped α = β_e = 0 is damped too), μ ← ``BOOST_UP`` · μ, and without the posture pull (a plain descent step);
an accepted one lowers μ ← max(1, ``BOOST_DOWN`` · μ); μ = 1 at the start of each piece. Boosting λ shortens the
step only along the weak directions (singular values σ ≪ √λ), the ones whose linearisation failed. ``pinv``
and ``transpose`` have no damping: their capped step is shortened to 1/μ instead. Every rule gives a descent
direction (dls: d/ds ½‖r − s JΔθ‖² = −rᵀJJᵀ(JJᵀ + λI)⁻¹r ≤ 0; pinv: −rᵀJJ⁺r; transpose: −γ‖Jᵀr‖²), so some μ
always lowers the error, and the error at the end of a piece is never above the error at its start.

**How a piece ends** (:class:`~kinrig.ik.result.Status`): within tolerance; after ``max_iters`` iterations
(rejected steps count) — ``ITERATION_CAP``; when μ passes ``MAX_BOOST`` — ``STATIONARY``, a stationary point of
the error, the closest reachable pose; on held targets when the best step gains less than ``STALL`` · tol —
``STALLED``; on a non-finite first error or step — ``NON_FINITE`` (nothing non-finite is written to qpos).
Every end leaves ``data`` with the kinematics of the final pose, the best one found.

**Stiffness is a preference.** It keeps the joints that carry *held* handles still. A piece in which no handle
is held (at least two handles have targets and every one starts out of tolerance) runs with K = I from its
first step; otherwise, when a step with K keeps more than ``RELAX_RATIO`` of the error (the light joints cannot
do the move alone), the rest of the piece runs with K = I. Pins always stay.

**Holding still.** On held targets (the same targets again, from the pose the last solve left: the caller
passes ``stall`` = ``STALL`` · tol) a step must lower the weighted error norm by at least ``stall`` to be kept; a
smaller gain is undone and ends the piece (after one retry with K = I if the stiffness was on). Monotone is not
still: with a target out of reach the closest poses can form a flat valley the steps would walk forever.

**Bounded steps.** The position rows are shortened to r ← r · min(1, E/‖r‖) (E = ``max_error``, ‖r‖ weighted):
the same stationary points, but a target far out of reach pulls no harder than one at distance E. The
orientation rows are bounded by π ℓ each and are not shortened. ‖Δθ‖₂ is capped at ``max_step``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.ik.joint_step import JointStep
from kinrig.ik.limits import JointLimits
from kinrig.ik.result import Status
from kinrig.ik.rows import Rows
from kinrig.ik.settings import ALPHA_SCALE, IKSettings
from kinrig.ik.steps import DampedLeastSquares

#: the damping boost μ: × BOOST_UP on a rejected step, × BOOST_DOWN (down to 1) on an accepted one; a piece
#: whose μ passes MAX_BOOST without lowering the error has settled (a stationary point of the error)
BOOST_UP, BOOST_DOWN, MAX_BOOST = 4.0, 1.0 / 3.0, 4.0**10
#: a step that keeps more than RELAX_RATIO of the weighted error relaxes the stiffness to 1 for the rest of the piece
RELAX_RATIO = 0.25
#: the orientation rows' share of the error-dependent damping β_e‖r‖² is counted at this fraction
ORIENTATION_DAMPING = 1.0 / 16.0
#: held targets: a step must lower the weighted error norm by STALL · tol to be kept
STALL = 0.05

#: ``piece(data, goal (k, 3), stall, warm) -> (iterations, status)``: see :func:`piece_solver`
PieceSolver = Callable[[mujoco.MjData, FloatArray, float, bool], tuple[int, Status]]

_WITHIN, _CAP, _STATIONARY = Status.WITHIN_TOLERANCE, Status.ITERATION_CAP, Status.STATIONARY
_STALLED, _NON_FINITE = Status.STALLED, Status.NON_FINITE


def piece_solver(
    model: mujoco.MjModel, settings: IKSettings, size: float, rows: Rows, joint_step: JointStep, limits: JointLimits
) -> PieceSolver:
    """The iteration for the current ``settings`` (resolved), rows, stiffness and rule: build it again after any
    of them changes. ``size``: L (the damping floor λ₀).

    The returned ``piece(data, goal, stall, warm)`` iterates ``data.qpos`` towards ``goal`` (k, 3); the target
    orientations are those given to :meth:`Rows.set_goal_quats`. ``stall`` > 0: held targets (see "Holding
    still"); ``warm``: ``data`` already holds the kinematics of its pose (the first ``mj_kinematics`` is
    skipped). Hot loop: locals and closure constants only, no allocation (the closure's arrays are updated
    with ``out=``, never rebound)."""
    assert settings.tol is not None and settings.max_error is not None and settings.alpha is not None
    assert settings.orientation_length is not None
    rule = joint_step.rule
    oriented = rows.oriented.size > 0
    tol2 = settings.tol * settings.tol
    turn2 = (settings.orientation_length * settings.orientation_tol) ** 2  # an orientation row's tolerance, ℓ · tol_o
    # Σ‖r‖² ≤ min(tol², turn2) (tol² without orientation rows) ⇒ every handle is within tol; Σ‖r‖² > each ⇒ some
    # handle is not (only when every handle counts)
    quick = (min(tol2, turn2) if oriented else tol2) if rows.all_counted else -1.0
    each = rows.count * tol2 + rows.oriented.size * turn2
    alpha, beta, max_step = settings.alpha, settings.error_damping, settings.max_step
    reach2, cap2 = settings.max_error * settings.max_error, max_step * max_step
    uniform, row_scale, weighted, flat, jac, positions = (
        rows.uniform,
        rows.row_scale,
        rows.weighted,
        rows.residual,
        rows.jac,
        rows.positions,
    )
    within, all_moved, position_merit, evaluate = rows.all_within, rows.all_moved, rows.position_merit, rows.evaluate
    fill_jacobian = rows.jacobian_filler()
    limited = limits.active
    constrained = settings.posture_weight > 0 or limited  # the step goes through JointStep.constrained
    stiffness_on, bound2 = joint_step.scaled, joint_step.bound2
    step, relax, stiffen = joint_step.step, joint_step.relax, joint_step.stiffen
    scaled_rule, constrained_step, shorten = joint_step.scaled_rule, joint_step.constrained, joint_step.shorten
    damped = isinstance(rule, DampedLeastSquares)
    dual_rule = rule.weighted if damped and rule.dual else None  # type: ignore[attr-defined]
    floor = ALPHA_SCALE * size * size
    last = settings.max_iters
    saved = np.zeros(model.nq)  # the pose with the lowest error so far in a piece
    kinematics, com_pos = mujoco.mj_kinematics, mujoco.mj_comPos
    dot, multiply, copyto, clip = np.dot, np.multiply, np.copyto, limits.clip_pose
    summed, integrate = joint_step.coordinates.flat, joint_step.coordinates.integrate  # θ ⊕ Δθ: kinrig.ik.coordinates
    rot_share = 1.0 - ORIENTATION_DAMPING
    views: tuple = (None,)  # (data, its qpos, rows.measurer(data)) of the last piece

    def piece(data: mujoco.MjData, goal: FloatArray, stall: float = 0.0, warm: bool = False) -> tuple[int, Status]:
        nonlocal views
        if views[0] is not data:
            views = (data, data.qpos, rows.measurer(data))
        qpos, measure = views[1], views[2]
        goal_flat = goal.reshape(-1)
        stiff = scaled = stiffness_on  # the stiffness is in use (until relaxed; pinned DOFs stay pinned)
        stiffen()
        best = math.inf  # the weighted error Σ w‖r‖² at ``saved`` (inf: nothing kept yet)
        boost, retry = 1.0, False  # μ; retry: this pass re-evaluates the kept pose
        for iteration in range(last + 1):
            if iteration or not warm:
                kinematics(model, data)
            measure(goal_flat)
            total = float(dot(flat, flat))
            if total <= quick or ((total <= each or quick < 0) and within(tol2, turn2)):
                return iteration, _WITHIN
            if stiff and iteration == 0 and all_moved(tol2, turn2):
                stiff = False  # no handle is held: nothing for the stiffness to keep still
                scaled = relax()
            if uniform:
                merit = total
            else:
                multiply(flat, row_scale, out=weighted)
                merit = float(dot(weighted, weighted))
            if not merit < best:  # the last step did not lower the error (or the error is not finite)
                if best == math.inf:
                    return iteration, _NON_FINITE  # a non-finite first error (non-finite target): no step at all
                copyto(qpos, saved)  # undo it; the next pass re-evaluates the kept pose and damps harder
                boost *= BOOST_UP
                if boost > MAX_BOOST or iteration == last:
                    evaluate(data, goal)  # settled (a stationary point) or out of steps: end at the best
                    return iteration, _STATIONARY if boost > MAX_BOOST else _CAP
                best, retry = math.inf, True
                continue
            if iteration == last:
                return iteration, _CAP
            if stall and not retry and best - merit < stall * (math.sqrt(best) + math.sqrt(merit)):
                # held targets: a step that lowers the error norm by less than ``stall`` is not worth taking
                copyto(qpos, saved)  # √best − √merit < stall, written without a division
                if not stiff:
                    evaluate(data, goal)
                    return iteration, _STALLED
                stiff = False  # ... unless the stiff joints, relaxed, can make it worth it
                scaled = relax()
                best, retry = math.inf, True
                continue
            if stiff and not retry and merit > RELAX_RATIO * best:
                stiff = False  # the light joints alone are not getting there: let the stiff ones help
                scaled = relax()
            best = merit
            saved[:] = qpos  # (slice assignment: half the time of np.copyto here)
            if retry:
                retry = False
            elif boost > 1.0:
                boost = max(1.0, boost * BOOST_DOWN)
            if not oriented:
                span = total if uniform else merit  # the weighted error: zero-weight rows do not count
                if span > reach2:  # a target far out of reach pulls no harder than one at max_error
                    multiply(flat, math.sqrt(reach2 / span), out=flat)
                    total *= reach2 / span
            else:  # only the position rows are shortened (see "Bounded steps")
                span = float(dot(positions, positions)) if uniform else position_merit()
                if span > reach2:
                    multiply(positions, math.sqrt(reach2 / span), out=positions)
                    total = float(dot(flat, flat))
                    span = reach2  # the (weighted) position rows' part of ``total`` from here on
            com_pos(model, data)
            fill_jacobian(data)
            residual = flat
            if not uniform:
                multiply(jac, row_scale[:, None], out=jac)
                residual = multiply(flat, row_scale, out=weighted)
                total = float(residual @ residual)
            damping = alpha + beta * total
            if oriented:  # the orientation rows count ORIENTATION_DAMPING of their share
                damping -= beta * rot_share * (total - span)
            if boost > 1.0 and damped:
                damping = boost * max(damping, floor)
            shrink = 1.0 if damped else 1.0 / boost  # pinv and transpose have no damping: shorter steps instead
            inside = False  # θ + Δθ is known to be inside every range (no clip needed after the step)
            if constrained:  # a retried step (boost > 1) is a plain descent step: no posture pull
                inside = constrained_step(qpos, jac, residual, damping, shrink, scaled, boost == 1.0)
            else:
                if scaled:
                    scaled_rule(jac, residual, damping, step)
                elif dual_rule is not None:
                    dual_rule(jac, None, residual, damping, step)
                else:
                    rule(jac, residual, damping, step)
                if shrink < 1.0:
                    shorten(step, shrink)
                elif damped and total * bound2 <= 4.0 * damping * cap2:
                    # ‖S J̃ᵀ(J̃J̃ᵀ + λI)⁻¹r‖ ≤ max(s) ‖r‖ / (2√λ) (each singular value σ of J̃ = JS maps to
                    # σ/(σ² + λ) ≤ 1/(2√λ)): within max_step, so no check is needed (finite r, λ > 0 ⇒ finite)
                    if summed:
                        qpos += step
                    else:
                        integrate(qpos, step)
                    continue
            length2 = float(dot(step, step))
            if not length2 <= cap2:
                if not math.isfinite(length2):
                    evaluate(data, goal)  # never write a non-finite step into qpos
                    return iteration, _NON_FINITE
                multiply(step, max_step / math.sqrt(length2), out=step)
            if summed:
                qpos += step
            else:
                integrate(qpos, step)
            if limited and not inside:
                # θ + (clip(θ + Δθ) − θ) can round past a bound by an ulp. Inside: θ + Δθ was in range as
                # computed, and θ + sΔθ (s < 1, the cap) lies between θ and it (rounding is monotone)
                clip(qpos)
        return last, _CAP

    return piece
