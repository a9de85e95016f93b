"""The mock's autopilot: modes, arming, COMMAND_LONG / COMMAND_INT / SET_MODE, the simulated
clock, the flight log, and the telemetry it streams. No sockets: the vehicle's UDP loop
(sitl_mock.vehicle) feeds it decoded messages with `handle_message(msg, now_s)` and calls
`step(now_s)` often; both return the pymavlink messages to send.

Clock: simulated time = speedup x (wall time since start). Before a command is applied the flight
is advanced to the command's own simulated time, so two vehicles told "start" at the same wall
moment start at the same simulated moment, however the loop is scheduled.

Behaviour, copied from ArduCopter where it has one (custom modes: STABILIZE 0, AUTO 3, GUIDED 4,
LOITER 5, RTL 6, LAND 9, BRAKE 17):

- MAV_CMD_COMPONENT_ARM_DISARM: arming needs a mission (this project's rule, stricter than
  ArduCopter) and a mode other than AUTO/LAND; disarming in flight needs the force code 21196.
  Refusals are COMMAND_ACK FAILED with a STATUSTEXT saying why (ArduPilot's "PreArm: ..." style).
- Modes by SET_MODE or MAV_CMD_DO_SET_MODE (ACK for both). AUTO needs a mission; entering AUTO in
  flight runs it (as ArduCopter does), on the ground it waits for MISSION_START. GUIDED and
  LOITER hold position; LAND lands where the vehicle is.
- MAV_CMD_NAV_TAKEOFF: GUIDED and armed only; climbs to param7 m above home.
- MAV_CMD_MISSION_START: armed only; switches to AUTO and runs the mission from param1 (or the
  current item).
- MAV_CMD_DO_SET_MISSION_CURRENT: sets the next item (jumps at once while the mission runs).
- After touchdown the vehicle disarms itself (ArduCopter's auto-disarm), ending the flight.
- RTL flies home and lands (sitl_mock.flight's `rtl`); BRAKE stops and hovers.
- The geofence (sitl_mock.fence), as ArduCopter's Copter::fence_check: with FENCE_ENABLE 1 the
  fences of FENCE_TYPE are checked at the vehicle's position every physics tick while armed, and
  at arming (refused as "PreArm: Vehicle breaching Polygon fence", "PreArm: Fences enabled, but
  none selected", "PreArm: Polygon fence(s) invalid"). A new breach in flight: the flight log's
  `fence_breach` event naming the polygon (its index in the fence; one event per polygon entered),
  STATUSTEXT "Polygon fence breached" (NOTICE), FENCE_STATUS at once, SYS_STATUS's geofence
  sensor unhealthy until it clears ("Fence breach cleared", `fence_cleared`), and FENCE_ACTION:
  0 report only; 1 RTL (RTL or land); 2 LAND; 3 RTL (SmartRTL or RTL or land: the mock has no
  SmartRTL, so its fallback); 4 BRAKE (brake or land), then, the mock having no pilot to take
  over, LAND once it has hovered FENCE_BRAKE_HOVER_S at rest; 5 LAND (SmartRTL or land). More
  than 100 m beyond the fence it lands whatever the action, and a breach on the ground (armed)
  disarms, as Copter does. MAV_CMD_DO_FENCE_ENABLE switches the fences at run time.
- MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1 1 (or 3, reboot to the bootloader, taken as 1):
  ACCEPTED and `reboot_requested` set (the vehicle layer goes silent and comes back in
  MAV_STATE_BOOT, sitl_mock.vehicle); refused (FAILED) while armed, as ArduPilot refuses; any
  other param1 (shutdown, companion only) is UNSUPPORTED.

Scripts (`scripts`, a sitl_mock.scripting.ScriptHost the vehicle installs at a boot with
SCR_ENABLE 1): they run at their own times on the simulated clock, the flight advanced to each
run first. A DO_SEND_SCRIPT_MESSAGE the mission runs goes to their queue, and the autopilot says
nothing of its own about it, with scripts or without (where it is only in the flight log): what a
GCS hears of it is what a script sends. (ArduPilot says "Mission: N Scripting", as it says
"Mission: N ..." of every item it starts; the mock says that of no item.)
What the scripts do goes out as ArduPilot sends it: STATUSTEXT, NAMED_VALUE_FLOAT stamped with
the run's time; relay and servo changes, logger:write records, scripts loaded and stopped go to
the flight log as events (`EV_SCRIPT_*`).

The scripts' view of the vehicle (sitl_mock.scripting.ScriptVehicleState) is the autopilot's:
`vehicle:get_mode()` is its mode, `vehicle:set_desired_speed` reaches the flight in AUTO only
(as ArduCopter, whose other modes take no speed from a script), `mission:*` the flight's
mission (the stored items, its state, the NAV item flown, jumps), `ahrs:*` the flight's position
(lat/lon of the local frame, altitude above sea level: home's plus the flight's) and velocity.
The EKF origin is home; positions from it (north, east, down) are reckoned as ArduPilot's
Location does (a flat earth on its sphere: `ned_from_origin_m`, `offset_from_origin_deg`), so a
waypoint a script places by `origin:get_distance_NE(loc)` is flown where the mission has it.
NAV_SCRIPT_TIME and its targets (`vehicle:nav_script_time`, `set_target_posvel_NED`) reach the
flight in AUTO only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.export.params import top_speed_mps
from mission.items import MissionItem
from sitl_mock import fence as geofence
from sitl_mock import scripting, telemetry
from sitl_mock.flight import (
    EV_ITEM_REACHED,
    EV_LANDED,
    EV_MISSION_COMPLETE,
    EV_RELAY,
    EV_SCRIPT_MESSAGE,
    EV_TAKEOFF_DONE,
    EV_UNSUPPORTED,
    FlightError,
    FlightEvent,
    FlightModel,
    FlightParams,
    Frame,
    LegModel,
    Wind,
)
from sitl_mock.log import FlightLogWriter

Message = Any

STABILIZE = mavlink.COPTER_MODE_STABILIZE
AUTO = mavlink.COPTER_MODE_AUTO
GUIDED = mavlink.COPTER_MODE_GUIDED
LOITER = mavlink.COPTER_MODE_LOITER
RTL = mavlink.COPTER_MODE_RTL
LAND = mavlink.COPTER_MODE_LAND
BRAKE = mavlink.COPTER_MODE_BRAKE
MODE_NAMES = {STABILIZE: "STABILIZE", AUTO: "AUTO", GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE"}

MAV_CMD_REQUEST_MESSAGE = 512  # common.xml; answered for HOME_POSITION only
FORCE_DISARM = 21196  # ArduPilot's magic param2 for arming/disarming without checks
#: FENCE_ACTION 4 (brake or land): how long the mock hovers at rest in BRAKE before it lands.
#: ArduCopter holds BRAKE until the pilot takes over; the mock has no pilot.
FENCE_BRAKE_HOVER_S = 5.0

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
FAILED = mavlink.MAV_RESULT_FAILED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

# Command-layer log events (beside sitl_mock.flight's).
EV_ARMED = "armed"
EV_DISARMED = "disarmed"
EV_MODE = "mode"
# What the vehicle's scripts did (sitl_mock.scripting), at the time they did it.
EV_SCRIPT_RELAY = "script_relay"  # params (instance, on)
EV_SCRIPT_SERVO = "script_servo"  # params (servo function, pwm)
EV_SCRIPT_CHANNEL = "script_servo_channel"  # params (channel, pwm, timeout_ms)
EV_SCRIPT_LOG = "script_log"  # detail "NAME Label=value,...", params the values when all are finite numbers
EV_SCRIPT_LOADED = "script_loaded"  # detail: the script
EV_SCRIPT_STOPPED = "script_stopped"  # detail: "NAME: Lua: ..." as said
# The geofence (sitl_mock.fence).
EV_FENCE_LOADED = "fence_loaded"  # params (polygons,); detail: each polygon's label, or why the fence is invalid
EV_FENCE_BREACH = "fence_breach"  # params (fence type bit, polygon index or -1, 1 inclusion / 0 exclusion / -1, m beyond); detail
EV_FENCE_CLEARED = "fence_cleared"  # every breach ended
_SCRIPT_OUTPUTS = {scripting.RELAY: EV_SCRIPT_RELAY, scripting.SERVO_FUNCTION: EV_SCRIPT_SERVO, scripting.SERVO_CHANNEL: EV_SCRIPT_CHANNEL}


#: AP_Common's LOCATION_SCALING_FACTOR: metres per 1e-7 degree of latitude (ArduPilot's sphere, 6378100 m).
LOCATION_SCALING_FACTOR_M = 0.011131884502145034


def _longitude_scale(lat_deg: float) -> float:
    return max(math.cos(math.radians(lat_deg)), 0.01)


def ned_from_origin_m(origin_deg: tuple[float, float], lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """(north, east) m from origin to (lat, lon) as Location::get_distance_NE reckons it: the
    longitude scaled at the mean latitude, wrapped at 180 degrees."""
    lat0, lon0 = origin_deg
    dlon = (lon_deg - lon0 + 180.0) % 360.0 - 180.0
    k = 1e7 * LOCATION_SCALING_FACTOR_M
    return (lat_deg - lat0) * k, dlon * k * _longitude_scale(0.5 * (lat0 + lat_deg))


def offset_from_origin_deg(origin_deg: tuple[float, float], north_m: float, east_m: float) -> tuple[float, float]:
    """The (lat, lon) north_m, east_m from origin: the inverse of ned_from_origin_m (Location::offset)."""
    lat0, lon0 = origin_deg
    k = 1e7 * LOCATION_SCALING_FACTOR_M
    lat = lat0 + north_m / k
    lon = lon0 + east_m / (k * _longitude_scale(0.5 * (lat0 + lat)))
    return lat, (lon + 180.0) % 360.0 - 180.0


class Autopilot:
    """One vehicle's autopilot behind the UDP loop. `now_s` is the caller's monotonic wall clock."""

    def __init__(
        self,
        *,
        sysid: int,
        frame: Frame,
        home: tuple[float, float, float],
        now_s: float,
        compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        params: FlightParams | None = None,
        leg_model: LegModel | None = None,
        speedup: float = 1.0,
        log: FlightLogWriter | None = None,
        sample_s: float = 0.1,
        streams: telemetry.Streams | None = None,
        wind: Wind | None = None,
    ) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup!r}")
        self.sysid = sysid
        self.compid = compid
        self.frame = frame
        self.home = home
        self.speedup = speedup
        self.flight = FlightModel(frame=frame, params=params, leg_model=leg_model, wind=wind)
        # Guided control (NAV_SCRIPT_TIME) keeps to the airframe's top speed: the leg model's cap
        # where it has one, else the stock lean limit's (ANGLE_MAX 30 degrees).
        self.flight.top_speed_mps = float(getattr(leg_model, "speed_cap_mps", None) or top_speed_mps(30.0))
        self.log = log
        self.sample_s = sample_s
        self.streams = streams or telemetry.Streams()
        self.mode = STABILIZE
        self.armed = False
        self._t0 = now_s
        self._next_sample = 0.0
        self._given = 0.0
        self._disarm_due = False
        self.reboot_requested = False
        self.scripts: scripting.ScriptHost | None = None
        self.fence = geofence.Fence()
        self._fence_t = -math.inf  # the flight's time at the last fence check
        self._brake_land = False  # BRAKE for a fence breach: land after the hover
        self._brake_rest_s: float | None = None  # when that BRAKE came to rest
        self._out: list[Message] = []

    # --- the clock --------------------------------------------------------------------------

    def sim_time(self, now_s: float) -> float:
        return (now_s - self._t0) * self.speedup

    @property
    def sim_ms(self) -> int:
        """The simulated clock handed to the flight so far, in whole ms (the scripts' millis())."""
        return int(self._given * 1000.0 + 1e-6)

    def _advance(self, now_s: float) -> None:
        """Fly to the simulated time of now_s, logging a sample every sample_s of simulated time,
        running the scripts when they are due, and turning events into log lines and messages."""
        target = self.sim_time(now_s)
        while True:
            due_ms = self.scripts.next_due_ms if self.scripts is not None else None
            if due_ms is not None and due_ms / 1000.0 <= target and due_ms / 1000.0 < self._next_sample:
                self._fly_to(due_ms / 1000.0)
                self._run_scripts(due_ms)
            elif self._next_sample <= target:
                self._fly_to(self._next_sample)
                self._sample()
                self._next_sample += self.sample_s
            else:
                break
        if target > self._given:
            self._fly_to(target)
        self._script_effects()
        if self._disarm_due:
            self._disarm_due = False
            if self.armed:
                self._disarm("auto-disarm after landing")

    def _fly_to(self, t_s: float) -> None:
        # _given is the simulated time handed to the model so far; the model itself runs whole
        # ticks and carries the rest, so its t_s may trail _given by less than a tick.
        if self.armed and (self.fence.enabled_fences() or self._brake_land):
            # The fence is checked where the vehicle is at every tick: the flight is handed at
            # most a tick at a time (each call runs at most one of its ticks).
            tick = self.flight.params.tick_s
            while t_s - self._given > 1e-12:
                h = min(tick, t_s - self._given)
                for ev in self.flight.step(h):
                    self._on_event(ev)
                self._given += h
                if self.flight.t_s != self._fence_t:
                    self._fence_tick()
        else:
            for ev in self.flight.step(max(t_s - self._given, 0.0)):
                self._on_event(ev)
        self._given = max(self._given, t_s)

    def _run_scripts(self, now_ms: int) -> None:
        assert self.scripts is not None
        self.scripts.run_due(now_ms)
        self._script_effects()

    def _script_effects(self) -> None:
        """What the scripts did, as the vehicle sends and logs it."""
        if self.scripts is None:
            return
        s = self.flight.state
        for call in self.scripts.take_calls():
            kind, params, detail = "", call.args, ""
            if call.what == scripting.SEND_TEXT:
                self._text(call.args[1], call.args[0])
            elif call.what == scripting.SEND_NAMED_FLOAT:
                self._out.append(telemetry.named_value_float(call.t_ms, *call.args))
            elif call.what in _SCRIPT_OUTPUTS and call.changed:
                kind = _SCRIPT_OUTPUTS[call.what]
            elif call.what == scripting.LOG_WRITE:
                name, labels, _fmt, *values = call.args
                kind, detail = EV_SCRIPT_LOG, f"{name} " + ",".join(f"{k}={v}" for k, v in zip(labels.split(","), values))
                numeric = all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
                params = tuple(values) if numeric else ()
            elif call.what == scripting.SCRIPT_LOADED:
                kind, params, detail = EV_SCRIPT_LOADED, (), call.args[0]
            elif call.what == scripting.SCRIPT_STOPPED:
                kind, params, detail = EV_SCRIPT_STOPPED, (), f"{call.args[0]}: {call.args[1]}"
            if kind:
                p = tuple(float(v) for v in params)
                self._log_event(FlightEvent(t_s=call.t_ms / 1000.0, kind=kind, params=p, x_m=s.x_m, y_m=s.y_m, alt_m=s.alt_m, detail=detail))

    # --- the geofence ---------------------------------------------------------------------------

    def fence_accepted(self, items: Sequence[MissionItem], now_s: float) -> None:
        """A FENCE mission accepted (or cleared): its polygons in the vehicle's frame."""
        self._advance(now_s)
        self.fence.load(items, self.frame.to_local_m)
        polys = self.fence.polygons
        detail = self.fence.invalid or "; ".join(p.label for p in polys)
        self._event(EV_FENCE_LOADED, detail=f"invalid: {detail}" if self.fence.invalid else detail, params=(float(len(polys)),))

    def set_fence_params(self, params: geofence.FenceParams) -> None:
        self.fence.set_params(params)

    def _fence_tick(self) -> None:
        """One fence check at the flight's position (every tick while armed and enabled)."""
        self._fence_t = self.flight.t_s
        x, y, alt = self.flight.position_m
        found = self.fence.check(x, y, alt, int(self._fence_t * 1000.0 + 1e-6))
        if found.anything:
            self._on_fence(found, x, y)
        if self._brake_land:
            self._brake_then_land()

    def _on_fence(self, found: geofence.FenceCheck, x: float, y: float) -> None:
        f = self.fence
        landed = not self.flight.airborne
        for i in found.entered:
            p = f.polygons[i]
            depth = p.edge_distance_m(x, y)
            self._event(EV_FENCE_BREACH, detail=f"{p.label} breached, {depth:.2f} m beyond it",
                        params=(float(geofence.FENCE_TYPE_POLYGON), float(i), 1.0 if p.inclusion else 0.0, depth))
        for bit in (geofence.FENCE_TYPE_ALT_MAX, geofence.FENCE_TYPE_CIRCLE):
            if found.new_breaches & bit:
                self._event(EV_FENCE_BREACH, detail=f"{geofence.fence_names(bit)} breached", params=(float(bit), -1.0, -1.0, found.distance_m))
        if found.cleared:
            self._event(EV_FENCE_CLEARED)
            if not landed:
                self._text("Fence breach cleared", mavlink.MAV_SEVERITY_NOTICE)
        if not found.new_breaches:
            return
        if not landed:
            self._text(f"{geofence.fence_names(found.new_breaches)} breached", mavlink.MAV_SEVERITY_NOTICE)
        self._out.append(self._fence_status())
        action = f.params.action
        if action == geofence.ACTION_REPORT_ONLY:
            return
        if landed:
            self._disarm("fence breach")
        elif found.distance_m > geofence.GIVE_UP_DISTANCE_M or action in (geofence.ACTION_ALWAYS_LAND, geofence.ACTION_SMART_RTL_OR_LAND):
            self._fence_mode(LAND)
        elif action == geofence.ACTION_BRAKE:
            self._fence_mode(BRAKE)
            self._brake_land = True
        else:  # 1 RTL or land, 3 SmartRTL or RTL or land, and any other value (Copter's default)
            self._fence_mode(RTL)

    def _fence_mode(self, mode: int) -> None:
        """The mode change of a breach (as set_mode(mode, FENCE_BREACHED)): none when already in it."""
        if mode != self.mode:
            self._change_mode(mode)
            self._enter(mode)

    def _brake_then_land(self) -> None:
        if self.mode != BRAKE or not self.flight.airborne:
            self._brake_land, self._brake_rest_s = False, None
            return
        t = self.flight.t_s
        if self._brake_rest_s is None:
            if self.flight.at_rest:
                self._brake_rest_s = t
            return
        if t - self._brake_rest_s >= FENCE_BRAKE_HOVER_S - 1e-9:
            self._fence_mode(LAND)  # its mode change ends the BRAKE's state too

    def _fence_status(self) -> Message:
        f = self.fence
        return telemetry.fence_status(f.breaches != 0, f.breach_count, f.breach_type(), f.breach_time_ms)

    def _sample(self) -> None:
        if self.log is None:
            return
        s = self.flight.state
        lat, lon = self.frame.to_global_deg(s.x_m, s.y_m)
        self.log.sample(s, lat, lon)

    def _log_event(self, ev: FlightEvent) -> None:
        if self.log is not None:
            self.log.event(ev)

    def _event(self, kind: str, detail: str = "", params: tuple[float, ...] = ()) -> None:
        s = self.flight.state
        self._log_event(FlightEvent(t_s=s.t_s, kind=kind, params=params, x_m=s.x_m, y_m=s.y_m, alt_m=s.alt_m, detail=detail))

    def _on_event(self, ev: FlightEvent) -> None:
        self._log_event(ev)
        if ev.kind == EV_ITEM_REACHED and ev.seq is not None:
            self._out.append(mavlink.MAVLink_mission_item_reached_message(seq=ev.seq))
            self._text(f"Reached command #{ev.seq}")
        elif ev.kind == EV_TAKEOFF_DONE:
            self._text("Takeoff complete")
        elif ev.kind == EV_MISSION_COMPLETE:
            self._text("Mission complete")
        elif ev.kind == EV_SCRIPT_MESSAGE and self.scripts is not None:
            p = ev.params
            self.scripts.mission_command(time_ms=int(ev.t_s * 1000.0 + 1e-6), p1=p[0], p2=p[1], p3=p[2], p4=p[3])
        elif ev.kind == EV_RELAY:
            self._text(f"Relay {ev.params[0]:g} set {ev.params[1]:g}")
        elif ev.kind == EV_UNSUPPORTED:
            self._text(f"Skipped command #{ev.seq}: not supported", mavlink.MAV_SEVERITY_WARNING)
        elif ev.kind == EV_LANDED:
            self._text("Landed")
            # Disarm once this batch of events is out (the landing's MISSION_ITEM_REACHED first).
            self._disarm_due = self.armed

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self._out.append(telemetry.statustext(text, severity))

    def _take(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    # --- what the scripts see of the vehicle (sitl_mock.scripting.ScriptVehicleState) --------

    def is_armed(self) -> bool:
        return self.armed

    def mode_number(self) -> int:
        return self.mode

    def mission_state(self) -> int:
        if self.flight.state.mission_running:
            return scripting.MISSION_RUNNING
        return scripting.MISSION_COMPLETE if self.flight.mission_complete else scripting.MISSION_STOPPED

    def mission_items(self) -> Sequence[MissionItem]:
        return self.flight.mission

    def current_nav_index(self) -> int:
        return self.flight.current_nav_index

    def set_current_cmd(self, index: int) -> bool:
        return self.flight.set_current_cmd(index)

    def location_e7(self) -> tuple[int, int, int] | None:
        s = self.flight.state
        lat, lon = self.frame.to_global_deg(s.x_m, s.y_m)
        return round(lat * 1e7), round(lon * 1e7), round((self.home[2] + s.alt_m) * 100.0)

    def ground_velocity_ne_mps(self) -> tuple[float, float]:
        s = self.flight.state
        return s.vy_mps, s.vx_mps

    def set_desired_speed(self, speed_mps: float) -> bool:
        if self.mode != AUTO:
            return False
        self.flight.set_desired_speed(speed_mps)
        return True

    def nav_script_time(self) -> tuple[int, int, float, float, int, int] | None:
        nav = self.flight.script_nav if self.mode == AUTO else None
        return None if nav is None else (nav.id, nav.command, nav.arg1, nav.arg2, nav.arg3, nav.arg4)

    def nav_script_time_done(self, script_id: int) -> None:
        if self.mode == AUTO:
            self.flight.script_time_done(script_id)

    @property
    def _origin_deg(self) -> tuple[float, float]:
        # As the script reads it (ahrs:get_origin, whole 1e-7 degrees).
        lat, lon, _ = self.origin_e7()
        return lat / 1e7, lon / 1e7

    def set_target_ned(
        self, pos_ned_m: tuple[float, float, float], vel_ned_mps: tuple[float, float, float], accel_ned_mps2: tuple[float, float, float]
    ) -> bool:
        if self.mode != AUTO:
            return False
        origin = self._origin_deg

        def local(north: float, east: float) -> tuple[float, float]:
            return self.frame.to_local_m(*offset_from_origin_deg(origin, north, east))

        x, y = local(pos_ned_m[0], pos_ned_m[1])
        # Velocity and acceleration through the same mapping (1 s of each), so the two frames
        # agree on their scale as on the position's.
        vx, vy = local(pos_ned_m[0] + vel_ned_mps[0], pos_ned_m[1] + vel_ned_mps[1])
        ax, ay = local(pos_ned_m[0] + accel_ned_mps2[0], pos_ned_m[1] + accel_ned_mps2[1])
        return self.flight.set_script_target(x, y, vx - x, vy - y, ax - x, ay - y)

    def origin_e7(self) -> tuple[int, int, int]:
        return round(self.home[0] * 1e7), round(self.home[1] * 1e7), round(self.home[2] * 100.0)

    def position_ned_m(self) -> tuple[float, float, float]:
        s = self.flight.state
        north, east = ned_from_origin_m(self._origin_deg, *self.frame.to_global_deg(s.x_m, s.y_m))
        return north, east, -s.alt_m

    # --- hooks for the vehicle loop ---------------------------------------------------------

    def step(self, now_s: float) -> list[Message]:
        """Advance the flight to now_s and return events and due telemetry to send."""
        self._advance(now_s)
        s = self.flight.state
        if self.streams.due("position", now_s):
            lat, lon = self.frame.to_global_deg(s.x_m, s.y_m)
            self._out.append(telemetry.global_position_int(s, lat, lon, self.home[2]))
        if self.streams.due("mission_current", now_s):
            self._out.append(telemetry.mission_current(s, len(self.flight.mission)))
        if self.streams.due("battery", now_s):
            self._out.append(telemetry.battery_status(s))
        if self.streams.due("sys_status", now_s):
            ok = self.flight.has_mission() and self.fence.prearm_failure(*self.flight.position_m) is None
            self._out.append(telemetry.sys_status(s, prearm_ok=ok, geofence=self.fence.sys_status()))
            self._out.append(telemetry.ekf_status_report())
            if self.fence.enabled:
                self._out.append(self._fence_status())
        if self.streams.due("gps", now_s):
            lat, lon = self.frame.to_global_deg(s.x_m, s.y_m)
            self._out.append(telemetry.gps_raw_int(s, lat, lon, self.home[2]))
        return self._take()

    def mission_accepted(self, items: Sequence[MissionItem], now_s: float) -> None:
        """The mission protocol accepted a whole new mission: fly it from now on."""
        self._advance(now_s)
        self.flight.load_mission(list(items))
        if self.log is not None:
            self.log.mission(self.flight.state.t_s, list(items))

    def heartbeat_fields(self) -> dict[str, int]:
        """base_mode, custom_mode, system_status for the vehicle's HEARTBEAT."""
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in (AUTO, GUIDED):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode == AUTO:
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return {"base_mode": base, "custom_mode": self.mode, "system_status": status}

    def handle_message(self, msg: Message, now_s: float) -> list[Message]:
        """COMMAND_LONG, COMMAND_INT and SET_MODE addressed to us; anything else is ignored."""
        kind = msg.get_type()
        if kind not in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE"):
            return []
        if getattr(msg, "target_system", 0) not in (0, self.sysid):
            return []
        if kind != "SET_MODE" and getattr(msg, "target_component", 0) not in (0, self.compid):
            return []
        self._advance(now_s)
        if kind == "SET_MODE":
            result = self._set_mode(int(msg.base_mode), int(msg.custom_mode))
            # ArduPilot acknowledges SET_MODE with a COMMAND_ACK whose command is the message id.
            self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, msg)
            return self._take()
        if kind == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        try:
            result = self._command(int(msg.command), tuple(float(v) for v in p))
        except (ValueError, OverflowError):  # NaN or infinite where a number of items or a mode is due
            self._text(f"Command {int(msg.command)}: invalid parameter", mavlink.MAV_SEVERITY_WARNING)
            result = DENIED
        self._ack(int(msg.command), result, msg)
        return self._take()

    def close(self, now_s: float) -> None:
        """Flush the flight to now_s and close the log."""
        self._advance(now_s)
        if self.log is not None:
            self.log.close()

    # --- commands ---------------------------------------------------------------------------

    def _ack(self, command: int, result: int, msg: Message) -> None:
        self._out.append(
            mavlink.MAVLink_command_ack_message(
                command=command,
                result=result,
                progress=0,
                result_param2=0,
                target_system=msg.get_srcSystem(),
                target_component=msg.get_srcComponent(),
            )
        )

    def _refuse(self, why: str) -> int:
        self._text(why, mavlink.MAV_SEVERITY_CRITICAL)
        return FAILED

    def _command(self, command: int, p: tuple[float, ...]) -> int:
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                return self._arm(force=int(p[1]) == FORCE_DISARM)
            return self._disarm_cmd(force=int(p[1]) == FORCE_DISARM)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode(int(p[0]), int(p[1]))
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6])
        if command == mavlink.MAV_CMD_MISSION_START:
            return self._mission_start(int(p[0]))
        if command == MAV_CMD_REQUEST_MESSAGE:
            if int(p[0]) != mavlink.MAVLINK_MSG_ID_HOME_POSITION:
                return UNSUPPORTED
            self._out.append(telemetry.home_position(*self.home))
            return ACCEPTED
        if command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            return self._reboot(int(p[0]))
        if command == mavlink.MAV_CMD_DO_FENCE_ENABLE:
            # GCS_MAVLINK::handle_command_do_fence_enable: 0 off, 1 on (FAILED with no fence
            # present), 2 off for the floor only (the mock checks no floor)
            if int(p[0]) not in (0, 1, 2):
                return FAILED
            if int(p[0]) == 2:
                return ACCEPTED
            return ACCEPTED if self.fence.enable(int(p[0]) == 1) else FAILED
        if command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            try:
                self.flight.set_current(int(p[0]))
            except FlightError as exc:
                return self._refuse(f"Set mission current: {exc}")
            return ACCEPTED
        return UNSUPPORTED

    def _reboot(self, action: int) -> int:
        if action not in (1, 3):
            return UNSUPPORTED
        if self.armed:
            return self._refuse("Reboot refused: vehicle is armed")
        self.reboot_requested = True
        return ACCEPTED

    def rebooted(self) -> None:
        """The vehicle came back from a reboot: modes start over (the mission is kept, as
        ArduPilot keeps it in storage)."""
        self._change_mode(STABILIZE)
        self.flight.hold()
        self.fence.reboot()

    def _arm(self, *, force: bool) -> int:
        if self.armed:
            return ACCEPTED
        if not self.flight.has_mission() and not force:
            return self._refuse("PreArm: no mission loaded")
        why = self.fence.prearm_failure(*self.flight.position_m)
        if why is not None and not force:
            return self._refuse(f"PreArm: {why}")
        if self.mode in (AUTO, LAND) and not force:
            return self._refuse(f"Arm: not in {MODE_NAMES[self.mode]} mode (use GUIDED)")
        self.armed = True
        self._event(EV_ARMED)
        self._text("Arming motors")
        return ACCEPTED

    def _disarm_cmd(self, *, force: bool) -> int:
        if not self.armed:
            return ACCEPTED
        if self.flight.state.airborne and not force:
            return self._refuse("Disarm: vehicle is flying (land first)")
        if self.flight.state.airborne:
            # A forced disarm in flight: the mock has no crash model, it just stops the flight.
            self.flight.land()
        self._disarm("commanded")
        return ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._event(EV_DISARMED, detail=why)
        self._text("Disarming motors")

    def _set_mode(self, base_mode: int, custom_mode: int) -> int:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self._refuse("Mode change: only custom (ArduCopter) modes are supported")
        if custom_mode not in MODE_NAMES:
            return self._refuse(f"Mode change: mode {custom_mode} is not supported by the mock")
        if custom_mode == AUTO:
            if not self.flight.has_mission():
                return self._refuse("Mode change to AUTO failed: no mission loaded")
            if self.flight.state.airborne and self.armed:
                self._change_mode(AUTO)
                if not self.flight.state.mission_running:
                    self.flight.start_mission()
                return ACCEPTED
        self._change_mode(custom_mode)
        self._enter(custom_mode)
        return ACCEPTED

    def _enter(self, mode: int) -> None:
        """What a mode does to the flight as it is entered (AUTO: see _set_mode)."""
        if mode in (GUIDED, LOITER, BRAKE, STABILIZE):
            self.flight.hold()
        elif mode == LAND:
            self.flight.land()
        elif mode == RTL:
            self.flight.rtl()

    def _change_mode(self, mode: int) -> None:
        self._brake_land, self._brake_rest_s = False, None  # a mode of anyone's ends the fence's BRAKE
        if mode != self.mode:
            self.mode = mode
            self._event(EV_MODE, detail=MODE_NAMES[mode], params=(float(mode),))

    def _takeoff(self, alt_m: float) -> int:
        if self.mode != GUIDED:
            return self._refuse("Takeoff: GUIDED mode required")
        if not self.armed:
            return self._refuse("Takeoff: vehicle is disarmed (arm first)")
        try:
            self.flight.takeoff(alt_m)
        except FlightError as exc:
            return self._refuse(f"Takeoff: {exc}")
        return ACCEPTED

    def _mission_start(self, first: int) -> int:
        if not self.armed:
            return self._refuse("Mission start: vehicle is disarmed (arm first)")
        if not self.flight.has_mission():
            return self._refuse("Mission start: no mission loaded")
        try:
            if first > 0:
                self.flight.set_current(first)
        except FlightError as exc:
            return self._refuse(f"Mission start: {exc}")
        self._change_mode(AUTO)
        self.flight.start_mission()
        return ACCEPTED


def params_header(params: FlightParams) -> dict[str, Any]:
    """FlightParams as plain JSON for the log header; an unbounded acceleration (inf, which
    JSON cannot hold) is written as null."""
    out = asdict(params)
    if math.isinf(out["accel_mps2"]):
        out["accel_mps2"] = None
    return out
