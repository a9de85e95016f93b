"""The scripting bindings a time-keeping script drives the vehicle with (sitl_mock.scripting's
`vehicle`, `mission`, `ahrs`, Location, Vector2f/3f), on a mock copter flying a hand-written
mission in-process on a fake clock, and the exporter's own `wsn_timekeeper.lua` flying a timed
path in the exporter's layout (NAV_SCRIPT_TIME before the take-off, a timing mark before every
timed point): it flies mission.export.predicted.target_track (the same law in Python) within a
metre or two, holds until the planned departure, hands over to NAV_LAND at the planned landing
time, leaves the NAV_SCRIPT_TIME at once with WTK_ENABLE 0, and a vehicle that starts off its
first point catches up with the target."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.ardupilot import TIMEKEEPER_NAME, TRACK_COMMAND, script_text
from mission.export.predicted import target_track, timed_points
from mission.geo import LocalFrame, deg_to_e7_array
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_SCRIPT_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_MISSION,
    MISSION_TYPE_MISSION,
    MissionItem,
    deg_to_e7,
)
from mission.export.params import top_speed_mps
from mission.scenario import Home
from sitl_mock.arducopter import ArduCopterLegModel
from sitl_mock.copter import DEFAULT_HOME, Copter
from sitl_mock.frame import local_frame
from sitl_mock.log import FlightLog, read_flight_log
from sitl_mock.params import ParamStore
from sitl_mock.scripting import SEND_TEXT, ScriptHost
from sitl_mock.vehicle import VehicleConfig

pytestmark = pytest.mark.timeout(120)

FRAME = local_frame(DEFAULT_HOME[0], DEFAULT_HOME[1])
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
PERIOD_S = 0.05  # the time-keeper's loop, and the test scripts'
TICK_S = 0.02  # the flight model's
SPEEDUP = 10.0
ALT_M = 20.0


# --- a mock copter with scripts, on a fake clock ---------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class HeardCopter(Copter):
    """A Copter whose sends are kept as a GCS would decode them, with the simulated time."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        self.heard: list[tuple[float, Any]] = []
        super().__init__(*args, **kw)

    def send(self, msg: Any) -> None:
        wire = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.heard.append((self.autopilot.sim_time(self.clock()), mavlink.MAVLink(None).decode(bytearray(msg.pack(wire)))))

    def texts(self) -> list[str]:
        return [m.text for _, m in self.heard if m.get_type() == "STATUSTEXT"]


class Flight:
    """A copter booted with SCR_ENABLE 1 and `scripts` (name -> Lua source) in its scripts folder,
    flying `items`: GUIDED, armed, up to ALT_M, then MISSION_START."""

    def __init__(self, tmp_path: Path, items: list[MissionItem], scripts: dict[str, str], stored: dict[str, float] | None = None) -> None:
        folder = tmp_path / "scripts"
        folder.mkdir(exist_ok=True)
        for name, source in scripts.items():
            (folder / name).write_text(source, encoding="utf-8")
        self.clock = Clock()
        self.log_path = tmp_path / "flight.jsonl"
        self.v = HeardCopter(
            VehicleConfig(listen="udpin:127.0.0.1:0", sysid=1),
            clock=self.clock,
            speedup=SPEEDUP,
            log_path=self.log_path,
            # No settle at stops: these tests time the bindings and the mission logic by hand;
            # ArduCopter's settle is the calibration tests' (test_arducopter_calibration.py).
            leg_model=ArduCopterLegModel(stop_settle_s=0.0),
            scripts_dir=folder,
            boot_params={"SCR_ENABLE": 1.0, **(stored or {})},
        )
        self.v.mission_changed(MISSION_TYPE_MISSION, tuple(items), self.clock.t)

    def command(self, cmd: int, *p: float) -> None:
        params = list(p) + [0.0] * (7 - len(p))
        msg = mavlink.MAVLink(None).decode(bytearray(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *params).pack(GCS)))
        self.v.handle_message(msg, self.clock.t)

    def run(self, sim_s: float) -> None:
        end = self.clock.t + sim_s / SPEEDUP
        while self.clock.t < end - 1e-9:
            self.clock.t = min(end, self.clock.t + 0.01)  # 0.1 s simulated: the scripts run at their own times
            self.v.step(self.clock.t)

    def start(self) -> float:
        """Take off in GUIDED, then MISSION_START; the simulated time of the start."""
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_GUIDED)
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT_M)
        self.run(10.0)
        self.command(mavlink.MAV_CMD_MISSION_START)
        assert self.v.autopilot.mode == mavlink.COPTER_MODE_AUTO
        return self.v.autopilot.sim_time(self.clock.t)

    def finish(self) -> FlightLog:
        self.v.close()
        return read_flight_log(self.log_path)


def at(seq: int, x: float, y: float, command: int = MAV_CMD_NAV_WAYPOINT, hold_s: float = 0.0) -> MissionItem:
    lat, lon = FRAME.to_global_deg(x, y)
    return MissionItem(seq=seq, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=ALT_M, param1=hold_s)


def first_run_after(t_s: float) -> float:
    """The first run of a 50 ms script loop (started at boot, t = 0) after t_s: a script's
    mission time 0 when the mission starts at t_s (the run at t_s itself came before the start)."""
    return (math.floor(t_s / PERIOD_S + 1e-9) + 1) * PERIOD_S


# --- the bindings on their own (no vehicle: the test double of the scripts' own tests) -------


def run_alone(source: str) -> tuple[list[str], list[tuple[str, str]]]:
    """A script on a host without a vehicle, run for 200 ms: its texts, and what stopped it."""
    host = ScriptHost(ParamStore(sysid=1, compid=1, initial={"SCR_ENABLE": 1.0}))
    assert host.load("t.lua", source)
    host.run_due(200)
    return [c.args[1] for c in host.take_calls() if c.what == SEND_TEXT], host.stopped


def test_without_a_vehicle_the_bindings_answer_as_one_with_nothing_to_do() -> None:
    texts, stopped = run_alone(
        """
        local v = ahrs:groundspeed_vector()
        gcs:send_text(6, string.format('mode %d state %d n %d idx %d', vehicle:get_mode(), mission:state(), mission:num_commands(), mission:get_current_nav_index()))
        gcs:send_text(6, string.format('%s %s %s %s', tostring(mission:get_item(0)), tostring(ahrs:get_location()), tostring(ahrs:get_origin()), tostring(ahrs:get_relative_position_NED_origin())))
        gcs:send_text(6, string.format('%s %s %s', tostring(vehicle:set_desired_speed(5)), tostring(mission:set_current_cmd(1)), tostring(vehicle:nav_script_time())))
        gcs:send_text(6, string.format('gs %g %g; %d %d %d', v:x(), v:y(), mission.MISSION_STOPPED, mission.MISSION_RUNNING, mission.MISSION_COMPLETE))
        """
    )
    assert not stopped
    assert texts == ["mode 0 state 0 n 0 idx 0", "nil nil nil nil", "false false nil", "gs 0 0; 0 1 2"]


def test_location_distances_are_ardupilots_flat_earth() -> None:
    """Two points ~140 m apart near SITL's home: north and east by hand on ArduPilot's sphere
    (6378100 m), the longitude scaled at the mean latitude."""
    lat0, lon0 = -353632610, 1491652300
    dlat, dlng = 9000, -12000  # 1e-7 degrees: 0.0009 north, 0.0012 west
    texts, stopped = run_alone(
        f"""
        local a, b = Location(), Location()
        a:lat({lat0}) a:lng({lon0}) b:lat({lat0 + dlat}) b:lng({lon0 + dlng})
        local ne = a:get_distance_NE(b)
        local en = b:get_distance_NE(a)
        gcs:send_text(6, string.format('%.6f %.6f %.6f %.6f %.6f', ne:x(), ne:y(), a:get_distance(b), en:x(), ne:length()))
        local c = a:copy()
        c:offset(ne:x(), ne:y())
        gcs:send_text(6, string.format('%d %d', c:lat() - b:lat(), c:lng() - b:lng()))
        """
    )
    assert not stopped
    north, east, dist, back, length = (float(v) for v in texts[0].split())
    r = 6378100.0
    mean_lat = math.radians((lat0 + dlat / 2) * 1e-7)
    assert north == pytest.approx(r * math.radians(dlat * 1e-7), abs=1e-6)  # 100.187 m
    assert east == pytest.approx(r * math.radians(dlng * 1e-7) * math.cos(mean_lat), abs=1e-5)  # -109.0 m
    assert dist == pytest.approx(math.hypot(north, east), abs=1e-6) == pytest.approx(length, abs=1e-6)
    assert back == pytest.approx(-north, abs=1e-6)
    assert 100.0 < north < 100.3 and -109.2 < east < -108.8
    assert [abs(int(v)) <= 1 for v in texts[1].split()] == [True, True]  # offset is its inverse


@pytest.mark.parametrize(
    ("call", "why"),
    [
        ("mission:get_item(1.5)", "index: integer expected"),
        ("mission:set_current_cmd(-1)", "index: out of range"),
        ("vehicle:set_desired_speed('fast')", "speed: number expected"),
        ("Location():lat(1.5)", "lat: integer expected"),
        ("Location():lat(2147483648)", "lat: out of range"),
        ("Location():get_distance({})", "get_distance: Location expected"),
        ("vehicle:set_target_posvel_NED(Vector2f(), Vector3f())", "target_pos: Vector3f expected"),
        ("vehicle:nav_script_time_done(70000)", "id: out of range"),
    ],
)
def test_arguments_are_checked_as_ardupilots_bindings_check_them(call: str, why: str) -> None:
    _, stopped = run_alone(f"{call}\n")
    assert len(stopped) == 1 and why in stopped[0][1], stopped


# --- the vehicle behind the bindings ---------------------------------------------------------

#: 1 take-off, 2 the launch point, 3 a long leg north, 4 land.
LONG_LEG = [
    MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
    MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=ALT_M),
    at(2, 0.0, 0.0),
    at(3, 0.0, 900.0),
    at(4, 0.0, 900.0, MAV_CMD_NAV_LAND),
]

SPEEDS = """
local t_auto = nil
local said = {}
local function once(key, text) if not said[key] then said[key] = true gcs:send_text(6, text) end end
local plan = {{20000, 8.5}, {40000, 9.5}, {60000, 20}}
local function update()
  local ms = millis():toint()
  if vehicle:get_mode() == 4 then once('guided', 'guided ' .. tostring(vehicle:set_desired_speed(4))) end
  if vehicle:get_mode() == 3 and mission:state() == mission.MISSION_RUNNING then
    t_auto = t_auto or ms
    for k, p in ipairs(plan) do
      if ms - t_auto >= p[1] then once(k, string.format('set %g %s at %d', p[2], tostring(vehicle:set_desired_speed(p[2])), ms)) end
    end
  end
  return update, 50
end
return update, 50
"""


def speed_at(log: FlightLog, t_s: float) -> float:
    return float(np.interp(t_s, log.t_s, log.speed_mps))


def test_set_desired_speed_is_refused_outside_auto_and_flown_in_auto(tmp_path: Path) -> None:
    """On a 900 m leg flown at WPNAV_SPEED (10 m/s): a decrease to 8.5 m/s is flown within 3 s
    (jerk-limited: 2 sqrt(1.5 / 1) = 2.4 s) without undershoot, an increase to 9.5 m/s in the
    cruise within 2.2 s, and 20 m/s no faster than the lean-limited cap (10.34 m/s)."""
    f = Flight(tmp_path, LONG_LEG, {"speeds.lua": SPEEDS})
    f.start()
    f.run(110.0)
    log = f.finish()
    texts = f.v.texts()
    assert "guided false" in texts
    sets = {}
    for text in texts:
        if text.startswith("set "):
            _, speed, ok, _, ms = text.split()
            assert ok == "true"
            sets[float(speed)] = int(ms) / 1000.0
    assert sorted(sets) == [8.5, 9.5, 20.0]
    cap = top_speed_mps(30.0)
    t1, t2, t3 = sets[8.5], sets[9.5], sets[20.0]
    assert speed_at(log, t1 - 0.1) == pytest.approx(10.0, abs=1e-6)  # WPNAV_SPEED until then
    assert speed_at(log, t1 + 3.0) == pytest.approx(8.5, abs=0.02)
    window = (log.t_s > t1) & (log.t_s < t2)
    assert log.speed_mps[window].min() >= 8.5 - 0.02
    assert speed_at(log, t2 + 2.2) == pytest.approx(9.5, abs=0.02)
    after = (log.t_s > t3) & (log.seq == 3)
    assert log.speed_mps[after].max() == pytest.approx(cap, abs=1e-6)  # the airframe's cap, not 20


HOLD_JUMP = """
local HOLD, NEXT = 3, 4
local t_auto, left = nil, false
local function update()
  local ms = millis():toint()
  if vehicle:get_mode() == 3 and mission:state() == mission.MISSION_RUNNING then
    t_auto = t_auto or ms
    if not left and mission:get_current_nav_index() == HOLD and ms - t_auto >= 25000 then
      left = true
      gcs:send_text(6, string.format('jump %s %s at %d', tostring(mission:set_current_cmd(99)), tostring(mission:set_current_cmd(NEXT)), ms))
    end
  end
  return update, 50
end
return update, 50
"""

#: 1 take-off, 2 the launch point, 3 a 60 s hold 100 m north, 4 on 100 m, 5 land.
HOLD_MISSION = [
    MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
    MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=ALT_M),
    at(2, 0.0, 0.0),
    at(3, 0.0, 100.0, MAV_CMD_NAV_LOITER_TIME, hold_s=60.0),
    at(4, 0.0, 200.0),
    at(5, 0.0, 200.0, MAV_CMD_NAV_LAND),
]


def test_set_current_cmd_ends_a_hold_when_the_script_says(tmp_path: Path) -> None:
    f = Flight(tmp_path, HOLD_MISSION, {"jump.lua": HOLD_JUMP})
    start = f.start()
    f.run(60.0)
    log = f.finish()
    [jump] = [t for t in f.v.texts() if t.startswith("jump")]
    _, past_end, ok, _, ms = jump.split()
    assert (past_end, ok) == ("false", "true")
    dep = first_run_after(start) + 25.0  # the script's own departure time
    asked = int(ms) / 1000.0
    assert dep - 1e-6 <= asked <= dep + PERIOD_S + 1e-6
    arrived = {e.seq: e.t_s for e in log.events_of("arrived")}
    reached = {e.seq: e for e in log.events_of("item_reached")}
    assert arrived[3] < dep - 10.0  # it was holding
    # The hold ends when asked (the model's clock trails a script run by less than a tick),
    # not after its own 60 s, and the mission goes on as a normal advance would.
    assert asked - TICK_S - 1e-6 <= reached[3].t_s <= asked + 1e-6
    assert reached[3].t_s < arrived[3] + 60.0 - 30.0
    assert arrived[4] > reached[3].t_s and 4 in reached
    heard = [(t, m) for t, m in f.v.heard if m.get_type() == "MISSION_ITEM_REACHED"]
    assert [m.seq for _, m in heard][:4] == [1, 2, 3, 4]
    assert "Reached command #3" in f.v.texts()


MISSION_READER = """
local said = {}
local function report(key, text) if said[key] ~= text then said[key] = text gcs:send_text(6, key .. ' ' .. text) end end
local function update()
  report('state', string.format('%d nav %d', mission:state(), mission:get_current_nav_index()))
  if not said.items then
    local parts = {tostring(mission:num_commands())}
    for i = 0, mission:num_commands() do
      local item = mission:get_item(i)
      if item == nil then parts[#parts + 1] = 'nil' else
        parts[#parts + 1] = string.format('%d:%d/%g/%d/%d/%g', item:seq(), item:command(), item:param1(), item:x(), item:y(), item:z())
      end
    end
    said.items = true
    gcs:send_text(6, 'items')
    for _, p in ipairs(parts) do gcs:send_text(6, p) end
  end
  return update, 50
end
return update, 50
"""


def test_the_mission_bindings_read_the_stored_mission_and_its_state(tmp_path: Path) -> None:
    f = Flight(tmp_path, HOLD_MISSION, {"reader.lua": MISSION_READER})
    f.start()
    f.run(130.0)
    f.finish()
    texts = f.v.texts()
    i = texts.index("items")
    listed = texts[i + 1 : i + 2 + len(HOLD_MISSION) + 1]
    assert listed[0] == str(len(HOLD_MISSION))  # home, item 0, included
    assert listed[-1] == "nil"  # past the end
    hold = HOLD_MISSION[3]
    assert listed[1 + 3] == f"3:{MAV_CMD_NAV_LOITER_TIME}/60/{hold.x}/{hold.y}/20"
    states = [t.split(" ", 1)[1] for t in texts if t.startswith("state ")]
    # Stopped before the start, running through the items in order (the take-off and the launch
    # point, where the vehicle already is, complete before a run sees them), complete after the landing.
    assert states == ["0 nav 0", "1 nav 3", "1 nav 4", "1 nav 5", "2 nav 5"]


TRACKER = """
local said = {}
local function once(key, text) if not said[key] then said[key] = true gcs:send_text(6, text) end end
local function update()
  local id, cmd, a1, a2, a3, a4 = vehicle:nav_script_time()
  if id == nil then
    if vehicle:get_mode() == 4 then
      once('refused', 'guided target ' .. tostring(vehicle:set_target_posvel_NED(Vector3f(), Vector3f())))
    end
    return update, 50
  end
  once('nav', string.format('nav %d %d %g %g %d %d', id, cmd, a1, a2, a3, a4))
  local here = ahrs:get_relative_position_NED_origin()
  local loc, origin = ahrs:get_location(), ahrs:get_origin()
  once('where', string.format('where %.3f %.3f %.3f', here:x() - origin:get_distance_NE(loc):x(), here:y() - origin:get_distance_NE(loc):y(), here:z()))
  local pos, vel = Vector3f(), Vector3f()
  pos:x(40.0) pos:y(-30.0) pos:z(here:z())
  local ok = vehicle:set_target_posvel_NED(pos, vel)
  once('target', 'target ' .. tostring(ok))
  if here:xy():copy():length() > 0 and (here:xy() - pos:xy()):length() < 0.05 and ahrs:groundspeed_vector():length() < 0.05 then
    once('done', string.format('done %d at %d', id, millis():toint()))
    vehicle:nav_script_time_done(id)
  end
  return update, 50
end
return update, 50
"""


def script_time_mission(timeout_s: float) -> list[MissionItem]:
    return [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
        MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=ALT_M),
        MissionItem(seq=2, command=MAV_CMD_NAV_SCRIPT_TIME, frame=MAV_FRAME_MISSION, param1=7.0, param2=timeout_s, param3=1.5, param4=-2.0, x=3, y=-4),
        at(3, 0.0, 0.0, MAV_CMD_NAV_LAND),
    ]


def test_a_script_flies_the_vehicle_in_nav_script_time_until_it_is_done(tmp_path: Path) -> None:
    """The script takes the copter 50 m (40 north, 30 west) with a position target, then ends
    the NAV_SCRIPT_TIME; the mission lands at the launch point."""
    f = Flight(tmp_path, script_time_mission(200.0), {"tracker.lua": TRACKER})
    start = f.start()
    f.run(80.0)
    log = f.finish()
    texts = f.v.texts()
    assert "guided target false" in texts  # GUIDED: not the script's
    assert "nav 1 7 1.5 -2 3 -4" in texts and "target true" in texts
    where = next(t for t in texts if t.startswith("where")).split()[1:]
    assert [float(v) for v in where] == pytest.approx([0.0, 0.0, -ALT_M], abs=2e-3)  # NED from the origin, as Location reckons it
    done = next(t for t in texts if t.startswith("done"))
    done_s = int(done.split()[-1]) / 1000.0
    assert start + 8.0 < done_s < start + 40.0  # 50 m at up to 10 m/s, from rest
    [ended] = log.events_of("script_time_done")
    assert ended.seq == 2 and ended.t_s == pytest.approx(done_s, abs=TICK_S + 1e-6)
    x, y = FRAME.to_local_m(*FRAME.to_global_deg(ended.x_m, ended.y_m))
    assert math.hypot(x - (-30.0), y - 40.0) < 0.2  # the target, in the mission's frame
    assert log.events_of("land_start") and log.events_of("land_start")[0].t_s > done_s


def test_nav_script_time_ends_at_its_timeout_without_a_script_that_ends_it(tmp_path: Path) -> None:
    idle = "local function update() return update, 50 end\nreturn update, 50\n"
    f = Flight(tmp_path, script_time_mission(12.0), {"idle.lua": idle})
    start = f.start()
    f.run(40.0)
    log = f.finish()
    reached = {e.seq: e.t_s for e in log.events_of("item_reached")}
    assert reached[2] == pytest.approx(start + 12.0, abs=1e-6)
    assert not log.events_of("script_time_done")
    moved = np.hypot(log.x_m, log.y_m)[(log.t_s > start) & (log.t_s < reached[2])]
    assert moved.max() < 0.05  # without targets it holds where it was


# --- the exporter's time-keeper, flying a timed path -----------------------------------------

#: The mission's home, where the vehicle boots: the exporter's frame (mission.geo) at it.
HOME = Home(lat_deg=DEFAULT_HOME[0], lon_deg=DEFAULT_HOME[1], alt_m=DEFAULT_HOME[2])
MISSION_FRAME = LocalFrame.at(HOME)

#: The timed points, (east, north) m from the launch point, planned arrival and departure (s of
#: mission time): the launch point at 0; W 100 m north at 15 (passed through); the hold H 100 m
#: on, 30 to 36; 100 m east to the landing point C at 55, where the landing waypoint and the
#: NAV_LAND both are. Cubic in time through them, the target tops out at 8.9 m/s (the leg into
#: W: 100 m from rest in 15 s to the chord's 200 / 30 m/s) and 7.9 m/s (H to C from rest to rest:
#: 1.5 x 100 / 19): within WPNAV_SPEED, so an on-time vehicle follows it closely.
LAUNCH, W, H, C = (0.0, 0.0), (0.0, 100.0), (0.0, 200.0), (100.0, 200.0)
W_S, HOLD_S, DEPART_S, LAND_S = 15.0, 30.0, 36.0, 55.0
TRACK_TIMEOUT_S = 85.0
#: Sequence numbers in timed_mission's layout.
SEQ_SCRIPT_TIME, SEQ_TAKEOFF, SEQ_HOLD, SEQ_LAND = 1, 2, 8, 13


def point(seq: int, command: int, xy: tuple[float, float], offset: tuple[float, float], *, z: float = ALT_M, param1: float = 0.0) -> MissionItem:
    lat, lon = deg_to_e7_array(MISSION_FRAME.to_wgs84(np.add(xy, offset)))
    return MissionItem(seq=seq, command=command, x=int(lat), y=int(lon), z=z, param1=param1)


def mark(seq: int, arrive_s: float, depart_s: float) -> MissionItem:
    """A time-keeper timing mark: DO_SEND_SCRIPT_MESSAGE id 0, planned arrival and departure."""
    return MissionItem(seq=seq, command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE, frame=MAV_FRAME_MISSION, param1=0.0, param2=arrive_s, param3=depart_s)


def timed_mission(offset: tuple[float, float] = (0.0, 0.0)) -> list[MissionItem]:
    """The exporter's layout for the time-keeper (mission.export.items): home, NAV_SCRIPT_TIME
    (command 1), the take-off, then every timed point after its mark (a DO_CHANGE_SPEED in
    between, as the exporter puts one before the mark of the leg it governs); the timed path
    `offset` (east, north m) from the vehicle's home."""
    lat, lon = deg_to_e7_array([HOME.lat_deg, HOME.lon_deg])
    items = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=int(lat), y=int(lon), z=HOME.alt_m),
        MissionItem(seq=1, command=MAV_CMD_NAV_SCRIPT_TIME, frame=MAV_FRAME_MISSION, param1=float(TRACK_COMMAND), param2=TRACK_TIMEOUT_S),
        point(2, MAV_CMD_NAV_TAKEOFF, LAUNCH, offset),
        mark(3, 0.0, 0.0),
        point(4, MAV_CMD_NAV_WAYPOINT, LAUNCH, offset),
        mark(5, W_S, W_S),
        point(6, MAV_CMD_NAV_WAYPOINT, W, offset),
        mark(7, HOLD_S, DEPART_S),
        point(8, MAV_CMD_NAV_LOITER_TIME, H, offset, param1=DEPART_S - HOLD_S),
        MissionItem(seq=9, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=8.0, param3=-1.0),
        mark(10, LAND_S, LAND_S),
        point(11, MAV_CMD_NAV_WAYPOINT, C, offset),
        mark(12, LAND_S, LAND_S),
        point(13, MAV_CMD_NAV_LAND, C, offset, z=0.0),
    ]
    assert [it.seq for it in items] == list(range(len(items)))
    assert (items[SEQ_SCRIPT_TIME].command, items[SEQ_TAKEOFF].command, items[SEQ_HOLD].command, items[SEQ_LAND].command) == (
        MAV_CMD_NAV_SCRIPT_TIME, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND)
    return items


class Flown:
    """A time-keeper flight read back: positions (east, north m) at mission times."""

    def __init__(self, log: FlightLog, t0: float, texts: list[str], lags: list[tuple[float, float]], items: list[MissionItem]) -> None:
        self.log, self.t0, self.texts, self.lags = log, t0, texts, lags
        self.points = timed_points(items, MISSION_FRAME)
        self.t = log.t_s - t0  # mission time of every sample

    def xy(self, t_s: float | np.ndarray) -> np.ndarray:
        t = np.asarray(t_s, float)
        return np.stack([np.interp(t, self.t, self.log.x_m), np.interp(t, self.t, self.log.y_m)], axis=-1)

    def off_target_m(self, t_s: float | np.ndarray) -> np.ndarray:
        """Distance from target_track (mission.export.predicted: the law in Python) at t_s."""
        return np.linalg.norm(self.xy(t_s) - target_track(self.points, np.asarray(t_s, float)), axis=-1)

    def first_event(self, kind: str, seq: int | None = None) -> float | None:
        """Mission time of the first event of that kind (at that item), else None."""
        got = [e.t_s for e in self.log.events_of(kind) if seq is None or e.seq == seq]
        return got[0] - self.t0 if got else None


def fly_timekeeper(tmp_path: Path, offset: tuple[float, float] = (0.0, 0.0), stored: dict[str, float] | None = None) -> Flown:
    items = timed_mission(offset)
    f = Flight(tmp_path, items, {"wsn_timekeeper.lua": script_text(TIMEKEEPER_NAME)}, stored)
    t0 = first_run_after(f.start())
    f.run(LAND_S + 40.0)
    log = f.finish()
    lags = [(t - t0, m.value) for t, m in f.v.heard if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "WTK_LAG"]
    return Flown(log, t0, f.v.texts(), lags, items)


@pytest.fixture(scope="module")
def on_time(tmp_path_factory: pytest.TempPathFactory) -> Flown:
    return fly_timekeeper(tmp_path_factory.mktemp("on-time"))


def test_the_test_mission_is_read_as_the_time_keeper_reads_it() -> None:
    """timed_points sees the hand-built layout as planned (so the comparisons below compare
    the flight with the plan, not with a misread mission)."""
    points = timed_points(timed_mission(), MISSION_FRAME)
    assert [(p.arrive_s, p.depart_s) for p in points] == [(0.0, 0.0), (W_S, W_S), (HOLD_S, DEPART_S), (LAND_S, LAND_S), (LAND_S, LAND_S)]
    assert np.allclose([p.xy_m for p in points], [LAUNCH, W, H, C, C], atol=0.01)
    # The law by hand: W at its time; halfway along H -> C (rest to rest) halfway between at 45.5 s.
    assert np.allclose(target_track(points, np.array([W_S, HOLD_S + 3.0, 0.5 * (DEPART_S + LAND_S)])), [W, H, (50.0, 200.0)], atol=0.01)


def test_the_time_keeper_flies_the_planned_trajectory_on_the_plans_clock(on_time: Flown) -> None:
    f = on_time
    assert not [t for t in f.texts if t.startswith(("WTK error", "Lua", "WTK: no timed"))], f.texts
    assert "WTK: tracking 5 timed points from 0.0 s" in f.texts
    # Within 1.5 m of the law's target (its Python twin) along the whole path, corner and hold included.
    times = np.array([3.0, 7.5, W_S, 22.0, 27.0, 33.0, 40.0, 45.5, 50.0, 54.0])
    assert f.off_target_m(times).max() < 1.5, dict(zip(times, f.off_target_m(times).round(2)))
    # Through W at its time.
    assert np.linalg.norm(f.xy(W_S) - W) < 1.5
    # The mission's own waypoints and loiter never ran: the script flew them.
    assert not [e for e in f.log.events_of("arrived") if e.seq in (4, 6, SEQ_HOLD, 11)]
    # It reports how far behind the target it is, and never far enough to warn.
    assert len(f.lags) > 40 and max(v for _, v in f.lags) < 2.0
    assert not [t for t in f.texts if "behind the plan" in t]


def test_the_time_keeper_holds_until_the_planned_departure(on_time: Flown) -> None:
    f = on_time
    hold = np.linalg.norm(f.xy(np.arange(HOLD_S + 1.0, DEPART_S - 0.05, 0.1)) - H, axis=-1)
    assert hold.max() < 1.0  # there throughout [31, 36)
    assert np.linalg.norm(f.xy(DEPART_S - 0.1) - H) < 1.0  # not gone early
    assert np.linalg.norm(f.xy(DEPART_S + 2.0) - H) > 1.0  # gone by 38 s (the target: 100 (3 u^2 - 2 u^3) = 3.1 m, u = 2 / 19)
    # It sets off at the planned departure: still within 0.05 m of where it stood just before,
    # moving by 0.5 s after it.
    stood = f.xy(DEPART_S - 0.5)
    assert np.linalg.norm(f.xy(DEPART_S) - stood) < 0.05
    assert np.linalg.norm(f.xy(DEPART_S + 1.0) - stood) > 0.1


def test_the_time_keeper_hands_over_to_nav_land_at_the_planned_landing_time(on_time: Flown) -> None:
    """The NAV_SCRIPT_TIME is the current item until 55 s (not its 85 s timeout), then the script's
    set_current_cmd makes the NAV_LAND current and the descent starts within a second."""
    f = on_time
    assert np.linalg.norm(f.xy(LAND_S) - C) < 1.0
    before = (f.t >= 0.0) & (f.t < LAND_S - PERIOD_S)
    assert set(f.log.seq[before]) == {SEQ_SCRIPT_TIME}
    landing = f.t[(f.t >= 0.0) & (f.log.seq == SEQ_LAND)]
    assert landing.size and LAND_S - PERIOD_S <= landing[0] <= LAND_S + 1.0
    descent = f.first_event("land_start", SEQ_LAND)
    assert descent is not None and LAND_S - PERIOD_S <= descent <= LAND_S + 1.0
    assert float(np.interp(LAND_S - 0.1, f.t, f.log.alt_m)) == pytest.approx(ALT_M, abs=0.01)  # no descent before
    assert float(np.interp(LAND_S + 3.0, f.t, f.log.alt_m)) < ALT_M - 2.0  # descending at 1.5 m/s
    assert f.first_event("landed") is not None
    # Neither the timeout nor the take-off item nor the landing waypoint had a part in it.
    assert not f.log.events_of("script_time_done")
    assert not [e for e in f.log.events_of("item_reached") if e.seq in (SEQ_SCRIPT_TIME, SEQ_TAKEOFF, 11)]
    assert any(t.startswith("WTK: path done at 55.0 s") for t in f.texts), f.texts


def test_without_the_time_keeper_the_mission_flies_its_waypoints_untimed(tmp_path: Path) -> None:
    """WTK_ENABLE 0: the script leaves the NAV_SCRIPT_TIME at once; the waypoints are flown at
    WPNAV_SPEED (not on the plan's clock), and the hold lasts the loiter's own time."""
    f = fly_timekeeper(tmp_path, stored={"WTK_ENABLE": 0.0})
    left = f.first_event("script_time_done", SEQ_SCRIPT_TIME)
    assert left is not None and -TICK_S - 1e-6 <= left <= PERIOD_S  # at the script's first run
    arrived = f.first_event("arrived", SEQ_HOLD)
    reached = f.first_event("item_reached", SEQ_HOLD)
    assert arrived is not None and reached is not None
    assert abs(arrived - HOLD_S) > 2.0  # 200 m at up to 10 m/s: about 25 s, not 30
    assert reached - arrived == pytest.approx(DEPART_S - HOLD_S, abs=1e-6)  # the loiter's own 6 s
    assert reached < DEPART_S - 2.0  # so it leaves before the planned departure
    assert f.off_target_m(np.array([10.0, 22.0, 45.0])).min() > 5.0  # not the timed trajectory
    descent = f.first_event("land_start", SEQ_LAND)
    assert descent is not None and descent < LAND_S - 2.0


def test_a_vehicle_that_starts_off_its_first_point_catches_up_with_the_target(tmp_path: Path) -> None:
    """The timed path starts 30 m east of where the vehicle took off: the target leaves without
    it, and the vehicle chases it (at up to its top speed) until it flies on it."""
    f = fly_timekeeper(tmp_path, offset=(30.0, 0.0))
    assert not [t for t in f.texts if t.startswith(("WTK error", "Lua"))], f.texts
    early, later, settled = f.off_target_m(np.array([1.0, 8.0, 20.0]))
    assert early > 25.0
    assert later < early - 10.0
    assert settled < 1.5
    # The plan's time at the hold regardless: there through [31, 36), off at the departure.
    hold = np.linalg.norm(f.xy(np.arange(HOLD_S + 1.0, DEPART_S - 0.05, 0.1)) - np.add(H, (30.0, 0.0)), axis=-1)
    assert hold.max() < 1.0
    # The lag is reported, and warned of once past WTK_WARN_M (5 m).
    assert f.lags and f.lags[0][1] > 25.0 and f.lags[-1][1] < 2.0
    assert any("behind the plan" in t for t in f.texts), f.texts
    assert f.log.speed_mps.max() <= top_speed_mps(30.0) + 1e-6  # chasing at the airframe's limit, not beyond


def test_the_time_keeper_reads_a_full_exported_mission_within_the_instruction_budget(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """UAV 1's tracked mission of the arducopter preset's plan (tests/data: a few hundred items,
    over a hundred timed points) is read and built with every run inside half of ArduPilot's
    budget, and tracked whole. Its tangents in one run at the end of the build passed
    ArduCopter's budget (SITL refused to arm: 'wsn_timekeeper.lua exceeded time limit'), and
    reading 25 items and building 40 a run took up to 90% of it on a random layout's mission."""
    import sitl_mock.scripting
    from mission.export.items import build_missions
    from mission.plan import Plan

    monkeypatch.setattr(sitl_mock.scripting, "VM_STEPS_SHARE", 0.5)

    plan = Plan.load(Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl" / "fleet-arducopter" / "plan.json")
    mission = build_missions(plan, timekeeping=True)[0]
    points = timed_points(mission.items, LocalFrame.at(plan.scenario.area.home))
    assert len(mission.items) > 300 and len(points) > 100
    f = Flight(tmp_path, list(mission.items), {"wsn_timekeeper.lua": script_text(TIMEKEEPER_NAME)})
    f.start()
    f.run(20.0)
    f.finish()
    texts = f.v.texts()
    assert not [t for t in texts if t.startswith(("Lua", "WTK error"))], texts
    assert f"WTK: tracking {len(points)} timed points from 0.0 s" in texts, texts
