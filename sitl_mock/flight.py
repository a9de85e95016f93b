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

Energy: the rotary-wing model of `mission.models.propulsion_power_w` at the horizontal speed,
plus a climb term `weight_n * climb rate` (the potential energy gained; weight 20 N, the airframe
of Zeng, Xu, Zhang 2019 whose constants the scenario uses). Descent recovers nothing (the term is
clamped at zero), so a descent costs the level-flight power. On the ground the motors are off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MissionItem,
)
from mission.models import propulsion_power_w
from mission.scenario import Propulsion, default_scenario

#: Commands the model flies to a point. NAV_TAKEOFF is positional too but climbs in place.
_LEG_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND})
_NAV_COMMANDS = _LEG_COMMANDS | {MAV_CMD_NAV_TAKEOFF}

#: A leg with less than this left is flown (m): float round-off of the along-track sums.
_ARRIVE_M = 1e-12
#: Time left in a tick below this is none (s).
_TIME_EPS_S = 1e-12
#: Pieces per tick before the rest is flown on one answer of the leg model (see FlightModel._fly).
_MAX_PIECES = 64

# Event kinds (FlightEvent.kind).
EV_TAKEOFF_DONE = "takeoff_done"  # GUIDED take-off reached its altitude
EV_MISSION_START = "mission_start"
EV_ARRIVED = "arrived"  # horizontal arrival at a NAV item's point (exact time)
EV_ITEM_REACHED = "item_reached"  # the NAV item completed (MISSION_ITEM_REACHED)
EV_SPEED = "speed_change"  # DO_CHANGE_SPEED executed: params (speed type, speed)
EV_SCRIPT_MESSAGE = "script_message"  # DO_SEND_SCRIPT_MESSAGE: params (id, p1, p2, p3)
EV_RELAY = "relay"  # DO_SET_RELAY: params (relay instance, setting)
EV_UNSUPPORTED = "unsupported"  # an item the model does not fly; skipped
EV_MISSION_COMPLETE = "mission_complete"
EV_LAND_START = "land_start"  # vertical descent begins (NAV_LAND or LAND mode)
EV_LANDED = "landed"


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
    weight_n: float = 20.0  # Zeng et al. 2019, Table I: the airframe behind the energy constants
    tick_s: float = 0.02  # integration step; step(dt) runs whole ticks, so flights are repeatable
    propulsion: Propulsion = field(default_factory=lambda: default_scenario().propulsion)

    def __post_init__(self) -> None:
        for name in ("accel_mps2", "default_speed_mps", "climb_rate_mps", "descent_rate_mps", "land_speed_mps", "tick_s"):
            value = getattr(self, name)
            unbounded = name == "accel_mps2" and value == math.inf
            if not ((math.isfinite(value) or unbounded) and value > 0):
                raise ValueError(f"FlightParams.{name} must be a positive number, got {value!r}")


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
    phase: str  # "ground", "takeoff", "hold", "mission", "landing"
    current_seq: int  # mission item the vehicle is working on (MISSION_CURRENT)
    mission_running: bool
    airborne: bool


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

    # --- queries ------------------------------------------------------------------------------

    @property
    def state(self) -> FlightState:
        return FlightState(
            t_s=self._t,
            x_m=self._x,
            y_m=self._y,
            alt_m=self._alt,
            vx_mps=self._v * self._hx,
            vy_mps=self._v * self._hy,
            vz_mps=self._vz,
            speed_mps=self._v,
            energy_j=self._energy,
            phase=self._phase,
            current_seq=self._current,
            mission_running=self._running,
            airborne=self._airborne(),
        )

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
        if self._running:
            self._running = False
            self._enter_hold()
        self._current = 0 if len(self._items) <= 1 else 1

    def has_mission(self) -> bool:
        """True when the mission has something to fly beyond the home item."""
        return len(self._items) > 1

    def set_current(self, seq: int) -> None:
        """MAV_CMD_DO_SET_MISSION_CURRENT: the next item to run (at once if the mission runs)."""
        if not 1 <= seq < len(self._items):
            raise FlightError(f"mission item {seq} does not exist (mission has items 1..{len(self._items) - 1})")
        if self._running:
            self.leg_model.reset()
            self._advance_from(seq)
        else:
            self._start_index = seq
            self._current = seq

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
        self._phase = "mission"
        # ArduCopter enters AUTO at WPNAV_SPEED; a value set since the model was built counts.
        self._speed = self.params.default_speed_mps
        self.leg_model.reset()
        self._emit(EV_MISSION_START, seq=self._start_index)
        self._advance_from(self._start_index)

    def hold(self) -> None:
        """Stop the mission and hover here (GUIDED with no target, or LOITER)."""
        self._running = False
        if self._airborne():
            self._enter_hold()

    def land(self) -> None:
        """LAND mode: brake, then descend where the vehicle is."""
        self._running = False
        if self._airborne():
            self._phase = "landing"
            self._nav = "brake"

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
        self._event_t = None
        self._t = t_end
        self._vz = (self._alt - alt0) / dt
        if self._airborne() or alt0 > 0.0:
            # Level-flight power: the pieces of the tick flown exactly (legs and holds, each with
            # a speed linear in time: midpoint rule), the midpoint rule over the rest; plus the
            # climb term (none for descent).
            rest = max(dt - self._seg_s, 0.0)
            power_j = self._seg_energy + (self._power_w(0.5 * (self._seg_v + self._v)) * rest if rest > 0.0 else 0.0)
            self._energy += power_j + self.params.weight_n * max(self._vz, 0.0) * dt

    def _segment(self, v0: float, v1: float, h: float) -> None:
        """Account a piece of the tick of h seconds whose speed went linearly from v0 to v1."""
        if h > 0.0:
            self._seg_energy += self._power_w(0.5 * (v0 + v1)) * h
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
            if self._leg is not None and self._nav == "leg":
                self._leg.ahead = self._path_after(self._leg.seq)
                self._leg.turn_rad = self._turn_into_ahead(self._leg)
        elif c == MAV_CMD_DO_SEND_SCRIPT_MESSAGE:
            self._emit(EV_SCRIPT_MESSAGE, seq=item.seq, params=(item.param1, item.param2, item.param3, item.param4))
        elif c == MAV_CMD_DO_SET_RELAY:
            self._emit(EV_RELAY, seq=item.seq, params=(item.param1, item.param2))
        else:
            self._emit(EV_UNSUPPORTED, seq=item.seq, detail=f"command {c} is not flown by the mock; skipped")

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
        self._current = index
        if item.command == MAV_CMD_NAV_TAKEOFF:
            alt = float(item.z)
            if self._alt >= alt - 0.05:
                self._emit(EV_ARRIVED, seq=index)
                self._complete_nav(index)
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
        if self._remaining <= _ARRIVE_M:
            self._remaining = 0.0
            self._x, self._y, self._alt = leg.x1, leg.y1, leg.alt1
            self._arrive(leg.seq, at=t)
            return t
        dt = t_end - t
        path = (LegAhead(length_m=self._remaining, speed_mps=self._speed, stop_at_end=leg.stop_at_end, turn_rad=leg.turn_rad), *leg.ahead)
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
            return t + h
        # The leg ends inside this piece: where the distance runs out under the linear speed.
        ta = _time_to_cover_s(self._remaining, v0, v1, h)
        va = v0 + (v1 - v0) * (ta / h) if h > 0.0 else v1
        self._segment(v0, va, ta)
        self._x, self._y, self._alt = leg.x1, leg.y1, leg.alt1
        self._remaining = 0.0
        self._v = va
        at = t + ta
        self._event_t = at  # DO items run now (a wake-up fires at the arrival, not the tick's end)
        self._arrive(leg.seq, at=at)
        return at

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
