"""ArduCopter parameters a mission needs, and the `.parm` files that carry them (pure).

    mission_params(mission, scenario) -> ParamSet     per UAV: parameters, reasons, warnings
    format_parm(param_set) -> str                     the uav<N>.parm text
    parse_parm(text, source=...) -> dict[str, float]  read one back (MAVProxy's rules, stricter)

What goes in a UAV's file (ArduCopter 4.5 to 4.7-dev names and units, the firmware of
`tests/data/ardupilot-sitl/`):

- WPNAV_SPEED (cm/s, float, range 10-2000): the fastest leg's DO_CHANGE_SPEED, rounded up to a
  whole cm/s. ArduCopter flies WPNAV_SPEED wherever no DO_CHANGE_SPEED of the mission applies:
  before the first one, and after AUTO is re-entered (the mission resumes at WPNAV_SPEED until the
  next speed item), so set below the plan a resumed mission falls behind it. It is not a cap on
  DO_CHANGE_SPEED: the SITL flight at a 45 degree lean reached 15.2 m/s with WPNAV_SPEED at its
  stock 10 m/s. A leg above 20 m/s cannot be set: warning, WPNAV_SPEED written as 2000.
- WPNAV_ACCEL (cm/s^2, float, range 50-500) from the scenario's `uavs.max_accel_mps2` when finite
  (the plan's acceleration limit is the one the copter must keep, or it runs early or late).
- ANGLE_MAX (centidegrees, int16, range 1000-8000): the airframe, not WPNAV_SPEED, caps the
  speed (stock 30 degrees: 10.3 m/s, whatever DO_CHANGE_SPEED asks). Written only when the fastest
  leg needs more lean than the stock 30 degrees (the `lean_for_speed_deg` model below), rounded up
  to a whole degree; a leg beyond ArduCopter's 80 degree limit is a warning.

Not written, on the SITL evidence: WPNAV_SPEED_UP/DN and LAND_SPEED (take-off and landing are
outside the plan's timed span, which starts with every UAV at altitude, so the stock rates only
move the synchronised start, which the GCS waits for), WPNAV_RADIUS (waypoints are passed through;
arrival is measured within 2 m, the stock radius).
- WPNAV_JERK (m/s^3, float, range 1-20) from `uavs.max_jerk_mps3` when finite: the exporter
  times every leg with that jerk, so the copter must fly it (the stock 1 m/s^3 when unset, as in
  the SITL flights).
- SCR_ENABLE 1 (int8) and the WSN_* parameters of `mission/ardupilot/wsn_wakeup.lua` at the
  script's defaults, for a mission with DO_SEND_SCRIPT_MESSAGE wake-ups (UAV 1's, with the script
  wake-up): without the script those commands do nothing. SCR_ENABLE takes effect at the next
  boot, and the WSN_* parameters exist only once the script runs (`gcs upload --params --reboot`).

- The geofence, every UAV's (`fence_params`; the polygons themselves are the FENCE mission items
  of `fence.waypoints` and the .plan's geoFence, `mission.export.fence`, which the vehicle must be
  sent): FENCE_ENABLE 1, FENCE_TYPE 5 (polygons + maximum altitude, not the stock circle round
  home), FENCE_ACTION 4 (Brake or Land: RTL flies a straight line home, through a zone if one is in
  the way), FENCE_ALT_MAX above the mission's highest altitude, FENCE_MARGIN the least clearance
  the plan keeps from the fence. FENCE_TOTAL is not written: it still exists in 4.7 but counts the
  stored fence for the legacy FENCE_POINT protocol, and the vehicle sets it itself on an upload
  ("do not update manually"). Values and ranges from AC_Fence.cpp / AC_Fence.h.

Firmware from 2026 on renamed ANGLE_MAX to ATC_ANGLE_MAX in degrees (ArduPilot PR 31978, with a
parameter conversion); the file says so in a comment, and such a vehicle rejects ANGLE_MAX as
unknown (no PARAM_VALUE), which `gcs upload --params` reports by name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.errors import PlanFileError
from mission.export.items import UavMission
from mission.ardupilot import SCRIPT_NAME, SCRIPT_PARAMS, TIMEKEEPER_NAME, TIMEKEEPER_PARAMS, is_timing_mark, is_wakeup_message
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_GLOBAL_RELATIVE_ALT, MissionItem
from mission.scenario import Scenario

#: Standard gravity (m/s^2), as ArduPilot's GRAVITY_MSS.
GRAVITY_MPS2 = 9.80665

# --- ArduCopter's parameter limits (AC_WPNav.cpp and AC_AttitudeControl.cpp @Range) -----------

WPNAV_SPEED_MIN_CMS = 10.0
WPNAV_SPEED_MAX_CMS = 2000.0
WPNAV_ACCEL_MIN_CMSS = 50.0
WPNAV_ACCEL_MAX_CMSS = 500.0
WPNAV_JERK_MIN_MPS3 = 1.0
WPNAV_JERK_MAX_MPS3 = 20.0
ANGLE_MAX_STOCK_CDEG = 3000  # AC_ATTITUDE_CONTROL_ANGLE_MAX_DEFAULT, 30 degrees
ANGLE_MAX_MIN_CDEG = 1000
ANGLE_MAX_MAX_CDEG = 8000  # AC_ATTITUDE_CONTROL_ANGLE_LIMIT_MAX, 80 degrees

# --- the geofence (AC_Fence.h, AC_Fence.cpp @Values / @Range) ---------------------------------

FENCE_TYPE_ALT_MAX = 1  # AC_FENCE_TYPE_ALT_MAX
FENCE_TYPE_CIRCLE = 2  # AC_FENCE_TYPE_CIRCLE: FENCE_RADIUS round home, stock 300 m
FENCE_TYPE_POLYGON = 4  # AC_FENCE_TYPE_POLYGON: the inclusion/exclusion polygons of the FENCE items
FENCE_ACTION_BRAKE_OR_LAND = 4  # AC_Fence::Action::BRAKE ("Brake or Land" in Copter's @Values)
FENCE_MARGIN_MIN_M = 1.0
FENCE_MARGIN_MAX_M = 10.0
FENCE_ALT_MAX_MAX_M = 1000.0
#: FENCE_ALT_MAX is this far above the mission's highest altitude, plus FENCE_MARGIN (m).
FENCE_ALT_HEADROOM_M = 10.0

#: MAV_PARAM_TYPE of each parameter as ArduCopter declares it (AP_Float, AP_Int16); a GCS checks
#: the PARAM_VALUE echo against the type the vehicle reports, these are what the mock declares.
PARAM_TYPES: dict[str, int] = {
    "WPNAV_SPEED": mavlink.MAV_PARAM_TYPE_REAL32,
    "WPNAV_ACCEL": mavlink.MAV_PARAM_TYPE_REAL32,
    "WPNAV_JERK": mavlink.MAV_PARAM_TYPE_REAL32,
    "ANGLE_MAX": mavlink.MAV_PARAM_TYPE_INT16,
    "SCR_ENABLE": mavlink.MAV_PARAM_TYPE_INT8,
    "FENCE_ENABLE": mavlink.MAV_PARAM_TYPE_INT8,
    "FENCE_TYPE": mavlink.MAV_PARAM_TYPE_INT8,
    "FENCE_ACTION": mavlink.MAV_PARAM_TYPE_INT8,
    "FENCE_ALT_MAX": mavlink.MAV_PARAM_TYPE_REAL32,
    "FENCE_MARGIN": mavlink.MAV_PARAM_TYPE_REAL32,
    # a script's parameters are all floats (AP_Float)
    **{p.name: mavlink.MAV_PARAM_TYPE_REAL32 for p in SCRIPT_PARAMS + TIMEKEEPER_PARAMS},
}

#: Longest parameter name MAVLink carries (PARAM_SET.param_id is char[16]).
PARAM_NAME_MAX = 16

# --- speed <-> lean: drag calibrated on the SITL flights ---------------------------------------

#: Top speeds flown by the stock SITL quad (`tests/data/ardupilot-sitl/README.md`, straight 1000 m
#: leg at DO_CHANGE_SPEED 30 m/s): (ANGLE_MAX in degrees, top ground speed in m/s).
SITL_TOP_SPEEDS: tuple[tuple[float, float], ...] = ((30.0, 10.34), (45.0, 15.24))


def _drag_coefficients() -> tuple[float, float]:
    """(a in 1/s, b in 1/m) of the steady level-flight balance g tan(lean) = a v + b v^2.

    Pure quadratic drag (v ~ sqrt(tan lean), a = 0) through the 30 degree point predicts 13.6 m/s
    at 45 degrees, 11% under the 15.24 flown; a linear term (rotor drag, proportional to speed)
    beside the quadratic (body drag) fits both points exactly with both coefficients positive,
    which is the physical check on the fit. Solved from the two points (a 2x2 linear system)."""
    (l1, v1), (l2, v2) = SITL_TOP_SPEEDS
    r1, r2 = GRAVITY_MPS2 * math.tan(math.radians(l1)), GRAVITY_MPS2 * math.tan(math.radians(l2))
    det = v1 * v2 * v2 - v2 * v1 * v1
    a = (r1 * v2 * v2 - r2 * v1 * v1) / det
    b = (v1 * r2 - v2 * r1) / det
    return a, b


DRAG_LINEAR_PER_S, DRAG_QUADRATIC_PER_M = _drag_coefficients()  # about 0.346 1/s and 0.0195 1/m


def lean_for_speed_deg(speed_mps: float) -> float:
    """Lean angle (degrees) at which drag balances thrust at `speed_mps` in level flight: the
    ANGLE_MAX whose top speed is `speed_mps`. Beyond 45 degrees it is extrapolated."""
    v = max(float(speed_mps), 0.0)
    return math.degrees(math.atan((DRAG_LINEAR_PER_S * v + DRAG_QUADRATIC_PER_M * v * v) / GRAVITY_MPS2))


def top_speed_mps(lean_deg: float) -> float:
    """Top level speed (m/s) at a lean limit of `lean_deg` degrees: the inverse of
    lean_for_speed_deg (the positive root of b v^2 + a v - g tan(lean) = 0)."""
    a, b = DRAG_LINEAR_PER_S, DRAG_QUADRATIC_PER_M
    rhs = GRAVITY_MPS2 * math.tan(math.radians(min(max(lean_deg, 0.0), 89.9)))
    return (-a + math.sqrt(a * a + 4.0 * b * rhs)) / (2.0 * b)


# --- data -----------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Parameter:
    """One parameter to set: `value` in ArduCopter's units, `param_type` a MAV_PARAM_TYPE."""

    name: str
    value: float
    param_type: int
    reason: str


@dataclass(frozen=True, kw_only=True)
class Leg:
    """A leg of the mission, named by the DO_CHANGE_SPEED item that sets its speed."""

    uav_id: int
    seq: int
    speed_mps: float


@dataclass(frozen=True, kw_only=True)
class ParamWarning:
    """Legs that ask more than ArduCopter can be set for: `limit` says which and how much."""

    uav_id: int
    parameter: str
    limit: str
    legs: tuple[Leg, ...]

    @property
    def message(self) -> str:
        legs = ", ".join(f"item {leg.seq} at {leg.speed_mps:.2f} m/s" for leg in self.legs)
        noun = "leg" if len(self.legs) == 1 else "legs"
        return f"uav{self.uav_id}: {len(self.legs)} {noun} beyond {self.limit}: {legs}"


@dataclass(frozen=True, kw_only=True)
class ParamSet:
    """What one UAV's mission needs of the autopilot."""

    uav_id: int
    params: tuple[Parameter, ...]
    warnings: tuple[ParamWarning, ...]
    fastest_leg_mps: float | None

    def values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.params}


# --- computing ------------------------------------------------------------------------------


def speed_legs(uav_id: int, items: Sequence[MissionItem]) -> tuple[Leg, ...]:
    """Every horizontal DO_CHANGE_SPEED (speed type 0 airspeed or 1 ground speed: a copter treats
    both as ground speed) with a positive speed."""
    return tuple(
        Leg(uav_id=uav_id, seq=i.seq, speed_mps=float(i.param2))
        for i in items
        if i.command == MAV_CMD_DO_CHANGE_SPEED and int(i.param1) in (0, 1) and i.param2 > 0
    )


#: The time-keeper commands at most uavs.max_speed_mps less this (m/s).
TIMEKEEPER_SPEED_MARGIN_MPS = 0.3
#: A tracked flight's WPNAV_ACCEL is this times the plan's acceleration limit.
TRACK_ACCEL_HEADROOM = 1.5


def _ceil(value: float) -> int:
    # round first: 10 m/s is 1000.0000000000001 cm/s in binary, which must stay 1000
    return math.ceil(round(value, 6))


def mission_params(mission: UavMission, scenario: Scenario) -> ParamSet:
    """The parameters `mission` needs on its copter (the geofence's included), and warnings for
    what cannot be set."""
    flight = params_for_items(
        mission.uav_id, mission.items, max_accel_mps2=scenario.uavs.max_accel_mps2, max_jerk_mps3=scenario.uavs.max_jerk_mps3,
        max_speed_mps=scenario.uavs.max_speed_mps, design_wind_mps=scenario.uavs.design_wind_mps,
    )
    return replace(flight, params=flight.params + fence_params(scenario, mission.items))


def fence_clearance_m(scenario: Scenario) -> float:
    """The least clearance the plan keeps from the fence: area.fence_margin_m from the site's edge,
    each zone's resolved margin_m from the zone (planned paths keep uavs.tracking_margin_m more)."""
    return min([scenario.area.fence_margin_m] + [float(z.margin_m or 0.0) for z in scenario.nofly_zones()])


def highest_altitude_m(items: Sequence[MissionItem], default_m: float) -> float:
    """The highest altitude above home the mission flies at (its relative-altitude NAV items)."""
    return max((it.z for it in items if it.is_nav and it.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT), default=default_m)


def fence_params(scenario: Scenario, items: Sequence[MissionItem]) -> tuple[Parameter, ...]:
    """What ArduCopter needs to enforce the export's fence (site and no-fly polygons) on `items`."""
    clearance = fence_clearance_m(scenario)
    margin = min(max(clearance, FENCE_MARGIN_MIN_M), FENCE_MARGIN_MAX_M)
    top = highest_altitude_m(items, scenario.uavs.altitude_m)
    alt_max = float(_ceil(top + FENCE_ALT_HEADROOM_M + margin))
    fence_type = FENCE_TYPE_POLYGON
    if alt_max <= FENCE_ALT_MAX_MAX_M:
        fence_type |= FENCE_TYPE_ALT_MAX

    def param(name: str, value: float, reason: str) -> Parameter:
        return Parameter(name=name, value=float(value), param_type=PARAM_TYPES[name], reason=reason)

    if fence_type & FENCE_TYPE_ALT_MAX:
        type_why = (f"the site and no-fly polygons (4) and a ceiling (1) at FENCE_ALT_MAX; not the circle round home (2, in the "
                    f"stock 7), whose 300 m FENCE_RADIUS does not fit the site")
    else:
        type_why = (f"the site and no-fly polygons (4) only: a ceiling above {top:g} m would be past FENCE_ALT_MAX's "
                    f"{FENCE_ALT_MAX_MAX_M:g} m maximum; not the circle round home (2, in the stock 7)")
    params = [
        param("FENCE_ENABLE", 1, "enforce the fence from boot; its polygons are fence.waypoints (MAVProxy `fence load`) or the "
                                 "geoFence of uav<N>.plan, which must be uploaded too, or the polygons enforce nothing; "
                                 "a copter outside it cannot arm"),
        param("FENCE_TYPE", fence_type, type_why),
        param("FENCE_ACTION", FENCE_ACTION_BRAKE_OR_LAND,
              "Brake or Land: stop where the breach is seen and hold for the operator (Land only where Brake cannot be "
              "entered, and past 100 m outside the fence); RTL (the stock 1) and SmartRTL's fallback fly a straight line "
              "home, through a no-fly zone if one is in the way"),
    ]
    if fence_type & FENCE_TYPE_ALT_MAX:
        params.append(param(
            "FENCE_ALT_MAX", alt_max,
            f"the mission's highest altitude {top:g} m plus {FENCE_ALT_HEADROOM_M:g} m for climbs and overshoot plus "
            f"FENCE_MARGIN, ArduPilot's own margin below the ceiling (the stock 100 m is breached by a flight at 100 m)",
        ))
    margin_why = (f"the least clearance the plan keeps from the fence, {clearance:g} m (area.fence_margin_m from the site's "
                  f"edge, each zone's margin_m; planned paths keep uavs.tracking_margin_m more): ArduPilot's avoidance stops "
                  f"a copter this far from the fence and reports margin breaches from here, so a copter on its plan never meets it")
    if margin > clearance:
        margin_why += (f"; raised to the documented minimum of {FENCE_MARGIN_MIN_M:g} m, more than the plan keeps: a copter "
                       f"in a mode with avoidance (Loiter, Guided) may stop short of a point planned closer")
    elif margin < clearance:
        margin_why += f"; capped at the documented maximum of {FENCE_MARGIN_MAX_M:g} m"
    params.append(param("FENCE_MARGIN", margin, margin_why))
    return tuple(params)


def params_for_items(
    uav_id: int, items: Sequence[MissionItem], *, max_accel_mps2: float, max_jerk_mps3: float = math.inf,
    max_speed_mps: float | None = None, design_wind_mps: float = 0.0,
) -> ParamSet:
    """mission_params on the items alone (uav_id names the UAV in warnings)."""
    uav = uav_id
    legs = speed_legs(uav, items)
    fastest = max((leg.speed_mps for leg in legs), default=None)
    params: list[Parameter] = []
    warnings: list[ParamWarning] = []

    marks = sum(1 for i in items if is_timing_mark(i))
    if marks and max_speed_mps is not None and math.isfinite(max_speed_mps):
        # The position controller chases the time-keeper's targets at up to WPNAV_SPEED; ArduCopter
        # overshoots a commanded speed by up to about 0.1 m/s.
        speed_cms = float(min(max(round((max_speed_mps - TIMEKEEPER_SPEED_MARGIN_MPS) * 100.0), WPNAV_SPEED_MIN_CMS), WPNAV_SPEED_MAX_CMS))
        why = (f"the time-keeper's top speed (the position controller follows {TIMEKEEPER_NAME}'s targets at up to it): uavs.max_speed_mps "
               f"{max_speed_mps:g} m/s less {TIMEKEEPER_SPEED_MARGIN_MPS:g} m/s, as ArduCopter overshoots a commanded speed a little")
    elif fastest is None:
        speed_cms = 1000.0
        why = "no DO_CHANGE_SPEED in the mission: the stock 10 m/s"
    else:
        speed_cms = float(min(max(_ceil(fastest * 100.0), WPNAV_SPEED_MIN_CMS), WPNAV_SPEED_MAX_CMS))
        why = f"fastest leg {fastest:.2f} m/s; the speed of legs no DO_CHANGE_SPEED reaches (e.g. after AUTO is re-entered)"
        over = tuple(leg for leg in legs if leg.speed_mps * 100.0 > WPNAV_SPEED_MAX_CMS)
        if over:
            warnings.append(ParamWarning(uav_id=uav, parameter="WPNAV_SPEED", limit="WPNAV_SPEED's maximum of 20 m/s", legs=over))
            why += "; capped at the 20 m/s maximum"
    params.append(Parameter(name="WPNAV_SPEED", value=speed_cms, param_type=PARAM_TYPES["WPNAV_SPEED"], reason=why))

    # The limits the plan was made (and the exporter timed) with: the copter must fly them. A
    # tracked flight's position controller gets headroom over the plan's acceleration: at the
    # limit itself it falls metres behind a plan that brakes as hard as it may.
    accel_mps2, accel_why = max_accel_mps2, f"the plan's acceleration limit uavs.max_accel_mps2 = {max_accel_mps2:g} m/s^2"
    if marks and math.isfinite(max_accel_mps2):
        accel_mps2 = max_accel_mps2 * TRACK_ACCEL_HEADROOM
        accel_why = (f"{TRACK_ACCEL_HEADROOM:g} x the plan's acceleration limit uavs.max_accel_mps2 = {max_accel_mps2:g} m/s^2: "
                     f"the headroom {TIMEKEEPER_NAME}'s position targets need to be flown without falling behind")
    for name, value, scale, lo, hi, unit, why in (
        ("WPNAV_ACCEL", accel_mps2, 100.0, WPNAV_ACCEL_MIN_CMSS, WPNAV_ACCEL_MAX_CMSS, "m/s^2", accel_why),
        ("WPNAV_JERK", max_jerk_mps3, 1.0, WPNAV_JERK_MIN_MPS3, WPNAV_JERK_MAX_MPS3, "m/s^3",
         f"the jerk the exporter timed every leg with, uavs.max_jerk_mps3 = {max_jerk_mps3:g} m/s^3"),
    ):
        if not math.isfinite(value):
            continue
        raw = round(value * scale, 6)
        if not lo <= raw <= hi:
            raw = min(max(raw, lo), hi)
            # every leg is planned within the limit, so all speed legs are affected
            warnings.append(
                ParamWarning(uav_id=uav, parameter=name, limit=f"{name}'s range of {lo / scale:g}-{hi / scale:g} {unit} (plan: {value:g} {unit})", legs=legs)
            )
            why += f"; outside the {lo / scale:g}-{hi / scale:g} {unit} range, written as {raw / scale:g}"
        params.append(Parameter(name=name, value=float(raw), param_type=PARAM_TYPES[name], reason=why))

    # The lean limit is set for the fastest airspeed the missions need: their fastest ground
    # speed (the time-keeper's cap, for a tracked mission) into the design wind.
    airspeed = speed_cms / 100.0 if marks else fastest
    if airspeed is not None:
        airspeed += design_wind_mps
    if airspeed is not None:
        lean = lean_for_speed_deg(airspeed)
        angle_cdeg = 100 * _ceil(lean)
        if angle_cdeg > ANGLE_MAX_MAX_CDEG:
            reach = top_speed_mps(ANGLE_MAX_MAX_CDEG / 100.0)
            over = tuple(leg for leg in legs if lean_for_speed_deg(leg.speed_mps) > ANGLE_MAX_MAX_CDEG / 100.0)
            warnings.append(
                ParamWarning(uav_id=uav, parameter="ANGLE_MAX", limit=f"the top speed at ANGLE_MAX's 80 degree maximum ({reach:.1f} m/s)", legs=over)
            )
            angle_cdeg = ANGLE_MAX_MAX_CDEG
        if angle_cdeg > ANGLE_MAX_STOCK_CDEG:
            wind = f" into a {design_wind_mps:g} m/s wind (uavs.design_wind_mps)" if design_wind_mps > 0 else ""
            why = (f"{'top speed' if marks else 'fastest leg'} {airspeed - design_wind_mps:.2f} m/s{wind} needs a {lean:.1f} degree lean "
                   f"(stock 30 degrees tops out at {top_speed_mps(30.0):.1f} m/s)")
            if lean > 45.0:
                why += "; beyond the 45 degrees flown in SITL the drag model is extrapolated"
            params.append(Parameter(name="ANGLE_MAX", value=float(angle_cdeg), param_type=PARAM_TYPES["ANGLE_MAX"], reason=why))

    wakeups = sum(1 for i in items if is_wakeup_message(i))
    if marks or wakeups:
        acts = [f"{wakeups} DO_SEND_SCRIPT_MESSAGE wake-up(s) ({SCRIPT_NAME})"] if wakeups else []
        acts += [f"{marks} timing marks ({TIMEKEEPER_NAME})"] if marks else []
        params.append(Parameter(
            name="SCR_ENABLE", value=1.0, param_type=PARAM_TYPES["SCR_ENABLE"],
            reason=f"Lua scripting (copy scripts/ to the vehicle's scripts/ folder) for the mission's "
                   f"{' and '.join(acts)}; takes effect after a reboot",
        ))
    if wakeups:
        params += [
            Parameter(name=p.name, value=p.default, param_type=PARAM_TYPES[p.name], reason=f"{SCRIPT_NAME}: {p.reason}")
            for p in SCRIPT_PARAMS
        ]
    if marks:
        params += [
            Parameter(name=p.name, value=p.default, param_type=PARAM_TYPES[p.name], reason=f"{TIMEKEEPER_NAME}: {p.reason}")
            for p in TIMEKEEPER_PARAMS
        ]

    return ParamSet(uav_id=uav, params=tuple(params), warnings=tuple(warnings), fastest_leg_mps=fastest)


# --- the file -------------------------------------------------------------------------------


def format_value(value: float) -> str:
    """Whole numbers without a fraction (as ArduPilot's own .parm files), else up to 7 digits."""
    if float(value).is_integer():
        return str(int(value))
    return f"{value:.7g}"


def format_parm(param_set: ParamSet) -> str:
    """The `NAME VALUE` file MAVProxy (`param load`) and Mission Planner read.

    Reasons go on comment lines of their own: MAVProxy strips `#` to the end of a line, but
    Mission Planner wants exactly two fields on a parameter line."""
    lines = [
        f"# uav{param_set.uav_id}: ArduCopter parameters this mission needs (wsn-mission export)",
        "# ArduCopter 4.5-4.7 names; firmware with ATC_ANGLE_MAX (degrees) instead of ANGLE_MAX needs the rename",
    ]
    for w in param_set.warnings:
        lines.append(f"# WARNING: {w.message}")
    for p in param_set.params:
        lines.append(f"# {p.name}: {p.reason}")
        lines.append(f"{p.name:<16} {format_value(p.value)}")
    return "\n".join(lines) + "\n"


def parse_parm(text: str, *, source: str = "<parm>") -> dict[str, float]:
    """Parameters of a .parm file, in file order. Accepts what MAVProxy's `param load` does
    (`#` comments anywhere, `NAME VALUE` or `NAME,VALUE`, 0x hex) but refuses what it would skip
    with a printed complaint: a line without exactly two fields, a non-number, a name too long
    for MAVLink, a name given twice. PlanFileError names the file and line."""
    out: dict[str, float] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) != 2:
            raise PlanFileError(f"{source}:{n}: expected NAME VALUE, got {raw.strip()!r}")
        name, text_value = fields[0].upper(), fields[1]
        if len(name) > PARAM_NAME_MAX or not all(c.isalnum() or c == "_" for c in name):
            raise PlanFileError(f"{source}:{n}: {fields[0]!r} is not a parameter name (A-Z, 0-9, _, at most 16)")
        try:
            value = float(int(text_value[2:], 16)) if text_value.lower().startswith("0x") else float(text_value)
        except ValueError:
            raise PlanFileError(f"{source}:{n}: {name}: {text_value!r} is not a number") from None
        if not math.isfinite(value):
            raise PlanFileError(f"{source}:{n}: {name}: {text_value!r} is not a finite number")
        if name in out:
            raise PlanFileError(f"{source}:{n}: {name} is given twice")
        out[name] = value
    return out


__all__ = [
    "ANGLE_MAX_MAX_CDEG",
    "ANGLE_MAX_STOCK_CDEG",
    "FENCE_ACTION_BRAKE_OR_LAND",
    "FENCE_TYPE_ALT_MAX",
    "FENCE_TYPE_POLYGON",
    "PARAM_TYPES",
    "SITL_TOP_SPEEDS",
    "WPNAV_SPEED_MAX_CMS",
    "Leg",
    "ParamSet",
    "ParamWarning",
    "Parameter",
    "fence_clearance_m",
    "fence_params",
    "format_parm",
    "lean_for_speed_deg",
    "mission_params",
    "params_for_items",
    "parse_parm",
    "speed_legs",
    "top_speed_mps",
]
