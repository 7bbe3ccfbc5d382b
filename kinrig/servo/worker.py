"""The thread that owns a bus: connect, run a fixed-rate cycle, reconnect, shut down safely.

One thread per bus (the SDK's ``is_using`` is no lock). The loop runs ``step()`` every 1/rate seconds
on a monotonic schedule; an overrun restarts the schedule (no burst of catch-up cycles). ``start()``
returns once the bus is connected (or raises what connecting raised); ``stop()`` ends the loop and runs
``shutdown()`` in the bus thread. The process exiting (atexit) stops it too. Signals are the program's
business, not this library's: a command that wants SIGTERM to turn torque off makes SIGTERM raise
SystemExit in its main thread (``kinrig puppet`` does), so ``with`` blocks and ``finally`` clauses run.
"""

from __future__ import annotations

import atexit
import collections
import math
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.errors import KinrigError
from kinrig.core.naming import RigIndex, dof_hinge
from kinrig.servo.config import PuppetConfig, load_puppet_config
from kinrig.servo.driver import Driver, PortGone, ServoError


def dof_address(model: mujoco.MjModel, dof: str, index: RigIndex | None = None) -> int:
    """qpos address of hinge ``dof`` (:func:`kinrig.core.naming.dof_hinge`: its own name, or ``joint_<i>_<axis>``);
    KinrigError naming the DOF if absent."""
    try:
        return int(model.jnt_qposadr[dof_hinge(model, dof, index)])
    except ValueError as err:
        raise KinrigError(f"{err} (named in the puppet config)") from None


def dof_addresses(model: mujoco.MjModel, dofs: list[str]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(qpos address, rest value) of each DOF in ``dofs`` (see :func:`dof_address`)."""
    from kinrig.core.pose import rest_qpos

    try:
        index: RigIndex | None = RigIndex.from_model(model)
    except ValueError:
        index = None  # not a kinrig model: hinge names only
    addresses = np.array([dof_address(model, dof, index) for dof in dofs], dtype=np.int64)
    return addresses, rest_qpos(model)[addresses].copy()


W = TypeVar("W", bound="BusWorker")


class BusWorker:
    """Base of :class:`~kinrig.servo.mirror.Mirror` and :class:`~kinrig.servo.reader.PuppetReader`."""

    thread_name = "servo-bus"
    #: the cycle rate when none is given (None: the config's ``[bus] rate_hz``)
    default_rate_hz: float | None = None

    def __init__(
        self,
        config: PuppetConfig | str | Path,
        port: str | None = None,
        rate_hz: float | None = None,
        *,
        wait_s: float = 0.002,
    ) -> None:
        self.config = config if isinstance(config, PuppetConfig) else load_puppet_config(config)
        if rate_hz is None:
            rate_hz = self.default_rate_hz if self.default_rate_hz is not None else self.config.bus.rate_hz
        self.rate_hz = float(rate_hz)
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise KinrigError(f"rate_hz must be > 0, got {rate_hz}")
        self.dt = 1.0 / self.rate_hz
        self.driver = Driver(self.config, port, wait_s=wait_s)
        self.servos = self.config.servos
        self.ids = self.config.ids
        # the servo mapping tick = offset + slope · θ (θ: joint angle from rest, radians), shared by both directions
        self.offset = np.array([s.zero_offset for s in self.servos], dtype=np.float64)
        self.slope = np.array([s.ticks_per_rad for s in self.servos])
        self.qpos_index: NDArray[np.int64] | None = None
        self.qpos_rest: NDArray[np.float64] | None = None
        self.cycles = 0
        self.overruns = 0
        self.cycle_ms: collections.deque[float] = collections.deque(maxlen=1000)
        self.error: BaseException | None = None  # what ended the thread, if not stop()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._connected_once = False
        self._prepare()

    # -- binding to a model -------------------------------------------------------------------------------
    def bind(self: W, model: mujoco.MjModel) -> W:
        """Resolve each servo's DOF (``joint_<i>_<axis>``) to a qpos address of ``model``."""
        self.qpos_index, self.qpos_rest = dof_addresses(model, [s.dof for s in self.servos])
        return self

    def _require_bound(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        if self.qpos_index is None or self.qpos_rest is None:
            raise KinrigError("bind(model) first: qpos needs the model's DOF addresses")
        return self.qpos_index, self.qpos_rest

    # -- to be provided by subclasses ---------------------------------------------------------------------
    def _prepare(self) -> None:
        """Set up what a subclass keeps (the end of ``__init__``)."""

    def connect(self) -> None:
        raise NotImplementedError

    def step(self) -> None:
        raise NotImplementedError

    def shutdown(self) -> None:
        self.driver.close()

    # -- reconnecting -------------------------------------------------------------------------------------
    def _try_reconnect(self) -> bool:
        """One reconnect attempt if one is due: reopen, check, re-run connect(); True when back."""
        if not self.driver.reconnect_due():
            return False
        try:
            self.connect()
        except (ServoError, PortGone) as err:
            self.driver.close()
            self.driver.note(f"reconnect failed: {err}")
            return False
        self.driver.fault("reconnect", None, f"{self.driver.port_name} is back")
        return True

    # -- the thread ---------------------------------------------------------------------------------------
    def start(self: W) -> W:
        if self._thread is not None:
            raise KinrigError("already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()
        self._ready.wait()
        if self.error is not None:
            error, self.error = self.error, None
            self._thread.join()
            self._thread = None
            raise error
        atexit.register(self.stop)
        return self

    def stop(self) -> None:
        """End the loop and shut the bus down (idempotent)."""
        thread = self._thread
        if thread is None:
            return
        self._stop.set()
        thread.join()
        self._thread = None
        atexit.unregister(self.stop)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self: W) -> W:
        return self.start()

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            self.connect()
        except BaseException as err:  # handed to start()'s caller
            self.error = err
            self.driver.close()
            self._ready.set()
            return
        self._ready.set()
        schedule = time.monotonic()
        try:
            while not self._stop.is_set():
                self.step()
                schedule += self.dt
                delay = schedule - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                else:
                    self.overruns += 1
                    schedule = time.monotonic()
        except BaseException as err:
            self.error = err
        finally:
            self.shutdown()

    def _time_cycle(self, started: float) -> None:
        self.cycle_ms.append((time.perf_counter() - started) * 1000.0)

    def base_stats(self) -> dict[str, Any]:
        driver = self.driver
        times = sorted(self.cycle_ms)
        return {
            "cycles": self.cycles,
            "connected": driver.connected,
            "faults": dict(driver.faults),
            "faults_by_id": {kind: dict(ids) for kind, ids in driver.faults_by_id.items()},
            "events": [str(e) for e in list(driver.events)[-20:]],
            "overruns": self.overruns,
            "cycle_ms_median": times[len(times) // 2] if times else 0.0,
            "cycle_ms_max": times[-1] if times else 0.0,
            "error": repr(self.error) if self.error else None,
        }
