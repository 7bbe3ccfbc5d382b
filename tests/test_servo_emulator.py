"""The Protocol 2.0 emulator, exercised through the real dynamixel_sdk over a real pty."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import dynamixel_sdk as sdk
import pytest
from servo_testing import config_text, write_config
from waiting import until

from kinrig.cli import main
from kinrig.core.errors import KinrigError
from kinrig.servo import EmulatedBus, Faults, parse_faults
from kinrig.servo import models as m
from kinrig.servo.driver import Driver, ServoError
from kinrig.servo.emulator import Emulator, format_faults, parse_ids


def _config(tmp_path: Path, ids: list[int], latency_ms: float = 1.0, **bus: object):
    # latency_ms sets the reply timeout (2·latency + 2 ms + wire time): larger where a test counts
    # timeouts exactly, so that a busy machine delaying the emulator thread cannot add one
    servos = [{"id": i, "dof": f"joint_{i}_x"} for i in ids]
    return write_config(tmp_path / "p.toml", servos, bus={"latency_ms": latency_ms, **bus})


def test_ping_read_write_through_the_stock_sdk() -> None:
    with EmulatedBus([3, 7], model="XM430-W350") as bus:
        port = sdk.PortHandler(bus.port)
        assert port.openPort()
        handler = sdk.PacketHandler(2.0)
        number, result, error = handler.ping(port, 7)
        assert (number, result, error) == (1020, sdk.COMM_SUCCESS, 0)
        _, result, _ = handler.ping(port, 5)  # no such servo
        assert result == sdk.COMM_RX_TIMEOUT
        value, result, _ = handler.read4ByteTxRx(port, 3, m.MAX_POSITION_LIMIT.address)
        assert (value, result) == (4095, sdk.COMM_SUCCESS)
        port.closePort()


def test_eeprom_refused_with_torque_on_and_goals_kept_with_torque_off(tmp_path: Path) -> None:
    """The e-Manual: RAM items are written whatever Torque Enable is; a goal written with torque off is kept
    and the servo turns to it (with its profile) when torque comes on."""
    config = _config(tmp_path, [1])
    with EmulatedBus([1]) as bus:
        with Driver(config, bus.port) as driver:
            driver.write(1, m.MAX_POSITION_LIMIT, 3000)  # torque off: EEPROM writable
            assert driver.read(1, m.MAX_POSITION_LIMIT) == 3000
            driver.write(1, m.PROFILE_VELOCITY, 50)
            driver.write(1, m.GOAL_POSITION, 2500)  # torque off: kept, the shaft stays
            assert driver.read(1, m.GOAL_POSITION) == 2500 and driver.read(1, m.MOVING) == 0
            assert driver.read(1, m.PRESENT_POSITION) == 2048
            driver.write(1, m.TORQUE_ENABLE, 1)
            assert driver.read(1, m.GOAL_POSITION) == 2500
            until(lambda: driver.read(1, m.PRESENT_VELOCITY) == 50, "the move at Profile Velocity")
            until(lambda: bus.emulator.value(1, m.MOVING) == 0, "the servo to arrive")
            assert driver.read(1, m.PRESENT_POSITION) == 2500
            with pytest.raises(ServoError, match="refused"):
                driver.write(1, m.MAX_POSITION_LIMIT, 4000)
            assert driver.read(1, m.MAX_POSITION_LIMIT) == 3000
            with pytest.raises(ServoError, match="exceeds the limit"):
                driver.write(1, m.GOAL_POSITION, 3500)  # beyond Max Position Limit
            log = bus.emulator.goal_log
            assert [(tick, outcome) for _, _, tick, outcome in log] == [(2500, "applied"), (3500, "rejected")]


def test_torque_on_in_position_mode_brings_present_within_one_turn(tmp_path: Path) -> None:
    """The e-Manual: Present Position is reset within 1 rev when torque comes on in Position Control Mode,
    Homing Offset applied after (a user's XC430 with offset −512 at 3,700 read −396 after torque off/on)."""
    config = _config(tmp_path, [1])
    with EmulatedBus([1]) as bus:
        with Driver(config, bus.port) as driver:
            driver.write(1, m.HOMING_OFFSET, -512)
            bus.emulator.set_position(1, 3700)  # by hand, torque off: shaft at 4212, past one turn
            driver.write(1, m.GOAL_POSITION, 3700)
            assert driver.read(1, m.PRESENT_POSITION) == 3700
            driver.write(1, m.PROFILE_VELOCITY, 40)  # 625 ticks/s: 6.5 s for the turn
            driver.write(1, m.TORQUE_ENABLE, 1)
            assert driver.read(1, m.PRESENT_POSITION) < 700  # from −396 (1.7 s of the turn at most)
            assert driver.read(1, m.GOAL_POSITION) == 3700  # kept: the servo now turns all the way round to it
            until(lambda: bus.emulator.value(1, m.MOVING) == 0, "the turn")
            assert driver.read(1, m.PRESENT_POSITION) == 3700


def test_present_moves_towards_goal_at_profile_velocity(tmp_path: Path) -> None:
    config = _config(tmp_path, [1])
    with EmulatedBus([1]) as bus:
        with Driver(config, bus.port) as driver:
            driver.write(1, m.PROFILE_VELOCITY, 100)  # 100 · 0.229 rpm = 1563 ticks/s
            driver.write(1, m.TORQUE_ENABLE, 1)
            start = time.monotonic()
            driver.write(1, m.GOAL_POSITION, 3000)
            time.sleep(0.2)
            moved = driver.read(1, m.PRESENT_POSITION) - 2048
            elapsed = time.monotonic() - start
            speed = 100 * 0.229 * 4096 / 60
            assert 0 < moved <= speed * elapsed + 1
            assert moved >= speed * 0.2 - 2
            assert driver.read(1, m.MOVING) == 1
            until(lambda: bus.emulator.value(1, m.MOVING) == 0, "the servo to arrive")
            assert driver.read(1, m.PRESENT_POSITION) == 3000 and driver.read(1, m.MOVING) == 0


def test_sdk_stuffing_bug_and_our_fix(tmp_path: Path) -> None:
    """-131073 is FF FF FD FF on the wire: the stock SDK sends it unstuffed, our handler stuffs it."""
    config = _config(tmp_path, [1])
    with EmulatedBus([1]) as bus:
        emulator = bus.emulator
        port = sdk.PortHandler(bus.port)
        port.openPort()
        stock = sdk.PacketHandler(2.0)
        data = [0xFF, 0xFF, 0xFD, 0xFF]
        result, _ = stock.writeTxRx(port, 1, m.HOMING_OFFSET.address, 4, data)
        assert result == sdk.COMM_RX_TIMEOUT and emulator.protocol_errors == 1
        assert emulator.value(1, m.HOMING_OFFSET) == 0
        port.closePort()
        with Driver(config, bus.port) as driver:
            driver.write(1, m.HOMING_OFFSET, -131073)
            assert emulator.protocol_errors == 1 and driver.read(1, m.HOMING_OFFSET) == -131073


def test_sync_read_keeps_per_id_results_and_alert_bits(tmp_path: Path) -> None:
    config = _config(tmp_path, list(range(1, 7)), latency_ms=8.0)
    with EmulatedBus(range(1, 7), Faults(drop=0.3, seed=5)) as bus:
        with Driver(config, bus.port) as driver:
            bus.emulator.raise_alert(4, m.HW_OVERHEATING)
            answered = 0
            for _ in range(20):
                values = driver.sync_read(m.PRESENT_POSITION, config.ids)
                answered += len(values)
                assert all(v == 2048 for v in values.values())  # those that answered are right
            dropped = bus.emulator.injected["drop"]
            timeouts = driver.faults_by_id["timeout"]
            # every request is accounted for: answered or reported; every drop is reported against its id
            # (a reply the loaded machine delayed past the timeout is reported too, so ≥ rather than ==)
            assert answered + sum(timeouts.values()) == 20 * 6
            assert all(timeouts[i] >= dropped[i] for i in config.ids) and sum(dropped.values()) > 10
            assert driver.alerts.get(4, 0) & 0x80 and set(driver.alerts) == {4}
            errors = driver.sync_read_all(m.HARDWARE_ERROR_STATUS)
            assert errors == {i: (m.HW_OVERHEATING if i == 4 else 0) for i in config.ids}


def test_late_replies_do_not_answer_the_next_request(tmp_path: Path) -> None:
    config = _config(tmp_path, [1, 2, 3], retries=8)
    with EmulatedBus([1, 2, 3], Faults(late=0.1, late_ms=8.0, seed=2)) as bus:
        with Driver(config, bus.port, settle_s=0.012) as driver:
            for k in range(40):
                driver.write(1 + k % 3, m.PROFILE_VELOCITY, k)  # each servo gets its own value
                for servo_id in (1, 2, 3):
                    assert driver.read(servo_id, m.LED) == 0  # a 1-byte answer, never a stray 4-byte one
            assert bus.emulator.injected["late"] and driver.faults["timeout"] >= sum(
                bus.emulator.injected["late"].values()
            )
            # the late replies are seen arriving and dropped, each counted against its servo
            assert driver.faults["late"] >= 1 and set(driver.faults_by_id["late"]) <= {1, 2, 3}
            last = {1 + k % 3: k for k in range(40)}  # the value each servo was written last
            assert [driver.read(i, m.PROFILE_VELOCITY) for i in (1, 2, 3)] == [last[1], last[2], last[3]]


def test_scan_lists_ids_and_models(capsys: pytest.CaptureFixture[str]) -> None:
    with EmulatedBus([2, 5, 11], model="XC330-M288") as bus:
        assert main(["puppet", "scan", "--port", bus.port, "--latency-ms", "1"]) == 0
    out = capsys.readouterr().out
    assert "3 servo(s)" in out
    for servo_id in (2, 5, 11):
        assert f"id {servo_id:3d}  XC330-M288 (model number 1240)" in out


def test_servo_sim_runs_in_its_own_process(tmp_path: Path) -> None:
    config = _config(tmp_path, [1, 2], latency_ms=10.0)  # another process: allow for a busy scheduler
    with EmulatedBus([1, 2], process=True) as bus:
        with Driver(config, bus.port) as driver:
            driver.check()
            assert driver.scan() == {1: 1060, 2: 1060}


# A child serving the bus as `python -m kinrig.servo.emulator` does, that reports on SIGUSR1 what the cyclic
# garbage collector has to walk in a full collection (tracked objects) and what it may not (frozen ones).
_GC_REPORTING_SERVER = """
import gc, signal, sys
from kinrig.servo.emulator import Emulator
from kinrig.servo.emulator.process import serve
def report(signum, frame):
    print(len(gc.get_objects()), gc.get_freeze_count(), file=sys.stderr, flush=True)
signal.signal(signal.SIGUSR1, report)
serve(Emulator(range(1, 13), return_delay=False))
"""


def test_emulator_process_leaves_its_imports_out_of_full_collections(tmp_path: Path) -> None:
    # kinrig demo under MUJOCO_GL=egl lost one sync read of all 12 servos a run: a full collection in the
    # emulator process walked its ~52,000 import-time objects (mujoco, and PyOpenGL's EGL platform) for
    # 40-80 ms while the demo rendered, past the driver's 36 ms reply timeout. serve() freezes them.
    config = _config(tmp_path, list(range(1, 13)), latency_ms=10.0)
    env = dict(os.environ, MUJOCO_GL="egl")
    child = subprocess.Popen(
        [sys.executable, "-c", _GC_REPORTING_SERVER], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    assert child.stdout is not None and child.stderr is not None
    try:
        port = child.stdout.readline().strip()
        assert port, child.stderr.read()
        with Driver(config, port) as driver:
            driver.check()
            for _ in range(50):  # traffic: what serving allocates stays with the collector
                driver.write_goals({i: 2048 for i in config.ids})
                driver.sync_read_all(m.PRESENT_POSITION)
        child.send_signal(signal.SIGUSR1)
        tracked, frozen = (int(word) for word in child.stderr.readline().split())
    finally:
        child.terminate()
        child.wait(timeout=10)
        child.stdout.close()
        child.stderr.close()
    assert frozen > 10 * tracked, (tracked, frozen)


def test_emulated_bus_for_a_shipped_config_passes_its_checks() -> None:
    from kinrig.io.paths import puppet_config
    from kinrig.servo import load_puppet_config
    from kinrig.servo.emulator import parse_models

    config = load_puppet_config(puppet_config("critter"))
    assert len({s.model.name for s in config.servos}) > 1  # mixed models
    with EmulatedBus.for_config(config) as bus:
        with Driver(config, bus.port) as driver:
            driver.check()
            assert driver.read_positions() == {s.id: s.zero_offset for s in config.servos}  # at rest
    assert parse_models("1-2=XM430-W350,4=XC330-M288") == {1: "XM430-W350", 2: "XM430-W350", 4: "XC330-M288"}
    with pytest.raises(KinrigError, match="unknown servo model"):
        parse_models("XL999")


def test_check_names_missing_and_wrong_servos(tmp_path: Path) -> None:
    (tmp_path / "p.toml").write_text(
        config_text([{"id": 1, "dof": "joint_1_x"}, {"id": 9, "dof": "joint_2_x", "model": "XM430-W350"}])
    )
    from kinrig.servo import load_puppet_config

    config = load_puppet_config(tmp_path / "p.toml")
    with EmulatedBus([1, 2]) as bus:
        with Driver(config, bus.port) as driver:
            with pytest.raises(ServoError, match=r"servo 9 \(joint_2_x\) does not answer"):
                driver.check()
    with EmulatedBus([1, 9]) as bus:
        with Driver(config, bus.port) as driver:
            with pytest.raises(ServoError, match=r"servo 9 \(joint_2_x\) is a XL430-W250 .* says XM430-W350"):
                driver.check()
    with pytest.raises(ServoError, match="cannot open serial port /nonexistent"):
        Driver(config, "/nonexistent").open()


def test_fault_and_id_parsing() -> None:
    faults = parse_faults("drop=0.1,corrupt=0.05,late=0.01,late_ms=30,alert=3@2.5:0x04,unplug=5+1.5,seed=7")
    assert (faults.drop, faults.corrupt, faults.late, faults.late_ms, faults.seed) == (0.1, 0.05, 0.01, 30.0, 7)
    assert faults.alerts == [(2.5, 3, 0x04)] and (faults.unplug_at, faults.unplug_for) == (5.0, 1.5)
    assert parse_faults(format_faults(faults)) == faults
    heat = parse_faults("block=2@1.5+3,block=4@2,temp=5@0.5:75,thermal=2,overload_s=0.5")
    assert heat.blocks == [(1.5, 2, 3.0), (2.0, 4, None)] and heat.temps == [(0.5, 5, 75.0)]
    assert (heat.thermal_s, heat.overload_s) == (2.0, 0.5) and parse_faults(format_faults(heat)) == heat
    walls = parse_faults("obstacle=3@0:2219,obstacle=2@1.5:-300:0.9")
    assert walls.obstacles == [(0.0, 3, 2219.0, 0.0), (1.5, 2, -300.0, 0.9)]
    assert parse_faults(format_faults(walls)) == walls
    with pytest.raises(KinrigError, match="press"):
        parse_faults("obstacle=3@0:2219:1.5")
    with pytest.raises(KinrigError, match="cannot read"):
        parse_faults("temp=5@0.5")
    assert parse_ids("1-3,7,9-10") == [1, 2, 3, 7, 9, 10]
    with pytest.raises(KinrigError, match="unknown fault 'jitter'"):
        parse_faults("jitter=1")
    with pytest.raises(KinrigError, match="probability"):
        parse_faults("drop=1.5")
    with pytest.raises(KinrigError, match="--ids"):
        parse_ids("3-1")


def test_scheduled_alert_and_unplug() -> None:
    with EmulatedBus([1], Faults(alerts=[(0.05, 1, m.HW_OVERLOAD)], unplug_at=0.1, unplug_for=0.2)) as bus:
        link = Path(bus.port)
        until(lambda: not link.exists(), "the unplug")
        assert bus.emulator.servos[1].hardware_error == m.HW_OVERLOAD
        until(lambda: link.exists() and bus.emulator.plugged, "the replug")


@pytest.fixture
def sdk_port(monkeypatch: pytest.MonkeyPatch):
    """Open stock-SDK ports on emulated buses; every one is closed at the end, whatever happened. The SDK's
    reply timeout (2 · LATENCY_TIMER + 2 ms) is widened from 34 to 102 ms so that a loaded machine delaying the
    emulator thread is not a timeout."""
    monkeypatch.setattr(sdk.port_handler, "LATENCY_TIMER", 50)
    opened: list[sdk.PortHandler] = []

    def open_port(path: str, baudrate: int = 1_000_000) -> sdk.PortHandler:
        port = sdk.PortHandler(path)
        assert port.openPort() and port.setBaudRate(baudrate)
        opened.append(port)
        return port

    yield open_port
    for port in opened:
        if port.is_open:
            port.closePort()


def test_bus_watchdog_stops_a_servo_that_hears_nothing(sdk_port) -> None:
    """Bus Watchdog (98) = 5 (100 ms): with no packet for that long the servo stops where it is, keeps torque,
    reads −1 and refuses goals until 0 is written."""
    handler = sdk.PacketHandler(2.0)
    with EmulatedBus([1, 2]) as bus:
        port = sdk_port(bus.port)
        for servo_id in (1, 2):
            assert handler.write4ByteTxRx(port, servo_id, m.PROFILE_VELOCITY.address, 20)[:2] == (sdk.COMM_SUCCESS, 0)
            assert handler.write1ByteTxRx(port, servo_id, m.TORQUE_ENABLE.address, 1)[:2] == (sdk.COMM_SUCCESS, 0)
        assert handler.write1ByteTxRx(port, 1, m.BUS_WATCHDOG.address, 5) == (sdk.COMM_SUCCESS, 0)
        for servo_id in (1, 2):
            handler.write4ByteTxRx(port, servo_id, m.GOAL_POSITION.address, 4000)  # ~6 s away at 20 units
        emulator = bus.emulator
        until(lambda: emulator.value(1, m.BUS_WATCHDOG) == -1, "the watchdog to trip")
        stopped_at = emulator.value(1, m.PRESENT_POSITION)
        assert 2048 < stopped_at < 4000 and emulator.value(1, m.GOAL_POSITION) == stopped_at
        assert emulator.torque(1) and emulator.value(1, m.MOVING) == 0
        assert emulator.value(2, m.MOVING) == 1  # no watchdog armed: still on its way
        value, result, _ = handler.read1ByteTxRx(port, 1, m.BUS_WATCHDOG.address)
        assert (value, result) == (0xFF, sdk.COMM_SUCCESS)
        assert handler.write4ByteTxRx(port, 1, m.GOAL_POSITION.address, 3000) == (sdk.COMM_SUCCESS, 7)
        assert handler.write1ByteTxRx(port, 1, m.BUS_WATCHDOG.address, 5) == (sdk.COMM_SUCCESS, 7)  # clear first
        assert handler.write1ByteTxRx(port, 1, m.BUS_WATCHDOG.address, 0) == (sdk.COMM_SUCCESS, 0)
        assert handler.write4ByteTxRx(port, 1, m.GOAL_POSITION.address, 3000) == (sdk.COMM_SUCCESS, 0)
        assert emulator.value(1, m.MOVING) == 1


def test_bus_watchdog_is_fed_by_traffic_and_idle_with_torque_off(sdk_port) -> None:
    handler = sdk.PacketHandler(2.0)
    with EmulatedBus([1]) as bus:
        port = sdk_port(bus.port)
        handler.write1ByteTxRx(port, 1, m.BUS_WATCHDOG.address, 10)  # 200 ms, torque still off
        time.sleep(0.3)  # torque off: the watchdog does not watch
        assert bus.emulator.value(1, m.BUS_WATCHDOG) == 10
        handler.write1ByteTxRx(port, 1, m.TORQUE_ENABLE.address, 1)
        deadline = time.monotonic() + 0.6
        while time.monotonic() < deadline:  # a packet every 10 ms keeps it fed
            assert handler.ping(port, 1)[1] == sdk.COMM_SUCCESS
            time.sleep(0.01)
        assert bus.emulator.value(1, m.BUS_WATCHDOG) == 10
        until(lambda: bus.emulator.value(1, m.BUS_WATCHDOG) == -1, "the watchdog to trip")


def test_motion_reads_back_velocity_current_and_heat(sdk_port) -> None:
    """Present Velocity/Current/PWM follow the profile; a blocked shaft draws stall current, heats up and
    raises Overload by itself, and Shutdown turns its torque off."""
    handler = sdk.PacketHandler(2.0)
    with EmulatedBus([1, 2], "thermal=0.5,overload_s=0.3", model="XM430-W350") as bus:
        port = sdk_port(bus.port)
        emulator = bus.emulator
        for servo_id in (1, 2):
            handler.write4ByteTxRx(port, servo_id, m.PROFILE_VELOCITY.address, 50)
            handler.write1ByteTxRx(port, servo_id, m.TORQUE_ENABLE.address, 1)
        handler.write4ByteTxRx(port, 1, m.GOAL_POSITION.address, 4000)
        until(lambda: emulator.value(1, m.PRESENT_VELOCITY) == 50, "the profile velocity")
        assert emulator.value(1, m.PRESENT_CURRENT) > 0 and emulator.value(1, m.PRESENT_PWM) > 0
        velocity, result, _ = handler.read4ByteTxRx(port, 1, m.PRESENT_VELOCITY.address)
        assert (velocity, result) == (50, sdk.COMM_SUCCESS)
        emulator.block(2)
        handler.write4ByteTxRx(port, 2, m.GOAL_POSITION.address, 1000)
        stall = 2300 / 2.69  # XM430-W350: 2.3 A in 2.69 mA units
        until(lambda: abs(abs(emulator.value(2, m.PRESENT_CURRENT)) - stall) < 2, "stall current")
        assert emulator.value(2, m.PRESENT_POSITION) == 2048
        until(lambda: emulator.value(2, m.HARDWARE_ERROR_STATUS) & m.HW_OVERLOAD, "the overload error")
        assert not emulator.torque(2) and emulator.value(2, m.PRESENT_CURRENT) == 0
        hot = emulator.value(2, m.PRESENT_TEMPERATURE)
        assert hot > 35  # heated at stall (τ = 0.5 s)
        until(lambda: emulator.value(2, m.PRESENT_TEMPERATURE) < hot, "cooling with torque off")
        _, result, error = handler.read1ByteTxRx(port, 2, m.HARDWARE_ERROR_STATUS.address)
        assert result == sdk.COMM_SUCCESS and error & 0x80
        assert handler.write1ByteTxRx(port, 2, m.TORQUE_ENABLE.address, 1)[1] & 0x7F == 1  # Result Fail
        until(lambda: emulator.value(1, m.MOVING) == 0, "the end of the move")
        assert emulator.value(1, m.PRESENT_VELOCITY) == 0 and emulator.value(1, m.PRESENT_CURRENT) == 0


def test_injected_heat_raises_overheating() -> None:
    with EmulatedBus([1, 2], "temp=2@0.05:90,block=1@0.05") as bus:
        emulator = bus.emulator
        until(lambda: emulator.value(2, m.HARDWARE_ERROR_STATUS) == m.HW_OVERHEATING, "the overheating error")
        assert emulator.value(2, m.PRESENT_TEMPERATURE) >= 72  # XL430-W250 Temperature Limit
        until(lambda: emulator.servos[1].blocked, "the block")
        assert emulator.injected["block"][1] == 1


# every speed the stock SDK's PortHandler.setBaudRate accepts (LeRobot's scan_port tries them all)
_SDK_RATES = [9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000]
_SDK_RATES += [2000000, 2500000, 3000000, 3500000, 4000000]


def _answering(sdk_port, path: str, ids: tuple[int, ...]) -> dict[int, set[int]]:
    """Line speed → the ids that answer a ping at it, over every speed the SDK sets."""
    handler = sdk.PacketHandler(2.0)
    answers: dict[int, set[int]] = {}
    for rate in _SDK_RATES:
        port = sdk_port(path, rate)
        found = {i for i in ids if handler.ping(port, i)[1] == sdk.COMM_SUCCESS}
        port.closePort()
        if found:
            answers[rate] = found
    return answers


def test_a_servo_answers_only_at_its_baud_rate(sdk_port) -> None:
    """At a line speed that is not its Baud Rate a servo hears garbage and says nothing: the speeds outside
    the X-series table (19200, 230400, … 3.5 Mbps) too, not only the other X-series ones."""
    handler = sdk.PacketHandler(2.0)
    with EmulatedBus([1, 2]) as bus:
        assert _answering(sdk_port, bus.port, (1, 2)) == {1_000_000: {1, 2}}
        port = sdk_port(bus.port)
        assert handler.write1ByteTxRx(port, 2, m.BAUD_RATE.address, 1) == (sdk.COMM_SUCCESS, 0)  # 57,600
        port.closePort()
        assert _answering(sdk_port, bus.port, (1, 2)) == {57_600: {2}, 1_000_000: {1}}


def test_a_line_speed_set_by_number_is_read_back(sdk_port) -> None:
    """A speed with no termios constant (Linux: BOTHER, the rate in termios2): 4.5 Mbps (Baud Rate 7)
    answers a servo set to it, 250,000 no one."""
    handler = sdk.PacketHandler(2.0)
    with EmulatedBus([1], baudrate=4_500_000) as bus:
        port = sdk_port(bus.port)  # the SDK refuses 4.5 Mbps: its pyserial port is set directly
        assert handler.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
        port.ser.baudrate = 4_500_000
        assert bus.emulator.line_baud() == 4_500_000
        assert handler.ping(port, 1)[:2] == (1060, sdk.COMM_SUCCESS)
        port.ser.baudrate = 250_000
        assert bus.emulator.line_baud() == 250_000
        assert handler.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT


def test_scan_at_another_baud_rate_lists_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    with EmulatedBus([1, 2]) as bus:
        for baud in ("57600", "4000000"):
            assert main(["puppet", "scan", "--port", bus.port, "--baud", baud, "--latency-ms", "20"]) == 1
            assert capsys.readouterr().out == f"no servo answered on {bus.port} at {baud} baud\n"
        assert main(["puppet", "scan", "--port", bus.port, "--baud", "1000000", "--latency-ms", "20"]) == 0
        assert "2 servo(s)" in capsys.readouterr().out


def test_servo_sim_refuses_a_baud_rate_its_servos_cannot_have() -> None:
    with pytest.raises(KinrigError, match="baud rate 4500000: a XL330-M288 runs at 9600, .*, 4000000 baud"):
        Emulator([1], model="XL330-M288", baudrate=4_500_000)
    result = subprocess.run(
        [sys.executable, "-m", "kinrig", "servo-sim", "--baud", "19200"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert result.stderr.startswith("kinrig: error: baud rate 19200: a XL430-W250 runs at 9600, 57600,")
