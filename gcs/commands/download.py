"""`gcs download --connect URL -o FILE.waypoints`: read a vehicle's mission back to a file."""

from __future__ import annotations

import argparse

from gcs.commands.upload import ProgressPrinter, add_transfer_arguments, report_outcomes, transfer_options
from gcs.transfer import Job, run_jobs
from mission.errors import PlanFileError
from mission.export.waypoints import write_waypoints


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("download", help="download a vehicle's mission to a .waypoints file")
    p.add_argument("--connect", required=True, metavar="URL", help="vehicle connection (pymavlink syntax, e.g. udpout:127.0.0.1:14550)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="the .waypoints file to write")
    add_transfer_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    job = Job(label="vehicle", url=args.connect, operation="download", target_system=args.target_system)
    [outcome] = run_jobs([job], transfer_options(args), report=ProgressPrinter(quiet=args.quiet, command="download"))
    if outcome.error is None:
        try:
            write_waypoints(args.output, list(outcome.items))
        except ValueError as exc:  # e.g. a NaN parameter, which QGC WPL text cannot carry
            raise PlanFileError(f"{args.output}: cannot write the downloaded mission: {exc}") from exc
        except OSError as exc:
            raise PlanFileError(f"{args.output}: {exc.strerror or exc}") from exc
    return report_outcomes("download", [outcome])
