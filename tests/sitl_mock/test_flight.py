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
        """Ignores the mission: 2 m/s everywhere (stands in for issue 8's ArduCopter model)."""

        calls = 0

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
