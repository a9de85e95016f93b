"""The geofence on ArduCopter SITL itself (skipped without ARDUCOPTER_SITL and ARDUCOPTER_DEFAULTS):
`gcs upload DIR --params` sets the FENCE_* parameters and sends DIR/fence.waypoints (the site as
an inclusion polygon, a road as an exclusion polygon) before the mission, `gcs download --fence`
reads back what was sent, and ArduCopter takes the polygons as a fence: SYS_STATUS reports the
geofence present, enabled and healthy and its own pre-arm checks pass. The same check fails
when the fence puts home inside an exclusion zone (ArduCopter: "Vehicle breaching Polygon fence").

One SITL for the module (the `sitl_copter` fixture of tests/gcs/conftest.py); each test uploads
what it needs, so the tests do not depend on each other's order or worker."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.cli import main
from gcs.link import Link
from gcs.params import ParamJob, run_param_jobs
from gcs.sitl import SitlInstance
from mission.export.fence import FENCE_FILE, fence_items
from mission.export.waypoints import read_waypoints, write_waypoints
from mission.geo import LocalFrame
from mission.items import MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MissionItem, deg_to_e7
from mission.scenario import Scenario, default_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sitl_support import SITL_HOME, requires_sitl  # noqa: E402

pytestmark = [requires_sitl, pytest.mark.timeout(180)]

#: Until the exporter's uav<N>.parm carries them: polygon fence, brake or land on a breach, 2 m margin.
FENCE_PARAMS = {"FENCE_ENABLE": 1.0, "FENCE_TYPE": 4.0, "FENCE_ACTION": 4.0, "FENCE_MARGIN": 2.0}
ROAD = {"name": "road", "vertices_m": [[400, -300], [450, -300], [450, 300], [400, 300]]}
GEOFENCE = mavlink.MAV_SYS_STATUS_GEOFENCE
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def scenario() -> Scenario:
    """The default site homed where SITL is, with the road as a no-fly zone."""
    lat, lon, alt = SITL_HOME[:3]
    return default_scenario().with_values(area={"home": {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}, "nofly": [ROAD]})


def home_in_a_zone(s: Scenario) -> tuple[MissionItem, ...]:
    """The scenario's fence with the road moved onto home: a 100 m square around the vehicle."""
    items = list(fence_items(s))
    square = LocalFrame.at(s.area.home).to_wgs84(np.array([[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]]))
    zone = [k for k, it in enumerate(items) if it.command == mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION]
    for k, (lat, lon) in zip(zone, square, strict=True):
        items[k] = replace(items[k], x=deg_to_e7(float(lat)), y=deg_to_e7(float(lon)))
    return tuple(items)


def export_dir(tmp: Path, s: Scenario, fence: tuple[MissionItem, ...]) -> Path:
    """uav1.waypoints (a short hop inside the site), fence.waypoints, uav1.parm with FENCE_*."""
    lat, lon, alt = s.area.home.lat_deg, s.area.home.lon_deg, s.area.home.alt_m
    mission = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt),
        MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=20.0),
        MissionItem(seq=2, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(lat + 5e-4), y=deg_to_e7(lon + 5e-4), z=20.0),
        MissionItem(seq=3, command=MAV_CMD_NAV_LAND, x=deg_to_e7(lat), y=deg_to_e7(lon)),
    ]
    write_waypoints(tmp / "uav1.waypoints", mission)
    write_waypoints(tmp / FENCE_FILE, fence)
    (tmp / "uav1.parm").write_text("".join(f"{name} {value:g}\n" for name, value in FENCE_PARAMS.items()))
    return tmp


@dataclass
class Geofence:
    """What ArduCopter said about its fence while watched: SYS_STATUS geofence bits (present,
    enabled, healthy) and pre-arm health, and its STATUSTEXTs."""

    status: list[tuple[bool, bool, bool, bool]] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)

    @property
    def fence_texts(self) -> list[str]:
        return [t for t in self.texts if "fence" in t.lower()]


def watch(url: str, *, prearm: bool, wait_s: float = 60.0, then_s: float = 2.0) -> Geofence:
    """Watch SYS_STATUS (asked for at 4 Hz) until the geofence is present and enabled (ArduCopter
    says so once it has a position: GPS lock and the EKF origin take 20-30 simulated s) and, with
    `prearm`, the pre-arm bit healthy, at most `wait_s` wall s; then ask for ArduCopter's pre-arm
    checks (MAV_CMD_RUN_PREARM_CHECKS, which makes it say each failure) and watch `then_s` more.
    What is returned starts at that moment (the status that ended the wait first)."""
    seen = Geofence()
    link = Link(url)
    try:
        end = time.monotonic() + wait_s
        asked = False
        next_beat = 0.0
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_beat:
                link.heartbeat()
                link.send(mavlink.MAVLink_request_data_stream_message(1, 1, mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, 4, 1))
                next_beat = now + 0.5
            for m in link.receive():
                if m.get_srcSystem() != 1:
                    continue
                if m.get_type() == "STATUSTEXT":
                    seen.texts.append(m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace"))
                elif m.get_type() == "SYS_STATUS":
                    present, enabled, health = m.onboard_control_sensors_present, m.onboard_control_sensors_enabled, m.onboard_control_sensors_health
                    seen.status.append((bool(present & GEOFENCE), bool(enabled & GEOFENCE), bool(health & GEOFENCE), bool(health & PREARM)))
            last = seen.status[-1] if seen.status else None
            if not asked and last is not None and last[:2] == (True, True) and (last[3] or not prearm):
                # the fence is loaded and the vehicle knows where it is: from here on what it says counts
                seen.texts.clear()
                seen.status = [last]
                link.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_RUN_PREARM_CHECKS, 0, 0, 0, 0, 0, 0, 0, 0))
                asked = True
                end = time.monotonic() + then_s
            time.sleep(0.02)
    finally:
        link.close()
    return seen


def fence_meaning(items: list[MissionItem] | tuple[MissionItem, ...]) -> list[tuple[int, int, float, int, int]]:
    return [(i.seq, i.command, i.param1, i.x, i.y) for i in items]


def test_gcs_upload_puts_the_fence_on_arducopter_and_download_reads_it_back(sitl_copter: SitlInstance, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = scenario()
    out = export_dir(tmp_path, s, fence_items(s))
    url = sitl_copter.url
    t0 = time.monotonic()
    assert main(["upload", str(out), "--params", "--connect", url, "-q"]) == 0
    upload_s = time.monotonic() - t0
    stdout, err = capsys.readouterr()
    lines = stdout.splitlines()
    assert lines[0].startswith(f"uav1 {url}: set and verified 4 parameters"), stdout + err
    assert lines[1].startswith(f"uav1 {url}: fence: 8 vertices in 2 polygons verified in "), stdout + err
    assert lines[2].startswith(f"uav1 {url}: uploaded and verified 4 items"), stdout + err
    back = tmp_path / "back.waypoints"
    t0 = time.monotonic()
    assert main(["download", "--fence", "--connect", url, "-o", str(back), "-q"]) == 0
    download_s = time.monotonic() - t0
    assert capsys.readouterr().out.startswith(f"vehicle {url}: fence: 8 vertices in 2 polygons downloaded in ")
    sent, got = read_waypoints(out / FENCE_FILE), read_waypoints(back)
    assert fence_meaning(got) == fence_meaning(sent)  # every vertex where it was sent, every count kept
    assert {i.frame for i in got} == {MAV_FRAME_GLOBAL} and {i.z for i in got} == {0.0}
    # and the parameters that make it a fence are on the vehicle
    [o] = run_param_jobs([ParamJob(label="uav1", url=url, params=tuple(FENCE_PARAMS.items()), read_only=True)])
    assert o.error is None, o.error
    assert {r.name: r.value for r in o.results}["FENCE_ENABLE"] == 1.0
    print(f"SITL: gcs upload --params (4 parameters, 8-vertex fence, 4-item mission) {upload_s:.2f} s wall; gcs download --fence {download_s:.2f} s wall")


def test_arducopter_takes_the_polygons_as_its_geofence(sitl_copter: SitlInstance, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = scenario()
    assert main(["upload", str(export_dir(tmp_path, s, fence_items(s))), "--params", "--connect", sitl_copter.url, "-q"]) == 0
    capsys.readouterr()
    seen = watch(sitl_copter.url, prearm=True)
    assert seen.status and seen.status[0] == (True, True, True, True), (seen.status[-3:], seen.texts)
    assert all(st[:3] == (True, True, True) for st in seen.status), seen.status  # present, enabled, healthy throughout
    assert len(seen.status) >= 4
    assert seen.fence_texts == [], seen.texts  # no "PreArm: ... fence" when asked for the checks


def test_a_fence_with_home_in_a_zone_is_a_breach_arducopter_reports(sitl_copter: SitlInstance, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The check above could fail: with home inside an exclusion polygon the same watch sees the
    geofence unhealthy and ArduCopter's own pre-arm failure naming the fence."""
    s = scenario()
    assert main(["upload", str(export_dir(tmp_path, s, home_in_a_zone(s))), "--params", "--connect", sitl_copter.url, "-q"]) == 0
    capsys.readouterr()
    try:
        seen = watch(sitl_copter.url, prearm=False)
        assert seen.status and seen.status[0][:2] == (True, True), (seen.status[-3:], seen.texts)
        assert not any(st[2] for st in seen.status), seen.status  # the geofence never healthy
        assert not seen.status[-1][3]  # nor, once it has run them again, the pre-arm checks
        assert any("breaching" in t.lower() for t in seen.fence_texts), seen.texts
    finally:  # leave the module's vehicle with a fence it can arm in
        assert main(["upload", str(export_dir(tmp_path, s, fence_items(s))), "--connect", sitl_copter.url, "-q"]) == 0
