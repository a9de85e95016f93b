"""MAVLink connections for the GCS: pymavlink's mavutil opens the connection string, and the
MAVLink object on it is replaced by a MAVLink 2 `ardupilotmega` one chosen here.

mavutil picks its dialect and protocol version from environment variables (MAVLINK_DIALECT,
MAVLINK20) at import time, and flips `os.environ["MAVLINK20"]` when it first sees a MAVLink 2
byte; neither is relied on: the dialect module is imported directly and version detection is off.
"""

from __future__ import annotations

import re
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.errors import LinkError
from mission.mavlink2 import enable_signing, new_mavlink, parse, signing_timestamp
from mission.protocol import GCS_COMPONENT

#: Connection strings the GCS accepts (pymavlink syntax): UDP listening or sending, TCP. Any
#: number of digits matches, so that a port too large is reported as that, not as a bad form.
_URL = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):([^:\s]+):(\d+)$")

#: Our own heartbeat: a GCS, no autopilot (common.xml HEARTBEAT).
GCS_HEARTBEAT_PERIOD_S = 1.0


def check_url(url: str) -> str:
    """The URL unchanged if it is a connection string we can open, else LinkError (exit 2)
    naming what is wrong: the form, or the port's range."""
    match = _URL.match(url)
    if match is None:
        raise LinkError(f"bad connection string {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    port = int(match.group(3))
    if not 0 < port < 65536:
        raise LinkError(f"{url}: port {port} is out of range (1-65535)")
    return url


def resolve_host(url: str) -> None:
    """LinkError (exit 2) unless the checked `url`'s host resolves.

    A udpout link to a name that does not resolve opens without complaint, and mavutil drops
    the failed sends silently: without this the user would wait out the heartbeat timeout and
    be told the vehicle is silent."""
    match = _URL.match(check_url(url))
    assert match is not None
    _, host, port = match.groups()
    try:
        socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM if url.startswith("tcp") else socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        if exc.errno in (socket.EAI_NONAME, getattr(socket, "EAI_NODATA", socket.EAI_NONAME)):
            raise LinkError(f"{url}: unknown host {host!r} (check the name, or give an IP address)") from None
        raise LinkError(f"{url}: cannot resolve host {host!r}: {exc.strerror or exc}") from None


#: Bound UDP sockets by the `udpin:HOST:PORT` URL they listen on (see adopt_udp_socket).
_ADOPTED: dict[str, socket.socket] = {}


def adopt_udp_socket(sock: socket.socket) -> str:
    """The `udpin:HOST:PORT` URL of a UDP socket the caller has bound; until
    `release_udp_socket`, a Link opened on that URL uses this socket instead of binding the port.

    Asking the OS for a free port (port 0) and then binding that number again leaves a moment in
    which another process can take it; a socket that stays bound from the start cannot be taken,
    and without SO_REUSEADDR another process's udpin on the port fails rather than sharing its
    datagrams. The caller keeps ownership: closing a Link leaves the socket open."""
    host, port = sock.getsockname()[:2]
    url = f"udpin:{host}:{port}"
    _ADOPTED[url] = sock
    return url


def release_udp_socket(url: str) -> None:
    """Forget an adopted socket (the caller closes it); Links opened later bind the port anew."""
    _ADOPTED.pop(url, None)


def _udpin_on(sock: socket.socket, url: str, source_system: int, source_component: int) -> Any:
    # pymavlink has no constructor for an existing socket: make its udpin on a throwaway port
    # and swap our socket in (recv/write only use `port`; `fd` is what select-based code reads).
    conn = mavutil.mavudp("127.0.0.1:0", input=True, source_system=source_system, source_component=source_component)
    conn.port.close()
    sock.setblocking(False)
    conn.port = sock
    conn.fd = sock.fileno()
    conn.address = url
    return conn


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
        resolve_host(url)
        self._adopted = url in _ADOPTED
        try:
            if self._adopted:
                conn = _udpin_on(_ADOPTED[url], url, source_system, source_component)
            else:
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
        #: Called with every message sent or received (a recorder: gcs.tlog.TlogWriter.write).
        self.tap: Callable[[Any], None] | None = None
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
        if self.tap is not None:
            self.tap(msg)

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
            if self.tap is not None:
                for msg in good:
                    self.tap(msg)
            out.extend(good)
        return out

    def close(self) -> None:
        if self._adopted:
            return  # the socket belongs to whoever adopted it (another Link may open it next)
        try:
            self.conn.close()
        except OSError:
            pass
