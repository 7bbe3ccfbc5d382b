"""Dynamixel Protocol 2.0 packets: the one home of the wire format (driver and emulator both use it).

Constants (instructions, error numbers), CRC-16, byte stuffing, little-endian encoders, packet builders,
and one packet finder (:func:`find_packet`) with the acceptance rules of the SDK's ``rxPacket``, used by
the emulator's :class:`PacketParser` (instruction packets) and the driver's bulk status reader.

A packet is ``FF FF FD 00 | ID | LEN_L LEN_H | INST | body… | CRC_L CRC_H`` where LEN counts the
instruction byte, the (stuffed) body and the two CRC bytes. A status packet's instruction is 0x55 and its
body starts with the error byte. Inside the body every ``FF FF FD`` is sent as ``FF FF FD FD`` (byte
stuffing) so that a header can only appear at a packet's start; the CRC covers the stuffed bytes.
The one exception: the single status packet of a Fast Sync/Bulk Read is not stuffed (the e-Manual).

CRC-16 (ROBOTIS): polynomial x¹⁶ + x¹⁵ + x² + 1 (0x8005), initial value 0, no reflection, no final xor,
computed over every byte from the first header byte to the last body byte.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC

MAX_LENGTH = 1024  # the SDK's RXPACKET_MAX_LEN: a longer LEN field is not a packet

PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
CLEAR = 0x10
CONTROL_TABLE_BACKUP = 0x20
STATUS = 0x55
SYNC_READ = 0x82
SYNC_WRITE = 0x83
FAST_SYNC_READ = 0x8A
BULK_READ = 0x92
BULK_WRITE = 0x93
FAST_BULK_READ = 0x9A

# packet field offsets (the body starts at INSTRUCTION; a status body's first byte is the error)
PKT_ID, PKT_LENGTH, PKT_INSTRUCTION, PKT_ERROR, PKT_DATA = 4, 5, 7, 8, 9
MIN_STATUS = 11  # header, id, length, 0x55, error, CRC

# status error byte: bit 7 is the hardware alert, the low 7 bits an error number
ERR_ALERT = 0x80
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16 of ``data`` (see the module docstring); ``crc`` continues a running value."""
    table = _CRC_TABLE  # a local: the loop is the emulator's hottest
    for byte in data:
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
    return crc


_PREFIX_CRC: dict[bytes, int] = {}


def packet_crc(packet: bytes | bytearray) -> int:
    """``crc16(packet)`` for a packet without its CRC bytes: the CRC of its first 8 bytes (header, id,
    length, instruction), which repeat from cycle to cycle, is remembered (for up to 4096 distinct ones)."""
    head = bytes(packet[:8])
    state = _PREFIX_CRC.get(head)
    if state is None:
        state = crc16(head)
        if len(_PREFIX_CRC) < 4096:  # garbage on the wire must not grow it without bound
            _PREFIX_CRC[head] = state
    return crc16(packet[8:], state)


MARK = b"\xff\xff\xfd"  # a header without its reserved byte; FF FF FD FD inside a body is stuffing


def stuff(body: bytes) -> bytes:
    """Insert an ``FD`` after every ``FF FF FD`` of ``body`` (instruction, parameters).

    Occurrences of ``FF FF FD`` cannot overlap and an inserted ``FD`` cannot start a new one, so one
    replace does it."""
    return bytes(body).replace(MARK, b"\xff\xff\xfd\xfd")


def unstuff(body: bytes) -> bytes:
    """Drop the ``FD`` that follows every ``FF FF FD`` (the inverse of :func:`stuff`)."""
    return bytes(body).replace(b"\xff\xff\xfd\xfd", MARK)


def frame(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A whole packet: header, id, length, stuffed ``instruction + params``, CRC."""
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    packet = HEADER + bytes([servo_id, length & 0xFF, length >> 8]) + body
    crc = packet_crc(packet)
    return packet + bytes([crc & 0xFF, crc >> 8])


def status(servo_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet (instruction 0x55) carrying ``error`` and ``params``."""
    body = bytes((error,)) + params
    if MARK in body:
        return frame(servo_id, STATUS, body)
    length = len(body) + 3
    packet = HEADER + bytes((servo_id, length & 0xFF, length >> 8, STATUS)) + body
    crc = packet_crc(packet)
    return packet + bytes((crc & 0xFF, crc >> 8))


@dataclass(frozen=True)
class Packet:
    """One decoded packet; ``params`` are unstuffed and exclude the error byte of a status packet."""

    id: int
    instruction: int
    params: bytes
    error: int = 0
    crc_ok: bool = True
    stuffing_ok: bool = True  # False: an FF FF FD in the body was sent without its stuffed FD


def find_packet(buffer: bytearray, *, status: bool) -> int:
    """Drop the bytes of ``buffer`` before the first acceptable packet start; 0 when a whole packet starts
    the buffer, else how many more bytes are needed at least.

    Accepted as the SDK's ``rxPacket`` does: ``FF FF FD`` then reserved 0 (so ``FF FF FD FD``, stuffing, is
    never a header), LEN ≤ :data:`MAX_LENGTH`; a status packet (``status=True``) also needs id ≤ 0xFC,
    instruction 0x55 and at least :data:`MIN_STATUS` bytes, an instruction packet LEN ≥ 3. Anything else
    drops one byte and the search goes on.
    """
    minimum = MIN_STATUS if status else 10
    while True:
        start = buffer.find(HEADER)
        if start < 0:
            del buffer[: max(0, len(buffer) - 3)]  # keep what may be the start of a header
            return minimum - len(buffer)
        del buffer[:start]
        if len(buffer) < (minimum if status else 8):
            return (minimum if status else 8) - len(buffer)
        length = buffer[5] | buffer[6] << 8
        if length > MAX_LENGTH or (
            (buffer[4] > MAX_ID or buffer[7] != STATUS) if status else (length < 3 or buffer[4] > BROADCAST_ID)
        ):
            del buffer[0]
            continue
        return max(0, 7 + length - len(buffer))


def take_packet(buffer: bytearray) -> bytes:
    """Cut the whole packet that starts ``buffer`` (:func:`find_packet` returned 0) off it."""
    total = 7 + (buffer[PKT_LENGTH] | buffer[PKT_LENGTH + 1] << 8)
    raw = bytes(buffer[:total])
    del buffer[:total]
    return raw


def crc_ok(raw: bytes | bytearray) -> bool:
    """Whether the CRC that ends the whole packet ``raw`` is the CRC of the rest."""
    return packet_crc(raw[:-2]) == raw[-2] | raw[-1] << 8


class PacketParser:
    """Incremental decoder of a byte stream into packets (bytes before a header are skipped).

    ``feed(data)`` returns the complete packets found so far; a packet with a bad CRC comes back with
    ``crc_ok=False`` (its bytes are consumed, framing continues after it).
    """

    def __init__(self) -> None:
        self.buffer = bytearray()

    def feed(self, data: bytes) -> list[Packet]:
        buffer = self.buffer
        buffer.extend(data)
        packets: list[Packet] = []
        while buffer and find_packet(buffer, status=False) == 0:
            packets.append(decode(take_packet(buffer)))
        return packets


def decode(raw: bytes) -> Packet:
    """The :class:`Packet` of one whole packet ``raw`` (CRC and stuffing checked, not required)."""
    good = crc_ok(raw)
    stuffed = raw[7:-2]
    if MARK in stuffed:
        body = unstuff(stuffed)
        stuffing_ok = stuff(body) == stuffed
    else:
        body, stuffing_ok = stuffed, True
    instruction, params = body[0], body[1:]
    if instruction == STATUS and params:
        return Packet(raw[4], instruction, params[1:], params[0], good, stuffing_ok)
    return Packet(raw[4], instruction, params, 0, good, stuffing_ok)


def encode(value: int, size: int) -> bytes:
    """Little-endian ``size`` bytes of ``value`` (negative values in two's complement)."""
    return int(value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")


def decode_value(data: bytes | bytearray | list[int], size: int, signed: bool = False) -> int:
    """The little-endian integer of the first ``size`` bytes of ``data``."""
    return int.from_bytes(bytes(data[:size]), "little", signed=signed)


def u16(value: int) -> bytes:
    return int(value & 0xFFFF).to_bytes(2, "little")


def u32(value: int) -> bytes:
    """Little-endian 4 bytes of ``value`` (negative values in two's complement)."""
    return int(value & 0xFFFFFFFF).to_bytes(4, "little")


def signed32(data: bytes | bytearray | list[int]) -> int:
    value = int.from_bytes(bytes(data[:4]), "little")
    return value - (1 << 32) if value & 0x80000000 else value


def sync_write_packet(address: int, size: int, values: dict[int, int]) -> bytes:
    """SYNC_WRITE of ``size``-byte ``values`` (id → value) at ``address``, broadcast."""
    params = bytearray(u16(address) + u16(size))
    for servo_id, value in values.items():
        params.append(servo_id)
        params.extend(encode(value, size))
    return frame(BROADCAST_ID, SYNC_WRITE, bytes(params))


def sync_read_packet(address: int, size: int, ids: list[int]) -> bytes:
    """SYNC_READ of ``size`` bytes at ``address`` from ``ids`` (replies come in this order)."""
    return frame(BROADCAST_ID, SYNC_READ, u16(address) + u16(size) + bytes(ids))


def mirror_cycle_bytes(ids: list[int]) -> int:
    """Bytes on the wire in one mirror cycle of ``ids``: a sync write of 4-byte goals, a sync read request of
    4-byte present positions and one status reply of 4 bytes from each id (280 for 12 servos, 448 for 20)."""
    values = {i: 0 for i in ids}
    return (
        len(sync_write_packet(0, 4, values)) + len(sync_read_packet(0, 4, ids)) + len(ids) * len(status(1, 0, u32(0)))
    )


def wire_ms(num_bytes: int, baudrate: int) -> float:
    """Time ``num_bytes`` take on a UART at ``baudrate`` (8N1: 10 bits a byte), in milliseconds."""
    return num_bytes * 10.0 * 1000.0 / baudrate
