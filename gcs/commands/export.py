"""`gcs export PLAN -o DIR [--formats ...] [--strict]`: plan.json -> per-UAV missions, ArduCopter
parameter files and map/schedule files.

Legs beyond what ArduCopter can be set for are warnings on stderr (one line per UAV and limit);
with --strict they are an error (exit 2) and nothing is written."""

from __future__ import annotations

import argparse
import math
import sys

from mission.errors import ExportError
from mission.export import ALL_FORMATS, WAKEUP_COMMANDS, Export, prepare_export
from mission.export.thinning import Tolerances
from mission.export.predicted import predicted_flight
from mission.plan import Plan


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write each UAV's mission (.waypoints, .plan), plan.geojson and wakeup.csv from a plan.json",
    )
    p.add_argument("plan", help="plan.json (or the folder holding it)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--formats",
        default=",".join(ALL_FORMATS),
        metavar="LIST",
        help=f"comma-separated subset of {','.join(ALL_FORMATS)} (default: all)",
    )
    p.add_argument(
        "--wakeup",
        choices=WAKEUP_COMMANDS,
        default="script",
        help="wake-up command: DO_SEND_SCRIPT_MESSAGE (script, default) or DO_SET_RELAY (relay)",
    )
    p.add_argument("--position-tolerance", type=float, default=1.0, metavar="M", help="thinning: path within M metres (default 1)")
    p.add_argument("--time-tolerance", type=float, default=0.25, metavar="S", help="thinning: timing within S seconds (default 0.25)")
    p.add_argument(
        "--sync-tolerance",
        type=float,
        default=1.0,
        metavar="M",
        help="thinning: every planned point within M metres of the vehicle at its planned time (default 1; inf: off)",
    )
    add_strict_argument(p)
    p.set_defaults(func=run)


def add_strict_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--strict",
        action="store_true",
        help="a leg beyond what ArduCopter can be set for (WPNAV_SPEED's 20 m/s, the 80 degree lean) is an error, not a warning",
    )


def check_warnings(export: Export, *, strict: bool, command: str) -> None:
    """Print the export's warnings on stderr, or with `strict` raise them as one ExportError
    (before anything is written: the caller writes only after this returns)."""
    warnings = export.warnings
    if not warnings:
        return
    if strict:
        raise ExportError(f"--strict: the plan asks more than ArduCopter can be set for: {'; '.join(w.message for w in warnings)}")
    for w in warnings:
        print(f"gcs {command}: warning: {w.message}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    plan = Plan.load(args.plan)
    if not (args.position_tolerance >= 0 and args.time_tolerance >= 0 and args.sync_tolerance >= 0):  # also rejects NaN
        raise ExportError("tolerances must be >= 0")
    tolerances = Tolerances(position_m=args.position_tolerance, time_s=args.time_tolerance, sync_m=args.sync_tolerance)
    export = prepare_export(plan, args.formats, wakeup_command=args.wakeup, tolerances=tolerances)
    check_warnings(export, strict=args.strict, command="export")
    paths = export.write(args.output)
    for line in summary_lines(export, plan):
        print(line)
    for path in paths:
        print(f"wrote           {path}")
    return 0


def summary_lines(export: Export, plan: Plan | None = None) -> list[str]:
    """One line per UAV: item count, kept points and the thinning's largest errors; with the plan,
    and copter-timed missions, what the copters are predicted to fly against range and separation."""
    out = []
    for m in export.missions:
        p = m.path
        out.append(
            f"uav{m.uav_id:<2} {m.role:<10} {len(m.items):4d} items, {len(p.vertices):4d} points kept; "
            f"path within {p.max_position_error_m:.2f} m, timing within {p.max_time_error_s:.3f} s, "
            + (
                f"at the planned times within {p.max_sync_error_m:.2f} m"
                if math.isfinite(p.max_sync_error_m)
                else "copter-timed (arrivals predicted on the copter law)"
            )
            + (f"; {p.over_tolerance} leg(s) or hold(s) over tolerance" if p.over_tolerance else "")
        )
    fl = predicted_flight(plan, export.missions) if plan is not None and len(plan.uavs) > 1 else None
    if fl is not None:
        assert plan is not None
        u = plan.scenario.uavs
        ranges = ", ".join(
            f"uav{n + 2} {r:.1f} m at {t:g} s{' (OVER)' if r > u.max_range_m else ''}" for n, (r, t) in enumerate(zip(fl.range_m, fl.range_t_s))
        )
        out.append(f"predicted flight (copter law): farthest from UAV 1 {ranges} (R_max {u.max_range_m:g} m); "
                   f"closest pair {fl.separation_m:.1f} m at {fl.separation_t_s:g} s (min {u.min_separation_m:g} m)"
                   + ("" if max(fl.range_m) <= u.max_range_m and fl.separation_m >= u.min_separation_m else
                      " -- a limit is predicted to be lost in flight"))
    return out
