"""Fly a fleet: the flight driver that `gcs fly` (real vehicles) and `gcs replay` (mock vehicles,
or ArduPilot's own SITL) share.

One select loop over one link per vehicle (`Fleet.pump`) keeps what each vehicle last said
(`VehicleState`), records every frame both ways into a `.tlog` per vehicle, and sends our GCS
heartbeat at 1 Hz. On top of it, the phases of a flight:

1. `preflight`: per vehicle, each check named: heartbeat (and not BOOT), GPS 3D fix, the
   autopilot's own pre-arm state (SYS_STATUS's pre-arm bit and sensor health; PreArm
   STATUSTEXTs), battery, home within `home_tolerance_m` of the UAV's launch point. Nothing
   is armed when one fails.
2. `start`: GUIDED, arm, take off to the mission altitude, wait until every UAV is at altitude,
   then MISSION_START to all in one pass: the plan's t = 0. The spread between the vehicles'
   acknowledgements is measured.
3. `monitor`: until every UAV is at its landing point (or landed): a status line per UAV at
   about 1 Hz (`status_rows`), and the faults: a vehicle silent for longer than
   `link_timeout_s`, a mode change not ours (a pilot took over, or a failsafe switched mode), an
   autopilot failsafe message, or Ctrl-C. A fault sends every other vehicle the abort action
   (`brake`, `loiter`, `rtl`, `land`) and recording goes on, so the record of what was flown
   survives for the check.

The mission time of a vehicle is counted from its own MISSION_START acknowledgement.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link
from gcs.tlog import TlogWriter
from mission.errors import PlannerError
from mission.geo import LocalFrame, geodesic_distance_m
from mission.items import MAV_CMD_NAV_LAND, NAV_COMMANDS, MissionItem
from mission.plan import Plan

Progress = Callable[[str], None]

AUTO = mavlink.COPTER_MODE_AUTO
GUIDED = mavlink.COPTER_MODE_GUIDED
#: What `--abort` sends the vehicles that are still flying (ArduCopter custom modes).
ABORT_MODES = {"brake": mavlink.COPTER_MODE_BRAKE, "loiter": mavlink.COPTER_MODE_LOITER, "rtl": mavlink.COPTER_MODE_RTL, "land": mavlink.COPTER_MODE_LAND}
MODE_NAMES = {v: k.upper() for k, v in ABORT_MODES.items()} | {AUTO: "AUTO", GUIDED: "GUIDED", mavlink.COPTER_MODE_STABILIZE: "STABILIZE"}

#: SYS_STATUS bit of ArduPilot's own pre-arm checks (MAV_SYS_STATUS_PREARM_CHECK).
PREARM_BIT = 0x10000000
#: STATUSTEXT words that mean the autopilot took action on its own.
FAILSAFE_WORDS = ("failsafe", "crash", "ekf variance", "fence breach")

#: REQUEST_DATA_STREAM groups and rates: EXTENDED_STATUS holds SYS_STATUS, GPS_RAW_INT and
#: MISSION_CURRENT; POSITION holds GLOBAL_POSITION_INT; EXTRA1 ATTITUDE (the tlog's, for a look).
STREAMS_HZ = (
    (mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, 2),
    (mavlink.MAV_DATA_STREAM_POSITION, 10),
    (mavlink.MAV_DATA_STREAM_EXTRA1, 4),
    (mavlink.MAV_DATA_STREAM_EXTRA3, 2),  # EKF_STATUS_REPORT
)
#: EKF_STATUS_REPORT flags an autopilot needs before it arms in GUIDED: an absolute horizontal
#: position and a velocity, not the constant-position fallback (ArduCopter: "Need Position Estimate").
EKF_NEEDED = mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_POS_HORIZ_ABS

MAV_CMD_REQUEST_MESSAGE = 512
HOME_POSITION_ID = mavlink.MAVLINK_MSG_ID_HOME_POSITION


class FlightError(PlannerError):
    """The fleet could not be flown as asked (a refusal, a timeout): exit status 1."""

    exit_status = 1


@dataclass
class VehicleState:
    """What the GCS knows of one vehicle from its telemetry (mutable; wall times monotonic)."""

    heard_s: float | None = None  # last message of any kind
    heartbeat: bool = False
    armed: bool = False
    custom_mode: int = -1
    system_status: int = 0
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    rel_alt_m: float = 0.0
    ground_speed_mps: float = 0.0
    current_seq: int = 0
    reached: set[int] = field(default_factory=set)
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)  # command -> (result, when)
    texts: list[tuple[float, int, str]] = field(default_factory=list)  # (when, severity, text)
    alarms: list[tuple[float, str]] = field(default_factory=list)  # failsafe texts (when, text), sorted at arrival
    gps_fix: int = 0
    satellites: int = 0
    sensors: tuple[int, int, int] | None = None  # SYS_STATUS present, enabled, health
    battery_pct: int | None = None
    voltage_v: float | None = None
    home: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m AMSL
    ekf_flags: int | None = None  # EKF_STATUS_REPORT, ArduPilot's


@dataclass
class FleetVehicle:
    """One UAV of the fleet: its plan id, the link to it and its mission (item 0 is home).
    `sysid` 0: the first vehicle heard on the link."""

    uav_id: int
    sysid: int
    url: str
    mission: list[MissionItem]
    launch_deg: tuple[float, float]
    link: Link | None = None
    tlog: TlogWriter | None = None
    state: VehicleState = field(default_factory=VehicleState)
    start_s: float | None = None  # wall time of its MISSION_START acknowledgement

    @property
    def end_seq(self) -> int | None:
        """The item whose completion ends the mission period: the last NAV item before NAV_LAND
        (the waypoint at the landing point), or the last NAV item when there is no landing."""
        nav = [it.seq for it in self.mission if it.seq > 0 and it.command in NAV_COMMANDS]
        land = [it.seq for it in self.mission if it.command == MAV_CMD_NAV_LAND]
        if land:
            before = [s for s in nav if s < land[0]]
            return before[-1] if before else land[0]
        return nav[-1] if nav else None

    @property
    def done(self) -> bool:
        return self.end_seq is None or self.end_seq in self.state.reached

    @property
    def label(self) -> str:
        return f"uav {self.uav_id}"


@dataclass(frozen=True, kw_only=True)
class PreflightCheck:
    uav_id: int
    name: str  # "heartbeat", "gps", "prearm", "battery", "home", "mission", "parameters"
    passed: bool
    detail: str


@dataclass(frozen=True, kw_only=True)
class Fault:
    uav_id: int | None  # None: the operator (Ctrl-C)
    kind: str  # "silent", "mode", "failsafe", "interrupt"
    detail: str
    t_s: float  # mission time of the first vehicle's start when it happened


@dataclass(frozen=True, kw_only=True)
class PreflightLimits:
    gps_fix: int = 3  # GPS_FIX_TYPE_3D_FIX
    min_battery_pct: int = 30
    home_tolerance_m: float = 5.0
    wait_s: float = 60.0  # how long to wait for a fix, a home and a pre-arm pass


class Fleet:
    """Links to every vehicle, their telemetry, recording, and the flight's phases."""

    def __init__(
        self,
        vehicles: Sequence[FleetVehicle],
        *,
        record_dir: Path | None = None,
        progress: Progress = lambda _m: None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.vehicles = list(vehicles)
        self.record_dir = record_dir
        self.progress = progress
        self.clock = clock
        self._next_hb_s = 0.0
        self.our_modes: dict[int, int] = {}  # uav -> the mode we last commanded
        self._mode_seen: set[int] = set()  # uavs that have reported the mode we last commanded
        self.on_message: Callable[[FleetVehicle, Any, float], None] | None = None

    # --- links ------------------------------------------------------------------------------

    def open(self, *, signing_key: bytes | None = None) -> None:
        for v in self.vehicles:
            if v.link is None:
                v.link = Link(v.url, signing_key=signing_key)
            if self.record_dir is not None and v.tlog is None:
                v.tlog = TlogWriter(self.record_dir / f"uav{v.uav_id}.tlog")
            # Everything over the link goes to the record, transfers run on it included.
            v.link.tap = v.tlog.write if v.tlog is not None else None

    def close(self) -> None:
        for v in self.vehicles:
            if v.link is not None:
                v.link.close()
                v.link = None
            if v.tlog is not None:
                v.tlog.close()
                v.tlog = None

    def send(self, v: FleetVehicle, msg: Any) -> None:
        assert v.link is not None
        v.link.send(msg)

    def announce(self) -> None:
        """Our heartbeat on every link at the next pump (a UDP vehicle learns our address so)."""
        self._next_hb_s = 0.0

    def pump(self, timeout_s: float = 0.02) -> None:
        links = [v for v in self.vehicles if v.link is not None]
        now = self.clock()
        if now >= self._next_hb_s:
            hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3)
            for v in links:
                self.send(v, hb)
            self._next_hb_s = now + 1.0
        if not links:
            time.sleep(timeout_s)
            return
        select.select([v.link.fileno() for v in links if v.link is not None], [], [], timeout_s)
        now = self.clock()
        for v in links:
            assert v.link is not None
            for msg in v.link.receive():
                if v.sysid == 0 and msg.get_type() == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                    v.sysid = msg.get_srcSystem()  # 0: the first vehicle heard on its link
                if msg.get_srcSystem() != v.sysid:
                    continue
                note(v.state, msg, now)
                if self.on_message is not None:
                    self.on_message(v, msg, now)

    def wait(self, done: Callable[[], bool], timeout_s: float, what: str, *, watch: Callable[[], None] | None = None) -> None:
        end = self.clock() + timeout_s
        while not done():
            if self.clock() > end:
                raise FlightError(f"timed out after {timeout_s:.1f} s waiting for {what}")
            if watch is not None:
                watch()
            self.pump()

    def command(
        self,
        cmd: int,
        params: Sequence[float] = (),
        *,
        name: str,
        timeout_s: float = 3.0,
        set_mode: int | None = None,
        vehicles: Sequence[FleetVehicle] | None = None,
        watch: Callable[[], None] | None = None,
    ) -> None:
        """Send a command to each vehicle, re-sent until acknowledged, and require
        MAV_RESULT_ACCEPTED from every one. A mode change goes as MAV_CMD_DO_SET_MODE, which
        ArduPilot and PX4 both acknowledge (ArduPilot 4.7 leaves a SET_MODE message unanswered)."""
        targets = list(self.vehicles if vehicles is None else vehicles)
        if set_mode is not None:
            cmd, params = mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, set_mode)
        key = cmd
        for v in targets:
            v.state.acks.pop(key, None)
            if set_mode is not None:
                self.our_modes[v.uav_id] = set_mode
                self._mode_seen.discard(v.uav_id)
        sends = 3
        for attempt in range(sends):
            for v in targets:
                if key in v.state.acks or v.link is None:
                    continue
                p = list(params) + [0.0] * (7 - len(params))
                self.send(v, mavlink.MAVLink_command_long_message(v.sysid, 1, cmd, attempt, *p))
            try:
                self.wait(lambda: all(key in v.state.acks for v in targets), timeout_s / sends, f"{name} acknowledgements", watch=watch)
                break
            except FlightError:
                if attempt == sends - 1:
                    missing = [v.uav_id for v in targets if key not in v.state.acks]
                    raise FlightError(f"uav {', '.join(map(str, missing))}: no answer to {name}") from None
        for v in targets:
            result = v.state.acks[key][0]
            if result != mavlink.MAV_RESULT_ACCEPTED:
                why = v.state.texts[-1][2] if v.state.texts else "no reason given"
                raise FlightError(f"uav {v.uav_id} refused {name} (MAV_RESULT {result}): {why}")

    # --- phases -----------------------------------------------------------------------------

    def request_streams(self) -> None:
        """Ask each vehicle for the telemetry the flight needs, as MAVProxy and QGroundControl
        do: ArduPilot streams nothing to a GCS that does not ask (its SRn_ rates, in Hz of the
        vehicle's own clock). Status, GPS and the mission item at 2 Hz; position at 10 Hz."""
        for v in self.vehicles:
            if v.link is None:
                continue
            for stream, hz in STREAMS_HZ:
                self.send(v, mavlink.MAVLink_request_data_stream_message(v.sysid, 1, stream, hz, 1))

    def wait_heartbeats(self, timeout_s: float) -> None:
        self.announce()
        try:
            self.wait(lambda: all(v.state.heartbeat and v.state.system_status != mavlink.MAV_STATE_BOOT for v in self.vehicles), timeout_s, "every vehicle's heartbeat")
        except FlightError:
            silent = [v for v in self.vehicles if not v.state.heartbeat]
            booting = [v for v in self.vehicles if v.state.heartbeat and v.state.system_status == mavlink.MAV_STATE_BOOT]
            names = ", ".join(f"{v.label} ({v.url})" for v in silent) or ", ".join(f"{v.label} still in BOOT" for v in booting)
            raise FlightError(f"no heartbeat within {timeout_s:g} s: {names}") from None
        self.request_streams()

    def preflight(self, limits: PreflightLimits = PreflightLimits()) -> list[PreflightCheck]:
        """Each pre-flight check per vehicle, waiting up to `limits.wait_s` for fixes and homes."""
        t_request = -math.inf

        def ready() -> bool:
            # A vehicle that reports no pre-arm state at all is waited for until wait_s runs out.
            return all(_fix_ok(v, limits) and v.state.home is not None and _prearm_ok(v) is True and _ekf_ok(v) is True for v in self.vehicles)

        end = self.clock() + limits.wait_s
        while not ready() and self.clock() < end:
            if self.clock() - t_request > 1.0:  # ask for home until it comes: a stream need not carry it
                for v in self.vehicles:
                    if v.state.home is None and v.link is not None:
                        self.send(v, mavlink.MAVLink_command_long_message(v.sysid, 1, MAV_CMD_REQUEST_MESSAGE, 0, HOME_POSITION_ID, 0, 0, 0, 0, 0, 0))
                t_request = self.clock()
            self.pump()
        checks: list[PreflightCheck] = []
        for v in self.vehicles:
            s = v.state
            checks.append(
                PreflightCheck(
                    uav_id=v.uav_id,
                    name="heartbeat",
                    passed=s.heartbeat and s.system_status != mavlink.MAV_STATE_BOOT,
                    detail="no heartbeat" if not s.heartbeat else ("in BOOT" if s.system_status == mavlink.MAV_STATE_BOOT else f"sysid {v.sysid}, mode {MODE_NAMES.get(s.custom_mode, s.custom_mode)}"),
                )
            )
            checks.append(PreflightCheck(uav_id=v.uav_id, name="gps", passed=_fix_ok(v, limits), detail=f"fix type {s.gps_fix}, {s.satellites} satellites (need {limits.gps_fix}: 3D)"))
            prearm = _prearm_ok(v)
            texts = [t for _, _, t in s.texts if t.lower().startswith("prearm")]
            if prearm is None:
                detail = "the vehicle reports no pre-arm state" + (f"; last: {texts[-1]}" if texts else "")
            elif prearm:
                detail = "pre-arm checks pass"
            else:
                detail = texts[-1] if texts else "SYS_STATUS: pre-arm checks fail or a sensor is unhealthy"
            ekf = _ekf_ok(v)
            if prearm and ekf is False:
                prearm, detail = False, f"the EKF has no position estimate yet (EKF_STATUS_REPORT flags {s.ekf_flags:#x})"
            elif ekf is None and prearm:
                detail += "; no EKF status reported"
            checks.append(PreflightCheck(uav_id=v.uav_id, name="prearm", passed=bool(prearm) or (prearm is None and not texts), detail=detail))
            if s.battery_pct is None:
                checks.append(PreflightCheck(uav_id=v.uav_id, name="battery", passed=True, detail="remaining charge not reported" + (f" ({s.voltage_v:.2f} V)" if s.voltage_v else "")))
            else:
                checks.append(PreflightCheck(uav_id=v.uav_id, name="battery", passed=s.battery_pct >= limits.min_battery_pct, detail=f"{s.battery_pct} % (need {limits.min_battery_pct})"))
            if s.home is None:
                checks.append(PreflightCheck(uav_id=v.uav_id, name="home", passed=False, detail="no HOME_POSITION (no GPS lock yet?)"))
            else:
                d = float(geodesic_distance_m(s.home[0], s.home[1], v.launch_deg[0], v.launch_deg[1]))
                checks.append(PreflightCheck(uav_id=v.uav_id, name="home", passed=d <= limits.home_tolerance_m, detail=f"{d:.1f} m from the launch point (limit {limits.home_tolerance_m:g} m)"))
        return checks

    def start(self, altitude_m: float, *, climb_timeout_s: float, command_timeout_s: float = 3.0) -> float:
        """GUIDED, arm, take off, wait until all are at altitude, MISSION_START to all in one pass.
        Returns the spread of the MISSION_START acknowledgements, wall seconds."""
        self.announce()
        self.command(0, name="GUIDED mode", set_mode=GUIDED, timeout_s=command_timeout_s)
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), name="arming", timeout_s=command_timeout_s)
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, altitude_m), name="take-off", timeout_s=command_timeout_s)
        self.progress(f"armed; taking off to {altitude_m:g} m")
        self.wait(lambda: all(v.state.rel_alt_m >= altitude_m - 0.5 for v in self.vehicles), climb_timeout_s, "every UAV at altitude")
        for v in self.vehicles:
            self.our_modes[v.uav_id] = AUTO
            self._mode_seen.discard(v.uav_id)
        self.command(mavlink.MAV_CMD_MISSION_START, name="mission start", timeout_s=command_timeout_s)
        for v in self.vehicles:
            v.start_s = v.state.acks[mavlink.MAV_CMD_MISSION_START][1]
        starts = [v.start_s for v in self.vehicles if v.start_s is not None]
        return max(starts) - min(starts) if starts else 0.0

    def faults(self, *, link_timeout_s: float, flying: Callable[[FleetVehicle], bool]) -> list[Fault]:
        """What is wrong now: silence, a mode we did not command, a failsafe message."""
        now = self.clock()
        t0 = self.mission_origin_s()
        out: list[Fault] = []
        for v in self.vehicles:
            s = v.state
            if s.heard_s is not None and now - s.heard_s > link_timeout_s:
                out.append(Fault(uav_id=v.uav_id, kind="silent", detail=f"{v.label}: nothing heard for {now - s.heard_s:.1f} s (--link-timeout {link_timeout_s:g} s)", t_s=now - t0))
                continue
            ours = self.our_modes.get(v.uav_id)
            if ours is not None and s.custom_mode == ours:
                self._mode_seen.add(v.uav_id)
            # Only once the vehicle has reported the mode we set: a heartbeat sent just before it
            # took our command still carries the old one.
            if ours is not None and v.uav_id in self._mode_seen and s.custom_mode != ours and flying(v):
                out.append(Fault(uav_id=v.uav_id, kind="mode", detail=f"{v.label}: mode changed to {MODE_NAMES.get(s.custom_mode, s.custom_mode)} (not by us: a pilot or a failsafe)", t_s=now - t0))
                continue
            alarm = next((text for when, text in s.alarms if when >= (v.start_s or math.inf)), None)
            if alarm is not None:
                out.append(Fault(uav_id=v.uav_id, kind="failsafe", detail=f"{v.label}: {alarm}", t_s=now - t0))
        return out

    def abort(self, action: str, *, spare: Sequence[int] = ()) -> list[str]:
        """Send `action` to every vehicle not in `spare` (by uav id); returns what went wrong,
        vehicle by vehicle (an abort must reach as many as it can, so nothing raises)."""
        mode = ABORT_MODES[action]
        problems = []
        for v in self.vehicles:
            if v.uav_id in spare or v.link is None:
                continue
            try:
                self.command(0, name=f"{action} (abort)", set_mode=mode, vehicles=[v], timeout_s=3.0)
            except FlightError as exc:
                problems.append(str(exc))
        return problems

    def mission_origin_s(self) -> float:
        starts = [v.start_s for v in self.vehicles if v.start_s is not None]
        return min(starts) if starts else self.clock()


def _fix_ok(v: FleetVehicle, limits: PreflightLimits) -> bool:
    return v.state.gps_fix >= limits.gps_fix


def _ekf_ok(v: FleetVehicle) -> bool | None:
    flags = v.state.ekf_flags
    if flags is None:
        return None
    return flags & EKF_NEEDED == EKF_NEEDED and not flags & mavlink.EKF_CONST_POS_MODE


def _prearm_ok(v: FleetVehicle) -> bool | None:
    """The autopilot's own verdict: SYS_STATUS's pre-arm bit when it reports one, and every
    enabled sensor healthy; None when it reports neither."""
    if v.state.sensors is None:
        return None
    present, enabled, health = v.state.sensors
    if not present & PREARM_BIT:
        return None
    unhealthy = enabled & ~health & ~PREARM_BIT
    return bool(health & PREARM_BIT) and unhealthy == 0


def note(s: VehicleState, msg: Any, now_s: float) -> None:
    """Fold one message from the vehicle into its state."""
    kind = msg.get_type()
    s.heard_s = now_s
    if kind == "HEARTBEAT":
        if msg.type == mavlink.MAV_TYPE_GCS:
            return
        s.heartbeat = True
        s.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        s.custom_mode = int(msg.custom_mode)
        s.system_status = int(msg.system_status)
    elif kind == "GLOBAL_POSITION_INT":
        s.lat_deg, s.lon_deg = msg.lat / 1e7, msg.lon / 1e7
        s.rel_alt_m = msg.relative_alt / 1000.0
        s.ground_speed_mps = math.hypot(msg.vx, msg.vy) / 100.0
    elif kind == "MISSION_CURRENT":
        s.current_seq = int(msg.seq)
    elif kind == "MISSION_ITEM_REACHED":
        s.reached.add(int(msg.seq))
    elif kind == "COMMAND_ACK":
        s.acks[int(msg.command)] = (int(msg.result), now_s)
    elif kind == "STATUSTEXT":
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        text = text.rstrip("\x00")
        s.texts.append((now_s, int(msg.severity), text))
        del s.texts[:-200]
        # Told apart here, once per message, not on every pass of the fault watch.
        if msg.severity <= mavlink.MAV_SEVERITY_CRITICAL and any(w in text.lower() for w in FAILSAFE_WORDS):
            s.alarms.append((now_s, text))
    elif kind == "GPS_RAW_INT":
        s.gps_fix, s.satellites = int(msg.fix_type), int(msg.satellites_visible)
    elif kind == "SYS_STATUS":
        s.sensors = (int(msg.onboard_control_sensors_present), int(msg.onboard_control_sensors_enabled), int(msg.onboard_control_sensors_health))
        if msg.battery_remaining >= 0:
            s.battery_pct = int(msg.battery_remaining)
        if msg.voltage_battery not in (0, 65535):
            s.voltage_v = msg.voltage_battery / 1000.0
    elif kind == "BATTERY_STATUS":
        if msg.battery_remaining >= 0:
            s.battery_pct = int(msg.battery_remaining)
    elif kind == "EKF_STATUS_REPORT":
        s.ekf_flags = int(msg.flags)
    elif kind == "HOME_POSITION":
        s.home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)


# --- the live table ------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class StatusRow:
    uav_id: int
    item: int
    items: int
    late_s: float | None  # + behind the plan, - ahead
    to_pop_m: float | None
    range_m: float | None  # to UAV 1 (None for UAV 1)
    nearest_m: float | None
    battery_pct: int | None
    mode: str


def status_rows(plan: Plan, fleet: Fleet, now_s: float, *, speedup: float = 1.0) -> list[StatusRow]:
    """Per UAV: item, how late against the plan (the planned slot nearest where it is, within a
    minute of its mission time), distance to its next POP, range to UAV 1, nearest neighbour."""
    frame = LocalFrame.at(plan.scenario.area.home)
    xy = {}
    for v in fleet.vehicles:
        if math.isfinite(v.state.lat_deg):
            xy[v.uav_id] = frame.to_local(np.array([v.state.lat_deg, v.state.lon_deg]))
    times = plan.times_s()
    pops = sorted((s.pop for s in plan.sensors if s.pop is not None), key=lambda p: p.t_s)
    rows = []
    by_id = {u.id: (k, u) for k, u in enumerate(plan.uavs)}
    for v in fleet.vehicles:
        k, u = by_id[v.uav_id]
        here = xy.get(v.uav_id)
        t = (now_s - v.start_s) * speedup if v.start_s is not None else None  # mission time
        late = to_pop = rng = nearest = None
        if here is not None and t is not None:
            window = np.abs(times - t) <= 60.0
            if window.any():
                d = np.linalg.norm(u.positions_m[window] - here, axis=1)
                # Where the plan hovers, many slots share a point: of those as near as the
                # nearest (within 1 m), the one nearest in time is where the UAV is in the plan.
                near = times[window][d <= d.min() + 1.0]
                late = float(t - near[int(np.argmin(np.abs(near - t)))])
            nxt = next((p for p in pops if p.t_s >= t), None)
            if nxt is not None:
                to_pop = float(np.linalg.norm(nxt.positions_m[k] - here))
        if here is not None:
            if v.uav_id != plan.uavs[0].id and plan.uavs[0].id in xy:
                rng = float(np.linalg.norm(xy[plan.uavs[0].id] - here))
            others = [float(np.linalg.norm(p - here)) for i, p in xy.items() if i != v.uav_id]
            nearest = min(others) if others else None
        rows.append(
            StatusRow(
                uav_id=v.uav_id,
                item=v.state.current_seq,
                items=len(v.mission) - 1,
                late_s=late,
                to_pop_m=to_pop,
                range_m=rng,
                nearest_m=nearest,
                battery_pct=v.state.battery_pct,
                mode=MODE_NAMES.get(v.state.custom_mode, str(v.state.custom_mode)),
            )
        )
    return rows


def format_status(rows: Sequence[StatusRow], t_s: float) -> str:
    def num(x: float | None, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    parts = [f"t {t_s:6.1f} s"]
    for r in rows:
        parts.append(
            f"uav {r.uav_id} {r.mode} item {r.item}/{r.items} late {num(r.late_s, '+.1f')} s pop {num(r.to_pop_m, '.0f')} m "
            f"uav1 {num(r.range_m, '.0f')} m near {num(r.nearest_m, '.0f')} m bat {'-' if r.battery_pct is None else r.battery_pct}%"
        )
    return " | ".join(parts)


# --- a whole flight --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class FlyOptions:
    abort: str = "loiter"
    link_timeout_s: float = 5.0
    limits: PreflightLimits = field(default_factory=PreflightLimits)
    dry_run: bool = False
    status_period_s: float = 1.0
    wait_landing: bool = False
    climb_timeout_s: float = 120.0
    command_timeout_s: float = 3.0  # wall time for every vehicle's COMMAND_ACK (three sends)
    mission_timeout_s: float | None = None  # wall; None: 3 x the plan's period + 60 s
    after_abort_s: float = 10.0  # recording goes on this long (wall) after an abort
    speedup: float = 1.0  # simulated seconds per wall second (a SITL or mock); 1 for real vehicles


@dataclass(frozen=True, kw_only=True)
class FlightOutcome:
    preflight: tuple[PreflightCheck, ...]
    flown: bool  # the missions were started
    completed: bool  # every UAV reached its landing point (or landed, with wait_landing)
    start_spread_s: float | None
    faults: tuple[Fault, ...]
    abort_problems: tuple[str, ...]
    flight_wall_s: float

    @property
    def preflight_passed(self) -> bool:
        return all(c.passed for c in self.preflight)


def fly(
    fleet: Fleet,
    plan: Plan,
    options: FlyOptions = FlyOptions(),
    *,
    confirm: Callable[[Sequence[PreflightCheck]], bool] = lambda _checks: True,
    status: Callable[[str], None] = lambda _m: None,
) -> FlightOutcome:
    """Pre-flight, then (unless a check fails, `dry_run`, or `confirm(checks)` says no) the start,
    the flight with its status lines and fault watch, until every UAV is done or a fault ends it.
    Ctrl-C during the flight is a fault like the others: the abort goes out, then it returns."""
    checks = tuple(fleet.preflight(options.limits))
    nothing = FlightOutcome(preflight=checks, flown=False, completed=False, start_spread_s=None, faults=(), abort_problems=(), flight_wall_s=0.0)
    if not all(c.passed for c in checks) or options.dry_run or not confirm(checks):
        return nothing
    alt = float(plan.uavs[0].altitude_m)
    fleet.progress(f"pre-flight passed on {len(fleet.vehicles)} vehicles; GUIDED, arm, take-off to {alt:g} m")
    try:
        spread = fleet.start(alt, climb_timeout_s=options.climb_timeout_s, command_timeout_s=options.command_timeout_s)
    except (KeyboardInterrupt, FlightError):
        # Some may be armed and climbing: they get the abort action before the error is told.
        for p in fleet.abort(options.abort):
            fleet.progress(f"abort: {p}")
        raise
    fleet.progress(f"missions started (acknowledgements within {spread * 1000:.0f} ms wall)")
    t_start = fleet.clock()
    period_s = plan.slots * plan.slot_s
    budget = options.mission_timeout_s if options.mission_timeout_s is not None else 60.0 + 3.0 * (period_s + 120.0) / options.speedup

    def flying(v: FleetVehicle) -> bool:
        return not v.done or (options.wait_landing and v.state.armed)

    def finished() -> bool:
        if options.wait_landing:
            return all(v.done and not v.state.armed for v in fleet.vehicles)
        return all(v.done for v in fleet.vehicles)

    faults: list[Fault] = []
    problems: list[str] = []
    next_status = t_start
    try:
        while not finished():
            now = fleet.clock()
            if now - t_start > budget:
                faults.append(Fault(uav_id=None, kind="timeout", detail=f"the mission did not end within {budget:.0f} s wall", t_s=now - t_start))
                break
            fleet.pump()
            if now >= next_status:
                status(format_status(status_rows(plan, fleet, now, speedup=options.speedup), (now - t_start) * options.speedup))
                next_status = now + options.status_period_s
            found = fleet.faults(link_timeout_s=options.link_timeout_s, flying=flying)
            if found:
                faults.extend(found)
                break
    except KeyboardInterrupt:
        faults.append(Fault(uav_id=None, kind="interrupt", detail="interrupted by the operator (Ctrl-C)", t_s=fleet.clock() - t_start))
    if faults:
        for f in faults:
            fleet.progress(f"fault: {f.detail}; sending {options.abort} to the others")
        spare = [f.uav_id for f in faults if f.uav_id is not None]
        problems = fleet.abort(options.abort, spare=spare)
        for p in problems:
            fleet.progress(f"abort: {p}")
        end = fleet.clock() + options.after_abort_s
        while fleet.clock() < end:  # keep the record going: what happened after the abort matters
            try:
                fleet.pump()
            except KeyboardInterrupt:
                break
    return FlightOutcome(
        preflight=checks,
        flown=True,
        completed=not faults,
        start_spread_s=spread,
        faults=tuple(faults),
        abort_problems=tuple(problems),
        flight_wall_s=fleet.clock() - t_start,
    )


def format_preflight(checks: Sequence[PreflightCheck]) -> str:
    width = max((len(c.name) for c in checks), default=0)
    return "".join(f"uav {c.uav_id}  {c.name.ljust(width)}  {'pass' if c.passed else 'FAIL'}  {c.detail}\n" for c in checks)
