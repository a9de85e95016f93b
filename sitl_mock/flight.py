"""A pure flight model of a copter flying a MAVLink mission: no I/O, no clock reads.

The model lives in a simulated clock that only `FlightModel.step(dt_s)` advances. It works in a
local frame (x east, y north, metres, altitude above home); the one conversion from the mission's
latitude/longitude is injected as a `Frame`, so the model is testable without geodesy and the
vehicle can hand it the same converter the planner uses.

What it flies (ArduCopter's AUTO semantics, simplified where the note says so):

- NAV_TAKEOFF climbs vertically at `climb_rate_mps` (ArduCopter WPNAV_SPEED_UP, 2.5 m/s) to the
  item's altitude; an item below the current altitude completes at once (the replay takes off
  in GUIDED first, so the mission's own take-off is already done when the mission starts).
- NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND fly a straight leg to the item's point (lat = lon = 0
  means "here", as in ArduPilot). A waypoint with hold 0 followed by another positional item is
  passed through without stopping; every other item ends in a stop (hold, loiter, land, last item).
- The along-track speed is decided by a `LegModel` (below). The default, `AsWrittenLegModel`,
  flies what the mission says: the DO_CHANGE_SPEED ground speed (persisting until the next one;
  the default is WPNAV_SPEED, 10 m/s) with a bounded acceleration, speeding up after a waypoint
  and slowing before one when the next leg is slower or stops. Turns at pass-through waypoints
  are taken without slowing (each LegAhead carries its turn angle for a model that does slow).
  `accel_mps2 = inf` is no limit: the speeds step at the waypoints, the exporter's own timing
  model. `sitl_mock.arducopter.ArduCopterLegModel` (`sitl-mock --leg-model arducopter`) flies
  like ArduCopter instead (jerk, speed cap, short legs slow, corners, a stop always possible at
  the end of the next leg), calibrated against ArduCopter SITL flights.
- Integration is exact in continuous time: a tick is split wherever something happens inside
  it (an arrival, a hold's end, a change of the leg model's acceleration), and the rest of the
  tick is flown from there by the new leg's own speed profile. Ticks only sample the flight, so
  arrival times do not depend on `tick_s` (the 0.02 s tick used to cost up to ~0.01 s per
  speed change at the replay's 1000 m/s^2: 0.04 s over the paper plan).
- DO commands run when the preceding NAV item completes, as in ArduPilot's AP_Mission: a
  DO_CHANGE_SPEED right after waypoint k sets the speed of the leg that leaves k, and a wake-up
  command (DO_SEND_SCRIPT_MESSAGE, DO_SET_RELAY) right after waypoint k fires at the arrival at k.
- NAV_LAND descends at `descent_rate_mps` (WPNAV_SPEED_DN, 1.5 m/s) down to `land_alt_low_m`
  (LAND_ALT_LOW, 10 m), then at `land_speed_mps` (LAND_SPEED, 0.5 m/s).
- RTL (`rtl`, ArduCopter's RTL mode, simplified): brake to a stop, climb to `rtl_alt_m` (RTL_ALT,
  15 m) when lower, fly a straight leg home at WPNAV_SPEED (RTL_SPEED 0) through the leg model,
  hover `rtl_loiter_s` (RTL_LOIT_TIME, 5 s) over home, then land as NAV_LAND does. (ArduCopter
  also has a cone for the return altitude and a final altitude; the mock returns at its own
  altitude and lands.)

- Scripts steer it as ArduCopter's scripting does (sitl_mock.commands passes the calls on):
  `set_desired_speed` is a DO_CHANGE_SPEED from now on (the leg model decides how the flown
  speed follows it), `set_current_cmd` jumps as AP_Mission does (a hold being flown ends there).
- NAV_SCRIPT_TIME hands the vehicle to a script (ArduCopter's ModeAuto NAV_SCRIPT_TIME: guided
  control inside AUTO) until the script says it is done or the item's timeout (param2 s, 0:
  none) runs out. Meanwhile `set_script_target` (vehicle:set_target_posvel(accel)_NED) gives a
  position, velocity and acceleration target, which its velocity and acceleration move on
  between updates (both zeroed after 3 s without one), and the copter flies ArduPilot's
  position-controller shaping toward it (AP_Math shape_pos_vel_accel_xy): a sqrt controller on
  the position error (gain 0.5 PSC_JERK_XY / WPNAV_ACCEL, second-order limit WPNAV_ACCEL / 2,
  the correction within WPNAV_SPEED) plus the target's velocity, within `top_speed_mps` (the
  lean-limited top speed); a sqrt controller on the velocity error (gain PSC_JERK_XY /
  WPNAV_ACCEL) to an acceleration within WPNAV_ACCEL, plus the target's; the acceleration moving
  at PSC_JERK_XY (5 m/s^3). Integrated tick by tick, the copter being the controller's target
  (the attitude loop's own lag is not modelled). Until the first target it holds at its stopping
  point, as guided's start does. Altitude is held (a target's down coordinate is not flown).

Energy: the rotary-wing model of `mission.models.propulsion_power_w` at the horizontal AIRSPEED,
plus a climb term `weight_n * climb rate` (the potential energy gained; weight 20 N, the airframe
of Zeng, Xu, Zhang 2019 whose constants the scenario uses). Descent recovers nothing (the term is
clamped at zero), so a descent costs the level-flight power. On the ground the motors are off.

Wind (`Wind`: SITL's SIM_WIND_SPD / SIM_WIND_DIR, and a gust), as ArduCopter's position
controller sees it: the controller tracks the ground track, so the path and its timing are the
calm-air ones and the wind is paid in airspeed, |ground velocity - wind|, which the power is
computed at (a hover in a steady wind W costs the power of forward flight at W). What the
controller cannot hide is a change of wind: until it has re-trimmed (leaned into the new wind,
time constant `Wind.response_s`) the airframe is carried by a fraction `Wind.drag_fraction` of
the change, which displaces it from its track:

    trim' = (w - trim) / tau,   disturbance d = beta (w - trim),   offset' = d - offset / tau

(tau = response_s, beta = drag_fraction; the offset, along-track and cross-track alike, is
pulled back by the position controller at the same tau). A steady wind leaves d and the offset
at zero: the controller starts trimmed for the wind at t = 0, and on the ground. The offset
shows in the position and velocity reported (FlightState, and what scripts read), not in the
track flown or the arrival times. Calm air (the default) leaves every figure as without wind.
The lean-limited top speed stays a ground speed (a head wind does not lower it: not modelled).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
import functools
import random
from dataclasses import dataclass, field, replace
from typing import Protocol

from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_SCRIPT_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MissionItem,
)
from mission.models import propulsion_power_w
from mission.scenario import Propulsion, default_scenario

#: Commands the model flies to a point. NAV_TAKEOFF is positional too but climbs in place.
_LEG_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND})
_NAV_COMMANDS = _LEG_COMMANDS | {MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_SCRIPT_TIME}

#: A leg with less than this left is flown (m): float round-off of the along-track sums.
_ARRIVE_M = 1e-12
#: Time left in a tick below this is none (s).
_TIME_EPS_S = 1e-12
#: Pieces per tick before the rest is flown on one answer of the leg model (see FlightModel._fly).
_MAX_PIECES = 64
#: AC_WPNav's WPNAV_WP_SPEED_MIN_CMS (10 cm/s): a slower commanded speed is ignored.
_MIN_WP_SPEED_MPS = 0.1
#: AC_PosControl's PSC_JERK_XY default (m/s^3): the jerk of guided control (NAV_SCRIPT_TIME).
_PSC_JERK_MPS3 = 5.0
#: ModeGuided's timeout: a velocity target not renewed for this long (s) is zeroed.
_GUIDED_TIMEOUT_S = 3.0
#: WPNAV_ACCEL's stock value (m/s^2): guided control's when the flight has no acceleration bound.
_STOCK_ACCEL_MPS2 = 2.5

# Event kinds (FlightEvent.kind).
EV_TAKEOFF_DONE = "takeoff_done"  # GUIDED take-off reached its altitude
EV_MISSION_START = "mission_start"
EV_ARRIVED = "arrived"  # horizontal arrival at a NAV item's point (exact time)
EV_ITEM_STARTED = "item_started"  # a NAV item became the current one (ArduPilot logs its CMD then)
EV_ITEM_REACHED = "item_reached"  # the NAV item completed (MISSION_ITEM_REACHED)
EV_SPEED = "speed_change"  # DO_CHANGE_SPEED executed: params (speed type, speed)
EV_SCRIPT_MESSAGE = "script_message"  # DO_SEND_SCRIPT_MESSAGE: params (id, p1, p2, p3)
EV_RELAY = "relay"  # DO_SET_RELAY: params (relay instance, setting)
EV_UNSUPPORTED = "unsupported"  # an item the model does not fly; skipped
EV_MISSION_COMPLETE = "mission_complete"
EV_LAND_START = "land_start"  # vertical descent begins (NAV_LAND or LAND mode)
EV_LANDED = "landed"
EV_SCRIPT_TIME_DONE = "script_time_done"  # a NAV_SCRIPT_TIME ended by its script (not its timeout)
EV_RTL_HOME = "rtl_home"  # RTL arrived over home (its hover there begins)


class FlightError(ValueError):
    """An action the model cannot take in its state (the vehicle turns it into a denied ACK)."""


class Frame(Protocol):
    """Local tangent frame of the vehicle: x east, y north (m) <-> WGS84 degrees."""

    def to_local_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]: ...

    def to_global_deg(self, x_m: float, y_m: float) -> tuple[float, float]: ...


@dataclass(frozen=True, kw_only=True)
class FlightParams:
    """Airframe and navigation parameters; defaults are ArduCopter's stock values where it has one."""

    # WPNAV_ACCEL 250 cm/s^2: bound on along-track acceleration; inf is none (speed steps at the
    # waypoint where a DO_CHANGE_SPEED runs: a plan without an acceleration limit, as written)
    accel_mps2: float = 2.5
    default_speed_mps: float = 10.0  # WPNAV_SPEED 1000 cm/s: leg speed before any DO_CHANGE_SPEED
    climb_rate_mps: float = 2.5  # WPNAV_SPEED_UP 250 cm/s
    descent_rate_mps: float = 1.5  # WPNAV_SPEED_DN 150 cm/s
    land_speed_mps: float = 0.5  # LAND_SPEED 50 cm/s, below land_alt_low_m
    land_alt_low_m: float = 10.0  # LAND_ALT_LOW 1000 cm
    rtl_alt_m: float = 15.0  # RTL_ALT 1500 cm: RTL climbs to it first when lower
    rtl_loiter_s: float = 5.0  # RTL_LOIT_TIME 5000 ms: the hover over home before landing
    weight_n: float = 20.0  # Zeng et al. 2019, Table I: the airframe behind the energy constants
    tick_s: float = 0.02  # integration step; step(dt) runs whole ticks, so flights are repeatable
    propulsion: Propulsion = field(default_factory=lambda: default_scenario().propulsion)

    def __post_init__(self) -> None:
        for name in ("accel_mps2", "default_speed_mps", "climb_rate_mps", "descent_rate_mps", "land_speed_mps", "tick_s"):
            value = getattr(self, name)
            unbounded = name == "accel_mps2" and value == math.inf
            if not ((math.isfinite(value) or unbounded) and value > 0):
                raise ValueError(f"FlightParams.{name} must be a positive number, got {value!r}")
        for name in ("rtl_alt_m", "rtl_loiter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"FlightParams.{name} must be a number >= 0, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class FlightEvent:
    """Something that happened at an exact simulated time: t_s from the model's start."""

    t_s: float
    kind: str
    seq: int | None = None
    params: tuple[float, ...] = ()
    x_m: float = 0.0
    y_m: float = 0.0
    alt_m: float = 0.0
    detail: str = ""


@dataclass(frozen=True, kw_only=True)
class FlightState:
    """A snapshot of the vehicle. Velocities in m/s (vz up positive); speed_mps is horizontal."""

    t_s: float
    x_m: float
    y_m: float
    alt_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    speed_mps: float
    energy_j: float
    phase: str  # "ground", "takeoff", "hold", "mission", "landing", "rtl"
    current_seq: int  # mission item the vehicle is working on (MISSION_CURRENT)
    mission_running: bool
    airborne: bool
    airspeed_mps: float = 0.0  # horizontal, |ground velocity - wind|: what the power is computed at


@dataclass(frozen=True, kw_only=True)
class ScriptNav:
    """The NAV_SCRIPT_TIME being flown, as vehicle:nav_script_time returns it: its id (one more at
    every NAV_SCRIPT_TIME started), param1 (command), param3, param4 (arg1, arg2) and x, y (arg3,
    arg4, int16)."""

    id: int
    command: int
    arg1: float
    arg2: float
    arg3: int
    arg4: int


# --- wind ------------------------------------------------------------------------------------

#: Periods (s) of the gust's two sinusoids: incommensurate, so the gust does not repeat within
#: a flight, and of the few-to-tens of seconds of gusts near the ground.
GUST_PERIODS_S = (7.0, 23.0)


@functools.lru_cache(maxsize=64)
def gust_phases_rad(seed: int) -> tuple[float, float]:
    """The gust sinusoids' phases: a pure function of the seed (its own generator, no global state)."""
    rng = random.Random(seed)
    return (rng.uniform(0.0, 2.0 * math.pi), rng.uniform(0.0, 2.0 * math.pi))


def gust_fraction(t_s: float, seed: int) -> float:
    """g(t) in [0, 1]: (2 + sin(2 pi t / T1 + p1) + sin(2 pi t / T2 + p2)) / 4, T = GUST_PERIODS_S."""
    p1, p2 = gust_phases_rad(seed)
    t1, t2 = GUST_PERIODS_S
    return 0.25 * (2.0 + math.sin(2.0 * math.pi * t_s / t1 + p1) + math.sin(2.0 * math.pi * t_s / t2 + p2))


@dataclass(frozen=True, kw_only=True)
class Wind:
    """A steady wind and a deterministic gust, blowing from from_deg (degrees clockwise from north,
    as SIM_WIND_DIR; 180 is its default): speed(t) = speed_mps + gust_mps * gust_fraction(t, seed),
    so between speed_mps and speed_mps + gust_mps. drag_fraction (beta) and response_s (tau) are
    the controller's response to a change (see the module docstring): a 5 m/s step of wind
    displaces the copter by at most beta * 5 * tau / e = 0.55 m."""

    speed_mps: float = 0.0
    from_deg: float = 180.0
    gust_mps: float = 0.0
    seed: int = 0
    drag_fraction: float = 0.3
    response_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("speed_mps", "gust_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"Wind.{name} must be a number >= 0, got {value!r}")
        if not math.isfinite(self.from_deg):
            raise ValueError(f"Wind.from_deg must be a finite number, got {self.from_deg!r}")
        if not 0.0 <= self.drag_fraction <= 1.0:
            raise ValueError(f"Wind.drag_fraction must be in [0, 1], got {self.drag_fraction!r}")
        if not (math.isfinite(self.response_s) and self.response_s > 0.0):
            raise ValueError(f"Wind.response_s must be a positive number, got {self.response_s!r}")

    @property
    def calm(self) -> bool:
        return self.speed_mps == 0.0 and self.gust_mps == 0.0

    def speed_at(self, t_s: float) -> float:
        """Wind speed (m/s) at t_s."""
        if self.gust_mps == 0.0:
            return self.speed_mps
        return self.speed_mps + self.gust_mps * gust_fraction(t_s, self.seed)

    def xy_mps(self, t_s: float) -> tuple[float, float]:
        """The wind's velocity at t_s in the local frame (east, north), m/s: towards from_deg + 180."""
        if self.calm:
            return (0.0, 0.0)
        speed = self.speed_at(t_s)
        toward = math.radians(self.from_deg + 180.0)
        return (speed * math.sin(toward), speed * math.cos(toward))


# --- the leg / speed model (the seam sitl_mock.arducopter fills) ---------------------------


@dataclass(frozen=True, kw_only=True)
class LegAhead:
    """One straight leg of the path ahead. The first one is what remains of the current leg.

    turn_rad: the heading change from this leg into the next (0 when it stops or goes straight)."""

    length_m: float
    speed_mps: float  # commanded ground speed on this leg
    stop_at_end: bool
    turn_rad: float = 0.0


@dataclass(frozen=True, kw_only=True)
class AlongTrack:
    """Along-track motion state handed to and returned by a leg model.

    Returned: the speed at the end of the step, the speed being linear in time over it.
    duration_s: how long that answer holds, at most the dt_s asked for (None: all of it). A model
    whose acceleration changes inside the step (a commanded speed reached, a braking curve met)
    answers up to that instant and is asked again for the rest, so nothing is lost to the tick;
    a duration of 0 with a new speed is a step change (no acceleration limit)."""

    speed_mps: float
    accel_mps2: float
    duration_s: float | None = None


class LegModel(Protocol):
    """Decides the along-track speed. The flight model does the geometry, the mission logic and
    the energy; a leg model only answers "how fast, one step from now", seeing the path ahead up to
    its first stop. The flight model splits every tick at the end of the current leg (the path
    ahead then starts at the next leg) and at the answer's duration_s. It may keep state (a
    jerk-limited model does); `reset` is called whenever the vehicle starts from rest or the
    path ahead is replaced."""

    #: Seconds a NAV item reached at rest waits before its hold starts (or it completes): the
    #: autopilot settling on the point (0: at once).
    stop_settle_s: float

    def reset(self) -> None: ...

    def advance(self, state: AlongTrack, path: Sequence[LegAhead], dt_s: float) -> AlongTrack: ...


#: Speeds this close to a braking curve or a commanded speed are on it (m/s): float round-off.
_ON_SPEED_MPS = 1e-9


@dataclass(kw_only=True)
class AsWrittenLegModel:
    """The mission as written: the commanded speeds, |acceleration| <= accel_mps2.

    Speeds up after a waypoint (the DO_CHANGE_SPEED runs there), slows down before it when the
    next leg is slower or ends in a stop, so every leg is entered at no more than its commanded
    speed. A leg from rest to a stop, of length L >= v^2 / a at speed v, takes L / v + v / a.

    Exact in continuous time: the profile is piecewise constant acceleration (+a, 0, -a), and
    every answer ends where the acceleration changes (the commanded speed reached, the braking
    curve v^2 = v_k^2 + 2 a d of a slower point met), so the flight does not depend on the tick.
    accel_mps2 = inf is no limit: the speed steps to the commanded one where the DO_CHANGE_SPEED
    runs (the waypoint), the exporter's own timing model (mission.export.thinning)."""

    accel_mps2: float = 2.5
    stop_settle_s: float = 0.0  # as written: a hold is exactly its seconds

    def reset(self) -> None:
        """Stateless."""

    def advance(self, state: AlongTrack, path: Sequence[LegAhead], dt_s: float) -> AlongTrack:
        a = self.accel_mps2
        v = state.speed_mps
        target = path[0].speed_mps if path else 0.0
        if math.isinf(a):
            # A slower leg's speed applies once it is entered: the leg end splits the step.
            if v != target:
                return AlongTrack(speed_mps=target, accel_mps2=math.copysign(math.inf, target - v), duration_s=0.0)
            return AlongTrack(speed_mps=v, accel_mps2=0.0)
        # The slower points ahead: (distance, speed there) for the entry of every leg slower
        # than the current speed or target, and the first stop; beyond braking reach nothing binds.
        top = max(v, target)
        reach = top * top / (2.0 * a) + top * dt_s
        points: list[tuple[float, float]] = []
        ahead = 0.0
        for k, leg in enumerate(path):
            if k > 0 and leg.speed_mps < top:
                points.append((ahead, leg.speed_mps))
            ahead += leg.length_m
            if leg.stop_at_end:
                points.append((ahead, 0.0))
                break
            if ahead > reach:
                break
        # On (or above) a braking curve: brake at a until the point's speed, which the curve
        # reaches exactly at the point (curves are parallel in v^2 over distance, so the lowest
        # one binds all the way to its point).
        bind = min(points, key=lambda p: p[1] * p[1] + 2.0 * a * p[0], default=None)
        if bind is not None and v >= math.sqrt(bind[1] * bind[1] + 2.0 * a * bind[0]) - _ON_SPEED_MPS:
            d_k, v_k = bind
            if v > v_k + _ON_SPEED_MPS:
                h = min(dt_s, (v - v_k) / a)
                return AlongTrack(speed_mps=max(v - a * h, v_k), accel_mps2=-a, duration_s=h)
            # At the point's speed just short of it (round-off): keep it; the leg end splits.
            return AlongTrack(speed_mps=v_k, accel_mps2=0.0)
        if v > target + _ON_SPEED_MPS:  # faster than commanded (a lowered speed): slow to it
            h = min(dt_s, (v - target) / a)
            return AlongTrack(speed_mps=max(v - a * h, target), accel_mps2=-a, duration_s=h)
        if v < target - _ON_SPEED_MPS:
            # Speeding up meets the curve of point k when (v + a t)^2 = v_k^2 + 2 a (d_k - v t - a t^2 / 2).
            h = min(dt_s, (target - v) / a)
            for d_k, v_k in points:
                h = min(h, max((math.sqrt(0.5 * (v * v + v_k * v_k) + a * d_k) - v) / a, 0.0))
            return AlongTrack(speed_mps=min(v + a * h, target), accel_mps2=a, duration_s=h)
        # Cruising at the commanded speed until a braking curve is met.
        h = dt_s
        if v > 0.0:
            for d_k, v_k in points:
                if v_k < v:
                    h = min(h, max((d_k - (v * v - v_k * v_k) / (2.0 * a)) / v, 0.0))
        return AlongTrack(speed_mps=target, accel_mps2=0.0, duration_s=h)


# --- the model ------------------------------------------------------------------------------


@dataclass
class _Leg:
    """The straight leg being flown (internal, mutable)."""

    seq: int
    x0: float
    y0: float
    alt0: float
    x1: float
    y1: float
    alt1: float
    length_m: float
    stop_at_end: bool
    ahead: tuple[LegAhead, ...]  # legs after this one, up to the first stop (cached at leg start)
    turn_rad: float = 0.0  # heading change at the end into the next leg (0 when it stops)

    def point_at(self, remaining_m: float) -> tuple[float, float, float]:
        if self.length_m <= 0.0:
            return self.x1, self.y1, self.alt1
        f = 1.0 - remaining_m / self.length_m
        return (
            self.x0 + f * (self.x1 - self.x0),
            self.y0 + f * (self.y1 - self.y0),
            self.alt0 + f * (self.alt1 - self.alt0),
        )


class FlightModel:
    """A copter in a simulated clock. Call actions (`takeoff`, `start_mission`, ...) and `step`.

    Every action takes effect at the model's current time `state.t_s`; `step(dt_s)` advances
    whole ticks of `params.tick_s` (the remainder is carried to the next call), so the flown path
    depends only on the actions and the simulated times at which they were taken."""

    def __init__(
        self,
        *,
        frame: Frame,
        params: FlightParams | None = None,
        leg_model: LegModel | None = None,
        start_m: tuple[float, float] = (0.0, 0.0),
        start_alt_m: float = 0.0,
        wind: Wind | None = None,
    ) -> None:
        self.params = params or FlightParams()
        self.frame = frame
        self.leg_model: LegModel = leg_model or AsWrittenLegModel(accel_mps2=self.params.accel_mps2)
        self._t = 0.0
        self._carry = 0.0
        self._x, self._y = float(start_m[0]), float(start_m[1])
        self._alt = float(start_alt_m)
        self._v = 0.0  # along-track horizontal speed
        self._accel = 0.0
        self._hx, self._hy = 1.0, 0.0  # heading unit vector
        self._vz = 0.0
        self._energy = 0.0
        self._phase = "ground" if start_alt_m <= 0.0 else "hold"
        self._items: tuple[MissionItem, ...] = ()
        self._running = False
        self._current = 0
        self._start_index = 1
        self._speed = self.params.default_speed_mps
        self._climb_rate = self.params.climb_rate_mps
        self._descent_rate = self.params.descent_rate_mps
        self._nav: str = ""  # "climb", "leg", "hold", "descend" while the mission runs
        self._leg: _Leg | None = None
        self._remaining = 0.0
        self._hold_until = 0.0
        self._target_alt = self._alt
        self._events: list[FlightEvent] = []
        self._event_t: float | None = None  # exact time of the arrival being processed, if any
        # Per tick: level-flight energy, duration and end speed of the pieces flown exactly.
        self._seg_energy, self._seg_s, self._seg_v = 0.0, 0.0, 0.0
        self._power_v = math.nan
        self._power_p = 0.0
        self._nav_index = 0  # NAV item flown or to be resumed (mission:get_current_nav_index)
        self._complete = False  # the mission ran to its end (AP_Mission's MISSION_COMPLETE)
        # NAV_SCRIPT_TIME: the one being flown, its end, the target (x, y, vx, vy, ax, ay) and
        # when it was set, and the copter's velocity and acceleration vectors while a script flies it.
        self._script: ScriptNav | None = None
        self._script_ids = 0
        self._script_until = math.inf
        self._target: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._target_t = 0.0
        self._vel = (0.0, 0.0)
        self._acc = (0.0, 0.0)
        # The lean-limited top ground speed guided control keeps to (the owner sets it from
        # ANGLE_MAX, as the leg model's cap); inf: none.
        self.top_speed_mps = math.inf
        # Wind: the trim the controller holds, the offset from the track and its rate (see the
        # module docstring), and per tick the air-relative offset (rate - wind), None in calm air.
        self.wind = wind or Wind()
        self._trim = self.wind.xy_mps(0.0)
        self._off = (0.0, 0.0)
        self._off_rate = (0.0, 0.0)
        self._air: tuple[float, float] | None = None
        self._rtl_home = (0.0, 0.0)

    # --- queries ------------------------------------------------------------------------------

    @property
    def state(self) -> FlightState:
        vx, vy = self._v * self._hx, self._v * self._hy
        speed = self._v
        if self._off_rate != (0.0, 0.0):
            vx, vy = vx + self._off_rate[0], vy + self._off_rate[1]
            speed = math.hypot(vx, vy)
        return FlightState(
            t_s=self._t,
            x_m=self._x + self._off[0],
            y_m=self._y + self._off[1],
            alt_m=self._alt,
            vx_mps=vx,
            vy_mps=vy,
            vz_mps=self._vz,
            speed_mps=speed,
            energy_j=self._energy,
            phase=self._phase,
            current_seq=self._current,
            mission_running=self._running,
            airborne=self._airborne(),
            airspeed_mps=self._airspeed(self._v, self._air_now()) if self._airborne() else 0.0,
        )

    @property
    def t_s(self) -> float:
        """The model's simulated time (s)."""
        return self._t

    @property
    def position_m(self) -> tuple[float, float, float]:
        """(x, y, altitude) as `state` reports them, without building a FlightState (the fence
        asks every tick)."""
        return self._x + self._off[0], self._y + self._off[1], self._alt

    @property
    def airborne(self) -> bool:
        return self._airborne()

    @property
    def at_rest(self) -> bool:
        """No horizontal motion along the track (a hover, or the ground)."""
        return self._v == 0.0

    @property
    def current_nav_index(self) -> int:
        """The NAV item being flown (or resumed at the next start); 0 before there is one."""
        return self._nav_index

    @property
    def mission_complete(self) -> bool:
        """The mission ran to its end (until it is started again or replaced)."""
        return self._complete

    @property
    def mission(self) -> tuple[MissionItem, ...]:
        return self._items

    def _airborne(self) -> bool:
        return self._phase != "ground"

    # --- actions ------------------------------------------------------------------------------

    def load_mission(self, items: Sequence[MissionItem]) -> None:
        """Replace the stored mission (seq 0 is home and is never flown). A running mission stops:
        the vehicle holds where it is until told to start again (the mock's choice; ArduPilot
        would carry on with the new items)."""
        self._items = tuple(items)
        self._start_index = 1
        self._end_script()
        if self._running:
            self._running = False
            self._enter_hold()
        self._current = 0 if len(self._items) <= 1 else 1
        self._nav_index = 0
        self._complete = False

    def has_mission(self) -> bool:
        """True when the mission has something to fly beyond the home item."""
        return len(self._items) > 1

    def set_current(self, seq: int) -> None:
        """MAV_CMD_DO_SET_MISSION_CURRENT: the next item to run (at once if the mission runs)."""
        if not 1 <= seq < len(self._items):
            raise FlightError(f"mission item {seq} does not exist (mission has items 1..{len(self._items) - 1})")
        if self._running:
            self.leg_model.reset()
            self._end_script()
            self._advance_from(seq)
        else:
            self._start_index = seq
            self._current = seq
            self._nav_index = self._next_nav(seq) or 0

    def set_current_cmd(self, index: int) -> bool:
        """mission:set_current_cmd, as AP_Mission::set_current_cmd: False for an index past the end
        or a mission of home alone (0 is the first item). A running mission goes on from `index`
        at once: a hold being flown ends now (ITEM_REACHED, as when its own time runs out), the
        DO items up to the next NAV item run and that item starts from where the vehicle is
        (False, and the mission complete, when there is none). A stopped or complete mission
        will start there (a stopped one: its next NAV item is the current one)."""
        n = len(self._items)
        if not 0 <= index < n or n <= 1:
            return False
        index = max(index, 1)
        if not self._running:
            nav = self._next_nav(index)
            if nav is None:
                return False
            self._start_index = index
            self._current = self._nav_index = nav
            self._complete = False
            return True
        if self._nav == "hold":
            self._emit(EV_ITEM_REACHED, seq=self._current, detail="hold ended by set_current_cmd")
        self._end_script()
        self._leg = None
        self.leg_model.reset()
        self._advance_from(index)
        return self._running

    def set_desired_speed(self, speed_mps: float) -> None:
        """vehicle:set_desired_speed (the mode is the caller's to check): the commanded horizontal
        speed from now on, as a DO_CHANGE_SPEED ground speed, until the next one (a mission's own
        DO_CHANGE_SPEED replaces it as it runs). Set before a leg starts it is that leg's speed;
        mid-leg the leg model decides how the flown speed follows (ArduCopterLegModel:
        jerk-limited, not above its cap, an increase not while braking for the leg's end).
        Below AC_WPNav's minimum (0.1 m/s) it is ignored, as ArduCopter ignores it."""
        if not (math.isfinite(speed_mps) and speed_mps >= _MIN_WP_SPEED_MPS):
            return
        self._speed = float(speed_mps)
        self._replan_ahead()

    @property
    def script_nav(self) -> ScriptNav | None:
        """The NAV_SCRIPT_TIME a script flies now (vehicle:nav_script_time), else None."""
        return self._script if self._running and self._nav == "script" else None

    def script_time_done(self, script_id: int) -> None:
        """vehicle:nav_script_time_done: the NAV_SCRIPT_TIME of that id ends now and the mission
        goes on (another id, or none being flown, is ignored, as ArduCopter ignores it)."""
        nav = self.script_nav
        if nav is None or nav.id != script_id:
            return
        self._emit(EV_SCRIPT_TIME_DONE, seq=self._current)
        self._end_script()
        self._complete_nav(self._current)

    def set_script_target(self, x_m: float, y_m: float, vx_mps: float, vy_mps: float, ax_mps2: float = 0.0, ay_mps2: float = 0.0) -> bool:
        """vehicle:set_target_posvel(accel)_NED in the local frame: the position, velocity and
        acceleration target of the NAV_SCRIPT_TIME being flown; False when none is (ArduCopter
        takes targets only in guided control)."""
        values = (x_m, y_m, vx_mps, vy_mps, ax_mps2, ay_mps2)
        if self.script_nav is None or not all(math.isfinite(v) for v in values):
            return False
        self._target = tuple(float(v) for v in values)  # type: ignore[assignment]
        self._target_t = self._now()
        return True

    def set_wind(self, wind: Wind) -> None:
        """The wind from now on. The controller is trimmed for the old one: a change is a gust."""
        self.wind = wind

    def takeoff(self, alt_m: float) -> None:
        """GUIDED take-off: climb in place to alt_m above home, then hold there."""
        if not (math.isfinite(alt_m) and alt_m > 0):
            raise FlightError(f"take-off altitude must be above 0 m, got {alt_m!r}")
        self._running = False
        self._v = 0.0
        self._target_alt = alt_m
        self._phase = "takeoff"

    def start_mission(self) -> None:
        """Run the mission from the current start item (1 unless set_current chose another)."""
        if not self.has_mission():
            raise FlightError("no mission loaded")
        self._running = True
        self._complete = False
        self._phase = "mission"
        # ArduCopter enters AUTO at WPNAV_SPEED; a value set since the model was built counts.
        self._speed = self.params.default_speed_mps
        self.leg_model.reset()
        self._emit(EV_MISSION_START, seq=self._start_index)
        self._advance_from(self._start_index)

    def hold(self) -> None:
        """Stop the mission and hover here (GUIDED with no target, or LOITER)."""
        self._running = False
        self._end_script()
        if self._airborne():
            self._enter_hold()

    def land(self) -> None:
        """LAND mode: brake, then descend where the vehicle is."""
        self._running = False
        self._end_script()
        if self._airborne():
            self._phase = "landing"
            self._nav = "brake"

    def rtl(self, home_m: tuple[float, float] = (0.0, 0.0)) -> None:
        """RTL mode (module doc): brake, climb to rtl_alt_m if lower, straight home, hover, land."""
        self._running = False
        self._end_script()
        if self._airborne():
            self._phase = "rtl"
            self._nav = "brake"
            self._rtl_home = (float(home_m[0]), float(home_m[1]))
            if self._v == 0.0:
                self._rtl_stopped()

    # --- time -----------------------------------------------------------------------------------

    def step(self, dt_s: float) -> list[FlightEvent]:
        """Advance the simulated clock by dt_s (in whole ticks); return the events that happened."""
        if not dt_s >= 0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s!r}")
        tick = self.params.tick_s
        self._carry += dt_s
        n = int(self._carry / tick + 1e-9)
        self._carry -= n * tick
        for _ in range(n):
            self._tick(tick)
        out, self._events = self._events, []
        return out

    def _tick(self, dt: float) -> None:
        alt0, v0 = self._alt, self._v
        t_end = self._t + dt
        self._seg_energy, self._seg_s, self._seg_v = 0.0, 0.0, v0
        wind_xy = self.wind.xy_mps(self._t + 0.5 * dt)  # held over the tick: the gust is slow
        air = (self._off_rate[0] - wind_xy[0], self._off_rate[1] - wind_xy[1])
        self._air = None if air == (0.0, 0.0) else air
        phase = self._phase
        if phase == "takeoff":
            done = self._climb_to(self._target_alt, dt)
            if done is not None:
                self._phase = "hold"
                self._emit(EV_TAKEOFF_DONE, at=done)
        elif phase == "hold":
            self._brake(dt)
        elif phase == "landing":
            if self._nav == "brake":
                self._brake(dt)
                if self._v == 0.0:
                    self._nav = "descend"
                    self._emit(EV_LAND_START, at=t_end)
            else:
                self._descend(dt, t_end)
        elif phase == "mission":
            self._tick_mission(dt, t_end)
        elif phase == "rtl":
            self._tick_rtl(dt, t_end)
        self._event_t = None
        self._t = t_end
        self._vz = (self._alt - alt0) / dt
        if self._airborne() or alt0 > 0.0:
            # Level-flight power: the pieces of the tick flown exactly (legs and holds, each with
            # a speed linear in time: midpoint rule), the midpoint rule over the rest; plus the
            # climb term (none for descent).
            rest = max(dt - self._seg_s, 0.0)
            power_j = self._seg_energy + (self._power_w(self._airspeed(0.5 * (self._seg_v + self._v), self._air)) * rest if rest > 0.0 else 0.0)
            self._energy += power_j + self.params.weight_n * max(self._vz, 0.0) * dt
        self._respond_to_wind(wind_xy, dt)

    def _air_now(self) -> tuple[float, float] | None:
        """The air-relative offset (offset rate - wind) at the model's time, None in calm air."""
        w = self.wind.xy_mps(self._t)
        air = (self._off_rate[0] - w[0], self._off_rate[1] - w[1])
        return None if air == (0.0, 0.0) else air

    def _airspeed(self, speed_mps: float, air: tuple[float, float] | None) -> float:
        """Horizontal airspeed at along-track speed speed_mps: |v h + offset rate - wind|."""
        if air is None:
            return speed_mps
        return math.hypot(speed_mps * self._hx + air[0], speed_mps * self._hy + air[1])

    def _respond_to_wind(self, wind_xy: tuple[float, float], dt: float) -> None:
        """One tick of the controller's response to the wind (module docstring), exact for a wind
        held over the tick: the trim error e decays as e0 exp(-t / tau), and the offset, driven by
        beta e with the same time constant, is (o0 + beta e0 t) exp(-t / tau)."""
        if not self._airborne():
            # On the ground: nothing to displace, and trimmed for whatever blows at take-off.
            self._trim, self._off, self._off_rate = wind_xy, (0.0, 0.0), (0.0, 0.0)
            return
        if self._trim == wind_xy and self._off == (0.0, 0.0):
            self._off_rate = (0.0, 0.0)
            return
        w = self.wind
        decay = math.exp(-dt / w.response_s)
        ex, ey = wind_xy[0] - self._trim[0], wind_xy[1] - self._trim[1]
        ox = (self._off[0] + w.drag_fraction * ex * dt) * decay
        oy = (self._off[1] + w.drag_fraction * ey * dt) * decay
        self._off_rate = ((ox - self._off[0]) / dt, (oy - self._off[1]) / dt)
        self._trim = (wind_xy[0] - ex * decay, wind_xy[1] - ey * decay)
        self._off = (ox, oy)

    def _segment(self, v0: float, v1: float, h: float) -> None:
        """Account a piece of the tick of h seconds whose speed went linearly from v0 to v1."""
        if h > 0.0:
            self._seg_energy += self._power_w(self._airspeed(0.5 * (v0 + v1), self._air)) * h
            self._seg_s += h
        self._seg_v = v1

    def _power_w(self, speed_mps: float) -> float:
        """propulsion_power_w, remembering the last speed: hover and cruise ticks repeat it, and
        a numpy call per tick is most of the mock's CPU at high speed-up."""
        if speed_mps != self._power_v:
            self._power_v = speed_mps
            self._power_p = float(propulsion_power_w(speed_mps, self.params.propulsion))
        return self._power_p

    # --- mission logic (AP_Mission-like) --------------------------------------------------------

    def _advance_from(self, index: int) -> None:
        """Run DO items from `index` on and start the first NAV item found; complete the mission
        when there is none. Mirrors ArduPilot's advance_current_nav_cmd."""
        i = index
        items = self._items
        while i < len(items):
            item = items[i]
            if item.command in _NAV_COMMANDS:
                self._start_nav(i)
                return
            self._do(item)
            i += 1
        self._running = False
        self._complete = True
        self._current = max(len(items) - 1, 0)
        self._emit(EV_MISSION_COMPLETE)
        if self._airborne():
            self._enter_hold()

    def _do(self, item: MissionItem) -> None:
        self._current = item.seq
        c = item.command
        if c == MAV_CMD_DO_CHANGE_SPEED:
            kind, speed = int(item.param1), float(item.param2)
            if speed > 0:
                if kind in (0, 1):  # airspeed or ground speed: a copter treats both as ground speed
                    self._speed = speed
                elif kind == 2:
                    self._climb_rate = speed
                elif kind == 3:
                    self._descent_rate = speed
            self._emit(EV_SPEED, seq=item.seq, params=(float(kind), speed))
            self._replan_ahead()
        elif c == MAV_CMD_DO_SEND_SCRIPT_MESSAGE:
            self._emit(EV_SCRIPT_MESSAGE, seq=item.seq, params=(item.param1, item.param2, item.param3, item.param4))
        elif c == MAV_CMD_DO_SET_RELAY:
            self._emit(EV_RELAY, seq=item.seq, params=(item.param1, item.param2))
        else:
            self._emit(EV_UNSUPPORTED, seq=item.seq, detail=f"command {c} is not flown by the mock; skipped")

    def _replan_ahead(self) -> None:
        """A new commanded speed: the legs ahead of the one being flown carry it from now on."""
        if self._leg is not None and self._nav == "leg":
            self._leg.ahead = self._path_after(self._leg.seq)
            self._leg.turn_rad = self._turn_into_ahead(self._leg)

    def _target_of(self, item: MissionItem) -> tuple[float, float, float]:
        """Local point and altitude of a positional item; lat = lon = 0 means the current point."""
        if item.x == 0 and item.y == 0:
            x, y = self._x, self._y
        else:
            x, y = self.frame.to_local_m(item.lat_deg, item.lon_deg)
        alt = 0.0 if item.command == MAV_CMD_NAV_LAND else float(item.z)
        if not math.isfinite(alt):  # a NaN altitude (the wire allows it) keeps the current one
            alt = self._alt
        return x, y, alt

    def _stops_at(self, index: int) -> bool:
        """Whether the vehicle must be at rest at the end of NAV item `index`."""
        item = self._items[index]
        if item.command != MAV_CMD_NAV_WAYPOINT or item.param1 > 0:
            return True
        nxt = self._next_nav(index + 1)
        return nxt is None or self._items[nxt].command not in _LEG_COMMANDS

    def _next_nav(self, index: int) -> int | None:
        for i in range(index, len(self._items)):
            if self._items[i].command in _NAV_COMMANDS:
                return i
        return None

    def _path_after(self, index: int, horizon_m: float = 2000.0, max_legs: int = 16) -> tuple[LegAhead, ...]:
        """The legs after NAV item `index` up to the first stop, with the speeds the DO items in
        between will set (what a planner looking ahead would see)."""
        if self._stops_at(index):
            return ()
        out: list[LegAhead] = []
        speed = self._speed
        x, y, _ = self._target_of(self._items[index])
        heading = (0.0, 0.0)
        i = index + 1
        total = 0.0
        while i < len(self._items) and len(out) < max_legs and total < horizon_m:
            item = self._items[i]
            if item.command == MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0 and int(item.param1) in (0, 1):
                speed = float(item.param2)
            elif item.command in _LEG_COMMANDS:
                tx, ty, _ = self._target_of(item)
                length = math.hypot(tx - x, ty - y)
                stop = self._stops_at(i)
                if out and length > 1e-9:
                    # The previous leg's turn into this one (a zero-length leg keeps no heading).
                    out[-1] = replace(out[-1], turn_rad=_turn_rad(heading, (tx - x, ty - y)))
                if length > 1e-9:
                    heading = (tx - x, ty - y)
                out.append(LegAhead(length_m=length, speed_mps=speed, stop_at_end=stop))
                total += length
                x, y = tx, ty
                if stop:
                    break
            elif item.command in _NAV_COMMANDS:
                break
            i += 1
        return tuple(out)

    def _turn_into_ahead(self, leg: _Leg) -> float:
        """The heading change at the end of `leg` into the first leg ahead with a length (a leg
        model may slow for the corner; the default one does not)."""
        if leg.stop_at_end or not leg.ahead:
            return 0.0
        x, y = leg.x1, leg.y1
        i = leg.seq + 1
        while i < len(self._items):
            item = self._items[i]
            if item.command in _LEG_COMMANDS:
                tx, ty, _ = self._target_of(item)
                if math.hypot(tx - x, ty - y) > 1e-9:
                    return _turn_rad((leg.x1 - leg.x0, leg.y1 - leg.y0), (tx - x, ty - y))
                if self._stops_at(i):
                    return 0.0
            elif item.command in _NAV_COMMANDS:
                return 0.0
            i += 1
        return 0.0

    def _start_nav(self, index: int) -> None:
        item = self._items[index]
        self._current = self._nav_index = index
        self._emit(EV_ITEM_STARTED, seq=index)
        if item.command == MAV_CMD_NAV_SCRIPT_TIME:
            self._start_script(item)
            return
        if item.command == MAV_CMD_NAV_TAKEOFF:
            alt = float(item.z)
            if self._alt >= alt - 0.05:
                self._arrive(index)  # already there: at rest, so it settles like any stop
            else:
                self._nav = "climb"
                self._target_alt = alt
                self._v = 0.0
            return
        x1, y1, alt1 = self._target_of(item)
        if item.command == MAV_CMD_NAV_LAND:
            alt1 = self._alt  # fly there at the current altitude, then descend
        length = math.hypot(x1 - self._x, y1 - self._y)
        self._leg = _Leg(
            seq=index,
            x0=self._x,
            y0=self._y,
            alt0=self._alt,
            x1=x1,
            y1=y1,
            alt1=alt1,
            length_m=length,
            stop_at_end=self._stops_at(index),
            ahead=self._path_after(index),
        )
        self._leg.turn_rad = self._turn_into_ahead(self._leg)
        if length > 1e-9:
            hx, hy = (x1 - self._x) / length, (y1 - self._y) / length
            # The along-track speed carries through a pass-through turn; from rest it starts at 0.
            self._hx, self._hy = hx, hy
        self._remaining = length
        self._nav = "leg"
        if length <= 1e-9 and abs(alt1 - self._alt) <= 1e-9:
            self._arrive(index)

    def _arrive(self, index: int, at: float | None = None) -> None:
        """Horizontal arrival at NAV item `index`'s point."""
        self._emit(EV_ARRIVED, seq=index, at=at)
        item = self._items[index]
        leg = self._leg
        if leg is not None and leg.stop_at_end:
            self._v = 0.0
        if item.command == MAV_CMD_NAV_LAND:
            self._nav = "descend"
            self._v = 0.0
            self._emit(EV_LAND_START, seq=index, at=at)
            return
        hold = float(item.param1) if item.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) else 0.0
        if self._v <= 0.0:
            hold += self.leg_model.stop_settle_s
        if hold > 0:
            self._nav = "hold"
            self._v = 0.0
            # From the arrival's own instant (a zero-length leg after a hold arrives mid-tick).
            self._hold_until = (self._now() if at is None else at) + hold
            return
        self._complete_nav(index, at=at)

    def _now(self) -> float:
        """The instant being processed: an event inside the tick, else the model's time."""
        return self._event_t if self._event_t is not None else self._t

    def _complete_nav(self, index: int, at: float | None = None) -> None:
        self._emit(EV_ITEM_REACHED, seq=index, at=at)
        self._leg = None
        self._advance_from(index + 1)

    def _tick_mission(self, dt: float, t_end: float) -> None:
        nav = self._nav
        if nav == "climb":
            done = self._climb_to(self._target_alt, dt)
            if done is not None:
                self._event_t = done
                self._emit(EV_ARRIVED, seq=self._current, at=done)
                self._complete_nav(self._current, at=done)
        elif nav in ("leg", "hold"):
            self._fly(t_end - dt, t_end)
        elif nav == "descend":
            self._descend(dt, t_end)
        elif nav == "idle":
            self._brake(dt)
        elif nav == "script":
            self._track(dt, t_end)

    def _fly(self, t: float, t_end: float) -> None:
        """Fly legs and holds from t to t_end exactly: the tick is split at every arrival, hold
        end and change of the leg model's acceleration, and what is left of it after an
        arrival is flown on the next leg at that leg's own speed profile (not the old leg's
        distance), after a hold's end from that instant. Ticks then only sample the flight:
        arrival times do not depend on tick_s."""
        pieces = 0
        while t_end - t > _TIME_EPS_S and self._running and self._phase == "mission":
            self._event_t = t  # DO items run at the instant they are reached, not the tick's end
            pieces += 1
            if self._nav == "hold":
                if self._hold_until <= t_end + _TIME_EPS_S:
                    self._segment(0.0, 0.0, max(self._hold_until - t, 0.0))
                    t = max(self._hold_until, t)
                    self._event_t = t
                    self._complete_nav(self._current, at=t)
                    continue
                self._segment(0.0, 0.0, t_end - t)
                return
            if self._nav != "leg":
                return  # climb, descend: they start with the next tick (the rest is the midpoint rule)
            # Past the piece budget (a leg model that keeps answering with zero durations) the
            # rest of the tick is flown on one answer, so a tick always ends.
            t = self._leg_piece(t, t_end, whole=pieces > _MAX_PIECES)

    def _leg_piece(self, t: float, t_end: float, *, whole: bool) -> float:
        """Fly the current leg from t for at most t_end - t, or until it ends; return the time
        reached (the arrival time when the leg ended inside)."""
        leg = self._leg
        assert leg is not None
        t, arrived = self._piece_of(leg, self._speed, t, t_end, whole=whole)
        if arrived:
            self._arrive(leg.seq, at=t)
        return t

    def _piece_of(self, leg: _Leg, speed_mps: float, t: float, t_end: float, *, whole: bool) -> tuple[float, bool]:
        """One piece of `leg` at the commanded speed: the time reached, and whether the leg ended
        there (then the vehicle is at its end, and `_event_t` is the arrival)."""
        if self._remaining <= _ARRIVE_M:
            self._remaining = 0.0
            self._x, self._y, self._alt = leg.x1, leg.y1, leg.alt1
            return t, True
        dt = t_end - t
        path = (LegAhead(length_m=self._remaining, speed_mps=speed_mps, stop_at_end=leg.stop_at_end, turn_rad=leg.turn_rad), *leg.ahead)
        v0 = self._v
        nxt = self.leg_model.advance(AlongTrack(speed_mps=v0, accel_mps2=self._accel), path, dt)
        h = dt if whole or nxt.duration_s is None else min(max(float(nxt.duration_s), 0.0), dt)
        v1 = max(nxt.speed_mps, 0.0)
        self._accel = nxt.accel_mps2
        ds = 0.5 * (v0 + v1) * h
        if ds < self._remaining - _ARRIVE_M:
            self._remaining -= ds
            self._v = v1
            self._x, self._y, self._alt = leg.point_at(self._remaining)
            self._segment(v0, v1, h)
            return t + h, False
        # The leg ends inside this piece: where the distance runs out under the linear speed.
        ta = _time_to_cover_s(self._remaining, v0, v1, h)
        va = v0 + (v1 - v0) * (ta / h) if h > 0.0 else v1
        self._segment(v0, va, ta)
        self._x, self._y, self._alt = leg.x1, leg.y1, leg.alt1
        self._remaining = 0.0
        self._v = va
        at = t + ta
        self._event_t = at  # DO items run now (a wake-up fires at the arrival, not the tick's end)
        return at, True

    # --- RTL ------------------------------------------------------------------------------

    def _tick_rtl(self, dt: float, t_end: float) -> None:
        nav = self._nav
        if nav == "brake":
            self._brake(dt)
            if self._v == 0.0:
                self._rtl_stopped()
        elif nav == "climb":
            if self._climb_to(self.params.rtl_alt_m, dt) is not None:
                self._rtl_leg()
        elif nav == "return":
            t = t_end - dt
            pieces = 0
            while t_end - t > _TIME_EPS_S and self._nav == "return":
                pieces += 1
                assert self._leg is not None
                t, arrived = self._piece_of(self._leg, self.params.default_speed_mps, t, t_end, whole=pieces > _MAX_PIECES)
                if arrived:
                    self._rtl_home_reached(t)
        elif nav == "loiter" and self._hold_until <= t_end + _TIME_EPS_S:
            self._phase = "landing"
            self._nav = "descend"
            self._emit(EV_LAND_START, at=max(self._hold_until, t_end - dt))

    def _rtl_stopped(self) -> None:
        """At rest: climb to rtl_alt_m first when lower, else home."""
        if self._alt < self.params.rtl_alt_m - 1e-9:
            self._nav = "climb"
        else:
            self._rtl_leg()

    def _rtl_leg(self) -> None:
        """From rest: the straight leg home at the current altitude."""
        hx, hy = self._rtl_home
        length = math.hypot(hx - self._x, hy - self._y)
        self._leg = _Leg(seq=-1, x0=self._x, y0=self._y, alt0=self._alt, x1=hx, y1=hy, alt1=self._alt, length_m=length, stop_at_end=True, ahead=())
        self._remaining = length
        self._v = 0.0
        self._accel = 0.0
        self.leg_model.reset()
        if length > 1e-9:
            self._hx, self._hy = (hx - self._x) / length, (hy - self._y) / length
            self._nav = "return"
        else:
            self._rtl_home_reached(self._t)

    def _rtl_home_reached(self, at: float) -> None:
        self._v = 0.0
        self._leg = None
        self._nav = "loiter"
        self._hold_until = at + self.params.rtl_loiter_s
        self._emit(EV_RTL_HOME, at=at)

    # --- NAV_SCRIPT_TIME: guided control by a script ---------------------------------------

    def _start_script(self, item: MissionItem) -> None:
        self._script_ids = (self._script_ids + 1) & 0xFFFF  # ArduCopter's uint16 id++
        self._script = ScriptNav(
            id=self._script_ids, command=int(item.param1), arg1=float(item.param3), arg2=float(item.param4), arg3=_int16(item.x), arg4=_int16(item.y)
        )
        now = self._now()
        timeout = float(item.param2)
        self._script_until = now + timeout if timeout > 0 else math.inf
        self._leg = None
        self._nav = "script"
        vx, vy = self._v * self._hx, self._v * self._hy
        self._vel, self._acc = (vx, vy), (0.0, 0.0)
        # Guided's start: hold at the stopping point of the motion it takes over.
        a = self._guided_accel()
        reach = self._v / (2.0 * a)
        self._target = (self._x + vx * reach, self._y + vy * reach, 0.0, 0.0, 0.0, 0.0)
        self._target_t = now

    def _end_script(self) -> None:
        if self._nav == "script":
            self._nav = ""
        self._script = None
        self._script_until = math.inf

    def _guided_accel(self) -> float:
        a = self.params.accel_mps2
        return a if math.isfinite(a) else _STOCK_ACCEL_MPS2

    def _track(self, dt: float, t_end: float) -> None:
        """One tick of guided control toward the script's target (module docstring)."""
        t0 = t_end - dt
        tx, ty, tvx, tvy, tax, tay = self._target
        if t0 - self._target_t > _GUIDED_TIMEOUT_S:
            tvx = tvy = tax = tay = 0.0
        # The target moves on by its own velocity and acceleration, as guided advances it every loop.
        tx, ty = tx + tvx * dt + 0.5 * tax * dt * dt, ty + tvy * dt + 0.5 * tay * dt * dt
        tvx, tvy = tvx + tax * dt, tvy + tay * dt
        self._target = (tx, ty, tvx, tvy, tax, tay)
        a, jerk = self._guided_accel(), _PSC_JERK_MPS3
        (x, y), (vx, vy), (ax, ay) = (self._x, self._y), self._vel, self._acc
        # shape_pos_vel_accel_xy: the velocity that closes the position error, plus the target's.
        cx, cy = _limit(*_sqrt_controller(tx - x, ty - y, 0.5 * jerk / a, 0.5 * a, dt), self.params.default_speed_mps)
        # Within the airframe's top speed: the lean limit, which the real copter meets as drag.
        dvx, dvy = _limit(tvx + cx, tvy + cy, self.top_speed_mps)
        # shape_vel_accel_xy: the acceleration that closes the velocity error; shape_accel_xy.
        wx, wy = _limit(*_sqrt_controller(dvx - vx, dvy - vy, jerk / a, jerk, dt), a)
        wx, wy = wx + tax, wy + tay  # plus the target's own acceleration
        dax, day = _limit(wx - ax, wy - ay, jerk * dt)
        ax1, ay1 = ax + dax, ay + day
        vx1, vy1 = vx + 0.5 * (ax + ax1) * dt, vy + 0.5 * (ay + ay1) * dt
        top = self.top_speed_mps
        speed = math.hypot(vx1, vy1)
        if speed > top:
            # The lean limit: no faster than the top speed, and no thrust left to speed up.
            ux, uy = vx1 / speed, vy1 / speed
            vx1, vy1 = ux * top, uy * top
            along = ax1 * ux + ay1 * uy
            if along > 0.0:
                ax1, ay1 = ax1 - along * ux, ay1 - along * uy
        self._x, self._y = x + 0.5 * (vx + vx1) * dt, y + 0.5 * (vy + vy1) * dt
        self._vel, self._acc = (vx1, vy1), (ax1, ay1)
        v0, v1 = self._v, math.hypot(vx1, vy1)
        if v1 > 0.0:
            self._hx, self._hy = vx1 / v1, vy1 / v1
        self._segment(v0, v1, dt)
        self._v = v1
        if self._script_until <= t_end + _TIME_EPS_S:
            at = max(self._script_until, t0)
            self._event_t = at
            self._end_script()
            self._complete_nav(self._current, at=at)

    # --- primitives -----------------------------------------------------------------------------

    def _enter_hold(self) -> None:
        self._phase = "hold"
        self._nav = "idle"
        self._leg = None

    def _brake(self, dt: float) -> None:
        """Decelerate along the current heading at the acceleration bound, to rest."""
        v0 = self._v
        if v0 <= 0.0:
            return
        # Stopping inside the tick covers v0^2 / (2 a), not the tick's trapezoid.
        t_stop = min(v0 / self.params.accel_mps2, dt)
        v1 = 0.0 if t_stop < dt else max(v0 - self.params.accel_mps2 * dt, 0.0)
        ds = 0.5 * (v0 + v1) * t_stop
        self._x += ds * self._hx
        self._y += ds * self._hy
        self._v = v1

    def _climb_to(self, alt: float, dt: float) -> float | None:
        """Climb toward alt; the exact time of arrival when it is reached in this tick."""
        self._brake(dt)
        t0 = self._t
        if self._alt + self._climb_rate * dt >= alt - 1e-9:  # tolerance: sums of ticks drift
            at = t0 + max(alt - self._alt, 0.0) / self._climb_rate
            self._alt = alt
            return at
        self._alt += self._climb_rate * dt
        return None

    def _descend(self, dt: float, t_end: float) -> None:
        p = self.params
        rate = self._descent_rate if self._alt > p.land_alt_low_m else p.land_speed_mps
        new_alt = max(self._alt - rate * dt, 0.0)
        if self._alt > p.land_alt_low_m >= new_alt:
            # Cross LAND_ALT_LOW inside the tick: the rest of the tick at the final landing speed.
            t_high = (self._alt - p.land_alt_low_m) / rate
            new_alt = max(p.land_alt_low_m - p.land_speed_mps * (dt - t_high), 0.0)
        self._alt = new_alt
        if self._alt <= 0.0:
            self._alt = 0.0
            self._phase = "ground"
            self._v = 0.0
            self._event_t = t_end
            self._emit(EV_LANDED, at=t_end)
            if self._running:
                seq = self._current
                self._running = False
                self._emit(EV_ITEM_REACHED, seq=seq, at=t_end)
                self._advance_after_landing(seq)

    def _advance_after_landing(self, seq: int) -> None:
        """Landing ends the flight: run the DO items after it (none fly), then the mission is done."""
        i = seq + 1
        while i < len(self._items) and self._items[i].command not in _NAV_COMMANDS:
            self._do(self._items[i])
            i += 1
        self._leg = None
        self._nav = ""
        self._complete = True
        self._emit(EV_MISSION_COMPLETE)

    def _emit(self, kind: str, *, seq: int | None = None, params: tuple[float, ...] = (), at: float | None = None, detail: str = "") -> None:
        self._events.append(
            FlightEvent(
                t_s=at if at is not None else (self._event_t if self._event_t is not None else self._t),
                kind=kind,
                seq=seq,
                params=tuple(float(p) for p in params),
                x_m=self._x,
                y_m=self._y,
                alt_m=self._alt,
                detail=detail,
            )
        )


def _int16(value: int) -> int:
    """A NAV_SCRIPT_TIME's x or y as the int16 ArduPilot keeps it."""
    return (int(value) + 0x8000) % 0x10000 - 0x8000


def _limit(x: float, y: float, length: float) -> tuple[float, float]:
    """(x, y) scaled down to at most `length` long."""
    n = math.hypot(x, y)
    if n <= length or n == 0.0:
        return x, y
    return x * length / n, y * length / n


def _sqrt_controller(ex: float, ey: float, p: float, second_ord_lim: float, dt: float) -> tuple[float, float]:
    """AP_Math's sqrt_controller on a 2D error: p times the error near zero, the square-root
    (constant-deceleration) curve beyond second_ord_lim / p^2, and never more than the error
    corrected in one dt."""
    n = math.hypot(ex, ey)
    if n == 0.0:
        return 0.0, 0.0
    linear = second_ord_lim / (p * p)
    rate = math.sqrt(2.0 * second_ord_lim * (n - 0.5 * linear)) if n > linear else n * p
    rate = min(rate, n / dt)
    return ex * rate / n, ey * rate / n


def _turn_rad(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Unsigned angle between two headings (0 when either has no length)."""
    if math.hypot(*a) <= 1e-12 or math.hypot(*b) <= 1e-12:
        return 0.0
    return abs(math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1]))


def _time_to_cover_s(distance_m: float, v0: float, v1: float, h: float) -> float:
    """Time to cover distance_m when the speed goes linearly from v0 to v1 over h seconds
    (distance_m <= (v0 + v1) h / 2): the root of v0 t + (v1 - v0) t^2 / (2 h) = distance_m."""
    if h <= 0.0 or distance_m <= 0.0:
        return 0.0
    k = (v1 - v0) / h
    disc = max(v0 * v0 + 2.0 * k * distance_m, 0.0)
    denom = v0 + math.sqrt(disc)  # the cancellation-free form of (-v0 + sqrt(disc)) / k
    return min(2.0 * distance_m / denom, h) if denom > 0.0 else h


def stop_time_s(length_m: float, speed_mps: float, accel_mps2: float) -> float:
    """Time of a rest-to-rest straight leg with a trapezoidal speed profile (hand check of the model):
    L / v + v / a when the cruise speed is reached (L >= v^2 / a), else 2 sqrt(L / a)."""
    if length_m >= speed_mps**2 / accel_mps2:
        return length_m / speed_mps + speed_mps / accel_mps2
    return 2.0 * math.sqrt(length_m / accel_mps2)
