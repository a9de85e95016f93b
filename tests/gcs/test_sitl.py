"""gcs.sitl: ArduCopter SITL started on ports only the OS chooses, and stopped whatever happens.

Without a SITL binary the launcher runs fake ones (Python scripts that heartbeat, hang or exit,
as SITL would); with ARDUCOPTER_SITL and ARDUCOPTER_DEFAULTS set, the real one: two fleets at
once that never hear each other, nothing listening on TCP, no process left after an error or
the death of its parent."""

from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from gcs.link import Link
from gcs.sitl import ArduCopterSitl
from mission.errors import LinkError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sitl_support import SITL_HOME, requires_sitl, sitl_paths, start_sitl  # noqa: E402

pytestmark = pytest.mark.timeout(60)

#: A stand-in for arducopter: records its argv and working folder, then heartbeats BOOT for a
#: while and STANDBY after, over the --serial0 udpclient link, as ArduCopter does.
FAKE_HEARTBEATS = """
import os, socket, sys, time
from pymavlink.dialects.v20 import ardupilotmega as m
args = sys.argv[1:]
with open(os.environ["FAKE_SITL_RECORD"], "a") as f:
    f.write(repr((args, os.getcwd(), os.getpid())) + "\\n")
kind, host, port = args[args.index("--serial0") + 1].split(":")
mav = m.MAVLink(None, srcSystem=int(args[args.index("--sysid") + 1]), srcComponent=1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.connect((host, int(port)))
for i in range(1200):
    status = m.MAV_STATE_BOOT if i < 4 else m.MAV_STATE_STANDBY
    try:
        s.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, status, 3).pack(mav))
    except ConnectionRefusedError:
        pass
    time.sleep(0.05)
"""
#: Hangs without a heartbeat, with a child of its own (both must go on close).
FAKE_SILENT = """
import os, subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
with open(os.environ["FAKE_SITL_RECORD"], "a") as f:
    f.write(repr((os.getpid(), child.pid)) + "\\n")
time.sleep(60)
"""
#: Exits at once with SITL's kind of message.
FAKE_EXITS = """
print("Failed to parse home string (x).  Should be LAT,LON,ALT,HDG e.g. 37.4003371,-122.0800351,0,353")
raise SystemExit(1)
"""


def fake_binary(tmp_path: Path, body: str, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path, Path]:
    """(binary, defaults, record file) for a fake SITL running `body`."""
    exe = tmp_path / "arducopter"
    exe.write_text(f"#!{sys.executable}\n" + textwrap.dedent(body))
    exe.chmod(0o755)
    parm = tmp_path / "copter.parm"
    parm.write_text("FRAME_CLASS 1\n")
    record = tmp_path / "record.txt"
    monkeypatch.setenv("FAKE_SITL_RECORD", str(record))
    return exe, parm, record


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purpose (its parent has not reaped it yet)
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def wait_gone(pids: list[int], timeout_s: float) -> list[int]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and any(alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if alive(p)]


def sockets_of(pid: int) -> dict[str, set[int]]:
    """The local ports of a process's sockets from /proc: 'tcp-listen', 'udp' (bound)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out: dict[str, set[int]] = {"tcp-listen": set(), "udp": set()}
    for table, key in (("tcp", "tcp-listen"), ("tcp6", "tcp-listen"), ("udp", "udp"), ("udp6", "udp")):
        path = Path(f"/proc/net/{table}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            cols = line.split()
            if cols[9] in inodes and (key == "udp" or cols[3] == "0A"):  # 0A: LISTEN
                out[key].add(int(cols[1].rsplit(":", 1)[1], 16))
    return out


# --- without SITL ---------------------------------------------------------------------------


def test_every_port_is_the_oss_choice_and_each_instance_has_its_own_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    exe, parm, record = fake_binary(tmp_path, FAKE_HEARTBEATS, monkeypatch)
    extra = tmp_path / "extra.parm"
    extra.write_text("SIM_WIND_SPD 0\n")
    with ArduCopterSitl.start(exe, [parm, extra], homes=[SITL_HOME, (-35.0, 149.0, 10.0)], sysids=[7, 9], speedup=3, recorder=True) as fleet:
        first, second = fleet.instances
        assert (first.sysid, second.sysid) == (7, 9) and first.url != second.url
        assert len({first.url, second.url, first.recorder_url, second.recorder_url}) == 4
        runs = [eval(line) for line in record.read_text().splitlines()]  # noqa: S307 (our own record)
        assert sorted(Path(cwd) for _, cwd, _ in runs) == sorted([first.workdir, second.workdir])
        args = dict(zip(runs[0][0][::2], runs[0][0][1::2]))
        inst = first if Path(runs[0][1]) == first.workdir else second
        port = inst.url.rsplit(":", 1)[1]
        assert args["--serial0"] == f"udpclient:127.0.0.1:{port}"
        assert args["--serial1"] == f"udpclient:127.0.0.1:{inst.recorder_url.rsplit(':', 1)[1]}"  # type: ignore[union-attr]
        assert args["--serial2"] == "none"
        assert all(args[k] == "0" for k in ("--rc-in-port", "--sim-port-in", "--sim-port-out", "--irlock-port"))
        assert "-I" not in runs[0][0] and "--instance" not in runs[0][0]
        assert args["--model"] == "+" and args["--speedup"] == "3" and args["--defaults"] == f"{parm},{extra}"
        # SITL truncates --home; half a unit away from zero makes it the rounded value
        assert args["--home"] in ("-35.363261050,149.165230050,584.005,0", "-35.000000050,149.000000050,10.005,0")
        # the URL opens a Link on the socket the fleet holds: nobody else can bind the port
        link = Link(first.url)
        try:
            end = time.monotonic() + 5
            while time.monotonic() < end and not any(m.get_type() == "HEARTBEAT" for m in link.receive()):
                time.sleep(0.02)
        finally:
            link.close()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rival:
            rival.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink's udpin
            with pytest.raises(OSError) as exc:
                rival.bind(("127.0.0.1", int(port)))
            assert exc.value.errno == errno.EADDRINUSE
        pids = [first.pid, second.pid]
    assert wait_gone(pids, 1.0) == []
    assert not first.workdir.exists() and not second.workdir.exists()


def test_a_sitl_that_never_heartbeats_times_out_and_leaves_no_process(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    exe, parm, record = fake_binary(tmp_path, FAKE_SILENT, monkeypatch)
    with pytest.raises(LinkError, match=r"ArduCopter SITL instance 1 not ready within 1 s \(no heartbeat on udpin:127\.0\.0\.1:\d+\); see .*sitl\.log"):
        ArduCopterSitl.start(exe, parm, homes=[SITL_HOME], ready_timeout_s=1.0, workdir=tmp_path)
    pid, child = eval(record.read_text())  # noqa: S307 (our own record)
    assert wait_gone([pid, child], 5.0) == []  # the whole process group, not only SITL


def test_a_sitl_that_exits_is_reported_with_its_last_words(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    exe, parm, _ = fake_binary(tmp_path, FAKE_EXITS, monkeypatch)
    with pytest.raises(LinkError, match=r"instance 1 exited with status 1 before it was ready: Failed to parse home string"):
        ArduCopterSitl.start(exe, parm, homes=[SITL_HOME])


def test_bad_arguments_are_one_line_naming_the_field(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    exe, parm, _ = fake_binary(tmp_path, FAKE_EXITS, monkeypatch)
    cases = [
        ((tmp_path / "nope", parm), {"homes": [SITL_HOME]}, "ArduCopter SITL binary .*nope' is not a file"),
        ((parm, parm), {"homes": [SITL_HOME]}, "is not executable"),
        ((exe, tmp_path / "none.parm"), {"homes": [SITL_HOME]}, "defaults file .*none.parm' is not a file"),
        ((exe, parm), {"homes": []}, "homes: give one home per instance"),
        ((exe, parm), {"homes": [(91.0, 0.0, 0.0)]}, r"homes\[0\]: .* is not a location"),
        ((exe, parm), {"homes": [(1.0, 2.0)]}, r"homes\[0\]: expected \(lat_deg, lon_deg, alt_m\[, heading_deg\]\)"),
        ((exe, parm), {"homes": [SITL_HOME], "speedup": 0.0}, "speedup: expected a number > 0"),
        ((exe, parm), {"homes": [SITL_HOME, SITL_HOME], "sysids": [1]}, "sysids: 1 given for 2 homes"),
        ((exe, parm), {"homes": [SITL_HOME, SITL_HOME], "sysids": [3, 3]}, "sysids: .* distinct whole numbers in 1..255"),
        ((exe, parm), {"homes": [SITL_HOME], "workdir": tmp_path / "missing"}, "workdir .* is not a directory"),
    ]
    for args, kwargs, message in cases:
        with pytest.raises(LinkError, match=message):
            ArduCopterSitl.start(*args, **kwargs)  # type: ignore[arg-type]


# --- with ArduCopter SITL -------------------------------------------------------------------


@requires_sitl
def test_two_fleets_at_once_never_collide_and_nothing_listens_on_tcp() -> None:
    fleets: dict[str, ArduCopterSitl] = {}
    errors: list[BaseException] = []

    def launch(name: str, sysids: list[int]) -> None:
        try:
            fleets[name] = start_sitl([SITL_HOME, SITL_HOME], sysids=sysids)
        except BaseException as exc:  # noqa: BLE001 (re-raised below)
            errors.append(exc)

    threads = [threading.Thread(target=launch, args=("a", [1, 2])), threading.Thread(target=launch, args=("b", [3, 4]))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    try:
        assert not errors, errors
        instances = [inst for fleet in fleets.values() for inst in fleet.instances]
        assert len({inst.url for inst in instances}) == 4
        legacy = {port + 10 * n for n in range(4) for port in (5760, 5762, 5763, 5501, 5503, 9002, 9003, 9005)}
        for inst in instances:
            ports = sockets_of(inst.pid)
            assert ports["tcp-listen"] == set(), f"instance on {inst.url} listens on TCP {ports['tcp-listen']}"
            assert not ports["udp"] & legacy
            # its link carries its own heartbeats only: no instance hears another's
            link = Link(inst.url)
            try:
                heard: list[int] = []
                end = time.monotonic() + 5
                while time.monotonic() < end and len(heard) < 3:  # ArduPilot beats at 1 Hz of simulated time
                    heard += [m.get_srcSystem() for m in link.receive() if m.get_type() == "HEARTBEAT"]
                    time.sleep(0.02)
            finally:
                link.close()
            assert len(heard) >= 3 and set(heard) == {inst.sysid}
    finally:
        pids = [inst.pid for fleet in fleets.values() for inst in fleet.instances]
        for fleet in fleets.values():
            fleet.close()
    assert wait_gone(pids, 1.0) == []


@requires_sitl
def test_an_error_inside_the_with_block_stops_every_instance() -> None:
    pids: list[int] = []
    with pytest.raises(RuntimeError, match="a failing test"):
        with start_sitl() as fleet:
            pids = [inst.pid for inst in fleet.instances]
            workdir = fleet.instances[0].workdir
            raise RuntimeError("a failing test")
    assert pids and wait_gone(pids, 1.0) == [] and not workdir.exists()


@requires_sitl
def test_sitl_dies_with_its_parent(tmp_path: Path) -> None:
    paths = sitl_paths()
    assert paths is not None
    script = textwrap.dedent(
        f"""
        import time
        from gcs.sitl import ArduCopterSitl
        fleet = ArduCopterSitl.start({str(paths[0])!r}, {str(paths[1])!r}, homes=[{SITL_HOME!r}], speedup=10, workdir={str(tmp_path)!r})
        print(fleet.instances[0].pid, flush=True)
        time.sleep(60)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        pid = int(parent.stdout.readline())
        assert alive(pid)
    finally:
        parent.send_signal(signal.SIGKILL)  # no cleanup of ours runs: ArduPilot's own check must
        parent.wait()
        if parent.stdout is not None:
            parent.stdout.close()
    assert wait_gone([pid], 10.0) == []
