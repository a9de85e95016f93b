"""gcs.records: the readers against the independent truth of the fleet flight (trace.csv, written
from the same GLOBAL_POSITION_INT stream by other code), truncated logs, and the mock's log."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from gcs.records import (
    EV_ITEM_STARTED,
    EV_MISSION_START,
    EV_MODE,
    EV_REACHED,
    SOURCE_DATAFLASH,
    SOURCE_TLOG,
    read_record,
    uav_from_name,
)
from mission.errors import PlanFileError
from mission.export.waypoints import read_waypoints
from mission.geo import LocalFrame
from mission.plan import Plan

FLEET = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl" / "fleet-arducopter"
UAVS = (1, 2, 3)


def tlog_frames(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte offsets of every record of a tlog: 8-byte timestamp + one frame."""
    out = []
    k = 0
    while k + 10 <= len(data):
        stx, n = data[k + 8], data[k + 9]
        if stx == 0xFD:
            size = 12 + n + (13 if data[k + 10] & 1 else 0)
        elif stx == 0xFE:
            size = 8 + n
        else:
            raise AssertionError(f"no frame at byte {k + 8}")
        out.append((k, k + 8 + size))
        k += 8 + size
    return out


@pytest.fixture(scope="module")
def frame() -> LocalFrame:
    return LocalFrame.at(Plan.load(FLEET / "plan.json").scenario.area.home)


def trace(uav: int) -> np.ndarray:
    return np.loadtxt(FLEET / f"uav{uav}.trace.csv", delimiter=",", skiprows=1)


def plan_xy(frame: LocalFrame, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    return frame.to_local(np.stack([lat, lon], axis=-1))


@pytest.mark.parametrize("uav", UAVS)
def test_the_tlog_record_is_the_trace_to_the_millimetre_on_one_clock(uav: int, frame: LocalFrame) -> None:
    rec = read_record(FLEET / f"uav{uav}.tlog", uav_id=uav)
    tr = trace(uav)
    assert rec.source == SOURCE_TLOG and rec.sysid == uav and not rec.truncated
    assert rec.start_source == "MISSION_START ack"
    # ArduCopter sends a heartbeat at once on the switch to AUTO: it arrived 0.1 ms after the ack.
    assert rec.start_gap_s is not None and abs(rec.start_gap_s) < 0.002
    xy = plan_xy(frame, rec.lat_deg, rec.lon_deg)
    # The trace holds the same position messages: find its first row among the record's samples.
    k0 = int(np.searchsorted(rec.t_s, -0.2))
    k = min(range(k0, k0 + 5), key=lambda k: float(np.abs(xy[k : k + 100] - tr[:100, 1:3]).max()))
    n = tr.shape[0]
    assert rec.t_s.size >= k + n
    # The trace has 3 decimals: 0.5 mm, m/s and m; lat/lon are the same 1e-7 degree integers.
    assert np.abs(xy[k : k + n] - tr[:, 1:3]).max() < 0.001
    assert np.abs(rec.alt_m[k : k + n] - tr[:, 3]).max() < 0.001
    assert np.abs(rec.ground_speed_mps[k : k + n] - tr[:, 4]).max() < 0.001
    # One clock: every sample the same offset from the trace's (to the trace's millisecond). The
    # trace's t = 0 is the first 10 Hz sample after the ack, so the offset is within one sample
    # period of our start (give or take the few ms of placing the ack on the vehicle's clock).
    offset = rec.t_s[k : k + n] - tr[:, 0]
    assert offset.max() - offset.min() < 0.001
    assert -0.01 <= float(np.median(offset)) <= 0.1
    kinds = {e.kind for e in rec.events}
    assert {EV_MISSION_START, EV_MODE, EV_ITEM_STARTED, EV_REACHED} <= kinds
    # Home is the launch point (each SITL was homed at its UAV's).
    launch = Plan.load(FLEET / "plan.json").uavs[uav - 1].launch_m
    assert np.linalg.norm(np.asarray(frame.to_local([rec.home_lat_deg, rec.home_lon_deg])) - launch) < 0.05


@pytest.mark.parametrize("uav", UAVS)
def test_the_dataflash_record_follows_the_trace_within_centimetres(uav: int, frame: LocalFrame) -> None:
    rec = read_record(FLEET / f"uav{uav}.BIN", uav_id=uav)
    tr = trace(uav)
    assert rec.source == SOURCE_DATAFLASH and not rec.truncated
    assert rec.start_source == "switch to AUTO (MODE message)"

    def worst(shift_s: float) -> float:
        t = tr[:, 0] + shift_s
        xy = plan_xy(frame, np.interp(t, rec.t_s, rec.lat_deg), np.interp(t, rec.t_s, rec.lon_deg))
        return float(np.linalg.norm(xy - tr[:, 1:3], axis=1).max())

    # The DataFlash log has its own samples (POS, on the vehicle's clock): the trace's t = 0 is
    # where the two tracks agree best, which must be within one 10 Hz sample after the switch to
    # AUTO. POS and GLOBAL_POSITION_INT are the same EKF position; linear interpolation between
    # 0.1 s samples (at most 10 m/s, 2.5 m/s^2) adds millimetres, the rest is the EKF between
    # its logged instants: 2.3 cm at worst on this flight.
    shifts = np.arange(-0.02, 0.121, 0.001)
    errs = [worst(s) for s in shifts]
    best = float(shifts[int(np.argmin(errs))])
    assert -0.002 <= best <= 0.1
    assert min(errs) < 0.05
    t = tr[:, 0] + best
    assert np.abs(np.interp(t, rec.t_s, rec.alt_m) - tr[:, 3]).max() < 0.01
    # speed from the position controller's velocity (PSCN/PSCE), the trace's from GLOBAL_POSITION_INT
    assert np.abs(np.interp(t, rec.t_s, rec.ground_speed_mps) - tr[:, 4]).max() < 0.05
    # The mission the vehicle flew is the one uploaded (ArduCopter stores commands without a
    # position in frame 0 and a loiter's param3 as 1: positions and commands are what count).
    flown = [(it.seq, it.command, it.x, it.y) for it in rec.mission[1:]]
    sent = [(it.seq, it.command, it.x, it.y) for it in read_waypoints(FLEET / f"uav{uav}.waypoints")[1:]]
    assert flown == sent


@pytest.mark.parametrize("uav", UAVS)
def test_the_mission_start_of_the_tlog_and_of_the_dataflash_log_are_ms_apart(uav: int) -> None:
    # Both clocks are the vehicle's boot clock: the ack placed on it from the GCS's receive
    # times against the switch to AUTO the vehicle logged itself (-0.5 to +1.7 ms on this flight;
    # the position messages arrive with 40 ms of jitter, 5-95%, of which the median takes out most).
    tl = read_record(FLEET / f"uav{uav}.tlog", uav_id=uav)
    df = read_record(FLEET / f"uav{uav}.BIN", uav_id=uav)
    assert abs(tl.start_clock_s - df.start_clock_s) < 0.005


def test_a_tlog_cut_mid_message_is_read_to_its_last_whole_message(tmp_path: Path) -> None:
    data = (FLEET / "uav1.tlog").read_bytes()
    frames = tlog_frames(data)
    assert frames[-1][1] == len(data)
    start, end = frames[int(len(frames) * 0.7)]
    cut = tmp_path / "uav1.tlog"
    cut.write_bytes(data[: start + 8 + (end - start - 8) // 2])  # half of a frame
    whole = read_record(FLEET / "uav1.tlog", uav_id=1)
    rec = read_record(cut, uav_id=1)
    assert not whole.truncated and whole.ended_at_s is None
    assert rec.truncated and rec.ended_at_byte == start
    n = rec.t_s.size
    assert 0 < n < whole.t_s.size
    # The same samples; t = 0 is placed from the receive times with the clock rate fitted to
    # what the log holds, so the shorter log puts it a fraction of a millisecond elsewhere.
    np.testing.assert_array_equal(rec.lat_deg, whole.lat_deg[:n])
    np.testing.assert_allclose(rec.t_s, whole.t_s[:n], rtol=0, atol=0.002)
    assert rec.start_clock_s == pytest.approx(whole.start_clock_s, abs=0.002)
    assert rec.ended_at_s is not None and rec.t_s[-1] - 0.5 <= rec.ended_at_s <= rec.t_s[-1] + 1.0
    # A cut through the 8-byte timestamp is a cut too.
    cut.write_bytes(data[: start + 3])
    assert read_record(cut, uav_id=1).ended_at_byte == start


def test_a_dataflash_log_cut_mid_message_is_read_to_its_last_whole_message(tmp_path: Path) -> None:
    data = (FLEET / "uav2.BIN").read_bytes()
    cut = tmp_path / "uav2.BIN"
    at = len(data) * 3 // 5
    at = data.index(b"\xa3\x95", at) + 7  # inside the message starting there
    cut.write_bytes(data[:at])
    rec = read_record(cut, uav_id=2)
    whole = read_record(FLEET / "uav2.BIN", uav_id=2)
    assert rec.truncated and rec.ended_at_byte == at - 7
    assert 0 < rec.t_s.size < whole.t_s.size
    np.testing.assert_array_equal(rec.t_s, whole.t_s[: rec.t_s.size])
    assert rec.ended_at_s is not None and rec.ended_at_s >= rec.t_s[-1]


def test_the_mocks_log_cut_mid_line_says_where_it_ends(tmp_path: Path) -> None:
    from sitl_mock.flight import FlightEvent, FlightState
    from sitl_mock.log import FlightLogWriter

    path = tmp_path / "uav1.jsonl"
    with FlightLogWriter(path, sysid=1, home=(-35.363261, 149.16523, 584.0), speedup=1.0, params={}) as log:
        log.event(FlightEvent(t_s=1.0, kind="mission_start"))
        for k in range(30):
            t = 1.0 + 0.1 * k
            state = FlightState(
                t_s=t, x_m=t, y_m=0.0, alt_m=100.0, vx_mps=1.0, vy_mps=0.0, vz_mps=0.0, speed_mps=1.0,
                energy_j=170.0 * t, phase="mission", current_seq=2, mission_running=True, airborne=True,
            )
            log.sample(state, -35.363261, 149.16523 + 1e-6 * k)
    data = path.read_bytes()
    path.write_bytes(data[:-20])
    rec = read_record(path, uav_id=1)
    assert rec.truncated and rec.ended_at_byte == data[:-20].rfind(b"\n") + 1
    assert rec.t_s.size == 29 + 1 and rec.t_s[0] == rec.t_s[1] == 0.0  # the whole lines, and the start as a vertex
    assert rec.ended_at_s == pytest.approx(rec.t_s[-1])
    assert rec.propulsion_energy_j is not None and rec.battery_energy_j is None


def test_what_is_no_flight_log_is_one_error_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "uav1.tlog"
    bad.write_bytes(b"")
    with pytest.raises(PlanFileError, match="uav1.tlog: empty log file"):
        read_record(bad, uav_id=1)
    bad.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(PlanFileError, match="uav1.tlog: "):
        read_record(bad, uav_id=1)
    with pytest.raises(PlanFileError, match="no such log file"):
        read_record(tmp_path / "none.tlog", uav_id=1)
    # Before the mission start: a log with no MISSION_START and no AUTO.
    data = (FLEET / "uav1.tlog").read_bytes()
    early = tmp_path / "early.tlog"
    early.write_bytes(data[: len(data) // 10])
    with pytest.raises(PlanFileError, match="early.tlog: no mission start"):
        read_record(early, uav_id=1)


def test_the_uav_of_a_log_comes_from_its_name() -> None:
    assert [uav_from_name(n) for n in ("uav1.tlog", "UAV12.BIN", "dir/uav3.jsonl", "uav2", "uav.tlog", "x_uav1.tlog")] == [1, 12, 3, 2, None, None]


def test_wakeups_and_the_uploaded_mission_come_from_a_tlog_that_has_them(tmp_path: Path) -> None:
    """The fleet tlog of UAV 1 with what it lacked: the upload (MISSION_COUNT and items from the
    GCS) before the flight, and the wake-up script's STATUSTEXT and NAMED_VALUE_FLOAT right after
    each "Mission: N Scripting"."""
    path = with_upload_and_wakeups(tmp_path / "uav1.tlog")
    rec = read_record(path, uav_id=1)
    sent = read_waypoints(FLEET / "uav1.waypoints")
    assert [(it.seq, it.command, it.x, it.y) for it in rec.mission] == [(it.seq, it.command, it.x, it.y) for it in sent]
    wakes = rec.events_of("wake")
    assert [w.sensor for w in wakes] == [1, 2, 3, 4, 5]  # text and named value: one wake-up each
    started = {e.seq: e.t_s for e in rec.events_of(EV_ITEM_STARTED)}
    for w, seq in zip(wakes, (3, 12, 21, 32, 41)):
        assert 0.0 <= w.t_s - started[seq] <= 0.05


def with_upload_and_wakeups(out: Path, *, script_delay_s: float = 0.02) -> Path:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    data = (FLEET / "uav1.tlog").read_bytes()
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    mission = read_waypoints(FLEET / "uav1.waypoints")
    chunks = []
    uploaded = False
    sensors = {3: 1, 12: 2, 21: 3, 32: 4, 41: 5}
    last_position = (0, 0)  # (receive stamp us, time_boot_ms) of the latest GLOBAL_POSITION_INT
    for start, end in tlog_frames(data):
        stamp = struct.unpack(">Q", data[start : start + 8])[0]
        chunks.append(data[start:end])
        msg = parser.parse_char(data[start + 8 : end])
        if msg is None:
            continue
        if msg.get_type() == "GLOBAL_POSITION_INT":
            last_position = (stamp, msg.time_boot_ms)
        if not uploaded and msg.get_type() == "HEARTBEAT" and stamp / 1e6 > 1797501730.0:
            uploaded = True
            frames = [mavlink.MAVLink_mission_count_message(1, 1, len(mission), 0).pack(gcs)]
            frames += [it.to_mavlink(1, 1).pack(gcs) for it in mission]
            chunks += [struct.pack(">Q", stamp + 1000 * (k + 1)) + f for k, f in enumerate(frames)]
        if msg.get_type() == "STATUSTEXT" and str(msg.text).endswith("Scripting"):
            seq = int(str(msg.text).split()[1])
            t = stamp + int(script_delay_s * 1e6)
            text = mavlink.MAVLink_statustext_message(6, f"WSN wake sensor {sensors[seq]} for 51 s (plan 0 s)".encode()).pack(vehicle)
            chunks.append(struct.pack(">Q", t) + text)
            # stamped by the vehicle with its boot clock: the latest position's, moved on
            boot_ms = last_position[1] + (t - last_position[0]) // 1000
            value = mavlink.MAVLink_named_value_float_message(boot_ms, b"WSN_WAKE", float(sensors[seq])).pack(vehicle)
            chunks.append(struct.pack(">Q", t + 100) + value)
    out.write_bytes(b"".join(chunks))
    return out
