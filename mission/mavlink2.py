"""MAVLink 2 framing shared by the GCS and the mock vehicle: a parser that survives any bytes, a
fast codec for the mission-transfer hot path, and message signing (keys, setup, a signature
check that verifies before it trusts).

Fast codec. pymavlink spends ~20 us decoding and ~8.5 us packing one message (byte-by-byte
parser state machine, generic field shuffling), which made a 1000-item upload CPU-bound on both
sides. The handful of messages a mission transfer exchanges (`FAST_MESSAGES`) are packed and
unpacked here with one precompiled struct each and pymavlink's own crc_extra, producing frames
byte-identical to pymavlink's (MAVLink 2 trailing-zero truncation and signing included) and
genuine pymavlink message objects, so callers cannot tell the difference. Everything else, and
every frame that is not a well-formed, CRC-correct, (if signing) correctly signed MAVLink 2
frame of one of those messages, goes through pymavlink exactly as before.

Pure: no sockets, no clock (the signing timestamp is an argument). The dialect is imported
directly, never chosen through pymavlink's environment variables.
"""

from __future__ import annotations

import hashlib
import operator
import re
import struct
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.errors import LinkError

#: MAVLink 2 signing timestamps count 10 us units since 2015-01-01 00:00 UTC (mavlink.io,
#: "Message Signing": timestamp).
SIGNING_EPOCH_UNIX_S = 1420070400
SIGNING_TICKS_PER_S = 100_000
#: A new signed stream may start at most one minute behind our timestamp (mavlink.io and
#: pymavlink use the same window).
NEW_STREAM_WINDOW_TICKS = 6000 * 1000

_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")
_SIGN_UNPACKER = struct.Struct("<IH")  # 48-bit timestamp as low 32 + high 16 bits


def _crc_table() -> tuple[int, ...]:
    """CRC-16/MCRF4XX (MAVLink's X.25 checksum: poly 0x1021 reflected = 0x8408, init 0xFFFF)."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc_mcrf4xx_table(data: bytes, crc: int = 0xFFFF) -> int:
    """The MAVLink checksum in pure Python (the fallback when fastcrc is missing)."""
    for byte in data:
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ byte) & 0xFF]
    return crc


try:  # pymavlink depends on fastcrc (Rust); it is ~50x faster than the table loop
    from fastcrc.crc16 import mcrf4xx as crc_mcrf4xx
except ImportError:  # pragma: no cover - depends on the environment
    crc_mcrf4xx = crc_mcrf4xx_table

#: Messages of the mission-transfer hot path that `new_mavlink` objects pack and parse without
#: pymavlink's generic code. All are fixed-size, without arrays or strings.
FAST_MESSAGES = (
    "HEARTBEAT",
    "MISSION_COUNT",
    "MISSION_REQUEST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST_LIST",
    "MISSION_ITEM_INT",
    "MISSION_ACK",
    "MISSION_CLEAR_ALL",
)

_STX_V2 = mavlink.PROTOCOL_MARKER_V2  # 0xFD
_HEADER_V2 = struct.Struct("<BBBBBBBHB")  # stx, len, incompat, compat, seq, sysid, compid, msgid (24 bit)
_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN  # 13: link id, 6-byte timestamp, 6-byte signature
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


@dataclass(frozen=True)
class _Layout:
    """How one message class sits on the wire (from pymavlink's generated class attributes)."""

    cls: type
    msgid: int
    crc_extra: bytes  # one byte, appended to the checksummed data
    unpacker: struct.Struct  # payload in wire order (fields sorted by size)
    wire_values: Callable[[Any], tuple[Any, ...]]  # the message's fields in wire order
    orders: tuple[int, ...]  # constructor argument k is wire field orders[k]


def _layout(name: str) -> _Layout:
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    # the codec below has no code for arrays or strings: refuse a dialect where these have them
    assert all(n == 1 for n in cls.lengths) and not any(t.startswith("char") for t in cls.fieldtypes), name
    return _Layout(
        cls=cls,
        msgid=cls.id,
        crc_extra=bytes([cls.crc_extra]),
        unpacker=cls.unpacker,
        wire_values=operator.attrgetter(*cls.ordered_fieldnames),
        orders=tuple(cls.orders),
    )


_BY_CLASS: dict[type, _Layout] = {}
_BY_ID: dict[int, _Layout] = {}
for _name in FAST_MESSAGES:
    _l = _layout(_name)
    _BY_CLASS[_l.cls] = _BY_ID[_l.msgid] = _l
del _name, _l


def pack(mav: mavlink.MAVLink, msg: Any) -> bytes:
    """The frame `mav.send(msg)` would write (pymavlink's bytes exactly), with the fast path for
    FAST_MESSAGES. Uses mav's sequence number and, when signing, advances its timestamp (as
    pymavlink's pack does); the sequence number is advanced by `send`."""
    layout = _BY_CLASS.get(type(msg))
    if layout is None:
        return bytes(msg.pack(mav))
    # MAVLink 2 drops trailing zero bytes of the payload, keeping at least one
    payload = layout.unpacker.pack(*layout.wire_values(msg)).rstrip(b"\0") or b"\0"
    signing = mav.signing
    signed = signing.sign_outgoing
    msgid = layout.msgid
    frame = _HEADER_V2.pack(_STX_V2, len(payload), _SIGNED if signed else 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16) + payload
    frame += crc_mcrf4xx(frame[1:] + layout.crc_extra).to_bytes(2, "little")
    if signed:
        frame += bytes([signing.link_id]) + (signing.timestamp & 0xFFFF_FFFF_FFFF).to_bytes(6, "little")
        frame += hashlib.sha256(signing.secret_key + frame).digest()[:6]
        signing.timestamp += 1
    return frame


def _send(self: mavlink.MAVLink, msg: Any, force_mavlink1: bool = False) -> None:
    """MAVLink.send with the fast packer (same bookkeeping as pymavlink's)."""
    if force_mavlink1:  # a MAVLink 1 frame: pymavlink's business
        mavlink.MAVLink.send(self, msg, force_mavlink1=True)
        return
    buf = pack(self, msg)
    self.file.write(buf)
    self.seq = (self.seq + 1) % 256
    self.total_packets_sent += 1
    self.total_bytes_sent += len(buf)
    if self.send_callback is not None:
        self.send_callback(msg, *self.send_callback_args, **self.send_callback_kwargs)


def _decode_fast(mav: mavlink.MAVLink, data: bytes, start: int) -> tuple[Any, int] | None:
    """(message, end) for a well-formed frame of a FAST_MESSAGES type at data[start:], else None
    (then pymavlink takes over from `start`, and says what is wrong with the frame)."""
    size = len(data)
    if size - start < 12 or data[start] != _STX_V2:
        return None
    mlen = data[start + 1]
    flags = data[start + 2]
    if flags & ~_SIGNED:
        return None
    crc_at = start + 10 + mlen
    end = crc_at + 2 + (_SIGNATURE_LEN if flags else 0)
    if end > size:
        return None
    msgid = data[start + 7] | data[start + 8] << 8 | data[start + 9] << 16
    layout = _BY_ID.get(msgid)
    if layout is None:
        return None
    crc = data[crc_at] | data[crc_at + 1] << 8
    if crc_mcrf4xx(data[start + 1 : crc_at] + layout.crc_extra) != crc:
        return None
    src_system, src_component = data[start + 5], data[start + 6]
    frame = bytearray(data[start:end])
    signing = mav.signing
    sig_ok = False
    if signing.secret_key is not None:
        # pymavlink's rules: an unsigned frame needs allow_unsigned_callback (enable_signing sets
        # none); leave that and every failed check to it, which yields the BAD_DATA record
        if not flags or signing.allow_unsigned_callback is not None:
            return None
        if not mav.check_signature(frame, src_system, src_component):
            return None
        sig_ok = True
        signing.goodsig_count += 1
    if flags:
        signing.sig_count += 1
    payload = data[start + 10 : crc_at]
    need = layout.unpacker.size
    if mlen < need:  # trailing zeros were truncated by the sender
        payload += bytes(need - mlen)
    elif mlen > need:  # extension fields of a newer dialect: ignored, as pymavlink does
        payload = payload[:need]
    wire = layout.unpacker.unpack(payload)
    msg = layout.cls(*[wire[k] for k in layout.orders])
    # the attributes pymavlink's decode sets, the same way (its _payload offset is 6 even for
    # MAVLink 2: copied as is, so the object is indistinguishable)
    msg._signed = sig_ok
    if sig_ok:
        msg._link_id = frame[-13]
    msg._msgbuf = frame
    msg._payload = frame[6 : -(2 + (_SIGNATURE_LEN if flags else 0))]
    msg._crc = crc
    msg._header = mavlink.MAVLink_header(msgid, flags, data[start + 3], mlen, data[start + 4], src_system, src_component)
    mav.total_packets_received += 1
    mav.total_bytes_received += end - start
    return msg, end


def new_mavlink(system: int, component: int, file: Any = None) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/parser with robust parsing (bad bytes become BAD_DATA, not errors)
    whose `send` packs FAST_MESSAGES with the fast codec (same bytes as pymavlink's)."""
    mav = mavlink.MAVLink(file, srcSystem=system, srcComponent=component)
    mav.robust_parsing = True
    mav.send = types.MethodType(_send, mav)  # type: ignore[method-assign]
    return mav


def parse(mav: mavlink.MAVLink, data: bytes, *, datagram: bool = True) -> tuple[list[Any], list[Any]]:
    """Messages in `data` as (good, bad): bad are BAD_DATA records (garbage, wrong CRC, wrong or
    missing signature), whose `reason` says which.

    With `datagram` (UDP), a frame never spans datagrams, so the parser starts afresh on each:
    otherwise a garbage header announcing a long frame would swallow the valid frames of the
    next datagrams. For a byte stream (TCP) pass datagram=False.

    pymavlink's robust parser turns almost everything into BAD_DATA, but a malformed payload can
    still raise from deep inside struct or string decoding. Whatever it raises, the frame is
    counted bad and the parser starts afresh: a vehicle must not be taken down by bytes.

    Datagrams are decoded frame by frame with the fast codec while the frames are good
    FAST_MESSAGES; from the first other frame on, the rest of the datagram goes to pymavlink."""
    if not datagram:
        return _parse_pymavlink(mav, data)
    if mav.buf_len():
        _reset(mav)
    good: list[Any] = []
    start = 0
    while start < len(data):
        decoded = _decode_fast(mav, data, start)
        if decoded is None:
            more, bad = _parse_pymavlink(mav, data[start:])
            good.extend(more)
            return good, bad
        good.append(decoded[0])
        start = decoded[1]
    return good, []


def _parse_pymavlink(mav: mavlink.MAVLink, data: bytes) -> tuple[list[Any], list[Any]]:
    try:
        messages = mav.parse_buffer(data) or []
    except Exception as exc:  # noqa: BLE001 - untrusted input; see docstring
        _reset(mav)
        bad = mavlink.MAVLink_bad_data(bytearray(data[:64]), f"parser raised {type(exc).__name__}: {exc}")
        return [], [bad]
    good = [m for m in messages if m.get_type() != "BAD_DATA"]
    bad = [m for m in messages if m.get_type() == "BAD_DATA"]
    return good, bad


def _reset(mav: mavlink.MAVLink) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def signing_key(text: str) -> bytes:
    """The 32-byte secret key from `--signing-key`: 64 hex digits taken as the key itself,
    anything else a passphrase hashed with SHA-256 (what MAVProxy's `signing setup` does)."""
    text = text.strip()
    if not text:
        raise LinkError("signing key is empty: give 64 hex digits or a passphrase")
    if _HEX_KEY.fullmatch(text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def signing_timestamp(unix_time_s: float) -> int:
    """A signing timestamp (10 us ticks since 2015) from a Unix time."""
    return int(max(unix_time_s - SIGNING_EPOCH_UNIX_S, 0.0) * SIGNING_TICKS_PER_S)


def enable_signing(mav: mavlink.MAVLink, key: bytes, *, timestamp: int, link_id: int = 0) -> None:
    """Sign everything `mav` sends and accept only frames signed with `key`: unsigned and wrongly
    signed frames come out of `parse` as BAD_DATA ("Invalid signature")."""
    if len(key) != 32:
        raise LinkError(f"a MAVLink 2 signing key has 32 bytes, got {len(key)}")
    signing = mav.signing
    signing.secret_key = key
    signing.sign_outgoing = True
    signing.allow_unsigned_callback = None  # unsigned frames are rejected, whatever their type
    signing.link_id = link_id
    signing.timestamp = timestamp
    # pymavlink's own check records a stream's timestamp before it verifies the signature, so one
    # forged frame with a far-future timestamp would lock the real sender out as "replay".
    mav.check_signature = types.MethodType(_verified_then_fresh, mav)


def _verified_then_fresh(self: mavlink.MAVLink, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """pymavlink's signature check in the safe order: signature first, then the replay window."""
    signing = self.signing
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if digest != bytes(msgbuf[-6:]):
        return False
    low, high = _SIGN_UNPACKER.unpack(bytes(msgbuf[-12:-6]))
    timestamp = low + (high << 32)
    stream = (msgbuf[-13], src_system, src_component)  # (link id, system, component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:  # replayed or duplicated
            return False
    elif timestamp + NEW_STREAM_WINDOW_TICKS < signing.timestamp:
        return False
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True
