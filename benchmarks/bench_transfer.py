"""Mission transfer timing on loopback.

Part A, the same upload by three GCSs to the same vehicle, in the same run: ours (`gcs upload
--no-verify`), MAVProxy (`wp load`) and MAVSDK (`MissionRaw.upload_mission`). Each GCS runs in
its own process; the vehicle (sitl_mock.vehicle.Vehicle) runs in a thread of this process and
times every upload itself, from the first MISSION_COUNT to the MISSION_ACK ACCEPTED it sends, so
all three are measured with one yardstick and without their start-up or connection times.

Part B, our GCS in this process against sitl-mock processes, timed by the GCS (from the
vehicle's heartbeat to success): 100 and 1000 items with and without readback; 1000 items with
readback under 10% and 30% injected loss each way (the vehicle's --loss applies to its sends and
its receives); four vehicles at once against one. With --spec, also the spec's fixed 1500 ms
timing under 10% loss (100 items), to show what adaptive timing buys.

Figures are medians of --repeat runs. The machine has 2 cores and other work may be running:
compare numbers of the same run, not across runs.

Run: python benchmarks/bench_transfer.py [--repeat 3] [--spec] [--skip-mavproxy] [--skip-mavsdk] [--skip-loss]
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

from gcs.transfer import Job, TransferOptions, run_jobs
from mission.export.waypoints import write_waypoints
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MAV_FRAME_MISSION, MissionItem, deg_to_e7
from mission.protocol import SPEC_CONFIG
from sitl_mock.vehicle import GCS_SILENT_TIMEOUT_S, Vehicle, VehicleConfig

HOME_LAT, HOME_LON = -35.363261, 149.165230


def mission(n: int) -> list[MissionItem]:
    items = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=deg_to_e7(HOME_LAT), y=deg_to_e7(HOME_LON), z=584.0)]
    for seq in range(1, n):
        if seq == 1:
            items.append(MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=100.0))
        elif seq == n - 1:
            items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_LAND, x=deg_to_e7(HOME_LAT), y=deg_to_e7(HOME_LON)))
        elif seq % 10 == 0:
            items.append(MissionItem(seq=seq, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=9.5))
        else:
            items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(HOME_LAT + seq * 1e-5), y=deg_to_e7(HOME_LON + (seq % 13) * 1e-5), z=100.0))
    return items


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ------------------------------------------------------------------------------------------
# Part A: three GCSs, one vehicle that times them


class TimedVehicle(Vehicle):
    """Records, per accepted upload, the time from its first MISSION_COUNT to the ACK."""

    def __init__(self, config: VehicleConfig) -> None:
        super().__init__(config)
        self.count_s: float | None = None
        self.uploads: list[tuple[float, int]] = []  # (seconds, items)
        receive = self.mission.receive

        def timed_receive(msg: Any, now_s: float) -> list[Any]:
            if msg.get_type() == "MISSION_COUNT" and msg.count > 0 and self.count_s is None:
                self.count_s = now_s
            return receive(msg, now_s)

        self.mission.receive = timed_receive  # type: ignore[method-assign]

    def mission_changed(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        if items and self.count_s is not None:
            self.uploads.append((now_s - self.count_s, len(items)))
        self.count_s = None

    def wait_upload(self, before: int, timeout_s: float) -> float:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if len(self.uploads) > before:
                return self.uploads[before][0]
            time.sleep(0.01)
        raise TimeoutError("no upload accepted in time")


@contextmanager
def timed_vehicle() -> Iterator[tuple[TimedVehicle, int]]:
    port = free_port()
    vehicle = TimedVehicle(VehicleConfig(listen=f"udpin:127.0.0.1:{port}"))
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    try:
        yield vehicle, port
    finally:
        vehicle.stop()
        thread.join(5)
        vehicle.close()


_MAVSDK_GCS = r"""
import sys, time
from mavsdk import Mavsdk, Configuration, ComponentType, ConnectionResult
from mavsdk.plugins.mission_raw import MissionRaw, MissionItem
from mission.export.waypoints import read_waypoints
items = read_waypoints(sys.argv[2])
sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
assert sdk.add_any_connection("udpout://127.0.0.1:" + sys.argv[1]) == ConnectionResult.SUCCESS
raw = MissionRaw(sdk.first_autopilot(10.0))
raw_items = [MissionItem(seq=i.seq, frame=i.frame, command=i.command, current=int(i.seq == 0), autocontinue=i.autocontinue,
             param1=i.param1, param2=i.param2, param3=i.param3, param4=i.param4, x=i.x, y=i.y, z=i.z, mission_type=0) for i in items]
for _ in range(int(sys.argv[3])):
    raw.upload_mission(raw_items)
    time.sleep(0.2)
sdk.destroy()
"""


def part_a(tmp: Path, n: int, repeat: int, *, mavproxy: bool, mavsdk: bool) -> dict[str, list[float]]:
    """Each GCS gets a fresh vehicle of the same configuration and one untimed warm-up upload."""
    src = tmp / f"a{n}.waypoints"
    write_waypoints(src, mission(n))
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    times: dict[str, list[float]] = {}
    with timed_vehicle() as (vehicle, port):
        ours = times.setdefault("ours (gcs upload)", [])
        for i in range(repeat + 1):
            # every `gcs upload` is a new process on a new port: let the vehicle forget the last
            # one (GCS_SILENT_TIMEOUT_S), so it sends to one GCS, as for MAVSDK and MAVProxy
            time.sleep(GCS_SILENT_TIMEOUT_S + 0.3 if i else 0.0)
            before = len(vehicle.uploads)
            subprocess.run([sys.executable, "-m", "gcs.cli", "upload", str(src), "--connect", f"udpout:127.0.0.1:{port}", "--no-verify", "-q"], check=True, env=env, stdout=subprocess.DEVNULL, timeout=120)
            seconds = vehicle.wait_upload(before, 10)
            if i:  # the first is the warm-up
                ours.append(seconds)
    if mavsdk:
        with timed_vehicle() as (vehicle, port):
            subprocess.run([sys.executable, "-c", _MAVSDK_GCS, str(port), str(src), str(repeat + 1)], check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)
            times["MAVSDK (MissionRaw.upload_mission)"] = [t for t, _ in vehicle.uploads[1:]]
    with timed_vehicle() as (vehicle, port):
        exe = shutil.which("mavproxy.py")
        if mavproxy and exe:
            state = tmp / "mavproxy"
            state.mkdir(exist_ok=True)
            proc = subprocess.Popen(
                [exe, f"--master=udpout:127.0.0.1:{port}", "--target-system=1", "--target-component=1", f"--state-basedir={state}", "--default-modules=wp"],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True, cwd=state, env=env,
            )
            try:
                assert proc.stdin is not None
                time.sleep(3.0)  # MAVProxy's start and link set-up
                mp = times.setdefault("MAVProxy (wp load)", [])
                for i in range(repeat + 1):
                    before = len(vehicle.uploads)
                    proc.stdin.write(f"wp load {src}\n")
                    proc.stdin.flush()
                    seconds = vehicle.wait_upload(before, 60)
                    if i:  # the first is the warm-up
                        mp.append(seconds)
                    time.sleep(0.3)
            finally:
                proc.terminate()
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                if proc.stdin is not None:
                    proc.stdin.close()
    return times


# ------------------------------------------------------------------------------------------
# Part B: our GCS against sitl-mock processes


_PIDS: dict[str, int] = {}  # URL -> pid of the sitl-mock process behind it


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/PID/stat utime, stime)."""
    with open(f"/proc/{pid}/stat") as f:
        ticks = f.read().rpartition(")")[2].split()
    return (int(ticks[11]) + int(ticks[12])) / os.sysconf("SC_CLK_TCK")


@contextmanager
def mock_processes(count: int, extra: list[str]) -> Iterator[list[str]]:
    urls, procs = [], []
    try:
        for i in range(count):
            port = free_port()
            proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--listen", f"udpin:127.0.0.1:{port}", "--sysid", str(i + 1), *extra], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
            assert proc.stderr is not None
            proc.stderr.readline()  # "listening": ready
            procs.append(proc)
            urls.append(f"udpout:127.0.0.1:{port}")
            _PIDS[urls[-1]] = proc.pid
        yield urls
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(5)
            if proc.stderr is not None:
                proc.stderr.close()


#: CPU seconds per run of the last timed_runs: (this GCS, each vehicle)
LAST_CPU: tuple[float, list[float]] = (0.0, [])


def timed_runs(urls: list[str], n: int, *, verify: bool, repeat: int, options: TransferOptions = TransferOptions()) -> tuple[list[float], list[int]]:
    """Wall time of uploading to every URL at once (the slowest vehicle), per repeat; retries.
    One untimed warm-up run first; CPU seconds per run of each side land in LAST_CPU."""
    global LAST_CPU
    items = tuple(mission(n))
    walls, retries = [], []
    run_jobs([Job(label=f"uav{i + 1}", url=u, operation="upload", items=items, verify=verify) for i, u in enumerate(urls)], options)
    gcs0, vehicles0 = time.process_time(), [cpu_s(_PIDS[u]) for u in urls]
    for _ in range(repeat):
        outcomes = run_jobs([Job(label=f"uav{i + 1}", url=u, operation="upload", items=items, verify=verify) for i, u in enumerate(urls)], options)
        for o in outcomes:
            if o.error is not None:
                raise SystemExit(f"benchmark upload failed: {o.error}")
        walls.append(max(o.transfer_s for o in outcomes))
        retries.append(sum(o.retries for o in outcomes))
    LAST_CPU = ((time.process_time() - gcs0) / repeat, [(cpu_s(_PIDS[u]) - c) / repeat for u, c in zip(urls, vehicles0)])
    return walls, retries


def fmt(values: list[float]) -> str:
    med = statistics.median(values)
    return f"{med:7.3f} s (median of {len(values)}; min {min(values):.3f}, max {max(values):.3f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--spec", action="store_true", help="also the spec's fixed timing under 10%% loss (slow)")
    ap.add_argument("--skip-mavproxy", action="store_true")
    ap.add_argument("--skip-mavsdk", action="store_true")
    ap.add_argument("--skip-loss", action="store_true", help="skip the 10%%/30%% loss runs")
    args = ap.parse_args()
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at start")
    with tempfile.TemporaryDirectory(prefix="bench-transfer-") as tmp_name:
        tmp = Path(tmp_name)
        print("\nA. The same upload by three GCSs to one vehicle, timed by the vehicle (MISSION_COUNT -> ACK)")
        for n in (100, 1000):
            times = part_a(tmp, n, args.repeat, mavproxy=not args.skip_mavproxy, mavsdk=not args.skip_mavsdk)
            for name, values in times.items():
                print(f"  {n:5d} items  {name:36s} {fmt(values)}")
            print(f"  load average {os.getloadavg()[0]:.2f}")

        print("\nB. Our GCS against sitl-mock processes, timed by the GCS (heartbeat -> success)")
        with mock_processes(1, []) as urls:
            for n in (100, 1000):
                for verify in (False, True):
                    walls, _ = timed_runs(urls, n, verify=verify, repeat=args.repeat)
                    print(f"  {n:5d} items  {'with readback' if verify else 'upload only':14s} {fmt(walls)}")
        for loss in () if args.skip_loss else (0.1, 0.3):
            with mock_processes(1, ["--loss", str(loss), "--seed", "5"]) as urls:
                walls, retries = timed_runs(urls, 1000, verify=True, repeat=args.repeat)
                print(f"  1000 items  readback, {loss:.0%} loss each way   {fmt(walls)}, re-sends {statistics.median(retries):.0f}")
        if args.spec:
            with mock_processes(1, ["--loss", "0.1", "--seed", "5"]) as urls:
                walls, retries = timed_runs(urls, 100, verify=True, repeat=1, options=TransferOptions(config=SPEC_CONFIG))
                print(f"   100 items  readback, 10% loss, spec timing (fixed 1500 ms, one request at a time)  {fmt(walls)}, re-sends {retries[0]}")
        with ExitStack() as stack:
            urls4 = stack.enter_context(mock_processes(4, []))
            for verify in (False, True):
                one, _ = timed_runs(urls4[:1], 1000, verify=verify, repeat=args.repeat)
                four, _ = timed_runs(urls4, 1000, verify=verify, repeat=args.repeat)
                ratio = statistics.median(four) / statistics.median(one)
                label = "with readback" if verify else "upload only"
                cpu_four = LAST_CPU
                print(f"  1000 items  {label:14s} one vehicle  {fmt(one)}")
                print(f"  1000 items  {label:14s} four at once {fmt(four)}  ratio {ratio:.2f}")
                print(f"      CPU s per run, four at once: GCS {cpu_four[0]:.3f}, vehicles {' '.join(f'{c:.3f}' for c in cpu_four[1])}; load {os.getloadavg()[0]:.2f}")
    load = os.getloadavg()
    print(f"\nload average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")


if __name__ == "__main__":
    main()
