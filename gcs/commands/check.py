"""`gcs check DIR --log uav1.tlog --log uav2.BIN ...`: check flown logs against DIR's plan.

Each log is one UAV's: a MAVLink telemetry log (.tlog), an ArduPilot DataFlash log (.BIN) or the
mock vehicle's flight log (.jsonl), told apart by their contents (`gcs.records`). Its UAV comes
from the file name uav<N>.* or from `--log N=PATH`; `--logs FOLDER` takes every uav<N>.tlog,
uav<N>.BIN and uav<N>.jsonl there (`--kind` picks one kind when it holds several). A log that
does not hold its mission is checked against DIR/uav<N>.waypoints, the mission uploaded.

Prints the table `gcs replay` prints, one line per UAV (what was read, where t = 0 is, when it
reached its landing point), and writes DIR/check.json. Exit status 0 when every check passes,
1 when one fails (named on stderr), 2 on bad input: no plan, a log that cannot be read, or one
that is not this plan's (home or launch point more than 20 m from the UAV's launch point, too
few position samples, no mission start).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from gcs.checks import Check, FlownUav, Options, PlanFrame, failed, first_within_s, flown_from_record, validate
from gcs.records import FlightRecord, read_record, uav_from_name
from mission.argtypes import number_arg
from mission.errors import PlanFileError
from mission.export.wakeup import wake_windows_in
from mission.export.waypoints import read_waypoints
from mission.fileio import write_atomic
from mission.plan import Plan

CHECK_FORMAT = "wsn-mission-check"
CHECK_VERSION = 1
#: A log whose home or mission start is farther than this from the UAV's planned launch point is
#: another place's or another plan's: GPS and the copter's position hold keep a flight of this
#: plan within a few metres of it (the fleet flight: 2 cm).
PLACE_TOLERANCE_M = 20.0
#: Fewer positions than this over the mission period leave nothing to check.
MIN_SAMPLES = 10
#: The kinds `--logs` takes, by suffix.
LOG_KINDS = ("tlog", "bin", "jsonl")

_positive = number_arg(what="a positive number", gt=0.0)
_LOG_NAME = re.compile(r"^uav(\d+)\.(tlog|bin|jsonl)$", flags=re.IGNORECASE)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="check flight logs (.tlog, DataFlash .BIN, the mock's .jsonl) against a plan's limits")
    p.add_argument("dir", metavar="DIR", help="folder with plan.json (and uav<N>.waypoints, wakeup.csv); check.json goes here")
    p.add_argument(
        "--log",
        action="append",
        default=[],
        metavar="PATH",
        help="one UAV's log, as PATH (its UAV from the name uav<N>.*) or N=PATH (repeat per UAV)",
    )
    p.add_argument("--logs", metavar="FOLDER", help="every uav<N>.tlog, uav<N>.BIN and uav<N>.jsonl in FOLDER")
    p.add_argument("--kind", choices=LOG_KINDS, metavar="KIND", help="with --logs: only uav<N>.KIND, one of tlog, bin, jsonl (for a folder holding several kinds)")
    p.add_argument("--timing-tolerance", type=_positive, default=1.0, metavar="S", help="arrival time limit at POPs and waypoints (default %(default)g s)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.dir)
    plan = Plan.load(out / "plan.json")
    logs = _log_paths(args.log, args.logs, args.kind)
    return check_records(out, plan, logs, quiet=args.quiet, options=Options(timing_tolerance_s=args.timing_tolerance))


def _log_paths(given: list[str], folder: str | None, kind: str | None) -> dict[int, Path]:
    if kind is not None and folder is None:
        raise PlanFileError("--kind picks among the files of --logs FOLDER: give --logs too")
    logs: dict[int, Path] = {}
    if folder is not None:
        where = Path(folder)
        if not where.is_dir():
            raise PlanFileError(f"--logs {where}: no such folder")
        found: dict[int, list[Path]] = {}
        for f in sorted(where.iterdir()):
            m = _LOG_NAME.match(f.name)
            if m and f.is_file() and (kind is None or m.group(2).lower() == kind):
                found.setdefault(int(m.group(1)), []).append(f)
        if not found:
            which = f"uav<N>.{kind}" if kind else "uav<N>.tlog, .BIN or .jsonl"
            raise PlanFileError(f"--logs {where}: no {which} files there")
        for n, files in found.items():
            if len(files) > 1:
                names = ", ".join(f.name for f in files)
                raise PlanFileError(f"--logs {where}: several logs for uav {n} ({names}): pick one kind with --kind, or give --log {n}=PATH")
            logs[n] = files[0]
    named: set[int] = set()
    for text in given:
        m = re.match(r"^(\d+)=(.+)$", text)
        if m:
            n, path = int(m.group(1)), Path(m.group(2))
        else:
            path = Path(text)
            guess = uav_from_name(path)
            if guess is None:
                raise PlanFileError(f"--log {text}: cannot tell which UAV it is: name it uav<N>.* or give --log N={text}")
            n = guess
        if n in named:
            raise PlanFileError(f"--log {text}: a second log for uav {n}: give one per UAV")
        named.add(n)
        logs[n] = path  # a log named beats the folder's
    if not logs:
        raise PlanFileError("no logs: give --log uav<N>.tlog (one per UAV) or --logs FOLDER")
    return logs


def load_records(out: Path, plan: Plan, logs: Mapping[int, str | Path], *, progress: bool = False) -> list[tuple[FlightRecord, str]]:
    """Each plan UAV's record (plan order) with where its mission came from; PlanFileError naming
    the log and the reason for one that cannot be read or is not this plan's."""
    ids = [u.id for u in plan.uavs]
    stray = sorted(set(logs) - set(ids))
    if stray:
        raise PlanFileError(f"{logs[stray[0]]}: uav {stray[0]} is not in the plan (its UAVs are {', '.join(map(str, ids))})")
    missing = [n for n in ids if n not in logs]
    if missing:
        raise PlanFileError(f"no log for uav {', '.join(map(str, missing))}: give --log {missing[0]}=PATH (every UAV of the plan is checked)")
    frame = PlanFrame.of(plan)
    period = plan.slots * plan.slot_s
    out_records = []
    for u in plan.uavs:
        path = Path(logs[u.id])
        if progress:
            print(f"[check] uav {u.id}: reading {path}", file=sys.stderr, flush=True)
        rec = read_record(path, uav_id=u.id)
        source = "the log"
        if not rec.mission:
            wp = out / f"uav{u.id}.waypoints"
            if not wp.exists():
                raise PlanFileError(f"{path}: the log holds no mission and {wp} does not exist (write it with `gcs export {out / 'plan.json'} -o {out}`)")
            rec = replace(rec, mission=tuple(read_waypoints(wp)))
            source = wp.name
        _same_place(path, rec, u.id, np.asarray(u.launch_m, float), frame)
        span = (rec.t_s >= 0.0) & (rec.t_s <= period)
        n = int(np.count_nonzero(span))
        if n < MIN_SAMPLES:
            raise PlanFileError(f"{path}: only {n} position samples between its mission start and t = {period:g} s: too few to check (at least {MIN_SAMPLES})")
        step = float(np.median(np.diff(rec.t_s[span])))
        if step > plan.slot_s:
            raise PlanFileError(f"{path}: a position every {step:.2f} s, sparser than the plan's {plan.slot_s:g} s slots: log positions faster (e.g. SR0_POSITION)")
        out_records.append((rec, source))
    return out_records


def _same_place(path: Path, rec: FlightRecord, uav_id: int, launch_m: np.ndarray, frame: PlanFrame) -> None:
    if rec.home_lat_deg is not None and rec.home_lon_deg is not None:
        d = float(np.linalg.norm(np.asarray(frame.to_local_m(rec.home_lat_deg, rec.home_lon_deg)) - launch_m))
        if d > PLACE_TOLERANCE_M:
            raise PlanFileError(f"{path}: its home is {d:.0f} m from uav {uav_id}'s launch point (at most {PLACE_TOLERANCE_M:g} m): not a flight of this plan")
    lat = float(np.interp(0.0, rec.t_s, rec.lat_deg))
    lon = float(np.interp(0.0, rec.t_s, rec.lon_deg))
    d = float(np.linalg.norm(np.asarray(frame.to_local_m(lat, lon)) - launch_m))
    if d > PLACE_TOLERANCE_M:
        raise PlanFileError(f"{path}: at its mission start the UAV was {d:.0f} m from uav {uav_id}'s launch point (at most {PLACE_TOLERANCE_M:g} m): not a flight of this plan")


def check_records(out: Path, plan: Plan, logs: Mapping[int, str | Path], *, quiet: bool = False, options: Options = Options()) -> int:
    """Read, check, print the table and write DIR/check.json; the exit status (0 pass, 1 fail)."""
    from gcs.replay import format_table  # one table for both commands

    out = Path(out)
    records = load_records(out, plan, logs, progress=not quiet)
    frame = PlanFrame.of(plan)
    flown = [flown_from_record(r, frame=frame, propulsion=plan.scenario.propulsion, radius_m=options.match_radius_m) for r, _ in records]
    checks = validate(plan, flown, frame=frame, windows=wake_windows_in(out, plan), options=options)
    period = plan.slots * plan.slot_s
    near = [first_within_s(f, u.positions_m[-1], options.match_radius_m) for u, f in zip(plan.uavs, flown)]
    path = write_atomic(out / "check.json", _report_json(plan, checks, records, flown, near, period))
    print(format_table(checks), end="")
    for (rec, source), f, n in zip(records, flown, near):
        print(_summary(rec, source, f, n, period, options.match_radius_m))
    print(f"wrote           {path}")
    bad = failed(checks)
    if bad:
        names = ", ".join(f"{c.name} ({c.subject})" for c in bad)
        print(f"gcs check: {len(bad)} check(s) failed: {names}", file=sys.stderr)
        return 1
    return 0


def _summary(rec: FlightRecord, mission_from: str, f: FlownUav, near_s: float | None, period_s: float, radius_m: float) -> str:
    gap = f" (the switch to AUTO {abs(rec.start_gap_s) * 1000:.1f} ms {'before' if rec.start_gap_s > 0 else 'after'})" if rec.start_gap_s is not None else ""
    end = "never at its landing point" if f.end_s is None else f"at its landing point at t = {f.end_s:.2f} s ({f.end_s - period_s:+.2f} s)"
    if near_s is not None:
        end += f", within {radius_m:g} m from t = {near_s:.2f} s"
    cut = "" if rec.ended_at_byte is None else f"; cut at byte {rec.ended_at_byte}, read to t = {rec.ended_at_s:.1f} s"
    return f"uav {rec.uav_id}: {rec.path} ({rec.source}, {rec.t_s.size} positions); t = 0: {rec.start_source}{gap}; mission from {mission_from}; {end}{cut}"


def _report_json(
    plan: Plan, checks: list[Check], records: list[tuple[FlightRecord, str]], flown: list[FlownUav], near: list[float | None], period_s: float
) -> str:
    def num(v: float | None, digits: int = 4) -> float | None:
        return None if v is None or not np.isfinite(v) else round(float(v), digits)

    data = {
        "format": CHECK_FORMAT,
        "version": CHECK_VERSION,
        "passed": not failed(checks),
        "failed": [f"{c.name} ({c.subject})" for c in failed(checks)],
        "uavs": [
            {
                "id": rec.uav_id,
                "log": rec.path,
                "source": rec.source,
                "sysid": rec.sysid,
                "positions": int(rec.t_s.size),
                "mission_start": rec.start_source,
                "start_gap_s": num(rec.start_gap_s, 6),
                "mission_from": source,
                "mission_items": len(rec.mission),
                "landing_arrival_s": num(f.end_s),
                "landing_late_s": num(None if f.end_s is None else f.end_s - period_s),
                "landing_within_radius_s": num(n),
                "energy_from_model": f.energy_from_model,
                "ended_at_s": num(rec.ended_at_s),
                "ended_at_byte": rec.ended_at_byte,
            }
            for (rec, source), f, n in zip(records, flown, near)
        ],
        "checks": [c.to_dict() for c in checks],
    }
    return json.dumps(data, indent=1, allow_nan=False) + "\n"
