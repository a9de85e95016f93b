"""Safe to run twice at once: a vehicle owns its UDP port, `gcs replay` takes free ports by
default, two replays of one plan side by side both pass, and a replay that could not fly still
writes its report."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from gcs.cli import main
from gcs.replay import CHECK_NAMES, ReplayConfig, ReplayError, replay
from mission.export import export_plan

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay_plans import copy_plan_dir, gentle_plan  # noqa: E402  (3 UAVs within a copter's limits)

LISTENING = re.compile(r"listening on udpin:127\.0\.0\.1:(\d+)")


@contextmanager
def mock_vehicle(*argv: str) -> Iterator[int]:
    """A `python -m sitl_mock` process; yields the port it says it bound."""
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", *argv], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        match = LISTENING.search(line)
        assert match is not None, line
        yield int(match.group(1))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        assert proc.stderr is not None
        proc.stderr.close()


def second_vehicle(port: int) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sitl_mock", "--listen", f"udpin:127.0.0.1:{port}"], capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL
    )


def test_a_vehicle_on_port_0_binds_a_free_port_and_a_second_one_there_is_refused() -> None:
    with mock_vehicle("--sysid", "2") as port:
        assert 0 < port < 65536
        bad = second_vehicle(port)
        assert bad.returncode == 2
        lines = bad.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in bad.stderr
        assert f"UDP port 127.0.0.1:{port} is already in use" in lines[0]
        # pymavlink's udpin binds with SO_REUSEADDR, which would share a port it is allowed to:
        # not ours (a plain socket here: pymavlink leaks its socket when the bind fails)
        sharer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sharer.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            with pytest.raises(OSError):
                sharer.bind(("127.0.0.1", port))
        finally:
            sharer.close()


def test_a_vehicle_refuses_a_port_a_reuseaddr_socket_holds() -> None:
    # MAVProxy and pymavlink listen with SO_REUSEADDR; a second SO_REUSEADDR socket would share
    # that port and steal datagrams. Our vehicle binds without it, so it is refused instead.
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    holder.bind(("127.0.0.1", 0))
    try:
        bad = second_vehicle(holder.getsockname()[1])
        assert bad.returncode == 2 and "already in use" in bad.stderr
    finally:
        holder.close()


def test_a_bad_listen_string_names_the_fault() -> None:
    for url, words in (("udpin:127.0.0.1:99999", "port 99999 is out of range"), ("tcp:127.0.0.1:5760", "expected udpin:HOST:PORT")):
        bad = subprocess.run([sys.executable, "-m", "sitl_mock", "--listen", url], capture_output=True, text=True, timeout=30)
        assert bad.returncode == 2 and words in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


@pytest.fixture(scope="module")
def gentle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("gentle")
    plan = gentle_plan()
    plan.save(out / "plan.json")
    export_plan(plan, out)
    return out


def test_two_replays_of_one_plan_at_once_both_pass_on_their_own_ports(gentle_dir: Path, tmp_path: Path) -> None:
    dirs = [copy_plan_dir(gentle_dir, tmp_path / f"run{k}") for k in (1, 2)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    argv = ["--speedup", "100", "--accel-mps2", "inf", "--no-plot", "-q"]
    procs = [subprocess.Popen([sys.executable, "-m", "gcs", "replay", str(d), *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for d in dirs]
    outcomes = [p.communicate(timeout=240) for p in procs]
    for p, (out, err) in zip(procs, outcomes):
        assert p.returncode == 0, err
    reports = [json.loads((d / "replay.json").read_text()) for d in dirs]
    ports = [{u["port"] for u in r["uavs"]} for r in reports]
    assert all(r["passed"] and r["flown"] for r in reports)
    assert len(ports[0]) == 3 and not ports[0] & ports[1]  # six vehicles, six ports
    assert 0 not in ports[0] | ports[1]
    # the report on stdout names the ports, as replay.json does
    for (out, _), used in zip(outcomes, ports):
        named = {int(p) for p in re.findall(r"(\d+) \(uav \d\)", out)}
        assert named == used


def test_a_pinned_port_someone_holds_is_an_error_and_the_report_says_not_flown(gentle_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = copy_plan_dir(gentle_dir, tmp_path / "run")
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1] - 10  # UAV 2's port is held
    try:
        code = main(["replay", str(out), "--base-port", str(port), "-q", "--no-plot"])
    finally:
        holder.close()
    err = capsys.readouterr().err
    assert code == 2
    assert f"uav 2: UDP port 127.0.0.1:{port + 10} is already in use" in err and "--base-port" in err
    report = json.loads((out / "replay.json").read_text())
    assert report["flown"] is False and report["passed"] is False and "already in use" in report["error"]
    assert {c["name"] for c in report["checks"]} == set(CHECK_NAMES)
    assert all(not c["pass"] and c["detail"].startswith("not flown: ") for c in report["checks"])


def test_a_flight_that_cannot_start_still_writes_replay_json(gentle_dir: Path, tmp_path: Path) -> None:
    out = copy_plan_dir(gentle_dir, tmp_path / "run")
    (out / "replay.json").write_text('{"passed": true}')  # a stale verdict must not survive
    t0 = time.monotonic()
    with pytest.raises(ReplayError, match="exited with status"):
        replay(out, ReplayConfig(vehicle_module="sitl_mock.no_such_module", plot=False))
    assert time.monotonic() - t0 < 30
    report = json.loads((out / "replay.json").read_text())
    assert report["passed"] is False and report["flown"] is False
    assert "no_such_module" in report["error"]
    assert len(report["checks"]) == len(CHECK_NAMES)
