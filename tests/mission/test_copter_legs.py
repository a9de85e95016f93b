"""mission.export.copter_legs: the pure ArduCopter leg timing (the law sitl_mock flies)."""

import math

import pytest

from mission.export.copter_legs import (
    STOCK_JERK_MPS3,
    CopterLeg,
    CopterLegs,
    braking_speed_mps,
    copter_for,
    fly_legs_s,
    leg_peak_mps,
    speed_for_stop_mps,
    stop_distance_m,
)


def test_stop_distance_by_hand():
    # a = 2.5, j = 1: the knee is a^2 / j = 6.25 m/s. Below it v sqrt(v / j); above v^2/2a + va/2j.
    assert stop_distance_m(4.0, 2.5, 1.0) == pytest.approx(8.0)
    assert stop_distance_m(10.0, 2.5, 1.0) == pytest.approx(20.0 + 12.5)
    assert speed_for_stop_mps(8.0, 2.5, 1.0) == pytest.approx(4.0)
    assert speed_for_stop_mps(32.5, 2.5, 1.0) == pytest.approx(10.0)
    # Rest to rest over 16 m: half (8 m) to speed up, half to stop: 4 m/s.
    assert leg_peak_mps(16.0, 2.5, 1.0) == pytest.approx(4.0)


def test_cruise_adds_length_over_speed():
    # Two rest-to-rest legs at 5 m/s differing by 100 m: the ramps are the same, the longer one
    # cruises 100 m / 5 m/s = 20 s more.
    t200 = fly_legs_s([CopterLeg(length_m=200.0, speed_mps=5.0, stop_at_end=True)])[-1]
    t300 = fly_legs_s([CopterLeg(length_m=300.0, speed_mps=5.0, stop_at_end=True)])[-1]
    # (to 0.1 s: the cruise is skipped over, so where braking starts is resolved to a piece)
    assert t300 - t200 == pytest.approx(20.0, abs=0.1)
    # Slower than cruising all the way (ramps), but by less than the trapezoid's a / j + v / a.
    assert 40.0 < t200 < 40.0 + 5.0 / 2.5 + 2.5


def test_speed_is_capped_by_airframe():
    m = CopterLegs(speed_cap_mps=8.0)
    t1 = fly_legs_s([CopterLeg(length_m=500.0, speed_mps=20.0, stop_at_end=True)], m)[-1]
    t2 = fly_legs_s([CopterLeg(length_m=900.0, speed_mps=20.0, stop_at_end=True)], m)[-1]
    assert t2 - t1 == pytest.approx(400.0 / 8.0, abs=0.1)


def test_dense_short_legs_crawl():
    # 10 m pass-through legs commanded at 10 m/s: each leg's S-curve peaks at 0.95 * leg_peak(10 m)
    # (3.16 m/s, a stop in 5 m), so 200 m take at least 200 / that, far more than 20 s.
    legs = [CopterLeg(length_m=10.0, speed_mps=10.0) for _ in range(19)] + [CopterLeg(length_m=10.0, speed_mps=10.0, stop_at_end=True)]
    peak = 0.95 * leg_peak_mps(10.0, 2.5, 1.0)
    assert peak == pytest.approx(0.95 * (5.0**2 * 1.0) ** (1 / 3))  # v = (d^2 j)^(1/3), d = 5 m
    t = fly_legs_s(legs)
    assert t[-1] >= 200.0 / peak
    assert all(b > a for a, b in zip(t, t[1:]))


def test_same_law_as_the_mock():
    from sitl_mock.arducopter import ArduCopterLegModel

    assert issubclass(ArduCopterLegModel, CopterLegs)


@pytest.mark.parametrize("end_mps", [0.5, 3.0, 8.0])
def test_braking_speed_by_hand(end_mps):
    # From v to e the symmetric S profile covers (v + e) / 2 times its duration: dv / a + a / j
    # with full deceleration, 2 sqrt(dv / j) without. Check the closed form against that.
    a, j = 2.5, 1.0
    for dv in (0.5, 3.0, 6.25, 9.0):
        dur = dv / a + a / j if dv >= a * a / j else 2.0 * (dv / j) ** 0.5
        d = (end_mps + 0.5 * dv) * dur
        assert braking_speed_mps(d, end_mps, a, j, 100.0) == pytest.approx(end_mps + dv, rel=1e-9)
    # Capped at the top speed; no distance, no gain.
    assert braking_speed_mps(1e4, end_mps, a, j, 12.0) == 12.0
    assert braking_speed_mps(0.0, end_mps, a, j, 12.0) == pytest.approx(end_mps)


def test_copter_for_scenario_limits():
    assert copter_for(math.inf) is None  # the paper's UAV: flown as written
    m = copter_for(2.5)
    assert m is not None and m.accel_mps2 == 2.5 and m.jerk_mps3 == STOCK_JERK_MPS3
    assert copter_for(3.0, 2.0).jerk_mps3 == 2.0

