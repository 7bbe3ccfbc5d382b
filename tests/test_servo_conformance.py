"""The emulator against the e-Manual, through the stock dynamixel_sdk over a real pty, used the way the
SDK's example programs use it: every Protocol 2.0 instruction, the error codes, each model's defaults."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import dynamixel_sdk as sdk
import pytest
from waiting import until

from kinrig.servo import EmulatedBus
from kinrig.servo import control_table as ct
from kinrig.servo import models as m
from kinrig.servo import protocol as p

Open = Callable[..., tuple[EmulatedBus, sdk.PortHandler]]
ph = sdk.PacketHandler(2.0)
OK = (sdk.COMM_SUCCESS, 0)


@pytest.fixture
def bus(monkeypatch: pytest.MonkeyPatch) -> Iterator[Open]:
    """``bus(ids, **EmulatedBus options)`` → (bus, opened SDK port); all closed at the end, whatever happened.

    The SDK's reply timeout is 2 · LATENCY_TIMER + 2 ms; 50 ms instead of its 16 ms lets a loaded machine
    delay the emulator's thread without a false timeout (the tests that expect a timeout just wait longer)."""
    monkeypatch.setattr(sdk.port_handler, "LATENCY_TIMER", 50)
    opened: list[tuple[EmulatedBus, sdk.PortHandler]] = []

    def open_bus(ids: list[int], baudrate: int = 1_000_000, **options: object) -> tuple[EmulatedBus, sdk.PortHandler]:
        emulated = EmulatedBus(ids, baudrate=baudrate, **options)  # type: ignore[arg-type]
        emulated.__enter__()
        port = sdk.PortHandler(emulated.port)
        opened.append((emulated, port))
        assert port.openPort() and port.setBaudRate(baudrate)
        return emulated, port

    yield open_bus
    for emulated, port in opened:
        if port.is_open:
            port.closePort()
        emulated.__exit__(None, None, None)


def read(port: sdk.PortHandler, servo_id: int, item: m.Field) -> int:
    data, result, error = ph.readTxRx(port, servo_id, item.address, item.size)
    assert (result, error & 0x7F) == (sdk.COMM_SUCCESS, 0), ph.getTxRxResult(result)
    return int.from_bytes(bytes(data), "little", signed=item.size == 4)


def write(port: sdk.PortHandler, servo_id: int, item: m.Field, value: int) -> tuple[int, int]:
    data = list(int(value & ((1 << 8 * item.size) - 1)).to_bytes(item.size, "little"))
    return ph.writeTxRx(port, servo_id, item.address, item.size, data)


@pytest.mark.parametrize("name", [n for n, model in m.MODELS.items() if model.family == n])
def test_every_item_starts_at_its_initial_value(bus: Open, name: str) -> None:
    """A factory-new servo (57,600 baud, ID 1) reads every item of its family's table as the e-Manual says."""
    model = m.model_by_name(name)
    table = model.table
    _, port = bus([1], baudrate=57_600, model=name)
    assert ph.ping(port, 1) == (model.model_number, sdk.COMM_SUCCESS, 0)
    checked = 0
    for item in table.items:
        if item.initial is None or item.name in ("Realtime Tick", "Firmware Version"):
            continue  # set from the motion / measured / a clock
        data, result, error = ph.readTxRx(port, 1, item.address, item.size)
        assert (result, error) == OK
        assert int.from_bytes(bytes(data), "little", signed=item.signed) == item.initial, item.name
        checked += 1
    assert checked > 80 if table.family != "XL330-M288" else checked > 60
    # the end of the table: the last byte reads, one beyond it is an Access Error
    assert ph.readTxRx(port, 1, table.size - 1, 1)[1:] == OK
    assert ph.readTxRx(port, 1, table.size - 1, 2)[1:] == (sdk.COMM_SUCCESS, 7)


def test_ping_and_broadcast_ping(bus: Open) -> None:
    _, port = bus([1, 2, 7], model={1: "XL430-W250", 2: "XM430-W350", 7: "XL330-M288"})
    assert ph.ping(port, 2) == (1020, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    found, result = ph.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS
    assert {i: v[0] for i, v in found.items()} == {1: 1060, 2: 1020, 7: 1200}


def test_error_codes(bus: Open) -> None:
    """0x04 outside a fixed range, 0x05 a partial item, 0x06 outside a range set by another item, 0x07
    read-only, EEPROM with torque on, undefined addresses; nothing of a refused write lands."""
    _, port = bus([1])
    assert write(port, 1, m.LED, 5) == (sdk.COMM_SUCCESS, 4)
    assert write(port, 1, m.OPERATING_MODE, 7) == (sdk.COMM_SUCCESS, 4)  # XL430: modes 1, 3, 4, 16
    assert write(port, 1, m.OPERATING_MODE, 4) == OK
    assert write(port, 1, m.OPERATING_MODE, 3) == OK
    assert ph.write2ByteTxRx(port, 1, m.GOAL_POSITION.address, 100) == (sdk.COMM_SUCCESS, 5)
    assert ph.write2ByteTxRx(port, 1, m.GOAL_POSITION.address + 2, 0) == (sdk.COMM_SUCCESS, 5)
    assert write(port, 1, m.MAX_POSITION_LIMIT, 3000) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    assert write(port, 1, m.GOAL_POSITION, 3500) == (sdk.COMM_SUCCESS, 6)
    assert write(port, 1, m.PRESENT_POSITION, 0) == (sdk.COMM_SUCCESS, 7)
    assert write(port, 1, m.MAX_POSITION_LIMIT, 4000) == (sdk.COMM_SUCCESS, 7)  # EEPROM, torque on
    assert ph.write1ByteTxRx(port, 1, 14, 0) == (sdk.COMM_SUCCESS, 7)  # not in the table
    assert ph.readTxRx(port, 1, 1000, 1)[1:] == (sdk.COMM_SUCCESS, 7)
    # a write over several items is refused whole when one of them is out of range (LED = 9)
    assert ph.writeTxRx(port, 1, m.TORQUE_ENABLE.address, 2, [0, 9]) == (sdk.COMM_SUCCESS, 4)
    assert read(port, 1, m.TORQUE_ENABLE) == 1 and read(port, 1, m.MAX_POSITION_LIMIT) == 3000
    ph.write1ByteTxRx(port, 1, 0xAB, 0)
    unknown = [0] * 10
    unknown[sdk.PKT_ID], unknown[sdk.PKT_LENGTH_L], unknown[sdk.PKT_INSTRUCTION] = 1, 3, 0x7E
    _, result, error = ph.txRxPacket(port, unknown)
    assert (result, error) == (sdk.COMM_SUCCESS, 2)  # Instruction Error


def test_reg_write_and_action(bus: Open) -> None:
    emulated, port = bus([1, 2])
    for servo_id in (1, 2):
        assert write(port, servo_id, m.TORQUE_ENABLE, 1) == OK
        data = list((2100).to_bytes(4, "little"))
        assert ph.regWriteTxRx(port, servo_id, m.GOAL_POSITION.address, 4, data) == OK
        assert read(port, servo_id, m.REGISTERED_INSTRUCTION) == 1
        assert read(port, servo_id, m.GOAL_POSITION) == 2048  # not yet
    assert ph.action(port, sdk.BROADCAST_ID) == sdk.COMM_SUCCESS  # both at once, no reply
    until(lambda: all(emulated.emulator.value(i, m.GOAL_POSITION) == 2100 for i in (1, 2)), "the action")
    assert read(port, 1, m.REGISTERED_INSTRUCTION) == 0
    nothing = [0] * 10
    nothing[sdk.PKT_ID], nothing[sdk.PKT_LENGTH_L], nothing[sdk.PKT_INSTRUCTION] = 1, 3, sdk.INST_ACTION
    port.is_using = False
    ph.txPacket(port, nothing)
    port.setPacketTimeout(11)
    reply, result = ph.rxPacket(port, False)  # the SDK does not wait for Action's status: read it here
    assert result == sdk.COMM_SUCCESS and reply[sdk.PKT_ERROR] == 2  # Action without Reg Write


def test_factory_reset_options(bus: Open) -> None:
    _, port = bus([3])
    for item, value in ((m.RETURN_DELAY_TIME, 0), (m.LED, 1)):
        assert write(port, 3, item, value) == OK
    assert ph.factoryReset(port, 3, 0x02) == OK  # all but ID and baud
    assert (read(port, 3, m.RETURN_DELAY_TIME), read(port, 3, m.LED), read(port, 3, m.ID)) == (250, 0, 3)
    assert read(port, 3, m.BAUD_RATE) == 3
    assert ph.factoryReset(port, sdk.BROADCAST_ID, 0xFF) == OK  # a broadcast reset-all is not carried out
    assert ph.ping(port, 3)[1] == sdk.COMM_SUCCESS
    assert ph.factoryReset(port, 3, 0x01) == OK  # all but ID: back to 57,600 baud
    assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    assert port.setBaudRate(57_600)
    assert read(port, 3, m.BAUD_RATE) == 1
    assert ph.factoryReset(port, 3, 0xFF) == OK  # everything: ID 1
    assert ph.ping(port, 1)[:2] == (1060, sdk.COMM_SUCCESS) and ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.factoryReset(port, 1, 0x05) == (sdk.COMM_SUCCESS, 4)


def test_reboot_restores_ram_and_broadcast_reboot(bus: Open) -> None:
    emulated, port = bus([1, 2])
    for servo_id in (1, 2):
        assert write(port, servo_id, m.LED, 1) == OK
        assert write(port, servo_id, m.RETURN_DELAY_TIME, 7) == OK  # EEPROM: kept
    emulated.emulator.raise_alert(1, m.HW_OVERHEATING)
    assert ph.read1ByteTxRx(port, 1, m.LED.address)[2] & 0x80  # the alert bit
    assert ph.reboot(port, 1) == (sdk.COMM_SUCCESS, 0x80)  # the reply goes out before the reboot
    assert ph.read1ByteTxRx(port, 1, m.LED.address) == (0, sdk.COMM_SUCCESS, 0)
    assert ph.reboot(port, sdk.BROADCAST_ID) == (sdk.COMM_SUCCESS, 0)
    assert read(port, 2, m.LED) == 0 and read(port, 2, m.RETURN_DELAY_TIME) == 7


def test_clear_multi_turn_and_extended_position_mode(bus: Open) -> None:
    emulated, port = bus([1])
    assert write(port, 1, m.OPERATING_MODE, m.EXTENDED_POSITION_MODE) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    assert write(port, 1, m.GOAL_POSITION, 10_000) == OK  # beyond the position limits: not used in mode 4
    assert write(port, 1, m.GOAL_POSITION, 2_000_000) == (sdk.COMM_SUCCESS, 4)
    until(lambda: emulated.emulator.value(1, m.MOVING) == 0, "the move")
    assert read(port, 1, m.PRESENT_POSITION) == 10_000
    assert ph.clearMultiTurn(port, 1) == OK
    assert read(port, 1, m.PRESENT_POSITION) == 10_000 % 4096


def test_control_table_backup(bus: Open) -> None:
    def backup(option: int) -> tuple[int, int]:
        packet = [0] * 15
        packet[sdk.PKT_ID], packet[sdk.PKT_LENGTH_L], packet[sdk.PKT_INSTRUCTION] = 1, 8, 0x20
        packet[sdk.PKT_PARAMETER0 : sdk.PKT_PARAMETER0 + 5] = [option, *b"CTRL"]
        _, result, error = ph.txRxPacket(port, packet)
        return result, error

    _, port = bus([1])
    assert read(port, 1, m.BACKUP_READY) == 0
    assert backup(0x02) == (sdk.COMM_SUCCESS, 1)  # nothing to restore
    assert write(port, 1, m.RETURN_DELAY_TIME, 20) == OK
    assert backup(0x01) == OK and read(port, 1, m.BACKUP_READY) == 1
    assert write(port, 1, m.RETURN_DELAY_TIME, 99) == OK
    assert backup(0x02) == OK and read(port, 1, m.RETURN_DELAY_TIME) == 20


def test_sync_and_bulk_reads_and_writes(bus: Open) -> None:
    ids = [1, 2, 3]
    emulated, port = bus(ids, model={1: "XL430-W250", 2: "XM430-W350", 3: "XL330-M288"})
    writer = sdk.GroupSyncWrite(port, ph, m.LED.address, 1)
    for servo_id in ids:
        assert writer.addParam(servo_id, [1])
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupSyncRead(port, ph, m.LED.address, 1)
    for servo_id in ids:
        reader.addParam(servo_id)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert [reader.getData(i, m.LED.address, 1) for i in ids] == [1, 1, 1]
    fast = sdk.GroupSyncRead(port, ph, m.MODEL_NUMBER.address, 2)
    for servo_id in ids:
        fast.addParam(servo_id)
    assert fast.fastSyncRead() == sdk.COMM_SUCCESS
    assert [fast.getData(i, 0, 2) for i in ids] == [1060, 1020, 1200]
    bulk_write = sdk.GroupBulkWrite(port, ph)
    assert bulk_write.addParam(1, m.RETURN_DELAY_TIME.address, 1, [9])
    assert bulk_write.addParam(2, m.PROFILE_VELOCITY.address, 4, list((77).to_bytes(4, "little")))
    assert bulk_write.txPacket() == sdk.COMM_SUCCESS
    for method in ("txRxPacket", "fastBulkRead"):
        bulk = sdk.GroupBulkRead(port, ph)
        assert bulk.addParam(1, m.RETURN_DELAY_TIME.address, 1)
        assert bulk.addParam(2, m.PROFILE_VELOCITY.address, 4)
        assert bulk.addParam(3, m.MODEL_NUMBER.address, 2)
        assert getattr(bulk, method)() == sdk.COMM_SUCCESS, method
        assert bulk.getData(1, m.RETURN_DELAY_TIME.address, 1) == 9
        assert bulk.getData(2, m.PROFILE_VELOCITY.address, 4) == 77
        assert bulk.getData(3, m.MODEL_NUMBER.address, 2) == 1200
    assert emulated.emulator.instructions.keys() >= {0x82, 0x83, 0x8A, 0x92, 0x93, 0x9A}


def receive(port: sdk.PortHandler, count: int) -> bytes:
    """At least ``count`` bytes from ``port`` (waiting for them)."""
    received = bytearray()

    def enough() -> bool:
        received.extend(port.readPort(64))
        return len(received) >= count

    until(enough, f"{count} bytes")
    return bytes(received)


# The e-Manual's Fast Sync Read example (Protocol 2.0 page): ids 3, 7, 4 at 166, 2,079 and 1,023
FAST_REQUEST = bytes.fromhex("FFFFFD00FE0A008A8400040003070420F2")
FAST_REPLY = bytes.fromhex("FFFFFD00FE1900550003A6000000840800071F08000016CA0004FF030000D19E")


def test_fast_sync_read_reply_is_the_e_manuals_to_the_byte(bus: Open) -> None:
    """One status packet from 0xFE, per servo error, id, data and the running CRC (the last one the packet's)."""
    emulated, port = bus([3, 4, 7], model="XC330-M288")
    for servo_id, tick in ((3, 166), (7, 2079), (4, 1023)):
        emulated.emulator.set_position(servo_id, tick)
    port.clearPort()
    assert port.writePort(list(FAST_REQUEST)) == len(FAST_REQUEST)
    assert receive(port, len(FAST_REPLY)) == FAST_REPLY


def test_fast_reads_are_not_byte_stuffed(bus: Open) -> None:
    """The e-Manual: a Fast Sync/Bulk Read status packet does not perform byte stuffing. Present Position
    −131,073 is FF FF FD FF on the wire: sent as it is, the SDK's fast reads (which do not unstuff) read
    every servo right, the one after it too; a normal Sync Read reply is stuffed and unstuffed."""
    ids = [1, 2, 3]
    emulated, port = bus(ids)
    assert write(port, 1, m.HOMING_OFFSET, -131_073 - 2048) == OK  # shaft at 2048
    assert write(port, 2, m.HOMING_OFFSET, 1000) == OK
    wanted = {1: -131_073, 2: 3048, 3: 2048}
    assert p.encode(wanted[1], 4) == b"\xff\xff\xfd\xff"

    def signed(value: int) -> int:
        return value - (1 << 32) if value & 0x80000000 else value

    for fast in (True, False):
        reader = sdk.GroupSyncRead(port, ph, m.PRESENT_POSITION.address, 4)
        for servo_id in ids:
            reader.addParam(servo_id)
        assert (reader.fastSyncRead() if fast else reader.txRxPacket()) == sdk.COMM_SUCCESS
        assert {i: signed(reader.getData(i, m.PRESENT_POSITION.address, 4)) for i in ids} == wanted
        bulk = sdk.GroupBulkRead(port, ph)
        for servo_id in ids:
            bulk.addParam(servo_id, m.PRESENT_POSITION.address, 4)
        assert (bulk.fastBulkRead() if fast else bulk.txRxPacket()) == sdk.COMM_SUCCESS
        assert {i: signed(bulk.getData(i, m.PRESENT_POSITION.address, 4)) for i in ids} == wanted
    # on the wire: the fast reply carries the pattern as it is, with no FD added
    request = p.frame(p.BROADCAST_ID, p.FAST_SYNC_READ, p.u16(132) + p.u16(4) + bytes(ids))
    port.clearPort()
    port.writePort(list(request))
    length = 8 + 3 * 8  # header, id, length, instruction; then error, id, 4 bytes and a CRC per servo
    reply = receive(port, length)
    assert len(reply) == length and p.MARK + b"\xff" in reply and p.MARK + b"\xfd" not in reply[:16]
    assert reply[5] | reply[6] << 8 == length - 7 and emulated.emulator.protocol_errors == 0


def test_status_return_level(bus: Open) -> None:
    _, port = bus([1])
    assert write(port, 1, m.STATUS_RETURN_LEVEL, 1) == OK  # the reply to this write still comes (level 2)
    assert write(port, 1, m.LED, 1)[0] == sdk.COMM_RX_TIMEOUT  # level 1: no reply to writes…
    assert read(port, 1, m.LED) == 1  # … but to reads
    port.clearPort()
    ph.write1ByteTxOnly(port, 1, m.STATUS_RETURN_LEVEL.address, 0)
    assert ph.readTxRx(port, 1, m.LED.address, 1)[1] == sdk.COMM_RX_TIMEOUT  # level 0: no reply to reads
    assert ph.ping(port, 1)[1:] == OK  # ping always answers
    assert ph.reboot(port, 1)[0] == sdk.COMM_RX_TIMEOUT  # no reply, but it reboots: level 2 again
    until(lambda: ph.readTxRx(port, 1, m.STATUS_RETURN_LEVEL.address, 1)[1] == sdk.COMM_SUCCESS, "level 2")


def test_return_delay_time_delays_every_reply(bus: Open) -> None:
    ids = [1, 2, 3, 4, 5, 6]
    _, port = bus(ids, return_delay=True)
    reader = sdk.GroupSyncRead(port, ph, m.PRESENT_POSITION.address, 4)
    for servo_id in ids:
        reader.addParam(servo_id)
        assert write(port, servo_id, m.RETURN_DELAY_TIME, 254) == OK  # 508 µs
    start = time.perf_counter()
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert time.perf_counter() - start >= 6 * 254 * 2e-6  # a lower bound: each reply waited its delay


def test_id_and_baud_changes_take_effect(bus: Open) -> None:
    _, port = bus([1, 2])
    assert write(port, 1, m.ID, 9) == OK
    assert ph.ping(port, 9)[1] == sdk.COMM_SUCCESS and ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
    assert write(port, 2, m.ID, 9) == (sdk.COMM_SUCCESS, 0)  # two servos on one ID now (a user's mistake)
    assert write(port, 9, m.BAUD_RATE, 4) == OK  # both at 2 Mbaud
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT
    assert port.setBaudRate(2_000_000)
    found, _ = ph.broadcastPing(port)
    assert list(found) == [9]


def test_homing_offset_and_the_motion_registers(bus: Open) -> None:
    emulated, port = bus([1])
    assert write(port, 1, m.HOMING_OFFSET, 1024) == OK
    assert read(port, 1, m.PRESENT_POSITION) == 2048 + 1024
    assert write(port, 1, m.PROFILE_ACCELERATION, 1) == OK  # 214.577 rev/min²: 6.4 s to reach 100
    assert write(port, 1, m.PROFILE_VELOCITY, 100) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    assert write(port, 1, m.GOAL_POSITION, 4000) == OK
    until(lambda: read(port, 1, m.PRESENT_VELOCITY) > 0, "the start")
    first = read(port, 1, m.PRESENT_VELOCITY)
    until(lambda: read(port, 1, m.PRESENT_VELOCITY) > first, "acceleration")
    assert read(port, 1, m.PRESENT_VELOCITY) < 100 and read(port, 1, m.MOVING) == 1
    assert read(port, 1, m.MOVING_STATUS) & 0x32 == 0x32  # profile ongoing, trapezoidal
    assert read(port, 1, m.PRESENT_CURRENT) > 0  # Present Load of an XL430
    # time-based profile (Drive Mode bit 2): Profile Velocity is the move's time
    assert write(port, 1, m.TORQUE_ENABLE, 0) == OK
    assert write(port, 1, m.DRIVE_MODE, 4) == OK
    assert write(port, 1, m.PROFILE_VELOCITY, 300) == OK
    assert write(port, 1, m.PROFILE_ACCELERATION, 100) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    start = emulated.emulator.value(1, m.PRESENT_POSITION)
    assert write(port, 1, m.GOAL_POSITION, start - 1000) == OK
    until(lambda: emulated.emulator.value(1, m.MOVING) == 0, "the timed move")
    assert read(port, 1, m.PRESENT_POSITION) == start - 1000 and read(port, 1, m.PRESENT_VELOCITY) == 0


def signed16(value: int) -> int:
    return value - 0x10000 if value & 0x8000 else value


def sample(port: sdk.PortHandler, servo_id: int) -> tuple[int, int, int, int]:
    """(Realtime Tick ms, Present Current/Load, Present Velocity, Present Position) read in one go: the
    servo's own clock stamps the values."""
    data, result, error = ph.readTxRx(port, servo_id, m.REALTIME_TICK.address, 16)
    assert (result, error) == OK
    raw = bytes(data)
    return (
        int.from_bytes(raw[0:2], "little"),
        int.from_bytes(raw[6:8], "little", signed=True),
        int.from_bytes(raw[8:12], "little", signed=True),
        int.from_bytes(raw[12:16], "little", signed=True),
    )


def rates(port: sdk.PortHandler, servo_id: int, span_ms: int = 400) -> tuple[float, float]:
    """(ticks/s, velocity units/s) over at least ``span_ms`` of the servo's Realtime Tick."""
    first = sample(port, servo_id)
    later: list[tuple[int, int, int, int]] = []

    def far_enough() -> bool:
        later[:] = [sample(port, servo_id)]
        return (later[0][0] - first[0]) % 32768 >= span_ms

    until(far_enough, f"{span_ms} ms of the servo's clock")
    seconds = ((later[0][0] - first[0]) % 32768) / 1000.0
    return (later[0][3] - first[3]) / seconds, (later[0][2] - first[2]) / seconds


def units_to_ticks(units: float) -> float:
    return units * 0.229 * 4096 / 60


def test_velocity_mode_turns_at_goal_velocity_with_its_acceleration_and_stops_at_zero(bus: Open) -> None:
    emulated, port = bus([1])  # XL430-W250: Velocity Limit 265
    assert write(port, 1, m.OPERATING_MODE, m.VELOCITY_MODE) == OK
    assert write(port, 1, m.PROFILE_ACCELERATION, 2) == OK  # 429 rev/min² = 31.2 velocity units a second
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    assert write(port, 1, m.GOAL_VELOCITY, 266) == (sdk.COMM_SUCCESS, 6)  # beyond Velocity Limit: Data Limit
    assert write(port, 1, m.GOAL_VELOCITY, 100) == OK
    _, accel = rates(port, 1, 300)
    # never faster than Profile Acceleration; Present Velocity is whole units, so over the >= 0.3 s span one
    # unit of rounding adds up to 1 / 0.3 units/s (10 units in 0.301 s read 33.2 against 31.2 nominal)
    assert 0 < accel <= 2 * 214.577 / 60 / 0.229 * 1.05 + 1 / 0.3
    until(lambda: read(port, 1, m.PRESENT_VELOCITY) == 100, "Goal Velocity")
    speed, _ = rates(port, 1)
    assert speed == pytest.approx(units_to_ticks(100), rel=0.02) and read(port, 1, m.MOVING) == 1
    assert signed16(read(port, 1, m.PRESENT_CURRENT)) == round(1000 * (0.1 + 0.2 * 100 / (61 / 0.229)))
    assert write(port, 1, m.GOAL_VELOCITY, -150) == OK  # the other way, past the 4,095 of one turn too
    until(lambda: read(port, 1, m.PRESENT_VELOCITY) == -150, "the other way")
    speed, _ = rates(port, 1)
    assert speed == pytest.approx(units_to_ticks(-150), rel=0.02)
    assert signed16(read(port, 1, m.PRESENT_CURRENT)) < 0 and signed16(read(port, 1, m.PRESENT_PWM)) < 0
    assert write(port, 1, m.GOAL_VELOCITY, 0) == OK
    until(lambda: read(port, 1, m.MOVING) == 0, "the stop")
    assert read(port, 1, m.PRESENT_VELOCITY) == 0 and rates(port, 1, 100)[0] == 0
    assert read(port, 1, m.PRESENT_CURRENT) == 0


def test_pwm_mode_speed_is_the_duty_share_of_the_no_load_speed(bus: Open) -> None:
    _, port = bus([1])  # XL430-W250: 61 rev/min without load
    assert write(port, 1, m.OPERATING_MODE, m.PWM_MODE) == OK
    assert write(port, 1, m.PWM_LIMIT, 600) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    assert write(port, 1, m.GOAL_PWM, 601) == (sdk.COMM_SUCCESS, 6)  # beyond PWM Limit
    assert write(port, 1, m.GOAL_PWM, -442) == OK  # 50 %
    no_load = 61 * 4096 / 60
    until(lambda: read(port, 1, m.PRESENT_VELOCITY) == round(-442 / 885 * no_load / units_to_ticks(1)), "speed")
    speed, _ = rates(port, 1)
    assert speed == pytest.approx(-442 / 885 * no_load, rel=0.02)
    assert signed16(read(port, 1, m.PRESENT_PWM)) == -442 and signed16(read(port, 1, m.PRESENT_CURRENT)) < 0
    assert write(port, 1, m.GOAL_PWM, 0) == OK
    until(lambda: read(port, 1, m.MOVING) == 0, "the stop")
    assert read(port, 1, m.PRESENT_VELOCITY) == 0 and rates(port, 1, 100)[0] == 0


def test_current_modes_follow_the_dc_motor_model(bus: Open) -> None:
    """Current (0): speed settles where a free shaft takes Goal Current, v = v₀·(g − 0.1)/0.2; below the
    friction share nothing turns. Current-based Position (5): the position profile, its speed capped so."""
    emulated, port = bus([1], model="XM430-W350")  # 2.3 A stall, 46 rev/min
    unit, stall, no_load = 2.69, 2300.0, 46 * 4096 / 60
    assert write(port, 1, m.OPERATING_MODE, m.CURRENT_MODE) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    assert write(port, 1, m.GOAL_CURRENT, 1194) == (sdk.COMM_SUCCESS, 6)  # beyond Current Limit
    goal = round(0.2 * stall / unit)  # 20 % of the stall current
    assert write(port, 1, m.GOAL_CURRENT, goal) == OK
    share = goal * unit / stall
    until(lambda: read(port, 1, m.PRESENT_VELOCITY) == round(no_load * (share - 0.1) / 0.2 / units_to_ticks(1)), "v")
    speed, _ = rates(port, 1)
    assert speed == pytest.approx(no_load * (share - 0.1) / 0.2, rel=0.02)
    assert signed16(read(port, 1, m.PRESENT_CURRENT)) == goal
    assert write(port, 1, m.GOAL_CURRENT, -round(0.05 * stall / unit)) == OK  # below the friction share
    until(lambda: read(port, 1, m.MOVING) == 0, "the stop")
    assert signed16(read(port, 1, m.PRESENT_CURRENT)) == -round(0.05 * stall / unit) and rates(port, 1, 100)[0] == 0
    assert write(port, 1, m.GOAL_CURRENT, 0) == OK and read(port, 1, m.PRESENT_CURRENT) == 0
    # current-based position: 15 % of the stall current caps the speed at v₀ · 0.25
    assert write(port, 1, m.TORQUE_ENABLE, 0) == OK
    assert write(port, 1, m.OPERATING_MODE, m.CURRENT_POSITION_MODE) == OK
    assert write(port, 1, m.GOAL_CURRENT, round(0.15 * stall / unit)) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    start = read(port, 1, m.PRESENT_POSITION)
    assert write(port, 1, m.GOAL_POSITION, start + 6000) == OK  # multi-turn, like Extended Position
    cap = no_load * (round(0.15 * stall / unit) * unit / stall - 0.1) / 0.2
    speeds: list[float] = []

    def arrived() -> bool:
        speeds.append(units_to_ticks(read(port, 1, m.PRESENT_VELOCITY)))
        return not read(port, 1, m.MOVING)

    until(arrived, "the move", timeout=60)
    assert 0.9 * cap < max(speeds) <= cap + units_to_ticks(1)
    assert read(port, 1, m.PRESENT_POSITION) == start + 6000


def test_an_obstacle_stops_the_shaft_and_the_position_loop_draws_more_the_further_the_goal(bus: Open) -> None:
    """The obstacle fault: the shaft stops at it; the current is the P term's, e / (885 · 128 / Position P Gain)
    of the stall current, up to all of it; in Current-based Position mode Goal Current caps it."""
    emulated, port = bus([1], model="XM430-W350")  # Position P Gain 800: full PWM at 141.6 ticks of error
    full = 885 * 128 / 800
    assert write(port, 1, m.PROFILE_VELOCITY, 200) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    emulated.emulator.obstacle(1, 2300)
    shares = []
    for goal in (2330, 2380, 2600):
        assert write(port, 1, m.GOAL_POSITION, goal) == OK
        until(lambda: read(port, 1, m.PRESENT_VELOCITY) == 0, "the shaft to stop")
        assert read(port, 1, m.PRESENT_POSITION) == 2300 and read(port, 1, m.MOVING) == 0
        shares.append(signed16(read(port, 1, m.PRESENT_CURRENT)) * 2.69 / 2300)
    assert shares == [pytest.approx(min(1.0, (g - 2300) / full), abs=0.01) for g in (2330, 2380, 2600)]
    assert write(port, 1, m.GOAL_POSITION, 2000) == OK  # away from it: free again
    until(lambda: read(port, 1, m.PRESENT_POSITION) == 2000, "the way back")
    assert read(port, 1, m.PRESENT_CURRENT) == 0
    assert write(port, 1, m.TORQUE_ENABLE, 0) == OK
    assert write(port, 1, m.OPERATING_MODE, m.CURRENT_POSITION_MODE) == OK
    assert write(port, 1, m.GOAL_CURRENT, round(0.4 * 2300 / 2.69)) == OK
    assert write(port, 1, m.TORQUE_ENABLE, 1) == OK
    assert write(port, 1, m.GOAL_POSITION, 2600) == OK
    until(lambda: read(port, 1, m.PRESENT_POSITION) == 2300 and read(port, 1, m.PRESENT_VELOCITY) == 0, "the stop")
    assert signed16(read(port, 1, m.PRESENT_CURRENT)) == round(0.4 * 2300 / 2.69)  # Goal Current caps it


def test_indirect_address_maps_an_item(bus: Open) -> None:
    _, port = bus([1])
    assert ph.write2ByteTxRx(port, 1, 168, m.LED.address) == OK  # Indirect Address 1 → LED
    assert ph.write1ByteTxRx(port, 1, 224, 1) == OK  # Indirect Data 1
    assert read(port, 1, m.LED) == 1
    assert ph.read1ByteTxRx(port, 1, 224) == (1, sdk.COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 1, 168, 10) == (sdk.COMM_SUCCESS, 4)  # below 64: out of range


def test_tables_are_consistent() -> None:
    for table in ct.TABLES.values():
        ends = [(item.address, item.address + item.size) for item in table.items]
        assert all(a_end <= b for (_, a_end), (b, _) in zip(ends, ends[1:], strict=False)), table.family
        for field in (m.TORQUE_ENABLE, m.GOAL_POSITION, m.PRESENT_POSITION, m.BUS_WATCHDOG, m.HOMING_OFFSET):
            assert table.by_address[field.address].size == field.size
        assert table["Model Number"].initial in {model.model_number for model in m.MODELS.values()}


def test_load_share_units_per_model() -> None:
    xm, xl330, xl430 = (m.model_by_name(n) for n in ("XM430-W350", "XL330-M288", "XL430-W250"))
    assert (xm.current_unit_ma, xl330.current_unit_ma, xl430.current_unit_ma) == (2.69, 1.0, None)
    assert xm.raw_load(1.0) == round(2300 / 2.69) and xl430.raw_load(-0.5) == -500
    for model in (xm, xl330, xl430):
        assert abs(model.load_share(model.raw_load(-0.8)) - 0.8) < 0.01
