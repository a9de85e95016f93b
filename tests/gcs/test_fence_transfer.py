"""The geofence over real UDP on 127.0.0.1 against the mock vehicle (in a thread, on a port the OS
chose): `gcs upload DIR` sends DIR/fence.waypoints as MAV_MISSION_TYPE_FENCE to every vehicle
before its mission and verifies it by readback, `gcs download --fence` reads it back to a file,
a lossy link still delivers it whole, a vehicle without fences and a broken fence file are one
line each with exit status 2; `gcs fly --upload` and `gcs replay` send it before the missions."""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.cli import main
from mission.export import export_plan
from mission.export.fence import FENCE_FILE, MISSION_TYPE_FENCE, fence_items
from mission.export.waypoints import read_waypoints, write_waypoints
from mission.geo import LocalFrame
from mission.mavlink2 import new_mavlink
from mission.items import MISSION_TYPE_MISSION, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MissionItem, deg_to_e7
from mission.protocol import MissionServer, to_wire
from mission.scenario import Scenario, default_scenario
from sitl_mock.vehicle import FaultConfig, Vehicle, VehicleConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay_plans import gentle_plan  # noqa: E402  (3 UAVs within a copter's limits, 72 s)
from mock_support import serving  # noqa: E402

pytestmark = pytest.mark.timeout(120)

#: The brief's zone: a road across the site, east of the launch points.
ROAD = {"name": "road", "vertices_m": [[400, -300], [450, -300], [450, 300], [400, 300]]}


def zoned(scenario: Scenario | None = None) -> Scenario:
    return (scenario or default_scenario()).with_values(area={"nofly": [ROAD]})


def round_site(vertices: int, radius_m: float = 1500.0) -> Scenario:
    """The default scenario with a site of `vertices` vertices (a circle around the sensors)
    and the road: a fence of vertices + 4 items, large enough for progress lines."""
    centre = np.array([500.0, 20.0])
    a = np.linspace(0.0, 2 * math.pi, vertices, endpoint=False)
    ring = centre + radius_m * np.column_stack([np.cos(a), np.sin(a)])
    return default_scenario().with_values(area={"boundary_m": ring.round(3).tolist(), "nofly": [ROAD]})


def mission(n: int, scenario: Scenario, *, shift: int = 0) -> list[MissionItem]:
    """A small mission inside the site: home, take-off, waypoints, land."""
    home = scenario.area.home
    lat, lon = home.lat_deg, home.lon_deg
    items = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=deg_to_e7(lat), y=deg_to_e7(lon), z=home.alt_m)]
    items.append(MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=30.0))
    for seq in range(2, n - 1):
        items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(lat + (seq + shift) * 1e-5), y=deg_to_e7(lon + seq * 2e-5), z=30.0))
    items.append(MissionItem(seq=n - 1, command=MAV_CMD_NAV_LAND, x=deg_to_e7(lat), y=deg_to_e7(lon)))
    return items


def wire(items: Any, mission_type: int = MISSION_TYPE_MISSION) -> list[MissionItem]:
    """Items as a vehicle stores them off the wire (float32, labelled with the upload's type)."""
    return [replace(to_wire(i), mission_type=mission_type) for i in items]


def export_dir(tmp: Path, scenario: Scenario, uavs: int = 1) -> Path:
    """uav1..N.waypoints and the scenario's fence.waypoints, as the exporter writes them."""
    for n in range(1, uavs + 1):
        write_waypoints(tmp / f"uav{n}.waypoints", mission(8 + n, scenario, shift=10 * n))
    write_waypoints(tmp / FENCE_FILE, fence_items(scenario))
    return tmp


class Recording(Vehicle):
    """A vehicle that notes each accepted upload's mission type, in order."""

    def __init__(self, config: VehicleConfig) -> None:
        super().__init__(config)
        self.changes: list[int] = []

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        if items:
            self.changes.append(mission_type)


@contextmanager
def vehicle_running(cls: type[Vehicle] = Recording, *, mission_types: frozenset[int] | None = None, **config: Any) -> Iterator[tuple[Any, str]]:
    """A mock vehicle serving in a thread on a free port; yields it and the GCS's URL.
    `mission_types`: the mission types its protocol takes (the others: MAV_MISSION_UNSUPPORTED)."""
    vehicle = cls(VehicleConfig(listen="udpin:127.0.0.1:0", **config))
    if mission_types is not None:
        old = vehicle.mission
        vehicle.mission = MissionServer(
            system=old.system, component=old.component, config=old.config, mission_types=mission_types, on_change=old.on_change
        )
    with serving(vehicle) as url:
        yield vehicle, url


def error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if "error" in line]


# ------------------------------------------------------------------------------------------
# gcs upload DIR: the fence first, verified


def test_upload_sends_the_fence_before_the_mission_and_verifies_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = zoned()
    out = export_dir(tmp_path, scenario)
    fence = fence_items(scenario)
    with vehicle_running() as (vehicle, url):
        assert main(["upload", str(out), "--connect", url]) == 0
        stdout, err = capsys.readouterr()
        lines = stdout.splitlines()
        assert len(lines) == 2, stdout
        assert re.fullmatch(rf"uav1 {re.escape(url)}: fence: 8 vertices in 2 polygons verified in \d+\.\d\d s, 0 retries, rtt .*", lines[0]), lines[0]
        assert lines[1].startswith(f"uav1 {url}: uploaded and verified 9 items"), lines[1]
        assert vehicle.changes == [MISSION_TYPE_FENCE, MISSION_TYPE_MISSION]  # the fence went up first
        assert list(vehicle.mission.mission(MISSION_TYPE_FENCE)) == wire(fence, MISSION_TYPE_FENCE)
        assert len(vehicle.mission.mission()) == 9
        assert "error" not in err


def test_no_fence_leaves_the_vehicles_fence_alone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = export_dir(tmp_path, zoned())
    with vehicle_running() as (vehicle, url):
        assert main(["upload", str(out), "--connect", url, "--no-fence", "-q"]) == 0
        assert "fence" not in capsys.readouterr().out
        assert vehicle.changes == [MISSION_TYPE_MISSION] and vehicle.mission.mission(MISSION_TYPE_FENCE) == ()


def test_a_fence_file_on_its_own_goes_up_as_a_fence(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = zoned()
    write_waypoints(tmp_path / FENCE_FILE, fence_items(scenario))
    with vehicle_running() as (vehicle, url):
        assert main(["upload", str(tmp_path / FENCE_FILE), "--connect", url, "-q"]) == 0
        assert capsys.readouterr().out.startswith(f"fence {url}: fence: 8 vertices in 2 polygons verified")
        assert vehicle.changes == [MISSION_TYPE_FENCE] and vehicle.mission.mission() == ()
        assert list(vehicle.mission.mission(MISSION_TYPE_FENCE)) == wire(fence_items(scenario), MISSION_TYPE_FENCE)


class _ArduPilotFence(Recording):
    """Stores a fence as ArduCopter reads it back (SITL, measured): autocontinue 0, frame GLOBAL,
    altitude 0; latitude, longitude and the vertex count kept."""

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        super().mission_changed(mission_type, items, now_s)
        if mission_type == MISSION_TYPE_FENCE and items and items[0].autocontinue:
            self.mission.set_mission([replace(i, autocontinue=0, frame=MAV_FRAME_GLOBAL, z=0.0) for i in items], mission_type=MISSION_TYPE_FENCE)


class _MovedVertex(Recording):
    """Stores the fence with one exclusion vertex moved north by 1e-7 degree."""

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        super().mission_changed(mission_type, items, now_s)
        if mission_type == MISSION_TYPE_FENCE and items and items[5].x == self.sent_x:
            moved = list(items)
            moved[5] = replace(moved[5], x=moved[5].x + 1)
            self.mission.set_mission(moved, mission_type=MISSION_TYPE_FENCE)

    sent_x = fence_items(zoned())[5].x


def test_fence_readback_accepts_what_ardupilot_drops_and_fails_a_moved_vertex(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = export_dir(tmp_path, zoned())
    with vehicle_running(_ArduPilotFence) as (vehicle, url):
        assert main(["upload", str(out), "--connect", url, "-q"]) == 0
        assert "fence: 8 vertices in 2 polygons verified" in capsys.readouterr().out
        assert vehicle.mission.mission(MISSION_TYPE_FENCE)[0].autocontinue == 0  # it did store its own way
    with vehicle_running(_MovedVertex) as (vehicle, url):
        assert main(["upload", str(out), "--connect", url, "-q"]) == 1
        stdout, err = capsys.readouterr()
        [line] = error_lines(err)
        lat = fence_items(zoned())[5].x / 1e7
        assert line.startswith(f"gcs upload: error: uav1 ({url}): fence: readback from {url} differs: fence item 5 (NAV_FENCE_POLYGON_VERTEX_EXCLUSION): ")
        assert f"latitude {lat:.7f} sent, {lat + 1e-7:.7f} read back" in line and line.endswith("; its mission was not uploaded")
        assert stdout == "" and vehicle.changes == [MISSION_TYPE_FENCE]  # no mission after a fence that failed


# ------------------------------------------------------------------------------------------
# gcs download --fence


def test_download_fence_round_trip_equals_the_uploaded_items(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = zoned()
    (tmp_path / "dir").mkdir()
    out = export_dir(tmp_path / "dir", scenario)
    with vehicle_running() as (vehicle, url):
        assert main(["upload", str(out), "--connect", url, "-q"]) == 0
        capsys.readouterr()
        back = tmp_path / "back.waypoints"
        assert main(["download", "--fence", "--connect", url, "-o", str(back), "-q"]) == 0
        assert capsys.readouterr().out.startswith(f"vehicle {url}: fence: 8 vertices in 2 polygons downloaded in ")
        # without --fence: the mission, as before
        assert main(["download", "--connect", url, "-o", str(tmp_path / "mission.waypoints"), "-q"]) == 0
        assert "downloaded 9 items" in capsys.readouterr().out
    sent = read_waypoints(out / FENCE_FILE)
    assert read_waypoints(back) == wire(sent)  # every field, as the file can carry it
    assert [i.command for i in read_waypoints(tmp_path / "mission.waypoints")][0] == MAV_CMD_NAV_WAYPOINT
    # and the downloaded file goes back up as a fence
    with vehicle_running() as (vehicle, url):
        assert main(["upload", str(back), "--connect", url, "-q"]) == 0
        assert list(vehicle.mission.mission(MISSION_TYPE_FENCE)) == wire(sent, MISSION_TYPE_FENCE)


def test_download_fence_from_a_vehicle_without_fences_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    back = tmp_path / "back.waypoints"
    with vehicle_running(mission_types=frozenset({MISSION_TYPE_MISSION})) as (_vehicle, url):
        assert main(["download", "--fence", "--connect", url, "-o", str(back), "-q"]) == 2
        [line] = error_lines(capsys.readouterr().err)
        assert line == f"gcs download: error: vehicle ({url}): fence: download: vehicle answered MAV_MISSION_UNSUPPORTED (3) to MISSION_REQUEST_LIST (the vehicle keeps no geofence)"
    assert not back.exists() and list(tmp_path.iterdir()) == []  # no file, no temporary left behind


# ------------------------------------------------------------------------------------------
# Several vehicles, a lossy link


def test_fence_and_mission_go_to_three_vehicles_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = zoned()
    out = export_dir(tmp_path, scenario, uavs=3)
    fence = wire(fence_items(scenario), MISSION_TYPE_FENCE)
    with vehicle_running(sysid=1) as (v1, u1), vehicle_running(sysid=2) as (v2, u2), vehicle_running(sysid=3) as (v3, u3):
        t0 = time.monotonic()
        assert main(["upload", str(out), "--connect", u1, "--connect", u2, "--connect", u3, "-q"]) == 0
        wall = time.monotonic() - t0
        lines = capsys.readouterr().out.splitlines()
        assert len(lines) == 6
        for n, (v, url) in enumerate(((v1, u1), (v2, u2), (v3, u3)), start=1):
            assert f"uav{n} {url}: fence: 8 vertices in 2 polygons verified" in lines[2 * n - 2]
            assert lines[2 * n - 1].startswith(f"uav{n} {url}: uploaded and verified {8 + n} items")
            assert v.changes == [MISSION_TYPE_FENCE, MISSION_TYPE_MISSION]
            assert list(v.mission.mission(MISSION_TYPE_FENCE)) == fence
            assert list(v.mission.mission()) == wire(read_waypoints(out / f"uav{n}.waypoints"))
    print(f"fence + mission to 3 vehicles: {wall:.2f} s wall")


def test_a_lossy_link_still_gets_the_whole_fence_verified(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = round_site(120)
    out = export_dir(tmp_path, scenario)
    fence = fence_items(scenario)
    assert len(fence) == 124
    faults = FaultConfig(loss=0.2, duplicate=0.1, reorder=0.1, seed=11)
    with vehicle_running(faults=faults) as (vehicle, url):
        t0 = time.monotonic()
        assert main(["upload", str(out), "--connect", url]) == 0
        wall = time.monotonic() - t0
        stdout, err = capsys.readouterr()
        line = stdout.splitlines()[0]
        assert line.startswith(f"uav1 {url}: fence: 124 vertices in 2 polygons verified in "), line
        retries = int(line.split(" retries")[0].rsplit(" ", 1)[1])
        assert retries > 10  # the loss was real, and recovered from
        assert "gcs upload: uav1: fence upload 124/124" in err and "gcs upload: uav1: fence download 124/124" in err  # progress, as a mission's
        assert list(vehicle.mission.mission(MISSION_TYPE_FENCE)) == wire(fence, MISSION_TYPE_FENCE)
        assert vehicle.stats.dropped_in > 0 and vehicle.stats.dropped_out > 0
    print(f"lossy fence: {line}; whole upload {wall:.2f} s wall")


# ------------------------------------------------------------------------------------------
# Refusals and bad input


def test_a_vehicle_that_keeps_no_fence_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = export_dir(tmp_path, zoned(), uavs=2)
    with vehicle_running(sysid=1) as (v1, u1), vehicle_running(sysid=2, mission_types=frozenset({MISSION_TYPE_MISSION})) as (v2, u2):
        assert main(["upload", str(out), "--connect", u1, "--connect", u2, "-q"]) == 2
        stdout, err = capsys.readouterr()
        assert "Traceback" not in err
        [line] = error_lines(err)
        assert line == (
            f"gcs upload: error: uav2 ({u2}): fence: upload: vehicle answered MAV_MISSION_UNSUPPORTED (3) after MISSION_COUNT "
            "(the vehicle keeps no geofence); its mission was not uploaded"
        )
        assert v2.mission.mission() == ()  # no mission without its fence
        assert v1.changes == [MISSION_TYPE_FENCE, MISSION_TYPE_MISSION] and f"uav1 {u1}: uploaded and verified" in stdout  # the other vehicle is served
        # --no-fence is the way to fly it without one
        assert main(["upload", str(out), "--only", "uav2", "--connect", u2, "--no-fence", "-q"]) == 0
        assert len(v2.mission.mission()) == 10


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda items: [replace(i, param1=5.0) if i.seq == 2 else i for i in items], "fence item 0: a polygon of 4 vertices does not have 4 matching vertex items"),
        (lambda items: [replace(i, param1=3.0) if i.seq >= 4 else i for i in items], "fence item 7: a polygon of 3 vertices does not have 3 matching vertex items"),
        (lambda items: items[:-1], "fence item 4: a polygon of 4 vertices does not have 4 matching vertex items"),
        (lambda items: [replace(i, command=MAV_CMD_NAV_WAYPOINT) if i.seq == 6 else i for i in items], "fence item 6 is NAV_WAYPOINT (16), not a fence command"),
    ],
)
def test_a_bad_fence_file_is_one_line_naming_file_and_item_and_nothing_is_sent(tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: Any, expected: str) -> None:
    out = export_dir(tmp_path, zoned())
    write_waypoints(out / FENCE_FILE, edit(list(fence_items(zoned()))))
    with vehicle_running() as (vehicle, url):
        for argv in (["upload", str(out), "--connect", url], ["upload", str(out / FENCE_FILE), "--connect", url]):
            if "not a fence command" in expected and argv[1].endswith(FENCE_FILE):
                continue  # a file with a mission command is not a fence file on its own: it goes up as a mission
            assert main(argv) == 2
            stdout, err = capsys.readouterr()
            assert "Traceback" not in err and stdout == ""
            [line] = error_lines(err)
            assert line.startswith(f"gcs upload: error: {out / FENCE_FILE}: {expected}"), line
        time.sleep(0.1)
        assert vehicle.stats.received == 0  # not a byte of MAVLink reached the vehicle
        assert vehicle.changes == []


# ------------------------------------------------------------------------------------------
# gcs replay and gcs fly: the fence before the missions


def _uploads_requested(tlog: Path) -> list[int]:
    """The mission types the vehicle asked items for (its MISSION_REQUEST(_INT)s), in the order
    recorded, each run of one type once: [1, 0] is a fence upload, then a mission upload. (The
    vehicle's side: the GCS's own mission frames go through mission.mavlink2's fast packer,
    which leaves the message's buffer empty, so the tlog does not hold them.)"""
    log = mavutil.mavlogfile(str(tlog), robust_parsing=True)
    log.mav = new_mavlink(255, 0, file=log)  # MAVLink 2, ardupilotmega: not the environment's dialect
    log.WIRE_PROTOCOL_VERSION = "2.0"
    log.first_byte = False
    runs: list[int] = []
    try:
        while (m := log.recv_msg()) is not None:
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.get_srcSystem() != 255:
                if not runs or runs[-1] != int(m.mission_type):
                    runs.append(int(m.mission_type))
    finally:
        log.close()
    return runs


def test_replay_uploads_the_fence_before_every_mission(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = gentle_plan()
    plan.save(tmp_path / "plan.json")
    export_plan(plan, tmp_path)
    write_waypoints(tmp_path / FENCE_FILE, fence_items(plan.scenario))  # until the exporter writes it
    n = len(fence_items(plan.scenario))
    code = main(["replay", str(tmp_path), "--speedup", "100", "--accel-mps2", "inf", "--no-plot"])
    stdout, err = capsys.readouterr()
    assert code == 0, stdout + err
    for uav in (1, 2, 3):
        assert re.search(rf"^\[replay\] uav {uav}: fence: {n} vertices in 1 polygon uploaded and read back in ", err, re.M), err
        assert _uploads_requested(tmp_path / "replay" / f"uav{uav}.tlog") == [MISSION_TYPE_FENCE, MISSION_TYPE_MISSION]


LISTENING = re.compile(r"listening on udpin:127\.0\.0\.1:(\d+)")


def test_fly_upload_sends_the_fence_first_and_checks_it(tmp_path: Path) -> None:
    plan = gentle_plan()
    plan.save(tmp_path / "plan.json")
    export_plan(plan, tmp_path)
    fence = fence_items(plan.scenario)
    write_waypoints(tmp_path / FENCE_FILE, fence)
    frame = LocalFrame.at(plan.scenario.area.home)
    procs = []
    try:
        for k, u in enumerate(plan.uavs):
            lat, lon = (float(v) for v in frame.to_wgs84(u.launch_m))
            argv = [sys.executable, "-m", "sitl_mock", "--sysid", str(k + 1), "--speedup", "10", f"--home={lat!r},{lon!r},{plan.scenario.area.home.alt_m!r}"]
            argv += ["--scripts", str(tmp_path / "scripts"), "--param", "SCR_ENABLE=1"] if k == 0 else []
            procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        urls = []
        for p in procs:
            assert p.stderr is not None
            match = LISTENING.search(p.stderr.readline())
            assert match is not None
            urls.append(f"udpout:127.0.0.1:{match.group(1)}")
        argv = [sys.executable, "-m", "gcs", "fly", str(tmp_path), *(a for url in urls for a in ("--connect", url))]
        r = subprocess.run([*argv, "--upload", "--params", "--dry-run", "--speedup", "10", "--preflight-wait", "5"], capture_output=True, text=True, timeout=120)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            p.wait(timeout=10)
            assert p.stderr is not None
            p.stderr.close()
    assert r.returncode == 0, r.stdout + r.stderr
    for uav in (1, 2, 3):
        assert re.search(rf"^uav {uav}\s+fence\s+pass\s+{len(fence)} vertices in 1 polygon uploaded and read back$", r.stdout, re.M), r.stdout
        assert re.search(rf"^uav {uav}\s+mission\s+pass", r.stdout, re.M)
        assert _uploads_requested(tmp_path / "flight" / f"uav{uav}.tlog") == [MISSION_TYPE_FENCE, MISSION_TYPE_MISSION]
