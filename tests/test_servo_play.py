"""``kinrig puppet CONFIG --play CLIP [--fit]``: every servo's speed is checked before anything moves."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import ROOT

from kinrig.cli import main
from kinrig.core.errors import InputError
from kinrig.core.mjcf import build_model
from kinrig.core.pose import rest_qpos
from kinrig.io.bundle import load_bundle
from kinrig.io.clip import read_clip
from kinrig.servo import EmulatedBus, load_puppet_config
from kinrig.servo.play import fastest_servo, fit_to_servos
from kinrig.servo.worker import dof_addresses

CRITTER = ROOT / "hardware" / "critter.toml"
# servo 6 (joint_17_y, rest -30°, max_speed 240°/s) turns 60° in 0.2 s = 300°/s, 25 % too fast; servo 3
# (joint_12_y, rest 30°) turns 40° in 0.2 s = 200°/s, which it can; both turn back more slowly
CLIP = """# critter: a too quick shoulder raise
t,joint_17_y,joint_12_y
0.0,-30,30
0.2,30,70
0.5,30,70
0.8,-30,30
1.0,-30,30
"""
# servo 6 waves 60° up and down in 0.1 s ramps (600°/s: 2.5× too fast); not holding at the turns, a servo
# that could not keep up would turn back short of them
WAVE = "t,joint_17_y,joint_12_y\n" + "".join(
    f"{0.1 * k:.1f},{30 if k % 2 else -30},{70 if k % 2 else 30}\n" for k in range(7)
)


@pytest.fixture(scope="module")
def critter() -> tuple[mujoco.MjModel, np.ndarray]:
    config = load_puppet_config(CRITTER)
    assert config.character is not None
    model = build_model(load_bundle(config.character), mesh=False)
    return model, rest_qpos(model)


def _clip(tmp_path: Path, text: str = CLIP) -> Path:
    path = tmp_path / "quick.csv"
    path.write_text(text)
    return path


def test_fastest_servo_and_the_stretch(tmp_path: Path, critter: tuple[mujoco.MjModel, np.ndarray]) -> None:
    model, rest = critter
    config = load_puppet_config(CRITTER)
    index, servo_rest = dof_addresses(model, [s.dof for s in config.servos])
    sequence = read_clip(_clip(tmp_path), model)
    fastest = fastest_servo(sequence, config.servos, index, servo_rest)
    assert fastest is not None and fastest.servo.id == 6 and fastest.start == 0.0  # the first 0.2 s ramp
    assert math.isclose(fastest.speed, 300.0) and math.isclose(fastest.ratio, 1.25)
    with pytest.raises(InputError) as info:
        fit_to_servos(sequence, config.servos, index, servo_rest, "quick.csv", fit=False)
    message = str(info.value)
    assert "\n" not in message and message.startswith("quick.csv: servo 6 (joint_17_y) would turn at 300°/s")
    assert "between t = 0 and 0.2 s, 25 % over its max_speed 240°/s (--fit plays it 1.25× slower)" in message
    fitted, factor, _ = fit_to_servos(sequence, config.servos, index, servo_rest, "quick.csv", fit=True)
    assert factor >= 1.25 and math.isclose(factor, 1.25)
    assert math.isclose(fitted.duration, 1.25 * sequence.duration)
    refit = fastest_servo(fitted, config.servos, index, servo_rest)
    assert refit is not None and refit.ratio <= 1.0  # now every servo can follow
    # a servo whose range is narrower than the joint's is judged on what it will be sent: clamped angles
    narrow = [replace(s, max_angle=20.0) if s.id == 6 else s for s in config.servos]
    slow = fastest_servo(sequence, narrow, index, servo_rest)  # 60° asked, 20° (its limit) sent in 0.2 s
    assert slow is not None and slow.servo.id == 3 and math.isclose(slow.speed, 200.0)


def test_too_fast_clip_is_refused_before_anything_moves(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = load_puppet_config(CRITTER)
    with EmulatedBus.for_config(config) as bus:
        status = main(["puppet", str(CRITTER), "--port", bus.port, "--play", str(_clip(tmp_path))])
        assert status == 2
        assert not bus.emulator.goal_log and not bus.emulator.torque_log  # nothing was sent at all
        assert not bus.emulator.instructions  # the port was not even opened
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"kinrig: error: {tmp_path / 'quick.csv'}:")
    assert "servo 6 (joint_17_y) would turn at 300°/s between t = " in err and "25 % over" in err


def test_fit_plays_within_every_servo_speed(tmp_path: Path, critter: tuple[mujoco.MjModel, np.ndarray]) -> None:
    model, rest = critter
    config = load_puppet_config(CRITTER)
    clip = _clip(tmp_path, WAVE)
    command = [sys.executable, "-m", "kinrig", "puppet", str(CRITTER), "--play", str(clip), "--fit"]
    with EmulatedBus.for_config(config) as bus:
        done = subprocess.run(
            [*command, "--port", bus.port],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        log = list(bus.emulator.goal_log)
    assert done.returncode == 0, done.stderr
    assert "fitted" in done.stdout and "2.5× slower" in done.stdout and "servo 6 (joint_17_y)" in done.stdout
    # every goal the bus received: inside the limits, and no faster than max_speed from one cycle to the next
    dt = 1.0 / config.bus.rate_hz
    last: dict[int, int] = {}
    goals: dict[int, list[int]] = {i: [] for i in config.ids}
    for _, servo_id, tick, outcome in log:
        servo = config.servo(servo_id)
        low, high = servo.tick_limits
        assert low <= tick <= high and outcome == "applied"
        if servo_id in last:
            assert abs(tick - last[servo_id]) <= servo.step_ticks(dt), (servo_id, last[servo_id], tick)
        last[servo_id] = tick
        goals[servo_id].append(tick)
    # and the servos followed the clip: its turning points were reached (unfitted, servo 6 would turn back
    # ~290 ticks short of them; a late cycle of this loaded machine may cut one by a step or two)
    index, servo_rest = dof_addresses(model, [s.dof for s in config.servos])
    sequence = read_clip(clip, model)
    for k, servo in enumerate(config.servos):
        angles = np.clip(sequence.qpos[:, index[k]] - servo_rest[k], *np.radians([servo.min_angle, servo.max_angle]))
        wanted = [servo.tick(float(a)) for a in angles]
        slack = 3 * servo.step_ticks(dt)
        assert abs(min(goals[servo.id]) - min(wanted)) <= slack and abs(max(goals[servo.id]) - max(wanted)) <= slack
    assert max(goals[6]) - min(goals[6]) > 600  # servo 6 did make the 60° turns (683 ticks)
