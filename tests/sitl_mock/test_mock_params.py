"""sitl_mock.params: the mock copter answers the parameter protocol like ArduPilot over real UDP
on 127.0.0.1 (OS-chosen port), and what a GCS sets reaches its flight."""

from __future__ import annotations

import select
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link
from mission.export.params import top_speed_mps
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MissionItem, deg_to_e7
from sitl_mock.copter import Copter
from sitl_mock.flight import FlightModel, FlightParams
from sitl_mock.frame import FlatFrame
from sitl_mock.params import ARDUCOPTER_PARAMS, ParamLegModel, ParamStore, configure_flight
from sitl_mock.vehicle import VehicleConfig

pytestmark = pytest.mark.timeout(30)

REAL32, INT16, UINT8 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT8
NAMES = sorted(s.name for s in ARDUCOPTER_PARAMS)



@pytest.fixture
def copter() -> Iterator[tuple[Copter, Link]]:
    vehicle = Copter(VehicleConfig(listen="udpin:127.0.0.1:0", sysid=2))
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    link = Link(f"udpout:127.0.0.1:{vehicle.port}")
    try:
        yield vehicle, link
    finally:
        link.close()
        vehicle.stop()
        thread.join(5)
        vehicle.close()


def exchange(link: Link, msg: Any, until: Callable[[list[Any]], bool], timeout_s: float = 2.0) -> list[Any]:
    """Send msg (after our heartbeat, so the vehicle knows us); collect replies until until(seen)."""
    link.heartbeat()
    link.send(msg)
    seen: list[Any] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not until(seen):
        select.select([link.fileno()], [], [], 0.02)
        seen += [m for m in link.receive() if m.get_type() in ("PARAM_VALUE", "STATUSTEXT")]
    return seen


def values(seen: list[Any]) -> list[Any]:
    return [m for m in seen if m.get_type() == "PARAM_VALUE"]


def got_value(name: str) -> Callable[[list[Any]], bool]:
    return lambda seen: any(m.param_id == name for m in values(seen))


def param_set(name: str, value: float, param_type: int = REAL32, target: int = 2) -> Any:
    return mavlink.MAVLink_param_set_message(target, 1, name.encode(), value, param_type)


def read(name: str = "", index: int = -1, target: int = 2) -> Any:
    return mavlink.MAVLink_param_request_read_message(target, 1, name.encode(), index)


def test_list_and_read_by_name_or_index(copter: tuple[Copter, Link]) -> None:
    _, link = copter
    seen = values(exchange(link, mavlink.MAVLink_param_request_list_message(2, 1), lambda s: len(values(s)) >= len(NAMES)))
    assert [m.param_id for m in seen] == NAMES
    assert {m.param_count for m in seen} == {len(NAMES)} and [m.param_index for m in seen] == list(range(len(NAMES)))
    assert {m.get_srcSystem() for m in seen} == {2}
    [speed] = values(exchange(link, read("WPNAV_SPEED"), got_value("WPNAV_SPEED")))
    assert (speed.param_value, speed.param_type, speed.param_index) == (1000.0, REAL32, NAMES.index("WPNAV_SPEED"))
    [first] = values(exchange(link, read(index=0), got_value(NAMES[0])))
    assert (first.param_id, first.param_value, first.param_type) == ("ANGLE_MAX", 3000.0, INT16)
    # unknown names and indices, and other systems, get no answer (ArduPilot's behaviour)
    assert values(exchange(link, read("NO_SUCH_PARAM"), lambda s: False, timeout_s=0.3)) == []
    assert values(exchange(link, read(index=len(NAMES)), lambda s: False, timeout_s=0.3)) == []
    assert values(exchange(link, read("WPNAV_SPEED", target=7), lambda s: False, timeout_s=0.3)) == []


def test_set_stores_and_echoes_with_the_parameters_own_type(copter: tuple[Copter, Link]) -> None:
    vehicle, link = copter
    [echo] = values(exchange(link, param_set("WPNAV_SPEED", 1234.5), got_value("WPNAV_SPEED")))
    assert (echo.param_value, echo.param_type) == (1234.5, REAL32)
    # ANGLE_MAX sent as REAL32, as MAVProxy's `param load` does: stored, echoed as INT16
    [echo] = values(exchange(link, param_set("ANGLE_MAX", 4500.0), got_value("ANGLE_MAX")))
    assert (echo.param_value, echo.param_type) == (4500.0, INT16)
    [back] = values(exchange(link, read("WPNAV_SPEED"), got_value("WPNAV_SPEED")))
    assert back.param_value == 1234.5
    # SCR_ENABLE reads as INT8 but its PARAM_SET is echoed as REAL32, as ArduCopter 4.7 does
    [back] = values(exchange(link, read("SCR_ENABLE"), got_value("SCR_ENABLE")))
    assert back.param_type == mavlink.MAV_PARAM_TYPE_INT8
    [echo] = values(exchange(link, param_set("SCR_ENABLE", 1.0), got_value("SCR_ENABLE")))
    assert (echo.param_value, echo.param_type) == (1.0, REAL32)
    assert vehicle.parameters.set_by_gcs == {"WPNAV_SPEED", "ANGLE_MAX", "SCR_ENABLE"}


@pytest.mark.parametrize(
    ("name", "value", "param_type", "why"),
    [
        ("WPNAV_SPEED", 2500.0, REAL32, "WPNAV_SPEED 2500 not in 10..2000"),
        ("WPNAV_ACCEL", 20.0, REAL32, "WPNAV_ACCEL 20 not in 50..500"),
        ("ANGLE_MAX", 4500.5, REAL32, "ANGLE_MAX takes whole numbers"),
        ("ANGLE_MAX", 9000.0, INT16, "ANGLE_MAX 9000 not in 1000..8000"),
        ("ANGLE_MAX", 45.0, UINT8, "ANGLE_MAX is type 4, sent as type 1"),
        ("FORMAT_VERSION", 7.0, INT16, "FORMAT_VERSION is read-only"),
    ],
)
def test_a_refused_set_says_why_and_echoes_the_kept_value(copter: tuple[Copter, Link], name: str, value: float, param_type: int, why: str) -> None:
    vehicle, link = copter
    kept = vehicle.parameters.values[name]
    seen = exchange(link, param_set(name, value, param_type), lambda s: got_value(name)(s) and any(m.get_type() == "STATUSTEXT" for m in s))
    [echo] = values(seen)
    assert echo.param_value == kept
    assert any(m.get_type() == "STATUSTEXT" and m.text.startswith(f"Param denied: {why}"[:50]) for m in seen)
    assert vehicle.parameters.values[name] == kept and name not in vehicle.parameters.set_by_gcs


def test_unknown_names_nan_and_other_targets_are_ignored_silently(copter: tuple[Copter, Link]) -> None:
    vehicle, link = copter
    for msg in (param_set("NO_SUCH_PARAM", 1.0), param_set("WPNAV_SPEED", float("nan")), param_set("WPNAV_SPEED", 1500.0, target=9)):
        assert exchange(link, msg, lambda s: False, timeout_s=0.25) == []
    assert vehicle.parameters.values["WPNAV_SPEED"] == 1000.0


# --- the flight -------------------------------------------------------------------------------

FRAME = FlatFrame(lat0_deg=-35.363261, lon0_deg=149.165230)


def straight(speed_mps: float) -> list[MissionItem]:
    """Home, DO_CHANGE_SPEED, a 1000 m leg east (the SITL `straight` mission, flown from altitude)."""
    lat, lon = FRAME.to_global_deg(1000.0, 0.0)
    return [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0, x=deg_to_e7(FRAME.lat0_deg), y=deg_to_e7(FRAME.lon0_deg)),
        MissionItem(seq=1, command=MAV_CMD_DO_CHANGE_SPEED, frame=2, param1=1.0, param2=speed_mps, param3=-1.0),
        MissionItem(seq=2, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(lat), y=deg_to_e7(lon), z=100.0),
    ]


def fly(store: ParamStore, *, seconds: float, speed_mps: float = 30.0) -> list[float]:
    """Speeds every second of the straight mission flown from a hover at 100 m."""
    flight = FlightModel(frame=FRAME, params=FlightParams(accel_mps2=2.5), start_alt_m=100.0)
    configure_flight(flight, store)
    store.on_change = lambda name, value: configure_flight(flight, store)
    flight.load_mission(straight(speed_mps))
    flight.start_mission()
    out = []
    for _ in range(int(seconds)):
        flight.step(1.0)
        out.append(flight.state.speed_mps)
    return out


def test_flight_is_unchanged_until_a_gcs_sets_a_parameter() -> None:
    store = ParamStore(sysid=1, compid=1)
    speeds = fly(store, seconds=20)
    assert max(speeds) == pytest.approx(30.0)  # as written: no cap, 2.5 m/s^2 for 12 s
    assert speeds[1] == pytest.approx(5.0)


def test_angle_max_caps_the_speed_at_its_lean_limited_top_speed() -> None:
    store = ParamStore(sysid=1, compid=1)
    assert store.set("ANGLE_MAX", 3000.0, INT16) is None  # the stock lean, set explicitly
    assert max(fly(store, seconds=20)) == pytest.approx(10.34, abs=1e-6)  # the SITL straight flight
    assert store.set("ANGLE_MAX", 4500.0) is None
    assert max(fly(store, seconds=20)) == pytest.approx(15.24, abs=1e-6)
    assert store.speed_cap_mps == pytest.approx(top_speed_mps(45.0))


def test_wpnav_accel_and_speed_reach_the_flight() -> None:
    store = ParamStore(sysid=1, compid=1)
    assert store.set("WPNAV_ACCEL", 100.0) is None and store.set("WPNAV_SPEED", 1500.0) is None
    flight = FlightModel(frame=FRAME, params=FlightParams(accel_mps2=2.5), start_alt_m=100.0)
    configure_flight(flight, store)
    assert isinstance(flight.leg_model, ParamLegModel)
    assert (flight.params.accel_mps2, flight.params.default_speed_mps) == (1.0, 15.0)
    speeds = fly(store, seconds=3)
    assert speeds[:3] == pytest.approx([1.0, 2.0, 3.0])  # 1 m/s^2 from rest, not the 2.5 built in
    # configuring twice wraps once
    configure_flight(flight, store)
    assert not isinstance(flight.leg_model.inner, ParamLegModel)


def test_copter_routes_param_messages_and_seeds_from_its_options() -> None:
    vehicle = Copter(VehicleConfig(listen="udpin:127.0.0.1:0", sysid=1), params=replace(FlightParams(), default_speed_mps=7.0, accel_mps2=3.0))
    try:
        # what the vehicle was started with is what it reports, without counting as set
        assert vehicle.parameters.values["WPNAV_SPEED"] == 700.0 and vehicle.parameters.values["WPNAV_ACCEL"] == 300.0
        assert vehicle.parameters.set_by_gcs == set()
        assert isinstance(vehicle.autopilot.flight.leg_model, ParamLegModel)
        vehicle.handle_message(param_set("WPNAV_ACCEL", 150.0, target=1), 0.0)
        assert vehicle.autopilot.flight.params.accel_mps2 == 1.5
    finally:
        vehicle.close()


def test_wpnav_speed_set_after_boot_is_the_speed_of_the_next_mission() -> None:
    # A mission with no DO_CHANGE_SPEED flies at WPNAV_SPEED; one set by a GCS after the model
    # was built counts from the next AUTO start, as on ArduCopter.
    flight = FlightModel(frame=FRAME, params=FlightParams(accel_mps2=2.5), start_alt_m=100.0)
    store = ParamStore(sysid=1, compid=1)
    assert store.set("WPNAV_SPEED", 600.0) is None
    configure_flight(flight, store)
    items = straight(0.0)
    flight.load_mission([items[0], items[2].with_seq(1)])
    flight.start_mission()
    speeds = []
    for _ in range(10):
        flight.step(1.0)
        speeds.append(flight.state.speed_mps)
    assert max(speeds) == pytest.approx(6.0)


def test_param_set_reaches_the_arducopter_leg_model() -> None:
    # WPNAV_ACCEL, WPNAV_JERK and ANGLE_MAX set the fields of sitl_mock.arducopter's model; the
    # 45 degree lean flies the straight mission's 30 m/s at 15.24 m/s, as SITL did.
    from sitl_mock.arducopter import ArduCopterLegModel

    store = ParamStore(sysid=1, compid=1)
    flight = FlightModel(frame=FRAME, params=FlightParams(accel_mps2=2.5), leg_model=ArduCopterLegModel(), start_alt_m=100.0)
    configure_flight(flight, store)
    for name, value in (("ANGLE_MAX", 4500.0), ("WPNAV_ACCEL", 500.0), ("WPNAV_JERK", 2.0)):
        assert store.set(name, value) is None
    flight.load_mission(straight(30.0))
    flight.start_mission()
    top = 0.0
    for _ in range(40):
        flight.step(1.0)
        top = max(top, flight.state.speed_mps)
    assert isinstance(flight.leg_model, ParamLegModel)
    inner = flight.leg_model.inner
    assert isinstance(inner, ArduCopterLegModel)
    assert (inner.accel_mps2, inner.jerk_mps3) == (5.0, 2.0)
    assert inner.speed_cap_mps == pytest.approx(top_speed_mps(45.0))
    assert top == pytest.approx(top_speed_mps(45.0), abs=1e-6)
