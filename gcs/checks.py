"""Flight records + plan -> one pass/fail Check per limit (the table of docs/replay.md). Pure functions.

The checks take `gcs.records.FlightRecord`s, whatever log they came from (the mock's flight log,
a MAVLink telemetry log, a DataFlash log), and know no vehicle. Time is mission time: seconds
from each vehicle's own mission start (the replay starts them at one moment), so UAV logs from
separate processes line up. Positions are in the plan's local frame (x east, y north of the
scenario's home), converted from the logged WGS84 lat/lon with the planner's geodesy, not taken
from the vehicle's own local frame (each vehicle's home is its own launch point). `FlownUav` is
a record in that frame (`flown_from_record`).

Arrival at a mission item: the log's own exact arrival when it has one (the mock's); otherwise
MISSION_ITEM_REACHED (or ArduPilot's text "Reached command #N", sent for every NAV item where
MISSION_ITEM_REACHED keeps only the last of items completed together), which comes when the item
completes: for a hold, after it, so minus the hold. In a tracked mission (timing marks: the
time-keeper flies it) a hold's arrival is the track's first entry within match_radius_m, and a
hold split at a POP ends when the mission moved on from it. Without either, the closest approach
within match_radius_m, searched from the previous arrival on. Three items differ: the first one (the
launch point) is arrived at at t = 0 when the UAV is there then; NAV_LAND's MISSION_ITEM_REACHED
is the touchdown, so the landing point is reached with the waypoint over it; an item after a
hold at the same point (a hover split at a POP) starts where the hold ends.

On the fleet flight of tests/data/ardupilot-sitl, ArduCopter's MISSION_ITEM_REACHED for a
waypoint it flies through came -0.05 to +0.13 s from the closest approach (the copter cuts the
corner, often more than 1 m off), and for a stop 1.9-2.3 s after the copter came within 1 m: a
jerk-limited stop crawls its last metre.

Energy: the propulsion energy the record holds (the mock integrates the plan's model); a real
log has none, so the plan's rotary-wing model (`mission.models.propulsion_power_w`) is integrated
over the flown ground speed instead, and the check's detail says so (with what the battery
monitor counted, when logged).

The checks, and what each measures (name, subject, value, limit):

- timing      per UAV: largest |arrival - planned| over its kept waypoints (an arrival at a hold
              up to hold_early_s early counts as on time), and per POP: the
              largest over the UAVs of how far in time each was from being at its POP (within
              match_radius_m) at the POP time: 0 when it was there (passing, or holding). A mission item is tied to the plan's slot boundary it sits on
              (`match_waypoints`); an item that sits on none fails the check (the mission is not
              the plan's). Limit: `timing_tolerance_s` (1 s).
- speed       per UAV: largest horizontal ground speed between mission start and arrival at
              the landing point. Limit V_max.
- energy      per UAV: propulsion energy over the same span (the mission period the planner
              budgets; take-off and the final descent are reported in the detail only): the
              vehicle's own (the mock's), else the plan's model at the flown speed. Limit E_max.
- range       per auxiliary UAV: largest distance to UAV 1 at the slot boundaries w = 0..W
              (the plan's constraint is per slot). Limit R_max.
- separation  smallest distance between any two UAVs at the slot boundaries. Limit
              min_separation_m (a lower limit).
- wake-up     per window: |time of the wake-up command - window start|. Limit 0.5 s.
- data        per sensor: worst-case data recomputed with the plan's own discretisation (slot w
              served at UAV 1's flown position at w tau, rate at the far side of the
              uncertainty circle) over the wake windows. Limit I_min (a lower limit).
- positioning per sensor with a POP: worst-case CRLB with every UAV at its flown position at the
              POP time, vs the planned CRLB + 10%.
- fence       per polygon of the plan's fence (`mission.export.fence.fence_polygons`: the site,
              then every no-fly zone): the least clearance over every flown segment (consecutive
              track samples, the whole logged flight) of every UAV: from a zone, the distance
              outside it (inside: minus the depth reached), from the site's edge, the distance
              inside it (outside: minus how far). Limit: the zone's margin_m, the site's
              area.fence_margin_m (a lower limit). A breach the vehicle reported fails the row
              of the polygon it names (the mock's log gives the polygon's index in the fence;
              an autopilot's "Polygon fence breached" or FENCE_STATUS is put on the polygon the
              track was breaching, or within 1 m of, within a second of it); a report on no
              polygon of the plan (an altitude or circle fence, another fence) is a row of its
              own, "vehicle fence", counting them against 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from gcs.records import EV_ARRIVED, EV_FENCE_BREACH, EV_ITEM_STARTED, EV_LAND_START, EV_REACHED, EV_WAKE, FlightRecord, record_from_flight_log
from mission.ardupilot import has_timing_marks, is_timing_mark, is_wakeup_message
from mission.export.fence import FencePolygon, fence_polygons
from mission.geometry import distance_to_polygon_m, segment_edge_distance_m
from mission.items import MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT, MissionItem
from mission.models import propulsion_power_w, radio_rate_args, rate_bps, track_at_m, worst_case_crlb_m2, worst_case_distance_m
from mission.plan import Plan, WakeWindow
from mission.scenario import Propulsion


class Frame(Protocol):
    """The plan's local frame: WGS84 degrees -> x east, y north (m). A `to_local_m_array(lat,
    lon) -> (K, 2)` method, when the frame has one, is used for whole tracks."""

    def to_local_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]: ...


#: Distances this close count as equal when tying an item to a boundary: above the wire rounding
#: (about 1 cm), below the 0.2 m a slot that the exporter does not call hovering moves.
_TIE_M = 0.05

_POSITIONAL = (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND)


@dataclass(frozen=True, kw_only=True)
class Check:
    """One limit checked: `value` measured against `limit` (an upper limit unless `lower`)."""

    name: str  # "timing", "speed", "energy", "range", "separation", "wake-up", "data", "positioning", "fence"
    subject: str  # "uav 2", "sensor 3", "POP of sensor 1", "all"
    value: float | None  # None when it could not be measured (then the check fails)
    limit: float
    unit: str
    passed: bool
    detail: str = ""
    lower: bool = False  # True: the value must be at least the limit

    def to_dict(self) -> dict[str, object]:
        finite = self.value is not None and math.isfinite(self.value)
        return {
            "name": self.name,
            "subject": self.subject,
            "value": self.value if finite else None,
            "limit": self.limit,
            "unit": self.unit,
            "kind": "min" if self.lower else "max",
            "pass": self.passed,
            "detail": self.detail,
        }


@dataclass(frozen=True, kw_only=True)
class Options:
    timing_tolerance_s: float = 1.0
    # A vehicle that keeps time onboard: its largest distance from the planned position (m);
    # None: the plan's own budget for it, uavs.tracking_margin_m.
    tracking_tolerance_m: float | None = None
    wakeup_tolerance_s: float = 0.5
    crlb_margin: float = 0.10  # flown CRLB may be this fraction above the planned one
    match_radius_m: float = 1.0  # a mission item within this of a planned point sits on it
    # Arriving at a hold (a loiter, a waypoint with a hold time) up to this early is on time: the
    # exporter sends a copter early into holds so that a slow leg costs nothing.
    hold_early_s: float = 3.0
    # DO_CHANGE_SPEED travels as float32: a commanded V_max may come back 1 ulp above it.
    speed_slack_mps: float = 1e-5


@dataclass(frozen=True, kw_only=True)
class WakeCommand:
    """A wake-up command as the payload saw it: which sensor, when (mission time)."""

    sensor: int
    t_s: float
    uav: int


@dataclass(frozen=True, kw_only=True)
class FenceReport:
    """A geofence breach the vehicle reported: when (mission time), the polygon (its index in
    the fence) when the log names it, and what the vehicle said."""

    t_s: float
    polygon: int | None
    detail: str = ""


@dataclass(frozen=True, kw_only=True)
class FlownUav:
    """One UAV's flight in the plan's frame and mission time (0 = its mission start).

    t_s (K,), xy_m (K, 2), speed_mps (K,), energy_j (K,); arrivals: seq -> arrival time;
    end_s: arrival at the landing point (None if never reached). From a record, see
    `flown_from_record`."""

    id: int
    t_s: np.ndarray
    xy_m: np.ndarray
    speed_mps: np.ndarray
    energy_j: np.ndarray
    mission: tuple[MissionItem, ...]
    arrivals: Mapping[int, float]
    wake_commands: tuple[WakeCommand, ...]
    end_s: float | None
    total_energy_j: float = float("nan")  # the whole logged flight, take-off and landing included
    #: energy_j is the plan's model over the flown ground speed, not a logged propulsion energy
    energy_from_model: bool = False
    battery_energy_j: np.ndarray | None = None  # (K,) what the battery monitor counted, when logged
    ended_at_s: float | None = None  # a cut log: where it ends (mission time)
    #: sensor -> when the mission's wake-up item (DO_SEND_SCRIPT_MESSAGE) started, for real logs
    wake_items_started: Mapping[int, float] = field(default_factory=dict)
    #: when the landing began: the mission's NAV_LAND started (or the mock's descent), mission time
    land_start_s: float | None = None
    #: the geofence breaches the vehicle reported, in time order
    fence_breaches: tuple[FenceReport, ...] = ()

    def position_at(self, t_s: np.ndarray | float) -> np.ndarray:
        """Interpolated positions at times t_s, shape (..., 2)."""
        return track_at_m(t_s, self.t_s, self.xy_m)

    def energy_at(self, t_s: float) -> float:
        return float(np.interp(t_s, self.t_s, self.energy_j))


def flown_from_log(log: Any, *, uav_id: int, frame: Frame, start_s: float | None = None) -> FlownUav:
    """A mock vehicle's `sitl_mock.log.FlightLog` in mission time and the plan's frame (`frame` is
    the plan's local frame), through its record.

    start_s: the simulated instant of the common mission start (t = 0), when the logs share a
    time base; by default the vehicle's own mission start (then its start delay is invisible)."""
    return flown_from_record(record_from_flight_log(log, uav_id=uav_id, start_s=start_s), frame=frame)


def _to_plan_m(frame: Frame, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    many = getattr(frame, "to_local_m_array", None)  # vectorised when the frame has it
    if many is not None:
        return np.asarray(many(lat_deg, lon_deg), dtype=float).reshape(-1, 2)
    return np.array([frame.to_local_m(float(a), float(b)) for a, b in zip(lat_deg, lon_deg)], dtype=float).reshape(-1, 2)


def model_energy_j(t_s: np.ndarray, speed_mps: np.ndarray, propulsion: Propulsion) -> np.ndarray:
    """The plan's propulsion energy (eq. 14's power at the horizontal speed, trapezoids between
    samples) from the first sample on, (K,). Speeds the log could not give (NaN) count as hover."""
    p = propulsion_power_w(np.nan_to_num(np.asarray(speed_mps, float), nan=0.0), propulsion)
    if t_s.size < 2:
        return np.zeros(t_s.shape)
    return np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t_s))])


def flown_from_record(
    record: FlightRecord, *, frame: Frame, propulsion: Propulsion | None = None, radius_m: float = 1.0
) -> FlownUav:
    """A record in the plan's frame. Arrivals at the items as the module doc says; `propulsion`
    (the plan's) gives the energy of a record without one (NaN without it)."""
    t = np.asarray(record.t_s, float)
    xy = _to_plan_m(frame, record.lat_deg, record.lon_deg)
    mission = tuple(record.mission)
    if record.propulsion_energy_j is not None:
        energy, from_model = np.asarray(record.propulsion_energy_j, float), False
    elif propulsion is not None:
        energy, from_model = model_energy_j(t, record.ground_speed_mps, propulsion), True
    else:
        energy, from_model = np.full(t.shape, np.nan), True
    arrivals = item_arrivals(record, mission, t, xy, frame, radius_m=radius_m)
    wakes = tuple(
        WakeCommand(sensor=e.sensor, t_s=e.t_s, uav=record.uav_id) for e in record.events if e.kind == EV_WAKE and e.sensor is not None and e.t_s >= -_START_CLOCK_S
    )
    end_s = None
    land = [it.seq for it in mission if it.command == MAV_CMD_NAV_LAND]
    if land and land[0] in arrivals:
        end_s = arrivals[land[0]]
    else:
        starts = [e.t_s for e in record.events if e.kind == EV_LAND_START and e.t_s >= 0.0]
        end_s = starts[0] if starts else None
    land_starts = [e.t_s for e in record.events if e.t_s >= 0.0 and ((e.kind == EV_ITEM_STARTED and land and e.seq == land[0]) or e.kind == EV_LAND_START)]
    script = {it.seq: int(round(it.param1)) for it in mission if is_wakeup_message(it)}
    started: dict[int, float] = {}
    for e in record.events:
        if e.kind == EV_ITEM_STARTED and e.seq in script and script[e.seq] not in started and e.t_s >= 0.0:
            started[script[e.seq]] = e.t_s
    return FlownUav(
        id=record.uav_id,
        t_s=t,
        xy_m=xy,
        speed_mps=np.asarray(record.ground_speed_mps, float),
        energy_j=energy,
        mission=mission,
        arrivals=arrivals,
        wake_commands=wakes,
        end_s=end_s,
        land_start_s=min(land_starts) if land_starts else None,
        total_energy_j=float(energy[-1]) if energy.size and not from_model else float("nan"),
        energy_from_model=from_model,
        battery_energy_j=record.battery_energy_j,
        ended_at_s=record.ended_at_s,
        wake_items_started=started,
        fence_breaches=tuple(
            FenceReport(t_s=e.t_s, polygon=None if e.value is None else int(round(e.value)), detail=e.detail)
            for e in record.events
            if e.kind == EV_FENCE_BREACH
        ),
    )


#: A wake-up stamped up to this much before the mission start (s) is one of its own: a window
#: that opens at t = 0 is reported with the start, and a tlog's times are the ground station's
#: receive times moved to the vehicle's clock, to some tens of milliseconds.
_START_CLOCK_S = 0.25


def _hold_s(it: MissionItem) -> float:
    hold = float(it.param1) if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) else 0.0
    return hold if math.isfinite(hold) and hold > 0 else 0.0


def planned_holds_s(mission: Sequence[MissionItem]) -> dict[int, float]:
    """seq -> how long the UAV holds at each positional item (s): the planned departure less the
    planned arrival of the time-keeper's timing mark before it (a loiter's own time is then only a
    bound: the hold ends at the planned departure), else the item's own hold time."""
    out: dict[int, float] = {}
    mark: MissionItem | None = None
    for it in mission:
        if is_timing_mark(it):
            mark = it
        elif it.command in _POSITIONAL:
            hold = _hold_s(it)
            if mark is not None and hold > 0.0:
                hold = max(0.0, float(mark.param3) - float(mark.param2))
            out[it.seq] = hold
            mark = None
    return out


def item_arrivals(record: FlightRecord, mission: Sequence[MissionItem], t_s: np.ndarray, xy_m: np.ndarray, frame: Frame, *, radius_m: float) -> dict[int, float]:
    """seq -> arrival time at every positional item the UAV got to (module doc). Items are
    searched in flight order, each from the previous arrival on."""
    exact: dict[int, float] = {}
    for e in record.events:
        if e.kind == EV_ARRIVED and e.seq is not None and e.seq not in exact and e.t_s >= 0.0:
            exact[e.seq] = e.t_s
    if exact:
        return exact
    reached: dict[int, float] = {}
    for e in record.events:
        if e.kind == EV_REACHED and e.seq is not None and e.t_s >= 0.0:
            reached.setdefault(e.seq, e.t_s)
    started = [(e.seq, e.t_s) for e in record.events if e.kind == EV_ITEM_STARTED and e.seq is not None and e.t_s >= 0.0]
    tracked = has_timing_marks(mission)
    items = [it for it in mission if it.seq > 0 and it.command in _POSITIONAL and not (it.x == 0 and it.y == 0)]
    holds = planned_holds_s(mission)
    points = [np.asarray(frame.to_local_m(it.lat_deg, it.lon_deg), float) for it in items]
    out: dict[int, float] = {}
    after = 0.0
    for k, it in enumerate(items):
        prev = items[k - 1] if k > 0 else None
        same_as_prev = prev is not None and float(np.linalg.norm(points[k] - points[k - 1])) <= _TIE_M
        at: float | None = None
        if k == 0 and t_s.size and float(np.linalg.norm(track_at_m(0.0, t_s, xy_m) - points[0])) <= radius_m:
            at = 0.0  # the launch point, where t = 0 finds it
        elif it.command == MAV_CMD_NAV_LAND:
            # its MISSION_ITEM_REACHED is the touchdown: the landing point is reached with the
            # waypoint over it, or else where the track comes by
            if same_as_prev and prev is not None and prev.seq in out:
                at = out[prev.seq] + holds.get(prev.seq, 0.0)
            else:
                at = _closest_within(t_s, xy_m, points[k], radius_m, after)
        elif same_as_prev and prev is not None and prev.seq in out:
            # A hover split at a POP: it starts where the hold before ends (a tracked mission's
            # hold ends when the mission moved on from it: the time-keeper's departure).
            moved = [t for seq, t in started if prev.seq < seq <= it.seq and t >= out[prev.seq]] if tracked else []
            at = min(moved) if moved else out[prev.seq] + holds.get(prev.seq, 0.0)
        elif tracked and holds.get(it.seq, 0.0) > 0.0:
            # A hold may end before its own time (the time-keeper ends it at the planned
            # departure): its arrival is where the track first comes within reach of it.
            at = _entry_within(t_s, xy_m, points[k], radius_m, after)
            if at is None and it.seq in reached:
                at = reached[it.seq] - _hold_s(it)  # sent when the item completes: after its own time
        elif it.seq in reached:
            at = reached[it.seq] - _hold_s(it)  # sent when the item completes: after its hold
        else:
            at = _closest_within(t_s, xy_m, points[k], radius_m, after)
        if at is not None:
            out[it.seq] = at
            after = max(after, at)
    return out


def first_within_s(f: FlownUav, point_m: np.ndarray, radius_m: float, after_s: float = 0.0) -> float | None:
    """The first time from after_s on that the UAV was within radius_m of point_m (interpolated
    between the samples around the entry), None if never: where a jerk-limited stop crawls its
    last metre, this comes a second or two before the autopilot calls the point reached."""
    return _entry_within(f.t_s, f.xy_m, np.asarray(point_m, float), radius_m, after_s)


def _entry_within(t_s: np.ndarray, xy_m: np.ndarray, point: np.ndarray, radius_m: float, after_s: float) -> float | None:
    """The first time from after_s on that the track is within radius_m of point (interpolated
    between the samples around the entry), None if never."""
    d = np.linalg.norm(xy_m - point, axis=1)
    idx = np.flatnonzero((d <= radius_m) & (t_s >= after_s))
    if not idx.size:
        return None
    k = int(idx[0])
    if k == 0 or t_s[k - 1] < after_s or d[k - 1] == d[k]:
        return float(t_s[k])
    frac = (d[k - 1] - radius_m) / (d[k - 1] - d[k])
    return float(t_s[k - 1] + frac * (t_s[k] - t_s[k - 1]))


def _closest_within(t_s: np.ndarray, xy_m: np.ndarray, point: np.ndarray, radius_m: float, after_s: float) -> float | None:
    """The time of the closest approach to point in the first pass within radius_m from after_s
    on, None if the track never comes that close."""
    d = np.linalg.norm(xy_m - point, axis=1)
    inside = (d <= radius_m) & (t_s >= after_s)
    idx = np.flatnonzero(inside)
    if not idx.size:
        return None
    lo = hi = int(idx[0])
    while hi + 1 < d.size and inside[hi + 1]:
        hi += 1
    return float(t_s[lo + int(np.argmin(d[lo : hi + 1]))])


# --- tying mission items to the plan ------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ItemMatch:
    seq: int
    boundary: int | None  # plan slot boundary w, None when the item sits on no planned point
    distance_m: float  # to the matched (or nearest) planned point


#: How far around a POP's time the track is searched for the UAV at its POP (s), and the step.
_PRESENCE_WINDOW_S = 60.0
_PRESENCE_STEP_S = 0.02


def presence_error_s(f: FlownUav, point_m: np.ndarray, t_s: float, radius_m: float) -> float | None:
    """How far in time the UAV was from being at point_m (within radius_m) at t_s: 0 when it was
    there then (passing, or holding: a copter reaches its POP early and holds), + when it got
    there later, - when it had left earlier; None when it was never there within a minute."""
    t = np.arange(t_s - _PRESENCE_WINDOW_S, t_s + _PRESENCE_WINDOW_S + _PRESENCE_STEP_S / 2, _PRESENCE_STEP_S)
    t = np.unique(np.concatenate([t, [t_s], f.t_s[(f.t_s >= t[0]) & (f.t_s <= t[-1])]]))
    inside = np.linalg.norm(f.position_at(t) - np.asarray(point_m, float), axis=1) <= radius_m
    at = int(np.searchsorted(t, t_s))
    if inside[at]:
        return 0.0
    if not inside.any():
        return None
    later = np.flatnonzero(inside[at:])
    earlier = np.flatnonzero(inside[:at])
    cands = []
    if later.size:
        cands.append(float(t[at + later[0]] - t_s))
    if earlier.size:
        cands.append(float(t[earlier[-1]] - t_s))
    return min(cands, key=abs)


def match_waypoints(items: Sequence[MissionItem], points_m: np.ndarray, slot_s: float, frame: Frame, *, radius_m: float = 1.0) -> list[ItemMatch]:
    """Tie every positional item (waypoint, loiter, land) to the slot boundary it sits on.

    Items are in flight order and so are their boundaries: each match is searched from the
    previous one on (after a hold, from where the hold ends). Among the consecutive boundaries
    within radius_m the nearest wins (the first of near-equals: a hover), so a kept point beats
    its slow-moving neighbours; an item
    at the same place as the hold before it (a hover split at a POP) takes the boundary where
    that hold ends."""
    pts = np.asarray(points_m, dtype=float)
    n = pts.shape[0]
    holds = planned_holds_s(items)
    out: list[ItemMatch] = []
    pointer = 0
    prev_xy: np.ndarray | None = None
    prev_hold = False
    for it in items:
        if it.seq == 0 or it.command not in _POSITIONAL or (it.x == 0 and it.y == 0):
            continue
        xy = np.asarray(frame.to_local_m(it.lat_deg, it.lon_deg))
        d = np.linalg.norm(pts - xy, axis=1)
        match: int | None = None
        if prev_hold and prev_xy is not None and np.linalg.norm(xy - prev_xy) <= 1e-3 and pointer < n and d[pointer] <= radius_m:
            match = pointer
        else:
            w = pointer
            while w < n and d[w] > radius_m:
                w += 1
            if w < n:
                lo = w
                while w + 1 < n and d[w + 1] <= radius_m:
                    w += 1
                run = d[lo : w + 1]
                # The nearest, but the first of equals: a hover repeats one point over several
                # boundaries (equal up to the 1e-7 degree rounding) and the item is its arrival.
                match = lo + int(np.flatnonzero(run <= run.min() + _TIE_M)[0])
        if match is None:
            out.append(ItemMatch(seq=it.seq, boundary=None, distance_m=float(d[pointer:].min()) if pointer < n else float("inf")))
            continue
        out.append(ItemMatch(seq=it.seq, boundary=match, distance_m=float(d[match])))
        hold = holds.get(it.seq, 0.0)
        pointer = min(match + int(round(min(hold, n * slot_s) / slot_s)), n - 1)
        prev_xy, prev_hold = xy, hold > 0
    return out


# --- the checks ---------------------------------------------------------------------------


def _landing_note(f: FlownUav, land_m: np.ndarray, t_end_s: float, radius_m: float) -> list[str]:
    notes = [] if f.ended_at_s is None else [f"the log ends at t = {f.ended_at_s:.1f} s"]
    if f.end_s is not None:
        late = f.end_s - t_end_s
        near = first_within_s(f, land_m, radius_m)
        within = "" if near is None else f" (within {radius_m:g} m from t = {near:.2f} s)"
        notes.append(f"at its landing point at t = {f.end_s:.2f} s, {abs(late):.2f} s {'late' if late >= 0 else 'early'}{within}")
    return notes


def _tracking_check(uav: int, f: FlownUav, flown_m: np.ndarray, planned_m: np.ndarray, times: np.ndarray, limit_m: float) -> Check:
    """A vehicle that keeps the plan's time onboard flies its planned position at every moment:
    the largest distance from it at the slot boundaries, against limit_m (the plan keeps
    uavs.tracking_margin_m inside the range and separation limits for it). (Arrival
    times at its dense waypoints say little: where the plan creeps into a stop, a metre off is
    seconds off.) The landing's timing is in the detail."""
    d = np.linalg.norm(np.asarray(flown_m, float) - np.asarray(planned_m, float), axis=1)
    finite = np.isfinite(d)
    value = float(d[finite].max()) if finite.any() else None
    notes = []
    if value is not None:
        w = int(np.nanargmax(np.where(finite, d, -np.inf)))
        notes.append(f"at slot boundary {w} (t = {times[w]:g} s); median {float(np.median(d[finite])):.2f} m")
    if not finite.all():
        notes.append(f"no position at {int((~finite).sum())} slot boundaries")
    if f.land_start_s is not None:
        late = f.land_start_s - float(times[-1])
        notes.append(f"landing began at t = {f.land_start_s:.2f} s, {abs(late):.2f} s {'late' if late >= 0 else 'early'}")
    elif f.ended_at_s is not None:
        notes.append(f"the log ends at t = {f.ended_at_s:.1f} s")
    check = _upper("tracking", f"uav {uav}", value, limit_m, "m", "; ".join(notes))
    return replace(check, passed=False) if not finite.all() else check


def _upper(name: str, subject: str, value: float | None, limit: float, unit: str, detail: str = "", slack: float = 0.0) -> Check:
    ok = value is not None and math.isfinite(value) and value <= limit + slack
    return Check(name=name, subject=subject, value=value, limit=limit, unit=unit, passed=bool(ok), detail=detail)


def _lower(name: str, subject: str, value: float | None, limit: float, unit: str, detail: str = "") -> Check:
    ok = value is not None and math.isfinite(value) and value >= limit
    return Check(name=name, subject=subject, value=value, limit=limit, unit=unit, passed=bool(ok), detail=detail, lower=True)


def validate(
    plan: Plan,
    flown: Sequence[FlightRecord | FlownUav],
    *,
    frame: Frame,
    windows: Sequence[WakeWindow] | None = None,
    options: Options = Options(),
) -> list[Check]:
    """Every check of the replay. `flown` has one record per plan UAV (matched by id; a
    `FlownUav` is a record already in the plan's frame); `frame` is the plan's local frame (to
    place mission items); `windows` is the authoritative wake schedule (wakeup.csv), the plan's
    own when None."""
    sc = plan.scenario
    tau = plan.slot_s
    times = plan.times_s()  # (W + 1,)
    projected = [
        f if isinstance(f, FlownUav) else flown_from_record(f, frame=frame, propulsion=sc.propulsion, radius_m=options.match_radius_m)
        for f in flown
    ]
    by_id = {f.id: f for f in projected}
    missing = [u.id for u in plan.uavs if u.id not in by_id]
    if missing:
        raise ValueError(f"no flight for uav {', '.join(map(str, missing))}")
    uavs = [by_id[u.id] for u in plan.uavs]
    flown_pts = np.stack([f.position_at(times) for f in uavs])  # (N, W + 1, 2)
    checks: list[Check] = []
    windows = list(plan.wake_windows() if windows is None else windows)

    # timing: every kept waypoint (a mission the time-keeper flies: its distance from the plan
    # at every slot boundary); POPs on their own rows.
    boundary_time: dict[int, dict[int, float]] = {}  # uav -> boundary -> arrival error
    for n, (u, f) in enumerate(zip(plan.uavs, uavs)):
        if has_timing_marks(f.mission):
            limit = sc.uavs.tracking_margin_m if options.tracking_tolerance_m is None else options.tracking_tolerance_m
            checks.append(_tracking_check(u.id, f, flown_pts[n], u.positions_m, times, limit))
            continue
        matches = match_waypoints(f.mission, u.positions_m, tau, frame, radius_m=options.match_radius_m)
        holds = {it.seq: it.command == MAV_CMD_NAV_LOITER_TIME or (it.command == MAV_CMD_NAV_WAYPOINT and it.param1 > 0) for it in f.mission}
        errs: dict[int, float] = {}
        worst = (0.0, "")
        problems = []
        for m in matches:
            if m.boundary is None:
                problems.append(f"item {m.seq} is {m.distance_m:.1f} m from every planned point")
                continue
            if m.seq not in f.arrivals:
                problems.append(f"item {m.seq} (slot boundary {m.boundary}) was never reached")
                continue
            err = f.arrivals[m.seq] - m.boundary * tau
            if holds.get(m.seq, False) and -options.hold_early_s <= err < 0.0:
                err = 0.0  # early into a hold, as a copter is sent: it waits where it should be
            errs.setdefault(m.boundary, err)
            if abs(err) >= abs(worst[0]):
                worst = (err, f"item {m.seq} at t = {f.arrivals[m.seq]:.2f} s, planned {m.boundary * tau:.2f} s")
        boundary_time[u.id] = errs
        # The largest error measured; an item that sits on no planned point, or was never reached,
        # fails the check whatever the others measured (the mission is not the plan's).
        value: float | None = abs(worst[0]) if errs else None
        notes = _landing_note(f, u.positions_m[-1], float(times[-1]), options.match_radius_m)
        detail = "; ".join(problems[:3] + ([worst[1]] if worst[1] else []) + notes)
        if not matches:
            detail = "no positional mission items"
        check = _upper("timing", f"uav {u.id}", value, options.timing_tolerance_s, "s", detail)
        checks.append(replace(check, passed=False) if problems or not matches else check)
    for s in plan.sensors:
        if s.pop is None:
            continue
        errs_pop = []
        absent = []
        for n, (u, f) in enumerate(zip(plan.uavs, uavs)):
            e = presence_error_s(f, s.pop.positions_m[n], s.pop.t_s, options.match_radius_m)
            if e is None:
                absent.append(u.id)
            else:
                errs_pop.append((abs(e), u.id, e))
        if absent:
            checks.append(_upper("timing", f"POP of sensor {s.id}", None, options.timing_tolerance_s, "s",
                                 f"uav {', '.join(map(str, absent))} never within {options.match_radius_m:g} m of its POP near t = {s.pop.t_s:g} s"))
        else:
            a, uid, e = max(errs_pop)
            checks.append(_upper("timing", f"POP of sensor {s.id}", a, options.timing_tolerance_s, "s",
                                 f"uav {uid} {e:+.2f} s from being at its POP at t = {s.pop.t_s:g} s"))

    # speed and energy over the mission period: start to arrival at the landing point.
    for u, f in zip(plan.uavs, uavs):
        end = f.end_s if f.end_s is not None else float(f.t_s[-1]) if f.t_s.size else 0.0
        span = (f.t_s >= 0.0) & (f.t_s <= end + 1e-9)
        top = float(f.speed_mps[span].max()) if np.any(span) else None
        at = float(f.t_s[span][int(np.argmax(f.speed_mps[span]))]) if np.any(span) else float("nan")
        checks.append(_upper("speed", f"uav {u.id}", top, sc.uavs.max_speed_mps, "m/s", f"at t = {at:.1f} s", slack=options.speed_slack_mps))
        used = f.energy_at(end) - f.energy_at(0.0)
        note = "" if f.end_s is not None else "never reached its landing point; "
        if f.energy_from_model:
            note += "no propulsion energy in the log: the plan's power model at the flown ground speed; "
        tail = f"whole logged flight {f.total_energy_j:.0f} J" if math.isfinite(f.total_energy_j) else ""
        if f.battery_energy_j is not None and f.t_s.size:
            battery = float(np.interp(end, f.t_s, f.battery_energy_j) - np.interp(0.0, f.t_s, f.battery_energy_j))
            tail = "; ".join(x for x in (tail, f"battery monitor {battery:.0f} J over the same period") if x)
        checks.append(
            _upper(
                "energy",
                f"uav {u.id}",
                used,
                sc.uavs.energy_budget_j,
                "J",
                f"{note}mission period 0-{end:.1f} s; planned {u.energy_j:.0f} J" + (f"; {tail}" if tail else ""),
            )
        )

    # range of every auxiliary to UAV 1 at every slot boundary (the plan's constraint); the detail
    # also gives the worst between boundaries, on a 0.1 s grid.
    fine_t = np.arange(0.0, times[-1] + 1e-9, 0.1)
    fine = np.stack([f.position_at(fine_t) for f in uavs])  # (N, K, 2)
    d1 = np.linalg.norm(flown_pts[1:] - flown_pts[:1], axis=-1)  # (N - 1, W + 1)
    d1_fine = np.linalg.norm(fine[1:] - fine[:1], axis=-1)
    for k, u in enumerate(plan.uavs[1:]):
        w = int(np.argmax(d1[k]))
        j = int(np.argmax(d1_fine[k]))
        checks.append(
            _upper(
                "range",
                f"uav {u.id}",
                float(d1[k, w]),
                sc.uavs.max_range_m,
                "m",
                f"at slot boundary {w} (t = {times[w]:g} s); between boundaries up to {d1_fine[k, j]:.2f} m (t = {fine_t[j]:.1f} s)",
            )
        )

    # separation between any two UAVs at every slot boundary.
    n = flown_pts.shape[0]
    if n > 1:
        best = (math.inf, 0, 0, 0)
        for i in range(n):
            for j in range(i + 1, n):
                d = np.linalg.norm(flown_pts[i] - flown_pts[j], axis=-1)
                w = int(np.argmin(d))
                if d[w] < best[0]:
                    best = (float(d[w]), i, j, w)
        dmin, i, j, w = best
        cont = min(float(np.linalg.norm(fine[a] - fine[b], axis=-1).min()) for a in range(n) for b in range(a + 1, n))
        checks.append(
            _lower(
                "separation",
                "all",
                dmin,
                sc.uavs.min_separation_m,
                "m",
                f"uav {plan.uavs[i].id} and uav {plan.uavs[j].id} at slot boundary {w} (t = {times[w]:g} s); "
                f"between boundaries down to {cont:.2f} m",
            )
        )

    # wake-up command times vs the schedule.
    commands = [c for f in uavs for c in f.wake_commands]
    used_cmd: set[int] = set()
    for win in windows:
        cands = [(abs(c.t_s - win.start_s), k) for k, c in enumerate(commands) if c.sensor == win.sensor and k not in used_cmd]
        subject = f"sensor {win.sensor} at {win.start_s:g} s"
        if not cands:
            ran = [f"uav {f.id}'s wake-up item started at t = {f.wake_items_started[win.sensor]:.2f} s, no wake-up reported"
                   for f in uavs if win.sensor in f.wake_items_started]
            checks.append(_upper("wake-up", subject, None, options.wakeup_tolerance_s, "s", "; ".join(["no wake-up command for this window", *ran])))
            continue
        err, k = min(cands)
        used_cmd.add(k)
        c = commands[k]
        checks.append(_upper("wake-up", subject, err, options.wakeup_tolerance_s, "s", f"uav {c.uav} sent it at t = {c.t_s:.2f} s"))

    # data per sensor from UAV 1's flown path, the plan's discretisation.
    centres = np.array([s.estimate_m for s in plan.sensors], dtype=float).reshape(-1, 2)
    rate_args = radio_rate_args(sc)
    u1 = flown_pts[0]
    for j, s in enumerate(plan.sensors):
        slots = [w for win in windows if win.sensor == s.id for w in range(win.first_slot, win.last_slot + 1)]
        if slots:
            d = worst_case_distance_m(u1[slots], centres[j], s.uncertainty_radius_m)
            bits = float(tau * rate_bps(d, **rate_args).sum())
        else:
            bits = 0.0
        checks.append(
            _lower("data", f"sensor {s.id}", bits, sc.sensors.min_data_bits, "bit", f"{len(slots)} slots; planned {s.data_bits:.4g} bit")
        )

    # CRLB at the flown POPs.
    for j, s in enumerate(plan.sensors):
        if s.pop is None or s.crlb_m2 is None:
            continue
        at_pop = np.stack([f.position_at(s.pop.t_s) for f in uavs])  # (N, 2)
        crlb = float(
            worst_case_crlb_m2(
                at_pop,
                centres[j],
                radius_m=s.uncertainty_radius_m,
                height_diff_m=sc.uavs.altitude_m - sc.sensors.height_m,
                range_noise_std_m=sc.positioning.range_noise_std_m,
            )
        )
        off = float(np.linalg.norm(at_pop - s.pop.positions_m, axis=1).max())
        checks.append(
            _upper(
                "positioning",
                f"sensor {s.id}",
                crlb,
                s.crlb_m2 * (1.0 + options.crlb_margin),
                "m^2",
                f"planned {s.crlb_m2:.4g} m^2 at t = {s.pop.t_s:g} s; UAVs up to {off:.2f} m off their POPs",
            )
        )

    # the fence: every flown segment against the site and every no-fly zone, and what the
    # vehicles reported of it.
    checks += fence_checks(plan, uavs)
    return checks


# --- the fence ----------------------------------------------------------------------------

#: A breach the vehicle reported without naming its polygon goes to the polygons the track was
#: breaching, or within this of breaching (m), within _FENCE_REPORT_S of the report.
_FENCE_NEAR_M = 1.0
_FENCE_REPORT_S = 1.0


def _signed_clearance_m(pts: np.ndarray, poly: FencePolygon) -> np.ndarray:
    """Signed distance of points to a fence polygon: + on the allowed side, - breaching."""
    signed = distance_to_polygon_m(pts, np.asarray(poly.vertices_m, float))  # + outside, - inside
    return -signed if poly.inclusion else signed


def track_clearance_m(xy_m: np.ndarray, poly: FencePolygon) -> tuple[np.ndarray, np.ndarray]:
    """Per flown segment (consecutive samples; one sample: a segment of no length), the clearance
    from a fence polygon (S,): from an exclusion polygon, the segment's distance to it, and where
    the segment enters it, 0 or minus the depth of its deeper end inside; from an inclusion
    polygon, the segment's distance to its edge while inside, else minus how far its outer end is
    outside. Also, per sample, the signed distance (K,): + clear, - breaching."""
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    a, b = (xy[:-1], xy[1:]) if len(xy) > 1 else (xy, xy)
    signed = _signed_clearance_m(xy, poly)
    sa, sb = (signed[:-1], signed[1:]) if len(xy) > 1 else (signed, signed)
    worst_end = np.minimum(sa, sb)
    # Both ends on the allowed side: the segment is as clear as its distance to the edges (0 if
    # it crosses one); else as deep as its deeper end.
    seg = np.where(worst_end > 0.0, segment_edge_distance_m(a, b, np.asarray(poly.vertices_m, float)), np.minimum(worst_end, 0.0))
    return seg, signed


def _polygons_of_report(f: FlownUav, r: FenceReport, polys: Sequence[FencePolygon]) -> list[int]:
    """The polygons of the plan's fence a reported breach stands for (see the module doc)."""
    if r.polygon is not None:
        return [r.polygon]
    near = (f.t_s >= r.t_s - _FENCE_REPORT_S) & (f.t_s <= r.t_s + _FENCE_REPORT_S)
    pts = np.vstack([f.position_at(r.t_s).reshape(1, 2), f.xy_m[near]])
    out = []
    for k, p in enumerate(polys):
        if float(_signed_clearance_m(pts, p).min()) <= _FENCE_NEAR_M:
            out.append(k)
    return out


def fence_checks(plan: Plan, flown: Sequence[FlownUav]) -> list[Check]:
    """The fence rows (module doc): one per polygon of the plan's fence, site first, and one for
    breaches reported on no polygon of it. The site's row is there whether or not the plan has
    no-fly zones."""
    sc = plan.scenario
    polys = fence_polygons(sc)
    margins = [sc.area.fence_margin_m] + [float(z.margin_m or 0.0) for z in sc.nofly_zones()]
    reports: dict[int, list[str]] = {}
    stray: list[str] = []
    for f in flown:
        for r in f.fence_breaches:
            said = f"uav {f.id} reported a breach at t = {r.t_s:.2f} s" + (f" ({r.detail})" if r.detail else "")
            ks = _polygons_of_report(f, r, polys)
            for k in ks:
                if 0 <= k < len(polys):
                    reports.setdefault(k, []).append(said)
                else:
                    stray.append(f"{said}: polygon {k}, not in the plan's fence of {len(polys)}")
            if not ks:
                stray.append(said)
    checks = []
    for k, (poly, margin) in enumerate(zip(polys, margins)):
        best: tuple[float, int, float] | None = None  # clearance, uav, time
        per_uav = []
        for f in flown:
            ok = np.all(np.isfinite(f.xy_m), axis=1) & np.isfinite(f.t_s)
            xy, t = f.xy_m[ok], f.t_s[ok]
            if not len(xy):
                continue
            seg, signed = track_clearance_m(xy, poly)
            j = int(np.argmin(seg))
            # the segment's nearer end: its time (the samples are 0.1 s apart, or the log's rate)
            at = float(t[j] if len(t) == 1 or signed[j] <= signed[j + 1] else t[j + 1])
            per_uav.append(f"{f.id}: {float(seg[j]):.2f}")
            if best is None or float(seg[j]) < best[0]:
                best = (float(seg[j]), f.id, at)
        subject = poly.name if poly.inclusion else f"zone {poly.name!r}"
        notes = []
        if best is not None:
            where = "inside it" if poly.inclusion else "outside it"
            if best[0] < 0.0:
                where = f"{'outside' if poly.inclusion else 'inside'} it by {-best[0]:.2f} m"
            notes.append(f"uav {best[1]} at t = {best[2]:.1f} s, {where}; least per uav (m) {', '.join(per_uav)}")
        said = reports.get(k, [])
        notes += said[:3] + ([f"{len(said) - 3} more breach reports"] if len(said) > 3 else [])
        check = _lower("fence", subject, None if best is None else best[0], margin, "m", "; ".join(notes))
        checks.append(replace(check, passed=False) if said else check)
    if stray:
        checks.append(_upper("fence", "vehicle fence", float(len(stray)), 0.0, "breach", "; ".join(stray[:3])))
    return checks


def failed(checks: Sequence[Check]) -> list[Check]:
    return [c for c in checks if not c.passed]


@dataclass(frozen=True, kw_only=True)
class PlanFrame:
    """`mission.geo.LocalFrame` at the plan's home behind this module's `Frame` (scalar and
    whole-track conversions)."""

    lat0_deg: float
    lon0_deg: float

    @classmethod
    def of(cls, plan: Plan) -> PlanFrame:
        home = plan.scenario.area.home
        return cls(lat0_deg=float(home.lat_deg), lon0_deg=float(home.lon_deg))

    def _frame(self) -> Any:
        from mission.geo import LocalFrame

        return LocalFrame(lat0_deg=self.lat0_deg, lon0_deg=self.lon0_deg)

    def to_local_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        xy = self._frame().to_local([lat_deg, lon_deg])
        return float(xy[0]), float(xy[1])

    def to_local_m_array(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        ll = np.stack([np.asarray(lat_deg, float), np.asarray(lon_deg, float)], axis=-1)
        return np.asarray(self._frame().to_local(ll), dtype=float).reshape(-1, 2)
