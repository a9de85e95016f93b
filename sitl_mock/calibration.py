"""The mock against ArduCopter SITL flights (tests/data/ardupilot-sitl: NAME.waypoints missions and
NAME.PARAMS.csv traces at 10 Hz). Pure: reads files, flies FlightModel, no sockets.

Flown time is measured the data README's way on both sides, from sampled 10 Hz positions: the time
between the arrivals (within 2 m horizontally, else the closest approach) at the first waypoint
and at the last point before landing (see `route`). Measuring the mock from its samples too (rather than its
exact arrival events) keeps the two definitions identical.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from mission.export.waypoints import read_waypoints
from mission.items import MAV_CMD_NAV_LAND, MAV_CMD_NAV_WAYPOINT, MissionItem
from sitl_mock.flight import FlightModel, FlightParams, LegModel, _turn_rad
from sitl_mock.frame import local_frame

#: The recorded flights: (mission, parameter set).
FLIGHTS: tuple[tuple[str, str], ...] = (
    ("straight", "default-params"),
    ("straight", "angle45-accel5"),
    ("dense", "default-params"),
    ("perslot", "default-params"),
    ("thinned", "default-params"),
    ("thinned", "angle45-accel5"),
)

#: ArduCopter parameters of each set (the data README): ANGLE_MAX centidegrees, WPNAV_ACCEL cm/s^2.
PARAM_SETS: dict[str, dict[str, float]] = {
    "default-params": {"ANGLE_MAX": 3000.0, "WPNAV_ACCEL": 250.0},
    "angle45-accel5": {"ANGLE_MAX": 4500.0, "WPNAV_ACCEL": 500.0},
}

ARRIVE_M = 2.0
SAMPLE_S = 0.1


@dataclass(frozen=True, kw_only=True)
class Sample:
    t_s: float
    x_m: float
    y_m: float
    speed_mps: float


@dataclass(frozen=True, kw_only=True)
class Flown:
    time_s: float
    top_speed_mps: float


@dataclass(frozen=True, kw_only=True)
class Row:
    mission: str
    params: str
    ardu: Flown
    mock: Flown

    @property
    def time_ratio(self) -> float:
        return self.mock.time_s / self.ardu.time_s

    @property
    def speed_ratio(self) -> float:
        return self.mock.top_speed_mps / self.ardu.top_speed_mps


def route(items: Sequence[MissionItem]) -> list[MissionItem]:
    """The points of the data README's measured span: the first waypoint to the last point flown before
    landing, which is the NAV_LAND's own point when it has one (ArduCopter flies there, then
    descends: thinned's land point is 400 m past its last waypoint, and the data README's 288 s is the
    arrival there)."""
    out: list[MissionItem] = []
    for item in items[1:]:
        if item.command == MAV_CMD_NAV_WAYPOINT:
            out.append(item)
        elif item.command == MAV_CMD_NAV_LAND:
            if item.x != 0 or item.y != 0:
                out.append(item)
            break
    return out


def _arrival_index(samples: Sequence[Sample], x: float, y: float, start: int, stop: int) -> int:
    """First sample in [start, stop) within ARRIVE_M of (x, y), else the closest one."""
    best, best_d = start, math.inf
    for k in range(start, stop):
        d = math.hypot(samples[k].x_m - x, samples[k].y_m - y)
        if d <= ARRIVE_M:
            return k
        if d < best_d:
            best, best_d = k, d
    return best


def measure(samples: Sequence[Sample], items: Sequence[MissionItem], home: tuple[float, float]) -> Flown:
    """Arrivals at every waypoint in mission order, each searched after the previous one (a path
    that comes back near an earlier point is not cut short); a waypoint never come within
    ARRIVE_M of is arrived at its closest approach before the arrival at the next one."""
    frame = local_frame(*home)
    points = [frame.to_local_m(i.lat_deg, i.lon_deg) for i in route(items)]
    n = len(samples)
    arrivals: list[int] = []
    k = 0
    for j, (x, y) in enumerate(points):
        stop = n
        if j + 1 < len(points):
            nx, ny = points[j + 1]
            near_next = next((m for m in range(k, n) if math.hypot(samples[m].x_m - nx, samples[m].y_m - ny) <= ARRIVE_M), n)
            stop = max(near_next, k + 1)
        k = _arrival_index(samples, x, y, k, min(stop, n))
        arrivals.append(k)
    i0, i1 = arrivals[0], arrivals[-1]
    top = max((s.speed_mps for s in samples[i0 : i1 + 1]), default=0.0)
    return Flown(time_s=samples[i1].t_s - samples[i0].t_s, top_speed_mps=top)


def read_trace(path: Path, home: tuple[float, float]) -> list[Sample]:
    frame = local_frame(*home)
    out: list[Sample] = []
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            x, y = frame.to_local_m(float(r["lat_deg"]), float(r["lon_deg"]))
            out.append(Sample(t_s=float(r["t_s"]), x_m=x, y_m=y, speed_mps=float(r["ground_speed_mps"])))
    return out


def fly(items: Sequence[MissionItem], leg_model: LegModel, params: FlightParams, home: tuple[float, float], alt_m: float = 100.0, limit_s: float = 3600.0) -> list[Sample]:
    """Fly the mission from rest at alt_m over home, from the start of AUTO; 10 Hz samples."""
    frame = local_frame(*home)
    model = FlightModel(frame=frame, params=params, leg_model=leg_model, start_alt_m=alt_m)
    model.load_mission(items)
    model.start_mission()
    out: list[Sample] = []
    while True:
        s = model.state
        out.append(Sample(t_s=s.t_s, x_m=s.x_m, y_m=s.y_m, speed_mps=s.speed_mps))
        if not s.mission_running or s.phase != "mission" or s.t_s > limit_s:
            return out
        model.step(SAMPLE_S)


def calibrate(folder: Path, make_model: Callable[[dict[str, float]], tuple[LegModel, FlightParams]]) -> list[Row]:
    """One row per flight of FLIGHTS: ArduCopter's trace against the mock's flight of the same
    mission with `make_model(PARAM_SETS[params])`."""
    rows: list[Row] = []
    for mission, params in FLIGHTS:
        items = read_waypoints(folder / f"{mission}.waypoints")
        home = (items[0].lat_deg, items[0].lon_deg)
        ardu = measure(read_trace(folder / f"{mission}.{params}.csv", home), items, home)
        leg_model, flight_params = make_model(PARAM_SETS[params])
        mock = measure(fly(items, leg_model, flight_params, home), items, home)
        rows.append(Row(mission=mission, params=params, ardu=ardu, mock=mock))
    return rows


@dataclass(frozen=True, kw_only=True)
class Corner:
    """One pass-through waypoint: its turn (degrees) and the speed (m/s) at the closest approach
    to it, ArduCopter's and the mock's."""

    seq: int
    turn_deg: float
    ardu_mps: float
    mock_mps: float


def _speed_at(samples: Sequence[Sample], x: float, y: float, start: int) -> tuple[float, int]:
    k = min(range(start, len(samples)), key=lambda i: math.hypot(samples[i].x_m - x, samples[i].y_m - y))
    return samples[k].speed_mps, k


def corner_speeds(
    folder: Path, mission: str, params: str, make_model: Callable[[dict[str, float]], tuple[LegModel, FlightParams]]
) -> list[Corner]:
    """Every inner waypoint of a mission (not the first, not the last before landing): the speed
    through it, ArduCopter's trace against the mock's flight with make_model(PARAM_SETS[params])."""
    items = read_waypoints(folder / f"{mission}.waypoints")
    home = (items[0].lat_deg, items[0].lon_deg)
    ardu = read_trace(folder / f"{mission}.{params}.csv", home)
    leg_model, flight_params = make_model(PARAM_SETS[params])
    mock = fly(items, leg_model, flight_params, home)
    frame = local_frame(*home)
    pts = [(it.seq, frame.to_local_m(it.lat_deg, it.lon_deg)) for it in route(items)]
    out: list[Corner] = []
    ia = im = 0
    for k in range(1, len(pts) - 1):
        (_s0, a), (seq, b), (_s2, c) = pts[k - 1], pts[k], pts[k + 1]
        turn = math.degrees(_turn_rad((b[0] - a[0], b[1] - a[1]), (c[0] - b[0], c[1] - b[1])))
        va, ia = _speed_at(ardu, b[0], b[1], ia)
        vm, im = _speed_at(mock, b[0], b[1], im)
        out.append(Corner(seq=seq, turn_deg=turn, ardu_mps=va, mock_mps=vm))
    return out


def format_rows(rows: Sequence[Row]) -> str:
    lines = [
        "| mission | params | ArduCopter time | top speed | mock time | top speed | time ratio | speed ratio |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r.mission} | {r.params} | {r.ardu.time_s:.1f} s | {r.ardu.top_speed_mps:.2f} m/s | "
            f"{r.mock.time_s:.1f} s | {r.mock.top_speed_mps:.2f} m/s | {r.time_ratio:.3f} | {r.speed_ratio:.3f} |"
        )
    return "\n".join(lines) + "\n"
