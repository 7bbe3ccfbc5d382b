"""Pose sequences for ``kinrig puppet --play``: a CSV of times and DOF angles.

Format: ``#`` lines are comments; the header names the columns, ``t`` (seconds, increasing) and any
DOFs of the model (``joint_<i>_<axis>``, or a hinge's own name); each row gives the time and the DOF's
angle in degrees, the same Euler angle as the model's qpos (rest pose = the rest keyframe). DOFs without a column
stay at rest. Between rows the pose is interpolated linearly.

Before a sequence moves a servo, :func:`fastest_servo` finds the fastest any servo would have to turn:
between rows k and k+1 servo s turns at

    v_s,k = |θ_s(t_k+1) − θ_s(t_k)| / (t_k+1 − t_k)      θ clamped to [min_angle, max_angle], degrees

(linear interpolation: constant within a segment, and the mirror's samples never exceed it). The sequence
fits when every v_s,k ≤ max_speed_s; otherwise :meth:`PoseSequence.stretched` by the ratio
r = max v_s,k / max_speed_s makes the fastest exactly as fast as its servo may turn, and every other slower.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.errors import InputError, KinrigError
from kinrig.servo.config import ServoConfig
from kinrig.servo.worker import dof_addresses


@dataclass(frozen=True)
class PoseSequence:
    times: NDArray[np.float64]  # (T,)
    qpos: NDArray[np.float64]  # (T, nq)
    lines: tuple[int, ...] = ()  # the source line of each row, where known

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def at(self, t: float) -> NDArray[np.float64]:
        """The pose at time ``t`` (clamped to the sequence), interpolated linearly between rows."""
        times = self.times
        t = float(np.clip(t, times[0], times[-1]))
        k = int(np.searchsorted(times, t, side="right")) - 1
        if k >= len(times) - 1:
            return self.qpos[-1].copy()
        u = (t - times[k]) / (times[k + 1] - times[k])
        return (1.0 - u) * self.qpos[k] + u * self.qpos[k + 1]

    def stretched(self, factor: float) -> PoseSequence:
        """The same poses, ``factor`` times slower (times scaled about the first)."""
        times = self.times[0] + (self.times - self.times[0]) * factor
        return PoseSequence(times, self.qpos, self.lines)

    def line(self, row: int) -> int | None:
        return self.lines[row] if row < len(self.lines) else None


@dataclass(frozen=True)
class TooFast:
    """The fastest turn a sequence asks of any servo: ``servo`` at ``speed`` °/s from ``time`` (row ``row``)."""

    servo: ServoConfig
    row: int
    time: float
    speed: float  # degrees of joint angle per second

    @property
    def ratio(self) -> float:
        """speed / max_speed: above 1 the servo cannot follow (the stretch --fit applies)."""
        return self.speed / self.servo.max_speed


def fastest_servo(
    sequence: PoseSequence, servos: list[ServoConfig], index: NDArray[np.int64], rest: NDArray[np.float64]
) -> TooFast:
    """The segment and servo with the largest speed / max_speed (see the module docstring); ``index`` and
    ``rest`` are each servo's qpos address and rest value (as :func:`~kinrig.servo.worker.dof_addresses`)."""
    low = np.array([s.min_angle for s in servos])
    high = np.array([s.max_angle for s in servos])
    limit = np.array([s.max_speed for s in servos])
    angles = np.clip(np.degrees(sequence.qpos[:, index] - rest), low, high)  # (T, servos)
    speeds = np.abs(np.diff(angles, axis=0)) / np.diff(sequence.times)[:, None]  # (T-1, servos)
    row, k = np.unravel_index(int(np.argmax(speeds / limit)), speeds.shape)
    return TooFast(servos[k], int(row), float(sequence.times[row]), float(speeds[row, k]))


def fit_to_servos(
    sequence: PoseSequence,
    servos: list[ServoConfig],
    index: NDArray[np.int64],
    rest: NDArray[np.float64],
    path: str | Path,
    fit: bool,
) -> tuple[PoseSequence, float, TooFast]:
    """(sequence to play, stretch factor applied, fastest servo of the original).

    A sequence some servo cannot follow raises InputError at that row naming the servo, the time and the
    excess, unless ``fit``: then it comes back stretched by the ratio (a factor of 1 when it already fits).
    """
    fastest = fastest_servo(sequence, servos, index, rest)
    if fastest.ratio <= 1.0:
        return sequence, 1.0, fastest
    if not fit:
        raise InputError(path, too_fast_message(fastest, sequence), sequence.line(fastest.row + 1))
    factor = math.nextafter(fastest.ratio, math.inf)  # rounding must not leave it a hair too fast
    return sequence.stretched(factor), factor, fastest


def too_fast_message(fastest: TooFast, sequence: PoseSequence) -> str:
    servo = fastest.servo
    end = float(sequence.times[fastest.row + 1])
    return (
        f"{servo.label} would turn at {fastest.speed:.4g}°/s between t = {fastest.time:.4g} and {end:.4g} s, "
        f"{100.0 * (fastest.ratio - 1.0):.3g} % over its max_speed {servo.max_speed:g}°/s "
        f"(--fit plays it {fastest.ratio:.3g}× slower)"
    )


def load_pose_sequence(path: str | Path, model: mujoco.MjModel, rest: NDArray[np.float64]) -> PoseSequence:
    """Read a pose CSV against ``model`` (``rest``: qpos of the DOFs not listed); InputError file:line."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise InputError(path, f"cannot read pose sequence: {err.strerror}") from None
    rows = [(n, line) for n, line in enumerate(lines, 1) if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise InputError(path, "empty pose sequence (expected a header line 't,joint_<i>_<axis>,...')")
    header_line, header = rows[0]
    names = [c.strip() for c in header.split(",")]
    if not names or names[0] != "t":
        raise InputError(path, "the first column must be 't' (seconds)", header_line)
    try:
        addresses = list(dof_addresses(model, names[1:])[0])
    except KinrigError as err:
        raise InputError(path, f"header: {err}", header_line) from None
    times: list[float] = []
    poses: list[NDArray[np.float64]] = []
    numbers: list[int] = []
    for number, line in rows[1:]:
        cells = line.split(",")
        if len(cells) != len(names):
            raise InputError(path, f"expected {len(names)} values, got {len(cells)}", number)
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise InputError(path, f"not a number in {line.strip()!r}", number) from None
        if not np.all(np.isfinite(values)):
            raise InputError(path, "values must be finite", number)
        if times and values[0] <= times[-1]:
            raise InputError(path, f"t = {values[0]} does not increase", number)
        qpos = rest.copy()
        qpos[addresses] = np.radians(values[1:])
        times.append(values[0])
        poses.append(qpos)
        numbers.append(number)
    if not times:
        raise InputError(path, "no poses after the header", header_line)
    if len(times) == 1:  # a single pose: hold it for a moment
        times.append(times[0] + 1.0)
        poses.append(poses[0])
        numbers.append(numbers[0])
    return PoseSequence(np.array(times), np.array(poses), tuple(numbers))
