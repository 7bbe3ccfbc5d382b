"""Inverse kinematics on MuJoCo site Jacobians.

    from kinrig.ik import IKSolver, VertexHandle
    solver = IKSolver(model)                     # the model's handles, damped least squares
    result = solver.solve(data, targets)         # targets (k, 3), world positions; in place on data.qpos
    result.converged, result.status              # Status.WITHIN_TOLERANCE, ITERATION_CAP, STATIONARY, ...
    solver.set_orientation(0); solver.pin(0)     # handle 0 holds an orientation too; joint 0 is frozen
    result = solver.solve(data, targets, quats)  # quats (k, 4) w x y z, world orientations
    track = solver.follow(data, clip_targets)    # (F, k, 3): frame by frame, each warm-started from the last
    IKSolver(load_robot_rig("robot.xml").model)  # any robot MJCF (kinrig.io.robot_rig): its hands, feet, head

Modules, one concept each: :mod:`~kinrig.ik.solver` (the solver: its parts and settings),
:mod:`~kinrig.ik.settings` (the scalar settings, validated), :mod:`~kinrig.ik.result` (what a solve reports),
:mod:`~kinrig.ik.rows` (the stacked residual and Jacobian), :mod:`~kinrig.ik.levenberg` (the iteration: damping,
acceptance, how it ends), :mod:`~kinrig.ik.joint_step` (the step with stiffness, posture and ranges),
:mod:`~kinrig.ik.sequence` (solve, follow, sub-steps, warm starts), :mod:`~kinrig.ik.handles` (joint-site and
vertex handles, their Jacobians), :mod:`~kinrig.ik.steps` (dls / pinv / transpose step rules, ``METHODS``),
:mod:`~kinrig.ik.limits` (joint ranges), :mod:`~kinrig.ik.coordinates` (θ ⊕ Δθ for balls and free joints),
:mod:`~kinrig.ik.substeps` (splitting long moves),
:mod:`~kinrig.ik.stiffness` (per-DOF stiffness, the default rule, limbs), :mod:`~kinrig.ik.frames`
(orientation errors, slerp). Why the rules are as they are, with measurements: ``docs/ik.md``.
"""

from kinrig.ik.handles import HandleSet, VertexHandle
from kinrig.ik.result import IKResult, Status, Track
from kinrig.ik.settings import IKSettings, model_size
from kinrig.ik.solver import IKSolver
from kinrig.ik.steps import METHODS

__all__ = [
    "METHODS",
    "HandleSet",
    "IKResult",
    "IKSettings",
    "IKSolver",
    "Status",
    "Track",
    "VertexHandle",
    "model_size",
]
