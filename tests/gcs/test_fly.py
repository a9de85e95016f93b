"""`gcs fly` on mock vehicles over real UDP: the pre-flight, the synchronised start, the live
status, the records, and every fault (a silent vehicle, a mode change not ours, Ctrl-C) sending
the others the abort action while the recording goes on."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link
from mission.export import export_plan
from mission.geo import LocalFrame
from mission.plan import Plan
from sitl_mock.log import read_flight_log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay_plans import copy_plan_dir, gentle_plan  # noqa: E402  (3 UAVs within a copter's limits, 72 s)

LISTENING = re.compile(r"listening on udpin:127\.0\.0\.1:(\d+)")
SPEEDUP = 10.0  # the 72 s plan in about 7 s of wall time: long enough to break into


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fly")
    plan = gentle_plan()
    plan.save(out / "plan.json")
    export_plan(plan, out)
    return out


@contextmanager
def mock_fleet(plan_dir: Path, work: Path, *, home_offset_m: tuple[float, float] = (0.0, 0.0)) -> Iterator[tuple[list[str], list[subprocess.Popen[str]], list[Path]]]:
    """One `python -m sitl_mock` per UAV, homed at its launch point (UAV 2 shifted by
    home_offset_m); yields the URLs to connect to, the processes and their flight logs."""
    plan = Plan.load(plan_dir / "plan.json")
    frame = LocalFrame.at(plan.scenario.area.home)
    procs, logs, urls = [], [], []
    origin = time.monotonic()  # one simulated time base, as gcs replay gives its vehicles
    try:
        for k, u in enumerate(plan.uavs):
            xy = u.launch_m + (home_offset_m if k == 1 else (0.0, 0.0))
            lat, lon = (float(v) for v in frame.to_wgs84(xy))
            log = work / f"mock{u.id}.jsonl"
            argv = [sys.executable, "-m", "sitl_mock", "--sysid", str(k + 1), "--speedup", str(SPEEDUP), "--accel-mps2", "inf", f"--home={lat!r},{lon!r},{plan.scenario.area.home.alt_m!r}", "--log", str(log), f"--clock-origin={origin!r}"]
            # UAV 1 as its uav1.parm and the exported scripts/ set up a vehicle: the wake-up script runs
            argv += ["--scripts", str(plan_dir / "scripts"), "--param", "SCR_ENABLE=1"] if k == 0 else []
            procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
            logs.append(log)
        for p in procs:
            assert p.stderr is not None
            match = LISTENING.search(p.stderr.readline())
            assert match is not None
            urls.append(f"udpout:127.0.0.1:{match.group(1)}")
        yield urls, procs, logs
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.terminate()
            p.wait(timeout=10)
            assert p.stderr is not None
            p.stderr.close()


def fly_argv(plan_dir: Path, urls: list[str], *extra: str) -> list[str]:
    args = [sys.executable, "-m", "gcs", "fly", str(plan_dir)]
    for url in urls:
        args += ["--connect", url]
    return args + ["--upload", "--params", "--speedup", str(SPEEDUP), "--preflight-wait", "5", *extra]


def events(log: Path, kind: str) -> list:
    return read_flight_log(log).events_of(kind)


def test_dry_run_checks_every_vehicle_and_arms_none(plan_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path) as (urls, _procs, logs):
        r = subprocess.run(fly_argv(out, urls, "--dry-run"), capture_output=True, text=True, timeout=120)
        # again without --upload: the missions on board are read back and mean what the files say
        # (the mock stores them as ArduPilot does: its own home as item 0, frame 0 for DO_ items)
        again = subprocess.run([a for a in fly_argv(out, urls, "--dry-run") if a != "--upload"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout + again.stderr
    assert re.search(r"^uav 3\s+mission\s+pass\s+\d+ items on the vehicle as in uav3.waypoints", again.stdout, re.M), again.stdout
    assert r.returncode == 0, r.stderr
    for uav in (1, 2, 3):
        for name in ("parameters", "heartbeat", "gps", "prearm", "battery", "home", "mission"):
            assert re.search(rf"^uav {uav}\s+{name}\s+pass", r.stdout, re.M), (uav, name, r.stdout)
    assert "dry run" in r.stdout
    assert all(events(log, "armed") == [] for log in logs)


def test_without_params_the_vehicles_parameters_are_read_back_and_a_difference_fails(plan_dir: Path, tmp_path: Path) -> None:
    # The mocks boot with the stock WPNAV_SPEED (10 m/s); the plan's uav<N>.parm asks 9.96 m/s.
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path) as (urls, _procs, logs):
        argv = [a for a in fly_argv(out, urls, "--dry-run") if a != "--params"]
        r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    line = re.search(r"^uav 1\s+parameters\s+FAIL\s+(.*)$", r.stdout, re.M)
    assert line is not None and "WPNAV_SPEED is 1000 on the vehicle but 996 in the file" in line.group(1), r.stdout
    assert "nothing was armed" in r.stderr
    assert all(events(log, "armed") == [] for log in logs)


def test_no_confirmation_no_terminal_nothing_armed(plan_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path) as (urls, _procs, logs):
        r = subprocess.run(fly_argv(out, urls), capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and "--yes" in r.stderr and "Traceback" not in r.stderr
    assert all(events(log, "armed") == [] for log in logs)


def test_a_home_away_from_the_launch_point_fails_the_preflight(plan_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path, home_offset_m=(30.0, 40.0)) as (urls, _procs, logs):
        r = subprocess.run(fly_argv(out, urls, "--yes"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    line = re.search(r"^uav 2\s+home\s+FAIL\s+(.*)$", r.stdout, re.M)
    assert line is not None and line.group(1).startswith("50.0 m from the launch point"), r.stdout
    assert re.search(r"^uav 1\s+home\s+pass", r.stdout, re.M)
    assert "nothing was armed" in r.stderr
    assert all(events(log, "armed") == [] for log in logs)


def test_the_fleet_flies_the_plan_records_it_and_the_check_passes(plan_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path) as (urls, _procs, logs):
        r = subprocess.run(fly_argv(out, urls, "--yes"), capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    status = [line for line in r.stderr.splitlines() if line.startswith("t ")]
    assert len(status) >= 3  # about one a second over ~7 s of flight
    assert re.search(r"uav 2 AUTO item \d+/\d+ late [+-]\d+\.\d s pop \d+ m uav1 \d+ m near \d+ m", status[len(status) // 2])
    for uav in (1, 2, 3):
        tlog = out / "flight" / f"uav{uav}.tlog"
        assert tlog.stat().st_size > 5_000
    starts = [events(log, "mission_start")[0].t_s for log in logs]
    assert max(starts) - min(starts) < 0.5  # simulated s: the three starts went out in one pass
    report = json.loads((out / "check.json").read_text())
    assert report["passed"], [c for c in report["checks"] if not c["pass"]]


@contextmanager
def flying(plan_dir: Path, urls: list[str], *extra: str) -> Iterator[subprocess.Popen[str]]:
    """`gcs fly` in flight: yields once the missions have started."""
    proc = subprocess.Popen(fly_argv(plan_dir, urls, "--yes", *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    end = time.monotonic() + 60
    for line in proc.stderr:
        if "missions started" in line or time.monotonic() > end:
            break
    # In flight, by the fleet's own status line (every 10 s of mission time): a fixed sleep on a
    # loaded machine could outlast the whole 75 s mission.
    for line in proc.stderr:
        fields = line.split()
        if (len(fields) > 2 and fields[0] == "t" and fields[2] == "s" and float(fields[1]) >= 10.0) or time.monotonic() > end:
            break
    assert proc.poll() is None, "the flight ended before the test could act on it"
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=30)


def modes_after_start(log: Path) -> list[str]:
    start = events(log, "mission_start")[0].t_s
    return [e.detail for e in events(log, "mode") if e.t_s >= start]


def test_a_silent_vehicle_sends_the_others_the_abort_action(plan_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path) as (urls, procs, logs):
        with flying(out, urls, "--link-timeout", "1", "--abort", "brake") as fly:
            procs[1].send_signal(signal.SIGSTOP)  # uav 2's link goes dead
            stdout, stderr = fly.communicate(timeout=120)
        procs[1].send_signal(signal.SIGCONT)
    assert fly.returncode == 1, stderr
    assert "uav 2: nothing heard for" in stderr
    assert modes_after_start(logs[0])[-1] == "BRAKE" and modes_after_start(logs[2])[-1] == "BRAKE"
    assert "BRAKE" not in modes_after_start(logs[1])  # the silent one was not sent it
    for uav in (1, 2, 3):
        assert (out / "flight" / f"uav{uav}.tlog").stat().st_size > 0
    assert json.loads((out / "check.json").read_text())["passed"] is False  # what was flown is checked


def test_a_mode_change_not_ours_sends_the_others_the_abort_action(plan_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path) as (urls, _procs, logs):
        with flying(out, urls) as fly:
            pilot = Link(urls[2], source_system=254)  # another ground station takes uav 3
            try:
                for _ in range(3):
                    pilot.heartbeat()
                    pilot.send(mavlink.MAVLink_set_mode_message(3, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_LAND))
                    time.sleep(0.1)
            finally:
                pilot.close()
            stdout, stderr = fly.communicate(timeout=120)
    assert fly.returncode == 1, stderr
    assert "uav 3: mode changed to LAND (not by us" in stderr
    assert modes_after_start(logs[0])[-1] == "LOITER" and modes_after_start(logs[1])[-1] == "LOITER"
    assert modes_after_start(logs[2])[-1] == "LAND"  # the pilot's vehicle is left to the pilot


def test_ctrl_c_sends_every_vehicle_the_abort_action_and_keeps_the_record(plan_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(plan_dir, tmp_path / "plan")
    with mock_fleet(out, tmp_path) as (urls, _procs, logs):
        with flying(out, urls, "--abort", "land") as fly:
            fly.send_signal(signal.SIGINT)
            stdout, stderr = fly.communicate(timeout=120)
    assert fly.returncode == 1, stderr
    assert "interrupted by the operator" in stderr and "Traceback" not in stderr
    for log in logs:
        assert modes_after_start(log)[-1] == "LAND"
    assert (out / "check.json").exists()
