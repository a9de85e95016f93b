"""The mock vehicle's communication layer: a UDP loop that talks like an ArduPilot copter.

`Vehicle` owns the socket, sends HEARTBEAT (QUADROTOR / ARDUPILOTMEGA, base and custom mode,
armed state) every `heartbeat_period_s`, runs the vehicle role of `mission.protocol` (so the
mission is kept whole and served back), optionally signs and checks signatures (MAVLink 2),
and injects faults (loss, duplication, reordering of its own sends and receives, seeded).
Garbage bytes, bad CRCs and unsigned frames to a signing vehicle are counted and dropped.

Flight and command handling plug in through three hooks, for a subclass (sitl_mock.copter's):

- `handle_message(msg, now_s)`: every valid message that is not mission protocol (COMMAND_LONG,
  SET_MODE, ...); the default ignores them.
- `step(now_s)`: called at least every `step_period_s` and at most every `min_step_period_s`
  (not once per datagram: during a mission upload that would run the flight model a thousand
  times a second for nothing); advance the flight model and send telemetry from here.
- `mission_changed(mission_type, items, now_s)`: a new mission was accepted (or cleared).
- `rebooted(now_s)`: the vehicle is back from `reboot(now_s)` (which the subclass calls once it
  has acknowledged MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN): silent for `reboot_silence_s`, datagrams
  to it dropped, then heartbeats in MAV_STATE_BOOT for `reboot_boot_s`, as ArduPilot restarting.

`now_s` is the vehicle's monotonic wall clock (`clock`), the same one the protocol timers use.
The accepted mission is `self.mission.mission()`; `self.mission.current_seq` is what downloads
report as current. Send with `send(msg)` (goes through signing and fault injection).
"""

from __future__ import annotations

import logging
import re
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.errors import LinkError
from mission.items import MissionItem
from mission.mavlink2 import enable_signing, new_mavlink, parse, signing_timestamp
from mission.protocol import MISSION_MESSAGE_TYPES, MissionServer, TransferConfig
from sitl_mock.udp import UdpServer

log = logging.getLogger(__name__)

#: ArduCopter flight modes (custom_mode numbers of ArduPilot's Copter/mode.h).
COPTER_MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9}
_GUIDED_MODES = frozenset({COPTER_MODES["AUTO"], COPTER_MODES["GUIDED"], COPTER_MODES["RTL"], COPTER_MODES["LAND"]})

_LISTEN = re.compile(r"^udpin:([^:\s]+):(\d{1,5})$")


def parse_listen(url: str) -> tuple[str, int]:
    """(host, port) of a `udpin:HOST:PORT` listen string; LinkError naming the fault otherwise."""
    match = _LISTEN.match(url)
    if match is None:
        raise LinkError(f"--listen {url!r}: expected udpin:HOST:PORT (port 0 takes a free one), e.g. udpin:127.0.0.1:0")
    port = int(match.group(2))
    if port > 65535:
        raise LinkError(f"--listen {url!r}: port {port} is out of range (0-65535; 0 takes a free one)")
    return match.group(1), port


#: A reordered datagram is held until the next one passes, or at most this long.
REORDER_HOLD_S = 0.02

#: A GCS address we have heard nothing from for this long is no longer sent to (pymavlink's
#: mavudp client timeout). GCSs send HEARTBEAT at 1 Hz, so this is five missed beats; without it
#: every GCS process that ever talked to the vehicle (each on a new port) would be sent every
#: message for the vehicle's lifetime, a sendto each.
GCS_SILENT_TIMEOUT_S = 5.0


@dataclass(frozen=True, kw_only=True)
class FaultConfig:
    """Fault injection on the vehicle's own datagrams, each way: probabilities in [0, 1]."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    seed: int | None = None

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise LinkError(f"--{name} must be a probability in [0, 1], got {value}")

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.duplicate > 0 or self.reorder > 0


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    """How the mock vehicle talks. `listen` is udpin:HOST:PORT, the UDP port it waits for GCSs on
    (port 0: a free one from the OS, read back as `Vehicle.port`); `boot_s` keeps it in MAV_STATE_BOOT (MISSION_COUNT answered NO_SPACE, as
    ArduPilot does) for that long after start; `legacy_requests` asks for items with the
    deprecated MISSION_REQUEST, as ArduPilot does."""

    listen: str = "udpin:127.0.0.1:0"
    sysid: int = 1
    compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    signing_key: bytes | None = None
    faults: FaultConfig = field(default_factory=FaultConfig)
    heartbeat_period_s: float = 1.0
    boot_s: float = 0.0
    protocol: TransferConfig = field(default_factory=TransferConfig)
    legacy_requests: bool = False
    capacity: int = 0xFFFF
    reboot_silence_s: float = 0.5
    reboot_boot_s: float = 1.0


@dataclass(frozen=True, kw_only=True)
class LinkStats:
    """Counters of the vehicle's link, for logs and tests."""

    received: int
    bad_frames: int
    signature_rejects: int
    sent: int
    dropped_in: int
    dropped_out: int


class FaultyChannel:
    """Loss, duplication and reordering of datagrams in one direction, from a seeded generator.

    `apply` takes a datagram and returns those to pass on now (a held one may follow the new
    one: that is the reordering); `release_due` lets go of a held datagram after REORDER_HOLD_S
    when no other traffic comes to overtake it."""

    def __init__(self, faults: FaultConfig, rng: np.random.Generator) -> None:
        self.faults = faults
        self.rng = rng
        self.held: tuple[bytes, float] | None = None
        self.dropped = 0

    def apply(self, datagram: bytes, now_s: float) -> list[bytes]:
        f = self.faults
        if not f.active:
            return [datagram]
        copies = 2 if f.duplicate > 0 and self.rng.random() < f.duplicate else 1
        out: list[bytes] = []
        for _ in range(copies):
            if f.loss > 0 and self.rng.random() < f.loss:
                self.dropped += 1
                continue
            if self.held is None and f.reorder > 0 and self.rng.random() < f.reorder:
                self.held = (datagram, now_s)
                continue
            out.append(datagram)
            if self.held is not None:
                out.append(self.held[0])
                self.held = None
        return out

    def release_due(self, now_s: float) -> list[bytes]:
        if self.held is not None and now_s - self.held[1] >= REORDER_HOLD_S:
            datagram, self.held = self.held[0], None
            return [datagram]
        return []

    @property
    def next_release_s(self) -> float | None:
        return None if self.held is None else self.held[1] + REORDER_HOLD_S


class _FaultyWriter:
    """The file pymavlink's MAVLink.send writes to: outgoing faults, then the socket."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def write(self, buf: bytes) -> None:
        vehicle = self.vehicle
        for datagram in vehicle._out_faults.apply(bytes(buf), vehicle.clock()):
            vehicle._write(datagram)


class Vehicle:
    """A copter-like MAVLink vehicle on one connection; see the module docstring for the hooks."""

    #: The longest the loop sleeps between `step` calls.
    step_period_s = 0.02
    #: The shortest time between `step` calls (a Copter's step costs ~20 us).
    min_step_period_s = 0.001

    def __init__(self, config: VehicleConfig, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self.clock = clock
        host, port = parse_listen(config.listen)
        # Our own socket, not pymavlink's udpin: that one sets SO_REUSEADDR, so a second vehicle
        # on the same port would share it silently (see sitl_mock.udp).
        self.conn = UdpServer(host, port, client_timeout_s=GCS_SILENT_TIMEOUT_S, clock=clock)
        # Our own MAVLink 2 object, not mavutil's (whose dialect comes from environment variables).
        self.mav = new_mavlink(config.sysid, config.compid, file=_FaultyWriter(self))
        if config.signing_key is not None:
            enable_signing(self.mav, config.signing_key, timestamp=signing_timestamp(time.time()))
        rng = np.random.default_rng(config.faults.seed)
        self._in_faults = FaultyChannel(config.faults, rng)
        self._out_faults = FaultyChannel(config.faults, rng)
        self.mission = MissionServer(
            system=config.sysid,
            component=config.compid,
            config=config.protocol,
            capacity=config.capacity,
            legacy_requests=config.legacy_requests,
            on_change=self._on_mission_change,
        )
        self.armed = False
        self.custom_mode = COPTER_MODES["STABILIZE"]
        self.started_s = self.clock()
        self._boot_until_s = self.started_s + config.boot_s
        self._silent_until_s: float | None = None
        self.reboots = 0
        self.mission.booting = config.boot_s > 0
        self._next_heartbeat_s = self.started_s
        self._next_step_s = self.started_s
        self._stop = threading.Event()
        self._received = self._bad = self._sig_rejects = self._sent = 0

    # -- hooks (override in a subclass) ------------------------------------------------------

    @property
    def port(self) -> int:
        """The UDP port the vehicle listens on (the one the OS chose when asked for port 0)."""
        return self.conn.port

    @property
    def listen_url(self) -> str:
        """`udpin:HOST:PORT` with the port actually bound."""
        return f"udpin:{self.conn.host}:{self.conn.port}"

    def handle_message(self, msg: Any, now_s: float) -> None:
        """A valid message that is not mission protocol. The communication layer ignores it."""

    def step(self, now_s: float) -> None:
        """Called at least every `step_period_s`, at most every `min_step_period_s`."""

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        """A mission of `mission_type` was accepted whole (or cleared: `items` empty)."""

    def rebooted(self, now_s: float) -> None:
        """Back from a reboot (now in MAV_STATE_BOOT)."""

    def reboot(self, now_s: float) -> None:
        """Restart as ArduPilot does after acknowledging a reboot command: silent, then booting."""
        self._silent_until_s = now_s + self.config.reboot_silence_s
        self._boot_until_s = self._silent_until_s + self.config.reboot_boot_s
        self.reboots += 1

    # -- state reported in HEARTBEAT ---------------------------------------------------------

    @property
    def booting(self) -> bool:
        return self.clock() < self._boot_until_s

    @property
    def base_mode(self) -> int:
        # What ArduCopter reports: custom mode on, stabilised, manual input, guided in the
        # autonomous modes, and the armed flag.
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.custom_mode in _GUIDED_MODES:
            mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return mode

    @property
    def system_status(self) -> int:
        if self.booting:
            return mavlink.MAV_STATE_BOOT
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    def heartbeat_message(self) -> Any:
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, self.base_mode, self.custom_mode, self.system_status, 3
        )

    # -- sending -----------------------------------------------------------------------------

    def send(self, msg: Any) -> None:
        """Send a message (signed if a key is set; subject to fault injection)."""
        self.mav.send(msg)

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.send(mavlink.MAVLink_statustext_message(severity, text[:50].encode("ascii", "replace")))

    def _write(self, datagram: bytes) -> None:
        self._sent += 1
        self.conn.write(datagram)  # to every GCS heard from recently; send errors are dropped there

    # -- the loop ----------------------------------------------------------------------------

    @property
    def stats(self) -> LinkStats:
        return LinkStats(
            received=self._received,
            bad_frames=self._bad,
            signature_rejects=self._sig_rejects,
            sent=self._sent,
            dropped_in=self._in_faults.dropped,
            dropped_out=self._out_faults.dropped,
        )

    def stop(self) -> None:
        """Ask `run` to return (thread-safe; also from a signal handler)."""
        self._stop.set()

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    def run(self, *, duration_s: float | None = None) -> None:
        """Serve until `stop()` (or for `duration_s`)."""
        end_s = None if duration_s is None else self.clock() + duration_s
        while not self._stop.is_set():
            now = self.clock()
            if end_s is not None and now >= end_s:
                return
            self.serve_once(self._sleep_s(now))

    def _sleep_s(self, now_s: float) -> float:
        deadlines = [self._next_heartbeat_s, now_s + self.step_period_s]
        if self._silent_until_s is not None:
            deadlines.append(self._silent_until_s)
        for deadline in (self.mission.next_deadline_s, self._in_faults.next_release_s, self._out_faults.next_release_s):
            if deadline is not None:
                deadlines.append(deadline)
        return max(0.0, min(deadlines) - now_s)

    def serve_once(self, timeout_s: float = 0.0) -> None:
        """One turn: wait up to `timeout_s` for datagrams, handle them, run timers and hooks."""
        try:
            readable, _, _ = select.select([self.conn], [], [], timeout_s)
        except (OSError, ValueError):  # socket closed under us (stop from another thread)
            self._stop.set()
            return
        now = self.clock()
        if self._silent_until_s is not None:
            if now < self._silent_until_s:
                for _ in range(256 if readable else 0):  # what reaches a restarting vehicle is lost
                    if not self._recv():
                        break
                return
            self._silent_until_s = None
            self._next_heartbeat_s = now  # the first heartbeat of the new boot, in BOOT
            self.rebooted(now)
        self.mission.booting = self.booting
        if readable:
            # a bounded batch, so a flood cannot starve heartbeats and timers
            for _ in range(256):
                data = self._recv()
                if not data:
                    break
                for datagram in self._in_faults.apply(data, now):
                    self._handle_datagram(datagram, now)
        for datagram in self._in_faults.release_due(now):
            self._handle_datagram(datagram, now)
        for datagram in self._out_faults.release_due(now):
            self._write(datagram)
        for msg in self.mission.poll(now):
            self.send(msg)
        if now >= self._next_heartbeat_s:
            self.send(self.heartbeat_message())
            self._next_heartbeat_s = now + self.config.heartbeat_period_s
        if now >= self._next_step_s:
            self._next_step_s = now + self.min_step_period_s
            self.step(now)

    def _recv(self) -> bytes:
        known = len(self.conn.clients)
        try:
            data = self.conn.recv()
        except OSError:
            return b""
        if len(self.conn.clients) > known:
            # A GCS we had not heard from: greet it now rather than at the next 1 Hz beat, so
            # it need not wait up to a second to learn who we are.
            self._next_heartbeat_s = self.clock()
        return data

    def _handle_datagram(self, datagram: bytes, now_s: float) -> None:
        if self._silent_until_s is not None:
            return  # the rest of a batch that held a reboot command
        good, bad = parse(self.mav, datagram)
        for frame in bad:
            if "signature" in str(getattr(frame, "reason", "")):
                self._sig_rejects += 1
            else:
                self._bad += 1
        for msg in good:
            self._received += 1
            if msg.get_type() in MISSION_MESSAGE_TYPES:
                for reply in self.mission.receive(msg, now_s):
                    self.send(reply)
            else:
                self.handle_message(msg, now_s)

    def _on_mission_change(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        log.info("vehicle %d: mission type %d now has %d items", self.config.sysid, mission_type, len(items))
        self.mission_changed(mission_type, items, now_s)
