"""ArduCopterLegModel against ArduCopter SITL: the calibration table.

For every flight of tests/data/ardupilot-sitl (each NAME.waypoints with each parameter set it was
flown with), ArduCopter's flown time (its README's: arrivals within 2 m or closest approach, first
waypoint to the last point before landing) and top speed from the trace, the mock's from the same
mission flown by sitl_mock.arducopter from rest at 100 m, and the ratios mock / ArduCopter.
The calibration test (tests/sitl_mock/test_arducopter_calibration.py) holds them to 15% and 10%.
Then the fleet flight (fleet-arducopter/: the arducopter preset's waypoint missions on three
copters, each with its uav<N>.parm): the same table (held to 3%), the POP holds (time within 2 m
of the point, hold included) and the speed raises after pass-through waypoints (time from the
waypoint to halfway to the new speed), ArduCopter against the mock.

Run: python benchmarks/bench_calibration.py [SITL_DIR]   (default: the repository's tests/data/ardupilot-sitl)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.export.params import top_speed_mps  # noqa: E402
from sitl_mock.arducopter import ArduCopterLegModel  # noqa: E402
from sitl_mock.calibration import calibrate, corner_speeds, fleet_rows, fly_fleet, format_rows, hold_spans, raise_delays  # noqa: E402
from sitl_mock.flight import FlightParams, LegModel  # noqa: E402


def arducopter(params: dict[str, float]) -> tuple[LegModel, FlightParams]:
    accel = params["WPNAV_ACCEL"] / 100.0
    model = ArduCopterLegModel(accel_mps2=accel, jerk_mps3=params.get("WPNAV_JERK", 1.0), speed_cap_mps=top_speed_mps(params["ANGLE_MAX"] / 100.0))
    return model, FlightParams(accel_mps2=accel)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sitl_dir", nargs="?", type=Path, default=ROOT / "tests" / "data" / "ardupilot-sitl")
    args = parser.parse_args(argv)
    if not args.sitl_dir.is_dir():
        print(f"bench_calibration: no ArduCopter SITL flights at {args.sitl_dir}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = calibrate(args.sitl_dir, arducopter)
    print(format_rows(rows), end="")
    worst_t = max(abs(r.time_ratio - 1.0) for r in rows)
    worst_v = max(abs(r.speed_ratio - 1.0) for r in rows)
    print(f"worst flown time {worst_t:.1%} off (limit 15%), worst top speed {worst_v:.1%} off (limit 10%); {time.perf_counter() - t0:.1f} s")
    for params in ("default-params", "angle45-accel5"):
        corners = corner_speeds(args.sitl_dir, "thinned", params, arducopter)
        err = [c.mock_mps - c.ardu_mps for c in corners]
        rms = (sum(e * e for e in err) / len(err)) ** 0.5
        print(f"thinned {params}: speed through {len(corners)} corners, mock - ArduCopter: RMS {rms:.2f} m/s, worst {max(err, key=abs):+.2f} m/s")
    fleet = fly_fleet(args.sitl_dir, arducopter)
    print()
    print(format_rows(fleet_rows(fleet)), end="")
    holds = [h for f in fleet for h in hold_spans(f)]
    d = [m - a for _h, a, m in holds]
    print(f"fleet POP holds ({len(holds)}): ArduCopter {min(a for _h, a, _m in holds):.1f}-{max(a for _h, a, _m in holds):.1f} s within 2 m, "
          f"mock - ArduCopter mean {sum(d) / len(d):+.2f} s, worst {max(d, key=abs):+.2f} s")
    raises = [r for f in fleet for r in raise_delays(f)]
    d = [m - a for _s, a, m in raises]
    print(f"fleet speed raises ({len(raises)}): ArduCopter halfway {min(a for _s, a, _m in raises):.1f}-{max(a for _s, a, _m in raises):.1f} s after the waypoint, "
          f"mock - ArduCopter mean {sum(d) / len(d):+.2f} s, worst {max(d, key=abs):+.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
