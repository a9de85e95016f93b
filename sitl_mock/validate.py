"""Flight logs + plan -> one pass/fail Check per limit (the table of docs/replay.md). Pure functions.

Time is mission time: seconds from each vehicle's own mission start (the replay starts them at
one moment), so UAV logs from separate processes line up. Positions are in the plan's local
frame (x east, y north of the scenario's home), converted from the logged WGS84 lat/lon with the
planner's geodesy, not taken from the vehicle's own local frame (each vehicle's home is its own
launch point).

The checks, and what each measures (name, subject, value, limit):

- timing      per UAV: largest |arrival - planned| over its kept waypoints (an arrival at a hold
              up to hold_early_s early counts as on time), and per POP: the
              largest over the UAVs of how far in time each was from being at its POP (within
              match_radius_m) at the POP time: 0 when it was there (passing, or holding). A mission item is tied to the plan's slot boundary it sits on
              (`match_waypoints`); an item that sits on none fails the check (the mission is not
              the plan's). Limit: `timing_tolerance_s` (1 s).
- speed       per UAV: largest horizontal ground speed between mission start and arrival at
              the landing point. Limit V_max.
- energy      per UAV: propulsion energy the vehicle integrated over the same span (the mission
              period the planner budgets; take-off and the final descent are reported in the
              detail only). Limit E_max.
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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from mission.items import MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT, MissionItem
from mission.models import radio_rate_args, rate_bps, track_at_m, worst_case_crlb_m2, worst_case_distance_m
from mission.plan import Plan, WakeWindow
from mission.geo import LocalFrame
from sitl_mock.flight import EV_ARRIVED, EV_ITEM_REACHED, EV_LAND_START, EV_MISSION_START, EV_RELAY, EV_SCRIPT_MESSAGE, Frame
from sitl_mock.log import FlightLog

#: Distances this close count as equal when tying an item to a boundary: above the wire rounding
#: (about 1 cm), below the 0.2 m a slot that the exporter does not call hovering moves.
_TIE_M = 0.05

_POSITIONAL = (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND)


@dataclass(frozen=True, kw_only=True)
class Check:
    """One limit checked: `value` measured against `limit` (an upper limit unless `lower`)."""

    name: str  # "timing", "speed", "energy", "range", "separation", "wake-up", "data", "positioning"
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
class FlownUav:
    """One UAV's flight in the plan's frame and mission time (0 = its mission start).

    t_s (K,), xy_m (K, 2), speed_mps (K,), energy_j (K,); arrivals: seq -> arrival time;
    end_s: arrival at the landing point (None if never reached). From a flight log, the track
    holds the samples and the exact vertices (mission start, arrivals, departures: see
    `flown_from_log`)."""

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

    def position_at(self, t_s: np.ndarray | float) -> np.ndarray:
        """Interpolated positions at times t_s, shape (..., 2)."""
        return track_at_m(t_s, self.t_s, self.xy_m)

    def energy_at(self, t_s: float) -> float:
        return float(np.interp(t_s, self.t_s, self.energy_j))


def wake_sensor(kind: str, params: tuple[float, ...]) -> int | None:
    """The sensor a wake-up event addresses: DO_SEND_SCRIPT_MESSAGE id (param1) is the sensor
    number; DO_SET_RELAY instance (param1) is sensor - 1 when its setting (param2) is "on"."""
    if kind == EV_SCRIPT_MESSAGE and params:
        return int(round(params[0]))
    if kind == EV_RELAY and len(params) >= 2 and params[1] >= 0.5:
        return int(round(params[0])) + 1
    return None


def flown_from_log(log: FlightLog, *, uav_id: int, frame: Frame, start_s: float | None = None) -> FlownUav:
    """A flight log in mission time and the plan's frame (`frame` is the plan's local frame).

    start_s: the simulated instant of the common mission start (t = 0), when the logs share a
    time base; by default the vehicle's own mission start (then its start delay is invisible)."""
    if log.mission_start_s is None:
        raise ValueError(f"uav {uav_id}: the flight log has no mission start")
    own_start = log.mission_start_s
    start = own_start if start_s is None else start_s
    t, xy, speed, energy = _track(log, frame, own_start)
    mission = log.mission_at(start)
    arrivals: dict[int, float] = {}
    for e in log.events:
        if e.kind == EV_ARRIVED and e.seq is not None and e.t_s >= own_start and e.seq not in arrivals:
            arrivals[e.seq] = e.t_s - start
    wakes = []
    for e in log.events:
        sensor = wake_sensor(e.kind, e.params)
        if sensor is not None and e.t_s >= own_start:
            wakes.append(WakeCommand(sensor=sensor, t_s=e.t_s - start, uav=uav_id))
    end_s = None
    land = [it.seq for it in mission if it.command == MAV_CMD_NAV_LAND]
    if land and land[0] in arrivals:
        end_s = arrivals[land[0]]
    else:
        starts = [e.t_s - start for e in log.events if e.kind == EV_LAND_START and e.t_s >= own_start]
        end_s = starts[0] if starts else None
    return FlownUav(
        id=uav_id,
        t_s=t - start,
        xy_m=xy,
        speed_mps=speed,
        energy_j=energy,
        mission=mission,
        arrivals=arrivals,
        wake_commands=tuple(wakes),
        end_s=end_s,
        total_energy_j=float(log.energy_j[-1]) if log.energy_j.size else float("nan"),
    )


def _to_plan_m(frame: Frame, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    many = getattr(frame, "to_local_m_array", None)  # vectorised when the frame has it
    if many is not None:
        return np.asarray(many(lat_deg, lon_deg), dtype=float).reshape(-1, 2)
    return np.array([frame.to_local_m(float(a), float(b)) for a, b in zip(lat_deg, lon_deg)], dtype=float).reshape(-1, 2)


#: Events at which the vehicle is at a corner of its path, logged at their exact instant.
_VERTICES = (EV_MISSION_START, EV_ARRIVED, EV_ITEM_REACHED)


def _track(log: FlightLog, frame: Frame, own_start: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The flown track in the plan's frame: (t_s (K,), xy_m (K, 2), speed (K,), energy (K,)).

    The samples (every 0.1 s of simulated time, on the vehicle's tick grid, not the plan's
    slots) plus the vertices: mission start, every arrival and departure, at their exact
    times and places from the log's events. Interpolating samples alone cuts the corners where
    the plan changes speed or stops at a slot boundary: a stop from 20 m/s between two samples
    0.1 s apart reads up to 20 x 0.1 / 4 = 0.5 m off, on the boundary that range and
    separation check. With the vertices the track is exact where speeds step (no acceleration
    limit) and off by a t^2 / 8 between samples under a bounded one. Speed and energy at a
    vertex are interpolated from the samples (they bound the speed check and the energy)."""
    xy = _to_plan_m(frame, log.lat_deg, log.lon_deg)
    ev = [e for e in log.events if e.kind in _VERTICES and e.t_s >= own_start]
    if not ev or log.t_s.size == 0:
        return log.t_s, xy, log.speed_mps, log.energy_j
    # Event positions are in the vehicle's own frame (its home); the same geodesy as the
    # vehicle's (sitl_mock.frame.local_frame) takes them to WGS84, then to the plan's frame.
    own = LocalFrame(lat0_deg=log.home_lat_deg, lon0_deg=log.home_lon_deg)
    ll = np.asarray(own.to_wgs84(np.array([[e.x_m, e.y_m] for e in ev], dtype=float)), dtype=float).reshape(-1, 2)
    ev_t = np.array([e.t_s for e in ev], dtype=float)
    t = np.concatenate([log.t_s, ev_t])
    order = np.argsort(t, kind="stable")
    merged_xy = np.concatenate([xy, _to_plan_m(frame, ll[:, 0], ll[:, 1])])[order]
    speed = np.concatenate([log.speed_mps, np.interp(ev_t, log.t_s, log.speed_mps)])[order]
    energy = np.concatenate([log.energy_j, np.interp(ev_t, log.t_s, log.energy_j)])[order]
    return t[order], merged_xy, speed, energy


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
        hold = float(it.param1) if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) else 0.0
        hold = hold if math.isfinite(hold) and hold > 0 else 0.0
        pointer = min(match + int(round(min(hold, n * slot_s) / slot_s)), n - 1)
        prev_xy, prev_hold = xy, hold > 0
    return out


# --- the checks ---------------------------------------------------------------------------


def _upper(name: str, subject: str, value: float | None, limit: float, unit: str, detail: str = "", slack: float = 0.0) -> Check:
    ok = value is not None and math.isfinite(value) and value <= limit + slack
    return Check(name=name, subject=subject, value=value, limit=limit, unit=unit, passed=bool(ok), detail=detail)


def _lower(name: str, subject: str, value: float | None, limit: float, unit: str, detail: str = "") -> Check:
    ok = value is not None and math.isfinite(value) and value >= limit
    return Check(name=name, subject=subject, value=value, limit=limit, unit=unit, passed=bool(ok), detail=detail, lower=True)


def validate(
    plan: Plan,
    flown: Sequence[FlownUav],
    *,
    frame: Frame,
    windows: Sequence[WakeWindow] | None = None,
    options: Options = Options(),
) -> list[Check]:
    """Every check of the replay. `flown` has one entry per plan UAV (matched by id); `frame` is
    the plan's local frame (to place mission items); `windows` is the authoritative wake schedule
    (wakeup.csv), the plan's own when None."""
    sc = plan.scenario
    tau = plan.slot_s
    times = plan.times_s()  # (W + 1,)
    by_id = {f.id: f for f in flown}
    missing = [u.id for u in plan.uavs if u.id not in by_id]
    if missing:
        raise ValueError(f"no flight for uav {', '.join(map(str, missing))}")
    uavs = [by_id[u.id] for u in plan.uavs]
    flown_pts = np.stack([f.position_at(times) for f in uavs])  # (N, W + 1, 2)
    checks: list[Check] = []
    windows = list(plan.wake_windows() if windows is None else windows)

    # timing: every kept waypoint; POPs on their own rows.
    boundary_time: dict[int, dict[int, float]] = {}  # uav -> boundary -> arrival error
    for u, f in zip(plan.uavs, uavs):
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
        detail = "; ".join(problems[:3] + ([worst[1]] if worst[1] else []))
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
        checks.append(
            _upper(
                "energy",
                f"uav {u.id}",
                used,
                sc.uavs.energy_budget_j,
                "J",
                f"{note}mission period 0-{end:.1f} s; planned {u.energy_j:.0f} J; whole logged flight {f.total_energy_j:.0f} J",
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
            checks.append(_upper("wake-up", subject, None, options.wakeup_tolerance_s, "s", "no wake-up command for this window"))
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
    return checks


def failed(checks: Sequence[Check]) -> list[Check]:
    return [c for c in checks if not c.passed]
