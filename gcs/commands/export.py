"""`gcs export PLAN -o DIR [--formats ...] [--strict]`: plan.json -> per-UAV missions, ArduCopter
parameter files and map/schedule files.

Legs beyond what ArduCopter can be set for are warnings: one short line per UAV on stderr (all
of them with -v, none with -q), every leg in DIR/params-warnings.txt; with --strict they are an
error (exit 2) and nothing is written."""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections import defaultdict
from pathlib import Path

from mission.errors import ExportError, InfeasibleError
from mission.export import ALL_FORMATS, WAKEUP_COMMANDS, Export, ParamWarning, parse_formats, prepare_export
from mission.export.thinning import Tolerances
from mission.export.predicted import predicted_flight
from mission.fileio import write_atomic
from mission.plan import Plan


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write each UAV's mission (.waypoints, .plan), plan.geojson and wakeup.csv from a plan.json",
    )
    p.add_argument("plan", metavar="PLAN", help="plan.json (or the folder holding it)")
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
        metavar="KIND",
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
    add_verbosity_arguments(p, progress=False)
    p.set_defaults(func=run)


#: Every leg beyond ArduCopter's limits, one warning a line, beside the missions it is about.
WARNINGS_FILE = "params-warnings.txt"


def add_verbosity_arguments(p: argparse.ArgumentParser, *, progress: bool) -> None:
    """-q / -v: how much of the warnings (and, with `progress`, of the progress) goes to stderr."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help=f"no {'progress or ' if progress else ''}warnings on stderr, errors only")
    g.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help=f"every leg beyond ArduCopter's limits on stderr, not one line per UAV (DIR/{WARNINGS_FILE} has them either way)",
    )


def checked_formats(formats: str) -> str:
    """--formats' value if every name is an export format, else ExportError naming the option
    and the choices: checked before any work, so a typo costs nothing."""
    try:
        parse_formats(formats)
    except ExportError as exc:
        raise ExportError(f"--formats {formats}: {exc}") from None
    return formats


def add_strict_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--strict",
        action="store_true",
        help="a leg beyond what ArduCopter can be set for (WPNAV_SPEED's 20 m/s, the 80 degree lean) is an error, not a warning",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write missions that are predicted to lose the range or separation limit in flight (an error otherwise)",
    )


def check_warnings(export: Export, *, strict: bool, plan: Plan | None = None, force: bool = False) -> None:
    """With `strict`, the export's warnings as one ExportError; with the plan, missions that the
    prediction (mission.export.predicted) says would lose a limit in flight are an InfeasibleError
    unless `force`. Both before anything is written: the caller writes only after this returns."""
    warnings = export.warnings
    if warnings and strict:
        raise ExportError(f"--strict: the plan asks more than ArduCopter can be set for: {'; '.join(w.message for w in warnings)}")
    fl = predicted_flight(plan, export.missions) if plan is not None else None
    if fl is not None and not force:
        u = plan.scenario.uavs  # type: ignore[union-attr]
        lost = fl.lost(u.max_range_m, u.min_separation_m)
        if lost:
            raise InfeasibleError(
                f"the missions are predicted to lose {'; '.join(lost)}; raise uavs.tracking_margin_m and plan again, "
                "or give --force to write them anyway"
            )


def warning_summary(warnings: tuple[ParamWarning, ...]) -> list[str]:
    """One short line per UAV: how many legs are beyond which limits, and the fastest of them."""
    by_uav: dict[int, list[ParamWarning]] = defaultdict(list)
    for w in warnings:
        by_uav[w.uav_id].append(w)
    lines = []
    for uav, ws in sorted(by_uav.items()):
        legs = {leg.seq: leg for w in ws for leg in w.legs}
        noun = "leg" if len(legs) == 1 else "legs"
        if len(ws) == 1:
            what = f"{len(legs)} {noun} beyond {ws[0].limit}"
        else:  # each limit's full wording would make the line as long as the list it replaces
            what = f"{len(legs)} {noun} beyond what ArduCopter can be set for ({', '.join(f'{w.parameter} {len(w.legs)}' for w in ws)})"
        worst = max(legs.values(), key=lambda leg: leg.speed_mps, default=None)
        lines.append(f"uav{uav}: {what}" + (f", fastest item {worst.seq} at {worst.speed_mps:.2f} m/s" if worst is not None else ""))
    return lines


def report_warnings(export: Export, out_dir: str | os.PathLike[str], *, command: str, quiet: bool, verbose: bool) -> list[Path]:
    """Write DIR/params-warnings.txt (every warning in full) and print one line per UAV on stderr
    (-v: the full lines; -q: nothing). Returns the file written, if any."""
    path = Path(out_dir) / WARNINGS_FILE
    warnings = export.warnings
    if not warnings:
        # a list left by an earlier plan in the same folder would be read as this one's
        path.unlink(missing_ok=True)
        return []
    header = f"# gcs {command}: legs beyond what ArduCopter can be set for (--strict makes them an error)\n"
    try:
        write_atomic(path, header + "".join(f"{w.message}\n" for w in warnings))
    except OSError as exc:
        raise ExportError(f"cannot write to {path.parent}: {exc.strerror or exc}") from None
    if not quiet:
        lines = [w.message for w in warnings] if verbose else [f"{line} (all in {path})" for line in warning_summary(warnings)]
        for line in lines:
            print(f"gcs {command}: warning: {line}", file=sys.stderr)
    return [path]


def run(args: argparse.Namespace) -> int:
    checked_formats(args.formats)
    plan = Plan.load(args.plan)
    if not (args.position_tolerance >= 0 and args.time_tolerance >= 0 and args.sync_tolerance >= 0):  # also rejects NaN
        raise ExportError("tolerances must be >= 0")
    tolerances = Tolerances(position_m=args.position_tolerance, time_s=args.time_tolerance, sync_m=args.sync_tolerance)
    export = prepare_export(plan, args.formats, wakeup_command=args.wakeup, tolerances=tolerances)
    check_warnings(export, strict=args.strict, plan=plan, force=args.force)
    paths = export.write(args.output)
    paths += report_warnings(export, args.output, command="export", quiet=args.quiet, verbose=args.verbose)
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
    fl = predicted_flight(plan, export.missions) if plan is not None else None
    if fl is not None:
        assert plan is not None
        u = plan.scenario.uavs
        ranges = ", ".join(
            f"uav{n + 2} {r:.1f} m at {t:g} s{' (OVER)' if r > u.max_range_m else ''}" for n, (r, t) in enumerate(zip(fl.range_m, fl.range_t_s))
        )
        how = "the time-keeper's target" if plan.scenario.vehicle.timekeeping else "legs at the planned times"
        out.append(f"predicted flight ({how}): farthest from UAV 1 {ranges} (R_max {u.max_range_m:g} m); "
                   f"closest pair {fl.separation_m:.1f} m at {fl.separation_t_s:g} s (min {u.min_separation_m:g} m)"
                   + ("" if not fl.lost(u.max_range_m, u.min_separation_m) else " -- a limit is predicted to be lost in flight (--force)"))
    return out
