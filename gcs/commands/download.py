"""`gcs download --connect URL -o FILE.waypoints [--fence]`: read a vehicle's mission (or with
`--fence` its geofence, MAV_MISSION_TYPE_FENCE) back to a QGC WPL 110 file, written atomically:
a failed download leaves no file behind (and an old one as it was)."""

from __future__ import annotations

import argparse

from gcs.commands.upload import ProgressPrinter, add_transfer_arguments, report_outcomes, transfer_options
from gcs.transfer import Job, run_jobs
from mission.errors import PlanFileError
from mission.export.fence import FENCE_FILE, MISSION_TYPE_FENCE
from mission.export.waypoints import write_waypoints
from mission.items import MISSION_TYPE_MISSION


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("download", help="download a vehicle's mission (or --fence its geofence) to a .waypoints file")
    p.add_argument("--connect", required=True, metavar="URL", help="vehicle connection (pymavlink syntax, e.g. udpout:127.0.0.1:14550)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="the .waypoints file to write")
    p.add_argument(
        "--fence",
        action="store_true",
        help=f"download the vehicle's geofence (the FENCE mission type) instead of its mission, as gcs upload takes it back ({FENCE_FILE})",
    )
    add_transfer_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    mission_type = MISSION_TYPE_FENCE if args.fence else MISSION_TYPE_MISSION
    job = Job(label="vehicle", url=args.connect, operation="download", mission_type=mission_type, target_system=args.target_system)
    [outcome] = run_jobs([job], transfer_options(args), report=ProgressPrinter(quiet=args.quiet, command="download"))
    if outcome.error is None:
        what = "fence" if args.fence else "mission"
        try:
            write_waypoints(args.output, list(outcome.items))
        except ValueError as exc:  # e.g. a NaN parameter, which QGC WPL text cannot carry
            raise PlanFileError(f"{args.output}: cannot write the downloaded {what}: {exc}") from exc
        except OSError as exc:
            raise PlanFileError(f"{args.output}: {exc.strerror or exc}") from exc
    return report_outcomes("download", [outcome])
