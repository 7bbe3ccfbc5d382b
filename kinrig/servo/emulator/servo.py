"""One emulated X-series servo: its control table (from :mod:`kinrig.servo.control_table`), motion, heat.

**Table rules** (the e-Manual's): a write must start at an item of the table and cover whole items
(Data Length Error 0x05 otherwise; bytes in the gaps between items are ignored); read-only items, EEPROM
items (address < 64) while torque is on, and goal items after a Bus Watchdog trip answer Access Error
0x07; a value outside its fixed range answers Data Range Error 0x04, outside a range set by another item
(Goal Position within the position limits, Goal PWM within ±PWM Limit, …) Data Limit Error 0x06; nothing of
a refused write lands. A read must lie inside the table (Access Error otherwise). Indirect Data N reads and
writes the byte at Indirect Address N. RAM items, the goals among them, are written whatever Torque
Enable is (the e-Manual: only EEPROM is locked by torque); a Goal Position written with torque off is kept,
and when torque comes on the servo turns to it with its profile (nothing copies Present into Goal: a client
that wants no move writes the present position first). With a hardware error torque stays off (Result Fail
0x01). Present Position = shaft position + Homing Offset (20); torque on in Position Control Mode (3), and a
change of Operating Mode to it, bring the shaft back within one turn (0…resolution−1, before the offset: the
e-Manual's "Present Position is reset within 1 rev"). In Extended Position (4) and Current-based Position
(5) modes the goal lies within ±1,048,575 and the position limits are not used.

**Motion** in the position modes (3, 4, 5). The shaft follows a trapezoidal profile towards the goal:
velocity-based (Drive Mode bit 2 clear) with maximum speed Profile Velocity (0.229 rev/min units; 0: the
Velocity Limit) and acceleration Profile Acceleration (214.577 rev/min² units; 0: unlimited); time-based
(bit 2 set) Profile Velocity is the move's time and Profile Acceleration its acceleration time, in ms (at
most half the time; 0 time: a step). It is integrated in steps of at most 1 ms, and stops where its speed
can brake to the goal. Present Velocity, Velocity/Position Trajectory, Moving and Moving Status follow.

**The motor model** (simple, documented so tests can rely on it; its constants are each model's data in
:class:`~kinrig.servo.models.ServoModel`). A free shaft turning at speed v with acceleration a takes the load
share f = c_f + c_v·|v|/v₀ + |a|/A of the stall current (v₀ the no-load speed, c_f = 0.1 friction, c_v = 0.2
drag at v₀, A = 20 rev/s² the bare shaft's acceleration at the stall current), at most 1, and 0 at rest.
The other modes turn it without a position goal (and without position limits):

- Velocity (1): its speed goes to Goal Velocity (within ±Velocity Limit) at Profile Acceleration (0: at
  once); held still against an obstacle the velocity loop winds up to f = 1.
- PWM (16): the duty d = Goal PWM / 885 (885 = 100 %, the top of PWM Limit's range) drives it towards d·v₀
  at an acceleration of at most |d|·A; it draws at most |d| of the stall current (|d| when stalled); Present
  PWM = Goal PWM. In this mode and the next, friction brakes a shaft that is to slow down at least at c_f·A.
- Current (0, current-sensing models): torque ∝ current, so with g = Goal Current / stall current the drive
  holds f = |g|: the shaft does not turn while |g| ≤ c_f, else accelerates at A·(|g| − c_f) to the speed where
  a free shaft takes |g|, v = v₀·min(1, (|g| − c_f)/c_v), where Present Current reads Goal Current (at v₀
  only f(v₀) is drawn).
- Current-based Position (5): position control as in mode 4 with the current limited to |g|: the profile's
  speed at most v₀·(|g| − c_f)/c_v and acceleration at most A·(|g| − c_f), f ≤ |g| (against an obstacle too).

Present Current = f · stall current, signed with the motion or the push (Present Load = f · 1000 in 0.1 %
on models without current sensing); Present PWM = 885 · min(1, |v|/v₀ + f/2) (signed) outside PWM mode.

**Faults** (:mod:`.spec`, or at run time from :class:`~kinrig.servo.emulator.bus.Emulator`): a *blocked*
shaft cannot move at all and, while its goal is more than 1 tick away, draws f = 1; an *obstacle* at a
tick stops the shaft there from the side it is on (it hits it at whatever speed it had), and while the
shaft rests against it and is driven into it, it draws what the position loop's P term asks, f =
min(1, e / e₁) with e the goal's distance beyond the obstacle and e₁ = 885 · 128 / Position P Gain (84)
the error of full PWM (the e-Manual's KPP = gain / 128; 177 ticks on an XL430), so pushing on into it
raises the current towards the stall current; an obstacle may also press back with a share of the stall
torque (a hand leaning on the limb), which the servo holding there draws whatever its goal.

**Heat.** Temperature T follows dT/dt = (rise · f² − (T − 30 °C)) / τ (rise = 80 °C, τ = 120 s unless set):
about 89 s at stall from 30 °C to the XL430's 72 °C limit. At T ≥ Temperature Limit (31) the Overheating
bit (0x04), after f ≥ 0.99 for ``overload_s`` (2 s) the Overload bit (0x20) of Hardware Error Status is
set; bits set in Shutdown (63) turn the torque off. A hardware error sets the alert bit (0x80) of every
status; Reboot clears it.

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

AMBIENT_C = 30.0
STEP_S = 0.001
EXTENDED_LIMIT = 1_048_575
_GOALS = (100, 102, 104, 116)  # Goal PWM, Goal Current, Goal Velocity, Goal Position
_MULTI_TURN = (m.EXTENDED_POSITION_MODE, m.CURRENT_POSITION_MODE)
_DRIVEN = (m.CURRENT_MODE, m.VELOCITY_MODE, m.PWM_MODE)  # the modes without a position goal


class EmulatedServo:
    """One X-series servo: control table, motion towards the goal, load, heat, watchdog and alert state."""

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
        self.model = model
        self.spec = model.table
        self.table = bytearray(self.spec.size)
        #: address → (end, signed) of every item: the hot lookups of get() and put()
        self._fields = {item.address: (item.address + item.size, item.signed) for item in self.spec.items}
        self.thermal_s = thermal_s
        self.overload_s = overload_s
        self.position = float(model.resolution // 2 if position is None else position)  # shaft, ticks
        self.velocity = 0.0  # ticks/s
        self.accel = 0.0  # ticks/s² of the last step
        self.temperature = AMBIENT_C
        self.load = 0.0  # f of the docstring
        self.overloaded_s = 0.0  # time spent at stall current
        self.blocked = False
        #: (shaft tick, side, press) of an obstacle (fault injection): the shaft cannot pass the tick from
        #: its side (+1: from below), and while it touches it the obstacle presses with ``press`` of the stall torque
        self.obstacle: tuple[float, float, float] | None = None
        self.contact = False  # the shaft rests against the obstacle (or is blocked) while driven into it
        self.load_sign = 1.0  # the sign of Present Current/Load
        self.stamp = now
        self.last_packet = now
        self.registered: tuple[int, bytes] | None = None  # Reg Write waiting for Action
        self.backup: bytes | None = None
        self._time_profile: tuple[float, float] | None = None  # (vmax, amax) of a time-based move
        self._velocity_profile: tuple[float, float] | None = None  # (vmax, amax) from the table, remembered
        self._a_stall = model.stall_accel_rev_s2 * model.resolution
        self._pwm_full = float(self.spec.by_address[36].range[1])  # type: ignore[index]  # 885 = 100 %
        self._ticks_per_unit = model.velocity_unit_rpm * model.resolution / 60.0  # ticks/s of 0.229 rpm
        self._no_load = model.no_load_rpm * model.resolution / 60.0
        self.factory_reset(0xFF)
        self.put(7, servo_id)
        low, high = (int(bound) for bound in self.spec.by_address[8].range or (0, 7))
        rates = {bps: value for value, bps in ct.BAUD_RATES.items() if low <= value <= high}
        if baudrate not in rates:
            raise KinrigError(f"baud rate {baudrate}: a {model.name} runs at {', '.join(map(str, rates))} baud")
        self.put(8, rates[baudrate])
        self.power_on(now)

    # -- table access -------------------------------------------------------------------------------------
    @property
    def id(self) -> int:
        return self.table[7]

    def get(self, item: m.Field | int) -> int:
        address = item if isinstance(item, int) else item.address
        end, signed = self._fields[address]
        return int.from_bytes(self.table[address:end], "little", signed=signed)

    def put(self, address: int, value: int) -> None:
        end = self._fields[address][0]
        self.table[address:end] = p.encode(int(value), end - address)

    @property
    def torque(self) -> bool:
        return bool(self.table[64])

    @property
    def hardware_error(self) -> int:
        return self.table[70]

    @property
    def error_byte(self) -> int:
        return p.ERR_ALERT if self.table[70] else 0

    @property
    def status_return_level(self) -> int:
        return self.table[68]

    @property
    def return_delay_s(self) -> float:
        return self.table[9] * 2e-6

    @property
    def baudrate(self) -> int:
        return ct.BAUD_RATES.get(self.table[8], 0)

    @property
    def watchdog_tripped(self) -> bool:
        return self.table[98] == m.BUS_WATCHDOG_TRIPPED

    def _reset_items(self, keep: tuple[int, ...] = (), ram_only: bool = False) -> None:
        for item in self.spec.items:
            if item.address in keep or (ram_only and item.eeprom) or item.initial is None:
                continue
            self.put(item.address, item.initial)

    def factory_reset(self, option: int) -> None:
        """0xFF: every item; 0x01: all but ID; 0x02: all but ID and Baud Rate (then a reboot)."""
        keep = {0xFF: (), 0x01: (7,), 0x02: (7, 8)}[option]
        self._reset_items(keep)

    def power_on(self, now: float) -> None:
        """What a reboot does: RAM to its initial values, errors cleared, goal := present, torque off."""
        self.advance(now)
        self._reset_items(ram_only=True)
        self.velocity = self.accel = self.load = 0.0
        self.overloaded_s = 0.0
        self.registered = None
        self._time_profile = self._velocity_profile = None
        if 147 in self.spec.by_address:
            self.table[147] = int(self.backup is not None)  # Backup Ready
        self.put(116, round(self.present_position()))
        self.last_packet = now
        self.refresh(now)

    # -- motion and physics -------------------------------------------------------------------------------
    def present_position(self) -> float:
        return self.position + self.get(20)

    def _target(self) -> float:
        return float(self.get(116) - self.get(20))

    def _limits(self) -> tuple[float, float]:
        """(max speed ticks/s, max acceleration ticks/s²) of the profile (inf: unlimited), remembered until
        a write or a reboot (the bench's hot path reads them every update)."""
        if self._time_profile is not None:
            return self._time_profile
        if self._velocity_profile is None:
            self._velocity_profile = self._velocity_limits()
        return self._velocity_profile

    def _velocity_limits(self) -> tuple[float, float]:
        velocity = self.get(112) or self.get(44)
        accel = self.get(108)
        vmax = velocity * self._ticks_per_unit if velocity else math.inf
        amax = accel * 214.577 / 3600.0 * self.model.resolution if accel else math.inf
        return vmax, amax

    def _start_time_profile(self) -> None:
        """A time-based move (Drive Mode bit 2): Profile Velocity = its time, Profile Acceleration = its
        acceleration time (ms), turned into the speed and acceleration that make it."""
        if not self.table[10] & 0x04:
            self._time_profile = None
            return
        total, ramp = self.get(112) / 1000.0, self.get(108) / 1000.0
        distance = abs(self._target() - self.position)
        if total <= 0 or distance == 0:
            self._time_profile = (math.inf, math.inf)
            return
        ramp = min(ramp, total / 2)
        vmax = distance / (total - ramp)
        self._time_profile = (vmax, vmax / ramp if ramp > 0 else math.inf)

    def advance(self, now: float, *, watch: bool = False) -> None:
        """Integrate motion, load and heat from the last update to ``now``; with ``watch``, trip the Bus
        Watchdog where it fell due (only the bus's own pass does, once it has read every byte sent: see
        :meth:`~kinrig.servo.emulator.bus.Emulator._serve`)."""
        dt = now - self.stamp
        if dt <= 0:
            return
        table = self.table
        watchdog = table[98]
        if watch and watchdog and watchdog != m.BUS_WATCHDOG_TRIPPED and table[64]:
            due = max(self.last_packet + watchdog * 0.02, self.stamp)
            if due < now:
                self._move(due - self.stamp)
                self.stamp = due
                self.trip_watchdog()
                dt = now - due
        self._move(dt)
        self.stamp = now

    def trip_watchdog(self) -> None:
        self.table[98] = m.BUS_WATCHDOG_TRIPPED
        self.velocity = self.accel = 0.0
        self._time_profile = None
        self.put(116, round(self.present_position()))

    def _move(self, dt: float) -> None:
        if dt <= 0:
            return
        table = self.table
        if not table[64]:
            self.velocity = self.accel = self.load = 0.0
            self.overloaded_s = 0.0
            self.contact = False
            self._heat(dt, 0.0)
            return
        mode = table[11]
        if mode in _DRIVEN:
            self._drive(dt, mode)
            return
        # the target (goal − homing offset) read inline: the bench's hottest lines
        target = float(
            int.from_bytes(table[116:120], "little", signed=True) - int.from_bytes(table[20:24], "little", signed=True)
        )
        if self.velocity == 0.0 and self.position == target and not self.blocked and self.obstacle is None:
            self.accel = self.load = 0.0
            self._heat(dt, 0.0)
            return
        if self.blocked:
            self.velocity = self.accel = 0.0
            self.load = 1.0 if abs(target - self.position) > 1.0 else 0.0
            if mode == m.CURRENT_POSITION_MODE:
                self.load = min(self.load, self._current_share())
            self.load_sign = 1.0 if target >= self.position else -1.0
            self._heat(dt, self.load)
            return
        vmax, amax = self._limits()
        cap = 1.0
        if mode == m.CURRENT_POSITION_MODE:  # the current is limited to Goal Current
            cap = self._current_share()
            vmax = min(vmax, self._free_speed(cap))
            amax = min(amax, self._a_stall * max(0.0, cap - self.model.friction_share))
        obstacle = self.obstacle
        low, high = (-math.inf, math.inf) if obstacle is None else self._bounds()
        if math.isinf(vmax) and math.isinf(amax):
            position, velocity, accel, load_sum, steps = min(max(target, low), high), 0.0, 0.0, 0.0, 1
        else:
            steps = max(1, math.ceil(dt / STEP_S))
            h = dt / steps
            position, velocity, accel = self.position, self.velocity, 0.0
            limit = amax * h
            load_sum = 0.0
            no_load, a_stall = self._no_load, self._a_stall
            friction, viscous = self.model.friction_share, self.model.viscous_share
            for _ in range(steps):
                gap = target - position
                if gap == 0.0 and velocity == 0.0:
                    break
                distance = gap if gap > 0 else -gap
                speed = distance / h
                if vmax < speed:
                    speed = vmax
                if limit != math.inf:
                    brake = math.sqrt(2.0 * amax * distance)
                    if brake < speed:
                        speed = brake
                change = (speed if gap > 0 else -speed) - velocity
                if change > limit:
                    change = limit
                elif change < -limit:
                    change = -limit
                velocity += change
                step = velocity * h
                if (gap > 0 and step >= gap) or (gap < 0 and step <= gap) or distance < 1e-6:
                    position, velocity = target, 0.0
                else:
                    position += step
                if position > high:  # an obstacle (fault injection) stops the shaft
                    position, velocity = high, 0.0
                elif position < low:
                    position, velocity = low, 0.0
                accel = change / h
                if velocity:  # the load share f of the module docstring
                    f = friction + viscous * (velocity if velocity > 0 else -velocity) / no_load + abs(accel) / a_stall
                    load_sum += f if f < 1.0 else 1.0
        self.position, self.velocity, self.accel = position, velocity, accel
        heat = load_sum / steps
        load = heat if velocity else 0.0
        self.load_sign = 1.0 if velocity > 0 or (velocity == 0 and target >= position) else -1.0
        if obstacle is None:
            self.load = load if cap == 1.0 else min(load, cap)
            self._heat(dt, heat if cap == 1.0 else min(heat, cap))
            return
        wall, side, press = obstacle
        self.contact = position == wall
        if self.contact:  # pressed against it: the position loop's P term, the obstacle's own push
            into = max(0.0, side * (target - wall))
            load = max(load, min(1.0, into / self._full_error()), press)
            self.load_sign = side
        self.load = min(load, cap)
        self._heat(dt, max(heat, self.load) if self.contact else min(heat, cap))

    def _drive(self, dt: float, mode: int) -> None:
        """Velocity (1), PWM (16) and Current (0) modes: the shaft's speed follows the goal of the mode (module
        docstring), no position limits."""
        model = self.model
        friction, viscous = model.friction_share, model.viscous_share
        no_load, a_stall = self._no_load, self._a_stall
        if mode == m.VELOCITY_MODE:
            top = self.get(44)
            want = max(-top, min(top, self.get(104))) * self._ticks_per_unit
            units = self.get(108)
            amax = units * 214.577 / 3600.0 * model.resolution if units else math.inf
            cap, goal = 1.0, want
        elif mode == m.PWM_MODE:
            duty = self.get(100) / self._pwm_full
            want, amax, cap, goal = duty * no_load, a_stall * abs(duty), abs(duty), duty
        else:
            share = self._current_share(signed=True)
            cap, goal = abs(share), share
            want = math.copysign(self._free_speed(cap), share)
            amax = a_stall * max(0.0, cap - friction)
        low, high = self._bounds()
        steps = max(1, math.ceil(dt / STEP_S))
        h = dt / steps
        position, velocity, accel, load_sum = self.position, self.velocity, 0.0, 0.0
        limit = amax * h
        # slowing down, friction brakes the shaft at least at c_f · A (the velocity loop keeps its profile)
        brake = limit if mode == m.VELOCITY_MODE else max(amax, a_stall * friction) * h
        for _ in range(steps):
            slowing = abs(want) < abs(velocity) or want * velocity < 0
            step_limit = brake if slowing else limit
            change = max(-step_limit, min(step_limit, want - velocity))
            velocity += change
            position += velocity * h
            if position > high or position < low:
                position, velocity = min(max(position, low), high), 0.0
            accel = change / h
            if velocity:
                f = friction + viscous * abs(velocity) / no_load + abs(accel) / a_stall
                load_sum += min(f, 1.0)
        self.position, self.velocity, self.accel = position, velocity, accel
        load = load_sum / steps if velocity else 0.0
        stopped = velocity == 0.0 and goal != 0.0  # pushing, but the shaft does not turn
        if mode != m.VELOCITY_MODE:
            load = cap if stopped or (velocity == 0.0 and mode == m.CURRENT_MODE) else min(load, cap)
        elif stopped:
            load = 1.0  # the velocity loop winds up to the stall current
        self.contact = stopped and (self.blocked or self.obstacle is not None)
        if self.contact and self.obstacle is not None:
            load = max(load, min(cap, self.obstacle[2]))
        self.load = load
        self.load_sign = 1.0 if (velocity or goal) >= 0 else -1.0
        self._heat(dt, load)

    def _current_share(self, signed: bool = False) -> float:
        """Goal Current as a share of the stall current (at most 1), or 1 on a model without it."""
        unit = self.model.current_unit_ma
        if unit is None:
            return 1.0
        share = self.get(102) * unit / self.model.stall_current_ma
        share = max(-1.0, min(1.0, share))
        return share if signed else abs(share)

    def _free_speed(self, share: float) -> float:
        """The speed (ticks/s) at which a free shaft takes ``share`` of the stall current: f(v) = share."""
        model = self.model
        return self._no_load * max(0.0, min(1.0, (share - model.friction_share) / model.viscous_share))

    def _full_error(self) -> float:
        """The position error (ticks) at which the position loop's P term reaches full PWM: 885 · 128 / KPP
        (the e-Manual: KPP = Position P Gain / 128); infinite with a zero gain."""
        gain = self.get(84)
        return self._pwm_full * 128.0 / gain if gain else math.inf

    def _bounds(self) -> tuple[float, float]:
        """Where the shaft can go: an obstacle stops it on one side, a blocked shaft on both."""
        if self.blocked:
            return self.position, self.position
        if self.obstacle is None:
            return -math.inf, math.inf
        wall, side, _ = self.obstacle
        return (-math.inf, wall) if side > 0 else (wall, math.inf)

    def _heat(self, dt: float, load: float) -> None:
        """Exact over ``dt`` for a constant load: T → T∞ + (T − T∞)·e^(−dt/τ), T∞ = 30 °C + rise·f²."""
        steady = AMBIENT_C + self.model.heat_rise_c * load * load
        x = dt / self.thermal_s
        decay = 1.0 - x + 0.5 * x * x if x < 1e-3 else math.exp(-x)  # the series is exact to 1e-10 there
        self.temperature = steady + (self.temperature - steady) * decay
        bits = 0
        if self.temperature >= self.table[31]:
            bits |= m.HW_OVERHEATING
        if load >= 0.99:
            self.overloaded_s += dt
            if self.overloaded_s >= self.overload_s:
                bits |= m.HW_OVERLOAD
        else:
            self.overloaded_s = 0.0
        if bits and bits & ~self.table[70]:
            self.alert(bits)

    def refresh(self, now: float) -> None:
        """Advance to ``now`` and write the present values into the table."""
        self.advance(now)
        table = self.table
        present = round(self.present_position())
        sign = self.load_sign
        self.put(132, present)
        self.put(140, present)
        velocity_units = round(self.velocity / self._ticks_per_unit)
        self.put(128, velocity_units)
        self.put(136, velocity_units)
        self.put(126, self.model.raw_load(sign * self.load))
        if not table[64]:
            self.put(124, 0)
        elif table[11] == m.PWM_MODE:
            self.put(124, self.get(100))
        else:
            pwm = min(1.0, abs(self.velocity) / self._no_load + self.load / 2)
            self.put(124, round(sign * pwm * self._pwm_full))
        self.put(146, min(255, round(self.temperature)))
        self.put(120, int(now * 1000) % 32768)
        seeking = table[64] and table[11] not in _DRIVEN and not (self.blocked or self.contact)
        moving = self.velocity != 0.0 or (seeking and self.position != self._target())
        table[122] = int(bool(moving))
        vmax, amax = self._limits()
        kind = 0 if math.isinf(vmax) else (2 if math.isinf(amax) else 3)
        in_position = abs(self.get(116) - present) <= 1
        table[123] = (int(in_position) | (2 if moving else 0) | (kind << 4)) if table[64] else 0

    def alert(self, bits: int) -> None:
        """A hardware error: bits into Hardware Error Status; torque off for the bits set in Shutdown."""
        self.table[70] |= bits
        if bits & self.table[63]:
            self.table[64] = 0
            self.velocity = self.accel = self.load = 0.0

    # -- instructions -------------------------------------------------------------------------------------
    def read(self, address: int, size: int, now: float) -> tuple[int, bytes]:
        if address == 132 and size == 4:  # Present Position alone (the mirror's sync read; bench: 2× faster)
            self.advance(now)
            present = p.encode(round(self.present_position()), 4)
            self.table[132:136] = present
            return 0, present
        if size < 1 or address + size > len(self.table):
            return p.ERR_ACCESS, b""
        self.refresh(now)
        data = bytearray(self.table[address : address + size])
        owner = self.spec.owner
        for k in range(size):
            item = owner[address + k]
            if item is not None and item.name.startswith("Indirect Data"):
                pointer = self.get(self._pointer_of(item))
                data[k] = self.table[pointer] if pointer < len(self.table) else 0
        return 0, bytes(data)

    def _pointer_of(self, data_item: ct.Item) -> int:
        """The address of the Indirect Address item that goes with Indirect Data item ``data_item``."""
        return self.spec[data_item.name.replace("Data", "Address")].address

    def check(self, address: int, data: bytes) -> int:
        """The error number a write of ``data`` at ``address`` would get (0: it would land)."""
        end = address + len(data)
        owner = self.spec.owner
        if not data or end > len(self.table) or owner[address] is None:
            return p.ERR_ACCESS
        staged = bytearray(self.table)
        staged[address:end] = data
        covered: list[ct.Item] = []
        for a in range(address, end):
            item = owner[a]
            if item is None or (covered and covered[-1] is item):
                continue
            if item.address < address or item.address + item.size > end:
                return p.ERR_DATA_LENGTH
            covered.append(item)
        for item in covered:
            if not item.writable or (item.eeprom and self.torque):
                return p.ERR_ACCESS
            if self.watchdog_tripped and (item.address in _GOALS or (item.address == 98 and staged[98] != 0)):
                return p.ERR_ACCESS
        for item in covered:
            value = int.from_bytes(staged[item.address : item.address + item.size], "little", signed=item.signed)
            error = self._range_error(item, value, staged)
            if error:
                return error
        return 0

    def _range_error(self, item: ct.Item, value: int, staged: bytearray) -> int:
        allowed = item.range
        if item.address == 116 and staged[11] in _MULTI_TURN:
            allowed = (-EXTENDED_LIMIT, EXTENDED_LIMIT)
        if allowed is None:
            return 0
        if len(allowed) > 2:
            return 0 if value in allowed else p.ERR_DATA_RANGE
        bounds = []
        for bound in allowed:
            if isinstance(bound, str):
                ref = self.spec.by_address[int(bound.lstrip("-@"))]
                ref_value = int.from_bytes(staged[ref.address : ref.address + ref.size], "little", signed=ref.signed)
                bounds.append(-ref_value if bound.startswith("-") else ref_value)
            else:
                bounds.append(bound)
        if bounds[0] <= value <= bounds[1]:
            return 0
        return p.ERR_DATA_LIMIT if any(isinstance(b, str) for b in allowed) else p.ERR_DATA_RANGE

    def write(self, address: int, data: bytes, now: float) -> tuple[int, str]:
        """Apply a write; (error number, outcome) with outcome "applied" or "rejected"."""
        self.advance(now)
        table = self.table
        if address == 116 and len(data) == 4 and table[64] and table[98] != 0xFF and table[11] == 3:
            # a goal alone with torque on in position mode (the mirror's sync write; bench: 2× faster)
            goal = int.from_bytes(data, "little", signed=True)
            if not self.get(52) <= goal <= self.get(48):
                return p.ERR_DATA_LIMIT, "rejected"
            table[116:120] = data
            if table[10] & 0x04:
                self._start_time_profile()
            return 0, "applied"
        error = self.check(address, data)
        if error:
            return error, "rejected"
        end = address + len(data)
        owner = self.spec.owner
        table = self.table
        torque_was = table[64]
        touches_goal = address <= 116 < end
        staged = bytearray(table)
        staged[address:end] = data
        if address <= 64 < end and staged[64] and self.hardware_error:
            return p.ERR_RESULT_FAIL, "rejected"  # torque stays off until a reboot clears the alert
        for a in range(address, end):
            item = owner[a]
            if item is None:
                staged[a] = table[a]  # gaps between items keep their zeros
            elif item.name.startswith("Indirect Data"):
                pointer = self.get(self._pointer_of(item))
                if pointer < len(table) and owner[pointer] is not None and owner[pointer].writable:  # type: ignore[union-attr]
                    staged[pointer] = data[a - address]
        self._velocity_profile = None
        mode_was = table[11]
        table[:] = staged
        torque_on = staged[64] and not torque_was
        if staged[11] == m.POSITION_MODE and (torque_on or (address <= 11 < end and mode_was != m.POSITION_MODE)):
            self.position %= self.model.resolution  # "Present Position is reset within 1 rev"
        if torque_on:
            self.last_packet = now
        if touches_goal or torque_on:
            self._start_time_profile()
        return 0, "applied"

    def clear_multi_turn(self, now: float) -> int:
        """Clear (0x10, option 0x01): Present Position back within one turn; only while stopped."""
        self.refresh(now)
        if self.table[122]:
            return p.ERR_RESULT_FAIL
        turns = math.floor(self.present_position() / self.model.resolution)
        self.position -= turns * self.model.resolution
        self.put(116, round(self.present_position()))
        self.refresh(now)
        return 0
