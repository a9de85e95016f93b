"""MAVLink connections for the GCS: pymavlink's mavutil opens the connection string, and the
MAVLink object on it is replaced by a MAVLink 2 `ardupilotmega` one chosen here.

mavutil picks its dialect and protocol version from environment variables (MAVLINK_DIALECT,
MAVLINK20) at import time, and flips `os.environ["MAVLINK20"]` when it first sees a MAVLink 2
byte; neither is relied on: the dialect module is imported directly and version detection is off.
"""

from __future__ import annotations

import re
import time
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.errors import LinkError
from mission.mavlink2 import enable_signing, new_mavlink, parse, signing_timestamp
from mission.protocol import GCS_COMPONENT

#: Connection strings the GCS accepts (pymavlink syntax): UDP listening or sending, TCP.
_URL = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):([^:\s]+):(\d{1,5})$")

#: Our own heartbeat: a GCS, no autopilot (common.xml HEARTBEAT).
GCS_HEARTBEAT_PERIOD_S = 1.0


def check_url(url: str) -> str:
    """The URL unchanged if it is a connection string we can open, else LinkError (exit 2)."""
    match = _URL.match(url)
    if match is None or not 0 < int(match.group(3)) < 65536:
        raise LinkError(f"bad connection string {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    return url


class Link:
    """One MAVLink 2 connection (`url` in pymavlink syntax), optionally signed.

    `receive()` drains what has arrived without blocking; frames that fail CRC or signature
    checks are counted (`bad_frames`, `signature_rejects`) and dropped."""

    def __init__(
        self,
        url: str,
        *,
        source_system: int = 255,
        source_component: int = GCS_COMPONENT,
        signing_key: bytes | None = None,
    ) -> None:
        self.url = check_url(url)
        try:
            conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component, retries=1)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {url}: {exc}") from exc
        self.conn: Any = conn
        self.mav = new_mavlink(source_system, source_component, file=conn)
        conn.mav = self.mav  # mavutil's own writes (none here) would go through ours too
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False  # no auto-detection: it rewrites os.environ and the MAVLink object
        self.signed = signing_key is not None
        if signing_key is not None:
            enable_signing(self.mav, signing_key, timestamp=signing_timestamp(time.time()))
        self.bad_frames = 0
        self.signature_rejects = 0
        self.signed_frames_seen = 0
        self._stream = url.startswith(("tcp:", "tcpin:"))

    def fileno(self) -> int:
        port = getattr(self.conn, "port", None)
        if port is None:  # tcpin before a client connected: wait on the listening socket
            return int(self.conn.listen.fileno())
        return int(port.fileno())

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def heartbeat(self) -> None:
        """Announce ourselves: a UDP vehicle listening with udpin only learns our address this way."""
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3))

    def receive(self, max_reads: int = 256) -> list[Any]:
        """Every message that has arrived, without blocking."""
        out: list[Any] = []
        for _ in range(max_reads):
            try:
                data = self.conn.recv(4096) if self._stream else self.conn.recv()
            except OSError as exc:
                raise LinkError(f"{self.url}: {exc}") from exc
            if not data:
                break
            good, bad = parse(self.mav, bytes(data) if not isinstance(data, str) else data.encode("latin-1"), datagram=not self._stream)
            for frame in bad:
                if "signature" in str(getattr(frame, "reason", "")):
                    self.signature_rejects += 1
                else:
                    self.bad_frames += 1
            for msg in good:
                # get_signed() is only true for a verified signature; the header flag tells an
                # unsigned GCS that the vehicle signs (and so will ignore us)
                if msg.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED:
                    self.signed_frames_seen += 1
            out.extend(good)
        return out

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
