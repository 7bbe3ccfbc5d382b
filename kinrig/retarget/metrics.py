"""Retargeting metrics: how the feet of a clip meet the ground, how its joints move, how smooth its paths are.

Pure numpy over arrays sampled at ``fps`` frames a second: positions (T, …, 3) in the character's frame and
units (the root's travel included), ``up`` the character's up axis (a unit vector), g the ground's height
along it. Lengths are in leg lengths L (:func:`leg_length`: the rest pose's root height above its feet), so
characters and robots of any size compare; speeds in L per second. P(x) = x − (x·up) up is the horizontal
part of a vector, and ẋ(t) the central difference (x(t+1) − x(t−1))·fps/2 (one-sided at the ends).

**Contacts** (from the capture alone). For each foot, z(t) is the height of the capture's foot at its lowest
(the foot joint and the joints below it: toe, toe tip), g_c = min over t and both feet of z the capture's
ground, and v(t) = |P(ṗ(t))| the foot joint's horizontal speed. The foot is planted in frame t when

    z(t) − g_c ≤ CONTACT_HEIGHT · L    and    v(t) ≤ CONTACT_SPEED · L/s,

then gaps between planted runs shorter than CONTACT_MIN_S seconds are filled and planted runs shorter than
that dropped (:func:`contact_frames`). The speed test tells a planted foot (its joint moving only as its
heel and toe roll) from a swinging one; the height test keeps a foot held still in the air (a hop's apex)
from counting. How the thresholds were chosen: docs/clips.md.

**Skate**: v(t) of the retargeted foot joint in the planted frames, mean and max (:func:`skate`), beside the
same of the capture's foot: the retargeted foot should slide no more than the capture's, ideally not at all.

**Floating**: max(0, y(t) − g) in the planted frames, y(t) the height of the retargeted foot's lowest point
(:mod:`kinrig.retarget.feet`), mean and max (:func:`floating`). **Penetration**: max over every frame of
max(0, g − y(t)) (:func:`penetration`).

**Limits**: max over frames and DOFs of max(0, lower − q, q − upper), degrees (:func:`limit_excess`).
**Velocity**: ω(t) = |q(t+1) − q(t)|·fps per DOF, degrees a second: the largest, and the largest
max(0, ω − ω_max) over the DOFs that have a speed limit ω_max (:func:`speed_excess`).

**Jitter**: J = mean_t |p(t+3) − 3p(t+2) + 3p(t+1) − p(t)| / L, the mean third difference of a handle's path
(:func:`jitter`): smooth motion has small third differences, noise and shakes large ones. Compared with the
capture's joint that handle follows, J_retarget / J_capture above 1 means the retargeting added shakes.
"""

from __future__ import annotations

import numpy as np

from kinrig.core.arrays import FloatArray

#: a planted foot is at most this far above the capture's ground (leg lengths)
CONTACT_HEIGHT = 0.1
#: and its joint moves horizontally at most this fast (leg lengths a second)
CONTACT_SPEED = 0.3
#: planted runs (and the gaps between them) shorter than this are dropped (filled), seconds
CONTACT_MIN_S = 0.05


def leg_length(root: FloatArray, feet: FloatArray, up: FloatArray) -> float:
    """L: the height of ``root`` (3,) above the mean of ``feet`` (n, 3) along ``up`` (the rest pose's)."""
    return float((root - feet.mean(axis=0)) @ up)


def horizontal(vectors: FloatArray, up: FloatArray) -> FloatArray:
    """P(x): ``vectors`` (…, 3) without their component along ``up``."""
    return np.asarray(vectors - np.multiply.outer(vectors @ up, up))


def horizontal_speed(path: FloatArray, up: FloatArray, fps: float) -> FloatArray:
    """|P(ṗ(t))| of ``path`` (T, …, 3): (T, …), central differences (one-sided at the ends)."""
    if len(path) < 2:
        return np.zeros(path.shape[:-1])
    velocity = np.gradient(path, axis=0) * fps
    return np.asarray(np.linalg.norm(horizontal(velocity, up), axis=-1))


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The [start, stop) frame ranges where the boolean ``mask`` (T,) is True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))


def contact_frames(
    height: FloatArray,
    speed: FloatArray,
    leg: float,
    fps: float,
    *,
    max_height: float = CONTACT_HEIGHT,
    max_speed: float = CONTACT_SPEED,
    min_s: float = CONTACT_MIN_S,
) -> np.ndarray:
    """(T,) True where a foot is planted (module docstring): ``height`` (T,) above the capture's ground,
    ``speed`` (T,) horizontal, in model units (and a second), ``leg`` L."""
    planted = (height <= max_height * leg) & (speed <= max_speed * leg)
    shortest = max(1, round(min_s * fps))
    spans = runs(planted)
    for (_, stop), (start, _) in zip(spans[:-1], spans[1:], strict=True):
        if start - stop < shortest:
            planted[stop:start] = True
    for start, stop in runs(planted):
        if stop - start < shortest:
            planted[start:stop] = False
    return planted


def skate(speed: FloatArray, planted: np.ndarray, leg: float) -> tuple[float, float]:
    """(mean, max) of ``speed`` (T,) over the planted frames, in L/s (nan, nan without any)."""
    if not planted.any():
        return float("nan"), float("nan")
    chosen = speed[planted] / leg
    return float(chosen.mean()), float(chosen.max())


def floating(lowest: FloatArray, planted: np.ndarray, ground: float, leg: float) -> tuple[float, float]:
    """(mean, max) of max(0, y − g) over the planted frames, ``lowest`` y (T,) heights, in L."""
    if not planted.any():
        return float("nan"), float("nan")
    above = np.maximum(lowest[planted] - ground, 0.0) / leg
    return float(above.mean()), float(above.max())


def penetration(lowest: FloatArray, ground: float, leg: float) -> tuple[float, int]:
    """(depth, frame): the largest max(0, g − y) over the frames, in L, and the first frame that has it."""
    below = np.maximum(ground - lowest, 0.0) / leg
    frame = int(np.argmax(below))
    return float(below[frame]), frame


def limit_excess(angles: FloatArray, lower: FloatArray, upper: FloatArray) -> tuple[float, int, int]:
    """(excess, frame, dof): the largest max(0, lower − q, q − upper) over ``angles`` (T, D) and the DOFs'
    ranges (D,) (±inf for a DOF without one), in their units."""
    excess = np.maximum(np.maximum(lower - angles, angles - upper), 0.0)
    frame, dof = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return float(excess[frame, dof]), int(frame), int(dof)


def joint_speeds(angles: FloatArray, fps: float) -> FloatArray:
    """(T − 1, D): ω = |q(t+1) − q(t)|·fps of ``angles`` (T, D), their units a second."""
    return np.asarray(np.abs(np.diff(angles, axis=0)) * fps)


def speed_excess(speeds: FloatArray, limits: FloatArray) -> tuple[float, int, int]:
    """(excess, frame, dof): the largest max(0, ω − ω_max) over ``speeds`` (T − 1, D) and the DOFs' limits
    (D,) (inf for a DOF without one); frame is the later of the pair."""
    if not speeds.size:
        return 0.0, 0, 0
    excess = np.maximum(speeds - limits, 0.0)
    frame, dof = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return float(excess[frame, dof]), int(frame) + 1, int(dof)


def jitter(paths: FloatArray, leg: float) -> FloatArray:
    """(k,) J = mean_t |Δ³p(t)| / L of each path of ``paths`` (T, k, 3); zeros with fewer than 4 frames."""
    if len(paths) < 4:
        return np.zeros(paths.shape[1])
    third = paths[3:] - 3 * paths[2:-1] + 3 * paths[1:-2] - paths[:-3]
    return np.asarray(np.linalg.norm(third, axis=-1).mean(axis=0) / leg)
