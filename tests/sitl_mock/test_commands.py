"""The autopilot behind the UDP loop, driven with real pymavlink messages and a fake clock."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MissionItem, deg_to_e7
from sitl_mock.commands import AUTO, GUIDED, LAND, STABILIZE, Autopilot
from sitl_mock.frame import FlatFrame
from sitl_mock.log import FlightLogWriter, read_flight_log

FRAME = FlatFrame(lat0_deg=-35.363261, lon0_deg=149.165230)
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def decoded(msg):
    """Through the wire and back, so the autopilot sees what a socket would give it."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(GCS)))


def command(ap: Autopilot, cmd: int, *p: float, now: float, target: int = 1) -> tuple[int, list[str]]:
    params = list(p) + [0.0] * (7 - len(p))
    out = ap.handle_message(decoded(mavlink.MAVLink_command_long_message(target, 1, cmd, 0, *params)), now)
    acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
    texts = [m.text for m in out if m.get_type() == "STATUSTEXT"]
    if not acks:
        return -1, texts
    assert len(acks) == 1 and acks[0].command == cmd and acks[0].target_system == 255
    return acks[0].result, texts


def set_mode(ap: Autopilot, mode: int, now: float, *, via_command: bool = False) -> int:
    if via_command:
        return command(ap, mavlink.MAV_CMD_DO_SET_MODE, 1, mode, now=now)[0]
    out = ap.handle_message(decoded(mavlink.MAVLink_set_mode_message(1, 1, mode)), now)
    (ack,) = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert ack.command == mavlink.MAVLINK_MSG_ID_SET_MODE
    return ack.result


def at(seq: int, x: float, y: float, command: int = MAV_CMD_NAV_WAYPOINT) -> MissionItem:
    lat, lon = FRAME.to_global_deg(x, y)
    return MissionItem(seq=seq, command=command, x=deg_to_e7(lat), y=deg_to_e7(lon), z=50.0)


MISSION = [
    MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
    MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=50.0),
    at(2, 0, 0),
    MissionItem(seq=3, command=MAV_CMD_DO_CHANGE_SPEED, frame=2, param1=1, param2=10.0, param3=-1),
    at(4, 100, 0),
    at(5, 100, 0, MAV_CMD_NAV_LAND),
]


def autopilot(tmp_path: Path | None = None, speedup: float = 10.0) -> Autopilot:
    log = FlightLogWriter(tmp_path / "f.jsonl", sysid=1, home=(FRAME.lat0_deg, FRAME.lon0_deg, 584.0), speedup=speedup, params={}) if tmp_path else None
    return Autopilot(sysid=1, frame=FRAME, home=(FRAME.lat0_deg, FRAME.lon0_deg, 584.0), now_s=100.0, speedup=speedup, log=log)


def test_refuses_to_arm_without_a_mission_and_says_why() -> None:
    ap = autopilot()
    result, texts = command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=100.1)
    assert result == mavlink.MAV_RESULT_FAILED and not ap.armed
    assert texts == ["PreArm: no mission loaded"]
    assert ap.heartbeat_fields()["base_mode"] & mavlink.MAV_MODE_FLAG_SAFETY_ARMED == 0


def test_refuses_to_start_a_mission_disarmed_or_take_off_outside_guided() -> None:
    ap = autopilot()
    ap.mission_accepted(MISSION, 100.0)
    result, texts = command(ap, mavlink.MAV_CMD_MISSION_START, now=100.1)
    assert result == mavlink.MAV_RESULT_FAILED and "disarmed" in texts[0]
    assert command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=100.1)[0] == mavlink.MAV_RESULT_ACCEPTED
    result, texts = command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 50, now=100.2)
    assert result == mavlink.MAV_RESULT_FAILED and "GUIDED" in texts[0]
    assert command(ap, 31999, now=100.2)[0] == mavlink.MAV_RESULT_UNSUPPORTED
    assert command(ap, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 42, now=100.2)[0] == mavlink.MAV_RESULT_FAILED


def test_messages_for_another_system_are_ignored() -> None:
    ap = autopilot()
    assert command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=100.1, target=7) == (-1, [])


def test_a_whole_flight_guided_takeoff_then_auto_then_auto_disarm(tmp_path: Path) -> None:
    ap = autopilot(tmp_path, speedup=10.0)
    ap.mission_accepted(MISSION, 100.0)
    assert set_mode(ap, GUIDED, 100.0) == mavlink.MAV_RESULT_ACCEPTED
    assert command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=100.0)[0] == mavlink.MAV_RESULT_ACCEPTED
    assert ap.heartbeat_fields() == {
        "base_mode": mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
        "custom_mode": GUIDED,
        "system_status": mavlink.MAV_STATE_ACTIVE,
    }
    assert command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 50, now=100.0)[0] == mavlink.MAV_RESULT_ACCEPTED
    out = []
    now = 100.0
    while now < 102.5:  # 25 s simulated: 20 s climbing at 2.5 m/s
        now += 0.05
        out += ap.step(now)
    assert "Takeoff complete" in [m.text for m in out if m.get_type() == "STATUSTEXT"]
    pos = [m for m in out if m.get_type() == "GLOBAL_POSITION_INT"]
    assert pos and pos[-1].relative_alt == 50000 and pos[-1].alt == 634000
    result, _ = command(ap, mavlink.MAV_CMD_MISSION_START, now=now)
    assert result == mavlink.MAV_RESULT_ACCEPTED and ap.mode == AUTO
    start_sim = ap.sim_time(now)
    # refuses to disarm in flight
    result, texts = command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, now=now)
    assert result == mavlink.MAV_RESULT_FAILED and "flying" in texts[0]
    out = []
    while now < 120.0 and ap.armed:
        now += 0.05
        out += ap.step(now)
    assert not ap.armed  # landed and disarmed itself
    reached = [m.seq for m in out if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [1, 2, 4, 5]  # 1 and 2 complete at the start: at altitude, at the launch point
    assert any(m.get_type() == "BATTERY_STATUS" and m.energy_consumed > 0 for m in out)
    cur = [m for m in out if m.get_type() == "MISSION_CURRENT"]
    assert cur and cur[0].seq == 4 and cur[0].mission_state == mavlink.MISSION_STATE_ACTIVE
    ap.close(now)
    log = read_flight_log(tmp_path / "f.jsonl")
    assert log.mission_start_s == pytest.approx(start_sim, abs=1e-9)
    arrived = {e.seq: e.t_s for e in log.events_of("arrived")}
    assert arrived[4] - start_sim == pytest.approx(100 / 10 + 10 / 2.5, abs=0.03)
    kinds = [e.kind for e in log.events]
    assert kinds.index("armed") < kinds.index("mission_start") < kinds.index("landed") < kinds.index("disarmed")
    assert log.t_s.size > 100 and abs(log.t_s[1] - log.t_s[0] - 0.1) < 1e-6
    assert log.missions[0][1] == tuple(MISSION)


def test_set_mode_by_command_and_land_mode() -> None:
    ap = autopilot()
    ap.mission_accepted(MISSION, 100.0)
    assert set_mode(ap, 12345, 100.0) == mavlink.MAV_RESULT_FAILED
    assert set_mode(ap, GUIDED, 100.0, via_command=True) == mavlink.MAV_RESULT_ACCEPTED
    command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=100.0)
    command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10, now=100.0)
    ap.step(100.5)  # 5 s: 10 m
    assert ap.flight.state.alt_m == pytest.approx(10.0)
    assert set_mode(ap, LAND, 100.5) == mavlink.MAV_RESULT_ACCEPTED
    ap.step(103.0)  # 10 m at 0.5 m/s (below LAND_ALT_LOW) = 20 s
    assert not ap.flight.state.airborne and not ap.armed
    assert set_mode(ap, STABILIZE, 103.0) == mavlink.MAV_RESULT_ACCEPTED


def test_start_happens_at_the_commands_own_simulated_time() -> None:
    # Two vehicles whose loops last ran at different moments start at the same simulated time.
    a, b = autopilot(speedup=50.0), autopilot(speedup=50.0)
    for ap in (a, b):
        ap.mission_accepted(MISSION, 100.0)
        set_mode(ap, GUIDED, 100.0)
        command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=100.0)
        command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 50, now=100.0)
    a.step(100.3)
    b.step(100.9)
    command(a, mavlink.MAV_CMD_MISSION_START, now=101.0)
    command(b, mavlink.MAV_CMD_MISSION_START, now=101.0)
    assert a.flight.state.t_s == pytest.approx(b.flight.state.t_s, abs=0.021)


def test_garbage_parameters_never_break_the_autopilot() -> None:
    # Every command the autopilot knows, with NaN, infinities and huge values: an ACK each
    # time, never an exception (an exception would end the vehicle's loop).
    ap = autopilot()
    ap.mission_accepted(MISSION, 100.0)
    rng = np.random.default_rng(5)
    values = [float("nan"), float("inf"), -float("inf"), 1e30, -1e30, 0.0, 1.0, 4.0, 21196.0]
    cmds = [400, 176, 22, 300, 224, 31999]
    now = 100.0
    for _ in range(300):
        now += 0.01
        p = [float(v) for v in rng.choice(values, 7)]
        result, _ = command(ap, int(rng.choice(cmds)), *p, now=now)
        assert result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED)
        ap.step(now)
    assert math.isfinite(ap.flight.state.energy_j) and math.isfinite(ap.flight.state.x_m)
