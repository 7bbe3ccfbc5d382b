"""Mirror a character's joint angles onto servos: a fixed-rate thread, latest pose wins, safety first.

Each cycle (period dt = 1/rate) turns the newest submitted pose into goal ticks and sends them in one
sync write; every ``read_every`` cycles one sync read of present positions measures the tracking error;
every ``error_poll_every`` cycles (and whenever a status carried the alert bit) Hardware Error Status is
read. For servo s with last goal g and desired tick d (see :mod:`kinrig.servo.config`):

    d' = clamp(round(d), low_s, high_s)          the configured angle limits, in ticks
    g' = g + clamp(d' − g, −step_s, step_s)      step_s = max_speed · dt in ticks

so no command ever leaves [low_s, high_s] or moves more than step_s a cycle, whatever the input (NaN or
infinite angles hold that servo). With no new pose for ``watchdog_s`` every servo holds its goal. On stop
or exit torque goes off unless ``hold=True``.

The second safety layer (``[safety]``, hardware/README.md) works where this process cannot: on connect,
before the first goal, each servo's own Bus Watchdog is armed (``bus_watchdog_ms``) and every cycle's
traffic feeds it, so when the process dies, freezes or loses the adapter the servos stop by themselves.
A servo found tripped (-1) at the first connect stops the start with :class:`WatchdogTripped` (clear it with
``kinrig puppet reset`` or ``reset_watchdog=True``); one tripped while this process runs (after an unplug, or
a stall of the host) is reported, re-armed and taken back from where it stopped. Every ``poll_every``
cycles Present Current feeds the stall guard, and with each error poll Present Temperature feeds the heat
guard (:mod:`kinrig.servo.guard`): a stalled servo's goal is frozen where it is (torque off if it
persists), a hot one is derated (torque off near its limit).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinrig.servo import models as m
from kinrig.servo.config import PuppetConfig
from kinrig.servo.driver import PortGone, ServoError, WatchdogTripped
from kinrig.servo.guard import Action, Guard
from kinrig.servo.worker import BusWorker


class Mirror(BusWorker):
    """Owns a puppet's bus in its own thread and mirrors the newest pose onto it.

    >>> with Mirror("hardware/armadillo_arm.toml", "/dev/ttyUSB0") as mirror:   # doctest: +SKIP
    ...     mirror.bind(model)
    ...     mirror.submit(data.qpos)       # from the viewer loop, as often as you like
    """

    thread_name = "servo-mirror"

    def __init__(
        self,
        config: PuppetConfig | str | Path,
        port: str | None = None,
        rate_hz: float = 100.0,
        hold: bool = False,
        *,
        reset_watchdog: bool = False,
        wait_s: float = 0.002,
    ) -> None:
        super().__init__(config, port, rate_hz, wait_s=wait_s)
        self.hold = hold
        self.reset_watchdog = reset_watchdog  # clear servos found with a tripped Bus Watchdog at connect
        servos = self.servos
        self.low = np.array([s.tick_limits[0] for s in servos], dtype=np.int64)
        self.high = np.array([s.tick_limits[1] for s in servos], dtype=np.int64)
        self.full_step_ticks = np.array([s.step_ticks(self.dt) for s in servos], dtype=np.int64)
        self.step_ticks = self.full_step_ticks.copy()  # lower while the heat guard derates a servo
        self.goal: NDArray[np.int64] | None = None  # last commanded tick of each servo
        self.active = np.ones(len(servos), dtype=bool)  # False: faulted servo left out of the sync write
        self.guard = Guard(servos, self.config.safety)
        self.frozen = np.zeros(len(servos), dtype=bool)  # the stall guard froze its goal
        self.push = np.zeros(len(servos), dtype=np.int64)  # the way a frozen servo was pushing (±1)
        #: (servo id, address) → (item, value): writes the safety layer owes the bus (see _pay)
        self._owed: dict[tuple[int, int], tuple[m.Field, int]] = {}
        self._lock = threading.Lock()
        self._latest: NDArray[np.float64] | None = None
        self._latest_time = 0.0
        self._submitted = 0
        self._holding = False
        self.counts = {"writes": 0, "reads": 0, "clamped": 0, "step_limited": 0, "watchdog_holds": 0}
        self.counts.update({"bad_pose": 0, "recovered": 0, "watchdog_trips": 0})
        self.tracking_error = 0
        self.max_tracking_error = 0
        self.present: dict[int, int] = {}

    # -- input (any thread) -------------------------------------------------------------------------------
    def submit(self, qpos: ArrayLike) -> None:
        """Hand over the newest pose (a model qpos vector; needs :meth:`bind`). Thread-safe; replaces, never queues."""
        index, rest = self._require_bound()
        self.submit_angles(np.asarray(qpos, dtype=np.float64)[index] - rest)

    def submit_angles(self, angles: ArrayLike) -> None:
        """Hand over joint angles (radians from rest), one per servo in config order."""
        values = np.array(angles, dtype=np.float64).reshape(-1)
        if values.shape != (len(self.servos),):
            raise ValueError(f"expected {len(self.servos)} angles (one per servo), got {values.shape[0]}")
        with self._lock:
            self._latest = values
            self._latest_time = time.monotonic()
            self._submitted += 1

    def settle(self, qpos: ArrayLike, timeout: float = 5.0) -> bool:
        """Keep submitting ``qpos`` until every goal reached it and the servos are within 1 tick (True),
        or ``timeout`` seconds passed (False). Needs :meth:`bind` and a running thread."""
        index, rest = self._require_bound()
        angles = np.asarray(qpos, dtype=np.float64)[index] - rest
        wanted = np.clip(np.rint(self.desired_ticks(angles)), self.low, self.high)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.submit_angles(angles)
            reads = self.counts["reads"]
            goal = self.goal
            if goal is not None and np.array_equal(goal, wanted) and self.tracking_error <= 1:
                time.sleep(self.dt * self.config.bus.read_every)
                if self.counts["reads"] > reads and self.tracking_error <= 1:
                    return True
            time.sleep(self.dt)
        return False

    def desired_ticks(self, angles: NDArray[np.float64]) -> NDArray[np.float64]:
        """tick(θ) = zero_offset + direction · gear_ratio · θ · resolution / 2π, per servo (unrounded)."""
        return self.offset + self.slope * angles

    # -- the bus (bus thread, or the caller's thread when it drives step() itself) --------------------------
    def connect(self) -> None:
        """Open, check ids and models, configure limits, arm the Bus Watchdogs, write the present positions
        as goals, torque on: the mirror starts from where the servos are."""
        driver = self.driver
        if not driver.connected:
            driver.open()
        try:
            driver.check()
            self._check_watchdogs()  # before anything is written
            driver.configure()
            for k, servo_id in enumerate(self.ids):  # (a reconnect: configure wrote the full Profile Velocity)
                if self.guard.derated(servo_id):
                    self._owe(servo_id, m.PROFILE_VELOCITY, self._profile_velocity(k))
            driver.alerts.clear()
            errors = driver.sync_read_all(m.HARDWARE_ERROR_STATUS)
            bad = {i: bits for i, bits in errors.items() if bits and i in driver.alerts}
            for servo_id, bits in bad.items():
                self._recover(servo_id, bits)
            limits = driver.sync_read_all(m.TEMPERATURE_LIMIT)
            self.guard.temperature_limit = limits
            present = driver.sync_read_all(m.PRESENT_POSITION)
            self._start_from(present)
            active = [s.id for s, on in zip(self.servos, self.active, strict=True) if on]
            driver.set_watchdogs(self.config.safety.bus_watchdog_ms)  # before the first goal
            self._hold_where_they_are(active)
            refused = driver.set_torque(True, active)
            for servo_id in refused:
                self.active[self.ids.index(servo_id)] = False
        except BaseException:
            driver.close()
            raise
        self._connected_once = True

    def _check_watchdogs(self) -> None:
        """Servos stopped by their Bus Watchdog: an error at the first connect (unless ``reset_watchdog``),
        reported and cleared on a reconnect (this process knows why: the port was gone)."""
        tripped = self.driver.tripped_watchdogs()
        if not tripped:
            return
        labels = ", ".join(self.config.servo(i).label for i in tripped)
        if self._connected_once or self.reset_watchdog:
            for servo_id in tripped:
                why = "while the port was gone" if self._connected_once else "before this run (reset asked for)"
                self.driver.fault("watchdog", servo_id, f"Bus Watchdog had tripped {why}: cleared")
            return
        where = f" --port {self.driver.port_name}"
        config = self.config.path or "CONFIG"
        raise WatchdogTripped(
            f"{len(tripped)} servo(s) stopped by their Bus Watchdog (-1): {labels}. An earlier run ended "
            f"without shutting down (killed, frozen or unplugged). Check the puppet, then clear them with "
            f"'kinrig puppet reset {config}{where}'",
            tripped,
        )

    def _start_from(self, present: dict[int, int]) -> None:
        """Step limits count from where the servos are (clamped into their limits)."""
        ticks = np.array([present.get(i, 0) for i in self.ids], dtype=np.int64)
        outside = (ticks < self.low) | (ticks > self.high)
        for k in np.flatnonzero(outside):
            self.driver.note(f"{self.servos[k].label} starts at tick {ticks[k]}, outside {self.low[k]}…{self.high[k]}")
        self.goal = np.clip(ticks, self.low, self.high)
        self.present = dict(present)

    def _hold_where_they_are(self, ids: list[int]) -> None:
        """Goal := the start goal (present, clamped into the limits) before torque goes on: a servo keeps the
        Goal Position it was last given while torque was off (the e-Manual), so without this a stale goal
        from an earlier run, or a puppet posed by hand, would make the shaft turn to it when torque comes on."""
        assert self.goal is not None
        if ids:
            self.driver.write_goals({i: int(self.goal[self.ids.index(i)]) for i in ids})

    def _recover(self, servo_id: int, bits: int) -> None:
        """A servo raised a hardware alert: reboot it and take it back from its present position."""
        k = self.ids.index(servo_id)
        self.driver.fault("hardware_error", servo_id, m.describe_hardware_error(bits))
        self.driver.alerts.pop(servo_id, None)
        if not self.config.bus.recover_alerts or self.guard.state[servo_id].off:
            self.active[k] = False  # (the stall or heat guard turned it off: it stays off)
            return
        try:
            self.driver.reboot(servo_id)
            for _ in range(20):  # a real servo needs a moment to boot
                try:
                    self.driver.ping(servo_id)
                    break
                except ServoError:
                    time.sleep(0.05)
            self.driver.write(servo_id, m.PROFILE_VELOCITY, self._profile_velocity(k))
            if self.goal is not None:  # a reboot restores the RAM: the Bus Watchdog too
                self.driver.set_watchdogs(self.config.safety.bus_watchdog_ms, [servo_id])
            tick = self.driver.read(servo_id, m.PRESENT_POSITION)
            if self.goal is not None:
                self.goal[k] = min(max(tick, int(self.low[k])), int(self.high[k]))
            if self.goal is not None:  # running (during connect() torque goes on afterwards, for all)
                self.driver.write(servo_id, m.GOAL_POSITION, int(self.goal[k]))  # no move when torque comes on
                self.driver.write(servo_id, m.TORQUE_ENABLE, 1)
            self.active[k] = True
            self.counts["recovered"] += 1
            self.driver.note(f"servo {servo_id} rebooted after a hardware alert")
        except PortGone:
            raise
        except ServoError as err:
            self.active[k] = False
            self.driver.note(f"servo {servo_id} could not be recovered: {err}")

    def _target(self) -> NDArray[np.float64] | None:
        """The newest pose as desired ticks, or None to hold (no pose yet, or the watchdog expired)."""
        with self._lock:
            latest, stamp = self._latest, self._latest_time
        if latest is None:
            return None
        if time.monotonic() - stamp > self.config.bus.watchdog_s:
            if not self._holding:
                self.driver.note("no new pose: holding (watchdog)")
            self._holding = True
            self.counts["watchdog_holds"] += 1
            return None
        self._holding = False
        return self.desired_ticks(latest)

    def next_goals(self, desired: NDArray[np.float64] | None) -> NDArray[np.int64]:
        """Clamp to the limits, then limit the step from the last goal (see the module docstring)."""
        assert self.goal is not None
        if desired is None:
            return self.goal.copy()
        finite = np.isfinite(desired)
        if not finite.all():
            self.counts["bad_pose"] += 1
        wanted = np.where(finite, np.clip(np.nan_to_num(desired), self.low, self.high), self.goal)
        self.counts["clamped"] += int(np.count_nonzero(finite & ((desired < self.low) | (desired > self.high))))
        wanted = np.clip(np.rint(wanted).astype(np.int64), self.low, self.high)
        delta = wanted - self.goal
        limited = np.clip(delta, -self.step_ticks, self.step_ticks)
        self.counts["step_limited"] += int(np.count_nonzero(limited != delta))
        goals = np.clip(self.goal + limited, self.low, self.high)
        for k in np.flatnonzero(self.frozen):  # a stalled servo stays put until the pose turns it back
            if (goals[k] - self.goal[k]) * self.push[k] < 0:
                self.frozen[k] = False
                self._report(self.guard.release(self.ids[k]))
            else:
                goals[k] = self.goal[k]
        return goals

    def step(self) -> None:
        """One cycle: goals out, present positions and hardware errors in when due, faults handled."""
        started = time.perf_counter()
        self.cycles += 1
        driver = self.driver
        try:
            if not driver.connected:
                if not self._try_reconnect():
                    return
            if self._owed:
                self._pay()
            goals = self.next_goals(self._target())
            self.goal = goals
            active = [(i, int(g)) for i, g, on in zip(self.ids, goals, self.active, strict=True) if on]
            if active:
                driver.write_goals(dict(active))
                self.counts["writes"] += 1
            bus = self.config.bus
            if self.cycles % bus.read_every == 0:
                self._read_present(goals)
            if self.cycles % self.config.safety.poll_every == 0:
                self._poll_load()
            if self.cycles % bus.error_poll_every == 0:
                self._poll_heat_and_watchdog()
            if driver.alerts or self.cycles % bus.error_poll_every == 0:
                errors = driver.read_hardware_errors()
                # a hardware error sets the alert bit of every status the servo sends, this one's too: bits
                # without it are another 1-byte item's late reply, answering by id (Protocol 2.0 has no
                # sequence numbers), not an error
                flagged = {i: bits for i, bits in errors.items() if bits and i in driver.alerts}
                for servo_id in list(driver.alerts):
                    if servo_id not in errors:  # alert bit seen, error status not read this time: ask again
                        bits = driver.read(servo_id, m.HARDWARE_ERROR_STATUS)
                        if bits:
                            flagged[servo_id] = bits
                        else:
                            driver.alerts.pop(servo_id, None)
                for servo_id in list(driver.alerts):
                    if servo_id not in flagged:
                        driver.alerts.pop(servo_id, None)
                for servo_id, bits in sorted(flagged.items()):
                    self._recover(servo_id, bits)
        except PortGone as err:
            driver.lost(err)
        except ServoError as err:
            driver.note(f"cycle {self.cycles}: {err}")
        finally:
            self._time_cycle(started)

    # -- the second safety layer ---------------------------------------------------------------------------
    def _active_ids(self) -> list[int]:
        return [i for i, on in zip(self.ids, self.active, strict=True) if on]

    def _profile_velocity(self, k: int) -> int:
        velocity = self.servos[k].profile_velocity
        if self.guard.derated(self.ids[k]):
            velocity = max(1, math.floor(velocity * self.config.safety.heat_derate))
        return velocity

    def _report(self, action: Action) -> None:
        if action.kind in ("resume", "restore"):
            self.driver.note(action.message)
        else:
            self.driver.fault("heat" if action.kind in ("derate", "heat_off") else "stall", action.id, action.message)

    def _poll_load(self) -> None:
        raw = self.driver.sync_read(m.PRESENT_CURRENT, self._active_ids())
        signed = {i: v - 0x10000 if v & 0x8000 else v for i, v in raw.items()}
        for action in self.guard.current(time.monotonic(), signed):
            self._act(action)

    def _poll_heat_and_watchdog(self) -> None:
        active = self._active_ids()
        for action in self.guard.temperature(self.driver.sync_read(m.PRESENT_TEMPERATURE, active)):
            self._act(action)
        tripped = self.driver.tripped_watchdogs(self._active_ids())
        if not tripped:
            return
        ms = self.config.safety.bus_watchdog_ms
        for servo_id in tripped:
            self.counts["watchdog_trips"] += 1
            self.driver.fault("watchdog", servo_id, f"Bus Watchdog tripped (no instruction for {ms} ms): re-armed")
        self.driver.set_watchdogs(ms, tripped)
        present = self.driver.sync_read_all(m.PRESENT_POSITION, tripped)  # the servos stopped where they were
        assert self.goal is not None
        for servo_id, tick in present.items():
            k = self.ids.index(servo_id)
            self.goal[k] = min(max(tick, int(self.low[k])), int(self.high[k]))

    def _act(self, action: Action) -> None:
        """Carry out a guard's action on the bus and report it."""
        k = self.ids.index(action.id)
        self._report(action)
        if action.kind == "freeze":
            assert self.goal is not None
            tick = self.present.get(action.id, int(self.goal[k]))
            self.push[k] = int(np.sign(int(self.goal[k]) - tick)) or 1
            self.goal[k] = min(max(tick, int(self.low[k])), int(self.high[k]))
            self.frozen[k] = True
        elif action.kind in ("stall_off", "heat_off"):
            self.active[k] = False
            self.frozen[k] = False
            self._owe(action.id, m.TORQUE_ENABLE, 0)
        elif action.kind in ("derate", "restore"):
            derate = self.config.safety.heat_derate if action.kind == "derate" else 1.0
            self.step_ticks[k] = max(1, math.floor(self.full_step_ticks[k] * derate))
            self._owe(action.id, m.PROFILE_VELOCITY, self._profile_velocity(k))

    def _owe(self, servo_id: int, item: m.Field, value: int) -> None:
        """A write the safety layer owes the bus (a torque off, a derated or restored Profile Velocity): made
        now, and while it fails made again every cycle (:meth:`_pay`); a newer value for the item replaces it."""
        self._owed[(servo_id, item.address)] = (item, value)
        self._pay()

    def _pay(self) -> None:
        """Make the owed writes. One whose every retry failed (the instruction, or each reply, lost on the line)
        stays owed: the guard's books say the servo is off or derated, and the bus must come to agree, while a
        failure costs none of the other writes."""
        for key, (item, value) in list(self._owed.items()):
            try:
                self.driver.write(key[0], item, value)
            except PortGone:
                raise
            except ServoError as err:
                self.driver.note(f"servo {key[0]}: {value} not yet written at address {item.address} ({err})")
                continue
            del self._owed[key]

    def _read_present(self, goals: NDArray[np.int64]) -> None:
        present = self.driver.read_positions()
        self.counts["reads"] += 1
        self.present.update(present)
        pairs = zip(self.ids, goals, self.active, strict=True)
        errors = [abs(present[i] - int(g)) for i, g, on in pairs if on and i in present]
        if errors:
            self.tracking_error = max(errors)
            self.max_tracking_error = max(self.max_tracking_error, self.tracking_error)

    def shutdown(self) -> None:
        """Bus Watchdog off (a clean end leaves nothing tripped), torque off (unless ``hold``), close the port."""
        driver = self.driver
        try:
            if driver.connected and self.config.safety.bus_watchdog_ms:
                driver.set_watchdogs(0)
        except (PortGone, ServoError) as err:
            driver.note(f"Bus Watchdog off failed: {err}")
        try:
            if driver.connected and not self.hold:
                failed = driver.set_torque(False)
                if failed:
                    driver.note(f"torque off failed for servos {failed}")
        except (PortGone, ServoError) as err:
            driver.note(f"torque off failed: {err}")
        finally:
            driver.close()

    def stats(self) -> dict[str, Any]:
        """Counts so far: cycles, writes, reads, faults (by kind, and by kind and id), tracking error in ticks,
        clamped/step-limited servo-commands, watchdog hold cycles, poses submitted, overruns, cycle times;
        the servos out of the sync write (``inactive``), frozen by the stall guard, derated by the heat guard."""
        stats = self.base_stats()
        stats.update(self.counts)
        stats.update(
            servos=len(self.servos),
            poses_submitted=self._submitted,
            tracking_error_ticks=self.tracking_error,
            max_tracking_error_ticks=self.max_tracking_error,
            inactive=[i for i, on in zip(self.ids, self.active, strict=True) if not on],
            frozen=[i for i, on in zip(self.ids, self.frozen, strict=True) if on],
            derated=[i for i in self.ids if self.guard.derated(i)],
            holding=self._holding,
            goal={i: int(g) for i, g in zip(self.ids, self.goal, strict=True)} if self.goal is not None else {},
        )
        return stats
