"""IK solves timed from rest, kinrig's and mink's alike: what the ``ik`` cases and the drags share."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from bench.peers import MinkPeer
from bench.timing import fastest_per_case
from kinrig.core.pose import rest_qpos
from kinrig.ik import IKSolver

Solve = Callable[[Any], tuple[int, bool]]  # a case -> (iterations, converged)


def timed(solve: Solve, targets: list[Any], repeat: int) -> dict[str, Any]:
    """Per case the fastest of ``repeat`` solves; the figures over the cases."""
    best, results = fastest_per_case(solve, targets, repeat)
    iterations = np.array([r[0] for r in results])
    return {
        "converged": int(sum(r[1] for r in results)),
        "median_iters": float(np.median(iterations)),
        "max_iters": int(iterations.max()),
        "ms_per_solve": float(np.median(best) * 1e3),
        "us_per_iter": float(best.sum() / max(iterations.sum(), 1) * 1e6),
    }


def from_rest(solver: IKSolver, frames: bool = False) -> Solve:
    """A solve of ``solver`` from rest on its own data: target (or (positions, quats) with ``frames``)."""
    data = mujoco.MjData(solver.model)
    rest = rest_qpos(solver.model)

    def solve(target: Any) -> tuple[int, bool]:
        data.qpos[:] = rest
        result = solver.solve(data, *target) if frames else solver.solve(data, target)
        return result.iterations, result.converged

    return solve


def mink_from_rest(
    peer: MinkPeer, rest: np.ndarray, tol: float, max_iters: int, turn_tol: float | None = None
) -> Solve:
    """mink's solve from rest: target positions, or (positions, quats) when ``turn_tol`` is given."""

    def solve(target: Any) -> tuple[int, bool]:
        peer.start(rest)
        if turn_tol is not None:
            return peer.follow(target[0], tol, max_iters, target[1], turn_tol)
        return peer.follow(target, tol, max_iters)

    return solve
