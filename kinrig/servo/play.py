"""Can the servos follow a clip? The speed check (and stretch) ``kinrig puppet --play`` runs before moving.

Clips are read by :mod:`kinrig.io.clip` (the one reader). Between frames k and k+1 servo s turns at

    v_s,k = |θ_s(t_k+1) − θ_s(t_k)| / (t_k+1 − t_k)      θ clamped to [min_angle, max_angle], degrees

(the pose is interpolated linearly, so the speed is constant within a segment and the mirror's samples
never exceed it). The clip fits when every v_s,k ≤ max_speed_s. Otherwise :func:`stretched` by the ratio
r = max v_s,k / max_speed_s makes the fastest servo exactly as fast as it may turn and every other slower.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import InputError
from kinrig.io.clip import Clip
from kinrig.servo.config import ServoConfig


@dataclass(frozen=True)
class TooFast:
    """The fastest turn a clip asks of any servo: ``servo`` at ``speed`` °/s from ``start`` to ``end`` (s)."""

    servo: ServoConfig
    start: float
    end: float
    speed: float  # degrees of joint angle per second

    @property
    def ratio(self) -> float:
        """speed / max_speed: above 1 the servo cannot follow (the stretch --fit applies)."""
        return self.speed / self.servo.max_speed

    def __str__(self) -> str:
        return (
            f"{self.servo.label} would turn at {self.speed:.4g}°/s between t = {self.start:.4g} and "
            f"{self.end:.4g} s, {100.0 * (self.ratio - 1.0):.3g} % over its max_speed {self.servo.max_speed:g}°/s"
        )


def fastest_servo(clip: Clip, servos: list[ServoConfig], index: IntArray, rest: FloatArray) -> TooFast | None:
    """The segment and servo with the largest speed / max_speed (module docstring); None for a single pose.
    ``index`` and ``rest`` are each servo's qpos address and rest value
    (:func:`~kinrig.servo.worker.dof_addresses`)."""
    if clip.num_frames < 2:
        return None
    low = np.array([s.min_angle for s in servos])
    high = np.array([s.max_angle for s in servos])
    limit = np.array([s.max_speed for s in servos])
    angles = np.clip(np.degrees(clip.qpos[:, index] - rest), low, high)  # (T, servos)
    speeds = np.abs(np.diff(angles, axis=0)) / np.diff(clip.times)[:, None]  # (T-1, servos)
    row, k = np.unravel_index(int(np.argmax(speeds / limit)), speeds.shape)
    start, end = float(clip.times[row]), float(clip.times[row + 1])
    return TooFast(servos[k], start, end, float(speeds[row, k]))


def stretched(clip: Clip, factor: float) -> Clip:
    """The same poses ``factor`` times slower (times scaled about the first; the frame rate follows)."""
    times = clip.times[0] + (clip.times - clip.times[0]) * factor
    return replace(clip, times=times, fps=None if clip.fps is None else clip.fps / factor)


def fit_to_servos(
    clip: Clip, servos: list[ServoConfig], index: IntArray, rest: FloatArray, path: str | Path, fit: bool
) -> tuple[Clip, float, TooFast | None]:
    """(clip to play, stretch factor applied, the fastest servo of the clip as given).

    A clip some servo cannot follow raises InputError naming the servo, the time and the excess, unless
    ``fit``: then it comes back stretched by the ratio (factor 1 when it already fits).
    """
    fastest = fastest_servo(clip, servos, index, rest)
    if fastest is None or fastest.ratio <= 1.0:
        return clip, 1.0, fastest
    if not fit:
        raise InputError(path, f"{fastest} (--fit plays it {fastest.ratio:.3g}× slower)")
    factor = math.nextafter(fastest.ratio, math.inf)  # rounding must not leave it a hair too fast
    return stretched(clip, factor), factor, fastest
