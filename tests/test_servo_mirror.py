"""The mirror thread against 12 emulated servos, through the real SDK over a pty: accuracy, safety, exit."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterable
from pathlib import Path

import dynamixel_sdk as sdk
import mujoco
import numpy as np
import pytest
from conftest import course_config
from servo_testing import write_config
from waiting import until

from kinrig.core.errors import KinrigError
from kinrig.core.pose import rest_qpos
from kinrig.servo import EmulatedBus, Mirror, PuppetConfig
from kinrig.servo import models as m

IDS = list(range(1, 13))


@pytest.fixture(scope="module")
def model(armadillo_skeleton: mujoco.MjModel) -> mujoco.MjModel:
    return armadillo_skeleton


def _servos(max_speed: float = 720.0) -> list[dict]:
    """12 servos on armadillo DOFs with mixed directions, offsets and gear ratios."""
    return [
        {
            "id": i,
            "dof": f"joint_{i + 1}_{'xyz'[i % 3]}",
            "zero_offset": 1400 + 100 * i,
            "direction": -1 if i % 2 else 1,
            "gear_ratio": [1.0, 1.5, 2.0][i % 3],
            "min_angle": -50.0,
            "max_angle": 45.0,
            "max_speed": max_speed,
        }
        for i in IDS
    ]


def _qpos_addresses(model: mujoco.MjModel, servos: list[dict]) -> list[int]:
    return [int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, s["dof"])]) for s in servos]


def _expected_tick(servo: dict, angle: float) -> float:
    """The config's mapping, written out: offset + direction · gear · θ · 4096 / 2π (θ in radians from rest)."""
    return servo["zero_offset"] + servo["direction"] * servo["gear_ratio"] * angle * 4096 / (2 * math.pi)


def test_pose_sequence_reaches_commanded_angles(tmp_path: Path, model: mujoco.MjModel) -> None:
    servos = _servos()
    config = write_config(tmp_path / "p.toml", servos)
    addresses = _qpos_addresses(model, servos)
    rest = rest_qpos(model)
    rng = np.random.default_rng(6)
    with EmulatedBus(IDS) as bus, Mirror(config, bus.port, rate_hz=100.0) as mirror:
        mirror.bind(model)
        for _ in range(4):
            angles = rng.uniform(-0.7, 0.7, len(servos))  # radians from rest, inside ±40°
            qpos = rest.copy()
            qpos[addresses] += angles
            assert mirror.settle(qpos, timeout=10.0)
            for servo, angle in zip(servos, angles, strict=True):
                present = bus.emulator.present(servo["id"])
                assert abs(present - _expected_tick(servo, angle)) <= 1.0, servo
                # direction: a positive angle turns a direction=-1 servo below its offset
                assert np.sign(present - servo["zero_offset"]) == np.sign(servo["direction"] * angle)
        stats = mirror.stats()
        assert stats["cycles"] > 0 and stats["max_tracking_error_ticks"] > 0  # (a loaded machine may add timeouts)
    assert not any(bus.emulator.torque(i) for i in IDS)  # torque off after a normal exit


def _check_goals(log: Iterable[tuple[float, int, int, str]], config: PuppetConfig, step: np.ndarray) -> None:
    """Every goal the bus received lies within its servo's limits and moves at most one step a cycle."""
    limits = {s.id: s.tick_limits for s in config.servos}
    steps = dict(zip(config.ids, step, strict=True))
    last: dict[int, int] = {}
    for _, servo_id, tick, _ in log:
        low, high = limits[servo_id]
        assert low <= tick <= high, (servo_id, tick, low, high)
        if servo_id in last:
            assert abs(tick - last[servo_id]) <= steps[servo_id], (servo_id, last[servo_id], tick)
        last[servo_id] = tick


def test_limits_and_step_limit_hold_for_wild_input(tmp_path: Path, model: mujoco.MjModel) -> None:
    """The mirror's own bounds, whatever the input: every goal within the limits, one step a cycle at most.
    The feeder below starves this process's other threads; on a loaded machine the mirror thread can then
    miss the servos' Bus Watchdog (100 ms) and they rightly stop (goals refused, then taken back from where
    they stand): that second layer has its own tests, so here it is off and only the mirror's bounds count."""
    config = write_config(tmp_path / "p.toml", _servos(max_speed=90.0), safety={"bus_watchdog_ms": 0})
    rng = np.random.default_rng(1)
    stop = threading.Event()
    with EmulatedBus(IDS) as bus, Mirror(config, bus.port, rate_hz=200.0) as mirror:
        mirror.bind(model)

        def feed() -> None:  # IK gone mad: huge angles, NaN and infinities, as fast as possible
            while not stop.is_set():
                qpos = rng.uniform(-1e3, 1e3, model.nq) * rng.choice([1e-3, 1.0, 1e6], model.nq)
                if rng.random() < 0.1:
                    qpos[rng.integers(model.nq)] = rng.choice([np.nan, np.inf, -np.inf])
                mirror.submit(qpos)

        feeder = threading.Thread(target=feed)
        feeder.start()
        try:

            def enough() -> bool:  # 150 cycles, and every kind of wild input met (a starved feeder sends few poses)
                wild = all(mirror.counts[kind] > 0 for kind in ("clamped", "step_limited", "bad_pose"))
                return wild and mirror.cycles >= 150 and len(bus.emulator.goal_log) >= 12 * 150

            until(enough, "150 mirror cycles that met every kind of wild input", timeout=120)
        finally:
            stop.set()
            feeder.join()
        stats = mirror.stats()
        step = mirror.full_step_ticks  # the configured speed; the heat guard may only lower it
    log = bus.emulator.goal_log
    assert len(log) >= 12 * 100
    _check_goals(log, config, step)
    assert stats["clamped"] > 0 and stats["step_limited"] > 0 and stats["bad_pose"] > 0
    assert stats["poses_submitted"] > stats["cycles"]  # many poses per cycle: only the newest is used
    assert all(outcome == "applied" for *_, outcome in log)


def test_latest_pose_wins_and_watchdog_holds(tmp_path: Path, model: mujoco.MjModel) -> None:
    servos = _servos(max_speed=40.0)
    config = write_config(tmp_path / "p.toml", servos, bus={"watchdog_s": 0.25})
    addresses = _qpos_addresses(model, servos)
    rest = rest_qpos(model)
    at_rest = {s["id"]: s["zero_offset"] for s in servos}
    with EmulatedBus(IDS, positions=at_rest) as bus, Mirror(config, bus.port, rate_hz=100.0) as mirror:
        mirror.bind(model)
        for k in range(5000):  # a burst of stale poses, then the one that counts
            qpos = rest.copy()
            qpos[addresses] = rest[addresses] + 0.001 * (k % 7)
            mirror.submit(qpos)
        target = rest.copy()
        target[addresses] += 0.6  # 34°: with 40°/s this takes longer than the watchdog allows
        mirror.submit(target)
        until(lambda: mirror.stats()["holding"], "the mirror to hold (no new pose for watchdog_s)")
        held = dict(mirror.stats()["goal"])
        cycles = mirror.cycles
        until(lambda: mirror.cycles >= cycles + 20, "20 more cycles")
        stats = mirror.stats()
        assert stats["holding"] and stats["watchdog_holds"] > 0
        assert stats["goal"] == held  # nothing moves while holding
        wanted = {s["id"]: round(_expected_tick(s, 0.6)) for s in servos}
        for servo in servos:  # moved towards the newest pose (never towards the stale ones) but stopped short
            start, goal = servo["zero_offset"], held[servo["id"]]
            assert abs(goal - start) > 50 and np.sign(goal - start) == np.sign(wanted[servo["id"]] - start)
            assert abs(goal - wanted[servo["id"]]) > 50
        assert stats["poses_submitted"] == 5001


def test_hold_keeps_torque_on_and_bind_names_a_missing_dof(tmp_path: Path, model: mujoco.MjModel) -> None:
    servos = _servos()
    servos[3]["dof"] = "joint_40_x"
    bad = write_config(tmp_path / "bad.toml", servos)
    with pytest.raises(KinrigError, match="joint_40_x"):
        Mirror(bad, "/dev/null").bind(model)
    config = write_config(tmp_path / "p.toml", _servos())
    with EmulatedBus(IDS) as bus:
        with Mirror(config, bus.port, hold=True) as mirror:
            mirror.bind(model)
            mirror.submit(rest_qpos(model))
            until(lambda: len(bus.emulator.goal_log) >= 12 * 5, "goals on the bus")
        assert all(bus.emulator.torque(i) for i in IDS)


def _play_file(path: Path, servos: list[dict], seconds: float, steps: int = 20) -> Path:
    rng = np.random.default_rng(3)
    lines = ["# a test sequence", "t," + ",".join(s["dof"] for s in servos)]
    for k in range(steps + 1):
        angles = rng.uniform(-30.0, 30.0, len(servos))
        lines.append(f"{k * seconds / steps:.3f}," + ",".join(f"{a:.3f}" for a in angles))
    path.write_text("\n".join(lines) + "\n")
    return path


def _puppet_command(config: Path, port: str, play: Path) -> list[str]:
    return [sys.executable, "-m", "kinrig", "puppet", str(config), "--port", port, "--play", str(play)]


def _mirroring(bus: EmulatedBus, goals: int) -> Callable[[], bool]:
    """True once every servo's torque is on and the bus received ``goals`` goals."""
    return lambda: all(bus.emulator.torque(i) for i in IDS) and len(bus.emulator.goal_log) >= goals


def test_play_then_torque_off_and_signals_turn_torque_off(tmp_path: Path) -> None:
    """Real subprocesses: a normal end of --play, then SIGTERM and Ctrl-C (SIGINT) in the middle of one."""
    course_config("armadillo")
    servos = _servos()
    config = tmp_path / "p.toml"
    write_config(config, servos, character="course:armadillo")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with EmulatedBus(IDS) as bus:
        done = subprocess.run(
            _puppet_command(config, bus.port, _play_file(tmp_path / "short.csv", servos, 0.5, steps=2)),
            capture_output=True,
            text=True,
            timeout=60,
            env=env,
        )
        assert done.returncode == 0, done.stderr
        assert "torque off" in done.stdout
        assert bus.emulator.goal_log and not any(bus.emulator.torque(i) for i in IDS)

        for number, status in ((signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGINT, 130)):
            child = subprocess.Popen(
                _puppet_command(config, bus.port, _play_file(tmp_path / "long.csv", servos, 30.0)),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
                env=env,
            )
            try:
                until(_mirroring(bus, len(bus.emulator.goal_log) + 12 * 20), "the puppet to mirror", timeout=30)
                child.send_signal(number)
                _, errors = child.communicate(timeout=20)
            finally:
                if child.poll() is None:
                    child.kill()
                    child.communicate()
            assert child.returncode == status, errors
            assert not any(bus.emulator.torque(i) for i in IDS), number  # torque off after the signal


def test_start_fails_clearly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from kinrig.cli import main
    from kinrig.servo import ServoError

    course_config("armadillo")
    config = write_config(tmp_path / "p.toml", _servos(), character="course:armadillo")
    with EmulatedBus(IDS[:-1]) as bus:  # servo 12 is not on the bus
        with pytest.raises(ServoError, match=r"servo 12 \(joint_13_x\) does not answer"):
            Mirror(config, bus.port).start()
        assert not any(bus.emulator.torque(i) for i in IDS[:-1])  # nothing was turned on
    assert main(["puppet", str(tmp_path / "p.toml"), "--port", str(tmp_path / "no-such-port")]) == 2
    assert "kinrig: error: cannot open serial port" in capsys.readouterr().err


def test_a_stale_goal_never_moves_a_servo_when_torque_comes_on(tmp_path: Path) -> None:
    """A servo keeps a Goal Position written with torque off (the e-Manual) and turns to it when torque comes
    on: the mirror writes the present positions (inside the limits) first, so neither a stale goal beyond the
    configured limits nor a puppet posed by hand moves anything, and later moves keep to max_speed."""
    servos = [
        {"id": i, "dof": f"joint_{i}_x", "min_angle": -45.0, "max_angle": 45.0, "max_speed": 90.0} for i in (1, 2, 3)
    ]
    config = write_config(tmp_path / "p.toml", servos)
    low, high = config.servos[0].tick_limits
    with EmulatedBus([1, 2, 3]) as bus:
        emulator = bus.emulator
        port = sdk.PortHandler(bus.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        handler = sdk.PacketHandler(2.0)
        assert handler.write4ByteTxRx(port, 1, 116, 3900) == (sdk.COMM_SUCCESS, 0)  # an earlier program's goal
        port.closePort()
        emulator.set_position(2, 2300)  # posed by hand, torque off: its goal (2048) is stale now
        mirror = Mirror(config, bus.port)
        earlier = len(emulator.goal_log)
        try:
            mirror.connect()
            for servo_id, start in ((1, 2048), (2, 2300), (3, 2048)):
                assert emulator.torque(servo_id) and emulator.value(servo_id, m.MOVING) == 0
                assert emulator.value(servo_id, m.GOAL_POSITION) == emulator.present(servo_id) == start
            torque_on = min(t for t, _, on in emulator.torque_log if on)
            sent = list(emulator.goal_log)[earlier:]
            assert sent and all(t < torque_on and low <= tick <= high for t, _, tick, _ in sent)
            mirror.submit_angles([0.5, -0.5, 0.0])  # then a move: at most max_speed · dt a cycle
            for _ in range(30):
                mirror.step()
        finally:
            mirror.shutdown()
        step = config.servos[0].step_ticks(mirror.dt)
        for servo_id in (1, 2, 3):
            ticks = [tick for _, i, tick, _ in list(emulator.goal_log)[earlier:] if i == servo_id]
            assert all(low <= t <= high for t in ticks)
            assert max(abs(b - a) for a, b in zip(ticks, ticks[1:], strict=False)) <= step
