"""The geofence end to end over real UDP (127.0.0.1, a port the OS chose): a mock vehicle is
given the plan's fence (`mission.export.fence.fence_items`, uploaded with the mission protocol's
FENCE type) and FENCE_ENABLE 1 by PARAM_SET, flies UAV 1's exported mission of the hand-built
plan (tests/gcs/replay_plans.py: east along y = 0 from (0, 0) to (360, 0)), and the flight is
checked from its records (the mock's log and the link's tlog) by gcs.checks.

With a no-fly zone placed across that path the vehicle reports the breach as ArduCopter does
(STATUSTEXT, FENCE_STATUS, SYS_STATUS's geofence bit; its log names the polygon), brakes, hovers
and lands (FENCE_ACTION 4), and the fence check fails naming the zone; with the zone 12 m to the
side the flight passes it with the clearance measured."""

from __future__ import annotations

import math
import select
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.checks import PlanFrame, fence_checks, flown_from_record
from gcs.link import Link
from gcs.records import EV_FENCE_BREACH, _text_events, read_mock_log, read_tlog
from gcs.tlog import TlogWriter
from mission.export import build_missions
from mission.export.fence import MISSION_TYPE_FENCE, fence_items, fence_polygons
from mission.geo import LocalFrame
from mission.plan import Plan
from mission.protocol import MissionClient
from sitl_mock.commands import EV_FENCE_BREACH as MOCK_BREACH
from sitl_mock.commands import EV_MODE
from sitl_mock.copter import Copter
from sitl_mock.fence import FENCE_TYPE_POLYGON
from sitl_mock.flight import EV_LANDED, FlightParams
from sitl_mock.log import FlightLog, read_flight_log
from sitl_mock.vehicle import VehicleConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay_plans import gentle_plan  # noqa: E402
from mock_support import serving  # noqa: E402

pytestmark = pytest.mark.timeout(120)

SPEEDUP = 50.0
ACCEL = 2.5  # the mock's (and a stock ArduCopter's) WPNAV_ACCEL, m/s^2
BRAKE, LAND = mavlink.COPTER_MODE_BRAKE, mavlink.COPTER_MODE_LAND
GEOFENCE = mavlink.MAV_SYS_STATUS_GEOFENCE
#: Across UAV 1's path between its two hovers (x = 120 and 240), 20 m either side of it.
ACROSS = [[170.0, -10.0], [200.0, -10.0], [200.0, 10.0], [170.0, 10.0]]
#: 12 m north of it, clear of the 5 m margin (area.fence_margin_m).
ASIDE = [[170.0, 12.0], [200.0, 12.0], [200.0, 30.0], [170.0, 30.0]]


def plan_with(zone: list[list[float]]) -> Plan:
    gentle = gentle_plan()
    return replace(gentle, scenario=gentle.scenario.with_values(area={"nofly": [{"name": "mast", "vertices_m": zone}]}))


@dataclass
class Flight:
    log: FlightLog
    log_path: Path
    tlog_path: Path
    seen: list[tuple[float, Any]]  # (wall s, message) from the vehicle


def pump(link: Link, seen: list[tuple[float, Any]], until: Callable[[], bool], timeout_s: float, what: str, on: Callable[[Any], None] = lambda m: None) -> None:
    end = time.monotonic() + timeout_s
    next_hb = 0.0
    while not until():
        now = time.monotonic()
        if now > end:
            raise AssertionError(f"timed out waiting for {what}")
        if now >= next_hb:
            link.heartbeat()
            next_hb = now + 0.5
        select.select([link.fileno()], [], [], 0.01)
        for m in link.receive():
            if m.get_srcSystem() == 1:
                seen.append((time.monotonic(), m))
                on(m)


def transfer(link: Link, seen: list, client: MissionClient, first: list[Any]) -> None:
    """Run one MissionClient operation over the link."""
    for m in first:
        link.send(m)

    def feed(m: Any) -> None:
        for reply in client.receive(m, time.monotonic()):
            link.send(reply)

    def done() -> bool:
        for reply in client.poll(time.monotonic()):
            link.send(reply)
        return client.done

    pump(link, seen, done, 10.0, "the transfer", feed)
    client.result()  # raises the operation's error


def command(link: Link, seen: list, cmd: int, *p: float) -> int:
    params = list(p) + [0.0] * (7 - len(p))
    mark = len(seen)
    link.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *params))

    def acked() -> bool:
        return any(m.get_type() == "COMMAND_ACK" and m.command == cmd for _, m in seen[mark:])

    pump(link, seen, acked, 5.0, f"the ack of command {cmd}")
    return next(m.result for _, m in seen[mark:] if m.get_type() == "COMMAND_ACK" and m.command == cmd)


@contextmanager
def vehicle_at_launch(plan: Plan, tmp_path: Path) -> Iterator[Copter]:
    sc = plan.scenario
    lat, lon = (float(v) for v in LocalFrame.at(sc.area.home).to_wgs84(plan.uavs[0].launch_m))
    vehicle = Copter(
        VehicleConfig(listen="udpin:127.0.0.1:0", sysid=1),
        home=(lat, lon, sc.area.home.alt_m),
        params=FlightParams(accel_mps2=ACCEL),
        speedup=SPEEDUP,
        log_path=tmp_path / "uav1.jsonl",
    )
    # the link carries positions at 2 simulated Hz, SYS_STATUS at 0.4 (wall 100 Hz and 20 Hz)
    vehicle.autopilot.streams.hz.update(position=100.0, sys_status=20.0)
    with serving(vehicle):
        yield vehicle


def fly_uav1(plan: Plan, tmp_path: Path, *, action: int) -> Flight:
    """Upload the plan's fence and UAV 1's mission, enable the fence, take off in GUIDED, start
    the mission, and record until the vehicle has landed and disarmed itself."""
    sc = plan.scenario
    seen: list[tuple[float, Any]] = []
    tlog = TlogWriter(tmp_path / "uav1.tlog")
    with vehicle_at_launch(plan, tmp_path) as vehicle:
        link = Link(f"udpout:127.0.0.1:{vehicle.port}")
        link.tap = tlog.write
        try:
            pump(link, seen, lambda: any(m.get_type() == "HEARTBEAT" for _, m in seen), 5.0, "a heartbeat")
            fence = fence_items(sc)
            client = MissionClient(target_system=1)
            transfer(link, seen, client, client.upload(fence, time.monotonic(), mission_type=MISSION_TYPE_FENCE))
            transfer(link, seen, client, client.upload(build_missions(plan)[0].items, time.monotonic()))
            # what the vehicle stored is the plan's fence, and it is read back as sent
            transfer(link, seen, client, client.download(time.monotonic(), mission_type=MISSION_TYPE_FENCE))
            assert [(it.command, it.x, it.y) for it in client.result().items] == [(it.command, it.x, it.y) for it in fence]
            # FENCE_TYPE before FENCE_ENABLE (AC_Fence derives the enabled fences when ENABLE changes)
            for name, value, ptype in (("FENCE_TYPE", FENCE_TYPE_POLYGON, mavlink.MAV_PARAM_TYPE_INT8), ("FENCE_ACTION", action, mavlink.MAV_PARAM_TYPE_INT8),
                                       ("FENCE_ENABLE", 1, mavlink.MAV_PARAM_TYPE_INT8)):
                mark = len(seen)
                link.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), float(value), ptype))
                pump(link, seen, lambda: any(m.get_type() == "PARAM_VALUE" and m.param_id == name for _, m in seen[mark:]), 5.0, f"{name}'s echo")
                assert [m.param_value for _, m in seen[mark:] if m.get_type() == "PARAM_VALUE" and m.param_id == name] == [float(value)]
            link.send(mavlink.MAVLink_set_mode_message(1, 1, mavlink.COPTER_MODE_GUIDED))
            assert command(link, seen, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
            alt = plan.uavs[0].altitude_m
            assert command(link, seen, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == mavlink.MAV_RESULT_ACCEPTED
            pump(link, seen, lambda: any(m.get_type() == "STATUSTEXT" and m.text == "Takeoff complete" for _, m in seen), 10.0, "the take-off")
            mark = len(seen)
            assert command(link, seen, mavlink.MAV_CMD_MISSION_START) == mavlink.MAV_RESULT_ACCEPTED

            def disarmed() -> bool:  # after touchdown the vehicle disarms itself, and says so
                return any(m.get_type() == "STATUSTEXT" and m.text == "Disarming motors" for _, m in seen[mark:])

            pump(link, seen, disarmed, 30.0, "the landing")
        finally:
            link.close()
            tlog.close()
    return Flight(log=read_flight_log(tmp_path / "uav1.jsonl"), log_path=tmp_path / "uav1.jsonl", tlog_path=tmp_path / "uav1.tlog", seen=seen)


def rows(plan: Plan, record) -> dict:
    flown = flown_from_record(record, frame=PlanFrame.of(plan), propulsion=plan.scenario.propulsion)
    return {c.subject: c for c in fence_checks(plan, [flown])}


def test_a_path_across_a_zone_is_breached_braked_landed_and_fails_the_check(tmp_path: Path) -> None:
    plan = plan_with(ACROSS)
    names = [p.name for p in fence_polygons(plan.scenario)]
    assert names == ["site boundary", "mast"]  # polygon 1 of the fence is the zone
    flight = fly_uav1(plan, tmp_path, action=4)  # brake or land
    log, seen = flight.log, flight.seen
    msgs = [m for _, m in seen]

    # the flight log: one breach, of polygon 1 (an exclusion, items 4-7 after the site's 4)
    (breach,) = [e for e in log.events if e.kind == MOCK_BREACH]
    assert breach.params[:3] == (FENCE_TYPE_POLYGON, 1.0, 0.0) and "polygon 1 (exclusion, items 4-7)" in breach.detail
    # where the vehicle entered the zone: its first tick past x = 170 (in the vehicle's own frame,
    # whose home is the plan's launch point (0, 0) here: the two frames coincide)
    assert 170.0 <= breach.x_m < 170.25 and abs(breach.y_m) < 0.02

    # what the GCS heard: ArduCopter's text, FENCE_STATUS, the geofence sensor unhealthy
    texts = [(m.severity, m.text) for m in msgs if m.get_type() == "STATUSTEXT"]
    assert (mavlink.MAV_SEVERITY_NOTICE, "Polygon fence breached") in texts
    status = [m for m in msgs if m.get_type() == "FENCE_STATUS" and m.breach_status == 1]
    assert status and (status[0].breach_count, status[0].breach_type) == (1, mavlink.FENCE_BREACH_BOUNDARY)
    assert status[0].breach_time == pytest.approx(breach.t_s * 1000.0, abs=1.0)
    enabled = next(k for k, m in enumerate(msgs) if m.get_type() == "FENCE_STATUS")  # sent once a fence is enabled
    sys_status = [m for m in msgs[enabled:] if m.get_type() == "SYS_STATUS"]
    assert all(m.onboard_control_sensors_present & GEOFENCE and m.onboard_control_sensors_enabled & GEOFENCE for m in sys_status)
    assert any(not m.onboard_control_sensors_health & GEOFENCE for m in sys_status)
    beats = [m.custom_mode for m in msgs if m.get_type() == "HEARTBEAT"]
    assert BRAKE in beats and LAND in beats and beats.index(BRAKE) < beats.index(LAND)

    # the physics: braked at 2.5 m/s^2 from the speed at the breach, v^2 / 2a further on, hovered
    # 5 s at rest, landed there from 100 m (90 m at 1.5 m/s, the last 10 m at 0.5 m/s)
    # (the speed of the last sample before the breach: the one after it is braking already)
    v = float(log.speed_mps[log.t_s <= breach.t_s][-1])
    modes = [(e.t_s, e.params[0]) for e in log.events if e.kind == EV_MODE and e.t_s >= breach.t_s]
    (t_brake, m1), (t_land, m2) = modes
    assert (m1, m2) == (BRAKE, LAND) and t_brake == pytest.approx(breach.t_s)
    assert t_land - t_brake == pytest.approx(v / ACCEL + 5.0, abs=0.03)
    (down,) = [e for e in log.events if e.kind == EV_LANDED]
    assert down.x_m - breach.x_m == pytest.approx(v * v / (2 * ACCEL), abs=0.25)
    assert down.t_s - t_land == pytest.approx(90.0 / 1.5 + 10.0 / 0.5, abs=0.05)

    # the check, from the mock's log: the zone's row fails, named, with the depth reached. The
    # track ran along y = 0 from x = 170.2 to its stop near x = 190 in the zone 170..200 x -10..10:
    # from x = 180 on it was 10 m from the zone's nearest edges (y = +-10)
    assert 189.5 < down.x_m < 190.5
    by = rows(plan, read_mock_log(flight.log_path, uav_id=1))
    zone = by["zone 'mast'"]
    assert not zone.passed and zone.value == pytest.approx(-10.0, abs=0.02) and zone.limit == plan.scenario.area.fence_margin_m
    assert "uav 1 reported a breach at t =" in zone.detail and "polygon 1 (exclusion, items 4-7)" in zone.detail
    assert by["site boundary"].passed
    # ... and from the link's record, as from a real vehicle's: ArduCopter's text (and FENCE_STATUS)
    # name no polygon, the track puts the breach in the zone
    tlog = read_tlog(flight.tlog_path, uav_id=1)
    reported = tlog.events_of(EV_FENCE_BREACH)
    assert len(reported) == 1 and reported[0].value is None
    # FENCE_STATUS's breach_time is on the vehicle's clock (the mock's simulated ms): the breach's
    # own time, where the text's receive time is a link's delay later (x 50 at this speed-up)
    assert reported[0].detail.startswith("FENCE_STATUS") and reported[0].t_s + tlog.start_clock_s == pytest.approx(breach.t_s, abs=0.0011)
    by = rows(plan, tlog)
    assert not by["zone 'mast'"].passed and "reported a breach" in by["zone 'mast'"].detail
    assert "reported" not in by["site boundary"].detail and "vehicle fence" not in by


def test_a_flight_clear_of_the_zone_passes_with_the_clearance_measured(tmp_path: Path) -> None:
    plan = plan_with(ASIDE)
    flight = fly_uav1(plan, tmp_path, action=4)
    msgs = [m for _, m in flight.seen]
    assert not [e for e in flight.log.events if e.kind == MOCK_BREACH]
    assert not [m for m in msgs if m.get_type() == "FENCE_STATUS" and m.breach_status]
    assert [m for m in msgs if m.get_type() == "FENCE_STATUS"]  # streamed: the fence is enabled
    assert all(m.onboard_control_sensors_health & GEOFENCE for m in msgs if m.get_type() == "SYS_STATUS")
    (down,) = [e for e in flight.log.events if e.kind == EV_LANDED]
    assert math.hypot(down.x_m - 360.0, down.y_m) < 0.05  # the mission flown to its landing point
    by = rows(plan, read_mock_log(flight.log_path, uav_id=1))
    # along y = 0 (to the centimetre of the mission's 1e-7 degrees) past a zone from y = 12
    assert by["zone 'mast'"].passed and by["zone 'mast'"].value == pytest.approx(12.0, abs=0.02)
    # the site: the sensors' circles, launch and landing points widened by 100 m; UAV 1 launches
    # from (0, 0), 100 m inside its western edge x = -100
    assert by["site boundary"].passed and by["site boundary"].value == pytest.approx(100.0, abs=0.02)


def test_arducopter_fence_texts_are_breach_events() -> None:
    kinds = lambda text: [e.kind for e in _text_events(1.0, text)]  # noqa: E731
    assert EV_FENCE_BREACH in kinds("Polygon fence breached")
    assert EV_FENCE_BREACH in kinds("Max Alt and Polygon fences breached")
    assert EV_FENCE_BREACH not in kinds("Polygon fence auto-enabled")
    assert "fence-cleared" in kinds("Fence breach cleared")
