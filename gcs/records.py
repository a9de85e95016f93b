"""Flight records: what one UAV flew, read from whichever log there is, in mission time.

One `FlightRecord` per flown UAV, from any of three sources:

- `sitl-mock`: the mock vehicle's JSONL flight log (`sitl_mock.log`), its own truth;
- `tlog`: MAVLink telemetry as a ground station recorded it (MAVProxy, QGroundControl, `gcs fly`):
  an 8-byte big-endian count of microseconds since 1970 before each frame;
- `dataflash`: the autopilot's own DataFlash log (`.BIN`), read with pymavlink's DFReader.

A record knows nothing of a plan: positions are WGS84 as logged, times are seconds from the
UAV's own mission start (t = 0; take-off comes before it, at negative times). `gcs.checks` puts
records in the plan's frame and checks them.

The mission start of a real log (`start_source` names the one used):

- tlog: the accepted COMMAND_ACK of MAV_CMD_MISSION_START that took the vehicle into AUTO (the
  GCS's own synchronised start, t = 0 of the plan); without one, the first HEARTBEAT in AUTO
  (custom mode 3) after one in another mode, armed. ArduCopter sends that heartbeat at once
  on the mode change: on the fleet flight of tests/data/ardupilot-sitl the two arrived 0.1 ms
  apart, and the ack placed on the vehicle's clock (below) fell within 2 ms of the switch to
  AUTO in the vehicle's DataFlash log.
- DataFlash: the MODE message switching to AUTO (ModeNum 3), stamped by the vehicle's clock;
  it holds no COMMAND_ACK.
- Several starts in one log: the last (as `sitl_mock.log.FlightLog.mission_start_s`), a flight
  restarted is judged from its restart.

Clocks. Positions come on the vehicle's boot clock (GLOBAL_POSITION_INT.time_boot_ms, DataFlash
TimeUS), free of the link's jitter. A tlog stamps everything else (acks, STATUSTEXT, heartbeats)
only with the time the GCS received it; those times are moved to the boot clock with the offset
receive time - boot time of the position messages around them (the boot clock's rate fitted:
a SITL's or the mock's speed-up), the median within 5 s: those messages share the link and its
delays with the rest, a stall (a burst of late ones) barely moves a median, and over 5 s the
clocks drift apart by a few ms at most (SITL's and the GCS's differed by 0.06%).

Events: the mission start; mode changes, arming, disarming; items started ("Mission: N ..." as
ArduPilot says it, MISSION_CURRENT); items completed (MISSION_ITEM_REACHED, and ArduPilot's own
"Reached command #N", which it sends for every NAV item while MISSION_ITEM_REACHED keeps only the
latest of items completed together); arrivals at an item's point (the mock's exact ones only);
wake-ups executed (the mock's script-message and relay events; on ArduPilot those that
`mission/ardupilot/wsn_wakeup.lua` reports: STATUSTEXT "WSN wake sensor N for W s", its
NAMED_VALUE_FLOAT (or _INT) "WSN_WAKE" = N, stamped with the vehicle's clock, and in a DataFlash
log the same text as MSG and its WSNW record); geofence breaches and their end (the mock's
`fence_breach` events, which name the polygon by its index in the fence; ArduCopter's texts
"Polygon fence breached" and "Fence breach cleared", and a tlog's FENCE_STATUS turning to
breached, stamped with its breach_time on the vehicle's clock, which name only the fence type:
the reports of one breach, until it is reported cleared, are one, the earliest kept).

A log cut mid-message (a vehicle or GCS killed, a copy interrupted) is read up to its last whole
message; `ended_at_s` says when that was and `ended_at_byte` where.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mission.errors import PlanFileError
from mission.geo import LocalFrame
from mission.items import NAV_COMMANDS, MissionItem, deg_to_e7
from sitl_mock import commands as mock_commands
from sitl_mock import flight as mock_flight
from sitl_mock.log import FlightLog, read_flight_log

SOURCE_MOCK = "sitl-mock"
SOURCE_TLOG = "tlog"
SOURCE_DATAFLASH = "dataflash"

EV_MISSION_START = "mission-start"
EV_MODE = "mode"  # value: the custom mode number; detail: its name
EV_ARMED = "armed"
EV_DISARMED = "disarmed"
EV_ITEM_STARTED = "item-started"  # seq: the autopilot began this item
EV_REACHED = "reached"  # seq: the autopilot completed this item (after its hold, for a hold)
EV_ARRIVED = "arrived"  # seq: at the item's point, exactly (a hold starts): the mock's only
EV_WAKE = "wake"  # sensor, value: window length (s) when known
EV_LAND_START = "land-start"
EV_LANDED = "landed"
EV_TEXT = "text"  # detail: a STATUSTEXT / MSG line as the autopilot sent it
#: The vehicle reported a geofence breach. value: the polygon's index in the fence (the mock's
#: log names it; an autopilot's messages do not: None); detail: what it said.
EV_FENCE_BREACH = "fence-breach"
EV_FENCE_CLEARED = "fence-cleared"

#: ArduCopter's custom mode numbers (HEARTBEAT.custom_mode, DataFlash MODE.ModeNum).
COPTER_AUTO = 3
COPTER_MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 16: "POSHOLD", 17: "BRAKE"}
#: What the wake-up script (mission/ardupilot/wsn_wakeup.lua) announces when it wakes a sensor
#: (STATUSTEXT, DataFlash MSG), and the NAMED_VALUE_FLOAT it sends with it (value: the sensor).
WAKE_TEXT = re.compile(r"WSN wake sensor (\d+) for ([0-9.]+) s")
WAKE_VALUE_NAME = "WSN_WAKE"
_ITEM_TEXT = re.compile(r"^Mission: (\d+) (\w+)")
_REACHED_TEXT = re.compile(r"^Reached command #(\d+)")
#: ArduCopter's texts of a new breach and of its end (Copter::fence_check: AC_Fence's fence names
#: and "breached", e.g. "Polygon fence breached", "Max Alt and Polygon fences breached").
_FENCE_BREACH_TEXT = re.compile(r"^((?:Max Alt|Circle|Polygon|Min Alt)(?:(?:, | and )(?:Max Alt|Circle|Polygon|Min Alt))* fences?) breached$")
_FENCE_CLEARED_TEXT = "Fence breach cleared"
#: ArduPilot's names of NAV items in "Mission: N NAME" (AP_Mission), for the current item when
#: the mission itself is not in the log.
_NAV_NAMES = frozenset({"WP", "SplineWP", "LoitTime", "LoitUnlim", "LoitTurns", "Takeoff", "Land", "RTL", "PayloadPlace"})
#: A DataFlash log's t = 0 (its only kind).
DF_START = "switch to AUTO (MODE message)"
#: ArduPilot DataFlash EV ids.
_DF_EV_ARMED, _DF_EV_DISARMED, _DF_EV_LAND_COMPLETE = 10, 11, 18
#: The boot-clock offset of a tlog event is the median within this of it (see the module doc).
_OFFSET_WINDOW_S = 5.0


@dataclass(frozen=True, kw_only=True)
class RecordEvent:
    """Something the log says happened, at t_s (mission time, s)."""

    t_s: float
    kind: str  # EV_*
    seq: int | None = None  # mission item
    sensor: int | None = None  # wake-ups
    value: float | None = None  # a wake-up's window (s), a mode's number
    detail: str = ""


@dataclass(frozen=True, kw_only=True)
class FlightRecord:
    """One UAV's flight as its log tells it. Sample arrays share one shape (K,), in time order.

    t_s: s from the UAV's mission start (negative before it); lat_deg, lon_deg: WGS84; alt_m:
    above home; ground_speed_mps: horizontal; seq: the current mission item (-1 unknown)."""

    uav_id: int
    source: str  # SOURCE_*
    path: str  # the file it was read from
    sysid: int
    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    ground_speed_mps: np.ndarray
    seq: np.ndarray
    events: tuple[RecordEvent, ...]
    mission: tuple[MissionItem, ...]  # as the log holds it (uploaded or flown); () when it has none
    #: the plan's propulsion model integrated by the vehicle (the mock), J from the log's start;
    #: None when the log has none (a real autopilot knows no such thing)
    propulsion_energy_j: np.ndarray | None = None
    #: what the battery monitor counted (BATTERY_STATUS, DataFlash BAT), J from its start; None: not logged
    battery_energy_j: np.ndarray | None = None
    home_lat_deg: float | None = None  # None when the log does not say
    home_lon_deg: float | None = None
    start_source: str  # what t = 0 is: "MISSION_START ack", "switch to AUTO (HEARTBEAT)", ...
    start_clock_s: float  # t = 0 on the log's own clock (vehicle boot s; the mock's simulated s)
    #: MISSION_START ack minus the switch to AUTO when the log holds both (s), else None
    start_gap_s: float | None = None
    ended_at_s: float | None = None  # a cut log: mission time of its last whole message; None: whole
    ended_at_byte: int | None = None  # ... and the byte after it

    def events_of(self, kind: str) -> list[RecordEvent]:
        return [e for e in self.events if e.kind == kind]

    @property
    def truncated(self) -> bool:
        return self.ended_at_byte is not None


def uav_from_name(path: str | Path) -> int | None:
    """N of a file named uav<N>.* (uav2.tlog, uav3.BIN, uav1.jsonl), else None."""
    m = re.match(r"^uav(\d+)(\.|$)", Path(path).name, flags=re.IGNORECASE)
    return int(m.group(1)) if m else None


def read_record(path: str | Path, *, uav_id: int, sysid: int | None = None) -> FlightRecord:
    """A log of any of the three kinds, told apart by its first bytes (the name may be anything).

    sysid: the vehicle's system id in a tlog holding several (default: uav_id when it is one of
    them, else the only vehicle)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            head = fh.readline(4096)
    except FileNotFoundError:
        raise PlanFileError(f"{p}: no such log file") from None
    except OSError as exc:
        raise PlanFileError(f"{p}: cannot read the log: {exc.strerror or exc}") from None
    if not head:
        raise PlanFileError(f"{p}: empty log file")
    if head[:2] == b"\xa3\x95":  # DataFlash's message header
        return read_dataflash(p, uav_id=uav_id)
    if head.lstrip()[:1] == b"{":
        if b'"sitl-mock-flight-log"' not in head:
            raise PlanFileError(f"{p}: JSON, but not a flight log (the mock's start with a sitl-mock-flight-log header line)")
        return read_mock_log(p, uav_id=uav_id)
    return read_tlog(p, uav_id=uav_id, sysid=sysid)


# --- shared ------------------------------------------------------------------------------


def _mode_name(mode: int) -> str:
    return COPTER_MODES.get(mode, f"mode {mode}")


def _text_events(t_s: float, text: str) -> list[RecordEvent]:
    """The events an autopilot text line stands for (beside the text itself)."""
    out = [RecordEvent(t_s=t_s, kind=EV_TEXT, detail=text)]
    m = _ITEM_TEXT.match(text)
    if m:
        out.append(RecordEvent(t_s=t_s, kind=EV_ITEM_STARTED, seq=int(m.group(1)), detail=m.group(2)))
    m = _REACHED_TEXT.match(text)
    if m:
        out.append(RecordEvent(t_s=t_s, kind=EV_REACHED, seq=int(m.group(1)), detail="text"))
    m = WAKE_TEXT.search(text)
    if m:
        out.append(RecordEvent(t_s=t_s, kind=EV_WAKE, sensor=int(m.group(1)), value=float(m.group(2)), detail="text"))
    if _FENCE_BREACH_TEXT.match(text.strip()):
        out.append(RecordEvent(t_s=t_s, kind=EV_FENCE_BREACH, detail=text.strip()))
    elif text.strip() == _FENCE_CLEARED_TEXT:
        out.append(RecordEvent(t_s=t_s, kind=EV_FENCE_CLEARED, detail=text.strip()))
    return out


def _dedupe_fence(events: list[RecordEvent]) -> list[RecordEvent]:
    """One breach per report: a breach that names no polygon (a text, a FENCE_STATUS) while the
    last one has not been reported cleared, or within a second of it, is that breach (the first
    kept: a tlog's text comes a link's delay after the FENCE_STATUS stamped on the vehicle's
    clock); a breach that names its polygon (the mock's) is never merged away."""
    out: list[RecordEvent] = []
    open_, last_s = False, -math.inf
    for e in sorted(events, key=lambda e: e.t_s):
        if e.kind == EV_FENCE_CLEARED:
            open_ = False
        elif e.kind == EV_FENCE_BREACH:
            if e.value is None and (open_ or e.t_s - last_s <= 1.0):
                continue
            open_, last_s = True, e.t_s
        out.append(e)
    return out


def _dedupe_wakes(events: list[RecordEvent]) -> list[RecordEvent]:
    """One wake-up per announcement: the script's text and its named value (or a repeated text)
    for one sensor within a second are the same wake-up, the first kept."""
    out: list[RecordEvent] = []
    last: dict[int, float] = {}
    for e in sorted(events, key=lambda e: e.t_s):
        if e.kind == EV_WAKE and e.sensor is not None:
            if e.sensor in last and e.t_s - last[e.sensor] <= 1.0:
                continue
            last[e.sensor] = e.t_s
        out.append(e)
    return out


def _current_seq(t_s: np.ndarray, events: Sequence[RecordEvent], mission: Sequence[MissionItem]) -> np.ndarray:
    """The current NAV item at every sample time, from the items started (-1 before the first)."""
    nav = {it.seq for it in mission if it.command in NAV_COMMANDS}
    starts = [
        e for e in events
        if e.kind == EV_ITEM_STARTED and e.seq is not None and (e.seq in nav if nav else e.detail in _NAV_NAMES or e.detail == "")
    ]
    if not starts:
        return np.full(t_s.shape, -1, dtype=int)
    st = np.array([e.t_s for e in starts])
    sq = np.array([e.seq for e in starts], dtype=int)
    idx = np.searchsorted(st, t_s, side="right") - 1
    return np.where(idx >= 0, sq[np.maximum(idx, 0)], -1)


def _interp_or_none(t_s: np.ndarray, at_s: Sequence[float], values: Sequence[float]) -> np.ndarray | None:
    if not at_s:
        return None
    return np.interp(t_s, np.asarray(at_s, float), np.asarray(values, float))


def _last_complete_mission(missions: Sequence[tuple[float, tuple[MissionItem, ...]]], before_s: float) -> tuple[MissionItem, ...]:
    held: tuple[MissionItem, ...] = ()
    for t, items in missions:
        if t <= before_s:
            held = items
    return held


# --- the mock's flight log ---------------------------------------------------------------


def read_mock_log(path: str | Path, *, uav_id: int) -> FlightRecord:
    """The mock vehicle's JSONL log. Its writer ends every line with a newline and flushes it, so
    a file not ending in one was cut in the middle of its last line (which the reader skips)."""
    p = Path(path)
    log = read_flight_log(p)
    data = p.read_bytes()
    cut = not data.endswith(b"\n")
    record = record_from_flight_log(log, uav_id=uav_id, path=str(p))
    if not cut:
        return record
    times = ([float(log.t_s[-1])] if log.t_s.size else []) + [e.t_s for e in log.events]
    last_t = max(times, default=record.start_clock_s)
    return replace(record, ended_at_s=last_t - record.start_clock_s, ended_at_byte=data.rfind(b"\n") + 1)


def record_from_flight_log(log: FlightLog, *, uav_id: int, path: str = "", start_s: float | None = None) -> FlightRecord:
    """A `sitl_mock.log.FlightLog` as a record.

    The track is the samples (every 0.1 simulated s) plus the vertices: the mission start and
    every arrival and item completion at their exact times and places from the log's events.
    Interpolating samples alone cuts the corners where the plan changes speed or stops at a slot
    boundary: a stop from 20 m/s between two samples 0.1 s apart reads up to 20 x 0.1 / 4 =
    0.5 m off, on the boundary that range and separation check. With the vertices the track is
    exact where speeds step (no acceleration limit) and off by a t^2 / 8 between samples under a
    bounded one. Speed and energy at a vertex are interpolated from the samples.

    start_s: t = 0 on the log's clock (the simulated instant of a common start, when the logs
    share a time base); by default the vehicle's own mission start."""
    mf = mock_flight
    if log.mission_start_s is None:
        raise PlanFileError(f"{path or f'uav {uav_id}'}: the flight log has no mission start")
    own_start = float(log.mission_start_s)
    start = own_start if start_s is None else float(start_s)
    kinds = {mf.EV_MISSION_START: EV_MISSION_START, mf.EV_ITEM_STARTED: EV_ITEM_STARTED, mf.EV_ARRIVED: EV_ARRIVED, mf.EV_ITEM_REACHED: EV_REACHED,
             mf.EV_LAND_START: EV_LAND_START, mf.EV_LANDED: EV_LANDED}
    switches = {mock_commands.EV_ARMED: EV_ARMED, mock_commands.EV_DISARMED: EV_DISARMED}
    events: list[RecordEvent] = []
    # The wake-up script's own record of each window it opened (its WSNW log line) is what the
    # payload saw; the mission's wake-up items are, when no script ran (or it opened none).
    script_wakes = [
        RecordEvent(t_s=e.t_s - start, kind=EV_WAKE, sensor=int(round(e.params[0])), value=float(e.params[1]), detail="WSNW")
        for e in log.events
        if e.kind == mock_commands.EV_SCRIPT_LOG and e.detail.startswith("WSNW ") and len(e.params) >= 4 and e.params[3] >= 0.5 and e.t_s >= own_start
    ]
    events += script_wakes
    for e in log.events:
        t = e.t_s - start
        if e.kind in kinds:
            if e.kind in (mf.EV_ITEM_STARTED, mf.EV_ARRIVED, mf.EV_ITEM_REACHED, mf.EV_LAND_START) and e.t_s < own_start:
                continue  # a take-off's, not the mission's
            events.append(RecordEvent(t_s=t, kind=kinds[e.kind], seq=e.seq))
        elif e.kind == mf.EV_SCRIPT_MESSAGE and e.params and e.t_s >= own_start and not script_wakes:
            # DO_SEND_SCRIPT_MESSAGE: id (param1) is the sensor, param2 the window
            window = float(e.params[1]) if len(e.params) > 1 else None
            events.append(RecordEvent(t_s=t, kind=EV_WAKE, sensor=int(round(e.params[0])), value=window, seq=e.seq))
        elif e.kind == mf.EV_RELAY and len(e.params) >= 2 and e.params[1] >= 0.5 and e.t_s >= own_start:
            # DO_SET_RELAY on: instance (param1) is sensor - 1
            events.append(RecordEvent(t_s=t, kind=EV_WAKE, sensor=int(round(e.params[0])) + 1, seq=e.seq))
        elif e.kind in switches:
            events.append(RecordEvent(t_s=t, kind=switches[e.kind], detail=e.detail))
        elif e.kind == mock_commands.EV_MODE:
            events.append(RecordEvent(t_s=t, kind=EV_MODE, value=float(e.params[0]) if e.params else None, detail=e.detail))
        elif e.kind == mock_commands.EV_FENCE_BREACH:
            # params: fence type bit, polygon index (-1: not a polygon), inclusion, m beyond
            polygon = int(e.params[1]) if len(e.params) > 1 and e.params[1] >= 0 else None
            events.append(RecordEvent(t_s=t, kind=EV_FENCE_BREACH, value=None if polygon is None else float(polygon), detail=e.detail))
        elif e.kind == mock_commands.EV_FENCE_CLEARED:
            events.append(RecordEvent(t_s=t, kind=EV_FENCE_CLEARED, detail=e.detail))
    # Event positions are in the vehicle's own frame (its home); the vehicle's geodesy
    # (sitl_mock.frame.local_frame is mission.geo's) takes them to WGS84.
    vertices = [e for e in log.events if e.kind in (mf.EV_MISSION_START, mf.EV_ARRIVED, mf.EV_ITEM_REACHED) and e.t_s >= own_start]
    t, lat, lon = log.t_s, log.lat_deg, log.lon_deg
    alt, speed, energy, seq = log.alt_m, log.speed_mps, log.energy_j, log.seq
    if vertices and t.size:
        own = LocalFrame(lat0_deg=log.home_lat_deg, lon0_deg=log.home_lon_deg)
        ll = np.asarray(own.to_wgs84(np.array([[e.x_m, e.y_m] for e in vertices], dtype=float)), dtype=float).reshape(-1, 2)
        ev_t = np.array([e.t_s for e in vertices], dtype=float)
        order = np.argsort(np.concatenate([t, ev_t]), kind="stable")
        before = np.maximum(np.searchsorted(t, ev_t, side="right") - 1, 0)
        lat = np.concatenate([lat, ll[:, 0]])[order]
        lon = np.concatenate([lon, ll[:, 1]])[order]
        alt = np.concatenate([alt, [e.alt_m for e in vertices]])[order]
        speed = np.concatenate([speed, np.interp(ev_t, t, speed)])[order]
        energy = np.concatenate([energy, np.interp(ev_t, t, energy)])[order]
        seq = np.concatenate([seq, seq[before]])[order]
        t = np.concatenate([t, ev_t])[order]
    return FlightRecord(
        uav_id=uav_id,
        source=SOURCE_MOCK,
        path=path,
        sysid=int(log.sysid),
        t_s=np.asarray(t, float) - start,
        lat_deg=np.asarray(lat, float),
        lon_deg=np.asarray(lon, float),
        alt_m=np.asarray(alt, float),
        ground_speed_mps=np.asarray(speed, float),
        seq=np.asarray(seq, int),
        events=tuple(sorted(events, key=lambda e: e.t_s)),
        mission=tuple(log.mission_at(start)),
        propulsion_energy_j=np.asarray(energy, float),
        home_lat_deg=float(log.home_lat_deg),
        home_lon_deg=float(log.home_lon_deg),
        start_source="the mock's mission_start event" if start_s is None else "the common start of the replay",
        start_clock_s=start,
    )


# --- MAVLink telemetry logs (.tlog) ------------------------------------------------------


def _tlog_messages(path: Path) -> tuple[list[Any], int, int]:
    """Every whole message of a tlog, in file order, with the byte after the last whole one and
    the file's size. Parsed as MAVLink 2 `ardupilotmega` (which reads MAVLink 1 frames too),
    never the dialect pymavlink's environment variables would pick."""
    from pymavlink import mavutil

    from mission.mavlink2 import new_mavlink

    conn = mavutil.mavlogfile(str(path), robust_parsing=True)
    conn.mav = new_mavlink(255, 0, file=conn)
    conn.mav.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False  # no auto-detection: it rewrites os.environ and the MAVLink object
    out = []
    end = 0
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            out.append(msg)
            end = conn.f.tell()
    finally:
        conn.close()
    return out, end, conn.filesize


def _vehicle_sysid(path: Path, msgs: Sequence[Any], uav_id: int, sysid: int | None) -> int:
    counts: dict[int, int] = {}
    for m in msgs:
        if m.get_type() == "GLOBAL_POSITION_INT":
            counts[m.get_srcSystem()] = counts.get(m.get_srcSystem(), 0) + 1
    if not counts:
        raise PlanFileError(f"{path}: no GLOBAL_POSITION_INT in the telemetry log (is it a .tlog of a flight?)")
    if sysid is not None:
        if sysid not in counts:
            raise PlanFileError(f"{path}: no positions from system id {sysid} (the log has {', '.join(map(str, sorted(counts)))})")
        return sysid
    if len(counts) == 1:
        return next(iter(counts))
    if uav_id in counts:
        return uav_id
    raise PlanFileError(f"{path}: telemetry of several vehicles (system ids {', '.join(map(str, sorted(counts)))}) and none is {uav_id}: split the log per vehicle")


class _BootClock:
    """GCS receive times -> the vehicle's boot clock (see the module doc).

    The boot clock runs at `rate` vehicle seconds per wall second: 1 for a real vehicle, the
    speed-up for a simulator run faster than real time."""

    def __init__(self, wall_s: np.ndarray, boot_s: np.ndarray) -> None:
        order = np.argsort(wall_s, kind="stable")
        self.wall = wall_s[order]
        span = float(self.wall[-1] - self.wall[0]) if self.wall.size > 1 else 0.0
        self.rate = float(np.polyfit(self.wall - self.wall[0], boot_s[order], 1)[0]) if span > 1.0 else 1.0
        if not (math.isfinite(self.rate) and self.rate > 0):
            self.rate = 1.0
        # in boot seconds; a link delay d adds rate x d
        self.offset = self.rate * (self.wall - self.wall[0]) - boot_s[order]

    def boot_s(self, wall_s: float) -> float:
        lo = int(np.searchsorted(self.wall, wall_s - _OFFSET_WINDOW_S))
        hi = int(np.searchsorted(self.wall, wall_s + _OFFSET_WINDOW_S, side="right"))
        if hi <= lo:  # nothing near: the nearest position message's offset
            k = min(max(int(np.searchsorted(self.wall, wall_s)), 0), self.wall.size - 1)
            off = float(self.offset[k])
        else:
            off = float(np.median(self.offset[lo:hi]))
        return self.rate * (wall_s - float(self.wall[0])) - off


def read_tlog(path: str | Path, *, uav_id: int, sysid: int | None = None) -> FlightRecord:
    """A MAVLink telemetry log as a record (see the module doc for the clocks and the start)."""
    p = Path(path)
    try:
        msgs, end_byte, size = _tlog_messages(p)
    except OSError as exc:
        raise PlanFileError(f"{p}: cannot read the telemetry log: {exc.strerror or exc}") from None
    if not msgs:
        raise PlanFileError(f"{p}: no MAVLink messages: not a telemetry log (.tlog)")
    vid = _vehicle_sysid(p, msgs, uav_id, sysid)

    pos_wall, pos = [], []
    for m in msgs:
        if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == vid:
            if m.lat == 0 and m.lon == 0:
                continue  # what ArduPilot sends before it has a position: none, not (0, 0)
            pos_wall.append(m._timestamp)
            pos.append((m.time_boot_ms / 1000.0, m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1000.0, math.hypot(m.vx, m.vy) / 100.0))
    if not pos:
        raise PlanFileError(f"{p}: GLOBAL_POSITION_INT without a position (lat = lon = 0) all through: the vehicle never had a fix")
    arr = np.array(pos, dtype=float)
    wall = np.array(pos_wall, dtype=float)
    # A reboot restarts time_boot_ms: only the last boot's positions (and what came after it) count.
    resets = np.flatnonzero(np.diff(arr[:, 0]) < -1.0)
    first_wall = -math.inf
    if resets.size:
        cut = int(resets[-1]) + 1
        first_wall = float(wall[cut])
        arr, wall = arr[cut:], wall[cut:]
    clock = _BootClock(wall, arr[:, 0])
    order = np.argsort(arr[:, 0], kind="stable")
    arr = arr[order]
    keep = np.concatenate([[True], np.diff(arr[:, 0]) > 0])  # a message recorded twice counts once
    arr = arr[keep]

    acks: list[float] = []
    heartbeats: list[tuple[float, int, bool]] = []
    raw_events: list[tuple[float, RecordEvent]] = []  # (boot s, event with t_s unset)
    battery: list[tuple[float, float]] = []
    home: tuple[float, float] | None = None
    missions: list[tuple[float, tuple[MissionItem, ...]]] = []
    session: dict[int, MissionItem] = {}
    session_count = -1
    current = -1
    fence_breached = False
    for m in msgs:
        if m._timestamp < first_wall:
            continue
        kind = m.get_type()
        src = m.get_srcSystem()
        to_vehicle = getattr(m, "target_system", None) == vid and src != vid
        if src != vid and not (to_vehicle and kind in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM")):
            continue
        if kind == "GLOBAL_POSITION_INT":
            continue
        b = clock.boot_s(m._timestamp)
        if kind == "HEARTBEAT":
            if m.get_srcComponent() == 1 or m.autopilot != 8:  # the autopilot's, not a companion's or a GCS's
                heartbeats.append((b, int(m.custom_mode), bool(m.base_mode & 128)))
        elif kind == "COMMAND_ACK":
            if m.command == 300 and m.result == 0:  # MAV_CMD_MISSION_START, MAV_RESULT_ACCEPTED
                acks.append(b)
        elif kind == "STATUSTEXT":
            raw_events += [(b, e) for e in _text_events(0.0, str(m.text))]
        elif kind in ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT"):
            if str(m.name).rstrip("\0") == WAKE_VALUE_NAME:
                # stamped on the vehicle's clock: no receive-time mapping needed
                raw_events.append((m.time_boot_ms / 1000.0, RecordEvent(t_s=0.0, kind=EV_WAKE, sensor=int(round(m.value)), detail="named value")))
        elif kind == "MISSION_ITEM_REACHED":
            raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_REACHED, seq=int(m.seq))))
        elif kind == "MISSION_CURRENT":
            if int(m.seq) != current:  # streamed: only a change starts an item
                current = int(m.seq)
                raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_ITEM_STARTED, seq=current)))
        elif kind == "BATTERY_STATUS":
            if m.energy_consumed >= 0 and getattr(m, "id", 0) == 0:
                battery.append((b, m.energy_consumed * 100.0))  # hJ
        elif kind == "HOME_POSITION":
            home = (m.latitude / 1e7, m.longitude / 1e7)
        elif kind == "FENCE_STATUS":
            # streamed while a fence is enabled: a breach starts where breach_status turns 1, at
            # breach_time (the vehicle's clock, ms: no receive-time mapping needed)
            if m.breach_status and not fence_breached:
                at = m.breach_time / 1000.0 if m.breach_time > 0 else b
                raw_events.append((at, RecordEvent(t_s=0.0, kind=EV_FENCE_BREACH, detail=f"FENCE_STATUS breach_type {int(m.breach_type)}, count {int(m.breach_count)}")))
            elif fence_breached and not m.breach_status:
                raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_FENCE_CLEARED, detail="FENCE_STATUS")))
            fence_breached = bool(m.breach_status)
        elif kind == "MISSION_COUNT" and getattr(m, "mission_type", 0) == 0:
            session, session_count = {}, int(m.count)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and getattr(m, "mission_type", 0) == 0 and session_count > 0:
            item = MissionItem.from_mavlink(m)
            if item.seq < session_count:
                session[item.seq] = item
                if len(session) == session_count:
                    missions.append((b, tuple(session[k] for k in range(session_count))))
                    session, session_count = {}, -1

    # Mode changes, arming, disarming, from the heartbeats.
    autos: list[float] = []
    prev: tuple[int, bool] | None = None
    for b, mode, armed in heartbeats:
        if prev is None or mode != prev[0]:
            raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_MODE, value=float(mode), detail=_mode_name(mode))))
            if mode == COPTER_AUTO and armed and prev is not None:
                autos.append(b)
        if prev is not None and armed != prev[1]:
            raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_ARMED if armed else EV_DISARMED)))
        prev = (mode, armed)

    def mode_before(b: float) -> int | None:
        seen = [mode for hb, mode, _ in heartbeats if hb < b]
        return seen[-1] if seen else None

    starting = [b for b in acks if mode_before(b) != COPTER_AUTO]
    if starting:
        start, how = starting[-1], "MISSION_START ack"
        after = [a for a in autos if a >= start - 1.0]
        gap = start - after[0] if after and abs(after[0] - start) <= 2.0 else None
    elif autos:
        start, how, gap = autos[-1], "switch to AUTO (HEARTBEAT)", None
    else:
        raise PlanFileError(f"{p}: no mission start (no accepted MISSION_START and no switch to AUTO): not a log of a mission flight")
    events = [RecordEvent(t_s=0.0, kind=EV_MISSION_START, detail=how)]
    events += [_at(e, b - start) for b, e in raw_events]
    events = _dedupe_fence(_dedupe_wakes(events))
    mission = _last_complete_mission(missions, start)
    t = arr[:, 0] - start
    last_wall = float(msgs[-1]._timestamp)
    cut = end_byte < size
    return FlightRecord(
        uav_id=uav_id,
        source=SOURCE_TLOG,
        path=str(p),
        sysid=vid,
        t_s=t,
        lat_deg=arr[:, 1],
        lon_deg=arr[:, 2],
        alt_m=arr[:, 3],
        ground_speed_mps=arr[:, 4],
        seq=_current_seq(t, events, mission),
        events=tuple(events),
        mission=mission,
        battery_energy_j=_interp_or_none(t, [b - start for b, _ in battery], [e for _, e in battery]),
        home_lat_deg=None if home is None else home[0],
        home_lon_deg=None if home is None else home[1],
        start_source=how,
        start_clock_s=start,
        start_gap_s=gap,
        ended_at_s=clock.boot_s(last_wall) - start if cut else None,
        ended_at_byte=end_byte if cut else None,
    )


def _at(e: RecordEvent, t_s: float) -> RecordEvent:
    return replace(e, t_s=t_s)


# --- DataFlash logs (.BIN) ---------------------------------------------------------------


def _dataflash_end(reader: Any) -> int:
    """The byte after the last whole message. DFReader indexes every message start when it opens
    a log (`offsets`, per type), the one a cut file ends inside included."""
    end = 0
    for kind, starts in enumerate(reader.offsets):
        fmt = reader.formats.get(kind)
        if fmt is None:
            continue
        for start in reversed(starts):
            if start + fmt.len <= reader.data_len:
                end = max(end, start + fmt.len)
                break
    return end


def read_dataflash(path: str | Path, *, uav_id: int) -> FlightRecord:
    """An ArduPilot DataFlash log as a record: POS (position, 10 Hz), PSCN/PSCE (velocity; GPS
    speed without them), MODE, EV, MSG, CMD (the mission), BAT, WSNW (the wake-up script's).
    TimeUS is the boot clock."""
    from pymavlink import DFReader

    p = Path(path)
    try:
        reader = DFReader.DFReader_binary(str(p))
    except (OSError, ValueError, IndexError, struct.error) as exc:
        raise PlanFileError(f"{p}: cannot read the DataFlash log: {exc}") from None
    wanted = ["POS", "PSCN", "PSCE", "GPS", "MODE", "EV", "MSG", "CMD", "BAT", "WSNW", "PARM"]
    sysid = uav_id  # the UAV's, unless the log says SYSID_THISMAV
    pos: list[tuple[float, float, float, float]] = []
    vel: dict[str, list[tuple[float, float]]] = {"PSCN": [], "PSCE": []}
    gps: list[tuple[float, float]] = []
    modes: list[tuple[float, int]] = []
    raw_events: list[tuple[float, RecordEvent]] = []
    battery: list[tuple[float, float]] = []
    armed_at: list[float] = []
    missions: list[tuple[float, tuple[MissionItem, ...]]] = []
    block: dict[int, MissionItem] = {}
    last_us = 0.0
    try:
        while True:
            try:
                msg = reader.recv_match(type=wanted)
            except (ValueError, IndexError, struct.error):  # a message cut by the end of the file
                break
            if msg is None:
                break
            kind = msg.get_type()
            us = float(getattr(msg, "TimeUS", last_us))
            last_us = max(last_us, us)
            b = us / 1e6
            if kind == "POS":
                pos.append((b, float(msg.Lat), float(msg.Lng), float(msg.RelHomeAlt)))
            elif kind in vel:
                vel[kind].append((b, float(msg.VN if kind == "PSCN" else msg.VE)))
            elif kind == "GPS":
                if getattr(msg, "I", 0) == 0:
                    gps.append((b, float(msg.Spd)))
            elif kind == "MODE":
                mode = int(msg.ModeNum if hasattr(msg, "ModeNum") else msg.Mode)
                modes.append((b, mode))
                raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_MODE, value=float(mode), detail=_mode_name(mode))))
            elif kind == "EV":
                if msg.Id == _DF_EV_ARMED:
                    armed_at.append(b)
                    raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_ARMED)))
                elif msg.Id == _DF_EV_DISARMED:
                    raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_DISARMED)))
                elif msg.Id == _DF_EV_LAND_COMPLETE:
                    raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_LANDED)))
            elif kind == "MSG":
                raw_events += [(b, e) for e in _text_events(0.0, str(msg.Message))]
            elif kind == "CMD":
                item = MissionItem(
                    seq=int(msg.CNum),
                    command=int(msg.CId),
                    frame=int(getattr(msg, "Frame", 3)),
                    param1=float(msg.Prm1),
                    param2=float(msg.Prm2),
                    param3=float(msg.Prm3),
                    param4=float(msg.Prm4),
                    x=deg_to_e7(float(msg.Lat)),
                    y=deg_to_e7(float(msg.Lng)),
                    z=float(msg.Alt),
                )
                total = int(msg.CTot)
                if item.seq == 0:
                    block = {}
                if len(block) < total and item.seq == len(block):  # the mission written out whole
                    block[item.seq] = item
                    if len(block) == total:
                        missions.append((b, tuple(block[k] for k in range(total))))
                else:  # a command logged as it runs
                    raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_ITEM_STARTED, seq=item.seq)))
            elif kind == "WSNW":
                if int(msg.On) == 1:  # the window opening (0: its end)
                    raw_events.append((b, RecordEvent(t_s=0.0, kind=EV_WAKE, sensor=int(msg.Sensor), value=float(msg.Win), detail="WSNW")))
            elif kind == "PARM":
                if str(msg.Name) == "SYSID_THISMAV":
                    sysid = int(msg.Value)
            elif kind == "BAT":
                if getattr(msg, "Inst", 0) == 0:
                    battery.append((b, float(msg.EnrgTot) * 3600.0))  # Wh
        end_byte = _dataflash_end(reader)
        size = reader.data_len
    finally:
        reader.close()
    if not pos:
        raise PlanFileError(f"{p}: no POS messages: not the DataFlash log of a flight (LOG_BITMASK must log position)")
    autos = [b for k, (b, mode) in enumerate(modes) if mode == COPTER_AUTO and (k == 0 or modes[k - 1][1] != COPTER_AUTO)]
    autos = [b for b in autos if any(a <= b for a in armed_at)] or autos
    if not autos:
        raise PlanFileError(f"{p}: no mission start (no switch to AUTO in its MODE messages): not a log of a mission flight")
    start = autos[-1]
    arr = np.array(pos, dtype=float)
    arr = arr[np.argsort(arr[:, 0], kind="stable")]
    tb = arr[:, 0]
    if vel["PSCN"] and vel["PSCE"]:
        vn = np.array(vel["PSCN"])
        ve = np.array(vel["PSCE"])
        speed = np.hypot(np.interp(tb, vn[:, 0], vn[:, 1]), np.interp(tb, ve[:, 0], ve[:, 1]))
    elif gps:
        g = np.array(gps)
        speed = np.interp(tb, g[:, 0], g[:, 1])
    else:
        speed = np.full(tb.shape, np.nan)
    events = [RecordEvent(t_s=0.0, kind=EV_MISSION_START, detail=DF_START)]
    events += [_at(e, b - start) for b, e in raw_events]
    events = _dedupe_fence(_dedupe_wakes(events))
    mission = _last_complete_mission(missions, start)
    home: tuple[float, float] | None = None
    if mission and (mission[0].x, mission[0].y) != (0, 0):
        home = (mission[0].lat_deg, mission[0].lon_deg)
    elif armed_at:  # ArduPilot sets home where it arms: the arming before the start
        armed = max((a for a in armed_at if a <= start), default=armed_at[0])
        k = min(int(np.searchsorted(tb, armed)), tb.size - 1)
        home = (float(arr[k, 1]), float(arr[k, 2]))
    t = tb - start
    cut = end_byte < size
    return FlightRecord(
        uav_id=uav_id,
        source=SOURCE_DATAFLASH,
        path=str(p),
        sysid=sysid,
        t_s=t,
        lat_deg=arr[:, 1],
        lon_deg=arr[:, 2],
        alt_m=arr[:, 3],
        ground_speed_mps=speed,
        seq=_current_seq(t, events, mission),
        events=tuple(events),
        mission=mission,
        battery_energy_j=_interp_or_none(t, [b - start for b, _ in battery], [e for _, e in battery]),
        home_lat_deg=None if home is None else home[0],
        home_lon_deg=None if home is None else home[1],
        start_source=DF_START,
        start_clock_s=start,
        ended_at_s=last_us / 1e6 - start if cut else None,
        ended_at_byte=end_byte if cut else None,
    )

