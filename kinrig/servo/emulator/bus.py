"""A Protocol 2.0 bus of emulated X-series servos on a pseudo-terminal, with fault injection.

Instructions answered as the Protocol 2.0 page describes: Ping (also broadcast: every servo in id order),
Read, Write, Reg Write and Action, Factory Reset (0xFF all, 0x01 all but ID, 0x02 all but ID and baud; a
broadcast 0xFF is ignored), Reboot (also broadcast), Clear (0x01 multi-turn), Control Table Backup (0x01
store, 0x02 restore; "CTRL"), Sync Read/Write, Fast Sync Read, Bulk Read/Write and Fast Bulk Read. Unknown
instructions answer Instruction Error (0x02), as does Action without a Reg Write. Broadcast instructions
other than Ping and the group reads get no reply. Status Return Level (0: Ping only, 1: Ping and reads, 2:
all) and Return Delay Time (each reply waits 2 µs per unit) are honoured; a servo answers only when the
line's baud rate (the pty's termios speed; any when it cannot be read: :meth:`Emulator.line_baud`) is its
Baud Rate (at 19200 or 230400 baud, speeds outside the X-series table, no servo answers), and only to its ID
(to its Secondary ID it acts without replying). A Fast Sync/Bulk Read reply is one status packet from id
0xFE: per servo ``error, id, data, CRC`` where that CRC is the running CRC of the packet so far, the
packet's own CRC last, and, as the e-Manual's Protocol 2.0 page says, *not* byte-stuffed (an ``FF FF FD`` in
the data goes out as it is; the SDK's fast reads do not unstuff either): the e-Manual's example to the byte.

The pty slave stays open and raw (a cooked slave rewrites bytes; a pty whose slave fds are all closed
reads EIO). ``link`` is a symlink to the current slave, like a udev ``/dev/serial/by-id`` name: unplugging
closes the pty and removes the link, replugging opens a new pty and points the link at it.

Every Goal Position the bus receives is logged (``goal_log``), and every injected fault counted by kind and
servo id (``injected``), so tests can check what the driver sent and what it reported.
"""

from __future__ import annotations

import array
import collections
import contextlib
import fcntl
import os
import random
import select
import sys
import termios
import threading
import time
import tty
import typing
from collections.abc import Mapping
from pathlib import Path

from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.emulator.servo import EmulatedServo
from kinrig.servo.emulator.spec import DEFAULT_MODEL, Faults

#: termios speed code → bits per second: every ``B<rate>`` constant of this platform's termios module
_SPEEDS = {getattr(termios, name): int(name[1:]) for name in dir(termios) if name[0] == "B" and name[1:].isdigit()}
#: where speed codes are the rates themselves (BSD, macOS) any speed read is the rate
_SPEED_IS_RATE = all(code == bps for code, bps in _SPEEDS.items())
#: Linux: the code of a speed set by number (``BOTHER``, as pyserial sets 250,000 or 4.5 Mbps), whose rate
#: only ``ioctl(TCGETS2)`` reads (``struct termios2``: c_ospeed is its 11th 32-bit word; the asm-generic
#: request number, as x86 and ARM have it)
_BOTHER, _TCGETS2 = (0o010000, 0x802C542A) if sys.platform.startswith("linux") else (None, None)
_CLEAR_MAGIC = b"\x44\x58\x4c\x22"
_BACKUP_MAGIC = b"CTRL"
_READS = (p.READ, p.SYNC_READ, p.FAST_SYNC_READ, p.BULK_READ, p.FAST_BULK_READ)


class Emulator:
    """Servos on a pty, served by a thread: ``start()``, ``stop()``, ``port`` (the path to open).

    ``baudrate`` is the Baud Rate the servos start with (a bus already set up for that speed; the
    e-Manual's initial value, 57,600, comes back with Factory Reset). ``return_delay=False`` ignores
    Return Delay Time (replies at once).
    """

    def __init__(
        self,
        ids: list[int] | range,
        *,
        model: str | Mapping[int, str] = DEFAULT_MODEL,
        faults: Faults | None = None,
        link: str | Path | None = None,
        positions: dict[int, float] | None = None,
        log_limit: int = 1_000_000,
        wire_baud: int | None = None,
        baudrate: int = 1_000_000,
        return_delay: bool = True,
    ) -> None:
        models = {i: model for i in ids} if isinstance(model, str) else {i: model.get(i, DEFAULT_MODEL) for i in ids}
        positions = positions or {}
        self.faults = faults or Faults()
        now = time.monotonic()
        self.servos: dict[int, EmulatedServo] = {}
        for i in ids:
            self.servos[i] = EmulatedServo(
                i,
                m.model_by_name(models[i]),
                positions.get(i),
                now=now,
                baudrate=baudrate,
                thermal_s=self.faults.thermal_s,
                overload_s=self.faults.overload_s,
            )
        self.return_delay = return_delay
        self.link = Path(link) if link else None
        self.rng = random.Random(self.faults.seed)
        self.lock = threading.RLock()
        #: (time, id, tick, outcome) of every Goal Position written ("applied" or "rejected"),
        #: the newest ``log_limit`` of them
        self.goal_log: collections.deque[tuple[float, int, int, str]] = collections.deque(maxlen=log_limit)
        #: (time, id, torque on) of every Torque Enable written
        self.torque_log: collections.deque[tuple[float, int, bool]] = collections.deque(maxlen=log_limit)
        #: injected fault kind → Counter of servo ids
        self.injected: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
        self.instructions: collections.Counter[int] = collections.Counter()
        self.protocol_errors = 0  # instruction packets that broke the byte-stuffing rule
        self.crc_errors = 0  # instruction packets with a bad CRC
        self.pty_path = ""
        self._master = self._slave = -1
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._parser = p.PacketParser()
        self._out = bytearray()
        #: if set, replies wait for the time the request and the replies would take on a wire at this baud rate
        self.wire_baud = wire_baud
        self._wire_bytes = 0  # bytes of instructions not yet "transmitted"
        self._started = 0.0
        self._pending: list[tuple[float, str, int, object]] = sorted(
            [(t, "alert", i, bits) for t, i, bits in self.faults.alerts]
            + [(t, "block", i, d) for t, i, d in self.faults.blocks]
            + [(t, "temp", i, deg) for t, i, deg in self.faults.temps]
            + [(t, "obstacle", i, (tick, press)) for t, i, tick, press in self.faults.obstacles],
            key=lambda event: event[0],
        )
        self._unplug_done = False
        self._replug_at: float | None = None

    # -- the pty ------------------------------------------------------------------------------------------
    @property
    def port(self) -> str:
        """The path a driver opens: the link if there is one, else the pty slave."""
        return str(self.link) if self.link else self.pty_path

    @property
    def plugged(self) -> bool:
        return self._master >= 0

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        self._master, self._slave = master, slave
        self.pty_path = os.ttyname(slave)
        self._parser = p.PacketParser()
        if self.link:
            tmp = self.link.with_name(self.link.name + ".new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.pty_path, tmp)
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        if self.link:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def line_baud(self) -> int | None:
        """The baud rate the client set on the pty: every speed termios names (``B19200``, ``B230400``, …
        ``B4000000``), and on Linux one set by number (``BOTHER``) too.

        None only when the speed cannot be read: no pty (unplugged: nothing is read then either), or a code
        this platform's termios does not name and no termios2 to ask. The servos then answer at any speed:
        silencing them all would make a bus the emulator cannot read look like one with no servos on it.
        """
        try:
            code = termios.tcgetattr(self._slave)[5]  # ospeed: the speed the client transmits at
            if code in _SPEEDS:
                return _SPEEDS[code]
            if _SPEED_IS_RATE:
                return int(code)
            if code == _BOTHER and _TCGETS2 is not None:
                words = array.array("I", [0] * 11)
                fcntl.ioctl(self._slave, _TCGETS2, words)
                return int(words[10])
        except (termios.error, OSError, ValueError):  # ValueError: no pty (unplugged)
            pass
        return None

    def unplug(self) -> None:
        """The adapter vanishes: the pty closes (open fds read EIO) and the link goes away."""
        with self.lock:
            if self.plugged:
                self._close_pty()
                self.injected["unplug"][0] += 1
        self._wake()

    def replug(self) -> None:
        """The adapter returns: a new pty, the link points at it; the servos kept their state."""
        with self.lock:
            if not self.plugged:
                self._open_pty()
        self._wake()

    # -- state for tests ----------------------------------------------------------------------------------
    def raise_alert(self, servo_id: int, bits: int = m.HW_OVERLOAD) -> None:
        with self.lock:
            servo = self.servos[servo_id]
            servo.advance(time.monotonic())
            servo.alert(bits)
            self.injected["hardware_error"][servo_id] += 1

    def block(self, servo_id: int, blocked: bool = True) -> None:
        """Block (or free) a servo's shaft: it cannot move and draws stall current towards its goal."""
        with self.lock:
            servo = self.servos[servo_id]
            servo.advance(time.monotonic())
            servo.blocked = blocked
            if blocked:
                self.injected["block"][servo_id] += 1

    def obstacle(self, servo_id: int, tick: float | None, press: float = 0.0) -> None:
        """Put an obstacle at Present Position ``tick`` of a servo (None: take it away): its shaft cannot pass
        it from the side it is on; pushed into it the servo draws what its position loop asks, and the
        obstacle presses back with ``press`` of the stall torque while the shaft touches it (the servo's
        docstring has the model)."""
        with self.lock:
            servo = self.servos[servo_id]
            servo.advance(time.monotonic())
            if tick is None:
                servo.obstacle, servo.contact = None, False
                return
            wall = float(tick) - servo.get(m.HOMING_OFFSET)
            servo.obstacle = (wall, 1.0 if servo.position <= wall else -1.0, float(press))
            self.injected["obstacle"][servo_id] += 1

    def set_temperature(self, servo_id: int, celsius: float) -> None:
        with self.lock:
            servo = self.servos[servo_id]
            servo.advance(time.monotonic())
            servo.temperature = float(celsius)
            servo.refresh(time.monotonic())
            self.injected["temp"][servo_id] += 1

    def set_position(self, servo_id: int, tick: float) -> None:
        """Move a servo by hand (as a user posing the puppet with torque off would)."""
        with self.lock:
            servo = self.servos[servo_id]
            servo.advance(time.monotonic())
            servo.position = float(tick) - servo.get(m.HOMING_OFFSET)

    def present(self, servo_id: int) -> int:
        return self.value(servo_id, m.PRESENT_POSITION)

    def torque(self, servo_id: int) -> bool:
        with self.lock:
            servo = self.servos[servo_id]
            servo.advance(time.monotonic())
            return servo.torque

    def value(self, servo_id: int, item: m.Field) -> int:
        """The servo's item now (present values refreshed first)."""
        with self.lock:
            servo = self.servos[servo_id]
            servo.refresh(time.monotonic())
            return servo.get(item)

    # -- serving ------------------------------------------------------------------------------------------
    def start(self) -> Emulator:
        self._open_pty()
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._serve, name="servo-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread:
            self._thread.join(timeout=5)
        with self.lock:
            self._close_pty()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def _scheduled(self, now: float) -> None:
        elapsed = now - self._started
        while self._pending and self._pending[0][0] <= elapsed:
            at, kind, servo_id, value = self._pending.pop(0)
            if servo_id not in self.servos:
                continue
            if kind == "alert":
                self.raise_alert(servo_id, int(value))  # type: ignore[call-overload]
            elif kind == "temp":
                self.set_temperature(servo_id, float(value))  # type: ignore[arg-type]
            elif kind == "block":
                self.block(servo_id)
                if value is not None:
                    self._pending.append((at + float(value), "unblock", servo_id, None))  # type: ignore[arg-type]
                    self._pending.sort(key=lambda event: event[0])
            elif kind == "unblock":
                self.block(servo_id, False)
            elif kind == "obstacle":
                wall, press = typing.cast(tuple[float, float], value)
                self.obstacle(servo_id, wall, press)
        if self.faults.unplug_at is not None and not self._unplug_done and elapsed >= self.faults.unplug_at:
            self._unplug_done = True
            self.unplug()
            self._replug_at = now + self.faults.unplug_for
        if self._replug_at is not None and now >= self._replug_at:
            self._replug_at = None
            self.replug()

    def _serve(self) -> None:
        """Serve until stopped: the bytes waiting on the pty first, then the servos' own time (watchdogs trip
        and heat builds without traffic too). In that order a servo hears every instruction already sent
        before its watchdog is checked: a thread of this process held up by a loaded machine must not trip
        a watchdog that a real servo, receiving the bytes as they came, would have kept fed."""
        while not self._stop.is_set():
            self._scheduled(time.monotonic())
            fds = [self._wake_r] + ([self._master] if self._master >= 0 else [])
            ready, _, _ = select.select(fds, [], [], 0.005)
            if self._wake_r in ready:
                os.read(self._wake_r, 4096)
            with self.lock:
                master = self._master
                if master >= 0 and master in ready:
                    try:
                        data = os.read(master, 4096)
                    except OSError:
                        data = b""
                    for packet in self._parser.feed(data):
                        self._handle(packet)
                        self._flush()
                now = time.monotonic()
                for servo in self.servos.values():
                    if servo.table[98] or servo.blocked or servo.obstacle is not None:
                        servo.advance(now, watch=True)

    def _flush(self) -> None:
        if self._out and self.wire_baud:
            time.sleep(p.wire_ms(self._wire_bytes + len(self._out), self.wire_baud) / 1000.0)
            self._wire_bytes = 0
        if self._out and self._master >= 0:
            with contextlib.suppress(OSError):
                os.write(self._master, bytes(self._out))
        self._out.clear()

    def _delay(self, servo: EmulatedServo) -> None:
        if self.return_delay and servo.table[9]:
            self._flush()
            time.sleep(servo.return_delay_s)

    def _send(
        self,
        servo: EmulatedServo,
        error: int,
        params: bytes = b"",
        packet: bytes | None = None,
        servo_id: int | None = None,
    ) -> None:
        """Queue one status reply (from ``servo_id``, default the servo's ID) after the servo's Return Delay
        Time, through the fault injector (replies to one instruction go out together, like back-to-back
        replies on a real bus)."""
        self._delay(servo)
        servo_id = servo.id if servo_id is None else servo_id
        if packet is None:
            packet = p.status(servo_id, error | servo.error_byte, params)
        roll = self.rng.random()
        faults = self.faults
        if roll >= faults.drop + faults.corrupt + faults.late:  # no fault (the usual case)
            self._out += packet
            return
        if roll < faults.drop:
            self.injected["drop"][servo_id] += 1
            return
        if roll < faults.drop + faults.corrupt:
            self.injected["corrupt"][servo_id] += 1
            packet = packet[:-1] + bytes((packet[-1] ^ 0x01,))
        else:
            self.injected["late"][servo_id] += 1
            self._flush()
            time.sleep(faults.late_ms / 1000.0)
        self._out.extend(packet)

    def _listening(self, now: float) -> list[EmulatedServo]:
        """The servos that hear the line (their Baud Rate is its speed), their Bus Watchdog fed by this
        instruction (it reached them now, or earlier: see :meth:`_serve`), then moved on to ``now``."""
        line = self.line_baud()
        heard = [s for s in self.servos.values() if line is None or s.baudrate == line]
        for servo in heard:
            servo.last_packet = now
            servo.advance(now)
        return heard

    def _handle(self, packet: p.Packet) -> None:
        if not packet.crc_ok:
            self.crc_errors += 1
            return  # a servo drops an instruction with a bad CRC
        if self.faults.lose and packet.instruction != p.STATUS and self.rng.random() < self.faults.lose:
            self.injected["lose"][packet.id] += 1
            return  # lost on the line: what the servos hear has a bad CRC (the RNG is not drawn without the fault)
        if not packet.stuffing_ok:
            self.protocol_errors += 1
            return  # an unstuffed FF FF FD inside parameters: a real servo loses the frame
        if packet.instruction == p.STATUS:
            return
        self.instructions[packet.instruction] += 1
        self._wire_bytes += 10 + len(packet.params)
        now = time.monotonic()
        servos = self._listening(now)  # every instruction packet feeds the Bus Watchdog
        inst, params, broadcast = packet.instruction, packet.params, packet.id == p.BROADCAST_ID
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE, p.BULK_READ, p.FAST_BULK_READ, p.BULK_WRITE):
            if broadcast:
                self._group(inst, params, {s.id: s for s in sorted(servos, key=lambda s: s.id)}, now)
            return
        if broadcast:
            targets = sorted(servos, key=lambda s: s.id)
        else:
            targets = [s for s in servos if s.id == packet.id]
            silent = [s for s in servos if s.table[12] == packet.id and s.id != packet.id]
            for servo in silent:  # Secondary ID: act, do not answer
                self._instruction(servo, inst, params, now, reply=False, broadcast=False)
        for servo in targets:
            self._instruction(servo, inst, params, now, reply=not broadcast or inst == p.PING, broadcast=broadcast)

    def _answers(self, servo: EmulatedServo, inst: int) -> bool:
        level = servo.status_return_level
        return inst == p.PING or level >= 2 or (level == 1 and inst in _READS)

    def _instruction(
        self, servo: EmulatedServo, inst: int, params: bytes, now: float, *, reply: bool, broadcast: bool
    ) -> None:
        reply = reply and self._answers(servo, inst)
        ident = servo.id  # the reply comes from the id the packet was addressed to, even after an ID write
        error, data = 0, b""
        after = None  # what happens once the reply is out (reboot, reset)
        if inst == p.PING:
            data = p.u16(servo.model.model_number) + bytes((servo.table[6],))
        elif inst == p.READ:
            if len(params) != 4:
                error = p.ERR_DATA_LENGTH
            else:
                error, data = servo.read(params[0] | params[1] << 8, params[2] | params[3] << 8, now)
        elif inst == p.WRITE:
            error = (
                p.ERR_DATA_LENGTH
                if len(params) < 3
                else self._write(servo, params[0] | params[1] << 8, params[2:], now)
            )
        elif inst == p.REG_WRITE:
            if len(params) < 3:
                error = p.ERR_DATA_LENGTH
            else:
                address = params[0] | params[1] << 8
                error = servo.check(address, bytes(params[2:]))
                if not error:
                    servo.registered = (address, bytes(params[2:]))
                    servo.table[69] = 1
        elif inst == p.ACTION:
            if servo.registered is None:
                error = p.ERR_INSTRUCTION
            else:
                (address, data_), servo.registered = servo.registered, None
                servo.table[69] = 0
                error = self._write(servo, address, data_, now)
            reply = reply and not broadcast
        elif inst == p.FACTORY_RESET:
            option = params[0] if len(params) == 1 else -1
            if option not in (0xFF, 0x01, 0x02):
                error = p.ERR_DATA_RANGE
            elif not (broadcast and option == 0xFF):  # a broadcast reset-all is not carried out

                def after() -> None:
                    servo.factory_reset(option)
                    servo.power_on(now)
        elif inst == p.REBOOT:

            def after() -> None:
                servo.power_on(now)
        elif inst == p.CLEAR:
            if len(params) == 5 and params[0] == 0x01 and params[1:] == _CLEAR_MAGIC:
                error = servo.clear_multi_turn(now)
            else:
                error = p.ERR_DATA_RANGE
        elif inst == p.CONTROL_TABLE_BACKUP:
            error = self._backup(servo, params, now)
        else:
            error = p.ERR_INSTRUCTION
        if reply:
            self._send(servo, error, data, servo_id=ident)
        if after is not None:
            self._flush()
            after()

    def _backup(self, servo: EmulatedServo, params: bytes, now: float) -> int:
        """Control Table Backup ("CTRL"): 0x01 stores the table, 0x02 restores its EEPROM area and reboots;
        with torque on Access Error, a restore without a backup Result Fail."""
        if len(params) != 5 or params[1:] != _BACKUP_MAGIC or params[0] not in (0x01, 0x02):
            return p.ERR_DATA_RANGE
        if servo.torque:
            return p.ERR_ACCESS
        if params[0] == 0x01:
            servo.backup = bytes(servo.table)
            if 147 in servo.spec.by_address:
                servo.table[147] = 1
            return 0
        if servo.backup is None:
            return p.ERR_RESULT_FAIL
        servo.table[:64] = servo.backup[:64]  # the EEPROM area comes back; RAM as after a reboot
        servo.power_on(now)
        return 0

    def _group(self, inst: int, params: bytes, servos: dict[int, EmulatedServo], now: float) -> None:
        """Sync/Bulk Read and Write, and their fast reads (broadcast only)."""
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE):
            if len(params) < 4:
                return
            address, size = params[0] | params[1] << 8, params[2] | params[3] << 8
            body = params[4:]
            if inst == p.SYNC_WRITE:
                for k in range(0, len(body) - size, size + 1):
                    addressee = servos.get(body[k])
                    if addressee is not None:
                        self._write(addressee, address, body[k + 1 : k + 1 + size], now)
                return
            requests = [(servo_id, address, size) for servo_id in body]
        elif inst == p.BULK_WRITE:
            k = 0
            while k + 5 <= len(params):
                servo_id, address = params[k], params[k + 1] | params[k + 2] << 8
                size = params[k + 3] | params[k + 4] << 8
                addressee = servos.get(servo_id)
                if addressee is not None:
                    self._write(addressee, address, params[k + 5 : k + 5 + size], now)
                k += 5 + size
            return
        else:
            requests = [
                (params[k], params[k + 1] | params[k + 2] << 8, params[k + 3] | params[k + 4] << 8)
                for k in range(0, len(params) - 4, 5)
            ]
        replies = []
        for servo_id, address, size in requests:
            addressee = servos.get(servo_id)
            if addressee is not None and addressee.status_return_level >= 1:
                error, data = addressee.read(address, size, now)
                replies.append((addressee, error, data))
        if inst in (p.SYNC_READ, p.BULK_READ):
            for addressee, error, data in replies:
                self._send(addressee, error, data)
            return
        self._fast_reply(replies)

    def _fast_reply(self, replies: list[tuple[EmulatedServo, int, bytes]]) -> None:
        """One status packet from 0xFE carrying ``error, id, data, CRC`` per servo (see the docstring)."""
        if not replies:
            return
        length = 1 + sum(4 + len(data) for _, _, data in replies)  # instruction, then error+id+data+CRC each
        packet = bytearray(p.HEADER + bytes((p.BROADCAST_ID, length & 0xFF, length >> 8, p.STATUS)))
        for addressee, error, data in replies:
            packet += bytes((error | addressee.error_byte, addressee.id)) + data
            crc = p.crc16(packet)  # the running CRC; the last one is the packet's
            packet += bytes((crc & 0xFF, crc >> 8))
        self._send(replies[0][0], 0, packet=bytes(packet))

    def _write(self, servo: EmulatedServo, address: int, data: bytes, now: float) -> int:
        error, outcome = servo.write(address, bytes(data), now)
        end = address + len(data)
        if address <= m.GOAL_POSITION.address and end >= m.GOAL_POSITION.address + 4:
            offset = m.GOAL_POSITION.address - address
            self.goal_log.append((now, servo.id, p.signed32(data[offset : offset + 4]), outcome))
        if address <= m.TORQUE_ENABLE.address < end and outcome == "applied":
            self.torque_log.append((now, servo.id, bool(data[m.TORQUE_ENABLE.address - address])))
        return error
