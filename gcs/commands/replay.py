"""`gcs replay DIR`: fly DIR's plan on mock vehicles (one process per UAV) and check every limit.

Exit status 0 when every check passes, 1 when one fails (each failed check is named on stderr),
2 on bad input (no plan.json, no missions, a bad option).
"""

from __future__ import annotations

import argparse
import math
import sys

from gcs.checks import Options, failed
from gcs.replay import PORT_STEP, ReplayConfig, format_table, replay
from mission.argtypes import number_arg
from mission.errors import ScenarioError


_positive = number_arg(what="a positive number", gt=0.0)
_accel = number_arg(what="a positive number or inf", gt=0.0, allow_inf=True)
_port = number_arg(int, what="a UDP port", ge=1, le=65535)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="fly a plan's missions on mock vehicles and validate every limit")
    p.add_argument("dir", metavar="DIR", help="folder with plan.json and the exported uav<N>.waypoints (and wakeup.csv)")
    p.add_argument("--speedup", type=_positive, default=100.0, metavar="X", help="simulated seconds per wall second (default %(default)g)")
    p.add_argument(
        "--base-port",
        type=_port,
        default=None,
        metavar="PORT",
        help=f"pin the vehicles' UDP ports: UAV i on PORT + {PORT_STEP} (i - 1); a port another process holds is an error "
        "(default: each vehicle takes a free port from the OS, so replays can run side by side; the report names them)",
    )
    p.add_argument(
        "--accel-mps2",
        type=_accel,
        default=None,
        metavar="ACCEL",
        help="the vehicles' acceleration bound (default: the plan's uavs.max_accel_mps2, or inf = none, the "
        "speeds as written, when it has none; 2.5 flies like a stock ArduCopter)",
    )
    p.add_argument(
        "--leg-model",
        choices=("as-written", "arducopter"),
        default=None,
        metavar="MODEL",
        help="how the mock vehicles fly waypoint legs: as-written (the mission's speeds) or arducopter "
        "(like ArduCopter SITL: jerk-limited, capped at 10.3 m/s, short legs slow; WPNAV_ACCEL 2.5 unless given); "
        "default: the plan's vehicle profile's (uavs.profile)",
    )
    p.add_argument("--wind-mps", type=float, default=0.0, metavar="W", help="a steady wind of W m/s on every vehicle (default 0: calm)")
    p.add_argument("--wind-dir-deg", type=float, default=180.0, metavar="DEG", help="the direction the wind blows from, degrees from north (default 180)")
    p.add_argument(
        "--vehicle",
        choices=("mock", "ardupilot-sitl"),
        default="mock",
        metavar="KIND",
        help="what flies: mock (default: sitl_mock processes) or ardupilot-sitl (ArduPilot's own SITL, one per UAV, "
        "checked from the recorded tlogs; needs --sitl and --sitl-defaults or ARDUCOPTER_SITL and ARDUCOPTER_DEFAULTS)",
    )
    p.add_argument("--sitl", metavar="PATH", help="the ArduCopter SITL binary (ArduPilot: ./waf configure --board sitl && ./waf copter)")
    p.add_argument("--sitl-defaults", metavar="FILE", help="its defaults file (ArduPilot's Tools/autotest/default_params/copter.parm)")
    p.add_argument("--timing-tolerance", type=_positive, default=1.0, metavar="S", help="arrival time limit at POPs and waypoints (default %(default)g s)")
    p.add_argument("--wait-landing", action="store_true", help="fly on until every UAV has landed and disarmed")
    p.add_argument("--no-plot", action="store_true", help="do not draw replay.png")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.wind_mps) and args.wind_mps >= 0):
        raise ScenarioError(f"--wind-mps: must be a finite speed >= 0 m/s, got {args.wind_mps!r}")
    if not math.isfinite(args.wind_dir_deg):
        raise ScenarioError(f"--wind-dir-deg: must be a finite direction in degrees, got {args.wind_dir_deg!r}")
    config = ReplayConfig(
        speedup=args.speedup,
        base_port=args.base_port,
        accel_mps2=args.accel_mps2,
        leg_model=args.leg_model,
        wind_mps=args.wind_mps,
        wind_dir_deg=args.wind_dir_deg,
        vehicle=args.vehicle,
        sitl=args.sitl,
        sitl_defaults=args.sitl_defaults,
        wait_landing=args.wait_landing,
        plot=not args.no_plot,
        options=Options(timing_tolerance_s=args.timing_tolerance),
    )

    def progress(message: str) -> None:
        if not args.quiet:
            print(f"[replay] {message}", file=sys.stderr, flush=True)

    result = replay(args.dir, config, progress=progress)
    print(format_table(result.checks), end="")
    print(
        f"replayed in {result.wall_s:.2f} s wall ({result.start_wall_s:.2f} s to start the vehicles, "
        f"{result.flight_wall_s:.2f} s of flight); {result.flown_sim_s:.1f} s simulated, "
        f"achieved speed-up {result.achieved_speedup:.1f}; mission starts within {result.start_spread_s:.3f} s"
    )
    print("vehicles on UDP ports " + ", ".join(f"{port} (uav {i})" for i, port in enumerate(result.ports, 1)))
    for path in result.files:
        print(f"wrote           {path}")
    bad = failed(result.checks)
    if bad:
        names = ", ".join(f"{c.name} ({c.subject})" for c in bad)
        print(f"gcs replay: {len(bad)} check(s) failed: {names}", file=sys.stderr)
        return 1
    return 0
