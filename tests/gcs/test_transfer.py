"""gcs upload / download over real UDP on 127.0.0.1 against our mock vehicle (in a thread), and
against independently written peers: MAVSDK's MissionRawServer as the vehicle, MAVSDK's
MissionRaw and MAVProxy as GCSs uploading to sitl-mock. Ports are picked free by the OS."""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.cli import main
from gcs.link import Link
from mission.export.waypoints import read_waypoints, write_waypoints
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MAV_FRAME_MISSION, MissionItem, deg_to_e7, first_difference
from mission.mavlink2 import enable_signing, new_mavlink, parse, signing_key, signing_timestamp
from mission.protocol import to_wire
from sitl_mock.vehicle import GCS_SILENT_TIMEOUT_S, FaultConfig, Vehicle, VehicleConfig
from mock_support import serving  # tests/gcs is on the path (its conftest.py imports sitl_support so)

pytestmark = pytest.mark.timeout(60)

KEY_HEX = "8f" * 32
HOME_LAT, HOME_LON = -35.363261, 149.165230


def mission(n: int, *, shift: int = 0) -> list[MissionItem]:
    items = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, current=0, x=deg_to_e7(HOME_LAT), y=deg_to_e7(HOME_LON), z=584.0)]
    for seq in range(1, n):
        if seq == 1:
            items.append(MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=100.0))
        elif seq == n - 1:
            items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_LAND, x=deg_to_e7(HOME_LAT), y=deg_to_e7(HOME_LON + 0.002)))
        elif seq % 9 == 0:
            items.append(MissionItem(seq=seq, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=8.5))
        else:
            lat = HOME_LAT + (seq + shift) * 1.3e-5
            lon = HOME_LON + math.sin(seq / 4.0) * 7e-4
            items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(lat), y=deg_to_e7(lon), z=100.0 + seq % 7 * 0.3))
    return items


def wire(items: list[MissionItem]) -> list[MissionItem]:
    return [to_wire(i) for i in items]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def vehicle_running(cls: type[Vehicle] = Vehicle, **config: Any) -> Iterator[tuple[Vehicle, str]]:
    """A mock vehicle serving in a thread; yields it and the GCS's connection string."""
    vehicle = cls(VehicleConfig(listen="udpin:127.0.0.1:0", **config))  # a free port, bound: no race
    with serving(vehicle) as url:
        yield vehicle, url


def wait_for(condition: Any, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if condition():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


# ------------------------------------------------------------------------------------------
# gcs upload / download against sitl-mock


def test_upload_verifies_by_readback_and_download_writes_the_same_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    items = mission(150)
    src = tmp_path / "uav1.waypoints"
    write_waypoints(src, items)
    with vehicle_running() as (vehicle, url):
        assert main(["upload", str(src), "--connect", url]) == 0
        out, err = capsys.readouterr()
        assert "uploaded and verified 150 items" in out and "0 retries" in out
        assert "upload 150/150" in err and "download 150/150" in err  # progress for a large mission
        assert list(vehicle.mission.mission()) == wire(read_waypoints(src))
        back = tmp_path / "back.waypoints"
        assert main(["download", "--connect", url, "-o", str(back), "-q"]) == 0
        assert "downloaded 150 items" in capsys.readouterr().out
    assert first_difference(wire(read_waypoints(src)), read_waypoints(back), float_tol=1e-6) is None


def test_directory_goes_to_several_vehicles_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for i in range(1, 5):
        write_waypoints(tmp_path / f"uav{i}.waypoints", mission(30 + i, shift=100 * i))
    with vehicle_running(sysid=1) as (v1, u1), vehicle_running(sysid=2) as (v2, u2), vehicle_running(sysid=3) as (v3, u3), vehicle_running(sysid=4) as (v4, u4):
        assert main(["upload", str(tmp_path), "--connect", u1, "--connect", u2, "--connect", u3, "--connect", u4]) == 0
        lines = capsys.readouterr().out.splitlines()
        for i, v in enumerate((v1, v2, v3, v4), start=1):
            assert list(v.mission.mission()) == wire(read_waypoints(tmp_path / f"uav{i}.waypoints"))
            assert any(line.startswith(f"uav{i} ") and f"verified {30 + i} items" in line for line in lines)


def test_bad_input_is_one_line_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_waypoints(tmp_path / "uav1.waypoints", mission(5))
    cases = [
        (["upload", str(tmp_path), "--connect", "udpout:127.0.0.1:1", "--connect", "udpout:127.0.0.1:2"], "no " + str(tmp_path / "uav2.waypoints")),
        (["upload", str(tmp_path / "uav1.waypoints"), "--connect", "serial:/dev/x"], "bad connection string"),
        (["upload", str(tmp_path / "missing.waypoints"), "--connect", "udpout:127.0.0.1:1"], "no such mission file"),
        (["upload", str(tmp_path / "uav1.waypoints"), "--connect", "udpout:127.0.0.1:1", "--signing-key", " "], "signing key is empty"),
        (["upload", str(tmp_path / "uav1.waypoints"), "--connect", "udpout:127.0.0.1:1", "--timeout", "-1"], "expected seconds > 0"),
    ]
    (tmp_path / "bad.waypoints").write_text("not a mission\n")
    cases.append((["upload", str(tmp_path / "bad.waypoints"), "--connect", "udpout:127.0.0.1:1"], "not a QGC WPL 110 file"))
    for argv, expected in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert expected in err and "Traceback" not in err
        assert len([line for line in err.splitlines() if "error" in line]) == 1


def test_no_heartbeat_names_the_url(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(5))
    url = f"udpout:127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "--heartbeat-timeout", "0.4"]) == 2
    assert 0.4 <= time.monotonic() - t0 < 2.0
    assert f"no heartbeat from {url} within 0.4 s" in capsys.readouterr().err


def test_error_ack_is_named_and_the_old_mission_kept(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(20))
    with vehicle_running(capacity=10) as (vehicle, url):
        old = wire(mission(3))
        vehicle.mission.set_mission(old)
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url]) == 2
        err = capsys.readouterr().err
        assert "vehicle answered MAV_MISSION_NO_SPACE (4) after MISSION_COUNT" in err
        assert list(vehicle.mission.mission()) == old


class _Corrupting(Vehicle):
    """A vehicle that stores something else than it accepted (for the readback check)."""

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        if items:
            bad = list(items)
            bad[4] = replace(bad[4], z=bad[4].z + 1.0)
            self.mission.set_mission(bad)


def test_readback_mismatch_names_item_and_field_and_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(8))
    with vehicle_running(_Corrupting) as (vehicle, url):
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url]) == 1
        err = capsys.readouterr().err
        assert "readback from" in err and "item 4 (NAV_WAYPOINT): altitude 101.2 m sent, 102.2 m read back" in err
        # without the readback, the same upload "succeeds": that is why it is on by default
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "--no-verify"]) == 0


def test_vehicle_in_boot_is_waited_for() -> None:
    items = mission(10)
    from gcs.transfer import TransferOptions, upload

    with vehicle_running(boot_s=0.8) as (vehicle, url):
        t0 = time.monotonic()
        outcome = upload(url, items, TransferOptions(heartbeat_timeout_s=5.0))
        assert outcome.verified and time.monotonic() - t0 >= 0.7
        assert list(vehicle.mission.mission()) == wire(items)


def test_ardupilot_style_legacy_requests_are_answered(tmp_path: Path) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(25))
    with vehicle_running(legacy_requests=True) as (vehicle, url):
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "-q"]) == 0
        assert len(vehicle.mission.mission()) == 25


def test_lossy_vehicle_link_still_gets_the_whole_mission(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(300))
    faults = FaultConfig(loss=0.2, duplicate=0.1, reorder=0.1, seed=7)
    with vehicle_running(faults=faults) as (vehicle, url):
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "-q"]) == 0
        out = capsys.readouterr().out
        retries = int(out.split(" retries")[0].rsplit(" ", 1)[1])
        assert retries > 10  # the loss was real, and recovered from
        assert list(vehicle.mission.mission()) == wire(read_waypoints(tmp_path / "m.waypoints"))
        assert vehicle.stats.dropped_in > 0 and vehicle.stats.dropped_out > 0


def test_vehicle_survives_garbage_bad_crc_and_a_flood(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    with vehicle_running() as (vehicle, url):
        port = int(url.rsplit(":", 1)[1])
        good = mavlink.MAVLink_mission_request_list_message(1, 1, 0).pack(new_mavlink(255, 190))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            end = time.monotonic() + 0.3
            sent = 0
            while time.monotonic() < end:
                kind = sent % 4
                if kind == 0:
                    data = rng.bytes(int(rng.integers(1, 300)))
                elif kind == 1:
                    data = bytearray(good)
                    data[-1] ^= 0xFF  # wrong CRC
                elif kind == 2:
                    data = bytes(good[: int(rng.integers(1, len(good)))])  # truncated
                else:
                    data = bytes([0xFD]) + rng.bytes(40)  # a plausible start byte, then noise
                s.sendto(bytes(data), ("127.0.0.1", port))
                sent += 1
        assert sent > 200
        wait_for(lambda: vehicle.stats.bad_frames > 100, 5.0, "the vehicle to count the bad frames")
        write_waypoints(tmp_path / "m.waypoints", mission(40))
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "-q", "--heartbeat-timeout", "3"]) == 0
        assert len(vehicle.mission.mission()) == 40


# ------------------------------------------------------------------------------------------
# Signing


def test_signing_key_forms() -> None:
    assert signing_key(KEY_HEX) == bytes.fromhex(KEY_HEX)
    import hashlib

    assert signing_key("secret words") == hashlib.sha256(b"secret words").digest()  # MAVProxy's rule


@pytest.mark.parametrize("key_text", [KEY_HEX, "correct horse battery staple"])
def test_signed_upload_and_download_with_the_same_key(tmp_path: Path, capsys: pytest.CaptureFixture[str], key_text: str) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(30))
    with vehicle_running(signing_key=signing_key(key_text)) as (vehicle, url):
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "--signing-key", key_text]) == 0
        assert main(["download", "--connect", url, "-o", str(tmp_path / "b.waypoints"), "--signing-key", key_text]) == 0
        assert len(read_waypoints(tmp_path / "b.waypoints")) == 30
        assert vehicle.stats.signature_rejects == 0


def test_signed_vehicle_ignores_unsigned_and_wrongly_signed_mission_traffic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(12))
    with vehicle_running(signing_key=bytes.fromhex(KEY_HEX)) as (vehicle, url):
        old = wire(mission(3))
        vehicle.mission.set_mission(old)
        # unsigned GCS: it hears the (signed) vehicle, but its MISSION_COUNT is ignored
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "--timeout", "0.1", "--retries", "2"]) == 2
        err = capsys.readouterr().err
        assert "no MISSION_REQUEST for item 0 after MISSION_COUNT" in err and "may need --signing-key" in err
        rejected = vehicle.stats.signature_rejects
        assert rejected >= 3
        # wrong key: the GCS rejects the vehicle's heartbeats, the vehicle rejects the GCS's frames
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "--signing-key", "wrong", "--heartbeat-timeout", "1.2"]) == 2
        err = capsys.readouterr().err
        assert "no heartbeat" in err and "missing or wrong signature" in err
        assert vehicle.stats.signature_rejects > rejected
        assert list(vehicle.mission.mission()) == old


def test_signed_gcs_rejects_an_unsigned_vehicle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_waypoints(tmp_path / "m.waypoints", mission(5))
    with vehicle_running() as (vehicle, url):
        assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "--signing-key", KEY_HEX, "--heartbeat-timeout", "1.2"]) == 2
        assert "frames rejected for a missing or wrong signature" in capsys.readouterr().err
        assert vehicle.mission.mission() == ()


def test_forged_future_timestamp_does_not_lock_out_the_real_sender() -> None:
    # pymavlink's own check records a stream's timestamp before verifying the signature;
    # ours verifies first, so a forged frame cannot make the real sender's frames look replayed.
    key = bytes.fromhex(KEY_HEX)
    receiver = new_mavlink(1, 1)
    enable_signing(receiver, key, timestamp=signing_timestamp(time.time()))
    forger = new_mavlink(255, 190)
    enable_signing(forger, b"\x01" * 32, timestamp=signing_timestamp(time.time()) + 10**12)
    real = new_mavlink(255, 190)
    enable_signing(real, key, timestamp=signing_timestamp(time.time()))
    msg = mavlink.MAVLink_mission_request_list_message(1, 1, 0)
    good, bad = parse(receiver, bytes(msg.pack(forger)))
    assert good == [] and "signature" in bad[0].reason
    good, bad = parse(receiver, bytes(msg.pack(real)))
    assert [m.get_type() for m in good] == ["MISSION_REQUEST_LIST"]
    replay = bytes(msg.pack(real))
    assert len(parse(receiver, replay)[0]) == 1 and parse(receiver, replay)[0] == []  # a replay is refused


# ------------------------------------------------------------------------------------------
# Interoperability with independently written MAVLink software


@pytest.fixture
def mavsdk_vehicle() -> Iterator[tuple[Any, list[Any], str]]:
    """MAVSDK's MissionRawServer acting as the vehicle on a free UDP port."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.mission_raw_server import MissionRawServer

    port = free_port()
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.AUTOPILOT))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    server = MissionRawServer(sdk.server_component())
    received: list[Any] = []
    server.subscribe_incoming_mission(lambda result, plan, _: received.append((result, plan)))
    try:
        yield server, received, f"udpout:127.0.0.1:{port}"
    finally:
        sdk.destroy()


def test_mavsdk_mission_raw_server_receives_gcs_upload_and_serves_gcs_download(tmp_path: Path, capsys: pytest.CaptureFixture[str], mavsdk_vehicle: Any) -> None:
    server, received, url = mavsdk_vehicle
    items = mission(60)
    write_waypoints(tmp_path / "m.waypoints", items)
    assert main(["upload", str(tmp_path / "m.waypoints"), "--connect", url, "-q"]) == 0
    assert "uploaded and verified 60 items" in capsys.readouterr().out
    wait_for(lambda: received, 3.0, "MAVSDK's incoming mission")
    result, plan = received[0]
    assert result.name == "SUCCESS" and len(plan.mission_items) == 60
    sent = wire(read_waypoints(tmp_path / "m.waypoints"))
    got = [MissionItem(seq=i.seq, command=i.command, frame=i.frame, param1=i.param1, param2=i.param2, param3=i.param3, param4=i.param4, x=i.x, y=i.y, z=i.z, autocontinue=i.autocontinue) for i in plan.mission_items]
    assert first_difference(sent, got) is None
    assert main(["download", "--connect", url, "-o", str(tmp_path / "back.waypoints"), "-q"]) == 0
    assert first_difference(sent, read_waypoints(tmp_path / "back.waypoints"), float_tol=1e-6) is None


def test_mavsdk_mission_raw_uploads_to_sitl_mock_and_downloads_back() -> None:
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    from mavsdk.plugins.mission_raw import MissionRaw

    items = mission(80)
    with vehicle_running() as (vehicle, url):
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection("udpout://" + url.split(":", 1)[1]) == mavsdk.ConnectionResult.SUCCESS
            system = sdk.first_autopilot(5.0)
            assert system is not None
            raw = MissionRaw(system)
            # MAVSDK insists on exactly one current item
            raw.upload_mission([RawItem(seq=i.seq, frame=i.frame, command=i.command, current=int(i.seq == 0), autocontinue=i.autocontinue, param1=i.param1, param2=i.param2, param3=i.param3, param4=i.param4, x=i.x, y=i.y, z=i.z, mission_type=0) for i in items])
            assert first_difference(wire(items), list(vehicle.mission.mission())) is None
            back = raw.download_mission()
            assert [(b.seq, b.x, b.y, b.command) for b in back] == [(i.seq, i.x, i.y, i.command) for i in items]
        finally:
            sdk.destroy()


def test_mavproxy_uploads_to_sitl_mock_and_saves_it_back(tmp_path: Path) -> None:
    mavproxy = shutil.which("mavproxy.py")
    if mavproxy is None:
        pytest.skip("MAVProxy is not installed (the test command installs it with --no-deps)")
    items = mission(40)
    src = tmp_path / "m.waypoints"
    write_waypoints(src, items)
    saved = tmp_path / "saved.waypoints"
    with vehicle_running() as (vehicle, url):
        log = open(tmp_path / "mavproxy.log", "w")
        proc = subprocess.Popen(
            [mavproxy, f"--master={url}", "--target-system=1", "--target-component=1", f"--state-basedir={tmp_path}", "--default-modules=wp", f"--cmd=wp load {src}"],
            stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
        )
        try:
            wait_for(lambda: len(vehicle.mission.mission()) == 40, 30.0, "MAVProxy's upload")
            stored = vehicle.mission.mission()
            # MAVProxy truncates lat/lon to 1e-7 degree instead of rounding: within one unit
            for mine, theirs in zip(items, stored):
                assert abs(mine.x - theirs.x) <= 1 and abs(mine.y - theirs.y) <= 1 and mine.command == theirs.command
            assert first_difference(wire(items), [replace(t, x=m.x, y=m.y) for m, t in zip(items, stored)]) is None
            assert proc.stdin is not None
            proc.stdin.write(f"wp save {saved}\n")
            proc.stdin.flush()
            wait_for(lambda: saved.exists() and len(saved.read_text().splitlines()) == 41, 15.0, "MAVProxy's wp save")
        finally:
            proc.terminate()  # MAVProxy's "exit" waits on its own threads; SIGTERM is prompt
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdin is not None:
                proc.stdin.close()
            log.close()
    back = read_waypoints(saved)
    # MAVProxy writes 6 decimals, so its file is within 1e-6 degree of ours
    for mine, theirs in zip(items, back):
        assert abs(mine.lat_deg - theirs.lat_deg) <= 1.01e-6 and abs(mine.lon_deg - theirs.lon_deg) <= 1.01e-6
        assert mine.command == theirs.command and theirs.z == pytest.approx(mine.z, abs=1e-5)


def test_sitl_mock_command_line(tmp_path: Path) -> None:
    env = dict(os.environ)
    # The default --listen takes a free port and names it on the readiness line.
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--sysid", "3", "--loss", "0.05", "--seed", "1"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    try:
        assert proc.stderr is not None
        ready = proc.stderr.readline()
        assert "sysid 3 listening on udpin:127.0.0.1:" in ready
        port = int(ready.rsplit(":", 1)[1].split()[0])
        assert port != 0
        link = Link(f"udpout:127.0.0.1:{port}")
        link.heartbeat()
        heartbeat = None
        end = time.monotonic() + 5
        while heartbeat is None and time.monotonic() < end:
            link.heartbeat()
            time.sleep(0.05)
            heartbeat = next((m for m in link.receive() if m.get_type() == "HEARTBEAT"), None)
        link.close()
        assert heartbeat is not None and heartbeat.get_srcSystem() == 3
        assert heartbeat.type == mavlink.MAV_TYPE_QUADROTOR and heartbeat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert heartbeat.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        proc.terminate()
        assert proc.wait(5) == 0
        assert proc.stderr is not None
        proc.stderr.close()
    bad = subprocess.run([sys.executable, "-m", "sitl_mock", "--loss", "1.5"], capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "probability in [0, 1]" in bad.stderr and "Traceback" not in bad.stderr


class _CountingVehicle(Vehicle):
    def __init__(self, config: VehicleConfig) -> None:
        super().__init__(config)
        self.steps = 0

    def step(self, now_s: float) -> None:
        self.steps += 1


def test_vehicle_forgets_silent_gcs_and_steps_at_a_bounded_rate() -> None:
    """A GCS address silent for conn.timeout is no longer sent to (each stale one cost a sendto
    per message), the live one still is; a datagram flood does not run `step` per datagram."""
    vehicle = _CountingVehicle(VehicleConfig(listen="udpin:127.0.0.1:0", heartbeat_period_s=0.05))
    assert vehicle.conn.client_timeout_s == GCS_SILENT_TIMEOUT_S
    vehicle.conn.client_timeout_s = 0.3  # shortened for the test
    port = vehicle.port
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    stale, live = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for s in (stale, live):
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        gcs = new_mavlink(255, 190)
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        frame = hb.pack(gcs)
        stale.sendto(frame, ("127.0.0.1", port))
        end = time.monotonic() + 1.2
        flood_start, steps_before, sent = time.monotonic(), vehicle.steps, 0
        while time.monotonic() < end:
            live.sendto(frame, ("127.0.0.1", port))  # the live GCS never goes quiet
            sent += 1
            time.sleep(0.0002)
        flood_s = time.monotonic() - flood_start
        steps = vehicle.steps - steps_before
        assert sent > 1000
        assert steps <= flood_s / vehicle.min_step_period_s + 5, (steps, sent)

        def drain(s: socket.socket) -> int:
            n = 0
            while True:
                try:
                    s.recv(4096)
                except BlockingIOError:
                    return n
                n += 1

        drain(stale), drain(live)
        time.sleep(0.3)  # vehicle heartbeats at 20 Hz meanwhile
        live.sendto(frame, ("127.0.0.1", port))
        time.sleep(0.3)
        assert drain(live) >= 3
        assert drain(stale) == 0
    finally:
        vehicle.stop()
        thread.join(5)
        vehicle.close()
        stale.close()
        live.close()
