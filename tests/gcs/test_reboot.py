"""Rebooting for SCR_ENABLE: gcs.reboot.RebootClient with a deterministic clock and no sockets, and
`gcs upload --params [--reboot]` against sitl-mock over real UDP on 127.0.0.1 (OS-chosen ports),
where the wake-up script's WSN_* parameters exist only after a boot with SCR_ENABLE 1."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.cli import main
from gcs.reboot import RebootClient
import mission.ardupilot
from mission.ardupilot import SCRIPT_PARAMS
from mission.errors import RemoteProtocolError, TransferTimeout
from mission.export.params import format_parm, params_for_items, parse_parm
from mission.export.waypoints import write_waypoints
from mission.items import MAV_CMD_DO_SEND_SCRIPT_MESSAGE, MAV_FRAME_MISSION, MissionItem
from mission.mavlink2 import new_mavlink, parse
from mission.protocol import TransferConfig
from sitl_mock.copter import Copter
from sitl_mock.vehicle import VehicleConfig
from mock_support import serving  # tests/gcs is on the path (its conftest.py imports sitl_support so)

pytestmark = pytest.mark.timeout(60)

REBOOT = mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
BOOT, STANDBY = mavlink.MAV_STATE_BOOT, mavlink.MAV_STATE_STANDBY
CONFIG = TransferConfig(timeout_s=1.0, retries=2, adaptive=False)
#: Where the package installs wsn_wakeup.lua: the mock vehicle's scripts folder here.
SCRIPTS = Path(mission.ardupilot.__file__).parent


class Vehicle:
    """Encodes what a vehicle (sysid 1, component 1) would send, decoded as the GCS gets it."""

    def __init__(self) -> None:
        self.mav = new_mavlink(1, 1)
        self.gcs = new_mavlink(255, 190)

    def __call__(self, msg: Any) -> Any:
        [decoded], _ = parse(self.gcs, msg.pack(self.mav))
        return decoded

    def heartbeat(self, status: int) -> Any:
        return self(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, status, 3))

    def ack(self, result: int, command: int = REBOOT) -> Any:
        return self(mavlink.MAVLink_command_ack_message(command, result, 0, 0, 255, 190))


def client(**kw: Any) -> RebootClient:
    return RebootClient(target_system=1, target_component=1, config=CONFIG, come_back_s=10.0, silence_s=2.0, **kw)


def test_reboot_waits_for_a_new_boot_not_for_the_old_heartbeats() -> None:
    v, c = Vehicle(), client()
    [cmd] = c.start(0.0)
    assert (cmd.get_type(), cmd.command, cmd.param1, cmd.confirmation) == ("COMMAND_LONG", REBOOT, 1.0, 0)
    assert c.receive(v.ack(mavlink.MAV_RESULT_ACCEPTED, command=mavlink.MAV_CMD_COMPONENT_ARM_DISARM), 0.05) == [] and c.phase == "command"
    c.receive(v.ack(mavlink.MAV_RESULT_ACCEPTED), 0.1)
    assert c.phase == "restart"
    c.receive(v.heartbeat(STANDBY), 0.2)  # sent before the restart: not the vehicle coming back
    assert c.phase == "restart" and not c.done
    c.receive(v.heartbeat(BOOT), 0.9)
    c.receive(v.heartbeat(BOOT), 1.4)
    assert c.phase == "boot"
    c.receive(v.heartbeat(STANDBY), 2.0)
    assert c.done and c.error is None and c.back_s == 2.0 and c.acked_s == 0.1 and c.retries == 0


def test_reboot_resends_a_lost_command_and_takes_silence_or_boot_as_the_restart() -> None:
    v, c = Vehicle(), client()
    c.start(0.0)
    assert c.poll(0.99) == []
    [again] = c.poll(1.0)
    assert again.confirmation == 1 and c.retries == 1
    c.receive(v.heartbeat(BOOT), 1.5)  # its ACK was lost, not the command
    c.receive(v.heartbeat(STANDBY), 2.5)
    assert c.done and c.error is None

    c = client()
    c.start(0.0)
    c.receive(v.ack(mavlink.MAV_RESULT_ACCEPTED), 0.1)
    assert c.next_deadline_s == pytest.approx(2.1)
    c.poll(2.1)  # two seconds without a word: restarting, though no BOOT heartbeat came through
    assert c.phase == "boot"
    c.receive(v.heartbeat(STANDBY), 3.0)
    assert c.done and c.error is None


def test_reboot_refused_or_never_back_are_errors() -> None:
    v, c = Vehicle(), client()
    c.start(0.0)
    c.receive(v(mavlink.MAVLink_statustext_message(2, b"Reboot refused: vehicle is armed")), 0.05)
    c.receive(v.ack(mavlink.MAV_RESULT_FAILED), 0.1)
    assert c.done and isinstance(c.error, RemoteProtocolError)
    assert str(c.error) == "vehicle refused the reboot: MAV_RESULT_FAILED (vehicle: 'Reboot refused: vehicle is armed')"

    c = client()
    c.start(0.0)
    for t in (1.0, 2.0):
        assert len(c.poll(t)) == 1
    c.poll(3.0)
    assert isinstance(c.error, TransferTimeout) and str(c.error) == "no COMMAND_ACK to MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN after 3 sends"

    c = client()
    c.start(0.0)
    c.receive(v.ack(mavlink.MAV_RESULT_ACCEPTED), 0.1)
    c.receive(v.heartbeat(BOOT), 1.0)
    for t in range(2, 12):  # the ACK at 0.1 s: given up at 10.1 s
        c.receive(v.heartbeat(BOOT), float(t))
        c.poll(float(t) + 0.05)
    assert isinstance(c.error, TransferTimeout) and str(c.error) == "not back from the reboot within 10 s (still in MAV_STATE_BOOT)"
    other = new_mavlink(7, 1)
    [stray], _ = parse(v.gcs, mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, STANDBY, 3).pack(other))
    c = client()
    c.start(0.0)
    c.receive(v.ack(mavlink.MAV_RESULT_ACCEPTED), 0.1)
    c.receive(v.heartbeat(BOOT), 0.5)
    assert c.receive(stray, 0.6) == [] and not c.done  # another vehicle's heartbeat


# --- gcs upload --params [--reboot] against sitl-mock ---------------------------------------------


class RecordingCopter(Copter):
    """A Copter that notes the parameters set when its mission arrived, and when it rebooted."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.params_at_mission: dict[str, float] | None = None
        self.rebooted_at: list[float] = []
        self.mission_at: float | None = None

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        self.params_at_mission = {n: self.parameters.values[n] for n in self.parameters.set_by_gcs}
        self.mission_at = now_s
        super().mission_changed(mission_type, items, now_s)

    def rebooted(self, now_s: float) -> None:
        self.rebooted_at.append(now_s)
        super().rebooted(now_s)


@contextmanager
def copter_running() -> Iterator[tuple[RecordingCopter, str]]:
    vehicle = RecordingCopter(VehicleConfig(listen="udpin:127.0.0.1:0", sysid=1, reboot_silence_s=0.3, reboot_boot_s=0.5), scripts_dir=SCRIPTS)
    with serving(vehicle) as url:
        yield vehicle, url


@pytest.fixture
def mission_dir(tmp_path: Path) -> Path:
    """uav1.waypoints with one wake-up, and its uav1.parm as the exporter writes it."""
    items = [
        MissionItem(seq=0, command=16, frame=0),
        MissionItem(seq=1, command=22, z=50.0),
        MissionItem(seq=2, command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE, frame=MAV_FRAME_MISSION, param1=1.0, param2=5.0, param3=0.0),
    ]
    write_waypoints(tmp_path / "uav1.waypoints", items)
    (tmp_path / "uav1.parm").write_text(format_parm(params_for_items(1, items, max_accel_mps2=math.inf)))
    return tmp_path


def test_reboot_makes_the_scripts_parameters_and_the_mission_follows(mission_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    want = parse_parm((mission_dir / "uav1.parm").read_text())
    assert want["SCR_ENABLE"] == 1 and all(p.name in want for p in SCRIPT_PARAMS)
    with copter_running() as (vehicle, url):
        t0 = time.monotonic()
        assert main(["upload", str(mission_dir / "uav1.waypoints"), "--params", "--reboot", "--connect", url]) == 0
        wall_s = time.monotonic() - t0
        out, err = capsys.readouterr()
        assert "gcs upload: uav1: SCR_ENABLE = 1 (was 0)" in err
        assert "gcs upload: uav1: SCR_ENABLE changed: takes effect after a reboot; rebooting" in err
        assert "gcs upload: uav1: rebooted, out of MAV_STATE_BOOT" in err
        assert err.index("rebooting") < err.index("rebooted") < err.index("WSN_ENABLE = 1 (was 1)")
        assert f"uav1 {url}: set and verified {len(want)} parameters" in out and ", rebooted (" in out
        assert vehicle.reboots == 1 and vehicle.parameters.scripting
        assert vehicle.params_at_mission == want  # every parameter, the script's too, before the mission
        assert vehicle.mission_at is not None and vehicle.mission_at > vehicle.rebooted_at[0]
        assert out.index("set and verified") < out.index("uploaded and verified")

        # Again, SCR_ENABLE already 1: no reboot, the script's parameters in the same run.
        assert main(["upload", str(mission_dir / "uav1.waypoints"), "--params", "--reboot", "--connect", url, "-q"]) == 0
        out, err = capsys.readouterr()
        assert err == "" and vehicle.reboots == 1 and f"set and verified {len(want)} parameters" in out and "rebooted" not in out
    assert wall_s < 5.0


def test_without_reboot_it_says_so_and_leaves_the_scripts_parameters(mission_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    want = parse_parm((mission_dir / "uav1.parm").read_text())
    script = [p.name for p in SCRIPT_PARAMS]
    with copter_running() as (vehicle, url):
        assert main(["upload", str(mission_dir / "uav1.waypoints"), "--params", "--connect", url, "-q"]) == 0
        out, err = capsys.readouterr()
        assert err.splitlines() == [
            "gcs upload: uav1: SCR_ENABLE changed: takes effect only after a reboot (reboot the vehicle, or use --reboot)",
            f"gcs upload: uav1: not set, as they exist only once the script runs after that reboot: {', '.join(script)}",
        ]
        assert f"set and verified {len(want) - len(script)} parameters" in out and f"; {len(script)} left until the vehicle reboots" in out
        assert "uploaded and verified 3 items" in out
        assert vehicle.reboots == 0 and not vehicle.parameters.scripting
        assert vehicle.params_at_mission == {k: v for k, v in want.items() if k not in script}


def test_a_script_parameter_the_vehicle_does_not_have_names_the_script(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # No SCR_ENABLE in the file: WSN_OUT_TYPE is asked for at once, and scripting is off.
    write_waypoints(tmp_path / "uav1.waypoints", [MissionItem(seq=0, command=16, frame=0), MissionItem(seq=1, command=22, z=50.0)])
    (tmp_path / "uav1.parm").write_text("WSN_OUT_TYPE 1\n")
    with copter_running() as (vehicle, url):
        args = ["upload", str(tmp_path / "uav1.waypoints"), "--params", "--connect", url, "--timeout", "0.2", "--retries", "1", "-q"]
        assert main(args) == 2
        [line] = capsys.readouterr().err.splitlines()
        assert "WSN_OUT_TYPE: no PARAM_VALUE after 2 x PARAM_REQUEST_READ (unknown to the vehicle?)" in line
        assert "(wsn_wakeup.lua declares it: is the script in the vehicle's scripts/ folder, and was SCR_ENABLE 1 at boot?)" in line
        assert vehicle.mission.mission() == ()


def test_reboot_needs_params(mission_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["upload", str(mission_dir / "uav1.waypoints"), "--reboot", "--connect", "udpout:127.0.0.1:9"]) == 2
    assert "--reboot goes with --params" in capsys.readouterr().err
