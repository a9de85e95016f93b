"""ArduPilot parameters from the CLI: `gcs export --strict`, `gcs upload --params` against sitl-mock
over real UDP on 127.0.0.1 (OS-chosen ports), MAVProxy's `param load` of our .parm files, and
the parameter exchange (gcs.params.ParamClient) with a deterministic clock and no sockets."""

from __future__ import annotations

import select
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from replay_plans import gentle_plan

from gcs.cli import main
from gcs.link import Link
from gcs.params import ParamClient
from mission.ardupilot import is_script_param
from mission.errors import RemoteProtocolError, TransferTimeout, ValidationFailed
from mission.export import prepare_export
from mission.export.params import format_parm, params_for_items, parse_parm
from mission.export.waypoints import read_waypoints, write_waypoints
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, MissionItem
from mission.mavlink2 import new_mavlink, parse
from mission.plan import Plan, SensorPlan, UavPlan
from mission.protocol import TransferConfig
from mission.readback import differences
from mission.scenario import default_scenario
from sitl_mock.copter import Copter
from sitl_mock.vehicle import FaultConfig, VehicleConfig
from mock_support import serving  # tests/gcs is on the path (its conftest.py imports sitl_support so)

pytestmark = pytest.mark.timeout(60)

REAL32, INT16 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT16



class RecordingCopter(Copter):
    """A Copter that notes which parameters were set when its mission arrived."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.params_at_mission: dict[str, float] | None = None

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        self.params_at_mission = {n: self.parameters.values[n] for n in self.parameters.set_by_gcs}
        super().mission_changed(mission_type, items, now_s)


@contextmanager
def copter_running(sysid: int = 1, **config: Any) -> Iterator[tuple[RecordingCopter, str]]:
    vehicle = RecordingCopter(VehicleConfig(listen="udpin:127.0.0.1:0", sysid=sysid, **config))
    with serving(vehicle) as url:
        yield vehicle, url


def read_back(url: str, name: str, sysid: int = 1) -> tuple[float, int]:
    """(value, type) of one parameter by PARAM_REQUEST_READ over our own link."""
    link = Link(url)
    try:
        end = time.monotonic() + 3.0
        next_send = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_send:
                link.heartbeat()
                link.send(mavlink.MAVLink_param_request_read_message(sysid, 1, name.encode(), -1))
                next_send = time.monotonic() + 0.3
            select.select([link.fileno()], [], [], 0.05)
            for m in link.receive():
                if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    return float(m.param_value), int(m.param_type)
        raise AssertionError(f"no PARAM_VALUE for {name}")
    finally:
        link.close()


@pytest.fixture(scope="module")
def gentle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The replay's 3-UAV 10 m/s plan, exported (uav<N>.waypoints and uav<N>.parm)."""
    out = tmp_path_factory.mktemp("gentle")
    prepare_export(gentle_plan(), "waypoints,parm").write(out)
    return out


# --- gcs export --strict ------------------------------------------------------------------------


@pytest.fixture
def fast_plan_file(tmp_path: Path) -> Path:
    """One UAV at 25 m/s for 10 slots (the paper scenario allows 30): above WPNAV_SPEED's 20 m/s."""
    scenario = default_scenario().with_values(
        time={"slots": 10}, uavs={"count": 1, "end_m": [250.0, 0.0]}, sensors={"positions_m": [[30.0, 20.0]]}
    )
    x = np.arange(11) * 25.0
    plan = Plan(
        scenario=scenario,
        uavs=(UavPlan(id=1, role="collector", positions_m=np.column_stack([x, 0 * x]), altitude_m=100.0, energy_j=0.0, max_speed_mps=25.0),),
        sensor_per_slot=np.array([0, 0, 1, 1, 1, 0, 0, 0, 0, 0]),
        sensors=(SensorPlan(id=1, estimate_m=np.array([30.0, 20.0]), uncertainty_radius_m=10.0, data_bits=1.0, data_bits_relaxed=1.0),),
    )
    return plan.save(tmp_path / "p" / "plan.json")


def test_export_warns_naming_the_legs_and_strict_refuses_with_no_output(fast_plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["export", str(fast_plan_file), "-o", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    speed_seqs = [i.seq for i in read_waypoints(out / "uav1.waypoints") if i.command == MAV_CMD_DO_CHANGE_SPEED]
    assert len(err) == 1 and err[0].startswith("gcs export: warning: uav1: 1 leg beyond WPNAV_SPEED's maximum of 20 m/s, ")
    assert f"fastest item {speed_seqs[0]} at 25.00 m/s" in err[0]
    flight = {k: v for k, v in parse_parm((out / "uav1.parm").read_text()).items() if k != "SCR_ENABLE" and not is_script_param(k) and not k.startswith("FENCE_")}
    assert flight == {"WPNAV_SPEED": 2000.0, "ANGLE_MAX": 6500.0}  # 25 m/s: tan = (8.630 + 12.234) / 9.807 = 2.1275, 64.8 degrees

    strict = tmp_path / "strict"
    assert main(["export", str(fast_plan_file), "-o", str(strict), "--strict"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs export: error: --strict: the plan asks more than ArduCopter can be set for: uav1: 1 leg")
    assert f"item {speed_seqs[0]} at 25.00 m/s" in lines[0] and captured.out == ""
    assert not strict.exists()  # no partial output


def test_plan_strict_writes_not_even_plan_json(fast_plan_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    fast = Plan.load(fast_plan_file)
    monkeypatch.setattr("mission.planner.make_plan", lambda scenario, progress: fast)  # no optimiser: the export is under test
    out = tmp_path / "planned"
    assert main(["plan", "-o", str(out), "-q", "--strict"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs plan: error: --strict: the plan asks more than ArduCopter can be set for: uav1: 1 leg")
    assert not out.exists()


def test_strict_passes_a_plan_within_the_limits(gentle_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_file = gentle_plan().save(tmp_path / "g" / "plan.json")
    assert main(["export", str(plan_file), "-o", str(tmp_path / "o"), "--strict", "--formats", "parm"]) == 0
    assert capsys.readouterr().err == ""
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["uav1.parm", "uav2.parm", "uav3.parm"]


# --- gcs upload --params against sitl-mock ------------------------------------------------------


def test_upload_params_sets_and_verifies_each_vehicle_before_its_mission(gentle_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with ExitStack() as stack:
        running = [stack.enter_context(copter_running(sysid=i)) for i in (1, 2, 3)]
        argv = ["upload", str(gentle_dir), "--params"] + [a for _, url in running for a in ("--connect", url)]
        t0 = time.monotonic()
        assert main(argv) == 0
        wall_s = time.monotonic() - t0
        out, err = capsys.readouterr()
        for i, (vehicle, url) in enumerate(running, start=1):
            # without --reboot the script's parameters wait for the boot that starts it (tests/gcs/test_reboot.py)
            want = {k: v for k, v in parse_parm((gentle_dir / f"uav{i}.parm").read_text()).items() if not is_script_param(k)}
            assert vehicle.params_at_mission == want  # all set before the mission arrived
            # stored as ArduCopter keeps it (sitl_mock.copter): the same mission, not the same bytes
            assert differences(read_waypoints(gentle_dir / f"uav{i}.waypoints"), vehicle.mission.mission()) == []
            assert f"uav{i} {url}: set and verified {len(want)} parameters" in out
            assert f"gcs upload: uav{i}: WPNAV_SPEED = {want['WPNAV_SPEED']:g} (was 1000)" in err
            assert read_back(url, "WPNAV_SPEED", sysid=i) == (want["WPNAV_SPEED"], REAL32)
            assert vehicle.autopilot.flight.params.default_speed_mps == want["WPNAV_SPEED"] / 100.0
        assert out.index("set and verified") < out.index("uploaded and verified")
    assert wall_s < 5.0


def test_a_lost_param_value_is_retried(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission_file = tmp_path / "uav1.waypoints"
    items = [
        MissionItem(seq=0, command=16, frame=0),
        MissionItem(seq=1, command=22, z=50.0),
        MissionItem(seq=2, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=12.341, param3=-1.0),
    ]
    write_waypoints(mission_file, items)
    ps = params_for_items(1, items, max_accel_mps2=2.5)
    parm = tmp_path / "fast.parm"
    # four more, so that 14 exchanges make a retry all but certain (no loss in any: 0.49^14 = 5e-5)
    extra = {"WPNAV_SPEED_UP": 300.0, "WPNAV_SPEED_DN": 200.0, "WPNAV_RADIUS": 150.0, "LAND_SPEED": 60.0}
    parm.write_text(format_parm(ps) + "".join(f"{k} {v:g}\n" for k, v in extra.items()))
    # 30% of the vehicle's sends and receives lost (seeded); the mission transfer gets room too
    with copter_running(faults=FaultConfig(loss=0.3, seed=3)) as (vehicle, url):
        assert main(["upload", str(mission_file), "--params", str(parm), "--connect", url, "--timeout", "0.3", "--retries", "20", "-q"]) == 0
        out = capsys.readouterr().out
        line = next(x for x in out.splitlines() if "parameters" in x)
        retries = int(line.split(", ")[-1].split()[0])
        assert retries > 0 and "set and verified 7 parameters" in line
        assert vehicle.params_at_mission == {"WPNAV_SPEED": 1235.0, "WPNAV_ACCEL": 250.0, "ANGLE_MAX": 3700.0, **extra}
        assert vehicle.stats.dropped_in + vehicle.stats.dropped_out > 0


class ForgetfulCopter(RecordingCopter):
    """Loses the first PARAM_VALUE it sends for each parameter: the read's answer."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.lost: list[str] = []

    def send(self, msg: Any) -> None:
        if msg.get_type() == "PARAM_VALUE":
            name = msg.param_id.decode() if isinstance(msg.param_id, bytes) else msg.param_id
            if name not in self.lost:
                self.lost.append(name)
                return
        super().send(msg)


def test_each_lost_param_value_is_asked_again(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission_file, parm = write_mission_and_parm(tmp_path, "WPNAV_SPEED 1200\nANGLE_MAX 4000\n")
    vehicle = ForgetfulCopter(VehicleConfig(listen="udpin:127.0.0.1:0", sysid=1))
    port = vehicle.port
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    try:
        assert main(["upload", str(mission_file), "--params", "--connect", f"udpout:127.0.0.1:{port}", "--timeout", "0.2", "-q"]) == 0
    finally:
        vehicle.stop()
        thread.join(5)
        vehicle.close()
    assert vehicle.lost == ["WPNAV_SPEED", "ANGLE_MAX"]
    assert "set and verified 2 parameters" in capsys.readouterr().out and vehicle.params_at_mission == {"WPNAV_SPEED": 1200.0, "ANGLE_MAX": 4000.0}


def write_mission_and_parm(tmp_path: Path, parm_text: str) -> tuple[Path, Path]:
    mission_file = tmp_path / "uav1.waypoints"
    write_waypoints(mission_file, [MissionItem(seq=0, command=16, frame=0), MissionItem(seq=1, command=22, z=50.0)])
    parm = tmp_path / "uav1.parm"
    parm.write_text(parm_text)
    return mission_file, parm


def test_a_rejected_parameter_is_one_line_and_the_mission_stays_down(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission_file, _ = write_mission_and_parm(tmp_path, "WPNAV_ACCEL 250\nWPNAV_SPEED 2500\n")
    with copter_running() as (vehicle, url):
        assert main(["upload", str(mission_file), "--params", "--connect", url, "-q"]) == 2  # NAME.parm beside the mission
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert len(lines) == 1
        assert lines[0].startswith(f"gcs upload: error: uav1 ({url}): vehicle rejected WPNAV_SPEED = 2500: it kept 1000 after 6 PARAM_SET")
        assert "(vehicle: 'Param denied: WPNAV_SPEED 2500 not in 10..2000')" in lines[0] and f"(from {tmp_path / 'uav1.parm'})" in lines[0]
        assert vehicle.mission.mission() == () and out == ""


def test_a_parameter_the_vehicle_does_not_know_times_out_by_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission_file, parm = write_mission_and_parm(tmp_path, "WPNAV_SPEED 1200\nATC_ANGLE_MAX 45\n")
    with copter_running() as (vehicle, url):
        assert main(["upload", str(mission_file), "--params", str(parm), "--connect", url, "--timeout", "0.2", "--retries", "2", "-q"]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and "ATC_ANGLE_MAX: no PARAM_VALUE after 3 x PARAM_REQUEST_READ (unknown to the vehicle?)" in lines[0]
        assert vehicle.mission.mission() == ()


def test_bad_params_input_is_exit_2_before_any_traffic(gentle_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("uav1.waypoints", "uav2.waypoints", "uav1.parm"):
        shutil.copy(gentle_dir / name, tmp_path / name)
    urls = ["--connect", "udpout:127.0.0.1:9", "--connect", "udpout:127.0.0.1:9"]
    assert main(["upload", str(tmp_path), "--params", *urls]) == 2
    assert capsys.readouterr().err.strip() == f"gcs upload: error: --params: no {tmp_path / 'uav2.parm'} for uav2 (gcs export writes uav<N>.parm)"
    (tmp_path / "uav2.parm").write_text("WPNAV_SPEED 1000 extra\n")
    assert main(["upload", str(tmp_path), "--params", *urls]) == 2
    assert capsys.readouterr().err.strip() == f"gcs upload: error: {tmp_path / 'uav2.parm'}:1: expected NAME VALUE, got 'WPNAV_SPEED 1000 extra'"


# --- MAVProxy --------------------------------------------------------------------------------


def test_mavproxy_param_load_accepts_our_file_against_sitl_mock(tmp_path: Path) -> None:
    mavproxy = shutil.which("mavproxy.py")
    if mavproxy is None:
        pytest.skip("MAVProxy is not installed (the test command installs it with --no-deps)")
    ps = params_for_items(1, [MissionItem(seq=2, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=30.0)], max_accel_mps2=3.0)
    parm = tmp_path / "uav1.parm"
    parm.write_text(format_parm(ps))  # warnings and reasons as comments: MAVProxy must skip them
    # all three differ from the stock values: MAVProxy skips a value the vehicle already has
    want = {"WPNAV_SPEED": 2000.0, "WPNAV_ACCEL": 300.0, "ANGLE_MAX": 7100.0}
    assert parse_parm(parm.read_text()) == want
    with copter_running() as (vehicle, url):
        log_path = tmp_path / "mavproxy.log"
        with open(log_path, "w") as log:
            proc = subprocess.Popen(
                [mavproxy, f"--master={url}", "--no-state", "--default-modules=param", f"--state-basedir={tmp_path}"],
                stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
            )
            try:
                # `param load` only sets parameters MAVProxy has fetched: wait for the list first
                end = time.monotonic() + 20.0
                while f"Received {len(vehicle.parameters.names)} parameters" not in log_path.read_text() and time.monotonic() < end:
                    time.sleep(0.05)
                assert proc.stdin is not None
                proc.stdin.write(f"param load {parm}\n")
                proc.stdin.flush()
                while time.monotonic() < end and not (vehicle.parameters.set_by_gcs == set(want) and "Loaded 3" in log_path.read_text()):
                    time.sleep(0.05)
            finally:
                assert proc.stdin is not None
                proc.stdin.close()
                proc.terminate()  # MAVProxy's "exit" waits on its own threads; SIGTERM is prompt
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)
        assert "Loaded 3 parameters" in log_path.read_text() and "(changed 3)" in log_path.read_text()
        for name, value in want.items():
            assert read_back(url, name) == (value, INT16 if name == "ANGLE_MAX" else REAL32)


# --- the exchange, deterministic -------------------------------------------------------------


class Vehicle:
    """Encodes what a vehicle (sysid 1) would send, decoded as the GCS would get it."""

    def __init__(self) -> None:
        self.mav = new_mavlink(1, 1)
        self.gcs = new_mavlink(255, 190)

    def __call__(self, msg: Any) -> Any:
        [decoded], _ = parse(self.gcs, msg.pack(self.mav))
        return decoded

    def value(self, name: str, value: float, param_type: int = REAL32) -> Any:
        return self(mavlink.MAVLink_param_value_message(name.encode(), value, param_type, 10, 0))


def kinds(messages: list[Any]) -> list[tuple[str, str]]:
    return [(m.get_type(), m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id) for m in messages]


CONFIG = TransferConfig(timeout_s=1.0, retries=2, adaptive=False)


def test_client_reads_then_sets_each_and_confirms_the_echo() -> None:
    v = Vehicle()
    c = ParamClient([("WPNAV_SPEED", 1500.0), ("ANGLE_MAX", 4500.0)], target_system=1, target_component=1, config=CONFIG)
    assert kinds(c.start(0.0)) == [("PARAM_REQUEST_READ", "WPNAV_SPEED"), ("PARAM_REQUEST_READ", "ANGLE_MAX")]
    [s] = c.receive(v.value("ANGLE_MAX", 3000.0, INT16), 0.01)
    assert kinds([s]) == [("PARAM_SET", "ANGLE_MAX")] and s.param_type == INT16 and s.param_value == 4500.0
    [s] = c.receive(v.value("WPNAV_SPEED", 1000.0), 0.02)
    assert s.param_type == REAL32
    assert c.receive(v.value("ANGLE_MAX", 4500.0, INT16), 0.03) == [] and not c.done
    c.receive(v.value("WPNAV_SPEED", 1500.0), 0.04)
    assert c.done and c.error is None and c.retries == 0
    assert [(r.name, r.old_value, r.value, r.param_type) for r in c.results] == [("WPNAV_SPEED", 1000.0, 1500.0, REAL32), ("ANGLE_MAX", 3000.0, 4500.0, INT16)]


def test_client_float32_rounding_is_a_match() -> None:
    v = Vehicle()
    c = ParamClient([("WPNAV_JERK", 1.1)], target_system=1, target_component=1, config=CONFIG)
    c.start(0.0)
    c.receive(v.value("WPNAV_JERK", 1.0), 0.01)
    c.receive(v.value("WPNAV_JERK", 1.1), 0.02)  # 1.1 as float32 is 1.10000002384
    assert c.done and c.error is None


def test_client_resends_on_timeout_then_gives_up_naming_the_parameter() -> None:
    v = Vehicle()
    c = ParamClient([("WPNAV_SPEED", 1500.0)], target_system=1, target_component=1, config=CONFIG)
    c.start(0.0)
    assert c.poll(0.99) == [] and kinds(c.poll(1.0)) == [("PARAM_REQUEST_READ", "WPNAV_SPEED")]
    [s] = c.receive(v.value("WPNAV_SPEED", 1000.0), 1.5)  # the read answered late
    assert kinds(c.poll(2.5)) == [("PARAM_SET", "WPNAV_SPEED")]  # the echo was lost: set again
    assert kinds(c.poll(3.5)) == [("PARAM_SET", "WPNAV_SPEED")]
    assert c.poll(4.5) == [] and c.done
    assert isinstance(c.error, TransferTimeout) and str(c.error) == "WPNAV_SPEED: no PARAM_VALUE after 3 x PARAM_SET"
    assert c.retries == 3


def test_client_takes_a_stale_echo_as_a_reason_to_resend_and_repeated_refusal_as_rejection() -> None:
    v = Vehicle()
    c = ParamClient([("WPNAV_SPEED", 2500.0)], target_system=1, target_component=1, config=CONFIG)
    c.start(0.0)
    c.receive(v.value("WPNAV_SPEED", 1000.0), 0.01)
    c.receive(v(mavlink.MAVLink_statustext_message(4, b"Param denied: WPNAV_SPEED 2500 not in 10..2000")), 0.02)
    for k in range(2):  # the first refusals could be late answers to the read: set again at once
        assert kinds(c.receive(v.value("WPNAV_SPEED", 1000.0), 0.03 + k)) == [("PARAM_SET", "WPNAV_SPEED")]
    assert c.receive(v.value("WPNAV_SPEED", 1000.0), 0.1) == [] and c.done
    assert isinstance(c.error, RemoteProtocolError)
    assert str(c.error) == "vehicle rejected WPNAV_SPEED = 2500: it kept 1000 after 3 PARAM_SET (vehicle: 'Param denied: WPNAV_SPEED 2500 not in 10..2000')"


def test_client_type_change_fails_validation_and_other_systems_are_ignored() -> None:
    v = Vehicle()
    c = ParamClient([("ANGLE_MAX", 4500.0)], target_system=1, target_component=1, config=CONFIG)
    c.start(0.0)
    other = new_mavlink(7, 1)
    [stray], _ = parse(v.gcs, mavlink.MAVLink_param_value_message(b"ANGLE_MAX", 1.0, INT16, 1, 0).pack(other))
    assert c.receive(stray, 0.01) == []  # another vehicle's answer
    c.receive(v.value("ANGLE_MAX", 3000.0, INT16), 0.02)
    c.receive(v.value("ANGLE_MAX", 4500.0, mavlink.MAV_PARAM_TYPE_INT32), 0.03)
    assert isinstance(c.error, ValidationFailed) and c.error.exit_status == 1 and "type 6, the vehicle reported type 4" in str(c.error)


def test_a_real32_echo_is_arducopters_answer_to_any_param_set() -> None:
    # Measured on ArduCopter 4.7 SITL: SCR_ENABLE reads back as INT8 (2), and the PARAM_VALUE
    # that answers its PARAM_SET says REAL32 (9) (ANGLE_MAX keeps INT16). A confirmation.
    v = Vehicle()
    c = ParamClient([("ANGLE_MAX", 4500.0)], target_system=1, target_component=1, config=CONFIG)
    c.start(0.0)
    c.receive(v.value("ANGLE_MAX", 3000.0, INT16), 0.02)
    c.receive(v.value("ANGLE_MAX", 4500.0, REAL32), 0.03)
    assert c.done and c.error is None
