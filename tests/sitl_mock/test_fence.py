"""sitl_mock.fence against hand-made polygons, and the autopilot's breach handling (fake clock)
against positions and times derived by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.export.fence import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION as EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION as INCLUSION,
    MISSION_TYPE_FENCE,
)
from mission.geometry import distance_to_polygon_m, points_in_polygon
from mission.items import MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MissionItem, deg_to_e7
from sitl_mock.commands import BRAKE, EV_FENCE_BREACH, EV_FENCE_CLEARED, EV_MODE, GUIDED, LAND, RTL, Autopilot
from sitl_mock.fence import (
    FENCE_TYPE_ALT_MAX,
    FENCE_TYPE_CIRCLE,
    FENCE_TYPE_POLYGON,
    Fence,
    FenceParams,
    distance_to_ring_m,
    fence_names,
    point_in_ring,
    polygons_from_items,
)
from sitl_mock.flight import EV_LANDED
from sitl_mock.frame import FlatFrame
from sitl_mock.log import FlightLogWriter, read_flight_log

FRAME = FlatFrame(lat0_deg=-35.363261, lon0_deg=149.165230)
SITE = ((-100.0, -50.0), (300.0, -50.0), (300.0, 50.0), (-100.0, 50.0))
ZONE = ((90.1, -10.0), (130.1, -10.0), (130.1, 10.0), (90.1, 10.0))  # across y = 0, x 90.1..130.1
L_SHAPE = ((0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (10.0, 10.0), (10.0, 20.0), (0.0, 20.0))


def vertices(first: int, ring, command: int) -> list[MissionItem]:
    out = []
    for k, (x, y) in enumerate(ring):
        lat, lon = FRAME.to_global_deg(x, y)
        out.append(MissionItem(seq=first + k, command=command, frame=0, param1=float(len(ring)), x=deg_to_e7(lat), y=deg_to_e7(lon), mission_type=MISSION_TYPE_FENCE))
    return out


def fence_mission(*zones) -> list[MissionItem]:
    items = vertices(0, SITE, INCLUSION)
    for z in zones:
        items += vertices(len(items), z, EXCLUSION)
    return items


def loaded(*zones, **params) -> Fence:
    f = Fence(FenceParams(enable=True, types=FENCE_TYPE_POLYGON, **params))
    f.load(fence_mission(*zones), FRAME.to_local_m)
    return f


# --- geometry ----------------------------------------------------------------------------


def test_inside_and_outside_hand_made_polygons() -> None:
    square = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))
    assert point_in_ring(5, 5, square) and not point_in_ring(15, 5, square) and not point_in_ring(5, -0.1, square)
    # the L's notch (15, 15) is outside, its arms inside
    assert point_in_ring(15, 5, L_SHAPE) and point_in_ring(5, 15, L_SHAPE) and not point_in_ring(15, 15, L_SHAPE)
    assert distance_to_ring_m(5, 20, square) == pytest.approx(10.0)
    assert distance_to_ring_m(5, 3, square) == pytest.approx(3.0)
    assert distance_to_ring_m(13, 14, square) == pytest.approx(5.0)  # the corner (10, 10): a 3-4-5 triangle
    assert distance_to_ring_m(15, 15, L_SHAPE) == pytest.approx(5.0)  # the notch's corner edges
    # the same verdict and distance as the planner's vectorised geometry, off the edges
    rng = np.random.default_rng(7)
    pts = rng.uniform(-5, 25, size=(400, 2)) + 1e-3
    ours = [point_in_ring(x, y, L_SHAPE) for x, y in pts]
    assert ours == list(points_in_polygon(pts, np.array(L_SHAPE)))
    dist = [distance_to_ring_m(x, y, L_SHAPE) for x, y in pts]
    assert dist == pytest.approx(np.abs(distance_to_polygon_m(pts, np.array(L_SHAPE))), abs=1e-9)


def test_fence_names_as_arducopter_writes_them() -> None:
    assert fence_names(FENCE_TYPE_POLYGON) == "Polygon fence"
    assert fence_names(FENCE_TYPE_ALT_MAX | FENCE_TYPE_POLYGON) == "Max Alt and Polygon fences"
    assert fence_names(7) == "Max Alt, Circle and Polygon fences"
    assert fence_names(0) == ""


def test_polygons_from_a_fence_mission_keep_their_order_items_and_kind() -> None:
    polys = polygons_from_items(fence_mission(ZONE, L_SHAPE), FRAME.to_local_m)
    assert [(p.index, p.inclusion, p.first_item, len(p.vertices_m)) for p in polys] == [(0, True, 0, 4), (1, False, 4, 4), (2, False, 8, 6)]
    # through 1e-7 degree integers and back: within a centimetre of the hand-made corners
    assert np.array(polys[2].vertices_m) == pytest.approx(np.array(L_SHAPE), abs=0.01)
    assert polys[1].label == "polygon 1 (exclusion, items 4-7)"
    with pytest.raises(ValueError, match="fence item 4"):
        polygons_from_items(fence_mission(ZONE)[:-1], FRAME.to_local_m)  # the zone lost a vertex


# --- breaches ----------------------------------------------------------------------------


def walk(f: Fence, xs, y: float = 0.0, alt: float = 50.0):
    """(x, check) for every position along y at 1 s a step (t_ms = 1000 k)."""
    return [(x, f.check(x, y, alt, 1000 * k)) for k, x in enumerate(xs)]


def test_a_path_across_a_zone_breaches_where_it_enters_and_clears_where_it_leaves() -> None:
    f = loaded(ZONE)
    xs = 0.2 * np.arange(1000)  # x = 0 .. 199.8, never on an edge (90.1, 130.1)
    found = [(k, x, c) for k, (x, c) in enumerate(walk(f, xs)) if c.anything]
    # enters at the first x past 90.1 (x = 90.2, step 451), leaves at the first past 130.1
    (k1, x1, c1), (k2, x2, c2) = found
    assert (k1, c1.new_breaches, c1.entered, c1.cleared) == (451, FENCE_TYPE_POLYGON, (1,), False)
    assert x1 == pytest.approx(90.2) and c1.distance_m == pytest.approx(0.1, abs=0.01)  # 0.1 m in, +-1 cm rounding
    assert (k2, c2.new_breaches, c2.entered, c2.cleared) == (651, 0, (), True) and x2 == pytest.approx(130.2)
    assert f.breach_count == 1 and f.breach_time_ms == 451_000 and f.breaches == 0


def test_inside_a_zone_breaches_and_outside_the_site_breaches_each_counted() -> None:
    f = loaded(ZONE)
    assert f.check(100.0, 0.0, 50.0, 10).entered == (1,) and f.breach_type() == 3
    assert f.sys_status() == (True, True, False)  # the geofence sensor unhealthy while breached
    assert f.check(200.0, 0.0, 50.0, 20).cleared and f.sys_status() == (True, True, True)
    out = f.check(200.0, 60.0, 50.0, 30)  # 10 m north of the site's edge y = 50
    assert (out.new_breaches, out.entered) == (FENCE_TYPE_POLYGON, (0,)) and out.distance_m == pytest.approx(10.0, abs=0.01)
    assert f.breach_count == 2 and f.breach_time_ms == 30


def test_from_one_zone_into_the_next_is_one_breach_of_the_polygon_fence() -> None:
    # ArduCopter counts a fence type's new breach; the polygons entered are the mock's to name
    f = loaded(ZONE, ((130.0, -10.0), (170.0, -10.0), (170.0, 10.0), (130.0, 10.0)))
    assert f.check(100.0, 0.0, 50.0, 1).new_breaches == FENCE_TYPE_POLYGON
    nxt = f.check(150.0, 0.0, 50.0, 2)
    assert (nxt.new_breaches, nxt.entered, nxt.cleared) == (0, (2,), False)
    assert f.breach_count == 1 and f.breached_polygons == (2,) and f.breach_time_ms == 1


def test_what_is_not_enabled_is_not_checked() -> None:
    f = Fence()  # FENCE_ENABLE 0 (stock)
    f.load(fence_mission(ZONE), FRAME.to_local_m)
    assert not f.check(100.0, 0.0, 50.0, 1).anything and f.breaches == 0
    f.set_params(FenceParams(enable=True, types=FENCE_TYPE_ALT_MAX))  # no polygon bit
    assert not f.check(100.0, 0.0, 50.0, 2).anything
    # As AC_Fence::update: FENCE_TYPE set after FENCE_ENABLE 1 adds no fence until FENCE_ENABLE
    # changes (or a boot) ...
    f.set_params(FenceParams(enable=True, types=FENCE_TYPE_POLYGON))
    assert not f.check(100.0, 0.0, 50.0, 3).anything and f.enabled_fences() == 0
    f.set_params(FenceParams(enable=False, types=FENCE_TYPE_POLYGON))
    f.set_params(FenceParams(enable=True, types=FENCE_TYPE_POLYGON))
    assert f.check(100.0, 0.0, 50.0, 4).entered == (1,)
    # ... and takes away those it no longer configures (the stock 7, then 4: the polygons only)
    g = Fence(FenceParams(enable=True))
    g.load(fence_mission(ZONE), FRAME.to_local_m)
    g.set_params(FenceParams(enable=True, types=FENCE_TYPE_POLYGON))
    assert g.enabled_fences() == FENCE_TYPE_POLYGON
    f.set_params(FenceParams(enable=False, types=FENCE_TYPE_POLYGON))  # disabling clears the breach
    assert f.breaches == 0 and not f.enabled


def test_the_altitude_and_circle_fences_breach_at_their_limits_and_past_a_backup() -> None:
    f = Fence(FenceParams(enable=True, types=FENCE_TYPE_ALT_MAX | FENCE_TYPE_CIRCLE, alt_max_m=100.0, radius_m=300.0))
    assert not f.check(0, 0, 99.9, 1).anything
    assert f.check(0, 0, 100.0, 2).new_breaches == FENCE_TYPE_ALT_MAX
    assert not f.check(0, 0, 119.0, 3).anything  # the backup fence is 20 m above the breach
    assert f.check(0, 0, 120.0, 4).new_breaches == FENCE_TYPE_ALT_MAX and f.breach_count == 2
    assert f.check(0, 0, 50.0, 5).cleared
    assert f.check(180.0, 240.0, 50.0, 6).new_breaches == FENCE_TYPE_CIRCLE  # 300 m from home
    assert f.breach_type() == 3


def test_prearm_refuses_a_vehicle_breaching_or_a_fence_with_nothing_to_enforce() -> None:
    f = loaded(ZONE)
    assert f.prearm_failure(0.0, 0.0, 0.0) is None
    assert f.prearm_failure(100.0, 0.0, 0.0) == "Vehicle breaching Polygon fence"
    assert f.prearm_failure(0.0, 80.0, 0.0) == "Vehicle breaching Polygon fence"  # outside the site
    empty = Fence(FenceParams(enable=True, types=FENCE_TYPE_POLYGON))
    assert empty.prearm_failure(0.0, 0.0, 0.0) == "Fences enabled, but none selected"
    assert not empty.enable(True)  # MAV_CMD_DO_FENCE_ENABLE with nothing present: FAILED
    stock = Fence(FenceParams(enable=True))  # FENCE_TYPE 7: the circle and altitude are present
    assert stock.prearm_failure(0.0, 0.0, 0.0) is None
    bad = Fence(FenceParams(enable=True, types=FENCE_TYPE_POLYGON))
    bad.load(fence_mission(ZONE)[:-1], FRAME.to_local_m)
    assert bad.invalid and bad.prearm_failure(0.0, 0.0, 0.0) == "Polygon fence(s) invalid"


# --- the autopilot: what a breach does (fake clock) -----------------------------------------

GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
ALT = 50.0


def decoded(msg):
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(GCS)))


def command(ap: Autopilot, cmd: int, *p: float, now: float) -> list:
    params = list(p) + [0.0] * (7 - len(p))
    return ap.handle_message(decoded(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *params)), now)


def at(seq: int, x: float, y: float, command: int = MAV_CMD_NAV_WAYPOINT) -> MissionItem:
    lat, lon = FRAME.to_global_deg(x, y)
    return MissionItem(seq=seq, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=ALT)


#: East along y = 0 to (200, 0) and land there: through the zone, x 90.1..130.1.
MISSION = [
    MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
    MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=ALT),
    at(2, 0, 0),
    at(3, 200, 0),
    at(4, 200, 0, MAV_CMD_NAV_LAND),
]


def fly(tmp_path, action: int, *, zones=(ZONE,)):
    """Take off in GUIDED, start the mission, run until the vehicle disarms: the autopilot, what
    it sent (message, simulated time) and its flight log."""
    log = FlightLogWriter(tmp_path / "f.jsonl", sysid=1, home=(FRAME.lat0_deg, FRAME.lon0_deg, 584.0), speedup=10.0, params={})
    ap = Autopilot(sysid=1, frame=FRAME, home=(FRAME.lat0_deg, FRAME.lon0_deg, 584.0), now_s=0.0, speedup=10.0, log=log)
    ap.streams.hz["sys_status"] = 20.0  # every 0.5 simulated s (the stock 1 Hz is 10 s here)
    ap.mission_accepted(MISSION, 0.0)
    ap.fence_accepted(fence_mission(*zones), 0.0)
    ap.set_fence_params(FenceParams(enable=True, types=FENCE_TYPE_POLYGON, action=action))
    out = []

    def sent(msgs) -> None:
        out.extend((m, ap.flight.t_s) for m in msgs)

    sent(ap.handle_message(decoded(mavlink.MAVLink_set_mode_message(1, 1, GUIDED)), 0.0))
    sent(command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=0.0))
    sent(command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT, now=0.0))
    now = 0.0
    while now < 2.2:  # 22 s simulated: 20 s of climbing at 2.5 m/s
        now += 0.05
        sent(ap.step(now))
    sent(command(ap, mavlink.MAV_CMD_MISSION_START, now=now))
    while ap.armed and now < 60.0:
        now += 0.05
        sent(ap.step(now))
    ap.close(now)
    return ap, out, read_flight_log(tmp_path / "f.jsonl")


def texts(out) -> list[str]:
    return [m.text for m, _ in out if m.get_type() == "STATUSTEXT"]


def of_type(out, kind: str) -> list:
    return [(m, t) for m, t in out if m.get_type() == kind]


#: The mission starts at rest at (0, 0) and speeds up at 2.5 m/s^2 to 10 m/s (20 m, 4 s), then
#: cruises 0.2 m a 0.02 s tick: the first tick inside the zone is at x = 90.2, 4 + 70.2 / 10 =
#: 11.02 s after the start. Braking from 10 m/s at 2.5 m/s^2 takes 4 s and 20 m: the vehicle
#: stops at x = 110.2, inside the zone.
BREACH_X = 90.2
BREACH_AFTER_START_S = 11.02
STOP_X = 110.2


def breach_of(log) -> tuple[float, float]:
    (ev,) = [e for e in log.events if e.kind == EV_FENCE_BREACH]
    assert ev.params[:3] == (FENCE_TYPE_POLYGON, 1.0, 0.0)  # polygon 1 of the fence, an exclusion
    return ev.t_s, ev.x_m


@pytest.mark.parametrize("action", [0, 1, 2, 4])
def test_a_breach_is_reported_as_arducopter_reports_it(tmp_path, action: int) -> None:
    ap, out, log = fly(tmp_path, action)
    start = log.mission_start_s
    t_breach, x_breach = breach_of(log)
    # the first tick past x = 90 (ticks of 0.02 s move 0.2 m)
    assert x_breach == pytest.approx(BREACH_X, abs=1e-6) and t_breach - start == pytest.approx(BREACH_AFTER_START_S, abs=1e-6)
    assert "Polygon fence breached" in texts(out)
    # FENCE_STATUS: at once with the breach, then with SYS_STATUS while breached
    status = [(m, t) for m, t in of_type(out, "FENCE_STATUS") if m.breach_status == 1]
    assert status and status[0][1] == pytest.approx(t_breach, abs=0.6)
    first = status[0][0]
    assert (first.breach_count, first.breach_type, first.breach_time) == (1, mavlink.FENCE_BREACH_BOUNDARY, round(t_breach * 1000))
    sys = [(m, t) for m, t in of_type(out, "SYS_STATUS")]
    fence_bit = mavlink.MAV_SYS_STATUS_GEOFENCE
    assert all(m.onboard_control_sensors_present & fence_bit for m, _ in sys)
    unhealthy = [t for m, t in sys if not m.onboard_control_sensors_health & fence_bit]
    assert unhealthy and min(unhealthy) >= t_breach
    # report only: not "enabled" in SYS_STATUS (ArduPilot's sys_status_enabled)
    assert all(bool(m.onboard_control_sensors_enabled & fence_bit) == (action != 0) for m, _ in sys)


def test_report_only_flies_on_through_the_zone(tmp_path) -> None:
    ap, out, log = fly(tmp_path, 0)
    assert "Fence breach cleared" in texts(out) and ap.flight.mission_complete
    (cleared,) = [e for e in log.events if e.kind == EV_FENCE_CLEARED]
    assert cleared.x_m == pytest.approx(130.2, abs=1e-6)  # the first tick past the zone's far side
    (landed,) = [e for e in log.events if e.kind == EV_LANDED]
    assert landed.x_m == pytest.approx(200.0, abs=0.01)


def test_always_land_brakes_and_lands_in_the_zone(tmp_path) -> None:
    ap, out, log = fly(tmp_path, 2)
    t_breach, x_breach = breach_of(log)
    modes = [(e.t_s, e.params[0]) for e in log.events if e.kind == EV_MODE]
    assert modes[-1] == (pytest.approx(t_breach), LAND)
    (landed,) = [e for e in log.events if e.kind == EV_LANDED]
    assert landed.x_m == pytest.approx(STOP_X, abs=1e-6)
    # 4 s of braking, then 40 m at 1.5 m/s and the last 10 m at 0.5 m/s: 4 + 26.67 + 20 s
    assert landed.t_s - t_breach == pytest.approx(4.0 + 40.0 / 1.5 + 20.0, abs=0.05)
    assert not ap.armed and "Fence breach cleared" not in texts(out)


def test_brake_or_land_stops_hovers_then_lands_where_it_stopped(tmp_path) -> None:
    ap, out, log = fly(tmp_path, 4)
    t_breach, x_breach = breach_of(log)
    modes = [(e.t_s, e.params[0]) for e in log.events if e.kind == EV_MODE]
    brake, land = modes[-2:]
    assert brake == (pytest.approx(t_breach), BRAKE)
    # at rest 4 s after the breach, then FENCE_BRAKE_HOVER_S (5 s) of hover, then LAND
    assert land[1] == LAND and land[0] - t_breach == pytest.approx(4.0 + 5.0, abs=0.05)
    (landed,) = [e for e in log.events if e.kind == EV_LANDED]
    assert landed.x_m == pytest.approx(STOP_X, abs=1e-6) and abs(landed.y_m) < 1e-6
    assert landed.t_s - land[0] == pytest.approx(40.0 / 1.5 + 20.0, abs=0.05)


def test_rtl_or_land_returns_home_through_the_zone_and_lands(tmp_path) -> None:
    ap, out, log = fly(tmp_path, 1)
    t_breach, _ = breach_of(log)
    modes = [(e.t_s, e.params[0]) for e in log.events if e.kind == EV_MODE]
    assert modes[-1] == (pytest.approx(t_breach), RTL)
    # back through the zone it never left: one breach, cleared on the way home: from rest at
    # x = 110.2, 20 m (4 s) to 10 m/s at x = 90.2, then the next tick, x = 90.0, is out
    (cleared,) = [e for e in log.events if e.kind == EV_FENCE_CLEARED]
    assert cleared.x_m == pytest.approx(90.0, abs=1e-6) and cleared.t_s - t_breach == pytest.approx(4.0 + 4.0 + 0.02, abs=1e-6)
    (home,) = [e for e in log.events if e.kind == "rtl_home"]
    # brake 4 s; 110.2 m home from rest: 4 s to 10 m/s, 70.2 m at 10 m/s, 4 s to a stop
    assert home.t_s - t_breach == pytest.approx(4.0 + 4.0 + 7.02 + 4.0, abs=1e-6) and math.hypot(home.x_m, home.y_m) < 1e-6
    (landed,) = [e for e in log.events if e.kind == EV_LANDED]
    # RTL_LOIT_TIME 5 s over home, then the landing (from 50 m, above RTL_ALT: no climb)
    assert landed.t_s - home.t_s == pytest.approx(5.0 + 40.0 / 1.5 + 20.0, abs=0.05)
    assert texts(out).count("Polygon fence breached") == 1 and not ap.armed


def test_arming_inside_a_zone_is_refused_and_a_forced_arm_is_not(tmp_path) -> None:
    ap = Autopilot(sysid=1, frame=FRAME, home=(FRAME.lat0_deg, FRAME.lon0_deg, 584.0), now_s=0.0)
    ap.mission_accepted(MISSION, 0.0)
    around_home = ((-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0))
    ap.fence_accepted(fence_mission(around_home), 0.0)
    ap.set_fence_params(FenceParams(enable=True, types=FENCE_TYPE_POLYGON))
    ap.handle_message(decoded(mavlink.MAVLink_set_mode_message(1, 1, GUIDED)), 0.0)
    out = command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=0.1)
    (ack,) = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert ack.result == mavlink.MAV_RESULT_FAILED and not ap.armed
    assert [m.text for m in out if m.get_type() == "STATUSTEXT"] == ["PreArm: Vehicle breaching Polygon fence"]
    # SYS_STATUS's pre-arm bit says so too
    sys = [m for m in ap.step(0.2) if m.get_type() == "SYS_STATUS"]
    assert sys and not sys[0].onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    # the fence switched off at run time (MAV_CMD_DO_FENCE_ENABLE 0): arming goes through
    (ack,) = [m for m in command(ap, mavlink.MAV_CMD_DO_FENCE_ENABLE, 0, now=0.3) if m.get_type() == "COMMAND_ACK"]
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=0.4)
    assert ap.armed


def test_rtl_below_rtl_alt_climbs_then_returns_hovers_and_lands() -> None:
    from sitl_mock.flight import EV_LAND_START, EV_RTL_HOME, FlightModel

    # at rest 10 m up, 50 m east of home: climb to RTL_ALT 15 m (5 m at 2.5 m/s: 2 s), home from
    # rest (4 s to 10 m/s over 20 m, 10 m at 10 m/s, 4 s to a stop: 9 s), RTL_LOIT_TIME 5 s,
    # then 5 m at 1.5 m/s and the last 10 m at 0.5 m/s
    model = FlightModel(frame=FRAME, start_m=(50.0, 0.0), start_alt_m=10.0)
    model.rtl()
    events = model.step(60.0)
    at = {e.kind: e for e in events}
    assert at[EV_RTL_HOME].t_s == pytest.approx(2.0 + 9.0, abs=1e-6) and at[EV_RTL_HOME].alt_m == pytest.approx(15.0)
    assert math.hypot(at[EV_RTL_HOME].x_m, at[EV_RTL_HOME].y_m) < 1e-9
    assert at[EV_LAND_START].t_s == pytest.approx(11.0 + 5.0, abs=0.021)  # the hover ends at a tick
    assert at[EV_LANDED].t_s - at[EV_LAND_START].t_s == pytest.approx(5.0 / 1.5 + 10.0 / 0.5, abs=0.021)
    assert not model.airborne


def test_the_fence_parameters_are_arducopters_and_ranged() -> None:
    from sitl_mock.params import ParamStore, fence_params

    store = ParamStore(sysid=1, compid=1)
    assert fence_params(store) == FenceParams()  # FENCE_ENABLE 0, FENCE_TYPE 7, FENCE_ACTION 1, 2 m, 100 m, 300 m
    assert store.set("FENCE_TYPE", 4, mavlink.MAV_PARAM_TYPE_INT8) is None
    assert store.set("FENCE_ENABLE", 1, mavlink.MAV_PARAM_TYPE_INT8) is None
    assert store.set("FENCE_ACTION", 4) is None  # sent as REAL32, as MAVProxy sends every value
    assert fence_params(store) == FenceParams(enable=True, types=4, action=4)
    assert store.set("FENCE_MARGIN", 0.5) == "FENCE_MARGIN 0.5 not in 1..10"
    assert store.set("FENCE_ACTION", 6) == "FENCE_ACTION 6 not in 0..5"
