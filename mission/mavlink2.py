"""MAVLink 2 framing shared by the GCS and the mock vehicle: a parser that survives any bytes, and
message signing (keys, setup, a signature check that verifies before it trusts).

Pure: no sockets, no clock (the signing timestamp is an argument). The dialect is imported
directly, never chosen through pymavlink's environment variables.
"""

from __future__ import annotations

import hashlib
import re
import struct
import types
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


def new_mavlink(system: int, component: int, file: Any = None) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/parser with robust parsing (bad bytes become BAD_DATA, not errors)."""
    mav = mavlink.MAVLink(file, srcSystem=system, srcComponent=component)
    mav.robust_parsing = True
    return mav


def parse(mav: mavlink.MAVLink, data: bytes, *, datagram: bool = True) -> tuple[list[Any], list[Any]]:
    """Messages in `data` as (good, bad): bad are BAD_DATA records (garbage, wrong CRC, wrong or
    missing signature), whose `reason` says which.

    With `datagram` (UDP), a frame never spans datagrams, so the parser starts afresh on each:
    otherwise a garbage header announcing a long frame would swallow the valid frames of the
    next datagrams. For a byte stream (TCP) pass datagram=False.

    pymavlink's robust parser turns almost everything into BAD_DATA, but a malformed payload can
    still raise from deep inside struct or string decoding. Whatever it raises, the frame is
    counted bad and the parser starts afresh: a vehicle must not be taken down by bytes."""
    if datagram and mav.buf_len():
        _reset(mav)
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
