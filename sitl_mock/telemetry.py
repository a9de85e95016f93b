"""Telemetry the mock streams, as pymavlink messages built from a FlightState (no I/O).

What ArduCopter streams and the mock copies: GLOBAL_POSITION_INT (time_boot_ms is the simulated
clock, as SITL reports it; alt mm AMSL, relative_alt mm above home, velocities cm/s NED),
MISSION_CURRENT, BATTERY_STATUS (energy_consumed in hJ, the field MAVLink has for energy),
SYS_STATUS (sensor health, the geofence's and the pre-arm bit), FENCE_STATUS (with SYS_STATUS while a
fence is enabled, and at once on a breach), GPS_RAW_INT, and HOME_POSITION on request. Streams run at a rate in *wall* time: at --speedup 100 a 10 Hz simulated stream
would be 1000 messages a second per vehicle, which loopback carries but a 2-core CI box running
three vehicles and a GCS does not need; the flight log has the full-rate truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.flight import FlightState

# MAVLink STATUSTEXT text is 50 characters; longer texts are cut (ArduPilot chunks, we keep one).
STATUSTEXT_LEN = 50


def global_position_int(state: FlightState, lat_deg: float, lon_deg: float, home_alt_m: float) -> mavlink.MAVLink_global_position_int_message:
    hdg = math.degrees(math.atan2(state.vx_mps, state.vy_mps)) % 360.0 if state.speed_mps > 0.01 else 0.0
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms=int(state.t_s * 1000.0) & 0xFFFFFFFF,
        lat=int(round(lat_deg * 1e7)),
        lon=int(round(lon_deg * 1e7)),
        alt=int(round((home_alt_m + state.alt_m) * 1000.0)),
        relative_alt=int(round(state.alt_m * 1000.0)),
        vx=_i16(state.vy_mps * 100.0),  # NED: x north
        vy=_i16(state.vx_mps * 100.0),  # y east
        vz=_i16(-state.vz_mps * 100.0),  # z down
        hdg=int(round(hdg * 100.0)) % 36000,
    )


def mission_current(state: FlightState, total: int) -> mavlink.MAVLink_mission_current_message:
    # mission_state (MISSION_STATE): 1 no mission, 2 not started, 3 active, 5 complete.
    if total <= 1:
        ms = mavlink.MISSION_STATE_NO_MISSION
    elif state.mission_running:
        ms = mavlink.MISSION_STATE_ACTIVE
    else:
        ms = mavlink.MISSION_STATE_NOT_STARTED
    return mavlink.MAVLink_mission_current_message(seq=state.current_seq, total=max(total - 1, 0), mission_state=ms, mission_mode=1 if state.mission_running else 0)


def battery_status(state: FlightState) -> mavlink.MAVLink_battery_status_message:
    return mavlink.MAVLink_battery_status_message(
        id=0,
        battery_function=mavlink.MAV_BATTERY_FUNCTION_ALL,
        type=mavlink.MAV_BATTERY_TYPE_LIPO,
        temperature=32767,  # unknown
        voltages=[65535] * 10,
        current_battery=-1,
        current_consumed=-1,
        energy_consumed=int(state.energy_j / 100.0),  # hJ
        battery_remaining=-1,
    )


#: The sensors the mock reports as present, enabled and healthy (gyro, accelerometer, compass,
#: barometer, GPS, AHRS), as ArduCopter does on a good day.
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_AHRS
)


def sys_status(
    state: FlightState, *, prearm_ok: bool = True, geofence: tuple[bool, bool, bool] = (False, False, False)
) -> mavlink.MAVLink_sys_status_message:
    """Sensor health and ArduPilot's pre-arm bit (MAV_SYS_STATUS_PREARM_CHECK: present and enabled
    always, healthy while arming would be allowed), as a GCS reads the autopilot's own verdict.
    geofence: the MAV_SYS_STATUS_GEOFENCE bits (present, enabled, healthy), sitl_mock.fence's
    `Fence.sys_status`: unhealthy while a fence is breached."""
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    present, enabled, healthy = geofence
    return mavlink.MAVLink_sys_status_message(
        onboard_control_sensors_present=SENSORS | prearm | (fence if present else 0),
        onboard_control_sensors_enabled=SENSORS | prearm | (fence if enabled else 0),
        onboard_control_sensors_health=SENSORS | (prearm if prearm_ok else 0) | (fence if healthy else 0),
        load=0,
        voltage_battery=65535,
        current_battery=-1,
        battery_remaining=-1,
        drop_rate_comm=0,
        errors_comm=0,
        errors_count1=0,
        errors_count2=0,
        errors_count3=0,
        errors_count4=0,
    )


def fence_status(breached: bool, count: int, breach_type: int, breach_time_ms: int) -> mavlink.MAVLink_fence_status_message:
    """FENCE_STATUS as GCS_MAVLINK::send_fence_status sends it (only while a fence is enabled):
    breach_status 1 while breached, the count of breaches, FENCE_BREACH type, the vehicle's ms at
    the breach, and FENCE_MITIGATE_NONE (Copter's avoidance is not limiting: the mock has none)."""
    return mavlink.MAVLink_fence_status_message(
        breach_status=1 if breached else 0,
        breach_count=int(count) & 0xFFFF,
        breach_type=int(breach_type),
        breach_time=int(breach_time_ms) & 0xFFFFFFFF,
        breach_mitigation=mavlink.FENCE_MITIGATE_NONE,
    )


def gps_raw_int(state: FlightState, lat_deg: float, lon_deg: float, home_alt_m: float) -> mavlink.MAVLink_gps_raw_int_message:
    """A 3D fix with a good geometry where the vehicle is (the mock's GPS never fails)."""
    hdg = math.degrees(math.atan2(state.vx_mps, state.vy_mps)) % 360.0 if state.speed_mps > 0.01 else 0.0
    return mavlink.MAVLink_gps_raw_int_message(
        time_usec=int(state.t_s * 1e6),
        fix_type=mavlink.GPS_FIX_TYPE_3D_FIX,
        lat=int(round(lat_deg * 1e7)),
        lon=int(round(lon_deg * 1e7)),
        alt=int(round((home_alt_m + state.alt_m) * 1000.0)),
        eph=80,
        epv=120,
        vel=int(round(state.speed_mps * 100.0)) & 0xFFFF,
        cog=int(round(hdg * 100.0)) % 36000,
        satellites_visible=12,
    )


def ekf_status_report() -> mavlink.MAVLink_ekf_status_report_message:
    """ArduPilot's EKF summary: the mock's estimate is the truth, so every solution is good."""
    flags = (
        mavlink.EKF_ATTITUDE
        | mavlink.EKF_VELOCITY_HORIZ
        | mavlink.EKF_VELOCITY_VERT
        | mavlink.EKF_POS_HORIZ_REL
        | mavlink.EKF_POS_HORIZ_ABS
        | mavlink.EKF_POS_VERT_ABS
        | mavlink.EKF_PRED_POS_HORIZ_REL
        | mavlink.EKF_PRED_POS_HORIZ_ABS
    )
    return mavlink.MAVLink_ekf_status_report_message(
        flags=flags, velocity_variance=0.01, pos_horiz_variance=0.01, pos_vert_variance=0.01, compass_variance=0.01, terrain_alt_variance=0.0
    )


def home_position(lat_deg: float, lon_deg: float, alt_m: float) -> mavlink.MAVLink_home_position_message:
    """HOME_POSITION (alt mm AMSL), sent on MAV_CMD_REQUEST_MESSAGE and when home is set."""
    return mavlink.MAVLink_home_position_message(
        latitude=int(round(lat_deg * 1e7)),
        longitude=int(round(lon_deg * 1e7)),
        altitude=int(round(alt_m * 1000.0)),
        x=0.0,
        y=0.0,
        z=0.0,
        q=[1.0, 0.0, 0.0, 0.0],
        approach_x=0.0,
        approach_y=0.0,
        approach_z=0.0,
    )


def statustext(text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> mavlink.MAVLink_statustext_message:
    return mavlink.MAVLink_statustext_message(severity=severity, text=text[:STATUSTEXT_LEN].encode("ascii", "replace"))


def named_value_float(time_ms: int, name: str, value: float) -> mavlink.MAVLink_named_value_float_message:
    """NAMED_VALUE_FLOAT as ArduPilot's gcs:send_named_float sends it: stamped with the boot clock (ms)."""
    return mavlink.MAVLink_named_value_float_message(time_boot_ms=int(time_ms) & 0xFFFFFFFF, name=name[:10].encode("ascii", "replace"), value=float(value))


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


@dataclass
class Streams:
    """Wall-clock rate limiter for the periodic streams: `due(name, now_s)` is True at most
    `hz[name]` times a second."""

    hz: dict[str, float] = field(default_factory=lambda: {"position": 20.0, "mission_current": 2.0, "battery": 2.0, "sys_status": 1.0, "gps": 1.0})
    _next: dict[str, float] = field(default_factory=dict)

    def due(self, name: str, now_s: float) -> bool:
        rate = self.hz.get(name, 0.0)
        if rate <= 0:
            return False
        nxt = self._next.get(name, -math.inf)
        if now_s < nxt:
            return False
        # Catch up without bursts after a stall: the next slot is one period from now.
        self._next[name] = max(nxt + 1.0 / rate, now_s) if now_s - nxt < 1.0 / rate else now_s + 1.0 / rate
        return True
