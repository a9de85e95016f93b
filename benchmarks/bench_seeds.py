"""How steady sub-problem 2 is: positioning alone on one UAV 1 path, over optimiser seeds.

Positioning is chaotic (a change in the last bits of one polish changes which repairs run), so
one case says little about a change to the search: this prints, per seed, the mean CRLB and the
time, then the median and the worst. `--local-everywhere` runs local polishes at every network
size (positioning.LOCAL_POLISH_MIN_SENSORS = 0) for comparison with the default.

Run: python benchmarks/bench_seeds.py [--preset arducopter] [--seeds 10] [--local-everywhere]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from mission.errors import InfeasibleError
from mission.optimise import positioning
from mission.optimise.collection import solve_collection
from mission.scenario import default_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="arducopter")
    ap.add_argument("--seeds", type=int, default=10, help="optimiser seeds 0 .. N-1")
    ap.add_argument("--local-everywhere", action="store_true", help="local polishes at every network size")
    args = ap.parse_args()
    if args.local_everywhere:
        positioning.LOCAL_POLISH_MIN_SENSORS = 0
    base = default_scenario(args.preset)
    print(f"UAV 1's path of the {args.preset} preset (seed 0)", file=sys.stderr, flush=True)
    u1 = solve_collection(base).positions_m
    print("| seed | mean CRLB (m^2) | positioning (s) |")
    print("| --- | --- | --- |")
    got = []
    for seed in range(args.seeds):
        sc = base.with_values(optimiser={"seed": seed})
        t0 = time.perf_counter()
        try:
            crlb = positioning.solve_positioning(sc, u1).mean_crlb_m2
            got.append(crlb)
            cell = f"{crlb:.3f}"
        except InfeasibleError as exc:
            cell = f"infeasible ({exc})"
        print(f"| {seed} | {cell} | {time.perf_counter() - t0:.1f} |", flush=True)
    if got:
        print(f"median {statistics.median(got):.3f} m^2, worst {max(got):.3f} m^2, {len(got)} of {args.seeds} seeds planned")


if __name__ == "__main__":
    main()
