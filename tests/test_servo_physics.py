"""The emulated servo's equations, on one servo in explicit time (no bus, no clock): the profile, the load
share, the heat (the docstrings of kinrig.servo.emulator.motion and .physics)."""

from __future__ import annotations

import math

import pytest

from kinrig.servo import models as m
from kinrig.servo.emulator import motion
from kinrig.servo.emulator.physics import AMBIENT_C, Heat, Motor
from kinrig.servo.emulator.servo import EmulatedServo

XL430 = m.model_by_name("XL430-W250")


def _servo(**items: int) -> EmulatedServo:
    """An XL430 at tick 2048, the given items written (names of kinrig.servo.models), then torque on."""
    servo = EmulatedServo(1, XL430, 2048.0)
    for name, value in items.items():
        field = getattr(m, name)
        assert servo.write(field.address, value.to_bytes(field.size, "little", signed=True), 0.0) == (0, "applied")
    assert servo.write(m.TORQUE_ENABLE.address, b"\x01", 0.0) == (0, "applied")
    return servo


def _arrival(servo: EmulatedServo, goal: int, step: float = 0.001, limit: float = 10.0) -> float:
    """Seconds from writing ``goal`` (at t = 0) until Moving reads 0 (the shaft still, at the goal)."""
    assert servo.write(m.GOAL_POSITION.address, goal.to_bytes(4, "little"), 0.0)[0] == 0
    t = 0.0
    while t < limit:
        t = round(t + step, 9)
        servo.refresh(t)
        if not servo.get(m.MOVING):
            assert servo.get(m.PRESENT_POSITION) == goal
            return t
    raise AssertionError(f"not at {goal} after {limit} s")


def test_a_time_based_move_lasts_its_profile_velocity() -> None:
    # Drive Mode bit 2: Profile Velocity is the move's time (ms), Profile Acceleration its ramps
    servo = _servo(DRIVE_MODE=0x04, PROFILE_VELOCITY=800, PROFILE_ACCELERATION=200)
    # (integrated in 1 ms steps, each at the speed that brakes from where the step starts: a little early)
    assert 0.78 < _arrival(servo, 3048) <= 0.8
    vmax, amax = motion.time_limits(800, 200, 1000.0)
    assert (vmax, amax) == pytest.approx((1000.0 / 0.6, 1000.0 / 0.6 / 0.2))


def test_a_velocity_based_move_is_a_trapezoid() -> None:
    motor = Motor.of(XL430)
    servo = _servo(PROFILE_VELOCITY=100, PROFILE_ACCELERATION=50)
    vmax, amax = motion.velocity_limits(motor, 100, 265, 50)
    assert vmax == pytest.approx(100 * 0.229 / 60 * 4096) and amax == pytest.approx(50 * 214.577 / 3600 * 4096)
    distance = 1500
    # up to vmax, across, down again: d / vmax + vmax / amax
    assert _arrival(servo, 2048 + distance) == pytest.approx(distance / vmax + vmax / amax, abs=0.01)


def test_a_free_shaft_takes_friction_drag_and_acceleration() -> None:
    motor = Motor.of(XL430)
    assert motor.load(0.0, 1e9) == 0.0  # at rest: nothing
    assert motor.load(motor.no_load, 0.0) == pytest.approx(0.1 + 0.2)  # c_f + c_v at v0
    assert motor.load(-motor.no_load / 2, motor.a_stall / 2) == pytest.approx(0.1 + 0.1 + 0.5)
    assert motor.load(motor.no_load, motor.a_stall) == 1.0  # at most the stall current
    assert motor.free_speed(0.3) == pytest.approx(motor.no_load) and motor.free_speed(0.05) == 0.0


def test_heat_follows_its_closed_form_and_overheats_in_time() -> None:
    heat = Heat(rise_c=80.0, thermal_s=120.0, overload_s=2.0)
    t, bits = 0.0, 0
    while not bits & m.HW_OVERHEATING:
        bits |= heat.step(0.01, 1.0, 72)
        t += 0.01
    # dT/dt = (rise·f² − (T − 30))/τ from 30 °C at f = 1 reaches 72 °C at τ·ln(80 / (110 − 72))
    assert t == pytest.approx(120.0 * math.log(80.0 / 38.0), abs=0.02)
    assert bits & m.HW_OVERLOAD  # 2 s at stall current came first
    assert heat.temperature == pytest.approx(AMBIENT_C + 80.0 * (1 - math.exp(-t / 120.0)), abs=1e-6)
    assert heat.step(0.01, 0.5, 72) & m.HW_OVERLOAD == 0 and heat.overloaded_s == 0.0  # off the stall: reset
