"""mission.optimise.holds: the time warp that puts holds at the POPs, and the window merge."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.errors import InfeasibleError
from mission.optimise.holds import ramp_duration_s, scurve_fraction, warp_for_holds
from mission.plan import Plan, SensorPlan, UavPlan
from mission.plan import schedule_runs
from mission.planner import COPTER_MIN_WINDOW_SLOTS, merge_short_windows
from mission.scenario import default_scenario

W = 120
SPEED = 5.0


def parallel_paths() -> np.ndarray:
    """Three UAVs flying east side by side at 5 m/s (auxiliaries 20 m north and south), from
    rest to rest at 1 m/s^2 as plans do."""
    mid = np.arange(W) + 0.5
    x = np.concatenate([[0.0], np.cumsum(np.minimum(SPEED, np.minimum(mid, W - mid)))])
    return np.stack([np.column_stack([x, np.full(W + 1, dy)]) for dy in (0.0, 20.0, -20.0)])


def test_ramp_and_scurve_by_hand() -> None:
    # dv = 8 at a = 2.5, j = 1: beyond the knee a^2 / j = 6.25, so dv / a + a / j = 5.7 s, jerk 2.5 s
    assert ramp_duration_s(8.0, 2.5, 1.0) == pytest.approx((5.7, 2.5))
    # dv = 4 below the knee: two jerk phases of sqrt(dv / j) = 2 s
    assert ramp_duration_s(4.0, 2.5, 1.0) == pytest.approx((4.0, 2.0))
    t = np.linspace(0.0, 5.7, 58)
    f = scurve_fraction(t, 5.7, 2.5)
    assert f[0] == 0.0 and f[-1] == pytest.approx(1.0) and np.all(np.diff(f) >= 0)
    assert scurve_fraction(np.array([2.85]), 5.7, 2.5)[0] == pytest.approx(0.5)  # symmetric
    # In the jerk phase the speed is j t^2 / 2: at 1 s, 0.5 of the 8 m/s change's 8 -> 1/16.
    assert scurve_fraction(np.array([1.0]), 5.7, 2.5)[0] == pytest.approx(0.5 / 8.0)


def test_holds_keep_the_geometry_and_stop_every_uav_at_its_pop() -> None:
    pos = parallel_paths()
    sched = np.array([1] * 60 + [2] * 60)
    warp = warp_for_holds(pos, sched, np.array([70, 30]), slot_s=1.0, hold_s=2.0, max_speed_mps=10.0, accel_mps2=2.5, jerk_mps3=1.0)
    new = warp.positions_m
    assert new.shape == pos.shape
    assert np.allclose(new[:, 0], pos[:, 0]) and np.allclose(new[:, -1], pos[:, -1])
    # In the caller's order; each hold ends on a whole slot and the POPs stay in order.
    p70, p30 = (int(x) for x in warp.pop_slots)
    assert p30 < p70
    for old, now in ((30, p30), (70, p70)):
        for w in range(now - 2, now + 1):  # at rest over the 2 s before the POP moment
            assert np.allclose(new[:, w], pos[:, old], atol=1e-9)
    # One warp for all: the formation (20 m apart) is the planned one at every boundary, and the
    # path is the same line (same length, never backwards).
    assert np.allclose(new[1] - new[0], [0.0, 20.0]) and np.allclose(new[2] - new[0], [0.0, -20.0])
    step = np.diff(new[0, :, 0])
    assert np.all(step >= -1e-9) and step.sum() == pytest.approx(pos[0, -1, 0])
    # Within the speed limit, and speed changes within the ramps' acceleration (0.9 of 2.5, plus
    # what the slot sampling of an S-curve adds).
    assert warp.max_speed_mps <= 10.0 + 1e-9 and warp.max_speed_mps > SPEED  # time was won back
    assert np.abs(np.diff(step)).max() <= 2.5 + 1e-9
    # The schedule is warped with the paths: one window per sensor, every slot served.
    assert [(m, b - a + 1) for m, a, b in schedule_runs(warp.sensor_per_slot)][0][0] == 1
    assert len(schedule_runs(warp.sensor_per_slot)) == 2 and (warp.sensor_per_slot > 0).all()


def test_holds_that_cannot_be_won_back_name_the_limit() -> None:
    pos = parallel_paths()
    with pytest.raises(InfeasibleError, match=r"POP holds: .*uavs.max_speed_mps"):
        warp_for_holds(pos, np.ones(W, int), np.array([20, 50, 80]), slot_s=1.0, hold_s=10.0, max_speed_mps=5.5, accel_mps2=2.5, jerk_mps3=1.0)


def test_no_pop_or_no_hold_changes_nothing() -> None:
    pos = parallel_paths()
    warp = warp_for_holds(pos, np.ones(W, int), np.array([0, W]), slot_s=1.0, hold_s=2.0, max_speed_mps=10.0, accel_mps2=2.5, jerk_mps3=1.0)
    assert np.array_equal(warp.positions_m, pos) and warp.hold_s == 0.0


def test_short_windows_are_merged_into_a_neighbour() -> None:
    sc = default_scenario().with_values(time={"slots": 30}, sensors={"positions_m": [[50.0, 0.0], [250.0, 0.0]], "min_data_bits": 1e6})
    t = np.arange(31, dtype=float)
    path = np.column_stack([10.0 * t, np.zeros(31)])
    uav = UavPlan(id=1, role="collector", positions_m=path, altitude_m=100.0, energy_j=0.0, max_speed_mps=10.0)
    sched = np.array([1] * 14 + [2] + [1] * 2 + [2] * 13)  # two single/double-slot interleaves
    sensors = tuple(
        SensorPlan(id=j + 1, estimate_m=np.array(c), uncertainty_radius_m=10.0, data_bits=0.0, data_bits_relaxed=0.0)
        for j, c in enumerate(sc.sensor_positions_m().tolist())
    )
    plan = Plan(scenario=sc, uavs=(uav,), sensor_per_slot=sched, sensors=sensors, summary={"min_data_bits": 0.0})
    merged = merge_short_windows(plan, COPTER_MIN_WINDOW_SLOTS)
    windows = schedule_runs(np.asarray(merged.sensor_per_slot))
    assert [m for m, _a, _b in windows] == [1, 2]
    assert all(b - a + 1 >= COPTER_MIN_WINDOW_SLOTS for _m, a, b in windows)
    # The boundary lands where the rates cross (the sensors at x = 50 and 250 m, UAV 1 at 10 m/s:
    # nearer to sensor 2 from x = 150 m, boundary 15), give or take the slots moved.
    assert abs(windows[0][2] + 1 - 15) <= 2
    assert min(s.data_bits for s in merged.sensors) == pytest.approx(merged.summary["min_data_bits"])
    assert math.isfinite(merged.summary["min_data_bits"]) and merged.summary["min_data_bits"] >= 1e6


def curve_paths() -> np.ndarray:
    """One UAV at 6 m/s: 180 m east, a half circle of radius 40 m, 180 m back west (from and to
    rest at 1 m/s^2); the middle of the first straight is its POP."""
    r, v = 40.0, 6.0
    length = 180.0 + math.pi * r + 180.0
    w = int(math.ceil(length / v)) + 12
    mid = np.arange(w) + 0.5
    s = np.concatenate([[0.0], np.cumsum(np.minimum(v, np.minimum(mid, w - mid)))])
    s *= length / s[-1]

    def at(d: float) -> tuple[float, float]:
        if d <= 180.0:
            return d, 0.0
        if d <= 180.0 + math.pi * r:
            a = (d - 180.0) / r
            return 180.0 + r * math.sin(a), r - r * math.cos(a)
        return 180.0 - (d - 180.0 - math.pi * r), 2 * r

    return np.array([[at(float(d)) for d in s]])


def test_a_curve_is_flown_no_faster_than_the_curve_law_allows() -> None:
    pos = curve_paths()
    w = pos.shape[1] - 1
    slow_mps = 4.0  # a made-up law: 4 m/s on any curve tighter than 100 m, else anything
    law = lambda r: np.where(r < 100.0, slow_mps, 99.0)  # noqa: E731
    plain = warp_for_holds(pos, np.ones(w, int), np.array([15]), slot_s=1.0, hold_s=2.0, max_speed_mps=20.0, accel_mps2=2.5, jerk_mps3=1.0)
    curved = warp_for_holds(pos, np.ones(w, int), np.array([15]), slot_s=1.0, hold_s=2.0, max_speed_mps=20.0, accel_mps2=2.5, jerk_mps3=1.0,
                            curve_speed=law)
    for warp in (plain, curved):  # same geometry: every point still on the path, in order
        assert np.allclose(warp.positions_m[:, 0], pos[:, 0]) and np.allclose(warp.positions_m[:, -1], pos[:, -1])
    # Where the path is on the half circle (x beyond 180 m, y strictly between its ends) the
    # curve-aware warp keeps the speed at the law's 4 m/s; the plain one flies it faster.
    def on_arc_speeds(p: np.ndarray) -> np.ndarray:
        step = np.linalg.norm(np.diff(p[0], axis=0), axis=1)
        a, b = p[0, :-1], p[0, 1:]
        inside = (a[:, 0] > 185.0) & (b[:, 0] > 185.0) & (a[:, 1] > 5.0) & (b[:, 1] < 75.0)
        return step[inside]
    assert on_arc_speeds(plain.positions_m).min() >= slow_mps + 1.0
    arc = on_arc_speeds(curved.positions_m)
    assert arc.size > 10 and arc.max() <= slow_mps + 1e-6
    # ...and wins the time back on the straights: the same mission period, faster elsewhere.
    assert curved.max_speed_mps > plain.max_speed_mps


def test_radii_by_hand() -> None:
    from mission.optimise.holds import radii_m

    th = np.linspace(0.0, math.pi, 21)
    circle = np.column_stack([25.0 * np.cos(th), 25.0 * np.sin(th)])[None]
    r = radii_m(circle, 2)
    assert np.allclose(r[0, 2:-2], 25.0) and np.isinf(r[0, :2]).all()
    line = np.column_stack([np.arange(10.0), np.zeros(10)])[None]
    assert np.isinf(radii_m(line, 2)).all()
