"""The solver's scalar settings as one frozen, validated value, and the model size L they scale with.

Every setting is checked when an :class:`IKSettings` is made, so a solver never holds a bad one; a change is a
new value (``dataclasses.replace(settings, tol=…)``, checked the same way). The length-like defaults scale with
the model: ``alpha`` = ``ALPHA_SCALE`` · L², ``tol`` = ``TOL_SCALE`` · L, ``max_error`` = ``orientation_length``
= L, L = :func:`model_size`; ``None`` in those fields means "scaled to the model", and :meth:`IKSettings.resolved`
replaces it with the number. Per-handle weights, the joints' stiffness and pins are checked against the model's
handles and joints, so they are the solver's properties (:class:`kinrig.ik.IKSolver`), not fields here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.pose import reset_to_rest
from kinrig.ik.steps import METHODS

#: α = ALPHA_SCALE · L² and tol = TOL_SCALE · L by default, L the model's size (bounding-box diagonal)
ALPHA_SCALE = 1e-5
TOL_SCALE = 1e-4


def positive(name: str, value: object, *, allow_zero: bool = False) -> float:
    """``value`` as a float, or ValueError naming ``name`` unless it is finite and > 0 (≥ 0 with ``allow_zero``)."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be a {kind} finite number, got {value!r}")
    return number


def count(name: str, value: object) -> int:
    """``value`` as an int, or ValueError naming ``name`` unless it is a non-negative integer (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class IKSettings:
    """How the solver steps and when it stops (the equations are in :mod:`kinrig.ik.levenberg`).

    ``method``: the step rule, ``"dls"``, ``"pinv"`` or ``"transpose"`` (:mod:`kinrig.ik.steps`). ``alpha``: the
    Tikhonov damping α in radians, i.e. in (model length / radian)² (the course's α in degrees is α·(180/π)²
    here). ``max_iters``: steps per solve (per sub-step); rejected steps count. ``tol``: a handle has converged
    within this distance (model units). ``max_substep``: split a target move into pieces no longer than this
    (model units; None: no splitting). ``posture_weight`` β_p in [0, 1]: fraction of the distance to the rest
    pose removed per step, in the handles' null space. ``error_damping``: β_e of the damping λ = α + β_e‖r‖²
    (0: the course's fixed α). ``max_step``: cap on ‖Δθ‖₂ per step, radians. ``max_error``: the stacked position
    error is shortened to this length before a step (model units). ``orientation_length`` ℓ: one radian of
    orientation error weighs as much as ℓ of position error. ``orientation_tol``: an oriented handle has
    converged when its angle is within this too (radians).
    """

    method: str = "dls"
    alpha: float | None = None
    max_iters: int = 50
    tol: float | None = None
    max_substep: float | None = None
    posture_weight: float = 0.0
    error_damping: float = 0.25
    max_step: float = 1.0
    max_error: float | None = None
    orientation_length: float | None = None
    orientation_tol: float = TOL_SCALE

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")

        def scaled(name: str, value: float | None, allow_zero: bool = False) -> float | None:
            return None if value is None else positive(name, value, allow_zero=allow_zero)

        checked: dict[str, object] = {
            "alpha": scaled("alpha", self.alpha, allow_zero=True),
            "max_iters": count("max_iters", self.max_iters),
            "tol": scaled("tol", self.tol),
            "max_substep": scaled("max_substep", self.max_substep),
            "posture_weight": positive("posture_weight", self.posture_weight, allow_zero=True),
            "error_damping": positive("error_damping", self.error_damping, allow_zero=True),
            "max_step": positive("max_step", self.max_step),
            "max_error": scaled("max_error", self.max_error),
            "orientation_length": scaled("orientation_length", self.orientation_length),
            "orientation_tol": positive("orientation_tol", self.orientation_tol),
        }
        if float(self.posture_weight) > 1:
            raise ValueError(f"posture_weight must be in [0, 1], got {self.posture_weight!r}")
        for name, value in checked.items():  # plain floats and ints (np.int64(7) → 7)
            object.__setattr__(self, name, value)

    def resolved(self, size: float) -> IKSettings:
        """These settings with every ``None`` that means "scaled to the model" replaced for a model of size L =
        ``size`` (``max_substep`` None stays: no sub-steps)."""
        return dataclasses.replace(
            self,
            alpha=ALPHA_SCALE * size**2 if self.alpha is None else self.alpha,
            tol=TOL_SCALE * size if self.tol is None else self.tol,
            max_error=size if self.max_error is None else self.max_error,
            orientation_length=size if self.orientation_length is None else self.orientation_length,
        )


def model_size(model: mujoco.MjModel, rest_data: mujoco.MjData | None = None) -> float:
    """L: the bounding-box diagonal of the rest pose's joint bodies, sites and (if any) skin mesh vertices (1 for
    a model of one point). ``rest_data``: an ``MjData`` of ``model`` in the rest pose with its kinematics run, if
    the caller has one (else one is made)."""
    data = rest_data
    if data is None:
        data = mujoco.MjData(model)
        reset_to_rest(model, data)
    points = [data.xpos[1:], data.site_xpos]
    for geom in range(model.ngeom):
        mesh = model.geom_dataid[geom]
        if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH and mesh >= 0:
            start, vertices = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            local = model.mesh_vert[start : start + vertices].astype(np.float64)
            points.append(local @ data.geom_xmat[geom].reshape(3, 3).T + data.geom_xpos[geom])
    stacked = np.vstack(points)
    size = float(np.linalg.norm(stacked.max(axis=0) - stacked.min(axis=0)))
    return size if size > 0 else 1.0
