"""Pose sequences for ``kinrig puppet --play``: a CSV of times and DOF angles.

Format: ``#`` lines are comments; the header names the columns, ``t`` (seconds, increasing) and any
DOFs of the model (``joint_<i>_<axis>``, or a hinge's own name); each row gives the time and the DOF's
angle in degrees, the same Euler angle as the model's qpos (rest pose = the rest keyframe). DOFs without a column
stay at rest. Between rows the pose is interpolated linearly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.errors import InputError, KinrigError
from kinrig.servo.worker import dof_addresses
from kinrig.textfile import read_text


@dataclass(frozen=True)
class PoseSequence:
    times: NDArray[np.float64]  # (T,)
    qpos: NDArray[np.float64]  # (T, nq)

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


def load_pose_sequence(path: str | Path, model: mujoco.MjModel, rest: NDArray[np.float64]) -> PoseSequence:
    """Read a pose CSV against ``model`` (``rest``: qpos of the DOFs not listed); InputError file:line."""
    path = Path(path)
    lines = read_text(path, "pose sequence").splitlines()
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
    if not times:
        raise InputError(path, "no poses after the header", header_line)
    if len(times) == 1:  # a single pose: hold it for a moment
        times.append(times[0] + 1.0)
        poses.append(poses[0])
    return PoseSequence(np.array(times), np.array(poses))
