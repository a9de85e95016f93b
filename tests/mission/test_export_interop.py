"""Independently written readers load the exported files with the same items.

- pymavlink's mavwp.MAVWPLoader (what MAVProxy's `wp load` uses) reads every .waypoints file;
- MAVSDK 4 (the native C++ library; no mavsdk_server) imports the .plan files with
  import_qgroundcontrol_mission and the .waypoints files with import_mission_planner_mission.
  Its mission_raw plugin needs a System, so a GCS-side Mavsdk is given one with a raw://
  connection and a single ArduCopter HEARTBEAT passed in as bytes: no socket, no vehicle.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from export_plans import synthetic_plan

from mission.export import export_plan, prepare_export
from mission.export.items import UavMission
from mission.items import MissionItem, first_difference
from mission.plan import Plan


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, tuple[UavMission, ...]]:
    plan: Plan = synthetic_plan()
    out = tmp_path_factory.mktemp("interop")
    export_plan(plan, out)
    return out, prepare_export(plan, "waypoints").missions


def test_pymavlink_mavwp_reads_every_waypoints_file(exported: tuple[Path, tuple[UavMission, ...]]) -> None:
    from pymavlink import mavwp

    out, missions = exported
    for m in missions:
        loader = mavwp.MAVWPLoader(target_system=m.uav_id, target_component=1)
        count = loader.load(str(out / f"uav{m.uav_id}.waypoints"))
        assert count == loader.count() == len(m.items)
        # mavwp yields legacy MISSION_ITEM messages (float degrees); MissionItem.from_mavlink
        # rounds them back to 1e-7 degrees.
        read = [MissionItem.from_mavlink(loader.wp(i)) for i in range(loader.count())]
        assert first_difference(list(m.items), read) is None
        assert [w.seq for w in read] == list(range(len(m.items)))


@pytest.fixture(scope="module")
def mission_raw() -> Iterator[object]:
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.mission_raw import MissionRaw
    from pymavlink.dialects.v20 import ardupilotmega as mav

    logged: list[str] = []
    # MAVSDK logs to stdout from its own threads; keep it (and its "sending failed" on the
    # raw:// connection, which has no output) out of the test output.
    mavsdk.log_subscribe(lambda level, message, file, line: logged.append(message) is None)
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection("raw://") == mavsdk.ConnectionResult.SUCCESS
        enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        heartbeat = enc.heartbeat_encode(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mav.MAV_STATE_STANDBY
        ).pack(enc)
        deadline = time.monotonic() + 5.0
        while not sdk.system_count():
            assert time.monotonic() < deadline, "MAVSDK did not register the system"
            sdk.pass_received_raw_bytes(heartbeat)
            time.sleep(0.01)
        yield MissionRaw(sdk.get_systems()[0])
    finally:
        sdk.destroy()
        mavsdk.log_unsubscribe()


def _same_positions(ours: list[MissionItem], theirs: list[object]) -> None:
    assert len(theirs) == len(ours)
    for a, b in zip(ours, theirs):
        assert (b.command, b.x, b.y) == (a.command, a.x, a.y), a.seq  # type: ignore[attr-defined]
        assert b.frame == a.frame or a.seq == 0, a.seq  # type: ignore[attr-defined]
        # MAVSDK stores params and z as float32, as on the wire.
        got = np.array([b.param1, b.param2, b.param3, b.param4, b.z], dtype=float)  # type: ignore[attr-defined]
        want = np.array([a.param1, a.param2, a.param3, a.param4, a.z], dtype=np.float32).astype(float)
        np.testing.assert_array_equal(got, want)


def test_mavsdk_imports_the_qgc_plans(exported: tuple[Path, tuple[UavMission, ...]], mission_raw: object) -> None:
    out, missions = exported
    for m in missions:
        data = mission_raw.import_qgroundcontrol_mission(str(out / f"uav{m.uav_id}.plan"))  # type: ignore[attr-defined]
        items = list(data.mission_items)
        # Item 0 is the plannedHomePosition, as MAVSDK adds it for ArduPilot (frame GLOBAL_INT).
        _same_positions(list(m.items), items)


def test_mavsdk_imports_the_waypoints_files(exported: tuple[Path, tuple[UavMission, ...]], mission_raw: object) -> None:
    out, missions = exported
    for m in missions:
        data = mission_raw.import_mission_planner_mission(str(out / f"uav{m.uav_id}.waypoints"))  # type: ignore[attr-defined]
        items = list(data.mission_items)
        # MAVSDK puts its own home item in front of the file's items (the file's home included).
        home, rest = items[0], items[1:]
        assert (home.x, home.y, home.z) == (m.items[0].x, m.items[0].y, m.items[0].z)
        _same_positions(list(m.items), rest)
