"""Copter timing of exported missions (a scenario with a finite uavs.max_accel_mps2): every leg
timed with mission.export.copter_legs, a whole-second hold at each POP, and the UAVs leaving
each POP together. Flown by sitl_mock's pure flight model with the ArduCopter leg model."""

import dataclasses

import numpy as np
import pytest
from export_plans import synthetic_plan

from mission.export.copter_legs import copter_for
from mission.export.copter_timing import MAX_EARLY_S, retime_for_copter
from mission.export.items import build_missions
from mission.export.thinning import MIN_COMMAND_SPEED_MPS, ThinnedPath, Vertex
from mission.items import MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT


@pytest.fixture(scope="module")
def copter_plan_and_missions():
    p = synthetic_plan(slots=50, slot_s=8.0)  # slow enough for a copter (<= 10 m/s, jerk 1 m/s^3)
    sc = dataclasses.replace(p.scenario, uavs=dataclasses.replace(p.scenario.uavs, max_accel_mps2=2.5))
    plan = dataclasses.replace(p, scenario=sc)
    return plan, build_missions(plan)


def _pop_vertices(plan, m):
    pops = {s.pop.slot for s in plan.sensors if s.pop}
    return [v for v in m.path.vertices if v.index in pops]


def test_pop_holds_are_whole_seconds(copter_plan_and_missions):
    plan, missions = copter_plan_and_missions
    for m in missions:
        holds = [it.param1 for it in m.items if it.command == MAV_CMD_NAV_LOITER_TIME]
        assert holds and all(h >= 1 and h == int(h) for h in holds)
        for v in _pop_vertices(plan, m):
            assert v.hold_s >= 1 and v.hold_s == int(v.hold_s)  # every POP is held


def test_copter_model_leaves_pops_on_time_and_together(copter_plan_and_missions):
    plan, missions = copter_plan_and_missions
    times = plan.times_s()
    leave: dict[int, list[float]] = {}
    for m in missions:
        for v in _pop_vertices(plan, m):
            if v.depart_index == v.index:  # not a hover through the POP
                assert abs(v.depart_s - times[v.index]) <= 1.0
                leave.setdefault(v.index, []).append(v.depart_s)
    assert leave
    for ts in leave.values():
        assert max(ts) - min(ts) <= 1.0


def test_mock_flight_matches_the_copter_timing(copter_plan_and_missions):
    from sitl_mock.arducopter import ArduCopterLegModel
    from sitl_mock.flight import EV_ARRIVED, FlightModel, FlightParams
    from sitl_mock.frame import local_frame

    plan, missions = copter_plan_and_missions
    home = plan.scenario.area.home
    m = missions[1]
    fm = FlightModel(
        frame=local_frame(home.lat_deg, home.lon_deg),
        params=FlightParams(accel_mps2=2.5),
        leg_model=ArduCopterLegModel(accel_mps2=2.5),
        start_m=tuple(plan.uavs[1].positions_m[0]),
        start_alt_m=m.items[2].z,
    )
    fm.load_mission(list(m.items))
    fm.start_mission()
    arrived: dict[int, float] = {}
    while fm.state.mission_running and fm.state.t_s < 2000:
        for e in fm.step(1.0):
            if e.kind == EV_ARRIVED:
                arrived.setdefault(e.seq, e.t_s)
    nav = [i for i, it in enumerate(m.items) if i >= 2 and it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME)]
    t0 = arrived[2]
    # A window opening at a hover adds a waypoint before its loiter: compare the vertices one
    # to one only where the counts agree up to there (nav items at distinct places).
    flown = np.array([arrived[i] - t0 for i in nav[: len(m.path.vertices)]])
    predicted = np.array([v.arrival_s for v in m.path.vertices[: len(flown)]])
    pops = {s.pop.slot for s in plan.sensors if s.pop}
    at_pops = [k for k, v in enumerate(m.path.vertices[: len(flown)]) if v.index in pops]
    assert at_pops
    assert np.abs(flown[at_pops] - predicted[at_pops]).max() <= 1.0


def test_predict_times_with_the_copter_law_matches_the_export(copter_plan_and_missions):
    from mission.export.copter_legs import CopterLegs
    from mission.export.thinning import predict_times

    plan, missions = copter_plan_and_missions
    for m in missions:
        pt = predict_times(m.items, copter=CopterLegs(accel_mps2=2.5))
        nav = [i for i, it in enumerate(m.items) if i >= 2 and it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME)]
        if len(nav) != len(m.path.vertices):
            continue  # a window opening at a hover adds a waypoint: not one to one
        predicted = np.array([pt.arrival_s[i] for i in nav])
        exported = np.array([v.arrival_s for v in m.path.vertices])
        # Geodesic vs local legs and the look-ahead's speeds: a tenth of a second at most.
        assert np.abs(predicted - exported).max() <= 0.25
        # Constant-speed timing would be far off (the copter ramps at every stop).
        assert np.abs(predict_times(m.items).arrival_s[nav] - exported).max() > 1.0


def test_the_predicted_flight_is_where_the_mock_flies(copter_plan_and_missions):
    """The track the copter timing predicts (ThinnedPath.predicted_at: what gcs plan reports
    against range and separation) follows the mock's flight model within a few metres, and
    sits on every kept point at its predicted arrival."""
    from sitl_mock.arducopter import ArduCopterLegModel
    from sitl_mock.flight import EV_MISSION_START, FlightModel, FlightParams
    from sitl_mock.frame import local_frame

    plan, missions = copter_plan_and_missions
    home = plan.scenario.area.home
    for n in (0, 1):
        m = missions[n]
        for v in m.path.vertices[1:]:
            assert np.allclose(m.path.predicted_at(np.array([v.arrival_s]))[0], v.position_m, atol=1e-6)
        fm = FlightModel(
            frame=local_frame(home.lat_deg, home.lon_deg),
            params=FlightParams(accel_mps2=2.5),
            leg_model=ArduCopterLegModel(accel_mps2=2.5),
            start_m=tuple(plan.uavs[n].positions_m[0]),
            start_alt_m=m.items[2].z,
        )
        fm.load_mission(list(m.items))
        fm.start_mission()
        t_start = None
        samples = []
        while fm.state.mission_running and fm.state.t_s < 2000:
            for e in fm.step(0.5):
                if e.kind == EV_MISSION_START and t_start is None:
                    t_start = e.t_s
            if t_start is not None:
                samples.append((fm.state.t_s - t_start, fm.state.x_m, fm.state.y_m))
        s = np.array(samples)
        s = s[s[:, 0] <= m.path.vertices[-1].arrival_s]
        # The mock's frame is its own home (the launch point); the plan's is the scenario home.
        flown = s[:, 1:] - s[0, 1:] + plan.uavs[n].positions_m[0]
        err = np.linalg.norm(m.path.predicted_at(s[:, 0]) - flown, axis=1)
        assert s.shape[0] > 100 and err.max() <= 3.0, f"uav {n + 1}: predicted {err.max():.2f} m from the mock's flight"


def _straight_path(points_m: list[tuple[float, float]], slots: list[int]) -> ThinnedPath:
    verts = tuple(
        Vertex(index=i, depart_index=i, position_m=np.array(p, float), hold_s=0.0, speed_mps=None, arrival_s=float(i), depart_s=float(i))
        for p, i in zip(points_m, slots)
    )
    return ThinnedPath(vertices=verts, max_position_error_m=0.0, max_time_error_s=0.0, over_tolerance=0)


def test_a_leg_too_fast_after_a_slow_one_is_entered_early() -> None:
    """40 m in 10 s from rest (a 5.2 m/s leg), then 77.5 m in 8 s. From 5.2 m/s a copter at
    2.5 m/s^2 and 1 m/s^3 reaches 10 m/s in 2 sqrt(4.8 / 1) = 4.4 s over (5.2 + 10) / 2 * 4.4 =
    33 m, and flies the other 44 m in 4.4 s: 8.8 s, 0.8 s late. Aimed early at the slow leg's
    end, it is early there by at most MAX_EARLY_S and later by as much less."""
    path = _straight_path([(0.0, 0.0), (40.0, 0.0), (117.5, 0.0), (200.0, 0.0)], [0, 10, 18, 28])
    times = np.arange(29.0)

    def errors(max_early_s: float, pops: tuple[int, ...] = (), keep: tuple[int, ...] = ()) -> list[float]:
        out = retime_for_copter(path, times, list(pops), model=copter_for(2.5, 1.0), min_speed_mps=MIN_COMMAND_SPEED_MPS,
                                command_cap_mps=10.0, max_early_s=max_early_s, keep_on_time=keep)
        return [v.arrival_s - times[v.index] for v in out.vertices[1:]]

    plain = errors(0.0)
    assert abs(plain[0]) < 0.05 and plain[1] == pytest.approx(0.8, abs=0.1)
    spread = errors(MAX_EARLY_S)
    assert -MAX_EARLY_S - 0.02 <= spread[0] < -0.2
    assert spread[1] < plain[1] - 0.3
    assert max(abs(e) for e in spread) < max(abs(e) for e in plain) - 0.3
    # A wake-up there (0.5 s allowed) stays on time, and the leg after it is as late as before.
    kept = errors(MAX_EARLY_S, keep=(10,))
    assert abs(kept[0]) < 0.05 and kept[1] == pytest.approx(plain[1], abs=0.02)
    # A POP there is a hold (whole seconds), timed by the hold rule alone: the aim changes nothing.
    assert errors(MAX_EARLY_S, pops=(10,)) == errors(0.0, pops=(10,))
    held = retime_for_copter(path, times, [10], model=copter_for(2.5, 1.0), min_speed_mps=MIN_COMMAND_SPEED_MPS, command_cap_mps=10.0)
    assert held.vertices[1].hold_s >= 1.0 and float(held.vertices[1].hold_s).is_integer()
