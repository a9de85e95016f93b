"""ArduCopterLegModel against ArduCopter SITL flights (tests/data/ardupilot-sitl): every mission with
its parameter set, flown time within 15% and top speed within 10% of ArduCopter's."""

from __future__ import annotations

from pathlib import Path

import pytest

from mission.export.params import top_speed_mps
from sitl_mock.arducopter import ArduCopterLegModel, braking_speed_mps, leg_peak_mps, speed_for_stop_mps, stop_distance_m
from sitl_mock.calibration import FLIGHTS, calibrate, format_rows
from sitl_mock.flight import FlightParams, LegModel

#: The recorded flights, in the repository (their README says how they were flown).
SITL_DIR = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl"

TIME_TOLERANCE = 0.15
SPEED_TOLERANCE = 0.10


def arducopter(params: dict[str, float]) -> tuple[LegModel, FlightParams]:
    """The model with a parameter set, in ArduCopter's units (centidegrees, cm/s^2)."""
    accel = params["WPNAV_ACCEL"] / 100.0
    jerk = params.get("WPNAV_JERK", 1.0)
    model = ArduCopterLegModel(accel_mps2=accel, jerk_mps3=jerk, speed_cap_mps=top_speed_mps(params["ANGLE_MAX"] / 100.0))
    return model, FlightParams(accel_mps2=accel)


@pytest.fixture(scope="module")
def rows():  # type: ignore[no-untyped-def]
    out = calibrate(SITL_DIR, arducopter)
    print("\n" + format_rows(out))  # the calibration table, with -s
    return out


def test_every_flight_is_calibrated(rows) -> None:  # type: ignore[no-untyped-def]
    assert [(r.mission, r.params) for r in rows] == list(FLIGHTS)


@pytest.mark.parametrize("index", range(len(FLIGHTS)), ids=[f"{m}-{p}" for m, p in FLIGHTS])
def test_flown_time_and_top_speed_match_arducopter(rows, index: int) -> None:  # type: ignore[no-untyped-def]
    r = rows[index]
    assert abs(r.time_ratio - 1.0) <= TIME_TOLERANCE, format_rows([r])
    assert abs(r.speed_ratio - 1.0) <= SPEED_TOLERANCE, format_rows([r])


def test_arducopter_table_matches_the_readme(rows) -> None:  # type: ignore[no-untyped-def]
    """The measurement is the data README's: its flown times and top speeds, from the traces."""
    readme = {
        ("straight", "default-params"): (106.1, 10.34),
        ("straight", "angle45-accel5"): (76.0, 15.24),
        ("dense", "default-params"): (216.9, 2.73),
        ("perslot", "default-params"): (472.0, 5.92),
        ("thinned", "default-params"): (288.0, 10.33),
        ("thinned", "angle45-accel5"): (233.9, 15.24),
    }
    for r in rows:
        t, v = readme[(r.mission, r.params)]
        assert r.ardu.time_s == pytest.approx(t, abs=0.15)
        assert r.ardu.top_speed_mps == pytest.approx(v, abs=0.015)


# --- the fleet: our own missions on three copters --------------------------------------------

FLEET_TIME_TOLERANCE = 0.03


@pytest.fixture(scope="module")
def fleet():  # type: ignore[no-untyped-def]
    from sitl_mock.calibration import fly_fleet

    return fly_fleet(SITL_DIR, arducopter)


def test_fleet_flown_time_matches_arducopter(fleet) -> None:  # type: ignore[no-untyped-def]
    """The preset's waypoint missions, each UAV on its own parameters: within 3% (the law without
    the settle and the raise lag flew them 6-7.5% fast)."""
    from sitl_mock.calibration import fleet_rows

    rows = fleet_rows(fleet)
    assert len(rows) == 3
    for r in rows:
        assert r.ardu.time_s > 250.0  # the whole mission was measured, not a stretch of it
        assert abs(r.time_ratio - 1.0) <= FLEET_TIME_TOLERANCE, format_rows([r])
        assert abs(r.speed_ratio - 1.0) <= SPEED_TOLERANCE, format_rows([r])


def test_fleet_pop_holds_last_as_long_as_on_arducopter(fleet) -> None:  # type: ignore[no-untyped-def]
    """Time within 2 m of each POP, hold included: ArduCopter stands 1.5-2 s longer than the
    NAV_LOITER_TIME seconds; the mock within 0.5 s of it on average, 1.5 s at worst."""
    from sitl_mock.calibration import hold_spans

    spans = [h for f in fleet for h in hold_spans(f)]
    assert len(spans) == 15
    diffs = [m - a for _hold, a, m in spans]
    assert all(a > hold + 3.0 for hold, a, _m in spans)  # ArduCopter: longer than its seconds
    assert abs(sum(diffs) / len(diffs)) <= 0.5, spans
    assert max(abs(d) for d in diffs) <= 1.5, spans


def test_fleet_speed_raises_take_effect_as_late_as_on_arducopter(fleet) -> None:  # type: ignore[no-untyped-def]
    """A faster leg after a pass-through waypoint: halfway to its speed 4.4-5.3 s after the
    waypoint on ArduCopter; the mock within 0.6 s of it on average."""
    from sitl_mock.calibration import raise_delays

    delays = [d for f in fleet for d in raise_delays(f)]
    assert len(delays) >= 10
    diffs = [m - a for _seq, a, m in delays]
    assert abs(sum(diffs) / len(diffs)) <= 0.6, delays


def test_a_raised_speed_waits_for_the_lag_and_a_stop_settles() -> None:
    """By hand: 200 m at 5 m/s, then 400 m at 9 m/s. The copter passes the waypoint at 5 m/s
    and holds it for raise_lag_s; a 5 s NAV_LOITER_TIME at the end lasts 5 s + stop_settle_s."""
    from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT, MissionItem
    from sitl_mock.flight import EV_ARRIVED, EV_ITEM_REACHED, FlightModel
    from sitl_mock.frame import local_frame

    frame = local_frame(-35.0, 149.0)
    seq = iter(range(100))

    def at(x: float, cmd: int = MAV_CMD_NAV_WAYPOINT, p1: float = 0.0) -> MissionItem:
        lat, lon = frame.to_global_deg(x, 0.0)
        return MissionItem(seq=next(seq), frame=3, command=cmd, param1=p1, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=100.0)

    def speed(v: float) -> MissionItem:
        return MissionItem(seq=next(seq), frame=2, command=MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=v)

    items = [at(0.0), speed(5.0), at(0.0), at(200.0), speed(9.0), at(600.0, MAV_CMD_NAV_LOITER_TIME, 5.0), at(700.0)]
    model = ArduCopterLegModel()
    flight = FlightModel(frame=frame, params=FlightParams(), leg_model=model, start_alt_m=100.0)
    flight.load_mission(items)
    flight.start_mission()
    speeds: list[tuple[float, float]] = []
    events = []
    while flight.state.t_s < 150.0 and flight.state.mission_running:
        events += flight.step(0.1)
        speeds.append((flight.state.t_s, flight.state.speed_mps))
    t_wp = next(e.t_s for e in events if e.kind == EV_ARRIVED and e.seq == 3)
    held = [v for t, v in speeds if t_wp + 0.2 <= t <= t_wp + model.raise_lag_s - 0.1]
    assert held and all(v == pytest.approx(5.0, abs=0.05) for v in held)
    assert max(v for t, v in speeds if t_wp + model.raise_lag_s + 6.0 <= t <= t_wp + 30.0) == pytest.approx(9.0, abs=0.05)
    t_in = next(e.t_s for e in events if e.kind == EV_ARRIVED and e.seq == 5)
    t_out = next(e.t_s for e in events if e.kind == EV_ITEM_REACHED and e.seq == 5)
    assert t_out - t_in == pytest.approx(5.0 + model.stop_settle_s, abs=1e-6)


# --- the kinematics, by hand ----------------------------------------------------------------


def test_stop_distance_and_its_inverse() -> None:
    # Below a^2/j = 6.25 m/s the deceleration never reaches 2.5: d = v sqrt(v / j).
    assert stop_distance_m(4.0, 2.5, 1.0) == pytest.approx(8.0)
    # Above: v^2 / 2a + v a / 2j.
    assert stop_distance_m(10.0, 2.5, 1.0) == pytest.approx(20.0 + 12.5)
    for v in (0.5, 4.0, 6.25, 10.0, 15.0):
        assert speed_for_stop_mps(stop_distance_m(v, 2.5, 1.0), 2.5, 1.0) == pytest.approx(v)
    assert leg_peak_mps(16.0, 2.5, 1.0) == pytest.approx(4.0)


def test_braking_speed_to_a_slower_point() -> None:
    assert braking_speed_mps(8.0, 0.0, 2.5, 1.0, 20.0) == pytest.approx(4.0)
    # From 6 to 2 m/s: dv = 4 takes 2 sqrt(4) = 4 s at a mean speed of 4 m/s: 16 m.
    assert braking_speed_mps(16.0, 2.0, 2.5, 1.0, 20.0) == pytest.approx(6.0, abs=1e-6)
    assert braking_speed_mps(1e6, 2.0, 2.5, 1.0, 12.0) == 12.0  # the top binds


def test_speed_cap_holds_whatever_the_mission_asks() -> None:
    from sitl_mock.flight import AlongTrack, LegAhead

    model = ArduCopterLegModel()
    path = [LegAhead(length_m=1000.0, speed_mps=30.0, stop_at_end=True)]
    state = AlongTrack(speed_mps=0.0, accel_mps2=0.0)
    top, t = 0.0, 0.0
    while t < 40.0:
        state = model.advance(state, path, 0.1)
        t += state.duration_s or 0.1
        top = max(top, state.speed_mps)
        assert abs(state.accel_mps2) <= 2.5 + 1e-9
    assert top == pytest.approx(top_speed_mps(30.0), abs=1e-6)


@pytest.mark.parametrize(("params", "rms_limit"), [("default-params", 0.8), ("angle45-accel5", 1.5)])
def test_speed_through_each_corner_matches_arducopter(params: str, rms_limit: float) -> None:
    """thinned's 18 corners (3-93 degree turns): the speed at the closest approach to each, the
    mock's against ArduCopter's. The total time alone let a corner law up to 3.8 m/s too slow
    pass (RMS 1.64 m/s on the stock parameters); the fitted one is 0.58 (most of it the 93 degree
    turn before the landing leg, which SITL takes at 1.6 m/s and the law at 3.7)."""
    from sitl_mock.calibration import corner_speeds

    corners = corner_speeds(SITL_DIR, "thinned", params, arducopter)
    assert len(corners) >= 15 and max(c.turn_deg for c in corners) > 45.0
    err = [c.mock_mps - c.ardu_mps for c in corners]
    rms = (sum(e * e for e in err) / len(err)) ** 0.5
    assert rms <= rms_limit, [(round(c.turn_deg), round(c.ardu_mps, 2), round(c.mock_mps, 2)) for c in corners]
