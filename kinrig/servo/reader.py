"""The puppet as an input device: torque off, present positions → joint angles → qpos.

θ = (tick − zero_offset) / (direction · gear_ratio · resolution / 2π) and qpos = rest + θ for each bound
DOF (the inverse of the mirror's mapping, :mod:`kinrig.servo.config`).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.servo.config import PuppetConfig
from kinrig.servo.driver import PortGone, ServoError
from kinrig.servo.worker import BusWorker


class PuppetReader(BusWorker):
    """Reads a limp puppet in its own thread; ``apply(qpos)`` poses a model from the newest reading."""

    thread_name = "servo-reader"
    default_rate_hz = 50.0

    def _prepare(self) -> None:
        self._lock = threading.Lock()
        self._angles = np.full(len(self.servos), np.nan)
        self._stamp = 0.0
        self.reads = 0

    def connect(self) -> None:
        """Open, check ids and models, torque off everywhere (so the puppet can be posed by hand)."""
        driver = self.driver
        if not driver.connected:
            driver.open()
        try:
            driver.check()
            failed = driver.set_torque(False)
            if failed:
                raise ServoError(f"servos {failed} did not turn torque off")
        except BaseException:
            driver.close()
            raise
        self._read()

    def _read(self) -> None:
        present = self.driver.read_positions()
        self.reads += 1
        if not present:
            return
        ticks = np.array([present.get(i, np.nan) for i in self.ids], dtype=np.float64)
        angles = (ticks - self.offset) / self.slope
        with self._lock:
            self._angles = np.where(np.isfinite(angles), angles, self._angles)
            self._stamp = time.monotonic()

    def step(self) -> None:
        started = time.perf_counter()
        self.cycles += 1
        try:
            if not self.driver.connected and not self._try_reconnect():
                return
            self._read()
        except PortGone as err:
            self.driver.lost(err)
        except ServoError as err:
            self.driver.note(f"read {self.cycles}: {err}")
        finally:
            self._time_cycle(started)

    def angles(self) -> tuple[NDArray[np.float64], float]:
        """(joint angles in radians from rest, one per servo — NaN until first read; monotonic time read)."""
        with self._lock:
            return self._angles.copy(), self._stamp

    def read(self) -> NDArray[np.float64]:
        """One synchronous reading (connects first if needed; not while the thread runs)."""
        if self.running:
            return self.angles()[0]
        if not self.driver.connected:
            self.connect()
        else:
            self._read()
        return self.angles()[0]

    def apply(self, qpos: NDArray[np.float64]) -> bool:
        """Write rest + θ into the bound DOFs of ``qpos`` (in place); False if nothing was read yet."""
        index, rest = self._require_bound()
        angles, _ = self.angles()
        known = np.isfinite(angles)
        qpos[index[known]] = rest[known] + angles[known]
        return bool(known.any())

    def stats(self) -> dict[str, Any]:
        stats = self.base_stats()
        stats.update(reads=self.reads, servos=len(self.servos))
        return stats


def read_puppet_pose(
    config: PuppetConfig | str | Path,
    port: str | None,
    model: mujoco.MjModel,
    qpos: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """One reading of the puppet (torque goes off) as a qpos of ``model`` (rest pose where no servo is)."""
    from kinrig.core.pose import rest_qpos

    reader = PuppetReader(config, port)
    reader.bind(model)
    out = rest_qpos(model) if qpos is None else qpos
    try:
        reader.read()
        reader.apply(out)
    finally:
        reader.shutdown()
    return out
