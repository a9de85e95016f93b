"""The vehicle's UDP endpoint: a socket that owns its port, and answers every GCS it hears.

pymavlink's `udpin` sets SO_REUSEADDR before binding, and on Linux two UDP sockets that both set
it share the port: a second vehicle started on a port the first still holds comes up without an
error, and the two steal each other's datagrams. This socket binds without SO_REUSEADDR, so a
port held by anyone (another mock, a pymavlink udpin, MAVProxy) is refused, and a port it holds
is refused to them. Port 0 asks the OS for a free port; `port` says which one it gave.

Behaves like pymavlink's udpin towards the GCSs: every address a datagram came from is a client,
and everything written goes to each client heard from within `client_timeout_s` (always at least
the most recent one, so a lone GCS that pauses is not dropped).
"""

from __future__ import annotations

import errno
import socket
import time
from collections.abc import Callable

from mission.errors import LinkError

#: Larger than any MAVLink 2 frame (280 bytes); a datagram may carry several frames.
MAX_DATAGRAM = 65535


class PortInUseError(LinkError):
    """The UDP port is held by another socket (bad input: exit status 2)."""


class UdpServer:
    """A non-blocking UDP socket bound to (host, port), port 0 for one the OS chooses."""

    def __init__(self, host: str, port: int, *, client_timeout_s: float = 0.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not 0 <= port <= 65535:
            raise LinkError(f"port {port} is out of range (0-65535; 0 takes a free one)")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(f"UDP port {host}:{port} is already in use by another process; choose another port, or port 0 for a free one") from None
            if isinstance(exc, socket.gaierror):
                raise LinkError(f"unknown host {host!r}: {exc.strerror}") from None
            raise LinkError(f"cannot listen on UDP {host}:{port}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.host = host
        self.port = int(self.sock.getsockname()[1])
        self.client_timeout_s = client_timeout_s
        self.clock = clock
        self.clients: dict[tuple[str, int], float] = {}  # address -> when last heard

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self) -> bytes:
        """One datagram, or b"" when none is waiting (or the last send bounced: ICMP unreachable)."""
        try:
            data, addr = self.sock.recvfrom(MAX_DATAGRAM)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return b""
            raise
        self.clients.pop(addr, None)  # re-inserted last: the dict stays ordered by last heard
        self.clients[addr] = self.clock()
        return data

    def write(self, datagram: bytes) -> None:
        """Send to every client heard from recently; send errors are dropped, as a radio drops."""
        if self.client_timeout_s > 0 and len(self.clients) > 1:
            cutoff = self.clock() - self.client_timeout_s
            newest = next(reversed(self.clients))
            for addr in [a for a, heard in self.clients.items() if heard < cutoff and a != newest]:
                del self.clients[addr]
        for addr in self.clients:
            try:
                self.sock.sendto(datagram, addr)
            except OSError:
                pass

    def close(self) -> None:
        self.sock.close()
