"""A robot's puppet: ``kinrig puppet init ROBOT.xml`` → ``servo-sim --config`` → ``puppet --play --fit``.

Through the real dynamixel_sdk on a pty to the emulator, with the course's robot models (OP3: 20 XM430-W350
servos, its joints have no ranges; ToddlerBot: 22 hinges with ranges).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from test_bvh import WALK

from kinrig.cli import main
from kinrig.io.clip import read_clip
from kinrig.io.robot import compile_robot, load_robot
from kinrig.servo import EmulatedBus, load_puppet_config
from kinrig.servo import models as m
from kinrig.servo.config import PuppetConfig
from kinrig.servo.worker import dof_addresses

ROBOTS = ROOT.parent / "shared" / "data" / "robots"
OP3 = ROBOTS / "op3" / "op3.xml"
TODDLERBOT = ROBOTS / "toddlerbot" / "toddy_mocap.xml"
pytestmark = pytest.mark.skipif(not OP3.is_file(), reason="the course's robot models are not there")

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _init(tmp_path: Path, robot: Path, *options: str, name: str = "robot.toml") -> tuple[int, Path]:
    output = tmp_path / name
    return main(["puppet", "init", str(robot), "-o", str(output), *options]), output


def test_init_op3_gives_20_servos_at_their_full_turn(tmp_path: Path) -> None:
    status, output = _init(tmp_path, OP3)
    assert status == 0
    config = load_puppet_config(output)  # the written config loads back
    robot = load_robot(OP3)
    assert config.ids == list(range(1, 21))
    assert [s.dof for s in config.servos] == [j.name for j in robot.joints]  # one per actuator, in order
    assert config.character == OP3.resolve()
    # 20 replies after 500 µs each would not fit a 100 Hz cycle: the servos are told to reply at once
    assert config.bus.return_delay_us == 0
    for servo in config.servos:
        # OP3's joints have no range: the servo's full turn, 0…4095 from its middle tick
        assert servo.model.name == "XM430-W350" and servo.zero_offset == 2048 and servo.direction == 1
        assert servo.tick_limits == (0, 4095)
        assert math.isclose(servo.max_speed, 46 * 6)  # the XM430-W350's no-load speed, 46 rpm
    # every servo names a hinge of the model: the mirror binds to it
    dof_addresses(compile_robot(OP3), [s.dof for s in config.servos])


def test_init_toddlerbot_takes_the_ranges_from_its_file(tmp_path: Path) -> None:
    status, output = _init(tmp_path, TODDLERBOT, "--model", "XL430-W250", "--ids", "11-32", "--baud", "2000000")
    assert status == 0
    config = load_puppet_config(output)
    robot = load_robot(TODDLERBOT)
    joints = {j.name: j for j in robot.joints}
    assert config.ids == list(range(11, 33)) and config.bus.baudrate == 2_000_000
    assert [s.dof for s in config.servos] == [joint for _, joint in robot.actuators]  # the actuators' order
    for servo in config.servos:
        assert servo.model.name == "XL430-W250"
        limits = joints[servo.dof].range
        assert limits is not None
        low, high = np.degrees(limits)  # qpos0 of every hinge is 0: angles from rest are the joint's own
        assert abs(servo.min_angle - low) <= 1e-6
        if servo.dof == "right_sho_pitch":  # -90…180°: the servo turns to 179.91° from its middle
            assert servo.max_angle == 2047 * 360 / 4096 and servo.tick_limits[1] == 4095
        else:
            assert abs(servo.max_angle - high) <= 1e-6


ARM = """<mujoco><worldbody><body name="base"><geom size="0.05"/>
  <body name="upper"><joint name="shoulder" axis="0 1 0" range="-30 60"/><geom size="0.05"/>
    <body name="lower" pos="0 0 0.3"><joint name="elbow" axis="1 0 0"/><geom size="0.05"/>
      <body name="hand" pos="0 0 0.3"><joint name="wrist" axis="0 0 1" range="-200 200"/><geom size="0.05"/>
        <body name="finger" pos="0 0 0.1"><joint name="slider" type="slide"/><geom size="0.02"/></body>
      </body></body></body></body></worldbody>
  <keyframe><key name="rest" qpos="0.5 0 0 0"/></keyframe>
  ACTUATORS
</mujoco>"""


@pytest.mark.parametrize(
    ("actuators", "dofs"),
    [
        # a position and a velocity actuator on the elbow, one on the shoulder, none on the wrist: actuator order
        (
            '<actuator><position joint="elbow"/><velocity joint="elbow"/><motor joint="shoulder"/>'
            '<motor joint="slider"/></actuator>',
            ["elbow", "shoulder"],
        ),
        ("", ["shoulder", "elbow", "wrist"]),  # no actuator: every hinge, in joint order
    ],
)
def test_init_puts_a_servo_on_each_actuated_hinge(tmp_path: Path, actuators: str, dofs: list[str]) -> None:
    robot = tmp_path / "arm.xml"
    robot.write_text(ARM.replace("ACTUATORS", actuators))
    status, output = _init(tmp_path, robot)
    assert status == 0
    config = load_puppet_config(output)
    assert [s.dof for s in config.servos] == dofs and config.ids == list(range(1, len(dofs) + 1))
    servos = {s.dof: s for s in config.servos}
    # angles from the keyframe rest (shoulder at 0.5 rad): the file's -30…60° less 28.65°
    shoulder = servos["shoulder"]
    assert abs(shoulder.min_angle - (-30 - math.degrees(0.5))) <= 1e-6
    assert abs(shoulder.max_angle - (60 - math.degrees(0.5))) <= 1e-6
    assert servos["elbow"].tick_limits == (0, 4095)  # no range: the full turn
    if "wrist" in servos:  # ±200° is more than a servo turns: cut to its turn
        assert servos["wrist"].tick_limits == (0, 4095) and servos["wrist"].min_angle == -180.0


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("kinrig: error: ") and "Traceback" not in err
    return err


def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _init(tmp_path, OP3, "--model", "XM999")[0] == 2
    assert "--model: unknown servo model 'XM999'" in _one_line_error(capsys)
    assert _init(tmp_path, OP3, "--ids", "1-12")[0] == 2
    assert "--ids gives 12 ids for the 20 servos of" in _one_line_error(capsys)
    assert _init(tmp_path, OP3, "--model", "1-19=XL430-W250")[0] == 2
    assert "--model: no model for id 20" in _one_line_error(capsys)
    balls = tmp_path / "balls.xml"
    balls.write_text(
        '<mujoco><worldbody><body name="a"><joint name="j" type="ball"/><geom size="0.1"/>'
        '<body name="b" pos="0 0 0.3"><joint name="s" type="slide"/><geom size="0.1"/></body>'
        "</body></worldbody></mujoco>"
    )
    assert _init(tmp_path, balls)[0] == 2
    err = _one_line_error(capsys)
    assert f"{balls}: no hinge joint to put a servo on (its movable joints: 1 ball, 1 slide)" in err
    assert _init(tmp_path, tmp_path / "nonesuch.xml")[0] == 2
    assert "nonesuch.xml: no such file" in _one_line_error(capsys)
    assert sorted(os.listdir(tmp_path)) == ["balls.xml"]  # no config, no temporary file
    # an existing config (calibrated, perhaps) is kept unless --force
    assert _init(tmp_path, OP3)[0] == 0
    output = tmp_path / "robot.toml"
    before = output.read_text()
    capsys.readouterr()
    assert _init(tmp_path, TODDLERBOT)[0] == 2
    assert "robot.toml: exists" in _one_line_error(capsys) and output.read_text() == before
    assert _init(tmp_path, TODDLERBOT, "--force")[0] == 0 and len(load_puppet_config(output).servos) == 22


def test_calibrating_keeps_a_full_turn_servo_at_its_full_turn(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, output = _init(tmp_path, OP3)
    config = load_puppet_config(output)
    text = output.read_text()
    posed = {i: 2048 + 45 * (i - 10) for i in config.ids}  # where the limp puppet was posed at rest
    with EmulatedBus(config.ids, model="XM430-W350", positions={i: float(t) for i, t in posed.items()}) as bus:
        assert main(["puppet", "calibrate", str(output), "--port", bus.port, "--yes"]) == 0
    calibrated = load_puppet_config(output)
    for servo in calibrated.servos:
        # its whole turn, 0…4095, now about the measured offset (the old angles would leave it: -180° from 1643)
        assert servo.zero_offset == posed[servo.id] and servo.tick_limits == (0, 4095)
        assert servo.min_angle == -posed[servo.id] * 360 / 4096
        assert servo.max_angle == (4095 - posed[servo.id]) * 360 / 4096
    changed = [(a, b) for a, b in zip(text.splitlines(), output.read_text().splitlines(), strict=True) if a != b]
    assert {a.split("=")[0].strip() for a, _ in changed} == {"zero_offset", "min_angle", "max_angle"}
    assert "wrote 20 zero offsets" in capsys.readouterr().out


def test_servo_sim_serves_the_config_at_its_baud_rate(tmp_path: Path) -> None:
    _, output = _init(tmp_path, OP3, "--baud", "2000000")
    sim = subprocess.Popen(
        [sys.executable, "-m", "kinrig", "servo-sim", "--config", str(output)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert sim.stdout is not None
        port = sim.stdout.readline().strip()
        scan = [sys.executable, "-m", "kinrig", "puppet", "scan", "--port", port, "--latency-ms", "1"]
        found = subprocess.run([*scan, "--baud", "2000000"], capture_output=True, text=True, timeout=60, env=ENV)
        assert found.returncode == 0, found.stderr
        assert f"20 servo(s) on {port} at 2000000 baud" in found.stdout
        assert found.stdout.count("XM430-W350 (model number 1020)") == 20
    finally:
        sim.terminate()
        sim.wait(timeout=10)
        assert sim.stdout is not None and sim.stderr is not None
        sim.stdout.close()
        sim.stderr.close()


def _op3_clip(path: Path, joints: list[str]) -> None:
    """1 s of smooth motion of every OP3 joint (degrees, 50 frames a second): each turns by a sine of one
    period on its way to an end angle; head_pan swings to 200°, past what its servo reaches (179.9°); at
    about 630°/s head_pan and the largest sines are 2.3× faster than an XM430-W350 turns."""
    t = np.linspace(0.0, 1.0, 51)
    ease = t * t * (3.0 - 2.0 * t)  # 0 → 1, smoothly
    columns = []
    for k, _ in enumerate(joints):
        end = (-1.0) ** k * (5.0 + 2.0 * k)
        swing = 200.0 * np.sin(np.pi * t) if k == 0 else (20.0 + 3.0 * k) * np.sin(2.0 * np.pi * t)
        columns.append(end * ease + swing)
    rows = [",".join(f"{v:.6f}" for v in (time, *values)) for time, *values in zip(t, *columns, strict=True)]
    path.write_text("t," + ",".join(joints) + "\n" + "\n".join(rows) + "\n")


def _goals_within_limits_and_speeds(
    config: PuppetConfig, log: list[tuple[float, int, int, str]]
) -> dict[int, list[int]]:
    """Each servo's Goal Positions in the order the bus received them, checked: every one applied, inside the
    servo's limits, and no faster than its max_speed from one cycle to the next."""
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
    return goals


def test_a_clip_on_20_servos_plays_within_their_limits_and_speeds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, output = _init(tmp_path, OP3)
    config = load_puppet_config(output)
    clip = tmp_path / "op3.csv"
    _op3_clip(clip, [s.dof for s in config.servos])
    command = [sys.executable, "-m", "kinrig", "puppet", str(output), "--play", str(clip)]
    with EmulatedBus.for_config(config) as bus:
        capsys.readouterr()
        assert main(command[3:] + ["--port", bus.port]) == 2  # without --fit: refused before anything moves
        assert "servo 1 (head_pan) would turn at" in _one_line_error(capsys) and not bus.emulator.goal_log
        done = subprocess.run(
            [*command, "--fit", "--port", bus.port], capture_output=True, text=True, timeout=120, env=ENV
        )
        log = list(bus.emulator.goal_log)
        present = {i: bus.emulator.present(i) for i in config.ids}
        delays = {bus.emulator.value(i, m.RETURN_DELAY_TIME) for i in config.ids}
    assert done.returncode == 0, done.stderr
    assert "fitted" in done.stdout and "mirroring 20 servos" in done.stdout and "faults: none" in done.stdout
    goals = _goals_within_limits_and_speeds(config, log)
    dt = 1.0 / config.bus.rate_hz
    # the servos followed the clip (its extremes reached; head_pan's cut at its limit) and end where it ends
    model = compile_robot(OP3)
    index, rest = dof_addresses(model, [s.dof for s in config.servos])
    sequence = read_clip(clip, model)
    for k, servo in enumerate(config.servos):
        angles = np.clip(sequence.qpos[:, index[k]] - rest[k], *np.radians([servo.min_angle, servo.max_angle]))
        wanted = [servo.tick(float(a)) for a in angles]
        slack = 3 * servo.step_ticks(dt)
        assert abs(min(goals[servo.id]) - min(wanted)) <= slack and abs(max(goals[servo.id]) - max(wanted)) <= slack
        assert abs(present[servo.id] - wanted[-1]) <= 1.5, (servo.label, present[servo.id], wanted[-1])
    assert max(goals[1]) == 4095  # head_pan was held at its limit, not sent past it
    assert delays == {0}  # the config's return_delay_us reached every servo (the factory value is 250: 500 µs)


@pytest.mark.skipif(not WALK.exists(), reason="the shared CMU walk is not present")
def test_the_retargeted_cmu_walk_plays_on_20_servos_within_their_limits_and_speeds(tmp_path: Path) -> None:
    """``kinrig retarget`` of the CMU walk onto OP3 (2 s of it), then ``puppet init`` → the config's emulated
    bus (what ``servo-sim --config`` serves) → ``puppet --play --fit``, through the real SDK on a pty: every goal
    inside the limits and speeds, the servos follow the walk's joints and end where it ends."""
    walk = tmp_path / "walk.csv"
    assert main(["retarget", str(WALK), str(OP3), "-o", str(walk), "--frames", "120:360", "--quiet"]) == 0
    _, output = _init(tmp_path, OP3)
    config = load_puppet_config(output)
    command = [sys.executable, "-m", "kinrig", "puppet", str(output), "--play", str(walk), "--fit"]
    with EmulatedBus.for_config(config) as bus:
        done = subprocess.run([*command, "--port", bus.port], capture_output=True, text=True, timeout=120, env=ENV)
        log = list(bus.emulator.goal_log)
        present = {i: bus.emulator.present(i) for i in config.ids}
    assert done.returncode == 0, done.stderr
    assert "mirroring 20 servos" in done.stdout and "faults: none" in done.stdout
    goals = _goals_within_limits_and_speeds(config, log)
    model = compile_robot(OP3)
    index, rest = dof_addresses(model, [s.dof for s in config.servos])
    clip = read_clip(walk, model)
    moving = 0
    for k, servo in enumerate(config.servos):
        wanted = [servo.tick(float(a)) for a in clip.qpos[:, index[k]] - rest[k]]
        slack = 3 * servo.step_ticks(1.0 / config.bus.rate_hz)
        low, high = min(goals[servo.id]), max(goals[servo.id])
        assert low <= min(wanted) + slack and high >= max(wanted) - slack  # the walk's extremes reached
        start = servo.zero_offset  # the emulated servos start at rest, then turn to the walk's first pose
        assert low >= min(*wanted, start) - slack and high <= max(*wanted, start) + slack  # and nothing beyond
        assert abs(present[servo.id] - wanted[-1]) <= 1.5, (servo.label, present[servo.id], wanted[-1])
        moving += max(wanted) - min(wanted) > 20  # more than 1.8°
    assert moving >= 12  # the legs and arms walk
