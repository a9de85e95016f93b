"""Which missions `gcs upload DIR` sends where (every mission needs a URL unless --only leaves it
out), and connection strings whose fault is named: a port out of range, a host that does not
resolve. Vehicles are sitl-mock in a thread on 127.0.0.1, as in test_transfer."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from test_transfer import mission, vehicle_running, wire

from gcs.cli import main
from mission.export.waypoints import read_waypoints, write_waypoints

pytestmark = pytest.mark.timeout(60)

#: Nothing listens here, and nothing is sent when the command refuses before connecting.
NOWHERE = "udpout:127.0.0.1:9"


@pytest.fixture()
def three(tmp_path: Path) -> Path:
    """A folder with three missions, as `gcs plan` writes for the paper scenario."""
    for i in (1, 2, 3):
        write_waypoints(tmp_path / f"uav{i}.waypoints", mission(10 + i, shift=100 * i))
    return tmp_path


def one_error(capsys: pytest.CaptureFixture[str]) -> str:
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in cap.err, cap.err
    assert cap.out == ""  # refused: no vehicle was reported on
    return lines[0]


def test_fewer_urls_than_missions_names_the_ones_left_out(three: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["upload", str(three), "--connect", NOWHERE]) == 2
    err = one_error(capsys)
    assert err.startswith("gcs upload: error: ") and "3 missions but 1 --connect" in err
    assert "uav2, uav3 would not be uploaded" in err and "--only uav1" in err
    assert main(["upload", str(three), "--connect", NOWHERE, "--connect", NOWHERE]) == 2
    assert "uav3 would not be uploaded" in one_error(capsys)


def test_only_uploads_the_missions_named_in_their_order(three: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with vehicle_running(sysid=1) as (va, ua), vehicle_running(sysid=2) as (vb, ub):
        assert main(["upload", str(three), "--only", "uav3,uav2", "--connect", ua, "--connect", ub]) == 0
        out = capsys.readouterr().out.splitlines()
        assert list(va.mission.mission()) == wire(read_waypoints(three / "uav3.waypoints"))
        assert list(vb.mission.mission()) == wire(read_waypoints(three / "uav2.waypoints"))
    assert [line.split(": ")[0] for line in out] == [f"uav3 {ua}", f"uav2 {ub}"]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--only", "uav1,uav2"], "--only names 2 mission(s) (uav1, uav2) but 1 --connect given"),
        (["--only", "uav4"], "--only uav4: no "),
        (["--only", "drone1"], "argument --only: 'drone1' is not a mission: expected uav<N>"),
        (["--only", "uav1,uav1"], "names a mission twice"),
    ],
)
def test_bad_only_is_refused_before_connecting(three: Path, capsys: pytest.CaptureFixture[str], argv: list[str], words: str) -> None:
    assert main(["upload", str(three), "--connect", NOWHERE, *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err


def test_only_is_for_a_directory(three: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["upload", str(three / "uav1.waypoints"), "--only", "uav1", "--connect", NOWHERE]) == 2
    assert "--only chooses among a directory's missions" in one_error(capsys)


@pytest.mark.parametrize("command", ["download", "upload"])
def test_a_port_out_of_range_is_named_as_such(three: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str) -> None:
    where = ["-o", str(tmp_path / "d.waypoints")] if command == "download" else [str(three / "uav1.waypoints")]
    assert main([command, *where, "--connect", "udpout:127.0.0.1:99999"]) == 2
    err = one_error(capsys)
    assert err == f"gcs {command}: error: udpout:127.0.0.1:99999: port 99999 is out of range (1-65535)"
    assert main([command, *where, "--connect", "udpout:127.0.0.1:0"]) == 2
    assert "port 0 is out of range (1-65535)" in one_error(capsys)


@pytest.mark.parametrize("url", ["udpout:nosuchhost.invalid:14550", "tcp:nosuchhost.invalid:5760", "udpin:nosuchhost.invalid:14550"])
def test_an_unknown_host_is_named_at_connect_time(tmp_path: Path, capsys: pytest.CaptureFixture[str], url: str) -> None:
    t0 = time.monotonic()
    # a heartbeat timeout far longer than the test: the fault must be found before waiting for one
    assert main(["download", "--connect", url, "-o", str(tmp_path / "d.waypoints"), "--heartbeat-timeout", "30"]) == 2
    assert time.monotonic() - t0 < 10.0
    err = one_error(capsys)
    assert err.startswith(f"gcs download: error: {url}: unknown host 'nosuchhost.invalid'") and "heartbeat" not in err
    assert not (tmp_path / "d.waypoints").exists()
