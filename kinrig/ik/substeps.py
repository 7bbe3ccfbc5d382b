"""Sub-stepping: a long target move split into short pieces, each solved from the last.

For handles now at p and targets t, with the longest handle move D = maxₕ ‖t_h − p_h‖ and a piece length
ℓ, the pieces are m = ⌈D / ℓ⌉ intermediate targets on the straight lines from p to t,

    t⁽ⁱ⁾ = p + (t − p) · i / m,   i = 1 … m,

so no handle's target moves more than ℓ between pieces. Each piece starts where the last one ended, which
keeps the linearisation of every IK step valid and the pose continuous along the move.

Orientation targets move along the geodesic at the same fractions (:func:`kinrig.ik.frames.slerp`); their
turn counts towards D as angle × the solver's ``orientation_length``.

Only the first ``reach`` of a move is split (the solver passes twice the model's size): no pose follows a
target further than that, so beyond it one last piece goes straight to the target. This keeps the number of
pieces bounded for a target thrown far away.
"""

from __future__ import annotations

import math

import numpy as np

from kinrig.core.arrays import FloatArray


def longest_move(start: FloatArray, end: FloatArray) -> float:
    """D = maxₕ ‖end_h − start_h‖."""
    return float(np.sqrt(((end - start) ** 2).sum(axis=1).max(initial=0.0)))


def piece_count(start: FloatArray, end: FloatArray, max_length: float, reach: float = math.inf) -> int:
    """The number of pieces: ⌈min(D, reach) / max_length⌉ (at least 1), plus one when D > reach."""
    move = longest_move(start, end)
    covered = min(move, reach)
    return max(1, math.ceil(covered / max_length)) + (1 if move > reach else 0)


def substep_fractions(move: float, max_length: float, reach: float = math.inf) -> list[float]:
    """The fractions i/m of a move of length D = ``move`` at which the pieces end (the last is exactly 1.0)."""
    if move == 0.0:
        return [1.0]
    covered = min(move, reach)
    count = max(1, math.ceil(covered / max_length))
    fractions = [covered / move * i / count for i in range(1, count + 1)]
    return [*(f for f in fractions if f < 1.0), 1.0]


def substep_targets(start: FloatArray, end: FloatArray, max_length: float, reach: float = math.inf) -> list[FloatArray]:
    """The intermediate targets t⁽¹⁾ … t⁽ᵐ⁾ (the last is ``end`` itself)."""
    fractions = substep_fractions(longest_move(start, end), max_length, reach)
    return [start + (end - start) * f if f < 1.0 else np.array(end, dtype=np.float64) for f in fractions]
