"""The `gcs` command line: argparse subcommands, one module each under gcs.commands.

Every PlannerError becomes one line on stderr with its exit status (2 bad input or infeasible,
1 a failed check); nothing a user typed or sent produces a traceback.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import importlib.metadata
import sys
import tomllib
from pathlib import Path

from mission.errors import PlannerError
from mission.optimise.beside import Probe

# Subcommand modules, in the order `gcs --help` lists them.
COMMANDS = ("scenario", "plan", "export", "upload", "download", "fly", "replay", "check", "reproduce", "sweep")

#: The distribution gcs is installed from (pyproject.toml's project.name).
DISTRIBUTION = "wsn-mission"


def package_version() -> str:
    """The installed distribution's version, or pyproject.toml's in a source tree run without
    being installed (PYTHONPATH=.), where there is no distribution metadata to ask."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        pass
    try:
        with open(Path(__file__).resolve().parents[1] / "pyproject.toml", "rb") as fh:
            return str(tomllib.load(fh)["project"]["version"])
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with every subcommand, or with `only` that one: importing a command module
    can pull cvxpy, dask or matplotlib (seconds), which `gcs upload` should not wait for."""
    parser = argparse.ArgumentParser(
        prog="gcs",
        description="Plan, export, upload and replay multi-UAV WSN data-collection and positioning missions.",
    )
    parser.add_argument("--version", action="version", version=f"gcs {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(f"gcs.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--version"]:  # without building the parser, which imports every command module
        print(f"gcs {package_version()}")
        return 0
    # The cores watched while the command's modules load: work a command starts beside its own
    # (gcs plan's plot) needs to know a core is free, and would otherwise wait to watch.
    watched = Probe()
    # `gcs COMMAND ...` needs only COMMAND's module; `gcs`, `gcs --help` or a typo get them all
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed a one-line usage error
        return int(exc.code or 0)
    args.cores_watched = watched
    try:
        return int(args.func(args) or 0)
    except PlannerError as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except OSError as exc:  # a path the user gave cannot be read or written
        where = f": {exc.filename}" if exc.filename else ""
        print(f"gcs {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gcs {args.command}: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """The `gcs` command: main, and after `gcs plan` an exit without the collector sweeping every
    object the plan left (scipy's and cvxpy's modules among them): 0.08 s of the paper
    scenario's 1.25 s. Exit handlers still run, but the finalizers of objects in reference
    cycles do not: plan writes every file whole (atomically) and closes it before this, and the
    commands that keep files open to the end (flight records, logs) exit as usual."""
    status = main()
    if sys.argv[1:2] == ["plan"]:
        gc.freeze()
    sys.exit(status)


if __name__ == "__main__":  # pragma: no cover
    entry()
