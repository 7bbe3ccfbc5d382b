"""One emulated X-series servo: its control table (:mod:`.registers`) with a shaft that moves, draws and warms.

Time is explicit: every access names ``now`` (seconds, ``time.monotonic``), and :meth:`EmulatedServo.advance`
integrates the shaft from the last update to it, by Operating Mode: without torque it rests (load 0); in the
position modes (3, 4, 5) it follows the profile (:mod:`.motion`); in Velocity, PWM and Current modes the drive
of :mod:`.physics`, which also has the load, the faults' physics (a blocked shaft, an obstacle) and the heat.

**The shaft and the table.** Present Position = shaft position + Homing Offset. A Goal Position written
with torque off is kept, and when torque comes on the servo turns to it with its profile (nothing copies
Present into Goal: a client that wants no move writes the present position first). Torque on in Position
Control Mode (3), and a change of Operating Mode to it, bring the shaft back within one turn
(0…resolution−1, before the offset: the e-Manual's "Present Position is reset within 1 rev"). Present
values (position, velocity, trajectories, current/load, PWM, temperature, Realtime Tick, Moving, Moving
Status) are written into the table before each read (:meth:`EmulatedServo.refresh`).

**Hardware errors.** Overheating and Overload arise from the heat model; a hardware error sets the alert bit
(0x80) of every status, and the bits set in Shutdown turn the torque off. Reboot clears them.

**Bus Watchdog** (98, units of 20 ms). While it is 1…127 and torque is on, an instruction packet must
reach the servo within that time of the previous one; if none does the servo stops (goal := present, the
profile halts), torque stays on, Bus Watchdog reads −1 (0xFF) and goal writes are refused (Access Error)
until 0 is written to it (0 clears the trip; while tripped any other value is refused likewise).
"""

from __future__ import annotations

import math

from kinrig.core.errors import KinrigError
from kinrig.servo import control_table as ct
from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.emulator import motion
from kinrig.servo.emulator.physics import Heat, Motor
from kinrig.servo.emulator.registers import Registers

_DRIVEN = (m.CURRENT_MODE, m.VELOCITY_MODE, m.PWM_MODE)  # the modes without a position goal
_TORQUE = m.TORQUE_ENABLE.address
_MODE = m.OPERATING_MODE.address
_DRIVE_MODE = m.DRIVE_MODE.address
_TIME_BASED = 0x04  # Drive Mode bit 2: the profile is a time
_WATCHDOG = m.BUS_WATCHDOG.address
_ERRORS = m.HARDWARE_ERROR_STATUS.address
_TEMPERATURE_LIMIT = m.TEMPERATURE_LIMIT.address
_CURRENT_POSITION = m.CURRENT_POSITION_MODE
_POSITION_MODE = m.POSITION_MODE
_TRIPPED = m.BUS_WATCHDOG_TRIPPED
_OFFSET = m.HOMING_OFFSET.address
_PRESENT = m.PRESENT_POSITION.address
_MIN_LIMIT, _MAX_LIMIT = m.MIN_POSITION_LIMIT.address, m.MAX_POSITION_LIMIT.address
_GOAL = m.GOAL_POSITION.address
# the 4-byte items the hot paths (the mirror's sync write and sync read) read and write in place
_GOAL_BYTES = slice(_GOAL, _GOAL + 4)
_OFFSET_BYTES = slice(_OFFSET, _OFFSET + 4)
_PRESENT_BYTES = slice(_PRESENT, _PRESENT + 4)


class EmulatedServo(Registers):
    """One X-series servo: control table, shaft (position and velocity in ticks, load share), heat, Bus
    Watchdog and alert state. ``position`` is where its shaft starts (default: half a turn)."""

    def __init__(
        self,
        servo_id: int,
        model: m.ServoModel,
        position: float | None = None,
        *,
        now: float = 0.0,
        baudrate: int = 1_000_000,
        thermal_s: float = 120.0,
        overload_s: float = 2.0,
    ) -> None:
        super().__init__(model)
        self.motor = Motor.of(model)
        self.heat = Heat(model.heat_rise_c, thermal_s, overload_s)
        self.position = float(model.resolution // 2 if position is None else position)  # shaft, ticks
        self.velocity = 0.0  # ticks/s
        self.accel = 0.0  # ticks/s² of the last step
        self.load = 0.0  # the load share f (:mod:`.physics`)
        self.blocked = False
        #: (shaft tick, side, press) of an obstacle (fault injection): the shaft cannot pass the tick from
        #: its side (+1: from below), and while it touches it the obstacle presses with ``press`` of the stall torque
        self.obstacle: tuple[float, float, float] | None = None
        self.contact = False  # the shaft rests against the obstacle (or is blocked) while driven into it
        self.load_sign = 1.0  # the sign of Present Current/Load
        self.stamp = now  # the time the shaft was last advanced to
        self.last_packet = now  # the time the last instruction packet reached it (the Bus Watchdog's)
        self._time_profile: motion.Limits | None = None  # the limits of a time-based move under way
        self._velocity_profile: motion.Limits | None = None  # from the table, remembered until a write
        self.factory_reset(0xFF)
        self.put(m.ID.address, servo_id)
        low, high = (int(bound) for bound in self.spec.by_address[m.BAUD_RATE.address].range or (0, 7))
        rates = {bps: value for value, bps in ct.BAUD_RATES.items() if low <= value <= high}
        if baudrate not in rates:
            raise KinrigError(f"baud rate {baudrate}: a {model.name} runs at {', '.join(map(str, rates))} baud")
        self.put(m.BAUD_RATE.address, rates[baudrate])
        self.power_on(now)

    @property
    def temperature(self) -> float:
        return self.heat.temperature

    @temperature.setter
    def temperature(self, celsius: float) -> None:
        self.heat.temperature = celsius

    def power_on(self, now: float) -> None:
        """What a reboot does: RAM to its initial values, errors cleared, goal := present, torque off."""
        self.advance(now)
        self.reset(ram_only=True)
        self.velocity = self.accel = self.load = 0.0
        self.heat.overloaded_s = 0.0
        self.registered = None
        self._time_profile = self._velocity_profile = None
        if m.BACKUP_READY.address in self.spec.by_address:
            self.table[m.BACKUP_READY.address] = int(self.backup is not None)
        self.put(_GOAL, round(self.present_position()))
        self.last_packet = now
        self.refresh(now)

    # -- time ---------------------------------------------------------------------------------------------
    def present_position(self) -> float:
        return self.position + self.get(_OFFSET)

    def _target(self) -> float:
        """Where the goal puts the shaft: Goal Position − Homing Offset."""
        return float(self.get(_GOAL) - self.get(_OFFSET))

    def advance(self, now: float, *, watch: bool = False) -> None:
        """Integrate motion, load and heat from the last update to ``now``; with ``watch``, trip the Bus
        Watchdog where it fell due (only the bus's own pass does, once it has read every byte sent: see
        :meth:`~kinrig.servo.emulator.bus.Emulator._serve`)."""
        dt = now - self.stamp
        if dt <= 0:
            return
        table = self.table
        watchdog = table[_WATCHDOG]
        if watch and watchdog and watchdog != _TRIPPED and table[_TORQUE]:
            due = max(self.last_packet + watchdog * 0.02, self.stamp)
            if due < now:
                self._move(due - self.stamp)
                self.stamp = due
                self.trip_watchdog()
                dt = now - due
        self._move(dt)
        self.stamp = now

    def trip_watchdog(self) -> None:
        self.table[_WATCHDOG] = m.BUS_WATCHDOG_TRIPPED
        self.velocity = self.accel = 0.0
        self._time_profile = None
        self.put(_GOAL, round(self.present_position()))

    def _limits(self) -> motion.Limits:
        """The profile's (vmax, amax): a time-based move's, else the table's, remembered until a write or a
        reboot (the mirror's hot path reads them every update)."""
        if self._time_profile is not None:
            return self._time_profile
        if self._velocity_profile is None:
            self._velocity_profile = motion.velocity_limits(
                self.motor, self.get(m.PROFILE_VELOCITY), self.get(m.VELOCITY_LIMIT), self.get(m.PROFILE_ACCELERATION)
            )
        return self._velocity_profile

    def _start_time_profile(self) -> None:
        """A move starts: with a time-based profile (Drive Mode bit 2) its limits are worked out for it."""
        if not self.table[_DRIVE_MODE] & _TIME_BASED:
            self._time_profile = None
            return
        distance = abs(self._target() - self.position)
        self._time_profile = motion.time_limits(
            self.get(m.PROFILE_VELOCITY), self.get(m.PROFILE_ACCELERATION), distance
        )

    def _bounds(self) -> tuple[float, float]:
        """Where the shaft can go: an obstacle stops it on one side, a blocked shaft on both."""
        if self.blocked:
            return self.position, self.position
        if self.obstacle is None:
            return -math.inf, math.inf
        wall, side, _ = self.obstacle
        return (-math.inf, wall) if side > 0 else (wall, math.inf)

    def _move(self, dt: float) -> None:
        """Move the shaft for ``dt`` as its mode has it (module docstring), then warm it by what it drew."""
        if dt <= 0:
            return
        table = self.table
        mode = table[_MODE]
        if not table[_TORQUE]:
            self.velocity = self.accel = self.load = 0.0
            self.heat.overloaded_s = 0.0
            self.contact = False
            heating = 0.0
        elif mode in _DRIVEN:
            heating = self._drive(dt, mode)
        else:
            heating = self._position_mode(dt, mode)
        bits = self.heat.step(dt, heating, table[_TEMPERATURE_LIMIT])
        if bits and bits & ~table[_ERRORS]:
            self.alert(bits)

    def _position_mode(self, dt: float, mode: int) -> float:
        """Position modes (3, 4, 5): the shaft follows the profile (:mod:`.motion`) within an obstacle, with
        what a blocked shaft or an obstacle draws (:mod:`.physics`); the load share that heats it."""
        table = self.table
        # the target (goal − homing offset) read inline: the mirror's hottest lines
        target = float(
            int.from_bytes(table[_GOAL_BYTES], "little", signed=True)
            - int.from_bytes(table[_OFFSET_BYTES], "little", signed=True)
        )
        if self.velocity == 0.0 and self.position == target and not self.blocked and self.obstacle is None:
            self.accel = self.load = 0.0
            return 0.0
        if self.blocked:
            self.velocity = self.accel = 0.0
            self.load = 1.0 if abs(target - self.position) > 1.0 else 0.0
            if mode == _CURRENT_POSITION:
                self.load = min(self.load, self.motor.current_share(self.get(m.GOAL_CURRENT)))
            self.load_sign = 1.0 if target >= self.position else -1.0
            return self.load
        vmax, amax = self._limits()
        cap = 1.0
        if mode == _CURRENT_POSITION:  # the current is limited to Goal Current
            cap = self.motor.current_share(self.get(m.GOAL_CURRENT))
            vmax = min(vmax, self.motor.free_speed(cap))
            amax = min(amax, self.motor.limited_accel(cap))
        obstacle = self.obstacle
        low, high = (-math.inf, math.inf) if obstacle is None else self._bounds()
        position, velocity, accel, heat = motion.follow(
            self.motor, self.position, self.velocity, target, (vmax, amax), dt, low, high
        )
        self.position, self.velocity, self.accel = position, velocity, accel
        load = heat if velocity else 0.0
        self.load_sign = 1.0 if velocity > 0 or (velocity == 0 and target >= position) else -1.0
        if obstacle is None:
            self.load = load if cap == 1.0 else min(load, cap)
            return heat if cap == 1.0 else min(heat, cap)
        wall, side, press = obstacle
        self.contact = position == wall
        if self.contact:  # pressed against it: the position loop's P term, the obstacle's own push
            into = max(0.0, side * (target - wall))
            load = max(load, self.motor.push(into, self.get(m.POSITION_P_GAIN)), press)
            self.load_sign = side
        self.load = min(load, cap)
        return max(heat, self.load) if self.contact else min(heat, cap)

    def _drive(self, dt: float, mode: int) -> float:
        """Velocity (1), PWM (16) and Current (0) modes: the shaft follows the mode's drive (:mod:`.physics`);
        the load share that heats it."""
        motor = self.motor
        if mode == m.VELOCITY_MODE:
            drive = motor.velocity_drive(
                self.get(m.GOAL_VELOCITY), self.get(m.VELOCITY_LIMIT), self.get(m.PROFILE_ACCELERATION)
            )
        elif mode == m.PWM_MODE:
            drive = motor.pwm_drive(self.get(m.GOAL_PWM))
        else:
            drive = motor.current_drive(motor.current_share(self.get(m.GOAL_CURRENT), signed=True))
        low, high = self._bounds()
        position, velocity, self.accel, mean = motor.turn(drive, self.position, self.velocity, dt, low, high)
        self.position, self.velocity = position, velocity
        load = drive.load(velocity, mean)
        self.contact = drive.stalled(velocity) and (self.blocked or self.obstacle is not None)
        if self.contact and self.obstacle is not None:
            load = max(load, min(drive.cap, self.obstacle[2]))
        self.load = load
        self.load_sign = 1.0 if (velocity or drive.goal) >= 0 else -1.0
        return load

    def alert(self, bits: int) -> None:
        """A hardware error: bits into Hardware Error Status; torque off for the bits set in Shutdown."""
        self.table[_ERRORS] |= bits
        if bits & self.table[m.SHUTDOWN.address]:
            self.table[_TORQUE] = 0
            self.velocity = self.accel = self.load = 0.0

    def refresh(self, now: float) -> None:
        """Advance to ``now`` and write the present values into the table."""
        self.advance(now)
        table = self.table
        motor = self.motor
        present = round(self.present_position())
        sign = self.load_sign
        self.put(m.PRESENT_POSITION.address, present)
        self.put(m.POSITION_TRAJECTORY.address, present)
        velocity_units = round(self.velocity / motor.ticks_per_unit)
        self.put(m.PRESENT_VELOCITY.address, velocity_units)
        self.put(m.VELOCITY_TRAJECTORY.address, velocity_units)
        self.put(m.PRESENT_CURRENT.address, self.model.raw_load(sign * self.load))
        if not table[_TORQUE]:
            self.put(m.PRESENT_PWM.address, 0)
        elif table[_MODE] == m.PWM_MODE:
            self.put(m.PRESENT_PWM.address, self.get(m.GOAL_PWM))
        else:
            self.put(m.PRESENT_PWM.address, round(sign * motor.pwm(self.velocity, self.load) * motor.pwm_full))
        self.put(m.PRESENT_TEMPERATURE.address, min(255, round(self.temperature)))
        self.put(m.REALTIME_TICK.address, int(now * 1000) % 32768)
        seeking = table[_TORQUE] and table[_MODE] not in _DRIVEN and not (self.blocked or self.contact)
        moving = self.velocity != 0.0 or (seeking and self.position != self._target())
        table[m.MOVING.address] = int(bool(moving))
        vmax, amax = self._limits()
        kind = 0 if math.isinf(vmax) else (2 if math.isinf(amax) else 3)  # the profile: step, rectangle, trapezoid
        in_position = abs(self.get(_GOAL) - present) <= 1
        status = (int(in_position) | (2 if moving else 0) | (kind << 4)) if table[_TORQUE] else 0
        table[m.MOVING_STATUS.address] = status

    # -- the bus's accesses -------------------------------------------------------------------------------
    def read(self, address: int, size: int, now: float) -> tuple[int, bytes]:
        """(error number, bytes) of a read at ``now``: present values refreshed, then the table's rules."""
        if address == _PRESENT and size == 4:  # the mirror's sync read: only what it reads
            if now > self.stamp:  # (the bus has advanced every servo that heard the request)
                self.advance(now)
            table = self.table
            present = p.encode(round(self.position + int.from_bytes(table[_OFFSET_BYTES], "little", signed=True)), 4)
            table[_PRESENT_BYTES] = present
            return 0, present
        self.refresh(now)
        return self.read_table(address, size)

    def write(self, address: int, data: bytes, now: float) -> tuple[int, str]:
        """Apply a write at ``now``; (error number, outcome) with outcome "applied" or "rejected"."""
        if now > self.stamp:  # (the bus has advanced every servo that heard the request)
            self.advance(now)
        table = self.table
        if (
            address == _GOAL
            and len(data) == 4
            and table[_TORQUE]
            and table[_WATCHDOG] != _TRIPPED
            and table[_MODE] == _POSITION_MODE
        ):  # a goal alone with torque on in position mode (the mirror's sync write): only its own rule
            goal = int.from_bytes(data, "little", signed=True)
            if not self.get(_MIN_LIMIT) <= goal <= self.get(_MAX_LIMIT):
                return p.ERR_DATA_LIMIT, "rejected"
            table[_GOAL_BYTES] = data
            if table[_DRIVE_MODE] & _TIME_BASED:
                self._start_time_profile()
            return 0, "applied"
        end = address + len(data)
        torque_was, mode_was = table[_TORQUE], table[_MODE]
        error = self.apply(address, data)
        if error:
            return error, "rejected"
        self._velocity_profile = None
        torque_on = table[_TORQUE] and not torque_was
        mode_set = address <= _MODE < end and mode_was != m.POSITION_MODE
        if table[_MODE] == m.POSITION_MODE and (torque_on or mode_set):
            self.position %= self.model.resolution  # "Present Position is reset within 1 rev"
        if torque_on:
            self.last_packet = now
        if address <= _GOAL < end or torque_on:
            self._start_time_profile()
        return 0, "applied"

    def clear_multi_turn(self, now: float) -> int:
        """Clear (0x10, option 0x01): Present Position back within one turn; only while stopped."""
        self.refresh(now)
        if self.table[m.MOVING.address]:
            return p.ERR_RESULT_FAIL
        turns = math.floor(self.present_position() / self.model.resolution)
        self.position -= turns * self.model.resolution
        self.put(_GOAL, round(self.present_position()))
        self.refresh(now)
        return 0
