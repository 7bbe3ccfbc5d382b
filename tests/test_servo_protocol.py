"""Protocol 2.0 framing, CRC-16 and byte stuffing, checked against the real dynamixel_sdk."""

from __future__ import annotations

from dynamixel_sdk import Protocol2PacketHandler
from hypothesis import given
from hypothesis import strategies as st

from kinrig.servo import protocol as p

# bytes rich in FF and FD so that FF FF FD sequences actually occur
wire_bytes = st.lists(st.sampled_from([0x00, 0x01, 0xFD, 0xFF, 0x55, 0x7F]), max_size=60).map(bytes)


@given(st.binary(max_size=200))
def test_crc16_matches_the_sdk(data: bytes) -> None:
    assert p.crc16(data) == Protocol2PacketHandler().updateCRC(0, list(data), len(data))


def test_crc16_known_value() -> None:
    # the ROBOTIS e-manual's PING example: FF FF FD 00 01 03 00 01 → CRC 0x4E19 (sent 19 4E)
    assert p.crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19
    assert p.frame(1, p.PING) == bytes.fromhex("FFFFFD0001030001194E")


@given(wire_bytes)
def test_stuffing_round_trips_and_leaves_no_header(body: bytes) -> None:
    stuffed = p.stuff(body)
    assert p.unstuff(stuffed) == body
    # after stuffing, every FF FF FD is followed by FD: no false header inside a packet
    for i in range(len(stuffed) - 2):
        if stuffed[i : i + 3] == b"\xff\xff\xfd":
            assert i + 3 < len(stuffed) and stuffed[i + 3] == 0xFD


@given(wire_bytes)
def test_stuffing_matches_the_sdk(params: bytes) -> None:
    handler = Protocol2PacketHandler()
    body = bytes([p.WRITE]) + params
    packet = [0xFF, 0xFF, 0xFD, 0x00, 1, (len(body) + 2) & 0xFF, (len(body) + 2) >> 8, *body, 0, 0]
    # the SDK's addStuffing returns the stuffed packet (txPacket then ignores it: the bug we work around)
    stuffed = handler.addStuffing(packet)
    length = stuffed[5] | stuffed[6] << 8
    assert bytes(stuffed[7 : 7 + length - 2]) == p.stuff(body)


@given(st.integers(0, 252), st.sampled_from([p.PING, p.READ, p.WRITE, p.SYNC_WRITE]), wire_bytes, st.data())
def test_parser_reassembles_packets_from_any_chunking(servo_id: int, inst: int, params: bytes, data: st.DataObject):
    stream = b"\x00\x13" + p.frame(servo_id, inst, params) + p.status(servo_id, 0x80, params)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    parser = p.PacketParser()
    packets = []
    for start, end in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        packets += parser.feed(stream[start:end])
    assert [(q.id, q.instruction, q.params, q.error, q.crc_ok, q.stuffing_ok) for q in packets] == [
        (servo_id, inst, params, 0, True, True),
        (servo_id, p.STATUS, params, 0x80, True, True),
    ]


def test_parser_flags_bad_crc_and_missing_stuffing() -> None:
    good = bytearray(p.frame(3, p.WRITE, b"\x14\x00\xff\xff\xfd\xff"))
    bad_crc = bytes(good[:-1]) + bytes([good[-1] ^ 1])
    (packet,) = p.PacketParser().feed(bad_crc)
    assert not packet.crc_ok
    # the same parameters sent without stuffing (what the SDK's txPacket does): CRC fine, stuffing wrong
    body = bytes([p.WRITE]) + b"\x14\x00\xff\xff\xfd\xff"
    raw = p.HEADER + bytes([3, len(body) + 2, 0]) + body
    crc = p.crc16(raw)
    (packet,) = p.PacketParser().feed(raw + bytes([crc & 0xFF, crc >> 8]))
    assert packet.crc_ok and not packet.stuffing_ok


def test_wire_sizes_of_a_12_servo_cycle() -> None:
    ids = list(range(1, 13))
    write = p.sync_write_packet(116, 4, {i: 2048 for i in ids})
    request = p.sync_read_packet(132, 4, ids)
    reply = p.status(1, 0, p.u32(2048))
    assert (len(write), len(request), len(reply)) == (74, 26, 15)
    total = len(write) + len(request) + 12 * len(reply)
    assert total == 280
    assert abs(p.wire_ms(total, 1_000_000) - 2.8) < 1e-9
    assert abs(p.wire_ms(total, 4_000_000) - 0.7) < 1e-9


def test_signed_values() -> None:
    assert p.signed32(p.u32(-131073)) == -131073
    assert p.u32(-131073) == b"\xff\xff\xfd\xff"


@given(st.binary(max_size=40))
def test_packet_crc_is_the_crc_of_the_packet(head: bytes) -> None:
    packet = p.HEADER + head
    assert p.packet_crc(packet) == p.crc16(packet)
    assert p.packet_crc(packet) == p.packet_crc(bytearray(packet))  # the remembered head gives the same


class ScriptedPort:
    """A port whose bytes arrive in scripted chunks; ``None`` in the script is a moment with nothing to read
    at which the packet timeout passes (bytes after it are late replies)."""

    def __init__(self, script: list[bytes | None]) -> None:
        self.script = [c for c in script if c != b""]
        self.is_using = False

    def readPort(self, length: int) -> bytes:
        if not self.script or self.script[0] is None:
            return b""
        chunk = self.script[0]
        data, rest = chunk[:length], chunk[length:]
        if rest:
            self.script[0] = rest
        else:
            self.script.pop(0)
        return data

    def isPacketTimeout(self) -> bool:
        if not self.script:
            return True
        if self.script[0] is None:
            self.script.pop(0)
            return True
        return False


@st.composite
def replies(draw: st.DrawFn) -> list[bytes | None]:
    """Status replies (some with stuffed data), garbage, garbled bytes, cut into chunks with timeouts between."""
    stream = bytearray()
    for _ in range(draw(st.integers(0, 5))):
        kind = draw(st.sampled_from(["reply", "reply", "reply", "garbage", "instruction"]))
        if kind == "reply":
            stream += p.status(draw(st.integers(0, 252)), draw(st.sampled_from([0, 0x80, 7])), draw(wire_bytes))
        elif kind == "instruction":
            stream += p.frame(draw(st.integers(0, 254)), p.READ, draw(wire_bytes))
        else:
            stream += draw(wire_bytes)
    for _ in range(draw(st.integers(0, 2))):  # garbled: a byte flipped in flight
        if stream:
            at = draw(st.integers(0, len(stream) - 1))
            stream[at] ^= draw(st.integers(1, 255))
    cuts = sorted(draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    pieces = [bytes(stream[a:b]) for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    script: list[bytes | None] = []
    for piece in pieces:
        script.append(piece)
        if draw(st.booleans()):
            script.append(None)  # the reply timeout passes here: what follows is late
    return script


@given(st.data())
def test_reply_reader_answers_like_the_sdk_rx_packet(data: st.DataObject) -> None:
    """Split, merged, garbled and late replies: the driver's bulk reader returns, call after call, the
    results and packets the SDK's own rxPacket returns on the same bytes."""
    from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS

    from kinrig.servo.wire import ReplyReader

    script = data.draw(replies())
    handler = Protocol2PacketHandler()
    sdk_port, our_port = ScriptedPort(list(script)), ScriptedPort(list(script))
    reader = ReplyReader(handler, data.draw(st.integers(0, 200)))
    for _ in range(40):
        theirs, their_result = handler.rxPacket(sdk_port, False)
        ours, our_result = reader.next(our_port)  # type: ignore[arg-type]
        assert our_result == their_result
        if their_result == COMM_SUCCESS:
            assert list(ours) == list(theirs)
        if their_result == COMM_RX_TIMEOUT and not sdk_port.script:
            assert not our_port.script
            break


class CapturePort:
    """A port that keeps what is written (what the SDK's txPacket needs of one)."""

    def __init__(self) -> None:
        self.is_using = False
        self.sent = b""

    def clearPort(self) -> None:
        pass

    def writePort(self, packet: list[int]) -> int:
        self.sent += bytes(packet)
        return len(packet)


@given(st.integers(0, 252), wire_bytes)
def test_the_drivers_packets_are_the_protocols(servo_id: int, params: bytes) -> None:
    """The driver's packet handler sends protocol.frame's packet (stuffed: the SDK's txPacket alone would not)
    and unstuffs a reply to protocol.decode's body, LEN fixed (the SDK leaves stale bytes after it)."""
    from kinrig.servo.wire import StuffedPacketHandler

    handler, port = StuffedPacketHandler(), CapturePort()
    length = len(params) + 3  # instruction, parameters, CRC
    assert handler.txPacket(port, [0, 0, 0, 0, servo_id, length & 0xFF, length >> 8, p.WRITE, *params, 0, 0]) == 0
    assert port.sent == p.frame(servo_id, p.WRITE, params)
    reply = handler.removeStuffing(list(p.status(servo_id, 0x80, params)))
    assert reply[p.PKT_LENGTH] | reply[p.PKT_LENGTH + 1] << 8 == len(params) + 4
    assert bytes(reply[p.PKT_DATA : -2]) == params and len(reply) == 11 + len(params)


def test_a_mirror_cycle_on_the_wire() -> None:
    # 12 servos: a sync write of 4-byte goals is 74 bytes, its sync read request 26, each status reply 15
    assert p.mirror_cycle_bytes(list(range(1, 13))) == 74 + 26 + 12 * 15
    assert p.mirror_cycle_bytes(list(range(1, 21))) == (14 + 20 * 5) + (14 + 20) + 20 * 15
