"""Step rules: from the stacked Jacobian J (m × n, m = 3k) and the handle error r = target − p (m,) to a
joint step Δθ (n,) in radians.

- ``dls`` — damped least squares (Tikhonov), the course's rule::

      (JᵀJ + λI) Δθ = Jᵀ r.

  When m < n we solve the equivalent m × m *dual* system instead, which gives the same Δθ
  (push-through identity (JᵀJ + λI)⁻¹Jᵀ = Jᵀ(JJᵀ + λI)⁻¹)::

      (JJᵀ + λI) y = r,    Δθ = Jᵀ y.

  λ is in (model length / radian)², the units of JJᵀ. The course worked in degrees; its α converts to
  radians as λ = α_deg · (180/π)².
- ``pinv`` — the pseudoinverse step Δθ = J⁺ r = Jᵀ (JJᵀ)⁺ r, with (JJᵀ)⁺ from the eigen-decomposition of
  the small symmetric matrix JJᵀ, dropping eigenvalues below ``RCOND`` × the largest (σ² of J) — or, when
  JJᵀ is well conditioned, (JJᵀ)⁻¹ by Cholesky (the same step). It ignores λ: the minimum-norm
  Gauss–Newton step.
- ``transpose`` — the Jacobian transpose Δθ = γ Jᵀ r with Buss's step rule γ = ⟨r, JJᵀr⟩ / ‖JJᵀr‖²,
  the γ minimising ‖r − γ JJᵀ r‖ (the error left after the step, to first order). Needs no solve, but
  converges linearly.

Each rule is an object holding its workspace, so a call allocates (almost) nothing.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.linalg import lapack

from kinrig.core.arrays import FloatArray

RCOND = 1e-10
#: the dual dls step's Cholesky factor counts a pivot below this as not positive definite (MuJoCo's mjMINVAL)
MIN_PIVOT = mujoco.mjMINVAL


class StepRule:
    """Δθ = rule(J, r, λ), written into ``out``."""

    name = ""

    def __init__(self, rows: int, cols: int) -> None:
        self.rows, self.cols = rows, cols

    def __call__(self, jac: FloatArray, error: FloatArray, damping: float, out: FloatArray) -> None:
        raise NotImplementedError


class DampedLeastSquares(StepRule):
    """The one damped-least-squares step of kinrig (the solver calls it for every dls step).

    The dual form runs in place with MuJoCo's small dense helpers, which take numpy arrays with little
    overhead: J is copied once into ``transposed`` (Jᵀ, C order), ``mju_sqrMatTD`` forms J·diag(w)·Jᵀ in
    ``gram`` (skipping the zeros of J: a handle's rows are zero outside its chain, ~3/4 of the armadillo's
    frame Jacobian), λ is added to its diagonal, ``mju_cholFactor`` / ``mju_cholSolve`` solve for y and
    ``mju_mulMatVec`` gives Jᵀy (less overhead than ``np.dot`` and LAPACK's ``dposv``: docs/ik.md). Not
    positive definite (a pivot below ``MIN_PIVOT``: λ ≤ 0 on a singular J): least squares instead. The primal
    form (rows ≥ DOFs) keeps LAPACK, which is faster on the larger system.
    """

    name = "dls"

    def __init__(self, rows: int, cols: int) -> None:
        super().__init__(rows, cols)
        self.dual = rows < cols
        size = rows if self.dual else cols
        self.gram = np.empty((size, size))
        self.diagonal = self.gram.reshape(-1)[:: size + 1]  # a view: adding λ to it adds λI
        self.rhs = np.empty(size)
        self.transposed = np.empty((cols, rows))

    def __call__(self, jac: FloatArray, error: FloatArray, damping: float, out: FloatArray) -> None:
        if self.dual:
            self.weighted(jac, None, error, damping, out)  # w = 1: Δθ = Jᵀ(JJᵀ + λI)⁻¹ r
        else:
            gram, rhs = self.gram, self.rhs
            np.dot(jac.T, jac, out=gram)
            np.add(self.diagonal, damping, out=self.diagonal)
            np.dot(jac.T, error, out=rhs)
            _, x, info = lapack.dposv(gram, rhs)
            out[:] = x if not info else np.linalg.lstsq(gram, rhs, rcond=None)[0]

    def weighted(
        self, jac: FloatArray, weights: FloatArray | None, error: FloatArray, damping: float, out: FloatArray
    ) -> None:
        """The dual step with per-DOF weights w (the solver's stiffness, w = 1/k; None: w = 1):
        Δθ = W Jᵀ(J W Jᵀ + λI)⁻¹ r with W = diag(w) — the rule on J·diag(√w), scaled back by √w, without
        forming the scaled Jacobian. Dual form only (rows < cols)."""
        gram, rhs, transposed = self.gram, self.rhs, self.transposed
        transposed[...] = jac.T  # (slice assignment: less call overhead than np.copyto)
        mujoco.mju_sqrMatTD(gram, transposed, weights)
        self.diagonal += damping
        if mujoco.mju_cholFactor(gram, MIN_PIVOT) < self.rows:  # not positive definite: λ ≤ 0 on a singular J
            mujoco.mju_sqrMatTD(gram, transposed, weights)
            np.add(self.diagonal, damping, out=self.diagonal)
            rhs[:] = np.linalg.lstsq(gram, error, rcond=None)[0]
        else:
            mujoco.mju_cholSolve(rhs, gram, error)
        mujoco.mju_mulMatVec(out, transposed, rhs)
        if weights is not None:
            out *= weights


class PseudoInverse(StepRule):
    name = "pinv"

    def __init__(self, rows: int, cols: int) -> None:
        super().__init__(rows, cols)
        self.gram = np.empty((rows, rows))

    def __call__(self, jac: FloatArray, error: FloatArray, damping: float, out: FloatArray) -> None:
        gram = self.gram
        np.dot(jac, jac.T, out=gram)
        # JJᵀ well conditioned (LAPACK's estimate of its reciprocal condition number above RCOND): then
        # (JJᵀ)⁺ = (JJᵀ)⁻¹ and a Cholesky solve gives the same step as the eigen-decomposition, faster
        factor, info = lapack.dpotrf(gram)
        if not info and lapack.dpocon(factor, float(np.abs(gram).sum(axis=0).max()))[0] > RCOND:
            np.dot(jac.T, lapack.dpotrs(factor, error)[0], out=out)
            return
        values, vectors = np.linalg.eigh(gram)
        keep = values > RCOND * max(float(values[-1]), 0.0)
        if not keep.any():
            out.fill(0.0)
            return
        basis = vectors[:, keep]
        np.dot(jac.T, basis @ ((basis.T @ error) / values[keep]), out=out)


class JacobianTranspose(StepRule):
    name = "transpose"

    def __init__(self, rows: int, cols: int) -> None:
        super().__init__(rows, cols)
        self.image = np.empty(rows)

    def __call__(self, jac: FloatArray, error: FloatArray, damping: float, out: FloatArray) -> None:
        np.dot(jac.T, error, out=out)
        np.dot(jac, out, out=self.image)  # JJᵀ r
        norm2 = float(self.image @ self.image)
        out *= float(error @ self.image) / norm2 if norm2 > 0.0 else 0.0


STEP_RULES: dict[str, type[StepRule]] = {
    rule.name: rule for rule in (DampedLeastSquares, PseudoInverse, JacobianTranspose)
}
METHODS = tuple(STEP_RULES)


def make_rule(method: str, rows: int, cols: int) -> StepRule:
    if method not in STEP_RULES:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    return STEP_RULES[method](rows, cols)
