"""The flight model against times and energies derived by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MissionItem,
    deg_to_e7,
)
from mission.models import propulsion_power_w
from mission.scenario import default_scenario
from sitl_mock.flight import (
    EV_ARRIVED,
    EV_ITEM_REACHED,
    EV_LANDED,
    EV_MISSION_COMPLETE,
    EV_RELAY,
    EV_SCRIPT_MESSAGE,
    EV_TAKEOFF_DONE,
    AlongTrack,
    FlightError,
    FlightModel,
    FlightParams,
    LegAhead,
    stop_time_s,
)
from sitl_mock.frame import FlatFrame

FRAME = FlatFrame(lat0_deg=-35.363261, lon0_deg=149.165230)
PROP = default_scenario().propulsion
HOVER_W = 79.86 + 88.63  # P0 + Pi of the scenario's propulsion constants: 168.49 W
TICK = FlightParams().tick_s


def home() -> MissionItem:
    return MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0, x=deg_to_e7(FRAME.lat0_deg), y=deg_to_e7(FRAME.lon0_deg))


def at(x: float, y: float, command: int = MAV_CMD_NAV_WAYPOINT, p1: float = 0.0, alt: float = 100.0) -> MissionItem:
    lat, lon = FRAME.to_global_deg(x, y)
    return MissionItem(seq=-1, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt, param1=p1)


def speed(v: float) -> MissionItem:
    return MissionItem(seq=-1, command=MAV_CMD_DO_CHANGE_SPEED, frame=2, param1=1.0, param2=v, param3=-1.0)


def mission(*body: MissionItem) -> list[MissionItem]:
    items = [home(), MissionItem(seq=-1, command=MAV_CMD_NAV_TAKEOFF, z=100.0), *body]
    return [it.with_seq(i) for i, it in enumerate(items)]


def fly(items: list[MissionItem], seconds: float, *, dt: float = 0.1, model: FlightModel | None = None):
    m = model or FlightModel(frame=FRAME, start_alt_m=100.0)
    m.load_mission(items)
    m.start_mission()
    events = []
    for _ in range(int(round(seconds / dt))):
        events += m.step(dt)
    return m, events


def times(events, kind: str) -> dict[int | None, float]:
    return {e.seq: e.t_s for e in events if e.kind == kind}


def accel_energy_j(v: float, a: float) -> float:
    """Energy of a speed ramp 0 -> v at acceleration a (the same for v -> 0)."""
    return quad(lambda t: float(propulsion_power_w(a * t, PROP)), 0.0, v / a)[0]


def test_hover_power_is_the_scenario_constant() -> None:
    assert float(propulsion_power_w(0.0, PROP)) == pytest.approx(HOVER_W, abs=1e-9)


def test_straight_leg_takes_cruise_plus_v_over_a_and_the_energy_of_its_speed_profile() -> None:
    # 1000 m at 10 m/s with 2.5 m/s^2: 4 s and 20 m to accelerate, the same to stop, 960 m at
    # 10 m/s in between: 100 + 10 / 2.5 = 104 s.
    items = mission(at(0, 0), speed(10.0), at(1000, 0))
    m, ev = fly(items, 110.0)
    arrived = times(ev, EV_ARRIVED)
    assert arrived[4] == pytest.approx(104.0, abs=0.03)
    assert stop_time_s(1000, 10, 2.5) == 104.0
    e_leg = 2 * accel_energy_j(10.0, 2.5) + 96.0 * float(propulsion_power_w(10.0, PROP))
    e_total = e_leg + (110.0 - 104.0) * HOVER_W  # hovering after the last waypoint
    assert m.state.energy_j == pytest.approx(e_total, rel=1e-3)
    assert m.state.x_m == pytest.approx(1000.0, abs=0.02)
    assert m.state.speed_mps == 0.0
    assert not m.state.mission_running


def test_hover_energy_is_168_49_w_times_t() -> None:
    m = FlightModel(frame=FRAME, start_alt_m=100.0)
    m.step(60.0)
    assert m.state.energy_j == pytest.approx(HOVER_W * 60.0, rel=1e-9)
    assert m.state.x_m == 0.0 and m.state.alt_m == 100.0


def test_guided_takeoff_climbs_at_2_5_mps_with_the_climb_term() -> None:
    m = FlightModel(frame=FRAME)
    m.step(5.0)
    assert m.state.energy_j == 0.0  # motors off on the ground
    m.takeoff(100.0)
    ev = []
    for _ in range(500):
        ev += m.step(0.1)
    done = times(ev, EV_TAKEOFF_DONE)[None]
    assert done == pytest.approx(5.0 + 100.0 / 2.5, abs=TICK)
    # 40 s climbing: hover power plus W v_climb = 20 N * 2.5 m/s, then 10 s hovering at the top.
    expected = 40.0 * (HOVER_W + 20.0 * 2.5) + 10.0 * HOVER_W
    assert m.state.energy_j == pytest.approx(expected, rel=1e-3)
    assert m.state.alt_m == 100.0


def test_default_speed_is_wpnav_speed_10_mps() -> None:
    m, ev = fly(mission(at(0, 0), at(500, 0)), 60.0)
    assert times(ev, EV_ARRIVED)[3] == pytest.approx(stop_time_s(500, 10, 2.5), abs=0.03)


def test_pass_through_waypoints_keep_the_speed_even_round_a_corner() -> None:
    # 500 m east then 500 m north: the as-written model does not slow for the turn, so the
    # two legs take as long as one straight 1000 m leg, and the corner is passed at 10 m/s.
    items = mission(at(0, 0), speed(10.0), at(500, 0), at(500, 500))
    m, ev = fly(items, 110.0)
    arrived = times(ev, EV_ARRIVED)
    assert arrived[4] == pytest.approx(4.0 / 2 + 500 / 10, abs=0.03)  # 2 s of the ramp lost
    assert arrived[5] == pytest.approx(104.0, abs=0.03)
    assert m.state.y_m == pytest.approx(500.0, abs=0.02)


def test_a_faster_leg_is_ramped_up_after_the_waypoint() -> None:
    # 500 m at 5 m/s (ramp 2 s, 5 m): at 500 m at t = 1 + 100 = 101 s. DO_CHANGE_SPEED 10 runs
    # there: 2 s and 15 m to reach 10 m/s, 465 m at 10 m/s (46.5 s), 4 s and 20 m to stop:
    # 101 + 2 + 46.5 + 4 = 153.5 s.
    items = mission(at(0, 0), speed(5.0), at(500, 0), speed(10.0), at(1000, 0))
    m, ev = fly(items, 160.0)
    arrived = times(ev, EV_ARRIVED)
    assert arrived[4] == pytest.approx(101.0, abs=0.03)
    assert arrived[6] == pytest.approx(153.5, abs=0.05)


def test_a_slower_leg_is_entered_at_its_speed() -> None:
    # 500 m at 10 m/s, slowing to 5 m/s before the waypoint (2 s over 15 m): at 500 m at
    # t = 4 + 46.5 + 2 = 52.5 s (ramp, cruise, slowing); then 495 m at 5 m/s and 2 s to stop: 153.5 s.
    items = mission(at(0, 0), speed(10.0), at(500, 0), speed(5.0), at(1000, 0))
    speeds = {}
    m = FlightModel(frame=FRAME, start_alt_m=100.0)
    m.load_mission(items)
    m.start_mission()
    ev = []
    for _ in range(1600):
        ev += m.step(0.1)
        speeds[round(m.state.t_s, 1)] = m.state.speed_mps
    arrived = times(ev, EV_ARRIVED)
    assert arrived[4] == pytest.approx(52.5, abs=0.03)
    assert arrived[6] == pytest.approx(153.5, abs=0.05)
    assert speeds[52.6] == pytest.approx(5.0, abs=1e-6)  # entered the slow leg at its speed
    assert speeds[50.0] == pytest.approx(10.0, abs=1e-6)  # the slowing began 2 s before


def test_acceleration_is_a_parameter() -> None:
    model = FlightModel(frame=FRAME, params=FlightParams(accel_mps2=5.0), start_alt_m=100.0)
    _, ev = fly(mission(at(0, 0), speed(10.0), at(1000, 0)), 110.0, model=model)
    assert times(ev, EV_ARRIVED)[4] == pytest.approx(100.0 + 10.0 / 5.0, abs=0.03)


def test_largest_speed_is_the_commanded_one() -> None:
    m = FlightModel(frame=FRAME, start_alt_m=100.0)
    m.load_mission(mission(at(0, 0), speed(45.0), at(2000, 0)))
    m.start_mission()
    top = 0.0
    for _ in range(1000):
        m.step(0.1)
        top = max(top, m.state.speed_mps)
    assert top == pytest.approx(45.0, abs=1e-9)


def test_loiter_time_holds_then_continues() -> None:
    # 100 m at 10 m/s from rest to rest: 14 s; hold 10 s; 100 m more: 14 s.
    items = mission(at(0, 0), speed(10.0), at(100, 0, MAV_CMD_NAV_LOITER_TIME, p1=10.0), at(200, 0))
    m, ev = fly(items, 45.0)
    arrived, reached = times(ev, EV_ARRIVED), times(ev, EV_ITEM_REACHED)
    assert arrived[4] == pytest.approx(14.0, abs=0.03)
    assert reached[4] == pytest.approx(24.0, abs=0.03)
    assert arrived[5] == pytest.approx(38.0, abs=0.05)


def test_waypoint_hold_time_stops_there() -> None:
    items = mission(at(0, 0), speed(10.0), at(100, 0, p1=3.0), at(200, 0))
    _, ev = fly(items, 40.0)
    arrived, reached = times(ev, EV_ARRIVED), times(ev, EV_ITEM_REACHED)
    assert arrived[4] == pytest.approx(14.0, abs=0.03)  # stops: rest-to-rest, not pass-through
    assert reached[4] == pytest.approx(17.0, abs=0.03)


def test_wakeup_commands_fire_at_the_arrival_at_the_preceding_waypoint() -> None:
    script = MissionItem(seq=-1, command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE, frame=2, param1=3.0, param2=0.0, param3=12.0)
    relay = MissionItem(seq=-1, command=MAV_CMD_DO_SET_RELAY, frame=2, param1=2.0, param2=1.0)
    items = mission(at(0, 0), speed(10.0), at(300, 0), script, relay, at(600, 0))
    _, ev = fly(items, 70.0)
    arrived = times(ev, EV_ARRIVED)
    msg = [e for e in ev if e.kind == EV_SCRIPT_MESSAGE]
    rel = [e for e in ev if e.kind == EV_RELAY]
    assert arrived[4] == pytest.approx(32.0, abs=0.03)
    assert len(msg) == 1 and msg[0].t_s == pytest.approx(arrived[4], abs=1e-9)
    assert msg[0].params[:3] == (3.0, 0.0, 12.0) and msg[0].seq == 5
    assert len(rel) == 1 and rel[0].t_s == pytest.approx(arrived[4], abs=1e-9) and rel[0].params == (2.0, 1.0)
    assert msg[0].x_m == pytest.approx(300.0, abs=0.02)


def test_land_descends_1_5_then_0_5_mps_and_completes() -> None:
    # Already over the landing point: 90 m at 1.5 m/s (60 s) then 10 m at 0.5 m/s (20 s).
    items = mission(at(0, 0), at(0, 0, MAV_CMD_NAV_LAND))
    m, ev = fly(items, 100.0)
    landed = times(ev, EV_LANDED)[None]
    assert landed == pytest.approx(80.0, abs=TICK)
    assert times(ev, EV_ITEM_REACHED)[3] == pytest.approx(landed)
    assert EV_MISSION_COMPLETE in {e.kind for e in ev}
    assert m.state.phase == "ground" and m.state.alt_m == 0.0 and not m.state.airborne
    e_at_touchdown = 80.0 * HOVER_W  # descending costs level-flight power, recovers nothing
    assert m.state.energy_j == pytest.approx(e_at_touchdown, rel=1e-3)


def test_item_reached_for_every_nav_item_in_order() -> None:
    items = mission(at(0, 0), speed(20.0), at(200, 0), at(200, 200), at(0, 200), at(0, 0, MAV_CMD_NAV_LAND))
    _, ev = fly(items, 200.0)
    seqs = [e.seq for e in ev if e.kind == EV_ITEM_REACHED]
    assert seqs == [1, 2, 4, 5, 6, 7]
    t = [e.t_s for e in ev if e.kind == EV_ITEM_REACHED]
    assert t == sorted(t)


def test_mission_takeoff_from_the_ground() -> None:
    m = FlightModel(frame=FRAME)
    _, ev = fly(mission(at(0, 0)), 45.0, model=m)
    assert times(ev, EV_ITEM_REACHED)[1] == pytest.approx(40.0, abs=TICK)
    assert m.state.alt_m == 100.0


def test_the_flight_does_not_depend_on_how_time_is_chopped() -> None:
    items = mission(at(0, 0), speed(12.0), at(300, 40), speed(7.0), at(500, -60), at(800, 0, MAV_CMD_NAV_LOITER_TIME, p1=2))
    a, ev_a = fly(items, 120.0, dt=0.1)
    b = FlightModel(frame=FRAME, start_alt_m=100.0)
    b.load_mission(items)
    b.start_mission()
    ev_b = []
    rng = np.random.default_rng(1)
    while b.state.t_s < 120.0 - 1e-6:
        ev_b += b.step(min(float(rng.uniform(0.0, 0.5)), 120.0 - b.state.t_s + 1e-9))
    assert [(e.kind, e.seq) for e in ev_a] == [(e.kind, e.seq) for e in ev_b]
    assert [e.t_s for e in ev_a] == pytest.approx([e.t_s for e in ev_b], abs=1e-9)
    assert a.state.energy_j == pytest.approx(b.state.energy_j, rel=1e-12)


def test_set_current_jumps_and_start_needs_a_mission() -> None:
    m = FlightModel(frame=FRAME, start_alt_m=100.0)
    with pytest.raises(FlightError, match="no mission"):
        m.start_mission()
    items = mission(at(0, 0), speed(10.0), at(1000, 0), at(0, 100))
    m.load_mission(items)
    with pytest.raises(FlightError, match="does not exist"):
        m.set_current(9)
    m.set_current(5)  # skip the 1000 m leg: go straight to (0, 100)
    m.start_mission()
    ev = []
    for _ in range(300):
        ev += m.step(0.1)
    assert 4 not in times(ev, EV_ARRIVED)
    assert times(ev, EV_ARRIVED)[5] == pytest.approx(stop_time_s(100, 10, 2.5), abs=0.03)


def test_the_leg_model_is_replaceable() -> None:
    class Crawl:
        """Ignores the mission: 2 m/s everywhere (stands in for the ArduCopter leg model)."""

        calls = 0
        stop_settle_s = 0.0

        def reset(self) -> None:
            pass

        def advance(self, state: AlongTrack, path, dt_s: float) -> AlongTrack:
            Crawl.calls += 1
            assert isinstance(path[0], LegAhead) and path[-1].stop_at_end
            return AlongTrack(speed_mps=2.0, accel_mps2=0.0)

    m = FlightModel(frame=FRAME, leg_model=Crawl(), start_alt_m=100.0)
    _, ev = fly(mission(at(0, 0), speed(20.0), at(100, 0), at(200, 0)), 120.0, model=m)
    assert times(ev, EV_ARRIVED)[4] == pytest.approx(50.0, abs=0.05)
    assert Crawl.calls > 1000


def test_lookahead_sees_the_speeds_and_the_stop() -> None:
    seen: list[tuple[LegAhead, ...]] = []

    class Spy:
        stop_settle_s = 0.0

        def reset(self) -> None:
            pass

        def advance(self, state: AlongTrack, path, dt_s: float) -> AlongTrack:
            seen.append(tuple(path))
            return AlongTrack(speed_mps=10.0, accel_mps2=0.0)

    m = FlightModel(frame=FRAME, leg_model=Spy(), start_alt_m=100.0)
    fly(mission(at(0, 0), speed(10.0), at(100, 0), speed(4.0), at(100, 50), at(100, 50, MAV_CMD_NAV_LOITER_TIME, p1=1)), 0.1, model=m)
    first = seen[0]
    assert [round(leg.length_m) for leg in first] == [100, 50, 0]
    assert [leg.speed_mps for leg in first] == [10.0, 4.0, 4.0]
    assert [leg.stop_at_end for leg in first] == [False, False, True]
    assert math.isclose(first[0].length_m, 100.0, abs_tol=0.2)


# --- exact in continuous time: ticks only sample the flight ----------------------------------

FAST = 1000.0  # m/s^2: the replay's large bound, where a tick (0.02 s) is a 20 m/s speed step


def _fly_at(items: list[MissionItem], seconds: float, *, accel: float, tick: float):
    model = FlightModel(frame=FRAME, params=FlightParams(accel_mps2=accel, tick_s=tick), start_alt_m=100.0)
    return fly(items, seconds, model=model)


def _leg_m(items: list[MissionItem], i: int, j: int) -> float:
    """Length of the leg from item i to item j as flown: after the 1e-7 degree rounding of the
    points (up to 1 cm, a millisecond at 10 m/s), so hand-derived times can be held to 1e-9 s."""
    (xi, yi), (xj, yj) = (FRAME.to_local_m(items[k].lat_deg, items[k].lon_deg) for k in (i, j))
    return math.hypot(xj - xi, yj - yi)


def test_speed_steps_inside_a_tick_lose_no_time() -> None:
    # At 1000 m/s^2 from rest: 0 -> 30 m/s in 0.03 s over 0.45 m; slowing 30 -> 10 before the
    # waypoint at 100 m in 0.02 s over 0.4 m; the rest at 30 m/s: arrival 0.03 + 99.15 / 30 +
    # 0.02 = 3.355 s. Then 100 m at 10 m/s: 0.01 s and 0.05 m to stop, 99.95 m at 10 m/s: 13.36 s.
    # Every speed change and both arrivals fall inside ticks; the times are exact at any tick.
    items = mission(at(0, 0), speed(30.0), at(100, 0), speed(10.0), at(200, 0))
    l1, l2 = _leg_m(items, 2, 4), _leg_m(items, 4, 6)
    t4 = 0.03 + (l1 - 0.45 - 0.4) / 30.0 + 0.02
    t6 = t4 + (l2 - 0.05) / 10.0 + 0.01
    assert abs(t4 - 3.355) < 1e-3 and abs(t6 - 13.36) < 2e-3
    for tick in (0.02, 0.007, 0.001):
        _, ev = _fly_at(items, 20.0, accel=FAST, tick=tick)
        arrived = times(ev, EV_ARRIVED)
        assert arrived[4] == pytest.approx(t4, abs=1e-9), tick
        assert arrived[6] == pytest.approx(t6, abs=1e-9), tick


def test_a_tick_ending_a_leg_flies_its_rest_on_the_next_leg_at_that_legs_speed() -> None:
    # 30 m/s onto a 5 m/s leg at 1000 m/s^2 (what is left of the tick is flown on the next leg's
    # own speed profile, not as the old leg's distance): 10 m from rest at 30 then slowing to 5:
    # 0.03 s over 0.45 m, 0.025 s over 0.4375 m; then 10 m at 5 m/s to rest: 0.005 s, 0.0125 m.
    items = mission(at(0, 0), speed(30.0), at(10, 0), speed(5.0), at(20, 0))
    t4 = 0.03 + (_leg_m(items, 2, 4) - 0.45 - 0.4375) / 30.0 + 0.025
    t6 = t4 + (_leg_m(items, 4, 6) - 0.0125) / 5.0 + 0.005
    _, ev = _fly_at(items, 5.0, accel=FAST, tick=0.02)
    arrived = times(ev, EV_ARRIVED)
    assert arrived[4] == pytest.approx(t4, abs=1e-9)
    assert arrived[6] == pytest.approx(t6, abs=1e-9)


def test_a_hold_at_the_point_of_the_hold_before_starts_at_its_exact_end() -> None:
    # Two loiters at one point (a hover split at a POP): the second holds from the first's end,
    # which falls inside a tick, not from the tick's start. L = 100 m at 10 m/s, 2.5 m/s^2:
    # L / 10 + 4 s from rest to rest, then 3 s and 2 s of holds, then 100 m more.
    items = mission(
        at(0, 0), speed(10.0), at(100, 0, MAV_CMD_NAV_LOITER_TIME, p1=3.0), at(100, 0, MAV_CMD_NAV_LOITER_TIME, p1=2.0), at(200, 0)
    )
    t4 = _leg_m(items, 2, 4) / 10.0 + 4.0
    t6 = t4 + 5.0 + _leg_m(items, 5, 6) / 10.0 + 4.0
    # 1e-6 s: the last micrometres of a stop at 2.5 m/s^2 are flown at almost no speed, so the
    # float round-off of the along-track sums (1e-11 m) is up to 1e-7 s of arrival time there.
    for tick in (0.02, 0.003):
        _, ev = fly(items, 50.0, model=FlightModel(frame=FRAME, params=FlightParams(tick_s=tick), start_alt_m=100.0))
        reached = times(ev, EV_ITEM_REACHED)
        assert reached[4] == pytest.approx(t4 + 3.0, abs=1e-6), tick
        assert reached[5] == pytest.approx(t4 + 5.0, abs=1e-6), tick
        assert times(ev, EV_ARRIVED)[6] == pytest.approx(t6, abs=1e-6), tick


def test_without_an_acceleration_limit_the_mission_is_flown_as_written() -> None:
    # accel inf: each leg takes length / commanded speed, the speed steps at the waypoint where
    # the DO_CHANGE_SPEED runs, and a loiter stops dead. 300 m at 30 m/s (10 s), 121 m at
    # 12.1 m/s (10 s) to a 7 s loiter, 200 m at 20 m/s (10 s): the exporter's timing model.
    items = mission(
        at(0, 0), speed(30.0), at(300, 0), speed(12.1), at(300, 121, MAV_CMD_NAV_LOITER_TIME, p1=7.0), speed(20.0), at(100, 121)
    )
    m = FlightModel(frame=FRAME, params=FlightParams(accel_mps2=math.inf), start_alt_m=100.0)
    m.load_mission(items)
    m.start_mission()
    ev, speeds = [], {}
    for _ in range(400):
        ev += m.step(0.1)
        speeds[round(m.state.t_s, 1)] = m.state.speed_mps
    arrived, reached = times(ev, EV_ARRIVED), times(ev, EV_ITEM_REACHED)
    # FRAME is spherical: 1e-7 degree rounding of the points moves them by < 1 cm (< 1 ms).
    assert arrived[4] == pytest.approx(10.0, abs=1e-3)
    assert arrived[6] == pytest.approx(20.0, abs=1e-3)
    assert reached[6] == pytest.approx(27.0, abs=1e-3)
    assert arrived[8] == pytest.approx(37.0, abs=1e-3)
    assert speeds[9.9] == 30.0 and speeds[10.1] == 12.1 and speeds[20.1] == 0.0 and speeds[27.1] == 20.0
    # Energy: cruise power times each leg's time, hovering in the loiter and after the end.
    p = {v: float(propulsion_power_w(v, PROP)) for v in (30.0, 12.1, 20.0)}
    expected = 10 * p[30.0] + 10 * p[12.1] + 7 * HOVER_W + 10 * p[20.0] + 3 * HOVER_W
    assert m.state.energy_j == pytest.approx(expected, rel=1e-4)


def test_an_unbounded_acceleration_is_accepted_and_nan_is_not() -> None:
    assert FlightParams(accel_mps2=math.inf).accel_mps2 == math.inf
    with pytest.raises(ValueError, match="accel_mps2"):
        FlightParams(accel_mps2=math.nan)
    with pytest.raises(ValueError, match="tick_s"):
        FlightParams(tick_s=math.inf)


def test_every_nav_item_is_logged_as_it_starts() -> None:
    """As ArduPilot logs a command's CMD when it begins: the take-off at the mission start, each
    waypoint as the one before it is passed, and the landing when the last waypoint is reached
    (the flight checks time the landing's start from it, on the mock as on SITL)."""
    from sitl_mock.flight import EV_ITEM_STARTED

    items = mission(speed(10.0), at(100, 0), at(200, 0), at(200, 0, MAV_CMD_NAV_LAND))
    _, ev = fly(items, 60.0)
    started = [(e.seq, e.t_s) for e in ev if e.kind == EV_ITEM_STARTED]
    assert [s for s, _ in started] == [1, 3, 4, 5]  # the take-off, the waypoints, the landing
    arrived = times(ev, EV_ARRIVED)
    assert started[0][1] == pytest.approx(0.0, abs=1e-9)
    assert started[2][1] == pytest.approx(arrived[3], abs=1e-9) and started[3][1] == pytest.approx(arrived[4], abs=1e-9)
