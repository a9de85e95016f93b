"""The mock's ArduPilot scripting (sitl_mock.scripting): the wake-up script the exporter ships
(mission/ardupilot/wsn_wakeup.lua) run by a mock copter flying a mission, as a GCS hears it;
scripts only at a boot with SCR_ENABLE 1; a script that errors said as ArduPilot says it, and
stopped. The copter is driven in-process with a fake clock, and `sitl-mock --scripts --param`
over real UDP on 127.0.0.1 (OS-chosen port)."""

from __future__ import annotations

import re
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link
from mission.ardupilot import SCRIPT_NAME, SCRIPT_PARAMS, script_text
from mission.items import (
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_MISSION,
    MISSION_TYPE_MISSION,
    MissionItem,
    deg_to_e7,
)
from sitl_mock.copter import DEFAULT_HOME, Copter
from sitl_mock.frame import local_frame
from sitl_mock.log import read_flight_log
from sitl_mock.params import ParamStore
from sitl_mock.scripting import SEND_TEXT, ScriptHost
from sitl_mock.vehicle import VehicleConfig

pytestmark = pytest.mark.timeout(60)

FRAME = local_frame(DEFAULT_HOME[0], DEFAULT_HOME[1])
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
PERIOD_MS = 50  # the wake-up script's loop
TICK_MS = 20  # the flight model's: a DO command may reach the scripts up to a tick late


def at(seq: int, x: float, y: float, command: int = MAV_CMD_NAV_WAYPOINT) -> MissionItem:
    lat, lon = FRAME.to_global_deg(x, y)
    return MissionItem(seq=seq, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=10.0)


#: Wake sensor 3 for 2 s (planned at 4 s) on arriving at the first waypoint, 100 m out.
MISSION = [
    MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
    MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=10.0),
    at(2, 100, 0),
    MissionItem(seq=3, command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE, frame=MAV_FRAME_MISSION, param1=3.0, param2=2.0, param3=4.0),
    at(4, 200, 0),
    at(5, 200, 0, MAV_CMD_NAV_LAND),
]


class Clock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class HeardCopter(Copter):
    """A Copter whose sends are decoded as a GCS would get them, with the simulated time sent."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        self.heard: list[tuple[float, Any]] = []
        super().__init__(*args, **kw)

    def send(self, msg: Any) -> None:
        wire = mavlink.MAVLink(None, srcSystem=self.config.sysid, srcComponent=self.config.compid)
        self.heard.append((self.autopilot.sim_time(self.clock()), mavlink.MAVLink(None).decode(bytearray(msg.pack(wire)))))

    def texts(self) -> list[tuple[float, int, str]]:
        return [(t, int(m.severity), m.text) for t, m in self.heard if m.get_type() == "STATUSTEXT"]

    def named(self) -> list[tuple[int, str, float]]:
        return [(int(m.time_boot_ms), m.name, float(m.value)) for t, m in self.heard if m.get_type() == "NAMED_VALUE_FLOAT"]


@pytest.fixture
def scripts(tmp_path: Path) -> Path:
    """The scripts folder `gcs export` writes, with the wake-up script."""
    folder = tmp_path / "scripts"
    folder.mkdir()
    (folder / SCRIPT_NAME).write_text(script_text(), encoding="utf-8")
    return folder


@pytest.fixture
def clock() -> Clock:
    return Clock()


def copter(clock: Clock, log: Path, **kw: Any) -> HeardCopter:
    return HeardCopter(VehicleConfig(listen="udpin:127.0.0.1:0", sysid=1), clock=clock, speedup=10.0, log_path=log, **kw)


def command(v: Copter, cmd: int, *p: float) -> int:
    params = list(p) + [0.0] * (7 - len(p))
    msg = mavlink.MAVLink(None).decode(bytearray(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *params).pack(GCS)))
    v.handle_message(msg, v.clock())
    return v.autopilot.mode


def run(v: Copter, clock: Clock, until_s: float, step_s: float = 0.005) -> None:
    while clock.t < until_s:
        clock.t += step_s
        v.step(clock.t)


def fly(v: Copter, clock: Clock) -> None:
    """Upload, GUIDED, arm, take off, start: the mission flown to its end (about 30 s simulated)."""
    v.mission_changed(MISSION_TYPE_MISSION, tuple(MISSION), clock.t)
    command(v, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_GUIDED)
    command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(v, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    run(v, clock, clock.t + 0.6)  # 6 s simulated: at 10 m
    assert command(v, mavlink.MAV_CMD_MISSION_START) == mavlink.COPTER_MODE_AUTO
    run(v, clock, clock.t + 4.0)
    v.close()


def test_the_mock_runs_the_wake_up_script_and_the_gcs_hears_it_at_the_items_time(clock: Clock, scripts: Path, tmp_path: Path) -> None:
    # WSN_CLOCK 0: the window opens when the mission runs the item (the script's other mode).
    v = copter(clock, tmp_path / "f.jsonl", scripts_dir=scripts, boot_params={"SCR_ENABLE": 1.0, "WSN_CLOCK": 0.0})
    fly(v, clock)
    log = read_flight_log(tmp_path / "f.jsonl")
    [message] = log.events_of("script_message")
    fired_ms = message.t_s * 1000.0
    arrived = {e.seq: e.t_s for e in log.events_of("arrived")}
    assert message.seq == 3 and message.t_s == pytest.approx(arrived[2], abs=1e-9)

    wsn = [(t, s, text) for t, s, text in v.texts() if text.startswith("WSN")]
    assert [(s, text) for _, s, text in wsn] == [
        (6, "WSN wake-up script running, output type 0"),
        (6, "WSN wake sensor 3 for 2 s (plan 4 s)"),
        (6, "WSN sensor 3 window end"),
    ]
    assert not [text for _, _, text in v.texts() if "cript" in text and not text.startswith("WSN")]  # nothing of the mock's own
    (wake_ms, wake, sensor), (end_ms, end, sensor_end) = v.named()
    assert (wake, sensor, end, sensor_end) == ("WSN_WAKE", 3.0, "WSN_END", 3.0)
    # picked up at the script's next loop, stamped on the vehicle's clock (GLOBAL_POSITION_INT's)
    assert fired_ms <= wake_ms <= fired_ms + PERIOD_MS + TICK_MS and wake_ms % PERIOD_MS == 0
    assert fired_ms + 2000 <= end_ms <= fired_ms + 2000 + PERIOD_MS
    assert wake_ms - 1e-6 <= wsn[1][0] * 1000 <= wake_ms + 50 + 1e-6  # out with the step (50 ms simulated) that ran it
    positions = [m.time_boot_ms for _, m in v.heard if m.get_type() == "GLOBAL_POSITION_INT"]
    assert min(positions) < wake_ms < max(positions)

    # the vehicle's own account: the script loaded, its WSNW records at both ends
    assert [e.detail for e in log.events_of("script_loaded")] == [SCRIPT_NAME]
    records = log.events_of("script_log")
    assert [r.params for r in records] == [(3.0, 2.0, 4.0, 1.0), (3.0, 2.0, 4.0, 0.0)]
    assert records[0].detail == "WSNW Sensor=3,Win=2.0,Plan=4.0,On=1" and records[0].t_s * 1000 == pytest.approx(wake_ms)
    assert not log.events_of("script_relay")  # WSN_OUT_TYPE 0: report only


def test_by_the_mission_clock_the_window_opens_at_its_planned_start(clock: Clock, scripts: Path, tmp_path: Path) -> None:
    # WSN_CLOCK 1 (the default): the script reads the wake-ups from the mission when AUTO starts
    # and opens each at its planned start (param3, 4 s) on the mission clock, not when the
    # vehicle reaches the item; the item's own message is dropped, so the window opens once.
    v = copter(clock, tmp_path / "f.jsonl", scripts_dir=scripts, boot_params={"SCR_ENABLE": 1.0})
    fly(v, clock)
    log = read_flight_log(tmp_path / "f.jsonl")
    [start] = log.events_of("mission_start")
    [message] = log.events_of("script_message")
    wakes = [(t, text) for t, _s, text in v.texts() if text.startswith("WSN wake sensor")]
    assert [text for _t, text in wakes] == ["WSN wake sensor 3 for 2 s (plan 4 s)"]
    records = [r for r in log.events_of("script_log") if r.detail.startswith("WSNW") and r.params[3] == 1.0]
    assert len(records) == 1
    opened_s = records[0].t_s - start.t_s
    assert 4.0 <= opened_s <= 4.0 + (PERIOD_MS + TICK_MS) / 1000.0, opened_s
    assert message.seq == 3  # the mission still ran its item; the script dropped that message


def test_without_scripts_the_mock_says_nothing_of_the_script_message(clock: Clock, scripts: Path, tmp_path: Path) -> None:
    for name, kw in (("off", {"scripts_dir": scripts}), ("no-folder", {"boot_params": {"SCR_ENABLE": 1.0}})):
        c = Clock()
        v = copter(c, tmp_path / f"{name}.jsonl", **kw)
        fly(v, c)
        assert not [text for _, _, text in v.texts() if "cript" in text or text.startswith(("WSN", "Lua"))], name
        assert v.named() == [] and v.autopilot.scripts is None
        assert len(read_flight_log(tmp_path / f"{name}.jsonl").events_of("script_message")) == 1  # still the mock's own truth


def test_a_relay_output_is_recorded_and_logged_once_per_change(clock: Clock, scripts: Path, tmp_path: Path) -> None:
    v = copter(clock, tmp_path / "f.jsonl", scripts_dir=scripts, boot_params={"SCR_ENABLE": 1.0, "WSN_OUT_TYPE": 1.0, "WSN_RELAY": 2.0})
    fly(v, clock)
    assert v.parameters.get("WSN_OUT_TYPE") == 1.0  # the saved value, taken when the script declared it
    log = read_flight_log(tmp_path / "f.jsonl")
    # the script's "off" at start left a relay that boots off as it was: the window alone is logged
    assert [e.params for e in log.events_of("script_relay")] == [(2.0, 1.0), (2.0, 0.0)]
    on, off = (e.t_s for e in log.events_of("script_relay"))
    assert off - on == pytest.approx(2.0, abs=(PERIOD_MS + TICK_MS) / 1000) and v.autopilot.scripts is not None
    assert v.autopilot.scripts.relays == {2: 0}


BAD = """
local n = 0
local function update()
  n = n + 1
  gcs:send_text(6, 'tick ' .. n)
  if n == 3 then error('boom') end
  return update, 100
end
return update, 100
"""
ALIVE = """
local function alive()
  gcs:send_text(6, 'alive ' .. millis():toint())
  return alive, 1000
end
return alive, 1000
"""


def test_a_script_that_errors_is_said_as_ardupilot_says_it_and_stops(clock: Clock, tmp_path: Path) -> None:
    folder = tmp_path / "scripts"
    folder.mkdir()
    (folder / "bad.lua").write_text(BAD)
    (folder / "alive.lua").write_text(ALIVE)
    (folder / "broken.lua").write_text("local x = = 1\n")
    (folder / ".hidden.lua").write_text("error('never loaded')")
    (folder / "notes.txt").write_text("not a script")
    v = copter(clock, tmp_path / "f.jsonl", scripts_dir=folder, boot_params={"SCR_ENABLE": 1.0})
    run(v, clock, clock.t + 2.52)  # 25.2 s simulated
    v.close()
    said = [(round(t, 3), s, text) for t, s, text in v.texts()]
    assert [text for _, _, text in said if text.startswith("tick")] == ["tick 1", "tick 2", "tick 3"]
    errors = [(t, s, text) for t, s, text in said if text.startswith("Lua:")]
    # "... unexpected symbol near '='", cut to STATUSTEXT's 50 characters (the mock sends one chunk)
    assert errors[0][1:] == (2, "Lua: Error: ./scripts/broken.lua:1: unexpected sym")
    step_s = 0.05  # simulated, between two steps: what is said goes out at the next
    assert errors[1][1:] == (2, "Lua: ./scripts/bad.lua:6: boom") and 0.3 <= errors[1][0] <= 0.3 + step_s + 1e-6
    # ArduPilot says the last error again every 10 s, at debug severity
    assert [(s, text) for _, s, text in errors[2:]] == [(7, "Lua: ./scripts/bad.lua:6: boom")] * 2
    assert [t for t, _, _ in errors[2:]] == pytest.approx([10.3 + step_s / 2, 20.3 + step_s / 2], abs=step_s / 2 + 1e-6)
    alive = [text for _, _, text in said if text.startswith("alive")]
    assert alive[:3] == ["alive 1000", "alive 2000", "alive 3000"] and len(alive) == 25  # the others run on
    assert v.autopilot.scripts is not None and [s.name for s in v.autopilot.scripts.scripts] == ["alive.lua"]
    log = read_flight_log(tmp_path / "f.jsonl")
    assert [e.detail for e in log.events_of("script_loaded")] == ["alive.lua", "bad.lua"]
    assert [e.detail for e in log.events_of("script_stopped")] == ["bad.lua: Lua: ./scripts/bad.lua:6: boom"]


def test_the_scheduler_stops_a_script_as_ardupilot_does() -> None:
    store = ParamStore(sysid=1, compid=1, initial={"SCR_ENABLE": 1.0})
    host = ScriptHost(store)
    host.load("spin.lua", "local function f() while true do end end return f, 10")
    host.load("catch.lua", "local function f() while true do pcall(function() while true do end end) end end return f, 10")
    host.load("one.lua", "return function() end")
    host.load("nodelay.lua", "return function() end, 'soon'")
    host.load("twice.lua", "return 5, 6")
    host.load("done.lua", "gcs:send_text(6, 'once')")
    host.load("checked.lua", "relay:on(1.5)")
    host.run_due(100)
    said = [c.args for c in host.take_calls() if c.what == SEND_TEXT]
    assert said == [  # the chunks, all due at once: in the order they were loaded
        (2, "Lua: ./scripts/one.lua returned bad result count (1)"),
        (2, "Lua: ./scripts/nodelay.lua did not return a delay (0x4)"),
        (2, "Lua: ./scripts/twice.lua did not return a function (0x3)"),
        (6, "once"),  # and then nothing: done, quietly
        (2, "Lua: ./scripts/checked.lua:1: relay: integer expected, got 1.5"),
        # 10 ms on, the functions they returned
        (2, "Lua: ./scripts/spin.lua exceeded time limit"),
        (2, "Lua: ./scripts/catch.lua exceeded time limit"),  # its pcall cannot hold on to the run
    ]
    assert [s for s, _ in host.stopped] == ["one.lua", "nodelay.lua", "twice.lua", "checked.lua", "spin.lua", "catch.lua"]
    assert host.scripts == [] and host.error == "Lua: ./scripts/catch.lua exceeded time limit"


def test_mission_commands_reach_the_scripts_only_while_scr_enable_is_1_five_at_most() -> None:
    store = ParamStore(sysid=1, compid=1, initial={"SCR_ENABLE": 1.0})
    host = ScriptHost(store)
    host.load("read.lua", """
local function f()
  local t, p1, p2, p3, p4 = mission_receive()
  if t ~= nil then gcs:send_text(6, string.format('%d %d %s %s %s %s', t:toint(), p1, p2, p3, p4, math.type(p1))) end
  return f, 10
end
return f, 10
""")
    assert [host.mission_command(time_ms=5 + k, p1=70000.0 + k, p2=0.1, p3=-1.0, p4=2.0) for k in range(6)] == [True] * 5 + [False]
    host.run_due(25)  # two reads: at 10 and 20 ms
    said = [c.args[1] for c in host.take_calls() if c.what == SEND_TEXT]
    # param1 as AP_Mission keeps it (uint16), the others as the float32 the mission holds
    assert said == ["5 4464 0.10000000149012 -1.0 2.0 integer", "6 4465 0.10000000149012 -1.0 2.0 integer"]
    store.set("SCR_ENABLE", 0.0)
    assert not host.mission_command(time_ms=40, p1=1.0, p2=1.0, p3=0.0, p4=0.0)


def test_uint32_arithmetic_wraps_as_ardupilots() -> None:
    host = ScriptHost(ParamStore(sysid=1, compid=1), now_ms=4294967290)
    host.load("u.lua", """
local a = millis()
local b = a + 10
local c = uint32_t(3) - uint32_t(5)
gcs:send_text(6, string.format('%s %s %s %s %s', tostring(b), tostring(c), tostring(b < a), tostring(b // 2), tostring(a:tofloat())))
""")
    host.run_due(4294967290)
    assert [c.args[1] for c in host.take_calls() if c.what == SEND_TEXT] == ["4 4294967294 true 2 4294967290.0"]


# --- sitl-mock --scripts DIR --param NAME=VALUE over UDP ------------------------------------------


@pytest.fixture
def mock() -> Iterator[Any]:
    procs: list[subprocess.Popen[str]] = []

    def start(*args: str) -> Link:
        proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", *args], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        assert proc.stderr is not None
        match = re.search(r"listening on udpin:127\.0\.0\.1:(\d+)", proc.stderr.readline())
        assert match is not None
        return Link(f"udpout:127.0.0.1:{match.group(1)}")

    try:
        yield start
    finally:
        for proc in procs:
            proc.terminate()
            proc.wait(timeout=10)
            assert proc.stderr is not None
            proc.stderr.close()


def read(link: Link, name: str, timeout_s: float = 1.0) -> float | None:
    link.heartbeat()
    link.send(mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        select.select([link.fileno()], [], [], 0.02)
        for m in link.receive():
            if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                return float(m.param_value)
    return None


def test_the_scripts_parameters_exist_after_a_boot_with_scr_enable_1_and_not_with_0(mock: Any, scripts: Path) -> None:
    on = mock("--scripts", str(scripts), "--param", "SCR_ENABLE=1")
    off = mock("--scripts", str(scripts))
    no_folder = mock("--param", "SCR_ENABLE=1")
    try:
        assert read(on, "SCR_ENABLE") == 1.0
        for p in SCRIPT_PARAMS:
            assert read(on, p.name) == p.default
        assert read(off, "SCR_ENABLE") == 0.0 and read(off, "WSN_ENABLE", 0.5) is None
        assert read(no_folder, "SCR_ENABLE") == 1.0 and read(no_folder, "WSN_ENABLE", 0.5) is None
    finally:
        for link in (on, off, no_folder):
            link.close()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--scripts", "/no/such/folder"], "--scripts '/no/such/folder': no such folder"),
        (["--param", "SCR_ENABEL=1"], "--param 'SCR_ENABEL=1': expected NAME=VALUE with NAME one of"),
        (["--param", "SCR_ENABLE=2"], "--param 'SCR_ENABLE=2': SCR_ENABLE 2 not in 0..1"),
        (["--param", "SCR_ENABLE=yes"], "--param 'SCR_ENABLE=yes': 'yes' is not a number"),
    ],
)
def test_bad_scripting_options_are_exit_status_2(args: list[str], says: str) -> None:
    r = subprocess.run([sys.executable, "-m", "sitl_mock", *args], capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr
