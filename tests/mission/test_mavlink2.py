"""The fast codec of mission.mavlink2 against pymavlink: byte-identical frames, each parsing the
other's, the same verdicts on damaged bytes, signing both ways, and real UDP on loopback."""

from __future__ import annotations

import random
import socket
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.mavlink2 import FAST_MESSAGES, _parse_pymavlink, crc_mcrf4xx, crc_mcrf4xx_table, enable_signing, new_mavlink, pack, parse

KEY = bytes(range(32))
TIMESTAMP = 123_456_789_000  # a 2015-epoch signing time, ~39 years after 2015 in 10 us ticks

_RANGES = {"uint8_t": (0, 255), "uint16_t": (0, 65535), "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1)}


def _cls(name: str) -> Any:
    return mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]


def random_message(rng: random.Random, name: str) -> Any:
    """A message with random field values; often zeros, so MAVLink 2 truncation is exercised
    (an all-zero payload keeps one byte)."""
    cls = _cls(name)
    values: list[Any] = []
    for ftype in cls.fieldtypes:
        if rng.random() < 0.4:
            values.append(0.0 if ftype == "float" else 0)
        elif ftype == "float":
            values.append(rng.choice([rng.uniform(-1e6, 1e6), float("inf"), -0.0, 1e-40, float("nan")]))
        else:
            low, high = _RANGES[ftype]
            values.append(rng.randint(low, high))
    return cls(*values)


def plain_mavlink(system: int, component: int) -> mavlink.MAVLink:
    """pymavlink untouched: the reference."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.robust_parsing = True
    return mav


def fields(msg: Any) -> list[str]:
    """Field values as the wire carries them: floats rounded to float32 (a message built in
    Python holds float64), compared by repr because NaN != NaN."""
    out = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, float):
            value = struct.unpack("<f", struct.pack("<f", value))[0]
        out.append(repr(value))
    return out


def test_crc_table_matches_fastcrc_and_the_check_value() -> None:
    # CRC-16/MCRF4XX check value of "123456789" (reveng catalogue)
    assert crc_mcrf4xx_table(b"123456789") == 0x6F91 == crc_mcrf4xx(b"123456789")
    rng = random.Random(1)
    for _ in range(200):
        data = rng.randbytes(rng.randint(0, 300))
        assert crc_mcrf4xx_table(data) == crc_mcrf4xx(data)


@pytest.mark.parametrize("signed", [False, True])
def test_pack_is_byte_identical_to_pymavlink(signed: bool) -> None:
    rng = random.Random(2)
    for round_ in range(3000):
        name = FAST_MESSAGES[round_ % len(FAST_MESSAGES)]
        system, component, seq = rng.randint(1, 255), rng.randint(0, 255), rng.randint(0, 255)
        ours, theirs = new_mavlink(system, component), plain_mavlink(system, component)
        ours.seq = theirs.seq = seq
        if signed:
            link_id, stamp = rng.randint(0, 255), rng.randint(0, 2**48 - 2)
            for mav in (ours, theirs):
                mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
                mav.signing.link_id, mav.signing.timestamp = link_id, stamp
        msg = random_message(rng, name)
        expected = bytes(msg.pack(theirs))
        assert pack(ours, msg) == expected, name
        assert ours.signing.timestamp == theirs.signing.timestamp  # one tick per signed frame


def test_send_writes_pymavlink_bytes_and_counts() -> None:
    class Sink:
        def __init__(self) -> None:
            self.frames: list[bytes] = []

        def write(self, buf: bytes) -> None:
            self.frames.append(bytes(buf))

    ours_sink, theirs_sink = Sink(), Sink()
    ours, theirs = new_mavlink(7, 1, ours_sink), plain_mavlink(7, 1)
    theirs.file = theirs_sink
    rng = random.Random(3)
    # 300 messages: the sequence number wraps; non-fast messages go through pymavlink
    for i in range(300):
        msg = random_message(rng, FAST_MESSAGES[i % len(FAST_MESSAGES)]) if i % 5 else mavlink.MAVLink_statustext_message(6, b"hello")
        ours.send(msg)
        theirs.send(msg)
    assert ours_sink.frames == theirs_sink.frames
    assert (ours.seq, ours.total_packets_sent, ours.total_bytes_sent) == (theirs.seq, theirs.total_packets_sent, theirs.total_bytes_sent)


def test_each_parses_the_others_frames() -> None:
    rng = random.Random(4)
    sender = plain_mavlink(3, 1)
    ours_sender = new_mavlink(3, 1)
    for i in range(2000):
        msg = random_message(rng, FAST_MESSAGES[i % len(FAST_MESSAGES)])
        # pymavlink's frame through our parser: the same object pymavlink's own parser makes
        frame = bytes(msg.pack(sender))
        sender.seq = (sender.seq + 1) % 256
        [got], bad = parse(new_mavlink(1, 1), frame)
        [want] = plain_mavlink(1, 1).parse_buffer(frame)
        assert not bad
        assert type(got) is type(want) and fields(got) == fields(want)
        assert vars(got.get_header()) == vars(want.get_header())
        assert got.get_msgbuf() == want.get_msgbuf() and got.get_payload() == want.get_payload() and got.get_crc() == want.get_crc()
        # our frame through pymavlink's parser
        [back] = plain_mavlink(1, 1).parse_buffer(pack(ours_sender, msg))
        assert fields(back) == fields(msg)


def _summary(good: list[Any], bad: list[Any]) -> tuple[list[Any], list[Any]]:
    return [(m.get_type(), fields(m), m.get_srcSystem()) for m in good], [(bytes(b.data), str(b.reason)) for b in bad]


def _reference_parse(data: bytes, key: bytes | None = None) -> tuple[list[Any], list[Any]]:
    """What the parser did before the fast path: pymavlink's robust parser on the whole datagram."""
    mav = new_mavlink(1, 1)
    if key is not None:
        enable_signing(mav, key, timestamp=TIMESTAMP)
    return _parse_pymavlink(mav, data)


def _datagram(rng: random.Random, sender: mavlink.MAVLink) -> bytes:
    """Several frames in one datagram, fast and not (STATUSTEXT, ATTITUDE), as a vehicle sends."""
    out = b""
    for _ in range(rng.randint(1, 4)):
        kind = rng.random()
        if kind < 0.7:
            msg = random_message(rng, rng.choice(FAST_MESSAGES))
        elif kind < 0.85:
            msg = mavlink.MAVLink_statustext_message(4, b"text")
        else:
            msg = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
        out += bytes(msg.pack(sender))
        sender.seq = (sender.seq + 1) % 256
    return out


def test_damaged_datagrams_get_the_same_verdicts_as_pymavlink() -> None:
    """Fuzz: flipped bytes, cuts, garbage before, between and after frames. The fast path must
    never accept what pymavlink rejects nor the reverse, and must never raise."""
    rng = random.Random(5)
    sender = plain_mavlink(9, 1)
    for _ in range(3000):
        data = bytearray(_datagram(rng, sender))
        damage = rng.random()
        if damage < 0.3:
            for _ in range(rng.randint(1, 3)):
                data[rng.randrange(len(data))] = rng.randrange(256)
        elif damage < 0.5:
            data = data[: rng.randrange(len(data))]
        elif damage < 0.7:
            at = rng.randrange(len(data) + 1)
            data[at:at] = rng.randbytes(rng.randint(1, 20))
        elif damage < 0.8:
            data[1:2] = bytes([rng.randrange(256)])  # a lying length byte
        data = bytes(data)
        assert _summary(*parse(new_mavlink(1, 1), data)) == _summary(*_reference_parse(data))


def test_random_bytes_never_raise() -> None:
    rng = random.Random(6)
    mav = new_mavlink(1, 1)
    for _ in range(3000):
        # start with the MAVLink 2 marker often, so the fast path really looks at the bytes
        data = (b"\xfd" if rng.random() < 0.7 else b"") + rng.randbytes(rng.randint(0, 80))
        good, bad = parse(mav, data)
        assert _summary(good, bad) == _summary(*_reference_parse(data))


def test_signed_fast_messages_are_checked() -> None:
    """A vehicle with a key: correctly signed frames pass; unsigned, wrongly signed and replayed
    fast-path frames are BAD_DATA 'Invalid signature', as pymavlink has them."""
    gcs = new_mavlink(255, 190)
    enable_signing(gcs, KEY, timestamp=TIMESTAMP)
    forger = new_mavlink(255, 190)
    enable_signing(forger, bytes(32), timestamp=TIMESTAMP)
    unsigned = new_mavlink(255, 190)
    vehicle = new_mavlink(1, 1)
    enable_signing(vehicle, KEY, timestamp=TIMESTAMP)
    msg = mavlink.MAVLink_mission_item_int_message(1, 1, 3, 6, 16, 0, 1, 0.0, 2.0, 0.0, 0.0, -353632610, 1491652300, 50.0, 0)

    good_frame = pack(gcs, msg)
    [got], bad = parse(vehicle, good_frame)
    assert not bad and got.get_signed() and got.seq == 3 and got._link_id == 0
    for frame in (good_frame, pack(forger, msg), pack(unsigned, msg)):  # replay, wrong key, none
        good, bad = parse(vehicle, frame)
        assert good == [] and [str(b.reason) for b in bad] == ["Invalid signature"]
    # the forged frame did not move the stream's timestamp: the next real frame still passes
    [again], bad = parse(vehicle, pack(gcs, msg))
    assert not bad and again.get_signed()


def test_signed_frames_without_a_key_are_accepted_unverified() -> None:
    """pymavlink accepts a signed frame when it has no key (get_signed() false): so do we."""
    gcs = new_mavlink(255, 190)
    enable_signing(gcs, KEY, timestamp=TIMESTAMP)
    frame = pack(gcs, mavlink.MAVLink_mission_ack_message(1, 1, 0, 0))
    [got], bad = parse(new_mavlink(1, 1), frame)
    assert not bad and not got.get_signed() and got.get_header().incompat_flags == mavlink.MAVLINK_IFLAG_SIGNED


def test_truncated_payload_is_zero_filled() -> None:
    # all trailing fields zero: the frame carries only the first bytes of the payload
    msg = mavlink.MAVLink_mission_item_int_message(0, 0, 0, 0, 0, 0, 0, 1.5, 0.0, 0.0, 0.0, 0, 0, 0.0, 0)
    frame = pack(new_mavlink(1, 1), msg)
    assert frame[1] == 4  # float param1 only
    [got], _ = parse(new_mavlink(2, 1), frame)
    assert got.param1 == 1.5 and got.x == 0 and got.mission_type == 0


def test_real_udp_pymavlink_sender_fast_receiver() -> None:
    """pymavlink writes through its own MAVLink object to a real UDP socket; we parse each
    datagram as the GCS and the vehicle do."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        address = rx.getsockname()

        class UdpFile:
            def write(self, buf: bytes) -> None:
                tx.sendto(bytes(buf), address)

        sender = mavlink.MAVLink(UdpFile(), srcSystem=1, srcComponent=1)
        rng = random.Random(7)
        sent = [random_message(rng, name) for name in FAST_MESSAGES for _ in range(20)]
        for msg in sent:
            sender.send(msg)
        receiver = new_mavlink(255, 190)
        got = []
        for _ in sent:
            messages, bad = parse(receiver, rx.recv(4096))
            assert not bad
            got.extend(messages)
        assert [fields(m) for m in got] == [fields(m) for m in sent]
        assert [m.get_header().seq for m in got] == [i % 256 for i in range(len(sent))]
    finally:
        rx.close()
        tx.close()
