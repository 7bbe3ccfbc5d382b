"""mink, the IK peer of ``ik`` and ``retarget``, set up one way: the same targets, the same stopping rule.

A :class:`MinkPeer` holds one ``mink.FrameTask`` per handle site (position cost 1; orientation cost 1 when it
follows orientations too, else 0) on a ``mink.Configuration`` of the same MuJoCo model kinrig solves on.
One iteration is ``mink.solve_ik`` with daqp and dt = 1 (a whole Gauss–Newton step, as kinrig takes) with
Levenberg–Marquardt damping :data:`DAMPING`, then ``integrate_inplace``. :meth:`MinkPeer.follow` stops, as
kinrig's solver does, once every handle is within ``tol`` of its target (and within ``turn_tol`` radians of
its orientation, when given), or after ``max_iters`` iterations. The configuration's limits are mink's
default: the model's joint ranges.

mink is the ``bench`` extra; constructing a peer without it raises ImportError, which the benchmarks catch to
print their kinrig figures alone.
"""

from __future__ import annotations

import mujoco
import numpy as np

from kinrig.ik.frames import angle_between

#: mink's Levenberg–Marquardt damping: the fewest iterations among 1e-6 … 1e-2 on the IK benchmark's cases
DAMPING = 1e-4


class MinkPeer:
    """mink driving the sites ``sites`` of ``model`` to position (and orientation) targets."""

    def __init__(self, model: mujoco.MjModel, sites: np.ndarray, orientation_cost: float = 0.0) -> None:
        import mink

        self._mink = mink
        self.sites = np.asarray(sites)
        self.bodies = model.site_bodyid[self.sites]
        self.configuration = mink.Configuration(model)
        self.tasks = [
            mink.FrameTask(model.site(s).name, "site", position_cost=1.0, orientation_cost=orientation_cost)
            for s in self.sites
        ]

    def start(self, qpos: np.ndarray) -> None:
        """Put the configuration at ``qpos`` (mink runs mj_kinematics and mj_comPos)."""
        self.configuration.update(qpos)

    def aim(self, positions: np.ndarray, quats: np.ndarray | None = None) -> None:
        """Each task's target: ``positions`` (k, 3), with orientations ``quats`` (k, 4; w x y z) if given."""
        SE3, SO3 = self._mink.SE3, self._mink.SO3
        if quats is None:
            for task, point in zip(self.tasks, positions, strict=True):
                task.set_target(SE3.from_translation(point))
        else:
            for task, point, quat in zip(self.tasks, positions, quats, strict=True):
                task.set_target(SE3.from_rotation_and_translation(SO3(quat), point))

    def step(self) -> None:
        """One iteration: a full step (dt = 1) of mink's damped QP solution."""
        velocity = self._mink.solve_ik(self.configuration, self.tasks, 1.0, "daqp", damping=DAMPING)
        self.configuration.integrate_inplace(velocity, 1.0)

    def errors(self, positions: np.ndarray) -> np.ndarray:
        """(k,) each site's distance to its target position."""
        return np.linalg.norm(positions - self.configuration.data.site_xpos[self.sites], axis=1)

    def follow(
        self,
        positions: np.ndarray,
        tol: float,
        max_iters: int,
        quats: np.ndarray | None = None,
        turn_tol: float = np.inf,
    ) -> tuple[int, bool]:
        """Iterate from the current configuration towards the targets: (iterations, converged)."""
        self.aim(positions, quats)
        data, tol2 = self.configuration.data, tol * tol
        for iteration in range(max_iters + 1):
            error = positions - data.site_xpos[self.sites]
            if ((error * error).sum(axis=1) <= tol2).all() and (
                quats is None or (angle_between(data.xquat[self.bodies], quats) <= turn_tol).all()
            ):
                return iteration, True
            if iteration == max_iters:
                break
            self.step()
        return max_iters, False
