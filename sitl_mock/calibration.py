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
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT, MissionItem
from mission.plan import Plan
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


# --- the fleet flight: our own missions, three copters at once ---------------------------------

#: The fleet's folder (in the SITL data folder) and its UAVs: the arducopter preset's open-loop
#: waypoint missions (DO_CHANGE_SPEED per leg, NAV_LOITER_TIME holds at the POPs), each with its
#: own uav<N>.parm, flown by three copters; traces in the plan's frame (x east, y north of area.home).
FLEET = "fleet-arducopter"
FLEET_UAVS = (1, 2, 3)


def read_parm(path: Path) -> dict[str, float]:
    """A `NAME VALUE` parameter file (`#` comments) as a dict."""
    out: dict[str, float] = {}
    for line in path.read_text().splitlines():
        fields = line.split("#", 1)[0].split()
        if len(fields) >= 2:
            out[fields[0]] = float(fields[1])
    return out


def fleet_params(folder: Path, uav: int) -> dict[str, float]:
    """The parameters UAV `uav` flew with: stock copter values under its uav<N>.parm."""
    params = {"ANGLE_MAX": 3000.0, "WPNAV_ACCEL": 250.0, "WPNAV_JERK": 1.0}
    params.update(read_parm(folder / FLEET / f"uav{uav}.parm"))
    return params


def fleet_home(folder: Path) -> tuple[float, float]:
    """area.home of the fleet's plan: the origin of its traces."""
    home = Plan.load(folder / FLEET / "plan.json").scenario.area.home
    return float(home.lat_deg), float(home.lon_deg)


def read_fleet_trace(path: Path) -> list[Sample]:
    with path.open(newline="") as f:
        return [Sample(t_s=float(r["t_s"]), x_m=float(r["x_m"]), y_m=float(r["y_m"]), speed_mps=float(r["ground_speed_mps"])) for r in csv.DictReader(f)]


@dataclass(frozen=True, kw_only=True)
class FleetUav:
    """One fleet UAV's mission and ArduCopter's trace of it, beside the mock's flight of it."""

    uav: int
    items: tuple[MissionItem, ...]
    ardu: tuple[Sample, ...]
    mock: tuple[Sample, ...]
    home: tuple[float, float]


def fly_fleet(folder: Path, make_model: Callable[[dict[str, float]], tuple[LegModel, FlightParams]]) -> list[FleetUav]:
    home = fleet_home(folder)
    out: list[FleetUav] = []
    for n in FLEET_UAVS:
        items = read_waypoints(folder / FLEET / f"uav{n}.waypoints")
        leg_model, flight_params = make_model(fleet_params(folder, n))
        mock = fly(items, leg_model, flight_params, home)
        out.append(FleetUav(uav=n, items=tuple(items), ardu=tuple(read_fleet_trace(folder / FLEET / f"uav{n}.trace.csv")), mock=tuple(mock), home=home))
    return out


def fleet_rows(fleet: Sequence[FleetUav]) -> list[Row]:
    """The calibration table's rows of the fleet: flown time and top speed, measured as for FLIGHTS."""
    return [
        Row(mission=f"{FLEET} uav{f.uav}", params=f"uav{f.uav}.parm", ardu=measure(f.ardu, f.items, f.home), mock=measure(f.mock, f.items, f.home))
        for f in fleet
    ]


def _near(samples: Sequence[Sample], x: float, y: float, r_m: float, start: int = 0) -> tuple[int, int]:
    """First sample from `start` within r_m of (x, y), and the first after it outside again."""
    i = next(k for k in range(start, len(samples)) if math.hypot(samples[k].x_m - x, samples[k].y_m - y) <= r_m)
    o = next((k for k in range(i, len(samples)) if math.hypot(samples[k].x_m - x, samples[k].y_m - y) > r_m), len(samples) - 1)
    return i, o


def hold_spans(f: FleetUav) -> list[tuple[float, float, float]]:
    """Every POP hold (NAV_LOITER_TIME, and the zero-length one after it at the same point):
    (seconds the mission holds, ArduCopter's and the mock's time within ARRIVE_M of the point).
    The span includes the last metres in and the first out, the same for both."""
    frame = local_frame(*f.home)
    loiters = [i for i in f.items if i.command == MAV_CMD_NAV_LOITER_TIME]
    out: list[tuple[float, float, float]] = []
    k = 0
    ka = km = 0
    while k < len(loiters):
        first = loiters[k]
        hold = float(first.param1)
        k += 1
        while k < len(loiters) and (loiters[k].lat_deg, loiters[k].lon_deg) == (first.lat_deg, first.lon_deg):
            hold += float(loiters[k].param1)
            k += 1
        x, y = frame.to_local_m(first.lat_deg, first.lon_deg)
        ia, ka = _near(f.ardu, x, y, ARRIVE_M, ka)
        im, km = _near(f.mock, x, y, ARRIVE_M, km)
        out.append((hold, f.ardu[ka].t_s - f.ardu[ia].t_s, f.mock[km].t_s - f.mock[im].t_s))
    return out


def raise_delays(f: FleetUav, min_raise_mps: float = 1.0) -> list[tuple[int, float, float]]:
    """Every pass-through waypoint after which the next leg is commanded faster (by more than
    min_raise_mps than the speed flown through it): (its seq, the time from the closest approach
    to it until the speed is halfway to the new one, ArduCopter's and the mock's)."""
    frame = local_frame(*f.home)
    items = f.items
    out: list[tuple[int, float, float]] = []
    ka = km = 0
    for i, it in enumerate(items):
        if it.command != MAV_CMD_NAV_WAYPOINT or i < 3:
            continue
        speed = next((j for j in items[i + 1 :] if j.command == MAV_CMD_DO_CHANGE_SPEED), None)
        nav = next((j for j in items[i + 1 :] if j.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND)), None)
        if speed is None or nav is None or nav.command != MAV_CMD_NAV_WAYPOINT or speed.seq > nav.seq:
            continue
        x, y = frame.to_local_m(it.lat_deg, it.lon_deg)
        got = []
        for samples, start in ((f.ardu, ka), (f.mock, km)):
            v0, k = _speed_at(samples, x, y, start)
            target = float(speed.param2)
            if target - v0 <= min_raise_mps:
                break
            mid = next((m for m in range(k, len(samples)) if samples[m].speed_mps >= 0.5 * (v0 + target)), len(samples) - 1)
            got.append((samples[mid].t_s - samples[k].t_s, k))
        if len(got) == 2:
            (da, ka), (dm, km) = got
            out.append((it.seq, da, dm))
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
