"""`python -m sitl_mock` (the flying mock copter) over real UDP on loopback (a free port the vehicle binds):
refusals said in STATUSTEXT, modes in HEARTBEAT, options checked."""

from __future__ import annotations

import re
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link
from sitl_mock.__main__ import main
from sitl_mock.log import read_flight_log

#: Port 0: each vehicle these tests start binds a free port of the OS's choosing.
FREE = "udpin:127.0.0.1:0"


def listening_port(line: bytes) -> int:
    """The port on a vehicle's readiness line, `... listening on udpin:HOST:PORT`."""
    match = re.search(rb"listening on udpin:[^\s:]+:(\d+)", line)
    assert match is not None, line
    return int(match.group(1))


@pytest.fixture
def vehicle(tmp_path: Path) -> Iterator[tuple[Link, Path]]:
    log = tmp_path / "flight.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_mock", "--sysid", "3", "--speedup", "20", "--log", str(log)],
        stderr=subprocess.PIPE,
    )
    assert proc.stderr is not None
    link = Link(f"udpout:127.0.0.1:{listening_port(proc.stderr.readline())}")
    try:
        yield link, log
    finally:
        link.close()
        proc.terminate()
        proc.wait(timeout=5)
        proc.stderr.close()


def exchange(link: Link, msg, until, timeout_s: float = 3.0) -> list:
    """Send msg (re-sending our heartbeat so the vehicle knows us), collect until until(seen)."""
    link.heartbeat()
    link.send(msg)
    seen: list = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not until(seen):
        select.select([link.fileno()], [], [], 0.05)
        seen += link.receive()
    return seen


def acked(cmd: int):
    return lambda seen: any(m.get_type() == "COMMAND_ACK" and m.command == cmd for m in seen)


def test_refusals_over_udp_say_why_and_modes_show_in_the_heartbeat(vehicle) -> None:
    link, log = vehicle
    arm = mavlink.MAVLink_command_long_message(3, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    seen = exchange(link, arm, acked(mavlink.MAV_CMD_COMPONENT_ARM_DISARM))
    (ack,) = [m for m in seen if m.get_type() == "COMMAND_ACK"]
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert "PreArm: no mission loaded" in [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    start = mavlink.MAVLink_command_long_message(3, 1, mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    seen = exchange(link, start, acked(mavlink.MAV_CMD_MISSION_START))
    assert [m.result for m in seen if m.get_type() == "COMMAND_ACK"] == [mavlink.MAV_RESULT_FAILED]
    assert any("disarmed" in m.text for m in seen if m.get_type() == "STATUSTEXT")
    # until a GUIDED heartbeat and a position after it: on a loaded machine the heartbeat can
    # come first and alone
    def guided_then_position(s: list) -> bool:
        kinds = [(m.get_type(), getattr(m, "custom_mode", None)) for m in s]
        first = next((i for i, k in enumerate(kinds) if k == ("HEARTBEAT", 4)), None)
        return first is not None and any(k[0] == "GLOBAL_POSITION_INT" for k in kinds[first:])

    seen = exchange(link, mavlink.MAVLink_set_mode_message(3, 1, mavlink.COPTER_MODE_GUIDED), guided_then_position)
    hb = [m for m in seen if m.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == mavlink.COPTER_MODE_GUIDED and hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    positions = [m for m in seen if m.get_type() == "GLOBAL_POSITION_INT"]
    assert positions and positions[-1].lat == -353632610 and positions[-1].relative_alt == 0
    # the flight log has the mode change with its simulated time
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and not read_flight_log(log).events_of("mode"):
        time.sleep(0.05)
    (mode,) = read_flight_log(log).events_of("mode")
    assert mode.detail == "GUIDED" and mode.t_s > 0


def test_version(capsys) -> None:
    import importlib.metadata

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"sitl-mock {importlib.metadata.version('wsn-mission')}"


def test_bad_options_are_exit_status_2(capsys) -> None:
    assert main(["--speedup", "0"]) == 2
    assert main(["--home", "91,0,0"]) == 2
    assert main(["--listen", FREE, "--propulsion", "warp=9"]) == 2
    assert "warp=9" in capsys.readouterr().err


def test_an_unbounded_acceleration_flies_and_logs_as_null(tmp_path: Path) -> None:
    # The replay flies a plan without an acceleration limit with --accel-mps2 inf; the log header
    # (strict JSON, no Infinity) says null. NaN is no bound at all: refused.
    from sitl_mock.copter import build_parser, copter_from_args

    log = tmp_path / "flight.jsonl"
    args = build_parser().parse_args(["--listen", FREE, "--accel-mps2", "inf", "--log", str(log)])
    copter = copter_from_args(args)
    try:
        assert copter.autopilot.flight.params.accel_mps2 == float("inf")
    finally:
        copter.close()
    assert read_flight_log(log).params["accel_mps2"] is None
    assert main(["--listen", FREE, "--accel-mps2", "nan"]) == 2


def test_leg_model_option() -> None:
    # The default stays the bounded-acceleration model; arducopter takes --accel-mps2 as its
    # WPNAV_ACCEL and needs a finite one.
    from sitl_mock.arducopter import ArduCopterLegModel
    from sitl_mock.copter import build_parser, copter_from_args
    from sitl_mock.flight import AsWrittenLegModel

    for argv, kind in (([], AsWrittenLegModel), (["--leg-model", "arducopter", "--accel-mps2", "4"], ArduCopterLegModel)):
        copter = copter_from_args(build_parser().parse_args(["--listen", FREE, *argv]))
        try:
            inner = copter.autopilot.flight.leg_model.inner  # type: ignore[attr-defined]
            assert isinstance(inner, kind)
            if kind is ArduCopterLegModel:
                assert inner.accel_mps2 == 4.0
        finally:
            copter.close()
    assert main(["--listen", FREE, "--leg-model", "arducopter", "--accel-mps2", "inf"]) == 2
    assert main(["--leg-model", "bogus"]) == 2
