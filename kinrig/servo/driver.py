"""The bus driver, on the real ``dynamixel_sdk``: connect, scan, check, configure, sync write/read, faults.

**Whose wire.** The driver keeps the SDK's paths: its PortHandler and Protocol2PacketHandler carry every
packet (``ping``, ``readTxRx``, ``writeTxRx``, ``reboot``, ``broadcastPing``, ``syncWriteTxOnly``), but for
the sync read. It changes them only where the SDK is wrong or slow (:mod:`kinrig.servo.wire`), and each
change is made of :mod:`kinrig.servo.protocol`'s CRC, stuffing and packet finder, so that the wire format
has one home. The SDK's faults, and what the driver does about each (docs/servo.md has the details):

- ``txPacket`` drops ``addStuffing``'s result, so ``FF FF FD`` inside parameters went out unstuffed:
  :class:`~kinrig.servo.wire.StuffedPacketHandler` stuffs the packet that is sent.
- A reply's timeout is wire time + 2·LATENCY_TIMER + 2 ms with one module-wide LATENCY_TIMER, and the SDK
  spins on ``time.time()`` meanwhile: :class:`~kinrig.servo.wire.BusPort` takes the latency per port
  (``[bus] latency_ms``) and waits for bytes in ``select`` (no GIL held, no core burnt); it writes with
  ``os.write`` and counts each reply it clears for coming late.
- ``GroupSyncRead`` needs replies in request order and, when one fails, reports every id unavailable and
  drops the status error byte: :meth:`Driver.sync_read` is the driver's own (the request from
  :func:`~kinrig.servo.protocol.sync_read_packet`, the replies read by
  :class:`~kinrig.servo.wire.ReplyReader`: the SDK ``rxPacket``'s rules, all expected bytes in one read),
  keeps per-id results and error bytes (the hardware alert bit), and counts each missing/corrupt reply.
- Replies are matched by id only, so a late reply can answer the next request: after any timeout or
  corrupt reply the driver waits ``settle`` and clears the port, and checks every reply's length.
- ``is_using`` is not a lock: one thread owns a Driver (the Mirror/PuppetReader thread).
"""

from __future__ import annotations

import collections
import termios
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

from dynamixel_sdk import robotis_def as rd

from kinrig.core.errors import KinrigError
from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.config import PuppetConfig
from kinrig.servo.wire import BusPort, ReplyReader, StuffedPacketHandler

T = TypeVar("T")


class ServoError(KinrigError):
    """A servo bus problem the user has to fix (wrong port, missing servo, wrong model)."""


class PortGone(ServoError):
    """The serial port failed (unplugged adapter): close it and reconnect."""


class WatchdogTripped(ServoError):
    """Servos found stopped by their Bus Watchdog (-1): an earlier run ended without shutting down."""

    def __init__(self, message: str, ids: list[int]) -> None:
        super().__init__(message)
        self.ids = ids


WATCHDOG_UNIT_MS = 20  # Bus Watchdog (98) counts in 20 ms; 0 = off, 1…127 = armed, -1 (0xFF) = tripped


def watchdog_units(ms: int) -> int:
    """The Bus Watchdog value for a timeout of ``ms`` milliseconds (rounded up; 0 = off)."""
    return 0 if ms <= 0 else min(127, -(-ms // WATCHDOG_UNIT_MS))


@dataclass(frozen=True)
class FaultEvent:
    time: float
    kind: str  # timeout, corrupt, late, stray, status_error, hardware_error, disconnect, reconnect, tx_fail, …
    id: int | None
    detail: str

    def __str__(self) -> str:
        who = f"servo {self.id}: " if self.id is not None else ""
        return f"{self.kind}: {who}{self.detail}"


def _decode(data: list[int] | bytes, size: int) -> int:
    """An item's value from its bytes: the 4-byte items kinrig reads are signed (positions, velocities)."""
    return p.decode_value(data, size, signed=size == 4)


class Driver:
    """One bus: the config's servos on ``port``. Not thread-safe by design: one owner thread."""

    def __init__(
        self,
        config: PuppetConfig,
        port: str | None = None,
        *,
        wait_s: float = 0.002,
        settle_s: float | None = None,
        on_fault: Callable[[FaultEvent], None] | None = None,
    ) -> None:
        self.config = config
        name = port or config.bus.port
        if not name:
            raise ServoError("no serial port: pass --port PORT or set port in the config's [bus] table")
        self.port_name = name
        self.wait_s = wait_s
        bus = config.bus
        # after a fault, wait this long for stray bytes before clearing the port
        self.settle_s = settle_s if settle_s is not None else max(0.002, 2.0 * bus.latency_ms / 1000.0)
        self.ph = StuffedPacketHandler()
        self.port: BusPort | None = None
        self.faults: collections.Counter[str] = collections.Counter()
        self.faults_by_id: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
        self.events: collections.deque[FaultEvent] = collections.deque(maxlen=200)
        self.on_fault = on_fault
        self.alerts: dict[int, int] = {}  # id → error byte of the last status that carried the alert bit
        self._requests: dict[tuple[int, int, tuple[int, ...]], bytes] = {}  # sync read requests, built once
        self._last_attempt = -1e9

    # -- faults -------------------------------------------------------------------------------------------
    def fault(self, kind: str, servo_id: int | None, detail: str) -> None:
        event = FaultEvent(time.time(), kind, servo_id, detail)
        self.faults[kind] += 1
        if servo_id is not None:
            self.faults_by_id[kind][servo_id] += 1
        self.events.append(event)
        if self.on_fault:
            self.on_fault(event)

    def note(self, detail: str) -> None:
        """An event worth showing that is not a fault (a failed reconnect attempt, a recovery)."""
        self.events.append(FaultEvent(time.time(), "note", None, detail))

    def _settle(self) -> None:
        """Let a late reply land, then drop it, so it cannot answer the next request."""
        time.sleep(self.settle_s)
        self._io(lambda port: port.clearPort())

    def _io(self, call: Callable[[BusPort], T]) -> T:
        """Run ``call(port)``; an OS-level failure of the port raises PortGone."""
        if self.port is None or not self.port.is_open:
            raise PortGone(f"{self.port_name} is not open")
        try:
            return call(self.port)
        except (OSError, termios.error, TypeError, AttributeError) as err:
            # SerialException is an OSError; a closed pyserial object fails with TypeError/AttributeError
            self.port.is_using = False
            raise PortGone(f"{self.port_name}: {err}") from err

    # -- connection ---------------------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self.port is not None and self.port.is_open

    def open(self) -> None:
        """Open the port at the configured baud rate (ServoError naming the port if it cannot)."""
        self._last_attempt = time.monotonic()
        port = BusPort(self.port_name, self.config.bus.latency_ms, self.wait_s)
        port.on_late = lambda servo_id: self.fault("late", servo_id, "a reply came after its timeout: dropped")
        try:
            port.openPort()
            if not port.setBaudRate(self.config.bus.baudrate):
                raise ServoError(f"{self.port_name}: baud rate {self.config.bus.baudrate} not supported")
        except (OSError, termios.error) as err:
            raise ServoError(f"cannot open serial port {self.port_name}: {err}") from None
        self.port = port

    def __enter__(self) -> Driver:
        """``with Driver(config, port) as driver:`` opens the port and always closes it."""
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.port is not None:
            try:
                if self.port.ser is not None:
                    self.port.closePort()
            except (OSError, termios.error):
                pass
        self.port = None

    def lost(self, err: Exception) -> None:
        """Record that the port went away and close it; :meth:`reconnect` brings it back."""
        self.fault("disconnect", None, str(err))
        self.close()

    def reconnect_due(self) -> bool:
        return time.monotonic() - self._last_attempt >= self.config.bus.reconnect_interval_s

    # -- single transactions ------------------------------------------------------------------------------
    def _retry(self, what: str, servo_id: int, call: Callable[[BusPort], tuple[Any, int, int]]) -> tuple[Any, int]:
        """Run a single request up to 1 + retries times; (value, error byte) or ServoError."""
        last = ""
        for _ in range(self.config.bus.retries + 1):
            value, result, error = self._io(call)
            if result == rd.COMM_SUCCESS:
                if error & 0x80:
                    self.alerts[servo_id] = error
                if error & 0x7F:
                    self.fault("status_error", servo_id, f"{what}: {self.ph.getRxPacketError(error)}")
                return value, error
            kind = {rd.COMM_RX_TIMEOUT: "timeout", rd.COMM_RX_CORRUPT: "corrupt"}.get(result, "tx_fail")
            last = self.ph.getTxRxResult(result)
            self.fault(kind, servo_id, f"{what}: {last}")
            self._settle()
        raise ServoError(f"servo {servo_id} on {self.port_name}: {what} failed ({last})")

    def ping(self, servo_id: int) -> int:
        """Model number of ``servo_id`` (ServoError after the retries)."""
        number, _ = self._retry("ping", servo_id, lambda port: self.ph.ping(port, servo_id))
        return int(number)

    def read(self, servo_id: int, item: m.Field) -> int:
        def call(port: BusPort) -> tuple[Any, int, int]:
            data, result, error = self.ph.readTxRx(port, servo_id, item.address, item.size)
            if result == rd.COMM_SUCCESS and len(data) != item.size:
                return None, rd.COMM_RX_CORRUPT, 0  # a stray reply of another size (matched by id only)
            return data, result, error

        data, _ = self._retry(f"read {item.address}", servo_id, call)
        return _decode(data, item.size)

    def write(self, servo_id: int, item: m.Field, value: int) -> int:
        """Write ``value``; returns the status error byte (0 = accepted)."""

        def call(port: BusPort) -> tuple[Any, int, int]:
            result, error = self.ph.writeTxRx(port, servo_id, item.address, item.size, list(p.encode(value, item.size)))
            return None, result, error

        _, error = self._retry(f"write {item.address}", servo_id, call)
        if error & 0x7F:
            raise ServoError(
                f"servo {servo_id}: writing {value} at address {item.address} refused "
                f"({self.ph.getRxPacketError(error)})"
            )
        return error

    def reboot(self, servo_id: int) -> None:
        self._retry("reboot", servo_id, lambda port: (None, *self.ph.reboot(port, servo_id)))

    # -- the whole bus ------------------------------------------------------------------------------------
    def scan(self) -> dict[int, int]:
        """id → model number of every servo that answers a broadcast ping."""
        found, result = self._io(lambda port: self.ph.broadcastPing(port))
        if result not in (rd.COMM_SUCCESS, rd.COMM_RX_TIMEOUT):
            self.fault("corrupt", None, f"broadcast ping: {self.ph.getTxRxResult(result)}")
        return {int(i): int(v[0]) for i, v in sorted(found.items())}

    def check(self) -> None:
        """Every configured servo answers with its configured model (one ServoError listing all problems)."""
        problems = []
        for servo in self.config.servos:
            try:
                number = self.ping(servo.id)
            except PortGone:
                raise
            except ServoError:
                problems.append(f"{servo.label} does not answer")
                continue
            if number != servo.model.model_number:
                problems.append(
                    f"{servo.label} is a {m.model_name(number)} (model {number}), "
                    f"the config says {servo.model.name} ({servo.model.model_number})"
                )
        if problems:
            raise ServoError(f"{self.port_name} at {self.config.bus.baudrate} baud: " + "; ".join(problems))

    def configure(self) -> None:
        """Position mode, position limits (and Return Delay Time) in EEPROM, with torque off only when one of
        them has to change; Profile Velocity (RAM) from each servo's max_speed."""
        delay = self.config.bus.return_delay_us
        for servo in self.config.servos:
            low, high = servo.tick_limits
            wanted = {m.OPERATING_MODE: m.POSITION_MODE, m.MAX_POSITION_LIMIT: high, m.MIN_POSITION_LIMIT: low}
            if delay is not None:
                wanted[m.RETURN_DELAY_TIME] = delay // 2
            changes = {item: v for item, v in wanted.items() if self.read(servo.id, item) != v}
            if changes:
                if self.read(servo.id, m.TORQUE_ENABLE):
                    self.write(servo.id, m.TORQUE_ENABLE, 0)  # EEPROM is writable only with torque off
                for item, value in changes.items():
                    self.write(servo.id, item, value)
            self.write(servo.id, m.PROFILE_VELOCITY, servo.profile_velocity)

    def set_torque(self, on: bool, ids: Iterable[int] | None = None) -> list[int]:
        """Torque on/off; returns the ids that refused or did not answer (others are done)."""
        failed = []
        for servo_id in self.config.ids if ids is None else ids:
            try:
                self.write(servo_id, m.TORQUE_ENABLE, int(on))
            except PortGone:
                raise
            except ServoError as err:
                failed.append(servo_id)
                self.fault("torque", servo_id, str(err))
        return failed

    def write_goals(self, goals: dict[int, int]) -> None:
        """One SYNC_WRITE of 4-byte Goal Positions (id → tick), which gets no reply: the SDK's
        ``syncWriteTxOnly``."""
        params: list[int] = []
        for servo_id, tick in goals.items():
            params.append(servo_id)
            params += p.encode(tick, 4)
        address = m.GOAL_POSITION.address
        result = self._io(lambda port: self.ph.syncWriteTxOnly(port, address, 4, params, len(params)))
        if result != rd.COMM_SUCCESS:
            self.fault("tx_fail", None, f"sync write: {self.ph.getTxRxResult(result)}")

    def sync_read(self, item: m.Field, ids: Iterable[int]) -> dict[int, int]:
        """One SYNC_READ of ``item`` from ``ids``: id → value for each id whose reply arrived intact.

        Each missing reply counts a ``timeout`` fault, each bad one a ``corrupt`` fault (per id); a status
        with the alert bit lands in :attr:`alerts`.
        """
        ids = list(ids)
        size = item.size
        result = self._io(lambda port: self._sync_read_tx(port, item.address, size, ids))
        if result != rd.COMM_SUCCESS:
            self.fault("tx_fail", None, f"sync read: {self.ph.getTxRxResult(result)}")
            return {}
        values: dict[int, int] = {}
        pending = set(ids)
        trouble = False
        replies = ReplyReader(self.ph, len(ids) * (11 + size))
        while pending:
            packet, result = self._io(replies.next)
            servo_id = packet[p.PKT_ID] if len(packet) > p.PKT_ID else None
            if result == rd.COMM_SUCCESS:
                length = packet[p.PKT_LENGTH] | packet[p.PKT_LENGTH + 1] << 8
                if servo_id in pending and length == size + 4:
                    error = packet[p.PKT_ERROR]
                    values[servo_id] = _decode(packet[p.PKT_DATA : p.PKT_DATA + size], size)
                    pending.discard(servo_id)
                    if error & 0x80:
                        self.alerts[servo_id] = error
                else:
                    trouble = True
                    self.fault("stray", servo_id, f"unexpected reply (length {length}) during sync read")
            elif result == rd.COMM_RX_CORRUPT and servo_id in pending:
                trouble = True
                pending.discard(servo_id)
                self.fault("corrupt", servo_id, f"sync read {item.address}: bad reply")
            else:
                trouble = True
                for missing in sorted(pending):
                    self.fault("timeout", missing, f"sync read {item.address}: no reply")
                break
        if trouble:
            self._settle()
        return values

    def _sync_read_tx(self, port: BusPort, address: int, size: int, ids: list[int]) -> int:
        """What the SDK's ``syncReadTx`` does (port busy check, clear, write, packet timeout) with the request
        built once per (address, size, ids): it does not change from cycle to cycle."""
        key = (address, size, tuple(ids))
        request = self._requests.get(key)
        if request is None:
            request = self._requests[key] = p.sync_read_packet(address, size, ids)
        if port.is_using:
            return rd.COMM_PORT_BUSY
        port.is_using = True
        port.clearPort()
        if port.writePort(request) != len(request):
            port.is_using = False
            return rd.COMM_TX_FAIL
        port.setPacketTimeout((11 + size) * len(ids))
        return rd.COMM_SUCCESS

    # -- the servos' own Bus Watchdog ---------------------------------------------------------------------
    def tripped_watchdogs(self, ids: Iterable[int] | None = None) -> list[int]:
        """The servos (of ``ids``, default all) whose Bus Watchdog reads -1: stopped, no instruction came in time."""
        values = self.sync_read_all(m.BUS_WATCHDOG, self.config.ids if ids is None else ids)
        return [i for i, value in values.items() if value == m.BUS_WATCHDOG_TRIPPED]

    def set_watchdogs(self, ms: int, ids: Iterable[int] | None = None) -> None:
        """Arm every servo's Bus Watchdog to stop it ``ms`` after the last instruction (0: off). A servo
        whose watchdog tripped is cleared first (the e-Manual: -1 is left by writing 0)."""
        units = watchdog_units(ms)
        for servo_id in self.config.ids if ids is None else ids:
            self.write(servo_id, m.BUS_WATCHDOG, 0)
            if units:
                self.write(servo_id, m.BUS_WATCHDOG, units)

    def read_positions(self, ids: Iterable[int] | None = None) -> dict[int, int]:
        return self.sync_read(m.PRESENT_POSITION, self.config.ids if ids is None else ids)

    def read_hardware_errors(self, ids: Iterable[int] | None = None) -> dict[int, int]:
        return self.sync_read(m.HARDWARE_ERROR_STATUS, self.config.ids if ids is None else ids)

    def sync_read_all(self, item: m.Field, ids: Iterable[int] | None = None) -> dict[int, int]:
        """:meth:`sync_read` repeated for the ids that did not answer, up to 1 + retries times."""
        wanted = list(self.config.ids if ids is None else ids)
        values: dict[int, int] = {}
        for _ in range(self.config.bus.retries + 1):
            values.update(self.sync_read(item, [i for i in wanted if i not in values]))
            if len(values) == len(wanted):
                return values
        missing = [i for i in wanted if i not in values]
        raise ServoError(f"servos {missing} on {self.port_name} did not answer reading address {item.address}")
