"""mission.export.items: Plan -> per-UAV mission items (docs/design.md, The mission on the wire)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from export_plans import straight_plan, synthetic_plan

from mission.errors import ExportError
from mission.export.items import UavMission, build_missions
from mission.export.thinning import Tolerances, predict_times
from mission.geo import LocalFrame, deg_to_e7_array
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
)
from mission.plan import Plan, Pop, SensorPlan, UavPlan
from mission.scenario import default_scenario

TOL = Tolerances()


@pytest.fixture(scope="module")
def plan() -> Plan:
    return synthetic_plan()


@pytest.fixture(scope="module")
def missions(plan: Plan) -> tuple[UavMission, ...]:
    return build_missions(plan)


def _e7(plan: Plan, xy: np.ndarray) -> tuple[int, int]:
    lat, lon = deg_to_e7_array(LocalFrame.at(plan.scenario.area.home).to_wgs84(np.asarray(xy, dtype=float)))
    return int(lat), int(lon)


def test_straight_plan_by_hand() -> None:
    # 10 slots of 1 s at 10 m/s east; sensor 1 in slots 3-5, so its window opens at boundary 2
    # (t = 2 s, 20 m east) and lasts 3 s. Expected: one speed, the window's waypoint, the end.
    plan = straight_plan()
    (m,) = build_missions(plan)
    got = [(it.command, it.frame) for it in m.items]
    assert got == [
        (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL),  # home
        (MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT),
        (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT),  # start, t = 0
        (MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION),
        (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT),  # 20 m east, t = 2
        (MAV_CMD_DO_SEND_SCRIPT_MESSAGE, MAV_FRAME_MISSION),
        (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT),  # 100 m east, t = 10
        (MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT),
    ]
    assert [it.seq for it in m.items] == list(range(8))
    home, takeoff, start, speed, wp, wake, end, land = m.items
    assert (home.x, home.y, home.z) == (-353632610, 1491652300, 584.0)  # SITL home, AMSL
    assert (takeoff.z, start.z, wp.z, end.z, land.z) == (100.0, 100.0, 100.0, 100.0, 0.0)
    assert (speed.param1, speed.param2, speed.param3) == (1.0, 10.0, -1.0)  # ground speed 10 m/s
    assert (wp.x, wp.y) == _e7(plan, [20.0, 0.0])
    assert (end.x, end.y) == (land.x, land.y) == _e7(plan, [100.0, 0.0])
    assert (wake.param1, wake.param2, wake.param3) == (1.0, 3.0, 2.0)  # sensor 1, 3 s, from t = 2 s
    assert m.planned_s == (None, None, 0.0, 0.0, 2.0, 2.0, 10.0, 10.0)
    t = predict_times(m.items)
    assert t.arrival_s[[2, 4, 5, 6]] == pytest.approx([0.0, 2.0, 2.0, 10.0], abs=1e-3)
    assert m.wakeup_seq == {0: 5}


def test_relay_wakeup_switches_on_and_off() -> None:
    (m,) = build_missions(straight_plan(), wakeup_command="relay")
    relays = [(it.seq, it.param1, it.param2) for it in m.items if it.command == MAV_CMD_DO_SET_RELAY]
    # On at boundary 2 (after the 20 m waypoint), off at boundary 5 (window end, now a waypoint).
    assert [(p1, p2) for _, p1, p2 in relays] == [(0.0, 1.0), (0.0, 0.0)]
    t = predict_times(m.items)
    assert [t.arrival_s[s] for s, _, _ in relays] == pytest.approx([2.0, 5.0], abs=1e-3)
    for seq, _, _ in relays:
        assert m.items[seq - 1].command == MAV_CMD_NAV_WAYPOINT


def test_bad_wakeup_command_and_too_many_relays(plan: Plan) -> None:
    with pytest.raises(ExportError, match="unknown wake-up command 'beep'"):
        build_missions(plan, wakeup_command="beep")
    many = dataclasses.replace(
        plan,
        sensors=tuple(
            SensorPlan(id=j + 1, estimate_m=np.zeros(2), uncertainty_radius_m=1.0, data_bits=0.0, data_bits_relaxed=0.0)
            for j in range(17)
        ),
    )
    with pytest.raises(ExportError, match="16"):
        build_missions(many, wakeup_command="relay")


def test_pop_outside_the_plan_is_an_error(plan: Plan) -> None:
    s = plan.sensors[0]
    bad = dataclasses.replace(plan, sensors=(dataclasses.replace(s, pop=Pop(slot=plan.slots + 1, t_s=0.0, positions_m=np.zeros((3, 2)))),))
    with pytest.raises(ExportError, match="POP"):
        build_missions(bad)


def test_layout_of_every_mission(plan: Plan, missions: tuple[UavMission, ...]) -> None:
    assert [m.uav_id for m in missions] == [1, 2, 3]
    for m, uav in zip(missions, plan.uavs):
        items = m.items
        assert [it.seq for it in items] == list(range(len(items)))
        launch, land = _e7(plan, uav.positions_m[0]), _e7(plan, uav.positions_m[-1])
        assert (items[0].command, items[0].frame, (items[0].x, items[0].y), items[0].z) == (
            MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, launch, 584.0)
        assert (items[1].command, items[1].z, (items[1].x, items[1].y)) == (MAV_CMD_NAV_TAKEOFF, 100.0, launch)
        assert items[2].command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) and (items[2].x, items[2].y) == launch
        assert (items[-1].command, (items[-1].x, items[-1].y), items[-1].z) == (MAV_CMD_NAV_LAND, land, 0.0)
        for it in items[1:]:
            assert it.frame == (MAV_FRAME_GLOBAL_RELATIVE_ALT if it.is_nav else MAV_FRAME_MISSION)
            assert it.autocontinue == 1 and it.current == 0
        # No DO_CHANGE_SPEED repeats the speed in force; all within the scenario's limit.
        speeds = [it.param2 for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED]
        assert all(a != b for a, b in zip(speeds[:-1], speeds[1:]))
        assert max(speeds) <= plan.scenario.uavs.max_speed_mps
        # Only UAV 1 wakes sensors.
        wakes = [it for it in items if it.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE]
        assert len(wakes) == (len(plan.wake_windows()) if uav.id == 1 else 0)
        loiters = [it for it in items if it.command == MAV_CMD_NAV_LOITER_TIME]
        assert loiters and all(float(it.param1).is_integer() for it in loiters)  # ArduPilot: whole seconds


def test_predicted_times_agree_with_the_plan(missions: tuple[UavMission, ...]) -> None:
    for m in missions:
        t = predict_times(m.items)
        for i, (planned, planned_dep) in enumerate(zip(m.planned_s, m.planned_depart_s)):
            if planned is None:
                assert i < t.start_index
                continue
            # Kept points are reached nearly on time: the speed is kept from leg to leg only while
            # that drifts less than a fifth of the tolerance, which is left for merging legs.
            assert abs(t.arrival_s[i] - planned) <= 0.1, (m.uav_id, i)
            assert abs(t.depart_s[i] - planned_dep) <= 0.1, (m.uav_id, i)


def test_every_planned_point_is_near_the_flown_path(plan: Plan, missions: tuple[UavMission, ...]) -> None:
    # From the items alone (lat/lon back to metres, times by predict_times): every planned point
    # within 1 m of the mission's polyline; at its planned time the vehicle is within
    # 1 m + v * 0.25 s of it (cross-track plus along-track tolerance), and within sync_m = 1 m
    # (what range and separation to the other UAVs need at every slot).
    frame = LocalFrame.at(plan.scenario.area.home)
    times = plan.times_s()
    for m, uav in zip(missions, plan.uavs):
        t = predict_times(m.items)
        nav = [i for i in range(t.start_index, len(m.items)) if m.items[i].is_nav]
        xy = frame.to_local(np.array([[m.items[i].lat_deg, m.items[i].lon_deg] for i in nav]))
        a, b = xy[:-1], xy[1:]
        ab = b - a
        pts = uav.positions_m
        rel = pts[:, None, :] - a[None, :, :]
        u = np.clip(np.einsum("pki,ki->pk", rel, ab) / np.maximum(np.einsum("ki,ki->k", ab, ab), 1e-12), 0, 1)
        dist = np.linalg.norm(rel - u[..., None] * ab[None], axis=2).min(axis=1)
        assert dist.max() <= TOL.position_m + 1e-6, m.uav_id
        # Position at time: piecewise linear through (arrival, depart) of the nav items.
        knots_t = np.ravel(np.column_stack([t.arrival_s[nav], t.depart_s[nav]]))
        knots_xy = np.repeat(xy, 2, axis=0)
        at = np.column_stack([np.interp(times, knots_t, knots_xy[:, 0]), np.interp(times, knots_t, knots_xy[:, 1])])
        v_max = max(it.param2 for it in m.items if it.command == MAV_CMD_DO_CHANGE_SPEED)
        assert np.linalg.norm(at - pts, axis=1).max() <= TOL.position_m + v_max * TOL.time_s
        # + 1 cm: the geodesic leg lengths of predict_times and the 1e-7 degree rounding.
        assert np.linalg.norm(at - pts, axis=1).max() <= TOL.sync_m + 0.01, m.uav_id


def test_pops_are_items_at_their_time(plan: Plan, missions: tuple[UavMission, ...]) -> None:
    frame = LocalFrame.at(plan.scenario.area.home)
    for n, m in enumerate(missions):
        t = predict_times(m.items)
        nav = [i for i in range(t.start_index, len(m.items)) if m.items[i].is_nav]
        xy = frame.to_local(np.array([[m.items[i].lat_deg, m.items[i].lon_deg] for i in nav]))
        for s in plan.sensors:
            assert s.pop is not None
            near = [
                i for i, p in zip(nav, xy)
                if np.linalg.norm(p - s.pop.positions_m[n]) <= TOL.position_m
                and t.arrival_s[i] - TOL.time_s <= s.pop.t_s <= t.depart_s[i] + TOL.time_s
            ]
            assert near, (m.uav_id, s.id)


def test_wakeups_follow_the_waypoint_where_the_window_opens(plan: Plan, missions: tuple[UavMission, ...]) -> None:
    m = missions[0]
    t = predict_times(m.items)
    frame = LocalFrame.at(plan.scenario.area.home)
    for k, w in enumerate(plan.wake_windows()):
        seq = m.wakeup_seq[k]
        item = m.items[seq]
        assert (item.command, item.param1, item.param2, item.param3) == (MAV_CMD_DO_SEND_SCRIPT_MESSAGE, w.sensor, w.length_s, w.start_s)
        prev = m.items[seq - 1]
        assert prev.is_nav  # right after the waypoint
        # ... and that waypoint is where UAV 1 is when the window opens (slot first_slot - 1 ends).
        where = frame.to_local([prev.lat_deg, prev.lon_deg])
        assert np.linalg.norm(where - plan.uavs[0].positions_m[w.first_slot - 1]) <= TOL.position_m
        assert abs(t.arrival_s[seq] - w.start_s) <= TOL.time_s


def test_thinning_reduces_items_and_one_waypoint_a_slot_without_it(plan: Plan, missions: tuple[UavMission, ...]) -> None:
    raw = build_missions(plan, thin=False)
    moving_slots = [(np.linalg.norm(np.diff(u.positions_m, axis=0), axis=1) >= 0.2).sum() for u in plan.uavs]
    for m, r, moving in zip(missions, raw, moving_slots):
        nav_thin = sum(it.is_nav for it in m.items)
        nav_raw = sum(it.is_nav for it in r.items)
        assert nav_thin < nav_raw
        # Unthinned: a waypoint per moving slot (plus home, take-off, start, a few hovers, land).
        assert moving <= nav_raw - 4 <= moving + 10
        # Moving points are kept exactly; hovers hold at their first point, within 0.5 m of the rest.
        assert r.path.max_position_error_m <= 0.5


def test_hover_with_a_window_opening_at_its_start_and_a_pop_inside() -> None:
    # UAV 1 alone: 10 m/s east for 3 slots, hovers over boundaries 3..9, east again to 12.
    scenario = default_scenario().with_values(
        time={"slots": 12}, uavs={"count": 1, "end_m": [60.0, 0.0]}, sensors={"positions_m": [[30.0, 10.0], [40.0, 0.0]]}
    )
    x = np.r_[0.0, 10.0, 20.0, 30.0, [30.0] * 6, 40.0, 50.0, 60.0]
    pos = np.column_stack([x, np.zeros_like(x)])
    schedule = np.zeros(12, dtype=int)
    schedule[3:6] = 1  # slots 4-6: window opens at boundary 3, as the hover begins
    schedule[6:9] = 2  # slots 7-9: opens at boundary 6, inside the hover
    pop = Pop(slot=8, t_s=8.0, positions_m=pos[None, 8])
    plan = Plan(
        scenario=scenario,
        uavs=(UavPlan(id=1, role="collector", positions_m=pos, altitude_m=100.0, energy_j=0.0, max_speed_mps=10.0),),
        sensor_per_slot=schedule,
        sensors=(
            SensorPlan(id=1, estimate_m=np.array([30.0, 10.0]), uncertainty_radius_m=5.0, data_bits=0.0, data_bits_relaxed=0.0, pop=pop),
            SensorPlan(id=2, estimate_m=np.array([40.0, 0.0]), uncertainty_radius_m=5.0, data_bits=0.0, data_bits_relaxed=0.0),
        ),
    )
    (m,) = build_missions(plan)
    body = [(it.command, it.param1) for it in m.items[2:-1]]
    assert body == [
        (MAV_CMD_NAV_WAYPOINT, 0.0),  # start
        (MAV_CMD_DO_CHANGE_SPEED, 1.0),
        (MAV_CMD_NAV_WAYPOINT, 0.0),  # 30 m east, t = 3: reach the point...
        (MAV_CMD_DO_SEND_SCRIPT_MESSAGE, 1.0),  # ...wake sensor 1...
        (MAV_CMD_NAV_LOITER_TIME, 3.0),  # ...and hold until t = 6
        (MAV_CMD_DO_SEND_SCRIPT_MESSAGE, 2.0),  # fires when the hold ends: t = 6
        (MAV_CMD_NAV_LOITER_TIME, 2.0),  # t = 6..8 (split at the POP)
        (MAV_CMD_NAV_LOITER_TIME, 1.0),  # t = 8..9
        (MAV_CMD_NAV_WAYPOINT, 0.0),  # 60 m east, t = 12 (the same speed: no DO_CHANGE_SPEED)
    ]
    t = predict_times(m.items)
    wake = [i for i, it in enumerate(m.items) if it.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE]
    assert t.arrival_s[wake] == pytest.approx([3.0, 6.0], abs=1e-3)
    loiters = [i for i, it in enumerate(m.items) if it.command == MAV_CMD_NAV_LOITER_TIME]
    assert t.depart_s[loiters] == pytest.approx([6.0, 8.0, 9.0], abs=1e-3)
    assert len({(m.items[i].x, m.items[i].y) for i in loiters}) == 1  # the parts do not move


def test_relay_windows_of_the_synthetic_plan(plan: Plan) -> None:
    (m, *aux) = build_missions(plan, wakeup_command="relay")
    t = predict_times(m.items)
    relays = [(i, it) for i, it in enumerate(m.items) if it.command == MAV_CMD_DO_SET_RELAY]
    expected = sorted(
        [(w.start_s, w.sensor - 1, 1.0) for w in plan.wake_windows()] + [(w.end_s, w.sensor - 1, 0.0) for w in plan.wake_windows()]
    )
    got = sorted((round(float(t.arrival_s[i])), it.param1, it.param2) for i, it in relays)
    assert got == [(round(ts), inst, on) for ts, inst, on in expected]
    for i, _ in relays:
        assert abs(t.arrival_s[i] - m.planned_s[i]) <= TOL.time_s  # type: ignore[operator]
        assert m.items[i - 1].is_nav or m.items[i - 1].command == MAV_CMD_DO_SET_RELAY
    assert all(it.command != MAV_CMD_DO_SET_RELAY for a in aux for it in a.items)
