"""The second safety layer against the emulator through the real SDK: Bus Watchdog (SIGKILL, reset), stall
and heat guards, with injected and emulated faults."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import ROOT
from servo_testing import config_text
from waiting import until

from kinrig.cli import main
from kinrig.servo import EmulatedBus, Faults, Mirror, PuppetConfig, load_puppet_config
from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.config import SafetyConfig, ServoConfig
from kinrig.servo.driver import WatchdogTripped
from kinrig.servo.guard import Guard

CRITTER = ROOT / "hardware" / "critter.toml"
WAVE = ROOT / "hardware" / "critter_wave.csv"
TRIPPED = m.BUS_WATCHDOG_TRIPPED  # the byte a tripped Bus Watchdog reads
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def write_config(path: Path, servos: list[dict], bus: dict | None = None, safety: dict | None = None) -> PuppetConfig:
    """A puppet config with a [safety] table."""
    text = config_text(servos, bus=bus) + "\n[safety]\n" + "".join(f"{k} = {v!r}\n" for k, v in (safety or {}).items())
    path.write_text(text)
    return load_puppet_config(path)


def _watchdog(bus: EmulatedBus, servo_id: int) -> int:
    """Bus Watchdog's byte: 0 off, 1…127 armed (20 ms units), 0xFF tripped."""
    return bus.emulator.value(servo_id, m.BUS_WATCHDOG) & 0xFF


def _keep_posing(mirror: Mirror, angles: list[float], condition: Callable[[], object]) -> Callable[[], object]:
    """``condition``, submitting ``angles`` first each time it is asked (so the mirror never holds)."""

    def check() -> object:
        mirror.submit_angles(angles)
        return condition()

    return check


def _puppet(*args: str) -> list[str]:
    return [sys.executable, "-m", "kinrig", "puppet", *args]


def _run_puppet(*args: str) -> subprocess.CompletedProcess[str]:
    """``kinrig puppet ARGS`` run to its end, as a user runs it."""
    return subprocess.run(_puppet(*args), capture_output=True, text=True, timeout=120, env=ENV)


def _writes(bus: EmulatedBus) -> int:
    """Instructions that change a servo: writes of any kind, and reboots."""
    counts = bus.emulator.instructions
    return sum(counts[i] for i in (p.WRITE, p.SYNC_WRITE, p.BULK_WRITE, p.REG_WRITE, p.ACTION, p.REBOOT))


# -- the guards' rules, on their own --------------------------------------------------------------------------
def _servo(model: str = "XM430-W350") -> ServoConfig:
    return ServoConfig(1, m.model_by_name(model), "joint_1_x", 2048)


def test_stall_guard_freezes_then_turns_torque_off() -> None:
    guard = Guard([_servo()], SafetyConfig(stall_share=0.8, stall_s=0.3, stall_off_s=1.0))
    over = round(0.9 * 2300 / 2.69)  # 90 % of the XM430-W350's 2.3 A stall current, in 2.69 mA units
    assert guard.current(0.0, {1: over}) == [] and guard.current(0.29, {1: -over}) == []  # either direction
    (freeze,) = guard.current(0.31, {1: over})
    assert freeze.kind == "freeze" and "stalled (joint_1_x): 90% of its stall current" in freeze.message
    assert guard.frozen(1) and guard.current(1.0, {1: over}) == []
    (off,) = guard.current(1.32, {1: over})  # still pushing 1 s after the freeze
    assert off.kind == "stall_off" and "torque off" in off.message
    assert guard.current(5.0, {1: over}) == []  # off is off
    # a load that drops below the share starts the count again; release() lets a frozen servo follow
    guard = Guard([_servo()], SafetyConfig(stall_s=0.3))
    guard.current(0.0, {1: over})
    guard.current(0.2, {1: 0})
    assert guard.current(0.4, {1: over}) == [] and guard.current(0.71, {1: over})[0].kind == "freeze"
    assert guard.release(1).kind == "resume" and not guard.frozen(1)
    # models that report Present Load give 0.1 % of the stall torque: 850 = 85 %
    load = Guard([_servo("XL430-W250")], SafetyConfig(stall_s=0.1))
    assert load.current(0.0, {1: 790}) == [] and load.current(0.2, {1: 790}) == []
    assert load.current(0.3, {1: 850}) == [] and load.current(0.41, {1: 850})[0].kind == "freeze"


def test_heat_guard_derates_restores_and_turns_torque_off() -> None:
    guard = Guard([_servo()], SafetyConfig(heat_margin_c=10, heat_off_margin_c=3, heat_derate=0.5))
    guard.temperature_limit = {1: 80}
    assert guard.temperature({1: 69}) == []
    (derate,) = guard.temperature({1: 70})
    assert derate.kind == "derate" and "70 °C, within 10 °C of its 80 °C limit: speed derated to 50%" in derate.message
    assert guard.derated(1) and guard.temperature({1: 69}) == []  # 2 °C of hysteresis
    assert guard.temperature({1: 67})[0].kind == "restore" and not guard.derated(1)
    (off,) = guard.temperature({1: 77})
    assert off.kind == "heat_off" and "torque off" in off.message and guard.temperature({1: 90}) == []


# -- the Bus Watchdog ------------------------------------------------------------------------------------------
def test_watchdog_is_armed_before_the_first_goal_and_off_after_a_clean_end(tmp_path: Path) -> None:
    servos = [{"id": i, "dof": f"joint_{i}_x", "min_angle": -45.0, "max_angle": 45.0} for i in (1, 2, 3)]
    config = write_config(tmp_path / "p.toml", servos, safety={"bus_watchdog_ms": 90})
    with EmulatedBus([1, 2, 3]) as bus:
        mirror = Mirror(config, bus.port)
        try:
            mirror.connect()  # connect alone: no cycle has run yet
            assert [_watchdog(bus, i) for i in (1, 2, 3)] == [5, 5, 5]  # 90 ms → 5 × 20 ms
            assert all(bus.emulator.torque(i) for i in (1, 2, 3))
            # the one goal each before torque on: where it stands (a servo keeps a goal written with torque off)
            assert [(i, tick) for _, i, tick, _ in bus.emulator.goal_log] == [(1, 2048), (2, 2048), (3, 2048)]
            mirror.submit_angles([0.2, 0.2, 0.2])
            for _ in range(5):
                mirror.step()
            assert bus.emulator.goal_log
        finally:
            mirror.shutdown()
        assert [_watchdog(bus, i) for i in (1, 2, 3)] == [0, 0, 0]
        assert not any(bus.emulator.torque(i) for i in (1, 2, 3))


def test_sigkill_mid_motion_stops_every_servo_and_the_next_run_refuses_until_reset(tmp_path: Path) -> None:
    config = load_puppet_config(CRITTER)
    watchdog_s = config.safety.bus_watchdog_ms / 1000.0
    with EmulatedBus.for_config(config) as bus:
        emulator = bus.emulator
        child = subprocess.Popen(
            _puppet(str(CRITTER), "--port", bus.port, "--play", str(WAVE), "--loop", "100"),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=ENV,
        )
        try:
            until(
                lambda: len(emulator.goal_log) > 12 * 50 and any(emulator.value(i, m.MOVING) for i in config.ids),
                "the puppet to be moving",
                timeout=60,
            )
            assert all(_watchdog(bus, i) == 5 for i in config.ids)  # armed: 100 ms
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=20)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()

        def stopped() -> bool:
            return all(emulator.value(i, m.MOVING) == 0 and _watchdog(bus, i) == TRIPPED for i in config.ids)

        # each servo stops by itself watchdog_s after the last instruction it heard; the margin is for this
        # test's own thread on a loaded machine (without the watchdog none would ever read -1)
        until(stopped, "every servo stopped by its Bus Watchdog", timeout=watchdog_s + 2.0)
        assert all(emulator.torque(i) for i in config.ids)  # holding where it stopped
        held = {i: emulator.present(i) for i in config.ids}

        # the next run reports it before moving anything
        writes, goals = _writes(bus), len(emulator.goal_log)
        again = _run_puppet(str(CRITTER), "--port", bus.port, "--play", str(WAVE))
        assert again.returncode == 2, again.stderr
        error = again.stderr.strip()
        assert len(error.splitlines()) == 1 and "12 servo(s) stopped by their Bus Watchdog (-1)" in error
        assert "servo 1 (joint_3_x)" in error and f"kinrig puppet reset {CRITTER} --port {bus.port}" in error
        assert _writes(bus) == writes and len(emulator.goal_log) == goals  # nothing was written
        assert {i: emulator.present(i) for i in config.ids} == held

        # reset clears them; then the puppet plays again, and a clean end leaves no watchdog armed
        reset = _run_puppet("reset", str(CRITTER), "--port", bus.port)
        assert reset.returncode == 0, reset.stderr
        assert "cleared 12 servo(s)" in reset.stdout and "servo 12 (joint_32_y): Bus Watchdog cleared" in reset.stdout
        assert all(_watchdog(bus, i) == 0 for i in config.ids)
        played = _run_puppet(str(CRITTER), "--port", bus.port, "--play", str(WAVE))
        assert played.returncode == 0, played.stderr
        assert len(emulator.goal_log) > goals and all(_watchdog(bus, i) == 0 for i in config.ids)


def test_a_trip_while_running_is_reported_and_rearmed(tmp_path: Path) -> None:
    """The host stalls past the watchdog time (here: the test stops driving the cycles)."""
    servos = [{"id": i, "dof": f"joint_{i}_x", "min_angle": -45.0, "max_angle": 45.0} for i in (1, 2)]
    config = write_config(tmp_path / "p.toml", servos, bus={"error_poll_every": 1}, safety={"bus_watchdog_ms": 40})
    with EmulatedBus([1, 2]) as bus:
        mirror = Mirror(config, bus.port)
        try:
            mirror.connect()
            mirror.submit_angles([0.3, 0.3])
            mirror.step()
            until(lambda: _watchdog(bus, 1) == TRIPPED, "the watchdog to trip")
            mirror.submit_angles([0.3, 0.3])
            mirror.step()
            assert mirror.stats()["faults_by_id"]["watchdog"] == {1: 1, 2: 1}
            assert [_watchdog(bus, i) for i in (1, 2)] == [2, 2]  # re-armed
            for _ in range(5):
                mirror.submit_angles([0.3, 0.3])
                mirror.step()
            assert bus.emulator.goal_log[-1][3] == "applied"  # goals land again
        finally:
            mirror.shutdown()


# -- stall and heat on the bus ---------------------------------------------------------------------------------
def _arm(tmp_path: Path, bus: dict[str, object] | None = None, **safety: object) -> PuppetConfig:
    servos = [
        {
            "id": i,
            "dof": f"joint_{i}_x",
            "model": "XM430-W350",
            "min_angle": -90.0,
            "max_angle": 90.0,
            "max_speed": 90.0,
        }
        for i in (1, 2, 3)
    ]
    return write_config(
        tmp_path / "p.toml", servos, bus={"error_poll_every": 2, **(bus or {})}, safety={"poll_every": 1, **safety}
    )


def test_a_blocked_servo_is_frozen_then_follows_when_the_pose_turns_back(tmp_path: Path) -> None:
    config = _arm(tmp_path, stall_s=0.2)
    with EmulatedBus.for_config(config) as bus, Mirror(config, bus.port) as mirror:
        emulator = bus.emulator
        mirror.submit_angles([0.0, 0.0, 0.0])
        until(lambda: mirror.cycles > 5, "the mirror to run")
        emulator.block(2)  # an obstacle: servo 2 cannot turn and draws its stall current
        ahead = [0.6, 0.6, 0.6]
        until(_keep_posing(mirror, ahead, lambda: 2 in mirror.stats()["frozen"]), "servo 2 frozen", timeout=30)
        (event,) = [e for e in mirror.stats()["events"] if e.startswith("stall:")]
        assert event.startswith("stall: servo 2: stalled (joint_2_x): ") and "goal frozen where it is" in event

        def goal_at_present() -> bool:  # the next cycle's sync write carries the frozen goal
            return abs(emulator.value(2, m.GOAL_POSITION) - emulator.present(2)) <= 1

        until(_keep_posing(mirror, ahead, goal_at_present), "servo 2's goal to be where it stands")
        frozen = emulator.value(2, m.GOAL_POSITION)
        until(_keep_posing(mirror, ahead, lambda: emulator.present(1) > 2048 + 300), "servo 1 to keep moving")
        assert emulator.value(2, m.GOAL_POSITION) == frozen and goal_at_present()
        assert emulator.torque(2) and not emulator.value(2, m.HARDWARE_ERROR_STATUS)  # no overload: it let go
        emulator.block(2, False)
        back = [-0.5, -0.5, -0.5]  # the pose turns back: servo 2 follows again
        until(_keep_posing(mirror, back, lambda: emulator.present(2) < frozen - 100), "servo 2 to follow")
        assert 2 not in mirror.stats()["frozen"]


def test_an_emulated_overheat_is_derated_then_turned_off(tmp_path: Path) -> None:
    """A servo pushing against an obstacle heats up (the emulator's thermal model, 1 s time constant); the stall
    guard is off (share 1.0) so only the heat guard acts."""
    config = _arm(tmp_path, stall_share=1.0)
    with EmulatedBus.for_config(config, Faults(thermal_s=1.0, overload_s=60.0)) as bus:
        emulator = bus.emulator
        with Mirror(config, bus.port) as mirror:
            mirror.submit_angles([0.0, 0.0, 0.0])
            until(lambda: mirror.cycles > 5, "the mirror to run")
            limit = emulator.value(3, m.TEMPERATURE_LIMIT)
            full = emulator.value(3, m.PROFILE_VELOCITY)
            emulator.block(3)
            pose = [0.4, 0.0, 0.4]

            def derated() -> bool:  # derated in the mirror's books first, then its Profile Velocity on the bus
                return 3 in mirror.stats()["derated"] and emulator.value(3, m.PROFILE_VELOCITY) == full // 2

            until(_keep_posing(mirror, pose, derated), "servo 3 derated", timeout=30)

            def turned_off() -> bool:  # off in the mirror's books first, then on the bus: wait for both
                return 3 in mirror.stats()["inactive"] and not emulator.torque(3)

            until(_keep_posing(mirror, pose, turned_off), "servo 3 off", timeout=30)
            assert emulator.torque(1) and emulator.torque(2)
            assert emulator.value(3, m.PRESENT_TEMPERATURE) < limit  # before the servo's own shutdown
            events = [e for e in mirror.stats()["events"] if e.startswith("heat:")]
            assert any("speed derated to 50%" in e for e in events)
            assert any(f"within 3 °C of its {limit} °C limit: torque off" in e for e in events)


def test_safety_writes_lost_on_the_line_are_made_again_until_they_land(tmp_path: Path) -> None:
    """Instructions lost on the way to the servos (``lose``: line noise; half of them, and no retries here). A
    derate or restore whose write is lost stays owed and is made again every cycle: after each change of the heat
    guard's books, one clean cycle later the bus agrees with them. A heat torque-off, owed the same way, lands
    too."""
    config = _arm(tmp_path, bus={"retries": 0})
    with EmulatedBus.for_config(config, Faults(seed=3)) as bus:
        emulator = bus.emulator
        mirror = Mirror(config, bus.port)
        try:
            mirror.connect()
            limit = emulator.value(1, m.TEMPERATURE_LIMIT)
            full = emulator.value(1, m.PROFILE_VELOCITY)
            owed = 0
            for turn in range(24):
                hot = turn % 2 == 0
                emulator.set_temperature(1, limit - 5.0 if hot else limit - 20.0)
                emulator.faults.lose = 0.5
                for _ in range(500):
                    mirror.submit_angles([0.0, 0.0, 0.0])
                    mirror.step()
                    if (1 in mirror.stats()["derated"]) == hot:
                        break
                assert (1 in mirror.stats()["derated"]) == hot, f"turn {turn}: the guard never saw the temperature"
                owed += sum("not yet written" in event.detail for event in mirror.driver.events)
                mirror.driver.events.clear()
                emulator.faults.lose = 0.0
                mirror.submit_angles([0.0, 0.0, 0.0])
                mirror.step()
                assert emulator.value(1, m.PROFILE_VELOCITY) == (full // 2 if hot else full), f"turn {turn}"
            assert owed and emulator.injected["lose"]  # (writes were lost on every retry, and made again)
            emulator.set_temperature(2, limit - 1.0)
            emulator.faults.lose = 0.5
            for _ in range(500):
                mirror.submit_angles([0.0, 0.0, 0.0])
                mirror.step()
                if 2 in mirror.stats()["inactive"]:
                    break
            emulator.faults.lose = 0.0
            mirror.submit_angles([0.0, 0.0, 0.0])
            mirror.step()
            assert 2 in mirror.stats()["inactive"] and not emulator.torque(2)
            assert emulator.torque(1) and emulator.torque(3)
        finally:
            mirror.shutdown()


def test_a_derated_servo_stays_derated_on_the_bus_after_a_reconnect(tmp_path: Path) -> None:
    """Connecting writes each servo's configured Profile Velocity; after an unplug and replug the derate the heat
    guard still holds is written again."""
    config = _arm(tmp_path)
    with EmulatedBus.for_config(config) as bus:
        emulator = bus.emulator
        mirror = Mirror(config, bus.port)
        try:
            mirror.connect()
            full = emulator.value(1, m.PROFILE_VELOCITY)
            emulator.set_temperature(1, emulator.value(1, m.TEMPERATURE_LIMIT) - 5.0)

            def step_until(done: Callable[[], bool], what: str) -> None:
                deadline = time.monotonic() + 20.0
                while not done():
                    assert time.monotonic() < deadline, what
                    mirror.submit_angles([0.0, 0.0, 0.0])
                    mirror.step()
                    time.sleep(0.01)

            step_until(lambda: emulator.value(1, m.PROFILE_VELOCITY) == full // 2, "servo 1 derated")
            emulator.unplug()
            step_until(lambda: not mirror.driver.connected, "the port lost")
            time.sleep(0.1)
            emulator.replug()
            step_until(lambda: mirror.driver.connected, "the reconnect")
            mirror.step()
            assert 1 in mirror.stats()["derated"] and emulator.value(1, m.PROFILE_VELOCITY) == full // 2
            assert emulator.value(2, m.PROFILE_VELOCITY) == full
        finally:
            mirror.shutdown()


def test_an_injected_temperature_derates_the_step_limit(tmp_path: Path) -> None:
    config = _arm(tmp_path)
    with EmulatedBus.for_config(config) as bus, Mirror(config, bus.port) as mirror:
        emulator = bus.emulator
        full = int(mirror.step_ticks[0])
        limit = emulator.value(1, m.TEMPERATURE_LIMIT)
        emulator.set_temperature(1, limit - 5)
        until(lambda: 1 in mirror.stats()["derated"], "servo 1 to be derated")
        start = len(emulator.goal_log)
        pose = [1.2, 1.2, 1.2]
        until(_keep_posing(mirror, pose, lambda: len(emulator.goal_log) > start + 3 * 40), "40 cycles of goals")
        last: dict[int, int] = {}
        for _, servo_id, tick, _ in list(emulator.goal_log)[start:]:
            if servo_id in last:
                assert abs(tick - last[servo_id]) <= (full // 2 if servo_id == 1 else full)
            last[servo_id] = tick
        emulator.set_temperature(1, 30)
        until(lambda: 1 not in mirror.stats()["derated"], "servo 1 to get its speed back")
        assert int(mirror.step_ticks[0]) == full


def test_a_tripped_servo_refuses_the_start_unless_reset_is_asked_for(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    servos = [{"id": i, "dof": f"joint_{i}_x", "min_angle": -45.0, "max_angle": 45.0} for i in (1, 2)]
    config = write_config(tmp_path / "p.toml", servos)
    with EmulatedBus([1, 2]) as bus:
        with bus.emulator.lock:
            bus.emulator.servos[2].trip_watchdog()  # injected: what a killed run leaves behind
        with pytest.raises(
            WatchdogTripped, match=r"1 servo\(s\) stopped by their Bus Watchdog \(-1\): servo 2"
        ) as info:
            Mirror(config, bus.port).start()
        assert info.value.ids == [2] and not bus.emulator.goal_log and not bus.emulator.torque(1)
        with Mirror(config, bus.port, reset_watchdog=True) as mirror:
            assert mirror.stats()["faults_by_id"]["watchdog"] == {2: 1}
            assert [_watchdog(bus, i) for i in (1, 2)] == [5, 5]  # cleared and armed
        assert [_watchdog(bus, i) for i in (1, 2)] == [0, 0]
        assert main(["puppet", "reset", str(config.path), "--port", bus.port]) == 0
    assert "nothing to clear" in capsys.readouterr().out


def _shoulder_clip(path: Path) -> Path:
    """critter 8 s: the left shoulder (servo 3, joint_12_y, rest 30°) raises 40° in 2 s and stays up; the neck
    (servo 1) and the right shoulder (servo 6) wave all along."""
    lines = ["t,joint_12_y,joint_3_x,joint_17_y"]
    for k in range(17):
        t = 0.5 * k
        lines.append(f"{t:.1f},{30 + 40 * min(t / 2, 1):.1f},{23 if k % 2 else 3},{10 if k % 2 else -30}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_an_obstacle_is_frozen_against_then_turned_off_when_it_presses_and_the_rest_plays_on(tmp_path: Path) -> None:
    """``kinrig puppet critter --play`` against the emulator with an obstacle 15° into servo 3's raise: pushed on
    into it, its current rises by the emulated physics until the stall guard freezes its goal (the current
    falls back); when the obstacle then presses (a hand leaning on the arm) the stall persists and its torque
    goes off, with the guard's message, while the other servos play the clip to its end."""
    config = load_puppet_config(CRITTER)
    wall = 2048 + round(15 * 4096 / 360)
    clip = _shoulder_clip(tmp_path / "raise.csv")
    with EmulatedBus.for_config(config, f"obstacle=3@0:{wall}") as bus:
        emulator = bus.emulator
        child = subprocess.Popen(
            _puppet(str(CRITTER), "--port", bus.port, "--play", str(clip)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
        )
        errors: list[str] = []
        reader = threading.Thread(target=lambda: errors.extend(child.stderr or []), daemon=True)
        reader.start()
        model = config.servo(3).model
        shares: list[float] = []
        try:

            def frozen() -> bool:
                shares.append(model.load_share(emulator.value(3, m.PRESENT_CURRENT)))
                return any("stall: servo 3: stalled (joint_12_y)" in line for line in errors)

            until(frozen, "servo 3's goal frozen against the obstacle", timeout=60)
            assert emulator.present(3) == wall  # the obstacle stopped it there
            assert any(0.2 < share < 0.8 for share in shares) and max(shares) > 0.8  # it rose towards stall
            until(lambda: model.load_share(emulator.value(3, m.PRESENT_CURRENT)) < 0.1, "it let go")
            assert emulator.torque(3) and emulator.value(3, m.GOAL_POSITION) == wall
            emulator.obstacle(3, wall, press=0.9)  # now the obstacle presses: holding there takes 90 %
            until(lambda: not emulator.torque(3), "servo 3's torque off", timeout=30)
            off = time.monotonic()
            out, _ = child.communicate(timeout=60)
        finally:
            if child.poll() is None:
                child.kill()
                child.communicate()
        reader.join(timeout=5)
        assert child.returncode == 0, "".join(errors)
        assert "played" in out
        (message,) = [line for line in errors if "still stalled" in line]
        assert "servo 3: still stalled (joint_12_y): 90% of its stall current 1 s after its goal was frozen" in message
        assert message.rstrip().endswith("torque off")
        for servo_id in (1, 6):  # the others played on after servo 3's torque went off
            later = {tick for t, i, tick, _ in emulator.goal_log if i == servo_id and t > off}
            assert len(later) > 10
        assert all(tick <= wall for t, i, tick, _ in emulator.goal_log if i == 3 and t > off - 1.0)
