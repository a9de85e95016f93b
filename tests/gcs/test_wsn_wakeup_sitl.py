"""The wake-up script on ArduPilot's own SITL: `gcs upload --params --reboot` turns scripting on
and reboots, the script declares its WSN_* parameters and they are set, and in a flown mission the
DO_SEND_SCRIPT_MESSAGE makes the script report the wake-up at the planned time (simulated time,
from the vehicle's own time_boot_ms) and drive a servo output for the window.

Runs only with ARDUCOPTER_SITL (an ArduCopter SITL binary) and ARDUCOPTER_DEFAULTS (its
copter.parm), started by gcs.sitl through tests/gcs/sitl_support.py; build one from an ArduPilot
checkout with `./waf configure --board sitl && ./waf copter` (docs/copter.md)."""

from __future__ import annotations

import math
import select
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.DFReader import DFReader_binary
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.cli import main
from gcs.link import Link
from mission.ardupilot import SCRIPT_NAME, script_text
from mission.export.items import _wakeup_item
from mission.export.params import params_for_items
from mission.export.waypoints import write_waypoints
from mission.items import (
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MissionItem,
    deg_to_e7,
)
from mission.plan import WakeWindow

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sitl_support import SITL_HOME, requires_sitl, start_sitl  # noqa: E402

pytestmark = [requires_sitl, pytest.mark.timeout(120)]

HOME = SITL_HOME
ALT_M = 10.0
HOLD_S = 4.0  # the hold after the launch point; the window is planned 4 s into the mission
WINDOW = WakeWindow(sensor=3, first_slot=5, last_slot=6, start_s=HOLD_S, end_s=HOLD_S + 2.0)
SERVO_CH = 9  # SERVO9_FUNCTION 94 (Script 1), driven by WSN_OUT_TYPE 2


def short_mission() -> list[MissionItem]:
    """Take-off, the mission start at the launch point (t = 0), a hold, the exporter's wake-up
    item for WINDOW (its start is when the hold ends), a hold past the window's end, land."""
    lat, lon = deg_to_e7(HOME[0]), deg_to_e7(HOME[1])

    def at(command: int, param1: float = 0.0, z: float = ALT_M, frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT) -> MissionItem:
        return MissionItem(seq=0, command=command, frame=frame, param1=param1, x=lat, y=lon, z=z)

    items = [
        at(MAV_CMD_NAV_WAYPOINT, z=HOME[2], frame=MAV_FRAME_GLOBAL),
        at(MAV_CMD_NAV_TAKEOFF),
        at(MAV_CMD_NAV_WAYPOINT),
        at(MAV_CMD_NAV_LOITER_TIME, param1=HOLD_S),
        _wakeup_item(WINDOW, "script", on=True),
        at(MAV_CMD_NAV_LOITER_TIME, param1=4.0),
        at(MAV_CMD_NAV_LAND, z=0.0),
    ]
    return [i.with_seq(n) for n, i in enumerate(items)]


class Monitor:
    """The vehicle's second MAVLink port: everything it sends, stamped with the vehicle's own clock
    (the latest time_boot_ms seen before the message: SYSTEM_TIME at 20 Hz simulated)."""

    def __init__(self, url: str, sysid: int = 1) -> None:
        self.link = Link(url)
        self.sysid = sysid
        self.boot_ms = -1
        self.seen: list[tuple[int, Any]] = []
        self._next_beat = 0.0

    def close(self) -> None:
        self.link.close()

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.link.send(mavlink.MAVLink_command_long_message(self.sysid, 1, command, 0, *p))

    def pump(self, timeout_s: float = 0.05) -> list[tuple[int, Any]]:
        now = time.monotonic()
        if now >= self._next_beat:
            self.link.heartbeat()  # ArduPilot streams to a link only once it has heard from it
            self._next_beat = now + 0.5
        select.select([self.link.fileno()], [], [], timeout_s)
        new = []
        for m in self.link.receive():
            if m.get_srcSystem() != self.sysid:
                continue
            if m.get_type() == "SYSTEM_TIME":
                self.boot_ms = int(m.time_boot_ms)
            new.append((self.boot_ms, m))
        self.seen += new
        return new

    def wait(self, what: str, until: Any, timeout_s: float) -> tuple[int, Any]:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for stamped in self.pump():
                if until(stamped[1]):
                    return stamped
        raise AssertionError(f"no {what} within {timeout_s:g} s wall")

    def ack(self, command: int, *params: float, timeout_s: float = 2.0) -> int:
        self.command(command, *params)
        _, m = self.wait(f"COMMAND_ACK {command}", lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s)
        return int(m.result)

    def texts(self, prefix: str) -> list[tuple[int, str]]:
        return [(t, m.text) for t, m in self.seen if m.get_type() == "STATUSTEXT" and m.text.startswith(prefix)]


def test_script_wakes_the_sensor_at_the_planned_time_on_sitl(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    wall0 = time.monotonic()
    items = short_mission()
    out = tmp_path / "export"
    out.mkdir()
    write_waypoints(out / "uav1.waypoints", items)
    params = params_for_items(1, items, max_accel_mps2=math.inf).values()
    assert params["SCR_ENABLE"] == 1 and "WSN_OUT_TYPE" in params
    params.update({"WSN_OUT_TYPE": 2.0, f"SERVO{SERVO_CH}_FUNCTION": 94.0})
    (out / "uav1.parm").write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))

    sitl_dir = tmp_path / "sitl"
    sitl_dir.mkdir()
    with start_sitl(recorder=True, workdir=sitl_dir) as fleet:
        inst = fleet.instances[0]
        (inst.workdir / "scripts").mkdir(exist_ok=True)
        (inst.workdir / "scripts" / SCRIPT_NAME).write_text(script_text())  # read at the next boot
        assert inst.recorder_url is not None
        monitor = Monitor(inst.recorder_url, inst.sysid)
        try:
            # Booted with SCR_ENABLE 0 (the stock value): the upload changes it and reboots.
            assert main(["upload", str(out), "--params", "--reboot", "--connect", inst.url]) == 0
            stdout, stderr = capsys.readouterr()
            assert "uav1: SCR_ENABLE changed: takes effect after a reboot; rebooting" in stderr
            assert "uav1: rebooted, out of MAV_STATE_BOOT" in stderr
            assert f"set and verified {len(params)} parameters" in stdout and "uploaded and verified 7 items" in stdout

            monitor.pump()
            for msg_id, hz in ((mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 20), (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 10), (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10), (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 5)):
                assert monitor.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz) == mavlink.MAV_RESULT_ACCEPTED
            assert monitor.ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
            end = time.monotonic() + 30.0  # GPS lock and the EKF origin: 20-30 simulated s after boot
            while monitor.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mavlink.MAV_RESULT_ACCEPTED:
                assert time.monotonic() < end, f"not armable: {monitor.texts('PreArm')[-1:]}"
                time.sleep(0.3)
            assert monitor.ack(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT_M) == mavlink.MAV_RESULT_ACCEPTED
            monitor.wait("take-off altitude", lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt >= (ALT_M - 0.5) * 1000, 15.0)
            assert monitor.ack(mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
            # Mission time 0 is the switch to AUTO: the script opens the window at its planned start
            # on that clock (WSN_CLOCK 1), not when the vehicle reaches the item, 1-2 s later here.
            # The timings are read from the vehicle's own log below; the link is only waited on,
            # and generously, because a loaded machine slows the simulation and can drop a
            # datagram (the window's end text was lost so once, with three other SITLs running).
            monitor.wait("the wake-up", lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("WSN wake sensor"), 30.0)
            monitor.wait("the landing item", lambda m: m.get_type() == "MISSION_CURRENT" and m.seq >= len(items) - 1, 60.0)
            settle = time.monotonic() + 1.5  # 15 simulated s: the output after the window, logged and flushed
            while time.monotonic() < settle:
                monitor.pump()
        finally:
            monitor.close()

    # The vehicle's own DataFlash log is the truth: the switch to AUTO (MODE), the script's texts
    # (MSG) and window records (WSNW), and the servo output it drove (RCOU: SERVO_OUTPUT_RAW
    # carries channels above 8 only in MAVLink 2 extension fields, which a link may leave out).
    auto_s, texts, records, windows, servo = [], [], [], [], []
    for path in sorted((inst.workdir / "logs").glob("*.BIN")):
        log = DFReader_binary(str(path))
        try:
            while (m := log.recv_match(type=["MODE", "MSG", "WSNW", "RCOU"])) is not None:
                t_s = m.TimeUS / 1e6
                if m.get_type() == "MODE" and m.Mode == mavlink.COPTER_MODE_AUTO:
                    auto_s.append(t_s)
                elif m.get_type() == "MSG" and m.Message.startswith("WSN"):
                    texts.append((t_s, m.Message))
                elif m.get_type() == "WSNW":
                    records.append((m.Sensor, round(m.Win, 3), round(m.Plan, 3), m.On))
                    windows.append(t_s)
                elif m.get_type() == "RCOU":
                    servo.append((t_s, getattr(m, f"C{SERVO_CH}")))
        finally:
            log.close()
    assert len(auto_s) == 1, auto_s
    planned_s = auto_s[0] + WINDOW.start_s
    print(f"mission start {auto_s[0]:.3f} s, texts {texts}; {time.monotonic() - wall0:.1f} s wall")
    assert [text for _, text in texts] == ["WSN wake sensor 3 for 2 s (plan 4 s)", "WSN sensor 3 window end"]
    assert records == [(3, 2.0, 4.0, 1), (3, 2.0, 4.0, 0)]
    on_s, off_s = windows
    assert abs(on_s - planned_s) <= 0.5, f"wake-up at {on_s:.3f} s, planned {planned_s:.3f} s (mission start {auto_s[0]:.3f} s)"
    assert abs((off_s - on_s) - WINDOW.length_s) <= 0.2
    # The ground station heard the wake-up as it happened (waited for above), and the named value
    # sent with it, if it arrived, names the sensor on the vehicle's clock.
    heard = [m.text for _, m in monitor.seen if m.get_type() == "STATUSTEXT" and m.text.startswith("WSN wake")]
    named = [(m.time_boot_ms, m.value) for _, m in monitor.seen if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "WSN_WAKE"]
    assert heard == [texts[0][1]]
    assert len(named) <= 1 and all(value == 3.0 and abs(t_ms / 1000 - on_s) <= 0.1 for t_ms, value in named), named
    during = [pwm for t, pwm in servo if on_s + 0.1 <= t <= off_s - 0.1]
    after = [pwm for t, pwm in servo if off_s + 0.2 <= t <= off_s + 2.0]
    assert during and set(during) == {1900} and after and set(after) == {1100}, servo[-40:]
