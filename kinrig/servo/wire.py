"""The SDK's port and packet handler as the driver uses them, and the reader of a sync read's replies.

:mod:`kinrig.servo.driver`'s docstring says why each piece is here. What these classes replace in the SDK is
built from :mod:`kinrig.servo.protocol` (CRC-16, byte stuffing, the packet finder): the wire format has one
home, shared with the emulator.
"""

from __future__ import annotations

import os
import select
from collections.abc import Callable
from typing import Any

import dynamixel_sdk as sdk
import serial
from dynamixel_sdk import robotis_def as rd

from kinrig.servo import protocol as p

SDK_LATENCY_MS = 16.0  # the SDK's LATENCY_TIMER (the FTDI default)


class BusPort(sdk.PortHandler):
    """The SDK's PortHandler with a per-port latency and a blocking wait for bytes instead of a busy poll.

    Timeout of a reply of N bytes: N · 10/baud + 2 · latency_ms + 2 ms (the SDK's formula, this port's
    latency). ``wait_s`` is the longest one ``select`` sleeps before the SDK's loop looks at its timeout
    again; 0 keeps the SDK's spin (the benchmark compares the two).
    """

    def __init__(self, port_name: str, latency_ms: float = SDK_LATENCY_MS, wait_s: float = 0.002) -> None:
        super().__init__(port_name)
        self.latency_ms = latency_ms
        self.wait_s = wait_s

    #: called with the id of every whole status packet that :meth:`clearPort` drops: a reply that came after
    #: its timeout (the Driver counts a ``late`` fault)
    on_late: Callable[[int], None] | None = None

    def clearPort(self) -> None:  # the SDK's name
        """Drop what is waiting (as the SDK does, before each request and after a fault), first telling
        :attr:`on_late` about each intact status packet in it."""
        if self.on_late is not None and self.ser is not None and self.ser.in_waiting:
            pending = bytearray(os.read(self.ser.fd, self.ser.in_waiting))
            while pending and p.find_packet(pending, status=True) == 0:
                packet = p.take_packet(pending)
                if p.crc_ok(packet):
                    self.on_late(packet[p.PKT_ID])
        super().clearPort()

    def setPacketTimeout(self, packet_length: int) -> None:  # the SDK's name
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * self.latency_ms + 2.0

    def writePort(self, packet: bytes | bytearray | list[int]) -> int:  # the SDK's name
        """``os.write`` to the port's fd (pyserial's ``write`` first waits in ``select()`` for room, for every
        packet); a full output buffer still waits for room."""
        data = memoryview(packet if isinstance(packet, (bytes, bytearray)) else bytes(packet))
        fd = self.ser.fd
        written = 0
        while written < len(data):
            try:
                written += os.write(fd, data[written:])
            except BlockingIOError:
                select.select([], [fd], [], 0.01)
        return written

    def readPort(self, length: int) -> bytes:  # the SDK's name
        # select() sleeps without the GIL until bytes arrive (or wait_s, or the packet timeout, passes);
        # the SDK's loop then looks at its timeout as before
        wait = 0.0
        if self.wait_s > 0:
            wait = min(self.wait_s, max(0.0, (self.packet_timeout - self.getTimeSinceStart()) / 1000.0))
        fd = self.ser.fd
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            return b""
        data = os.read(fd, length)
        if not data:  # readable but empty: the device is gone (what pyserial reports, too)
            raise serial.SerialException(f"{self.port_name}: device disconnected")
        return data


class StuffedPacketHandler(sdk.Protocol2PacketHandler):
    """The SDK's Protocol 2.0 handler with :mod:`kinrig.servo.protocol`'s CRC and stuffing.

    ``addStuffing`` stuffs the caller's packet in place (``txPacket`` drops what it returns);
    ``addStuffing`` and ``removeStuffing`` return at once when there is nothing to (un)stuff, the common
    case (the SDK's copy each packet into a 1 KiB list), and ``updateCRC`` uses the table built once (the
    SDK builds its own on every call)."""

    def updateCRC(self, crc_accum: int, data_blk_ptr: Any, data_blk_size: int) -> int:  # the SDK's name
        data = bytes(data_blk_ptr[:data_blk_size])
        return p.packet_crc(data) if crc_accum == 0 else p.crc16(data, crc_accum)

    def addStuffing(self, packet: list[int]) -> list[int]:  # the SDK's name
        body_end = p.PKT_INSTRUCTION + _length(packet) - 2  # the CRC's two bytes follow the body
        body = bytes(packet[p.PKT_INSTRUCTION : body_end])
        if p.MARK not in body:
            return packet
        stuffed = p.stuff(body)
        packet[p.PKT_INSTRUCTION :] = [*stuffed, 0, 0]  # the CRC, which txPacket fills in
        _set_length(packet, len(stuffed) + 2)
        return packet

    def removeStuffing(self, packet: list[int]) -> list[int]:  # the SDK's name
        body_end = p.PKT_INSTRUCTION + _length(packet) - 2
        body = bytes(packet[p.PKT_INSTRUCTION : body_end])
        if p.MARK + b"\xfd" not in body:
            return packet
        unstuffed = p.unstuff(body)
        packet = [*packet[: p.PKT_INSTRUCTION], *unstuffed, *packet[body_end : body_end + 2]]
        _set_length(packet, len(unstuffed) + 2)
        return packet


def _length(packet: list[int] | bytes) -> int:
    """A packet's LEN field."""
    return packet[p.PKT_LENGTH] | packet[p.PKT_LENGTH + 1] << 8


def _set_length(packet: list[int], length: int) -> None:
    packet[p.PKT_LENGTH], packet[p.PKT_LENGTH + 1] = length & 0xFF, length >> 8


class ReplyReader:
    """The status replies of one SYNC_READ, read in bulk: ``next(port)`` returns what the SDK's
    ``rxPacket(port, False)`` would (packet, result), one reply at a time, but waits for and reads all the
    bytes still expected in one ``readPort``; packets are found by :func:`kinrig.servo.protocol.find_packet`
    (the SDK's acceptance rules), their CRC checked (COMM_RX_CORRUPT), their stuffing removed by ``ph``.
    At the packet timeout: COMM_RX_TIMEOUT with no bytes pending, else COMM_RX_CORRUPT with the partial
    packet (as the SDK).
    """

    def __init__(self, ph: sdk.Protocol2PacketHandler, expected: int) -> None:
        self.ph = ph
        self.expected = expected  # bytes of the replies not yet received (unstuffed estimate)
        self.buffer = bytearray()

    def next(self, port: BusPort) -> tuple[list[int] | bytes, int]:
        buffer = self.buffer
        while True:
            need = p.find_packet(buffer, status=True)
            if need == 0:
                break
            data = port.readPort(max(need, self.expected - len(buffer)))
            if data:
                buffer.extend(data)
            elif port.isPacketTimeout():
                packet = bytes(buffer)
                buffer.clear()
                port.is_using = False
                return packet, rd.COMM_RX_CORRUPT if packet else rd.COMM_RX_TIMEOUT
        raw = p.take_packet(buffer)
        self.expected = max(0, self.expected - len(raw))
        port.is_using = False
        if not p.crc_ok(raw):
            return raw, rd.COMM_RX_CORRUPT
        if p.MARK + b"\xfd" in raw[p.PKT_LENGTH :]:
            return self.ph.removeStuffing(list(raw)), rd.COMM_SUCCESS
        return raw, rd.COMM_SUCCESS
