"""Calibration and the puppet as input, against the emulator through the real SDK."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
from servo_testing import config_text
from waiting import until

from kinrig.cli import main
from kinrig.core.pose import rest_qpos
from kinrig.servo import EmulatedBus, PuppetReader, load_puppet_config, read_puppet_pose
from kinrig.servo import models as m

IDS = [1, 2, 3, 4, 5, 6]


def _servos() -> list[dict]:
    return [
        {
            "id": i,
            "dof": f"joint_{12 + i // 3}_{'xyz'[i % 3]}",
            "direction": 1 if i % 2 else -1,
            "gear_ratio": 1.0 + i / 4,
            "min_angle": -40.0,
            "max_angle": 40.0,
        }
        for i in IDS
    ]


def test_calibrate_writes_the_offsets_read_from_the_bus(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "puppet.toml"
    text = "# hand-written comment\n" + config_text(_servos(), name="arm")
    path.write_text(text)
    posed = {i: 1700 + 37 * i for i in IDS}  # where the user left the limp puppet
    with EmulatedBus(IDS) as bus:
        for i, tick in posed.items():
            bus.emulator.set_position(i, tick)
        # one servo still holds torque (its goal = where it is): calibrate turns it off
        servo = bus.emulator.servos[3]
        servo.write(m.GOAL_POSITION.address, posed[3].to_bytes(4, "little"), time.monotonic())
        servo.write(m.TORQUE_ENABLE.address, b"\x01", time.monotonic())
        assert bus.emulator.torque(3)
        assert main(["puppet", "calibrate", str(path), "--port", bus.port, "--yes"]) == 0
        assert not any(bus.emulator.torque(i) for i in IDS)
    config = load_puppet_config(path)
    assert {s.id: s.zero_offset for s in config.servos} == posed
    new = path.read_text()
    assert new.startswith("# hand-written comment\n")
    for tick in posed.values():
        text = text.replace("zero_offset = 2048", f"zero_offset = {tick}", 1)
    assert new == text  # nothing but the offsets changed
    assert os.listdir(tmp_path) == ["puppet.toml"]  # written atomically: no temporary left
    assert "wrote 6 zero offsets" in capsys.readouterr().out


@pytest.fixture(scope="module")
def model(armadillo_skeleton: mujoco.MjModel) -> mujoco.MjModel:
    return armadillo_skeleton


def test_puppet_as_input_poses_the_model(tmp_path: Path, model: mujoco.MjModel) -> None:
    path = tmp_path / "puppet.toml"
    servos = _servos()
    path.write_text(config_text(servos))
    config = load_puppet_config(path)
    rest = rest_qpos(model)
    angles = {1: 0.3, 2: -0.2, 3: 0.5, 4: -0.4, 5: 0.1, 6: 0.25}  # radians from rest
    with EmulatedBus(IDS) as bus:
        for servo in config.servos:
            bus.emulator.set_position(servo.id, round(servo.tick(angles[servo.id])))
        qpos = read_puppet_pose(config, bus.port, model)
        assert not any(bus.emulator.torque(i) for i in IDS)
        with PuppetReader(config, bus.port, rate_hz=100.0) as reader:
            reader.bind(model)
            bus.emulator.set_position(1, round(config.servo(1).tick(-0.6)))  # the user moves a joint
            until(lambda: abs(reader.angles()[0][0] + 0.6) < 1e-2, "the reader to see the joint move")
            live = rest.copy()
            assert reader.apply(live) and reader.stats()["reads"] > 1
    tick_angle = 2 * math.pi / 4096
    for servo in config.servos:
        address = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, servo.dof)]
        # one tick of the servo is 2π/4096/gear of the joint
        assert abs(qpos[address] - (rest[address] + angles[servo.id])) <= tick_angle / servo.gear_ratio
        expected = -0.6 if servo.id == 1 else angles[servo.id]
        assert abs(live[address] - (rest[address] + expected)) <= tick_angle / servo.gear_ratio
    bound = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, s.dof)] for s in config.servos]
    untouched = np.setdiff1d(np.arange(model.nq), bound)
    assert np.array_equal(qpos[untouched], rest[untouched])
