"""``kinrig puppet CONFIG --play CLIP [--fit]``: every servo's speed is checked before anything moves."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from kinrig.bundle import load_bundle
from kinrig.cli import main
from kinrig.errors import InputError
from kinrig.mjcf import build_model
from kinrig.paths import REPO_ROOT
from kinrig.pose import rest_qpos
from kinrig.servo import EmulatedBus, load_puppet_config
from kinrig.servo.play import fastest_servo, fit_to_servos, load_pose_sequence
from kinrig.servo.worker import dof_addresses

CRITTER = REPO_ROOT / "hardware" / "critter.toml"
# servo 6 (joint_17_y, rest -30°, max_speed 240°/s) turns 60° in 0.2 s = 300°/s, 25 % too fast; servo 3
# (joint_12_y, rest 30°) turns 40° in 0.2 s = 200°/s, which it can
CLIP = """# critter: a too quick shoulder raise
t,joint_17_y,joint_12_y
0.0,-30,30
0.2,30,70
0.5,30,70
0.7,-30,30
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
    sequence = load_pose_sequence(_clip(tmp_path), model, rest)
    fastest = fastest_servo(sequence, config.servos, index, servo_rest)
    assert fastest.servo.id == 6 and fastest.row in (0, 2)  # both 0.2 s ramps of servo 6
    assert math.isclose(fastest.speed, 300.0) and math.isclose(fastest.ratio, 1.25)
    with pytest.raises(InputError) as info:
        fit_to_servos(sequence, config.servos, index, servo_rest, "quick.csv", fit=False)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"quick.csv:{sequence.line(fastest.row + 1)}: ")
    assert "servo 6 (joint_17_y) would turn at 300°/s" in message and "25 % over its max_speed 240°/s" in message
    fitted, factor, _ = fit_to_servos(sequence, config.servos, index, servo_rest, "quick.csv", fit=True)
    assert factor >= 1.25 and math.isclose(factor, 1.25)
    assert math.isclose(fitted.duration, 1.25 * sequence.duration)
    assert fastest_servo(fitted, config.servos, index, servo_rest).ratio <= 1.0  # now every servo can follow
    # a clip beyond a servo's angle limits is judged on what the servo will be sent: the clamped angles
    beyond = load_pose_sequence(_clip(tmp_path, "t,joint_17_y\n0,-30\n1,170\n"), model, rest)
    slow = fastest_servo(beyond, config.servos, index, servo_rest)  # 200° asked, 70° (the limit) sent
    assert slow.servo.id == 6 and math.isclose(slow.speed, 70.0)
    assert fit_to_servos(beyond, config.servos, index, servo_rest, "x.csv", fit=False)[1] == 1.0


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
    sequence = load_pose_sequence(clip, model, rest)
    for k, servo in enumerate(config.servos):
        angles = np.clip(sequence.qpos[:, index[k]] - servo_rest[k], *np.radians([servo.min_angle, servo.max_angle]))
        wanted = [servo.tick(float(a)) for a in angles]
        slack = 3 * servo.step_ticks(dt)
        assert abs(min(goals[servo.id]) - min(wanted)) <= slack and abs(max(goals[servo.id]) - max(wanted)) <= slack
    assert max(goals[6]) - min(goals[6]) > 600  # servo 6 did make the 60° turns (683 ticks)
