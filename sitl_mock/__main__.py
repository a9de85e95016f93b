"""`sitl-mock` / `python -m sitl_mock`: run one mock copter on a MAVLink connection.

    sitl-mock [--listen udpin:127.0.0.1:0] --sysid 1 [--signing-key KEY]
              [--loss P --duplicate P --reorder P --seed S] [--boot-s S]
              [flight, onboard and wind options: sitl_mock.copter]

The communication options are added by `add_link_arguments` and read by `link_config`, so a
flight-model front end can add its own options and build a `Vehicle` subclass from the same
parser. Runs until SIGINT or SIGTERM; bad options are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import signal
import sys
from types import FrameType

from mission.argtypes import number_arg
from mission.errors import PlannerError
from mission.mavlink2 import signing_key
from mission.protocol import TransferConfig
from sitl_mock.vehicle import FaultConfig, Vehicle, VehicleConfig


_probability = number_arg(what="a probability", ge=0.0, le=1.0)
_sysid = number_arg(int, what="a system id", ge=1, le=254)
_non_negative = number_arg(what="seconds", ge=0.0)


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    """The communication options of the mock vehicle."""
    link = parser.add_argument_group("link")
    link.add_argument(
        "--listen",
        default="udpin:127.0.0.1:0",
        metavar="URL",
        help="udpin:HOST:PORT to wait for GCSs on; port 0 (the default) takes a free port from the OS, and the port is "
        "printed on stderr; a port another process holds is refused",
    )
    link.add_argument("--sysid", type=_sysid, default=1, help="MAVLink system id (default %(default)s)")
    link.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing: 64 hex digits, or a passphrase (SHA-256, as MAVProxy)")
    link.add_argument("--boot-s", type=_non_negative, default=0.0, metavar="S", help="stay in MAV_STATE_BOOT this long (uploads get NO_SPACE, as ArduPilot)")
    link.add_argument("--ardupilot-requests", action="store_true", help="request items with the deprecated MISSION_REQUEST, as ArduPilot does")
    faults = parser.add_argument_group("fault injection (on the vehicle's own sends and receives)")
    faults.add_argument("--loss", type=_probability, default=0.0, metavar="P", help="drop each datagram with probability P")
    faults.add_argument("--duplicate", type=_probability, default=0.0, metavar="P", help="send/deliver a datagram twice with probability P")
    faults.add_argument("--reorder", type=_probability, default=0.0, metavar="P", help="hold a datagram back behind the next one with probability P")
    faults.add_argument("--seed", type=int, default=None, help="seed of the fault generator")


def link_config(args: argparse.Namespace) -> VehicleConfig:
    """A VehicleConfig from the options of `add_link_arguments`; PlannerError on a bad value."""
    return VehicleConfig(
        listen=args.listen,
        sysid=args.sysid,
        signing_key=signing_key(args.signing_key) if args.signing_key is not None else None,
        faults=FaultConfig(loss=args.loss, duplicate=args.duplicate, reorder=args.reorder, seed=args.seed),
        boot_s=args.boot_s,
        protocol=TransferConfig(),
        legacy_requests=args.ardupilot_requests,
    )


def _version() -> str:
    """The installed distribution's version (the same as `gcs --version`)."""
    try:
        return importlib.metadata.version("wsn-mission")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl-mock", description="A mock ArduPilot-like copter on a MAVLink connection.")
    parser.add_argument("--version", action="version", version=f"sitl-mock {_version()}")
    add_link_arguments(parser)
    from sitl_mock.copter import add_flight_arguments  # the flight options

    add_flight_arguments(parser)
    return parser


def serve(vehicle: Vehicle, *, name: str = "sitl-mock") -> int:
    """Run a vehicle until SIGINT/SIGTERM; announce readiness on stderr with the bound port
    (`... listening on udpin:HOST:PORT`: `gcs replay` and the tests read the port from it)."""

    def _stop(signum: int, frame: FrameType | None) -> None:
        vehicle.stop()

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    cfg = vehicle.config
    url = vehicle.listen_url
    print(f"{name}: sysid {cfg.sysid} listening on {url}{' (signed)' if cfg.signing_key else ''}", file=sys.stderr, flush=True)
    try:
        vehicle.run()
    finally:
        vehicle.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse printed a one-line usage error
        return int(exc.code or 0)
    try:
        from sitl_mock.copter import copter_from_args  # the Vehicle that flies its mission

        vehicle: Vehicle = copter_from_args(args)
    except PlannerError as exc:
        print(f"sitl-mock: error: {exc}", file=sys.stderr)
        return exc.exit_status
    return serve(vehicle)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
