"""mission.export.thinning: leg model, predicted times from items, hover detection, thinning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.export.thinning import (
    LOITER_RESOLUTION_S,
    Leg,
    ThinnedPath,
    Tolerances,
    hover_runs,
    leg_duration_s,
    predict_times,
    thin_path,
)
from mission.geo import LocalFrame, deg_to_e7_array
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_MISSION,
    MissionItem,
)
from mission.scenario import default_scenario

FRAME = LocalFrame.at(default_scenario().area.home)


def _nav(seq: int, command: int, xy: tuple[float, float] | None, *, p1: float = 0.0) -> MissionItem:
    lat, lon = (0, 0) if xy is None else (int(v) for v in deg_to_e7_array(FRAME.to_wgs84(np.array(xy))))
    return MissionItem(seq=seq, command=command, param1=p1, x=lat, y=lon, z=100.0)


def _speed(seq: int, v: float) -> MissionItem:
    return MissionItem(seq=seq, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=v, param3=-1.0)


def test_leg_duration_is_length_over_speed() -> None:
    assert leg_duration_s(Leg(length_m=300.0, speed_mps=12.0)) == pytest.approx(25.0)
    assert leg_duration_s(Leg(length_m=0.0, speed_mps=math.nan)) == 0.0  # a zero leg needs no speed


def test_predict_times_by_hand() -> None:
    items = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, z=584.0),
        _nav(1, MAV_CMD_NAV_TAKEOFF, None),
        _nav(2, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0)),  # mission start, t = 0
        _speed(3, 10.0),
        _nav(4, MAV_CMD_NAV_WAYPOINT, (0.0, 100.0)),  # 100 m at 10 m/s: t = 10
        _speed(5, 20.0),
        _nav(6, MAV_CMD_NAV_LOITER_TIME, (300.0, 100.0), p1=5.0),  # 300 m at 20: 25, leaves at 30
        MissionItem(seq=7, command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE, frame=MAV_FRAME_MISSION, param1=1.0, param2=4.0),
        _speed(8, -1.0),  # "no change": speed stays 20
        _nav(9, MAV_CMD_NAV_WAYPOINT, (300.0, 0.0)),  # 100 m at 20: 35
        _nav(10, MAV_CMD_NAV_LAND, (300.0, 0.0)),
    ]
    t = predict_times(items)
    assert t.start_index == 2
    assert np.isnan(t.arrival_s[:2]).all()
    # Geodesic lengths of local-frame legs differ from the local ones by < 1e-8 relative and
    # rounding to 1e-7 deg moves points by < 6 mm: 1 ms at 10 m/s.
    expected_arrival = [0, 0, 10, 10, 25, 30, 30, 35, 35]
    assert t.arrival_s[2:] == pytest.approx(expected_arrival, abs=1e-3)
    assert t.depart_s[6] == pytest.approx(30.0, abs=1e-3)  # the loiter holds 5 s
    assert t.arrival_s[7] == pytest.approx(30.0, abs=1e-3)  # the wake-up fires when the loiter ends
    assert t.speed_mps[9] == 20.0


def test_predict_times_without_a_speed_is_nan_unless_a_default_is_given() -> None:
    items = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, z=584.0),
        _nav(1, MAV_CMD_NAV_TAKEOFF, None),
        _nav(2, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0)),
        _nav(3, MAV_CMD_NAV_WAYPOINT, (50.0, 0.0)),
    ]
    assert math.isnan(predict_times(items).arrival_s[3])
    assert predict_times(items, default_speed_mps=5.0).arrival_s[3] == pytest.approx(10.0, abs=1e-3)


def test_leg_model_is_replaceable() -> None:
    # The leg-model hook: a model that adds 2 s per leg shifts every later arrival by 2 s per leg.
    items = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, z=584.0),
        _nav(1, MAV_CMD_NAV_TAKEOFF, None),
        _nav(2, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0)),
        _speed(3, 10.0),
        _nav(4, MAV_CMD_NAV_WAYPOINT, (100.0, 0.0)),
        _nav(5, MAV_CMD_NAV_WAYPOINT, (200.0, 0.0)),
    ]
    seen: list[Leg] = []

    def slow(leg: Leg) -> float:
        seen.append(leg)
        return leg_duration_s(leg) + 2.0

    t = predict_times(items, leg_model=slow)
    assert t.arrival_s[5] == pytest.approx(24.0, abs=1e-3)
    assert [round(leg.length_m) for leg in seen] == [100, 100]
    assert seen[-1].stops_at_end and not seen[0].stops_at_end


def test_hover_runs_detects_and_splits() -> None:
    # 10 m/s east for 3 slots, still for 4 (boundaries 3..7, with 2 cm of drift), east again.
    x = np.array([0, 10, 20, 30, 30.01, 30.02, 30.01, 30.0, 40, 50, 60], dtype=float)
    pts = np.column_stack([x, np.zeros_like(x)])
    assert hover_runs(pts, 1.0, set(), radius_m=0.5) == {3: (7, 3)}
    # A forced boundary inside the hover splits it; both parts keep the first anchor.
    assert hover_runs(pts, 1.0, {5}, radius_m=0.5) == {3: (5, 3), 5: (7, 3)}
    # Creeping at 0.15 m/s cannot be commanded (below ArduCopter's minimum waypoint speed): it
    # becomes holds as long as the creep stays within the radius (3 x 0.15 m), one slot's leg
    # apart (holds never touch, so the vehicle never jumps between two anchors).
    creep = np.column_stack([np.arange(11) * 0.15, np.zeros(11)])
    assert hover_runs(creep, 1.0, set(), radius_m=0.5) == {0: (3, 0), 4: (7, 4), 8: (10, 8)}
    # Stretched towards whole seconds over the slow tails: at 0.1 s slots, still at x = 1 m over
    # boundaries 20..33 (1.3 s, a 1 s hold would leave 0.3 s late), approached and left at
    # 0.5 m/s. Seven more slots within 0.5 m of the anchor make it exactly 2 s.
    xs = np.r_[np.arange(20) * 0.05, [1.0] * 14, 1.0 + np.arange(1, 21) * 0.05]
    pts = np.column_stack([xs, np.zeros_like(xs)])
    ((start, (end, anchor)),) = hover_runs(pts, 0.1, set(), radius_m=0.5).items()
    assert anchor == 20 and start <= 20 and end >= 33
    assert round((end - start) * 0.1, 9) == 2.0
    assert np.abs(xs[start : end + 1] - 1.0).max() <= 0.5
    # Shorter than half the loiter resolution (whole seconds) is no hover: 4 slots of 0.1 s.
    short = np.column_stack([np.r_[0.0, 1.0, 2.0, 2.0, 2.0, 2.0, 2.0, 3.0], np.zeros(8)])
    assert hover_runs(short, 0.1, set(), radius_m=0.5) == {}
    assert hover_runs(short, 0.2, set(), radius_m=0.5) == {2: (6, 2)}


def _check(points: np.ndarray, times: np.ndarray, path: ThinnedPath, tol: Tolerances) -> None:
    """Independent of thin_path's own bookkeeping: every planned point within tol of the flown
    polyline, and passed (along the leg, at the leg's speed) within tol of its time."""
    verts = path.vertices
    for a, b in zip(verts[:-1], verts[1:]):
        seg = points[a.depart_index + 1 : b.index + 1]
        d = b.position_m - a.position_m
        length = float(np.linalg.norm(d))
        if length == 0:
            assert np.linalg.norm(seg - a.position_m, axis=1).max(initial=0) <= tol.position_m + 1e-9
            continue
        e = d / length
        s = np.clip((seg - a.position_m) @ e, 0, length)
        dist = np.linalg.norm(seg - a.position_m - s[:, None] * e, axis=1)
        t_pred = a.depart_s + s / length * (b.arrival_s - a.depart_s)
        assert dist.max() <= tol.position_m + 1e-9
        assert np.abs(t_pred - times[a.depart_index + 1 : b.index + 1]).max() <= tol.time_s + 1e-9
    # Where the vehicle is at every planned time: the kept points' arrivals and departures,
    # straight and at constant speed between them (the whole flown path, not one leg's view).
    t_k = np.array([t for v in verts for t in (v.arrival_s, v.depart_s)])
    p_k = np.array([v.position_m for v in verts for _ in (0, 1)])
    flown = np.column_stack([np.interp(times, t_k, p_k[:, 0]), np.interp(times, t_k, p_k[:, 1])])
    assert np.linalg.norm(flown - points, axis=1).max() <= tol.sync_m + 1e-9


def test_straight_constant_speed_collapses_to_one_leg() -> None:
    t = np.arange(101.0)
    pts = np.column_stack([t * 10.0, np.zeros_like(t)])
    path = thin_path(pts, pts, t, set(), speed_cap_mps=30.0)
    assert [v.index for v in path.vertices] == [0, 100]
    assert path.vertices[1].speed_mps == 10.0
    assert path.vertices[1].arrival_s == pytest.approx(100.0)


def test_forced_points_are_kept_and_speed_is_not_repeated() -> None:
    t = np.arange(21.0)
    pts = np.column_stack([t * 10.0, np.zeros_like(t)])
    path = thin_path(pts, pts, t, {5, 12}, speed_cap_mps=30.0)
    assert [v.index for v in path.vertices] == [0, 5, 12, 20]
    assert [v.speed_mps for v in path.vertices] == [None, 10.0, None, None]  # one DO_CHANGE_SPEED


def test_timing_tolerance_binds_on_a_straight_line_with_changing_speed() -> None:
    # Straight line, speed ramping 5 -> 25 m/s: any single leg is within 1 m of the path, but
    # a constant speed would pass the middle seconds early. The time tolerance must split it.
    t = np.arange(41.0)
    v = 5.0 + 20.0 * t / 40.0
    x = np.r_[0.0, np.cumsum((v[1:] + v[:-1]) / 2)]
    pts = np.column_stack([x, np.zeros_like(x)])
    tol = Tolerances()
    path = thin_path(pts, pts, t, set(), speed_cap_mps=30.0, tolerances=tol)
    assert len(path.vertices) > 3
    _check(pts, t, path, tol)
    # Only with neither the time nor the place-at-the-time bound does one leg do.
    loose = thin_path(pts, pts, t, set(), speed_cap_mps=30.0, tolerances=Tolerances(position_m=1.0, time_s=100.0, sync_m=math.inf))
    assert [v.index for v in loose.vertices] == [0, 40]


def test_sync_tolerance_binds_where_time_alone_would_not() -> None:
    # The same ramp at 5 -> 25 m/s: 0.25 s is up to 6 m along the track, so the time tolerance
    # alone lets the flown position stray metres from the planned one at its planned time (what
    # range and separation see). sync_m = 1 m keeps every point within 1 m at its time.
    t = np.arange(41.0)
    v = 5.0 + 20.0 * t / 40.0
    x = np.r_[0.0, np.cumsum((v[1:] + v[:-1]) / 2)]
    pts = np.column_stack([x, np.zeros_like(x)])
    time_only = Tolerances(sync_m=math.inf)
    loose = thin_path(pts, pts, t, set(), speed_cap_mps=30.0, tolerances=time_only)
    assert loose.max_sync_error_m > 2.0  # metres off at the planned time, within 0.25 s
    _check(pts, t, loose, time_only)
    tol = Tolerances()
    path = thin_path(pts, pts, t, set(), speed_cap_mps=30.0, tolerances=tol)
    assert path.max_sync_error_m <= 1.0 and path.over_tolerance == 0
    assert len(path.vertices) > len(loose.vertices)
    _check(pts, t, path, tol)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "tol",
    [
        Tolerances(),
        Tolerances(position_m=0.2, time_s=0.05),
        Tolerances(position_m=3.0, time_s=1.0),
        Tolerances(position_m=0.2, time_s=0.05, sync_m=0.2),
        Tolerances(position_m=3.0, time_s=1.0, sync_m=3.0),
    ],
)
def test_random_smooth_paths_stay_within_tolerance(seed: int, tol: Tolerances) -> None:
    rng = np.random.default_rng(seed)
    n = 120
    t = np.arange(n + 1) * 1.0
    heading = np.cumsum(rng.normal(0, 0.08, n))
    speed = np.clip(15 + np.cumsum(rng.normal(0, 0.8, n)), 0.0, 30.0)
    speed[40:50] = 0.0  # a hover
    steps = np.column_stack([np.cos(heading), np.sin(heading)]) * speed[:, None]
    pts = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
    path = thin_path(pts, pts, t, {25, 70}, speed_cap_mps=30.0, tolerances=tol)
    assert path.over_tolerance == 0
    assert path.max_position_error_m <= tol.position_m + 1e-9
    assert path.max_time_error_s <= tol.time_s + 1e-9
    assert path.max_sync_error_m <= tol.sync_m + 1e-9
    _check(pts, t, path, tol)
    kept = {v.index for v in path.vertices}
    assert {0, 25, 70, n} <= kept
    hovers = [v for v in path.vertices if v.is_hover]
    assert hovers and all(v.hold_s % LOITER_RESOLUTION_S == 0 for v in hovers)
    assert all(abs(v.depart_s - t[v.depart_index]) <= tol.time_s + 1e-9 for v in path.vertices)
    unthinned = thin_path(pts, pts, t, {25, 70}, speed_cap_mps=30.0, tolerances=tol, thin=False)
    assert len(path.vertices) < len(unthinned.vertices)


def test_speeds_respect_the_cap_and_the_minimum() -> None:
    t = np.arange(11.0)
    pts = np.column_stack([t * 29.999, np.zeros_like(t)])
    path = thin_path(pts, pts, t, set(range(11)), speed_cap_mps=30.0)
    speeds = [v.speed_mps for v in path.vertices if v.speed_mps is not None]
    assert speeds and max(speeds) <= 30.0 and min(speeds) >= 0.2
