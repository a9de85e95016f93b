"""Sub-problem 1 timing: the paper scenario and M = 20 sensors, W = 400 slots.

Prints total solve time (including cvxpy's first compile of the DPP problem), time per BCD
iteration (per SCA step), and the ratio against a naive variant that rebuilds the cvxpy problem
every iteration. Run: python benchmarks/bench_collection.py [--skip-naive]
"""

from __future__ import annotations

import argparse
import time

from mission.optimise.collection import solve_collection
from mission.scenario import default_scenario


def measure(name: str, scenario, naive: bool) -> None:
    t0 = time.perf_counter()
    r = solve_collection(scenario)
    t_dpp = time.perf_counter() - t0
    line = (
        f"{name:<14} total {t_dpp:7.2f} s  SCA steps {r.sca_steps:3d} (compiled {r.sca_builds})  per step {t_dpp / max(r.sca_steps, 1):6.3f} s  "
        f"BCD iterations (best start) {r.iterations:2d}  min data {r.min_data_bits / 1e6:8.3f} Mbit "
        f"(relaxed {r.data_bits_relaxed.min() / 1e6:.3f})"
    )
    if naive:
        t0 = time.perf_counter()
        rn = solve_collection(scenario, how="rebuild")
        t_naive = time.perf_counter() - t0
        line += f"  naive rebuild {t_naive:7.2f} s  ratio {t_naive / t_dpp:5.2f}x (same result: {abs(rn.min_data_bits - r.min_data_bits) < 1e3})"
    print(line, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--skip-naive", action="store_true", help="skip the rebuild-every-iteration comparison")
    args = ap.parse_args()
    paper = default_scenario()
    measure("paper M5 W100", paper, not args.skip_naive)
    big = paper.with_values(sensors={"count": 20, "seed": 3}, time={"slots": 400})
    measure("M20 W400", big, not args.skip_naive)


if __name__ == "__main__":
    main()
