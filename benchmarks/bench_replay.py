"""`gcs replay` timing: the paper plan (3 UAVs, 100 s mission) flown on three mock vehicle
processes over loopback UDP, at several speed-ups.

For each speed-up: wall time of the whole replay (process start, upload with readback, take-off,
flight, logs read, validation), its parts, the achieved speed-up of the flight (simulated mission
seconds per wall second), the spread of the mission starts, and the checks that failed. The goal
is under 5 s wall at --speedup 50 or more with every check passing.

The vehicles' acceleration bound is the replay's default (the plan has none: the missions are
flown as written, with no acceleration limit; the paper's plan changes speed by up to 30 m/s
within one slot).
Run: python benchmarks/bench_replay.py [--speedups 50,100] [--accel A] [--base-port PORT]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from gcs.checks import failed
from gcs.replay import ReplayConfig, replay
from mission.export import export_plan
from mission.planner import make_plan
from mission.scenario import default_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speedups", default="50,100", help="comma-separated speed-ups (default %(default)s)")
    ap.add_argument("--accel", type=float, default=None, help="the vehicles' acceleration bound, m/s^2 (default: the replay's)")
    ap.add_argument("--base-port", type=int, default=None, help="pin the vehicles' UDP ports (default: free ports from the OS)")
    ap.add_argument("--repeat", type=int, default=1, help="replays per speed-up (the best wall time is shown)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    plan = make_plan(default_scenario())
    print(f"paper plan: {len(plan.uavs)} UAVs, {plan.slots} x {plan.slot_s:g} s, planned in {time.perf_counter() - t0:.1f} s", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        out = Path(tmp)
        plan.save(out / "plan.json")
        export_plan(plan, out)
        print(
            f"{'speedup':>7}  {'wall s':>6}  {'start':>5}  {'upload':>6}  {'takeoff':>7}  {'flight':>6}  {'checks':>6}  "
            f"{'achieved':>8}  {'start spread s':>14}  failed checks",
            flush=True,
        )
        for speedup in (float(s) for s in args.speedups.split(",")):
            best = None
            for _ in range(args.repeat):
                r = replay(out, ReplayConfig(speedup=speedup, base_port=args.base_port, accel_mps2=args.accel, plot=False))
                if best is None or r.wall_s < best.wall_s:
                    best = r
            assert best is not None
            bad = ", ".join(f"{c.name} ({c.subject}) {c.value:.3g} vs {c.limit:.3g}" for c in failed(best.checks)) or "none"
            print(
                f"{speedup:7.0f}  {best.wall_s:6.2f}  {best.start_wall_s:5.2f}  {best.upload_wall_s:6.2f}  {best.takeoff_wall_s:7.2f}  "
                f"{best.flight_wall_s:6.2f}  {best.validate_wall_s:6.2f}  {best.achieved_speedup:8.1f}  {best.start_spread_s:14.3f}  {bad}",
                flush=True,
            )


if __name__ == "__main__":
    sys.exit(main())
