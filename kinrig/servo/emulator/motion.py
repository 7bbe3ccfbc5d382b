"""Motion in the position modes (3, 4, 5): a trapezoidal profile from the shaft towards its target.

**The profile's limits** (vmax, amax), infinite where unlimited:

- velocity-based (Drive Mode bit 2 clear): vmax = Profile Velocity (0.229 rev/min units; 0: the Velocity
  Limit), amax = Profile Acceleration (214.577 rev/min² units; 0: unlimited);
- time-based (bit 2 set), worked out when a move starts, d ticks away: Profile Velocity is the move's time
  t and Profile Acceleration its acceleration time t_a (ms; t_a at most t/2): vmax = d / (t − t_a), amax =
  vmax / t_a (t_a = 0: unlimited; t = 0 or d = 0: a step).

With both unlimited the shaft steps to the target. Otherwise the profile is integrated in n = ⌈dt / 1 ms⌉
steps of h = dt / n: with the target d ticks away the shaft's speed towards it is to be

    s = min(vmax, d / h, √(2 · amax · d))

(the last: it can still brake to a stop at the target), its velocity changes by at most amax · h towards
that, it moves v · h and lands on the target rather than pass it. A bound (an obstacle, :mod:`.physics`)
stops it where it stands.
"""

from __future__ import annotations

import math

from kinrig.servo.emulator.physics import STEP_S, Motor

Limits = tuple[float, float]  # (vmax ticks/s, amax ticks/s²)
UNLIMITED: Limits = (math.inf, math.inf)


def velocity_limits(motor: Motor, profile_velocity: int, velocity_limit: int, profile_accel: int) -> Limits:
    """The limits of a velocity-based profile (module docstring) from the table's values."""
    velocity = profile_velocity or velocity_limit
    return (velocity * motor.ticks_per_unit if velocity else math.inf), motor.accel(profile_accel)


def time_limits(total_ms: int, ramp_ms: int, distance: float) -> Limits:
    """The limits that make a time-based move of ``distance`` ticks last ``total_ms`` (module docstring)."""
    total, ramp = total_ms / 1000.0, ramp_ms / 1000.0
    if total <= 0 or distance == 0:
        return UNLIMITED
    ramp = min(ramp, total / 2)
    vmax = distance / (total - ramp)
    return vmax, (vmax / ramp if ramp > 0 else math.inf)


def follow(
    motor: Motor,
    position: float,
    velocity: float,
    target: float,
    limits: Limits,
    dt: float,
    low: float = -math.inf,
    high: float = math.inf,
) -> tuple[float, float, float, float]:
    """The shaft after ``dt`` of the profile towards ``target`` within [low, high]: (position, velocity, the
    last step's acceleration, the mean of the steps' load shares f, :meth:`Motor.load`)."""
    vmax, amax = limits
    if math.isinf(vmax) and math.isinf(amax):
        return min(max(target, low), high), 0.0, 0.0, 0.0
    steps = max(1, math.ceil(dt / STEP_S))
    h = dt / steps
    accel = 0.0
    limit = amax * h
    load, load_sum = motor.load, 0.0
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
        if position > high:
            position, velocity = high, 0.0
        elif position < low:
            position, velocity = low, 0.0
        accel = change / h
        if velocity:
            load_sum += load(velocity, accel)
    return position, velocity, accel, load_sum / steps
