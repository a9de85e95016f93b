"""gcs.checks: a hand-made plan and flights that pass, and one broken flight per limit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.checks import Check, FenceReport, FlownUav, Options, WakeCommand, failed, fence_checks, match_waypoints, validate
from mission.items import MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT, MissionItem, deg_to_e7
from mission.models import propulsion_power_w, slot_speeds_mps, trajectory_energy_j, worst_case_crlb_m2, worst_case_rates_bps
from mission.plan import Plan, Pop, SensorPlan, UavPlan
from mission.scenario import default_scenario
from sitl_mock.frame import FlatFrame

W = 20
SCEN = default_scenario().with_values(
    time={"slots": W, "slot_s": 1.0},
    uavs={"end_m": [200.0, 0.0], "max_speed_mps": 12.0},
    sensors={"positions_m": [[50.0, 20.0], [150.0, -30.0]], "min_data_bits": 1e6},
)
HOME = SCEN.area.home
FRAME = FlatFrame(lat0_deg=HOME.lat_deg, lon0_deg=HOME.lon_deg)
KEPT = (0, 5, 10, 15, 20)  # kept waypoints: the ends, the POPs (5, 15), the window starts (0, 10)


def make_plan() -> Plan:
    t = np.arange(W + 1, dtype=float)
    paths = []
    # UAV 1 on y = 0, the auxiliaries 10 m ahead of it, 15 m north and south (not collinear:
    # three UAVs on one line cannot fix a sensor, the CRLB is infinite)
    for dx, dy in ((0.0, 0.0), (10.0, 15.0), (10.0, -15.0)):
        paths.append(np.column_stack([10.0 * t + dx, np.full(W + 1, dy)]))
    pos = np.stack(paths)
    sched = np.array([1] * 10 + [2] * 10)
    rates = worst_case_rates_bps(SCEN, pos[0, 1:])
    data = [float(rates[m][sched == m + 1].sum()) for m in range(2)]
    centres = SCEN.sensor_positions_m()
    sensors = []
    for m, slot in enumerate((5, 15)):
        pop_pos = pos[:, slot]
        crlb = float(
            worst_case_crlb_m2(pop_pos, centres[m], radius_m=10.0, height_diff_m=100.0, range_noise_std_m=1.0)
        )
        sensors.append(
            SensorPlan(
                id=m + 1,
                estimate_m=centres[m],
                uncertainty_radius_m=10.0,
                data_bits=data[m],
                data_bits_relaxed=data[m],
                pop=Pop(slot=slot, t_s=float(slot), positions_m=pop_pos),
                crlb_m2=crlb,
            )
        )
    uavs = tuple(
        UavPlan(
            id=i + 1,
            role="collector" if i == 0 else "auxiliary",
            positions_m=pos[i],
            altitude_m=100.0,
            energy_j=float(trajectory_energy_j(pos[i], 1.0, SCEN.propulsion)),
            max_speed_mps=float(slot_speeds_mps(pos[i], 1.0).max()),
        )
        for i in range(3)
    )
    return Plan(scenario=SCEN, uavs=uavs, sensor_per_slot=sched, sensors=tuple(sensors))


PLAN = make_plan()


def item(seq: int, xy: np.ndarray, command: int = MAV_CMD_NAV_WAYPOINT, p1: float = 0.0) -> MissionItem:
    lat, lon = FRAME.to_global_deg(float(xy[0]), float(xy[1]))
    return MissionItem(seq=seq, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=100.0, param1=p1)


def perfect(uav: int, *, shift: np.ndarray | None = None, late_s: float = 0.0) -> FlownUav:
    """A flight exactly on the plan (sampled at 10 Hz), optionally displaced or late."""
    path = PLAN.uavs[uav - 1].positions_m
    t = np.round(np.arange(0.0, W + 5.0, 0.1), 6)
    xy = np.column_stack([np.interp(t - late_s, PLAN.times_s(), path[:, 0]), np.interp(t - late_s, PLAN.times_s(), path[:, 1])])
    if shift is not None:
        xy = xy + shift
    mission = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0)]
    mission += [item(k + 1, path[w]) for k, w in enumerate(KEPT[:-1])]
    mission.append(item(len(KEPT), path[W], MAV_CMD_NAV_LAND))
    arrivals = {k + 1: float(w) + late_s for k, w in enumerate(KEPT)}
    wakes = (WakeCommand(sensor=1, t_s=0.0, uav=1), WakeCommand(sensor=2, t_s=10.0, uav=1)) if uav == 1 else ()
    return FlownUav(
        id=uav,
        t_s=t,
        xy_m=xy,
        speed_mps=np.full(t.size, 10.0),
        energy_j=float(propulsion_power_w(10.0, SCEN.propulsion)) * t,
        mission=tuple(mission),
        arrivals=arrivals,
        wake_commands=wakes,
        end_s=float(W) + late_s,
    )


def run(*flights: FlownUav, plan: Plan = PLAN, **kw) -> list[Check]:
    by_id = {f.id: f for f in flights}
    return validate(plan, [by_id.get(i, perfect(i)) for i in (1, 2, 3)], frame=FRAME, **kw)


def failing(checks: list[Check]) -> set[tuple[str, str]]:
    return {(c.name, c.subject) for c in failed(checks)}


def test_a_perfect_flight_passes_every_check() -> None:
    checks = run()
    assert failed(checks) == []
    names = {c.name for c in checks}
    assert names == {"timing", "speed", "energy", "range", "separation", "wake-up", "data", "positioning", "fence"}
    by = {(c.name, c.subject): c for c in checks}
    # No no-fly zone: the site's row alone. The site is the sensors' circles and the launch and
    # landing points widened by 100 m: x -100..300, y -140..130; UAVs 2 and 3 end at x = 210.
    assert [c.subject for c in checks if c.name == "fence"] == ["site boundary"]
    assert by["fence", "site boundary"].value == pytest.approx(90.0) and by["fence", "site boundary"].limit == SCEN.area.fence_margin_m
    assert by["range", "uav 2"].value == pytest.approx(np.hypot(10, 15))
    assert by["separation", "all"].value == pytest.approx(np.hypot(10, 15))
    assert by["timing", "uav 1"].value == pytest.approx(0.0)
    assert by["data", "sensor 1"].value == pytest.approx(PLAN.sensors[0].data_bits, rel=1e-9)
    assert by["positioning", "sensor 2"].value == pytest.approx(PLAN.sensors[1].crlb_m2, rel=1e-9)
    assert by["energy", "uav 3"].value == pytest.approx(float(propulsion_power_w(10.0, SCEN.propulsion)) * 20, rel=1e-9)
    assert all(c.to_dict()["pass"] for c in checks)


def test_late_arrivals_break_timing() -> None:
    checks = run(perfect(2, late_s=1.5))
    bad = failing(checks)
    assert ("timing", "uav 2") in bad and ("timing", "POP of sensor 1") in bad
    assert ("timing", "uav 1") not in bad
    by = {(c.name, c.subject): c for c in checks}
    assert by["timing", "uav 2"].value == pytest.approx(1.5)
    # within the (optional) tolerance it passes
    assert ("timing", "uav 2") not in failing(run(perfect(2, late_s=1.5), options=Options(timing_tolerance_s=2.0)))


def test_a_fast_sample_breaks_speed() -> None:
    f = perfect(1)
    speeds = f.speed_mps.copy()
    speeds[50] = 12.5  # V_max is 12 m/s
    bad = failing(run(replace(f, speed_mps=speeds)))
    assert bad == {("speed", "uav 1")}


def test_speed_after_the_landing_point_does_not_count() -> None:
    f = perfect(1)
    speeds = f.speed_mps.copy()
    speeds[-5:] = 40.0  # after arrival at the landing point (t > 20 s)
    assert failing(run(replace(f, speed_mps=speeds))) == set()


def test_a_lowered_energy_budget_breaks_energy() -> None:
    e20 = float(propulsion_power_w(10.0, SCEN.propulsion)) * 20
    plan = replace(PLAN, scenario=SCEN.with_values(uavs={"energy_budget_j": e20 * 0.99}))
    assert {n for n, _ in failing(run(plan=plan))} == {"energy"}


def test_an_auxiliary_pushed_away_breaks_range_and_timing() -> None:
    checks = run(perfect(2, shift=np.array([0.0, 65.0])))  # 80 m north of UAV 1
    bad = failing(checks)
    assert ("range", "uav 2") in bad and ("range", "uav 3") not in bad
    assert {(c.name, c.subject): c for c in checks}["range", "uav 2"].value == pytest.approx(np.hypot(10, 80))


def test_uavs_too_close_break_separation() -> None:
    bad = failing(run(perfect(2, shift=np.array([-10.0, -9.0]))))  # 6 m from UAV 1
    assert ("separation", "all") in bad


def test_late_or_missing_wakeup_breaks_wakeup() -> None:
    f = perfect(1)
    late = replace(f, wake_commands=(WakeCommand(sensor=1, t_s=0.0, uav=1), WakeCommand(sensor=2, t_s=10.6, uav=1)))
    assert failing(run(late)) == {("wake-up", "sensor 2 at 10 s")}
    none = replace(f, wake_commands=(WakeCommand(sensor=1, t_s=0.4, uav=1),))
    checks = run(none)
    assert failing(checks) == {("wake-up", "sensor 2 at 10 s")}
    assert {(c.name, c.subject): c for c in checks}["wake-up", "sensor 2 at 10 s"].to_dict()["value"] is None


def test_a_collector_far_from_the_sensors_breaks_data() -> None:
    plan = replace(PLAN, scenario=SCEN.with_values(sensors={"min_data_bits": PLAN.sensors[1].data_bits * 1.001}))
    assert failing(run(plan=plan)) == {("data", "sensor 2")}  # sensor 1 has more data: passes
    # UAV 1 flown 1 km south, far from the sensors: a third of the data (range fails too)
    plan = replace(PLAN, scenario=SCEN.with_values(sensors={"min_data_bits": 50e6}))
    assert failing(run(plan=plan)) == set()
    bad = failing(run(perfect(1, shift=np.array([0.0, -1000.0])), plan=plan))
    assert ("data", "sensor 1") in bad and ("data", "sensor 2") in bad


def test_bad_geometry_at_a_pop_breaks_positioning() -> None:
    # UAV 3 flown 5 m north instead of 15 m south: all three on one side of the sensors'
    # line of sight, a poor geometry whose CRLB is far beyond +10%.
    bad = failing(run(perfect(3, shift=np.array([0.0, 20.0]))))
    assert ("positioning", "sensor 1") in bad and ("positioning", "sensor 2") in bad


def test_match_waypoints_ties_items_to_boundaries() -> None:
    path = np.array([[0.0, 0], [10, 0], [10.3, 0], [10.3, 0], [10.3, 0.004], [20, 0], [30, 0], [0, 0]])
    items = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
        item(1, path[0]),
        # nearest beats the neighbour 0.3 m off; of a hover's equal points (4 is 4 mm nearer
        # than 2 after the rounding) the first is the arrival
        item(2, path[4], MAV_CMD_NAV_LOITER_TIME, p1=1.0),
        item(3, path[2], MAV_CMD_NAV_LOITER_TIME, p1=1.0),  # same place after a hold: where it ends
        item(4, path[6]),
        item(5, np.array([500.0, 0.0])),  # on no planned point
        item(6, path[7], MAV_CMD_NAV_LAND),  # the launch point again, later: boundary 7, not 0
    ]
    m = match_waypoints(items, path, 1.0, FRAME)
    assert [(x.seq, x.boundary) for x in m] == [(1, 0), (2, 2), (3, 3), (4, 6), (5, None), (6, 7)]


def test_an_item_on_no_planned_point_fails_timing_with_the_measured_value() -> None:
    f = perfect(2)
    moved = list(f.mission)
    moved[2] = item(moved[2].seq, np.array([55.0, 60.0]))  # boundary 5's waypoint, 45 m off
    checks = run(replace(f, mission=tuple(moved)))
    (t,) = [c for c in checks if (c.name, c.subject) == ("timing", "uav 2")]
    assert not t.passed and t.value == pytest.approx(0.0) and "from every planned point" in t.detail
    # The POP is judged on the track, which still passes it on time.
    (pop,) = [c for c in checks if (c.name, c.subject) == ("timing", "POP of sensor 1")]
    assert pop.passed and pop.value == pytest.approx(0.0)


def test_pop_timing_is_how_far_in_time_the_uav_was_from_its_pop() -> None:
    # UAV 2 flies the plan 2.5 s late at 10 m/s: it is within the 1 m radius of its POP from
    # 0.1 s before passing it, so 2.4 s after the POP time (+).
    checks = run(perfect(2, late_s=2.5))
    (pop,) = [c for c in checks if (c.name, c.subject) == ("timing", "POP of sensor 1")]
    assert not pop.passed and pop.value == pytest.approx(2.4, abs=0.03) and "uav 2 +2.4" in pop.detail
    # Early by 0.6 s: it had left the 1 m radius 0.5 s before (-), within the 1 s tolerance.
    (pop,) = [c for c in run(perfect(2, late_s=-0.6)) if (c.name, c.subject) == ("timing", "POP of sensor 1")]
    assert pop.passed and pop.value == pytest.approx(0.5, abs=0.03) and "uav 2 -0.5" in pop.detail
    # Displaced 45 m for the whole flight: never at the POP.
    (pop,) = [c for c in run(perfect(2, shift=np.array([0.0, 45.0]))) if (c.name, c.subject) == ("timing", "POP of sensor 1")]
    assert not pop.passed and pop.value is None and "uav 2 never within" in pop.detail


def test_a_uav_holding_at_its_pop_through_the_pop_time_is_on_time() -> None:
    # UAV 3 reaches its POP 3 s early and holds there until 1 s after the POP time.
    pop = next(s.pop for s in PLAN.sensors if s.pop is not None)
    f = perfect(3)
    at = f.position_at(f.t_s)
    hold = (f.t_s >= pop.t_s - 3.0) & (f.t_s <= pop.t_s + 1.0)
    at[hold] = pop.positions_m[2]
    checks = run(replace(f, xy_m=at))
    (c,) = [c for c in checks if (c.name, c.subject) == ("timing", f"POP of sensor {next(s.id for s in PLAN.sensors if s.pop is not None)}")]
    assert c.passed and c.value == 0.0


def test_the_flown_track_has_its_exact_corners_not_only_the_10_hz_samples(tmp_path) -> None:
    # 20 m/s east for 101 m, no acceleration limit, then a 3 s loiter: the stop is at t = 5.05 s,
    # between the samples at 5.0 s (x = 100 m) and 5.1 s (x = 101 m), which alone read 100.5 m
    # there. The log's arrival and departure events put the corners at their exact times.
    from gcs.checks import flown_from_log
    from mission.items import MAV_CMD_DO_CHANGE_SPEED
    from sitl_mock.flight import FlightModel, FlightParams
    from sitl_mock.frame import GeoFrame, local_frame
    from sitl_mock.log import FlightLogWriter, read_flight_log

    lat0, lon0 = HOME.lat_deg, HOME.lon_deg
    vehicle = local_frame(lat0, lon0)
    plan_frame = GeoFrame(lat0_deg=lat0, lon0_deg=lon0)

    def at(x: float, command: int = MAV_CMD_NAV_WAYPOINT, p1: float = 0.0) -> MissionItem:
        lat, lon = vehicle.to_global_deg(x, 0.0)
        return MissionItem(seq=-1, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=100.0, param1=p1)

    speed = MissionItem(seq=-1, command=MAV_CMD_DO_CHANGE_SPEED, frame=2, param1=1.0, param2=20.0)
    items = [it.with_seq(i) for i, it in enumerate([at(0.0), at(0.0), speed, at(101.0, MAV_CMD_NAV_LOITER_TIME, 3.0), at(141.0)])]
    model = FlightModel(frame=vehicle, params=FlightParams(accel_mps2=float("inf")), start_alt_m=100.0)
    model.load_mission(items)
    path = tmp_path / "flight.jsonl"
    with FlightLogWriter(path, sysid=1, home=(lat0, lon0, 584.0), speedup=1.0, params={}) as log:
        model.start_mission()
        events = model.step(0.0)
        for _ in range(100):
            for ev in events:
                log.event(ev)
            s = model.state
            log.sample(s, *vehicle.to_global_deg(s.x_m, s.y_m))
            events = model.step(0.1)
    flown = flown_from_log(read_flight_log(path), uav_id=1, frame=plan_frame)
    assert flown.arrivals[3] == pytest.approx(101.0 / 20.0, abs=1e-3)
    x = [float(flown.position_at(t)[0]) for t in (2.5, 5.05, 6.5, 8.05, 9.05)]
    # 1e-7 degree rounding of the items: < 1 cm
    assert x == pytest.approx([50.0, 101.0, 101.0, 101.0, 121.0], abs=0.01)


# --- the fence -----------------------------------------------------------------------------


def with_zones(*zones: dict) -> Plan:
    return replace(PLAN, scenario=PLAN.scenario.with_values(area={"nofly": list(zones)}))


def fence_rows(checks: list[Check]) -> dict[str, Check]:
    return {c.subject: c for c in checks if c.name == "fence"}


def test_a_zone_across_the_path_fails_with_the_depth_reached() -> None:
    # UAV 1 flies y = 0 through a 10 m square centred on (100, 0): its deepest sample, (100, 0),
    # is 5 m inside; UAVs 2 and 3 pass 10 m north and south of it (y = +-15).
    plan = with_zones({"name": "tower", "vertices_m": [[95, -5], [105, -5], [105, 5], [95, 5]]})
    rows = fence_rows(run(plan=plan))
    c = rows["zone 'tower'"]
    assert not c.passed and c.lower and c.limit == 5.0  # area.fence_margin_m, the zone having none
    assert c.value == pytest.approx(-5.0)
    assert "uav 1 at t = 10.0 s, inside it by 5.00 m" in c.detail and "2: 10.00, 3: 10.00" in c.detail
    assert rows["site boundary"].passed


def test_a_zone_kept_clear_passes_with_the_measured_clearance() -> None:
    # 4 m north of UAV 1's line, 7 m south of UAV 2's (y = 15): the least is UAV 1's 4 m
    zone = {"name": "mast", "vertices_m": [[95, 4], [105, 4], [105, 8], [95, 8]], "margin_m": 3.0}
    c = fence_rows(run(plan=with_zones(zone)))["zone 'mast'"]
    assert c.passed and c.value == pytest.approx(4.0) and c.limit == 3.0 and "uav 1" in c.detail
    strict = fence_rows(run(plan=with_zones({**zone, "margin_m": 4.5})))["zone 'mast'"]
    assert not strict.passed and strict.value == pytest.approx(4.0)


def test_every_flown_segment_counts_not_only_the_samples() -> None:
    # two samples 100 m apart on either side of a zone: no sample is near it, the segment crosses it
    plan = with_zones({"name": "gap", "vertices_m": [[40, -5], [60, -5], [60, 5], [40, 5]]})
    sparse = replace(perfect(1), t_s=np.array([0.0, 10.0]), xy_m=np.array([[0.0, 0.0], [100.0, 0.0]]))
    c = fence_rows(fence_checks(plan, [sparse]))["zone 'gap'"]
    assert not c.passed and c.value == 0.0
    # a segment passing a corner counts its closest point, not its ends (30 m and more away):
    # (0, 30) -> (100, -10) is the line 2x + 5y = 150, which passes the corner (60, 5) at
    # |120 + 25 - 150| / sqrt(29) = 0.93 m
    corner = replace(sparse, xy_m=np.array([[0.0, 30.0], [100.0, -10.0]]))
    assert fence_rows(fence_checks(plan, [corner]))["zone 'gap'"].value == pytest.approx(5.0 / np.sqrt(29.0))
    # (0, 20) -> (100, -20), 2x + 5y = 100, is at y = 4 at x = 40: it cuts through the zone
    cut = replace(sparse, xy_m=np.array([[0.0, 20.0], [100.0, -20.0]]))
    assert fence_rows(fence_checks(plan, [cut]))["zone 'gap'"].value == 0.0


def test_leaving_the_site_fails_the_site_row_by_how_far_out() -> None:
    # 140 m north of the plan: UAV 1 at y = 140, 10 m beyond the site's edge y = 130
    c = fence_rows(run(perfect(1, shift=np.array([0.0, 140.0]))))["site boundary"]
    assert not c.passed and c.value == pytest.approx(-10.0) and "outside it by 10.00 m" in c.detail


def test_a_breach_the_vehicle_reported_fails_the_zone_it_names() -> None:
    plan = with_zones({"name": "mast", "vertices_m": [[95, 4], [105, 4], [105, 8], [95, 8]], "margin_m": 3.0})
    # the mock names the polygon by its index in the fence: 1 is the first zone (0 the site)
    told = replace(perfect(1), fence_breaches=(FenceReport(t_s=9.9, polygon=1, detail="polygon 1 (exclusion, items 4-7) breached"),))
    rows = fence_rows(run(told, plan=plan))
    assert not rows["zone 'mast'"].passed and rows["zone 'mast'"].value == pytest.approx(4.0)
    assert "uav 1 reported a breach at t = 9.90 s (polygon 1 (exclusion, items 4-7) breached)" in rows["zone 'mast'"].detail
    assert rows["site boundary"].passed


def test_a_breach_reported_without_its_polygon_goes_where_the_track_was() -> None:
    # ArduCopter says "Polygon fence breached": the zone the track is in (within 1 m of) then
    plan = with_zones({"name": "tower", "vertices_m": [[95, -5], [105, -5], [105, 5], [95, 5]]})
    told = replace(perfect(1), fence_breaches=(FenceReport(t_s=9.5, polygon=None, detail="Polygon fence breached"),))
    rows = fence_rows(run(told, plan=plan))
    assert "uav 1 reported a breach at t = 9.50 s (Polygon fence breached)" in rows["zone 'tower'"].detail
    assert "reported" not in rows["site boundary"].detail
    # far from every polygon (an altitude fence, say): a row of its own
    high = replace(perfect(1), fence_breaches=(FenceReport(t_s=2.0, polygon=None, detail="Max Alt fence breached"),))
    rows = fence_rows(run(high, plan=plan))
    assert not rows["vehicle fence"].passed and rows["vehicle fence"].value == 1.0 and "Max Alt fence breached" in rows["vehicle fence"].detail
