"""The motor and its heat: what the shaft draws, how the modes without a position goal turn it, how it warms.

A simple model, documented so tests can rely on it; its constants are each model's data in
:class:`~kinrig.servo.models.ServoModel`. Speeds are in ticks/s, accelerations in ticks/s².

**Load.** A free shaft turning at speed v with acceleration a takes the load share

    f = min(1, c_f + c_v·|v|/v₀ + |a|/A),   0 at rest,

of the stall current: v₀ the no-load speed, c_f friction (0.1), c_v the drag at v₀ (0.2), A the bare shaft's
acceleration at the stall current (20 rev/s²). Present Current = f · stall current, signed with the motion
or the push (Present Load = f · 1000 in 0.1 % on models without current sensing); Present PWM
= 885 · min(1, |v|/v₀ + f/2), signed, outside PWM mode.

**Driven modes** turn the shaft without a position goal (and without position limits), each towards a speed
it wants (:class:`Drive`):

- Velocity (1): Goal Velocity (within ±Velocity Limit) at Profile Acceleration (0: at once); held still
  against an obstacle the velocity loop winds up to f = 1.
- PWM (16): the duty d = Goal PWM / 885 (885 = 100 %, the top of PWM Limit's range) drives it towards d·v₀ at
  an acceleration of at most |d|·A; it draws at most |d| of the stall current (|d| when stalled); Present
  PWM = Goal PWM.
- Current (0, current-sensing models): torque ∝ current, so with g = Goal Current / stall current the drive
  holds f = |g|: the shaft does not turn while |g| ≤ c_f, else accelerates at A·(|g| − c_f) to the speed
  where a free shaft takes |g|, v = v₀·min(1, (|g| − c_f)/c_v), where Present Current reads Goal Current
  (at v₀ only f(v₀) is drawn).

In PWM and Current modes friction brakes a shaft that is to slow down at least at c_f·A. Current-based
Position (5) is position control (:mod:`.motion`) with the current limited to |g|: speed at most
v₀·(|g| − c_f)/c_v, acceleration at most A·(|g| − c_f), f ≤ |g| (against an obstacle too).

**Obstacles** (fault injection): a *blocked* shaft cannot move at all and, while its goal is more than 1 tick
away, draws f = 1; an *obstacle* at a tick stops the shaft there from the side it is on (it hits it at
whatever speed it had), and while the shaft rests against it and is driven into it, it draws what the
position loop's P term asks, f = min(1, e / e₁) with e the goal's distance beyond the obstacle and
e₁ = 885 · 128 / Position P Gain the error of full PWM (the e-Manual's KPP = gain / 128; 177 ticks on an
XL430), so pushing on into it raises the current towards the stall current; an obstacle may also press back
with a share of the stall torque (a hand leaning on the limb), which the servo holding there draws whatever
its goal.

**Heat.** Temperature T follows dT/dt = (rise · f² − (T − 30 °C)) / τ (rise = 80 °C, τ = 120 s unless
set): about 89 s at stall from 30 °C to the XL430's 72 °C limit. At T ≥ Temperature Limit the Overheating
bit (0x04), after f ≥ 0.99 for ``overload_s`` (2 s) the Overload bit (0x20) of Hardware Error Status is set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from kinrig.servo import models as m

AMBIENT_C = 30.0
STEP_S = 0.001  # the longest integration step
PROFILE_ACCEL_RPM2 = 214.577  # one Profile Acceleration unit, rev/min²


@dataclass(frozen=True, slots=True)
class Motor:
    """One model's motor in ticks and seconds (the constants of the module docstring)."""

    resolution: int  # ticks a turn
    no_load: float  # v₀
    a_stall: float  # A
    friction: float  # c_f
    viscous: float  # c_v
    ticks_per_unit: float  # ticks/s of one velocity unit (0.229 rev/min)
    pwm_full: float  # the PWM value of 100 % duty (885)
    stall_current_ma: float
    current_unit_ma: float | None  # mA of one Goal/Present Current unit; None: no current sensing

    @classmethod
    def of(cls, model: m.ServoModel) -> Motor:
        pwm_range = model.table.by_address[m.PWM_LIMIT.address].range
        assert pwm_range is not None
        return cls(
            resolution=model.resolution,
            no_load=model.no_load_rpm * model.resolution / 60.0,
            a_stall=model.stall_accel_rev_s2 * model.resolution,
            friction=model.friction_share,
            viscous=model.viscous_share,
            ticks_per_unit=model.velocity_unit_rpm * model.resolution / 60.0,
            pwm_full=float(pwm_range[1]),
            stall_current_ma=model.stall_current_ma,
            current_unit_ma=model.current_unit_ma,
        )

    def accel(self, units: int) -> float:
        """ticks/s² of ``units`` of Profile Acceleration (0: unlimited, inf)."""
        return units * PROFILE_ACCEL_RPM2 / 3600.0 * self.resolution if units else math.inf

    def load(self, velocity: float, accel: float) -> float:
        """f(v, a) of a free shaft (module docstring), 0 at rest."""
        if not velocity:
            return 0.0
        f = self.friction + self.viscous * abs(velocity) / self.no_load + abs(accel) / self.a_stall
        return f if f < 1.0 else 1.0

    def current_share(self, goal_current: int, signed: bool = False) -> float:
        """Goal Current as a share g of the stall current (within ±1), or 1 on a model without it."""
        if self.current_unit_ma is None:
            return 1.0
        share = max(-1.0, min(1.0, goal_current * self.current_unit_ma / self.stall_current_ma))
        return share if signed else abs(share)

    def free_speed(self, share: float) -> float:
        """The speed at which a free shaft takes ``share`` of the stall current: f(v) = share."""
        return self.no_load * max(0.0, min(1.0, (share - self.friction) / self.viscous))

    def limited_accel(self, share: float) -> float:
        """The acceleration left by a current limited to ``share``: A·(share − c_f), at least 0."""
        return self.a_stall * max(0.0, share - self.friction)

    def push(self, error: float, gain: int) -> float:
        """What the position loop's P term draws ``error`` ticks from its goal: min(1, e / e₁),
        e₁ = 885 · 128 / gain (0 with a zero gain)."""
        if not gain:
            return 0.0
        return min(1.0, error / (self.pwm_full * 128.0 / gain))

    def pwm(self, velocity: float, load: float) -> float:
        """|Present PWM| as a share of full duty: min(1, |v|/v₀ + f/2)."""
        return min(1.0, abs(velocity) / self.no_load + load / 2)

    # -- the driven modes ---------------------------------------------------------------------------------
    def velocity_drive(self, goal_velocity: int, velocity_limit: int, profile_accel: int) -> Drive:
        want = max(-velocity_limit, min(velocity_limit, goal_velocity)) * self.ticks_per_unit
        amax = self.accel(profile_accel)
        return Drive(m.VELOCITY_MODE, want, amax, amax, 1.0, want)

    def pwm_drive(self, goal_pwm: int) -> Drive:
        duty = goal_pwm / self.pwm_full
        amax = self.a_stall * abs(duty)
        return Drive(m.PWM_MODE, duty * self.no_load, amax, max(amax, self.a_stall * self.friction), abs(duty), duty)

    def current_drive(self, share: float) -> Drive:
        cap = abs(share)
        amax = self.limited_accel(cap)
        want = math.copysign(self.free_speed(cap), share)
        return Drive(m.CURRENT_MODE, want, amax, max(amax, self.a_stall * self.friction), cap, share)

    def turn(
        self, drive: Drive, position: float, velocity: float, dt: float, low: float, high: float
    ) -> tuple[float, float, float, float]:
        """Integrate a driven shaft over ``dt`` within [low, high] in steps of at most :data:`STEP_S`:
        (position, velocity, last step's acceleration, the steps' mean f; 0 when it ends at rest)."""
        steps = max(1, math.ceil(dt / STEP_S))
        h = dt / steps
        want = drive.want
        limit, brake = drive.amax * h, drive.brake * h
        accel, load_sum = 0.0, 0.0
        for _ in range(steps):
            slowing = abs(want) < abs(velocity) or want * velocity < 0
            step_limit = brake if slowing else limit
            change = max(-step_limit, min(step_limit, want - velocity))
            velocity += change
            position += velocity * h
            if position > high or position < low:
                position, velocity = min(max(position, low), high), 0.0
            accel = change / h
            load_sum += self.load(velocity, accel)
        return position, velocity, accel, load_sum / steps if velocity else 0.0


@dataclass(frozen=True, slots=True)
class Drive:
    """What a mode without a position goal asks of the shaft (the module docstring's "Driven modes")."""

    mode: int  # Operating Mode
    want: float  # the speed it drives the shaft towards
    amax: float  # the most it speeds the shaft up
    brake: float  # the most it slows the shaft down
    cap: float  # the largest load share it draws
    goal: float  # its push, signed (0: none)

    def stalled(self, velocity: float) -> bool:
        """Pushing, but the shaft does not turn."""
        return velocity == 0.0 and self.goal != 0.0

    def load(self, velocity: float, mean: float) -> float:
        """The load share after a step that ends at ``velocity`` with mean f ``mean``: a stalled shaft draws
        ``cap`` (Velocity mode: its loop winds up to 1), as does one at rest in Current mode; else ``mean``,
        at most ``cap``."""
        stopped = self.stalled(velocity)
        if self.mode == m.VELOCITY_MODE:
            return 1.0 if stopped else mean
        if stopped or (velocity == 0.0 and self.mode == m.CURRENT_MODE):
            return self.cap
        return min(mean, self.cap)


class Heat:
    """A servo's temperature and overload timer (module docstring, "Heat")."""

    def __init__(self, rise_c: float, thermal_s: float, overload_s: float) -> None:
        self.rise_c = rise_c
        self.thermal_s = thermal_s
        self.overload_s = overload_s
        self.temperature = AMBIENT_C
        self.overloaded_s = 0.0  # time spent at f ≥ 0.99

    def step(self, dt: float, load: float, limit_c: int) -> int:
        """Warm or cool for ``dt`` at load share ``load``; the Hardware Error bits now due (0x04, 0x20).

        Exact over ``dt`` for a constant load: T → T∞ + (T − T∞)·e^(−dt/τ), T∞ = 30 °C + rise·f²."""
        steady = AMBIENT_C + self.rise_c * load * load
        x = dt / self.thermal_s
        decay = 1.0 - x + 0.5 * x * x if x < 1e-3 else math.exp(-x)  # the series is exact to 1e-10 there
        self.temperature = steady + (self.temperature - steady) * decay
        bits = 0
        if self.temperature >= limit_c:
            bits |= m.HW_OVERHEATING
        if load >= 0.99:
            self.overloaded_s += dt
            if self.overloaded_s >= self.overload_s:
                bits |= m.HW_OVERLOAD
        else:
            self.overloaded_s = 0.0
        return bits
