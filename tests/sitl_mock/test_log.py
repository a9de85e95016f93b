"""Flight log: round trip, cut-off last line, malformed input."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_commands import MISSION, autopilot, command, set_mode

from mission.errors import PlanFileError
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MissionItem
from sitl_mock.commands import GUIDED, Autopilot
from sitl_mock.flight import FlightEvent, FlightModel
from sitl_mock.frame import FlatFrame
from sitl_mock.log import IDLE_SAMPLE_S, FlightLog, FlightLogWriter, read_flight_log

FRAME = FlatFrame(lat0_deg=-35.363261, lon0_deg=149.165230)


def write_some(path: Path) -> list[MissionItem]:
    items = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=0),
        MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=100.0),
        MissionItem(seq=2, command=MAV_CMD_DO_CHANGE_SPEED, frame=2, param1=1.0, param2=12.5, param3=-1.0),
    ]
    m = FlightModel(frame=FRAME, start_alt_m=100.0)
    with FlightLogWriter(path, sysid=2, home=(FRAME.lat0_deg, FRAME.lon0_deg, 584.0), speedup=50.0, params={"accel_mps2": 2.5}) as w:
        w.mission(0.0, items)
        for _ in range(5):
            m.step(0.1)
            lat, lon = FRAME.to_global_deg(m.state.x_m, m.state.y_m)
            w.sample(m.state, lat, lon)
        w.event(FlightEvent(t_s=0.5, kind="mission_start", seq=1))
        w.event(FlightEvent(t_s=0.7, kind="script_message", seq=5, params=(3.0, 0.0, 12.0, 0.0), x_m=1.5))
    return items


def test_round_trip(tmp_path: Path) -> None:
    items = write_some(tmp_path / "f.jsonl")
    log = read_flight_log(tmp_path / "f.jsonl")
    assert log.sysid == 2 and log.speedup == 50.0 and log.home_alt_m == 584.0
    assert log.params == {"accel_mps2": 2.5}
    assert log.t_s == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])
    assert np.all(log.energy_j > 0) and np.all(np.diff(log.energy_j) > 0)
    assert log.missions[0][1] == tuple(items)
    assert log.mission_at(1.0) == tuple(items) and log.mission_at(-1.0) == ()
    assert log.mission_start_s == 0.5
    (msg,) = log.events_of("script_message")
    assert msg.params == (3.0, 0.0, 12.0, 0.0) and msg.seq == 5 and msg.x_m == 1.5
    assert log.interp("t_s", 0.25) == pytest.approx(0.25)


def test_a_cut_off_last_line_is_ignored_but_a_bad_middle_line_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    write_some(path)
    text = path.read_text()
    path.write_text(text + '{"type": "sample", "t_s": 0.6, "lat')
    assert read_flight_log(path).t_s.size == 5
    lines = text.splitlines()
    lines[3] = lines[3][:20]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(PlanFileError, match=r"f\.jsonl:4: not a JSON line"):
        read_flight_log(path)


def test_not_a_log(tmp_path: Path) -> None:
    path = tmp_path / "x.jsonl"
    path.write_text('{"type": "header", "format": "other", "version": 1}\n')
    with pytest.raises(PlanFileError, match="not a sitl-mock-flight-log"):
        read_flight_log(path)
    with pytest.raises(PlanFileError, match="no such flight log"):
        read_flight_log(tmp_path / "missing.jsonl")
    path.write_text("")
    with pytest.raises(PlanFileError, match="empty flight log"):
        read_flight_log(path)


# --- how often samples are written ------------------------------------------------------------


def run_for(ap: Autopilot, start_s: float, seconds: float, tick_s: float = 0.05) -> float:
    """Step the autopilot over `seconds` of wall time from start_s (its simulated time runs at its speedup)."""
    now = start_s
    for _ in range(round(seconds / tick_s)):
        now += tick_s
        ap.step(now)
    return now


def samples_between(log: FlightLog, t0: float, t1: float) -> int:
    return int(np.count_nonzero((log.t_s > t0 + 1e-9) & (log.t_s <= t1 + 1e-9)))


def test_an_idle_vehicle_logs_a_sample_per_10_s_and_an_armed_one_every_tenth(tmp_path: Path) -> None:
    ap = autopilot(tmp_path, speedup=10.0)  # sim t = 10 x (now - 100)
    now = run_for(ap, 100.0, 60.0)  # 600 simulated seconds on the ground, disarmed
    ap.mission_accepted(MISSION, now)
    assert set_mode(ap, GUIDED, now) == mavlink.MAV_RESULT_ACCEPTED
    assert command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=now)[0] == mavlink.MAV_RESULT_ACCEPTED
    armed_s = ap.sim_time(now)
    now = run_for(ap, now, 3.0)  # 30 s armed, still on the ground
    assert command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, now=now)[0] == mavlink.MAV_RESULT_ACCEPTED
    disarmed_s = ap.sim_time(now)
    now = run_for(ap, now, 30.0)  # 300 s disarmed again
    end_s = ap.sim_time(now)
    ap.close(now)

    log = read_flight_log(tmp_path / "f.jsonl")
    assert log.t_s[0] == 0.0 and end_s - ap.sample_s - 1e-6 <= log.t_s[-1] <= end_s  # the whole run is covered
    assert 600 / IDLE_SAMPLE_S - 1 <= samples_between(log, 0.0, armed_s) <= 600 / IDLE_SAMPLE_S + 3  # O(N / 10), not 6000
    assert samples_between(log, armed_s, disarmed_s) == pytest.approx(30 / ap.sample_s, abs=2)  # full rate while armed
    assert samples_between(log, disarmed_s, end_s) <= 300 / IDLE_SAMPLE_S + 3
    # nothing changed while idle, so what readers interpolate between the sparse samples is exact
    for name in ("x_m", "y_m", "alt_m", "energy_j"):
        assert log.interp(name, [5.0, 123.4, armed_s - 1e-3]) == pytest.approx([getattr(log, name)[0]] * 3)
    assert [e.kind for e in log.events] == ["mode", "armed", "disarmed"]
    assert (tmp_path / "f.jsonl").read_text().count("\n") < 400  # 930 simulated s; 9300 samples at the full rate


def test_a_change_while_disarmed_is_logged_at_once_after_the_last_still_sample(tmp_path: Path) -> None:
    log_path = tmp_path / "f.jsonl"
    m = FlightModel(frame=FRAME, start_alt_m=0.0)
    with FlightLogWriter(log_path, sysid=1, home=(FRAME.lat0_deg, FRAME.lon0_deg, 584.0), speedup=1.0, params={}) as w:
        for k in range(45):  # 4.5 s still: only the first sample is written at once
            m.step(0.1)
            w.sample(m.state, FRAME.lat0_deg, FRAME.lon0_deg)
        moved = replace(m.state, t_s=m.state.t_s + 0.1, x_m=m.state.x_m + 1.0)
        w.sample(moved, FRAME.lat0_deg, FRAME.lon0_deg)
    log = read_flight_log(log_path)
    assert log.t_s == pytest.approx([0.1, 4.5, 4.6])  # the held 4.5 s sample keeps the step sharp
    assert list(log.x_m) == pytest.approx([0.0, 0.0, 1.0])
