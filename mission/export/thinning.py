"""Waypoint thinning, and the arrival times a mission's items promise.

A plan has one point a slot; flying one waypoint a slot makes a copter crawl (docs/design.md,
What a real copter does), so consecutive legs are merged while every planned point stays within
`Tolerances.position_m` of the flown path, is passed within `Tolerances.time_s` of its planned
time, and is within `Tolerances.sync_m` of where the vehicle is at its planned time. Forced
points (POPs, window starts, the ends, hover starts) are always kept.

The last is the one the plan's constraints between UAVs need: range to UAV 1 and separation
hold at every slot *instant*, so what counts is the distance between the planned point and the
flown position at the same time. The first two alone allow far more: 0.25 s along the track is
7.5 m at 30 m/s, and the paper plan's range check failed by that (an auxiliary 3-4 m off its
planned point while UAV 1 stopped at it). The scenario's tracking margin (2.5 m inside range and
separation) budgets sync_m = 1 m per UAV, 2 m for a pair.

Timing model: MAVLink has no timed waypoint. A leg is flown at the last DO_CHANGE_SPEED ground
speed, so it takes `leg_duration_s(leg)`, which is length / speed here. That function is the one
place the leg model lives: an ArduCopter-like model (acceleration, jerk, slowing for the next
leg) replaces it without touching the rest. The thinning's check of points *inside* a leg
assumes constant speed along the leg.

Shapes: planned points `points_m` (W + 1, 2) at slot boundaries w = 0..W, times `times_s` (W + 1,).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass

import numpy as np

from mission.export.copter_legs import CopterLeg, CopterLegs, fly_leg
from mission.geo import geodesic_distance_m
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MissionItem,
)

#: Slots slower than this are hovering. ArduCopter ignores a waypoint speed below its minimum
#: (AC_WPNav WPNAV_WP_SPEED_MIN: 0.1 to 1 m/s depending on the version), so slower creeping
#: cannot be commanded anyway; hovering is commanded as NAV_LOITER_TIME.
HOVER_SPEED_MPS = 0.2
#: Slowest DO_CHANGE_SPEED the exporter writes (above every ArduCopter's minimum but the oldest).
MIN_COMMAND_SPEED_MPS = 0.2
#: ArduPilot stores NAV_LOITER_TIME's time as a uint16 of whole seconds (AP_Mission), so a hold
#: is a whole number of seconds.
LOITER_RESOLUTION_S = 1.0
#: DO_CHANGE_SPEED resolution. 1 cm/s moves an arrival by less than 1 ms on a 100 m leg, and a
#: value with two decimals survives the 8-decimal .waypoints format exactly.
SPEED_RESOLUTION_MPS = 0.01
#: Keep the current speed for a leg only if it ends within this fraction of the time tolerance.
REUSE_SPEED_FRACTION = 0.2
#: Legs shorter than this take no time (a loiter followed by a waypoint at the same place).
ZERO_LEG_M = 1e-6


@dataclass(frozen=True, kw_only=True)
class Tolerances:
    """How far thinning may move the flown path from the planned points."""

    position_m: float = 1.0  # distance of every planned point from the flown path
    time_s: float = 0.25  # |predicted - planned| time at every planned point
    # distance of every planned point from the flown position at its planned time (m); inf: none
    sync_m: float = 1.0
    # a tracked mission only (the time-keeper's): its target's velocity at every kept point, the
    # chord through the point's neighbours, off the plan's own velocity there by at most this
    # (m/s; mission.export.target.off_tangent_knots); inf: none
    tangent_mps: float = 0.5

    def __post_init__(self) -> None:
        if not (self.position_m >= 0 and self.time_s >= 0 and self.sync_m >= 0 and self.tangent_mps > 0):
            raise ValueError("tolerances must be >= 0")


@dataclass(frozen=True, kw_only=True)
class Leg:
    """One straight leg as the leg model sees it. Context fields are for models that need them
    (an ArduCopter-like one slows before a sharp turn or a stop)."""

    length_m: float
    speed_mps: float
    stops_at_end: bool = False  # a loiter or the landing follows
    turn_at_end_rad: float = 0.0  # heading change onto the next leg, 0 when unknown


def leg_duration_s(leg: Leg) -> float:
    """Time to fly `leg`: constant commanded ground speed, instantaneous speed changes."""
    if leg.length_m <= ZERO_LEG_M:
        return 0.0
    return leg.length_m / leg.speed_mps


LegModel = Callable[[Leg], float]
DistanceModel = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


# --- the thinned path ---------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Vertex:
    """A kept point. The vehicle arrives at `position_m` when the plan is at boundary `index` and
    leaves when the plan is at `depart_index` (later than `index` for a hover, then
    `hold_s` > 0). `speed_mps` is a new commanded speed for the leg into this vertex, None to
    keep the current one. `arrival_s` / `depart_s` are the predicted times."""

    index: int
    depart_index: int
    position_m: np.ndarray
    hold_s: float
    speed_mps: float | None
    arrival_s: float
    depart_s: float

    @property
    def is_hover(self) -> bool:
        return self.hold_s > 0


@dataclass(frozen=True, kw_only=True)
class ThinnedPath:
    vertices: tuple[Vertex, ...]
    max_position_error_m: float  # largest distance of a planned point from the flown path
    max_time_error_s: float  # largest |predicted - planned| time over all planned points
    over_tolerance: int  # legs and holds kept although over tolerance (no valid choice existed); 0 normally
    # largest distance of a planned point from the predicted position at its planned time
    max_sync_error_m: float = 0.0


def hover_runs(points_m: np.ndarray, slot_s: float, forced: Collection[int], radius_m: float) -> dict[int, tuple[int, int]]:
    """Hovering stretches: {start boundary a: (end boundary b, anchor boundary)}.

    A run is a maximal sequence of slots slower than HOVER_SPEED_MPS staying within radius_m of
    its first point (the anchor), at least half a loiter resolution long (shorter ones are plain
    waypoints). ArduPilot holds whole seconds, so a run is then stretched by up to a second at
    either end, over points still within radius_m of the anchor (the slow tail of the approach
    and of the departure), to make its length the nearest to a whole number of seconds.
    Runs are split at forced boundaries, so a POP or a window start inside a hover falls on the
    start or end of a loiter; every part keeps the anchor of the whole run, so the vehicle does
    not move between parts."""
    n = points_m.shape[0]
    step = np.linalg.norm(np.diff(points_m, axis=0), axis=1)  # (W,), step[w - 1] is slot w
    slow = step < HOVER_SPEED_MPS * slot_s
    min_slots = max(1, math.ceil(0.5 * LOITER_RESOLUTION_S / slot_s - 1e-9))
    reach = int(round(LOITER_RESOLUTION_S / slot_s))  # at most a second of stretching
    runs: dict[int, tuple[int, int]] = {}
    prev_end = -1  # runs never touch: between two of them the vehicle flies a leg
    a = 0
    while a < n - 1:
        if not slow[a]:
            a += 1
            continue
        anchor = points_m[a]
        b = a
        while b < n - 1 and slow[b] and np.linalg.norm(points_m[b + 1] - anchor) <= radius_m:
            b += 1
        if b - a >= min_slots:
            near = np.linalg.norm(points_m - anchor, axis=1) <= radius_m
            lo = a
            while lo - 1 > prev_end and a - (lo - 1) <= reach and near[lo - 1]:
                lo -= 1
            hi = b
            while hi + 1 <= n - 1 and (hi + 1) - b <= reach and near[hi + 1]:
                hi += 1
            # The stretch closest to whole seconds; of equals, the least stretched.
            best = min(
                ((x, y) for x in range(lo, a + 1) for y in range(b, hi + 1)),
                key=lambda xy: (_off_whole_seconds((xy[1] - xy[0]) * slot_s), (a - xy[0]) + (xy[1] - b)),
            )
            start, end = best
            cuts = [start] + sorted(k for k in forced if start < k < end) + [end]
            for c0, c1 in zip(cuts[:-1], cuts[1:]):
                runs[c0] = (c1, a)
            prev_end = end
            a = end + 1
            continue
        a = max(b, a + 1)
    return runs


def _off_whole_seconds(duration_s: float) -> float:
    """How far a hold of duration_s is from ArduPilot's whole seconds (rounded to 1e-9 s)."""
    q = duration_s / LOITER_RESOLUTION_S
    return round(abs(q - round(q)) * LOITER_RESOLUTION_S, 9)


def _quantise_speed(v: float, cap_mps: float) -> float:
    v = min(max(v, MIN_COMMAND_SPEED_MPS), cap_mps)
    return round(round(v / SPEED_RESOLUTION_MPS) * SPEED_RESOLUTION_MPS, 8)


def _leg_errors(
    start: np.ndarray,
    depart_s: float,
    end: np.ndarray,
    speed_mps: float,
    pts: np.ndarray,
    t_pts: np.ndarray,
    stops_at_end: bool,
) -> tuple[float, float, float, float]:
    """(largest distance of pts from the leg, largest along-track timing error, arrival time,
    largest distance of pts from the vehicle at their planned times)."""
    d = end - start
    length = float(math.hypot(d[0], d[1]))
    duration = leg_duration_s(Leg(length_m=length, speed_mps=speed_mps, stops_at_end=stops_at_end))
    arrival = depart_s + duration
    if pts.shape[0] == 0:
        return 0.0, 0.0, arrival, 0.0
    rel = pts - start
    if length <= ZERO_LEG_M:
        dist2 = np.einsum("ij,ij->i", rel, rel)
        t_err = np.abs(arrival - t_pts)
        sync2 = dist2
    else:
        e = d / length
        s = np.minimum(np.maximum(rel @ e, 0.0), length)
        off = rel - s[:, None] * e
        dist2 = np.einsum("ij,ij->i", off, off)
        t_err = np.abs(depart_s + duration * (s / length) - t_pts)
        # Where the vehicle is at each planned time: along the leg at its speed; past the end
        # (an early arrival) it goes on the same way, unless it stops there.
        along = np.maximum((t_pts - depart_s) * (length / duration), 0.0)
        if stops_at_end:
            along = np.minimum(along, length)
        gap = rel - along[:, None] * e
        sync2 = np.einsum("ij,ij->i", gap, gap)
    return math.sqrt(float(dist2.max())), float(t_err.max()), arrival, math.sqrt(float(sync2.max()))


def thin_path(
    points_m: np.ndarray,
    wire_points_m: np.ndarray,
    times_s: np.ndarray,
    forced: Collection[int],
    *,
    speed_cap_mps: float,
    tolerances: Tolerances = Tolerances(),
    thin: bool = True,
) -> ThinnedPath:
    """Choose the kept points of one UAV's path and the commanded speed of every leg.

    points_m: planned points (W + 1, 2); wire_points_m: the same after the round trip through
    MAVLink's 1e-7 degree lat/lon, the positions the vehicle will really be given (legs are built
    from these, errors measured against the planned ones). forced: boundaries that must be kept
    (0 and W always are). thin=False keeps every point (one waypoint a slot), for comparison.

    Greedy: from the current vertex, extend the leg to the farthest boundary (not past a forced
    one or a hover start) at which every planned point in between is within tolerance, with the
    current speed (no DO_CHANGE_SPEED; only if the leg then ends within REUSE_SPEED_FRACTION of
    the time tolerance) or else a new one chosen so the leg ends on time. Times
    are tracked with the quantised speeds and whole-second holds, so errors cannot pile up
    unnoticed: a late vertex is caught up on the next leg."""
    points_m = np.asarray(points_m, dtype=float)
    wire = np.asarray(wire_points_m, dtype=float)
    times_s = np.asarray(times_s, dtype=float)
    last = points_m.shape[0] - 1
    slot_s = float(times_s[1] - times_s[0]) if last > 0 else 1.0
    forced_set = {int(k) for k in forced if 0 <= int(k) <= last} | {0, last}
    runs = hover_runs(points_m, slot_s, forced_set, radius_m=min(0.5, tolerances.position_m / 2))
    stops = sorted(forced_set | set(runs))  # a leg ends at every forced point and hover start
    pos_tol, time_tol, sync_tol = tolerances.position_m, tolerances.time_s, tolerances.sync_m
    max_pos = 0.0
    max_time = 0.0
    max_sync = 0.0
    overruns = 0

    def target(j: int) -> np.ndarray:
        # Where the vehicle is sent for boundary j: a hover part's (whole run's) anchor, or j itself.
        return wire[runs[j][1]] if j in runs else wire[j]

    def make_vertex(index: int, speed: float | None, arrival: float) -> Vertex:
        nonlocal max_pos, max_time, max_sync, overruns
        position = target(index)
        if index not in runs:
            return Vertex(index=index, depart_index=index, position_m=position, hold_s=0.0,
                          speed_mps=speed, arrival_s=arrival, depart_s=arrival)
        end = runs[index][0]
        # Leave on the planned time: the hold absorbs an early or late arrival, in whole seconds.
        hold = max(LOITER_RESOLUTION_S, round((times_s[end] - arrival) / LOITER_RESOLUTION_S) * LOITER_RESOLUTION_S)
        depart = arrival + hold
        hover_off = float(np.linalg.norm(points_m[index : end + 1] - position, axis=1).max())
        max_pos = max(max_pos, hover_off)
        max_sync = max(max_sync, hover_off)  # held at the anchor from arrival to departure
        late = abs(depart - times_s[end])
        max_time = max(max_time, late)
        if late > time_tol:  # a hold that whole seconds cannot match (a part of a split hover)
            overruns += 1
        return Vertex(index=index, depart_index=end, position_m=position, hold_s=float(hold),
                      speed_mps=speed, arrival_s=arrival, depart_s=depart)

    # Vertex 0 is the mission start: the vehicle is there, at altitude, at t = times_s[0].
    vertices = [make_vertex(0, None, float(times_s[0]))]
    current_speed: float | None = None
    stop_iter = iter(stops)
    next_stop = next(stop_iter)
    while vertices[-1].depart_index < last:
        v0 = vertices[-1]
        dep = v0.depart_index
        if dep in runs and dep != v0.index:
            # A hover split at a forced point: the next part starts where this one ends, at the
            # same anchor (runs that are not parts of one hover never touch).
            vertices.append(make_vertex(dep, None, v0.depart_s))
            continue
        while next_stop <= dep:
            next_stop = next(stop_iter)
        best: tuple[int, float, float | None, float, float, float, float] | None = None
        for j in range(dep + 1, next_stop + 1):
            end = target(j)
            pts, t_pts = points_m[dep + 1 : j + 1], times_s[dep + 1 : j + 1]
            length = math.hypot(float(end[0] - v0.position_m[0]), float(end[1] - v0.position_m[1]))
            stops_at_end = j in runs or j == last
            # (speed to fly at, the DO_CHANGE_SPEED value or None for none)
            candidates: list[tuple[float, float | None]] = []
            if current_speed is not None or length <= ZERO_LEG_M:
                # A zero leg takes no time at any speed and needs no speed command.
                candidates.append((current_speed if current_speed is not None else math.nan, None))
            if length > ZERO_LEG_M:
                available = float(times_s[j] - v0.depart_s)
                exact = _quantise_speed(length / available if available > 0 else math.inf, speed_cap_mps)
                if exact != current_speed:
                    candidates.append((exact, exact))
            found = None
            for speed, change in candidates:
                dist, dt, arrival, sync = _leg_errors(v0.position_m, v0.depart_s, end, speed, pts, t_pts, stops_at_end)
                # Keeping the current speed saves a DO_CHANGE_SPEED (not a waypoint: those are
                # what slow a copter) only if the leg still ends nearly on time, so the
                # tolerance is left for merging legs rather than spent on drift.
                late = abs(arrival - times_s[j]) if change is None and length > ZERO_LEG_M else 0.0
                if dist <= pos_tol and dt <= time_tol and sync <= sync_tol and late <= REUSE_SPEED_FRACTION * time_tol:
                    found = (j, speed, change, arrival, dist, dt, sync)
                    break
            if found is None:
                if best is None:
                    # Not even the next point fits (a plan faster than the speed cap, or holds
                    # that whole seconds cannot match): take it, ending as close to on time as
                    # the cap allows, and count it.
                    speed, change = candidates[-1]
                    dist, dt, arrival, sync = _leg_errors(v0.position_m, v0.depart_s, end, speed, pts, t_pts, stops_at_end)
                    best = (j, speed, change, arrival, dist, dt, sync)
                    overruns += 1
                break
            best = found
            if not thin:
                break
        assert best is not None  # the loop runs at least once: dep < next_stop
        j, _speed, change, arrival, dist, dt, sync = best
        max_pos, max_time, max_sync = max(max_pos, dist), max(max_time, dt), max(max_sync, sync)
        if change is not None:
            current_speed = change
        vertices.append(make_vertex(j, change, arrival))
    return ThinnedPath(
        vertices=tuple(vertices),
        max_position_error_m=max_pos,
        max_time_error_s=max_time,
        over_tolerance=overruns,
        max_sync_error_m=max_sync,
    )


# --- predicted times from the items alone -------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class MissionTimes:
    """When each item of a mission takes effect, s from mission start, NaN before it.

    Mission start (t = 0) is the arrival at the first navigation item after NAV_TAKEOFF, where
    every UAV is at altitude at its launch point. NAV items: arrival and departure (arrival plus
    the hold of a loiter or waypoint). Other items act when the vehicle leaves the preceding
    NAV item (ArduPilot runs DO commands once the previous NAV command is complete): both times
    are that moment. `speed_mps` is the commanded speed in force on arrival."""

    arrival_s: np.ndarray  # (n_items,)
    depart_s: np.ndarray  # (n_items,)
    speed_mps: np.ndarray  # (n_items,)
    start_index: int


def predict_times(
    items: Sequence[MissionItem],
    *,
    leg_model: LegModel = leg_duration_s,
    distance_m: DistanceModel = geodesic_distance_m,
    default_speed_mps: float = math.nan,
    copter: CopterLegs | None = None,
) -> MissionTimes:
    """Predict every item's time from the items alone: leg length (WGS84 geodesic between the
    items' lat/lon unless `distance_m` says otherwise) over the commanded ground speed.

    default_speed_mps is the vehicle's speed before any DO_CHANGE_SPEED (WPNAV_SPEED); NaN, the
    default, makes such legs NaN, which a mission from this exporter never has.

    copter: time the legs with ArduCopter's law instead (mission.export.copter_legs: ramps,
    the look-ahead to the next leg, starting from rest after every stop: a loiter, a waypoint
    hold, the landing); leg_model is then not used."""
    n = len(items)
    arrival = np.full(n, math.nan)
    depart = np.full(n, math.nan)
    speeds = np.full(n, math.nan)
    start = _start_index(items)
    if start is None:
        return MissionTimes(arrival_s=arrival, depart_s=depart, speed_mps=speeds, start_index=n)
    nav = [i for i in range(start, n) if items[i].is_nav and not (items[i].x == 0 and items[i].y == 0)]
    # Leg lengths in one vectorised call; an item at lat/lon 0, 0 means "here" and adds no leg.
    lat = np.array([items[i].x for i in nav], dtype=float) / 1e7
    lon = np.array([items[i].y for i in nav], dtype=float) / 1e7
    legs = distance_m(lat[:-1], lon[:-1], lat[1:], lon[1:]) if len(nav) > 1 else np.zeros(0)
    leg_of = {i: float(legs[k - 1]) for k, i in enumerate(nav) if k > 0}
    nav_positions = {i: k for k, i in enumerate(nav)}

    if copter is not None:
        return _predict_copter(items, start, nav, leg_of, lat, lon, nav_positions, copter, float(default_speed_mps))
    speed = float(default_speed_mps)
    t = 0.0
    for i in range(start, n):
        it = items[i]
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            if it.param2 > 0:  # ArduPilot: -1 (or 0) keeps the current speed
                speed = float(it.param2)
            arrival[i] = depart[i] = t
        elif it.is_nav:
            length = leg_of.get(i, 0.0)
            stops = it.command == MAV_CMD_NAV_LOITER_TIME or _next_nav_is_stop(items, i)
            turn = _turn_rad(lat, lon, nav_positions.get(i))
            dur = 0.0 if i == start else leg_model(Leg(length_m=length, speed_mps=speed, stops_at_end=stops, turn_at_end_rad=turn))
            arrival[i] = t + dur
            hold = float(it.param1) if it.command in (MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT) else 0.0
            depart[i] = arrival[i] + max(hold, 0.0)
            t = float(depart[i])
        else:
            arrival[i] = depart[i] = t
        speeds[i] = speed
    return MissionTimes(arrival_s=arrival, depart_s=depart, speed_mps=speeds, start_index=start)


def _predict_copter(
    items: Sequence[MissionItem],
    start: int,
    nav: list[int],
    leg_of: dict[int, float],
    lat: np.ndarray,
    lon: np.ndarray,
    nav_positions: dict[int, int],
    copter: CopterLegs,
    default_speed_mps: float,
) -> MissionTimes:
    """predict_times with the copter law: the legs in flight order, each flown from the copter's
    state at its start with the legs after it up to the next stop ahead."""
    n = len(items)
    arrival = np.full(n, math.nan)
    depart = np.full(n, math.nan)
    speeds = np.full(n, math.nan)
    # The speed in force on every nav item's leg, and whether the copter stops at its end.
    speed = default_speed_mps
    in_force: dict[int, float] = {}
    for i in range(start, n):
        it = items[i]
        if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
            speed = float(it.param2)
        in_force[i] = speed
    hold_of = {i: (float(items[i].param1) if items[i].command in (MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT) else 0.0) for i in nav}
    stops = {i: items[i].command == MAV_CMD_NAV_LOITER_TIME or hold_of[i] > 0 or _next_nav_is_stop(items, i) for i in nav}
    legs = {
        i: CopterLeg(length_m=leg_of.get(i, 0.0), speed_mps=in_force[i], stop_at_end=stops[i],
                     turn_rad=0.0 if stops[i] else _turn_rad(lat, lon, nav_positions.get(i)))
        for i in nav
    }
    copter.reset()
    v = 0.0
    t = 0.0
    for i in range(start, n):
        it = items[i]
        if i in legs:
            if i == start:
                dur = 0.0
            else:
                k = nav.index(i)
                ahead: list[CopterLeg] = []
                if not stops[i]:
                    for j in nav[k + 1 :]:
                        ahead.append(legs[j])
                        if stops[j]:
                            break
                dur, v = fly_leg(copter, v, legs[i], ahead)
            arrival[i] = t + dur
            depart[i] = arrival[i] + max(hold_of[i], 0.0)
            t = float(depart[i])
            if stops[i] or i == start:
                copter.reset()
                v = 0.0
        else:
            arrival[i] = depart[i] = t
        speeds[i] = in_force[i]
    return MissionTimes(arrival_s=arrival, depart_s=depart, speed_mps=speeds, start_index=start)


def _start_index(items: Sequence[MissionItem]) -> int | None:
    """Index of the mission-start item: the first NAV item after NAV_TAKEOFF (or after home)."""
    takeoff = next((i for i, it in enumerate(items) if it.command == MAV_CMD_NAV_TAKEOFF), 0)
    return next((i for i in range(takeoff + 1, len(items)) if items[i].is_nav), None)


def _next_nav_is_stop(items: Sequence[MissionItem], i: int) -> bool:
    nxt = next((items[k] for k in range(i + 1, len(items)) if items[k].is_nav), None)
    return nxt is None or nxt.command == MAV_CMD_NAV_LAND


def _turn_rad(lat: np.ndarray, lon: np.ndarray, k: int | None) -> float:
    """Heading change at nav point k (flat approximation, for leg models that want it)."""
    if k is None or k == 0 or k + 1 >= lat.size:
        return 0.0
    c = math.cos(math.radians(float(lat[k])))
    a = math.atan2(float(lat[k] - lat[k - 1]), float(lon[k] - lon[k - 1]) * c)
    b = math.atan2(float(lat[k + 1] - lat[k]), float(lon[k + 1] - lon[k]) * c)
    return abs((b - a + math.pi) % (2 * math.pi) - math.pi)
