"""Instruction packets → what the servos do and the status packets they answer (the e-Manual's Protocol 2.0).

Instructions: Ping (also broadcast: every servo in id order), Read, Write, Reg Write and Action, Factory
Reset (0xFF all, 0x01 all but ID, 0x02 all but ID and baud; a broadcast 0xFF is ignored), Reboot (also
broadcast), Clear (0x01 multi-turn), Control Table Backup (0x01 store, 0x02 restore; "CTRL"), Sync
Read/Write, Fast Sync Read, Bulk Read/Write and Fast Bulk Read. Unknown instructions answer Instruction
Error (0x02), as does Action without a Reg Write.

**Who answers.** Only the servos that hear the line (their Baud Rate is its speed) act. A servo answers
only to its ID; to its Secondary ID it acts without replying. Broadcast instructions other than Ping and
the group reads get no reply. Status Return Level 0 answers Ping only, 1 Ping and reads, 2 everything. A
reply comes from the id the packet was addressed to, even after it wrote the servo's ID; a reboot or reset
happens once its reply is out. Every status carries the servo's alert bit (Hardware Error Status set).

**Fast Sync/Bulk Read** replies are one status packet from id 0xFE: per servo ``error, id, data, CRC``
where that CRC is the running CRC of the packet so far, the packet's own CRC last, and, as the e-Manual's
Protocol 2.0 page says, *not* byte-stuffed (an ``FF FF FD`` in the data goes out as it is; the SDK's fast
reads do not unstuff either): the e-Manual's example to the byte.

Every Goal Position written is logged (``goal_log``), and every Torque Enable written (``torque_log``), so
that tests can check what a driver sent.
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Iterable
from typing import Protocol

from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.emulator.servo import EmulatedServo

_CLEAR_MAGIC = b"\x44\x58\x4c\x22"
_BACKUP_MAGIC = b"CTRL"
_READS = (p.READ, p.SYNC_READ, p.FAST_SYNC_READ, p.BULK_READ, p.FAST_BULK_READ)
_GROUP = (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE, p.BULK_READ, p.FAST_BULK_READ, p.BULK_WRITE)
_GOAL, _TORQUE = m.GOAL_POSITION.address, m.TORQUE_ENABLE.address


class Outbox(Protocol):
    """Where replies go: :meth:`reply` queues one (after ``servo``'s Return Delay Time), :meth:`flush`
    sends what is queued."""

    def reply(self, servo: EmulatedServo, packet: bytes, servo_id: int) -> None: ...

    def flush(self) -> None: ...


class Dispatcher:
    """Carries out instruction packets on ``servos`` (id → servo), answering into ``out``."""

    def __init__(self, servos: dict[int, EmulatedServo], out: Outbox, log_limit: int = 1_000_000) -> None:
        self.servos = servos
        self.out = out
        #: (time, id, tick, outcome) of every Goal Position written ("applied" or "rejected"),
        #: the newest ``log_limit`` of them
        self.goal_log: collections.deque[tuple[float, int, int, str]] = collections.deque(maxlen=log_limit)
        #: (time, id, torque on) of every Torque Enable written
        self.torque_log: collections.deque[tuple[float, int, bool]] = collections.deque(maxlen=log_limit)

    def handle(self, packet: p.Packet, now: float, line_baud: int | None) -> None:
        """Carry out one intact instruction packet that reached the bus at ``now`` on a line at ``line_baud``
        (None: unknown, every servo hears it)."""
        servos = self._listening(now, line_baud)  # every instruction packet feeds the Bus Watchdog
        inst, params, broadcast = packet.instruction, packet.params, packet.id == p.BROADCAST_ID
        if inst in _GROUP:
            if broadcast:
                self._group(inst, params, {s.id: s for s in _by_id(servos)}, now)
            return
        if broadcast:
            targets = _by_id(servos)
        else:
            targets = [s for s in servos if s.id == packet.id]
            secondary = m.SECONDARY_ID.address
            for servo in servos:  # Secondary ID: act, do not answer
                if servo.table[secondary] == packet.id and servo.id != packet.id:
                    self._instruction(servo, inst, params, now, reply=False, broadcast=False)
        for servo in targets:
            self._instruction(servo, inst, params, now, reply=not broadcast or inst == p.PING, broadcast=broadcast)

    def _listening(self, now: float, line_baud: int | None) -> list[EmulatedServo]:
        """The servos that hear the line, their Bus Watchdog fed by this instruction (it reached them now, or
        earlier: see :meth:`~kinrig.servo.emulator.bus.Emulator._serve`), then moved on to ``now``."""
        heard = [s for s in self.servos.values() if line_baud is None or s.baudrate == line_baud]
        for servo in heard:
            servo.last_packet = now
            servo.advance(now)
        return heard

    @staticmethod
    def _answers(servo: EmulatedServo, inst: int) -> bool:
        level = servo.status_return_level
        return inst == p.PING or level >= 2 or (level == 1 and inst in _READS)

    def _instruction(
        self, servo: EmulatedServo, inst: int, params: bytes, now: float, *, reply: bool, broadcast: bool
    ) -> None:
        reply = reply and self._answers(servo, inst)
        ident = servo.id  # the reply comes from the id the packet was addressed to, even after an ID write
        error, data = 0, b""
        after: Callable[[], None] | None = None  # what happens once the reply is out (reboot, reset)
        if inst == p.PING:
            data = p.u16(servo.model.model_number) + bytes((servo.table[m.FIRMWARE_VERSION.address],))
        elif inst == p.READ:
            if len(params) != 4:
                error = p.ERR_DATA_LENGTH
            else:
                error, data = servo.read(params[0] | params[1] << 8, params[2] | params[3] << 8, now)
        elif inst == p.WRITE:
            error = p.ERR_DATA_LENGTH if len(params) < 3 else self._write(servo, _u16(params), params[2:], now)
        elif inst == p.REG_WRITE:
            error = p.ERR_DATA_LENGTH if len(params) < 3 else servo.register(_u16(params), bytes(params[2:]))
        elif inst == p.ACTION:
            registered = servo.take_registered()
            error = p.ERR_INSTRUCTION if registered is None else self._write(servo, *registered, now)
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
            self.out.reply(servo, p.status(ident, error | servo.error_byte, data), ident)
        if after is not None:
            self.out.flush()
            after()

    @staticmethod
    def _backup(servo: EmulatedServo, params: bytes, now: float) -> int:
        """Control Table Backup ("CTRL"): 0x01 stores the table, 0x02 restores its EEPROM area and reboots;
        with torque on Access Error, a restore without a backup Result Fail."""
        if len(params) != 5 or params[1:] != _BACKUP_MAGIC or params[0] not in (0x01, 0x02):
            return p.ERR_DATA_RANGE
        if servo.torque:
            return p.ERR_ACCESS
        if params[0] == 0x01:
            servo.store_backup()
            return 0
        if servo.backup is None:
            return p.ERR_RESULT_FAIL
        servo.restore_backup()
        servo.power_on(now)  # RAM as after a reboot
        return 0

    def _group(self, inst: int, params: bytes, servos: dict[int, EmulatedServo], now: float) -> None:
        """Sync/Bulk Read and Write, and their fast reads (broadcast only)."""
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE):
            if len(params) < 4:
                return
            address, size = _u16(params), params[2] | params[3] << 8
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
                ident = addressee.id
                self.out.reply(addressee, p.status(ident, error | addressee.error_byte, data), ident)
            return
        self._fast_reply(replies)

    def _fast_reply(self, replies: list[tuple[EmulatedServo, int, bytes]]) -> None:
        """One status packet from 0xFE carrying ``error, id, data, CRC`` per servo (module docstring)."""
        if not replies:
            return
        length = 1 + sum(4 + len(data) for _, _, data in replies)  # instruction, then error+id+data+CRC each
        packet = bytearray(p.HEADER + bytes((p.BROADCAST_ID, length & 0xFF, length >> 8, p.STATUS)))
        for addressee, error, data in replies:
            packet += bytes((error | addressee.error_byte, addressee.id)) + data
            crc = p.crc16(packet)  # the running CRC; the last one is the packet's
            packet += bytes((crc & 0xFF, crc >> 8))
        first = replies[0][0]
        self.out.reply(first, bytes(packet), first.id)

    def _write(self, servo: EmulatedServo, address: int, data: bytes, now: float) -> int:
        """A write, logged (Goal Position, Torque Enable); its error number."""
        error, outcome = servo.write(address, bytes(data), now)
        end = address + len(data)
        if address <= _GOAL and end >= _GOAL + 4:
            offset = _GOAL - address
            self.goal_log.append((now, servo.id, p.signed32(data[offset : offset + 4]), outcome))
        if address <= _TORQUE < end and outcome == "applied":
            self.torque_log.append((now, servo.id, bool(data[_TORQUE - address])))
        return error


def _u16(params: bytes) -> int:
    """The little-endian address that starts ``params``."""
    return params[0] | params[1] << 8


def _by_id(servos: Iterable[EmulatedServo]) -> list[EmulatedServo]:
    return sorted(servos, key=lambda s: s.id)
