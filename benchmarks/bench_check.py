"""`gcs check` timing on the fleet flight of tests/data/ardupilot-sitl (three ArduCopter SITL
vehicles, about 6 minutes of telemetry each, 4.6 of them flying), and on tlogs twice as long.

For each kind of log: the wall time of reading every UAV's record, of the checks, and of the
whole `gcs check` run in this process (the interpreter's start and imports not included; `time
gcs check ...` adds about 1 s of those). The long tlogs are each fleet tlog followed by itself
again (the copy's receive times and vehicle clock moved on by the log's length, so it reads as
one session with a second flight): what a GCS records over twice the time.

Run: python benchmarks/bench_check.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import struct
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.checks import PlanFrame, flown_from_record, validate
from gcs.commands.check import check_records, load_records
from gcs.records import read_record
from mission.plan import Plan

FLEET = Path(__file__).resolve().parents[1] / "tests" / "data" / "ardupilot-sitl" / "fleet-arducopter"


def doubled_tlog(src: Path, dst: Path) -> float:
    """src followed by itself moved on in time; returns the length of one copy (s)."""
    data = src.read_bytes()
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    records = []
    k = 0
    while k + 10 <= len(data):
        n = data[k + 9]
        size = 8 + (12 + n + (13 if data[k + 10] & 1 else 0) if data[k + 8] == 0xFD else 8 + n)
        records.append((struct.unpack(">Q", data[k : k + 8])[0], data[k + 8 : k + size]))
        k += size
    span_us = records[-1][0] - records[0][0] + 1_000_000
    out = [struct.pack(">Q", t) + frame for t, frame in records]
    packer = mavlink.MAVLink(None)
    for t, frame in records:
        msg = parser.parse_char(frame)
        if msg is None:
            continue
        if hasattr(msg, "time_boot_ms"):
            msg.time_boot_ms += span_us // 1000
        packer.srcSystem, packer.srcComponent, packer.seq = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq()
        out.append(struct.pack(">Q", t + span_us) + msg.pack(packer, force_mavlink1=data[0] == 0xFE))
    dst.write_bytes(b"".join(out))
    return span_us / 1e6


def timed(fn, repeat: int) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    best, result = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t)
    return best, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each (the best is shown)")
    args = ap.parse_args()
    plan = Plan.load(FLEET / "plan.json")
    with tempfile.TemporaryDirectory(prefix="bench-check-") as tmp:
        work = Path(tmp)
        for f in FLEET.iterdir():
            if f.suffix in (".json", ".waypoints", ".csv") and not f.name.endswith(".trace.csv"):
                shutil.copy(f, work)
        long_dir = work / "long"
        long_dir.mkdir()
        lengths = [doubled_tlog(FLEET / f"uav{u.id}.tlog", long_dir / f"uav{u.id}.tlog") for u in plan.uavs]
        cases = [
            ("tlog", {u.id: FLEET / f"uav{u.id}.tlog" for u in plan.uavs}),
            ("BIN", {u.id: FLEET / f"uav{u.id}.BIN" for u in plan.uavs}),
            ("tlog x2", {u.id: long_dir / f"uav{u.id}.tlog" for u in plan.uavs}),
        ]
        print(f"fleet tlogs {min(lengths):.0f}-{max(lengths):.0f} s of telemetry each; 'tlog x2' doubles them")
        print("| logs | MB | read records (s) | checks (s) | gcs check (s) | verdict as the tlogs' |")
        print("| --- | --- | --- | --- | --- | --- |")
        frame = PlanFrame.of(plan)
        first = None
        for name, logs in cases:
            mb = sum(p.stat().st_size for p in logs.values()) / 1e6
            read_s, _ = timed(lambda: [read_record(p, uav_id=n) for n, p in logs.items()], args.repeat)
            records = [r for r, _ in load_records(work, plan, logs)]

            def checks() -> list:  # type: ignore[type-arg]
                flown = [flown_from_record(r, frame=frame, propulsion=plan.scenario.propulsion) for r in records]
                return validate(plan, flown, frame=frame)

            check_s, result = timed(checks, args.repeat)
            verdict = [(c.name, c.subject, c.passed) for c in result]  # type: ignore[attr-defined]
            first = verdict if first is None else first
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                whole_s, _ = timed(lambda: check_records(work, plan, logs, quiet=True), args.repeat)
            same = "yes" if verdict == first else "no"
            print(f"| {name} | {mb:.1f} | {read_s:.2f} | {check_s:.2f} | {whole_s:.2f} | {same} |", flush=True)


if __name__ == "__main__":
    main()
