"""Inverse kinematics on MuJoCo site Jacobians (see :mod:`kinrig.ik.solver` for the math).

    from kinrig.ik import IKSolver, VertexHandle
    solver = IKSolver(model)                     # the model's handles, damped least squares
    result = solver.solve(data, targets)         # targets (k, 3), world positions; in place on data.qpos
    solver.set_orientation(0); solver.pin(0)     # handle 0 holds an orientation too; joint 0 is frozen
    result = solver.solve(data, targets, quats)  # quats (k, 4) w x y z, world orientations
    track = solver.follow(data, clip_targets)    # (F, k, 3): frame by frame, each warm-started from the last

Modules: :mod:`~kinrig.ik.handles` (joint-site and vertex handles, their Jacobians), :mod:`~kinrig.ik.steps`
(dls / pinv / transpose step rules, ``METHODS``), :mod:`~kinrig.ik.limits` (joint ranges),
:mod:`~kinrig.ik.substeps` (splitting long moves), :mod:`~kinrig.ik.stiffness` (per-DOF stiffness, the default
rule, limbs), :mod:`~kinrig.ik.frames` (orientation errors, slerp), :mod:`~kinrig.ik.solver` (the iteration).
"""

from kinrig.ik.handles import HandleSet, VertexHandle
from kinrig.ik.solver import IKResult, IKSolver, Track, model_size
from kinrig.ik.steps import METHODS

__all__ = ["METHODS", "HandleSet", "IKResult", "IKSolver", "Track", "VertexHandle", "model_size"]
