"""MAVLink telemetry logs (`.tlog`) as MAVProxy and QGroundControl write them: each frame as it
went over the link, behind an 8-byte big-endian timestamp in microseconds since 1970. pymavlink
reads them back with `mavutil.mavlink_connection(path)`."""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from typing import IO, Any

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends frames to a .tlog. Flushed about once a second, so a crash or a kill loses at most
    that much, and what is on disk always ends on a whole record."""

    def __init__(self, path: str | os.PathLike[str], *, clock: Any = time.time) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[bytes] | None = self.path.open("wb")
        self._clock = clock
        self._next_flush_s = 0.0
        self.frames = 0

    def write(self, msg: Any, t_unix_s: float | None = None) -> None:
        """Record a pymavlink message that was sent or received (its packed bytes)."""
        if self._fh is None:
            return
        buf = msg.get_msgbuf()
        if not buf:
            return
        now = self._clock() if t_unix_s is None else t_unix_s
        self._fh.write(_STAMP.pack(int(now * 1e6)) + bytes(buf))
        self.frames += 1
        if now >= self._next_flush_s:
            self._fh.flush()
            self._next_flush_s = now + 1.0

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
