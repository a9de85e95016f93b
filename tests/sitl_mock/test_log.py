"""Flight log: round trip, cut-off last line, malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mission.errors import PlanFileError
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MissionItem
from sitl_mock.flight import FlightEvent, FlightModel
from sitl_mock.frame import FlatFrame
from sitl_mock.log import FlightLogWriter, read_flight_log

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
